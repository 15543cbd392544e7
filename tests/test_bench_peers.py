"""Correctness tests for the benchmark harness in benchmarks/peers.py (no timing assertions)."""

from __future__ import annotations

import math
import sys
from typing import ClassVar

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

from benchmarks import peers
from benchmarks.peers import BenchResult, measure_parallel_env


class ToyParallelEnv(ParallelEnv):
    """n agents, fixed episode length, every agent truncates at the end and leaves env.agents."""

    metadata: ClassVar[dict] = {"name": "toy_v0"}

    def __init__(self, n_agents: int = 3, episode_len: int = 7):
        self.possible_agents = [f"a{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self.episode_len = episode_len
        self._act = {a: spaces.Box(-2.0, 3.0, (2,), np.float32) for a in self.possible_agents}
        self._obs = spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.n_resets = 0
        self.n_steps = 0
        self.t = 0

    def observation_space(self, agent):
        return self._obs

    def action_space(self, agent):
        return self._act[agent]

    def reset(self, seed=None, options=None):
        self.n_resets += 1
        self.t = 0
        self.agents = list(self.possible_agents)
        obs = {a: np.zeros(1, np.float32) for a in self.agents}
        return obs, {a: {} for a in self.agents}

    def step(self, actions):
        assert set(actions) == set(self.agents), "actions must cover exactly the live agents"
        for a, act in actions.items():
            assert self._act[a].contains(act), f"{act!r} not in {self._act[a]}"
        self.n_steps += 1
        self.t += 1
        done = self.t >= self.episode_len
        agents = self.agents
        obs = {a: np.full(1, self.t, np.float32) for a in agents}
        rew = {a: 0.0 for a in agents}
        term = {a: False for a in agents}
        trunc = {a: done for a in agents}
        info = {a: {} for a in agents}
        if done:
            self.agents.clear()  # in place, like PettingZoo's AEC->parallel wrapper
        return obs, rew, term, trunc, info


def _finite_positive(x: float) -> bool:
    return math.isfinite(x) and x > 0


def test_measure_parallel_env_fixed_steps():
    envs: list[ToyParallelEnv] = []

    def make():
        envs.append(ToyParallelEnv(n_agents=3, episode_len=7))
        return envs[-1]

    res = measure_parallel_env(make, seed=1, name="toy", steps=70, warmup_s=0.0)

    assert isinstance(res, BenchResult)
    assert len(envs) == 1
    env = envs[0]
    assert env.n_steps == 70
    # 1 seeded reset + 10 episode ends in the window (70 / 7); no top-up needed (>= 3)
    assert env.n_resets == 1 + 10
    assert res.name == "toy" and res.n_agents == 3 and res.batch == 1
    assert _finite_positive(res.env_steps_per_s)
    assert _finite_positive(res.agent_steps_per_s)
    assert res.agent_steps_per_s == pytest.approx(res.env_steps_per_s * 3, rel=1e-12)
    assert _finite_positive(res.reset_ms)
    assert math.isfinite(res.peak_rss_mb) and res.peak_rss_mb >= 0
    assert "10 resets in window" in res.note


def test_measure_parallel_env_time_budget_and_reset_top_up():
    env = ToyParallelEnv(n_agents=2, episode_len=10**9)  # never ends inside the window
    res = measure_parallel_env(lambda: env, seconds=0.05, seed=0, warmup_s=0.01, min_reset_samples=4)
    assert env.n_steps > 0
    assert env.n_resets == 1 + 4  # seeded reset + 4 standalone resets for reset_ms
    assert _finite_positive(res.env_steps_per_s)
    assert res.agent_steps_per_s == pytest.approx(res.env_steps_per_s * 2, rel=1e-12)
    assert _finite_positive(res.reset_ms)


def test_action_pool_stays_in_the_space_and_refuses_others():
    space = spaces.Box(np.array([0.0, -2.0], np.float32), np.array([1.0, 0.0], np.float32), dtype=np.float32)
    pool = peers._action_pool(space, np.random.default_rng(0), 64)
    assert pool.shape == (64, 2) and all(space.contains(p) for p in pool)
    for other in (spaces.Discrete(5), spaces.Box(-np.inf, np.inf, (3,), np.float64)):
        with pytest.raises(TypeError, match="Box"):
            peers._action_pool(other, np.random.default_rng(0), 4)


@pytest.mark.parametrize(
    ("func", "peer", "modules"),
    [
        (peers.bench_mpe2_simple_spread, "mpe2", ["mpe2", "mpe2.simple_spread_v4"]),
        (peers.bench_vmas_simple_spread, "vmas", ["vmas"]),
    ],
)
def test_peer_returns_none_when_not_installed(monkeypatch, func, peer, modules):
    for mod in modules:  # None in sys.modules makes `import mod` raise ImportError
        monkeypatch.setitem(sys.modules, mod, None)
    assert func(seconds=0.01) is None
    reason = peers.skipped_reason(peer)
    assert reason is not None and peer in reason
    assert peers.skipped_reason(func.__name__) == reason


def test_skipped_reason_unknown_peer():
    with pytest.raises(KeyError):
        peers.skipped_reason("nope")


def test_run_in_subprocess_measures_memory_and_propagates_errors():
    out = peers.run_in_subprocess("_selftest_alloc", {"mb": 48})
    assert out["result"]["allocated_mb"] == 48
    assert out["rss_increase_mb"] >= 40
    assert out["result"]["peak_rss_mb"] == out["rss_increase_mb"]
    assert out["rss_peak_mb"] >= out["rss_baseline_mb"] > 0

    with pytest.raises(RuntimeError, match="AttributeError"):
        peers.run_in_subprocess("benchmarks.peers:no_such_function")


def test_format_markdown_table():
    r = BenchResult("toy", 100.0, 300.0, 3, 1, 0.5, 12.0, note="n")
    table = peers.format_markdown_table([r], {"vmas": "not installed"})
    assert "| toy | 3 | 1 | 100 | 300 | 0.500 | 12.0 |" in table
    assert "vmas" in table and "not installed" in table


def test_mpe2_smoke_if_installed():
    pytest.importorskip("mpe2.simple_spread_v4")
    res = peers.bench_mpe2_simple_spread(n_agents=3, steps=30, warmup_s=0.0)
    assert res is not None and res.n_agents == 3 and res.batch == 1
    assert _finite_positive(res.env_steps_per_s) and _finite_positive(res.reset_ms)
    assert res.agent_steps_per_s == pytest.approx(res.env_steps_per_s * 3, rel=1e-12)
    assert "1 resets in window" in res.note  # 30 steps, max_cycles=25


def test_vmas_smoke_if_installed():
    pytest.importorskip("vmas")
    res = peers.bench_vmas_simple_spread(n_agents=2, num_envs=4, steps=6, warmup_s=0.0, max_steps=3, torch_threads=1)
    assert res is not None and res.n_agents == 2 and res.batch == 4
    assert _finite_positive(res.env_steps_per_s) and _finite_positive(res.reset_ms)
    assert res.agent_steps_per_s == pytest.approx(res.env_steps_per_s * 2, rel=1e-12)
    assert "2 full resets in window" in res.note
