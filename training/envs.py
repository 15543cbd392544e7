"""Build ``flowcov_env`` vectorised envs for SB3, and turn a scenario into plain data.

One factory for every caller (training, evaluation callback, benchmark), so the row layout, the
seeding and the monitor wrapping are decided in one place:

* ``make_vec_env(scenario, env_kwargs, n_envs, seed, vec_env="dummy")`` returns a
  :class:`~stable_baselines3.common.vec_env.VecMonitor` over ``n_envs`` env copies, one row per vessel
  per copy, copy-major (``row = copy * n_vessels + vessel``), seeded so that copy ``c`` is reset with
  ``seed + c`` at the first reset.
* ``vec_env`` picks the transport: ``"dummy"`` (all copies in this process,
  :class:`~training.sb3_adaptor.ParallelEnvVecEnv`), ``"subproc"`` (one worker process per copy,
  :class:`~training.sb3_adaptor.SubprocParallelEnvVecEnv`) or ``"batched"``
  (``flowcov_env.sb3_vec_env.FlowCoverageVecEnv``, when installed: one array-batched simulator, same rows).
* ``action_transform``: an optional fixed map from the network's output to the env's action
  (:data:`ACTION_TRANSFORMS`), part of the policy, applied by :class:`ActionTransformVecEnv` in training and by
  :class:`training.policies.SB3Policy` at evaluation.
* ``scenario_to_data(config)`` is the resolved :class:`~flowcov_env.ScenarioConfig` as YAML-safe plain
  data (the current carries its ``kind`` so the mapping can be fed back as overrides).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.util
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from flowcov_env import ScenarioConfig, make_scenario, parallel_env
from flowcov_env.scenarios import CURRENT_KINDS
from training.sb3_adaptor import ParallelEnvVecEnv, SubprocParallelEnvVecEnv

__all__ = ["ACTION_TRANSFORMS", "ActionTransformVecEnv", "VEC_ENV_KINDS", "batched_available", "make_env", "make_vec_env", "resolve_scenario", "scenario_to_data"]

#: Transports accepted by :func:`make_vec_env`.
VEC_ENV_KINDS = ("dummy", "subproc", "batched")


def linear_surge(actions: np.ndarray) -> np.ndarray:
    """Velocity mode scales a surge action a₀ < 0 by ¼ (slow astern). This map gives the network a surge set-point
    with the same slope on both sides of 0: a₀ = b₀ for b₀ ≥ 0 and a₀ = max(4·b₀, −1) below, so u* = 1.2·b₀ m/s
    for b₀ ∈ [−¼, 1] (astern saturating at −0.3 m/s). Without it, Gaussian exploration noise on a₀ is 4× weaker on
    the astern side, so shifting the mean astern lowers the *effective* noise and PPO learns a steady astern
    creep that piles the vessels against a side of Q (training/RECIPE.md)."""
    out = np.array(actions, dtype=np.float32, copy=True)
    surge = out[..., 0]
    out[..., 0] = np.where(surge < 0, np.maximum(4.0 * surge, -1.0), surge)
    return out


#: Named maps network output → env action (``action_transform`` in the hyperparameters).
ACTION_TRANSFORMS = {"none": lambda actions: actions, "linear_surge": linear_surge}


class ActionTransformVecEnv(VecEnvWrapper):
    """Apply ``ACTION_TRANSFORMS[name]`` to every action before it reaches the env."""

    def __init__(self, venv: VecEnv, name: str) -> None:
        if name not in ACTION_TRANSFORMS:
            raise ValueError(f"action_transform must be one of {sorted(ACTION_TRANSFORMS)}, got {name!r}")
        super().__init__(venv)
        self.transform_name = name
        self._transform = ACTION_TRANSFORMS[name]

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self._transform(np.clip(actions, -1.0, 1.0)))

    def step_wait(self):
        return self.venv.step_wait()

    def reset(self):
        return self.venv.reset()


def batched_available() -> bool:
    """Whether the array-batched simulator's VecEnv (``flowcov_env.sb3_vec_env``) is installed."""
    return importlib.util.find_spec("flowcov_env.sb3_vec_env") is not None


def resolve_scenario(scenario: str, env_kwargs: dict[str, Any] | None = None) -> ScenarioConfig:
    """The preset ``scenario`` with ``env_kwargs`` applied (unknown keys are refused by the env)."""
    return make_scenario(scenario, **dict(env_kwargs or {}))


def make_env(scenario: str, env_kwargs: dict[str, Any] | None = None, render_mode: str | None = None):
    """One ``FlowCoverageEnv`` (a picklable module-level function, for ``functools.partial`` factories)."""
    return parallel_env(scenario=scenario, render_mode=render_mode, **dict(env_kwargs or {}))


def make_vec_env(
    scenario: str,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int = 1,
    seed: int | None = None,
    vec_env: str = "dummy",
    monitor: bool = True,
    action_transform: str | None = None,
) -> VecEnv:
    """``n_envs`` copies of the scenario as one SB3 VecEnv (one row per vessel per copy).

    Args:
        scenario: a preset name of ``flowcov_env.SCENARIOS``.
        env_kwargs: ``ScenarioConfig`` overrides (nested sections as dicts).
        n_envs: env copies (not rows: ``num_envs = n_envs × n_vessels``).
        seed: copy ``c`` is reset with ``seed + c`` at the first reset; ``None`` leaves them unseeded.
        vec_env: ``"dummy"``, ``"subproc"`` or ``"batched"`` (see the module docstring).
        monitor: wrap in ``VecMonitor`` (episode return and length per row in ``info["episode"]``).
        action_transform: a name of :data:`ACTION_TRANSFORMS` (``None`` / ``"none"``: actions pass unchanged).

    Raises:
        ValueError: unknown ``vec_env``, ``n_envs < 1``, or ``"batched"`` without ``flowcov_env.sb3_vec_env``.
    """
    if vec_env not in VEC_ENV_KINDS:
        raise ValueError(f"vec_env must be one of {VEC_ENV_KINDS}, got {vec_env!r}")
    if n_envs < 1:
        raise ValueError(f"n_envs must be ≥ 1, got {n_envs}")
    env_kwargs = dict(env_kwargs or {})
    if vec_env == "batched":
        if not batched_available():
            raise ValueError("vec_env='batched' needs flowcov_env.sb3_vec_env, which is not installed; use 'dummy' or 'subproc'")
        venv = _make_batched(scenario, env_kwargs, n_envs)
    else:
        factories = [functools.partial(make_env, scenario, env_kwargs) for _ in range(n_envs)]
        venv = ParallelEnvVecEnv(factories) if vec_env == "dummy" else SubprocParallelEnvVecEnv(factories)
    if seed is not None:
        venv.seed(seed)
    if action_transform not in (None, "none"):
        venv = ActionTransformVecEnv(venv, action_transform)
    return VecMonitor(venv) if monitor else venv


def _make_batched(scenario: str, env_kwargs: dict[str, Any], n_envs: int) -> VecEnv:
    """``flowcov_env.sb3_vec_env.FlowCoverageVecEnv``: the same rows, seeding and infos as the adaptor's."""
    module = importlib.import_module("flowcov_env.sb3_vec_env")
    return module.FlowCoverageVecEnv(n_envs, scenario=scenario, **env_kwargs)


def scenario_to_data(config: Any) -> Any:
    """``config`` (a ScenarioConfig or any nested part) as YAML-safe plain data.

    Dataclasses become mappings of their fields, tuples become lists, and a current field gets a leading
    ``kind`` key (its name in ``flowcov_env.scenarios.CURRENT_KINDS``), so
    ``make_scenario(name, **{k: v for k, v in data.items() if k != "name"})`` rebuilds the same config.
    """
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        out: dict[str, Any] = {}
        kinds = {cls: kind for kind, cls in CURRENT_KINDS.items()}
        if type(config) in kinds:
            out["kind"] = kinds[type(config)]
        for f in dataclasses.fields(config):
            out[f.name] = scenario_to_data(getattr(config, f.name))
        return out
    if isinstance(config, (tuple, list)):
        return [scenario_to_data(v) for v in config]
    if isinstance(config, dict):
        return {str(k): scenario_to_data(v) for k, v in config.items()}
    if hasattr(config, "item") and callable(config.item):  # numpy scalars
        return config.item()
    return config
