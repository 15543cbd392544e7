"""Each vessel's own view of the partition: its warped cell from its observation, with the project's code.

Vessel i knows its own position and the other vessels' positions relative to it (its observation), and
the current it measures where it is. It computes the partition (5)/(10) of Q among those positions with
:func:`flowcov_env.partition.partition_statistics` (the env's own kernel, or its numpy reference
:func:`flowcov_env.partition.travel_cost` + :func:`flowcov_env.partition.cell_statistics`; never a copy),
**freezing the measured current**: in the vessel's view w is uniform and constant, equal to what it
measures now, so the travel time is the closed form of docs/model.md §4 and the fixed point is not needed
(``travel_time="frozen"``). The true partition (the env's) uses the current's actual time course.

The views of all vessels are stacked on a leading batch axis for speed; row ``i`` of every array depends
only on vessel i's observation (and, for the densities, on vessel i's own estimate).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env.currents import FrozenUniformCurrent
from flowcov_env.partition import CellStatistics, Grid, MetricConfig, partition_statistics, travel_cost

FloatArray = NDArray[np.float64]

__all__ = [
    "FrozenUniformCurrent",
    "LocalView",
    "view_positions",
    "local_partition",
    "with_density",
    "boundary_weights",
    "descent_targets",
]


FROZEN_CURRENT = FrozenUniformCurrent()


@dataclass(frozen=True)
class LocalView:
    """Every vessel's view of its own cell (leading axis: the vessel whose view it is).

    Attributes:
        positions: (n, n, 2) the view's generators, m: row i is vessel i first, then its neighbours as
            observed (nearest first).
        stats: the partition of each view (:class:`flowcov_env.partition.CellStatistics`, batch (n,));
            index 0 of each view is the vessel itself.
        own_mask: (n, C) grid points of vessel i's own cell in its view.
        mass: (n,) M̂_i = ∫_{W_i} φ̂_i dq (17) (after :func:`with_density`, under the newer φ̂_i).
        centroid: (n, 2) Ĉ_i (17), m.
    """

    positions: FloatArray
    stats: CellStatistics
    own_mask: NDArray[np.bool_]
    mass: FloatArray
    centroid: FloatArray


def view_positions(own: FloatArray, neighbours: FloatArray) -> FloatArray:
    """Generators of each vessel's view, (n, n, 2): own (n, 2) first, then own + relative neighbours (n, n−1, 2)."""
    return np.concatenate([own[:, None, :], own[:, None, :] + neighbours], axis=1)


def local_partition(
    positions: FloatArray,
    measured_current: FloatArray,
    metric: MetricConfig,
    grid: Grid,
    density: FloatArray,
) -> LocalView:
    """Each vessel's cell in its own view.

    Args:
        positions: (n, n, 2) from :func:`view_positions`, m.
        measured_current: (n, 2) w measured by each vessel, m/s (ignored by the Euclidean metric).
        metric: the scenario's metric (its kind and U); the fixed point is switched off (w frozen).
        grid: the quadrature grid.
        density: (n, C) each vessel's density on the grid (its estimate φ̂_i, or the truth broadcast).
    """
    frozen = MetricConfig(kind=metric.kind, speed=metric.speed, travel_time="frozen")
    velocity = np.ascontiguousarray(measured_current, dtype=np.float64).reshape(-1, 2)
    stats = partition_statistics(
        grid, positions, np.ascontiguousarray(density, dtype=np.float64), frozen, FROZEN_CURRENT, velocity, 0.0
    )
    return LocalView(
        positions=positions,
        stats=stats,
        own_mask=stats.labels == 0,
        mass=stats.masses[:, 0],
        centroid=stats.centroids[:, 0, :],
    )


def with_density(view: LocalView, density: FloatArray, grid: Grid) -> LocalView:
    """The same cells with another density (n, C) on them: vessel i's own mass M̂_i and centroid Ĉ_i (17)
    under its new φ̂_i, without partitioning again (the cells do not depend on φ̂). ``stats`` is kept as
    the partition computed it.
    """
    weight = np.where(view.own_mask, density, 0.0) * grid.cell_area
    mass = weight.sum(axis=-1)
    first_moment = np.einsum("nc,ck->nk", weight, grid.points)
    centroid = np.where(mass[:, None] > 0.0, first_moment / np.maximum(mass, 1e-300)[:, None], view.positions[:, 0])
    return dataclasses.replace(view, mass=mass, centroid=centroid)


def boundary_weights(labels: NDArray[np.int64], grid: Grid, n: int) -> FloatArray:
    """l_ik: length of the boundary between cell 0 and cell k in each view, / the longer side of Q.

    ``labels`` is (V, C) with V views; returns (V, n) (column 0 is zero). Boundaries are counted on the
    grid: each pair of 4-adjacent grid points with labels 0 and k adds one grid spacing.
    """
    views = labels.shape[0]
    image = labels.reshape(views, grid.cells_y, grid.cells_x)
    x_min, x_max, y_min, y_max = grid.region
    dx, dy = (x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y
    out = np.zeros((views, n))
    row = np.arange(views)[:, None, None]
    for a, b, length in ((image[:, :, :-1], image[:, :, 1:], dy), (image[:, :-1, :], image[:, 1:, :], dx)):
        for first, second in ((a, b), (b, a)):
            hit = (first == 0) & (second > 0)
            np.add.at(out, (np.broadcast_to(row, hit.shape)[hit], second[hit]), length)
    return out / max(x_max - x_min, y_max - y_min)


def descent_targets(
    view: LocalView,
    measured_current: FloatArray,
    metric: MetricConfig,
    grid: Grid,
    density: FloatArray,
    points: FloatArray | None = None,
) -> FloatArray:
    """The H-descent point p_i − ∇_{p_i}H_i / 2M̂_i of each vessel's own cell, in its own view, (n, 2) m.

    ∇_{p_i}H_i = ∫_{W_i} ∂f(p_i, q)/∂p_i φ̂_i dq (the boundary terms of ∇H cancel), by central differences
    of the own cell's cost with its labels held, step a quarter grid spacing. For the Euclidean cost
    ∇H_i = 2M̂_i(p_i − Ĉ_i) and this is Ĉ_i exactly; for the warped cost it is the point a Lloyd-type
    step of H itself moves to (the centroid is not, docs/model.md §8).
    """
    points = grid.points if points is None else points
    x_min, x_max, y_min, y_max = grid.region
    h = 0.25 * min((x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y)
    own = view.positions[:, 0, :]
    shifts = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    frozen = MetricConfig(kind=metric.kind, speed=metric.speed, travel_time="frozen")
    costs = travel_cost(
        own[:, None, :] + shifts[None],
        points,
        frozen,
        FROZEN_CURRENT,
        np.asarray(measured_current, dtype=np.float64),
        0.0,
    )  # (n, 4, C)
    weight = np.where(view.own_mask, density, 0.0) * grid.cell_area  # (n, C)
    cell_cost = np.einsum("nsc,nc->ns", np.where(view.own_mask[:, None, :], costs, 0.0), weight)
    gradient = np.stack([cell_cost[:, 0] - cell_cost[:, 1], cell_cost[:, 2] - cell_cost[:, 3]], axis=-1) / (2 * h)
    mass = np.maximum(view.mass, 1e-300)
    target = own - gradient / (2.0 * mass[:, None])
    return np.clip(np.where(np.isfinite(target), target, view.centroid), [x_min, y_min], [x_max, y_max])
