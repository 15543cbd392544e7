"""The spatial-flow presets (double gyre, vortex) and metric kind "reach" wired into the env."""

from __future__ import annotations

import functools
import types

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test

import flowcov_env
from flowcov_env import BatchedFlowCoverageEnv, make_scenario, parallel_env
from flowcov_env.currents import DoubleGyre, LambOseenVortex
from flowcov_env.validation import FieldValueError

SPATIAL = ["double_gyre", "vortex"]
FAST = {"grid_cells": 16, "max_cycles": 40}


@pytest.mark.parametrize("scenario", SPATIAL)
def test_parallel_api(scenario):
    parallel_api_test(parallel_env(scenario=scenario, **FAST), num_cycles=50)


@pytest.mark.parametrize("scenario", SPATIAL)
def test_parallel_seed(scenario):
    parallel_seed_test(functools.partial(parallel_env, scenario=scenario, **FAST), num_cycles=30)


@pytest.mark.parametrize("scenario", SPATIAL)
def test_max_cycles(scenario):
    module = types.SimpleNamespace(
        parallel_env=functools.partial(flowcov_env.parallel_env, scenario=scenario, grid_cells=16),
        env=functools.partial(flowcov_env.env, scenario=scenario, grid_cells=16),
    )
    max_cycles_test(module)


@pytest.mark.parametrize("scenario", SPATIAL)
def test_presets_hold_station_and_register(scenario):
    config = make_scenario(scenario)
    assert config.metric.kind == "reach" and config.metric.speed == 1.0
    assert config.current.max_speed(config.episode_duration) < config.metric.speed <= config.vessel.max_surge_speed
    assert config.region == (0.0, 60.0, 0.0, 60.0) and config.max_cycles == 400 and config.grid_cells == 64
    env_id = {"double_gyre": "flowcov/DoubleGyre-v0", "vortex": "flowcov/Vortex-v0"}[scenario]
    assert pettingzoo.make("parallel", env_id, grid_cells=16).config.name == scenario


def test_preset_currents():
    gyre = make_scenario("double_gyre").current
    assert isinstance(gyre, DoubleGyre) and gyre.period == 600.0
    assert gyre.max_speed(400.0) == pytest.approx(0.3)
    vortex = make_scenario("vortex").current
    assert isinstance(vortex, LambOseenVortex) and vortex.core_radius == 10.0 and vortex.centre == (30.0, 30.0)
    assert vortex.peak_swirl_speed == pytest.approx(0.3, rel=0.01) and 0 < np.hypot(*vortex.background) < 0.1


@pytest.mark.parametrize("scenario", SPATIAL)
def test_short_episode_is_finite(scenario):
    env = parallel_env(scenario=scenario, grid_cells=16, max_cycles=15, reward="difference")
    obs, infos = env.reset(seed=3)
    rng = np.random.default_rng(0)
    while env.agents:
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        assert all(np.isfinite(r) for r in rewards.values())
        assert all(np.isfinite(info["coverage_cost"]) for info in infos.values())


@pytest.mark.parametrize("scenario", SPATIAL)
def test_batched_step(scenario):
    envs = BatchedFlowCoverageEnv(num_envs=3, scenario=scenario, grid_cells=16, max_cycles=10)
    obs, _ = envs.reset(seed=0)
    actions = np.random.default_rng(1).uniform(-1, 1, (3, envs.config.n_vessels, 2))
    for _ in range(3):
        out = envs.step(actions)
        assert np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))


def test_reach_refuses_a_current_stronger_than_u():
    """A current stronger than U: the travel time is not defined upstream, so the scenario is refused (it once only
    warned, and the unreached points left H, a fleet hiding downstream paying H = 0).
    """
    with pytest.raises(FieldValueError, match=r"metric\.speed U = 1\.0 m/s does not beat the current"):
        parallel_env(
            scenario="default",
            grid_cells=16,
            current={"kind": "constant", "velocity_xy": (1.2, 0.0)},
            metric={"kind": "reach", "speed": 1.0},
        )


def test_override_to_a_spatial_current():
    config = make_scenario("default", current={"kind": "double_gyre", "amplitude": 0.1}, metric={"kind": "reach"})
    assert isinstance(config.current, DoubleGyre) and config.metric.kind == "reach"
    env = parallel_env(scenario="default", grid_cells=16, current={"kind": "vortex"}, metric={"kind": "reach"})
    env.reset(seed=0)
    _, rewards, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all(np.isfinite(r) for r in rewards.values())
    euclidean = make_scenario("default", current={"kind": "shear"}, metric={"kind": "euclidean"})
    assert euclidean.metric.kind == "euclidean"
    make_scenario("default", current={"kind": "tidal_stream"}, metric={"kind": "reach"})


def test_warped_with_a_spatial_current_is_refused():
    with pytest.raises(ValueError, match=r"metric\.kind.*reach"):
        make_scenario("default", current={"kind": "double_gyre"}, metric={"kind": "warped"})


def test_reach_metric_fields_are_checked():
    with pytest.raises(ValueError, match="stencil_radius"):
        make_scenario("vortex", metric={"stencil_radius": 0})
    with pytest.raises(ValueError, match="time_step"):
        make_scenario("double_gyre", metric={"time_step": -1.0})
    with pytest.raises(TypeError, match="time_step"):
        make_scenario("double_gyre", metric={"time_step": "fast"})
    with pytest.raises(ValueError, match="metric.speed"):
        make_scenario("vortex", metric={"speed": 2.0})
    assert make_scenario("vortex", metric={"stencil_radius": 3}).metric.stencil_radius == 3
