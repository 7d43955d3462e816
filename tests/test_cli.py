"""The command line end to end, and bad input: one clear line, exit status 2, no traceback."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_inprocess import pfnav_inprocess
from conftest import extrapolation_drift
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.report.figures import FIGURES

runner = CliRunner()


def pfnav(*args: str) -> subprocess.CompletedProcess:
    """Run the installed command in a real process, as a user would."""
    exe = shutil.which("pfnav", path=os.path.dirname(sys.executable)) or "pfnav"
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=300)


def test_simulate_run_end_to_end(tmp_path):
    data = tmp_path / "data"
    r = pfnav("simulate", "--seed", "2", "--duration", "45", "--out", str(data))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "run"
    r = pfnav(
        "run",
        "--imu",
        str(data / "imu.csv"),
        "--gnss",
        str(data / "gnss.csv"),
        "--truth",
        str(data / "truth.csv"),
        "--particles",
        "200",
        "--outage",
        "20:10",
        "--outage",
        "32:5",
        "--seed",
        "3",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    header = (out / "solution.csv").read_text().splitlines()[0]
    assert header == "t,d,d_std,v,v_std,a,a_std,b,b_std,S,S_std,ess,error_position_m"
    sol = np.loadtxt(out / "solution.csv", delimiter=",", skiprows=1)
    assert sol.shape[0] == 4501 and np.all(np.isfinite(sol))
    s = json.loads((out / "summary.json").read_text())
    for key in ("rmse_position_m", "rmse_velocity_mps", "coverage_95_position", "runtime_s"):
        assert key in s
    assert [o["start_s"] for o in s["outages"]] == [20.0, 32.0]
    assert set(s["outages"][0]) >= {"start_s", "length_s", "drift_m", "max_error_m", "recovery_s"}
    assert s["settings"]["filter"]["particles"] == 200
    assert s["samples"]["imu"]["read"] == 4501
    assert s["samples"]["gnss"]["removed_by_outage"] == 60  # 10 s + 5 s at 4 Hz
    for name in FIGURES:
        png = out / "figures" / name
        assert png.stat().st_size > 10_000, name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_prints_a_summary(tmp_path):
    r = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo")])
    assert r.exit_code == 0, r.output
    assert "outage 1: first fix + 60 s, for 20 s" in r.output and "drift" in r.output
    s = json.loads((tmp_path / "demo" / "summary.json").read_text())
    drift = s["outages"][0]["drift_m"]
    # the CHANGELOG's figure for this filter (N = 100, the 20 s outage at 60 s) is a median of
    # 3.15 m and a worst of 7.38 m over drives 1-20: one drive is held to that worst (the
    # demo's, drive 1 with the filter's seed 0, measured 1.64 m; over drives 1-20 with seed 0
    # the median is 3.31 m and the worst 7.68 m, so 7.38 m plus half a metre of seed-to-seed
    # spread at the tail)
    assert drift < 7.9, drift
    # and it is the library's run of the same drive: the command adds nothing but the files
    # (written with 10 significant digits and read back: 1e-8 m here)
    from pfnav.config import PfnavConfig
    from pfnav.evaluate.outages import Outage
    from pfnav.pipeline.run import fuse_simulated

    ref = fuse_simulated(PfnavConfig(), 1, [Outage(60.0, 20.0)]).summary["outages"][0]
    assert drift == pytest.approx(ref["drift_m"], abs=1e-6)


def test_config_prints_every_parameter_with_unit_and_round_trips(tmp_path):
    r = runner.invoke(app, ["config"])
    assert r.exit_code == 0
    text = r.output
    assert "[model]" in text and "[filter]" in text and "[m/s^2/sqrt(Hz)]" in text
    f = tmp_path / "c.toml"
    f.write_text(text)
    r2 = runner.invoke(app, ["config", str(f), "--full"])  # the whole configuration it gives
    assert r2.exit_code == 0 and r2.output == text
    r3 = runner.invoke(app, ["config", str(f)])  # without --full: one line, valid
    assert r3.exit_code == 0 and r3.output.startswith(f"{f}: valid; it sets ")


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.fixture()
def good(tmp_path, short_drive_files):
    return short_drive_files, tmp_path


def run_bad(imu, gnss, out, *extra, real: bool = False):
    """A run that must end as one line on stderr and exit status 2: in this process (the
    app's own error path, OneErrorPath), or with ``real`` in a process of the installed
    command, whose exit status and whole stderr are the interpreter's."""
    run = pfnav if real else pfnav_inprocess
    r = run("run", "--imu", str(imu), "--gnss", str(gnss), "--out", str(out), *extra)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("pfnav: error: "), r.stderr
    return lines[0]


def test_missing_column(good):
    files, tmp = good
    imu = _write(tmp / "imu.csv", "t,acc_y\n0,0.1\n0.01,0.1\n")
    # the one bad input run as a real process: its exit status and its stderr as a whole
    msg = run_bad(imu, files / "gnss.csv", tmp / "o", real=True)
    assert "imu.csv, line 1: missing column 'acc_x'" in msg


def test_time_going_backwards_and_repeating(good):
    files, tmp = good
    imu = _write(tmp / "imu.csv", "t,acc_x\n0,0.1\n0.01,0.1\n0.005,0.1\n")
    assert "imu.csv, line 4: time t = 0.005 s goes backwards" in run_bad(
        imu, files / "gnss.csv", tmp / "o"
    )
    gnss = _write(tmp / "gnss.csv", "t,d\n0.2,0\n0.2,0.1\n")
    assert "gnss.csv, line 3: time t = 0.2 s repeats" in run_bad(files / "imu.csv", gnss, tmp / "o")


def test_not_a_number_and_wrong_width(good):
    files, tmp = good
    imu = _write(tmp / "imu.csv", "t,acc_x\n0,0.1\n0.01,abc\n")
    assert "imu.csv, line 3: 'abc' in column 'acc_x' is not a number" in run_bad(
        imu, files / "gnss.csv", tmp / "o"
    )
    imu = _write(tmp / "imu.csv", "t,acc_x\n0,0.1\n0.01\n")
    assert "imu.csv, line 3: 1 fields where the header has 2" in run_bad(
        imu, files / "gnss.csv", tmp / "o"
    )


def test_empty_gnss_file(good):
    files, tmp = good
    gnss = _write(tmp / "gnss.csv", "t,d\n")
    assert "gnss.csv: no data rows" in run_bad(files / "imu.csv", gnss, tmp / "o")
    gnss = _write(tmp / "empty.csv", "")
    assert "empty.csv: the file is empty" in run_bad(files / "imu.csv", gnss, tmp / "o")


def test_outage_outside_the_data_and_bad_particles(good):
    files, tmp = good
    msg = run_bad(files / "imu.csv", files / "gnss.csv", tmp / "o", "--outage", "35:20")
    assert "--outage 35:20" in msg and "beyond the data" in msg
    msg = run_bad(files / "imu.csv", files / "gnss.csv", tmp / "o", "--outage", "abc")
    assert "START:LENGTH" in msg
    msg = run_bad(files / "imu.csv", files / "gnss.csv", tmp / "o", "--particles", "0")
    assert "at least 1" in msg


def test_bad_config(good):
    files, tmp = good
    cfg = _write(tmp / "c.toml", "[filter]\nparticels = 10\n")
    assert "c.toml: filter.particels: unknown key" in run_bad(
        files / "imu.csv", files / "gnss.csv", tmp / "o", "--config", str(cfg)
    )
    cfg = _write(tmp / "c.toml", "[filter]\nresampler = 'best'\n")
    assert "filter.resampler" in run_bad(
        files / "imu.csv", files / "gnss.csv", tmp / "o", "--config", str(cfg)
    )
    cfg = _write(tmp / "c.toml", "[filter\n")
    assert "not valid TOML" in run_bad(
        files / "imu.csv", files / "gnss.csv", tmp / "o", "--config", str(cfg)
    )
    assert "no such file" in run_bad(
        files / "imu.csv", files / "gnss.csv", tmp / "o", "--config", str(tmp / "none.toml")
    )


def test_nan_rows_are_skipped_counted_and_reported(good):
    files, tmp = good
    lines = (files / "imu.csv").read_text().splitlines()
    for i in (100, 200, 300):
        t = lines[i].split(",")[0]
        lines[i] = f"{t},nan"
    imu = _write(tmp / "imu.csv", "\n".join(lines) + "\n")
    glines = (files / "gnss.csv").read_text().splitlines()
    glines[10] = glines[10].split(",")[0] + ",inf"
    gnss = _write(tmp / "gnss.csv", "\n".join(glines) + "\n")
    out = tmp / "o"
    r = pfnav_inprocess("run", "--imu", imu, "--gnss", gnss, "--out", out, "--no-figures")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["samples"]["imu"]["skipped"] == {"nonfinite_value": 3}
    assert s["samples"]["imu"]["read"] == len(lines) - 1
    assert s["samples"]["imu"]["used"] == len(lines) - 4
    assert s["samples"]["gnss"]["skipped"]["nonfinite_value"] == 1


@pytest.mark.parametrize("method", ["rbpf", "ekf", "ukf"])
def test_every_filter_writes_the_same_outputs(short_drive_files, short_drive, tmp_path, method):
    d = short_drive_files
    out = tmp_path / method
    r = runner.invoke(
        app,
        [
            "run",
            "--imu",
            str(d / "imu.csv"),
            "--gnss",
            str(d / "gnss.csv"),
            "--truth",
            str(d / "truth.csv"),
            "--filter",
            method,
            *(["--particles", "20"] if method == "rbpf" else []),  # a Kalman filter has none
            "--outage",
            "20:10",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    header = (out / "solution.csv").read_text().splitlines()[0]
    assert header == "t,d,d_std,v,v_std,a,a_std,b,b_std,S,S_std,ess,error_position_m"
    s = json.loads((out / "summary.json").read_text())
    # the drift against the one of going on at the true speed of the window's start (13.8 m
    # here; measured: RBPF 8.3, EKF 8.7, UKF 8.8 m)
    base = extrapolation_drift(short_drive.truth, short_drive.gnss_t[0] + 20.0, 10.0)
    assert s["filter"] == method and s["outages"][0]["drift_m"] < 0.75 * base, base
    assert all((out / "figures" / f).stat().st_size > 10_000 for f in FIGURES)


def test_version_and_the_units_that_rich_used_to_eat(short_drive_files, tmp_path):
    from importlib.metadata import version

    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output.strip() == f"pfnav {version('pfnav')}", r.output
    # "[s]", "[m]" are units, not markup: they must reach the reader, in help and tables
    r = runner.invoke(app, ["run", "--help"])
    assert "START:LENGTH [s] from the first fix" in " ".join(r.output.split()), r.output
    assert "RTKLIB" in r.output and "acc_x" in r.output  # every input kind, not one CSV
    d = short_drive_files
    args = ["run", "--imu", d / "imu.csv", "--gnss", d / "gnss.csv", "--truth", d / "truth.csv"]
    r = runner.invoke(app, [str(a) for a in args + ["--no-figures", "--out", tmp_path / "o"]])
    assert r.exit_code == 0, r.output
    assert "RMSE position, along-track [m]" in r.output, r.output
    assert "RMSE velocity, along-track [m/s]" in r.output, r.output


def _req(d, **kw):
    from pfnav.pipeline.types import RunRequest

    return RunRequest(d / "imu.csv", d / "gnss.csv", d / "truth.csv", **kw)


def test_smoothing_at_a_large_n_is_refused_before_the_log_is_read(
    short_drive_files, tmp_path, monkeypatch
):
    """The memory check before any work counts the smoother's records: on a 40 s log and a
    machine of 4 GiB, 200 000 particles fit (0.1 GiB) but their smoother's records do not
    (9 GiB: 8·N bytes a sample of ancestors, 40·N a fix)."""
    from pfnav.config import PfnavConfig
    from pfnav.pipeline import resources, run

    monkeypatch.setattr(resources, "machine_memory_bytes", lambda: 4.0 * 2**30)

    def no_read(*a, **k):
        raise AssertionError("the log was read before the check")

    monkeypatch.setattr(run, "read_run", no_read)
    d, out = short_drive_files, tmp_path / "o"
    args = ["run", "--imu", d / "imu.csv", "--gnss", d / "gnss.csv", "--out", out]
    r = runner.invoke(app, [str(a) for a in args + ["--particles", "200000", "--smooth"]])
    err = r.stderr if r.stderr_bytes is not None else r.output
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, lines
    assert "memory" in lines[0] and "smoother" in lines[0] and "GiB" in lines[0], lines[0]
    assert not out.exists()  # before any work: not even the output folder
    cfg = PfnavConfig().model_copy(
        update={"filter": PfnavConfig().filter.model_copy(update={"particles": 200_000})}
    )
    resources.check_run_resources(cfg, _req(d))  # without --smooth the same N passes
    with pytest.raises(resources.InputError, match="smoother"):
        resources.check_run_resources(cfg, _req(d, smooth=True))


@pytest.mark.parametrize("method", ["pf", "rbpf", "ekf"])
def test_the_memory_figure_is_what_the_filter_and_smoother_allocate(short_drive, method):
    """The figure the check uses against the peak of numpy's allocations (tracemalloc counts
    what is asked of the allocator, touched or not, which is what a MemoryError is about)
    over a run and its smoother: within 0.8–2 of it (measured 0.9–1.5 at N = 500 and
    5000), with and without smoothing."""
    import tracemalloc

    from pfnav.config import PfnavConfig
    from pfnav.models.along_track import AlongTrackModel
    from pfnav.pipeline.filtering import build_filter
    from pfnav.pipeline.resources import along_track_bytes

    # the RBPF's particles each carry a Kalman filter (its smoother replays up to 16 lines):
    # 300 of them hold the same proportion as the others' 1000 at a quarter of the time
    sim, n = short_drive, (300 if method == "rbpf" else 1000)
    cfg = PfnavConfig()
    cfg = cfg.model_copy(update={"filter": cfg.filter.model_copy(update={"method": method})})

    def go(smooth: bool, samples: int | None = None) -> None:
        model = AlongTrackModel.from_config(cfg.model)
        filt = build_filter(cfg, model, 0.0, 10.0, n, smooth=smooth)
        imu_t, acc, gnss_t, gnss_d = sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d
        if samples is not None:  # the first samples and the fixes among them
            imu_t, acc = imu_t[:samples], acc[:samples]
            gnss_t, gnss_d = gnss_t[gnss_t <= imu_t[-1]], gnss_d[gnss_t <= imu_t[-1]]
        var = np.full(gnss_t.size, 1.0)
        filt.process(imu_t, acc, gnss_t, gnss_d, var, (10.0, 20.0, 30.0))
        if smooth:
            filt.smoothed()

    # compiled (or loaded) before the count, on the log's first 300 samples (3 s, a dozen
    # fixes): the peaks counted after it are those counted after a warm-up on the whole log
    # (measured: the same to 0.1 kB in 0.7-35 MB), and the runs counted are the whole log's
    go(True, 300)
    for smooth in (False, True):
        tracemalloc.start()
        go(smooth)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        f, s = along_track_bytes(method, n, 3, sim.imu_t.size, sim.gnss_t.size, smooth)
        assert 0.8 * peak <= f + s <= 2.0 * peak, (smooth, peak, f + s)


@pytest.mark.parametrize(
    "extra, names",
    [
        (["--filter", "ekf", "--particles", "50"], "--particles"),
        (["--filter", "ukf", "--particles", "50"], "--particles"),
        (["--filter", "ekf", "--seed", "3"], "--seed"),
        (["--filter", "ukf", "--seed", "3"], "--seed"),
        (["--filter", "rbpf", "--proposal", "prior"], "--proposal"),
        (["--filter", "ekf", "--proposal", "prior"], "--proposal"),
        (["--filter", "kalman"], "pf, rbpf, ekf or ukf"),
    ],
)
def test_options_the_filter_does_not_use_are_one_line(short_drive_files, tmp_path, extra, names):
    d, out = short_drive_files, tmp_path / "o"
    args = ["run", "--imu", d / "imu.csv", "--gnss", d / "gnss.csv", "--out", out, *extra]
    r = runner.invoke(app, [str(a) for a in args])
    err = r.stderr if r.stderr_bytes is not None else r.output
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and names in lines[0], lines
    assert "kind must be" not in lines[0] and not out.exists()


def test_seed_goes_with_a_kalman_filter_only_to_seed_the_degradation(short_drive_files):
    from pfnav.config import PfnavConfig
    from pfnav.pipeline.run import check_filter_options
    from pfnav.pipeline.types import GnssDegrade

    cfg, d = PfnavConfig(), short_drive_files
    for model in ("along-track", "strapdown"):
        for method in ("ekf", "ukf") if model == "along-track" else ("ekf",):
            opts = {"method": method, "filter_options": ("--seed",)}
            check_filter_options(cfg, _req(d, degrade=GnssDegrade(2.0), **opts), model)
            with pytest.raises(Exception, match="--gnss-degrade"):
                check_filter_options(cfg, _req(d, **opts), model)
        # the particle filters take both
        for method in ("pf", "rbpf") if model == "along-track" else ("rbpf",):
            opts = {"method": method, "filter_options": ("--seed", "--particles")}
            check_filter_options(cfg, _req(d, **opts), model)
    check_filter_options(cfg, _req(d, method="pf", filter_options=("--proposal",)), "along-track")
    with pytest.raises(Exception, match="--proposal"):
        check_filter_options(cfg, _req(d, filter_options=("--proposal",)), "strapdown")
