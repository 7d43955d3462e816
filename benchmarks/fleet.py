"""#25's fleet throughput: ``pfnav batch`` on a fleet of logs, as logs per hour, on a local
Dask cluster of one and of two workers, and against an external scheduler on loopback.

The fleet (``--logs`` of them, 10 by default): simulated along-track drives of 300 s
(``pfnav simulate --seed S``) with an outage window, and the shared walk (walk0827's RTK
fixes, its two windows) once in every five. Each configuration runs the whole fleet from an
empty output folder (nothing reused), then once more (everything reused: the cost of the
check alone). The external scheduler is ``dask scheduler`` with ``dask worker --nworkers
2 --nthreads 1`` on 127.0.0.1. Prints the wall time and logs per hour of each. Usage::

    python benchmarks/fleet.py [--data ../shared/data] [--logs 10] [--work DIR]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import DATA, PY, ROOT, sh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--logs", type=int, default=10)
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-fleet-"))
    work.mkdir(parents=True, exist_ok=True)
    walk = Path(a.data).resolve() / "walk0827"
    rows = ["name,imu,gnss,truth,config,outage"]
    for i in range(a.logs):
        if i % 5 == 4:
            pos = f"{walk}/gnss_1730_sf.pos"
            cfg = f"{ROOT}/examples/walk0827.toml"
            rows.append(f"walk{i},{walk}/imu_1730.csv,{pos},{pos},{cfg},25:15 55:15")
            continue
        sh(PY + ["simulate", "--out", f"sim{i}", "--seed", str(i + 1), "--duration", "300"], work)
        rows.append(f"sim{i},sim{i}/imu.csv,sim{i}/gnss.csv,sim{i}/truth.csv,,100:20")
    (work / "fleet.csv").write_text("\n".join(rows) + "\n")
    # every kernel compiled once before anything is timed
    sh(PY + ["batch", "fleet.csv", "--out", "warm", "--workers", "1", "--quiet"], work)
    results = []
    for workers in (1, 2):
        out = f"out_w{workers}"
        t = sh(
            PY + ["batch", "fleet.csv", "--out", out, "--workers", str(workers), "--quiet"], work
        )
        t2 = sh(PY + ["batch", "fleet.csv", "--out", out, "--workers", str(workers), "--quiet"],
                work)  # fmt: skip
        results.append((f"local cluster, {workers} worker(s)", t, t2))
    sched = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", "0", "--no-dashboard"],
        stderr=subprocess.PIPE, text=True, cwd=work,
    )  # fmt: skip
    address = None
    deadline = time.time() + 60
    while address is None and time.time() < deadline:
        line = sched.stderr.readline()
        m = re.search(r"Scheduler at:\s+(tcp://\S+)", line)
        address = m.group(1) if m else None
    if address is None:
        sched.kill()
        raise SystemExit("the scheduler did not say its address")
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
         "--nthreads", "1", "--no-dashboard"],
        stderr=subprocess.DEVNULL, cwd=work,
    )  # fmt: skip
    try:
        time.sleep(5.0)  # the workers join
        t = sh(PY + ["batch", "fleet.csv", "--out", "out_ext", "--scheduler", address, "--quiet"],
               work)  # fmt: skip
        t2 = sh(PY + ["batch", "fleet.csv", "--out", "out_ext", "--scheduler", address,
                      "--quiet"], work)  # fmt: skip
        results.append((f"external scheduler {address}, 2 workers", t, t2))
    finally:
        worker.terminate()
        sched.terminate()
        worker.wait(30)
        sched.wait(30)
    print(f"\nfleet of {a.logs} logs ({work / 'fleet.csv'})")
    print(f"{'cluster':45} {'wall [s]':>9} {'logs/hour':>10} {'all reused [s]':>15}")
    for name, t, t2 in results:
        print(f"{name:45} {t:9.1f} {a.logs / t * 3600:10.0f} {t2:15.1f}")


if __name__ == "__main__":
    main()
