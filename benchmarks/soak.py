"""Soak test: up to 10⁷ env-steps of random actions over every preset and action mode, every number checked finite.

    python -m benchmarks.soak                                   # 10⁷ env-steps (most batched), an hour at most
    python -m benchmarks.soak --seconds 36000                   # all 10⁷ env-steps (a few hours on two cores)
    python -m benchmarks.soak --steps 1000000 --seconds 600     # a smaller run, stopped after 10 minutes
    python -m benchmarks.soak --scenarios default --modes thrust,waypoint --batch 256
    python -m benchmarks.soak --scenarios travel_time --steps 100000   # vortex, double_gyre, coastal, dataset
    python -m benchmarks.soak --scenarios dataset --dataset coast.nc   # the dataset preset on a file of yours

For every preset of :data:`flowcov_env.scenarios.SCENARIOS` and the ``dataset`` preset
(:data:`~flowcov_env.scenarios.DATA_SCENARIOS`), and every ``action_mode`` ("thrust", "velocity",
"waypoint"): the single env (``flowcov_env.env.parallel_env``) for a small share of the steps and the
batched env (:class:`~flowcov_env.batched.BatchedFlowCoverageEnv`, one step of B copies counts B env-steps)
for the rest, under uniformly random actions in [−1, 1], episodes restarting as they end. After every step
each observation, reward, info number (``final_observation`` / ``final_state`` included) and ``state()``
is checked finite, and, in a preset with land (``coastal``, ``dataset``), no vessel may be on land; the RSS
(psutil) is sampled and must not grow by more than ``--rss-growth-mb`` after each run's warm-up (the first
tenth of its steps). A step that raises is a failure (the env is reset and the run goes on).

``--scenarios`` takes preset names and the groups ``all`` (the default) and ``travel_time`` (the presets of the
travel-time partition, metric ``"reach"``: ``double_gyre``, ``vortex``, ``coastal``, ``dataset``). The
``dataset`` preset reads its current from ``--dataset`` (a NetCDF file); without it the soak writes the
example dataset of :mod:`examples.ocean_dataset` (a 30 km tidal box off a headland, 24 h) into a temporary
folder, which needs the ``ocean`` extra (xarray, netCDF4): without those the preset is left out of a group
(``all``, ``travel_time``) with a note, and refused when asked for by name.

Prints one row per preset, mode and env (env-steps, env-steps/s, max RSS, RSS growth, non-finite count,
vessels on land, failures) and a total; exits 1 if any number was not finite, a vessel was on land, any step
failed or the RSS grew beyond the bound. Not run in CI (a test runs it with a few steps); ``--steps`` scales
it, ``--seconds`` bounds it (an hour by default, :data:`DEFAULT_SECONDS`, shared equally by the runs: the
travel-time presets step about ten times slower than the others, a few hundred batched env-steps/s at 64², so
they stop at the budget before their share of the steps).
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.arguments import finite_float, nonnegative_int, positive_int

__all__ = ["SoakRow", "count_nonfinite", "soak_single", "soak_batched", "soak_scenarios", "main"]

#: Least warm-up of a run before its RSS growth counts (:func:`_warmup`).
WARMUP_STEPS = 3

#: RSS is sampled every this many steps of an env.
RSS_EVERY = 32

#: Failures of one run after which it stops (the rest would tell nothing new).
MAX_FAILURES = 10

#: Default wall-time budget of a soak, s (``--seconds``), shared equally by its runs.
DEFAULT_SECONDS = 3600.0

#: The groups of presets ``--scenarios`` takes beside their names.
GROUPS = ("all", "travel_time")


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
    on_land: int = 0  # vessel positions on land, over every step
    failures: int = 0
    messages: list[str] = field(default_factory=list)

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / self.seconds if self.seconds > 0 else math.nan

    def fail(self, error: BaseException) -> None:
        self.failures += 1
        if len(self.messages) < 3:
            self.messages.append(f"{type(error).__name__}: {error}")


def _warmup(steps: int) -> int:
    """The steps after which RSS growth counts: a tenth of the run, and at least ``WARMUP_STEPS`` (the
    travel-time partition compiles on its first call and builds its edge tables on its second), within the run.
    """
    return min(steps, max(WARMUP_STEPS, steps // 10))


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


def soak_scenarios() -> list[str]:
    """Every preset the soak knows: :data:`~flowcov_env.scenarios.SCENARIOS` and then the data presets."""
    from flowcov_env.scenarios import DATA_SCENARIOS, SCENARIOS

    return [*SCENARIOS, *DATA_SCENARIOS]


def travel_time_scenarios() -> list[str]:
    """The presets of the travel-time partition (metric ``"reach"``), the data presets among them."""
    from flowcov_env.scenarios import DATA_SCENARIOS, SCENARIOS, make_scenario

    return [name for name in SCENARIOS if make_scenario(name).metric.kind == "reach"] + list(DATA_SCENARIOS)


def _overrides(
    scenario: str,
    mode: str,
    grid_cells: int | None,
    max_cycles: int | None,
    base: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The run's scenario overrides (``base``: what the preset needs, a data preset's current, first); in waypoint
    mode ``max_cycles`` is rounded up to whole waypoint steps.
    """
    from flowcov_env.scenarios import make_scenario

    overrides: dict[str, Any] = {**(base or {}), "action_mode": mode}
    if grid_cells is not None:
        overrides["grid_cells"] = grid_cells
    if max_cycles is not None:
        if mode == "waypoint":
            config = make_scenario(scenario, **{**(base or {}), "action_mode": mode})
            periods = max(1, round(config.waypoint.hold / config.control_period))
            max_cycles = math.ceil(max_cycles / periods) * periods
        overrides["max_cycles"] = max_cycles
    return overrides


def _on_land(current: Any, positions: Any) -> int:
    """How many of the vessel ``positions`` (…, 2) m are on the current's land (0 without land)."""
    if not current.has_land:
        return 0
    return int(np.count_nonzero(current.land(np.asarray(positions, dtype=np.float64))))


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
    base: dict[str, Any] | None = None,
) -> SoakRow:
    """``steps`` random steps of the single env (fewer if ``seconds`` run out), every number checked (``base``:
    the overrides the preset needs, a data preset's current).
    """
    from flowcov_env.env import parallel_env

    row = SoakRow(scenario, mode, "single")
    rng = np.random.default_rng(seed)
    env = parallel_env(scenario=scenario, **_overrides(scenario, mode, grid_cells, max_cycles, base))
    current = env.config.current
    rss, started = _Rss(), time.perf_counter()
    deadline = started + seconds
    warmup = _warmup(steps)
    observations, infos = env.reset(seed=seed)
    row.nonfinite += count_nonfinite(observations) + count_nonfinite(infos) + count_nonfinite(env.state())
    while row.env_steps < steps and time.perf_counter() < deadline and row.failures < MAX_FAILURES:
        actions = {agent: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for agent in env.agents}
        try:
            observations, rewards, _, _, infos = env.step(actions)
            row.nonfinite += count_nonfinite(observations) + count_nonfinite(rewards) + count_nonfinite(infos)
            row.nonfinite += count_nonfinite(env.state())
            row.on_land += _on_land(current, env.vessel_states[0][:, :2])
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
    base: dict[str, Any] | None = None,
) -> SoakRow:
    """At least ``steps`` env-steps (⌈steps / B⌉ batched steps of B copies) of the batched env, every number
    checked (fewer if ``seconds`` run out; ``base`` as for :func:`soak_single`).
    """
    from flowcov_env.batched import BatchedFlowCoverageEnv

    row = SoakRow(scenario, mode, f"batched (B={batch})")
    env = BatchedFlowCoverageEnv(batch, scenario=scenario, **_overrides(scenario, mode, grid_cells, max_cycles, base))
    current = env.config.current
    pool = np.random.default_rng(seed).uniform(-1.0, 1.0, (16, batch, env.n_agents, 2))
    rss, started = _Rss(), time.perf_counter()
    deadline = started + seconds
    batched_steps = math.ceil(steps / batch)
    warmup = _warmup(batched_steps)
    observations, infos = env.reset(seed=seed)
    row.nonfinite += count_nonfinite(observations) + count_nonfinite(infos) + count_nonfinite(env.state())
    done = 0
    while done < batched_steps and time.perf_counter() < deadline and row.failures < MAX_FAILURES:
        try:
            observations, rewards, _, _, infos = env.step(pool[done % len(pool)])
            row.nonfinite += count_nonfinite(observations) + count_nonfinite(rewards) + count_nonfinite(infos)
            row.nonfinite += count_nonfinite(env.state())
            row.on_land += _on_land(current, env.vessel_states[0][..., :2])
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


class _Selection(list):
    """Names parsed by :func:`_names`; ``named``: those given by name rather than by a group."""

    def __init__(self) -> None:
        super().__init__()
        self.named: list[str] = []


def _names(known: Sequence[str], option: str, groups: dict[str, Any] | None = None):
    """A parser of comma-separated names of ``known`` (and of ``groups``: name → a function giving its names)."""
    groups = groups or {}

    def parse(text: str) -> _Selection:
        names = _Selection()
        for name in (name.strip() for name in text.split(",")):
            if name not in groups:
                names.named.append(name)
            for member in groups[name]() if name in groups else [name]:
                if member not in names or member not in known:
                    names.append(member)
        choices = ",".join([*known, *groups])
        if not all(names):
            raise argparse.ArgumentTypeError(f"{option}: an empty name in {text!r}; known: {choices}")
        unknown = [name for name in names if name not in known]
        if unknown:
            raise argparse.ArgumentTypeError(f"{option}: unknown {unknown}; known: {choices}")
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
    from flowcov_env.scenarios import ACTION_MODES

    parser = argparse.ArgumentParser(prog="python -m benchmarks.soak", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--steps", type=positive_int, default=10_000_000, help="env-steps in all (default: %(default)s)"
    )
    parser.add_argument(
        "--seconds",
        type=_seconds,
        default=DEFAULT_SECONDS,
        help="wall-time budget, shared equally by the runs (default: %(default)g, an hour)",
    )
    parser.add_argument("--batch", type=positive_int, default=64, help="copies of the batched env (default: 64)")
    parser.add_argument(
        "--single-share", type=_share, default=0.02, help="share of the env-steps run by the single env (0.02)"
    )
    parser.add_argument(
        "--scenarios",
        type=_names(soak_scenarios(), "--scenarios", {"all": soak_scenarios, "travel_time": travel_time_scenarios}),
        default=None,
        help="presets, comma-separated, or the groups 'all' (the default) and 'travel_time'",
    )
    parser.add_argument(
        "--dataset",
        type=Path,
        default=None,
        help="NetCDF file of the dataset preset's current (default: the example dataset, written to a temporary "
        "folder; needs the ocean extra)",
    )
    parser.add_argument("--modes", type=_names(list(ACTION_MODES), "--modes"), default=list(ACTION_MODES))
    parser.add_argument("--grid-cells", type=positive_int, default=None, help="override the presets' grid")
    parser.add_argument("--max-cycles", type=positive_int, default=None, help="override the presets' episode length")
    parser.add_argument("--rss-growth-mb", type=_seconds, default=256.0, help="RSS growth allowed per run (256 MB)")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    return parser


def _table(rows: Sequence[SoakRow], total: SoakRow) -> str:
    lines = [
        "| scenario | action mode | env | env-steps | env-steps/s | max RSS (MB) | RSS growth (MB) | non-finite | "
        "failures | on land |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in [*rows, total]:
        lines.append(
            f"| {r.scenario} | {r.mode} | {r.kind} | {r.env_steps:,} | {r.steps_per_s:,.0f} | {r.max_rss_mb:.0f} | "
            f"{r.rss_growth_mb:.0f} | {r.nonfinite} | {r.failures} | {r.on_land} |"
        )
    return "\n".join(lines)


@contextmanager
def _data_overrides(scenarios: list[str], dataset: Path | None) -> Iterator[tuple[dict[str, dict[str, Any]], str]]:
    """The overrides each data preset of ``scenarios`` needs (its current read from ``dataset``, or from the
    example dataset written into a temporary folder for the block), and a note when one cannot be had.
    """
    from flowcov_env.scenarios import DATA_SCENARIOS

    wanted = [name for name in scenarios if name in DATA_SCENARIOS]
    if not wanted:
        yield {}, ""
        return
    if dataset is not None:
        yield {name: {"current": {"kind": "gridded", "path": str(dataset)}} for name in wanted}, ""
        return
    try:
        from examples.ocean_dataset import write_dataset
    except ImportError as error:  # pragma: no cover - run from elsewhere than the repository's root
        yield {}, f"the example dataset cannot be written ({error}); pass --dataset"
        return
    with tempfile.TemporaryDirectory(prefix="flowcov-soak-") as folder:
        try:
            path = write_dataset(Path(folder) / "ocean_dataset.nc")
        except ImportError as error:
            note = f"the example dataset needs the ocean extra ({error}: pip install -e '.[ocean]')"
            yield {}, f"{note}, or pass --dataset"
            return
        yield {name: {"current": {"kind": "gridded", "path": str(path)}} for name in wanted}, ""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the soak; 0 if every number was finite, no vessel was on land, no step failed and the RSS stayed within
    the bound.
    """
    from flowcov_env.scenarios import DATA_SCENARIOS

    parser = build_parser()
    args = parser.parse_args(argv)
    scenarios = list(args.scenarios) if args.scenarios is not None else soak_scenarios()
    named = [name for name in getattr(args.scenarios, "named", []) if name in DATA_SCENARIOS]  # not by a group
    if args.dataset is not None and not args.dataset.is_file():
        parser.error(f"--dataset: no such file {str(args.dataset)!r}")
    with _data_overrides(scenarios, args.dataset) as (bases, note):
        if note:
            if named:
                parser.error(f"--scenarios {','.join(named)}: {note}")
            print(f"soak: leaving out {', '.join(n for n in scenarios if n in DATA_SCENARIOS)}: {note}", flush=True)
            scenarios = [name for name in scenarios if name not in DATA_SCENARIOS]
        return _soak(args, scenarios, bases)


def _soak(args: argparse.Namespace, scenarios: list[str], bases: dict[str, dict[str, Any]]) -> int:
    runs = [(scenario, mode) for scenario in scenarios for mode in args.modes]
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
        common = {
            "seed": seed,
            "grid_cells": args.grid_cells,
            "max_cycles": args.max_cycles,
            "base": bases.get(scenario),
        }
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
                    f"non-finite {row.nonfinite}  on land {row.on_land}  failures {row.failures}"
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
    total.on_land = sum(r.on_land for r in rows)
    total.failures = sum(r.failures for r in rows)
    print()
    print(_table(rows, total))
    grown = [r for r in rows if r.rss_growth_mb > args.rss_growth_mb]
    for r in grown:
        print(f"RSS of {r.scenario}/{r.mode}/{r.kind} grew by {r.rss_growth_mb:.0f} MB > {args.rss_growth_mb:g} MB")
    ok = total.nonfinite == 0 and total.on_land == 0 and total.failures == 0 and not grown
    print(f"\n{'PASSED' if ok else 'FAILED'}: {total.env_steps:,} env-steps in {total.seconds:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
