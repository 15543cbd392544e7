"""Tests for ``training.sb3_adaptor`` using a small toy ``ParallelEnv``.

The toy env moves one point per agent on a line; it is independent of
``flowcov_env`` so these tests only exercise the adaptor.
"""

from __future__ import annotations

import functools
from copy import deepcopy
from typing import Any

import numpy as np
import pytest
import torch
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from training.sb3_adaptor import ParallelEnvVecEnv, SubprocParallelEnvVecEnv

N_AGENTS = 3
OBS_SHAPE = (4,)
ACT_SHAPE = (2,)


class ToyLineEnv(ParallelEnv):
    """``n_agents`` points on a line, each pushed by its own 2-d action.

    Observation ``[position, target, t / max_cycles, agent_index / n_agents]``,
    reward ``-|position - target|``.  Truncated after ``max_cycles`` steps;
    optionally terminated (all agents) at step ``terminate_at``, or only agent 0
    terminated at step ``drop_agent_at`` (to test partial episode ends).
    ``reset(options={"start": x})`` puts every point at ``x``.
    """

    metadata = {"name": "toy_line_v0", "render_modes": ["rgb_array"]}

    def __init__(
        self,
        n_agents: int = N_AGENTS,
        max_cycles: int = 5,
        terminate_at: int | None = None,
        drop_agent_at: int | None = None,
        tag: int = 0,
        render_mode: str | None = None,
    ) -> None:
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self.max_cycles = max_cycles
        self.terminate_at = terminate_at
        self.drop_agent_at = drop_agent_at
        self.tag = tag
        self.render_mode = render_mode
        self.bump_count = 0
        self._obs_space = spaces.Box(-10.0, 10.0, OBS_SHAPE, np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, ACT_SHAPE, np.float32)
        self._rng = np.random.default_rng()
        self._t = 0
        self._target = 0.0
        self._pos = np.zeros(n_agents)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        self._target = float(self._rng.uniform(-1.0, 1.0))
        n = len(self.possible_agents)
        if options and "start" in options:
            self._pos = np.full(n, float(options["start"]))
        else:
            self._pos = self._rng.uniform(-1.0, 1.0, n)
        return self._obs(), {a: {"seed": seed, "options": options} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        self._t += 1
        n = len(self.possible_agents)
        for i, agent in enumerate(self.possible_agents):
            action = np.asarray(actions[agent])
            self._pos[i] += 0.2 * float(action[0] - action[1]) + 0.01 * self._rng.normal()
        rewards = {a: -abs(float(self._pos[i]) - self._target) for i, a in enumerate(self.possible_agents)}
        truncated = self._t >= self.max_cycles
        terminated = self.terminate_at is not None and self._t >= self.terminate_at
        terminations = {a: terminated for a in self.possible_agents}
        truncations = {a: truncated for a in self.possible_agents}
        if self.drop_agent_at is not None and self._t == self.drop_agent_at:
            terminations[self.possible_agents[0]] = True
        infos = {a: {"t": self._t, "n": n} for a in self.possible_agents}
        obs = self._obs()
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _obs(self) -> dict[str, np.ndarray]:
        n = len(self.possible_agents)
        return {
            a: np.array([self._pos[i], self._target, self._t / self.max_cycles, i / n], dtype=np.float32)
            for i, a in enumerate(self.possible_agents)
        }

    def render(self) -> np.ndarray:
        return np.full((4, 6, 3), self.tag, dtype=np.uint8)

    def bump(self, by: int = 1) -> int:
        self.bump_count += by
        return self.bump_count


class AsymmetricObsEnv(ToyLineEnv):
    """agent_2 has a different observation space."""

    def observation_space(self, agent: str) -> spaces.Space:
        if agent == "agent_2":
            return spaces.Box(-10.0, 10.0, (5,), np.float32)
        return super().observation_space(agent)


class DiscreteActionEnv(ToyLineEnv):
    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(3)


class MissingAgentEnv(ToyLineEnv):
    """Returns no observation for agent_1 at reset."""

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, infos = super().reset(seed=seed, options=options)
        del obs["agent_1"]
        return obs, infos


class TagWrapper(BaseParallelWrapper):
    pass


def make_env(**kwargs: Any) -> ToyLineEnv:
    return ToyLineEnv(**kwargs)


def env_fns(n_copies: int = 2, **kwargs: Any) -> list:
    return [functools.partial(make_env, tag=c, **kwargs) for c in range(n_copies)]


def random_actions(rng: np.random.Generator, venv: VecEnv) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (venv.num_envs, *ACT_SHAPE)).astype(np.float32)


def rollout(venv: VecEnv, n_steps: int, action_seed: int = 123) -> list[tuple]:
    """Reset then step ``n_steps`` times with fixed random actions; return the stream."""
    rng = np.random.default_rng(action_seed)
    stream: list[tuple] = [(venv.reset(), deepcopy(venv.reset_infos))]
    for _ in range(n_steps):
        obs, rewards, dones, infos = venv.step(random_actions(rng, venv))
        stream.append((obs, rewards, dones, deepcopy(infos)))
    return stream


def assert_streams_equal(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for step_a, step_b in zip(a, b, strict=True):
        for item_a, item_b in zip(step_a, step_b, strict=True):
            if isinstance(item_a, np.ndarray):
                np.testing.assert_array_equal(item_a, item_b)
            else:  # list of info dicts
                assert len(item_a) == len(item_b)
                for info_a, info_b in zip(item_a, item_b, strict=True):
                    assert info_a.keys() == info_b.keys()
                    for key in info_a:
                        np.testing.assert_array_equal(info_a[key], info_b[key])


# --------------------------------------------------------------------------------------
# API / shapes / layout
# --------------------------------------------------------------------------------------


def test_spaces_shapes_dtypes() -> None:
    venv = ParallelEnvVecEnv(env_fns(2))
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 2 * N_AGENTS
    assert (venv.n_copies, venv.n_agents) == (2, N_AGENTS)
    assert venv.possible_agents == ["agent_0", "agent_1", "agent_2"]
    assert isinstance(venv.observation_space, spaces.Box) and venv.observation_space.shape == OBS_SHAPE
    assert venv.observation_space.dtype == np.float32
    assert venv.action_space == spaces.Box(-1.0, 1.0, ACT_SHAPE, np.float32)

    obs = venv.reset()
    assert obs.shape == (venv.num_envs, *OBS_SHAPE) and obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    assert len(venv.reset_infos) == venv.num_envs

    obs, rewards, dones, infos = venv.step(np.zeros((venv.num_envs, *ACT_SHAPE), np.float32))
    assert obs.shape == (venv.num_envs, *OBS_SHAPE) and obs.dtype == np.float32
    assert rewards.shape == (venv.num_envs,) and rewards.dtype == np.float32
    assert dones.shape == (venv.num_envs,) and dones.dtype == bool
    assert isinstance(infos, list) and len(infos) == venv.num_envs
    assert all(isinstance(info, dict) and info["TimeLimit.truncated"] is False for info in infos)
    assert all(o in venv.observation_space for o in obs)
    venv.close()
    venv.close()  # idempotent


def test_row_layout_is_copy_major() -> None:
    """Row copy*n_agents+agent matches the standalone env's obs for that agent."""
    venv = ParallelEnvVecEnv(env_fns(2))
    venv.seed(10)
    obs = venv.reset()
    for c in range(2):
        ref_obs, _ = make_env(tag=c).reset(seed=10 + c)
        for a, agent in enumerate(venv.possible_agents):
            np.testing.assert_array_equal(obs[c * N_AGENTS + a], ref_obs[agent])
    # the agent index is encoded in the last obs entry
    np.testing.assert_allclose(obs[:, 3], np.tile(np.arange(N_AGENTS) / N_AGENTS, 2))


def test_truncation_autoreset_and_terminal_observation() -> None:
    max_cycles = 4
    venv = ParallelEnvVecEnv(env_fns(2, max_cycles=max_cycles))
    ref = make_env(max_cycles=max_cycles)  # mirrors copy 0
    venv.seed(5)
    venv.reset()
    ref.reset(seed=5)
    rng = np.random.default_rng(0)
    for t in range(1, 2 * max_cycles + 1):
        actions = random_actions(rng, venv)
        ref_obs, ref_rew, _, _, _ = ref.step({a: actions[i] for i, a in enumerate(ref.possible_agents)})
        obs, rewards, dones, infos = venv.step(actions)
        np.testing.assert_allclose(rewards[:N_AGENTS], [ref_rew[a] for a in ref.possible_agents], rtol=1e-6)
        end = t % max_cycles == 0
        assert dones.tolist() == [end] * venv.num_envs
        for i, info in enumerate(infos):
            assert info["TimeLimit.truncated"] is end
            assert ("terminal_observation" in info) is end
            assert info["t"] == (max_cycles if end else t % max_cycles)
        if end:
            for i, agent in enumerate(ref.possible_agents):
                np.testing.assert_array_equal(infos[i]["terminal_observation"], ref_obs[agent])
                assert infos[i]["terminal_observation"].dtype == np.float32
            assert np.all(obs[:, 2] == 0.0), "returned obs must be the first obs of the new episode"
            assert all(ri == {"seed": None, "options": None} for ri in venv.reset_infos)
            ref.reset()
        else:
            assert np.allclose(obs[:, 2], t % max_cycles / max_cycles)


def test_termination_is_not_timelimit_truncation() -> None:
    venv = ParallelEnvVecEnv(env_fns(2, max_cycles=10, terminate_at=3))
    venv.reset()
    for _ in range(2):
        _, _, dones, infos = venv.step(np.zeros((venv.num_envs, *ACT_SHAPE)))
        assert not dones.any()
    _, _, dones, infos = venv.step(np.zeros((venv.num_envs, *ACT_SHAPE)))
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is False and "terminal_observation" in info for info in infos)


def test_get_set_attr_env_method_is_wrapped() -> None:
    fns = env_fns(2)
    fns[1] = lambda: TagWrapper(make_env(tag=1))
    venv = ParallelEnvVecEnv(fns)
    assert venv.get_attr("tag") == [0, 0, 0, 1, 1, 1]
    assert venv.get_attr("tag", indices=[4, 0]) == [1, 0]
    assert venv.get_attr("tag", indices=-1) == [1]
    venv.set_attr("max_cycles", 7, indices=[3])
    assert venv.get_attr("max_cycles") == [5, 5, 5, 7, 7, 7]
    # called once per copy, the result repeated for each requested row of that copy
    assert venv.env_method("bump", 2, indices=[0, 1, 2]) == [2, 2, 2]
    assert venv.env_method("bump", by=1) == [3, 3, 3, 1, 1, 1]
    assert venv.env_is_wrapped(TagWrapper) == [False] * 3 + [True] * 3
    assert venv.has_attr("tag") and not venv.has_attr("no_such_attr")
    with pytest.raises(IndexError):
        venv.get_attr("tag", indices=[6])


def test_render_delegates_to_first_copy() -> None:
    venv = ParallelEnvVecEnv(env_fns(2, render_mode="rgb_array"))
    assert venv.render_mode == "rgb_array"
    venv.reset()
    image = venv.render()
    assert image.shape == (4, 6, 3) and np.all(image == 0)
    assert [int(img[0, 0, 0]) for img in venv.get_images()] == [0, 1]


def test_vec_monitor_reports_episodes() -> None:
    venv = VecMonitor(ParallelEnvVecEnv(env_fns(2, max_cycles=3)))
    venv.reset()
    for _ in range(3):
        _, _, _, infos = venv.step(np.zeros((venv.num_envs, *ACT_SHAPE)))
    assert all(info["episode"]["l"] == 3 for info in infos)


# --------------------------------------------------------------------------------------
# Seeding / options
# --------------------------------------------------------------------------------------


def test_seeding_reproducible_and_used_once() -> None:
    streams = []
    for _ in range(2):
        venv = ParallelEnvVecEnv(env_fns(2, max_cycles=4))
        seeds = venv.seed(42)
        assert seeds == [42, 42, 42, 43, 43, 43]
        stream = rollout(venv, 10)  # crosses two automatic (unseeded) resets
        stream.append((venv.reset(),))  # a second, unseeded, explicit reset
        streams.append(stream)
    assert_streams_equal(streams[0], streams[1])
    assert streams[0][0][1][0]["seed"] == 42 and streams[0][0][1][3]["seed"] == 43
    # seeds are used once: the explicit second reset continues the env RNG
    assert not np.array_equal(streams[0][0][0], streams[0][-1][0])

    other = ParallelEnvVecEnv(env_fns(2, max_cycles=4))
    other.seed(7)
    assert not np.array_equal(other.reset(), streams[0][0][0])


def test_set_options_used_at_next_reset_only() -> None:
    venv = ParallelEnvVecEnv(env_fns(2))
    venv.set_options({"start": 0.5})
    obs = venv.reset()
    assert np.all(obs[:, 0] == 0.5)
    assert venv.reset_infos[0]["options"] == {"start": 0.5}
    assert not np.any(venv.reset()[:, 0] == 0.5)

    venv.set_options([{"start": 0.25}, {}])  # per copy
    obs = venv.reset()
    assert np.all(obs[:3, 0] == 0.25) and not np.any(obs[3:, 0] == 0.25)

    venv.set_options([{"start": -0.5}] * 3 + [{}] * 3)  # per row
    obs = venv.reset()
    assert np.all(obs[:3, 0] == -0.5) and not np.any(obs[3:, 0] == -0.5)

    with pytest.raises(ValueError, match="copy 0"):
        venv.set_options([{"start": 1.0}, {}, {}, {}, {}, {}])
    with pytest.raises(ValueError, match="length"):
        venv.set_options([{}] * 4)


# --------------------------------------------------------------------------------------
# PPO integration
# --------------------------------------------------------------------------------------

PPO_KWARGS: dict[str, Any] = dict(
    n_steps=8, batch_size=24, n_epochs=2, device="cpu", policy_kwargs=dict(net_arch=[16, 16])
)


def train_ppo(seed: int) -> dict[str, torch.Tensor]:
    venv = ParallelEnvVecEnv(env_fns(2, max_cycles=5))
    model = PPO("MlpPolicy", venv, seed=seed, **PPO_KWARGS)
    model.learn(256)
    venv.close()
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def test_ppo_seeded_runs_identical() -> None:
    weights_a, weights_b, weights_c = train_ppo(0), train_ppo(0), train_ppo(1)
    assert weights_a.keys() == weights_b.keys()
    assert all(torch.equal(weights_a[k], weights_b[k]) for k in weights_a)
    assert not all(torch.equal(weights_a[k], weights_c[k]) for k in weights_a)


class _RecordSteps(VecEnvWrapper):
    """Record a copy of every raw (rewards, dones, infos) before PPO modifies rewards in place."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.steps: list[tuple[np.ndarray, np.ndarray, list[dict]]] = []

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.steps.append((rewards.copy(), dones.copy(), deepcopy(infos)))
        return obs, rewards, dones, infos


class _SnapshotBuffer(BaseCallback):
    """At the end of the (single) rollout, before training, snapshot buffer rewards and V(terminal obs)."""

    def __init__(self, recorder: _RecordSteps) -> None:
        super().__init__()
        self.recorder = recorder
        self.buffer_rewards: np.ndarray | None = None
        self.terminal_values: dict[tuple[int, int], float] = {}

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.buffer_rewards = self.model.rollout_buffer.rewards.copy()
        for t, (_, dones, infos) in enumerate(self.recorder.steps):
            for i, info in enumerate(infos):
                if "terminal_observation" in info:
                    obs = obs_as_tensor(info["terminal_observation"][None], self.model.device)
                    with torch.no_grad():
                        self.terminal_values[(t, i)] = float(self.model.policy.predict_values(obs)[0, 0])


def test_ppo_bootstraps_at_truncation_only() -> None:
    """PPO's buffer reward = raw + gamma * V(terminal_obs) exactly at time-limit truncations.

    Copy 0 is truncated every 4 steps, copy 1 is *terminated* every 3 steps;
    only copy 0's truncation steps must be bootstrapped.
    """
    gamma, n_steps = 0.9, 9
    fns = [
        functools.partial(make_env, max_cycles=4),
        functools.partial(make_env, max_cycles=100, terminate_at=3),
    ]
    recorder = _RecordSteps(ParallelEnvVecEnv(fns))
    callback = _SnapshotBuffer(recorder)
    model = PPO("MlpPolicy", recorder, gamma=gamma, seed=0, **{**PPO_KWARGS, "n_steps": n_steps, "batch_size": 27})
    model.learn(n_steps * recorder.num_envs, callback=callback)

    assert callback.buffer_rewards is not None and len(recorder.steps) == n_steps
    truncation_steps, termination_steps = set(), set()
    for t, (raw_rewards, dones, infos) in enumerate(recorder.steps):
        for i, info in enumerate(infos):
            copy_index = i // N_AGENTS
            if copy_index == 0:
                ends = (t + 1) % 4 == 0
                assert info["TimeLimit.truncated"] is ends and ("terminal_observation" in info) is ends
            else:
                ends = (t + 1) % 3 == 0
                assert info["TimeLimit.truncated"] is False and ("terminal_observation" in info) is ends
            assert dones[i] == ends
            if info["TimeLimit.truncated"]:
                truncation_steps.add(t)
                expected = raw_rewards[i] + gamma * callback.terminal_values[(t, i)]
                assert callback.buffer_rewards[t, i] != pytest.approx(raw_rewards[i], abs=1e-6)
            else:
                if ends:
                    termination_steps.add(t)
                expected = raw_rewards[i]
            assert callback.buffer_rewards[t, i] == pytest.approx(expected, rel=1e-5, abs=1e-6)
    assert truncation_steps == {3, 7} and termination_steps == {2, 5, 8}


# --------------------------------------------------------------------------------------
# Subprocess version
# --------------------------------------------------------------------------------------


def test_subprocess_matches_in_process() -> None:
    fns = env_fns(2, max_cycles=4)
    local = ParallelEnvVecEnv(fns)
    remote = SubprocParallelEnvVecEnv(fns)
    try:
        assert remote.num_envs == local.num_envs
        assert remote.observation_space == local.observation_space
        assert remote.action_space == local.action_space
        for venv in (local, remote):
            venv.seed(3)
            venv.set_options([{}, {"start": 0.1}])
        assert_streams_equal(rollout(local, 9), rollout(remote, 9))
        assert remote.reset_infos == local.reset_infos

        assert remote.get_attr("tag", indices=[5, 1]) == [1, 0]
        assert remote.env_method("bump", 3, indices=[3, 4]) == [3, 3]
        remote.set_attr("tag", 9, indices=0)
        assert remote.get_attr("tag") == [9, 9, 9, 1, 1, 1]
        assert remote.env_is_wrapped(TagWrapper) == [False] * 6
        with pytest.raises(AttributeError):
            remote.get_attr("no_such_attr")

        # errors raised inside a worker are re-raised in the parent, pipes stay usable
        remote.set_attr("drop_agent_at", 1, indices=[3])
        remote.reset()
        with pytest.raises(NotImplementedError, match="mid-episode") as excinfo:
            remote.step(np.zeros((remote.num_envs, *ACT_SHAPE)))
        assert any("worker process of copy 1" in note for note in getattr(excinfo.value, "__notes__", []))
        remote.set_attr("drop_agent_at", None)
        assert remote.reset().shape == (6, *OBS_SHAPE)
    finally:
        remote.close()
        local.close()
    assert all(not p.is_alive() for p in remote.processes)


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------


def test_wrong_action_shape_raises() -> None:
    venv = ParallelEnvVecEnv(env_fns(2))
    venv.reset()
    for bad in (np.zeros((N_AGENTS, *ACT_SHAPE)), np.zeros((6, 3)), np.zeros(12)):
        with pytest.raises(ValueError, match=r"shape \(6, 2\)"):
            venv.step_async(bad)
    assert not venv.waiting
    venv.step(np.zeros((6, 2)))  # still usable


def test_mismatched_spaces_raise_naming_agent() -> None:
    with pytest.raises(ValueError, match="agent_2"):
        ParallelEnvVecEnv([lambda: AsymmetricObsEnv()])
    with pytest.raises(ValueError, match="agent_0.*Box"):
        ParallelEnvVecEnv([lambda: DiscreteActionEnv()])
    with pytest.raises(ValueError, match="copy 1 has possible_agents"):
        ParallelEnvVecEnv([make_env, lambda: make_env(n_agents=2)])


def test_bad_env_fns_raise() -> None:
    with pytest.raises(ValueError, match="empty"):
        ParallelEnvVecEnv([])
    env = make_env()
    with pytest.raises(ValueError, match="same env instance"):
        ParallelEnvVecEnv([lambda: env, lambda: env])


def test_partial_episode_end_not_implemented() -> None:
    venv = ParallelEnvVecEnv(env_fns(1, drop_agent_at=2))
    venv.reset()
    venv.step(np.zeros((N_AGENTS, *ACT_SHAPE)))
    with pytest.raises(NotImplementedError, match=r"\['agent_0'\] ended their episode"):
        venv.step(np.zeros((N_AGENTS, *ACT_SHAPE)))


def test_changed_agent_set_raises() -> None:
    venv = ParallelEnvVecEnv([lambda: MissingAgentEnv()])
    with pytest.raises(RuntimeError, match=r"missing \['agent_1'\].*fixed agent set"):
        venv.reset()
