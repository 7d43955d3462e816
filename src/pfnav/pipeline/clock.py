"""The filter's run time without numba's compilation: a first run on a fresh machine (or
after pfnav's kernels changed) compiles them — tens of seconds for the 3-D kernel — and
every later run loads them from numba's cache in a fraction of a second, so the run time
and real-time factor a summary reports leave the compilation out and say it apart."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def filter_clock() -> Iterator[dict]:
    """Times the block: at its end ``runtime_s`` holds its wall seconds less the seconds
    numba spent compiling inside it (``compile_s``: numba's own ``numba:compile`` events,
    the outermost only; loading a kernel from the cache is no compilation and stays in the
    run time)."""
    from numba.core.event import install_timer

    out = {"compile_s": 0.0, "runtime_s": 0.0}
    tic = time.perf_counter()
    with install_timer("numba:compile", lambda d: out.__setitem__("compile_s", float(d))):
        yield out
    out["runtime_s"] = max(time.perf_counter() - tic - out["compile_s"], 0.0)
