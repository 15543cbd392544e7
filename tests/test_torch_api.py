"""The batched API for torch users: tensors without copies, partial resets, autoreset=False, final observations and
states, float32 rewards, seeded determinism, and the TorchRL adaptor's specs.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from flowcov_env import parallel_env  # noqa: E402
from flowcov_env.batched import BatchedFlowCoverageEnv  # noqa: E402
from flowcov_env.simulation import InputTypeError  # noqa: E402
from flowcov_env.torch_env import TorchBatchedEnv  # noqa: E402

SMALL = {"grid_cells": 16, "max_cycles": 3}
N = 8  # the default scenario's vessels


def _actions(steps: int, copies: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.2, 1.2, size=(steps, copies, N, 2))


def _assert_snapshot_rows_equal(before: dict, after: dict, copies: list[int]) -> None:
    """Every array of the simulation's snapshot, and the generators, equal in ``copies``, bit for bit."""
    for name, value in before["arrays"].items():
        np.testing.assert_array_equal(after["arrays"][name][copies], value[copies], err_msg=name)
    for name, value in before["stats"].items():
        np.testing.assert_array_equal(after["stats"][name][copies], value[copies], err_msg=name)
    for b in copies:
        assert after["rngs"][b] == before["rngs"][b]


# ---------------------------------------------------------------------- tensors
def test_tensors_have_the_dtypes_and_shapes_and_share_the_envs_memory(monkeypatch):
    env = TorchBatchedEnv(3, scenario="default", **SMALL)
    B, obs_dim, state_dim = 3, env.observation_dim, env.state_dim
    returned: dict[str, object] = {}
    step, state = env.env.step, env.env.state

    def spy_step(actions):
        returned["step"] = step(actions)
        return returned["step"]

    def spy_state():
        returned["state"] = state()
        return returned["state"]

    monkeypatch.setattr(env.env, "step", spy_step)
    monkeypatch.setattr(env.env, "state", spy_state)
    obs, infos = env.reset(seed=0)
    assert obs.dtype == torch.float32 and obs.shape == (B, N, obs_dim)
    actions = torch.full((B, N, 2), 1.5)  # clipped by the env, never written to
    for _ in range(SMALL["max_cycles"]):  # the last step ends every copy (and resets it)
        obs, rewards, terminated, truncated, infos = env.step(actions)
    assert torch.equal(actions, torch.full((B, N, 2), 1.5))
    assert obs.shape == (B, N, obs_dim) and obs.dtype == torch.float32
    assert rewards.shape == (B, N) and rewards.dtype == torch.float32
    assert terminated.dtype == torch.bool and truncated.dtype == torch.bool and terminated.shape == (B, N)
    assert truncated.all() and not terminated.any() and infos["done"].all()
    assert infos["final_observation"].shape == (B, N, obs_dim)
    assert infos["final_state"].shape == (B, state_dim) and infos["final_state"].dtype == torch.float32
    s = env.state()
    assert s.shape == (B, state_dim) and s.dtype == torch.float32
    # zero copy: each tensor is the batched env's own array
    arrays_obs, arrays_rewards, arrays_terminated, arrays_truncated, arrays_infos = returned["step"]
    for tensor, array in [
        (obs, arrays_obs),
        (rewards, arrays_rewards),
        (terminated, arrays_terminated),
        (truncated, arrays_truncated),
        (s, returned["state"]),
        *[(infos[key], arrays_infos[key]) for key in arrays_infos],
    ]:
        assert np.shares_memory(tensor.numpy(), array)
    # the env never writes into what it handed out: the tensors keep their values through later steps
    kept = {"obs": obs.clone(), "final": infos["final_observation"].clone(), "cost": infos["coverage_cost"].clone()}
    for _ in range(4):
        env.step(torch.zeros(B, N, 2))
    env.reset_at([1])
    assert torch.equal(obs, kept["obs"]) and torch.equal(infos["final_observation"], kept["final"])
    assert torch.equal(infos["coverage_cost"], kept["cost"])


def test_tensor_actions_of_any_float_dtype_match_the_arrays_api():
    arrays = BatchedFlowCoverageEnv(2, scenario="default", **SMALL)
    tensors = TorchBatchedEnv(2, scenario="default", reward_dtype=torch.float64, **SMALL)
    arrays.reset(seed=4)
    tensors.reset(seed=4)
    for t, a in enumerate(_actions(4, 2)):
        dtype = [torch.float32, torch.float64, torch.bfloat16, torch.float32][t]
        action = torch.tensor(a, dtype=dtype, requires_grad=dtype != torch.bfloat16)
        obs, rewards, _, truncated, _ = tensors.step(action)
        same = action.detach().float() if dtype == torch.bfloat16 else action.detach()  # numpy has no bfloat16
        expected = arrays.step(same.numpy())
        np.testing.assert_array_equal(obs.numpy(), expected[0])
        np.testing.assert_array_equal(rewards.numpy(), expected[1])
        assert rewards.dtype == torch.float64
        np.testing.assert_array_equal(truncated.numpy(), expected[3])
    with pytest.raises(InputTypeError):
        tensors.step(torch.zeros(2, N, 2, dtype=torch.bool))
    with pytest.raises(ValueError, match="shape"):
        tensors.step(torch.zeros(2, N, 3))
    with pytest.raises(ValueError, match="reward_dtype"):
        TorchBatchedEnv(2, reward_dtype=torch.int32, **SMALL)


# ---------------------------------------------------------------------- reset_at
def test_reset_at_resets_exactly_the_given_copies():
    kwargs = {"grid_cells": 16, "max_cycles": 20}
    scenario = "gauss_markov"  # a stochastic current: the generators matter
    env = BatchedFlowCoverageEnv(4, scenario=scenario, **kwargs)
    twin = BatchedFlowCoverageEnv(4, scenario=scenario, **kwargs)  # the same run without the partial reset
    actions = _actions(8, 4)
    env.reset(seed=0)
    twin.reset(seed=0)
    for a in actions[:3]:
        env.step(a)
        twin.step(a)
    before = env.simulation.get_state()
    first = env.reset_at([2, 0], seed=11)  # copy 2 seeded 11, copy 0 seeded 12: the j-th listed gets 11 + j
    _assert_snapshot_rows_equal(before, env.simulation.get_state(), [1, 3])
    assert env.cycle.tolist() == [0, 3, 0, 3]
    fresh = [BatchedFlowCoverageEnv(1, scenario=scenario, **kwargs) for _ in range(2)]
    single = parallel_env(scenario=scenario, **kwargs)
    for j, (copy, seed) in enumerate([(2, 11), (0, 12)]):
        obs, _ = fresh[j].reset(seed=seed)
        np.testing.assert_array_equal(first[j], obs[0])
        np.testing.assert_array_equal(first[j], np.stack(list(single.reset(seed=seed)[0].values())))
        np.testing.assert_array_equal(env.state()[copy], fresh[j].state()[0])
    np.testing.assert_array_equal(env.observe()[[2, 0]], first)
    for a in actions[3:]:  # the reset copies replay fresh envs, the others the run that was never reset
        obs, rewards, _, _, _ = env.step(a)
        twin_obs, twin_rewards, _, _, _ = twin.step(a)
        for j, copy in enumerate([2, 0]):
            fresh_obs, fresh_rewards, _, _, _ = fresh[j].step(a[[copy]])
            np.testing.assert_array_equal(obs[copy], fresh_obs[0])
            np.testing.assert_array_equal(rewards[copy], fresh_rewards[0])
        np.testing.assert_array_equal(obs[[1, 3]], twin_obs[[1, 3]])
        np.testing.assert_array_equal(rewards[[1, 3]], twin_rewards[[1, 3]])
    # a bool mask, an int, unseeded (the generator continues), and nothing at all
    mask = np.array([False, True, False, False])
    before = env.simulation.get_state()
    assert env.reset_at(mask).shape == (1, N, env.observation_layout.size)
    _assert_snapshot_rows_equal(before, env.simulation.get_state(), [0, 2, 3])
    assert env.reset_at(3).shape == (1, N, env.observation_layout.size)
    assert env.reset_at([]).shape == (0, N, env.observation_layout.size)
    assert env.cycle.tolist() == [5, 0, 5, 0]


def test_reset_at_refuses_bad_indices_and_seeds():
    env = BatchedFlowCoverageEnv(3, scenario="default", **SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.reset_at([0])
    env.reset(seed=0)
    before = env.simulation.get_state()
    for bad, error in [
        ([0, 0], "distinct"),
        ([3], r"\[0, 3\)"),
        ([-1], r"\[0, 3\)"),
        (np.array([True, False]), "shape"),
        ([[0, 1]], "shape"),
    ]:
        with pytest.raises(ValueError, match=error):
            env.reset_at(bad)
    for bad in (True, [0.5], "0", None):
        with pytest.raises(InputTypeError):
            env.reset_at(bad)
    with pytest.raises(ValueError, match="2 seeds"):
        env.reset_at([0, 1], seed=[1, 2, 3])
    with pytest.raises(ValueError):
        env.reset_at([0], seed=-1)
    _assert_snapshot_rows_equal(before, env.simulation.get_state(), [0, 1, 2])


def test_torch_reset_at_takes_tensors():
    env = TorchBatchedEnv(3, scenario="default", **SMALL)
    env.reset(seed=0)
    env.step(torch.zeros(3, N, 2))
    first = env.reset_at(torch.tensor([2]), seed=5)
    assert first.shape == (1, N, env.observation_dim) and first.dtype == torch.float32
    fresh = TorchBatchedEnv(1, scenario="default", **SMALL)
    assert torch.equal(first, fresh.reset(seed=5)[0])
    env.reset_at(torch.tensor([True, False, False]))
    assert env.env.cycle.tolist() == [0, 1, 0]


# ---------------------------------------------------------------------- episode ends
def test_autoreset_false_leaves_ended_copies_until_reset_at():
    env = BatchedFlowCoverageEnv(3, scenario="default", autoreset=False, **SMALL)
    auto = BatchedFlowCoverageEnv(3, scenario="default", **SMALL)
    actions = _actions(6, 3)
    env.reset(seed=2)
    auto.reset(seed=2)
    for t in range(2):
        if t == 1:  # desynchronise: copy 1 ends a step later than the others
            np.testing.assert_array_equal(env.reset_at([1]), auto.reset_at([1]))
        env.step(actions[t])
        auto.step(actions[t])
    obs, _, _, truncated, infos = env.step(actions[2])
    auto_obs, _, _, _, auto_infos = auto.step(actions[2])
    ended = [True, False, True]
    assert infos["done"].tolist() == ended and env.ended.tolist() == ended and not auto.ended.any()
    assert truncated.all(axis=1).tolist() == ended
    np.testing.assert_array_equal(obs, infos["final_observation"])  # nothing was reset
    np.testing.assert_array_equal(infos["final_observation"], auto_infos["final_observation"])
    np.testing.assert_array_equal(infos["final_state"], auto_infos["final_state"])
    np.testing.assert_array_equal(env.state(), infos["final_state"])  # still the ended episodes' last state
    np.testing.assert_array_equal(env.observe(), obs)
    assert env.cycle.tolist() == [3, 2, 3]
    assert env.infos()["done"].tolist() == ended
    # stepping an ended copy is refused and changes nothing
    before = env.simulation.get_state()
    with pytest.raises(RuntimeError, match=r"copies \[0, 2\].*reset_at"):
        env.step(actions[3])
    _assert_snapshot_rows_equal(before, env.simulation.get_state(), [0, 1, 2])
    # reset_at continues the generators as the automatic reset did: the same new episodes
    first = env.reset_at(env.ended)
    np.testing.assert_array_equal(first, auto_obs[[0, 2]])
    assert not env.ended.any()
    obs, _, _, _, infos = env.step(actions[3])
    auto_obs, _, _, _, _ = auto.step(actions[3])
    assert infos["done"].tolist() == [False, True, False]
    np.testing.assert_array_equal(obs[[0, 2]], auto_obs[[0, 2]])
    env.reset()  # a whole reset clears every end
    assert not env.ended.any()
    with pytest.raises(InputTypeError, match="autoreset"):
        BatchedFlowCoverageEnv(1, autoreset="no", **SMALL)


def test_final_observations_and_states_of_ended_copies():
    env = BatchedFlowCoverageEnv(3, scenario="default", **SMALL)
    env.reset(seed=6)
    actions = _actions(3, 3)
    _, _, _, _, infos = env.step(actions[0])  # present on every step, not only on those that end a copy
    assert not infos["done"].any()
    np.testing.assert_array_equal(infos["final_state"], env.state())
    np.testing.assert_array_equal(infos["final_observation"], env.observe())
    env.reset_at([0])  # copy 0 ends a step after the others
    env.step(actions[1])
    observed, state = env.observe(), env.state()
    before = env.simulation.get_state()
    obs, _, _, _, infos = env.step(actions[2])
    assert infos["done"].tolist() == [False, True, True]
    # the ended copies' last observation and state, recomputed from a replay of the step without the reset
    replay = BatchedFlowCoverageEnv(3, scenario="default", autoreset=False, **SMALL)
    replay.simulation.set_state(before)
    last, _, _, _, _ = replay.step(actions[2])
    np.testing.assert_array_equal(infos["final_observation"], last)
    np.testing.assert_array_equal(infos["final_state"], replay.state())
    # the running copy: its rows are the step's own; the ended ones start anew
    np.testing.assert_array_equal(infos["final_observation"][0], obs[0])
    np.testing.assert_array_equal(infos["final_state"][0], env.state()[0])
    assert not np.array_equal(infos["final_state"][1:], env.state()[1:])
    assert not np.array_equal(observed, obs) and not np.array_equal(state, env.state())
    assert env.cycle.tolist() == [2, 0, 0]


def test_float32_rewards():
    wide = BatchedFlowCoverageEnv(2, scenario="default", **SMALL)
    narrow = BatchedFlowCoverageEnv(2, scenario="default", reward_dtype=np.float32, **SMALL)
    assert narrow.reward_dtype == np.float32 and wide.reward_dtype == np.float64
    wide.reset(seed=1)
    narrow.reset(seed=1)
    for a in _actions(4, 2):
        _, rewards64, _, _, _ = wide.step(a)
        _, rewards32, _, _, _ = narrow.step(a)
        assert rewards64.dtype == np.float64 and rewards32.dtype == np.float32
        np.testing.assert_array_equal(rewards32, rewards64.astype(np.float32))
    assert BatchedFlowCoverageEnv(1, reward_dtype="float32", **SMALL).reward_dtype == np.float32
    for bad in (np.int32, np.float16, "complex128"):
        with pytest.raises(ValueError, match="reward_dtype"):
            BatchedFlowCoverageEnv(1, reward_dtype=bad, **SMALL)
    with pytest.raises(InputTypeError, match="reward_dtype"):
        BatchedFlowCoverageEnv(1, reward_dtype=object(), **SMALL)


def test_seeded_runs_are_deterministic():
    def run(seed: int, autoreset: bool) -> list[torch.Tensor]:
        env = TorchBatchedEnv(2, scenario="gauss_markov", autoreset=autoreset, **SMALL)
        env.seed(seed)  # = reset(seed=seed)
        out = [env.reset()[0]]
        for a in _actions(7, 2):  # two episode ends
            if not autoreset and env.ended.any():
                out.append(env.reset_at(env.ended))
            obs, rewards, _, _, infos = env.step(torch.as_tensor(a))
            out += [obs, rewards, infos["final_state"], env.state()]
        return out

    first, again, other = run(3, True), run(3, True), run(4, True)
    assert all(torch.equal(x, y) for x, y in zip(first, again, strict=True))
    assert not torch.equal(first[0], other[0])
    manual = run(3, False)
    assert all(torch.equal(x, y) for x, y in zip(run(3, False), manual, strict=True))
    fresh = TorchBatchedEnv(2, scenario="gauss_markov", **SMALL)
    assert torch.equal(fresh.reset(seed=3)[0], first[0])


# ---------------------------------------------------------------------- TorchRL
def test_torchrl_adaptor_specs_and_partial_resets():
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from flowcov_env.torchrl_env import FlowCoverageTorchRLEnv

    env = FlowCoverageTorchRLEnv(3, scenario="default", **SMALL)
    check_env_specs(env, seed=0, break_when_any_done="both")
    assert env.batch_size == (3,)
    assert ("agents", "observation") in env.observation_spec.keys(True)
    assert env.full_action_spec[("agents", "action")].shape == (3, N, 2)
    assert env.full_reward_spec[("agents", "reward")].shape == (3, N, 1)
    assert set(env.done_keys) == {"done", "terminated", "truncated"}

    # the TorchRL env's numbers are the batched env's, partial resets (the "_reset" mask) included
    env.set_seed(5)
    td = env.reset()
    arrays = BatchedFlowCoverageEnv(3, scenario="default", autoreset=False, reward_dtype=np.float32, **SMALL)
    np.testing.assert_array_equal(td["agents", "observation"].numpy(), arrays.reset(seed=5)[0])
    actions = _actions(6, 3).astype(np.float32)
    td["agents", "action"] = torch.as_tensor(actions[0])
    td = env.step(td)["next"]
    arrays.step(actions[0])
    td["_reset"] = torch.tensor([[False], [True], [False]])
    td = env.reset(td)
    np.testing.assert_array_equal(td["agents", "observation"][1].numpy(), arrays.reset_at([1])[0])
    steps = iter(actions[1:])

    def policy(tensordict):
        return tensordict.set(("agents", "action"), torch.as_tensor(next(steps)))

    rollout = env.rollout(5, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    assert done[:, :4].tolist() == [
        [False, True, False, False],
        [False, False, True, False],
        [False, True, False, False],
    ]
    for t, a in enumerate(actions[1:]):
        if arrays.ended.any():
            arrays.reset_at(arrays.ended)
        obs, rewards, _, _, infos = arrays.step(a)
        np.testing.assert_array_equal(rollout["next", "agents", "observation"][:, t].numpy(), obs)
        np.testing.assert_array_equal(rollout["next", "agents", "reward"][:, t, :, 0].numpy(), rewards)
        np.testing.assert_array_equal(rollout["next", "state"][:, t].numpy(), infos["final_state"])
        assert rollout["next", "truncated"][:, t, 0].tolist() == infos["done"].tolist()
    assert not rollout["next", "terminated"].any()
    env.close()
