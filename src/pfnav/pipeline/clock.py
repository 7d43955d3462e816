"""The filter's run time without numba's compilation: a first run on a fresh machine (or
after pfnav's kernels changed) compiles them — tens of seconds for the 3-D kernel — and
every later run loads them from numba's cache in a fraction of a second, so the run time
and real-time factor a summary reports leave the compilation out and say it apart."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager


class _CompileTimer:
    """numba's ``numba:compile`` events of this block's work, timed: the outermost of each
    thread only (a kernel's callees compile inside it), in the thread that opened the block
    and in threads started during it (a progress bar's worker); a thread that was already
    running (another block's, a server's) is not this block's and is not counted, and an
    end whose start came before the block is ignored."""

    def __init__(self) -> None:
        self.owner = threading.get_ident()
        self.before = {t.ident for t in threading.enumerate()} - {self.owner}
        self.depth: dict[int, int] = {}
        self.since: dict[int, float] = {}
        self.total = 0.0
        self.lock = threading.Lock()

    def notify(self, event) -> None:
        me = threading.get_ident()
        if me in self.before:
            return
        with self.lock:
            if event.is_start:
                if self.depth.get(me, 0) == 0:
                    self.since[me] = time.perf_counter()
                self.depth[me] = self.depth.get(me, 0) + 1
            elif self.depth.get(me, 0) > 0:
                self.depth[me] -= 1
                if self.depth[me] == 0:
                    self.total += time.perf_counter() - self.since.pop(me)


@contextmanager
def filter_clock() -> Iterator[dict]:
    """Times the block: at its end ``runtime_s`` holds its wall seconds less the seconds
    numba spent compiling its kernels inside it (``compile_s``, see :class:`_CompileTimer`;
    loading a kernel from the cache is no compilation and stays in the run time)."""
    from numba.core.event import Listener, install_listener

    timer = _CompileTimer()

    class _Relay(Listener):
        def on_start(self, event) -> None:
            timer.notify(event)

        def on_end(self, event) -> None:
            timer.notify(event)

    out = {"compile_s": 0.0, "runtime_s": 0.0}
    tic = time.perf_counter()
    with install_listener("numba:compile", _Relay()):
        yield out
    wall = time.perf_counter() - tic
    out["compile_s"] = min(timer.total, wall)
    out["runtime_s"] = wall - out["compile_s"]
