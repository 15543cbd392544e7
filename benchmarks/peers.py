"""Throughput / reset-time / memory benchmarks of peer multi-agent environments.

Two peers are measured here, the same way ``flowcov_env`` is measured:

* PettingZoo MPE2 ``simple_spread_v4`` (PyPI ``mpe2``), parallel API, continuous actions,
  timed through the generic :func:`measure_parallel_env` (which also times our own env).
* VMAS ``simple_spread`` (PyPI ``vmas``), a batch of ``num_envs`` torch-vectorised
  environments on the CPU, timed by :func:`bench_vmas_simple_spread`.

Definitions used throughout (keep them identical for every env that gets compared):

``env_steps_per_s``
    Environment transitions per wall-clock second: ``step()`` calls x ``batch`` / elapsed.
    For a plain ParallelEnv ``batch == 1``; for VMAS ``batch == num_envs``.
``agent_steps_per_s``
    Agent transitions per second: the number of agents that acted, summed over all steps,
    divided by elapsed time (``env_steps_per_s * n_agents`` while no agent leaves early).
``reset_ms``
    Mean wall time of one ``reset()`` call in milliseconds (the first, cold reset excluded).
    For VMAS one call resets the whole batch; the amortised per-env figure is in ``note``.
``peak_rss_mb``
    Peak resident-set-size increase in MiB. Only meaningful when the benchmark runs through
    :func:`run_in_subprocess`: there it is the worker's RSS high-water mark minus its RSS as a
    bare interpreter, i.e. it includes the import cost of the env and its dependencies
    (numpy, pygame, torch, ...). In-process calls report the high-water-mark increase since the
    call started (Linux resets the mark via ``/proc/self/clear_refs``); that figure excludes
    anything already imported or allocated by the caller.

Timing protocol: build the env, seeded ``reset(seed=seed)``, warm up for ``warmup_s`` seconds
(steps and resets, not counted), then step for ``seconds`` of wall time (or exactly ``steps``
steps if given). Resets triggered by finished episodes happen inside the timed window and are
*included* in the throughput figures.

Run ``python -m benchmarks.peers`` to print a Markdown table of both peers; each peer runs in
its own spawned subprocess so that neither pollutes the other's memory figure.

Only the standard library is imported at module level, on purpose: spawned workers start
from a bare interpreter, which is the memory baseline.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.metadata
import math
import multiprocessing
import os
import resource
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover - typing only
    from pettingzoo import ParallelEnv

__all__ = [
    "BenchResult",
    "bench_mpe2_simple_spread",
    "bench_vmas_simple_spread",
    "bench_coverage_control",
    "format_markdown_table",
    "measure_parallel_env",
    "run_in_subprocess",
    "skipped_reason",
]


@dataclass
class BenchResult:
    """One benchmark measurement. See the module docstring for the definitions."""

    name: str
    env_steps_per_s: float
    agent_steps_per_s: float
    n_agents: int
    batch: int
    reset_ms: float
    peak_rss_mb: float
    note: str = ""


# --------------------------------------------------------------------------------------------
# Memory and CPU probes (psutil)
# --------------------------------------------------------------------------------------------

_MIB = 1024.0 * 1024.0


def _current_rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / _MIB


def _peak_rss_mb() -> float:
    """RSS high-water mark of this process in MiB.

    psutil has no high-water mark on Linux, so this reads the kernel's ``VmHWM`` (it belongs to the present
    address space, unlike ``ru_maxrss``, which a spawned child inherits from its parent), and falls back to
    ``ru_maxrss`` elsewhere.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / _MIB if sys.platform == "darwin" else peak / 1024.0  # macOS bytes, Linux KiB


def _reset_peak_rss() -> bool:
    """Reset the RSS high-water mark to the current RSS (Linux ≥ 4.0). True on success."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class RssProbe:
    """Peak RSS increase from construction until :meth:`increase_mb` is called."""

    def __init__(self) -> None:
        self.hwm_reset = _reset_peak_rss()
        self.base_mb = _current_rss_mb()

    def increase_mb(self) -> float:
        return max(0.0, _peak_rss_mb() - self.base_mb)


class CpuProbe:
    """CPU used by *other* processes during a timed window, in cores (psutil).

    System-wide busy time minus this process's own CPU time, divided by wall time. Anything much above
    ~0.05 means the figures were taken on a shared, busy machine.
    """

    def __init__(self) -> None:
        import psutil

        self._process = psutil.Process()
        self._t0 = time.perf_counter()
        self._sys0 = self._system_busy_s()
        self._own0 = self._own_cpu_s()

    @staticmethod
    def _system_busy_s() -> float:
        import psutil

        times = psutil.cpu_times()
        return sum(times) - times.idle - getattr(times, "iowait", 0.0)

    def _own_cpu_s(self) -> float:
        times = self._process.cpu_times()
        return times.user + times.system

    def foreign_cores(self) -> float | None:
        wall = time.perf_counter() - self._t0
        busy = self._system_busy_s() - self._sys0
        own = self._own_cpu_s() - self._own0
        return max(0.0, (busy - own) / wall) if wall > 0 else None

    def note(self) -> str:
        cores = self.foreign_cores()
        return "foreign CPU n/a" if cores is None else f"foreign CPU {cores:.2f} cores"


# --------------------------------------------------------------------------------------------
# Random actions
# --------------------------------------------------------------------------------------------


def _action_pool(space: Any, rng: Any, size: int) -> Any:
    """``size`` random actions for a ``Box`` space, uniform in its bounds, made with one numpy call.

    Every environment benchmarked here has continuous (Box) actions; any other space is refused.
    """
    import numpy as np
    from gymnasium import spaces

    if not isinstance(space, spaces.Box) or not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
        raise TypeError(f"the benchmark draws actions for bounded Box spaces only, got {space}")
    return rng.uniform(space.low, space.high, size=(size, *space.shape)).astype(space.dtype)


# --------------------------------------------------------------------------------------------
# Generic ParallelEnv benchmark
# --------------------------------------------------------------------------------------------


def measure_parallel_env(
    make_env: Callable[[], ParallelEnv],
    seconds: float = 3.0,
    seed: int = 0,
    name: str = "parallel_env",
    *,
    steps: int | None = None,
    warmup_s: float = 0.5,
    action_pool: int = 1024,
    min_reset_samples: int = 3,
    note: str = "",
) -> BenchResult:
    """Time any PettingZoo ``ParallelEnv`` under uniformly random actions.

    Random actions: for every agent in ``possible_agents`` a pool of ``action_pool`` actions is
    **pre-generated before timing** from ``numpy.random.default_rng(seed)`` (one vectorised
    numpy call per agent, see :func:`_action_pool`) and cycled through during the run, so the
    timed loop contains no RNG work at all - only a dict build, ``env.step`` and the done check.
    Each step, actions are given to the agents currently in ``env.agents``.

    Resets: the env is reset (unseeded, continuing its RNG) as soon as ``env.agents`` is empty
    or every agent that acted reported ``terminated or truncated``. These resets are inside the
    timed window and count against throughput; each one is also timed for ``reset_ms``. If the
    window saw fewer than ``min_reset_samples`` resets, extra standalone resets are timed after
    the window (not counted in throughput) to reach that number.

    Args:
        make_env: zero-argument factory returning a fresh ParallelEnv.
        seconds: wall-clock budget of the timed window (ignored when ``steps`` is given).
        seed: seeds the first ``reset`` and the action generator.
        name: label of the result.
        steps: time exactly this many ``step`` calls instead of a wall-clock budget.
        warmup_s: wall-clock warm-up before timing (steps and resets, not counted).
        action_pool: number of pre-generated actions per agent (cycled).
        min_reset_samples: minimum number of resets that ``reset_ms`` averages over.
        note: free text prepended to the result's note.

    Returns:
        A :class:`BenchResult` with ``batch == 1`` and ``n_agents == len(possible_agents)``.
    """
    import numpy as np

    if steps is None and not seconds > 0:
        raise ValueError("seconds must be > 0 when steps is not given")
    if steps is not None and steps < 1:
        raise ValueError("steps must be >= 1")
    if action_pool < 1:
        raise ValueError("action_pool must be >= 1")

    probe = RssProbe()
    env = make_env()
    try:
        env.reset(seed=seed)
        possible = list(env.possible_agents)
        rng = np.random.default_rng(seed)
        pools = {a: _action_pool(env.action_space(a), rng, action_pool) for a in possible}

        clock = time.perf_counter
        reset_times: list[float] = []
        cursor = 0

        def run(until: float | None, n_max: int | None, record: bool) -> tuple[int, int]:
            """Step until time ``until`` or ``n_max`` steps; returns (env steps, agent steps)."""
            nonlocal cursor
            n = agent_steps = 0
            while True:
                if n_max is not None:
                    if n >= n_max:
                        break
                elif clock() >= until:  # type: ignore[operator]
                    break
                k = cursor
                cursor = k + 1 if k + 1 < action_pool else 0
                # a snapshot: some envs (e.g. PettingZoo's AEC->parallel wrapper) mutate
                # env.agents in place during step()
                actions = {a: pools[a][k] for a in env.agents}
                _, _, terms, truncs, _ = env.step(actions)
                n += 1
                agent_steps += len(actions)
                if not env.agents or all(terms.get(a, False) or truncs.get(a, False) for a in actions):
                    t0 = clock()
                    env.reset()
                    if record:
                        reset_times.append(clock() - t0)
            return n, agent_steps

        if warmup_s > 0:
            run(clock() + warmup_s, None, record=False)

        cpu = CpuProbe()
        t_start = clock()
        n_steps, n_agent_steps = run(None if steps is not None else t_start + seconds, steps, record=True)
        elapsed = clock() - t_start
        load = cpu.note()
        resets_in_window = len(reset_times)

        while len(reset_times) < min_reset_samples:
            t0 = clock()
            env.reset()
            reset_times.append(clock() - t0)
    finally:
        env.close()
    peak = probe.increase_mb()

    parts = [note] if note else []
    parts.append(
        f"{n_steps} steps in {elapsed:.2f} s, {resets_in_window} resets in window; "
        f"actions pre-generated (pool {action_pool}); {load}"
        f"{'' if probe.hwm_reset else '; rss high-water mark not resettable'}"
    )
    return BenchResult(
        name=name,
        env_steps_per_s=n_steps / elapsed,
        agent_steps_per_s=n_agent_steps / elapsed,
        n_agents=len(possible),
        batch=1,
        reset_ms=1000.0 * sum(reset_times) / len(reset_times) if reset_times else math.nan,
        peak_rss_mb=peak,
        note="; ".join(parts),
    )


# --------------------------------------------------------------------------------------------
# Peers
# --------------------------------------------------------------------------------------------

# peer key -> (module to import, PyPI distribution)
_PEERS: dict[str, tuple[str, str]] = {
    "mpe2": ("mpe2.simple_spread_v4", "mpe2"),
    "vmas": ("vmas", "vmas"),
}
_PEER_ALIASES = {
    "bench_mpe2_simple_spread": "mpe2",
    "mpe2_simple_spread": "mpe2",
    "bench_vmas_simple_spread": "vmas",
    "vmas_simple_spread": "vmas",
}


def _import_peer(peer: str) -> tuple[Any, str | None]:
    """Import a peer's module: ``(module, None)`` or ``(None, reason)``."""
    module_name, dist = _PEERS[peer]
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # mpe2 imports pygame
    try:
        return importlib.import_module(module_name), None
    except Exception as exc:  # noqa: BLE001 - ImportError, or a broken install (missing shared lib, ...)
        return None, (
            f"{dist} unavailable: cannot import {module_name} "
            f"({type(exc).__name__}: {exc}); install it with `pip install {dist}`"
        )


def skipped_reason(name: str) -> str | None:
    """Why the peer ``name`` would be skipped, or None if it can run.

    ``name`` is ``"mpe2"`` or ``"vmas"`` (the bench function names are accepted too). Performs
    the same import the bench function does, so a None here means the bench function will not
    return None.
    """
    if name in ("coverage_control", "bench_coverage_control"):
        return _import_coverage_control_core()[1]
    peer = _PEER_ALIASES.get(name, name)
    if peer not in _PEERS:
        raise KeyError(f"unknown peer {name!r}; expected one of {sorted(_PEERS)}")
    return _import_peer(peer)[1]


def _dist_version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def bench_mpe2_simple_spread(
    n_agents: int = 8,
    seconds: float = 3.0,
    seed: int = 0,
    *,
    max_cycles: int = 25,
    steps: int | None = None,
    warmup_s: float = 0.5,
) -> BenchResult | None:
    """MPE2 ``simple_spread_v4`` (N agents, N landmarks), parallel API, continuous actions.

    Timed with :func:`measure_parallel_env` (pre-generated uniform actions in the Box(0, 1, (5,))
    action spaces; all agents truncate together after ``max_cycles`` steps, then reset).
    Returns None if ``mpe2`` cannot be imported; :func:`skipped_reason` ("mpe2") says why.
    """
    mod, _reason = _import_peer("mpe2")
    if mod is None:
        return None

    def make_env() -> ParallelEnv:
        return mod.parallel_env(N=n_agents, continuous_actions=True, max_cycles=max_cycles)

    return measure_parallel_env(
        make_env,
        seconds=seconds,
        seed=seed,
        name=f"MPE2 simple_spread_v4 (N={n_agents})",
        steps=steps,
        warmup_s=warmup_s,
        note=f"mpe2 {_dist_version('mpe2')}, max_cycles={max_cycles}",
    )


def bench_vmas_simple_spread(
    n_agents: int = 8,
    num_envs: int = 1024,
    seconds: float = 3.0,
    seed: int = 0,
    *,
    max_steps: int = 25,
    steps: int | None = None,
    warmup_s: float = 0.5,
    device: str = "cpu",
    torch_threads: int | None = None,
) -> BenchResult | None:
    """VMAS ``simple_spread`` with ``num_envs`` vectorised envs on ``device``, continuous actions.

    Actions: uniform in [-1, 1) (the agents' ``u_range``), **generated inside the timed loop**
    with one ``torch.rand`` call per batch step from a ``torch.Generator`` seeded with ``seed``
    (about 16k numbers per step for 8 agents x 1024 envs - negligible next to the step).

    Resets: VMAS has no auto-reset, so ``make_env(max_steps=...)`` is used to make ``step``
    report ``done`` at the horizon, and done envs are reset the way TorchRL's ``VmasEnv`` does
    it: one vectorised ``env.reset()`` when every env is done (always the case in
    simple_spread, whose envs share the horizon and never terminate early), ``env.reset_at(i)``
    per done env otherwise. ``reset_ms`` is the mean time of one full-batch ``reset()``.

    ``env_steps_per_s`` = batch steps x ``num_envs`` / s; ``agent_steps_per_s`` = that x
    ``n_agents``. ``torch_threads`` sets ``torch.set_num_threads`` for the call (restored
    afterwards); None keeps torch's default (one per core). The count used is in the note.
    Returns None if ``vmas`` (or torch) cannot be imported; :func:`skipped_reason` ("vmas")
    says why.
    """
    vmas, _reason = _import_peer("vmas")
    if vmas is None:
        return None
    import torch

    if steps is None and not seconds > 0:
        raise ValueError("seconds must be > 0 when steps is not given")
    if steps is not None and steps < 1:
        raise ValueError("steps must be >= 1")

    old_threads = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    try:
        return _bench_vmas(vmas, torch, n_agents, num_envs, seconds, seed, max_steps, steps, warmup_s, device)
    finally:
        torch.set_num_threads(old_threads)


def _bench_vmas(
    vmas: Any,
    torch: Any,
    n_agents: int,
    num_envs: int,
    seconds: float,
    seed: int,
    max_steps: int,
    steps: int | None,
    warmup_s: float,
    device: str,
) -> BenchResult:
    probe = RssProbe()
    env = vmas.make_env(
        "simple_spread",
        num_envs=num_envs,
        device=device,
        continuous_actions=True,
        max_steps=max_steps,
        seed=seed,
        n_agents=n_agents,
    )
    env.reset()
    sizes = {env.get_agent_action_size(agent) for agent in env.agents}
    if len(sizes) != 1:
        raise RuntimeError(f"expected one action size for all agents, got {sizes}")
    act_dim = sizes.pop()
    n = env.n_agents
    gen = torch.Generator(device=device).manual_seed(seed)

    clock = time.perf_counter
    reset_times: list[float] = []
    partial_resets = 0

    def run(until: float | None, n_max: int | None, record: bool) -> int:
        nonlocal partial_resets
        k = 0
        while True:
            if n_max is not None:
                if k >= n_max:
                    break
            elif clock() >= until:  # type: ignore[operator]
                break
            actions = torch.rand((n, num_envs, act_dim), generator=gen, device=device)
            actions.mul_(2.0).sub_(1.0)
            _, _, dones, _ = env.step(list(actions.unbind(0)))
            k += 1
            if dones.any():
                if dones.all():
                    t0 = clock()
                    env.reset()
                    if record:
                        reset_times.append(clock() - t0)
                else:
                    partial_resets += 1
                    for i in dones.nonzero().flatten().tolist():
                        env.reset_at(i)
        return k

    if warmup_s > 0:
        run(clock() + warmup_s, None, record=False)
    cpu = CpuProbe()
    t_start = clock()
    batch_steps = run(None if steps is not None else t_start + seconds, steps, record=True)
    elapsed = clock() - t_start
    load = cpu.note()
    resets_in_window = len(reset_times)
    while len(reset_times) < 3:
        t0 = clock()
        env.reset()
        reset_times.append(clock() - t0)
    peak = probe.increase_mb()

    reset_ms = 1000.0 * sum(reset_times) / len(reset_times)
    env_steps_per_s = batch_steps * num_envs / elapsed
    note = (
        f"vmas {_dist_version('vmas')}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, max_steps={max_steps}; "
        f"{batch_steps} batch steps in {elapsed:.2f} s, {resets_in_window} full resets in window"
        f"{f', {partial_resets} partial' if partial_resets else ''}; "
        f"reset {reset_ms * 1000.0 / num_envs:.2f} us/env amortised; "
        f"actions torch.rand per step; {load}"
    )
    return BenchResult(
        name=f"VMAS simple_spread (N={n_agents}, {num_envs} envs, {device})",
        env_steps_per_s=env_steps_per_s,
        agent_steps_per_s=env_steps_per_s * n,
        n_agents=n,
        batch=num_envs,
        reset_ms=reset_ms,
        peak_rss_mb=peak,
        note=note,
    )


def _import_coverage_control_core() -> tuple[Any, str | None]:
    """CoverageControl's compiled core, ``coverage_control._core``: ``(module, None)`` or ``(None, reason)``.

    The package's ``__init__`` imports its neural-network utilities (torch_geometric, torchvision), which need
    a CUDA build of torchvision matched to torch; the simulator itself is the C++ extension, so it is loaded
    without running the ``__init__``.
    """
    import importlib.util
    import types

    if "coverage_control" not in sys.modules:
        spec = importlib.util.find_spec("coverage_control")
        if spec is None or spec.origin is None:
            return None, "coverage-control unavailable; install it with `pip install coverage-control`"
        package = types.ModuleType("coverage_control")
        package.__path__ = [os.path.dirname(spec.origin)]  # type: ignore[attr-defined]
        sys.modules["coverage_control"] = package
    try:
        return importlib.import_module("coverage_control._core"), None
    except Exception as exc:  # noqa: BLE001 - a broken install (missing shared lib, ...)
        return None, f"coverage-control unavailable: cannot import its core ({type(exc).__name__}: {exc})"


def bench_coverage_control(
    n_agents: int = 8,
    world_size: int = 256,
    gaussians: int = 9,
    seconds: float = 3.0,
    seed: int = 0,
    *,
    warmup_s: float = 0.5,
    update_maps: bool = False,
    objective: bool = True,
) -> BenchResult | None:
    """CoverageControl (Agarwal et al.): one ``CoverageSystem`` of ``n_agents`` robots on a ``world_size``²
    map at resolution 1 with ``gaussians`` Gaussian features; a step is ``StepActions`` (random velocities
    within a fifth of the robots' speed limit, each set followed by its opposite so that no robot ends at the
    map's edge, where it would stop moving and the partition would not change) plus ``GetObjectiveValue`` (the
    Voronoi partition and the locational
    cost of the robots' positions), the work one flowcov_env step does; ``objective=False`` computes the
    Voronoi cells only (``ComputeVoronoiCells``, about a third of the objective's time: the strictest peer).
    ``update_maps=False`` switches off the robots' local map and sensor-view updates. Returns None (see
    ``skipped_reason("coverage_control")``) when it cannot be imported.
    """
    core, _reason = _import_coverage_control_core()
    if core is None:
        return None
    import numpy as np

    probe = RssProbe()
    params = core.Parameters()
    params.pWorldMapSize = world_size
    params.pNumRobots = n_agents
    params.pNumGaussianFeatures = gaussians
    params.pUpdateRobotMap = update_maps
    params.pUpdateSensorView = update_maps
    params.pRobotMapSize = min(params.pRobotMapSize, world_size)
    params.pEpisodeSteps = 10**9
    t0 = time.perf_counter()
    env = core.CoverageSystem(params, gaussians, n_agents)  # its features come from its own generator: no seed
    if env.GetNumRobots() != n_agents:
        raise RuntimeError(f"CoverageControl built {env.GetNumRobots()} robots, asked for {n_agents}")
    reset_ms = 1000.0 * (time.perf_counter() - t0)
    rng = np.random.default_rng(seed)
    speed = 0.2 * params.pMaxRobotSpeed
    pool = []
    for _ in range(8):  # each velocity set, then its opposite: the robots wander about their start, never stuck
        velocities = rng.uniform(-speed / 2**0.5, speed / 2**0.5, (n_agents, 2))
        for signed in (velocities, -velocities):
            actions = core.PointVector()
            for vx, vy in signed:
                actions.append(core.Point2(float(vx), float(vy)))
            pool.append(actions)
    clock = time.perf_counter
    partition = env.GetObjectiveValue if objective else env.ComputeVoronoiCells

    def run(until: float) -> int:
        k = 0
        while clock() < until:
            env.StepActions(pool[k % len(pool)])
            partition()
            k += 1
        return k

    run(clock() + warmup_s)
    cpu = CpuProbe()
    start = clock()
    steps = run(start + seconds)
    elapsed = clock() - start
    rate = steps / elapsed
    return BenchResult(
        name=f"CoverageControl (N={n_agents}, {world_size}², StepActions + {'objective' if objective else 'Voronoi'})",
        env_steps_per_s=rate,
        agent_steps_per_s=rate * n_agents,
        n_agents=n_agents,
        batch=1,
        reset_ms=reset_ms,
        peak_rss_mb=probe.increase_mb(),
        note=(
            f"coverage-control {_dist_version('coverage-control')}, {gaussians} Gaussians, "
            f"map updates {'on' if update_maps else 'off'}; {steps} steps in {elapsed:.2f} s; {cpu.note()}"
        ),
    )


# --------------------------------------------------------------------------------------------
# Subprocess runner
# --------------------------------------------------------------------------------------------


def _resolve(func_name: str) -> Callable[..., Any]:
    """``"pkg.mod:func"`` (or ``"pkg.mod.func"``) -> callable; a bare name means this module."""
    if ":" in func_name:
        module_name, _, attr = func_name.partition(":")
    elif "." in func_name:
        module_name, _, attr = func_name.rpartition(".")
    else:
        module_name, attr = __name__, func_name
        if module_name in ("__main__", "__mp_main__"):
            module_name = "benchmarks.peers"
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"{func_name} is not callable")
    return obj


def _to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    return value


def _subprocess_worker(conn: Any, func_name: str, kwargs: dict[str, Any]) -> None:
    _reset_peak_rss()
    baseline = _current_rss_mb()  # bare interpreter: nothing of the benchmark imported yet
    try:
        t0 = time.perf_counter()
        result = _to_plain(_resolve(func_name)(**kwargs))
        wall = time.perf_counter() - t0
        peak = _peak_rss_mb()
        conn.send(
            {
                "ok": True,
                "result": result,
                "rss_baseline_mb": baseline,
                "rss_peak_mb": peak,
                "rss_increase_mb": max(0.0, peak - baseline),
                "wall_s": wall,
            }
        )
    except BaseException as exc:  # noqa: BLE001 - report everything to the parent, incl. SystemExit
        conn.send({"ok": False, "error": f"{type(exc).__name__}: {exc}", "tb": traceback.format_exc()})
    finally:
        conn.close()


def run_in_subprocess(
    func_name: str | Callable[..., Any],
    kwargs: Mapping[str, Any] | None = None,
    timeout: float | None = None,
) -> dict[str, Any]:
    """Run ``func_name(**kwargs)`` in a fresh ``spawn``-ed interpreter and measure its memory.

    ``func_name`` is ``"package.module:function"`` (``"package.module.function"`` also works),
    a bare name of a function in this module (e.g. ``"bench_vmas_simple_spread"``), or a
    module-level function (converted to its ``module:qualname``). kwargs and the return value
    must be picklable; a dataclass return value (e.g. :class:`BenchResult`) comes back as a dict.

    Returns a dict with:
        ``result``: the function's return value (dataclasses as dicts, None stays None). If it
        is a dict with a ``peak_rss_mb`` key, that key is overwritten with ``rss_increase_mb``.
        ``rss_baseline_mb``: worker RSS before importing anything of the benchmark.
        ``rss_peak_mb``: worker RSS high-water mark at the end (``VmHWM``).
        ``rss_increase_mb``: peak minus baseline - memory cost of the benchmark *including* the
        imports it triggers.
        ``wall_s``: wall time of the call inside the worker.

    Raises:
        RuntimeError: the function raised in the worker (message carries the child traceback),
            or the worker died without answering.
        TimeoutError: no answer within ``timeout`` seconds (the worker is terminated).
    """
    if callable(func_name):
        func_name = f"{func_name.__module__}:{func_name.__qualname__}"
    ctx = multiprocessing.get_context("spawn")
    parent_conn, child_conn = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_subprocess_worker,
        args=(child_conn, func_name, dict(kwargs or {})),
        name=f"bench:{func_name}",
    )
    proc.start()
    child_conn.close()
    deadline = None if timeout is None else time.monotonic() + timeout
    msg: dict[str, Any] | None = None
    try:
        while True:
            if parent_conn.poll(0.2):
                try:
                    msg = parent_conn.recv()
                except EOFError:
                    msg = None
                break
            if not proc.is_alive():
                if parent_conn.poll(0):
                    msg = parent_conn.recv()
                break
            if deadline is not None and time.monotonic() > deadline:
                proc.terminate()
                raise TimeoutError(f"{func_name} did not finish within {timeout} s")
        proc.join(timeout=30)
    finally:
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=5)
        parent_conn.close()

    if msg is None:
        raise RuntimeError(f"{func_name}: worker exited (code {proc.exitcode}) without a result")
    if not msg.pop("ok"):
        raise RuntimeError(f"{func_name} failed in subprocess: {msg['error']}\n{msg['tb']}")
    result = msg["result"]
    if isinstance(result, dict) and "peak_rss_mb" in result:
        result["peak_rss_mb"] = msg["rss_increase_mb"]
    return msg


def _selftest_alloc(mb: int = 64) -> dict[str, Any]:
    """Touch ``mb`` MiB (used by the tests to check :func:`run_in_subprocess`'s memory figure)."""
    buf = bytearray(mb * 1024 * 1024)
    for i in range(0, len(buf), 4096):
        buf[i] = 1
    return {"allocated_mb": mb, "peak_rss_mb": 0.0}


# --------------------------------------------------------------------------------------------
# Reporting / CLI
# --------------------------------------------------------------------------------------------


def format_markdown_table(results: list[BenchResult], skipped: Mapping[str, str] | None = None) -> str:
    """Markdown table of results; ``skipped`` maps a name to the reason it was not run."""

    def fmt(x: float, digits: int = 0) -> str:
        return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{digits}f}"

    lines = [
        "| env | agents | batch | env-steps/s | agent-steps/s | reset ms | peak RSS MiB |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(
            f"| {r.name} | {r.n_agents} | {r.batch} | {fmt(r.env_steps_per_s)} | "
            f"{fmt(r.agent_steps_per_s)} | {fmt(r.reset_ms, 3)} | {fmt(r.peak_rss_mb, 1)} |"
        )
    for name in skipped or {}:
        lines.append(f"| {name} | | | skipped | | | |")
    notes = [f"- **{r.name}**: {r.note}" for r in results if r.note]
    notes += [f"- **{name}**: skipped: {reason}" for name, reason in (skipped or {}).items()]
    return "\n".join(lines + ([""] + notes if notes else []))


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.peers", description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="timed window per peer")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-agents", type=int, default=8)
    parser.add_argument("--num-envs", type=int, default=1024, help="VMAS batch size")
    parser.add_argument("--torch-threads", type=int, default=None, help="VMAS: torch.set_num_threads")
    parser.add_argument("--in-process", action="store_true", help="run in this process (memory figures polluted)")
    args = parser.parse_args(argv)

    jobs = [
        ("bench_mpe2_simple_spread", "mpe2", {"n_agents": args.n_agents}),
        (
            "bench_vmas_simple_spread",
            "vmas",
            {"n_agents": args.n_agents, "num_envs": args.num_envs, "torch_threads": args.torch_threads},
        ),
    ]
    results: list[BenchResult] = []
    skipped: dict[str, str] = {}
    probe = CpuProbe()
    time.sleep(1.0)
    busy = probe.foreign_cores()
    if busy is not None and busy > 0.1:
        print(
            f"WARNING: other processes are using {busy:.2f} CPU cores; the figures below will be low "
            "(torch's multi-threaded VMAS collapses under contention - try --torch-threads 1). "
            "See 'foreign CPU' in the notes.",
            file=sys.stderr,
        )
    for func_name, peer, kw in jobs:
        kw = {**kw, "seconds": args.seconds, "seed": args.seed}
        if args.in_process:
            res = globals()[func_name](**kw)
        else:
            raw = run_in_subprocess(func_name, kw)["result"]
            res = None if raw is None else BenchResult(**raw)
        if res is None:
            skipped[peer] = skipped_reason(peer) or "returned None"
        else:
            results.append(res)
    print(format_markdown_table(results, skipped))
    print(
        "\npeak RSS = "
        + (
            "high-water-mark increase during the call, in this process"
            if args.in_process
            else "peak RSS of a fresh spawned worker minus its bare-interpreter RSS (includes imports)"
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(_main())
