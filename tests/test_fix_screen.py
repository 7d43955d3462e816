"""The causal run's fix screen (``CausalRun.add_fixes``: the per-fix checks over arrays,
the ones that depend on the fixes before in a compiled loop) against the checks written out
one fix at a time in Python as the oracle, on fixes damaged every way the screen knows, fed
whole and in pieces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.config import PfnavConfig
from pfnav.io.records import GnssFixes
from pfnav.io.validate import EARTH_RADIUS_M
from pfnav.pipeline.causal import CausalRun
from pfnav.pipeline.types import RunRequest


def _oracle(fx: GnssFixes, max_q: int, max_v: float) -> tuple[list[int], dict, float]:
    """Each fix in arrival order: its own values first, then against the fixes before it."""
    taken, skipped = [], {}
    newest, last_fix, last_rx = -math.inf, None, None

    def skip(why):
        skipped[why] = skipped.get(why, 0) + 1

    def fast(a, b):
        return math.hypot(b[1] - a[1], b[2] - a[2]) / max(b[0] - a[0], 1e-3) > max_v

    for i in range(len(fx)):
        t, lat, lon, h = float(fx.t[i]), fx.lat_deg[i], fx.lon_deg[i], fx.h_m[i]
        if not all(math.isfinite(x) for x in (t, lat, lon, h)):
            skip("nonfinite_value")
        elif not (abs(lat) <= 90.0 and abs(lon) <= 360.0 and -1.0e4 < h < 1.0e5):
            skip("out_of_range")
        elif np.any(fx.std_enu_m[i] < 0) or np.any(fx.vel_std_enu_mps[i] < 0):
            skip("negative_sigma")
        elif not np.isfinite(fx.vel_enu_mps[i]).all():
            skip("nonfinite_velocity")
        elif t <= newest:
            skip("repeated_epoch" if t == newest else "time_backwards")
        else:
            newest = t
            phi = math.radians(lat)
            here = (t, phi * EARTH_RADIUS_M, math.radians(lon) * EARTH_RADIUS_M * math.cos(phi))
            rx, last_rx = last_rx, here
            if last_fix is not None and fast(last_fix, here) and (rx is None or fast(rx, here)):
                skip("position_jump")
            elif not (1 <= fx.quality[i] <= max_q):
                skip(f"quality_worse_than_{max_q}")
            else:
                last_fix = here
                taken.append(i)
    return taken, skipped, newest


def _damaged(n: int, seed: int) -> GnssFixes:
    rng = np.random.default_rng(seed)
    t = 1.4e9 + np.arange(n) * 0.2
    lat = 56.95 + np.cumsum(rng.normal(0, 2e-5, n))
    lon = 24.1 + np.cumsum(rng.normal(0, 2e-5, n))
    h = np.full(n, 20.0)
    q = rng.choice([1, 2, 5], n, p=[0.6, 0.3, 0.1])
    std = np.abs(rng.normal(0.3, 0.1, (n, 3)))
    vel = rng.normal(0, 5, (n, 3))
    vstd = np.full((n, 3), 0.1)
    k = rng.choice(n, 60, replace=False)
    lat[k[:5]] = np.nan
    lon[k[5:10]] = 400.0
    h[k[10:12]] = np.inf
    std[k[12:17], 1] = -1.0
    vstd[k[17:20], 0] = -0.1
    vel[k[20:25], 2] = np.nan
    t[k[25:32]] = t[k[25:32] - 1]  # repeated epochs
    t[k[32:38]] -= 3.0  # backwards
    lat[k[38:48]] += 0.01  # a kilometre off: jumps
    lat[k[48:50] + 1] = lat[k[48:50]] + 0.01  # and two in a row (the second follows the first)
    return GnssFixes(t, lat, lon, h, q, std, vel, vstd, np.full(n, 12))


@pytest.mark.parametrize("pieces", [1, 7, 400])
def test_the_compiled_fix_screen_is_the_one_at_a_time_checks(pieces):
    fx = _damaged(400, 3)
    cfg = PfnavConfig()
    cfg.gnss.max_quality = 2
    want, want_skipped, newest = _oracle(fx, 2, cfg.gnss.max_speed_mps)
    assert len(want_skipped) == 8 and len(want) > 200  # every kind of damage, met
    run = CausalRun(cfg, RunRequest("imu.csv", "gnss.pos"), 30.0)
    cuts = np.linspace(0, len(fx), pieces + 1).astype(int)
    got = 0
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        m = np.zeros(len(fx), bool)
        m[a:b] = True
        got += run.add_fixes(fx.select(m))
    assert got == len(want)
    np.testing.assert_array_equal(run.fx["t"].view, fx.t[want])
    assert run.fix_skipped == want_skipped
    assert run.gnss_time == newest
