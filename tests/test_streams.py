"""The live streams' parsers (#25): what a byte stream says, cut anywhere, as the files'
readers read it — NMEA epochs across midnight and without RMC, an IMU's CSV header in
another order, NAV-PVT frames written and read back."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pynmea2

from pfnav.config import ImuConfig
from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.records import GnssFixes
from pfnav.io.ubx import pvt_frames, read_ubx
from pfnav.live.streams import ImuLineParser, NmeaParser, UbxParser


def _sentence(kind: str, fields: list[str]) -> bytes:
    """One checksummed sentence (pynmea2 writes it)."""
    return (str(getattr(pynmea2, kind)("GN", kind, tuple(fields))) + "\r\n").encode()


def _epoch(hms: str, ddmmyy: str | None, lat: str, course: str = "90.0") -> bytes:
    """A u-blox's order: RMC (date, speed, course) before GGA."""
    out = b""
    if ddmmyy is not None:
        out += _sentence("RMC", [hms, "A", lat, "N", "10508.8299894", "W", "2.000", course,
                                 ddmmyy, "", "", "A", "V"])  # fmt: skip
    out += _sentence("GGA", [hms, lat, "N", "10508.8299894", "W", "1", "12", "0.62",
                             "1601.435", "M", "-21.387", "M", "", ""])  # fmt: skip
    return out


def _fixes(parser, data: bytes, step: int = 7) -> GnssFixes:
    out = []
    for i in range(0, len(data), step):
        out += parser.feed(data[i : i + step])
    return out


def test_nmea_epochs_across_midnight_keep_their_dates_and_velocities():
    data = b"".join(
        _epoch(h, d, f"4005.80149{i:02d}")
        for i, (h, d) in enumerate(
            [("235959.50", "311224"), ("235959.75", "311224"), ("000000.00", "010125"),
             ("000000.25", "010125"), ("000000.50", "010125")]
        )
    )  # fmt: skip
    fx = _fixes(NmeaParser("nmea"), data)
    assert len(fx) == 5  # each sent once its burst (RMC, GGA) is whole
    t = np.concatenate([f.t for f in fx])
    want = datetime_to_gpst(
        np.array(
            [np.datetime64(x, "ns") for x in ("2024-12-31T23:59:59.50", "2024-12-31T23:59:59.75",
                                               "2025-01-01T00:00:00.00", "2025-01-01T00:00:00.25",
                                               "2025-01-01T00:00:00.50")]
        ),
        "UTC",
    )  # fmt: skip
    np.testing.assert_array_equal(t, want)
    vel = np.concatenate([f.vel_enu_mps for f in fx])
    assert np.isfinite(vel).all() and np.allclose(vel[:, 0], 2.0 * 1852 / 3600)


def test_an_nmea_stream_without_rmc_takes_the_imus_day():
    data = b"".join(
        _epoch(h, None, "4005.8014957") for h in ("120000.00", "120001.00", "120002.00")
    )
    day = datetime_to_gpst(np.array([np.datetime64("2025-07-08T11:59:00", "ns")]), "UTC")[0]
    hint = {"t": None}
    p = NmeaParser("nmea", lambda: hint["t"])
    assert _fixes(p, data[:-10]) == []  # no date yet: waiting, not guessing
    hint["t"] = float(day)
    fx = _fixes(p, data[-10:] + _epoch("120003.00", None, "4005.8014957"))
    assert len(fx) == 4
    assert dt.datetime(2025, 7, 8, 12, 0) == dt.datetime(1980, 1, 6) + dt.timedelta(
        seconds=float(fx[0].t[0]) - 18.0
    )


def test_an_imu_stream_reads_its_header_by_name():
    """Columns in another order, named by the stream's header: the same samples."""
    lines = b"gyro_x,t,acc_x,acc_y,acc_z,gyro_y,gyro_z\n0.1,100.0,1.0,2.0,3.0,0.2,0.3\n"
    p = ImuLineParser(ImuConfig())
    t, f, w = p.feed(lines[:13]) or p.feed(lines[13:])
    assert t.tolist() == [100.0] and f.tolist() == [[1.0, 2.0, 3.0]]
    assert w.tolist() == [[0.1, 0.2, 0.3]] and p.counts.skipped == {"header": 1}


def test_nav_pvt_frames_read_back_to_the_nearest_step(tmp_path):
    """pvt_frames → the UBX reader and the stream parser: times to the nanosecond, lat/lon
    rounded to the frame's 1e-7° (not truncated), velocities to 1 mm/s."""
    t = datetime_to_gpst(np.array([np.datetime64("2025-07-08T19:34:22.813", "ns")]), "UTC")
    fx = GnssFixes(np.array([t[0], t[0] + 0.2]), np.array([47.12345678999, -33.00000004]),
                   np.array([-105.14702479, 151.20000006]), np.array([1601.937, 12.0]),
                   np.array([1, 5]))  # fmt: skip
    fx.std_enu_m = np.array([[0.02, 0.02, 0.04], [np.nan, np.nan, np.nan]])
    fx.vel_enu_mps = np.array([[1.2345, -0.5, 0.01], [0.0, 0.0, 0.0]])
    data = b"".join(pvt_frames(fx))
    (tmp_path / "x.ubx").write_bytes(data)
    back = read_ubx(tmp_path / "x.ubx")
    np.testing.assert_allclose(back.t, fx.t, atol=1e-9)
    np.testing.assert_array_equal(back.lat_deg, [47.1234568, -33.0])
    np.testing.assert_array_equal(back.lon_deg, [-105.1470248, 151.2000001])
    np.testing.assert_allclose(back.vel_enu_mps[0], [1.234, -0.5, 0.01], atol=1.1e-3)
    assert back.quality.tolist() == [1, 5]
    streamed = _fixes(UbxParser("ubx"), data, 5)
    np.testing.assert_array_equal(np.concatenate([f.lat_deg for f in streamed]), back.lat_deg)
