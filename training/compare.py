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
  information), one row per policy and one pooled row per recipe when several runs (seeds) of it are given;
* ``cost_ratio.png``: H(t)/H_CVT(t), mean ± std over the seeds, learned and model-based policies together;
* ``learning_curves.png``: each run's curve against agent-steps: the periodic evaluations of a
  ``training.train`` run (``evaluations.npz``: mean team reward per step and vessel, −H/H_ref minus the boundary
  penalty, deterministic policy), the rollouts of a ``training.torch_ppo`` run (``progress.csv``);
* ``<run>.gif``: the first run's learned policy on the first seed (``render_mode="rgb_array"``, imageio);
* ``compare.yml``: the arguments and the overrides used.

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

__all__ = ["load_policy", "plot_cost_ratio", "plot_learning_curves", "write_gif", "main"]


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


def _run_group(run_dir: Path) -> str:
    with open(run_dir / "config.yml", encoding="utf-8") as stream:
        config = yaml.safe_load(stream)
    scenario = config.get("scenario") or config["arguments"]["scenario"]
    critic = (config.get("arguments") or {}).get("critic")
    return f"{config['algo']}{f' {critic} critic' if critic == 'state' else ''} ({scenario})"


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


def plot_learning_curves(run_dirs: Sequence[str | Path], path: str | Path) -> None:
    """Each run's evaluation curve, one panel per (algo, training scenario, reward), with the mean over runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
    for run_dir in map(Path, run_dirs):
        if not ((run_dir / "evaluations.npz").exists() or (run_dir / "progress.csv").exists()):
            continue
        steps, reward, config = load_learning_curve(run_dir)
        seed = config.get("seed", (config.get("arguments") or {}).get("seed"))
        config["seed"] = seed
        title = _run_group(run_dir)
        panels.setdefault(title, []).append((f"{run_dir.name} (seed {config['seed']})", steps, reward))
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
    contenders, learned = [], []
    for which in args.model:
        suffix = "" if which == "final" else f" ({which})"
        for run in runs:
            policy = load_policy(run, which)
            policy.name += suffix
            learned.append(policy)
            contenders.append(
                Contender(policy.name, as_factory(policy, policy.name), policy.env_overrides, _run_group(run) + suffix)
            )
    notes = (
        "Each learned policy runs with its training interface ("
        + "; ".join(f"{p.name}: `{p.env_overrides}`" for p in learned)
        + ")."
    )
    groups = {c.name: c.group for c in contenders}

    def write_more(evaluation: Evaluation, folder: Path) -> None:
        """compare.yml, the pooled cost ratio, the learning curves and the GIF, beside the table."""
        with open(folder / "compare.yml", "w", encoding="utf-8") as stream:
            yaml.safe_dump(
                {**vars(args), "scenario": scenario, "overrides": overrides, "runs": [str(r) for r in runs]},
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
        plot_learning_curves(runs, folder / "learning_curves.png")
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
