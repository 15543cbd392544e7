"""Known-answer tests of the paper's controller's parts and of the Lloyd reference (issue 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.adaptive_coverage import AdaptiveCoveragePolicy, EstimatedCentroids
from baselines.backstepping import AdaptiveBackstepping, BacksteppingConfig, lyapunov, theta_of
from baselines.estimator import DensityEstimator, EstimatorConfig
from baselines.guidance import GuidanceConfig, guidance, kinematic_law, wrap_angle
from baselines.lloyd import ClairvoyantLloydPolicy, best_cvt, lloyd_step
from baselines.local_cells import local_partition, view_positions
from baselines.policy import Policy
from flowcov_env import FlowCoverageEnv
from flowcov_env.currents import ConstantCurrent, ZeroCurrent
from flowcov_env.density import DensityConfig, gaussian_kernels, mixture_density
from flowcov_env.partition import Grid, MetricConfig
from flowcov_env.vessel import CYBERSHIP2, rk4_substep

REGION = (0.0, 60.0, 0.0, 60.0)


def _basis() -> tuple[np.ndarray, np.ndarray]:
    config = DensityConfig()
    centres, _ = config.sample(REGION, np.random.default_rng(0))
    return centres, config.sigmas(REGION)


def _lissajous(t: np.ndarray) -> np.ndarray:
    """A persistently exciting path covering Q (period 600 s)."""
    return np.stack(
        [30 + 27 * np.sin(2 * math.pi * t / 200.0), 30 + 27 * np.sin(2 * math.pi * t / 300.0 + 0.5)], axis=-1
    )


def test_estimator_recovers_true_weights_on_exciting_path():
    centres, sigmas = _basis()
    truth = np.array([0.3, 1.0, 0.6, 0.9, 0.2, 0.5, 1.2, 0.4, 0.8])
    config = EstimatorConfig(gamma=3000.0, f_gain=0.0, a_min=0.01).rescaled(6.0)
    estimator = DensityEstimator(config, n_vessels=1, n_kernels=9)
    dt = 1.0
    for t in np.arange(0.0, 1200.0, dt):
        p = _lissajous(np.array([t]))
        k = gaussian_kernels(p, centres, sigmas)
        estimator.record(k, mixture_density(p, centres, sigmas, truth), dt)
        estimator.update(dt)
    np.testing.assert_allclose(estimator.weights[0], truth, rtol=2e-3, atol=2e-3)


def test_projection_keeps_weights_at_least_a_min():
    centres, sigmas = _basis()
    a_min = 0.05
    config = EstimatorConfig(gamma=5e6, f_gain=1.0 / 216, zeta=0.5, a_min=a_min, initial=1.0)
    estimator = DensityEstimator(config, n_vessels=2, n_kernels=9)
    rng = np.random.default_rng(3)
    negative_truth = np.array([-1.0, 2.0, -0.5, 0.0, -2.0, 1.0, -1.0, 0.5, -0.3])  # pulls weights below a_min
    grid = Grid(REGION, 16, 16)
    grid_kernels = gaussian_kernels(grid.points, centres, sigmas)
    for _ in range(200):
        p = rng.uniform(0, 60, size=(2, 2))
        k = gaussian_kernels(p, centres, sigmas)
        estimator.record(k, k @ negative_truth, 1.0)
        first_moment = np.einsum("cm,nck->nmk", grid_kernels, grid.points[None] - p[:, None, :]) * grid.cell_area
        mass = estimator.density_on(grid_kernels).sum(axis=-1) * grid.cell_area
        f = estimator.f_matrix(first_moment, mass)
        weights = estimator.update(1.0, f, np.ones((2, 1)), estimator.weights[::-1, None, :])
        assert np.all(weights >= a_min)
        assert np.all(np.isfinite(weights))
    assert np.isclose(estimator.weights.min(), a_min)  # the bound is active, not just never approached


@pytest.mark.parametrize("seed", range(5))
def test_kinematic_law_gives_beta_dot_equal_minus_k2_beta(seed):
    rng = np.random.default_rng(seed)
    k1, k2, k3 = 0.1, 0.7, 2.0
    p = rng.uniform(0, 60, 2)
    target = rng.uniform(0, 60, 2)
    psi = rng.uniform(-math.pi, math.pi)
    v = rng.uniform(-0.3, 0.3)
    w = rng.uniform(-0.4, 0.4, 2)
    phi_error = rng.uniform(-0.05, 0.05)
    offset = target - p
    e, theta = np.hypot(*offset), math.atan2(offset[1], offset[0])
    alpha_u, alpha_r = kinematic_law(
        np.array(e), np.array(theta), np.array(psi), np.array(v), w, np.array(phi_error), k1, k2, k3
    )
    beta = float(wrap_angle(theta - psi))
    # (20) with u = α_u, r = α_r
    beta_dot = (
        alpha_u * math.sin(beta) - v * math.cos(beta) + w[0] * math.sin(theta) - w[1] * math.cos(theta)
    ) / e - alpha_r
    assert beta_dot == pytest.approx(-k2 * beta, abs=1e-12)
    # and along the kinematics (2), by a central difference
    h = 1e-5

    def bearing_error(dt: float) -> float:
        c, s = math.cos(psi + alpha_r * dt), math.sin(psi + alpha_r * dt)
        moved = p + dt * np.array(
            [alpha_u * math.cos(psi) - v * math.sin(psi) + w[0], alpha_u * math.sin(psi) + v * math.cos(psi) + w[1]]
        )
        d = target - moved
        del c, s
        return math.atan2(d[1], d[0]) - (psi + alpha_r * dt)

    numeric = (bearing_error(h) - bearing_error(-h)) / (2 * h)
    assert numeric == pytest.approx(-k2 * beta, rel=1e-5, abs=1e-8)


def test_guidance_is_the_bare_law_when_unsaturated_and_finite_at_the_target():
    config = GuidanceConfig(
        k1=0.05,
        k2=0.5,
        k3=0.0,
        speed_max=100.0,
        yaw_rate_max=100.0,
        arrival_radius=1.0,
        departure_radius=2.0,
        turn_slowdown=False,
    )
    p, target, psi, v, w = (
        np.array([[10.0, 10.0]]),
        np.array([[40.0, 30.0]]),
        np.array([0.3]),
        np.array([0.05]),
        np.array([[0.1, -0.2]]),
    )
    out = guidance(config, p, psi, v, w, target, np.zeros(1))
    offset = target - p
    expected = kinematic_law(
        np.hypot(*offset[0]), math.atan2(offset[0, 1], offset[0, 0]), psi, v, w, np.zeros(1), 0.05, 0.5, 0.0
    )
    np.testing.assert_allclose(out.alpha[0], np.concatenate(expected), rtol=1e-12)
    at_target = guidance(config, target, psi, v, w, target, np.zeros(1))
    assert np.all(np.isfinite(at_target.alpha)) and at_target.mode[0] == 1


def test_backstepping_lyapunov_function_is_non_increasing_without_saturation():
    vessel = CYBERSHIP2
    coefficients = vessel.coefficients
    theta = theta_of(coefficients)
    guide = GuidanceConfig(
        k1=0.02,
        k2=0.5,
        k3=0.0,
        speed_max=100.0,
        yaw_rate_max=100.0,
        arrival_radius=1.0,
        departure_radius=2.0,
        turn_slowdown=False,
    )
    config = BacksteppingConfig(
        k4=5.0,
        k5=3.0,
        gamma=(50.0, 50.0, 20.0, 2.0, 0.5, 1.0),
        theta_initial=tuple(0.6 * theta),
        theta_lower=(-1e9,) * 6,
        theta_upper=(1e9,) * 6,
        derivative_time_constant=0.0,
        alpha_dot_max=(1e9, 1e9),
        freeze_when_saturated=False,
    )
    controller = AdaptiveBackstepping(config, 1, np.array([1e9, 1e9]))
    eta, nu = np.array([[0.0, 0.0, 0.4]]), np.array([[0.3, 0.0, 0.0]])
    target, w = np.array([[60.0, 40.0]]), np.array([0.05, -0.03])
    dt, values, mode = 0.002, [], None
    for _ in range(5000):  # 10 s
        out = guidance(guide, eta[:, :2], eta[:, 2], nu[:, 1], w[None], target, np.zeros(1), mode)
        mode = out.mode
        alpha_dot = controller.filter_derivative(out.alpha, out.mode, dt)
        tau = controller.step(nu, out.alpha, alpha_dot, out.heading_error, out.cross_term, dt)
        if len(values) > 1:  # α̇ is a backward difference: V is meaningful from the second step on
            values.append(
                float(
                    lyapunov(
                        out.heading_error,
                        controller.z,
                        theta - controller.theta_hat,
                        coefficients[[0, 2]][None],
                        config,
                    )[0]
                )
            )
        else:
            values.append(math.nan)
        eta, nu = rk4_substep(eta, nu, tau, coefficients, lambda q, t: np.broadcast_to(w, q.shape), 0.0, dt)
        assert out.mode[0] == 0 and np.all(np.abs(tau) < 1e9)
    values = np.array(values[2:])
    increases = np.diff(values)
    assert values[-1] < 0.5 * values[0]
    assert increases.max() <= 1e-6 * values[0], f"V increased by {increases.max():.3g} (V0 = {values[0]:.3g})"


def test_lloyd_reaches_a_cvt_on_a_uniform_density():
    grid = Grid((0.0, 1.0, 0.0, 1.0), 32, 32)
    density = np.ones(grid.n_cells)
    metric = MetricConfig(kind="euclidean")
    result = best_cvt(density, grid, 4, metric, ZeroCurrent(), np.zeros(0), restarts=24, iterations=200, seed=1)
    centroids, cost = lloyd_step(result.positions, density, grid, metric, ZeroCurrent(), np.zeros(0), 0.0)
    assert np.max(np.linalg.norm(centroids - result.positions, axis=-1)) < 1e-9  # a fixed point: a CVT
    assert float(cost) == pytest.approx(result.cost)
    # four quarter squares: 4·(1/2)⁴/6 exactly, less the midpoint rule's h²/12 per axis on this grid
    h = 1.0 / 32
    assert result.cost == pytest.approx(1.0 / 24.0 - 2 * h * h / 12, rel=1e-9)
    np.testing.assert_allclose(np.sort(result.positions[:, 0]), [0.25, 0.25, 0.75, 0.75], atol=1e-9)


def test_best_cvt_on_the_paper_density_matches_the_model_reference():
    """docs/model.md §8: a = 1, Euclidean, Q in km: Lloyd's CVTs have H ≈ 75.7–76.8 (here on a coarse 32² grid)."""
    env = FlowCoverageEnv(scenario="still_water", region=(0.0, 10.0, 0.0, 10.0), grid_cells=32)
    env.reset(seed=0)
    result = best_cvt(
        env.density_grid,
        env.grid,
        8,
        env.config.metric,
        env.config.current,
        np.zeros(0),
        restarts=16,
        iterations=100,
        seed=0,
    )
    assert 75.0 <= result.cost <= 77.0


def test_local_cell_with_the_true_current_is_the_env_cell():
    """With a constant current, a vessel's own view of its warped cell is the env's (same code, same inputs)."""
    env = FlowCoverageEnv(scenario="default", current=ConstantCurrent(velocity_xy=(0.3, -0.1)), grid_cells=32)
    observations, _ = env.reset(seed=4)
    parts = env.observation_layout.unpack(
        np.stack([observations[a] for a in env.possible_agents]), env.observation_scales
    )
    positions = view_positions(parts["position"], parts["neighbours"])
    view = local_partition(
        positions,
        parts["current"],
        env.config.metric,
        env.grid,
        np.broadcast_to(env.density_grid, (8, env.grid.n_cells)),
    )
    stats = env.partition_statistics()
    for i in range(8):
        assert np.mean(view.own_mask[i] == (stats.labels == i)) > 0.995
        np.testing.assert_allclose(view.centroid[i], stats.centroids[i], atol=0.05)


@pytest.mark.parametrize("kind", ["warped", "euclidean"])
def test_local_views_from_the_kernel_equal_the_numpy_reference(kind):
    """Every vessel's view (its own measured current, its own estimate) through the kernel, against
    travel_cost + cell_statistics with the current frozen at the measured values.
    """
    from flowcov_env.currents import FrozenUniformCurrent
    from flowcov_env.partition import cell_statistics, travel_cost

    grid = Grid(REGION, 48, 48)
    rng = np.random.default_rng(5)
    n = 6
    own = rng.uniform(0, 60, (n, 2))
    positions = np.stack([np.roll(own, -i, axis=0) for i in range(n)])
    measured = rng.uniform(-0.4, 0.4, (n, 2))
    measured[0] = (1.2, 0.0)  # faster than U = 1 m/s: points against the flow are unreachable
    centres, sigmas = _basis()
    density = np.stack([mixture_density(grid.points, centres, sigmas, rng.uniform(0.2, 1.0, 9)) for _ in range(n)])
    metric = MetricConfig(kind=kind, speed=1.0)
    view = local_partition(positions, measured, metric, grid, density)
    frozen = MetricConfig(kind=kind, speed=1.0, travel_time="frozen")
    reference = cell_statistics(
        travel_cost(positions, grid.points, frozen, FrozenUniformCurrent(), measured, 0.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    np.testing.assert_array_equal(view.stats.labels, reference.labels)
    np.testing.assert_allclose(view.stats.masses, reference.masses, rtol=1e-10)
    np.testing.assert_allclose(view.stats.centroids, reference.centroids, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(view.stats.cell_costs, reference.cell_costs, rtol=1e-9)
    np.testing.assert_allclose(view.stats.unreachable_mass, reference.unreachable_mass, rtol=1e-9, atol=1e-12)
    if kind == "warped":
        assert reference.unreachable_mass[0] > 0


@pytest.mark.parametrize("factory", [AdaptiveCoveragePolicy, ClairvoyantLloydPolicy])
def test_policies_satisfy_the_interface_and_act_finitely(factory):
    env = FlowCoverageEnv(scenario="default", max_cycles=20, grid_cells=32)
    observations, _ = env.reset(seed=1)
    policy = factory(env)
    assert isinstance(policy, Policy) and policy.information
    policy.reset(1)
    while env.agents:
        actions = policy.act(observations)
        assert set(actions) == set(env.agents)
        assert all(a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1) for a in actions.values())
        observations, *_ = env.step(actions)
    if isinstance(policy.source, EstimatedCentroids):
        assert np.all(policy.source.estimator.weights >= policy.config.estimator.a_min)


def test_descent_target_is_the_centroid_for_the_euclidean_cost():
    from baselines.local_cells import descent_targets

    grid = Grid(REGION, 32, 32)
    rng = np.random.default_rng(2)
    own, neighbours = rng.uniform(5, 55, (3, 2)), None
    positions = np.stack([np.roll(own, -i, axis=0) for i in range(3)])  # view i: vessel i first
    del neighbours
    centres, sigmas = _basis()
    density = np.stack([mixture_density(grid.points, centres, sigmas, rng.uniform(0.2, 1.0, 9)) for _ in range(3)])
    metric = MetricConfig(kind="euclidean")
    view = local_partition(positions, np.zeros((3, 2)), metric, grid, density)
    np.testing.assert_allclose(descent_targets(view, np.zeros((3, 2)), metric, grid, density), view.centroid, atol=1e-9)


def test_a_scenario_gets_the_preset_for_its_water():
    """Presets by name; another scenario gets the current preset unless its water is still."""
    import dataclasses

    from baselines.adaptive_coverage import PRESETS, preset_for
    from flowcov_env.scenarios import make_scenario

    assert preset_for("default").guidance.station_gain > preset_for("still_water").guidance.station_gain
    assert preset_for(make_scenario("gauss_markov")) is PRESETS["gauss_markov"]
    assert preset_for(dataclasses.replace(make_scenario("still_water"), name="my_lake")) is PRESETS["still_water"]
    assert preset_for(dataclasses.replace(make_scenario("default"), name="my_tide")) is PRESETS["default"]
