r"""Targets kept at sea: a target on land is moved to the nearest coast point, pushed a margin into the water.

A current that knows land (:class:`~flowcov_env.currents.Island`, a gridded current with a mask) has
``land(points) -> bool``; the env keeps no density there and stops vessels at the coast. A baseline's target
can still fall on land: the centroid of a cell that wraps around an island is a mean of sea points that lies
inside the island, and a vessel's estimated cell (:mod:`baselines.local_cells`) does not know the land at all.
:func:`project_to_water` is the one place where such targets are moved (every baseline that sets targets
calls it: :class:`baselines.adaptive_coverage.CoverageController`, and the Lloyd references
:func:`baselines.lloyd.best_cvt` and :func:`baselines.lloyd.refine_reach`).

A point is *ashore* (:meth:`Shore.ashore`) when it is on the current's land or in a land cell of the grid (the
closed square round a grid point on land: the travel-time graph's coast, which a vessel there leaves only by
the segments that cross no other land square, so a target is kept off it). The projection of a point x ashore is

.. math::

    Π(x) = x + (s^* + m')\,d^*, \qquad (s^*, d^*) = \arg\min_{d \in D,\ x + s_d d \in Q} s_d,
    \quad s_d = \min\{s > 0 : x + s\,d \text{ off the land}\},

the exit point b = x + s*·d* of the shortest of ``RAYS`` rays D (equally spaced directions) out of the land,
pushed on by m' = m (the margin) along the same ray. The shortest exit is the nearest coast point up to the rays'
angular spacing, and at it the ray is the coast's normal, so b + m·d* lies m off the coast: for a disk of
radius R at c, Π(x) = c + (R + m)(x − c)/‖x − c‖ to within (R + m)·π/RAYS. The coast is the current's own
(``land``, continuous); where b + m·d* is still in a land cell (a cell's square overhangs the coast by up to
h/√2) m' grows by quarter cells, up to m + h, until it is not. A point afloat in a land cell is
handled the same way from the other side: b is the nearest coast point (the shortest ray *into* the land) and
the push goes from b back out through the point. The coast is found by marching each ray in quarter-cell steps
(at most ``MARCH_STEPS`` across the box) and bisecting the last step (to ``BISECTIONS`` halvings). Rays that
leave the target box before reaching the sea, and pushes that end ashore or outside the box, do not count; a
point none of whose rays counts goes to the nearest sea grid point inside the box.

**The margin** is half a grid cell by default (:func:`default_margin`), the distance the travel-time partition
keeps off a coastline anyway (:mod:`flowcov_env.partition.reach`: its land cells are closed squares around the
nodes, so an obstacle grows by up to about h/2). That is what the static references use. A vessel steering to
a target does not sit on it, so :class:`~baselines.adaptive_coverage.CoverageController` passes the departure
radius of its guidance plus half a cell (a station-keeping vessel strays up to the departure radius from its
target before it cruises back), so that a vessel holding a projected target stays off the coast. Nothing here
keeps a vessel off the coast on its way to a target: one that touches it is stopped by the env, and can stay
pinned there while the current sets onshore. Points not ashore are returned unchanged (bit for bit), however
near the coast.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
LandTest = Callable[[FloatArray], NDArray[np.bool_]]

__all__ = ["RAYS", "MARCH_STEPS", "BISECTIONS", "TOUCH", "Shore", "land_test", "default_margin", "project_to_water"]

#: Directions cast from a point on land to find the coast (angular spacing 2π/RAYS).
RAYS = 128

#: Most marching steps along a ray across the target box's diagonal (the step is a quarter cell, or longer).
MARCH_STEPS = 1024

#: Halvings of the last marching step when locating the coast along a ray (to h/4 / 2^BISECTIONS).
BISECTIONS = 30

#: Widening of a land cell's square (cells) in :meth:`Shore.ashore`: a point on its edge is in it, whatever the
#: rounding (the travel-time partition blocks a segment that touches a land square, with the same care).
TOUCH = 1e-9


def land_test(current: Any) -> LandTest | None:
    """The current's ``land(points)`` when it knows land (``current.has_land``, as the env takes land from it,
    :class:`~flowcov_env.core.StepModel`), else None.
    """
    return current.land if current.has_land else None


def default_margin(grid: Any) -> float:
    """Half a grid cell, m: m = ½·min(Δx, Δy) (module docstring, "The margin")."""
    x_min, x_max, y_min, y_max = grid.region
    return 0.5 * min((x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y)


@dataclass(frozen=True)
class Shore:
    """Where the land is, for the projection: the current's land and the grid's land cells.

    A point is ashore when ``land(x)`` holds or it lies in the closed square of a land cell of the grid (the
    partition's land, :mod:`flowcov_env.partition.reach`: the graph's coast, which a vessel there leaves only by
    the segments that cross no other land square).

    Attributes:
        land: the current's ``land(points (..., 2)) -> (...,) bool``.
        cells: (cells_y, cells_x) the grid's land mask (the env's, ``current.land_mask(grid)``).
        grid: the quadrature grid (:class:`~flowcov_env.partition.Grid`).
    """

    land: LandTest
    cells: NDArray[np.bool_]
    grid: Any

    @staticmethod
    def of(current: Any, grid: Any) -> Shore | None:
        """The shore of a current that knows land on ``grid`` (None without land, or none on the grid)."""
        land = land_test(current)
        if land is None:
            return None
        cells = np.asarray(current.land_mask(grid), dtype=np.bool_).reshape(grid.cells_y, grid.cells_x)
        return Shore(land, cells, grid) if cells.any() else None

    def ashore(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether points (..., 2) m are on the land or in a land cell's closed square, (...,) bool."""
        points = np.asarray(points, dtype=np.float64)
        out = np.array(self.land(points), dtype=np.bool_)
        grid = self.grid
        x_min, x_max, y_min, y_max = grid.region
        u = (points[..., 0] - x_min) / ((x_max - x_min) / grid.cells_x)  # in cells
        v = (points[..., 1] - y_min) / ((y_max - y_min) / grid.cells_y)
        for du, dv in ((-1, -1), (-1, 1), (1, -1), (1, 1)):  # a point on a cell's edge is in both squares
            i, j = np.floor(u + du * TOUCH).astype(np.int64), np.floor(v + dv * TOUCH).astype(np.int64)
            inside = (i >= 0) & (i < grid.cells_x) & (j >= 0) & (j < grid.cells_y)
            out |= inside & self.cells[np.clip(j, 0, grid.cells_y - 1), np.clip(i, 0, grid.cells_x - 1)]
        return out


def project_to_water(
    points: FloatArray,
    shore: Shore | None,
    margin: float | None = None,
    box: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Π(x) for every point ashore (module docstring), the other points unchanged (bit for bit); ``points``' shape.

    Args:
        points: (..., 2) m, inside ``box``.
        shore: the land (:meth:`Shore.of`); None: no land, ``points`` is returned as it is.
        margin: m, how far past the coast a projected point goes, m (≥ 0; default :func:`default_margin`).
        box: (low, high) corners the projected points must stay in (default Q, the grid's region).
    """
    points = np.asarray(points, dtype=np.float64)
    if shore is None:
        return points
    ashore = shore.ashore(points)
    if not ashore.any():
        return points
    x_min, x_max, y_min, y_max = shore.grid.region
    low, high = (np.array([x_min, y_min]), np.array([x_max, y_max])) if box is None else box
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    margin = default_margin(shore.grid) if margin is None else float(margin)
    out = points.copy()
    flat = out.reshape(-1, 2)
    rows = np.flatnonzero(ashore.reshape(-1))
    flat[rows] = _project(flat[rows], shore, margin, low, high)
    return out


def _inside(points: FloatArray, low: FloatArray, high: FloatArray) -> NDArray[np.bool_]:
    """Whether points (..., 2) are in the box [low, high] (closed)."""
    return np.all((points >= low) & (points <= high), axis=-1)


def _project(origins: FloatArray, shore: Shore, margin: float, low: FloatArray, high: FloatArray) -> FloatArray:
    """Π of k points ashore, (k, 2): the nearest valid coast point pushed out by the margin, else a sea node."""
    grid = shore.grid
    reach = float(np.hypot(*(high - low)))
    # a quarter cell (at most MARCH_STEPS steps across the box): thinner water channels may be stepped over
    step = max(0.5 * default_margin(grid), reach / MARCH_STEPS)
    angles = 2.0 * math.pi * np.arange(RAYS) / RAYS
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (D, 2)
    distances = step * np.arange(1, int(math.ceil(reach / step)) + 1)  # (M,)
    on_land = np.asarray(shore.land(origins), dtype=np.bool_)[:, None]  # (k, 1); else afloat in a land cell
    # march every ray to the coast: out to sea from the land, in to the land from a land cell's overhang
    samples = origins[:, None, None, :] + distances[None, None, :, None] * directions[None, :, None, :]  # (k,D,M,2)
    wet = ~np.asarray(shore.land(samples), dtype=np.bool_)
    crossed = np.where(on_land[..., None], wet & _inside(samples, low, high), ~wet)
    found = crossed.any(axis=-1)  # (k, D)
    first = np.argmax(crossed, axis=-1)  # (k, D) the first sample past the coast
    # bisect the last step on the current's own coast: near the origin's side, far past the coast
    near = np.where(first > 0, distances[np.maximum(first - 1, 0)], 0.0)
    far = distances[first]
    for _ in range(BISECTIONS):
        mid = 0.5 * (near + far)
        dry = np.asarray(shore.land(origins[:, None, :] + mid[..., None] * directions[None]), dtype=np.bool_)
        past = np.where(on_land, ~dry, dry)
        far, near = np.where(past, mid, far), np.where(past, near, mid)
    coast = origins[:, None, :] + np.where(on_land, far, near)[..., None] * directions[None]  # (k, D, 2) at sea
    normal = np.where(on_land[..., None], directions[None], -directions[None])  # from the land out to sea
    # push by the margin, and on (up to a cell, by quarter cells) until out of the land cells too
    cell = 2.0 * default_margin(grid)
    pushes = margin + 0.25 * cell * np.arange(5)  # (J,)
    pushed = coast[:, :, None, :] + pushes[None, None, :, None] * normal[:, :, None, :]  # (k, D, J, 2)
    clear = _inside(pushed, low, high) & ~shore.ashore(pushed)
    valid = found & clear.any(axis=-1)
    pushed = np.take_along_axis(pushed, np.argmax(clear, axis=-1)[..., None, None], axis=2)[:, :, 0, :]
    gaps = np.where(valid, np.linalg.norm(coast - origins[:, None, :], axis=-1), np.inf)
    best = np.argmin(gaps, axis=-1)  # (k,) the nearest valid coast point
    rows = np.arange(origins.shape[0])
    result = pushed[rows, best]
    lost = ~np.isfinite(gaps[rows, best])
    if lost.any():  # no ray counts: the nearest sea grid point in the box
        nodes = grid.points[_inside(grid.points, low, high) & ~shore.ashore(grid.points)]
        if nodes.shape[0] == 0:
            raise ValueError("no sea grid point inside the target box: every target would be on land")
        gap = np.linalg.norm(origins[lost][:, None, :] - nodes[None], axis=-1)
        result[lost] = nodes[np.argmin(gap, axis=-1)]
    return result
