"""The batched env's SB3 VecEnv: rows, seeds, infos and episode ends are the single envs' own."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from flowcov_env import parallel_env  # noqa: E402
from flowcov_env.sb3_vec_env import FlowCoverageVecEnv  # noqa: E402

KWARGS = {"grid_cells": 16, "max_cycles": 7}


@pytest.mark.parametrize("action_mode", ["thrust", "waypoint"])
def test_rows_infos_and_seeds_are_the_single_envs(action_mode):
    copies, n = 3, 8
    kwargs = {**KWARGS, "action_mode": action_mode}
    if action_mode == "waypoint":
        kwargs.update(max_cycles=14, waypoint={"hold": 2.0})
    batched = FlowCoverageVecEnv(copies, scenario="default", **kwargs)
    singles = [parallel_env(scenario="default", **kwargs) for _ in range(copies)]
    assert batched.num_envs == copies * n
    assert batched.observation_space == singles[0].observation_space("asv_0")
    assert batched.seed(5) == [5 + row // n for row in range(copies * n)]
    first = np.concatenate([np.stack(list(s.reset(seed=5 + k)[0].values())) for k, s in enumerate(singles)])
    np.testing.assert_array_equal(batched.reset(), first)
    rng = np.random.default_rng(0)
    for _ in range(16):  # two episode ends
        actions = rng.uniform(-1, 1, (copies * n, 2)).astype(np.float32)
        obs, rewards, dones, infos = batched.step(actions)
        for k, single in enumerate(singles):
            rows = slice(k * n, (k + 1) * n)
            o, r, _, truncated, info = single.step(dict(zip(single.possible_agents, actions[rows], strict=True)))
            ended = all(truncated.values())
            np.testing.assert_array_equal(np.array(list(r.values()), dtype=np.float32), rewards[rows])
            assert dones[rows].tolist() == [ended] * n
            for i, agent in enumerate(single.possible_agents):
                row = infos[k * n + i]
                assert row["coverage_cost"] == info[agent]["coverage_cost"]
                assert row["TimeLimit.truncated"] == ended
                if ended:
                    np.testing.assert_array_equal(row["terminal_observation"], o[agent])
            if ended:
                o, _ = single.reset()  # the batched copy reset itself, continuing its generator
            np.testing.assert_array_equal(np.stack(list(o.values())), obs[rows])
    batched.close()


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


def test_a_snapshot_continues_the_simulation_bit_for_bit():
    venv = FlowCoverageVecEnv(2, scenario="gauss_markov", **KWARGS)  # a stochastic current: generators matter
    venv.seed(1)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (10, venv.num_envs, 2)).astype(np.float32)
    for k in range(3):
        venv.step(actions[k])
    snapshot = venv.get_state()
    later = [venv.step(a) for a in actions[3:]]
    other = FlowCoverageVecEnv(2, scenario="gauss_markov", **KWARGS)
    other.set_state(snapshot)
    for a, expected in zip(actions[3:], later, strict=True):
        got = other.step(a)
        for x, y in zip(got[:3], expected[:3], strict=True):
            np.testing.assert_array_equal(x, y)
