"""Train one policy shared by all vessels with Stable-Baselines3 (rl-baselines3-zoo style), resumable.

Usage::

    python -m training.train --algo ppo --scenario still_water --seed 0
    python -m training.train --algo ppo --scenario default --seed 1 --timesteps 4000000 --n-envs 16
    python -m training.train --algo ppo --scenario default --env-kwargs max_cycles=200 "vessel={thrust_max: 2.0}"
    python -m training.train --algo ppo --scenario default --hyperparams n_epochs=5 "policy_kwargs={net_arch: [32, 32]}"
    python -m training.train --resume logs/ppo/default_1 --timesteps 6000000

Hyperparameters come from ``training/hyperparams/<algo>.yml`` keyed by scenario (``defaults`` deep-merged
under each entry; see the comments there; a scenario without an entry is refused, naming the file and the
entries it has), then ``--hyperparams key=value`` overrides (each value parsed by ``yaml.safe_load``).
Nothing is ever ``eval``-ed: ``policy_kwargs`` are plain mappings whose ``activation_fn`` /
``optimizer_class`` are names resolved from a whitelist. Every key and its type are checked against the
algorithm's signature before anything is built or written.

Timesteps are **agent-steps** (one vessel, one env step), SB3's ``num_timesteps`` on the row-per-vessel
VecEnv (:mod:`flowcov_env.sb3_vec_env`); in the recipes' waypoint mode one env step spans the waypoint hold.

Each run gets a folder ``<log-folder>/<algo>/<scenario>_<n>/`` (n = 1, 2, ...; made only once the run has
been built, and removed again if it fails before its first checkpoint) holding:

* ``args.yml`` (the command line), ``config.yml`` (resolved hyperparameters, env overrides and the resolved
  ``ScenarioConfig`` as plain data, seed, versions, wall time per session);
* ``model.zip`` (the final model) and ``vecnormalize.pkl`` (if the hyperparameters normalise);
* ``best_model.zip`` and ``evaluations.npz``: every ``eval_freq`` agent-steps, at the start of a rollout,
  the deterministic policy on a separate env seeded ``seed + 10_000`` and re-seeded before every
  evaluation, so every point of the learning curve is scored on the same episodes; it pays the team
  reward −H/H_ref (and the boundary penalty) whatever reward the training env pays;
* ``checkpoints/rl_model_<steps>_steps/`` every ``save_freq`` agent-steps (at the start of a rollout, so
  every step counted has been trained on) and at the end: the model, the VecNormalize statistics, SAC's
  replay buffer, and ``state.pkl`` with everything else the run's future depends on (the simulation's
  arrays and generators, the last observations, the monitor's and the normaliser's running sums, the
  torch/numpy/python generators, the evaluation history and best score, the logger's pending values);
* ``tb/`` TensorBoard (episode statistics from VecMonitor);
* ``train.log``: the sessions' progress (appended), a line every ``--log-interval`` seconds (agent-steps
  done of the total, agent-steps/s over the session, the mean episode return of the last 100 row-episodes,
  the last evaluation, the time left at that rate), one per evaluation and checkpoint, the start and end of
  each session. Off a terminal (or with ``--no-progress-bar``) the same lines go to stdout, flushed line by
  line; on a terminal stdout shows the progress bar instead.

Every file is written to a temporary name and renamed, so a kill leaves the old version or the new one.
``--resume`` continues from the newest checkpoint that loads (falling back to older ones): the same
episodes, the same random draws, the evaluation history appended and TensorBoard truncated at the
checkpoint, so a killed run resumed is the run it would have been (tested bit for bit). It takes only
``--timesteps`` (a new total, to extend a run: a schedule such as ``lin_3e-4`` then stretches over the new
total from where it stands), ``--threads`` and the display flags; anything else is refused.

SIGINT (Ctrl-C) and SIGTERM stop a run at the next rollout start (after the update of the rollout under way,
so every counted step has been trained on) with a checkpoint there like the periodic ones, then exit with
130 or 143; ``--resume`` continues from it as from any other. A second signal stops at once (the last
checkpoint written stays the newest). A stop before the first step of a new run leaves no folder.
"""

from __future__ import annotations

import argparse
import collections.abc
import copy
import inspect
import logging
import math
import os
import pickle
import random
import re
import shutil
import signal
import sys
import threading
import time
import types
import typing
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor, VecNormalize, sync_envs_normalization

from baselines.arguments import key_value, nonnegative_int, parse_key_values, positive_int
from training.envs import make_vec_env, resolve_scenario, scenario_to_data

__all__ = [
    "ALGOS",
    "ACTIVATIONS",
    "HYPERPARAMS_DIR",
    "TRAIN_KEYS",
    "load_hyperparams",
    "validate_hyperparams",
    "resolve_policy_kwargs",
    "key_value",
    "next_run_dir",
    "checkpoints",
    "ProgressLog",
    "TrainingStopped",
    "train",
    "main",
]

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}

#: ``policy_kwargs.activation_fn`` names.
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "tanh": torch.nn.Tanh,
    "relu": torch.nn.ReLU,
    "elu": torch.nn.ELU,
    "leaky_relu": torch.nn.LeakyReLU,
    "gelu": torch.nn.GELU,
    "silu": torch.nn.SiLU,
}

#: ``policy_kwargs.optimizer_class`` names.
OPTIMIZERS: dict[str, type[torch.optim.Optimizer]] = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"

#: Hyperparameter keys read by the train script (with their types); the rest go to the algorithm's constructor.
TRAIN_KEYS: dict[str, tuple[type, ...]] = {
    "policy": (str,),
    "n_envs": (int,),
    "n_timesteps": (int,),
    "env_kwargs": (dict,),
    "normalize": (bool, dict),
    "eval_freq": (int,),
    "n_eval_envs": (int,),
    "save_freq": (int,),
}

#: Constructor arguments set by the train script itself, never by the hyperparameters.
RESERVED_KEYS = ("self", "policy", "env", "seed", "device", "tensorboard_log", "verbose", "_init_setup_model")

#: Constructor arguments that also take a schedule (``"lin_<number>"``).
SCHEDULABLE = ("learning_rate", "clip_range", "clip_range_vf")

#: Eval env seed = training seed + this (never the training episodes).
EVAL_SEED_OFFSET = 10_000

CHECKPOINT_PREFIX = "rl_model"

#: The run's progress log (``train.log`` in the run folder; stdout when no progress bar shows).
LOG = logging.getLogger("training.train")


# ---------------------------------------------------------------------------------------- configuration
def _deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_hyperparams(
    algo: str, scenario: str, path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Hyperparameters of ``algo`` for ``scenario``: ``defaults`` ⊕ ``<scenario>`` ⊕ ``overrides`` (deep merge).

    Every scenario trained needs its own entry (``<scenario>: {}`` takes the defaults as they are), as in
    rl-baselines3-zoo: a preset the file does not name is refused rather than trained on defaults nobody chose
    for it. ``--hyperparams-file`` points at another file with an entry for it.

    Raises:
        ValueError: the file has no entry for ``scenario`` (naming the file and the scenarios it has), an entry
            or ``defaults`` that is not a mapping, or is not a mapping itself.
    """
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    with open(path, encoding="utf-8") as stream:
        table = yaml.safe_load(stream) or {}
    if not isinstance(table, dict):
        raise ValueError(f"{path}: expected a mapping keyed by scenario, got {type(table).__name__}")
    if scenario == "defaults" or scenario not in table:
        entries = sorted(str(key) for key in table if key != "defaults")
        raise ValueError(
            f"{path}: no {algo} hyperparameters for scenario {scenario!r}; the file has entries for {entries}. "
            f"Add '{scenario}: {{}}' to it to train with its defaults, or give --hyperparams-file"
        )
    for key in ("defaults", scenario):
        if not isinstance(table.get(key) or {}, dict):
            raise ValueError(f"{path}: the entry {key!r} must be a mapping, got {table[key]!r}")
    merged = _deep_merge(table.get("defaults") or {}, table.get(scenario) or {})
    return _deep_merge(merged, overrides or {})


def resolve_policy_kwargs(policy_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    """Plain ``policy_kwargs`` → constructor arguments (names to classes, from the whitelists only)."""
    out = dict(policy_kwargs or {})
    for key, table in (("activation_fn", ACTIVATIONS), ("optimizer_class", OPTIMIZERS)):
        if key in out:
            name = out[key]
            if not isinstance(name, str) or name.lower() not in table:
                raise ValueError(f"policy_kwargs.{key} must be one of {sorted(table)}, got {name!r}")
            out[key] = table[name.lower()]
    if isinstance(out.get("net_arch"), dict):
        out["net_arch"] = {k: list(v) for k, v in out["net_arch"].items()}
    return out


def _schedule(value: Any) -> Any:
    """A float, or ``"lin_<float>"`` for a linear decay from that value to 0 over training."""
    if isinstance(value, str):
        match = re.fullmatch(r"lin_([0-9.eE+-]+)", value)
        if not match:
            raise ValueError(f"a schedule must be a number or 'lin_<number>', got {value!r}")
        start = float(match.group(1))
        if not math.isfinite(start):
            raise ValueError(f"a schedule must start at a finite number, got {value!r}")
        return lambda progress_remaining: progress_remaining * start
    return value


def algo_kwargs(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The constructor arguments in ``hyperparams`` (everything but :data:`TRAIN_KEYS`), resolved."""
    kwargs = {k: v for k, v in hyperparams.items() if k not in TRAIN_KEYS}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = resolve_policy_kwargs(kwargs["policy_kwargs"])
    for key in SCHEDULABLE:
        if key in kwargs:
            kwargs[key] = _schedule(kwargs[key])
    if isinstance(kwargs.get("train_freq"), list):  # YAML has no tuples: SAC's (frequency, unit)
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs


def _nonfinite(value: Any, path: str) -> list[str]:
    """The places in a plain-data value holding NaN or ±inf (``path`` names the value)."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [f"{path} = {value}"]
    if isinstance(value, dict):
        return [found for key, item in value.items() for found in _nonfinite(item, f"{path}.{key}")]
    if isinstance(value, (list, tuple)):
        return [found for index, item in enumerate(value) for found in _nonfinite(item, f"{path}[{index}]")]
    return []


def _fits(value: Any, annotation: Any, schedulable: bool) -> bool | None:
    """Whether a plain-data (YAML) value can be an argument annotated ``annotation``; None if the annotation
    cannot tell (unannotated or a forward reference).
    """
    if annotation is inspect.Parameter.empty or isinstance(annotation, (str, typing.ForwardRef)):
        return None
    if annotation is Any:
        return True
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Union or origin is types.UnionType:
        verdicts = [_fits(value, arg, schedulable) for arg in args]
        return True if any(verdicts) else None if None in verdicts else False
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if annotation is str:
        return isinstance(value, str)
    if annotation is dict or origin is dict:
        return isinstance(value, dict)
    if origin is tuple:
        return (
            isinstance(value, (list, tuple))
            and len(value) == len(args)
            and all(_fits(item, arg, False) is not False for item, arg in zip(value, args, strict=True))
        )
    if origin is collections.abc.Callable:
        return schedulable and isinstance(value, str)  # "lin_<number>", resolved by _schedule
    return False  # a class, an ActionNoise, a torch device: not plain data


def validate_hyperparams(algo: str, hyperparams: dict[str, Any]) -> dict[str, Any]:
    """Check every hyperparameter's name and type against the train script's keys and the algorithm's
    constructor, before anything is built; returns the constructor arguments (:func:`algo_kwargs`).

    A value must fit the constructor argument's annotation (``float | None`` takes a number or null, an ``int``
    no 2.5, a schedule ``"lin_<number>"``; classes are not plain data), or its default's type where there is no
    usable annotation; every number anywhere in the values (``policy_kwargs``, ``normalize`` ...) must be finite.

    Raises:
        ValueError: an unknown algorithm or key (with the known ones), a value of the wrong type or a non-finite
            number (naming the key).
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
    parameters = inspect.signature(ALGOS[algo].__init__).parameters
    allowed = sorted(set(parameters) - set(RESERVED_KEYS))
    for key, value in hyperparams.items():
        if key in TRAIN_KEYS:
            kinds = TRAIN_KEYS[key]
            if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
                raise ValueError(
                    f"hyperparameter {key!r} must be {' or '.join(t.__name__ for t in kinds)}, got {value!r}"
                )
            if kinds == (int,) and value < 1:
                raise ValueError(f"hyperparameter {key!r} must be ≥ 1, got {value!r}")
            continue
        if key not in parameters or key in RESERVED_KEYS:
            raise ValueError(f"unknown hyperparameter {key!r} for {algo}; known: {sorted(TRAIN_KEYS)} and {allowed}")
        parameter = parameters[key]
        fits = _fits(value, parameter.annotation, key in SCHEDULABLE)
        if fits is None:  # no usable annotation: like the default
            default = parameter.default
            if isinstance(default, bool):
                fits = isinstance(value, bool)
            elif isinstance(default, int):
                fits = isinstance(value, int) and not isinstance(value, bool)
            elif isinstance(default, float):
                fits = isinstance(value, (int, float)) and not isinstance(value, bool)
            else:
                fits = True  # None or a class default: the constructor checks it
        if not fits:
            annotation = inspect.formatannotation(parameter.annotation)
            raise ValueError(
                f"hyperparameter {key!r} of {algo} must be {annotation} (default {parameter.default!r}), got {value!r}"
            )
        if key in SCHEDULABLE and isinstance(value, str):
            try:
                _schedule(value)
            except ValueError as error:
                raise ValueError(f"hyperparameter {key!r} of {algo}: {error}") from None
    bad = [found for key, value in hyperparams.items() for found in _nonfinite(value, key)]
    if bad:
        raise ValueError(f"hyperparameters must be finite numbers: {', '.join(bad)}")
    return algo_kwargs(hyperparams)


def next_run_dir(log_folder: str | Path, algo: str, scenario: str) -> Path:
    """``<log_folder>/<algo>/<scenario>_<n>`` with n one more than the largest existing (created)."""
    parent = Path(log_folder) / algo
    parent.mkdir(parents=True, exist_ok=True)
    taken = [int(m.group(1)) for p in parent.iterdir() if (m := re.fullmatch(rf"{re.escape(scenario)}_(\d+)", p.name))]
    run_dir = parent / f"{scenario}_{max(taken, default=0) + 1}"
    run_dir.mkdir()
    return run_dir


def checkpoints(run_dir: str | Path) -> list[Path]:
    """The run's checkpoint folders, newest first (``checkpoints/rl_model_<steps>_steps/``)."""
    folder = Path(run_dir) / "checkpoints"
    found = (
        sorted(
            (
                (int(m.group(1)), p)
                for p in folder.iterdir()
                if p.is_dir() and (m := re.fullmatch(rf"{CHECKPOINT_PREFIX}_(\d+)_steps", p.name))
            ),
            reverse=True,
        )
        if folder.is_dir()
        else []
    )
    return [p for _, p in found]


def _versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3

    import flowcov_env

    return {
        "python": sys.version.split()[0],
        "flowcov_env": flowcov_env.__version__,
        "torch": str(torch.__version__),
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
        "pettingzoo": pettingzoo.__version__,
        "numpy": np.__version__,
    }


# ---------------------------------------------------------------------------------------- atomic files
def _replace_into(path: Path, write: Callable[[Path], None]) -> None:
    """``write(temporary)`` then rename onto ``path``: a kill leaves the old file or the new one."""
    path = Path(path)
    temporary = path.with_name(f".{path.stem}.partial{path.suffix}")
    write(temporary)
    os.replace(temporary, path)


def _dump(path: Path, data: Any) -> None:
    def write(temporary: Path) -> None:
        with open(temporary, "w", encoding="utf-8") as stream:
            yaml.safe_dump(data, stream, sort_keys=False, allow_unicode=True)

    _replace_into(path, write)


def _save_model(model: BaseAlgorithm, path: Path) -> None:
    _replace_into(path, lambda temporary: model.save(str(temporary)))


def _pickle(path: Path, value: Any) -> None:
    def write(temporary: Path) -> None:
        with open(temporary, "wb") as stream:
            pickle.dump(value, stream)

    _replace_into(path, write)


# ---------------------------------------------------------------------------------------- run state
def _layers(venv: VecEnv) -> tuple[VecNormalize | None, VecMonitor | None, Any]:
    """The normaliser, the monitor and the base VecEnv under ``venv``."""
    normalize = monitor = None
    while isinstance(venv, VecEnvWrapper):
        if isinstance(venv, VecNormalize):
            normalize = venv
        elif isinstance(venv, VecMonitor):
            monitor = venv
        venv = venv.venv
    return normalize, monitor, venv


class RunKeeper(BaseCallback):
    """Evaluations and checkpoints of a run, at the start of rollouts (when every counted step is trained).

    Evaluates every ``eval_freq`` agent-steps (the deterministic policy, one episode per row of the eval env,
    re-seeded with ``eval_seed`` each time), appends to ``evaluations.npz``, keeps ``best_model.zip``; writes
    a checkpoint every ``save_freq`` agent-steps. Its own state (the history, the best score, the next
    due steps) travels in the checkpoint.
    """

    def __init__(
        self,
        run_dir: Path,
        eval_env: VecEnv,
        eval_seed: int,
        eval_freq: int,
        save_freq: int,
        stop: StopRequest | None = None,
    ) -> None:
        super().__init__()
        self.run_dir, self.eval_env, self.eval_seed = run_dir, eval_env, eval_seed
        self.eval_freq, self.save_freq = eval_freq, save_freq
        self.history: dict[str, list] = {"timesteps": [], "results": [], "ep_lengths": []}
        self.best_mean_reward = -np.inf
        self.next_eval, self.next_save = eval_freq, save_freq
        self.pending_log: dict[str, dict] | None = None
        self.stop = stop
        self.session_start = 0

    def state(self) -> dict[str, Any]:
        return {
            "history": copy.deepcopy(self.history),
            "best_mean_reward": self.best_mean_reward,
            "next_eval": self.next_eval,
            "next_save": self.next_save,
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.history = copy.deepcopy(state["history"])
        self.best_mean_reward = state["best_mean_reward"]
        self.next_eval, self.next_save = state["next_eval"], state["next_save"]

    def _on_training_start(self) -> None:
        self.session_start = self.model.num_timesteps
        if self.pending_log:  # the logger's values recorded before the checkpoint, not yet written
            for name in ("name_to_value", "name_to_count", "name_to_excluded"):
                getattr(self.logger, name).update(self.pending_log[name])
            self.pending_log = None

    def _on_rollout_start(self) -> None:
        self.keep(final=False)
        if self.stop is not None and self.stop.signum is not None:
            self.stop_here(self.stop.signum)

    def stop_here(self, signum: int) -> None:
        """End the session at this rollout start with a checkpoint here (see :class:`TrainingStopped`)."""
        steps = self.model.num_timesteps
        folder: Path | None = self.run_dir / "checkpoints" / f"{CHECKPOINT_PREFIX}_{steps}_steps"
        if not folder.is_dir():  # not just written by keep(), nor the one this session resumed from
            folder = self.checkpoint() if steps > self.session_start else None
        name = signal.Signals(signum).name
        where = f"checkpoint {folder.name}" if folder is not None else "nothing trained this session, no checkpoint"
        LOG.warning("%s: stopped at %s agent-steps (%s)", name, f"{steps:,}", where)
        raise TrainingStopped(signum, steps, folder)

    def keep(self, final: bool) -> None:
        """Evaluate and checkpoint where due (``final``: the end of a session, a checkpoint in any case)."""
        steps = self.model.num_timesteps
        if steps >= self.next_eval or final and not self.history["timesteps"]:
            self.next_eval = (steps // self.eval_freq + 1) * self.eval_freq
            self.evaluate()
        if steps >= self.next_save or final:
            self.next_save = (steps // self.save_freq + 1) * self.save_freq
            self.checkpoint()

    def _on_step(self) -> bool:
        return True

    def evaluate(self) -> None:
        """One evaluation of the present model (see the class docstring)."""
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        self.eval_env.seed(self.eval_seed)
        rewards, lengths = evaluate_policy(
            self.model,
            self.eval_env,
            n_eval_episodes=self.eval_env.num_envs,
            deterministic=True,
            return_episode_rewards=True,
            warn=False,
        )
        self.history["timesteps"].append(self.model.num_timesteps)
        self.history["results"].append(list(rewards))
        self.history["ep_lengths"].append(list(lengths))

        def write(temporary: Path) -> None:
            with open(temporary, "wb") as stream:
                np.savez(stream, **{k: np.asarray(v) for k, v in self.history.items()})

        _replace_into(self.run_dir / "evaluations.npz", write)
        mean = float(np.mean(rewards))
        self.logger.record("eval/mean_reward", mean)
        self.logger.record("eval/mean_ep_length", float(np.mean(lengths)))
        best = mean > self.best_mean_reward
        if best:
            self.best_mean_reward = mean
            _save_model(self.model, self.run_dir / "best_model.zip")
        LOG.info(
            "evaluation at %s agent-steps: mean return %.4g over %d episodes%s",
            f"{self.model.num_timesteps:,}",
            mean,
            len(rewards),
            " (new best: best_model.zip)" if best else f" (best {self.best_mean_reward:.4g})",
        )

    def checkpoint(self) -> Path:
        """Write ``checkpoints/rl_model_<steps>_steps/`` (into a temporary folder, then renamed)."""
        model, steps = self.model, self.model.num_timesteps
        folder = self.run_dir / "checkpoints"
        final = folder / f"{CHECKPOINT_PREFIX}_{steps}_steps"
        partial = folder / f".{final.name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        model.save(str(partial / "model.zip"))
        normalize, monitor, base = _layers(model.get_env())
        if normalize is not None:
            normalize.save(str(partial / "vecnormalize.pkl"))
        if isinstance(model, OffPolicyAlgorithm):
            model.save_replay_buffer(str(partial / "replay_buffer.pkl"))
        logger = model.logger
        state = {
            "num_timesteps": steps,
            "env": base.get_state(),
            "monitor": None
            if monitor is None
            else {
                k: copy.deepcopy(getattr(monitor, k)) for k in ("episode_returns", "episode_lengths", "episode_count")
            },
            "normalize_returns": None if normalize is None else normalize.returns.copy(),
            "last_obs": copy.deepcopy(model._last_obs),
            "last_original_obs": copy.deepcopy(getattr(model, "_last_original_obs", None)),
            "last_episode_starts": copy.deepcopy(model._last_episode_starts),
            "episode_info": list(model.ep_info_buffer or []),
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": np.random.get_state(),
                "python": random.getstate(),
                "action_space": model.action_space.np_random.bit_generator.state,
            },
            "keeper": self.state(),
            "log": {
                name: dict(getattr(logger, name)) for name in ("name_to_value", "name_to_count", "name_to_excluded")
            },
        }
        with open(partial / "state.pkl", "wb") as stream:
            pickle.dump(state, stream)
        if final.exists():
            shutil.rmtree(final)
        os.replace(partial, final)
        LOG.info("checkpoint %s", final.relative_to(self.run_dir).as_posix())
        return final


# ---------------------------------------------------------------------------------------- progress and stops
def _duration(seconds: float) -> str:
    """``"1 h 02 min"``, ``"6 min 13 s"``, ``"42 s"``."""
    seconds = max(0, round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours} h {minutes:02d} min"
    return f"{minutes} min {secs:02d} s" if minutes else f"{secs} s"


class ProgressLog(BaseCallback):
    """A progress line every ``interval`` seconds (checked at the end of each rollout; 0: every rollout) and
    one at the end of the session, through :data:`LOG`: agent-steps done of ``total``, agent-steps/s over the
    session, the mean episode return of the last 100 row-episodes (SB3's ``rollout/ep_rew_mean``), the last
    evaluation of ``keeper`` and the time left at the session's rate.
    """

    def __init__(self, total: int, interval: float, keeper: RunKeeper | None = None) -> None:
        super().__init__()
        self.total, self.interval, self.keeper = total, interval, keeper
        self.started = self.last = 0.0
        self.start_steps = self.reported = 0

    def _on_training_start(self) -> None:
        self.started = self.last = time.monotonic()
        self.start_steps = self.reported = self.model.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if time.monotonic() - self.last >= self.interval:
            self.report()

    def _on_training_end(self) -> None:
        if self.model.num_timesteps != self.reported:
            self.report()

    def line(self) -> str:
        steps, now = self.model.num_timesteps, time.monotonic()
        rate = (steps - self.start_steps) / (now - self.started) if now > self.started else 0.0
        parts = [
            f"steps {steps:,}/{self.total:,} ({100 * steps / self.total:.1f} %)",
            f"{rate:,.0f} agent-steps/s",
        ]
        episodes = [info["r"] for info in self.model.ep_info_buffer or []]
        parts.append(f"ep_rew_mean {np.mean(episodes):.4g}" if episodes else "ep_rew_mean –")
        history = self.keeper.history if self.keeper is not None else None
        if history and history["timesteps"]:
            parts.append(f"eval {np.mean(history['results'][-1]):.4g} at {history['timesteps'][-1]:,}")
        left = max(self.total - steps, 0)
        parts.append(f"eta {_duration(left / rate)}" if rate > 0 else "eta –")
        return " | ".join(parts)

    def report(self) -> None:
        self.last, self.reported = time.monotonic(), self.model.num_timesteps
        LOG.info("%s", self.line())


class TrainingStopped(BaseException):
    """A run stopped by SIGINT or SIGTERM (a ``BaseException``, like ``KeyboardInterrupt``).

    Attributes:
        signum: the signal.
        steps: the agent-steps trained when it stopped.
        checkpoint: the checkpoint folder at ``steps`` (None: stopped before anything was trained this session,
            or by a second signal, when the newest checkpoint written is the one to resume from).
        exit_code: 128 + ``signum`` (130 for SIGINT, 143 for SIGTERM), the shell's convention.
    """

    def __init__(self, signum: int, steps: int | None = None, checkpoint: Path | None = None) -> None:
        super().__init__(signum, steps, checkpoint)  # the arguments, so that it pickles
        self.signum, self.steps, self.checkpoint = signum, steps, checkpoint
        self.exit_code = 128 + signum

    def __str__(self) -> str:
        return f"{signal.Signals(self.signum).name} at {self.steps} agent-steps, checkpoint {self.checkpoint}"


class StopRequest:
    """SIGINT/SIGTERM handlers that note the signal (the run stops at the next rollout start, see
    :meth:`RunKeeper.stop_here`); a second signal raises :class:`TrainingStopped` at once. ``install`` only
    from the main thread (elsewhere Python delivers no signals); ``restore`` puts the previous handlers back.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self.previous: dict[int, Any] = {}

    def __call__(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise TrainingStopped(signum)
        self.signum = signum

    def install(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                self.previous[signum] = signal.signal(signum, self)
        return self

    def restore(self) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)
        self.previous = {}


def _is_terminal(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def _open_log(run_dir: Path, to_stdout: bool) -> list[logging.Handler]:
    """Send :data:`LOG` to ``run_dir/train.log`` (appended) and, if ``to_stdout``, to stdout; returns the handlers."""
    formatter = logging.Formatter("%(asctime)s %(message)s", datefmt="%Y-%m-%d %H:%M:%S")
    handlers: list[logging.Handler] = [logging.FileHandler(run_dir / "train.log", encoding="utf-8")]
    if to_stdout and sys.stdout is not None:
        handlers.append(logging.StreamHandler(sys.stdout))  # flushed after every line
    for handler in handlers:
        handler.setFormatter(formatter)
        LOG.addHandler(handler)
    if LOG.level == logging.NOTSET or LOG.level > logging.INFO:
        LOG.setLevel(logging.INFO)
    return handlers


def _close_log(handlers: list[logging.Handler]) -> None:
    for handler in handlers:
        LOG.removeHandler(handler)
        handler.close()
    handlers.clear()


def _truncate_tensorboard(folder: Path, steps: int) -> None:
    """Drop the events after ``steps`` from the run's TensorBoard files (a resumed run writes them again)."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    for path in sorted(folder.rglob("events.out.tfevents.*")):
        events = list(EventFileLoader(str(path)).Load())
        if all(event.step <= steps for event in events):
            continue
        staging = path.parent / ".truncating"
        shutil.rmtree(staging, ignore_errors=True)
        writer = EventFileWriter(str(staging))
        for event in events:
            if event.step <= steps and not event.HasField("file_version"):
                writer.add_event(event)
        writer.close()
        (written,) = staging.glob("events.out.tfevents.*")
        os.replace(written, path.parent / written.name)
        path.unlink()
        shutil.rmtree(staging, ignore_errors=True)


def _load_checkpoint(
    algo_class: type[BaseAlgorithm], folder: Path, venv: VecEnv, tensorboard_log: str
) -> tuple[BaseAlgorithm, VecEnv, dict[str, Any]]:
    """The model, the (re-wrapped) training env and the run state of one checkpoint folder."""
    with open(folder / "state.pkl", "rb") as stream:
        state = pickle.load(stream)
    if (folder / "vecnormalize.pkl").exists():
        venv = VecNormalize.load(str(folder / "vecnormalize.pkl"), venv)
        venv.training = True
        venv.returns = state["normalize_returns"]
    model = algo_class.load(str(folder / "model.zip"), env=venv, device="cpu", tensorboard_log=tensorboard_log)
    if (folder / "replay_buffer.pkl").exists() and isinstance(model, OffPolicyAlgorithm):
        model.load_replay_buffer(str(folder / "replay_buffer.pkl"))
    return model, venv, state


def _restore(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    """Put the run state of a checkpoint back into the model and its env (last: the generators)."""
    _, monitor, base = _layers(model.get_env())
    base.set_state(state["env"])
    if monitor is not None and state["monitor"] is not None:
        for key, value in state["monitor"].items():
            setattr(monitor, key, value)
    model._last_obs = state["last_obs"]
    if state["last_original_obs"] is not None:
        model._last_original_obs = state["last_original_obs"]
    model._last_episode_starts = state["last_episode_starts"]
    model.ep_info_buffer = deque(state["episode_info"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    model.action_space.np_random.bit_generator.state = rng["action_space"]


# ---------------------------------------------------------------------------------------- training
def _wrap_normalize(venv: VecEnv, normalize: Any, gamma: float, training: bool) -> VecEnv:
    if not normalize:
        return venv
    kwargs = dict(normalize) if isinstance(normalize, dict) else {}
    kwargs.setdefault("gamma", gamma)
    if not training:
        kwargs["norm_reward"] = False
    return VecNormalize(venv, training=training, **kwargs)


def train(
    algo: str = "ppo",
    scenario: str = "default",
    seed: int = 0,
    timesteps: int | None = None,
    n_envs: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    hyperparams: dict[str, Any] | None = None,
    hyperparams_file: str | Path | None = None,
    log_folder: str | Path = "logs",
    resume: str | Path | None = None,
    progress_bar: bool = True,
    verbose: int = 0,
    threads: int = 1,
    args_record: dict[str, Any] | None = None,
    callbacks: Sequence[BaseCallback] = (),
    log_interval: float = 30.0,
    handle_signals: bool = True,
) -> Path:
    """Train (or resume) one run; returns its folder.

    Arguments as the CLI's (see :func:`main`); ``callbacks`` are extra SB3 callbacks (after the run's own
    evaluations and checkpoints), ``args_record`` is written to ``args.yml``. The progress bar shows only when
    stdout is a terminal; otherwise the progress lines of ``train.log`` (every ``log_interval`` seconds) go to
    stdout too. ``handle_signals``: SIGINT/SIGTERM stop the run at the next rollout start with a checkpoint
    (from the main thread only; see the module docstring).

    Raises:
        ValueError: an invalid hyperparameter or override (before any folder is made), overrides given
            with ``resume``, or a ``timesteps`` the resumed run has reached already.
        FileNotFoundError: ``resume`` has no checkpoint that loads.
        TrainingStopped: SIGINT or SIGTERM; the checkpoint it names resumes the run.
    """
    torch.set_num_threads(threads)
    if resume is not None:
        given = {
            "n_envs": n_envs,
            "env_kwargs": env_kwargs,
            "hyperparams": hyperparams,
            "hyperparams_file": hyperparams_file,
        }
        refused = sorted(k for k, v in given.items() if v)
        if refused:
            raise ValueError(f"--resume continues a run as it was configured; it takes --timesteps only, got {refused}")
        run_dir = Path(resume)
        with open(run_dir / "config.yml", encoding="utf-8") as stream:
            config = yaml.safe_load(stream)
        algo, scenario, seed = config["algo"], config["scenario"], config["seed"]
        resolved = config["hyperparams"]
        total = int(timesteps if timesteps is not None else config["n_timesteps"])
        config["n_timesteps"] = resolved["n_timesteps"] = total
    else:
        resolved = load_hyperparams(algo, scenario, hyperparams_file, hyperparams)
        resolved["env_kwargs"] = _deep_merge(resolved.get("env_kwargs") or {}, env_kwargs or {})
        if n_envs is not None:
            resolved["n_envs"] = n_envs
        resolved.setdefault("n_envs", 1)
        total = int(timesteps if timesteps is not None else resolved.get("n_timesteps", 100_000))
        resolved["n_timesteps"] = total
        run_dir = None
    kwargs = validate_hyperparams(algo, resolved)
    scenario_config = resolve_scenario(scenario, resolved["env_kwargs"])  # validates the overrides
    gamma = float(kwargs.get("gamma", 0.99))
    env_overrides = resolved.get("env_kwargs") or {}
    venv = make_vec_env(scenario, env_overrides, int(resolved["n_envs"]), seed=seed)
    eval_seed = seed + EVAL_SEED_OFFSET
    # the evaluations score the objective, −H/H_ref (and the boundary penalty), whatever reward trains
    eval_overrides = {**env_overrides, "reward": "team"}
    eval_env = make_vec_env(scenario, eval_overrides, int(resolved.get("n_eval_envs", 1)), seed=eval_seed)
    algo_class = ALGOS[algo]
    made_here = False
    show_bar = progress_bar and _is_terminal(sys.stdout)
    log_handlers: list[logging.Handler] = []
    stop = StopRequest().install() if handle_signals else None
    try:
        if resume is not None:
            model, venv, state = _resume(algo_class, run_dir, venv)
        else:
            venv = _wrap_normalize(venv, resolved.get("normalize"), gamma, training=True)
            model = algo_class(
                resolved.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu", verbose=verbose, **kwargs
            )
            state = None
            run_dir = next_run_dir(log_folder, algo, scenario)
            made_here = True
            config = {
                "algo": algo,
                "scenario": scenario,
                "seed": seed,
                "n_timesteps": total,
                "n_vessels": scenario_config.n_vessels,
                "hyperparams": resolved,
                "env_config": scenario_to_data(scenario_config),
                "versions": _versions(),
            }
            _dump(run_dir / "args.yml", args_record or {})
        remaining = total - model.num_timesteps
        if remaining <= 0:  # before config.yml takes the new total
            raise ValueError(f"{run_dir} is at {model.num_timesteps} agent-steps already; give a larger --timesteps")
        _dump(run_dir / "config.yml", config)
        log_handlers = _open_log(run_dir, to_stdout=not show_bar)
        copies = int(resolved["n_envs"])
        rows = f"{copies} {'copy' if copies == 1 else 'copies'} × {scenario_config.n_vessels} vessels"
        if state is None:
            LOG.info(
                "%s on %s, seed %d, %s: %s agent-steps, run folder %s",
                algo,
                scenario,
                seed,
                rows,
                f"{total:,}",
                run_dir,
            )
        else:
            LOG.info(
                "%s on %s, seed %d, %s: resumed at %s of %s agent-steps, run folder %s",
                *(algo, scenario, seed, rows, f"{model.num_timesteps:,}", f"{total:,}", run_dir),
            )
        model.tensorboard_log = str(run_dir / "tb")
        if isinstance(venv, VecNormalize):
            eval_env = _wrap_normalize(eval_env, resolved.get("normalize"), gamma, training=False)
        keeper = RunKeeper(
            run_dir,
            eval_env,
            eval_seed,
            int(resolved.get("eval_freq", 25_000)),
            int(resolved.get("save_freq", 50_000)),
            stop=stop,
        )
        if state is not None:
            keeper.restore(state["keeper"])
            keeper.pending_log = state["log"]
            _restore(model, state)
        start = time.perf_counter()
        try:
            model.learn(
                total_timesteps=remaining,
                callback=CallbackList([keeper, ProgressLog(total, log_interval, keeper), *callbacks]),
                progress_bar=show_bar,
                reset_num_timesteps=resume is None,
                tb_log_name=algo.upper(),
            )
        except TrainingStopped as stopped:
            if stopped.checkpoint is not None:
                config.setdefault("training_sessions", []).append(
                    {
                        "agent_steps": int(stopped.steps),
                        "seconds_this_session": round(time.perf_counter() - start, 1),
                        "stopped_by": signal.Signals(stopped.signum).name,
                    }
                )
                _dump(run_dir / "config.yml", config)
                LOG.info("resume with: python -m training.train --resume %s", run_dir)
            raise
        elapsed = time.perf_counter() - start
        keeper.init_callback(model)
        keeper.keep(final=True)
        made_here = False  # it has a checkpoint now: a later failure leaves a resumable run
        _save_model(model, run_dir / "model.zip")
        if isinstance(venv, VecNormalize):
            _replace_into(run_dir / "vecnormalize.pkl", lambda temporary: venv.save(str(temporary)))
        timing = {
            "agent_steps": int(model.num_timesteps),
            "seconds_this_session": round(elapsed, 1),
            "agent_steps_per_s_this_session": round(remaining / elapsed, 1) if elapsed > 0 else None,
        }
        config.setdefault("training_sessions", []).append(timing)
        _dump(run_dir / "config.yml", config)
        LOG.info(
            "done: %s agent-steps, this session %s at %s agent-steps/s; model %s",
            f"{model.num_timesteps:,}",
            _duration(elapsed),
            f"{timing['agent_steps_per_s_this_session'] or 0:,.0f}",
            run_dir / "model.zip",
        )
        if stop is not None and stop.signum is not None:
            LOG.info("%s came after the last rollout: the run is complete", signal.Signals(stop.signum).name)
    except BaseException:
        _close_log(log_handlers)
        if made_here and run_dir is not None and not checkpoints(run_dir):
            shutil.rmtree(run_dir, ignore_errors=True)  # nothing to resume: leave no orphan folder
        raise
    finally:
        if stop is not None:
            stop.restore()
        _close_log(log_handlers)
        venv.close()
        eval_env.close()
    return run_dir


def _resume(algo_class: type[BaseAlgorithm], run_dir: Path, venv: VecEnv) -> tuple[BaseAlgorithm, VecEnv, dict]:
    """The newest checkpoint of ``run_dir`` that loads (older ones are tried when it does not)."""
    problems = []
    for folder in checkpoints(run_dir):
        try:
            model, wrapped, state = _load_checkpoint(algo_class, folder, venv, str(run_dir / "tb"))
        except Exception as error:  # a truncated or corrupt checkpoint: fall back to the one before it
            problems.append(f"{folder.name}: {type(error).__name__}: {error}")
            warnings.warn(f"checkpoint {folder} does not load ({error}); trying the one before it", stacklevel=2)
            continue
        if (run_dir / "tb").is_dir():
            _truncate_tensorboard(run_dir / "tb", state["num_timesteps"])
        return model, wrapped, state
    raise FileNotFoundError(f"no checkpoint in {run_dir / 'checkpoints'} loads: {problems or 'none found'}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m training.train",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algo", choices=sorted(ALGOS), default=None, help="(default: ppo)")
    parser.add_argument("--scenario", default=None, help="a flowcov_env preset (default: default)")
    parser.add_argument("--seed", type=nonnegative_int, default=None, help="(default: 0)")
    parser.add_argument(
        "--timesteps", "-n", type=positive_int, default=None, help="agent-steps (default: the YAML's n_timesteps)"
    )
    parser.add_argument(
        "--n-envs", type=positive_int, default=None, help="env copies (rows = copies × vessels; default: the YAML's)"
    )
    parser.add_argument(
        "--env-kwargs",
        nargs="*",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="ScenarioConfig overrides, values parsed by yaml.safe_load (merged over the YAML's env_kwargs)",
    )
    parser.add_argument(
        "--hyperparams",
        "-params",
        nargs="*",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="hyperparameter overrides, values parsed by yaml.safe_load (checked against the algorithm's "
        "signature: types, finite numbers)",
    )
    parser.add_argument("--hyperparams-file", default=None, help="YAML file instead of training/hyperparams/<algo>.yml")
    parser.add_argument("--log-folder", "-f", default="logs", help="root of the run folders (default: %(default)s)")
    parser.add_argument(
        "--resume",
        default=None,
        metavar="RUN_DIR",
        help="continue a run from its newest checkpoint (takes --timesteps only)",
    )
    parser.add_argument(
        "--no-progress-bar",
        dest="progress_bar",
        action="store_false",
        help="progress lines on stdout instead of the bar (the bar shows only on a terminal anyway)",
    )
    parser.add_argument(
        "--log-interval",
        type=_seconds,
        default=30.0,
        metavar="SECONDS",
        help="a progress line in train.log (and on stdout off a terminal) this often; 0: every rollout "
        "(default: %(default)s)",
    )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--verbose", "-v", type=nonnegative_int, default=0)
    return parser


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds ≥ 0, got {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> Path:
    """The CLI (see the module docstring). A run stopped by SIGINT/SIGTERM exits with 130/143 after its checkpoint."""
    if sys.stdout is not None and not _is_terminal(sys.stdout) and hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(line_buffering=True)  # a redirected run's output shows as it is written
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.resume is not None:
        refused = [
            flag
            for flag, value in (("--algo", args.algo), ("--scenario", args.scenario), ("--seed", args.seed))
            if value is not None
        ]
        if refused:
            parser.error(f"--resume continues a run as it was configured; it does not take {refused}")
    try:
        run_dir = train(
            algo=args.algo or "ppo",
            scenario=args.scenario or "default",
            seed=0 if args.seed is None else args.seed,
            timesteps=args.timesteps,
            n_envs=args.n_envs,
            env_kwargs=parse_key_values(args.env_kwargs),
            hyperparams=parse_key_values(args.hyperparams),
            hyperparams_file=args.hyperparams_file,
            log_folder=args.log_folder,
            resume=args.resume,
            progress_bar=args.progress_bar,
            verbose=args.verbose,
            threads=args.threads,
            args_record=vars(args),
            log_interval=args.log_interval,
        )
    except ValueError as error:
        parser.error(str(error))
    except TrainingStopped as stopped:
        name = signal.Signals(stopped.signum).name
        if stopped.checkpoint is not None:
            print(f"{name}: stopped at {stopped.steps} agent-steps, checkpoint {stopped.checkpoint}", flush=True)
        else:
            print(f"{name}: stopped (the newest checkpoint written, if any, is where --resume continues)", flush=True)
        raise SystemExit(stopped.exit_code) from None
    print(f"run folder: {run_dir}")
    return run_dir


if __name__ == "__main__":
    main()
