"""The batched env's SB3 VecEnv gives what training/sb3_adaptor.py gives over single envs."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from flowcov_env import parallel_env  # noqa: E402
from flowcov_env.sb3_vec_env import FlowCoverageVecEnv  # noqa: E402
from training.sb3_adaptor import ParallelEnvVecEnv  # noqa: E402

KWARGS = {"grid_cells": 16, "max_cycles": 7}


def test_rows_infos_and_seeds_match_the_adaptor():
    copies, n = 3, 8
    batched = FlowCoverageVecEnv(copies, scenario="default", **KWARGS)
    adaptor = ParallelEnvVecEnv([functools.partial(parallel_env, scenario="default", **KWARGS) for _ in range(copies)])
    assert batched.num_envs == adaptor.num_envs == copies * n
    assert batched.observation_space == adaptor.observation_space
    assert batched.seed(5) == adaptor.seed(5)
    np.testing.assert_array_equal(batched.reset(), adaptor.reset())
    rng = np.random.default_rng(0)
    for _ in range(16):  # two episode ends
        actions = rng.uniform(-1, 1, (copies * n, 2)).astype(np.float32)
        obs_a, rew_a, done_a, info_a = batched.step(actions)
        obs_b, rew_b, done_b, info_b = adaptor.step(actions)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(done_a, done_b)
        for a, b in zip(info_a, info_b):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert a["coverage_cost"] == b["coverage_cost"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
    batched.close()
    adaptor.close()


def test_full_infos_and_ppo_smoke():
    from stable_baselines3 import PPO

    venv = FlowCoverageVecEnv(2, scenario="still_water", full_infos=True, **KWARGS)
    venv.seed(0)
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((venv.num_envs, 2), dtype=np.float32))
    assert {"cell_cost", "cell_mass", "position", "centroid", "numerical_failure"} <= set(infos[0])
    with pytest.raises(ValueError, match="num_envs"):
        venv.step(np.zeros((3, 2)))
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=2 * venv.num_envs * 8)
