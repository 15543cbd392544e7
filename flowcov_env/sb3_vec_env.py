"""The batched environment as a Stable-Baselines3 ``VecEnv``: one row per vessel per copy.

One network shared by all vessels (parameter sharing) is trained by treating every vessel of every copy
as one row: ``num_envs = n_copies × n_agents`` and ``row = copy_index × n_agents + agent_index`` (agents
in ``possible_agents`` order); observations are float32 ``(num_envs, obs_dim)``, actions
``(num_envs, 2)`` in the env's own action interface; rewards float32 (the batched env's
``reward_dtype=np.float32``). ``seed(s)`` seeds copy k with ``s + k`` at the next
:meth:`reset` (then cleared; later resets continue each copy's generator), so copy k replays the single
env's ``reset(seed=s + k)``.

Episode ends: every vessel of a copy ends at the same step; ``done = terminated or truncated`` per row,
``info["TimeLimit.truncated"] = truncated and not terminated``, and on a done row
``info["terminal_observation"]`` is that vessel's last observation of the finished episode (the returned
row is already the first of the next one). Each row's info also carries ``coverage_cost`` (H of its copy,
unnormalised) and ``normalized_cost`` (H/H_ref); ``full_infos=True`` adds the single env's per-agent
entries (``cell_cost``, ``cell_mass``,
``position``, ``centroid``, ``numerical_failure``) at the price of building them for every row.

Needs ``stable-baselines3`` (the ``train`` extra); the rest of ``flowcov_env`` does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from flowcov_env.batched import BatchedFlowCoverageEnv
from flowcov_env.scenarios import ScenarioConfig

__all__ = ["FlowCoverageVecEnv"]


class FlowCoverageVecEnv(VecEnv):
    """``n_copies`` copies of a scenario (one :class:`BatchedFlowCoverageEnv`) as an SB3 ``VecEnv``.

    Args:
        n_copies: copies of the scenario.
        scenario: a preset name or a ``ScenarioConfig``; ``**overrides`` as for the single env.
        full_infos: give every row the single env's per-agent info entries.
        parallel: spread the copies over the CPU cores (numba threads; off by default).
    """

    def __init__(
        self,
        n_copies: int,
        scenario: str | ScenarioConfig = "default",
        full_infos: bool = False,
        parallel: bool | None = None,
        **overrides: Any,
    ) -> None:
        self.env = BatchedFlowCoverageEnv(
            n_copies, scenario=scenario, parallel=parallel, reward_dtype=np.float32, **overrides
        )
        self.n_copies, self.n_agents = self.env.num_envs, self.env.n_agents
        self.possible_agents = list(self.env.possible_agents)
        self.full_infos = full_infos
        self.render_mode = None
        self._seed: int | None = None
        self._actions: np.ndarray | None = None
        super().__init__(self.n_copies * self.n_agents, self.env.single_observation_space, self.env.single_action_space)

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seed = int(seed)
        return [self._seed + row // self.n_agents for row in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        obs, infos = self.env.reset(seed=self._seed)
        self._seed = None
        self.reset_infos = self._row_infos(infos, np.zeros(self.n_copies, dtype=bool), None, None)
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(
                f"actions must have shape (num_envs, 2) = {(self.num_envs, 2)} "
                f"({self.n_copies} copies × {self.n_agents} agents), got {actions.shape}"
            )
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without a pending step_async()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, infos = self.env.step(actions.reshape(self.n_copies, self.n_agents, 2))
        done = terminated | truncated
        row_infos = self._row_infos(infos, infos["done"], truncated & ~terminated, infos["final_observation"])
        return obs.reshape(self.num_envs, -1), rewards.reshape(-1), done.reshape(-1), row_infos

    def _row_infos(
        self, infos: dict[str, Any], done: np.ndarray, time_limit: np.ndarray | None, final: np.ndarray | None
    ) -> list[dict[str, Any]]:
        n = self.n_agents
        costs, normalized = infos["coverage_cost"].tolist(), infos["normalized_cost"].tolist()
        rows = [
            {"TimeLimit.truncated": False, "coverage_cost": costs[row // n], "normalized_cost": normalized[row // n]}
            for row in range(self.num_envs)
        ]
        if self.full_infos:
            cell_cost, cell_mass = infos["cell_cost"].tolist(), infos["cell_mass"].tolist()
            failed = infos["numerical_failure"].tolist()
            for row, info in enumerate(rows):
                b, i = divmod(row, n)
                info.update(
                    cell_cost=cell_cost[b][i],
                    cell_mass=cell_mass[b][i],
                    position=infos["position"][b, i],
                    centroid=infos["centroid"][b, i],
                    numerical_failure=failed[b],
                )
        for b in np.flatnonzero(done):
            for i in range(n):
                info = rows[b * n + i]
                info["TimeLimit.truncated"] = bool(time_limit[b, i]) if time_limit is not None else False
                if final is not None:
                    info["terminal_observation"] = final[b, i].copy()
        return rows

    def get_state(self) -> dict[str, Any]:
        """The simulation's snapshot and the pending seed (:meth:`flowcov_env.simulation.Simulation.get_state`)."""
        return {"simulation": self.env.simulation.get_state(), "seed": self._seed}

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue exactly from a :meth:`get_state` snapshot (the next step is the one that would have followed)."""
        self.env.simulation.set_state(state["simulation"])  # a started snapshot carries the partition
        self._seed = state["seed"]

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name) if attr_name == "render_mode" else getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any):
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.n_copies)]
