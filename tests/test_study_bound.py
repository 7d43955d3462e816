"""The paper scenario's study against the reference bound: every filter over 100 seeded
runs (a file of its own: the suite's longest test, which the scheduler can then set beside
the other worker's files rather than behind test_study's)."""

from __future__ import annotations

import numpy as np

from pfnav.evaluate.bound import pcrlb
from pfnav.montecarlo import study
from pfnav.montecarlo.scenarios import get_scenario


def test_every_filter_sits_on_the_reference_bound_on_the_paper_scenario(tmp_path):
    """Each filter's RMSE over runs and time is at or a little above the reference bound's RMS
    (pfnav.evaluate.bound: the floor of the reference process, tested as one in
    tests/test_bound.py; on the scenario's own pulse drives it is a yardstick, not a floor).
    The bound is an
    expectation over drives, and a drive's error is dominated by its GNSS error, which wanders
    over 30 s — a 150 s drive holds only ~5 independent samples of it. On seeds 1–12 every
    filter happens to come out 8–15 % *below* the bound; on seeds 1–100 they are 5–13 % above
    (RBPF 1.05, PF 1.09, EKF 1.13), with a sampling error of ~3 %. So the test takes 100 runs
    and a 3 % margin."""
    runs = 100
    jobs = study.plan_jobs("paper", runs, [100], [20])
    # in this process: the figures are the same on Dask, bit for bit
    # (test_serial_and_dask_give_the_same_numbers), and a cluster beside the suite's other
    # worker costs more CPU than it saves wall time
    study.run_serial(jobs, tmp_path)
    table = study.read_results(tmp_path, jobs)
    sc = get_scenario("paper")

    def keep(gt):
        a, b = sc.outage.window(float(gt[0]))
        return ~((gt >= a) & (gt < b))

    bound = pcrlb(sc.config(), runs, keep)
    stats, md = study.summarise(table, bound, "paper")
    assert len(stats) == 4
    for row in stats:
        # and not far above it: a filter that lost the outage would be several times over
        assert 0.97 < row["ratio_to_bound"] < 1.2, (row["filter"], row["ratio_to_bound"])
    b = bound["pcrlb_position_m"]
    t = bound["t"]
    before, end = np.searchsorted(t, [59.9, 80.0])
    assert b[end] > 2 * b[before]  # the bound opens up in the outage
    assert b[before] < 2.1  # and before it is below the GNSS error (2.06 m)
