"""H* for the travel-time metric (kind "reach"): :func:`baselines.lloyd.refine_reach`, the evaluation's references."""

from __future__ import annotations

import numpy as np
import pytest

import baselines.lloyd as lloyd
from baselines.lloyd import best_cvt, lloyd_step, refine_reach
from baselines.references import reference_task, solve_reference
from flowcov_env import make_scenario
from flowcov_env.currents import ZeroCurrent
from flowcov_env.density import DensityConfig, mixture_density
from flowcov_env.partition import Grid, MetricConfig

REGION = (0.0, 60.0, 0.0, 60.0)
REACH = MetricConfig(kind="reach", speed=1.0)


def _density(grid: Grid) -> np.ndarray:
    """The default scenario's Gaussian mixture on ``grid``."""
    config = DensityConfig()
    centres, weights = config.sample(REGION, np.random.default_rng(0))
    return mixture_density(grid.points, centres, config.sigmas(REGION), weights)


def _cost(positions: np.ndarray, density: np.ndarray, grid: Grid, metric: MetricConfig, current) -> float:
    """H(P) on the scenario's partition (the env's)."""
    return float(lloyd_step(positions, density, grid, metric, current, np.zeros(0), 0.0)[1])


@pytest.mark.parametrize("name", ["vortex", "coastal", "double_gyre"])
def test_refine_reach_never_increases_h_and_keeps_the_vessels_at_sea(name):
    config = make_scenario(name)
    grid = Grid(REGION, 24, 24)
    current = config.current
    density = _density(grid)
    if current.has_land:
        density = np.where(current.land(grid.points), 0.0, density)
    rng = np.random.default_rng(1)
    starts = [rng.uniform(8.0, 52.0, (4, 2)) for _ in range(2)]
    cvt = best_cvt(density, grid, 4, config.metric, current, np.zeros(0), restarts=2, iterations=15, seed=0)
    starts.append(cvt.positions)
    for start in starts:
        if current.has_land:
            start = np.where(current.land(start)[:, None], start + [0.0, 12.0], start)  # at sea
        before = _cost(start, density, grid, config.metric, current)
        positions, refined = refine_reach(
            start, density, grid, config.metric, current, np.zeros(0), max_evaluations=120
        )
        assert refined <= before
        assert refined == pytest.approx(_cost(positions, density, grid, config.metric, current), rel=1e-12)
        if current.has_land:
            assert not current.land(positions).any()
    assert refined <= cvt.cost  # from the best CVT too


def test_refine_reach_in_still_water_reaches_the_euclidean_cvt_cost():
    grid = Grid(REGION, 32, 32)
    density = _density(grid)
    euclidean_metric = MetricConfig(kind="euclidean")
    euclidean = best_cvt(
        density, grid, 4, euclidean_metric, ZeroCurrent(), np.zeros(0), restarts=24, iterations=200, seed=1
    )
    start = euclidean.positions + np.random.default_rng(2).uniform(-3.0, 3.0, (4, 2))  # 3 % above the optimum
    assert _cost(start, density, grid, REACH, ZeroCurrent()) > 1.02 * euclidean.cost
    _, refined = refine_reach(start, density, grid, REACH, ZeroCurrent(), np.zeros(0))
    # the graph's travel times overestimate the straight line by < 1/(8R²) (R = 4 here: 0.8 % in T²), never under
    assert euclidean.cost * (1 - 1e-3) <= refined <= euclidean.cost * 1.006


def test_refine_reach_is_deterministic_and_bounded(monkeypatch):
    config = make_scenario("coastal")
    grid = Grid(REGION, 24, 24)
    density = np.where(config.current.land(grid.points), 0.0, _density(grid))
    start = np.array([[10.0, 10.0], [50.0, 10.0], [20.0, 45.0], [48.0, 44.0]])
    evaluated = []
    partition = lloyd._reach_evaluate

    def counting(candidates, *args):
        evaluated.append(candidates.shape[0])
        return partition(candidates, *args)

    monkeypatch.setattr(lloyd, "_reach_evaluate", counting)
    first = refine_reach(start, density, grid, config.metric, config.current, np.zeros(0), max_evaluations=60)
    assert sum(evaluated) <= 60 + 1  # the start's own partition besides the budget
    second = refine_reach(start, density, grid, config.metric, config.current, np.zeros(0), max_evaluations=60)
    assert np.array_equal(first[0], second[0]) and first[1] == second[1]


def test_reach_references_have_an_h_star_and_follow_the_time_of_a_varying_current():
    for name, varying in (("coastal", True), ("vortex", False)):
        config = make_scenario(name, grid_cells=16, n_vessels=3)
        grid = Grid(config.region, 16, 16)
        density = _density(grid)
        early, late = (reference_task(config, grid, density, np.zeros(2), t) for t in (0.0, 150.0))
        assert (early.key != late.key) == varying and late.t == (150.0 if varying else 0.0)
        result = solve_reference(late, restarts=2, iterations=10)
        assert 0.0 < result.refined_cost <= result.cost
        assert solve_reference(late, restarts=2, iterations=10, refine=False).refined_cost == result.cost
