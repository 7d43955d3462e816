"""``pfnav batch``: every log of a fleet through the same pipeline, on Dask, with one table.

Each log is run by ``pfnav run`` itself (a process of its own on a Dask worker: the same
pipeline and files as a user's run, and a log that crashes takes only its own process
down) into ``OUT/logs/<name>/``. A log whose inputs and settings have not changed since
its folder was written is not run again: its **key** is the SHA-256 of pfnav's version, the
batch's settings, the log's outages and the contents of each of its files (and of an IMU
log's ``.tag`` time tags), recorded beside its results (``batch-key.json``) once its run
has succeeded. A worker killed mid-run loses only the log it was running (Dask gives it to
another worker); a log that fails is one row of the table with its one-line error.

The fleet's table (``batch.csv``, ``batch.md``, ``batch.json``): per log the model and
filter, the horizontal (3-D) or along-track (1-D) RMSE, the drift at each outage window's
end, the 95 % coverage, the real-time factor, how the start was made, the error if any; and
the fleet's distribution of each figure (median, 10th and 90th percentiles, extremes).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfnav.fleet.manifest import FleetLog
from pfnav.io.outdir import sha256_of

KEY_FILE = "batch-key.json"
BATCH_OUTPUTS = ("batch.csv", "batch.md", "batch.json")
FIGURES = (
    ("rmse_position_m", "RMSE position [m]"),
    ("coverage_95_position", "coverage 95 %"),
    ("max_drift_m", "largest window drift [m]"),
    ("real_time_factor", "real-time factor"),
    ("wall_s", "wall time [s]"),
)


@dataclass
class BatchSettings:
    """What every log of the batch is run with (part of each log's key): ``pfnav run``'s
    ``--filter``, ``--particles``, ``--report``, figures or not."""

    filter: str | None = None  # None: each log's default (pfnav run's)
    particles: int | None = None
    report: bool = False
    figures: bool = False
    extra: list[str] = field(default_factory=list)

    def args(self) -> list[str]:
        out = [] if self.filter is None else ["--filter", self.filter]
        if self.particles is not None:
            out += ["--particles", str(self.particles)]
        out += ["--report"] if self.report else []
        out += [] if self.figures else ["--no-figures"]
        return out + list(self.extra)


def code_version() -> str:
    """pfnav's version and the SHA-256 of its source (an editable install keeps its
    version number while its code changes): a key made by other code is another key."""
    from importlib.metadata import version

    import pfnav

    h = hashlib.sha256(version("pfnav").encode())
    root = Path(pfnav.__file__).resolve().parent
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _config_files(config: Path) -> list[Path]:
    """The files a log's configuration names (``[gnss] nav`` and the like: every string
    value that is the path of a file, relative to the folder the run is made from, the
    manifest's)."""
    import tomllib

    try:
        doc = tomllib.loads(config.read_text())
    except (OSError, ValueError):
        return []
    found: list[Path] = []

    def walk(v) -> None:
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
        elif isinstance(v, str) and v and len(v) < 4096:
            q = Path(v)
            if q.is_file():
                found.append(q.resolve())

    walk(doc)
    return found


def log_key(log: FleetLog, settings: BatchSettings, code: str | None = None) -> str:
    """The log's key (the module notes), ``code`` :func:`code_version`'s; a file that
    cannot be read keys as missing (its run will say why). Paths the configuration names
    are read from the current folder (the batch runs each log from the manifest's)."""
    files = {}
    named = [("imu", log.imu), ("gnss", log.gnss), ("truth", log.truth), ("config", log.config)]
    if log.config is not None:
        named += [("config file", q) for q in _config_files(log.config)]
    for name, p in named:
        if p is None:
            continue
        for q in (p, Path(str(p) + ".tag")):
            try:
                files[f"{name}:{q}"] = sha256_of(q)
            except OSError:
                if q == p:
                    files[f"{name}:{q}"] = "missing"
    material = {
        "pfnav": code or code_version(),
        "settings": settings.args(),
        "outages": log.outages,
        "files": files,
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def run_command(log: FleetLog, folder: Path, settings: BatchSettings) -> list[str]:
    """The ``pfnav run`` command of one log."""
    cmd = [sys.executable, "-m", "pfnav.cli", "run", "--imu", str(log.imu), "--out", str(folder)]
    for flag, p in (("--gnss", log.gnss), ("--truth", log.truth), ("--config", log.config)):
        if p is not None:
            cmd += [flag, str(p)]
    for o in log.outages:
        cmd += ["--outage", o]
    return cmd + ["--quiet", *settings.args()]


def run_log(log: FleetLog, folder: Path, settings: BatchSettings, key: str, cwd: Path) -> dict:
    """One log's run (on a worker): ``pfnav run`` into ``folder`` from the folder ``cwd``
    (the manifest's: a configuration's relative paths are read from there), its key
    recorded beside the results once it has succeeded (the key of a run before it removed
    first: a run that fails leaves no key to reuse its predecessor's files by). Returns the
    row's material: status, the error's one line, the wall time [s], the summary."""
    try:
        (folder / KEY_FILE).unlink()
    except FileNotFoundError:
        pass
    tic = time.perf_counter()
    r = subprocess.run(run_command(log, folder, settings), capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - tic
    if r.returncode != 0:
        lines = [ln for ln in (r.stderr or r.stdout).strip().splitlines() if ln.strip()]
        why = lines[-1] if lines else f"pfnav run exited with {r.returncode}"
        return {"name": log.name, "status": "error", "error": why, "wall_s": wall}
    summary = json.loads((folder / "summary.json").read_text())
    tmp = folder / f".{KEY_FILE}.tmp"
    record = {"key": key, "wall_s": wall, "summary_sha256": sha256_of(folder / "summary.json")}
    tmp.write_text(json.dumps(record) + "\n")
    os.replace(tmp, folder / KEY_FILE)
    return {"name": log.name, "status": "ok", "error": "", "wall_s": wall, "summary": summary}


def finished(folder: Path, key: str) -> dict | None:
    """The row's material of a log whose folder holds a run made with ``key``; None if it
    does not (never run, failed, run with other inputs or settings, or its summary is not
    the one the batch's run wrote: a run made there by hand since)."""
    try:
        rec = json.loads((folder / KEY_FILE).read_text())
        summary = json.loads((folder / "summary.json").read_text())
        digest = sha256_of(folder / "summary.json")
    except (OSError, ValueError):
        return None
    if rec.get("key") != key or rec.get("summary_sha256") != digest:
        return None
    return {"status": "reused", "error": "", "wall_s": rec.get("wall_s"), "summary": summary}


def _figure(summary: dict, *path: str) -> float | None:
    v = summary
    for k in path:
        if not isinstance(v, dict) or k not in v:
            return None
        v = v[k]
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def table_row(log: FleetLog, res: dict) -> dict:
    """One row of the fleet's table from a run's result."""
    s = res.get("summary") or {}
    drifts = [o.get("drift_m") for o in s.get("outages") or [] if o.get("drift_m") is not None]
    start = s.get("alignment", {}).get("method") if s.get("model") == "strapdown" else None
    if start is None and isinstance(s.get("start"), dict):
        start = s["start"].get("method")
    return {
        "name": log.name,
        "status": res["status"],
        "model": s.get("model"),
        "filter": s.get("filter"),
        "rmse_position_m": _figure(s, "rmse_position_m"),
        "coverage_95_position": _figure(s, "coverage_95_position"),
        "drift_m": " ".join(f"{d:.3f}" for d in drifts),
        "max_drift_m": max(drifts) if drifts else None,
        "real_time_factor": _figure(s, "real_time_factor"),
        "wall_s": res.get("wall_s"),
        "start": start,
        "error": res.get("error", ""),
    }


def distribution(rows: list[dict]) -> dict:
    """The fleet's distribution of each figure over the logs that have it."""
    out = {}
    for key, _ in FIGURES:
        v = np.array([r[key] for r in rows if r.get(key) is not None], float)
        out[key] = (
            {"logs": 0}
            if v.size == 0
            else {
                "logs": int(v.size),
                "median": float(np.median(v)),
                "p10": float(np.percentile(v, 10)),
                "p90": float(np.percentile(v, 90)),
                "min": float(v.min()),
                "max": float(v.max()),
            }
        )
    return out


def run_batch(
    logs: list[FleetLog],
    out: Path,
    settings: BatchSettings,
    workers: int | None = None,
    scheduler: str | None = None,
    progress=None,
    cwd: Path | None = None,
) -> tuple[list[dict], dict]:
    """Every log not finished with its key run on Dask (a local cluster of ``workers``
    processes, or the scheduler at ``scheduler``), each from the folder ``cwd`` (the
    manifest's); the table's rows in the manifest's order and the batch's counts.
    ``progress(i, n)`` is told of each log done."""
    cwd = (cwd or Path.cwd()).resolve()
    code = code_version()
    here = Path.cwd()
    try:
        os.chdir(cwd)  # the configurations' paths as the runs will read them
        keys = {lg.name: log_key(lg, settings, code) for lg in logs}
    finally:
        os.chdir(here)
    results: dict[str, dict] = {}
    todo = []
    for lg in logs:
        done = finished(out / "logs" / lg.name, keys[lg.name])
        if done is not None:
            results[lg.name] = done
        else:
            todo.append(lg)
    tic = time.perf_counter()
    if todo:
        from distributed import as_completed

        from pfnav.cluster import dask_client

        with dask_client(scheduler, workers) as client:
            # a task's name: the log's folder and its key (two logs of the same files are
            # two runs; two batches on one scheduler do not share a task)
            futures = {
                client.submit(run_log, lg, (out / "logs" / lg.name).resolve(), settings,
                              keys[lg.name], cwd, pure=False, retries=1,
                              key=f"pfnav-log-{lg.name}-{keys[lg.name][:16]}-{os.getpid()}"): lg
                for lg in todo
            }  # fmt: skip
            for i, fut in enumerate(as_completed(list(futures)), start=1):
                lg = futures[fut]
                try:
                    results[lg.name] = fut.result()
                except Exception as e:  # a worker lost twice, or the task itself failing
                    why = f"{type(e).__name__}: {e}"
                    results[lg.name] = {"status": "error", "error": why, "wall_s": None}
                if progress is not None:
                    progress(i, len(todo))
    rows = [table_row(lg, results[lg.name]) for lg in logs]
    counts = {
        "logs": len(logs),
        "ran": len(todo),
        "reused": len(logs) - len(todo),
        "failed": sum(r["status"] == "error" for r in rows),
        "wall_s": time.perf_counter() - tic,
        "workers": workers if scheduler is None else None,
        "scheduler": scheduler,
    }
    return rows, counts


def markdown(rows: list[dict], dist: dict, counts: dict) -> str:
    """``batch.md``: the fleet's table and its distribution."""

    def cell(v, fmt="{:.3f}"):
        if v is None or v == "":
            return "—"
        return fmt.format(v) if isinstance(v, float) else str(v).replace("|", "\\|")

    lines = [
        "# pfnav batch",
        "",
        f"{counts['logs']} logs: {counts['ran']} run, {counts['reused']} reused (inputs and "
        f"settings unchanged), {counts['failed']} failed; {counts['wall_s']:.1f} s.",
        "",
        "| log | status | model | filter | RMSE [m] | drift per window [m] | coverage 95 % "
        "| real time | start | error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['status']} | {cell(r['model'])} | {cell(r['filter'])} "
            f"| {cell(r['rmse_position_m'])} | {cell(r['drift_m'])} "
            f"| {cell(r['coverage_95_position'])} | {cell(r['real_time_factor'], '{:.0f}×')} "
            f"| {cell(r['start'])} | {cell(r['error'])} |"
        )
    lines += ["", "## The fleet's distribution", ""]
    lines += [
        "| figure | logs | median | 10 % | 90 % | min | max |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label in FIGURES:
        d = dist[key]
        if d["logs"] == 0:
            lines.append(f"| {label} | 0 | — | — | — | — | — |")
            continue
        lines.append(
            f"| {label} | {d['logs']} | {d['median']:.3f} | {d['p10']:.3f} | {d['p90']:.3f} "
            f"| {d['min']:.3f} | {d['max']:.3f} |"
        )
    return "\n".join(lines) + "\n"
