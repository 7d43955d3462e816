"""The baseline an inertial filter must beat on ../shared/data/drive0708: go on through each
20 s window at the last RTK speed before it (no IMU at all).

    python benchmarks/extrapolation_1d.py

Prints the along-track error at the end of each window (the README's "extrapolation at the
last RTK speed" row), on the same reduction and clock as ``pfnav run --config
examples/drive0708.toml ... --outage S:20``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pfnav.config import load_config
from pfnav.pipeline.start_along_track import read_log

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("PFNAV_DATA", ROOT.parent / "shared" / "data")) / "drive0708"
WINDOWS = (60, 90, 230, 290, 460)


def main() -> None:
    cfg = load_config(ROOT / "examples" / "drive0708.toml")
    gnss = DATA / "gnss_1934_sf.pos"
    log = read_log(cfg, DATA / "imu_1934.csv", gnss, gnss)  # only its fixes are used
    t = log.track.t - log.t0  # the run's clock
    first = float(t[0])
    drifts = []
    for w in WINDOWS:
        a, b = first + w, first + w + 20.0
        k = int(np.searchsorted(t, a)) - 1  # the last fix before the window
        pred = log.track.d[k] + log.track.speed[k] * (b - t[k])
        truth = float(np.interp(b, log.truth["t"], log.truth["d"]))
        drifts.append(abs(pred - truth))
    print("window start [s]:   " + " ".join(f"{w:>6}" for w in WINDOWS) + "  median")
    print(
        "extrapolation [m]:  "
        + " ".join(f"{d:>6.1f}" for d in drifts)
        + f"  {np.median(drifts):.1f}"
    )


if __name__ == "__main__":
    main()
