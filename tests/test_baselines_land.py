"""Baselines on a scenario with land: targets on land are projected onto the water (:mod:`baselines.land`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.adaptive_coverage import AdaptiveCoveragePolicy
from baselines.land import Shore, default_margin, land_test, project_to_water
from baselines.lloyd import ClairvoyantLloydPolicy, best_cvt
from flowcov_env import FlowCoverageEnv, make_scenario
from flowcov_env.currents import Island, TidalStream, ZeroCurrent
from flowcov_env.partition import Grid, MetricConfig, partition_statistics

REGION = (0.0, 60.0, 0.0, 60.0)


def _island() -> Island:
    return make_scenario("coastal").current


def _annulus(grid: Grid, island: Island, width: float = 6.0) -> np.ndarray:
    """φ = 1 on the ring R < ‖q − c‖ ≤ R + width round the island, 0 elsewhere: one cell holding it wraps the island."""
    r = np.hypot(grid.points[:, 0] - island.centre[0], grid.points[:, 1] - island.centre[1])
    return ((r > island.radius) & (r <= island.radius + width)).astype(np.float64)


@pytest.mark.parametrize("cells", [32, 64])
@pytest.mark.parametrize("margin", [None, 2.0])
def test_a_target_inside_a_disk_goes_radially_to_the_coast_plus_the_margin(cells, margin):
    island, grid = _island(), Grid(REGION, cells, cells)
    c, radius, h = np.array(island.centre), island.radius, 60.0 / cells
    m = 0.5 * h if margin is None else margin  # the default margin: half a cell
    assert default_margin(grid) == pytest.approx(0.5 * h)
    rng = np.random.default_rng(cells)
    angles = rng.uniform(0.0, 2.0 * math.pi, 40)
    radii = radius * rng.uniform(0.1, 0.99, 40)
    direction = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    targets = c + radii[:, None] * direction
    assert island.land(targets).all()
    projected = project_to_water(targets, Shore.of(island, grid), margin=margin)
    expected = c + (radius + m) * direction  # c + (R + m)(x − c)/‖x − c‖
    assert np.all(np.linalg.norm(projected - expected, axis=-1) < h)
    assert not Shore.of(island, grid).ashore(projected).any()  # off the land and out of every land cell


def test_targets_at_sea_are_unchanged_and_no_land_changes_nothing():
    island, grid = _island(), Grid(REGION, 32, 32)
    sea = np.array([[5.0, 5.0], [38.0 + 9.5, 26.0], [55.0, 50.0]])
    assert not island.land(sea).any()
    shore = Shore.of(island, grid)
    assert not shore.ashore(sea).any()
    assert np.array_equal(project_to_water(sea, shore), sea)
    inside = np.array([[38.0, 27.0]])
    assert np.array_equal(project_to_water(inside, None), inside)  # no land: the identity
    assert land_test(ZeroCurrent()) is None and land_test(TidalStream()) is None
    assert Shore.of(ZeroCurrent(), grid) is None and land_test(island) is not None
    # a batch with one point ashore: only that point moves
    mixed = np.concatenate([sea, inside])[None]
    out = project_to_water(mixed, shore)
    assert out.shape == mixed.shape and np.array_equal(out[0, :3], sea) and not island.land(out).any()


def test_a_point_in_a_land_cell_is_ashore_and_is_moved_out_of_it():
    island, grid = _island(), Grid(REGION, 32, 32)
    shore, h = Shore.of(island, grid), 60.0 / 32
    land_nodes = grid.points[island.land(grid.points)]
    corners = land_nodes + [0.49 * h, 0.49 * h]  # the north-east corner of each land cell's square
    afloat = corners[~island.land(corners)]  # ... where it sticks out of the disk
    assert afloat.shape[0] > 0 and shore.ashore(afloat).all()
    density = np.ones((1, grid.n_cells))
    metric = MetricConfig(kind="reach", speed=1.0)
    stuck = partition_statistics(grid, afloat[None, :1], density, metric, island, np.zeros((1, 0)), 0.0)
    # a vessel afloat there still owns the water it reaches (it once reached nothing: H = 0 beside the coast)
    assert stuck.masses[0, 0] == density.sum() * grid.cell_area - stuck.unreachable_mass[0] > 0.0
    out = project_to_water(afloat, shore)
    assert not shore.ashore(out).any()
    assert np.all(np.linalg.norm(out - afloat, axis=-1) < 2 * h)


def test_projected_targets_stay_in_the_box():
    # an island reaching past Q's west edge: from a target near that edge the nearest coast (west, x = −4) is
    # outside the box, so the nearest coast point inside it is taken
    island = Island(flow=ZeroCurrent(), centre=(2.0, 30.0), radius=6.0)
    grid = Grid(REGION, 32, 32)
    box = (np.array([1.0, 1.0]), np.array([59.0, 59.0]))
    targets = np.array([[1.2, 30.0], [4.0, 31.0]])
    out = project_to_water(targets, Shore.of(island, grid), box=box)
    assert not island.land(out).any()
    assert np.all((out >= box[0]) & (out <= box[1]))
    gap = np.linalg.norm(out - [2.0, 30.0], axis=-1) - 6.0  # off the coast by the margin, within a cell
    assert np.all(np.abs(gap - default_margin(grid)) < 60.0 / 32)


def test_the_centroid_of_a_cell_wrapping_round_the_island_is_on_land_and_is_projected():
    island, grid = _island(), Grid(REGION, 32, 32)
    density = _annulus(grid, island)
    metric = MetricConfig(kind="reach", speed=1.0)
    c = np.array(island.centre)
    positions = (c + [island.radius + 2.0, 0.0])[None, None]  # one vessel east of the island: its cell is the ring
    stats = partition_statistics(grid, positions, density[None], metric, island, np.zeros((1, 0)), 0.0)
    centroid = stats.centroids[0]
    assert island.land(centroid).all()  # the mean of the ring lies inside the island
    target = project_to_water(centroid, Shore.of(island, grid))
    assert not island.land(target).any()
    moved = partition_statistics(grid, target[None], density[None], metric, island, np.zeros((1, 0)), 0.0)
    assert moved.masses[0, 0] > 0.99 * stats.masses[0, 0]  # from there the vessel still reaches the whole ring
    margin = default_margin(grid)
    assert abs(np.linalg.norm(target[0] - c) - (island.radius + margin)) < 60.0 / 32


def test_lloyd_reference_stays_at_sea_round_an_island():
    island, grid = _island(), Grid(REGION, 24, 24)
    density = _annulus(grid, island)
    metric = MetricConfig(kind="reach", speed=1.0)
    result = best_cvt(density, grid, 1, metric, island, np.zeros(0), restarts=3, iterations=20, seed=0)
    assert not island.land(result.positions).any()  # without the projection Lloyd's map goes to c, on land
    assert np.isfinite(result.cost) and result.cost > 0


@pytest.mark.parametrize("factory", [AdaptiveCoveragePolicy, ClairvoyantLloydPolicy])
def test_controller_targets_stay_at_sea_on_the_coastal_preset(factory):
    env = FlowCoverageEnv(scenario="coastal", grid_cells=24, max_cycles=60)
    island = env.config.current
    for seed in (0, 2):
        observations, _ = env.reset(seed=seed)
        policy = factory(env)
        policy.reset(seed)
        while env.agents:
            actions = policy.act(observations)
            target = policy.diagnostics["target"]
            assert not island.land(target).any()
            assert np.all((target >= policy._target_box[0]) & (target <= policy._target_box[1]))
            observations, _, _, _, _ = env.step(actions)
            assert not island.land(env.vessel_states[0][:, :2]).any()
    # contacts with the coast (infos on_land: a vessel passing within a few decimetres of it, carried on by its
    # sway or the onshore tide, is stopped by the env) are not asserted: the targets are what the baselines set
