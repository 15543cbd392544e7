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
* ``waypoint``: optional waypoint actions (:class:`WaypointConfig`): the network's output is a displacement in
  Q's frame, held as a fixed waypoint for ``hold`` env decisions while a line-of-sight law steers to it
  (:class:`WaypointVecEnv` in training, :class:`training.policies.SB3Policy` at evaluation).
* ``scenario_to_data(config)`` is the resolved :class:`~flowcov_env.ScenarioConfig` as YAML-safe plain
  data (the current carries its ``kind`` so the mapping can be fed back as overrides).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import importlib
import importlib.util
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from flowcov_env import ScenarioConfig, make_scenario, parallel_env
from flowcov_env.scenarios import CURRENT_KINDS
from flowcov_env.validation import require_finite
from training.sb3_adaptor import ParallelEnvVecEnv, SubprocParallelEnvVecEnv

__all__ = ["ACTION_TRANSFORMS", "ActionTransformVecEnv", "WaypointConfig", "WaypointGeometry", "WaypointVecEnv",
           "waypoint_targets", "waypoint_guidance", "REWARD_TRANSFORMS", "RewardTransformVecEnv", "VEC_ENV_KINDS", "batched_available", "make_env", "make_vec_env", "resolve_scenario", "scenario_to_data"]

#: Transports accepted by :func:`make_vec_env`.
VEC_ENV_KINDS = ("dummy", "subproc", "batched")


def linear_surge(actions: np.ndarray, observations: np.ndarray | None = None) -> np.ndarray:
    """Velocity mode scales a surge action a₀ < 0 by ¼ (slow astern). This map gives the network a surge set-point
    with the same slope on both sides of 0: a₀ = b₀ for b₀ ≥ 0 and a₀ = max(4·b₀, −1) below, so u* = 1.2·b₀ m/s
    for b₀ ∈ [−¼, 1] (astern saturating at −0.3 m/s). Without it, Gaussian exploration noise on a₀ is 4× weaker on
    the astern side, so shifting the mean astern lowers the *effective* noise and PPO learns a steady astern
    creep that piles the vessels against a side of Q (README.md, "Training (recipe)")."""
    out = np.array(actions, dtype=np.float32, copy=True)
    surge = out[..., 0]
    out[..., 0] = np.where(surge < 0, np.maximum(4.0 * surge, -1.0), surge)
    return out


def world_velocity(actions: np.ndarray, observations: np.ndarray | None = None) -> np.ndarray:
    """The network outputs a desired velocity (v_x, v_y) in Q's frame (each in [−1, 1], ×speed_setpoint_max); a
    fixed guidance law (line-of-sight, like the paper's guidance stage) turns it into velocity-mode set-points
    from the vessel's own heading (observation[2:4], cos ψ and sin ψ): heading error e = wrap(atan2(v_y, v_x) − ψ),
    a₀ = min(|v|, 1)·max(cos e, 0) (ahead only), a₁ = clip(2e, −1, 1)·min(1, 5|v|) (no turning when |v| ≈ 0).
    An output of 0 holds the vessel still, and the map from the vessel's position to a good output no longer
    has to rotate with its heading. Needs the observations (applied by ActionTransformVecEnv and SB3Policy)."""
    out = np.array(actions, dtype=np.float32, copy=True)
    obs = np.asarray(observations, dtype=np.float64)
    vx, vy = out[..., 0].astype(np.float64), out[..., 1].astype(np.float64)
    speed = np.minimum(np.hypot(vx, vy), 1.0)
    error = np.arctan2(vy, vx) - np.arctan2(obs[..., 3], obs[..., 2])
    error = (error + np.pi) % (2.0 * np.pi) - np.pi
    out[..., 0] = speed * np.maximum(np.cos(error), 0.0)
    out[..., 1] = np.clip(2.0 * error, -1.0, 1.0) * np.minimum(1.0, 5.0 * speed)
    return out


#: Named maps (network output, raw observation) → env action (``action_transform`` in the hyperparameters).
ACTION_TRANSFORMS = {"none": lambda actions, observations=None: actions, "linear_surge": linear_surge,
                     "world_velocity": world_velocity}


class ActionTransformVecEnv(VecEnvWrapper):
    """Apply ``ACTION_TRANSFORMS[name]`` to every action before it reaches the env."""

    def __init__(self, venv: VecEnv, name: str) -> None:
        if name not in ACTION_TRANSFORMS:
            raise ValueError(f"action_transform must be one of {sorted(ACTION_TRANSFORMS)}, got {name!r}")
        super().__init__(venv)
        self.transform_name = name
        self._transform = ACTION_TRANSFORMS[name]

        self._last_obs: np.ndarray | None = None

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self._transform(np.clip(actions, -1.0, 1.0), self._last_obs))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._last_obs = np.array(obs, copy=True)  # after auto-reset: the observation the next action answers
        return obs, rewards, dones, infos

    def reset(self):
        obs = self.venv.reset()
        self._last_obs = np.array(obs, copy=True)
        return obs


@dataclasses.dataclass(frozen=True)
class WaypointConfig:
    """Waypoint actions (``waypoint`` in the hyperparameters): one policy decision sets a waypoint for ``hold`` env
    decisions.

    The network's output b ∈ [−1, 1]² is a displacement in Q's frame, so the waypoint is w = p₀ + ``reach``·b (p₀
    the vessel's position when the policy decides); b = 0 means "stay where you are". At every env decision of
    the hold, :func:`waypoint_guidance` (line of sight, like the paper's guidance stage) turns w into velocity-mode
    set-points from the vessel's current position and heading, so one policy decision has a visible effect on H
    (a sluggish vessel moves centimetres in one 1 s decision) and the exploration noise is held for ``hold`` s.

    Attributes:
        hold: env decisions per policy decision (≥ 1); the env's own decision period is unchanged.
        reach: displacement at |b| = 1 per axis, m.
        speed_gain: u* = min(speed_gain·|w − p|, speed_max)·max(cos e, 0), 1/s (e the bearing error).
        speed_max: cruise speed bound, m/s.
        yaw_gain: r* = yaw_gain·e (within the env's yaw-rate bound), 1/s.
        arrival_radius: no set-point within this distance of w, full set-points beyond twice it (linear ramp), m.
    """

    hold: int = 10
    reach: float = 10.0
    speed_gain: float = 0.1
    speed_max: float = 0.6
    yaw_gain: float = 1.0
    arrival_radius: float = 0.5

    def __post_init__(self) -> None:
        if int(self.hold) != self.hold or self.hold < 1:
            raise ValueError(f"waypoint.hold must be an integer ≥ 1, got {self.hold!r}")
        require_finite(self, ("reach", "speed_gain", "speed_max", "yaw_gain", "arrival_radius"))

    @classmethod
    def from_data(cls, data: dict[str, Any] | None) -> WaypointConfig:
        """From the hyperparameters' plain mapping (``{}`` or ``None``: the defaults); refuses unknown keys."""
        data = dict(data or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown waypoint keys {unknown}; known: {sorted(known)}")
        return cls(**data)


@dataclasses.dataclass(frozen=True)
class WaypointGeometry:
    """What :func:`waypoint_guidance` needs of the scenario: Q's centre and half-sides (m, to read the observed
    position in metres) and the velocity-mode set-point scales (m/s and rad/s at action 1)."""

    centre: tuple[float, float]
    half_extent: tuple[float, float]
    speed_setpoint_max: float
    yaw_rate_setpoint_max: float

    @classmethod
    def from_region(cls, region: Any, speed_setpoint_max: float, yaw_rate_setpoint_max: float) -> WaypointGeometry:
        """From ``region = (x0, x1, y0, y1)`` and the scenario's set-point scales."""
        x0, x1, y0, y1 = (float(v) for v in region)
        return cls(((x0 + x1) / 2, (y0 + y1) / 2), ((x1 - x0) / 2, (y1 - y0) / 2), float(speed_setpoint_max),
                   float(yaw_rate_setpoint_max))

    @classmethod
    def from_config(cls, config: Any) -> WaypointGeometry:
        """From a ``ScenarioConfig`` or its plain data (``config.yml["env_config"]``)."""
        get = config.get if isinstance(config, dict) else functools.partial(getattr, config)
        return cls.from_region(get("region"), get("speed_setpoint_max"), get("yaw_rate_setpoint_max"))

    def positions(self, observations: np.ndarray) -> np.ndarray:
        """The vessels' positions in metres from their observations (slice 0:2, Q mapped to [−1, 1]²)."""
        obs = np.asarray(observations, dtype=np.float64)
        return np.asarray(self.centre) + obs[..., 0:2] * np.asarray(self.half_extent)


def waypoint_targets(outputs: np.ndarray, observations: np.ndarray, geometry: WaypointGeometry,
                     config: WaypointConfig) -> np.ndarray:
    """Waypoints w = p + reach·clip(b, −1, 1) in metres, (..., 2), from the network's outputs b and the observations."""
    b = np.clip(np.asarray(outputs, dtype=np.float64), -1.0, 1.0)
    return geometry.positions(observations) + config.reach * b


def waypoint_guidance(targets: np.ndarray, observations: np.ndarray, geometry: WaypointGeometry,
                      config: WaypointConfig) -> np.ndarray:
    """Velocity-mode actions (a₀, a₁) steering each vessel to its waypoint, from its observed position and heading.

    With d = w − p, the bearing error e = wrap(atan2(d) − ψ) and the ramp g = clip(|d|/arrival_radius − 1, 0, 1):
    u* = g·min(speed_gain·|d|, speed_max)·max(cos e, 0) (ahead only: it turns before it runs, and u* = 0 brakes),
    r* = g·yaw_gain·e; a₀ = u*/speed_setpoint_max, a₁ = r*/yaw_rate_setpoint_max, both clipped to [−1, 1].
    At the waypoint (g = 0) both are 0: the vessel holds still.
    """
    obs = np.asarray(observations, dtype=np.float64)
    d = np.asarray(targets, dtype=np.float64) - geometry.positions(obs)
    distance = np.hypot(d[..., 0], d[..., 1])
    error = np.arctan2(d[..., 1], d[..., 0]) - np.arctan2(obs[..., 3], obs[..., 2])
    error = (error + math.pi) % (2.0 * math.pi) - math.pi
    ramp = np.clip(distance / config.arrival_radius - 1.0, 0.0, 1.0)
    surge = ramp * np.minimum(config.speed_gain * distance, config.speed_max) * np.maximum(np.cos(error), 0.0)
    yaw = ramp * config.yaw_gain * error
    out = np.empty(obs.shape[:-1] + (2,), dtype=np.float32)
    out[..., 0] = np.clip(surge / geometry.speed_setpoint_max, -1.0, 1.0)
    out[..., 1] = np.clip(yaw / geometry.yaw_rate_setpoint_max, -1.0, 1.0)
    return out


class WaypointVecEnv(VecEnvWrapper):
    """One step = one policy decision of :class:`WaypointConfig`: the actions set waypoints, then ``hold`` env
    steps run with :func:`waypoint_guidance` recomputed from each new observation.

    The reward is the mean of the env rewards over the hold (the scale of one env decision's reward), the
    observation, dones and infos are the last env step's; the hold ends early when any row's episode ends, so
    the next policy decision starts at the new episode's first decision.
    """

    def __init__(self, venv: VecEnv, config: WaypointConfig, geometry: WaypointGeometry) -> None:
        super().__init__(venv)
        self.config = config
        self.geometry = geometry
        self._last_obs: np.ndarray | None = None
        self._targets: np.ndarray | None = None

    def reset(self):
        obs = self.venv.reset()
        self._last_obs = np.array(obs, copy=True)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._targets = waypoint_targets(actions, self._last_obs, self.geometry, self.config)

    def step_wait(self):
        total = np.zeros(self.num_envs, dtype=np.float64)
        for k in range(self.config.hold):
            self.venv.step_async(waypoint_guidance(self._targets, self._last_obs, self.geometry, self.config))
            obs, rewards, dones, infos = self.venv.step_wait()
            total += rewards
            self._last_obs = np.array(obs, copy=True)
            if np.any(dones):
                break
        return obs, (total / (k + 1)).astype(np.float32), dones, infos


#: Training-only reward maps (``reward_transform`` in the hyperparameters); they never change the observation.
REWARD_TRANSFORMS = ("none", "centroid_distance")


class RewardTransformVecEnv(VecEnvWrapper):
    """Replace each row's reward by a per-vessel one built from the env's infos (training only).

    ``"centroid_distance"``: r_i = −|p_i − C_i| / √(|Q|/n), C_i the centroid of vessel i's cell under the true
    density (``info["centroid"]``, the same information the env's own reward uses). Moving every vessel to its
    cell's centroid is Lloyd's algorithm, whose fixed points are the centroidal Voronoi configurations that
    minimise H, so this is a per-vessel (credit-assigned) signal for the team objective. The policy's
    observation is unchanged: a policy trained with it uses only what the default observation carries.
    """

    def __init__(self, venv: VecEnv, name: str, scale: float) -> None:
        if name not in REWARD_TRANSFORMS:
            raise ValueError(f"reward_transform must be one of {REWARD_TRANSFORMS}, got {name!r}")
        super().__init__(venv)
        self.transform_name = name
        self.scale = float(scale)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        if self.transform_name == "centroid_distance":
            rewards = np.array(rewards, dtype=np.float32, copy=True)
            for i, info in enumerate(infos):
                d = np.asarray(info["centroid"], dtype=float) - np.asarray(info["position"], dtype=float)
                rewards[i] = -float(np.hypot(d[0], d[1])) / self.scale
        return obs, rewards, dones, infos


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
    reward_transform: str | None = None,
    waypoint: dict[str, Any] | None = None,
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
        reward_transform: a name of :data:`REWARD_TRANSFORMS` (training only; ``None`` / ``"none"``: the env's reward).
        waypoint: :class:`WaypointConfig` fields (``{}`` for the defaults; ``None``: no waypoints); the env must be
            in velocity mode and ``action_transform`` unset. One VecEnv step is then one policy decision.

    Raises:
        ValueError: unknown ``vec_env``, ``n_envs < 1``, ``"batched"`` without ``flowcov_env.sb3_vec_env``, or
            ``waypoint`` with an action transform or outside velocity mode.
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
    if reward_transform not in (None, "none"):
        if vec_env == "batched":
            raise ValueError("reward_transform needs the per-vessel infos of the 'dummy' or 'subproc' adaptor")
        config = resolve_scenario(scenario, env_kwargs)
        x0, x1, y0, y1 = config.region
        venv = RewardTransformVecEnv(venv, reward_transform, float(np.sqrt((x1 - x0) * (y1 - y0) / config.n_vessels)))
    if waypoint is not None:  # outside the reward transform: its reward is averaged over the hold
        config = resolve_scenario(scenario, env_kwargs)
        if action_transform not in (None, "none") or config.action_mode != "velocity":
            raise ValueError("waypoint actions need action_mode='velocity' and no action_transform")
        venv = WaypointVecEnv(venv, WaypointConfig.from_data(waypoint), WaypointGeometry.from_config(config))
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
