"""The white noise an inertial sensor shows in its own log, for the filter to assume.

A filter's accelerometer and gyro noise densities must cover what the sensor really delivers
on the platform: its own white noise plus the vibration of the engine, the road or the steps,
which on a running car is ten times a datasheet's figure. Both are in the log. Over a tenth
of a second the motion itself barely changes, so a sample's departure from the mean of the
0.1 s around it is noise; its robust spread (1.4826 × the median absolute deviation: the
occasional pothole or footfall does not set it) over the whole log, corrected for the part the
local mean removes, is the per-sample sigma σ, and the density is σ/√f_s. The axes' median
gives the one figure the models take (they assume one density for the three axes).
Motion that changes much within the window (several m/s² at 2 Hz and more) would read as
noise: the estimate errs on the side of a filter that trusts its sensor less.

On a simulated IMU with white noise of known density this recovers it within a few per cent
(``tests/test_noise.py``); on drive0708 it finds about 0.024 m/s²/√Hz and 0.095 °/s/√Hz,
where the hand-tuned example config had held 0.02 and 0.1.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import uniform_filter1d

WINDOW_S = 0.1  # the motion's own change over it is far below the vibration's


def white_noise_density(t: np.ndarray, x: np.ndarray, window_s: float = WINDOW_S) -> float:
    """The white-noise density of samples ``x`` (K, n_axes) at times ``t`` [s], in x's units
    per √Hz: the median over axes of the robust spread about the local ``window_s`` mean,
    divided by √(sample rate). NaN when the log is shorter than a few windows."""
    x = np.asarray(x, float).reshape(len(t), -1)
    rate = 1.0 / float(np.median(np.diff(t)))
    k = max(3, int(round(window_s * rate)))
    if x.shape[0] < 10 * k:
        return math.nan
    resid = x - uniform_filter1d(x, k, axis=0, mode="nearest")
    mad = np.median(np.abs(resid - np.median(resid, axis=0)), axis=0)
    # a white sample minus the mean of k samples around it (itself among them) has
    # variance σ²(1 − 1/k)
    sigma = 1.4826 * mad / math.sqrt(1.0 - 1.0 / k)
    return float(np.median(sigma) / math.sqrt(rate))
