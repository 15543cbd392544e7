"""The benchmark protocol: a named task suite, its normalised scores, aggregates with bootstrap intervals, and the
leaderboard page.

Usage::

    python -m training.suite --suite spatial --baselines adaptive,lloyd_clairvoyant,drift \
        --policy mine=my_module:make_policy --zoo ppo-vortex --out outputs/suite/spatial
    python -m training.suite --suite all --recipes --out outputs/suite/all   # each task's shipped recipe policy
    python -m training.suite --tasks still_water,vortex_offcentre --quick --out /tmp/suite   # a check, not the protocol
    python -m training.suite list                                            # the tasks and the suites
    python -m training.suite leaderboard                    # score everything, regenerate docs/leaderboard.md
    python -m training.suite leaderboard --no-run           # regenerate the page from the results already written

**Tasks** (:data:`TASKS`): a :class:`Task` is a frozen evaluation configuration, a scenario preset with overrides
(a held-out current, the grid, the episode length), its evaluation seeds (100–107: no training episode starts
from them, as in ``training.compare``) and the accuracy of its H_CVT references. **Suites** (:data:`SUITES`):
``uniform`` (still_water, default, strong_current), ``spatial`` (vortex, double_gyre, coastal), ``heldout``
(currents no recipe trains on: an off-centre and a strong clockwise vortex, a double gyre of half the period, a
shear layer), ``all`` (the three: the leaderboard), and ``data`` (the ``dataset`` preset on the file that
``examples/ocean_dataset.py`` writes, built into the cache on first use; not in ``all``: it needs the ``ocean``
extra, and its km-scale episodes cost about ten times the others').

**Scores** (lower is better, 1 = the reference): per episode, the final H/H* (H* the least cost found by
descending H from the best centroidal configuration at the last time) and the time-averaged ratio
(1/T)∫H/H_CVT dt (T the episode's duration, so tasks of different lengths weigh alike; ∫H/H_CVT dt in s is
in the tables too). Every episode is run and scored by :mod:`baselines.evaluate`'s machinery
(:func:`~baselines.evaluate.collect_records` with its episode cache and worker pool, the H_CVT(t)/H* references
of :func:`~baselines.evaluate.solve_references`, :func:`~baselines.evaluate.score_records`), so the numbers are
those of ``python -m baselines.evaluate``. The references of a task are solved from the paper's controller's
episodes (``adaptive``, warm starts from ``adaptive`` and ``lloyd_clairvoyant``), which every suite run therefore
includes: every policy of every run is divided by the same references. They are kept in the cache by content.
An episode that failed (a numerical failure, a non-finite number) scores +∞, the worst.

**Aggregates** (as ``rliable`` computes them, Agarwal et al. 2021, in numpy: :func:`iqm`,
:func:`probability_of_improvement`, :func:`stratified_bootstrap_ci`): the interquartile mean over every
(task, seed) run, ``scipy.stats.trim_mean(scores, 0.25)`` of the pooled scores, and the probability of
improvement over the paper's controller, P(X < Y) + ½ P(X = Y) per task (the Mann–Whitney U over nx·ny, lower
cost being better) averaged over tasks, each with a 95 % percentile interval of the stratified bootstrap (the
seeds resampled with replacement within each task, independently for the two policies of the PoI; 50 000
replications, a fixed seed).

Outputs under ``--out`` (replaced as a whole when everything is written, :func:`baselines.outputs.staged_folder`):
``results.md`` and ``results.csv`` (the aggregates), ``tasks.csv`` (per task and policy, the mean of each score
with its bootstrap interval over seeds), ``scores.csv`` (one row per episode), ``suite.yml`` (the frozen tasks and
the arguments), and per task ``<task>/`` with the evaluation's own ``results.md``, ``results.csv``,
``episodes.csv`` and ``references.json`` (and its figures with ``--figures``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import importlib
import importlib.util
import json
import math
import os
import pickle
import re
import sys
import time
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

FloatArray = NDArray[np.float64]

__all__ = [
    "EVALUATION_SEEDS",
    "REFERENCE_BASELINES",
    "ALL_BASELINES",
    "SCORES",
    "Task",
    "TASKS",
    "SUITES",
    "DEFAULT_SUITES",
    "suite_tasks",
    "quick",
    "iqm",
    "probability_of_improvement",
    "stratified_bootstrap_ci",
    "SuiteResult",
    "score_suite",
    "write_leaderboard",
    "main",
]

#: The evaluation seeds of every task: no training episode resets to them (``training.compare``'s default).
EVALUATION_SEEDS = tuple(range(100, 108))

#: Baselines every suite run includes: the references are solved from their episodes, and the probability of
#: improvement is over the first (the paper's controller).
REFERENCE_BASELINES = ("adaptive", "lloyd_clairvoyant")

#: Every baseline (:data:`baselines.episodes.POLICY_FACTORIES`, the table's order), as the leaderboard runs them.
ALL_BASELINES = ("adaptive", "adaptive_descent", "lloyd_estimate", "lloyd_clairvoyant", "drift", "random")

#: Normalised scores aggregated over the suite: column → what it is (lower is better, 1 = the reference).
SCORES = {
    "final_H_over_Hstar": "final H/H*",
    "mean_H_over_HCVT": "(1/T)∫H/H_CVT dt",
}

#: The policy the probability of improvement is measured against.
POI_BASELINE = "adaptive"

#: The row of ``--recipes``: on each task, the shipped policy of the task's recipe (``ppo-<recipe>``).
RECIPE_ENTRY = "ppo (each task's recipe)"

BOOTSTRAP_REPS = 50_000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95

_REPO = Path(__file__).resolve().parents[1]
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


# ---------------------------------------------------------------------------------------- tasks
def _freeze(value: Any) -> Any:
    """Nested mappings read-only, lists as tuples (a task's overrides cannot change after it is made)."""
    if isinstance(value, Mapping):
        return MappingProxyType({str(k): _freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    """A frozen override as the plain data ``make_scenario`` takes (mappings as dicts, sequences as tuples)."""
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(_thaw(v) for v in value)
    return value


def _plain(value: Any) -> Any:
    """JSON/YAML-safe data: mappings as dicts, sequences as lists."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True)
class Task:
    """One frozen evaluation configuration of the benchmark.

    Attributes:
        name: the task's name in tables and ``--tasks``.
        scenario: the preset (``flowcov_env.SCENARIOS`` or ``DATA_SCENARIOS``).
        overrides: scenario overrides on top of the preset (read-only; e.g. a held-out ``current``).
        seeds: the evaluation seeds (100–107 by default, never a training episode's).
        grid_cells: the evaluation grid (the cost H and the partition), points per side.
        max_cycles: the episode length in decisions (None: the preset's).
        reference_samples, restarts, iterations: the H_CVT(t) references (as ``baselines.evaluate``'s options).
        recipe: the training preset whose shipped policy is this task's own (``ppo-<recipe>``), if any.
        held_out: no recipe trains on this current.
        data: a data file the task needs, built into the cache on first use (:data:`DATA_BUILDERS`).
        description: what the task is, in words.
    """

    name: str
    scenario: str
    overrides: Mapping[str, Any] = field(default_factory=dict, hash=False)
    seeds: tuple[int, ...] = EVALUATION_SEEDS
    grid_cells: int = 64
    max_cycles: int | None = None
    reference_samples: int = 9
    restarts: int = 16
    iterations: int = 100
    recipe: str | None = None
    held_out: bool = False
    data: str | None = None
    description: str = ""

    def __post_init__(self) -> None:
        from flowcov_env.scenarios import DATA_SCENARIOS, SCENARIOS

        if not _NAME.match(self.name):
            raise ValueError(f"task name {self.name!r}: lower-case letters, digits and _ only")
        if self.scenario not in SCENARIOS and self.scenario not in DATA_SCENARIOS:
            raise ValueError(f"task {self.name}: unknown scenario {self.scenario!r}")
        object.__setattr__(self, "overrides", _freeze(dict(self.overrides)))
        seeds = tuple(int(s) for s in self.seeds)
        if not seeds or len(set(seeds)) < len(seeds) or min(seeds) < 0:
            raise ValueError(f"task {self.name}: seeds must be distinct non-negative integers, got {self.seeds}")
        object.__setattr__(self, "seeds", seeds)
        for key in ("grid_cells", "reference_samples", "restarts", "iterations"):
            if not (isinstance(getattr(self, key), int) and getattr(self, key) > 0):
                raise ValueError(f"task {self.name}: {key} must be a positive integer, got {getattr(self, key)!r}")
        if self.max_cycles is not None and not (isinstance(self.max_cycles, int) and self.max_cycles > 0):
            raise ValueError(f"task {self.name}: max_cycles must be a positive integer or None")
        if self.data is not None and self.data not in DATA_BUILDERS:
            raise ValueError(f"task {self.name}: unknown data {self.data!r}; known: {sorted(DATA_BUILDERS)}")

    def replace(self, **changes: Any) -> Task:
        """A copy with ``changes`` (e.g. fewer seeds for a check: then it is no longer the protocol's task)."""
        return dataclasses.replace(self, **changes)

    def scenario_overrides(self, data_dir: str | Path | None = None) -> dict[str, Any]:
        """Everything the episodes' env is built with on top of the preset: ``baselines.evaluate``'s own overrides
        of the preset, the task's, its grid and length, and the data file (built into ``data_dir`` when missing).
        """
        from baselines.evaluate import EVALUATION_OVERRIDES

        overrides = {**EVALUATION_OVERRIDES.get(self.scenario, {}), **_thaw(self.overrides)}
        overrides["grid_cells"] = self.grid_cells
        if self.max_cycles is not None:
            overrides["max_cycles"] = self.max_cycles
        if self.data is not None:
            overrides.update(DATA_BUILDERS[self.data](Path(data_dir or _default_cache() / "data")))
        return overrides

    def config(self, data_dir: str | Path | None = None) -> Any:
        """The resolved ``ScenarioConfig`` of the task's episodes (the baselines' interface)."""
        from flowcov_env.scenarios import make_scenario

        return make_scenario(self.scenario, **self.scenario_overrides(data_dir))

    def fingerprint(self, data_dir: str | Path | None = None) -> str:
        """12 hex digits of the resolved configuration, seeds and references: a changed preset changes it."""
        from training.envs import scenario_to_data

        if self.data is None:
            config = scenario_to_data(self.config())
        else:  # gridded data: its overrides and the builder's source, not the arrays
            config = {"overrides": _plain(self.overrides), "data": self.data, "source": _builder_digest(self.data)}
        payload = {
            "config": config,
            "seeds": list(self.seeds),
            "references": [self.reference_samples, self.restarts, self.iterations],
        }
        return hashlib.sha1(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:12]

    def describe(self) -> dict[str, Any]:
        """The task as plain data (``suite.yml``, the leaderboard's table)."""
        return {
            "name": self.name,
            "scenario": self.scenario,
            "overrides": _plain(self.overrides),
            "seeds": list(self.seeds),
            "grid_cells": self.grid_cells,
            "max_cycles": self.max_cycles,
            "reference_samples": self.reference_samples,
            "restarts": self.restarts,
            "iterations": self.iterations,
            "recipe": self.recipe,
            "held_out": self.held_out,
            "data": self.data,
            "description": self.description,
        }


def _default_cache() -> Path:
    return Path("outputs") / "suite" / "cache"


# ---------------------------------------------------------------------------------------- data files
def _ocean_example() -> Any:
    """``examples/ocean_dataset.py`` of the repository (not part of the installed packages)."""
    path = _REPO / "examples" / "ocean_dataset.py"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: the dataset task needs the repository's examples/ocean_dataset.py")
    spec = importlib.util.spec_from_file_location("flowcov_examples_ocean_dataset", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def _builder_digest(name: str) -> str:
    sources = {"ocean_dataset": _REPO / "examples" / "ocean_dataset.py"}
    path = sources[name]
    return hashlib.sha1(path.read_bytes()).hexdigest()[:12] if path.exists() else "missing"


def _ocean_dataset(data_dir: Path) -> dict[str, Any]:
    """The current override of the ``dataset`` task: the example's NetCDF file, written into ``data_dir`` once
    (again when the example's source changes), read over the example's 30 × 30 km region.
    """
    example = _ocean_example()
    path = Path(data_dir) / "ocean_dataset.nc"
    stamp = path.with_suffix(".nc.source")
    digest = _builder_digest("ocean_dataset")
    if not (path.exists() and stamp.exists() and stamp.read_text().strip() == digest):
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
        example.write_dataset(partial)
        os.replace(partial, path)
        stamp.write_text(digest + "\n")
    return {"current": {"kind": "gridded", "path": str(path.resolve()), "region": tuple(example.REGION)}}


#: Data a task needs: name → builder(data folder) → the scenario overrides that read it.
DATA_BUILDERS: dict[str, Callable[[Path], dict[str, Any]]] = {"ocean_dataset": _ocean_dataset}


# ---------------------------------------------------------------------------------------- the registry
def _tasks() -> dict[str, Task]:
    tasks = [
        Task("still_water", "still_water", recipe="still_water", description="no current, Euclidean partition"),
        Task(
            "default",
            "default",
            recipe="default",
            description="rotary tide (0.12, 0.05) m/s + 0.15 m/s turning every 900 s, warped partition",
        ),
        Task(
            "strong_current",
            "strong_current",
            recipe="strong_current",
            description="rotary tide of half the metric speed: (0.3, 0.1) + 0.2 m/s, warped partition",
        ),
        Task(
            "vortex",
            "vortex",
            recipe="vortex",
            description="Lamb–Oseen vortex at Q's centre (Γ = 29.5 m²/s, r_c = 10 m), travel-time partition",
        ),
        Task(
            "double_gyre",
            "double_gyre",
            recipe="double_gyre",
            description="time-periodic double gyre (A = 0.125 m/s, ε = 0.1, 600 s), travel-time partition",
        ),
        Task(
            "coastal",
            "coastal",
            recipe="coastal",
            description="island of radius 8 m in a tidal stream (0.05 + 0.25 m/s, 600 s), travel-time partition",
        ),
        # held-out currents: the presets' set-up in a flow no recipe trains on (peaks below U = 1 m/s)
        Task(
            "vortex_offcentre",
            "vortex",
            {"current": {"centre": (20.0, 40.0)}},
            recipe="vortex",
            held_out=True,
            description="the vortex moved to (20, 40) m (peak 0.35 m/s)",
        ),
        Task(
            "vortex_strong_cw",
            "vortex",
            {"current": {"centre": (35.0, 25.0), "circulation": -45.0, "core_radius": 8.0}},
            recipe="vortex",
            held_out=True,
            description="a clockwise vortex, Γ = −45 m²/s, r_c = 8 m at (35, 25) m (peak 0.62 m/s)",
        ),
        Task(
            "double_gyre_fast",
            "double_gyre",
            {"current": {"period": 300.0, "amplitude": 0.15}, "metric": {"time_step": 10.0}},
            recipe="double_gyre",
            held_out=True,
            description="the double gyre at half the period (300 s) and A = 0.15 m/s (peak 0.36 m/s), "
            "the current sampled every 10 s",
        ),
        Task(
            "shear_layer",
            "vortex",
            {
                "current": {
                    "kind": "shear",
                    "speed": 0.4,
                    "centre_y": 30.0,
                    "half_width": 12.0,
                    "profile": "tanh",
                    "background": (0.0, 0.0),
                }
            },
            recipe="vortex",
            held_out=True,
            description="a tanh shear layer, −0.4 → +0.4 m/s along x across y = 30 m (half-width 12 m), "
            "in the vortex preset's set-up",
        ),
        Task(
            "dataset",
            "dataset",
            grid_cells=32,
            max_cycles=600,
            recipe="dataset",
            data="ocean_dataset",
            description="8 × 10 m ASVs on the gridded tidal race of examples/ocean_dataset.py (30 × 30 km, land "
            "from the data), 600 s on a 32² grid as the example runs it",
        ),
    ]
    return {task.name: task for task in tasks}


#: Every task of the benchmark by name.
TASKS: dict[str, Task] = _tasks()

#: Suites: name → task names. ``all`` is the leaderboard's; ``data`` is opt-in (module docstring).
SUITES: dict[str, tuple[str, ...]] = {
    "uniform": ("still_water", "default", "strong_current"),
    "spatial": ("vortex", "double_gyre", "coastal"),
    "heldout": ("vortex_offcentre", "vortex_strong_cw", "double_gyre_fast", "shear_layer"),
    "data": ("dataset",),
}
SUITES["all"] = SUITES["uniform"] + SUITES["spatial"] + SUITES["heldout"]

#: The suites of the leaderboard page, each with its own aggregates (``all`` too).
DEFAULT_SUITES = ("uniform", "spatial", "heldout")


def suite_tasks(suite: str) -> tuple[Task, ...]:
    """The tasks of a suite.

    Raises:
        KeyError: an unknown suite, naming the known ones.
    """
    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}; known: {sorted(SUITES)}")
    return tuple(TASKS[name] for name in SUITES[suite])


def quick(task: Task) -> Task:
    """A few-second check of a task (16² grid, 20 decisions, 2 seeds, tiny references): not the protocol."""
    return task.replace(
        grid_cells=16,
        max_cycles=min(task.max_cycles or 20, 20),
        seeds=task.seeds[:2],
        reference_samples=2,
        restarts=2,
        iterations=15,
    )


# ---------------------------------------------------------------------------------------- statistics
def iqm(scores: FloatArray) -> float:
    """The interquartile mean of every run of every task: ``scipy.stats.trim_mean(scores, 0.25, axis=None)``,
    the mean of the pooled scores once ⌊n/4⌋ of the lowest and of the highest are cut (rliable's
    ``aggregate_iqm``).
    """
    values = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    cut = int(0.25 * values.size)
    return float(values[cut : values.size - cut].mean())


def _iqm_rows(samples: FloatArray) -> FloatArray:
    """:func:`iqm` of each row of ``samples`` (reps, n)."""
    ordered = np.sort(samples, axis=1)
    cut = int(0.25 * ordered.shape[1])
    return ordered[:, cut : ordered.shape[1] - cut].mean(axis=1)


def _task_improvement(x: FloatArray, y: FloatArray) -> FloatArray:
    """P(X < Y) + ½ P(X = Y) per task (lower cost is better): x (..., nx, m), y (..., ny, m) → (..., m)."""
    less = x[..., :, None, :] < y[..., None, :, :]
    ties = x[..., :, None, :] == y[..., None, :, :]
    return (less + 0.5 * ties).mean(axis=(-3, -2))


def probability_of_improvement(x: FloatArray, y: FloatArray) -> float:
    """Probability that policy X scores better (a lower cost) than Y on a task, averaged over tasks.

    ``x`` (runs_x, tasks) and ``y`` (runs_y, tasks) are costs; on each task P(X < Y) + ½ P(X = Y) is the
    Mann–Whitney U of the pairs over nx·ny, rliable's ``probability_of_improvement`` on the negated scores
    (rliable's scores are higher-is-better; its 0.5 for identical columns is what the formula gives).
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be (runs, tasks) with the same tasks, got {x.shape} and {y.shape}")
    return float(_task_improvement(x, y).mean())


def _resample(rng: np.random.Generator, scores: FloatArray, reps: int) -> FloatArray:
    """``reps`` stratified resamples of ``scores`` (runs, tasks): runs drawn with replacement within each task."""
    runs, tasks = scores.shape
    indices = rng.integers(0, runs, size=(reps, runs, tasks))
    return scores[indices, np.arange(tasks)[None, None, :]]


def stratified_bootstrap_ci(
    statistic: str,
    x: FloatArray,
    y: FloatArray | None = None,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
    seed: int | Sequence[int] = BOOTSTRAP_SEED,
    chunk: int = 5000,
) -> tuple[float, float, float]:
    """A point estimate and its percentile interval from the stratified bootstrap (rliable's
    ``get_interval_estimates`` with ``method="percentile"``).

    ``statistic`` is ``"iqm"`` (of ``x``), ``"mean"`` (of ``x``) or ``"poi"`` (:func:`probability_of_improvement`
    of ``x`` over ``y``; the two are resampled independently, rliable's ``StratifiedIndependentBootstrap``).
    Each replication draws, within every task (column), as many runs as there are with replacement; the
    interval is the (1 − confidence)/2 and (1 + confidence)/2 percentiles of the replications (numpy's linear
    interpolation, as ``arch``'s ``conf_int``). ``seed`` fixes the generator, so an interval is reproducible.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) array, got shape {x.shape}")
    rng = np.random.default_rng(seed)
    values = []
    if statistic in ("iqm", "mean"):
        point = iqm(x) if statistic == "iqm" else float(x.mean())
        for start in range(0, reps, chunk):
            sample = _resample(rng, x, min(chunk, reps - start)).reshape(min(chunk, reps - start), -1)
            values.append(_iqm_rows(sample) if statistic == "iqm" else sample.mean(axis=1))
    elif statistic == "poi":
        if y is None:
            raise ValueError("the probability of improvement needs y")
        y = np.asarray(y, dtype=np.float64)
        point = probability_of_improvement(x, y)
        for start in range(0, reps, chunk):
            n = min(chunk, reps - start)
            values.append(_task_improvement(_resample(rng, x, n), _resample(rng, y, n)).mean(axis=-1))
    else:
        raise ValueError(f"statistic must be 'iqm', 'mean' or 'poi', got {statistic!r}")
    alpha = (1.0 - confidence) / 2.0
    with np.errstate(invalid="ignore"):
        lower, upper = np.percentile(np.concatenate(values), [100 * alpha, 100 * (1 - alpha)])
    return point, float(lower), float(upper)


def _stream(seed: int, *labels: str) -> list[int]:
    """A generator seed of its own per policy and statistic: an interval does not depend on the other rows."""
    return [seed, *(zlib.crc32(label.encode()) for label in labels)]


# ---------------------------------------------------------------------------------------- results
@dataclass
class SuiteResult:
    """The scores of a suite run, and the aggregates computed from them.

    Attributes:
        suite: the suite's name (or ``"custom"``).
        tasks: the tasks scored, in order.
        entries: the policies (rows), in order: baselines, then the other policies.
        scores: one row per (policy, task, seed): the scores of :data:`SCORES`, ``final_H_over_HCVT``,
            ``integrated_H_over_HCVT_s``, ``failed``, and ``model`` (the policy that ran: the recipe row's
            shipped policy on that task).
        quick: the tasks were :func:`quick` checks, not the protocol's.
        bootstrap_reps, bootstrap_seed: the bootstrap's replications and seed.
        notes: what else the tables say (skipped tasks, interfaces).
    """

    suite: str
    tasks: tuple[Task, ...]
    entries: list[str]
    scores: list[dict[str, Any]]
    quick: bool = False
    bootstrap_reps: int = BOOTSTRAP_REPS
    bootstrap_seed: int = BOOTSTRAP_SEED
    notes: list[str] = field(default_factory=list)

    def scored_tasks(self, entry: str, tasks: Iterable[Task] | None = None) -> list[str]:
        names = [t.name for t in (tasks if tasks is not None else self.tasks)]
        present = {row["task"] for row in self.scores if row["policy"] == entry}
        return [name for name in names if name in present]

    def matrix(self, entry: str, score: str, tasks: Iterable[Task] | None = None) -> FloatArray | None:
        """(seeds, tasks) of one score of a policy (a failure as +∞), None unless it ran on every task."""
        tasks = list(tasks if tasks is not None else self.tasks)
        columns = []
        for task in tasks:
            rows = sorted(
                (r for r in self.scores if r["policy"] == entry and r["task"] == task.name), key=lambda r: r["seed"]
            )
            if not rows:
                return None
            column = np.array([float(r[score]) for r in rows], dtype=np.float64)
            columns.append(np.where(np.isfinite(column), column, np.inf))
        if len({len(c) for c in columns}) != 1:
            return None
        return np.stack(columns, axis=1)

    def aggregates(self, tasks: Iterable[Task] | None = None) -> list[dict[str, Any]]:
        """One row per policy: the IQM of each score and the probability of improvement over ``adaptive``,
        each with its interval; a policy not scored on every task gets none (``tasks`` says how many), one
        scored on none no row.
        """
        tasks = list(tasks if tasks is not None else self.tasks)
        out = []
        for entry in self.entries:
            done = self.scored_tasks(entry, tasks)
            if not done:
                continue  # not run on any of these tasks (the notes say why)
            row: dict[str, Any] = {"policy": entry, "tasks": f"{len(done)}/{len(tasks)}"}
            failures = [r for r in self.scores if r["policy"] == entry and r["task"] in done and r["failed"]]
            row["runs"] = sum(1 for r in self.scores if r["policy"] == entry and r["task"] in done)
            row["failures"] = len(failures)
            for score in SCORES:
                x = self.matrix(entry, score, tasks)
                reference = self.matrix(POI_BASELINE, score, tasks)
                keys = (f"iqm_{score}", f"poi_{score}")
                for key in keys:
                    row[key] = row[f"{key}_lo"] = row[f"{key}_hi"] = math.nan
                if x is None:
                    continue
                seed = _stream(self.bootstrap_seed, entry, score, "iqm")
                row[keys[0]], row[f"{keys[0]}_lo"], row[f"{keys[0]}_hi"] = stratified_bootstrap_ci(
                    "iqm", x, reps=self.bootstrap_reps, seed=seed
                )
                if reference is not None:
                    seed = _stream(self.bootstrap_seed, entry, score, "poi")
                    row[keys[1]], row[f"{keys[1]}_lo"], row[f"{keys[1]}_hi"] = stratified_bootstrap_ci(
                        "poi", x, reference, reps=self.bootstrap_reps, seed=seed
                    )
            out.append(row)
        return out

    def per_task(self) -> list[dict[str, Any]]:
        """Per task and policy: the mean of each score over the seeds with its bootstrap interval."""
        out = []
        for task in self.tasks:
            for entry in self.entries:
                rows = [r for r in self.scores if r["policy"] == entry and r["task"] == task.name]
                if not rows:
                    continue
                row: dict[str, Any] = {
                    "task": task.name,
                    "policy": entry,
                    "model": rows[0]["model"],
                    "n_seeds": len(rows),
                    "failures": sum(bool(r["failed"]) for r in rows),
                }
                for score in (*SCORES, "final_H_over_HCVT", "integrated_H_over_HCVT_s"):
                    column = np.array([float(r[score]) for r in rows], dtype=np.float64)[:, None]
                    column = np.where(np.isfinite(column), column, np.inf)
                    seed = _stream(self.bootstrap_seed, entry, task.name, score)
                    row[score], row[f"{score}_lo"], row[f"{score}_hi"] = stratified_bootstrap_ci(
                        "mean", column, reps=min(self.bootstrap_reps, 10_000), seed=seed
                    )
                out.append(row)
        return out

    @classmethod
    def load(cls, folder: str | Path) -> SuiteResult:
        """The result a suite run wrote into ``folder`` (``suite.yml`` and ``scores.csv``)."""
        import yaml

        folder = Path(folder)
        with open(folder / "suite.yml", encoding="utf-8") as stream:
            meta = yaml.safe_load(stream)
        tasks = tuple(Task(**{k: (tuple(v) if k == "seeds" else v) for k, v in t.items()}) for t in meta["tasks"])
        with open(folder / "scores.csv", newline="", encoding="utf-8") as stream:
            scores = []
            for row in csv.DictReader(stream):
                parsed: dict[str, Any] = dict(row)
                parsed["seed"] = int(row["seed"])
                parsed["failed"] = row["failed"] == "True"
                for key in (*SCORES, "final_H_over_HCVT", "integrated_H_over_HCVT_s"):
                    parsed[key] = float(row[key]) if row[key] not in ("", "nan") else math.nan
                scores.append(parsed)
        return cls(
            meta["suite"],
            tasks,
            list(meta["entries"]),
            scores,
            bool(meta.get("quick")),
            int(meta["bootstrap"]["reps"]),
            int(meta["bootstrap"]["seed"]),
            list(meta.get("notes") or []),
        )


SCORE_COLUMNS = (
    "policy",
    "task",
    "seed",
    "model",
    *SCORES,
    "final_H_over_HCVT",
    "integrated_H_over_HCVT_s",
    "failed",
    "failure",
)

AGGREGATE_COLUMNS = (
    "policy",
    "tasks",
    "runs",
    "failures",
    *(f"{kind}_{score}{suffix}" for score in SCORES for kind in ("iqm", "poi") for suffix in ("", "_lo", "_hi")),
)

TASK_COLUMNS = (
    "task",
    "policy",
    "model",
    "n_seeds",
    "failures",
    *(
        f"{score}{suffix}"
        for score in (*SCORES, "final_H_over_HCVT", "integrated_H_over_HCVT_s")
        for suffix in ("", "_lo", "_hi")
    ),
)


# ---------------------------------------------------------------------------------------- scoring
def _reference_key(records: Sequence[Any], task: Task, overrides: dict[str, Any]) -> str:
    """A digest of everything :func:`baselines.evaluate.solve_references` reads: the preset and overrides, the
    reference settings, each seed's first record (times, density, current) and the warm starts.
    """
    digest = hashlib.sha1()
    digest.update(
        json.dumps(
            [task.scenario, overrides, task.reference_samples, task.restarts, task.iterations],
            sort_keys=True,
            default=str,
        ).encode()
    )
    for seed in sorted({r.seed for r in records}):
        base = next(r for r in records if r.seed == seed)
        digest.update(f"{seed}:{base.policy}".encode())
        for array in (base.times, base.density_grid, base.current):
            digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        for r in records:
            if r.seed == seed and r.policy in ("lloyd_clairvoyant", "adaptive") and not r.failed:
                digest.update(r.policy.encode())
                digest.update(np.ascontiguousarray(r.final_positions, dtype=np.float64).tobytes())
    return digest.hexdigest()[:20]


def _references(
    records: Sequence[Any], task: Task, overrides: dict[str, Any], workers: int, progress: bool, cache: Path | None
) -> Any:
    """:func:`baselines.evaluate.solve_references`, kept in ``cache/references`` by the digest of its inputs."""
    from baselines.evaluate import solve_references

    path = None
    if cache is not None:
        path = Path(cache) / "references" / f"{task.name}_{_reference_key(records, task, overrides)}.pkl"
        if path.exists():
            with open(path, "rb") as stream:
                return pickle.load(stream)
    references = solve_references(
        records, task.scenario, overrides, task.reference_samples, task.restarts, task.iterations, workers, progress
    )
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
        with open(partial, "wb") as stream:
            pickle.dump(references, stream)
        os.replace(partial, path)
    return references


def _task_header(task: Task, overrides: dict[str, Any], references: Any, quick_run: bool) -> str:
    from baselines.episodes import make_env

    config = make_env(task.scenario, overrides).config
    first = task.seeds[0]
    final = references.final[first]
    return "\n".join(
        [
            f"# Task `{task.name}` (preset `{task.scenario}`){' — QUICK CHECK, not the protocol' if quick_run else ''}",
            "",
            f"{task.description}. Seeds {', '.join(map(str, task.seeds))}; {config.max_cycles} decisions of "
            f"{config.control_period:g} s ({config.episode_duration:g} s), grid {config.grid_cells}², n = "
            f"{config.n_vessels}, metric `{config.metric.kind}` (U = {config.metric.speed:g} m/s).",
            f"Overrides: `{json.dumps(_plain(overrides), default=str)}`.",
            f"H_CVT at the end (seed {first}): {final.cost:.6g}; H*: {final.refined_cost:.6g} (H*/H_CVT = "
            f"{final.refined_cost / final.cost:.4f}); {task.restarts} restarts, {task.reference_samples} reference "
            f"times, {task.iterations} Lloyd iterations at most.",
            "Intervals: 95 % Student t over seeds.",
        ]
    )


def _write_task(
    folder: Path,
    task: Task,
    overrides: dict[str, Any],
    records: Sequence[Any],
    references: Any,
    rows: list[dict[str, Any]],
    episode_rows: list[dict[str, Any]],
    quick_run: bool,
    figures: bool,
) -> None:
    """The evaluation's own outputs for one task (``baselines.evaluate.write_tables``' table, the episodes, the
    references; the first seed's figures with ``figures``).
    """
    from baselines.evaluate import write_tables

    folder.mkdir(parents=True)
    write_tables(rows, folder, _task_header(task, overrides, references, quick_run))
    with open(folder / "episodes.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(episode_rows[0]))
        writer.writeheader()
        writer.writerows(episode_rows)
    references_data = {
        str(seed): {
            "t": references.times[seed].tolist(),
            "H_CVT": references.costs[seed].tolist(),
            "H_star": references.refined[seed],
        }
        for seed in references.times
    }
    (folder / "references.json").write_text(json.dumps(references_data, indent=1), encoding="utf-8")
    if figures:
        from baselines import figures as figure_module

        first = records[0].seed
        times, costs, _ = references.of(first)
        figure_module.write_all([r for r in records if r.seed == first], times, costs, folder, animation=False)


@dataclass(frozen=True)
class _Entry:
    """A row of the suite: a policy made per task (None: not scored on that task)."""

    name: str
    contender: Callable[[Task], Any]  # task → (contender name, factory env → policy, interface) or None


def _contender_of(name: str, policy: Any) -> tuple[str, Callable[[Any], Any], dict[str, Any]]:
    from baselines.policy import as_factory

    return name, as_factory(policy, name), dict(getattr(policy, "env_overrides", {}) or {})


def _zoo_contender(name: str, folder: str | Path | None) -> tuple[str, Callable[[Any], Any], dict[str, Any]]:
    from training import zoo

    factory = zoo.load(name, folder)
    return _contender_of(name, factory)


def _fits(task: Task, interface: Mapping[str, Any], data_dir: Path | None) -> bool:
    """Whether a shipped policy's fleet is the task's: the same number of vessels in the same region (a policy
    trained on the 60 m presets is not run on the km-scale data, nor the other way round).
    """
    keys = [key for key in ("n_vessels", "region") if key in interface]
    if not keys:
        return True
    config = task.config(data_dir)
    return all(_plain(getattr(config, key)) == _plain(interface[key]) for key in keys)


def score_suite(
    tasks: Sequence[Task],
    out: str | Path,
    baselines: Sequence[str] = REFERENCE_BASELINES + ("drift",),
    policies: Mapping[str, Any] | None = None,
    zoo: Sequence[str] = (),
    recipes: bool = False,
    suite: str = "custom",
    cache: str | Path | None = None,
    zoo_dir: str | Path | None = None,
    workers: int = 2,
    progress: bool = True,
    figures: bool = False,
    quick_run: bool = False,
    bootstrap_reps: int = BOOTSTRAP_REPS,
    bootstrap_seed: int = BOOTSTRAP_SEED,
    arguments: Mapping[str, Any] | None = None,
) -> SuiteResult:
    """Score policies on every task of a suite and write the tables into ``out`` (replaced whole at the end).

    Args:
        tasks: the tasks (:func:`suite_tasks`; :func:`quick` copies for a check).
        out: the output folder (refused if it holds anything but a previous run's outputs).
        baselines: baseline names; :data:`REFERENCE_BASELINES` are always added (the references need them).
        policies: name → a policy (a :class:`~baselines.policy.Policy`, a callable observations → actions, an
            ``ArrayPolicy``, or a factory env → policy marked by ``policy_factory``), the same on every task; its
            ``env_overrides`` attribute, if any, is the interface it runs with.
        zoo: names of shipped policies (:mod:`training.zoo`), each run on every task.
        recipes: also a row :data:`RECIPE_ENTRY`: on each task, the shipped policy of its recipe
            (``ppo-<recipe>``; a task without one is left out of that row).
        suite: the suite's name for the tables.
        cache: a folder for the baselines' episode records and the references (reused by later runs).
        zoo_dir: the weights folder of :mod:`training.zoo` (default: the shipped one).
        workers: processes for the baselines' episodes and the references.
        progress: tqdm bars (tasks, episodes, references).
        figures: also the first seed's figures per task.
        quick_run: mark the tables as a check (the tasks are :func:`quick` copies).
        bootstrap_reps, bootstrap_seed: the stratified bootstrap's replications and seed.
        arguments: recorded in ``suite.yml``.

    Raises:
        ValueError: an unknown baseline, a policy name used twice, no task.
        KeyError: an unknown shipped policy.
        FileExistsError: ``out`` is not a previous run's output folder.
        NonFiniteResultError: a reference is not finite and positive (``out`` is left as it was).
    """
    from baselines.episodes import POLICY_FACTORIES
    from baselines.evaluate import Contender, collect_records, score_records
    from baselines.outputs import check_replaceable, staged_folder

    if not tasks:
        raise ValueError("no task to score")
    if len({t.name for t in tasks}) < len(tasks):
        raise ValueError(f"tasks named twice: {[t.name for t in tasks]}")
    unknown = [b for b in baselines if b not in POLICY_FACTORIES]
    if unknown:
        raise ValueError(f"unknown baselines {unknown}; known: {list(POLICY_FACTORIES)}")
    chosen = set(baselines) | set(REFERENCE_BASELINES)
    baselines = [b for b in POLICY_FACTORIES if b in chosen]  # adaptive first: the references' base episodes
    policies = dict(policies or {})
    names = list(baselines) + list(policies) + list(zoo) + ([RECIPE_ENTRY] if recipes else [])
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"policy names used twice: {repeated}")
    out = Path(out)
    cache = Path(cache) if cache is not None else None
    if cache is not None and cache.resolve().is_relative_to(out.resolve()):
        raise ValueError(f"the cache {cache} must not be inside the output folder {out} (it is replaced whole)")
    check_replaceable(out)

    entries = [_Entry(b, lambda task: None) for b in baselines]
    for name, policy in policies.items():
        made = _contender_of(name, policy)
        entries.append(_Entry(name, lambda task, made=made: made))
    data_dir = cache / "data" if cache else None
    for name in zoo:
        made = _zoo_contender(name, zoo_dir)  # loaded once, before anything runs: an unknown name fails here
        entries.append(_Entry(name, lambda task, made=made: made if _fits(task, made[2], data_dir) else None))
    notes: list[str] = []
    if recipes:
        from training import zoo as zoo_module

        shipped = set(zoo_module.names(zoo_dir))
        loaded: dict[str, Any] = {}

        def recipe(task: Task) -> Any:
            name = f"ppo-{task.recipe}" if task.recipe else None
            if name is None or name not in shipped:
                return None
            if name not in loaded:
                loaded[name] = _zoo_contender(name, zoo_dir)
            return loaded[name] if _fits(task, loaded[name][2], data_dir) else None

        entries.append(_Entry(RECIPE_ENTRY, recipe))
        missing = [t.name for t in tasks if not (t.recipe and f"ppo-{t.recipe}" in shipped)]
        if missing:
            notes.append(f"{RECIPE_ENTRY}: no shipped weights for the recipe of {', '.join(missing)}.")

    scores: list[dict[str, Any]] = []
    failures: list[str] = []
    interfaces: dict[str, dict[str, Any]] = {}
    skipped: dict[str, list[str]] = {}
    started = time.perf_counter()
    with staged_folder(out) as folder:
        for task in tqdm(tasks, desc=f"suite {suite}", unit="task", disable=not progress):
            overrides = task.scenario_overrides(data_dir)
            contenders: dict[str, Any] = {}
            rows_of: dict[str, str] = {}
            for entry in entries[len(baselines) :]:
                made = entry.contender(task)
                if made is None:
                    skipped.setdefault(entry.name, []).append(task.name)
                    continue
                name, factory, interface = made
                contenders.setdefault(name, Contender(name, factory, interface))
                rows_of[entry.name] = name
                if interface:
                    interfaces[name] = interface
            records = collect_records(
                task.scenario,
                overrides,
                baselines,
                list(task.seeds),
                list(contenders.values()),
                workers,
                0,
                progress,
                cache / "episodes" if cache else None,
            )
            references = _references(records, task, overrides, workers, progress, cache)
            rows, episode_rows = score_records(records, references)
            _write_task(
                folder / task.name, task, overrides, records, references, rows, episode_rows, quick_run, figures
            )
            by_policy: dict[str, list[tuple[Any, dict[str, Any]]]] = {}
            for record, episode in zip(records, episode_rows, strict=True):
                by_policy.setdefault(record.policy, []).append((record, episode))
            for entry in entries:
                model = entry.name if entry.name in baselines else rows_of.get(entry.name)
                if model is None:
                    continue
                for record, episode in by_policy[model]:
                    duration = float(record.times[-1] - record.times[0]) if len(record.times) > 1 else math.nan
                    failed = bool(episode["failed"])
                    if failed and model != "random":
                        failures.append(f"{task.name}, {model}, seed {record.seed}: {episode['failure']}")
                    scores.append(
                        {
                            "policy": entry.name,
                            "task": task.name,
                            "seed": int(record.seed),
                            "model": model,
                            "final_H_over_Hstar": math.inf if failed else episode["final_ratio_star"],
                            "mean_H_over_HCVT": math.inf if failed else episode["integrated_ratio"] / duration,
                            "final_H_over_HCVT": math.inf if failed else episode["final_ratio"],
                            "integrated_H_over_HCVT_s": math.inf if failed else episode["integrated_ratio"],
                            "failed": failed,
                            "failure": episode["failure"],
                        }
                    )
        for name, missed in skipped.items():
            if name != RECIPE_ENTRY:  # its note says which recipes have no weights
                notes.append(f"{name}: not run on {', '.join(missed)} (trained for another fleet or region).")
        if interfaces:
            notes.append(
                "Policies with an interface of their own (the learned ones: their training interface) run with it: "
                + "; ".join(f"{name}: `{json.dumps(_plain(v), default=str)}`" for name, v in interfaces.items())
                + "."
            )
        result = SuiteResult(
            suite,
            tuple(tasks),
            [e.name for e in entries],
            scores,
            quick_run,
            bootstrap_reps,
            bootstrap_seed,
            notes,
        )
        _write_suite(folder, result, arguments or {}, time.perf_counter() - started, workers, failures)
    return result


# ---------------------------------------------------------------------------------------- tables
def _number(value: float, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if math.isinf(value):
        return "∞"
    return f"{value:.{digits}f}"


def _with_interval(row: Mapping[str, Any], key: str, digits: int = 3) -> str:
    value, lo, hi = row.get(key, math.nan), row.get(f"{key}_lo", math.nan), row.get(f"{key}_hi", math.nan)
    if value is None or math.isnan(value):
        return "–"
    if math.isnan(lo) or math.isnan(hi):
        return _number(value, digits)
    return f"{_number(value, digits)} [{_number(lo, digits)}, {_number(hi, digits)}]"


def _csv(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(columns))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, "") for k in columns})


def aggregate_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The Markdown lines of the aggregates (:meth:`SuiteResult.aggregates`)."""
    lines = [
        "| policy | IQM final H/H* | IQM (1/T)∫H/H_CVT dt | P(better than adaptive), final H/H* | "
        "P(better than adaptive), (1/T)∫H/H_CVT dt | tasks | failures |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['policy']} | {_with_interval(row, 'iqm_final_H_over_Hstar')} | "
            f"{_with_interval(row, 'iqm_mean_H_over_HCVT')} | {_with_interval(row, 'poi_final_H_over_Hstar', 2)} | "
            f"{_with_interval(row, 'poi_mean_H_over_HCVT', 2)} | {row['tasks']} | {row['failures']} |"
        )
    return lines


def task_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The Markdown lines of the per-task means (:meth:`SuiteResult.per_task`)."""
    lines = [
        "| task | policy | final H/H* | (1/T)∫H/H_CVT dt | final H/H_CVT | ∫H/H_CVT dt (s) | seeds | failures |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        name = row["policy"] if row["model"] == row["policy"] else f"{row['policy']}: {row['model']}"
        lines.append(
            f"| {row['task']} | {name} | {_with_interval(row, 'final_H_over_Hstar')} | "
            f"{_with_interval(row, 'mean_H_over_HCVT')} | {_number(row['final_H_over_HCVT'])} | "
            f"{_number(row['integrated_H_over_HCVT_s'], 1)} | {row['n_seeds']} | {row['failures']} |"
        )
    return lines


STATISTICS_TEXT = (
    "IQM: the interquartile mean of the pooled (task, seed) runs (`scipy.stats.trim_mean(·, 0.25)`); P(better than "
    "adaptive): on each task P(X < Y) + ½ P(X = Y) over the pairs of seeds, averaged over tasks (0.5 = no "
    "difference); both as `rliable` computes them, lower cost being better. Intervals: 95 % percentile intervals of "
    "the stratified bootstrap (seeds resampled within each task; {reps:,} replications, seed {seed}). Per task: the "
    "mean over seeds with its bootstrap interval. A failed episode scores ∞."
)


def _write_suite(
    folder: Path, result: SuiteResult, arguments: Mapping[str, Any], seconds: float, workers: int, failures: list[str]
) -> None:
    import yaml

    aggregates = result.aggregates()
    per_task = result.per_task()
    _csv(folder / "results.csv", AGGREGATE_COLUMNS, aggregates)
    _csv(folder / "tasks.csv", TASK_COLUMNS, per_task)
    _csv(folder / "scores.csv", SCORE_COLUMNS, result.scores)
    lines = [
        f"# Suite `{result.suite}`: {len(result.entries)} policies on {len(result.tasks)} "
        f"task{'s' if len(result.tasks) != 1 else ''}" + (" — QUICK CHECK, not the protocol" if result.quick else ""),
        "",
        f"Tasks: {', '.join(f'`{t.name}`' for t in result.tasks)} (per-task tables in the task folders). "
        f"Scores: final H/H* and (1/T)∫H/H_CVT dt, lower is better, 1 = the reference.",
        STATISTICS_TEXT.format(reps=result.bootstrap_reps, seed=result.bootstrap_seed),
        f"Wall time: {seconds:.0f} s on {workers} workers.",
        *result.notes,
        "",
        "## Aggregates",
        "",
        *aggregate_table(aggregates),
        "",
        "## Per task",
        "",
        *task_table(per_task),
    ]
    if failures:
        lines += ["", "## Failed episodes", "", *(f"* {text}" for text in dict.fromkeys(failures))]
    (folder / "results.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with open(folder / "suite.yml", "w", encoding="utf-8") as stream:
        yaml.safe_dump(
            {
                "suite": result.suite,
                "quick": result.quick,
                "entries": result.entries,
                "tasks": [t.describe() for t in result.tasks],
                "fingerprints": {t.name: _safe_fingerprint(t) for t in result.tasks},
                "bootstrap": {"reps": result.bootstrap_reps, "seed": result.bootstrap_seed, "confidence": CONFIDENCE},
                "notes": result.notes,
                "arguments": _plain(dict(arguments)),
                "seconds": round(seconds, 1),
            },
            stream,
            sort_keys=False,
            allow_unicode=True,
        )


def _safe_fingerprint(task: Task) -> str:
    try:
        return task.fingerprint()
    except (OSError, ImportError, ValueError, TypeError) as error:
        return f"unavailable ({type(error).__name__})"


# ---------------------------------------------------------------------------------------- leaderboard
LEADERBOARD_PAGE = Path("docs") / "leaderboard.md"
LEADERBOARD_RESULTS = Path("outputs") / "suite" / "leaderboard"


def _overrides_text(task: Task) -> str:
    if not task.overrides:
        return "–"
    return "`" + json.dumps(_plain(task.overrides), separators=(", ", ": ")) + "`"


def protocol_text(suites: Sequence[str] = DEFAULT_SUITES) -> list[str]:
    """The protocol's description, the top of the leaderboard page."""
    lines = [
        "## The protocol",
        "",
        "**Tasks.** A task is a frozen evaluation configuration (`training.suite.TASKS`): a scenario preset, "
        "overrides (a held-out current), the evaluation grid and episode length, the evaluation seeds and the "
        "accuracy of the references. The held-out tasks put the presets' fleet in currents no training recipe "
        "uses (every peak below the metric speed U = 1 m/s).",
        "",
        "| task | suite | preset | overrides | grid | decisions | recipe | what it is |",
        "|---|---|---|---|---|---|---|---|",
    ]
    listed = [name for suite in (*suites, "data") for name in SUITES[suite]]
    for name in dict.fromkeys(listed):
        task = TASKS[name]
        suite = next(s for s in (*suites, "data") if name in SUITES[s])
        decisions = task.max_cycles or _preset_cycles(task.scenario)
        lines.append(
            f"| `{task.name}` | {suite} | `{task.scenario}` | {_overrides_text(task)} | {task.grid_cells}² | "
            f"{decisions} | {task.recipe or '–'}{' (held out)' if task.held_out else ''} | {task.description} |"
        )
    lines += [
        "",
        f"**Seeds.** Every task is scored on seeds {EVALUATION_SEEDS[0]}–{EVALUATION_SEEDS[-1]}: no training "
        "run resets to them (a run's env copies are seeded with its seed + the copy's index at their first reset and "
        "go on with their own random streams, its periodic evaluations with seed + 10 000). H_CVT(t) is solved at "
        "9 times per seed (16 random restarts plus warm starts, 100 Lloyd iterations at most); H* descends H from "
        "the final one. The references are solved from the paper's "
        "controller's episodes (`adaptive`, warm starts from `adaptive` and `lloyd_clairvoyant`), which every suite "
        "run includes, so every policy is divided by the same references.",
        "",
        "**Scores** (per episode, lower is better, 1 = the reference): the final H/H*, and (1/T)∫H/H_CVT dt, the "
        "time-averaged ratio to the best centroidal configuration (T the episode's duration, so tasks of different "
        "lengths weigh alike; ∫H/H_CVT dt in s is in the tables too). Episodes are run and scored by "
        "`baselines.evaluate`'s own machinery; an episode that fails scores ∞.",
        "",
        "**Statistics.** "
        + STATISTICS_TEXT.format(reps=BOOTSTRAP_REPS, seed=BOOTSTRAP_SEED).replace(
            "Per task: the mean over seeds with its bootstrap interval. ", ""
        )
        + " The `ppo (each task's recipe)` row runs, on each task, the shipped policy trained on the task's preset "
        "(held-out tasks: the preset they vary).",
        "",
        f"**Suites.** {'; '.join(f'`{s}`: ' + ', '.join(SUITES[s]) for s in (*suites, 'all'))}. "
        "`data` (`dataset`) is left out of `all`: it needs the `ocean` extra (xarray, netCDF4) and the NetCDF file "
        "`examples/ocean_dataset.py` writes (built into the cache on first use), and its km-scale episodes cost "
        "about ten times the others'; score it with `--suite data`.",
        "",
        "**Commands.**",
        "",
        "```bash",
        "python -m training.suite --suite spatial --policy mine=my_module:make_policy --out outputs/suite/mine",
        "python -m training.suite --suite all --zoo ppo-vortex --recipes --out outputs/suite/zoo",
        "python -m training.suite leaderboard            # every baseline and shipped policy; rewrites this page",
        "python -m training.suite leaderboard --no-run   # this page from the results already written",
        "python -m training.suite list                   # the tasks and suites",
        "```",
        "",
        "`--policy NAME=MODULE:ATTR` is `baselines.evaluate`'s (ATTR is called with each episode's env; its "
        "`env_overrides` attribute sets the interface). Baseline episodes and references are cached "
        "(`--cache`, default `outputs/suite/cache`), so scoring one more policy reruns only its own episodes.",
    ]
    return lines


def _preset_cycles(scenario: str) -> int:
    from flowcov_env.scenarios import SCENARIOS

    return SCENARIOS[scenario]().max_cycles if scenario in SCENARIOS else 0


def _shipped_text(zoo_dir: str | Path | None) -> list[str]:
    from training import zoo

    index = zoo.read_index(zoo_dir)
    lines = ["## Shipped policies", ""]
    if not index:
        return lines + [
            "None yet: `python -m training.zoo publish RUN_DIR --name ppo-<scenario>` copies a finished run's model "
            "into `training/weights/` and records it in `training/weights/index.yml`.",
        ]
    lines += [
        "`training.zoo.load(NAME)` (or `--zoo NAME`, or `--policy x=training.zoo:NAME_WITH_UNDERSCORES`) loads one "
        "without training.",
        "",
        "| name | scenario | algorithm | training seed | agent-steps | model | commit | command |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, entry in index.items():
        lines.append(
            f"| `{name}` | {entry.get('scenario')} | {entry.get('algorithm')} | {entry.get('seed')} | "
            f"{entry.get('agent_steps', 0):,} | {entry.get('model')} | `{str(entry.get('git_commit'))[:10]}` | "
            f"`{entry.get('command')}` |"
        )
    return lines


def write_leaderboard(
    page: str | Path = LEADERBOARD_PAGE,
    result: SuiteResult | None = None,
    suites: Sequence[str] = DEFAULT_SUITES,
    zoo_dir: str | Path | None = None,
) -> Path:
    """Write the leaderboard page (replaced atomically): the protocol, the aggregates of each suite and of all
    of them, the per-task means, the shipped policies. ``result`` None: the results are still to be run.
    """
    page = Path(page)
    lines = [
        "# Leaderboard",
        "",
        "<!-- generated by `python -m training.suite leaderboard`: edit training/suite.py, not this page -->",
        "",
        "Every baseline and every shipped learned policy on the benchmark's tasks, scored by one protocol.",
        "",
        *protocol_text(suites),
        "",
        "## Results",
        "",
    ]
    if result is None:
        lines.append(
            "Not generated yet: `python -m training.suite leaderboard` runs every baseline and every shipped policy "
            "on every task of the suites (hours on 2 cores) and rewrites this page."
        )
    else:
        if result.quick:
            lines += ["**QUICK CHECK — these numbers are not the protocol's (16² grid, 20 decisions, 2 seeds).**", ""]
        lines += [*result.notes, ""] if result.notes else []
        for suite in (*suites, "all"):
            tasks = [t for t in result.tasks if t.name in SUITES[suite]]
            if not tasks:
                continue
            title = f"### `{suite}` ({', '.join(t.name for t in tasks)})"
            lines += [title, "", *aggregate_table(result.aggregates(tasks)), ""]
        lines += ["### Per task", "", *task_table(result.per_task())]
    lines += ["", *_shipped_text(zoo_dir)]
    page.parent.mkdir(parents=True, exist_ok=True)
    partial = page.with_name(f".{page.name}.partial-{os.getpid()}")
    partial.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(partial, page)
    return page


# ---------------------------------------------------------------------------------------- CLI
def _import_policy(spec: str) -> tuple[str, Any]:
    """``NAME=MODULE:ATTR`` → (name, factory env → policy with the attribute's ``env_overrides``)."""
    from baselines.policy import as_policy, policy_factory

    name, _, target = spec.partition("=")
    module, _, attribute = target.partition(":")
    if not (name and module and attribute):
        raise ValueError(f"--policy must be NAME=MODULE:ATTRIBUTE, got {spec!r}")
    try:
        made = getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as error:
        raise ValueError(f"--policy {name}: cannot import {target!r}: {error}") from None

    @policy_factory
    def factory(env: Any, made: Any = made, name: str = name) -> Any:
        return as_policy(made(env), name)

    factory.env_overrides = dict(getattr(made, "env_overrides", {}) or {})
    return name, factory


def _arguments(args: argparse.Namespace) -> dict[str, Any]:
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}


def _names(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _common_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cache", type=Path, default=_default_cache(), help="episode/reference cache (%(default)s)")
    parser.add_argument("--no-cache", action="store_true", help="keep nothing between runs")
    parser.add_argument("--zoo-dir", type=Path, default=None, help="weights folder (default: training/weights)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (2)")
    parser.add_argument(
        "--quick", action="store_true", help="a check: 16² grid, 20 decisions, 2 seeds (not the protocol)"
    )
    parser.add_argument("--figures", action="store_true", help="also each task's figures for its first seed")
    parser.add_argument("--bootstrap-reps", type=int, default=BOOTSTRAP_REPS, help="replications (%(default)s)")
    parser.add_argument("--bootstrap-seed", type=int, default=BOOTSTRAP_SEED, help="the bootstrap's seed (0)")
    parser.add_argument("--no-progress", dest="progress", action="store_false")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m training.suite",
        description="Score policies on the benchmark's task suite (see also: python -m training.suite leaderboard "
        "| list).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--suite", default=None, help=f"one of {sorted(SUITES)} (default: all)")
    parser.add_argument("--tasks", type=_names, default=None, help="comma-separated task names instead of a suite")
    parser.add_argument(
        "--baselines",
        type=_names,
        default=list(REFERENCE_BASELINES) + ["drift"],
        help="comma-separated baselines (adaptive and lloyd_clairvoyant are always run: the references need them)",
    )
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="NAME=MODULE:ATTRIBUTE",
        help="another policy on every task (repeatable), as baselines.evaluate's --policy",
    )
    parser.add_argument("--zoo", action="append", default=[], metavar="NAME", help="a shipped policy (repeatable)")
    parser.add_argument("--recipes", action="store_true", help="a row of each task's shipped recipe policy")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: outputs/suite/<suite>)")
    _common_options(parser)
    return parser


def build_leaderboard_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m training.suite leaderboard",
        description="Score every baseline and every shipped policy on the suites and regenerate the leaderboard page.",
    )
    parser.add_argument("--suites", type=_names, default=list(DEFAULT_SUITES), help="comma-separated suites")
    parser.add_argument("--page", type=Path, default=LEADERBOARD_PAGE, help="the page (%(default)s)")
    parser.add_argument("--results", type=Path, default=LEADERBOARD_RESULTS, help="results folder (%(default)s)")
    parser.add_argument("--no-run", dest="run", action="store_false", help="rewrite the page from --results only")
    _common_options(parser)
    return parser


def _check_common(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.bootstrap_reps < 1:
        parser.error("--bootstrap-reps must be at least 1")


def _leaderboard(argv: Sequence[str]) -> int:
    from baselines.evaluate import NonFiniteResultError
    from baselines.workers import sigterm_as_exit
    from training import zoo

    parser = build_leaderboard_parser()
    args = parser.parse_args(argv)
    _check_common(parser, args)
    unknown = [s for s in args.suites if s not in SUITES]
    if unknown:
        parser.error(f"--suites: unknown {unknown}; known: {sorted(SUITES)}")
    if not args.run:
        result = SuiteResult.load(args.results) if (args.results / "scores.csv").exists() else None
        print(f"wrote {write_leaderboard(args.page, result, args.suites, args.zoo_dir)}")
        return 0
    names = list(dict.fromkeys(n for s in args.suites for n in SUITES[s]))
    tasks = [quick(TASKS[n]) if args.quick else TASKS[n] for n in names]
    with sigterm_as_exit():
        try:
            result = score_suite(
                tasks,
                args.results,
                baselines=ALL_BASELINES,
                zoo=zoo.names(args.zoo_dir),
                recipes=True,
                suite="+".join(args.suites),
                cache=None if args.no_cache else args.cache,
                zoo_dir=args.zoo_dir,
                workers=args.workers,
                progress=args.progress,
                figures=args.figures,
                quick_run=args.quick,
                bootstrap_reps=args.bootstrap_reps,
                bootstrap_seed=args.bootstrap_seed,
                arguments={"command": "leaderboard", **_arguments(args)},
            )
        except NonFiniteResultError as error:
            print(f"error: {error}; {args.results} and {args.page} left as they were", file=sys.stderr)
            return 1
    print(f"wrote {write_leaderboard(args.page, result, args.suites, args.zoo_dir)} (results in {args.results})")
    return 0


def _list() -> int:
    for suite, names in SUITES.items():
        print(f"{suite}: {', '.join(names)}")
    print()
    for task in TASKS.values():
        print(f"{task.name:18s} {task.scenario:14s} {_overrides_text(task)}  {task.description}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The CLI; returns 0, or 1 when an episode of a policy other than random failed. Bad arguments exit 2."""
    from baselines.episodes import POLICY_FACTORIES
    from baselines.evaluate import NonFiniteResultError
    from baselines.outputs import check_replaceable
    from baselines.workers import sigterm_as_exit

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["leaderboard"]:
        return _leaderboard(argv[1:])
    if argv[:1] == ["list"]:
        return _list()
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_common(parser, args)
    if args.suite is not None and args.tasks is not None:
        parser.error("give --suite or --tasks, not both")
    if args.tasks is not None:
        unknown = [n for n in args.tasks if n not in TASKS]
        if unknown or not args.tasks:
            parser.error(f"--tasks: unknown {unknown}; known: {sorted(TASKS)}")
        names, suite = args.tasks, "custom"
    else:
        suite = args.suite or "all"
        if suite not in SUITES:
            parser.error(f"--suite: unknown {suite!r}; known: {sorted(SUITES)}")
        names = list(SUITES[suite])
    unknown = [b for b in args.baselines if b not in POLICY_FACTORIES]
    if unknown:
        parser.error(f"--baselines: unknown {unknown}; known: {list(POLICY_FACTORIES)}")
    policies = {}
    for spec in args.policy:
        try:
            name, factory = _import_policy(spec)
        except ValueError as error:
            parser.error(str(error))
        if name in policies:
            parser.error(f"--policy {name}: named twice")
        policies[name] = factory
    if args.zoo:
        from training import zoo

        known = zoo.names(args.zoo_dir)
        missing = [n for n in args.zoo if n not in known]
        if missing:
            parser.error(f"--zoo: no shipped policy {missing}; shipped: {known or 'none yet'}")
    out = args.out or Path("outputs") / "suite" / suite
    try:
        check_replaceable(out)
    except FileExistsError as error:
        parser.error(f"--out: {error}")
    tasks = [quick(TASKS[n]) if args.quick else TASKS[n] for n in names]
    with sigterm_as_exit():
        try:
            result = score_suite(
                tasks,
                out,
                baselines=args.baselines,
                policies=policies,
                zoo=args.zoo,
                recipes=args.recipes,
                suite=suite,
                cache=None if args.no_cache else args.cache,
                zoo_dir=args.zoo_dir,
                workers=args.workers,
                progress=args.progress,
                figures=args.figures,
                quick_run=args.quick,
                bootstrap_reps=args.bootstrap_reps,
                bootstrap_seed=args.bootstrap_seed,
                arguments=_arguments(args),
            )
        except NonFiniteResultError as error:  # a ValueError too: first
            print(f"error: {error}; {out} left as it was", file=sys.stderr)
            return 1
        except ValueError as error:
            parser.error(str(error))
    print((out / "results.md").read_text(encoding="utf-8"))
    failed = [r for r in result.scores if r["failed"] and r["model"] != "random"]
    for row in failed:
        print(f"error: {row['model']} on {row['task']}, seed {row['seed']}: {row['failure']}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
