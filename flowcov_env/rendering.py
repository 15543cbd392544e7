"""Drawing the coverage state with matplotlib: partition, density, vessels, tracks, current, land, Voronoi edges.

:func:`draw_coverage` draws onto any axes (the evaluation's figures reuse it); :class:`CoverageRenderer`
holds one figure per environment for ``rgb_array`` and ``human`` rendering, made once and updated in place
each frame. Warped cell edges are solid, the standard (Euclidean) Voronoi edges of the same positions dashed,
as in the paper's Fig. 2 and Fig. 6.

The current: a spatially uniform w(t) is drawn as a few arrows along its direction; a spatial field w(q, t)
(``current.is_uniform`` False) as a coarse quiver of :data:`ARROWS_PER_SIDE` arrows a side (:func:`arrow_lattice`)
of w at the frame's time, their length in proportion to the speed and coloured by it with cmocean's ``speed``
map, or (:func:`draw_coverage` with ``streamlines=True``, for a steady field) as streamlines. Land (the
scenario's mask, drawn from the current's ``land(points)`` at a finer resolution where it has one,
:func:`land_image`) is solid :data:`LAND_RGB` over the cells and their edges, under the arrows and vessels.

Ocean fields use the cmocean colour maps (:func:`ocean_colormap`; Thyng et al. 2016) when the optional ``cmocean``
package is installed (the ``eval`` and ``test`` extras), and matplotlib's nearest stand-ins otherwise; nothing
imports cmocean before an ocean field is drawn.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
from matplotlib.artist import Artist
from numpy.typing import NDArray

from flowcov_env.partition import Grid, assign_cells

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.colors import Colormap
    from matplotlib.quiver import Quiver

    from flowcov_env.currents import CurrentField
    from flowcov_env.env import FlowCoverageEnv

FloatArray = NDArray[np.float64]

__all__ = [
    "ARROWS_PER_SIDE",
    "LAND_RGB",
    "draw_coverage",
    "CoverageRenderer",
    "NO_DISPLAY_WARNING",
    "display_available",
    "ocean_colormap",
    "speed_colormap",
    "arrow_lattice",
    "land_image",
    "land_rgba",
    "euclidean_labels",
    "vessel_colours",
    "cell_colours",
    "label_edges",
    "voronoi_ridges",
]

#: Arrows along the longer side of Q in a spatial current's quiver (fewer along a shorter side, same spacing).
ARROWS_PER_SIDE = 14

#: The colour of land, uint8 RGB (a sand tint, far from every cell tint and from the speed map's greens).
LAND_RGB: tuple[int, int, int] = (222, 207, 168)

#: The warning of a ``render_mode="human"`` env whose matplotlib backend opens no window (``{backend}``).
NO_DISPLAY_WARNING = (
    "render_mode='human' but there is no display: matplotlib's backend is {backend!r}, which opens no window "
    "(no DISPLAY/WAYLAND_DISPLAY, or MPLBACKEND set to a non-interactive backend), so render() shows nothing and "
    "returns None. Use render_mode='rgb_array' to get each frame as an array from render() (uint8 H×W×3), or run "
    "where there is a display (MPLBACKEND=TkAgg or QtAgg) to watch the window."
)


def _outside() -> int:
    """The ``stacklevel`` of the first frame outside this package, from the caller of this function's caller."""
    import os
    import sys

    package = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(2), 2
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep):
        frame, level = frame.f_back, level + 1
    return level


def _backend_name() -> str:
    import matplotlib

    return str(matplotlib.get_backend()).lower()


def display_available() -> bool:
    """Whether matplotlib's pyplot backend draws windows (with no display pyplot falls back to ``agg``, which
    only draws into memory; an interactive or notebook backend counts as a display).
    """
    import matplotlib.pyplot  # noqa: F401 - resolves the backend pyplot would use

    try:
        from matplotlib.backends import BackendFilter, backend_registry

        non_interactive = set(backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE))
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        non_interactive = {name.lower() for name in rcsetup.non_interactive_bk}
    return _backend_name() not in non_interactive


#: matplotlib's nearest stand-ins for the cmocean maps used here, when cmocean is not installed.
_FALLBACK_COLORMAPS = {"speed": "YlGn", "dense": "PuBu", "amp": "Reds", "deep": "YlGnBu", "balance": "RdBu_r"}

#: The speed map from this fraction up: its palest yellows vanish on the pale cell tints.
_SPEED_FLOOR = 0.3

#: A spatial current's arrow at the top speed is this many lattice spacings long (neighbours do not touch).
_ARROW_REACH = 0.9


def ocean_colormap(name: str) -> Colormap:
    """The cmocean colour map ``name`` (``"speed"``, ``"dense"``, ``"amp"``, ``"deep"`` or ``"balance"``), or
    matplotlib's stand-in for it (``YlGn``, ``PuBu``, ``Reds``, ``YlGnBu``, ``RdBu_r``) without cmocean.
    """
    from matplotlib import colormaps

    if name not in _FALLBACK_COLORMAPS:
        raise ValueError(f"unknown ocean colour map {name!r}; known: {sorted(_FALLBACK_COLORMAPS)}")
    try:
        with warnings.catch_warnings():  # cmocean 4.0 registers its maps in a way matplotlib 3.11 deprecates
            warnings.simplefilter("ignore", DeprecationWarning)
            import cmocean  # optional: imported only when an ocean field is drawn
    except ImportError:
        return colormaps[_FALLBACK_COLORMAPS[name]]
    return getattr(cmocean.cm, name)


def speed_colormap() -> Colormap:
    """The colours of current speed: :func:`ocean_colormap` ``"speed"`` from its 30 % up (0 → that colour)."""
    from matplotlib.colors import ListedColormap

    base = ocean_colormap("speed")
    return ListedColormap(base(np.linspace(_SPEED_FLOOR, 1.0, 256)), name=f"{base.name}_upper")


def arrow_lattice(
    region: tuple[float, float, float, float], per_side: int = ARROWS_PER_SIDE
) -> tuple[FloatArray, float]:
    """The midpoints (P, 2) m of a lattice over ``region`` with ``per_side`` points along its longer side and as
    many along the other as keep the spacing, and that spacing (the smaller of the two), m.
    """
    x_min, x_max, y_min, y_max = region
    width, height = x_max - x_min, y_max - y_min
    step = max(width, height) / per_side
    nx, ny = max(1, round(width / step)), max(1, round(height / step))
    xs = x_min + (np.arange(nx) + 0.5) * width / nx
    ys = y_min + (np.arange(ny) + 0.5) * height / ny
    return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2), min(width / nx, height / ny)


def land_image(
    grid: Grid, current: CurrentField, factor: int = 1, land: NDArray[np.bool_] | None = None
) -> NDArray[np.bool_] | None:
    """Land on a raster ``factor`` times finer than ``grid`` ((factor·cells_y, factor·cells_x) bool, rows from
    y_min up), or None where the grid has none.

    The grid's mask is ``land`` ((C,) bool, e.g. :attr:`flowcov_env.core.StepModel.land`) or else the
    current's ``land_mask(grid)``; the raster is the current's ``land(points)`` at its pixels' centres when the
    current has one (a coast finer than the grid's), else the grid mask repeated.
    """
    if land is None and current.has_land:
        land = np.asarray(current.land_mask(grid), dtype=np.bool_)
    if not current.has_land:
        if land is None or not np.any(land):
            return None
        image = np.asarray(land, dtype=np.bool_).reshape(grid.cells_y, grid.cells_x)
        return np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)
    rows, cols = grid.cells_y * factor, grid.cells_x * factor
    test = current.land
    x_min, x_max, y_min, y_max = grid.region
    xs = x_min + (np.arange(cols) + 0.5) * (x_max - x_min) / cols
    ys = y_min + (np.arange(rows) + 0.5) * (y_max - y_min) / rows
    return np.asarray(test(np.stack(np.meshgrid(xs, ys), axis=-1)), dtype=np.bool_).reshape(rows, cols)


def land_rgba(mask: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """RGBA uint8 of a land raster: opaque :data:`LAND_RGB` on land, transparent at sea."""
    rgba = np.zeros((*mask.shape, 4), np.uint8)
    rgba[mask] = (*LAND_RGB, 255)
    return rgba


def euclidean_labels(grid: Grid, positions: FloatArray) -> NDArray[np.int64]:
    """Standard Voronoi labels (5) of the grid points for ``positions`` (n, 2)."""
    offsets = grid.points[None, :, :] - positions[:, None, :]
    return assign_cells(np.einsum("nck,nck->nc", offsets, offsets))[0]


def _cell_edges(ax: Axes, grid: Grid, labels: NDArray[np.int64], n: int, **style: Any) -> None:
    image = labels.reshape(grid.cells_y, grid.cells_x)
    x_min, x_max, y_min, y_max = grid.region
    xs = np.linspace(x_min, x_max, grid.cells_x + 1)[:-1] + 0.5 * (x_max - x_min) / grid.cells_x
    ys = np.linspace(y_min, y_max, grid.cells_y + 1)[:-1] + 0.5 * (y_max - y_min) / grid.cells_y
    for i in range(n):
        mask = (image == i).astype(float)
        if 0.0 < mask.mean() < 1.0:
            ax.contour(xs, ys, mask, levels=[0.5], **style)


#: What :func:`draw_coverage` takes as the current: a uniform w (2,) m/s, or w at points (P, 2) m → (P, 2) m/s.
CurrentSample = FloatArray | Callable[[FloatArray], FloatArray]


def draw_coverage(
    ax: Axes,
    grid: Grid,
    density: FloatArray,
    labels: NDArray[np.int64],
    positions: FloatArray,
    headings: FloatArray | None = None,
    tracks: FloatArray | None = None,
    current: CurrentSample | None = None,
    centroids: FloatArray | None = None,
    show_standard: bool = True,
    vessel_size: float | None = None,
    land: NDArray[np.bool_] | None = None,
    streamlines: bool = False,
    current_scale: float | None = None,
) -> None:
    """Draw one coverage state.

    Args:
        density: (C,) φ at the grid points (shading).
        labels: (C,) owner per grid point (the scenario's partition; solid edges).
        positions: (n, 2) m; headings (n,) rad draw the vessels as arrowheads.
        tracks: (T, n, 2) past positions.
        current: (2,) a uniform current (m/s), drawn as a few arrows along it; or a spatial field at the drawn
            time, a function of points (P, 2) m returning w (P, 2) m/s, drawn as a quiver of
            :data:`ARROWS_PER_SIDE` arrows a side, or as streamlines (``streamlines``, for a steady field),
            coloured by speed (:func:`speed_colormap`).
        centroids: (n, 2) cell centroids (crosses).
        show_standard: dashed standard Voronoi edges of the same positions.
        land: land drawn solid over the cells: the grid's mask (C,) bool, or a raster over the region
            (rows, cols) bool, rows from y_min up (:func:`land_image`).
        streamlines: draw a spatial ``current`` as streamlines (matplotlib's streamplot) instead of arrows.
        current_scale: the speed (m/s) at the top of the colour map, its arrows 0.9 lattice spacings long
            (default: the largest drawn; pass the field's peak to compare panels).
    """
    from matplotlib import colormaps

    n = positions.shape[0]
    x_min, x_max, y_min, y_max = grid.region
    extent = (x_min, x_max, y_min, y_max)
    colours = colormaps["tab20"](np.arange(n) % 20)
    image = labels.reshape(grid.cells_y, grid.cells_x)
    rgb = np.where(image[..., None] >= 0, colours[np.clip(image, 0, None), :3], 1.0)
    shade = density.reshape(grid.cells_y, grid.cells_x)
    shade = 0.45 + 0.55 * (1.0 - (shade - shade.min()) / max(float(np.ptp(shade)), 1e-300))
    ax.imshow(rgb * shade[..., None], origin="lower", extent=extent, interpolation="nearest")
    _cell_edges(ax, grid, labels, n, colors="k", linewidths=1.0)
    if show_standard:
        _cell_edges(ax, grid, euclidean_labels(grid, positions), n, colors="k", linewidths=0.8, linestyles="dashed")
    if land is not None and np.any(land):
        raster = land.reshape(grid.cells_y, grid.cells_x) if land.ndim == 1 else land
        # over the cells and their edges (a Euclidean partition's edges cross land), under the flow and vessels
        ax.imshow(land_rgba(raster), origin="lower", extent=extent, interpolation="nearest", zorder=2.2)
    if callable(current):
        _draw_field(ax, grid, current, land, streamlines, current_scale)
    elif current is not None and np.any(current != 0):
        xs = np.linspace(x_min, x_max, 7)[1:-1]
        ys = np.linspace(y_min, y_max, 7)[1:-1]
        gx, gy = np.meshgrid(xs, ys)
        ax.quiver(
            gx,
            gy,
            np.full_like(gx, current[0]),
            np.full_like(gy, current[1]),
            color="tab:blue",
            alpha=0.6,
            angles="xy",
            width=0.004,
        )
    if tracks is not None and len(tracks) > 1:
        for i in range(n):
            ax.plot(tracks[:, i, 0], tracks[:, i, 1], "-", color=colours[i], lw=1.2, alpha=0.9, zorder=3)
            ax.plot(tracks[0, i, 0], tracks[0, i, 1], "o", mfc="none", mec=colours[i], ms=4, zorder=3)
    size = vessel_size or 0.025 * max(x_max - x_min, y_max - y_min)
    if headings is None:
        ax.plot(positions[:, 0], positions[:, 1], "o", color="k", ms=5, zorder=5)
    else:
        for i in range(n):
            c, s = np.cos(headings[i]), np.sin(headings[i])
            body = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.3, 0.0], [-0.6, -0.5]]) * size
            rotated = body @ np.array([[c, s], [-s, c]]) + positions[i]
            ax.fill(rotated[:, 0], rotated[:, 1], facecolor=colours[i], edgecolor="k", lw=0.8, zorder=5)
    if centroids is not None:
        ax.plot(centroids[:, 0], centroids[:, 1], "x", color="k", ms=5, mew=1.2, zorder=6)
    ax.set_xlim(x_min, x_max)
    ax.set_ylim(y_min, y_max)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_field(
    ax: Axes,
    grid: Grid,
    velocity: Callable[[FloatArray], FloatArray],
    land: NDArray[np.bool_] | None,
    streamlines: bool,
    scale: float | None,
) -> None:
    """A spatial current on ``ax``: arrows at :func:`arrow_lattice`'s points or streamlines on a 48-a-side
    mesh, coloured by speed; none on land (``land`` as in :func:`draw_coverage`).
    """
    from matplotlib.colors import Normalize

    region = grid.region
    x_min, x_max, y_min, y_max = region
    if streamlines:
        # streamplot needs an evenly spaced mesh; 48 a side resolves a gyre or a vortex core at no cost
        xs, ys = np.linspace(x_min, x_max, 48), np.linspace(y_min, y_max, 48)
        points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    else:
        points, spacing = arrow_lattice(region)
    w = np.asarray(velocity(points), dtype=np.float64).reshape(-1, 2)
    ashore = _land_at(land, grid, points) | ~np.all(np.isfinite(w), axis=-1)
    speed = np.hypot(w[:, 0], w[:, 1])
    peak = scale if scale is not None and np.isfinite(scale) and scale > 0 else float(np.max(speed[~ashore], initial=0))
    norm = Normalize(0.0, peak if peak > 0 else 1.0)
    if streamlines:
        shape = (len(ys), len(xs))
        u, v, c = (np.ma.masked_array(a.reshape(shape), ashore.reshape(shape)) for a in (w[:, 0], w[:, 1], speed))
        ax.streamplot(
            xs, ys, u, v, color=c, cmap=speed_colormap(), norm=norm, density=1.1, linewidth=0.9, arrowsize=0.8,
            zorder=2.4,
        )  # fmt: skip
        return
    keep = ~ashore
    if not keep.any():
        return
    ax.quiver(
        points[keep, 0],
        points[keep, 1],
        w[keep, 0],
        w[keep, 1],
        speed[keep],
        cmap=speed_colormap(),
        norm=norm,
        angles="xy",
        scale_units="xy",
        scale=norm.vmax / (_ARROW_REACH * spacing),
        width=0.0035,
        minlength=0.0,  # a still point draws nothing, not a dot
        zorder=2.4,
    )


def _land_at(land: NDArray[np.bool_] | None, grid: Grid, points: FloatArray) -> NDArray[np.bool_]:
    """Whether each of ``points`` (P, 2) m falls on a land pixel of ``land`` (as in :func:`draw_coverage`)."""
    if land is None:
        return np.zeros(len(points), dtype=np.bool_)
    raster = land.reshape(grid.cells_y, grid.cells_x) if land.ndim == 1 else land
    rows, cols = raster.shape
    x_min, x_max, y_min, y_max = grid.region
    col = np.clip(((points[:, 0] - x_min) / (x_max - x_min) * cols).astype(np.intp), 0, cols - 1)
    row = np.clip(((points[:, 1] - y_min) / (y_max - y_min) * rows).astype(np.intp), 0, rows - 1)
    return raster[row, col]


def vessel_colours(n: int) -> FloatArray:
    """RGB (n, 3) of each vessel: tab10's ten hues, then tab20's ten light ones, cycling."""
    from matplotlib import colormaps

    tab20 = np.asarray(colormaps["tab20"].colors)[:, :3]
    order = np.concatenate([np.arange(0, 20, 2), np.arange(1, 20, 2)])
    return tab20[order[np.arange(n) % 20]]


def cell_colours(n: int) -> FloatArray:
    """RGB (n, 3) tints of the cells: each vessel's colour taken halfway to white."""
    return 0.5 + 0.5 * vessel_colours(n)


def label_edges(grid: Grid, labels: NDArray[np.int64]) -> FloatArray:
    """The cell edges (k, 2, 2) m by marching squares on the grid points' owners: through the midpoints
    between differently owned neighbours, a straight cut where a square of four points holds two owners,
    spokes to its centre where it holds three or four (the contours of the paper's figures, one line per edge).
    """
    image = labels.reshape(grid.cells_y, grid.cells_x)
    x_min, x_max, y_min, y_max = grid.region
    hx, hy = (x_max - x_min) / grid.cells_x, (y_max - y_min) / grid.cells_y
    a, b, c, d = image[:-1, :-1], image[:-1, 1:], image[1:, 1:], image[1:, :-1]
    differ = np.stack([a != b, b != c, d != c, a != d], axis=-1)  # bottom, right, top, left sides
    count = differ.sum(axis=-1)
    side_x, side_y = np.array([1.0, 2.0, 1.0, 0.0]), np.array([0.0, 1.0, 2.0, 1.0])

    def point(rows: NDArray[np.intp], cols: NDArray[np.intp], ox: FloatArray, oy: FloatArray) -> FloatArray:
        return np.stack([x_min + (cols + 0.5 + 0.5 * ox) * hx, y_min + (rows + 0.5 + 0.5 * oy) * hy], axis=-1)

    rows, cols = np.nonzero(count == 2)
    sides = differ[rows, cols]
    first, second = np.argmax(sides, axis=1), 3 - np.argmax(sides[:, ::-1], axis=1)
    cuts = np.stack(
        [point(rows, cols, side_x[first], side_y[first]), point(rows, cols, side_x[second], side_y[second])], axis=1
    )
    rows, cols, side = np.nonzero(differ & (count >= 3)[..., None])
    centre = np.ones(len(rows))
    spokes = np.stack([point(rows, cols, side_x[side], side_y[side]), point(rows, cols, centre, centre)], axis=1)
    return np.concatenate([cuts, spokes]).reshape(-1, 2, 2)


class _Upsampler:
    """Bilinear weights of a ``factor``-times finer image of the grid, shared by every frame.

    The fine labels are, per fine pixel, the owner whose corners of the surrounding square of grid points
    weigh most (the argmax of the bilinearly interpolated one-hot owners, whose 0.5 level set runs within
    a fine pixel or so of the cut :func:`label_edges` draws); the fine pixels next to each grid point keep
    its owner.
    """

    def __init__(self, cells_y: int, cells_x: int, factor: int) -> None:
        def axis(cells: int) -> tuple[NDArray[np.intp], FloatArray]:
            u = (np.arange(cells * factor) + 0.5) / factor - 0.5
            low = np.clip(np.floor(u).astype(np.intp), 0, cells - 2)
            return low, np.clip(u - low, 0.0, 1.0)

        self.rows, ty = axis(cells_y)
        self.cols, tx = axis(cells_x)
        wy, wx = np.stack([1.0 - ty, ty]), np.stack([1.0 - tx, tx])
        # the corners of each fine pixel's square, (row, column) offsets 00, 01, 10, 11
        self.weights = [np.outer(wy[r], wx[c]) for r in (0, 1) for c in (0, 1)]

    def corners(self, image: NDArray[Any]) -> list[NDArray[Any]]:
        return [image[np.ix_(self.rows + r, self.cols + c)] for r in (0, 1) for c in (0, 1)]

    def interpolate(self, image: FloatArray) -> FloatArray:
        corners = self.corners(image)
        return sum((w * c for w, c in zip(self.weights[1:], corners[1:], strict=True)), self.weights[0] * corners[0])

    def labels(self, image: NDArray[np.int64]) -> NDArray[np.int64]:
        corners = self.corners(image)
        fine = corners[0].copy()
        mixed = (corners[1] != fine) | (corners[2] != fine) | (corners[3] != fine)
        if mixed.any():
            owners = [c[mixed] for c in corners]
            weights = [w[mixed] for w in self.weights]
            best, best_score = owners[0], np.full(len(owners[0]), -1.0)
            for owner in owners:  # ties go to the first corner
                score = sum(w * (other == owner) for w, other in zip(weights, owners, strict=True))
                better = score > best_score
                best, best_score = np.where(better, owner, best), np.where(better, score, best_score)
            fine[mixed] = best
        return fine


class _RegionRaster(Artist):
    """An RGBA raster (rows from y_min up) over the axes' data limits, resized to the axes' pixels by
    nearest neighbour in numpy and blended unscaled: no resampling nor colour mapping by matplotlib.

    A ``static`` raster (land: set once) keeps its resized pixels between frames, cut to the box of its
    non-transparent ones, so a frame blends only that box.
    """

    def __init__(self, rgba: NDArray[np.uint8], static: bool = False) -> None:
        super().__init__()
        self._rgba = rgba
        self._static = static
        self._key: tuple[int, ...] | None = None
        self._take: NDArray[np.intp] = np.zeros(0, np.intp)
        self._placed: tuple[int, int, NDArray[np.uint8] | None] | None = None

    def set_data(self, rgba: NDArray[np.uint8]) -> None:
        self._rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
        self._placed = None
        self.stale = True

    def _pixels(self, width: int, height: int) -> tuple[int, int, NDArray[np.uint8] | None]:
        """(column offset, row offset, pixels) to blend at the axes' lower left corner (None: nothing)."""
        if self._placed is not None:
            return self._placed
        pixels = self._rgba.view(np.uint32).reshape(-1).take(self._take).view(np.uint8).reshape(height, width, 4)
        if not self._static:
            return 0, 0, pixels
        rows, cols = np.nonzero(pixels[..., 3].any(axis=1))[0], np.nonzero(pixels[..., 3].any(axis=0))[0]
        if rows.size == 0:
            self._placed = (0, 0, None)
        else:
            crop = pixels[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
            self._placed = (int(cols[0]), int(rows[0]), np.ascontiguousarray(crop))
        return self._placed

    def draw(self, renderer: Any) -> None:
        if not self.get_visible() or self.axes is None:
            return
        ax = self.axes
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        (left, bottom), (right, top) = np.rint(ax.transData.transform([(x0, y0), (x1, y1)])).astype(int)
        width, height = right - left, top - bottom
        rows, cols = self._rgba.shape[:2]
        if width <= 0 or height <= 0:
            return
        key = (width, height, rows, cols)
        if key != self._key:
            x = ((np.arange(width) + 0.5) * cols / width).astype(np.intp)
            y = ((np.arange(height) + 0.5) * rows / height).astype(np.intp)  # Agg takes the bottom row first
            self._take = (y[:, None] * cols + x[None, :]).ravel()
            self._key = key
            self._placed = None
        column, row, pixels = self._pixels(width, height)
        if pixels is not None:
            gc = renderer.new_gc()
            gc.set_clip_rectangle(ax.bbox)
            renderer.draw_image(gc, left + column, bottom + row, pixels)
            gc.restore()
        self.stale = False


def _clip(
    vertices: list[FloatArray], tags: list[int], normal: FloatArray, offset: float, tag: int
) -> tuple[list[FloatArray], list[int]]:
    """Sutherland–Hodgman: the part of a convex polygon with normal·q ≤ offset; ``tags[m]`` names the
    edge from vertex m to m + 1 (the new edge along the line gets ``tag``).
    """
    out: list[FloatArray] = []
    out_tags: list[int] = []
    m = len(vertices)
    for j in range(m):
        start, end = vertices[j], vertices[(j + 1) % m]
        f_start = float(normal @ start) - offset
        f_end = float(normal @ end) - offset
        if f_start <= 0.0:
            out.append(start)
            out_tags.append(tags[j])
            if f_end > 0.0:
                out.append(start + (end - start) * (f_start / (f_start - f_end)))
                out_tags.append(tag)
        elif f_end <= 0.0:
            out.append(start + (end - start) * (f_start / (f_start - f_end)))
            out_tags.append(tags[j])
    return out, out_tags


def voronoi_ridges(region: tuple[float, float, float, float], positions: FloatArray) -> FloatArray:
    """The standard Voronoi edges (k, 2, 2) m of ``positions`` (n, 2) within ``region``, exact: each cell is
    the box clipped by the bisectors of its neighbours, nearest first (ties go to the lower index).
    """
    x_min, x_max, y_min, y_max = region
    box = [
        np.array(corner, dtype=np.float64)
        for corner in ((x_min, y_min), (x_max, y_min), (x_max, y_max), (x_min, y_max))
    ]
    ridges: list[FloatArray] = []
    for i, p in enumerate(positions):
        vertices, tags = list(box), [-1] * 4
        distances = np.hypot(*(positions - p).T)
        for k in np.argsort(distances, kind="stable"):
            if not vertices or 0.5 * distances[k] > max(float(np.hypot(*(v - p))) for v in vertices):
                break
            if k == i:
                continue
            if distances[k] == 0.0:
                if k < i:
                    vertices = []
                continue
            q = positions[k]
            vertices, tags = _clip(vertices, tags, q - p, 0.5 * float(q @ q - p @ p), int(k))
        for j, k in enumerate(tags):
            if k > i:
                segment = np.array([vertices[j], vertices[(j + 1) % len(vertices)]])
                if np.any(segment[0] != segment[1]):
                    ridges.append(segment)
    return np.array(ridges).reshape(-1, 2, 2)


#: Shading of the partition image: φ's range in this many levels, the highest covered to this opacity by
#: the deepest blue of matplotlib's "Blues".
_LEVELS = 128
_SHADE_MAX = 0.6


def _shaded_table(colours: FloatArray, deep: FloatArray, opacity: float, levels: int) -> NDArray[np.uint8]:
    """RGBA (k, levels, 4) uint8: each of ``colours`` (k, 3) under ``deep`` at opacities 0 … ``opacity``."""
    alpha = np.linspace(0.0, opacity, levels)[None, :, None]
    table = np.full((len(colours), levels, 4), 255, np.uint8)
    table[..., :3] = np.rint(255.0 * (colours[:, None, :] * (1.0 - alpha) + deep * alpha))
    return table


def _broken(segments: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The x and y of ``segments`` (k, 2, 2) as one line broken by NaNs (one path, drawn far faster than k)."""
    points = np.concatenate([segments, np.full((len(segments), 1, 2), np.nan)], axis=1).reshape(-1, 2)
    return points[:, 0], points[:, 1]


class CoverageRenderer:
    """One matplotlib figure bound to an environment; ``draw()`` returns an RGB frame (uint8 H×W×3).

    The figure, its layout and its artists are made once and each frame sets their data. For arrays the
    static parts (axes, ticks, labels) are drawn once; each frame restores them and draws the changing
    artists over them with Agg. A window (``interactive``) is redrawn whole and paced at the env's
    ``render_fps``. A frame shows the partition (each cell a tint of its vessel's colour, white where no
    vessel reaches), φ as deep-blue shading, the warped cell edges (solid), the standard Voronoi edges of the
    same positions (dashed), land (solid :data:`LAND_RGB`, over the cells), the current, the last
    ``track_length`` positions (a circle at the oldest), the vessels as arrowheads along their headings, the
    cell centroids (crosses), and the time, H/H_ref and |w| above.

    The current: a uniform w(t) as 5 × 5 arrows of one length along its direction (|w| in the title); a spatial
    field w(q, t) as one quiver at :func:`arrow_lattice`'s points off land (``arrow_points``), w at the frame's
    time, updated each frame, each arrow's length in proportion to its speed (the field's peak over an episode,
    ``current.max_speed``, 0.9 spacings long) and coloured by it (:func:`speed_colormap`; the largest in the title).
    Land is one static raster, made once.

    Attributes:
        axes: the one axes.
        arrows: the current's quiver (a uniform current's: unit vectors; a spatial one's: w in m/s at
            ``arrow_points``).
        arrow_points: (P, 2) m, where a spatial current's arrows stand (None for a uniform current).
        land: the land raster, (factor·cells_y, factor·cells_x) bool, rows from y_min up (None without land).
        factor: fine pixels per grid point along each axis of the partition image.
        fine_labels: the last frame's owners of the fine pixels, (factor·cells_y, factor·cells_x), rows
            from y_min up (−1: unreachable).
        cell_table: the fixed colour table of the partition image, RGBA (n + 1, levels, 4) uint8: row 0 for
            unreachable points (white), row i + 1 for cell i, from no shading to that of the highest φ.
        colours: (n, 3) RGB of each vessel.
    """

    def __init__(
        self,
        env: FlowCoverageEnv,
        interactive: bool = False,
        size_inches: float = 6.0,
        dpi: int = 100,
        track_length: int = 60,
    ) -> None:
        from matplotlib import colormaps
        from matplotlib.collections import LineCollection, PolyCollection

        if not interactive:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._figure = Figure(figsize=(size_inches, size_inches), dpi=dpi)
            FigureCanvasAgg(self._figure)
        else:
            import matplotlib.pyplot as plt

            self._figure = plt.figure(figsize=(size_inches, size_inches), dpi=dpi)
        self._env = env
        self._interactive = interactive
        #: whether frames reach a window: ``interactive`` and matplotlib's backend opens windows
        self.shows_window = interactive and display_available()
        if interactive and not self.shows_window:
            warnings.warn(NO_DISPLAY_WARNING.format(backend=_backend_name()), UserWarning, stacklevel=_outside())
        self._track_length = track_length
        self._background: Any = None
        grid = env.grid
        n = len(env.possible_agents)
        x_min, x_max, y_min, y_max = grid.region
        span = max(x_max - x_min, y_max - y_min)
        self.colours = vessel_colours(n)
        self.factor = int(np.clip(-(-256 // max(grid.cells_x, grid.cells_y)), 1, 8))
        self._upsampler = _Upsampler(grid.cells_y, grid.cells_x, self.factor)
        deep = np.asarray(colormaps["Blues"](1.0))[:3]
        self.cell_table = _shaded_table(np.vstack([np.ones((1, 3)), cell_colours(n)]), deep, _SHADE_MAX, _LEVELS)
        self.fine_labels = np.full((grid.cells_y * self.factor, grid.cells_x * self.factor), -1, np.int64)

        ax = self.axes = self._figure.add_subplot(1, 1, 1)
        self._raster = _RegionRaster(np.full((*self.fine_labels.shape, 4), 255, np.uint8))
        self._raster.set_zorder(0)
        ax.add_artist(self._raster)
        (self._edges,) = ax.plot([], [], "-", color="k", lw=1.0, zorder=2)
        (self._standard,) = ax.plot([], [], "--", color="k", lw=0.8, zorder=2)
        current = env.config.current
        self.land = land_image(grid, current, self.factor, land=env.simulation.model.land)
        self._land: _RegionRaster | None = None
        if self.land is not None:
            self._land = _RegionRaster(land_rgba(self.land), static=True)
            self._land.set_zorder(2.5)  # over the cells and their edges, under the current and the vessels
            ax.add_artist(self._land)
        self._spatial = not current.is_uniform
        self.arrow_points: FloatArray | None = None
        self.arrows: Quiver
        if self._spatial:
            self.arrows = self._field_arrows(env, self.land)
        else:
            xs = np.linspace(x_min, x_max, 7)[1:-1]
            ys = np.linspace(y_min, y_max, 7)[1:-1]
            gx, gy = np.meshgrid(xs, ys)
            self.arrows = ax.quiver(
                gx,
                gy,
                np.ones_like(gx),
                np.zeros_like(gy),
                angles="xy",
                scale_units="xy",
                scale=18.0 / span,
                width=0.004,
                color="white",
                edgecolor=deep,
                linewidth=0.6,
                alpha=0.85,
                zorder=3,
            )
        self._track_halo = LineCollection([], colors="white", linewidths=2.6, alpha=0.7, zorder=3.5)
        self._tracks = LineCollection([], colors=self.colours, linewidths=1.2, zorder=3.6)
        self._starts = ax.scatter(
            np.zeros(n), np.zeros(n), s=16, facecolors="none", edgecolors=self.colours, linewidths=1.0, zorder=3.7
        )
        self._vessel_shape = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.3, 0.0], [-0.6, -0.5]]) * 0.025 * span
        self._vessels = PolyCollection([], facecolors=self.colours, edgecolors="k", linewidths=0.8, zorder=5)
        for collection in (self._track_halo, self._tracks, self._vessels):
            ax.add_collection(collection, autolim=False)
        (self._centroids,) = ax.plot([], [], "x", color="k", ms=5, mew=1.2, zorder=6)
        self._title = ax.set_title("t = 0.0 s   H/H_ref = 0.0000   |w| = 0.00 m/s", fontsize=9)
        ax.set_xlim(x_min, x_max)
        ax.set_ylim(y_min, y_max)
        ax.set_autoscale_on(False)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        self._figure.tight_layout()
        # drawn over the static background in the axes' order (by zorder), so a frame is what a full draw makes
        changing = [
            self._raster,
            self._edges,
            self._standard,
            *([self._land] if self._land is not None else []),
            self.arrows,
            self._track_halo,
            self._tracks,
            self._starts,
            self._vessels,
            self._centroids,
            *ax.spines.values(),  # over the raster's border
        ]
        self._dynamic: list[Artist] = [*sorted(changing, key=lambda artist: artist.get_zorder()), self._title]
        if not interactive:
            for artist in self._dynamic:
                artist.set_animated(True)

    def _field_arrows(self, env: FlowCoverageEnv, land: NDArray[np.bool_] | None) -> Quiver:
        """The quiver of a spatial current: :func:`arrow_lattice`'s points off land, colour and length by speed."""
        from matplotlib.colors import Normalize

        grid = env.grid
        points, spacing = arrow_lattice(grid.region)
        if land is not None:
            at_sea = ~_land_at(land, grid, points)
            points = points[at_sea] if at_sea.any() else points  # no arrows on land (w = 0 there)
        self.arrow_points = points
        peak = float(env.config.current.max_speed(env.config.episode_duration))
        peak = peak if np.isfinite(peak) and peak > 0.0 else 1.0  # a bound the field keeps: one scale per episode
        zeros = np.zeros(len(points))
        return self.axes.quiver(
            points[:, 0],
            points[:, 1],
            zeros,
            zeros,
            zeros,
            cmap=speed_colormap(),
            norm=Normalize(0.0, peak),
            angles="xy",
            scale_units="xy",
            scale=peak / (_ARROW_REACH * spacing),
            width=0.0035,
            minlength=0.0,  # a still point draws nothing, not a dot
            zorder=3,
        )

    def _update(self) -> None:
        """Set every changing artist's data from the env."""
        env = self._env
        grid = env.grid
        eta, _ = env.vessel_states
        positions = eta[:, :2]
        stats = env.partition_statistics()
        labels = stats.labels
        shape = (grid.cells_y, grid.cells_x)
        self.fine_labels = self._upsampler.labels(labels.reshape(shape))
        density = env.density_grid
        low, high = float(density.min()), float(density.max())
        level = self._upsampler.interpolate(density.reshape(shape)) - low
        level *= (_LEVELS - 1) / (high - low) if high > low else 0.0
        index = (self.fine_labels + 1) * _LEVELS + np.rint(level).astype(np.intp)
        self._raster.set_data(
            self.cell_table.view(np.uint32).reshape(-1).take(index).view(np.uint8).reshape(*index.shape, 4)
        )
        self._edges.set_data(*_broken(label_edges(grid, labels)))
        self._standard.set_data(*_broken(voronoi_ridges(grid.region, positions)))
        if self._spatial:
            w = env.current(self.arrow_points)
            speeds = np.hypot(w[:, 0], w[:, 1])
            self.arrows.set_UVC(w[:, 0], w[:, 1], speeds)  # non-finite samples (beyond gridded data) are masked
            finite = speeds[np.isfinite(speeds)]
            speed = float(finite.max()) if finite.size else 0.0
            current_text = f"max |w| = {speed:.2f} m/s"
        else:
            w = env.current(np.zeros((1, 2)))[0]
            speed = float(np.hypot(*w))
            self.arrows.set_visible(speed > 0.0)
            if speed > 0.0:
                self.arrows.set_UVC(w[0] / speed, w[1] / speed)
            current_text = f"|w| = {speed:.2f} m/s"
        tracks = env.recent_tracks(self._track_length - 1)
        shown = len(tracks) > 1
        for artist in (self._track_halo, self._tracks, self._starts):
            artist.set_visible(shown)
        if shown:
            lines = list(np.swapaxes(tracks, 0, 1))
            self._track_halo.set_segments(lines)
            self._tracks.set_segments(lines)
            self._starts.set_offsets(tracks[0])
        c, s = np.cos(eta[:, 2]), np.sin(eta[:, 2])
        rotation = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], axis=1)
        self._vessels.set_verts(np.einsum("vk,nkl->nvl", self._vessel_shape, rotation) + positions[:, None, :])
        self._centroids.set_data(stats.centroids[:, 0], stats.centroids[:, 1])
        self._title.set_text(
            f"t = {env.time:.1f} s   H/H_ref = {float(stats.total_cost) / env.cost_reference:.4f}   {current_text}"
        )

    def draw(self) -> NDArray[np.uint8]:
        self._update()
        canvas = self._figure.canvas
        if self._interactive:
            canvas.draw()
        else:
            if self._background is None:
                canvas.draw()
                self._background = canvas.copy_from_bbox(self._figure.bbox)
            canvas.restore_region(self._background)
            renderer = canvas.get_renderer()
            for artist in self._dynamic:
                artist.draw(renderer)
        frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if self.shows_window:  # no window without a display: nothing to show nor to pace
            import matplotlib.pyplot as plt

            if plt.fignum_exists(self._figure.number):
                plt.show(block=False)
                canvas.start_event_loop(1.0 / self._env.metadata["render_fps"])
        return frame

    def close(self) -> None:
        """Close the window (``interactive``) and drop the frame cache."""
        if self._interactive:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._background = None


del matplotlib
