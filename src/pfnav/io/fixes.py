"""GNSS fixes from any format pfnav reads: RTKLIB .pos, NMEA, u-blox UBX (NAV-PVT),
Xsens exports."""

from __future__ import annotations

from pathlib import Path

from pfnav.io.records import GnssFixes
from pfnav.io.tables import InputError
from pfnav.io.text import refuse_utf16


def read_fixes(path: str | Path, fmt: str, date_hint_gpst: float | None = None) -> GnssFixes:
    """GNSS fixes of any supported format (``auto`` detects it); ``date_hint_gpst`` [s] dates
    a log that gives only times of day (NMEA without RMC): the IMU log's time. (Fixes made
    from raw measurements, ``ubx-raw`` and ``rinex-obs``, are :func:`pfnav.gnss.spp.
    raw_fixes`'s: the pipeline's read stage calls it.)"""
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
        else:
            with p.open("rb") as fh:
                head = fh.read(256)
            first = head.lstrip(b"\xef\xbb\xbf").split(b"\n")[0].decode("ascii", "replace")
            if head.startswith(b"//"):
                fmt = "xsens"
            elif [c.strip() for c in first.split(",")][:2] == ["t", "d"]:
                fmt = "pfnav-csv"
            else:
                refuse_utf16(p)
                raise InputError(
                    f"{p}: cannot tell the GNSS format: not an RTKLIB .pos (a '%  GPST' "
                    "header line), NMEA ('$' sentences), UBX or an Xsens export; name it "
                    "with --gnss-format"
                )
    if fmt == "rtklib":
        return read_rtklib_pos(p)
    if fmt == "nmea":
        return read_nmea(p, date_hint_gpst)
    if fmt == "ubx":
        return read_ubx(p)
    if fmt == "xsens":
        from pfnav.io.imu_logs import read_xsens_gnss

        return read_xsens_gnss(p)
    raise InputError(
        f"{p}: pfnav's along-track gnss.csv (t, d) holds distances along a track, not "
        "fixes on the map; a sensor log needs RTKLIB .pos, NMEA, UBX or Xsens fixes"
    )
