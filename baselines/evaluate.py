"""Evaluate the baselines on a scenario over a set of seeds: table, the paper's figures, an animation.

    python -m baselines.evaluate --scenario default --seeds 6 --out outputs/default
    python -m baselines.evaluate --scenario still_water --seeds 20 --restarts 16 --reference-samples 5 --iterations 100 \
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
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["EVALUATION_OVERRIDES", "TABLE_COLUMNS", "main", "evaluate", "summarise"]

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
    "policy", "n_seeds", "final_H_over_HCVT_mean", "final_H_over_HCVT_lo", "final_H_over_HCVT_hi",
    "final_H_over_HCVT_median", "final_H_over_Hstar_mean", "integrated_H_over_HCVT_s_mean",
    "integrated_H_over_HCVT_s_lo", "integrated_H_over_HCVT_s_hi", "t_within_5pct_s_mean", "t_within_5pct_s_lo",
    "t_within_5pct_s_hi", "t_within_5pct_reached", "effort_s_mean", "effort_s_lo", "effort_s_hi",
    "final_e_m_mean", "final_e_m_lo", "final_e_m_hi", "final_abs_beta_rad_mean", "final_abs_beta_rad_lo",
    "final_abs_beta_rad_hi", "final_mass_error_pct_mean", "final_mass_error_pct_lo", "final_mass_error_pct_hi",
    "failures", "information",
)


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


def episode_metrics(record: Any, reference_times: FloatArray, reference_costs: FloatArray,
                    refined_final: float) -> dict[str, float]:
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
        "final_mass_error": float(100 * np.mean(np.abs(record.mass_error[-1]))) if np.all(np.isfinite(record.mass_error[-1])) else math.nan,
    }


def summarise(metrics: dict[str, list[dict[str, float]]], information: dict[str, str], failures: dict[str, int]
              ) -> list[dict[str, Any]]:
    """One table row per policy from the per-episode metrics."""
    rows = []
    for policy, episodes in metrics.items():
        row: dict[str, Any] = {"policy": policy, "n_seeds": len(episodes)}

        def column(name: str) -> FloatArray:
            return np.array([e[name] for e in episodes], dtype=np.float64)

        for key, name in (("final_H_over_HCVT", "final_ratio"), ("integrated_H_over_HCVT_s", "integrated_ratio"),
                          ("t_within_5pct_s", "settle_time"), ("effort_s", "effort"), ("final_e_m", "final_e"),
                          ("final_abs_beta_rad", "final_beta"), ("final_mass_error_pct", "final_mass_error")):
            mean, lo, hi = _interval(column(name))
            row[f"{key}_mean"], row[f"{key}_lo"], row[f"{key}_hi"] = mean, lo, hi
        final = column("final_ratio")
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
    lines = [header, "",
             "| policy | final H/H_CVT (mean [95 % CI]) | median | final H/H* | ∫H/H_CVT dt (s) | t₅ % (s) | reached | "
             "effort ∫τ² (s) | final e (m) | final abs(β) (rad) | mass error (%) | failures | information |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        def triple(key: str, digits: int) -> str:
            return _fmt(r[f"{key}_mean"], r[f"{key}_lo"], r[f"{key}_hi"], digits)

        lines.append(
            f"| {r['policy']} | {triple('final_H_over_HCVT', 4)} | {r['final_H_over_HCVT_median']:.4f} | "
            f"{r['final_H_over_Hstar_mean']:.4f} | {triple('integrated_H_over_HCVT_s', 1)} | "
            f"{triple('t_within_5pct_s', 1)} | {r['t_within_5pct_reached']} | {triple('effort_s', 2)} | "
            f"{triple('final_e_m', 3)} | {triple('final_abs_beta_rad', 3)} | {triple('final_mass_error_pct', 2)} | "
            f"{r['failures']} | {r['information']} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")


def _run(args: tuple) -> Any:
    from baselines.episodes import run_episode

    return run_episode(*args)


def _solve(args: tuple) -> Any:
    from baselines.references import solve_reference

    return solve_reference(*args)


def evaluate(scenario: str, seeds: list[int], out: Path, policies: list[str], overrides: dict[str, Any],
             workers: int, reference_samples: int, restarts: int, iterations: int, frame_every: int,
             animation: bool = True, progress: bool = True) -> list[dict[str, Any]]:
    """Run everything and write the outputs; returns the table rows."""
    from tqdm import tqdm

    from baselines.episodes import make_env, single_blas_thread
    from baselines.references import reference_task

    single_blas_thread()
    out.mkdir(parents=True, exist_ok=True)
    figure_seed = seeds[0]
    jobs = [(scenario, overrides, policy, seed, seed == figure_seed, frame_every if policy == "adaptive" else 0)
            for seed in seeds for policy in policies]
    records: list[Any] = []
    started = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=f"{scenario}: episodes", disable=not progress, unit="ep")
    with ProcessPoolExecutor(max_workers=workers, initializer=single_blas_thread) as pool:
        futures = [pool.submit(_run, job) for job in jobs]
        for future in as_completed(futures):
            records.append(future.result())
            bar.update()
    bar.close()
    records.sort(key=lambda r: (r.seed, policies.index(r.policy)))

    # references: per seed, at sample times of that seed's episode (shared across seeds when identical)
    env = make_env(scenario, overrides)
    config, grid = env.config, env.grid
    tasks: dict[str, Any] = {}
    sample_keys: dict[int, list[tuple[float, str]]] = {}
    warm: dict[str, list[FloatArray]] = {}
    for seed in seeds:
        base = next(r for r in records if r.seed == seed)
        count = max(2, reference_samples)
        indices = np.unique(np.linspace(0, len(base.times) - 1, count).round().astype(int))
        keys = []
        for index in indices:
            task = reference_task(config, grid, base.density_grid, base.current[index], float(base.times[index]))
            tasks.setdefault(task.key, task)
            keys.append((float(base.times[index]), task.key))
        sample_keys[seed] = keys
        final_key = keys[-1][1]
        for r in records:
            if r.seed == seed and r.policy in ("lloyd_clairvoyant", "adaptive") and not r.failed:
                warm.setdefault(final_key, []).append(r.final_positions)
    bar = tqdm(total=len(tasks), desc=f"{scenario}: H_CVT references", disable=not progress, unit="ref")
    solved: dict[str, Any] = {}
    with ProcessPoolExecutor(max_workers=workers, initializer=single_blas_thread) as pool:
        futures = {}
        for key, task in tasks.items():
            starts = np.stack(warm[key]) if key in warm else None
            futures[pool.submit(_solve, (task, restarts, iterations, starts, 0, True))] = key
        for future in as_completed(futures):
            solved[futures[future]] = future.result()
            bar.update()
    bar.close()

    metrics: dict[str, list[dict[str, float]]] = {p: [] for p in policies}
    information: dict[str, str] = {}
    failures: dict[str, int] = {p: 0 for p in policies}
    episode_rows = []
    for r in records:
        times = np.array([t for t, _ in sample_keys[r.seed]])
        costs = np.array([solved[k].cost for _, k in sample_keys[r.seed]])
        refined = solved[sample_keys[r.seed][-1][1]].refined_cost
        m = episode_metrics(r, times, costs, refined)
        metrics[r.policy].append(m)
        information[r.policy] = r.information
        failures[r.policy] += int(r.failed)
        episode_rows.append({"policy": r.policy, "seed": r.seed, **m, "failed": r.failed, "failure": r.failure,
                             "wall_time_s": r.wall_time,
                             "theta_hat_max_abs": float(np.nanmax(np.abs(r.theta_hat))) if r.theta_hat is not None else math.nan})
    rows = summarise(metrics, information, failures)
    with open(out / "episodes.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(episode_rows[0]))
        writer.writeheader()
        writer.writerows(episode_rows)

    final_ref = solved[sample_keys[figure_seed][-1][1]]
    side = max(config.region[1] - config.region[0], config.region[3] - config.region[2])
    km_unit = (side / 10.0) ** 3  # H of a region of side 10 "km" units, see MODEL §8
    header_lines = [
        f"# Baselines on `{scenario}`",
        "",
        f"{len(seeds)} seeds ({seeds[0]}–{seeds[-1]}), {config.max_cycles} decisions of {config.control_period:g} s "
        f"({config.episode_duration:g} s), {config.physics_substeps} RK4 substeps, metric `{config.metric.kind}`"
        f" (U = {config.metric.speed:g} m/s), grid {config.grid_cells}², n = {config.n_vessels}.",
        f"Scenario overrides in these runs: `{json.dumps(overrides)}`"
        + (f" ({OVERRIDE_REASONS[scenario]})." if scenario in OVERRIDE_REASONS and overrides else "."),
        f"H_CVT at the end (seed {figure_seed}): {final_ref.cost:.6g} (= {final_ref.cost / km_unit:.3f} in units of "
        f"(side/10)³·mass); H* (H descended from it): {final_ref.refined_cost:.6g} (H*/H_CVT = "
        f"{final_ref.refined_cost / final_ref.cost:.4f}); {restarts} random restarts + warm starts, "
        f"{len(sample_keys[figure_seed])} reference times.",
        f"Intervals: 95 % Student t over seeds. Wall time: {time.perf_counter() - started:.0f} s on {workers} workers.",
    ]
    write_tables(rows, out, "\n".join(header_lines))
    (out / "references.json").write_text(json.dumps(
        {key: {"t": res.t, "H_CVT": res.cost, "H_star": res.refined_cost, "positions": res.positions.tolist()}
         for key, res in solved.items()}, indent=1))

    from baselines import figures

    figure_records = [r for r in records if r.seed == figure_seed]
    times = np.array([t for t, _ in sample_keys[figure_seed]])
    costs = np.array([solved[k].cost for _, k in sample_keys[figure_seed]])
    figures.write_all(figure_records, times, costs, out, animation=animation)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="default", help="a flowcov_env preset (default: default)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: outputs/<scenario>)")
    parser.add_argument("--seeds", type=int, default=6, help="number of seeds (default 6)")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0); figures use it")
    parser.add_argument("--policies", default="adaptive,adaptive_descent,lloyd_estimate,lloyd_clairvoyant,drift,random",
                        help="comma-separated policies")
    parser.add_argument("--max-cycles", type=int, default=None, help="override the episode length (decisions)")
    parser.add_argument("--override", default="{}", help="JSON of extra scenario overrides, e.g. '{\"grid_cells\": 48}'")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (default 2)")
    parser.add_argument("--reference-samples", type=int, default=9, help="times at which H_CVT(t) is computed")
    parser.add_argument("--restarts", type=int, default=16, help="random Lloyd restarts per reference (plus warm starts)")
    parser.add_argument("--iterations", type=int, default=100, help="Lloyd iterations per restart at most")
    parser.add_argument("--frame-every", type=int, default=None, help="decisions between animation frames")
    parser.add_argument("--no-animation", action="store_true", help="skip the GIF")
    parser.add_argument("--quick", action="store_true", help="a few decisions, 2 seeds, tiny references (tests)")
    args = parser.parse_args(argv)

    from flowcov_env import SCENARIOS

    from baselines.episodes import POLICY_FACTORIES

    if args.scenario not in SCENARIOS:
        parser.error(f"unknown scenario {args.scenario!r}; known: {sorted(SCENARIOS)}")
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    unknown = [p for p in policies if p not in POLICY_FACTORIES]
    if unknown:
        parser.error(f"unknown policies {unknown}; known: {list(POLICY_FACTORIES)}")
    overrides = dict(EVALUATION_OVERRIDES.get(args.scenario, {}))
    overrides.update(json.loads(args.override))
    seeds, samples, restarts, iterations = args.seeds, args.reference_samples, args.restarts, args.iterations
    if args.quick:
        overrides["max_cycles"] = 30
        seeds, samples, restarts, iterations = min(seeds, 2), 2, 2, 15
    if args.max_cycles is not None:
        overrides["max_cycles"] = args.max_cycles
    cycles = overrides.get("max_cycles") or SCENARIOS[args.scenario]().max_cycles
    frame_every = args.frame_every or max(1, cycles // 60)
    out = args.out or Path("outputs") / args.scenario
    rows = evaluate(args.scenario, list(range(args.first_seed, args.first_seed + seeds)), out, policies, overrides,
                    args.workers, samples, restarts, iterations, frame_every, animation=not args.no_animation)
    print((out / "results.md").read_text())
    failed = sum(r["failures"] for r in rows if r["policy"] != "random")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
