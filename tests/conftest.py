"""Session set-up: compile (or load from the disk cache) the env's kernels once, before any test times out on it."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """One short episode of each metric in the single and the batched env touches every kernel the suite uses."""
    from flowcov_env import BatchedFlowCoverageEnv, parallel_env

    for scenario in ("default", "still_water"):
        env = parallel_env(scenario=scenario, grid_cells=16, max_cycles=2)
        env.reset(seed=0)
        env.step({a: np.zeros(2) for a in env.agents})
        batched = BatchedFlowCoverageEnv(2, scenario=scenario, grid_cells=16, max_cycles=2, parallel=True)
        batched.reset(seed=0)
        batched.step(np.zeros((2, 8, 2)))
