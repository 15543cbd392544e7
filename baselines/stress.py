"""Stress test of the paper's controller: many seeds (random starts anywhere in Q), no NaN, no inf, no divergence.

    python -m baselines.stress --seeds 200 --out outputs/stress    # 4 × 200 full episodes, ~40 min on 2 cores
    python -m baselines.stress --scenarios still_water --seeds 5 --max-cycles 40   # a smoke run

Every episode runs the adaptive controller with ``on_numerical_failure="raise"`` and the evaluation's
scenario overrides (:data:`baselines.evaluate.EVALUATION_OVERRIDES`), full length by default (the
presets' episodes: 400 decisions, 2000 for zuo2016; ``--max-cycles`` shortens them). An episode passes when

* no exception is raised (the env raises on a non-finite or diverging state, |u|, |v| > 50 × the
  full-thrust speed, and refuses NaN/inf actions),
* every action, observation, Θ̂ and â is finite, Θ̂ stays in its projection box and â ≥ a_min,
* no vessel exceeds ``2 ×`` its full-thrust speed or strays more than 10 % of the side outside Q.

Writes ``stress.md`` (per scenario) and ``stress.csv`` (per episode) under ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from baselines.workers import worker_pool

__all__ = ["stress_episode", "main"]


def stress_episode(scenario: str, seed: int, max_cycles: int | None = None) -> dict[str, Any]:
    """One episode of the adaptive controller (``max_cycles`` decisions, None: the scenario's own); the
    checks of the module docstring as a dict.
    """
    from baselines.adaptive_coverage import AdaptiveCoveragePolicy
    from baselines.evaluate import EVALUATION_OVERRIDES
    from flowcov_env import FlowCoverageEnv

    started = time.perf_counter()
    overrides = {**EVALUATION_OVERRIDES.get(scenario, {}), "on_numerical_failure": "raise"}
    if max_cycles is not None:
        overrides["max_cycles"] = max_cycles
    env = FlowCoverageEnv(scenario=scenario, **overrides)
    policy = AdaptiveCoveragePolicy(env)
    observations, _ = env.reset(seed=seed)
    policy.reset(seed)
    config = policy.config
    lower, upper = np.asarray(config.backstepping.theta_lower), np.asarray(config.backstepping.theta_upper)
    x_min, x_max, y_min, y_max = env.region
    side = max(x_max - x_min, y_max - y_min)
    speed_limit = 2.0 * env.config.vessel.max_surge_speed
    row: dict[str, Any] = {
        "scenario": scenario,
        "seed": seed,
        "cycles": 0,
        "error": "",
        "non_finite": 0,
        "theta_outside_box": 0,
        "weights_below_min": 0,
        "max_speed_ratio": 0.0,
        "max_outside_fraction": 0.0,
        "max_abs_theta_over_bound": 0.0,
    }
    try:
        initial_cost = env.coverage_cost(env.vessel_states[0][:, :2])
        while env.agents:
            actions = policy.act(observations)
            values = np.stack(list(actions.values()))
            row["non_finite"] += int(not np.all(np.isfinite(values)))
            observations, _, _, _, _ = env.step(actions)
            row["cycles"] += 1
            row["non_finite"] += int(not all(np.all(np.isfinite(o)) for o in observations.values()))
            theta = policy.low_level.theta_hat
            weights = policy.source.estimator.weights
            row["non_finite"] += int(not (np.all(np.isfinite(theta)) and np.all(np.isfinite(weights))))
            row["theta_outside_box"] += int(np.any(theta < lower - 1e-9) or np.any(theta > upper + 1e-9))
            row["weights_below_min"] += int(np.any(weights < config.estimator.a_min - 1e-12))
            bound = np.where(
                np.isfinite(upper), np.maximum(np.abs(upper), np.abs(np.where(np.isfinite(lower), lower, 0))), np.inf
            )
            row["max_abs_theta_over_bound"] = max(row["max_abs_theta_over_bound"], float(np.max(np.abs(theta) / bound)))
            eta, nu = env.vessel_states
            row["max_speed_ratio"] = max(
                row["max_speed_ratio"], float(np.max(np.hypot(nu[:, 0], nu[:, 1])) / speed_limit * 2)
            )
            outside = np.hypot(
                np.maximum(0, np.maximum(x_min - eta[:, 0], eta[:, 0] - x_max)),
                np.maximum(0, np.maximum(y_min - eta[:, 1], eta[:, 1] - y_max)),
            )
            row["max_outside_fraction"] = max(row["max_outside_fraction"], float(outside.max() / side))
        row["final_cost_over_initial"] = env.coverage_cost(env.vessel_states[0][:, :2]) / initial_cost
    except Exception as error:  # noqa: BLE001 - every failure is a result here
        row["error"] = f"{type(error).__name__}: {error}"[:300]
        row["final_cost_over_initial"] = math.nan
    row["passed"] = (
        not row["error"]
        and row["non_finite"] == 0
        and row["theta_outside_box"] == 0
        and row["weights_below_min"] == 0
        and row["max_speed_ratio"] <= 2.0
        and row["max_outside_fraction"] <= 0.10
    )
    row["wall_time_s"] = time.perf_counter() - started
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.stress", description=__doc__.split("\n")[0])
    parser.add_argument("--scenarios", default="still_water,default,gauss_markov,zuo2016")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument(
        "--first-seed", type=int, default=1000, help="seeds first-seed … (default 1000, apart from the evaluation's)"
    )
    parser.add_argument("--max-cycles", type=int, default=None, help="decisions per episode (default: the scenario's)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=Path("outputs/stress"))
    args = parser.parse_args(argv)
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    jobs = [
        (s, seed, args.max_cycles) for s in scenarios for seed in range(args.first_seed, args.first_seed + args.seeds)
    ]
    rows = []
    started = time.perf_counter()
    with worker_pool(args.workers) as pool:
        futures = [
            pool.submit(stress_episode, *job, label=f"stress episode on {job[0]!r}, seed {job[1]}") for job in jobs
        ]
        for future in tqdm(pool.as_completed(futures), total=len(futures), desc="stress", unit="ep"):
            rows.append(future.result())
    rows.sort(key=lambda r: (scenarios.index(r["scenario"]), r["seed"]))
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "stress.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        f"# Stress test of the adaptive controller ({time.perf_counter() - started:.0f} s on {args.workers} workers)",
        "",
        "| scenario | episodes | decisions each | passed | exceptions | non-finite | Θ̂ outside box | â < a_min | "
        "max speed / full-thrust speed | max distance outside Q / side | max abs(Θ̂)/bound | median H_end/H_start |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario in scenarios:
        chunk = [r for r in rows if r["scenario"] == scenario]
        finals = np.array([r["final_cost_over_initial"] for r in chunk], dtype=float)
        lines.append(
            f"| {scenario} | {len(chunk)} | {chunk[0]['cycles'] if not chunk[0]['error'] else '?'} | "
            f"{sum(r['passed'] for r in chunk)} | {sum(bool(r['error']) for r in chunk)} | "
            f"{sum(r['non_finite'] > 0 for r in chunk)} | {sum(r['theta_outside_box'] > 0 for r in chunk)} | "
            f"{sum(r['weights_below_min'] > 0 for r in chunk)} | {max(r['max_speed_ratio'] for r in chunk):.3f} | "
            f"{max(r['max_outside_fraction'] for r in chunk):.4f} | "
            f"{max(r['max_abs_theta_over_bound'] for r in chunk):.3f} | "
            f"{np.nanmedian(finals):.3f} |"
        )
    errors = [r for r in rows if r["error"]]
    if errors:
        lines += ["", "Exceptions:"] + [f"- {r['scenario']} seed {r['seed']}: {r['error']}" for r in errors[:20]]
    (args.out / "stress.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if all(r["passed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
