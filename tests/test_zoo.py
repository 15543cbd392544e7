"""Shipped weights (:mod:`training.zoo`): a tiny model trained here (~2,000 agent-steps on a 16² grid) is published
into a temporary weights folder, loaded by name, acts on the env, and is scored by ``baselines.evaluate --policy``
and the suite (``--zoo``, ``--recipes``); publishing refuses what it should. Then every weight file of the shipped
index loads and beats ``drift`` on one seed (skipped, saying so, while none is published).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from baselines.episodes import run_episode
from flowcov_env import parallel_env
from training import suite, train, zoo

pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

TINY_ENV = {"grid_cells": 16, "max_cycles": 20, "waypoint": {"hold": 5}}
TINY_PARAMS = {
    "n_steps": 8,
    "batch_size": 32,
    "n_epochs": 2,
    "eval_freq": 1024,
    "save_freq": 2048,
    "n_envs": 1,
    "n_eval_envs": 1,
    "policy_kwargs": {"net_arch": [16, 16]},
}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2,048-agent-step PPO run on still water (seconds)."""
    return train.train(
        algo="ppo",
        scenario="still_water",
        seed=1,
        timesteps=2048,
        env_kwargs=TINY_ENV,
        hyperparams=TINY_PARAMS,
        log_folder=tmp_path_factory.mktemp("logs"),
        progress_bar=False,
        handle_signals=False,
    )


@pytest.fixture
def weights(tmp_path: Path, tiny_run: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A weights folder holding the tiny run as ``tiny-sw`` and ``ppo-still_water``, made the default one."""
    folder = tmp_path / "weights"
    zoo.publish(tiny_run, "tiny-sw", folder=folder)
    zoo.publish(tiny_run, "ppo-still_water", model="best", folder=folder)
    monkeypatch.setenv(zoo.ENV_VAR, str(folder))
    return folder


def test_publish_records_the_run_and_load_acts_on_the_env(weights: Path, tiny_run: Path) -> None:
    index = yaml.safe_load((weights / "index.yml").read_text())["policies"]
    assert list(index) == ["tiny-sw", "ppo-still_water"] == zoo.names()
    item = index["tiny-sw"]
    assert item["scenario"] == "still_water" and item["algorithm"] == "ppo" and item["seed"] == 1
    assert item["agent_steps"] == 2048 and item["model"] == "final" and index["ppo-still_water"]["model"] == "best"
    assert item["command"].startswith("python -m training.train --algo ppo --scenario still_water --seed 1")
    assert len(item["git_commit"]) >= 7 and item["run"] == str(tiny_run) and item["vecnormalize"] is True
    assert sorted(p.name for p in (weights / "tiny-sw").iterdir()) == ["config.yml", "model.zip", "vecnormalize.pkl"]
    assert item["bytes"] == (weights / "tiny-sw" / "model.zip").stat().st_size < 100_000  # no optimizer moments
    assert (tiny_run / "model.zip").stat().st_size > item["bytes"]

    factory = zoo.load("tiny-sw")
    assert factory.is_policy_factory and factory.env_overrides["action_mode"] == "waypoint"
    env = parallel_env(scenario="still_water", grid_cells=16, max_cycles=20, **factory.env_overrides)
    observations, _ = env.reset(seed=100)
    policy = factory(env)
    policy.reset(100)
    actions = policy.act(observations)
    assert set(actions) == set(env.agents)
    assert all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in actions.values())
    env.step(actions)
    # the network is the run's, bit for bit
    from training.policies import SB3Policy

    run_policy = SB3Policy.load(tiny_run)
    batch = np.stack([observations[a] for a in env.possible_agents])
    assert np.array_equal(
        run_policy.model.predict(batch, deterministic=True)[0], policy.model.predict(batch, deterministic=True)[0]
    )
    with pytest.raises(ValueError, match="action_mode"):
        factory(parallel_env(scenario="still_water", grid_cells=16))  # not its interface
    assert zoo.tiny_sw.env_overrides == factory.env_overrides  # training.zoo:tiny_sw, a MODULE:ATTR target
    with pytest.raises(AttributeError, match="shipped policies"):
        zoo.ppo_nothing  # noqa: B018
    with pytest.raises(KeyError, match="did you mean 'tiny-sw'"):
        zoo.load("tiny-sv")


def test_a_shipped_policy_is_scored_by_the_evaluation_and_the_suite(weights: Path, tmp_path: Path) -> None:
    from baselines.evaluate import main as evaluate

    out = tmp_path / "evaluate"
    status = evaluate(
        [
            "--scenario",
            "still_water",
            "--quick",
            "--seeds",
            "1",
            "--first-seed",
            "100",
            "--policies",
            "drift",
            "--override",
            '{"grid_cells": 16}',
            "--no-animation",
            "--policy",
            "tiny=training.zoo:tiny_sw",
            "--out",
            str(out),
        ]
    )
    assert status == 0
    with open(out / "results.csv", newline="") as stream:
        assert [row["policy"] for row in csv.DictReader(stream)] == ["drift", "tiny"]

    out = tmp_path / "suite"
    argv = [
        "--tasks",
        "still_water",
        "--quick",
        "--baselines",
        "drift",
        "--zoo",
        "tiny-sw",
        "--recipes",
        "--out",
        str(out),
        "--no-cache",
        "--bootstrap-reps",
        "200",
        "--no-progress",
    ]
    assert suite.main(argv) == 0
    with open(out / "scores.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    models = {row["policy"]: row["model"] for row in rows}
    assert models["tiny-sw"] == "tiny-sw" and models[suite.RECIPE_ENTRY] == "ppo-still_water"
    assert "tiny-sw: `" in (out / "results.md").read_text()  # the interface it ran with


def test_publish_refuses_bad_names_taken_names_and_missing_runs(weights: Path, tiny_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="lower-case"):
        zoo.publish(tiny_run, "Bad Name", folder=weights)
    with pytest.raises(ValueError, match="shipped already"):
        zoo.publish(tiny_run, "tiny-sw", folder=weights)
    with pytest.raises(ValueError, match="module attribute"):
        zoo.publish(tiny_run, "tiny.sw", folder=weights)
    with pytest.raises(FileNotFoundError, match="config.yml"):
        zoo.publish(tmp_path / "nothing", "x", folder=weights)
    item = zoo.publish(tiny_run, "tiny-sw", model="best", folder=weights, force=True, command="made by hand")
    assert item["model"] == "best" and item["command"] == "made by hand"
    assert zoo.read_index(weights)["tiny-sw"]["model"] == "best"
    assert not list(weights.glob(".*tmp-*")) and not list(weights.glob(".*old-*"))
    assert item["sha256"] == zoo._sha256(weights / "tiny-sw" / "model.zip")
    assert zoo.main(["list", "--weights", str(weights)]) == 0
    with pytest.raises(SystemExit):
        zoo.main(["publish", str(tmp_path / "nothing"), "--weights", str(weights)])


# ---------------------------------------------------------------------------------------- the shipped weights
def _shipped() -> list:
    index = zoo.read_index(zoo.WEIGHTS_DIR)
    if not index:
        return [
            pytest.param(
                None,
                marks=pytest.mark.skip(
                    reason="no weights published yet in training/weights/index.yml (after training: python -m "
                    "training.zoo publish RUN_DIR --name ppo-<scenario>)"
                ),
                id="none-published",
            )
        ]
    return list(index)


@pytest.mark.parametrize("name", _shipped())
def test_each_shipped_weight_file_loads_and_beats_drift_on_one_seed(name: str) -> None:
    item = zoo.read_index(zoo.WEIGHTS_DIR)[name]
    assert item["bytes"] < 2_000_000, f"{name}: {item['bytes'] / 1e6:.1f} MB, the shipped set must stay small"
    factory = zoo.load(name, zoo.WEIGHTS_DIR)
    task = suite.TASKS.get(item["scenario"]) or suite.Task(item["scenario"], item["scenario"])
    overrides = {**task.scenario_overrides(), "grid_cells": 32}  # the training grid: the test stays short
    learned = run_episode(task.scenario, {**overrides, **factory.env_overrides}, factory, 100, label=name)
    drift = run_episode(task.scenario, overrides, "drift", 100)
    assert not learned.failed, learned.failure
    assert learned.cost[-1] < drift.cost[-1], f"{name}: final H {learned.cost[-1]:.4g} ≥ drift's {drift.cost[-1]:.4g}"


def test_the_shipped_set_stays_under_a_few_megabytes() -> None:
    index = zoo.read_index(zoo.WEIGHTS_DIR)
    if not index:
        pytest.skip("no weights published yet in training/weights/index.yml")
    total = sum(path.stat().st_size for path in zoo.WEIGHTS_DIR.rglob("*") if path.is_file())
    assert total < 6_000_000, f"training/weights holds {total / 1e6:.1f} MB"
    for name, item in index.items():
        assert (zoo.WEIGHTS_DIR / item["path"] / "model.zip").exists(), name
