"""Expose copies of a PettingZoo ``ParallelEnv`` as one Stable-Baselines3 ``VecEnv``.

All agents share one policy (parameter sharing): every agent of every env copy
becomes one row of the SB3 vectorised environment.  Two implementations share
all of their logic:

* :class:`ParallelEnvVecEnv` -- every copy lives in the calling process;
* :class:`SubprocParallelEnvVecEnv` -- every copy lives in its own worker
  process and is driven through a :func:`multiprocessing.Pipe`.

Both delegate the per-copy work (dict <-> array conversion, validation,
``TimeLimit.truncated``, ``terminal_observation`` and automatic reset) to one
private ``_CopyStepper``; they only differ in *where* that stepper runs.

Row layout
----------
``num_envs = n_copies * n_agents`` and rows are ordered copy-major::

    row = copy_index * n_agents + agent_index

where ``agent_index`` is the position of the agent in ``env.possible_agents``
(which must be the same list for all copies).  Observations are returned as a
``float32`` array of shape ``(num_envs, *obs_shape)``; actions must be given as
an array of shape ``(num_envs, *act_shape)``.  Row indices passed to
``get_attr`` / ``set_attr`` / ``env_method`` / ``env_is_wrapped`` are mapped to
their copy; each copy is queried (or modified, or called) once and the answer
is repeated for every requested row of that copy.

Seeding
-------
SB3 semantics, with one seed per *copy*: ``seed(s)`` stores ``s + copy_index``
for every copy; the seeds are passed to ``env.reset(seed=...)`` at the next
:meth:`reset` and then cleared.  Later resets (including automatic resets at
the end of an episode) are unseeded, so each env's own RNG simply continues and
a seeded run is reproducible.  ``PPO(..., seed=s)`` calls ``env.seed(s)``
before its first ``reset()``, so seeded training runs are reproducible too.
``set_options`` works the same way (used once, at the next :meth:`reset`).

Episode end, truncation and bootstrapping
-----------------------------------------
The adaptor assumes a fixed agent set: every agent in ``possible_agents`` is
active from ``reset()`` until the episode ends, and all agents of a copy end
their episode at the same step.  ``done = terminated or truncated`` per row.
For every row the info dict is the agent's own env info plus::

    info["TimeLimit.truncated"] = truncated and not terminated

and, when the copy's episode has ended (all its agents done), the copy is reset
automatically, the returned observation rows are the first observation of the
new episode and ``info["terminal_observation"]`` holds that agent's last
observation of the finished episode.  This is exactly what SB3's on-policy
algorithms (PPO/A2C) need: at a time-limit truncation they add
``gamma * V(info["terminal_observation"])`` to the reward instead of treating
the cut-off as a real terminal state; off-policy algorithms use
``terminal_observation`` as the next observation.  If only some agents of a
copy are done, :class:`NotImplementedError` is raised; if a copy returns data
for a different agent set, :class:`RuntimeError` is raised.

``info["episode"]`` statistics are not produced; wrap the adaptor in
:class:`stable_baselines3.common.vec_env.VecMonitor` to get them (it works
per row, i.e. per agent).

Why not SuperSuit?
------------------
SuperSuit 3.11's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``
crashes with ``PPO(seed=...)`` because its ``ConcatVecEnv`` has no ``seed``
method, and it never sets ``info["TimeLimit.truncated"]``, so SB3 cannot
bootstrap at time-limit truncations.  This adaptor exists to fix both.

Examples
--------
>>> from functools import partial
>>> venv = ParallelEnvVecEnv([partial(make_env, seed_offset=i) for i in range(4)])  # doctest: +SKIP
>>> model = PPO("MlpPolicy", venv, seed=0)  # doctest: +SKIP

For :class:`SubprocParallelEnvVecEnv` the factories must be picklable with
cloudpickle and, with the default ``"forkserver"``/``"spawn"`` start methods,
the creating script must be guarded by ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import traceback
import warnings
from abc import abstractmethod
from collections.abc import Callable, Sequence
from copy import deepcopy
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    CloudpickleWrapper,
    VecEnv,
    VecEnvIndices,
)

__all__ = ["EnvFactory", "ParallelEnvVecEnv", "SubprocParallelEnvVecEnv"]

#: A zero-argument callable building one fresh ``ParallelEnv`` copy.
EnvFactory = Callable[[], ParallelEnv]

#: What one copy returns from ``step``: obs, rewards, dones, infos, reset infos
#: (the latter only when the copy was reset automatically, else ``None``).
_CopyStepResult = tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]], list[dict[str, Any]] | None]

_FIXED_AGENTS_NOTE = (
    "This adaptor assumes a fixed agent set: every agent in possible_agents is active from reset() "
    "until the episode ends, and all agents end their episode at the same step."
)


# --------------------------------------------------------------------------------------
# Per-copy logic (shared by the in-process and the subprocess implementations)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _CopySpec:
    """Agents and spaces of one env copy, as reported by its stepper."""

    possible_agents: list[Any]
    observation_spaces: list[spaces.Space]
    action_spaces: list[spaces.Space]


class _CopyStepper:
    """Drive one ``ParallelEnv`` copy with array-in / array-out semantics.

    Every public method is a command that the vectorised env can execute either
    directly (in-process) or in a worker process (by name, through a pipe).

    Parameters
    ----------
    env : ParallelEnv
        The env copy to drive.

    Raises
    ------
    ValueError
        If ``env.possible_agents`` is empty or contains duplicates.
    """

    def __init__(self, env: ParallelEnv) -> None:
        self.env = env
        self.agents: list[Any] = list(env.possible_agents)
        if not self.agents:
            raise ValueError("env.possible_agents is empty; need at least one agent")
        if len(set(self.agents)) != len(self.agents):
            raise ValueError(f"env.possible_agents contains duplicates: {self.agents}")
        self._agent_set = set(self.agents)
        self._obs_shape: tuple[int, ...] | None = getattr(env.observation_space(self.agents[0]), "shape", None)

    # -- commands ------------------------------------------------------------------

    def describe(self) -> _CopySpec:
        """Return the copy's agents and per-agent spaces (validated by the caller)."""
        return _CopySpec(
            possible_agents=list(self.agents),
            observation_spaces=[self.env.observation_space(agent) for agent in self.agents],
            action_spaces=[self.env.action_space(agent) for agent in self.agents],
        )

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """Reset the copy.

        Parameters
        ----------
        seed : int or None
            Seed passed to ``env.reset``.
        options : dict or None
            Options passed to ``env.reset``.

        Returns
        -------
        obs : np.ndarray
            ``float32`` array of shape ``(n_agents, *obs_shape)``.
        infos : list of dict
            One reset info dict per agent, in ``possible_agents`` order.
        """
        obs, infos = self.env.reset(seed=seed, options=options)
        self._check_agent_keys(obs, "observations", "reset")
        infos = infos or {}
        return self._stack_obs(obs), [dict(infos.get(agent) or {}) for agent in self.agents]

    def step(self, actions: np.ndarray) -> _CopyStepResult:
        """Step the copy and reset it automatically when its episode ended.

        Parameters
        ----------
        actions : np.ndarray
            Array of shape ``(n_agents, *act_shape)``, rows in ``possible_agents`` order.

        Returns
        -------
        obs : np.ndarray
            ``float32`` array ``(n_agents, *obs_shape)``; first observation of the
            new episode if the copy was reset.
        rewards : np.ndarray
            ``float32`` array ``(n_agents,)``.
        dones : np.ndarray
            ``bool`` array ``(n_agents,)``, ``terminated or truncated``.
        infos : list of dict
            Per-agent env info plus ``"TimeLimit.truncated"`` and, at episode end,
            ``"terminal_observation"``.
        reset_infos : list of dict or None
            Per-agent reset infos if the copy was reset, else ``None``.

        Raises
        ------
        NotImplementedError
            If some but not all agents are done.
        RuntimeError
            If the env returns data for a different agent set.
        """
        obs, rewards, terminations, truncations, infos = self.env.step(
            {agent: actions[i] for i, agent in enumerate(self.agents)}
        )
        self._check_agent_keys(obs, "observations", "step")
        self._check_agent_keys(rewards, "rewards", "step")
        self._check_agent_keys(terminations, "terminations", "step")
        self._check_agent_keys(truncations, "truncations", "step")
        infos = infos or {}

        obs_arr = self._stack_obs(obs)
        reward_arr = np.array([rewards[agent] for agent in self.agents], dtype=np.float32)
        terminated = np.array([bool(terminations[agent]) for agent in self.agents], dtype=bool)
        truncated = np.array([bool(truncations[agent]) for agent in self.agents], dtype=bool)
        dones = terminated | truncated
        if dones.any() and not dones.all():
            done_agents = [agent for agent, done in zip(self.agents, dones, strict=True) if done]
            live_agents = [agent for agent, done in zip(self.agents, dones, strict=True) if not done]
            raise NotImplementedError(
                f"Agents {done_agents} ended their episode while {live_agents} continue. "
                f"Removing agents mid-episode is not supported. {_FIXED_AGENTS_NOTE}"
            )

        step_infos: list[dict[str, Any]] = []
        for i, agent in enumerate(self.agents):
            info = dict(infos.get(agent) or {})
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            step_infos.append(info)

        reset_infos: list[dict[str, Any]] | None = None
        if dones.all():
            for i, info in enumerate(step_infos):
                info["terminal_observation"] = obs_arr[i].copy()
            obs_arr, reset_infos = self.reset()
        return obs_arr, reward_arr, dones, step_infos, reset_infos

    def get_attr(self, attr_name: str) -> Any:
        """Return ``getattr(env, attr_name)``."""
        return getattr(self.env, attr_name)

    def set_attr(self, attr_name: str, value: Any) -> None:
        """Do ``setattr(env, attr_name, value)``."""
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        """Call ``env.<method_name>(*args, **kwargs)`` and return its result."""
        return getattr(self.env, method_name)(*args, **kwargs)

    def is_wrapped(self, wrapper_class: type) -> bool:
        """Return whether ``env`` or any env below it (via ``.env``) is a ``wrapper_class``."""
        env: Any = self.env
        seen: set[int] = set()
        while env is not None and id(env) not in seen:
            if isinstance(env, wrapper_class):
                return True
            seen.add(id(env))
            env = env.__dict__.get("env") if hasattr(env, "__dict__") else None
        return False

    def render(self) -> Any:
        """Return ``env.render()``."""
        return self.env.render()

    def close(self) -> None:
        """Close the env."""
        self.env.close()

    # -- helpers -------------------------------------------------------------------

    def _check_agent_keys(self, mapping: dict[Any, Any], what: str, call: str) -> None:
        keys = set(mapping)
        if keys != self._agent_set:
            missing = [agent for agent in self.agents if agent not in keys]
            unexpected = sorted(map(repr, keys - self._agent_set))
            raise RuntimeError(
                f"env.{call}() returned {what} for a different agent set than possible_agents "
                f"{self.agents}: missing {missing}, unexpected [{', '.join(unexpected)}]. {_FIXED_AGENTS_NOTE}"
            )

    def _stack_obs(self, obs: dict[Any, Any]) -> np.ndarray:
        arr = np.stack([np.asarray(obs[agent], dtype=np.float32) for agent in self.agents])
        if self._obs_shape is not None and arr.shape[1:] != tuple(self._obs_shape):
            raise RuntimeError(
                f"env returned observations of shape {arr.shape[1:]}, but the observation space "
                f"has shape {tuple(self._obs_shape)}"
            )
        return arr


# --------------------------------------------------------------------------------------
# Vectorised env (transport-independent part)
# --------------------------------------------------------------------------------------


def _validate_specs(specs: Sequence[_CopySpec]) -> tuple[list[Any], spaces.Box, spaces.Box]:
    """Check that all agents of all copies share one Box observation and action space.

    Returns
    -------
    possible_agents : list
        The common agent list.
    observation_space, action_space : gymnasium.spaces.Box
        The common spaces (as reported by the env).

    Raises
    ------
    ValueError
        Naming the first agent (and copy) whose agents or spaces differ, or if
        the spaces are not ``Box``.
    """
    ref = specs[0]
    agents = ref.possible_agents
    ref_agent = agents[0]
    ref_spaces = {"observation": ref.observation_spaces[0], "action": ref.action_spaces[0]}
    for kind, space in ref_spaces.items():
        if not isinstance(space, spaces.Box):
            raise ValueError(
                f"{kind} space of agent {ref_agent!r} (copy 0) is {space!r}; only gymnasium.spaces.Box is supported"
            )
    for copy_index, spec in enumerate(specs):
        if spec.possible_agents != agents:
            raise ValueError(
                f"copy {copy_index} has possible_agents {spec.possible_agents}, but copy 0 has {agents}; "
                "all copies must have the same agents in the same order"
            )
        for kind, copy_spaces in (("observation", spec.observation_spaces), ("action", spec.action_spaces)):
            for agent, space in zip(spec.possible_agents, copy_spaces, strict=True):
                if space != ref_spaces[kind]:
                    raise ValueError(
                        f"{kind} space of agent {agent!r} (copy {copy_index}) is {space!r}, but agent "
                        f"{ref_agent!r} (copy 0) has {ref_spaces[kind]!r}; all agents of all copies must "
                        f"share one identical {kind} space"
                    )
    return list(agents), ref_spaces["observation"], ref_spaces["action"]  # type: ignore[return-value]


def _as_float32_box(space: spaces.Box) -> spaces.Box:
    """Return ``space`` with ``float32`` dtype (the dtype of the returned observations)."""
    if space.dtype == np.float32:
        return space
    return spaces.Box(low=space.low.astype(np.float32), high=space.high.astype(np.float32), dtype=np.float32)


def _check_env_fns(env_fns: Sequence[EnvFactory]) -> list[EnvFactory]:
    env_fns = list(env_fns)
    if not env_fns:
        raise ValueError("env_fns is empty; need at least one env factory")
    for i, env_fn in enumerate(env_fns):
        if not callable(env_fn):
            raise ValueError(f"env_fns[{i}] is not callable (got {env_fn!r}); pass zero-argument env factories")
    return env_fns


def _options_equal(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # e.g. dicts holding numpy arrays
        return a is b


class _ParallelEnvVecEnvBase(VecEnv):
    """Shared implementation of the ``VecEnv`` API over ``n_copies`` steppers.

    Subclasses only provide the transport: :meth:`_submit` sends one command to
    a set of copies, :meth:`_collect` returns their results in that order
    (re-raising the first error), and :meth:`_shutdown` releases resources.

    Parameters
    ----------
    n_copies : int
        Number of env copies (the subclass must be able to reach them already).

    Attributes
    ----------
    n_copies : int
        Number of env copies.
    n_agents : int
        Number of agents per copy.
    possible_agents : list
        Agent order within a copy.
    """

    observation_space: spaces.Box
    action_space: spaces.Box

    def __init__(self, n_copies: int) -> None:
        self.n_copies = n_copies
        self.waiting = False
        self.closed = False
        try:
            agents, obs_space, act_space = _validate_specs(self._call("describe"))
            self.possible_agents: list[Any] = agents
            self.n_agents = len(agents)
            # num_envs is needed by get_attr("render_mode"), which VecEnv.__init__ calls.
            self.num_envs = n_copies * self.n_agents
            super().__init__(self.num_envs, _as_float32_box(obs_space), act_space)
        except BaseException:
            self._abort()
            raise
        self._reset_seeds()
        self._reset_options()

    # -- transport (implemented by subclasses) ---------------------------------------

    @abstractmethod
    def _submit(self, copies: Sequence[int], method: str, args_per_copy: Sequence[tuple[Any, ...]]) -> None:
        """Start ``_CopyStepper.<method>(*args)`` on each copy of ``copies``."""

    @abstractmethod
    def _collect(self) -> list[Any]:
        """Return the results of the last :meth:`_submit`, one per copy, in order."""

    @abstractmethod
    def _shutdown(self) -> None:
        """Release transport resources (after the copies were closed)."""

    def _call(
        self,
        method: str,
        args_per_copy: Sequence[tuple[Any, ...]] | None = None,
        copies: Sequence[int] | None = None,
    ) -> list[Any]:
        """Run one stepper command on ``copies`` (default: all) and return the results."""
        copies = list(range(self.n_copies)) if copies is None else list(copies)
        if args_per_copy is None:
            args_per_copy = [()] * len(copies)
        self._submit(copies, method, args_per_copy)
        return self._collect()

    def _drain(self) -> None:
        """Discard a pending ``step_async`` (results and errors)."""
        if self.waiting:
            self.waiting = False
            try:
                self._collect()
            except Exception:
                pass

    def _abort(self) -> None:
        """Best-effort cleanup after a failed construction."""
        try:
            self._call("close")
        except Exception:
            pass
        self._shutdown()
        self.closed = True

    # -- row <-> copy mapping -------------------------------------------------------

    def _rows(self, copy_index: int) -> slice:
        return slice(copy_index * self.n_agents, (copy_index + 1) * self.n_agents)

    def _row_copies(self, indices: VecEnvIndices) -> tuple[list[int], list[int]]:
        """Map row indices to ``(copy of each row, unique copies in first-seen order)``."""
        row_copies = []
        for index in self._get_indices(indices):
            row = int(index)
            if not -self.num_envs <= row < self.num_envs:
                raise IndexError(f"row index {row} out of range for num_envs={self.num_envs}")
            row_copies.append((row % self.num_envs) // self.n_agents)
        return row_copies, list(dict.fromkeys(row_copies))

    def _per_row(self, method: str, args: tuple[Any, ...], indices: VecEnvIndices) -> list[Any]:
        """Run ``method`` once per copy touched by ``indices``; return one result per row."""
        row_copies, copies = self._row_copies(indices)
        results = dict(zip(copies, self._call(method, [args] * len(copies), copies), strict=True))
        return [results[copy_index] for copy_index in row_copies]

    # -- seeding / options ----------------------------------------------------------

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Set the seeds used at the next :meth:`reset`: copy ``c`` gets ``seed + c``.

        Parameters
        ----------
        seed : int or None
            Base seed; ``None`` draws one from NumPy's global RNG (as SB3 does).

        Returns
        -------
        list of int
            The seed of each row's copy (length ``num_envs``).
        """
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + copy_index for copy_index in range(self.n_copies)]
        return [self._seeds[row // self.n_agents] for row in range(self.num_envs)]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Set the options passed to ``env.reset`` at the next :meth:`reset`.

        Parameters
        ----------
        options : dict, list of dict or None
            A dict (same options for every copy), a list with one dict per copy,
            or a list with one dict per row (rows of the same copy must agree).

        Raises
        ------
        ValueError
            If the list has the wrong length or rows of one copy disagree.
        """
        if options is None:
            options = {}
        if isinstance(options, dict):
            self._options = [deepcopy(options) for _ in range(self.n_copies)]
            return
        options = list(options)
        if len(options) == self.n_copies:
            self._options = deepcopy(options)
        elif len(options) == self.num_envs:
            per_copy = []
            for copy_index in range(self.n_copies):
                copy_options = options[self._rows(copy_index)]
                if not all(_options_equal(o, copy_options[0]) for o in copy_options):
                    raise ValueError(
                        f"options for the rows of copy {copy_index} differ; all agents of a copy share one reset"
                    )
                per_copy.append(deepcopy(copy_options[0]))
            self._options = per_copy
        else:
            raise ValueError(
                f"options must be a dict or a list of length n_copies={self.n_copies} or "
                f"num_envs={self.num_envs}, got a list of length {len(options)}"
            )

    def _reset_seeds(self) -> None:
        self._seeds = [None for _ in range(self.n_copies)]

    def _reset_options(self) -> None:
        self._options = [{} for _ in range(self.n_copies)]

    # -- core VecEnv API ------------------------------------------------------------

    def reset(self) -> np.ndarray:
        """Reset every copy with the pending seeds/options (then cleared).

        Returns
        -------
        np.ndarray
            ``float32`` observations of shape ``(num_envs, *obs_shape)``.
        """
        self._drain()
        results = self._call(
            "reset", [(self._seeds[c], self._options[c] or None) for c in range(self.n_copies)]
        )
        obs = np.empty((self.num_envs, *self.observation_space.shape), dtype=np.float32)
        for copy_index, (copy_obs, copy_infos) in enumerate(results):
            rows = self._rows(copy_index)
            obs[rows] = copy_obs
            self.reset_infos[rows] = copy_infos
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Validate ``actions`` and start stepping every copy.

        Parameters
        ----------
        actions : np.ndarray
            Array of shape ``(num_envs, *act_shape)``, rows in the copy-major layout.

        Raises
        ------
        ValueError
            If ``actions`` does not have shape ``(num_envs, *act_shape)``.
        RuntimeError
            If a step is already pending.
        """
        if self.waiting:
            raise RuntimeError("step_async() called while a step is pending; call step_wait() first")
        per_copy = self._split_actions(actions)
        self._submit(range(self.n_copies), "step", [(per_copy[c],) for c in range(self.n_copies)])
        self.waiting = True

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Wait for the step started by :meth:`step_async`.

        Returns
        -------
        obs : np.ndarray
            ``float32`` ``(num_envs, *obs_shape)``; rows of copies whose episode
            ended hold the first observation of their new episode.
        rewards : np.ndarray
            ``float32`` ``(num_envs,)``.
        dones : np.ndarray
            ``bool`` ``(num_envs,)``.
        infos : list of dict
            One per row, see the module docstring.
        """
        if not self.waiting:
            raise RuntimeError("step_wait() called without a pending step_async()")
        try:
            results: list[_CopyStepResult] = self._collect()
        finally:
            self.waiting = False
        obs = np.empty((self.num_envs, *self.observation_space.shape), dtype=np.float32)
        rewards = np.empty(self.num_envs, dtype=np.float32)
        dones = np.empty(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = []
        for copy_index, (copy_obs, copy_rewards, copy_dones, copy_infos, copy_reset_infos) in enumerate(results):
            rows = self._rows(copy_index)
            obs[rows] = copy_obs
            rewards[rows] = copy_rewards
            dones[rows] = copy_dones
            infos.extend(copy_infos)
            if copy_reset_infos is not None:
                self.reset_infos[rows] = copy_reset_infos
        return obs, rewards, dones, infos

    def _split_actions(self, actions: np.ndarray) -> np.ndarray:
        """Return a copy of ``actions`` shaped ``(n_copies, n_agents, *act_shape)``."""
        act_shape = tuple(self.action_space.shape)
        expected = (self.num_envs, *act_shape)
        arr = np.asarray(actions)
        if arr.shape != expected:
            raise ValueError(
                f"actions must have shape {expected} (num_envs={self.num_envs} rows = {self.n_copies} copies x "
                f"{self.n_agents} agents, action shape {act_shape}), got shape {arr.shape}"
            )
        return np.array(arr, dtype=self.action_space.dtype).reshape(self.n_copies, self.n_agents, *act_shape)

    def close(self) -> None:
        """Close every copy and release resources (idempotent)."""
        if self.closed:
            return
        self._drain()
        try:
            self._call("close")
        finally:
            self._shutdown()
            self.closed = True

    # -- attribute / method access ----------------------------------------------------

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Return ``attr_name`` of each requested row's copy (one value per row)."""
        return self._per_row("get_attr", (attr_name,), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on the copy of every requested row (once per copy)."""
        self._per_row("set_attr", (attr_name, value), indices)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call ``method_name`` once per copy touched by ``indices``.

        Returns
        -------
        list
            One result per requested row (rows of the same copy share the result
            of the single call on that copy).
        """
        return self._per_row("env_method", (method_name, method_args, method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Return, per requested row, whether its copy is wrapped in ``wrapper_class``.

        PettingZoo wrappers are followed through their ``.env`` attribute, so
        ``pettingzoo.utils.BaseParallelWrapper`` subclasses are detected.
        """
        return self._per_row("is_wrapped", (wrapper_class,), indices)

    # -- rendering --------------------------------------------------------------------

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Return one ``env.render()`` image per *copy* (not per row)."""
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to obtain images."
            )
            return [None for _ in range(self.n_copies)]
        return self._call("render")

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Render the first copy when ``render_mode == "rgb_array"``; else SB3's default."""
        if self.render_mode == "rgb_array" and mode in (None, "rgb_array"):
            return self._call("render", copies=[0])[0]
        return super().render(mode=mode)


# --------------------------------------------------------------------------------------
# In-process implementation
# --------------------------------------------------------------------------------------


class ParallelEnvVecEnv(_ParallelEnvVecEnvBase):
    """All ``ParallelEnv`` copies in the current process, one SB3 row per agent.

    Parameters
    ----------
    env_fns : sequence of callables
        Zero-argument factories, one per copy; each must build a new env instance.

    Raises
    ------
    ValueError
        If ``env_fns`` is empty, two factories return the same instance, or the
        agents/spaces of the copies differ (the message names the agent).
    """

    def __init__(self, env_fns: Sequence[EnvFactory]) -> None:
        envs = [env_fn() for env_fn in _check_env_fns(env_fns)]
        if len({id(env.unwrapped) for env in envs}) != len(envs):
            raise ValueError(
                "Two env factories returned the same env instance; each factory must create a new env "
                "(use e.g. `lambda: make_env()`, not `lambda: env`)."
            )
        self._steppers: list[_CopyStepper] = []
        self._pending: list[tuple[_CopyStepper, str, tuple[Any, ...]]] = []
        try:
            self._steppers = [_CopyStepper(env) for env in envs]
        except BaseException:
            for env in envs:
                env.close()
            raise
        super().__init__(len(envs))

    @property
    def envs(self) -> list[ParallelEnv]:
        """The env copies, in copy order."""
        return [stepper.env for stepper in self._steppers]

    def _submit(self, copies: Sequence[int], method: str, args_per_copy: Sequence[tuple[Any, ...]]) -> None:
        # Deferred until _collect, so step_async/step_wait behave like DummyVecEnv.
        self._pending = [
            (self._steppers[c], method, args) for c, args in zip(copies, args_per_copy, strict=True)
        ]

    def _collect(self) -> list[Any]:
        pending, self._pending = self._pending, []
        return [getattr(stepper, method)(*args) for stepper, method, args in pending]

    def _shutdown(self) -> None:
        self._pending = []


# --------------------------------------------------------------------------------------
# Subprocess implementation
# --------------------------------------------------------------------------------------


def _pack_error(exc: BaseException) -> tuple[BaseException, str]:
    """Make ``exc`` safe to send through a pipe, keeping its traceback as text."""
    tb = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc, tb


def _worker(remote: Connection, parent_remote: Connection, env_fn_wrapper: CloudpickleWrapper) -> None:
    """Worker process loop: run ``_CopyStepper`` commands received on ``remote``.

    Every command ``(method, args)`` is answered with ``(True, result)`` or
    ``(False, (exception, traceback_text))``; ``"close"`` ends the loop.
    """
    parent_remote.close()
    stepper: _CopyStepper | None = None
    init_error: tuple[BaseException, str] | None = None
    try:
        stepper = _CopyStepper(env_fn_wrapper.var())
    except Exception as exc:  # reported on the first command
        init_error = _pack_error(exc)
    while True:
        try:
            method, args = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if stepper is None:
            remote.send((False, init_error))
        else:
            try:
                result = getattr(stepper, method)(*args)
            except Exception as exc:
                remote.send((False, _pack_error(exc)))
            else:
                remote.send((True, result))
        if method == "close":
            break
    remote.close()


class SubprocParallelEnvVecEnv(_ParallelEnvVecEnvBase):
    """Each ``ParallelEnv`` copy in its own worker process, one SB3 row per agent.

    Same behaviour and results as :class:`ParallelEnvVecEnv`; exceptions raised
    in a worker are re-raised in the parent with the remote traceback attached
    (as a note on Python >= 3.11, as ``__cause__`` before).

    Parameters
    ----------
    env_fns : sequence of callables
        Zero-argument factories, one per copy, picklable with cloudpickle.
    start_method : str or None
        A :mod:`multiprocessing` start method; default ``"forkserver"`` where
        available, else ``"spawn"`` (both thread-safe; ``"fork"`` is allowed).

    Raises
    ------
    ValueError
        If ``env_fns`` is empty or the agents/spaces of the copies differ.
    """

    def __init__(self, env_fns: Sequence[EnvFactory], start_method: str | None = None) -> None:
        env_fns = _check_env_fns(env_fns)
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        self.remotes: list[Connection] = []
        self.processes: list[Any] = []
        self._pending_copies: list[int] = []
        try:
            for env_fn in env_fns:
                remote, work_remote = ctx.Pipe()
                # daemon=True: if the main process crashes, workers do not hang around.
                process = ctx.Process(  # type: ignore[attr-defined]
                    target=_worker, args=(work_remote, remote, CloudpickleWrapper(env_fn)), daemon=True
                )
                process.start()
                work_remote.close()
                self.remotes.append(remote)
                self.processes.append(process)
        except BaseException:
            self._shutdown()
            raise
        super().__init__(len(env_fns))

    def _submit(self, copies: Sequence[int], method: str, args_per_copy: Sequence[tuple[Any, ...]]) -> None:
        self._pending_copies = list(copies)
        for copy_index, args in zip(self._pending_copies, args_per_copy, strict=True):
            self.remotes[copy_index].send((method, args))

    def _collect(self) -> list[Any]:
        pending, self._pending_copies = self._pending_copies, []
        results: list[Any] = []
        first_error: BaseException | None = None
        for copy_index in pending:  # receive every reply first, so the pipes stay in sync
            try:
                ok, payload = self.remotes[copy_index].recv()
            except (EOFError, OSError) as exc:
                ok, payload = False, (RuntimeError(f"worker process of copy {copy_index} died: {exc!r}"), "")
            if ok:
                results.append(payload)
            elif first_error is None:
                first_error, remote_tb = payload
                if remote_tb:
                    note = f"Raised in the worker process of copy {copy_index}:\n{remote_tb}"
                    if hasattr(first_error, "add_note"):  # Python >= 3.11
                        first_error.add_note(note)
                    else:
                        first_error.__cause__ = RuntimeError(note)
        if first_error is not None:
            raise first_error
        return results

    def _shutdown(self) -> None:
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join()
        for remote in self.remotes:
            remote.close()
