"""The paper's figures (Figs. 2, 4–8), H(t)/H_CVT for every policy, Θ̂(t) and the episode animation.

All from :class:`baselines.episodes.EpisodeRecord` s of one seed; the paper's controller's record
(``policy == "adaptive"``, recorded with ``full=True``) drives the per-vessel figures. Partitions are
drawn by :func:`flowcov_env.rendering.draw_coverage` (warped edges solid, standard Voronoi dashed).

The current in the partition and trajectory figures (Figs. 2 and 6, the animation): a uniform w(t) as arrows
along it; a spatial field (the ``double_gyre``, ``vortex`` and ``coastal`` presets) rebuilt from the record's
scenario preset (:class:`CurrentDrawing`) as streamlines when steady and as a quiver of w at the panel's time
when not, coloured by speed, with its land solid. Densities are shaded with cmocean's ``dense`` (errors ``amp``),
or matplotlib's stand-ins without cmocean (:func:`flowcov_env.rendering.ocean_colormap`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.backstepping import THETA_NAMES
from flowcov_env.currents import CurrentField
from flowcov_env.partition import Grid
from flowcov_env.rendering import draw_coverage, land_image, ocean_colormap

FloatArray = NDArray[np.float64]

__all__ = ["write_all", "CurrentDrawing", "current_drawing"]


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


#: Land rasters are this many times finer than the partition grid (a smooth coast at figure size).
_LAND_FACTOR = 4


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class CurrentDrawing:
    """How the partition figures draw one record's current: :meth:`kwargs` are :func:`draw_coverage`'s.

    Attributes:
        field: the record's spatial current, rebuilt from its scenario preset (None: the recorded uniform w is
            drawn, or nothing when ``hidden``).
        state: the field's (empty) state.
        land: the land raster (rows from y_min up) or None.
        steady: the field does not change in time (drawn as streamlines).
        scale: m/s at the top of the speed colours and of the arrows' lengths, the same in every panel.
        hidden: a spatial field not rebuilt from its preset (the run's overrides changed it, or the preset reads
            its field from data, ``DATA_SCENARIOS``): the record's one w (at the origin) would misstate it, so no
            current is drawn.
    """

    field: CurrentField | None = None
    state: FloatArray | None = None
    land: NDArray[np.bool_] | None = None
    steady: bool = False
    scale: float | None = None
    hidden: bool = False

    def kwargs(self, time: float, recorded: FloatArray) -> dict[str, Any]:
        """The current (and land) keywords of :func:`draw_coverage` at ``time`` s; ``recorded`` (2,) the record's w."""
        if self.field is None:
            return {} if self.hidden else {"current": recorded}
        return {
            "current": self.velocity_at(time),
            "land": self.land,
            "streamlines": self.steady,
            "current_scale": self.scale,
        }

    def velocity_at(self, time: float) -> Callable[[FloatArray], FloatArray]:
        """The field's w at points (P, 2) m at ``time`` s, m/s."""
        field, state = self.field, self.state
        if field is None:
            raise ValueError("no spatial field to sample: the record's current is uniform or unknown")

        def velocity(points: FloatArray) -> FloatArray:
            return np.asarray(field.velocity(state, points, time))

        return velocity

    def describe(self, time: float, recorded: FloatArray) -> str:
        """The current in a panel's title."""
        if self.field is not None:
            kind = "streamlines" if self.steady else "arrows"
            return f"{type(self.field).__name__} current ({kind}, colour = speed)"
        if self.hidden:
            return "spatial current (not drawn: not the preset's own field)"
        return f"w = ({recorded[0]:.2f}, {recorded[1]:.2f}) m/s"


def current_drawing(record: Any, grid: Grid) -> CurrentDrawing:
    """The :class:`CurrentDrawing` of ``record``: its scenario preset's current when that is a deterministic
    spatial field over the record's region whose w at the origin matches the recorded one at every decision (so
    the run's overrides kept it); else the recorded uniform w (a uniform current, an unknown scenario), or nothing
    (a spatial field it cannot rebuild).
    """
    from flowcov_env import scenarios

    try:
        config = scenarios.make_scenario(record.scenario)
    except (ValueError, TypeError):
        # a preset that reads its field from data cannot be rebuilt without the run's overrides
        return CurrentDrawing(hidden=record.scenario in getattr(scenarios, "DATA_SCENARIOS", {}))
    field = config.current
    if field.is_uniform:
        return CurrentDrawing()
    times = np.asarray(record.times, dtype=np.float64)
    state = field.initial_state(np.random.default_rng(0))
    same = field.state_size == 0 and tuple(config.region) == tuple(grid.region)
    if same:
        # what the episode recorded: env.current at the origin at each decision time
        origin = np.asarray(field.velocity(state, np.zeros((len(times), 1, 2)), times))[:, 0]
        same = origin.shape == np.shape(record.current) and np.allclose(origin, record.current, rtol=1e-9, atol=1e-12)
    if not same:
        return CurrentDrawing(hidden=True)
    end = float(times[-1]) if times.size else 0.0
    peak = float(field.max_speed(end))
    return CurrentDrawing(
        field=field,
        state=state,
        land=land_image(grid, field, _LAND_FACTOR),
        steady=_steady(field, state, grid, end),
        scale=peak if np.isfinite(peak) and peak > 0.0 else None,
    )


def _steady(field: CurrentField, state: FloatArray, grid: Grid, end: float) -> bool:
    """Whether ``field`` is the same at the grid points at a few times of the episode (0 … ``end`` s) and after."""
    times = (0.0, 0.37 * end, 0.71 * end, end, end + 123.4)  # uneven: a periodic field is not caught in phase
    first = np.asarray(field.velocity(state, grid.points, times[0]))
    return all(np.array_equal(first, np.asarray(field.velocity(state, grid.points, t))) for t in times[1:])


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
    flow = current_drawing(main, grid)
    written.append(_fig2(main, grid, out, flow))
    written.append(_fig4(main, grid, out))
    written.append(_fig5(main, out))
    written.append(_fig6(main, grid, out, flow))
    written.append(_fig7(main, out))
    written.append(_fig8(main, out))
    if main.theta_hat is not None:
        written.append(_theta(main, out))
    if animation and full.get("snapshots"):
        written.append(_animation(main, grid, out, flow))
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


def _cells_name(record: Any) -> str:
    """What the partition's cells are called in a title: "travel-time" for metric kind ``"reach"`` (the spatial
    presets and the data ones), else "warped".
    """
    from flowcov_env import scenarios

    if record.scenario in scenarios.DATA_SCENARIOS:
        return "travel-time"
    preset = scenarios.SCENARIOS.get(record.scenario)
    return "travel-time" if preset is not None and preset().metric.kind == "reach" else "warped"


def _fig2(record: Any, grid: Grid, out: Path, flow: CurrentDrawing | None = None) -> Path:
    full = record.full
    flow = flow or current_drawing(record, grid)
    cells = _cells_name(record)
    fig = _figure(10.0, 5.0)
    for index, (labels, positions, time, current) in enumerate(
        (
            (full["first_labels"], full["tracks"][0], record.times[0], record.current[0]),
            (full["final_labels"], full["tracks"][-1], record.times[-1], record.current[-1]),
        )
    ):
        ax = fig.add_subplot(1, 2, index + 1)
        draw_coverage(
            ax, grid, full["density_grid"], labels, positions, show_standard=True, **flow.kwargs(time, current)
        )
        ax.set_title(
            f"t = {time:.0f} s, {flow.describe(time, current)}\n{cells} cells solid, standard Voronoi dashed",
            fontsize=9,
        )
    fig.suptitle(f"Fig. 2: standard vs {cells} partition of the same positions")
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
        shown = ax.imshow(image, origin="lower", extent=extent, cmap=ocean_colormap("amp" if index == 2 else "dense"))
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


def _fig6(record: Any, grid: Grid, out: Path, flow: CurrentDrawing | None = None) -> Path:
    full = record.full
    flow = flow or current_drawing(record, grid)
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
        centroids=full["final_centroids"],
        **flow.kwargs(float(record.times[-1]), record.current[-1]),
    )
    ax.plot(full["tracks"][-1][:, 0], full["tracks"][-1][:, 1], "+", color="w", ms=9, mew=1.5, zorder=7)
    ax.set_title(
        f"Fig. 6: trajectories (o start, + end), t = {record.times[-1]:.0f} s\n"
        f"{_cells_name(record)} cells solid, standard Voronoi dashed, x true centroids\n"
        f"{flow.describe(float(record.times[-1]), record.current[-1])}",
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


def _animation(record: Any, grid: Grid, out: Path, flow: CurrentDrawing | None = None) -> Path:
    import imageio.v2 as imageio

    full = record.full
    flow = flow or current_drawing(record, grid)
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
            centroids=snap["centroids"],
            **flow.kwargs(float(snap["time"]), snap["current"]),
        )
        ax.set_title(f"{record.policy}, t = {snap['time']:.0f} s, H = {snap['cost']:.4g}", fontsize=9)
        fig.tight_layout()
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    path = out / "episode.gif"
    imageio.mimsave(path, frames, duration=0.1, loop=0)
    return path
