"""Readers: RTKLIB solutions and time tags, on small files the test writes and on the shared
drive; GPS time against published leap seconds."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from conftest import require_data

from pfnav.io.gnsstime import datetime_to_gpst, gpst_to_datetime, leap_seconds
from pfnav.io.rtklib import looks_like_rtklib, read_rtklib_pos
from pfnav.io.tables import InputError
from pfnav.io.timetag import counter_time_base, line_end_offsets, read_timetag
from pfnav.io.validate import validate_fixes

LLH_HEADER = (
    "% program   : RTKLIB\n"
    "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)"
    "   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio    vn(m/s)    ve(m/s)    vu(m/s)"
    "      sdvn     sdve     sdvu    sdvne    sdveu    sdvun\n"
)
ROW = (
    "2025/07/08 19:34:{s:06.3f}  40.0966268 -105.1474483 1601.4740 {q} 21 0.0100 0.0200 0.0300"
    " 0 0 0 0.0 0.0 1.0000 2.0000 0.5000 0.05 0.06 0.07 0 0 0\n"
)


def test_gpst_and_leap_seconds():
    # 2017-01-01 brought GPS - UTC to 18 s; the GPS epoch is second 0; week 2000 began
    # 2018-05-06 00:00 GPST
    assert leap_seconds(np.datetime64("2016-12-31T23:59:59")) == 17.0
    assert leap_seconds(np.datetime64("2017-01-01T00:00:00")) == 18.0
    assert datetime_to_gpst(np.array(["1980-01-06T00:00:00"], "datetime64[ns]"))[0] == 0.0
    t = datetime_to_gpst(np.array(["2018-05-06T00:00:00"], "datetime64[ns]"))[0]
    assert t == 2000 * 604800.0
    utc = datetime_to_gpst(np.array(["2018-05-05T23:59:42"], "datetime64[ns]"), "UTC")[0]
    assert utc == t
    back = gpst_to_datetime(np.array([t]))[0]
    assert back == np.datetime64("2018-05-06T00:00:00", "ns")


def test_rtklib_llh_with_velocity_and_a_bad_line(tmp_path):
    f = tmp_path / "a.pos"
    body = LLH_HEADER + ROW.format(s=18.5, q=1) + "2025/07/08 19:34:18.75 40.09\n"
    body += ROW.format(s=19.0, q=2).replace("1601.4740", "16x1.4")
    body += ROW.format(s=19.25, q=5) + ROW.format(s=19.25, q=5)
    f.write_text(body)
    assert looks_like_rtklib(f)
    fx = read_rtklib_pos(f)
    assert len(fx) == 3 and list(fx.lines) == [3, 6, 7]  # the file's epochs, in its order
    fx = validate_fixes(fx)  # the read stage's one validation layer drops the repeat
    assert len(fx) == 2 and fx.rows_read == 5
    assert fx.skipped == {"truncated_line": 1, "malformed_line": 1, "repeated_epoch": 1}
    assert fx.first_skipped["repeated_epoch"] == f"{f}, line 7"
    assert fx.first_skipped["truncated_line"] == "line 4"
    assert fx.first_skipped["malformed_line"] == "line 5"
    assert list(fx.quality) == [1, 5]
    np.testing.assert_allclose(fx.std_enu_m[0], [0.02, 0.01, 0.03])  # e, n, u
    np.testing.assert_allclose(fx.vel_enu_mps[0], [2.0, 1.0, 0.5])
    np.testing.assert_allclose(np.diff(fx.t), [0.75], atol=1e-6)  # float64 GPST: 0.24 µs


def test_rtklib_ecef_utc(tmp_path):
    lat, lon, h = 40.0966268, -105.1474483, 1601.474
    x, y, z = pymap3d.geodetic2ecef(lat, lon, h)
    ve, vn, vu = 3.0, 4.0, 0.0
    vx, vy, vz = pymap3d.enu2uvw(ve, vn, vu, lat, lon)
    hdr = (
        "%  UTC                   x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns   sdx(m)"
        "   sdy(m)   sdz(m)  sdxy(m)  sdyz(m)  sdzx(m) age(s)  ratio  vx(m/s) vy(m/s) vz(m/s)"
        " sdvx sdvy sdvz sdvxy sdvyz sdvzx\n"
    )
    row = (
        f"2025/07/08 19:34:00.000 {x:.4f} {y:.4f} {z:.4f} 1 20 0.5 0.5 0.5 0 0 0 0 0 "
        f"{vx:.6f} {vy:.6f} {vz:.6f} 0.1 0.1 0.1 0 0 0\n"
    )
    f = tmp_path / "b.pos"
    f.write_text(hdr + row)
    fx = read_rtklib_pos(f)
    np.testing.assert_allclose([fx.lat_deg[0], fx.lon_deg[0], fx.h_m[0]], [lat, lon, h], atol=1e-7)
    np.testing.assert_allclose(fx.vel_enu_mps[0], [ve, vn, vu], atol=1e-5)
    np.testing.assert_allclose(fx.std_enu_m[0], [0.5, 0.5, 0.5], atol=1e-9)  # isotropic
    gpst = datetime_to_gpst(np.array(["2025-07-08T19:34:18"], "datetime64[ns]"))[0]
    assert fx.t[0] == pytest.approx(gpst)  # UTC + 18 s


def test_rtklib_rejects_what_it_cannot_read(tmp_path):
    f = tmp_path / "c.pos"
    f.write_text("not a solution\n")
    with pytest.raises(InputError, match="not an RTKLIB solution"):
        read_rtklib_pos(f)
    f.write_text(LLH_HEADER)
    with pytest.raises(InputError, match="no solution epochs"):
        read_rtklib_pos(f)


def test_shared_drive_solution_and_time_tags():
    pos = require_data("drive0708/gnss_1934_sf.pos")
    fx = read_rtklib_pos(pos)
    assert len(fx) == 2197 and not fx.skipped
    assert (fx.quality == 1).sum() == 2189 and (fx.quality == 2).sum() == 8
    assert np.allclose(np.diff(fx.t), 0.25, atol=1e-3)
    assert str(gpst_to_datetime(fx.t[:1])[0]).startswith("2025-07-08T19:34:18.49")
    tag = require_data("drive0708/imu_1934.csv.tag")
    imu = require_data("drive0708/imu_1934.csv")
    tg = read_timetag(tag)
    assert tg.offset.size == 37632
    assert str(gpst_to_datetime(np.array([tg.start_gpst]))[0]).startswith("2025-07-08T19:34:21.854")
    lines = imu.read_text().splitlines()
    ends = line_end_offsets(np.array([len(ln) for ln in lines]), 2)
    assert ends[-1] == tg.offset[-1]  # CRLF line ends: the totals agree exactly
    counter = np.array([float(ln.rsplit(",", 1)[1]) for ln in lines])
    tb = counter_time_base(tg, counter, ends)
    assert tb.residual_std_s == pytest.approx(4.6e-3, abs=0.5e-3)
    assert (tb.b * 1000.0 - 1.0) * 1e6 == pytest.approx(13.0, abs=1.0)
    # the lower envelope: no line is timed later than it was written
    k = np.searchsorted(tg.offset, ends)
    ok = k < tg.offset.size
    assert np.all(tb(counter[ok]) <= tg.start_gpst + tg.t_s[k[ok]] + 1e-9)


def _nmea(kind: str, fields: list[str]) -> str:
    import pynmea2

    return str(getattr(pynmea2, kind)("GP", kind, fields))


def test_nmea_gga_rmc_gst_with_bad_lines_and_midnight(tmp_path):
    from pfnav.io.nmea import looks_like_nmea, read_nmea

    lines = []
    for hhmmss, date in (("235959.00", "311224"), ("000000.00", None), ("000001.00", None)):
        lines.append(
            _nmea(
                "GGA",
                [
                    hhmmss,
                    "4005.7976",
                    "N",
                    "10508.8469",
                    "W",
                    "4",
                    "12",
                    "0.8",
                    "1580.0",
                    "M",
                    "-21.5",
                    "M",
                    "",
                    "",
                ],
            )
        )
        if date:
            lines.append(
                _nmea(
                    "RMC",
                    [
                        hhmmss,
                        "A",
                        "4005.7976",
                        "N",
                        "10508.8469",
                        "W",
                        "10.0",
                        "90.0",
                        date,
                        "",
                        "",
                    ],
                )
            )
        lines.append(_nmea("GST", [hhmmss, "1.0", "0.5", "0.4", "10.0", "0.03", "0.02", "0.05"]))
    lines.insert(1, lines[0][:-2] + "00")  # a bad checksum
    lines.append(
        _nmea("GGA", ["000002.00", "", "", "", "", "0", "0", "", "", "M", "", "M", "", ""])
    )  # no fix
    f = tmp_path / "log.nmea"
    f.write_text("\n".join(lines) + "\n")
    assert looks_like_nmea(f)
    fx = read_nmea(f)
    assert len(fx) == 3
    assert fx.skipped == {"bad_checksum": 1, "no_fix": 1}
    # across midnight: one second apart, GPST = UTC + 18 s on 2024-12-31/2025-01-01
    np.testing.assert_allclose(np.diff(fx.t), [1.0, 1.0], atol=1e-6)
    t0 = datetime_to_gpst(np.array(["2024-12-31T23:59:59"], "datetime64[ns]"), "UTC")[0]
    assert fx.t[0] == pytest.approx(t0, abs=1e-6)
    assert fx.lat_deg[0] == pytest.approx(40 + 5.7976 / 60)
    assert fx.lon_deg[0] == pytest.approx(-(105 + 8.8469 / 60))
    assert fx.h_m[0] == pytest.approx(1580.0 - 21.5)  # ellipsoidal = MSL + geoid separation
    assert list(fx.quality) == [1, 1, 1]  # RTK fixed
    np.testing.assert_allclose(fx.std_enu_m[0], [0.02, 0.03, 0.05])
    assert fx.vel_enu_mps is None  # only the first epoch had an RMC


def test_nmea_without_a_date_is_an_error(tmp_path):
    from pfnav.io.nmea import read_nmea

    f = tmp_path / "log.nmea"
    f.write_text(
        _nmea(
            "GGA",
            [
                "120000.00",
                "4005.7976",
                "N",
                "10508.8469",
                "W",
                "1",
                "8",
                "0.9",
                "1580.0",
                "M",
                "-21.5",
                "M",
                "",
                "",
            ],
        )
        + "\n"
    )
    with pytest.raises(InputError, match="no RMC"):
        read_nmea(f)


def test_ubx_nav_pvt(tmp_path):
    from pyubx2 import GET, UBXMessage

    from pfnav.io.ubx import looks_like_ubx, read_ubx

    def pvt(second, carr, valid=1):
        return UBXMessage(
            "NAV",
            "NAV-PVT",
            GET,
            iTOW=1000 * second,
            year=2025,
            month=7,
            day=8,
            hour=19,
            min=34,
            second=second,
            validDate=valid,
            validTime=valid,
            fullyResolved=1,
            nano=250_000_000,
            fixType=3,
            gnssFixOk=1,
            carrSoln=carr,
            numSV=21,
            lon=-105.1474483,
            lat=40.0966268,
            height=1601474,
            hMSL=1622000,
            hAcc=14,
            vAcc=20,
            velN=1000,
            velE=-2000,
            velD=500,
            gSpeed=2236,
            headMot=0,
            sAcc=40,
            headAcc=0,
            pDOP=1.0,
        ).serialize()

    junk = b"\xb5\x62\x01\x07\x05\x00garbage"
    f = tmp_path / "log.ubx"
    f.write_bytes(pvt(18, 2) + pvt(19, 1) + pvt(20, 0, valid=0) + junk + pvt(21, 0))
    assert looks_like_ubx(f)
    fx = read_ubx(f)
    assert len(fx) == 3 and fx.skipped.get("no_valid_time") == 1
    assert sum(fx.skipped.values()) >= 2  # the invalid time and the broken frame, counted
    assert list(fx.quality) == [1, 2, 5]
    np.testing.assert_allclose(fx.vel_enu_mps[0], [-2.0, 1.0, -0.5])
    assert fx.h_m[0] == pytest.approx(1601.474)
    t0 = datetime_to_gpst(np.array(["2025-07-08T19:34:18.25"], "datetime64[ns]"), "UTC")[0]
    assert fx.t[0] == pytest.approx(t0, abs=1e-6)
    np.testing.assert_allclose(np.diff(fx.t), [1.0, 2.0], atol=1e-6)


def test_generic_imu_csv_units_and_a_nan_row(tmp_path):
    from pfnav.config import ImuConfig
    from pfnav.io.imu_logs import detect_imu_format, read_generic_csv

    f = tmp_path / "imu.csv"
    f.write_text(
        "t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z\n"
        "1000.00,0.1,0,-1,0,0,90\n1000.01,nan,0,-1,0,0,90\n1000.02,0.1,0,-1,0,0,90\n"
    )
    assert detect_imu_format(f) == "generic-csv"
    s, _ = read_generic_csv(f, ImuConfig(acc_unit="g", gyro_unit="deg/s", time_offset_s=0.5))
    assert len(s) == 2 and s.skipped == {"nonfinite_value": 1}
    np.testing.assert_allclose(s.f_m_s2[0], [0.980665, 0.0, -9.80665])
    np.testing.assert_allclose(s.w_rad_s[0, 2], np.pi / 2)
    np.testing.assert_allclose(s.t, [1000.5, 1000.52])


XSENS = (
    "// Start Time: 2025-07-08\n// Update Rate: 100.0Hz\n"
    "PacketCounter\tSampleTimeFine\tUTC_Nano\tUTC_Year\tUTC_Month\tUTC_Day\tUTC_Hour\t"
    "UTC_Minute\tUTC_Second\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\tLatitude\tLongitude\t"
    "Altitude\tVel_E\tVel_N\tVel_U\n"
)


def _xsens_row(k, ticks, sec, nano, lat):
    return (
        f"{k}\t{ticks}\t{nano}\t2025\t7\t8\t19\t34\t{sec}\t0.1\t0.2\t9.8\t0.01\t0.02\t"
        f"0.03\t{lat}\t-105.1\t1600\t1.0\t2.0\t0.0\n"
    )


def test_xsens_export_imu_and_gnss(tmp_path):
    from pfnav.config import ImuConfig
    from pfnav.io.imu_logs import detect_imu_format, read_xsens, read_xsens_gnss

    rows = [
        _xsens_row(0, 4294967000, 18, 990_000_000, 40.1),
        _xsens_row(1, 4294967000 + 100 - 2**32, 19, 0, 40.1),  # the tick counter wraps
        "2\tbad\n",
        _xsens_row(3, 4294967000 + 200 - 2**32, 19, 10_000_000, 40.1000001),
    ]
    f = tmp_path / "mt.txt"
    f.write_text(XSENS + "".join(rows))
    assert detect_imu_format(f) == "xsens"
    s, _ = read_xsens(f, ImuConfig())
    assert len(s) == 3 and s.skipped["malformed_line"] == 1
    np.testing.assert_allclose(np.diff(s.t), [0.01, 0.01], atol=1e-6)
    np.testing.assert_allclose(s.f_m_s2[0], [0.1, 0.2, 9.8])
    g = read_xsens_gnss(f)
    assert len(g) == 2  # the repeated position is one fix
    np.testing.assert_allclose(g.vel_enu_mps[0], [1.0, 2.0, 0.0])
    # without the UTC columns the 10 kHz SampleTimeFine times the samples, unwrapped
    lines = (XSENS + "".join(rows)).splitlines()
    keep = [0, 1, 9, 10, 11, 12, 13, 14]
    stripped = (
        "\n".join(
            ln
            if ln.startswith("//")
            else "\t".join(ln.split("\t")[j] for j in keep if j < len(ln.split("\t")))
            for ln in lines
        )
        + "\n"
    )
    f2 = tmp_path / "mt2.txt"
    f2.write_text(stripped)
    s2, _ = read_xsens(f2, ImuConfig())
    np.testing.assert_allclose(np.diff(s2.t), [0.01, 0.01], atol=1e-9)


def test_generic_imu_csv_with_mapped_names_and_units(tmp_path):
    from pfnav.config import ImuConfig
    from pfnav.io.imu_logs import read_generic_csv

    f = tmp_path / "imu.csv"
    f.write_text("time_ms,ax,ay,az,wx,wy,wz\n0,1,0,0,0,0,1\n10,1,0,0,0,0,1\n")
    cfg = ImuConfig(
        csv_columns=["time_ms", "ax", "ay", "az", "wx", "wy", "wz"],
        csv_time_unit_s=0.001,
        csv_time_origin_gpst_s=1.4e9,
    )
    s, _ = read_generic_csv(f, cfg)
    np.testing.assert_allclose(s.t - 1.4e9, [0.0, 0.01], atol=1e-6)
    np.testing.assert_allclose(s.f_m_s2[:, 0], [1.0, 1.0])
    wrong = ["time_ms", "a2", "ay", "az", "wx", "wy", "wz"]
    with pytest.raises(InputError, match="line 1: missing column 'a2'"):
        read_generic_csv(f, ImuConfig(csv_columns=wrong))
