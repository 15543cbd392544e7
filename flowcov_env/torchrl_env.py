"""The batched environment as a TorchRL ``EnvBase``: multi-agent keys as TorchRL's VMAS wrapper lays them out.

:class:`FlowCoverageTorchRLEnv` has ``batch_size = (B,)`` (B copies of the scenario) and one agent group,
``"agents"`` (the n vessels, in ``possible_agents`` order), with TorchRL's MARL conventions (those of its
``VmasEnv``, and of ``PettingZooWrapper`` for the global state)::

    action:       ("agents", "action")        (B, n, 2) float32 in [-1, 1]
    observation:  ("agents", "observation")   (B, n, obs_dim) float32
                  ("agents", "info", "cell_cost"), ("agents", "info", "cell_mass")   (B, n, 1) float32
                  "state"                     (B, state_dim) float32 (with return_state=True, the default)
                  ("info", "coverage_cost"), ("info", "normalized_cost")   (B, 1) float32: H and H/H_ref
    reward:       ("agents", "reward")        (B, n, 1) float32
    done:         "done", "terminated", "truncated"   (B, 1) bool (all vessels of a copy end together)

Episodes end by truncation only (``max_cycles``, or a numerical failure with
``on_numerical_failure="truncate"``): ``terminated`` is always False, ``done == truncated``. The underlying
batched env runs with ``autoreset=False``; TorchRL resets the ended copies itself (``rollout``,
``step_and_maybe_reset`` and the collectors pass a ``"_reset"`` mask, which becomes one
:meth:`~flowcov_env.batched.BatchedFlowCoverageEnv.reset_at`), so ``("next", ...)`` holds the last
observation of an ended episode and the root the first of the next one. ``set_seed(s)`` re-seeds copy k
with s + k (the next episode of each copy, whole or partial reset, starts from it), so a seeded env
replays :class:`~flowcov_env.batched.BatchedFlowCoverageEnv` ``reset(seed=s)``.

Tensors come from :class:`~flowcov_env.torch_env.TorchBatchedEnv`: no copy on the CPU beyond those
TorchRL's ``TensorDict`` makes (the per-agent infos and costs are cast to float32, a copy).

Needs ``torchrl`` (the ``torchrl`` extra; install torch==2.13.0 first); the rest of ``flowcov_env`` does not::

    from torchrl.envs.utils import check_env_specs
    env = FlowCoverageTorchRLEnv(32, scenario="default", grid_cells=32)
    check_env_specs(env)
    rollout = env.rollout(100, break_when_any_done=False)   # a TensorDict of batch size (32, 100)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from flowcov_env.scenarios import ScenarioConfig
from flowcov_env.torch_env import TorchBatchedEnv

__all__ = ["FlowCoverageTorchRLEnv"]

GROUP = "agents"


class FlowCoverageTorchRLEnv(EnvBase):
    """B copies of a scenario as one TorchRL env of batch size (B,); see the module docstring.

    Args:
        num_envs: B, the number of copies (≥ 1).
        scenario: a preset name or a :class:`~flowcov_env.scenarios.ScenarioConfig`.
        return_state: add the global ``"state"`` (B, state_dim) to the observations (a centralised critic's).
        device: the tensors' device (the CPU shares memory with the env's arrays; others get copies).
        **overrides: ``max_cycles``, ``parallel`` and any ``ScenarioConfig`` field, as for the batched env.
    """

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "default",
        *,
        return_state: bool = True,
        device: str | torch.device = "cpu",
        **overrides: Any,
    ) -> None:
        self.flowcov = TorchBatchedEnv(
            num_envs, scenario=scenario, autoreset=False, reward_dtype=torch.float32, device=device, **overrides
        )
        super().__init__(device=device, batch_size=torch.Size([self.flowcov.num_envs]))
        self.return_state = bool(return_state)
        self.n_agents = self.flowcov.n_agents
        self.possible_agents = list(self.flowcov.possible_agents)
        self.group_map = {GROUP: list(self.possible_agents)}
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        """The specs of the module docstring, with the batch dimension (B,) in front."""
        B, n, device = self.flowcov.num_envs, self.n_agents, self.device
        env = self.flowcov.env
        per_agent = (B, n)

        def bounded(bounds: tuple[np.ndarray, np.ndarray], shape: tuple[int, ...]) -> Bounded:
            low, high = (torch.as_tensor(b, dtype=torch.float32).expand(shape).clone() for b in bounds)
            return Bounded(low=low, high=high, shape=shape, dtype=torch.float32, device=device)

        def flag() -> Categorical:
            return Categorical(n=2, shape=(B, 1), dtype=torch.bool, device=device)

        obs_dim, state_dim = self.flowcov.observation_dim, self.flowcov.state_dim
        observation = Composite(
            {
                GROUP: Composite(
                    {
                        "observation": bounded(env.observation_layout.bounds(), (*per_agent, obs_dim)),
                        "info": Composite(
                            {
                                "cell_cost": Unbounded(shape=(*per_agent, 1), dtype=torch.float32, device=device),
                                "cell_mass": Unbounded(shape=(*per_agent, 1), dtype=torch.float32, device=device),
                            },
                            shape=per_agent,
                        ),
                    },
                    shape=per_agent,
                ),
                "info": Composite(
                    {
                        "coverage_cost": Unbounded(shape=(B, 1), dtype=torch.float32, device=device),
                        "normalized_cost": Unbounded(shape=(B, 1), dtype=torch.float32, device=device),
                    },
                    shape=(B,),
                ),
            },
            shape=(B,),
        )
        if self.return_state:
            observation["state"] = bounded(env.state_layout.bounds(), (B, state_dim))
        self.observation_spec = observation
        self.action_spec = Composite(
            {GROUP: Composite({"action": bounded((-np.ones(2), np.ones(2)), (*per_agent, 2))}, shape=per_agent)},
            shape=(B,),
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    {"reward": Unbounded(shape=(*per_agent, 1), dtype=torch.float32, device=device)},
                    shape=per_agent,
                )
            },
            shape=(B,),
        )
        self.done_spec = Composite({"done": flag(), "terminated": flag(), "truncated": flag()}, shape=(B,))

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        """Re-seed copy k's generator with ``seed + k`` (None: leave the generators as they are)."""
        self.flowcov.seed(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Reset the copies the ``"_reset"`` mask names (all of them without one); the observations of all."""
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None or bool(mask.all()):
            obs, _ = self.flowcov.reset()
        else:
            self.flowcov.reset_at(mask.reshape(-1).to(torch.bool))
            obs = self.flowcov.observe()
        B = self.flowcov.num_envs
        done = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        out = self._output(obs, self.flowcov.infos())
        out.update({"done": done, "terminated": done.clone(), "truncated": done.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One step of every copy with the ``("agents", "action")`` entry."""
        obs, rewards, terminated, truncated, infos = self.flowcov.step(tensordict.get((GROUP, "action")))
        out = self._output(obs, infos, rewards=rewards.unsqueeze(-1))
        out.update(
            {"done": infos["done"].unsqueeze(-1), "terminated": terminated[:, :1], "truncated": truncated[:, :1]}
        )
        return out

    def _output(
        self, obs: torch.Tensor, infos: dict[str, torch.Tensor], rewards: torch.Tensor | None = None
    ) -> TensorDict:
        """The observation entries (and the rewards, after a step) as a TensorDict of batch size (B,)."""
        B, n = self.flowcov.num_envs, self.n_agents
        agents = {
            "observation": obs,
            "info": TensorDict(
                {
                    "cell_cost": infos["cell_cost"].to(torch.float32).unsqueeze(-1),
                    "cell_mass": infos["cell_mass"].to(torch.float32).unsqueeze(-1),
                },
                batch_size=(B, n),
                device=self.device,
            ),
        }
        if rewards is not None:
            agents["reward"] = rewards
        source: dict[str, Any] = {
            GROUP: TensorDict(agents, batch_size=(B, n), device=self.device),
            "info": TensorDict(
                {
                    "coverage_cost": infos["coverage_cost"].to(torch.float32).unsqueeze(-1),
                    "normalized_cost": infos["normalized_cost"].to(torch.float32).unsqueeze(-1),
                },
                batch_size=(B,),
                device=self.device,
            ),
        }
        if self.return_state:
            source["state"] = self.flowcov.state()
        return TensorDict(source, batch_size=(B,), device=self.device)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.flowcov.close()
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.flowcov.num_envs}, n_agents={self.n_agents}, "
            f"scenario={self.flowcov.env.config.name!r}, device={self.device})"
        )
