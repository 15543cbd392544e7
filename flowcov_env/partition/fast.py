"""The fast partition: tiles, mean-current panels and the call into :mod:`flowcov_env.partition.kernels`.

:func:`partition_statistics` returns the same :class:`~flowcov_env.partition.CellStatistics` as
``cell_statistics(travel_cost(...), ...)`` (the numpy reference, which it falls back to where the kernel
does not apply: no numba, per-vessel densities, a copy whose mean current the panels cannot represent to
``PANEL_TOLERANCE``, or one where the fixed point of the exact travel time does not provably contract).
Differences to the reference are rounding in the Euclidean case and the frozen reading; for the exact
reading the kernel's fixed point stops where its certified error bound meets ``MetricConfig.tolerance``
(relative), while the reference brackets the root to rounding, and the panels fit the mean current
m(τ) = D(τ)/τ to within ``PANEL_TOLERANCE`` × U (checked at every call).

All inputs carry a leading batch axis ``B`` (``B = 1`` for a single environment).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env._numba import HAVE_NUMBA
from flowcov_env.caching import TimeCache
from flowcov_env.currents import CurrentField
from flowcov_env.partition import kernels
from flowcov_env.partition.cells import CellStatistics, Grid, cell_statistics
from flowcov_env.partition.metric import MetricConfig, travel_cost

FloatArray = NDArray[np.float64]

__all__ = [
    "TileLayout",
    "tile_layout",
    "default_tile_cells",
    "FastPartition",
    "partition_statistics",
    "require_at_sea",
    "PANEL_TOLERANCE",
]

#: Largest deviation (in units of the metric speed U) of a mean-current panel from the exact D(τ)/τ.
PANEL_TOLERANCE = 1e-10

#: Grid points per vessel from which the Euclidean partition uses tile bounds rather than a brute-force pass
#: (measured: tiles lose at 32² with 8 vessels, win at 64² and above; docs/benchmarks.md).
EUCLIDEAN_TILE_POINTS_PER_VESSEL = 512

_NC = kernels.PANEL_COEFFS
# samples of one panel: cos(πm / 2NC), m = 0..2NC; odd m are the Chebyshev nodes (fit), even m the checks
_ANGLES = np.pi * np.arange(2 * _NC + 1) / (2 * _NC)
_SAMPLES = np.cos(_ANGLES)[::-1].copy()  # ascending in s ∈ [−1, 1]
_NODE_INDEX = np.arange(1, 2 * _NC, 2)
_FIT = np.linalg.inv(np.vander(_SAMPLES[_NODE_INDEX], _NC, increasing=True))  # values at nodes -> coefficients
_EVAL = np.vander(_SAMPLES, _NC, increasing=True)  # coefficients -> values at every sample


@dataclass(frozen=True)
class TileLayout:
    """Grid points reordered tile by tile, and each tile's bounding box.

    Attributes:
        tile_x, tile_y: (C,) point coordinates in tile-major order, m.
        tile_start: (tiles + 1,) offsets of each tile's points.
        tile_box: (tiles, 4) (x_lo, x_hi, y_lo, y_hi) of each tile's points, m.
        tile_point: (C,) the grid point (row-major index) at each tile-major position.
        tile_radius: (tiles,) half-diagonal of each tile's box, m.
        radius: the largest half-diagonal of a tile's box, m.
    """

    tile_x: FloatArray
    tile_y: FloatArray
    tile_start: NDArray[np.int64]
    tile_box: FloatArray
    tile_point: NDArray[np.int64]
    tile_radius: FloatArray
    radius: float


def default_tile_cells(grid: Grid, n_vessels: int) -> int:
    """Tile side in grid points: half a vessel's mean cell side, within [2, 9] (the best measured for 4–32
    vessels on 32²–128² grids: smaller tiles cost more bookkeeping, larger ones more candidates).
    """
    x_min, x_max, y_min, y_max = grid.region
    cell_side = math.sqrt((x_max - x_min) * (y_max - y_min) / max(n_vessels, 1))
    spacing = max((x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y)
    return int(min(9, max(2, round(cell_side / (2.0 * spacing)))))


@functools.lru_cache(maxsize=64)
def tile_layout(grid: Grid, tile_cells: int) -> TileLayout:
    """The tiles of ``grid`` with ``tile_cells`` × ``tile_cells`` points (smaller at the far edges)."""
    points = grid.points
    xs = points[: grid.cells_x, 0]
    ys = points[:: grid.cells_x, 1]
    order, starts, boxes = [], [0], []
    for y0 in range(0, grid.cells_y, tile_cells):
        for x0 in range(0, grid.cells_x, tile_cells):
            ix = np.arange(x0, min(x0 + tile_cells, grid.cells_x))
            iy = np.arange(y0, min(y0 + tile_cells, grid.cells_y))
            order.append((iy[:, None] * grid.cells_x + ix[None, :]).ravel())
            starts.append(starts[-1] + ix.size * iy.size)
            boxes.append((xs[ix[0]], xs[ix[-1]], ys[iy[0]], ys[iy[-1]]))
    perm = np.concatenate(order)
    box = np.asarray(boxes, dtype=np.float64)
    tile_radius = 0.5 * np.hypot(box[:, 1] - box[:, 0], box[:, 3] - box[:, 2])
    radius = float(tile_radius.max())
    for array in (perm, box, tile_radius):
        array.setflags(write=False)
    return TileLayout(
        tile_x=np.ascontiguousarray(points[perm, 0]),
        tile_y=np.ascontiguousarray(points[perm, 1]),
        tile_start=np.asarray(starts, dtype=np.int64),
        tile_box=box,
        tile_point=perm.astype(np.int64),
        tile_radius=tile_radius,
        radius=radius,
    )


@dataclass(frozen=True)
class _Tables:
    """Inputs of the warped kernel that describe the current, one row per copy (see :mod:`kernels`)."""

    w0: FloatArray  # (B, 2) w(t), m/s
    panels: FloatArray  # (B, J, 2, NC) mean-current polynomial per panel
    panel_ok: NDArray[np.bool_]  # (B, J) the panel's fit passed its check
    n_panels: NDArray[np.int64]  # (B,) J
    delta: FloatArray  # (B,) Δ, s
    band_up: FloatArray  # (B, J + 1) 1/(1 − η) per band row, margin included
    band_dn: FloatArray  # (B, J + 1) 1/(1 + η) per band row
    mean_bounds: FloatArray  # (B, 2) W ≥ every ‖m̃‖ (m/s) and ≥ every ‖dm̃/dτ‖ (m/s²) over the table
    slope_tail: FloatArray  # (B, J) ≥ every ‖dm̃/dτ‖ (m/s²) on panels j, j + 1, …

    def take(self, index: NDArray[np.int64]) -> _Tables:
        return _Tables(*(getattr(self, name)[index] for name in _FIELDS))


def _bands(speed: float, w0_norm: FloatArray, eps_cum: FloatArray, bound: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Band factors 1/(1 ∓ η) per panel row and the far row (ε = bound + ‖w₀‖), with the bound margin.

    ``bound`` (B,) bounds every ‖m‖ of each copy (its own: a copy's tables never depend on the others).
    """
    bound = np.asarray(bound, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(bound < speed, speed / np.sqrt(np.maximum(speed * speed - bound * bound, 0.0)), math.inf)
    kappa = kappa[:, None]
    far = np.where(bound < speed, bound + w0_norm, math.inf)
    slack = np.maximum(speed - w0_norm, 0.0)[:, None]
    eps = np.concatenate([eps_cum, far[:, None]], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = np.where(eps > 0.0, kappa * eps / slack, 0.0)
        up = np.where(eta < 1.0, (1.0 + kernels.BOUND_MARGIN) / (1.0 - eta), math.inf)
        dn = np.where(np.isfinite(eta), (1.0 - kernels.BOUND_MARGIN) / (1.0 + eta), 0.0)
    return up, dn


class FastPartition:
    """The kernel partition of one scenario's grid, metric and current, with a cache of the panels.

    Args:
        grid: the quadrature grid.
        n_vessels: vessels per copy (sets the tile size).
        metric: the travel cost.
        current: the (uniform) current.
        speed_bound: an upper bound of ‖w‖ (m/s) over every trip that can matter (the scenario's peak
            speed); the panels' own samples raise it where they see more.
        tile_cells: tile side in points (default :func:`default_tile_cells`).

    For a current without state (deterministic), the panels depend only on the time and are cached by it,
    so copies in lockstep and later episodes share them.
    """

    def __init__(
        self,
        grid: Grid,
        n_vessels: int,
        metric: MetricConfig,
        current: CurrentField,
        speed_bound: float = math.inf,
        tile_cells: int | None = None,
        cache: TimeCache | None = None,
    ) -> None:
        self.grid, self.metric, self.current = grid, metric, current
        self.layout = tile_layout(grid, tile_cells or default_tile_cells(grid, n_vessels))
        self.warped = metric.kind == "warped"
        self.speed = float(metric.speed)
        self.speed_bound = float(speed_bound) if math.isfinite(speed_bound) else math.inf
        # D(T)/T = w(t) for a current held at its present value: the exact time is the frozen one
        self.iterate = self.warped and not metric.frozen and not current.mean_is_present
        slowest = self.speed - min(self.speed_bound, 0.999 * self.speed)
        self.delta = 2.5 * self.layout.radius / slowest
        box = self.layout
        diagonal = math.hypot(box.tile_x.max() - box.tile_x.min(), box.tile_y.max() - box.tile_y.min())
        self.n_panels = max(2, math.ceil(1.5 * diagonal / slowest / self.delta))
        self._cache = cache if cache is not None else TimeCache()  # the panels by time (shared with the StepModel)
        # Euclidean: tile bounds pay where a vessel's cell holds many points, a brute-force pass elsewhere
        self.euclidean_tiles = grid.n_cells >= EUCLIDEAN_TILE_POINTS_PER_VESSEL * max(n_vessels, 1)
        self._grid_x = np.ascontiguousarray(grid.points[:, 0])
        self._grid_y = np.ascontiguousarray(grid.points[:, 1])

    # ------------------------------------------------------------------ tables
    def tables(self, current_state: FloatArray, t: FloatArray, n_panels: int | None = None) -> _Tables:
        """The current's tables for every copy (``t`` is (B,))."""
        n_panels = self.n_panels if n_panels is None else n_panels
        batch = t.shape[0]
        if not self.warped:
            key = ("no panels", batch)
            tables = self._cache.get(key)
            if tables is None:
                tables = _Tables(
                    np.zeros((batch, 2)),
                    np.zeros((batch, 1, 2, _NC)),
                    np.zeros((batch, 1), np.bool_),
                    np.zeros(batch, np.int64),
                    np.ones(batch),
                    np.ones((batch, 1)),
                    np.ones((batch, 1)),
                    np.zeros((batch, 2)),
                    np.zeros((batch, 1)),
                )
                self._cache.put(key, tables)
            return tables
        if current_state.shape[-1] != 0:
            return self._fit(current_state, t, n_panels)
        if batch == 1:
            return self._cached(float(t[0]), n_panels)
        times, inverse = np.unique(t, return_inverse=True)
        parts = [self._cached(float(value), n_panels) for value in times]
        if len(parts) == 1:
            part = parts[0]
            return _Tables(*(np.repeat(getattr(part, f), batch, axis=0) for f in _FIELDS))
        stacked = _stack(parts)
        return _Tables(*(getattr(stacked, f)[inverse] for f in _FIELDS))

    def prefetch(self, times: FloatArray) -> None:
        """Fit and cache the tables of a stateless current at ``times`` (s) in one vectorised pass."""
        if not self.warped or self.current.state_size != 0:
            return
        times = np.asarray(times, dtype=np.float64)
        missing = [k for k, value in enumerate(times) if ("panels", float(value), self.n_panels) not in self._cache]
        if not missing or not self._cache.has_room(len(missing)):
            return
        tables = self._fit(np.zeros((len(missing), 0)), times[missing], self.n_panels)
        for row, k in enumerate(missing):
            self._cache.put(("panels", float(times[k]), self.n_panels), tables.take(np.array([row])))

    def _cached(self, t: float, n_panels: int) -> _Tables:
        return self._cache.get_or_compute(
            ("panels", t, n_panels), lambda: self._fit(np.zeros((1, 0)), np.array([t]), n_panels)
        )

    def _fit(self, current_state: FloatArray, t: FloatArray, n_panels: int) -> _Tables:
        """Fit the mean-current panels of every copy and derive the band factors; where a panel misses
        the tolerance, the copy's panels are halved (up to three times) over the same reach.
        """
        tables = self._fit_delta(current_state, t, n_panels, self.delta)
        for halving in range(1, 4):
            failed = np.flatnonzero(~tables.panel_ok.all(axis=1)) if self.iterate else np.zeros(0, np.int64)
            if not failed.size:
                break
            finer = self._fit_delta(current_state[failed], t[failed], n_panels * 2**halving, self.delta / 2**halving)
            tables = _merge(tables, finer, failed)
        return tables

    def _fit_delta(self, current_state: FloatArray, t: FloatArray, n_panels: int, step: float) -> _Tables:
        batch, speed = t.shape[0], self.speed
        current = self.current
        w0 = np.asarray(current.uniform_velocity(current_state, t), dtype=np.float64).reshape(batch, 2)
        w0_norm = np.sqrt(w0[:, 0] ** 2 + w0[:, 1] ** 2)
        bound = np.maximum(self.speed_bound, w0_norm)
        delta = np.full(batch, step)
        if not self.iterate:  # T is the frozen-current time itself: the bands are the rounding margin only
            up = np.full((batch, 1), 1.0 + kernels.BOUND_MARGIN)
            dn = np.full((batch, 1), 1.0 - kernels.BOUND_MARGIN)
            return _Tables(
                w0,
                np.zeros((batch, 1, 2, _NC)),
                np.zeros((batch, 1), np.bool_),
                np.zeros(batch, np.int64),
                delta,
                up,
                dn,
                np.stack([w0_norm, np.zeros(batch)], axis=1),
                np.zeros((batch, 1)),
            )
        centres = (np.arange(n_panels) + 1.0) * step
        durations = (centres[:, None] + step * _SAMPLES[None, :]).ravel()  # (J · (2NC + 1),)
        safe = np.where(durations > 0.0, durations, 1.0)
        flat = np.broadcast_to(safe, (batch, safe.size))
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.asarray(current.displacement(current_state, t, flat)) / safe[:, None]
        mean = np.where((durations > 0.0)[:, None], mean, w0[:, None, :]).reshape(batch, n_panels, 2 * _NC + 1, 2)
        coefficients = np.einsum("qk,bjkd->bjdq", _FIT, mean[:, :, _NODE_INDEX, :])
        fitted = np.einsum("sq,bjdq->bjsd", _EVAL, coefficients)
        error = np.abs(fitted - mean).max(axis=3).max(axis=2)  # (B, J)
        finite = np.isfinite(error)
        panel_ok = finite & (error <= PANEL_TOLERANCE * speed)
        offset = mean - w0[:, None, None, :]
        deviation = np.sqrt(offset[..., 0] ** 2 + offset[..., 1] ** 2).max(axis=2)
        step_values = np.diff(mean, axis=2)
        jumps = np.sqrt(step_values[..., 0] ** 2 + step_values[..., 1] ** 2).max(axis=2)
        eps = np.where(finite, deviation + jumps + error, math.inf)
        eps_cum = np.maximum.accumulate(eps, axis=1)
        sampled = np.where(
            np.all(finite, axis=1), np.sqrt(mean[..., 0] ** 2 + mean[..., 1] ** 2).max(axis=(1, 2)), math.inf
        )
        bound = np.maximum(bound, sampled * (1.0 + 1e-9))
        up, dn = _bands(speed, w0_norm, eps_cum, bound)
        # ‖dm̃/dτ‖ ≤ Σ_q q·|c_q| / Δ on each panel (s ∈ [−1, 1], ds/dτ = 1/Δ)
        per_dim = np.abs(coefficients[..., 1:]) @ np.arange(1.0, _NC) / step  # (B, J, 2)
        per_panel = np.sqrt(per_dim[..., 0] ** 2 + per_dim[..., 1] ** 2) * (1.0 + 1e-9)
        per_panel = np.where(np.isfinite(per_panel), per_panel, math.inf)
        tail = np.maximum.accumulate(per_panel[:, ::-1], axis=1)[:, ::-1]  # the most from panel j on
        slope = tail[:, 0]
        return _Tables(
            w0,
            np.ascontiguousarray(coefficients),
            panel_ok,
            np.full(batch, n_panels, np.int64),
            delta,
            up,
            dn,
            np.stack([bound, slope], axis=1),
            np.ascontiguousarray(tail),
        )

    # ------------------------------------------------------------------ partition
    def __call__(
        self,
        positions: FloatArray,
        density: FloatArray,
        current_state: FloatArray,
        t: float | FloatArray,
        parallel: bool = False,
    ) -> CellStatistics:
        """Statistics of B copies: positions (B, n, 2) m, density (B, C), state (B, k), t scalar or (B,) s."""
        # one array layout (C) whatever the caller's view: numba compiles a kernel once per layout
        positions = np.ascontiguousarray(positions, dtype=np.float64)
        t_arr = (
            t
            if isinstance(t, np.ndarray) and t.ndim == 1
            else np.broadcast_to(np.asarray(t, np.float64), positions.shape[:1])
        )
        tables = self.tables(current_state, t_arr)
        stats, status = self._run(positions, density, tables, parallel)
        if status.any():
            self._redo(stats, status, np.flatnonzero(status), positions, density, current_state, t_arr, parallel)
        return stats

    def _run(self, positions, density, tables, parallel):
        batch, n = positions.shape[0], positions.shape[1]
        layout, grid = self.layout, self.grid
        labels = np.empty((batch, grid.n_cells), dtype=np.int64)
        masses = np.empty((batch, n))
        centroids = np.empty((batch, n, 2))
        cell_costs = np.empty((batch, n))
        unreachable = np.empty(batch)
        status = np.empty(batch, dtype=np.int64)
        if not self.warped and self.euclidean_tiles:
            run = kernels.euclidean_tiles_parallel if parallel and batch > 1 else kernels.euclidean_tiles_serial
            run(
                positions,
                layout.tile_x,
                layout.tile_y,
                layout.tile_start,
                layout.tile_box,
                layout.tile_point,
                density,
                grid.cell_area,
                labels,
                masses,
                centroids,
                cell_costs,
                unreachable,
                status,
            )
        elif not self.warped:
            run = kernels.euclidean_parallel if parallel and batch > 1 else kernels.euclidean_serial
            run(
                positions,
                self._grid_x,
                self._grid_y,
                density,
                grid.cell_area,
                labels,
                masses,
                centroids,
                cell_costs,
                unreachable,
                status,
            )
        if not self.warped:
            return CellStatistics(
                labels=labels, masses=masses, centroids=centroids, cell_costs=cell_costs, unreachable_mass=unreachable
            ), status
        run = kernels.partition_parallel if parallel and batch > 1 else kernels.partition_serial
        run(
            positions,
            layout.tile_x,
            layout.tile_y,
            layout.tile_start,
            layout.tile_box,
            layout.tile_radius,
            layout.tile_point,
            density,
            grid.cell_area,
            self.speed,
            self.metric.tolerance,
            tables.w0,
            tables.panels,
            tables.panel_ok,
            tables.n_panels,
            tables.delta,
            tables.band_up,
            tables.band_dn,
            tables.mean_bounds,
            tables.slope_tail,
            labels,
            masses,
            centroids,
            cell_costs,
            unreachable,
            status,
        )
        return CellStatistics(
            labels=labels, masses=masses, centroids=centroids, cell_costs=cell_costs, unreachable_mass=unreachable
        ), status

    def _redo(self, stats, status, failed, positions, density, current_state, t, parallel):
        """Copies the kernel could not finish: a longer panel table, else the numpy reference (which solves
        the exact travel time by bracketing where the fixed point does not provably contract).
        """
        fields = CellStatistics.field_names()
        out_of_table = failed[(status[failed] & kernels.STATUS_OUT_OF_TABLE) != 0]
        if out_of_table.size and self.warped:
            n_panels = self.n_panels
            while out_of_table.size and n_panels < 64 * self.n_panels:
                n_panels *= 4
                tables = self._fit(current_state[out_of_table], t[out_of_table], n_panels)
                redo, again = self._run(positions[out_of_table], density[out_of_table], tables, parallel)
                done = again == 0
                for field in fields:
                    getattr(stats, field)[out_of_table[done]] = getattr(redo, field)[done]
                status[out_of_table[done]] = 0
                out_of_table = out_of_table[~done]
        failed = np.flatnonzero(status)
        if failed.size:
            redo = _reference(
                self.grid,
                positions[failed],
                density[failed],
                self.metric,
                self.current,
                current_state[failed],
                t[failed],
            )
            for field in fields:
                getattr(stats, field)[failed] = getattr(redo, field)


_FIELDS = ("w0", "panels", "panel_ok", "n_panels", "delta", "band_up", "band_dn", "mean_bounds", "slope_tail")


def _pad(array: NDArray, width: int, fill: float) -> NDArray:
    """``array`` widened along axis 1 to ``width`` with ``fill`` (the kernel never reads the padding)."""
    extra = width - array.shape[1]
    if extra <= 0:
        return array
    shape = (array.shape[0], extra) + array.shape[2:]
    return np.concatenate([array, np.full(shape, fill, dtype=array.dtype)], axis=1)


def _stack(parts: list[_Tables]) -> _Tables:
    """Tables of several copies (possibly with different panel counts) as one."""
    width = max(part.panels.shape[1] for part in parts)
    fills = {"panels": 0.0, "panel_ok": False, "band_up": math.inf, "band_dn": 0.0, "slope_tail": math.inf}
    arrays = {}
    for name in _FIELDS:
        values = [getattr(part, name) for part in parts]
        if name in fills:
            values = [_pad(v, width + (name in ("band_up", "band_dn")), fills[name]) for v in values]
        arrays[name] = np.concatenate(values)
    return _Tables(**arrays)


def _merge(tables: _Tables, finer: _Tables, rows: NDArray[np.int64]) -> _Tables:
    """``tables`` with the copies ``rows`` replaced by ``finer`` (more panels: the rest is padded)."""
    n_panels = max(tables.panels.shape[1], finer.panels.shape[1])
    # each copy reads only its own n_panels + 1 band rows and n_panels panels: padding at the end is inert
    widths = {
        "panels": (n_panels, 0.0),
        "panel_ok": (n_panels, False),
        "band_up": (n_panels + 1, math.inf),
        "band_dn": (n_panels + 1, 0.0),
        "slope_tail": (n_panels, math.inf),
    }
    out = {}
    for name in _FIELDS:
        a, b = getattr(tables, name), getattr(finer, name)
        if name in widths:
            width, fill = widths[name]
            a, b = _pad(a, width, fill), _pad(b, width, fill)
        a = a.copy()
        a[rows] = b
        out[name] = a
    return _Tables(**out)


def require_at_sea(current: CurrentField, positions: FloatArray, name: str = "positions") -> None:
    """Refuse (ValueError naming the copy and vessel) vessel ``positions`` (…, n, 2) m on the current's land.

    A vessel on land reaches nothing; the env never puts one there (starts at sea, stopped at the coast), so a
    position on land asked of the partition is a caller's error, not a free cell.
    """
    if not current.has_land:
        return
    ashore = np.asarray(current.land(positions), dtype=np.bool_)
    if ashore.any():
        index = tuple(int(i) for i in np.argwhere(ashore)[0])
        x, y = np.asarray(positions)[index]
        raise ValueError(
            f"{name}[{', '.join(map(str, index))}] = ({x:.6g}, {y:.6g}) m is on the current's land "
            f"({int(ashore.sum())} position(s) in all): the partition takes vessels at sea"
        )


def partition_statistics(
    grid: Grid,
    positions: FloatArray,
    density: FloatArray,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float | FloatArray,
    speed_bound: float = math.inf,
    tile_cells: int | None = None,
    parallel: bool = False,
    use_kernel: bool = True,
) -> CellStatistics:
    """Partition and cell statistics of B copies, as the reference ``cell_statistics(travel_cost(...))``; for the
    travel-time metric (``metric.kind == "reach"``), :func:`flowcov_env.partition.reach.reach_partition` with the
    current's land.

    Args:
        grid: the quadrature grid.
        positions: (B, n, 2) vessel positions, m.
        density: (B, C) the true φ on the grid.
        metric: the travel cost.
        current: the current; ``current_state`` (B, k) its state, ``t`` the time(s) (scalar or (B,)), s.
        speed_bound: an upper bound of ‖w‖ over every trip that can matter (m/s; the scenario's peak
            speed); inf makes the tiles prune less where the panels end.
        tile_cells: tile side in points (default :func:`default_tile_cells`).
        parallel: spread the copies over the cores.
        use_kernel: False forces the numpy reference.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(f"positions must have shape (B, n, 2) in m, got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions must be finite (m); got NaN or inf")
    batch = positions.shape[0]
    t_arr = np.broadcast_to(np.asarray(t, dtype=np.float64), (batch,))
    if not np.all(np.isfinite(t_arr)):
        raise ValueError(f"t must be finite (s), got {t}")
    if metric.kind == "reach":  # the travel time through the flow: its own search, with the current's land
        from flowcov_env.partition.reach import reach_partition

        require_at_sea(current, positions)
        land = np.asarray(current.land_mask(grid), dtype=np.bool_).reshape(grid.n_cells) if current.has_land else None
        return reach_partition(
            grid,
            positions,
            density,
            metric.speed,
            current,
            current_state,
            t_arr,
            land=land if land is not None and land.any() else None,
            config=metric.reach_config(steady=None),
            parallel=bool(parallel and batch > 1),
        )
    if not (use_kernel and HAVE_NUMBA):
        return _reference(grid, positions, density, metric, current, current_state, t_arr)
    engine = FastPartition(grid, positions.shape[1], metric, current, speed_bound, tile_cells)
    return engine(positions, density, current_state, t_arr, parallel=parallel)


def _reference(grid, positions, density, metric, current, current_state, t):
    """The numpy reference, copy by copy when the copies keep different clocks."""
    points = grid.points
    density = np.asarray(density)
    if np.all(t == t[0]):
        costs = travel_cost(positions, points, metric, current, current_state, float(t[0]))
        return cell_statistics(costs, density, points, grid.cell_area, positions)
    parts = [
        cell_statistics(
            travel_cost(positions[b], points, metric, current, current_state[b], float(t[b])),
            density[b],
            points,
            grid.cell_area,
            positions[b],
        )
        for b in range(positions.shape[0])
    ]
    return CellStatistics(*(np.stack([getattr(p, f) for p in parts]) for f in CellStatistics.field_names()))
