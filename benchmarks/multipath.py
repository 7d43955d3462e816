"""#24's multipath case: the tightly coupled EKF against the bank with its per-satellite
multipath indicators, and the oracle beside them.

``pfnav simulate --grade consumer --trajectory city --raw-nav <walk0827's .ubx>`` writes a
drive's raw measurements of the walk's satellites; each case injects pseudorange biases
(``--multipath SAT:START:LENGTH:BIAS``); the same seed without any bias is the oracle (the
same noise, every satellite clean: no filter can do better on the biased log). Each is run
with ``--coupling tight`` by the EKF and by the bank (``--filter rbpf --particles N``), and
the horizontal error at the antenna is scored against the simulated truth while each bias
lasts. Prints per case and window the RMS error of the EKF, the bank and the oracle, the
bank/EKF ratio (#24's bar: at most 0.5) and whether half the EKF's is below the oracle's
(then the bar cannot be met by any filter). Usage::

    python benchmarks/multipath.py [--data ../shared/data] [--seed 1] [--duration 180]
        [--particles 20] [--work DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "two at 30 m": (["G10:60:20:30", "E07:60:20:30"], (60.0, 80.0)),
    "three at 10 m": (["G10:60:20:10", "E26:60:20:10", "G23:60:20:10"], (60.0, 80.0)),
    "one at 30 m": (["G10:60:20:30"], (60.0, 80.0)),
}


def sh(cmd: list[str]) -> None:
    print(shlex.join(cmd), flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(r.stderr.strip().splitlines()[-1])


def antenna_error(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """The run's own score over time: its horizontal error at the antenna against the
    truth [m], on the run clock [s] (the first epoch 14 ms after the first IMU sample)."""
    rows = list(csv.DictReader(open(run / "solution.csv")))
    t = np.array([float(x["t"]) for x in rows])
    return t, np.array([float(x["error_position_m"]) for x in rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=os.environ.get("PFNAV_DATA", str(ROOT.parent / "shared/data"))
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--particles", type=int, default=20)
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    nav = Path(a.data) / "walk0827" / "gnss_1730.ubx"
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-multipath-"))
    tic = time.perf_counter()
    py = [sys.executable, "-m", "pfnav.cli"]
    sim_args = ["--grade", "consumer", "--trajectory", "city", "--duration", f"{a.duration:g}",
                "--seed", str(a.seed), "--raw-nav", str(nav)]  # fmt: skip
    filters = {
        "ekf": ["--filter", "ekf"],
        "bank": ["--filter", "rbpf", "--particles", str(a.particles)],
    }
    results: dict = {}
    for case, (mps, _) in {"oracle": ([], None), **CASES}.items():
        sim = work / case.replace(" ", "_")
        sh(
            py
            + ["simulate", "--out", str(sim), *sim_args]
            + [x for m in mps for x in ("--multipath", m)]
        )
        for name, extra in filters.items():
            if case == "oracle" and name == "bank":
                continue
            run = sim / name
            sh(py + ["run", "--config", str(sim / "config.toml"), "--model", "strapdown", *extra,
                     "--imu", str(sim / "imu.csv"), "--gnss", str(sim / "gnss.obs"),
                     "--gnss-format", "rinex-obs", "--nav", str(nav), "--truth",
                     str(sim / "truth.pos"), "--coupling", "tight", "--no-figures", "--quiet",
                     "--out", str(run)])  # fmt: skip
            summary = json.loads((run / "summary.json").read_text())
            results[case, name] = (*antenna_error(run), summary)
    print(
        f"\n{'case':14} {'window':>9} {'EKF':>6} {'bank':>6} {'oracle':>7} {'bank/EKF':>9}  found"
    )
    t_o, e_o, _ = results["oracle", "ekf"]

    def rms(t, e, w0, w1):
        w = (t >= w0) & (t < w1)
        return float(np.sqrt(np.mean(e[w] ** 2)))

    for case, (_mps, (w0, w1)) in CASES.items():
        t_e, e_e, _ = results[case, "ekf"]
        t_b, e_b, s_b = results[case, "bank"]
        ekf, bank = rms(t_e, e_e, w0, w1), rms(t_b, e_b, w0, w1)
        oracle = rms(t_o, e_o, w0, w1)
        found = ", ".join(f"{k} {v['seconds_over_half']:.1f} s" for k, v in s_b["multipath"].items()
                          if v["seconds_over_half"] > 1.0)  # fmt: skip
        note = "  (half the EKF's is below the oracle: unreachable)" if 0.5 * ekf < oracle else ""
        print(f"{case:14} {w0:4.0f}-{w1:<4.0f} {ekf:6.3f} {bank:6.3f} {oracle:7.3f} "
              f"{bank / ekf:9.2f}  {found}{note}")  # fmt: skip
    for name in filters:
        rts = [results[c, name][2]["real_time_factor"] for c in CASES]
        print(f"{name}: real-time factor {np.median(rts):.1f}x (median over the cases)")
    print(f"\nwall time {time.perf_counter() - tic:.0f} s; folders under {work}")


if __name__ == "__main__":
    main()
