"""Train → resume → load → compare on a tiny problem, seeded determinism, exact resume (after a kill and
after SIGINT/SIGTERM), the progress log, a recipe for every preset, compare's grouping by configuration,
and bootstrapping.

Everything runs on a 16 × 16 grid with 20-second episodes of 5-second waypoint steps, so the whole file
takes well under a minute; training to a good policy is the recipe's job (README, "Training"), not these tests'.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import obs_as_tensor

from baselines.arguments import parse_key_values
from flowcov_env import parallel_env
from flowcov_env.scenarios import DATA_SCENARIOS, SCENARIOS
from training import compare, train
from training.envs import make_vec_env, resolve_scenario, scenario_to_data
from training.policies import SB3Policy

pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

TINY_ENV = ["grid_cells=16", "max_cycles=20", "waypoint={hold: 5}"]
TINY_PARAMS = ["n_steps=8", "batch_size=32", "n_epochs=2", "eval_freq=64", "save_freq=64", "n_envs=1", "n_eval_envs=1"]
ROLLOUT = 8 * 8  # n_steps × 8 vessel rows
REPO = Path(__file__).resolve().parents[1]


def _train(tmp_path: Path, *extra: str, timesteps: int = 4 * ROLLOUT, seed: int = 3) -> Path:
    return train.main(
        [
            "--algo",
            "ppo",
            "--scenario",
            "still_water",
            "--seed",
            str(seed),
            "--timesteps",
            str(timesteps),
            "--log-folder",
            str(tmp_path),
            "--env-kwargs",
            *TINY_ENV,
            "--hyperparams",
            *TINY_PARAMS,
            "--no-progress-bar",
            *extra,
        ]
    )


def _weights(run_dir: Path, name: str = "model.zip") -> dict[str, torch.Tensor]:
    return PPO.load(str(run_dir / name), device="cpu").policy.state_dict()


def _same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_smoke_train_resume_compare(tmp_path: Path) -> None:
    run_dir = _train(tmp_path)
    assert run_dir == tmp_path / "ppo" / "still_water_1"
    for name in ("model.zip", "best_model.zip", "evaluations.npz", "config.yml", "args.yml", "vecnormalize.pkl"):
        assert (run_dir / name).exists(), name
    assert any((run_dir / "tb").rglob("events.out.tfevents.*"))
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["env_config"]["grid_cells"] == 16 and config["env_config"]["action_mode"] == "waypoint"
    assert config["hyperparams"]["n_steps"] == 8 and config["n_timesteps"] == 4 * ROLLOUT
    assert [p.name for p in train.checkpoints(run_dir)][0] == f"rl_model_{4 * ROLLOUT}_steps"
    assert not list(run_dir.rglob(".*partial*"))  # no temporary file left behind

    resumed = train.main(["--resume", str(run_dir), "--timesteps", str(6 * ROLLOUT), "--no-progress-bar"])
    assert resumed == run_dir
    assert PPO.load(str(run_dir / "model.zip"), device="cpu").num_timesteps == 6 * ROLLOUT
    assert len(yaml.safe_load((run_dir / "config.yml").read_text())["training_sessions"]) == 2
    shorter = _train(tmp_path, timesteps=ROLLOUT)
    assert shorter.name == "still_water_2"  # numbered folders

    policy = SB3Policy.load(run_dir)
    env = policy.make_env("still_water", grid_cells=16, max_cycles=20)
    assert env.config.action_mode == "waypoint" and env.config.waypoint.hold == 5.0
    observations, _ = env.reset(seed=0)
    actions = policy.act(observations)
    assert set(actions) == set(env.possible_agents)
    assert all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in actions.values())
    policy.check_env(env)
    with pytest.raises(ValueError, match="action_mode"):
        policy.check_env(parallel_env(scenario="still_water", grid_cells=16))

    # another seed of run_dir's configuration, in another log folder under the same folder name
    other_seed = tmp_path / "more" / "ppo" / "still_water_1"
    shutil.copytree(run_dir, other_seed)
    config = yaml.safe_load((other_seed / "config.yml").read_text())
    (other_seed / "config.yml").write_text(yaml.safe_dump({**config, "seed": 9}, sort_keys=False))
    out = compare.main(
        [
            str(run_dir),
            str(other_seed),
            str(shorter),
            "--scenario",
            "still_water",
            "--seeds",
            "0",
            "1",
            "--env-kwargs",
            "grid_cells=16",
            "max_cycles=20",
            "--baselines",
            "drift",
            "random",
            "--out",
            str(tmp_path / "cmp"),
            "--gif-every",
            "2",
            "--reference-samples",
            "2",
            "--restarts",
            "2",
            "--iterations",
            "10",
            "--no-progress",
        ]
    )
    for name in (
        "results.md",
        "results.csv",
        "cost_ratio.png",
        "learning_curves.png",
        "still_water_1.gif",
        "compare.yml",
    ):
        assert (out / name).exists(), name
    table = (out / "results.md").read_text()
    rows = [
        "| drift |",
        "| random |",
        f"| ppo {tmp_path.name}/ppo/still_water_1 [n_timesteps=384] |",
        "| ppo more/ppo/still_water_1 [n_timesteps=384] |",
        "| ppo still_water_2 [n_timesteps=64] |",
        "| ppo (still_water) [n_timesteps=384], all 2 runs |",  # the two seeds of one configuration
    ]
    for row in rows:
        assert row in table, row
    assert "all 3 runs" not in table  # the 64-step run is not pooled with the 384-step ones
    configurations = yaml.safe_load((out / "compare.yml").read_text())["configurations"]
    assert configurations == {
        "ppo (still_water) [n_timesteps=384]": [str(run_dir), str(other_seed)],
        "ppo (still_water) [n_timesteps=64]": [str(shorter)],
    }


def test_seeded_runs_are_identical(tmp_path: Path) -> None:
    first = _train(tmp_path / "a")
    second = _train(tmp_path / "b")
    assert _same_weights(_weights(first), _weights(second))
    other = _train(tmp_path / "c", seed=4)
    assert not _same_weights(_weights(first), _weights(other))


class _Kill(BaseCallback):
    """Stands for kill -9: stops training at the start of the rollout after ``steps``, once the run has checkpointed."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps >= self.steps:
            raise KeyboardInterrupt

    def _on_step(self) -> bool:
        return True


def test_a_resumed_run_is_the_run_it_would_have_been(tmp_path: Path) -> None:
    straight = _train(tmp_path / "straight", timesteps=6 * ROLLOUT)
    env_kwargs = parse_key_values(TINY_ENV)
    with pytest.raises(KeyboardInterrupt):
        train.train(
            "ppo",
            "still_water",
            seed=3,
            timesteps=6 * ROLLOUT,
            env_kwargs=env_kwargs,
            hyperparams=parse_key_values(TINY_PARAMS),
            log_folder=tmp_path / "killed",
            progress_bar=False,
            callbacks=[_Kill(3 * ROLLOUT)],
        )
    split = tmp_path / "killed" / "ppo" / "still_water_1"
    assert not (split / "model.zip").exists() and train.checkpoints(split)[0].name == f"rl_model_{3 * ROLLOUT}_steps"
    train.main(["--resume", str(split), "--no-progress-bar"])  # the run's own total: 6 rollouts
    assert _same_weights(_weights(straight), _weights(split))
    assert _same_weights(_weights(straight, "best_model.zip"), _weights(split, "best_model.zip"))
    a, b = np.load(straight / "evaluations.npz"), np.load(split / "evaluations.npz")
    assert a["timesteps"].tolist() == b["timesteps"].tolist() == [64, 128, 192, 256, 320, 384]  # appended, none twice
    np.testing.assert_array_equal(a["results"], b["results"])
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def steps(run_dir: Path) -> list[int]:
        (folder,) = (run_dir / "tb").iterdir()
        accumulator = EventAccumulator(str(folder))
        accumulator.Reload()
        return [e.step for e in accumulator.Scalars("eval/mean_reward")]

    assert steps(straight) == steps(split)  # TensorBoard: no point written twice


def test_resume_falls_back_past_a_truncated_checkpoint(tmp_path: Path) -> None:
    run_dir = _train(tmp_path, timesteps=2 * ROLLOUT)
    newest = train.checkpoints(run_dir)[0]
    (newest / "model.zip").write_bytes((newest / "model.zip").read_bytes()[:100])  # a kill mid-write, unguarded
    with pytest.warns(UserWarning, match="does not load"):
        train.main(["--resume", str(run_dir), "--timesteps", str(3 * ROLLOUT), "--no-progress-bar"])
    assert PPO.load(str(run_dir / "model.zip"), device="cpu").num_timesteps == 3 * ROLLOUT


def test_bad_settings_are_refused_before_any_folder_is_made(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        _train(tmp_path, "n_epoch=3")  # a misspelt PPO argument
    with pytest.raises(SystemExit):
        _train(tmp_path, "n_epochs=2.5")
    with pytest.raises(SystemExit):
        _train(tmp_path, "eval_freq=0")
    for interval in ("-1", "nan", "soon"):
        with pytest.raises(SystemExit):
            _train(tmp_path, "--log-interval", interval)
    with pytest.raises(ValueError, match="unknown hyperparameter 'tau'"):
        train.validate_hyperparams("ppo", {"tau": 0.1})
    assert not (tmp_path / "ppo").exists() or not list((tmp_path / "ppo").iterdir())
    run_dir = _train(tmp_path, timesteps=ROLLOUT)
    with pytest.raises(ValueError, match="takes --timesteps only"):
        train.train(resume=run_dir, hyperparams={"n_epochs": 3})
    with pytest.raises(SystemExit):
        train.main(["--resume", str(run_dir), "--seed", "5"])


class _TruncationProbe(BaseCallback):
    """Records, at every truncated step, the raw reward and what the rollout buffer stores for that row."""

    def __init__(self) -> None:
        super().__init__()
        self.pending: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.checked = 0

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        rows = [
            i
            for i, (info, done) in enumerate(zip(infos, dones, strict=True))
            if done and info.get("TimeLimit.truncated")
        ]
        if rows:
            terminal = np.stack([infos[i]["terminal_observation"] for i in rows])
            self.pending.append(
                (self.model.rollout_buffer.pos, np.array(rows), self.locals["rewards"][rows].copy(), terminal)
            )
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
    train.train(
        "ppo",
        "still_water",
        seed=0,
        timesteps=4 * ROLLOUT,
        env_kwargs={"grid_cells": 16, "max_cycles": 20, "waypoint": {"hold": 5}},
        hyperparams={"n_steps": 8, "batch_size": 32, "n_epochs": 1, "n_envs": 1},
        log_folder=tmp_path,
        progress_bar=False,
        callbacks=[probe],
    )
    assert probe.checked >= 8 * 6  # 8 steps per rollout, 4 per episode: 2 truncations × 8 vessels each rollout


def test_vec_env_rows_and_truncation_info() -> None:
    venv = make_vec_env("still_water", {"grid_cells": 16, "max_cycles": 3}, n_envs=2, seed=5)
    try:
        assert venv.num_envs == 16
        venv.reset()
        for _ in range(3):
            _, _, dones, infos = venv.step(np.zeros((16, 2), dtype=np.float32))
        assert dones.all() and all(
            i["TimeLimit.truncated"] and "terminal_observation" in i and "episode" in i for i in infos
        )
        assert all(0 < i["normalized_cost"] < 10 for i in infos)
    finally:
        venv.close()


def test_configuration_is_plain_data_and_safe() -> None:
    config = resolve_scenario("default", {"grid_cells": 16, "vessel": {"thrust_max": 2.0}})
    data = scenario_to_data(config)
    assert yaml.safe_load(yaml.safe_dump(data)) == data
    assert data["current"]["kind"] == "rotary_tidal"
    rebuilt = resolve_scenario("default", {k: v for k, v in data.items() if k != "name"})
    assert rebuilt == config
    assert parse_key_values(["a=1", "b={c: [1, 2]}", "d=velocity"]) == {
        "a": 1,
        "b": {"c": [1, 2]},
        "d": "velocity",
    }
    kwargs = train.resolve_policy_kwargs({"activation_fn": "relu", "net_arch": {"pi": [8], "vf": [8]}})
    assert kwargs["activation_fn"] is torch.nn.ReLU
    with pytest.raises(ValueError, match="activation_fn"):
        train.resolve_policy_kwargs({"activation_fn": "__import__('os')"})
    hyper = train.load_hyperparams("ppo", "still_water", overrides={"policy_kwargs": {"net_arch": [8]}})
    assert hyper["policy_kwargs"]["net_arch"] == [8] and hyper["policy_kwargs"]["activation_fn"] == "tanh"
    for algo in ("ppo", "sac"):
        for scenario in ("still_water", "default", "strong_current"):
            hyper = train.load_hyperparams(algo, scenario)
            assert hyper["env_kwargs"]["action_mode"] == "waypoint"
            train.validate_hyperparams(algo, hyper)


@pytest.mark.parametrize("critic", ["local", "state"])
def test_plain_torch_ppo_trains_through_the_env_interface(tmp_path: Path, critic: str) -> None:
    from training import torch_ppo

    run_dir = torch_ppo.main(
        [
            "--scenario",
            "still_water",
            "--total-steps",
            "256",
            "--num-envs",
            "2",
            "--num-steps",
            "8",
            "--update-epochs",
            "2",
            "--critic",
            critic,
            "--out",
            str(tmp_path),
            "--env-kwargs",
            "grid_cells=16",
            "max_cycles=20",
            "waypoint={hold: 5}",
        ]
    )
    rows = (run_dir / "progress.csv").read_text().strip().splitlines()
    assert rows[0].startswith("update,agent_steps") and len(rows) == 1 + 2  # 256 agent-steps = 2 updates of 128
    assert rows[-1].split(",")[4] != ""  # episodes ended within the rollouts: their final H/H_ref is logged
    policy = torch_ppo.TorchPolicy.load(run_dir)
    assert policy.env_overrides["action_mode"] == "waypoint"
    env = parallel_env(scenario="still_water", **{**policy.env_overrides, "grid_cells": 16, "max_cycles": 20})
    observations, _ = env.reset(seed=0)
    actions = policy.act(observations)
    assert set(actions) == set(env.agents) and all(np.all(np.abs(a) <= 1) for a in actions.values())
    if critic == "state":
        out = compare.main(
            [
                str(run_dir),
                "--scenario",
                "still_water",
                "--seeds",
                "0",
                "--env-kwargs",
                "grid_cells=16",
                "max_cycles=20",
                "--baselines",
                "drift",
                "--out",
                str(tmp_path / "cmp"),
                "--no-gif",
                "--reference-samples",
                "2",
                "--restarts",
                "2",
                "--iterations",
                "10",
                "--no-progress",
            ]
        )
        assert "| torch_ppo still_water_1 |" in (out / "results.md").read_text()
    with pytest.raises(ValueError, match="critic"):
        torch_ppo.train(torch_ppo.Arguments(critic="global", out=str(tmp_path)))


def test_score_policies_takes_any_callable(tmp_path: Path) -> None:
    from baselines.evaluate import score_policies
    from baselines.policy import ArrayPolicy

    hold = {"action_mode": "waypoint", "waypoint": {"hold": 5.0}}
    evaluation = score_policies(
        {"zeros": lambda obs: {a: np.zeros(2) for a in obs}, "batched": ArrayPolicy(lambda x: 0.1 * x[:, :2])},
        scenario="still_water",
        seeds=[3],
        out=tmp_path,
        baselines=["drift"],
        overrides={"grid_cells": 16, "max_cycles": 20},
        env_overrides={"batched": hold},
        reference_samples=2,
        restarts=2,
        iterations=10,
        progress=False,
        workers=1,
    )
    names = [row["policy"] for row in evaluation.rows]
    assert names == ["drift", "zeros", "batched"]
    zeros = next(r for r in evaluation.records if r.policy == "zeros")
    drift = next(r for r in evaluation.records if r.policy == "drift")
    np.testing.assert_array_equal(zeros.cost, drift.cost)  # zero thrust is drift, on the same seed
    batched = next(r for r in evaluation.records if r.policy == "batched")
    assert batched.times[1] == 5.0  # its waypoint interface: one step spans the hold
    assert (tmp_path / "results.md").exists() and (tmp_path / "cost_ratio.png").exists()


# ---------------------------------------------------------------------------------------- recipes
def test_every_preset_has_a_recipe_and_a_missing_one_is_refused(tmp_path: Path) -> None:
    presets = [*SCENARIOS, *DATA_SCENARIOS]
    assert {"vortex", "double_gyre", "coastal", "dataset"} <= set(presets)
    for algo in ("ppo", "sac"):
        table = yaml.safe_load((train.HYPERPARAMS_DIR / f"{algo}.yml").read_text())
        assert set(presets) <= set(table), f"{algo}.yml lacks {sorted(set(presets) - set(table))}"
        for scenario in presets:
            hyper = train.load_hyperparams(algo, scenario)
            assert hyper["env_kwargs"]["action_mode"] == "waypoint"
            train.validate_hyperparams(algo, hyper)
    for scenario in ("vortex", "double_gyre", "coastal", "dataset"):  # the recipe trained on vortex
        hyper = train.load_hyperparams("ppo", scenario)
        assert (hyper["n_envs"], hyper["n_timesteps"]) == (32, 5_000_000)
    for scenario in ("vortex", "double_gyre", "coastal"):
        resolve_scenario(scenario, train.load_hyperparams("ppo", scenario)["env_kwargs"])

    recipe = tmp_path / "mine.yml"
    recipe.write_text("defaults:\n  n_epochs: 3\nstill_water: {}\ndefault: {}\n")
    with pytest.raises(ValueError, match=r"no ppo hyperparameters for scenario 'vortex'") as error:
        train.load_hyperparams("ppo", "vortex", recipe)
    assert str(recipe) in str(error.value) and "['default', 'still_water']" in str(error.value)
    assert train.load_hyperparams("ppo", "still_water", recipe)["n_epochs"] == 3
    with pytest.raises(ValueError, match="'defaults'"):
        train.load_hyperparams("ppo", "defaults", recipe)
    with pytest.raises(SystemExit):  # the CLI: refused before any folder is made
        train.main(["--scenario", "vortex", "--hyperparams-file", str(recipe), "--log-folder", str(tmp_path / "logs")])
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").rglob("config.yml"))


# ---------------------------------------------------------------------------------------- progress and stops
_PROGRESS = re.compile(r"steps ([\d,]+)/([\d,]+) \([\d.]+ %\) \| [\d,]+ agent-steps/s \| ep_rew_mean \S+ .*\| eta ")


class _Signal(BaseCallback):
    """Sends ``signum`` to this process in the middle of the rollout after ``steps`` (or at the training start)."""

    def __init__(self, signum: int, steps: int | None) -> None:
        super().__init__()
        self.signum, self.steps, self.sent = signum, steps, False

    def _on_training_start(self) -> None:
        if self.steps is None:
            self.sent = True
            os.kill(os.getpid(), self.signum)

    def _on_step(self) -> bool:
        if not self.sent and self.steps is not None and self.model.num_timesteps >= self.steps:
            self.sent = True
            os.kill(os.getpid(), self.signum)
        return True


def test_sigint_stops_at_a_checkpoint_the_run_resumes_from_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    straight = _train(tmp_path / "straight", timesteps=6 * ROLLOUT)
    capsys.readouterr()
    with pytest.raises(train.TrainingStopped) as stopped:
        train.train(
            "ppo",
            "still_water",
            seed=3,
            timesteps=6 * ROLLOUT,
            env_kwargs=parse_key_values(TINY_ENV),
            hyperparams=parse_key_values([*TINY_PARAMS, "save_freq=1000000"]),  # no periodic checkpoint
            log_folder=tmp_path / "stopped",
            progress_bar=False,
            log_interval=0,
            callbacks=[_Signal(signal.SIGINT, 2 * ROLLOUT + 3 * 8)],  # 3 steps into the 3rd rollout
        )
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handlers are put back
    assert stopped.value.exit_code == 130 and stopped.value.steps == 3 * ROLLOUT  # after the rollout under way
    split = tmp_path / "stopped" / "ppo" / "still_water_1"
    assert (
        [p.name for p in train.checkpoints(split)]
        == [f"rl_model_{3 * ROLLOUT}_steps"]
        == [stopped.value.checkpoint.name]
    )
    assert not (split / "model.zip").exists() and not list(split.rglob(".*partial*"))
    session = yaml.safe_load((split / "config.yml").read_text())["training_sessions"][-1]
    assert session["agent_steps"] == 3 * ROLLOUT and session["stopped_by"] == "SIGINT"

    log = (split / "train.log").read_text()  # progress every rollout (log_interval=0), the stop and the checkpoint
    assert [int(m.group(1)) for m in _PROGRESS.finditer(log)] == [ROLLOUT, 2 * ROLLOUT, 3 * ROLLOUT]
    assert "evaluation at 192 agent-steps" in log and "checkpoint checkpoints/rl_model_192_steps" in log
    assert "SIGINT: stopped at 192 agent-steps (checkpoint rl_model_192_steps)" in log
    printed = capsys.readouterr().out  # stdout is not a terminal: the same lines, no progress bar
    assert [int(m.group(1)) for m in _PROGRESS.finditer(printed)] == [ROLLOUT, 2 * ROLLOUT, 3 * ROLLOUT]

    train.main(["--resume", str(split), "--no-progress-bar"])  # the run's own total
    assert _same_weights(_weights(straight), _weights(split))
    assert _same_weights(_weights(straight, "best_model.zip"), _weights(split, "best_model.zip"))
    a, b = np.load(straight / "evaluations.npz"), np.load(split / "evaluations.npz")
    assert a["timesteps"].tolist() == b["timesteps"].tolist() == [64, 128, 192, 256, 320, 384]
    np.testing.assert_array_equal(a["results"], b["results"])
    log = (split / "train.log").read_text()  # appended by the second session
    assert "resumed at 192 of 384 agent-steps" in log and "done: 384 agent-steps" in log


def test_a_stop_before_the_first_step_leaves_no_folder(tmp_path: Path) -> None:
    with pytest.raises(train.TrainingStopped) as stopped:
        train.train(
            "ppo",
            "still_water",
            seed=3,
            timesteps=2 * ROLLOUT,
            env_kwargs=parse_key_values(TINY_ENV),
            hyperparams=parse_key_values(TINY_PARAMS),
            log_folder=tmp_path,
            progress_bar=False,
            callbacks=[_Signal(signal.SIGINT, None)],
        )
    assert stopped.value.checkpoint is None and stopped.value.steps == 0
    assert not list((tmp_path / "ppo").iterdir())


def test_sigterm_to_a_cli_run_checkpoints_and_resume_loses_no_step(tmp_path: Path) -> None:
    """A real process, stdout a pipe: progress lines arrive as they are written, SIGTERM exits 143 after a
    checkpoint at the step reached, and the resumed run is the straight run (constant schedules, so the total
    given at the start does not matter).
    """
    params = [*TINY_PARAMS, "save_freq=1000000", "learning_rate=0.0003"]
    command = [sys.executable, "-m", "training.train", "--scenario", "still_water", "--seed", "3"]
    command += ["--timesteps", str(1000 * ROLLOUT), "--log-folder", str(tmp_path / "cli"), "--log-interval", "0"]
    command += ["--env-kwargs", *TINY_ENV, "--hyperparams", *params]
    process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(process.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120
        while not any((m := _PROGRESS.search(line)) and int(m.group(1)) >= 3 * ROLLOUT for line in list(lines)):
            assert process.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.02)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=120) == 143, "".join(lines)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    reader.join(timeout=10)
    run_dir = tmp_path / "cli" / "ppo" / "still_water_1"
    (newest,) = train.checkpoints(run_dir)  # the stop's: no periodic one (save_freq), no final one
    stopped_at = int(re.fullmatch(r"rl_model_(\d+)_steps", newest.name).group(1))
    assert stopped_at >= 3 * ROLLOUT and stopped_at % ROLLOUT == 0 and stopped_at < 1000 * ROLLOUT
    assert PPO.load(str(newest / "model.zip"), device="cpu").num_timesteps == stopped_at
    assert (newest / "vecnormalize.pkl").exists() and (newest / "state.pkl").exists()
    assert f"SIGTERM: stopped at {stopped_at:,} agent-steps" in "".join(lines)
    assert f"SIGTERM: stopped at {stopped_at:,} agent-steps" in (run_dir / "train.log").read_text()
    session = yaml.safe_load((run_dir / "config.yml").read_text())["training_sessions"][-1]
    assert (session["agent_steps"], session["stopped_by"]) == (stopped_at, "SIGTERM")

    total = stopped_at + 2 * ROLLOUT
    train.main(["--resume", str(run_dir), "--timesteps", str(total), "--no-progress-bar"])
    straight = train.main(
        ["--scenario", "still_water", "--seed", "3", "--timesteps", str(total), "--log-folder", str(tmp_path / "a")]
        + ["--env-kwargs", *TINY_ENV, "--hyperparams", *params, "--no-progress-bar"]
    )
    assert PPO.load(str(run_dir / "model.zip"), device="cpu").num_timesteps == total
    assert _same_weights(_weights(straight), _weights(run_dir))
    a, b = np.load(straight / "evaluations.npz"), np.load(run_dir / "evaluations.npz")
    assert b["timesteps"].tolist() == a["timesteps"].tolist() == list(range(ROLLOUT, total + 1, ROLLOUT))
    np.testing.assert_array_equal(a["results"], b["results"])


# ---------------------------------------------------------------------------------------- compare's groups
def _fake_run(folder: Path, config: dict, **changes: object) -> Path:
    """A run folder with only a ``config.yml``: ``config`` with dotted ``changes`` (``"hyperparams.n_epochs"``)."""
    data = yaml.safe_load(yaml.safe_dump(config))
    for key, value in changes.items():
        *path, last = key.split(".")
        node = data
        for part in path:
            node = node[part]
        node[last] = value
    folder.mkdir(parents=True)
    (folder / "config.yml").write_text(yaml.safe_dump(data, sort_keys=False))
    return folder


def test_compare_groups_runs_by_their_configuration(tmp_path: Path) -> None:
    hyper = train.load_hyperparams("ppo", "vortex")
    config = {
        "algo": "ppo",
        "scenario": "vortex",
        "seed": 0,
        "n_timesteps": 1_000_000,
        "n_vessels": 8,
        "hyperparams": {**hyper, "n_timesteps": 1_000_000},
        "env_config": scenario_to_data(resolve_scenario("vortex", hyper["env_kwargs"])),
        "versions": {"flowcov_env": "1"},
        "training_sessions": [{"agent_steps": 1_000_000}],
    }
    five = {"n_timesteps": 5_000_000, "hyperparams.n_timesteps": 5_000_000}
    runs = [
        _fake_run(tmp_path / "logs" / "ppo" / "vortex_1", config),
        _fake_run(tmp_path / "logs" / "ppo" / "vortex_2", config, seed=1, **{"versions.flowcov_env": "2"}),
        _fake_run(tmp_path / "logs_5M" / "ppo" / "vortex_1", config, **five),
        _fake_run(tmp_path / "logs_5M" / "ppo" / "vortex_2", config, seed=1, training_sessions=[], **five),
    ]
    groups = compare.run_groups(runs)
    assert [groups[r] for r in runs] == [
        ("ppo (vortex) [n_timesteps=1M]", "n_timesteps=1M"),
        ("ppo (vortex) [n_timesteps=1M]", "n_timesteps=1M"),  # seed, versions, sessions: the same configuration
        ("ppo (vortex) [n_timesteps=5M]", "n_timesteps=5M"),
        ("ppo (vortex) [n_timesteps=5M]", "n_timesteps=5M"),
    ]
    assert compare.run_groups(runs[:2]) == {r: ("ppo (vortex)", "") for r in runs[:2]}  # one configuration: as before
    names = compare.run_names(runs)  # parents added where folder names clash
    assert [names[r] for r in runs] == [
        "logs/ppo/vortex_1",
        "logs/ppo/vortex_2",
        "logs_5M/ppo/vortex_1",
        "logs_5M/ppo/vortex_2",
    ]
    assert compare.run_names([runs[0], runs[1]]) == {runs[0]: "vortex_1", runs[1]: "vortex_2"}
    with pytest.raises(ValueError, match="given twice"):
        compare.run_names([runs[0], runs[0]])

    # env overrides show as env.<key> (not the resolved scenario's copy), hyperparameters by name; another
    # training scenario is another group already
    overrides = {
        "hyperparams.env_kwargs": {**hyper["env_kwargs"], "max_cycles": 200},
        "env_config.max_cycles": 200,
        "hyperparams.n_epochs": 10,
    }
    others = [
        _fake_run(tmp_path / "b" / "vortex_1", config),
        _fake_run(tmp_path / "b" / "vortex_2", config, **overrides),
        _fake_run(tmp_path / "b" / "coastal_1", config, scenario="coastal", **overrides),
    ]
    labels = [label for label, _ in map(compare.run_groups(others).get, others)]
    assert labels == [
        "ppo (vortex) [n_epochs=5, env.max_cycles=unset]",
        "ppo (vortex) [n_epochs=10, env.max_cycles=200]",
        "ppo (coastal)",
    ]
    torch_runs = [
        _fake_run(tmp_path / "t" / f"still_water_{i}", {"algo": "torch_ppo", "arguments": arguments, "env_config": {}})
        for i, arguments in enumerate(
            [
                {"scenario": "still_water", "seed": 0, "out": "a", "threads": 1, "total_steps": 100},
                {"scenario": "still_water", "seed": 1, "out": "b", "threads": 2, "total_steps": 100},
                {"scenario": "still_water", "seed": 0, "out": "a", "threads": 1, "total_steps": 200000},
            ]
        )
    ]
    assert [compare.run_groups(torch_runs)[r][0] for r in torch_runs] == [
        "torch_ppo (still_water) [total_steps=100]",
        "torch_ppo (still_water) [total_steps=100]",
        "torch_ppo (still_water) [total_steps=200k]",
    ]
