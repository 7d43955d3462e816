"""NMEA 0183 logs (GGA, RMC, VTG, GST), parsed with pynmea2.

An epoch is a GGA fix (position, quality, satellites; ellipsoidal height = altitude + geoid
separation); the RMC of the same time gives the date and the horizontal velocity (speed over
ground and true course), a VTG after it the velocity when there is no RMC, and a GST of the
same time the standard deviations. Times are UTC and become GPST with leap seconds; the date
comes from the RMC sentences (a file without any is an error: a time of day alone is not a
time). A line that does not parse or fails its checksum is skipped and counted; a GGA without
a fix (quality 0) is counted too.

GGA quality → RTKLIB's Q: 4 RTK fixed → 1, 5 RTK float → 2, 2 DGPS → 4, 1 GPS → 5, 6 dead
reckoning → 0 (dropped by any ``max_quality``).
"""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path

import numpy as np
import pynmea2

from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.records import GnssFixes, note_skip
from pfnav.io.tables import InputError
from pfnav.io.text import read_text_lines

GGA_TO_Q = {4: 1, 5: 2, 2: 4, 1: 5, 3: 5, 6: 0}
# The σ per horizontal axis [m] a fix of each quality (RTKLIB's Q) is given where its
# receiver sends no GST: RTK fixed, float, DGPS — the solutions' own classes (an RTK fix is
# centimetres; taken at [strapdown] gnss_sigma_m's metres, walk0827's NMEA fixes fused to
# 0.60 m at the fixes against their own 0.004 m); single fixes keep that default (NaN).
# Vertical ×2. What a log shows of its own jitter and wander is still estimated from it.
QUALITY_SIGMA_M = {1: 0.02, 2: 0.3, 4: 1.0}


def nominal_sigma(quality: np.ndarray) -> np.ndarray:
    """Each fix's σ (E, N, U) [m] from its quality (:data:`QUALITY_SIGMA_M`; NaN: none)."""
    h = np.array([QUALITY_SIGMA_M.get(int(q), np.nan) for q in quality])
    return np.stack([h, h, 2.0 * h], axis=1).reshape(-1, 3)


KNOT = 1852.0 / 3600.0


def looks_like_nmea(path: Path) -> bool:
    """True when one of the first lines is an NMEA sentence."""
    try:
        with open(path, errors="replace") as fh:
            return any(ln.lstrip().startswith("$") and "," in ln for ln in fh.readlines(4096))
    except OSError:
        return False


def _date_near(tod: dt.time, gpst_s: float) -> dt.date:
    """The UTC date that puts the time of day ``tod`` nearest to the GPST ``gpst_s``."""
    from pfnav.io.gnsstime import gpst_to_datetime, leap_seconds

    near_gpst = gpst_to_datetime(np.array([gpst_s]))[0]
    near = near_gpst - np.timedelta64(int(leap_seconds(near_gpst)), "s")
    day = near.astype("datetime64[D]").item()
    cands = [day + dt.timedelta(days=k) for k in (-1, 0, 1)]
    ref = near.astype("datetime64[us]").item()
    return min(cands, key=lambda d: abs((dt.datetime.combine(d, tod) - ref).total_seconds()))


def read_nmea(path: str | Path, date_hint_gpst: float | None = None) -> GnssFixes:
    """Read an NMEA log into :class:`GnssFixes` (GPST seconds). Without RMC sentences the
    date comes from ``date_hint_gpst`` [s] (the IMU log's time: the fixes are the day's
    that puts them nearest it)."""
    p = Path(path)
    lines = read_text_lines(p, binary_ok=True)
    fixes = GnssFixes(
        np.empty(0), np.empty(0), np.empty(0), np.empty(0), np.empty(0, int), source=p
    )
    epochs: dict[dt.time, dict] = {}
    order: list[dt.time] = []
    dates: dict[dt.time, dt.date] = {}
    last = None
    for i, ln in enumerate(lines):
        ln = ln.strip()
        if not ln.startswith("$"):
            continue
        fixes.rows_read += 1
        try:
            msg = pynmea2.parse(ln, check=True)
        except pynmea2.ChecksumError:
            note_skip(fixes, "bad_checksum", f"line {i + 1}")
            continue
        except (pynmea2.ParseError, ValueError, AttributeError):
            note_skip(fixes, "malformed_sentence", f"line {i + 1}")
            continue
        kind = msg.sentence_type
        try:
            if kind == "GGA":
                if not msg.gps_qual or msg.latitude is None or msg.timestamp is None:
                    note_skip(fixes, "no_fix", f"line {i + 1}")
                    continue
                sep = float(msg.geo_sep) if msg.geo_sep not in (None, "") else 0.0
                ep = {
                    "lat": float(msg.latitude),
                    "lon": float(msg.longitude),
                    "h": float(msg.altitude) + sep,
                    "q": GGA_TO_Q.get(int(msg.gps_qual), 0),
                    "ns": int(msg.num_sats or 0),
                }
                tod = msg.timestamp.replace(tzinfo=None)
                if last is not None and tod < last and _seconds(last) - _seconds(tod) < 43200:
                    # back by less than half a day: a stale sentence from the receiver's
                    # buffer, not midnight
                    note_skip(fixes, "stale_sentence", f"line {i + 1}")
                    continue
                if "lat" not in epochs.get(tod, {}):
                    # the epoch's first GGA (a u-blox sends its RMC first: the epoch
                    # exists by then, without a position)
                    order.append(tod)
                ep["line"] = i + 1
                epochs.setdefault(tod, {}).update(ep)
                last = tod
            elif kind == "RMC" and msg.timestamp is not None and msg.datestamp is not None:
                tod = msg.timestamp.replace(tzinfo=None)
                dates[tod] = msg.datestamp
                vel = rmc_velocity(msg)
                if vel is not None:
                    epochs.setdefault(tod, {}).update(vel)
            elif kind == "VTG" and last is not None and "vel" not in epochs[last]:
                if msg.spd_over_grnd_kmph is not None and msg.true_track is not None:
                    v = float(msg.spd_over_grnd_kmph) / 3.6
                    c = np.radians(float(msg.true_track))
                    epochs[last]["vel"] = (v * np.sin(c), v * np.cos(c), 0.0)
            elif kind == "GST" and msg.timestamp is not None:
                tod = msg.timestamp.replace(tzinfo=None)
                if msg.std_dev_latitude is not None:
                    epochs.setdefault(tod, {})["std"] = (
                        float(msg.std_dev_longitude),
                        float(msg.std_dev_latitude),
                        float(msg.std_dev_altitude),
                    )
        except (TypeError, ValueError):
            note_skip(fixes, "malformed_sentence", f"line {i + 1}")
    order = [tod for tod in order if "lat" in epochs[tod]]
    if not order:
        # what was skipped is the cause (every checksum bad, every fix invalid), not "no GGA"
        why = ", ".join(f"{n} {r}" for r, n in fixes.skipped.items())
        raise InputError(
            f"{p}: no usable GGA fixes in {fixes.rows_read} sentences"
            + (f"; skipped: {why}" if why else "")
        )
    date = None
    if not dates:
        if date_hint_gpst is None:
            raise InputError(f"{p}: no RMC sentence, so no date for the fixes' times of day")
        date = _date_near(order[0], date_hint_gpst)
    # each epoch takes the date of the nearest RMC before it, rolling over at midnight
    stamps = []
    rmc_sorted = sorted(dates)
    prev_tod = None
    for tod in order:
        if tod in dates:
            date = dates[tod]
        elif date is None:
            date = dates[rmc_sorted[0]]
        elif prev_tod is not None and tod < prev_tod:
            date = date + dt.timedelta(days=1)
        prev_tod = tod
        stamps.append(np.datetime64(dt.datetime.combine(date, tod), "ns"))
    t = datetime_to_gpst(np.array(stamps), "UTC")
    ep = [epochs[tod] for tod in order]
    fixes.t = t
    fixes.lat_deg = np.array([e["lat"] for e in ep])
    fixes.lon_deg = np.array([e["lon"] for e in ep])
    fixes.h_m = np.array([e["h"] for e in ep])
    fixes.quality = np.array([e["q"] for e in ep], dtype=int)
    fixes.n_sats = np.array([e["ns"] for e in ep], dtype=int)
    fixes.lines = np.array([e["line"] for e in ep], dtype=np.int64)
    keep = np.ones(len(ep), bool)
    if fixes.std_enu_m is None:  # no GST: the quality's class
        fixes.std_enu_m = nominal_sigma(fixes.quality)
    if fixes.vel_enu_mps is None and np.mean(["vel" in e for e in ep]) >= 0.9:
        # the σ of a velocity whose course the receiver blanked (NaN: the filter's default)
        fixes.vel_std_enu_mps = np.array([e.get("vstd", (np.nan,) * 3) for e in ep])
    for key, attr, reason in (
        ("std", "std_enu_m", "no_gst_sentence"),
        ("vel", "vel_enu_mps", "no_velocity_sentence"),
    ):
        has = np.array([key in e for e in ep])
        # a log that carries velocities (sigmas) carries them for nearly every epoch: the
        # few without (an RMC cut short at the end) are left out and counted rather than
        # dropping every epoch's
        if has.mean() >= 0.9:
            setattr(fixes, attr, np.array([e.get(key, (np.nan,) * 3) for e in ep]))
            if (~has).any():
                keep &= has
                fixes.skipped[reason] = int((~has).sum())
    return fixes.select(keep)


def rmc_velocity(msg) -> dict | None:
    """An RMC's velocity (ENU, m/s) as ``{"vel": …}``, or None without a speed. A speed
    without a course is a receiver standing or creeping (a u-blox blanks the course below
    about 0.2 kn: walk0827's 124 standing epochs, 0–0.19 kn): taken as standing still, with
    the speed itself as each horizontal axis' σ (``"vstd"``; the error is at most that)."""
    if msg.spd_over_grnd is None:
        return None
    v = float(msg.spd_over_grnd) * KNOT
    if msg.true_course is None:
        return {"vel": (0.0, 0.0, 0.0), "vstd": (v, v, np.nan)}
    c = np.radians(float(msg.true_course))
    return {"vel": (v * np.sin(c), v * np.cos(c), 0.0)}


def _seconds(tod: dt.time) -> float:
    return tod.hour * 3600.0 + tod.minute * 60.0 + tod.second + tod.microsecond * 1e-6


def _nmea_angle(deg: float, width: int) -> tuple[str, str]:
    """A latitude (``width`` 2) or longitude (3) as NMEA writes it: degrees and decimal
    minutes to 1e-6 minute (1.8 mm), and its hemisphere."""
    hemi = ("N" if deg >= 0 else "S") if width == 2 else ("E" if deg >= 0 else "W")
    a = abs(deg)
    d = int(a)
    m = (a - d) * 60.0
    if round(m, 6) >= 60.0:  # 59.9999996' rounds up to the next degree
        d, m = d + 1, 0.0
    return f"{d:0{width}d}{m:09.6f}", hemi


def nmea_epoch(
    t_gpst: float,
    lat_deg: float,
    lon_deg: float,
    h_m: float,
    vel_ned_mps: np.ndarray,
    std_ned_m: np.ndarray,
    cov_ne_m2: float = 0.0,
    satellites: int = 0,
    coasting: bool = False,
    talker: str = "GN",
) -> list[str]:
    """One epoch of a solution as NMEA 0183 sentences — GGA, RMC and GST, checksummed by
    pynmea2 — for the programs that read a receiver's stream (RTKLIB, QGIS, gpsd clients,
    autopilots). UTC from GPST by the leap seconds; the height is the ellipsoid's, written
    as GGA's altitude with a geoid separation of 0 (pfnav carries no geoid model), so that
    altitude + separation is the height as a reader computes it. ``coasting`` (an outage:
    no fix since the IMU alone): GGA quality 6 and RMC mode E (estimated, dead reckoning),
    else quality 1 and mode A. GST carries the filter's own σ: the north and east σ, the
    horizontal 1σ ellipse's axes and orientation (degrees from true north) from
    ``std_ned_m`` and ``cov_ne_m2``, the down σ; its RMS field is left empty (a fused
    solution has no range residuals)."""
    from pfnav.io.gnsstime import gpst_to_datetime, leap_seconds

    t0 = gpst_to_datetime(np.array([t_gpst]))[0]
    # UTC to the hundredth NMEA writes, counted in whole hundredths (a float's 0.2499999
    # must not become .24)
    cs = int(round((t_gpst - leap_seconds(t0)) * 100.0))
    when = (np.datetime64("1980-01-06T00:00:00", "ms") + np.timedelta64(cs * 10, "ms")).astype(
        dt.datetime
    )
    hms = f"{when:%H%M%S}.{when.microsecond // 10000:02d}"
    lat, ns = _nmea_angle(lat_deg, 2)
    lon, ew = _nmea_angle(lon_deg, 3)
    sn, se, sd = (float(x) for x in std_ned_m)
    hdop = f"{math.hypot(sn, se):.2f}"
    q = "6" if coasting else "1"
    gga = pynmea2.GGA(talker, "GGA", (hms, lat, ns, lon, ew, q, f"{satellites:02d}", hdop,
                                      f"{h_m:.4f}", "M", "0.0", "M", "", ""))  # fmt: skip
    vn, ve = float(vel_ned_mps[0]), float(vel_ned_mps[1])
    speed_kn = math.hypot(vn, ve) / KNOT
    course = math.degrees(math.atan2(ve, vn)) % 360.0
    rmc = pynmea2.RMC(talker, "RMC", (hms, "A", lat, ns, lon, ew, f"{speed_kn:.3f}",
                                      f"{course:.2f}", f"{when:%d%m%y}", "", "",
                                      "E" if coasting else "A", "V"))  # fmt: skip
    # the horizontal ellipse: eigenvalues of [[σn², c], [c, σe²]], the major axis's angle
    # from north towards east
    a, b, c = sn * sn, se * se, float(cov_ne_m2)
    mid, half = 0.5 * (a + b), math.hypot(0.5 * (a - b), c)
    major, minor = math.sqrt(max(mid + half, 0.0)), math.sqrt(max(mid - half, 0.0))
    orient = math.degrees(0.5 * math.atan2(2.0 * c, a - b)) % 180.0
    gst = pynmea2.GST(talker, "GST", (hms, "", f"{major:.3f}", f"{minor:.3f}", f"{orient:.1f}",
                                      f"{sn:.3f}", f"{se:.3f}", f"{sd:.3f}"))  # fmt: skip
    return [str(gga), str(rmc), str(gst)]
