"""Known-answer tests of the physics: currents, vessel dynamics, travel time, partition and H."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from flowcov_env.currents import (
    FIG2_CURRENT,
    ZUO2016_CURRENT,
    ConstantCurrent,
    GaussMarkovCurrent,
    RotaryTidalCurrent,
    ZeroCurrent,
)
from flowcov_env.density import DensityConfig, mixture_density
from flowcov_env.partition import Grid, MetricConfig, cell_statistics, travel_cost, travel_time, warped_travel_time
from flowcov_env.vessel import CYBERSHIP2, rk4_substep

NO_STATE = np.zeros((0,))
TIME_VARYING = [
    FIG2_CURRENT,
    ZUO2016_CURRENT,
    RotaryTidalCurrent(mean=(0.1, -0.2), amplitude=0.3, period=50.0, phase=0.4),
]


@pytest.mark.parametrize("current", TIME_VARYING, ids=["fig2", "zuo2016", "rotary"])
def test_displacement_is_the_time_integral_of_velocity(current):
    for t0, duration in [(0.0, 1.0), (0.7, 3.5), (4.0, 20.0)]:
        exact = current.displacement(NO_STATE, t0, np.array(duration))
        numeric = [
            integrate.quad(lambda s, k=k: current.uniform_velocity(NO_STATE, s)[k], t0, t0 + duration)[0]
            for k in range(2)
        ]
        np.testing.assert_allclose(exact, numeric, rtol=1e-9, atol=1e-9)


def _drift(current, state, t_end: float, substeps: int) -> np.ndarray:
    eta = np.array([[3.0, -2.0, 0.7]])
    nu = np.zeros((1, 3))
    h = t_end / substeps
    for k in range(substeps):
        eta, nu = rk4_substep(
            eta,
            nu,
            np.zeros((1, 2)),
            CYBERSHIP2.coefficients[None],
            lambda p, t: current.velocity(state, p, t),
            k * h,
            h,
        )
        assert np.all(nu == 0.0), "zero thrust from rest must keep the vessel at rest relative to the water"
    return eta


def test_zero_thrust_drifts_exactly_with_a_constant_current():
    current = ConstantCurrent((0.3, -0.2))
    eta = _drift(current, NO_STATE, 40.0, 80)
    np.testing.assert_allclose(eta[0, :2], [3.0 + 0.3 * 40.0, -2.0 - 0.2 * 40.0], rtol=0, atol=1e-12)
    assert eta[0, 2] == 0.7


@pytest.mark.parametrize("current", TIME_VARYING, ids=["fig2", "zuo2016", "rotary"])
def test_zero_thrust_drifts_with_a_time_varying_current(current):
    eta = _drift(current, NO_STATE, 6.0, 120)
    expected = np.array([3.0, -2.0]) + current.displacement(NO_STATE, 0.0, np.array(6.0))
    np.testing.assert_allclose(eta[0, :2], expected, rtol=1e-8, atol=1e-8)


def test_straight_line_surge_settles_where_thrust_balances_damping():
    vessel = CYBERSHIP2
    thrust = 0.6 * vessel.thrust_max
    eta, nu = np.zeros((1, 3)), np.zeros((1, 3))
    h, steps = 0.25, 1200
    for k in range(steps):
        eta, nu = rk4_substep(
            eta, nu, np.array([[thrust, 0.0]]), vessel.coefficients[None], lambda p, t: np.zeros_like(p), k * h, h
        )
    t = h * steps
    terminal = thrust / vessel.d_u
    analytic = terminal * (1.0 - math.exp(-vessel.d_u * t / vessel.m_u))
    assert nu[0, 0] == pytest.approx(analytic, rel=1e-9)
    assert nu[0, 0] == pytest.approx(terminal, rel=1e-3)
    assert nu[0, 1] == 0.0 and nu[0, 2] == 0.0 and eta[0, 1] == 0.0
    distance = terminal * (t - vessel.m_u / vessel.d_u * (1.0 - math.exp(-vessel.d_u * t / vessel.m_u)))
    assert eta[0, 0] == pytest.approx(distance, rel=1e-8)


def test_turning_at_constant_torque_settles_at_the_damping_balance():
    vessel = CYBERSHIP2
    eta, nu = np.zeros((1, 3)), np.zeros((1, 3))
    for k in range(400):
        eta, nu = rk4_substep(
            eta, nu, np.array([[0.0, 0.5]]), vessel.coefficients[None], lambda p, t: np.zeros_like(p), k * 0.1, 0.1
        )
    assert nu[0, 2] == pytest.approx(0.5 / vessel.d_r, rel=1e-6)


def test_closed_form_travel_time_against_a_brute_force_root():
    rng = np.random.default_rng(3)
    speed = 1.3
    for _ in range(200):
        d = rng.normal(size=2) * 10
        w = rng.normal(size=2)
        w *= rng.uniform(0, 0.95 * speed) / np.linalg.norm(w)
        closed = float(travel_time(d, w, speed))
        root = optimize.brentq(lambda T, d=d, w=w: np.linalg.norm(d - w * T) - speed * T, 0.0, 1e4, xtol=1e-14)
        assert closed == pytest.approx(root, rel=1e-10)


@pytest.mark.parametrize(
    "current",
    [ZUO2016_CURRENT, RotaryTidalCurrent(mean=(0.2, 0.0), amplitude=0.3, period=200.0)],
    ids=["zuo2016", "rotary"],
)
def test_fixed_point_travel_time_against_a_brute_force_root(current):
    rng = np.random.default_rng(4)
    speed = 3.0 if current is ZUO2016_CURRENT else 1.0
    for _ in range(50):
        d = rng.normal(size=2) * 8
        t0 = rng.uniform(0, 5)
        T = float(warped_travel_time(d, current, NO_STATE, t0, speed, iterations=25))
        root = optimize.brentq(
            lambda s, d=d, t0=t0: np.linalg.norm(d - current.displacement(NO_STATE, t0, np.array(s))) - speed * s,
            1e-12,
            1e4,
            xtol=1e-13,
        )
        assert T == pytest.approx(root, rel=1e-7)
        # the default three iterations are within 1 % when the current changes slowly over a trip
        T3 = float(warped_travel_time(d, current, NO_STATE, t0, speed, iterations=3))
        assert T3 == pytest.approx(root, rel=1e-2)


@pytest.mark.parametrize("iterations", [1, 3])
def test_a_drifted_disc_that_leaves_out_a_vessel_certifies_it_arrives_later(iterations):
    """The pruning lemma of :mod:`flowcov_env.partition.kernels`: if ‖q − p_j − D(τ)‖ > U·τ at τ = T_i + ε, where
    ε = L^k·(hi − lo) bounds the error of j's k-th iterate (L = hi·sup‖m′‖/(U − sup‖m‖), [lo, hi] holding
    j's iterates and its exact time), then j's k-th iterate exceeds T_i. Random pairs, reference iterates.
    """
    current = RotaryTidalCurrent(mean=(0.12, 0.05), amplitude=0.15, period=120.0)
    speed, start = 1.0, 7.0
    taus = np.linspace(1e-3, 300.0, 30001)
    mean = current.displacement(NO_STATE, start, taus) / taus[:, None]
    slope = 1.01 * np.linalg.norm(np.diff(mean, axis=0), axis=1).max() / (taus[1] - taus[0])
    bound = np.linalg.norm(mean, axis=1).max()
    rng = np.random.default_rng(11)
    q, p_i, p_j = rng.uniform(-30.0, 30.0, (3, 4000, 2))
    p_j = np.where(rng.uniform(size=(4000, 1)) < 0.5, p_j, p_i + rng.normal(0.0, 3.0, (4000, 2)))  # near ties
    t_i = warped_travel_time(q - p_i, current, NO_STATE, start, speed, iterations)
    iterates = np.stack(
        [warped_travel_time(q - p_j, current, NO_STATE, start, speed, k) for k in range(iterations + 1)]
    )
    exact = warped_travel_time(q - p_j, current, NO_STATE, start, speed, 60)
    lo = np.minimum(iterates.min(axis=0), exact)
    hi = np.maximum(iterates.max(axis=0), exact)
    error = np.minimum(1.0, hi * slope / (speed - bound)) ** iterations * (hi - lo)
    tau = t_i + error
    drift = current.displacement(NO_STATE, start, tau)
    left_out = np.linalg.norm(q - p_j - drift, axis=1) > speed * tau
    later = iterates[-1] > t_i
    assert np.all(later[left_out])
    # not vacuous, and the band it cannot decide thins with the iterations (half the pairs are near ties)
    assert left_out.sum() > 1000
    assert (later & ~left_out).sum() < {1: 0.15, 3: 0.02}[iterations] * later.sum()


def test_unreachable_points_cost_infinity_and_are_left_out():
    # a current faster than the vessel: everything upstream is unreachable
    d = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    times = travel_time(d, np.array([2.0, 0.0]), 1.0)
    assert math.isinf(times[0]) and math.isfinite(times[1]) and math.isinf(times[2])
    assert times[1] == pytest.approx(1.0 / 3.0)  # downstream at ground speed 3
    grid = Grid((0.0, 10.0, 0.0, 10.0), 16, 16)
    positions = np.array([[8.0, 5.0]])
    costs = travel_cost(
        positions,
        grid.points,
        MetricConfig("warped", speed=1.0, travel_time="frozen"),
        ConstantCurrent((2.0, 0.0)),
        NO_STATE,
        0.0,
    )
    density = np.ones(grid.n_cells)
    stats = cell_statistics(costs, density, grid.points, grid.cell_area, positions)
    assert np.any(stats.labels == -1)
    assert stats.masses[0] + stats.unreachable_mass == pytest.approx(100.0)
    assert np.isfinite(stats.total_cost)


def test_warped_partition_equals_the_standard_one_in_still_water():
    rng = np.random.default_rng(5)
    grid = Grid((0.0, 60.0, 0.0, 40.0), 48, 32)
    positions = rng.uniform([0, 0], [60, 40], size=(3, 8, 2))
    density = np.ones(grid.n_cells)
    euclid = cell_statistics(
        travel_cost(positions, grid.points, MetricConfig("euclidean"), ZeroCurrent(), np.zeros((3, 0)), 0.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    for current in (ZeroCurrent(), ConstantCurrent((0.0, 0.0))):
        warped = cell_statistics(
            travel_cost(positions, grid.points, MetricConfig("warped", speed=1.7), current, np.zeros((3, 0)), 0.0),
            density,
            grid.points,
            grid.cell_area,
            positions,
        )
        np.testing.assert_array_equal(warped.labels, euclid.labels)
        np.testing.assert_allclose(warped.cell_costs, euclid.cell_costs, rtol=1e-12)


def _independent_h(positions, cost_of, density_of, region, blocks=48, order=8):
    """H = ∫_Q min_i f(p_i, q) φ(q) dq by tensor Gauss–Legendre quadrature on blocks × blocks squares,
    written without the project's partition code (the min replaces the labels).
    """
    nodes, weights = np.polynomial.legendre.leggauss(order)
    x_min, x_max, y_min, y_max = region
    hx, hy = (x_max - x_min) / blocks, (y_max - y_min) / blocks
    xs = (x_min + hx * (np.arange(blocks)[:, None] + 0.5 * (nodes + 1.0))).ravel()
    ys = (y_min + hy * (np.arange(blocks)[:, None] + 0.5 * (nodes + 1.0))).ravel()
    wx = np.tile(weights * hx / 2, blocks)
    wy = np.tile(weights * hy / 2, blocks)
    qx, qy = np.meshgrid(xs, ys, indexing="xy")
    q = np.stack([qx.ravel(), qy.ravel()], axis=-1)
    least = np.min([cost_of(p, q) for p in positions], axis=0)
    return float(np.sum(least * density_of(q) * np.outer(wy, wx).ravel()))


@pytest.mark.parametrize("metric_kind", ["euclidean", "warped"])
def test_grid_cost_agrees_with_independent_quadrature(metric_kind):
    region = (0.0, 10.0, 0.0, 10.0)
    config = DensityConfig()
    rng = np.random.default_rng(6)
    centres, weights = config.sample(region, rng)
    sigmas = config.sigmas(region)
    positions = np.array([[2.0, 3.0], [7.5, 6.0], [4.0, 8.5]])
    w = np.array([0.25, -0.15])
    speed = 1.0

    def density_of(q):
        squared = ((q[:, None, :] - centres[None]) ** 2).sum(-1)
        return (np.exp(-squared / (2 * sigmas**2)) / (sigmas * math.sqrt(2 * math.pi))) @ weights

    if metric_kind == "euclidean":
        metric, current = MetricConfig("euclidean"), ZeroCurrent()

        def cost_of(p, q):
            return ((q - p) ** 2).sum(-1)
    else:
        metric, current = MetricConfig("warped", speed=speed, travel_time="frozen"), ConstantCurrent(tuple(w))

        def cost_of(p, q):
            # textbook root of (U² − ‖w‖²)T² + 2(d·w)T − ‖d‖² = 0, not the code's cancellation-free form
            d = q - p
            a, b, c = speed**2 - w @ w, d @ w, (d**2).sum(-1)
            return (speed * (-b + np.sqrt(b**2 + a * c)) / a) ** 2

    reference = _independent_h(positions, cost_of, density_of, region)
    grid = Grid(region, 128, 128)
    density = mixture_density(grid.points, centres, sigmas, weights)
    stats = cell_statistics(
        travel_cost(positions, grid.points, metric, current, NO_STATE, 0.0),
        density,
        grid.points,
        grid.cell_area,
        positions,
    )
    assert float(stats.total_cost) == pytest.approx(reference, rel=1e-3)
    mass = _independent_h(positions[:1], lambda p, q: np.ones(len(q)), density_of, region)
    assert stats.masses.sum() == pytest.approx(mass, rel=1e-4)


def test_centroids_and_masses_of_a_symmetric_split():
    grid = Grid((0.0, 2.0, 0.0, 1.0), 40, 20)
    positions = np.array([[0.5, 0.5], [1.5, 0.5]])
    stats = cell_statistics(
        travel_cost(positions, grid.points, MetricConfig(), ZeroCurrent(), NO_STATE, 0.0),
        np.ones(grid.n_cells),
        grid.points,
        grid.cell_area,
        positions,
    )
    np.testing.assert_allclose(stats.masses, [1.0, 1.0])
    np.testing.assert_allclose(stats.centroids, positions, atol=1e-12)
    # H of a unit square about its centre, ∫∫ (x² + y²) = 1/6, by the midpoint rule with h = 0.05: 2(1/12 − h²/12)
    h = 0.05
    np.testing.assert_allclose(stats.cell_costs, [2 * (1 / 12 - h**2 / 12)] * 2, rtol=1e-12)


def test_per_vessel_density_estimates_give_per_vessel_masses():
    grid = Grid((0.0, 2.0, 0.0, 1.0), 40, 20)
    positions = np.array([[0.5, 0.5], [1.5, 0.5]])
    costs = travel_cost(positions, grid.points, MetricConfig(), ZeroCurrent(), NO_STATE, 0.0)
    estimates = np.stack([np.full(grid.n_cells, 2.0), np.full(grid.n_cells, 3.0)])
    stats = cell_statistics(costs, estimates, grid.points, grid.cell_area, positions)
    np.testing.assert_allclose(stats.masses, [2.0, 3.0])


def test_gauss_markov_current_is_seeded_and_stays_in_its_bounds():
    current = GaussMarkovCurrent(
        mean_speed=0.3,
        speed_rate=0.05,
        speed_noise=0.2,
        speed_bounds=(0.1, 0.5),
        direction_spread=0.4,
        direction_noise=0.3,
        direction_rate=0.05,
    )

    def run(seed):
        rng = np.random.default_rng(seed)
        state = current.initial_state(rng, (16,))
        history = []
        for k in range(500):
            state = current.advance(state, k * 1.0, 1.0, rng)
            history.append(state)
        return np.asarray(history)

    a, b = run(7), run(7)
    np.testing.assert_array_equal(a, b)
    assert a[..., 0].min() >= 0.1 and a[..., 0].max() <= 0.5
    assert np.abs(a[..., 1]).max() <= 0.4
    assert abs(a[..., 0].mean() - 0.3) < 0.03  # mean-reverting around the mean speed
    assert current.max_speed(1e6) == 0.5


def test_gauss_markov_step_matches_the_exact_ou_moments():
    current = GaussMarkovCurrent(
        mean_speed=1.0,
        speed_rate=0.1,
        speed_noise=0.05,
        speed_bounds=(0.0, 10.0),
        direction_spread=math.pi,
        direction_noise=0.0,
    )
    rng = np.random.default_rng(8)
    state = np.tile([1.5, 0.0], (200_000, 1))
    after = current.advance(state, 0.0, 2.0, rng)
    decay = math.exp(-0.2)
    assert after[:, 0].mean() == pytest.approx(1.0 + 0.5 * decay, abs=1e-3)
    assert after[:, 0].std() == pytest.approx(0.05 * math.sqrt((1 - decay**2) / 0.2), rel=1e-2)
