"""Outage accuracy over seeds: the figures the paper's filter is judged by.

    python benchmarks/accuracy.py [--seeds 20] [--particles 100 1000] [--proposal optimal]
                                  [--set filter.roughening=0.1 ...] [--jobs 2]

For each particle count it simulates the default drive for seeds 1..S, removes the GNSS fixes
of a 20 s outage at 60 s, runs the filter (seed = drive seed) and prints the median and maximum
``drift_m``, the median ``coverage_95_position`` and the median RMSE, as ``pfnav run`` would
report them in ``summary.json``, and the divergence monitor's re-seeds summed over the seeds.
"""

from __future__ import annotations

import argparse
import ast
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from pfnav.config import load_config
from pfnav.evaluate.outages import Outage
from pfnav.pipeline.run import fuse_simulated


def one(job: tuple[int, int, str, dict]) -> tuple[float, ...]:
    seed, n, proposal, overrides = job
    cfg = load_config(
        None,
        {**overrides, "filter.particles": n, "filter.proposal": proposal, "filter.seed": seed},
    )
    s = fuse_simulated(cfg, seed, [Outage(60.0, 20.0)]).summary
    return (
        s["outages"][0]["drift_m"],
        s["coverage_95_position"],
        s["rmse_position_m"],
        s["runtime_s"],
        s["resampling_steps"],
        len(s["reseeds"]),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--particles", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--proposal", default="optimal", choices=["optimal", "prior"])
    ap.add_argument("--set", nargs="*", default=[], help="config overrides SECTION.KEY=VALUE")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        key, val = item.split("=", 1)
        try:
            overrides[key] = ast.literal_eval(val)
        except (ValueError, SyntaxError):
            overrides[key] = val
    extra = " ".join(args.set)
    print(f"proposal={args.proposal} seeds 1..{args.seeds} outage 60:20 {extra}")
    print(
        f"{'N':>7} {'drift median':>13} {'drift max':>10} {'coverage med':>13} "
        f"{'rmse med':>9} {'run s':>7} {'resamplings':>11} {'re-seeds':>8}"
    )
    with ProcessPoolExecutor(args.jobs) as pool:
        for n in args.particles:
            jobs = [(s, n, args.proposal, overrides) for s in range(1, args.seeds + 1)]
            r = np.array(list(pool.map(one, jobs)))
            print(
                f"{n:>7} {np.median(r[:, 0]):>13.2f} {r[:, 0].max():>10.2f} "
                f"{np.median(r[:, 1]):>13.3f} {np.median(r[:, 2]):>9.2f} "
                f"{np.median(r[:, 3]):>7.2f} {np.median(r[:, 4]):>11.0f} {r[:, 5].sum():>8.0f}"
            )
            print("        drift per seed:", " ".join(f"{d:.1f}" for d in r[:, 0]))


if __name__ == "__main__":
    main()
