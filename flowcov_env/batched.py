"""B independent copies of a scenario simulated in one set of arrays.

:class:`BatchedFlowCoverageEnv` runs B copies of :class:`~flowcov_env.env.FlowCoverageEnv` with the same
step pipeline (:mod:`flowcov_env.core`) over a leading batch axis: vessels, currents (with an explicit
state of batch shape (B,)), densities, partitions, costs and observations are (B, ...) arrays, and every
copy keeps its own clock, episode counter and random generator.

Seeding: ``reset(seed=s)`` seeds copy k with ``s + k`` (or ``seed`` may be a list, one per copy), so copy k
follows exactly the trajectory of ``FlowCoverageEnv(...).reset(seed=s + k)`` driven by the same actions,
automatic resets included (they continue the copy's generator, as an unseeded ``reset()`` does).
:meth:`~BatchedFlowCoverageEnv.seed` re-seeds the generators the same way without resetting (the next
reset, whole or partial, draws from them).

Arrays API (for any framework)::

    env = BatchedFlowCoverageEnv(1024, scenario="default")
    obs, infos = env.reset(seed=0)                 # obs (B, n, obs_dim) float32
    obs, rewards, terminated, truncated, infos = env.step(actions)   # actions (B, n, 2) in [-1, 1]

Rows are copies, columns the agents in ``possible_agents`` order. ``rewards`` are (B, n) float64, or
float32 with ``reward_dtype=np.float32`` (cast once from the float64 physics); ``terminated`` and
``truncated`` (B, n) bool (episodes only end by truncation: at ``max_cycles``, or a numerical failure
with ``on_numerical_failure="truncate"``). ``infos`` is a dict of arrays: ``coverage_cost`` and
``normalized_cost`` (H and H/H_ref, (B,)), ``unreached_mass`` and ``unreached_cost`` (B,: the mass no vessel
reaches through the flow and what it adds to H, travel-time metric), ``cell_cost``, ``cell_mass`` (B, n), ``position``,
``centroid``, ``waypoint`` (B, n, 2) m, ``numerical_failure`` (B,), all of the step's states (before any
reset), ``done`` (B,): the copies whose episode ended at this step, and on every step
``final_observation`` (B, n, obs_dim) and ``final_state`` (B, state_dim): the observation and the global
:meth:`~BatchedFlowCoverageEnv.state` the step reached, before any reset (for a copy that ended, the last
of its episode, to bootstrap a truncated return from).

Episode ends, ``autoreset=True`` (the default, SB3 / Gymnasium "same-step" semantics): a copy whose episode
ends is reset within the step, its rows of ``obs`` are the first observation of the new episode (the last
one is in ``final_observation``) and :meth:`state` is the new episode's.

``autoreset=False`` (VMAS / TorchRL semantics, Gymnasium's ``AutoresetMode.DISABLED``): a copy that ends is
left as it is, its rows of ``obs`` are its last observation, and it is marked in :attr:`ended`; the next
:meth:`step` is refused with ``RuntimeError`` (nothing changes) while any copy has ended, until
:meth:`reset_at` (or :meth:`reset`) restarts it. Ended copies are not stepped on silently: a frozen copy
would feed a learner steps that never happened.

Partial resets, in either mode: ``env.reset_at(indices, seed=None)`` starts a new episode in the copies
``indices`` (an int, a list, range or int array of distinct copies, or a (B,) bool mask; B integers that are
all 0 or 1, such as ``[1, 0]`` for B = 2, are refused as ambiguous: a mask must be of bools) and returns their first
observations (len(indices), n, obs_dim), in the order given; the other copies are not touched (their
state, clocks and generators are bit for bit as they were). ``seed`` None continues each copy's generator;
an int s seeds the j-th listed copy with s + j (so a copy reset with ``seed=s`` starts as copy 0 of a
fresh env ``reset(seed=s)``, and as the single env's ``reset(seed=s)``); a list gives one seed per listed
copy. :meth:`observe` and :meth:`infos` give every copy's observation and infos at any time.

The arrays that :meth:`reset`, :meth:`reset_at`, :meth:`step`, :meth:`observe`, :meth:`infos` and
:meth:`state` return are new every call and never written to again by the env (a reset replaces the
partition's arrays, it does not write into them), so wrapping them without a copy (``torch.from_numpy``,
:mod:`flowcov_env.torch_env`) is safe. (The analysis properties ``time``, ``cycle`` and ``density_grid``
are views of the live state.)

A PettingZoo-style view of the same step, dicts of agent → (B, ...) arrays, is :meth:`step_dict`; the
SB3 ``VecEnv`` (one row per vessel per copy) is :class:`flowcov_env.sb3_vec_env.FlowCoverageVecEnv`;
torch tensors in and out: :class:`flowcov_env.torch_env.TorchBatchedEnv`; TorchRL:
:class:`flowcov_env.torchrl_env.FlowCoverageTorchRLEnv`.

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
from numpy.typing import DTypeLike, NDArray

from flowcov_env.core import StepModel
from flowcov_env.env import resolve_config
from flowcov_env.partition import CellStatistics
from flowcov_env.scenarios import ScenarioConfig
from flowcov_env.simulation import InputTypeError, Simulation, real_array, validate_action_array, validate_seed

FloatArray = NDArray[np.float64]
Seeds = int | Sequence[int | None] | None
Indices = int | range | Sequence[int] | Sequence[bool] | NDArray[np.integer] | NDArray[np.bool_]

__all__ = ["BatchedFlowCoverageEnv"]


class BatchedFlowCoverageEnv:
    """B copies of a scenario in lockstep arrays; see the module docstring.

    Args:
        num_envs: B, the number of copies (≥ 1).
        scenario: a preset name or a :class:`~flowcov_env.scenarios.ScenarioConfig`.
        max_cycles: control periods per episode (overrides the preset's).
        parallel: spread the copies over the CPU cores in the kernels (numba threads). Off by default: on a
            busy or shared machine the threads wait for each other and lose; turn it on where cores are idle.
        autoreset: reset a copy within the step that ends its episode (the default); False leaves it ended
            until :meth:`reset_at` and refuses :meth:`step` meanwhile.
        reward_dtype: ``np.float64`` (the default, the physics' own) or ``np.float32``.
        **overrides: any ``ScenarioConfig`` field, as for the single env.
    """

    metadata = {"name": "flowcov_v0_batched", "is_parallelizable": True}

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "default",
        max_cycles: int | None = None,
        parallel: bool | None = None,
        autoreset: bool = True,
        reward_dtype: DTypeLike = np.float64,
        **overrides: Any,
    ) -> None:
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)):
            raise InputTypeError(f"num_envs must be an integer ≥ 1, got {type(num_envs).__name__} {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an integer ≥ 1, got {num_envs!r}")
        if not isinstance(autoreset, (bool, np.bool_)):
            raise InputTypeError(f"autoreset must be a bool, got {type(autoreset).__name__} {autoreset!r}")
        self.num_envs = int(num_envs)
        self.autoreset = bool(autoreset)
        self.reward_dtype: np.dtype = _reward_dtype(reward_dtype)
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
        self._ended = np.zeros(self.num_envs, dtype=bool)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.single_observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self.single_action_space

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: Seeds = None, options: dict | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every copy: ``seed`` s (an int ≥ 0) seeds copy k with s + k; a list gives one seed (or None) per
        copy; None continues every copy's generator. Returns the observations (B, n, obs_dim) and :meth:`infos`.
        """
        self.simulation.reset(self._seeds(seed, self.num_envs, "copy"))
        self._ended = np.zeros(self.num_envs, dtype=bool)
        return self.simulation.observe(), self.infos()

    def reset_at(self, indices: Indices, seed: Seeds = None) -> NDArray[np.float32]:
        """Start a new episode in the copies ``indices`` (an int, distinct ints, a range, or a (B,) bool mask) and
        return their first observations (len(indices), n, obs_dim) in that order; the other copies are untouched.
        B integers all 0 or 1 (``[1, 0]`` for B = 2: copies 1 and 0, or the mask of copy 0?) are refused; pass a
        bool mask (``np.array([True, False])``), a range, or fewer than B copy numbers.
        ``seed``: None continues each copy's generator, an int s seeds the j-th listed copy with s + j, a list
        gives one seed (or None) per listed copy.

        Raises:
            RuntimeError: before :meth:`reset`.
            SimulationError: a new episode's start is not finite (then every copy needs :meth:`reset`).
        """
        self.simulation.require_episode("reset_at()")
        copies = self._indices(indices)
        seeds = self._seeds(seed, copies.size, "listed copy")
        if copies.size == 0:
            return np.empty((0, self.n_agents, self.observation_layout.size), dtype=np.float32)
        self.simulation.reseed(copies, seeds)
        stats = self.simulation.restart(copies)
        self._ended = self._ended.copy()
        self._ended[copies] = False
        return self.simulation.observe(copies, stats)

    def seed(self, seed: Seeds = None) -> None:
        """Re-seed the copies' generators now, as :meth:`reset` would (copy k ← s + k, or one seed per copy),
        without resetting: the next episode start of each copy, by :meth:`reset`, :meth:`reset_at` or an
        automatic reset, draws from its new generator. None does nothing.
        """
        self.simulation.reseed(np.arange(self.num_envs), self._seeds(seed, self.num_envs, "copy"))

    def _seeds(self, seed: Seeds, count: int, what: str) -> list[int | None]:
        """One validated seed (or None) for each of ``count`` copies (``what`` names them in messages)."""
        if seed is None:
            return [None] * count
        expected = f"an int ≥ 0, None or a list of {count} seeds (one per {what})"
        if isinstance(seed, (list, tuple)) or (isinstance(seed, np.ndarray) and seed.ndim == 1):
            seeds = list(seed)
            if len(seeds) != count:
                raise ValueError(f"seed must be {expected}, got a list of {len(seeds)} seeds")
            return [validate_seed(s, f"seed[{k}]") for k, s in enumerate(seeds)]
        first = validate_seed(seed, "seed", expected)
        return [first + k for k in range(count)]

    def _indices(self, indices: Indices) -> NDArray[np.int64]:
        """``indices`` as distinct copy numbers in [0, B), in the order given; a (B,) bool mask gives its True
        entries. Refuses anything else with :class:`InputTypeError` or ``ValueError``.
        """
        B = self.num_envs
        expected = f"an int, a list of distinct ints in [0, {B}) or a ({B},) bool mask"
        if isinstance(indices, (bool, np.bool_)):
            raise InputTypeError(f"indices must be {expected}, got a bool")
        unambiguous = isinstance(indices, range)  # a range, like one int, is never a mask
        if isinstance(indices, (int, np.integer)):
            indices, unambiguous = [indices], True
        try:
            array = np.asarray(indices)
        except (TypeError, ValueError) as error:
            raise InputTypeError(f"indices must be {expected}: {error}") from None
        if array.size == 0 and array.ndim == 1:
            return np.empty(0, dtype=np.int64)
        if array.dtype.kind not in "iub":
            raise InputTypeError(f"indices must be {expected}, got {type(indices).__name__} of dtype {array.dtype}")
        if array.ndim != 1:
            raise ValueError(f"indices must be {expected}, got shape {array.shape}")
        if array.dtype.kind == "b":
            if array.shape != (B,):
                raise ValueError(f"a bool mask of indices must have shape ({B},), got {array.shape}")
            return np.flatnonzero(array)
        copies = array.astype(np.int64)
        if not unambiguous and copies.shape == (B,) and np.all((copies == 0) | (copies == 1)):
            numbers = "the int 0" if B == 1 else f"a range or a list of fewer than {B} of them"
            raise ValueError(
                f"indices {copies.tolist()} are ambiguous for B = {B}: {B} integers all 0 or 1 read as copy numbers "
                f"(copies {copies.tolist()}) or as a 0/1 mask (copies {np.flatnonzero(copies).tolist()}); pass a bool "
                f"mask for a mask (np.array({copies.astype(bool).tolist()}), or indices.astype(bool)), or the copy "
                f"numbers as {numbers}"
            )
        if copies.min() < 0 or copies.max() >= B:
            raise ValueError(f"indices must be in [0, {B}), got {copies.tolist()}")
        if np.unique(copies).size != copies.size:
            raise ValueError(f"indices must be distinct, got {copies.tolist()}")
        return copies

    @property
    def ended(self) -> NDArray[np.bool_]:
        """(B,) the copies whose episode has ended and that wait for :meth:`reset_at` (always False with
        ``autoreset=True``); a copy.
        """
        return self._ended.copy()

    def step(
        self, actions: FloatArray
    ) -> tuple[NDArray[np.float32], NDArray[np.floating], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """One env step of every copy; ``actions`` (B, n, 2) in [−1, 1] (clipped; NaN/inf refused).

        Raises:
            RuntimeError: before :meth:`reset`, or with ``autoreset=False`` while a copy has ended (call
                :meth:`reset_at` first); nothing changes.
        """
        self.simulation.require_episode("step()")
        if not self.autoreset and self._ended.any():
            ended = np.flatnonzero(self._ended).tolist()
            raise RuntimeError(
                f"copies {ended} have ended their episodes and autoreset=False: call reset_at(env.ended) (the bool "
                "mask of them) or reset() before step()"
            )
        B, n = self.num_envs, self.n_agents
        action = validate_action_array(actions, (B, n, 2), self.possible_agents)
        simulation = self.simulation
        outcome = simulation.step(action)
        obs = simulation.observe()
        infos: dict[str, Any] = {
            **simulation.infos(outcome.failed),
            "done": outcome.ended,
            "final_observation": obs,
            "final_state": simulation.state(),
        }
        rewards = outcome.rewards.astype(self.reward_dtype, copy=False)
        terminated = np.zeros((B, n), dtype=bool)
        truncated = np.repeat(outcome.ended[:, None], n, axis=1)
        if outcome.ended.any():
            copies = np.flatnonzero(outcome.ended)
            if self.autoreset:
                stats = simulation.restart(copies)
                obs = obs.copy()
                obs[copies] = simulation.observe(copies, stats)
            else:
                self._ended = self._ended | outcome.ended
        return obs, rewards, terminated, truncated, infos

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

    def observe(self) -> NDArray[np.float32]:
        """Every copy's observation of its present state, (B, n, obs_dim) float32 (computed anew: after
        :meth:`reset_at`, the reset copies' first observations beside the others' latest).
        """
        self.simulation.require_episode("observe()")
        return self.simulation.observe()

    def infos(self) -> dict[str, Any]:
        """The infos of every copy's present state, as :meth:`reset` gives them (those of :meth:`step` without
        the final entries): ``done`` is :attr:`ended`, ``numerical_failure`` all False.
        """
        self.simulation.require_episode("infos()")
        return {**self.simulation.infos(np.zeros(self.num_envs, dtype=bool)), "done": self._ended.copy()}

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


def _reward_dtype(dtype: DTypeLike) -> np.dtype:
    """``dtype`` as numpy's float32 or float64; anything else refused (``ValueError``, or
    :class:`InputTypeError` for what is not a dtype at all).
    """
    try:
        resolved = np.dtype(dtype)
    except TypeError as error:
        raise InputTypeError(f"reward_dtype must be np.float32 or np.float64, got {dtype!r}: {error}") from None
    if resolved not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"reward_dtype must be np.float32 or np.float64, got {resolved}")
    return resolved
