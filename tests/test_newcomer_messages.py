"""The messages a newcomer meets in the first hour (#26): a configuration that is valid says
so in a line, a key one typo away gets "did you mean", a bad option value is blamed on the
option typed, and an accelerometer in g says the line a --config file needs."""

from __future__ import annotations

import numpy as np
from cli_inprocess import pfnav_inprocess as _pfnav  # the app in this process: its messages


def test_the_configuration_messages(tmp_path):
    good = tmp_path / "my.toml"
    good.write_text('[imu]\nacc_unit = "g"\n[strapdown]\nlever_arm_frd_m = [0.1, 0.0, -0.5]\n')
    r = _pfnav("config", good)
    assert r.returncode == 0
    assert r.stdout.strip().splitlines() == [
        f"{good}: valid; it sets 2 key(s): [imu] acc_unit, [strapdown] lever_arm_frd_m (the "
        "rest are the defaults: pfnav config FILE --full prints them all)"
    ]
    full = _pfnav("config", good, "--full")
    assert full.returncode == 0 and 'acc_unit = "g"' in full.stdout and len(full.stdout) > 2000
    typo = tmp_path / "typo.toml"
    typo.write_text('[imu]\nacc_unitt = "g"\n')
    r = _pfnav("config", typo)
    assert r.returncode == 2 or r.returncode == 1
    assert r.stderr.strip() == (
        f"pfnav: error: {typo}: imu.acc_unitt: unknown key; did you mean [imu] acc_unit? (got 'g')"
    )
    typo.write_text("[stapdown]\nnhc = true\n")
    assert "did you mean [strapdown]?" in _pfnav("config", typo).stderr
    typo.write_text("[imu]\nzzz = 1\n")
    assert "unknown key (got 1)" in _pfnav("config", typo).stderr  # nothing near: no guess


def test_a_bad_option_and_an_accelerometer_in_g(tmp_path):
    t = 1.4e9 + np.arange(2000) * 0.01
    rows = np.column_stack([t, np.zeros(2000), np.zeros(2000), -np.ones(2000),
                            np.zeros((2000, 3))])  # fmt: skip
    imu = tmp_path / "imu.csv"
    np.savetxt(imu, rows, delimiter=",", header="t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z",
               comments="", fmt="%.6f")  # fmt: skip
    gnss = tmp_path / "gnss.pos"
    gnss.write_text("% nothing\n")
    r = _pfnav("run", "--imu-format", "generic", "--imu", imu, "--gnss", gnss, "--out",
               tmp_path / "o")  # fmt: skip
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    assert r.stderr.startswith("pfnav: error: --imu-format generic: should be 'auto', ")
    assert "'generic-csv'" in r.stderr and r.stderr.strip().endswith("(imu.format)")
    from pfnav.io.records import ImuSamples
    from pfnav.io.tables import InputError
    from pfnav.io.validate import _check_sensor

    s = ImuSamples(t, rows[:, 1:4], rows[:, 4:7], source=imu)
    try:
        _check_sensor(s, True)
    except InputError as e:
        said = str(e)
    assert said.endswith('give the accelerometer\'s unit in a --config file, [imu] acc_unit = "g"')


def test_a_bad_value_in_the_file_is_the_files_and_gravity_removed_gets_no_unit(tmp_path):
    """A key an option also sets, but given badly in the file, blames the file (not the
    option that was not typed); an accelerometer with gravity removed (no steady direction)
    gets no unit to add — no unit would mend it."""
    from pfnav.config import ConfigError, load_config
    from pfnav.io.records import ImuSamples
    from pfnav.io.tables import InputError
    from pfnav.io.validate import _check_sensor

    f = tmp_path / "my.toml"
    f.write_text('[imu]\nformat = "generic"\n')
    try:
        load_config(f, {"gnss.format": "auto"}, {"imu.format": "--imu-format"})
    except ConfigError as e:
        said = str(e)
    assert said.startswith(f"{f}: imu.format: Input should be 'auto'")
    rng = np.random.default_rng(0)
    free = ImuSamples(np.arange(2000) * 0.01, rng.normal(0.0, 0.6, (2000, 3)),
                      rng.normal(0.0, 0.01, (2000, 3)), source=f)  # fmt: skip
    try:
        _check_sensor(free, True)
    except InputError as e:
        said = str(e)
    assert "a dead sensor, or the wrong [imu] acc_unit" in said and 'acc_unit = "g"' not in said


def test_a_real_key_outside_its_section_is_told_where_it_goes(tmp_path):
    """``particles = 10`` at the top of a file (or ``acc_unit`` under ``[filter]``) is a real
    key in the wrong place: the line names its section, not just "unknown key"."""
    import pytest

    from pfnav.config import ConfigError, load_config

    f = tmp_path / "c.toml"
    for text, said in (
        ("particles = 10\n", "particles: unknown key; particles is a key of [filter]: put it "
                             "under [filter] (got 10)"),
        ('[filter]\nacc_unit = "g"\n', "filter.acc_unit: unknown key; acc_unit is a key of "
                                       "[imu]: put it under [imu] (got 'g')"),
        ("[filter]\nparticels = 3\n", "did you mean [filter] particles?"),
    ):  # fmt: skip
        f.write_text(text)
        with pytest.raises(ConfigError) as e:
            load_config(f)
        assert said in str(e.value), str(e.value)
