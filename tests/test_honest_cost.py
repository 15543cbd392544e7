"""Every H is true: the travel-time cost cannot be gamed at the coast, by reaching less, or by a current that beats U.

The properties asked of H (docs/model.md §4, "Unreached points"): finite and ≥ 0; never 0 for a fleet at sea over a
density with mass; never lower when a vessel is removed; a vessel at sea owns the water it reaches wherever the
grid's nodes and the land's squares fall; positions on land are refused, never costed 0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowcov_env import make_scenario, parallel_env
from flowcov_env.core import StepModel, draw_episode, on_land
from flowcov_env.currents import Island, ZeroCurrent
from flowcov_env.partition import Grid, partition_statistics, reach_partition
from flowcov_env.partition.reach import SATURATION_DIAMETERS, saturation_distance
from flowcov_env.validation import FieldValueError

TRAVEL_TIME_PRESETS = ["vortex", "double_gyre", "coastal"]


def _episode_env(scenario: str, **overrides):
    env = parallel_env(scenario=scenario, **overrides)
    env.reset(seed=3)
    return env


def _statistics(env, positions: np.ndarray, t: float = 0.0):
    """The partition of fleets ``positions`` (B, n, 2) with ``env``'s density, metric and current at ``t``."""
    config = env.config
    batch = positions.shape[0]
    density = np.broadcast_to(env.density_grid, (batch, env.grid.n_cells))
    state = np.zeros((batch, config.current.state_size))
    return partition_statistics(env.grid, positions, density, config.metric, config.current, state, t)


# ------------------------------------------------------------------------------------------------ at the coast


@pytest.mark.parametrize("cells", [16, 32])
def test_the_probe_beside_the_coast_owns_the_water(cells):
    # The probe: one vessel drifting with zero thrust ends 0.73 m off the island (16²) and once paid H = 0.
    env = parallel_env(scenario="coastal", grid_cells=cells, n_vessels=1, max_cycles=300)
    env.reset(seed=11)
    for _ in range(86):
        _, rewards, _, _, infos = env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    info = infos["asv_0"]
    water_mass = env.density_grid.sum() * env.grid.cell_area
    assert not info["on_land"]
    assert info["cell_mass"] == pytest.approx(water_mass, rel=1e-12)
    assert info["unreached_mass"] == 0.0 and info["coverage_cost"] > 0.0 and rewards["asv_0"] < 0.0


@pytest.mark.parametrize("cells", [8, 12, 16, 24, 32])
def test_a_vessel_at_sea_anywhere_near_the_coast_owns_all_the_water_it_reaches(cells):
    """Positions round the island at 0.01–2 m off its coast, at every angle: the only vessel owns every water point
    (the coast's squares and the nodes fall differently at each resolution).
    """
    island = Island(flow=ZeroCurrent(), centre=(38.0, 26.0), radius=8.0)
    grid = Grid((0.0, 60.0, 0.0, 60.0), cells, cells)
    land = island.land_mask(grid)
    density = np.where(land, 0.0, 1.0)[None]
    rng = np.random.default_rng(cells)
    angles = rng.uniform(-math.pi, math.pi, 64)
    offsets = island.radius + rng.uniform(0.01, 2.0, 64)
    positions = np.array(island.centre) + offsets[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    assert not island.land(positions).any()
    stats = reach_partition(grid, positions[:, None], np.repeat(density, 64, axis=0), 1.0, island, None, 0.0, land)
    water = density.sum() * grid.cell_area
    np.testing.assert_allclose(stats.masses[:, 0], water, rtol=1e-12)
    assert np.all(stats.unreachable_mass == 0.0) and np.all(stats.total_cost > 0.0)


def test_drifting_fleets_beside_the_coast_always_own_water():
    """Eight drifting vessels, sixteen copies: a vessel at sea within 2 m of the coast owns water whenever no other
    vessel is within a cell of it (the probe found 1,452 of 5,333 such vessel-steps with an empty cell).
    """
    from flowcov_env import BatchedFlowCoverageEnv

    env = BatchedFlowCoverageEnv(16, scenario="coastal", grid_cells=16, max_cycles=120)
    env.reset(seed=0)
    island = env.config.current
    cell = 60.0 / 16
    near, empty = 0, 0
    for _ in range(120):
        _, _, _, _, infos = env.step(np.zeros((16, 8, 2), dtype=np.float32))
        positions = infos["position"]
        gap = np.hypot(*(positions - island.centre).transpose(2, 0, 1)) - island.radius
        apart = np.linalg.norm(positions[:, :, None] - positions[:, None], axis=-1)
        apart[:, np.arange(8), np.arange(8)] = np.inf
        alone = apart.min(axis=-1) > cell
        beside = (gap > 0.0) & (gap < 2.0) & alone
        near += int(beside.sum())
        empty += int((beside & (infos["cell_mass"] == 0.0)).sum())
    assert near > 100 and empty == 0


def test_land_smaller_than_a_grid_cell_is_still_land_for_the_vessels():
    # The probe: at 8² an island of radius 5 m holds no grid point; it must still stop vessels and starts.
    config = make_scenario("coastal", grid_cells=8, current={"radius": 5.0, "centre": (37.5, 22.5)})
    model = StepModel(config)
    assert model.land is None and config.current.land(np.array([37.5, 22.5]))
    starts = np.concatenate([draw_episode(model, np.random.default_rng(s)).eta[:, :2] for s in range(64)])
    assert not config.current.land(starts).any()
    assert on_land(model, np.array([[37.5, 22.5], [10.0, 10.0]])).tolist() == [True, False]


def test_a_vessel_driven_onto_a_small_island_is_stopped_at_its_coast():
    env = parallel_env(scenario="coastal", grid_cells=8, n_vessels=1, max_cycles=200, current={"radius": 5.0})
    env.reset(seed=0)
    island = env.config.current
    stops = 0
    for _ in range(200):
        eta, _ = env.vessel_states
        bearing = math.atan2(island.centre[1] - eta[0, 1], island.centre[0] - eta[0, 0])
        turn = math.remainder(bearing - eta[0, 2], 2 * math.pi)
        _, _, _, _, infos = env.step({"asv_0": np.array([1.0, np.clip(2 * turn, -1, 1)], dtype=np.float32)})
        stops += infos["asv_0"]["on_land"]
        assert not island.land(infos["asv_0"]["position"])
    assert stops > 0


@pytest.mark.parametrize("scenario", ["coastal"])
def test_positions_on_land_are_refused_never_costed_zero(scenario):
    env = _episode_env(scenario, grid_cells=16)
    with pytest.raises(ValueError, match=r"positions\[0\] = \(38, 26\) m is on the current's land"):
        env.coverage_cost(np.full((8, 2), [38.0, 26.0]))
    positions = np.full((8, 2), 50.0)
    positions[5] = [38.0, 30.0]
    with pytest.raises(ValueError, match=r"positions\[5\]"):
        env.partition_statistics(positions)
    with pytest.raises(ValueError, match=r"positions\[0, 5\]"):
        _statistics(env, positions[None])
    # just off the coast along the diagonal (the probe gave 0.0 from 8.05 m to 9 m off the centre)
    for r in np.linspace(8.05, 9.0, 5):
        assert env.coverage_cost(np.full((8, 2), np.array([38.0, 26.0]) + r / math.sqrt(2))) > 0.0


# ------------------------------------------------------------------------------------------- unreached points


def _lake_grid() -> tuple[Grid, np.ndarray]:
    """A 24² grid with a ring of land round a lake of 4 × 4 nodes."""
    grid = Grid((0.0, 24.0, 0.0, 24.0), 24, 24)
    land = np.zeros((24, 24), dtype=bool)
    land[14:20, 14:20] = True
    land[15:19, 15:19] = False
    return grid, land


def test_water_no_vessel_reaches_costs_the_saturated_cost():
    grid, land = _lake_grid()
    density = np.where(land.reshape(-1), 0.0, 1.0)[None]
    stats = reach_partition(grid, np.array([[[3.0, 3.0], [6.0, 9.0]]]), density, 1.0, ZeroCurrent(), None, 0.0, land)
    cap = saturation_distance(24.0, 24.0)
    assert cap == SATURATION_DIAMETERS * math.hypot(24.0, 24.0)
    lake_mass = 16 * grid.cell_area
    assert stats.unreachable_mass[0] == pytest.approx(lake_mass)
    assert stats.unreached_cost[0] == pytest.approx(lake_mass * cap**2)
    assert stats.total_cost[0] == pytest.approx(stats.cell_costs[0].sum() + lake_mass * cap**2)
    # a vessel in the lake reaches it: H drops by far more than the lake's share of an ordinary cost
    inside = reach_partition(grid, np.array([[[3.0, 3.0], [16.5, 16.5]]]), density, 1.0, ZeroCurrent(), None, 0.0, land)
    assert inside.unreachable_mass[0] == 0.0 and inside.total_cost[0] < stats.total_cost[0]


def test_a_slow_metric_saturates_instead_of_vanishing():
    # U = 1e-6 m/s in still water: every point takes ages; the cost is U·T (metres), unchanged by U, and saturates.
    grid = Grid((0.0, 60.0, 0.0, 60.0), 16, 16)
    density = np.ones((1, grid.n_cells))
    positions = np.array([[[10.0, 10.0], [50.0, 50.0]]])
    slow = reach_partition(grid, positions, density, 1e-6, ZeroCurrent(), None, 0.0)
    fast = reach_partition(grid, positions, density, 1.0, ZeroCurrent(), None, 0.0)
    assert slow.total_cost[0] == pytest.approx(fast.total_cost[0], rel=1e-9) and slow.total_cost[0] > 0.0


# ------------------------------------------------------------------------------------- currents that beat U


@pytest.mark.parametrize(
    "scenario, overrides",
    [
        ("vortex", {"current": {"kind": "constant", "velocity_xy": (1.2, 0.0)}}),
        ("vortex", {"current": {"kind": "constant", "velocity_xy": (0.0, -1.0)}}),  # equal to U
        ("vortex", {"metric": {"speed": 1e-6}}),
        ("vortex", {"metric": {"speed": 0.3}}),
        ("double_gyre", {"metric": {"speed": 0.25}}),
        ("coastal", {"metric": {"speed": 0.2}}),
        (
            "still_water",
            {"metric": {"kind": "reach", "speed": 0.5}, "current": {"kind": "constant", "velocity_xy": (0.6, 0)}},
        ),
        ("default", {"metric": {"kind": "reach", "speed": 0.25}}),
    ],
)
def test_a_current_that_beats_u_over_q_is_refused_for_the_travel_time_metric(scenario, overrides):
    with pytest.raises(FieldValueError, match=r"metric\.speed U = .* does not beat the current") as error:
        make_scenario(scenario, **overrides)
    assert error.value.path == "metric.speed"


def test_a_current_just_below_u_is_accepted_and_costs_are_finite():
    env = parallel_env(scenario="vortex", grid_cells=16, current={"kind": "constant", "velocity_xy": (0.99, 0.0)})
    _, infos = env.reset(seed=0)
    cost = infos["asv_0"]["coverage_cost"]
    reference = env.cost_reference
    assert math.isfinite(cost) and cost > 0.0
    # the saturated cost bounds every point's: H ≤ M_Q·(U·T_sat)²
    assert cost <= env.density_grid.sum() * env.grid.cell_area * saturation_distance(60.0, 60.0) ** 2
    assert cost / reference < 1e6


# ----------------------------------------------------------------------------------------------- properties


@pytest.fixture(scope="module")
def preset_envs(tmp_path_factory):
    envs = {name: _episode_env(name, grid_cells=16) for name in TRAVEL_TIME_PRESETS}
    pytest.importorskip("netCDF4")
    from examples.ocean_dataset import write_dataset

    path = write_dataset(tmp_path_factory.mktemp("dataset") / "coast.nc")
    envs["dataset"] = _episode_env("dataset", grid_cells=16, current={"path": str(path)})
    return envs


def _at_sea(env, raw: np.ndarray) -> np.ndarray:
    """``raw`` (n, 2) in [0, 1]² mapped into Q, the points on land left out."""
    x_min, x_max, y_min, y_max = env.config.region
    positions = np.array([x_min, y_min]) + raw * [x_max - x_min, y_max - y_min]
    current = env.config.current
    return positions[~current.land(positions)] if current.has_land else positions


@settings(max_examples=16, deadline=None)
@given(
    scenario=st.sampled_from([*TRAVEL_TIME_PRESETS, "dataset"]),
    raw=st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=2, max_size=8),
    t=st.sampled_from([0.0, 137.0, 390.0, 1800.0]),
)
def test_h_is_finite_positive_and_never_lower_with_a_vessel_removed(preset_envs, scenario, raw, t):
    env = preset_envs[scenario]
    positions = _at_sea(env, np.array(raw, dtype=np.float64))
    if positions.shape[0] < 2:
        return
    n = positions.shape[0]
    full = _statistics(env, positions[None], t).total_cost[0]
    assert math.isfinite(full) and full > 0.0
    # the fleet without vessel i: vessel i moved onto vessel (i + 1)'s spot, where it adds nothing (ties go first)
    reduced = np.repeat(positions[None], n, axis=0)
    reduced[np.arange(n), np.arange(n)] = positions[(np.arange(n) + 1) % n]
    without = _statistics(env, reduced, t).total_cost
    assert np.all(np.isfinite(without)) and np.all(without >= full * (1 - 1e-12))


@pytest.mark.parametrize(
    "overrides",
    [
        {"region": (0.0, 1e6, 0.0, 1e6)},
        {"region": (0.0, 1e5, 0.0, 1e5)},
        {"metric": {"time_step": 0.01}},
    ],
)
def test_a_search_that_would_hold_too_many_current_samples_is_refused(overrides):
    # a 1000 km Q with a 600 s tide once took 62 s a step at 10⁷ m and asked for 270 GiB at 10⁹ m
    with pytest.raises(FieldValueError, match=r"metric\.time_step: the travel-time search would hold .* MiB"):
        make_scenario("coastal", **overrides)


def _current(family: str, strength: float, x: float, y: float):
    """A current of ``family`` whose peak stays below U = 1 m/s, shaped by ``strength`` ∈ [0, 1] and a place."""
    from flowcov_env.currents import DoubleGyre, LambOseenVortex, ShearFlow, TidalStream

    if family == "vortex":  # peak ≈ 0.102·Γ/r_c
        return LambOseenVortex(centre=(x, y), circulation=strength * 70.0, core_radius=8.0)
    if family == "gyre":
        return DoubleGyre(amplitude=0.05 + 0.25 * strength, epsilon=0.25, period=300.0)  # peak ≤ 3A
    if family == "shear":
        return ShearFlow(speed=0.05 + 0.85 * strength, centre_y=y, half_width=10.0)
    if family == "tide":
        return TidalStream(mean=0.05, amplitude=0.8 * strength, period=400.0, direction=x / 10.0)
    return Island(flow=TidalStream(mean=0.05, amplitude=0.6 * strength, period=600.0), centre=(x, y), radius=6.0)


@settings(max_examples=16, deadline=None)
@given(
    family=st.sampled_from(["vortex", "gyre", "shear", "tide", "island"]),
    strength=st.floats(0.0, 1.0),
    place=st.tuples(st.floats(15.0, 45.0), st.floats(15.0, 45.0)),
    raw=st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=2, max_size=6),
    t=st.floats(0.0, 600.0),
)
def test_h_is_monotone_in_any_current_below_u(family, strength, place, raw, t):
    current = _current(family, strength, *place)
    assert current.max_speed(2000.0) < 1.0
    grid = Grid((0.0, 60.0, 0.0, 60.0), 16, 16)
    land = current.land_mask(grid) if current.has_land else None
    density = np.where(land, 0.0, 1.0) if land is not None else np.ones(grid.n_cells)
    positions = np.array(raw, dtype=np.float64) * 60.0
    if current.has_land:
        positions = positions[~current.land(positions)]
    n = positions.shape[0]
    if n < 2:
        return
    fleets = np.repeat(positions[None], n + 1, axis=0)
    fleets[np.arange(1, n + 1), np.arange(n)] = positions[(np.arange(n) + 1) % n]  # vessel i onto i + 1: removed
    stats = reach_partition(grid, fleets, np.repeat(density[None], n + 1, axis=0), 1.0, current, None, t, land)
    full, without = stats.total_cost[0], stats.total_cost[1:]
    assert math.isfinite(full) and full > 0.0 and np.all(np.isfinite(without))
    assert np.all(without >= full * (1 - 1e-12))
    assert stats.unreachable_mass[0] == 0.0  # every water point is reached when the current is below U
