"""The policy interface every baseline and every learned policy shares.

A policy is made for one environment (it may read the scenario's known structure from it: the region,
the grid, the kernel basis K, the vessel's actuator limits and the control period), is ``reset(seed)`` at
the start of each episode, and maps the env's observation dict to its action dict with ``act``. A
decentralised policy computes vessel i's action from ``observations[agent_i]`` alone. ``information``
says in words what the policy uses, for the evaluation table.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

Observations = dict[str, NDArray[np.float32]]
Actions = dict[str, NDArray[np.float32]]

__all__ = [
    "Policy",
    "ZeroThrustPolicy",
    "RandomPolicy",
    "CallablePolicy",
    "ArrayPolicy",
    "policy_factory",
    "as_policy",
    "as_factory",
    "Observations",
    "Actions",
]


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


class CallablePolicy:
    """Any callable from the observation dict to the action dict, as a :class:`Policy` (no state, no seed)."""

    def __init__(
        self,
        function: Callable[[Observations], Actions],
        name: str = "policy",
        information: str = "the env observation (a user's callable)",
    ) -> None:
        self.function, self.name, self.information = function, name, information

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: Observations) -> Actions:
        return self.function(observations)


class ArrayPolicy(CallablePolicy):
    """A batched callable, (n, obs_dim) observations → (n, 2) actions in agent order, as a :class:`Policy`."""

    def act(self, observations: Observations) -> Actions:
        agents = list(observations)
        actions = np.asarray(self.function(np.stack([observations[a] for a in agents])), dtype=np.float32)
        if actions.shape != (len(agents), 2):
            raise ValueError(
                f"{self.name}: a batched policy must return ({len(agents)}, 2) actions, got {actions.shape}"
            )
        return {agent: actions[i] for i, agent in enumerate(agents)}


def policy_factory(function: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """Mark ``function`` as a factory ``env → policy`` (called once per episode with its env)."""
    function.is_policy_factory = True
    return function


def as_policy(value: Any, name: str = "policy") -> Policy:
    """``value`` as a :class:`Policy`: a policy as it is, a plain callable through :class:`CallablePolicy`."""
    if hasattr(value, "act") and hasattr(value, "reset"):
        return value
    if callable(value):
        return CallablePolicy(value, name)
    raise TypeError(
        f"{name}: a policy needs act() and reset(), or must be a callable observations → actions; "
        f"got {type(value).__name__}"
    )


def as_factory(value: Any, name: str = "policy") -> Callable[[Any], Policy]:
    """A factory ``env → Policy`` for ``value``: a :func:`policy_factory` (or a class) is called with the env,
    anything else is made a policy once (:func:`as_policy`) and shared by the episodes.
    """
    if getattr(value, "is_policy_factory", False) or isinstance(value, type):
        return lambda env: as_policy(value(env), name)
    policy = as_policy(value, name)
    return lambda env: policy
