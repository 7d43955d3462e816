"""Configuration: one validated TOML file, every parameter with its unit.

``pfnav config`` prints the defaults; ``--config FILE.toml`` overrides any of them. A wrong key
or value is a :class:`ConfigError` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)


class ConfigError(ValueError):
    """A configuration file that cannot be read or does not validate."""


class DefaultWarning(UserWarning):
    """A setting the files cannot give and the configuration leaves unset, taken as a default
    that matters (the command line shows it as one line: ``pfnav: warning: ...``)."""


class _Section(BaseModel):
    # no NaN or infinity anywhere: every setting is a finite number
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


# the longest simulated drive: six hours at 100 Hz is two million samples (a few hundred MB
# for the 3-D drive); longer is a mistake, not a study
MAX_SIM_S = 6 * 3600.0

# a vector of the three axes of a frame (FRD, NED, ...), finite
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
# three column indices of a CSV
Columns3 = Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=3, max_length=3)]


def _check_axes(spec: str) -> str:
    parts = [p.strip().lower() for p in spec.split(",")]
    axes = [p.lstrip("+-") for p in parts]
    if (
        len(parts) != 3
        or sorted(axes) != ["x", "y", "z"]
        or any(p[:1] not in "+-xyz" or len(p) > 2 for p in parts)
    ):
        raise ValueError(f"{spec!r}: each of x, y, z once with an optional sign, e.g. '-x,+y,-z'")
    return spec


AxisMap = Annotated[str, AfterValidator(_check_axes)]


class SimulationConfig(_Section):
    """The simulated drive and its MTi-G-like sensors (``pfnav simulate``)."""

    duration_s: float = Field(150.0, ge=20.0, le=MAX_SIM_S, description="drive length [s]")
    imu_rate_hz: float = Field(100.0, gt=0, description="accelerometer sample rate [Hz]")
    gnss_rate_hz: float = Field(4.0, gt=0, description="GPS fix rate [Hz]")
    gnss_offset_s: float = Field(
        0.0137, ge=0, description="first GPS epoch, on its own clock (between IMU samples) [s]"
    )
    max_speed_mps: float = Field(15.0, gt=0, description="highest cruise speed [m/s]")
    acc_noise_density: float = Field(
        0.002, ge=0, description="accelerometer white noise [m/s^2/sqrt(Hz)]"
    )
    bias_turn_on: float = Field(0.1, ge=0, description="turn-on bias, uniform in +-this [m/s^2]")
    bias_sigma: float = Field(0.02, ge=0, description="in-run Gauss-Markov bias sigma [m/s^2]")
    bias_tau_s: float = Field(200.0, gt=0, description="in-run bias correlation time [s]")
    scale_turn_on: float = Field(
        0.03, ge=0, description="turn-on scale-factor error, uniform in +-this [1]"
    )
    scale_sigma: float = Field(0.002, ge=0, description="scale-factor Gauss-Markov sigma [1]")
    scale_tau_s: float = Field(500.0, gt=0, description="scale-factor correlation time [s]")
    gnss_gm_sigma_m: float = Field(2.0, ge=0, description="GPS Gauss-Markov error sigma [m]")
    gnss_gm_tau_s: float = Field(30.0, gt=0, description="GPS error correlation time [s]")
    gnss_white_sigma_m: float = Field(0.5, ge=0, description="GPS white error sigma [m]")
    gnss_outlier_prob: float = Field(
        0.0, ge=0, lt=1, description="probability that a fix is an outlier [1]"
    )
    gnss_outlier_sigma_m: float = Field(
        30.0, ge=0, description="sigma of an outlier's extra error [m]"
    )
    accel_time_scale: float = Field(
        1.0, gt=0, description="duration of speed changes, x default (0.5: twice as hard)"
    )


class Simulation3DConfig(_Section):
    """The simulated 3-D drive (turns, hills, stops) with an MTi-G-like IMU and GPS.

    ``pfnav simulate --model strapdown`` writes it as a user's logs."""

    duration_s: float = Field(240.0, ge=60.0, le=MAX_SIM_S, description="drive length [s]")
    static_s: float = Field(20.0, ge=0.0, description="standstill at the start [s]")
    imu_rate_hz: float = Field(100.0, gt=0, description="IMU sample rate [Hz]")
    gnss_rate_hz: float = Field(4.0, gt=0, description="GPS fix rate [Hz]")
    # where and when the simulated drive starts: any place and time will do (latitude sets
    # gravity and the Earth rate's split); these are drive0708's start (Boulder, CO, 1600 m,
    # 2025-07-08), so that a simulated and the shared real log share a map and a time base
    start_gpst_s: float = Field(
        1435952058.0, ge=0, description="GPS time of the first sample [s since 1980-01-06]"
    )
    origin_lat_deg: float = Field(40.097, ge=-89, le=89, description="start latitude [deg]")
    origin_lon_deg: float = Field(-105.147, description="start longitude [deg]")
    origin_h_m: float = Field(1600.0, description="start ellipsoidal height [m]")
    max_speed_mps: float = Field(15.0, gt=0, description="highest cruise speed [m/s]")
    max_lateral_acc: float = Field(2.5, gt=0, description="highest centripetal acc. [m/s^2]")
    max_grade_deg: float = Field(5.0, ge=0, description="steepest road grade [deg]")
    stops: int = Field(1, ge=0, description="stops during the drive (besides start and end)")
    max_yaw_rate_dps: float = Field(20.0, gt=0, description="fastest turn [deg/s]")
    max_turn_deg: float = Field(120.0, gt=0, description="largest heading change of a turn [deg]")
    step_hz: float = Field(
        0.0, ge=0, description="a walker's step frequency (0: a vehicle, no steps) [Hz]"
    )
    step_bob_acc: float = Field(1.5, ge=0, description="vertical step acceleration [m/s^2]")
    step_surge_acc: float = Field(0.8, ge=0, description="forward step acceleration [m/s^2]")
    step_sway_deg: float = Field(
        3.0, ge=0, description="roll (half the step rate) and pitch sway of a carried sensor [deg]"
    )
    roll_per_lateral_acc_deg: float = Field(
        0.6, ge=0, description="body roll outward per m/s^2 of centripetal acc. [deg]"
    )
    pitch_per_acc_deg: float = Field(
        0.3, ge=0, description="body pitch (nose up) per m/s^2 of forward acc. [deg]"
    )
    mount_rpy_deg: Vector3 = Field(
        [0.0, 0.0, 0.0], description="IMU axes in the vehicle frame: roll, pitch, yaw [deg]"
    )
    lever_arm_frd_m: Vector3 = Field(
        [0.3, 0.0, -1.0], description="GNSS antenna from the IMU, vehicle FRD [m]"
    )
    acc_noise_density: float = Field(
        0.002, ge=0, description="accelerometer white noise [m/s^2/sqrt(Hz)]"
    )
    acc_bias_turn_on: float = Field(0.1, ge=0, description="turn-on bias, uniform +- [m/s^2]")
    acc_bias_sigma: float = Field(0.02, ge=0, description="in-run GM bias sigma [m/s^2]")
    acc_bias_tau_s: float = Field(200.0, gt=0, description="in-run bias correlation time [s]")
    acc_scale_sigma: float = Field(0.0, ge=0, description="scale-factor error sigma [1]")
    gyro_noise_density_dps: float = Field(
        0.05, ge=0, description="gyro white noise [deg/s/sqrt(Hz)]"
    )
    gyro_bias_turn_on_dps: float = Field(
        1.0, ge=0, description="gyro turn-on bias, Gaussian sigma, constant [deg/s]"
    )
    gyro_bias_sigma_dps: float = Field(
        0.1, ge=0, description="gyro in-run bias: GM sigma about the turn-on value [deg/s]"
    )
    gyro_bias_tau_s: float = Field(1000.0, gt=0, description="gyro bias correlation time [s]")
    gyro_scale_sigma: float = Field(0.0, ge=0, description="gyro scale-factor sigma [1]")
    gnss_white_sigma_m: float = Field(0.5, ge=0, description="GPS white error per axis [m]")
    gnss_gm_sigma_m: float = Field(2.0, ge=0, description="GPS GM error per horiz. axis [m]")
    gnss_gm_tau_s: float = Field(30.0, gt=0, description="GPS error correlation time [s]")
    gnss_vertical_factor: float = Field(1.5, gt=0, description="vertical error / horizontal")
    gnss_vel_sigma_mps: float = Field(0.1, ge=0, description="GPS velocity white error [m/s]")


class ModelConfig(_Section):
    """The along-track model as the filter believes it (noises and prior).

    On a real log (``pfnav run`` with log formats) a value left unset is not this default
    but the log's: the accelerometer noise estimated from it (with the reduction's white
    error), the bias as the reduction's acceleration error the log shows (forward specific
    force less the fixes' d|v|/dt, a Gauss–Markov fit; ``REDUCTION_BIAS`` of
    ``pipeline.start_along_track`` when too few fixes show it), the GNSS wander capped at the
    fixes' reported sigma, the integrated speeds' random walk read from the log, the fixes'
    sigma scaled online (``gnss_sigma_adapt``); ``summary.json`` ``model_settings`` says
    which."""

    acc_noise_density: float = Field(
        0.002,
        gt=0,
        description="accelerometer white noise [m/s^2/sqrt(Hz)]; on a real log left unset, "
        "estimated from the log",
    )
    jerk_noise_density: float = Field(
        1.0, gt=0, description="random-walk density of the acceleration [m/s^3/sqrt(Hz)]"
    )
    velocity_noise_density: float = Field(
        0.05, ge=0, description="random-walk density added to the velocity [m/s/sqrt(s)]"
    )
    bias_sigma: float = Field(
        0.0447, ge=0, description="Gauss-Markov bias sigma [m/s^2] (see bias_tau_s)"
    )
    bias_tau_s: float = Field(
        1000.0,
        gt=0,
        description="bias correlation time [s] (beta = exp(-dt/tau)); one state holds the "
        "turn-on value too, so 5x the datasheet's 200 s, sigma scaled to keep its wander",
    )
    scale_model: Literal["gauss-markov", "random-walk"] = Field(
        "gauss-markov", description="scale-factor error process"
    )
    scale_sigma: float = Field(
        0.002,
        ge=0,
        description="scale factor: Gauss-Markov sigma [1], or random-walk density [1/sqrt(s)]",
    )
    scale_tau_s: float = Field(500.0, gt=0, description="scale-factor correlation time [s]")
    gnss_sigma_m: float = Field(
        0.5, gt=0, description="GPS white error sigma when a fix reports none [m]"
    )
    gnss_gm_sigma_m: float = Field(
        2.0, ge=0, description="GPS Gauss-Markov (slowly wandering) error sigma [m]; 0: white"
    )
    gnss_gm_tau_s: float = Field(30.0, gt=0, description="GPS error correlation time [s]")
    gnss_rw_density: float = Field(
        0.0,
        ge=0,
        description="> 0: the GPS error state is a random walk of this density, its sigma at "
        "the first fix gnss_gm_sigma_m (a distance integrated from speeds) [m/sqrt(s)]",
    )
    gnss_sigma_adapt: bool = Field(
        False,
        description="scale the fixes' sigma online from their innovations (variational "
        "Bayes, bounded to a factor 1/5..5; on by default on a sensor log)",
    )
    gnss_outlier_prob: float = Field(
        0.0, ge=0, lt=1, description="probability of a GPS outlier (mixture likelihood) [1]"
    )
    gnss_outlier_sigma_m: float = Field(
        30.0, gt=0, description="sigma of an outlier's extra GPS error [m]"
    )
    prior_d_mean: float | None = Field(
        None, description="prior position mean [m]; unset: the first GPS fix"
    )
    prior_d_sigma: float = Field(3.0, gt=0, description="prior position sigma [m]")
    prior_v_mean: float | None = Field(
        None, description="prior velocity mean [m/s]; unset: slope of the first fixes"
    )
    prior_v_sigma: float = Field(1.0, gt=0, description="prior velocity sigma [m/s]")
    prior_a_sigma: float = Field(1.0, gt=0, description="prior acceleration sigma [m/s^2]")
    prior_bias_low: float = Field(-0.1, description="prior bias, uniform from [m/s^2]")
    prior_bias_high: float = Field(0.1, description="prior bias, uniform to [m/s^2]")
    prior_scale_low: float = Field(-0.03, description="prior scale factor, uniform from [1]")
    prior_scale_high: float = Field(0.03, description="prior scale factor, uniform to [1]")

    @model_validator(mode="after")
    def _intervals(self) -> ModelConfig:
        if self.prior_bias_low >= self.prior_bias_high:
            raise ValueError("prior_bias_low must be below prior_bias_high")
        if self.prior_scale_low >= self.prior_scale_high:
            raise ValueError("prior_scale_low must be below prior_scale_high")
        return self


# a lever arm not given on a walker: the receiver and the IMU in one hand or one device (a
# phone, a handheld unit) are within a hand's span of each other [m]
PEDESTRIAN_LEVER_SIGMA_M = 0.1


class StrapdownConfig(_Section):
    """The 3-D strapdown model and its aiding (--model strapdown); angles in degrees.

    Everything is converted to SI units (radians) before a kernel sees it."""

    acc_noise_density: float = Field(
        0.002,
        gt=0,
        description="accelerometer white noise [m/s^2/sqrt(Hz)]; on a real log left unset, "
        "estimated from the log (pfnav.sensors.noise)",
    )
    gyro_noise_density_dps: float = Field(
        0.05,
        gt=0,
        description="gyro noise [deg/s/sqrt(Hz)]; on a real log left unset, estimated",
    )
    acc_bias_sigma: float = Field(0.1, gt=0, description="accelerometer bias GM sigma [m/s^2]")
    acc_bias_tau_s: float = Field(1000.0, gt=0, description="accelerometer bias GM time [s]")
    gyro_bias_sigma_dps: float = Field(
        0.1, gt=0, description="gyro in-run bias GM sigma (its wander while running) [deg/s]"
    )
    gyro_bias_turn_on_dps: float = Field(
        1.0,
        gt=0,
        description="gyro bias sigma at turn-on: the prior when no standstill gives it [deg/s]",
    )
    gyro_bias_tau_s: float = Field(1000.0, gt=0, description="gyro bias GM time [s]")
    scale_factors: bool = Field(False, description="21 states: estimate scale factors too")
    acc_scale_sigma: float = Field(0.01, gt=0, description="accelerometer scale sigma [1]")
    gyro_scale_sigma: float = Field(0.01, gt=0, description="gyro scale sigma [1]")
    scale_tau_s: float = Field(1000.0, gt=0, description="scale-factor GM time [s]")
    lever_arm_frd_m: Vector3 = Field(
        [0.0, 0.0, 0.0],
        description="GNSS antenna from the IMU, vehicle FRD [m]; unset: not given, taken as 0 "
        "with lever_arm_sigma_m per axis (one warning; summary.json lever_arm says so)",
    )
    # not given, the antenna is taken at the IMU with this doubt per axis: a consumer install
    # (an IMU in the cabin or on the dash, the antenna on the roof or the windscreen, a
    # handheld pair) puts them within about half a metre of each other, a car's roof's
    # half-width; 0.3 m per axis is 0.5 m in 3-D
    lever_arm_sigma_m: float = Field(
        0.3,
        ge=0,
        description="sigma per axis of the lever arm when lever_arm_frd_m is not given [m]",
    )
    estimate_time_offset: bool = Field(
        False, description="estimate the IMU's time offset to the fixes as a state"
    )
    time_offset_sigma_s: float = Field(
        0.05, gt=0, description="prior sigma of the residual IMU time offset [s]"
    )
    time_offset_rw: float = Field(
        1e-4, ge=0, description="random walk of the IMU time offset [s/sqrt(s)]"
    )
    gnss_gm_sigma_m: float = Field(
        2.0, ge=0, description="GNSS Gauss-Markov error per horizontal axis (0: white) [m]"
    )
    gnss_gm_tau_s: float = Field(30.0, gt=0, description="GNSS error correlation time [s]")
    gnss_gm_vertical_factor: float = Field(
        1.5, gt=0, description="vertical GNSS error sigma / horizontal"
    )
    gnss_sigma_m: float = Field(2.5, gt=0, description="fix sigma when none is reported [m]")
    gnss_vel_sigma_mps: float = Field(
        0.1, gt=0, description="fix velocity sigma when none is reported [m/s]"
    )
    gnss_sigma_floor_m: float = Field(0.05, ge=0, description="least fix sigma used [m]")
    gnss_velocity: bool = Field(True, description="use the fixes' velocities")
    gnss_gate: float = Field(
        30.0, gt=0, description="chi-square gate on a fix's 3-D position innovation"
    )
    gnss_gate_release: int = Field(8, ge=1, description="accept after this many rejections")
    adaptive_noise: bool = Field(
        True,
        description="learn each aiding kind's noise scale online (variational Bayes): the "
        "declared sigmas are the prior",
    )
    adapt_window_s: float = Field(
        60.0, gt=0, description="the noise scales' memory: forgotten over this time [s]"
    )
    adapt_prior_updates: float = Field(
        3.0, gt=0, description="the prior scale 1's weight, in updates' worth"
    )
    adapt_max_sigma_factor: float = Field(
        5.0, ge=1, description="a learnt sigma stays within 1/this..this times the declared"
    )
    platform: Literal["auto", "vehicle", "pedestrian"] = Field(
        "auto",
        description="vehicle: non-holonomic constraint; pedestrian: a carried sensor's "
        "looser one (walking_sigma_mps); auto: told from the speed and the steps",
    )
    walking_sigma_mps: float = Field(
        0.5,
        gt=0,
        description="pedestrian: sideways/vertical velocity sigma of the carried sensor [m/s]",
    )
    nhc: bool = Field(True, description="vehicle: non-holonomic constraint while moving")
    nhc_sigma_mps: float = Field(0.1, gt=0, description="sideways/vertical velocity sigma [m/s]")
    nhc_rate_hz: float = Field(10.0, gt=0, description="NHC update rate [Hz]")
    nhc_lever_arm_frd_m: Vector3 = Field(
        [0.0, 0.0, 0.0], description="the point with no sideways slip (rear axle), from the IMU [m]"
    )
    # a car's no-slip point (its rear axle) lies 1-1.5 m behind an IMU mounted mid-car and is
    # rarely measured: 1 m of doubt about it is 1 m x the yaw rate of sideways velocity at
    # the IMU in a turn (a geometric figure, not one fitted to a log)
    nhc_turn_sigma_m: float = Field(
        1.0, ge=0, description="NHC sigma grows by this x yaw rate (the point is uncertain) [m]"
    )
    nhc_min_speed_mps: float = Field(1.0, ge=0, description="NHC only above this speed [m/s]")
    zupt: bool = Field(True, description="zero-velocity and zero-rate updates while static")
    zupt_sigma_mps: float = Field(0.02, gt=0, description="ZUPT sigma [m/s]")
    zaru_sigma_dps: float = Field(0.05, gt=0, description="ZARU sigma of the mean rate [deg/s]")
    zupt_rate_hz: float = Field(10.0, gt=0, description="ZUPT/ZARU update rate [Hz]")
    zupt_max_speed_mps: float = Field(
        1.0, gt=0, description="ZUPT only while the filter's own speed is below this [m/s]"
    )
    static_window_s: float = Field(1.0, gt=0, description="static detector window [s]")
    static_acc_std: float = Field(
        0.05, gt=0, description="static: |f| moving std below this [m/s^2]"
    )
    static_gyro_std_dps: float = Field(
        1.5, gt=0, description="static: |w| moving std below this [deg/s]"
    )
    align_static_speed_mps: float = Field(
        0.2, gt=0, description="alignment: the fixes say the vehicle stands below this [m/s]"
    )
    align_speed_mps: float = Field(
        0.5,
        gt=0,
        description="start at the first fix this fast whose course is known to "
        "init_heading_sigma_deg (velocity sigma / speed) [m/s]",
    )
    init_vel_sigma_mps: float = Field(0.3, gt=0, description="initial velocity sigma [m/s]")
    init_tilt_sigma_deg: float = Field(1.0, gt=0, description="initial roll/pitch sigma [deg]")
    init_heading_sigma_deg: float = Field(5.0, gt=0, description="initial heading sigma [deg]")
    init_gyro_bias_sigma_dps: float = Field(
        0.1, gt=0, description="gyro bias sigma after a static start [deg/s]"
    )
    rbpf_heading_spread_deg: float = Field(
        10.0, ge=0, description="RBPF: spread of the particles' initial headings [deg]"
    )
    rbpf_heading_sigma_deg: float = Field(
        2.0, gt=0, description="RBPF: each particle's own heading sigma at the start [deg]"
    )
    rbpf_heading_jitter_deg: float = Field(
        0.0, ge=0, description="RBPF: floor of the heading jitter after a resampling [deg]"
    )
    output_rate_hz: float = Field(
        20.0, ge=0, description="solution output rate (0: every IMU sample) [Hz]"
    )
    covariance_rate_hz: float = Field(
        20.0, gt=0, description="covariance propagation rate (and before every update) [Hz]"
    )

    def lever_arm(self) -> dict:
        """The antenna's lever arm the run takes and where it came from: the config's (sigma
        0), or not given: 0 with ``lever_arm_sigma_m`` per axis."""
        if "lever_arm_frd_m" in self.model_fields_set:
            return {"value_frd_m": list(self.lever_arm_frd_m), "sigma_m": 0.0, "source": "config"}
        return {
            "value_frd_m": [0.0, 0.0, 0.0],
            "sigma_m": self.lever_arm_sigma_m,
            "source": "not given: 0 ± σ",
        }


class FilterConfig(_Section):
    """Which filter runs, and how."""

    method: Literal["pf", "rbpf", "ekf", "ukf"] = Field(
        "pf",
        description="the filter, as --filter: along the track pf (particle filter), rbpf "
        "(particles over S, Kalman for the rest), ekf, ukf; in 3-D ekf or rbpf (a bank of "
        "EKFs); pf or ukf on a 6-axis log run the along-track model",
    )
    gnss_gate: float = Field(
        0.0,
        ge=0,
        description="EKF/UKF: reject fixes whose normalised innovation^2 exceeds this; 0: off",
    )
    gnss_gate_release: int = Field(
        8,
        ge=1,
        description="take a fix anyway after this many rejections (EKF/UKF gate; PF outliers)",
    )
    particles: int = Field(100, ge=1, description="number of particles N")
    max_runtime_h: float = Field(
        0.5,
        gt=0,
        description="refuse an along-track pf/rbpf whose particles would take longer than this "
        "on one core [h] (estimated from the log's size before any work)",
    )
    position: Literal["marginalised", "sampled"] = Field(
        "marginalised",
        description="pf: position/velocity as Kalman means per particle, or sampled (the paper)",
    )
    proposal: Literal["optimal", "prior"] = Field(
        "optimal", description="optimal: exact draw of a given gamma; prior: the paper's bootstrap"
    )
    acceleration_draws: Literal["common", "independent"] = Field(
        "common", description="optimal proposal: one acceleration draw for all particles, or each"
    )
    resampler: Literal["systematic", "stratified", "multinomial", "residual"] = Field(
        "systematic", description="resampling scheme"
    )
    resample: Literal["always", "ess"] = Field(
        "ess", description="resample every step, or when ESS < ess_threshold * N"
    )
    ess_threshold: float = Field(0.5, gt=0, le=1, description="ESS threshold, fraction of N")
    roughening: float = Field(
        0.2,
        ge=0,
        description="Gordon's roughening K: jitter sigma = K * range * N^(-1/d), d the sampled"
        " columns (pf 3, or 5 with position = sampled; rbpf 1); 0: no roughening [1]",
    )
    roughening_preserve_variance: bool = Field(
        True,
        description="Liu-West kernel shrinkage instead of Gordon's jitter: keeps the cloud's"
        " weighted mean and covariance (roughening > 0 switches it on)",
    )
    roughening_discount: float = Field(
        0.96,
        gt=1 / 3,
        le=1,
        description="Liu-West discount delta: shrinkage a = (3 delta - 1)/(2 delta), jitter"
        " h^2 = 1 - a^2 [1]",
    )
    monitor_fixes: int = Field(
        5, ge=0, description="pf: fixes whose NIS the divergence monitor sums; 0: off"
    )
    gross_fixes: list[Literal["pf", "rbpf", "ekf", "ukf"]] = Field(
        ["pf"],
        description="1-D filters that reject a gross fix (NIS beyond the monitor's limit) and "
        "re-seed on a run of them on one track; the PF by default: the others' sigma on a "
        "real log is too small for a 6-sigma rule (drive0708 RTK: 195 fixes rejected)",
    )
    monitor_false_alarm: float = Field(
        1e-6, gt=0, lt=1, description="pf: chance a consistent cloud trips the monitor per run"
    )
    seed: int = Field(
        0, ge=0, description="seed of the filter's random stream (and of --gnss-degrade's noise)"
    )
    snapshots_s: list[Annotated[float, Field(ge=0)]] = Field(
        [40.0, 60.0, 80.0], description="times whose particle cloud is kept for fig. 1 [s]"
    )


class ImuConfig(_Section):
    """How a real IMU log is read, timed and mounted (pfnav run on logs)."""

    format: Literal["auto", "pfnav-csv", "csv-timetag", "generic-csv", "xsens", "ubx-esf"] = Field(
        "auto", description="auto: from the content (a .tag file beside a headerless CSV)"
    )
    acc_columns: Columns3 = Field([0, 1, 2], description="columns of the specific force x, y, z")
    gyro_columns: Columns3 = Field([3, 4, 5], description="columns of the angular rate x, y, z")
    counter_column: int = Field(6, ge=0, description="column of the sample counter")
    acc_unit: Literal["g", "m/s^2"] = Field("m/s^2", description="unit of the specific force")
    gyro_unit: Literal["deg/s", "rad/s"] = Field("rad/s", description="unit of the angular rate")
    counter_unit_s: float = Field(0.001, gt=0, description="one counter step [s]")
    timetag_eol_bytes: int = Field(
        2, ge=1, le=2, description="line-end bytes the time tags counted (2: CRLF) [bytes]"
    )
    axes: AxisMap = Field(
        "+x,+y,+z", description="body forward, right, down as signed sensor axes, e.g. -x,+y,-z"
    )
    max_gap_s: float = Field(
        1.0, gt=0, description="the longest silence of the IMU the filters bridge [s]"
    )
    mount_roll_deg: float | None = Field(
        None, description="unset: estimated in motion against the GNSS acceleration [deg]"
    )
    mount_pitch_deg: float | None = Field(
        None, description="unset: estimated in motion against the GNSS acceleration [deg]"
    )
    mount_yaw_deg: float | None = Field(
        None, description="unset: estimated in motion against the GNSS acceleration [deg]"
    )
    time_offset_s: float = Field(0.0, description="added to the IMU time stamps [s]")
    estimate_time_offset: bool = Field(
        True,
        description="line the gyro's yaw up with the GNSS course (or, with too few turns, the "
        "specific force with the fixes' speed changes) and add the offset found (within "
        "+-0.5 s) to the IMU time stamps",
    )
    csv_columns: list[str] = Field(
        ["t", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"],
        min_length=7,
        max_length=7,
        description="generic CSV: the file's names for t, acc x/y/z, gyro x/y/z",
    )
    csv_time_unit_s: float = Field(
        1.0, gt=0, description="generic CSV: one unit of its time column [s]"
    )
    csv_time_origin_gpst_s: float = Field(
        0.0, description="generic CSV: GPST of its time zero [s since 1980-01-06]"
    )


class GnssConfig(_Section):
    """How real GNSS fixes are read and reduced to the along-track position."""

    format: Literal[
        "auto", "pfnav-csv", "rtklib", "nmea", "ubx", "xsens", "ubx-raw", "rinex-obs"
    ] = Field(
        "auto",
        description="file format; ubx-raw / rinex-obs: the raw measurements (RXM-RAWX, "
        "RINEX 3 observations): single-point fixes, or with --coupling tight each "
        "satellite's pseudorange and Doppler",
    )
    nav: str | None = Field(
        None,
        description="a RINEX navigation file (or a u-blox log's RXM-SFRBX) for raw "
        "measurements; unset: a u-blox log's own navigation messages",
    )
    max_quality: int = Field(
        5, ge=1, description="keep fixes with RTKLIB Q <= this (1 fix, 2 float, 5 single)"
    )
    velocity_lag_s: float | None = Field(
        None,
        ge=0,
        le=1,
        description="how late the fixes' reported velocities are against their positions "
        "[s]; unset: estimated from the fixes (0 when they carry none)",
    )
    use_reported_std: bool = Field(
        True, description="use the fixes' own sigmas for the white part of the GNSS error"
    )
    smoothing_s: float = Field(
        3.0, gt=0, description="track smoothing when fixes carry no velocity [s]"
    )
    max_speed_mps: float = Field(
        150.0,
        gt=0,
        description="a fix that only this speed or more reaches from both neighbours is a "
        "jump, skipped (faster than cars and walkers; raise it for aircraft) [m/s]",
    )


class AllanConfig(_Section):
    """The sensor's noise at rest (``pfnav allan``): floors under what a run estimates.

    A sensor at rest shows its own noise; moving, a car's vibration or a hand's sway adds
    10–100 times that, and a run estimates the moving level from the log. The noise at rest
    is the least a moving log can have: the level estimated is never taken below it."""

    acc_noise_density: float = Field(
        0.0,
        ge=0,
        description="accelerometer white noise at rest: the least noise density a run "
        "takes [m/s^2/sqrt(Hz)]; 0: none",
    )
    gyro_noise_density_dps: float = Field(
        0.0,
        ge=0,
        description="gyro white noise at rest: the least gyro density a run takes "
        "[deg/s/sqrt(Hz)]; 0: none",
    )


class PfnavConfig(_Section):
    """The whole configuration."""

    imu: ImuConfig = ImuConfig()
    gnss: GnssConfig = GnssConfig()
    simulation: SimulationConfig = SimulationConfig()
    simulation3d: Simulation3DConfig = Simulation3DConfig()
    model: ModelConfig = ModelConfig()
    filter: FilterConfig = FilterConfig()
    strapdown: StrapdownConfig = StrapdownConfig()
    allan: AllanConfig = AllanConfig()


def _describe(err: ValidationError) -> str:
    first = err.errors()[0]
    loc = ".".join(str(p) for p in first["loc"])
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key" + _did_you_mean([str(p) for p in first["loc"]])
    return f"{loc}: {msg}" + (f" (got {first['input']!r})" if "input" in first else "")


def _did_you_mean(loc: list[str]) -> str:
    """'; did you mean [imu] acc_unit?' for a key (or a section) one typo away from a real
    one; '; particles is a key of [filter]: put it under [filter]' for a real key outside
    its section (at the top level, or in another); else nothing."""
    import difflib

    sections = PfnavConfig.model_fields
    key = loc[-1]
    homes = [
        name for name, f in sections.items()
        if hasattr(f.annotation, "model_fields") and key in f.annotation.model_fields
        and (len(loc) == 1 or name != loc[0])
    ]  # fmt: skip
    if homes and (len(loc) == 1 or len(loc) == 2):
        where = " or ".join(f"[{h}]" for h in homes)
        return f"; {key} is a key of {where}: put it under {where if len(homes) == 1 else 'one'}"
    if len(loc) == 1:
        near = difflib.get_close_matches(loc[0], list(sections), n=1, cutoff=0.6)
        return f"; did you mean [{near[0]}]?" if near else ""
    field = sections.get(loc[0])
    if field is None or not hasattr(field.annotation, "model_fields"):
        return ""
    near = difflib.get_close_matches(loc[1], list(field.annotation.model_fields), n=1, cutoff=0.6)
    return f"; did you mean [{loc[0]}] {near[0]}?" if near else ""


def load_config(
    path: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    options: dict[str, str] | None = None,
):
    """Read and validate a TOML configuration, defaults filling what it leaves out, then
    ``overrides`` (dotted keys); ``options`` names the command-line option each override
    came from, so that a bad value is blamed on the option the user typed."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        if p.is_dir():
            raise ConfigError(f"{p}: a folder, not a configuration file")
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError as e:
            raise ConfigError(f"{p}: no such file") from e
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"{p}: cannot read: {e}") from e
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: not valid TOML: {e}") from e
    for dotted, value in (overrides or {}).items():
        sec, key = dotted.split(".")
        data.setdefault(sec, {})[key] = value
    try:
        return PfnavConfig.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        dotted = ".".join(str(p) for p in first["loc"])
        if options and dotted in options and dotted in (overrides or {}):
            # the option as typed, and what it may be (the configuration key in brackets)
            msg = first["msg"].replace("Input should be", "should be")
            raise ConfigError(f"{options[dotted]} {overrides[dotted]}: {msg} ({dotted})") from e
        where = str(path) if path is not None else "configuration"
        raise ConfigError(f"{where}: {_describe(e)}") from e


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


# The values a real log gives where the configuration leaves them unset, and what gives them:
# ``dump_config`` writes them commented out unless a file set them, so that a template
# edited in two lines still has them estimated (written explicitly, each would override the
# log: drive0708's coverage 0.148 with every noise density the template's)
FROM_THE_LOG: dict[str, dict[str, str]] = {
    "model": {
        "acc_noise_density": "estimated from the log",
        "bias_sigma": "the along-track reduction's bias on a real log",
        "bias_tau_s": "the along-track reduction's bias on a real log",
        "prior_bias_low": "the along-track reduction's bias on a real log",
        "prior_bias_high": "the along-track reduction's bias on a real log",
        "gnss_gm_sigma_m": "capped at the fixes' reported sigma on a real log",
        "gnss_rw_density": "from the fixes' speed sigma when the distance is integrated",
        "gnss_sigma_adapt": "on for a sensor log: the fixes' sigma calibrated online",
    },
    "filter": {
        "method": "the 3-D model runs the ekf; the along-track model the rbpf on a sensor "
        "log, the pf on pfnav's CSVs",
    },
    "strapdown": {
        "acc_noise_density": "estimated from the log",
        "gyro_noise_density_dps": "estimated from the log",
        "lever_arm_frd_m": "not given: 0 with lever_arm_sigma_m per axis, and a warning",
        "lever_arm_sigma_m": "0.3 m, on a walker 0.1 m (PEDESTRIAN_LEVER_SIGMA_M)",
    },
}


def dump_config(cfg: PfnavConfig | None = None, only_set: bool = False) -> str:
    """The configuration as commented TOML: unset optional values, and the values a real log
    gives (:data:`FROM_THE_LOG`) where ``cfg`` does not set them, as comments saying so.
    Read back, it is the same configuration (``tests/test_config_template.py``).
    ``only_set``: only what ``cfg`` sets (a file's own settings), section by section."""
    cfg = cfg or PfnavConfig()
    lines = [
        "# pfnav configuration: every parameter with its unit. SI units throughout.",
        "# A commented value is unset: on a real log the log gives it (as its comment says);",
        "# uncomment it only to override what the log would give.",
        "",
    ]
    for sec_name, sec_field in PfnavConfig.model_fields.items():
        section = getattr(cfg, sec_name)
        if only_set and not section.model_fields_set:
            continue
        doc = (type(section).__doc__ or "").strip().splitlines()[0]
        lines.append(f"[{sec_name}]  # {doc}")
        for name, f in type(section).model_fields.items():
            value = getattr(section, name)
            if only_set and name not in section.model_fields_set:
                continue
            comment = f"  # {f.description}" if f.description else ""
            from_log = FROM_THE_LOG.get(sec_name, {}).get(name)
            if value is None:
                lines.append(f"# {name} ={comment}")
            elif from_log is not None and name not in section.model_fields_set:
                lines.append(
                    f"# {name} = {_toml_value(value)}  # unset: {from_log}; {f.description}"
                )
            else:
                lines.append(f"{name} = {_toml_value(value)}{comment}")
        lines.append("")
        del sec_field
    return "\n".join(lines)
