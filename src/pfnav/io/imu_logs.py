"""IMU logs: a headerless CSV of specific force, angular rate and a sample counter, timed by an
RTKLIB time-tag file beside it (``LOG.csv`` + ``LOG.csv.tag``), columns and units from the
``[imu]`` configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pfnav.config import ImuConfig
from pfnav.io.records import ImuSamples, note_skip
from pfnav.io.tables import InputError
from pfnav.io.text import read_text_lines, refuse_utf16, strict_float
from pfnav.io.timetag import counter_time_base, line_end_offsets, read_timetag
from pfnav.units import G0


def timetag_path(path: Path) -> Path:
    return path.with_name(path.name + ".tag")


def detect_imu_format(path: Path) -> str:
    """``pfnav-csv`` (a header with ``t`` and ``acc_x``), ``ubx-esf`` (UBX sync characters:
    the receiver's own IMU) or ``csv-timetag`` (a ``.tag`` beside the log)."""
    from pfnav.io.ubx import looks_like_ubx

    try:
        with open(path, errors="replace") as fh:
            first = fh.readline()
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e}") from e
    first = first.lstrip("\ufeff")  # a byte-order mark is not part of the header
    if first.startswith("//") or "Acc_X" in first:
        return "xsens"
    head = [h.strip() for h in first.split(",")]
    if head[:1] == ["t"] and "gyro_x" in head:
        return "generic-csv"
    if head[:1] == ["t"]:  # a pfnav along-track CSV header (its columns checked later)
        return "pfnav-csv"
    if looks_like_ubx(path):
        return "ubx-esf"
    if timetag_path(path).exists():
        return "csv-timetag"
    if _numeric_row(first) >= len(GENERIC_COLUMNS) and _first_column_increases(path):
        return "generic-csv"  # no header, no tags, and the first column counts on: a time
    refuse_utf16(path)
    raise InputError(
        f"{path}: cannot tell the IMU format (no 't,acc_x' header and no {timetag_path(path).name}"
        " beside it); name it with --imu-format"
    )


def _numeric_row(line: str) -> int:
    """The number of fields of a CSV line that is all numbers (0: a header, text, empty)."""
    fields = [f.strip() for f in line.strip().split(",")]
    try:
        for f in fields:
            strict_float(f)
    except ValueError:
        return 0
    return len(fields) if fields != [""] else 0


def _first_column_increases(path: Path, rows: int = 20) -> bool:
    """Whether the first column of a headerless CSV's first ``rows`` lines increases strictly,
    as a time does (a counter-timed log without its ``.tag`` starts with a specific force)."""
    values = []
    with open(path, errors="replace") as fh:
        for _, line in zip(range(rows), fh, strict=False):
            try:
                values.append(strict_float(line.split(",")[0].strip().lstrip("\ufeff")))
            except ValueError:
                break
    return len(values) >= 2 and all(b > a for a, b in zip(values, values[1:], strict=False))


def read_csv_timetag(path: str | Path, cfg: ImuConfig) -> tuple[ImuSamples, dict]:
    """Read a headerless IMU CSV timed by its ``.tag`` file.

    Returns the samples (sensor frame, GPST s, SI units) and a description of the time base
    (fit residual, clock rate, lines timed) for the run's summary. A line that cannot be read
    is skipped and counted; its bytes still count for the time tags.
    """
    p = Path(path)
    lines = read_text_lines(p)
    tags = read_timetag(timetag_path(p))
    ends = line_end_offsets(np.array([len(ln) for ln in lines]), cfg.timetag_eol_bytes)
    cols = list(cfg.acc_columns) + list(cfg.gyro_columns) + [cfg.counter_column]
    width = max(cols) + 1
    out = np.full((len(lines), 7), np.nan)
    parsed = np.zeros(len(lines), dtype=bool)
    samples = ImuSamples(np.empty(0), np.empty((0, 3)), source=p)
    for i, ln in enumerate(lines):
        if not ln.strip():
            continue
        samples.rows_read += 1
        tok = ln.split(",")
        if len(tok) < width:
            note_skip(samples, "truncated_line", f"line {i + 1}")
            continue
        try:
            out[i] = [strict_float(tok[c]) for c in cols]
            parsed[i] = True
        except ValueError:
            note_skip(samples, "malformed_line", f"line {i + 1}")
    good = parsed & np.all(np.isfinite(out), axis=1)
    nonfinite = int((parsed & ~good).sum())
    if nonfinite:
        samples.skipped["nonfinite_value"] = nonfinite
    if good.sum() < 2:
        raise InputError(f"{p}: fewer than two readable IMU lines")
    counter = out[good, 6]
    base = counter_time_base(tags, counter, ends[good])
    t = base(counter) + cfg.time_offset_s
    back = np.nonzero(np.diff(t) <= 0)[0]
    if back.size:
        line = int(np.nonzero(good)[0][back[0] + 1]) + 1
        raise InputError(f"{p}, line {line}: the sample counter does not increase")
    f = out[good, 0:3] * (G0 if cfg.acc_unit == "g" else 1.0)
    w = out[good, 3:6] * (np.pi / 180.0 if cfg.gyro_unit == "deg/s" else 1.0)
    samples.t, samples.f_m_s2, samples.w_rad_s = t, f, w
    samples.lines = np.nonzero(good)[0] + 1
    info = {
        "time_tags": str(timetag_path(p)),
        "counter_fit_residual_s": base.residual_std_s,
        "clock_rate_error_ppm": (base.b / cfg.counter_unit_s - 1.0) * 1e6,
        "lines_timed": base.lines_timed,
        "time_offset_s": cfg.time_offset_s,
    }
    return samples, info


GENERIC_COLUMNS = ("t", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")


def read_generic_csv(path: str | Path, cfg: ImuConfig) -> tuple[ImuSamples, dict]:
    """The generic IMU CSV: by default the header ``t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z``
    with ``t`` in GPS seconds since 1980-01-06; other names, a time unit and a time origin come
    from ``[imu] csv_columns``, ``csv_time_unit_s`` and ``csv_time_origin_gpst_s``. A file
    with no header (its first line all numbers) has those seven columns first, in that order,
    and any others after them (not read). Specific force and angular rate are in the
    ``[imu]`` units, on the sensor axes that ``[imu] axes`` maps (``+x,+y,+z`` when they are
    already FRD)."""
    from pfnav.io.tables import read_table

    names = list(cfg.csv_columns)
    headerless = False
    if Path(path).is_file():  # a pipe is read once: it is taken to have its header
        try:
            with open(path, errors="replace") as fh:
                headerless = _numeric_row(fh.readline().lstrip("\ufeff")) > 0
        except OSError as e:
            raise InputError(f"{path}: cannot read: {e}") from e
    tab = read_table(path, tuple(names), headerless=headerless)
    f = np.stack([tab[c] for c in names[1:4]], axis=1)
    w = np.stack([tab[c] for c in names[4:7]], axis=1)
    f = f * (G0 if cfg.acc_unit == "g" else 1.0)
    w = w * (np.pi / 180.0 if cfg.gyro_unit == "deg/s" else 1.0)
    t = cfg.csv_time_origin_gpst_s + tab[names[0]] * cfg.csv_time_unit_s + cfg.time_offset_s
    s = ImuSamples(t, f, w, source=Path(path), lines=tab.line_numbers)
    s.rows_read, s.skipped = tab.rows_read, dict(tab.skipped)
    return s, {"time_offset_s": cfg.time_offset_s}


def _xsens_table(path: Path) -> tuple[list[str], np.ndarray, int, dict, dict]:
    """Header and rows of an MT Manager ASCII export (``//`` comments, tab-separated)."""
    lines = read_text_lines(path)
    body = [(i, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("//")]
    if not body:
        raise InputError(f"{path}: no header line after the '//' comments")
    hline, header = body[0][0], [h.strip() for h in body[0][1].split("\t")]
    rows, skipped, first = [], {}, {}
    for i, ln in body[1:]:
        tok = ln.split("\t")
        if len(tok) < len(header):
            tok = tok + [""] * (len(header) - len(tok))  # empty trailing fields: NaN
        try:
            rows.append([strict_float(v) if v.strip() else np.nan for v in tok[: len(header)]])
        except ValueError:
            skipped["malformed_line"] = skipped.get("malformed_line", 0) + 1
            first.setdefault("malformed_line", f"line {i + 1}")
    del hline
    return header, np.array(rows).reshape(-1, len(header)), len(body) - 1, skipped, first


def _xsens_time(path: Path, header: list[str], a: np.ndarray) -> np.ndarray:
    """GPST from the UTC_* columns when present, else SampleTimeFine (10 kHz, unwrapped)."""
    from pfnav.io.gnsstime import datetime_to_gpst

    col = {h: j for j, h in enumerate(header)}
    utc = ("UTC_Year", "UTC_Month", "UTC_Day", "UTC_Hour", "UTC_Minute", "UTC_Second")
    if all(c in col for c in utc):
        ok = np.all(np.isfinite(a[:, [col[c] for c in utc]]), axis=1)
        t = np.full(a.shape[0], np.nan)
        stamps = [
            np.datetime64(
                f"{int(r[col['UTC_Year']]):04d}-{int(r[col['UTC_Month']]):02d}-"
                f"{int(r[col['UTC_Day']]):02d}T{int(r[col['UTC_Hour']]):02d}:"
                f"{int(r[col['UTC_Minute']]):02d}:{int(r[col['UTC_Second']]):02d}",
                "ns",
            )
            + np.timedelta64(int(r[col["UTC_Nano"]]) if "UTC_Nano" in col else 0, "ns")
            for r in a[ok]
        ]
        if stamps:
            t[ok] = datetime_to_gpst(np.array(stamps), "UTC")
        return t
    if "SampleTimeFine" in col:
        ticks = a[:, col["SampleTimeFine"]]
        return np.unwrap(ticks, period=2.0**32) / 10_000.0
    raise InputError(f"{path}: no UTC_* or SampleTimeFine columns to time the samples")


def read_xsens(path: str | Path, cfg: ImuConfig) -> tuple[ImuSamples, dict]:
    """IMU samples of an Xsens MT Manager ASCII export (Acc_X/Y/Z, Gyr_X/Y/Z)."""
    p = Path(path)
    header, a, n_rows, skipped, first = _xsens_table(p)
    need = ("Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z")
    missing = [c for c in need if c not in header]
    if missing:
        raise InputError(f"{p}: missing column {missing[0]!r} in the Xsens export")
    t = _xsens_time(p, header, a)
    f = a[:, [header.index(c) for c in need[:3]]] * (G0 if cfg.acc_unit == "g" else 1.0)
    w = a[:, [header.index(c) for c in need[3:]]]
    w = w * (np.pi / 180.0 if cfg.gyro_unit == "deg/s" else 1.0)
    good = np.isfinite(t) & np.all(np.isfinite(f), axis=1) & np.all(np.isfinite(w), axis=1)
    if (~good).any():
        skipped["nonfinite_value"] = int((~good).sum())
    s = ImuSamples(t[good] + cfg.time_offset_s, f[good], w[good], source=p)
    s.rows_read, s.skipped, s.first_skipped = n_rows, skipped, first
    if s.t.size < 2 or np.any(np.diff(s.t) <= 0):
        raise InputError(f"{p}: the Xsens sample times do not increase")
    return s, {"time_offset_s": cfg.time_offset_s}


def read_xsens_gnss(path: str | Path):
    """The GNSS part of an Xsens export (Latitude, Longitude, Altitude; Vel_E/N/U when
    present) as :class:`~pfnav.io.records.GnssFixes`, one per row that carries a position."""
    from pfnav.io.records import GnssFixes

    p = Path(path)
    header, a, n_rows, skipped, first = _xsens_table(p)
    for c in ("Latitude", "Longitude", "Altitude"):
        if c not in header:
            raise InputError(f"{p}: missing column {c!r} in the Xsens export")
    t = _xsens_time(p, header, a)
    lat, lon, h = (a[:, header.index(c)] for c in ("Latitude", "Longitude", "Altitude"))
    ok = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    vel = None
    if all(c in header for c in ("Vel_E", "Vel_N", "Vel_U")):
        vel = a[:, [header.index(c) for c in ("Vel_E", "Vel_N", "Vel_U")]]
        ok &= np.all(np.isfinite(vel), axis=1)
        vel = vel[ok]
    fx = GnssFixes(
        t[ok], lat[ok], lon[ok], h[ok], np.full(int(ok.sum()), 5), source=p, vel_enu_mps=vel
    )
    fx.rows_read, fx.skipped, fx.first_skipped = n_rows, skipped, first
    # an export repeats the last fix on every IMU row: one fix per distinct position
    keep = np.concatenate(
        [[True], np.any(np.diff(np.stack([lat[ok], lon[ok]], 1), axis=0) != 0, axis=1)]
    )
    return fx.select(keep)


def read_imu_log(
    path: str | Path, cfg: ImuConfig, window_s: float | None = None
) -> tuple[ImuSamples, dict]:
    """An IMU log of the format ``cfg.format`` names (``auto`` detects it); ``window_s``: a
    causal run's, whose time base (a UBX log's ESF tags) is decided from the log's first
    seconds as a stream's must be (:func:`pfnav.io.ubx.read_ubx_imu_timed`)."""
    p = Path(path)
    fmt = cfg.format if cfg.format != "auto" else detect_imu_format(p)
    if fmt == "csv-timetag":
        return read_csv_timetag(p, cfg)
    if fmt == "generic-csv":
        return read_generic_csv(p, cfg)
    if fmt == "xsens":
        return read_xsens(p, cfg)
    if fmt == "ubx-esf":
        from pfnav.io.ubx import read_ubx_imu_timed

        return read_ubx_imu_timed(p, cfg, window_s)
    raise InputError(f"{p}: IMU format {fmt!r} is read by 'pfnav run' on along-track CSVs only")
