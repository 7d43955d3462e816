"""GNSS time scales: everything inside pfnav is GPS time (GPST) in seconds since the GPS epoch
1980-01-06 00:00:00; UTC is converted with the leap-second table below."""

from __future__ import annotations

import numpy as np

GPS_EPOCH = np.datetime64("1980-01-06T00:00:00", "ns")

# GPS − UTC in seconds from each leap second on (IERS Bulletin C; none since 2017-01-01)
_LEAPS = (
    ("1981-07-01", 1),
    ("1982-07-01", 2),
    ("1983-07-01", 3),
    ("1985-07-01", 4),
    ("1988-01-01", 5),
    ("1990-01-01", 6),
    ("1991-01-01", 7),
    ("1992-07-01", 8),
    ("1993-07-01", 9),
    ("1994-07-01", 10),
    ("1996-01-01", 11),
    ("1997-07-01", 12),
    ("1999-01-01", 13),
    ("2006-01-01", 14),
    ("2009-01-01", 15),
    ("2012-07-01", 16),
    ("2015-07-01", 17),
    ("2017-01-01", 18),
)
_LEAP_T = np.array([np.datetime64(d, "ns") for d, _ in _LEAPS])
_LEAP_S = np.array([s for _, s in _LEAPS], dtype=float)


def datetime_to_gpst(t: np.ndarray, scale: str = "GPST") -> np.ndarray:
    """Seconds since the GPS epoch for ``datetime64`` times on the ``GPST`` or ``UTC`` scale."""
    t = np.asarray(t, dtype="datetime64[ns]")
    sec = (t - GPS_EPOCH).astype("timedelta64[ns]").astype(np.int64) / 1e9
    if scale.upper() == "UTC":
        idx = np.searchsorted(_LEAP_T, t, side="right") - 1
        sec = sec + np.where(idx >= 0, _LEAP_S[np.clip(idx, 0, None)], 0.0)
    elif scale.upper() != "GPST":
        raise ValueError(f"unknown time scale {scale!r} (GPST or UTC)")
    return sec


def week_tow_to_gpst(week: np.ndarray, tow: np.ndarray) -> np.ndarray:
    """Seconds since the GPS epoch from GPS week and time of week (s)."""
    return np.asarray(week, dtype=float) * 604800.0 + np.asarray(tow, dtype=float)


def gpst_to_datetime(sec: np.ndarray) -> np.ndarray:
    """``datetime64[ns]`` on the GPST scale for seconds since the GPS epoch."""
    return GPS_EPOCH + (np.asarray(sec, dtype=float) * 1e9).astype("timedelta64[ns]")


def leap_seconds(t_utc: np.datetime64) -> float:
    """GPS − UTC (s) at a UTC time."""
    idx = np.searchsorted(_LEAP_T, np.datetime64(t_utc, "ns"), side="right") - 1
    return float(_LEAP_S[idx]) if idx >= 0 else 0.0
