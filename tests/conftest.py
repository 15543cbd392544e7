"""Session set-up: compile (or load from the disk cache) the env's kernels once, before any test times out on it."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels(request: pytest.FixtureRequest) -> None:
    """Every kernel family of ``python -m flowcov_env.compile`` (a two-step episode of each: the warped and
    the Euclidean partitions, single, batched and ``parallel=True``) touches every kernel the suite uses.
    """
    import time

    from flowcov_env.compile import compile_kernels

    started = time.perf_counter()
    compiled = compile_kernels()
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    if compiled and reporter is not None:
        reporter.write_line(
            f"flowcov_env: compiled {len(compiled)} kernels in {time.perf_counter() - started:.0f} s (cached now)"
        )
