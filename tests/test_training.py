"""Train → resume → load → compare on a tiny problem, seeded determinism, and bootstrapping at truncation.

Everything runs on a 16 × 16 grid with 20-decision episodes so the whole file takes well under a minute;
training to a good policy is the recipe's job (README.md, "Training (recipe)"), not these tests'.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import obs_as_tensor

from flowcov_env import parallel_env
from training import compare, train
from training.envs import (WaypointConfig, WaypointGeometry, batched_available, linear_surge, make_vec_env, resolve_scenario,
                           scenario_to_data, waypoint_guidance, waypoint_targets)
from training.policies import SB3Policy

pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

TINY_ENV = ["grid_cells=16", "max_cycles=20"]
TINY_PARAMS = ["n_steps=64", "batch_size=128", "n_epochs=2", "eval_freq=512", "save_freq=512", "n_envs=1"]


def _train(tmp_path: Path, *extra: str, timesteps: int = 1024) -> Path:
    return train.main(["--algo", "ppo", "--scenario", "still_water", "--seed", "3", "--timesteps", str(timesteps),
                       "--log-folder", str(tmp_path), "--env-kwargs", *TINY_ENV, "--hyperparams", *TINY_PARAMS, *extra])


def _weights(run_dir: Path, name: str = "model.zip") -> dict[str, torch.Tensor]:
    return PPO.load(str(run_dir / name), device="cpu").policy.state_dict()


def test_smoke_train_resume_compare(tmp_path: Path) -> None:
    run_dir = _train(tmp_path, timesteps=1024)
    assert run_dir == tmp_path / "ppo" / "still_water_1"
    for name in ("model.zip", "best_model.zip", "evaluations.npz", "config.yml", "args.yml", "vecnormalize.pkl"):
        assert (run_dir / name).exists(), name
    assert any((run_dir / "tb").rglob("events.out.tfevents.*"))
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["env_config"]["grid_cells"] == 16 and config["env_config"]["action_mode"] == "velocity"
    assert config["hyperparams"]["n_steps"] == 64 and config["n_timesteps"] == 1024
    model_path, vecnormalize, _ = train.last_checkpoint(run_dir)
    assert model_path.name == "rl_model_1024_steps.zip" and vecnormalize is not None

    resumed = train.main(["--resume", str(run_dir), "--timesteps", "2048", "--no-progress-bar"])
    assert resumed == run_dir
    assert PPO.load(str(run_dir / "model.zip"), device="cpu").num_timesteps == 2048
    assert train.last_checkpoint(run_dir)[0].name == "rl_model_2048_steps.zip"
    assert len(yaml.safe_load((run_dir / "config.yml").read_text())["training_sessions"]) == 2
    assert _train(tmp_path, "--no-progress-bar", timesteps=512).name == "still_water_2"  # numbered folders

    policy = SB3Policy.load(run_dir)
    assert policy.waypoint == WaypointConfig.from_data(train.load_hyperparams("ppo", "still_water")["waypoint"])
    assert policy.waypoint.hold == 10  # the still_water entry of ppo.yml
    env = policy.make_env("still_water", grid_cells=16, max_cycles=20)
    observations, _ = env.reset(seed=0)
    actions = policy.act(observations)
    assert set(actions) == set(env.possible_agents)
    assert all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in actions.values())
    assert policy.act(observations).keys() == actions.keys()
    with pytest.raises(ValueError, match="action_mode"):
        policy.check_env(parallel_env(scenario="still_water", grid_cells=16))

    out = compare.main([str(run_dir), "--scenario", "still_water", "--seeds", "0", "1", "--env-kwargs", *TINY_ENV,
                        "--baselines", "drift", "random", "--out", str(tmp_path / "cmp"), "--gif-every", "10",
                        "--reference-samples", "2", "--restarts", "2", "--iterations", "10", "--no-progress"])
    for name in ("results.md", "results.csv", "cost_ratio.png", "learning_curves.png", "still_water_1.gif", "compare.yml"):
        assert (out / name).exists(), name
    table = (out / "results.md").read_text()
    for row in ("| drift |", "| random |", "| ppo still_water_1 |"):
        assert row in table


def test_seeded_runs_are_identical(tmp_path: Path) -> None:
    first = _train(tmp_path / "a", "--no-progress-bar")
    second = _train(tmp_path / "b", "--no-progress-bar")
    a, b = _weights(first), _weights(second)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    other = train.main(["--algo", "ppo", "--scenario", "still_water", "--seed", "4", "--timesteps", "1024",
                        "--log-folder", str(tmp_path / "c"), "--env-kwargs", *TINY_ENV, "--hyperparams", *TINY_PARAMS,
                        "--no-progress-bar"])
    c = _weights(other)
    assert not all(torch.equal(a[k], c[k]) for k in a)


class _TruncationProbe(BaseCallback):
    """Records, at every truncated step, the raw reward and what the rollout buffer stores for that row."""

    def __init__(self) -> None:
        super().__init__()
        self.pending: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.checked = 0

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        rows = [i for i, (info, done) in enumerate(zip(infos, dones)) if done and info.get("TimeLimit.truncated")]
        if rows:
            terminal = np.stack([infos[i]["terminal_observation"] for i in rows])
            self.pending.append((self.model.rollout_buffer.pos, np.array(rows), self.locals["rewards"][rows].copy(),
                                 terminal))
        return True

    def _on_rollout_end(self) -> None:
        buffer, gamma = self.model.rollout_buffer, self.model.gamma
        for pos, rows, raw, terminal in self.pending:
            with torch.no_grad():
                values = self.model.policy.predict_values(obs_as_tensor(terminal, self.model.device)).numpy().ravel()
            np.testing.assert_allclose(buffer.rewards[pos, rows], raw + gamma * values, rtol=1e-5, atol=1e-6)
            self.checked += len(rows)
        self.pending = []


def test_truncation_is_bootstrapped_in_the_train_pipeline(tmp_path: Path) -> None:
    probe = _TruncationProbe()
    train.train("ppo", "still_water", seed=0, timesteps=512, env_kwargs={"grid_cells": 16, "max_cycles": 20},
                hyperparams={"n_steps": 64, "batch_size": 128, "n_epochs": 1, "n_envs": 1}, log_folder=tmp_path,
                progress_bar=False, callbacks=[probe])
    assert probe.checked >= 8 * 3  # 64 decisions per rollout, 20 per episode: 3 truncations × 8 vessels each


def test_vec_env_rows_and_truncation_info() -> None:
    venv = make_vec_env("still_water", {"grid_cells": 16, "max_cycles": 3}, n_envs=2, seed=5)
    try:
        assert venv.num_envs == 16
        venv.reset()
        for _ in range(3):
            _, _, dones, infos = venv.step(np.zeros((16, 2), dtype=np.float32))
        assert dones.all() and all(i["TimeLimit.truncated"] and "terminal_observation" in i and "episode" in i for i in infos)
    finally:
        venv.close()


@pytest.mark.skipif(not batched_available(), reason="flowcov_env.sb3_vec_env not installed")
def test_batched_vec_env_trains_like_the_adaptor(tmp_path: Path) -> None:
    venv = make_vec_env("still_water", {"grid_cells": 16, "max_cycles": 3}, n_envs=2, seed=5, vec_env="batched")
    reference = make_vec_env("still_water", {"grid_cells": 16, "max_cycles": 3}, n_envs=2, seed=5)
    try:
        np.testing.assert_array_equal(venv.reset(), reference.reset())
    finally:
        venv.close()
        reference.close()
    run_dir = _train(tmp_path, "--vec-env", "batched", "--no-progress-bar", timesteps=512)
    assert (run_dir / "model.zip").exists()


def test_configuration_is_plain_data_and_safe() -> None:
    config = resolve_scenario("default", {"grid_cells": 16, "vessel": {"thrust_max": 2.0}})
    data = scenario_to_data(config)
    assert yaml.safe_load(yaml.safe_dump(data)) == data
    assert data["current"]["kind"] == "rotary_tidal"
    rebuilt = resolve_scenario("default", {k: v for k, v in data.items() if k != "name"})
    assert rebuilt == config
    assert train.parse_key_values(["a=1", "b={c: [1, 2]}", "d=velocity"]) == {"a": 1, "b": {"c": [1, 2]}, "d": "velocity"}
    kwargs = train.resolve_policy_kwargs({"activation_fn": "relu", "net_arch": {"pi": [8], "vf": [8]}})
    assert kwargs["activation_fn"] is torch.nn.ReLU
    with pytest.raises(ValueError, match="activation_fn"):
        train.resolve_policy_kwargs({"activation_fn": "__import__('os')"})
    hyper = train.load_hyperparams("ppo", "still_water", overrides={"policy_kwargs": {"net_arch": [8]}})
    assert hyper["policy_kwargs"]["net_arch"] == [8] and hyper["policy_kwargs"]["activation_fn"] == "tanh"
    assert train.load_hyperparams("sac", "default")["env_kwargs"]["action_mode"] == "velocity"


def test_linear_surge_has_one_slope_through_zero() -> None:
    b = np.array([[-1.0, 0.3], [-0.25, -1.0], [-0.1, 0.0], [0.0, 0.0], [0.6, 1.0]], dtype=np.float32)
    a = linear_surge(b)
    np.testing.assert_allclose(a[:, 0], [-1.0, -1.0, -0.4, 0.0, 0.6])
    np.testing.assert_array_equal(a[:, 1], b[:, 1])
    speed = np.where(a[:, 0] < 0, 0.25, 1.0) * a[:, 0]  # the env's velocity-mode surge scaling
    np.testing.assert_allclose(speed[1:], b[1:, 0])  # u* ∝ b₀ on [-1/4, 1]


def _observation(x: float, y: float, heading: float) -> np.ndarray:
    """A still_water observation row with only position (Q mapped to [-1, 1]²) and heading filled in."""
    obs = np.zeros(25, dtype=np.float32)
    obs[0:4] = [(x - 30.0) / 30.0, (y - 30.0) / 30.0, np.cos(heading), np.sin(heading)]
    return obs


def test_waypoint_guidance_holds_at_zero_and_steers_by_line_of_sight() -> None:
    geometry = WaypointGeometry.from_config(resolve_scenario("still_water"))
    assert geometry.centre == (30.0, 30.0) and geometry.half_extent == (30.0, 30.0)
    config = WaypointConfig()
    obs = np.stack([_observation(10.0, 20.0, 0.0)] * 4)
    outputs = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 0.5]])
    targets = waypoint_targets(outputs, obs, geometry, config)
    np.testing.assert_allclose(targets, [[10, 20], [20, 20], [0, 20], [10, 25]], atol=1e-5)
    actions = waypoint_guidance(targets, obs, geometry, config)
    np.testing.assert_array_equal(actions[0], [0.0, 0.0])  # output 0: hold still
    np.testing.assert_allclose(actions[1], [0.6 / 1.2, 0.0], atol=1e-6)  # ahead, 10 m: cruise speed, no turn
    np.testing.assert_allclose(np.abs(actions[2]), [0.0, 1.0], atol=1e-6)  # behind: turn in place (|e| = π, clipped)
    np.testing.assert_allclose(actions[3], [0.0, 1.0], atol=1e-6)  # abeam to port: cos e = 0, turn left
    near = waypoint_targets(np.array([[0.06, 0.0]]), obs[:1], geometry, config)  # 0.6 m: inside the ramp
    assert 0.0 < waypoint_guidance(near, obs[:1], geometry, config)[0, 0] < 0.1 * 0.6 / 1.2
    with pytest.raises(ValueError, match="unknown waypoint keys"):
        WaypointConfig.from_data({"hold": 5, "horizon": 3})
    with pytest.raises(ValueError, match="hold"):
        WaypointConfig(hold=0)
    with pytest.raises(ValueError, match="no action_transform"):
        make_vec_env("still_water", {"action_mode": "velocity", "grid_cells": 16}, waypoint={}, action_transform="linear_surge")


def test_waypoint_vec_env_holds_each_decision_and_matches_the_policy(tmp_path: Path) -> None:
    kwargs = {"action_mode": "velocity", "grid_cells": 16, "max_cycles": 20}
    venv = make_vec_env("still_water", kwargs, n_envs=1, seed=0, waypoint={"hold": 5})
    try:
        obs = venv.reset()
        for k in range(4):  # 20 env decisions = 4 policy decisions of 5
            previous = obs
            obs, rewards, dones, infos = venv.step(np.zeros((8, 2), dtype=np.float32))
            assert dones.all() == (k == 3)
        terminal = np.stack([i["terminal_observation"] for i in infos])
        np.testing.assert_allclose(terminal[:, 0:4], previous[:, 0:4], atol=1e-6)  # output 0 holds still (at rest)
        assert np.allclose(terminal[:, -1], 1.0) and np.allclose(previous[:, -1], 15 / 20)  # time feature
    finally:
        venv.close()

    run_dir = _train(tmp_path, "waypoint={hold: 5}", "--no-progress-bar", timesteps=256)
    policy = SB3Policy.load(run_dir)
    assert policy.waypoint.hold == 5
    calls = []
    predict = policy.model.predict
    policy.model.predict = lambda *a, **k: calls.append(1) or predict(*a, **k)
    env = policy.make_env("still_water", grid_cells=16, max_cycles=20)
    observations, _ = env.reset(seed=0)
    policy.reset(0)
    for _ in range(10):
        observations, *_ = env.step(policy.act(observations))
    assert len(calls) == 2  # one network decision per hold
    policy.check_env(env)
    with pytest.raises(ValueError, match="training region"):
        policy.check_env(policy.make_env("still_water", grid_cells=16, region=(0.0, 100.0, 0.0, 100.0)))
    venv = make_vec_env("still_water", kwargs, n_envs=1, seed=0, waypoint={"hold": 5})
    try:  # the same two decisions through the training wrapper reach the same state
        obs = venv.reset()
        for _ in range(2):
            obs, *_ = venv.step(predict(obs, deterministic=True)[0])
    finally:
        venv.close()
    np.testing.assert_allclose(obs, np.stack([observations[a] for a in env.possible_agents]), atol=1e-5)
