"""Soak test: ≥ 10⁷ env-steps of random actions over every preset and action mode, every number checked finite.

    python -m benchmarks.soak                                   # 10⁷ env-steps (most of them batched)
    python -m benchmarks.soak --steps 1000000 --seconds 600     # a smaller run, stopped after 10 minutes
    python -m benchmarks.soak --scenarios default --modes thrust,waypoint --batch 256

For every preset of :data:`flowcov_env.scenarios.SCENARIOS` and every ``action_mode`` ("thrust", "velocity",
"waypoint"): the single env (``flowcov_env.env.parallel_env``) for a small share of the steps and the
batched env (:class:`~flowcov_env.batched.BatchedFlowCoverageEnv`, one step of B copies counts B env-steps)
for the rest, under uniformly random actions in [−1, 1], episodes restarting as they end. After every step
each observation, reward, info number (``final_observation`` / ``final_state`` included) and ``state()``
is checked finite; the RSS (psutil) is sampled and must not grow by more than ``--rss-growth-mb`` after
each run's warm-up (the first tenth of its steps). A step that raises is a failure (the env is reset and
the run goes on).

Prints one row per preset, mode and env (env-steps, env-steps/s, max RSS, RSS growth, non-finite count,
failures) and a total; exits 1 if any number was not finite, any step failed or the RSS grew beyond the
bound. Not run in CI (a test runs it with a few steps); ``--steps`` scales it, ``--seconds`` bounds it.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines.arguments import finite_float, nonnegative_int, positive_int

__all__ = ["SoakRow", "count_nonfinite", "soak_single", "soak_batched", "main"]

#: RSS is sampled every this many steps of an env.
RSS_EVERY = 32

#: Failures of one run after which it stops (the rest would tell nothing new).
MAX_FAILURES = 10


@dataclass
class SoakRow:
    """What one run (a preset, an action mode, an env kind) did."""

    scenario: str
    mode: str
    kind: str  # "single" or "batched (B=...)"
    env_steps: int = 0
    seconds: float = 0.0
    max_rss_mb: float = 0.0
    rss_growth_mb: float = 0.0
    nonfinite: int = 0
    failures: int = 0
    messages: list[str] = field(default_factory=list)

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / self.seconds if self.seconds > 0 else math.nan

    def fail(self, error: BaseException) -> None:
        self.failures += 1
        if len(self.messages) < 3:
            self.messages.append(f"{type(error).__name__}: {error}")


def count_nonfinite(value: Any) -> int:
    """The NaN and ±inf numbers anywhere in a value (dicts, sequences, arrays, numbers; strings ignored)."""
    if isinstance(value, dict):
        return sum(count_nonfinite(item) for item in value.values())
    if isinstance(value, (list, tuple)):
        return sum(count_nonfinite(item) for item in value)
    if value is None or isinstance(value, (str, bytes)):
        return 0
    array = np.asarray(value)
    if array.dtype.kind not in "fc":
        return 0
    return int(array.size - np.count_nonzero(np.isfinite(array)))


class _Rss:
    """Current RSS (psutil) and its maximum; the growth counts from :meth:`settle` (the end of the warm-up)."""

    def __init__(self) -> None:
        import psutil

        self.process = psutil.Process()
        self.base = self.peak = self.now()

    def now(self) -> float:
        return self.process.memory_info().rss / 2**20

    def sample(self) -> None:
        self.peak = max(self.peak, self.now())

    def settle(self) -> None:
        self.base = self.now()
        self.peak = max(self.peak, self.base)


def _overrides(scenario: str, mode: str, grid_cells: int | None, max_cycles: int | None) -> dict[str, Any]:
    """The run's scenario overrides; in waypoint mode ``max_cycles`` is rounded up to whole waypoint steps."""
    from flowcov_env.scenarios import make_scenario

    overrides: dict[str, Any] = {"action_mode": mode}
    if grid_cells is not None:
        overrides["grid_cells"] = grid_cells
    if max_cycles is not None:
        if mode == "waypoint":
            config = make_scenario(scenario, action_mode=mode)
            periods = max(1, round(config.waypoint.hold / config.control_period))
            max_cycles = math.ceil(max_cycles / periods) * periods
        overrides["max_cycles"] = max_cycles
    return overrides


def _finish(row: SoakRow, rss: _Rss, started: float) -> SoakRow:
    rss.sample()
    row.seconds = time.perf_counter() - started
    row.max_rss_mb = rss.peak
    row.rss_growth_mb = max(0.0, rss.peak - rss.base)
    return row


def soak_single(
    scenario: str,
    mode: str,
    steps: int,
    seconds: float = math.inf,
    seed: int = 0,
    grid_cells: int | None = None,
    max_cycles: int | None = None,
) -> SoakRow:
    """``steps`` random steps of the single env (fewer if ``seconds`` run out), every number checked."""
    from flowcov_env.env import parallel_env

    row = SoakRow(scenario, mode, "single")
    rng = np.random.default_rng(seed)
    env = parallel_env(scenario=scenario, **_overrides(scenario, mode, grid_cells, max_cycles))
    rss, started = _Rss(), time.perf_counter()
    deadline = started + seconds
    warmup = max(1, steps // 10)
    observations, infos = env.reset(seed=seed)
    row.nonfinite += count_nonfinite(observations) + count_nonfinite(infos) + count_nonfinite(env.state())
    while row.env_steps < steps and time.perf_counter() < deadline and row.failures < MAX_FAILURES:
        actions = {agent: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for agent in env.agents}
        try:
            observations, rewards, _, _, infos = env.step(actions)
            row.nonfinite += count_nonfinite(observations) + count_nonfinite(rewards) + count_nonfinite(infos)
            row.nonfinite += count_nonfinite(env.state())
            row.failures += sum(bool(info.get("numerical_failure")) for info in infos.values())
            if not env.agents:
                observations, infos = env.reset()
                row.nonfinite += count_nonfinite(observations) + count_nonfinite(infos)
        except Exception as error:  # a failure of the env under test: counted, and the soak goes on
            row.fail(error)
            env.reset()
        row.env_steps += 1
        if row.env_steps == warmup:
            rss.settle()
        elif row.env_steps % RSS_EVERY == 0:
            rss.sample()
    env.close()
    return _finish(row, rss, started)


def soak_batched(
    scenario: str,
    mode: str,
    steps: int,
    batch: int = 64,
    seconds: float = math.inf,
    seed: int = 0,
    grid_cells: int | None = None,
    max_cycles: int | None = None,
) -> SoakRow:
    """At least ``steps`` env-steps (⌈steps / B⌉ batched steps of B copies) of the batched env, every number
    checked (fewer if ``seconds`` run out).
    """
    from flowcov_env.batched import BatchedFlowCoverageEnv

    row = SoakRow(scenario, mode, f"batched (B={batch})")
    env = BatchedFlowCoverageEnv(batch, scenario=scenario, **_overrides(scenario, mode, grid_cells, max_cycles))
    pool = np.random.default_rng(seed).uniform(-1.0, 1.0, (16, batch, env.n_agents, 2))
    rss, started = _Rss(), time.perf_counter()
    deadline = started + seconds
    batched_steps = math.ceil(steps / batch)
    warmup = max(1, batched_steps // 10)
    observations, infos = env.reset(seed=seed)
    row.nonfinite += count_nonfinite(observations) + count_nonfinite(infos) + count_nonfinite(env.state())
    done = 0
    while done < batched_steps and time.perf_counter() < deadline and row.failures < MAX_FAILURES:
        try:
            observations, rewards, _, _, infos = env.step(pool[done % len(pool)])
            row.nonfinite += count_nonfinite(observations) + count_nonfinite(rewards) + count_nonfinite(infos)
            row.nonfinite += count_nonfinite(env.state())
            row.failures += int(np.count_nonzero(infos["numerical_failure"]))
        except Exception as error:  # counted, and the soak goes on from a fresh reset
            row.fail(error)
            env.reset()
        done += 1
        row.env_steps += batch
        if done == warmup:
            rss.settle()
        elif done % RSS_EVERY == 0:
            rss.sample()
    env.close()
    return _finish(row, rss, started)


def _names(known: Sequence[str], option: str):
    def parse(text: str) -> list[str]:
        names = [name.strip() for name in text.split(",")]
        unknown = [name for name in names if name not in known]
        if unknown or not all(names):
            raise argparse.ArgumentTypeError(f"{option}: unknown {unknown or 'empty name'}; known: {','.join(known)}")
        return names

    return parse


def _share(text: str) -> float:
    value = finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1, got {value}")
    return value


def _seconds(text: str) -> float:
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from flowcov_env.scenarios import ACTION_MODES, SCENARIOS

    parser = argparse.ArgumentParser(prog="python -m benchmarks.soak", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--steps", type=positive_int, default=10_000_000, help="env-steps in all (default: %(default)s)"
    )
    parser.add_argument("--seconds", type=_seconds, default=None, help="wall-time budget, shared by the runs")
    parser.add_argument("--batch", type=positive_int, default=64, help="copies of the batched env (default: 64)")
    parser.add_argument(
        "--single-share", type=_share, default=0.02, help="share of the env-steps run by the single env (0.02)"
    )
    parser.add_argument("--scenarios", type=_names(list(SCENARIOS), "--scenarios"), default=list(SCENARIOS))
    parser.add_argument("--modes", type=_names(list(ACTION_MODES), "--modes"), default=list(ACTION_MODES))
    parser.add_argument("--grid-cells", type=positive_int, default=None, help="override the presets' grid")
    parser.add_argument("--max-cycles", type=positive_int, default=None, help="override the presets' episode length")
    parser.add_argument("--rss-growth-mb", type=_seconds, default=256.0, help="RSS growth allowed per run (256 MB)")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    return parser


def _table(rows: Sequence[SoakRow], total: SoakRow) -> str:
    lines = [
        "| scenario | action mode | env | env-steps | env-steps/s | max RSS (MB) | RSS growth (MB) | non-finite | "
        "failures |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in [*rows, total]:
        lines.append(
            f"| {r.scenario} | {r.mode} | {r.kind} | {r.env_steps:,} | {r.steps_per_s:,.0f} | {r.max_rss_mb:.0f} | "
            f"{r.rss_growth_mb:.0f} | {r.nonfinite} | {r.failures} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the soak; 0 if every number was finite, no step failed and the RSS stayed within the bound."""
    args = build_parser().parse_args(argv)
    runs = [(scenario, mode) for scenario in args.scenarios for mode in args.modes]
    per_run = math.ceil(args.steps / len(runs))
    single_steps = max(1, round(per_run * args.single_share)) if args.single_share > 0 else 0
    batched_steps = max(0, per_run - single_steps)
    budget = math.inf if args.seconds is None else args.seconds / len(runs)
    print(
        f"soak: {len(runs)} runs × ({single_steps:,} single + {batched_steps:,} batched env-steps, B = {args.batch})"
        + ("" if args.seconds is None else f", {budget:.1f} s each at most"),
        flush=True,
    )
    rows: list[SoakRow] = []
    started = time.perf_counter()
    for index, (scenario, mode) in enumerate(runs):
        seed = args.seed + 1000 * index
        common = {"seed": seed, "grid_cells": args.grid_cells, "max_cycles": args.max_cycles}
        if single_steps:
            share = 0.25 if batched_steps else 1.0  # the single env is slow per env-step: a quarter of the time
            rows.append(soak_single(scenario, mode, single_steps, seconds=budget * share, **common))
        if batched_steps:
            rows.append(
                soak_batched(
                    scenario,
                    mode,
                    batched_steps,
                    args.batch,
                    seconds=budget * 0.75 if single_steps else budget,
                    **common,
                )
            )
        for row in rows[-2:]:
            if row.scenario == scenario and row.mode == mode:
                print(
                    f"  {scenario:15s} {mode:9s} {row.kind:16s} {row.env_steps:>11,} env-steps "
                    f"{row.steps_per_s:>10,.0f}/s  RSS {row.max_rss_mb:5.0f} MB (+{row.rss_growth_mb:.0f})  "
                    f"non-finite {row.nonfinite}  failures {row.failures}"
                    + (f"  ({'; '.join(row.messages)})" if row.messages else ""),
                    flush=True,
                )
        gc.collect()
    total = SoakRow("**total**", "", "")
    total.env_steps = sum(r.env_steps for r in rows)
    total.seconds = time.perf_counter() - started
    total.max_rss_mb = max((r.max_rss_mb for r in rows), default=0.0)
    total.rss_growth_mb = max((r.rss_growth_mb for r in rows), default=0.0)
    total.nonfinite = sum(r.nonfinite for r in rows)
    total.failures = sum(r.failures for r in rows)
    print()
    print(_table(rows, total))
    grown = [r for r in rows if r.rss_growth_mb > args.rss_growth_mb]
    for r in grown:
        print(f"RSS of {r.scenario}/{r.mode}/{r.kind} grew by {r.rss_growth_mb:.0f} MB > {args.rss_growth_mb:g} MB")
    ok = total.nonfinite == 0 and total.failures == 0 and not grown
    print(f"\n{'PASSED' if ok else 'FAILED'}: {total.env_steps:,} env-steps in {total.seconds:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
