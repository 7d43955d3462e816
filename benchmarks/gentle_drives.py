"""Gentle drives that barely excite the scale factor: the default 1-D filters against an IMU and
GNSS pair written outside pfnav's simulator (the tests' ``gentle_drive``: a 0.05 m/s²
sinusoid about 10 m/s, 2 % scale error, 3 m white fixes at 4 Hz).

    python benchmarks/gentle_drives.py [--durations 600 1800 3600] [--seeds 3]

Prints, per length and seed, each filter's position RMSE, the PF's ratio to the RBPF's, and
the range the PF's scale-factor estimate covered against the model's support for it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from pfnav.config import load_config
from pfnav.models.along_track import TH_S_MAX, TH_S_MIN, AlongTrackModel
from pfnav.pipeline.run import fuse

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_pf_stays_with_fixes import gentle_drive  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[600.0, 1800.0, 3600.0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--filters", nargs="+", default=["pf", "rbpf", "ekf"])
    args = ap.parse_args()
    print(f"{'length':>7} {'seed':>4} " + " ".join(f"{f:>7}" for f in args.filters), end="")
    print(f" {'pf/rbpf':>7} {'S range (pf)':>17} {'support':>17} {'wall':>6}")
    for duration in args.durations:
        for seed in range(args.seeds):
            t, acc, gt, gd, truth = gentle_drive(duration, seed)
            rmse, s_range = {}, None
            t0 = time.perf_counter()
            for method in args.filters:
                over = {"filter.method": method, "filter.seed": seed}
                cfg = load_config(
                    None, {**over, "model.gnss_sigma_m": 3.0, "model.gnss_gm_sigma_m": 0.0}
                )
                run = fuse(cfg, t, acc, gt, gd, truth=truth)
                rmse[method] = run.summary["rmse_position_m"]
                if method == "pf":
                    s_hat = run.result.mean[:, 4]
                    s_range = (s_hat.min(), s_hat.max())
                    th = AlongTrackModel.from_config(cfg.model).theta
            ratio = rmse.get("pf", float("nan")) / rmse.get("rbpf", float("nan"))
            line = f"{duration:>7.0f} {seed:>4} " + " ".join(f"{rmse[f]:>7.2f}" for f in rmse)
            if s_range is not None:
                line += f" {ratio:>7.2f} [{s_range[0]:+.4f}, {s_range[1]:+.4f}]"
                line += f" [{th[TH_S_MIN]:+.4f}, {th[TH_S_MAX]:+.4f}]"
            print(line + f" {time.perf_counter() - t0:>5.0f}s", flush=True)


if __name__ == "__main__":
    main()
