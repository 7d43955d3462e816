"""Monte Carlo comparison of the filters on a scenario, scaled out on Dask.

A study is a list of jobs — (scenario, run, filter, particles, outage, smoothing) — each seeded
on its own (the drive by its run number, a particle filter by the run number too), so a job's
result is the same wherever and whenever it runs. Each finished job is written at once as one
Parquet file ``results/<job key>.parquet`` (written to a temporary name, then renamed): an
interrupted study keeps every job it finished, ``resume`` skips them, and a job that runs
twice (a worker lost after finishing it) rewrites the same file, so no run is lost or counted
twice.

A job's key (:attr:`Job.key`, e.g. ``paper_r0001_pf_n50_3f2a9c1e``) ends in a hash of
everything that changes its result (:attr:`Job.material`): the scenario's name and the whole
configuration the job runs with (so a changed scenario definition or default changes it), the
outage, the seeds, the filter and its settings, the smoothing, the results format and pfnav's
version. The material itself is stored in each result file's Parquet metadata, so a file is
checked against the job it claims to be before it is reused or read. The table is made from
the files of the study's own jobs only (:func:`read_results`), never from whatever else lies
in the folder; :func:`plan_results` says which files a study may reuse and refuses a folder
that holds another study's runs.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from dataclasses import dataclass, field
from functools import cache, cached_property
from pathlib import Path

import numpy as np

from pfnav import progress as bar
from pfnav.evaluate.outages import Outage
from pfnav.io.outdir import OutputDir, plan_output
from pfnav.montecarlo.scenarios import get_scenario
from pfnav.report.figures import filter_label

# bump when what a job computes, or how its result is laid out, changes without pfnav's
# version changing: every earlier result then stops matching its job
RESULTS_FORMAT = 2
META_KEY = b"pfnav.job"  # the Parquet schema metadata that holds a result's key material
ERROR_RATE_HZ = 10.0  # per-time errors are kept at this rate for the RMSE-over-time figure
ROW_KEYS = (
    "scenario",
    "run",
    "filter",
    "particles",
    "rmse_position_m",
    "rmse_velocity_mps",
    "drift_m",
    "max_error_m",
    "coverage_95_position",
    "nees",
    "runtime_s",
    # with --smooth (NaN without): the smoother's scores
    "smoothed_rmse_position_m",
    "smoothed_max_error_m",
    "smoothed_coverage_95_position",
    "smoother_runtime_s",
)


def _canonical(obj) -> str:
    """One JSON text per value (sorted keys, no spaces): what the hashes are taken of."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _sha256(obj) -> str:
    return hashlib.sha256(_canonical(obj).encode()).hexdigest()


@cache
def _pfnav_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pfnav")
    except PackageNotFoundError:  # a source tree on PYTHONPATH, not installed
        return "unknown"


# the settings a study sets per job; the scenario's own hash leaves them out so that the jobs
# of one study share it (they are in the job's key through its full configuration)
_PER_JOB = {"filter": ("method", "particles", "seed")}


def scenario_config_sha256(config: dict) -> str:
    """The hash of a resolved configuration without the settings a study sets per job."""
    c = {sec: dict(v) for sec, v in config.items()}
    for sec, keys in _PER_JOB.items():
        for k in keys:
            c.get(sec, {}).pop(k, None)
    return _sha256(c)


_BASE_CACHE: dict[str, tuple[dict, str]] = {}


def _scenario_base(name: str) -> tuple[dict, str]:
    """A scenario's resolved configuration (JSON types) and its hash, once per definition:
    validating a configuration takes milliseconds, and a study has thousands of jobs."""
    sc = get_scenario(name)
    memo = _canonical([name, sc.overrides])  # a changed definition is another entry
    if memo not in _BASE_CACHE:
        cfg = sc.config().model_dump(mode="json")
        _BASE_CACHE[memo] = (cfg, scenario_config_sha256(cfg))
    return _BASE_CACHE[memo]


@dataclass(frozen=True)
class Job:
    """One filter on one seeded drive of a scenario.

    ``outage``: (start, length) [s] from the first fix; None: the scenario's own."""

    scenario: str
    run: int
    filter: str
    particles: int
    outage: tuple[float, float] | None = None
    smooth: bool = False

    def config(self):
        """The resolved configuration this job runs with (the scenario's, its filter on
        top, seeded by the run number)."""
        return get_scenario(self.scenario).config(
            {"filter.method": self.filter, "filter.particles": self.particles,
             "filter.seed": self.run}
        )  # fmt: skip

    @cached_property
    def material(self) -> dict:
        """Everything that changes this job's result — the key is a hash of it, and each
        result file stores it (JSON types only, so that it reads back equal). ``config`` is
        the resolved configuration :meth:`config` gives (``run_job`` checks it is)."""
        base, base_sha = _scenario_base(self.scenario)
        cfg = {sec: dict(v) for sec, v in base.items()}
        cfg["filter"].update(method=self.filter, particles=self.particles, seed=self.run)
        o = job_outage(self)
        return {
            "results_format": RESULTS_FORMAT,
            "pfnav": _pfnav_version(),
            "scenario": self.scenario,
            "scenario_config_sha256": base_sha,
            "run": self.run,
            "simulation_seed": self.run,
            "filter_seed": self.run,
            "filter": self.filter,
            "particles": self.particles,
            "outage_s": [float(o.start_s), float(o.length_s)],
            "smooth": bool(self.smooth),
            "config": cfg,
        }

    @cached_property
    def key(self) -> str:
        """Readable and unique: ``<scenario>_r<run>_<filter>_n<N>[_smoothed]_<hash8>``."""
        tail = "_smoothed" if self.smooth else ""
        head = f"{self.scenario}_r{self.run:04d}_{self.filter}_n{self.particles}{tail}"
        return f"{head}_{_sha256(self.material)[:8]}"


def plan_jobs(
    scenario: str,
    runs: int,
    particles: list[int],
    rbpf_particles: list[int],
    outage: tuple[float, float] | None = None,
    smooth: bool = False,
) -> list[Job]:
    """Every filter (and every particle count) on runs 1..``runs``; ``smooth``: each with its
    smoother too."""
    jobs: list[Job] = []
    for r in range(1, runs + 1):
        jobs.append(Job(scenario, r, "ekf", 1, outage, smooth))
        jobs.append(Job(scenario, r, "ukf", 1, outage, smooth))
        jobs.extend(Job(scenario, r, "pf", n, outage, smooth) for n in particles)
        jobs.extend(Job(scenario, r, "rbpf", n, outage, smooth) for n in rbpf_particles)
    return jobs


def study_identity(
    scenario: str,
    runs: int,
    particles: list[int],
    rbpf_particles: list[int],
    smooth: bool,
    jobs: list[Job],
) -> dict:
    """A study's settings and its jobs' keys, as written to ``OUT/study.json`` (the outage,
    the scenario's configuration and pfnav's version as its jobs hold them)."""
    ref = jobs[0].material
    return {
        "results_format": RESULTS_FORMAT,
        "pfnav": ref["pfnav"],
        "scenario": scenario,
        "scenario_config_sha256": ref["scenario_config_sha256"],
        "runs": runs,
        "particles": list(particles),
        "rbpf_particles": list(rbpf_particles),
        "outage_s": ref["outage_s"],
        "smooth": bool(smooth),
        "jobs": [j.key for j in jobs],
    }


def write_study_json(od: OutputDir, identity: dict) -> Path:
    """``OUT/study.json``: the study's identity (written before its first run, through the
    output folder's manifest, so a ``study.json`` pfnav did not write is never replaced)."""
    return od.write_text("study.json", json.dumps(identity, indent=2) + "\n")


def job_outage(job: Job) -> Outage:
    if job.outage is None:
        return get_scenario(job.scenario).outage
    return Outage(*job.outage)


def run_job(job: Job) -> dict:
    """Run one job; returns its row (``ROW_KEYS``) and its position errors over time."""
    from pfnav.pipeline.run import fuse_simulated

    cfg = job.config()
    if cfg.model_dump(mode="json") != job.material["config"]:  # the key would not hold it
        raise RuntimeError(f"{job.key}: its key's configuration is not the one it runs with")
    outage = job_outage(job)
    run = fuse_simulated(cfg, job.run, [outage], job.smooth)
    s = run.summary
    res = run.result
    truth_d = np.interp(res.t, run.truth["t"], run.truth["d"])
    truth_v = np.interp(res.t, run.truth["t"], run.truth["v"])
    e_d = res.mean[:, 0] - truth_d
    e_v = res.mean[:, 1] - truth_v
    with np.errstate(divide="ignore", invalid="ignore"):
        nees = np.nanmean(0.5 * (e_d**2 / res.std[:, 0] ** 2 + e_v**2 / res.std[:, 1] ** 2))
    o = s["outages"][0]
    stride = max(1, int(round(1.0 / (ERROR_RATE_HZ * np.median(np.diff(res.t))))))
    nan = float("nan")
    sm = s.get("smoothed", {})
    e_s = run.smoothed.mean[:, 0] - truth_d if run.smoothed is not None else np.empty(0)
    return {
        "scenario": job.scenario,
        "run": job.run,
        "filter": job.filter,
        "particles": job.particles,
        "rmse_position_m": s["rmse_position_m"],
        "rmse_velocity_mps": s["rmse_velocity_mps"],
        "drift_m": o["drift_m"],
        "max_error_m": o["max_error_m"],
        "coverage_95_position": s["coverage_95_position"],
        "nees": float(nees),
        "runtime_s": s["runtime_s"],
        "t": res.t[::stride].tolist(),
        "err_position_m": e_d[::stride].tolist(),
        "err_velocity_mps": e_v[::stride].tolist(),
        "smoothed_rmse_position_m": sm.get("rmse_position_m", nan),
        "smoothed_max_error_m": o.get("smoothed_max_error_m", nan),
        "smoothed_coverage_95_position": sm.get("coverage_95_position", nan),
        "smoother_runtime_s": s.get("smoother_runtime_s", nan),
        "err_smoothed_position_m": e_s[::stride].tolist(),
    }


def write_result(results_dir: Path, job: Job, row: dict) -> Path:
    """Write one job's result atomically as ``results_dir/<key>.parquet``, its key material
    in the file's metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    results_dir.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist([row])
    table = table.replace_schema_metadata({META_KEY: _canonical(job.material)})
    final = results_dir / f"{job.key}.parquet"
    if final.exists() or final.is_symlink():
        # only this job's own result may be replaced (a job that ran twice rewrites it); the
        # study checked this before it ran, and a file put there since is not pfnav's to lose
        ours, m = _is_pfnav_result(final)
        if not (ours and m is not None and _canonical(m) == _canonical(job.material)):
            raise StudyClash(f"{final}: appeared during the study and is not its result")
    tmp = results_dir / f".{job.key}.{os.getpid()}.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, final)
    return final


def finished_keys(results_dir: Path) -> set[str]:
    """The names (keys) of the result files on disk, whichever study wrote them."""
    if not results_dir.is_dir():
        return set()
    return {p.stem for p in results_dir.glob("*.parquet")}


# the columns by which a result file of a pfnav from before RESULTS_FORMAT 2 (no key material)
# is recognised as pfnav's
_OLD_COLUMNS = {"scenario", "run", "filter", "particles", "rmse_position_m"}
_OLD_NAME = re.compile(r"^[a-z0-9-]+_r\d{4}_[a-z]+_n\d+(_smoothed)?$")


def stored_material(path: Path) -> dict | None:
    """The key material a result file holds; None for a file of an earlier pfnav (or one
    that is not pfnav's — see :func:`plan_results`)."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(META_KEY)
    return json.loads(raw) if raw is not None else None


def _is_pfnav_result(path: Path) -> tuple[bool, dict | None]:
    """(whether pfnav wrote ``path``, its key material). A Parquet file pfnav cannot read, or
    one without pfnav's metadata that is not an earlier pfnav's result either, is not pfnav's:
    it is never read, reused or deleted."""
    import pyarrow.parquet as pq

    try:
        m = stored_material(path)
        if m is not None:
            return True, m
        names = set(pq.read_schema(path).names)
    except Exception:  # noqa: BLE001 - a damaged or foreign file: not ours to judge
        return False, None
    return (_OLD_COLUMNS <= names and bool(_OLD_NAME.match(path.stem))), None


class StudyClash(ValueError):
    """A results folder that holds runs this study must not take (one line: the folder and
    what differs)."""


@dataclass
class ResultsPlan:
    """What a study does with its results folder before it runs: the jobs whose result is
    reused, the jobs to run, the files it deletes (only with ``replace``)."""

    reuse: list[Job] = field(default_factory=list)
    todo: list[Job] = field(default_factory=list)
    delete: list[Path] = field(default_factory=list)


def _sort_results(
    results_dir: Path, jobs: list[Job]
) -> tuple[list[Path], list[tuple[Path, dict | None]]]:
    """pfnav's result files in ``results_dir``: those of ``jobs`` (name and stored key
    material both the job's), and the others with their material."""
    by_key = {j.key: j for j in jobs}
    mine: list[Path] = []
    foreign: list[tuple[Path, dict | None]] = []
    if results_dir.is_dir():
        for p in sorted(results_dir.glob("*.parquet")):
            ours, m = _is_pfnav_result(p)
            if not ours:
                continue
            job = by_key.get(p.stem)
            if job is not None and m is not None and _canonical(m) == _canonical(job.material):
                mine.append(p)
            else:
                foreign.append((p, m))
    return mine, foreign


def reusable_keys(results_dir: Path, jobs: list[Job]) -> set[str]:
    """The keys of ``jobs`` whose result is on disk already (checked against its material)."""
    return {p.stem for p in _sort_results(results_dir, jobs)[0]}


def plan_results(
    results_dir: Path, jobs: list[Job], resume: bool = False, replace: bool = False
) -> ResultsPlan:
    """Sort the result files in ``results_dir`` against ``jobs`` — before any work.

    A file is this study's when its name is one of the jobs' keys and the key material it
    stores is that job's. ``resume`` reuses those. A result file of another study (another
    key, or no key material: an earlier pfnav's) is refused unless ``replace``, which deletes
    it; without ``resume``, ``replace`` deletes this study's earlier results too, and without
    either a folder that holds them is refused (the user asked for fresh runs without saying
    what to do with the ones there). Files that are not pfnav results are left alone, and one
    that lies where a job of this study would write its result is refused. Nothing is deleted
    here: :func:`apply_plan` does it.

    Raises
    ------
    StudyClash
        One line naming the folder and what differs."""
    if results_dir.exists() and not results_dir.is_dir():
        raise StudyClash(f"{results_dir}: exists and is not a folder (it holds a study's runs)")
    mine, foreign = _sort_results(results_dir, jobs)
    # a file at one of this study's result paths that is not pfnav's result (an edited copy,
    # a user's file of the same name): the run would replace it, and --replace deletes only
    # pfnav's results, so it is refused whatever the options
    judged = set(mine) | {p for p, _ in foreign}
    for j in jobs:
        p = results_dir / f"{j.key}.parquet"
        if (p.exists() or p.is_symlink()) and p not in judged:
            raise StudyClash(
                f"{p}: is not a result pfnav wrote (edited, or another program's), and this "
                "study would write there; move it, or use another --out"
            )
    if foreign and not replace:
        raise StudyClash(
            f"{results_dir}: holds runs of another study ({_difference(foreign, jobs)}); "
            "use another --out, or --replace to delete them"
        )
    if mine and not resume and not replace:
        raise StudyClash(
            f"{results_dir}: holds {len(mine)} runs of this same study already; --resume to "
            "reuse them, or --replace to delete them and run again"
        )
    reused = {p.stem for p in mine} if resume else set()
    return ResultsPlan(
        reuse=[j for j in jobs if j.key in reused],
        todo=[j for j in jobs if j.key not in reused],
        delete=[p for p, _ in foreign] + ([] if resume else mine),
    )


def apply_plan(plan: ResultsPlan) -> None:
    """Delete the files ``plan`` names (another study's runs, given ``--replace``)."""
    for p in plan.delete:
        p.unlink(missing_ok=True)


def _span(values: list[int]) -> str:
    v = sorted(set(values))
    return f"{v[0]}–{v[-1]}" if len(v) > 1 and v == list(range(v[0], v[-1] + 1)) else (
        ", ".join(map(str, v))
    )  # fmt: skip


def _difference(foreign: list[tuple[Path, dict | None]], jobs: list[Job]) -> str:
    """What sets the foreign results apart from ``jobs``, in a few words."""
    ref = jobs[0].material
    if any(m is None for _, m in foreign):
        return "results of an earlier pfnav, without their settings"
    ms = [m for _, m in foreign]

    def others(name):
        return sorted({_canonical(m.get(name)) for m in ms} - {_canonical(ref[name])})

    def outage(v):
        return f"{v[0]:g}:{v[1]:g} s"

    parts = []
    if vals := others("results_format"):
        parts.append(f"results format {', '.join(vals)}, not {RESULTS_FORMAT}")
    if vals := others("pfnav"):
        parts.append(f"pfnav {', '.join(json.loads(v) for v in vals)}, not {ref['pfnav']}")
    if vals := others("scenario"):
        parts.append(f"scenario {', '.join(json.loads(v) for v in vals)}, not {ref['scenario']}")
    elif others("scenario_config_sha256"):
        parts.append(
            f"another configuration of scenario {ref['scenario']}: its definition or a "
            "default changed"
        )
    if vals := others("outage_s"):
        olds = ", ".join(outage(json.loads(v)) for v in vals)
        parts.append(f"outage {olds}, not {outage(ref['outage_s'])}")
    if others("smooth"):
        parts.append("without --smooth, not with it" if ref["smooth"] else "with --smooth")
    if parts:
        return "; ".join(parts)
    runs = {j.run for j in jobs}
    extra_runs = sorted({m["run"] for m in ms} - runs)
    if extra_runs:
        theirs = f"up to {max(extra_runs)}" if min(extra_runs) > max(runs) else _span(extra_runs)
        parts.append(f"runs {theirs}, not {_span(list(runs))}")
    filters = {(j.filter, j.particles) for j in jobs}
    extra = {(m["filter"], m["particles"]) for m in ms} - filters
    if extra:

        def labels(pairs):
            order = {"ekf": 0, "ukf": 1, "pf": 2, "rbpf": 3}
            pairs = sorted(pairs, key=lambda fn: (order.get(fn[0], 9), fn))
            return ", ".join(filter_label(f, n) for f, n in pairs)

        mine, theirs = labels(filters), labels(extra)
        parts.append(f"{theirs}, not among {mine}")
    if parts:
        return "; ".join(parts)
    # the same settings under another name: a renamed or copied file
    return f"{foreign[0][0].name} does not hold the run its name says"


def read_results(results_dir: Path, jobs: list[Job]):
    """The results of ``jobs`` as a pyarrow Table (one row per job, in their order) — only
    those: a file in the folder that is not one of ``jobs``' is never read.

    Raises
    ------
    StudyClash
        A job's file missing, or not holding that job's result."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for j in jobs:
        p = results_dir / f"{j.key}.parquet"
        if not p.is_file():
            raise StudyClash(f"{p}: missing (the study's run {j.run} of {j.filter})")
        t = pq.read_table(p)
        raw = (t.schema.metadata or {}).get(META_KEY)
        if raw is None or _canonical(json.loads(raw)) != _canonical(j.material):
            raise StudyClash(f"{p}: does not hold the run its name says")
        tables.append(t.replace_schema_metadata(None))
    return pa.concat_tables(tables, promote_options="default")


def run_study(
    jobs: list[Job],
    results_dir: Path,
    scheduler: str | None = None,
    n_workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Run ``jobs`` on a Dask cluster (a local one of processes unless ``scheduler`` names
    one), writing each result as it arrives; ``resume``: skip the jobs whose result is on disk
    already (checked against its key material). Deletes nothing (see :func:`plan_results`).
    Returns timing and counts."""
    from distributed import as_completed

    from pfnav.cluster import dask_client

    done = reusable_keys(results_dir, jobs) if resume else set()
    todo = [j for j in jobs if j.key not in done]
    t0 = time.perf_counter()
    if not todo:  # nothing to run: no cluster to start
        return {"jobs": len(jobs), "ran": 0, "skipped_finished": len(jobs), "wall_s": 0.0}
    with dask_client(scheduler, n_workers) as client:
        futures = {client.submit(run_job, j, key=j.key, pure=False): j for j in todo}
        # the bar shows inside pfnav.progress.showing (the command line's, unless --quiet)
        with bar.task("filter runs", len(todo) if progress else 0, "runs") as tick:
            for i, fut in enumerate(as_completed(list(futures)), start=1):
                job = futures[fut]
                write_result(results_dir, job, fut.result())
                tick(i)
    return {
        "jobs": len(jobs),
        "ran": len(todo),
        "skipped_finished": len(jobs) - len(todo),
        "wall_s": time.perf_counter() - t0,
    }


def run_serial(jobs: list[Job], results_dir: Path, resume: bool = False) -> dict:
    """The same as :func:`run_study` in this process, one job after another (for the timing
    comparison, and where Dask is not wanted). Deletes nothing."""
    done = reusable_keys(results_dir, jobs) if resume else set()
    todo = [j for j in jobs if j.key not in done]
    t0 = time.perf_counter()
    with bar.task("filter runs", len(todo), "runs") as tick:
        for i, j in enumerate(todo, start=1):
            with bar.showing(False):  # one bar for the runs, none inside each
                write_result(results_dir, j, run_job(j))
            tick(i)
    return {
        "jobs": len(jobs),
        "ran": len(todo),
        "skipped_finished": len(jobs) - len(todo),
        "wall_s": time.perf_counter() - t0,
    }


def summarise(table, bound: dict[str, np.ndarray], scenario: str) -> tuple[list[dict], str]:
    """Per-filter medians and 90th percentiles beside the bound, and the Markdown table."""
    cols = table.to_pydict()
    groups: dict[tuple[str, int], list[int]] = {}
    for i, (f, n) in enumerate(zip(cols["filter"], cols["particles"], strict=True)):
        groups.setdefault((f, n), []).append(i)
    order = {"ekf": 0, "ukf": 1, "pf": 2, "rbpf": 3}
    b_pos = float(np.sqrt(np.mean(bound["pcrlb_position_m"] ** 2)))
    b_vel = float(np.sqrt(np.mean(bound["pcrlb_velocity_mps"] ** 2)))
    stats = []
    lines = [
        f"# Filter comparison — scenario `{scenario}`",
        "",
        f"Runs per filter: {max(len(v) for v in groups.values())}. PCRLB, RMS over time: "
        f"position {b_pos:.3f} m, velocity {b_vel:.4f} m/s. "
        "Median (90th percentile) over runs.",
        "",
        "| filter | RMSE position [m] | ÷ reference bound | RMSE velocity [m/s] | drift [m] "
        "| max error [m] | coverage 95 % | NEES | run time [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (f, n), idx in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][1])):

        def q(name, idx=idx):
            v = np.asarray(cols[name], dtype=float)[idx]
            return float(np.median(v)), float(np.percentile(v, 90))

        # the RMSE over runs and time, comparable with the bound's RMS
        e = np.array([cols["err_position_m"][i] for i in idx])
        rms_all = float(np.sqrt(np.mean(e**2)))
        row = {
            "filter": filter_label(f, n),
            "rmse_all_runs_m": rms_all,
            "ratio_to_bound": rms_all / b_pos,
        }
        for name in ROW_KEYS[4:11]:
            row[name] = q(name)
        stats.append(row)

        def fmt(pair, p=2):
            return f"{pair[0]:.{p}f} ({pair[1]:.{p}f})"

        lines.append(
            f"| {filter_label(f, n)} | {fmt(row['rmse_position_m'], 3)} | {rms_all / b_pos:.3f} "
            f"| {fmt(row['rmse_velocity_mps'], 3)} | {fmt(row['drift_m'])} "
            f"| {fmt(row['max_error_m'])} | {fmt(row['coverage_95_position'], 3)} "
            f"| {fmt(row['nees'])} | {fmt(row['runtime_s'], 3)} |"
        )
    lines += [
        "",
        "`÷ reference bound`: the position RMSE over all runs and times divided by the "
        "PCRLB's RMS over time. The PCRLB is that of a reference process (the filters' "
        "random-walk acceleration on this scenario's sensors, pfnav.evaluate.bound): a "
        "yardstick on the scenario's own drives, not a floor (their pulse profile has no "
        "density; a filter may come out under 1). NEES: the mean over time of "
        "(e_d²/σ_d² + e_v²/σ_v²)/2, 1 for a consistent filter.",
        "",
    ]
    if "pcrlb_smoothed_position_m" in bound:
        lines += _smoothed_table(cols, groups, bound, stats)
    return stats, "\n".join(lines)


def _smoothed_table(cols: dict, groups: dict, bound: dict, stats: list[dict]) -> list[str]:
    """The smoothers' rows (``compare --smooth``): RMSE over the smoothing bound, the largest
    error inside the outage against the forward drift, coverage, time."""
    b_s = float(np.sqrt(np.mean(bound["pcrlb_smoothed_position_m"] ** 2)))
    lines = [
        "## Smoothed (each filter's smoother, given all the data)",
        "",
        f"Smoothing PCRLB, RMS over time: position {b_s:.3f} m. Median (90th percentile).",
        "",
        "| filter | RMSE position [m] | ÷ reference smoothing bound | max error in outage [m] "
        "| ÷ forward drift (medians) | coverage 95 % | smoother time [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    by_label = {row["filter"]: row for row in stats}
    order = {"ekf": 0, "ukf": 1, "pf": 2, "rbpf": 3}
    for (f, n), idx in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][1])):
        e = np.array([cols["err_smoothed_position_m"][i] for i in idx], dtype=float)
        if e.size == 0 or e.ndim != 2 or e.shape[1] == 0:
            continue
        rms = float(np.sqrt(np.mean(e**2)))

        def q(name, idx=idx):
            v = np.asarray(cols[name], dtype=float)[idx]
            return float(np.median(v)), float(np.percentile(v, 90))

        row = by_label[filter_label(f, n)]
        row["smoothed_rmse_all_runs_m"] = rms
        row["smoothed_ratio_to_bound"] = rms / b_s
        for name in ROW_KEYS[11:]:
            row[name] = q(name)
        drift = float(np.median(np.asarray(cols["drift_m"], dtype=float)[idx]))
        sm_max = row["smoothed_max_error_m"]
        lines.append(
            f"| {row['filter']} | {row['smoothed_rmse_position_m'][0]:.3f} "
            f"({row['smoothed_rmse_position_m'][1]:.3f}) | {rms / b_s:.3f} "
            f"| {sm_max[0]:.2f} ({sm_max[1]:.2f}) | {sm_max[0] / drift:.2f} "
            f"| {row['smoothed_coverage_95_position'][0]:.3f} "
            f"({row['smoothed_coverage_95_position'][1]:.3f}) "
            f"| {row['smoother_runtime_s'][0]:.3f} ({row['smoother_runtime_s'][1]:.3f}) |"
        )
    return lines + [""]


# the files write_study_outputs writes beside results/ (pfnav.io.outdir checks them before a
# study starts: pfnav replaces only its own)
STUDY_OUTPUTS = ("bound.csv", "compare.csv", "compare.md", "study.json",
                 "figures/rmse_over_time.png", "figures/drift_distribution.png")  # fmt: skip


def write_study_outputs(
    out: Path,
    scenario: str,
    runs: int,
    outage: Outage,
    bound_runs: int | None = None,
    smooth: bool = False,
    *,
    jobs: list[Job],
    outdir: OutputDir | None = None,
) -> tuple[list[dict], str]:
    """From the results of ``jobs`` on disk (theirs only, see :func:`read_results`):
    ``bound.csv``, ``compare.csv``, ``compare.md``, figures; ``smooth``: the smoothing bound
    and the smoothers' table too. ``outdir``: the :class:`~pfnav.io.outdir.OutputDir` planned
    for :data:`STUDY_OUTPUTS` before the study ran (planned here when not given)."""
    from pfnav.evaluate.bound import pcrlb
    from pfnav.io.tables import write_csv
    from pfnav.report.figures import drift_distribution, rmse_over_time

    od = outdir if outdir is not None else plan_output(out, "compare", STUDY_OUTPUTS)
    table = read_results(out / "results", jobs)
    cols = table.to_pydict()
    cfg = get_scenario(scenario).config()

    def keep(gnss_t, outage=outage):
        a, b = outage.window(float(gnss_t[0]))
        return ~((gnss_t >= a) & (gnss_t < b))

    bound = pcrlb(cfg, bound_runs or runs, keep, smoothing=smooth)
    od.write_with("bound.csv", lambda p: write_csv(p, bound))
    order = sorted(
        range(len(cols["run"])),
        key=lambda i: (cols["run"][i], cols["filter"][i], cols["particles"][i]),
    )
    with od.writing("compare.csv") as path, path.open("w") as fh:
        fh.write(",".join(ROW_KEYS) + "\n")
        for i in order:
            fh.write(",".join(str(cols[k][i]) for k in ROW_KEYS) + "\n")
    stats, md = summarise(table, bound, scenario)
    od.write_text("compare.md", md)
    od.write_with("figures/rmse_over_time.png", lambda p: rmse_over_time(cols, bound, p, scenario))
    od.write_with("figures/drift_distribution.png", lambda p: drift_distribution(cols, p, scenario))
    return stats, md
