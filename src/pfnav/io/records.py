"""The in-memory form every reader produces: GNSS fixes and IMU samples, SI units, GPST."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class GnssFixes:
    """GNSS position fixes.

    Attributes
    ----------
    t : ndarray (K,)
        GPS time, s since 1980-01-06.
    lat_deg, lon_deg, h_m : ndarray (K,)
        Geodetic position (WGS-84), ellipsoidal height.
    quality : ndarray (K,) of int
        RTKLIB's Q: 1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP (0: unknown).
    std_enu_m : ndarray (K, 3) or None
        Reported standard deviations east, north, up (m).
    vel_enu_mps : ndarray (K, 3) or None
        Velocity east, north, up (m/s).
    vel_std_enu_mps : ndarray (K, 3) or None
    n_sats : ndarray (K,) or None
    source : Path or None
    rows_read : int
        Data lines read.
    skipped : dict
        Reason → count of lines that were skipped; ``first_skipped`` names the first of each.
    """

    t: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    h_m: np.ndarray
    quality: np.ndarray
    std_enu_m: np.ndarray | None = None
    vel_enu_mps: np.ndarray | None = None
    vel_std_enu_mps: np.ndarray | None = None
    n_sats: np.ndarray | None = None
    source: Path | None = None
    rows_read: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    first_skipped: dict[str, str] = field(default_factory=dict)
    lines: np.ndarray | None = None  # where each fix is in its file, for messages
    row_unit: str = "line"  # what ``lines`` counts: "line", or "byte" for binary logs

    def __len__(self) -> int:
        return int(self.t.size)

    def select(self, mask: np.ndarray) -> GnssFixes:
        """The fixes where ``mask`` is True (counts carried over)."""

        def pick(a):
            return None if a is None else a[mask]

        return GnssFixes(
            self.t[mask],
            self.lat_deg[mask],
            self.lon_deg[mask],
            self.h_m[mask],
            self.quality[mask],
            pick(self.std_enu_m),
            pick(self.vel_enu_mps),
            pick(self.vel_std_enu_mps),
            pick(self.n_sats),
            self.source,
            self.rows_read,
            dict(self.skipped),
            dict(self.first_skipped),
            pick(self.lines),
            self.row_unit,
        )


@dataclass
class ImuSamples:
    """IMU samples in a named frame.

    Attributes
    ----------
    t : ndarray (K,)
        GPS time, s since 1980-01-06 (or a log's own clock before alignment).
    f_m_s2 : ndarray (K, 3)
        Specific force, m/s², in ``frame``.
    w_rad_s : ndarray (K, 3) or None
        Angular rate, rad/s, in ``frame``.
    frame : str
        "sensor" as logged, or "frd" (body forward-right-down) once mapped.
    """

    t: np.ndarray
    f_m_s2: np.ndarray
    w_rad_s: np.ndarray | None = None
    frame: str = "sensor"
    source: Path | None = None
    rows_read: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    first_skipped: dict[str, str] = field(default_factory=dict)
    lines: np.ndarray | None = None  # where each sample is in its file, for messages
    row_unit: str = "line"  # what ``lines`` counts: "line", or "byte" for binary logs

    def __len__(self) -> int:
        return int(self.t.size)

    def select(self, mask: np.ndarray) -> ImuSamples:
        """The samples where ``mask`` is True (counts carried over)."""
        return ImuSamples(
            self.t[mask],
            self.f_m_s2[mask],
            None if self.w_rad_s is None else self.w_rad_s[mask],
            self.frame,
            self.source,
            self.rows_read,
            dict(self.skipped),
            dict(self.first_skipped),
            None if self.lines is None else self.lines[mask],
            self.row_unit,
        )


def note_skip(obj, reason: str, where: str) -> None:
    """Count one skipped line under ``reason`` on ``obj`` (GnssFixes or ImuSamples)."""
    obj.skipped[reason] = obj.skipped.get(reason, 0) + 1
    obj.first_skipped.setdefault(reason, where)


SPAN_REASON = "outside_span"


def cut_to_span(
    imu: ImuSamples, fixes: GnssFixes, span: tuple[float | None, float | None] | None
) -> tuple[ImuSamples, GnssFixes]:
    """The samples and fixes inside ``span`` = (from, to) [s from the first IMU sample; None:
    open], as if the logs had been cut there; what is left out is counted under
    ``outside_span``. The first IMU sample is the origin ``pfnav allan`` counts from too (it
    reads no fixes), and the run clock's zero.

    The time base is fitted on the whole log first (a cut log's tags would say the same)."""
    if span is None or span == (None, None):
        return imu, fixes
    t_ref = float(imu.t[0])
    lo = -np.inf if span[0] is None else t_ref + span[0]
    hi = np.inf if span[1] is None else t_ref + span[1]
    k_imu = (imu.t >= lo) & (imu.t <= hi)
    k_fix = (fixes.t >= lo) & (fixes.t <= hi)
    cut_imu = imu.select(k_imu)
    cut_fix = fixes.select(k_fix)
    for obj, n in ((cut_imu, int((~k_imu).sum())), (cut_fix, int((~k_fix).sum()))):
        if n:
            obj.skipped[SPAN_REASON] = obj.skipped.get(SPAN_REASON, 0) + n
    return cut_imu, cut_fix
