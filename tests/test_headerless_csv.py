"""A generic IMU CSV without a header: its first line is a row, its first seven columns are
t, specific force x/y/z and angular rate x/y/z in that order (walk0827's imu_1730_sf.csv,
the upstream tool's own timed file). Read as the same table with a header is; a clock that
counts Unix-style seconds is named in the one line that refuses it."""

from __future__ import annotations

import json

import numpy as np
from conftest import require_data
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.config import ImuConfig
from pfnav.io.imu_logs import detect_imu_format, read_imu_log
from pfnav.io.tables import read_table

runner = CliRunner()
COLS = ("t", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
UNIX_GPST = ImuConfig(acc_unit="g", csv_time_origin_gpst_s=-315964800.0)


def _rows(n: int = 50, extra: int = 2) -> np.ndarray:
    rng = np.random.default_rng(5)
    a = rng.normal(size=(n, 7 + extra))
    a[:, 0] = 1.4e9 + 0.01 * np.arange(n)
    return a


def test_a_headerless_table_reads_as_the_same_table_with_its_header(tmp_path):
    a = _rows()
    body = "\n".join(",".join(repr(float(v)) for v in r) for r in a) + "\n"
    head = ",".join(COLS + ("m1", "m2")) + "\n"
    (tmp_path / "with.csv").write_text(head + body)
    (tmp_path / "without.csv").write_text(body)
    # the row-by-row reader too: a blank line sends a file there
    (tmp_path / "blank.csv").write_text(body.replace("\n", "\n\n", 1))
    ref = read_table(tmp_path / "with.csv", COLS)
    for name in ("without.csv", "blank.csv"):
        tab = read_table(tmp_path / name, COLS, headerless=True)
        for c in COLS:
            np.testing.assert_array_equal(tab[c], ref[c])
        assert tab.rows_read == ref.rows_read == 50
    # line numbers are the editor's: the first row is line 1
    lines = read_table(tmp_path / "without.csv", COLS, headerless=True).line_numbers
    np.testing.assert_array_equal(lines, np.arange(1, 51))
    assert read_table(tmp_path / "blank.csv", COLS, headerless=True).line_numbers[1] == 3
    # a short row is named against the first row, as a header's would be
    lines = body.splitlines()
    lines[7] = ",".join(lines[7].split(",")[:5])
    (tmp_path / "short.csv").write_text("\n".join(lines) + "\n")
    r = runner.invoke(app, ["run", "--imu", str(tmp_path / "short.csv"), "--gnss",
                            str(tmp_path / "with.csv"), "--out", str(tmp_path / "o")])  # fmt: skip
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "short.csv, line 8: 5 fields where the first row has 9" in r.output
    # found by its content: a first line of at least seven numbers and no .tag beside it
    assert detect_imu_format(tmp_path / "without.csv") == "generic-csv"


def test_walk0827s_timed_file_is_read_and_its_unix_clock_named(tmp_path):
    sf = require_data("walk0827/imu_1730_sf.csv")
    pos = require_data("walk0827/gnss_1730_sf.pos")
    s, _ = read_imu_log(sf, UNIX_GPST)
    assert len(s) == 20455  # the data's README: 20,455 lines, every one a sample
    # the same walk as the counter-timed log: the same samples' times to the counter's
    # 6 ms period and a little (the two time bases differ by 6-12 ms over the walk)
    tagged, _ = read_imu_log(
        require_data("walk0827/imu_1730.csv"), ImuConfig(acc_unit="g", gyro_unit="deg/s")
    )
    assert len(tagged) == len(s)
    assert np.max(np.abs(tagged.t - s.t)) < 0.015
    # and the same gravity while it stands (the first 10 s): a unit or an axis read wrong
    # would move this by metres per second squared
    still = s.t < s.t[0] + 10.0
    np.testing.assert_allclose(
        s.f_m_s2[still].mean(axis=0), tagged.f_m_s2[still].mean(axis=0), atol=0.02
    )
    # given only its unit, the clock is refused in one line that says what to write
    cfg = tmp_path / "g.toml"
    cfg.write_text('[imu]\nacc_unit = "g"\n')
    args = ["run", "--config", str(cfg), "--imu", str(sf), "--gnss", str(pos)]
    r = runner.invoke(app, [*args, "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "[imu] csv_time_origin_gpst_s = -315964800.0" in r.output
    # with it the walk runs on the default filter, and beats its 2 m fixes
    cfg.write_text('[imu]\nacc_unit = "g"\ncsv_time_origin_gpst_s = -315964800.0\n')
    out = tmp_path / "run"
    more = ["--truth", str(pos), "--gnss-degrade", "2", "--seed", "1", "--outage", "60:15"]
    r = runner.invoke(app, [*args, *more, "--out", str(out)])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == "strapdown"
    assert summary["rmse_position_m"] < 0.5 * summary["rmse_gnss_only_m"], summary


def test_a_counter_timed_log_without_its_tag_is_not_taken_for_one(tmp_path):
    """drive0708's IMU log copied without its .tag: seven numbers a line, but its first
    column (a specific force) does not count on as a time, so it is no generic CSV without a
    header, and the line says the tag is missing (it had read as "time goes backwards")."""
    import shutil

    log = tmp_path / "imu_1934.csv"
    shutil.copy(require_data("drive0708/imu_1934.csv"), log)
    pos = require_data("drive0708/gnss_1934_sf.pos")
    r = runner.invoke(app, ["run", "--imu", str(log), "--gnss", str(pos), "--out",
                            str(tmp_path / "o")])  # fmt: skip
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "no imu_1934.csv.tag beside it); name it with --imu-format" in r.output


def test_a_generic_csv_through_a_pipe_is_read_once(tmp_path):
    """A pipe named as the generic CSV is read once, header and all (the header test must not
    open it twice: the second open waited for a writer that had gone)."""
    import os
    import threading

    fifo = tmp_path / "imu.pipe"
    os.mkfifo(fifo)
    rows = _rows(30, extra=0)
    text = ",".join(COLS) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows)

    def feed():
        with open(fifo, "w") as fh:
            fh.write(text + "\n")

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    got: dict = {}
    reader = threading.Thread(
        target=lambda: got.update(s=read_imu_log(fifo, ImuConfig(format="generic-csv"))[0]),
        daemon=True,
    )
    reader.start()
    reader.join(timeout=20)
    assert not reader.is_alive(), "the reader waits on the pipe"
    np.testing.assert_array_equal(got["s"].t, rows[:, 0])
