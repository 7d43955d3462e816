"""The along-track filters' block interface (``SequentialFilter.process``): a log fed in
blocks, split anywhere, gives the whole run's estimates bit for bit — for the PF, the RBPF,
the EKF and the UKF, through the public API only. The splits that once lost data: a fix
after a block's last IMU sample (it waits for the next block, and the next call must not
drop it), a split exactly on a fix's time, blocks with no IMU sample, fixes handed in a
block earlier than the one whose samples use them, and one sample at a time (``step`` with
``add_gnss``).

(The 3-D strapdown filter has no block interface: ``pfnav.pipeline.filtering.filter_ins``
runs a whole log from its start, so there is nothing of it to split.)"""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.config import PfnavConfig, SimulationConfig
from pfnav.filters.sequential import FilterResult
from pfnav.models.along_track import AlongTrackModel
from pfnav.pipeline.filtering import build_filter
from pfnav.sim.drive1d import simulate

METHODS = ["pf", "rbpf", "ekf", "ukf"]
SNAPSHOTS = (4.0, 11.5, 17.0)


@pytest.fixture(scope="module")
def log():
    """A 25 s drive; every other fix moved exactly onto an IMU sample's time (the others
    fall between samples, as the simulator writes them), and a gap of fixes (an outage) so
    that the filters' outage paths run too."""
    sim = simulate(SimulationConfig(duration_s=25.0), seed=11)
    gt, gd = sim.gnss_t.copy(), sim.gnss_d.copy()
    on = np.searchsorted(sim.imu_t, gt[::2])
    gt[::2] = sim.imu_t[np.minimum(on, sim.imu_t.size - 1)]
    keep = (gt < 12.0) | (gt > 17.0)
    gt, gd = gt[keep], gd[keep]
    var = np.full(gt.size, 0.7**2)
    var[5] = 9.0  # one fix with its own σ
    return sim.imu_t, sim.acc_x, gt, gd, var


def make(method: str):
    cfg = PfnavConfig()
    f = cfg.filter.model_copy(update={"method": method, "particles": 64, "seed": 3})
    cfg = cfg.model_copy(update={"filter": f})
    return build_filter(cfg, AlongTrackModel.from_config(cfg.model), 0.0, 12.0)


def joined(parts: list[FilterResult]) -> dict:
    out = {f: np.concatenate([getattr(r, f) for r in parts]) for f in FilterResult.PER_SAMPLE}
    out["gated"] = sum(r.gated for r in parts)
    out["snapshots"] = {k: v for r in parts for k, v in r.snapshots.items()}
    out["mixtures"] = {k: v for r in parts for k, v in r.snapshot_mixtures.items()}
    return out


def final_state(filt) -> dict:
    """Everything a filter carries from one block to the next."""
    keys = ("x", "p", "cov", "logw", "gnss_state", "nis_hist")
    state = {k: np.asarray(getattr(filt, k)).copy() for k in keys if hasattr(filt, k)}
    state["reseeds"] = list(getattr(filt, "reseeds", []))
    state["skipped"] = filt.skipped_gnss_before_start
    state["n_steps"] = filt.n_steps
    return state


def assert_same(a: dict, b: dict, case: str = "") -> None:
    assert a.keys() == b.keys(), case
    for k in a:
        if isinstance(a[k], dict):
            assert a[k].keys() == b[k].keys(), (case, k)
            for s in a[k]:
                for u, v in zip(a[k][s], b[k][s], strict=True):
                    np.testing.assert_array_equal(u, v, err_msg=f"{case}: {k} {s}")
        elif isinstance(a[k], np.ndarray):
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{case}: {k}")
        else:
            assert a[k] == b[k], (case, k)


def whole_run(method: str, log) -> tuple[dict, dict]:
    t, acc, gt, gd, var = log
    filt = make(method)
    res = filt.process(t, acc, gt, gd, var, SNAPSHOTS)
    return joined([res]), final_state(filt)


def block_run(method: str, log, splits, early: int = 0) -> tuple[dict, dict]:
    """The log cut at the times ``splits`` [s]: block j takes the IMU samples and fixes with
    ``T[j-1] <= t < T[j]``; with ``early`` > 0 a block's fixes are handed ``early`` blocks
    before the one they belong to. Every block gets every snapshot time."""
    t, acc, gt, gd, var = log
    edges = np.r_[-np.inf, np.sort(np.asarray(splits, float)), np.inf]
    filt = make(method)
    fixes = [(gt >= lo) & (gt < hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    parts = []
    for j, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        imu = (t >= lo) & (t < hi)
        # the fixes of block i are handed with block max(0, i - early)
        sel = np.zeros(gt.size, bool)
        for i in range(len(fixes)):
            if max(0, i - early) == j:
                sel |= fixes[i]
        parts.append(filt.process(t[imu], acc[imu], gt[sel], gd[sel], var[sel], SNAPSHOTS))
    return joined(parts), final_state(filt)


def split_cases(log) -> dict[str, list[float]]:
    t, _, gt, _, _ = log
    on_grid = gt[np.isin(gt, t)]
    off_grid = gt[~np.isin(gt, t)]
    rng = np.random.default_rng(2024)
    k = np.searchsorted(t, off_grid[7])  # the first IMU sample after an off-grid fix
    # two cuts inside one IMU interval around an off-grid fix: a block of one fix and no
    # IMU sample; two more inside the next interval: a block with nothing at all
    gap = (t[k] - off_grid[7]) / 4
    return {
        "random": sorted(rng.uniform(t[0], t[-1], 6)),
        "on fix times (on an IMU sample)": [on_grid[3], on_grid[12], on_grid[20]],
        "on fix times (between samples)": [off_grid[2], off_grid[15]],
        "between a fix and the next sample": [
            0.5 * (off_grid[i] + t[np.searchsorted(t, off_grid[i])]) for i in (1, 9, 30)
        ],
        "blocks with no IMU sample": [
            off_grid[7] - gap,
            off_grid[7] + gap,
            t[k] + gap,
            t[k] + 2 * gap,
            t[k] + 3 * gap,
        ],  # fmt: skip
        "before the first sample and after the last": [t[0] - 1.0, t[-1] + 1.0],
        "inside the outage": [13.0, 14.0, 15.5],
    }


@pytest.mark.parametrize("method", METHODS)
def test_blocks_split_anywhere_equal_the_whole_run(log, method):
    ref = whole_run(method, log)
    # the run must use every fix, or the comparison would hold for a filter that drops them
    assert ref[1]["skipped"] == 0
    assert len(ref[0]["snapshots"]) + len(ref[0]["mixtures"]) == len(SNAPSHOTS)
    for name, splits in split_cases(log).items():
        for early in (0, 2):  # fixes with their block, or handed two blocks before it
            got = block_run(method, log, splits, early)
            assert_same(got[0], ref[0], f"{name}, early {early}")
            assert_same(got[1], ref[1], f"{name}, early {early}")


@pytest.mark.parametrize("method", METHODS)
def test_one_sample_at_a_time_equals_the_whole_run(log, method):
    t, acc, gt, gd, var = log
    n = 600  # the first 6 s: fixes on and between samples, the prior's first steps
    sub = (t[:n], acc[:n], gt[gt <= t[n - 1]], gd[gt <= t[n - 1]], var[gt <= t[n - 1]])
    whole = make(method)
    ref = whole.process(*sub)
    online = make(method)
    mean = np.empty((n, 5))
    j = 0
    for k in range(n):
        while j < sub[2].size and sub[2][j] <= t[k]:
            online.add_gnss(sub[2][j], sub[3][j], sub[4][j])
            j += 1
        mean[k], _, _ = online.step(t[k], acc[k])
    np.testing.assert_array_equal(mean, ref.mean)
    assert_same(final_state(online), final_state(whole))


def test_a_fix_left_waiting_by_one_block_is_used_by_the_next(log):
    """The defect itself: a fix after the first block's last sample, then a second call."""
    t, acc, gt, gd, var = log
    cut = np.searchsorted(t, gt[20])  # the fix lies after sample cut-1
    a = make("ekf")
    a.process(t[:cut], acc[:cut], gt[:21], gd[:21], var[:21])
    a.process(t[cut:], acc[cut:], gt[21:], gd[21:], var[21:])
    b = make("ekf")
    b.process(t, acc, gt, gd, var)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.p, b.p)
