"""Copies of an env mid-episode (``pickle``, ``copy.deepcopy``), after rendering too, continue bit for bit; and
``render_mode="human"`` without a display says so once and points to ``rgb_array``.
"""

from __future__ import annotations

import copy
import pickle
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from flowcov_env import BatchedFlowCoverageEnv, parallel_env
from flowcov_env.rendering import NO_DISPLAY_WARNING, display_available

COPIES: dict[str, Callable[[Any], Any]] = {
    "pickle": lambda env: pickle.loads(pickle.dumps(env)),
    "deepcopy": copy.deepcopy,
}
#: a stochastic current (the generators), a travel-time preset (its cached tables) and land
SCENARIOS = ["gauss_markov", "vortex", "coastal"]


def assert_same(mine: Any, theirs: Any) -> None:
    """Equal bit for bit, through dicts (of dicts) and arrays."""
    if isinstance(mine, dict):
        assert isinstance(theirs, dict) and mine.keys() == theirs.keys()
        for key in mine:
            assert_same(mine[key], theirs[key])
    else:
        np.testing.assert_array_equal(np.asarray(mine), np.asarray(theirs))


def _actions(steps: int, shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, *shape))


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_single_env_copies_after_render_and_continues_bit_for_bit(scenario: str, how: str) -> None:
    env = parallel_env(scenario=scenario, grid_cells=16, max_cycles=12, render_mode="rgb_array")
    env.reset(seed=5)
    moves = _actions(8, (env.config.n_vessels, 2))
    for action in moves[:3]:
        env.step(dict(zip(env.agents, action, strict=True)))
    first = env.render()  # the renderer holds a matplotlib figure and Agg buffers, which neither pickle nor copy
    twin = COPIES[how](env)
    assert twin._renderer is None and env._renderer is not None  # the original keeps its own
    for action in moves[3:]:
        out = env.step(dict(zip(env.agents, action, strict=True)))
        again = twin.step(dict(zip(twin.agents, action, strict=True)))
        assert_same(dict(enumerate(out)), dict(enumerate(again)))
        np.testing.assert_array_equal(env.state(), twin.state())
    np.testing.assert_array_equal(env.tracks, twin.tracks)
    frame, twin_frame = env.render(), twin.render()  # the copy draws with a renderer of its own
    assert twin_frame.shape == first.shape and np.array_equal(frame, twin_frame)
    env.close()
    twin.close()


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_batched_env_copies_mid_episode_and_continues_bit_for_bit(scenario: str, how: str) -> None:
    env = BatchedFlowCoverageEnv(2, scenario=scenario, grid_cells=16, max_cycles=6)
    env.reset(seed=5)
    moves = _actions(9, (2, env.n_agents, 2))  # past an automatic reset at the episode's end
    for action in moves[:3]:
        env.step(action)
    twin = COPIES[how](env)
    for action in moves[3:]:
        assert_same(dict(enumerate(env.step(action))), dict(enumerate(twin.step(action))))
        np.testing.assert_array_equal(env.state(), twin.state())
    np.testing.assert_array_equal(env.reset_at([1], seed=3), twin.reset_at([1], seed=3))


@pytest.fixture
def headless() -> Iterator[None]:
    """Pyplot on Agg, the backend it falls back to without a display."""
    backend = matplotlib.get_backend()
    plt.switch_backend("agg")
    yield
    plt.switch_backend(backend)


def test_human_mode_without_a_display_warns_once_and_points_to_rgb_array(headless: None) -> None:
    assert not display_available()
    env = parallel_env(render_mode="human", scenario="default", grid_cells=16, max_cycles=5)
    with pytest.warns(UserWarning, match=r"no display.*'agg'.*render_mode='rgb_array'") as caught:
        env.reset(seed=0)  # human mode renders at every reset and step
    assert len([w for w in caught if "no display" in str(w.message)]) == 1
    assert caught[0].filename == __file__  # pointed at the caller, not inside the package
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per env: no more warnings
        env.step({agent: np.zeros(2) for agent in env.agents})
        assert env.render() is None
    env.close()
    assert "{backend" in NO_DISPLAY_WARNING


def test_human_mode_with_a_display_does_not_warn(headless: None, monkeypatch: pytest.MonkeyPatch) -> None:
    from flowcov_env import rendering

    monkeypatch.setattr(rendering, "display_available", lambda: True)  # as a window backend would
    monkeypatch.setattr(plt, "show", lambda **kwargs: None)
    env = parallel_env(render_mode="human", scenario="default", grid_cells=16, max_cycles=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)
    assert env._renderer.shows_window
    env.close()
