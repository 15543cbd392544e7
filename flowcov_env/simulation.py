"""The state of B copies of a scenario and the one function that advances them: the step, written once.

:class:`Simulation` owns every array of the state (vessels, coefficients, density, current, clocks,
effort, the partition and the previous cost) with a leading batch axis, and :meth:`Simulation.step`
advances all copies by one env step: the action, already validated (B, n, 2) in [−1, 1], is applied for
one control period, or in waypoint mode turned into waypoints that line-of-sight guidance tracks for
``config.hold_periods`` control periods (a vessel that would end a control period on land is stopped at the
coast, :func:`flowcov_env.core.stop_on_land`); then the current's state, the clock, the partition, the cost
and the rewards follow (:mod:`flowcov_env.core`). A numerical blow-up either raises
:class:`SimulationError` with the state untouched, or freezes the copies that failed at their last
good state and reports them, by ``on_numerical_failure``.

:meth:`Simulation.reset` starts every copy's episode, :meth:`Simulation.restart` some of them (the batched
env's automatic and partial resets), :meth:`Simulation.reseed` re-seeds some copies' generators.

:class:`flowcov_env.env.FlowCoverageEnv` is a B = 1 view of a simulation (dicts of agents) and
:class:`flowcov_env.batched.BatchedFlowCoverageEnv` a B-copy one (arrays, automatic or partial resets);
neither keeps any state of its own beyond what its API adds (tracks, the render window, which copies
have ended).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flowcov_env import core
from flowcov_env.core import StepModel
from flowcov_env.observation import ObservationScales
from flowcov_env.partition import CellStatistics

FloatArray = NDArray[np.float64]

__all__ = [
    "InputTypeError",
    "Simulation",
    "SimulationError",
    "StepOutcome",
    "real_array",
    "validate_action_array",
    "validate_points",
    "validate_seed",
]


class SimulationError(FloatingPointError):
    """The simulated state became non-finite or diverged, or a cost or reward is not finite; the env's state is
    left as it was before the step (a stochastic current's generator excepted).
    """


class InputTypeError(TypeError, ValueError):
    """An argument of the wrong type. A ``TypeError``, and a ``ValueError`` too: the first release refused every
    bad action with ``ValueError``, and code that catches that keeps working.
    """


def real_array(value: object, name: str) -> FloatArray:
    """``value`` as a float64 array; refuses with :class:`InputTypeError` naming ``name`` anything but integers
    and floats: strings, objects, ``None``, booleans (a mask is not an action) and complex numbers (the
    imaginary part would be dropped), and with ``ValueError`` a ragged nesting.
    """
    if isinstance(value, dict):
        raise InputTypeError(f"{name} must be an array of real numbers, got a dict")
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a rectangular array of real numbers: {error}") from None
    if array.dtype.kind not in "iuf":
        kind = {"b": "booleans", "c": "complex numbers"}.get(array.dtype.kind, type(value).__name__)
        raise InputTypeError(f"{name} must be real numbers (int or float), got {kind} of dtype {array.dtype}")
    return array.astype(np.float64)


def validate_points(value: object, name: str, count: int | None = None) -> FloatArray:
    """``value`` as finite float64 points (..., 2) m, exactly (``count``, 2) when ``count`` is given; refuses
    with ``ValueError`` (or :class:`InputTypeError`) naming ``name``.
    """
    points = real_array(value, name)
    expected = "(..., 2)" if count is None else f"({count}, 2)"
    if points.ndim == 0 or points.shape[-1] != 2 or (count is not None and points.shape != (count, 2)):
        raise ValueError(f"{name} must have shape {expected} (x, y in m), got {points.shape}")
    if not np.isfinite(points).all():
        row = tuple(int(i) for i in np.argwhere(~np.isfinite(points).all(axis=-1))[0])
        raise ValueError(f"{name}{list(row)} contains NaN or inf: {points[row].tolist()}")
    return points


def validate_seed(seed: object, name: str = "seed", expected: str = "an int ≥ 0 or None") -> int | None:
    """``seed`` as an int ≥ 0 or None (numpy integers accepted); refuses a bool, a float or any other type
    with :class:`InputTypeError` and a negative integer with ``ValueError``, naming ``name``.
    """
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise InputTypeError(f"{name} must be {expected}, got {type(seed).__name__} {seed!r}")
    if seed < 0:
        raise ValueError(f"{name} must be {expected}, got {seed}")
    return int(seed)


def validate_action_array(actions: object, shape: tuple[int, int, int], agents: Sequence[str]) -> FloatArray:
    """``actions`` as a float64 array of ``shape`` (B, n, 2) clipped to [−1, 1]; refuses a wrong type (a dict:
    use ``step_dict``; strings, objects, booleans, complex numbers) with :class:`InputTypeError`, a wrong
    shape, NaN or inf with ``ValueError`` (naming the copy and the agent).
    """
    if isinstance(actions, dict):
        raise InputTypeError(
            f"actions must be an array of shape (num_envs, n_agents, 2) = {shape}, got a dict; "
            "use step_dict() for actions keyed by agent"
        )
    action = real_array(actions, "actions")
    if action.shape != shape:
        raise ValueError(f"actions must have shape (num_envs, n_agents, 2) = {shape}, got {action.shape}")
    finite = np.isfinite(action).all(axis=-1)
    if not finite.all():
        b, i = np.argwhere(~finite)[0]
        raise ValueError(f"action of copy {b} agent {agents[i]!r} contains NaN or inf: {action[b, i].tolist()}")
    return np.clip(action, -1.0, 1.0, out=action)


@dataclass(frozen=True)
class StepOutcome:
    """What one :meth:`Simulation.step` did to each copy.

    Attributes:
        rewards: (B, n) the step's rewards, finite (a copy that failed: those of the last good state it keeps).
        failed: (B,) the copies whose state diverged (kept at their last good state).
        ended: (B,) the copies whose episode ended: failed, or at ``max_cycles``.
        message: what diverged, where and when ("" when nothing did).
    """

    rewards: FloatArray
    failed: NDArray[np.bool_]
    ended: NDArray[np.bool_]
    message: str


class Simulation:
    """B copies of one scenario, state in arrays with a leading batch axis (see the module docstring).

    Args:
        model: the scenario's :class:`~flowcov_env.core.StepModel`.
        num_copies: B ≥ 1.
        agents: the agents' names, for messages.
        parallel: spread the copies over the cores in the kernels.
    """

    def __init__(self, model: StepModel, num_copies: int, agents: Sequence[str], parallel: bool = False) -> None:
        self.model = model
        self.config = model.config
        self.num_copies = int(num_copies)
        self.agents = list(agents)
        self.parallel = bool(parallel)
        self.rngs = [np.random.default_rng() for _ in range(self.num_copies)]
        B, n, C = self.num_copies, self.config.n_vessels, model.grid.n_cells
        m, k = self.config.density.n_kernels, self.config.current.state_size
        self.eta = np.empty((B, n, 3))
        self.nu = np.zeros((B, n, 3))
        self.coefficients = np.empty((B, n, 6))
        self.centres = np.empty((B, m, 2))
        self.weights = np.empty((B, m))
        self.density = np.empty((B, C))
        self.current_state = np.empty((B, k))
        self.cost_reference = np.empty(B)
        self.density_peak = np.empty(B)
        self.time = np.zeros(B)
        self.cycle = np.zeros(B, dtype=np.int64)
        self.last_tau = np.zeros((B, n, 2))
        self.effort = np.zeros((B, n))
        self.targets = np.zeros((B, n, 2))
        self.on_land = np.zeros((B, n), dtype=bool)
        self.stats: CellStatistics | None = None
        self.previous_cost = np.zeros(B)
        self.scales: ObservationScales | None = None

    # ------------------------------------------------------------------ episodes
    @property
    def started(self) -> bool:
        """Whether :meth:`reset` (or :meth:`set_state` with a started snapshot) has begun an episode."""
        return self.stats is not None

    def require_episode(self, what: str) -> None:
        """Raise ``RuntimeError`` naming ``what`` (a method or property) unless an episode has begun."""
        if self.stats is None:
            raise RuntimeError(f"call reset() before {what}")

    def reset(self, seeds: Sequence[int | None]) -> None:
        """Start every copy's episode; copy b's generator is re-seeded with ``seeds[b]`` unless it is None.

        Raises:
            SimulationError: a copy's start is not finite (e.g. a density without mass in Q: H_ref = 0).
        """
        if len(seeds) != self.num_copies:
            raise ValueError(f"seeds must give one seed (or None) per copy, {self.num_copies}, got {len(seeds)}")
        self.reseed(np.arange(self.num_copies), seeds)
        self.model.prefetch()
        copies = np.arange(self.num_copies)
        self._draw(copies)
        stats = self.partition()
        self._check_start(copies, stats.total_cost)
        self.scales = core.observation_scales(self.model, self.density_peak)
        self.stats = stats
        self.previous_cost = stats.total_cost.copy()

    def reseed(self, copies: NDArray[np.int64], seeds: Sequence[int | None]) -> None:
        """Re-seed the generator of copy ``copies[j]`` with ``seeds[j]`` (an int ≥ 0; None leaves it as it is),
        without touching the state: the copy's next episode start draws from the new generator.
        """
        if len(seeds) != len(copies):
            raise ValueError(f"seeds must give one seed (or None) per copy, {len(copies)}, got {len(seeds)}")
        checked = [validate_seed(seed, f"seed of copy {int(b)}") for b, seed in zip(copies, seeds, strict=True)]
        for b, seed in zip(copies, checked, strict=True):  # all validated first: a bad seed changes nothing
            if seed is not None:
                self.rngs[int(b)] = np.random.default_rng(seed)

    def restart(self, copies: NDArray[np.int64]) -> CellStatistics:
        """Start a new episode in ``copies`` (their generators continue: :meth:`reseed` them first to seed the
        episode); returns their partition. The statistics of the other copies are kept; the step's own are
        replaced by copy, not in place, so arrays handed out before (observations, infos) are not changed.
        """
        self._draw(copies)
        stats = core.partition(
            self.model,
            self.eta[copies, :, :2],
            self.density[copies],
            self.current_state[copies],
            self.time[copies],
            parallel=self.parallel,
        )
        self._check_start(copies, stats.total_cost)
        fields = CellStatistics.field_names()
        merged = {name: getattr(self.stats, name).copy() for name in fields}
        for name in fields:
            merged[name][copies] = getattr(stats, name)
        self.stats = CellStatistics(**merged)
        self.previous_cost = self.previous_cost.copy()
        self.previous_cost[copies] = stats.total_cost
        return stats

    def _check_start(self, copies: NDArray[np.int64], cost: FloatArray) -> None:
        """Raise :class:`SimulationError` unless the new episodes of ``copies`` start finite: H finite, H_ref > 0 and
        the density's peak > 0 (the rewards and observations divide by them).
        """
        href, peak = self.cost_reference[copies], self.density_peak[copies]
        sound = np.isfinite(cost) & np.isfinite(href) & (href > 0) & np.isfinite(peak) & (peak > 0)
        if not sound.all():
            self.stats = None  # the episode cannot go on: every call asks for a reset
            k = int(np.flatnonzero(~sound)[0])
            where = f" of copy {int(copies[k])}" if self.num_copies > 1 else ""
            raise SimulationError(
                f"the episode start{where} is not finite: H = {float(cost[k])!r}, H_ref = {float(href[k])!r}, "
                f"peak density = {float(peak[k])!r} (a density with no mass in Q, or values that overflow)"
            )

    def _draw(self, copies: NDArray[np.int64]) -> None:
        """Draw the starting state of ``copies`` from their generators (the density grids in one pass)."""
        starts = core.draw_episodes(self.model, [self.rngs[int(b)] for b in copies])
        if not starts:
            return
        self.eta[copies] = np.stack([s.eta for s in starts])
        self.nu[copies] = 0.0
        self.coefficients[copies] = np.stack([s.coefficients for s in starts])
        self.centres[copies] = np.stack([s.kernel_centres for s in starts])
        self.weights[copies] = np.stack([s.kernel_weights for s in starts])
        self.density[copies] = np.stack([s.density_grid for s in starts])
        self.current_state[copies] = np.stack([s.current_state for s in starts])
        self.cost_reference[copies] = [s.cost_reference for s in starts]
        self.density_peak[copies] = [s.density_peak for s in starts]
        self.time[copies] = 0.0
        self.cycle[copies] = 0
        self.last_tau[copies] = 0.0
        self.effort[copies] = 0.0
        self.targets[copies] = self.eta[copies, :, :2]
        self.on_land[copies] = False

    # ------------------------------------------------------------------ the step
    def step(self, action: FloatArray) -> StepOutcome:
        """Advance every copy by one env step; ``action`` (B, n, 2) already validated and clipped.

        A copy that fails (``on_numerical_failure="truncate"``) is rewarded for its last good state, the one it
        keeps: never NaN, and never more than staying sound would have earned.

        Land (a current with ``land(points)``, e.g. :class:`~flowcov_env.currents.Island`): a vessel whose
        position after a control period's physics would be on land is stopped at the coast: it keeps its last
        position at sea, takes its new heading and yaw rate, loses its surge and sway (u = v = 0), and
        :attr:`on_land` (B, n) records the contact, True when it happened in any control period of the step
        (``infos()["on_land"]``; the next step's physics starts there, turning but not moving). There is no
        reward penalty for it: the stopped vessel
        loses the step's motion, which the coverage reward already prices.

        Raises:
            SimulationError: a vessel's state diverged and ``on_numerical_failure="raise"``, or (whatever that
                says) a cost or reward came out non-finite from a finite state; nothing changed but a
                stochastic current's generator.
        """
        model, config = self.model, self.config
        waypoint = config.action_mode == "waypoint"
        eta, nu, current_state, time, cycle = self.eta, self.nu, self.current_state, self.time, self.cycle
        effort, tau_mean = self.effort, self.last_tau
        targets = core.waypoint_targets(model, eta[..., :2], action) if waypoint else self.targets
        failed = np.zeros(self.num_copies, dtype=bool)
        contact = np.zeros(eta.shape[:2], dtype=bool)
        message = ""
        for _ in range(config.hold_periods):
            setpoint = action
            if waypoint:
                current = core.current_at_vessels(model, current_state, eta[..., :2], time)
                setpoint = core.waypoint_setpoints(model, eta, targets, current)
            eta_next, nu_next, tau_next, bad = core.integrate(
                model, eta, nu, self.coefficients, setpoint, current_state, time, parallel=self.parallel
            )
            now_failed = bad.any(axis=-1) & ~failed
            if now_failed.any():
                b = int(np.flatnonzero(now_failed)[0])
                message = self._divergence_message(b, time[b], cycle[b], eta_next[b], nu_next[b], bad[b])
                if config.on_numerical_failure == "raise":
                    raise SimulationError(message)
                failed = failed | now_failed
            power = np.sum((tau_next / model.action_scale) ** 2, axis=-1) * config.control_period
            if message:  # a failed copy keeps its last good state for the rest of the step
                keep, moving = failed[:, None, None], ~failed
                eta_next = np.where(keep, eta, eta_next)
                nu_next = np.where(keep, nu, nu_next)
                tau_next = np.where(keep, tau_mean, tau_next)
                effort = effort + power * moving[:, None]
                current_state = self._advance_current(current_state, time, moving)
                time = np.where(moving, time + config.control_period, time)
                cycle = cycle + moving
            else:
                effort = effort + power
                current_state = core.advance_current(model, current_state, time, self.rngs)
                time = time + config.control_period
                cycle = cycle + 1
            eta_next, nu_next, ashore = core.stop_on_land(model, eta, eta_next, nu_next)
            contact = contact | ashore
            eta, nu, tau_mean = eta_next, nu_next, tau_next
        positions = eta[..., :2]
        try:
            stats = core.partition(model, positions, self.density, current_state, time, parallel=self.parallel)
            without = None
            if config.reward == "difference":
                without = core.costs_without_each(model, positions, self.density, current_state, time, self.parallel)
        except FloatingPointError as error:  # the partition failed numerically: refuse the step, change nothing
            raise SimulationError(f"{error}; the env state was not changed") from error
        cost = stats.total_cost
        # the unreached points' cost is shared: the local rewards still sum to the team's
        shares = stats.cell_costs + stats.unreached_cost[:, None] / config.n_vessels
        rewards = core.rewards(model, cost, self.previous_cost, shares, positions, self.cost_reference, without)
        if not np.isfinite(rewards).all():
            raise SimulationError(self._non_finite_message(rewards, cost, time, cycle))
        self.eta, self.nu, self.last_tau, self.effort = eta, nu, tau_mean, effort
        self.current_state, self.time, self.cycle, self.targets = current_state, time, cycle, targets
        self.stats, self.previous_cost, self.on_land = stats, cost, contact
        ended = (self.cycle >= config.max_cycles) | failed
        return StepOutcome(rewards=rewards, failed=failed, ended=ended, message=message)

    def _non_finite_message(self, rewards: FloatArray, cost: FloatArray, time: FloatArray, cycle: FloatArray) -> str:
        b = int(np.flatnonzero(~np.isfinite(rewards).all(axis=-1))[0])
        which = [self.agents[i] for i in np.flatnonzero(~np.isfinite(rewards[b]))]
        where = f" in copy {b}" if self.num_copies > 1 else ""
        return (
            f"non-finite reward{where} at t = {time[b]:.6g} s (cycle {cycle[b]}) for {which}: "
            f"H = {float(cost[b])!r}, H_ref = {float(self.cost_reference[b])!r}, rewards = {rewards[b].tolist()}; "
            "the env state was not changed"
        )

    def _advance_current(self, current_state: FloatArray, time: FloatArray, moving: NDArray[np.bool_]) -> FloatArray:
        """The current's state one control period on, for the copies still ``moving``."""
        if moving.all():
            return core.advance_current(self.model, current_state, time, self.rngs)
        state = current_state.copy()
        index = np.flatnonzero(moving)
        if state.shape[-1] and index.size:
            state[index] = core.advance_current(self.model, state[index], time[index], [self.rngs[b] for b in index])
        return state

    def _divergence_message(
        self, b: int, t: float, cycle: int, eta: FloatArray, nu: FloatArray, bad: NDArray[np.bool_]
    ) -> str:
        which = [self.agents[i] for i in np.flatnonzero(bad)]
        where = f" in copy {b}" if self.num_copies > 1 else ""
        return (
            f"vessel state diverged{where} at t = {t:.6g} s (cycle {cycle}) for {which}: "
            f"eta = {eta[bad].tolist()}, nu = {nu[bad].tolist()}; the env state was not changed"
        )

    # ------------------------------------------------------------------ snapshots
    _STATE_FIELDS = (
        "eta",
        "nu",
        "coefficients",
        "centres",
        "weights",
        "density",
        "current_state",
        "cost_reference",
        "density_peak",
        "time",
        "cycle",
        "last_tau",
        "effort",
        "targets",
        "previous_cost",
    )

    def get_state(self) -> dict[str, Any]:
        """Everything that determines the copies' future (arrays, partition, generators), as plain data: a
        simulation given it by :meth:`set_state` continues bit for bit (a killed training run resumes).
        """
        return {
            "arrays": {name: getattr(self, name).copy() for name in self._STATE_FIELDS},
            "stats": None
            if self.stats is None
            else {name: np.array(value) for name, value in vars(self.stats).items()},
            "rngs": [rng.bit_generator.state for rng in self.rngs],
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot of a simulation of the same scenario and size."""
        for name in self._STATE_FIELDS:
            value = np.asarray(state["arrays"][name])
            if value.shape != getattr(self, name).shape:
                raise ValueError(
                    f"snapshot field {name!r} has shape {value.shape}, this simulation {getattr(self, name).shape}"
                )
            setattr(self, name, value.copy())
        if len(state["rngs"]) != self.num_copies:
            raise ValueError(f"snapshot has {len(state['rngs'])} generators, this simulation {self.num_copies} copies")
        for rng, rng_state in zip(self.rngs, state["rngs"], strict=True):
            rng.bit_generator.state = rng_state
        self.stats = None if state["stats"] is None else CellStatistics(**state["stats"])
        self.scales = core.observation_scales(self.model, self.density_peak)

    # ------------------------------------------------------------------ derived quantities
    def partition(self, positions: FloatArray | None = None) -> CellStatistics:
        """The partition of every copy at ``positions`` (B, n, 2) m (the vessels' by default), now."""
        positions = self.eta[..., :2] if positions is None else positions
        return core.partition(
            self.model, positions, self.density, self.current_state, self.time, parallel=self.parallel
        )

    def observe(
        self, copies: NDArray[np.int64] | None = None, stats: CellStatistics | None = None
    ) -> NDArray[np.float32]:
        """Observations (B, n, obs) float32 of the present state; of ``copies`` only, with their partition
        ``stats``, when given (after an automatic reset).
        """
        rows = slice(None) if copies is None else copies
        scales = self.scales if copies is None else core.observation_scales(self.model, self.density_peak[copies])
        centroids = (self.stats if stats is None else stats).centroids
        return core.observe(
            self.model,
            scales,
            self.eta[rows],
            self.nu[rows],
            self.current_state[rows],
            self.time[rows],
            self.centres[rows],
            self.weights[rows],
            self.cycle[rows],
            centroids,
            self.parallel,
        )

    def state(self) -> NDArray[np.float32]:
        """Global state (B, size) (:class:`~flowcov_env.observation.StateLayout`)."""
        return core.global_state(
            self.model,
            self.scales,
            self.eta,
            self.nu,
            self.current_state,
            self.time,
            self.centres,
            self.weights,
            self.cycle,
        )

    def infos(self, failed: NDArray[np.bool_]) -> dict[str, FloatArray]:
        """The step's information as arrays: costs (H and H/H_ref (B,), H_i, M_i (B, n)), the mass no vessel
        reaches and its part of H (``unreached_mass``, ``unreached_cost`` (B,), travel-time metric only), positions,
        centroids and waypoints (B, n, 2) m, which copies failed, and which vessels the last step stopped at the
        coast (``on_land`` (B, n), :meth:`step`).
        """
        stats = self.stats
        return {
            "coverage_cost": stats.total_cost,
            "normalized_cost": stats.total_cost / self.cost_reference,
            "cell_cost": stats.cell_costs,
            "cell_mass": stats.masses,
            "unreached_mass": stats.unreachable_mass,
            "unreached_cost": stats.unreached_cost,
            "position": self.eta[..., :2].copy(),
            "centroid": stats.centroids,
            "waypoint": self.targets.copy(),
            "numerical_failure": failed,
            "on_land": self.on_land.copy(),
        }
