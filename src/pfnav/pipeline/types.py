"""What passes between a run's stages."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pfnav.evaluate.outages import Outage
from pfnav.filters.sequential import FilterResult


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
