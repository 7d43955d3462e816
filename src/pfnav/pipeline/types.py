"""What passes between a run's stages."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pfnav.evaluate.outages import Outage
from pfnav.filters.sequential import FilterResult
from pfnav.io.records import GnssFixes, ImuSamples


@dataclass
class FusionRun:
    """Everything an along-track run produced, for writing and plotting: the filter's result
    (run clock, s), the fixes it was offered (``gnss_t`` s, ``gnss_d`` m along the track) and
    which it kept, the outage windows, the summary, and the truth where there was one."""

    result: FilterResult
    gnss_t: np.ndarray
    gnss_d: np.ndarray
    gnss_kept: np.ndarray
    outages: list[Outage]
    summary: dict
    truth: dict[str, np.ndarray] | None = None
    truth_gnss_d: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


@dataclass
class Log:
    """A real log as the read stage leaves it for either model: the IMU samples on GPST (the
    sensor's axes, its clock aligned when that was estimated), the fixes kept (quality, cut),
    their along-track series and NED velocity [m/s] (reported or of the smoothed track), the
    mask of the fixes outside the outage windows, the platform and how it was told, the IMU's
    time base, the counts of what was read, used and skipped, and the run's time origin
    (GPST s of the first IMU sample)."""

    imu: ImuSamples
    fixes: GnssFixes
    track: object
    vel_ned: np.ndarray
    use: np.ndarray
    platform: str
    platform_how: str
    time_info: dict
    counts: dict
    t0: float
