"""pfnav replaces or removes only what pfnav wrote (``pfnav-manifest.json``, with hashes); a
file in the way of an output is one line and exit 2 before any work; an input is never
written over. Every command that writes: run, demo, compare, allan, simulate, report."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.io.outdir import MANIFEST, OutputClash, plan_output, read_manifest
from pfnav.io.tables import write_csv

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_error_line(r) -> str:
    """The one line a refused command prints, with exit status 2."""
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert lines[0].startswith("pfnav: error: "), r.output
    return lines[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path → bytes)."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def user_files(folder: Path, *names: str) -> dict[str, bytes]:
    """The user's own files at outputs' names, each with its own content."""
    for n in names:
        (folder / n).parent.mkdir(parents=True, exist_ok=True)
        (folder / n).write_bytes(f"the user's own {n}\n".encode())
    return {n: (folder / n).read_bytes() for n in names}


@pytest.fixture
def no_work(monkeypatch):
    """Every command's first piece of work, replaced by a trap: a refusal must come first."""
    import pfnav.io.imu_logs
    import pfnav.montecarlo.study
    import pfnav.pipeline.run
    import pfnav.report.html
    import pfnav.sim.drive1d
    import pfnav.sim.drive3d

    def trap(*a, **k):
        raise AssertionError("work began before the output folder was checked")

    for mod, name in [
        (pfnav.pipeline.run, "read_run"),
        (pfnav.sim.drive1d, "simulate"),
        (pfnav.sim.drive3d, "simulate_drive_3d"),
        (pfnav.montecarlo.study, "plan_jobs"),
        (pfnav.io.imu_logs, "read_imu_log"),
        (pfnav.report.html, "render_report"),
    ]:
        monkeypatch.setattr(mod, name, trap)


def run_args(sim: Path, out: Path, *extra) -> list:
    base = ["run", "--imu", sim / "imu.csv", "--gnss", sim / "gnss.csv", "--truth"]
    return [*base, sim / "truth.csv", "--filter", "ekf", "--quiet", "--out", out, *extra]


def manifest_matches_the_folder(out: Path) -> dict:
    """The manifest lists the files pfnav wrote there, each with its file's own hash."""
    files = read_manifest(out)
    for rel, entry in files.items():
        data = (out / rel).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["sha256"], rel
        assert entry["bytes"] == len(data) and entry["command"].startswith("pfnav "), entry
    return files


# --- the module, on its own ------------------------------------------------------------


def test_a_planned_file_is_replaced_only_while_it_is_pfnav_s_unchanged(tmp_path):
    od = plan_output(tmp_path, "run", ["a.txt", "figures/b.png"])
    od.write_text("a.txt", "first\n")
    with od.staging("figures") as tmp:  # a writer that picks its own names in a folder
        (tmp / "b.png").write_bytes(b"png")
    assert sorted(read_manifest(tmp_path)) == ["a.txt", "figures/b.png"]
    with pytest.raises(RuntimeError, match="not planned"), od.staging("figures") as tmp:
        (tmp / "unplanned.png").write_bytes(b"png")
    assert not (tmp_path / "figures" / "unplanned.png").exists()
    # temporaries moved into place or removed, none left
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.png", "figures", MANIFEST]
    od = plan_output(tmp_path, "run", ["a.txt"])  # pfnav's and unchanged: free
    od.write_text("a.txt", "second\n")
    assert (tmp_path / "a.txt").read_text() == "second\n"
    (tmp_path / "a.txt").write_text("edited by hand\n")
    with pytest.raises(OutputClash, match=r"a.txt: pfnav wrote it, but it was changed since"):
        plan_output(tmp_path, "run", ["a.txt"])
    (tmp_path / "c.txt").write_text("mine\n")
    with pytest.raises(OutputClash, match=r"c.txt: exists and was not written by pfnav"):
        plan_output(tmp_path, "run", ["c.txt"])
    # an unplanned write is pfnav's own bug, never a silent overwrite
    with pytest.raises(RuntimeError, match="not planned"):
        od.write_text("c.txt", "x")
    assert (tmp_path / "c.txt").read_text() == "mine\n"
    assert (tmp_path / "a.txt").read_text() == "edited by hand\n"
    # a file that turns up at a planned path while the work runs is not written over either
    od = plan_output(tmp_path, "run", ["d.txt"])
    (tmp_path / "d.txt").write_text("saved meanwhile\n")
    with pytest.raises(OutputClash, match=r"d.txt: appeared during the run"):
        od.write_text("d.txt", "pfnav's\n")
    assert (tmp_path / "d.txt").read_text() == "saved meanwhile\n"


def test_stale_files_go_only_if_pfnav_s_unchanged_and_not_an_input(tmp_path):
    fam = ["a", "b", "c", "d"]
    od = plan_output(tmp_path, "run", fam)
    for n in fam:
        od.write_text(n, n)
    (tmp_path / "b").write_text("edited")
    od = plan_output(tmp_path, "run", ["a"], inputs=[tmp_path / "d"], family=fam)
    od.write_text("a", "a2")
    assert od.remove_stale() == ["c"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != MANIFEST) == ["a", "b", "d"]
    assert (tmp_path / "b").read_text() == "edited"
    # the edited file is the user's now; the input stays pfnav's, unchanged
    assert sorted(manifest_matches_the_folder(tmp_path)) == ["a", "d"]


def test_a_manifest_that_is_not_pfnav_s_a_folder_in_the_way_and_an_input(tmp_path):
    (tmp_path / MANIFEST).write_text("[1, 2]")
    with pytest.raises(OutputClash, match="not a manifest pfnav wrote"):
        plan_output(tmp_path, "run", ["a"])
    (tmp_path / MANIFEST).unlink()
    (tmp_path / "figures").write_text("a file where a folder goes")
    with pytest.raises(OutputClash, match=r"figures: exists and is not a folder"):
        plan_output(tmp_path, "run", ["figures/x.png"])
    (tmp_path / "x.csv").mkdir()
    with pytest.raises(OutputClash, match=r"x.csv: is a folder"):
        plan_output(tmp_path, "run", ["x.csv"])
    od = plan_output(tmp_path, "run", ["y.csv"])
    od.write_text("y.csv", "pfnav's own")
    # even pfnav's own file is not written over while it is one of the inputs
    with pytest.raises(OutputClash, match=r"y.csv: an input of this run"):
        plan_output(tmp_path, "run", ["y.csv"], inputs=[tmp_path / "sub" / ".." / "y.csv"])


# --- run -------------------------------------------------------------------------------


def test_run_into_a_folder_of_the_user_s_files_refuses_before_any_work(
    tmp_path, short_drive_files, monkeypatch, no_work
):
    monkeypatch.chdir(tmp_path)
    mine = user_files(tmp_path, "report.html", "track.kml", "figures/track.png")
    r = invoke(*run_args(short_drive_files, Path("."), "--report"))
    line = one_error_line(r)
    assert "exists and was not written by pfnav (no pfnav-manifest.json here)" in line
    assert "choose another --out" in line
    assert "figures/track.png" in line and "report.html" in line and "track.kml" in line
    assert snapshot(tmp_path) == mine  # byte for byte, and nothing written beside them


def test_the_user_s_report_survives_runs_that_do_not_write_one(tmp_path, short_drive_files):
    mine = user_files(tmp_path, "report.html", "notes.txt")
    for extra in (["--smooth"], ["--no-figures"]):
        r = invoke(*run_args(short_drive_files, tmp_path, *extra))
        assert r.exit_code == 0, r.output
        assert {n: (tmp_path / n).read_bytes() for n in mine} == mine
    assert "report.html" not in read_manifest(tmp_path)


def test_inputs_named_like_outputs_are_never_written_over(tmp_path, short_drive_files, no_work):
    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(short_drive_files / "gnss.csv", out / "fixes.csv")  # a pfnav CSV
    before = snapshot(out)
    args = run_args(short_drive_files, out)
    args[args.index("--gnss") + 1] = out / "fixes.csv"
    line = one_error_line(invoke(*args))
    assert f"{out / 'fixes.csv'}: an input of this run" in line, line
    assert snapshot(out) == before
    # a truth pfnav wrote itself (its manifest lists it, unchanged): still an input
    od = plan_output(out, "run", ["solution.pos"])
    od.write_text("solution.pos", "% program   : pfnav\n")
    before = snapshot(out)
    args = run_args(short_drive_files, out)
    args[args.index("--truth") + 1] = out / "solution.pos"
    line = one_error_line(invoke(*args))
    assert "solution.pos: an input of this run" in line, line
    assert snapshot(out) == before


def test_a_second_run_replaces_the_first_and_removes_what_it_does_not_write(
    tmp_path, short_drive_files
):
    out = tmp_path / "run"
    r = invoke(*run_args(short_drive_files, out, "--smooth", "--report"))
    assert r.exit_code == 0, r.output
    first = manifest_matches_the_folder(out)
    assert {"solution_smoothed.csv", "report.html", "figures/fig1_posterior.png"} <= set(first)
    summary = (out / "summary.json").read_text()
    r = invoke(*run_args(short_drive_files, out, "--no-figures", "--outage", "10:5"))
    assert r.exit_code == 0, r.output
    files = manifest_matches_the_folder(out)
    left = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert left == set(files) | {MANIFEST}
    assert set(files) == {
        "fixes.csv", "solution.csv", "solution.parquet", "summary.json", "posterior.npz"
    }  # fmt: skip
    assert (out / "summary.json").read_text() != summary  # replaced: the new run's outage
    assert json.loads((out / "summary.json").read_text())["outages"][0]["start_s"] == 10


def test_a_file_of_pfnav_s_the_user_edited_is_a_clash(tmp_path, short_drive_files):
    out = tmp_path / "run"
    r = invoke(*run_args(short_drive_files, out, "--smooth", "--no-figures"))
    assert r.exit_code == 0, r.output
    with (out / "solution.csv").open("a") as fh:
        fh.write("# my note\n")
    edited = (out / "solution.csv").read_bytes()
    r = invoke(*run_args(short_drive_files, out, "--smooth", "--no-figures"))
    line = one_error_line(r)
    assert f"{out / 'solution.csv'}: pfnav wrote it, but it was changed since" in line
    assert (out / "solution.csv").read_bytes() == edited
    # an edited file this run does not write is not removed (it is the user's now)
    (out / "solution.csv").unlink()
    (out / "solution_smoothed.csv").write_text("my smoothed copy\n")
    r = invoke(*run_args(short_drive_files, out, "--no-figures"))
    assert r.exit_code == 0, r.output
    assert (out / "solution_smoothed.csv").read_text() == "my smoothed copy\n"
    assert not (out / "solution_smoothed.parquet").exists()  # pfnav's, unchanged: gone
    assert "solution_smoothed.csv" not in manifest_matches_the_folder(out)


# --- report ----------------------------------------------------------------------------


def test_report_writes_into_a_run_folder_but_not_over_the_user_s_page(
    tmp_path, short_drive_files, monkeypatch
):
    out = tmp_path / "run"
    r = invoke(*run_args(short_drive_files, out, "--no-figures"))
    assert r.exit_code == 0, r.output
    r = invoke("report", out)
    assert r.exit_code == 0, r.output
    page = (out / "report.html").read_bytes()
    assert read_manifest(out)["report.html"]["sha256"] == hashlib.sha256(page).hexdigest()
    r = invoke("report", out)  # its own page: replaced
    assert r.exit_code == 0, r.output
    mine = user_files(out, "report.html")
    import pfnav.report.html

    monkeypatch.setattr(pfnav.report.html, "render_report", lambda *a: pytest.fail("drawn"))
    line = one_error_line(invoke("report", out))
    assert f"{out / 'report.html'}: pfnav wrote it, but it was changed since" in line
    assert (out / "report.html").read_bytes() == mine["report.html"]
    # a copy of the run without its manifest: the page there is nobody pfnav knows
    other = tmp_path / "copy"
    shutil.copytree(out, other, ignore=shutil.ignore_patterns(MANIFEST))
    line = one_error_line(invoke("report", other))
    assert f"{other / 'report.html'}: exists and was not written by pfnav" in line
    assert (other / "report.html").read_bytes() == mine["report.html"]


# --- demo, simulate, allan, compare ----------------------------------------------------


def test_demo_refuses_the_user_s_files_before_any_work(tmp_path, no_work):
    mine = user_files(tmp_path, "report.html")
    line = one_error_line(invoke("demo", "--out", tmp_path))
    assert f"{tmp_path / 'report.html'}: exists and was not written by pfnav" in line
    assert snapshot(tmp_path) == mine
    (tmp_path / "report.html").unlink()
    mine = user_files(tmp_path, "data/truth.csv")
    line = one_error_line(invoke("demo", "--out", tmp_path))
    assert "data/truth.csv: exists and was not written by pfnav" in line
    assert snapshot(tmp_path) == mine


def test_simulate_replaces_its_own_drive_and_refuses_the_user_s(tmp_path, monkeypatch):
    out = tmp_path / "sim"
    r = invoke("simulate", "--duration", "20", "--out", out)
    assert r.exit_code == 0, r.output
    assert sorted(manifest_matches_the_folder(out)) == ["gnss.csv", "imu.csv", "truth.csv"]
    mine = user_files(out, "notes.txt")
    # the 3-D drive into the same folder: the 1-D drive's files it does not write are gone
    r = invoke("simulate", "--model", "strapdown", "--duration", "60", "--out", out)
    assert r.exit_code == 0, r.output
    # config.toml: the lever arm the run of these logs needs (pfnav.sim.drive3d.run_config_text)
    want = ["config.toml", "gnss.pos", "imu.csv", "truth.pos"]
    assert sorted(manifest_matches_the_folder(out)) == want
    left = sorted(p.name for p in out.iterdir())
    assert left == sorted([*want, "notes.txt", MANIFEST])
    assert (out / "notes.txt").read_bytes() == mine["notes.txt"]
    user = tmp_path / "user"
    mine = user_files(user, "gnss.csv")
    import pfnav.sim.drive1d

    monkeypatch.setattr(pfnav.sim.drive1d, "simulate", lambda *a, **k: pytest.fail("worked"))
    line = one_error_line(invoke("simulate", "--out", user))
    assert f"{user / 'gnss.csv'}: exists and was not written by pfnav" in line
    assert snapshot(user) == mine


def static_imu(path: Path, seconds: float = 30.0, rate_hz: float = 100.0) -> None:
    """A 6-axis IMU log at rest (the generic IMU CSV): white noise about gravity."""
    rng = np.random.default_rng(5)
    n = int(seconds * rate_hz)
    cols = {"t": 1.4e9 + np.arange(n) / rate_hz}
    for j, axis in enumerate("xyz"):
        cols[f"acc_{axis}"] = rng.normal(-9.81 if j == 2 else 0.0, 0.01, n)
    for axis in "xyz":
        cols[f"gyro_{axis}"] = rng.normal(0.0, 1e-3, n)
    write_csv(path, cols)


def test_allan_replaces_its_own_files_and_refuses_the_user_s(tmp_path, monkeypatch):
    imu = tmp_path / "imu.csv"
    static_imu(imu)
    out = tmp_path / "allan"
    for _ in range(2):  # the second into the same folder replaces the first
        r = invoke("allan", "--imu", imu, "--out", out)
        assert r.exit_code == 0, r.output
    files = manifest_matches_the_folder(out)
    assert sorted(files) == ["allan.json", "allan.toml", "figures/allan.png"]
    mine = user_files(tmp_path / "mine", "figures/allan.png")
    import pfnav.io.imu_logs

    monkeypatch.setattr(pfnav.io.imu_logs, "read_imu_log", lambda *a, **k: pytest.fail("read"))
    line = one_error_line(invoke("allan", "--imu", imu, "--out", tmp_path / "mine"))
    assert "figures/allan.png: exists and was not written by pfnav" in line
    assert snapshot(tmp_path / "mine") == mine
    # the IMU log itself, kept under an output's name
    (tmp_path / "in").mkdir()
    shutil.copy(imu, tmp_path / "in" / "allan.json")
    before = snapshot(tmp_path / "in")
    r = invoke("allan", "--imu", tmp_path / "in" / "allan.json", "--out", tmp_path / "in")
    assert "allan.json: an input of this run" in one_error_line(r)
    assert snapshot(tmp_path / "in") == before


def test_compare_refuses_the_user_s_table_before_any_run(tmp_path, no_work):
    mine = user_files(tmp_path, "compare.md", "figures/rmse_over_time.png")
    r = invoke("compare", "--runs", "1", "--serial", "--quiet", "--out", tmp_path)
    line = one_error_line(r)
    assert f"{tmp_path / 'compare.md'}: exists and was not written by pfnav" in line
    assert "1 more in the way: figures/rmse_over_time.png" in line
    assert snapshot(tmp_path) == mine
