"""RTKLIB time-tag files (``.tag``, written by str2str beside a logged stream) and the time
base they give a log whose own clock is a sample counter.

Layout (little endian): a 60-byte ASCII header starting ``TIMETAG``, ``uint32 tick_f``,
``uint32 time`` (s, Unix-style count on the log's time scale) and ``float64`` fraction of a
second — the log's start — then pairs ``(uint32 ms since start, uint32 byte offset)``.

A line of the log was written by the first tag whose byte offset reaches the line's end. Those
write times are late by the logger's buffering, irregularly; the sample counter is regular. So
:func:`counter_time_base` fits ``t = a + b·counter`` to them and moves the fit down to their
lower envelope (the earliest writes), which is the best estimate of when samples were taken
that the tags allow; what remains (the sensor's own latency) is the configurable IMU offset.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfnav.io.tables import InputError

UNIX_GPS_EPOCH_S = 315_964_800.0  # 1980-01-06 in Unix seconds (both on the GPST scale here)


@dataclass
class TimeTags:
    """Decoded time tags: start (GPST s since the GPS epoch), tag times (s after the start)
    and the byte offsets of the log reached at those times."""

    start_gpst: float
    t_s: np.ndarray
    offset: np.ndarray


def read_timetag(path: str | Path) -> TimeTags:
    """Read an RTKLIB time-tag file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError as e:
        raise InputError(f"{p}: no such file") from e
    except OSError as e:
        raise InputError(f"{p}: cannot read: {e}") from e
    if len(raw) < 76 or not raw.startswith(b"TIMETAG"):
        raise InputError(f"{p}: not an RTKLIB time-tag file (no 'TIMETAG' header)")
    sec = int(np.frombuffer(raw, "<u4", 1, 64)[0])
    frac = float(np.frombuffer(raw, "<f8", 1, 68)[0])
    body = raw[76:]
    n = len(body) // 8  # a truncated last pair cannot be read; everything before it can
    pairs = np.frombuffer(body[: 8 * n], "<u4").reshape(n, 2)
    start = sec + frac - UNIX_GPS_EPOCH_S
    return TimeTags(start, pairs[:, 0] / 1000.0, pairs[:, 1].astype(np.int64))


@dataclass
class CounterTimeBase:
    """``t = a + b·counter`` (GPST s), and how well it fits the write times."""

    a: float
    b: float
    residual_std_s: float
    lines_timed: int

    def __call__(self, counter: np.ndarray) -> np.ndarray:
        return self.a + self.b * np.asarray(counter, dtype=float)


def line_end_offsets(line_lengths: np.ndarray, eol_bytes: int) -> np.ndarray:
    """Byte offset just past each line in the file as it was logged (with ``eol_bytes`` per
    line end: 2 for CRLF)."""
    return np.cumsum(np.asarray(line_lengths, dtype=np.int64) + eol_bytes)


def counter_time_base(tags: TimeTags, counter: np.ndarray, line_end: np.ndarray) -> CounterTimeBase:
    """Fit the counter to the tags' write times and move the fit to their lower envelope.

    Parameters
    ----------
    tags : TimeTags
    counter : ndarray (K,)
        The log's sample counter, one per line (any unit; the fit gives the scale).
    line_end : ndarray (K,)
        Byte offset just past each line, as logged (:func:`line_end_offsets`).
    """
    k = np.searchsorted(tags.offset, line_end, side="left")
    timed = k < tags.offset.size
    if timed.sum() < 2:
        raise InputError("the time tags cover fewer than two lines of the log")
    t_write = tags.start_gpst + tags.t_s[k[timed]]
    c = np.asarray(counter, dtype=float)[timed]
    c0 = c[0]
    b, a0 = np.polyfit(c - c0, t_write - tags.start_gpst, 1)
    res = (t_write - tags.start_gpst) - (a0 + b * (c - c0))
    a = tags.start_gpst + a0 + res.min() - b * c0
    return CounterTimeBase(float(a), float(b), float(res.std()), int(timed.sum()))
