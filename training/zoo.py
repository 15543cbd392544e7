"""Trained policies shipped in the repository (``training/weights/``), loadable by name: no training needed.

    python -m training.zoo list
    python -m training.zoo publish logs/ppo/vortex_1 --name ppo-vortex            # the run's final model
    python -m training.zoo publish logs/ppo/vortex_1 --name ppo-vortex --model best --force
    python -m training.suite --suite spatial --zoo ppo-vortex                     # score it on a suite
    python -m baselines.evaluate --scenario vortex --policy ppo=training.zoo:ppo_vortex   # or beside the baselines

>>> from training import zoo
>>> factory = zoo.load("ppo-vortex")              # doctest: +SKIP
>>> env = parallel_env(scenario="vortex", **factory.env_overrides); policy = factory(env)  # its own interface

Each shipped policy is a folder ``training/weights/<name>/`` laid out as a ``training.train`` run folder, so
:meth:`training.policies.SB3Policy.load` (and ``training.compare``) read it as they read a run: ``config.yml``
(the run's, with the training env's interface), ``model.zip`` (the SB3 model the run saved, its optimizer's
moments dropped: the file acts, it does not resume training; 0.6 MB for the recipes' 256 × 256 networks) and
``vecnormalize.pkl`` when the run had one. ``training/weights/index.yml`` maps each name to its folder and how it
was made: scenario, algorithm, training seed, agent-steps, which model of the run (final or best), the git commit,
the command that trained it, the run folder it came from, the model file's SHA-256 and size.

A name is lower-case letters, digits, ``-``, ``_`` and ``.``; the module attribute ``training.zoo.<name with _>``
(``ppo_vortex``) is the same factory as ``load(name)``, so ``MODULE:ATTR`` strings reach it.
``FLOWCOV_ZOO`` (a folder) replaces ``training/weights`` everywhere (tests publish into a temporary one).
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import os
import pickle
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "WEIGHTS_DIR",
    "weights_dir",
    "read_index",
    "names",
    "entry",
    "policy",
    "load",
    "publish",
    "main",
]

#: The shipped weights (``FLOWCOV_ZOO`` overrides it).
WEIGHTS_DIR = Path(__file__).resolve().with_name("weights")
INDEX = "index.yml"
ENV_VAR = "FLOWCOV_ZOO"
MODELS = {"final": "model.zip", "best": "best_model.zip"}
_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]*$")
_INDEX_HEADER = (
    "# Shipped trained policies, written by `python -m training.zoo publish RUN_DIR --name NAME`; loaded by\n"
    "# training.zoo.load(NAME). Each entry's folder holds config.yml, model.zip and vecnormalize.pkl (if any).\n"
)


def weights_dir(folder: str | Path | None = None) -> Path:
    """``folder``, else ``$FLOWCOV_ZOO``, else :data:`WEIGHTS_DIR`."""
    if folder is not None:
        return Path(folder)
    return Path(os.environ[ENV_VAR]) if os.environ.get(ENV_VAR) else WEIGHTS_DIR


def read_index(folder: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """Name → entry of the index (empty when there is none)."""
    path = weights_dir(folder) / INDEX
    if not path.exists():
        return {}
    with open(path, encoding="utf-8") as stream:
        data = yaml.safe_load(stream) or {}
    return dict(data.get("policies") or {})


def names(folder: str | Path | None = None) -> list[str]:
    """The shipped policies' names."""
    return list(read_index(folder))


def entry(name: str, folder: str | Path | None = None) -> dict[str, Any]:
    """The index entry of ``name``.

    Raises:
        KeyError: no such policy, naming the shipped ones.
    """
    index = read_index(folder)
    if name not in index:
        close = difflib.get_close_matches(name, list(index), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise KeyError(
            f"no shipped policy {name!r}{hint} in {weights_dir(folder) / INDEX}; shipped: {list(index) or 'none yet'}"
        )
    return dict(index[name])


_LOADED: dict[tuple[str, str, int, bool], Any] = {}


def policy(name: str, folder: str | Path | None = None, deterministic: bool = True) -> Any:
    """The shipped policy ``name`` as a :class:`training.policies.SB3Policy` (loaded once per process).

    Raises:
        KeyError: no such policy.
        FileNotFoundError: its folder lacks a file the index names.
        ValueError: the model file is not the one the index records (its SHA-256 differs).
    """
    from training.policies import SB3Policy

    item = entry(name, folder)
    path = weights_dir(folder) / item["path"]
    model = path / "model.zip"
    if not model.exists():
        raise FileNotFoundError(f"{model} not found: the index names it for {name!r}")
    key = (name, str(path.resolve()), model.stat().st_mtime_ns, deterministic)
    if key not in _LOADED:
        if item.get("sha256") and _sha256(model) != item["sha256"]:
            raise ValueError(f"{model}: SHA-256 differs from the index's (a changed or truncated file)")
        loaded = SB3Policy.load(path, which="final", name=name, deterministic=deterministic)
        loaded.information += f" (shipped: {name}, trained on {item.get('scenario')})"
        _LOADED[key] = loaded
    return _LOADED[key]


def load(name: str, folder: str | Path | None = None, deterministic: bool = True) -> Any:
    """A factory ``env → policy`` of the shipped policy ``name`` (a :func:`baselines.policy.policy_factory`).

    Its ``env_overrides`` are the interface it was trained with (build the env with them: ``parallel_env(
    scenario=..., **factory.env_overrides)``); the factory refuses an env of another interface
    (:meth:`~training.policies.SB3Policy.check_env`). ``factory.policy`` is the :class:`SB3Policy`, shared by
    the episodes (the network keeps no state between steps).
    """
    from baselines.policy import policy_factory

    shipped = policy(name, folder, deterministic)

    def factory(env: Any) -> Any:
        shipped.check_env(env)
        return shipped

    factory = policy_factory(factory)
    factory.env_overrides = shipped.env_overrides
    factory.policy = shipped
    factory.__name__ = factory.__qualname__ = _attribute(name)
    factory.__doc__ = f"The shipped policy {name!r} (training.zoo.load)."
    return factory


def _attribute(name: str) -> str:
    return name.replace("-", "_").replace(".", "_")


def __getattr__(attribute: str) -> Any:
    """``training.zoo.ppo_vortex`` is ``load("ppo-vortex")`` (for ``MODULE:ATTR`` strings)."""
    if attribute.startswith("_"):
        raise AttributeError(attribute)
    matches = [name for name in names() if _attribute(name) == attribute]
    if not matches:
        raise AttributeError(
            f"module 'training.zoo' has no attribute {attribute!r} (shipped policies: "
            f"{[_attribute(n) for n in names()] or 'none yet'})"
        )
    return load(matches[0])


# ---------------------------------------------------------------------------------------- publishing
def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _drop_optimizer_state(learner: Any) -> None:
    """Empty the moments of every optimizer the model saves (PPO's ``policy.optimizer``, SAC's actor's, critic's
    and entropy coefficient's): two thirds of a PPO file, and nothing acting needs. The networks stay as they are.
    """
    import torch

    for path in learner._get_torch_save_params()[0]:
        value: Any = learner
        for part in path.split("."):
            value = getattr(value, part, None)
        if isinstance(value, torch.optim.Optimizer):
            value.state.clear()


def _git(*arguments: str) -> str:
    try:
        done = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parents[1]), *arguments],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return done.stdout.strip()


def training_command(run_dir: str | Path) -> str:
    """The command line that made a ``training.train`` run, from its ``args.yml`` (and the ``--resume`` that
    took it to its final total, when that differs).
    """
    run_dir = Path(run_dir)
    config = _read_yaml(run_dir / "config.yml")
    args = _read_yaml(run_dir / "args.yml") if (run_dir / "args.yml").exists() else {}
    parts = [
        "python -m training.train",
        f"--algo {config['algo']}",
        f"--scenario {config['scenario']}",
        f"--seed {config['seed']}",
    ]
    if args.get("timesteps"):
        parts.append(f"--timesteps {args['timesteps']}")
    elif not args:  # made by training.train.train(), not the CLI: no command line was recorded
        parts.append(f"--timesteps {config['n_timesteps']}")
    if args.get("n_envs"):
        parts.append(f"--n-envs {args['n_envs']}")
    for flag, key in (("--env-kwargs", "env_kwargs"), ("--hyperparams", "hyperparams")):
        if args.get(key):
            parts.append(f"{flag} " + " ".join(shlex.quote(str(item)) for item in args[key]))
    if args.get("hyperparams_file"):
        parts.append(f"--hyperparams-file {shlex.quote(str(args['hyperparams_file']))}")
    command = " ".join(parts)
    if not args:
        command += "  # (run by training.train.train(); its hyperparameters and env overrides are in config.yml)"
    first_total = args.get("timesteps")
    if first_total and int(first_total) != int(config["n_timesteps"]):
        command += f" && python -m training.train --resume {run_dir} --timesteps {config['n_timesteps']}"
    return command


def _read_yaml(path: Path) -> dict[str, Any]:
    with open(path, encoding="utf-8") as stream:
        return yaml.safe_load(stream) or {}


def _write_index(folder: Path, index: dict[str, dict[str, Any]]) -> None:
    path = folder / INDEX
    partial = path.with_name(f".{INDEX}.partial-{os.getpid()}")
    text = _INDEX_HEADER + yaml.safe_dump({"policies": index}, sort_keys=False, allow_unicode=True, width=200)
    partial.write_text(text, encoding="utf-8")
    os.replace(partial, path)


def publish(
    run_dir: str | Path,
    name: str | None = None,
    model: str = "final",
    folder: str | Path | None = None,
    command: str | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Copy a finished ``training.train`` run's model into the weights folder and record it in the index.

    Args:
        run_dir: the run folder (``config.yml``, ``model.zip``/``best_model.zip``, ``vecnormalize.pkl``).
        name: the shipped name (default ``<algo>-<scenario>``).
        model: ``"final"`` (``model.zip``) or ``"best"`` (``best_model.zip``, the run's best periodic evaluation).
        folder: the weights folder (default: :func:`weights_dir`).
        command: the command that trained it (default: rebuilt from the run's ``args.yml``).
        force: replace a policy of the same name.

    The model is loaded and saved again without its optimizers' moments (they would triple the file); its
    networks are the run's, bit for bit. The folder and the index are each replaced by a rename.

    Returns:
        The index entry.

    Raises:
        ValueError: a bad name or model, a name taken (without ``force``), a run that is not a SB3 run.
        FileNotFoundError: the run lacks ``config.yml`` or the model.
    """
    from training.train import ALGOS

    run_dir = Path(run_dir)
    if model not in MODELS:
        raise ValueError(f"model must be one of {list(MODELS)}, got {model!r}")
    if not (run_dir / "config.yml").exists():
        raise FileNotFoundError(f"{run_dir / 'config.yml'} not found: not a training.train run folder")
    config = _read_yaml(run_dir / "config.yml")
    algo = config.get("algo")
    if algo not in ALGOS:
        raise ValueError(f"{run_dir}: algorithm {algo!r} is not one of training.train's {sorted(ALGOS)}")
    name = name or f"{algo}-{config['scenario']}"
    if not _NAME.match(name):
        raise ValueError(
            f"name {name!r}: lower-case letters, digits, '-', '_' and '.', starting with a letter or digit"
        )
    source = run_dir / MODELS[model]
    if not source.exists():
        raise FileNotFoundError(f"{source} not found (has the run finished?)")
    target_root = weights_dir(folder)
    index = read_index(target_root)
    clash = [other for other in index if other != name and _attribute(other) == _attribute(name)]
    if clash:
        raise ValueError(f"name {name!r} is {clash[0]!r} as a module attribute ({_attribute(name)}); choose another")
    if name in index and not force:
        raise ValueError(f"{name!r} is shipped already ({index[name].get('run')}); pass force=True (--force)")
    target_root.mkdir(parents=True, exist_ok=True)
    staging = target_root / f".{name}.tmp-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        learner = ALGOS[algo].load(str(source), device="cpu")
        _drop_optimizer_state(learner)
        learner.save(str(staging / "model.zip"))
        shutil.copyfile(run_dir / "config.yml", staging / "config.yml")
        normalizer = run_dir / "vecnormalize.pkl"
        if normalizer.exists():
            with open(normalizer, "rb") as stream:
                pickle.load(stream)  # refuse a broken file here rather than at load time
            shutil.copyfile(normalizer, staging / "vecnormalize.pkl")
        target = target_root / name
        backup = target_root / f".{name}.old-{os.getpid()}"
        if target.exists():
            os.replace(target, backup)
        os.replace(staging, target)
        shutil.rmtree(backup, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    commit = config.get("git_commit") or (config.get("versions") or {}).get("git_commit")
    item = {
        "path": name,
        "scenario": config["scenario"],
        "algorithm": algo,
        "seed": int(config["seed"]),
        "agent_steps": int(learner.num_timesteps),
        "model": model,
        "git_commit": commit or _git("rev-parse", "HEAD") or "unknown",
        "git_commit_of": "the run" if commit else "the tree when published",
        "command": command or training_command(run_dir),
        "run": str(run_dir),
        "published": time.strftime("%Y-%m-%d"),
        "sha256": _sha256(target / "model.zip"),
        "bytes": (target / "model.zip").stat().st_size,
        "vecnormalize": (target / "vecnormalize.pkl").exists(),
    }
    index = read_index(target_root)
    index[name] = item
    _write_index(target_root, index)
    return item


# ---------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m training.zoo", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    publishing = commands.add_parser("publish", help="copy a finished run's model into the weights and the index")
    publishing.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    publishing.add_argument("--name", default=None, help="the shipped name (default: <algo>-<scenario>)")
    publishing.add_argument("--model", choices=sorted(MODELS), default="final", help="final (default) or best")
    publishing.add_argument("--command", dest="training_command", default=None, help="the command that trained it")
    publishing.add_argument("--force", action="store_true", help="replace a policy of the same name")
    publishing.add_argument("--weights", type=Path, default=None, help="weights folder (default: training/weights)")
    listing = commands.add_parser("list", help="the shipped policies")
    listing.add_argument("--weights", type=Path, default=None, help="weights folder (default: training/weights)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        index = read_index(args.weights)
        if not index:
            print(f"no shipped policy in {weights_dir(args.weights) / INDEX}")
        for name, item in index.items():
            print(
                f"{name}: {item.get('algorithm')} on {item.get('scenario')}, seed {item.get('seed')}, "
                f"{item.get('agent_steps', 0):,} agent-steps ({item.get('model')} model, "
                f"{item.get('bytes', 0) / 1e6:.2f} MB)"
            )
        return 0
    try:
        item = publish(args.run_dir, args.name, args.model, args.weights, args.training_command, args.force)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))
    name = args.name or f"{item['algorithm']}-{item['scenario']}"
    print(f"published {name}: {weights_dir(args.weights) / item['path']} ({item['bytes'] / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
