"""The benchmark protocol (:mod:`training.suite`): the frozen task registry, the statistics against hand-computed
values and rliable's formulas, a quick suite run through the CLI (tables, caches, the folder replaced whole), the
leaderboard page, the dataset task's file, and bad arguments.

Every run here is a :func:`training.suite.quick` check (16² grid, 20 decisions, 2 seeds): seconds, not the protocol.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from baselines.evaluate import TABLE_COLUMNS
from baselines.policy import ZeroThrustPolicy
from training import suite
from training.suite import (
    EVALUATION_SEEDS,
    SUITES,
    TASKS,
    SuiteResult,
    iqm,
    probability_of_improvement,
    stratified_bootstrap_ci,
)

REPO = Path(__file__).resolve().parents[1]


def zero_policy(env):
    """A ``--policy`` target: called with the episode's env, as ``baselines.evaluate``'s."""
    return ZeroThrustPolicy()


# ---------------------------------------------------------------------------------------- registry
def test_every_suite_names_known_tasks_and_the_tasks_are_frozen() -> None:
    assert set(SUITES) >= {"uniform", "spatial", "heldout", "data", "all"}
    assert SUITES["uniform"] == ("still_water", "default", "strong_current")
    assert SUITES["spatial"] == ("vortex", "double_gyre", "coastal")
    assert SUITES["all"] == SUITES["uniform"] + SUITES["spatial"] + SUITES["heldout"]
    assert "dataset" not in SUITES["all"]
    for names in SUITES.values():
        assert all(name in TASKS for name in names)
    for task in TASKS.values():
        assert task.seeds == EVALUATION_SEEDS == tuple(range(100, 108))
    task = TASKS["vortex_strong_cw"]
    with pytest.raises(AttributeError):
        task.seeds = (0,)  # type: ignore[misc]
    with pytest.raises(TypeError):
        task.overrides["current"]["circulation"] = 0.0  # type: ignore[index]
    overrides = task.scenario_overrides()
    overrides["current"]["circulation"] = 0.0  # a copy: the task is untouched
    assert task.overrides["current"]["circulation"] == -45.0
    assert task.fingerprint() == TASKS["vortex_strong_cw"].fingerprint() != TASKS["vortex"].fingerprint()
    with pytest.raises(ValueError, match="seeds"):
        task.replace(seeds=(1, 1))
    with pytest.raises(ValueError, match="unknown scenario"):
        suite.Task("x", "no_such_preset")


@pytest.mark.parametrize("name", [n for n in TASKS if TASKS[n].data is None])
def test_every_task_builds_and_its_current_stays_below_the_metric_speed(name: str) -> None:
    task = TASKS[name]
    config = task.config()  # the scenario refuses a current that beats U for the travel-time metric
    assert config.grid_cells == task.grid_cells == 64
    if config.metric.kind == "reach":
        assert config.current.max_speed(config.episode_duration) < config.metric.speed
    if task.held_out:
        assert task.overrides and task.recipe in TASKS and not TASKS[task.recipe].held_out


def test_the_dataset_task_builds_its_file_once_into_the_cache(tmp_path: Path) -> None:
    pytest.importorskip("xarray", reason="the dataset task needs the ocean extra (xarray, netCDF4)")
    pytest.importorskip("netCDF4", reason="the dataset task needs the ocean extra (xarray, netCDF4)")
    task = TASKS["dataset"]
    overrides = task.scenario_overrides(tmp_path)
    path = Path(overrides["current"]["path"])
    assert path.parent == tmp_path.resolve() and path.exists()
    written = path.stat().st_mtime_ns
    assert task.scenario_overrides(tmp_path) == overrides and path.stat().st_mtime_ns == written  # kept
    config = task.config(tmp_path)
    assert config.grid_cells == 32 and config.max_cycles == 600 and config.current.has_land


# ---------------------------------------------------------------------------------------- statistics
def test_iqm_and_probability_of_improvement_on_a_hand_computed_example() -> None:
    scores = np.array([[1.0, 8.0], [2.0, 7.0], [3.0, 6.0], [4.0, 5.0]])  # 4 runs × 2 tasks
    assert iqm(scores) == pytest.approx((3 + 4 + 5 + 6) / 4)  # 8 values: cut 2 below and 2 above
    assert iqm(np.arange(10.0)[:, None]) == pytest.approx(np.mean([2, 3, 4, 5, 6, 7]))  # ⌊10/4⌋ = 2 each side
    # task 1: x = (1, 3) vs y = (2, 3): pairs 1<2, 1<3, 3>2, 3=3 → (1 + 1 + 0 + ½)/4; task 2: x always lower → 1
    x = np.array([[1.0, 0.0], [3.0, 0.0]])
    y = np.array([[2.0, 1.0], [3.0, 2.0]])
    assert probability_of_improvement(x, y) == pytest.approx((2.5 / 4 + 1.0) / 2)
    assert probability_of_improvement(y, x) == pytest.approx(1 - (2.5 / 4 + 1.0) / 2)
    assert probability_of_improvement(x, x) == 0.5


def test_the_statistics_are_rliables_formulas() -> None:
    """rliable: ``aggregate_iqm`` = ``scipy.stats.trim_mean(scores, 0.25, axis=None)``; ``probability_of_improvement``
    = per task the Mann–Whitney U of X over Y (alternative "greater") / (nx·ny), 0.5 for identical columns, averaged
    over tasks, on higher-is-better scores: ours is that on the negated costs.
    """
    rng = np.random.default_rng(3)
    for runs, tasks in ((8, 3), (5, 7), (10, 1)):
        scores = rng.lognormal(size=(runs, tasks)).round(1)  # rounding makes ties
        assert iqm(scores) == pytest.approx(scipy.stats.trim_mean(scores, proportiontocut=0.25, axis=None))
        other = rng.lognormal(size=(runs + 2, tasks)).round(1)
        expected = np.mean(
            [
                scipy.stats.mannwhitneyu(-scores[:, t], -other[:, t], alternative="greater").statistic
                / (runs * (runs + 2))
                for t in range(tasks)
            ]
        )
        assert probability_of_improvement(scores, other) == pytest.approx(expected)


def test_the_bootstrap_is_stratified_reproducible_and_brackets_the_estimate() -> None:
    constant_per_task = np.array([[1.0, 5.0, 9.0]] * 6)  # every seed of a task alike, the tasks apart
    for statistic in ("iqm", "mean"):
        point, lo, hi = stratified_bootstrap_ci(statistic, constant_per_task, reps=500)
        assert lo == hi == point  # resampled within each task only: never a mix of tasks
    point, lo, hi = stratified_bootstrap_ci("poi", constant_per_task, constant_per_task + 1, reps=500)
    assert point == lo == hi == 1.0
    rng = np.random.default_rng(0)
    scores = rng.normal(1.2, 0.2, size=(8, 4))
    first = stratified_bootstrap_ci("iqm", scores, reps=2000, seed=7)
    assert first == stratified_bootstrap_ci("iqm", scores, reps=2000, seed=7, chunk=300)  # chunking changes nothing
    assert first != stratified_bootstrap_ci("iqm", scores, reps=2000, seed=8)
    assert first[1] < first[0] < first[2] and first[2] - first[1] < 0.4
    point, lo, hi = stratified_bootstrap_ci("poi", scores, scores + 0.1, reps=2000)
    assert 0.5 < point and lo < point < hi <= 1.0
    with pytest.raises(ValueError, match="statistic"):
        stratified_bootstrap_ci("median", scores)


def test_the_statistics_match_the_rliable_package_when_installed() -> None:
    metrics = pytest.importorskip(
        "rliable.metrics",
        reason="rliable is not installed: rliable 1.2.0 needs arch < 8, which does not import with pandas 3 (and "
        "arch 9 breaks rliable); training.suite computes the same statistics in numpy",
    )
    rng = np.random.default_rng(5)
    x, y = rng.lognormal(size=(8, 4)).round(1), rng.lognormal(size=(6, 4)).round(1)
    assert iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(-x, -y))


# ---------------------------------------------------------------------------------------- a quick suite run
def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def test_a_quick_suite_run_writes_the_tables_reuses_its_caches_and_replaces_its_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out, cache = tmp_path / "out", tmp_path / "cache"
    argv = [
        "--tasks",
        "still_water,vortex_offcentre",
        "--quick",
        "--baselines",
        "drift",
        "--policy",
        "zero=tests.test_suite:zero_policy",
        "--out",
        str(out),
        "--cache",
        str(cache),
        "--bootstrap-reps",
        "500",
        "--no-progress",
    ]
    assert suite.main(argv) == 0
    for name in ("results.md", "results.csv", "tasks.csv", "scores.csv", "suite.yml"):
        assert (out / name).is_file(), name
    aggregates = {row["policy"]: row for row in _rows(out / "results.csv")}
    assert list(aggregates) == ["adaptive", "lloyd_clairvoyant", "drift", "zero"]  # the references' baselines added
    assert float(aggregates["adaptive"]["poi_final_H_over_Hstar"]) == 0.5
    assert all(row["tasks"] == "2/2" and row["failures"] == "0" for row in aggregates.values())
    for row in aggregates.values():
        for score in suite.SCORES:
            lo, value, hi = (float(row[f"iqm_{score}{s}"]) for s in ("_lo", "", "_hi"))
            assert math.isfinite(value) and lo <= value <= hi
    # the zero-thrust policy is drift: the same episodes, the same scores, no improvement over adaptive
    assert aggregates["zero"]["iqm_final_H_over_Hstar"] == aggregates["drift"]["iqm_final_H_over_Hstar"]
    assert float(aggregates["drift"]["poi_final_H_over_Hstar"]) < 0.5
    scores = _rows(out / "scores.csv")
    assert len(scores) == 4 * 2 * 2  # policies × tasks × seeds
    for task in ("still_water", "vortex_offcentre"):
        with open(out / task / "results.csv", newline="") as stream:
            assert tuple(csv.DictReader(stream).fieldnames) == TABLE_COLUMNS  # the evaluation's own table
        episodes = {(r["policy"], r["seed"]): r for r in _rows(out / task / "episodes.csv")}
        for row in (r for r in scores if r["task"] == task):
            episode = episodes[(row["model"], row["seed"])]
            assert float(row["final_H_over_Hstar"]) == pytest.approx(float(episode["final_ratio_star"]))
    assert "QUICK CHECK" in (out / "results.md").read_text()
    first = (out / "results.csv").read_text()

    # a second run: baselines from the episode cache, references from the reference cache, the folder replaced
    (out / "stray.txt").write_text("from before")

    def unsolvable(*args, **kwargs):
        raise AssertionError("the references were solved again instead of read from the cache")

    monkeypatch.setattr("baselines.evaluate.solve_references", unsolvable)
    monkeypatch.setattr("baselines.episodes.run_episode", _only_contenders(monkeypatch))
    assert suite.main(argv) == 0
    assert not (out / "stray.txt").exists()
    assert (out / "results.csv").read_text() == first  # the same numbers, the same bootstrap

    # the leaderboard page from these results, and without any
    page = tmp_path / "leaderboard.md"
    assert suite.main(["leaderboard", "--no-run", "--results", str(out), "--page", str(page)]) == 0
    text = page.read_text()
    assert "## The protocol" in text and "QUICK CHECK" in text and "| zero |" in text
    assert "### `uniform` (still_water)" in text and "### `heldout` (vortex_offcentre)" in text
    assert "## Shipped policies" in text
    assert suite.main(["leaderboard", "--no-run", "--results", str(tmp_path / "none"), "--page", str(page)]) == 0
    assert "Not generated yet" in page.read_text()


def _only_contenders(monkeypatch: pytest.MonkeyPatch):
    """``run_episode`` for the in-process contenders only (the baselines must come from the cache)."""
    from baselines import episodes

    original = episodes.run_episode

    def run(scenario, overrides, policy, *args, **kwargs):
        assert not isinstance(policy, str), f"baseline {policy} was run again instead of read from the cache"
        return original(scenario, overrides, policy, *args, **kwargs)

    return run


def test_suite_result_round_trips_through_its_files(tmp_path: Path) -> None:
    result = suite.score_suite(
        [suite.quick(TASKS["still_water"]).replace(seeds=(100,))],
        tmp_path / "out",
        baselines=("drift",),
        policies={"zero": ZeroThrustPolicy()},
        progress=False,
        quick_run=True,
        bootstrap_reps=200,
    )
    loaded = SuiteResult.load(tmp_path / "out")
    assert loaded.entries == result.entries == ["adaptive", "lloyd_clairvoyant", "drift", "zero"]
    assert loaded.tasks == result.tasks
    assert loaded.aggregates() == result.aggregates()


def test_the_committed_leaderboard_page_describes_the_current_protocol() -> None:
    page = REPO / "docs" / "leaderboard.md"
    assert page.exists(), "docs/leaderboard.md is missing: python -m training.suite leaderboard --no-run"
    assert "\n".join(suite.protocol_text()) in page.read_text(encoding="utf-8"), (
        "docs/leaderboard.md is out of date: python -m training.suite leaderboard --no-run"
    )


# ---------------------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--suite", "nope"], "--suite: unknown"),
        (["--suite", "uniform", "--tasks", "vortex"], "not both"),
        (["--tasks", "vortex,nope"], "--tasks: unknown"),
        (["--baselines", "adaptive,nope"], "--baselines: unknown"),
        (["--policy", "broken"], "NAME=MODULE:ATTRIBUTE"),
        (["--policy", "x=no_such_module:thing"], "cannot import"),
        (["--zoo", "ppo-nothing-like-it"], "--zoo: no shipped policy"),
        (["--policy", "drift=tests.test_suite:zero_policy"], "used twice"),
        (["leaderboard", "--suites", "nope"], "--suites: unknown"),
    ],
)
def test_bad_arguments_exit_2_naming_the_option(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stopped:
        suite.main(
            [*argv, "--quick", "--no-progress", "--cache", str(tmp_path / "c")]
            + ([] if argv[0] == "leaderboard" else ["--out", str(tmp_path / "o")])
        )
    assert stopped.value.code == 2
    assert message in capsys.readouterr().err


def test_an_output_folder_of_something_else_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(SystemExit) as stopped:
        suite.main(["--tasks", "still_water", "--quick", "--out", str(tmp_path)])
    assert stopped.value.code == 2 and "--out" in capsys.readouterr().err
    assert (tmp_path / "precious.txt").read_text() == "keep me"
