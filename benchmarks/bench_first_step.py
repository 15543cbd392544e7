"""The first step after a fresh install: import, construction, first ``reset`` and ``step``, cold and warm.

Run ``python -m benchmarks.bench_first_step`` (``default`` and ``still_water``; a single env, a batch of 4
copies in the serial kernels and one with ``parallel=True``), or e.g.
``python -m benchmarks.bench_first_step --python /tmp/venv/bin/python --cache in-tree --modes single``.

Protocol: each case runs in a fresh interpreter, first with an empty numba cache (cold), then again in a
second interpreter with the cache the first one left (warm). ``--cache`` picks where that cache is:

``dir`` (default)
    a new empty ``NUMBA_CACHE_DIR`` per case (numba then never reads the cache files next to the sources).
``in-tree``
    numba's own choice, as on a fresh install without ``NUMBA_CACHE_DIR``: the package's sources are copied
    to a temporary folder first (with no ``*.nbi``/``*.nbc`` beside them, as after an editable install) and
    imported from there; with ``--python`` the installed (non-editable) package is used where it is, its
    cache files moved out of the way first and put back at the end (numba caches beside it when its folder
    is writable, else in ``~/.cache/numba``, which this does not empty).

``--precompile`` runs ``python -m flowcov_env.compile`` on the empty cache first (column ``setup``): then
"cold" is the first process after that set-up step.

Columns, in seconds: ``import`` (``import flowcov_env``), ``make`` (the constructor), ``reset``, ``step``
(the first one), ``step2`` (the second one: the steady state), ``compile`` (numba compiling, summed over the
kernels compiled from scratch, inside the four before), ``cpu`` (the child's CPU time, for a busy machine)
and ``first`` (``reset`` + ``step``: the wait before the first transition). ``--breakdown`` lists the
compiled kernels with their own compile time (without the kernels compiled inside theirs).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

#: The child: times each stage, and records numba's compile events (start and end, by dispatcher).
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import numba.core.event as ev

events = []


class _Recorder(ev.Listener):
    def on_start(self, event):
        events.append(("start", event.data["dispatcher"].py_func.__name__, time.perf_counter()))

    def on_end(self, event):
        events.append(("end", event.data["dispatcher"].py_func.__name__, time.perf_counter()))


ev.register("numba:compile", _Recorder())
import flowcov_env

scenario, mode = sys.argv[1], sys.argv[2]
t1 = time.perf_counter()
if mode == "single":
    env = flowcov_env.parallel_env(scenario=scenario)
else:
    env = flowcov_env.BatchedFlowCoverageEnv(4, scenario=scenario, parallel=mode == "batched-parallel")
t2 = time.perf_counter()
env.reset(seed=0)
t3 = time.perf_counter()
if mode == "single":
    action = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
else:
    action = np.zeros((env.num_envs, env.n_agents, 2), np.float32)
env.step(action)
t4 = time.perf_counter()
env.step(action)
t5 = time.perf_counter()

own, count, stack = {}, {}, []
total = 0.0
for kind, name, when in events:
    if kind == "start":
        stack.append([name, when, 0.0])
        continue
    name, start, inner = stack.pop()
    span = when - start
    own[name] = own.get(name, 0.0) + span - inner
    count[name] = count.get(name, 0) + 1
    if stack:
        stack[-1][2] += span
    else:
        total += span
print(json.dumps({
    "import": t1 - t0, "make": t2 - t1, "reset": t3 - t2, "step": t4 - t3, "step2": t5 - t4,
    "compile": total, "own": own, "count": count, "cpu": time.process_time(), "file": flowcov_env.__file__,
}))
"""

STAGES = ("import", "make", "reset", "step", "step2", "compile", "cpu")


def cache_files(root: Path) -> list[Path]:
    """The numba cache files (index and object code) under ``root``."""
    return sorted(p for pattern in ("*.nbi", "*.nbc") for p in root.rglob(pattern))


def run_child(python: str, scenario: str, mode: str, env: dict[str, str], cwd: Path) -> dict:
    """One fresh interpreter through :data:`CHILD`; its JSON line."""
    done = subprocess.run(
        [python, "-c", CHILD, scenario, mode], env=env, cwd=cwd, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"{scenario}/{mode} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def installed_package(python: str) -> Path:
    """The folder of ``flowcov_env`` as ``python`` imports it (outside the repository)."""
    code = "import importlib.util as u; print(u.find_spec('flowcov_env').submodule_search_locations[0])"
    out = subprocess.run([python, "-c", code], cwd=tempfile.gettempdir(), capture_output=True, text=True, check=True)
    return Path(out.stdout.strip())


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (and, with ``--breakdown``, the compiled kernels of each cold run)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--source",
        type=Path,
        default=REPO,
        help="the folder holding the flowcov_env sources to run (default: this repository)",
    )
    parser.add_argument(
        "--python",
        default=None,
        help="an interpreter with flowcov_env installed (default: this one, on the repository's sources)",
    )
    parser.add_argument("--scenarios", nargs="+", default=["default", "still_water"])
    parser.add_argument(
        "--modes",
        nargs="+",
        default=["single", "batched", "batched-parallel"],
        choices=["single", "batched", "batched-parallel"],
    )
    parser.add_argument("--cache", choices=["dir", "in-tree"], default="dir")
    parser.add_argument("--warm-runs", type=int, default=1, help="warm interpreters per case (the best is shown)")
    parser.add_argument("--breakdown", action="store_true", help="list each cold run's compiled kernels")
    parser.add_argument(
        "--precompile",
        action="store_true",
        help="run `python -m flowcov_env.compile` on the empty cache first (the set-up step; column setup)",
    )
    args = parser.parse_args(argv)

    python = args.python or sys.executable
    base_env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE_DIR")}
    base_env.pop("FLOWCOV_NUMBA", None)
    scratch = Path(tempfile.mkdtemp(prefix="flowcov-first-step-"))
    moved: list[tuple[Path, Path]] = []
    moved_once = False
    try:
        if args.python is None:
            cwd = scratch
            if args.cache == "in-tree":
                source = scratch / "src"
                shutil.copytree(
                    args.source / "flowcov_env", source / "flowcov_env", ignore=shutil.ignore_patterns("__pycache__")
                )
                base_env["PYTHONPATH"] = str(source)
            else:
                base_env["PYTHONPATH"] = str(args.source)
        else:
            cwd = scratch
            package = installed_package(python)
            print(f"package: {package}")
        rows = []
        for scenario in args.scenarios:
            for mode in args.modes:
                env = dict(base_env)
                if args.cache == "dir":
                    env["NUMBA_CACHE_DIR"] = str(scratch / f"cache-{scenario}-{mode}")
                elif args.python is not None:
                    for path in cache_files(package):  # the first time: the install's own, kept to restore
                        if moved_once:
                            path.unlink()
                            continue
                        target = scratch / "stash" / path.relative_to(package)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        shutil.move(path, target)
                        moved.append((target, path))
                    moved_once = True
                else:
                    shutil.rmtree(scratch / "src" / "flowcov_env", ignore_errors=True)
                    shutil.copytree(
                        args.source / "flowcov_env",
                        scratch / "src" / "flowcov_env",
                        ignore=shutil.ignore_patterns("__pycache__"),
                    )
                setup = None
                if args.precompile:
                    started = time.perf_counter()
                    subprocess.run(
                        [python, "-m", "flowcov_env.compile", "--quiet"],
                        env=env,
                        cwd=cwd,
                        check=True,
                        capture_output=True,
                    )
                    setup = time.perf_counter() - started
                cold = run_child(python, scenario, mode, env, cwd)
                cold["setup"] = setup
                warm = min(
                    (run_child(python, scenario, mode, env, cwd) for _ in range(max(1, args.warm_runs))),
                    key=lambda r: r["reset"] + r["step"],
                )
                rows.append((scenario, mode, cold, warm))
                if args.breakdown:
                    kernels = sorted(cold["own"].items(), key=lambda kv: -kv[1])
                    listed = ", ".join(
                        f"{k} {v:.1f}" + (f" ({cold['count'][k]}×)" if cold["count"][k] > 1 else "") for k, v in kernels
                    )
                    print(f"{scenario}/{mode} cold, compiled (s): {listed}")
        print(f"\ninterpreter: {python}  cache: {args.cache}  package: {rows[0][2]['file'] if rows else '?'}")
        stages = ("setup", *STAGES) if args.precompile else STAGES
        header = "| scenario | mode | cache | " + " | ".join(stages) + " | first |"
        print(header)
        print("|" + "---|" * (header.count("|") - 1))
        for scenario, mode, cold, warm in rows:
            for label, r in (("cold", cold), ("warm", warm)):
                cells = " | ".join("" if r.get(s) is None else f"{r[s]:.2f}" for s in stages)
                print(f"| {scenario} | {mode} | {label} | {cells} | {r['reset'] + r['step']:.2f} |")
    finally:
        if moved_once:
            for path in cache_files(package):
                path.unlink()
        for target, path in moved:
            shutil.move(target, path)
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
