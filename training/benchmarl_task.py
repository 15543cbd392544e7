"""BenchMARL on flowcov_env: a ``TaskClass`` per preset, MAPPO and IPPO from BenchMARL's own configs, a CLI.

Usage (in a virtual environment with the ``benchmarl`` extra; see ``docs/benchmarl.md``)::

    python -m training.benchmarl_task --algorithm mappo --task vortex --max-iters 100 --out runs/benchmarl/mappo_vortex
    python -m training.benchmarl_task --algorithm ippo --task still_water --max-iters 5 --copies 8 \
        --experiment lr=3e-4 gamma=0.95 --task-config grid_cells=16
    FLOWCOV_BENCHMARL_RUN=runs/benchmarl/mappo_vortex python -m baselines.evaluate --scenario vortex --seeds 4 \
        --first-seed 100 --policies adaptive,drift --no-animation --policy mappo=training.benchmarl_task:load_policy

**The task.** :class:`FlowcovTask` is BenchMARL's ``Task`` enum of the presets (``FlowcovTask.STILL_WATER``,
``FlowcovTask.VORTEX``, ...), each with its config in ``training/hyperparams/benchmarl_tasks.yml`` (its
``defaults`` deep-merged under the preset's entry; the keys are :class:`TaskConfig`'s). :class:`FlowcovTaskClass`
is the ``TaskClass``: ``get_env_fun`` makes a :class:`~flowcov_env.torchrl_env.FlowCoverageTorchRLEnv` of
``num_envs`` copies (batched: BenchMARL wraps no ``SerialEnv`` around it), continuous actions only, one group
``"agents"`` (the n vessels), the env's global ``"state"`` as the ``state_spec`` (MAPPO's critic reads it; IPPO's
reads each vessel's own observation), the per-vessel ``("agents", "info")`` entries (the cell cost and mass) as the
``info_spec``, and ``max_steps`` one episode's decisions (``max_cycles`` / the waypoint's hold periods). The env's
top-level ``"info"`` (H and H/H_ref) is logged by BenchMARL as ``collection/info/...`` and left out of training;
:meth:`FlowcovTaskClass.log_info` adds H/H_ref at the episodes' last step.

**The algorithms.** :func:`build_experiment` takes ``MappoConfig.get_from_yaml()`` / ``IppoConfig.get_from_yaml()``
(BenchMARL's ``conf/algorithm/*.yaml``), ``MlpConfig.get_from_yaml()`` for actor and critic (256-256 tanh) and
``ExperimentConfig.get_from_yaml()`` (``conf/experiment/base_experiment.yaml``) as they are, with only what a CPU
run needs changed (:data:`CPU_OVERRIDES`: devices on the CPU, csv logging, no wandb, no json, no evaluation
during training, a checkpoint at the end; the copies, frames per batch and iterations from the command line) and
whatever ``--experiment key=value`` / ``--algorithm-config`` / ``--model`` set. BenchMARL counts **frames** as
env steps of the whole batch (one fleet step of one copy = one frame = n_vessels agent-steps).

**The run folder** ``--out`` holds ``run.json`` (the command line, the task, algorithm, model and experiment
configs, the frames, the wall time and the versions) and BenchMARL's experiment folder (``config.pkl``,
``checkpoints/checkpoint_<frames>.pt``, the csv scalars). :class:`BenchMARLPolicy` restores the newest checkpoint
(``Experiment.reload_from_file``) and is a :class:`baselines.policy.Policy`: each vessel's action from its own
observation row (the actor is decentralised for both algorithms; MAPPO's centralised critic is not needed to act),
the deterministic action (the TanhNormal's mode) by default. ``load_policy`` is the factory of
``--policy NAME=training.benchmarl_task:load_policy`` with ``$FLOWCOV_BENCHMARL_RUN`` set.

Needs ``benchmarl`` (the ``benchmarl`` extra: benchmarl 1.5.2 pins torchrl < 0.12, so it cannot share an
environment with the ``torchrl`` extra's torchrl 0.14; install torch==2.13.0 first).
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import math
import os
import platform
import re
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.environments import Task, TaskClass
from benchmarl.experiment import Callback, Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from benchmarl.utils import _read_yaml_config
from numpy.typing import NDArray
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from baselines.arguments import positive_int
from baselines.policy import Actions, Observations
from flowcov_env import SCENARIOS
from flowcov_env.torchrl_env import GROUP, FlowCoverageTorchRLEnv
from training.policies import interface_overrides

__all__ = [
    "TASK_FILE",
    "ALGORITHMS",
    "CPU_OVERRIDES",
    "RUN_VARIABLE",
    "TaskConfig",
    "FlowcovTaskClass",
    "FlowcovTask",
    "make_task",
    "build_experiment",
    "train",
    "latest_checkpoint",
    "BenchMARLPolicy",
    "load_policy",
    "main",
]

#: The tasks' configs: ``defaults`` and one entry per preset.
TASK_FILE = Path(__file__).parent / "hyperparams" / "benchmarl_tasks.yml"
#: ``--algorithm`` → BenchMARL's algorithm config class (its own YAML: ``benchmarl/conf/algorithm``).
ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig}
#: The environment variable :data:`load_policy` reads the run folder (or checkpoint) from.
RUN_VARIABLE = "FLOWCOV_BENCHMARL_RUN"

#: What :func:`build_experiment` changes in BenchMARL's ``base_experiment.yaml`` for a CPU run (the copies, the
#: frames per batch and the iterations come from its arguments).
CPU_OVERRIDES: dict[str, Any] = {
    "sampling_device": "cpu",
    "train_device": "cpu",
    "buffer_device": "cpu",
    "loggers": ["csv"],  # base_experiment.yaml: [csv, wandb]
    "create_json": False,
    "evaluation": False,  # the project's evaluation scores the policy (baselines.evaluate)
    "render": False,
    "checkpoint_interval": 0,
    "checkpoint_at_end": True,
    "keep_checkpoints_num": None,
    "exclude_buffer_from_checkpoint": True,  # on-policy: the last batch only, refilled every iteration
    "max_n_frames": None,  # max_n_iters instead
}

_INFORMATION = "own state, current and density measured at the vessel, neighbours' positions (the env observation)"


# ------------------------------------------------------------------------------------------------ the task
@dataclass
class TaskConfig:
    """A task's config (``training/hyperparams/benchmarl_tasks.yml``); see the comments there.

    Attributes:
        scenario: the flowcov_env preset.
        grid_cells: the training reward's grid.
        max_cycles: control periods per episode (None: the preset's).
        action_mode: ``"thrust"``, ``"velocity"`` or ``"waypoint"``.
        boundary_penalty_shape: ``"linear"`` or ``"saturating"``.
        return_state: hand the env's global state to BenchMARL (``state_spec``).
        env_kwargs: any other ``ScenarioConfig`` override.
    """

    scenario: str
    grid_cells: int | None = 32
    max_cycles: int | None = None
    action_mode: str = "waypoint"
    boundary_penalty_shape: str = "saturating"
    return_state: bool = True
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def scenario_overrides(self) -> dict[str, Any]:
        """The ``ScenarioConfig`` overrides of the env (None values left to the preset)."""
        chosen = {
            "grid_cells": self.grid_cells,
            "max_cycles": self.max_cycles,
            "action_mode": self.action_mode,
            "boundary_penalty_shape": self.boundary_penalty_shape,
        }
        return {**{k: v for k, v in chosen.items() if v is not None}, **dict(self.env_kwargs)}

    def check(self) -> None:
        """Refuse an unknown preset or an override the preset refuses (``ValueError`` naming it)."""
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; known: {sorted(SCENARIOS)}")
        try:
            SCENARIOS[self.scenario]().replace(**self.scenario_overrides())
        except (TypeError, ValueError) as error:
            raise ValueError(f"task config of {self.scenario!r}: {error}") from None

    def episode_steps(self) -> int:
        """Decisions per episode: ``max_cycles`` / the control periods one step spans."""
        config = SCENARIOS[self.scenario]().replace(**self.scenario_overrides())
        return config.max_cycles // config.hold_periods


def _make_env(
    num_envs: int,
    scenario: str,
    overrides: Mapping[str, Any],
    return_state: bool,
    seed: int | None,
    device: Any,
) -> FlowCoverageTorchRLEnv:
    env = FlowCoverageTorchRLEnv(num_envs, scenario=scenario, return_state=return_state, device=device, **overrides)
    if seed is not None:
        env.set_seed(seed)
    return env


def _base(env: EnvBase) -> FlowCoverageTorchRLEnv:
    """The :class:`FlowCoverageTorchRLEnv` under BenchMARL's transforms."""
    while not isinstance(env, FlowCoverageTorchRLEnv):
        env = env.base_env
    return env


class FlowcovTaskClass(TaskClass):
    """BenchMARL's ``TaskClass`` of a flowcov_env preset (see the module docstring); ``config`` is a
    :class:`TaskConfig` as a dict (BenchMARL keeps it as plain data).
    """

    def task_config(self) -> TaskConfig:
        return TaskConfig(**{"scenario": self.name.lower(), **self.config})

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        config = self.task_config()
        if not continuous_actions:
            raise ValueError("flowcov_env's actions are continuous only")
        return functools.partial(
            _make_env, num_envs, config.scenario, config.scenario_overrides(), config.return_state, seed, device
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        config = _base(env).flowcov.env.config
        return config.max_cycles // config.hold_periods

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return copy.deepcopy(_base(env).group_map)

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite(
            {GROUP: Composite({"observation": spec[GROUP, "observation"].clone()}, shape=spec[GROUP].shape)}
        )

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched
        return Composite({GROUP: Composite({"info": spec[GROUP, "info"].clone()}, shape=spec[GROUP].shape)})

    def state_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched
        return Composite({"state": spec["state"].clone()}) if "state" in spec.keys() else None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched.clone()

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "flowcov"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """H/H_ref and H at the last step of the episodes that ended in ``batch`` (none: nothing)."""
        done = batch.get(("next", "done")).squeeze(-1)
        if not bool(done.any()):
            return {}
        info = batch.get(("next", "info"))
        return {
            f"collection/flowcov/final_{key}": float(info.get(key).squeeze(-1)[done].float().mean())
            for key in ("normalized_cost", "coverage_cost")
        }


def _deep_merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        out[key] = (
            _deep_merge(out[key], value) if isinstance(value, Mapping) and isinstance(out.get(key), Mapping) else value
        )
    return out


class FlowcovTask(Task):
    """BenchMARL's ``Task`` enum of the flowcov_env presets; ``get_from_yaml()`` reads :data:`TASK_FILE`."""

    DEFAULT = None
    STILL_WATER = None
    ZUO2016 = None
    GAUSS_MARKOV = None
    STRONG_CURRENT = None
    DOUBLE_GYRE = None
    VORTEX = None
    COASTAL = None

    @staticmethod
    def associated_class() -> type[FlowcovTaskClass]:
        return FlowcovTaskClass

    def get_from_yaml(self, path: str | None = None) -> FlowcovTaskClass:
        """The task with its config: ``TASK_FILE``'s ``defaults`` and entry (``path``: a one-task YAML instead,
        BenchMARL's layout), type-checked by :class:`TaskConfig` and by the preset itself.
        """
        if path is None:
            entries = yaml.safe_load(TASK_FILE.read_text(encoding="utf-8"))
            config = _deep_merge(entries.get("defaults") or {}, entries.get(self.name.lower()) or {})
        else:
            config = _read_yaml_config(path)
        return make_task(self.name.lower(), config)


def make_task(name: str, config: Mapping[str, Any] | None = None) -> FlowcovTaskClass:
    """The task of preset ``name`` with ``config`` (:class:`TaskConfig` fields; None: :data:`TASK_FILE`'s).

    Raises:
        ValueError: an unknown task, a key :class:`TaskConfig` has not, or an override the preset refuses.
    """
    members = {task.name.lower(): task for task in FlowcovTask}
    if name not in members:
        raise ValueError(f"unknown task {name!r}; known: {sorted(members)}")
    if config is None:
        return members[name].get_from_yaml()
    known = {f.name for f in fields(TaskConfig)}
    unknown = sorted(set(config) - known)
    if unknown:
        raise ValueError(f"task {name!r}: unknown config keys {unknown}; known: {sorted(known)}")
    checked = TaskConfig(**{"scenario": name, **config})
    checked.check()
    return members[name].get_task(config=asdict(checked))


# ----------------------------------------------------------------------------------------- the experiment
class _Progress(Callback):
    """One line per ``every`` iterations: frames, seconds, mean return, final H/H_ref of the ended episodes."""

    def __init__(self, every: int = 1) -> None:
        super().__init__()
        self.every = max(1, int(every))
        self._started = time.perf_counter()
        self._last = self._started

    def __getstate__(self) -> dict[str, Any]:
        # BenchMARL pickles the callbacks into config.pkl: without the experiment they refer to.
        return {"every": self.every}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["every"])

    def on_setup(self) -> None:
        self._started = self._last = time.perf_counter()

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        self._log = FlowcovTaskClass.log_info(batch)

    def on_train_end(self, training_td: TensorDictBase, group: str) -> None:
        experiment = self.experiment
        iteration = experiment.n_iters_performed + 1
        if iteration % self.every and iteration != experiment.config.get_max_n_iters(experiment.on_policy):
            return
        now = time.perf_counter()
        final = getattr(self, "_log", {}).get("collection/flowcov/final_normalized_cost", math.nan)
        tqdm.write(
            f"iter {iteration:4d} | frames {experiment.total_frames:8d} | {now - self._last:6.1f} s "
            f"({now - self._started:7.1f} s in all) | mean return {experiment.mean_return:9.3f} | "
            f"final H/H_ref {final:.4f}",
        )
        self._last = now


def _apply(config: Any, overrides: Mapping[str, Any], what: str) -> Any:
    for key, value in overrides.items():
        if not hasattr(config, key):
            raise ValueError(f"{what}: {type(config).__name__} has no field {key!r}")
        setattr(config, key, value)
    return config


def build_experiment(
    algorithm: str,
    task: FlowcovTaskClass,
    out: str | Path,
    max_iters: int,
    copies: int = 32,
    frames_per_batch: int | None = None,
    seed: int = 0,
    experiment: Mapping[str, Any] | None = None,
    algorithm_config: Mapping[str, Any] | None = None,
    model: Mapping[str, Any] | None = None,
    progress_every: int = 1,
) -> Experiment:
    """A BenchMARL ``Experiment`` from its own YAML configs with :data:`CPU_OVERRIDES` (see the module docstring).

    Args:
        algorithm: ``"mappo"`` or ``"ippo"``.
        task: a :class:`FlowcovTaskClass` (``make_task`` or ``FlowcovTask.X.get_from_yaml()``).
        out: the folder BenchMARL's experiment folder is made in (``save_folder``).
        max_iters: training iterations (``max_n_iters``).
        copies: env copies (``on_policy_n_envs_per_worker``).
        frames_per_batch: frames per iteration (``on_policy_collected_frames_per_batch``; default: two episodes of
            every copy).
        seed: the experiment's seed.
        experiment, algorithm_config, model: field overrides of ``ExperimentConfig``, the algorithm's config and
            the ``MlpConfig`` of actor and critic (e.g. ``{"num_cells": [64, 64]}``).
        progress_every: print a progress line every so many iterations (0: none).
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; known: {sorted(ALGORITHMS)}")
    if frames_per_batch is None:
        frames_per_batch = 2 * copies * task.task_config().episode_steps()
    config = ExperimentConfig.get_from_yaml()
    _apply(config, CPU_OVERRIDES, "CPU_OVERRIDES")
    _apply(
        config,
        {
            "save_folder": str(Path(out).resolve()),
            "max_n_iters": int(max_iters),
            "on_policy_n_envs_per_worker": int(copies),
            "on_policy_collected_frames_per_batch": int(frames_per_batch),
        },
        "build_experiment",
    )
    _apply(config, dict(experiment or {}), "--experiment")
    algorithm_cfg = _apply(ALGORITHMS[algorithm].get_from_yaml(), dict(algorithm_config or {}), "--algorithm-config")
    model_cfg = _apply(MlpConfig.get_from_yaml(), dict(model or {}), "--model")
    Path(out).mkdir(parents=True, exist_ok=True)
    return Experiment(
        task=task,
        algorithm_config=algorithm_cfg,
        model_config=model_cfg,
        critic_model_config=copy.deepcopy(model_cfg),
        seed=int(seed),
        config=config,
        callbacks=[_Progress(progress_every)] if progress_every else [],
    )


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("benchmarl", "torchrl", "tensordict", "torch", "torchvision", "flowcov_env"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _plain(value: Any) -> Any:
    """A config value as JSON-able data (classes by their dotted name)."""
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def train(
    algorithm: str,
    task: str | FlowcovTaskClass,
    out: str | Path,
    max_iters: int,
    copies: int = 32,
    frames_per_batch: int | None = None,
    seed: int = 0,
    experiment: Mapping[str, Any] | None = None,
    algorithm_config: Mapping[str, Any] | None = None,
    model: Mapping[str, Any] | None = None,
    task_config: Mapping[str, Any] | None = None,
    progress_every: int = 1,
    command: Sequence[str] | None = None,
) -> Path:
    """Train ``algorithm`` on ``task`` (a preset name: its :data:`TASK_FILE` config with ``task_config`` on top)
    for ``max_iters`` iterations into the run folder ``out``; returns the checkpoint written at the end.

    ``out`` gets ``run.json`` and BenchMARL's experiment folder; the other arguments are :func:`build_experiment`'s.
    """
    if isinstance(task, str):
        task = make_task(task, {**make_task(task).config, **task_config}) if task_config else make_task(task)
    out = Path(out)
    if (out / "run.json").exists():
        raise FileExistsError(f"{out} holds a run already (run.json): give another --out")
    started = time.perf_counter()
    exp = build_experiment(
        algorithm,
        task,
        out,
        max_iters,
        copies,
        frames_per_batch,
        seed,
        experiment,
        algorithm_config,
        model,
        progress_every,
    )
    exp.run()
    seconds = time.perf_counter() - started
    checkpoint = latest_checkpoint(exp.folder_name)
    n_agents = sum(len(agents) for agents in exp.group_map.values())
    record = {
        "command": list(command) if command is not None else None,
        "algorithm": algorithm,
        "task": task.name.lower(),
        "task_config": task.config,
        "seed": int(seed),
        "iterations": exp.n_iters_performed,
        "frames": exp.total_frames,
        "agent_steps": exp.total_frames * n_agents,
        "wall_time_s": round(seconds, 1),
        "torch_threads": torch.get_num_threads(),
        "experiment_folder": exp.folder_name.name,
        "checkpoint": str(checkpoint.relative_to(out.resolve())),
        "experiment_config": _plain(exp.config.__dict__),
        "algorithm_config": _plain(exp.algorithm_config.__dict__),
        "model_config": _plain(exp.model_config.__dict__),
        "final_mean_return": float(exp.mean_return),
        "versions": _versions(),
    }
    (out / "run.json").write_text(json.dumps(record, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return checkpoint


def latest_checkpoint(path: str | Path) -> Path:
    """The newest ``checkpoint_<frames>.pt`` under ``path`` (a run folder, an experiment folder or a checkpoint).

    Raises:
        FileNotFoundError: none there.
    """
    path = Path(path).resolve()
    if path.is_file():
        return path
    found = sorted(path.rglob("checkpoints/checkpoint_*.pt"), key=lambda p: (p.stat().st_mtime, p.name))
    if not found:
        raise FileNotFoundError(f"no BenchMARL checkpoint (checkpoints/checkpoint_*.pt) under {path}")
    return found[-1]


# ---------------------------------------------------------------------------------------- the policy
class BenchMARLPolicy:
    """The actor of a BenchMARL checkpoint as a :class:`baselines.policy.Policy` (see the module docstring).

    Args:
        actor: the group's policy module (reads ``("agents", "observation")``, writes ``("agents", "action")``).
        agents: the group's agents, in the order of the actor's agent dimension.
        task_config: the training task's config (its interface keys become :attr:`env_overrides`).
        name: the row label in tables.
        deterministic: the distribution's mode (default) instead of a sample seeded by ``reset(seed)``.
    """

    def __init__(
        self,
        actor: Any,
        agents: Sequence[str],
        task_config: Mapping[str, Any],
        name: str = "benchmarl",
        deterministic: bool = True,
    ) -> None:
        self.actor = actor
        self.agents = list(agents)
        self.task_config = dict(task_config)
        self.name = name
        self.deterministic = deterministic
        self.information = _INFORMATION
        if self.task_config.get("action_mode") == "waypoint":
            self.information += "; waypoint actions (the env's line-of-sight guidance)"
        self.checkpoint: Path | None = None
        self._generator = torch.Generator().manual_seed(0)

    @classmethod
    def load(cls, path: str | Path, name: str | None = None, deterministic: bool = True) -> BenchMARLPolicy:
        """The policy of a run folder (its newest checkpoint) or of one checkpoint written by :func:`train`.

        The experiment is rebuilt by ``Experiment.reload_from_file`` with one env copy, no logger, and a
        temporary ``save_folder`` (the run's own folder is left as it was).
        """
        checkpoint = latest_checkpoint(path)
        with tempfile.TemporaryDirectory(prefix="flowcov-benchmarl-") as scratch:
            patch = {
                "save_folder": scratch,
                "loggers": [],
                "create_json": False,
                "evaluation": False,
                "evaluation_episodes": 1,
                "on_policy_n_envs_per_worker": 1,
                "on_policy_collected_frames_per_batch": 1,
                "on_policy_minibatch_size": 1,
            }
            experiment = Experiment.reload_from_file(str(checkpoint), experiment_patch=patch)
            try:
                groups = experiment.group_map
                if list(groups) != [GROUP]:
                    raise ValueError(f"{checkpoint}: expected the one group {GROUP!r}, got {list(groups)}")
                actor = experiment.group_policies[GROUP]
                task_config = experiment.task.config
            finally:
                experiment.close()
        policy = cls(
            actor, groups[GROUP], task_config, name or f"benchmarl {checkpoint.parent.parent.name}", deterministic
        )
        policy.checkpoint = checkpoint
        return policy

    @property
    def env_overrides(self) -> dict[str, Any]:
        """The training env's values of the interface keys (``training.policies.INTERFACE_KEYS``)."""
        config = TaskConfig(**self.task_config)
        return interface_overrides({**config.scenario_overrides()})

    def reset(self, seed: int | None = None) -> None:
        """Seeds the sampling (when not deterministic); the network keeps no state between steps."""
        if seed is not None:
            self._generator.manual_seed(int(seed))

    def actions(self, batch: NDArray[np.float32]) -> NDArray[np.float32]:
        """(n, obs_dim) observation rows in :attr:`agents` order → (n, 2) actions in [-1, 1]."""
        observation = torch.as_tensor(np.asarray(batch, dtype=np.float32))
        n = observation.shape[0]
        td = TensorDict({GROUP: TensorDict({"observation": observation}, batch_size=[n])}, batch_size=[])
        mode = ExplorationType.DETERMINISTIC if self.deterministic else ExplorationType.RANDOM
        with torch.no_grad(), set_exploration_type(mode):
            if self.deterministic:
                out = self.actor(td)
            else:
                with torch.random.fork_rng():
                    torch.manual_seed(int(torch.randint(2**31 - 1, (), generator=self._generator)))
                    out = self.actor(td)
        return np.clip(out.get((GROUP, "action")).numpy().astype(np.float32), -1.0, 1.0)

    def act(self, observations: Observations) -> Actions:
        """Every vessel's action from its own observation, in one batched forward pass."""
        if not observations:
            return {}
        missing = [a for a in self.agents if a not in observations]
        if missing:
            raise ValueError(f"{self.name}: the actor needs every vessel's observation; missing {missing}")
        actions = self.actions(np.stack([observations[a] for a in self.agents]))
        return {agent: actions[i] for i, agent in enumerate(self.agents) if agent in observations}


class _RunLoader:
    """``load_policy``: the policy factory of ``--policy NAME=training.benchmarl_task:load_policy``.

    Reads the run folder (or checkpoint) from ``$FLOWCOV_BENCHMARL_RUN``, loads it once, and returns the same
    :class:`BenchMARLPolicy` for every episode's env; ``env_overrides`` is the run's interface.
    """

    is_policy_factory = True

    def __init__(self) -> None:
        self._policies: dict[str, BenchMARLPolicy] = {}

    def policy(self, path: str | Path | None = None) -> BenchMARLPolicy:
        """The (cached) policy of ``path``, by default ``$FLOWCOV_BENCHMARL_RUN``."""
        if path is None:
            path = os.environ.get(RUN_VARIABLE)
            if not path:
                raise RuntimeError(f"set {RUN_VARIABLE} to a BenchMARL run folder or checkpoint")
        key = str(Path(path).resolve())
        if key not in self._policies:
            self._policies[key] = BenchMARLPolicy.load(path, name="benchmarl")
        return self._policies[key]

    @property
    def env_overrides(self) -> dict[str, Any]:
        return self.policy().env_overrides

    def __call__(self, env: Any = None) -> BenchMARLPolicy:
        return self.policy()


#: ``--policy NAME=training.benchmarl_task:load_policy`` with ``FLOWCOV_BENCHMARL_RUN`` set.
load_policy = _RunLoader()


# ---------------------------------------------------------------------------------------------- the CLI
_EXPONENT_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+")


def _assignment(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected key=value, got {text!r}")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError as error:
        raise argparse.ArgumentTypeError(f"{text!r}: the value is not YAML ({error})") from None
    if isinstance(parsed, str) and _EXPONENT_FLOAT.fullmatch(parsed):  # YAML 1.1 reads 3e-4 (no dot) as a string
        parsed = float(parsed)
    return key, parsed


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m training.benchmarl_task", description=__doc__.split("\n")[0])
    parser.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="mappo", help="default mappo")
    parser.add_argument(
        "--task", choices=[t.name.lower() for t in FlowcovTask], default="still_water", help="a preset (still_water)"
    )
    parser.add_argument("--max-iters", type=positive_int, default=10, help="training iterations (default 10)")
    parser.add_argument(
        "--out", type=Path, default=None, help="run folder (default runs/benchmarl/<algo>_<task>_<seed>)"
    )
    parser.add_argument("--copies", type=positive_int, default=32, help="env copies (default 32)")
    parser.add_argument(
        "--frames-per-batch", type=positive_int, default=None, help="frames per iteration (default: 2 episodes a copy)"
    )
    parser.add_argument("--seed", type=int, default=0, help="the experiment's seed (default 0)")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--progress-every", type=int, default=1, help="iterations between progress lines (0: none)")
    for option, what in (
        ("--task-config", "TaskConfig fields, e.g. grid_cells=16 'env_kwargs={n_vessels: 4}'"),
        ("--experiment", "ExperimentConfig fields, e.g. lr=3e-4 gamma=0.95"),
        ("--algorithm-config", "the algorithm config's fields, e.g. entropy_coef=0.01"),
        ("--model", "MlpConfig fields of actor and critic, e.g. 'num_cells=[64, 64]'"),
    ):
        parser.add_argument(option, nargs="*", type=_assignment, default=[], metavar="KEY=VALUE", help=what)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The CLI; bad arguments exit with status 2 and a message naming the option."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    out = args.out or Path("runs") / "benchmarl" / f"{args.algorithm}_{args.task}_{args.seed}"
    if (out / "run.json").exists():
        parser.error(f"--out: {out} holds a run already (run.json)")
    try:
        task = make_task(args.task)
        if args.task_config:
            task = make_task(args.task, {**task.config, **dict(args.task_config)})
    except (TypeError, ValueError) as error:
        parser.error(f"--task-config: {error}")
    try:
        checkpoint = train(
            args.algorithm,
            task,
            out,
            args.max_iters,
            copies=args.copies,
            frames_per_batch=args.frames_per_batch,
            seed=args.seed,
            experiment=dict(args.experiment),
            algorithm_config=dict(args.algorithm_config),
            model=dict(args.model),
            progress_every=args.progress_every,
            command=[sys.executable, "-m", "training.benchmarl_task", *(argv if argv is not None else sys.argv[1:])],
        )
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    record = json.loads((out / "run.json").read_text(encoding="utf-8"))
    print(
        f"{record['algorithm']} on {record['task']}: {record['iterations']} iterations, {record['frames']} frames "
        f"({record['agent_steps']} agent-steps) in {record['wall_time_s']:.0f} s; checkpoint {checkpoint}"
    )
    print(
        f"score it: {RUN_VARIABLE}={out} python -m baselines.evaluate --scenario {record['task_config']['scenario']} "
        f"--policy {record['algorithm']}=training.benchmarl_task:load_policy --no-animation"
    )
    return 0


if __name__ == "__main__":
    # Run the module's own copy, not __main__'s: BenchMARL pickles the task and the callbacks into config.pkl,
    # and classes of __main__ would not unpickle in the process that loads the policy.
    from training.benchmarl_task import main as _main

    sys.exit(_main())
