"""#24's multipath case on a simulated drive: raw measurements of the walk's satellites
(``pfnav simulate --raw-nav``) with a bias injected on chosen satellites, the tightly
coupled EKF (a Huber gate per satellite) against the bank of EKFs with a multipath indicator
per satellite (:func:`pfnav.filters.ins._raw_epoch`), scored against the simulated truth."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from cli_inprocess import memo_by_file, pfnav_inprocess
from conftest import require_data

pytest.importorskip("cssrlib")

BIASED = ("G10", "E26", "G23")
WINDOW_S = (50.0, 70.0)  # from the first epoch


@pytest.fixture(scope="module")
def multipath_runs(tmp_path_factory):
    """A 90 s city drive (consumer IMU, 10 Hz raw measurements) with a 10 m bias on three
    satellites for 20 s, run tightly coupled by the EKF and by a bank of 20: for each, the
    summary and the horizontal error at the antenna [m] over time (s from the first epoch)."""
    from pfnav.gnss import ephemeris

    with pytest.MonkeyPatch.context() as mp:
        # the commands run in this process, and the walk's navigation messages (which the
        # simulation and both runs place the satellites by) are decoded once, not four
        # times at 3-4 s each: the same ephemerides each time; the decoding itself is
        # tested against RTKLIB's in test_raw_gnss.py
        memo = memo_by_file(ephemeris.decode_ubx_navigation)
        mp.setattr(ephemeris, "decode_ubx_navigation", memo)
        return _multipath_runs(tmp_path_factory)


def _multipath_runs(tmp_path_factory):
    import json

    nav = require_data("walk0827/gnss_1730.ubx")
    sim = tmp_path_factory.mktemp("mp")
    mps = [a for s in BIASED for a in ("--multipath", f"{s}:{WINDOW_S[0]:g}:20:10")]
    r = pfnav_inprocess(
        "simulate", "--out", sim, "--grade", "consumer", "--trajectory", "city",
        "--duration", "90", "--seed", "1", "--raw-nav", nav, *mps,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    out = {}
    for name, extra in (
        ("ekf", ["--filter", "ekf"]),
        ("bank", ["--filter", "rbpf", "--particles", "20"]),
    ):
        run = sim / name
        r = pfnav_inprocess(
            "run", "--config", sim / "config.toml", "--model", "strapdown", *extra,
            "--imu", sim / "imu.csv", "--gnss", sim / "gnss.obs", "--gnss-format", "rinex-obs",
            "--nav", nav, "--truth", sim / "truth.pos", "--coupling", "tight", "--no-figures",
            "--quiet", "--out", run,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        rows = list(csv.DictReader(open(run / "solution.csv")))
        # the run's own score: the horizontal error at the antenna against the truth, on
        # the run clock (the first epoch 14 ms after the first IMU sample)
        t = np.array([float(x["t"]) for x in rows])
        err = np.array([float(x["error_position_m"]) for x in rows])
        summary = json.loads((run / "summary.json").read_text())
        weights = {
            k[len("weight_") :]: np.array([float(x[k]) if x[k] else np.nan for x in rows])
            for k in rows[0]
            if k.startswith("weight_")
        }
        out[name] = (summary, t, err, rows[0].keys(), weights)
    return out


def _window_rms(t, err):
    w = (t >= WINDOW_S[0]) & (t < WINDOW_S[1])
    return float(np.sqrt(np.mean(err[w] ** 2)))


def test_the_banks_indicators_find_the_satellites_in_multipath(multipath_runs):
    """The bank believes exactly the three biased satellites in multipath, for the 20 s of
    the bias (measured 20.3-20.8 s each; every other satellite at most 0.7 s, at the start),
    and its solution carries each satellite's weight over time (``multipath_<sat>``: the
    navigators' weighted belief)."""
    summary, _, _, columns, _ = multipath_runs["bank"]
    mp = summary["multipath"]
    for sat, entry in mp.items():
        if sat in BIASED:
            assert 15.0 <= entry["seconds_over_half"] <= 25.0, (sat, entry)
        else:
            assert entry["seconds_over_half"] < 2.0, (sat, entry)
    assert {f"multipath_{s}" for s in BIASED} <= set(columns)
    assert multipath_runs["ekf"][0]["multipath"] is None  # the EKF carries no belief


def test_the_bank_is_off_by_under_half_the_ekfs_while_the_bias_lasts(multipath_runs):
    """#24's bar: while the bias lasts the bank's horizontal error is at most half the
    EKF's (measured 0.19 against 0.60 m RMS; the EKF's Huber gate lets each satellite pull
    by up to four of its σ, and the noise scale it learns from them weakens every satellite
    for a while after: 0.87 against 0.11 m over the next 20 s). Where a 30 m bias is caught
    by the EKF's gate as well, the bar cannot be met: ``benchmarks/multipath.py`` prints the
    oracle (the same drive without the bias) beside both."""
    _, t_e, err_e, _, _ = multipath_runs["ekf"]
    _, t_b, err_b, _, _ = multipath_runs["bank"]
    ekf, bank = _window_rms(t_e, err_e), _window_rms(t_b, err_b)
    assert bank <= 0.5 * ekf, (bank, ekf)
    assert bank < 0.3, bank


def test_each_filter_says_what_weight_each_satellite_took(multipath_runs):
    """Both filters write each satellite's pseudorange weight over time (``weight_<sat>``, a
    share of its full weight; summary ``range_weights``): while the bias lasts the bank
    takes the biased satellites at 1/f² = 0.01 (its multipath hypothesis), the EKF at
    the 0.11-0.14 its Huber gate leaves a 10 m bias; every clean satellite keeps its full
    weight in both (measured 1.000 in the window)."""
    for name, most in (("bank", 0.05), ("ekf", 0.3)):
        summary, t, _, _, weights = multipath_runs[name]
        assert set(summary["range_weights"]) == set(weights)
        inside = (t >= WINDOW_S[0] + 1.0) & (t < WINDOW_S[1])
        for sat, w in weights.items():
            mean = float(np.nanmean(w[inside]))
            if sat in BIASED:
                assert mean < most, (name, sat, mean)
            else:
                assert mean > 0.95, (name, sat, mean)

    def window_mean(name, sat):
        _, t, _, _, weights = multipath_runs[name]
        inside = (t >= WINDOW_S[0] + 1.0) & (t < WINDOW_S[1])
        return float(np.nanmean(weights[sat][inside]))

    for sat in BIASED:
        assert window_mean("bank", sat) < window_mean("ekf", sat), sat
