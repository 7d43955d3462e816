"""RTKLIB solution files (``.pos``): geodetic (deg) or ECEF positions, GPST or UTC, the
quality flag Q, standard deviations and, when the solution has them, velocities.

The header's last ``%`` line names the columns; the time is either ``yyyy/mm/dd hh:mm:ss.sss``
or ``week tow``, on the scale the header names (``GPST`` or ``UTC``; UTC is converted to GPST
with leap seconds). A malformed or truncated data line is skipped and counted with its line
number: the lines around it are independent epochs, so going on is safe.

RTKLIB writes covariances as sign(c)·√|c| (``sdne``, ``sdxy`` …); ECEF covariances are
rotated to east-north-up at each fix, ECEF velocities likewise.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pymap3d

from pfnav.io.gnsstime import datetime_to_gpst, week_tow_to_gpst
from pfnav.io.records import GnssFixes, note_skip
from pfnav.io.tables import InputError
from pfnav.io.text import read_text_lines, strict_float

# RTKLIB's time columns: yyyy/mm/dd hh:mm:ss.sss (numpy would also take a time zone)
DATE = re.compile(r"\d{4}/\d{2}/\d{2}", re.A)
CLOCK = re.compile(r"\d{2}:\d{2}:\d{2}(\.\d+)?", re.A)


def looks_like_rtklib(path: Path) -> bool:
    """True when the file's first lines are RTKLIB's ``%`` header."""
    try:
        with open(path, errors="replace") as fh:
            head = [fh.readline() for _ in range(40)]
    except OSError:
        return False
    return any(ln.startswith("%") and ("GPST" in ln or "UTC" in ln) for ln in head)


def _signed_sq(x: np.ndarray) -> np.ndarray:
    return np.sign(x) * x * x


def _enu_rotation(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """R (K, 3, 3) with enu = R @ ecef for directions at each geodetic point."""
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    r = np.empty((la.size, 3, 3))
    r[:, 0] = np.stack([-so, co, np.zeros_like(so)], axis=1)
    r[:, 1] = np.stack([-sl * co, -sl * so, cl], axis=1)
    r[:, 2] = np.stack([cl * co, cl * so, sl], axis=1)
    return r


def read_rtklib_pos(path: str | Path) -> GnssFixes:
    """Read an RTKLIB ``.pos`` solution file into :class:`GnssFixes`.

    Raises
    ------
    InputError
        No RTKLIB header, an unsupported layout (degrees-minutes-seconds, baselines), or no
        usable epoch.
    """
    p = Path(path)
    text = read_text_lines(p)
    header = None
    first_data = None
    for i, ln in enumerate(text):
        if ln.startswith("%"):
            if "GPST" in ln or "UTC" in ln:
                header = (i + 1, ln)
        elif ln.strip():
            first_data = i
            break
    if header is None:
        raise InputError(f"{p}: not an RTKLIB solution file (no '%  GPST'/'%  UTC' header line)")
    hline = header[1]
    scale = "UTC" if "UTC" in hline.split()[1] else "GPST"
    if "x-ecef" in hline:
        kind = "xyz"
    elif "latitude(deg)" in hline:
        kind = "llh"
    elif "latitude(d" in hline:
        raise InputError(
            f"{p}, line {header[0]}: degree-minute-second latitudes are not "
            "supported; write the solution with 'deg' in RTKLIB"
        )
    else:
        raise InputError(
            f"{p}, line {header[0]}: unsupported solution layout (only "
            "lat/lon/height and ECEF XYZ are read)"
        )
    has_vel = ("vn(m/s)" in hline) or ("vx(m/s)" in hline)
    n_after_time = 13 + (9 if has_vel else 0)
    fixes = GnssFixes(
        np.empty(0), np.empty(0), np.empty(0), np.empty(0), np.empty(0, int), source=p
    )
    if first_data is None:
        raise InputError(f"{p}: no solution epochs after the header")
    week_tow = "/" not in text[first_data].split()[0]
    fast = _epochs_at_once(text, first_data, n_after_time, week_tow)
    if fast is not None:
        a, times, lines = fast
        fixes.rows_read = len(lines)
        return _fixes_of(fixes, a, times, lines, week_tow, scale, kind, has_vel, p)
    rows, times, lines = [], [], []
    for i in range(first_data, len(text)):
        ln = text[i]
        if not ln.strip() or ln.startswith("%"):
            continue
        fixes.rows_read += 1
        tok = ln.split()
        if len(tok) < 2 + n_after_time:
            note_skip(fixes, "truncated_line", f"line {i + 1}")
            continue
        try:
            vals = [strict_float(v) for v in tok[2 : 2 + n_after_time]]
            if week_tow:
                times.append((strict_float(tok[0]), strict_float(tok[1])))
            else:
                if not (DATE.fullmatch(tok[0]) and CLOCK.fullmatch(tok[1])):
                    raise ValueError(f"not a GPST date and time: {tok[0]} {tok[1]}")
                times.append(np.datetime64(tok[0].replace("/", "-") + "T" + tok[1], "ns"))
        except ValueError:
            note_skip(fixes, "malformed_line", f"line {i + 1}")
            continue
        rows.append(vals)
        lines.append(i + 1)
    if not rows:
        raise InputError(f"{p}: no usable solution epochs")
    return _fixes_of(fixes, np.array(rows), times, lines, week_tow, scale, kind, has_vel, p)


def _epochs_at_once(
    text: list[str], first_data: int, n_after_time: int, week_tow: bool
) -> tuple[np.ndarray, np.ndarray, list[int]] | None:
    """Every epoch line's numbers and time read at once by numpy's C reader — where every
    line is whole and reads as the line-by-line reader would take it (ASCII, no ``_`` that
    Python's float would take, a GPST date and time of :data:`DATE` and :data:`CLOCK`);
    None otherwise, for that reader to skip, count and name each bad line. Returns the
    numbers after the time, the times (week and time of week, or ``datetime64[ns]``) and
    the line numbers."""
    import io

    idx = [i for i in range(first_data, len(text)) if text[i].strip() and text[i][0] != "%"]
    if not idx:
        return None
    body = "\n".join(text[i] for i in idx)
    if not body.isascii() or "_" in body or "(" in body:
        return None
    width = 2 + n_after_time
    try:
        a = np.loadtxt(
            io.StringIO(body), usecols=range(2, width), dtype=float, ndmin=2, comments=None
        )
        head = np.loadtxt(io.StringIO(body), usecols=(0, 1), dtype=str, ndmin=2, comments=None)
        if week_tow:
            times = head.astype(float)
        else:
            if not all(DATE.fullmatch(d) and CLOCK.fullmatch(c) for d, c in head):
                return None
            iso = np.char.add(np.char.add(np.char.replace(head[:, 0], "/", "-"), "T"), head[:, 1])
            times = iso.astype("datetime64[ns]")
    except ValueError:
        return None
    if a.shape != (len(idx), n_after_time):
        return None
    return a, times, [i + 1 for i in idx]


def _fixes_of(fixes, a, times, lines, week_tow, scale, kind, has_vel, p) -> GnssFixes:
    """The fixes of the epochs read (``a`` the numbers after the time, ``times`` the
    (week, time of week) pairs or datetimes, ``lines`` their line numbers)."""
    if week_tow:
        wt = np.array(times)
        t = week_tow_to_gpst(wt[:, 0], wt[:, 1])
        if scale == "UTC":
            raise InputError(f"{p}: week/time-of-week on the UTC scale is not supported")
    else:
        t = datetime_to_gpst(np.array(times), scale)
    q = np.nan_to_num(a[:, 3]).astype(int)  # no Q: 0, "unknown", which no filter keeps
    ns = np.nan_to_num(a[:, 4]).astype(int)
    if kind == "llh":
        lat, lon, h = a[:, 0], a[:, 1], a[:, 2]
        std_enu = np.stack([a[:, 6], a[:, 5], a[:, 7]], axis=1)  # sde, sdn, sdu
        vel = vstd = None
        if has_vel:
            vel = np.stack([a[:, 14], a[:, 13], a[:, 15]], axis=1)  # ve, vn, vu
            vstd = np.stack([a[:, 17], a[:, 16], a[:, 18]], axis=1)
    else:
        lat, lon, h = pymap3d.ecef2geodetic(a[:, 0], a[:, 1], a[:, 2])
        r = _enu_rotation(lat, lon)
        sx, sy, sz, sxy, syz, szx = (a[:, j] for j in range(5, 11))
        c = np.empty((a.shape[0], 3, 3))
        c[:, 0, 0], c[:, 1, 1], c[:, 2, 2] = sx * sx, sy * sy, sz * sz
        c[:, 0, 1] = c[:, 1, 0] = _signed_sq(sxy)
        c[:, 1, 2] = c[:, 2, 1] = _signed_sq(syz)
        c[:, 2, 0] = c[:, 0, 2] = _signed_sq(szx)
        c_enu = r @ c @ np.transpose(r, (0, 2, 1))
        std_enu = np.sqrt(np.clip(np.diagonal(c_enu, axis1=1, axis2=2), 0, None))
        vel = vstd = None
        if has_vel:
            vel = np.einsum("kij,kj->ki", r, a[:, 13:16])
            cv = np.zeros((a.shape[0], 3, 3))
            for j in range(3):
                cv[:, j, j] = a[:, 16 + j] ** 2
            vstd = np.sqrt(np.diagonal(r @ cv @ np.transpose(r, (0, 2, 1)), axis1=1, axis2=2))
    # in the file's order: time that repeats or goes back is for the validation layer
    # (pfnav.io.validate) to count or refuse, with the line
    fixes.t = t
    fixes.lat_deg, fixes.lon_deg, fixes.h_m = lat, lon, h
    fixes.quality, fixes.n_sats = q, ns
    fixes.std_enu_m = std_enu
    fixes.vel_enu_mps = vel
    fixes.vel_std_enu_mps = vstd
    fixes.lines = np.array(lines, dtype=np.int64)
    return fixes
