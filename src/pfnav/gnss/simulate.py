"""Raw measurements of a simulated track: what a receiver on it would have measured of the
satellites a navigation message places, with multipath injected where asked.

For every epoch of the track (the antenna's true ECEF position and velocity, GPST) and every
GPS or Galileo satellite with an ephemeris (:func:`pfnav.gnss.spp.satellite_states`'s choice)
above the elevation mask:

- pseudorange = ρ + c·dt_r − c·dt_s + the group delay + Klobuchar + Saastamoinen + noise
  (+ a multipath bias), ρ the geometric range with the Earth's rotation during the flight, the
  satellite at its transmission time (solved by iterating on the pseudorange itself, as a
  receiver's tags imply); the epoch's time tag is the receiver's clock, t + dt_r;
- Doppler = −(u·(v_s − v_r) + the Sagnac rate + c·ḋt_r − c·ḋt_s)/λ + noise;
- C/N0 = 30 + 20·sin(el) dB-Hz; the code noise's variance that of
  :func:`pfnav.gnss.spp.code_variance` at that C/N0 (the filter's own weights then being
  right), white; the Doppler's σ ``doppler_sigma_hz``;
- the receiver clock: a bias and a drift whose random walk has the PSD ``drift_psd``.

**Approximations named** (what the filters' models then remove exactly): the ionosphere *is*
Klobuchar's and the troposphere Saastamoinen's, the noise is white, the orbits and clocks
are the broadcast ones — so what a filter makes of these measurements is its handling of the
geometry, the clock and the injected multipath, not of the atmosphere's or the orbits'
errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfnav.gnss.ephemeris import Ephemerides
from pfnav.gnss.observations import WEEK_S, RawObservations
from pfnav.gnss.spp import (
    C_MPS,
    ELEVATION_MASK_DEG,
    F_L1,
    OMEGA_E,
    _az_el,
    _ecef_to_llh,
    _los,
    code_variance,
    klobuchar_m,
    saastamoinen_m,
    satellite_states,
)
from pfnav.io.tables import InputError

SIM_SIGNAL = {"G": "1C", "E": "1C"}


@dataclass(frozen=True)
class Multipath:
    """A bias of ``bias_m`` [m] on ``satellite``'s pseudoranges (``G10``) for ``length_s``
    seconds from ``start_s`` seconds after the first epoch."""

    satellite: str
    start_s: float
    length_s: float
    bias_m: float

    @classmethod
    def parse(cls, text: str) -> Multipath:
        """``SAT:START:LENGTH:BIAS``, e.g. ``G10:60:20:30``."""
        parts = text.split(":")
        try:
            if len(parts) != 4 or len(parts[0]) != 3 or parts[0][0] not in "GE":
                raise ValueError
            sat = parts[0][0] + f"{int(parts[0][1:]):02d}"
            start, length, bias = (float(p) for p in parts[1:])
        except ValueError:
            raise InputError(
                f"--multipath {text!r}: expected SAT:START:LENGTH:BIAS (a GPS or Galileo "
                "satellite, seconds from the first epoch, metres), e.g. G10:60:20:30"
            ) from None
        if not (start >= 0.0 and length > 0.0 and math.isfinite(bias)):
            raise InputError(f"--multipath {text!r}: START >= 0, LENGTH > 0, a finite BIAS")
        return cls(sat, start, length, bias)


def _candidates(eph: Ephemerides) -> list[tuple[str, int]]:
    from cssrlib.gnss import sat2prn, sys2char

    out = set()
    for e in eph.nav.eph:
        sys_, prn = sat2prn(e.sat)
        c = sys2char(sys_)
        if c in SIM_SIGNAL:
            out.add((c, int(prn)))
    return sorted(out)


def nav_epoch(eph: Ephemerides) -> float:
    """A GPST time [s] the navigation data serve: the median of its ephemerides' reference
    times (a simulated log placed there has every broadcast satellite within its fit)."""
    from cssrlib.gnss import time2gpst

    toes = []
    for e in eph.nav.eph:
        week, tow = time2gpst(e.toe)
        toes.append(week * WEEK_S + tow)
    if not toes:
        raise InputError("the navigation data hold no ephemeris")
    return float(np.median(toes))


def simulate_observations(
    t_gpst: np.ndarray,
    pos_ecef: np.ndarray,
    vel_ecef: np.ndarray,
    eph: Ephemerides,
    rng: np.random.Generator,
    multipath: tuple[Multipath, ...] = (),
    clock_bias_m: float = 300.0,
    clock_drift_mps: float = -50.0,
    drift_psd: float = 0.01,
    doppler_sigma_hz: float = 0.2,
    elevation_mask_deg: float = ELEVATION_MASK_DEG,
) -> RawObservations:
    """The raw measurements of the antenna's track ``pos_ecef``/``vel_ecef`` (E, 3) [m, m/s]
    at GPST ``t_gpst`` (E,) [s] (the module notes), one L1 signal per satellite."""
    sats = _candidates(eph)
    if not sats:
        raise InputError("the navigation data place no GPS or Galileo satellite")
    n_ep, n_sat = t_gpst.size, len(sats)
    # the receiver clock: the drift a random walk, the bias its integral
    dt = np.diff(t_gpst, prepend=t_gpst[0])
    drift = clock_drift_mps + np.cumsum(
        math.sqrt(drift_psd) * np.sqrt(dt) * rng.standard_normal(n_ep)
    )
    bias = clock_bias_m + np.concatenate(
        [[0.0], np.cumsum(0.5 * (drift[1:] + drift[:-1]) * dt[1:])]
    )
    tags = t_gpst + bias / C_MPS
    ep = np.repeat(np.arange(n_ep), n_sat)
    sys_ = np.array([s for s, _ in sats] * n_ep)
    prn = np.array([p for _, p in sats] * n_ep, np.int64)
    m = ep.size
    nan = np.full(m, np.nan)
    obs = RawObservations(
        tags, ep, sys_, prn, np.array([SIM_SIGNAL[s] for s in sys_]), np.full(m, 2.2e7),
        nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy(), np.ones(m, bool),
        source="pfnav simulate",
    )  # fmt: skip
    rr = pos_ecef[ep]
    for _ in range(3):  # the transmission time from the pseudorange it implies
        st = satellite_states(obs, eph)
        ok = st.ok
        rng_m, u = _los(np.where(ok[:, None], st.rs_ecef, 0.0), rr)
        obs.pseudorange_m = np.where(
            ok, rng_m + bias[ep] - C_MPS * st.dts_s + st.group_delay_m, 2.2e7
        )
    llh = _ecef_to_llh(rr)
    az, el = _az_el(llh, u)
    keep = ok & (el >= math.radians(elevation_mask_deg))
    iono = np.zeros(m)
    if eph.ion is not None:
        iono = klobuchar_m(eph.ion, t_gpst[ep], llh[:, 0], llh[:, 1], az, el)
    tropo = saastamoinen_m(llh[:, 2], llh[:, 0], el)
    sin_el = np.maximum(np.sin(el), math.sin(math.radians(5.0)))
    cno = 30.0 + 20.0 * np.clip(np.sin(el), 0.0, 1.0)
    var = code_variance(sin_el, st.ura_m, iono, cno)
    pr = obs.pseudorange_m + iono + tropo + np.sqrt(var) * rng.standard_normal(m)
    names = obs.satellite
    t_rel = t_gpst[ep] - t_gpst[0]
    for mp in multipath:
        hit = (names == mp.satellite) & (t_rel >= mp.start_s) & (t_rel < mp.start_s + mp.length_s)
        if not (hit & keep).any():
            raise InputError(
                f"--multipath {mp.satellite}:{mp.start_s:g}:{mp.length_s:g}:{mp.bias_m:g}: "
                f"{mp.satellite} is not in view then"
            )
        pr = np.where(hit, pr + mp.bias_m, pr)
    rs, vs = st.rs_ecef, st.vs_ecef
    vr = vel_ecef[ep]
    sag_rate = (
        OMEGA_E
        / C_MPS
        * (vs[:, 0] * rr[:, 1] + rs[:, 0] * vr[:, 1] - vs[:, 1] * rr[:, 0] - rs[:, 1] * vr[:, 0])
    )
    rate = np.sum(u * (vs - vr), axis=1) + sag_rate + drift[ep] - C_MPS * st.ddts
    lam = C_MPS / F_L1
    doppler = -rate / lam + doppler_sigma_hz * rng.standard_normal(m)
    obs.pseudorange_m = pr
    obs.doppler_hz = doppler
    obs.cno_dbhz = cno
    return obs.select(keep)


def write_rinex_obs(obs: RawObservations, path: str | Path, approx_ecef=None) -> None:
    """The observations as a RINEX 3.04 observation file (C, D, S of each system's one L1
    signal), epochs at their time tags (GPST), with the header records 3.04 requires."""
    from datetime import UTC, datetime, timedelta

    gps0 = datetime(1980, 1, 6)
    systems = sorted(set(obs.system.tolist()))
    codes = {s: sorted(set(obs.signal[obs.system == s].tolist())) for s in systems}
    lines = [f"{'3.04':>9}{'':11}{'OBSERVATION DATA':20}{'M: Mixed':20}RINEX VERSION / TYPE"]
    stamp = datetime.now(UTC).strftime("%Y%m%d %H%M%S UTC")
    lines.append(f"{'pfnav simulate':20}{'pfnav':20}{stamp:20}PGM / RUN BY / DATE")
    lines.append(f"{'SIMULATED':60}MARKER NAME")
    lines.append(f"{'pfnav':20}{'simulated':40}OBSERVER / AGENCY")
    lines.append(f"{'0':20}{'pfnav simulate':20}{'':20}REC # / TYPE / VERS")
    lines.append(f"{'0':20}{'simulated':20}{'':20}ANT # / TYPE")
    x = np.zeros(3) if approx_ecef is None else np.asarray(approx_ecef, float)
    lines.append(f"{x[0]:14.4f}{x[1]:14.4f}{x[2]:14.4f}{'':18}APPROX POSITION XYZ")
    lines.append(f"{0.0:14.4f}{0.0:14.4f}{0.0:14.4f}{'':18}ANTENNA: DELTA H/E/N")
    types: dict[str, list[str]] = {}
    for s in systems:
        t = [f"{k}{c}" for c in codes[s] for k in "CDS"]
        types[s] = t
        lines.append(f"{s}{len(t):5d} " + " ".join(t).ljust(53) + "SYS / # / OBS TYPES")

    def cal(t: float) -> tuple:
        d = gps0 + timedelta(seconds=float(t))
        sec = d.second + d.microsecond * 1e-6
        return d.year, d.month, d.day, d.hour, d.minute, sec

    y, mo, dd, hh, mi, ss = cal(obs.t_epoch[0])
    lines.append(f"{y:6d}{mo:6d}{dd:6d}{hh:6d}{mi:6d}{ss:13.7f}     GPS{'':9}TIME OF FIRST OBS")
    for s_ in systems:
        for c in codes[s_]:
            lines.append(f"{s_} L{c:3}{'':54}SYS / PHASE SHIFT")
    lines.append(f"{'  0':60}GLONASS SLOT / FRQ #")
    glo = " C1C    0.000 C1P    0.000 C2C    0.000 C2P    0.000"
    lines.append(f"{glo:60}GLONASS COD/PHS/BIS")
    lines.append(f"{'':60}END OF HEADER")
    order = np.lexsort((obs.prn, obs.system, obs.epoch))
    ep = obs.epoch[order]
    starts = np.r_[0, np.flatnonzero(np.diff(ep)) + 1, order.size]
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        rows = order[a:b]
        # a fractional second written to 7 decimals, as RINEX's epoch line has it
        t = round(float(obs.t_epoch[ep[a]]) % WEEK_S, 7) + (obs.t_epoch[ep[a]] // WEEK_S) * WEEK_S
        y, mo, dd, hh, mi, ss = cal(t)
        lines.append(f"> {y:4d} {mo:02d} {dd:02d} {hh:02d} {mi:02d}{ss:11.7f}  0{rows.size:3d}")
        for i in rows:
            s = str(obs.system[i])
            vals = {
                "C": obs.pseudorange_m[i],
                "D": obs.doppler_hz[i],
                "S": obs.cno_dbhz[i],
            }
            field = "".join(
                f"{vals[k[0]]:14.3f}  " if np.isfinite(vals[k[0]]) else " " * 16 for k in types[s]
            )
            lines.append(f"{s}{int(obs.prn[i]):02d}{field.rstrip()}")
    Path(path).write_text("\n".join(lines) + "\n")
