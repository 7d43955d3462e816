"""Every writer round-trips: Parquet, the RTKLIB solution (read back by pfnav's own reader),
GeoJSON and KML layers with the outages marked."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq

from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.rtklib import read_rtklib_pos
from pfnav.io.writers import (
    track_layers,
    write_geojson,
    write_kml,
    write_parquet,
    write_rtklib_pos,
)


def test_parquet_round_trip(tmp_path):
    cols = {"t": np.arange(5.0), "d": np.linspace(0, 1, 5)}
    write_parquet(tmp_path / "a.parquet", cols)
    back = pq.read_table(tmp_path / "a.parquet").to_pydict()
    assert back["t"] == list(cols["t"]) and back["d"] == list(cols["d"])


def test_rtklib_pos_round_trip(tmp_path):
    t0 = datetime_to_gpst(np.array(["2025-07-08T19:34:59.9996"], "datetime64[ns]"))[0]
    t = t0 + np.array([0.0, 0.01, 0.25])
    lat = np.array([40.1, 40.1000001, 40.1000002])
    lon = np.array([-105.1, -105.1000001, -105.1000002])
    h = np.array([1600.0, 1600.01, 1600.02])
    std = np.array([[0.1, 0.2, 0.3]] * 3)
    write_rtklib_pos(tmp_path / "s.pos", t, lat, lon, h, std)
    fx = read_rtklib_pos(tmp_path / "s.pos")
    np.testing.assert_allclose(fx.t, np.round(t * 1000) / 1000, atol=1e-6)
    np.testing.assert_allclose(fx.lat_deg, lat, atol=1e-9)
    np.testing.assert_allclose(fx.h_m, h, atol=1e-4)
    np.testing.assert_allclose(fx.std_enu_m, std, atol=1e-4)
    assert (tmp_path / "s.pos").read_text().splitlines()[3].startswith("2025/07/08 19:35:00.000")


def test_geojson_and_kml_layers(tmp_path):
    t = np.arange(0, 100, 0.1)
    lat, lon = 40 + 1e-5 * t, -105 + 1e-5 * t
    layers = track_layers(lat[::25], lon[::25], t, lat, lon, [(20.0, 30.0), (60.0, 70.0)])
    write_geojson(tmp_path / "t.geojson", layers)
    g = json.loads((tmp_path / "t.geojson").read_text())
    names = [f["properties"]["name"] for f in g["features"]]
    assert names == ["GNSS fixes", "fused track", "outage 1", "outage 2"]
    out1 = g["features"][2]
    assert out1["properties"]["outage"] and out1["geometry"]["type"] == "LineString"
    lons = [c[0] for c in out1["geometry"]["coordinates"]]
    assert min(lons) >= -105 + 1e-5 * 20 - 1e-12 and max(lons) < -105 + 1e-5 * 30
    write_kml(tmp_path / "t.kml", layers)
    root = ET.parse(tmp_path / "t.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    folders = root.findall(".//k:Folder/k:name", ns)
    assert [f.text for f in folders] == names
    assert len(root.findall(".//k:Point", ns)) == 40


def test_a_pos_file_of_no_epochs_is_its_header(tmp_path):
    """An RTKLIB .pos of zero epochs (a run whose every epoch was cut) is the header alone,
    which RTKLIB's and pfnav's readers take as a file without epochs."""
    from pfnav.io.writers import write_rtklib_pos

    p = tmp_path / "empty.pos"
    empty = np.empty(0)
    write_rtklib_pos(p, empty, empty, empty, empty, np.empty((0, 3)))
    lines = p.read_text().splitlines()
    assert len(lines) == 3 and all(ln.startswith("%") for ln in lines)
