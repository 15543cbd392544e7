"""A trained SB3 model behind the shared policy interface of :mod:`baselines.policy`.

>>> policy = SB3Policy.load("logs/ppo/default_1")                      # doctest: +SKIP
>>> env = policy.make_env("default")   # the scenario, with the action interface the policy was trained on
>>> observations, _ = env.reset(seed=0); policy.reset(seed=0)
>>> actions = policy.act(observations)  # one deterministic predict call for all vessels

The policy is decentralised by construction: one network shared by all vessels maps each vessel's own
observation row to its action; the rows are only stacked so that a single ``predict`` serves the fleet.
The action is in the env's own interface (thrust, velocity set-points or waypoints, ``action_mode``), so a
run must be evaluated in an env with the same interface: :attr:`SB3Policy.env_overrides` holds those keys,
:meth:`SB3Policy.make_env` applies them, and :meth:`SB3Policy.check_env` refuses an env that differs.
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

from baselines.policy import Actions, Observations
from flowcov_env import parallel_env

__all__ = ["SB3Policy", "INTERFACE_KEYS"]

#: ScenarioConfig keys that change what an action or an observation means; a policy must be run with its own.
INTERFACE_KEYS = (
    "action_mode",
    "waypoint",
    "control_period",
    "speed_setpoint_max",
    "yaw_rate_setpoint_max",
    "tracking_gain",
    "observation_extras",
    "n_vessels",
    "region",
)

_INFORMATION = "own state, current and density measured at the vessel, neighbours' positions (the env observation)"


def _as_config_value(value: Any) -> Any:
    """Plain data (lists, mappings) as the values a ``ScenarioConfig`` override takes (tuples)."""
    if isinstance(value, list):
        return tuple(value)
    if isinstance(value, dict):
        return {k: _as_config_value(v) for k, v in value.items()}
    return value


def interface_overrides(env_config: Mapping[str, Any]) -> dict[str, Any]:
    """A training env's values of :data:`INTERFACE_KEYS`, as overrides of an evaluation scenario."""
    return {key: _as_config_value(env_config[key]) for key in INTERFACE_KEYS if key in env_config}


class SB3Policy:
    """A trained model as a :class:`baselines.policy.Policy`.

    Args:
        model: the SB3 algorithm (its ``predict`` is called with ``deterministic``).
        name: the row label in tables and plots.
        env_config: the training env's resolved ``ScenarioConfig`` as plain data (``config.yml["env_config"]``).
        obs_normalizer: a ``VecNormalize`` whose observation statistics are applied (if it normalises them).
        deterministic: use the mean action (default) instead of sampling.
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        name: str = "ppo",
        env_config: dict[str, Any] | None = None,
        obs_normalizer: Any = None,
        deterministic: bool = True,
    ) -> None:
        self.model = model
        self.name = name
        self.env_config = dict(env_config or {})
        self.obs_normalizer = obs_normalizer if getattr(obs_normalizer, "norm_obs", False) else None
        self.deterministic = deterministic
        extras = self.env_config.get("observation_extras") or []
        self.information = _INFORMATION + (f" + {', '.join(extras)} (privileged)" if extras else "")
        if self.env_config.get("action_mode") == "waypoint":
            hold = (self.env_config.get("waypoint") or {}).get("hold")
            self.information += f"; waypoint actions held {hold:g} s (the env's line-of-sight guidance)"
        self.run_dir: Path | None = None

    @classmethod
    def load(
        cls, run_dir: str | Path, which: str = "final", name: str | None = None, deterministic: bool = True
    ) -> SB3Policy:
        """The policy of a run folder written by ``training.train``.

        Args:
            run_dir: ``logs/<algo>/<scenario>_<n>``.
            which: ``"final"`` (``model.zip``) or ``"best"`` (``best_model.zip``, the EvalCallback's pick).
            name: the label (default ``"<algo> <folder name>"``).
            deterministic: act with the mean action (default) or sample.

        Raises:
            FileNotFoundError: the run folder lacks ``config.yml`` or the requested model.
        """
        from training.train import ALGOS

        run_dir = Path(run_dir)
        with open(run_dir / "config.yml", encoding="utf-8") as stream:
            config = yaml.safe_load(stream)
        files = {"final": "model.zip", "best": "best_model.zip"}
        if which not in files:
            raise ValueError(f"which must be 'final' or 'best', got {which!r}")
        path = run_dir / files[which]
        if not path.exists():
            raise FileNotFoundError(f"{path} not found (has the run finished?)")
        model = ALGOS[config["algo"]].load(str(path), device="cpu")
        normalizer = None
        if (run_dir / "vecnormalize.pkl").exists():
            with open(run_dir / "vecnormalize.pkl", "rb") as stream:
                normalizer = pickle.load(stream)
        policy = cls(
            model, name or f"{config['algo']} {run_dir.name}", config.get("env_config"), normalizer, deterministic
        )
        policy.run_dir = run_dir
        return policy

    # ------------------------------------------------------------------ interface
    @property
    def env_overrides(self) -> dict[str, Any]:
        """The training env's values of :data:`INTERFACE_KEYS` (to apply to an evaluation scenario)."""
        return interface_overrides(self.env_config)

    def make_env(self, scenario: str = "default", **kwargs: Any):
        """``parallel_env(scenario, **kwargs)`` with this policy's :attr:`env_overrides` on top."""
        return parallel_env(scenario=scenario, **{**kwargs, **self.env_overrides})

    def check_env(self, env: Any) -> None:
        """Raise ``ValueError`` if ``env`` does not have the interface this policy was trained on."""
        from training.envs import scenario_to_data

        config = env.unwrapped.config if hasattr(env, "unwrapped") else env.config
        for key in INTERFACE_KEYS:
            if key in self.env_config and scenario_to_data(getattr(config, key)) != self.env_config[key]:
                raise ValueError(
                    f"{self.name}: trained with {key}={self.env_config[key]!r}, the env has "
                    f"{key}={scenario_to_data(getattr(config, key))!r}; build the env with "
                    f"SB3Policy.make_env(...)"
                )
        expected = self.model.observation_space.shape
        actual_shape = env.observation_space(env.possible_agents[0]).shape
        if tuple(actual_shape) != tuple(expected):
            raise ValueError(f"{self.name}: observation shape {actual_shape} but the model expects {expected}")

    def reset(self, seed: int | None = None) -> None:
        """Seeds SB3's sampling when not deterministic (the network keeps no state between steps)."""
        if seed is not None and not self.deterministic:
            self.model.set_random_seed(seed)

    def act(self, observations: Observations) -> Actions:
        """Every agent's action from its own observation, in one batched ``predict``."""
        agents = list(observations)
        if not agents:
            return {}
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        if self.obs_normalizer is not None:
            batch = self.obs_normalizer.normalize_obs(batch)
        actions, _ = self.model.predict(batch, deterministic=self.deterministic)
        actions = np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0)
        return {agent: actions[i] for i, agent in enumerate(agents)}
