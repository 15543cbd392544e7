"""The batched environment with torch tensors in and out, without copies on the CPU (VMAS-style).

:class:`TorchBatchedEnv` is a thin view of one :class:`~flowcov_env.batched.BatchedFlowCoverageEnv`: the
same physics, seeding, partial resets and episode ends (see that module), with tensors in place of the
arrays::

    env = TorchBatchedEnv(64, scenario="default", grid_cells=32)
    obs, infos = env.reset(seed=0)                        # obs (B, n, obs_dim) float32
    obs, rewards, terminated, truncated, infos = env.step(actions)   # actions (B, n, 2), any float tensor
    state = env.state()                                   # (B, state_dim) float32
    first = env.reset_at(torch.tensor([3, 5]), seed=7)    # (2, n, obs_dim): copies 3 and 5 only

Outputs: observations (B, n, obs_dim) float32, rewards (B, n) float32 (``reward_dtype=torch.float64`` for
the physics' own), terminated and truncated (B, n) bool, :meth:`TorchBatchedEnv.state` (B, state_dim)
float32, and ``infos`` a dict of tensors (``done`` (B,) bool, ``final_observation``, ``final_state``,
``coverage_cost``, ... as in :meth:`BatchedFlowCoverageEnv.step`). ``autoreset`` is the batched env's:
True resets an ended copy within the step, False leaves it for :meth:`TorchBatchedEnv.reset_at` and
refuses the next step meanwhile.

Copies: on the CPU every output is ``torch.from_numpy`` of the batched env's own array, so it shares its
memory (no copy; the env never writes into an array it has handed out, so the tensors stay valid). The
actions cannot be used in place: ``.numpy()`` of a CPU tensor is free, but the physics is float64 and
clips the actions to [−1, 1], so they are cast (and copied) once, as the arrays API does; the caller's
tensor is never written to. A tensor that needs grad is detached, one on another device is moved to the
CPU first (a copy), and with ``device`` other than the CPU every output is moved there (a copy).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from flowcov_env.batched import BatchedFlowCoverageEnv, Seeds
from flowcov_env.scenarios import ScenarioConfig
from flowcov_env.simulation import InputTypeError

__all__ = ["TorchBatchedEnv"]

_REWARD_DTYPES = {torch.float32: np.float32, torch.float64: np.float64}
# dtypes numpy has no counterpart for, widened to float32 before .numpy()
_NUMPY_LESS = (torch.bfloat16, torch.float16)


class TorchBatchedEnv:
    """:class:`~flowcov_env.batched.BatchedFlowCoverageEnv` with torch tensors in and out; see the module
    docstring.

    Args:
        num_envs: B, the number of copies (≥ 1).
        scenario: a preset name or a :class:`~flowcov_env.scenarios.ScenarioConfig`.
        autoreset: reset ended copies within the step (True) or leave them for :meth:`reset_at` (False).
        reward_dtype: ``torch.float32`` (the default) or ``torch.float64``.
        device: where the outputs go; the CPU (the default) shares memory with the env's arrays, any other
            device gets copies.
        **overrides: ``max_cycles``, ``parallel`` and any ``ScenarioConfig`` field, as for the batched env.
    """

    def __init__(
        self,
        num_envs: int,
        scenario: str | ScenarioConfig = "default",
        *,
        autoreset: bool = True,
        reward_dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        **overrides: Any,
    ) -> None:
        if reward_dtype not in _REWARD_DTYPES:
            raise ValueError(f"reward_dtype must be torch.float32 or torch.float64, got {reward_dtype!r}")
        env = BatchedFlowCoverageEnv(
            num_envs, scenario=scenario, autoreset=autoreset, reward_dtype=_REWARD_DTYPES[reward_dtype], **overrides
        )
        self._bind(env, device)

    @classmethod
    def from_env(cls, env: BatchedFlowCoverageEnv, device: str | torch.device = "cpu") -> TorchBatchedEnv:
        """A tensor view of an existing batched env (its ``autoreset`` and ``reward_dtype`` as they are)."""
        if not isinstance(env, BatchedFlowCoverageEnv):
            raise InputTypeError(f"env must be a BatchedFlowCoverageEnv, got {type(env).__name__}")
        view = cls.__new__(cls)
        view._bind(env, device)
        return view

    def _bind(self, env: BatchedFlowCoverageEnv, device: str | torch.device) -> None:
        """Attach the batched env and the output device (what ``__init__`` and :meth:`from_env` share)."""
        self.env = env
        self.device = torch.device(device)
        self._on_cpu = self.device.type == "cpu"
        self.num_envs, self.n_agents = env.num_envs, env.n_agents
        self.possible_agents = list(env.possible_agents)
        self.observation_dim = env.observation_layout.size
        self.state_dim = env.state_layout.size
        self.action_dim = 2
        self.single_observation_space = env.single_observation_space
        self.single_action_space = env.single_action_space
        self.state_space = env.state_space

    @property
    def autoreset(self) -> bool:
        return self.env.autoreset

    @property
    def reward_dtype(self) -> torch.dtype:
        return torch.float32 if self.env.reward_dtype == np.float32 else torch.float64

    # ------------------------------------------------------------------ conversions
    def tensor(self, array: np.ndarray) -> torch.Tensor:
        """``array`` as a tensor on :attr:`device`: on the CPU ``torch.from_numpy`` (same memory)."""
        tensor = torch.from_numpy(array)
        return tensor if self._on_cpu else tensor.to(self.device)

    def _tensors(self, infos: dict[str, Any]) -> dict[str, torch.Tensor]:
        return {key: self.tensor(np.asarray(value)) for key, value in infos.items()}

    @staticmethod
    def _array(value: object) -> object:
        """A tensor as a numpy array (detached, on the CPU; float16/bfloat16 widened to float32), anything
        else as it is (the batched env validates it).
        """
        if not isinstance(value, torch.Tensor):
            return value
        value = value.detach()
        if value.dtype in _NUMPY_LESS:
            value = value.float()
        return value.cpu().numpy()

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: Seeds = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Reset every copy (``seed`` s seeds copy k with s + k); observations (B, n, obs_dim) and infos."""
        obs, infos = self.env.reset(seed=seed)
        return self.tensor(obs), self._tensors(infos)

    def reset_at(self, indices: torch.Tensor | Sequence[int] | int, seed: Seeds = None) -> torch.Tensor:
        """Start a new episode in the copies ``indices`` (ints, or a (B,) bool mask; a tensor or not); their
        first observations (len(indices), n, obs_dim). ``seed`` as for the batched env's ``reset_at``.
        """
        return self.tensor(self.env.reset_at(self._array(indices), seed=seed))

    def seed(self, seed: Seeds = None) -> None:
        """Re-seed the copies' generators without resetting (the batched env's ``seed``)."""
        self.env.seed(seed)

    def step(
        self, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """One step of every copy; ``actions`` (B, n, 2) in [−1, 1] (clipped). Returns observations
        (B, n, obs_dim) float32, rewards (B, n), terminated and truncated (B, n) bool, and infos.
        """
        obs, rewards, terminated, truncated, infos = self.env.step(self._array(actions))
        return (
            self.tensor(obs),
            self.tensor(rewards),
            self.tensor(terminated),
            self.tensor(truncated),
            self._tensors(infos),
        )

    def observe(self) -> torch.Tensor:
        """Every copy's present observation, (B, n, obs_dim) float32."""
        return self.tensor(self.env.observe())

    def infos(self) -> dict[str, torch.Tensor]:
        """The present state's infos, as :meth:`reset` gives them."""
        return self._tensors(self.env.infos())

    def state(self) -> torch.Tensor:
        """Global state of every copy, (B, state_dim) float32."""
        return self.tensor(self.env.state())

    @property
    def ended(self) -> torch.Tensor:
        """(B,) bool: the copies that have ended and wait for :meth:`reset_at` (``autoreset=False``)."""
        return self.tensor(self.env.ended)

    def close(self) -> None:
        self.env.close()
