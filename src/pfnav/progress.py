"""Progress on the console for work that takes more than a moment — IMU samples filtered,
smoother lines replayed, study runs done — with the rate and the time left (rich's progress
bar, on stderr so that stdout keeps the tables).

The library is silent: a bar shows only inside :func:`showing`, which the command line opens
unless ``--quiet`` is given, and only when the console is a terminal (a pipe or a log file
gets no bar). Work that reports progress does the same arithmetic either way: the along-track
filters then take the log in blocks, which their block interface makes exact, and the 3-D
kernel runs in a worker thread while its sample counter is read."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

_console: Console | None = None  # set inside showing(), when there is a terminal to draw on


class _Rate(ProgressColumn):
    """Items per second, in the task's own unit."""

    def render(self, task) -> Text:
        unit = task.fields.get("unit", "")
        speed = task.finished_speed or task.speed
        return Text("" if speed is None else f"{speed:,.0f} {unit}/s")


@contextmanager
def showing(enabled: bool = True, console: Console | None = None) -> Iterator[None]:
    """Within this block, work that reports progress shows a bar on ``console`` (stderr by
    default) — when ``enabled`` and the console is a terminal."""
    global _console
    c = console if console is not None else Console(stderr=True)
    previous = _console
    _console = c if enabled and c.is_terminal else None
    try:
        yield
    finally:
        _console = previous


def active() -> bool:
    """Whether a bar would show now."""
    return _console is not None


@contextmanager
def task(label: str, total: int, unit: str = "samples") -> Iterator[Callable[[int], None]]:
    """A bar for ``total`` items; yields ``done(n)``, which sets how many are done. Outside
    :func:`showing` (or off a terminal) ``done`` does nothing."""
    if _console is None or total <= 0:
        yield lambda n: None
        return
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        _Rate(),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=_console, transient=False) as bar:
        tid = bar.add_task(label, total=total, unit=unit)
        yield lambda n: bar.update(tid, completed=min(int(n), total))
        bar.update(tid, completed=total)


def watch(fn: Callable[[], Any], counter: np.ndarray, total: int, label: str) -> Any:
    """``fn()``, a compiled kernel that writes how far it got into ``counter[0]`` (and
    releases the GIL), with a bar that reads the counter while it runs. Without a bar it is
    just ``fn()``, in this thread."""
    if _console is None:
        return fn()
    out: dict[str, Any] = {}

    def work() -> None:
        try:
            out["value"] = fn()
        except BaseException as e:  # raised again in the caller's thread
            out["error"] = e

    th = threading.Thread(target=work, daemon=True)
    with task(label, total) as done:
        th.start()
        while th.is_alive():
            th.join(0.1)
            done(int(counter[0]))
        if "error" in out:  # inside the bar: it stops where the work did, not at its end
            raise out["error"]
    return out["value"]
