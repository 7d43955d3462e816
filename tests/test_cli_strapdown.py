"""``pfnav simulate/run --model strapdown`` end to end on a simulated 3-D drive, its outputs
read back, and its bad input: one line, exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.io.rtklib import read_rtklib_pos
from pfnav.report.figures3d import FIGURES_3D

runner = CliRunner()


def read_csv(path) -> dict[str, np.ndarray]:
    a = np.genfromtxt(path, delimiter=",", names=True)
    return {n: a[n] for n in a.dtype.names}


@pytest.fixture(scope="module")
def sim3d(tmp_path_factory):
    data = tmp_path_factory.mktemp("sim3d")
    r = runner.invoke(app, ["simulate", "--model", "strapdown", "--seed", "2", "--out", str(data)])
    assert r.exit_code == 0, r.output
    return data


def test_simulated_3d_drive_through_the_command_line(sim3d, tmp_path):
    out = tmp_path / "run"
    r = runner.invoke(
        app,
        [
            "run",
            "--config",  # the simulated drive's lever arm, as a user gives a log's
            str(sim3d / "config.toml"),
            "--model",
            "strapdown",
            "--filter",
            "rbpf",
            "--particles",
            "20",
            "--imu",
            str(sim3d / "imu.csv"),
            "--gnss",
            str(sim3d / "gnss.pos"),
            "--truth",
            str(sim3d / "truth.pos"),
            "--outage",
            "120:20",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == "strapdown" and summary["particles"] == 20
    # the simulated IMU sits level and straight in the vehicle: the estimated mount is near 0
    assert np.abs(summary["mount_rpy_deg"]).max() < 1.5
    (o,) = summary["outages"]
    # measured 3.3 m and 2.1 m RMS (the simulated starts' median drift: 2.9 m, CHANGELOG)
    assert o["drift_m"] < 6.0
    assert summary["rmse_position_m"] < 3.0
    sol = read_csv(out / "solution.csv")
    for col in ("lat", "lon", "h", "e", "n", "u", "n_std", "vel_n", "vel_n_std", "roll", "yaw"):
        assert col in sol
    for col in ("ba_x", "ba_x_std", "bg_z_dps", "bg_z_std_dps", "yaw_std"):
        assert col in sol
    # the consistency monitor: per aiding kind in the summary, over time in the solution
    cons = summary["consistency"]
    assert cons["gnss_pos_h"]["updates"] > 100 and "downweighted" in cons["gnss_pos_h"]
    assert cons["nhc"]["updates"] > 100
    assert summary["gnss_sigma_factor"]["position_h"]["median"] > 0
    assert summary["counts"]["gnss_downweighted"] == summary["gnss_downweighted"]
    for col in ("gnss_pos_h_sigma_scale", "gnss_vel_h_sigma_scale", "nhc_sigma_scale", "nis_pos"):
        assert col in sol
    assert np.all((sol["gnss_pos_h_sigma_scale"] >= 0.2) & (sol["gnss_pos_h_sigma_scale"] <= 5))
    # RTKLIB's reader takes the written solution back, velocities included
    pos = read_rtklib_pos(out / "solution.pos")
    assert len(pos) == sol["t"].size and pos.vel_enu_mps is not None
    np.testing.assert_allclose(pos.lat_deg, sol["lat"], atol=1e-8)
    np.testing.assert_allclose(pos.vel_enu_mps[:, 1], sol["vel_n"], atol=1e-4)
    layers = json.loads((out / "track.geojson").read_text())["features"]
    names = {f["properties"]["name"] for f in layers}
    assert {"GNSS fixes", "fused track", "outage 1"} <= names
    for name in FIGURES_3D:
        assert (out / "figures" / name).stat().st_size > 10_000


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--filter", "pf"], "--filter ekf or rbpf"),
        (["--model", "wheels"], "along-track or strapdown"),
        (["--particles", "0"], "at least 1"),
    ],
)
def test_strapdown_bad_options_give_one_line(sim3d, tmp_path, extra, message):
    args = ["run", "--model", "strapdown", "--imu", str(sim3d / "imu.csv")]
    args += ["--gnss", str(sim3d / "gnss.pos"), "--out", str(tmp_path / "o")]
    # a later --model wins in typer: put the bad one last
    r = runner.invoke(app, args + extra)
    assert r.exit_code == 2
    err = r.stderr if r.stderr_bytes is not None else r.output
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_strapdown_needs_an_imu_with_gyros(tmp_path):
    # a 1-D along-track CSV has no gyro: one line naming the file
    imu = tmp_path / "imu.csv"
    imu.write_text("t,acc_x\n0,0.1\n0.01,0.1\n")
    gnss = tmp_path / "gnss.csv"
    gnss.write_text("t,d\n0,0\n")
    r = runner.invoke(
        app,
        ["run", "--model", "strapdown", "--imu", str(imu), "--gnss", str(gnss)]
        + ["--out", str(tmp_path / "o")],
    )
    assert r.exit_code == 2
    err = r.stderr if r.stderr_bytes is not None else r.output
    assert str(imu) in err and len(err.strip().splitlines()) == 1


def _one_line(args) -> str:
    r = runner.invoke(app, [str(a) for a in args])
    err = r.stderr if r.stderr_bytes is not None else r.output
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, (r.exit_code, lines)
    return lines[0]


@pytest.mark.parametrize(
    "extra, names",
    [
        ([], "--particles"),  # the 3-D default, the EKF
        (["--filter", "ekf"], "--particles"),
        (["--filter", "ekf", "--seed", "1"], "--seed"),
        (["--seed", "1"], "--seed"),
        (["--filter", "rbpf", "--proposal", "prior"], "--proposal"),
    ],
)
def test_strapdown_options_the_filter_does_not_use(sim3d, tmp_path, extra, names):
    out = tmp_path / "o"
    args = ["run", "--imu", sim3d / "imu.csv", "--gnss", sim3d / "gnss.pos", "--out", out]
    if names == "--particles":
        extra = [*extra, "--particles", "20"]
    assert names in _one_line(args + extra)
    assert not out.exists()  # before any work


def test_from_and_to_count_from_the_first_imu_sample_in_run_and_allan(sim3d, tmp_path):
    """One origin for --from/--to in both commands: the first IMU sample. The fixes here
    start 8 s after it (their first 8 s removed), so an origin at the first fix would cut
    elsewhere."""
    lines = (sim3d / "gnss.pos").read_text().splitlines()
    rows = [i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("%")]
    gnss = tmp_path / "late.pos"
    gnss.write_text("\n".join([ln for i, ln in enumerate(lines) if i not in rows[:40]]) + "\n")
    imu = read_csv(sim3d / "imu.csv")
    rel = imu["t"] - imu["t"][0]
    inside = (rel >= 30.0) & (rel <= 110.0)
    run_out, allan_out = tmp_path / "run", tmp_path / "allan"
    args = ["run", "--model", "along-track", "--filter", "ekf", "--imu", sim3d / "imu.csv"]
    args += ["--gnss", gnss, "--from", "30", "--to", "110", "--out", run_out, "--no-figures"]
    args += ["--config", sim3d / "config.toml"]
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    s = json.loads((run_out / "summary.json").read_text())
    assert s["samples"]["imu"]["skipped"]["outside_span"] == int((~inside).sum())
    args = ["allan", "--imu", sim3d / "imu.csv", "--from", "30", "--to", "110", "--out", allan_out]
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    seg = json.loads((allan_out / "allan.json").read_text())["segment"]
    assert seg["from_s"] == pytest.approx(rel[inside][0], abs=1e-9)
    assert seg["to_s"] == pytest.approx(rel[inside][-1], abs=1e-9)
    for cmd in ("run", "allan"):
        h = " ".join(runner.invoke(app, [cmd, "--help"]).output.split())
        assert "after the first IMU sample" in h, cmd


def test_the_configurations_filter_is_the_3d_runs_too(sim3d, tmp_path):
    """``[filter] method`` chooses the 3-D filter as ``--filter`` does (it had chosen only
    the along-track one: a config asking for the bank ran the EKF); a 1-D filter there on a
    6-axis log runs the 1-D model, as ``--filter pf`` does, and says why."""
    cfg = tmp_path / "bank.toml"
    cfg.write_text((sim3d / "config.toml").read_text() + '\n[filter]\nmethod = "rbpf"\n'
                   "particles = 4\n")  # fmt: skip
    base = ["run", "--imu", str(sim3d / "imu.csv"), "--gnss", str(sim3d / "gnss.pos")]
    base += ["--to", "60"]
    # scored against its own fixes (as an RTK log's run is): the summary says so
    own = ["--truth", str(sim3d / "gnss.pos")]
    r = runner.invoke(app, [*base, *own, "--config", str(cfg), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["truth_is_fixes"] is True and "not a comparison" in r.output
    assert (s["model"], s["filter"], s["particles"]) == ("strapdown", "rbpf", 4)
    assert s["filter_reason"] == "[filter] method = 'rbpf'"
    # and the causal run (pfnav live's) takes it and says so too
    whole = ["run", "--imu", str(sim3d / "imu.csv"), "--gnss", str(sim3d / "gnss.pos")]
    r = runner.invoke(app, [*whole, "--config", str(cfg), "--live-start", "30", "--out",
                            str(tmp_path / "live")])  # fmt: skip
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert (s["filter"], s["filter_reason"]) == ("rbpf", "[filter] method = 'rbpf'")
    # --filter still wins over the file
    r = runner.invoke(app, [*base, "--config", str(cfg), "--filter", "ekf", "--out",
                            str(tmp_path / "b")])  # fmt: skip
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert (s["filter"], s["filter_reason"]) == ("ekf", "--filter ekf")
    cfg.write_text((sim3d / "config.toml").read_text() + '\n[filter]\nmethod = "ukf"\n')
    r = runner.invoke(app, [*base, "--config", str(cfg), "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert s["model"] == "along-track"
    assert s["model_reason"] == "[filter] method = 'ukf' runs the along-track model only"
    # and with --model strapdown it is one line, naming where it came from
    r = runner.invoke(app, [*base, "--config", str(cfg), "--model", "strapdown", "--out",
                            str(tmp_path / "d")])  # fmt: skip
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "not 'ukf' ([filter] method = 'ukf')" in r.output
