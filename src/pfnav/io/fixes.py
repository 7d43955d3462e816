"""GNSS fixes from any format pfnav reads: RTKLIB .pos, NMEA, u-blox UBX (NAV-PVT),
Xsens exports."""

from __future__ import annotations

from pathlib import Path

from pfnav.io.records import GnssFixes
from pfnav.io.tables import InputError


def read_fixes(path: str | Path, fmt: str) -> GnssFixes:
    """GNSS fixes of any supported format (``auto`` detects it)."""
    from pfnav.io.nmea import looks_like_nmea, read_nmea
    from pfnav.io.rtklib import looks_like_rtklib, read_rtklib_pos
    from pfnav.io.ubx import looks_like_ubx, read_ubx

    p = Path(path)
    if fmt == "auto":
        if looks_like_rtklib(p):
            fmt = "rtklib"
        elif looks_like_ubx(p):
            # a receiver's own log interleaves NMEA with UBX: NAV-PVT carries what NMEA
            # lacks (velocities, accuracies); NMEA only where there is no NAV-PVT at all
            try:
                return read_ubx(p)
            except InputError:
                if not looks_like_nmea(p):
                    raise
                fmt = "nmea"
        elif looks_like_nmea(p):
            fmt = "nmea"
        elif p.open("rb").read(2) == b"//":
            fmt = "xsens"
        else:
            fmt = "pfnav-csv"
    if fmt == "rtklib":
        return read_rtklib_pos(p)
    if fmt == "nmea":
        return read_nmea(p)
    if fmt == "ubx":
        return read_ubx(p)
    if fmt == "xsens":
        from pfnav.io.imu_logs import read_xsens_gnss

        return read_xsens_gnss(p)
    raise InputError(f"{p}: GNSS format {fmt!r} holds along-track positions, not fixes")
