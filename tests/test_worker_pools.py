"""The worker pools (:mod:`baselines.workers`): safe under every numba threading layer after the parent ran a parallel
kernel, a stuck or dead worker reported by the job it runs, results and errors passed through, a script without a
``__main__`` guard served.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from baselines.workers import START_METHOD, WorkerDiedError, WorkerStalledError, worker_pool

ROOT = Path(__file__).resolve().parents[1]

#: The parent runs numba's parallel kernels (the travel-time tables of a vortex, a batch with parallel=True) on one
#: grid, then the pooled evaluation runs vortex episodes on another: each worker builds and runs its own parallel
#: kernels, which hang (or are killed by GNU OpenMP) in a worker forked from this parent.
POOLED_EVALUATION = """
import sys

import numpy as np
import numba

from flowcov_env import BatchedFlowCoverageEnv

try:
    env = BatchedFlowCoverageEnv(2, scenario="vortex", grid_cells=20, max_cycles=4, parallel=True)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros((2, env.n_agents, 2)))
    layer = numba.threading_layer()  # raises unless a parallel kernel ran here
except ValueError as error:
    if "threading layer" in str(error).lower():
        print("SKIP", error)
        sys.exit(0)
    raise
print("LAYER", layer, flush=True)

from baselines.evaluate import collect_records

records = collect_records(
    "vortex", {"grid_cells": 16, "max_cycles": 4}, ["drift", "random"], [0, 1], workers=2, progress=False
)
assert len(records) == 4 and not any(r.failed for r in records), [r.failure for r in records]
print("DONE", layer)
"""


@pytest.mark.parametrize("layer", ["default", "omp", "tbb", "workqueue"])
def test_the_pooled_evaluation_runs_after_a_parallel_kernel_under_every_threading_layer(layer: str) -> None:
    env = {**os.environ, "FLOWCOV_WORKER_STALL_SECONDS": "30"}  # a stuck worker fails the run quickly
    env.pop("NUMBA_THREADING_LAYER", None)
    if layer != "default":
        env["NUMBA_THREADING_LAYER"] = layer
    started = time.monotonic()
    try:
        result = subprocess.run(
            [sys.executable, "-c", POOLED_EVALUATION], cwd=ROOT, env=env, capture_output=True, text=True, timeout=180
        )
    except subprocess.TimeoutExpired as error:  # the hang of a forked worker, without the pool's watch
        raise AssertionError(f"the pooled evaluation under {layer!r} hung: {error.stderr}") from None
    output = result.stdout
    if output.startswith("SKIP"):
        pytest.skip(f"numba's {layer!r} threading layer is not available here: {output[5:].strip()}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "DONE" in output, output
    ran = output.split("LAYER")[1].split()[0]
    assert layer in ("default", ran), (layer, ran)
    assert time.monotonic() - started < 120


def test_a_worker_that_makes_no_progress_is_reported_by_its_job() -> None:
    started = time.monotonic()
    with pytest.raises(WorkerStalledError, match=r"job the sleeper made no progress .* in worker \d+") as caught:
        with worker_pool(1, stall_seconds=1.0) as pool:
            future = pool.submit(time.sleep, 600, label="the sleeper")
            processes = pool.processes
            for _ in pool.as_completed([future]):
                pass
    assert time.monotonic() - started < 60
    assert "FLOWCOV_WORKER_STALL_SECONDS" in str(caught.value)
    for process in processes:
        process.join(timeout=10)
        assert not process.is_alive()  # the pool was stopped, the sleeper with it


def test_a_job_past_its_timeout_is_reported() -> None:
    with pytest.raises(WorkerStalledError, match=r"job the counter has run \d+ s .* past the timeout of 1 s"):
        with worker_pool(1, timeout=1.0) as pool:
            future = pool.submit(sum, range(10**12), label="the counter")  # busy: never stalled, but too long
            for _ in pool.as_completed([future]):
                pass


def test_a_worker_that_dies_is_reported_by_its_job() -> None:
    with pytest.raises(WorkerDiedError, match="died while running the quitter"):
        with worker_pool(1) as pool:
            future = pool.submit(os._exit, 3, label="the quitter")
            for _ in pool.as_completed([future]):
                pass


def test_results_and_errors_of_jobs_pass_through() -> None:
    with worker_pool(2) as pool:
        good, bad = pool.submit(math.sqrt, 16.0), pool.submit(math.sqrt, -1.0)
        done = list(pool.as_completed([good, bad]))
        assert set(done) == {good, bad}
        assert good.result() == 4.0
        with pytest.raises(ValueError, match="math domain error"):
            bad.result()
        assert pool.submit(pow, 2, 10).result() == 1024  # a future waited on directly works too


@pytest.mark.parametrize(
    ("variable", "value"),
    [
        ("FLOWCOV_WORKER_STALL_SECONDS", "soon"),
        ("FLOWCOV_WORKER_STALL_SECONDS", "-1"),
        ("FLOWCOV_WORKER_TIMEOUT", "inf"),
    ],
)
def test_bad_watch_settings_are_refused_by_name(monkeypatch: pytest.MonkeyPatch, variable: str, value: str) -> None:
    monkeypatch.setenv(variable, value)
    with pytest.raises(ValueError, match=variable):
        with worker_pool(1):
            pass


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ((0,), "workers must be an integer ≥ 1"),
        ((2.5,), "workers"),
        ((1, -1.0), "stall_seconds"),
        ((1, None, 0), "timeout"),
    ],
)
def test_bad_pool_arguments_are_refused_by_name(arguments: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        with worker_pool(*arguments):
            pass


def test_a_script_without_a_main_guard_evaluates_in_workers(tmp_path: Path) -> None:
    """Workers start without running the main script again, so a script may call the evaluation at its top level."""
    script = tmp_path / "evaluate_here.py"
    script.write_text(
        textwrap.dedent(
            """
            from baselines.evaluate import collect_records

            records = collect_records(
                "still_water", {"grid_cells": 16, "max_cycles": 3}, ["drift", "random"], [0, 1], workers=2,
                progress=False,
            )
            print("RECORDS", len(records))
            """
        )
    )
    result = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "RECORDS 4" in result.stdout


def test_workers_start_from_a_fork_server() -> None:
    """Never forked from this (threaded) process: their parent is the fork server, or they are spawned afresh."""
    with worker_pool(1) as pool:
        pid = pool.submit(os.getpid).result()
        parent = psutil.Process(pid).ppid()
    if START_METHOD == "forkserver":
        assert parent != os.getpid()
        assert "forkserver" in " ".join(psutil.Process(parent).cmdline())
    else:
        assert START_METHOD == "spawn"
