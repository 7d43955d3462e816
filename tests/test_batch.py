"""``pfnav batch`` (#25): a fleet of logs — simulated drives, a degraded copy, the real walk
with outage windows, a broken log — on a local Dask cluster of two workers, against each
log's own ``pfnav run``."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
from cli_inprocess import pfnav_inprocess as _pfnav  # the command in this process, from cwd
from conftest import require_data

ROOT = Path(__file__).resolve().parents[1]


def _cut_copy(d: Path, imu: Path, pos: Path, cfg: Path, span: tuple[float, float]) -> None:
    """A real log cut to ``span`` [s from its first IMU sample] into folder ``d``: the IMU
    as pfnav's generic CSV (GPS seconds, SI units, as its reader read it), the RTKLIB
    fixes' lines inside the span, and the log's config with the IMU read as that CSV."""
    from pfnav.config import load_config
    from pfnav.io.fixes import read_fixes
    from pfnav.io.imu_logs import read_imu_log

    d.mkdir()
    c = load_config(cfg)
    s, _ = read_imu_log(imu, c.imu)
    a, b = s.t[0] + span[0], s.t[0] + span[1]
    k = (s.t >= a) & (s.t <= b)
    cols = np.column_stack([s.t[k], s.f_m_s2[k], s.w_rad_s[k]])
    np.savetxt(d / "imu.csv", cols, delimiter=",", fmt="%.17g",
               header="t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z", comments="")  # fmt: skip
    fx = read_fixes(pos, "auto")
    lines = pos.read_text().splitlines()
    keep = {int(n) for n, t in zip(fx.lines, fx.t, strict=True) if a <= t <= b}
    body = [ln for i, ln in enumerate(lines, 1) if ln.startswith("%") or i in keep]
    (d / "gnss.pos").write_text("\n".join(body) + "\n")
    # the config's sections but its [imu], which said how the original was written
    parts = re.split(r"(?m)^(?=\[)", cfg.read_text())
    rest = [p for p in parts if p.startswith("[") and not p.startswith("[imu]")]
    (d / "config.toml").write_text('[imu]\nformat = "generic-csv"\n\n' + "".join(rest))


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """The fleet's folder and manifest, ten logs: two simulated along-track drives (120 s),
    a copy of the second with every other fix deleted, a simulated 3-D city drive; the walk
    (its RTK fixes, windows at 25 s and 55 s), a cut of it (20–110 s) and a copy with every
    other fix deleted; two cuts of the car's drive (0–150 s, 300–450 s); and a log whose IMU
    file is no IMU log."""
    d = tmp_path_factory.mktemp("fleet")
    for seed in (1, 2):
        r = _pfnav("simulate", "--out", d / f"sim{seed}", "--seed", seed, "--duration", 120)
        assert r.returncode == 0, r.stderr
    r = _pfnav("simulate", "--grade", "consumer", "--trajectory", "city", "--duration", 120,
               "--seed", 3, "--out", d / "city")  # fmt: skip
    assert r.returncode == 0, r.stderr
    fixes = (d / "sim2" / "gnss.csv").read_text().splitlines()
    (d / "sparse").mkdir()
    (d / "sparse" / "gnss.csv").write_text("\n".join(fixes[:1] + fixes[1::2]) + "\n")
    (d / "bad.csv").write_text("no,imu,here\n1,2,3\n")
    walk = require_data("walk0827/imu_1730.csv").parent
    drive = require_data("drive0708/imu_1934.csv").parent
    wcfg, dcfg = ROOT / "examples" / "walk0827.toml", ROOT / "examples" / "drive0708.toml"
    _cut_copy(d / "walk-cut", walk / "imu_1730.csv", walk / "gnss_1730_sf.pos", wcfg, (20, 110))
    for name, span in (("drive-a", (0, 150)), ("drive-b", (300, 450))):
        _cut_copy(d / name, drive / "imu_1934.csv", drive / "gnss_1934_sf.pos", dcfg, span)
    pos = (walk / "gnss_1730_sf.pos").read_text().splitlines()
    head = [ln for ln in pos if ln.startswith("%")]
    (d / "walk-sparse.pos").write_text(
        "\n".join(head + [ln for ln in pos if not ln.startswith("%")][::2]) + "\n"
    )
    rows = [
        "name,imu,gnss,truth,config,outage",
        "sim1,sim1/imu.csv,sim1/gnss.csv,sim1/truth.csv,,40:20",
        "sim2,sim2/imu.csv,sim2/gnss.csv,sim2/truth.csv,,40:20 80:10",
        "sparse,sim2/imu.csv,sparse/gnss.csv,sim2/truth.csv,,40:20",
        f"walk,{walk}/imu_1730.csv,{walk}/gnss_1730_sf.pos,{walk}/gnss_1730_sf.pos,"
        f"{wcfg},25:15 55:15",
        "broken,bad.csv,sim1/gnss.csv,,,",
        "city,city/imu.csv,city/gnss.pos,city/truth.pos,city/config.toml,60:15",
        "walk-cut,walk-cut/imu.csv,walk-cut/gnss.pos,walk-cut/gnss.pos,walk-cut/config.toml,30:15",
        f"walk-sparse,{walk}/imu_1730.csv,walk-sparse.pos,{walk}/gnss_1730_sf.pos,{wcfg},25:15",
        "drive-a,drive-a/imu.csv,drive-a/gnss.pos,drive-a/gnss.pos,drive-a/config.toml,60:20",
        "drive-b,drive-b/imu.csv,drive-b/gnss.pos,drive-b/gnss.pos,drive-b/config.toml,60:20",
    ]
    (d / "fleet.csv").write_text("\n".join(rows) + "\n")
    return d


@pytest.fixture(scope="module")
def first_batch(fleet):
    r = _pfnav("batch", "fleet.csv", "--out", "out", "--workers", 2, "--quiet", cwd=fleet)
    rows = list(csv.DictReader(open(fleet / "out" / "batch.csv")))
    return r, rows


def test_every_log_is_one_row_and_a_bad_one_its_error(first_batch):
    """One row per log in the manifest's order; the broken log is its one line (the file
    and the cause) and the others ran; the batch exits 1 because one failed."""
    r, rows = first_batch
    assert r.returncode == 1, r.stderr
    names = ["sim1", "sim2", "sparse", "walk", "broken", "city", "walk-cut", "walk-sparse",
             "drive-a", "drive-b"]  # fmt: skip
    assert [x["name"] for x in rows] == names
    status = {x["name"]: x["status"] for x in rows}
    assert status == {n: "error" if n == "broken" else "ok" for n in names}, rows
    broken = rows[4]["error"]
    assert "bad.csv" in broken and "IMU" in broken and "\n" not in broken
    walk = rows[3]
    assert walk["model"] == "strapdown" and len(walk["drift_m"].split()) == 2
    assert len(rows[1]["drift_m"].split()) == 2  # sim2's two windows
    # every log that ran covers honestly (the two known to fall short: below)
    for x in rows:
        if x["status"] == "ok" and x["name"] not in UNDER_COVERED:
            assert 0.85 <= float(x["coverage_95_position"]) <= 1.0, x


# the fleet's two logs whose 95 % region covers less (seeded runs: the same figure every
# time): the walk with every other fix (0.81; inside its window 0.24 against a 4.4 m
# drift: the walker's along-path error outgrows the filter's σ when the fixes are 2 Hz) and
# the 1-D PF's 120 s drive seed 1 (0.845)
UNDER_COVERED = ("walk-sparse", "sim1")


@pytest.mark.xfail(strict=True, reason="known defect: under-covered (UNDER_COVERED)")
@pytest.mark.parametrize("name", UNDER_COVERED)
def test_the_fleets_under_covered_logs(first_batch, name):
    _, rows = first_batch
    row = next(x for x in rows if x["name"] == name)
    assert 0.85 <= float(row["coverage_95_position"]) <= 1.0


def test_a_logs_row_is_its_own_pfnav_run(fleet, first_batch, tmp_path):
    """The batch runs each log through ``pfnav run`` itself: sim2's figures equal a direct
    run's (seeded: to the last digit), and the walk's folder is a run's whole folder."""
    _, rows = first_batch
    r = _pfnav("run", "--imu", fleet / "sim2/imu.csv", "--gnss", fleet / "sim2/gnss.csv",
               "--truth", fleet / "sim2/truth.csv", "--outage", "40:20", "--outage", "80:10",
               "--no-figures", "--quiet", "--out", tmp_path / "direct")  # fmt: skip
    assert r.returncode == 0, r.stderr
    direct = json.loads((tmp_path / "direct" / "summary.json").read_text())
    row = rows[1]
    assert float(row["rmse_position_m"]) == direct["rmse_position_m"]
    assert float(row["coverage_95_position"]) == direct["coverage_95_position"]
    walk = fleet / "out" / "logs" / "walk"
    assert {"solution.csv", "summary.json", "solution.pos", "batch-key.json"} <= {
        p.name for p in walk.iterdir()
    }
    md = (fleet / "out" / "batch.md").read_text()
    assert "## The fleet's distribution" in md and "| RMSE position [m] | 9 |" in md


def test_a_second_batch_runs_only_what_changed(fleet, first_batch):
    """Run again: every finished log is reused (its inputs and settings unchanged) and only
    the failed one runs; change one log's fixes and that log alone runs again."""
    # one worker: the worker count is no part of a log's key, and one or two logs run here
    r = _pfnav("batch", "fleet.csv", "--out", "out", "--workers", 1, "--quiet", cwd=fleet)
    assert r.returncode == 1
    rows = {x["name"]: x for x in csv.DictReader(open(fleet / "out" / "batch.csv"))}
    assert [rows[n]["status"] for n in rows if n != "broken"] == ["reused"] * 9
    assert "2 run" not in r.stdout and "1 run, 9 reused" in r.stdout
    g = fleet / "sparse" / "gnss.csv"
    g.write_text("\n".join(g.read_text().splitlines()[:-1]) + "\n")  # one fix fewer
    r = _pfnav("batch", "fleet.csv", "--out", "out", "--workers", 1, "--quiet", cwd=fleet)
    rows = {x["name"]: x for x in csv.DictReader(open(fleet / "out" / "batch.csv"))}
    assert rows["sparse"]["status"] == "ok" and rows["sim2"]["status"] == "reused"
    assert "2 run, 8 reused" in r.stdout


def test_a_bad_manifest_is_one_line(tmp_path):
    """A name that repeats, a missing column, an outage that does not parse: one line each,
    exit 2, before any log runs."""
    cases = {
        "repeat": "name,imu,gnss,truth,config,outage\na,x.csv,y.csv,,,\na,x.csv,y.csv,,,\n",
        "column": "name,imu,gnss\na,x.csv,y.csv\n",
        "outage": "name,imu,gnss,truth,config,outage\na,x.csv,y.csv,,,10\n",
        "toml outage": '[[log]]\nname = "a"\nimu = "x.csv"\ngnss = "y.csv"\noutage = 10\n',
    }
    for name, text in cases.items():
        m = tmp_path / (f"{name}.toml" if name.startswith("toml") else f"{name}.csv")
        m.write_text(text)
        r = _pfnav("batch", m, "--out", tmp_path / f"out_{name}")
        assert r.returncode == 2, (name, r.stdout, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and str(m) in lines[0], (name, lines)
        # the row: the repeat on line 3, the bad outage on line 2, the TOML's log 1
        row = {"repeat": "line 3", "outage": "line 2", "toml outage": "log 1"}.get(name)
        assert row is None or row in lines[0], (name, lines)


def test_a_toml_manifest_is_the_same_fleet(tmp_path):
    """The same manifest as TOML, ``outage`` a list."""
    from pfnav.fleet.manifest import read_manifest

    (tmp_path / "f.toml").write_text(
        '[[log]]\nname = "a"\nimu = "i.csv"\ngnss = "g.csv"\noutage = ["10:5", "30:5"]\n'
        '[[log]]\nname = "b"\nimu = "j.csv"\ngnss = "h.pos"\ntruth = "t.pos"\n'
    )
    (tmp_path / "f.csv").write_text(
        "name,imu,gnss,truth,config,outage\na,i.csv,g.csv,,,10:5 30:5\nb,j.csv,h.pos,t.pos,,\n"
    )
    a, b = read_manifest(tmp_path / "f.toml"), read_manifest(tmp_path / "f.csv")
    strip = [(x.name, x.imu, x.gnss, x.truth, x.config, x.outages) for x in a]
    assert strip == [(x.name, x.imu, x.gnss, x.truth, x.config, x.outages) for x in b]
    assert a[0].imu == tmp_path / "i.csv" and a[0].outages == ["10:5", "30:5"]


def test_two_logs_of_the_same_files_are_two_runs_and_a_hand_made_run_is_not_reused(tmp_path):
    """Two logs naming the same files are two runs, each in its own folder; a run made by
    hand into a log's folder since (other windows: other figures) is not taken for the
    batch's: that log runs again, the other is reused."""
    r = _pfnav("simulate", "--out", tmp_path / "sim", "--seed", 3, "--duration", 120)
    assert r.returncode == 0, r.stderr
    (tmp_path / "fleet.csv").write_text(
        "name,imu,gnss,truth,config,outage\n"
        "a,sim/imu.csv,sim/gnss.csv,sim/truth.csv,,40:20\n"
        "b,sim/imu.csv,sim/gnss.csv,sim/truth.csv,,40:20\n"
    )
    r = _pfnav("batch", "fleet.csv", "--out", "out", "--workers", 2, "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {x["name"]: x for x in csv.DictReader(open(tmp_path / "out" / "batch.csv"))}
    assert rows["a"]["status"] == rows["b"]["status"] == "ok"
    assert rows["a"]["rmse_position_m"] == rows["b"]["rmse_position_m"]
    for name in "ab":
        assert (tmp_path / "out" / "logs" / name / "summary.json").is_file()
    r = _pfnav("run", "--imu", tmp_path / "sim/imu.csv", "--gnss", tmp_path / "sim/gnss.csv",
               "--truth", tmp_path / "sim/truth.csv", "--outage", "10:50", "--no-figures",
               "--quiet", "--out", tmp_path / "out/logs/a")  # fmt: skip
    assert r.returncode == 0, r.stderr
    # one worker: one log runs again (the worker count is no part of its key)
    r = _pfnav("batch", "fleet.csv", "--out", "out", "--workers", 1, "--quiet", cwd=tmp_path)
    again = {x["name"]: x for x in csv.DictReader(open(tmp_path / "out" / "batch.csv"))}
    assert again["a"]["status"] == "ok" and again["b"]["status"] == "reused"
    assert again["a"]["rmse_position_m"] == rows["a"]["rmse_position_m"]
