"""Raw GNSS measurements and broadcast ephemerides read from walk0827's u-blox log, against
RTKLIB's own decode of the same log (Debian's ``convbin``): an independent reader of the
same bytes (RTKLIB's ublox.c against pyubx2 and cssrlib's navigation-message decoders)."""

from __future__ import annotations

import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from cli_inprocess import memo_by_file, pfnav_inprocess
from conftest import ci_run, require_data, require_tool

try:
    import cssrlib  # noqa: F401
except ImportError:  # make installs it; only a hand-made environment lacks it
    if ci_run():
        raise
    pytest.skip("raw GNSS needs cssrlib (make installs it)", allow_module_level=True)

from pfnav.gnss.ephemeris import (  # noqa: E402
    crc24q,
    decode_ubx_navigation,
    inav_frame,
    read_rinex_nav,
)
from pfnav.gnss.observations import read_rawx, read_rinex_obs  # noqa: E402
from pfnav.io.tables import InputError  # noqa: E402


@pytest.fixture(scope="module")
def walk_ubx():
    return require_data("walk0827/gnss_1730.ubx")


@pytest.fixture(scope="module", autouse=True)
def _raw_log_read_once():
    """The runs below (in this process) read the walk's u-blox log through the read stage's
    ``read_raw_gnss`` (its RAWX and SFRBX decoded, the single-point solution: 3-4 s) once
    for the module, not at every run: each run gets a copy of the same reading. What that
    reading is, is tested here against RTKLIB's decode of the same log (``read_ubx_raw``,
    ``single_point``, the RINEX files' reading: not memoised)."""
    import pfnav.pipeline.read as read_stage

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(read_stage, "read_raw_gnss", memo_by_file(read_stage.read_raw_gnss))
        yield


def _walk_raw(walk_ubx):
    """``read_raw_gnss(walk_ubx, "ubx-raw")`` as the runs' read stage has it: read once for
    the module (:func:`_raw_log_read_once`), a copy of its own each call."""
    import pfnav.pipeline.read as read_stage

    return read_stage.read_raw_gnss(walk_ubx, "ubx-raw")


@pytest.fixture(scope="module")
def rtklib_rinex(walk_ubx, tmp_path_factory):
    """RTKLIB's RINEX 3 observation and navigation files of the walk's log."""
    convbin = require_tool("convbin", "the raw GNSS reference")
    out = tmp_path_factory.mktemp("rinex")
    obs, nav = out / "walk.obs", out / "walk.nav"
    subprocess.run(
        [convbin, "-r", "ubx", "-od", "-os", "-o", str(obs), "-n", str(nav), str(walk_ubx)],
        check=True, capture_output=True,
    )  # fmt: skip
    return obs, nav


@pytest.fixture(scope="module")
def raw_and_nav(walk_ubx):
    from pfnav.gnss import read_ubx_raw

    return read_ubx_raw(walk_ubx)


@pytest.fixture(scope="module")
def rawx(raw_and_nav):
    return raw_and_nav[0]


@pytest.fixture(scope="module")
def ephemerides(raw_and_nav):
    return raw_and_nav[1]


def test_the_raw_measurements_are_rtklibs(rawx, rtklib_rinex):
    """Every RXM-RAWX epoch (536, 4 Hz) and, on the signals RTKLIB writes (GPS L1 C/A and
    L2 CL, Galileo E1 C, SBAS L1), every pseudorange and Doppler within RINEX's last
    decimal (1 mm, 1 mHz); what RINEX has and RAWX not is a code it did not observe."""
    rnx = read_rinex_obs(rtklib_rinex[0])
    assert rawx.t_epoch.size == 536 and np.array_equal(rawx.t_epoch, rnx.t_epoch)
    assert rawx.skipped == {}
    ours = {
        (e, s, p, g): (pr, d)
        for e, s, p, g, pr, d in zip(
            rawx.epoch, rawx.system, rawx.prn, rawx.signal, rawx.pseudorange_m,
            rawx.doppler_hz, strict=True,
        )
    }  # fmt: skip
    dp, dd, unmatched = [], [], []
    for e, s, p, g, pr, d in zip(
        rnx.epoch, rnx.system, rnx.prn, rnx.signal, rnx.pseudorange_m, rnx.doppler_hz,
        strict=True,
    ):  # fmt: skip
        if (e, s, p, g) in ours:
            dp.append(pr - ours[(e, s, p, g)][0])
            dd.append(d - ours[(e, s, p, g)][1])
        else:
            unmatched.append(pr)
    assert len(dp) > 8000
    assert np.abs(dp).max() <= 1e-3 and np.abs(dd).max() <= 1e-3
    assert not np.any(unmatched)  # all 0: not observed
    # the receiver's own signals beyond RTKLIB's: L5, E5a, E6, BeiDou
    assert {("G", "5Q"), ("E", "5Q"), ("E", "6B"), ("C", "1P")} <= set(
        zip(rawx.system.tolist(), rawx.signal.tolist(), strict=True)
    )


def test_the_broadcast_ephemerides_of_the_log(ephemerides, rtklib_rinex, rawx):
    """The navigation messages give what #24 measured (4 GPS LNAV, 7 GPS CNAV with the
    Klobuchar terms, 7 Galileo I/NAV), no frame failing its CRC; the LNAV ephemerides place
    the satellites and their clocks where RTKLIB's decode of the same subframes does (to
    1 mm and 1 ps over the whole log; they agree to 0.2 mm)."""
    from cssrlib.ephemeris import eph2clk, eph2pos
    from cssrlib.gnss import gpst2time, sat2id

    assert ephemerides.counts == {"gps_lnav": 4, "gps_cnav": 7, "gal_inav": 7}
    assert ephemerides.rejected == {"cnav_crc": 0, "inav_crc": 0}
    assert ephemerides.ion is not None and ephemerides.ion.shape == (2, 4)
    assert len(ephemerides.satellites()) == 14
    ref = read_rinex_nav(rtklib_rinex[1])
    by_key = {(sat2id(e.sat), e.iode): e for e in ref.nav.eph}
    lnav = [e for e in ephemerides.nav.eph if e.mode == 0 and sat2id(e.sat)[0] == "G"]
    assert len(lnav) >= 4
    compared = 0
    for e in lnav:
        r = by_key.get((sat2id(e.sat), e.iode))
        if r is None:
            continue
        for t_s in rawx.t_epoch[::50]:
            t = gpst2time(int(t_s // 604800), t_s % 604800)
            assert np.linalg.norm(eph2pos(t, e)[0] - eph2pos(t, r)[0]) < 1e-3
            assert abs(eph2clk(t, e) - eph2clk(t, r)) < 1e-12
        compared += 1
    assert compared == 4


def test_a_frame_that_fails_its_check_is_not_decoded(walk_ubx):
    """CRC-24Q has its published check value; a Galileo I/NAV frame of the walk's log
    passes its check, and fails it with any one of its data bits flipped."""
    from pyubx2 import UBXReader

    assert crc24q(b"123456789", 72) == 0xCDE703
    with open(walk_ubx, "rb") as fh:
        for _, msg in UBXReader(fh, protfilter=2, quitonerror=0):
            if msg is not None and msg.identity == "RXM-SFRBX" and msg.gnssId == 2:
                if msg.sigId == 1 and msg.numWords == 8:
                    words = [getattr(msg, f"dwrd_{i + 1:02d}") for i in range(8)]
                    break
    assert inav_frame(words)[1]
    for word, bit in ((0, 29), (2, 3), (4, 30), (6, 20)):  # even and odd parts, data and CRC
        flipped = list(words)
        flipped[word] ^= 1 << bit
        assert not inav_frame(flipped)[1], (word, bit)


def test_a_log_without_raw_measurements_or_ephemerides_is_one_line(tmp_path, walk_ubx):
    empty = tmp_path / "empty.ubx"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="no RXM-RAWX"):
        read_rawx(empty)
    # the walk's RAWX frames alone: observations, but nothing to place the satellites
    data = walk_ubx.read_bytes()
    only_rawx = bytearray()
    i = 0
    while (i := data.find(b"\xb5\x62\x02\x15", i)) >= 0:
        n = struct.unpack_from("<H", data, i + 4)[0]
        only_rawx += data[i : i + 8 + n]
        i += 8 + n
    path = tmp_path / "rawx_only.ubx"
    path.write_bytes(bytes(only_rawx))
    assert read_rawx(path).t_epoch.size == 536
    with pytest.raises(InputError, match="no broadcast ephemeris.*--nav"):
        decode_ubx_navigation(path)


RTKLIB_DEFAULT_ION = np.array(
    [[0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06],
     [0.1167e06, -0.2294e06, -0.1311e06, 0.1049e07]]
)  # fmt: skip  # RTKLIB's ion_default: what its pntpos takes when a file gives none


@pytest.mark.parametrize("iono", ["off", "brdc"])
def test_the_single_point_solution_is_rnx2rtkps(rtklib_rinex, tmp_path, iono):
    """RTKLIB's single-point solution (``rnx2rtkp``, GPS, 10° mask, Saastamoinen, with
    and without its Klobuchar terms) of RTKLIB's own RINEX files: on the four GPS
    satellites with an LNAV ephemeris every epoch is exactly determined, so the orbits,
    clocks, T_GD, Sagnac, troposphere and ionosphere must all agree: within 1 mm at every
    one of its 528 epochs (0.2 mm measured)."""
    from pfnav.gnss.spp import single_point

    rnx2rtkp = require_tool("rnx2rtkp", "the single-point reference")
    obs_path, nav_path = rtklib_rinex
    conf = tmp_path / "spp.conf"
    conf.write_text(
        "pos1-posmode=single\npos1-elmask=10\npos1-tropopt=saas\npos1-navsys=1\n"
        f"pos1-ionoopt={iono}\nout-timeform=tow\nout-solformat=xyz\n"
    )
    out = tmp_path / "spp.pos"
    subprocess.run(
        [rnx2rtkp, "-k", str(conf), "-o", str(out), str(obs_path), str(nav_path)],
        check=True, capture_output=True,
    )  # fmt: skip
    ref = np.loadtxt(out, comments="%")
    obs, eph = read_rinex_obs(obs_path), read_rinex_nav(nav_path)
    if iono == "brdc":
        eph.ion = RTKLIB_DEFAULT_ION
    sol = single_point(obs, eph, signals={"G": "1C"}, iono=iono == "brdc")
    assert ref.shape[0] == 528 == int(np.isfinite(sol.pos_ecef[:, 0]).sum())
    t_ref = ref[:, 0] * 604800.0 + ref[:, 1]  # rnx2rtkp writes the epoch to 1 ms
    i = np.abs(sol.t_gpst[None, :] - t_ref[:, None]).argmin(axis=1)
    assert np.abs(sol.t_gpst[i] - t_ref).max() < 5e-3
    assert np.abs(sol.pos_ecef[i] - ref[:, 2:5]).max() < 1e-3


def test_the_walks_single_point_solution(rawx, ephemerides, walk_ubx):
    """GPS + Galileo from the receiver's own log (RXM-RAWX, the ephemerides of its SFRBX),
    against the RTK track after its constant offset (the base station's coordinates:
    6.5 m east, 4.9 m north here, as the data's README says): horizontal RMS 0.89 m
    measured (bar 1.05 m, #24's own single-point figure), its σ right (normalised RMS
    0.88-1.05), 9-14 satellites, PDOP 1.7; the multipath satellites the issue names are
    the worst (G08 1.88 m RMS where used, G32 0.23 m; E14, flagged unhealthy, never)."""
    import pymap3d

    from pfnav.gnss.spp import single_point
    from pfnav.io.fixes import read_fixes

    sol = single_point(rawx, ephemerides)
    ok = np.isfinite(sol.pos_ecef[:, 0])
    assert ok.all() and sol.n_used.min() >= 9 and np.median(sol.pdop) < 2.0
    fx = read_fixes(require_data("walk0827/gnss_1730_sf.pos"), "auto")
    geoid = -21.39  # the track's heights are NAV-PVT's above mean sea level (data README)
    ref = (fx.lat_deg[0], fx.lon_deg[0], fx.h_m[0] + geoid)
    truth = np.column_stack(pymap3d.geodetic2enu(fx.lat_deg, fx.lon_deg, fx.h_m + geoid, *ref))
    got = np.column_stack(pymap3d.ecef2enu(*sol.pos_ecef.T, *ref))
    err = got - np.column_stack([np.interp(sol.t_gpst, fx.t, truth[:, k]) for k in range(3)])
    offset = np.median(err, axis=0)
    assert 5.0 < offset[0] < 8.0 and 3.5 < offset[1] < 6.5, offset
    h = np.hypot(*(err - offset)[:, :2].T)
    assert np.sqrt(np.mean(h**2)) < 1.05
    sat = rawx.satellite
    rms = {s: np.sqrt(np.mean(sol.residual_m[sol.used & (sat == s)] ** 2)) for s in ("G08", "G32")}
    assert rms["G08"] > 4.0 * rms["G32"]  # 1.88 against 0.23 m
    # the Doppler velocity against the RTK track's (central differences of its positions):
    # unbiased. cssrlib's analytic satellite velocity (differentiating the harmonic
    # corrections with u for 2φ) had biased it by 8.5 cm/s north, 3.7 cm/s east; by central
    # differences of the orbit: 0.1 and 2.1 cm/s (an RMS of 0.12 m/s per epoch and axis)
    v_truth = np.column_stack([np.gradient(truth[:, k], fx.t) for k in range(2)])
    v_got = np.column_stack(pymap3d.ecef2enuv(*sol.vel_ecef.T, *ref[:2]))[:, :2]
    dv = v_got - np.column_stack([np.interp(sol.t_gpst, fx.t, v_truth[:, k]) for k in range(2)])
    assert np.all(np.abs(dv.mean(axis=0)) < 0.035), dv.mean(axis=0)


def _walk_raw_run(walk_ubx, out, *extra: str) -> dict:
    """``pfnav run --gnss-format ubx-raw --truth-offset estimate`` on the walk (3-D EKF)
    with ``extra`` options: its summary."""
    import json

    pos = require_data("walk0827/gnss_1730_sf.pos")
    imu = require_data("walk0827/imu_1730.csv")
    cfg = Path(__file__).resolve().parents[1] / "examples" / "walk0827.toml"
    r = pfnav_inprocess(
        "run", "--config", cfg, "--imu", imu, "--gnss", walk_ubx, "--gnss-format", "ubx-raw",
        "--truth", pos, "--truth-offset", "estimate", "--model", "strapdown", "--no-figures",
        "--quiet", "--out", out, *extra,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def loose_on_raw(walk_ubx, tmp_path_factory):
    """The walk loosely coupled to its single-point fixes (no windows): the summary."""
    return _walk_raw_run(walk_ubx, tmp_path_factory.mktemp("raw"))


@pytest.fixture(scope="module")
def tight_on_raw(walk_ubx, tmp_path_factory):
    """The walk tightly coupled (``--coupling tight``, no windows): the summary."""
    return _walk_raw_run(walk_ubx, tmp_path_factory.mktemp("tight"), "--coupling", "tight")


def test_a_run_on_single_point_fixes_of_the_raw_measurements(loose_on_raw):
    """The 3-D EKF loosely coupled to single-point fixes made from the log's own raw
    measurements and ephemerides runs through the same pipeline, scored against the RTK
    track moved by its offset from those fixes: the base station's coordinates, 4.9 m
    north, 6.5 m east (the data's README: 4-6 and 5-7 m); down 23.6 m, the track's heights
    being above mean sea level (geoid −21.4 m) and the single-point heights' own error."""
    s = loose_on_raw
    # every epoch has a fix; the IMU log starts 1.2 s after the receiver's
    assert s["samples"]["gnss"]["read"] == 536, s["samples"]["gnss"]
    assert s["samples"]["gnss"]["skipped"] == {"before_first_imu_sample": 5}
    north, east, down = s["truth_offset"]["ned_m"]
    assert 3.5 < north < 6.5 and 5.0 < east < 8.0 and 20.0 < down < 26.0, s["truth_offset"]
    assert s["rmse_gnss_only_m"] < 1.0  # 0.78 m: the fixes alone, after the offset


def test_the_loose_fusion_of_single_point_fixes_beats_them(loose_on_raw):
    """Loosely coupled to the walk's single-point fixes, the 3-D EKF is 0.58 m at its fixes
    where they alone are 0.78 m. (Before the satellites' velocities were taken by central
    differences it was 1.63 m: the Doppler velocities' 8.5 cm/s bias, integrated.)"""
    s = loose_on_raw
    assert s["rmse_position_at_fixes_m"] <= 0.9 * s["rmse_gnss_only_m"]


@pytest.mark.xfail(strict=True, reason="known defect, #24: coverage 1.000")
def test_the_loose_fusion_of_single_point_fixes_covers_honestly(loose_on_raw):
    """Its 95 % region covers everything (1.000): the slow Gauss–Markov error it carries
    for the fixes (0.56 m over 30 s, from their reported σ less their white jitter) is more
    than these fixes wander once the filter has averaged them (0.58 m RMS all told)."""
    cov = loose_on_raw["coverage_95_position"]
    assert 0.9 <= cov <= 0.99, cov


def test_the_truths_offset_is_the_median_of_the_fixes_less_the_truth():
    """:func:`pfnav.pipeline.score.shifted_truth` on a truth that is the fixes moved by a
    known 3 m north, −2 m east, 1 m down, with one outlier and a window: the offset comes
    back within a millimetre, the window's fixes left out."""
    from pfnav.io.records import GnssFixes
    from pfnav.nav.earth import radii_array
    from pfnav.pipeline.score import shifted_truth
    from pfnav.pipeline.types import Fixes3D

    n = 200
    t = np.arange(n) * 0.25
    lat = np.radians(40.0) + 1e-7 * np.arange(n)
    lon = np.radians(-105.0) + 2e-7 * np.arange(n)
    h = 1600.0 + 0.01 * np.arange(n)
    fed = Fixes3D(t, np.column_stack([lat, lon, h]), np.full((n, 3), np.nan),
                  np.ones((n, 3)), np.full((n, 3), np.nan))  # fmt: skip
    rn, re = radii_array(lat)
    truth_lat = lat - 3.0 / rn
    truth_lon = lon + 2.0 / (re * np.cos(lat))
    truth_h = h + 1.0
    truth_lat[50] += 1e-4  # one wild truth epoch: the median does not follow it
    truth = GnssFixes(t + 1000.0, np.degrees(truth_lat), np.degrees(truth_lon), truth_h,
                      np.ones(n, int))  # fmt: skip
    keep = np.ones(n, bool)
    keep[100:140] = False
    moved, info = shifted_truth(truth, fed, keep, 1000.0)
    assert np.allclose(info["ned_m"], [3.0, -2.0, 1.0], atol=1e-3)
    assert info["fixes"] == n - 40
    assert np.allclose(moved.h_m, h, atol=1e-3)
    keep_rows = np.arange(n) != 50
    assert np.allclose(np.radians(moved.lat_deg)[keep_rows], lat[keep_rows], atol=1e-3 / rn[0])
    assert np.allclose(np.radians(moved.lon_deg), lon, atol=1e-3 / (re[0] * np.cos(lat[0])))


def test_range_rows_match_finite_differences():
    """The pseudorange and range-rate rows of :func:`pfnav.models.strapdown.range_rows`
    against the prediction itself: each error state moved by a small step (the nominal
    corrected by it, :func:`apply_correction`) changes the predicted range and rate by the
    row times the step — position, velocity, attitude (through the lever arm), the gyro
    bias (ω × l), the IMU time offset (through the lag), the clock's bias, the second
    system's offset and the drift."""
    from pfnav.models.strapdown import (
        AUX_CLK,
        N_AUX,
        StrapdownModel,
        antenna_ecef,
        apply_correction,
        gnss_rows,
        range_rows,
    )
    from pfnav.nav.mechanization import q_from_euler

    model = StrapdownModel(time_offset=True, lever_arm_frd_m=(0.4, -0.2, -1.1), clock_systems=2)
    theta = model.theta()
    n = model.n_states
    assert n == 15 + 1 + 3
    q0 = q_from_euler(0.1, -0.05, 2.0)
    vel0 = np.array([8.0, -3.0, 0.2])
    llh0 = np.array([np.radians(40.0), np.radians(-105.2), 1600.0])
    w_b = np.array([0.02, -0.01, 0.3])
    aux0 = np.zeros(N_AUX)
    aux0[3] = 0.03  # the IMU time offset [s]
    aux0[AUX_CLK : AUX_CLK + 3] = (-4.6e5, 12.0, -70.0)  # bias, Galileo's offset, drift
    sat = np.array([15.6e6, -12.1e6, 17.3e6])
    sat_v = np.array([1200.0, 2500.0, -800.0])
    lag, dv_back, acc = 0.12, np.array([0.05, -0.02, 0.0]), np.array([0.4, -0.2, 0.0])

    def predict(q, vel, llh, bg, aux):
        wc = w_b - bg
        h_a, dz_a = gnss_rows(q, vel, llh, wc, llh, np.zeros(3), lag, n, theta, aux,
                              dv_back, acc)  # fmt: skip
        pos, v, r_ne = antenna_ecef(llh, dz_a)
        return range_rows(h_a, pos, v, r_ne, sat, sat_v, 2.2e7, -300.0, 1, lag, n, theta, aux)

    h0, dz0 = predict(q0.copy(), vel0.copy(), llh0.copy(), np.zeros(3), aux0.copy())
    steps = np.array([1e-2] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-6] * 3
                     + [1e-4] + [1e-2, 1e-2, 1e-3])  # fmt: skip
    for j in range(n):
        if 9 <= j < 12:
            continue  # the accelerometer bias enters neither
        x = np.zeros(n)
        x[j] = steps[j]
        q, vel, llh, bg, aux = q0.copy(), vel0.copy(), llh0.copy(), np.zeros(3), aux0.copy()
        # truth = estimate − error: the nominal corrected by +x is the state x below it
        apply_correction(x, q, vel, llh, np.zeros(3), bg, np.zeros(3), np.zeros(3), aux, theta)
        _, dz1 = predict(q, vel, llh, bg, aux)
        numeric = (dz0 - dz1) / steps[j]
        assert np.allclose(h0[:, j], numeric, rtol=2e-3, atol=2e-3), (j, h0[:, j], numeric)


def test_keep_highest_keeps_an_epochs_k_highest_satellites():
    """Inside a window, the K rows of highest elevation of each epoch; all rows elsewhere;
    K = 0 none."""
    from pfnav.gnss.observations import RawObservations
    from pfnav.gnss.ranges import keep_highest

    ep = np.repeat(np.arange(4), 3)
    m = ep.size
    obs = RawObservations(
        np.arange(4.0), ep, np.full(m, "G"), np.tile([1, 2, 3], 4), np.full(m, "1C"),
        np.full(m, 2e7), np.zeros(m), np.full(m, 40.0), np.full(m, np.nan),
        np.full(m, np.nan), np.full(m, np.nan), np.ones(m, bool),
    )  # fmt: skip
    el = np.tile([0.3, 0.9, 0.6], 4)
    keep = keep_highest(obs, el, np.arange(4.0), [(1.0, 2.0, 2), (3.0, 4.0, 0)])
    assert keep.tolist() == [True] * 3 + [False, True, True] + [True] * 3 + [False] * 3


def test_a_partial_outage_names_its_satellites():
    from pfnav.evaluate.outages import Outage, apply_outages

    assert Outage.parse("25:15:3") == Outage(25.0, 15.0, 3)
    assert Outage.parse("25:15") == Outage(25.0, 15.0, 0)
    with pytest.raises(InputError, match="START:LENGTH:K"):
        Outage.parse("25:15:x")
    t = np.arange(100.0)
    # a partial window removes no fix (its satellites say what is left); a full one does
    keep = apply_outages(t, [Outage(10.0, 5.0, 3), Outage(50.0, 5.0)])
    assert keep.sum() == 95 and not keep[50:55].any()


def test_the_tight_coupling_runs_the_walk_on_its_satellites(tight_on_raw):
    """``--coupling tight`` on the walk: every epoch's satellites are updates (the fixes
    only start the filter), the receiver clock is a state (GPS's bias, Galileo's offset,
    the drift read from the log), the pseudoranges' variance is scaled for their 2.9 s
    correlation, and the Dopplers' NIS is about what their σ says."""
    s = tight_on_raw
    assert s["coupling"] == "tight"
    clock = s["alignment"]["receiver_clock"]
    assert clock["systems"] == ["G", "E"]
    assert -100.0 < clock["drift_at_start_mps"] < -40.0, clock  # SPP's: −61 → −81 m/s
    assert s["counts"]["gnss_used"] > 450  # of 536 epochs, after the start
    c = s["consistency"]
    assert c["pseudorange"]["updates"] > 5000 and c["doppler"]["updates"] > 5000
    assert 0.5 < c["doppler"]["nis_per_dof"] < 2.0, c["doppler"]
    # a sanity bound, not the bar (below): the fixes alone are 0.78 m
    assert s["rmse_position_at_fixes_m"] < 2.0


def test_the_tight_coupling_beats_the_single_point_solution(tight_on_raw, loose_on_raw):
    """#24's bar: tightly coupled, the walk's horizontal RMSE at most 0.8 m, below the
    single-point solution's (0.78 m after the offset) and below the loose fusion of those
    fixes (0.58 m). Measured 0.39 m."""
    s = tight_on_raw
    assert s["rmse_position_at_fixes_m"] <= min(0.8, s["rmse_gnss_only_m"])
    assert s["rmse_position_at_fixes_m"] < loose_on_raw["rmse_position_at_fixes_m"]


@pytest.mark.xfail(strict=True, reason="known defect, #24: coverage 0.85")
def test_the_tight_couplings_region_covers(tight_on_raw):
    """Its 95 % region covers 0.85: the position's σ settles at 0.2 m per axis while the
    error wanders 0.3-0.5 m over tens of seconds (the standing end: 0.53 m east, σ 0.15) —
    the part of the satellites' errors common to all of them (the ionosphere Klobuchar
    leaves, the troposphere's wet part), which their residuals cannot show and the 2.9 s
    correlation scaling does not cover. Carrying the fixes' slow error as in the loose
    filter (0.56 m, 30 s) over-covers instead (1.000, and 0.45 m)."""
    cov = tight_on_raw["coverage_95_position"]
    assert 0.9 <= cov <= 0.99, cov


def test_three_satellites_halve_a_windows_drift(walk_ubx, tmp_path):
    """#24's partial outages (``--outage START:LENGTH:K``): the walk's two 15 s windows with
    only the three highest satellites kept end at most half as far off as with none, the
    tight filter coasting on their pseudoranges and Dopplers (measured 1.04/0.66 m against
    2.58/1.87 m; K = 2: 1.16/1.12 m; ``benchmarks/partial_outages.py``). The loose filter,
    which has no fix from fewer than five satellites (two systems' clocks), coasts as in a
    full outage."""
    drift = {}
    for k in (0, 3):
        windows = [a for w in ("25:15", "55:15") for a in ("--outage", f"{w}:{k}")]
        s = _walk_raw_run(walk_ubx, tmp_path / f"k{k}", "--coupling", "tight", *windows)
        drift[k] = [o["drift_m"] for o in s["outages"]]
    for full, three in zip(drift[0], drift[3], strict=True):
        assert three <= 0.5 * full, drift


def test_a_rinex_log_placed_by_a_u_blox_logs_navigation_messages(rtklib_rinex, walk_ubx):
    """``--nav`` takes a u-blox log too (its RXM-SFRBX decoded): RTKLIB's RINEX observations
    of the walk, placed by the walk's own navigation messages (Galileo included, which
    RTKLIB's navigation file lacks), solve as the u-blox log itself does, to the millimetre
    the two readings of the measurements differ by."""
    from pfnav.gnss.spp import read_raw_gnss

    obs_path, _ = rtklib_rinex
    a = read_raw_gnss(obs_path, "rinex-obs", nav=str(walk_ubx))
    b = _walk_raw(walk_ubx)
    assert set(a.sol.systems) == {"E", "G"}
    common, ia, ib = np.intersect1d(
        np.round(a.sol.t_gpst, 3), np.round(b.sol.t_gpst, 3), return_indices=True
    )
    ok = np.isfinite(a.sol.pos_ecef[ia, 0]) & np.isfinite(b.sol.pos_ecef[ib, 0])
    assert common.size > 500 and ok.sum() > 500
    d = np.linalg.norm(a.sol.pos_ecef[ia][ok] - b.sol.pos_ecef[ib][ok], axis=1)
    # measured: median 0.5 mm, at most 1.8 mm
    assert np.median(d) < 0.002 and d.max() < 0.01, np.percentile(d, [50, 99])


def test_an_outage_at_the_start_of_a_raw_log_counts_from_its_first_fix(walk_ubx, tmp_path):
    """Raw measurements: the fixes inside a window are gone before the run counts the
    windows again, so the origin is the read stage's first fix (of all satellites). A
    window at 0 s is the 10 s from that fix (−1.22 s on the run clock, the IMU starting
    later) — not a second window counted from the first fix left after it, which had made
    it 20 s and held the filter's start to 18.8 s (without a window: 11.5 s, at the walk's
    first steps)."""
    s = _walk_raw_run(walk_ubx, tmp_path / "w", "--outage", "0:10")
    ((a, b),) = s["outage_windows_s"]
    assert b - a == pytest.approx(10.0) and a < 0.0, (a, b)
    assert s["alignment"]["start_s"] < 15.0, s["alignment"]["start_s"]


def test_the_reference_positions_error_hardly_moves_the_corrected_ranges(rawx, ephemerides):
    """The ionosphere, troposphere and elevation of :mod:`pfnav.gnss.ranges` are evaluated
    at the single-point solution, not the filter's estimate: moved 1 km north-east and
    30 m up, every corrected pseudorange moves by under 5 cm (its σ: 0.5-3 m)."""
    from dataclasses import replace

    from pfnav.gnss.ranges import range_measurements
    from pfnav.gnss.spp import l1_selection, satellite_states, single_point

    _, sel = l1_selection(rawx)
    st = satellite_states(rawx, ephemerides, sel)
    sol = single_point(rawx, ephemerides, states=st)
    a = range_measurements(rawx, ephemerides, sol, st)
    up = sol.pos_ecef / np.linalg.norm(sol.pos_ecef, axis=1, keepdims=True)
    east = np.cross([0.0, 0.0, 1.0], up)
    east /= np.linalg.norm(east, axis=1, keepdims=True)
    north = np.cross(up, east)
    moved = replace(sol, pos_ecef=sol.pos_ecef + 707.0 * (north + east) + 30.0 * up)
    b = range_measurements(rawx, ephemerides, moved, st)
    assert len(a) == len(b) > 5000
    d = np.abs(a.pr_m - b.pr_m)
    assert d.max() < 0.05, np.percentile(d, [50, 99, 100])


def test_the_tight_bank_runs_the_walk(walk_ubx, tmp_path, tight_on_raw):
    """The bank (``--filter rbpf``, its default 100 navigators) tightly coupled on the walk:
    within a few centimetres of the EKF (measured 0.39 m for seeds 1 and 2 against 0.39; a
    bank of 20 spreads over 0.39-0.49 m), and its multipath beliefs hold none of the walk's
    satellites in multipath for long — their slow multipath is in the pseudoranges' variance
    already (the correlation scaling)."""
    s = _walk_raw_run(walk_ubx, tmp_path / "bank", "--coupling", "tight", "--filter", "rbpf")
    assert s["particles"] == 100 and s["coupling"] == "tight"
    assert abs(s["rmse_position_at_fixes_m"] - tight_on_raw["rmse_position_at_fixes_m"]) < 0.05
    assert all(v["seconds_over_half"] < 5.0 for v in s["multipath"].values()), s["multipath"]


def test_bad_raw_inputs_are_one_line(walk_ubx, tmp_path):
    """--coupling tight without raw measurements, --outage K on fixes, and a raw log with
    too few satellites for any fix: each one line and a non-zero exit."""
    pos = require_data("walk0827/gnss_1730_sf.pos")
    imu = require_data("walk0827/imu_1730.csv")
    cfg = Path(__file__).resolve().parents[1] / "examples" / "walk0827.toml"
    data = walk_ubx.read_bytes()
    # the walk's log with each epoch's RAWX cut to its first three L1 measurements: three
    # satellites an epoch, never enough for a fix (two systems: five unknowns)
    cut = bytearray()
    i = 0
    while (j := data.find(b"\xb5\x62", i)) >= 0 and j + 6 <= len(data):
        n = struct.unpack_from("<H", data, j + 4)[0]
        frame = data[j : j + 8 + n]
        if data[j + 2 : j + 4] == b"\x02\x15" and n >= 16:
            num = frame[6 + 11]
            blocks = [frame[6 + 16 + 32 * k : 6 + 16 + 32 * (k + 1)] for k in range(num)]
            # GPS L1 C/A (gnssId 0, sigId 0) and Galileo E1 (2, 0 or 1): the first three
            l1 = [b for b in blocks if (b[20], b[22]) in ((0, 0), (2, 0), (2, 1))][:3]
            body = bytearray(frame[6 : 6 + 16]) + b"".join(l1)
            body[11] = len(l1)
            head = b"\xb5\x62\x02\x15" + struct.pack("<H", len(body))
            ck_a = ck_b = 0
            for b in head[2:] + bytes(body):
                ck_a = (ck_a + b) & 0xFF
                ck_b = (ck_b + ck_a) & 0xFF
            frame = head + bytes(body) + bytes([ck_a, ck_b])
        cut += frame
        i = j + 8 + n
    few = tmp_path / "three_satellites.ubx"
    few.write_bytes(bytes(cut))
    cases = [
        (["--gnss", str(pos), "--coupling", "tight"], "coupling tight takes each satellite"),
        (["--gnss", str(pos), "--outage", "25:15:3"], "keeping K satellites needs raw"),
        (["--gnss", str(few), "--gnss-format", "ubx-raw"], "satellites enough"),
    ]
    for extra, msg in cases:
        r = pfnav_inprocess(
            "run", "--config", cfg, "--imu", imu, "--model", "strapdown", "--no-figures",
            "--quiet", "--out", tmp_path / "o", *extra,
        )  # fmt: skip
        assert r.returncode != 0 and msg in r.stderr, (extra, r.stderr[-500:])
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) <= 3, r.stderr


def _stepped(raw, at_epoch: int, steps_ms: int):
    """The walk's raw log with its receiver clock stepped by ``steps_ms`` milliseconds from
    epoch ``at_epoch`` on: every pseudorange of those epochs moved by c·Δt, the Dopplers
    and the satellites' states (a receiver's time tags step with its pseudoranges: the
    transmission time t_rx − ρ/c is not moved) as they were."""
    from dataclasses import replace

    from pfnav.gnss.ranges import MS_M
    from pfnav.gnss.spp import single_point

    moved = raw.obs.epoch >= at_epoch
    obs = replace(raw.obs, pseudorange_m=raw.obs.pseudorange_m + moved * steps_ms * MS_M)
    return replace(raw, obs=obs, sol=single_point(obs, raw.eph, states=raw.states))


def test_a_receiver_clock_step_is_taken_out_of_the_pseudoranges(walk_ubx):
    """A receiver that steps its clock by whole milliseconds (u-blox's ``clkReset``) steps
    every pseudorange of the epoch by 300 km: the ranges the filter takes are those of the
    log without the steps, to a millimetre, the clock it starts from too, and the steps are
    reported."""
    from pfnav.gnss.ranges import MS_M, range_measurements

    raw = _walk_raw(walk_ubx)
    a = range_measurements(raw.obs, raw.eph, raw.sol, raw.states)
    assert a.info["clock_jumps"] == []
    st = _stepped(_stepped(raw, 200, 1), 400, -2)
    b = range_measurements(st.obs, st.eph, st.sol, st.states)
    assert [j["milliseconds"] for j in b.info["clock_jumps"]] == [1, -2]
    assert [round(j["step_m"] / MS_M) for j in b.info["clock_jumps"]] == [1, -2]
    assert len(a) == len(b) and np.abs(a.pr_m - b.pr_m).max() < 1e-3
    ok = np.isfinite(a.clock_m)
    assert np.abs(a.clock_m[ok] - b.clock_m[ok]).max() < 1e-3


def test_the_tight_filter_runs_through_a_receiver_clock_step(
    walk_ubx, tmp_path, monkeypatch, tight_on_raw
):
    """The tightly coupled EKF on the walk whose receiver clock steps by a millisecond at
    its 300th epoch ends where it ends on the log as recorded (every pseudorange 300 km off
    after the step would otherwise be gated as multipath), and says so."""
    import json

    import pfnav.pipeline.read as read_stage

    original = read_stage.read_raw_gnss  # the module's reading (_raw_log_read_once)
    monkeypatch.setattr(
        read_stage, "read_raw_gnss", lambda *a, **k: _stepped(original(*a, **k), 300, 1)
    )
    pos = require_data("walk0827/gnss_1730_sf.pos")
    imu = require_data("walk0827/imu_1730.csv")
    cfg = Path(__file__).resolve().parents[1] / "examples" / "walk0827.toml"
    out = tmp_path / "stepped"
    r = pfnav_inprocess(
        "run", "--config", cfg, "--imu", imu, "--gnss", walk_ubx, "--gnss-format", "ubx-raw",
        "--truth", pos, "--truth-offset", "estimate", "--model", "strapdown", "--no-figures",
        "--quiet", "--out", out, "--coupling", "tight",
    )  # fmt: skip
    assert r.returncode == 0, r.output[-2000:]
    s = json.loads((out / "summary.json").read_text())
    jumps = s["alignment"]["receiver_clock"]["jumps"]
    assert [j["milliseconds"] for j in jumps] == [1]
    assert abs(s["rmse_position_at_fixes_m"] - tight_on_raw["rmse_position_at_fixes_m"]) < 0.005
    assert (
        s["counts"]["satellites_downweighted"]
        <= tight_on_raw["counts"]["satellites_downweighted"] + 2
    )


def test_clock_steps_are_whole_milliseconds_that_last():
    """:func:`pfnav.gnss.ranges.clock_jumps` on a clock drifting at −80 m/s (walk0827's
    single-point drift) sampled at 4 Hz with gaps: a 30 s gap with the drift unknown is no
    step (−2.4 km of drift), a single epoch 1 ms off and back is none, a step inside a gap
    is placed at the first epoch after it, and −2 ms is found as such."""
    from pfnav.gnss.ranges import MS_M, clock_jumps

    t = np.arange(0.0, 200.0, 0.25)
    clock = 1000.0 - 80.0 * t
    clock[(t >= 40.0) & (t < 70.0)] = np.nan  # a full outage: no measurement
    clock[t == 20.0] += MS_M  # one epoch off
    step = t >= 60.0  # inside the gap
    later = t >= 150.0
    stepped = clock + step * MS_M - 2.0 * later * MS_M
    for drift in (np.full(t.size, -80.0), np.full(t.size, np.nan)):
        cum, found = clock_jumps(stepped, drift, t)
        assert [j["milliseconds"] for j in found] == [1, -2], found
        assert found[0]["t_gpst"] == 70.0 and found[1]["t_gpst"] == 150.0
        np.testing.assert_allclose(cum, np.where(t >= 70.0, MS_M, 0.0) - 2.0 * later * MS_M)
    # no step: the drift alone, unknown, over the gap
    cum, found = clock_jumps(clock, np.full(t.size, np.nan), t)
    assert found == [] and not cum.any()
