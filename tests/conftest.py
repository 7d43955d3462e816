"""Shared fixtures: small simulated drives, written once per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Under pytest-xdist each worker (and what it starts) has a numba cache of its own, set before
# numba is imported: numba writes a cache file atomically, but two processes compiling one
# function at once is a race it does not lock against (its GUFunc caches have lost it:
# numba/numba#10128). So that the kernels are not compiled once a worker (~2 minutes each on
# a fresh clone), the controller compiles them first, in two processes side by side
# (tests/warm_kernels.py, into .numba-cache/warm: pytest_configure below), and each worker
# starts from a copy of that.
_CACHE = Path(__file__).resolve().parents[1] / ".numba-cache"
_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
# a worker's cache is its session's (two sessions in one checkout never share one)
_MINE = _CACHE / f"{os.environ.get('PYTEST_XDIST_TESTRUNUID', 'run')[:12]}-{_WORKER}"

if _WORKER and "NUMBA_CACHE_DIR" not in os.environ:
    import fcntl
    import shutil

    warm = _CACHE / "warm"
    shutil.rmtree(_MINE, ignore_errors=True)
    if warm.is_dir():
        # a whole copy, never a merge (numba's index names its data files by number: one
        # cache's index beside another's data files would load the wrong code), taken while
        # no warm-up saves a kernel into it (tests/warm_kernels.py holds the lock to save)
        with open(warm / ".lock", "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_SH)
            shutil.copytree(warm, _MINE)
    os.environ["NUMBA_CACHE_DIR"] = str(_MINE)


def pytest_unconfigure(config) -> None:
    """A worker's cache goes with its session (the warm one stays for the next)."""
    import shutil

    if _WORKER and os.environ.get("NUMBA_CACHE_DIR") == str(_MINE):
        shutil.rmtree(_MINE, ignore_errors=True)


def pytest_configure(config) -> None:
    """On the controller of a run with xdist workers: compile the kernels once, in two
    processes (tests/warm_kernels.py), before the workers start."""
    import subprocess
    import sys
    import tempfile
    import time

    if _WORKER or "NUMBA_CACHE_DIR" in os.environ:
        return
    if not getattr(config.option, "numprocesses", None):
        return  # one process: it compiles as it goes
    env = dict(os.environ, NUMBA_CACHE_DIR=str(_CACHE / "warm"))
    script = Path(__file__).with_name("warm_kernels.py")
    tic = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pfnav-warm-") as work:
        procs = [
            subprocess.Popen(
                [sys.executable, str(script), part, work],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )  # fmt: skip
            for part in ("3d", "1d")
        ]
        said = [p.communicate()[0].strip() for p in procs]
    lines = [ln for s in said for ln in s.splitlines() if "failed" in ln]
    sys.stderr.write(
        f"pfnav's numba kernels compiled (or loaded) for the workers in "
        f"{time.perf_counter() - tic:.0f} s" + "".join(f"\n  {ln}" for ln in lines) + "\n"
    )


from pfnav.cli import write_simulation  # noqa: E402
from pfnav.config import SimulationConfig  # noqa: E402
from pfnav.sim.drive1d import simulate  # noqa: E402


def data_dir() -> Path | None:
    """Where the shared real logs live: $PFNAV_DATA or ../shared/data beside the checkout."""
    env = os.environ.get("PFNAV_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[1]
    cand = here.parent / "shared" / "data"
    return cand if cand.is_dir() else None


def ci_run() -> bool:
    """Any truthy CI (``true``, ``1``, ``True``, ``yes``): not empty, 0, false, no or off."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no", "off")


def require_data(relpath: str) -> Path:
    """A file of the shared data; a skip locally, a failure under any truthy CI."""
    base = data_dir()
    path = base / relpath if base is not None else None
    if path is None or not path.exists():
        msg = f"shared data file {relpath} not found (set PFNAV_DATA)"
        if ci_run():
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def require_tool(name: str, why: str) -> str:
    """The path of a program the tests use as a reference (Debian's rtklib: convbin,
    rnx2rtkp; make test installs it), or one line: a failure under any truthy CI, a skip
    elsewhere."""
    import shutil

    path = shutil.which(name)
    if path is None:
        msg = f"{why} needs {name} (Debian: apt-get install rtklib; make test does this)"
        if ci_run():
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def short_drive():
    """A 40 s simulated drive (seed 3)."""
    return simulate(SimulationConfig(duration_s=40.0), seed=3)


@pytest.fixture(scope="session")
def short_drive_files(tmp_path_factory, short_drive):
    out = tmp_path_factory.mktemp("drive")
    write_simulation(short_drive, out)
    return out


def drive0708_mount_error_deg(rpy_deg) -> float:
    """The angle [deg] between an estimated mount of drive0708's IMU (raw axes to FRD) and
    upstream's: axes x backward, z up, then roll 0, pitch -6.8, yaw +5.35 deg."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from pfnav.nav.frames import axis_map, rotation_rpy

    up = rotation_rpy(0.0, -6.8, 5.35) @ axis_map("-x,+y,-z")
    return float(np.degrees(Rotation.from_matrix(rotation_rpy(*rpy_deg) @ up.T).magnitude()))


def extrapolation_drift(truth: dict, start_s: float, length_s: float) -> float:
    """The drift [m] at the end of an outage of one that ignores the IMU and goes on at the
    true speed of the window's start: the baseline an inertial filter must beat (it does not
    even know that speed exactly). ``truth``: ``t`` [s], ``d`` [m], ``v`` [m/s]; the window
    in the same clock."""
    import numpy as np

    t, d, v = (np.asarray(truth[k], float) for k in ("t", "d", "v"))
    end = start_s + length_s
    pred = np.interp(start_s, t, d) + np.interp(start_s, t, v) * length_s
    return float(abs(pred - np.interp(end, t, d)))
