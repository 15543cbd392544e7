"""Bad config input is refused with the right exception and a message naming the field's path.

Odd but valid input is accepted and normalised. Configs only, no numba.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import warnings
from typing import Any

import numpy as np
import pytest

from baselines.adaptive_coverage import PRESETS
from baselines.backstepping import BacksteppingConfig
from baselines.estimator import EstimatorConfig
from baselines.guidance import GuidanceConfig
from flowcov_env.currents import (
    ConstantCurrent,
    ExponentialCurrent,
    GaussMarkovCurrent,
    RotaryTidalCurrent,
    ZeroCurrent,
)
from flowcov_env.density import DensityConfig
from flowcov_env.scenarios import MAX_CYCLES_LIMIT, SCENARIOS, ScenarioConfig, WaypointConfig, make_scenario
from flowcov_env.validation import FieldError
from flowcov_env.vessel import CYBERSHIP2

NAN, INF = math.nan, math.inf
GAUSS_MARKOV = {"kind": "gauss_markov"}
EXPONENTIAL = {"kind": "exponential"}

#: (scenario, overrides, exception, what the message says right after ``scenario '<name>': ``)
BAD_OVERRIDES = [
    # density
    ("default", {"density": {"weights": (NAN,) * 9}}, ValueError, "density.weights[0]"),
    ("default", {"density": {"sigma_fractions": (INF,) * 9}}, ValueError, "density.sigma_fractions[0]"),
    ("default", {"density": {"rows": 2.5}}, TypeError, "density.rows"),
    ("default", {"density": 5}, TypeError, "density must be a DensityConfig"),
    ("default", {"density": {"weights": (1.0,) * 4}}, ValueError, "density.weights"),
    ("default", {"density": {"weights": (1.0,) * 8 + (-1.0,)}}, ValueError, "density.weights[8]"),
    ("default", {"density": {"weights": (0.0,) * 9}}, ValueError, "density.weights"),
    ("default", {"density": {"random_weights": "yes"}}, TypeError, "density.random_weights"),
    ("default", {"density": {"weights": "abcdefghi"}}, TypeError, "density.weights"),
    # currents
    ("default", {"current": {"kind": "constant", "velocity_xy": (NAN, 0.0)}}, ValueError, "current.velocity_xy[0]"),
    ("default", {"current": {"kind": "constant", "velocity_xy": (0.1, 0.0, 0.0)}}, ValueError, "current.velocity_xy"),
    ("default", {"current": {"phase": NAN}}, ValueError, "current.phase"),
    ("default", {"current": {"mean": (NAN, 0.0)}}, ValueError, "current.mean[0]"),
    ("default", {"current": {"period": 2.2e-309}}, ValueError, "current.period"),
    ("default", {"current": {"mean": "fast"}}, TypeError, "current.mean"),
    ("default", {"current": {"amplitude": -0.1}}, ValueError, "current.amplitude"),
    ("default", {"current": {**GAUSS_MARKOV, "speed_rate": NAN}}, ValueError, "current.speed_rate"),
    ("default", {"current": {**GAUSS_MARKOV, "direction_noise": INF}}, ValueError, "current.direction_noise"),
    ("default", {"current": {**GAUSS_MARKOV, "speed_bounds": (0.0, INF)}}, ValueError, "current.speed_bounds[1]"),
    ("zuo2016", {"current": {"time_scale": 1e-300}}, ValueError, "current.time_scale"),
    ("zuo2016", {"current": {"amplitude": (0.0, 0.0), "time_scale": 1e-300}}, ValueError, "current must be finite"),
    (
        "still_water",
        {"current": {**EXPONENTIAL, "slope": (1e307, 0.0)}},
        ValueError,
        "current must be at most 10 × the hull",
    ),
    ("still_water", {"current": {"velocity_xy": (0.5, 0.0)}}, ValueError, "current.velocity_xy"),
    ("default", {"current": {"kind": "whirlpool"}}, ValueError, "unknown current kind 'whirlpool'"),
    ("default", {"current": {"kind": 3}}, TypeError, "current.kind"),
    ("default", {"current": {"speed": 1.0}}, ValueError, "unknown key current.speed"),
    # scenario fields
    ("default", {"region": (0, 60, 0)}, ValueError, "region"),
    ("default", {"region": "abcd"}, TypeError, "region"),
    ("default", {"region": (0.0, 60.0, NAN, 60.0)}, ValueError, "region[2]"),
    ("default", {"control_period": "1"}, TypeError, "control_period"),
    ("default", {"vessel": "cybership"}, TypeError, "vessel must be a VesselParams"),
    ("default", {"metric": None}, TypeError, "metric must be a MetricConfig"),
    ("default", {"metric": {"speed": "1.0"}}, TypeError, "metric.speed"),
    ("default", {"n_vessels": True}, TypeError, "n_vessels"),
    ("default", {"speed_setpoint_max": INF}, ValueError, "speed_setpoint_max"),
    ("default", {"yaw_rate_setpoint_max": INF}, ValueError, "yaw_rate_setpoint_max"),
    ("default", {"tracking_gain": INF}, ValueError, "tracking_gain"),
    ("default", {"grid_cells": 64.0}, TypeError, "grid_cells"),
    ("default", {"max_cycles": 10**9}, ValueError, "max_cycles"),
    ("default", {"action_mode": 1}, TypeError, "action_mode"),
    ("default", {"reward": "everyone"}, ValueError, "reward"),
    ("default", {"observation_extras": "centroid"}, TypeError, "observation_extras"),
    ("default", {"parameter_spread": NAN}, ValueError, "parameter_spread"),
    ("default", {"waypoint": {"hold": True}}, TypeError, "waypoint.hold"),
    # vessel
    ("default", {"vessel": {"m_u": True}}, TypeError, "vessel.m_u"),
    ("default", {"vessel": {"m_u": NAN}}, ValueError, "vessel.m_u"),
    ("default", {"vessel": {"thrust_max": -1}}, ValueError, "vessel.thrust_max"),
    ("default", {"vessel": {"source": 7}}, TypeError, "vessel.source"),
    # metric against the physics
    (
        "default",
        {"metric": {"speed": 2.0}, "current": {"kind": "constant", "velocity_xy": (1.5, 0.0)}},
        ValueError,
        "metric.speed must be ≤ the hull's top speed through the water, 1.3888888888888888 m/s",
    ),
    ("default", {"current": {"kind": "constant", "velocity_xy": (1.0, 0.0)}}, ValueError, "metric.speed = 1.0 m/s"),
    # beaten only after the episode, during a trip started near its end: 0.84 m/s at 400 s, 1.95 m/s at 930 s
    ("default", {"current": {**EXPONENTIAL, "slope": (0.0021, 0.0)}}, ValueError, "metric.speed = 1.0 m/s"),
]


@pytest.mark.parametrize(("scenario", "overrides", "error", "path"), BAD_OVERRIDES)
def test_bad_override_is_refused_naming_its_path(
    scenario: str, overrides: dict[str, Any], error: type[Exception], path: str
) -> None:
    """make_scenario raises ``error`` whose message starts with the scenario and the field's path."""
    with pytest.raises(error) as info:
        make_scenario(scenario, **overrides)
    assert f"scenario {scenario!r}: {path}" in str(info.value)


def test_the_top_speed_refusal_names_both_speeds() -> None:
    """U = 2 m/s on CyberShip II (1.39 m/s at full thrust) is refused with both numbers, the bound in full."""
    with pytest.raises(ValueError, match=r"metric\.speed must be ≤ .*1\.3888888888888888 m/s.*got 2\.0$"):
        make_scenario("default", metric={"speed": 2.0}, current={"kind": "constant", "velocity_xy": (1.5, 0.0)})


#: (factory, exception, the message's start) for configs built directly.
BAD_CONSTRUCTIONS = [
    (lambda: DensityConfig(weights=(NAN,) * 9), ValueError, "DensityConfig.weights[0] must be a finite number"),
    (lambda: DensityConfig(cols=np.float64(3.0)), TypeError, "DensityConfig.cols must be an integer"),
    (lambda: dataclasses.replace(CYBERSHIP2, m_u="25"), TypeError, "VesselParams.m_u must be a real number"),
    (lambda: ConstantCurrent(velocity_xy=np.zeros((2, 1))), ValueError, "ConstantCurrent.velocity_xy must be"),
    (lambda: ZeroCurrent(velocity_xy=(1.0, 0.0)), ValueError, "ZeroCurrent.velocity_xy must be (0, 0)"),
    (lambda: RotaryTidalCurrent(period=-1.0), ValueError, "RotaryTidalCurrent.period must be > 0"),
    (lambda: GaussMarkovCurrent(mean_speed=0.6), ValueError, "GaussMarkovCurrent.speed_bounds must be"),
    (lambda: ExponentialCurrent(decay_rate=(-1.0, 1.0)), ValueError, "ExponentialCurrent.decay_rate[0] must be ≥ 0"),
    (lambda: WaypointConfig(reach=INF), ValueError, "WaypointConfig.reach must be a finite number"),
    (lambda: ScenarioConfig(n_vessels=2.5), TypeError, "scenario 'custom': n_vessels must be an integer"),
    (lambda: GuidanceConfig(k1=NAN), ValueError, "GuidanceConfig.k1 must be a finite number"),
    (lambda: GuidanceConfig(k2=INF), ValueError, "GuidanceConfig.k2 must be a finite number"),
    (lambda: GuidanceConfig(turn_slowdown=1), TypeError, "GuidanceConfig.turn_slowdown must be True or False"),
    (lambda: GuidanceConfig(lateral_accel_max=NAN), ValueError, "GuidanceConfig.lateral_accel_max must be a number"),
    (lambda: EstimatorConfig(omega=INF), ValueError, "EstimatorConfig.omega must be a finite number"),
    (lambda: EstimatorConfig(gamma=True), TypeError, "EstimatorConfig.gamma must be a real number"),
    (lambda: EstimatorConfig(initial=NAN), ValueError, "EstimatorConfig.initial must be a finite number"),
    (lambda: EstimatorConfig(initial="0.1"), TypeError, "EstimatorConfig.initial must be None or a real number"),
    (lambda: BacksteppingConfig(k4=1.0, k5=True), TypeError, "BacksteppingConfig.k5 must be a real number"),
    (lambda: BacksteppingConfig(1.0, 1.0, gamma=(NAN,) * 6), ValueError, "BacksteppingConfig.gamma[0] must be"),
    (lambda: BacksteppingConfig(1.0, 1.0, theta_lower=(INF,) * 6), ValueError, "BacksteppingConfig.theta_lower[0]"),
    (lambda: BacksteppingConfig(1.0, 1.0, alpha_dot_max=(1.0,)), ValueError, "BacksteppingConfig.alpha_dot_max must"),
    (
        lambda: PRESETS["default"].replace(guidance={"k1": NAN}),
        ValueError,
        "AdaptiveCoverageConfig.guidance.k1: GuidanceConfig.k1 must be a finite number",
    ),
]


@pytest.mark.parametrize(("build", "error", "start"), BAD_CONSTRUCTIONS)
def test_bad_config_is_refused_naming_its_class_and_field(build: Any, error: type[Exception], start: str) -> None:
    """A config built with a bad field raises ``error`` whose message starts with ``Class.field``."""
    with pytest.raises(error) as info:
        build()
    assert str(info.value).startswith(start)


#: (overrides, a function of the config that must equal ``expected``)
UNUSUAL_BUT_VALID = [
    ({"n_vessels": np.int64(4)}, lambda c: (c.n_vessels, type(c.n_vessels)), (4, int)),
    ({"region": [0, 50, 0, 50]}, lambda c: c.region, (0.0, 50.0, 0.0, 50.0)),
    ({"region": np.array([0.0, 50.0, 0.0, 50.0])}, lambda c: type(c.region[0]), float),
    ({"density": {"weights": np.ones(9)}}, lambda c: c.density.weights, (1.0,) * 9),
    ({"density": {"random_weights": np.bool_(True)}}, lambda c: c.density.random_weights is True, True),
    ({"current": {"kind": "constant", "velocity_xy": np.array([0.2, 0])}}, lambda c: c.current.velocity_xy, (0.2, 0.0)),
    ({"vessel": {"thrust_max": 1}}, lambda c: type(c.vessel.thrust_max), float),
    ({"control_period": np.float32(1.0)}, lambda c: type(c.control_period), float),
    ({"max_cycles": MAX_CYCLES_LIMIT}, lambda c: c.max_cycles, MAX_CYCLES_LIMIT),
    ({"observation_extras": ["centroid"]}, lambda c: c.observation_extras, ("centroid",)),
]


@pytest.mark.parametrize(("overrides", "read", "expected"), UNUSUAL_BUT_VALID)
def test_unusual_but_valid_overrides_are_accepted_and_normalised(
    overrides: dict[str, Any], read: Any, expected: Any
) -> None:
    """NumPy scalars, lists and arrays are accepted and stored as plain Python numbers and tuples."""
    assert read(make_scenario("default", **overrides)) == expected


def test_presets_validate_without_warnings() -> None:
    """Every preset passes every check (the metric speed beats the current by a margin, below top speed)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in SCENARIOS:
            config = make_scenario(name)
            if config.metric.kind == "warped":
                assert config.metric.speed <= config.vessel.max_surge_speed


def test_a_current_near_the_metric_speed_warns() -> None:
    """‖w‖ = 0.95·U is accepted with a UserWarning naming metric.speed and the ratio."""
    with pytest.warns(UserWarning, match=r"metric\.speed U = 1\.0 m/s.*‖w‖/U = 0\.950"):
        make_scenario("default", current={"kind": "constant", "velocity_xy": (0.95, 0.0)})


def test_baseline_infinities_where_they_mean_off_are_kept() -> None:
    """lateral_accel_max = inf (off) and ±inf projection bounds are accepted as they were."""
    assert GuidanceConfig().lateral_accel_max == INF
    config = BacksteppingConfig(k4=1.0, k5=1.0)
    assert config.theta_lower[2] == -INF and config.theta_upper == (INF,) * 6


def test_field_errors_survive_pickling() -> None:
    """A FieldError crossing a process boundary keeps its type, message and path."""
    with pytest.raises(FieldError) as info:
        make_scenario("default", density={"weights": (NAN,) * 9})
    copy = pickle.loads(pickle.dumps(info.value))
    assert type(copy) is type(info.value) and str(copy) == str(info.value) and copy.path == "density.weights[0]"
