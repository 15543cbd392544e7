"""The compiled kernels against the numpy references they replace (no timings here, correctness only)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowcov_env import core, parallel_env
from flowcov_env._numba import HAVE_NUMBA
from flowcov_env.core import StepModel
from flowcov_env.currents import (
    FIG2_CURRENT,
    ZUO2016_CURRENT,
    ConstantCurrent,
    GaussMarkovCurrent,
    RotaryTidalCurrent,
    ZeroCurrent,
)
from flowcov_env.density import mixture_density, mixture_density_kernel
from flowcov_env.observation import build_observations, build_observations_compiled
from flowcov_env.partition import (
    FastPartition,
    Grid,
    MetricConfig,
    cell_statistics,
    kernels,
    partition_statistics,
    travel_cost,
)
from flowcov_env.scenarios import SCENARIOS, make_scenario

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available (or FLOWCOV_NUMBA=0)")

#: travel times agree to the panel tolerance (1e-10·U in the mean current); costs to a little more
COST_RTOL = 1e-8


def _positions(rng, region, batch, n, spread=0.3):
    x0, x1, y0, y1 = region
    w, h = x1 - x0, y1 - y0
    positions = rng.uniform([x0 - spread * w, y0 - spread * h], [x1 + spread * w, y1 + spread * h], size=(batch, n, 2))
    positions[0, 1] = positions[0, 0]  # two coincident vessels (ties go to the first)
    positions[0, 2] = [x0 + 0.5 * w / 16, y0 + 0.5 * h / 16]  # a vessel on a grid point of a 16-cell grid
    positions[-1] = rng.normal([x0 + 0.8 * w, y0 + 0.2 * h], 0.02 * w, size=(n, 2))  # a tight cluster
    return positions


def _assert_stats_close(fast, reference, cost_rtol=COST_RTOL):
    np.testing.assert_array_equal(fast.labels, reference.labels)
    np.testing.assert_allclose(
        fast.cell_costs, reference.cell_costs, rtol=cost_rtol, atol=1e-12 * reference.cell_costs.max()
    )
    np.testing.assert_allclose(fast.masses, reference.masses, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fast.centroids, reference.centroids, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(fast.unreachable_mass, reference.unreachable_mass, rtol=1e-12, atol=1e-15)


CURRENTS = {
    "zero": ZeroCurrent(),
    "constant": ConstantCurrent((0.3, -0.2)),
    "rotary": RotaryTidalCurrent(mean=(0.12, 0.05), amplitude=0.15, period=900.0),
    "fast_rotary": RotaryTidalCurrent(mean=(-0.1, 0.2), amplitude=0.3, period=60.0, phase=1.0),
    "fig2": FIG2_CURRENT,
    "zuo2016": ZUO2016_CURRENT,
}


@pytest.mark.parametrize(("reading", "tolerance"), [("frozen", 1e-6), ("exact", 1e-6), ("exact", 1e-9)])
@pytest.mark.parametrize("name", sorted(CURRENTS))
def test_warped_partition_matches_the_reference(name, reading, tolerance):
    """The kernel against the numpy reference: the frozen reading to rounding; the exact one (the kernel's
    certified fixed point against the bracketed root) to the tolerance, costs being squared times.
    """
    current = CURRENTS[name]
    speed = 3.0 if name == "zuo2016" else 1.0
    region = (0.0, 60.0, 0.0, 40.0)
    grid = Grid(region, 32, 24)
    metric = MetricConfig("warped", speed=speed, travel_time=reading, tolerance=tolerance)
    cost_rtol = COST_RTOL if reading == "frozen" else max(COST_RTOL, 2.0 * tolerance * (1.0 + tolerance))
    rng = np.random.default_rng(7)
    positions = _positions(rng, region, 4, 7)
    density = rng.uniform(0.1, 1.0, size=(4, grid.n_cells))
    state = np.zeros((4, 0))
    for t in (0.0, 3.3, 250.0):
        fast = partition_statistics(
            grid, positions, density, metric, current, state, t, speed_bound=current.max_speed(500.0)
        )
        reference = cell_statistics(
            travel_cost(positions, grid.points, metric, current, state, t),
            density,
            grid.points,
            grid.cell_area,
            positions,
        )
        _assert_stats_close(fast, reference, cost_rtol)


def test_euclidean_partition_matches_the_reference():
    region = (0.0, 10.0, 0.0, 10.0)
    grid = Grid(region, 16, 16)
    rng = np.random.default_rng(8)
    positions = _positions(rng, region, 5, 9)
    density = rng.uniform(0.0, 1.0, size=(5, grid.n_cells))
    metric = MetricConfig("euclidean")
    fast = partition_statistics(grid, positions, density, metric, ZeroCurrent(), np.zeros((5, 0)), 0.0)
    reference = cell_statistics(
        travel_cost(positions, grid.points, metric, ZeroCurrent(), np.zeros((5, 0)), 0.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    _assert_stats_close(fast, reference)


@pytest.mark.parametrize("parallel", [False, True])
def test_euclidean_tile_kernel_matches_the_reference(parallel):
    """The tile-bound Euclidean kernel (grids with many points per vessel) against the numpy reference: the same
    labels (ties to the lowest index: coincident vessels, a vessel on a grid point, a tight cluster, vessels
    outside Q), costs and moments to rounding.
    """
    region = (0.0, 60.0, 0.0, 40.0)
    grid = Grid(region, 96, 64)
    rng = np.random.default_rng(12)
    positions = _positions(rng, region, 4, 8)
    density = rng.uniform(0.0, 1.0, size=(4, grid.n_cells))
    metric = MetricConfig("euclidean")
    engine = FastPartition(grid, 8, metric, ZeroCurrent())
    assert engine.euclidean_tiles
    fast = engine(positions, density, np.zeros((4, 0)), 0.0, parallel=parallel)
    reference = cell_statistics(
        travel_cost(positions, grid.points, metric, ZeroCurrent(), np.zeros((4, 0)), 0.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    _assert_stats_close(fast, reference)


def test_per_copy_clocks_and_a_stochastic_current():
    current = GaussMarkovCurrent(mean_speed=0.3, speed_noise=0.05, direction_noise=0.2)
    grid = Grid((0.0, 60.0, 0.0, 60.0), 24, 24)
    metric = MetricConfig("warped", speed=1.0)
    rng = np.random.default_rng(9)
    state = current.initial_state(rng, (3,))
    positions = _positions(rng, (0.0, 60.0, 0.0, 60.0), 3, 8)
    density = np.ones((3, grid.n_cells))
    t = np.array([0.0, 10.0, 99.0])
    fast = FastPartition(grid, 8, metric, current, current.max_speed(1.0))(positions, density, state, t)
    for b in range(3):
        reference = cell_statistics(
            travel_cost(positions[b], grid.points, metric, current, state[b], t[b]),
            density[b],
            grid.points,
            grid.cell_area,
            positions[b],
        )
        _assert_stats_close(core.unbatched(fast, b), reference)


def test_a_current_faster_than_the_vessel_falls_back_to_the_reference():
    grid = Grid((0.0, 10.0, 0.0, 10.0), 16, 16)
    metric = MetricConfig("warped", speed=1.0)
    current = ConstantCurrent((2.0, 0.0))
    positions = np.array([[[8.0, 5.0], [2.0, 2.0]]])
    density = np.ones((1, grid.n_cells))
    fast = partition_statistics(grid, positions, density, metric, current, np.zeros((1, 0)), 0.0)
    reference = cell_statistics(
        travel_cost(positions, grid.points, metric, current, np.zeros((1, 0)), 0.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    assert np.any(fast.labels == -1)
    _assert_stats_close(fast, reference)


@pytest.mark.parametrize(("scenario", "action"), [("default", None), ("strong_current", 0.0)])
def test_kernel_status_is_clean_on_an_episode_and_panels_pass_their_check(scenario, action):
    """No copy is handed to the numpy reference on a preset's episode (random actions, or none: the fleet then
    drifts out of Q, where trips are long and the fixed point is certified point by point).
    """
    env = parallel_env(scenario=scenario)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    simulation = env.simulation
    fast = simulation.model.fast_partition
    for _ in range(60):
        env.step({a: rng.uniform(-1, 1, 2) if action is None else np.full(2, action) for a in env.agents})
        tables = fast.tables(simulation.current_state, simulation.time)
        assert tables.panel_ok.all()
        _, status = fast._run(simulation.eta[..., :2], simulation.density, tables, False)
        assert status[0] == kernels.STATUS_OK


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_compiled_and_numpy_pipelines_agree_over_an_episode(scenario):
    # the kernel certifies exact travel times to metric.tolerance, the numpy reference brackets them to rounding
    overrides = dict(grid_cells=24, max_cycles=40, parameter_spread=0.1, metric={"tolerance": 1e-9})
    envs = [parallel_env(scenario=scenario, **overrides) for _ in range(2)]
    envs[1].simulation.model = StepModel(envs[1].config, use_kernels=False)
    assert envs[0].simulation.model.use_kernels and not envs[1].simulation.model.use_kernels
    first = [env.reset(seed=21)[0] for env in envs]
    for agent in first[0]:
        np.testing.assert_array_equal(first[0][agent], first[1][agent])
    rng = np.random.default_rng(4)
    for _ in range(40):
        actions = {a: rng.uniform(-1, 1, 2) for a in envs[0].agents}
        (obs_a, rew_a, _, _, info_a), (obs_b, rew_b, _, _, info_b) = (env.step(actions) for env in envs)
        for agent in obs_a:
            np.testing.assert_allclose(obs_a[agent], obs_b[agent], rtol=1e-6, atol=1e-6)
            assert rew_a[agent] == pytest.approx(rew_b[agent], rel=1e-7, abs=1e-9)
            assert info_a[agent]["coverage_cost"] == pytest.approx(info_b[agent]["coverage_cost"], rel=1e-7)
        np.testing.assert_allclose(envs[0].vessel_states[0], envs[1].vessel_states[0], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("mode", ["thrust", "velocity"])
def test_integrator_kernel_equals_the_numpy_rk4(mode):
    config = make_scenario("default", action_mode=mode, parameter_spread=0.2)
    fast, slow = StepModel(config), StepModel(config, use_kernels=False)
    rng = np.random.default_rng(5)
    eta = np.concatenate([rng.uniform(0, 60, (3, 8, 2)), rng.uniform(-math.pi, math.pi, (3, 8, 1))], axis=-1)
    nu = rng.normal(0, 0.3, (3, 8, 3))
    coefficients = config.vessel.coefficients * rng.uniform(0.8, 1.2, (3, 8, 6))
    action = rng.uniform(-1, 1, (3, 8, 2))
    t = np.array([0.0, 17.0, 301.5])
    a = core.integrate(fast, eta, nu, coefficients, action, np.zeros((3, 0)), t)
    b = core.integrate(slow, eta, nu, coefficients, action, np.zeros((3, 0)), t)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-13)


def test_observation_and_density_kernels_equal_the_references():
    config = make_scenario("default", observation_extras=("centroid",))
    model = StepModel(config)
    rng = np.random.default_rng(6)
    eta = np.concatenate([rng.uniform(-200, 260, (4, 8, 2)), rng.uniform(-math.pi, math.pi, (4, 8, 1))], axis=-1)
    eta[0, 3, :2] = eta[0, 1, :2]  # coincident vessels: neighbours ordered by index
    nu = rng.normal(0, 2.0, (4, 8, 3))
    current = rng.normal(0, 1.0, (4, 8, 2))
    centres = rng.uniform(0, 60, (4, 9, 2))
    weights = rng.uniform(0.2, 1.0, (4, 9))
    phi = mixture_density(eta[..., :2], centres, model.sigmas, weights)
    out = np.empty((4, 8))
    mixture_density_kernel(eta[..., :2], centres, model.sigmas, weights, out)
    np.testing.assert_allclose(out, phi, rtol=1e-13, atol=1e-300)
    scales = core.observation_scales(model, phi.max(axis=-1) * 0.7)
    cycle = np.array([0, 5, 399, 400])
    centroids = eta[..., :2] + rng.normal(0, 30, (4, 8, 2))
    reference = build_observations(model.observation_layout, scales, eta, nu, current, phi, cycle, centroids)
    compiled = build_observations_compiled(model.observation_layout, scales, eta, nu, current, phi, cycle, centroids)
    np.testing.assert_array_equal(compiled, reference)
