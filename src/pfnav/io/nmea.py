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
from pathlib import Path

import numpy as np
import pynmea2

from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.records import GnssFixes, note_skip
from pfnav.io.tables import InputError

GGA_TO_Q = {4: 1, 5: 2, 2: 4, 1: 5, 3: 5, 6: 0}
KNOT = 1852.0 / 3600.0


def looks_like_nmea(path: Path) -> bool:
    """True when one of the first lines is an NMEA sentence."""
    try:
        with open(path, errors="replace") as fh:
            return any(ln.lstrip().startswith("$") and "," in ln for ln in fh.readlines(4096))
    except OSError:
        return False


def read_nmea(path: str | Path) -> GnssFixes:
    """Read an NMEA log into :class:`GnssFixes` (GPST seconds)."""
    p = Path(path)
    try:
        lines = p.read_text(errors="replace").splitlines()
    except FileNotFoundError as e:
        raise InputError(f"{p}: no such file") from e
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
                if tod not in epochs:
                    order.append(tod)
                epochs.setdefault(tod, {}).update(ep)
                last = tod
            elif kind == "RMC" and msg.timestamp is not None and msg.datestamp is not None:
                tod = msg.timestamp.replace(tzinfo=None)
                dates[tod] = msg.datestamp
                if msg.spd_over_grnd is not None and msg.true_course is not None:
                    v = float(msg.spd_over_grnd) * KNOT
                    c = np.radians(float(msg.true_course))
                    epochs.setdefault(tod, {})["vel"] = (v * np.sin(c), v * np.cos(c), 0.0)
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
        raise InputError(f"{p}: no GGA fixes")
    if not dates:
        raise InputError(f"{p}: no RMC sentence, so no date for the fixes' times of day")
    # each epoch takes the date of the nearest RMC before it, rolling over at midnight
    stamps = []
    date = None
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
    if all("std" in e for e in ep):
        fixes.std_enu_m = np.array([e["std"] for e in ep])
    if all("vel" in e for e in ep):
        fixes.vel_enu_mps = np.array([e["vel"] for e in ep])
    _, first = np.unique(fixes.t, return_index=True)
    if first.size < fixes.t.size:
        fixes.skipped["repeated_epoch"] = fixes.t.size - first.size
    return fixes.select(first)
