"""Compile pfnav's numba kernels once, before the test workers start (``tests/conftest.py``).

    python tests/warm_kernels.py {3d,1d} WORK_DIR

Each part runs small logs through the same command-line paths the tests take, so that the
kernels' signatures the tests meet are compiled into ``NUMBA_CACHE_DIR``: ``3d`` the strapdown
EKF and bank with their smoothers, the causal start and, with the shared walk's u-blox log,
the tight coupling; ``1d`` the along-track filters and smoothers on a simulated drive and a
sensor log, and the bound. The two parts run side by side, one a core; each worker then
starts from a copy of what they compiled (a kernel a test meets in another signature is
compiled by that worker into its own copy). The two parts share one cache: numba's save of
a compiled kernel (read the index, take the next free data file, write both) is not safe
against another process's, so every save and load here holds a lock on the cache
(``.lock``), which the workers' copy takes too (shared)."""

from __future__ import annotations

import fcntl
import os
import sys
import time
from pathlib import Path

from numba.core import caching


def _locked(method):
    """``method`` of numba's cache file under an exclusive lock on ``$NUMBA_CACHE_DIR/.lock``."""
    lock = Path(os.environ["NUMBA_CACHE_DIR"]) / ".lock"

    def under_lock(self, *args, **kwargs):
        lock.parent.mkdir(parents=True, exist_ok=True)
        with open(lock, "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                return method(self, *args, **kwargs)
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    return under_lock


caching.IndexDataCacheFile.save = _locked(caching.IndexDataCacheFile.save)
caching.IndexDataCacheFile.load = _locked(caching.IndexDataCacheFile.load)

from typer.testing import CliRunner  # noqa: E402

from pfnav.cli import app  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _data(rel: str) -> Path | None:
    base = os.environ.get("PFNAV_DATA") or str(ROOT.parent / "shared" / "data")
    p = Path(base) / rel
    return p if p.exists() else None


def _commands(part: str, w: Path) -> list[list[str]]:
    s3, s1 = w / "sim3d", w / "sim1d"
    sim3d = ["simulate", "--model", "strapdown", "--seed", "3", "--duration", "120", "--out", s3]
    run3d = ["run", "--imu", s3 / "imu.csv", "--gnss", s3 / "gnss.pos", "--truth",
             s3 / "truth.pos", "--config", s3 / "config.toml", "--outage", "60:20",
             "--no-figures", "--quiet"]  # fmt: skip
    if part == "3d":
        cmds = [
            sim3d,
            [*run3d, "--smooth", "--out", w / "ekf"],
            [*run3d, "--filter", "rbpf", "--particles", "8", "--smooth", "--out", w / "bank"],
            [*run3d, "--live-start", "30", "--out", w / "causal"],
        ]
        ubx, imu = _data("walk0827/gnss_1730.ubx"), _data("walk0827/imu_1730.csv")
        if ubx is not None and imu is not None:
            walk = ["run", "--config", ROOT / "examples" / "walk0827.toml", "--imu", imu,
                    "--gnss", ubx, "--gnss-format", "ubx-raw", "--model", "strapdown",
                    "--no-figures", "--quiet", "--coupling", "tight", "--to", "40"]  # fmt: skip
            bank = ["--filter", "rbpf", "--particles", "4"]
            cmds += [[*walk, "--out", w / "tight"], [*walk, *bank, "--out", w / "tight-bank"]]
        return cmds
    run1d = ["run", "--imu", s1 / "imu.csv", "--gnss", s1 / "gnss.csv", "--truth",
             s1 / "truth.csv", "--outage", "40:10", "--no-figures", "--quiet"]  # fmt: skip
    along = ["run", "--imu", s3 / "imu.csv", "--gnss", s3 / "gnss.pos", "--config",
             s3 / "config.toml", "--model", "along-track", "--no-figures", "--quiet"]  # fmt: skip
    return [
        ["simulate", "--seed", "1", "--duration", "80", "--out", s1],
        [*run1d, "--smooth", "--out", w / "pf"],
        [*run1d, "--filter", "rbpf", "--smooth", "--out", w / "rbpf"],
        [*run1d, "--filter", "ekf", "--smooth", "--out", w / "ekf1d"],
        [*run1d, "--filter", "ukf", "--out", w / "ukf1d"],
        sim3d,
        [*along, "--smooth", "--out", w / "along"],
        ["compare", "--scenario", "paper", "--runs", "1", "--particles", "20", "--serial",
         "--quiet", "--out", w / "study"],
    ]  # fmt: skip


def main() -> None:
    part, work = sys.argv[1], Path(sys.argv[2])
    from cli_inprocess import memo_by_file

    import pfnav.pipeline.read as read_stage

    # the walk's u-blox log decoded once for both tight runs (3-4 s each)
    read_stage.read_raw_gnss = memo_by_file(read_stage.read_raw_gnss)
    runner = CliRunner()
    tic = time.perf_counter()
    for cmd in _commands(part, work / part):
        r = runner.invoke(app, [str(c) for c in cmd])
        if r.exit_code != 0:  # a warm-up that cannot run only costs the tests the compile
            print(f"warm-up {part}: {cmd[0]} failed: {r.output.strip()[-300:]}", flush=True)
    print(f"warm-up {part}: {time.perf_counter() - tic:.0f} s", flush=True)


if __name__ == "__main__":
    main()
