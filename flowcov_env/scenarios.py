"""Scenario presets: frozen, validated configurations of the environment (units in every docstring).

``make_scenario(name, **overrides)`` returns a preset with keyword overrides applied. A nested section
(``vessel``, ``current``, ``density``, ``metric``) is overridden by a dict of its fields, e.g.
``make_scenario("default", n_vessels=4, vessel={"thrust_max": 2.0})``, or replaced by an instance.
Unknown names and impossible values raise ``ValueError`` naming the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from flowcov_env.currents import (
    ZUO2016_CURRENT,
    ConstantCurrent,
    CurrentField,
    ExponentialCurrent,
    GaussMarkovCurrent,
    RotaryTidalCurrent,
    ZeroCurrent,
)
from flowcov_env.density import DensityConfig
from flowcov_env.partition import MetricConfig
from flowcov_env.validation import require_finite
from flowcov_env.vessel import ASV_10M, CYBERSHIP2, VesselParams

__all__ = ["ScenarioConfig", "WaypointConfig", "SCENARIOS", "make_scenario", "CURRENT_KINDS", "ACTION_MODES"]

#: How the reward is made from the cost (env docstring, Rewards).
REWARD_MODES = ("team", "improvement", "local", "difference")

#: What an action means (env docstring, Action Space).
ACTION_MODES = ("thrust", "velocity", "waypoint")

ActionMode = Literal["thrust", "velocity", "waypoint"]
PenaltyShape = Literal["linear", "saturating"]
RewardMode = Literal["team", "improvement", "local", "difference"]
FailureMode = Literal["raise", "truncate"]

#: Current classes a scenario may name by string in an override (``current={"kind": "constant", ...}``).
CURRENT_KINDS: dict[str, type[CurrentField]] = {
    "zero": ZeroCurrent,
    "constant": ConstantCurrent,
    "exponential": ExponentialCurrent,
    "rotary_tidal": RotaryTidalCurrent,
    "gauss_markov": GaussMarkovCurrent,
}

#: Observation extras a scenario may switch on; see the env docstring.
OBSERVATION_EXTRAS = ("centroid",)


@dataclass(frozen=True)
class WaypointConfig:
    """The waypoint action interface (``action_mode="waypoint"``): one step sets a waypoint, held ``hold`` s.

    The action a ∈ [−1, 1]² is a displacement in Q's frame: the waypoint is p + ``reach``·a (p the vessel's
    position when it decides), clipped to Q. For the ``hold`` seconds of the step, at every control period, a
    line-of-sight law (:func:`flowcov_env.core.waypoint_setpoints`) turns it into velocity-mode set-points:
    it asks for the ground velocity v_g = g·min(``speed_gain``·‖d‖, ``speed_max``)·d/‖d‖ towards the
    waypoint (d = waypoint − p, g the arrival ramp: 0 within ``arrival_radius``, 1 beyond twice it), takes
    out the current w the vessel measures (through-water velocity v_w = v_g − w, so inside the arrival
    radius the vessel holds station bow into the current) and steers the bow along v_w at ``yaw_gain``.

    Attributes:
        hold: seconds one step spans, a whole number of control periods.
        reach: displacement at ‖a‖∞ = 1 per axis, m.
        speed_gain: ground-speed demand per metre to the waypoint, 1/s.
        speed_max: bound of the ground-speed demand, m/s.
        yaw_gain: yaw-rate demand per radian of bearing error, 1/s.
        arrival_radius: no ground-speed demand within this distance of the waypoint, m.
    """

    hold: float = 10.0
    reach: float = 10.0
    speed_gain: float = 0.1
    speed_max: float = 0.3
    yaw_gain: float = 0.5
    arrival_radius: float = 1.0

    def __post_init__(self) -> None:
        require_finite(self, ("hold", "reach", "speed_gain", "speed_max", "yaw_gain", "arrival_radius"))


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines an episode.

    Attributes:
        name: preset name.
        n_vessels: number of vessels n (≥ 1).
        region: Q = (x_min, x_max, y_min, y_max), m.
        grid_cells: grid points per side of Q used for every integral (≥ 8).
        vessel: vessel model and actuator limits (:class:`VesselParams`).
        parameter_spread: each coefficient of each vessel is scaled by U(1 − s, 1 + s) per episode, 0 ≤ s < 1.
        current: the current w(t) (:mod:`flowcov_env.currents`).
        density: how φ is drawn each episode (:class:`DensityConfig`).
        metric: the partition's travel cost (:class:`MetricConfig`).
        control_period: time between decisions, s.
        physics_substeps: RK4 steps per decision (physics step = control_period / substeps).
        max_cycles: decisions per episode before truncation.
        action_mode: ``"thrust"`` (normalised τ_u, τ_r), ``"velocity"`` (normalised u*, r* set-points) or
            ``"waypoint"`` (a displacement held for ``waypoint.hold`` s, tracked by line-of-sight guidance).
        waypoint: the waypoint interface (:class:`WaypointConfig`), used when ``action_mode="waypoint"``.
        speed_setpoint_max: u* at action 1 in velocity mode, m/s (the range is [−u*/4, u*]).
        yaw_rate_setpoint_max: |r*| at action ±1 in velocity mode, rad/s.
        tracking_gain: bandwidth of the velocity inner loop, 1/s.
        reward: ``"team"``, ``"improvement"``, ``"local"`` or ``"difference"`` (env docstring, Rewards).
        boundary_penalty: reward lost per vessel per decision per (distance outside Q / √(|Q|/n)).
        boundary_penalty_shape: ``"linear"`` in that distance, or ``"saturating"``: boundary_penalty·tanh(it),
            never more than ``boundary_penalty`` per vessel and decision.
        observation_extras: optional observation features, a subset of ``("centroid",)``.
        on_numerical_failure: ``"raise"`` a :class:`SimulationError`, or ``"truncate"`` with
            ``infos[a]["numerical_failure"]``.
    """

    name: str = "custom"
    n_vessels: int = 8
    region: tuple[float, float, float, float] = (0.0, 60.0, 0.0, 60.0)
    grid_cells: int = 64
    vessel: VesselParams = CYBERSHIP2
    parameter_spread: float = 0.0
    current: CurrentField = field(default_factory=ZeroCurrent)
    density: DensityConfig = field(default_factory=DensityConfig)
    metric: MetricConfig = field(default_factory=MetricConfig)
    control_period: float = 1.0
    physics_substeps: int = 4
    max_cycles: int = 400
    action_mode: ActionMode = "thrust"
    waypoint: WaypointConfig = field(default_factory=WaypointConfig)
    speed_setpoint_max: float = 1.2
    yaw_rate_setpoint_max: float = 0.6
    tracking_gain: float = 1.0
    reward: RewardMode = "team"
    boundary_penalty: float = 1.0
    boundary_penalty_shape: PenaltyShape = "linear"
    observation_extras: tuple[str, ...] = ()
    on_numerical_failure: FailureMode = "raise"

    def __post_init__(self) -> None:
        def require(condition: bool, key: str, message: str) -> None:
            if not condition:
                raise ValueError(f"scenario {self.name!r}: {key} {message}, got {getattr(self, key)!r}")

        require(isinstance(self.n_vessels, int) and self.n_vessels >= 1, "n_vessels", "must be an integer ≥ 1")
        x_min, x_max, y_min, y_max = self.region
        require(
            all(math.isfinite(v) for v in self.region) and x_max > x_min and y_max > y_min,
            "region",
            "must be finite (x_min, x_max, y_min, y_max) with max > min, in m",
        )
        require(
            isinstance(self.grid_cells, int) and 8 <= self.grid_cells <= 1024,
            "grid_cells",
            "must be an integer in [8, 1024]",
        )
        require(0.0 <= self.parameter_spread < 1.0, "parameter_spread", "must be in [0, 1)")
        require(math.isfinite(self.control_period) and self.control_period > 0, "control_period", "must be > 0 s")
        require(
            isinstance(self.physics_substeps, int) and self.physics_substeps >= 1,
            "physics_substeps",
            "must be an integer ≥ 1",
        )
        require(isinstance(self.max_cycles, int) and self.max_cycles >= 1, "max_cycles", "must be an integer ≥ 1")
        require(self.action_mode in ACTION_MODES, "action_mode", f"must be one of {ACTION_MODES}")
        require(isinstance(self.waypoint, WaypointConfig), "waypoint", "must be a WaypointConfig")
        periods = self.waypoint.hold / self.control_period
        require(
            abs(periods - round(periods)) < 1e-9 and round(periods) >= 1,
            "waypoint",
            f"hold must be a whole number ≥ 1 of control periods ({self.control_period} s)",
        )
        if self.action_mode == "waypoint":
            require(
                self.max_cycles % round(periods) == 0,
                "max_cycles",
                f"must be a multiple of the {round(periods)} control periods a waypoint step spans",
            )
        require(self.speed_setpoint_max > 0, "speed_setpoint_max", "must be > 0 m/s")
        require(self.yaw_rate_setpoint_max > 0, "yaw_rate_setpoint_max", "must be > 0 rad/s")
        require(self.tracking_gain > 0, "tracking_gain", "must be > 0 1/s")
        require(self.reward in REWARD_MODES, "reward", f"must be one of {REWARD_MODES}")
        require(math.isfinite(self.boundary_penalty) and self.boundary_penalty >= 0, "boundary_penalty", "must be ≥ 0")
        require(
            self.boundary_penalty_shape in ("linear", "saturating"),
            "boundary_penalty_shape",
            "must be 'linear' or 'saturating'",
        )
        require(
            set(self.observation_extras) <= set(OBSERVATION_EXTRAS),
            "observation_extras",
            f"must be a subset of {OBSERVATION_EXTRAS}",
        )
        require(
            self.on_numerical_failure in ("raise", "truncate"), "on_numerical_failure", "must be 'raise' or 'truncate'"
        )
        require(isinstance(self.current, CurrentField), "current", "must be a CurrentField")
        physics_step = self.control_period / self.physics_substeps
        # RK4 is stable for h·λ ≲ 2.8; the fastest mode of (3) is the yaw mode d_r/m_r.
        fastest_rate = max(
            self.vessel.d_u / self.vessel.m_u, self.vessel.d_v / self.vessel.m_v, self.vessel.d_r / self.vessel.m_r
        )
        require(
            physics_step * fastest_rate * (1 + self.parameter_spread) < 2.0,
            "physics_substeps",
            f"gives a physics step of {physics_step:.3g} s, too long for the vessel's fastest mode "
            f"({fastest_rate:.3g} 1/s)",
        )
        if self.metric.kind == "warped":
            horizon = self.control_period * self.max_cycles
            fastest_current = self.current.max_speed(horizon)
            if not self.metric.speed > fastest_current:
                raise ValueError(
                    f"scenario {self.name!r}: metric.speed = {self.metric.speed} m/s does not beat the current's "
                    f"peak speed {fastest_current:.3g} m/s over the episode; the warped metric needs U > ‖w‖"
                )

    @property
    def hold_periods(self) -> int:
        """Control periods one step spans: ``waypoint.hold / control_period`` in waypoint mode, else 1."""
        return round(self.waypoint.hold / self.control_period) if self.action_mode == "waypoint" else 1

    @property
    def episode_duration(self) -> float:
        """max_cycles × control_period, s."""
        return self.max_cycles * self.control_period

    def replace(self, **overrides: Any) -> ScenarioConfig:
        """A copy with ``overrides`` applied (nested sections by dict); refuses unknown keys."""
        known = {f.name: f for f in dataclasses.fields(self)}
        changes: dict[str, Any] = {}
        for key, value in overrides.items():
            if key not in known:
                raise ValueError(f"unknown scenario key {key!r}{_suggest(key, known)}; known keys: {sorted(known)}")
            changes[key] = _override_section(key, getattr(self, key), value)
        return dataclasses.replace(self, **changes)


def _suggest(key: str, known: Any) -> str:
    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _override_section(key: str, current_value: Any, value: Any) -> Any:
    """Apply a dict override to a nested frozen dataclass, refusing unknown fields."""
    if not isinstance(value, dict) or not dataclasses.is_dataclass(current_value):
        if isinstance(value, list):
            return tuple(value)
        return value
    value = dict(value)
    target = current_value
    if key == "current" and "kind" in value:
        kind = value.pop("kind")
        if kind not in CURRENT_KINDS:
            raise ValueError(
                f"unknown current kind {kind!r}{_suggest(kind, CURRENT_KINDS)}; known: {sorted(CURRENT_KINDS)}"
            )
        cls = CURRENT_KINDS[kind]
        target = cls() if not isinstance(current_value, cls) else current_value
    names = {f.name for f in dataclasses.fields(target)}
    for name in value:
        if name not in names:
            raise ValueError(f"unknown key {key}.{name}{_suggest(name, names)}; known keys of {key}: {sorted(names)}")
    cleaned = {k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
    return dataclasses.replace(target, **cleaned)


def _default() -> ScenarioConfig:
    return ScenarioConfig(
        name="default",
        n_vessels=8,
        region=(0.0, 60.0, 0.0, 60.0),
        grid_cells=64,
        vessel=CYBERSHIP2,
        current=RotaryTidalCurrent(mean=(0.12, 0.05), amplitude=0.15, period=900.0, phase=0.0),
        density=DensityConfig(),
        metric=MetricConfig(kind="warped", speed=1.0, fixed_point_iterations=3),
        control_period=1.0,
        physics_substeps=4,
        max_cycles=400,
    )


def _still_water() -> ScenarioConfig:
    return dataclasses.replace(
        _default(), name="still_water", current=ZeroCurrent(), metric=MetricConfig(kind="euclidean")
    )


def _gauss_markov() -> ScenarioConfig:
    return dataclasses.replace(
        _default(),
        name="gauss_markov",
        current=GaussMarkovCurrent(
            mean_speed=0.25,
            speed_rate=0.02,
            speed_noise=0.02,
            speed_bounds=(0.0, 0.45),
            mean_direction=0.5,
            direction_rate=0.02,
            direction_noise=0.05,
            direction_spread=math.pi / 2,
        ),
    )


def _strong_current() -> ScenarioConfig:
    """The default with a tide of half the metric speed: (0.3, 0.1) m/s + 0.2 m/s turning once per 900 s."""
    return dataclasses.replace(
        _default(),
        name="strong_current",
        current=RotaryTidalCurrent(mean=(0.3, 0.1), amplitude=0.2, period=900.0, phase=0.0),
    )


def _zuo2016() -> ScenarioConfig:
    return ScenarioConfig(
        name="zuo2016",
        n_vessels=8,
        region=(0.0, 10_000.0, 0.0, 10_000.0),
        grid_cells=64,
        vessel=ASV_10M,
        current=ZUO2016_CURRENT,
        density=DensityConfig(),
        metric=MetricConfig(kind="warped", speed=3.0, fixed_point_iterations=3),
        control_period=1.0,
        physics_substeps=1,
        max_cycles=2000,
        speed_setpoint_max=3.5,
        yaw_rate_setpoint_max=0.2,
        tracking_gain=0.3,
    )


#: Named presets. See README "Scenarios" for each one's units and the choices behind ``zuo2016``.
SCENARIOS = {
    "default": _default,
    "still_water": _still_water,
    "zuo2016": _zuo2016,
    "gauss_markov": _gauss_markov,
    "strong_current": _strong_current,
}


def make_scenario(name: str = "default", **overrides: Any) -> ScenarioConfig:
    """The preset ``name`` with keyword ``overrides`` (see the module docstring)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}{_suggest(name, SCENARIOS)}; known: {sorted(SCENARIOS)}")
    return SCENARIOS[name]().replace(**overrides)
