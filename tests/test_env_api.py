"""PettingZoo conventions: the shipped API, seed and max-cycles tests on every scenario, AEC, registry, render."""

from __future__ import annotations

import functools
import types

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test

import flowcov_env
from flowcov_env import SCENARIOS, parallel_env

SCENARIO_NAMES = sorted(SCENARIOS)
FAST = {"grid_cells": 24}  # the checkers run hundreds of steps; the physics is unchanged by the grid


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
def test_parallel_api(scenario):
    parallel_api_test(parallel_env(scenario=scenario, **FAST), num_cycles=120)


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
def test_parallel_seed(scenario):
    parallel_seed_test(functools.partial(parallel_env, scenario=scenario, **FAST), num_cycles=60)


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
def test_max_cycles(scenario):
    module = types.SimpleNamespace(
        parallel_env=functools.partial(flowcov_env.parallel_env, scenario=scenario, **FAST),
        env=functools.partial(flowcov_env.env, scenario=scenario, **FAST),
    )
    max_cycles_test(module)


@pytest.mark.parametrize("scenario", ["default", "still_water"])
def test_aec_api(scenario):
    api_test(flowcov_env.env(scenario=scenario, max_cycles=30, **FAST), num_cycles=40)


def test_registry_and_plain_import_find_the_env():
    assert "flowcov/FlowCoverage-v0" in pettingzoo.parallel_registry
    env = pettingzoo.make("parallel", "flowcov/StillWater-v0", grid_cells=16)
    assert isinstance(env, flowcov_env.FlowCoverageEnv)
    assert env.config.name == "still_water"
    aec = pettingzoo.make("aec", "flowcov/FlowCoverage-v0", max_cycles=5)
    aec.reset(seed=0)
    assert aec.agent_selection == "asv_0"
    assert flowcov_env.raw_env is flowcov_env.FlowCoverageEnv
    assert set(flowcov_env.FlowCoverageEnv.metadata) >= {"render_modes", "name", "render_fps", "is_parallelizable"}


def test_spaces_and_layout():
    env = parallel_env(grid_cells=16)
    obs, infos = env.reset(seed=1)
    n = env.config.n_vessels
    assert env.observation_space("asv_0").shape == (11 + 2 * (n - 1),)
    assert env.observation_layout.size == env.observation_space("asv_0").shape[0]
    m = env.config.density.n_kernels
    assert env.state().shape == env.state_space.shape == (8 * n + 3 * m + 3,)
    assert np.all(np.isfinite(env.state_space.low)) and np.all(np.isfinite(env.state_space.high))
    assert env.state_space.contains(env.state())
    assert all(o.dtype == np.float32 for o in obs.values())
    decoded = env.observation_layout.unpack(obs["asv_3"], env.observation_scales)
    eta, nu = env.vessel_states
    np.testing.assert_allclose(decoded["position"], eta[3, :2], rtol=1e-5)
    np.testing.assert_allclose(decoded["heading"], eta[3, 2], atol=1e-5)
    np.testing.assert_allclose(decoded["body_velocity"], nu[3], atol=1e-6)
    np.testing.assert_allclose(decoded["density"], env.density(eta[3, :2]), rtol=1e-5)
    np.testing.assert_allclose(decoded["current"], env.current(eta[3, :2]), rtol=1e-5, atol=1e-7)
    # neighbours are sorted by distance and relative to the vessel
    distances = np.linalg.norm(decoded["neighbours"], axis=-1)
    assert np.all(np.diff(distances) >= -1e-4)
    others = np.delete(eta[:, :2], 3, axis=0) - eta[3, :2]
    np.testing.assert_allclose(np.sort(np.linalg.norm(others, axis=-1)), distances, rtol=1e-4)
    for info in infos.values():
        assert set(info) >= {"coverage_cost", "position", "cell_mass", "centroid"}


def test_starting_state_is_at_rest_inside_q():
    env = parallel_env(grid_cells=16)
    env.reset(seed=2)
    eta, nu = env.vessel_states
    x_min, x_max, y_min, y_max = env.region
    assert np.all(nu == 0.0)
    assert np.all((eta[:, 0] >= x_min) & (eta[:, 0] <= x_max) & (eta[:, 1] >= y_min) & (eta[:, 1] <= y_max))
    assert env.time == 0.0


def test_centroid_extra_and_reward_modes():
    env = parallel_env(grid_cells=16, observation_extras=("centroid",), reward="local")
    obs, _ = env.reset(seed=3)
    assert env.observation_space("asv_0").shape == (11 + 2 * 7 + 2,)
    decoded = env.observation_layout.unpack(obs["asv_1"], env.observation_scales)
    np.testing.assert_allclose(decoded["centroid"], env.partition_statistics().centroids[1], rtol=1e-4)
    _, rewards, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    team = -infos["asv_0"]["coverage_cost"] / env.cost_reference
    assert np.mean(list(rewards.values())) == pytest.approx(team, rel=1e-9)

    improvement = parallel_env(
        grid_cells=16, reward="improvement", current={"kind": "zero"}, metric={"kind": "euclidean"}
    )
    _, infos0 = improvement.reset(seed=3)
    _, rewards, _, _, infos1 = improvement.step({a: np.full(2, 0.5) for a in improvement.agents})
    expected = (infos0["asv_0"]["coverage_cost"] - infos1["asv_0"]["coverage_cost"]) / improvement.cost_reference
    assert rewards["asv_0"] == pytest.approx(expected)


def test_team_reward_is_minus_normalised_cost_and_boundary_penalty():
    env = parallel_env(
        grid_cells=16, current={"kind": "constant", "velocity_xy": (0.8, 0.0)}, metric={"kind": "euclidean"}
    )
    env.reset(seed=4)
    for _ in range(150):  # the current carries drifting vessels out of Q
        _, rewards, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    team = -infos["asv_0"]["coverage_cost"] / env.cost_reference
    eta, _ = env.vessel_states
    outside = eta[:, 0] > env.region[1]
    assert outside.any()
    for i, agent in enumerate(env.possible_agents):
        if outside[i]:
            assert rewards[agent] < team
        else:
            assert rewards[agent] == pytest.approx(team)


def test_public_analysis_api():
    env = parallel_env(grid_cells=32)
    env.reset(seed=5)
    eta, _ = env.vessel_states
    assert env.coverage_cost(eta[:, :2]) == pytest.approx(env.partition_statistics().total_cost)
    assert env.density(np.zeros((3, 4, 2))).shape == (3, 4)
    w = env.current(np.zeros((5, 2)), t=10.0)
    assert w.shape == (5, 2)
    np.testing.assert_allclose(w[0], env.config.current.uniform_velocity(np.zeros((0,)), 10.0))
    assert env.region == env.config.region and env.time == 0.0
    env.step({a: np.zeros(2) for a in env.agents})
    assert env.time == pytest.approx(env.config.control_period)


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
def test_seeded_episode_replays_bit_for_bit(scenario):
    def run():
        env = parallel_env(
            scenario=scenario,
            grid_cells=24,
            max_cycles=40,
            parameter_spread=0.1,
            density={"random_weights": True, "centre_jitter": 0.2},
        )
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(0)
        trace = [np.concatenate(list(obs.values()))]
        while env.agents:
            obs, rewards, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            trace.append(np.concatenate(list(obs.values()) + [np.array(list(rewards.values()), dtype=np.float32)]))
        return np.concatenate(trace)

    first, second = run(), run()
    assert first.tobytes() == second.tobytes()


def test_render_rgb_array_frame():
    env = parallel_env(grid_cells=24, render_mode="rgb_array")
    env.reset(seed=6)
    env.step({a: env.action_space(a).sample() for a in env.agents})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] >= 300 and frame.shape[1] >= 300
    assert frame.std() > 10  # not blank
    env.close()
    assert parallel_env(grid_cells=16).render() is None


def test_velocity_mode_tracks_its_setpoints():
    env = parallel_env(scenario="still_water", grid_cells=16, action_mode="velocity")
    env.reset(seed=7)
    for _ in range(60):
        env.step({a: np.array([0.5, 0.0]) for a in env.agents})
    _, nu = env.vessel_states
    np.testing.assert_allclose(nu[:, 0], 0.5 * env.config.speed_setpoint_max, rtol=1e-3)
    np.testing.assert_allclose(nu[:, 2], 0.0, atol=1e-9)


def test_help_shows_the_documentation():
    import pydoc

    import flowcov_env

    for factory in (flowcov_env.env, flowcov_env.parallel_env):
        text = pydoc.render_doc(factory, renderer=pydoc.plaintext)
        for section in ("Action Space", "Observation Space", "State", "Rewards", "Episode End", "Arguments"):
            assert f"## {section}" in text, section
