"""The bound, the comparison study, and Dask: local cluster, real scheduler and worker
processes, a worker killed mid-study."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.evaluate.bound import mixture_information
from pfnav.montecarlo import scenarios, study
from pfnav.montecarlo.scenarios import get_scenario

runner = CliRunner()


def test_mixture_information_is_below_the_gaussian_inlier():
    assert mixture_information(0.5, 0.0, 30.0) == pytest.approx(4.0)
    j = mixture_information(0.5, 0.05, 30.0)
    # the outliers carry almost nothing, so the information is close to (1 - ε)/σ²
    assert 0.9 * 4.0 < j < 4.0


def test_compare_end_to_end_and_resume(tmp_path):
    out = tmp_path / "cmp"
    args = [
        "compare",
        "--runs",
        "3",
        "--particles",
        "100",
        "--rbpf-particles",
        "10",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    lines = (out / "compare.csv").read_text().splitlines()
    assert lines[0] == ",".join(study.ROW_KEYS)
    assert len(lines) == 1 + 3 * 4
    keys = {tuple(ln.split(",")[1:4]) for ln in lines[1:]}
    assert len(keys) == 12
    md = (out / "compare.md").read_text()
    for name in ("ekf", "ukf", "pf N=100", "rbpf N=10"):
        assert f"| {name} |" in md
    bound = np.loadtxt(out / "bound.csv", delimiter=",", skiprows=1)
    assert bound.shape[1] == 3 and np.all(bound[1:, 1] > 0)
    for f in ("rmse_over_time.png", "drift_distribution.png"):
        assert (out / "figures" / f).stat().st_size > 10_000
    before = (out / "compare.csv").read_text()
    r = runner.invoke(app, args + ["--resume"])  # on Dask: reuses, starts no run
    assert r.exit_code == 0, r.output
    assert "reused 12 of 12 runs" in r.output and "0 filter runs" in r.output
    assert (out / "compare.csv").read_text() == before


def test_serial_and_dask_give_the_same_numbers(tmp_path):
    jobs = study.plan_jobs("large-scale-factor", 2, [50], [5])
    study.run_serial(jobs, tmp_path / "serial")
    # another study's run in the Dask folder: run_study neither deletes nor reads it
    other = study.plan_jobs("large-scale-factor", 1, [50], [5], outage=(30.0, 10.0))[0]
    foreign = study.write_result(tmp_path / "dask", other, {"run": 1, "filter": "ekf"})
    study.run_study(jobs, tmp_path / "dask", n_workers=2, progress=False)
    assert foreign.is_file()
    a = study.read_results(tmp_path / "serial", jobs).to_pydict()
    b = study.read_results(tmp_path / "dask", jobs).to_pydict()
    assert len(b["run"]) == len(jobs)
    ia = sorted(range(len(a["run"])), key=lambda i: (a["run"][i], a["filter"][i]))
    ib = sorted(range(len(b["run"])), key=lambda i: (b["run"][i], b["filter"][i]))
    for k in ("rmse_position_m", "drift_m", "coverage_95_position"):
        assert [a[k][i] for i in ia] == [b[k][i] for i in ib]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args: str) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("dask")
    return subprocess.Popen(
        [str(exe), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


@pytest.fixture()
def dask_cluster():
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    # the workers retry until the scheduler listens, and the client waits for both
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")]
    for _ in range(2):
        procs.append(
            _dask(
                "worker",
                address,
                "--nthreads",
                "1",
                "--nworkers",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
            )
        )
    from distributed import Client

    with Client(address, timeout=60) as c:
        c.wait_for_workers(2, timeout=90)
    yield address, procs
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def test_study_through_real_scheduler_survives_a_killed_worker(tmp_path, dask_cluster):
    address, procs = dask_cluster
    runs = 6
    jobs = study.plan_jobs("paper", runs, [3000], [20])
    res_dir = tmp_path / "results"
    outcome: dict = {}

    def go():
        try:
            outcome["info"] = study.run_study(jobs, res_dir, scheduler=address, progress=False)
        except Exception as e:  # pragma: no cover - reported below
            outcome["error"] = e

    th = threading.Thread(target=go)
    th.start()
    deadline = time.time() + 120
    while len(study.finished_keys(res_dir)) < 3 and time.time() < deadline:
        time.sleep(0.1)
    assert len(study.finished_keys(res_dir)) < len(jobs), "the study ended before the kill"
    os.killpg(procs[1].pid, signal.SIGKILL)  # a worker dies mid-study
    th.join(timeout=300)
    assert not th.is_alive() and "error" not in outcome, outcome
    keys = study.finished_keys(res_dir)
    assert keys == {j.key for j in jobs}
    assert not list(res_dir.glob(".*tmp"))
    table = study.read_results(res_dir, jobs).to_pydict()
    rows = list(zip(table["run"], table["filter"], table["particles"], strict=True))
    assert len(rows) == len(jobs) == len(set(rows))


def test_compare_smooth_reports_each_smoother_beside_the_smoothing_bound(tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "--runs", "2", "--particles", "100", "--rbpf-particles", "10"]
    r = runner.invoke(app, args + ["--serial", "--smooth", "--out", str(out)])
    assert r.exit_code == 0, r.output
    md = (out / "compare.md").read_text()
    table = md.split("## Smoothed")[1]
    rows = [ln for ln in table.splitlines() if ln.startswith("| ") and "filter" not in ln]
    assert [ln.split("|")[1].strip() for ln in rows] == ["ekf", "ukf", "pf N=100", "rbpf N=10"]
    with (out / "compare.csv").open() as fh:
        head = fh.readline().strip().split(",")
        data = [dict(zip(head, ln.strip().split(","), strict=True)) for ln in fh]
    bound = np.genfromtxt(out / "bound.csv", delimiter=",", names=True)
    b_s = np.sqrt(np.mean(bound["pcrlb_smoothed_position_m"] ** 2))
    for row in data:
        rmse, fwd = float(row["smoothed_rmse_position_m"]), float(row["rmse_position_m"])
        # a smoother is no better than its bound (its RMSE is a run's, the bound an
        # expectation over runs: 0.8 leaves room for two lucky drives) and, given the data
        # after each instant too, better than its forward pass — the Kalman smoothers on every
        # run (measured: 6-20 % better), the particle smoothers at N = 100 within their
        # Monte Carlo error of it (measured: 8 % better to 1.2 % worse; 5 % allowed)
        slack = 1.0 if row["filter"] in ("ekf", "ukf") else 1.05
        assert 0.8 * b_s < rmse < slack * fwd, row
        assert 0.5 < float(row["smoothed_coverage_95_position"]) <= 1.0


# the sequence, small (--rbpf-particles 5 keeps the RBPF's runs as quick as the rest)
SMALL = ["compare", "--scenario", "paper", "--runs", "2", "--particles", "50"]
SMALL += ["--rbpf-particles", "5", "--serial", "--quiet"]


def _compare(out: Path, *extra: str):
    return runner.invoke(app, [*SMALL, "--out", str(out), *extra])


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _said(r) -> str:
    return " ".join(r.output.split())  # the console wraps long paths


def _error(r) -> str:
    err = r.stderr if r.stderr_bytes is not None else r.output
    assert r.exit_code == 2 and "Traceback" not in err, r.output
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def _timeless_md(out: Path) -> list[str]:
    """compare.md to the digit, but for its last column, the run time (measured)."""
    lines = (out / "compare.md").read_text().splitlines()
    return [ln.rsplit("|", 2)[0] if ln.startswith("| ") else ln for ln in lines]


def _timeless_csv(out: Path) -> list[str]:
    """compare.csv to the digit, but for the run times (measured, not computed)."""
    t = {study.ROW_KEYS.index("runtime_s"), study.ROW_KEYS.index("smoother_runtime_s")}
    rows = (out / "compare.csv").read_text().splitlines()
    return [",".join(c for i, c in enumerate(ln.split(",")) if i not in t) for ln in rows]


def test_another_outage_is_refused_and_replacing_it_gives_the_fresh_table(tmp_path):
    """The issue's sequence: a study, then the same with another outage and --resume. The
    second is refused before any work (it would have reused the first one's runs and divided
    them by the new window's bound); with --replace it deletes them, reuses none, and prints
    the very table a fresh study of that outage prints in a new folder."""
    st, fresh = tmp_path / "st", tmp_path / "fresh"
    assert _compare(st).exit_code == 0
    before = _files(st)
    r = _compare(st, "--outage", "30:40", "--resume")
    assert _error(r) == (
        f"pfnav: error: {st / 'results'}: holds runs of another study (outage 60:20 s, not "
        "30:40 s); use another --out, or --replace to delete them"
    )
    assert _files(st) == before  # refused before any work: not a byte changed
    r = _compare(st, "--outage", "30:40", "--resume", "--replace")
    assert r.exit_code == 0, r.output
    assert f"reused 0 of 8 runs from {st / 'results'}" in _said(r)
    assert "deleted 8 earlier runs" in _said(r) and "8 filter runs" in _said(r)
    assert _compare(fresh, "--outage", "30:40").exit_code == 0
    assert (st / "bound.csv").read_text() == (fresh / "bound.csv").read_text()
    assert _timeless_md(st) == _timeless_md(fresh)
    assert _timeless_csv(st) == _timeless_csv(fresh)
    assert "| ÷ reference bound |" in (st / "compare.md").read_text()
    assert len(_timeless_csv(st)) == 9
    assert sorted(p.name for p in (st / "results").iterdir()) == sorted(
        p.name for p in (fresh / "results").iterdir()
    )


def test_resume_reuses_only_this_studys_runs_says_so_and_gives_the_fresh_table(tmp_path):
    """An interrupted study, resumed with more runs: it reuses the runs it has (and says
    how many), runs the rest, and prints a fresh study's table to the digit."""
    st, fresh = tmp_path / "st", tmp_path / "fresh"
    assert _compare(st).exit_code == 0
    # the same study again without --resume or --replace: refused, nothing touched
    before = _files(st)
    line = _error(_compare(st))
    assert line == (
        f"pfnav: error: {st / 'results'}: holds 8 runs of this same study already; --resume "
        "to reuse them, or --replace to delete them and run again"
    )
    assert _files(st) == before
    lost = next((st / "results").glob("paper_r0002_pf_*.parquet"))
    lost.unlink()  # as if the study had been stopped before this run
    kept = {p: p.read_bytes() for p in (st / "results").glob("*.parquet")}
    r = _compare(st, "--runs", "3", "--resume")
    assert r.exit_code == 0, r.output
    assert f"reused 7 of 12 runs from {st / 'results'}" in _said(r)
    assert "5 filter runs" in _said(r)
    assert all(p.read_bytes() == b for p, b in kept.items())  # reused, not rewritten
    assert _compare(fresh, "--runs", "3").exit_code == 0
    assert _timeless_md(st) == _timeless_md(fresh)
    assert _timeless_csv(st) == _timeless_csv(fresh)
    assert "Runs per filter: 3." in (st / "compare.md").read_text()
    ident = json.loads((st / "study.json").read_text())
    assert ident["runs"] == 3 and ident["outage_s"] == [60.0, 20.0]
    assert sorted(ident["jobs"]) == sorted(p.stem for p in (st / "results").glob("*.parquet"))


def test_replace_deletes_only_pfnav_results_and_runs_again(tmp_path):
    st = tmp_path / "st"
    assert _compare(st).exit_code == 0
    res = st / "results"
    runs = {p: p.stat().st_mtime_ns for p in res.glob("*.parquet")}
    # files of the user's in results/: a note, and a Parquet table that is not a pfnav result
    (res / "notes.txt").write_text("mine\n")
    pq.write_table(pa.table({"x": [1.0, 2.0]}), res / "mine.parquet")
    theirs = _files(res)
    theirs = {k: theirs[k] for k in ("notes.txt", "mine.parquet")}
    time.sleep(0.01)
    r = _compare(st, "--replace")
    assert r.exit_code == 0, r.output
    assert "deleted 8 earlier runs" in _said(r) and "8 filter runs" in _said(r)
    assert "reused" not in _said(r)
    assert all(p.stat().st_mtime_ns > t for p, t in runs.items())  # each run written anew
    after = _files(res)
    assert {k: after[k] for k in theirs} == theirs  # never deleted, read or counted
    assert len(_timeless_csv(st)) == 9
    # one of the results, edited by the user (read, a column added, saved: pfnav's metadata
    # is gone), lies where this study writes that job: refused with or without the options,
    # before any work, and never written over
    edited = next(res.glob("paper_r0001_ekf_*.parquet"))
    t = pq.read_table(edited)
    pq.write_table(
        t.replace_schema_metadata(None).append_column("my_note", pa.array(["x"])), edited
    )
    before = _files(st)
    for opts in ((), ("--resume",), ("--replace",), ("--resume", "--replace")):
        assert _error(_compare(st, *opts)).startswith(f"pfnav: error: {edited}: is not a result")
    assert _files(st) == before


def _fake_results(folder: Path, jobs: list[study.Job]) -> None:
    for j in jobs:  # a result's content does not matter to the folder's checks, its key does
        study.write_result(folder, j, {"run": j.run, "filter": j.filter})


@pytest.mark.parametrize(
    ("theirs", "why"),
    [
        (dict(scenario="heavy-tail-gps"), "scenario heavy-tail-gps, not paper"),
        (dict(outage=(20.0, 20.0)), "outage 20:20 s, not 30:40 s"),
        (dict(smooth=True), "with --smooth"),
        (dict(runs=3), "runs up to 3, not 1–2"),
        (dict(particles=[100]), "pf N=100, not among ekf, ukf, pf N=50, rbpf N=5"),
    ],
)
def test_another_studys_results_are_refused_naming_what_differs(tmp_path, theirs, why):
    mine = dict(scenario="paper", runs=2, particles=[50], rbpf_particles=[5])
    mine["outage"] = (30.0, 40.0)
    other = study.plan_jobs(**{**mine, **theirs})
    _fake_results(tmp_path, other)
    jobs = study.plan_jobs(**mine)
    for resume in (False, True):
        with pytest.raises(study.StudyClash) as e:
            study.plan_results(tmp_path, jobs, resume=resume)
        assert str(e.value) == (
            f"{tmp_path}: holds runs of another study ({why}); use another --out, or "
            "--replace to delete them"
        )
    # --replace: the runs both studies share are reused, the others deleted (by apply_plan)
    plan = study.plan_results(tmp_path, jobs, resume=True, replace=True)
    shared = {j.key for j in jobs} & {j.key for j in other}
    assert {j.key for j in plan.reuse} == shared
    assert {p.stem for p in plan.delete} == {j.key for j in other} - shared
    assert len(shared) == {"runs": 8, "particles": 6}.get(next(iter(theirs)), 0)


def test_results_of_an_earlier_pfnav_or_a_changed_scenario_are_another_studys(
    tmp_path, monkeypatch
):
    jobs = study.plan_jobs("paper", 1, [50], [5])
    # a result of pfnav before the key material: the old name and columns, no metadata
    old = tmp_path / "old"
    old.mkdir()
    pq.write_table(
        pa.table({k: [0] for k in ("scenario", "run", "filter", "particles")} | {
            "rmse_position_m": [1.0]}), old / "paper_r0001_ekf_n1.parquet"
    )  # fmt: skip
    with pytest.raises(study.StudyClash, match="results of an earlier pfnav, without their"):
        study.plan_results(old, jobs, resume=True)
    # the scenario's definition changed since the runs were made (a default would do the same)
    changed = tmp_path / "changed"
    sc = get_scenario("paper")
    monkeypatch.setitem(
        scenarios.SCENARIOS, "paper", replace(sc, overrides={"simulation.max_speed_mps": 12.0})
    )
    _fake_results(changed, study.plan_jobs("paper", 1, [50], [5]))
    monkeypatch.setitem(scenarios.SCENARIOS, "paper", sc)
    with pytest.raises(study.StudyClash, match="another configuration of scenario paper"):
        study.plan_results(changed, jobs, resume=True)
    # a file renamed as a job of this study, holding another job's material
    renamed = tmp_path / "renamed"
    _fake_results(renamed, jobs[:1])
    next(renamed.glob("*.parquet")).rename(renamed / f"{jobs[1].key}.parquet")
    with pytest.raises(study.StudyClash, match="does not hold the run its name says"):
        study.plan_results(renamed, jobs, resume=True)
    with pytest.raises(study.StudyClash, match="does not hold the run its name says"):
        study.read_results(renamed, jobs[1:2])


def test_a_jobs_key_changes_with_every_setting_that_changes_its_result(monkeypatch):
    base = study.Job("paper", 1, "pf", 50, (60.0, 20.0), False)
    assert re.fullmatch(r"paper_r0001_pf_n50_[0-9a-f]{8}", base.key)
    # the scenario's own outage, given or not, is the same job
    assert study.Job("paper", 1, "pf", 50).key == base.key
    other = {
        "scenario": "heavy-tail-gps",
        "run": 2,
        "filter": "rbpf",
        "particles": 51,
        "outage": (30.0, 40.0),
        "smooth": True,
    }
    assert set(other) == {f.name for f in fields(study.Job)}  # every field is varied
    keys = {base.key}
    for name, value in other.items():
        job = replace(base, **{name: value})
        assert job.key != base.key, name
        assert job.material[{"outage": "outage_s"}.get(name, name)] != base.material.get(
            {"outage": "outage_s"}.get(name, name)
        )
        keys.add(job.key)
    assert len(keys) == 1 + len(other)
    for a, b in [((60.0, 20.0), (60.0, 20.5)), ((60.0, 20.0), (60.5, 20.0))]:
        assert replace(base, outage=a).key != replace(base, outage=b).key
    # what the job runs with, beyond its fields: the scenario's settings, their defaults
    # (through the resolved configuration), the results format, pfnav's version
    sc = get_scenario("paper")
    for override in ({"filter.proposal": "prior"}, {"simulation.duration_s": 149.0}):
        monkeypatch.setitem(scenarios.SCENARIOS, "paper", replace(sc, overrides=override))
        assert replace(base).key != base.key, override
    # an override equal to the default resolves to the same configuration: the same job
    monkeypatch.setitem(
        scenarios.SCENARIOS, "paper", replace(sc, overrides={"simulation.duration_s": 150.0})
    )
    assert replace(base).key == base.key
    monkeypatch.setitem(scenarios.SCENARIOS, "paper", sc)
    monkeypatch.setattr(study, "RESULTS_FORMAT", study.RESULTS_FORMAT + 1)
    assert replace(base).key != base.key
    monkeypatch.undo()
    monkeypatch.setattr(study, "_pfnav_version", lambda: "9.9.9")
    assert replace(base).key != base.key
    # and the plan's jobs are all distinct, each hashing the configuration it runs with
    jobs = study.plan_jobs("paper", 3, [50, 100], [5], smooth=True)
    assert len({j.key for j in jobs}) == len(jobs) == 15
    for j in jobs + study.plan_jobs("heavy-tail-gps", 1, [50], [5]):
        assert j.material["config"] == j.config().model_dump(mode="json"), j.key
