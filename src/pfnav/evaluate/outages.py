"""GNSS outage windows: parse them, cut the fixes inside them, score the filter there, and
say of each fix whether the filter had it (:func:`fix_status`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfnav.io.tables import InputError


@dataclass(frozen=True)
class Outage:
    """A GNSS outage: ``start_s`` seconds after the first fix, lasting ``length_s`` seconds;
    ``satellites`` K > 0: a partial one, in which the K highest satellites are still
    received (raw measurements only: :func:`pfnav.gnss.ranges.keep_highest`)."""

    start_s: float
    length_s: float
    satellites: int = 0

    @classmethod
    def parse(cls, text: str) -> Outage:
        """Parse ``START:LENGTH`` or ``START:LENGTH:K`` (seconds; K satellites kept)."""
        parts = text.split(":")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            start, length = float(parts[0]), float(parts[1])
            k = int(parts[2]) if len(parts) == 3 else 0
        except ValueError:
            raise InputError(
                f"--outage {text!r}: expected START:LENGTH in seconds, e.g. 60:20, or "
                "START:LENGTH:K with K satellites kept, e.g. 25:15:3"
            ) from None
        if not (np.isfinite(start) and np.isfinite(length)) or start < 0 or length <= 0:
            raise InputError(f"--outage {text!r}: START must be >= 0 and LENGTH > 0")
        if k < 0:
            raise InputError(f"--outage {text!r}: K (satellites kept) must be >= 0")
        return cls(start, length, k)

    def window(self, t_first_fix: float) -> tuple[float, float]:
        """Absolute [begin, end) of the outage, s."""
        t0 = t_first_fix + self.start_s
        return t0, t0 + self.length_s


def apply_outages(
    gnss_t: np.ndarray,
    outages: list[Outage],
    t_last_imu: float | None = None,
    t_first_fix: float | None = None,
) -> np.ndarray:
    """Mask of the fixes (or epochs) kept (True) once those inside every outage are removed,
    the windows counted from ``t_first_fix`` (default: ``gnss_t[0]``). A partial outage
    (K > 0 satellites) removes nothing here: what its satellites still give is the
    measurements' to say (:func:`pfnav.gnss.ranges.keep_highest`).

    Raises
    ------
    InputError
        An outage that does not lie within the GNSS data (and the IMU data, when given).
    """
    keep = np.ones(gnss_t.size, dtype=bool)
    if gnss_t.size == 0:
        return keep
    t0 = float(gnss_t[0]) if t_first_fix is None else float(t_first_fix)
    t_end = float(gnss_t[-1])
    if t_last_imu is not None:
        t_end = min(t_end, t_last_imu)
    for o in outages:
        a, b = o.window(t0)
        if b > t_end:
            raise InputError(
                f"--outage {o.start_s:g}:{o.length_s:g}: ends {b - t0:.2f} s after the first "
                f"fix, beyond the data ({t_end - t0:.2f} s)"
            )
        if o.satellites == 0:
            keep &= ~((gnss_t >= a) & (gnss_t < b))
    return keep


def end_index(t: np.ndarray, t_end: float) -> int:
    """Index of the last sample before ``t_end``: the estimate the outage leaves behind, before
    any fix after it has been used."""
    return max(int(np.searchsorted(t, t_end, side="left")) - 1, 0)


def outage_metrics(
    t: np.ndarray,
    err: np.ndarray,
    outage: Outage,
    t_first_fix: float,
    recovery_threshold_m: float = 3.0,
) -> dict[str, float | None]:
    """Drift, worst error and recovery of one outage.

    ``drift_m`` is |error| at the outage's end (the last sample before the first fix after
    it), ``max_error_m`` the largest |error| inside it,
    ``recovery_s`` the time after its end until |error| is back under
    ``recovery_threshold_m`` (0 if it never left; None if it never comes back).
    """
    a, b = outage.window(t_first_fix)
    k_end = end_index(t, b)
    inside = (t >= a) & (t <= t[k_end])
    abs_err = np.abs(err)
    after = np.nonzero((t >= t[k_end]) & (abs_err < recovery_threshold_m))[0]
    recovery = float(t[after[0]] - t[k_end]) if after.size else None
    k_start = end_index(t, a)
    return {
        "start_s": outage.start_s,
        "length_s": outage.length_s,
        "drift_m": float(abs_err[k_end]),
        "error_at_start_m": float(abs_err[k_start]),
        "error_after_first_fix_m": float(abs_err[min(k_end + 1, t.size - 1)]),
        "max_error_m": float(abs_err[inside].max()) if inside.any() else float("nan"),
        "recovery_s": recovery,
    }


FIX_USED, FIX_WITHHELD, FIX_OUTSIDE = 1, 0, -1  # fixes.csv's status codes


def fix_status(keep: np.ndarray, gnss_t: np.ndarray, imu_t: np.ndarray) -> np.ndarray:
    """Each fix's status, the rule ``samples.gnss`` counts by: ``FIX_USED`` (outside the
    outages and inside the IMU's time span), ``FIX_WITHHELD`` (inside an outage) or
    ``FIX_OUTSIDE`` (before the first IMU sample or after the last). Times on one clock [s]."""
    inside = (gnss_t >= imu_t[0]) & (gnss_t <= imu_t[-1])
    return np.where(~keep, FIX_WITHHELD, np.where(inside, FIX_USED, FIX_OUTSIDE)).astype(np.int8)
