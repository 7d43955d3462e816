"""Single-point positioning: each epoch's receiver position, clock and velocity from its
pseudoranges and Dopplers alone — the reference a tightly coupled filter must beat, and the
fixes a loosely coupled one can be fed from the same observations.

Per measurement (one row of :class:`pfnav.gnss.observations.RawObservations`):

- the satellite at its transmission time, from the broadcast ephemeris nearest its toe
  (GPS LNAV, else CNAV; Galileo I/NAV), its clock with the relativistic term
  (:func:`satellite_states`, cssrlib's orbit and clock models), less the group delay of
  the signal: GPS L1 C/A −c·T_GD (CNAV: −c·(T_GD − ISC_L1C/A)), Galileo E1 −c·BGD(E1, E5b);
- the Earth's rotation during the flight (Sagnac), the Klobuchar ionosphere at L1
  (scaled by (f_L1/f)² for another band) and the Saastamoinen troposphere of a standard
  atmosphere (relative humidity 0.7) mapped by 1/cos z, as RTKLIB's ``pntpos`` does;
- a variance from the elevation and the C/N0 (:func:`code_variance`); below a 10°
  elevation mask nothing.

The epochs are solved together (Gauss–Newton to 0.1 mm, one batched 3+k-state solve per
epoch: position and a clock per system), then the worst measurement of each epoch whose
normalised residuals fail a χ² test at 99.9 % is dropped and the epochs solved again, for
up to eight rounds and a third of an epoch's measurements (a simple exclusion, not a full
RAIM). The ephemerides are the whole log's (post-processing: a real-time filter could use
one only from its ``available_gpst``). Velocity and clock
drift come from the Dopplers of the measurements kept, by weighted least squares against
the satellites' velocities. Approximations named: the Klobuchar model leaves about half of
the ionosphere (1–5 m at L1 by day), the standard atmosphere a few decimetres of the wet
troposphere; multipath is not modelled (its rows are what the χ² test may drop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtri

from pfnav.gnss.ephemeris import Ephemerides
from pfnav.gnss.observations import WEEK_S, RawObservations

C_MPS = 299792458.0
OMEGA_E = 7.2921151467e-5  # rad/s, WGS-84
F_L1 = 1575.42e6
BAND_HZ = {"1": 1575.42e6, "2": 1227.60e6, "5": 1176.45e6, "6": 1278.75e6, "7": 1207.14e6}
ERR_A_M = 0.3  # the code variance's scale (code_variance)
CNO_REF_DBHZ = 45.0  # below it, a weak signal's variance grows as 10^(ΔC/N0 / 10)
ELEVATION_MASK_DEG = 10.0
N_ITER = 10
MAX_EXCLUSION_ROUNDS = 8
VELOCITY_STEP_S = 0.01  # the satellite velocity's central difference [s]
NOMINAL_URA_M = 2.4  # URA index 0: for an ephemeris whose accuracy was not decoded (CNAV)
CNAV_ISC_NA = -4096 * 2.0**-35  # a CNAV ISC field of −4096: "not available"
L1_SIGNALS = {"G": ("1C",), "E": ("1C", "1X", "1B")}  # in order of preference


@dataclass
class SatelliteStates:
    """Per measurement row: the satellite's ECEF position [m] and velocity [m/s] at its
    transmission time, its clock offset [s] (relativity included) and drift [s/s], the
    signal's group delay [m] (to subtract from the pseudorange), the broadcast accuracy
    (URA, SISA) [m] (:data:`NOMINAL_URA_M` where none is decoded), which ephemeris (``kind``:
    ``lnav``, ``cnav``, ``inav``; empty: none) and ``ok``."""

    rs_ecef: np.ndarray
    vs_ecef: np.ndarray
    dts_s: np.ndarray
    ddts: np.ndarray
    group_delay_m: np.ndarray
    ura_m: np.ndarray
    kind: np.ndarray
    ok: np.ndarray


def _pick(eph_list, sat, t, max_dt_s: float, mode: int):
    from cssrlib.gnss import timediff

    best, dt_best = None, max_dt_s
    for e in eph_list:
        if e.sat != sat or e.mode != mode:
            continue
        dt = abs(timediff(t, e.toe))
        if dt <= dt_best:
            best, dt_best = e, dt
    return best


def satellite_states(
    obs: RawObservations, eph: Ephemerides, rows: np.ndarray | None = None
) -> SatelliteStates:
    """The satellites of the rows ``rows`` (bool mask; all rows if None) at transmission
    time (the module notes). The one loop over measurements in pfnav's GNSS side: cssrlib's
    orbit models take one satellite and one time."""
    from cssrlib.ephemeris import eph2clk, eph2pos
    from cssrlib.gnss import gpst2time, prn2sat, timeadd, uGNSS

    m = len(obs)
    rows = np.ones(m, bool) if rows is None else np.asarray(rows, bool)
    rs = np.full((m, 3), np.nan)
    vs = np.full((m, 3), np.nan)
    dts = np.full(m, np.nan)
    ddts = np.full(m, np.nan)
    gd = np.zeros(m)
    ura = np.full(m, NOMINAL_URA_M)
    kind = np.full(m, "", "U4")
    by_sat: dict = {}
    for e in eph.nav.eph:
        by_sat.setdefault(e.sat, []).append(e)
    systems = {"G": uGNSS.GPS, "E": uGNSS.GAL}
    for i in np.flatnonzero(rows):
        sys_ = systems.get(str(obs.system[i]))
        pr = obs.pseudorange_m[i]
        if sys_ is None or not pr > 0.0:
            continue
        sat = prn2sat(sys_, int(obs.prn[i]))
        cand = by_sat.get(sat, [])
        t_s = obs.t_epoch[obs.epoch[i]]
        t_rx = gpst2time(int(t_s // WEEK_S), t_s % WEEK_S)
        t_tx = timeadd(t_rx, -pr / C_MPS)
        if sys_ == uGNSS.GPS:
            e = _pick(cand, sat, t_tx, 7201.0, 0)
            k = "lnav"
            if e is None:
                e, k = _pick(cand, sat, t_tx, 7201.0, 1), "cnav"
        else:
            e, k = _pick(cand, sat, t_tx, 14400.0, 0), "inav"
        # an unhealthy LNAV or Galileo ephemeris is not used (CNAV's flags are per signal and
        # not decoded by cssrlib: not checked)
        if e is None or (k in ("lnav", "inav") and e.svh != 0):
            continue
        t_tx = timeadd(t_tx, -eph2clk(t_tx, e))
        r, dt_s = eph2pos(t_tx, e)
        # the velocity by a central difference of the orbit (as RTKLIB's satpos): cssrlib
        # 1.2.1's analytic one differentiates the harmonic corrections with the argument of
        # latitude u where they take 2φ, a satellite-specific error of several cm/s in the
        # range rate (walk0827: the Doppler velocity biased 9 cm/s against the RTK track)
        r_a, _ = eph2pos(timeadd(t_tx, -VELOCITY_STEP_S), e)
        r_b, _ = eph2pos(timeadd(t_tx, VELOCITY_STEP_S), e)
        rs[i], vs[i], dts[i] = r, (r_b - r_a) / (2.0 * VELOCITY_STEP_S), dt_s
        ddts[i] = e.af1  # the drift of the broadcast polynomial (af2 negligible over a log)
        # the L1 / E1 group delays (single_point takes those signals only)
        if k == "lnav":
            gd[i] = C_MPS * e.tgd
        elif k == "cnav":
            isc = e.isc[0] if abs(e.isc[0] - CNAV_ISC_NA) > 1e-15 else 0.0
            gd[i] = C_MPS * (e.tgd - isc)
        else:  # BGD(E1, E5b): cssrlib keeps it in tgd_b from I/NAV, in tgd from RINEX
            gd[i] = C_MPS * getattr(e, eph.galileo_bgd_e1_e5b)
        if 0.0 < e.sva < 100.0:
            ura[i] = e.sva
        kind[i] = k
    return SatelliteStates(rs, vs, dts, ddts, gd, ura, kind, np.isfinite(dts))


def klobuchar_m(
    ion: np.ndarray, t_gpst: np.ndarray, lat_rad: np.ndarray, lon_rad: np.ndarray,
    az_rad: np.ndarray, el_rad: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """The Klobuchar (IS-GPS-200, 20.3.3.5.2.5) ionospheric delay at L1 [m], vectorised:
    ``ion`` (2, 4) the broadcast α and β, angles in radians, times GPST [s]."""
    el_sc = el_rad / math.pi
    psi = 0.0137 / (el_sc + 0.11) - 0.022
    phi = np.clip(lat_rad / math.pi + psi * np.cos(az_rad), -0.416, 0.416)
    lam = lon_rad / math.pi + psi * np.sin(az_rad) / np.cos(phi * math.pi)
    phi_m = phi + 0.064 * np.cos((lam - 1.617) * math.pi)
    tt = np.mod(43200.0 * lam + np.mod(t_gpst, 86400.0), 86400.0)
    slant = 1.0 + 16.0 * (0.53 - el_sc) ** 3
    powers = np.stack([np.ones_like(phi_m), phi_m, phi_m**2, phi_m**3])
    amp = np.maximum(ion[0] @ powers, 0.0)
    per = np.maximum(ion[1] @ powers, 72000.0)
    x = 2.0 * math.pi * (tt - 50400.0) / per
    day = 5e-9 + amp * (1.0 - x * x / 2.0 + x**4 / 24.0)
    return C_MPS * slant * np.where(np.abs(x) < 1.57, day, 5e-9)


def saastamoinen_m(h_m: np.ndarray, lat_rad: np.ndarray, el_rad: np.ndarray) -> np.ndarray:
    """The Saastamoinen slant delay [m] of a standard atmosphere (relative humidity 0.7)
    mapped by 1/cos z, as RTKLIB's ``tropmodel``; 0 below the ellipsoid's −100 m or above
    10 km and for a satellite below the horizon."""
    h = np.clip(h_m, 0.0, 1e4)
    pres = 1013.25 * (1.0 - 2.2557e-5 * h) ** 5.2568
    temp = 15.0 - 6.5e-3 * h + 273.16
    e = 6.108 * 0.7 * np.exp((17.15 * temp - 4684.0) / (temp - 38.45))
    z = math.pi / 2.0 - el_rad
    trph = 0.0022768 * pres / (1.0 - 0.00266 * np.cos(2.0 * lat_rad) - 0.00028 * h / 1e3)
    trpw = 0.002277 * (1255.0 / temp + 0.05) * e
    ok = (h_m > -100.0) & (h_m < 1e4) & (el_rad > 0.0)
    return np.where(ok, (trph + trpw) / np.cos(z), 0.0)


def code_variance(
    sin_el: np.ndarray, ura_m: np.ndarray, dion_m: np.ndarray, cno_dbhz: np.ndarray
) -> np.ndarray:
    """The variance [m²] of a code measurement's error after the models, from its elevation
    and its C/N0: ``a² + a²/sin²el + a²·10^(max(C₀ − C/N0, 0)/10)``, a = 0.3 m, C₀ = 45
    dB-Hz (a C/N0 not given counts as C₀) — the σ-ε form of Hartinger and
    Brunner (1999), the SNR term RTKLIB's demo5 adds. ``ura_m`` and ``dion_m`` are taken
    for the signature of the alternatives and not used: on walk0827 RTKLIB pntpos's model
    (a² + a²/sin el + URA² + 0.3² + (I/2)² + …) reads 1.83 m horizontal with σ twice too
    wide, elevation alone (a²/sin²el) 0.96 m with σ 1.3-1.6× too narrow, this one 0.89 m with
    its σ right (normalised RMS 1.05 east, 0.88 north): chosen among those on that one log,
    so the other logs' figures will say whether it holds."""
    del ura_m, dion_m
    weak = np.where(np.isfinite(cno_dbhz), np.maximum(CNO_REF_DBHZ - cno_dbhz, 0.0), 0.0)
    return ERR_A_M**2 * (1.0 + 1.0 / sin_el**2 + 10.0 ** (weak / 10.0))


@dataclass
class SinglePoint:
    """Single-point solutions, one per epoch of the observations (NaN where an epoch had too
    few satellites): ``t_gpst`` [s], ``pos_ecef`` [m] and its covariance ``pos_cov_ecef``
    [m²] (the weighted geometry's, scaled by the epoch's χ²/dof where above 1),
    ``vel_ecef`` [m/s], ``clock_m`` per system (E, k) in metres (NaN for a system with no
    satellite in the epoch; ``clock_drift_mps`` the drift [m/s]), ``n_used``, ``pdop``,
    ``residual_rms_m``; per measurement row ``used`` and ``residual_m`` (NaN where not
    used) and the elevation ``el_rad``, with ``systems`` the clock columns' order,
    ``dropped`` the rows the χ² test took out, and ``info`` what was done."""

    t_gpst: np.ndarray
    pos_ecef: np.ndarray
    pos_cov_ecef: np.ndarray
    vel_ecef: np.ndarray
    clock_m: np.ndarray
    n_used: np.ndarray
    pdop: np.ndarray
    residual_rms_m: np.ndarray
    used: np.ndarray
    residual_m: np.ndarray
    el_rad: np.ndarray
    systems: tuple
    dropped: int = 0
    info: dict = field(default_factory=dict)
    clock_drift_mps: np.ndarray | None = None  # (E,) the receiver clock's drift [m/s]


def _ecef_to_llh(r: np.ndarray) -> np.ndarray:
    import pymap3d

    lat, lon, h = pymap3d.ecef2geodetic(r[..., 0], r[..., 1], r[..., 2], deg=False)
    return np.stack([lat, lon, h], axis=-1)


def _los(rs: np.ndarray, rr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Geometric range with the Sagnac term and the unit line of sight receiver → satellite."""
    d = rs - rr
    rng = np.linalg.norm(d, axis=-1)
    sagnac = OMEGA_E * (rs[..., 0] * rr[..., 1] - rs[..., 1] * rr[..., 0]) / C_MPS
    return rng + sagnac, d / rng[..., None]


def _az_el(llh: np.ndarray, u_ecef: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lat, lon = llh[..., 0], llh[..., 1]
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    e = -so * u_ecef[..., 0] + co * u_ecef[..., 1]
    n = -sl * co * u_ecef[..., 0] - sl * so * u_ecef[..., 1] + cl * u_ecef[..., 2]
    u = cl * co * u_ecef[..., 0] + cl * so * u_ecef[..., 1] + sl * u_ecef[..., 2]
    return np.arctan2(e, n), np.arcsin(np.clip(u, -1.0, 1.0))


def l1_selection(
    obs: RawObservations, signals: dict[str, str] | None = None
) -> tuple[dict[str, str], np.ndarray]:
    """The one L1 signal a system that the GNSS side takes (``signals``: system → RINEX
    code; by default the first of :data:`L1_SIGNALS` the observations hold: GPS L1 C/A,
    Galileo E1 C, X or B — the group delays modelled are L1's, so another band is refused)
    and the mask of its rows with a valid pseudorange."""
    from pfnav.io.tables import InputError

    if signals is None:
        held = set(zip(obs.system.tolist(), obs.signal.tolist(), strict=True))
        signals = {}
        for s_, prefs in L1_SIGNALS.items():
            got = [c for c in prefs if (s_, c) in held]
            if got:
                signals[s_] = got[0]
    for s_, code in signals.items():
        if s_ not in L1_SIGNALS or code not in L1_SIGNALS[s_]:
            raise InputError(
                f"single-point fixes take GPS L1 C/A and Galileo E1 (their group delays), "
                f"not {s_} {code}"
            )
    if not signals:
        raise InputError(f"{obs.source}: no GPS L1 C/A or Galileo E1 code measurements")
    sel = np.zeros(len(obs), bool)
    for s_, code in signals.items():
        sel |= (obs.system == s_) & (obs.signal == code)
    return signals, sel & obs.pr_valid & (obs.pseudorange_m > 0.0)


def single_point(
    obs: RawObservations,
    eph: Ephemerides,
    signals: dict[str, str] | None = None,
    elevation_mask_deg: float = ELEVATION_MASK_DEG,
    iono: bool = True,
    tropo: bool = True,
    exclude: bool = True,
    states: SatelliteStates | None = None,
    rows_kept: np.ndarray | None = None,
) -> SinglePoint:
    """Single-point solutions of every epoch (the module notes) on one L1 signal a system:
    ``signals`` (system → RINEX code), by default the first of :data:`L1_SIGNALS` the
    observations hold (GPS L1 C/A; Galileo E1 C, X or B). The group delays modelled are
    L1's, so another band is refused. Without broadcast Klobuchar terms the ionosphere is
    not modelled (``info["iono"]`` says so). ``states``: :func:`satellite_states` of the
    observations' rows, when already computed; ``rows_kept``: a mask of the rows it may use
    (a partial outage's satellites: :func:`pfnav.gnss.ranges.keep_highest`)."""
    signals, sel = l1_selection(obs, signals)
    systems = tuple(sorted(signals))
    st = satellite_states(obs, eph, sel) if states is None else states
    if rows_kept is not None:
        sel &= rows_kept
    sel &= st.ok
    n_ep = obs.t_epoch.size
    k = len(systems)
    n_x = 3 + k
    ion = eph.ion if (iono and eph.ion is not None) else None
    rows = np.flatnonzero(sel)
    ep = obs.epoch[rows]
    col = np.array([systems.index(str(s)) for s in obs.system[rows]], int)
    pr = obs.pseudorange_m[rows] + C_MPS * st.dts_s[rows] - st.group_delay_m[rows]
    ura = st.ura_m[rows]
    cno = obs.cno_dbhz[rows]
    band = np.char.str_len(obs.signal[rows]) > 0
    f_hz = np.array([BAND_HZ.get(str(c)[0], F_L1) for c in obs.signal[rows]])
    iono_scale = (F_L1 / f_hz) ** 2
    rs = st.rs_ecef[rows]
    x = np.zeros((n_ep, n_x))
    active = np.ones(rows.size, bool) & band
    n_first = np.bincount(ep, minlength=n_ep)
    dropped = 0

    def solve(x: np.ndarray) -> tuple:
        """Gauss–Newton on every epoch at once from ``x``, to 0.1 mm or ``N_ITER`` steps."""
        for _ in range(N_ITER):
            rr = x[ep, :3]
            rng, u = _los(rs, rr)
            llh = _ecef_to_llh(x[:, :3])[ep]
            az, el = _az_el(llh, u)
            have_pos = np.linalg.norm(rr, axis=1) > 1e6
            dion = np.zeros(rows.size)
            if ion is not None:
                dion = np.where(have_pos, iono_scale * klobuchar_m(
                    ion, obs.t_epoch[ep], llh[:, 0], llh[:, 1], az, el), 0.0)  # fmt: skip
            dtrp = np.zeros(rows.size)
            if tropo:
                dtrp = np.where(have_pos, saastamoinen_m(llh[:, 2], llh[:, 0], el), 0.0)
            above = ~have_pos | (el >= math.radians(elevation_mask_deg))
            use = active & above
            sin_el = np.where(have_pos, np.maximum(np.sin(el), math.sin(math.radians(5.0))), 1.0)
            w = 1.0 / code_variance(sin_el, ura, dion, cno)
            v = pr - (rng + x[ep, 3 + col] + dion + dtrp)
            h = np.zeros((rows.size, n_x))
            h[:, :3] = -u
            h[np.arange(rows.size), 3 + col] = 1.0
            hw = h * (w * use)[:, None]
            normal = np.zeros((n_ep, n_x, n_x))
            rhs = np.zeros((n_ep, n_x))
            np.add.at(normal, ep, hw[:, :, None] * h[:, None, :])
            np.add.at(rhs, ep, hw * v[:, None])
            # a system with no measurement in an epoch keeps its clock where it is, and an
            # epoch with too few rows stays solvable (a prior of 1 km on every state,
            # nothing beside a row's weight of 0.01-10 /m²; such an epoch is NaN below)
            diag = np.einsum("eii->ei", normal)
            diag[:, 3:] += np.where(diag[:, 3:] > 0.0, 0.0, 1.0)
            diag += 1e-6
            dx = np.linalg.solve(normal, rhs[..., None])[..., 0]
            x = x + dx
            if np.nanmax(np.abs(dx[:, :3])) < 1e-4:
                break
        # the residuals at the solution
        rng, u = _los(rs, x[ep, :3])
        v = pr - (rng + x[ep, 3 + col] + dion + dtrp)
        return x, v, w, use, u, el, normal

    for _pass in range(MAX_EXCLUSION_ROUNDS + 1):
        x, v, w, use, u, el, normal = solve(x)
        n_used = np.bincount(ep, weights=use, minlength=n_ep).astype(int)
        n_sys = np.zeros((n_ep, k), bool)
        n_sys[ep[use], col[use]] = True
        dof = n_used - 3 - n_sys.sum(axis=1)
        z = v * np.sqrt(w)
        chi2 = np.bincount(ep, weights=np.where(use, z * z, 0.0), minlength=n_ep)
        limit = chdtri(np.maximum(dof, 1), 0.001)  # the χ² 99.9 % quantile
        bad = (dof >= 1) & (chi2 > limit)
        if not exclude or not bad.any() or _pass == MAX_EXCLUSION_ROUNDS:
            break
        # drop each failing epoch's worst row, while it keeps two thirds of the rows it had
        score = np.where(use & bad[ep], np.abs(z), -1.0)
        order = np.lexsort((-score, ep))
        first = np.ones(order.size, bool)
        first[1:] = ep[order][1:] != ep[order][:-1]
        worst = order[first & (score[order] > 0.0)]
        keep_share = (n_used[ep[worst]] - 1) >= np.ceil(2.0 * n_first[ep[worst]] / 3.0)
        worst = worst[keep_share]
        if worst.size == 0:
            break
        active[worst] = False  # the next round solves without them
        dropped += worst.size
    ok = dof >= 0
    pos = np.where(ok[:, None], x[:, :3], np.nan)
    # the position's covariance: (HᵀWH)⁻¹ of the rows kept, scaled by the epoch's variance
    # factor χ²/dof where it exceeds 1 (the weights' 0.3 m is a floor, not a promise)
    cov = np.full((n_ep, 3, 3), np.nan)
    if ok.any():
        q_all = np.linalg.inv(normal[ok])[:, :3, :3]
        factor = np.where(dof[ok] > 0, chi2[ok] / np.maximum(dof[ok], 1), 1.0)
        cov[ok] = q_all * np.maximum(factor, 1.0)[:, None, None]
    # PDOP from the unweighted geometry of the rows used
    g = np.zeros((rows.size, 4))
    g[:, :3], g[:, 3] = -u, 1.0
    gg = np.zeros((n_ep, 4, 4))
    np.add.at(gg, ep[use], g[use][:, :, None] * g[use][:, None, :])
    pdop = np.full(n_ep, np.nan)
    inv_ok = ok & (n_used >= 4)
    if inv_ok.any():
        q = np.linalg.inv(gg[inv_ok] + 1e-12 * np.eye(4))
        pdop[inv_ok] = np.sqrt(np.einsum("eii->e", q[:, :3, :3]))
    res_rows = np.full(len(obs), np.nan)
    res_rows[rows[use]] = v[use]
    rms = np.sqrt(
        np.bincount(ep, weights=np.where(use, v * v, 0.0), minlength=n_ep) / np.maximum(n_used, 1)
    )
    used_rows = np.zeros(len(obs), bool)
    used_rows[rows[use]] = True
    el_rows = np.full(len(obs), np.nan)
    el_rows[rows] = el
    vel, drift = _doppler_velocity(obs, st, rows, ep, use, x, u, w, n_ep)
    info = {
        "signals": dict(signals),
        "iono": "Klobuchar (broadcast)" if ion is not None else "none (no broadcast terms)",
        "tropo": "Saastamoinen, standard atmosphere" if tropo else "none",
        "elevation_mask_deg": elevation_mask_deg,
        "ephemerides": {
            kd: int(np.sum(st.kind[rows[use]] == kd)) for kd in ("lnav", "cnav", "inav")
        },
    }
    return SinglePoint(
        obs.t_epoch.copy(), pos, cov, np.where(ok[:, None], vel, np.nan),
        np.where(ok[:, None] & n_sys, x[:, 3:], np.nan), n_used, pdop, np.where(ok, rms, np.nan),
        used_rows, res_rows, el_rows, systems, dropped, info, np.where(ok, drift, np.nan),
    )  # fmt: skip


def _doppler_velocity(obs, st, rows, ep, use, x, u, w, n_ep) -> tuple[np.ndarray, np.ndarray]:
    """Receiver velocity (ECEF) [m/s] and clock drift [m/s] from the Dopplers of the rows used:
    −λ·D = (v_s − v_r)·u + c·(ḋt_r − ḋt_s), weighted as the pseudoranges."""
    f_hz = np.array([BAND_HZ.get(str(c)[0], F_L1) for c in obs.signal[rows]])
    d = obs.doppler_hz[rows]
    ok = use & np.isfinite(d) & (d != 0.0)  # RINEX writes a Doppler not observed as blank: 0
    rate = -C_MPS / f_hz * np.where(ok, d, 0.0)
    vs = st.vs_ecef[rows]
    y = rate - np.sum(vs * u, axis=1) + C_MPS * st.ddts[rows]
    h = np.zeros((rows.size, 4))
    h[:, :3], h[:, 3] = -u, 1.0
    hw = h * (w * ok)[:, None]
    normal = np.zeros((n_ep, 4, 4))
    rhs = np.zeros((n_ep, 4))
    np.add.at(normal, ep, hw[:, :, None] * h[:, None, :])
    np.add.at(rhs, ep, hw * y[:, None])
    n_ok = np.bincount(ep, weights=ok, minlength=n_ep)
    out = np.full((n_ep, 4), np.nan)
    good = n_ok >= 4
    if good.any():
        out[good] = np.linalg.solve(normal[good], rhs[good][..., None])[..., 0]
    return out[:, :3], out[:, 3]


def as_fixes(sol: SinglePoint, source) -> object:
    """The single-point solutions as :class:`pfnav.io.records.GnssFixes` (RTKLIB's Q 5,
    single): WGS-84 position, its σ east/north/up from ``pos_cov_ecef``, the Doppler
    velocity east/north/up (no σ reported: the filters' own setting, learnt online), the
    satellites used. Epochs without a solution are left out, counted as ``no_solution``."""
    from pfnav.io.records import GnssFixes

    ok = np.isfinite(sol.pos_ecef).all(axis=1)
    llh = _ecef_to_llh(sol.pos_ecef[ok])
    lat, lon = llh[:, 0], llh[:, 1]
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    rot = np.stack(
        [
            np.stack([-so, co, np.zeros_like(so)], axis=-1),
            np.stack([-sl * co, -sl * so, cl], axis=-1),
            np.stack([cl * co, cl * so, sl], axis=-1),
        ],
        axis=1,
    )  # ECEF → ENU per epoch
    cov_enu = rot @ sol.pos_cov_ecef[ok] @ np.transpose(rot, (0, 2, 1))
    vel_enu = np.einsum("eij,ej->ei", rot, sol.vel_ecef[ok])
    fixes = GnssFixes(
        t=sol.t_gpst[ok],
        lat_deg=np.degrees(lat),
        lon_deg=np.degrees(lon),
        h_m=llh[:, 2],
        quality=np.full(int(ok.sum()), 5),
        std_enu_m=np.sqrt(np.einsum("eii->ei", cov_enu)),
        vel_enu_mps=vel_enu,
        vel_std_enu_mps=None,
        n_sats=sol.n_used[ok],
        source=source,
        rows_read=int(sol.t_gpst.size),
    )
    if (~ok).any():
        fixes.skipped["no_solution"] = int((~ok).sum())
        fixes.first_skipped["no_solution"] = f"epoch {int(np.flatnonzero(~ok)[0]) + 1}"
    return fixes


RAW_FORMATS = ("ubx-raw", "rinex-obs")


@dataclass
class RawGnss:
    """A raw-measurement log as the read stage holds it: the observations, the ephemerides,
    the satellites of every row (:func:`satellite_states`) and the single-point solution
    of all the satellites."""

    obs: RawObservations
    eph: Ephemerides
    states: SatelliteStates
    sol: SinglePoint
    path: object = None


def read_raw_gnss(path, fmt: str, nav: str | None = None) -> RawGnss:
    """A u-blox log's RXM-RAWX (``ubx-raw``) or a RINEX 3 observation file (``rinex-obs``),
    placed by the ephemerides of ``nav`` (a RINEX navigation file, or a u-blox log whose
    RXM-SFRBX messages are decoded) or, for a u-blox log, of its own navigation messages,
    read in the same pass; with the single-point solution of its GPS L1 C/A and Galileo E1
    measurements (:func:`single_point`)."""
    from pathlib import Path

    from pfnav.gnss import read_ubx_raw
    from pfnav.gnss.ephemeris import decode_ubx_navigation, read_rinex_nav
    from pfnav.gnss.observations import read_rawx, read_rinex_obs
    from pfnav.io.tables import InputError, check_input_file
    from pfnav.io.ubx import looks_like_ubx

    path = Path(path)
    if fmt == "ubx-raw" and not nav:
        obs, eph = read_ubx_raw(path)
    elif nav:
        check_input_file(nav)
        obs = read_rawx(path) if fmt == "ubx-raw" else read_rinex_obs(path)
        eph = decode_ubx_navigation(nav) if looks_like_ubx(Path(nav)) else read_rinex_nav(nav)
    else:
        raise InputError(f"{path}: RINEX observations need a navigation file: give --nav")
    _, sel = l1_selection(obs)
    states = satellite_states(obs, eph, sel)
    sol = single_point(obs, eph, states=states)
    if not np.isfinite(sol.pos_ecef).all(axis=1).any():
        raise InputError(f"{path}: no epoch has satellites enough for a single-point fix")
    return RawGnss(obs, eph, states, sol, path)


def raw_fixes(path, fmt: str, nav: str | None = None):
    """Single-point fixes (:func:`read_raw_gnss`, as :func:`as_fixes`) of a raw-measurement
    log."""
    rg = read_raw_gnss(path, fmt, nav)
    return as_fixes(rg.sol, rg.path)
