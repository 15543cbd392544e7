"""Rendering: fixed-size uint8 frames, deterministic, redrawn from the state alone, the partition image true to
the labels, no leaked figures, and the geometry helpers behind the drawn edges.
"""

from __future__ import annotations

from collections.abc import Iterator

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from flowcov_env import parallel_env
from flowcov_env.env import FlowCoverageEnv
from flowcov_env.partition import Grid
from flowcov_env.rendering import CoverageRenderer, label_edges, voronoi_ridges

SMALL = {"grid_cells": 32}
FRAME = (600, 600, 3)


def actions(env: FlowCoverageEnv, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {agent: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for agent in env.agents}


def stepped(steps: int, seed: int = 0, render_each: bool = False, **overrides: object) -> FlowCoverageEnv:
    """An rgb_array env reset with ``seed`` and stepped ``steps`` times by seeded random actions."""
    env = parallel_env(render_mode="rgb_array", **{**SMALL, **overrides})
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        env.step(actions(env, rng))
        if render_each:
            env.render()
    return env


@pytest.fixture
def agg_pyplot() -> Iterator[None]:
    """Pyplot on the non-interactive Agg backend for the test (``human`` mode then draws without a window)."""
    backend = matplotlib.get_backend()
    plt.switch_backend("agg")
    yield
    plt.switch_backend(backend)


def test_frames_are_fixed_size_uint8_rgb_after_reset_and_steps() -> None:
    env = parallel_env(render_mode="rgb_array")  # the default size
    env.reset(seed=3)
    first = env.render()
    assert first.dtype == np.uint8 and first.shape == FRAME and first.std() > 10
    rng = np.random.default_rng(3)
    for _ in range(3):
        env.step(actions(env, rng))
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape == FRAME
    assert frame.flags.owndata  # a copy: the next frame does not overwrite it
    env.close()


def test_frames_differ_when_the_vessels_move_and_repeat_for_the_same_state() -> None:
    env = stepped(2)
    before = env.render()
    assert np.array_equal(env.render(), before)
    env.step(actions(env, np.random.default_rng(9)))
    after = env.render()
    assert not np.array_equal(after, before)
    assert np.array_equal(env.render(), after)
    env.close()


def test_a_reused_figure_draws_what_a_fresh_one_does() -> None:
    """Rendering every step (one figure updated 6 times) ends on the frame a never-rendered twin draws."""
    reused, fresh = stepped(6, render_each=True), stepped(6)
    assert np.array_equal(reused.render(), fresh.render())
    # a new episode leaves nothing of the last one (tracks, partition, density, text)
    reused.reset(seed=5)
    other = parallel_env(render_mode="rgb_array", **SMALL)
    other.reset(seed=5)
    assert np.array_equal(reused.render(), other.render())
    for env in (reused, fresh, other):
        env.close()


def test_the_partition_image_shows_the_env_labels() -> None:
    env = stepped(4, n_vessels=6)
    renderer = CoverageRenderer(env)
    frame = renderer.draw()
    grid = env.grid
    labels = env.partition_statistics().labels.reshape(grid.cells_y, grid.cells_x)
    f = renderer.factor
    assert renderer.fine_labels.shape == (f * grid.cells_y, f * grid.cells_x)
    assert np.array_equal(renderer.fine_labels[f // 2 :: f, f // 2 :: f], labels)
    assert len(np.unique(labels)) > 1

    # pixels at grid points inside a cell (their 3 × 3 neighbours share the owner) show that owner's colour
    padded = np.pad(labels, 1, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (3, 3))
    inside = np.all(windows == labels[..., None, None], axis=(-1, -2))
    points = grid.points.reshape(grid.cells_y, grid.cells_x, 2)[inside]
    x, y = renderer.axes.transData.transform(points).T
    pixels = frame[(frame.shape[0] - y).astype(int), x.astype(int)].astype(float)
    table = renderer.cell_table[..., :3].astype(float)  # (n + 1, levels, 3), row 0 unreachable
    distance = np.linalg.norm(pixels[:, None, None, :] - table[None], axis=-1).min(axis=-1)
    shown = np.argmin(distance, axis=1) - 1
    assert np.mean(shown == labels[inside]) > 0.9  # the rest lie under vessels, tracks, arrows, crosses, edges
    renderer.close()


def test_no_figure_leaks_in_rgb_array_mode() -> None:
    open_before = plt.get_fignums()
    env = stepped(0)
    rng = np.random.default_rng(1)
    for _ in range(25):
        env.step(actions(env, rng))
        env.render()
        assert plt.get_fignums() == open_before
    env.close()
    env.close()  # twice is harmless
    assert plt.get_fignums() == open_before


def test_human_mode_draws_one_figure_and_close_closes_it(agg_pyplot: None) -> None:
    open_before = set(plt.get_fignums())
    env = parallel_env(render_mode="human", **SMALL)
    env.reset(seed=0)  # renders
    rng = np.random.default_rng(0)
    for _ in range(2):
        env.step(actions(env, rng))  # renders
    assert env.render() is None
    assert len(set(plt.get_fignums()) - open_before) == 1
    env.close()
    assert set(plt.get_fignums()) == open_before


def test_a_window_shows_the_frame_the_arrays_get(agg_pyplot: None) -> None:
    """The window's full redraw and the arrays' redraw over a cached background make the same picture."""
    env = stepped(3)
    window = CoverageRenderer(env, interactive=True)
    assert np.array_equal(window.draw(), CoverageRenderer(env).draw())
    window.close()


def test_label_edges_follow_the_midpoints_between_owners() -> None:
    grid = Grid((0.0, 4.0, 0.0, 4.0), 4, 4)
    labels = np.zeros((4, 4), np.int64)
    labels[:, 2:] = 1  # a straight boundary at x = 2
    edges = label_edges(grid, labels.ravel())
    assert edges.shape == (3, 2, 2)
    assert np.allclose(edges[..., 0], 2.0)
    assert np.allclose(np.sort(edges[..., 1].ravel()), [0.5, 1.5, 1.5, 2.5, 2.5, 3.5])
    labels[:] = 0
    labels[0, 0] = 1  # one corner point: one cut across the square
    assert np.allclose(label_edges(grid, labels.ravel()), [[[1.0, 0.5], [0.5, 1.0]]])
    labels[:] = 0
    labels[2:, :2], labels[2:, 2:] = 1, 2  # three owners meet: spokes to the centre of that square
    spokes = label_edges(grid, labels.ravel())
    assert np.sum(np.all(np.isclose(spokes[:, 1], [2.0, 2.0]), axis=-1)) == 3
    assert len(label_edges(grid, np.zeros(16, np.int64))) == 0


def test_voronoi_ridges_are_the_bisectors_within_the_region() -> None:
    region = (0.0, 10.0, 0.0, 10.0)
    ridge = voronoi_ridges(region, np.array([[2.0, 5.0], [8.0, 5.0]]))
    assert ridge.shape == (1, 2, 2) and np.allclose(ridge[0, :, 0], 5.0)
    assert np.allclose(np.sort(ridge[0, :, 1]), [0.0, 10.0])
    quadrants = np.array([[2.5, 2.5], [7.5, 2.5], [2.5, 7.5], [7.5, 7.5]])
    ridges = voronoi_ridges(region, quadrants)
    assert len(ridges) == 4
    assert np.isclose(np.linalg.norm(ridges[:, 1] - ridges[:, 0], axis=-1).sum(), 20.0)
    assert len(voronoi_ridges(region, np.array([[5.0, 5.0]]))) == 0
    assert len(voronoi_ridges(region, np.array([[3.0, 3.0], [3.0, 3.0]]))) == 0  # coincident: one cell
