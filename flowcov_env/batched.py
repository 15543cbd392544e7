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
the last observation of the finished one (rows of copies still running are a copy of ``obs``),
``infos["final_state"]`` the last global state, and ``infos["done"]`` (B,) says which copies ended.
``infos`` is a dict of arrays: ``coverage_cost`` and ``normalized_cost`` (H and H/H_ref, (B,)),
``cell_cost``, ``cell_mass`` (B, n), ``position``, ``centroid``, ``waypoint`` (B, n, 2) m,
``numerical_failure`` (B,), all of the step's states (before the automatic reset).

A PettingZoo-style view of the same step, dicts of agent → (B, ...) arrays, is :meth:`step_dict`; the
SB3 ``VecEnv`` (one row per vessel per copy) is :class:`flowcov_env.sb3_vec_env.FlowCoverageVecEnv`.

Both envs step through one :class:`~flowcov_env.simulation.Simulation`; the single env is its B = 1 view.
Differences to the single env: actions are refused as a whole ((B, n, 2) finite, clipped to [−1, 1]; not a
dict, that is :meth:`step_dict`; booleans, complex numbers, strings and objects are refused with
:class:`~flowcov_env.simulation.InputTypeError`, as in the single env); rendering is not offered (render one
copy with the single env and the same seed). Every method and property that reads the copies' state
raises ``RuntimeError`` before :meth:`reset`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from flowcov_env.core import StepModel
from flowcov_env.env import resolve_config
from flowcov_env.partition import CellStatistics
from flowcov_env.scenarios import ScenarioConfig
from flowcov_env.simulation import InputTypeError, Simulation, real_array, validate_action_array, validate_seed

FloatArray = NDArray[np.float64]

__all__ = ["BatchedFlowCoverageEnv"]


class BatchedFlowCoverageEnv:
    """B copies of a scenario in lockstep arrays; see the module docstring.

    Args:
        num_envs: B, the number of copies (≥ 1).
        scenario: a preset name or a :class:`~flowcov_env.scenarios.ScenarioConfig`.
        max_cycles: control periods per episode (overrides the preset's).
        parallel: spread the copies over the CPU cores in the kernels (numba threads). Off by default: on a
            busy or shared machine the threads wait for each other and lose; turn it on where cores are idle.
        **overrides: any ``ScenarioConfig`` field, as for the single env.
    """

    metadata = {"name": "flowcov_v0_batched", "is_parallelizable": True}

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "default",
        max_cycles: int | None = None,
        parallel: bool | None = None,
        **overrides: Any,
    ) -> None:
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)):
            raise InputTypeError(f"num_envs must be an integer ≥ 1, got {type(num_envs).__name__} {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an integer ≥ 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.config: ScenarioConfig = resolve_config(scenario, max_cycles, overrides)
        self.max_cycles = self.config.max_cycles
        self.parallel = bool(parallel)
        model = StepModel(self.config)
        n = self.config.n_vessels
        self.n_agents = n
        self.possible_agents = [f"asv_{i}" for i in range(n)]
        self.agents = list(self.possible_agents)
        self.simulation = Simulation(model, self.num_envs, self.possible_agents, parallel=self.parallel)
        self.observation_layout = model.observation_layout
        self.state_layout = model.state_layout
        self.single_observation_space = spaces.Box(*self.observation_layout.bounds(), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state_space = spaces.Box(*self.state_layout.bounds(), dtype=np.float32)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.single_observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self.single_action_space

    # ------------------------------------------------------------------ episodes
    def reset(
        self, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every copy: ``seed`` s (an int ≥ 0) seeds copy k with s + k; a list gives one seed (or None) per
        copy; None continues every copy's generator.
        """
        self.simulation.reset(self._seeds(seed))
        none = np.zeros(self.num_envs, dtype=bool)
        return self.simulation.observe(), {**self.simulation.infos(none), "done": none}

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        """One validated seed (or None) per copy, from ``reset``'s ``seed``."""
        if seed is None:
            return [None] * self.num_envs
        expected = f"an int ≥ 0, None or a list of {self.num_envs} seeds (one per copy)"
        if isinstance(seed, (list, tuple)) or (isinstance(seed, np.ndarray) and seed.ndim == 1):
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be {expected}, got a list of {len(seeds)} seeds")
            return [validate_seed(s, f"seed[{k}]") for k, s in enumerate(seeds)]
        first = validate_seed(seed, "seed", expected)
        return [first + k for k in range(self.num_envs)]

    def step(
        self, actions: FloatArray
    ) -> tuple[NDArray[np.float32], FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """One env step of every copy; ``actions`` (B, n, 2) in [−1, 1] (clipped; NaN/inf refused)."""
        self.simulation.require_episode("step()")
        B, n = self.num_envs, self.n_agents
        action = validate_action_array(actions, (B, n, 2), self.possible_agents)
        simulation = self.simulation
        outcome = simulation.step(action)
        obs = simulation.observe()
        infos: dict[str, Any] = {**simulation.infos(outcome.failed), "done": outcome.ended}
        terminated = np.zeros((B, n), dtype=bool)
        truncated = np.repeat(outcome.ended[:, None], n, axis=1)
        if outcome.ended.any():
            infos["final_observation"] = obs.copy()
            infos["final_state"] = simulation.state()
            copies = np.flatnonzero(outcome.ended)
            stats = simulation.restart(copies)
            obs = obs.copy()
            obs[copies] = simulation.observe(copies, stats)
        else:
            infos["final_observation"] = obs
        return obs, outcome.rewards, terminated, truncated, infos

    def step_dict(self, actions: dict[str, FloatArray]) -> tuple[dict, dict, dict, dict, dict[str, Any]]:
        """:meth:`step` with PettingZoo-style dicts: agent → (B, 2) actions in, agent → (B, ...) arrays out
        (observations (B, obs_dim), rewards, terminations, truncations (B,)); infos as in :meth:`step`.
        """
        self.simulation.require_episode("step_dict()")
        if not isinstance(actions, dict):
            raise InputTypeError(f"actions must be a dict keyed by agent, got {type(actions).__name__}; see step()")
        missing = [a for a in self.possible_agents if a not in actions]
        extra = [a for a in actions if a not in self.possible_agents]
        if missing or extra:
            raise ValueError(f"actions must have exactly the agents' keys: missing {missing}, unexpected {extra}")
        shape = (self.num_envs, 2)
        columns = []
        for agent in self.possible_agents:
            column = real_array(actions[agent], f"action of {agent!r}")
            if column.shape != shape:
                raise ValueError(f"action of {agent!r} must have shape (num_envs, 2) = {shape}, got {column.shape}")
            columns.append(column)
        obs, rewards, terminated, truncated, infos = self.step(np.stack(columns, axis=1))
        agents = self.possible_agents
        return (
            {a: obs[:, i] for i, a in enumerate(agents)},
            {a: rewards[:, i] for i, a in enumerate(agents)},
            {a: terminated[:, i] for i, a in enumerate(agents)},
            {a: truncated[:, i] for i, a in enumerate(agents)},
            infos,
        )

    def state(self) -> NDArray[np.float32]:
        """Global state of every copy, (B, state_dim) (the single env's :meth:`state` per row)."""
        self.simulation.require_episode("state()")
        return self.simulation.state()

    def close(self) -> None:
        """Nothing to release (kept for API symmetry)."""

    # ------------------------------------------------------------------ analysis
    @property
    def region(self) -> tuple[float, float, float, float]:
        """Q = (x_min, x_max, y_min, y_max), m."""
        return self.config.region

    @property
    def time(self) -> FloatArray:
        """Each copy's clock, (B,) s."""
        return self._episode("time").time

    @property
    def cycle(self) -> NDArray[np.int64]:
        """Control periods elapsed in each copy's episode, (B,)."""
        return self._episode("cycle").cycle

    @property
    def vessel_states(self) -> tuple[FloatArray, FloatArray]:
        """Copies of η (B, n, 3) and ν (B, n, 3)."""
        simulation = self._episode("vessel_states")
        return simulation.eta.copy(), simulation.nu.copy()

    @property
    def cost_reference(self) -> FloatArray:
        """H_ref per copy, (B,)."""
        return self._episode("cost_reference").cost_reference.copy()

    @property
    def density_grid(self) -> FloatArray:
        """φ on the grid per copy, (B, C)."""
        return self._episode("density_grid").density

    def partition_statistics(self) -> CellStatistics:
        """The batched :class:`~flowcov_env.partition.CellStatistics` of the present state."""
        return self._episode("partition_statistics()").stats

    @property
    def control_effort(self) -> FloatArray:
        """∫ (τ_u/τ_u,max)² + (τ_r/τ_r,max)² dt per vessel so far, (B, n) s."""
        return self._episode("control_effort").effort.copy()

    @property
    def last_inputs(self) -> FloatArray:
        """Thrust and torque averaged over the last control period, (B, n, 2) in N and N·m."""
        return self._episode("last_inputs").last_tau.copy()

    def _episode(self, what: str) -> Simulation:
        """The simulation, once :meth:`reset` has begun the copies' episodes (``RuntimeError`` before)."""
        self.simulation.require_episode(what)
        return self.simulation
