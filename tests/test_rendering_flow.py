"""Rendering of the flow: a spatial current's quiver is w at the arrows at the env's time, land is drawn solid
where the mask says land, the frames follow a time-varying current, cmocean is optional, and the evaluation's
figures draw the spatial presets' fields and land.
"""

from __future__ import annotations

import sys
from types import SimpleNamespace

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.quiver import Quiver

from baselines.figures import current_drawing
from flowcov_env import parallel_env, scenarios
from flowcov_env.currents import Island, LambOseenVortex, TidalStream
from flowcov_env.env import FlowCoverageEnv
from flowcov_env.partition import Grid
from flowcov_env.rendering import (
    ARROWS_PER_SIDE,
    LAND_RGB,
    CoverageRenderer,
    arrow_lattice,
    draw_coverage,
    land_image,
    ocean_colormap,
)

SMALL = {"grid_cells": 32}
LAND = np.array(LAND_RGB, dtype=np.uint8)


def env_of(scenario: str, steps: int = 0, seed: int = 0, still: bool = False, **overrides: object) -> FlowCoverageEnv:
    """An rgb_array env of ``scenario`` reset with ``seed`` and stepped ``steps`` times (random actions, or no
    thrust at all when ``still``).
    """
    env = parallel_env(scenario=scenario, render_mode="rgb_array", **{**SMALL, **overrides})
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        env.step(
            {a: np.zeros(2, np.float32) if still else rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        )
    return env


def pixels_at(renderer: CoverageRenderer, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The frame's RGB (P, 3) at ``points`` (P, 2) m."""
    x, y = renderer.axes.transData.transform(points).T
    return frame[(frame.shape[0] - y).astype(int), x.astype(int)]


def axes_interior(renderer: CoverageRenderer, frame: np.ndarray) -> np.ndarray:
    """The frame inside the axes' frame (no title, ticks or spines)."""
    (left, bottom), (right, top) = renderer.axes.bbox.get_points().astype(int)
    height = frame.shape[0]
    return frame[height - top + 3 : height - bottom - 3, left + 3 : right - 3]


def test_the_arrow_lattice_is_the_midpoints_of_equal_squares() -> None:
    points, spacing = arrow_lattice((0.0, 60.0, 0.0, 60.0))
    assert points.shape == (ARROWS_PER_SIDE**2, 2) and np.isclose(spacing, 60.0 / ARROWS_PER_SIDE)
    assert np.allclose(np.unique(points[:, 0]), (np.arange(ARROWS_PER_SIDE) + 0.5) * spacing)
    points, spacing = arrow_lattice((0.0, 100.0, 0.0, 50.0), per_side=10)  # the shorter side keeps the spacing
    assert points.shape == (50, 2) and spacing == 10.0


def test_the_quiver_is_the_field_at_the_arrows_at_the_env_time() -> None:
    env = env_of("double_gyre", steps=2)
    renderer = CoverageRenderer(env)
    field = env.config.current
    quiver = renderer.arrows
    points = renderer.arrow_points
    assert isinstance(quiver, Quiver) and points.shape == (ARROWS_PER_SIDE**2, 2)
    assert np.allclose(np.column_stack([quiver.X, quiver.Y]), points)
    seen = []
    for _ in range(2):
        renderer.draw()
        w = field.velocity(np.zeros(0), points, env.time)  # the analytic gyre, independent of env.current
        assert np.allclose(quiver.U, w[:, 0], rtol=1e-12, atol=1e-15)
        assert np.allclose(quiver.V, w[:, 1], rtol=1e-12, atol=1e-15)
        assert np.allclose(quiver.get_array(), np.hypot(w[:, 0], w[:, 1]))  # colour = speed
        seen.append(w)
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert not np.allclose(seen[0], seen[1])  # the wall swings: the arrows were redrawn, not kept
    renderer.close()
    env.close()


def test_a_frame_changes_with_a_time_varying_current_alone() -> None:
    """Still vessels in a current too weak to move them (arrows are drawn at the field's peak, whatever it is):
    the axes' pixels change from one step to the next in a swinging double gyre, not in a steady vortex.
    """
    swinging = {"amplitude": 1e-9, "epsilon": 0.5, "period": 40.0}
    for scenario, current, changes in (
        ("double_gyre", swinging, True),
        ("vortex", {"circulation": 1e-9, "background": (0.0, 0.0)}, False),
    ):
        env = env_of(scenario, steps=1, still=True, current=current)
        renderer = CoverageRenderer(env)
        before = axes_interior(renderer, renderer.draw())
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
        after = axes_interior(renderer, renderer.draw())
        assert (not np.array_equal(before, after)) == changes, scenario
        renderer.close()
        env.close()


def test_land_is_drawn_solid_where_the_mask_says_land() -> None:
    env = env_of("coastal", steps=2)
    island = env.config.current
    assert isinstance(island, Island)
    renderer = CoverageRenderer(env)
    frame = renderer.draw()
    grid = env.grid
    # the raster is the island's own land test at its pixels, agreeing with the grid's mask at the grid points
    f = renderer.factor
    assert renderer.land is not None and renderer.land.shape == (f * grid.cells_y, f * grid.cells_x)
    rows, cols = renderer.land.shape
    xs, ys = (np.arange(cols) + 0.5) * 60.0 / cols, (np.arange(rows) + 0.5) * 60.0 / rows
    assert np.array_equal(renderer.land, island.land(np.stack(np.meshgrid(xs, ys), axis=-1)))
    assert abs(renderer.land.mean() - env.simulation.model.land.mean()) < 0.01  # the grid's mask, finer
    centre = np.array([island.centre])
    assert np.array_equal(pixels_at(renderer, frame, centre)[0], LAND)
    assert not np.array_equal(pixels_at(renderer, frame, np.array([[5.0, 55.0]]))[0], LAND)  # far at sea
    distance = np.hypot(*(grid.points - centre).T)
    inland = pixels_at(renderer, frame, grid.points[distance < island.radius - 2.0])
    assert np.mean(np.all(inland == LAND, axis=-1)) > 0.95  # the rest under a centroid's cross, if any
    at_sea = pixels_at(renderer, frame, grid.points[distance > island.radius + 2.0])
    assert not np.any(np.all(at_sea == LAND, axis=-1))
    assert not island.land(renderer.arrow_points).any()  # no arrows stand on land
    renderer.close()
    env.close()


def test_a_window_shows_the_field_and_land_the_arrays_get() -> None:
    """The full redraw and the redraw over a cached background agree with the quiver and the cached land."""
    backend = matplotlib.get_backend()
    plt.switch_backend("agg")  # pyplot without a window
    try:
        env = env_of("coastal", steps=2)
        window, arrays = CoverageRenderer(env, interactive=True), CoverageRenderer(env)
        for _ in range(2):
            assert np.array_equal(window.draw(), arrays.draw())
            env.step({a: np.zeros(2, np.float32) for a in env.agents})
        window.close()
        env.close()
    finally:
        plt.switch_backend(backend)


def test_uniform_and_land_free_scenarios_draw_no_land() -> None:
    env = env_of("double_gyre")
    assert CoverageRenderer(env).land is None
    assert land_image(env.grid, env.config.current, 4) is None


def test_the_ocean_maps_are_cmocean_s_when_it_is_installed() -> None:
    pytest.importorskip("cmocean")
    assert ocean_colormap("speed").name == "speed" and ocean_colormap("dense").name == "dense"
    with pytest.raises(ValueError, match="unknown ocean colour map"):
        ocean_colormap("viridis")


def test_without_cmocean_matplotlib_stand_ins_draw_the_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cmocean", None)  # `import cmocean` now raises ImportError
    assert ocean_colormap("speed").name == "YlGn" and ocean_colormap("amp").name == "Reds"
    env = env_of("coastal", steps=1)
    renderer = CoverageRenderer(env)
    frame = renderer.draw()
    assert frame.shape == (600, 600, 3) and frame.std() > 10
    assert renderer.arrows.get_cmap().name == "YlGn_upper"
    renderer.close()
    env.close()


def axes_for_drawing() -> object:
    figure = Figure(figsize=(4, 4), dpi=50)
    FigureCanvasAgg(figure)
    return figure.add_subplot(1, 1, 1)


def test_draw_coverage_draws_a_field_as_arrows_or_streamlines_and_land_over_the_cells() -> None:
    grid = Grid((0.0, 60.0, 0.0, 60.0), 16, 16)
    island = Island(flow=TidalStream(), centre=(38.0, 26.0), radius=8.0)
    labels = (grid.points[:, 0] > 30).astype(np.int64)
    positions = np.array([[10.0, 10.0], [50.0, 50.0]])
    land = land_image(grid, island, 4)
    assert land is not None and land.shape == (64, 64)

    def velocity(points: np.ndarray) -> np.ndarray:
        return island.velocity(np.zeros(0), points, 120.0)

    ax = axes_for_drawing()
    draw_coverage(ax, grid, np.ones(grid.n_cells), labels, positions, current=velocity, land=land)
    (quiver,) = [c for c in ax.collections if isinstance(c, Quiver)]
    lattice, _ = arrow_lattice(grid.region)
    sea = ~island.land(lattice)
    assert np.allclose(np.column_stack([quiver.X, quiver.Y]), lattice[sea])
    assert np.allclose(np.column_stack([quiver.U, quiver.V]), velocity(lattice[sea]))
    (shown,) = [image for image in ax.images if image.get_zorder() > 2]  # the land, over the cells' edges
    rgba = np.asarray(shown.get_array())
    assert np.array_equal(rgba[land][:, :3], np.broadcast_to(LAND, (int(land.sum()), 3)))
    assert np.all(rgba[~land][:, 3] == 0)

    ax = axes_for_drawing()
    vortex = LambOseenVortex()
    draw_coverage(
        ax, grid, np.ones(grid.n_cells), labels, positions, streamlines=True,
        current=lambda points: vortex.velocity(np.zeros(0), points, 0.0),
    )  # fmt: skip
    assert not any(isinstance(c, Quiver) for c in ax.collections)
    assert any(len(c.get_segments()) > 50 for c in ax.collections if hasattr(c, "get_segments"))  # streamlines

    ax = axes_for_drawing()
    draw_coverage(ax, grid, np.ones(grid.n_cells), labels, positions, current=np.array([0.2, 0.1]))
    (quiver,) = [c for c in ax.collections if isinstance(c, Quiver)]  # a uniform current: 5 × 5 arrows along w
    assert quiver.N == 25 and np.allclose(quiver.U, 0.2) and np.allclose(quiver.V, 0.1)


def record_of(scenario: str, times: np.ndarray, current: np.ndarray | None = None) -> SimpleNamespace:
    """What the figures read of an episode record: its scenario, decision times and w at the origin."""
    if current is None:
        from flowcov_env.scenarios import make_scenario

        field = make_scenario(scenario).current
        current = np.stack([field.velocity(np.zeros(0), np.zeros((1, 2)), t)[0] for t in times])
    return SimpleNamespace(scenario=scenario, times=times, current=current)


def test_the_figures_draw_the_spatial_presets_fields_and_land() -> None:
    grid = Grid((0.0, 60.0, 0.0, 60.0), 16, 16)
    times = np.arange(0.0, 50.0, 10.0)
    coastal = current_drawing(record_of("coastal", times), grid)
    assert isinstance(coastal.field, Island) and not coastal.steady and coastal.land is not None
    kwargs = coastal.kwargs(20.0, np.zeros(2))
    assert np.allclose(
        kwargs["current"](np.array([[5.0, 5.0]])), coastal.field.velocity(np.zeros(0), [[5.0, 5.0]], 20.0)
    )
    assert kwargs["land"] is coastal.land and kwargs["current_scale"] == pytest.approx(0.3)
    vortex = current_drawing(record_of("vortex", times), grid)
    assert vortex.steady and vortex.land is None and vortex.kwargs(0.0, np.zeros(2))["streamlines"]
    gyre = current_drawing(record_of("double_gyre", times), grid)
    assert gyre.field is not None and not gyre.steady
    # a run whose overrides changed the preset's field: its one recorded w would misstate it, so none is drawn
    changed = current_drawing(record_of("vortex", times, np.full((len(times), 2), 0.5)), grid)
    assert changed.hidden and changed.kwargs(0.0, np.zeros(2)) == {}
    if "dataset" in getattr(scenarios, "DATA_SCENARIOS", {}):  # its field is in a file the record does not name
        assert current_drawing(record_of("dataset", times, np.zeros((len(times), 2))), grid).hidden
    # a uniform current: the recorded w, as before
    uniform = current_drawing(record_of("default", times, np.zeros((len(times), 2))), grid)
    assert uniform.field is None and np.array_equal(uniform.kwargs(0.0, np.array([0.3, 0.1]))["current"], [0.3, 0.1])
