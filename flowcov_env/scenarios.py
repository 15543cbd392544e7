"""Scenario presets: frozen, validated configurations of the environment (units in every docstring).

``make_scenario(name, **overrides)`` returns a preset with keyword overrides applied. A nested section
(``vessel``, ``current``, ``density``, ``metric``) is overridden by a dict of its fields, e.g.
``make_scenario("default", n_vessels=4, vessel={"thrust_max": 2.0})``, or replaced by an instance.

A current is replaced by another kind with ``current={"kind": ..., **fields}`` (:data:`CURRENT_KINDS`), or read
from data with ``current={"kind": "gridded", "path": "coast.nc", **options}`` (:data:`CURRENT_SOURCES`: the
options are :class:`~flowcov_env.gridded.GriddedSource`'s, the keyword arguments of
:meth:`GriddedCurrent.from_path <flowcov_env.gridded.GriddedCurrent.from_path>`). When the current is replaced
by gridded data (that mapping or a :class:`~flowcov_env.gridded.GriddedCurrent`) and no ``region`` is given, Q
becomes the current's region (the data's extent, or the ``region``/``region_lonlat`` it was read for); a
region that is given must lie within the data. The ``dataset`` preset (:data:`DATA_SCENARIOS`) has no current
of its own: it needs that override, ``make_scenario("dataset", current={"kind": "gridded", "path": ...})``.

Every value is checked where it is given, and the message names its path (``scenario 'default':
density.weights[0] ...``): a wrong type raises ``TypeError`` (a string or bool for a number, 2.5 for an
integer, which is also a ``ValueError`` as before, a non-dict non-instance for a section); NaN, inf,
out-of-range values, tuples of the wrong length, unknown names and keys raise ``ValueError``. A scenario whose
parts do not fit together is refused as well (see :class:`ScenarioConfig`): a physics step too long for the
hull or the tide, a current that is not finite over the episode plus the longest trip, a warped metric speed
the hull cannot make or the current can beat.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from flowcov_env.currents import (
    ZUO2016_CURRENT,
    ConstantCurrent,
    CurrentField,
    DoubleGyre,
    ExponentialCurrent,
    GaussMarkovCurrent,
    Island,
    LambOseenVortex,
    RotaryTidalCurrent,
    ShearFlow,
    TidalStream,
    ZeroCurrent,
)
from flowcov_env.density import DensityConfig
from flowcov_env.gridded import GriddedCurrent, GriddedDataError, GriddedSource
from flowcov_env.partition import Grid, MetricConfig
from flowcov_env.partition.reach import SAMPLE_BUDGET_BYTES, sample_bytes
from flowcov_env.validation import (
    FieldError,
    FieldTypeError,
    FieldValueError,
    check_fields,
    check_values,
    require,
    require_positive,
)
from flowcov_env.vessel import ASV_10M, CYBERSHIP2, VesselParams

__all__ = [
    "ScenarioConfig",
    "WaypointConfig",
    "SCENARIOS",
    "DATA_SCENARIOS",
    "make_scenario",
    "CURRENT_KINDS",
    "CURRENT_SOURCES",
    "ACTION_MODES",
]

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
    "double_gyre": DoubleGyre,
    "vortex": LambOseenVortex,
    "shear": ShearFlow,
    "tidal_stream": TidalStream,
}

#: Current kinds read from data rather than built from fields: kind → the options of the reading
#: (``current={"kind": "gridded", "path": "coast.nc", "region_lonlat": (...)}``).
CURRENT_SOURCES: dict[str, type[GriddedSource]] = {"gridded": GriddedSource}

#: Margin around Q, as a fraction of its width and height, over which a spatial current must be finite (vessels
#: stray outside Q, and the travel-time partition samples the current on the grid).
SPATIAL_CHECK_MARGIN = 0.25

#: Points per side of the grid over Q plus the margin on which a spatial current is checked to be finite.
SPATIAL_CHECK_POINTS = 33

#: Observation extras a scenario may switch on; see the env docstring.
OBSERVATION_EXTRAS = ("centroid",)

#: Most decisions an episode may have (``max_cycles``).
MAX_CYCLES_LIMIT = 10**6

#: ‖w‖/U above which a warped scenario warns: costs grow like 1/(U − ‖w‖).
CURRENT_SPEED_WARNING = 0.9

#: Most peak current speed a scenario admits, in hull top speeds: the strongest tidal races run at about 5 m/s,
#: a few times a survey craft's speed; beyond this the vessels are flotsam and the numbers only overflow.
CURRENT_SPEED_LIMIT = 10.0

#: Q's sides (x_max − x_min, y_max − y_min) must each lie in [REGION_MIN_SIDE, REGION_MAX_SIDE] m, and its
#: coordinates within ±REGION_MAX_COORDINATE m: a region below a metre is smaller than the vessels, one above
#: 1000 km is no longer flat (the model's Q is a plane), and beyond 10⁹ m the grid's spacing is lost in the
#: coordinates' rounding.
REGION_MIN_SIDE = 1.0
REGION_MAX_SIDE = 1.0e6
REGION_MAX_COORDINATE = 1.0e9

#: Most aspect ratio of Q (longer side / shorter side): the grid has ``grid_cells`` points along each side, so a
#: thinner Q has cells that many times longer than wide, which the partition's stencils and the travel-time
#: graph do not resolve (a degenerate Q exhausts memory).
REGION_MAX_ASPECT = 1000.0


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
        check_fields(self)
        require_positive(self, "hold", "reach", "speed_gain", "speed_max", "yaw_gain", "arrival_radius")


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines an episode.

    Attributes:
        name: preset name.
        n_vessels: number of vessels n (≥ 1).
        region: Q = (x_min, x_max, y_min, y_max), m; with a gridded current, within its data (by default its
            region, when the current is replaced by gridded data: see the module docstring). Each side in
            [``REGION_MIN_SIDE``, ``REGION_MAX_SIDE``] = [1 m, 1000 km], the longer at most ``REGION_MAX_ASPECT``
            (1000) times the shorter, the coordinates within ±``REGION_MAX_COORDINATE`` (10⁹) m.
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

    Refused (message naming the field): every field of the wrong type or non-finite (via
    :func:`flowcov_env.validation.check_fields`), the ranges above, ``max_cycles`` > 10⁶, a physics step
    that RK4 cannot integrate for the hull's fastest mode (× (1 + parameter_spread)), a current time scale
    the physics step does not resolve (``current.period`` < 2 steps, an exponential transient shorter than
    a step) and a current whose w(t) or D(T) is not finite over the episode plus the longest trip. With the
    warped metric also: ``metric.speed`` U above the hull's top speed through the water
    (``vessel.max_surge_speed``, nominal: with ``parameter_spread`` s a vessel may be up to a factor 1 − s
    slower, which is not checked), and U ≤ the current's peak speed over the episode plus the longest trip
    diameter(Q)/(U − peak) (one refinement); a peak above 0.9·U warns (``UserWarning``); and a spatial current
    (``current.is_uniform`` False: use kind ``"reach"``, or ``"euclidean"``, which ignores the flow). With metric
    kind ``"reach"``: U above the hull's top speed; a peak ≥ U only warns (the points no vessel reaches are left
    out of H). A spatial current must be finite on a grid over Q plus a margin. Whatever the metric, the
    current's peak may not exceed ``CURRENT_SPEED_LIMIT`` (10) hull top speeds. A gridded current
    (:class:`~flowcov_env.gridded.GriddedCurrent`): Q outside its data (naming ``region``), and an episode that
    ends after its last sample (a :class:`~flowcov_env.gridded.GriddedDataError` naming ``current`` and ``time``).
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

    @property
    def _field_label(self) -> str:
        """The prefix of this scenario's error messages (:mod:`flowcov_env.validation`)."""
        return f"scenario {self.name!r}: "

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.n_vessels >= 1, "n_vessels", "an integer ≥ 1")
        x_min, x_max, y_min, y_max = self.region
        require(self, x_max > x_min and y_max > y_min, "region", "(x_min, x_max, y_min, y_max) with max > min, in m")
        self._check_region_shape()
        require(self, 8 <= self.grid_cells <= 1024, "grid_cells", "an integer in [8, 1024]")
        require(self, 0.0 <= self.parameter_spread < 1.0, "parameter_spread", "in [0, 1)")
        require(self, self.control_period > 0, "control_period", "> 0 s")
        require(self, self.physics_substeps >= 1, "physics_substeps", "an integer ≥ 1")
        require(self, 1 <= self.max_cycles <= MAX_CYCLES_LIMIT, "max_cycles", f"an integer in [1, {MAX_CYCLES_LIMIT}]")
        periods = self.waypoint.hold / self.control_period
        require(
            self,
            abs(periods - round(periods)) < 1e-9 and round(periods) >= 1,
            "waypoint.hold",
            f"a whole number ≥ 1 of control periods ({self.control_period} s)",
            self.waypoint.hold,
        )
        if self.action_mode == "waypoint":
            require(
                self,
                self.max_cycles % round(periods) == 0,
                "max_cycles",
                f"a multiple of the {round(periods)} control periods a waypoint step spans",
            )
        require_positive(self, "speed_setpoint_max", "yaw_rate_setpoint_max", "tracking_gain")
        require(self, self.boundary_penalty >= 0, "boundary_penalty", "≥ 0")
        if isinstance(self.current, GriddedCurrent):
            self._check_gridded_data(self.current)
        require(
            self,
            set(self.observation_extras) <= set(OBSERVATION_EXTRAS),
            "observation_extras",
            f"a subset of {OBSERVATION_EXTRAS}",
        )
        physics_step = self.control_period / self.physics_substeps
        # RK4 is stable for h·λ ≲ 2.8; the fastest mode of (3) is the yaw mode d_r/m_r.
        fastest_rate = max(
            self.vessel.d_u / self.vessel.m_u, self.vessel.d_v / self.vessel.m_v, self.vessel.d_r / self.vessel.m_r
        )
        require(
            self,
            physics_step * fastest_rate * (1 + self.parameter_spread) < 2.0,
            "physics_substeps",
            f"large enough for the vessel's fastest mode ({fastest_rate:.3g} 1/s): it gives a physics step of "
            f"{physics_step:.3g} s, too long",
        )
        try:
            self.current.require_resolved_by(physics_step)
        except FieldError as error:
            raise error.within(self._field_label, "current") from None
        horizon = self.episode_duration
        top_speed = self.vessel.max_surge_speed
        with np.errstate(over="ignore", invalid="ignore"):  # an absurd current overflows: refused just below
            peak = self.current.max_speed(horizon)
        require(
            self,
            peak <= CURRENT_SPEED_LIMIT * top_speed,
            "current",
            f"at most {CURRENT_SPEED_LIMIT:g} × the hull's top speed ({top_speed:.3g} m/s) over the episode",
            f"a peak of {peak:.3g} m/s",
        )
        if self.metric.kind == "warped":
            if not self.current.is_uniform:
                raise FieldValueError(
                    f"{self._field_label}metric.kind = 'warped' (the flow-warped partition) needs a spatially "
                    f"uniform current, its drift D(T); {type(self.current).__name__} varies over Q: use metric kind "
                    "'reach' (the travel-time partition through the flow), or 'euclidean'",
                    "metric.kind",
                )
            horizon = self._check_warped_metric()
        elif self.metric.kind == "reach":
            self._check_reach_metric()
            x_min, x_max, y_min, y_max = self.region
            horizon = self.episode_duration + math.hypot(x_max - x_min, y_max - y_min) / self.metric.speed
        self._check_current_is_finite(horizon)

    def _check_region_shape(self) -> None:
        """Refuse a Q too small, too large, too far from the origin or too thin (``REGION_*``), naming ``region``."""
        x_min, x_max, y_min, y_max = self.region
        width, height = x_max - x_min, y_max - y_min
        sides = f"sides {width:.6g} m × {height:.6g} m"
        require(
            self,
            max(abs(x_min), abs(x_max), abs(y_min), abs(y_max)) <= REGION_MAX_COORDINATE,
            "region",
            f"within ±{REGION_MAX_COORDINATE:g} m of the origin (REGION_MAX_COORDINATE; shift Q's coordinates)",
        )
        require(
            self,
            REGION_MIN_SIDE <= min(width, height) and max(width, height) <= REGION_MAX_SIDE,
            "region",
            f"(x_min, x_max, y_min, y_max) with each side in [{REGION_MIN_SIDE:g}, {REGION_MAX_SIDE:g}] m "
            f"(REGION_MIN_SIDE, REGION_MAX_SIDE), {sides}",
        )
        require(
            self,
            max(width, height) <= REGION_MAX_ASPECT * min(width, height),
            "region",
            f"at most {REGION_MAX_ASPECT:g} times longer than wide (REGION_MAX_ASPECT), {sides} "
            f"(an aspect ratio of {max(width, height) / min(width, height):.6g})",
        )

    def _check_gridded_data(self, current: GriddedCurrent) -> None:
        """Refuse a Q outside the data of the gridded ``current`` (its nodes) and an episode past its last sample."""
        x0, x1, y0, y1 = current.extent
        x_min, x_max, y_min, y_max = self.region
        slack = 1e-9 * max(x1 - x0, y1 - y0)  # a rounding error of the projection
        require(
            self,
            x0 - slack <= x_min and x_max <= x1 + slack and y0 - slack <= y_min and y_max <= y1 + slack,
            "region",
            f"within the current's data, x [{x0:.6g}, {x1:.6g}] m × y [{y0:.6g}, {y1:.6g}] m ({current.source}); "
            f"without a region the scenario takes the current's, {current.region}",
        )
        try:
            current.check_episode(self.episode_duration)
        except GriddedDataError as error:
            raise GriddedDataError(
                f"{self._field_label}current: {error} (the episode is max_cycles × control_period)",
                error.variable,
                error.coordinate,
            ) from None

    def _require_hull_speed(self) -> float:
        """The metric's speed U, refused above the hull's top speed through the water (nominal); m/s."""
        speed, top_speed = self.metric.speed, self.vessel.max_surge_speed
        require(
            self,
            speed <= top_speed,
            "metric.speed",
            f"≤ the hull's top speed through the water, {float(top_speed)!r} m/s (vessel.thrust_max / vessel.d_u, "
            f"nominal), in m/s",
            speed,
        )
        return speed

    def _check_reach_metric(self) -> None:
        """Refuse a travel-time metric speed U above the hull's top speed, or one the current beats over Q.

        Where ‖w‖ ≥ U the set a vessel reaches is a cone downstream and the least time to the points near its edge
        is not a shortest path the graph can hold (no stencil direction keeps a positive ground speed there), so
        such a current is refused: its peak over Q during the episode and the longest trip must be below U. The
        bound ``max_speed`` decides when it is below U; else w is sampled over Q (``SPATIAL_CHECK_POINTS``² points
        at 65 times).
        """
        speed = self._require_hull_speed()
        x_min, x_max, y_min, y_max = self.region
        horizon = self.episode_duration + math.hypot(x_max - x_min, y_max - y_min) / speed
        with np.errstate(over="ignore", invalid="ignore"):
            peak = float(self.current.max_speed(horizon))
        where = ""
        if not peak < speed and not self.current.is_uniform:
            peak, point, time = self._sampled_peak(horizon)
            where = f" (at ({point[0]:.6g}, {point[1]:.6g}) m, t = {time:.6g} s)"
        if not peak < speed:
            raise FieldValueError(
                f"{self._field_label}metric.speed U = {speed!r} m/s does not beat the current, whose peak over Q is "
                f"{peak:.6g} m/s{where} within the episode and the longest trip ({horizon:.6g} s): the travel-time "
                "metric needs ‖w‖ < U over Q (raise metric.speed up to the hull's top speed, or weaken the current)",
                "metric.speed",
            )
        grid = Grid(self.region, self.grid_cells, self.grid_cells)
        reach = self.metric.reach_config(steady=self.current.is_steady)
        needed = sample_bytes(self.current, grid, speed, reach, self.episode_duration)
        if needed > SAMPLE_BUDGET_BYTES:
            raise FieldValueError(
                f"{self._field_label}metric.time_step: the travel-time search would hold {needed / 2**20:.4g} MiB of "
                f"current samples per copy (the episode and a crossing of Q at U on a {self.grid_cells}² grid, "
                f"metric.time_step = {reach.time_step}), more than {SAMPLE_BUDGET_BYTES / 2**20:g} MiB: raise "
                "metric.time_step, or shrink region or grid_cells",
                "metric.time_step",
            )

    def _sampled_peak(self, horizon: float) -> tuple[float, NDArray[np.float64], float]:
        """The current's largest speed over Q sampled on ``SPATIAL_CHECK_POINTS``² points at 65 times in
        [0, ``horizon``] s: (m/s, where (2,) m, when s).
        """
        x_min, x_max, y_min, y_max = self.region
        xs = np.linspace(x_min, x_max, SPATIAL_CHECK_POINTS)
        ys = np.linspace(y_min, y_max, SPATIAL_CHECK_POINTS)
        points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        state = self.current.initial_state(np.random.default_rng(0))
        best, where, when = -1.0, points[0], 0.0
        with np.errstate(all="ignore"):
            for t in np.linspace(0.0, horizon, 65) if math.isfinite(horizon) else [0.0]:
                speed = np.hypot(*np.moveaxis(np.asarray(self.current.velocity(state, points, float(t))), -1, 0))
                k = int(np.nanargmax(speed)) if np.isfinite(speed).any() else 0
                if not np.isfinite(speed[k]) or speed[k] > best:
                    best, where, when = float(speed[k]), points[k], float(t)
        return best, where, when

    def _check_warped_metric(self) -> float:
        """Refuse a metric speed U the hull cannot make or the current beats; warn when ‖w‖ > 0.9·U.

        Returns the horizon the current must be known over: the episode plus the longest trip, s.
        """
        speed = self._require_hull_speed()
        x_min, x_max, y_min, y_max = self.region
        diameter = math.hypot(x_max - x_min, y_max - y_min)
        horizon = self.episode_duration
        for _ in range(2):  # the episode, then the episode plus the longest trip at that peak
            peak = self.current.max_speed(horizon)
            if not speed > peak:
                raise FieldValueError(
                    f"{self._field_label}metric.speed = {speed} m/s does not beat the current's peak speed "
                    f"{peak:.3g} m/s over the first {horizon:.4g} s (the episode and the longest trip); the warped "
                    f"metric needs U > ‖w‖",
                    "metric.speed",
                )
            horizon = self.episode_duration + diameter / (speed - peak)
        if peak > CURRENT_SPEED_WARNING * speed:
            warnings.warn(
                f"{self._field_label}metric.speed U = {speed} m/s is barely above the current's peak speed "
                f"{peak:.3g} m/s (‖w‖/U = {peak / speed:.3f} > {CURRENT_SPEED_WARNING}); warped costs grow like "
                f"1/(U − ‖w‖)",
                UserWarning,
                stacklevel=_outside_caller(),
            )
        return horizon

    def _check_current_is_finite(self, horizon: float) -> None:
        """Refuse a current whose w(t) or D(T) is NaN or inf on 0 ≤ t ≤ ``horizon`` s.

        A spatial current (``is_uniform`` False) has neither: its w(q, t) is sampled instead on a
        ``SPATIAL_CHECK_POINTS``² grid over Q widened by ``SPATIAL_CHECK_MARGIN`` of its size on each side, at 65
        times over [0, ``horizon``] s.
        """
        state = self.current.initial_state(np.random.default_rng(0))
        if not self.current.is_uniform:
            x_min, x_max, y_min, y_max = self.region
            dx, dy = SPATIAL_CHECK_MARGIN * (x_max - x_min), SPATIAL_CHECK_MARGIN * (y_max - y_min)
            xs = np.linspace(x_min - dx, x_max + dx, SPATIAL_CHECK_POINTS)
            ys = np.linspace(y_min - dy, y_max + dy, SPATIAL_CHECK_POINTS)
            points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
            finite = math.isfinite(horizon)
            with np.errstate(all="ignore"):
                for t in np.linspace(0.0, horizon if finite else 0.0, 65):
                    finite = finite and bool(np.all(np.isfinite(self.current.velocity(state, points, float(t)))))
            require(
                self,
                finite,
                "current",
                f"finite (w(q, t)) over Q plus a margin of {SPATIAL_CHECK_MARGIN:g} of its size and [0, {horizon:.4g}] "
                "s, the episode and the longest trip",
            )
            return
        times = np.linspace(0.0, horizon, 257)
        trips = np.linspace(0.0, max(horizon - self.episode_duration, self.control_period), 65)
        with np.errstate(all="ignore"):
            samples = (
                self.current.uniform_velocity(state, times),
                self.current.displacement(state, 0.0, times),
                self.current.displacement(state, self.episode_duration, trips),
            )
        require(
            self,
            math.isfinite(horizon) and all(np.all(np.isfinite(sample)) for sample in samples),
            "current",
            f"finite (w(t) and D(T)) over [0, {horizon:.4g}] s, the episode and the longest trip",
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
            changes[key] = _override_section(self._field_label, key, getattr(self, key), value)
        if isinstance(changes.get("current"), GriddedCurrent) and "region" not in changes:
            changes["region"] = changes["current"].region  # Q defaults to the data's region
        return dataclasses.replace(self, **changes)


def _outside_caller() -> int:
    """The ``stacklevel`` that points a warning at the first caller outside flowcov_env and dataclasses."""
    internal = (os.path.dirname(os.path.abspath(__file__)), os.path.abspath(dataclasses.__file__))
    frame, level = sys._getframe(1), 1
    while frame.f_back is not None and (
        frame.f_code.co_filename == "<string>" or os.path.abspath(frame.f_code.co_filename).startswith(internal)
    ):
        frame, level = frame.f_back, level + 1
    return level


def _suggest(key: str, known: Any) -> str:
    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _override_section(label: str, key: str, current_value: Any, value: Any) -> Any:
    """Apply a dict override to a nested frozen dataclass, refusing unknown fields and checking the values.

    Errors name the section's path after ``label`` (``scenario 'x': density.weights[0]: ...``).
    """
    if not isinstance(value, dict) or not dataclasses.is_dataclass(current_value):
        return value  # ScenarioConfig checks its own fields
    value = dict(value)
    target = current_value
    # a gridded current is patched by reading it again: a mapping without a kind is gridded data
    if key == "current" and ("kind" in value or isinstance(current_value, GriddedCurrent)):
        kind = value.pop("kind", "gridded")
        kinds = sorted([*CURRENT_KINDS, *CURRENT_SOURCES])
        if not isinstance(kind, str):
            raise TypeError(f"{label}current.kind must be one of {kinds}, got {kind!r}")
        if kind in CURRENT_SOURCES:
            return _read_current(label, kind, value)
        if kind not in CURRENT_KINDS:
            raise ValueError(f"{label}unknown current kind {kind!r}{_suggest(kind, kinds)}; known: {kinds}")
        cls = CURRENT_KINDS[kind]
        target = current_value if type(current_value) is cls else cls()
    names = {f.name for f in dataclasses.fields(target)}
    for name in value:
        if name not in names:
            raise ValueError(
                f"{label}unknown key {key}.{name}{_suggest(name, names)}; known keys of {key}: {sorted(names)}"
            )
    try:
        return dataclasses.replace(target, **check_values(type(target), value))
    except FieldError as error:
        raise error.within(label, key) from None
    except (TypeError, ValueError) as error:  # a section's own check that does not name a path
        if type(error) not in (TypeError, ValueError):
            raise
        raise type(error)(f"{label}{key}: {error}") from error


def _read_current(label: str, kind: str, options: dict[str, Any]) -> GriddedCurrent:
    """The current a data kind's ``options`` read (``current={"kind": "gridded", "path": ..., **options}``).

    Unknown keys and a missing ``path`` are refused naming them, the options are checked by type
    (:class:`~flowcov_env.gridded.GriddedSource`), and the reading's errors are prefixed with ``label``.
    """
    source_type = CURRENT_SOURCES[kind]
    names = [f.name for f in dataclasses.fields(source_type)]
    for name in options:
        if name not in names:
            raise ValueError(
                f"{label}unknown key current.{name}{_suggest(name, names)}; known keys of current (kind {kind!r}): "
                f"{sorted(names)}"
            )
    if "path" not in options:
        raise FieldValueError(
            f"{label}current.path is required: the file the {kind} current is read from, "
            f"current={{'kind': {kind!r}, 'path': 'coast.nc', ...}} (there is no default file)",
            "current.path",
        )
    try:
        source = source_type(**options)
    except FieldError as error:
        raise error.within(label, "current") from None
    try:
        return source.load()
    except FileNotFoundError:
        raise FileNotFoundError(f"{label}current.path: no file {source.path!r} (the {kind} current's data)") from None
    except GriddedDataError as error:
        raise GriddedDataError(f"{label}current: {error}", error.variable, error.coordinate) from None
    except TypeError as error:  # from_path's own argument checks
        raise TypeError(f"{label}current: {error}") from error


def _default() -> ScenarioConfig:
    return ScenarioConfig(
        name="default",
        n_vessels=8,
        region=(0.0, 60.0, 0.0, 60.0),
        grid_cells=64,
        vessel=CYBERSHIP2,
        current=RotaryTidalCurrent(mean=(0.12, 0.05), amplitude=0.15, period=900.0, phase=0.0),
        density=DensityConfig(),
        metric=MetricConfig(kind="warped", speed=1.0),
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
        metric=MetricConfig(kind="warped", speed=3.0),
        control_period=1.0,
        physics_substeps=1,
        max_cycles=2000,
        speed_setpoint_max=3.5,
        yaw_rate_setpoint_max=0.2,
        tracking_gain=0.3,
    )


def _double_gyre() -> ScenarioConfig:
    """The default's 60 m × 60 m CyberShip II set-up in a time-periodic double gyre over Q, travel-time partition.

    :class:`~flowcov_env.currents.DoubleGyre` on Q = [0, 60] × [0, 60] m: amplitude A = 0.125 m/s, wall swing
    ε = 0.1, period 600 s, so the peak speed is A·(H/L)(1 + 2ε) = 0.3 m/s (H/L = 2 on a square). Metric ``"reach"``
    at U = 1 m/s (below the hull's 1.39 m/s top speed, above the peak: the vessels can hold station anywhere),
    the current sampled every 20 s (a 30th of the period), 400 decisions of 1 s.
    """
    return dataclasses.replace(
        _default(),
        name="double_gyre",
        current=DoubleGyre(amplitude=0.125, epsilon=0.1, period=600.0, region=(0.0, 60.0, 0.0, 60.0)),
        metric=MetricConfig(kind="reach", speed=1.0, time_step=20.0),
    )


def _vortex() -> ScenarioConfig:
    """The default's 60 m × 60 m CyberShip II set-up around a steady Lamb–Oseen vortex, travel-time partition.

    :class:`~flowcov_env.currents.LambOseenVortex` at Q's centre (30, 30) m, core radius r_c = 10 m, circulation
    Γ = 29.5 m²/s (counter-clockwise; peak swirl 0.6382·Γ/(2π r_c) ≈ 0.30 m/s at r ≈ 11.2 m) in a weak background
    drift (0.05, 0) m/s: a peak of ≈ 0.35 m/s. Metric ``"reach"`` at U = 1 m/s (below the hull's 1.39 m/s top
    speed, above the peak), the steady field sampled once, 400 decisions of 1 s.
    """
    return dataclasses.replace(
        _default(),
        name="vortex",
        current=LambOseenVortex(centre=(30.0, 30.0), circulation=29.5, core_radius=10.0, background=(0.05, 0.0)),
        metric=MetricConfig(kind="reach", speed=1.0),
    )


def _coastal() -> ScenarioConfig:
    """The default's 60 m × 60 m CyberShip II set-up around an island in a tidal stream, travel-time partition.

    An :class:`~flowcov_env.currents.Island` of radius 8 m centred off Q's centre at (38, 26) m in a
    :class:`~flowcov_env.currents.TidalStream` along x: residual m = 0.05 m/s, amplitude A = 0.25 m/s (a peak of
    0.3 m/s), period 600 s, wavelength 120 m along the stream (Q's 60 m width spans half a wave: its west and
    east edges run in opposite phase). The flow is cut off at the coast (zero on land, not deflected round the
    island: a simplification, see :class:`~flowcov_env.currents.Island`). The land has no density mass, the
    partition never enters it, vessels start at sea and are stopped at the coast (:meth:`Simulation.step
    <flowcov_env.simulation.Simulation.step>`). Metric ``"reach"`` at U = 1 m/s (below the hull's 1.39 m/s top
    speed, above the peak), the current sampled every 20 s (a 30th of the period), 400 decisions of 1 s.
    """
    tide = TidalStream(mean=0.05, amplitude=0.25, period=600.0, wavelength=120.0)
    return dataclasses.replace(
        _default(),
        name="coastal",
        current=Island(flow=tide, centre=(38.0, 26.0), radius=8.0),
        metric=MetricConfig(kind="reach", speed=1.0, time_step=20.0),
    )


def _dataset(**overrides: Any) -> ScenarioConfig:
    """Eight 10 m survey ASVs covering a km-scale coastal box of gridded current data, travel-time partition.

    The current is read from a file by the override ``current={"kind": "gridded", "path": ..., **options}``
    (the options of :class:`~flowcov_env.gridded.GriddedSource`: ``region`` m or ``region_lonlat`` degrees to
    crop, ``origin``, ``start``, ``depth``, ``variables``, ``mask``, ``velocity_units``, ``engine``; a mapping
    without ``kind`` is gridded data), or given as a :class:`~flowcov_env.gridded.GriddedCurrent`. There is no
    default file: without it the preset is refused naming ``current.path``. Q is the current's region (the
    data's extent, or the region it was read for) unless ``region`` is given, which must lie within the data;
    land comes from the data (NaN or a mask): no density mass there, never entered by the partition, starts
    at sea, vessels stopped at the coast.

    The rest is fixed, the ``zuo2016`` fleet at km scale: 8 × ``ASV_10M`` (3.93 m/s at full thrust, RK4 at
    1 s, decisions every 1 s), metric ``"reach"`` at U = 3 m/s with the current sampled every 600 s (a sixth
    of the hourly spacing of ocean-model output; set ``metric.time_step`` for finer data), 3600 decisions
    (1 h of tide: the data's time axis must cover it from ``start``), a 64² grid, velocity set-points up to
    3.5 m/s and 0.2 rad/s tracked at 0.3/s, and waypoints of up to ±300 m per axis held 30 s, approached at
    0.01/s up to 3 m/s and reached within 30 m. A current whose peak over Q is not below U is refused (raise
    ``metric.speed`` up to the hull's top speed, or crop the data to calmer water).
    """
    label = "scenario 'dataset': "
    current = overrides.get("current")
    if current is None:
        raise FieldValueError(
            f"{label}current.path is required: the dataset preset reads its current from a file, "
            "make_scenario('dataset', current={'kind': 'gridded', 'path': 'coast.nc'}) "
            "(or current=GriddedCurrent(...)); there is no default file",
            "current.path",
        )
    if isinstance(current, dict):
        current = {"kind": "gridded", **current}  # the preset's current is gridded data
        kind = current["kind"]
        if not isinstance(kind, str) or kind not in CURRENT_SOURCES:
            error = ValueError if isinstance(kind, str) else TypeError
            raise error(f"{label}current.kind must be 'gridded' (the dataset preset reads its current), got {kind!r}")
    elif not isinstance(current, GriddedCurrent):
        raise FieldTypeError(
            f"{label}current must be a GriddedCurrent or {{'kind': 'gridded', 'path': ...}}, got "
            f"{type(current).__name__}",
            "current",
        )
    template = ScenarioConfig(
        name="dataset",
        n_vessels=8,
        region=(0.0, 10_000.0, 0.0, 10_000.0),  # replaced by the current's region, or the one given
        grid_cells=64,
        vessel=ASV_10M,
        current=ZeroCurrent(),  # replaced by the data
        density=DensityConfig(),
        metric=MetricConfig(kind="reach", speed=3.0, time_step=600.0),
        control_period=1.0,
        physics_substeps=1,
        max_cycles=3600,
        waypoint=WaypointConfig(
            hold=30.0, reach=300.0, speed_gain=0.01, speed_max=3.0, yaw_gain=0.5, arrival_radius=30.0
        ),
        speed_setpoint_max=3.5,
        yaw_rate_setpoint_max=0.2,
        tracking_gain=0.3,
    )
    return template.replace(**{**overrides, "current": current})


#: Named presets. See README "Scenarios" for each one's units and the choices behind ``zuo2016``.
SCENARIOS = {
    "default": _default,
    "still_water": _still_water,
    "zuo2016": _zuo2016,
    "gauss_markov": _gauss_markov,
    "strong_current": _strong_current,
    "double_gyre": _double_gyre,
    "vortex": _vortex,
    "coastal": _coastal,
}


#: Presets that need data given by an override (``make_scenario("dataset", current={"kind": "gridded", "path":
#: ...})``): name → a function of the overrides. Not in :data:`SCENARIOS`, whose presets need nothing else.
DATA_SCENARIOS: dict[str, Callable[..., ScenarioConfig]] = {
    "dataset": _dataset,
}


def make_scenario(name: str = "default", **overrides: Any) -> ScenarioConfig:
    """The preset ``name`` (of :data:`SCENARIOS` or :data:`DATA_SCENARIOS`) with keyword ``overrides`` (see the
    module docstring).
    """
    if name in DATA_SCENARIOS:
        return DATA_SCENARIOS[name](**overrides)
    if name not in SCENARIOS:
        known = sorted([*SCENARIOS, *DATA_SCENARIOS])
        raise ValueError(f"unknown scenario {name!r}{_suggest(name, known)}; known: {known}")
    return SCENARIOS[name]().replace(**overrides)
