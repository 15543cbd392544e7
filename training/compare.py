"""Evaluate trained runs beside the baselines on the same scenario and seeds.

Usage::

    python -m training.compare logs/ppo/still_water_1 logs/ppo/still_water_2 --scenario still_water --seeds 0 1 2 3 4
    python -m training.compare logs/ppo/default_* --scenario default --seeds 0 1 2 --out results/default
    python -m training.compare RUN --scenario default --baselines drift random --env-kwargs max_cycles=100
    python -m training.compare RUN ... --model final best       # both model.zip and best_model.zip of each run
    python -m training.compare --scenario default --seeds 0 1 2 --out /tmp/x --cache outputs/cache  # baselines only,
                                                                 # kept for later calls with the same --cache

Writes into ``--out`` (default ``<log folder of the first run>/compare/<scenario>``):

* ``results.md`` and ``results.csv``: **the baseline evaluation's table** (``baselines.evaluate.write_tables``:
  final H/H_CVT with its 95 % interval, median, H/H*, ∫H/H_CVT dt, t₅ %, effort, e, |β|, mass error, failures,
  information), one row per policy and one pooled row per recipe when several runs (seeds) of it are given;
* ``cost_ratio.png``: H(t)/H_CVT(t), mean ± std over the seeds, learned and model-based policies together;
* ``learning_curves.png``: each run's EvalCallback curve (``evaluations.npz``: mean reward per decision and
  vessel, i.e. −H/H_ref minus any boundary penalty for the team reward) against agent-steps;
* ``<run>.gif``: the first run's learned policy on the first seed (``render_mode="rgb_array"``, imageio);
* ``compare.yml``: the arguments and the overrides used.

Every episode is run by the baselines' own runner (``baselines.episodes.run_episode``) and scored by
``baselines.evaluate.episode_metrics`` against the same H_CVT(t) references (``baselines.references``), so the
numbers are comparable with ``python -m baselines.evaluate``'s. A learned policy (``training.policies.SB3Policy``)
runs in the scenario with its own action interface (``SB3Policy.env_overrides``, e.g. ``action_mode="velocity"``);
the baselines run with the scenario's thrust interface. Physics, current, density, cost and seeds are shared.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from training.policies import SB3Policy
from training.train import parse_key_values

__all__ = ["run_records", "references", "score", "plot_cost_ratio", "plot_learning_curves", "write_gif", "main"]


def _factory(policy: SB3Policy):
    def make(env: Any) -> SB3Policy:
        policy.check_env(env)
        return policy

    return make


def _run_group(run_dir: Path) -> str:
    with open(run_dir / "config.yml", encoding="utf-8") as stream:
        config = yaml.safe_load(stream)
    return f"{config['algo']} ({config['scenario']})"


def _cached_baseline(cache: Path | None, scenario: str, overrides: dict[str, Any], name: str, seed: int) -> Any:
    """A baseline's episode record, from ``cache`` if it holds the same (scenario, overrides, policy, seed)."""
    from baselines import episodes

    if cache is None:
        return episodes.run_episode(scenario, overrides, name, seed)
    key = hashlib.sha1(json.dumps([scenario, overrides, name, seed], sort_keys=True, default=str).encode()).hexdigest()[:16]
    path = cache / f"{scenario}_{name}_seed{seed}_{key}.pkl"
    if path.exists():
        with open(path, "rb") as stream:
            return pickle.load(stream)
    record = episodes.run_episode(scenario, overrides, name, seed)
    cache.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as stream:
        pickle.dump(record, stream)
    return record


def run_records(scenario: str, overrides: dict[str, Any], baselines: Sequence[str],
                learned: Sequence[tuple[str, SB3Policy]], seeds: Sequence[int], progress: bool = True,
                cache: Path | None = None) -> list[Any]:
    """:class:`baselines.episodes.EpisodeRecord` of every policy on every seed, by the baselines' own episode runner.

    A learned policy is registered under its name in ``baselines.episodes.POLICY_FACTORIES`` for the call and
    runs with ``overrides`` plus its :attr:`SB3Policy.env_overrides` (its action interface). Baseline records
    are kept in (and reused from) ``cache`` when given: they depend only on scenario, overrides and seed.
    """
    from tqdm import tqdm

    from baselines import episodes

    unknown = [n for n in baselines if n not in episodes.POLICY_FACTORIES]
    if unknown:
        raise ValueError(f"unknown baselines {unknown}; known: {list(episodes.POLICY_FACTORIES)}")
    clash = [name for name, _ in learned if name in episodes.POLICY_FACTORIES]
    if clash:
        raise ValueError(f"learned policy names {clash} clash with the baselines'")
    records = []
    bar = tqdm(total=len(seeds) * (len(baselines) + len(learned)), desc=f"{scenario}: episodes", unit="ep",
               disable=not progress)
    try:
        for name, policy in learned:
            episodes.POLICY_FACTORIES[name] = _factory(policy)
        for seed in seeds:
            for name in baselines:
                records.append(_cached_baseline(cache, scenario, overrides, name, seed))
                bar.update()
            for name, policy in learned:
                records.append(episodes.run_episode(scenario, {**overrides, **policy.env_overrides}, name, seed))
                bar.update()
    finally:
        for name, _ in learned:
            episodes.POLICY_FACTORIES.pop(name, None)
        bar.close()
    return records


def references(records: Sequence[Any], scenario: str, overrides: dict[str, Any], samples: int, restarts: int,
               iterations: int, progress: bool = True) -> dict[int, tuple[np.ndarray, np.ndarray, float]]:
    """Per seed: (reference times, H_CVT at them, H* at the end), as :func:`baselines.evaluate.evaluate` computes them."""
    from tqdm import tqdm

    from baselines.episodes import make_env
    from baselines.references import reference_task, solve_reference

    env = make_env(scenario, overrides)
    config, grid = env.config, env.grid
    env.close()
    tasks: dict[str, Any] = {}
    keys: dict[int, list[tuple[float, str]]] = {}
    warm: dict[str, list[np.ndarray]] = {}
    for seed in sorted({r.seed for r in records}):
        base = next(r for r in records if r.seed == seed)
        indices = np.unique(np.linspace(0, len(base.times) - 1, max(2, samples)).round().astype(int))
        keys[seed] = []
        for index in indices:
            task = reference_task(config, grid, base.density_grid, base.current[index], float(base.times[index]))
            tasks.setdefault(task.key, task)
            keys[seed].append((float(base.times[index]), task.key))
        for r in records:
            if r.seed == seed and r.policy in ("lloyd_clairvoyant", "adaptive") and not r.failed:
                warm.setdefault(keys[seed][-1][1], []).append(r.final_positions)
    solved = {}
    for key, task in tqdm(tasks.items(), desc=f"{scenario}: H_CVT references", unit="ref", disable=not progress):
        solved[key] = solve_reference(task, restarts, iterations, np.stack(warm[key]) if key in warm else None, 0, True)
    return {seed: (np.array([t for t, _ in ks]), np.array([solved[k].cost for _, k in ks]), solved[ks[-1][1]].refined_cost)
            for seed, ks in keys.items()}


def score(records: Sequence[Any], refs: dict[int, tuple[np.ndarray, np.ndarray, float]],
          groups: dict[str, str]) -> list[dict[str, Any]]:
    """Table rows (:func:`baselines.evaluate.summarise`), plus one pooled row per group of several runs."""
    from baselines.evaluate import episode_metrics, summarise

    metrics: dict[str, list[dict[str, float]]] = {}
    information: dict[str, str] = {}
    failures: dict[str, int] = {}
    pooled: dict[str, list[Any]] = {}
    for r in records:
        members = [p for p, g in groups.items() if g == groups.get(r.policy)]
        if r.policy in groups and len(members) > 1:
            pooled.setdefault(f"{groups[r.policy]}, all {len(members)} runs", []).append(r)
    for name, r in [(r.policy, r) for r in records] + [(n, r) for n, rs in pooled.items() for r in rs]:
        times, costs, refined = refs[r.seed]
        metrics.setdefault(name, []).append(episode_metrics(r, times, costs, refined))
        information[name] = r.information
        failures[name] = failures.get(name, 0) + int(r.failed)
    return summarise(metrics, information, failures)


# ---------------------------------------------------------------------------------------- outputs
def plot_cost_ratio(records: Sequence[Any], refs: dict[int, tuple[np.ndarray, np.ndarray, float]],
                    groups: dict[str, str], path: str | Path, title: str = "") -> None:
    """H(t)/H_CVT(t), mean over seeds (band ± std), one line per policy; a group of several runs drawn thick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratios: dict[str, list[np.ndarray]] = {}
    times: dict[str, np.ndarray] = {}
    for r in records:
        ref_t, ref_h, _ = refs[r.seed]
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
        line, = ax.plot(t, mean, lw=2.4 if name in multi else 1.5, label=f"{name} (all runs)" if name in multi else name)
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
    """(agent-steps, mean reward per decision at each evaluation, config) of a run's ``evaluations.npz``."""
    run_dir = Path(run_dir)
    with open(run_dir / "config.yml", encoding="utf-8") as stream:
        config = yaml.safe_load(stream)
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
        if not (run_dir / "evaluations.npz").exists():
            continue
        steps, reward, config = load_learning_curve(run_dir)
        env = config.get("env_config", {})
        title = f"{config['algo']} on {config['scenario']} (reward {env.get('reward', '?')})"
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
        ax.set_ylabel("eval reward per decision per vessel")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_gif(policy: SB3Policy, scenario: str, seed: int, overrides: dict[str, Any], path: str | Path,
              every: int = 4, fps: int = 10) -> None:
    """An animation of a learned policy on one seed (``render_mode="rgb_array"``), a frame every ``every`` decisions."""
    import imageio.v2 as imageio

    env = policy.make_env(scenario, render_mode="rgb_array", **overrides)
    policy.check_env(env)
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
    parser = argparse.ArgumentParser(prog="python -m training.compare", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="*", metavar="RUN_DIR", help="run folders written by training.train")
    parser.add_argument("--scenario", default=None, help="evaluation scenario (default: the first run's)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                        help="scenario overrides for every policy (values by yaml.safe_load)")
    parser.add_argument("--baselines", nargs="*", default=list(DEFAULT_BASELINES),
                        help="baseline names of baselines.episodes.POLICY_FACTORIES (none: --baselines)")
    parser.add_argument("--model", nargs="+", choices=("final", "best"), default=["final"],
                        help="model.zip (final) and/or best_model.zip (the EvalCallback's pick on the eval seeds)")
    parser.add_argument("--out", default=None, help="output folder")
    parser.add_argument("--reference-samples", type=int, default=5, help="times at which H_CVT(t) is computed")
    parser.add_argument("--restarts", type=int, default=16, help="random Lloyd restarts per reference")
    parser.add_argument("--iterations", type=int, default=100, help="Lloyd iterations per restart at most")
    parser.add_argument("--cache", default=None, help="folder to keep and reuse the baselines' episode records")
    parser.add_argument("--no-gif", dest="gif", action="store_false")
    parser.add_argument("--gif-every", type=int, default=4, help="decisions per GIF frame")
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    return parser


def main(argv: Sequence[str] | None = None) -> Path:
    from baselines.episodes import single_blas_thread
    from baselines.evaluate import EVALUATION_OVERRIDES, write_tables

    args = build_parser().parse_args(argv)
    single_blas_thread()  # the episodes run in this process: small matrices, and BLAS threads only contend
    runs = [Path(r) for r in args.runs]
    if not runs and (args.scenario is None or args.out is None):
        raise SystemExit("without RUN_DIR (baselines only, e.g. to fill --cache) give --scenario and --out")
    if args.scenario is None:
        with open(runs[0] / "config.yml", encoding="utf-8") as stream:
            args.scenario = yaml.safe_load(stream)["scenario"]
    scenario = args.scenario
    overrides = {**EVALUATION_OVERRIDES.get(scenario, {}), **parse_key_values(args.env_kwargs)}
    out = Path(args.out) if args.out else runs[0].parent.parent / "compare" / scenario
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.yml", "w", encoding="utf-8") as stream:
        yaml.safe_dump({**vars(args), "scenario": scenario, "overrides": overrides, "runs": [str(r) for r in runs]},
                       stream, sort_keys=False)

    learned, groups = [], {}
    for which in args.model:
        suffix = "" if which == "final" else f" ({which})"
        for run in runs:
            policy = SB3Policy.load(run, which=which)
            policy.name += suffix
            learned.append((policy.name, policy))
            groups[policy.name] = _run_group(run) + suffix
    records = run_records(scenario, overrides, args.baselines, learned, args.seeds, args.progress,
                          Path(args.cache) if args.cache else None)
    refs = references(records, scenario, overrides, args.reference_samples, args.restarts, args.iterations, args.progress)
    rows = score(records, refs, groups)
    header = "\n".join([
        f"# Learned policies beside the baselines on `{scenario}`",
        "",
        f"Seeds {list(args.seeds)}; scenario overrides for every policy `{overrides}`; each learned policy also runs "
        "with its training action interface (" + "; ".join(f"{n}: `{p.env_overrides}`" for n, p in learned) + ").",
        f"H_CVT(t) at {args.reference_samples} times per seed ({args.restarts} Lloyd restarts + warm starts), as in "
        "`python -m baselines.evaluate`; intervals: 95 % Student t over seeds (pooled rows: over runs × seeds).",
    ])
    write_tables(rows, out, header)
    plot_cost_ratio(records, refs, groups, out / "cost_ratio.png",
                    title=f"{scenario}: H(t)/H_CVT(t), mean ± std over seeds {list(args.seeds)}")
    plot_learning_curves(runs, out / "learning_curves.png")
    if args.gif and learned:
        write_gif(learned[0][1], scenario, args.seeds[0], overrides, out / f"{runs[0].name}.gif", every=args.gif_every)
    print((out / "results.md").read_text(encoding="utf-8"))
    print(f"written to {out}")
    return out


if __name__ == "__main__":
    main()
