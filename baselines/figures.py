"""The paper's figures (Figs. 2, 4–8), H(t)/H_CVT for every policy, Θ̂(t) and the episode animation.

All from :class:`baselines.episodes.EpisodeRecord` s of one seed; the paper's controller's record
(``policy == "adaptive"``, recorded with ``full=True``) drives the per-vessel figures. Partitions are
drawn by :func:`flowcov_env.rendering.draw_coverage` (warped edges solid, standard Voronoi dashed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.backstepping import THETA_NAMES
from flowcov_env.partition import Grid
from flowcov_env.rendering import draw_coverage

FloatArray = NDArray[np.float64]

__all__ = ["write_all"]


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write and return the figure's path."""
    fig.tight_layout()
    fig.savefig(path)
    return path


def _grid(full: dict[str, Any]) -> Grid:
    cells_x, cells_y = full["grid_shape"]
    return Grid(tuple(full["region"]), cells_x, cells_y)


def _vessel_lines(ax: Any, times: FloatArray, values: FloatArray, label: str) -> None:
    from matplotlib import colormaps

    colours = colormaps["tab20"](np.arange(values.shape[1]) % 20)
    for i in range(values.shape[1]):
        ax.plot(times, values[:, i], color=colours[i], lw=1.0, label=f"{i}")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)


def write_all(
    records: list[Any], reference_times: FloatArray, reference_costs: FloatArray, out: Path, animation: bool = True
) -> list[Path]:
    """Write every figure for one seed's records; returns the files written."""
    written: list[Path] = []
    main = next((r for r in records if r.policy == "adaptive" and r.full), None)
    if main is None:
        main = next((r for r in records if r.full), None)
    written.append(_cost_ratio(records, reference_times, reference_costs, out))
    if main is None:
        return written
    full, grid, times = main.full, _grid(main.full), main.times
    written.append(_fig2(main, grid, out))
    written.append(_fig4(main, grid, out))
    written.append(_fig5(main, out))
    written.append(_fig6(main, grid, out))
    written.append(_fig7(main, out))
    written.append(_fig8(main, out))
    if main.theta_hat is not None:
        written.append(_theta(main, out))
    if animation and full.get("snapshots"):
        written.append(_animation(main, grid, out))
    del times
    return written


def _cost_ratio(records: list[Any], reference_times: FloatArray, reference_costs: FloatArray, out: Path) -> Path:
    fig = _figure(7.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    for r in records:
        ratio = r.cost / np.interp(r.times, reference_times, reference_costs)
        ax.plot(r.times, ratio, lw=1.4, label=r.policy)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(1.05, color="k", lw=0.6, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("H(t) / H_CVT(t)")
    ax.set_title(f"coverage cost relative to the best CVT, seed {records[0].seed}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, out / "cost_ratio.png")


def _fig2(record: Any, grid: Grid, out: Path) -> Path:
    full = record.full
    fig = _figure(10.0, 5.0)
    for index, (labels, positions, time, current) in enumerate(
        (
            (full["first_labels"], full["tracks"][0], record.times[0], record.current[0]),
            (full["final_labels"], full["tracks"][-1], record.times[-1], record.current[-1]),
        )
    ):
        ax = fig.add_subplot(1, 2, index + 1)
        draw_coverage(ax, grid, full["density_grid"], labels, positions, current=current, show_standard=True)
        ax.set_title(
            f"t = {time:.0f} s, w = ({current[0]:.2f}, {current[1]:.2f}) m/s\n"
            "warped cells solid, standard Voronoi dashed",
            fontsize=9,
        )
    fig.suptitle("Fig. 2: standard vs flow-warped partition of the same positions")
    return _save(fig, out / "fig2_partitions.png")


def _fig4(record: Any, grid: Grid, out: Path) -> Path:
    full = record.full
    truth = full["density_grid"].reshape(grid.cells_y, grid.cells_x)
    extent = grid.region
    fig = _figure(13.0, 4.2)
    if "estimated_density" in full:
        estimates = full["estimated_density"]  # (n, C)
        own = full["final_labels"]
        assembled = np.take_along_axis(estimates, np.clip(own, 0, None)[None, :], axis=0)[0]  # each cell its owner's φ̂
        panels = [
            (truth, "true φ"),
            (assembled.reshape(truth.shape), "estimated φ̂_i, each on its own cell"),
            (
                100 * np.abs(estimates - full["density_grid"]).max(axis=0).reshape(truth.shape) / truth.max(),
                "max_i |φ̂_i − φ| / max φ (%)",
            ),
        ]
    else:
        panels = [(truth, "true φ (this policy keeps no estimate)")]
    for index, (image, title) in enumerate(panels):
        ax = fig.add_subplot(1, 3, index + 1)
        shown = ax.imshow(image, origin="lower", extent=extent, cmap="viridis")
        fig.colorbar(shown, ax=ax, shrink=0.8)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x (m)")
    fig.suptitle(f"Fig. 4: estimated density at t = {record.times[-1]:.0f} s ({record.policy})")
    return _save(fig, out / "fig4_estimated_density.png")


def _fig5(record: Any, out: Path) -> Path:
    fig = _figure(7.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    _vessel_lines(ax, record.times, 100 * record.mass_error, "(M̂_i − M_i) / M_i (%)")
    ax.axhline(5, color="k", lw=0.6, ls=":")
    ax.axhline(-5, color="k", lw=0.6, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_title("Fig. 5: estimated vs true mass of each vessel's (true) cell")
    ax.legend(fontsize=7, ncol=4, title="vessel", title_fontsize=7)
    return _save(fig, out / "fig5_cell_mass_error.png")


def _fig6(record: Any, grid: Grid, out: Path) -> Path:
    full = record.full
    fig = _figure(6.5, 6.5)
    ax = fig.add_subplot(1, 1, 1)
    draw_coverage(
        ax,
        grid,
        full["density_grid"],
        full["final_labels"],
        full["tracks"][-1],
        full["headings"][-1],
        tracks=full["tracks"],
        current=record.current[-1],
        centroids=full["final_centroids"],
    )
    ax.plot(full["tracks"][-1][:, 0], full["tracks"][-1][:, 1], "+", color="w", ms=9, mew=1.5, zorder=7)
    ax.set_title(
        f"Fig. 6: trajectories (o start, + end), t = {record.times[-1]:.0f} s\n"
        "warped cells solid, standard Voronoi dashed, x true centroids",
        fontsize=9,
    )
    return _save(fig, out / "fig6_trajectories.png")


def _fig7(record: Any, out: Path) -> Path:
    full = record.full
    fig = _figure(7.0, 6.0)
    ax = fig.add_subplot(2, 1, 1)
    _vessel_lines(ax, record.times, full["target_distance"], "e_i (m)")
    known = np.asarray(full["target_distance"], dtype=np.float64)
    known = known[np.isfinite(known)]  # a policy without a target (drift, a learned one) has none
    ax.set_yscale("symlog", linthresh=max(1e-3, float(known.max()) * 1e-3 if known.size else 1e-3))
    ax.set_title("Fig. 7: distance to the target Ĉ_i and heading error β_i")
    ax = fig.add_subplot(2, 1, 2)
    _vessel_lines(ax, record.times, record.heading_error, "β_i (rad)")
    ax.set_xlabel("t (s)")
    return _save(fig, out / "fig7_e_beta.png")


def _fig8(record: Any, out: Path) -> Path:
    full = record.full
    inputs = full["inputs"]
    fig = _figure(7.0, 6.0)
    for index, (label, limit) in enumerate((("τ_u (N)", full["limits"][0]), ("τ_r (N·m)", full["limits"][1]))):
        ax = fig.add_subplot(2, 1, index + 1)
        _vessel_lines(ax, record.times, inputs[:, :, index], label)
        ax.axhline(limit, color="k", lw=0.6, ls=":")
        ax.axhline(-limit, color="k", lw=0.6, ls=":")
    ax.set_xlabel("t (s)")
    fig.suptitle("Fig. 8: control inputs (mean over each decision)")
    return _save(fig, out / "fig8_inputs.png")


def _theta(record: Any, out: Path) -> Path:
    fig = _figure(10.0, 6.0)
    for k, name in enumerate(THETA_NAMES):
        ax = fig.add_subplot(2, 3, k + 1)
        _vessel_lines(ax, record.times, record.theta_hat[:, :, k], f"θ̂ {name}")
        ax.axhline(record.theta_true[0, k], color="k", lw=1.0, ls="--")
        ax.set_xlabel("t (s)")
    fig.suptitle("Θ̂(t) of the adaptive backstepping (dashed: the vessel's true value)")
    return _save(fig, out / "theta_hat.png")


def _animation(record: Any, grid: Grid, out: Path) -> Path:
    import imageio.v2 as imageio

    full = record.full
    fig = _figure(5.0, 5.0)
    frames = []
    for snap in full["snapshots"]:
        fig.clear()
        ax = fig.add_subplot(1, 1, 1)
        k = snap["tracks_upto"]
        draw_coverage(
            ax,
            grid,
            full["density_grid"],
            snap["labels"],
            snap["positions"],
            snap["headings"],
            tracks=full["tracks"][: k + 1],
            current=snap["current"],
            centroids=snap["centroids"],
        )
        ax.set_title(f"{record.policy}, t = {snap['time']:.0f} s, H = {snap['cost']:.4g}", fontsize=9)
        fig.tight_layout()
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    path = out / "episode.gif"
    imageio.mimsave(path, frames, duration=0.1, loop=0)
    return path
