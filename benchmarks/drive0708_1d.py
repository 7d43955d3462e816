"""Every along-track filter on ../shared/data/drive0708: the five 20 s outages, RTK fixes and
fixes degraded to 2 m, over seeds.

    python benchmarks/drive0708_1d.py [--seeds 10] [--filters pf:100 pf rbpf ekf ukf]
                                      [--fixes rtk degraded]

The same reduction, config and scoring as ``pfnav run --config examples/drive0708.toml ...
--outage 60:20 --outage 90:20 --outage 230:20 --outage 290:20 --outage 460:20
[--gnss-degrade 2] --seed S`` (the seed is the filter's and the degradation's). ``pf:100`` is
the particle filter with N = 100; ``pf`` alone takes the config's N. Prints, per run, the
position RMSE, its ratio to the RBPF's on the same fixes and seed, the 95 % coverage, the drift
at the end of each window, the longest ``recovery_s`` and the divergence monitor's re-seeds;
then the medians over seeds.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from pfnav.config import load_config
from pfnav.evaluate.outages import Outage
from pfnav.pipeline.run import fuse
from pfnav.pipeline.start_along_track import degraded_inputs, read_log
from pfnav.pipeline.types import GnssDegrade

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("PFNAV_DATA", ROOT.parent / "shared" / "data")) / "drive0708"
WINDOWS = (60, 90, 230, 290, 460)


def run_one(cfg, log, method: str, n: int | None, seed: int, degrade: bool) -> dict:
    over = {"filter": cfg.filter.model_copy(update={"method": method, "seed": seed})}
    if n is not None:
        over["filter"] = over["filter"].model_copy(update={"particles": n})
    c, d_in, d_std = degraded_inputs(
        cfg.model_copy(update=over), log, GnssDegrade(2.0, 0.0, seed) if degrade else None
    )
    outages = [Outage(float(s), 20.0) for s in WINDOWS]
    run = fuse(
        c, log.imu_t, log.f_fwd, log.track.t - log.t0, d_in, d_std, outages, log.truth,
        gnss_jump=log.gnss_jump, on_track=True, truth_on_track=log.truth_on_track,
    )  # fmt: skip
    return run.summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--filters", nargs="+", default=["pf:100", "pf", "rbpf", "ekf", "ukf"])
    ap.add_argument("--fixes", nargs="+", default=["rtk", "degraded"])
    args = ap.parse_args()
    cfg = load_config(ROOT / "examples" / "drive0708.toml")
    gnss = DATA / "gnss_1934_sf.pos"
    # the windows kept from the set-up too (mount, clock), as `pfnav run --outage` does
    log = read_log(
        cfg, DATA / "imu_1934.csv", gnss, gnss, outages=[Outage(w, 20.0) for w in WINDOWS]
    )
    for fixes in args.fixes:
        print(f"\n## {fixes} fixes, seeds 0..{args.seeds - 1}")
        print(
            f"{'filter':>8} {'seed':>4} {'rmse':>7} {'/rbpf':>6} {'cov95':>6} "
            + " ".join(f"{w:>6}" for w in WINDOWS)
            + f" {'rec max':>7} {'reseeds':>7}"
        )
        rows: dict[str, list] = {}
        degraded = fixes == "degraded"
        for seed in range(args.seeds):
            ref = run_one(cfg, log, "rbpf", None, seed, degraded)
            for spec in args.filters:
                method, _, n = spec.partition(":")
                s = (
                    ref
                    if spec == "rbpf"
                    else run_one(cfg, log, method, int(n) if n else None, seed, degraded)
                )
                drift = [o["drift_m"] for o in s["outages"]]
                rec = [np.inf if o["recovery_s"] is None else o["recovery_s"] for o in s["outages"]]
                ratio = s["rmse_position_m"] / ref["rmse_position_m"]
                rows.setdefault(spec, []).append(
                    (s["rmse_position_m"], ratio, s["coverage_95_position"], *drift, max(rec))
                )
                print(
                    f"{spec:>8} {seed:>4} {s['rmse_position_m']:>7.2f} {ratio:>6.2f} "
                    f"{s['coverage_95_position']:>6.3f} "
                    + " ".join(f"{d:>6.1f}" for d in drift)
                    + f" {max(rec):>7.1f} {len(s.get('reseeds', [])):>7}",
                    flush=True,
                )
        print(f"\nmedians over seeds ({fixes}); 'max /rbpf' and 'rec max' are the worst seed's")
        for spec, r in rows.items():
            a = np.array(r)
            med = np.median(a, axis=0)
            drift_med = np.median(a[:, 3:8])
            print(
                f"{spec:>8} rmse {med[0]:.2f} /rbpf {med[1]:.2f} (max {a[:, 1].max():.2f}) "
                f"cov {med[2]:.3f} drift "
                + " ".join(f"{d:.1f}" for d in med[3:8])
                + f" (all windows {drift_med:.1f}) rec max {a[:, 8].max():.1f}"
            )


if __name__ == "__main__":
    main()
