"""The compile cache: ``python -m flowcov_env.compile`` fills it, the notice shows exactly when it is empty.

Each test runs fresh interpreters with an empty ``NUMBA_CACHE_DIR`` of its own and the cheapest kernels
(the Euclidean family, or one density kernel), so the suite's own cache is never touched.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from flowcov_env._numba import HAVE_NUMBA

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not available (or FLOWCOV_NUMBA=0)")

REPO = Path(__file__).resolve().parent.parent
NOTICE = "flowcov_env: compiling the numba kernels"

#: One call of the density kernel, the cheapest to compile (about a second).
DENSITY_CALL = (
    "import numpy as np\n"
    "from flowcov_env.density import mixture_density_kernel\n"
    "out = np.empty((1, 2))\n"
    "mixture_density_kernel(np.zeros((1, 2, 2)), np.zeros((1, 3, 2)), np.ones(3), np.ones((1, 3)), out)\n"
    "print(out.sum())\n"
)


def run_python(args: list[str], cache: Path) -> subprocess.CompletedProcess[str]:
    """``python args`` from the repository's sources with ``cache`` as the numba cache (checked to succeed)."""
    env = {k: v for k, v in os.environ.items() if k not in ("FLOWCOV_NUMBA", "NUMBA_CACHE_DIR")}
    env["NUMBA_CACHE_DIR"] = str(cache)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    done = subprocess.run([sys.executable, *args], env=env, cwd=cache.parent, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def cache_files(cache: Path) -> list[Path]:
    return [*cache.rglob("*.nbi"), *cache.rglob("*.nbc")]


def test_the_compile_command_fills_the_configured_cache(tmp_path: Path) -> None:
    cache = tmp_path / "numba"
    first = run_python(["-m", "flowcov_env.compile", "euclidean"], cache)
    assert "compiled" in first.stdout and str(cache) in first.stdout
    assert "1/1 Euclidean partition" in first.stderr  # the progress (a line per job off a terminal)
    assert NOTICE not in first.stderr  # the command is its own announcement
    names = {path.name.split("-")[0] for path in cache_files(cache)}
    assert {"kernels.euclidean_serial", "density.mixture_density_kernel", "vessel.integrate_uniform_kernel"} <= names
    assert any(path.suffix == ".nbc" for path in cache_files(cache))
    again = run_python(["-m", "flowcov_env.compile", "euclidean", "--quiet"], cache)
    assert "already cached" in again.stdout and again.stderr == ""


def test_the_notice_shows_exactly_when_the_cache_is_empty(tmp_path: Path) -> None:
    cache = tmp_path / "numba"
    cold = run_python(["-c", DENSITY_CALL], cache)
    assert cold.stderr.count(NOTICE) == 1 and str(cache) in cold.stderr
    assert cache_files(cache)
    warm = run_python(["-c", DENSITY_CALL], cache)
    assert NOTICE not in warm.stderr and warm.stdout == cold.stdout


def test_the_command_refuses_an_unknown_job(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "flowcov_env.compile", "warpd"],
        cwd=REPO,
        capture_output=True,
        text=True,
        env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)},
    )
    assert done.returncode == 2 and "unknown job 'warpd'" in done.stderr


def test_the_warped_kernel_compiles_once_per_scenario(tmp_path: Path) -> None:
    """A loop-carried literal (``bins_of = -1``) once typed ``_partition_one`` as ``Literal[int](-1)`` and then
    ``int64``: two compiles of the largest kernel. One episode step of the default scenario needs one.
    """
    script = (
        "import numpy as np\n"
        "from flowcov_env import parallel_env\n"
        "from flowcov_env.partition import kernels\n"
        "env = parallel_env(scenario='default', grid_cells=16)\n"
        "env.reset(seed=0)\n"
        "env.step({a: np.zeros(2) for a in env.agents})\n"
        "print(len(kernels._partition_one.signatures))\n"
    )
    cold = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}  # an empty cache: every kernel compiles here
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, env=cold)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "1"
