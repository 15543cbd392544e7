"""The batched environment: copy k seeded with seed + k follows the single env seeded with seed + k."""

from __future__ import annotations

import numpy as np
import pytest

from flowcov_env import parallel_env
from flowcov_env.batched import BatchedFlowCoverageEnv

SMALL = {"grid_cells": 20, "max_cycles": 12}


def _single_runs(scenario, seed, copies, actions, **kwargs):
    """Per copy: the observations, rewards, truncations and costs of the single env, auto-reset like the batch."""
    runs = []
    for k in range(copies):
        env = parallel_env(scenario=scenario, **kwargs)
        obs, _ = env.reset(seed=seed + k)
        trace = [np.stack(list(obs.values()))]
        for step_actions in actions:
            obs, rewards, _, truncations, infos = env.step(
                {a: step_actions[k, i] for i, a in enumerate(env.possible_agents)}
            )
            record = {
                "obs": np.stack(list(obs.values())),
                "rewards": np.array(list(rewards.values())),
                "truncated": np.array(list(truncations.values())),
                "cost": infos["asv_0"]["coverage_cost"],
                "centroid": np.stack([info["centroid"] for info in infos.values()]),
            }
            if not env.agents:
                obs, _ = env.reset()
                record["next_obs"] = np.stack(list(obs.values()))
            else:
                record["next_obs"] = record["obs"]
            trace.append(record)
        runs.append(trace)
    return runs


@pytest.mark.parametrize("scenario", ["default", "still_water", "gauss_markov", "zuo2016"])
def test_copies_replay_the_single_env_bit_for_bit(scenario):
    copies, steps, seed = 3, 26, 40  # 26 steps span two automatic resets at max_cycles = 12
    kwargs = dict(SMALL, parameter_spread=0.1, density={"random_weights": True, "centre_jitter": 0.2})
    rng = np.random.default_rng(1)
    n = 8
    actions = rng.uniform(-1.2, 1.2, size=(steps, copies, n, 2))
    singles = _single_runs(scenario, seed, copies, actions, **kwargs)
    batch = BatchedFlowCoverageEnv(copies, scenario=scenario, **kwargs)
    obs, _ = batch.reset(seed=seed)
    for k in range(copies):
        np.testing.assert_array_equal(obs[k], singles[k][0])
    for t in range(steps):
        obs, rewards, terminated, truncated, infos = batch.step(actions[t])
        assert not terminated.any()
        for k in range(copies):
            record = singles[k][t + 1]
            np.testing.assert_array_equal(infos["final_observation"][k], record["obs"])
            np.testing.assert_array_equal(rewards[k], record["rewards"])
            np.testing.assert_array_equal(truncated[k], record["truncated"])
            assert infos["coverage_cost"][k] == record["cost"]
            np.testing.assert_array_equal(infos["centroid"][k], record["centroid"])
            np.testing.assert_array_equal(obs[k], record["next_obs"])


def test_velocity_mode_and_local_reward_replay():
    kwargs = dict(SMALL, action_mode="velocity", reward="local", observation_extras=("centroid",))
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, size=(15, 2, 8, 2))
    singles = _single_runs("default", 9, 2, actions, **kwargs)
    batch = BatchedFlowCoverageEnv(2, scenario="default", **kwargs)
    batch.reset(seed=9)
    for t in range(15):
        obs, rewards, _, _, infos = batch.step(actions[t])
        for k in range(2):
            np.testing.assert_array_equal(rewards[k], singles[k][t + 1]["rewards"])
            np.testing.assert_array_equal(obs[k], singles[k][t + 1]["next_obs"])


@pytest.mark.parametrize("scenario", ["default", "still_water"])
def test_parallel_and_serial_kernels_agree(scenario):
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, size=(6, 20, 8, 2))
    results = []
    for parallel in (False, True):
        env = BatchedFlowCoverageEnv(20, scenario=scenario, grid_cells=24, parallel=parallel)
        env.reset(seed=0)
        results.append([env.step(a)[:2] for a in actions])
    for (obs_a, rew_a), (obs_b, rew_b) in zip(*results, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)


def test_state_and_step_dict_match_the_arrays_api():
    one, two = (BatchedFlowCoverageEnv(2, scenario="default", **SMALL) for _ in range(2))
    one.reset(seed=3)
    two.reset(seed=3)
    single = parallel_env(scenario="default", **SMALL)
    single.reset(seed=4)
    np.testing.assert_array_equal(one.state()[1], single.state())
    actions = np.random.default_rng(0).uniform(-1, 1, (2, 8, 2))
    obs, rewards, _, truncated, _ = one.step(actions)
    obs_d, rewards_d, _, truncated_d, _ = two.step_dict({a: actions[:, i] for i, a in enumerate(two.possible_agents)})
    for i, agent in enumerate(one.possible_agents):
        np.testing.assert_array_equal(obs_d[agent], obs[:, i])
        np.testing.assert_array_equal(rewards_d[agent], rewards[:, i])
        np.testing.assert_array_equal(truncated_d[agent], truncated[:, i])
    assert one.observation_space("asv_0").contains(obs[0, 0])


def test_bad_input_is_refused():
    env = BatchedFlowCoverageEnv(2, scenario="default", grid_cells=16)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 8, 2)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(num_envs, n_agents, 2\)"):
        env.step(np.zeros((2, 8, 3)))
    bad = np.zeros((2, 8, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="copy 1 agent 'asv_3'"):
        env.step(bad)
    with pytest.raises(ValueError, match="missing"):
        env.step_dict({"asv_0": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="num_envs"):
        BatchedFlowCoverageEnv(0)
    with pytest.raises(ValueError, match="seeds"):
        env.reset(seed=[1, 2, 3])


def test_numerical_failure_truncates_only_that_copy():
    env = BatchedFlowCoverageEnv(3, scenario="default", grid_cells=16, on_numerical_failure="truncate")
    env.reset(seed=1)
    env.simulation.coefficients[1, :, 2] = 1e-9  # copy 1: a yaw inertia no physics step can integrate
    obs, rewards, _, truncated, infos = env.step(np.ones((3, 8, 2)))
    assert infos["numerical_failure"].tolist() == [False, True, False]
    assert truncated[1].all() and not truncated[0].any() and not truncated[2].any()
    assert np.all(rewards[1] < 0.0) and np.all(np.isfinite(obs))  # the last good state's reward, not a perfect 0
    assert env.cycle.tolist() == [1, 0, 1]  # copy 1 was reset automatically
