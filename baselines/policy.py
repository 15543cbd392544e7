"""The policy interface every baseline and every learned policy shares.

A policy is made for one environment (it may read the scenario's known structure from it: the region,
the grid, the kernel basis K, the vessel's actuator limits and the control period), is ``reset(seed)`` at
the start of each episode, and maps the env's observation dict to its action dict with ``act``. A
decentralised policy computes vessel i's action from ``observations[agent_i]`` alone. ``information``
says in words what the policy uses, for the evaluation table.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

Observations = dict[str, NDArray[np.float32]]
Actions = dict[str, NDArray[np.float32]]

__all__ = ["Policy", "ZeroThrustPolicy", "RandomPolicy", "Observations", "Actions"]


@runtime_checkable
class Policy(Protocol):
    """Structural type of a policy (see the module docstring)."""

    name: str
    information: str

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; ``seed`` seeds any randomness of the policy."""

    def act(self, observations: Observations) -> Actions:
        """Actions for every agent present in ``observations``."""


class ZeroThrustPolicy:
    """No thrust, no torque: every vessel drifts with the current (a lower bound on effort, not on H)."""

    name = "drift"
    information = "none"

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: Observations) -> Actions:
        return {agent: np.zeros(2, dtype=np.float32) for agent in observations}


class RandomPolicy:
    """Uniform random actions in [−1, 1]², seeded by ``reset(seed)``."""

    name = "random"
    information = "none"

    def __init__(self) -> None:
        self._rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, observations: Observations) -> Actions:
        return {agent: self._rng.uniform(-1.0, 1.0, 2).astype(np.float32) for agent in observations}
