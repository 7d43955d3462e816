"""Writers beside ``solution.csv``: Parquet, an RTKLIB solution file (so RTKLIB's plotting
tools open it), and the GNSS fixes and the fused track as GeoJSON and KML layers with the
outages marked."""

from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from pfnav.io.gnsstime import gpst_to_datetime


def prepare_output_dir(out: str | Path, inputs: tuple = ()) -> Path:
    """Make the output folder ``out`` and check that pfnav can write there — before any
    work is done, so that a run never fails at its end. ``inputs`` are the run's input
    files, which an output folder must not be.

    Raises
    ------
    InputError
        One line naming the folder and why it cannot be written."""
    import os
    import tempfile

    from pfnav.io.tables import InputError

    p = Path(out)
    for f in inputs:
        if f is not None and Path(f).exists() and Path(f).resolve() == p.resolve():
            raise InputError(f"{p}: the output folder would overwrite an input file")
    if p.exists() and not p.is_dir():
        raise InputError(f"{p}: exists and is not a folder (--out names the folder to write)")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except (FileExistsError, NotADirectoryError):
        raise InputError(f"{p}: lies under a file, not a folder") from None
    except OSError as e:
        raise InputError(f"{p}: cannot write there ({e.strerror or e})") from None
    if not os.access(p, os.W_OK):
        raise InputError(f"{p}: cannot write there (no permission)")
    return p


def write_parquet(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Equal-length float columns as one Parquet table (no dictionary encoding: measured
    floats rarely repeat, and trying it took six times as long as writing them plainly)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: np.asarray(v) for k, v in columns.items()})
    pq.write_table(table, path, use_dictionary=False)


POS_BLOCK = 8192  # epochs formatted at a time by write_rtklib_pos


class PosWriter:
    """An RTKLIB ``.pos`` file written a run of epochs at a time (:func:`write_rtklib_pos`'s
    columns and text): the header when opened, each :meth:`write` appended — a simulated
    drive's fixes and truth as they are made."""

    def __init__(
        self,
        path: str | Path,
        quality: int = 6,
        program: str = "pfnav",
        velocities: bool = False,
        mode: str = "along-track particle filter fused with GNSS",
    ) -> None:
        self.fh = open(path, "w")  # noqa: SIM115 — closed by close() / the context
        self.velocities = velocities
        try:
            self._header(program, mode, velocities)
        except BaseException:
            self.fh.close()
            raise
        self.row = (
            f"%s %14.9f %14.9f %10.4f {quality:3d} {0:3d} %8.4f %8.4f %8.4f "
            f"{0:8.4f} {0:8.4f} {0:8.4f} {0:6.2f} {0:6.1f}"
        )
        if velocities:
            self.row += f" %10.5f %10.5f %10.5f %9.5f %9.5f %9.5f {0:8.5f} {0:8.5f} {0:8.5f}"

    def _header(self, program: str, mode: str, velocities: bool) -> None:
        self.fh.write(
            f"% program   : {program}\n% pos mode  : {mode}\n"
            "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)"
            "   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio"
            + (
                ""
                if not velocities
                else "    vn(m/s)    ve(m/s)    vu(m/s)      sdvn     sdve     sdvu    sdvne"
                "    sdveu    sdvun"
            )
            + "\n"
        )

    def write(
        self,
        t_gpst: np.ndarray,
        lat_deg: np.ndarray,
        lon_deg: np.ndarray,
        h_m: np.ndarray,
        std_enu_m: np.ndarray,
        vel_enu_mps: np.ndarray | None = None,
        vel_std_enu_mps: np.ndarray | None = None,
    ) -> None:
        """Append epochs: GPST [s], latitude and longitude [deg], height [m], σ east, north,
        up [m], and (opened with ``velocities``) velocity east, north, up [m/s] and its σ."""
        # to the millisecond, as RTKLIB writes it
        when = gpst_to_datetime(np.round(np.asarray(t_gpst) * 1000.0) / 1000.0).astype(
            "datetime64[ms]"
        )
        lat_deg, lon_deg, h_m = (np.asarray(x, float) for x in (lat_deg, lon_deg, h_m))
        std_enu_m = np.asarray(std_enu_m, float).reshape(-1, 3)
        cols = [lat_deg, lon_deg, h_m, std_enu_m[:, 1], std_enu_m[:, 0], std_enu_m[:, 2]]
        if self.velocities:
            v = np.asarray(vel_enu_mps, float).reshape(-1, 3)
            sv = (
                np.zeros_like(v)
                if vel_std_enu_mps is None
                else np.asarray(vel_std_enu_mps, float).reshape(-1, 3)
            )
            cols += [v[:, 1], v[:, 0], v[:, 2], sv[:, 1], sv[:, 0], sv[:, 2]]
        # a block of epochs at a time (the text of a block, not of the whole file, in memory)
        for a in range(0, len(when), POS_BLOCK):
            b = a + POS_BLOCK
            # the date and time of the block's epochs at once (numpy's ISO text, RTKLIB's
            # separators)
            stamp = np.char.replace(np.datetime_as_string(when[a:b], unit="ms"), "-", "/")
            stamp = np.char.replace(stamp, "T", " ")
            # one format per line (the columns zipped as Python floats): a tenth of the time
            # of formatting every field apart
            lists = [stamp.tolist()] + [c[a:b].tolist() for c in cols]
            self.fh.write("\n".join(self.row % x for x in zip(*lists, strict=True)) + "\n")

    def close(self) -> None:
        self.fh.close()

    def __enter__(self) -> PosWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_rtklib_pos(
    path: str | Path,
    t_gpst: np.ndarray,
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    h_m: np.ndarray,
    std_enu_m: np.ndarray,
    quality: int = 6,
    program: str = "pfnav",
    vel_enu_mps: np.ndarray | None = None,
    vel_std_enu_mps: np.ndarray | None = None,
    mode: str = "along-track particle filter fused with GNSS",
) -> None:
    """An RTKLIB ``.pos`` file (GPST, lat/lon/height, Q, sdn/sde/sdu, and with ``vel_enu_mps``
    RTKLIB's velocity columns vn/ve/vu and their sigmas); Q defaults to 6, the code RTKLIB's
    tools colour as a solution of their own kind (:class:`PosWriter`, all at once)."""
    with PosWriter(path, quality, program, vel_enu_mps is not None, mode) as w:
        w.write(t_gpst, lat_deg, lon_deg, h_m, std_enu_m, vel_enu_mps, vel_std_enu_mps)


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs where ``mask`` is True."""
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0], strict=True))


def track_layers(
    fix_lat: np.ndarray,
    fix_lon: np.ndarray,
    fused_t: np.ndarray,
    fused_lat: np.ndarray,
    fused_lon: np.ndarray,
    outages: list[tuple[float, float]],
    step: int = 10,
) -> list[dict]:
    """The layers to draw: the GNSS fixes, the fused track (every ``step``-th sample), and the
    fused track inside each outage window (absolute times)."""
    fused = np.stack([fused_lon[::step], fused_lat[::step]], axis=1)
    layers = [
        {"name": "GNSS fixes", "kind": "points", "coords": np.stack([fix_lon, fix_lat], 1)},
        {"name": "fused track", "kind": "line", "coords": fused},
    ]
    for i, (a, b) in enumerate(outages):
        inside = (fused_t >= a) & (fused_t < b)
        for s, e in _segments(inside):
            layers.append(
                {
                    "name": f"outage {i + 1}",
                    "kind": "line",
                    "coords": np.stack([fused_lon[s:e:step], fused_lat[s:e:step]], axis=1),
                    "outage": True,
                }
            )
    return layers


def write_geojson(path: str | Path, layers: list[dict]) -> None:
    """A FeatureCollection: a MultiPoint or LineString feature per layer (lon, lat)."""
    feats = []
    for layer in layers:
        coords = [[round(float(x), 9), round(float(y), 9)] for x, y in layer["coords"]]
        geom = (
            {"type": "MultiPoint", "coordinates": coords}
            if layer["kind"] == "points"
            else {"type": "LineString", "coordinates": coords}
        )
        feats.append(
            {
                "type": "Feature",
                "properties": {"name": layer["name"], "outage": bool(layer.get("outage"))},
                "geometry": geom,
            }
        )
    Path(path).write_text(json.dumps({"type": "FeatureCollection", "features": feats}))


def write_kml(path: str | Path, layers: list[dict]) -> None:
    """A KML document with a folder per layer; outages drawn in red."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>pfnav</name>',
        '<Style id="fused"><LineStyle><color>ffff7f00</color><width>3</width></LineStyle></Style>',
        '<Style id="outage"><LineStyle><color>ff0000ff</color><width>5</width></LineStyle></Style>',
        '<Style id="fix"><IconStyle><scale>0.3</scale></IconStyle></Style>',
    ]
    for layer in layers:
        out.append(f"<Folder><name>{escape(layer['name'])}</name>")
        if layer["kind"] == "points":
            for x, y in layer["coords"]:
                out.append(
                    f"<Placemark><styleUrl>#fix</styleUrl><Point><coordinates>{x:.9f},{y:.9f}"
                    "</coordinates></Point></Placemark>"
                )
        else:
            style = "outage" if layer.get("outage") else "fused"
            coords = " ".join(f"{x:.9f},{y:.9f}" for x, y in layer["coords"])
            out.append(
                f"<Placemark><name>{escape(layer['name'])}</name><styleUrl>#{style}</styleUrl>"
                f"<LineString><coordinates>{coords}</coordinates></LineString></Placemark>"
            )
        out.append("</Folder>")
    out.append("</Document></kml>")
    Path(path).write_text("\n".join(out) + "\n")
