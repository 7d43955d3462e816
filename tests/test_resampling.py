"""Every resampler is unbiased: particle i's expected number of copies is N·w_i."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pfnav.filters.resampling import RESAMPLER_CODES, resample

W = np.array([0.31, 0.005, 0.2, 0.0, 0.12, 0.07, 0.15, 0.045, 0.1, 0.0])


@pytest.mark.parametrize("scheme", list(RESAMPLER_CODES))
def test_expected_copies_equal_n_times_weight(scheme):
    rng = np.random.default_rng(12)
    n = W.size
    reps = 20_000
    counts = np.zeros((reps, n))
    code = RESAMPLER_CODES[scheme]
    for r in range(reps):
        idx = resample(code, W, rng.random(n))
        counts[r] = np.bincount(idx, minlength=n)
    mean = counts.mean(axis=0)
    # standard error of each mean count from the observed spread; 5 SE is far beyond chance
    se = counts.std(axis=0) / np.sqrt(reps)
    assert np.all(np.abs(mean - n * W) <= 5 * se + 1e-9), (scheme, mean, n * W)
    # a particle of zero weight is never copied
    assert counts[:, W == 0].sum() == 0


@pytest.mark.parametrize("scheme", ["systematic", "stratified", "residual"])
def test_low_variance_schemes_beat_multinomial(scheme):
    rng = np.random.default_rng(5)
    n = W.size

    def spread(code):
        c = np.array(
            [np.bincount(resample(code, W, rng.random(n)), minlength=n) for _ in range(4000)]
        )
        return c.var(axis=0).sum()

    assert spread(RESAMPLER_CODES[scheme]) < spread(RESAMPLER_CODES["multinomial"])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40).filter(lambda w: sum(w) > 1e-6),
    st.sampled_from(list(RESAMPLER_CODES)),
    st.integers(0, 2**31),
)
def test_indices_are_valid_sorted_and_n(wlist, scheme, seed):
    w = np.asarray(wlist)
    w = w / w.sum()
    u = np.random.default_rng(seed).random(w.size)
    idx = resample(RESAMPLER_CODES[scheme], w, u)
    assert idx.size == w.size
    assert idx.min() >= 0 and idx.max() < w.size
    assert np.all(np.diff(idx) >= 0)
    counts = np.bincount(idx, minlength=w.size)
    nw = w.size * w
    # residual and systematic keep at least floor(N w) copies; systematic at most ceil(N w)
    if scheme in ("systematic", "residual"):
        assert np.all(counts >= np.floor(nw - 1e-9))
    if scheme == "systematic":
        assert np.all(counts <= np.ceil(nw + 1e-9))
