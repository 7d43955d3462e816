"""Monte Carlo comparison of the filters on a scenario, scaled out on Dask.

A study is a list of jobs — (scenario, run, filter, particles) — each seeded on its own (the
drive by its run number, a particle filter by the run number too), so a job's result is the
same wherever and whenever it runs. Each finished job is written at once as one Parquet file
``results/<job id>.parquet`` (written to a temporary name, then renamed): an interrupted study
keeps every job it finished, ``resume`` skips them, and a job that runs twice (a worker lost
after finishing it) rewrites the same file, so no run is lost or counted twice.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfnav import progress as bar
from pfnav.evaluate.outages import Outage
from pfnav.montecarlo.scenarios import get_scenario
from pfnav.report.figures import filter_label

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


@dataclass(frozen=True)
class Job:
    """One filter on one seeded drive of a scenario."""

    scenario: str
    run: int
    filter: str
    particles: int
    outage: tuple[float, float] | None = None
    smooth: bool = False

    @property
    def key(self) -> str:
        tail = "_smoothed" if self.smooth else ""
        return f"{self.scenario}_r{self.run:04d}_{self.filter}_n{self.particles}{tail}"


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


def job_outage(job: Job) -> Outage:
    if job.outage is None:
        return get_scenario(job.scenario).outage
    return Outage(*job.outage)


def run_job(job: Job) -> dict:
    """Run one job; returns its row (``ROW_KEYS``) and its position errors over time."""
    from pfnav.pipeline.run import fuse_simulated

    sc = get_scenario(job.scenario)
    cfg = sc.config(
        {"filter.method": job.filter, "filter.particles": job.particles, "filter.seed": job.run}
    )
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
    """Write one job's result atomically as ``results_dir/<key>.parquet``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    results_dir.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist([row])
    final = results_dir / f"{job.key}.parquet"
    tmp = results_dir / f".{job.key}.{os.getpid()}.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, final)
    return final


def finished_keys(results_dir: Path) -> set[str]:
    """Keys of the jobs whose results are already on disk."""
    if not results_dir.is_dir():
        return set()
    return {p.stem for p in results_dir.glob("*.parquet")}


def read_results(results_dir: Path):
    """All results as a pyarrow Table (one row per job)."""
    import pyarrow.parquet as pq

    files = sorted(results_dir.glob("*.parquet"))
    return pq.ParquetDataset([str(f) for f in files]).read()


def run_study(
    jobs: list[Job],
    results_dir: Path,
    scheduler: str | None = None,
    n_workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Run ``jobs`` on a Dask cluster (a local one of processes unless ``scheduler`` names
    one), writing each result as it arrives. Returns timing and counts."""
    from distributed import Client, LocalCluster, as_completed

    done = finished_keys(results_dir) if resume else set()
    if not resume and results_dir.is_dir():
        for p in results_dir.glob("*.parquet"):
            p.unlink()
    todo = [j for j in jobs if j.key not in done]
    t0 = time.perf_counter()
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=n_workers or min(os.cpu_count() or 1, 4),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=30)
    try:
        futures = {client.submit(run_job, j, key=j.key, pure=False): j for j in todo}
        # the bar shows inside pfnav.progress.showing (the command line's, unless --quiet)
        with bar.task("filter runs", len(todo) if progress else 0, "runs") as done:
            for i, fut in enumerate(as_completed(list(futures)), start=1):
                job = futures[fut]
                write_result(results_dir, job, fut.result())
                done(i)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return {
        "jobs": len(jobs),
        "ran": len(todo),
        "skipped_finished": len(jobs) - len(todo),
        "wall_s": time.perf_counter() - t0,
    }


def run_serial(jobs: list[Job], results_dir: Path) -> float:
    """The same jobs in this process, one after another (for the timing comparison)."""
    t0 = time.perf_counter()
    with bar.task("filter runs", len(jobs), "runs") as done:
        for i, j in enumerate(jobs, start=1):
            with bar.showing(False):  # one bar for the runs, none inside each
                write_result(results_dir, j, run_job(j))
            done(i)
    return time.perf_counter() - t0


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
        "`÷ bound`: the position RMSE over all runs and times divided by the PCRLB's RMS over "
        "time. The PCRLB is that of a reference process (the filters' random-walk acceleration "
        "on this scenario's sensors, pfnav.evaluate.bound): a yardstick on the scenario's own "
        "drives, not a floor (their pulse profile has no density; a filter may come out under "
        "1). NEES: the mean over time of "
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


def write_study_outputs(
    out: Path,
    scenario: str,
    runs: int,
    outage: Outage,
    bound_runs: int | None = None,
    smooth: bool = False,
) -> tuple[list[dict], str]:
    """From the results on disk: ``bound.csv``, ``compare.csv``, ``compare.md``, figures;
    ``smooth``: the smoothing bound and the smoothers' table too."""
    from pfnav.evaluate.bound import pcrlb
    from pfnav.io.tables import write_csv
    from pfnav.report.figures import drift_distribution, rmse_over_time

    table = read_results(out / "results")
    cols = table.to_pydict()
    cfg = get_scenario(scenario).config()

    def keep(gnss_t, outage=outage):
        a, b = outage.window(float(gnss_t[0]))
        return ~((gnss_t >= a) & (gnss_t < b))

    bound = pcrlb(cfg, bound_runs or runs, keep, smoothing=smooth)
    write_csv(out / "bound.csv", bound)
    order = sorted(
        range(len(cols["run"])),
        key=lambda i: (cols["run"][i], cols["filter"][i], cols["particles"][i]),
    )
    with (out / "compare.csv").open("w") as fh:
        fh.write(",".join(ROW_KEYS) + "\n")
        for i in order:
            fh.write(",".join(str(cols[k][i]) for k in ROW_KEYS) + "\n")
    stats, md = summarise(table, bound, scenario)
    (out / "compare.md").write_text(md)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    rmse_over_time(cols, bound, fig_dir / "rmse_over_time.png", scenario)
    drift_distribution(cols, fig_dir / "drift_distribution.png", scenario)
    return stats, md
