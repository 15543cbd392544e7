"""BenchMARL on flowcov_env (training.benchmarl_task): the task, MAPPO and IPPO trained, restored, acting, scored.

Runs only where ``benchmarl`` is installed (the ``benchmarl`` extra, in its own virtual environment: its torchrl pin,
< 0.12, excludes the ``torchrl`` extra's 0.14): the tiniest runs that still train (16² grid, 10 decisions an
episode, 4 copies, 80 frames an iteration, 32-32 networks, 2 iterations each).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type  # noqa: E402

from baselines.evaluate import main as evaluate_main  # noqa: E402
from baselines.evaluate import score_policies  # noqa: E402
from flowcov_env import SCENARIOS, parallel_env  # noqa: E402
from flowcov_env.torchrl_env import FlowCoverageTorchRLEnv  # noqa: E402
from training import benchmarl_task  # noqa: E402
from training.benchmarl_task import (  # noqa: E402
    RUN_VARIABLE,
    BenchMARLPolicy,
    FlowcovTask,
    FlowcovTaskClass,
    latest_checkpoint,
    load_policy,
    make_task,
    train,
)

TINY_TASK = {"grid_cells": 16, "max_cycles": 100}  # waypoint steps of 10 s: 10 decisions an episode
TINY_EXPERIMENT = {"on_policy_minibatch_size": 40, "on_policy_n_minibatch_iters": 2}
TINY_MODEL = {"num_cells": [32, 32]}
COPIES, FRAMES, ITERATIONS = 4, 80, 2
EVAL_OVERRIDES = {"max_cycles": 100, "grid_cells": 16}
ROOT = Path(__file__).resolve().parents[1]


def tiny_task() -> FlowcovTaskClass:
    return make_task("still_water", {**make_task("still_water").config, **TINY_TASK})


@pytest.fixture(scope="module", autouse=True)
def one_thread() -> Any:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """MAPPO through :func:`train`, IPPO through the CLI (``python -m``); both 2 iterations of the tiny task."""
    root = tmp_path_factory.mktemp("benchmarl")
    train(
        "mappo",
        tiny_task(),
        root / "mappo",
        ITERATIONS,
        copies=COPIES,
        frames_per_batch=FRAMES,
        experiment=TINY_EXPERIMENT,
        model=TINY_MODEL,
    )
    # the CLI in a process of its own: what it pickles into config.pkl must load here (no class of its __main__)
    command = [
        sys.executable,
        "-m",
        "training.benchmarl_task",
        "--algorithm",
        "ippo",
        "--task",
        "still_water",
        "--max-iters",
        str(ITERATIONS),
        "--copies",
        str(COPIES),
        "--frames-per-batch",
        str(FRAMES),
        "--threads",
        "1",
        "--out",
        str(root / "ippo"),
        "--task-config",
        *(f"{key}={value}" for key, value in TINY_TASK.items()),
        "--experiment",
        *(f"{key}={value}" for key, value in TINY_EXPERIMENT.items()),
        "--model",
        "num_cells=[32, 32]",
    ]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "ippo on still_water: 2 iterations" in done.stdout
    return {"mappo": root / "mappo", "ippo": root / "ippo"}


def test_tasks_and_their_configs(tmp_path: Path) -> None:
    assert {task.name.lower() for task in FlowcovTask} == set(SCENARIOS)
    task = FlowcovTask.VORTEX.get_from_yaml()
    assert isinstance(task, FlowcovTaskClass) and task.env_name() == "flowcov"
    assert task.config["scenario"] == "vortex" and task.config["action_mode"] == "waypoint"
    assert task.config["grid_cells"] == 32 and task.config["boundary_penalty_shape"] == "saturating"
    assert task.supports_continuous_actions() and not task.supports_discrete_actions()
    one_task = tmp_path / "vortex.yaml"  # BenchMARL's layout: one YAML a task, hydra's defaults list ignored
    one_task.write_text("defaults:\n  - flowcov_vortex_config\n  - _self_\ngrid_cells: 16\n")
    task = FlowcovTask.VORTEX.get_from_yaml(str(one_task))
    assert task.config["scenario"] == "vortex" and task.config["grid_cells"] == 16
    assert task.config["action_mode"] == "waypoint"  # TaskConfig's default
    with pytest.raises(ValueError, match="unknown config keys"):
        make_task("vortex", {"grid": 16})
    with pytest.raises(ValueError, match="max_cycles"):
        make_task("vortex", {"max_cycles": 15})  # not a multiple of the waypoint's 10 control periods
    with pytest.raises(ValueError, match="unknown task"):
        make_task("no_such_preset")


def test_task_class_specs() -> None:
    task = tiny_task()
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    try:
        check_env_specs(env)  # the adaptor, written for torchrl 0.14, under BenchMARL's torchrl
        n, obs_dim = env.n_agents, env.flowcov.observation_dim
        assert task.group_map(env) == {"agents": env.possible_agents}
        assert task.max_steps(env) == 10
        assert task.observation_spec(env)["agents", "observation"].shape == (n, obs_dim)
        assert set(task.observation_spec(env)["agents"].keys()) == {"observation"}
        assert task.action_spec(env)["agents", "action"].shape == (n, 2)
        assert task.state_spec(env)["state"].shape == (env.flowcov.state_dim,)
        assert set(task.info_spec(env)["agents", "info"].keys()) == {"cell_cost", "cell_mass"}
        assert task.action_mask_spec(env) is None and not task.has_render(env)
        rollout = env.rollout(10, break_when_any_done=False)
        logged = task.log_info(rollout)
        assert math.isfinite(logged["collection/flowcov/final_normalized_cost"])
    finally:
        env.close()
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_the_experiment_ran(runs: dict[str, Path], algorithm: str) -> None:
    record = json.loads((runs[algorithm] / "run.json").read_text())
    assert record["algorithm"] == algorithm and record["task"] == "still_water"
    assert record["iterations"] == ITERATIONS and record["frames"] == ITERATIONS * FRAMES
    assert record["agent_steps"] == ITERATIONS * FRAMES * 8
    assert record["task_config"]["grid_cells"] == 16
    assert record["experiment_config"]["on_policy_n_envs_per_worker"] == COPIES
    assert record["versions"]["benchmarl"].startswith("1.5")
    assert record["versions"]["torchrl"].startswith("0.11")
    checkpoint = latest_checkpoint(runs[algorithm])
    assert checkpoint == (runs[algorithm] / record["checkpoint"]).resolve()
    assert checkpoint.name == f"checkpoint_{ITERATIONS * FRAMES}.pt"
    scalars = checkpoint.parent.parent / checkpoint.parent.parent.name / "scalars"
    rows = (scalars / "collection_reward_episode_reward_mean.csv").read_text().split()
    assert len(rows) == ITERATIONS and all(math.isfinite(float(row.split(",")[1])) for row in rows)
    assert (scalars / "collection_flowcov_final_normalized_cost.csv").exists()


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_the_policy_acts_in_the_env(runs: dict[str, Path], algorithm: str) -> None:
    policy = BenchMARLPolicy.load(runs[algorithm])
    # restored: the actor's weights are the checkpoint's
    saved = torch.load(policy.checkpoint, weights_only=False)["loss_agents"]
    weights = policy.actor.state_dict()
    actor_keys = [k for k, v in saved.items() if k.startswith("actor_network_params.") and torch.is_tensor(v)]
    assert actor_keys and all(
        torch.equal(weights[k.removeprefix("actor_network_params.")], saved[k]) for k in actor_keys
    )
    assert policy.env_overrides == {"action_mode": "waypoint"}

    # through the PettingZoo env (the evaluation's path) and through the TorchRL adaptor: the same actions
    kwargs = {**TINY_TASK, "action_mode": "waypoint", "boundary_penalty_shape": "saturating"}
    env = parallel_env(scenario="still_water", **kwargs)
    observations, _ = env.reset(seed=100)
    policy.reset(100)
    actions = policy.act(observations)
    assert set(actions) == set(env.possible_agents)
    assert all(a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1) for a in actions.values())
    again = policy.act(observations)
    assert all(np.array_equal(actions[a], again[a]) for a in actions)  # deterministic

    torchrl_env = FlowCoverageTorchRLEnv(2, scenario="still_water", **kwargs)
    torchrl_env.set_seed(100)
    td = torchrl_env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        batched = policy.actor(td.clone())[("agents", "action")]
    expected = np.stack([actions[a] for a in torchrl_env.possible_agents])
    np.testing.assert_allclose(batched[0].numpy(), expected, atol=1e-6)
    rollout = torchrl_env.rollout(10, policy=policy.actor, break_when_any_done=False)
    assert rollout["next", "done"][:, -1].all() and torch.isfinite(rollout["next", "agents", "reward"]).all()
    torchrl_env.close()

    for _ in range(10):
        observations, rewards, _, truncations, _ = env.step(policy.act(observations))
        assert all(np.isfinite(r) for r in rewards.values())
    assert all(truncations.values())

    sampling = BenchMARLPolicy(policy.actor, policy.agents, policy.task_config, deterministic=False)
    sampling.reset(0)
    first = sampling.act(env.reset(seed=0)[0])
    sampling.reset(0)
    assert all(np.array_equal(first[a], b) for a, b in sampling.act(env.reset(seed=0)[0]).items())


def test_scoring_by_the_projects_evaluation(
    runs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    policies = {name: BenchMARLPolicy.load(path, name=name) for name, path in runs.items()}
    evaluation = score_policies(
        policies,
        scenario="still_water",
        seeds=[100],
        out=tmp_path / "scores",
        baselines=("drift",),
        overrides=EVAL_OVERRIDES,
        workers=1,
        reference_samples=2,
        restarts=2,
        iterations=15,
        progress=False,
    )
    rows = {row["policy"]: row for row in evaluation.rows}
    assert set(rows) == {"drift", "mappo", "ippo"}
    for name in ("mappo", "ippo"):
        assert rows[name]["failures"] == 0 and math.isfinite(rows[name]["final_H_over_HCVT_mean"])
        assert "waypoint" in rows[name]["information"]

    # the CLI: --policy NAME=training.benchmarl_task:load_policy with the run folder in the environment
    monkeypatch.setenv(RUN_VARIABLE, str(runs["mappo"]))
    load_policy._policies.clear()
    status = evaluate_main(
        [
            "--scenario",
            "still_water",
            "--seeds",
            "1",
            "--first-seed",
            "100",
            "--policies",
            "drift",
            "--override",
            json.dumps(EVAL_OVERRIDES),
            "--reference-samples",
            "2",
            "--restarts",
            "2",
            "--iterations",
            "15",
            "--workers",
            "1",
            "--no-animation",
            "--out",
            str(tmp_path / "cli"),
            "--policy",
            "mappo=training.benchmarl_task:load_policy",
        ]
    )
    assert status == 0
    table = (tmp_path / "cli" / "results.md").read_text()
    assert "| mappo |" in table
    cli_row = next(
        line for line in (tmp_path / "cli" / "results.csv").read_text().splitlines() if line.startswith("mappo,")
    )
    assert float(cli_row.split(",")[2]) == pytest.approx(rows["mappo"]["final_H_over_HCVT_mean"], rel=1e-9)


def test_bad_command_lines(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for argv, message in (
        (["--task", "no_such_preset"], "--task"),
        (["--task-config", "grid=16"], "unknown config keys"),
        (["--task-config", "max_cycles=15"], "max_cycles"),
        (["--experiment", "no_such_field=1", "--out", str(tmp_path / "x")], "no_such_field"),
        (["--algorithm", "qmix"], "--algorithm"),
    ):
        with pytest.raises(SystemExit) as raised:
            benchmarl_task.main(argv)
        assert raised.value.code == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x" / "run.json").exists()
    assert benchmarl_task._assignment("lr=3e-4") == ("lr", 3e-4)  # a float, though YAML 1.1 reads a string
    assert benchmarl_task._assignment("num_cells=[64, 64]") == ("num_cells", [64, 64])
    with pytest.raises(RuntimeError, match=RUN_VARIABLE):
        benchmarl_task._RunLoader()(None)
    with pytest.raises(FileNotFoundError, match="no BenchMARL checkpoint"):
        latest_checkpoint(tmp_path)


def test_a_run_folder_is_not_overwritten(runs: dict[str, Path]) -> None:
    with pytest.raises(FileExistsError, match="run.json"):
        train("mappo", tiny_task(), runs["mappo"], 1, copies=COPIES, frames_per_batch=FRAMES)


def test_actions_of_a_batch_of_rows() -> None:
    """The policy's batched call needs only the actor's interface: a stand-in actor."""

    class Actor:
        def __call__(self, td: TensorDict) -> TensorDict:
            td.set(("agents", "action"), torch.tanh(td.get(("agents", "observation"))[..., :2]))
            return td

    policy = BenchMARLPolicy(Actor(), ["a", "b"], {"scenario": "still_water", "action_mode": "thrust"})
    rows = np.arange(8, dtype=np.float32).reshape(2, 4) / 8
    np.testing.assert_allclose(policy.actions(rows), np.tanh(rows[:, :2]), rtol=1e-6)
    assert policy.env_overrides == {"action_mode": "thrust"}
    with pytest.raises(ValueError, match="missing"):
        policy.act({"a": rows[0]})
    assert policy.act({}) == {}
