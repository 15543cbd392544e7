"""``python -m flowcov_env.compile``: compile every numba kernel of the env once, cache it, show progress.

numba compiles a kernel the first time it runs and caches it on disk (see :mod:`flowcov_env._numba` for
where); without this command that happens inside the first ``reset()``/``step()`` of each kind of
scenario on a fresh install, 4–20 s each. Run it once after installing, as a set-up step (about a minute
on two cores): it runs one step of each kernel family, the warped partition and the Euclidean one (point
by point and by tiles), each in a single env, a batch and a batch with ``parallel=True``, and prints where
the cache is. Every later process loads the kernels from there in well under a second.

    python -m flowcov_env.compile                  # everything
    python -m flowcov_env.compile --serial         # not the parallel=True kernels
    python -m flowcov_env.compile warped euclidean # some families only
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from flowcov_env import _numba

__all__ = ["JOBS", "Job", "Run", "compile_kernels", "main"]


@dataclass(frozen=True)
class Run:
    """A one-step episode: a single env (``batch`` 1) or a batch of copies, on a small grid (types count)."""

    scenario: str
    overrides: dict[str, Any] = field(default_factory=dict)
    batch: int = 1
    parallel: bool = False

    def __call__(self) -> None:
        """Build the env, reset it and step it once."""
        from flowcov_env import BatchedFlowCoverageEnv, parallel_env

        waypoint = self.overrides.get("action_mode") == "waypoint"
        settings = {"max_cycles": 10 if waypoint else 2, **self.overrides}  # a waypoint step spans 10 cycles
        if self.batch > 1:
            batched = BatchedFlowCoverageEnv(self.batch, scenario=self.scenario, parallel=self.parallel, **settings)
            batched.reset(seed=0)
            batched.step(np.zeros((self.batch, batched.n_agents, 2)))
            return
        env = parallel_env(scenario=self.scenario, **settings)
        env.reset(seed=0)
        env.step({agent: np.zeros(2) for agent in env.agents})


@dataclass(frozen=True)
class Job:
    """A family of kernels and the runs that reach each of their signatures (numba compiles one per layout
    of the arrays: a single env and a batch, or a waypoint step, pass some arrays differently).
    """

    label: str
    runs: tuple[Run, ...]
    parallel: bool = False

    def run(self) -> None:
        """Every run of the job."""
        for run in self.runs:
            run()


_SMALL = {"grid_cells": 16}
_WAYPOINT = {"grid_cells": 16, "action_mode": "waypoint"}
_TILED = {"grid_cells": 24, "n_vessels": 1}  # 576 points for 1 vessel: the tiled Euclidean kernel
_TILED_WAYPOINT = {**_TILED, "action_mode": "waypoint"}

#: The families, by name (found by recording every signature over the scenarios × action modes × single,
#: batched and parallel envs: these runs reach all of them).
JOBS: dict[str, Job] = {
    "warped": Job(
        "warped partition",
        (Run("default", _SMALL), Run("default", _SMALL, batch=2), Run("default", _WAYPOINT, batch=2)),
    ),
    "euclidean": Job("Euclidean partition", (Run("still_water", _SMALL), Run("still_water", _WAYPOINT, batch=2))),
    "tiles": Job(
        "Euclidean partition by tiles", (Run("still_water", _TILED), Run("still_water", _TILED_WAYPOINT, batch=2))
    ),
    "warped-parallel": Job(
        "warped partition, parallel",
        (
            Run("default", _SMALL, batch=2, parallel=True),
            Run("default", _WAYPOINT, batch=2, parallel=True),
            Run("gauss_markov", _SMALL, batch=2, parallel=True),
        ),
        parallel=True,
    ),
    "euclidean-parallel": Job(
        "Euclidean partition, parallel",
        (Run("still_water", _SMALL, batch=2, parallel=True), Run("still_water", _WAYPOINT, batch=2, parallel=True)),
        parallel=True,
    ),
    "tiles-parallel": Job(
        "Euclidean partition by tiles, parallel",
        (
            Run("still_water", _TILED, batch=2, parallel=True),
            Run("still_water", _TILED_WAYPOINT, batch=2, parallel=True),
        ),
        parallel=True,
    ),
}


class _Progress:
    """A progress bar on a terminal (redrawn as each kernel starts compiling), a line per job elsewhere."""

    def __init__(self, total: int, stream: TextIO) -> None:
        self.total, self.stream, self.done = total, stream, 0
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.label, self.started, self.kernels = "", time.perf_counter(), []

    def bar(self, text: str) -> None:
        filled = round(20 * self.done / max(self.total, 1))
        line = f"[{'#' * filled}{'.' * (20 - filled)}] {self.done}/{self.total} {text}"
        self.stream.write(f"\r\033[K{line}" if self.tty else line + "\n")
        self.stream.flush()

    def start(self, label: str) -> None:
        self.label, self.kernels, self.started = label, [], time.perf_counter()
        if self.tty:
            self.bar(f"{label}: loading")

    def kernel(self, name: str, seconds: float | None) -> None:
        if seconds is None:
            if self.tty:
                self.bar(f"{self.label}: compiling {name} ({time.perf_counter() - self.started:.0f} s)")
        else:
            self.kernels.append(name)

    def end(self) -> None:
        self.done += 1
        counts = {name: self.kernels.count(name) for name in self.kernels}
        listed = ", ".join(name + (f" ×{count}" if count > 1 else "") for name, count in counts.items())
        compiled = f"compiled {listed}" if listed else "all cached"
        self.bar(f"{self.label}: {time.perf_counter() - self.started:.1f} s ({compiled})")
        if self.tty and self.done == self.total:
            self.stream.write("\n")


def compile_kernels(
    names: Sequence[str] | None = None, parallel: bool = True, stream: TextIO | None = None
) -> dict[str, float]:
    """Run the jobs ``names`` (default: all, without the ``*-parallel`` ones unless ``parallel``), which
    compiles their kernels or loads them from the cache; progress goes to ``stream`` (None: silent).

    Returns the seconds spent compiling each kernel compiled from scratch (empty when all were cached).
    """
    if not _numba.HAVE_NUMBA or _numba.compile_log is None:
        return {}
    chosen = [name for name in (names or JOBS) if parallel or not JOBS[name].parallel]
    log = _numba.compile_log
    before = dict(log.compiled)
    log.announced = True  # this command is the announcement
    progress = _Progress(len(chosen), stream) if stream is not None else None
    hook: Callable[[str, float | None], None] | None = progress.kernel if progress else None
    if hook:
        log.hooks.append(hook)
    try:
        for name in chosen:
            if progress:
                progress.start(JOBS[name].label)
            JOBS[name].run()
            if progress:
                progress.end()
    finally:
        if hook:
            log.hooks.remove(hook)
    return {k: v - before.get(k, 0.0) for k, v in log.compiled.items() if v != before.get(k, 0.0)}


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m flowcov_env.compile", description="Compile and cache flowcov_env's numba kernels."
    )
    parser.add_argument("jobs", nargs="*", metavar="JOB", help=f"some of {', '.join(JOBS)} (default: all)")
    parser.add_argument("--serial", action="store_true", help="skip the parallel=True kernels")
    parser.add_argument("--quiet", action="store_true", help="no progress, only the closing line")
    args = parser.parse_args(argv)
    unknown = [name for name in args.jobs if name not in JOBS]
    if unknown:
        parser.error(f"unknown job {unknown[0]!r}: choose from {', '.join(JOBS)}")
    if not _numba.HAVE_NUMBA:
        print("flowcov_env: numba is not available (or FLOWCOV_NUMBA=0): nothing to compile")
        return 0
    started = time.perf_counter()
    compiled = compile_kernels(args.jobs or None, parallel=not args.serial, stream=None if args.quiet else sys.stderr)
    seconds = time.perf_counter() - started
    what = f"compiled {len(compiled)} kernels" if compiled else "all kernels were already cached"
    where = _numba.cache_location() or "none (no writable folder: set NUMBA_CACHE_DIR)"
    print(f"flowcov_env: {what} in {seconds:.1f} s; cache: {where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
