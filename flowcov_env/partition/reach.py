"""The travel-time partition in a spatially varying current w(q, t): Zermelo's problem on the grid graph.

docs/model.md §4 for spatial flows: the travel time T(p, q) is the least time in which a vessel at p, moving at
through-water speed U, can reach q through the flow; each grid point goes to the vessel that arrives first, at a
cost f = (U·T)², and land (a boolean mask on the grid) is never entered.

The method is a shortest path on the grid graph:

* **Stencil.** From every node, an edge to each offset (i, j) (in cells) with max(|i|, |j|) ≤ R and
  gcd(|i|, |j|) = 1 (R = 3: 32 directions, R = 4: 48). A straight line at an angle between two stencil
  directions Δ apart is followed by a two-direction zigzag up to 1/cos(Δ/2) longer; the widest gap is the one
  next to the axes, atan(1/R), so in still water the graph overestimates T by at most about 1/(8R²)
  (1.3 % for R = 3, 0.7 % for R = 4, 0.45 % for R = 5), more in a current (the set of ground velocities is an
  off-centre disk: 1.1 % for R = 4 at ‖w‖ = 0.3U). ``ReachConfig.stencil_radius = None`` takes
  R = max(4, round(√(N/2.5))) for a grid N cells wide (4 at 32², 5 at 64², 7 at 128², 10 at 256²): that angular
  error ∝ 1/R² and the edge's own error ∝ (R·h)² (below) then both fall as 1/N, so T converges as the grid is
  refined.
* **Edge time.** An edge of direction d̂ and length ℓ is crossed holding the track, at the ground speed reachable
  along it, s = w·d̂ + √(U² − (w × d̂)²) (infinite time where U² < (w × d̂)² or s ≤ 0), with w taken at the edge's
  midpoint (bilinear in the node samples: exact for a linear field). In a steady current that is ℓ/s, the
  midpoint rule for ∫ dℓ/s along the edge (O(ℓ³·|∇²(1/s)|) per edge) and the closed form
  :func:`flowcov_env.partition.metric.travel_time` of the edge. In a time-varying one the crossing leaving at
  t solves ∫ s(w(t')) dt' = ℓ over [t, t + τ], by the midpoint rule in ``CROSSING_STEPS`` = 4 steps of the
  departure's ℓ/(4s): a real trajectory, so the graph does not beat the true optimum by more than the rules'
  error. (w held at the departure time instead, ℓ/s(t), is first order in the crossing time and the search
  exploits it, edges that set off in a favourable current keeping it: 12 % too fast in a 0.3 m/s rotary tide of
  period 600 s at 64², where an edge takes up to 1/6 of a period; the integral is within 1 % of the exact
  straight-line time, tested.) The edge's time c_e(t) is that crossing at the lattice departures t_k = kΔt
  (``time_step``), linear in t between them: an O(Δt²·|∂ₜₜc_e|) error, the same order as the current's own
  samples (below), and what lets the crossings be tabled.
* **Time.** Dijkstra with departure-time edge costs is exact on the graph when the edges are FIFO (leaving later
  never arrives earlier: |c_e(t_k+1) − c_e(t_k)| < Δt, true unless the current changes by a sizeable fraction of
  U within one crossing). A time-varying current is sampled on the grid nodes at the lattice times kΔt and
  interpolated linearly in time, an O(Δt²·|∂ₜₜw|) error in w that vanishes as Δt → 0 (tested). The samples
  cover the horizon the arrivals need: a run whose crossings go past the last sample is repeated with twice the
  horizon (up to ``max_doublings`` times; beyond that the last sample is held). A steady current is sampled
  once.
* **Reuse.** An env asks for the same graph and current at every step, so the graph (stencil, blocked edges)
  and, for a :class:`~flowcov_env.currents.CurrentField` without a state, the lattice samples and the table of
  every edge's crossing time at each lattice departure (C × E per departure; one in a steady current) are kept
  between calls, a few of each (``CACHE_ENTRIES``), under ``TABLE_BUDGET_ENTRIES``. The tables are built on the
  second call (or the first when it has as many passes as departures to table), over the cores; the search then
  reads them instead of timing the edges, 4–5× faster at 64². Samples and table rows are functions of the
  lattice index alone and each entry is the arithmetic the search would do, so a result is bit for bit the same
  whatever the cache held (tested). A current with a state is sampled per copy and timed as the search goes.
* **Land.** An edge (and a source's straight start, below) is open only if its segment touches no land cell, the
  cells taken as closed squares around the nodes: so a diagonal never slips between two land cells that meet at
  a corner, and a coastline is kept at least half a cell off (an obstacle grows by up to about h/2).
* **Sources.** A vessel at a continuous position p seeds every water node q within R cells of it (in cell
  units, and with an open straight segment to it; a vessel off the nodes' hull, outside Q, seeds the nodes
  within R cells of the hull's point nearest to it, so that it still reaches Q) with the time of the straight
  segment p → q, timed as an edge (the closed form :func:`flowcov_env.partition.metric.travel_time` through
  the current at the segment's midpoint, in a steady current); Dijkstra then runs from all the seeds. One
  multi-source pass labels every node with the first vessel to arrive (the partition needs only the least time
  and its owner); :func:`reach_times` runs one pass per vessel instead.

* **A vessel beside the coast.** A source within half a cell of a land node lies in that node's square: the
  squares that hold the source do not block its own segments, so a vessel at sea always leaves; and one whose
  segments are all blocked (an inlet narrower than the grid) seeds the nearest water node. A vessel at sea
  therefore owns the water it reaches wherever the nodes and the squares fall (tested). Positions on the
  current's land are refused by the public entries (:func:`flowcov_env.partition.require_at_sea`).
* **Saturation.** The cost is f = (U·min(T, T_sat))² with U·T_sat = ``SATURATION_DIAMETERS`` diameters of Q
  (:func:`saturation_distance`); a point no vessel reaches (water that land cuts off from every vessel) gets
  label −1, its mass in ``unreachable_mass`` and the saturated cost in ``unreached_cost``, part of H. So H is
  finite and monotone: removing a vessel never lowers it, nor does reaching less (tested). Scenarios refuse a
  current whose peak over Q is not below U (the reachable set would be a cone whose edge the graph cannot hold).

Without numba the kernels run as plain Python (slow).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from flowcov_env._numba import njit, prange
from flowcov_env.partition.cells import CellStatistics, Grid
from flowcov_env.validation import check_fields, require

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "ReachConfig",
    "GridFlow",
    "sample_flow",
    "stencil_offsets",
    "reach_times",
    "reach_partition",
    "saturation_distance",
    "sample_bytes",
    "SATURATION_DIAMETERS",
    "SAMPLE_BUDGET_BYTES",
]

#: Widening of the land cells' squares in the segment test (cell units): a segment that only touches a land
#: cell's edge or corner is blocked, whatever the rounding.
TOUCH_MARGIN = 1e-9

#: Steps of the midpoint rule over an edge's crossing in a time-varying current (of the departure's crossing time).
CROSSING_STEPS = 4

#: Most steps of a crossing (a current that slows the vessel 64-fold along an edge makes it impassable).
MAX_CROSSING_STEPS = 256

#: Most entries of the edge crossing tables one kept current gets (8 bytes each: 128 MiB; past it, no tables).
TABLE_BUDGET_ENTRIES = 1 << 24

#: The travel-time cost saturates at U·T_sat = this many diameters of Q (:func:`saturation_distance`): the cost of a
#: point no vessel reaches, and of one reached later than T_sat.
SATURATION_DIAMETERS = 4.0

#: Bytes of current samples held at once by :func:`reach_partition` (copies are processed in chunks under it).
SAMPLE_BUDGET_BYTES = 1 << 28


@dataclass(frozen=True)
class ReachConfig:
    """How the travel-time graph is built.

    Attributes:
        stencil_radius: R, the stencil's reach in cells (≥ 1): the offsets with max(|i|, |j|) ≤ R and
            gcd(|i|, |j|) = 1; None: max(4, round(√(N/2.5))) for a grid N cells wide (converges as N grows).
        time_step: Δt of the current's samples on the grid, s (> 0); None: a 32nd of the current's
            ``period`` or ``time_scale`` when it has one, else a 64th of the time to cross the region at U.
        horizon: time after t₀ the first samples cover, s (> 0); None: the time to cross the region at U.
        max_doublings: times the horizon is doubled for arrivals past it before the last sample is held.
        steady: whether the current is steady (sampled once); None: the current's ``is_steady`` if it has
            one, else its ``mean_is_present`` (steady uniform currents), else False.
    """

    stencil_radius: int | None = None
    time_step: float | None = None
    horizon: float | None = None
    max_doublings: int = 12
    steady: bool | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.stencil_radius is None or self.stencil_radius >= 1, "stencil_radius", "None or ≥ 1")
        require(self, self.time_step is None or self.time_step > 0, "time_step", "None or > 0 s")
        require(self, self.horizon is None or self.horizon > 0, "horizon", "None or > 0 s")
        require(self, self.max_doublings >= 0, "max_doublings", "≥ 0")

    def radius(self, grid: Grid) -> int:
        """R for ``grid``: the configured one, or max(4, round(√(N/2.5))) with N = max(cells_x, cells_y)."""
        if self.stencil_radius is not None:
            return self.stencil_radius
        return max(4, round(math.sqrt(max(grid.cells_x, grid.cells_y) / 2.5)))


@dataclass(frozen=True)
class GridFlow:
    """A current sampled on the grid nodes, w(q_c, t_start + kΔt) for k = 0..K−1.

    Between samples w is linear in time; past the last one it is held (K = 1: a steady current). Between nodes
    it is bilinear.

    Attributes:
        velocity: (K, C, 2) m/s at the grid points (``Grid.points`` order).
        t_start: time of the first sample, s.
        time_step: Δt between samples, s (> 0; unused when K = 1).
    """

    velocity: FloatArray
    t_start: float = 0.0
    time_step: float = 1.0

    def __post_init__(self) -> None:
        velocity = np.ascontiguousarray(self.velocity, dtype=np.float64)
        if velocity.ndim != 3 or velocity.shape[-1] != 2 or velocity.shape[0] < 1:
            raise ValueError(f"GridFlow.velocity must have shape (K ≥ 1, C, 2) in m/s, got {velocity.shape}")
        if not np.all(np.isfinite(velocity)):
            raise ValueError("GridFlow.velocity must be finite (m/s)")
        if not (math.isfinite(self.t_start) and math.isfinite(self.time_step) and self.time_step > 0):
            raise ValueError(f"GridFlow needs a finite t_start and time_step > 0, got {self.t_start}, {self.time_step}")
        object.__setattr__(self, "velocity", velocity)

    @property
    def steady(self) -> bool:
        return self.velocity.shape[0] == 1


class VelocityField(Protocol):
    """A current as :mod:`flowcov_env.currents` has them: w at ``points`` (*batch, P, 2) m at time(s) ``t``."""

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray: ...


#: A flow as the functions here take it: sampled, a current, or a callable ``f(points (P, 2) m, t s) -> (P, 2) m/s``.
Flow = GridFlow | VelocityField | Callable[[FloatArray, float], FloatArray]


def stencil_offsets(radius: int) -> IntArray:
    """The stencil (E, 2): every (i, j) ≠ 0 with max(|i|, |j|) ≤ R and gcd(|i|, |j|) = 1, by angle."""
    offsets = [
        (i, j)
        for i in range(-radius, radius + 1)
        for j in range(-radius, radius + 1)
        if (i, j) != (0, 0) and math.gcd(abs(i), abs(j)) == 1
    ]
    offsets.sort(key=lambda o: math.atan2(o[1], o[0]))
    return np.array(offsets, dtype=np.int64)


def sample_flow(
    grid: Grid,
    current: VelocityField | Callable[[FloatArray, float], FloatArray],
    current_state: FloatArray,
    t_start: float,
    horizon: float,
    time_step: float,
    steady: bool = False,
) -> GridFlow:
    """A current sampled on ``grid`` at t_start + kΔt, k = 0..⌈horizon/Δt⌉ (once when ``steady``).

    ``current`` has ``velocity(state, points (P, 2), t) -> (P, 2)`` (a :class:`~flowcov_env.currents.CurrentField`)
    or is a callable ``f(points, t)``.
    """
    count = 1 if steady else int(math.ceil(horizon / time_step - 1e-9)) + 1
    times = float(t_start) + float(time_step) * np.arange(max(count, 1 if steady else 2))
    state = np.asarray(current_state, dtype=np.float64)[None]
    samples = np.stack([_velocity(current, state, grid.points[None], np.array([time]))[0] for time in times])
    return GridFlow(samples, float(t_start), float(time_step))


def reach_times(
    grid: Grid,
    sources: FloatArray,
    speed: float,
    flow: Flow,
    t0: float = 0.0,
    land: BoolArray | None = None,
    *,
    current_state: FloatArray | None = None,
    config: ReachConfig | None = None,
    parallel: bool = True,
) -> FloatArray:
    """Each vessel's least travel time T (s) to every grid point, (n, C), +inf where it cannot get.

    Zermelo's problem on the grid graph (module docstring): departure at ``t0`` from ``sources`` (n, 2) m at
    through-water speed ``speed`` U; one Dijkstra pass per vessel. ``flow`` is a :class:`GridFlow`, a current
    with ``velocity(state, points, t)`` (its state ``current_state``, none by default) or a callable
    ``f(points (P, 2), t) -> (P, 2)``; ``land`` is a (C,) or (cells_y, cells_x) mask of land points.
    """
    config = ReachConfig() if config is None else config
    sources = _check_points(sources, "sources")
    _require_speed(speed)
    graph = _graph(grid, land, config.radius(grid))
    n = sources.shape[0]
    times = np.full((n, grid.n_cells), np.inf)
    if n == 0:
        return times
    owner = np.full((n, grid.n_cells), -1, dtype=np.int64)

    def run(flows: _Flows, copies: IntArray) -> IntArray:
        status = np.zeros(n, dtype=np.int64)
        kernel = _per_source_parallel if parallel else _per_source
        kernel(*flows.arguments(0), float(t0), float(speed), graph.arguments(), sources, times, owner, status)
        return np.array([int(status.max())])

    _solve(grid, graph, flow, current_state, np.array([float(t0)]), float(speed), config, n, run)
    return times


def reach_partition(
    grid: Grid,
    positions: FloatArray,
    density: FloatArray,
    speed: float,
    current: Flow,
    current_state: FloatArray | None,
    t: float | FloatArray,
    land: BoolArray | None = None,
    config: ReachConfig | None = None,
    parallel: bool = True,
) -> CellStatistics:
    """The travel-time partition of B copies and its statistics, cost f = (U·T)² (docs/model.md §4).

    One multi-source Dijkstra pass per copy labels every grid point with the vessel that arrives first (least
    T through the flow, module docstring); masses, centroids and cell costs are the sums of
    :func:`flowcov_env.partition.cell_statistics` over that labelling with the saturated cost (U·min(T, T_sat))²,
    and points no vessel reaches have label −1, their mass in ``unreachable_mass`` and their saturated cost in
    ``unreached_cost`` (module docstring, "Saturation").

    A current (a :class:`~flowcov_env.currents.CurrentField`) without a state is sampled once per grid and time
    step, and its edge crossing times are tabled from its second call on (module docstring, "Reuse"): an env's
    steps pay for the edges once.

    Args:
        grid: the quadrature grid.
        positions: (B, n, 2) vessel positions, m.
        density: (B, C) the true φ, or (B, n, C) one estimate per vessel (then ``unreachable_mass`` is 0).
        speed: U, the through-water speed, m/s.
        current: a current with ``velocity(state, points, t)``, a :class:`GridFlow` (shared by the copies) or a
            callable ``f(points, t)``; ``current_state`` (B, k) its state (None: no state).
        t: departure time(s), scalar or (B,), s.
        land: (C,) or (cells_y, cells_x) mask of land points, shared by the copies.
        config: the graph (:class:`ReachConfig`).
        parallel: spread the copies over the cores (the edge tables always are).
    """
    config = ReachConfig() if config is None else config
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(f"positions must have shape (B, n, 2) in m, got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions must be finite (m); got NaN or inf")
    _require_speed(speed)
    batch, n = positions.shape[:2]
    density = np.asarray(density, dtype=np.float64)
    if density.shape not in ((batch, grid.n_cells), (batch, n, grid.n_cells)):
        raise ValueError(f"density must have shape (B, C) or (B, n, C), got {density.shape}")
    t_arr = np.broadcast_to(np.asarray(t, dtype=np.float64), (batch,)).copy()
    if not np.all(np.isfinite(t_arr)):
        raise ValueError(f"t must be finite (s), got {t}")
    graph = _graph(grid, land, config.radius(grid))
    times = np.full((batch, grid.n_cells), np.inf)
    owner = np.full((batch, grid.n_cells), -1, dtype=np.int64)

    def run(flows: _Flows, copies: IntArray) -> IntArray:
        status = np.zeros(copies.size, dtype=np.int64)
        sub_times, sub_owner = times[copies], owner[copies]
        flow_of = np.arange(copies.size) if flows.samples.shape[0] > 1 else np.zeros(copies.size, dtype=np.int64)
        kernel = _first_arrival_parallel if parallel and copies.size > 1 else _first_arrival
        kernel(
            flows.samples,
            flows.first,
            flow_of,
            flows.origin,
            flows.dt,
            flows.hold,
            flows.tables,
            flows.width,
            flows.longest,
            t_arr[copies],
            float(speed),
            graph.arguments(),
            positions[copies],
            sub_times,
            sub_owner,
            status,
        )
        times[copies], owner[copies] = sub_times, sub_owner
        return status

    _solve(grid, graph, current, current_state, t_arr, float(speed), config, batch, run)
    return _statistics(owner, times, float(speed), density, graph, positions, grid.cell_area)


def _require_speed(speed: float) -> None:
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a finite U > 0 m/s, got {speed}")


def _check_points(points: FloatArray, name: str) -> FloatArray:
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (n, 2) in m, got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{name} must be finite (m); got NaN or inf")
    return points


# ----------------------------------------------------------------------------------------------------- the graph


@dataclass(frozen=True)
class _Graph:
    """The stencil and the land of one grid, as the kernels take them."""

    nx: int
    ny: int
    origin: tuple[float, float]  # position of node (0, 0), m
    spacing: tuple[float, float]  # hx, hy, m
    offsets: IntArray  # (E, 2) cells
    unit: FloatArray  # (E, 2) d̂
    length: FloatArray  # (E,) ℓ, m
    land: NDArray[np.uint8]  # (C,)
    blocked: NDArray[np.uint8]  # (C, E), or (1, E) zeros without land
    has_land: bool
    radius: float
    step: IntArray  # (E,) node index step of each edge

    @staticmethod
    def build(grid: Grid, land: BoolArray | None, radius: int) -> _Graph:
        x_min, x_max, y_min, y_max = grid.region
        hx, hy = (x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y
        offsets = stencil_offsets(radius)
        metres = offsets * np.array([hx, hy])
        length = np.hypot(metres[:, 0], metres[:, 1])
        if land is None:
            mask = np.zeros(grid.n_cells, dtype=np.uint8)
        else:
            land = np.asarray(land)
            if land.shape not in ((grid.n_cells,), (grid.cells_y, grid.cells_x)) or land.dtype != np.bool_:
                raise ValueError(f"land must be a boolean mask of shape (C,) or (cells_y, cells_x), got {land.shape}")
            mask = land.reshape(-1).astype(np.uint8)
        has_land = bool(mask.any())
        if has_land:
            pointer, touched = _touched_cells(offsets)
            blocked = _blocked_edges(mask, grid.cells_x, grid.cells_y, offsets, pointer, touched)
        else:
            blocked = np.zeros((1, offsets.shape[0]), dtype=np.uint8)
        return _Graph(
            grid.cells_x,
            grid.cells_y,
            (x_min + 0.5 * hx, y_min + 0.5 * hy),
            (hx, hy),
            offsets,
            metres / length[:, None],
            length,
            mask,
            blocked,
            has_land,
            float(radius),
            offsets[:, 1] * grid.cells_x + offsets[:, 0],
        )

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    def arguments(self) -> tuple[Any, ...]:
        return (
            self.nx,
            self.ny,
            self.origin[0],
            self.origin[1],
            self.spacing[0],
            self.spacing[1],
            self.offsets,
            self.unit,
            self.length,
            self.land,
            self.blocked,
            self.has_land,
            self.radius,
            self.step,
        )


def _touched_cells(offsets: IntArray) -> tuple[IntArray, IntArray]:
    """Per offset, the cells (relative, endpoints included) whose closed squares its segment touches (CSR)."""
    pointer, cells = [0], []
    for i, j in offsets:
        for a in range(min(0, i) - 1, max(0, i) + 2):
            for b in range(min(0, j) - 1, max(0, j) + 2):
                if _segment_meets_square(0.0, 0.0, float(i), float(j), float(a), float(b), 0.5 + TOUCH_MARGIN):
                    cells.append((a, b))
        pointer.append(len(cells))
    return np.array(pointer, dtype=np.int64), np.array(cells, dtype=np.int64).reshape(-1, 2)


@njit(inline="always")
def _segment_meets_square(x0, y0, x1, y1, cx, cy, half):
    """Whether the segment (x0, y0)–(x1, y1) meets the closed square of centre (cx, cy) and half-side ``half``
    (Liang–Barsky clipping of the segment's parameter to the square's two slabs).
    """
    low, high = 0.0, 1.0
    for axis in range(2):
        start = x0 if axis == 0 else y0
        delta = (x1 - x0) if axis == 0 else (y1 - y0)
        centre = cx if axis == 0 else cy
        if delta == 0.0:
            if abs(start - centre) > half:
                return False
            continue
        t_a = (centre - half - start) / delta
        t_b = (centre + half - start) / delta
        if t_a > t_b:
            t_a, t_b = t_b, t_a
        low = max(low, t_a)
        high = min(high, t_b)
        if low > high:
            return False
    return True


@njit
def _blocked_edges(land, nx, ny, offsets, pointer, touched):
    """(C, E): 1 where the edge from a node along an offset touches a land cell (or ends off the grid)."""
    n_edges = offsets.shape[0]
    blocked = np.zeros((nx * ny, n_edges), dtype=np.uint8)
    for c in range(nx * ny):
        ix, iy = c % nx, c // nx
        for e in range(n_edges):
            jx, jy = ix + offsets[e, 0], iy + offsets[e, 1]
            if jx < 0 or jx >= nx or jy < 0 or jy >= ny:
                blocked[c, e] = 1
                continue
            for k in range(pointer[e], pointer[e + 1]):
                ax, ay = ix + touched[k, 0], iy + touched[k, 1]
                if 0 <= ax < nx and 0 <= ay < ny and land[ay * nx + ax]:
                    blocked[c, e] = 1
                    break
    return blocked


@njit(inline="always")
def _segment_clear(x0, y0, x1, y1, land, nx, ny, leave_start=False):
    """Whether the segment (cell units) touches no land cell's closed square; with ``leave_start`` the squares
    that hold the start (x0, y0) are not counted.
    """
    a_lo = max(0, int(math.floor(min(x0, x1))) - 1)
    a_hi = min(nx - 1, int(math.ceil(max(x0, x1))) + 1)
    b_lo = max(0, int(math.floor(min(y0, y1))) - 1)
    b_hi = min(ny - 1, int(math.ceil(max(y0, y1))) + 1)
    half = 0.5 + TOUCH_MARGIN
    for b in range(b_lo, b_hi + 1):
        for a in range(a_lo, a_hi + 1):
            if not land[b * nx + a]:
                continue
            if leave_start and abs(x0 - a) <= half and abs(y0 - b) <= half:
                continue
            if _segment_meets_square(x0, y0, x1, y1, a, b, half):
                return False
    return True


# --------------------------------------------------------------------------------------------------- the kernels


@njit(inline="always")
def _bilinear(samples, k, gx, gy, nx, ny):
    """The current of sample ``k`` at (gx, gy), cell units from node (0, 0): bilinear, clamped to the nodes."""
    gx = min(max(gx, 0.0), nx - 1.0)
    gy = min(max(gy, 0.0), ny - 1.0)
    ix = min(int(gx), nx - 2)
    iy = min(int(gy), ny - 2)
    fx = gx - ix
    fy = gy - iy
    c00 = iy * nx + ix
    c01 = c00 + nx
    w00, w10, w01, w11 = (1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy
    wx = (
        w00 * samples[k, c00, 0]
        + w10 * samples[k, c00 + 1, 0]
        + w01 * samples[k, c01, 0]
        + w11 * samples[k, c01 + 1, 0]
    )
    wy = (
        w00 * samples[k, c00, 1]
        + w10 * samples[k, c00 + 1, 1]
        + w01 * samples[k, c01, 1]
        + w11 * samples[k, c01 + 1, 1]
    )
    return wx, wy


@njit(inline="always")
def _current(samples, k, a, gx, gy, nx, ny, on_nodes):
    """The current at (gx, gy) between samples k and k + 1 (fraction ``a`` of the way): bilinear, or read at
    node (gx, gy) itself when ``on_nodes`` (the samples of :func:`_half_nodes`, whose nodes are the edges'
    midpoints: the same values, without the interpolation's arithmetic).
    """
    if on_nodes:
        c = int(gy) * nx + int(gx)
        wx, wy = samples[k, c, 0], samples[k, c, 1]
        if a > 0.0:
            wx += a * (samples[k + 1, c, 0] - wx)
            wy += a * (samples[k + 1, c, 1] - wy)
        return wx, wy
    wx, wy = _bilinear(samples, k, gx, gy, nx, ny)
    if a > 0.0:
        vx, vy = _bilinear(samples, k + 1, gx, gy, nx, ny)
        wx += a * (vx - wx)
        wy += a * (vy - wy)
    return wx, wy


@njit
def _half_nodes(samples, nx, ny):
    """The samples (K, C, 2) bilinear at every half-cell point, (K, (2nx − 1)(2ny − 1), 2): node (a, b) of the
    result is (a/2, b/2) in cell units, so an edge from (i, j) along (o_x, o_y) has its midpoint at node
    (2i + o_x, 2j + o_y), its current read there (:func:`_current` ``on_nodes``) bit for bit as interpolated.
    """
    wide, high = 2 * nx - 1, 2 * ny - 1
    half = np.empty((samples.shape[0], wide * high, 2))
    for k in range(samples.shape[0]):
        for b in range(high):
            for a in range(wide):
                wx, wy = _bilinear(samples, k, a * 0.5, b * 0.5, nx, ny)
                half[k, b * wide + a, 0] = wx
                half[k, b * wide + a, 1] = wy
    return half


@njit(inline="always")
def _sample_index(time, first, origin, dt, n_samples):
    """(k, a) with time = origin + (first + k + a)Δt, 0 ≤ a < 1, k the row of ``samples``: held at the first
    sample before it, k = −1 past the last (:func:`_departure_index`, bounded).
    """
    k, a = _departure_index(time, first, origin, dt, n_samples)
    if k >= n_samples - 1 and n_samples > 1:
        return -1, 0.0
    return k, a


@njit(inline="always")
def _ground_speed(wx, wy, ux, uy, u2):
    """The ground speed s = w·d̂ + √(U² − (w × d̂)²) along d̂ = (ux, uy) at through-water speed U (u2 = U²);
    −1 where no heading holds the track (U² < (w × d̂)²).
    """
    across = wx * uy - wy * ux
    disc = u2 - across * across
    if disc < 0.0:
        return -1.0
    return wx * ux + wy * uy + math.sqrt(disc)


@njit(inline="always")
def _crossing(samples, first, origin, dt, hold, departure, mx, my, nx, ny, ux, uy, u2, length, on_nodes=False):
    """Time to cross a straight segment of ``length`` m along d̂ = (ux, uy) holding the track, w at its midpoint
    (mx, my) (cell units; or node (mx, my) of ``samples`` when ``on_nodes``, :func:`_current`), leaving at
    ``departure``: ℓ/s in a steady current (the closed form
    :func:`~flowcov_env.partition.metric.travel_time` of the segment), else ∫ s dt = ℓ by the midpoint rule over
    CROSSING_STEPS steps of the departure's ℓ/(4s). +inf where the track cannot be held (s ≤ 0), −1 past the
    last sample (``hold`` False).
    """
    n_samples = samples.shape[0]
    k, a = _sample_index(departure, first, origin, dt, n_samples)
    if k < 0:
        if not hold:
            return -1.0
        k, a = n_samples - 1, 0.0
    wx, wy = _current(samples, k, a, mx, my, nx, ny, on_nodes)
    ground = _ground_speed(wx, wy, ux, uy, u2)
    if ground <= 0.0:
        return np.inf
    if n_samples == 1:
        return length / ground
    step = length / (ground * CROSSING_STEPS)
    covered = 0.0
    elapsed = 0.0
    for _ in range(MAX_CROSSING_STEPS):
        k, a = _sample_index(departure + elapsed + 0.5 * step, first, origin, dt, n_samples)
        if k < 0:
            if not hold:
                return -1.0
            k, a = n_samples - 1, 0.0
        wx, wy = _current(samples, k, a, mx, my, nx, ny, on_nodes)
        ground = _ground_speed(wx, wy, ux, uy, u2)
        if ground <= 0.0:
            return np.inf
        if covered + ground * step >= length:
            return elapsed + (length - covered) / ground
        covered += ground * step
        elapsed += step
    return np.inf


@njit(inline="always")
def _departure_index(departure, first, origin, dt, n_samples):
    """(k, a): the lattice departures t_k = origin + (first + k)Δt around ``departure`` = t_k + aΔt (k ≥ 0; held
    at row 0 before it). The lattice index is absolute, so (k, a) do not depend on where the samples start
    (``first``): a result never depends on what a cache happened to hold.
    """
    if n_samples == 1:
        return 0, 0.0
    tau = (departure - origin) / dt
    lattice = math.floor(tau)
    k = int(lattice) - first
    if k < 0:
        return 0, 0.0
    return k, tau - lattice


@njit(inline="always")
def _blend(c0, c1, a):
    """c_e(t_k + aΔt) from the lattice crossings c0 = c_e(t_k), c1 = c_e(t_k+1): −1 if either is past the
    samples, +inf if either cannot be crossed, else linear in a.
    """
    if c0 < 0.0 or c1 < 0.0:
        return -1.0
    if c0 == np.inf or c1 == np.inf:
        return np.inf
    return c0 + a * (c1 - c0)


@njit(inline="always")
def _edge_time(samples, first, origin, dt, hold, k, a, mx, my, nx, ny, ux, uy, u2, length):
    """c_e for a departure at lattice row k, fraction a (:func:`_departure_index`), computed: the crossing
    itself in a steady current, else the crossings leaving at t_k and t_k+1, blended (:func:`_blend`).
    """
    if samples.shape[0] == 1:
        return _crossing(samples, first, origin, dt, True, 0.0, mx, my, nx, ny, ux, uy, u2, length)
    t_k = origin + (first + k) * dt
    c0 = _crossing(samples, first, origin, dt, hold, t_k, mx, my, nx, ny, ux, uy, u2, length)
    c1 = _crossing(samples, first, origin, dt, hold, t_k + dt, mx, my, nx, ny, ux, uy, u2, length)
    return _blend(c0, c1, a)


@njit(inline="always")
def _sift_up(heap, where, key, i):
    node = heap[i]
    value = key[node]
    while i > 0:
        parent = (i - 1) >> 1
        other = heap[parent]
        if key[other] <= value:
            break
        heap[i] = other
        where[other] = i
        i = parent
    heap[i] = node
    where[node] = i


@njit(inline="always")
def _sift_down(heap, where, key, i, size):
    node = heap[i]
    value = key[node]
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and key[heap[child + 1]] < key[heap[child]]:
            child += 1
        other = heap[child]
        if key[other] >= value:
            break
        heap[i] = other
        where[other] = i
        i = child
    heap[i] = node
    where[node] = i


@njit(inline="always")
def _link(v, slot, head, later, earlier):
    first = head[slot]
    later[v] = first
    earlier[v] = -1
    if first >= 0:
        earlier[first] = v
    head[slot] = v


@njit(inline="always")
def _unlink(v, slot, head, later, earlier):
    before, after = earlier[v], later[v]
    if before >= 0:
        later[before] = after
    else:
        head[slot] = after
    if after >= 0:
        earlier[after] = before


@njit(inline="always")
def _enqueue(v, times, width, head, later, earlier, heap, where, size):
    """Queue node v at its time ``times[v]`` (just lowered), or move it there; the queue's new size.

    ``width`` > 0: a bucket queue (Dial's), node v in bucket ⌊T_v/width⌋ modulo len(head) (``where``: its slot),
    each bucket a doubly linked list (``later``, ``earlier``); else the indexed binary heap (``where``: its slot).
    ``where`` is −1 for a node never queued and −2 once settled.
    """
    if width > 0.0:
        slot = int(times[v] / width) % head.size
        old = where[v]
        if old == slot:
            return size
        if old >= 0:
            _unlink(v, old, head, later, earlier)
        else:
            size += 1
        _link(v, slot, head, later, earlier)
        where[v] = slot
        return size
    if where[v] == -1:
        heap[size] = v
        size += 1
        _sift_up(heap, where, times, size - 1)
    else:
        _sift_up(heap, where, times, where[v])
    return size


@njit(inline="always")
def _dequeue(times, width, head, later, earlier, heap, where, size, cursor):
    """(u, size, cursor): settle the earliest node u (buckets: any node of the first non-empty bucket at or after
    ``cursor``; every node there is final, as no edge is shorter than ``width``).
    """
    if width > 0.0:
        while head[cursor % head.size] < 0:
            cursor += 1
        slot = cursor % head.size
        u = head[slot]
        _unlink(u, slot, head, later, earlier)
    else:
        u = heap[0]
        if size > 1:
            heap[0] = heap[size - 1]
            where[heap[0]] = 0
            _sift_down(heap, where, times, 0, size - 1)
    where[u] = -2
    return u, size - 1, cursor


@njit(inline="always")
def _seed(samples, first, origin, dt, hold, k0, a0, px, py, ix, iy, graph, u2, times, owner, source):
    """Seed node (ix, iy) from a source at (px, py) (cell units) by the straight segment, timed as an edge leaving
    at the departure (k0, a0): (1, τ) when the crossing runs past the samples, else (0, τ), τ = +inf where the
    track cannot be held. The node takes τ and ``source`` when τ beats its label.
    """
    nx, ny, origin_x, origin_y, hx, hy = graph[:6]
    dx, dy = (ix - px) * hx, (iy - py) * hy
    distance = math.sqrt(dx * dx + dy * dy)
    tau = 0.0
    if distance > 0.0:
        tau = _edge_time(samples, first, origin, dt, hold, k0, a0, 0.5 * (px + ix), 0.5 * (py + iy), nx, ny,
                         dx / distance, dy / distance, u2, distance)  # fmt: skip
        if tau < 0.0:
            return 1, tau
    c = iy * nx + ix
    if tau < times[c]:
        times[c] = tau
        owner[c] = source
    return 0, tau


@njit
def _dijkstra(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph, sources, source_ids, times,
              owner, heap, where, later, earlier):  # fmt: skip
    """Least travel times (s after t0) from ``sources`` (m, 2) m to every node, and the source that attains it.

    Seeds: the water nodes within ``radius`` cells of a source (with an open segment), the segment timed like an
    edge leaving at t0. Then a label-setting search, edge e from node u timed c_e(t0 + T_u) (:func:`_edge_time`),
    read from ``tables`` (Kt, C, E) (:func:`_edge_tables`, the same numbers) where it has them. With tables
    whose crossings all lie in [``width``, ``longest``] (``width`` > 0) the queue is Dial's buckets of that
    width, which settle every node of the earliest bucket at once (exact: an edge of at least ``width`` cannot
    improve a node of its own bucket); else an indexed binary heap (Dijkstra). ``samples`` (K, C, 2) are w at the
    lattice times origin + (first + k)Δt; ``graph`` is :meth:`_Graph.arguments`. Returns 1 when a crossing goes
    past the last sample (``hold`` False), 2 when a crossing outside [width, longest] meets the buckets (the
    caller then runs the heap), else 0.
    """
    nx, ny, origin_x, origin_y, hx, hy, offsets, unit, length, land, blocked, has_land, radius, delta = graph
    n_cells = nx * ny
    n_samples = samples.shape[0]
    t_last = origin + (first + n_samples - 1) * dt
    u2 = speed * speed
    for c in range(n_cells):
        times[c] = np.inf
        owner[c] = -1
        where[c] = -1
    if n_samples > 1 and t0 > t_last and not hold:
        return 1
    k0, a0 = _departure_index(t0, first, origin, dt, n_samples)
    latest_seed = 0.0
    for s in range(sources.shape[0]):
        px = (sources[s, 0] - origin_x) / hx
        py = (sources[s, 1] - origin_y) / hy
        # A source off the node hull (outside Q, or in its outer half cell) seeds round its nearest hull point.
        qx, qy = min(max(px, 0.0), nx - 1.0), min(max(py, 0.0), ny - 1.0)
        seeds = 0
        for iy in range(max(0, int(math.ceil(qy - radius))), min(ny - 1, int(math.floor(qy + radius))) + 1):
            for ix in range(max(0, int(math.ceil(qx - radius))), min(nx - 1, int(math.floor(qx + radius))) + 1):
                if (ix - qx) ** 2 + (iy - qy) ** 2 > radius * radius:
                    continue
                c = iy * nx + ix
                if land[c]:
                    continue
                # The land squares round the source itself do not block it: a vessel at sea within half a cell of
                # the coast sits inside one and must still leave it.
                if has_land and not _segment_clear(px, py, float(ix), float(iy), land, nx, ny, True):
                    continue
                status, tau = _seed(samples, first, origin, dt, hold, k0, a0, px, py, ix, iy, graph, u2, times, owner,
                                    source_ids[s])  # fmt: skip
                if status:
                    return status
                if tau < np.inf:
                    seeds += 1
                    latest_seed = max(latest_seed, tau)
        if seeds == 0 and has_land:
            # Every segment is blocked (a vessel in a narrow inlet of the grid's land): the nearest water node.
            nearest, best = -1, np.inf
            for c in range(n_cells):
                if not land[c]:
                    d2 = ((c % nx - px) * hx) ** 2 + ((c // nx - py) * hy) ** 2
                    if d2 < best:
                        nearest, best = c, d2
            if nearest >= 0:
                status, tau = _seed(samples, first, origin, dt, hold, k0, a0, px, py, nearest % nx, nearest // nx,
                                    graph, u2, times, owner, source_ids[s])  # fmt: skip
                if status:
                    return status
                if tau < np.inf:
                    latest_seed = max(latest_seed, tau)
    # Buckets span the longest step a label can take past the current one (an edge, or a seed from 0).
    head = np.full(int(max(longest, latest_seed) / width) + 3 if width > 0.0 else 1, -1, dtype=np.int64)
    size = 0
    for c in range(n_cells):
        if times[c] < np.inf:
            size = _enqueue(c, times, width, head, later, earlier, heap, where, size)
    n_edges = offsets.shape[0]
    n_tables = tables.shape[0]
    cursor = 0
    while size > 0:
        u, size, cursor = _dequeue(times, width, head, later, earlier, heap, where, size, cursor)
        tau_u = times[u]
        departure = t0 + tau_u
        if n_samples > 1 and departure > t_last and not hold:
            return 1
        source = owner[u]
        k, a = _departure_index(departure, first, origin, dt, n_samples)
        if n_tables > 0 and (n_samples == 1 or k + 1 < n_tables):
            # The hot loop: crossing times from the tables, +inf off the grid or over land.
            steady = n_samples == 1
            for e in range(n_edges):
                if steady:
                    crossing = tables[0, u, e]
                else:
                    crossing = _blend(tables[k, u, e], tables[k + 1, u, e], a)
                if crossing == np.inf:
                    continue
                if crossing < 0.0:  # past the tabled samples: time it here (−1 again unless held)
                    crossing = _edge_from(u, e, samples, first, origin, dt, hold, k, a, graph, u2)
                    if crossing < 0.0:
                        return 1
                    if crossing == np.inf:
                        continue
                    if width > 0.0 and not (width <= crossing <= longest):
                        return 2
                v = u + delta[e]
                tau_v = tau_u + crossing
                if tau_v < times[v]:  # tested here, not only in _enqueue: keeps the loop tight (3× faster)
                    times[v] = tau_v
                    owner[v] = source
                    size = _enqueue(v, times, width, head, later, earlier, heap, where, size)
            continue
        for e in range(n_edges):
            jx, jy = u % nx + offsets[e, 0], u // nx + offsets[e, 1]
            if jx < 0 or jx >= nx or jy < 0 or jy >= ny:
                continue
            v = jy * nx + jx
            if where[v] == -2 or (has_land and blocked[u, e]):
                continue
            crossing = _edge_from(u, e, samples, first, origin, dt, hold, k, a, graph, u2)
            if crossing < 0.0:
                return 1
            if crossing == np.inf:
                continue
            if width > 0.0 and not (width <= crossing <= longest):
                return 2
            tau_v = tau_u + crossing
            if tau_v < times[v]:
                times[v] = tau_v
                owner[v] = source
                size = _enqueue(v, times, width, head, later, earlier, heap, where, size)
    return 0


@njit(inline="always")
def _edge_from(u, e, samples, first, origin, dt, hold, k, a, graph, u2):
    """c_e of the edge e from node u (on the grid, open), timed by :func:`_edge_time`."""
    nx, ny, origin_x, origin_y, hx, hy, offsets, unit, length, land, blocked, has_land, radius, delta = graph
    ix, iy = u % nx, u // nx
    mx, my = ix + 0.5 * offsets[e, 0], iy + 0.5 * offsets[e, 1]
    return _edge_time(samples, first, origin, dt, hold, k, a, mx, my, nx, ny, unit[e, 0], unit[e, 1], u2, length[e])


@njit(inline="always")
def _edge_table_row(half, first, origin, dt, u2, graph, row, tables, r, u):
    """``tables[r, u]``: each edge's crossing time from node u leaving at lattice row ``row`` (:func:`_crossing`
    on the midpoints' samples ``half``, :func:`_half_nodes`; ``hold`` False: −1 where it runs past the samples;
    in a steady current the crossing itself); +inf off the grid, over land or where the track cannot be held.
    The arithmetic of :func:`_dijkstra` without tables.
    """
    nx, ny, origin_x, origin_y, hx, hy, offsets, unit, length, land, blocked, has_land, radius, delta = graph
    steady = half.shape[0] == 1
    t_k = origin + (first + row) * dt
    ix, iy = u % nx, u // nx
    for e in range(offsets.shape[0]):
        jx, jy = ix + offsets[e, 0], iy + offsets[e, 1]
        if jx < 0 or jx >= nx or jy < 0 or jy >= ny or (has_land and blocked[u, e]):
            tables[r, u, e] = np.inf
            continue
        tables[r, u, e] = _crossing(half, first, origin, dt, steady, 0.0 if steady else t_k, float(ix + jx),
                                    float(iy + jy), 2 * nx - 1, 2 * ny - 1, unit[e, 0], unit[e, 1], u2, length[e],
                                    True)  # fmt: skip


@njit(parallel=True)
def _edge_tables(samples, first, origin, dt, speed, graph, rows, tables):
    """Fill ``tables[r]`` (C, E) for each lattice row ``rows[r]`` (:func:`_edge_table_row`), one node per task
    over the cores.
    """
    u2 = speed * speed
    half = _half_nodes(samples, graph[0], graph[1])
    for r in range(rows.size):
        for u in prange(graph[0] * graph[1]):
            _edge_table_row(half, first, origin, dt, u2, graph, rows[r], tables, r, u)


@njit
def _search(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph, sources, source_ids, times,
            owner):  # fmt: skip
    """:func:`_dijkstra` with its queue's arrays, on the heap again when the buckets report status 2."""
    n_cells = times.shape[0]
    heap = np.empty(n_cells, dtype=np.int64)
    where = np.empty(n_cells, dtype=np.int64)
    later = np.empty(n_cells, dtype=np.int64)
    earlier = np.empty(n_cells, dtype=np.int64)
    status = _dijkstra(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph, sources,
                       source_ids, times, owner, heap, where, later, earlier)  # fmt: skip
    if status == 2:
        status = _dijkstra(samples, first, origin, dt, hold, tables, 0.0, 0.0, t0, speed, graph, sources,
                           source_ids, times, owner, heap, where, later, earlier)  # fmt: skip
    return status


@njit
def _first_arrival(samples, first, flow_of, origin, dt, hold, tables, width, longest, t0, speed, graph, positions,
                   times, owner, status):  # fmt: skip
    """The multi-source pass of every copy b: ``times[b]`` (s after t0[b]) and ``owner[b]`` (−1: unreached).

    Copy b reads the samples (F, K, C, 2) ``samples[flow_of[b]]``, whose first row is lattice index
    ``first[flow_of[b]]``; ``tables`` (Kt, C, E) are shared (F = 1) or empty.
    """
    ids = np.arange(positions.shape[1])
    for b in range(positions.shape[0]):
        f = flow_of[b]
        status[b] = _search(samples[f], first[f], origin, dt, hold, tables, width, longest, t0[b], speed, graph,
                            positions[b], ids, times[b], owner[b])  # fmt: skip


@njit(parallel=True)
def _first_arrival_parallel(samples, first, flow_of, origin, dt, hold, tables, width, longest, t0, speed, graph,
                            positions, times, owner, status):  # fmt: skip
    """:func:`_first_arrival` with the copies spread over the cores (the same arithmetic per copy)."""
    ids = np.arange(positions.shape[1])
    for b in prange(positions.shape[0]):
        f = flow_of[b]
        status[b] = _search(samples[f], first[f], origin, dt, hold, tables, width, longest, t0[b], speed, graph,
                            positions[b], ids, times[b], owner[b])  # fmt: skip


@njit
def _per_source(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph, sources, times, owner,
                status):  # fmt: skip
    """One single-source pass per vessel: ``times[i]`` (s after t0) from ``sources[i]``; ``samples`` (K, C, 2)."""
    for i in range(sources.shape[0]):
        status[i] = _search(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph,
                            sources[i : i + 1], np.full(1, i, dtype=np.int64), times[i], owner[i])  # fmt: skip


@njit(parallel=True)
def _per_source_parallel(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph, sources, times,
                         owner, status):  # fmt: skip
    """:func:`_per_source` with the vessels spread over the cores."""
    for i in prange(sources.shape[0]):
        status[i] = _search(samples, first, origin, dt, hold, tables, width, longest, t0, speed, graph,
                            sources[i : i + 1], np.full(1, i, dtype=np.int64), times[i], owner[i])  # fmt: skip


@njit
def _row_bounds(tables, low, high):
    """Per table row, the least and the greatest crossing time that is finite and set (not −1)."""
    for r in range(tables.shape[0]):
        lo, hi = np.inf, 0.0
        for u in range(tables.shape[1]):
            for e in range(tables.shape[2]):
                c = tables[r, u, e]
                if c >= 0.0 and c < np.inf:
                    lo = min(lo, c)
                    hi = max(hi, c)
        low[r], high[r] = lo, hi


# ------------------------------------------------------------------------------------------ samples of the current


def _is_steady(flow: Any, config: ReachConfig) -> bool:
    if config.steady is not None:
        return config.steady
    if hasattr(flow, "is_steady"):
        steady = flow.is_steady
        return bool(steady() if callable(steady) else steady)
    return bool(getattr(flow, "mean_is_present", False))


def _crossing_time(grid: Grid, speed: float) -> float:
    x_min, x_max, y_min, y_max = grid.region
    return math.hypot(x_max - x_min, y_max - y_min) / speed


def _time_step(flow: Any, grid: Grid, speed: float, config: ReachConfig) -> float:
    if config.time_step is not None:
        return config.time_step
    for name in ("period", "time_scale"):
        scale = getattr(flow, name, None)
        if isinstance(scale, (int, float)) and not isinstance(scale, bool) and math.isfinite(scale) and scale > 0:
            return float(scale) / 32.0
    return _crossing_time(grid, speed) / 64.0


def sample_bytes(flow: Any, grid: Grid, speed: float, config: ReachConfig, duration: float) -> int:
    """Bytes of one copy's current samples over ``duration`` s after t = 0 plus a crossing of Q at U (the
    samples a search of an episode of that length holds at least): 0 for a steady current.
    """
    if _is_steady(flow, config):
        return 0
    count = math.ceil((duration + _crossing_time(grid, speed)) / _time_step(flow, grid, speed, config)) + 1
    return count * grid.n_cells * 2 * 8


def _velocity(flow: Any, state: FloatArray, points: FloatArray, t: FloatArray) -> FloatArray:
    """The current at ``points`` (B, C, 2) at times ``t`` (B,): a current's ``velocity`` or a callable's."""
    if hasattr(flow, "velocity") and callable(flow.velocity):
        w = np.asarray(flow.velocity(state, points, t), dtype=np.float64)
    else:
        w = np.stack([np.asarray(flow(points[b], float(t[b])), dtype=np.float64) for b in range(points.shape[0])])
    w = np.broadcast_to(w, points.shape)
    if not np.all(np.isfinite(w)):
        raise FloatingPointError("the current's velocity is not finite on the grid")
    return w


@dataclass(frozen=True)
class _Flows:
    """What the kernels read of the current: samples on the lattice t_k = origin + kΔt, and edge tables.

    Attributes:
        samples: (F, K, C, 2) m/s; flow f's row j is lattice index first[f] + j (K = 1: steady).
        first: (F,) lattice index of each flow's first row.
        origin: t of lattice index 0, s.
        dt: Δt, s.
        hold: past the last sample, hold it (else the kernels report the crossing, status 1).
        tables: (Kt, C, E) crossing times leaving at lattice rows 0..Kt−1 of flow 0 (F = 1), or (0, 0, 0).
        width: a little under the least crossing in ``tables`` (the bucket width), s; 0: no buckets.
        longest: a little over the greatest finite crossing in ``tables``, s.
    """

    samples: FloatArray
    first: IntArray
    origin: float
    dt: float
    hold: bool
    tables: FloatArray
    width: float = 0.0
    longest: float = 0.0

    def arguments(self, f: int) -> tuple[Any, ...]:
        """The single-flow arguments of flow ``f`` (samples, first, origin, dt, hold, tables, width, longest)."""
        return (self.samples[f], int(self.first[f]), self.origin, self.dt, self.hold, self.tables, self.width,
                self.longest)  # fmt: skip


_NO_TABLES = np.empty((0, 0, 0))


class _FlowTables:
    """One stateless current on one graph: its lattice samples and edge tables, kept between calls.

    The samples at lattice index k are w(t = kΔt), one array per index, and table row k holds every edge's
    crossing time leaving at kΔt: both depend on k alone, so a result never depends on what was kept. The rows
    are built from the second call on (or the first, when it has as many passes as rows: the tables then cost no
    more than timing the edges as the passes go), and the rows before the earliest departure are dropped.
    """

    def __init__(self, flow: Any, graph: _Graph, grid: Grid, speed: float, steady: bool, dt: float) -> None:
        self.flow, self.graph, self.grid, self.speed, self.steady, self.dt = flow, graph, grid, speed, steady, dt
        self.calls = 0
        self.first = 0
        self.samples = np.empty((0, grid.n_cells, 2))
        self.tables = _NO_TABLES
        self.complete = np.zeros(0, dtype=bool)  # per table row: no crossing ran past the samples
        self.built = np.zeros(0, dtype=bool)  # per table row: built from the samples held (else to build)
        self.bounds = (0.0, 0.0)  # (width, longest) of the tables' crossings, for the bucket queue

    def flows(self, first: int, last: int, hold: bool, passes: int) -> _Flows:
        """Samples of lattice indices first..last (one when steady) and, when worth it, the tables of rows
        first..last − 1.
        """
        self.calls += 1
        if self.steady:
            first = last = 0
        elif self.samples.shape[0]:
            # Keep the rows already held when the union still fits: a run that needed a longer horizon (the
            # doubling in _solve) or copies at other times then find them again instead of rebuilding them.
            low, high = min(first, self.first), max(last, self.first + self.samples.shape[0] - 1)
            if (high - low) * self.graph.n_cells * self.graph.offsets.shape[0] <= TABLE_BUDGET_ENTRIES:
                first, last = low, high
        self._sample(first, last)
        rows = 1 if self.steady else self.samples.shape[0] - 1
        entries = rows * self.graph.n_cells * self.graph.offsets.shape[0]
        if 0 < entries <= TABLE_BUDGET_ENTRIES and (self.calls >= 2 or passes >= (1 if self.steady else 2 * rows)):
            self._table(rows)
        else:
            self.tables, self.complete, self.built = _NO_TABLES, np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
        width, longest = self.bounds if self.tables.shape[0] else (0.0, 0.0)
        return _Flows(self.samples[None], np.array([self.first]), 0.0, self.dt, hold, self.tables, width, longest)

    def _sample(self, first: int, last: int) -> None:
        if first == self.first and last - first + 1 == self.samples.shape[0]:
            return
        have = np.arange(self.first, self.first + self.samples.shape[0])
        need = np.arange(first, last + 1)
        keep = np.isin(need, have)
        samples = np.empty((need.size, self.grid.n_cells, 2))
        if keep.any():
            samples[keep] = self.samples[need[keep] - self.first]
        points = self.grid.points[None]
        state = np.zeros((1, 0))
        for j in np.nonzero(~keep)[0]:
            samples[j] = _velocity(self.flow, state, points, np.array([need[j] * self.dt]))[0]
        shift = first - self.first
        same_end = have.size > 0 and need[-1] == have[-1]
        old_tables, old_complete, old_built = self.tables, self.complete, self.built
        self.first, self.samples = first, samples
        # Table rows still in range survive the move when complete, or when the samples end where they did (a
        # row's crossings read the samples after its own time only, up to the end); the others are rebuilt.
        if old_tables.shape[0] and not self.steady:
            rows = max(need.size - 1, 0)
            tables = np.empty((rows,) + old_tables.shape[1:])
            complete = np.zeros(rows, dtype=bool)
            built = np.zeros(rows, dtype=bool)
            for r in range(rows):
                source = r + shift
                if 0 <= source < old_tables.shape[0] and old_built[source] and (old_complete[source] or same_end):
                    tables[r], complete[r], built[r] = old_tables[source], old_complete[source], True
            self.tables, self.complete, self.built, self.bounds = tables, complete, built, (0.0, 0.0)

    def _table(self, rows: int) -> None:
        if self.tables.shape[0] != rows:
            self.tables = np.empty((rows, self.graph.n_cells, self.graph.offsets.shape[0]))
            self.complete = np.zeros(rows, dtype=bool)
            self.built = np.zeros(rows, dtype=bool)
        todo = np.nonzero(~self.built)[0].astype(np.int64)
        if todo.size:
            built = np.empty((todo.size,) + self.tables.shape[1:])
            # Always over the cores: rare (once, or once per Δt), and each entry is computed alone (deterministic).
            _edge_tables(self.samples, self.first, 0.0, self.dt, self.speed, self.graph.arguments(), todo, built)
            self.tables[todo] = built
            self.complete[todo] = ~np.any(built < 0.0, axis=(1, 2))
            self.built[todo] = True
        if todo.size or self.bounds == (0.0, 0.0):
            low, high = np.empty(rows), np.empty(rows)
            _row_bounds(self.tables, low, high)
            least, most = float(low.min()), float(high.max())
            # A hair outside the tabled range, so that a blend's rounding stays inside it.
            valid = 0.0 < least <= most < np.inf
            self.bounds = (least * (1.0 - 1e-9), most * (1.0 + 1e-9)) if valid else (0.0, 0.0)


#: Kept currents (:class:`_FlowTables`) and graphs, most recent last; a few, as an env has one of each.
_FLOW_CACHE: OrderedDict[tuple[Any, ...], _FlowTables] = OrderedDict()
_GRAPH_CACHE: OrderedDict[tuple[Any, ...], _Graph] = OrderedDict()
CACHE_ENTRIES = 4


def _remember(cache: OrderedDict[tuple[Any, ...], Any], key: tuple[Any, ...], value: Any) -> Any:
    cache[key] = value
    while len(cache) > CACHE_ENTRIES:
        cache.popitem(last=False)
    return value


def _graph(grid: Grid, land: BoolArray | None, radius: int) -> _Graph:
    """The graph of ``grid`` with ``land`` and stencil ``radius`` (kept: an env asks for the same one each step)."""
    mask = None if land is None else np.asarray(land)
    key = (grid, radius, None if mask is None else (mask.shape, mask.dtype.str, mask.tobytes()))
    if key in _GRAPH_CACHE:
        _GRAPH_CACHE.move_to_end(key)
        return _GRAPH_CACHE[key]
    return _remember(_GRAPH_CACHE, key, _Graph.build(grid, mask, radius))


def _flow_tables(flow: Any, graph: _Graph, grid: Grid, speed: float, steady: bool, dt: float) -> _FlowTables:
    """The kept samples and tables of ``flow`` on ``graph``: shared by equal currents (frozen dataclasses compare
    by value, so the envs of a vector env share one), by identity for an unhashable one (gridded data).
    """
    try:
        identity: Any = (hash(flow), flow)
    except TypeError:
        identity = id(flow)
    key = (identity, id(graph), speed, steady, dt)
    entry = _FLOW_CACHE.get(key)
    if entry is not None and (entry.flow is flow or entry.flow == flow) and entry.graph is graph:
        _FLOW_CACHE.move_to_end(key)
        return entry
    return _remember(_FLOW_CACHE, key, _FlowTables(flow, graph, grid, speed, steady, dt))


def _solve(
    grid: Grid,
    graph: _Graph,
    flow: Flow,
    current_state: FloatArray | None,
    t: FloatArray,
    speed: float,
    config: ReachConfig,
    passes: int,
    run: Callable[[_Flows, IntArray], IntArray],
) -> None:
    """Sample ``flow`` for the copies departing at ``t`` (B,) and call ``run(flows, copies)``, again with twice
    the horizon for the copies it reports past the last sample (status 1).

    A current without a state (every copy sees the same one) is sampled on the absolute lattice kΔt and kept
    with its tables (:class:`_FlowTables`) when it is a :class:`~flowcov_env.currents.CurrentField`; a current
    with a state is sampled per copy on the same lattice, from the index just before the copy's departure.
    """
    from flowcov_env.currents import CurrentField

    batch = t.size
    if isinstance(flow, GridFlow):
        samples = flow.velocity[None]
        if samples.shape[2] != grid.n_cells:
            raise ValueError(f"GridFlow has {samples.shape[2]} points, the grid {grid.n_cells}")
        run(
            _Flows(samples, np.zeros(1, dtype=np.int64), flow.t_start, flow.time_step, True, _NO_TABLES),
            np.arange(batch),
        )
        return
    state = np.zeros((batch, 0)) if current_state is None else np.asarray(current_state, dtype=np.float64)
    if state.ndim == 1:
        state = np.broadcast_to(state, (batch,) + state.shape)
    steady = _is_steady(flow, config)
    dt = _time_step(flow, grid, speed, config)
    horizon = config.horizon if config.horizon is not None else _crossing_time(grid, speed)
    stateless = state.shape[-1] == 0
    entry = _flow_tables(flow, graph, grid, speed, steady, dt) if stateless and isinstance(flow, CurrentField) else None
    pending = np.arange(batch)
    for doubling in range(config.max_doublings + 1):
        hold = steady or doubling == config.max_doublings
        starts = np.floor(t[pending] / dt).astype(np.int64)
        span = int(math.ceil(horizon / dt - 1e-9)) + 1  # rows past a departure's own index
        again = []
        if stateless:
            first, last = int(starts.min()), int(starts.max()) + span
            if entry is not None:
                flows = entry.flows(first, last, hold, passes)
            else:
                flows = _lattice_samples(
                    grid, flow, state[:1], np.array([first]), 1 if steady else last - first + 1, dt, hold
                )
            status = run(flows, pending)
            again.append(pending[np.asarray(status) != 0])
        else:
            count = 1 if steady else span + 1
            chunk = max(1, SAMPLE_BUDGET_BYTES // (count * grid.n_cells * 16))
            for begin in range(0, pending.size, chunk):
                copies = pending[begin : begin + chunk]
                flows = _lattice_samples(grid, flow, state[copies], starts[begin : begin + chunk], count, dt, hold)
                status = run(flows, copies)
                again.append(copies[np.asarray(status) != 0])
        pending = np.concatenate(again)
        if not pending.size:
            return
        horizon *= 2.0


def _lattice_samples(
    grid: Grid, flow: Any, state: FloatArray, first: IntArray, count: int, dt: float, hold: bool
) -> _Flows:
    """Flow f's w at lattice indices first[f]..first[f] + count − 1 (times kΔt), without tables."""
    points = np.broadcast_to(grid.points, (first.size, grid.n_cells, 2))
    samples = np.empty((first.size, count, grid.n_cells, 2))
    for k in range(count):
        samples[:, k] = _velocity(flow, state, points, (first + k) * dt)
    return _Flows(samples, first.astype(np.int64), 0.0, dt, hold, _NO_TABLES)


# ------------------------------------------------------------------------------------------------ the statistics


def _statistics(
    owner: IntArray, times: FloatArray, speed: float, density: FloatArray, graph: _Graph, positions: FloatArray,
    cell_area: float,
) -> CellStatistics:  # fmt: skip
    """Masses, centroids and saturated costs (U·min(T, T_sat))² of the cells ``owner`` (B, C) draws, and the
    points nobody reaches at the saturated cost (:func:`_cell_sums`, :func:`saturation_distance`).
    """
    batch, n = positions.shape[:2]
    per_vessel = density.ndim == 3
    density = np.ascontiguousarray(density.reshape(batch, n if per_vessel else 1, -1))
    masses = np.zeros((batch, n))
    first = np.zeros((batch, n, 2))
    costs = np.zeros((batch, n))
    unreachable = np.zeros(batch)
    cap = saturation_distance(graph.nx * graph.spacing[0], graph.ny * graph.spacing[1])
    _cell_sums(owner, times, speed, cap, density, graph.arguments(), cell_area, masses, first, costs, unreachable)
    with np.errstate(divide="ignore", invalid="ignore"):
        centroids = np.where(masses[..., None] > 0.0, first / masses[..., None], positions)
    unreachable = np.zeros(batch) if per_vessel else unreachable
    return CellStatistics(
        labels=owner.copy(),
        masses=masses,
        centroids=centroids,
        cell_costs=costs,
        unreachable_mass=unreachable,
        unreached_cost=unreachable * cap * cap,
    )


def saturation_distance(width: float, height: float) -> float:
    """U·T_sat, m: ``SATURATION_DIAMETERS`` diameters of a region ``width`` × ``height`` m.

    The travel-time metric's cost saturates there, f = (U·min(T, T_sat))², and a point no vessel reaches costs
    (U·T_sat)²: so H is monotone (a vessel removed, or one that reaches less, never lowers it) and finite.
    """
    return SATURATION_DIAMETERS * math.hypot(width, height)


@njit
def _cell_sums(owner, times, speed, cap, density, graph, cell_area, masses, first, costs, unreachable):
    """Per copy and vessel: M_i = Σ φ ΔA, Σ q φ ΔA and Σ min(U·T, cap)² φ ΔA over the points ``owner`` gives it,
    and Σ φ ΔA over the points nobody reaches; ``density`` (B, 1 or n, C).
    """
    nx, ny, origin_x, origin_y, hx, hy = graph[:6]
    per_vessel = density.shape[1] > 1
    for b in range(owner.shape[0]):
        for c in range(owner.shape[1]):
            i = owner[b, c]
            if i < 0:
                unreachable[b] += density[b, 0, c] * cell_area
                continue
            weight = density[b, i if per_vessel else 0, c] * cell_area
            cost = min(speed * times[b, c], cap)
            masses[b, i] += weight
            first[b, i, 0] += weight * (origin_x + (c % nx) * hx)
            first[b, i, 1] += weight * (origin_y + (c // nx) * hy)
            costs[b, i] += weight * cost * cost
