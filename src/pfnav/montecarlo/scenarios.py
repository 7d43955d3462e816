"""Named simulation scenarios: where the particle filter and the Kalman filters should differ.

A scenario is a set of configuration overrides (the simulated sensors, the model that
describes them — each scenario's filters know its sensors' datasheet — and filter settings)
plus the outage it is scored on.

- ``paper``: the paper's drive and MTi-G-like sensors (the defaults); outage 60:20.
- ``uniform-prior``: wide turn-on intervals (bias ±0.3 m/s², scale factor ±8 %) and only
  10 s of GPS before a 20 s outage: the posterior of b and S is still far from Gaussian when
  the outage starts.
- ``heavy-tail-gps``: 5 % of fixes off by a further N(0, 30²) m. The particle filters use the
  two-component mixture likelihood; the EKF/UKF gate innovations at χ²₁(0.999) = 10.83.
- ``large-scale-factor``: ±10 % turn-on scale factor and speed changes twice as quick (peak
  accelerations ~5 m/s²), so S·a makes the accelerometer clearly nonlinear.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pfnav.config import PfnavConfig, load_config
from pfnav.evaluate.outages import Outage


@dataclass(frozen=True)
class Scenario:
    """A named set of overrides (``section.key`` → value) and its outage."""

    name: str
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)
    outage: Outage = Outage(60.0, 20.0)

    def config(self, extra: dict[str, Any] | None = None) -> PfnavConfig:
        """The configuration of this scenario, with ``extra`` overrides on top."""
        return load_config(None, {**self.overrides, **(extra or {})})


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("paper", "the paper's drive and MTi-G-like sensors"),
        Scenario(
            "uniform-prior",
            "wide uniform turn-on bias and scale factor, 10 s of GPS before the outage",
            {
                "simulation.bias_turn_on": 0.3,
                "simulation.scale_turn_on": 0.08,
                "model.prior_bias_low": -0.3,
                "model.prior_bias_high": 0.3,
                "model.prior_scale_low": -0.08,
                "model.prior_scale_high": 0.08,
                "filter.snapshots_s": [5.0, 10.0, 30.0],
            },
            Outage(10.0, 20.0),
        ),
        Scenario(
            "heavy-tail-gps",
            "5 % GPS outliers of N(0, 30 m); mixture likelihood vs innovation gating",
            {
                "simulation.gnss_outlier_prob": 0.05,
                "simulation.gnss_outlier_sigma_m": 30.0,
                "model.gnss_outlier_prob": 0.05,
                "model.gnss_outlier_sigma_m": 30.0,
                "filter.gnss_gate": 10.83,
            },
        ),
        Scenario(
            "large-scale-factor",
            "±10 % scale factor and twice as quick speed changes: S·a clearly nonlinear",
            {
                "simulation.scale_turn_on": 0.1,
                "simulation.accel_time_scale": 0.5,
                "model.prior_scale_low": -0.1,
                "model.prior_scale_high": 0.1,
            },
        ),
    )
}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; a ValueError listing the names otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(
            f"unknown scenario {name!r}; the scenarios are: {', '.join(SCENARIOS)}"
        ) from None
