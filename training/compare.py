"""Evaluate trained runs beside the baselines on the same scenario and seeds.

Usage::

    python -m training.compare logs/ppo/still_water_1 logs/ppo/still_water_2 --scenario still_water
    python -m training.compare logs/ppo/default_* --scenario default --seeds 100 101 102 --out results/default
    python -m training.compare runs/torch_ppo/default_1 --scenario default       # a plain-torch PPO run
    python -m training.compare RUN --scenario default --baselines drift random --env-kwargs max_cycles=100
    python -m training.compare RUN ... --model final best       # both model.zip and best_model.zip of each run
    python -m training.compare --scenario default --seeds 0 1 2 --out /tmp/x --cache outputs/cache  # baselines only,
                                                                 # kept for later calls with the same --cache

Writes into ``--out`` (default ``<log folder of the first run>/compare/<scenario>``):

* ``results.md`` and ``results.csv``: **the baseline evaluation's table** (``baselines.evaluate.write_tables``:
  final H/H_CVT with its 95 % interval, median, H/H*, ∫H/H_CVT dt, t₅ %, effort, e, |β|, mass error, failures,
  information), one row per policy and one pooled row per recipe when several runs (seeds) of it are given.
  A recipe is a configuration (:func:`run_groups`): runs are pooled only when their ``config.yml`` agree in
  everything but the seed (algorithm, training scenario, resolved hyperparameters with ``n_timesteps``, env
  overrides, resolved scenario); runs that differ carry the settings they differ in, in brackets
  (``ppo (vortex) [n_timesteps=5M], all 3 runs``), and runs of the same folder name from different log
  folders are named with their parent folders;
* ``cost_ratio.png``: H(t)/H_CVT(t), mean ± std over the seeds, learned and model-based policies together;
* ``learning_curves.png``: each run's curve against agent-steps: the periodic evaluations of a
  ``training.train`` run (``evaluations.npz``: mean team reward per step and vessel, −H/H_ref minus the boundary
  penalty, deterministic policy), the rollouts of a ``training.torch_ppo`` run (``progress.csv``);
* ``<run>.gif``: the first run's learned policy on the first seed (``render_mode="rgb_array"``, imageio);
* ``compare.yml``: the arguments, the overrides used and the runs of each configuration.

Everything is written into a staging folder beside ``--out`` that replaces it as a whole at the end
(:func:`baselines.outputs.staged_folder`): a killed or failed comparison leaves the previous one.

This is one user of the framework-agnostic scoring (:func:`baselines.evaluate.score_policies`'s machinery):
every episode is run by the baselines' own runner and scored against the same H_CVT(t) references, so the
numbers are comparable with ``python -m baselines.evaluate``'s. A learned policy (``training.policies.SB3Policy``
for ``training.train`` runs, ``training.torch_ppo.TorchPolicy`` for ``training.torch_ppo`` runs) runs in the
scenario with its own action interface (its ``env_overrides``, e.g. ``action_mode="waypoint"``); the baselines
run with the scenario's thrust interface. Physics, current, density, cost and seeds are shared.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from baselines.arguments import (
    EVAL_EXTRA_HINT,
    key_value,
    missing_modules,
    nonnegative_int,
    parse_key_values,
    positive_int,
)

__all__ = [
    "load_policy",
    "run_configuration",
    "run_groups",
    "run_names",
    "plot_cost_ratio",
    "plot_learning_curves",
    "write_gif",
    "main",
]


def load_policy(run_dir: str | Path, which: str = "final") -> Any:
    """The trained policy of a run folder: ``training.train``'s (SB3) or ``training.torch_ppo``'s."""
    with open(Path(run_dir) / "config.yml", encoding="utf-8") as stream:
        algo = yaml.safe_load(stream)["algo"]
    if algo == "torch_ppo":
        if which != "final":
            raise ValueError(f"{run_dir}: a torch_ppo run keeps its final model only")
        from training.torch_ppo import TorchPolicy

        return TorchPolicy.load(run_dir)
    from training.policies import SB3Policy

    return SB3Policy.load(run_dir, which=which)


def _read_config(run_dir: Path) -> dict[str, Any]:
    with open(run_dir / "config.yml", encoding="utf-8") as stream:
        return yaml.safe_load(stream)


def _run_group(run_dir: Path) -> str:
    config = _read_config(run_dir)
    scenario = config.get("scenario") or config["arguments"]["scenario"]
    critic = (config.get("arguments") or {}).get("critic")
    return f"{config['algo']}{f' {critic} critic' if critic == 'state' else ''} ({scenario})"


#: ``config.yml`` entries that are no part of a run's configuration (``training.train``'s; a
#: ``training.torch_ppo`` run's ``arguments`` lose :data:`NOT_TORCH_ARGUMENTS`).
NOT_CONFIGURATION = ("seed", "versions", "training_sessions")
NOT_TORCH_ARGUMENTS = ("seed", "out", "threads")

_UNSET = object()


def run_configuration(config: dict[str, Any]) -> dict[str, Any]:
    """What a run's ``config.yml`` says about how it was trained, but for the seed: runs with equal
    configurations are seeds of one recipe, and only those are pooled.
    """
    out = {key: value for key, value in config.items() if key not in NOT_CONFIGURATION}
    if isinstance(out.get("arguments"), dict):
        out["arguments"] = {k: v for k, v in out["arguments"].items() if k not in NOT_TORCH_ARGUMENTS}
    return out


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings as ``{"a.b.c": value}`` (lists are values)."""
    if isinstance(data, dict) and data:
        return {k: v for key, value in data.items() for k, v in _flatten(value, f"{prefix}{key}.").items()}
    return {prefix[:-1]: data}


def _canonical(value: Any) -> str:
    return "<unset>" if value is _UNSET else yaml.safe_dump(value, sort_keys=True, default_flow_style=True)


def _show(value: Any) -> str:
    """A setting's value in a row label: ``5M``, ``200k``, ``0.0003``, ``[256, 256]``, ``unset``."""
    if value is _UNSET:
        return "unset"
    if isinstance(value, bool) or value is None:
        return yaml.safe_dump(value).split("\n")[0]
    if isinstance(value, int):
        if value and value % 1_000_000 == 0:
            return f"{value // 1_000_000}M"
        return f"{value // 1000}k" if value >= 10_000 and value % 1000 == 0 else str(value)
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, str):
        return value
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()


def _short(key: str) -> str:
    """``hyperparams.env_kwargs.max_cycles`` → ``env.max_cycles``, ``hyperparams.n_epochs`` → ``n_epochs``."""
    for prefix, short in (
        ("hyperparams.env_kwargs.", "env."),
        ("arguments.env_kwargs.", "env."),
        ("hyperparams.", ""),
        ("arguments.", ""),
    ):
        if key.startswith(prefix):
            return short + key[len(prefix) :]
    return key


def _explained(key: str, differing: Sequence[str]) -> bool:
    """Whether a differing ``key`` follows from another one shown: ``env_config.*`` from the env overrides
    of the same section, ``n_vessels`` from ``env_config.n_vessels``, ``hyperparams.n_timesteps`` from
    ``n_timesteps``.
    """
    if key == "hyperparams.n_timesteps":
        return "n_timesteps" in differing
    if key == "n_vessels":
        return True  # always beside env_config.n_vessels
    if key.startswith("env_config."):
        section = key.split(".")[1]
        return any(_short(other).startswith("env.") and _short(other).split(".")[1] == section for other in differing)
    return False


def run_groups(run_dirs: Sequence[str | Path]) -> dict[Path, tuple[str, str]]:
    """Each run's group label and its distinguishing settings (``""`` when there are none).

    Runs are grouped by their configuration without the seed (:func:`run_configuration`: the algorithm, the
    training scenario, the resolved hyperparameters including ``n_timesteps`` and ``n_envs``, the env overrides
    and the resolved scenario). Runs of one algorithm and training scenario that differ in anything else get
    the settings they differ in, ``"n_timesteps=5M, env.max_cycles=200"``, after the label, so a 1 M and a
    5 M run are never pooled into one row.
    """
    runs = [Path(r) for r in run_dirs]
    configs = {run: run_configuration(_read_config(run)) for run in runs}
    base = {run: _run_group(run) for run in runs}
    out: dict[Path, tuple[str, str]] = {}
    for label in dict.fromkeys(base.values()):
        members = [run for run in runs if base[run] == label]
        recipes: dict[str, dict[str, Any]] = {}
        for run in members:
            recipes.setdefault(_canonical(configs[run]), _flatten(configs[run]))
        if len(recipes) == 1:
            out.update({run: (label, "") for run in members})
            continue
        flats = list(recipes.values())
        keys = list(dict.fromkeys(key for flat in flats for key in flat))
        differing = [k for k in keys if len({_canonical(flat.get(k, _UNSET)) for flat in flats}) > 1]
        shown = [k for k in differing if not _explained(k, differing)]
        settings = {
            recipe: ", ".join(f"{_short(k)}={_show(flat.get(k, _UNSET))}" for k in shown)
            for recipe, flat in recipes.items()
        }
        if len(set(settings.values())) < len(settings):  # what was left out told some apart: show everything
            settings = {
                recipe: ", ".join(f"{_short(k)}={_show(flat.get(k, _UNSET))}" for k in differing)
                for recipe, flat in recipes.items()
            }
        for run in members:
            text = settings[_canonical(configs[run])]
            out[run] = (f"{label} [{text}]", text)
    return out


def run_names(run_dirs: Sequence[str | Path]) -> dict[Path, str]:
    """A distinct name per run folder: its own name, with as many parent folders as needed to tell runs of the
    same name apart (``logs_1M/ppo/vortex_1`` beside ``logs_5M/ppo/vortex_1``).

    Raises:
        ValueError: a folder given twice.
    """
    runs = [Path(r) for r in run_dirs]
    resolved = [run.resolve() for run in runs]
    if len(set(resolved)) < len(resolved):
        twice = sorted({str(run) for run, path in zip(runs, resolved, strict=True) if resolved.count(path) > 1})
        raise ValueError(f"run folders given twice: {twice}")
    depths = [1] * len(runs)
    while True:
        names = ["/".join(path.parts[-depth:]) for path, depth in zip(resolved, depths, strict=True)]
        clashing = [i for i, name in enumerate(names) if names.count(name) > 1]
        if not clashing:
            return dict(zip(runs, names, strict=True))
        for i in clashing:
            depths[i] += 1


# ---------------------------------------------------------------------------------------- outputs
def plot_cost_ratio(
    records: Sequence[Any], refs: Any, groups: dict[str, str], path: str | Path, title: str = ""
) -> None:
    """H(t)/H_CVT(t), mean over seeds (band ± std), one line per policy; a group of several runs drawn thick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratios: dict[str, list[np.ndarray]] = {}
    times: dict[str, np.ndarray] = {}
    for r in records:
        ref_t, ref_h, _ = refs.of(r.seed)
        ratio = r.cost / np.interp(r.times, ref_t, ref_h)
        for name in [r.policy] + ([groups[r.policy]] if r.policy in groups else []):
            ratios.setdefault(name, []).append(ratio)
            times.setdefault(name, r.times)
    multi = {g for g in set(groups.values()) if sum(1 for v in groups.values() if v == g) > 1}
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, values in ratios.items():
        if name in set(groups.values()) and name not in multi:
            continue  # a group of one run is that run
        length = min(len(v) for v in values)
        stack = np.stack([v[:length] for v in values])
        t = times[name][:length]
        mean, std = stack.mean(0), stack.std(0)
        if name in groups and groups[name] in multi:
            ax.plot(t, mean, lw=0.8, ls="--", alpha=0.6, label=name)
            continue
        (line,) = ax.plot(
            t, mean, lw=2.4 if name in multi else 1.5, label=f"{name} (all runs)" if name in multi else name
        )
        ax.fill_between(t, mean - std, mean + std, alpha=0.12, color=line.get_color())
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(1.05, color="k", lw=0.6, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("H(t) / H_CVT(t)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def load_learning_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(agent-steps, mean reward per step, config): at each evaluation of a ``training.train`` run
    (``evaluations.npz``, the deterministic policy on the evaluation seeds), or over each rollout of a
    ``training.torch_ppo`` run (``progress.csv``, the exploring policy).
    """
    run_dir = Path(run_dir)
    with open(run_dir / "config.yml", encoding="utf-8") as stream:
        config = yaml.safe_load(stream)
    if (run_dir / "progress.csv").exists():
        import csv

        with open(run_dir / "progress.csv", newline="") as stream:
            rows = list(csv.DictReader(stream))
        return (
            np.array([float(r["agent_steps"]) for r in rows]),
            np.array([float(r["mean_reward"]) for r in rows]),
            config,
        )
    data = np.load(run_dir / "evaluations.npz")
    lengths = np.maximum(data["ep_lengths"].mean(axis=1), 1)
    return data["timesteps"], data["results"].mean(axis=1) / lengths, config


def plot_learning_curves(
    run_dirs: Sequence[str | Path], path: str | Path, names: dict[Path, str] | None = None
) -> None:
    """Each run's evaluation curve, one panel per configuration (:func:`run_groups`: runs that differ only in
    their seed), with the mean over the panel's runs; ``names`` label the runs (default: :func:`run_names`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dirs = [Path(r) for r in run_dirs]
    groups = run_groups(run_dirs)
    names = names or run_names(run_dirs)
    panels: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
    for run_dir in run_dirs:
        if not ((run_dir / "evaluations.npz").exists() or (run_dir / "progress.csv").exists()):
            continue
        steps, reward, config = load_learning_curve(run_dir)
        seed = config.get("seed", (config.get("arguments") or {}).get("seed"))
        config["seed"] = seed
        title = groups[run_dir][0]
        panels.setdefault(title, []).append((f"{names[run_dir]} (seed {config['seed']})", steps, reward))
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    for ax, (title, curves) in zip(axes[0], panels.items(), strict=True):
        for label, steps, reward in curves:
            ax.plot(steps, reward, lw=1, alpha=0.7, marker=".", label=label)
        length = min(len(c[1]) for c in curves)
        if len(curves) > 1 and length > 0:
            mean = np.mean([c[2][:length] for c in curves], axis=0)
            ax.plot(curves[0][1][:length], mean, color="k", lw=2.2, label=f"mean of {len(curves)} runs")
        ax.set_title(title)
        ax.set_xlabel("agent-steps")
        ax.set_ylabel("reward per step per vessel")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_gif(
    policy: Any, scenario: str, seed: int, overrides: dict[str, Any], path: str | Path, every: int = 4, fps: int = 10
) -> None:
    """An animation of a learned policy on one seed (``render_mode="rgb_array"``), a frame every ``every`` decisions."""
    import imageio.v2 as imageio

    from flowcov_env import parallel_env

    env = parallel_env(scenario=scenario, render_mode="rgb_array", **{**overrides, **policy.env_overrides})
    try:
        observations, _ = env.reset(seed=seed)
        policy.reset(seed)
        frames, step = [env.render()], 0
        while env.agents:
            observations, *_ = env.step(policy.act(observations))
            step += 1
            if step % every == 0 or not env.agents:
                frames.append(env.render())
    finally:
        env.close()
    imageio.mimsave(path, frames, duration=1000 / fps, loop=0)


# ---------------------------------------------------------------------------------------- CLI
#: Baselines run by default, in the baseline evaluation's table order.
DEFAULT_BASELINES = ("adaptive", "lloyd_estimate", "lloyd_clairvoyant", "drift", "random")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m training.compare",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("runs", nargs="*", metavar="RUN_DIR", help="run folders written by training.train")
    parser.add_argument("--scenario", default=None, help="evaluation scenario (default: the first run's)")
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=nonnegative_int,
        default=list(range(100, 108)),
        help="evaluation seeds (default 100–107: no training run resets to them)",
    )
    parser.add_argument(
        "--env-kwargs",
        nargs="*",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="scenario overrides for every policy (values by yaml.safe_load)",
    )
    parser.add_argument(
        "--baselines",
        nargs="*",
        default=list(DEFAULT_BASELINES),
        help="baseline names of baselines.episodes.POLICY_FACTORIES (none: --baselines)",
    )
    parser.add_argument(
        "--model",
        nargs="+",
        choices=("final", "best"),
        default=["final"],
        help="model.zip (final) and/or best_model.zip (the best periodic evaluation's model)",
    )
    parser.add_argument("--out", default=None, help="output folder")
    parser.add_argument("--reference-samples", type=positive_int, default=5, help="times at which H_CVT(t) is computed")
    parser.add_argument("--restarts", type=positive_int, default=16, help="random Lloyd restarts per reference")
    parser.add_argument("--iterations", type=positive_int, default=100, help="Lloyd iterations per restart at most")
    parser.add_argument("--cache", default=None, help="folder to keep and reuse the baselines' episode records")
    parser.add_argument(
        "--no-gif",
        dest="gif",
        action="store_false",
        help=f"skip the GIF; it needs imageio ({EVAL_EXTRA_HINT}), without which a run asking for it is refused",
    )
    parser.add_argument("--gif-every", type=positive_int, default=1, help="env steps per GIF frame")
    parser.add_argument(
        "--workers", type=positive_int, default=2, help="worker processes for the baselines and references"
    )
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    return parser


def main(argv: Sequence[str] | None = None) -> Path:
    from baselines.episodes import POLICY_FACTORIES
    from baselines.evaluate import EVALUATION_OVERRIDES, Contender, Evaluation, evaluate
    from baselines.policy import as_factory

    parser = build_parser()
    args = parser.parse_args(argv)
    runs = [Path(r) for r in args.runs]
    try:
        names = run_names(runs)
    except ValueError as error:
        parser.error(str(error))
    if not runs and (args.scenario is None or args.out is None):
        parser.error("without RUN_DIR (baselines only, e.g. to fill --cache) give --scenario and --out")
    if not runs and not args.baselines:
        parser.error("nothing to evaluate: give RUN_DIR or --baselines")
    if len(set(args.seeds)) < len(args.seeds):
        parser.error(f"--seeds: each seed once, got {args.seeds}")
    unknown = [name for name in args.baselines if name not in POLICY_FACTORIES]
    repeated = sorted({name for name in args.baselines if args.baselines.count(name) > 1})
    if unknown or repeated:
        parser.error(f"--baselines: unknown {unknown}, named twice {repeated}; known: {list(POLICY_FACTORIES)}")
    missing = missing_modules(animation=bool(args.gif and runs))
    if missing:
        hint = f"from the eval extra: {EVAL_EXTRA_HINT} or pass --no-gif"
        parser.error(f"the comparison needs {' and '.join(missing)}, {hint}")
    try:
        env_kwargs = parse_key_values(args.env_kwargs)
    except ValueError as error:
        parser.error(f"--env-kwargs: {error}")
    if args.scenario is None:
        with open(runs[0] / "config.yml", encoding="utf-8") as stream:
            config = yaml.safe_load(stream)
        args.scenario = config.get("scenario") or config["arguments"]["scenario"]
    scenario = args.scenario
    overrides = {**EVALUATION_OVERRIDES.get(scenario, {}), **env_kwargs}
    out = Path(args.out) if args.out else runs[0].parent.parent / "compare" / scenario
    # one pooled row per configuration (runs that differ only in their seed), its settings in the label
    run_group = run_groups(runs)
    contenders, learned = [], []
    for which in args.model:
        suffix = "" if which == "final" else f" ({which})"
        for run in runs:
            policy = load_policy(run, which)
            label, settings = run_group[run]
            if policy.name.endswith(run.name):  # "<algo> <folder>": a distinct folder name, the settings
                policy.name = policy.name[: len(policy.name) - len(run.name)] + names[run]
            policy.name += (f" [{settings}]" if settings else "") + suffix
            learned.append(policy)
            contenders.append(
                Contender(policy.name, as_factory(policy, policy.name), policy.env_overrides, label + suffix)
            )
    notes = (
        "Each learned policy runs with its training interface ("
        + "; ".join(f"{p.name}: `{p.env_overrides}`" for p in learned)
        + ")."
    )
    configurations = list(dict.fromkeys(label for label, _ in run_group.values()))
    if len(configurations) > 1:
        notes += (
            " Runs are pooled only with runs of the same configuration (all but the seed): "
            + "; ".join(f"{c}: {sum(1 for g, _ in run_group.values() if g == c)} run(s)" for c in configurations)
            + "."
        )
    groups = {c.name: c.group for c in contenders}

    def write_more(evaluation: Evaluation, folder: Path) -> None:
        """compare.yml, the pooled cost ratio, the learning curves and the GIF, beside the table."""
        with open(folder / "compare.yml", "w", encoding="utf-8") as stream:
            yaml.safe_dump(
                {
                    **vars(args),
                    "scenario": scenario,
                    "overrides": overrides,
                    "runs": [str(r) for r in runs],
                    "configurations": {c: [str(r) for r in runs if run_group[r][0] == c] for c in configurations},
                },
                stream,
                sort_keys=False,
            )
        plot_cost_ratio(
            evaluation.records,
            evaluation.references,
            groups,
            folder / "cost_ratio.png",
            title=f"{scenario}: H(t)/H_CVT(t), mean ± std over seeds {list(args.seeds)}",
        )
        plot_learning_curves(runs, folder / "learning_curves.png", names)
        if args.gif and learned:
            write_gif(
                learned[0], scenario, args.seeds[0], overrides, folder / f"{runs[0].name}.gif", every=args.gif_every
            )

    evaluate(
        scenario,
        list(args.seeds),
        out,
        list(args.baselines),
        overrides,
        args.workers,
        args.reference_samples,
        args.restarts,
        args.iterations,
        frame_every=0,
        animation=False,
        progress=args.progress,
        contenders=contenders,
        cache=Path(args.cache) if args.cache else None,
        title="Learned policies beside the baselines",
        notes=notes,
        extra_outputs=write_more,
    )
    print((out / "results.md").read_text(encoding="utf-8"))
    print(f"written to {out}")
    return out


if __name__ == "__main__":
    main()
