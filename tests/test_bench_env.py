"""The benchmark's own measurements run and report consistent figures (no timings are asserted)."""

from __future__ import annotations

import math

import pytest

from benchmarks.bench_env import bench_batched, bench_breakdown, bench_iteration_floor
from flowcov_env._numba import HAVE_NUMBA


@pytest.mark.parametrize("parallel", [False, True])
def test_step_breakdown_runs_every_stage(parallel):
    timings = bench_breakdown(num_envs=4, grid_cells=16, parallel=parallel, seconds=0.05)
    assert set(timings) == {"integrate", "partition", "observe", "step", "rest"}
    assert all(math.isfinite(value) for value in timings.values())
    assert min(timings["integrate"], timings["partition"], timings["observe"], timings["step"]) > 0.0


@pytest.mark.skipif(not HAVE_NUMBA, reason="the floor is a compiled loop")
def test_iteration_floor_runs():
    floor = bench_iteration_floor(num_envs=2, grid_cells=8, seconds=0.01)
    assert floor["ms_per_call"] > 0.0 and math.isfinite(floor["ns_per_point"])


def test_batched_benchmark_passes_scenario_overrides_to_the_env(monkeypatch):
    import flowcov_env.batched as batched

    built = []

    class Recording(batched.BatchedFlowCoverageEnv):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self.config)

    monkeypatch.setattr(batched, "BatchedFlowCoverageEnv", Recording)
    result = bench_batched(
        num_envs=2, grid_cells=8, seconds=0.05, warmup_s=0.0, overrides={"metric": {"travel_time": "frozen"}}
    )
    assert result.batch == 2 and result.env_steps_per_s > 0.0
    assert built[0].metric.travel_time == "frozen" and built[0].metric.kind == "warped"
    with pytest.raises(ValueError, match="fixed_point_iteration"):
        bench_batched(num_envs=2, grid_cells=8, seconds=0.05, overrides={"metric": {"fixed_point_iteration": 0}})


def test_single_env_benchmark_passes_scenario_overrides_and_its_name():
    from benchmarks.bench_env import bench_single

    result = bench_single(
        seconds=0.05, scenario="vortex", grid_cells=16, overrides={"action_mode": "waypoint"}, name="vortex, waypoint"
    )
    assert result.name == "vortex, waypoint" and result.n_agents == 8 and result.env_steps_per_s > 0.0
