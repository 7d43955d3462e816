"""The paper's 1-D along-track model: what is estimated, for every filter.

State (SI units, along the direction of travel)::

    x = [d, v, a, b, S]
        d  along-track position            m
        v  along-track velocity            m/s
        a  along-track acceleration        m/s²
        b  accelerometer bias              m/s²
        S  accelerometer scale-factor error (unitless; 0.01 = 1 %)

Transition over a step ``dt`` taken from the timestamps (never assumed constant)::

    d ← d + v·dt + a·dt²/2
    v ← v + a·dt + q_v·√dt·w_v                  (a little velocity noise, see below)
    a ← a + q_j·√dt·w_a/(1 + S)                 (random walk driven by jerk noise)
    b ← β_b·b + σ_b·√(1−β_b²)·w_b,  β_b = exp(−dt/τ_b)   (first-order Gauss–Markov)
    S ← β_S·S + σ_S·√(1−β_S²)·w_S   (Gauss–Markov)  or  S ← S + q_S·√dt·w_S  (random walk)

The paper's eq. (2) prints ``b[k+1] = β·b[k] + (1/b[k])·w[k]``; dividing by a bias near zero is
not a model anyone would use, so we read ``1/b_k`` as an extraction artefact and use the
standard Gauss–Markov form above (:mod:`pfnav.sensors.gauss_markov`).

Measurements::

    γ_k   = (1 + S)·a + b + η,   η ~ N(0, n_a²/dt)        accelerometer, every IMU sample
    z_g   = d(t_g) + e_g + u,    u ~ N(0, σ_g²)            GNSS position, own clock
    e_g   = β_e·e_{g−1} + σ_e·√(1−β_e²)·w,  β_e = exp(−(t_g − t_{g−1})/τ_e)

The GNSS error has a white part ``u`` and a Gauss–Markov part ``e`` (multipath, atmosphere,
a receiver's own smoothing: metres that stay for tens of seconds). A filter that took the fixes
as independent would average the Gauss–Markov part away and claim a position far better than it
has. ``e`` is linear and Gaussian given the vehicle's path, so the particle filter does not sample
it: each particle carries the Kalman mean of ``e`` given its own path (column ``E_MEAN``), and the
variance, the same for every particle, is carried once (Rao-Blackwellisation in the small). The
Kalman filters carry ``e`` as a sixth state (:func:`gnss_error_step`).
With ``σ_e = 0`` the error is white.

A distance integrated from the receiver's speeds (:func:`pfnav.nav.reduction.along_track`, the
real-log reduction) has another error: the integral of the speeds' white error, a random walk
that starts at zero at the first fix. ``gnss_rw_density`` q > 0 makes ``e`` that random walk,
``e_g = e_{g−1} + q·√(t_g − t_{g−1})·w``, from N(0, σ_e²) at the first fix (σ_e then the first
fix's share). Fixes with such an error are the same data as the distance increments weighed as
speed measurements with white errors (differencing z_g − z_{g−1} = d_g − d_{g−1} + Δe_g), so the
filters need no second measurement kind.

A GNSS epoch ``t_g`` falls between IMU samples ``t_{k-1} < t_g ≤ t_k``; within the model the
acceleration is constant over the step, so ``d(t_g) = d + v·τ + a·τ²/2`` with ``τ = t_g − t_{k−1}``
evaluated on the state at ``t_{k−1}``: exact, no interpolation error.

The jerk noise ``q_j`` is stated in the accelerometer's own units, hence the ``1/(1 + S)``: the
predictive variance of γ is then ``q_j²·dt + n_a²/dt`` whatever ``S`` is. Were the noise stated
in true units, that variance would be ``(1 + S)²·q_j²·dt + …`` and the likelihood of the
accelerometer's increments would favour whichever scale factor makes the observed jerk look
likeliest under the assumed jerk density — information that is not there (we watched it drive
``S`` to the edge of its prior while the vehicle stood still).

Given ``b`` and ``S`` the accelerometer is linear in ``a``, which is what the locally optimal
proposal of :func:`transition_particles` uses. The particle filter's step is
:func:`gnss_update_particles` (the fixes inside the step) then :func:`transition_particles`
(the motion and the accelerometer); the Kalman-family filters take the same equations through
the compiled :func:`kalman_transition`, :func:`acc_jacobian_row`, :func:`gnss_jacobian_row` and
:func:`gnss_error_step`, so that no filter restates the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pfnav.config import ModelConfig
from pfnav.sensors.gauss_markov import gm_coefficients

STATE_NAMES: tuple[str, ...] = ("d", "v", "a", "b", "S")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "m/s^2", "m/s^2", "1")
N_STATES = 5
D, V, A, B, S = 0, 1, 2, 3, 4
E_MEAN = 5  # particle column: conditional mean of the GNSS Gauss–Markov error, m
N_COLUMNS = 6
# When roughening moves a particle's position by δ, its GNSS-error mean moves by −δ: the past
# fixes pinned d + e, not d, so the jittered particle stays as consistent with them as before
# (jittering d alone makes copies the next fix rejects, and the cloud's position spread — its
# honest uncertainty about the slowly wandering GNSS error — collapses).
ROUGHEN_COUPLING = (D, E_MEAN, -1.0)
# The columns a particle filter samples, and so roughens: all five states when position and
# velocity are sampled (the paper's filter), the sensor side alone when they are Kalman means.
SAMPLED_COLUMNS = {"sampled": (D, V, A, B, S), "marginalised": (A, B, S)}

# Layout of the packed parameter vector ``theta`` the compiled kernels read.
TH_ACC_ND = 0  # accelerometer white-noise density, m/s²/√Hz
TH_JERK_ND = 1  # jerk noise density, m/s³/√Hz (random walk of a)
TH_VEL_ND = 2  # velocity noise density, m/s/√s
TH_BIAS_SIGMA = 3  # m/s²
TH_BIAS_TAU = 4  # s
TH_SCALE_GM = 5  # 1.0: Gauss–Markov scale factor, 0.0: random walk
TH_SCALE_SIGMA = 6  # GM: stationary sigma (unitless); RW: density (1/√s)
TH_SCALE_TAU = 7  # s (GM only)
TH_GNSS_SIGMA = 8  # m, white part, used when a fix carries no standard deviation of its own
TH_GNSS_GM_SIGMA = 9  # m, Gauss–Markov part of the GNSS error
TH_GNSS_GM_TAU = 10  # s
TH_OUTLIER_P = 11  # probability that a fix is an outlier
TH_OUTLIER_SIGMA = 12  # m, σ of an outlier's extra error
TH_S_MIN = 13  # the scale factor's support: the prior's interval widened by 4 σ of its
TH_S_MAX = 14  # Gauss–Markov part (Kalman filters project S back into it)
TH_PRIOR_V_SIGMA = 15  # m/s, the prior's velocity σ (a re-seeded cloud's velocity spread)
TH_GNSS_RW = 16  # m/√s, > 0: the GNSS error is a random walk of this density (see the notes)
TH_GNSS_ADAPT = 17  # 1.0: the fixes' σ scaled online (:func:`gnss_scale_update`)
N_THETA = 18

# Layout of the GNSS bookkeeping every along-track filter carries between calls
# (``SequentialFilter.gnss_state``).
GS_T_LAST = 0  # time of the last fix used, s (NaN before the first)
GS_MONITOR_RUN = 1  # particle filter: fixes the divergence monitor has seen since its last re-seed
GS_OUTLIER_RUN = 2  # fixes in a row the cloud read as outliers (heavy-tailed likelihood)
GS_RELEASES = 3  # outlier-lockout releases
GS_RESEEDS = 4  # particle filter: re-seeds by the divergence monitor
GS_REJECTED = 5  # fixes rejected as gross (or read as outliers under the mixture)
# the run of rejected fixes in a row: its first fix's time and the 1/σ²-weighted sums of a
# straight line through its mean innovations over time (Σw, Σwt, Σwt², Σwν, Σwtν, Σwν²),
# and the plain sum of the squared innovations (m²)
GS_RUN_T0 = 6
GS_RUN_SUMS = 7  # 6 slots
GS_RUN_NU2 = 13
# the fixes' variance scale λ (R used = λ·R declared): its inverse-gamma posterior (α, β),
# the smallest and largest λ so far, and the fixes down-weighted
GS_VB_ALPHA = 14
GS_VB_BETA = 15
GS_VB_MIN = 16
GS_VB_MAX = 17
GS_DOWNWEIGHTED = 18
N_GNSS_STATE = 19
# a run of rejected fixes is one track (the cloud lost, not the fixes wrong) when a line
# through its innovations leaves residuals of at most this mean square (in the fixes' σ²):
# χ²₆/6 exceeds 9 once in 10⁹ runs, and outliers of tens of σ miss it by orders of magnitude
RUN_CONSISTENT_MS = 9.0
# gross fixes in a row that, on one track, say the cloud is lost (the fewest a line can be
# tested on; an isolated outlier never makes a run: the next good fix ends it). The real
# logs' 1-D model meets gross RTK fixes; mean PF RMSE over drive0708's seeds 1-4: 5.96 m with
# three, 7.94 with two, 6.49 before any were rejected (walk0827 seeds 0-3: 2.61 m, 2.67 before)
GROSS_CONFIRM = 3

# The particle filter's shared covariance ``cov`` (3, 3) is over these, at the particles' time:
# position and velocity (zero when they are sampled) and the GNSS Gauss–Markov error.
CV_D, CV_V, CV_E = 0, 1, 2


@dataclass(frozen=True)
class AlongTrackPrior:
    """Prior p(x0): Gaussian position, velocity and acceleration; bias and scale factor each a
    uniform turn-on value (the paper's uniform initialisation) plus the stationary spread of
    their Gauss–Markov part, N(0, σ²) with the model's σ — the state holds both parts, so its
    prior must too, or a sensor whose bias lies at the edge of its turn-on range plus a little
    in-run drift would start outside the particles' support.

    ``d_mean``/``v_mean`` of ``None`` mean "from the data": the first GNSS fix and the
    slope of the first fixes (see :func:`pfnav.filters.particle.initial_guess`).
    """

    d_mean: float | None = None
    d_sigma: float = 3.0
    v_mean: float | None = None
    v_sigma: float = 1.0
    a_mean: float = 0.0
    a_sigma: float = 1.0
    bias_low: float = -0.1
    bias_high: float = 0.1
    scale_low: float = -0.03
    scale_high: float = 0.03

    def mean_cov(
        self, d_mean: float, v_mean: float, bias_sigma: float, scale_sigma: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the prior (uniforms by their moments), for Kalman filters;
        ``bias_sigma``/``scale_sigma`` are the stationary σ of the Gauss–Markov parts."""
        mean = np.array(
            [
                d_mean,
                v_mean,
                self.a_mean,
                0.5 * (self.bias_low + self.bias_high),
                0.5 * (self.scale_low + self.scale_high),
            ]
        )
        var = np.array(
            [
                self.d_sigma**2,
                self.v_sigma**2,
                # a starts at its mean: its prior spread enters the first step (var_a_extra),
                # as it does for the particles
                0.0,
                (self.bias_high - self.bias_low) ** 2 / 12.0 + bias_sigma**2,
                (self.scale_high - self.scale_low) ** 2 / 12.0 + scale_sigma**2,
            ]
        )
        return mean, np.diag(var)

    def sample(
        self,
        n: int,
        rng: np.random.Generator,
        d_mean: float,
        v_mean: float,
        bias_sigma: float,
        scale_sigma: float,
    ) -> np.ndarray:
        """Draw ``n`` particles, shape (n, 6) (column ``E_MEAN`` starts at 0). ``a`` is left at
        its prior mean: its prior spread enters the first prediction
        (see :func:`transition_particles`)."""
        x = np.zeros((n, N_COLUMNS))
        x[:, D] = d_mean + self.d_sigma * rng.standard_normal(n)
        x[:, V] = v_mean + self.v_sigma * rng.standard_normal(n)
        x[:, A] = self.a_mean
        x[:, B] = rng.uniform(self.bias_low, self.bias_high, n) + bias_sigma * rng.standard_normal(
            n
        )
        x[:, S] = rng.uniform(self.scale_low, self.scale_high, n)
        x[:, S] += scale_sigma * rng.standard_normal(n)
        return x


@dataclass(frozen=True)
class AlongTrackModel:
    """Noise parameters of the along-track model (the filter's beliefs, not the truth).

    Parameters
    ----------
    acc_noise_density : float
        Accelerometer white noise, m/s²/√Hz; per sample σ_η = n_a/√dt.
    jerk_noise_density : float
        Random-walk density of the acceleration state, m/s³/√Hz.
    velocity_noise_density : float
        Random-walk density added to the velocity, m/s/√s. Physically small (vibration,
        unmodelled effects); it keeps position/velocity particles from being exact copies.
    bias_sigma, bias_tau_s : float
        Gauss–Markov bias: stationary σ (m/s²) and correlation time (s). The one state holds
        the turn-on bias and its in-run wander; a datasheet's in-run τ (200 s for the MTi-G-like
        part) would pull the turn-on value to zero within a drive, so the default is five times
        longer with σ scaled by √5, which keeps the in-run random-walk rate σ·√(2/τ) of the
        datasheet (0.02 m/s², 200 s): 0.0447 m/s², 1000 s.
    scale_model : {"gauss-markov", "random-walk"}
    scale_sigma : float
        Gauss–Markov: stationary σ (unitless). Random walk: density (1/√s).
    scale_tau_s : float
        Gauss–Markov correlation time (s).
    gnss_sigma_m : float
        White part of the GNSS along-track error σ (m) when a fix has none of its own.
    gnss_gm_sigma_m, gnss_gm_tau_s : float
        Gauss–Markov part of the GNSS error: σ (m) and correlation time (s); σ = 0: white only.
    gnss_rw_density : float
        > 0: the GNSS error is a random walk of this density (m/√s) instead of Gauss–Markov,
        σ ``gnss_gm_sigma_m`` at the first fix (a distance integrated from speeds).
    gnss_outlier_prob, gnss_outlier_sigma_m : float
        Heavy tail of the GNSS error: with probability ε a fix carries an extra N(0, σ_o²)
        error (a two-component mixture likelihood); ε = 0: Gaussian.
    prior : AlongTrackPrior
    """

    acc_noise_density: float = 0.002
    jerk_noise_density: float = 1.0
    velocity_noise_density: float = 0.05
    bias_sigma: float = 0.0447
    bias_tau_s: float = 1000.0
    scale_model: str = "gauss-markov"
    scale_sigma: float = 0.002
    scale_tau_s: float = 500.0
    gnss_sigma_m: float = 0.5
    gnss_gm_sigma_m: float = 2.0
    gnss_gm_tau_s: float = 30.0
    gnss_outlier_prob: float = 0.0
    gnss_outlier_sigma_m: float = 30.0
    prior: AlongTrackPrior = AlongTrackPrior()
    gnss_rw_density: float = 0.0
    gnss_sigma_adapt: bool = False

    @classmethod
    def from_config(cls, c: ModelConfig) -> AlongTrackModel:
        """The model a ``[model]`` section describes."""

        prior = AlongTrackPrior(
            d_mean=c.prior_d_mean,
            d_sigma=c.prior_d_sigma,
            v_mean=c.prior_v_mean,
            v_sigma=c.prior_v_sigma,
            a_mean=0.0,
            a_sigma=c.prior_a_sigma,
            bias_low=c.prior_bias_low,
            bias_high=c.prior_bias_high,
            scale_low=c.prior_scale_low,
            scale_high=c.prior_scale_high,
        )
        return cls(
            acc_noise_density=c.acc_noise_density,
            jerk_noise_density=c.jerk_noise_density,
            velocity_noise_density=c.velocity_noise_density,
            bias_sigma=c.bias_sigma,
            bias_tau_s=c.bias_tau_s,
            scale_model=c.scale_model,
            scale_sigma=c.scale_sigma,
            scale_tau_s=c.scale_tau_s,
            gnss_sigma_m=c.gnss_sigma_m,
            gnss_gm_sigma_m=c.gnss_gm_sigma_m,
            gnss_gm_tau_s=c.gnss_gm_tau_s,
            gnss_outlier_prob=c.gnss_outlier_prob,
            gnss_outlier_sigma_m=c.gnss_outlier_sigma_m,
            prior=prior,
            gnss_rw_density=c.gnss_rw_density,
            gnss_sigma_adapt=c.gnss_sigma_adapt,
        )

    @property
    def theta(self) -> np.ndarray:
        """The parameters packed for the compiled kernels (layout ``TH_*``)."""
        th = np.empty(N_THETA)
        th[TH_ACC_ND] = self.acc_noise_density
        th[TH_JERK_ND] = self.jerk_noise_density
        th[TH_VEL_ND] = self.velocity_noise_density
        th[TH_BIAS_SIGMA] = self.bias_sigma
        th[TH_BIAS_TAU] = self.bias_tau_s
        th[TH_SCALE_GM] = 1.0 if self.scale_model == "gauss-markov" else 0.0
        th[TH_SCALE_SIGMA] = self.scale_sigma
        th[TH_SCALE_TAU] = self.scale_tau_s
        th[TH_GNSS_SIGMA] = self.gnss_sigma_m
        th[TH_GNSS_GM_SIGMA] = self.gnss_gm_sigma_m
        th[TH_GNSS_GM_TAU] = self.gnss_gm_tau_s
        th[TH_OUTLIER_P] = self.gnss_outlier_prob
        th[TH_OUTLIER_SIGMA] = self.gnss_outlier_sigma_m
        th[TH_S_MIN] = self.prior.scale_low - 4.0 * self.scale_sigma
        th[TH_S_MAX] = self.prior.scale_high + 4.0 * self.scale_sigma
        th[TH_PRIOR_V_SIGMA] = self.prior.v_sigma
        th[TH_GNSS_RW] = self.gnss_rw_density
        th[TH_GNSS_ADAPT] = 1.0 if self.gnss_sigma_adapt else 0.0
        return th

    def prior_mean_cov(self, d_mean: float, v_mean: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean (5,) and covariance (5, 5) of p(x0), for the Kalman-family filters."""
        return self.prior.mean_cov(d_mean, v_mean, self.bias_sigma, self._scale_stationary)

    def sample_prior(
        self, n: int, rng: np.random.Generator, d_mean: float, v_mean: float
    ) -> np.ndarray:
        """``n`` particles from p(x0), shape (n, 6)."""
        return self.prior.sample(n, rng, d_mean, v_mean, self.bias_sigma, self._scale_stationary)

    def initial_cloud(
        self, n: int, rng: np.random.Generator, d_mean: float, v_mean: float, position: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """A particle filter's start: ``n`` particles (n, 6) from p(x0) and the shared
        covariance (3, 3) of (d, v, e). ``position`` "marginalised": every particle's position
        and velocity are Kalman means, at the prior's means, their prior spread in the
        covariance; "sampled": drawn, the covariance's position block zero."""
        x = self.sample_prior(n, rng, d_mean, v_mean)
        cov = np.zeros((3, 3))
        if position == "marginalised":
            x[:, D] = d_mean
            x[:, V] = v_mean
            cov[CV_D, CV_D] = self.prior.d_sigma**2
            cov[CV_V, CV_V] = self.prior.v_sigma**2
        return x, cov

    @property
    def _scale_stationary(self) -> float:
        # a random walk has no stationary spread: its prior is the turn-on interval alone
        return self.scale_sigma if self.scale_model == "gauss-markov" else 0.0


# --- compiled kernels: the same equations, per particle ------------------------------------
@njit(cache=True)
def step_coefficients(dt: float, theta: np.ndarray) -> tuple:
    """Per-step constants of the transition.

    Returns ``(sd_v, var_a, beta_b, sd_b, beta_s, sd_s)``: velocity-noise σ (m/s), acceleration
    random-walk variance ((m/s²)²), bias GM coefficient and driving σ, scale-factor
    coefficient and driving σ.
    """
    sd_v = theta[TH_VEL_ND] * math.sqrt(dt)
    var_a = theta[TH_JERK_ND] ** 2 * dt
    beta_b, sd_b = gm_coefficients(dt, theta[TH_BIAS_SIGMA], theta[TH_BIAS_TAU])
    if theta[TH_SCALE_GM] > 0.5:
        beta_s, sd_s = gm_coefficients(dt, theta[TH_SCALE_SIGMA], theta[TH_SCALE_TAU])
    else:
        beta_s, sd_s = 1.0, theta[TH_SCALE_SIGMA] * math.sqrt(dt)
    return sd_v, var_a, beta_b, sd_b, beta_s, sd_s


@njit(cache=True)
def acc_mean(a, b, s):
    """Noise-free accelerometer output (1 + S)·a + b (the paper's eq. 1), m/s²."""
    return (1.0 + s) * a + b


@njit(cache=True)
def gnss_position(d: float, v: float, a: float, tau: float) -> float:
    """Along-track position τ seconds after the state (d, v, a), m."""
    return d + v * tau + 0.5 * a * tau * tau


@njit(cache=True)
def kalman_transition(
    dt: float, theta: np.ndarray, s: float, var_a_extra: float, f: np.ndarray, q: np.ndarray
) -> None:
    """Fill F and Q (the top-left 5×5 of ``f``/``q``; the rest is left alone) for a step
    ``dt`` from a state whose scale factor is ``s``: the Kalman filters' view of the same
    transition :func:`transition_particles` samples."""
    sd_v, var_a, beta_b, sd_b, beta_s, sd_s = step_coefficients(dt, theta)
    for i in range(N_STATES):
        for j in range(N_STATES):
            f[i, j] = 1.0 if i == j else 0.0
            q[i, j] = 0.0
    f[D, V] = dt
    f[D, A] = 0.5 * dt * dt
    f[V, A] = dt
    f[B, B] = beta_b
    f[S, S] = beta_s
    q[V, V] = sd_v * sd_v
    g = max(1.0 + s, 0.5)  # a scale-factor error beyond −50 % is no sensor; keep Q finite
    q[A, A] = (var_a + var_a_extra) / (g * g)
    q[B, B] = sd_b * sd_b
    q[S, S] = sd_s * sd_s


@njit(cache=True)
def acc_jacobian_row(x: np.ndarray, out: np.ndarray) -> None:
    """∂h_acc/∂x = [0, 0, 1 + S, 1, a] into ``out`` (its first five entries; others zeroed)."""
    out[:] = 0.0
    out[A] = 1.0 + x[S]
    out[B] = 1.0
    out[S] = x[A]


@njit(cache=True)
def gnss_jacobian_row(tau: float, out: np.ndarray) -> None:
    """∂d(t + τ)/∂x = [1, τ, τ²/2, 0, 0] into ``out`` (others zeroed; a GNSS-error column, if
    the caller carries one, is the caller's to set)."""
    out[:] = 0.0
    out[D] = 1.0
    out[V] = tau
    out[A] = 0.5 * tau * tau


@njit(cache=True)
def gnss_error_step(dt: float, theta: np.ndarray) -> tuple[float, float]:
    """(β_e, driving σ_e) of the GNSS error between fixes ``dt`` apart: Gauss–Markov, or a
    random walk (β 1) when ``theta[TH_GNSS_RW]`` > 0."""
    if theta[TH_GNSS_RW] > 0.0:
        return 1.0, theta[TH_GNSS_RW] * math.sqrt(max(dt, 0.0))
    return gm_coefficients(dt, theta[TH_GNSS_GM_SIGMA], theta[TH_GNSS_GM_TAU])


# The kernels' output rows carry one column past the states: the distance along the fixes'
# track (see :func:`track_share`), its mean and σ as the states'.
Z_TRACK = N_STATES
N_OUT = N_STATES + 1


@njit(cache=True)
def track_share(theta: np.ndarray) -> float:
    """How much of the GNSS-error state the distance along the fixes' track holds: 1 when
    the error is the random walk of a distance integrated from the fixes' speeds, 0 when it
    is a fix's own Gauss–Markov error.

    A sensor log's solution is put on the map by that same integrated distance (the fixes'
    track is parametrised by it), so where on the track the vehicle is, is d + e, not d: a
    fix z = d + e pins the sum, and with d and e each wandering (Cov(d, e) < 0) the σ of d
    alone says the position is far less known than it is. A Gauss–Markov error is the
    fix's offset from the track, not part of where the vehicle is on it."""
    return 1.0 if theta[TH_GNSS_RW] > 0.0 else 0.0


@njit(cache=True)
def track_moments(
    d: float, e: float, var_d: float, var_e: float, cov_de: float, c: float
) -> tuple[float, float]:
    """Mean [m] and variance [m²] of d + c·e (``c`` from :func:`track_share`)."""
    return d + c * e, max(var_d + c * c * var_e + 2.0 * c * cov_de, 0.0)


# The fixes' variance scale, variational Bayes (Särkkä & Nummenmaa 2009, IEEE TAC 54(3)):
# λ with an inverse-gamma posterior, forgotten towards its prior (λ = 1, α₀ = β₀ =
# VB_PRIOR_UPDATES: as each fix adds ½ to α, the weight of 2·VB_PRIOR_UPDATES fixes) over
# VB_WINDOW_S — a minute: a receiver's σ is off by a factor that
# holds over its tracking conditions, not fix by fix, and a minute of 1–10 Hz fixes is 60–600
# of them (the factor's relative standard error √(2/n): 6–18 %) — and bounded to a σ factor in
# [1/VB_SIGMA_BOUND, VB_SIGMA_BOUND], so that no run of fixes can make a receiver's word worth
# more than 25 times, or less than a 25th of, what it says.
VB_PRIOR_UPDATES = 5.0
VB_WINDOW_S = 60.0
VB_SIGMA_BOUND = 5.0
VB_ITERATIONS = 2


@njit(cache=True)
def gnss_sigma_scale(gnss_state: np.ndarray) -> float:
    """The fixes' current variance scale λ (1 before the first fix)."""
    if gnss_state[GS_VB_ALPHA] <= 0.0:
        return 1.0
    return gnss_state[GS_VB_BETA] / gnss_state[GS_VB_ALPHA]


@njit(cache=True)
def gnss_scale_update(
    gnss_state: np.ndarray, dt: float, nu: float, s0: float, r: float, theta: np.ndarray
) -> float:
    """One fix's variational-Bayes update of the fixes' variance scale λ; returns the λ the
    fix is to be used with (1 when ``theta[TH_GNSS_ADAPT]`` is off).

    ``nu`` [m] the fix's innovation, ``s0`` [m²] the state's share of its variance (h P⁻ hᵀ:
    the cloud's, for a particle filter), ``r`` [m²] the fix's declared variance, ``dt`` [s]
    since the last fix (the forgetting). The data term is the posterior residual squared
    plus h P⁺ hᵀ over r — for a scalar fix, with g = λr/(s0 + λr), (ν²g² + s0·g)/r — whose
    expectation is λ when λ is right (E ν² = s0 + λr): the estimate is unbiased. Two
    fixed-point iterations between λ and the posterior it gives."""
    if theta[TH_GNSS_ADAPT] <= 0.0:
        return 1.0
    a0 = VB_PRIOR_UPDATES
    if gnss_state[GS_VB_ALPHA] <= 0.0:
        gnss_state[GS_VB_ALPHA] = a0
        gnss_state[GS_VB_BETA] = a0
        gnss_state[GS_VB_MIN] = 1.0
        gnss_state[GS_VB_MAX] = 1.0
    rho = math.exp(-max(dt, 0.0) / VB_WINDOW_S)
    alpha = rho * (gnss_state[GS_VB_ALPHA] - a0) + a0 + 0.5
    beta0 = rho * (gnss_state[GS_VB_BETA] - a0) + a0
    lo, hi = VB_SIGMA_BOUND**-2, VB_SIGMA_BOUND**2
    lam = min(max(beta0 / (alpha - 0.5), lo), hi)
    beta = beta0
    for _ in range(VB_ITERATIONS):
        g = lam * r / (s0 + lam * r)
        beta = beta0 + 0.5 * (nu * nu * g * g + s0 * g) / r
        lam = min(max(beta / alpha, lo), hi)
    gnss_state[GS_VB_ALPHA] = alpha
    # the posterior kept inside the bounds, so a long run at a bound leaves it at once
    gnss_state[GS_VB_BETA] = lam * alpha
    gnss_state[GS_VB_MIN] = min(gnss_state[GS_VB_MIN], lam)
    gnss_state[GS_VB_MAX] = max(gnss_state[GS_VB_MAX], lam)
    return lam


# A fix whose NIS, with the fixes' σ as scaled, exceeds the χ²₁ 99 % point is used with its
# variance inflated until its NIS is that point (Huber's weight on a Gaussian's tail): one good
# fix in a hundred is touched, and then little; the scale learns from the clipped innovation,
# so a receiver whose σ is optimistic by a factor still raises it (at a clipped fix's pace).
DOWNWEIGHT_NIS = 6.634896601021214


@njit(cache=True)
def gnss_fix_variance(
    gnss_state: np.ndarray, dt: float, nu: float, s0: float, r: float, theta: np.ndarray
) -> float:
    """The variance [m²] a taken fix is used with: its declared ``r`` times the fixes' scale
    (:func:`gnss_scale_update`, fed the innovation clipped to :data:`DOWNWEIGHT_NIS`), and
    inflated, counted in ``GS_DOWNWEIGHTED``, when its NIS is beyond that. With
    ``theta[TH_GNSS_ADAPT]`` off: ``r`` as declared."""
    if theta[TH_GNSS_ADAPT] <= 0.0:
        return r
    nis = nu * nu / (s0 + gnss_sigma_scale(gnss_state) * r)
    nu_vb = nu if nis <= DOWNWEIGHT_NIS else nu * math.sqrt(DOWNWEIGHT_NIS / nis)
    r_used = gnss_scale_update(gnss_state, dt, nu_vb, s0, r, theta) * r
    if nu * nu / (s0 + r_used) > DOWNWEIGHT_NIS:
        r_used = nu * nu / DOWNWEIGHT_NIS - s0
        gnss_state[GS_DOWNWEIGHTED] += 1.0
    return r_used


@njit(cache=True)
def gnss_mixture(nu: float, var: float, theta: np.ndarray) -> tuple[float, float]:
    """Log-likelihood of a GNSS innovation ``nu`` with inlier variance ``var`` under the
    model's outlier mixture, and the probability that the fix is an inlier.

    With ε = 0 this is the Gaussian log N(ν; 0, var) and probability 1.
    """
    eps = theta[TH_OUTLIER_P]
    l_in = -0.5 * (nu * nu / var + math.log(var))
    if eps <= 0.0:
        return l_in, 1.0
    var_out = var + theta[TH_OUTLIER_SIGMA] ** 2
    l_out = -0.5 * (nu * nu / var_out + math.log(var_out))
    a = math.log1p(-eps) + l_in
    b = math.log(eps) + l_out
    m = max(a, b)
    lse = m + math.log(math.exp(a - m) + math.exp(b - m))
    return lse, math.exp(a - lse)


@njit(cache=True)
def _fix_innovation(cov: np.ndarray, tau: float, r: float, ph: np.ndarray) -> float:
    """P·hᵀ into ``ph`` and the innovation variance h·P·hᵀ + r of a fix τ after the
    particles' time, h = [1, τ, 1] on (d, v, e) (the shared part of every particle's filter)."""
    for m in range(3):
        ph[m] = cov[m, CV_D] + tau * cov[m, CV_V] + cov[m, CV_E]
    return ph[CV_D] + tau * ph[CV_V] + ph[CV_E] + r


@njit(cache=True)
def _reseed(
    x: np.ndarray,
    cov: np.ndarray,
    shift: float,
    var_d: float,
    var_v: float,
    rng: np.random.Generator,
) -> None:
    """The divergence monitor's re-seed: every particle's position moved by ``shift`` (onto the
    fix) and the position and velocity spread widened to at least ``var_d`` (m²) and ``var_v``
    ((m/s)²) — in the shared covariance when they are Kalman means, by jitter when they are
    sampled. The GNSS error, which absorbed part of the misses, restarts from its stationary
    prior (``cov``'s e entry is set by the caller); the sensor-error states are kept."""
    sampled = cov[CV_D, CV_D] <= 0.0
    for m in range(3):
        cov[CV_E, m] = 0.0
        cov[m, CV_E] = 0.0
    for i in range(x.shape[0]):
        x[i, E_MEAN] = 0.0
        x[i, D] += shift
        if sampled:
            x[i, D] += math.sqrt(var_d) * rng.standard_normal()
            x[i, V] += math.sqrt(var_v) * rng.standard_normal()
    if not sampled:
        p_dd = max(cov[CV_D, CV_D], var_d)
        p_vv = max(cov[CV_V, CV_V], var_v)
        for m in range(3):
            for m2 in (CV_D, CV_V):
                cov[m2, m] = 0.0
                cov[m, m2] = 0.0
        cov[CV_D, CV_D] = p_dd
        cov[CV_V, CV_V] = p_vv


@njit(cache=True)
def _rejected_run_add(
    gnss_state: np.ndarray, t: float, nu: float, var: float, outlier_release: int
) -> bool:
    """Add a rejected fix (time [s], the cloud's mean innovation [m], the fix's variance
    [m²]) to the run of rejected fixes in ``gnss_state``; True when the run is longer than
    ``outlier_release`` and one track (a line through its innovations — an offset through
    two — leaves a mean square residual of at most :data:`RUN_CONSISTENT_MS` σ²). A longer
    run that is not one track restarts from this fix."""
    for attempt in range(2):
        if gnss_state[GS_OUTLIER_RUN] == 0.0:
            gnss_state[GS_RUN_T0] = t
            for m in range(6):
                gnss_state[GS_RUN_SUMS + m] = 0.0
            gnss_state[GS_RUN_NU2] = 0.0
        u = t - gnss_state[GS_RUN_T0]
        w = 1.0 / max(var, 1e-12)
        gnss_state[GS_RUN_SUMS] += w
        gnss_state[GS_RUN_SUMS + 1] += w * u
        gnss_state[GS_RUN_SUMS + 2] += w * u * u
        gnss_state[GS_RUN_SUMS + 3] += w * nu
        gnss_state[GS_RUN_SUMS + 4] += w * u * nu
        gnss_state[GS_RUN_SUMS + 5] += w * nu * nu
        gnss_state[GS_RUN_NU2] += nu * nu
        gnss_state[GS_OUTLIER_RUN] += 1.0
        count = gnss_state[GS_OUTLIER_RUN]
        if count <= outlier_release:
            return False
        s0 = gnss_state[GS_RUN_SUMS]
        st = gnss_state[GS_RUN_SUMS + 1]
        stt = gnss_state[GS_RUN_SUMS + 2]
        sn = gnss_state[GS_RUN_SUMS + 3]
        stn = gnss_state[GS_RUN_SUMS + 4]
        snn = gnss_state[GS_RUN_SUMS + 5]
        det = s0 * stt - st * st
        if count >= 3.0 and det > 1e-12 * s0 * stt:
            b = (s0 * stn - st * sn) / det
            a = (sn - b * st) / s0
            ss = snn - a * sn - b * stn  # the weighted residual sum of squares of the line
            dof = count - 2.0
        else:  # two fixes: one offset (a line through two says nothing)
            ss = snn - sn * sn / s0
            dof = count - 1.0
        if ss / dof <= RUN_CONSISTENT_MS:
            return True
        if attempt == 0:
            gnss_state[GS_OUTLIER_RUN] = 0.0  # not one track: the run restarts from this fix
    return False


# what :func:`judge_fix` makes of a fix
FIX_TAKEN = 0  # taken
FIX_REJECTED = 1  # rejected: gross (or read as an outlier under the mixture), counted
FIX_RELEASED = 2  # the last of a run of rejected fixes on one track: the filter is lost


@njit(cache=True)
def judge_fix(
    gnss_state: np.ndarray,
    t: float,
    nu: float,
    var_pred: float,
    heavy: bool,
    p_inlier: float,
    limit: float,
    outlier_release: int,
) -> tuple[int, float]:
    """The rule every 1-D filter (PF, RBPF, EKF, UKF) applies to a fix, in one place.

    A fix is judged against the filter's prediction of it: the (mean) innovation ``nu`` [m]
    and its predicted variance ``var_pred`` [m²] (the fix's own and the filter's; for a
    particle cloud, plus the spread of the particles' innovations). Without the outlier
    mixture (``heavy`` False) it is gross when its normalised innovation squared ν²/var alone
    exceeds ``limit`` (the divergence monitor's χ² limit, 35.9 ≈ 6σ by default; ``inf``: no
    fix is gross); with it, when the filter reads it as an outlier (``p_inlier`` < 1/2). A
    rejected fix is counted in ``gnss_state[GS_REJECTED]`` (the one that releases is used,
    and is not) and added to the run of rejected
    fixes (:func:`_rejected_run_add`); a run of ``GROSS_CONFIRM`` gross fixes (of more than
    ``outlier_release`` under the mixture) that is one track says the filter is lost, not the
    fixes wrong: the lockout is released (counted in ``gnss_state[GS_RELEASES]``) and the
    run ends. Any taken fix ends the run too.

    Returns the verdict (``FIX_TAKEN``, ``FIX_REJECTED`` or ``FIX_RELEASED``) and, on a
    release, the run's mean squared innovation [m²] (else 0); the run's weighted sums
    (``GS_RUN_SUMS``, whose last is its NIS sum) stay readable until the next rejected fix.
    """
    if heavy:
        rejected = p_inlier < 0.5
    else:
        rejected = nu * nu / var_pred > limit
    if not rejected:
        gnss_state[GS_OUTLIER_RUN] = 0.0
        return FIX_TAKEN, 0.0
    gnss_state[GS_REJECTED] += 1.0
    confirm = outlier_release if heavy else GROSS_CONFIRM - 1
    if _rejected_run_add(gnss_state, t, nu, var_pred, confirm):
        # the releasing fix is used (the filter is moved onto it): not a rejected one
        gnss_state[GS_REJECTED] -= 1.0
        gnss_state[GS_RELEASES] += 1.0
        miss = gnss_state[GS_RUN_NU2] / gnss_state[GS_OUTLIER_RUN]
        gnss_state[GS_OUTLIER_RUN] = 0.0
        return FIX_RELEASED, miss
    return FIX_REJECTED, 0.0


@njit(cache=True)
def gnss_update_particles(
    x: np.ndarray,
    logw: np.ndarray,
    cov: np.ndarray,
    gnss_t: np.ndarray,
    gnss_tau: np.ndarray,
    gnss_z: np.ndarray,
    gnss_var: np.ndarray,
    gnss_jump: np.ndarray,
    gnss_state: np.ndarray,
    theta: np.ndarray,
    outlier_release: int,
    monitor_limit: float,
    nis_hist: np.ndarray,
    rng: np.random.Generator,
    rec: tuple,
    fix_out: np.ndarray,
) -> float:
    """The fixes inside (t_{k−1}, t_k] against every particle at t_{k−1}, in place: their
    log-likelihoods added to ``logw`` and the Kalman means each particle carries updated.

    Given a particle's acceleration path the model is linear-Gaussian in (d, v, e), and the
    matrices of that linear part (the fix row [1, τ, 1], the transition, the noise) are the same
    for every particle: one covariance ``cov`` serves the whole cloud, and each particle keeps
    its own means (columns ``D``, ``V``, ``E_MEAN``). When position and velocity are sampled
    (the paper's filter) their block of ``cov`` is zero, the gain on them vanishes, and only the
    GNSS error is marginalised — the same code.

    ``gnss_jump`` [m²], per fix, is added to the GNSS error's step before it: the doubt a gap
    in the fixes leaves in the distance they are counted in (0 between fixes that follow each
    other; see :func:`pfnav.pipeline.start_along_track.reduce_log`).

    The divergence monitor: the cloud predicts each fix as a mixture whose mean is the weighted
    mean innovation ν̄ and whose variance is the innovation variance plus the spread of the
    particles' innovations; ν̄²/var is the fix's normalised innovation squared (NIS). For a
    cloud that is with the fixes the NIS of M = ``nis_hist.shape[1]`` fixes in a row sum to a χ²_M
    variable; when their sum exceeds ``monitor_limit`` (its 99.9 % point, say) the fixes are
    implausible as a run and the cloud is re-seeded on the fix. Under the outlier mixture a fix
    the cloud reads as an outlier does not enter the run (one 30 m outlier alone would pass the
    limit; before this the heavy-tail scenario re-seeded on every outlier, RMSE 5.8× the
    bound). On re-seeding: position
    moved onto it, its spread widened to the run's mean squared miss (a cloud 2 km off is
    re-seeded km wide, one that misses RTK fixes by decimetres only decimetres wide) and the
    velocity's to the prior's, the GNSS error restarted from its prior, the sensor-error
    states and the weights kept (the accelerometer, not the lost position, shaped them).
    ``nis_hist`` (3, M) holds the
    run: each fix's NIS, squared mean innovation (m²) and time (s). Counted in
    ``gnss_state[GS_RESEEDS]``.

    ``rec`` (for the smoother, :mod:`pfnav.filters.particle_smoother`; arrays with a row per fix
    of this step, or none: nothing recorded) = (cov before the GNSS error's move (n_fix, 3, 3),
    that move's (β_e, σ_e) (n_fix, 2), the shared gain (n_fix, 3), every particle's innovation
    (n_fix, N), whether the fix re-seeded or released the cloud (n_fix,)) — the linear part's
    prediction and update, which given the particles' paths is all a smoother needs of a fix.

    ``fix_out`` (n_fix, 2; or no rows) gets each fix's NIS against the cloud and the factor
    its declared variance was used with (the fixes' scale, :func:`gnss_fix_variance`, when
    ``theta[TH_GNSS_ADAPT]`` is on and the cloud's moments are taken: the monitor or the
    mixture on).

    Returns the NIS sum that triggered a re-seed in this step (negated when a run of gross
    fixes triggered it, not the monitor), else NaN.
    """
    n = x.shape[0]
    n_fix = gnss_tau.size
    rec_p, rec_par, rec_g, rec_nu, rec_break = rec
    record = rec_p.shape[0] > 0
    heavy = theta[TH_OUTLIER_P] > 0.0
    monitor_fixes = nis_hist.shape[1]
    reseed_nis = np.nan
    adapt = theta[TH_GNSS_ADAPT] > 0.0
    ph = np.empty(3)
    gain = np.empty(3)
    for j in range(n_fix):
        if record:
            rec_p[j] = cov
            rec_break[j] = False
        # the GNSS error to the fix time (Gauss–Markov), or from its stationary prior
        if np.isfinite(gnss_state[GS_T_LAST]):
            be, qe = gnss_error_step(gnss_t[j] - gnss_state[GS_T_LAST], theta)
            if gnss_jump[j] > 0.0:  # a gap's doubt (untouched elsewhere: bit for bit)
                qe = math.sqrt(qe * qe + gnss_jump[j])
            for m in range(3):
                cov[CV_E, m] *= be
                cov[m, CV_E] *= be
            cov[CV_E, CV_E] += qe * qe
        else:
            be, qe = 0.0, theta[TH_GNSS_GM_SIGMA]
            for m in range(3):
                cov[CV_E, m] = 0.0
                cov[m, CV_E] = 0.0
            cov[CV_E, CV_E] = qe * qe
        if record:
            rec_par[j, 0], rec_par[j, 1] = be, qe
        dt_fix = gnss_t[j] - gnss_state[GS_T_LAST] if np.isfinite(gnss_state[GS_T_LAST]) else 0.0
        gnss_state[GS_T_LAST] = gnss_t[j]
        tau = gnss_tau[j]
        # the fix's variance as the fixes' scale says (1 with the scale off)
        r_j = gnss_var[j] * (gnss_sigma_scale(gnss_state) if adapt else 1.0)
        s_nu = _fix_innovation(cov, tau, r_j, ph)
        release = False
        rejected = False
        verdict = FIX_TAKEN
        nis = np.nan
        nu_bar = var_pred = 0.0
        p_cloud = 1.0
        if monitor_fixes > 0 or heavy:
            nu_bar = 0.0
            nu_sq = 0.0
            e_bar = 0.0
            p_cloud = 0.0
            w_sum = 0.0
            w_max = logw.max()  # a second fix in the step sees weights not yet normalised
            for i in range(n):
                wi = math.exp(logw[i] - w_max)
                nu = gnss_z[j] - gnss_position(x[i, D], x[i, V], x[i, A], tau) - be * x[i, E_MEAN]
                w_sum += wi
                e_bar += wi * x[i, E_MEAN]
                nu_bar += wi * nu
                nu_sq += wi * nu * nu
                if heavy:
                    p_cloud += wi * gnss_mixture(nu, s_nu, theta)[1]
            nu_bar /= w_sum
            nu_sq /= w_sum
            e_bar /= w_sum
            p_cloud /= w_sum
            var_pred = s_nu + max(nu_sq - nu_bar * nu_bar, 0.0)
            nis = nu_bar * nu_bar / var_pred
            # A gross fix — one that alone would trip the monitor — is rejected: it moves
            # neither the weights nor the means, and does not enter the monitor's run (a
            # single 10 km outlier re-seeded the cloud onto itself). Under the mixture, a fix
            # the cloud reads as an outlier is the mixture's to handle, and is counted so.
            # Outlier lockout: a cloud that has drifted away reads every fix as an outlier (or
            # as gross), and is then given no pull back; a run of them on one track releases
            # it (:func:`judge_fix`, the rule of every 1-D filter): the fix is taken, the
            # cloud first moved onto it — by its mean innovation under the mixture, re-seeded
            # as wide as the run's misses without it. Fixes that disagree (outliers, not a
            # lost cloud) keep the lockout: the run restarts from the latest.
            verdict, miss = judge_fix(
                gnss_state, gnss_t[j], nu_bar, var_pred, heavy, p_cloud, monitor_limit,
                outlier_release,
            )  # fmt: skip
            rejected = verdict == FIX_REJECTED
            if monitor_fixes > 0 and verdict == FIX_TAKEN:
                seen = int(gnss_state[GS_MONITOR_RUN])
                slot = seen % monitor_fixes
                nis_hist[0, slot] = nis
                nis_hist[1, slot] = nu_bar * nu_bar
                nis_hist[2, slot] = gnss_t[j]
                gnss_state[GS_MONITOR_RUN] = seen + 1.0
                if seen + 1 >= monitor_fixes and nis_hist[0].sum() > monitor_limit:
                    gnss_state[GS_MONITOR_RUN] = 0.0
                    gnss_state[GS_RESEEDS] += 1.0
                    reseed_nis = nis_hist[0].sum()
                    # as wide in position as the run's misses, in velocity as the prior; onto
                    # the fix with the GNSS error (which took part of the misses) restarted
                    var_v = theta[TH_PRIOR_V_SIGMA] ** 2
                    _reseed(x, cov, nu_bar + be * e_bar, nis_hist[1].mean(), var_v, rng)
                    cov[CV_E, CV_E] = theta[TH_GNSS_GM_SIGMA] ** 2
                    s_nu = _fix_innovation(cov, tau, r_j, ph)
                    p_cloud = 1.0
                    if record:
                        rec_break[j] = True
            if verdict == FIX_RELEASED:
                release = True
                if record:
                    rec_break[j] = True
                if heavy:
                    for i in range(n):
                        x[i, D] += nu_bar
                else:
                    gnss_state[GS_RESEEDS] += 1.0
                    # reported as the monitor's re-seeds are, the run's NIS sum negated
                    reseed_nis = -gnss_state[GS_RUN_SUMS + 5]
                    var_v = theta[TH_PRIOR_V_SIGMA] ** 2
                    _reseed(x, cov, nu_bar + be * e_bar, miss, var_v, rng)
                    cov[CV_E, CV_E] = theta[TH_GNSS_GM_SIGMA] ** 2
                    s_nu = _fix_innovation(cov, tau, r_j, ph)
                    gnss_state[GS_MONITOR_RUN] = 0.0
        r_used = r_j
        if adapt and np.isfinite(nis) and verdict == FIX_TAKEN and not release:
            r_used = gnss_fix_variance(
                gnss_state, dt_fix, nu_bar, var_pred - r_j, gnss_var[j], theta
            )
            s_nu = _fix_innovation(cov, tau, r_used, ph)
        if fix_out.shape[0] > 0:
            fix_out[j, 0] = nis
            fix_out[j, 1] = r_used / gnss_var[j]
        # The shared Kalman step of (d, v, e). With the outlier mixture each particle's
        # posterior is a two-component mixture; it is collapsed onto one component, and since
        # the covariance is shared the choice is the cloud's (its weighted inlier
        # probability): a fix the cloud reads as an outlier moves neither the means nor the
        # covariance. (Shrinking the covariance for a fix whose information was thrown away
        # left the cloud overconfident: NEES 17 on the heavy-tail scenario.)
        # a gross fix moves nothing: no gain, no weight (the GNSS error still steps to it)
        gross = rejected and not heavy
        inlier = (not heavy or release or p_cloud >= 0.5) and not gross
        k_c = 1.0 if inlier else 0.0
        for m in range(3):
            gain[m] = k_c * ph[m] / s_nu
        for m in range(3):
            for m2 in range(3):
                cov[m, m2] -= gain[m] * ph[m2]
        half_inv_s = 0.5 / s_nu
        if record:
            rec_g[j] = gain
        for i in range(n):
            e_pred = be * x[i, E_MEAN]
            nu = gnss_z[j] - gnss_position(x[i, D], x[i, V], x[i, A], tau) - e_pred
            if record:
                rec_nu[j, i] = nu
            if gross:
                pass
            elif heavy and not release:
                logw[i] += gnss_mixture(nu, s_nu, theta)[0]
            else:
                logw[i] -= nu * nu * half_inv_s
            x[i, D] += gain[CV_D] * nu
            x[i, V] += gain[CV_V] * nu
            x[i, E_MEAN] = e_pred + gain[CV_E] * nu
    return reseed_nis


@njit(cache=True)
def no_record(n: int) -> tuple:
    """The record argument of :func:`gnss_update_particles` that records nothing."""
    return (
        np.empty((0, 3, 3)),
        np.empty((0, 2)),
        np.empty((0, 3)),
        np.empty((0, n)),
        np.empty(0, dtype=np.bool_),
    )


@njit(cache=True)
def linear_part_matrices(
    motion: bool, a: float, b: float, theta: np.ndarray, sampled: bool, f: np.ndarray, q: np.ndarray
) -> None:
    """F and Q (3×3, layout ``CV_*``) of one prediction of the linear part (d, v, e) that
    every particle shares (the covariance moves of :func:`transition_particles` and
    :func:`gnss_update_particles`, for the smoother): ``motion`` — a step of ``a`` = dt
    seconds, d ← d + v·dt, v ← v + noise (none when position and velocity are ``sampled``;
    the particle's acceleration is its own input); else the GNSS error's move between fixes,
    e ← ``a``·e + N(0, ``b``²)."""
    for i in range(3):
        for j in range(3):
            f[i, j] = 1.0 if i == j else 0.0
            q[i, j] = 0.0
    if motion:
        f[CV_D, CV_V] = a
        if not sampled:
            sd_v = step_coefficients(a, theta)[0]
            q[CV_V, CV_V] = sd_v * sd_v
    else:
        f[CV_E, CV_E] = a
        q[CV_E, CV_E] = b * b


@njit(cache=True)
def transition_particles(
    x: np.ndarray,
    logw: np.ndarray,
    cov: np.ndarray,
    dt: float,
    var_a_extra: float,
    gamma: float,
    var_acc: float,
    use_acc: bool,
    theta: np.ndarray,
    optimal: bool,
    common_draw: bool,
    rng: np.random.Generator,
) -> None:
    """Move every particle from t_{k−1} to t_k and weigh it by the accelerometer sample.

    Position and velocity follow the particle's acceleration exactly; when they are Kalman
    means (``cov``'s position block non-zero) the velocity noise goes into ``cov``, otherwise it
    is sampled per particle. ``optimal``: draw a_k from p(a_k | a_{k−1}, b_k, S_k, γ_k) and
    weight by the predictive likelihood p(γ_k | a_{k−1}, b_k, S_k) (Doucet, Godsill & Andrieu
    2000); else the paper's prior proposal (eq. 12) weighted by p(γ_k | x_k) (eq. 13).
    ``common_draw``: with the optimal proposal, one acceleration innovation for all particles
    (see the comment in the body).
    """
    n = x.shape[0]
    sd_v, var_a, beta_b, sd_b, beta_s, sd_s = step_coefficients(dt, theta)
    var_a = var_a + var_a_extra
    sampled = cov[CV_D, CV_D] <= 0.0
    # shared covariance: d ← d + v·dt, v ← v + noise (the acceleration is the particle's own)
    if not sampled:
        p_dd = cov[CV_D, CV_D] + 2 * dt * cov[CV_D, CV_V] + dt * dt * cov[CV_V, CV_V]
        p_dv = cov[CV_D, CV_V] + dt * cov[CV_V, CV_V]
        cov[CV_D, CV_D] = p_dd
        cov[CV_D, CV_V] = p_dv
        cov[CV_V, CV_D] = p_dv
        cov[CV_D, CV_E] += dt * cov[CV_V, CV_E]
        cov[CV_E, CV_D] = cov[CV_D, CV_E]
        cov[CV_V, CV_V] += sd_v * sd_v
    # Common random numbers: with ``common_draw`` every particle's acceleration innovation is
    # the same normal. Each particle's draw still has exactly the proposal's law, so the
    # weights stay correct, but the draws no longer differ between particles and so no longer
    # make the next predictive likelihoods differ. With independent draws that noise alone
    # (the draw's σ is ~20 % of the predictive σ at 100 Hz) halves the ESS about every second
    # with no information behind it, and the resampling it forces starves the bias and scale
    # factor of diversity. What is given up: the cloud's spread in ``a`` lacks the draw's
    # share (about the accelerometer's σ per sample), and the cloud as a whole takes a common
    # velocity random walk of σ_draw·√dt per √s (≈ 0.0014 m/s/√s at 100 Hz, 3 % of the
    # modelled velocity noise) that its spread does not show.
    common = optimal and common_draw
    w_common = rng.standard_normal() if common else 0.0
    # Log-likelihood terms that are the same for every particle (the normalising constants,
    # and with the optimal proposal the whole predictive variance) cancel when the weights are
    # normalised; they are left out of the per-particle loop.
    half_inv_pred = 0.5 / (var_a + var_acc)  # optimal proposal: S-free predictive variance
    half_inv_acc = 0.5 / var_acc
    for i in range(n):
        v = x[i, V]
        a = x[i, A]
        x[i, D] += v * dt + 0.5 * a * dt * dt
        x[i, V] = v + a * dt + (sd_v * rng.standard_normal() if sampled else 0.0)
        b = beta_b * x[i, B] + sd_b * rng.standard_normal()
        s = beta_s * x[i, S] + sd_s * rng.standard_normal()
        x[i, B] = b
        x[i, S] = s
        w_a = w_common if common else rng.standard_normal()
        g = 1.0 + s
        p_a = var_a / (g * g)  # prior variance of a_k in true units
        if not use_acc:
            x[i, A] = a + math.sqrt(p_a) * w_a
        elif optimal:
            # s_pred = g²·p_a + var_acc = var_a + var_acc: the same for every particle
            nu = gamma - acc_mean(a, b, s)
            logw[i] -= nu * nu * half_inv_pred
            k_a = p_a * g * (2.0 * half_inv_pred)
            x[i, A] = a + k_a * nu + math.sqrt(p_a * var_acc * 2.0 * half_inv_pred) * w_a
        else:
            a_new = a + math.sqrt(p_a) * w_a
            x[i, A] = a_new
            r = gamma - acc_mean(a_new, b, s)
            logw[i] -= r * r * half_inv_acc
