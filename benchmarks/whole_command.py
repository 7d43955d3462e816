"""#25's throughput: the whole ``pfnav run`` command, not the filter alone, as real-time
factors — reading the log, starting, filtering, scoring and writing — and the simulator's
time and memory.

Simulates (``pfnav simulate``) a 1500 s along-track log and an hour's 3-D drive (``--grade
consumer --trajectory city``), then runs each with ``pfnav run --no-figures --quiet`` (the
along-track log with ``--particles 100``, the drive with its default 3-D EKF) ``--repeat``
times, kernels compiled by a first run, and prints per log the best wall time of the whole
command, its real-time factor, the filter's own time from the summary (``runtime_s``), the
rest (the interpreter's start and imports, reading, writing), and each ``pfnav simulate``'s
wall time and peak memory. Usage::

    python benchmarks/whole_command.py [--repeat 3] [--hour 3600] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "pfnav.cli"]


def timed(cmd: list[str]) -> tuple[float, float]:
    """Runs ``cmd`` (printed): its wall time [s] and the peak resident memory of the
    children so far [MB] (Linux: the largest child's)."""
    print(shlex.join(cmd), flush=True)
    tic = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - tic
    if r.returncode != 0:
        raise SystemExit(r.stderr.strip().splitlines()[-1])
    return wall, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--along-track", type=float, default=1500.0)
    ap.add_argument("--hour", type=float, default=3600.0)
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-whole-"))
    at, d3 = work / "along_track", work / "drive3d"
    sims = {
        "along-track": timed(
            PY + ["simulate", "--out", str(at), "--duration", f"{a.along_track:g}"]
        ),  # fmt: skip
        "3-D drive": timed(
            PY
            + [
                "simulate",
                "--out",
                str(d3),
                "--grade",
                "consumer",
                "--trajectory",
                "city",
                "--duration",
                f"{a.hour:g}",
            ]
        ),  # fmt: skip
    }
    runs = {
        "along-track": (
            [
                "--imu",
                str(at / "imu.csv"),
                "--gnss",
                str(at / "gnss.csv"),
                "--truth",
                str(at / "truth.csv"),
                "--particles",
                "100",
            ],
            a.along_track,
        ),  # fmt: skip
        "3-D drive": (
            [
                "--config",
                str(d3 / "config.toml"),
                "--imu",
                str(d3 / "imu.csv"),
                "--gnss",
                str(d3 / "gnss.pos"),
                "--truth",
                str(d3 / "truth.pos"),
            ],
            a.hour,
        ),  # fmt: skip
    }
    rows = []
    for name, (args, span) in runs.items():
        out = work / f"run_{name.replace(' ', '_')}"
        cmd = PY + ["run", *args, "--no-figures", "--quiet", "--out", str(out)]
        timed(cmd)  # compiles what the cache does not hold
        best = min(timed(cmd)[0] for _ in range(a.repeat))
        s = json.loads((out / "summary.json").read_text())
        rows.append((name, span, best, s["runtime_s"]))
    print(f"\n{'log':12} {'span [s]':>9} {'command [s]':>12} {'real time':>10} "
          f"{'filter [s]':>11} {'the rest [s]':>13}")  # fmt: skip
    for name, span, best, rt in rows:
        print(f"{name:12} {span:9.0f} {best:12.2f} {span / best:9.0f}x {rt:11.2f} "
              f"{best - rt:13.2f}")  # fmt: skip
    for name, (wall, rss) in sims.items():
        print(f"pfnav simulate {name}: {wall:.1f} s, peak memory so far {rss:.0f} MB")
    print(f"\nfolders under {work}; {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
