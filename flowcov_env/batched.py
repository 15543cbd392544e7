"""B independent copies of a scenario simulated in one set of arrays.

:class:`BatchedFlowCoverageEnv` runs B copies of :class:`~flowcov_env.env.FlowCoverageEnv` with the same
step pipeline (:mod:`flowcov_env.core`) over a leading batch axis: vessels, currents (with an explicit
state of batch shape (B,)), densities, partitions, costs and observations are (B, ...) arrays, and every
copy keeps its own clock, episode counter and random generator.

Seeding: ``reset(seed=s)`` seeds copy k with ``s + k`` (or ``seed`` may be a list, one per copy), so copy k
follows exactly the trajectory of ``FlowCoverageEnv(...).reset(seed=s + k)`` driven by the same actions,
automatic resets included (they continue the copy's generator, as an unseeded ``reset()`` does).

Arrays API (for any framework)::

    env = BatchedFlowCoverageEnv(1024, scenario="default")
    obs, infos = env.reset(seed=0)                 # obs (B, n, obs_dim) float32
    obs, rewards, terminated, truncated, infos = env.step(actions)   # actions (B, n, 2) in [-1, 1]

Rows are copies, columns the agents in ``possible_agents`` order. A copy whose episode ends (truncation at
``max_cycles``, or a numerical failure with ``on_numerical_failure="truncate"``) is reset automatically:
its rows of ``obs`` are the first observation of the new episode, ``infos["final_observation"]`` holds
the last observation of the finished one (rows of copies still running are a copy of ``obs``), and
``infos["done"]`` (B,) says which copies ended. ``infos`` is a dict of arrays: ``coverage_cost`` (B,),
``cell_cost``, ``cell_mass`` (B, n), ``position``, ``centroid`` (B, n, 2) m, ``numerical_failure`` (B,),
all of the step's states (before the automatic reset).

A PettingZoo-style view of the same step, dicts of agent → (B, ...) arrays, is :meth:`step_dict`; the
SB3 ``VecEnv`` (one row per vessel per copy) is :class:`flowcov_env.sb3_vec_env.FlowCoverageVecEnv`.

Differences to the single env: actions are refused as a whole ((B, n, 2) finite, clipped to [−1, 1]);
rendering is not offered (render one copy with the single env and the same seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from flowcov_env import core
from flowcov_env.core import StepModel
from flowcov_env.env import SimulationError, resolve_config
from flowcov_env.partition import CellStatistics
from flowcov_env.scenarios import ScenarioConfig

FloatArray = NDArray[np.float64]

__all__ = ["BatchedFlowCoverageEnv"]


class BatchedFlowCoverageEnv:
    """B copies of a scenario in lockstep arrays; see the module docstring.

    Args:
        num_envs: B, the number of copies (≥ 1).
        scenario: a preset name or a :class:`~flowcov_env.scenarios.ScenarioConfig`.
        max_cycles: decisions per episode (overrides the preset's).
        parallel: spread the copies over the CPU cores in the kernels (numba threads). Off by default: on a
            busy or shared machine the threads wait for each other and lose; turn it on where cores are idle.
        **overrides: any ``ScenarioConfig`` field, as for the single env.
    """

    metadata = {"name": "flowcov_v0_batched", "is_parallelizable": True}

    def __init__(self, num_envs: int, scenario: str | ScenarioConfig = "default", max_cycles: int | None = None,
                 parallel: bool | None = None, **overrides: Any) -> None:
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"num_envs must be an integer ≥ 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.config: ScenarioConfig = resolve_config(scenario, max_cycles, overrides)
        self.max_cycles = self.config.max_cycles
        self.parallel = bool(parallel)
        self._model = StepModel(self.config)
        n = self.config.n_vessels
        self.n_agents = n
        self.possible_agents = [f"asv_{i}" for i in range(n)]
        self.agents = list(self.possible_agents)
        self.observation_layout = self._model.observation_layout
        self.single_observation_space = spaces.Box(*self.observation_layout.bounds(), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (8 * n + 3,), np.float32)
        self._rngs = [np.random.default_rng() for _ in range(self.num_envs)]
        self._started = False

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.single_observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self.single_action_space

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int | Sequence[int | None] | None = None,
              options: dict | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every copy: ``seed`` s seeds copy k with s + k; a list gives one seed (or None) per copy."""
        seeds = self._seeds(seed)
        self._model.prefetch()
        B, n, C = self.num_envs, self.n_agents, self._model.grid.n_cells
        m = self.config.density.n_kernels
        k = self.config.current.initial_state(np.random.default_rng(0)).shape[-1]
        self._eta = np.empty((B, n, 3))
        self._nu = np.zeros((B, n, 3))
        self._coefficients = np.empty((B, n, 6))
        self._centres = np.empty((B, m, 2))
        self._weights = np.empty((B, m))
        self._density = np.empty((B, C))
        self._current_state = np.empty((B, k))
        self._h_ref = np.empty(B)
        self._peak = np.empty(B)
        self.time = np.zeros(B)
        self.cycle = np.zeros(B, dtype=np.int64)
        self._last_tau = np.zeros((B, n, 2))
        self._effort = np.zeros((B, n))
        for b in range(B):
            if seeds[b] is not None:
                self._rngs[b] = np.random.default_rng(seeds[b])
        self._start_copies(np.arange(B))
        self._scales = core.observation_scales(self._model, self._peak)
        self._stats = core.partition(self._model, self._eta[..., :2], self._density, self._current_state, self.time,
                                     parallel=self.parallel)
        self._previous_cost = self._stats.total_cost.copy()
        self._started = True
        obs = self._observe()
        return obs, self._infos(np.zeros(B, dtype=bool), np.zeros(B, dtype=bool))

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + k for k in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or a list of {self.num_envs} seeds, got {len(seeds)}")
        return seeds

    def _start_copies(self, copies: NDArray[np.int64]) -> None:
        """Draw the starting state of the ``copies`` from their generators (the single env's reset, same
        draws; the density grids of all of them in one pass)."""
        starts = core.draw_episodes(self._model, [self._rngs[int(b)] for b in copies])
        if not starts:
            return
        self._eta[copies] = np.stack([s.eta for s in starts])
        self._nu[copies] = 0.0
        self._coefficients[copies] = np.stack([s.coefficients for s in starts])
        self._centres[copies] = np.stack([s.kernel_centres for s in starts])
        self._weights[copies] = np.stack([s.kernel_weights for s in starts])
        self._density[copies] = np.stack([s.density_grid for s in starts])
        self._current_state[copies] = np.stack([s.current_state for s in starts])
        self._h_ref[copies] = [s.cost_reference for s in starts]
        self._peak[copies] = [s.density_peak for s in starts]
        self.time[copies] = 0.0
        self.cycle[copies] = 0
        self._last_tau[copies] = 0.0
        self._effort[copies] = 0.0

    def step(self, actions: FloatArray) -> tuple[NDArray[np.float32], FloatArray, NDArray[np.bool_],
                                                 NDArray[np.bool_], dict[str, Any]]:
        """One decision of every copy; ``actions`` (B, n, 2) in [−1, 1] (clipped; NaN/inf refused)."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        B, n = self.num_envs, self.n_agents
        action = np.asarray(actions, dtype=np.float64)
        if action.shape != (B, n, 2):
            raise ValueError(f"actions must have shape (num_envs, n_agents, 2) = {(B, n, 2)}, got {action.shape}")
        if not np.isfinite(action).all():
            bad = np.argwhere(~np.isfinite(action).all(axis=-1))[0]
            raise ValueError(f"action of copy {bad[0]} agent {self.possible_agents[bad[1]]!r} contains NaN or inf")
        action = np.clip(action, -1.0, 1.0)
        model, config = self._model, self.config
        eta, nu, tau_mean, bad = core.integrate(model, self._eta, self._nu, self._coefficients, action,
                                                self._current_state, self.time, parallel=self.parallel)
        failed = bad.any(axis=-1)
        if failed.any():
            if config.on_numerical_failure == "raise":
                b = int(np.flatnonzero(failed)[0])
                which = [self.possible_agents[i] for i in np.flatnonzero(bad[b])]
                raise SimulationError(
                    f"vessel state diverged in copy {b} at t = {self.time[b]:.6g} s (cycle {self.cycle[b]}) for "
                    f"{which}; the env state was not changed")
            # a failed copy keeps its last good state and ends its episode
            keep = failed[:, None, None]
            eta = np.where(keep, self._eta, eta)
            nu = np.where(keep, self._nu, nu)
            tau_mean = np.where(keep, self._last_tau, tau_mean)
        moving = ~failed
        self._eta, self._nu = eta, nu
        self._last_tau = tau_mean
        self._effort += (np.sum((tau_mean / model.action_scale) ** 2, axis=-1) * config.control_period) * moving[:, None]
        self._current_state = core.advance_current(model, self._current_state, self.time, self._rngs) \
            if not failed.any() else self._advance_some(moving)
        self.time = np.where(moving, self.time + config.control_period, self.time)
        self.cycle = self.cycle + moving
        stats = core.partition(model, eta[..., :2], self._density, self._current_state, self.time,
                               parallel=self.parallel)
        cost = stats.total_cost
        rewards = core.rewards(model, cost, self._previous_cost, stats.cell_costs, eta[..., :2], self._h_ref)
        rewards = np.where(failed[:, None], 0.0, rewards)
        self._stats = stats
        self._previous_cost = cost
        obs = self._observe()
        truncated_copy = (self.cycle >= self.max_cycles) | failed
        infos = self._infos(truncated_copy, failed)
        terminated = np.zeros((B, n), dtype=bool)
        truncated = np.repeat(truncated_copy[:, None], n, axis=1)
        if truncated_copy.any():
            infos["final_observation"] = obs.copy()
            obs = self._reset_copies(np.flatnonzero(truncated_copy), obs)
        else:
            infos["final_observation"] = obs
        return obs, rewards, terminated, truncated, infos

    def _advance_some(self, moving: NDArray[np.bool_]) -> FloatArray:
        state = self._current_state.copy()
        index = np.flatnonzero(moving)
        if state.shape[-1] and index.size:
            state[index] = core.advance_current(self._model, state[index], self.time[index],
                                                [self._rngs[b] for b in index])
        return state

    def _reset_copies(self, copies: NDArray[np.int64], obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Automatic reset of the ``copies`` whose episode ended; returns obs with their new first rows."""
        self._start_copies(copies)
        stats = core.partition(self._model, self._eta[copies, :, :2], self._density[copies],
                               self._current_state[copies], self.time[copies], parallel=self.parallel)
        fields = ("labels", "masses", "centroids", "cell_costs", "unreachable_mass")
        merged = {field: getattr(self._stats, field).copy() for field in fields}  # the step's infos keep theirs
        for field in fields:
            merged[field][copies] = getattr(stats, field)
        self._stats = CellStatistics(**merged)
        self._previous_cost = self._previous_cost.copy()
        self._previous_cost[copies] = stats.total_cost
        fresh = core.observe(self._model, core.observation_scales(self._model, self._peak[copies]),
                             self._eta[copies], self._nu[copies], self._current_state[copies], self.time[copies],
                             self._centres[copies], self._weights[copies], self.cycle[copies], stats.centroids,
                             self.parallel)
        obs = obs.copy()
        obs[copies] = fresh
        return obs

    def _observe(self) -> NDArray[np.float32]:
        return core.observe(self._model, self._scales, self._eta, self._nu, self._current_state, self.time,
                            self._centres, self._weights, self.cycle, self._stats.centroids, self.parallel)

    def _infos(self, done: NDArray[np.bool_], failed: NDArray[np.bool_]) -> dict[str, Any]:
        stats = self._stats
        return {
            "coverage_cost": stats.total_cost,
            "cell_cost": stats.cell_costs,
            "cell_mass": stats.masses,
            "position": self._eta[..., :2].copy(),
            "centroid": stats.centroids,
            "numerical_failure": failed,
            "done": done,
        }

    def step_dict(self, actions: dict[str, FloatArray]) -> tuple[dict, dict, dict, dict, dict[str, Any]]:
        """:meth:`step` with PettingZoo-style dicts: agent → (B, 2) actions in, agent → (B, ...) arrays out
        (observations (B, obs_dim), rewards, terminations, truncations (B,)); infos as in :meth:`step`."""
        missing = [a for a in self.possible_agents if a not in actions]
        extra = [a for a in actions if a not in self.possible_agents]
        if missing or extra:
            raise ValueError(f"actions must have exactly the agents' keys: missing {missing}, unexpected {extra}")
        stacked = np.stack([np.asarray(actions[a], dtype=np.float64) for a in self.possible_agents], axis=1)
        obs, rewards, terminated, truncated, infos = self.step(stacked)
        agents = self.possible_agents
        return ({a: obs[:, i] for i, a in enumerate(agents)}, {a: rewards[:, i] for i, a in enumerate(agents)},
                {a: terminated[:, i] for i, a in enumerate(agents)}, {a: truncated[:, i] for i, a in enumerate(agents)},
                infos)

    def state(self) -> NDArray[np.float32]:
        """Global state of every copy, (B, 8n + 3) (the single env's :meth:`state` per row)."""
        return core.global_state(self._model, self._scales, self._eta, self._nu, self._current_state, self.time,
                                 self._centres, self._weights, self.cycle)

    def close(self) -> None:
        """Nothing to release (kept for API symmetry)."""

    # ------------------------------------------------------------------ analysis
    @property
    def region(self) -> tuple[float, float, float, float]:
        return self.config.region

    @property
    def vessel_states(self) -> tuple[FloatArray, FloatArray]:
        """Copies of η (B, n, 3) and ν (B, n, 3)."""
        return self._eta.copy(), self._nu.copy()

    @property
    def cost_reference(self) -> FloatArray:
        """H_ref per copy, (B,)."""
        return self._h_ref.copy()

    @property
    def density_grid(self) -> FloatArray:
        """φ on the grid per copy, (B, C)."""
        return self._density

    def partition_statistics(self):
        """The batched :class:`~flowcov_env.partition.CellStatistics` of the present state."""
        return self._stats

    @property
    def control_effort(self) -> FloatArray:
        return self._effort.copy()

    @property
    def last_inputs(self) -> FloatArray:
        return self._last_tau.copy()
