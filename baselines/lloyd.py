r"""Lloyd baselines: two Lloyd-type policies through the vessel dynamics, and the static optimum H_CVT.

* :class:`ClairvoyantLloydPolicy` knows the true density and the true partition (privileged: it reads the
  env's own partition, with the true metric) and steers every vessel to its true cell centroid.
* :class:`EstimatedLloydPolicy` steers to the centroid of the vessel's own estimated cell (the paper's
  estimate and local cell, :class:`baselines.adaptive_coverage.EstimatedCentroids`).

Both use the paper's controller's guidance and low-level control (:class:`CoverageController`, the same
code) with the vessel's *known* nominal parameters (Θ̂ fixed, no adaptation) and k₃ = 0 (pure Lloyd: the
target is the centroid, nothing else).

:func:`best_cvt` is the static reference: Lloyd's iteration p ← C(p) on the grid with many random restarts
(vectorised over a leading batch axis with the env's partition,
:func:`flowcov_env.partition.partition_statistics`), the best centroidal configuration found and its cost
H_CVT for the given density and metric, no dynamics. For the warped metric the centroid of a warped cell
is the paper's heuristic target, not a stationary point of H (docs/model.md §8); :func:`refine_cost`
descends H itself from a configuration (the generalised Lloyd step p_i ← p_i − ∇_{p_i}H / 2M_i, which is
Lloyd's step in the Euclidean case) so the two can be compared. :func:`refine_reach` does the same for the
travel-time metric (kind ``"reach"``), which has no pointwise cost to differentiate: Lloyd steps, then a
derivative-free descent on H(P) itself (differences of H over whole partitions).

With land (a current with ``land(points)``, :mod:`baselines.land`) every configuration these functions
visit is at sea: random starts and centroids on land are projected onto the water
(:func:`baselines.land.project_to_water`), so Lloyd's map is p ← Π(C(p)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.adaptive_coverage import (
    AdaptiveCoverageConfig,
    CoverageController,
    EstimatedCentroids,
    TrueCentroids,
    known_parameter_config,
    preset_for,
)
from baselines.land import Shore, project_to_water
from flowcov_env.currents import CurrentField
from flowcov_env.partition import (
    Grid,
    MetricConfig,
    cell_statistics,
    partition_statistics,
    travel_cost,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "ClairvoyantLloydPolicy",
    "EstimatedLloydPolicy",
    "CVTResult",
    "best_cvt",
    "refine_cost",
    "refine_reach",
    "lloyd_step",
]


def _lloyd_config(env: Any, config: AdaptiveCoverageConfig | None) -> AdaptiveCoverageConfig:
    config = preset_for(env.config) if config is None else config
    return known_parameter_config(config.replace(guidance={"k3": 0.0}), env)


class ClairvoyantLloydPolicy(CoverageController):
    """Every vessel to its true cell centroid (true φ, true metric), known vessel parameters."""

    def __init__(self, env: Any, config: AdaptiveCoverageConfig | None = None) -> None:
        super().__init__(
            env,
            _lloyd_config(env, config),
            TrueCentroids(),
            name="lloyd_clairvoyant",
            information="true density and true partition centroids (privileged, from the env); own "
            "state, measured current (obs); vessel parameters known",
        )


class EstimatedLloydPolicy(CoverageController):
    """Every vessel to the centroid of its own estimated cell (online estimate), known vessel parameters."""

    def __init__(self, env: Any, config: AdaptiveCoverageConfig | None = None) -> None:
        config = _lloyd_config(env, config)
        information = (
            "own state, measured current and density, others' relative positions (obs); kernel basis K, "
            "Q, U, Δ; vessel parameters known"
        )
        if config.estimator.zeta > 0:
            information += "; neighbours' estimates â_j shared (consensus ζ)"
        super().__init__(
            env, config, EstimatedCentroids(config.estimator), name="lloyd_estimate", information=information
        )


@dataclass(frozen=True)
class CVTResult:
    """The best configuration of :func:`best_cvt`.

    Attributes:
        positions: (n, 2) the best configuration found, m.
        cost: its H (= H_CVT), m² · mass.
        restart_costs: (R,) H of every restart's CVT (its fixed point, or last iterate).
        iterations: Lloyd iterations run.
        converged: fraction of restarts whose largest step fell below the tolerance.
    """

    positions: FloatArray
    cost: float
    restart_costs: FloatArray
    iterations: int
    converged: float


def _costs(
    positions: FloatArray,
    points: FloatArray,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float,
) -> FloatArray:
    return travel_cost(positions, points, metric, current, current_state, t)


def lloyd_step(
    positions: FloatArray,
    density: FloatArray,
    grid: Grid,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float,
    speed_bound: float = math.inf,
) -> tuple[FloatArray, FloatArray]:
    """One Lloyd step on (n, 2) or a batch (B, n, 2): the centroids of the cells, and H before the step.

    The partition is the env's (:func:`flowcov_env.partition.partition_statistics`: its kernel, or the numpy
    reference without numba; for kind ``"reach"`` the travel-time partition with the current's land, as the env
    runs it); ``speed_bound`` bounds ‖w‖ (m/s) over the trips, as the env's does.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim == 2:
        centroids, cost = lloyd_step(positions[None], density, grid, metric, current, current_state, t, speed_bound)
        return centroids[0], cost[0]
    batch = positions.shape[0]
    copies = np.ascontiguousarray(np.broadcast_to(density, (batch, density.shape[-1])), dtype=np.float64)
    state = np.ascontiguousarray(np.broadcast_to(current_state, (batch, np.shape(current_state)[-1])))
    stats = partition_statistics(grid, positions, copies, metric, current, state, t, speed_bound=speed_bound)
    return stats.centroids, stats.total_cost


def best_cvt(
    density: FloatArray,
    grid: Grid,
    n_vessels: int,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float = 0.0,
    restarts: int = 64,
    iterations: int = 150,
    tolerance: float = 0.01,
    seed: int = 0,
    initial: FloatArray | None = None,
    batch_size: int = 32,
    speed_bound: float = math.inf,
) -> CVTResult:
    """Lloyd's iteration with ``restarts`` random starts; the best centroidal configuration and H_CVT.

    Args:
        density: (C,) the true φ on ``grid``.
        grid: the quadrature grid (the env's).
        n_vessels: n.
        metric, current, current_state, t: the travel cost (as the env's at time ``t``).
        restarts: random starts, uniform in Q (seeded by ``seed``).
        iterations: Lloyd steps per start at most.
        tolerance: stop a batch when no generator moves more than this fraction of a grid spacing.
        initial: (k, n, 2) configurations to start from as well (warm starts), m.
        batch_size: starts iterated together.
        speed_bound: an upper bound of ‖w‖ over the trips, m/s (the env's; inf is safe, and slower).

    A restart's result is its fixed point (the first iterate whose largest step is below the tolerance:
    a CVT on the grid), or its last iterate if it has not converged within ``iterations``; the result is
    the best of these. (For the warped metric Lloyd's map need not decrease H, and a non-centroidal warm
    start can have a lower H than the CVT it leads to; it does not count.) With land (``current.land``) the
    starts and every centroid are projected onto the water (:func:`baselines.land.project_to_water`): the
    iteration is p ← Π(C(p)) and its fixed points are at sea.
    """
    rng = np.random.default_rng(seed)
    x_min, x_max, y_min, y_max = grid.region
    shore = Shore.of(current, grid)  # None without land
    starts = rng.uniform([x_min, y_min], [x_max, y_max], size=(restarts, n_vessels, 2))
    if initial is not None:
        starts = np.concatenate([np.asarray(initial, dtype=np.float64).reshape(-1, n_vessels, 2), starts])
    starts = project_to_water(starts, shore)
    spacing = min((x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y)
    best_costs = np.full(starts.shape[0], np.inf)
    best_positions = starts.copy()
    converged = np.zeros(starts.shape[0], dtype=bool)
    used = 0
    for begin in range(0, starts.shape[0], batch_size):
        positions = starts[begin : begin + batch_size].copy()
        rows = slice(begin, begin + positions.shape[0])
        for iteration in range(iterations + 1):
            centroids, cost = lloyd_step(positions, density, grid, metric, current, current_state, t, speed_bound)
            centroids = project_to_water(centroids, shore)  # a cell wrapping round an island: C on land
            step = np.max(np.linalg.norm(centroids - positions, axis=-1), axis=-1)
            moving = ~converged[rows]  # a restart keeps its fixed point once it has converged
            best_costs[rows] = np.where(moving, cost, best_costs[rows])
            best_positions[rows] = np.where(moving[:, None, None], positions, best_positions[rows])
            converged[rows] |= step < tolerance * spacing
            used = max(used, iteration)
            if np.all(converged[rows]) or iteration == iterations:
                break
            positions = np.where(converged[rows][:, None, None], positions, centroids)
    index = int(np.argmin(best_costs))
    return CVTResult(
        positions=best_positions[index],
        cost=float(best_costs[index]),
        restart_costs=best_costs,
        iterations=used,
        converged=float(converged.mean()),
    )


def refine_cost(
    positions: FloatArray,
    density: FloatArray,
    grid: Grid,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float = 0.0,
    iterations: int = 60,
) -> tuple[FloatArray, float]:
    """Descend H itself from ``positions`` (n, 2): p_i ← p_i − ∇_{p_i}H / 2M_i, keeping the best iterate.

    ∇_{p_i}H = ∫_{W_i} ∂f(p_i, q)/∂p_i φ dq (the boundary terms cancel), by central differences of the
    cell's cost with the labels held, step a quarter grid spacing. In the Euclidean case the step is
    exactly Lloyd's. Returns the best positions and their H.
    """
    points = grid.points
    x_min, x_max, y_min, y_max = grid.region
    h = 0.25 * min((x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y)
    n = positions.shape[0]
    shifts = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    current_positions = np.asarray(positions, dtype=np.float64).copy()
    best, best_cost = current_positions.copy(), np.inf
    for _ in range(iterations):
        stats = cell_statistics(
            _costs(current_positions, points, metric, current, current_state, t),
            density,
            points,
            grid.cell_area,
            current_positions,
        )
        cost = float(stats.total_cost)
        if cost < best_cost - 1e-12 * abs(cost):
            best, best_cost = current_positions.copy(), cost
        elif cost > best_cost:
            break
        shifted = (current_positions[:, None, :] + shifts[None]).reshape(-1, 2)
        f = _costs(shifted, points, metric, current, current_state, t).reshape(n, 4, -1)
        own = stats.labels[None, :] == np.arange(n)[:, None]  # (n, C)
        weight = np.where(own, density[None, :], 0.0) * grid.cell_area
        cell_cost = np.einsum("nsc,nc->ns", np.where(own[:, None, :], f, 0.0), weight)
        gradient = np.stack([cell_cost[:, 0] - cell_cost[:, 1], cell_cost[:, 2] - cell_cost[:, 3]], axis=-1) / (2 * h)
        mass = np.maximum(stats.masses, 1e-300)
        current_positions = current_positions - gradient / (2.0 * mass[:, None])
        current_positions = np.clip(current_positions, [x_min, y_min], [x_max, y_max])
    return best, best_cost


#: Fractions λ of the generalised Lloyd step p_i − λ·g_i / 2M_i that :func:`refine_reach` tries each round.
LINE_FRACTIONS = (4.0, 2.0, 1.0, 0.5)


def _reach_evaluate(
    candidates: FloatArray,
    density: FloatArray,
    grid: Grid,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """H(P), the unreachable mass, the masses M_i and the centroids C_i of B configurations (B, n, 2) on the
    travel-time partition as the env runs it (:func:`flowcov_env.partition.partition_statistics`, kind ``"reach"``).
    """
    batch = candidates.shape[0]
    copies = np.ascontiguousarray(np.broadcast_to(density, (batch, density.shape[-1])), dtype=np.float64)
    state = np.ascontiguousarray(np.broadcast_to(current_state, (batch, np.shape(current_state)[-1])))
    stats = partition_statistics(grid, candidates, copies, metric, current, state, t)
    return np.asarray(stats.total_cost), np.asarray(stats.unreachable_mass), stats.masses, stats.centroids


def refine_reach(
    positions: FloatArray,
    density: FloatArray,
    grid: Grid,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float = 0.0,
    lloyd_iterations: int = 6,
    max_evaluations: int = 1000,
    initial_step: float = 1.0,
    final_step: float = 1.0 / 32.0,
) -> tuple[FloatArray, float]:
    r"""Descend H(P) = Σ_i ∫_{W_i} (U·T(p_i, q))² φ(q) dq (4) on the travel-time partition from ``positions`` (n, 2).

    No pointwise travel cost exists for kind ``"reach"`` (T is a graph search), so H itself is descended,
    whole partitions at a time, accepting a configuration only when it lowers H without leaving more mass
    unreached (H covers the reachable points only: losing points must not count as a gain):

    1. **Lloyd**: p ← Π(p + λ(C(p) − p)), λ ∈ {1, ½}, the better of the two, for at most ``lloyd_iterations``
       steps while it improves (Π the projection onto the water, :func:`baselines.land.project_to_water`;
       the identity without land).
    2. **Pattern search with a difference gradient**, at a step s from ``initial_step`` down to
       ``final_step`` grid cells, halved whenever a round improves nothing. A round evaluates the 4n moves
       p_i ± s·e_x, p_i ± s·e_y of one vessel at a time, which give the central differences
       g_i = (H(p_i + s e) − H(p_i − s e)) / 2s ≈ ∇_{p_i}H, and then together the generalised Lloyd steps
       p_i − λ·g_i / 2M_i, λ ∈ ``LINE_FRACTIONS`` = {4, 2, 1, ½} (Lloyd's step exactly for a Euclidean cost, where
       ∇_{p_i}H = 2M_i(p_i − C_i)), and every vessel's best improving move at once. The best of all of them is
       taken if it is better than the present configuration.

    Every candidate is projected onto the water and into Q, so the positions stay at sea. Deterministic, and
    bounded: at most ``max_evaluations`` partitions (a round costs 4n + 5) besides the first (the default 1000:
    a few seconds at the evaluation's 64² grid with n = 8). Returns the best
    positions and their H (never above H of ``positions`` projected onto the water).
    """
    x_min, x_max, y_min, y_max = grid.region
    low, high = np.array([x_min, y_min]), np.array([x_max, y_max])
    h = min((x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y)
    shore = Shore.of(current, grid)  # None without land
    n = positions.shape[0]

    def admissible(candidates: FloatArray) -> FloatArray:
        """Candidates (B, n, 2) inside Q and at sea."""
        return project_to_water(np.clip(candidates, low, high), shore)

    def evaluate(candidates: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        return _reach_evaluate(candidates, density, grid, metric, current, current_state, t)

    best = admissible(np.asarray(positions, dtype=np.float64)[None])
    costs, lost, masses, centroids = evaluate(best)
    best, best_cost, best_lost = best[0], float(costs[0]), float(lost[0])
    best_masses, best_centroids = masses[0], centroids[0]
    slack = 1e-9 * max(float(np.sum(density)) * grid.cell_area, 1e-300)  # unreached mass: rounding only
    used = 0  # partitions evaluated after the first

    def consider(candidates: FloatArray, evaluated: tuple[FloatArray, ...]) -> bool:
        """Keep the best of evaluated candidates (B, n, 2) if it lowers H without losing reach. Improved?"""
        nonlocal best, best_cost, best_lost, best_masses, best_centroids
        costs, lost, masses, centroids = evaluated
        costs = np.where(lost <= best_lost + slack, costs, np.inf)
        k = int(np.argmin(costs))
        if not costs[k] < best_cost * (1.0 - 1e-12):
            return False
        best, best_cost, best_lost = candidates[k].copy(), float(costs[k]), float(lost[k])
        best_masses, best_centroids = masses[k], centroids[k]
        return True

    def take(candidates: FloatArray) -> bool:
        """Evaluate candidates (B, n, 2) and :func:`consider` them."""
        nonlocal used
        used += candidates.shape[0]
        return consider(candidates, evaluate(candidates))

    # 1. Lloyd steps towards the (projected) centroids
    for _ in range(lloyd_iterations):
        if used + 2 > max_evaluations:
            break
        steps = np.array([1.0, 0.5])[:, None, None] * (best_centroids - best)[None]
        if not take(admissible(best[None] + steps)):
            break

    # 2. pattern search with the difference gradient, shrinking steps
    moves = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    step = initial_step * h
    per_round = 4 * n + len(LINE_FRACTIONS) + 1
    while step >= final_step * h * (1.0 - 1e-9) and used + per_round <= max_evaluations:
        singles = np.broadcast_to(best, (n, 4, n, 2)).copy()  # (vessel moved, move, n, 2)
        singles[np.arange(n), :, np.arange(n), :] += step * moves[None]
        singles = admissible(singles.reshape(4 * n, n, 2))
        evaluated = evaluate(singles)
        used += 4 * n
        costs = np.where(evaluated[1] <= best_lost + slack, evaluated[0], np.inf).reshape(n, 4)
        finite = np.where(np.isfinite(costs), costs, best_cost)  # a move that loses reach: no slope that side
        # g_i by central differences; the generalised Lloyd step p_i − λ g_i / 2M_i
        gradient = np.stack([finite[:, 0] - finite[:, 1], finite[:, 2] - finite[:, 3]], axis=-1) / (2.0 * step)
        mass = best_masses[:, None]
        lloyd = np.where(mass > 0.0, gradient / (2.0 * np.maximum(mass, 1e-300)), 0.0)  # an empty cell stays
        joint = [best - fraction * lloyd for fraction in LINE_FRACTIONS]
        chosen = np.argmin(costs, axis=-1)  # every vessel's best move at once, where it improves alone
        better = costs[np.arange(n), chosen] < best_cost
        joint.append(best + np.where(better[:, None], step * moves[chosen], 0.0))
        improved = consider(singles, evaluated)  # the best lone move (already evaluated)
        improved = take(admissible(np.stack(joint))) or improved
        if not improved:
            step *= 0.5
    return best, best_cost
