"""The real drive through ``pfnav run``: logs in, the along-track reduction, every output out.
(Its accuracy is what the real-logs issue still has to reach; here: that it runs as a user
would run it, reports what it estimated and read, and rejects bad options in one line.)"""

from __future__ import annotations

import json
from pathlib import Path

from conftest import drive0708_mount_error_deg, require_data
from typer.testing import CliRunner

from pfnav.cli import app

runner = CliRunner()
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "drive0708.toml"
WINDOWS = ["60:20", "90:20", "230:20", "290:20", "460:20"]


def test_drive0708_end_to_end(tmp_path):
    imu = require_data("drive0708/imu_1934.csv")
    pos = require_data("drive0708/gnss_1934_sf.pos")
    args = [
        "run",
        "--config",
        str(EXAMPLE),
        "--imu",
        str(imu),
        "--gnss",
        str(pos),
        "--truth",
        str(pos),
        "--model",
        "along-track",
        "--filter",
        "rbpf",
        "--particles",
        "20",
        "--gnss-degrade",
        "2",
        "--seed",
        "1",
        "--out",
        str(tmp_path),
    ]
    for w in WINDOWS:
        args += ["--outage", w]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [o["start_s"] for o in s["outages"]] == [60, 90, 230, 290, 460]
    assert s["samples"]["imu"]["read"] == 54860
    # Q <= 2 keeps the 8 float epochs; the log starts 3.4 s after the first fix
    assert s["samples"]["gnss"]["skipped"] == {"before_first_imu_sample": 13}
    assert abs(s["imu_time_base"]["counter_fit_residual_s"] - 0.0046) < 0.0005
    # the mount, axes and all, near upstream's: 4.9 deg off, as the 1-D model takes the
    # forward axis that explains d|v|/dt, fitted outside the windows (1.1 deg of yaw from the
    # fit that saw them; Wahba's whole-rotation fit, the 3-D model's, is 1.6 deg off)
    assert drive0708_mount_error_deg(s["mount_rpy_deg"]) < 5.5
    assert s["gnss_degrade"] == {"sigma_m": 2.0, "tau_s": 0.0, "seed": 1}
    assert s["truth_is_fixes"] is False  # the same file, but degraded fixes were fed
    assert (tmp_path / "solution.csv").stat().st_size > 1_000_000
    header = (tmp_path / "solution.csv").read_text().splitlines()[0]
    # the distance along the fixes' track (what is mapped and scored) and its σ, then the map
    assert header.endswith(
        ",ess,d_track,d_track_std,lat,lon,h,error_position_m,error_position_std_m"
    )
    for f in ("solution.parquet", "solution.pos", "track.geojson", "track.kml"):
        assert (tmp_path / f).stat().st_size > 10_000, f
    geo = json.loads((tmp_path / "track.geojson").read_text())
    assert sum(f["properties"]["outage"] for f in geo["features"]) == 5
    assert (tmp_path / "figures" / "fig4_outage.png").exists()


def test_bad_degrade_and_undetectable_imu(tmp_path, short_drive_files):
    d = short_drive_files
    r = runner.invoke(
        app,
        [
            "run",
            "--imu",
            str(d / "imu.csv"),
            "--gnss",
            str(d / "gnss.csv"),
            "--gnss-degrade",
            "two",
            "--out",
            str(tmp_path),
        ],
    )
    assert r.exit_code == 2 and "--gnss-degrade 'two'" in r.output
    log = tmp_path / "log.csv"
    # six numbers: not a generic CSV without its header (t and six channels), and no .tag
    log.write_text("0.1,0.2,1.0,0,0,10\n")
    r = runner.invoke(
        app, ["run", "--imu", str(log), "--gnss", str(d / "gnss.csv"), "--out", str(tmp_path / "o")]
    )
    assert r.exit_code == 2 and "cannot tell the IMU format" in r.output


def test_drive0708_strapdown_ekf_bridges_the_outages():
    # the 3-D error-state EKF on the RTK fixes, the five windows; the mount, the IMU's
    # time offset and the axes from the data
    import numpy as np

    from pfnav.config import load_config
    from pfnav.evaluate.outages import Outage
    from pfnav.pipeline.filtering import run_ins
    from pfnav.pipeline.score import horizontal_error, score_outages
    from pfnav.pipeline.start_strapdown import read_logs_3d

    imu = require_data("drive0708/imu_1934.csv")
    pos = require_data("drive0708/gnss_1934_sf.pos")
    cfg = load_config(EXAMPLE)
    t, w, f, fixes, info = read_logs_3d(cfg, imu, pos)
    assert drive0708_mount_error_deg(info["mount_rpy_deg"]) < 2.0
    # the fixes report their velocities 0.128 s after their positions (from the fixes alone)
    lag = info["imu_time_base"]["gnss_velocity_lag"]
    assert lag["estimated"] and abs(lag["lag_s"] - 0.128) < 0.01, lag
    # the tags' clock against the course rate at the time the velocities describe: -0.259 s
    # (upstream's README found -0.11 s against the velocities as reported; so did pfnav
    # before it read the lag: -0.131 s, and -0.131 - 0.128 = -0.259)
    assert abs(info["imu_time_base"]["residual_offset"]["offset_s"] + 0.26) < 0.03
    outages = [Outage(float(s.split(":")[0]), 20.0) for s in WINDOWS]
    drifts = {}
    for nhc in (True, False):
        c = cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update={"nhc": nhc})})
        sol = run_ins(c, t, w, f, fixes, "ekf", outages)
        err = horizontal_error(sol, fixes.t, fixes.llh)
        drifts[nhc] = [m["drift_m"] for m in score_outages(sol, err, outages, float(fixes.t[0]))]
    # CHANGELOG: 2.4, 0.5, 0.9, 2.0, 2.3 m (median 2.0, worst 2.4; 2.3 and 3.0 before #23; peer
    # EKF with its constraint:
    # 11.7 m median, 58.9 m worst); the constraint is what makes it (median 19.4 m without).
    # (Before the fixes' velocity lag was read, 2.2, 0.5, 1.0, 2.0, 1.4 m on these five
    # windows; over 28 windows the lag leaves the median and lowers the mean and the 90th
    # percentile: benchmarks/drive0708_3d.py --sweep)
    assert np.median(drifts[True]) < 3.0, drifts
    assert max(drifts[True]) < 3.6, drifts
    assert np.median(drifts[True]) < 0.3 * np.median(drifts[False]), drifts


def test_drive0708_strapdown_rbpf_through_the_command_line(tmp_path):
    imu = require_data("drive0708/imu_1934.csv")
    pos = require_data("drive0708/gnss_1934_sf.pos")
    out = tmp_path / "rbpf"
    args = ["run", "--model", "strapdown", "--filter", "rbpf", "--particles", "20"]
    args += ["--config", str(EXAMPLE), "--imu", str(imu), "--gnss", str(pos), "--truth", str(pos)]
    args += ["--gnss-degrade", "2", "--seed", "1", "--out", str(out), "--no-figures"]
    for w in WINDOWS:
        args += ["--outage", w]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    drifts = sorted(o["drift_m"] for o in s["outages"])
    # an MTi-G-like GPS (2 m sigma), 20 particles, seed 1: 1.6, 0.7, 1.1, 7.6, 2.6 m (the
    # CHANGELOG's EKF and 200-particle RBPF: median 1.7, worst 5.4)
    assert len(drifts) == 5 and drifts[2] < 2.5 and drifts[-1] < 10.0, drifts
    assert s["gnss_degrade"]["sigma_m"] == 2.0
    # the mount as estimated from the data, near upstream's (0, -6.8, +5.35) deg
    assert drive0708_mount_error_deg(s["mount_rpy_deg"]) < 2.0
    assert (out / "solution.pos").exists() and (out / "track.kml").exists()
