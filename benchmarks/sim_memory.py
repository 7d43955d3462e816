"""#25's simulator memory: the peak resident memory of ``pfnav simulate --model strapdown``
(``--grade consumer --trajectory city``) against the drive's length, each length in a
process of its own. The files are written a chunk at a time (``stream_drive_3d``), so the
peak should not grow with the length beyond the fixes' and the 10 Hz truth's few MB an hour.
Usage::

    python benchmarks/sim_memory.py [--durations 600 3600 7200] [--work DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PY = [sys.executable, "-m", "pfnav.cli"]


def peak(cmd: list[str]) -> tuple[float, float]:
    """Wall time [s] and peak resident memory [MB] of one child process."""
    tic = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - tic
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(proc.stderr.read().decode().strip().splitlines()[-1])
    return wall, usage.ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[600.0, 3600.0, 7200.0])
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-simmem-"))
    print(f"{'duration [s]':>12} {'wall [s]':>9} {'peak RSS [MB]':>14} {'imu.csv [MB]':>13}")
    for d in a.durations:
        out = work / f"d{d:g}"
        wall, rss = peak(PY + ["simulate", "--model", "strapdown", "--grade", "consumer",
                               "--trajectory", "city", "--duration", f"{d:g}", "--out",
                               str(out)])  # fmt: skip
        size = (out / "imu.csv").stat().st_size / 1e6
        print(f"{d:12.0f} {wall:9.1f} {rss:14.0f} {size:13.0f}", flush=True)
    print(f"\nfolders under {work}")


if __name__ == "__main__":
    main()
