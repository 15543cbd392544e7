"""Throughput of flowcov_env beside its peers, in one run: ``python -m benchmarks`` (``--quick`` for a smoke test).

Measured, each in its own spawned worker (so the memory figure is that run's alone), with the definitions
and the timing protocol of :mod:`benchmarks.peers` (random actions pre-generated, warm-up, then a timed
window; resets inside the window count against throughput):

* the single env, ``FlowCoverageEnv`` (default scenario, n = 8, 64²), through
  :func:`benchmarks.peers.measure_parallel_env`, exactly as MPE2 is measured;
* the batched env, :class:`flowcov_env.batched.BatchedFlowCoverageEnv`, B = 1, 64, 1024 copies on 32² and
  64² grids (automatic resets inside the window), default (warped metric) scenario, plus ``still_water``
  (Euclidean metric) and the default with the current frozen over each trip (``travel_time="frozen"``,
  the other reading docs/model.md allows) at 1024 copies × 32²; all three again at 1024 × 32² with the copies
  spread over every core (``parallel=True``: numba threads), as VMAS's torch spreads its work;
* the peers: PettingZoo MPE2 ``simple_spread_v4`` (N = 8) and VMAS ``simple_spread`` (8 agents, 1,024
  envs, CPU), skipped with a note when not installed (``pip install mpe2 vmas``);
* how the step time grows with the vessels (4, 8, 16, 32 at 64²) and with the grid (32², 64², 128² at
  n = 8), on the batched env with B = 64 so that Python overhead does not hide the work;
* where one batched step's time goes (:func:`bench_breakdown`: integrator, partition, observation, rest) at
  1,024 copies × 32², and the arithmetic floor of the warped partition (:func:`bench_iteration_floor`).

The table prints env-steps/s, agent-steps/s, the ratios to the peers, the mean reset time (a full-batch
reset for batched envs, as VMAS's), and the peak RSS increase of the worker (imports included).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

__all__ = ["bench_single", "bench_batched", "bench_breakdown", "bench_iteration_floor", "main", "numba_threads"]


def numba_threads() -> int:
    """Threads numba's parallel kernels use (1 without numba)."""
    try:
        import numba
    except ImportError:
        return 1
    return int(numba.config.NUMBA_NUM_THREADS)


def bench_single(
    seconds: float = 3.0,
    seed: int = 0,
    scenario: str = "default",
    grid_cells: int = 64,
    n_vessels: int = 8,
    overrides: dict[str, Any] | None = None,
    name: str | None = None,
) -> Any:
    """The single env through :func:`benchmarks.peers.measure_parallel_env` (MPE2's protocol); ``overrides`` are
    scenario keyword overrides (e.g. ``{"action_mode": "waypoint"}``).
    """
    from benchmarks.peers import measure_parallel_env
    from flowcov_env import parallel_env

    def make():
        return parallel_env(scenario=scenario, grid_cells=grid_cells, n_vessels=n_vessels, **(overrides or {}))

    make().reset(seed=seed)  # compile / load the kernels before the clock starts
    return measure_parallel_env(
        make, seconds=seconds, seed=seed, name=name or f"flowcov single env ({scenario}, n={n_vessels}, {grid_cells}²)"
    )


def bench_batched(
    num_envs: int = 64,
    grid_cells: int = 32,
    n_vessels: int = 8,
    seconds: float = 3.0,
    seed: int = 0,
    scenario: str = "default",
    warmup_s: float = 0.5,
    min_steps: int = 3,
    parallel: bool | None = None,
    name: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> Any:
    """The batched env under uniformly random actions (a pool of 16 pre-generated batch actions);
    ``overrides`` are scenario keyword overrides (e.g. ``{"metric": {"travel_time": "frozen"}}``).
    """
    import numpy as np

    from benchmarks import peers
    from benchmarks.peers import BenchResult, RssProbe
    from flowcov_env.batched import BatchedFlowCoverageEnv

    probe = RssProbe()
    env = BatchedFlowCoverageEnv(
        num_envs, scenario=scenario, grid_cells=grid_cells, n_vessels=n_vessels, parallel=parallel, **(overrides or {})
    )
    clock = time.perf_counter
    t0 = clock()
    env.reset(seed=seed)
    reset_times = [clock() - t0]
    pool = np.random.default_rng(seed).uniform(-1, 1, (16, num_envs, n_vessels, 2)).astype(np.float32)
    cursor = 0

    def run(until: float, at_least: int) -> int:
        nonlocal cursor
        steps = 0
        while steps < at_least or clock() < until:
            env.step(pool[cursor])
            cursor = (cursor + 1) % len(pool)
            steps += 1
        return steps

    run(clock() + warmup_s, 1)
    cpu = peers.CpuProbe()
    start = clock()
    batch_steps = run(start + seconds, min_steps)
    elapsed = clock() - start
    load = cpu.note() if cpu is not None else ""
    for _ in range(2):
        t0 = clock()
        env.reset()
        reset_times.append(clock() - t0)
    peak = probe.increase_mb()
    env_steps = batch_steps * num_envs / elapsed
    reset_ms = 1000.0 * sum(reset_times[1:]) / len(reset_times[1:])
    return BenchResult(
        name=name or f"flowcov batched (B={num_envs}, {scenario}, {grid_cells}²)",
        env_steps_per_s=env_steps,
        agent_steps_per_s=env_steps * n_vessels,
        n_agents=n_vessels,
        batch=num_envs,
        reset_ms=reset_ms,
        peak_rss_mb=peak,
        note=(
            f"{batch_steps} batch steps in {elapsed:.2f} s ({1e6 * elapsed / (batch_steps * num_envs):.1f} µs "
            f"per env-step), parallel={env.parallel}; reset {1000.0 * reset_ms / num_envs:.1f} µs/env "
            f"amortised; {load}"
        ),
    )


def bench_breakdown(
    num_envs: int = 1024,
    grid_cells: int = 32,
    scenario: str = "default",
    parallel: bool = False,
    seconds: float = 3.0,
    seed: int = 0,
) -> dict[str, float]:
    """Where one batched step's time goes: ms per call of the integrator, the partition and the
    observation (each called on the state of a running episode, as ``step`` calls them) and of the whole
    ``step``; "rest" is the step minus the three (rewards, bookkeeping, infos).
    """
    import numpy as np

    from flowcov_env import core
    from flowcov_env.batched import BatchedFlowCoverageEnv

    env = BatchedFlowCoverageEnv(num_envs, scenario=scenario, grid_cells=grid_cells, parallel=parallel)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (8, num_envs, env.n_agents, 2))
    for k in range(8):
        env.step(actions[k])
    sim = env.simulation
    model = sim.model
    stages = {
        "integrate": lambda: core.integrate(
            model, sim.eta, sim.nu, sim.coefficients, actions[0], sim.current_state, sim.time, parallel=env.parallel
        ),
        "partition": sim.partition,
        "observe": sim.observe,
        "step": lambda: env.step(actions[1]),
    }
    timings = {}
    window = seconds / len(stages)
    for name, call in stages.items():
        call()
        count, start = 0, time.perf_counter()
        while count < 3 or time.perf_counter() - start < window:
            call()
            count += 1
        timings[name] = 1e3 * (time.perf_counter() - start) / count
    timings["rest"] = timings["step"] - timings["integrate"] - timings["partition"] - timings["observe"]
    return timings


def bench_iteration_floor(
    num_envs: int = 1024, grid_cells: int = 32, seconds: float = 2.0, seed: int = 0
) -> dict[str, float]:
    """The arithmetic floor of the warped partition: for every point of every copy, one vessel's
    frozen-current time T₀ and the default scenario's three fixed-point iterations on a fixed panel (two
    degree-5 polynomials, a square root and a division each), in one vectorised loop, nothing else (no
    pruning, no other vessel, no sums). Returns ms per call of B × cells points, and ns per point.
    """
    import numpy as np

    from flowcov_env._numba import njit
    from flowcov_env.partition import kernels

    @njit(fastmath={"contract"})
    def owner_times(dx, dy, out, w0x, w0y, speed_sq, iterations, coefficients, centre, inv_half):
        c = coefficients
        for k in range(dx.shape[0]):
            out[k] = kernels.straight_travel_time(dx[k], dy[k], dx[k] * dx[k] + dy[k] * dy[k], w0x, w0y, speed_sq)
        for _ in range(iterations):
            for k in range(dx.shape[0]):
                s = (out[k] - centre) * inv_half
                mx = kernels.horner(c[0], c[1], c[2], c[3], c[4], c[5], s)
                my = kernels.horner(c[6], c[7], c[8], c[9], c[10], c[11], s)
                out[k] = kernels.straight_travel_time(dx[k], dy[k], dx[k] * dx[k] + dy[k] * dy[k], mx, my, speed_sq)

    rng = np.random.default_rng(seed)
    points = grid_cells * grid_cells
    dx, dy = rng.uniform(-30.0, 30.0, (2, points))  # one copy's offsets, reused: the data stays in cache
    out = np.empty(points)
    coefficients = np.array([0.12, 1e-3, 1e-5, 0, 0, 0, 0.05, 1e-3, 1e-5, 0, 0, 0], dtype=np.float64)
    args = (dx, dy, out, 0.12, 0.05, 1.0, 3, coefficients, 20.0, 0.05)
    owner_times(*args)
    calls, start = 0, time.perf_counter()
    while calls < 3 or time.perf_counter() - start < seconds:
        for _ in range(num_envs):
            owner_times(*args)
        calls += 1
    per_call = (time.perf_counter() - start) / calls
    return {"ms_per_call": 1e3 * per_call, "ns_per_point": 1e9 * per_call / (num_envs * points)}


def _render(**kwargs: Any) -> dict[str, Any]:
    from benchmarks.bench_render import bench_render

    return bench_render(**kwargs)


def _run(job: tuple[str, dict[str, Any]], in_process: bool, timeout: float) -> Any:
    """One measurement, in a spawned worker unless ``in_process``; None when a peer is not installed."""
    from benchmarks import peers

    func, kwargs = job
    if in_process:
        target = getattr(peers, func) if hasattr(peers, func) else globals()[func]
        return target(**kwargs)
    name = f"benchmarks.peers:{func}" if hasattr(peers, func) else f"benchmarks.bench_env:{func}"
    raw = peers.run_in_subprocess(name, kwargs, timeout=timeout)["result"]
    return None if raw is None else peers.BenchResult(**raw)


def _fmt(x: float, digits: int = 0) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke test: short windows, fewer configurations")
    parser.add_argument(
        "--seconds", type=float, default=None, help="timed window per measurement (default 3, quick 0.5)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-peers", action="store_true", help="skip MPE2 and VMAS")
    parser.add_argument("--in-process", action="store_true", help="no worker processes (memory figures polluted)")
    args = parser.parse_args(argv)
    seconds = args.seconds if args.seconds is not None else (0.5 if args.quick else 3.0)
    quick = args.quick
    base = {"seconds": seconds, "seed": args.seed}
    from benchmarks import peers

    started = time.perf_counter()
    rows: list[tuple[str, Any]] = []  # (group, result)
    skipped: dict[str, str] = {}

    def measure(group: str, func: str, **kwargs: Any) -> Any:
        result = _run((func, {**base, **kwargs}), args.in_process, timeout=600)
        if result is not None:
            rows.append((group, result))
        return result

    single = measure("flowcov", "bench_single")
    batches = [1, 64] if quick else [1, 64, 1024]
    batched: dict[tuple[int, int], Any] = {}
    for grid in (32, 64):
        for b in batches:
            batched[(b, grid)] = measure("flowcov", "bench_batched", num_envs=b, grid_cells=grid)
    # the Euclidean metric (still water) beside the warped default, at the size of the VMAS target
    still = measure("flowcov", "bench_batched", num_envs=batches[-1], grid_cells=32, scenario="still_water")
    # every core, as VMAS's torch uses them: the copies spread over numba's threads
    threads = numba_threads()
    threaded = still_threaded = None
    if threads > 1:
        threaded = measure(
            "flowcov",
            "bench_batched",
            num_envs=batches[-1],
            grid_cells=32,
            parallel=True,
            name=f"flowcov batched (B={batches[-1]}, default, 32², {threads} threads)",
        )
        still_threaded = measure(
            "flowcov",
            "bench_batched",
            num_envs=batches[-1],
            grid_cells=32,
            parallel=True,
            scenario="still_water",
            name=f"flowcov batched (B={batches[-1]}, still_water, 32², {threads} threads)",
        )
    # the default with the current frozen at t over each trip (docs/model.md §4's other reading; no fixed point)
    frozen_metric = {"metric": {"travel_time": "frozen"}}
    frozen = measure(
        "flowcov",
        "bench_batched",
        num_envs=batches[-1],
        grid_cells=32,
        overrides=frozen_metric,
        name=f"flowcov batched (B={batches[-1]}, default with frozen current, 32²)",
    )
    frozen_threaded = None
    if threads > 1:
        frozen_threaded = measure(
            "flowcov",
            "bench_batched",
            num_envs=batches[-1],
            grid_cells=32,
            parallel=True,
            overrides=frozen_metric,
            name=f"flowcov batched (B={batches[-1]}, default with frozen current, 32², {threads} threads)",
        )
    # the Euclidean partition on a fine grid, beside CoverageControl's step at the same size
    still_fine = measure("flowcov", "bench_single", scenario="still_water", grid_cells=256)
    mpe = vmas = coverage = coverage_voronoi = None
    if not args.no_peers:
        coverage = measure("peer", "bench_coverage_control", n_agents=8, world_size=256)
        coverage_voronoi = measure("peer", "bench_coverage_control", n_agents=8, world_size=256, objective=False)
        if coverage is None:
            skipped["CoverageControl (N=8, 256²)"] = peers.skipped_reason("coverage_control") or "returned None"
        mpe = measure("peer", "bench_mpe2_simple_spread", n_agents=8)
        if mpe is None:
            skipped["MPE2 simple_spread_v4 (N=8)"] = peers.skipped_reason("mpe2") or "returned None"
        vmas = measure("peer", "bench_vmas_simple_spread", n_agents=8, num_envs=1024)
        if vmas is None:
            skipped["VMAS simple_spread (N=8, 1024 envs)"] = peers.skipped_reason("vmas") or "returned None"
    scaling: list[tuple[int, int, Any]] = []
    vessel_counts = [4, 8] if quick else [4, 8, 16, 32]
    grid_sizes = [32, 64] if quick else [32, 64, 128]
    for n in vessel_counts:
        scaling.append(
            (
                n,
                64,
                _run(
                    (
                        "bench_batched",
                        {**base, "num_envs": 64, "grid_cells": 64, "n_vessels": n, "name": f"scaling n={n} 64²"},
                    ),
                    args.in_process,
                    600,
                ),
            )
        )
    for grid in grid_sizes:
        if grid == 64:
            continue
        scaling.append(
            (
                8,
                grid,
                _run(
                    (
                        "bench_batched",
                        {**base, "num_envs": 64, "grid_cells": grid, "n_vessels": 8, "name": f"scaling n=8 {grid}²"},
                    ),
                    args.in_process,
                    600,
                ),
            )
        )

    breakdowns: list[tuple[str, dict[str, float]]] = []
    if not quick:
        for label, kwargs in (
            ("default, 1 thread", {}),
            (f"default, {threads} threads", {"parallel": True}),
            ("still_water, 1 thread", {"scenario": "still_water"}),
        ):
            if "threads" in label and threads <= 1:
                continue
            job = {"seconds": seconds, "seed": args.seed, "num_envs": batches[-1], "grid_cells": 32, **kwargs}
            if args.in_process:
                breakdowns.append((label, bench_breakdown(**job)))
            else:
                breakdowns.append(
                    (label, peers.run_in_subprocess("benchmarks.bench_env:bench_breakdown", job, timeout=600)["result"])
                )

    floor = None
    if not quick:
        job = {"seconds": min(seconds, 2.0), "seed": args.seed, "num_envs": batches[-1], "grid_cells": 32}
        floor = (
            bench_iteration_floor(**job)
            if args.in_process
            else peers.run_in_subprocess("benchmarks.bench_env:bench_iteration_floor", job, timeout=600)["result"]
        )

    render = None
    if not quick:
        job = {"frames": 60, "warmup": 5, "seed": args.seed}
        render = (
            _render(**job)
            if args.in_process
            else peers.run_in_subprocess("benchmarks.bench_render:bench_render", job, timeout=600)["result"]
        )

    # ------------------------------------------------------------------ report
    lines = [
        "| env | agents | batch | env-steps/s | agent-steps/s | × MPE2 (env-steps) | × VMAS (agent-steps) "
        "| reset ms | peak RSS MiB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for _, r in rows:
        to_mpe = f"{r.env_steps_per_s / mpe.env_steps_per_s:.1f}" if mpe else "n/a"
        to_vmas = f"{r.agent_steps_per_s / vmas.agent_steps_per_s:.2f}" if vmas else "n/a"
        lines.append(
            f"| {r.name} | {r.n_agents} | {r.batch} | {_fmt(r.env_steps_per_s)} | {_fmt(r.agent_steps_per_s)} "
            f"| {to_mpe} | {to_vmas} | {_fmt(r.reset_ms, 2)} | {_fmt(r.peak_rss_mb, 1)} |"
        )
    for name in skipped:
        lines.append(f"| {name} | | | skipped | | | | | |")
    print("\n".join(lines))
    print("\nScaling (batched env, B = 64, default scenario): step time per env-step against vessels × cells\n")
    print("| vessels n | grid | n × cells | µs per env-step | ns per vessel·cell |")
    print("|---:|---:|---:|---:|---:|")
    for n, grid, r in sorted(scaling, key=lambda item: item[0] * item[1] ** 2):
        if r is None:
            continue
        micro = 1e6 / r.env_steps_per_s
        print(f"| {n} | {grid}² | {n * grid * grid:,} | {micro:,.1f} | {1e3 * micro / (n * grid * grid):.2f} |")
    if breakdowns:
        print(f"\nStep breakdown (batched env, B = {batches[-1]:,}, 32²): ms per call\n")
        print("| configuration | integrate | partition | observe | rest | whole step |")
        print("|---|---:|---:|---:|---:|---:|")
        for label, t in breakdowns:
            print(
                f"| {label} | {t['integrate']:.2f} | {t['partition']:.2f} | {t['observe']:.2f} | {t['rest']:.2f} "
                f"| {t['step']:.2f} |"
            )
    if floor:
        print(
            f"\nArithmetic floor of the warped partition at B = {batches[-1]:,}, 32² (one vessel's T₀ and three "
            f"fixed-point iterations at every point, one core, nothing else): {floor['ms_per_call']:.1f} ms per call, "
            f"{floor['ns_per_point']:.1f} ns per point"
        )
    if render:
        shape, fps, mean, most = render["shape"], render["fps"], render["ms_mean"], render["ms_max"]
        print(
            f"\nRendering (`render()` in rgb_array mode, default scenario, {shape[1]} × {shape[0]}): "
            f"{fps:.1f} frames/s ({mean:.1f} ms a frame, {most:.1f} ms at most)"
        )
    targets = []
    if mpe and single:
        targets.append(f"single env / MPE2 = {single.env_steps_per_s / mpe.env_steps_per_s:.1f}× (target ≥ 10×)")
    for peer in (coverage, coverage_voronoi):
        if peer and still_fine:
            targets.append(
                f"single env, still_water, 8 vessels at 256² / {peer.name} = "
                f"{still_fine.env_steps_per_s / peer.env_steps_per_s:.2f}× steps/s (target ≥ 3×)"
            )
    if vmas and batched.get((1024, 32)):
        targets.append(
            f"batched 1,024 × 8 at 32² / VMAS = {batched[(1024, 32)].agent_steps_per_s / vmas.agent_steps_per_s:.2f}× "
            f"agent-steps/s (target ≥ 1× on 2 cores: see the threaded rows)"
        )
    if vmas and still:
        targets.append(
            f"batched {still.batch:,} × 8 at 32², still_water (Euclidean) / VMAS = "
            f"{still.agent_steps_per_s / vmas.agent_steps_per_s:.2f}× agent-steps/s"
        )
    if vmas and frozen:
        targets.append(
            f"batched {frozen.batch:,} × 8 at 32², default with frozen current / VMAS = "
            f"{frozen.agent_steps_per_s / vmas.agent_steps_per_s:.2f}× agent-steps/s"
        )
    for label, r, target in (
        ("default (warped)", threaded, " (target ≥ 1×)"),
        ("still_water (Euclidean)", still_threaded, " (target ≥ 2×)"),
        ("default with frozen current", frozen_threaded, ""),
    ):
        if vmas and r:
            targets.append(
                f"batched {r.batch:,} × 8 at 32², {label}, {threads} threads / VMAS = "
                f"{r.agent_steps_per_s / vmas.agent_steps_per_s:.2f}× agent-steps/s{target}"
            )
    print()
    for line in targets:
        print(f"- {line}")
    print("\nNotes:")
    for _, r in rows:
        print(f"- **{r.name}**: {r.note}")
    for name, reason in skipped.items():
        print(f"- **{name}**: skipped: {reason}")
    print(
        "- peak RSS: a fresh spawned worker's high-water mark minus its bare-interpreter RSS (imports included)"
        if not args.in_process
        else "- peak RSS: in-process high-water-mark increase (polluted by earlier runs)"
    )
    print(f"- whole run: {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
