"""Partition of Q among the vessels and the coverage cost H(P) on a regular grid, docs/model.md §4.

Integrals are midpoint sums over a ``cells_x × cells_y`` grid. Given the travel costs f(p_i, q) of every
vessel to every grid point (:func:`flowcov_env.partition.metric.travel_cost`), each point goes to the vessel of
least cost ((5) or the warped (10)); a point no vessel can reach gets label −1 and is left out of every
cell. Masses and centroids are (6) with the true φ, or (17) with per-vessel estimates φ̂_i, and
H(P) = Σ_i ∫_{W_i} f(p_i, q) φ(q) dq is (4). All functions take any leading batch axes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["Grid", "CellStatistics", "assign_cells", "cell_statistics"]


@dataclass(frozen=True)
class Grid:
    """A regular grid of cell midpoints over the rectangle Q.

    Attributes:
        region: (x_min, x_max, y_min, y_max), m.
        cells_x: cells along x (≥ 2).
        cells_y: cells along y (≥ 2).
    """

    region: tuple[float, float, float, float]
    cells_x: int
    cells_y: int

    def __post_init__(self) -> None:
        x_min, x_max, y_min, y_max = self.region
        if not (x_max > x_min and y_max > y_min and np.all(np.isfinite(self.region))):
            raise ValueError(f"Grid.region must be (x_min, x_max, y_min, y_max) with max > min, got {self.region}")
        if self.cells_x < 2 or self.cells_y < 2:
            raise ValueError(f"Grid needs at least 2 × 2 cells, got {self.cells_x} × {self.cells_y}")

    @property
    def n_cells(self) -> int:
        return self.cells_x * self.cells_y

    @property
    def cell_area(self) -> float:
        """Area of one grid cell, m²."""
        x_min, x_max, y_min, y_max = self.region
        return (x_max - x_min) * (y_max - y_min) / self.n_cells

    @property
    def points(self) -> FloatArray:
        """Cell midpoints (cells_y · cells_x, 2) m, x fastest (row-major image order from y_min up)."""
        x_min, x_max, y_min, y_max = self.region
        xs = x_min + (np.arange(self.cells_x) + 0.5) * (x_max - x_min) / self.cells_x
        ys = y_min + (np.arange(self.cells_y) + 0.5) * (y_max - y_min) / self.cells_y
        return np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1).reshape(-1, 2)


@dataclass(frozen=True)
class CellStatistics:
    """Per-vessel results of one partition (leading axes are the batch).

    Attributes:
        labels: (*batch, C) owner of each grid point, −1 where unreachable.
        masses: (*batch, n) M_i = ∫_{W_i} φ dq.
        centroids: (*batch, n, 2) C_i = ∫_{W_i} q φ dq / M_i in m; a vessel with an empty cell gets its own position.
        cell_costs: (*batch, n) H_i = ∫_{W_i} f(p_i, q) φ dq.
        unreachable_mass: (*batch,) ∫ φ over points no vessel can reach.
        unreached_cost: (*batch,) what those points add to H: their mass at the saturated cost of the travel-time
            metric (docs/model.md §4, "Unreached points"); 0 for the other metrics, where a validated scenario
            reaches every point. None: zeros.
    """

    labels: IntArray
    masses: FloatArray
    centroids: FloatArray
    cell_costs: FloatArray
    unreachable_mass: FloatArray
    unreached_cost: FloatArray = None  # type: ignore[assignment]  # filled in __post_init__

    def __post_init__(self) -> None:
        if self.unreached_cost is None:
            object.__setattr__(self, "unreached_cost", np.zeros(np.shape(self.unreachable_mass)))

    @property
    def total_cost(self) -> FloatArray:
        """H(P) = Σ_i H_i + the unreached points' cost, (*batch,)."""
        return self.cell_costs.sum(axis=-1) + self.unreached_cost

    @staticmethod
    def field_names() -> tuple[str, ...]:
        """The array fields, in order (for stacking, indexing and merging copies)."""
        return tuple(f.name for f in fields(CellStatistics))

    def take(self, index: int | slice | NDArray[np.int64]) -> CellStatistics:
        """The copies ``index`` of batched statistics (views where numpy gives them)."""
        return CellStatistics(**{name: getattr(self, name)[index] for name in self.field_names()})


def assign_cells(costs: FloatArray) -> tuple[IntArray, FloatArray]:
    """Labels of least cost (*batch, C) and that cost, from costs (*batch, n, C); −1 where all are inf."""
    labels = np.argmin(costs, axis=-2)
    own_cost = np.take_along_axis(costs, labels[..., None, :], axis=-2)[..., 0, :]
    return np.where(np.isfinite(own_cost), labels, -1), own_cost


def cell_statistics(
    costs: FloatArray,
    density: FloatArray,
    points: FloatArray,
    cell_area: float,
    positions: FloatArray,
) -> CellStatistics:
    """Partition, masses, centroids and H from travel costs.

    Raises:
        FloatingPointError: a cost is NaN (+inf is an unreachable point, kept out of every cell).

    Args:
        costs: (*batch, n, C) f(p_i, q) at the grid points.
        density: (*batch, C) the true φ, or (*batch, n, C) one estimate φ̂_i per vessel, (17).
        points: (C, 2) grid points, m.
        cell_area: m² per grid point.
        positions: (*batch, n, 2) vessel positions, m (the centroid of an empty cell).
    """
    if np.isnan(costs).any():
        vessel = int(np.flatnonzero(np.isnan(costs).reshape(-1, *costs.shape[-2:]).any(axis=(0, 2)))[0])
        raise FloatingPointError(f"travel costs of vessel {vessel} are NaN; a cost is a number or +inf (unreachable)")
    n_vessels = costs.shape[-2]
    labels, own_cost = assign_cells(costs)
    batch_shape = labels.shape[:-1]
    reachable = labels >= 0
    safe_labels = np.where(reachable, labels, 0)
    per_vessel_density = density.ndim == costs.ndim
    if per_vessel_density:
        weight = np.take_along_axis(density, safe_labels[..., None, :], axis=-2)[..., 0, :]
    else:
        weight = np.broadcast_to(density, labels.shape)
    weight = np.where(reachable, weight, 0.0) * cell_area
    n_batch = int(np.prod(batch_shape, dtype=np.int64))
    flat_index = (safe_labels.reshape(n_batch, -1) + n_vessels * np.arange(n_batch)[:, None]).ravel()
    flat_weight = weight.reshape(-1)

    def per_vessel(values: FloatArray) -> FloatArray:
        return np.bincount(flat_index, weights=values, minlength=n_batch * n_vessels).reshape(
            batch_shape + (n_vessels,)
        )

    masses = per_vessel(flat_weight)
    first_x = per_vessel((weight * points[:, 0]).reshape(-1))
    first_y = per_vessel((weight * points[:, 1]).reshape(-1))
    cell_costs = per_vessel((weight * np.where(reachable, own_cost, 0.0)).reshape(-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        centroids = np.stack([first_x, first_y], axis=-1) / masses[..., None]
    centroids = np.where(masses[..., None] > 0.0, centroids, positions)
    if per_vessel_density:
        unreachable_mass = np.zeros(batch_shape)
    else:
        unreachable_mass = np.where(reachable, 0.0, np.broadcast_to(density, labels.shape)).sum(axis=-1) * cell_area
    return CellStatistics(
        labels=labels,
        masses=masses,
        centroids=centroids,
        cell_costs=cell_costs,
        unreachable_mass=unreachable_mass,
    )
