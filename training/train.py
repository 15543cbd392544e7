"""Train one policy shared by all vessels with Stable-Baselines3 (rl-baselines3-zoo style).

Usage::

    python -m training.train --algo ppo --scenario still_water --seed 0
    python -m training.train --algo ppo --scenario default --seed 1 --timesteps 400000 --n-envs 2
    python -m training.train --algo ppo --scenario default --env-kwargs max_cycles=200 "vessel={thrust_max: 2.0}"
    python -m training.train --algo ppo --scenario default --hyperparams n_epochs=5 "policy_kwargs={net_arch: [32, 32]}"
    python -m training.train --resume logs/ppo/default_1 --timesteps 600000

Hyperparameters come from ``training/hyperparams/<algo>.yml`` keyed by scenario (``defaults`` deep-merged
under each entry; see the comments there), then ``--hyperparams key=value`` overrides (each value parsed
by ``yaml.safe_load``). Nothing is ever ``eval``-ed: ``policy_kwargs`` are plain mappings whose
``activation_fn`` / ``optimizer_class`` are names resolved from a whitelist.

Timesteps are **agent-steps** (one vessel, one decision), SB3's ``num_timesteps`` on the row-per-vessel VecEnv; with
``waypoint`` actions one decision is one *policy* decision, ``waypoint.hold`` env decisions (``training.envs.WaypointVecEnv``).

Each run gets a folder ``<log-folder>/<algo>/<scenario>_<n>/`` (n = 1, 2, ...) holding:

* ``args.yml`` (the command line), ``config.yml`` (resolved hyperparameters, env overrides and the resolved
  ``ScenarioConfig`` as plain data, seed, versions);
* ``model.zip`` (the final model) and ``vecnormalize.pkl`` (if the hyperparameters normalise);
* ``best_model.zip`` and ``evaluations.npz`` (``EvalCallback`` on a separate env seeded ``seed + 10_000``,
  re-seeded before every evaluation so every point of the learning curve is scored on the same episodes);
* ``checkpoints/rl_model_<steps>_steps.zip`` (+ ``rl_model_vecnormalize_<steps>_steps.pkl``, and the replay
  buffer for SAC), one every ``save_freq`` agent-steps and one at the end; ``--resume`` continues from the last;
* ``monitor.csv`` is not written (VecMonitor keeps episode statistics in TensorBoard: ``tb/``).
"""

from __future__ import annotations

import argparse
import copy
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from training.envs import VEC_ENV_KINDS, RewardTransformVecEnv, batched_available, make_vec_env, resolve_scenario, scenario_to_data

__all__ = [
    "ALGOS",
    "ACTIVATIONS",
    "HYPERPARAMS_DIR",
    "TRAIN_KEYS",
    "load_hyperparams",
    "resolve_policy_kwargs",
    "parse_key_values",
    "next_run_dir",
    "last_checkpoint",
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

#: Hyperparameter keys read by the train script; the rest go to the algorithm's constructor.
TRAIN_KEYS = ("policy", "n_envs", "n_timesteps", "env_kwargs", "normalize", "eval_freq", "n_eval_envs", "save_freq",
              "action_transform", "reward_transform", "waypoint")

#: Eval env seed = training seed + this (never the training episodes).
EVAL_SEED_OFFSET = 10_000

CHECKPOINT_PREFIX = "rl_model"


# ---------------------------------------------------------------------------------------- configuration
def _deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_hyperparams(algo: str, scenario: str, path: str | Path | None = None,
                     overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Hyperparameters of ``algo`` for ``scenario``: ``defaults`` ⊕ ``<scenario>`` ⊕ ``overrides`` (deep merge).

    Raises:
        ValueError: the file has neither an entry for ``scenario`` nor ``defaults``, or is not a mapping.
    """
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    with open(path, encoding="utf-8") as stream:
        table = yaml.safe_load(stream) or {}
    if not isinstance(table, dict):
        raise ValueError(f"{path}: expected a mapping keyed by scenario, got {type(table).__name__}")
    if scenario not in table and "defaults" not in table:
        raise ValueError(f"{path}: no entry for scenario {scenario!r} and no 'defaults'; entries: {sorted(table)}")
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
        return lambda progress_remaining: progress_remaining * start
    return value


def algo_kwargs(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The constructor arguments in ``hyperparams`` (everything but :data:`TRAIN_KEYS`), resolved."""
    kwargs = {k: v for k, v in hyperparams.items() if k not in TRAIN_KEYS}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = resolve_policy_kwargs(kwargs["policy_kwargs"])
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in kwargs:
            kwargs[key] = _schedule(kwargs[key])
    return kwargs


def parse_key_values(items: Sequence[str] | None) -> dict[str, Any]:
    """``["a=1", "b={c: 2}"]`` → ``{"a": 1, "b": {"c": 2}}``; each value parsed by ``yaml.safe_load``."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"expected key=value, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def next_run_dir(log_folder: str | Path, algo: str, scenario: str) -> Path:
    """``<log_folder>/<algo>/<scenario>_<n>`` with n one more than the largest existing (created)."""
    parent = Path(log_folder) / algo
    parent.mkdir(parents=True, exist_ok=True)
    taken = [int(m.group(1)) for p in parent.iterdir() if (m := re.fullmatch(rf"{re.escape(scenario)}_(\d+)", p.name))]
    run_dir = parent / f"{scenario}_{max(taken, default=0) + 1}"
    run_dir.mkdir()
    return run_dir


def last_checkpoint(run_dir: str | Path) -> tuple[Path, Path | None, Path | None]:
    """The last checkpoint of a run: (model zip, VecNormalize pickle or None, replay buffer or None).

    Raises:
        FileNotFoundError: no checkpoint in ``run_dir/checkpoints``.
    """
    folder = Path(run_dir) / "checkpoints"
    found = sorted(
        (int(m.group(1)), p) for p in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.zip")
        if (m := re.fullmatch(rf"{CHECKPOINT_PREFIX}_(\d+)_steps\.zip", p.name))
    ) if folder.is_dir() else []
    if not found:
        raise FileNotFoundError(f"no checkpoint {CHECKPOINT_PREFIX}_<steps>_steps.zip in {folder}")
    steps, model_path = found[-1]
    vecnormalize = folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{steps}_steps.pkl"
    replay = folder / f"{CHECKPOINT_PREFIX}_replay_buffer_{steps}_steps.pkl"
    return model_path, vecnormalize if vecnormalize.exists() else None, replay if replay.exists() else None


def _versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3

    import flowcov_env

    return {"python": sys.version.split()[0], "flowcov_env": flowcov_env.__version__, "torch": str(torch.__version__),
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__, "numpy": np.__version__}


def _dump(path: Path, data: Any) -> None:
    with open(path, "w", encoding="utf-8") as stream:
        yaml.safe_dump(data, stream, sort_keys=False, allow_unicode=True)


# ---------------------------------------------------------------------------------------- callbacks
class ReseededEvalCallback(EvalCallback):
    """``EvalCallback`` that re-seeds its env before every evaluation: each point of the curve sees the same episodes."""

    def __init__(self, eval_env: VecEnv, eval_seed: int, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        self.eval_seed = eval_seed

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.seed(self.eval_seed)
        return super()._on_step()


# ---------------------------------------------------------------------------------------- training
def _wrap_normalize(venv: VecEnv, normalize: Any, gamma: float, training: bool) -> VecEnv:
    if not normalize:
        return venv
    kwargs = dict(normalize) if isinstance(normalize, dict) else {}
    kwargs.setdefault("gamma", gamma)
    if not training:
        kwargs["norm_reward"] = False
    wrapped = VecNormalize(venv, training=training, **kwargs)
    return wrapped


def train(
    algo: str,
    scenario: str,
    seed: int = 0,
    timesteps: int | None = None,
    n_envs: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    hyperparams: dict[str, Any] | None = None,
    hyperparams_file: str | Path | None = None,
    log_folder: str | Path = "logs",
    vec_env: str = "dummy",
    resume: str | Path | None = None,
    progress_bar: bool = True,
    verbose: int = 0,
    threads: int = 1,
    args_record: dict[str, Any] | None = None,
    callbacks: Sequence[BaseCallback] = (),
) -> Path:
    """Train (or resume) one run; returns its folder.

    Arguments as the CLI's (see :func:`main`); ``callbacks`` are extra SB3 callbacks (after the checkpoint
    and evaluation callbacks), ``args_record`` is written to ``args.yml``.
    """
    torch.set_num_threads(threads)
    if resume is not None:
        run_dir = Path(resume)
        with open(run_dir / "config.yml", encoding="utf-8") as stream:
            config = yaml.safe_load(stream)
        algo, scenario, seed = config["algo"], config["scenario"], config["seed"]
        resolved = config["hyperparams"]
        total = int(timesteps if timesteps is not None else config["n_timesteps"])
        config["n_timesteps"] = resolved["n_timesteps"] = total
        vec_env = vec_env if vec_env != "dummy" else config.get("vec_env", "dummy")
    else:
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
        resolved = load_hyperparams(algo, scenario, hyperparams_file, hyperparams)
        resolved["env_kwargs"] = _deep_merge(resolved.get("env_kwargs") or {}, env_kwargs or {})
        if n_envs is not None:
            resolved["n_envs"] = n_envs
        resolved.setdefault("n_envs", 1)
        total = int(timesteps if timesteps is not None else resolved.get("n_timesteps", 100_000))
        resolved["n_timesteps"] = total
        scenario_config = resolve_scenario(scenario, resolved["env_kwargs"])  # validates the overrides first
        run_dir = next_run_dir(log_folder, algo, scenario)
        config = {
            "algo": algo, "scenario": scenario, "seed": seed, "n_timesteps": total, "vec_env": vec_env,
            "n_vessels": scenario_config.n_vessels, "hyperparams": resolved,
            "env_config": scenario_to_data(scenario_config), "versions": _versions(),
        }
        _dump(run_dir / "args.yml", args_record or {})
    _dump(run_dir / "config.yml", config)

    env_overrides = resolved.get("env_kwargs") or {}
    n_copies = int(resolved["n_envs"])
    kwargs = algo_kwargs(resolved)
    gamma = float(kwargs.get("gamma", 0.99))
    transform = resolved.get("action_transform")
    waypoint = resolved.get("waypoint")
    venv = make_vec_env(scenario, env_overrides, n_copies, seed=seed, vec_env=vec_env, action_transform=transform,
                        reward_transform=resolved.get("reward_transform"),  # the evaluation env keeps the env's reward
                        waypoint=waypoint)
    eval_seed = seed + EVAL_SEED_OFFSET
    n_eval_copies = int(resolved.get("n_eval_envs", 1))
    eval_env = make_vec_env(scenario, env_overrides, n_eval_copies, seed=eval_seed, vec_env="dummy",
                            action_transform=transform, waypoint=waypoint)
    if resolved.get("reward_transform") not in (None, "none"):
        # same wrapper depth as the training env (SB3's sync_envs_normalization walks both), the env's own reward
        eval_env = VecMonitor(RewardTransformVecEnv(eval_env.venv, "none", 1.0))
    algo_class = ALGOS[algo]
    tensorboard_log = str(run_dir / "tb")
    try:
        if resume is not None:
            model_path, vecnormalize_path, replay_path = last_checkpoint(run_dir)
            if vecnormalize_path is not None:
                venv = VecNormalize.load(str(vecnormalize_path), venv)
                venv.training = True
            elif resolved.get("normalize"):
                raise FileNotFoundError(f"{run_dir} normalises but has no VecNormalize checkpoint beside {model_path.name}")
            model = algo_class.load(str(model_path), env=venv, device="cpu", tensorboard_log=tensorboard_log)
            if replay_path is not None and isinstance(model, OffPolicyAlgorithm):
                model.load_replay_buffer(str(replay_path))
        else:
            venv = _wrap_normalize(venv, resolved.get("normalize"), gamma, training=True)
            model = algo_class(resolved.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu",
                               tensorboard_log=tensorboard_log, verbose=verbose, **kwargs)
        if isinstance(venv, VecNormalize):
            eval_env = _wrap_normalize(eval_env, resolved.get("normalize"), gamma, training=False)
        rows = venv.num_envs
        callback_list = [
            CheckpointCallback(
                save_freq=max(int(resolved.get("save_freq", 50_000)) // rows, 1),
                save_path=str(run_dir / "checkpoints"), name_prefix=CHECKPOINT_PREFIX,
                save_vecnormalize=True, save_replay_buffer=isinstance(model, OffPolicyAlgorithm),
            ),
            ReseededEvalCallback(
                eval_env, eval_seed=eval_seed, best_model_save_path=str(run_dir), log_path=str(run_dir),
                eval_freq=max(int(resolved.get("eval_freq", 25_000)) // rows, 1),
                n_eval_episodes=eval_env.num_envs, deterministic=True,  # one episode per row = per vessel per copy
                verbose=verbose,
            ),
            *callbacks,
        ]
        remaining = total - model.num_timesteps
        start = time.perf_counter()
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(callback_list), progress_bar=progress_bar,
                        reset_num_timesteps=resume is None, tb_log_name=algo.upper())
        elapsed = time.perf_counter() - start
        model.save(str(run_dir / "model.zip"))
        steps = model.num_timesteps
        model.save(str(run_dir / "checkpoints" / f"{CHECKPOINT_PREFIX}_{steps}_steps.zip"))
        if isinstance(venv, VecNormalize):
            venv.save(str(run_dir / "vecnormalize.pkl"))
            venv.save(str(run_dir / "checkpoints" / f"{CHECKPOINT_PREFIX}_vecnormalize_{steps}_steps.pkl"))
        if isinstance(model, OffPolicyAlgorithm):
            model.save_replay_buffer(str(run_dir / "checkpoints" / f"{CHECKPOINT_PREFIX}_replay_buffer_{steps}_steps.pkl"))
        timing = {"agent_steps": int(steps), "seconds_this_session": round(elapsed, 1),
                  "agent_steps_per_s_this_session": round(max(remaining, 0) / elapsed, 1) if elapsed > 0 else None}
        history = config.setdefault("training_sessions", [])
        history.append(timing)
        _dump(run_dir / "config.yml", config)
    finally:
        venv.close()
        eval_env.close()
    return run_dir


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m training.train", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    parser.add_argument("--scenario", default="default", help="a flowcov_env preset (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", "-n", type=int, default=None, help="agent-steps (default: the YAML's n_timesteps)")
    parser.add_argument("--n-envs", type=int, default=None, help="env copies (rows = copies × vessels; default: the YAML's)")
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                        help="ScenarioConfig overrides, values parsed by yaml.safe_load (merged over the YAML's env_kwargs)")
    parser.add_argument("--hyperparams", "-params", nargs="*", default=[], metavar="KEY=VALUE",
                        help="hyperparameter overrides, values parsed by yaml.safe_load")
    parser.add_argument("--hyperparams-file", default=None, help="YAML file instead of training/hyperparams/<algo>.yml")
    parser.add_argument("--log-folder", "-f", default="logs", help="root of the run folders (default: %(default)s)")
    parser.add_argument("--vec-env", choices=VEC_ENV_KINDS, default="dummy",
                        help="dummy: copies in-process; subproc: one process per copy; batched: flowcov_env.sb3_vec_env "
                             + ("(available)" if batched_available() else "(not installed yet)"))
    parser.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue a run from its last checkpoint")
    parser.add_argument("--no-progress-bar", dest="progress_bar", action="store_false")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--verbose", "-v", type=int, default=0)
    return parser


def main(argv: Sequence[str] | None = None) -> Path:
    args = build_parser().parse_args(argv)
    run_dir = train(
        algo=args.algo, scenario=args.scenario, seed=args.seed, timesteps=args.timesteps, n_envs=args.n_envs,
        env_kwargs=parse_key_values(args.env_kwargs), hyperparams=parse_key_values(args.hyperparams),
        hyperparams_file=args.hyperparams_file, log_folder=args.log_folder, vec_env=args.vec_env, resume=args.resume,
        progress_bar=args.progress_bar, verbose=args.verbose, threads=args.threads, args_record=vars(args),
    )
    print(f"run folder: {run_dir}")
    return run_dir


if __name__ == "__main__":
    main()
