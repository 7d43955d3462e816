"""A fleet's manifest: the logs ``pfnav batch`` runs, one a row.

CSV with the header ``name,imu,gnss,truth,config,outage`` (any order; ``truth``,
``config`` and ``outage`` may be empty; ``outage`` is ``START:LENGTH[:K]``, several
separated by spaces), or TOML with one ``[[log]]`` table per log and the same keys
(``outage`` a string or a list of them). Paths are taken relative to the manifest's folder.
A name is the log's folder under the batch's output: letters, digits, ``.``, ``_``, ``-``.
"""

from __future__ import annotations

import csv
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pfnav.evaluate.outages import Outage
from pfnav.io.text import InputError, read_text_lines

COLUMNS = ("name", "imu", "gnss", "truth", "config", "outage")
NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", re.A)


@dataclass
class FleetLog:
    """One log of a fleet: its name (its folder), the files ``pfnav run`` takes, and the
    outage windows (as ``--outage`` writes them). ``line``: where the manifest names it."""

    name: str
    imu: Path
    gnss: Path | None
    truth: Path | None = None
    config: Path | None = None
    outages: list[str] = field(default_factory=list)
    line: int = 0


def read_manifest(path: str | Path) -> list[FleetLog]:
    """The logs of the manifest at ``path`` (the module notes).

    Raises
    ------
    InputError
        One line naming the manifest, the row and the cause: a missing column, a name that
        repeats or cannot be a folder, an empty ``imu`` or ``gnss``, an outage that does
        not parse. (Whether each log's files exist and read is the log's own run's to say:
        one bad log is one row of the table, not the fleet's end.)"""
    p = Path(path)
    rows = _toml_rows(p) if p.suffix.lower() == ".toml" else _csv_rows(p)
    logs: list[FleetLog] = []
    seen: dict[str, int] = {}
    base = p.resolve().parent
    for line, row in rows:
        where = f"{p}, {'log' if p.suffix.lower() == '.toml' else 'line'} {line}"
        name = str(row.get("name") or "").strip()
        if not NAME.fullmatch(name):
            raise InputError(
                f"{where}: name {name!r}: a log's name is its folder (letters, digits, . _ -)"
            )
        if name in seen:
            raise InputError(f"{where}: name {name!r} repeats the log of {seen[name]}")
        seen[name] = line
        files = {}
        for key in ("imu", "gnss", "truth", "config"):
            if not isinstance(row.get(key) or "", str):
                raise InputError(f"{where}: {key} {row.get(key)!r}: a path, as text")
            v = str(row.get(key) or "").strip()
            if not v and key in ("imu", "gnss"):
                raise InputError(f"{where}: log {name!r} has no {key} file")
            files[key] = (base / v) if v else None
        raw = row.get("outage") or []
        if not (isinstance(raw, str) or (isinstance(raw, list) and all(isinstance(o, str)
                                                                       for o in raw))):  # fmt: skip
            raise InputError(f"{where}: outage {raw!r}: a string START:LENGTH, or a list of them")
        outages = raw.split() if isinstance(raw, str) else list(raw)
        for o in outages:
            try:
                Outage.parse(o)
            except ValueError as e:
                raise InputError(f"{where}: {e}") from None
        logs.append(FleetLog(name, files["imu"], files["gnss"], files["truth"],
                             files["config"], outages, line))  # fmt: skip
    if not logs:
        raise InputError(f"{p}: no logs")
    return logs


def _csv_rows(p: Path) -> list[tuple[int, dict]]:
    lines = read_text_lines(p)
    reader = csv.reader(lines)
    try:
        rows = [(reader.line_num, r) for r in reader]
    except csv.Error as e:
        raise InputError(f"{p}, line {reader.line_num}: not CSV: {e}") from None
    if not rows:
        raise InputError(f"{p}: empty (expected the header {','.join(COLUMNS)})")
    header = [h.strip() for h in rows[0][1]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"{p}, line 1: missing column {missing[0]!r} (a manifest's header is "
            f"{','.join(COLUMNS)})"
        )
    out = []
    for line, r in rows[1:]:
        if not any(c.strip() for c in r):
            continue
        if len(r) != len(header):
            raise InputError(
                f"{p}, line {line}: {len(r)} fields where the header has {len(header)}"
            )
        out.append((line, dict(zip(header, r, strict=True))))
    return out


def _toml_rows(p: Path) -> list[tuple[int, dict]]:
    try:
        doc = tomllib.loads("\n".join(read_text_lines(p)))
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{p}: not TOML: {e}") from None
    logs = doc.get("log")
    if not isinstance(logs, list) or not all(isinstance(x, dict) for x in logs):
        raise InputError(f"{p}: a manifest in TOML has one [[log]] table per log")
    for i, x in enumerate(logs, start=1):
        unknown = sorted(set(x) - set(COLUMNS))
        if unknown:
            raise InputError(
                f"{p}, log {i}: unknown key {unknown[0]!r} (keys: {', '.join(COLUMNS)})"
            )
    return list(enumerate(logs, start=1))
