"""Readers and writers of pfnav's CSV files (header row, SI units, time ``t`` in seconds).

- ``imu.csv``: ``t, acc_x`` — forward specific force, m/s².
- ``gnss.csv``: ``t, d`` — along-track position, m; an optional ``d_std`` (m) is the fix's own
  standard deviation.
- ``truth.csv``: ``t, d, v, a, b, S``; only ``t`` and ``d`` are required for scoring.

Bad input is an :class:`InputError` naming the file, the line and the problem. A row with a
NaN or infinite value is skipped and counted (reported in ``summary.json``) where going on is
safe; time that goes backwards or repeats is not safe and stops the run.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfnav.io.text import InputError, check_input_file, read_text_lines, strict_float

__all__ = ["InputError", "check_input_file", "Table", "read_table"]


@dataclass
class Table:
    """Columns of a CSV file as float arrays, with what was skipped and why."""

    path: Path
    columns: dict[str, np.ndarray]
    rows_read: int
    skipped: dict[str, int] = field(default_factory=dict)
    line_numbers: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def rows_used(self) -> int:
        return int(next(iter(self.columns.values())).size)


def read_table(
    path: str | Path,
    required: tuple[str, ...],
    optional: tuple[str, ...] = (),
    skip_nonfinite: bool = True,
    allow_empty: bool = False,
    limits: dict[str, float] | None = None,
    headerless: bool = False,
) -> Table:
    """Read a CSV with a header row into float columns (``headerless``: a file with no header,
    whose leading columns are ``required`` in that order; the others are not read).

    Parameters
    ----------
    path : path of the file
    required : column names that must be present
    optional : column names read when present
    skip_nonfinite : bool
        Skip (and count) rows with NaN/inf in a read column; otherwise such a row is an error.
    allow_empty : bool
        Accept a file with a header and no rows.
    limits : dict
        Column → the largest magnitude a value can have and be right: a row beyond it is
        skipped and counted as ``out_of_range`` (finite, but no sensor or track reads it).

    Raises
    ------
    InputError
        Missing file or column, a row of the wrong length, a value that is not a number,
        times that do not increase strictly, or no rows.
    """
    p = Path(path)
    fast = _read_columnar(p, required, optional, headerless)
    if fast is not None:
        cols, lines, n_rows = fast
        names = list(cols)
    else:
        cols, lines, n_rows, names = _read_rows(p, required, optional, allow_empty, headerless)
    return _checked_table(p, cols, lines, n_rows, names, skip_nonfinite, allow_empty, limits)


# bytes the row-by-row reader takes otherwise: NUL (binary), the line breaks of
# str.splitlines that are not \n (\v, \f, \x1c-\x1e, a lone \r), "(" (numpy's "nan(123)")
ODD_BYTES = re.compile(rb"[\x00\x0b\x0c\x1c-\x1e(]|\r(?!\n)")


def _positional_header(first: list[str], required: tuple[str, ...]) -> list[str]:
    """A headerless file's column names: ``required`` for its leading columns, the rest
    unnamed (not read)."""
    return list(required[: len(first)]) + [f"_{j}" for j in range(len(required), len(first))]


def _read_columnar(
    p: Path, required: tuple[str, ...], optional: tuple[str, ...], headerless: bool = False
) -> tuple[dict[str, np.ndarray], np.ndarray, int] | None:
    """The columns of a well-formed file read by pyarrow's CSV engine (in C, on every
    core), or None where the file is anything else — not ASCII, a blank line or a quote in
    the header, a missing column, a row of the wrong length, a value that is not a number —
    for :func:`_read_rows` to read row by row and name the line and the cause. What this
    reads, that reads the same (numbers parsed to the nearest double either way)."""
    import io

    import pyarrow as pa
    import pyarrow.csv as pacsv

    check_input_file(p)
    if not p.is_file():
        return None  # a pipe can be read once: the slow path's
    try:
        data = p.read_bytes()
    except OSError:
        return None
    if not data.isascii() or ODD_BYTES.search(data):
        return None  # a byte-order mark, UTF-16, binary, a stray character: the slow path
    body = data.rstrip(b"\r\n")
    first, sep, rest = body.partition(b"\n")
    if not sep or not rest or b'"' in first:
        return None
    if headerless:  # the first line is a row: every line is
        rest = body
    if b"\n\n" in rest or b"\n\r\n" in rest or rest.startswith((b"\n", b"\r\n")):
        return None  # a blank line: line numbers the slow path counts
    ends = np.flatnonzero(np.frombuffer(body, np.uint8) == 10)
    if np.diff(ends, prepend=-1, append=len(body)).max() > csv.field_size_limit():
        return None  # a line longer than the csv module's field limit: refused there
    header = [h.strip() for h in first.decode().rstrip("\r").split(",")]
    if headerless:
        header = _positional_header(header, required)
    if len(set(header)) != len(header) or any(c not in header for c in required):
        return None
    names = list(required) + [c for c in optional if c in header]
    try:
        table = pacsv.read_csv(
            io.BytesIO(rest + b"\n"),
            read_options=pacsv.ReadOptions(column_names=header),
            convert_options=pacsv.ConvertOptions(
                column_types={c: pa.float64() for c in names},
                include_columns=names,
                null_values=[],
                strings_can_be_null=False,
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    n_rows = table.num_rows
    if rest.count(b"\n") + 1 != n_rows:
        return None  # a line the engine read otherwise (a quoted newline)
    cols = {c: table.column(c).to_numpy().astype(float, copy=False) for c in names}
    first_line = 1 if headerless else 2
    return cols, np.arange(first_line, n_rows + first_line, dtype=np.int64), n_rows


def _read_rows(
    p: Path,
    required: tuple[str, ...],
    optional: tuple[str, ...],
    allow_empty: bool,
    headerless: bool = False,
) -> tuple[dict[str, np.ndarray], np.ndarray, int, list[str]]:
    """The columns read row by row (Python's csv module), every fault named by its line."""
    reader = csv.reader(read_text_lines(p))
    rows = []
    try:
        for r in reader:
            rows.append(r)
    except csv.Error as e:
        # a field over the csv module's limit (128 KiB), a stray quote
        raise InputError(f"{p}, line {reader.line_num}: not CSV: {e}") from None
    if not rows:
        raise InputError(f"{p}: the file is empty (expected a header row: {','.join(required)})")
    if headerless:
        first = next((r for r in rows if r and any(c.strip() for c in r)), rows[0])
        header = _positional_header(first, required)
        if len(header) < len(required):
            raise InputError(
                f"{p}, line 1: {len(header)} fields where a row has at least {len(required)} "
                f"({', '.join(required)})"
            )
        body, first_line = rows, 1
    else:
        header = [h.strip() for h in rows[0]]
        missing = [c for c in required if c not in header]
        if missing:
            raise InputError(
                f"{p}, line 1: missing column {missing[0]!r} (the header has: {', '.join(header)})"
            )
        body, first_line = rows[1:], 2
    # line numbers as an editor shows them; blank lines are passed over
    numbered = [(i + first_line, r) for i, r in enumerate(body) if r and any(c.strip() for c in r)]
    width = len(header)
    what = "the first row" if headerless else "the header"
    for line, r in numbered:
        if len(r) != width:
            raise InputError(f"{p}, line {line}: {len(r)} fields where {what} has {width}")
    if not numbered and not allow_empty:
        raise InputError(f"{p}: no data rows after the header")
    names = [c for c in required] + [c for c in optional if c in header]
    lines = np.array([ln for ln, _ in numbered], dtype=np.int64)
    cols: dict[str, np.ndarray] = {}
    for name in names:
        j = header.index(name)
        raw = [r[j].strip() for _, r in numbered]
        try:
            # numpy reads what float() reads; a log's numbers are ASCII, with no "_"
            if any("_" in v or not v.isascii() for v in raw):
                raise ValueError
            cols[name] = np.array(raw, dtype=float)
        except ValueError:
            for line, val in zip(lines, raw, strict=True):
                try:
                    strict_float(val)
                except ValueError:
                    shown = val if len(val) <= 40 else val[:40] + "…"
                    raise InputError(
                        f"{p}, line {line}: {shown!r} in column {name!r} is not a number"
                    ) from None
            raise
    return cols, lines, len(numbered), names


def _checked_table(
    p: Path,
    cols: dict[str, np.ndarray],
    lines: np.ndarray,
    n_rows: int,
    names: list[str],
    skip_nonfinite: bool,
    allow_empty: bool,
    limits: dict[str, float] | None,
) -> Table:
    """The table of the columns read, rows that are not finite or out of range skipped
    and counted, times that do not increase refused (:func:`read_table`)."""
    skipped: dict[str, int] = {}
    if names and lines.size:
        finite = np.ones(lines.size, dtype=bool)
        for name in names:
            bad = ~np.isfinite(cols[name])
            if bad.any():
                if not skip_nonfinite:
                    line = lines[np.argmax(bad)]
                    raise InputError(f"{p}, line {line}: column {name!r} is not finite")
                finite &= ~bad
        n_bad = int((~finite).sum())
        if n_bad:
            skipped["nonfinite_value"] = n_bad
            cols = {k: v[finite] for k, v in cols.items()}
            lines = lines[finite]
        inside = np.ones(lines.size, dtype=bool)
        for name, lim in (limits or {}).items():
            if name in cols:
                inside &= np.abs(cols[name]) <= lim
        if not inside.all():
            skipped["out_of_range"] = int((~inside).sum())
            cols = {k: v[inside] for k, v in cols.items()}
            lines = lines[inside]
            n_bad += skipped["out_of_range"]
        if "t" in cols and cols["t"].size and (np.abs(cols["t"]) >= 4.0e9).any():
            k = int(np.argmax(np.abs(cols["t"]) >= 4.0e9))
            raise InputError(
                f"{p}, line {lines[k]}: time t = {cols['t'][k]:.6g} s is not a time (GPS "
                "seconds end before 4e9)"
            )
        if "t" in cols and cols["t"].size > 1:
            dt = np.diff(cols["t"])
            if (dt <= 0).any():
                k = int(np.argmax(dt <= 0))
                t_now, t_before = cols["t"][k + 1], cols["t"][k]
                how = (
                    f"repeats the time of line {lines[k]}"
                    if dt[k] == 0
                    else f"goes backwards from {t_before:g} s on line {lines[k]}"
                )
                raise InputError(f"{p}, line {lines[k + 1]}: time t = {t_now:g} s {how}")
        if lines.size == 0 and not allow_empty:
            raise InputError(
                f"{p}: no usable rows (all {n_bad} have a NaN, infinite or out-of-range value)"
            )
    return Table(p, cols, rows_read=n_rows, skipped=skipped, line_numbers=lines)


# the largest magnitudes an along-track log can hold and be right: a specific force of
# 100 g [m/s²] (MEMS accelerometers read ±16 g, crash sensors ±200 g) and an along-track
# distance [m] of 1e8 (2.5 times round the Earth)
MAX_ACC_M_S2 = 1000.0
MAX_DISTANCE_M = 1.0e8


def read_imu(path: str | Path) -> Table:
    """``imu.csv``: ``t`` (s), ``acc_x`` (m/s², forward specific force); a value beyond
    ``MAX_ACC_M_S2`` is skipped and counted (``out_of_range``)."""
    return read_table(path, ("t", "acc_x"), limits={"acc_x": MAX_ACC_M_S2})


def read_gnss(path: str | Path) -> Table:
    """``gnss.csv``: ``t`` (s), ``d`` (m), optional ``d_std`` (m)."""
    tab = read_table(
        path, ("t", "d"), optional=("d_std",), limits={"d": MAX_DISTANCE_M, "d_std": 1.0e4}
    )
    if "d_std" in tab.columns and (tab["d_std"] <= 0).any():
        k = int(np.argmax(tab["d_std"] <= 0))
        raise InputError(f"{path}, line {tab.line_numbers[k]}: d_std must be positive")
    return tab


def read_truth(path: str | Path) -> Table:
    """``truth.csv``: ``t``, ``d`` required; ``v, a, b, S`` read when present."""
    return read_table(
        path,
        ("t", "d"),
        optional=("v", "a", "b", "S"),
        # and a bias beyond 100 g, a scale factor beyond ±1000 %
        limits={"d": MAX_DISTANCE_M, "v": 1.0e4, "a": MAX_ACC_M_S2, "b": MAX_ACC_M_S2, "S": 10.0},
    )


def write_csv(
    path: str | Path, columns: dict[str, np.ndarray], fmt: str | list[str] | None = None
) -> None:
    """Write equal-length columns with a header row. Without ``fmt`` every number is
    written as the shortest decimal that reads back to the same double (pyarrow's CSV
    writer, in C): GPS seconds keep their microseconds and longitudes their 0.1 mm. With a
    printf ``fmt`` (``%.10g``: a simulated sensor's resolution; a list: one a column)
    numpy writes each row."""
    names = list(columns)
    if fmt is not None:
        data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
        np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)
        return
    import pyarrow as pa
    import pyarrow.csv as pacsv

    table = pa.table({n: np.asarray(columns[n], dtype=float) for n in names})
    with open(path, "wb") as fh:
        # the header as the readers expect it, unquoted (the engine quotes names)
        fh.write((",".join(names) + "\n").encode())
        pacsv.write_csv(table, fh, pacsv.WriteOptions(include_header=False))


def write_json(path: str | Path, obj: dict) -> None:
    """Write ``obj`` as indented JSON (NaN becomes null)."""

    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        if isinstance(o, np.generic):
            o = o.item()
        if isinstance(o, float) and not np.isfinite(o):
            return None
        return o

    Path(path).write_text(json.dumps(clean(obj), indent=2) + "\n")
