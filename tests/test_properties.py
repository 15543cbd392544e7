"""Property tests: whatever numbers come in, the envs either refuse them by name or give only finite numbers.

(1) Actions drawn from all floats (NaN, ±inf, huge, subnormal) are refused with ``ValueError`` naming the first
agent (and copy) with a non-finite action exactly when there is one; otherwise every observation (within its
space), reward, info number and ``state()`` is finite. (2) Scenario overrides drawn from all floats are either
refused by ``make_scenario`` (``TypeError`` / ``ValueError``) or give a 3-step episode of finite numbers.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from flowcov_env import BatchedFlowCoverageEnv, make_scenario, parallel_env
from flowcov_env.env import FlowCoverageEnv

N = 3
SMALL: dict[str, Any] = {"scenario": "still_water", "grid_cells": 16, "n_vessels": N}
ACTION_MODES = ("thrust", "velocity", "waypoint")

any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)
#: mostly finite, some NaN/inf/huge/subnormal
action_value = st.one_of(
    st.floats(-2.0, 2.0),
    any_float,
    st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324, -0.0]),
)
#: a plausible value or any float at all (NaN, inf, negative, huge)
plausible_or_any = st.one_of(st.floats(0.01, 50.0), any_float)


@functools.cache
def single_env(action_mode: str) -> FlowCoverageEnv:
    """One env per action mode, shared across examples (construction and the first reset compile kernels)."""
    return parallel_env(action_mode=action_mode, **SMALL)


@functools.cache
def batched_env(action_mode: str) -> BatchedFlowCoverageEnv:
    return BatchedFlowCoverageEnv(2, action_mode=action_mode, **SMALL)


def assert_finite_numbers(name: str, value: Any) -> None:
    """Every number in ``value`` (arrays, floats, nested dicts) is finite."""
    if isinstance(value, dict):
        for key, item in value.items():
            assert_finite_numbers(f"{name}[{key!r}]", item)
    elif isinstance(value, (bool, np.bool_)):
        return
    else:
        array = np.asarray(value)
        if array.dtype.kind in "iuf":
            assert np.isfinite(array).all(), f"{name} is not finite: {value!r}"


def assert_single_outputs_finite(env: FlowCoverageEnv, observations: dict, infos: dict, rewards: dict | None) -> None:
    for agent, obs in observations.items():
        assert env.observation_space(agent).contains(obs), f"observation of {agent} outside its space: {obs}"
    assert_finite_numbers("infos", infos)
    assert_finite_numbers("rewards", rewards or {})
    assert_finite_numbers("state()", env.state())
    assert env.state_space.contains(env.state())


def actions_arrays(shape: tuple[int, ...]) -> st.SearchStrategy[np.ndarray]:
    return st.one_of(
        hnp.arrays(np.float64, shape, elements=action_value),
        hnp.arrays(np.float32, shape, elements=st.one_of(st.floats(-2.0, 2.0, width=32), st.floats(width=32))),
    )


@settings(max_examples=60, deadline=None)
@given(
    action_mode=st.sampled_from(ACTION_MODES),
    seed=st.integers(0, 2**32),
    steps=st.lists(actions_arrays((N, 2)), min_size=1, max_size=3),
    as_lists=st.booleans(),
)
def test_any_action_is_refused_by_agent_or_gives_finite_outputs(
    action_mode: str, seed: int, steps: list[np.ndarray], as_lists: bool
) -> None:
    env = single_env(action_mode)
    observations, infos = env.reset(seed=seed)
    assert_single_outputs_finite(env, observations, infos, None)
    for action in steps:
        actions = {agent: action[i].tolist() if as_lists else action[i] for i, agent in enumerate(env.agents)}
        bad = [agent for i, agent in enumerate(env.agents) if not np.isfinite(action[i]).all()]
        cycle = env.cycle
        if bad:
            with pytest.raises(ValueError, match=f"action of '{bad[0]}' contains NaN or inf"):
                env.step(actions)
            assert env.cycle == cycle
            continue
        observations, rewards, _, _, infos = env.step(actions)
        assert_single_outputs_finite(env, observations, infos, rewards)


@settings(max_examples=40, deadline=None)
@given(
    action_mode=st.sampled_from(ACTION_MODES),
    seed=st.integers(0, 2**32),
    steps=st.lists(actions_arrays((2, N, 2)), min_size=1, max_size=3),
)
def test_any_batched_action_is_refused_by_copy_and_agent_or_gives_finite_outputs(
    action_mode: str, seed: int, steps: list[np.ndarray]
) -> None:
    env = batched_env(action_mode)
    env.reset(seed=seed)
    for action in steps:
        bad = np.argwhere(~np.isfinite(action).all(axis=-1))
        cycle = env.cycle.copy()
        if len(bad):
            b, i = bad[0]
            with pytest.raises(ValueError, match=f"copy {b} agent 'asv_{i}' contains NaN or inf"):
                env.step(action)
            np.testing.assert_array_equal(env.cycle, cycle)
            continue
        obs, rewards, _, _, infos = env.step(action)
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        assert_finite_numbers("infos", infos)
        assert_finite_numbers("state()", env.state())


#: overrides of a few numeric fields, each either plausible or any float at all
overrides_strategy = st.fixed_dictionaries(
    {},
    optional={
        "n_vessels": st.one_of(st.integers(-1, 5), any_float),
        "control_period": plausible_or_any,
        "boundary_penalty": plausible_or_any,
        "current": st.tuples(st.one_of(st.floats(-1.0, 1.0), any_float), st.floats(-1.0, 1.0)).map(
            lambda xy: {"kind": "constant", "velocity_xy": xy}
        ),
        "density": st.lists(st.one_of(st.floats(0.0, 2.0), any_float), min_size=9, max_size=9).map(
            lambda weights: {"weights": tuple(weights)}
        ),
    },
)


@settings(max_examples=60, deadline=None)
@given(overrides=overrides_strategy, seed=st.integers(0, 2**32))
def test_any_scenario_override_is_refused_or_gives_a_finite_episode(overrides: dict[str, Any], seed: int) -> None:
    try:
        config = make_scenario("still_water", grid_cells=16, max_cycles=50, **overrides)
    except (TypeError, ValueError):
        event("refused")
        return
    event("accepted")
    env = parallel_env(scenario=config)
    observations, infos = env.reset(seed=seed)
    assert_single_outputs_finite(env, observations, infos, None)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        actions = {agent: rng.uniform(-1.0, 1.0, 2) for agent in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        assert_single_outputs_finite(env, observations, infos, rewards)
        assert all(math.isfinite(info["coverage_cost"]) and info["coverage_cost"] >= 0.0 for info in infos.values())
