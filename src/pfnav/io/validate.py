"""The one validation layer every reader's output passes, whatever the format: what a
reader returns (:class:`~pfnav.io.records.ImuSamples`, :class:`~pfnav.io.records.GnssFixes`)
is checked here, so that a new reader inherits the checks.

- A sample or fix with a value that is not finite, or out of range (a latitude past the
  pole, a height beyond the atmosphere, a negative reported σ, an IMU reading beyond 100 g or
  70 rad/s), is skipped and counted; so
  is a fix whose velocity is not finite in a log that reports velocities.
- A fix repeating the time of the one before is skipped and counted; time that goes
  backwards, or is not a GPS time at all, stops the run with the file and line.
- A fix that only a jump faster than ``[gnss] max_speed_mps`` reaches from both of its
  neighbours is skipped and counted (``position_jump``).
- The IMU: a silence longer than ``[imu] max_gap_s``, a sensor that reads no gravity (dead,
  or in the wrong unit), a gyro that reads one constant, an axis that sits at its rail —
  each stops the run naming the IMU file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.io.records import GnssFixes, ImuSamples
from pfnav.io.tables import InputError

GPST_MAX_S = 4.0e9  # 2106: a later "GPS time" is a broken value, not a date
# beyond any MEMS IMU's range (accelerometers ±16 g, crash sensors ±200 g; gyros ±4000 °/s):
# 100 g [m/s²] and 70 rad/s
MAX_ACC_M_S2 = 1000.0
MAX_GYRO_RAD_S = 70.0
EARTH_RADIUS_M = 6.371e6


def _where(obj, k: int) -> str:
    """ "FILE, line N" of row ``k`` where the reader kept line numbers, else "FILE"."""
    src = obj.source if obj.source is not None else "input"
    lines = getattr(obj, "lines", None)
    if lines is not None and k < lines.size:
        return f"{src}, {obj.row_unit} {int(lines[k])}"
    return str(src)


def _drop(obj, keep: np.ndarray, reason: str):
    n = int((~keep).sum())
    if n == 0:
        return obj
    first = int(np.argmax(~keep))
    out = obj.select(keep)
    out.skipped[reason] = out.skipped.get(reason, 0) + n
    out.first_skipped.setdefault(reason, _where(obj, first))
    return out


def _check_time(obj, t: np.ndarray, what: str) -> np.ndarray:
    """Raise on time that is not GPS time or goes backwards; return the mask of the rows
    that do not repeat the time before them."""
    bad = np.abs(t) >= GPST_MAX_S
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{_where(obj, k)}: {what} time {t[k]:.6g} s is not a GPS time")
    dt = np.diff(t)
    back = np.nonzero(dt < 0)[0]
    if back.size:
        k = int(back[0]) + 1
        raise InputError(
            f"{_where(obj, k)}: time goes back by {-dt[k - 1]:.6g} s from the row before "
            f"({_where(obj, k - 1).split(', ')[-1]}): {what} out of time order"
        )
    return np.concatenate([[True], dt > 0])


def validate_fixes(fixes: GnssFixes, max_speed_mps: float = np.inf) -> GnssFixes:
    """The fixes a run can use (see the module notes)."""
    finite = np.isfinite(fixes.t) & np.isfinite(fixes.lat_deg) & np.isfinite(fixes.lon_deg)
    finite &= np.isfinite(fixes.h_m)
    fixes = _drop(fixes, finite, "nonfinite_value")
    inside = (np.abs(fixes.lat_deg) <= 90.0) & (np.abs(fixes.lon_deg) <= 360.0)
    inside &= (fixes.h_m > -1.0e4) & (fixes.h_m < 1.0e5)
    fixes = _drop(fixes, inside, "out_of_range")
    # a reported σ below zero is no σ at all: the fix is damaged, not more precise (squared
    # or clipped it would pass for centimetres); NaN is "not reported" and stays
    for name in ("std_enu_m", "vel_std_enu_mps"):
        if getattr(fixes, name) is not None:
            fixes = _drop(fixes, ~np.any(getattr(fixes, name) < 0, axis=1), "negative_sigma")
    # in a log that reports velocities, a fix whose velocity is not finite is lost to the
    # clock, the mount and the 3-D velocity update alike: skipped and counted, as a fix
    # without its velocity sentence is in NMEA
    if fixes.vel_enu_mps is not None:
        ok = np.all(np.isfinite(fixes.vel_enu_mps), axis=1)
        fixes = _drop(fixes, ok, "nonfinite_velocity")
    fixes = _drop(fixes, _check_time(fixes, fixes.t, "fix"), "repeated_epoch")
    if np.isfinite(max_speed_mps) and len(fixes) >= 3:
        fixes = _drop(fixes, ~_jumps(fixes, max_speed_mps), "position_jump")
    return fixes


def _jumps(fixes: GnssFixes, max_speed_mps: float) -> np.ndarray:
    """The fixes that only a speed above ``max_speed_mps`` reaches from the fix before and
    from the fix after (a spike, not a path)."""
    lat = np.radians(fixes.lat_deg)
    north = lat * EARTH_RADIUS_M
    east = np.radians(fixes.lon_deg) * EARTH_RADIUS_M * np.cos(lat)
    step = np.hypot(np.diff(north), np.diff(east)) / np.maximum(np.diff(fixes.t), 1e-3)
    fast = step > max_speed_mps
    spike = np.zeros(len(fixes), bool)
    spike[1:-1] = fast[:-1] & fast[1:]
    return spike


# why a fix is not taken (screen_fixes' codes; 0: taken)
FIX_SKIP_REASONS = (None, "nonfinite_value", "out_of_range", "negative_sigma",
                    "nonfinite_velocity", "repeated_epoch", "time_backwards", "position_jump",
                    "quality")  # fmt: skip


@njit(cache=True)
def screen_fixes(
    t: np.ndarray,
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    quality: np.ndarray,
    code: np.ndarray,
    max_quality: int,
    max_speed_mps: float,
    state: np.ndarray,
) -> None:
    """The checks a stream's fixes go through one at a time, in arrival order (the causal
    run's :meth:`~pfnav.pipeline.causal.CausalRun.add_fixes`; the whole log's are
    :func:`validate_fixes`): a fix not newer than the newest received is ``repeated_epoch``
    or ``time_backwards``; one that only a speed beyond ``max_speed_mps`` reaches both from
    the last fix taken and from the last received is ``position_jump`` (flat Earth,
    :data:`EARTH_RADIUS_M`); a quality outside 1 … ``max_quality`` is skipped last.

    ``code`` (K,) holds each fix's earlier verdict (0: passed so far; the per-fix checks
    made over arrays) and gets the reason of :data:`FIX_SKIP_REASONS` or 0 (taken).
    ``state`` (7,) carries the stream between calls and is updated: the newest GPST
    received [s], the last fix taken (t [s], north, east [m]; t NaN: none yet) and the last
    received (t, north, east; t NaN: none)."""
    for i in range(t.size):
        if code[i] != 0:
            continue
        if t[i] <= state[0]:
            code[i] = 5 if t[i] == state[0] else 6
            continue
        state[0] = t[i]
        phi = math.radians(lat_deg[i])
        north = phi * EARTH_RADIUS_M
        east = math.radians(lon_deg[i]) * EARTH_RADIUS_M * math.cos(phi)
        rx_t, rx_n, rx_e = state[4], state[5], state[6]
        state[4], state[5], state[6] = t[i], north, east
        if math.isfinite(max_speed_mps) and not math.isnan(state[1]):
            d_fix = math.hypot(north - state[2], east - state[3]) / max(t[i] - state[1], 1e-3)
            if d_fix > max_speed_mps:
                d_rx = math.hypot(north - rx_n, east - rx_e) / max(t[i] - rx_t, 1e-3)
                if math.isnan(rx_t) or d_rx > max_speed_mps:
                    code[i] = 7
                    continue
        if not (1 <= quality[i] <= max_quality):
            code[i] = 8
            continue
        state[1], state[2], state[3] = t[i], north, east


def _skipped_words(obj) -> str:
    """ "; skipped: 3 nonfinite_value, …" for a message, or "" when nothing was skipped."""
    if not obj.skipped:
        return ""
    return "; skipped: " + ", ".join(f"{n} {why}" for why, n in obj.skipped.items())


def validate_imu(imu: ImuSamples, max_gap_s: float = np.inf, gravity: bool = True) -> ImuSamples:
    """The IMU samples a run can use (see the module notes); ``gravity`` False for a sensor
    whose gravity was taken out (an along-track specific force)."""
    ok = np.isfinite(imu.t) & np.all(np.isfinite(imu.f_m_s2), axis=1)
    if imu.w_rad_s is not None:
        ok &= np.all(np.isfinite(imu.w_rad_s), axis=1)
    imu = _drop(imu, ok, "nonfinite_value")
    # finite but beyond any MEMS sensor's range: a corrupted sample, not a reading
    ok = np.all(np.abs(imu.f_m_s2) <= MAX_ACC_M_S2, axis=1)
    if imu.w_rad_s is not None:
        ok &= np.all(np.abs(imu.w_rad_s) <= MAX_GYRO_RAD_S, axis=1)
    imu = _drop(imu, ok, "out_of_range")
    if len(imu) < 2:
        raise InputError(f"{imu.source}: fewer than two usable IMU samples")
    imu = _drop(imu, _check_time(imu, imu.t, "IMU sample"), "repeated_time")
    dt = np.diff(imu.t)
    k = int(np.argmax(dt))
    if dt[k] > max_gap_s:
        raise InputError(
            f"{_where(imu, k + 1)}: the IMU is silent for {dt[k]:.6g} s before this sample; "
            f"the filters bridge up to [imu] max_gap_s = {max_gap_s:g} s: cut the log there "
            "(--from/--to) or raise max_gap_s"
        )
    _check_sensor(imu, gravity)
    return imu


# an axis whose largest reading repeats in this share of the samples sits at its rail
RAIL_SHARE = 0.05
# ... if that reading is at least this large: a quantised sensor at rest repeats its
# smallest steps, not its range
RAIL_MIN = {"acc": 19.6, "gyro": 1.7}  # m/s² (2 g), rad/s (100 °/s)


def _check_sensor(imu: ImuSamples, gravity: bool) -> None:
    """A dead, mis-scaled or saturated sensor, named before any filtering."""
    src = imu.source
    f = imu.f_m_s2
    g = float(np.median(np.linalg.norm(f, axis=1)))
    if gravity and not 3.0 < g < 20.0:
        # the unit that would make it gravity, said as the line a --config file takes
        # (only when the readings hold one steady direction, as gravity's: a log with
        # gravity removed has a small magnitude too, and no unit would mend it)
        steady = float(np.linalg.norm(np.median(f, axis=0))) > 0.5 * g
        unit = (
            None if not steady else "g" if 0.3 < g < 2.0 else "m/s^2" if 30.0 < g < 200.0 else None
        )
        fix = (
            f': give the accelerometer\'s unit in a --config file, [imu] acc_unit = "{unit}"'
            if unit
            else ": a dead sensor, or the wrong [imu] acc_unit ('g' or 'm/s^2')"
        )
        raise InputError(
            f"{src}: the specific force's median magnitude is {g:.3g} m/s², not gravity's 9.8{fix}"
        )
    if not gravity and np.ptp(f, axis=0).max() == 0.0:
        raise InputError(f"{src}: the specific force reads one constant: a dead sensor")
    if imu.w_rad_s is not None and np.ptp(imu.w_rad_s, axis=0).max() == 0.0:
        raise InputError(f"{src}: the gyro reads one constant on every axis: a dead sensor")
    for kind, x in (("acc", f), ("gyro", imu.w_rad_s)):
        if x is None or x.shape[0] < 100:
            continue
        top = np.abs(x).max(axis=0)
        share = (np.abs(x) >= top * (1.0 - 1e-9)).mean(axis=0)
        for j in range(x.shape[1]):
            if top[j] >= RAIL_MIN[kind] and share[j] > RAIL_SHARE:
                unit = "m/s²" if kind == "acc" else "rad/s"
                raise InputError(
                    f"{src}: {kind} axis {'xyz'[j]} sits at ±{top[j]:.4g} {unit} in "
                    f"{100 * share[j]:.0f}% of the samples: a saturated sensor (its range "
                    "exceeded), or the wrong [imu] unit"
                )


# 1970-01-01 to 1980-01-06, the Unix and the GPS time's epochs [s]
UNIX_GPS_EPOCHS_S = 315_964_800.0


def check_overlap(imu: ImuSamples, fixes: GnssFixes, role: str = "GNSS") -> None:
    """At least two of the fixes inside the IMU's time; else one line naming both files."""
    inside = (fixes.t >= imu.t[0]) & (fixes.t <= imu.t[-1])
    if inside.sum() >= 2:
        return
    if len(fixes) < 2:  # too few to fuse, wherever they lie: not a matter of clocks
        raise InputError(
            f"{fixes.source}: {len(fixes)} usable {role} fix{'es' if len(fixes) != 1 else ''}"
            f" in the file (a run needs at least two){_skipped_words(fixes)}"
        )
    off = float(np.median(fixes.t) - np.median(imu.t))
    days = round(off / 86400.0)
    hint = (
        f"; they are {abs(days)} day(s) apart: a date or a clock is off"
        if days and abs(off - 86400.0 * days) < 3600.0
        else ": the files are of different times, or a clock is off"
    )
    if abs(off + UNIX_GPS_EPOCHS_S) < 86400.0:
        # seconds since 1970 where GPS seconds (since 1980-01-06) were expected
        hint = (
            f"; the IMU's times are {UNIX_GPS_EPOCHS_S:.0f} s late, as Unix-style seconds are: "
            "give a CSV's time origin, [imu] csv_time_origin_gpst_s = "
            f"-{UNIX_GPS_EPOCHS_S:.1f} (Unix seconds on the UTC scale: "
            f"-{UNIX_GPS_EPOCHS_S - 18.0:.1f}, the 18 leap seconds since 1980)"
        )
    raise InputError(
        f"{fixes.source}: {int(inside.sum())} of its {len(fixes)} {role} fixes (GPST "
        f"{fixes.t[0]:.1f}–{fixes.t[-1]:.1f} s) fall inside the IMU log {imu.source} (GPST "
        f"{imu.t[0]:.1f}–{imu.t[-1]:.1f} s){hint}"
    )
