"""``pfnav config``'s template leaves what a real log gives unset, so that the CHANGELOG's
workflow — ``pfnav config > my.toml``, edit the units — runs as a config with only the units."""

from __future__ import annotations

import json
import tomllib

import pytest
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.config import FROM_THE_LOG, PfnavConfig, Simulation3DConfig, dump_config, load_config
from pfnav.sim.drive3d import simulate_drive_3d, walking_config, write_drive_3d

runner = CliRunner()


def test_the_template_round_trips_with_the_log_values_unset(tmp_path):
    r = runner.invoke(app, ["config"])
    assert r.exit_code == 0, r.output
    path = tmp_path / "my.toml"
    path.write_text(r.output)
    cfg = load_config(path)
    # the same values as the defaults ...
    assert cfg == PfnavConfig()
    for sec, keys in FROM_THE_LOG.items():
        section = getattr(cfg, sec)
        # ... and none of the log's values set: each would override the log
        assert not set(keys) & section.model_fields_set, sec
        for key in keys:
            assert f"# {key} = " in r.output
    # validating the file prints it again as it was (a set value stays set)
    assert dump_config(cfg) == r.output
    path.write_text(r.output.replace("# acc_noise_density = 0.002", "acc_noise_density = 0.003"))
    again = load_config(path)
    assert "acc_noise_density" in again.model.model_fields_set
    assert "acc_noise_density" in again.strapdown.model_fields_set
    assert tomllib.loads(dump_config(again))["strapdown"]["acc_noise_density"] == 0.003


def _summary(out) -> dict:
    s = json.loads((out / "summary.json").read_text())
    for k in ("runtime_s", "real_time_factor", "inputs", "config"):
        s.pop(k, None)
    return s


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A simulated drive and a simulated walk (whose defaults differ from a car's: the
    lever arm's doubt), written as a user's logs."""
    out = {}
    for name, sim in (
        ("drive", Simulation3DConfig(duration_s=80.0)),
        ("walk", walking_config(duration_s=80.0)),
    ):
        d = tmp_path_factory.mktemp(name)
        write_drive_3d(simulate_drive_3d(sim, 4), d)
        out[name] = d
    return out


@pytest.mark.parametrize(
    "log, model", [("drive", "strapdown"), ("drive", "along-track"), ("walk", "strapdown")]
)
def test_a_run_from_the_edited_template_is_a_run_from_the_units_alone(tmp_path, logs, log, model):
    """The simulated IMU writes SI units: the template's own unit lines are the log's, so the
    template unedited is the units-only config (an empty one); both runs must agree to the
    last digit of every figure, and say the noise came from the log."""
    drive = logs[log]
    template = tmp_path / "my.toml"
    template.write_text(runner.invoke(app, ["config"]).output)
    units = tmp_path / "units.toml"
    units.write_text('[imu]\nacc_unit = "m/s^2"\ngyro_unit = "rad/s"\n')
    common = ["run", "--model", model, "--imu", drive / "imu.csv", "--gnss", drive / "gnss.pos"]
    common += ["--truth", drive / "truth.pos", "--outage", "40:10", "--no-figures", "--quiet"]
    sums = []
    for name, cfg in (("template", template), ("units", units)):
        out = tmp_path / name
        r = runner.invoke(app, [str(a) for a in common] + ["--config", str(cfg), "--out", str(out)])
        assert r.exit_code == 0, r.output
        sums.append(_summary(out))
    assert sums[0] == sums[1]
    s = sums[0]
    if model == "strapdown":
        assert s["imu_noise"]["acc_noise_density"]["source"] == "estimated from the log"
    else:
        assert s["model_settings"]["acc_noise_density"]["source"].startswith(
            "estimated from the log"
        )
    assert s["lever_arm"]["source"] == "not given: 0 ± σ"
