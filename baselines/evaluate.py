"""Evaluate the baselines on a scenario over a set of seeds: table, the paper's figures, an animation.

    python -m baselines.evaluate --scenario default --seeds 6 --out outputs/default
    python -m baselines.evaluate --scenario still_water --seeds 20 --restarts 16 --reference-samples 5 \
        --iterations 100 \
        --policies adaptive,lloyd_estimate,lloyd_clairvoyant,drift,random --out outputs/still_water
    python -m baselines.evaluate --scenario zuo2016 --seeds 1 --restarts 6 --iterations 60 --frame-every 40 \
        --policies adaptive,adaptive_descent,lloyd_clairvoyant,drift --out outputs/zuo2016
    python -m baselines.evaluate --quick --out /tmp/quick          # a few decisions, for tests

Policies (:data:`baselines.episodes.POLICY_FACTORIES`): ``adaptive`` (the paper's controller),
``adaptive_descent`` (the same with the H-descent target instead of the warped centroid; identical in
still water), ``lloyd_estimate``, ``lloyd_clairvoyant``, ``drift``, ``random``.

Writes under ``--out``: ``results.md`` and ``results.csv`` (per policy: mean and 95 % t-interval over seeds
of the final H/H_CVT, its median, the final H/H*, ∫H/H_CVT dt, the time to within 5 % of H_CVT, the
control effort ∫(τ_u/τ_u,max)² + (τ_r/τ_r,max)² dt, the final mean e and |β|, the final error of the
estimated cell masses, and the information used), ``episodes.csv`` (one row per episode), the figures
``fig2_partitions.png``, ``fig4_estimated_density.png``, ``fig5_cell_mass_error.png``,
``fig6_trajectories.png``, ``fig7_e_beta.png``, ``fig8_inputs.png``, ``theta_hat.png``,
``cost_ratio.png`` (H(t)/H_CVT(t) of every policy) and ``episode.gif`` (one episode of the paper's
controller), all for the first seed.

The outputs are written into a staging folder beside ``--out`` (``.<name>.tmp-<pid>``) that then replaces
``--out`` as a whole (:func:`baselines.outputs.staged_folder`): a run killed or failing at any point leaves the
previous run's folder as it was, and a finished one leaves nothing of the previous run (no GIF after
``--no-animation``).
A folder holding anything but a previous run's outputs (no ``results.csv``) is refused as ``--out``. Episode
records kept by ``--cache`` inside ``--out`` are carried over. The GIF needs imageio (the ``eval`` extra); a run
that asks for it without imageio is refused before anything runs (pass ``--no-animation``).

Bad arguments exit with status 2 and a message naming the option. An episode with a NaN or infinite cost,
effort or distance is a failure of its policy, never a number in the table, and makes the CLI exit 1 (as
does a failure of any policy but random); a NaN or infinite H_CVT reference stops the run with status 1.
Worker processes end with the evaluation, killed or not, start from a fork server (safe whatever numba threading
layer ran here before) and a worker stuck on an episode stops the run with an error naming it
(:func:`baselines.workers.worker_pool`).

Definitions (all per episode, then over seeds):

* H_CVT(t): the best centroidal configuration Lloyd's iteration finds for the episode's density and the
  scenario's metric at time t (:mod:`baselines.references`), computed at ``--reference-samples`` times
  and interpolated linearly; H*(t) the cost minimum found by descending H from it (= H_CVT when Euclidean).
* final H/H_CVT at the last decision; ∫H/H_CVT dt in s (an episode at the optimum scores its duration);
  t₅ %: the first time after which H ≤ 1.05·H_CVT holds to the end (not counted if never).
* e: distance of each vessel to its **true** cell centroid (the env's partition), the same for every
  policy; |β|: the policy's own heading error (bearing of its target minus heading in cruise, the
  station-keeping heading error inside the arrival radius), none for drift/random.
* cell-mass error: |M̂_i − M_i| / M_i with M̂_i = ∫_{W_i} φ̂_i over the vessel's true cell W_i.

Scenario overrides for the evaluation runs (:data:`EVALUATION_OVERRIDES`) are printed in the table.

**Scoring any policy.** :func:`score_policies` (Python) and ``--policy NAME=MODULE:ATTRIBUTE`` (CLI) run
other policies beside the baselines on the same seeds and write the same table and figures: a
:class:`~baselines.policy.Policy`, a plain callable from the observation dict to the action dict, or a
batched callable (:class:`~baselines.policy.ArrayPolicy`), with the action interface it needs::

    from baselines.evaluate import score_policies
    score_policies({"mine": lambda obs: {a: np.zeros(2) for a in obs}}, scenario="still_water", seeds=range(100, 108),
                   out="outputs/mine")
    python -m baselines.evaluate --scenario still_water --policies drift,adaptive --policy mine=my_module:make_policy
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import importlib
import json
import math
import os
import pickle
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from baselines.arguments import (
    EVAL_EXTRA_HINT,
    json_object,
    missing_modules,
    nonnegative_int,
    policy_names,
    positive_int,
)
from baselines.outputs import check_replaceable, staged_folder
from baselines.workers import sigterm_as_exit, worker_pool

FloatArray = NDArray[np.float64]

__all__ = [
    "EVALUATION_OVERRIDES",
    "TABLE_COLUMNS",
    "SCORE_BASELINES",
    "Contender",
    "References",
    "main",
    "evaluate",
    "score_policies",
    "Evaluation",
    "collect_records",
    "solve_references",
    "score_records",
    "summarise",
    "NonFiniteResultError",
    "nonfinite_problem",
    "check_references",
]

#: Baselines run beside scored policies by default.
SCORE_BASELINES = ("adaptive", "adaptive_descent", "lloyd_estimate", "lloyd_clairvoyant", "drift", "random")

#: Scenario keys the evaluation changes, and why (:data:`OVERRIDE_REASONS`, shown in the table).
EVALUATION_OVERRIDES: dict[str, dict[str, Any]] = {
    "zuo2016": {"control_period": 1.0, "physics_substeps": 1, "max_cycles": 2000, "vessel": {"d_v": 6700.0}},
}
OVERRIDE_REASONS = {
    "zuo2016": "the preset's 10 s decision period is longer than the hull's yaw time constant (4.2 s) and "
    "1/k₂ = 1.25 s of the paper's gains; the controller needs Δ ≤ 1 s (RK4 step 1 s kept); "
    "2000 decisions = 2000 s. ASV_10M keeps only CyberShip II's linear sway damping (0.86 kg/s at "
    "model scale, d_v/m_v = 0.009/s) and drops its dominant quadratic term (Y_|v|v ≈ −36 kg/m): a "
    "turn at speed then builds a sway lasting ~110 s whose Munk moment m_uv·u·v exceeds the torque "
    "bound, and no controller can steer; d_v = 6700 kg/s is that quadratic term linearised at "
    "|v| = 1 m/s (model scale) and Froude-scaled (×8^2.5)",
}

TABLE_COLUMNS = (
    "policy",
    "n_seeds",
    "final_H_over_HCVT_mean",
    "final_H_over_HCVT_lo",
    "final_H_over_HCVT_hi",
    "final_H_over_HCVT_median",
    "final_H_over_Hstar_mean",
    "integrated_H_over_HCVT_s_mean",
    "integrated_H_over_HCVT_s_lo",
    "integrated_H_over_HCVT_s_hi",
    "t_within_5pct_s_mean",
    "t_within_5pct_s_lo",
    "t_within_5pct_s_hi",
    "t_within_5pct_reached",
    "effort_s_mean",
    "effort_s_lo",
    "effort_s_hi",
    "final_e_m_mean",
    "final_e_m_lo",
    "final_e_m_hi",
    "final_abs_beta_rad_mean",
    "final_abs_beta_rad_lo",
    "final_abs_beta_rad_hi",
    "final_mass_error_pct_mean",
    "final_mass_error_pct_lo",
    "final_mass_error_pct_hi",
    "failures",
    "information",
)

#: Per-episode metrics (:func:`episode_metrics`) that every scored episode must have finite; the others may be
#: NaN by definition (never within 5 %, no heading error, no estimate).
FINITE_METRICS = ("final_ratio", "final_ratio_star", "integrated_ratio", "effort", "final_e")
EPISODE_METRICS = (*FINITE_METRICS, "settle_time", "final_beta", "final_mass_error")


class NonFiniteResultError(ValueError):
    """A reference the table divides by is NaN, infinite or not positive: no score would mean anything."""


def _interval(values: FloatArray) -> tuple[float, float, float]:
    """Mean and 95 % t-interval over seeds (NaNs dropped); (nan, nan, nan) if none."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(values.mean())
    if values.size == 1:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size))
    return mean, mean - half, mean + half


def episode_metrics(
    record: Any, reference_times: FloatArray, reference_costs: FloatArray, refined_final: float
) -> dict[str, float]:
    """The per-episode numbers of the table (see the module docstring)."""
    times, cost = record.times, record.cost
    h_cvt = np.interp(times, reference_times, reference_costs)
    ratio = cost / h_cvt
    inside = ratio <= 1.05
    outside = np.flatnonzero(~inside)
    if inside[-1]:
        settle = float(times[outside[-1] + 1]) if outside.size else float(times[0])
    else:
        settle = math.nan
    beta = record.heading_error[-1]
    return {
        "final_ratio": float(ratio[-1]),
        "final_ratio_star": float(cost[-1] / refined_final),
        "integrated_ratio": float(np.trapezoid(ratio, times)) if len(times) > 1 else 0.0,
        "settle_time": settle,
        "effort": float(np.mean(record.effort)),
        "final_e": float(np.mean(record.true_distance[-1])),
        "final_beta": float(np.mean(np.abs(beta))) if np.all(np.isfinite(beta)) else math.nan,
        "final_mass_error": float(100 * np.mean(np.abs(record.mass_error[-1])))
        if np.all(np.isfinite(record.mass_error[-1]))
        else math.nan,
    }


def summarise(
    metrics: dict[str, list[dict[str, float]]], information: dict[str, str], failures: dict[str, int]
) -> list[dict[str, Any]]:
    """One table row per policy from the per-episode metrics."""
    rows = []
    for policy, episodes in metrics.items():
        row: dict[str, Any] = {"policy": policy, "n_seeds": len(episodes)}

        def column(name: str, episodes: list[dict[str, float]] = episodes) -> FloatArray:
            return np.array([e[name] for e in episodes], dtype=np.float64)

        for key, name in (
            ("final_H_over_HCVT", "final_ratio"),
            ("integrated_H_over_HCVT_s", "integrated_ratio"),
            ("t_within_5pct_s", "settle_time"),
            ("effort_s", "effort"),
            ("final_e_m", "final_e"),
            ("final_abs_beta_rad", "final_beta"),
            ("final_mass_error_pct", "final_mass_error"),
        ):
            mean, lo, hi = _interval(column(name))
            row[f"{key}_mean"], row[f"{key}_lo"], row[f"{key}_hi"] = mean, lo, hi
        final = column("final_ratio")
        final = final[np.isfinite(final)]
        row["final_H_over_HCVT_median"] = float(np.median(final)) if final.size else math.nan
        row["final_H_over_Hstar_mean"] = _interval(column("final_ratio_star"))[0]
        row["t_within_5pct_reached"] = f"{int(np.isfinite(column('settle_time')).sum())}/{len(episodes)}"
        row["failures"] = failures.get(policy, 0)
        row["information"] = information[policy]
        rows.append(row)
    return rows


def _fmt(mean: float, lo: float, hi: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "–"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def write_tables(rows: list[dict[str, Any]], out: Path, header: str) -> None:
    """``results.csv`` (every column of :data:`TABLE_COLUMNS`) and ``results.md``."""
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(TABLE_COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in TABLE_COLUMNS})
    lines = [
        header,
        "",
        "| policy | final H/H_CVT (mean [95 % CI]) | median | final H/H* | ∫H/H_CVT dt (s) | t₅ % (s) | reached | "
        "effort ∫τ² (s) | final e (m) | final abs(β) (rad) | mass error (%) | failures | information |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def triple(key: str, digits: int, r: dict[str, Any] = r) -> str:
            return _fmt(r[f"{key}_mean"], r[f"{key}_lo"], r[f"{key}_hi"], digits)

        def single(key: str, r: dict[str, Any] = r) -> str:
            return _fmt(r[key], math.nan, math.nan, 4)

        lines.append(
            f"| {r['policy']} | {triple('final_H_over_HCVT', 4)} | {single('final_H_over_HCVT_median')} | "
            f"{single('final_H_over_Hstar_mean')} | {triple('integrated_H_over_HCVT_s', 1)} | "
            f"{triple('t_within_5pct_s', 1)} | {r['t_within_5pct_reached']} | {triple('effort_s', 2)} | "
            f"{triple('final_e_m', 3)} | {triple('final_abs_beta_rad', 3)} | {triple('final_mass_error_pct', 2)} | "
            f"{r['failures']} | {r['information']} |"
        )
    (out / "results.md").write_text("\n".join(lines) + "\n")


@dataclass(frozen=True)
class Contender:
    """A policy scored beside the baselines (it runs in this process: it need not be picklable).

    Attributes:
        name: its row in the table.
        factory: makes the policy for an episode's env (``env → Policy``).
        env_overrides: the action and observation interface it needs on top of the scenario's.
        group: rows of one group (e.g. the training seeds of a recipe) are also pooled into one row.
    """

    name: str
    factory: Callable[[Any], Any]
    env_overrides: dict[str, Any] = field(default_factory=dict)
    group: str | None = None


@dataclass
class References:
    """H_CVT(t) of each seed at sample times, and H* at the end: what every episode is divided by."""

    times: dict[int, FloatArray]
    costs: dict[int, FloatArray]
    refined: dict[int, float]
    final: dict[int, Any]  # the reference solved at each seed's last sample time
    solved: dict[str, Any]

    def of(self, seed: int) -> tuple[FloatArray, FloatArray, float]:
        return self.times[seed], self.costs[seed], self.refined[seed]


def collect_records(
    scenario: str,
    overrides: dict[str, Any],
    baselines: Sequence[str],
    seeds: Sequence[int],
    contenders: Sequence[Contender] = (),
    workers: int = 2,
    frame_every: int = 0,
    progress: bool = True,
    cache: Path | None = None,
) -> list[Any]:
    """Every policy's :class:`~baselines.episodes.EpisodeRecord` on every seed: the baselines in ``workers``
    processes (kept in and reused from ``cache`` when given), the contenders here with their interface.
    The first seed's episodes keep the detail the figures need.
    """
    from baselines.episodes import run_episode, single_blas_thread

    single_blas_thread()
    figure_seed = seeds[0]
    jobs = [
        (scenario, overrides, policy, seed, seed == figure_seed, frame_every if policy == "adaptive" else 0)
        for seed in seeds
        for policy in baselines
    ]
    records: list[Any] = []
    todo = []
    for job in jobs:
        cached = _cached(cache, job)
        if cached is not None:
            records.append(cached)
        else:
            todo.append(job)
    bar = tqdm(
        total=len(jobs) + len(seeds) * len(contenders),
        desc=f"{scenario}: episodes",
        disable=not progress,
        unit="ep",
        initial=len(records),
    )
    if todo:
        with worker_pool(workers) as pool:
            futures = {
                pool.submit(run_episode, *job, label=f"episode of {job[2]} on {job[0]!r}, seed {job[3]}"): job
                for job in todo
            }
            for future in pool.as_completed(futures):
                record = future.result()
                _store(cache, futures[future], record)
                records.append(record)
                bar.update()
    for seed in seeds:
        for contender in contenders:
            records.append(
                run_episode(
                    scenario,
                    {**overrides, **contender.env_overrides},
                    contender.factory,
                    seed,
                    seed == figure_seed,
                    label=contender.name,
                )
            )
            bar.update()
    bar.close()
    order = list(baselines) + [c.name for c in contenders]
    records.sort(key=lambda r: (r.seed, order.index(r.policy)))
    return records


def _cache_path(cache: Path | None, job: tuple) -> Path | None:
    if cache is None:
        return None
    key = hashlib.sha1(json.dumps(list(job), sort_keys=True, default=str).encode()).hexdigest()[:16]
    return Path(cache) / f"{job[0]}_{job[2]}_seed{job[3]}_{key}.pkl"


def _cached(cache: Path | None, job: tuple) -> Any:
    path = _cache_path(cache, job)
    if path is None or not path.exists():
        return None
    with open(path, "rb") as stream:
        return pickle.load(stream)


def _store(cache: Path | None, job: tuple, record: Any) -> None:
    path = _cache_path(cache, job)
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".partial")
    with open(temporary, "wb") as stream:
        pickle.dump(record, stream)
    os.replace(temporary, path)


def solve_references(
    records: Sequence[Any],
    scenario: str,
    overrides: dict[str, Any],
    samples: int,
    restarts: int,
    iterations: int,
    workers: int = 2,
    progress: bool = True,
) -> References:
    """H_CVT(t) per seed at ``samples`` times of its episode (shared between seeds where identical), warm-started
    from the final positions of the seed's clairvoyant Lloyd and adaptive episodes, and H* at the end.
    """
    from baselines.episodes import make_env
    from baselines.references import reference_task, solve_reference

    env = make_env(scenario, overrides)
    config, grid = env.config, env.grid
    tasks: dict[str, Any] = {}
    sample_keys: dict[int, list[tuple[float, str]]] = {}
    warm: dict[str, list[FloatArray]] = {}
    for seed in sorted({r.seed for r in records}):
        base = next(r for r in records if r.seed == seed)
        indices = np.unique(np.linspace(0, len(base.times) - 1, max(2, samples)).round().astype(int))
        keys = []
        for index in indices:
            task = reference_task(config, grid, base.density_grid, base.current[index], float(base.times[index]))
            tasks.setdefault(task.key, task)
            keys.append((float(base.times[index]), task.key))
        sample_keys[seed] = keys
        for r in records:
            if r.seed == seed and r.policy in ("lloyd_clairvoyant", "adaptive") and not r.failed:
                warm.setdefault(keys[-1][1], []).append(r.final_positions)
    solved: dict[str, Any] = {}
    bar = tqdm(total=len(tasks), desc=f"{scenario}: H_CVT references", disable=not progress, unit="ref")
    with worker_pool(workers) as pool:
        futures = {}
        for key, task in tasks.items():
            starts = np.stack(warm[key]) if key in warm else None
            label = f"H_CVT reference of {scenario!r} at t = {task.t:g} s"
            futures[pool.submit(solve_reference, task, restarts, iterations, starts, 0, True, label=label)] = key
        for future in pool.as_completed(futures):
            solved[futures[future]] = future.result()
            bar.update()
    bar.close()
    return References(
        times={seed: np.array([t for t, _ in keys]) for seed, keys in sample_keys.items()},
        costs={seed: np.array([solved[k].cost for _, k in keys]) for seed, keys in sample_keys.items()},
        refined={seed: solved[keys[-1][1]].refined_cost for seed, keys in sample_keys.items()},
        final={seed: solved[keys[-1][1]] for seed, keys in sample_keys.items()},
        solved=solved,
    )


def nonfinite_problem(record: Any) -> str:
    """Why an episode's numbers cannot be scored, ``""`` if they can: a NaN or infinite time, cost H, effort or
    distance to the centroid anywhere in the record.
    """
    for name in ("times", "cost", "effort", "true_distance"):
        values = np.asarray(getattr(record, name), dtype=np.float64)
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        if bad:
            return f"non-finite result: {bad} of the {np.size(values)} values of {name} are NaN or infinite"
    return ""


def check_references(references: References) -> None:
    """Refuse references that every score would be divided by when they are not finite and positive.

    Raises:
        NonFiniteResultError: naming the seed.
    """
    for seed in references.times:
        times, costs, refined = references.of(seed)
        values = np.append(np.asarray(costs, dtype=np.float64), refined)
        if not (np.all(np.isfinite(values)) and np.all(values > 0) and np.all(np.isfinite(times))):
            raise NonFiniteResultError(
                f"the H_CVT reference of seed {seed} is not a finite positive number (H_CVT(t) = {costs.tolist()}, "
                f"H* = {refined}): the scenario's density, current or metric give no finite coverage cost"
            )


def score_records(
    records: Sequence[Any], references: References, groups: dict[str, str] | None = None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Table rows (one per policy, then one pooled row per group of several policies) and episode rows.

    An episode with a non-finite number (:func:`nonfinite_problem`, or a non-finite metric of
    :data:`FINITE_METRICS`) is a failure: counted in ``failures``, its metrics left out of every column,
    ``nonfinite`` set in its episode row.

    Raises:
        NonFiniteResultError: a reference is not finite and positive (:func:`check_references`).
    """
    check_references(references)
    groups = groups or {}
    metrics: dict[str, list[dict[str, float]]] = {}
    information: dict[str, str] = {}
    failures: dict[str, int] = {}
    episode_rows = []
    members = {g: [p for p, h in groups.items() if h == g] for g in set(groups.values())}
    for r in records:
        problem = nonfinite_problem(r)
        m = {key: math.nan for key in EPISODE_METRICS}
        if not problem:
            m = episode_metrics(r, *references.of(r.seed))
            bad = [key for key in FINITE_METRICS if not math.isfinite(m[key])]
            if bad:
                problem = f"non-finite result: {', '.join(f'{key} = {m[key]}' for key in bad)}"
                m = {key: math.nan for key in EPISODE_METRICS}
        failed = bool(r.failed or problem)
        names = [r.policy]
        if r.policy in groups and len(members[groups[r.policy]]) > 1:
            names.append(f"{groups[r.policy]}, all {len(members[groups[r.policy]])} runs")
        for name in names:
            metrics.setdefault(name, []).append(m)
            information[name] = r.information
            failures[name] = failures.get(name, 0) + int(failed)
        episode_rows.append(
            {
                "policy": r.policy,
                "seed": r.seed,
                **m,
                "failed": failed,
                "failure": "; ".join(text for text in (r.failure, problem) if text),
                "nonfinite": bool(problem),
                "wall_time_s": r.wall_time,
                "theta_hat_max_abs": float(np.nanmax(np.abs(r.theta_hat)))
                if r.theta_hat is not None and np.any(np.isfinite(r.theta_hat))
                else math.nan,
            }
        )
    return summarise(metrics, information, failures), episode_rows


def write_outputs(
    rows: list[dict[str, Any]],
    episode_rows: list[dict[str, Any]],
    records: Sequence[Any],
    references: References,
    out: Path,
    header: str,
    animation: bool = True,
    cache: Path | None = None,
    extra: Callable[[Path], None] | None = None,
) -> None:
    """``results.md``/``results.csv``, ``episodes.csv``, ``references.json`` and the first seed's figures, then
    whatever ``extra(folder)`` writes, all into a staging folder swapped in as ``out``
    (:func:`~baselines.outputs.staged_folder`).
    """
    from baselines import figures

    with staged_folder(out, cache) as folder:
        write_tables(rows, folder, header)
        with open(folder / "episodes.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(episode_rows[0]))
            writer.writeheader()
            writer.writerows(episode_rows)
        (folder / "references.json").write_text(
            json.dumps(
                {
                    key: {
                        "t": res.t,
                        "H_CVT": res.cost,
                        "H_star": res.refined_cost,
                        "positions": res.positions.tolist(),
                    }
                    for key, res in references.solved.items()
                },
                indent=1,
                allow_nan=False,
            )
        )
        figure_seed = records[0].seed
        times, costs, _ = references.of(figure_seed)
        figures.write_all([r for r in records if r.seed == figure_seed], times, costs, folder, animation=animation)
        if extra is not None:
            extra(folder)


def _header(
    title: str,
    scenario: str,
    seeds: Sequence[int],
    overrides: dict[str, Any],
    references: References,
    restarts: int,
    seconds: float,
    workers: int,
) -> str:
    from baselines.episodes import make_env

    config = make_env(scenario, overrides).config
    first = seeds[0]
    final = references.final[first]
    side = max(config.region[1] - config.region[0], config.region[3] - config.region[2])
    km_unit = (side / 10.0) ** 3  # H of a region of side 10 "km" units, see the model notes
    return "\n".join(
        [
            f"# {title} on `{scenario}`",
            "",
            f"{len(seeds)} seeds ({', '.join(map(str, seeds)) if len(seeds) <= 12 else f'{seeds[0]}–{seeds[-1]}'}), "
            f"{config.max_cycles} control periods of {config.control_period:g} s ({config.episode_duration:g} s), "
            f"{config.physics_substeps} RK4 substeps, metric `{config.metric.kind}` (U = {config.metric.speed:g} m/s), "
            f"grid {config.grid_cells}², n = {config.n_vessels}.",
            f"Scenario overrides in these runs: `{json.dumps(overrides)}`"
            + (f" ({OVERRIDE_REASONS[scenario]})." if scenario in OVERRIDE_REASONS and overrides else "."),
            f"H_CVT at the end (seed {first}): {final.cost:.6g} (= {final.cost / km_unit:.3f} in units of "
            f"(side/10)³·mass); H* (H descended from it): {final.refined_cost:.6g} (H*/H_CVT = "
            f"{final.refined_cost / final.cost:.4f}); {restarts} random restarts + warm starts, "
            f"{len(references.times[first])} reference times.",
            f"Intervals: 95 % Student t over seeds (pooled rows: over runs × seeds). Wall time: {seconds:.0f} s on "
            f"{workers} workers.",
        ]
    )


@dataclass
class Evaluation:
    """What :func:`evaluate` produced: the table rows, every episode's record, the references and the episode rows
    (``episodes.csv``).
    """

    rows: list[dict[str, Any]]
    records: list[Any]
    references: References
    episode_rows: list[dict[str, Any]] = field(default_factory=list)

    @property
    def nonfinite(self) -> list[dict[str, Any]]:
        """The episode rows of episodes whose numbers were not finite (failures of any policy, random included)."""
        return [row for row in self.episode_rows if row["nonfinite"]]


def evaluate(
    scenario: str,
    seeds: list[int],
    out: Path,
    policies: list[str],
    overrides: dict[str, Any],
    workers: int,
    reference_samples: int,
    restarts: int,
    iterations: int,
    frame_every: int,
    animation: bool = True,
    progress: bool = True,
    contenders: Sequence[Contender] = (),
    cache: Path | None = None,
    title: str = "Baselines",
    notes: str = "",
    extra_outputs: Callable[[Evaluation, Path], None] | None = None,
) -> Evaluation:
    """Run every policy on every seed, score them against the references and write the outputs.

    ``policies`` are baseline names; ``contenders`` any other policies (:func:`score_policies`); ``notes``
    are added to the table's header; ``extra_outputs(evaluation, folder)`` writes more files beside the table
    (``out`` is replaced as a whole when everything is written: :func:`~baselines.outputs.staged_folder`).

    Raises:
        ImportError: ``animation`` without imageio (the eval extra), before anything runs.
        FileExistsError: ``out`` holds something else than a previous run's outputs
            (:func:`~baselines.outputs.check_replaceable`).
        NonFiniteResultError: a reference is NaN, infinite or not positive; ``out`` is left as it was.
    """
    missing = missing_modules(animation)
    if missing:
        raise ImportError(f"the evaluation needs {missing} ({EVAL_EXTRA_HINT})")
    if not policies and not contenders:
        raise ValueError("no policy to evaluate")
    if not seeds:
        raise ValueError("no seed to evaluate")
    check_replaceable(out, cache)
    out.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    records = collect_records(scenario, overrides, policies, seeds, contenders, workers, frame_every, progress, cache)
    references = solve_references(
        records, scenario, overrides, reference_samples, restarts, iterations, workers, progress
    )
    groups = {c.name: c.group for c in contenders if c.group}
    rows, episode_rows = score_records(records, references, groups)
    header = _header(title, scenario, seeds, overrides, references, restarts, time.perf_counter() - started, workers)
    evaluation = Evaluation(rows, records, references, episode_rows)
    write_outputs(
        rows,
        episode_rows,
        records,
        references,
        out,
        header + (f"\n{notes}" if notes else ""),
        animation,
        cache,
        None if extra_outputs is None else lambda folder: extra_outputs(evaluation, folder),
    )
    return evaluation


def score_policies(
    policies: Mapping[str, Any],
    scenario: str = "default",
    seeds: Sequence[int] = tuple(range(100, 108)),
    out: str | Path = "outputs/scores",
    baselines: Sequence[str] = SCORE_BASELINES,
    overrides: dict[str, Any] | None = None,
    env_overrides: Mapping[str, dict[str, Any]] | None = None,
    groups: Mapping[str, str] | None = None,
    workers: int = 2,
    reference_samples: int = 9,
    restarts: int = 16,
    iterations: int = 100,
    progress: bool = True,
    cache: str | Path | None = None,
) -> Evaluation:
    """Score any policies beside the baselines on the same seeds; writes the table and figures of
    :func:`evaluate` into ``out`` and returns them (``.rows`` is the table).

    Args:
        policies: name → a :class:`~baselines.policy.Policy`, a plain callable from the observation dict to
            the action dict, an :class:`~baselines.policy.ArrayPolicy`, or a factory ``env → one of these``
            marked by :func:`~baselines.policy.policy_factory`.
        scenario, seeds, overrides: the episodes (``overrides`` on top of :data:`EVALUATION_OVERRIDES`).
        env_overrides: per policy, the interface it needs (``action_mode`` ...); a policy's own
            ``env_overrides`` attribute is used when absent.
        groups: name → group label; a group of several policies also gets one pooled row.
        baselines: the baselines to run beside them (names of ``baselines.episodes.POLICY_FACTORIES``).
        out: the output folder.
        workers: processes for the baselines' episodes and the references.
        reference_samples, restarts, iterations: the H_CVT(t) references, as in :func:`evaluate`.
        progress: show progress bars.
        cache: a folder to keep and reuse the baselines' episodes in.
    """
    from baselines.policy import as_factory

    overrides = {**EVALUATION_OVERRIDES.get(scenario, {}), **(overrides or {})}
    env_overrides, groups = dict(env_overrides or {}), dict(groups or {})
    contenders = []
    for name, policy in policies.items():
        interface = env_overrides.get(name, getattr(policy, "env_overrides", {}))
        contenders.append(Contender(name, as_factory(policy, name), dict(interface), groups.get(name)))
    return evaluate(
        scenario,
        list(seeds),
        Path(out),
        list(baselines),
        overrides,
        workers,
        reference_samples,
        restarts,
        iterations,
        frame_every=0,
        animation=False,
        progress=progress,
        contenders=contenders,
        cache=Path(cache) if cache else None,
        title="Policies beside the baselines",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="default", help="a flowcov_env preset (default: default)")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: outputs/<scenario>), replaced as a whole when the run has written everything",
    )
    parser.add_argument("--seeds", type=positive_int, default=6, help="number of seeds (default 6)")
    parser.add_argument("--first-seed", type=nonnegative_int, default=0, help="first seed (default 0); figures use it")
    parser.add_argument(
        "--policies",
        type=policy_names,
        default="adaptive,adaptive_descent,lloyd_estimate,lloyd_clairvoyant,drift,random",
        help="comma-separated policies, each once",
    )
    parser.add_argument("--max-cycles", type=positive_int, default=None, help="override the episode length (decisions)")
    parser.add_argument(
        "--override",
        type=json_object,
        default={},
        help="JSON object of extra scenario overrides, e.g. '{\"grid_cells\": 48}' (finite numbers only)",
    )
    parser.add_argument(
        "--workers", type=positive_int, default=min(2, os.cpu_count() or 1), help="worker processes (default 2)"
    )
    parser.add_argument("--reference-samples", type=positive_int, default=9, help="times at which H_CVT(t) is computed")
    parser.add_argument(
        "--restarts", type=positive_int, default=16, help="random Lloyd restarts per reference (plus warm starts)"
    )
    parser.add_argument("--iterations", type=positive_int, default=100, help="Lloyd iterations per restart at most")
    parser.add_argument("--frame-every", type=positive_int, default=None, help="decisions between animation frames")
    parser.add_argument(
        "--no-animation",
        action="store_true",
        help="skip the GIF. The GIF needs imageio (the eval extra: " + EVAL_EXTRA_HINT + "); without it a run "
        "that asks for the GIF is refused before anything runs",
    )
    parser.add_argument("--quick", action="store_true", help="a few decisions, 2 seeds, tiny references (tests)")
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="NAME=MODULE:ATTRIBUTE",
        help="score another policy beside the baselines (repeatable): ATTRIBUTE is called with the "
        "episode's env and returns a Policy or a callable observations → actions; its "
        "env_overrides attribute, if any, sets the interface it needs",
    )
    parser.add_argument("--cache", type=Path, default=None, help="folder to keep and reuse the baselines' episodes")
    return parser


def main(argv: list[str] | None = None) -> int:
    """The CLI; returns 0, or 1 when a policy other than random failed or any episode was not finite.

    Bad arguments exit with status 2 and a message naming the option (argparse).
    """
    parser = build_parser()
    args = parser.parse_args(argv)

    from flowcov_env import SCENARIOS

    if args.scenario not in SCENARIOS:
        parser.error(f"unknown scenario {args.scenario!r}; known: {sorted(SCENARIOS)}")
    missing = missing_modules(animation=not args.no_animation)
    if missing:
        hint = f"from the eval extra: {EVAL_EXTRA_HINT} or pass --no-animation"
        parser.error(f"the evaluation needs {' and '.join(missing)}, {hint}")
    policies = args.policies
    overrides = dict(EVALUATION_OVERRIDES.get(args.scenario, {}))
    overrides.update(args.override)
    seeds, samples, restarts, iterations = args.seeds, args.reference_samples, args.restarts, args.iterations
    if args.quick:
        overrides["max_cycles"] = 30
        seeds, samples, restarts, iterations = min(seeds, 2), 2, 2, 15
    if args.max_cycles is not None:
        overrides["max_cycles"] = args.max_cycles
    try:
        cycles = SCENARIOS[args.scenario]().replace(**overrides).max_cycles
    except (TypeError, ValueError) as error:
        parser.error(f"--override: {error}")
    frame_every = args.frame_every or max(1, cycles // 60)
    out = args.out or Path("outputs") / args.scenario
    try:
        check_replaceable(out, args.cache)
    except FileExistsError as error:
        parser.error(f"--out: {error}")
    contenders = []
    for spec in args.policy:
        name, _, target = spec.partition("=")
        module, _, attribute = target.partition(":")
        if not (name and module and attribute):
            parser.error(f"--policy must be NAME=MODULE:ATTRIBUTE, got {spec!r}")
        if name in policies or name in [c.name for c in contenders]:
            parser.error(f"--policy {name}: the name is taken by another policy")
        try:
            factory = getattr(importlib.import_module(module), attribute)
        except (ImportError, AttributeError) as error:
            parser.error(f"--policy {name}: cannot import {target!r}: {error}")
        from baselines.policy import as_policy

        contenders.append(
            Contender(
                name, lambda env, f=factory, n=name: as_policy(f(env), n), dict(getattr(factory, "env_overrides", {}))
            )
        )
    with sigterm_as_exit():
        try:
            evaluation = evaluate(
                args.scenario,
                list(range(args.first_seed, args.first_seed + seeds)),
                out,
                policies,
                overrides,
                args.workers,
                samples,
                restarts,
                iterations,
                frame_every,
                animation=not args.no_animation,
                contenders=contenders,
                cache=args.cache,
                title="Policies beside the baselines" if contenders else "Baselines",
            )
        except NonFiniteResultError as error:
            print(f"error: {error}; {out} left as it was", file=sys.stderr)
            return 1
    print((out / "results.md").read_text())
    for row in evaluation.nonfinite:
        print(f"error: {row['policy']}, seed {row['seed']}: {row['failure']}", file=sys.stderr)
    failed = sum(r["failures"] for r in evaluation.rows if r["policy"] != "random")
    return 1 if failed or evaluation.nonfinite else 0


if __name__ == "__main__":
    sys.exit(main())
