"""The bound, the comparison study, and Dask: local cluster, real scheduler and worker
processes, a worker killed mid-study."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.evaluate.bound import mixture_information, pcrlb
from pfnav.montecarlo import study
from pfnav.montecarlo.scenarios import get_scenario

runner = CliRunner()


def test_mixture_information_is_below_the_gaussian_inlier():
    assert mixture_information(0.5, 0.0, 30.0) == pytest.approx(4.0)
    j = mixture_information(0.5, 0.05, 30.0)
    # the outliers carry almost nothing, so the information is close to (1 - ε)/σ²
    assert 0.9 * 4.0 < j < 4.0


def test_bound_lies_below_every_filter(tmp_path):
    """Each filter's RMSE over runs and time is above the bound's RMS. The bound is an
    expectation over drives, and a drive's error is dominated by its GNSS error, which wanders
    over 30 s — a 150 s drive holds only ~5 independent samples of it. On seeds 1–12 every
    filter happens to come out 8–15 % *below* the bound; on seeds 1–100 they are 5–13 % above
    (RBPF 1.05, PF 1.09, EKF 1.13), with a sampling error of ~3 %. So the test takes 100 runs
    and a 3 % margin."""
    runs = 100
    jobs = study.plan_jobs("paper", runs, [100], [20])
    study.run_study(jobs, tmp_path, n_workers=2, progress=False)
    table = study.read_results(tmp_path)
    sc = get_scenario("paper")

    def keep(gt):
        a, b = sc.outage.window(float(gt[0]))
        return ~((gt >= a) & (gt < b))

    bound = pcrlb(sc.config(), runs, keep)
    stats, md = study.summarise(table, bound, "paper")
    assert len(stats) == 4
    for row in stats:
        # and not far above it: a filter that lost the outage would be several times over
        assert 0.97 < row["ratio_to_bound"] < 1.2, (row["filter"], row["ratio_to_bound"])
    b = bound["pcrlb_position_m"]
    t = bound["t"]
    before, end = np.searchsorted(t, [59.9, 80.0])
    assert b[end] > 2 * b[before]  # the bound opens up in the outage
    assert b[before] < 2.1  # and before it is below the GNSS error (2.06 m)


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
    r = runner.invoke(app, args + ["--resume"])
    assert r.exit_code == 0, r.output
    assert "0 filter runs" in r.output and "12 kept from before" in r.output
    assert (out / "compare.csv").read_text() == before


def test_serial_and_dask_give_the_same_numbers(tmp_path):
    jobs = study.plan_jobs("large-scale-factor", 2, [50], [5])
    study.run_serial(jobs, tmp_path / "serial")
    study.run_study(jobs, tmp_path / "dask", n_workers=2, progress=False)
    a = study.read_results(tmp_path / "serial").to_pydict()
    b = study.read_results(tmp_path / "dask").to_pydict()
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
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")]
    time.sleep(2.0)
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
    table = study.read_results(res_dir).to_pydict()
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
