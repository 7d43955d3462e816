"""The strapdown INS/GNSS error-state model: what is estimated, for every 3-D filter.

The nominal state of one navigator is the strapdown solution of :mod:`pfnav.nav.mechanization`
(attitude ``q_nb``, NED velocity, geodetic position) plus the sensor-error estimates: the
accelerometer and gyro biases ``b_a`` [m/s²], ``b_g`` [rad/s] and, optionally, scale-factor errors
``s_a``, ``s_g`` [1], all in body FRD (the vehicle frame: the IMU mapped through its axes and
mount before it reaches the filter). The IMU is read as ``f̃ = (1 + s_a) f + b_a + η_a`` and
``ω̃ = (1 + s_g) ω + b_g + η_g``.

The **error state** (estimate minus truth; the attitude error ψ defined by
``C_est = (I − [ψ×]) C_true``, in NED) is, in this order::

    δp  NED position error                    m          0:3
    δv  NED velocity error                    m/s        3:6
    ψ   attitude error (NED)                  rad        6:9
    δb_a accelerometer bias error (FRD)       m/s²       9:12
    δb_g gyro bias error (FRD)                rad/s     12:15
    δs_a, δs_g scale-factor errors (FRD)      1         next 6  (with scale factors)
    δe  GNSS Gauss–Markov error (NED)         m         next 3  (with a GNSS GM error)
    δτ  IMU time-offset error                 s         last    (with the time offset)

so n − 15 = 6·[scale] + 3·[GNSS GM] + [τ], which tells each layout from its size
(:func:`has_scale_factors`, :func:`gnss_error_index`, :func:`time_offset_index`). The GNSS
error e is the slow part of a fix's error (multipath, atmosphere, a receiver's smoothing):
first-order Gauss–Markov per axis; the fix is predicted at p + C l + ê and its noise is then
only the white rest. The time
offset τ is how far the IMU's clock (after the configured offset) runs behind the fixes': the
filter's state at its time t is the vehicle's at t + τ. A fix at GNSS time t_g, processed at
the IMU sample t_k ≥ t_g, is therefore predicted at p − v·(t_k − t_g + τ); its row for δτ is
−v. Its velocity likewise, taken back a further τ with the nominal's acceleration a: v − a τ
(after the fix's own lag), row −a. τ is a random walk (the time tags already remove the
clock's rate); the state is opt-in (``estimate_time_offset``, off by default).

Its dynamics, linearised about the nominal (Groves 2013, §14.2.4, with this sign convention;
ω_co = 2ω_ie + ω_en, and the frame rates' own errors δω = J_v δv + J_p δp from the
estimate's velocity and position)::

    δṗ  = δv + (curvature terms, ~v/R: δṗ_N gains (v_N δp_D − v_D δp_N)/(R_N + h), …)
    δv̇  = [fⁿ×] ψ − C δb_a − C diag(f) δs_a − [ω_co×] δv + [v×] δω_co
          + (2g/R) δp_D ê_D + (∂g_N/∂h) δh ê_N
    ψ̇   = −[ω_in×] ψ + δω_in + C δb_g + C diag(ω) δs_g
    δḃ  = −δb/τ + w   (first-order Gauss–Markov biases and scale factors)

(the transport-rate and curvature couplings are ~v/R ≈ 3·10⁻⁶ s⁻¹ at 20 m/s; they are in
F, each tested against the mechanization; the radii's change with latitude is not.)
Discretised as Φ = I + F·Δt and a diagonal Q (the white noises' q·Δt, the Gauss–Markov
states' exact σ²(1 − e^(−2Δt/τ))) — *not* at every IMU sample: the kernel
(:func:`pfnav.filters.ins.ins_bank_run`) propagates P over stretches of
``1/covariance_rate_hz`` (20 Hz by default, and up to every update) with the stretch's mean
corrected rate and force, while the nominal is mechanized at every sample; a 100 Hz drive
propagated at 20 Hz ends within millimetres of the same drive propagated every sample
(``tests/test_ins.py``). The measurements, each predicted from the nominal and linearised as
rows H of ``δz = z_predicted − z_measured``:

- GNSS position of the antenna at lever arm l (FRD): p + C l, so H = [I, 0, [(C l)×], …]
  (the χ² gate tests these three rows only; a fix beyond it is not dropped: its rows are
  used with R inflated until the NIS meets the gate, and counted, until ``gate_release``
  refusals in a row take one at full weight — :func:`pfnav.filters.ins.gated_update`);
- GNSS velocity of the antenna: v + C (ω × l), H = [0, I, [(C(ω×l))×], 0, C[l×], …];
- the non-holonomic constraint: no sideways or vertical body velocity, ``(Cᵀ v)_{y,z} = 0``,
  H = Cᵀ[δv] − Cᵀ[v×]ψ rows;
- zero velocity (ZUPT) and zero angular rate (ZARU: ω̃ − b_g − Cᵀω_ie = 0, H = −I on δb_g)
  while the IMU says the vehicle stands.

After an update the error is fed back into the nominal (closed loop) and reset to zero.

Every filter — the error-state EKF, and the bank of such closed-loop EKFs resampled on their
likelihoods (``--filter rbpf``: a Gaussian-sum particle filter, not Rao-Blackwellised — see
:mod:`pfnav.filters.ins`) — uses these kernels and nothing else of the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pfnav.config import StrapdownConfig
from pfnav.nav.earth import (
    OMEGA_IE,
    earth_rate_ned,
    ecef_from_llh,
    ecef_from_ned_rotation,
    gravity_ned,
    radii,
    transport_rate_ned,
)
from pfnav.nav.mechanization import q_from_rotvec, q_mul, q_to_dcm

P_, V_, ATT, BA, BG, SA, SG = 0, 3, 6, 9, 12, 15, 18
STATE_NAMES_15 = (
    "dp_n dp_e dp_d dv_n dv_e dv_d psi_n psi_e psi_d ba_x ba_y ba_z bg_x bg_y bg_z".split()
)
STATE_NAMES_21 = STATE_NAMES_15 + "sa_x sa_y sa_z sg_x sg_y sg_z".split()

# the parameter vector of the compiled kernels
TH_ACC_ND = 0  # accelerometer white noise, m/s²/√Hz
TH_GYRO_ND = 1  # gyro white noise, rad/s/√Hz
TH_BA_SIGMA = 2  # m/s²
TH_BA_TAU = 3  # s
TH_BG_SIGMA = 4  # rad/s
TH_BG_TAU = 5  # s
TH_SA_SIGMA = 6  # 1
TH_SA_TAU = 7  # s
TH_SG_SIGMA = 8  # 1
TH_SG_TAU = 9  # s
TH_LEVER = 10  # 10:13 antenna lever arm, FRD, m
TH_NHC_SIGMA_Y = 13  # m/s
TH_NHC_SIGMA_Z = 14  # m/s
TH_ZUPT_SIGMA = 15  # m/s
TH_ZARU_SIGMA = 16  # rad/s
TH_GNSS_SIGMA = 17  # m, used when a fix reports no standard deviation
TH_GNSS_VEL_SIGMA = 18  # m/s, likewise
TH_GNSS_GATE = 19  # normalised innovation squared above which a fix is rejected
TH_NHC_LEVER = 20  # 20:23 the point the constraint holds at (rear axle), from the IMU, FRD, m
TH_NHC_TURN = 23  # m: the constraint's sigma grows by this × |ω_z| (the point is uncertain)
TH_TAU_RW = 24  # s/√s: random walk of the IMU time offset
TH_GNSS_GM_SIGMA = 25  # m, per horizontal axis (vertical × TH_GNSS_GM_VFACTOR)
TH_GNSS_GM_TAU = 26  # s
TH_GNSS_GM_VFACTOR = 27
TH_GNSS_VEL_LAG = 28  # s: how late the fixes' velocities are against their positions
TH_ADAPT_WINDOW = 29  # s: the noise scales' memory (forgetting e^(−Δt/T) towards the prior)
TH_ADAPT_PRIOR = 30  # the prior λ = 1's weight, in updates' worth
TH_ADAPT_MAX = 31  # the σ factor's bound: λ in [1/m², m²] (≤ 1: no adaptation)
TH_NHC_LEVER_V = 32  # 32:35 the point the vertical row holds at (a car: the same rear axle;
# a carried sensor: itself, its sideways point being a turn's, not a rigid body's)
TH_N_CLOCK = 35  # the receiver clock's error states (tight coupling; 0: none): k + 1
TH_CLOCK_PHASE_PSD = 36  # m²/s: the clock bias's white frequency noise (c² h₀/2)
TH_CLOCK_DRIFT_PSD = 37  # m²/s³: the clock drift's random walk (2π² c² h₋₂, and aging)
TH_ISB_RW = 38  # m/√s: the inter-system biases' random walk
TH_RAW_GATE = 39  # one pseudorange's or Doppler's NIS above which it is down-weighted
# the bank's per-satellite multipath indicator (pfnav.filters.ins._raw_epoch): how often a
# satellite enters multipath [1/s], how long it stays [s], and its σ factor while in it
TH_MP_RATE = 40
TH_MP_DURATION = 41
TH_MP_SIGMA_FACTOR = 42
# rad: the doubt of the mount's yaw (a causal start's, from its first seconds): a yaw error
# δ shows as v·δ of sideways velocity at forward speed v, so the sideways row's σ grows by it
TH_NHC_MOUNT_YAW = 43
N_THETA = 44
AUX_E = 0  # per-navigator extras: the GNSS error estimate (NED, 0:3) and the time offset (3)
AUX_TAU = 3
# the receiver clock's nominal (tight coupling): the first system's bias [m], the others'
# offsets from it [m], the drift [m/s] last, at AUX_CLK + (0 … k)
AUX_CLK = 4
MAX_SYSTEMS = 4
N_AUX = AUX_CLK + MAX_SYSTEMS + 1
# the aiding kinds whose noise scale λ (R_used = λ·R_declared) each navigator learns
KIND_POS_H, KIND_POS_V, KIND_VEL_H, KIND_VEL_V, KIND_NHC, KIND_ZUPT = 0, 1, 2, 3, 4, 5
KIND_PR, KIND_DOPPLER = 6, 7  # a satellite's pseudorange, its Doppler (tight coupling)
N_KINDS = 8
KIND_NAMES = (
    "gnss_pos_h", "gnss_pos_v", "gnss_vel_h", "gnss_vel_v", "nhc", "zupt", "pseudorange",
    "doppler",
)  # fmt: skip
# rows per update of each kind (a satellite's range or rate is one row of an epoch's several)
KIND_DOF = (2, 1, 2, 1, 2, 3, 1, 1)
AD_ALPHA, AD_BETA, AD_T = 0, 1, 2  # the inverse-gamma posterior (α, β), its last update's time
N_AD = 3
# a fix's rows as kinds: position N, E, D, then velocity N, E, D
GNSS_ROW_KINDS = np.array([KIND_POS_H, KIND_POS_H, KIND_POS_V, KIND_VEL_H, KIND_VEL_H, KIND_VEL_V])
# ZUPT's three velocity rows adapt; ZARU's three rate rows keep their σ (−1: no kind)
ZUPT_ROW_KINDS = np.array([KIND_ZUPT, KIND_ZUPT, KIND_ZUPT, -1, -1, -1])
NHC_ROW_KINDS = np.array([KIND_NHC, KIND_NHC])


@dataclass
class StrapdownModel:
    """Noise and aiding parameters of the error-state model (SI units)."""

    acc_noise_density: float = 0.002
    gyro_noise_density: float = math.radians(0.05)
    acc_bias_sigma: float = 0.1
    acc_bias_tau_s: float = 1000.0
    gyro_bias_sigma: float = math.radians(1.0)
    gyro_bias_tau_s: float = 1000.0
    scale_factors: bool = False
    acc_scale_sigma: float = 0.01
    acc_scale_tau_s: float = 1000.0
    gyro_scale_sigma: float = 0.01
    gyro_scale_tau_s: float = 1000.0
    lever_arm_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    nhc_sigma_y_mps: float = 0.1
    nhc_sigma_z_mps: float = 0.1
    zupt_sigma_mps: float = 0.02
    zaru_sigma: float = math.radians(0.1)
    gnss_sigma_m: float = 2.5
    gnss_vel_sigma_mps: float = 0.1
    gnss_gate: float = 30.0
    nhc_lever_arm_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    nhc_vertical_lever_frd_m: tuple[float, float, float] | None = None  # None: the same
    nhc_turn_sigma_m: float = 1.0
    time_offset: bool = False
    time_offset_rw: float = 1e-4
    gnss_gm_sigma_m: float = 0.0
    gnss_gm_tau_s: float = 30.0
    gnss_gm_vertical_factor: float = 1.5
    gnss_vel_lag_s: float = 0.0  # the fixes' velocities' lag (the read stage estimates it)
    adapt_window_s: float = 60.0
    adapt_prior_updates: float = 3.0
    adapt_max_sigma_factor: float = 5.0  # 1: the declared σ as they are, no adaptation
    # tight coupling: the receiver clock's states for this many systems (0: loose) and its
    # noise (the bias's white frequency noise a TCXO's order, Groves 2013 §9.1.2; the
    # drift's random walk the run reads from the log: pfnav.gnss.ranges.clock_noise)
    clock_systems: int = 0
    clock_phase_psd: float = 0.1
    clock_drift_psd: float = 1.0
    isb_rw: float = 0.01
    raw_gate: float = 16.0
    multipath_rate_hz: float = 0.01
    multipath_duration_s: float = 5.0
    multipath_sigma_factor: float = 10.0
    nhc_mount_yaw_sigma_rad: float = 0.0  # the mount's yaw doubt the NHC carries (TH_...)

    @classmethod
    def from_config(cls, c: StrapdownConfig) -> StrapdownModel:
        """The model a ``[strapdown]`` section describes, in SI units."""
        return cls(
            acc_noise_density=c.acc_noise_density,
            gyro_noise_density=math.radians(c.gyro_noise_density_dps),
            acc_bias_sigma=c.acc_bias_sigma,
            acc_bias_tau_s=c.acc_bias_tau_s,
            gyro_bias_sigma=math.radians(c.gyro_bias_sigma_dps),
            gyro_bias_tau_s=c.gyro_bias_tau_s,
            scale_factors=c.scale_factors,
            acc_scale_sigma=c.acc_scale_sigma,
            acc_scale_tau_s=c.scale_tau_s,
            gyro_scale_sigma=c.gyro_scale_sigma,
            gyro_scale_tau_s=c.scale_tau_s,
            lever_arm_frd_m=tuple(c.lever_arm_frd_m),
            nhc_sigma_y_mps=c.nhc_sigma_mps,
            nhc_sigma_z_mps=c.nhc_sigma_mps,
            zupt_sigma_mps=c.zupt_sigma_mps,
            zaru_sigma=math.radians(c.zaru_sigma_dps),
            gnss_sigma_m=c.gnss_sigma_m,
            gnss_vel_sigma_mps=c.gnss_vel_sigma_mps,
            gnss_gate=c.gnss_gate,
            nhc_lever_arm_frd_m=tuple(c.nhc_lever_arm_frd_m),
            nhc_turn_sigma_m=c.nhc_turn_sigma_m,
            time_offset=c.estimate_time_offset,
            time_offset_rw=c.time_offset_rw,
            gnss_gm_sigma_m=c.gnss_gm_sigma_m,
            gnss_gm_tau_s=c.gnss_gm_tau_s,
            gnss_gm_vertical_factor=c.gnss_gm_vertical_factor,
            adapt_window_s=c.adapt_window_s,
            adapt_prior_updates=c.adapt_prior_updates,
            adapt_max_sigma_factor=c.adapt_max_sigma_factor if c.adaptive_noise else 1.0,
        )

    @property
    def n_states(self) -> int:
        return (
            15
            + (6 if self.scale_factors else 0)
            + (3 if self.gnss_gm_sigma_m > 0 else 0)
            + (1 if self.time_offset else 0)
            + (self.clock_systems + 1 if self.clock_systems > 0 else 0)
        )

    @property
    def state_names(self) -> list[str]:
        names = list(STATE_NAMES_21 if self.scale_factors else STATE_NAMES_15)
        names += ["de_n", "de_e", "de_d"] if self.gnss_gm_sigma_m > 0 else []
        names += ["dtau"] if self.time_offset else []
        if self.clock_systems > 0:
            names += ["dclk"] + [f"disb_{i}" for i in range(1, self.clock_systems)] + ["ddrift"]
        return names

    def theta(self) -> np.ndarray:
        """The parameter vector the compiled kernels read."""
        th = np.zeros(N_THETA)
        th[TH_ACC_ND] = self.acc_noise_density
        th[TH_GYRO_ND] = self.gyro_noise_density
        th[TH_BA_SIGMA] = self.acc_bias_sigma
        th[TH_BA_TAU] = self.acc_bias_tau_s
        th[TH_BG_SIGMA] = self.gyro_bias_sigma
        th[TH_BG_TAU] = self.gyro_bias_tau_s
        th[TH_SA_SIGMA] = self.acc_scale_sigma
        th[TH_SA_TAU] = self.acc_scale_tau_s
        th[TH_SG_SIGMA] = self.gyro_scale_sigma
        th[TH_SG_TAU] = self.gyro_scale_tau_s
        th[TH_LEVER : TH_LEVER + 3] = self.lever_arm_frd_m
        th[TH_NHC_SIGMA_Y] = self.nhc_sigma_y_mps
        th[TH_NHC_SIGMA_Z] = self.nhc_sigma_z_mps
        th[TH_ZUPT_SIGMA] = self.zupt_sigma_mps
        th[TH_ZARU_SIGMA] = self.zaru_sigma
        th[TH_GNSS_SIGMA] = self.gnss_sigma_m
        th[TH_GNSS_VEL_SIGMA] = self.gnss_vel_sigma_mps
        th[TH_GNSS_GATE] = self.gnss_gate
        th[TH_NHC_LEVER : TH_NHC_LEVER + 3] = self.nhc_lever_arm_frd_m
        v_lever = self.nhc_vertical_lever_frd_m
        th[TH_NHC_LEVER_V : TH_NHC_LEVER_V + 3] = (
            self.nhc_lever_arm_frd_m if v_lever is None else v_lever
        )
        th[TH_NHC_TURN] = self.nhc_turn_sigma_m
        th[TH_TAU_RW] = self.time_offset_rw
        th[TH_GNSS_GM_SIGMA] = self.gnss_gm_sigma_m
        th[TH_GNSS_GM_TAU] = self.gnss_gm_tau_s
        th[TH_GNSS_GM_VFACTOR] = self.gnss_gm_vertical_factor
        th[TH_GNSS_VEL_LAG] = self.gnss_vel_lag_s
        th[TH_ADAPT_WINDOW] = self.adapt_window_s
        th[TH_ADAPT_PRIOR] = self.adapt_prior_updates
        th[TH_ADAPT_MAX] = self.adapt_max_sigma_factor
        if self.clock_systems > MAX_SYSTEMS:
            raise ValueError(f"at most {MAX_SYSTEMS} systems' clocks, not {self.clock_systems}")
        th[TH_N_CLOCK] = self.clock_systems + 1 if self.clock_systems > 0 else 0
        th[TH_CLOCK_PHASE_PSD] = self.clock_phase_psd
        th[TH_CLOCK_DRIFT_PSD] = self.clock_drift_psd
        th[TH_ISB_RW] = self.isb_rw
        th[TH_RAW_GATE] = self.raw_gate
        th[TH_MP_RATE] = self.multipath_rate_hz
        th[TH_MP_DURATION] = self.multipath_duration_s
        th[TH_MP_SIGMA_FACTOR] = self.multipath_sigma_factor
        th[TH_NHC_MOUNT_YAW] = self.nhc_mount_yaw_sigma_rad
        return th


@njit(cache=True)
def core_states(n: int, theta: np.ndarray) -> int:
    """The error states before the receiver clock's (which come last, their number in
    ``theta[TH_N_CLOCK]``): the size the layout functions below read (n itself when
    loosely coupled)."""
    return n - int(theta[TH_N_CLOCK])


@njit(cache=True)
def clock_index(n: int, theta: np.ndarray) -> int:
    """Index of the receiver clock's first error state (the first system's bias; then the
    other systems' offsets from it, the drift last), else −1."""
    return n - int(theta[TH_N_CLOCK]) if theta[TH_N_CLOCK] > 0 else -1


@njit(cache=True)
def has_scale_factors(n: int) -> bool:
    """Whether an error vector of ``n`` core states (:func:`core_states`) carries the six
    scale factors."""
    return n - 15 >= 6


@njit(cache=True)
def gnss_error_index(n: int) -> int:
    """Index of the first GNSS Gauss–Markov error state, else −1."""
    base = 21 if has_scale_factors(n) else 15
    return base if n - base >= 3 else -1


@njit(cache=True)
def time_offset_index(n: int) -> int:
    """Index of the time-offset error (the last), else −1."""
    base = 21 if has_scale_factors(n) else 15
    if n - base >= 3:
        base += 3
    return n - 1 if n - base == 1 else -1


# ---------------------------------------------------------------------------------------------
# compiled kernels


@njit(cache=True)
def corrected_imu(
    w_raw: np.ndarray, f_raw: np.ndarray, bg: np.ndarray, ba: np.ndarray, sg, sa, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """The IMU sample with the estimated errors removed: ω = (ω̃ − b_g)/(1 + s_g), likewise f."""
    w = np.empty(3)
    f = np.empty(3)
    for j in range(3):
        w[j] = w_raw[j] - bg[j]
        f[j] = f_raw[j] - ba[j]
        if has_scale_factors(n):
            w[j] /= 1.0 + sg[j]
            f[j] /= 1.0 + sa[j]
    return w, f


@njit(cache=True)
def error_transition(
    n: int,
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    w_b: np.ndarray,
    f_b: np.ndarray,
    dt: float,
    theta: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Φ (n, n) and the diagonal of Q (n,) over ``dt`` [s] about the nominal (``q``, ``vel``,
    ``llh``) with the corrected body rate ``w_b`` [rad/s] and specific force ``f_b`` [m/s²]
    (see the module notes for F; the kernel passes a stretch's mean rate and force); n is
    any of the layouts (15 + scale factors, GNSS error, time offset, receiver clock)."""
    nc = core_states(n, theta)
    c = q_to_dcm(q)
    lat, h = llh[0], llh[2]
    wie = earth_rate_ned(lat)
    wen = transport_rate_ned(lat, h, vel[0], vel[1])
    win = np.array([wie[0] + wen[0], wie[1] + wen[1], wie[2] + wen[2]])
    wco = np.array([2 * wie[0] + wen[0], 2 * wie[1] + wen[1], 2 * wie[2] + wen[2]])
    fn = c @ f_b
    r_n, r_e = radii(lat)
    g_d = gravity_ned(lat, h)[2]
    r_geo = math.sqrt(r_n * r_e) + h

    phi = np.eye(n)
    for i in range(3):
        phi[P_ + i, V_ + i] += dt
    # δv̇ = [fⁿ×]ψ − C δb_a − C diag(f) δs_a − [ω_co×]δv + (2g/R) δp_D
    phi[V_ + 0, ATT + 1] += -fn[2] * dt
    phi[V_ + 0, ATT + 2] += fn[1] * dt
    phi[V_ + 1, ATT + 0] += fn[2] * dt
    phi[V_ + 1, ATT + 2] += -fn[0] * dt
    phi[V_ + 2, ATT + 0] += -fn[1] * dt
    phi[V_ + 2, ATT + 1] += fn[0] * dt
    phi[V_ + 0, V_ + 1] += wco[2] * dt
    phi[V_ + 0, V_ + 2] += -wco[1] * dt
    phi[V_ + 1, V_ + 0] += -wco[2] * dt
    phi[V_ + 1, V_ + 2] += wco[0] * dt
    phi[V_ + 2, V_ + 0] += wco[1] * dt
    phi[V_ + 2, V_ + 1] += -wco[0] * dt
    phi[V_ + 2, P_ + 2] += 2.0 * g_d / r_geo * dt
    # the plumb line's north component with height, g_N = −8.08e-9 h sin 2L (δh = −δp_D)
    phi[V_ + 0, P_ + 2] += 8.08e-9 * math.sin(2.0 * lat) * dt
    # the frame rates depend on the (erroneous) velocity and position too (Groves §14.2.4):
    # δω_en = J_v δv + J_p δp and δω_ie = (∂ω_ie/∂L) δp_N/(R_N + h); they enter ψ̇ as +δω_in
    # and δv̇ as [v×] δω_co (ω_co = 2ω_ie + ω_en). All are ~ v/R ≈ 3e-6 rad/s at 20 m/s.
    rn_h, re_h = r_n + h, r_e + h
    tl = math.tan(lat)
    jv = np.zeros((3, 3))  # ∂ω_en/∂v (columns v_N, v_E, v_D)
    jv[1, 0] = -1.0 / rn_h
    jv[0, 1] = 1.0 / re_h
    jv[2, 1] = -tl / re_h
    om = math.sqrt(wie[0] ** 2 + wie[2] ** 2)
    sl, cl = math.sin(lat), math.cos(lat)
    jp_in = np.zeros((3, 3))  # ∂ω_in/∂p (columns δp_N, δp_E, δp_D; δL = δp_N/(R_N+h), δh = −δp_D)
    jp_co = np.zeros((3, 3))  # ∂ω_co/∂p
    den_l = -vel[1] / (re_h * cl * cl)  # ∂ω_en,D/∂L
    jp_in[0, 0] = -om * sl / rn_h
    jp_in[2, 0] = (-om * cl + den_l) / rn_h
    jp_co[0, 0] = -2.0 * om * sl / rn_h
    jp_co[2, 0] = (-2.0 * om * cl + den_l) / rn_h
    dh = np.array([-vel[1] / re_h**2, vel[0] / rn_h**2, vel[1] * tl / re_h**2])  # ∂ω_en/∂h
    for i in range(3):
        jp_in[i, 2] = -dh[i]
        jp_co[i, 2] = -dh[i]
    for i in range(3):
        for j in range(3):
            phi[ATT + i, V_ + j] += jv[i, j] * dt
            phi[ATT + i, P_ + j] += jp_in[i, j] * dt
            acc_v = 0.0
            acc_p = 0.0
            for m in range(3):
                acc_v += _skew(vel, i, m) * jv[m, j]
                acc_p += _skew(vel, i, m) * jp_co[m, j]
            phi[V_ + i, V_ + j] += acc_v * dt
            phi[V_ + i, P_ + j] += acc_p * dt
    # δṗ in NED metres over the curved Earth: δṗ_N = δv_N + (v_N δp_D − v_D δp_N)/(R_N + h),
    # δṗ_E = δv_E + (v_E δp_D − v_D δp_E)/(R_E + h) + tan L (v_E δp_N − v_N δp_E)/(R_N + h)
    phi[P_ + 0, P_ + 2] += vel[0] / rn_h * dt
    phi[P_ + 0, P_ + 0] += -vel[2] / rn_h * dt
    phi[P_ + 1, P_ + 2] += vel[1] / re_h * dt
    phi[P_ + 1, P_ + 1] += -vel[2] / re_h * dt
    phi[P_ + 1, P_ + 0] += tl * vel[1] / rn_h * dt
    phi[P_ + 1, P_ + 1] += -tl * vel[0] / rn_h * dt
    # ψ̇ = −[ω_in×]ψ + C δb_g + C diag(ω) δs_g
    phi[ATT + 0, ATT + 1] += win[2] * dt
    phi[ATT + 0, ATT + 2] += -win[1] * dt
    phi[ATT + 1, ATT + 0] += -win[2] * dt
    phi[ATT + 1, ATT + 2] += win[0] * dt
    phi[ATT + 2, ATT + 0] += win[1] * dt
    phi[ATT + 2, ATT + 1] += -win[0] * dt
    for i in range(3):
        for j in range(3):
            phi[V_ + i, BA + j] += -c[i, j] * dt
            phi[ATT + i, BG + j] += c[i, j] * dt
            if has_scale_factors(nc):
                phi[V_ + i, SA + j] += -c[i, j] * f_b[j] * dt
                phi[ATT + i, SG + j] += c[i, j] * w_b[j] * dt
    qd = np.zeros(n)
    for i in range(3):
        qd[V_ + i] = theta[TH_ACC_ND] ** 2 * dt
        qd[ATT + i] = theta[TH_GYRO_ND] ** 2 * dt
    # the sensor errors: first-order Gauss–Markov, discretised exactly
    blocks = (
        (BA, TH_BA_SIGMA, TH_BA_TAU),
        (BG, TH_BG_SIGMA, TH_BG_TAU),
        (SA, TH_SA_SIGMA, TH_SA_TAU),
        (SG, TH_SG_SIGMA, TH_SG_TAU),
    )
    for start, i_sig, i_tau in blocks:
        if start >= SA and not has_scale_factors(nc):
            continue
        beta = math.exp(-dt / theta[i_tau])
        for i in range(3):
            phi[start + i, start + i] = beta
            qd[start + i] = theta[i_sig] ** 2 * (1.0 - beta * beta)
    ie = gnss_error_index(nc)
    if ie >= 0:
        beta = math.exp(-dt / theta[TH_GNSS_GM_TAU])
        for i in range(3):
            sig = theta[TH_GNSS_GM_SIGMA] * (theta[TH_GNSS_GM_VFACTOR] if i == 2 else 1.0)
            phi[ie + i, ie + i] = beta
            qd[ie + i] = sig * sig * (1.0 - beta * beta)
    it = time_offset_index(nc)
    if it >= 0:
        qd[it] = theta[TH_TAU_RW] ** 2 * dt
    ic = clock_index(n, theta)
    if ic >= 0:
        # the bias integrates the drift (one oscillator for every system: the offsets
        # between systems are the receiver's and the systems' time scales', nearly
        # constant); white frequency noise on the bias, a random walk of the drift
        # (Groves 2013 §9.4.2, Q of the two-state clock to first order in dt)
        idr = n - 1
        phi[ic, idr] = dt
        qd[ic] = theta[TH_CLOCK_PHASE_PSD] * dt + theta[TH_CLOCK_DRIFT_PSD] * dt**3 / 3.0
        for a in range(ic + 1, idr):
            qd[a] = theta[TH_ISB_RW] ** 2 * dt
        qd[idr] = theta[TH_CLOCK_DRIFT_PSD] * dt
    return phi, qd


@njit(cache=True)
def propagate_covariance(
    p: np.ndarray,
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    w_b: np.ndarray,
    f_b: np.ndarray,
    dt: float,
    theta: np.ndarray,
) -> None:
    """P ← Φ P Φᵀ + Q in place (:func:`error_transition`, :func:`propagate_with`)."""
    phi, qd = error_transition(p.shape[0], q, vel, llh, w_b, f_b, dt, theta)
    propagate_with(p, phi, qd)


@njit(cache=True)
def propagate_with(p: np.ndarray, phi: np.ndarray, qd: np.ndarray) -> None:
    """P ← Φ P Φᵀ + diag(qd) in place, skipping Φ's zeros (it is mostly the identity)."""
    n = p.shape[0]
    tmp = np.zeros((n, n))
    for i in range(n):
        for m in range(n):
            a = phi[i, m]
            if a != 0.0:
                for j in range(n):
                    tmp[i, j] += a * p[m, j]
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for m in range(n):
                a = phi[j, m]
                if a != 0.0:
                    acc += tmp[i, m] * a
            if i == j:
                acc += qd[i]
            p[i, j] = acc
            p[j, i] = acc


@njit(cache=True)
def scalar_update(
    p: np.ndarray, x: np.ndarray, h: np.ndarray, dz: float, r: float
) -> tuple[float, float]:
    """Sequential scalar Kalman update of the error state ``x`` and ``p`` in place with the
    row ``h``, ``dz`` = z_predicted − z_measured and noise variance ``r`` (> 0). Returns the
    innovation ``ν = dz − h·x`` and its variance ``s = hᵀPh + r`` (for the weights and the
    gate).

    P is updated in the Joseph form ``P ← (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ`` with
    ``k = P h / s``, evaluated as products in O(n²): ``M = P − k (P h)ᵀ``, ``m = M h``,
    ``P ← M − m kᵀ + r k kᵀ``, then mirrored (each pair averaged), so P stays exactly
    symmetric. Unlike ``P − (P h)(P h)ᵀ/s`` — equal in exact arithmetic — the rounding of
    ``M`` enters the measured direction only multiplied by ``r/s``: a precise measurement of a
    poorly known state (r ≪ hᵀPh, RTK fixes on a fresh filter) cannot drive a variance
    negative."""
    n = x.size
    ph = np.zeros(n)
    for i in range(n):
        hi = h[i]
        if hi != 0.0:
            for j in range(n):
                ph[j] += p[j, i] * hi
    s = r
    nu = dz
    for i in range(n):
        s += h[i] * ph[i]
        nu -= h[i] * x[i]
    k = ph / s
    for i in range(n):
        x[i] += k[i] * nu
    # M = (I − k hᵀ) P, then m = M h: both kept as computed (not simplified to k r), which is
    # what makes the product form robust
    mm = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            mm[i, j] = p[i, j] - k[i] * ph[j]
    m = np.zeros(n)
    for j in range(n):
        hj = h[j]
        if hj != 0.0:
            for i in range(n):
                m[i] += mm[i, j] * hj
    for i in range(n):
        for j in range(i + 1):
            a = mm[i, j] - m[i] * k[j] + r * k[i] * k[j]
            b = mm[j, i] - m[j] * k[i] + r * k[j] * k[i]
            v = 0.5 * (a + b)
            p[i, j] = v
            p[j, i] = v
    return nu, s


@njit(cache=True)
def variance_floor(n: int, theta: np.ndarray) -> np.ndarray:
    """The smallest variance the filter may claim for each of the ``n`` error states, tied
    to the state's scale: 10⁻⁴ m, m/s for position and velocity, 10⁻⁶ rad for attitude, 10⁻⁴ of
    the prior σ for the sensor errors and the GNSS error, 10⁻⁶ s for the time offset (each
    squared; the receiver clock's 1 mm and 0.1 mm/s). Far below what any fix or constraint
    can teach (RTK fixes say 1 cm); used only to repair a covariance rounding has made
    indefinite (:func:`repair_covariance`)."""
    nc = core_states(n, theta)
    f = np.empty(n)
    for i in range(3):
        f[P_ + i] = 1e-4**2
        f[V_ + i] = 1e-4**2
        f[ATT + i] = 1e-6**2
        f[BA + i] = (1e-4 * theta[TH_BA_SIGMA]) ** 2
        f[BG + i] = (1e-4 * theta[TH_BG_SIGMA]) ** 2
        if has_scale_factors(nc):
            f[SA + i] = (1e-4 * theta[TH_SA_SIGMA]) ** 2
            f[SG + i] = (1e-4 * theta[TH_SG_SIGMA]) ** 2
    ie = gnss_error_index(nc)
    if ie >= 0:
        for i in range(3):
            sig = theta[TH_GNSS_GM_SIGMA] * (theta[TH_GNSS_GM_VFACTOR] if i == 2 else 1.0)
            f[ie + i] = (1e-4 * sig) ** 2
    it = time_offset_index(nc)
    if it >= 0:
        f[it] = 1e-6**2
    ic = clock_index(n, theta)
    if ic >= 0:
        for a in range(ic, n - 1):
            f[a] = 1e-3**2
        f[n - 1] = 1e-4**2
    for i in range(n):
        if not f[i] > 0.0:
            f[i] = 1e-30  # a state whose prior σ is zero still gets no zero variance
    return f


@njit(cache=True)
def repair_covariance(p: np.ndarray, floor: np.ndarray, work: np.ndarray) -> int:
    """Make P (n, n) symmetric and at least ``floor`` in every direction, in place; returns
    1 if it had to be changed beyond symmetrising, else 0.

    With ``D = diag(floor)`` the test is whether ``D^{-1/2} P D^{-1/2} − I`` is positive
    semi-definite (a Cholesky factorisation in ``work``, n × n, which fails otherwise): that
    is ``xᵀPx ≥ xᵀDx`` for every x. If it fails, the scaled matrix's eigenvalues below 2 are
    raised to 2 and P rebuilt (twice the floor, so that the rebuilt P, rounded, passes the
    test again): no variance, and no combination of states, is ever claimed better known
    than its floor (:func:`variance_floor`) — a repaired state is never counted as perfectly
    known."""
    n = p.shape[0]
    for i in range(n):
        for j in range(i):
            v = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = v
            p[j, i] = v
    ok = True
    for i in range(n):
        if not math.isfinite(p[i, i]):
            return 0  # a non-finite state is caught and reported by the run, not here
    for j in range(n):
        sj = math.sqrt(floor[j])
        v = p[j, j] / floor[j] - 1.0
        for m in range(j):
            v -= work[j, m] * work[j, m]
        if v <= 0.0:
            ok = False
            break
        d = math.sqrt(v)
        work[j, j] = d
        for i in range(j + 1, n):
            w = p[i, j] / (math.sqrt(floor[i]) * sj)
            for m in range(j):
                w -= work[i, m] * work[j, m]
            work[i, j] = w / d
    if ok:
        return 0
    sc = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            sc[i, j] = p[i, j] / math.sqrt(floor[i] * floor[j])
    lam, vec = np.linalg.eigh(sc)
    for a in range(n):
        lam[a] = max(lam[a], 2.0)
    rebuilt = (vec * lam) @ vec.T
    for i in range(n):
        for j in range(i + 1):
            v = 0.5 * (rebuilt[i, j] + rebuilt[j, i]) * math.sqrt(floor[i] * floor[j])
            p[i, j] = v
            p[j, i] = v
    return 1


@njit(cache=True)
def ned_difference(llh_a: np.ndarray, llh_b: np.ndarray) -> np.ndarray:
    """``a − b`` in NED metres (small separations) at ``b``."""
    r_n, r_e = radii(llh_b[0])
    h = llh_b[2]
    out = np.empty(3)
    out[0] = (llh_a[0] - llh_b[0]) * (r_n + h)
    out[1] = (llh_a[1] - llh_b[1]) * (r_e + h) * math.cos(llh_b[0])
    out[2] = -(llh_a[2] - llh_b[2])
    return out


@njit(cache=True)
def gnss_rows(
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    w_b: np.ndarray,
    fix_llh: np.ndarray,
    fix_vel: np.ndarray,
    lag: float,
    n: int,
    theta: np.ndarray,
    aux: np.ndarray,
    dv_back: np.ndarray,
    acc_back: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Rows H (6, n) and ``δz`` (6,) of a GNSS fix taken ``lag`` seconds before the nominal's
    time, with the navigator's extras ``aux`` (GNSS error estimate, IMU time offset [s]):
    antenna position (NED m) then antenna velocity (NED m/s). The fix's velocity is the
    vehicle's ``lag`` + ``theta[TH_GNSS_VEL_LAG]`` seconds before the nominal's time (a
    receiver reports the velocity of the epoch before): ``dv_back`` is how much the nominal's
    velocity has changed since then (NED m/s; the kernel keeps its recent increments), and
    the error is taken as the same then as now (it moves slowly). With the IMU time offset τ
    the state is the vehicle's τ later still, so the velocity is taken back a further τ with
    the nominal's acceleration ``acc_back`` then (NED m/s²): ``− a τ``, and its δτ row −a.
    ``fix_vel`` NaN: the velocity rows are left zero and ``δz`` NaN there."""
    c = q_to_dcm(q)
    lever = theta[TH_LEVER : TH_LEVER + 3]
    cl = c @ lever
    # ω × l in the body, turned into NED
    wl = np.array(
        [
            w_b[1] * lever[2] - w_b[2] * lever[1],
            w_b[2] * lever[0] - w_b[0] * lever[2],
            w_b[0] * lever[1] - w_b[1] * lever[0],
        ]
    )
    cwl = c @ wl
    hmat = np.zeros((6, n))
    dz = np.empty(6)
    d = ned_difference(llh, fix_llh)
    nc = core_states(n, theta)
    it = time_offset_index(nc)
    ie = gnss_error_index(nc)
    tau = aux[AUX_TAU] if it >= 0 else 0.0
    for i in range(3):
        dz[i] = d[i] + cl[i] - vel[i] * (lag + tau)
        hmat[i, P_ + i] = 1.0
        hmat[i, V_ + i] = -(lag + tau)  # the fix is older than the state
        if it >= 0:
            hmat[i, it] = -vel[i]
        if ie >= 0:
            dz[i] += aux[AUX_E + i]
            hmat[i, ie + i] = 1.0
        dz[3 + i] = vel[i] - dv_back[i] - acc_back[i] * tau + cwl[i] - fix_vel[i]
        hmat[3 + i, V_ + i] = 1.0
        if it >= 0:
            hmat[3 + i, it] = -acc_back[i]
    # δ(C l) = [(C l)×] ψ
    _skew_into(hmat, 0, ATT, cl)
    _skew_into(hmat, 3, ATT, cwl)
    # δ(C (ω × l)) w.r.t. δb_g: ω_est = ω − δb_g, so −C [(δb_g) × l] = C [l×] δb_g
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += c[i, m] * _skew(lever, m, j)
            hmat[3 + i, BG + j] = acc
    return hmat, dz


@njit(cache=True)
def _skew(v: np.ndarray, i: int, j: int) -> float:
    """Element (i, j) of [v×]."""
    if i == j:
        return 0.0
    if i == 0:
        return -v[2] if j == 1 else v[1]
    if i == 1:
        return v[2] if j == 0 else -v[0]
    return -v[1] if j == 0 else v[0]


@njit(cache=True)
def _skew_into(hmat: np.ndarray, row: int, col: int, v: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            hmat[row + i, col + j] = _skew(v, i, j)


@njit(cache=True)
def zupt_rows(
    q: np.ndarray, vel: np.ndarray, lat: float, w_mean: np.ndarray, n: int, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (6, n), ``δz`` and noise variances of a standstill's update: zero velocity
    (NED, σ ``TH_ZUPT_SIGMA``) and zero angular rate against the Earth's (the gyro's mean
    ``w_mean`` [rad/s, FRD] over the standstill less the Earth rate in the body frame, on
    the gyro bias; σ ``TH_ZARU_SIGMA``)."""
    c = q_to_dcm(q)
    wie = earth_rate_ned(lat)
    hmat = np.zeros((6, n))
    dz = np.empty(6)
    r = np.empty(6)
    for a in range(3):
        hmat[a, V_ + a] = 1.0
        dz[a] = vel[a]
        r[a] = theta[TH_ZUPT_SIGMA] ** 2
        hmat[3 + a, BG + a] = -1.0
        dz[3 + a] = w_mean[a] - (c[0, a] * wie[0] + c[1, a] * wie[1] + c[2, a] * wie[2])
        r[3 + a] = theta[TH_ZARU_SIGMA] ** 2
    return hmat, dz, r


@njit(cache=True)
def nhc_rows(
    q: np.ndarray, vel: np.ndarray, w_b: np.ndarray, n: int, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (2, n), ``δz`` and noise variances of the non-holonomic constraint: no sideways
    or vertical velocity at the constraint's point (IMU + lever l, FRD), ``Cᵀv + ω × l``;
    the vertical row's point is its own (``TH_NHC_LEVER_V``: a car's rear axle for both, a
    carried sensor's sideways point only for the sideways row). The point is never known
    exactly, so the sigma grows with the yaw rate."""
    c = q_to_dcm(q)
    hmat = np.zeros((2, n))
    dz = np.empty(2)
    r = np.empty(2)
    turn = (theta[TH_NHC_TURN] * w_b[2]) ** 2
    # the mount's yaw doubt: sideways velocity of forward speed × δ
    v_fwd = c[0, 0] * vel[0] + c[1, 0] * vel[1] + c[2, 0] * vel[2]
    r[0] = theta[TH_NHC_SIGMA_Y] ** 2 + turn + (theta[TH_NHC_MOUNT_YAW] * v_fwd) ** 2
    r[1] = theta[TH_NHC_SIGMA_Z] ** 2 + turn
    for row in range(2):
        b = row + 1  # body axis y, z
        at = TH_NHC_LEVER if row == 0 else TH_NHC_LEVER_V
        lever = theta[at : at + 3]
        # (ω × l)_b
        b1, b2 = (b + 1) % 3, (b + 2) % 3
        wl = w_b[b1] * lever[b2] - w_b[b2] * lever[b1]
        dz[row] = c[0, b] * vel[0] + c[1, b] * vel[1] + c[2, b] * vel[2] + wl
        for j in range(3):
            hmat[row, V_ + j] = c[j, b]
        # −Cᵀ [v×] ψ: row b of Cᵀ times −[v×]
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc -= c[m, b] * _skew(vel, m, j)
            hmat[row, ATT + j] = acc
        # ω_est = ω − δb_g: (−δb_g) × l = l × δb_g, row b of [l×]
        for j in range(3):
            hmat[row, BG + j] = _skew(lever, b, j)
    return hmat, dz, r


C_MPS = 299792458.0


@njit(cache=True)
def antenna_ecef(llh: np.ndarray, dz_ant: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The antenna at a measurement's epoch in ECEF: position [m] and velocity [m/s], and
    C_n^e at the nominal, from :func:`gnss_rows` evaluated against the nominal itself (a
    "fix" at the nominal's position with zero velocity: its ``δz`` is then the antenna's
    NED offset from the nominal at the epoch, lever arm, lag and time offset included, and
    the antenna's NED velocity)."""
    r_ne = ecef_from_ned_rotation(llh[0], llh[1])
    base = ecef_from_llh(llh[0], llh[1], llh[2])
    pos = base + r_ne @ dz_ant[0:3]
    vel = r_ne @ dz_ant[3:6]
    return pos, vel, r_ne


@njit(cache=True)
def range_rows(
    h_ant: np.ndarray,
    pos_ecef: np.ndarray,
    vel_ecef: np.ndarray,
    r_ne: np.ndarray,
    sat_pos_ecef: np.ndarray,
    sat_vel_ecef: np.ndarray,
    pr_m: float,
    rate_mps: float,
    system: int,
    lag: float,
    n: int,
    theta: np.ndarray,
    aux: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Rows H (2, n) and ``δz`` (2,) of one satellite's pseudorange [m] and range rate [m/s]
    (−λ·Doppler), both already corrected for the satellite's clock and drift, group delay,
    ionosphere and troposphere (:mod:`pfnav.gnss.ranges`), from the antenna's ECEF position
    and velocity at the epoch (:func:`antenna_ecef`) with their NED rows ``h_ant`` (6, n):

    - range: |r_s − r_a| + ω_e (x_s y_a − y_s x_a)/c (the Earth's rotation during the
      flight, Sagnac) + the clock bias of ``system`` (the first system's, plus the
      system's offset from it) at the epoch, ``lag`` seconds before the state (the bias
      less the drift × lag); H = −uᵀ H_pos + the clock's ones (−lag on the drift), u the
      line of sight antenna → satellite in NED;
    - rate: u·(v_s − v_a) + ω_e (v_xs y_a + x_s v_ya − v_ys x_a − y_s v_xa)/c + the drift;
      H = −uᵀ H_vel + 1 on the drift (the line of sight's own change with position,
      |v_s|/range ≈ 2·10⁻⁴ (m/s) per metre of error, is left out).

    ``rate_mps`` NaN: no Doppler (its ``δz`` is NaN, which the update skips)."""
    ic = clock_index(n, theta)
    d = sat_pos_ecef - pos_ecef
    rng = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    u_e = d / rng
    u_n = r_ne.T @ u_e
    sagnac = OMEGA_IE * (sat_pos_ecef[0] * pos_ecef[1] - sat_pos_ecef[1] * pos_ecef[0]) / C_MPS
    drift = aux[AUX_CLK + n - ic - 1]
    bias = aux[AUX_CLK] + (aux[AUX_CLK + system] if system > 0 else 0.0) - drift * lag
    hmat = np.zeros((2, n))
    dz = np.empty(2)
    dz[0] = rng + sagnac + bias - pr_m
    dv = sat_vel_ecef - vel_ecef
    sag_rate = (
        OMEGA_IE
        * (
            sat_vel_ecef[0] * pos_ecef[1]
            + sat_pos_ecef[0] * vel_ecef[1]
            - sat_vel_ecef[1] * pos_ecef[0]
            - sat_pos_ecef[1] * vel_ecef[0]
        )
        / C_MPS
    )
    dz[1] = u_e[0] * dv[0] + u_e[1] * dv[1] + u_e[2] * dv[2] + sag_rate + drift
    dz[1] -= rate_mps
    for j in range(n):
        acc_p = 0.0
        acc_v = 0.0
        for a in range(3):
            acc_p += u_n[a] * h_ant[a, j]
            acc_v += u_n[a] * h_ant[3 + a, j]
        hmat[0, j] = -acc_p
        hmat[1, j] = -acc_v
    hmat[0, ic] = 1.0
    if system > 0:
        hmat[0, ic + system] = 1.0
    hmat[0, n - 1] = -lag
    hmat[1, n - 1] = 1.0
    return hmat, dz


@njit(cache=True)
def apply_correction(
    x: np.ndarray,
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    sa: np.ndarray,
    sg: np.ndarray,
    aux: np.ndarray,
    theta: np.ndarray,
) -> None:
    """Feed the error estimate ``x`` back into the nominal (truth = estimate − error; ``aux``
    holds the navigator's GNSS error estimate, time offset and receiver clock) and reset it
    to zero."""
    nc = core_states(x.size, theta)
    r_n, r_e = radii(llh[0])
    h = llh[2]
    llh[0] -= x[P_ + 0] / (r_n + h)
    llh[1] -= x[P_ + 1] / ((r_e + h) * math.cos(llh[0]))
    llh[2] += x[P_ + 2]
    for i in range(3):
        vel[i] -= x[V_ + i]
        ba[i] -= x[BA + i]
        bg[i] -= x[BG + i]
    # C_true = (I + [ψ×]) C_est: rotate the nominal by ψ in NED (left multiplication)
    qq = q_mul(q_from_rotvec(x[ATT], x[ATT + 1], x[ATT + 2]), q)
    norm = math.sqrt(qq[0] ** 2 + qq[1] ** 2 + qq[2] ** 2 + qq[3] ** 2)
    for i in range(4):
        q[i] = qq[i] / norm
    if has_scale_factors(nc):
        for i in range(3):
            sa[i] -= x[SA + i]
            sg[i] -= x[SG + i]
    ie = gnss_error_index(nc)
    if ie >= 0:
        for i in range(3):
            aux[AUX_E + i] -= x[ie + i]
    it = time_offset_index(nc)
    if it >= 0:
        aux[AUX_TAU] -= x[it]
    ic = clock_index(x.size, theta)
    if ic >= 0:
        for a in range(x.size - ic):
            aux[AUX_CLK + a] -= x[ic + a]
    for i in range(x.size):
        x[i] = 0.0


# ---------------------------------------------------------------------------------------------
# measurement-noise scales learnt online: variational Bayes (Särkkä & Nummenmaa 2009)
#
# Each aiding kind k (KIND_*) has a scale λ_k on its declared noise, R_used = λ_k·R_declared,
# with an inverse-gamma posterior IG(α, β) per navigator. Between two updates of a kind its
# posterior is forgotten towards the prior IG(α₀, α₀) (λ = 1, α₀ = KIND_DOF·prior/2: the weight
# of ``TH_ADAPT_PRIOR`` updates) by ρ = e^(−Δt/T), T = ``TH_ADAPT_WINDOW``: stabilised
# forgetting (Kulhavý & Zarrop 1993), so the memory is T seconds of updates at whatever rate
# the log has and the prior never vanishes. An update adds d/2 to α and half the VB data term
# to β, Σ_rows ((z − H x⁺)² + H P⁺ Hᵀ) / R_declared: the posterior residual plus what the
# posterior still does not know, whose expectation is R when R is right (tested); λ̂ = β/α.
# Each row's term is clipped at the gate per degree of freedom times the λ̂ it was judged at
# (Huber's bounded influence: one outlier moves λ by a bounded step, a run still raises it).
# λ̂ is bounded to [1/m², m²] (m = ``TH_ADAPT_MAX``, σ factor in [1/m, m]); the
# pseudo-measurements (NHC, ZUPT) and the pseudoranges only upwards: the first's σ is a
# physical floor, and the errors of all three are correlated over the update interval (the
# pseudoranges' variance already scaled for it: pfnav.gnss.ranges), which VB, assuming white
# noise, would read as a σ too small.


@njit(cache=True)
def adapt_bounds(kind: int, theta: np.ndarray) -> tuple[float, float]:
    """The bounds of kind ``kind``'s noise scale λ (a variance factor)."""
    m = theta[TH_ADAPT_MAX]
    if not m > 1.0:
        return 1.0, 1.0
    hi = m * m
    return (1.0 if kind in (KIND_NHC, KIND_ZUPT, KIND_PR) else 1.0 / hi), hi


@njit(cache=True)
def adapt_forget(ad: np.ndarray, kind: int, t_now: float, theta: np.ndarray) -> None:
    """Forget kind ``kind``'s posterior (row of ``ad``: α, β, time) towards the prior over
    the time since its last update (the first call sets the prior)."""
    a0 = theta[TH_ADAPT_PRIOR] * KIND_DOF[kind] / 2.0
    if not ad[kind, AD_ALPHA] > 0.0:
        ad[kind, AD_ALPHA] = a0
        ad[kind, AD_BETA] = a0
        ad[kind, AD_T] = t_now
        return
    rho = math.exp(-max(t_now - ad[kind, AD_T], 0.0) / theta[TH_ADAPT_WINDOW])
    ad[kind, AD_ALPHA] = a0 + rho * (ad[kind, AD_ALPHA] - a0)
    ad[kind, AD_BETA] = a0 + rho * (ad[kind, AD_BETA] - a0)
    ad[kind, AD_T] = t_now


@njit(cache=True)
def adapt_scale(ad: np.ndarray, kind: int, theta: np.ndarray) -> float:
    """Kind ``kind``'s noise scale λ̂ = β/α, within its bounds (1 before any update)."""
    if not ad[kind, AD_ALPHA] > 0.0:
        return 1.0
    lo, hi = adapt_bounds(kind, theta)
    return min(max(ad[kind, AD_BETA] / ad[kind, AD_ALPHA], lo), hi)


@njit(cache=True)
def _hph(p: np.ndarray, h: np.ndarray) -> float:
    n = h.size
    acc = 0.0
    for i in range(n):
        if h[i] != 0.0:
            for j in range(n):
                acc += h[i] * p[i, j] * h[j]
    return acc


@njit(cache=True)
def vb_update(
    p: np.ndarray,
    x: np.ndarray,
    hmat: np.ndarray,
    dz: np.ndarray,
    r_decl: np.ndarray,
    infl: float,
    rows: np.ndarray,
    kinds: np.ndarray,
    ad: np.ndarray,
    t_now: float,
    theta: np.ndarray,
    nis_acc: np.ndarray,
    weight: float,
) -> float:
    """Sequential scalar updates of ``x``, ``p`` over ``rows`` with R = λ_kind · ``infl`` ·
    ``r_decl`` and the noise scales learnt by variational Bayes (the notes above): ``kinds``
    gives each row's kind (−1: a fixed σ), ``ad`` (N_KINDS, N_AD) is the navigator's
    posteriors, advanced in place; two VB iterations (update with λ̂, re-estimate λ̂ from the
    posterior, update again from the same prior; the second skipped when λ̂ moved by under
    0.1 %). Returns the log-likelihood of the rows
    under the predictive λ̂ (the first iteration's: p(z | the past)), and adds ``weight`` ×
    each kind's NIS (Σ ν²/s of its rows, sequential innovations: the joint NIS of the rows
    taken in turn) and rows to ``nis_acc`` (N_KINDS, 2)."""
    adapt = theta[TH_ADAPT_MAX] > 1.0
    lam = np.ones(N_KINDS)
    seen = np.zeros(N_KINDS, np.bool_)
    for m in rows:
        kd = kinds[m]
        if kd >= 0 and math.isfinite(dz[m]) and r_decl[m] > 0.0 and not seen[kd]:
            seen[kd] = True
            adapt_forget(ad, kd, t_now, theta)
            lam[kd] = adapt_scale(ad, kd, theta)
    lam_prior = lam.copy()
    a_prior = ad[:, AD_ALPHA].copy()
    b_prior = ad[:, AD_BETA].copy()
    p_prior = p.copy()
    cap = theta[TH_GNSS_GATE] / 3.0  # a row's term beyond the gate per dof is an outlier's
    ll = 0.0
    n_iter = 2 if adapt else 1
    for it in range(n_iter):
        if it > 0:
            p[:, :] = p_prior
            x[:] = 0.0
        for m in rows:
            if math.isfinite(dz[m]) and r_decl[m] > 0.0:
                kd = kinds[m]
                r = r_decl[m] * infl * (lam[kd] if kd >= 0 else 1.0)
                nu, s = scalar_update(p, x, hmat[m], dz[m], r)
                if it == 0:
                    ll += -0.5 * (nu * nu / s + math.log(2.0 * math.pi * s))
                    if kd >= 0:
                        nis_acc[kd, 0] += weight * nu * nu / s
                        nis_acc[kd, 1] += weight
        if not adapt:
            break
        da = np.zeros(N_KINDS)
        db = np.zeros(N_KINDS)
        for m in rows:
            kd = kinds[m]
            if kd >= 0 and math.isfinite(dz[m]) and r_decl[m] > 0.0:
                e = dz[m]
                for i in range(x.size):
                    e -= hmat[m, i] * x[i]
                term = (e * e + _hph(p, hmat[m])) / r_decl[m]
                # clipped against the scale the row was judged at (scale-free: a declared σ
                # three times too small is not an outlier, one row 10σ off is)
                db[kd] += 0.5 * min(term, cap * lam_prior[kd])
                da[kd] += 0.5
        moved = 0.0
        for kd in range(N_KINDS):
            if seen[kd]:
                lo, hi = adapt_bounds(kd, theta)
                a = a_prior[kd] + da[kd]
                # the posterior itself kept within the bounds, so that a long run at one
                # bound does not take as long to come back
                b = min(max(b_prior[kd] + db[kd], lo * a), hi * a)
                ad[kd, AD_ALPHA] = a
                ad[kd, AD_BETA] = b
                moved = max(moved, abs(b / a / lam[kd] - 1.0))
                lam[kd] = b / a
        if moved < 1e-3:
            # the second iteration would change R by under 0.1 %: the first's update stands
            # (most updates once the scale has settled, the 10 Hz constraints' above all)
            break
    return ll
