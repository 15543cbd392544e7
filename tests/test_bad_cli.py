"""Bad input never gives a wrong answer: the CLIs refuse it by name, a non-finite result is a failure, outputs
survive a failure, workers end with their parent, and the soak script runs.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines import evaluate, figures
from baselines.arguments import json_object, missing_modules, nonnegative_int, positive_int
from baselines.outputs import staged_folder

ROOT = Path(__file__).resolve().parents[1]


def _refused(main, argv: list[str], capsys: pytest.CaptureFixture[str], *names: str) -> str:
    """``main(argv)`` exits with argparse's status 2 and a message naming every one of ``names``."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2, exit_info.value
    message = capsys.readouterr().err
    for name in names:
        assert name in message, (name, message)
    return message


# ---------------------------------------------------------------------------------------- the evaluation's CLI
NAN_DENSITY = '{"density": {"weights": [NaN, 1, 1, 1, 1, 1, 1, 1, 1]}}'

EVALUATE_ROWS = [
    (["--seeds", "0"], ["--seeds", "≥ 1"]),
    (["--seeds", "-1"], ["--seeds"]),
    (["--seeds", "two"], ["--seeds", "integer"]),
    (["--first-seed", "-5"], ["--first-seed", "≥ 0"]),
    (["--override", "not json"], ["--override", "JSON"]),
    (["--override", "[1,2]"], ["--override", "JSON object", "list"]),
    (["--override", NAN_DENSITY], ["--override", "NaN"]),
    (["--override", '{"grid_cells": Infinity}'], ["--override", "Infinity"]),
    (["--override", '{"region": [0, 1e999, 0, 100]}'], ["--override", "non-finite"]),
    (["--override", '{"grid_celsl": 32}'], ["--override", "grid_celsl"]),
    (["--policies", ","], ["--policies", "empty"]),
    (["--policies", ""], ["--policies", "empty"]),
    (["--policies", "adaptive,,drift"], ["--policies", "empty"]),
    (["--policies", "adaptive,lloyd"], ["--policies", "lloyd"]),
    (["--policies", "drift,drift"], ["--policies", "twice"]),
    (["--restarts", "-1"], ["--restarts"]),
    (["--restarts", "0"], ["--restarts"]),
    (["--iterations", "0"], ["--iterations", "≥ 1"]),
    (["--reference-samples", "0"], ["--reference-samples"]),
    (["--workers", "0"], ["--workers"]),
    (["--max-cycles", "0"], ["--max-cycles"]),
    (["--frame-every", "0"], ["--frame-every"]),
    (["--scenario", "atlantis"], ["atlantis", "scenario"]),
    (["--policy", "mine"], ["--policy", "NAME=MODULE:ATTRIBUTE"]),
    (["--policy", "drift=baselines.policy:RandomPolicy"], ["--policy drift", "taken"]),
    (["--policy", "mine=baselines.policy:NoSuchPolicy"], ["--policy mine", "NoSuchPolicy"]),
]


@pytest.mark.parametrize(("argv", "names"), EVALUATE_ROWS, ids=[" ".join(a) for a, _ in EVALUATE_ROWS])
def test_the_evaluation_refuses_bad_arguments_by_name(tmp_path, capsys, argv, names) -> None:
    out = tmp_path / "out"
    _refused(evaluate.main, [*argv, "--out", str(out)], capsys, *names)
    assert not out.exists() and not list(tmp_path.iterdir())  # refused before anything ran or was written


def test_the_gif_without_imageio_is_refused_up_front(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "imageio", None)  # what a plain install (no eval extra) sees
    assert missing_modules(animation=True) == ["imageio"] and missing_modules(animation=False) == []
    _refused(evaluate.main, ["--quick", "--out", str(tmp_path / "out")], capsys, "imageio", "--no-animation", "[eval]")
    assert not list(tmp_path.iterdir())


@given(st.integers())
def test_integer_types_refuse_exactly_what_is_below_their_bound(value: int) -> None:
    for parse, minimum in ((positive_int, 1), (nonnegative_int, 0)):
        if value >= minimum:
            assert parse(str(value)) == value
        else:
            with pytest.raises(argparse.ArgumentTypeError):
                parse(str(value))


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=12,
)


def _finite(value: object) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


@given(JSON)
def test_json_object_takes_exactly_the_objects_of_finite_numbers(value: object) -> None:
    text = json.dumps(value)  # NaN and ±inf written as NaN / Infinity, as a user could
    if isinstance(value, dict) and _finite(value):
        assert json_object(text) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError):
            json_object(text)


# ---------------------------------------------------------------------------------------- the training CLIs
TRAIN_ROWS = [
    (["--timesteps", "-5"], ["--timesteps"]),
    (["--timesteps", "0"], ["--timesteps"]),
    (["--n-envs", "0"], ["--n-envs"]),
    (["--seed", "-1"], ["--seed"]),
    (["--threads", "0"], ["--threads"]),
    (["--hyperparams", "n_steps=abc"], ["'n_steps'", "int"]),
    (["--hyperparams", "n_epochs=2.5"], ["'n_epochs'"]),
    (["--hyperparams", "gamma=.nan"], ["gamma", "finite"]),
    (["--hyperparams", "gamma=.inf"], ["gamma", "finite"]),
    (["--hyperparams", "target_kl=fast"], ["'target_kl'"]),
    (["--hyperparams", "target_kl=.nan"], ["target_kl", "finite"]),
    (["--hyperparams", "learning_rate=lin_1e999"], ["'learning_rate'", "finite"]),
    (["--hyperparams", "clip_range=quick"], ["'clip_range'", "lin_"]),
    (["--hyperparams", "policy_kwargs={net_arch: [.nan, 8]}"], ["policy_kwargs.net_arch[0]"]),
    (["--hyperparams", "normalize={clip_obs: .inf}"], ["normalize.clip_obs"]),
    (["--hyperparams", "rollout_buffer_class=DictRolloutBuffer"], ["'rollout_buffer_class'"]),
    (["--hyperparams", "n_steps"], ["--hyperparams", "key=value"]),
    (["--hyperparams", "n_steps={"], ["--hyperparams", "n_steps", "YAML"]),
    (["--env-kwargs", "grid_cells=[1"], ["--env-kwargs", "grid_cells", "YAML"]),
]


@pytest.mark.parametrize(("argv", "names"), TRAIN_ROWS, ids=[" ".join(a) for a, _ in TRAIN_ROWS])
def test_training_refuses_bad_arguments_by_name(tmp_path, capsys, argv, names) -> None:
    from training import train

    base = ["--scenario", "still_water", "--log-folder", str(tmp_path), "--no-progress-bar"]
    _refused(train.main, [*base, *argv], capsys, *names)
    assert not list(tmp_path.rglob("*.yml"))  # no run folder holds anything


def test_sac_hyperparameters_are_checked_against_their_annotations() -> None:
    from training.train import validate_hyperparams

    kwargs = validate_hyperparams("sac", {"train_freq": [4, "step"], "ent_coef": "auto", "learning_rate": "lin_1e-3"})
    assert kwargs["train_freq"] == (4, "step") and kwargs["ent_coef"] == "auto" and callable(kwargs["learning_rate"])
    for bad in ({"train_freq": "often"}, {"train_freq": [4]}, {"ent_coef": [1]}, {"tau": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            validate_hyperparams("sac", bad)


TORCH_PPO_ROWS = [
    (["--total-steps", "-5"], ["--total-steps"]),
    (["--num-envs", "0"], ["--num-envs"]),
    (["--num-steps", "0"], ["--num-steps"]),
    (["--update-epochs", "0"], ["--update-epochs"]),
    (["--seed", "-1"], ["--seed"]),
    (["--gamma", "nan"], ["--gamma", "finite"]),
    (["--learning-rate", "inf"], ["--learning-rate"]),
    (["--critic", "global"], ["--critic"]),
    (["--num-envs", "1", "--num-steps", "2", "--num-minibatches", "4"], ["--num-minibatches"]),
    (["--env-kwargs", "grid_cells"], ["--env-kwargs", "KEY=VALUE"]),
    (["--env-kwargs", "grid_celsl=16"], ["--env-kwargs", "grid_celsl"]),
]


@pytest.mark.parametrize(("argv", "names"), TORCH_PPO_ROWS, ids=[" ".join(a) for a, _ in TORCH_PPO_ROWS])
def test_torch_ppo_refuses_bad_arguments_by_name(tmp_path, capsys, argv, names) -> None:
    from training import torch_ppo

    _refused(torch_ppo.main, [*argv, "--out", str(tmp_path / "runs")], capsys, *names)
    assert not (tmp_path / "runs").exists()


COMPARE_ROWS = [
    (["--seeds", "-1"], ["--seeds"]),
    (["--seeds", "3", "3"], ["--seeds", "once"]),
    (["--workers", "0"], ["--workers"]),
    (["--restarts", "-1"], ["--restarts"]),
    (["--iterations", "0"], ["--iterations"]),
    (["--reference-samples", "0"], ["--reference-samples"]),
    (["--gif-every", "0"], ["--gif-every"]),
    (["--baselines", "drift", "lloyd"], ["--baselines", "lloyd"]),
    (["--baselines"], ["nothing to evaluate"]),
    (["--env-kwargs", "max_cycles"], ["--env-kwargs"]),
]


@pytest.mark.parametrize(("argv", "names"), COMPARE_ROWS, ids=[" ".join(a) for a, _ in COMPARE_ROWS])
def test_compare_refuses_bad_arguments_by_name(tmp_path, capsys, argv, names) -> None:
    from training import compare

    out = tmp_path / "out"
    _refused(compare.main, ["--scenario", "still_water", "--out", str(out), *argv], capsys, *names)
    assert not out.exists()


# ---------------------------------------------------------------------------------------- non-finite results
QUICK = ["--quick", "--scenario", "still_water", "--seeds", "1", "--workers", "2", "--frame-every", "10"]


def test_a_non_finite_episode_is_a_failure_never_a_table_entry(tmp_path, monkeypatch, capsys) -> None:
    """An episode whose cost turns NaN (here: injected) is counted as a failure of its policy, left out of every
    number of the table, flagged in episodes.csv, and the CLI exits 1; a NaN reference is refused outright,
    leaving the previous outputs.
    """
    real_records, real_references = evaluate.collect_records, evaluate.solve_references

    def poisoned(*args, **kwargs):
        records = real_records(*args, **kwargs)
        bad = next(r for r in records if r.policy == "random")
        cost = bad.cost.copy()
        cost[len(cost) // 2] = np.nan
        return [dataclasses.replace(r, cost=cost) if r is bad else r for r in records]

    monkeypatch.setattr(evaluate, "collect_records", poisoned)
    out = tmp_path / "out"
    argv = [*QUICK, "--policies", "drift,random", "--out", str(out), "--no-animation"]
    assert evaluate.main(argv) == 1  # a random policy's failure alone would not fail the run, a non-finite one does
    assert "random, seed 0: non-finite result" in capsys.readouterr().err
    with open(out / "results.csv") as handle:
        rows = {r["policy"]: r for r in csv.DictReader(handle)}
    assert rows["random"]["failures"] == "1" and rows["drift"]["failures"] == "0"
    assert math.isfinite(float(rows["drift"]["final_H_over_HCVT_mean"]))
    line = next(line for line in (out / "results.md").read_text().splitlines() if line.startswith("| random |"))
    numbers = [cell.strip() for cell in line.split("|")[2:12]]
    assert set(numbers) <= {"–", "0/1"}, numbers  # no value at all from the non-finite episode
    with open(out / "episodes.csv") as handle:
        episodes = {r["policy"]: r for r in csv.DictReader(handle)}
    assert episodes["random"]["nonfinite"] == "True" and "of cost are NaN" in episodes["random"]["failure"]
    assert episodes["drift"]["nonfinite"] == episodes["drift"]["failed"] == "False"

    before = _snapshot(out)

    def nan_references(*args, **kwargs):
        return dataclasses.replace(real_references(*args, **kwargs), refined={0: math.nan})

    monkeypatch.setattr(evaluate, "solve_references", nan_references)
    assert evaluate.main(argv) == 1
    assert "H_CVT reference of seed 0 is not a finite positive number" in capsys.readouterr().err
    assert _snapshot(out) == before


# ---------------------------------------------------------------------------------------- outputs that survive
def _snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


def test_outputs_are_the_old_run_or_the_new_one(tmp_path, monkeypatch) -> None:
    out, cache = tmp_path / "out", tmp_path / "out" / "cache"
    assert evaluate.main([*QUICK, "--policies", "adaptive,drift", "--out", str(out), "--cache", str(cache)]) == 0
    before = _snapshot(out)
    assert "episode.gif" in before and any(name.startswith("cache/") for name in before)

    def broken(*args, **kwargs):
        raise RuntimeError("injected failure after the tables")

    monkeypatch.setattr(figures, "_fig8", broken)  # fails after the tables and the first figures are written
    with pytest.raises(RuntimeError, match="injected"):
        evaluate.main([*QUICK, "--policies", "adaptive,drift", "--out", str(out), "--cache", str(cache)])
    assert _snapshot(out) == before  # the previous run's folder, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging or backup folder left
    monkeypatch.undo()

    monkeypatch.setitem(sys.modules, "imageio", None)  # a plain install: the GIF is not asked for
    assert (
        evaluate.main(
            [*QUICK, "--policies", "adaptive,drift", "--out", str(out), "--cache", str(cache), "--no-animation"]
        )
        == 0
    )
    after = _snapshot(out)
    assert "episode.gif" not in after and "results.md" in after and "fig8_inputs.png" in after
    assert {k: v for k, v in after.items() if k.startswith("cache/")} == {
        k: v for k, v in before.items() if k.startswith("cache/")
    }  # the cached episodes moved along and were reused
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_swap_cut_short_by_a_kill_is_undone(tmp_path) -> None:
    out = tmp_path / "out"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    old = tmp_path / f".out.old-{dead.pid}"
    old.mkdir()
    (old / "results.md").write_text("previous")
    (old / "results.csv").write_text("policy\n")
    (tmp_path / f".out.tmp-{dead.pid}").mkdir()  # the killed run's half-written outputs
    with staged_folder(out) as folder:
        assert (out / "results.md").read_text() == "previous"  # put back before anything else
        (folder / "results.md").write_text("new")
        (folder / "results.csv").write_text("policy\n")
    assert (out / "results.md").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(ZeroDivisionError), staged_folder(out) as folder:
        (folder / "results.md").write_text("never seen")
        1 / 0  # noqa: B018
    assert (out / "results.md").read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_folder_that_is_not_an_evaluation_s_is_not_replaced(tmp_path, capsys) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    _refused(evaluate.main, ["--quick", "--out", str(tmp_path)], capsys, "--out", "no results.csv")
    with pytest.raises(FileExistsError):
        evaluate.score_policies({}, baselines=["drift"], out=tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


# ---------------------------------------------------------------------------------------- workers end with the parent
def _start_evaluation(tmp_path: Path) -> tuple[subprocess.Popen, list[psutil.Process]]:
    """An evaluation with 2 workers in a subprocess, once its workers are running; and those workers."""
    command = [
        sys.executable,
        "-m",
        "baselines.evaluate",
        "--scenario",
        "still_water",
        "--seeds",
        "4",
        "--workers",
        "2",
        "--no-animation",
        "--out",
        str(tmp_path / "out"),
    ]
    from baselines.workers import START_METHOD

    parent = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # the resource tracker, the fork server (when the workers start from one) and the 2 workers
    expected = 2 + (2 if START_METHOD == "forkserver" else 1)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        children = psutil.Process(parent.pid).children(recursive=True)
        if len(children) >= expected:
            time.sleep(0.5)  # let them reach their initializer
            return parent, psutil.Process(parent.pid).children(recursive=True)
        assert parent.poll() is None, "the evaluation ended before its workers started"
        time.sleep(0.1)
    parent.kill()
    raise AssertionError("no workers within 120 s")


def _alive(processes: list[psutil.Process], seconds: float) -> list[psutil.Process]:
    deadline = time.monotonic() + seconds
    while True:
        alive = []
        for process in processes:
            try:
                if process.is_running() and process.status() != psutil.STATUS_ZOMBIE:
                    alive.append(process)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_workers_end_with_their_parent(tmp_path, how) -> None:
    parent, workers = _start_evaluation(tmp_path)
    try:
        os.kill(parent.pid, getattr(signal, how))
        status = parent.wait(timeout=30)
        alive = _alive(workers, seconds=5)
    finally:
        for process in _alive(workers, 0):
            process.kill()
    assert not alive, [p.pid for p in alive]
    assert status == (-signal.SIGKILL if how == "SIGKILL" else 128 + signal.SIGTERM)
    if how == "SIGTERM":
        assert not list(tmp_path.glob(".out.*"))  # cleaned up on the way out


# ---------------------------------------------------------------------------------------- the soak script
def _ocean_extra() -> bool:
    try:
        import netCDF4  # noqa: F401
        import xarray  # noqa: F401
    except ImportError:
        return False
    return True


def test_the_soak_script_runs_every_preset_and_mode(capsys) -> None:
    from benchmarks import soak
    from flowcov_env.scenarios import ACTION_MODES, DATA_SCENARIOS, SCENARIOS

    # a few steps a run cannot tell a leak from a first compile (the travel-time kernels compile in these runs on a
    # cold cache): this test checks what the soak covers and counts; the RSS check is the long soak's
    status = soak.main(
        ["--steps", "480", "--batch", "3", "--grid-cells", "16", "--max-cycles", "4", "--single-share", "0.3"]
        + ["--rss-growth-mb", "4096"]
    )
    printed = capsys.readouterr().out
    assert status == 0, printed
    presets = [*SCENARIOS, *(DATA_SCENARIOS if _ocean_extra() else [])]  # the dataset preset on the example data
    assert {"vortex", "double_gyre", "coastal"} <= set(presets)
    table = [line for line in printed.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert len(table) == 2 * len(presets) * len(ACTION_MODES) + 1
    assert {(cells[1].strip(), cells[2].strip()) for cells in (row.split("|") for row in table[:-1])} == {
        (s, m) for s in presets for m in ACTION_MODES
    }
    total = table[-1].split("|")
    assert "total" in total[1] and int(total[4].replace(",", "")) >= 480 and total[8].strip() == "0"
    assert total[10].strip() == "0"  # no vessel on land (coastal, dataset)
    assert soak.count_nonfinite({"a": [1.0, np.array([np.nan, np.inf, 2.0])], "b": "text", "c": True}) == 2


def test_the_soak_selects_the_travel_time_presets_and_a_dataset_file(tmp_path, capsys) -> None:
    pytest.importorskip("xarray")
    pytest.importorskip("netCDF4")
    from benchmarks import soak
    from examples.ocean_dataset import write_dataset

    path = write_dataset(tmp_path / "coast.nc")
    argv = ["--scenarios", "travel_time", "--modes", "velocity", "--dataset", str(path), "--steps", "40"]
    quick = [
        "--batch",
        "2",
        "--grid-cells",
        "16",
        "--max-cycles",
        "3",
        "--single-share",
        "0.5",
        "--rss-growth-mb",
        "4096",
    ]
    assert soak.main([*argv, *quick]) == 0  # the RSS check is the long soak's (above)
    rows = [line.split("|") for line in capsys.readouterr().out.splitlines() if line.startswith("| ")][2:-1]
    assert {cells[1].strip() for cells in rows} == {"double_gyre", "vortex", "coastal", "dataset"}
    assert soak.travel_time_scenarios() == ["double_gyre", "vortex", "coastal", "dataset"]


SOAK_ROWS = [
    (["--scenarios", "atlantis"], ["--scenarios", "atlantis", "travel_time"]),
    (["--scenarios", ""], ["--scenarios", "empty"]),
    (["--scenarios", "vortex,,coastal"], ["--scenarios", "empty"]),
    (["--scenarios", "travel-time"], ["--scenarios", "travel-time"]),
    (["--modes", "paddle"], ["--modes", "paddle"]),
    (["--dataset", "/no/such/coast.nc", "--scenarios", "dataset"], ["--dataset", "no such file"]),
    (["--seconds", "0"], ["--seconds", "> 0"]),
    (["--seconds", "nan"], ["--seconds"]),
    (["--steps", "0"], ["--steps"]),
    (["--single-share", "1.5"], ["--single-share", "between 0 and 1"]),
]


@pytest.mark.parametrize(("argv", "names"), SOAK_ROWS, ids=[" ".join(a) for a, _ in SOAK_ROWS])
def test_the_soak_refuses_bad_arguments_by_name(capsys, argv, names) -> None:
    from benchmarks import soak

    _refused(soak.main, argv, capsys, *names)


def test_the_soak_without_the_ocean_extra_leaves_the_dataset_out_or_refuses_it(monkeypatch, capsys) -> None:
    from benchmarks import soak

    monkeypatch.setitem(sys.modules, "xarray", None)  # a plain install: the example dataset cannot be written
    _refused(soak.main, ["--scenarios", "dataset"], capsys, "--scenarios dataset", "ocean extra", "--dataset")
    quick = [
        "--modes",
        "thrust",
        "--single-share",
        "1",
        "--grid-cells",
        "16",
        "--max-cycles",
        "2",
        "--rss-growth-mb",
        "4096",
    ]
    for group in ([], ["--scenarios", "all"], ["--scenarios", "travel_time"]):  # a group goes on without it
        status = soak.main([*group, *quick, "--steps", "9"])
        printed = capsys.readouterr().out
        assert status == 0 and "leaving out dataset" in printed and "| dataset |" not in printed
