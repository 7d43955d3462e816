"""The IMU's clock and the fixes' velocity lag, read from a log whose fixes are missing,
gappy or irregular: one simulated drive with a known clock offset and velocity lag, written
through the files, then damaged as users' logs are (one row deleted, several at random, a 2 s
gap, half the log at 1 Hz, a latitude that is not a number). The estimates may move by no
more than the information lost moves them (σ below), and the filter's figures with them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pfnav.config import Simulation3DConfig, load_config
from pfnav.evaluate.outages import Outage
from pfnav.pipeline.read import read_inputs
from pfnav.pipeline.run import run
from pfnav.pipeline.types import RunRequest
from pfnav.sim.drive3d import run_overrides, simulate_drive_3d, with_clock_errors, write_drive_3d

OFFSET, LAG = 0.08, 0.13  # s: the IMU stamps its samples 80 ms early; velocities 130 ms late
AT = 600  # the row the damage starts at (150 s: moving, clear of the outage at 100 s)


def _damaged(rows: list[str], how: str, rng: np.random.Generator) -> list[str]:
    if how == "intact":
        return rows
    if how == "one row deleted":
        return rows[:AT] + rows[AT + 1 :]
    if how == "ten rows deleted at random":
        gone = set(rng.choice(len(rows), 10, replace=False).tolist())
        return [r for i, r in enumerate(rows) if i not in gone]
    if how == "a 2 s gap":
        return rows[:AT] + rows[AT + 8 :]
    if how == "half at 1 Hz":  # a receiver that drops to 1 Hz halfway
        return rows[: len(rows) // 2] + rows[len(rows) // 2 :][::4]
    if how == "a NaN latitude":  # skipped and counted by the reader
        f = rows[AT].split()
        return rows[:AT] + [" ".join([f[0], f[1], "nan", *f[3:]])] + rows[AT + 1 :]
    raise ValueError(how)


DAMAGE = (
    "one row deleted",
    "ten rows deleted at random",
    "a 2 s gap",
    "half at 1 Hz",
    "a NaN latitude",
)


def _logs(tmp: Path, sim: Simulation3DConfig, seed: int, kinds) -> dict[str, Path]:
    d = with_clock_errors(simulate_drive_3d(sim, seed), OFFSET, LAG)
    write_drive_3d(d, tmp)
    lines = (tmp / "gnss.pos").read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("%")]
    rows = [ln for ln in lines if not ln.startswith("%")]
    out = {}
    for how in kinds:
        p = tmp / f"{how.replace(' ', '_')}.pos"
        p.write_text("\n".join(head + _damaged(rows, how, np.random.default_rng(seed))) + "\n")
        out[how] = p
    return out


# the simulated drives' lever arm (every drive here has the simulator's), given to the run
LEVER = run_overrides(Simulation3DConfig())
RTK_LIKE = Simulation3DConfig(
    gnss_white_sigma_m=0.02, gnss_gm_sigma_m=0.02, gnss_vel_sigma_mps=0.03
)


def test_the_clock_and_the_lag_hold_on_gappy_irregular_fixes(tmp_path):
    logs = _logs(tmp_path, RTK_LIKE, 1, ("intact", *DAMAGE))
    cfg = load_config(None, LEVER)
    got = {}
    for how, pos in logs.items():
        ti = read_inputs(cfg, tmp_path / "imu.csv", pos).time_info
        off, lag = ti["residual_offset"], ti["gnss_velocity_lag"]
        assert off["estimated"] and lag["estimated"], (how, off, lag)
        got[how] = (off["offset_s"], lag["lag_s"], off["sigma_s"], lag["sigma_s"])
    tau, lag, sd_tau, sd_lag = got["intact"]
    # against the truth, within the estimators' own σ (seeds 0-5: lag 0.128-0.132 s,
    # σ 1.5 ms; offset 0.076-0.095 s, σ 3-7 ms)
    assert abs(lag - LAG) < max(3 * sd_lag, 0.005), got["intact"]
    assert abs(tau - OFFSET) < max(3 * sd_tau, 0.02), got["intact"]
    for how in DAMAGE:
        # each damage moves them by less than 5 ms (measured over seeds 0-5, worst: one row
        # 0.6 ms, ten rows 2.1, the gap 0.7, half the log at 1 Hz 4.3, the NaN 0.6). Before,
        # ten rows deleted moved the offset by 25-40 ms (seeds 0 and 3), and the lag was read
        # at half a fix interval whatever it was (0.125 s on a lag-free drive: the slope
        # interpolated there averaged its noise best)
        d_tau, d_lag = abs(got[how][0] - tau), abs(got[how][1] - lag)
        assert d_tau < 0.005 and d_lag < 0.005, (how, got[how], got["intact"])


@pytest.mark.parametrize("how", ["one row deleted", "a 2 s gap"])
def test_the_run_does_not_move_with_one_fix(tmp_path, how):
    # the default simulated drive (0.5 m white, 2 m Gauss-Markov GNSS), the default 3-D EKF
    # (the issue: one missing row moved an RMSE from 1.60 to 1.91 m); seed 1 reads 1.583 m
    # intact, 1.590 without a row, 1.597 with the gap (the lag is told to ±0.045 s here)
    logs = _logs(tmp_path, Simulation3DConfig(), 1, ("intact", how))
    cfg = load_config(None, LEVER)
    rmse = {}
    for k, pos in logs.items():
        req = RunRequest(
            tmp_path / "imu.csv", pos, tmp_path / "truth.pos", "strapdown", "ekf",
            [Outage(100.0, 20.0)], None,
        )  # fmt: skip
        rmse[k] = run(cfg, req, tmp_path / f"out_{k[:5]}").summary["rmse_position_m"]
    assert abs(rmse[how] - rmse["intact"]) < 0.03 * rmse["intact"], rmse


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_clocks_sigma_covers_the_lags_error_on_noisy_fixes(tmp_path, seed):
    """With the simulator's 0.5 m fixes the lag is known to ±0.04 s only, and the clock is read
    on the fixes' times less it, so an error in the lag moves the clock one for one. The clock's
    σ carries the lag's, and neither is shrunk towards 0 (receivers lag by about an epoch): both
    lie within 3.5 of their own σ of the truth. A review found seed 3's clock 136 ms off with a
    reported σ of 11 ms (the lag shrunk to 0.85 of itself and its error left out)."""
    write_drive_3d(
        with_clock_errors(simulate_drive_3d(Simulation3DConfig(), seed), OFFSET, LAG), tmp_path
    )
    cfg = load_config(None, LEVER)
    ti = read_inputs(cfg, tmp_path / "imu.csv", tmp_path / "gnss.pos").time_info
    lag, off = ti["gnss_velocity_lag"], ti["residual_offset"]
    assert abs(lag["lag_s"] - LAG) < 3.5 * lag["sigma_s"], lag
    assert abs(off["offset_s"] - OFFSET) < 3.5 * off["sigma_s"], off
    assert off["sigma_s"] >= lag["sigma_s"]


def test_the_slopes_sigma_is_calibrated_and_refused_on_one_block():
    """``robust_slope``'s σ (the band-passed scores summed over blocks one long window wide)
    against the spread of its slope over 300 seeded 200 s series of correlated noise (20
    blocks): its RMS is the slopes' spread within 20 % (measured 0.89: the blocks' edges
    cut some correlation off), and its z-scores' RMS near the t-distribution's with 19
    degrees of freedom (1.06; measured 1.20). A series inside fewer than three blocks gets
    σ = inf: one block's score is zero at the fit (its normal equation), which had read as a
    σ of 1e-14 s and a clock offset applied in full (a 60 s simulated drive)."""
    from pfnav.nav.alignment import robust_slope

    band = (0.5, 5.0)
    slope, sigma = [], []
    for seed in range(300):
        rng = np.random.default_rng(seed)
        t = np.arange(0.0, 200.0, 0.2)
        x = np.sin(2 * np.pi * t / 3.1) + 0.3 * rng.standard_normal(t.size)
        e = np.convolve(rng.standard_normal(t.size + 4), np.ones(5) / 5, "valid")  # correlated
        fit = robust_slope(t, np.zeros(t.size, int), x, 0.7 + 0.02 * t + 0.1 * x + e,
                           np.ones(t.size), band)  # fmt: skip
        assert fit["blocks"] == 20
        slope.append(fit["slope"])
        sigma.append(fit["sigma"])
    slope, sigma = np.array(slope), np.array(sigma)
    assert abs(slope.mean() - 0.1) < 3 * slope.std() / np.sqrt(slope.size)  # unbiased
    assert 0.8 < float(np.sqrt(np.mean(sigma**2)) / slope.std()) < 1.2
    assert float(np.sqrt(np.mean(((slope - 0.1) / sigma) ** 2))) < 1.35
    t = np.arange(0.0, 9.0, 0.2)
    x = np.sin(t)
    y = 0.1 * x + 0.01 * np.random.default_rng(0).standard_normal(t.size)
    one = robust_slope(t, np.zeros(t.size, int), x, y, np.ones(t.size), (0.25, 3.0))
    assert one["blocks"] <= 2 and one["sigma"] == np.inf
