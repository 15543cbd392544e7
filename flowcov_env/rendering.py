"""Drawing the coverage state with matplotlib: partition, density, vessels, tracks, current, Voronoi edges.

:func:`draw_coverage` draws onto any axes (the evaluation's figures reuse it); :class:`CoverageRenderer`
holds one figure per environment for ``rgb_array`` and ``human`` rendering. Warped cell edges are solid,
the standard (Euclidean) Voronoi edges of the same positions dashed, as in the paper's Fig. 2 and Fig. 6.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
from numpy.typing import NDArray

from flowcov_env.partition import Grid, assign_cells

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from flowcov_env.env import FlowCoverageEnv

FloatArray = NDArray[np.float64]

__all__ = ["draw_coverage", "CoverageRenderer", "euclidean_labels"]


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


def draw_coverage(
    ax: Axes,
    grid: Grid,
    density: FloatArray,
    labels: NDArray[np.int64],
    positions: FloatArray,
    headings: FloatArray | None = None,
    tracks: FloatArray | None = None,
    current: FloatArray | None = None,
    centroids: FloatArray | None = None,
    show_standard: bool = True,
    vessel_size: float | None = None,
) -> None:
    """Draw one coverage state.

    Args:
        density: (C,) φ at the grid points (shading).
        labels: (C,) owner per grid point (the scenario's partition; solid edges).
        positions: (n, 2) m; headings (n,) rad draw the vessels as arrowheads.
        tracks: (T, n, 2) past positions.
        current: (2,) a uniform current (m/s), drawn as arrows.
        centroids: (n, 2) cell centroids (crosses).
        show_standard: dashed standard Voronoi edges of the same positions.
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
    if tracks is not None and len(tracks) > 1:
        for i in range(n):
            ax.plot(tracks[:, i, 0], tracks[:, i, 1], "-", color=colours[i], lw=1.2, alpha=0.9)
            ax.plot(tracks[0, i, 0], tracks[0, i, 1], "o", mfc="none", mec=colours[i], ms=4)
    size = vessel_size or 0.025 * max(x_max - x_min, y_max - y_min)
    if headings is None:
        ax.plot(positions[:, 0], positions[:, 1], "o", color="k", ms=5)
    else:
        for i in range(n):
            c, s = np.cos(headings[i]), np.sin(headings[i])
            body = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.3, 0.0], [-0.6, -0.5]]) * size
            rotated = body @ np.array([[c, s], [-s, c]]) + positions[i]
            ax.fill(rotated[:, 0], rotated[:, 1], facecolor=colours[i], edgecolor="k", lw=0.8, zorder=5)
    if centroids is not None:
        ax.plot(centroids[:, 0], centroids[:, 1], "x", color="k", ms=5, mew=1.2, zorder=6)
    if current is not None and np.any(current != 0):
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
    ax.set_xlim(x_min, x_max)
    ax.set_ylim(y_min, y_max)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


class CoverageRenderer:
    """One matplotlib figure bound to an environment; ``draw()`` returns an RGB frame (uint8 H×W×3)."""

    def __init__(
        self,
        env: FlowCoverageEnv,
        interactive: bool = False,
        size_inches: float = 6.0,
        dpi: int = 100,
        track_length: int = 60,
    ) -> None:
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
        self._track_length = track_length

    def draw(self) -> NDArray[np.uint8]:
        env = self._env
        fig = self._figure
        fig.clear()
        ax = fig.add_subplot(1, 1, 1)
        eta, _ = env.vessel_states
        stats = env.partition_statistics()
        w = env.current(np.zeros((1, 2)))[0]
        draw_coverage(
            ax,
            env.grid,
            env.density_grid,
            stats.labels,
            eta[:, :2],
            eta[:, 2],
            env.tracks[-self._track_length :],
            w,
            stats.centroids,
        )
        ax.set_title(
            f"t = {env.time:.1f} s   H/H_ref = {float(stats.total_cost) / env.cost_reference:.4f}   "
            f"|w| = {np.hypot(*w):.2f} m/s",
            fontsize=9,
        )
        fig.tight_layout()
        fig.canvas.draw()
        frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        if self._interactive:
            import matplotlib.pyplot as plt

            plt.pause(1.0 / env.metadata["render_fps"])
        return frame

    def close(self) -> None:
        if self._interactive:
            import matplotlib.pyplot as plt

            plt.close(self._figure)


del matplotlib
