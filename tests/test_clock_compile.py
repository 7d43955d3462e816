"""The run time without numba's compilation (#26): a block that compiles a kernel reports
the compilation apart, and one that finds it compiled reports none."""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from pfnav.pipeline.clock import filter_clock
from pfnav.report.summary import _run_time


def test_the_compilation_is_said_apart_from_the_run_time():
    @njit  # a kernel of the test's own, never cached: its first call compiles it
    def kernel(x):
        s = 0.0
        for v in x:
            s += np.sin(v) * np.cos(v)
        return s

    x = np.linspace(0.0, 1.0, 1000)
    with filter_clock() as first:
        kernel(x)
        time.sleep(0.2)  # the filter's own time, which stays in the run time
    assert first["compile_s"] > 0.01
    assert 0.2 <= first["runtime_s"] < 0.2 + 0.5 * first["compile_s"] + 0.1
    with filter_clock() as again:
        kernel(x)
    assert again["compile_s"] == 0.0 and again["runtime_s"] < 0.05
    said = _run_time({"runtime_s": 0.4, "compile_s": 81.2})  # the summary's "run time" row
    assert said == "0.400 s (+ 81.2 s compiling the kernels, once: numba caches them)"
    assert _run_time({"runtime_s": 0.4, "compile_s": 0.0}) == "0.400 s"


def _kernels():
    @njit
    def theirs(x):
        s = 0.0
        for i in range(x.size):
            s += np.exp(x[i]) * np.tanh(x[i]) + np.arctan2(x[i], 1.0 + s) + np.sinh(s * 1e-9)
        return s

    @njit
    def ours(x):
        return np.sum(np.sqrt(np.abs(x)) * np.log1p(x * x))

    return theirs, ours


def test_another_threads_compilation_is_not_subtracted_from_the_run():
    """A thread already running when the block opens (another run's, a server's) compiles
    while the block only waits: none of it is this run's compilation (numba's listeners are
    the process's: a global timer had subtracted it, down to a run time of nothing)."""
    import threading

    theirs, _ = _kernels()
    x = np.linspace(0.0, 1.0, 100)
    go = threading.Event()
    th = threading.Thread(target=lambda: (go.wait(), theirs(x)))
    th.start()
    with filter_clock() as clock:
        go.set()  # it compiles now, inside the block, in its own thread
        time.sleep(0.3)
        th.join()
    assert clock["compile_s"] == 0.0
    assert clock["runtime_s"] >= 0.3
