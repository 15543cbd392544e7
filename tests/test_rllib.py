"""RLlib training (training.rllib_train): train, checkpoint, restore, and score through the project's evaluation.

Runs only where ``ray[rllib]`` is installed (the ``rllib`` extra, in its own virtual environment): a local
Ray of 2 CPUs, the tiniest run that still trains (16² grid, 320 env steps per iteration, 32-unit layers).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

# A local Ray on loopback only (read when ray is imported: Ray otherwise binds the machine's outward address).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
pytest.importorskip("ray.rllib")

import ray  # noqa: E402
import torch  # noqa: E402

from baselines.evaluate import score_policies  # noqa: E402
from flowcov_env import parallel_env  # noqa: E402
from training import rllib_train  # noqa: E402
from training.rllib_train import (  # noqa: E402
    CHECKPOINT_VARIABLE,
    FlowCoverageRLlibEnv,
    RLlibPolicy,
    build_config,
    latest_checkpoint,
    load_policy,
    train,
)

TINY_ENV = {"grid_cells": 16}
TINY_TRAINING = {"train_batch_size_per_learner": 320, "minibatch_size": 320, "num_epochs": 2}


def tiny_config(centralised_critic: bool = False) -> Any:
    return build_config(
        "default", TINY_ENV, TINY_TRAINING, hidden=(32, 32), seed=0, centralised_critic=centralised_critic
    )


def run_info(centralised_critic: bool = False) -> dict[str, Any]:
    return {
        "scenario": "default",
        "env_kwargs": TINY_ENV,
        "training": TINY_TRAINING,
        "hidden": [32, 32],
        "seed": 0,
        "centralised_critic": centralised_critic,
        "num_envs_per_env_runner": 1,
    }


def module_state(module: torch.nn.Module) -> dict[str, np.ndarray]:
    return {key: value.detach().cpu().numpy().copy() for key, value in module.state_dict().items()}


def learner_weights(algo: Any) -> dict[str, np.ndarray]:
    """The learner's weights of the shared module (the env runners' copy has no trained critic)."""
    weights = algo.learner_group.get_weights(module_ids=["shared"])["shared"]
    return {key: np.array(value, copy=True) for key, value in weights.items()}


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def trained_run(local_ray: None, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two iterations of the shared policy, a checkpoint after each."""
    out = tmp_path_factory.mktemp("rllib") / "default_0"
    last = train(tiny_config(), 2, out, checkpoint_every=1, run_info=run_info(), verbose=False)
    assert last == out / "checkpoints" / "iter_000002"
    return out


def progress(out: Path) -> list[dict[str, str]]:
    with open(out / "progress.csv", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def test_run_folder(trained_run: Path) -> None:
    rows = progress(trained_run)
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert [int(r["env_steps_lifetime"]) for r in rows] == [320, 640]
    for row in rows:
        assert int(row["env_steps_sampled"]) == 320
        assert float(row["env_steps_per_s"]) > 0
        assert float(row["sampling_env_steps_per_s"]) >= float(row["env_steps_per_s"])  # sampling is a part
        assert math.isfinite(float(row["episode_return_mean"])) and float(row["episode_return_mean"]) < 0
    config = json.loads((trained_run / "config.json").read_text())
    assert config["run"]["env_kwargs"] == TINY_ENV
    assert config["env_config"]["grid_cells"] == 16 and config["env_config"]["action_mode"] == "waypoint"
    assert config["rllib_config"]["minibatch_size"] == 320 and config["rllib_config"]["gamma"] == 0.95
    assert config["rllib_config"]["enable_rl_module_and_learner"] is True
    assert sorted(config["rllib_config"]["policies"]) == ["shared"]
    assert latest_checkpoint(trained_run).name == "iter_000002"


def test_restore_continues_the_run(trained_run: Path, tmp_path: Path) -> None:
    checkpoint = trained_run / "checkpoints" / "iter_000002"
    saved = module_state(RLlibPolicy.load(checkpoint).module)
    algo = tiny_config().build_algo()
    try:
        fresh = learner_weights(algo)
        algo.restore_from_path(str(checkpoint))
        restored = learner_weights(algo)
        assert algo.iteration == 2
    finally:
        algo.stop()
    assert saved.keys() == restored.keys()
    assert all(np.array_equal(saved[k], restored[k]) for k in saved)
    assert any(not np.array_equal(saved[k], fresh[k]) for k in saved), "training changed no weight"

    out = tmp_path / "continued"
    (out / "checkpoints").mkdir(parents=True)
    (out / "config.json").write_text((trained_run / "config.json").read_text())
    last = train(tiny_config(), 3, out, restore=checkpoint, run_info=run_info(), verbose=False)
    assert last.name == "iter_000003"
    rows = progress(out)
    assert [int(r["iteration"]) for r in rows] == [3]
    assert int(rows[0]["env_steps_lifetime"]) == 960
    assert len(json.loads((out / "config.json").read_text())["sessions"]) == 2


def test_restored_policy_scores(trained_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CHECKPOINT_VARIABLE, str(trained_run))
    assert load_policy.env_overrides["action_mode"] == "waypoint"
    env = parallel_env(scenario="default", **load_policy.env_overrides)
    policy = load_policy(env)
    assert policy is load_policy(env) and policy.checkpoint == trained_run / "checkpoints" / "iter_000002"
    observations, _ = env.reset(seed=0)
    actions = policy.act(observations)
    assert set(actions) == set(observations)
    assert all(a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1) for a in actions.values())

    evaluation = score_policies(
        {"rllib": policy},
        scenario="default",
        seeds=[0],
        out=tmp_path / "scores",
        baselines=("drift",),
        overrides={"max_cycles": 40, "grid_cells": 16},
        workers=1,
        reference_samples=2,
        restarts=2,
        iterations=15,
        progress=False,
    )
    row = next(r for r in evaluation.rows if r["policy"] == "rllib")
    assert row["failures"] == 0 and row["n_seeds"] == 1
    assert math.isfinite(row["final_H_over_HCVT_mean"]) and row["final_H_over_HCVT_mean"] > 0
    assert (tmp_path / "scores" / "results.md").exists()


def test_centralised_critic(local_ray: None, tmp_path: Path) -> None:
    env = FlowCoverageRLlibEnv({"scenario": "default", "env_kwargs": TINY_ENV, "centralised_critic": True})
    observations, _ = env.reset(seed=0)
    agent = env.possible_agents[0]
    assert set(observations[agent]) == {"obs", "state"}
    assert env.observation_space[agent]["state"].contains(observations[agent]["state"])
    np.testing.assert_array_equal(observations[agent]["state"], env.par_env.state())

    train(tiny_config(centralised_critic=True), 1, tmp_path, run_info=run_info(True), verbose=False)
    policy = RLlibPolicy.load(tmp_path)
    assert isinstance(policy.module, rllib_train.CentralisedCriticModule)
    plain = parallel_env(scenario="default", **policy.env_overrides)
    rows, _ = plain.reset(seed=1)
    actions = policy.act(rows)  # the actor runs on the plain observation rows: no state needed
    assert set(actions) == set(rows)
    batch = {
        "obs": torch.zeros(3, plain.observation_space(agent).shape[0]),
        "state": torch.zeros(3, plain.state_space.shape[0]),
    }
    assert policy.module.compute_values({"obs": batch}).shape == (3,)


def test_render_through_the_wrapper() -> None:
    env = FlowCoverageRLlibEnv({"scenario": "default", "env_kwargs": {**TINY_ENV, "render_mode": "rgb_array"}})
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8


def test_restore_refuses_new_settings(trained_run: Path) -> None:
    with pytest.raises(SystemExit) as exit_info:
        rllib_train.main(["--restore", str(trained_run), "--seed", "1"])
    assert exit_info.value.code == 2
