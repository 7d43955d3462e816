"""u-blox UBX logs: NAV-PVT fixes, parsed with pyubx2.

A NAV-PVT epoch's time is its UTC date and time (with ``nano``) when the receiver marks both
valid, converted to GPST with leap seconds; the position is WGS-84 latitude, longitude and
ellipsoidal height; velocity north-east-down becomes east-north-up; hAcc/vAcc are the reported
standard deviations. Quality (RTKLIB's Q): carrier solution fixed → 1, float → 2, a 3-D fix
→ 5, anything without ``gnssFixOk`` → 0. Epochs without a valid time, and bytes pyubx2 cannot
frame, are skipped and counted. (The receiver's own IMU, ESF-RAW/ESF-MEAS, is not read yet.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pyubx2 import ERR_LOG, UBX_PROTOCOL, UBXReader

from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.records import GnssFixes, note_skip
from pfnav.io.tables import InputError


def looks_like_ubx(path: Path) -> bool:
    """True when the file holds UBX sync characters near its start."""
    try:
        with open(path, "rb") as fh:
            return b"\xb5\x62" in fh.read(4096)
    except OSError:
        return False


def read_ubx(path: str | Path) -> GnssFixes:
    """Read the NAV-PVT epochs of a UBX log into :class:`GnssFixes`."""
    p = Path(path)
    try:
        stream = p.open("rb")
    except FileNotFoundError as e:
        raise InputError(f"{p}: no such file") from e
    fixes = GnssFixes(
        np.empty(0), np.empty(0), np.empty(0), np.empty(0), np.empty(0, int), source=p
    )
    rows = []
    with stream:
        n = 0

        def on_error(err, fixes=fixes) -> None:  # a frame pyubx2 cannot parse: counted
            note_skip(fixes, "unparsed_frame", f"after message {n}: {err}")

        reader = UBXReader(
            stream, protfilter=UBX_PROTOCOL, quitonerror=ERR_LOG, errorhandler=on_error
        )
        while True:
            raw, msg = reader.read()
            if raw is None:
                break
            n += 1
            if msg is None or getattr(msg, "identity", "") != "NAV-PVT":
                continue
            fixes.rows_read += 1
            if not (msg.validDate and msg.validTime):
                note_skip(fixes, "no_valid_time", f"message {n}")
                continue
            if not msg.gnssFixOk:
                q = 0
            elif msg.carrSoln == 2:
                q = 1
            elif msg.carrSoln == 1:
                q = 2
            else:
                q = 5
            stamp = np.datetime64(
                f"{msg.year:04d}-{msg.month:02d}-{msg.day:02d}T{msg.hour:02d}:{msg.min:02d}:"
                f"{msg.second:02d}",
                "ns",
            ) + np.timedelta64(int(msg.nano), "ns")
            rows.append(
                (
                    stamp,
                    msg.lat,
                    msg.lon,
                    msg.height / 1000.0,
                    q,
                    msg.numSV,
                    msg.hAcc / 1000.0,
                    msg.vAcc / 1000.0,
                    msg.velE / 1000.0,
                    msg.velN / 1000.0,
                    -msg.velD / 1000.0,
                )
            )
    if not rows:
        raise InputError(f"{p}: no NAV-PVT epochs with a valid time")
    t = datetime_to_gpst(np.array([r[0] for r in rows]), "UTC")
    a = np.array([r[1:] for r in rows], dtype=float)
    fixes.t = t
    fixes.lat_deg, fixes.lon_deg, fixes.h_m = a[:, 0], a[:, 1], a[:, 2]
    fixes.quality = a[:, 3].astype(int)
    fixes.n_sats = a[:, 4].astype(int)
    h_std = a[:, 5] / np.sqrt(2.0)  # hAcc is horizontal: per axis
    fixes.std_enu_m = np.stack([h_std, h_std, a[:, 6]], axis=1)
    fixes.vel_enu_mps = a[:, 7:10]
    _, first = np.unique(fixes.t, return_index=True)
    if first.size < t.size:
        fixes.skipped["repeated_epoch"] = t.size - first.size
    return fixes.select(first)
