"""IMU logs: a headerless CSV of specific force, angular rate and a sample counter, timed by an
RTKLIB time-tag file beside it (``LOG.csv`` + ``LOG.csv.tag``), columns and units from the
``[imu]`` configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pfnav.config import ImuConfig
from pfnav.frames import G0
from pfnav.io.records import ImuSamples, note_skip
from pfnav.io.tables import InputError
from pfnav.io.timetag import counter_time_base, line_end_offsets, read_timetag


def timetag_path(path: Path) -> Path:
    return path.with_name(path.name + ".tag")


def detect_imu_format(path: Path) -> str:
    """``pfnav-csv`` (a header with ``t`` and ``acc_x``) or ``csv-timetag`` (a ``.tag``
    beside the log)."""
    try:
        with open(path, errors="replace") as fh:
            first = fh.readline()
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e}") from e
    if first.split(",")[0].strip() == "t":  # a pfnav CSV header (its columns checked later)
        return "pfnav-csv"
    if timetag_path(path).exists():
        return "csv-timetag"
    raise InputError(
        f"{path}: cannot tell the IMU format (no 't,acc_x' header and no {timetag_path(path).name}"
        " beside it); name it with --imu-format"
    )


def read_csv_timetag(path: str | Path, cfg: ImuConfig) -> tuple[ImuSamples, dict]:
    """Read a headerless IMU CSV timed by its ``.tag`` file.

    Returns the samples (sensor frame, GPST s, SI units) and a description of the time base
    (fit residual, clock rate, lines timed) for the run's summary. A line that cannot be read
    is skipped and counted; its bytes still count for the time tags.
    """
    p = Path(path)
    try:
        lines = p.read_text(errors="replace").splitlines()
    except FileNotFoundError as e:
        raise InputError(f"{p}: no such file") from e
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
            out[i] = [float(tok[c]) for c in cols]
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
    info = {
        "time_tags": str(timetag_path(p)),
        "counter_fit_residual_s": base.residual_std_s,
        "clock_rate_error_ppm": (base.b / cfg.counter_unit_s - 1.0) * 1e6,
        "lines_timed": base.lines_timed,
        "time_offset_s": cfg.time_offset_s,
    }
    return samples, info
