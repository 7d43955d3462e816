"""The u-blox receiver's own IMU (ESF-RAW, ESF-MEAS) from UBX logs the test writes: values and
units against the encoded signal, the sensor time tags against the GPST the test laid them
on, broken frames counted, one-line errors."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from pyubx2 import GET, SET, UBXMessage

from pfnav.config import ImuConfig
from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.imu_logs import detect_imu_format, read_imu_log
from pfnav.io.tables import InputError
from pfnav.io.ubx import read_ubx_imu, read_ubx_imu_timed

UTC0 = np.datetime64("2025-07-08T19:34:18", "ns")
T0 = float(datetime_to_gpst(np.array([UTC0]), "UTC")[0])  # GPST of the first NAV-PVT epoch
TAG0 = 2**32 - 7000  # the 32-bit sensor time tag wraps 7 s into the log
OFF_S = 0.3137  # GPST of TAG0 − T0
PPM = 25.0  # a sensor tick is 1 ms · (1 + 25e-6) of GPST
# the signal, in the ESF units: gyro x, y, z deg/s · 2^12, accelerometer y, z m/s² · 2^10;
# the accelerometer x carries the sample number (j · 2^-10 m/s²) to tell samples apart
GYRO_DPS = (1.5, -2.25, 10.0)
ACC_YZ = (-0.25, -9.81)


def gpst_of_tag(tag) -> np.ndarray:
    """The GPST (s) the test puts each (unwrapped) sensor tag on."""
    return T0 + OFF_S + (np.asarray(tag, float) - TAG0) * 1e-3 * (1 + PPM * 1e-6)


def nav_pvt(k: int) -> bytes:
    """The NAV-PVT of GPST epoch T0 + k s (UTC 19:34:18 + k s, valid)."""
    return UBXMessage(
        "NAV",
        "NAV-PVT",
        GET,
        iTOW=round(((T0 + k) % 604800) * 1000),
        year=2025,
        month=7,
        day=8,
        hour=19,
        min=34,
        second=18 + k,
        validDate=1,
        validTime=1,
        fullyResolved=1,
        nano=0,
        fixType=3,
        gnssFixOk=1,
        numSV=20,
        lat=40.1,
        lon=-105.1,
        height=1600000,
        hAcc=500,
        vAcc=800,
    ).serialize()


def items(j: int, gyro_z_dps: float = GYRO_DPS[2], skip: int | None = None):
    """(data type, signed field) of sample j: gyro x 14, y 13, z 5, temperature 12, acc 16-18."""
    gx, gy, _ = (round(v * 2**12) for v in GYRO_DPS)
    out = [
        (14, gx),
        (13, gy),
        (5, round(gyro_z_dps * 2**12)),
        (12, 2500),
        (16, j),
        (17, round(ACC_YZ[0] * 2**10)),
        (18, round(ACC_YZ[1] * 2**10)),
    ]
    return [it for it in out if it[0] != skip]


def esf_raw(blocks) -> bytes:
    """An ESF-RAW frame; pyubx2 builds variable groups from a payload only, packed here."""
    payload = b"\0" * 4
    for tag, its in blocks:
        for dtype, v in its:
            payload += struct.pack("<II", (v & 0xFFFFFF) | (dtype << 24), tag & 0xFFFFFFFF)
    return UBXMessage(b"\x10", b"\x03", GET, payload=payload).serialize()


def esf_meas(tag: int, its) -> bytes:
    fields = {}
    for i, (dtype, v) in enumerate(its, 1):
        fields[f"dataField_{i:02d}"] = v & 0xFFFFFF
        fields[f"dataType_{i:02d}"] = dtype
    return UBXMessage(
        "ESF", "ESF-MEAS", SET, timeTag=tag & 0xFFFFFFFF, numMeas=len(its), id=0, **fields
    ).serialize()


def build_log(
    rate_hz=100.0,
    seconds=20,
    per_msg=10,
    lat_pvt_s=0.03,
    lat_esf_s=0.03,
    raw=True,
    meas=False,
    incomplete_at=None,
):
    """A stream in the order the receiver writes it: NAV-PVT of T0 + k at T0 + k + its
    latency, each ESF message at its newest sample + its latency. Returns (bytes, the unwrapped
    tag of every sample j, the frames in order)."""
    n = int(seconds * rate_hz)
    gpst = T0 + 0.2 + np.arange(n) / rate_hz  # the IMU samples at its own rate, on GPST
    tags = np.round(TAG0 + (gpst - T0 - OFF_S) / (1e-3 * (1 + PPM * 1e-6))).astype(np.int64)
    events = [(T0 + k + lat_pvt_s, nav_pvt(k)) for k in range(seconds + 1)]
    if raw:
        for m in range(0, n - per_msg + 1, per_msg):
            blocks = [
                (int(tags[j]), items(j, skip=14 if j == incomplete_at else None))
                for j in range(m, m + per_msg)
            ]
            events.append((gpst_of_tag(tags[m + per_msg - 1]) + lat_esf_s, esf_raw(blocks)))
    if meas:  # ESF-MEAS: one message per sample, gyro z 20 deg/s to tell it from ESF-RAW
        for j in range(n):
            its = items(j, gyro_z_dps=20.0)
            events.append((gpst_of_tag(tags[j]) + lat_esf_s + 1e-4, esf_meas(int(tags[j]), its)))
    events.sort(key=lambda e: e[0])
    frames = [b for _, b in events]
    return b"".join(frames), tags, frames


def sample_numbers(s) -> np.ndarray:
    return np.round(s.f_m_s2[:, 0] * 2**10).astype(int)


def test_esf_raw_values_units_and_a_wrapping_tag(tmp_path):
    data, tags, _ = build_log()
    f = tmp_path / "f9r.ubx"
    f.write_bytes(data)
    s, info = read_ubx_imu_timed(f)
    assert info["imu_messages"] == "ESF-RAW" and s.frame == "sensor"
    assert len(s) == s.rows_read == 2000 and s.skipped == {}
    np.testing.assert_array_equal(sample_numbers(s), np.arange(2000))  # across the wrap
    # 10 deg/s = 0.17453 rad/s; the values are exact in 2^-12 deg/s
    np.testing.assert_allclose(s.w_rad_s, np.tile(np.deg2rad(GYRO_DPS), (2000, 1)), rtol=1e-12)
    np.testing.assert_allclose(s.f_m_s2[:, 1], -0.25, rtol=1e-12)
    np.testing.assert_allclose(s.f_m_s2[:, 2], -9.81, atol=2**-11)  # one LSB: 1/1024 m/s²
    assert s.f_m_s2[0, 2] == -10045 / 1024
    # The newest samples of the messages sit at T_k + 0.09 s + 0.1 s·i: the order allows
    # GPST shifts of −0.09 … +0.01 s, the reader takes the middle, 40 ms early; 0.5 ms more
    # from the tag rounding and the 25 ppm the nominal 1 ms tick leaves out over 20 s.
    err = s.t - gpst_of_tag(tags)
    np.testing.assert_allclose(err, -0.040, atol=1e-3)
    assert info["order_bound_s"] == pytest.approx(0.050, abs=1e-3)
    assert abs(err).max() <= info["order_bound_s"] + 1e-3
    assert np.all(np.diff(s.t) > 0)


def test_esf_raw_time_base_drifting_phase_and_latency(tmp_path):
    # a 104 Hz IMU drifts across the 1 Hz epochs: the order pins the time base to ~1 ms
    f = tmp_path / "f9r.ubx"
    data, tags, _ = build_log(rate_hz=104.0)
    f.write_bytes(data)
    s, info = read_ubx_imu_timed(f)
    err = s.t - gpst_of_tag(tags[sample_numbers(s)])
    assert info["order_bound_s"] < 0.015
    assert abs(err).max() <= info["order_bound_s"] + 1e-3  # measured: −7.5 ms, bound 9.5 ms
    assert abs(info["clock_rate_error_ppm"]) < 1e3
    # NAV-PVT written 40 ms later than the ESF: the stream cannot show it, the samples come
    # out 40 ms early, and [imu] time_offset_s puts them back
    data, tags, _ = build_log(rate_hz=104.0, lat_pvt_s=0.05, lat_esf_s=0.01)
    f.write_bytes(data)
    s, info = read_ubx_imu_timed(f, ImuConfig(time_offset_s=0.04))
    err = s.t - gpst_of_tag(tags[sample_numbers(s)])
    assert abs(err).max() <= info["order_bound_s"] + 1e-3


def test_broken_frame_and_incomplete_sample_are_counted(tmp_path):
    data, tags, frames = build_log(incomplete_at=55)
    i = len(frames) // 2
    cut = frames[i][: len(frames[i]) // 2]  # a frame cut short, then line noise
    junk = cut + b"\x00garbage\xb5\x62\x10"
    f = tmp_path / "f9r.ubx"
    f.write_bytes(b"".join(frames[:i]) + junk + b"".join(frames[i:]))
    s = read_ubx_imu(f)
    assert s.skipped["incomplete_sample"] == 1 and "message" in s.first_skipped["incomplete_sample"]
    assert s.skipped["unparsed_frame"] >= 1
    j = sample_numbers(s)
    assert 55 not in j and j[-1] == 1999  # reading went on to the end
    assert len(s) >= 2000 - 1 - 10  # the cut frame swallows the next message (10 samples)
    err = s.t - gpst_of_tag(tags[j])
    np.testing.assert_allclose(err, -0.040, atol=1e-3)


def test_esf_meas_when_no_esf_raw_and_raw_preferred(tmp_path):
    f = tmp_path / "meas.ubx"
    data, tags, _ = build_log(raw=False, meas=True, seconds=6)
    f.write_bytes(data)
    s, info = read_ubx_imu_timed(f)
    assert info["imu_messages"] == "ESF-MEAS" and len(s) == 600
    np.testing.assert_allclose(s.w_rad_s[:, 2], np.deg2rad(20.0), rtol=1e-12)
    np.testing.assert_allclose(s.w_rad_s[:, 0], np.deg2rad(1.5), rtol=1e-12)
    np.testing.assert_allclose(s.f_m_s2[:, 2], -9.81, atol=2**-11)
    err = s.t - gpst_of_tag(tags[sample_numbers(s)])
    assert info["order_bound_s"] <= 0.005 + 1e-3  # messages 10 ms apart
    assert abs(err).max() <= info["order_bound_s"] + 1e-3
    data, _, _ = build_log(raw=True, meas=True, seconds=6)
    f.write_bytes(data)
    s, info = read_ubx_imu_timed(f)
    assert info["imu_messages"] == "ESF-RAW" and info["esf_meas_ignored"] == 600
    np.testing.assert_allclose(s.w_rad_s[:, 2], np.deg2rad(10.0), rtol=1e-12)


def test_detected_and_read_through_read_imu_log(tmp_path):
    f = tmp_path / "f9r.ubx"
    f.write_bytes(build_log(seconds=5)[0])
    assert detect_imu_format(f) == "ubx-esf"
    base = read_ubx_imu(f)
    s, info = read_imu_log(f, ImuConfig(format="ubx-esf", time_offset_s=0.25))
    np.testing.assert_allclose(s.t - base.t, 0.25, atol=1e-9)
    assert info["time_offset_s"] == 0.25
    s, _ = read_imu_log(f, ImuConfig())  # auto
    assert len(s) == len(base)


def test_one_line_errors_name_the_file(tmp_path):
    empty = tmp_path / "empty.ubx"
    empty.write_bytes(b"")
    pvt_only = tmp_path / "pvt.ubx"
    pvt_only.write_bytes(b"".join(nav_pvt(k) for k in range(3)))
    no_pvt = tmp_path / "nopvt.ubx"
    no_pvt.write_bytes(esf_raw([(1000, items(0))]) + esf_raw([(1010, items(1))]))
    short = tmp_path / "short.ubx"  # one NAV-PVT interval: too few to fix a rate
    short.write_bytes(nav_pvt(0) + esf_raw([(1000, items(0))]) + nav_pvt(1))
    cases = [
        (empty, "no ESF-RAW or ESF-MEAS"),
        (pvt_only, "no ESF-RAW or ESF-MEAS"),
        (no_pvt, "no NAV-PVT epochs"),
        (short, "fewer than three NAV-PVT"),
        (tmp_path / "missing.ubx", "no such file"),
    ]
    for path, what in cases:
        with pytest.raises(InputError, match=what) as e:
            read_ubx_imu(path)
        assert str(path) in str(e.value) and "\n" not in str(e.value)


# --- the receiver's IMU out of a stream (pfnav live) --------------------------------------
def _streamed(data: bytes, window_s: float, seed: int, offset_s: float = 0.0):
    """The samples a live UBX stream of ``data`` gives (:class:`pfnav.live.streams.UbxParser`
    with an :class:`pfnav.io.ubx.EsfStream`), fed in pieces of random length, then ended."""
    from pfnav.io.ubx import EsfStream
    from pfnav.live.streams import UbxParser

    esf = EsfStream("stream", window_s, offset_s)
    parser = UbxParser("stream", esf)
    rng = np.random.default_rng(seed)
    cuts = np.sort(rng.choice(len(data), 300, replace=False))
    items = []
    for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
        items += parser.items(data[a:b])
    items += parser.flush()
    kinds = [k for k, _ in items]
    # the time base is said once, before its first sample; the fixes come as they arrive
    assert kinds.count("imu-time") == 1 and kinds.index("imu-time") < kinds.index("imu")
    info = next(p for k, p in items if k == "imu-time")
    imu = [p for k, p in items if k == "imu"]
    t, f, w = (np.concatenate([x[i] for x in imu]) for i in range(3))
    return t, f, w, info, esf.skipped, sum(k == "fixes" for k in kinds)


@pytest.mark.parametrize(
    ("kw", "window_s"),
    [({}, 8.0), ({"rate_hz": 104.0}, 5.0), ({"raw": True, "meas": True, "seconds": 8}, 3.0),
     ({"raw": False, "meas": True, "seconds": 6}, 2.0), ({}, 60.0)],
)  # fmt: skip
def test_a_streamed_esf_imu_is_the_file_readers_with_the_same_window(tmp_path, kw, window_s):
    """Fed in random pieces, the stream's samples equal the file reader's given the same
    window (the time base fitted from the first seconds of NAV-PVT epochs and frozen), bit
    for bit: across the tag's 32-bit wrap, at 104 Hz, with ESF-MEAS beside ESF-RAW, ESF-MEAS
    alone, and a window longer than the log (the stream's end fits it). The early fit is
    still inside the order's bound of the GPST the test laid the samples on."""
    data, tags, _ = build_log(**kw)
    f = tmp_path / "f9r.ubx"
    f.write_bytes(data)
    s, info = read_ubx_imu_timed(f, ImuConfig(time_offset_s=0.01), window_s=window_s)
    t, acc, gyr, sinfo, skipped, n_fix = _streamed(data, window_s, 3, offset_s=0.01)
    np.testing.assert_array_equal(t, s.t)
    np.testing.assert_array_equal(acc, s.f_m_s2)
    np.testing.assert_array_equal(gyr, s.w_rad_s)
    for key in ("sensor_tick_s", "order_bound_s", "nav_pvt_intervals_used", "imu_messages"):
        assert sinfo[key] == info[key], key
    assert n_fix == kw.get("seconds", 20) + 1
    if kw.get("meas") and kw.get("raw", True):
        assert skipped["esf_other_kind"] == 100 * kw["seconds"]  # the MEAS beside the RAW
    err = s.t - 0.01 - gpst_of_tag(tags[sample_numbers(s)])
    assert abs(err).max() <= info["order_bound_s"] + 1e-3
    whole, whole_info = read_ubx_imu_timed(f, ImuConfig(time_offset_s=0.01))
    if window_s >= kw.get("seconds", 20):  # the whole log: the plain reader's
        np.testing.assert_array_equal(whole.t, s.t)
    else:  # fewer epochs bound it: the early fit is the less sure one
        assert info["order_bound_s"] >= whole_info["order_bound_s"] - 1e-12


def test_a_streamed_incomplete_sample_is_counted_as_the_file_counts_it(tmp_path):
    data, _, _ = build_log(incomplete_at=555)
    f = tmp_path / "f9r.ubx"
    f.write_bytes(data)
    s, _ = read_ubx_imu_timed(f, window_s=4.0)
    t, *_, skipped, _ = _streamed(data, 4.0, 8)
    np.testing.assert_array_equal(t, s.t)
    assert skipped == {"incomplete_sample": 1} == s.skipped


def test_a_streams_faults_are_one_line_and_auto_tells_ubx_from_csv(tmp_path):
    """What a stream cannot carry on from is one line naming it, never samples dropped in
    silence: ESF messages without any NAV-PVT, the sensor's tags going back (a receiver's
    restart), ESF-RAW beginning only after the window; and ``[imu] format = "auto"`` on a
    UBX stream joined mid-frame and read a byte at a time is read as UBX (a newline inside
    a binary payload is no line of text), a CSV stream as CSV."""
    from pfnav.io.ubx import EsfStream
    from pfnav.live.streams import ImuStreamParser, UbxParser

    data, _, frames = build_log(seconds=6)
    esf_only = b"".join(fr for fr in frames if fr[2:4] == b"\x10\x03")
    p = UbxParser("s", EsfStream("s", 3.0), fixes=False)
    p.items(esf_only)
    with pytest.raises(InputError, match="no NAV-PVT epochs"):
        p.flush()
    p = UbxParser("s", EsfStream("s", 3.0))
    p.items(data)
    with pytest.raises(InputError, match="went back .* restarted"):
        p.items(data)  # the same stream again: its tags 6 s back
    late = tmp_path / "late.ubx"  # NAV-PVT for 6 s, ESF-RAW only from the 4th second
    late.write_bytes(b"".join(fr for k, fr in enumerate(frames) if k > len(frames) // 2
                              or fr[2:4] == b"\x01\x07"))  # fmt: skip
    with pytest.raises(InputError, match="late.ubx: no ESF-RAW or ESF-MEAS IMU messages in"):
        read_ubx_imu_timed(late, window_s=2.0)
    cfg = ImuConfig()
    for start in (0, 100, 333, 1001):
        sniff = ImuStreamParser(cfg, "s", 3.0)
        got = []
        for b in data[start:]:
            got += sniff.items(bytes([b]))
        assert isinstance(sniff.parser, UbxParser), start
        assert any(k == "imu" for k, _ in got + sniff.flush())
    sniff = ImuStreamParser(cfg, "s", 3.0)
    sniff.items(b"t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z\n1.0,0,0,-9.8,0,0,0\n")
    assert type(sniff.parser).__name__ == "ImuLineParser"
