"""The fused solution as NMEA 0183 (#25's output for other programs):
:func:`pfnav.io.nmea.nmea_epoch`'s GGA, RMC and GST read back by pynmea2 and by pfnav's
own NMEA reader to the epoch they were made from."""

from __future__ import annotations

import math

import numpy as np
import pynmea2
import pytest

from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.nmea import KNOT, nmea_epoch, read_nmea

T0 = float(datetime_to_gpst(np.array([np.datetime64("2025-07-07T19:34:30.25", "ns")]))[0])


@pytest.mark.parametrize(
    ("lat", "lon"), [(40.0970035181, -105.1469956123), (-33.8688197, 151.2092955), (0.5, -0.5)]
)
def test_the_sentences_read_back_to_the_epoch(lat, lon):
    vel = np.array([3.0, -4.0, 0.1])
    std = np.array([0.30, 0.20, 0.50])
    gga, rmc, gst = (pynmea2.parse(s, check=True) for s in
                     nmea_epoch(T0, lat, lon, 1599.4603, vel, std, 0.02, satellites=9))  # fmt: skip
    # minutes to 1e-6: 1.7e-8 degree
    assert gga.latitude == pytest.approx(lat, abs=2e-8)
    assert gga.longitude == pytest.approx(lon, abs=2e-8)
    assert float(gga.altitude) + float(gga.geo_sep) == pytest.approx(1599.4603, abs=1e-4)
    assert gga.gps_qual == 1 and int(gga.num_sats) == 9
    # UTC: GPST less the 18 leap seconds of 2025
    assert gga.timestamp.strftime("%H:%M:%S.%f")[:11] == "19:34:12.25"
    assert rmc.datestamp.isoformat() == "2025-07-07" and rmc.status == "A"
    assert float(rmc.spd_over_grnd) * KNOT == pytest.approx(5.0, abs=1e-3)
    assert float(rmc.true_course) == pytest.approx(
        math.degrees(math.atan2(-4.0, 3.0)) % 360, abs=0.01
    )
    assert (float(gst.std_dev_latitude), float(gst.std_dev_longitude),
            float(gst.std_dev_altitude)) == pytest.approx((0.30, 0.20, 0.50), abs=1e-3)  # fmt: skip
    # the 1σ ellipse: the covariance's eigenvalues, the major axis from north
    w, v = np.linalg.eigh(np.array([[0.09, 0.02], [0.02, 0.04]]))
    assert float(gst.std_dev_major) == pytest.approx(math.sqrt(w[1]), abs=1e-3)
    assert float(gst.std_dev_minor) == pytest.approx(math.sqrt(w[0]), abs=1e-3)
    ang = math.degrees(math.atan2(v[1, 1], v[0, 1])) % 180.0
    assert float(gst.orientation) == pytest.approx(ang, abs=0.1)


def test_a_coasting_epoch_says_dead_reckoning():
    out = nmea_epoch(T0, 1.0, 2.0, 3.0, np.zeros(3), np.ones(3), coasting=True)
    gga, rmc, _ = (pynmea2.parse(s, check=True) for s in out)
    assert gga.gps_qual == 6 and rmc.mode_indicator == "E"


def test_pfnavs_own_reader_takes_them_back(tmp_path):
    """A stream of these sentences is an NMEA log pfnav reads: each epoch back to its GPST,
    position, height and σ (RTKLIB's Q 5 for GGA quality 1)."""
    t = T0 + np.arange(5) * 0.25
    lat = 40.0 + np.arange(5) * 1e-5
    lines = []
    for k in range(5):
        lines += nmea_epoch(t[k], lat[k], -105.0, 1600.0 + k, np.array([1.0, 0.0, 0.0]),
                            np.array([0.3, 0.2, 0.5]))  # fmt: skip
    p = tmp_path / "out.nmea"
    p.write_text("\r\n".join(lines) + "\r\n")
    fx = read_nmea(p)
    np.testing.assert_allclose(fx.t, t, atol=0.006)
    np.testing.assert_allclose(fx.lat_deg, lat, atol=2e-8)
    np.testing.assert_allclose(fx.h_m, 1600.0 + np.arange(5), atol=1e-4)
    np.testing.assert_allclose(fx.std_enu_m[:, :3], np.tile([0.2, 0.3, 0.5], (5, 1)), atol=1e-3)
    assert (fx.quality == 5).all()
