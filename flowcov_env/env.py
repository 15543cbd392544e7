"""# Flow Coverage

| Import             | `from flowcov_env import parallel_env` (or `pettingzoo.make("parallel", "flowcov/FlowCoverage-v0")`) |
|--------------------|------------------------------------------------------------------------------------------------------|
| Actions            | Continuous                                                                                           |
| Parallel API       | Yes (native); AEC through `env()`                                                                    |
| Agents             | `agents = ["asv_0", ..., "asv_{n-1}"]`                                                               |
| Agents count       | n (8 in every preset)                                                                                |
| Action shape       | (2,)                                                                                                 |
| Action values      | [-1, 1]                                                                                              |
| Observation shape  | (11 + 2(n - 1),) = (25,) for n = 8, (27,) with the `centroid` extra                                 |
| State shape        | (8n + 3,)                                                                                            |

## Description
A fleet of n under-actuated autonomous surface vessels (3-DOF model (2)-(3) of Zuo et al., IJCAS 2016;
MODEL.md §3) spreads over a rectangular sea region Q while a spatially uniform, time-varying current w(t)
drifts it. Events happen with an (unknown to the vessels) density φ(q), a Gaussian mixture (11). Q is
partitioned among the vessels by least travel cost, Euclidean (5) or flow-warped (10) with
c'(p, q) = U·T, the distance through the water of the straight-line trip from p to q (MODEL.md §4), and
the team pays the locational coverage cost H(P) = Σ_i ∫_{W_i} f(p_i, q) φ(q) dq (4) with f = c'².
All integrals are midpoint sums on a `grid_cells × grid_cells` grid.

## Action Space
`Box(-1, 1, (2,), float32)` per vessel. Values outside [-1, 1] are **clipped**; NaN or inf, a wrong
shape, and a missing or extra agent key are **refused** with `ValueError`.

| mode (`action_mode`) | index 0                                        | index 1                                          |
|----------------------|------------------------------------------------|--------------------------------------------------|
| `"thrust"` (default) | τ_u = a₀ · thrust_max (N), 0 is no thrust      | τ_r = a₁ · torque_max (N·m), 0 is no torque      |
| `"velocity"`         | u* = a₀ · speed_setpoint_max (m/s), a₀ < 0 scaled by ¼ (slow astern) | r* = a₁ · yaw_rate_setpoint_max (rad/s) |

In velocity mode an inner loop (feedback linearisation on the nominal model, bandwidth `tracking_gain`)
computes the thrust and torque at every physics substep, within the same actuator bounds.

## Observation Space
`Box(low, high, (11 + 2(n-1),), float32)` per vessel, laid out by `flowcov_env.observation.ObservationLayout`
(read it by name with `env.observation_layout.unpack(obs, env.observation_scales)`):

| slice | feature | normalisation |
|-------|---------|---------------|
| 0:2   | own position (x, y) | Q mapped to [-1, 1]² |
| 2:4   | heading (cos ψ, sin ψ) | - |
| 4:7   | body velocities u, v, r | u, v / (thrust_max/d_u); r / (torque_max/d_r) |
| 7:9   | current measured at the vessel | / metric speed U |
| 9     | density measured at the vessel φ(p_i) | / max φ on the grid |
| 10:10+2(n-1) | other vessels' positions relative to this one, nearest first | / longer half-side of Q |
| next  | decisions taken / max_cycles | - |
| +2 (extra `"centroid"`) | own cell's centroid under the **true** φ, relative | / longer half-side |

Each entry is clipped to its bound: ±4 for position, body velocities and current (a vessel 1.5 sides of Q
outside it), ±8 for relative positions, [-1, 1] for the heading, [0, 1] for density and time.

The default observation carries exactly what the paper's decentralised controller uses (its own state, the
current and density measured where it is, the others' positions). The `centroid` extra is privileged: it
gives the true-density centroid that the paper's controller must estimate from samples.

## Rewards
With H_ref = M_Q·|Q|/n (M_Q = ∫_Q φ, |Q| the area; a centroidal Voronoi configuration on a uniform density
has H ≈ 0.16·H_ref), every vessel gets, by `reward`:
* `"team"` (default): -H(P)/H_ref, the same for all;
* `"improvement"`: (H(t-1) - H(t))/H_ref, the same for all;
* `"local"`: -n·H_i/H_ref with H_i the vessel's own cell cost (the mean over vessels is the team reward).
A vessel outside Q also loses `boundary_penalty` × (its distance outside Q)/√(|Q|/n) per decision. No vessel
is removed.

## Starting State
Vessels at rest (u = v = r = 0) at uniformly random positions in Q with uniformly random headings; the
density (random weights or centres if the scenario asks), the vessel coefficients (± `parameter_spread`)
and a stochastic current's state are drawn from the same seeded generator, `reset(seed=...)`.

## Episode End
No termination. Truncation after `max_cycles` decisions (every agent at once). A non-finite or diverging
state (|u|, |v| over 50 × the full-thrust speed) raises `SimulationError` before any state is changed, or,
with `on_numerical_failure="truncate"`, ends the episode keeping the last good state, with
`infos[a]["numerical_failure"] = True`.

## Arguments
``parallel_env(scenario="default", render_mode=None, max_cycles=None, **overrides)``

* `scenario`: a preset of `flowcov_env.SCENARIOS` (`default`, `still_water`, `zuo2016`, `gauss_markov`) or a `ScenarioConfig`.
* `render_mode`: `None`, `"rgb_array"` (uint8 H×W×3) or `"human"` (a matplotlib window).
* `max_cycles`: decisions per episode (overrides the preset's).
* `**overrides`: any `ScenarioConfig` field, nested sections by dict (`vessel={"thrust_max": 2.0}`); unknown keys are refused.

## Version History
* v0: initial release.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from flowcov_env.density import mixture_density
from flowcov_env.metric import travel_cost
from flowcov_env.observation import ObservationLayout, ObservationScales, build_observations
from flowcov_env.partition import CellStatistics, Grid, cell_statistics
from flowcov_env.scenarios import ScenarioConfig, make_scenario
from flowcov_env.vessel import rk4_substep, velocity_tracking_input

FloatArray = NDArray[np.float64]

__all__ = ["FlowCoverageEnv", "SimulationError", "parallel_env", "env", "raw_env"]

#: |u| or |v| beyond this multiple of the full-thrust speed is a numerical blow-up, not physics.
DIVERGENCE_FACTOR = 50.0


class SimulationError(FloatingPointError):
    """The simulated state became non-finite or diverged; the env's state is left as it was before the step."""


class FlowCoverageEnv(ParallelEnv):
    """The flow-warped coverage environment; the module docstring is its documentation."""

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "name": "flowcov_v0",
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | ScenarioConfig = "default",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if max_cycles is not None:
            overrides["max_cycles"] = max_cycles
        if isinstance(scenario, ScenarioConfig):
            config = scenario.replace(**overrides)
        elif isinstance(scenario, str):
            config = make_scenario(scenario, **overrides)
        else:
            raise TypeError(f"scenario must be a preset name or a ScenarioConfig, got {type(scenario).__name__}")
        self.config: ScenarioConfig = config
        self.render_mode = render_mode
        self.max_cycles: int = config.max_cycles
        self.grid = Grid(config.region, config.grid_cells, config.grid_cells)
        self._grid_points = self.grid.points
        self.possible_agents = [f"asv_{i}" for i in range(config.n_vessels)]
        self.agents: list[str] = []
        self.observation_layout = ObservationLayout(config.n_vessels, tuple(config.observation_extras))
        vessel = config.vessel
        self._action_scale = np.array([vessel.thrust_max, vessel.torque_max])
        self._setpoint_scale = np.array([config.speed_setpoint_max, config.yaw_rate_setpoint_max])
        x_min, x_max, y_min, y_max = config.region
        self._area = (x_max - x_min) * (y_max - y_min)
        self._sigmas = config.density.sigmas(config.region)
        self._observation_space = spaces.Box(*self.observation_layout.bounds(), dtype=np.float32)
        self._action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (8 * config.n_vessels + 3,), np.float32)
        self._rng = np.random.default_rng()
        self._renderer: Any = None
        self._episode_started = False

    # ------------------------------------------------------------------ PettingZoo API
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        config, rng, n = self.config, self._rng, self.config.n_vessels
        x_min, x_max, y_min, y_max = config.region
        positions = rng.uniform([x_min, y_min], [x_max, y_max], size=(n, 2))
        headings = rng.uniform(-math.pi, math.pi, size=(n, 1))
        self._eta = np.concatenate([positions, headings], axis=-1)
        self._nu = np.zeros((n, 3))
        spread = config.parameter_spread
        self._coefficients = config.vessel.coefficients * rng.uniform(1 - spread, 1 + spread, size=(n, 6)) if spread > 0 \
            else np.broadcast_to(config.vessel.coefficients, (n, 6)).copy()
        self._kernel_centres, self._kernel_weights = config.density.sample(config.region, rng)
        self._density_grid = mixture_density(self._grid_points, self._kernel_centres, self._sigmas, self._kernel_weights)
        self._current_state = config.current.initial_state(rng)
        self.time = 0.0
        self.cycle = 0
        self._last_tau = np.zeros((n, 2))
        self._effort = np.zeros(n)
        self.agents = list(self.possible_agents)
        self._h_ref = float(self._density_grid.sum() * self.grid.cell_area * self._area / n)
        self.observation_scales = self._make_scales()
        self._stats = self._partition(self._eta[:, :2])
        self._previous_cost = float(self._stats.total_cost)
        self._tracks = [self._eta[:, :2].copy()]
        self._episode_started = True
        observations = self._observe()
        infos = self._infos(numerical_failure=False)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self._episode_started:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode has ended (all agents truncated); call reset()")
        action_array = self._validate_actions(actions)
        try:
            eta, nu, tau_mean = self._integrate(action_array)
        except SimulationError as error:
            if self.config.on_numerical_failure == "raise":
                raise
            return self._fail(str(error))
        self._eta, self._nu = eta, nu
        self._last_tau = tau_mean
        self._effort += np.sum((tau_mean / self._action_scale) ** 2, axis=-1) * self.config.control_period
        self._current_state = self.config.current.advance(self._current_state, self.time, self.config.control_period, self._rng)
        self.time += self.config.control_period
        self.cycle += 1
        self._stats = self._partition(self._eta[:, :2])
        cost = float(self._stats.total_cost)
        rewards = self._rewards(cost)
        self._previous_cost = cost
        self._tracks.append(self._eta[:, :2].copy())
        observations = self._observe()
        infos = self._infos(numerical_failure=False)
        truncated = self.cycle >= self.max_cycles
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, truncated)
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> NDArray[np.float32]:
        """Global state for centralised critics, (8n + 3,): per vessel its normalised position (2),
        heading (cos ψ, sin ψ), body velocities (3) and measured density, then the current / U and the
        time fraction (the same normalisation as the observations)."""
        scales = self.observation_scales
        positions = (self._eta[:, :2] - np.asarray(scales.centre_m)) / np.asarray(scales.half_extent_m)
        heading = np.stack([np.cos(self._eta[:, 2]), np.sin(self._eta[:, 2])], axis=-1)
        body = self._nu / np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps])
        phi = mixture_density(self._eta[:, :2], self._kernel_centres, self._sigmas, self._kernel_weights)
        w = self.config.current.uniform_velocity(self._current_state, self.time) / scales.current_mps
        per_vessel = np.concatenate([positions, heading, body, phi[:, None] / scales.density_peak], axis=-1).ravel()
        return np.concatenate([per_vessel, w.ravel(), [self.cycle / self.max_cycles]]).astype(np.float32)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from flowcov_env.rendering import CoverageRenderer

            self._renderer = CoverageRenderer(self, interactive=self.render_mode == "human")
        frame = self._renderer.draw()
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ public analysis API
    @property
    def region(self) -> tuple[float, float, float, float]:
        """Q = (x_min, x_max, y_min, y_max), m."""
        return self.config.region

    def density(self, points: FloatArray) -> FloatArray:
        """The true φ at ``points`` (..., 2) m of the current episode."""
        points = np.asarray(points, dtype=np.float64)
        flat = points.reshape(-1, 2)
        return mixture_density(flat, self._kernel_centres, self._sigmas, self._kernel_weights).reshape(points.shape[:-1])

    def current(self, points: FloatArray, t: float | None = None) -> FloatArray:
        """w (m/s) at ``points`` (..., 2) m and time ``t`` s (now by default; a stochastic current's present state)."""
        points = np.asarray(points, dtype=np.float64)
        flat = points.reshape(-1, 2)
        w = self.config.current.velocity(self._current_state, flat, self.time if t is None else t)
        return np.asarray(w).reshape(points.shape)

    def coverage_cost(self, positions: FloatArray) -> float:
        """H(P) (4) for vessel ``positions`` (n, 2) m with the scenario's metric at the present time."""
        return float(self.partition_statistics(positions).total_cost)

    def partition_statistics(self, positions: FloatArray | None = None) -> CellStatistics:
        """Labels, masses, centroids and cell costs for ``positions`` (n, 2) m (the vessels' by default)."""
        if positions is None:
            return self._stats
        return self._partition(np.asarray(positions, dtype=np.float64))

    @property
    def vessel_states(self) -> tuple[FloatArray, FloatArray]:
        """Copies of η (n, 3) and ν (n, 3)."""
        return self._eta.copy(), self._nu.copy()

    @property
    def density_grid(self) -> FloatArray:
        """φ at the grid points (C,), the quadrature the cost uses."""
        return self._density_grid

    @property
    def kernel_parameters(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Kernel centres (m, 2) m, widths σ (m,) m and the true weights a (m,) of this episode."""
        return self._kernel_centres, self._sigmas, self._kernel_weights

    @property
    def cost_reference(self) -> float:
        """H_ref = M_Q·|Q|/n, the reward's normalisation."""
        return self._h_ref

    @property
    def tracks(self) -> FloatArray:
        """Positions at every decision so far, (cycles + 1, n, 2) m."""
        return np.asarray(self._tracks)

    @property
    def control_effort(self) -> FloatArray:
        """∫ (τ_u/τ_u,max)² + (τ_r/τ_r,max)² dt per vessel so far, s."""
        return self._effort.copy()

    @property
    def last_inputs(self) -> FloatArray:
        """Thrust and torque averaged over the last decision, (n, 2) in N and N·m."""
        return self._last_tau.copy()

    # ------------------------------------------------------------------ internals
    def _make_scales(self) -> ObservationScales:
        x_min, x_max, y_min, y_max = self.config.region
        half = (0.5 * (x_max - x_min), 0.5 * (y_max - y_min))
        return ObservationScales(
            centre_m=(0.5 * (x_min + x_max), 0.5 * (y_min + y_max)),
            half_extent_m=half,
            relative_m=max(half),
            speed_mps=self.config.vessel.max_surge_speed,
            yaw_rate_radps=self.config.vessel.max_yaw_rate,
            current_mps=self.config.metric.speed,
            density_peak=float(self._density_grid.max()),
            episode_cycles=self.max_cycles,
        )

    def _validate_actions(self, actions: dict[str, Any]) -> FloatArray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict keyed by agent, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(f"actions must have exactly the live agents' keys: missing {missing}, unexpected {extra}")
        out = np.empty((len(self.agents), 2))
        for index, agent in enumerate(self.agents):
            value = np.asarray(actions[agent], dtype=np.float64)
            if value.shape != (2,):
                raise ValueError(f"action of {agent!r} must have shape (2,), got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"action of {agent!r} contains NaN or inf: {value.tolist()}")
            out[index] = value
        return np.clip(out, -1.0, 1.0)

    def _integrate(self, action: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """η, ν after one control period and the mean input over it; raises SimulationError on blow-up."""
        config = self.config
        h = config.control_period / config.physics_substeps
        current, current_state = config.current, self._current_state

        def current_at(points: FloatArray, t: float | FloatArray) -> FloatArray:
            return current.velocity(current_state, points, t)

        eta, nu = self._eta, self._nu
        tau_sum = np.zeros_like(action)
        if config.action_mode == "thrust":
            tau = action * self._action_scale
        else:
            setpoint = self._setpoint_scale * np.where(action[:, :1] < 0, [0.25, 1.0], 1.0) * action
        with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is detected and reported below
            for substep in range(config.physics_substeps):
                if config.action_mode == "velocity":
                    tau = velocity_tracking_input(nu, setpoint, config.vessel.coefficients, config.tracking_gain, self._action_scale)
                eta, nu = rk4_substep(eta, nu, tau, self._coefficients, current_at, self.time + substep * h, h)
                tau_sum += tau
        speed_limit = DIVERGENCE_FACTOR * config.vessel.max_surge_speed * (1 + config.parameter_spread)
        bad = ~(np.all(np.isfinite(eta), axis=-1) & np.all(np.isfinite(nu), axis=-1)) | np.any(np.abs(nu[:, :2]) > speed_limit, axis=-1)
        if np.any(bad):
            which = [self.possible_agents[i] for i in np.flatnonzero(bad)]
            raise SimulationError(
                f"vessel state diverged at t = {self.time:.6g} s (cycle {self.cycle}) for {which}: "
                f"eta = {eta[bad].tolist()}, nu = {nu[bad].tolist()}; the env state was not changed"
            )
        np.mod(eta[:, 2] + math.pi, 2 * math.pi, out=eta[:, 2])
        eta[:, 2] -= math.pi
        return eta, nu, tau_sum / config.physics_substeps

    def _partition(self, positions: FloatArray) -> CellStatistics:
        config = self.config
        costs = travel_cost(positions, self._grid_points, config.metric, config.current, self._current_state, self.time)
        return cell_statistics(costs, self._density_grid, self._grid_points, self.grid.cell_area, positions)

    def _rewards(self, cost: float) -> dict[str, float]:
        config, n = self.config, self.config.n_vessels
        if config.reward == "team":
            values = np.full(n, -cost / self._h_ref)
        elif config.reward == "improvement":
            values = np.full(n, (self._previous_cost - cost) / self._h_ref)
        else:
            values = -n * self._stats.cell_costs / self._h_ref
        values = values - config.boundary_penalty * self._distance_outside() / math.sqrt(self._area / n)
        return {agent: float(values[i]) for i, agent in enumerate(self.possible_agents)}

    def _distance_outside(self) -> FloatArray:
        x_min, x_max, y_min, y_max = self.config.region
        x, y = self._eta[:, 0], self._eta[:, 1]
        dx = np.maximum(0.0, np.maximum(x_min - x, x - x_max))
        dy = np.maximum(0.0, np.maximum(y_min - y, y - y_max))
        return np.hypot(dx, dy)

    def _observe(self) -> dict[str, NDArray[np.float32]]:
        positions = self._eta[:, :2]
        w = self.config.current.velocity(self._current_state, positions, self.time)
        phi = mixture_density(positions, self._kernel_centres, self._sigmas, self._kernel_weights)
        obs = build_observations(self.observation_layout, self.observation_scales, self._eta, self._nu, w, phi,
                                 self.cycle, self._stats.centroids)
        return {agent: obs[i] for i, agent in enumerate(self.possible_agents)}

    def _infos(self, numerical_failure: bool) -> dict[str, dict[str, Any]]:
        stats, cost = self._stats, float(self._stats.total_cost)
        return {
            agent: {
                "coverage_cost": cost,
                "cell_cost": float(stats.cell_costs[i]),
                "position": self._eta[i, :2].copy(),
                "cell_mass": float(stats.masses[i]),
                "centroid": stats.centroids[i].copy(),
                "numerical_failure": numerical_failure,
            }
            for i, agent in enumerate(self.possible_agents)
        }

    def _fail(self, message: str) -> tuple[dict, dict, dict, dict, dict]:
        observations = self._observe()
        infos = self._infos(numerical_failure=True)
        for info in infos.values():
            info["failure_message"] = message
        rewards = dict.fromkeys(self.agents, 0.0)
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, True)
        self.agents = []
        return observations, rewards, terminations, truncations, infos


def parallel_env(**kwargs: Any) -> FlowCoverageEnv:
    """The native parallel environment; arguments as in the module docstring."""
    return FlowCoverageEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC form, through PettingZoo's ``parallel_to_aec`` (order-enforcing)."""
    return parallel_to_aec(parallel_env(**kwargs))


raw_env = FlowCoverageEnv
