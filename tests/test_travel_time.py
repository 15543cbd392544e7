"""The exact travel time through a time-varying current, and what becomes of travel costs that are not numbers.

g(T) = U·T − ‖d − D(T)‖ is strictly increasing while U beats the current, so its root is unique; these tests
hold the bracketed solve to an independent brute-force root (scipy's brentq point by point) in a current
where the plain fixed point does not converge, and the compiled partition to that root.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize

from flowcov_env import core
from flowcov_env._numba import HAVE_NUMBA
from flowcov_env.currents import RotaryTidalCurrent
from flowcov_env.partition import (
    CellStatistics,
    Grid,
    MetricConfig,
    cell_statistics,
    partition_statistics,
    travel_cost,
    warped_travel_time,
)
from flowcov_env.partition.metric import exact_travel_time

NO_STATE = np.zeros((0,))

#: A tide that turns within a trip: 0.5 m/s rotary about a 0.3 m/s drift, period 200 s, at U = 1 m/s.
TURNING_TIDE = RotaryTidalCurrent(mean=(0.3, 0.0), amplitude=0.5, period=200.0)


def _brute_force_root(d: np.ndarray, t0: float, speed: float, current=TURNING_TIDE) -> float:
    def g(s: float) -> float:
        return speed * s - float(np.linalg.norm(d - current.displacement(NO_STATE, t0, np.array(s))))

    return optimize.brentq(g, 0.0, 1e5, xtol=1e-13, rtol=4e-15)


def test_exact_travel_time_is_the_root_where_the_fixed_point_fails():
    rng = np.random.default_rng(21)
    offsets = rng.uniform(-60.0, 60.0, (120, 2))
    starts = rng.uniform(0.0, 400.0, 120)
    roots = np.array([_brute_force_root(d, t0, 1.0) for d, t0 in zip(offsets, starts, strict=True)])
    exact = np.array(
        [float(exact_travel_time(d, TURNING_TIDE, NO_STATE, t0, 1.0)) for d, t0 in zip(offsets, starts, strict=True)]
    )
    np.testing.assert_allclose(exact, roots, rtol=1e-12)
    # the case is real: three fixed-point iterations, or thirty, are far off somewhere
    for iterations in (3, 30):
        iterate = np.array(
            [
                float(warped_travel_time(d, TURNING_TIDE, NO_STATE, t0, 1.0, iterations))
                for d, t0 in zip(offsets, starts, strict=True)
            ]
        )
        assert np.max(np.abs(iterate - roots) / roots) > 0.1


def test_exact_travel_time_vectorised_over_copies_and_points():
    """One call over (B, n, C) offsets, each copy at its own clock, equals the point-by-point roots."""
    rng = np.random.default_rng(22)
    offsets = rng.uniform(-40.0, 40.0, (3, 2, 5, 2))
    starts = np.array([0.0, 77.0, 310.0])
    times = exact_travel_time(offsets, TURNING_TIDE, np.zeros((3, 0)), starts, 1.0)
    for b in range(3):
        for i in range(2):
            for k in range(5):
                assert times[b, i, k] == pytest.approx(_brute_force_root(offsets[b, i, k], starts[b], 1.0), rel=1e-12)
    assert exact_travel_time(np.zeros(2), TURNING_TIDE, NO_STATE, 5.0, 1.0) == 0.0


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available")
@pytest.mark.parametrize("tolerance", [1e-6, 1e-9])
def test_compiled_partition_meets_its_tolerance_or_hands_over(tolerance):
    """In the default tide the kernel's certified fixed point is within the tolerance of the brute-force root
    (the owner's time at sample points); in the turning tide, where the fixed point need not converge, the
    kernel hands the copy to the bracketed reference: the same labels and costs.
    """
    grid = Grid((0.0, 60.0, 0.0, 60.0), 32, 32)
    rng = np.random.default_rng(23)
    positions = rng.uniform(0.0, 60.0, (2, 8, 2))
    density = np.ones((2, grid.n_cells))
    metric = MetricConfig("warped", speed=1.0, tolerance=tolerance)
    state = np.zeros((2, 0))
    tide = RotaryTidalCurrent(mean=(0.12, 0.05), amplitude=0.15, period=900.0)
    for current in (tide, TURNING_TIDE):
        for t in (0.0, 137.0):
            fast = partition_statistics(
                grid, positions, density, metric, current, state, t, speed_bound=current.max_speed(2000.0)
            )
            reference = cell_statistics(
                travel_cost(positions, grid.points, metric, current, state, t),
                density,
                grid.points,
                grid.cell_area,
                positions,
            )
            np.testing.assert_array_equal(fast.labels, reference.labels)
            np.testing.assert_allclose(fast.cell_costs, reference.cell_costs, rtol=2.5 * tolerance)
            if current is tide:
                continue
            for k in rng.choice(grid.n_cells, 12, replace=False):
                owner = reference.labels[0, k]
                root = _brute_force_root(grid.points[k] - positions[0, owner], t, 1.0, current)
                own = travel_cost(
                    positions[:1, owner : owner + 1], grid.points[k : k + 1], metric, current, state[:1], t
                )
                assert np.sqrt(own[0, 0, 0]) == pytest.approx(root, rel=1e-11)


def test_the_old_answer_in_the_turning_tide_was_wrong():
    """The coverage cost with the exact times against the three-iteration fixed point: a few per cent apart
    (what the exact reading fixes), and the labels disagree on part of Q.
    """
    grid = Grid((0.0, 60.0, 0.0, 60.0), 32, 32)
    positions = np.random.default_rng(25).uniform(0.0, 60.0, (8, 2))
    offsets = grid.points[None, :, :] - positions[:, None, :]
    density = np.ones(grid.n_cells)
    exact = cell_statistics(
        travel_cost(positions, grid.points, MetricConfig("warped", 1.0), TURNING_TIDE, NO_STATE, 60.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    iterate = warped_travel_time(offsets, TURNING_TIDE, NO_STATE, 60.0, 1.0, 3)
    approximate = cell_statistics(iterate**2, density, grid.points, grid.cell_area, positions)
    assert abs(approximate.total_cost / exact.total_cost - 1.0) > 0.01  # measured 1.9 %
    assert np.mean(approximate.labels != exact.labels) > 0.005  # measured 1.2 % of Q


def test_nan_travel_costs_are_refused_not_dropped():
    grid = Grid((0.0, 10.0, 0.0, 10.0), 8, 8)
    costs = np.ones((3, grid.n_cells))
    costs[1, 5] = np.nan
    with pytest.raises(FloatingPointError, match="vessel 1"):
        cell_statistics(costs, np.ones(grid.n_cells), grid.points, grid.cell_area, np.zeros((3, 2)))


@pytest.mark.parametrize(
    "positions",
    [np.full((1, 8, 2), np.nan), np.full((1, 8, 2), np.inf), np.zeros((8, 2)), np.zeros((1, 8, 3))],
    ids=["nan", "inf", "no batch axis", "three coordinates"],
)
def test_partition_statistics_refuses_bad_positions(positions):
    grid = Grid((0.0, 10.0, 0.0, 10.0), 8, 8)
    with pytest.raises(ValueError, match="positions"):
        partition_statistics(
            grid, positions, np.ones((1, grid.n_cells)), MetricConfig(), TURNING_TIDE, np.zeros((1, 0)), 0.0
        )


def test_a_partition_with_unreachable_points_is_a_numerical_failure():
    """In an env every point is reachable (the scenario's U beats its current): a point without a finite
    travel time from any vessel is a failure, never a cell nobody pays for.
    """
    labels = np.zeros((2, 16), dtype=np.int64)
    labels[1, 3:5] = -1
    stats = CellStatistics(labels, np.ones((2, 2)), np.zeros((2, 2, 2)), np.ones((2, 2)), np.array([0.0, 0.1]))
    with pytest.raises(FloatingPointError, match="copy 1 .* 2 grid points"):
        core._require_reachable(stats, np.array([3.0, 4.0]))
    whole = CellStatistics(labels[:1], np.ones((1, 2)), np.zeros((1, 2, 2)), np.ones((1, 2)), np.zeros(1))
    assert core._require_reachable(whole, np.zeros(1)) is whole


def test_metric_config_refuses_a_tolerance_it_cannot_certify():
    for tolerance in (0.0, 1e-12, 0.5):
        with pytest.raises(ValueError, match="MetricConfig.tolerance"):
            MetricConfig("warped", tolerance=tolerance)
    with pytest.raises(ValueError, match="MetricConfig.travel_time"):
        MetricConfig("warped", travel_time="mean")
