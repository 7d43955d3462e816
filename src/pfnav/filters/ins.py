"""Strapdown INS/GNSS filters: the error-state EKF and a bank of them (``--filter rbpf``).

Both run one compiled kernel, :func:`ins_bank_run`, over N navigators. Each navigator is its
own closed-loop error-state EKF: a nominal strapdown solution (attitude, velocity, position)
and a Kalman filter over the errors about it (position, velocity and attitude errors,
biases, scale factors), with the model's kernels of :mod:`pfnav.models.strapdown`. The
navigators' weights are their filters' innovation likelihoods (log domain); after a GNSS
epoch whose ESS falls below the threshold they are resampled
and roughened in heading (below), the state the
bank exists for: a heading hypothesis cannot be linearised away before the vehicle has
moved, and after a long outage it is the error that grows fastest.

**What N > 1 is** — a bank of closed-loop EKFs resampled on their likelihoods, i.e. a
Gaussian-sum particle filter; *not* a Rao-Blackwellised particle filter, though the
command line still calls it ``rbpf`` (kept for compatibility). In a Rao-Blackwellised
filter the sampled part (here the heading) would be fixed per particle and only the
conditionally linear rest filtered; here every Kalman correction is fed back into its own
navigator's nominal, heading included, so each particle is a full EKF and the bank is a
mixture of Gaussians whose components move. Each heading hypothesis is therefore only as
good as its EKF's linearisation about it; the resampling discards the hypotheses the fixes
do not support.

The resampling and the heading roughening are the 1-D filters' step,
:func:`pfnav.filters.resampling.resample_and_roughen`, on one column, the headings (d = 1),
under the same ``[filter]`` settings (:func:`roughen_headings`): none with ``roughening = 0``;
Gordon's jitter N(0, σ²), σ = K·E·N^(−1/1) with K = ``roughening`` and E the headings' range
after resampling; or, by default, Liu–West's shrinkage towards the weighted mean with a
jitter of h² times the weighted variance, which keeps the headings' mean and variance. The
random part's variance σ² is at least ``rbpf_heading_jitter_deg``² (default 0). Each copy's
heading is turned by its change with its velocity, and σ² is added to its own filter's
heading variance (the copy's estimate is now its parent's plus that draw, so its error
covariance grows by it; what this does to the mixture's covariance: :func:`_output`).

With N = 1 the kernel *is* the error-state EKF: the same prediction, the same updates, no
weights — which is how the EKF is implemented, so the two cannot drift apart.

Aiding, each switchable in the configuration: GNSS position and velocity (antenna lever arm,
reported sigmas when present, a χ² gate on the position rows: a fix beyond it is
down-weighted, not dropped — R inflated until its NIS meets the gate — until
``gate_release`` epochs in a row have been, when one is taken at full weight:
:func:`gated_update`), zero velocity and zero angular rate while the IMU says the vehicle
stands, and the non-holonomic constraint while it moves.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.filters.particle import normalise_log_weights
from pfnav.filters.resampling import ROUGHEN_GORDON, ROUGHEN_LIU_WEST, resample_and_roughen
from pfnav.models.strapdown import (
    ATT,
    AUX_CLK,
    AUX_E,
    AUX_TAU,
    GNSS_ROW_KINDS,
    KIND_DOPPLER,
    KIND_PR,
    N_KINDS,
    NHC_ROW_KINDS,
    TH_GNSS_GATE,
    TH_GNSS_GM_TAU,
    TH_GNSS_SIGMA,
    TH_GNSS_VEL_LAG,
    TH_GNSS_VEL_SIGMA,
    TH_MP_DURATION,
    TH_MP_RATE,
    TH_MP_SIGMA_FACTOR,
    TH_RAW_GATE,
    V_,
    ZUPT_ROW_KINDS,
    adapt_forget,
    adapt_scale,
    antenna_ecef,
    apply_correction,
    core_states,
    corrected_imu,
    error_transition,
    gnss_error_index,
    gnss_rows,
    ned_difference,
    nhc_rows,
    propagate_covariance,
    propagate_with,
    range_rows,
    repair_covariance,
    variance_floor,
    vb_update,
    zupt_rows,
)
from pfnav.nav.earth import radii
from pfnav.nav.mechanization import euler_from_q, mechanize_step, q_from_rotvec, q_mul

# option vector of the kernel
OPT_NHC = 0  # 1: non-holonomic constraint while moving
OPT_NHC_EVERY = 1  # applied every this many IMU samples
OPT_NHC_MIN_SPEED = 2  # m/s
OPT_ZUPT = 3  # 1: ZUPT + ZARU while static
OPT_ZUPT_EVERY = 4  # samples
OPT_GNSS_VEL = 5  # 1: use the fixes' velocities
OPT_ESS = 6  # resample below this fraction of N (0: never)
OPT_ROUGHEN = 7  # Gordon's K for the heading jitter ([filter] roughening)
OPT_RESAMPLER = 8  # code of pfnav.filters.resampling.resample
OPT_OUT_EVERY = 9  # output every this many IMU samples
OPT_GATE_RELEASE = 10  # accept a fix after this many rejected in a row
OPT_ZUPT_MAX_SPEED = 11  # m/s: a standstill the IMU reports is believed only below this speed
OPT_JITTER_MIN = 12  # rad: the heading jitter's floor (a collapsed cloud keeps exploring)
OPT_COV_EVERY = 13  # propagate the covariances every this many samples (and before updates)
OPT_ROUGH_KERNEL = 14  # resampling.ROUGHEN_*: off, Gordon, Liu–West (the [filter] settings)
OPT_ROUGH_SHRINK = 15  # Liu–West's shrinkage a (1: none)
N_COUNTS = 8
COUNT_FLOORED = 4  # covariances repaired (rounding made them indefinite: repair_covariance)
COUNT_NONFINITE = 5  # the IMU sample at which a navigator's state turned non-finite
COUNT_DOWNWEIGHTED = 6  # fixes beyond the gate taken with their R inflated to meet it
COUNT_SAT_DOWNWEIGHTED = 7  # satellites' measurements likewise (tight coupling; navigator 0's)
N_OPT = 16

# output columns of the error-state spread
N_OUT_STD = 15


def describe_filter(method: str, navigators: int) -> str:
    """What a 3-D run's filter is, in words, for its summary and report (``method`` as the
    command line names it: ``ekf`` or ``rbpf``)."""
    if method == "ekf" or navigators == 1:
        return "closed-loop error-state EKF"
    return (
        f"a bank of {navigators} closed-loop error-state EKFs resampled on their innovation "
        "likelihoods, jittered in heading (a Gaussian-sum particle filter; not "
        "Rao-Blackwellised: each Kalman correction moves its own navigator's heading)"
    )


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """An angle [rad] wrapped into [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def gated_update(
    p: np.ndarray,
    x: np.ndarray,
    hmat: np.ndarray,
    dz: np.ndarray,
    r_decl: np.ndarray,
    rows: np.ndarray,
    gate_rows: np.ndarray,
    kinds: np.ndarray,
    ad: np.ndarray,
    t_now: float,
    theta: np.ndarray,
    nis_acc: np.ndarray,
    w_nav: float,
    n_p: int,
    rejected: int,
    release: float,
    gate: float,
    learn_gated: bool = True,
) -> tuple[float, bool, bool, int, float]:
    """One navigator's update of ``rows`` under a gate on ``gate_rows``, as the fixes take
    it: the NIS of the gate rows at the noise the filter now gives them (λ̂ R, the scales
    forgotten to ``t_now``: after an outage they have relaxed towards 1 before the gate,
    the inflation and the weight read them). Beyond ``gate``, while ``rejected``
    (this navigator's run of refusals) is under ``release``, the measurement is
    down-weighted, not dropped (Huber-like): R is inflated until its NIS meets the gate
    (NIS(c) falls with c, slower than 1/c, so c ← c·NIS(c)/gate climbs to the root from
    below). Then :func:`vb_update`. Returns the log-weight the navigator takes (in a bank,
    a down-weighted measurement still weighs the navigator on its full evidence: an
    off-heading hypothesis must not escape it by being down-weighted), whether it was
    taken at full weight, whether this ended a run of refusals that reached ``release``,
    the new run length and the inflation of R (1: taken at full weight). With ``learn_gated``
    False a down-weighted measurement teaches the noise scales nothing (a satellite in
    multipath says nothing of the others' noise)."""
    n_rows = len(kinds)
    for a in range(n_rows):
        if kinds[a] >= 0:  # −1: a row of fixed σ, no scale learnt (as vb_update reads it)
            adapt_forget(ad, kinds[a], t_now, theta)
    lam = np.ones(n_rows)
    for a in range(n_rows):
        if kinds[a] >= 0:
            lam[a] = adapt_scale(ad, kinds[a], theta)
    r_used = np.empty(n_rows)
    for a in range(n_rows):
        r_used[a] = r_decl[a] * lam[a]
    nis, _ = _nis(p, hmat, dz, r_used, gate_rows)
    infl = 1.0
    accepted = False
    released = False
    if nis > gate and rejected < release:
        rejected += 1
        for _it in range(6):
            for a in range(n_rows):
                r_used[a] = r_decl[a] * infl
                r_used[a] *= lam[a]
            nis_c, _ = _nis(p, hmat, dz, r_used, gate_rows)
            if nis_c <= gate * 1.01:
                break
            infl *= nis_c / gate
    else:
        if rejected >= release:
            released = True
        rejected = 0
        accepted = True
    ll_full = 0.0
    if infl > 1.0 and n_p > 1:
        for a in range(n_rows):
            r_used[a] = r_decl[a] * lam[a]
        ll_full = _nis(p, hmat, dz, r_used, rows)[1]
    if infl > 1.0:
        # the monitor counts the NIS as it was, not as inflated, split over the gate rows'
        # kinds by their rows (the fixes' position: 2 horizontal, 1 down)
        n_gate = float(len(gate_rows))
        for kd in range(nis_acc.shape[0]):
            cnt = 0.0
            for m in gate_rows:
                if kinds[m] == kd:
                    cnt += 1.0
            if cnt > 0.0:
                nis_acc[kd, 0] += w_nav * nis * cnt / n_gate
                nis_acc[kd, 1] += w_nav * cnt
    if infl > 1.0 and not learn_gated:
        # R as judged (λ̂ R, inflated), no scale learnt from it
        for a in range(n_rows):
            r_used[a] = r_decl[a] * lam[a]
        ll = vb_update(
            p, x, hmat, dz, r_used, infl, rows, np.full(n_rows, -1), ad, t_now, theta,
            nis_acc, 0.0,
        )  # fmt: skip
    else:
        ll = vb_update(
            p, x, hmat, dz, r_decl, infl, rows, kinds, ad, t_now, theta, nis_acc,
            0.0 if infl > 1.0 else w_nav,
        )  # fmt: skip
    return (ll_full if infl > 1.0 and n_p > 1 else ll), accepted, released, rejected, infl


@njit(cache=True)
def _nis(p, hmat, dz, r_var, rows) -> tuple[float, float]:
    """Normalised innovation squared of the rows taken jointly, dzᵀ S⁻¹ dz with S = H P Hᵀ +
    R, and the joint Gaussian log-likelihood −½(NIS + log det S + m log 2π)."""
    m = len(rows)
    s = np.zeros((m, m))
    v = np.zeros(m)
    n = p.shape[0]
    ph = np.zeros((n, m))
    for b in range(m):
        rb = rows[b]
        v[b] = dz[rb]
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += p[i, j] * hmat[rb, j]
            ph[i, b] = acc
    for a in range(m):
        ra = rows[a]
        for b in range(m):
            acc = 0.0
            for i in range(n):
                acc += hmat[ra, i] * ph[i, b]
            s[a, b] = acc
        s[a, a] += r_var[ra]
    sol = np.linalg.solve(s, v)
    out = 0.0
    for a in range(m):
        out += v[a] * sol[a]
    _, logdet = np.linalg.slogdet(s)
    return out, -0.5 * (out + logdet + m * math.log(2.0 * math.pi))


@njit(cache=True)
def _finite_state(q: np.ndarray, vel: np.ndarray, llh: np.ndarray) -> bool:
    for a in range(3):
        if not (math.isfinite(vel[a]) and math.isfinite(llh[a]) and math.isfinite(q[a])):
            return False
    return math.isfinite(q[3])


@njit(cache=True, nogil=True)
def ins_bank_run(
    t: np.ndarray,
    w_raw: np.ndarray,
    f_raw: np.ndarray,
    static: np.ndarray,
    gnss_t: np.ndarray,
    gnss_llh: np.ndarray,
    gnss_vel: np.ndarray,
    gnss_std: np.ndarray,
    gnss_vstd: np.ndarray,
    gnss_use: np.ndarray,
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    sa: np.ndarray,
    sg: np.ndarray,
    aux: np.ndarray,
    adapt: np.ndarray,
    p: np.ndarray,
    logw: np.ndarray,
    theta: np.ndarray,
    opts: np.ndarray,
    k_start: int,
    rng: np.random.Generator,
    rec_p: np.ndarray,
    rec_phi: np.ndarray,
    rec_qd: np.ndarray,
    rec_du: np.ndarray,
    rec_k: np.ndarray,
    rec_n: np.ndarray,
    lines: tuple,
    raw: tuple,
    progress: np.ndarray,
    carry: tuple,
    k_to: int,
    k_last: int,
):
    """Run N navigators with an error-state Kalman filter each over the IMU samples
    ``k_start+1 …`` (see the module notes). All state arrays have N rows and are advanced in
    place. IMU in the vehicle frame (FRD): ``w_raw`` [rad/s], ``f_raw`` [m/s²]; ``static``
    flags standstill samples; GNSS fixes (antenna) in GPST-relative seconds ``gnss_t`` with
    ``gnss_llh`` (rad, rad, m), ``gnss_vel`` NED (NaN: none), ``gnss_std``/``gnss_vstd`` NED
    sigmas (NaN: the model's defaults) and ``gnss_use`` (False inside an outage).

    Returns the output times' indices, the weighted mean position (llh), velocity (NED),
    roll-pitch-yaw, biases, the standard deviations of the 15 core error states (including
    the spread between particles), the ESS, counts (GNSS used, rejected, resamplings, …),
    the time offset's mean and the north–east position covariance [m²] (likewise), the
    aiding kinds' σ factors and NIS, and per satellite slot (tight coupling) the weighted
    belief that it is in multipath (the bank's) and its pseudorange weight as a share of
    its full weight (both filters; NaN where it was not measured).

    For the smoother (the EKF, N = 1; ``rec_p`` with rows, else none is kept) each covariance
    propagation is recorded as it starts: P before it, Φ and the diagonal of Q, the sample,
    and (``rec_du``) the sum of the corrections fed back into the nominal right after it, in
    the error convention; ``rec_n[0]`` counts them.

    ``lines`` (:func:`line_records`; arrays with no rows: none) serves the EKF bank's
    smoother: the bank records each resampling's sample, ancestors, every copy's heading
    jitter and the jitter's variance (``res_k``, ``res_anc``, ``res_dpsi``, ``res_var``;
    ``res_n[0]`` counts them); a one-navigator replay of an ancestral line gets the jitters
    its line met (``jit_k``, ``jit_dpsi``, ``jit_var``) and applies them where the bank did
    (the heading turned, the variance added), recording each as a correction the nominal
    took.

    ``raw`` (:func:`raw_records`; no epochs: loosely coupled) holds the satellites'
    measurements of a tightly coupled run, taken at their epochs as the fixes are
    (:func:`_raw_epoch`): epoch times [s, run clock], each epoch's first row (one more
    entry, the end), per row the satellite's ECEF position [m] and velocity [m/s], the
    corrected pseudorange [m] and range rate [m/s], their variances, the system's clock
    column and whether the row is used (False: inside an outage beyond its K satellites).

    ``progress[0]`` is set to the samples done as the run goes (read by a progress bar from
    another thread: the kernel releases the GIL).

    ``carry`` (:func:`kernel_carry`) holds everything the loop keeps from one sample to the
    next that is not a navigator's state (the next fix and epoch, the sums since the last
    propagation, the velocity increments, the counts, …): one call advances the samples
    from the carry's next one up to ``k_to`` (exclusive) and leaves it ready for the next
    call, so a stream is filtered block by block as the samples arrive and ends bit for bit
    where one call over the same samples does (``tests/test_live.py``). ``k_last``: the
    log's last sample, where the covariance is propagated to the last output whatever its
    rate (-1: not known yet, a stream's).
    """
    jit_k, jit_dpsi, res_k, res_anc, res_dpsi, res_n, jit_var, res_var = lines
    c_int, c_flt, mp, mp_t, mp_w, seen_t, dv_buf, rejected, wbuf, w_sum, w_acc, f_acc = carry[:12]
    nis_acc, counts = carry[12], carry[13]
    raw_t = raw[0]
    # the next fix, the next raw epoch, the next replayed jitter, the samples summed for the
    # standstill's rate; the ESS, the time summed for the propagation, the raw epochs' interval
    j, jr, jn, n_sum = c_int[0], c_int[1], c_int[2], c_int[3]
    ess, dt_acc, dt_raw = c_flt[0], c_flt[1], c_flt[2]
    n_slot = mp.shape[1]
    n_buf = dv_buf.shape[1]
    record = rec_p.shape[0] > 0 and q.shape[0] == 1
    n_p = q.shape[0]
    n = p.shape[1]
    nc = core_states(n, theta)
    n_clk = n - nc
    k_from = c_int[4]
    k_to = min(k_to, t.size)
    out_every = int(opts[OPT_OUT_EVERY])
    # the outputs of samples k_from … k_to-1: those (k - k_start) % out_every == 0
    first_out = k_from + (-(k_from - k_start)) % out_every
    n_out = (k_to - 1 - first_out) // out_every + 1 if k_to > first_out else 0
    o_idx = np.empty(n_out, np.int64)
    o_llh = np.empty((n_out, 3))
    o_vel = np.empty((n_out, 3))
    o_rpy = np.empty((n_out, 3))
    o_ba = np.empty((n_out, 3))
    o_bg = np.empty((n_out, 3))
    o_std = np.empty((n_out, N_OUT_STD))
    o_cne = np.empty(n_out)
    o_ess = np.empty(n_out)
    o_tau = np.empty(n_out)
    # each aiding kind's σ factor √λ̂ (weighted over the bank) and its NIS and rows since the
    # last output (the navigators' mean), for the consistency monitor
    o_sig = np.empty((n_out, N_KINDS))
    o_mp = np.zeros((n_out, n_slot))
    o_w = np.zeros((n_out, n_slot))
    o_nis = np.zeros((n_out, N_KINDS, 2))
    w_nav = 1.0 / n_p
    rows2, rows3, rows6 = np.arange(2), np.arange(3), np.arange(6)
    x = np.zeros(n)
    p_floor = variance_floor(n, theta)
    p_work = np.zeros((n, n))
    if k_from == k_start:  # the fixes and epochs the start has seen are not updates
        while j < gnss_t.size and gnss_t[j] <= t[k_start]:
            j += 1
        while jr < raw_t.size and raw_t[jr] <= t[k_start]:
            jr += 1
    o = 0
    cov_every = max(1, int(opts[OPT_COV_EVERY]))
    zupt_every = int(opts[OPT_ZUPT_EVERY])
    nhc_every = int(opts[OPT_NHC_EVERY])
    # the covariance is propagated over stretches of samples with the stretch's mean rate and
    # force (the nominal is mechanized at every sample): its dynamics are slow, its cost is
    # most of a navigator's
    if counts[COUNT_NONFINITE] >= 0:
        k_to = k_from  # a navigator turned non-finite in an earlier call: the run is over
    k = k_from
    for k in range(k_from, k_to):
        progress[0] = k - k_start
        if k > k_start:
            dt = t[k] - t[k - 1]
            dt_prev = t[k - 1] - t[k - 2] if k - 1 > k_start else 0.0
            beta_e = math.exp(-dt / theta[TH_GNSS_GM_TAU]) if gnss_error_index(nc) >= 0 else 1.0
            for i in range(n_p):
                wc, fc = corrected_imu(w_raw[k], f_raw[k], bg[i], ba[i], sg[i], sa[i], nc)
                wp, fp = corrected_imu(w_raw[k - 1], f_raw[k - 1], bg[i], ba[i], sg[i], sa[i], nc)
                v_before = vel[i].copy()
                mechanize_step(
                    q[i], vel[i], llh[i], wc * dt, fc * dt, wp * dt_prev, fp * dt_prev, dt
                )
                dv_buf[i, k % n_buf] = vel[i] - v_before
                if not _finite_state(q[i], vel[i], llh[i]):
                    counts[COUNT_NONFINITE] = k
                for a in range(3):
                    w_sum[i, a] += wc[a]
                    w_acc[i, a] += wc[a] * dt
                    f_acc[i, a] += fc[a] * dt
                    aux[i, AUX_E + a] *= beta_e  # the GNSS error's mean decays between fixes
                if n_clk > 0:  # the receiver clock's nominal runs at its drift
                    aux[i, AUX_CLK] += aux[i, AUX_CLK + n_clk - 1] * dt
            if counts[COUNT_NONFINITE] >= 0:
                break
            dt_acc += dt
            n_sum += 1
            update_due = (
                (k - k_start) % cov_every == 0
                or k % zupt_every == 0
                or k % nhc_every == 0
                or (j < gnss_t.size and gnss_t[j] <= t[k])
                or (jr < raw_t.size and raw_t[jr] <= t[k])
                or k == k_last
            )
            if update_due and dt_acc > 0.0:
                for i in range(n_p):
                    if record and rec_n[0] < rec_p.shape[0]:
                        r = rec_n[0]
                        phi, qd = error_transition(
                            n, q[i], vel[i], llh[i], w_acc[i] / dt_acc, f_acc[i] / dt_acc,
                            dt_acc, theta,
                        )  # fmt: skip
                        rec_p[r] = p[i]
                        rec_phi[r] = phi
                        rec_qd[r] = qd
                        rec_du[r] = 0.0
                        rec_k[r] = k
                        rec_n[0] = r + 1
                        propagate_with(p[i], phi, qd)
                    else:
                        propagate_covariance(
                            p[i],
                            q[i],
                            vel[i],
                            llh[i],
                            w_acc[i] / dt_acc,
                            f_acc[i] / dt_acc,
                            dt_acc,
                            theta,
                        )
                    counts[COUNT_FLOORED] += repair_covariance(p[i], p_floor, p_work)
                w_acc[:, :] = 0.0
                f_acc[:, :] = 0.0
                dt_acc = 0.0
            # --- standstill: zero velocity, zero angular rate (the mean since the last one)
            if opts[OPT_ZUPT] > 0 and static[k] and k % int(opts[OPT_ZUPT_EVERY]) == 0:
                for i in range(n_p):
                    # a smooth cruise looks static to the IMU: the navigator's own speed
                    # must agree before the update may pin it to zero
                    sp = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2)
                    if sp > opts[OPT_ZUPT_MAX_SPEED]:
                        continue
                    # no rate averaged yet (the start's own sample): the angular-rate rows
                    # are skipped (NaN), the zero velocity taken
                    w_mean = w_sum[i] / n_sum if n_sum > 0 else np.full(3, np.nan)
                    hz, dzz, rz = zupt_rows(q[i], vel[i], llh[i, 0], w_mean, n, theta)
                    logw[i] += vb_update(
                        p[i], x, hz, dzz, rz, 1.0, rows6, ZUPT_ROW_KINDS,
                        adapt[i], t[k], theta, nis_acc, w_nav,
                    )  # fmt: skip
                    if record and rec_n[0] > 0:
                        rec_du[rec_n[0] - 1] += x
                    apply_correction(
                        x, q[i], vel[i], llh[i], ba[i], bg[i], sa[i], sg[i], aux[i], theta
                    )
            # --- moving: no sideways or vertical body velocity
            elif opts[OPT_NHC] > 0 and not static[k] and k % int(opts[OPT_NHC_EVERY]) == 0:
                for i in range(n_p):
                    sp = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2)
                    if sp < opts[OPT_NHC_MIN_SPEED]:
                        continue
                    wc, _ = corrected_imu(w_raw[k], f_raw[k], bg[i], ba[i], sg[i], sa[i], nc)
                    hn, dzn, rn = nhc_rows(q[i], vel[i], wc, n, theta)
                    logw[i] += vb_update(
                        p[i], x, hn, dzn, rn, 1.0, rows2, NHC_ROW_KINDS, adapt[i], t[k],
                        theta, nis_acc, w_nav,
                    )  # fmt: skip
                    if record and rec_n[0] > 0:
                        rec_du[rec_n[0] - 1] += x
                    apply_correction(
                        x, q[i], vel[i], llh[i], ba[i], bg[i], sa[i], sg[i], aux[i], theta
                    )
            if not static[k] or k % int(opts[OPT_ZUPT_EVERY]) == 0:
                w_sum[:, :] = 0.0  # the ZARU averages the rate over a stretch of standstill
                n_sum = 0
            # --- GNSS fixes up to this sample (the fix is lag seconds old)
            had_fix = False
            while j < gnss_t.size and gnss_t[j] <= t[k]:
                if gnss_use[j]:
                    had_fix = True
                    lag = t[k] - gnss_t[j]
                    r6 = np.empty(6)
                    for a in range(3):
                        sd = gnss_std[j, a]
                        r6[a] = (sd if math.isfinite(sd) and sd > 0 else theta[TH_GNSS_SIGMA]) ** 2
                        vs = gnss_vstd[j, a]
                        r6[3 + a] = (
                            vs if math.isfinite(vs) and vs > 0 else theta[TH_GNSS_VEL_SIGMA]
                        ) ** 2
                    use_vel = opts[OPT_GNSS_VEL] > 0 and math.isfinite(gnss_vel[j, 0])
                    any_ok = False
                    released = False
                    for i in range(n_p):
                        wc, _ = corrected_imu(w_raw[k], f_raw[k], bg[i], ba[i], sg[i], sa[i], nc)
                        span = lag + theta[TH_GNSS_VEL_LAG]
                        dv_back = _velocity_change(dv_buf[i], t, k, k_start, span)
                        # the acceleration then, for the time offset's share: the span's mean
                        # (the last sample's when the span is empty)
                        if span > 0.0:
                            acc_back = dv_back / span
                        else:
                            acc_back = dv_buf[i, k % n_buf] / max(t[k] - t[k - 1], 1e-6)
                        hg, dzg = gnss_rows(
                            q[i],
                            vel[i],
                            llh[i],
                            wc,
                            gnss_llh[j],
                            gnss_vel[j],
                            lag,
                            n,
                            theta,
                            aux[i],
                            dv_back,
                            acc_back,
                        )
                        rows = rows6 if use_vel else rows3
                        ll, accepted, run_ended, rejected[i], _ = gated_update(
                            p[i], x, hg, dzg, r6, rows, rows3, GNSS_ROW_KINDS, adapt[i], t[k],
                            theta, nis_acc, w_nav, n_p, rejected[i], opts[OPT_GATE_RELEASE],
                            theta[TH_GNSS_GATE],
                        )  # fmt: skip
                        logw[i] += ll
                        any_ok = any_ok or accepted
                        released = released or run_ended
                        if record and rec_n[0] > 0:
                            rec_du[rec_n[0] - 1] += x
                        apply_correction(
                            x, q[i], vel[i], llh[i], ba[i], bg[i], sa[i], sg[i], aux[i], theta
                        )
                    if released:
                        counts[3] += 1
                    counts[0] += 1
                    if not any_ok:  # no navigator took it at its full weight
                        counts[COUNT_DOWNWEIGHTED] += 1
                j += 1
            # --- satellites' measurements up to this sample (tight coupling)
            while jr < raw_t.size and raw_t[jr] <= t[k]:
                lag = t[k] - raw_t[jr]
                n_taken = 0
                for i in range(n_p):
                    wc, _ = corrected_imu(w_raw[k], f_raw[k], bg[i], ba[i], sg[i], sa[i], nc)
                    dv_back = _velocity_change(dv_buf[i], t, k, k_start, lag)
                    if lag > 0.0:
                        acc_back = dv_back / lag
                    else:
                        acc_back = dv_buf[i, k % n_buf] / max(t[k] - t[k - 1], 1e-6)
                    ll, taken, down = _raw_epoch(
                        raw, jr, q[i], vel[i], llh[i], ba[i], bg[i], sa[i], sg[i], aux[i],
                        p[i], x, wc, lag, dv_back, acc_back, n, theta, adapt[i], t[k],
                        nis_acc, w_nav, n_p, rec_du, rec_n, record, mp[i], mp_t[i], mp_w[i], dt_raw,
                    )  # fmt: skip
                    logw[i] += ll
                    n_taken = max(n_taken, taken)
                    counts[COUNT_SAT_DOWNWEIGHTED] += down if i == 0 else 0
                if n_taken > 0:
                    had_fix = True
                    counts[0] += 1
                for row in range(raw[1][jr], raw[1][jr + 1]):
                    if raw[9][row]:
                        seen_t[raw[10][row]] = t[k]
                jr += 1
            # --- particles: normalise, resample and roughen the heading
            if n_p > 1 and had_fix:
                lse, ess = normalise_log_weights(logw, wbuf)
                if not math.isfinite(lse):
                    raise ValueError("all particle weights vanished")
                if ess < opts[OPT_ESS] * n_p:
                    counts[2] += 1
                    anc, dpsi, sig2 = roughen_headings(q, wbuf, opts, rng)
                    q[:] = q[anc].copy()
                    vel[:] = vel[anc].copy()
                    llh[:] = llh[anc].copy()
                    ba[:] = ba[anc].copy()
                    bg[:] = bg[anc].copy()
                    sa[:] = sa[anc].copy()
                    sg[:] = sg[anc].copy()
                    aux[:] = aux[anc].copy()
                    adapt[:] = adapt[anc].copy()  # the noise scales are the navigator's state
                    mp[:] = mp[anc].copy()  # and so are its satellites' multipath indicators
                    mp_t[:] = mp_t[anc].copy()
                    mp_w[:] = mp_w[anc].copy()
                    p[:] = p[anc].copy()
                    rejected[:] = rejected[anc].copy()
                    # and what each navigator has summed of its own corrected IMU since the
                    # last covariance propagation and standstill update: a copy's sums are
                    # its parent's, not the slot's previous occupant's
                    w_sum[:] = w_sum[anc].copy()
                    dv_buf[:] = dv_buf[anc].copy()
                    w_acc[:] = w_acc[anc].copy()
                    f_acc[:] = f_acc[anc].copy()
                    logw[:] = -math.log(n_p)
                    keep = res_n[0] < res_anc.shape[0]
                    if keep:
                        res_k[res_n[0]] = k
                        res_anc[res_n[0]] = anc
                        res_dpsi[res_n[0]] = 0.0
                        res_var[res_n[0]] = sig2
                    for i in range(n_p):
                        # turned as a replayed line is (by its recorded change, 0 too), so
                        # the replay ends bit for bit where this copy does
                        _turn_heading(q[i], vel[i], dpsi[i])
                        # the copy's heading now differs from its parent's estimate by a
                        # draw of variance σ²: its own filter's heading variance grows by
                        # that much (P stays its error's covariance; see _output)
                        p[i, ATT + 2, ATT + 2] += sig2
                        if keep:
                            res_dpsi[res_n[0], i] = dpsi[i]
                    if keep:
                        res_n[0] += 1
            # --- a replayed line: the heading jitters its particle met, where it met them
            while jn < jit_k.size and jit_k[jn] == k:
                v0, v1 = vel[0, 0], vel[0, 1]
                _turn_heading(q[0], vel[0], jit_dpsi[jn])
                p[0, ATT + 2, ATT + 2] += jit_var[jn]
                if record and rec_n[0] > 0:
                    # the nominal moved, the error estimate did not: in the error convention
                    # (truth = estimate − error) a correction of ψ_D = dψ and δv = v − v'
                    r = rec_n[0] - 1
                    rec_du[r, ATT + 2] += jit_dpsi[jn]
                    rec_du[r, V_] += v0 - vel[0, 0]
                    rec_du[r, V_ + 1] += v1 - vel[0, 1]
                jn += 1
        if (k - k_start) % out_every == 0:
            _output(
                o,
                k,
                q,
                vel,
                llh,
                ba,
                bg,
                p,
                logw,
                wbuf,
                o_idx,
                o_llh,
                o_vel,
                o_rpy,
                o_ba,
                o_bg,
                o_std,
                o_cne,
            )
            # the ESS of the weights now: the constraints and standstill updates move them
            # between fixes too (the resampling decision is taken at fixes)
            acc_w2 = 0.0
            for i in range(n_p):
                acc_w2 += wbuf[i] * wbuf[i]
            o_ess[o] = 1.0 / acc_w2
            acc_tau = 0.0
            for i in range(n_p):
                acc_tau += wbuf[i] * aux[i, AUX_TAU]
            o_tau[o] = acc_tau
            for sl in range(n_slot):
                acc_m = 0.0
                for i in range(n_p):
                    acc_m += wbuf[i] * mp[i, sl]
                # a satellite not measured for two epochs has no judgement now (NaN)
                o_mp[o, sl] = acc_m if t[k] - seen_t[sl] <= 2.0 * dt_raw + 1e-9 else np.nan
                acc_m = 0.0
                for i in range(n_p):
                    acc_m += wbuf[i] * mp_w[i, sl]
                o_w[o, sl] = acc_m if t[k] - seen_t[sl] <= 2.0 * dt_raw + 1e-9 else np.nan
            for kd in range(N_KINDS):
                acc_s = 0.0
                for i in range(n_p):
                    acc_s += wbuf[i] * math.sqrt(adapt_scale(adapt[i], kd, theta))
                o_sig[o, kd] = acc_s
                o_nis[o, kd, 0] = nis_acc[kd, 0]
                o_nis[o, kd, 1] = nis_acc[kd, 1]
                nis_acc[kd, 0] = 0.0
                nis_acc[kd, 1] = 0.0
            o += 1
    # where the next call goes on (a navigator turned non-finite: nowhere, the run stops)
    c_int[0], c_int[1], c_int[2], c_int[3] = j, jr, jn, n_sum
    c_int[4] = k_to if counts[COUNT_NONFINITE] < 0 else k_from
    c_flt[0], c_flt[1] = ess, dt_acc
    return (
        o_idx[:o],
        o_llh[:o],
        o_vel[:o],
        o_rpy[:o],
        o_ba[:o],
        o_bg[:o],
        o_std[:o],
        o_ess[:o],
        counts,
        o_tau[:o],
        o_cne[:o],
        o_sig[:o],
        o_nis[:o],
        o_mp[:o],
        o_w[:o],
    )


@njit(cache=True)
def _raw_epoch(
    raw: tuple,
    jr: int,
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    sa: np.ndarray,
    sg: np.ndarray,
    aux: np.ndarray,
    p: np.ndarray,
    x: np.ndarray,
    wc: np.ndarray,
    lag: float,
    dv_back: np.ndarray,
    acc_back: np.ndarray,
    n: int,
    theta: np.ndarray,
    ad: np.ndarray,
    t_now: float,
    nis_acc: np.ndarray,
    w_nav: float,
    n_p: int,
    rec_du: np.ndarray,
    rec_n: np.ndarray,
    record: bool,
    mp: np.ndarray,
    mp_t: np.ndarray,
    mp_w: np.ndarray,
    dt_epoch: float,
) -> tuple[float, int, int]:
    """One navigator's update with the satellites of raw epoch ``jr`` (``lag`` seconds
    before its state): each satellite's pseudorange and range rate in turn
    (:func:`pfnav.models.strapdown.range_rows`), fed back before the next satellite is
    predicted, in the order of their NIS at the epoch's prior, smallest first (the
    consistent ones tighten the state before a satellite in multipath is judged).

    The EKF (one navigator) takes each satellite under its own gate (``TH_RAW_GATE`` on the
    range's NIS; beyond it the satellite's R is inflated until it meets it, never dropped:
    Huber). A bank (``n_p`` > 1) instead carries, in each navigator, a belief that each
    satellite is in multipath (``mp``, by satellite slot; ``mp_t`` when each was last
    judged): a two-state Markov chain — entered at ``TH_MP_RATE`` per second, left after
    ``TH_MP_DURATION`` seconds on average, predicted over the time since it was last
    judged — under which the satellite's noise is ``TH_MP_SIGMA_FACTOR`` times its σ. The
    innovation's likelihood under each state gives the posterior belief; the navigator is
    weighted by the likelihood under their mixture and updated with both hypotheses, the
    mixture of the two Gaussians collapsed to its moments (GPB1). So a satellite in
    multipath loses weight instead of pulling the solution. **Approximation named**: the
    multipath hypothesis's update is itself under the raw gate — a bias beyond f σ is taken
    at the gate's weight, as the EKF takes it, while its likelihood (the belief, the
    navigator's weight) stays the f-σ Gaussian's: one scale standing for a heavy tail (a
    30 m bias on two satellites had pulled the bank to 0.076 m against the EKF's 0.038;
    now 0.038, ``benchmarks/multipath.py``). ``mp_w`` holds each satellite's last weight,
    as a share of its full weight (the EKF's 1/c; the bank's (1 − P) + P/f²_gated).
    (Drawing the state per
    navigator instead — a mixture Kalman filter — left clean satellites held in multipath
    for a second at a time on the walk: 0.42–0.73 m over three seeds against the EKF's
    0.39.) Returns the log-likelihood, the satellites taken and those down-weighted (the
    EKF's inflated, the bank's believed in multipath by navigator 0 over a half)."""
    _, raw_lo, rs, vs, pr, rate, pr_var, rate_var, system, use, slot = raw
    lo, hi = raw_lo[jr], raw_lo[jr + 1]
    m = hi - lo
    zero = np.zeros(3)
    kinds = np.array([KIND_PR, KIND_DOPPLER])
    rows2 = np.arange(2)
    rows1 = np.arange(1)
    r2 = np.empty(2)
    # the order: each satellite's NIS at the prior
    h_ant, dz_ant = gnss_rows(q, vel, llh, wc, llh, zero, lag, n, theta, aux, dv_back, acc_back)
    pos_e, vel_e, r_ne = antenna_ecef(llh, dz_ant)
    score = np.full(m, np.inf)
    for a in range(m):
        row = lo + a
        if not use[row]:
            continue
        hr, dzr = range_rows(
            h_ant, pos_e, vel_e, r_ne, rs[row], vs[row], pr[row], rate[row], system[row], lag,
            n, theta, aux,
        )  # fmt: skip
        r2[0] = pr_var[row]
        nis1, _ = _nis(p, hr, dzr, r2, rows1)
        score[a] = nis1
    order = np.argsort(score)
    ll = 0.0
    taken = 0
    down = 0
    for b in range(m):
        a = order[b]
        if not math.isfinite(score[a]):
            break
        row = lo + a
        h_ant, dz_ant = gnss_rows(q, vel, llh, wc, llh, zero, lag, n, theta, aux, dv_back, acc_back)
        pos_e, vel_e, r_ne = antenna_ecef(llh, dz_ant)
        hr, dzr = range_rows(
            h_ant, pos_e, vel_e, r_ne, rs[row], vs[row], pr[row], rate[row], system[row], lag,
            n, theta, aux,
        )  # fmt: skip
        r2[0] = pr_var[row]
        r2[1] = rate_var[row]
        if n_p == 1:
            lw, accepted, _, _, infl = gated_update(
                p, x, hr, dzr, r2, rows2, rows1, kinds, ad, t_now, theta, nis_acc, w_nav,
                n_p, 0, 1e18, theta[TH_RAW_GATE], False,
            )  # fmt: skip
            ll += lw
            mp_w[slot[row]] = 1.0 / infl  # the share of its full weight the gate left it
            if not accepted:
                down += 1
        else:
            sl = slot[row]
            # the noise as the filter now takes it (its learnt scales, forgotten to now as
            # the clean update will), clean and in multipath; the rate row only where there
            # is one
            adapt_forget(ad, KIND_PR, t_now, theta)
            adapt_forget(ad, KIND_DOPPLER, t_now, theta)
            lam_p = adapt_scale(ad, KIND_PR, theta)
            lam_d = adapt_scale(ad, KIND_DOPPLER, theta)
            r_c = np.array([r2[0] * lam_p, r2[1] * lam_d])
            f2 = theta[TH_MP_SIGMA_FACTOR] ** 2
            rr = rows2 if math.isfinite(dzr[1]) else rows1
            ll_c = _nis(p, hr, dzr, r_c, rr)[1]
            ll_m = _nis(p, hr, dzr, r_c * f2, rr)[1]
            # the two-state chain over the time since this satellite was last judged (an
            # outage, a satellite out of view): entered at rate a, left at rate b, it
            # relaxes towards a/(a+b) as e^(−(a+b)Δt)
            a_r = theta[TH_MP_RATE]
            b_r = 1.0 / theta[TH_MP_DURATION]
            gap = t_now - mp_t[sl] if mp_t[sl] > -1e300 else 1e9
            decay = math.exp(-(a_r + b_r) * max(gap, dt_epoch))
            pi_mp = a_r / (a_r + b_r)
            # the chain's prediction of this navigator's belief that the satellite is in
            # multipath, P(mp) = p·P(mp|mp) + (1 − p)·P(mp|clean)
            stay = pi_mp + (1.0 - pi_mp) * decay
            enter = pi_mp * (1.0 - decay)
            prior = mp[sl] * stay + (1.0 - mp[sl]) * enter
            mp_t[sl] = t_now
            a_m = math.log(max(prior, 1e-300)) + ll_m
            a_c = math.log(max(1.0 - prior, 1e-300)) + ll_c
            top = max(a_m, a_c)
            lse = top + math.log(math.exp(a_m - top) + math.exp(a_c - top))
            w_m = math.exp(a_m - lse)  # the posterior P(multipath | the innovation)
            mp[sl] = w_m
            ll += lse
            # both hypotheses' updates, their Gaussian mixture collapsed to its mean and
            # covariance (GPB1, Bar-Shalom et al. 2001 §11.6); the clean one learns the
            # noise scale only where it is the likelier
            # the multipath hypothesis's own update under the raw gate: a bias beyond f σ
            # (the chain's f is one scale of a heavy tail) is taken at the gate's weight, as
            # the EKF takes it, not at the f-σ Gaussian's
            f2_m = f2
            for _it in range(6):
                r2[0] = r_c[0] * f2_m
                r2[1] = r_c[1] * f2_m
                nis_m = _nis(p, hr, dzr, r2, rows1)[0]
                if not math.isfinite(nis_m) or nis_m <= theta[TH_RAW_GATE] * 1.01:
                    break
                f2_m *= nis_m / theta[TH_RAW_GATE]
            r2[0] = pr_var[row]
            r2[1] = rate_var[row]
            p_m = p.copy()
            x_m = x.copy()
            vb_update(p_m, x_m, hr, dzr, r_c, f2_m, rows2, NO_KINDS, ad, t_now, theta, nis_acc, 0.0)
            clean_kinds = kinds if w_m < 0.5 else NO_KINDS
            r_cl = r2 if w_m < 0.5 else r_c
            vb_update(
                p, x, hr, dzr, r_cl, 1.0, rows2, clean_kinds, ad, t_now, theta, nis_acc,
                w_nav * (1.0 - w_m),
            )  # fmt: skip
            w_c = 1.0 - w_m
            for a1 in range(n):
                d1 = x[a1] - x_m[a1]
                for a2 in range(n):
                    d2 = x[a2] - x_m[a2]
                    p[a1, a2] = w_c * p[a1, a2] + w_m * p_m[a1, a2] + w_c * w_m * d1 * d2
            for a1 in range(n):
                x[a1] = w_c * x[a1] + w_m * x_m[a1]
            # its weight, a share of the full one: clean, or in multipath at 1/f² (less
            # where the gate inflated that further)
            mp_w[sl] = w_c + w_m / f2_m
            if w_m > 0.5:
                down += 1
        taken += 1
        if record and rec_n[0] > 0:
            rec_du[rec_n[0] - 1] += x
        apply_correction(x, q, vel, llh, ba, bg, sa, sg, aux, theta)
    return ll, taken, down


NO_KINDS = np.array([-1, -1])


def raw_records(ranges=None, use: np.ndarray | None = None) -> tuple:
    """The kernel's ``raw`` tuple: a tightly coupled run's satellite measurements
    (:class:`pfnav.gnss.ranges.RangeMeasurements` on the run clock, ``use`` per row), or
    none (``ranges`` None: loosely coupled)."""
    if ranges is None:
        z3 = np.zeros((0, 3))
        z = np.zeros(0)
        return (z, np.zeros(1, np.int64), z3, z3, z, z, z, z, np.zeros(0, np.int64),
                np.zeros(0, np.bool_), np.zeros(0, np.int64))  # fmt: skip
    c = np.ascontiguousarray
    return (
        c(ranges.t, float), c(ranges.lo, np.int64), c(ranges.sat_pos_ecef, float),
        c(ranges.sat_vel_ecef, float), c(ranges.pr_m, float), c(ranges.rate_mps, float),
        c(ranges.pr_var, float), c(ranges.rate_var, float), c(ranges.system, np.int64),
        c(ranges.use if use is None else use, np.bool_), c(ranges.slot, np.int64),
    )  # fmt: skip


def kernel_carry(
    n_p: int, k_start: int, dt_imu_s: float, theta: np.ndarray, raw: tuple, dt_raw_s: float = 1.0
) -> tuple:
    """The loop state :func:`ins_bank_run` carries from one call to the next for ``n_p``
    navigators starting at IMU sample ``k_start``: ``dt_imu_s`` the IMU's typical interval
    [s] (it sizes the buffer of velocity increments the fixes' lags reach back into) and
    ``dt_raw_s`` the raw epochs' [s] (a satellite unmeasured for two of them has no weight
    now); ``raw`` (:func:`raw_records`) the satellite slots. A run over a whole log takes
    both intervals from the log, a stream from its first seconds (:mod:`pfnav.live`)."""
    n_slot = int(raw[10].max()) + 1 if raw[10].size > 0 else 0
    n_buf = int((theta[TH_GNSS_VEL_LAG] + 0.25) / max(dt_imu_s, 1e-4)) + 4
    ic = np.zeros(8, np.int64)
    ic[4] = k_start
    counts = np.zeros(N_COUNTS, np.int64)
    counts[COUNT_NONFINITE] = -1
    return (
        ic,
        np.array([float(n_p), 0.0, dt_raw_s, 0.0]),
        np.zeros((n_p, n_slot)),  # each navigator's multipath indicator per satellite
        np.full((n_p, n_slot), -1e308),  # when each was last judged [s]
        np.ones((n_p, n_slot)),  # its last pseudorange weight, a share of the full one
        np.full(n_slot, -1e308),  # when each satellite was last measured [s]
        # each navigator's velocity increments of its last samples, for the fixes'
        # velocities, which are the vehicle's of a moment before (TH_GNSS_VEL_LAG and the
        # fix's own lag)
        np.zeros((n_p, n_buf, 3)),
        np.zeros(n_p, np.int64),  # fixes rejected in a row
        np.empty(n_p),  # the normalised weights
        np.zeros((n_p, 3)),  # the corrected rate summed over a standstill
        np.zeros((n_p, 3)),  # the rate and force summed since the last propagation
        np.zeros((n_p, 3)),
        np.zeros((N_KINDS, 2)),  # each aiding kind's NIS and rows since the last output
        counts,
    )


def run_intervals(t: np.ndarray, k_start: int, raw: tuple) -> tuple[float, float]:
    """The IMU's and the raw epochs' typical intervals [s] over a whole log (the medians),
    as :func:`kernel_carry` takes them."""
    dt_imu = float(np.median(np.diff(t[k_start:]))) if t.size - k_start > 1 else 0.01
    dt_raw = float(np.median(np.diff(raw[0]))) if raw[0].size > 1 else 1.0
    return dt_imu, dt_raw


@njit(cache=True)
def _velocity_change(
    dv_buf: np.ndarray, t: np.ndarray, k: int, k_start: int, span: float
) -> np.ndarray:
    """How much a navigator's velocity changed (NED m/s) over the ``span`` seconds up to
    sample ``k``: its mechanization's increments of those samples (``dv_buf``, a ring over
    sample indices; the one straddling the span's start in part). The corrections fed back
    meanwhile are not in it: the velocity then is the corrected one now less the motion."""
    out = np.zeros(3)
    t_from = t[k] - span
    n_buf = dv_buf.shape[0]
    s = k
    while s > k_start and k - s < n_buf - 1 and span > 0.0:
        t_lo = t[s - 1]
        if t_lo >= t_from:
            out += dv_buf[s % n_buf]
        else:
            out += dv_buf[s % n_buf] * ((t[s] - t_from) / (t[s] - t_lo))
            break
        s -= 1
    return out


@njit(cache=True)
def roughen_headings(
    q: np.ndarray, w: np.ndarray, opts: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float]:
    """The bank's resampling and heading roughening: the ancestors, each copy's heading change
    [rad] and the variance [rad²] of its random part, σ², for navigators of attitudes ``q``
    (N, 4) and normalised weights ``w``. Touches no state: the caller copies each array by
    the ancestors, turns copy i by ``dpsi[i]`` about the down axis and adds σ² to its heading
    variance.

    The headings, as one column relative to the weighted circular mean (wrapped into
    [−π, π)), go through :func:`pfnav.filters.resampling.resample_and_roughen` with d = 1,
    under the ``[filter]`` settings (``OPT_ROUGH_KERNEL``, ``OPT_ROUGHEN``,
    ``OPT_ROUGH_SHRINK``):

    - off (``roughening = 0``): no change; the copies' headings are their ancestors'.
    - Gordon: every copy turned by N(0, σ²), σ = K·E·N^(−1/1), E the range of the headings
      after resampling (before the jitter).
    - Liu–West: ψ ← a·ψ + (1 − a)·μ + h·√V·z with μ, V the weighted mean and variance of the
      headings before resampling, h² = 1 − a²; the random part's variance σ² = h²·V. The
      headings' mean and variance are kept in expectation.

    ``OPT_JITTER_MIN`` (``rbpf_heading_jitter_deg``, default 0) floors the random part: when
    σ is below it each copy gets an extra independent N(0, floor² − σ²), so its jitter's
    variance is max(σ², floor²) under any kernel (off too)."""
    n = q.shape[0]
    cy, sy = 0.0, 0.0
    yaw = np.empty(n)
    for i in range(n):
        yaw[i] = euler_from_q(q[i])[2]
        cy += w[i] * math.cos(yaw[i])
        sy += w[i] * math.sin(yaw[i])
    ref = math.atan2(sy, cy)
    x = np.empty((n, 1))
    for i in range(n):
        x[i, 0] = wrap_pi(yaw[i] - ref)
    x_before = x[:, 0].copy()
    kernel = int(opts[OPT_ROUGH_KERNEL])
    rough_k = opts[OPT_ROUGHEN]
    shrink_a = opts[OPT_ROUGH_SHRINK]
    # the random part's variance, as the routine sizes it (it does not return it)
    sig2 = 0.0
    if kernel == ROUGHEN_LIU_WEST and n > 1 and shrink_a < 1.0:
        mu = 0.0
        for i in range(n):
            mu += w[i] * x_before[i]
        v = 0.0
        for i in range(n):
            v += w[i] * (x_before[i] - mu) ** 2
        sig2 = max(1.0 - shrink_a * shrink_a, 0.0) * v
    anc = resample_and_roughen(
        x, w, np.zeros(1, np.int64), int(opts[OPT_RESAMPLER]), kernel, rough_k, shrink_a,
        -1, -1, 0.0, rng,
    )  # fmt: skip
    if kernel == ROUGHEN_GORDON and rough_k > 0.0 and n > 1:
        lo, hi = x_before[anc[0]], x_before[anc[0]]
        for i in range(n):
            lo = min(lo, x_before[anc[i]])
            hi = max(hi, x_before[anc[i]])
        sig2 = (rough_k * n ** (-1.0) * (hi - lo)) ** 2  # as the routine forms σ
    dpsi = np.empty(n)
    for i in range(n):
        dpsi[i] = x[i, 0] - x_before[anc[i]]
    floor2 = opts[OPT_JITTER_MIN] ** 2
    if floor2 > sig2:
        top = math.sqrt(floor2 - sig2)
        for i in range(n):
            dpsi[i] += top * rng.standard_normal()
        sig2 = floor2
    return anc, dpsi, sig2


@njit(cache=True)
def _turn_heading(q: np.ndarray, vel: np.ndarray, dpsi: float) -> None:
    """Turn a navigator's heading by ``dpsi`` [rad] about the local down axis, its velocity
    (NED) with it: each heading hypothesis drives along its own nose from the start — a copy
    left moving along its parent's nose would be "corrected" back by the constraint."""
    q[:] = q_mul(q_from_rotvec(0.0, 0.0, dpsi), q)
    c_, s_ = math.cos(dpsi), math.sin(dpsi)
    vn, ve = vel[0], vel[1]
    vel[0] = c_ * vn - s_ * ve
    vel[1] = s_ * vn + c_ * ve


@njit(cache=True)
def _output(
    o, k, q, vel, llh, ba, bg, p, logw, wbuf, o_idx, o_llh, o_vel, o_rpy, o_ba, o_bg, o_std, o_cne
):
    """Weighted means and standard deviations (within-filter plus between-particle), and
    the north–east position covariance [m²] the same way (for the 2-D 95 % region).

    The covariance is the law of total variance over the bank as it stands, Σ wᵢ Pᵢ plus the
    weighted spread of the means: the moments of the Gaussian mixture the bank carries,
    whose components the next fixes weigh. Right after a roughening it does exceed the
    mixture before it, on purpose: the jitter's σ² is in each copy's P (each EKF's P must
    describe its moved nominal, or the next fix would judge a copy by a heading confidence
    it no longer has) *and*, under Gordon's kernel, in the spread between the copies too
    (σ² twice; σ = K·E/N is small: 0.2·E/N); under Liu–West's, which keeps the spread,
    once: h²·V, 4 % of the headings' spread at δ = 0.96 (tested:
    ``test_bank_liu_west_keeps_the_heading_moments``). Removing it would take a second
    covariance per navigator (its share reaches the positions through Φ); the fixes shrink
    it as they shrink P. An over-statement, never an under-statement of the heading's
    uncertainty."""
    n_p = q.shape[0]
    if n_p == 1:
        wbuf[0] = 1.0
    else:
        m = logw.max()
        acc = 0.0
        for i in range(n_p):
            wbuf[i] = math.exp(logw[i] - m)
            acc += wbuf[i]
        for i in range(n_p):
            wbuf[i] /= acc
    o_idx[o] = k
    ref = llh[0]
    mean_ned = np.zeros(3)
    mean_v = np.zeros(3)
    mean_ba = np.zeros(3)
    mean_bg = np.zeros(3)
    rp = np.zeros(2)
    cy, sy = 0.0, 0.0
    var = np.zeros(N_OUT_STD)
    cne = 0.0
    for i in range(n_p):
        wi = wbuf[i]
        d = ned_difference(llh[i], ref)
        r, pt, y = euler_from_q(q[i])
        for a in range(3):
            mean_ned[a] += wi * d[a]
            mean_v[a] += wi * vel[i, a]
            mean_ba[a] += wi * ba[i, a]
            mean_bg[a] += wi * bg[i, a]
        rp[0] += wi * r
        rp[1] += wi * pt
        cy += wi * math.cos(y)
        sy += wi * math.sin(y)
        for a in range(N_OUT_STD):
            var[a] += wi * p[i, a, a]
        cne += wi * p[i, 0, 1]
    yaw = math.atan2(sy, cy)
    # between-particle spread
    for i in range(n_p):
        wi = wbuf[i]
        d = ned_difference(llh[i], ref)
        for a in range(3):
            var[a] += wi * (d[a] - mean_ned[a]) ** 2
            var[3 + a] += wi * (vel[i, a] - mean_v[a]) ** 2
            var[9 + a] += wi * (ba[i, a] - mean_ba[a]) ** 2
            var[12 + a] += wi * (bg[i, a] - mean_bg[a]) ** 2
        cne += wi * (d[0] - mean_ned[0]) * (d[1] - mean_ned[1])
        var[ATT + 2] += wi * wrap_pi(euler_from_q(q[i])[2] - yaw) ** 2
    # back to geodetic about the reference navigator
    rn, re = radii(ref[0])
    o_llh[o, 0] = ref[0] + mean_ned[0] / (rn + ref[2])
    o_llh[o, 1] = ref[1] + mean_ned[1] / ((re + ref[2]) * math.cos(ref[0]))
    o_llh[o, 2] = ref[2] - mean_ned[2]
    for a in range(3):
        o_vel[o, a] = mean_v[a]
        o_ba[o, a] = mean_ba[a]
        o_bg[o, a] = mean_bg[a]
    o_rpy[o, 0] = rp[0]
    o_rpy[o, 1] = rp[1]
    o_rpy[o, 2] = yaw
    for a in range(N_OUT_STD):
        o_std[o, a] = math.sqrt(max(var[a], 0.0))
    o_cne[o] = cne


def line_records(
    resamplings: int = 0,
    particles: int = 1,
    jitter_k: np.ndarray | None = None,
    jitter_dpsi: np.ndarray | None = None,
    jitter_var: np.ndarray | None = None,
) -> tuple:
    """The ``lines`` argument of :func:`ins_bank_run`: room for ``resamplings`` resamplings
    of ``particles`` navigators (the EKF bank's smoother; 0: none kept), and the heading
    jitters [rad] a replayed line meets at IMU samples ``jitter_k`` with the variance each
    added to its heading's [rad²] (none: no replay; no variances: zero)."""
    jk = np.zeros(0, np.int64) if jitter_k is None else np.ascontiguousarray(jitter_k, np.int64)
    jv = np.zeros(jk.size) if jitter_var is None else np.ascontiguousarray(jitter_var, float)
    return (
        jk,
        np.zeros(0) if jitter_dpsi is None else np.ascontiguousarray(jitter_dpsi, float),
        np.empty(resamplings, np.int64),
        np.empty((resamplings, particles), np.int64),
        np.empty((resamplings, particles)),
        np.zeros(1, np.int64),
        jv,
        np.empty(resamplings),
    )


def smoother_records(capacity: int, n: int) -> tuple:
    """The record arrays :func:`ins_bank_run` fills for the smoother: room for ``capacity``
    propagations of an ``n``-state error (0: keep none). P and Φ are kept in single
    precision (7 digits: the smoother's gain needs no more), which halves what an hour costs."""
    return (
        np.empty((capacity, n, n), np.float32),
        np.empty((capacity, n, n), np.float32),
        np.empty((capacity, n)),
        np.empty((capacity, n)),
        np.empty(capacity, np.int64),
        np.zeros(1, np.int64),
    )


@njit(cache=True)
def ins_rts_backward(
    rec_p: np.ndarray,
    rec_phi: np.ndarray,
    rec_qd: np.ndarray,
    rec_du: np.ndarray,
    p_end: np.ndarray,
    sm_before: np.ndarray,
    var_before: np.ndarray,
    sm_pre: np.ndarray,
    cne_before: np.ndarray,
) -> None:
    """The Rauch–Tung–Striebel pass of the closed-loop error-state EKF over its recorded
    covariance propagations, last to first.

    The filter feeds every estimate back into its nominal, so its error estimate is zero at
    each node: the smoothed error about the nominal after the updates at propagation i's
    sample, eˢ, becomes eˢ + δuᵢ about the nominal before them (δuᵢ: the corrections fed back
    there), and the smoothed error at the node before the propagation is C (eˢ + δuᵢ),
    C = P⁺ Φᵀ (P⁻)⁺, with Pˢ = P⁺ + C (Pˢ − P⁻) Cᵀ, P⁻ = Φ P⁺ Φᵀ + Q. Fills, per record,
    ``sm_before`` and ``var_before`` (the smoothed error and its variances at the node before
    it), ``sm_pre`` (the smoothed error about the nominal just before the updates) and
    ``cne_before`` (the smoothed north–east position covariance at the node before it)."""
    n_rec, n = rec_qd.shape
    e = np.zeros(n)
    ps = p_end.copy()
    for i in range(n_rec - 1, -1, -1):
        e_pre = e + rec_du[i]
        sm_pre[i] = e_pre
        pp = rec_p[i].astype(np.float64)
        phi = rec_phi[i].astype(np.float64)
        p_minus = phi @ pp @ phi.T
        for a in range(n):
            p_minus[a, a] += rec_qd[i, a]
        c = pp @ phi.T @ np.linalg.pinv(p_minus)
        e = c @ e_pre
        ps = pp + c @ (ps - p_minus) @ c.T
        ps = 0.5 * (ps + ps.T)
        sm_before[i] = e
        for a in range(n):
            var_before[i, a] = max(ps[a, a], 0.0)
        cne_before[i] = ps[0, 1]
