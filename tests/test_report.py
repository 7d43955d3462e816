"""``report.html`` (``pfnav run --report``, ``pfnav report RUN_DIR``) in a real headless browser:
Debian's chromium driven through its chromedriver (selenium). The page loads from the file
with no console errors and fetches nothing; every figure is drawn with the run's own data in
it; the static figures decode; a screenshot of the whole page is kept (``out/test-report/``,
or ``$PFNAV_ARTIFACTS``)."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import ci_run
from typer.testing import CliRunner

from pfnav.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
CHROMIUM, DRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
ARTIFACTS = Path(os.environ.get("PFNAV_ARTIFACTS", ROOT / "out" / "test-report"))


def _browser():
    """A headless chromium, or one line on what is missing: a failure under any truthy CI
    (``true``, ``1``, ``yes``: :func:`conftest.ci_run`; make test installs Debian's chromium
    and chromium-driver), a skip elsewhere."""
    missing = [p for p in (CHROMIUM, DRIVER) if shutil.which(p) is None]
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        missing.append("the selenium package (pip install -e '.[test]')")
    if missing:
        msg = (
            "the report's browser test needs "
            + ", ".join(missing)
            + (" (Debian: apt-get install chromium chromium-driver; make test does this)")
        )
        if ci_run():
            pytest.fail(msg)
        pytest.skip(msg)
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    # no network at all: the page must not need it, and chromium's own calls home would
    # only be refused on a closed machine
    for a in (
        "--headless=new --no-sandbox --disable-gpu --disable-quic --no-first-run "
        "--disable-background-networking --disable-component-update --disable-sync "
        "--disable-extensions --window-size=1300,1000"
    ).split():
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(DRIVER), options=opts)


# for each plotly figure: its traces' names and point counts, and the SVG paths it drew
FIGURES_JS = """
return [...document.querySelectorAll('.js-plotly-plot')].map(g => ({
  id: g.id,
  traces: g._fullData.map(t => ({name: t.name, n: t.x ? t.x.length : 0,
                                 x: Array.from(t.x || []).slice(0, 50),
                                 y: Array.from(t.y || []).slice(0, 50)})),
  drawn: [...g.querySelectorAll('.scatterlayer .trace path')]
           .filter(p => (p.getAttribute('d') || '').length > 20).length,
  legend: [...g.querySelectorAll('.legendtext')].map(e => e.textContent),
  colors: g._fullData.map(t => [t.name, t.showlegend, t.line ? t.line.color : null]),
  title: (g.querySelector('.gtitle') || {}).textContent || '',
}));
"""
# every text the page's figures drew (titles, axes, legends, annotations)
TEXTS_JS = "return [...document.querySelectorAll('svg text')].map(e => e.textContent)"
# what plotly draws where a text was asked for and none given (its editable placeholders)
PLACEHOLDER = re.compile(r"new text|click to enter|undefined|\bNaN\b", re.IGNORECASE)


def _check_page(page: Path, shot: Path, images_expected: bool = True) -> dict:
    """Load ``page`` in chromium; assert what every report must (``images_expected``: that
    it shows static figures, and that they decode); keep a screenshot."""
    driver = _browser()
    try:
        driver.get(page.resolve().as_uri())
        # plotly draws synchronously on load; the images are inline data
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert not errors, errors
        fetched = driver.execute_script(
            "return performance.getEntriesByType('resource').map(e => e.name)"
        )
        assert not [u for u in fetched if not u.startswith(("data:", "blob:"))], fetched
        figs = driver.execute_script(FIGURES_JS)
        texts = driver.execute_script(TEXTS_JS)
        images = driver.execute_script(
            "return [...document.images].map(i => [i.alt, i.complete && i.naturalWidth > 0])"
        )
        assert bool(images) == images_expected and all(ok for _, ok in images), images
        height = driver.execute_script("return document.body.scrollHeight")
        driver.set_window_size(1300, min(int(height), 16000))
        shot.parent.mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(shot))
    finally:
        driver.quit()
    assert shot.stat().st_size > 50_000  # a page, not a blank
    by_id = {f["id"]: f for f in figs}
    for f in figs:
        assert f["drawn"] > 0 and sum(t["n"] for t in f["traces"]) > 0, f["id"]
        # one legend entry per thing shown: x of the accelerometer and x of the gyro are
        # one axis, one colour, one entry
        assert len(f["legend"]) == len(set(f["legend"])), (f["id"], f["legend"])
    assert texts and not [x for x in texts if PLACEHOLDER.search(x)], texts
    return by_id


def _figures_are_the_files(run: Path, again: Path) -> None:
    """The run's figures are drawn from what it wrote (the solution, the fixes, the summary,
    the posterior), not from the run's objects: drawn again from the folder alone, every
    figure is the same image, byte for byte."""
    from pfnav.report.figures import draw_run

    drawn = draw_run(run, again)
    assert drawn and {p.name for p in drawn} == {p.name for p in (run / "figures").glob("*.png")}
    for p in drawn:
        assert p.read_bytes() == (run / "figures" / p.name).read_bytes(), p.name


def read_csv(path: Path) -> dict[str, np.ndarray]:
    a = np.genfromtxt(path, delimiter=",", names=True)
    return {n: a[n] for n in a.dtype.names}


def _trace(fig: dict, name: str) -> dict:
    return next(t for t in fig["traces"] if t["name"] == name)


def test_strapdown_report_in_a_browser(tmp_path):
    sim = tmp_path / "sim3d"
    r = runner.invoke(app, ["simulate", "--model", "strapdown", "--seed", "3", "--out", str(sim)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "run"
    args = ["run", "--imu", sim / "imu.csv", "--gnss", sim / "gnss.pos", "--truth"]
    args += [sim / "truth.pos", "--outage", "100:20", "--outage", "200:15", "--smooth"]
    args += ["--config", sim / "config.toml"]  # the simulated lever arm
    r = runner.invoke(app, [str(a) for a in args + ["--report", "--out", out]])
    assert r.exit_code == 0, r.output
    # a 6-axis log runs the 3-D model by default, and the summary says why
    assert "strapdown model" in r.output and "6-axis" in r.output, r.output
    page = out / "report.html"
    text = page.read_text()
    # offline: no script, style or image comes from anywhere but the page itself
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=[\"']https?:", text)
    figs = _check_page(page, ARTIFACTS / "report-strapdown.png", images_expected=False)
    assert {"fig-track", "fig-error", "fig-outages", "fig-sensor-errors"} <= set(figs)
    # the figures carry the run's own numbers: the fused track is solution.csv's e/n, thinned
    sol = read_csv(out / "solution.csv")
    fused = _trace(figs["fig-track"], "fused")
    step = int(np.ceil(sol["e"].size / 4000))
    np.testing.assert_allclose(fused["x"], sol["e"][::step][:50], atol=1e-6)
    np.testing.assert_allclose(fused["y"], sol["n"][::step][:50], atol=1e-6)
    # the outage close-up shows every sample of its window, and two windows: two panels' worth
    err = _trace(figs["fig-outages"], "|fused error|")
    t = sol["t"]
    fixes = read_csv(out / "fixes.csv")
    a = fixes["t"][0] + 100.0
    assert err["n"] == int(np.sum((t >= a - 5.0) & (t <= a + 25.0)))
    names = {t["name"] for t in figs["fig-track"]["traces"]}
    assert "smoothed solution" in figs["fig-track"]["title"]  # a run with --smooth
    legend = figs["fig-sensor-errors"]["legend"]
    assert sorted(legend) == ["x (forward)", "y (right)", "z (down)"], legend
    # the static figures repeat the interactive ones: not on the page (they are in figures/)
    assert "<img alt=" not in text and (out / "figures" / "errors.png").is_file()
    _figures_are_the_files(out, tmp_path / "again")
    # the outage's two clocks, each named: --outage's from the first fix, the figures' run clock
    assert "outage 1: first fix + 100 s, for 20 s" in text
    assert "on the run clock (the time axis of the figures); 100 s after the first fix" in text
    # the IMU time base in words, not a dict
    assert "IMU clock offset against the fixes" in text and "{&#x27;" not in text
    given, withheld = "GNSS fixes given", "GNSS fixes withheld (outages)"
    assert {given, withheld, "smoothed", "fused in outage 1"} <= names
    # fixes.csv's status is the rule the summary counts by
    summary = json.loads((out / "summary.json").read_text())
    assert (fixes["status"] == 1).sum() == summary["samples"]["gnss"]["used"]
    assert (fixes["status"] == 0).sum() == summary["samples"]["gnss"]["removed_by_outage"]
    # pfnav report RUN_DIR writes the same page for the finished run (but for its time stamp)
    again = runner.invoke(app, ["report", str(out)])
    assert again.exit_code == 0, again.output
    stamp = re.compile(r"written by pfnav [^<]*")
    assert stamp.sub("", page.read_text()) == stamp.sub("", text)


def test_along_track_report_shows_the_papers_figures(tmp_path):
    out = tmp_path / "demo"
    r = runner.invoke(app, ["demo", "--out", str(out)])
    assert r.exit_code == 0, r.output
    page = out / "report.html"
    text = page.read_text()
    # the paper's posterior and states, inline; its position and outage figures are the
    # interactive ones again, so they stay in figures/
    assert text.count("<img alt=") == 2 and "fig1 posterior" in text
    assert len(list((out / "figures").glob("fig*.png"))) == 4
    _figures_are_the_files(out, tmp_path / "again")
    assert "RMSE position, along-track [m]" in text and "95 % coverage" in text
    figs = _check_page(page, ARTIFACTS / "report-along-track.png")
    # no map for a simulated along-track log: the distance over time, the errors, the sensor
    assert {"fig-track", "fig-error", "fig-outages", "fig-sensor-errors"} <= set(figs)
    colors = {n: c for n, shown, c in figs["fig-sensor-errors"]["colors"] if shown}
    assert set(colors) == {"accelerometer bias b", "scale factor S"}, colors
    assert len(set(colors.values())) == 2, colors  # b and S each a colour of its own
    assert "smoothed" not in figs["fig-track"]["title"]  # the demo does not smooth
    # the 1-D consistency monitor: the fixes' NIS, its windows' band, the σ factor
    names = {t["name"] for t in figs["fig-consistency-1d"]["traces"]}
    assert {"fix NIS", "χ² 95 % band", "σ factor"} <= names


def test_report_of_a_folder_that_holds_no_run(tmp_path):
    r = runner.invoke(app, ["report", str(tmp_path)])
    assert r.exit_code == 2
    assert "no summary.json" in r.output and len(r.output.strip().splitlines()) == 1
    # a run folder whose solution table is damaged: one line naming the file
    (tmp_path / "summary.json").write_text('{"model": "strapdown"}')
    (tmp_path / "solution.parquet").write_bytes(b"PAR1 not really")
    r = runner.invoke(app, ["report", str(tmp_path)])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "solution.parquet: not a table pfnav wrote" in r.output


def test_a_report_without_truth_with_missing_figures_and_stale_files(tmp_path):
    """No truth: no error figures, but the windows are still shown; a value the summary holds
    as null is "n/a", not a crash; a run into a folder an earlier run used leaves none of
    that run's files (its smoothed solution, its figures, its report) to pass for its own."""
    sim = tmp_path / "sim"
    r = runner.invoke(app, ["simulate", "--seed", "4", "--duration", "60", "--out", str(sim)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "run"
    base = ["run", "--imu", str(sim / "imu.csv"), "--gnss", str(sim / "gnss.csv")]
    base += ["--outage", "20:10", "--filter", "ekf", "--out", str(out)]
    r = runner.invoke(app, [*base, "--truth", str(sim / "truth.csv"), "--smooth", "--report"])
    assert r.exit_code == 0, r.output
    assert (out / "solution_smoothed.csv").exists() and (out / "figures").is_dir()
    r = runner.invoke(app, [*base, "--no-figures"])
    assert r.exit_code == 0, r.output
    left = [p.name for p in out.rglob("*") if p.is_file()]
    assert sorted(left) == [
        "fixes.csv", "pfnav-manifest.json", "posterior.npz", "solution.csv", "solution.parquet",
        "summary.json",
    ]  # fmt: skip
    r = runner.invoke(app, ["report", str(out)])
    assert r.exit_code == 0, r.output
    text = (out / "report.html").read_text()
    assert 'id="fig-track"' in text and 'id="fig-error"' not in text
    assert "no truth was given" in text and "<img alt=" not in text
    assert "on the run clock (the time axis of the figures)" in text  # though nothing scored it
    assert "smoothed" not in text.split('id="fig-track"')[1].split("</section>")[0]
    summary = json.loads((out / "summary.json").read_text())
    summary["real_time_factor"] = None  # as write_json stores a NaN
    summary["outages"] = [{"start_s": 20, "length_s": 10, "drift_m": None, "recovery_s": None}]
    (out / "summary.json").write_text(json.dumps(summary))
    r = runner.invoke(app, ["report", str(out)])
    assert r.exit_code == 0, r.output
    assert "drift n/a" in (out / "report.html").read_text()


@pytest.mark.parametrize("ci", ["true", "1", "True", "yes"])
def test_a_missing_browser_fails_under_any_truthy_ci(monkeypatch, ci):
    """The browser tests run, not skip, under CI set to any truthy value (they had skipped
    under CI=1); off CI a missing browser is a skip."""
    import test_report

    monkeypatch.setattr(test_report, "CHROMIUM", "/nonexistent/chromium")
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.fail.Exception, match="chromium"):
        test_report._browser()
    monkeypatch.setenv("CI", "0")
    with pytest.raises(pytest.skip.Exception):
        test_report._browser()


def test_the_summary_says_what_a_zero_and_the_time_base_are():
    """The fixes alone scored against a truth that is those same fixes (an RTK log's run) are
    "not a comparison", not 0.000; a real 0 is never that exact. The IMU time base reads as
    words: the offset applied and how it was found, the velocity lag, the counter's fit."""
    from pfnav.report.summary import summary_rows, time_base_rows

    base = {"filter": "ekf", "particles": 1, "model": "strapdown"}
    alone = "RMSE GNSS alone, the same fixes [m]"
    rows = dict(summary_rows({**base, "rmse_gnss_only_m": 0.0}))  # a run before the flag
    assert rows[alone] == "0.000 (the truth is these same fixes: not a comparison)"
    # the run says so (the 1-D model on an RTK log reads 1.5 mm: its track, not the fixes)
    rows = dict(summary_rows({**base, "rmse_gnss_only_m": 0.00154, "truth_is_fixes": True}))
    assert rows[alone] == "0.002 (the truth is these same fixes: not a comparison)"
    rows = dict(summary_rows({**base, "rmse_gnss_only_m": 0.0, "truth_is_fixes": False}))
    assert rows[alone] == "0.000"
    rows = dict(summary_rows({**base, "rmse_gnss_only_m": 0.0123}))
    assert rows[alone] == "0.012"
    info = {
        "time_tags": "imu.csv.tag", "counter_fit_residual_s": 0.0046,
        "clock_rate_error_ppm": 13.18, "lines_timed": 54860, "time_offset_s": 0.0,
        "gnss_velocity_lag": {"estimated": True, "lag_s": 0.1272, "sigma_s": 0.00025,
                              "method": "positions less the integrated velocities", "fixes": 1804},
        "residual_offset": {"estimated": True, "found_s": -0.2399, "sigma_s": 0.0014,
                            "method": "course against the integrated gyro",
                            "applied_s": -0.2399},
    }  # fmt: skip
    rows = dict(time_base_rows(info))
    assert rows["IMU clock offset against the fixes"].startswith("-239.9 ms applied (found")
    assert (
        "± 1.4 ms, course against the integrated gyro" in rows["IMU clock offset against the fixes"]
    )
    assert rows["fixes' velocity lag behind their positions"].startswith("127.2 ms ± 0.2 ms")
    assert "54860 lines" in rows["IMU time"] and "+13.2 ppm" in rows["IMU time"]
    off = {"estimated": False, "found_s": 0.31, "why": "a walker turns before its path"}
    rows = dict(time_base_rows({"residual_offset": off}))
    assert rows["IMU clock offset against the fixes"] == (
        "none applied: found 310.0 ms, but a walker turns before its path"
    )
