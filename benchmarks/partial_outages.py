"""#24's partial outages on walk0827's raw measurements: loose against tight, K satellites kept.

For each coupling (``loose``: the single-point fixes of the satellites left, none with
fewer than five; ``tight``: each satellite's pseudorange and Doppler) and K in 0, 2, 3
(K = 0: a full outage), one ``pfnav run`` of the walk with ``--outage 25:15:K --outage
55:15:K`` (the data README's windows), the default 3-D filter (``--filter ekf``, or
``--filter rbpf`` with ``--filter-name rbpf``), scored against the RTK track moved by its
median offset from the fixes (``--truth-offset estimate``). Prints each window's drift
(the error at its end) and max error [m], and the ratios #24 asks of the tight filter:
K = 3 at most half of K = 0, K = 2 at most three quarters. Usage::

    python benchmarks/partial_outages.py [--data ../shared/data] [--workers 2]
        [--filter-name ekf|rbpf] [--work DIR]

The commands it ran are printed first, the wall time last.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WINDOWS = ("25:15", "55:15")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=os.environ.get("PFNAV_DATA", str(ROOT.parent / "shared/data"))
    )
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--filter-name", default="ekf", choices=("ekf", "rbpf"))
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    walk = Path(a.data) / "walk0827"
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-partial-"))
    jobs = []
    for coupling in ("loose", "tight"):
        for k in (0, 2, 3):
            out = work / f"{coupling}-k{k}"
            cmd = [
                sys.executable, "-m", "pfnav.cli", "run", "--config",
                str(ROOT / "examples/walk0827.toml"), "--model", "strapdown",
                "--filter", a.filter_name, "--imu", str(walk / "imu_1730.csv"),
                "--gnss", str(walk / "gnss_1730.ubx"), "--gnss-format", "ubx-raw",
                "--truth", str(walk / "gnss_1730_sf.pos"), "--truth-offset", "estimate",
                "--coupling", coupling, "--no-figures", "--quiet", "--out", str(out),
            ]  # fmt: skip
            for w in WINDOWS:
                cmd += ["--outage", f"{w}:{k}"]
            jobs.append(((coupling, k), cmd, out))
    for _, cmd, _ in jobs:
        print(shlex.join(cmd))
    tic = time.perf_counter()

    def one(job):
        key, cmd, out = job
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if r.returncode != 0:
            return key, None, r.stderr.strip().splitlines()[-1:]
        return key, json.loads((out / "summary.json").read_text()), None

    with ThreadPoolExecutor(a.workers) as ex:
        res = {key: (s, err) for key, s, err in ex.map(one, jobs)}
    print(f"\n{'coupling':8} {'K':>2} {'drift 25 s':>11} {'drift 55 s':>11} "
          f"{'max 25 s':>9} {'max 55 s':>9} {'RMSE':>6} {'cov':>6}")  # fmt: skip
    drift = {}
    for (coupling, k), (s, err) in sorted(res.items()):
        if s is None:
            print(f"{coupling:8} {k:>2} failed: {err}")
            continue
        d = [o["drift_m"] for o in s["outages"]]
        m = [o["max_error_m"] for o in s["outages"]]
        drift[coupling, k] = d
        print(f"{coupling:8} {k:>2} {d[0]:11.2f} {d[1]:11.2f} {m[0]:9.2f} {m[1]:9.2f} "
              f"{s['rmse_position_m']:6.2f} {s['coverage_95_position']:6.3f}")  # fmt: skip
    print()
    for coupling in ("loose", "tight"):
        if all((coupling, k) in drift for k in (0, 2, 3)):
            for k, bar in ((3, 0.5), (2, 0.75)):
                ratio = [drift[coupling, k][i] / drift[coupling, 0][i] for i in range(2)]
                flag = ""
                if coupling == "tight" and max(ratio) > bar:
                    flag = f"  MISSES the bar {bar}"
                elif coupling == "loose":
                    flag = "  (no fix from fewer than five satellites: the bars are tight's)"
                print(f"{coupling}: K={k} / K=0 drift ratio {ratio[0]:.2f}, {ratio[1]:.2f}{flag}")
    print(f"\nwall time {time.perf_counter() - tic:.0f} s; folders under {work}")


if __name__ == "__main__":
    main()
