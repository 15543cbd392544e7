"""Build the SB3 vectorised env of a scenario, and turn a scenario into plain data.

One factory for every caller (training, the evaluation callback, the benchmark), so the row layout, the
seeding and the monitor wrapping are decided in one place:

* ``make_vec_env(scenario, env_kwargs, n_envs, seed)`` returns a
  :class:`~stable_baselines3.common.vec_env.VecMonitor` over
  :class:`flowcov_env.sb3_vec_env.FlowCoverageVecEnv`: ``n_envs`` copies of the scenario simulated in one
  set of arrays, one row per vessel per copy, copy-major (``row = copy * n_vessels + vessel``), copy ``c``
  reset with ``seed + c`` at the first reset. The action interface (thrust, velocity set-points or
  waypoints) is the env's own ``action_mode``: nothing is wrapped around it, so what is trained here runs
  unchanged in any other framework.
* ``scenario_to_data(config)`` is the resolved :class:`~flowcov_env.ScenarioConfig` as YAML-safe plain
  data (the current carries its ``kind`` so the mapping can be fed back as overrides).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from flowcov_env import ScenarioConfig, make_scenario
from flowcov_env.sb3_vec_env import FlowCoverageVecEnv
from flowcov_env.scenarios import CURRENT_KINDS

__all__ = ["make_vec_env", "resolve_scenario", "scenario_to_data"]


def resolve_scenario(scenario: str, env_kwargs: dict[str, Any] | None = None) -> ScenarioConfig:
    """The preset ``scenario`` with ``env_kwargs`` applied (unknown keys are refused by the env)."""
    return make_scenario(scenario, **dict(env_kwargs or {}))


def make_vec_env(
    scenario: str,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int = 1,
    seed: int | None = None,
    monitor: bool = True,
    parallel: bool = False,
) -> VecEnv:
    """``n_envs`` copies of the scenario as one SB3 VecEnv (one row per vessel per copy).

    Args:
        scenario: a preset name of ``flowcov_env.SCENARIOS``.
        env_kwargs: ``ScenarioConfig`` overrides (nested sections as dicts).
        n_envs: env copies (not rows: ``num_envs = n_envs × n_vessels``).
        seed: copy ``c`` is reset with ``seed + c`` at the first reset; ``None`` leaves them unseeded.
        monitor: wrap in ``VecMonitor`` (episode return and length per row in ``info["episode"]``).
        parallel: spread the copies over the cores in the env's kernels.

    Raises:
        ValueError: ``n_envs < 1`` or an invalid override (naming the key).
    """
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer ≥ 1, got {n_envs!r}")
    venv = FlowCoverageVecEnv(n_envs, scenario=scenario, parallel=parallel, **dict(env_kwargs or {}))
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv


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
