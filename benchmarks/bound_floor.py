"""Is the PCRLB a floor? Every along-track filter and its smoother on R drives of the bound's
reference process (:func:`pfnav.evaluate.bound.simulate_reference`, the paper scenario's sensors
and duration), each one's mean over runs of the time-mean of e²/bound with its standard error.

    python benchmarks/bound_floor.py [--runs 200] [--filters ekf ukf pf rbpf] [--duration 150]

A floor holds when no ratio lies more than 3 standard errors under 1 (``tests/test_bound.py``
runs the cheap version of this: 20 s drives at a 10 Hz IMU). Minutes: the RBPF's smoother is
the slow one.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pfnav.config import load_config
from pfnav.evaluate.bound import pcrlb, simulate_reference
from pfnav.evaluate.outages import Outage, apply_outages
from pfnav.pipeline.run import fuse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--filters", nargs="+", default=["ekf", "ukf", "pf", "rbpf"])
    ap.add_argument("--duration", type=float, default=150.0)
    args = ap.parse_args()
    dur = args.duration
    o = Outage(0.4 * dur, 20.0)
    base = {"simulation.duration_s": dur, "model.prior_d_mean": 0.0, "model.prior_v_mean": 0.0}
    cfg0 = load_config(None, base)
    bound = pcrlb(cfg0, args.runs, lambda g: apply_outages(g, [o], dur), 10_001, True, "reference")
    print(f"reference process, {args.runs} runs of {dur:g} s, outage {o.start_s:g}:{o.length_s:g}")
    print("| filter | forward MSE/bound ± se | smoothed MSE/bound ± se | time [s] |")
    print("|---|---|---|---|")
    for method in args.filters:
        n = 50 if method == "rbpf" else 100
        cfg = load_config(None, {**base, "filter.method": method, "filter.particles": n})
        per = {"f": [], "s": []}
        t0 = time.perf_counter()
        for seed in range(1, args.runs + 1):
            sim = simulate_reference(cfg, seed)
            run = fuse(
                cfg, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d, outages=[o],
                truth=sim.truth, smooth=True,
            )  # fmt: skip
            t = run.result.t
            d = np.interp(t, sim.truth["t"], sim.truth["d"])
            for k, m, key in (
                ("f", run.result.mean[:, 0], "pcrlb_position_m"),
                ("s", run.smoothed.mean[:, 0], "pcrlb_smoothed_position_m"),
            ):
                b2 = np.interp(t, bound["t"], bound[key]) ** 2
                per[k].append(float(np.mean((m - d) ** 2 / b2)))
        cells = [
            f"{np.mean(v):.3f} ± {np.std(v, ddof=1) / math.sqrt(len(v)):.3f}" for v in per.values()
        ]
        print(f"| {method} | {cells[0]} | {cells[1]} | {time.perf_counter() - t0:.0f} |")


if __name__ == "__main__":
    main()
