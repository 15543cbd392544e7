"""The travel-time partition in a spatial flow (:mod:`flowcov_env.partition.reach`) against exact answers.

Zermelo's problem on the grid graph is held to: the closed form in a uniform current (straight lines are optimal
there), the closed-form extremals of a linear shear under refinement, an independent optimal-control solve
(shooting on the initial heading of Zermelo's navigation equation) in a steady and a time-varying double gyre,
the tangent-and-arc shortest path around an island in still water, the Voronoi partition in still water, and
its own per-vessel passes; then the unreachable points (a lake inside an island, a current faster than U).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy import ndimage, optimize
from scipy.integrate import solve_ivp
from scipy.interpolate import RegularGridInterpolator

from flowcov_env._numba import HAVE_NUMBA
from flowcov_env.currents import ConstantCurrent, LambOseenVortex, RotaryTidalCurrent, TidalStream, ZeroCurrent
from flowcov_env.partition import Grid, MetricConfig, cell_statistics, partition_statistics, travel_time
from flowcov_env.partition import reach as reach_module
from flowcov_env.partition.metric import exact_travel_time
from flowcov_env.partition.reach import (
    GridFlow,
    ReachConfig,
    reach_partition,
    reach_times,
    sample_flow,
    stencil_offsets,
)

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available (or FLOWCOV_NUMBA=0)")

U = 1.0  # through-water speed, m/s
L = 1000.0  # length scale of the fields, m
FloatArray = np.ndarray
FieldFunction = Callable[[FloatArray, float], FloatArray]


def _at(grid: Grid, field: FloatArray, targets: FloatArray) -> FloatArray:
    """A field on the grid nodes, bilinear at ``targets`` (m, 2) (well inside the node hull)."""
    x_min, x_max, y_min, y_max = grid.region
    xs = x_min + (np.arange(grid.cells_x) + 0.5) * (x_max - x_min) / grid.cells_x
    ys = y_min + (np.arange(grid.cells_y) + 0.5) * (y_max - y_min) / grid.cells_y
    return RegularGridInterpolator((xs, ys), field.reshape(grid.cells_y, grid.cells_x).T)(targets)


# ---------------------------------------------------------------------------------------------- uniform current


def test_stencil_is_every_primitive_offset():
    offsets = stencil_offsets(3)
    assert offsets.shape == (32, 2)
    assert len({tuple(o) for o in offsets}) == 32
    assert all(np.gcd(abs(i), abs(j)) == 1 and max(abs(i), abs(j)) <= 3 for i, j in offsets)
    assert stencil_offsets(1).shape == (8, 2) and stencil_offsets(4).shape == (48, 2)
    assert [ReachConfig().radius(Grid((0, 1, 0, 1), n, n)) for n in (32, 64, 128, 256)] == [4, 5, 7, 10]
    with pytest.raises(ValueError, match="stencil_radius"):
        ReachConfig(stencil_radius=0)


def test_uniform_current_is_the_closed_form_and_the_warped_partition():
    """Straight lines are optimal in a uniform steady current: T within 1 % of metric.travel_time at 64²
    (exactly within the seeded radius), and the partition labels as the warped one does at ≥ 99 % of the points.
    """
    grid = Grid((0.0, L, 0.0, L), 64, 64)
    current = ConstantCurrent((0.25, -0.15))
    rng = np.random.default_rng(3)
    positions = rng.uniform(100.0, 900.0, (8, 2))
    times = reach_times(grid, positions, U, current)
    exact = travel_time(grid.points[None] - positions[:, None], np.array(current.velocity_xy), U)
    relative = np.abs(times - exact) / exact
    print(f"\n  uniform current, 64²: max |ΔT|/T = {relative.max():.2e}, mean {relative.mean():.2e}")
    assert np.max(relative) < 0.01
    near = np.hypot(*(grid.points[None] - positions[:, None]).transpose(2, 0, 1)) < 3.9 * L / 64
    assert np.max(relative[near]) < 1e-12  # seeded with the closed form
    assert np.all(times >= exact * (1.0 - 1e-12))  # the graph's paths are real paths: never faster

    density = rng.uniform(0.5, 1.5, (1, grid.n_cells))
    ours = reach_partition(grid, positions[None], density, U, current, np.zeros((1, 0)), 0.0)
    warped = partition_statistics(
        grid, positions[None], density, MetricConfig(kind="warped", speed=U), current, np.zeros((1, 0)), 0.0
    )
    assert np.mean(ours.labels == warped.labels) >= 0.99
    np.testing.assert_allclose(ours.total_cost, warped.total_cost, rtol=0.02)


def test_uniform_tide_is_the_exact_straight_line_time():
    """In a uniform time-varying current the optimum is the straight line through the water (the reachable set is
    p + D(T) + the disk of radius U·T), whose time is metric.exact_travel_time: within 1 % at 64² in a 0.3 m/s
    rotary tide of period 600 s, where one edge takes up to a sixth of a period (Δt the default, P/32).
    """
    grid = Grid((0.0, L, 0.0, L), 64, 64)
    tide = RotaryTidalCurrent(mean=(0.1, 0.0), amplitude=0.3, period=600.0)
    source = np.array([400.0, 450.0])
    times = reach_times(grid, source[None], U, tide, 100.0, current_state=np.zeros(0))[0]
    exact = exact_travel_time(grid.points - source, tide, np.zeros(0), 100.0, U)
    relative = (times - exact) / exact
    print(f"\n  rotary tide, 64²: max |ΔT|/T = {np.abs(relative).max():.2e}")
    assert np.max(np.abs(relative)) < 0.01
    assert np.min(relative) > -0.004  # each crossing is a real trajectory, to the midpoint rules' error


# ---------------------------------------------------------------------------------- linear shear, under refinement

SHEAR_RATE = 0.5 / (L / 2)  # w = (γ (y − L/2), 0): 0.5 m/s at the walls
SHEAR_SOURCE = np.array([300.0, 400.0])


def _shear(points: FloatArray, t: float) -> FloatArray:
    w = np.zeros_like(points)
    w[..., 0] = SHEAR_RATE * (points[..., 1] - L / 2)
    return w


def _shear_end(theta0: FloatArray, t: FloatArray, start: FloatArray) -> FloatArray:
    """Where the Zermelo extremal of initial heading θ₀ in the shear is after t, in closed form.

    The navigation equation is dθ/dt = −γ cos²θ, so tan θ = tan θ₀ − γt (θ stays on its side of ±π/2), and
    y = y₀ + (U/γ)(sec θ₀ − sec θ), x = x₀ − (1/γ)[F(θ) − F(θ₀)] with
    F = (U/2) ln|sec θ + tan θ| + (γY₀ + U sec θ₀) tan θ − (U/2) sec θ tan θ, Y₀ = y₀ − L/2.
    """
    gamma = SHEAR_RATE
    sec0 = 1.0 / np.cos(theta0)
    tan0 = np.tan(theta0)
    tan1 = tan0 - gamma * t
    sec1 = np.sign(sec0) * np.sqrt(1.0 + tan1 * tan1)
    drift = gamma * (start[1] - L / 2) + U * sec0

    def antiderivative(sec: FloatArray, tan: FloatArray) -> FloatArray:
        return 0.5 * U * np.log(np.abs(sec + tan)) + drift * tan - 0.5 * U * sec * tan

    x = start[0] - (antiderivative(sec1, tan1) - antiderivative(sec0, tan0)) / gamma
    y = start[1] + (U / gamma) * (sec0 - sec1)
    return np.stack([x, y], axis=-1)


def _shear_times(start: FloatArray, targets: FloatArray) -> FloatArray:
    """Least time to each target through the shear: a fan of closed-form extremals, each near miss refined."""
    headings = np.linspace(-np.pi, np.pi, 1441)[:-1] + 1e-3  # off ±π/2, where sec θ₀ is infinite
    durations = np.linspace(1.0, 2000.0, 800)
    ends = _shear_end(headings[:, None], durations[None, :], start)  # (headings, durations, 2)
    result = []
    for target in targets:
        miss = np.linalg.norm(ends - target, axis=-1)
        best = np.inf
        rays = np.flatnonzero(miss.min(axis=1) < 0.03 * L)
        for group in np.split(rays, np.flatnonzero(np.diff(rays) > 1) + 1):
            ray = group[np.argmin(miss[group].min(axis=1))]
            guess = [headings[ray], durations[np.argmin(miss[ray])]]
            fit = optimize.least_squares(
                lambda z, target=target: (_shear_end(z[0], z[1], start) - target) / L,
                guess,
                xtol=1e-15,
                ftol=1e-15,
                gtol=1e-15,
            )
            if fit.x[1] > 0 and np.max(np.abs(fit.fun)) * L < 1e-6:
                best = min(best, fit.x[1])
        result.append(best)
    return np.array(result)


def test_shear_error_falls_under_refinement():
    """Max relative error of T at 40 points of a linear shear (exact: closed-form extremals); R = the default,
    growing with the grid (4, 5, 7, 10). Printed as a table (pytest -s).
    """
    rng = np.random.default_rng(0)
    targets = rng.uniform(60.0, 940.0, (60, 2))
    targets = targets[np.linalg.norm(targets - SHEAR_SOURCE, axis=1) > 150.0][:40]
    exact = _shear_times(SHEAR_SOURCE, targets)
    assert np.all(np.isfinite(exact))
    errors = {}
    print("\n  grid   R   max |ΔT|/T   mean |ΔT|/T")
    for cells in (32, 64, 128, 256):
        grid = Grid((0.0, L, 0.0, L), cells, cells)
        times = reach_times(grid, SHEAR_SOURCE[None], U, _shear, config=ReachConfig(steady=True))[0]
        relative = np.abs(_at(grid, times, targets) - exact) / exact
        errors[cells] = relative.max()
        print(f"  {cells:>3}²  {ReachConfig().radius(grid):>2}   {relative.max():.2e}     {relative.mean():.2e}")
    assert errors[32] > errors[64] > errors[128]
    assert errors[256] < errors[64]
    assert errors[64] < 0.006


# ------------------------------------------------------------------------------ double gyre, by shooting (Zermelo)

GYRE_SPEED = 0.5  # peak speed of the steady gyre, m/s
GYRE_OMEGA = 2.0 * np.pi / 600.0  # rad/s
GYRE_SOURCE = np.array([700.0, 450.0])
GYRE_TARGETS = np.array([[900.0, 700.0], [400.0, 300.0], [1300.0, 500.0], [600.0, 800.0], [1000.0, 200.0]])


def _gyre(x: FloatArray, y: FloatArray, t: float, eps: float) -> tuple[FloatArray, ...]:
    """The double gyre on [0, 2L] × [0, L] and its gradient: ψ = A sin(πf) sin(πy/L), f = εs x̃² + (1 − 2εs)x̃,
    s = sin ωt, x̃ = x/L; u = −∂ψ/∂y, v = ∂ψ/∂x, scaled so that a = Aπ/L is the peak speed at ε = 0.
    Returns u, v, ∂u/∂x, ∂u/∂y, ∂v/∂x, ∂v/∂y.
    """
    s = eps * np.sin(GYRE_OMEGA * t)
    xt, yt = x / L, y / L
    f = s * xt * xt + (1.0 - 2.0 * s) * xt
    fp, fpp = 2.0 * s * xt + 1.0 - 2.0 * s, 2.0 * s
    sf, cf, sy, cy = np.sin(np.pi * f), np.cos(np.pi * f), np.sin(np.pi * yt), np.cos(np.pi * yt)
    a, k = GYRE_SPEED, np.pi / L
    return (
        -a * sf * cy,
        a * cf * fp * sy,
        -a * k * cf * fp * cy,
        a * k * sf * sy,
        a * (-np.pi * sf * fp * fp + cf * fpp) * sy / L,
        a * k * cf * fp * cy,
    )


def _gyre_flow(eps: float) -> FieldFunction:
    def flow(points: FloatArray, t: float) -> FloatArray:
        u, v, *_ = _gyre(points[..., 0], points[..., 1], t, eps)
        return np.stack([u, v], axis=-1)

    return flow


def _zermelo(eps: float) -> Callable[[float, FloatArray], FloatArray]:
    """Right-hand side of (x, y, θ) for any number of rays: ẋ = U cos θ + u, ẏ = U sin θ + v,
    θ̇ = sin²θ ∂v/∂x + sin θ cos θ (∂u/∂x − ∂v/∂y) − cos²θ ∂u/∂y (Zermelo's navigation equation).
    """

    def rhs(t: float, z: FloatArray) -> FloatArray:
        x, y, theta = z.reshape(3, -1)
        u, v, ux, uy, vx, vy = _gyre(x, y, t, eps)
        s, c = np.sin(theta), np.cos(theta)
        return np.concatenate([U * c + u, U * s + v, s * s * vx + s * c * (ux - vy) - c * c * uy])

    return rhs


def _shooting_times(start: FloatArray, targets: FloatArray, t0: float, eps: float) -> FloatArray:
    """Least time to each target by shooting: a fan of 720 extremals gives the near misses (local minima of the
    miss over heading and time), each is refined by solving (θ₀, T) for a hit, in increasing T, and the least T
    of a hit is the optimum (every optimal path is an extremal).
    """
    rhs = _zermelo(eps)
    m, horizon = 720, 1500.0
    headings = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    fan = solve_ivp(rhs, (t0, t0 + horizon), np.concatenate([np.full(m, start[0]), np.full(m, start[1]), headings]),
                    rtol=1e-8, atol=1e-6, dense_output=True)  # fmt: skip
    durations = np.linspace(0.0, horizon, 1501)
    path = fan.sol(t0 + durations)
    xs, ys = path[:m], path[m : 2 * m]

    def end(z: FloatArray) -> FloatArray:
        ray = solve_ivp(rhs, (t0, t0 + z[1]), np.array([start[0], start[1], z[0]]), rtol=1e-11, atol=1e-9)
        return ray.y[:2, -1]

    result = []
    for target in targets:
        miss = np.hypot(xs - target[0], ys - target[1])
        local = (miss == ndimage.minimum_filter(miss, size=5, mode=("wrap", "nearest"))) & (miss < 0.1 * L)
        best = np.inf
        for ray, step in sorted(zip(*np.nonzero(local), strict=True), key=lambda rs: rs[1]):
            if durations[step] > best + 50.0:
                break
            fit = optimize.least_squares(
                lambda z, target=target: (end(z) - target) / L,
                [headings[ray], max(durations[step], 1.0)],
                x_scale=(1.0, 100.0),
                xtol=1e-13,
                ftol=1e-13,
                gtol=1e-13,
            )
            if fit.x[1] > 0 and np.max(np.abs(fit.fun)) * L < 1e-5:
                best = min(best, fit.x[1])
        result.append(best)
    return np.array(result)


def test_steady_double_gyre_matches_shooting():
    grid = Grid((0.0, 2 * L, 0.0, L), 128, 64)
    exact = _shooting_times(GYRE_SOURCE, GYRE_TARGETS, 0.0, 0.0)
    assert np.all(np.isfinite(exact))
    times = reach_times(grid, GYRE_SOURCE[None], U, _gyre_flow(0.0), config=ReachConfig(steady=True))[0]
    relative = np.abs(_at(grid, times, GYRE_TARGETS) - exact) / exact
    print(f"\n  steady double gyre, 128 × 64, vs shooting: max |ΔT|/T = {relative.max():.2e}")
    assert relative.max() < 0.004


def test_time_varying_double_gyre_matches_shooting_and_converges_in_the_time_step():
    """ε = 0.25, period 600 s, departure at t₀ = 100 s: at Δt = 2.5 s the graph is as close to shooting as in
    the steady gyre, and the times converge as Δt → 0 (against Δt = 0.625 s).
    """
    grid = Grid((0.0, 2 * L, 0.0, L), 128, 64)
    flow, t0 = _gyre_flow(0.25), 100.0
    exact = _shooting_times(GYRE_SOURCE, GYRE_TARGETS, t0, 0.25)
    assert np.all(np.isfinite(exact))
    by_step = {
        step: reach_times(grid, GYRE_SOURCE[None], U, flow, t0, config=ReachConfig(time_step=step, horizon=800.0))[0]
        for step in (80.0, 40.0, 20.0, 2.5, 0.625)
    }
    relative = np.abs(_at(grid, by_step[2.5], GYRE_TARGETS) - exact) / exact
    print(f"\n  time-varying double gyre, 128 × 64, Δt = 2.5 s, vs shooting: max |ΔT|/T = {relative.max():.2e}")
    assert relative.max() < 0.004
    reached = np.isfinite(by_step[0.625])
    gaps = [np.max(np.abs(by_step[step] - by_step[0.625])[reached]) for step in (80.0, 40.0, 20.0, 2.5)]
    print("  Δt (s) 80 / 40 / 20 / 2.5 against 0.625: max |ΔT| (s) = " + " / ".join(f"{g:.3f}" for g in gaps))
    assert gaps[0] > gaps[1] > gaps[2] > gaps[3]
    assert gaps[3] < 0.05  # s, over the whole grid
    # and the steady gyre is a different answer: the time dependence matters here
    steady = reach_times(grid, GYRE_SOURCE[None], U, _gyre_flow(0.0), config=ReachConfig(steady=True))[0]
    assert np.max(np.abs(steady - by_step[0.625])[reached]) > 10.0


# ------------------------------------------------------------------------------------------------ land and islands


def _around_disk(start: FloatArray, target: FloatArray, centre: FloatArray, radius: float) -> float:
    """Shortest path from start to target outside a disk: the straight line, or two tangents and the arc."""
    d = target - start
    along = np.clip(np.dot(centre - start, d) / np.dot(d, d), 0.0, 1.0)
    if np.linalg.norm(start + along * d - centre) >= radius:
        return float(np.linalg.norm(d))
    a, b = np.linalg.norm(start - centre), np.linalg.norm(target - centre)
    angle = np.arccos(np.dot(start - centre, target - centre) / (a * b))
    arc = angle - np.arccos(radius / a) - np.arccos(radius / b)
    return float(np.sqrt(a * a - radius * radius) + np.sqrt(b * b - radius * radius) + radius * arc)


def _disk(grid: Grid, centre: FloatArray, radius: float) -> np.ndarray:
    return np.linalg.norm(grid.points - centre, axis=1) <= radius


def test_island_in_still_water_is_tangents_and_arc():
    centre, radius = np.array([500.0, 500.0]), 150.0
    start = np.array([180.0, 470.0])
    targets = np.array([[820.0, 520.0], [800.0, 350.0], [700.0, 760.0], [850.0, 480.0], [620.0, 250.0]])
    exact = np.array([_around_disk(start, q, centre, radius) for q in targets]) / U
    errors = []
    for cells in (64, 128):
        grid = Grid((0.0, L, 0.0, L), cells, cells)
        land = _disk(grid, centre, radius)
        times = reach_times(grid, start[None], U, ZeroCurrent(), land=land)[0]
        assert np.all(np.isinf(times[land]))
        relative = (_at(grid, times, targets) - exact) / exact
        errors.append(np.abs(relative).max())
        print(f"\n  island in still water, {cells}², vs tangents and arc: max |ΔT|/T = {errors[-1]:.2e}")
    # land cells are closed squares, so the obstacle grows by up to ~h/2: the graph is slower, less so when finer
    assert errors[0] < 0.015 and errors[1] < errors[0]
    # the island is in the way: the straight line would be much faster for the first target
    assert exact[0] > 1.03 * np.linalg.norm(targets[0] - start)


def test_lake_inside_an_island_is_unreachable():
    grid = Grid((0.0, L, 0.0, L), 48, 48)
    distance = np.linalg.norm(grid.points - np.array([500.0, 500.0]), axis=1)
    land = (distance > 150.0) & (distance < 250.0)  # a ring of land around a lake
    lake = distance <= 150.0
    rng = np.random.default_rng(5)
    positions = np.array([[[100.0, 100.0], [900.0, 150.0], [850.0, 900.0], [120.0, 800.0]]])
    density = rng.uniform(0.5, 1.5, (1, grid.n_cells))
    stats = reach_partition(grid, positions, density, U, ZeroCurrent(), None, 0.0, land=land)
    assert np.all(stats.labels[0, lake | land] == -1)
    assert np.all(stats.labels[0, ~(lake | land)] >= 0)
    np.testing.assert_allclose(stats.unreachable_mass[0], density[0, lake | land].sum() * grid.cell_area)
    np.testing.assert_allclose(stats.masses.sum() + stats.unreachable_mass[0], density.sum() * grid.cell_area)
    # a vessel in the lake owns the lake and nothing else
    inside = np.concatenate([positions, [[[510.0, 480.0]]]], axis=1)
    stats = reach_partition(grid, inside, density, U, ZeroCurrent(), None, 0.0, land=land)
    assert np.all(stats.labels[0, lake] == 4) and np.all(stats.labels[0, land] == -1)
    assert not np.any(stats.labels[0, ~lake] == 4)


def test_a_current_faster_than_the_vessel_hides_the_upstream_side():
    """A current w = (1.5, 0) m/s at U = 1: only the downstream cone of half-angle asin(U/‖w‖) = 41.8° is
    reachable (and the graph reaches it only up to its last stencil direction inside, (5, 4) at 38.7° for R = 5).
    """
    grid = Grid((0.0, L, 0.0, L), 64, 64)
    current = ConstantCurrent((1.5, 0.0))
    start = np.array([300.0, 500.0])
    times = reach_times(grid, start[None], U, current)[0]
    offset = grid.points - start
    angle = np.abs(np.arctan2(offset[:, 1], offset[:, 0]))
    half = np.arcsin(U / 1.5)
    far = np.linalg.norm(offset, axis=1) > 4 * L / 64
    assert np.all(np.isinf(times[far & (angle > half + 0.05)]))
    inside = far & (angle < np.arctan2(4.0, 5.0) - 0.01)
    assert np.all(np.isfinite(times[inside]))
    exact = travel_time(offset, np.array(current.velocity_xy), U)
    assert np.all(np.isfinite(exact[inside]))
    assert np.max(np.abs(times[inside] - exact[inside]) / exact[inside]) < 0.03
    stats = reach_partition(grid, start[None, None], np.ones((1, grid.n_cells)), U, current, None, 0.0)
    assert np.all(stats.labels[0, np.isinf(times)] == -1)
    np.testing.assert_allclose(stats.unreachable_mass[0], np.isinf(times).sum() * grid.cell_area)


# ----------------------------------------------------------------------------------------- the partition itself


def test_still_water_labels_are_voronoi():
    """In still water the cells are the Voronoi cells wherever the nearest vessel is unique by more than the
    graph's error (0.45 % at R = 5 here).
    """
    grid = Grid((0.0, L, 0.0, L), 64, 64)
    rng = np.random.default_rng(11)
    positions = rng.uniform(50.0, 950.0, (3, 8, 2))
    stats = reach_partition(grid, positions, np.ones((3, grid.n_cells)), U, ZeroCurrent(), None, 0.0)
    distance = np.linalg.norm(grid.points[None, None] - positions[:, :, None], axis=-1)
    nearest = np.sort(distance, axis=1)
    clear = nearest[:, 1] > 1.02 * nearest[:, 0]
    assert clear.mean() > 0.8
    np.testing.assert_array_equal(stats.labels[clear], np.argmin(distance, axis=1)[clear])


def test_partition_is_the_least_of_the_per_vessel_passes():
    """One multi-source pass = the least of the per-vessel passes, cell statistics included, in a gyre with an
    island, for copies with their own clocks (serial and parallel alike).
    """
    grid = Grid((0.0, 2 * L, 0.0, L), 64, 32)
    land = _disk(grid, np.array([1000.0, 500.0]), 120.0)
    flow = _gyre_flow(0.25)
    rng = np.random.default_rng(2)
    positions = rng.uniform([50.0, 50.0], [1950.0, 950.0], (40, 2))
    positions = positions[np.linalg.norm(positions - np.array([1000.0, 500.0]), axis=1) > 160.0][:18].reshape(3, 6, 2)
    t = np.array([0.0, 150.0, 300.0])
    density = rng.uniform(0.5, 1.5, (3, grid.n_cells))
    config = ReachConfig(time_step=10.0)
    stats = reach_partition(grid, positions, density, U, flow, None, t, land=land, config=config)
    serial = reach_partition(grid, positions, density, U, flow, None, t, land=land, config=config, parallel=False)
    for name in ("labels", "masses", "centroids", "cell_costs", "unreachable_mass"):
        np.testing.assert_array_equal(getattr(stats, name), getattr(serial, name))
    for b in range(3):
        times = reach_times(grid, positions[b], U, flow, t[b], land=land, config=config)
        reference = cell_statistics((U * times) ** 2, density[b], grid.points, grid.cell_area, positions[b])
        np.testing.assert_array_equal(stats.labels[b], reference.labels)
        np.testing.assert_allclose(stats.cell_costs[b], reference.cell_costs, rtol=1e-12)
        np.testing.assert_allclose(stats.centroids[b], reference.centroids, rtol=1e-12)
        np.testing.assert_allclose(stats.unreachable_mass[b], reference.unreachable_mass, rtol=1e-12)
    # a steady current shared by the copies: the edges timed once in a table, the same arithmetic
    steady = ReachConfig(steady=True)
    together = reach_partition(grid, positions, density, U, flow, None, 0.0, land=land, config=steady)
    for b in range(3):
        alone = reach_partition(grid, positions[b : b + 1], density[b : b + 1], U, flow, None, 0.0, land=land,
                                config=steady)  # fmt: skip
        np.testing.assert_array_equal(together.labels[b], alone.labels[0])
        np.testing.assert_array_equal(together.cell_costs[b], alone.cell_costs[0])
    # one density estimate per vessel, (17): each cell weighed by its owner's estimate
    estimates = rng.uniform(0.5, 1.5, (3, 6, grid.n_cells))
    stats = reach_partition(grid, positions, estimates, U, flow, None, t, land=land, config=config)
    for b in range(3):
        times = reach_times(grid, positions[b], U, flow, t[b], land=land, config=config)
        reference = cell_statistics((U * times) ** 2, estimates[b], grid.points, grid.cell_area, positions[b])
        np.testing.assert_allclose(stats.masses[b], reference.masses, rtol=1e-12)
        np.testing.assert_allclose(stats.cell_costs[b], reference.cell_costs, rtol=1e-12)
        assert stats.unreachable_mass[b] == reference.unreachable_mass == 0.0


def test_flows_in_every_form_agree_and_the_horizon_grows_as_needed():
    """A current object, a callable and its GridFlow samples give the same times; a horizon far too short is
    doubled until it covers every arrival (the same answer as a long one).
    """
    grid = Grid((0.0, L, 0.0, L), 32, 32)
    tide = RotaryTidalCurrent(mean=(0.2, 0.0), amplitude=0.3, period=400.0)
    source = np.array([[400.0, 300.0]])
    config = ReachConfig(time_step=10.0, horizon=2000.0)
    from_current = reach_times(grid, source, U, tide, 50.0, current_state=np.zeros(0), config=config)
    from_callable = reach_times(grid, source, U, lambda q, t: tide.velocity(np.zeros(0), q, t), 50.0, config=config)
    np.testing.assert_array_equal(from_current, from_callable)
    samples = sample_flow(grid, tide, np.zeros(0), 50.0, 2000.0, 10.0)
    assert isinstance(samples, GridFlow) and samples.velocity.shape == (201, grid.n_cells, 2)
    # the same samples on the GridFlow's own time origin (50 s): equal up to the rounding of (t − 50)/Δt vs t/Δt − 5
    np.testing.assert_allclose(reach_times(grid, source, U, samples, 50.0), from_current, rtol=1e-12)
    short = reach_times(grid, source, U, tide, 50.0, config=ReachConfig(time_step=10.0, horizon=15.0))
    np.testing.assert_allclose(short, from_current, rtol=1e-12)
    # the tide matters (the answer is not the frozen current's) and a uniform tide is still a straight line's
    frozen = reach_times(grid, source, U, ConstantCurrent(tuple(tide.uniform_velocity(np.zeros(0), 50.0))), 50.0)
    assert np.max(np.abs(frozen - from_current)) > 5.0


def test_partition_statistics_runs_the_travel_time_partition_for_reach():
    """The public entry (what the evaluation's references call) gives the travel-time partition for kind
    "reach", never the Euclidean kernel: the same statistics as ``reach_partition``, and different from
    Voronoi in a vortex.
    """
    from flowcov_env.currents import LambOseenVortex

    grid = Grid((0.0, 60.0, 0.0, 60.0), 24, 24)
    current = LambOseenVortex(centre=(30.0, 30.0), circulation=40.0, core_radius=10.0)
    positions = np.random.default_rng(31).uniform(5.0, 55.0, (1, 6, 2))
    density = np.ones((1, grid.n_cells))
    state = np.zeros((1, 0))
    metric = MetricConfig(kind="reach", speed=1.0)
    public = partition_statistics(grid, positions, density, metric, current, state, 0.0)
    direct = reach_partition(grid, positions, density, 1.0, current, state, 0.0, config=metric.reach_config(None))
    np.testing.assert_array_equal(public.labels, direct.labels)
    np.testing.assert_allclose(public.cell_costs, direct.cell_costs, rtol=1e-12)
    voronoi = partition_statistics(grid, positions, density, MetricConfig("euclidean"), current, state, 0.0)
    assert np.mean(public.labels != voronoi.labels) > 0.01


@pytest.mark.parametrize(
    "current",
    [
        LambOseenVortex(centre=(500.0, 450.0), circulation=900.0, core_radius=200.0, background=(0.05, 0.0)),
        TidalStream(mean=0.05, amplitude=0.25, period=600.0, wavelength=1500.0),
    ],
    ids=["steady", "tidal"],
)
def test_kept_edge_tables_change_nothing(current, monkeypatch):
    """The travel-time partition keeps a current's samples and edge tables between calls (an env's steps):
    whatever the cache holds, and with or without tables, every call gives the same answer bit for bit.
    """
    grid = Grid((0.0, L, 0.0, L), 32, 32)
    land = np.hypot(*(grid.points - [620.0, 380.0]).T) < 90.0
    rng = np.random.default_rng(3)
    positions = rng.uniform(100.0, 900.0, (1, 4, 2))
    density = np.ones((1, grid.n_cells))
    config = ReachConfig(time_step=30.0)
    times = [0.0, 5.0, 12.0, 40.0, 41.0, 300.0, 7.0]

    def run(t: float) -> tuple[np.ndarray, np.ndarray]:
        stats = reach_partition(grid, positions, density, U, current, None, t, land=land, config=config)
        return stats.labels, stats.cell_costs

    kept = [run(t) for t in times]  # one cache, its tables built from the second call on
    entry = next(e for e in reach_module._FLOW_CACHE.values() if e.flow is current)
    assert entry.tables.shape[0] > 0  # the later calls did read tables
    monkeypatch.setattr(reach_module, "TABLE_BUDGET_ENTRIES", 0)  # no tables at all
    for t, (labels, costs) in zip(times, kept, strict=True):
        reach_module._FLOW_CACHE.clear()
        fresh_labels, fresh_costs = run(t)
        np.testing.assert_array_equal(fresh_labels, labels)
        np.testing.assert_array_equal(fresh_costs, costs)


def test_a_vessel_outside_the_region_still_reaches_it():
    """A vessel carried out of Q seeds from the nodes nearest to it (it was left with no seed at all, every point
    unreachable and H = 0): in still water its times are the straight lines to the points whose line enters Q
    through the seeds (x ≥ 300 m here; the graph cannot leave Q, so a line that grazes its edge is longer).
    """
    grid = Grid((0.0, L, 0.0, L), 32, 32)
    outside = np.array([[-60.0, 500.0]])
    times = reach_times(grid, outside, U, ZeroCurrent())[0]
    exact = np.hypot(*(grid.points - outside[0]).T) / U
    assert np.all(np.isfinite(times))
    seen = grid.points[:, 0] >= 300.0
    np.testing.assert_allclose(times[seen], exact[seen], rtol=0.01)
    assert np.all(times >= exact * (1.0 - 1e-9))  # never faster than the straight line
    stats = reach_partition(grid, np.array([[[-400.0, 620.0], [500.0, 500.0]]]), np.ones((1, grid.n_cells)), U,
                            ZeroCurrent(), None, 0.0)  # fmt: skip
    assert stats.unreachable_mass[0] == 0.0 and (stats.labels[0] == 0).any()
