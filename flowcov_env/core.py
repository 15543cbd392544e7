"""The step pipeline of the environment as pure functions over a leading batch axis.

One decision flows one way:

    actions (B, n, 2), validated once
      → :func:`integrate`      the vessels over one control period (RK4 substeps, current at the vessels)
      → :func:`stop_on_land`   vessels that would end a control period on land keep their last position, u = v = 0
      → :func:`advance_current` a stochastic current's state
      → :func:`partition`      labels, masses, centroids, cell costs and H, computed once
      → :func:`rewards`        (B, n)
      → :func:`observe`        (B, n, obs) float32, reusing the partition
      → :func:`global_state`   (B, state) for centralised critics (:class:`~flowcov_env.observation.StateLayout`)

In waypoint mode :func:`waypoint_setpoints` turns the held waypoints into velocity set-points before each
control period of the step. :class:`flowcov_env.simulation.Simulation` holds the state of B copies and
strings these functions into one step; both :class:`flowcov_env.env.FlowCoverageEnv` (B = 1) and
:class:`flowcov_env.batched.BatchedFlowCoverageEnv` step through it, so the physics, the partition, the
reward and the observation exist once. Nothing here keeps state between calls except
:class:`StepModel`'s cache of the current's panels (a pure function of the time).

The compiled kernels (numba) are used where they apply, and the numpy references otherwise
(``StepModel(use_kernels=False)``, or ``FLOWCOV_NUMBA=0``). A spatially uniform current w(t) is tabulated at the
RK4 stage times and handed to the compiled integrator; a spatial field w(q, t) (``current.is_uniform`` False) is
evaluated at every vessel's own position at every RK4 stage (compiled for the analytic fields of
:mod:`flowcov_env.currents`, by the numpy integrator for others), and the vessels observe it where they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flowcov_env._numba import HAVE_NUMBA
from flowcov_env.caching import TimeCache
from flowcov_env.density import mixture_density, mixture_density_kernel, mixture_density_parallel
from flowcov_env.observation import (
    ObservationLayout,
    ObservationScales,
    StateLayout,
    build_observations,
    build_observations_compiled,
)
from flowcov_env.partition import CellStatistics, FastPartition, Grid, MetricConfig, partition_statistics
from flowcov_env.partition.reach import ReachConfig, reach_partition
from flowcov_env.scenarios import ScenarioConfig
from flowcov_env.validation import FieldValueError
from flowcov_env.vessel import (
    integrate_field_kernel,
    integrate_field_parallel,
    integrate_uniform_kernel,
    integrate_uniform_parallel,
    rk4_substep,
    state_is_sound,
    velocity_tracking_input,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "DIVERGENCE_FACTOR",
    "StepModel",
    "EpisodeStart",
    "draw_episode",
    "draw_episodes",
    "grid_density",
    "integrate",
    "stop_on_land",
    "on_land",
    "advance_current",
    "partition",
    "rewards",
    "distance_outside",
    "observe",
    "global_state",
    "observation_scales",
    "waypoint_targets",
    "waypoint_setpoints",
    "current_at_vessels",
    "costs_without_each",
]

#: |u| or |v| beyond this multiple of the full-thrust speed is a numerical blow-up, not physics.
DIVERGENCE_FACTOR = 50.0


#: Most redraws of a start position that fell on land before the draw is refused (land covers almost all of Q).
START_REDRAWS = 1000


#: Decision times whose currents and panels :meth:`StepModel.prefetch` computes ahead (the time cache
#: holds 32 768 entries; about 4 per decision).
PREFETCH_DECISIONS = 4096


@dataclass(frozen=True)
class StepModel:
    """What a scenario's step needs besides the state, derived once from its config.

    Attributes:
        config: the scenario.
        use_kernels: run the compiled kernels (default: when numba is available).

    ``land`` is the grid's land mask (C,) bool, from a current that knows land (``current.has_land``, e.g.
    :class:`~flowcov_env.currents.Island`, :class:`~flowcov_env.gridded.GriddedCurrent`), None when no grid point
    is land. The vessels' land is the current's own (:func:`on_land`), whatever the grid holds.
    """

    config: ScenarioConfig
    use_kernels: bool = HAVE_NUMBA
    grid: Grid = field(init=False)
    grid_points: FloatArray = field(init=False)
    observation_layout: ObservationLayout = field(init=False)
    state_layout: StateLayout = field(init=False)
    action_scale: FloatArray = field(init=False)
    setpoint_scale: FloatArray = field(init=False)
    area: float = field(init=False)
    sigmas: FloatArray = field(init=False)
    speed_bound: float = field(init=False)
    speed_limit: float = field(init=False)
    fast_partition: FastPartition | None = field(init=False)
    field_kernel: tuple[int, FloatArray] | None = field(init=False, repr=False, compare=False)
    cache: TimeCache = field(init=False, repr=False, compare=False)
    region_low: FloatArray = field(init=False, repr=False)
    region_high: FloatArray = field(init=False, repr=False)
    land: NDArray[np.bool_] | None = field(init=False, repr=False, compare=False)
    reach_config: ReachConfig | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        config = self.config
        use = bool(self.use_kernels and HAVE_NUMBA)
        set_ = object.__setattr__
        set_(self, "use_kernels", use)
        grid = Grid(config.region, config.grid_cells, config.grid_cells)
        set_(self, "grid", grid)
        points = grid.points
        points.setflags(write=False)
        set_(self, "grid_points", points)
        land = None
        if config.current.has_land:
            land = np.asarray(config.current.land_mask(grid), dtype=np.bool_).reshape(grid.n_cells)
            land = np.ascontiguousarray(land) if land.any() else None
            if land is not None:
                land.setflags(write=False)
                if land.all():
                    raise FieldValueError(f"scenario {config.name!r}: current: every grid point is land", "current")
        set_(self, "land", land)
        set_(self, "observation_layout", ObservationLayout(config.n_vessels, tuple(config.observation_extras)))
        set_(self, "state_layout", StateLayout(config.n_vessels, config.density.n_kernels))
        set_(self, "action_scale", np.array([config.vessel.thrust_max, config.vessel.torque_max]))
        set_(self, "setpoint_scale", np.array([config.speed_setpoint_max, config.yaw_rate_setpoint_max]))
        x_min, x_max, y_min, y_max = config.region
        set_(self, "area", (x_max - x_min) * (y_max - y_min))
        set_(self, "region_low", np.array([x_min, y_min]))
        set_(self, "region_high", np.array([x_max, y_max]))
        set_(self, "sigmas", config.density.sigmas(config.region))
        set_(self, "speed_limit", DIVERGENCE_FACTOR * config.vessel.max_surge_speed * (1 + config.parameter_spread))
        # the peak current over any trip that starts within an episode (trips are shorter than an episode)
        set_(self, "speed_bound", float(config.current.max_speed(2.0 * config.episode_duration)))
        cache = TimeCache()  # values that are pure functions of the time (stateless currents), shared below
        set_(self, "cache", cache)
        if config.metric.kind == "warped" and not config.current.is_uniform:
            raise FieldValueError(
                f"scenario {config.name!r}: metric.kind 'warped' (the flow-warped partition) needs a spatially "
                f"uniform current, its drift D(T); {type(config.current).__name__} varies over Q: use metric kind "
                "'reach' (the travel-time partition)",
                "metric.kind",
            )
        fast = None
        if use and config.metric.kind != "reach":  # the travel-time partition has its own kernels, nothing to build
            fast = FastPartition(grid, config.n_vessels, config.metric, config.current, self.speed_bound, cache=cache)
        set_(self, "fast_partition", fast)
        reach = config.metric.reach_config(steady=config.current.is_steady) if config.metric.kind == "reach" else None
        set_(self, "reach_config", reach)  # built once: the travel-time graph's configuration
        spatial = not config.current.is_uniform and use
        set_(self, "field_kernel", config.current.kernel_spec() if spatial else None)

    @property
    def n_vessels(self) -> int:
        return self.config.n_vessels

    def prefetch(self) -> None:
        """Fill the time caches (currents at the RK4 stages, w(t), the partition's panels) for the first
        ``PREFETCH_DECISIONS`` decision times of an episode at once, for a stateless current; a no-op after the
        first call. Later times are computed when first needed (memory does not grow with ``max_cycles``).
        """
        config = self.config
        if ("prefetched",) in self.cache or not self.use_kernels:
            return
        self.cache.put(("prefetched",), True)
        if config.current.state_size != 0 or not config.current.is_uniform:
            return
        times, t = [], 0.0
        for _ in range(min(config.max_cycles, PREFETCH_DECISIONS) + 1):  # the clock, added up as the envs add it
            times.append(t)
            t += config.control_period
        times = np.array(times)
        h = config.control_period / config.physics_substeps
        none = np.zeros((times.size, 0))
        stages = _stage_currents_now(config.current, none, times, h, config.physics_substeps)
        w = np.asarray(config.current.uniform_velocity(none, times)).reshape(-1, 2)
        for k, value in enumerate(times.tolist()):
            self.cache.put(("stages", value), np.ascontiguousarray(stages[k : k + 1]))
            self.cache.put(("w", value), np.ascontiguousarray(w[k : k + 1]))
        if self.fast_partition is not None:
            self.fast_partition.prefetch(times)


@dataclass
class EpisodeStart:
    """One copy's draws at reset (no batch axis), in the order the generator produces them."""

    eta: FloatArray  # (n, 3)
    coefficients: FloatArray  # (n, 6)
    kernel_centres: FloatArray  # (m, 2)
    kernel_weights: FloatArray  # (m,)
    density_grid: FloatArray  # (C,)
    current_state: FloatArray  # (k,)
    cost_reference: float  # H_ref
    density_peak: float  # max φ on the grid


def draw_episode(model: StepModel, rng: np.random.Generator) -> EpisodeStart:
    """Starting state of one episode from ``rng``: positions, headings, coefficients, density, current.

    Vessels at rest at uniform positions in Q with uniform headings (a position on land, :func:`on_land`, is
    drawn again from the same generator until it is at sea, at most ``START_REDRAWS`` times); each coefficient scaled by
    U(1 − s, 1 + s) when the scenario has a parameter spread s; the density and the current's state as
    their configs draw them. H_ref = M_Q·|Q|/n.
    """
    return draw_episodes(model, [rng])[0]


def draw_episodes(model: StepModel, rngs: list[np.random.Generator]) -> list[EpisodeStart]:
    """:func:`draw_episode` for each generator (the same draws, in the same order, from each), with the
    density of every episode on the grid computed in one pass over all of them (same values).
    """
    starts = [_draw(model, rng) for rng in rngs]
    if not starts:
        return starts
    grids = grid_density(
        model, np.stack([s.kernel_centres for s in starts]), np.stack([s.kernel_weights for s in starts])
    )
    scale = model.grid.cell_area * model.area / model.config.n_vessels
    if model.land is not None:
        grids[:, model.land] = 0.0  # no mass on land (the partition's density input)
    for start, density_grid in zip(starts, grids, strict=True):
        start.density_grid = density_grid
        start.cost_reference = float(density_grid.sum() * scale)
        start.density_peak = float(density_grid.max())
    return starts


def _draw(model: StepModel, rng: np.random.Generator) -> EpisodeStart:
    """One episode's random draws; the density grid and what derives from it are filled in later."""
    config, n = model.config, model.config.n_vessels
    x_min, x_max, y_min, y_max = config.region
    positions = rng.uniform([x_min, y_min], [x_max, y_max], size=(n, 2))
    if config.current.has_land:
        for _ in range(START_REDRAWS):
            ashore = np.flatnonzero(on_land(model, positions))
            if ashore.size == 0:
                break
            positions[ashore] = rng.uniform([x_min, y_min], [x_max, y_max], size=(ashore.size, 2))
        else:
            raise ValueError(
                f"scenario {config.name!r}: no start at sea for a vessel in {START_REDRAWS} draws; "
                "the current's land covers (almost) all of Q"
            )
    headings = rng.uniform(-math.pi, math.pi, size=(n, 1))
    spread = config.parameter_spread
    if spread > 0:
        coefficients = config.vessel.coefficients * rng.uniform(1 - spread, 1 + spread, size=(n, 6))
    else:
        coefficients = np.broadcast_to(config.vessel.coefficients, (n, 6)).copy()
    centres, weights = config.density.sample(config.region, rng)
    current_state = config.current.initial_state(rng)
    return EpisodeStart(
        eta=np.concatenate([positions, headings], axis=-1),
        coefficients=coefficients,
        kernel_centres=centres,
        kernel_weights=weights,
        density_grid=None,
        current_state=current_state,
        cost_reference=math.nan,
        density_peak=math.nan,
    )


def grid_density(model: StepModel, centres: FloatArray, weights: FloatArray) -> FloatArray:
    """φ on the grid, (B, C), for kernel centres (B, m, 2) and weights (B, m); each copy's values do not
    depend on the others (the compiled kernel sums point by point; the numpy path goes copy by copy).
    """
    points = model.grid_points
    if model.use_kernels:
        out = np.empty((centres.shape[0], points.shape[0]))
        mixture_density_kernel(
            np.broadcast_to(points, (centres.shape[0],) + points.shape), centres, model.sigmas, weights, out
        )
        return out
    return np.stack([mixture_density(points, c, model.sigmas, w) for c, w in zip(centres, weights, strict=True)])


def integrate(
    model: StepModel,
    eta: FloatArray,
    nu: FloatArray,
    coefficients: FloatArray,
    action: FloatArray,
    current_state: FloatArray,
    t: FloatArray,
    parallel: bool = False,
    velocity: bool | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The vessels one control period later: new η (headings wrapped to [−π, π)), ν, the mean input
    (N, N·m) over the period, and the vessels whose state diverged (B, n), which the caller must refuse.

    Args:
        eta, nu: (B, n, 3); coefficients (B, n, 6); action (B, n, 2) in [−1, 1]; current_state (B, k);
            t (B,) s.
        velocity: the action is a velocity-mode set-point (default: unless the scenario is in thrust mode;
            waypoint mode steps through velocity set-points).
    """
    config = model.config
    h = config.control_period / config.physics_substeps
    if velocity is None:
        velocity = config.action_mode != "thrust"
    if not velocity:
        tau = action * model.action_scale
        setpoint = tau
    else:
        setpoint = model.setpoint_scale * np.where(action[..., :1] < 0, [0.25, 1.0], 1.0) * action
        tau = setpoint
    if model.use_kernels and config.current.is_uniform:
        eta_out, nu_out, tau_mean = np.empty_like(eta), np.empty_like(nu), np.empty(action.shape)
        sound = np.empty(action.shape[:-1], dtype=np.bool_)
        run = integrate_uniform_parallel if parallel and eta.shape[0] > 1 else integrate_uniform_kernel
        run(
            eta,
            nu,
            coefficients,
            tau,
            setpoint,
            velocity,
            config.vessel.coefficients,
            float(config.tracking_gain),
            model.action_scale,
            _stage_currents(model, current_state, t, h, config.physics_substeps),
            h,
            model.speed_limit,
            eta_out,
            nu_out,
            tau_mean,
            sound,
        )
    elif model.field_kernel is not None:  # an analytic spatial field, felt at each vessel at every stage
        eta_out, nu_out, tau_mean = np.empty_like(eta), np.empty_like(nu), np.empty(action.shape)
        sound = np.empty(action.shape[:-1], dtype=np.bool_)
        run = integrate_field_parallel if parallel and eta.shape[0] > 1 else integrate_field_kernel
        code, field_parameters = model.field_kernel
        run(
            eta,
            nu,
            coefficients,
            tau,
            setpoint,
            velocity,
            config.vessel.coefficients,
            float(config.tracking_gain),
            model.action_scale,
            code,
            field_parameters,
            np.ascontiguousarray(t, dtype=np.float64),
            config.physics_substeps,
            h,
            model.speed_limit,
            eta_out,
            nu_out,
            tau_mean,
            sound,
        )
    else:  # the numpy reference (any current: a spatial one is felt at each vessel at every stage)
        eta_out, nu_out, tau_mean = _integrate_numpy(
            model, eta, nu, coefficients, tau, setpoint, current_state, t, h, velocity
        )
        sound = state_is_sound(*np.moveaxis(eta_out, -1, 0), *np.moveaxis(nu_out, -1, 0), model.speed_limit)
    bad = ~sound
    np.mod(eta_out[..., 2] + math.pi, 2 * math.pi, out=eta_out[..., 2])
    eta_out[..., 2] -= math.pi
    return eta_out, nu_out, tau_mean, bad


def _stage_currents(model, current_state, t, h, substeps) -> FloatArray:
    """The current w at the start, middle and end of every substep, (B, S, 3, 2), at the times RK4 evaluates it."""
    current = model.config.current
    return _by_time(
        model, "stages", current_state, t, lambda state, times: _stage_currents_now(current, state, times, h, substeps)
    )


def _by_time(model: StepModel, name: str, current_state: FloatArray, t: FloatArray, compute) -> FloatArray:
    """``compute(state, t)`` with a leading batch axis, cached by time for a stateless current (copies in
    lockstep share one entry).
    """
    if current_state.shape[-1] != 0 or not (t.shape[0] == 1 or t.min() == t.max()):
        return compute(current_state, t)
    key = (name, float(t[0]))
    value = model.cache.get(key)
    if value is None:
        value = model.cache.put(key, np.ascontiguousarray(compute(current_state[:1], t[:1])))
    return value if t.shape[0] == 1 else np.broadcast_to(value, (t.shape[0],) + value.shape[1:])


def _stage_currents_now(current, current_state, t, h, substeps) -> FloatArray:
    starts = t[None, :] + (np.arange(substeps) * h)[:, None]  # (S, B): t + s·h, as the reference adds it
    times = np.stack([starts, starts + 0.5 * h, starts + h], axis=1)  # (S, 3, B)
    w = np.asarray(current.uniform_velocity(current_state, times))
    w = np.broadcast_to(w, (substeps, 3) + current_state.shape[:-1] + (2,))
    return np.ascontiguousarray(np.moveaxis(w, 2, 0))


def _integrate_numpy(model, eta, nu, coefficients, tau, setpoint, current_state, t, h, velocity):
    """The numpy reference integrator (the current felt at each vessel's position at every RK4 stage)."""
    config = model.config
    current = config.current

    def current_at(points: FloatArray, time: FloatArray) -> FloatArray:
        return current.velocity(current_state, points, time)

    tau_sum = np.zeros_like(tau)
    with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is detected and reported by the caller
        for substep in range(config.physics_substeps):
            if velocity:
                tau = velocity_tracking_input(
                    nu, setpoint, config.vessel.coefficients, config.tracking_gain, model.action_scale
                )
            eta, nu = rk4_substep(eta, nu, tau, coefficients, current_at, t + substep * h, h)
            tau_sum = tau_sum + tau
    return eta, nu, tau_sum / config.physics_substeps


def on_land(model: StepModel, positions: FloatArray) -> NDArray[np.bool_]:
    """Whether each position (…, 2) m is on the current's land (``current.land``), the shape of
    ``positions[..., 0]``; all False for a scenario without land. The current's land, not the grid's: an island
    smaller than a grid cell holds no grid point and is still land for the vessels.
    """
    if not model.config.current.has_land:
        return np.zeros(positions.shape[:-1], dtype=np.bool_)
    return np.asarray(model.config.current.land(positions), dtype=np.bool_)


def stop_on_land(
    model: StepModel, eta: FloatArray, eta_next: FloatArray, nu_next: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Vessels whose new position after a control period is on land are stopped at the coast: they keep their
    last position at sea, turn to their new heading and keep their yaw rate, and lose their surge and sway
    velocities (u = v = 0). Keeping the turn lets a vessel pressed against the coast by the current come about
    and leave under its own thrust; restoring the whole last pose pinned it there for hundreds of decisions.
    Returns the new η and ν (B, n, 3) and the contacts (B, n) bool (all False, the arrays unchanged, without land).
    """
    contact = on_land(model, eta_next[..., :2])
    if not contact.any():
        return eta_next, nu_next, contact
    keep = contact[..., None]
    eta_out = eta_next.copy()
    eta_out[..., :2] = np.where(keep, eta[..., :2], eta_next[..., :2])
    nu_out = nu_next.copy()
    nu_out[..., :2] = np.where(keep, 0.0, nu_next[..., :2])
    return eta_out, nu_out, contact


def advance_current(
    model: StepModel, current_state: FloatArray, t: FloatArray, rngs: list[np.random.Generator]
) -> FloatArray:
    """The current's state one control period later, copy b drawing from ``rngs[b]``."""
    if current_state.shape[-1] == 0:
        return current_state  # deterministic currents carry no state and draw nothing
    current, dt = model.config.current, model.config.control_period
    return np.stack([current.advance(current_state[b], float(t[b]), dt, rngs[b]) for b in range(len(rngs))])


def partition(
    model: StepModel,
    positions: FloatArray,
    density_grid: FloatArray,
    current_state: FloatArray,
    t: FloatArray,
    parallel: bool = False,
) -> CellStatistics:
    """Labels, masses, centroids, cell costs of B copies (positions (B, n, 2) m, density (B, C), t (B,)).

    Metric kind ``"reach"`` runs the travel-time partition (:func:`flowcov_env.partition.reach.reach_partition`)
    through the current, uniform or spatial: there points no vessel reaches (water the land cuts off) are
    legitimate, label −1, their mass in ``unreachable_mass``, at the saturated cost in ``unreached_cost``. Land
    (``model.land``) is never entered: label −1 and (the density being zero there) no mass. The other metrics
    ignore the land in their costs; its zero density keeps it out of every cell's mass and H.

    Raises:
        FloatingPointError: with the Euclidean or warped metric, a point of Q has no finite travel cost (a
            validated scenario's current never beats U, so every point is reachable: anything else is a numerical
            failure, not a free cell).
    """
    if model.config.metric.kind == "reach":
        return _reach(model, positions, density_grid, current_state, t, parallel)
    if model.fast_partition is not None:
        stats = model.fast_partition(positions, density_grid, current_state, t, parallel=parallel)
    else:
        config = model.config
        stats = partition_statistics(
            model.grid, positions, density_grid, config.metric, config.current, current_state, t, use_kernel=False
        )
    return _require_reachable(stats, t)


def _reach(
    model: StepModel,
    positions: FloatArray,
    density_grid: FloatArray,
    current_state: FloatArray,
    t: FloatArray,
    parallel: bool = False,
) -> CellStatistics:
    """The travel-time partition of B copies (metric kind ``"reach"``), f = (U·T)², T s through the flow."""
    config = model.config
    metric = config.metric
    return reach_partition(
        model.grid,
        positions,
        density_grid,
        metric.speed,
        config.current,
        current_state,
        t,
        land=model.land,
        config=model.reach_config,
        parallel=bool(parallel and positions.shape[0] > 1),
    )


def _require_reachable(stats: CellStatistics, t: FloatArray, metric: MetricConfig | None = None) -> CellStatistics:
    """``stats`` unchanged when every grid point has an owner, or for metric kind ``"reach"`` (where unreached
    points are legitimate); else a FloatingPointError naming the copy.
    """
    if metric is not None and metric.kind == "reach":
        return stats
    if np.any(stats.labels < 0):
        b = int(np.flatnonzero((stats.labels < 0).any(axis=-1))[0])
        count = int((stats.labels[b] < 0).sum())
        raise FloatingPointError(
            f"the partition of copy {b} at t = {float(t[b]):.6g} s has {count} grid points with no finite travel "
            "time from any vessel; the travel cost failed numerically"
        )
    return stats


def distance_outside(model: StepModel, positions: FloatArray) -> FloatArray:
    """Distance of each vessel outside Q (0 inside), m, the shape of ``positions[..., 0]``."""
    low, high = model.region_low, model.region_high
    excess = np.maximum(np.maximum(low - positions, positions - high), 0.0)
    return np.hypot(excess[..., 0], excess[..., 1])


def rewards(
    model: StepModel,
    cost: FloatArray,
    previous_cost: FloatArray,
    cell_costs: FloatArray,
    positions: FloatArray,
    cost_reference: FloatArray,
    costs_without: FloatArray | None = None,
) -> FloatArray:
    """Per-vessel rewards (B, n) of the scenario's reward mode (env docstring, Rewards).

    Args:
        cost, previous_cost: (B,) H now and one decision ago; cell_costs (B, n); positions (B, n, 2);
            cost_reference: (B,) H_ref.
        costs_without: (B, n) H of the fleet without each vessel (:func:`costs_without_each`), for
            ``reward="difference"``.
    """
    config, n = model.config, model.config.n_vessels
    href = cost_reference[:, None]
    if config.reward == "team":
        values = np.broadcast_to(-cost[:, None] / href, cell_costs.shape)
    elif config.reward == "improvement":
        values = np.broadcast_to((previous_cost[:, None] - cost[:, None]) / href, cell_costs.shape)
    elif config.reward == "difference":
        values = (costs_without - cost[:, None]) / href
    else:
        values = -n * cell_costs / href
    outside = distance_outside(model, positions) / math.sqrt(model.area / n)
    if config.boundary_penalty_shape == "saturating":
        outside = np.tanh(outside)
    return values - config.boundary_penalty * outside


def costs_without_each(
    model: StepModel,
    positions: FloatArray,
    density_grid: FloatArray,
    current_state: FloatArray,
    t: FloatArray,
    parallel: bool = False,
) -> FloatArray:
    """H of each copy's fleet with vessel i taken out, (B, n): the other n − 1 vessels partition Q alone.

    H_{−i} − H is vessel i's marginal contribution (the difference reward): it depends on vessel i's action
    exactly as −H does, while the other vessels' share of the noise largely cancels.
    """
    batch, n = positions.shape[:2]
    keep = ~np.eye(n, dtype=bool)
    reduced = positions[:, None, :, :].repeat(n, axis=1)[:, keep].reshape(batch * n, n - 1, 2)
    repeat = np.repeat(np.arange(batch), n)
    stats = _partition_of(model, n - 1)(reduced, density_grid[repeat], current_state[repeat], t[repeat], parallel)
    return _require_reachable(stats, t[repeat], model.config.metric).total_cost.reshape(batch, n)


def _partition_of(model: StepModel, n_vessels: int):
    """The scenario's partition for fleets of ``n_vessels`` (sharing the model's cache), made once."""
    key = ("partition of", n_vessels)
    engine = model.cache.get(key)
    if engine is None:
        config = model.config
        if config.metric.kind == "reach":

            def engine(positions, density, current_state, t, parallel=False):
                return _reach(model, positions, density, current_state, t, parallel)

        elif model.use_kernels:
            engine = FastPartition(
                model.grid, n_vessels, config.metric, config.current, model.speed_bound, cache=model.cache
            )
        else:

            def engine(positions, density, current_state, t, parallel=False):
                return partition_statistics(
                    model.grid, positions, density, config.metric, config.current, current_state, t, use_kernel=False
                )

        model.cache.put(key, engine)
    return engine


def observation_scales(model: StepModel, density_peak: float | FloatArray) -> ObservationScales:
    """The observation's divisors (:mod:`flowcov_env.observation`); ``density_peak`` per copy or one."""
    config = model.config
    x_min, x_max, y_min, y_max = config.region
    half = (0.5 * (x_max - x_min), 0.5 * (y_max - y_min))
    return ObservationScales(
        centre_m=(0.5 * (x_min + x_max), 0.5 * (y_min + y_max)),
        half_extent_m=half,
        relative_m=max(half),
        speed_mps=config.vessel.max_surge_speed,
        yaw_rate_radps=config.vessel.max_yaw_rate,
        current_mps=config.metric.speed,
        density_peak=density_peak,
        episode_cycles=config.max_cycles,
    )


def measured_density(
    model: StepModel, positions: FloatArray, centres: FloatArray, weights: FloatArray, parallel: bool = False
) -> FloatArray:
    """φ at each vessel (B, n) for per-copy kernels centres (B, m, 2) and weights (B, m)."""
    if model.use_kernels:
        out = np.empty(positions.shape[:-1])
        run = mixture_density_parallel if parallel and positions.shape[0] > 1 else mixture_density_kernel
        run(positions, centres, model.sigmas, weights, out)
        return out
    return mixture_density(positions, centres, model.sigmas, weights)


def observe(
    model: StepModel,
    scales: ObservationScales,
    eta: FloatArray,
    nu: FloatArray,
    current_state: FloatArray,
    t: FloatArray,
    centres: FloatArray,
    weights: FloatArray,
    cycle: FloatArray,
    centroids: FloatArray | None,
    parallel: bool = False,
) -> NDArray[np.float32]:
    """Observations (B, n, obs) float32 (layout: :class:`~flowcov_env.observation.ObservationLayout`).

    ``scales.density_peak`` is one value per copy ((B,)) or shared; ``parallel`` spreads the copies over
    the cores (the same values).
    """
    positions = eta[..., :2]
    phi = measured_density(model, positions, centres, weights, parallel)
    current = model.config.current
    if model.use_kernels:
        uniform = current.is_uniform  # a spatial current is observed where each vessel is
        w = current_now(model, current_state, t) if uniform else current.velocity(current_state, positions, t)
        return build_observations_compiled(
            model.observation_layout, scales, eta, nu, w, phi, cycle, centroids, parallel
        )
    w = current.velocity(current_state, positions, t)
    return build_observations(model.observation_layout, scales, eta, nu, w, phi, cycle, centroids)


def current_now(model: StepModel, current_state: FloatArray, t: FloatArray) -> FloatArray:
    """The current "now" for every copy, (B, 2) m/s: w(t) of a uniform current, w at Q's centre of a spatial one
    (cached by time for a stateless current).
    """
    current = model.config.current
    if current.is_uniform:

        def compute(state: FloatArray, times: FloatArray) -> FloatArray:
            return np.asarray(current.uniform_velocity(state, times)).reshape(-1, 2)

    else:
        centre = 0.5 * (model.region_low + model.region_high)

        def compute(state: FloatArray, times: FloatArray) -> FloatArray:
            points = np.broadcast_to(centre, (times.shape[0], 1, 2))
            return np.asarray(current.velocity(state, points, times))[:, 0, :]

    return _by_time(model, "w", current_state, t, compute)


def global_state(
    model: StepModel,
    scales: ObservationScales,
    eta: FloatArray,
    nu: FloatArray,
    current_state: FloatArray,
    t: FloatArray,
    centres: FloatArray,
    weights: FloatArray,
    cycle: FloatArray,
) -> NDArray[np.float32]:
    """Global state (B, size) float32 laid out by :class:`~flowcov_env.observation.StateLayout`: the vessels
    (normalised as in their observations), the density's kernel centres and relative weights, w(t) / U and
    the time fraction, each clipped to its bound.

    For a spatial current, "w(t)" is w at Q's centre (:func:`current_now`): a function of the time alone (and of a
    stochastic field's state), so it carries the field's phase (the gyre's swing, the tide) whatever the vessels
    do; the current at each vessel is in its observation, and the field itself is fixed by the scenario.
    """
    batch = eta.shape[0]
    centre, half = np.asarray(scales.centre_m), np.asarray(scales.half_extent_m)
    positions = (eta[..., :2] - centre) / half
    heading = np.stack([np.cos(eta[..., 2]), np.sin(eta[..., 2])], axis=-1)
    body = nu / np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps])
    phi = measured_density(model, eta[..., :2], centres, weights)
    peak = np.asarray(scales.density_peak, dtype=np.float64).reshape(-1, 1)
    w = current_now(model, current_state, t) / scales.current_mps
    per_vessel = np.concatenate([positions, heading, body, (phi / peak)[..., None]], axis=-1).reshape(batch, -1)
    kernel_centres = ((centres - centre) / half).reshape(batch, -1)
    relative_weights = weights / np.maximum(weights.max(axis=-1, keepdims=True), np.finfo(float).tiny)
    fraction = (np.asarray(cycle, dtype=np.float64) / model.config.max_cycles).reshape(batch, 1)
    low, high = model.state_layout.bounds()
    state = np.concatenate([per_vessel, kernel_centres, relative_weights, w, fraction], axis=-1).astype(np.float32)
    return np.clip(state, low, high)


def current_at_vessels(model: StepModel, current_state: FloatArray, positions: FloatArray, t: FloatArray) -> FloatArray:
    """The current w at each vessel, (B, n, 2) m/s, for positions (B, n, 2): w(t) broadcast (through the time
    cache) for a uniform current, w(p_i, t) at each vessel's own position for a spatial one.
    """
    current = model.config.current
    if not current.is_uniform:
        return np.asarray(current.velocity(current_state, positions, t))
    return np.broadcast_to(current_now(model, current_state, t)[:, None, :], positions.shape)


def waypoint_targets(model: StepModel, positions: FloatArray, action: FloatArray) -> FloatArray:
    """Waypoints p + reach·a clipped to Q, (B, n, 2) m, from positions (B, n, 2) and actions in [−1, 1]²."""
    targets = positions + model.config.waypoint.reach * action
    return np.clip(targets, model.region_low, model.region_high)


def waypoint_setpoints(model: StepModel, eta: FloatArray, targets: FloatArray, current: FloatArray) -> FloatArray:
    """Velocity-mode actions (B, n, 2) in [−1, 1] that steer each vessel to its waypoint (line of sight).

    With d = target − p, the arrival ramp g = clip(‖d‖/R − 1, 0, 1) (R the arrival radius), the ground
    velocity demand v_g = g·min(k_s‖d‖, s_max)·d/‖d‖ and the through-water demand v_w = v_g − w (w the
    current the vessel measures): the bearing error e = wrap(atan2 v_w − ψ), u* = ‖v_w‖·max(cos e, 0) (it
    turns before it runs, ahead only) and r* = k_ψ·e·min(1, ‖v_w‖/(k_s R)) (no turning on the spot
    when nothing is asked). Inside R in still water both are 0; in a current the vessel holds station
    bow into it. Actions are u*/speed_setpoint_max and r*/yaw_rate_setpoint_max, clipped.
    """
    config = model.config
    law = config.waypoint
    d = targets - eta[..., :2]
    distance = np.hypot(d[..., 0], d[..., 1])
    ramp = np.clip(distance / law.arrival_radius - 1.0, 0.0, 1.0)
    ground = ramp * np.minimum(law.speed_gain * distance, law.speed_max) / np.maximum(distance, 1e-12)
    demand = ground[..., None] * d - current
    speed = np.hypot(demand[..., 0], demand[..., 1])
    error = np.arctan2(demand[..., 1], demand[..., 0]) - eta[..., 2]
    error = (error + math.pi) % (2.0 * math.pi) - math.pi
    surge = speed * np.maximum(np.cos(error), 0.0)
    yaw = law.yaw_gain * error * np.minimum(1.0, speed / (law.speed_gain * law.arrival_radius))
    out = np.empty(eta.shape[:-1] + (2,))
    out[..., 0] = np.clip(surge / config.speed_setpoint_max, -1.0, 1.0)
    out[..., 1] = np.clip(yaw / config.yaw_rate_setpoint_max, -1.0, 1.0)
    return out


def unbatched(stats: CellStatistics, index: int = 0) -> CellStatistics:
    """Copy ``index`` of batched statistics (views)."""
    return stats.take(index)
