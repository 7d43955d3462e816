"""The satellites' measurements a tightly coupled filter takes: each epoch's pseudoranges
and range rates, corrected for everything that does not depend on the receiver's state,
with the satellites' positions and velocities and the variances the filter gives them.

Per row (one satellite, one epoch; GPS L1 C/A and Galileo E1, as
:func:`pfnav.gnss.spp.l1_selection` takes them):

- ``pr_m`` = pseudorange + c·dt_s − group delay − ionosphere − troposphere, the satellite
  at its transmission time (:func:`pfnav.gnss.spp.satellite_states`); what is left to
  predict is the geometric range with the Earth's rotation during the flight and the
  receiver clock (:func:`pfnav.models.strapdown.range_rows`);
- ``rate_mps`` = −λ·Doppler + c·ḋt_s (the broadcast clock drift), to be predicted as the
  line of sight's velocity difference and the receiver clock's drift;
- variances: the pseudorange's of :func:`pfnav.gnss.spp.code_variance` (elevation and C/N0),
  the range rate's λ²σ_D² (the receiver's reported Doppler σ, at least
  :data:`DOPPLER_SIGMA_FLOOR_HZ`; :data:`DOPPLER_SIGMA_HZ` where none is reported) with the
  same elevation and C/N0 shape, normalised to 1 at the zenith and a strong signal. The
  filter learns a scale on each (``pseudorange``, ``doppler`` in the consistency monitor).

**Approximation named**: a pseudorange's error after the models (multipath above all) is
correlated over seconds — walk0827's single-point residuals have a correlation time of
2.9 s (the median over its satellites; 0.5–5.7 s), its Dopplers' 0.3 s (white at 4 Hz) —
but the filter takes each epoch as new. Taken as white at their own variance, a filter
averaging 4 Hz of them would claim its position known √(2τ/Δt) ≈ 5 times better than it is.
The variance is therefore scaled by 2τ/Δt (at least 1), τ the residuals' correlation time
read from the log (:func:`correlation_time`: each satellite's autocorrelation integrated to
its first zero crossing, the median over satellites) and Δt the epochs' interval: a
first-order Gauss–Markov error's power at low frequency, what a filter averaging many
epochs sees of it (Petovello, O'Keefe, Lachapelle and Cannon 2009, "Consideration of
time-correlated errors in a Kalman filter applicable to GNSS", J. Geodesy 83). The Dopplers
keep theirs.

**Approximation named**: the ionosphere, the troposphere, the elevation (mask and weights)
are evaluated at a reference position — the epoch's single-point solution, or where it has
none (too few satellites, an outage's epochs) the nearest one before it (after it at the
log's start) — not at the filter's own estimate. Both models change by under a millimetre
per 100 m of horizontal displacement and the Saastamoinen delay by about 0.3 mm per metre
of height (×1/sin el); ``tests/test_raw_gnss.py`` bounds the effect of a 1 km error of
the reference position on the corrected ranges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pfnav.gnss.ephemeris import Ephemerides
from pfnav.gnss.observations import RawObservations
from pfnav.gnss.spp import (
    BAND_HZ,
    C_MPS,
    ELEVATION_MASK_DEG,
    ERR_A_M,
    F_L1,
    SatelliteStates,
    SinglePoint,
    _az_el,
    _ecef_to_llh,
    _los,
    code_variance,
    klobuchar_m,
    l1_selection,
    saastamoinen_m,
)

DOPPLER_SIGMA_HZ = 0.2  # a Doppler's σ where the receiver reports none (RINEX)
DOPPLER_SIGMA_FLOOR_HZ = 0.05


@dataclass
class RangeMeasurements:
    """A log's satellite measurements for the filter (the module notes): ``t_gpst`` (E,)
    the epochs [s], ``lo`` (E + 1,) each epoch's first row; per row (M,) ``satellite``
    (``G10``), ``system`` (the clock column: index into ``systems``, the first the clock's
    reference), ``sat_pos_ecef``/``sat_vel_ecef`` [m, m/s] (E-frame at transmission),
    ``pr_m``, ``rate_mps`` (NaN: no Doppler), ``pr_var`` [m²], ``rate_var`` [m²/s²],
    ``el_rad``, ``cno_dbhz``, ``use``. ``clock_m`` (E, k) and ``drift_mps`` (E,): the
    single-point solution's receiver clock in this order (NaN where it has none), for the
    filter's start. ``counts``: rows taken and left out, by reason."""

    t_gpst: np.ndarray
    lo: np.ndarray
    satellite: np.ndarray
    system: np.ndarray
    systems: tuple
    sat_pos_ecef: np.ndarray
    sat_vel_ecef: np.ndarray
    pr_m: np.ndarray
    rate_mps: np.ndarray
    pr_var: np.ndarray
    rate_var: np.ndarray
    el_rad: np.ndarray
    cno_dbhz: np.ndarray
    use: np.ndarray
    clock_m: np.ndarray
    drift_mps: np.ndarray
    counts: dict = field(default_factory=dict)
    t: np.ndarray | None = None  # the epochs on the run clock [s] (set by the start)
    info: dict = field(default_factory=dict)

    @property
    def satellites(self) -> list[str]:
        """The satellites measured, in the order of their slots (:attr:`slot`)."""
        return sorted(set(self.satellite.tolist()))

    @property
    def slot(self) -> np.ndarray:
        """Each row's satellite as an index into :attr:`satellites`."""
        names = self.satellites
        return np.searchsorted(np.array(names), self.satellite).astype(np.int64)

    def __len__(self) -> int:
        return int(self.pr_m.size)

    @property
    def epoch(self) -> np.ndarray:
        """Each row's epoch index."""
        return np.repeat(np.arange(self.t_gpst.size), np.diff(self.lo))


def _reference_positions(sol: SinglePoint) -> np.ndarray:
    """Each epoch's reference position (ECEF): its own solution, else the last before it,
    else the first after it; NaN where the log has none at all."""
    pos = sol.pos_ecef
    ok = np.isfinite(pos).all(axis=1)
    out = np.full_like(pos, np.nan)
    if not ok.any():
        return out
    idx = np.where(ok, np.arange(ok.size), -1)
    last = np.maximum.accumulate(idx)
    first_ok = int(np.flatnonzero(ok)[0])
    last = np.where(last < 0, first_ok, last)
    return pos[last]


def _drift_or_nan(sol: SinglePoint) -> np.ndarray:
    if sol.clock_drift_mps is not None:
        return sol.clock_drift_mps
    return np.full(sol.t_gpst.size, np.nan)


def range_measurements(
    obs: RawObservations,
    eph: Ephemerides,
    sol: SinglePoint,
    states: SatelliteStates,
    rows_kept: np.ndarray | None = None,
    elevation_mask_deg: float = ELEVATION_MASK_DEG,
) -> RangeMeasurements:
    """The filter's measurements from the observations (the module notes), the single-point
    solution ``sol`` of the same observations as the reference positions, ``states`` the
    satellites of the rows (:func:`pfnav.gnss.spp.satellite_states`); ``rows_kept`` a mask
    of the rows that may be used (a partial outage's), the others kept with ``use`` False."""
    signals, sel = l1_selection(obs, sol.info.get("signals"))
    counts: dict = {"rows_read": int(len(obs)), "not_l1": int((~sel).sum())}
    no_eph = sel & ~states.ok
    counts["no_ephemeris"] = int(no_eph.sum())
    sel &= states.ok
    ref = _reference_positions(sol)
    ep_all = obs.epoch
    have_ref = np.isfinite(ref[ep_all]).all(axis=1)
    counts["no_reference_position"] = int((sel & ~have_ref).sum())
    sel &= have_ref
    rows = np.flatnonzero(sel)
    ep = ep_all[rows]
    rr = ref[ep]
    _, u = _los(states.rs_ecef[rows], rr)
    llh = _ecef_to_llh(rr)
    az, el = _az_el(llh, u)
    above = el >= math.radians(elevation_mask_deg)
    counts["below_mask"] = int((~above).sum())
    rows, ep, llh, az, el = rows[above], ep[above], llh[above], az[above], el[above]
    f_hz = np.array([BAND_HZ.get(str(c)[0], F_L1) for c in obs.signal[rows]])
    dion = np.zeros(rows.size)
    if eph.ion is not None:
        dion = (F_L1 / f_hz) ** 2 * klobuchar_m(
            eph.ion, obs.t_epoch[ep], llh[:, 0], llh[:, 1], az, el
        )
    dtrp = saastamoinen_m(llh[:, 2], llh[:, 0], el)
    pr = (
        obs.pseudorange_m[rows]
        + C_MPS * states.dts_s[rows]
        - states.group_delay_m[rows]
        - dion
        - dtrp
    )
    lam = C_MPS / f_hz
    d = obs.doppler_hz[rows]
    has_d = np.isfinite(d) & (d != 0.0)  # RINEX writes a Doppler not observed as blank: 0
    rate = np.where(has_d, -lam * np.where(has_d, d, 0.0) + C_MPS * states.ddts[rows], np.nan)
    sin_el = np.maximum(np.sin(el), math.sin(math.radians(5.0)))
    cno = obs.cno_dbhz[rows]
    pr_var = code_variance(sin_el, states.ura_m[rows], dion, cno)
    shape = pr_var / (3.0 * ERR_A_M**2)  # 1 at the zenith with a strong signal
    sd_hz = obs.doppler_std_hz[rows]
    sd_hz = np.where(
        np.isfinite(sd_hz), np.maximum(sd_hz, DOPPLER_SIGMA_FLOOR_HZ), DOPPLER_SIGMA_HZ
    )
    rate_var = (lam * sd_hz) ** 2 * shape
    # the pseudoranges' correlated error (the module notes), from the single-point residuals
    tau, how = correlation_time(sol.residual_m, obs.epoch, obs.satellite, obs.t_epoch)
    dt_ep = float(np.median(np.diff(obs.t_epoch))) if obs.t_epoch.size > 1 else 1.0
    factor = max(1.0, 2.0 * tau / max(dt_ep, 1e-3))
    pr_var = pr_var * factor
    info = {
        "pseudorange_correlation_s": tau,
        "pseudorange_correlation": how,
        "epoch_interval_s": dt_ep,
        "pseudorange_variance_factor": factor,
    }
    # the clock's reference: GPS where it is observed (its time scale is the log's)
    systems = tuple(sorted(signals, key=lambda s_: (s_ != "G", s_)))
    sys_col = np.array([systems.index(str(s_)) for s_ in obs.system[rows]], np.int64)
    # the single-point clock in this order (its columns are in sol.systems' order)
    clock = np.stack([sol.clock_m[:, sol.systems.index(s_)] for s_ in systems], axis=1)
    drift = _drift_or_nan(sol)
    # the receiver clock's steps taken out of the pseudoranges and the clock (the filter's
    # clock runs on as if the receiver had not stepped it), read on the reference system's
    # rows (GPS where it is observed)
    n_ep = obs.t_epoch.size
    ref_rows = sys_col == 0
    geo = np.linalg.norm(states.rs_ecef[rows] - rr[above], axis=1)
    clk_ep = epoch_clock(pr[ref_rows], geo[ref_rows], ep[ref_rows], n_ep, clock[:, 0])
    steps, jumps = clock_jumps(clk_ep, drift, obs.t_epoch)
    pr = pr - steps[ep]
    clock = clock - steps[:, None]
    info["clock_jumps"] = jumps
    order = np.argsort(ep, kind="stable")
    rows, ep = rows[order], ep[order]
    lo = np.concatenate([[0], np.cumsum(np.bincount(ep, minlength=n_ep))]).astype(np.int64)
    keep = np.ones(rows.size, bool) if rows_kept is None else np.asarray(rows_kept)[rows]
    counts["taken"] = int(rows.size)
    counts["outside_kept_satellites"] = int((~keep).sum())
    return RangeMeasurements(
        obs.t_epoch.copy(), lo, obs.satellite[rows], sys_col[order], systems,
        states.rs_ecef[rows], states.vs_ecef[rows], pr[order], rate[order],
        pr_var[order], rate_var[order], el[order], cno[order], keep, clock, drift, counts,
        info=info,
    )  # fmt: skip


def correlation_time(
    residual_m: np.ndarray,
    epoch: np.ndarray,
    satellite: np.ndarray,
    t_epoch: np.ndarray,
    max_lag_s: float = 30.0,
    min_rows: int = 50,
) -> tuple[float, str]:
    """The correlation time [s] of measurement residuals (one per row; NaN: none): each
    satellite's (at least ``min_rows``) about its mean, its autocorrelation at lags of whole
    epochs integrated to its first zero crossing (at most ``max_lag_s``), and the median over
    the satellites — so that a few in multipath (a 30 m bias for 20 s: a correlation of its
    own length, and a variance that dominated a pooled autocorrelation) do not decide it for
    the rest. 0 with a reason when there are too few."""
    ok = np.isfinite(residual_m)
    n_ep = t_epoch.size
    if ok.sum() < min_rows or n_ep < 10:
        return 0.0, "too few residuals: taken as white"
    dt = float(np.median(np.diff(t_epoch)))
    max_lag = int(min(max_lag_s / max(dt, 1e-3), n_ep - 1))
    n_fft = 1 << int(np.ceil(np.log2(2 * n_ep)))
    taus = []
    for s_ in np.unique(satellite[ok]):
        m = ok & (satellite == s_)
        if m.sum() < min_rows:
            continue
        full = np.full(n_ep, np.nan)
        full[epoch[m]] = residual_m[m] - residual_m[m].mean()
        have = np.isfinite(full)
        x = np.where(have, full, 0.0)
        # lag products by FFT (zeros where the satellite was not in view)
        fx = np.fft.rfft(x, n_fft)
        fh = np.fft.rfft(have.astype(float), n_fft)
        num = np.fft.irfft(fx * np.conj(fx), n_fft)[: max_lag + 1]
        den = np.fft.irfft(fh * np.conj(fh), n_fft)[: max_lag + 1]
        if not num[0] > 0.0:
            continue
        ac = (num / np.maximum(den, 1.0)) / (num[0] / den[0])
        neg = np.flatnonzero(ac <= 0.0)
        z = int(neg[0]) if neg.size else max_lag + 1
        # the integral of the autocorrelation, ρ(0) counting half (trapezoid)
        taus.append(max(float((np.sum(ac[:z]) - 0.5) * dt), 0.0))
    if not taus:
        return 0.0, "too few residuals: taken as white"
    how = (
        "the median over satellites of their single-point residuals' autocorrelation, "
        f"integrated to its first zero ({len(taus)} satellites)"
    )
    return float(np.median(taus)), how


MS_M = C_MPS * 1e-3  # a millisecond of the receiver clock, in metres


def clock_jumps(
    clock_m: np.ndarray, drift_mps: np.ndarray, t_epoch: np.ndarray
) -> tuple[np.ndarray, list[dict]]:
    """The receiver clock's steps: a receiver that keeps its clock within a bound by
    stepping it by whole milliseconds (u-blox's RXM-RAWX flags it ``clkReset``) steps every
    pseudorange of the epoch by the same c·Δt, its Dopplers not at all. A single-point
    solution solves each epoch's clock afresh and does not notice; a filter carrying the
    clock as a state would take a 300 km step as every satellite in multipath.

    ``clock_m`` (E,): each epoch's receiver clock [m] (NaN: an epoch without measurements),
    ``drift_mps`` (E,) its drift (NaN: unknown; then the median of the clock's own rates
    between consecutive epochs). Between consecutive epochs with a clock, a step is a change
    from the drift's prediction of more than half a millisecond (150 km: no receiver's clock
    drifts that far between epochs, no single-point clock is that far off), taken as the
    nearest whole number of milliseconds, and only where the next epoch with a clock
    confirms it (a single epoch off and back is not a step). Returns the cumulative step at
    each epoch [m] (to subtract from its pseudoranges and clock) and the steps found (the
    first epoch's time after the step, its size [m] and milliseconds)."""
    n_ep = t_epoch.size
    cum = np.zeros(n_ep)
    found: list[dict] = []
    have = np.flatnonzero(np.isfinite(clock_m))
    if have.size < 2:
        return cum, found
    c_h, t_h = clock_m[have], t_epoch[have]
    rates = np.diff(c_h) / np.maximum(np.diff(t_h), 1e-9)
    small = np.abs(np.diff(c_h)) < 0.5 * MS_M
    fallback = float(np.median(rates[small])) if small.any() else 0.0
    drift = np.where(np.isfinite(drift_mps), drift_mps, fallback)

    def change(i: int, j: int) -> float:
        """The clock's change from epoch have[i] to have[j] less the drift's prediction."""
        e_i, e_j = have[i], have[j]
        return float(c_h[j] - c_h[i] - 0.5 * (drift[e_i] + drift[e_j]) * (t_h[j] - t_h[i]))

    total = 0.0
    last = 0
    for j in range(1, have.size):
        d = change(last, j)
        if abs(d) <= 0.5 * MS_M:
            last = j
            continue
        k_ms = int(round(d / MS_M))
        # confirmed by the next epoch with a clock (the log's last: taken as it is)
        if j + 1 < have.size and abs(change(j, j + 1)) > 0.5 * MS_M:
            continue  # a single epoch off: neither a step nor the reference for the next
        total += k_ms * MS_M
        cum[have[j] :] = total
        found.append({"t_gpst": float(t_epoch[have[j]]), "step_m": float(k_ms * MS_M),
                      "milliseconds": k_ms})  # fmt: skip
        last = j
    return cum, found


def epoch_clock(
    pr_m: np.ndarray, geometric_m: np.ndarray, ep: np.ndarray, n_ep: int, spp_clock_m: np.ndarray
) -> np.ndarray:
    """Each epoch's receiver clock [m]: the single-point solution's (``spp_clock_m``) where
    it has one, else the median over the epoch's rows of pseudorange less geometric range
    (a partial outage's epochs: good to the reference position's error, far below a
    millisecond's 300 km); NaN where the epoch has no rows."""
    out = np.asarray(spp_clock_m, float).copy()
    miss = ~np.isfinite(out)
    if miss.any() and ep.size:
        res = pr_m - geometric_m
        order = np.argsort(ep, kind="stable")
        e_s, r_s = ep[order], res[order]
        starts = np.searchsorted(e_s, np.arange(n_ep))
        ends = np.searchsorted(e_s, np.arange(n_ep), side="right")
        for e in np.flatnonzero(miss & (ends > starts)):
            out[e] = float(np.median(r_s[starts[e] : ends[e]]))
    return out


def keep_highest(
    obs: RawObservations,
    el_rad: np.ndarray,
    t_rel: np.ndarray,
    windows: list[tuple[float, float, int]],
) -> np.ndarray:
    """The rows a partial outage keeps: inside each window [a, b) of the epochs' times
    ``t_rel`` (the same clock as the windows) only the ``K`` rows of highest elevation
    ``el_rad`` of each epoch (K = 0: none); every row elsewhere. ``el_rad`` NaN (a row not
    placed) counts as lowest."""
    keep = np.ones(len(obs), bool)
    if not windows:
        return keep
    t_row = t_rel[obs.epoch]
    el = np.where(np.isfinite(el_rad), el_rad, -np.inf)
    for a, b, k in windows:
        inside = (t_row >= a) & (t_row < b)
        if not inside.any():
            continue
        idx = np.flatnonzero(inside)
        # rank within each epoch by elevation, highest first
        order = idx[np.lexsort((-el[idx], obs.epoch[idx]))]
        ep_o = obs.epoch[order]
        start = np.r_[0, np.flatnonzero(np.diff(ep_o)) + 1]
        rank = np.arange(order.size) - np.repeat(start, np.diff(np.r_[start, order.size]))
        keep[order[rank >= k]] = False
    return keep


CLOCK_DRIFT_PSD_FLOOR = 1e-3  # m²/s³: below a good TCXO's (0.04) by far


def clock_noise(ranges: RangeMeasurements, epochs_kept: np.ndarray) -> tuple[float, dict]:
    """The receiver clock drift's random-walk PSD [m²/s³] read from the single-point
    solution's drift (the Dopplers' least squares) outside the outage windows: the variance
    of its changes over about a second (robust: the MAD's), per second, less what the
    Dopplers' own noise adds to a difference, at least :data:`CLOCK_DRIFT_PSD_FLOOR`. A
    warming oscillator's drift moves by tens of m/s over minutes (walk0827: −61 → −81 m/s in
    134 s), far above a data sheet's TCXO; a fixed value would be one log's."""
    d, t = ranges.drift_mps, ranges.t_gpst
    ok = np.isfinite(d) & epochs_kept
    info: dict = {"drift_psd_source": "floor", "drift_psd_m2ps3": CLOCK_DRIFT_PSD_FLOOR}
    if ok.sum() < 10:
        return CLOCK_DRIFT_PSD_FLOOR, info
    tt, dd = t[ok], d[ok]
    step = max(int(round(1.0 / max(float(np.median(np.diff(tt))), 1e-3))), 1)
    dt = tt[step:] - tt[:-step]
    inc = dd[step:] - dd[:-step]
    near = (dt > 0.5 * step * np.median(np.diff(tt))) & (dt < 3.0 * step * np.median(np.diff(tt)))
    if near.sum() < 5:
        return CLOCK_DRIFT_PSD_FLOOR, info
    # the one-epoch differences are mostly the Dopplers' noise: 2σ² of it
    d1 = np.diff(dd)
    noise_var = (1.4826 * np.median(np.abs(d1 - np.median(d1)))) ** 2 / 2.0
    x = inc[near] / np.sqrt(dt[near])
    var = (1.4826 * np.median(np.abs(x - np.median(x)))) ** 2
    mean_rate = float(np.median(inc[near] / dt[near]))
    psd = max((var - 2.0 * noise_var / float(np.median(dt[near]))), CLOCK_DRIFT_PSD_FLOOR)
    # a steady trend (a warming oscillator) over the window is a random walk's worth too
    psd = max(psd, mean_rate**2 * float(np.median(dt[near])))
    info = {
        "drift_psd_source": "estimated from the single-point clock drift",
        "drift_psd_m2ps3": psd,
        "drift_rate_mps2": mean_rate,
        "drift_noise_mps": math.sqrt(noise_var),
    }
    return psd, info


def start_clock(ranges: RangeMeasurements, t_run: float) -> np.ndarray:
    """The receiver clock at ``t_run`` [s, run clock] from the nearest single-point solution
    with one: the first system's bias [m], the others' offsets from it [m], the drift [m/s]
    (the bias carried to ``t_run`` by the drift)."""
    ok = np.isfinite(ranges.clock_m).all(axis=1) & np.isfinite(ranges.drift_mps)
    if not ok.any():
        raise ValueError("no epoch with a single-point clock")
    idx = np.flatnonzero(ok)
    j = idx[np.argmin(np.abs(ranges.t[idx] - t_run))]
    c = ranges.clock_m[j]
    drift = float(ranges.drift_mps[j])
    out = np.empty(c.size + 1)
    out[0] = c[0] + drift * (t_run - ranges.t[j])
    out[1 : c.size] = c[1:] - c[0]
    out[c.size] = drift
    return out
