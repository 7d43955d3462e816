"""What passes between a run's stages: the request, the log the read stage returns, each
model's filter result, and the one solution table both models end in. Every stage imports
its input's shape from here, never from the stage before it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfnav.evaluate.outages import Outage
from pfnav.filters.sequential import FilterResult
from pfnav.io.records import GnssFixes, ImuSamples
from pfnav.io.tables import InputError

MODELS = ("along-track", "strapdown")


@dataclass(frozen=True)
class GnssDegrade:
    """``--gnss-degrade SIGMA[:TAU]``: feed a seeded noisier copy of the fixes, ``sigma`` [m]
    per horizontal axis, white (``tau_s`` = 0) or Gauss–Markov over ``tau_s`` [s]."""

    sigma_m: float
    tau_s: float = 0.0
    seed: int = 0

    @classmethod
    def parse(cls, text: str | None, seed: int = 0) -> GnssDegrade | None:
        """``SIGMA[:TAU]`` (m, s); TAU omitted or 0: white. None: no degradation."""
        if text is None:
            return None
        try:
            parts = [float(p) for p in text.split(":")]
            sigma, tau = (parts + [0.0])[:2] if len(parts) in (1, 2) else (None, None)
        except ValueError:
            sigma = tau = None
        if sigma is None or not (0 < sigma < math.inf and 0 <= tau < math.inf):
            raise InputError(f"--gnss-degrade {text!r}: expected SIGMA[:TAU], e.g. 2 or 2:30")
        if sigma > MAX_DEGRADE_SIGMA_M or tau > MAX_DEGRADE_TAU_S:
            raise InputError(
                f"--gnss-degrade {text!r}: SIGMA at most {MAX_DEGRADE_SIGMA_M:g} m and TAU at "
                f"most {MAX_DEGRADE_TAU_S:g} s (a standalone fix errs by metres, a receiver "
                "that has lost its solution by tens; beyond that the fixes no longer say where "
                "the vehicle is)"
            )
        return cls(sigma, tau, seed)

    def summary(self) -> dict:
        return {"sigma_m": self.sigma_m, "tau_s": self.tau_s, "seed": self.seed}


# the largest degradation --gnss-degrade takes: σ [m] per horizontal axis (a standalone fix
# errs by metres, one that has lost its solution by tens: 100 m is beyond any receiver still
# reporting a fix) and the Gauss–Markov τ [s] (a day: longer is a constant offset)
MAX_DEGRADE_SIGMA_M = 100.0
MAX_DEGRADE_TAU_S = 86400.0


@dataclass
class RunRequest:
    """One run as the user asked for it: the input files, the model and its filter, the
    outage windows (s from the first fix), a cut of the logs (``span``: from, to [s from the
    first IMU sample]) and a degradation of the fixes."""

    imu: Path
    gnss: Path
    truth: Path | None = None
    model: str = "auto"  # or one of MODELS; auto: chosen from the log (pipeline.run.choose_model)
    method: str | None = None  # None: the model's default (cfg.filter.method; 3-D: ekf)
    outages: list[Outage] = field(default_factory=list)
    span: tuple[float | None, float | None] | None = None
    degrade: GnssDegrade | None = None
    smooth: bool = False  # also the smoothed solution: every instant given all the data
    # options given that only the along-track model takes (e.g. "--proposal"): under "auto"
    # they are an error on a log that runs the 3-D model, never silently ignored
    along_track_options: tuple[str, ...] = ()
    # the filter's options given on the command line ("--particles", "--seed", "--proposal"):
    # one the chosen filter does not use is an error (pipeline.run.check_filter_options)
    filter_options: tuple[str, ...] = ()
    # "estimate": the truth is scored less its constant offset from the fixes fed (a truth
    # on another datum: an RTK track against raw-measurement fixes, whose base station's
    # coordinates carry their own error); None: as it is
    truth_offset: str | None = None
    # "tight": the satellites' pseudoranges and Dopplers are the 3-D filter's aiding (raw
    # measurements); "loose": the fixes
    coupling: str = "loose"
    # the IMU seconds a causal run decides its start from (pfnav.pipeline.causal: as
    # pfnav live does); None: the whole log decides
    live_start: float | None = None

    def paths(self) -> dict:
        return {
            "imu": str(self.imu),
            "gnss": str(self.gnss),
            "truth": None if self.truth is None else str(self.truth),
        }


@dataclass
class AlongTrackSeries:
    """A log that is along-track already (pfnav's simulated CSVs): IMU times [s] and forward
    specific force [m/s²], fix times [s], along-track positions [m] and their optional σ [m],
    and the truth's columns (``t``, ``d`` and optionally ``v, a, b, S``)."""

    imu_t: np.ndarray
    acc_x: np.ndarray
    gnss_t: np.ndarray
    gnss_d: np.ndarray
    d_std: np.ndarray | None
    truth: dict[str, np.ndarray] | None
    imu_path: Path | None = None


@dataclass
class Log:
    """Every format as the read stage leaves it for either model, with the counts of what
    was read, used and skipped.

    A sensor log (every format but pfnav's along-track CSVs) has the IMU samples on GPST
    (the sensor's axes, its clock aligned when that was estimated), the fixes kept (quality,
    cut), their along-track series and NED velocity [m/s] (reported or of the smoothed
    track), the mask of the fixes outside the outage windows, the platform and how it was
    told, the IMU's time base, the run's time origin ``t0`` (GPST s of the first IMU sample)
    and the truth's fixes when given. An along-track CSV has ``along`` instead."""

    counts: dict
    imu: ImuSamples | None = None
    fixes: GnssFixes | None = None
    track: object = None
    vel_ned: np.ndarray | None = None
    use: np.ndarray | None = None
    platform: str = "auto"
    platform_how: str = ""
    time_info: dict = field(default_factory=dict)
    t0: float = 0.0
    vel_lag_s: float = 0.0  # how late the fixes' reported velocities are [s]
    truth_fixes: GnssFixes | None = None
    along: AlongTrackSeries | None = None
    # a raw-measurement log's satellites (pfnav.gnss.ranges.RangeMeasurements, ``t`` on the
    # run clock): what a tightly coupled run takes
    ranges: object = None
    # GPST [s] the outage windows count from: the first fix of all satellites (a raw log's
    # fixes inside a window at the start are gone before the windows are counted again)
    t_first_fix: float | None = None


@dataclass
class FusionRun:
    """Everything an along-track filter run produced, for scoring, the table and the paper's
    figures: the filter's result (run clock, s), the fixes it was offered (``gnss_t`` s,
    ``gnss_d`` m along the track) and which it kept, the outage windows, the summary, and the
    truth where there was one."""

    result: FilterResult
    gnss_t: np.ndarray
    gnss_d: np.ndarray
    gnss_kept: np.ndarray
    outages: list[Outage]
    summary: dict
    truth: dict[str, np.ndarray] | None = None
    truth_gnss_d: np.ndarray | None = None
    smoothed: FilterResult | None = None  # the smoother's, at the same times
    # a sensor log's: the position put on the map is the distance along the fixes' track
    # (FilterResult.track_mean), not d (see pfnav.models.along_track.track_share); it is
    # also the one scored, with the σ of the fixes' own integration error added where the
    # truth does not share it (truth_on_track: start_along_track.truth_shares_fixes)
    on_track: bool = False
    truth_on_track: bool = False
    track_rw_density: float = 0.0  # the fixes' integrated distance's random walk [m/√s]
    # each fix's NIS against the filter and the σ factor it was used with (NaN: never
    # offered to the filter, or a filter without the monitor), aligned with gnss_t
    fix_nis: np.ndarray | None = None
    fix_sigma_factor: np.ndarray | None = None

    def mapped(self, res: FilterResult | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The along-track position [m] put on the map, and its σ [m], of ``res`` (the
        forward result by default): the distance along the fixes' track on a sensor log
        (when the filter gives it), else the state d."""
        res = self.result if res is None else res
        if self.on_track and res.track_mean.size == res.t.size:
            return res.track_mean, res.track_std
        return res.mean[:, 0], res.std[:, 0]

    def position(self, res: FilterResult | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The along-track position [m] scored against the truth, and its σ [m], of ``res``:
        the one put on the map (:meth:`mapped`). Where that is the distance along the
        fixes' track and the truth does not share the fixes' integration error (an
        independent reference), the track's own random walk since the first fix is an
        error the truth does not have, and the σ adds its variance q²·(t − t₀)
        (``track_rw_density`` q [m/√s]): the filter knows d + e, not how far the fixes'
        integral has drifted from the path's length (the IMU, a consumer's especially,
        tells it little of that)."""
        res = self.result if res is None else res
        pos, sd = self.mapped(res)
        if self.on_track and not self.truth_on_track and self.track_rw_density > 0.0:
            if res.track_mean.size == res.t.size:
                since = np.maximum(res.t - float(self.gnss_t[0]), 0.0)
                sd = np.sqrt(sd**2 + self.track_rw_density**2 * since)
        return pos, sd


@dataclass
class Fixes3D:
    """GNSS fixes for the 3-D filters: time [s, run clock], antenna llh (rad, rad, m), NED
    velocity [m/s] (NaN: none), NED sigmas [m] and [m/s] (NaN: none reported)."""

    t: np.ndarray
    llh: np.ndarray
    vel_ned: np.ndarray
    std_ned: np.ndarray
    vel_std_ned: np.ndarray
    vel_lag_s: float = 0.0  # the velocities are the vehicle's this long before their time


@dataclass
class InsSolution:
    """What a 3-D filter run produced, at the output times ``t`` [s, run clock]: position llh
    (rad, rad, m), NED velocity [m/s], roll/pitch/yaw [rad], the accelerometer [m/s²] and gyro
    [rad/s] biases (FRD), the error states' standard deviations, the ESS, the kernel's counts,
    the IMU sample it started at, how it started, the estimated residual IMU time offset
    [s] where that was a state, and the north–east position covariance [m²] (with the
    north and east σ, the 2-D 95 % region of :func:`pfnav.pipeline.score.inside_95_h`)."""

    t: np.ndarray
    llh: np.ndarray
    vel_ned: np.ndarray
    rpy: np.ndarray
    bias_acc: np.ndarray
    bias_gyro: np.ndarray
    std: np.ndarray  # (K, 15+): the error states' standard deviations
    ess: np.ndarray
    counts: dict
    start_index: int
    info: dict = field(default_factory=dict)
    time_offset: np.ndarray | None = None
    smoothed: InsSolution | None = None  # the EKF's RTS-smoothed solution, same times
    cov_ne: np.ndarray | None = None  # (K,): the north–east position covariance [m²]
    # (K, N_KINDS): each aiding kind's learnt σ factor √λ̂ (models.strapdown.KIND_NAMES)
    sigma_factor: np.ndarray | None = None
    # (K, N_KINDS, 2): each kind's NIS and rows since the previous output (the monitor's)
    nis: np.ndarray | None = None
    # (3,): the antenna's lever arm the filter used (FRD, m): the point the fixes, and a truth
    # made of fixes, describe is the IMU's position plus C·l (the scores compare that point)
    lever_arm_frd_m: np.ndarray | None = None
    # (K, S): a tightly coupled bank's share of navigators (weighted) holding each satellite
    # of ``satellites`` in multipath (pfnav.filters.ins._raw_epoch); None: none carried
    multipath: np.ndarray | None = None
    # (K, S): a tightly coupled run's pseudorange weight per satellite of ``satellites``, as a
    # share of its full weight (the EKF's gate, the bank's belief; NaN: not measured)
    range_weight: np.ndarray | None = None
    satellites: list[str] | None = None
    # (K,): the IMU sample of each output (the smoother's index into the kernel's records)
    out_idx: np.ndarray | None = None


@dataclass
class GeoTrack:
    """A solution on the map, for the ``.pos``, GeoJSON and KML writers: GPST [s], latitude
    and longitude [deg], ellipsoidal height [m], ENU sigmas [m] (K, 3), optional ENU velocity
    and its sigmas [m/s]; the fixes' positions [deg] and the outage windows in GPST [s]."""

    t_gpst: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    h_m: np.ndarray
    std_enu_m: np.ndarray
    fix_lat_deg: np.ndarray
    fix_lon_deg: np.ndarray
    windows_gpst: list[tuple[float, float]]
    vel_enu_mps: np.ndarray | None = None
    vel_std_enu_mps: np.ndarray | None = None
    mode: str = ""


@dataclass
class Solution:
    """The one table every run ends in, whichever the model: the solution's columns (run time
    ``t`` [s] first; the model's states with their σ), the summary, the run clock's origin
    ``t0`` (GPST s; 0 for a simulated log), the track on the map (None for an along-track
    CSV), the outage windows on the run clock [s], the error against the truth at ``t``
    (along-track [m] or horizontal [m]; None without truth), and the model's own filter
    result (:class:`FusionRun` or :class:`InsSolution`) for its figures."""

    model: str
    columns: dict[str, np.ndarray]
    summary: dict
    t0: float = 0.0
    track: GeoTrack | None = None
    windows: list[tuple[float, float]] = field(default_factory=list)
    error: np.ndarray | None = None
    result: FusionRun | InsSolution | None = None
    # the σ [m] the error is scored against, where it is not a column's (the 1-D model's
    # position on the track against an independent truth: FusionRun.position)
    error_std: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    smoothed: Solution | None = None  # the same table from the smoother, when asked for
