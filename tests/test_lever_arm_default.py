"""A lever arm the config does not give is nobody's: 0 with a sigma that says so, carried in
the fixes, warned about in one line and recorded in ``summary.json``. Reference: a simulated
drive whose antenna sits 1 m above and 0.3 m ahead of the IMU (the simulator's default), its
truth the antenna's track."""

from __future__ import annotations

import json

import pytest
from cli_inprocess import pfnav_inprocess

from pfnav.config import Simulation3DConfig
from pfnav.sim.drive3d import simulate_drive_3d, write_drive_3d

# RTK-like fixes: a 1 m arm not modelled is 50 times their sigma
SIM = Simulation3DConfig(
    duration_s=120.0, gnss_white_sigma_m=0.02, gnss_gm_sigma_m=0.02, gnss_vel_sigma_mps=0.03
)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    d = tmp_path_factory.mktemp("lever")
    write_drive_3d(simulate_drive_3d(SIM, 2), d)
    return d


def _run(d, tmp, name, config_text: str | None) -> tuple[dict, str]:
    args = ["run", "--model", "strapdown"]
    args += ["--imu", str(d / "imu.csv"), "--gnss", str(d / "gnss.pos")]
    args += ["--truth", str(d / "truth.pos"), "--quiet", "--no-figures"]
    if config_text is not None:
        cfg = tmp / f"{name}.toml"
        cfg.write_text(config_text)
        args += ["--config", str(cfg)]
    # in this process: the warning line is the app's (OneErrorPath), on the run's stderr
    r = pfnav_inprocess(*args, "--out", tmp / name)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((tmp / name / "summary.json").read_text()), r.stderr


def test_a_lever_arm_not_given_is_zero_with_its_sigma_and_says_so(drive, tmp_path):
    s, err = _run(drive, tmp_path, "none", None)
    warn = [ln for ln in err.splitlines() if "lever_arm_frd_m not given" in ln]
    assert len(warn) == 1 and warn[0].startswith("pfnav: warning: "), err
    assert s["lever_arm"] == {
        "value_frd_m": [0.0, 0.0, 0.0],
        "sigma_m": 0.3,
        "source": "not given: 0 ± σ",
    }
    given, err = _run(drive, tmp_path, "given", (drive / "config.toml").read_text())
    assert "lever_arm_frd_m" not in err
    assert given["lever_arm"]["source"] == "config"
    assert given["lever_arm"]["value_frd_m"] == list(SIM.lever_arm_frd_m)
    # scored at the antenna's point (the truth is the antenna's, as a real log's RTK track),
    # a 1 m arm taken as 0 matters only through the attitude's error times the arm: the
    # fusion stays within a decimetre RMS of the truth (measured 0.077 m; the fixes' 2 cm
    # white plus 2 cm Gauss-Markov error alone would be ~0.03 m) ...
    assert s["rmse_position_m"] < 0.1, s["rmse_position_m"]
    # ... and given, the fusion is the RTK fixes' (cm: measured 0.040 m), which no doubt
    # replaces
    assert given["rmse_position_m"] < s["rmse_position_m"]
