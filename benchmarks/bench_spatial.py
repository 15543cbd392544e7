"""The travel-time partition's envs beside MPE2, in one run: ``python -m benchmarks.bench_spatial``.

Measured, each in its own spawned worker, with :mod:`benchmarks.peers`' protocol (pre-generated random actions,
warm-up, a timed window, resets inside it):

* MPE2 ``simple_spread_v4`` (N = 8), the peer of the single env;
* the single env (n = 8, 64²) on each spatial preset (``vortex``: steady; ``double_gyre`` and ``coastal``:
  time-varying, ``coastal`` with land), in the default thrust mode (one control period and one partition per
  step) and in waypoint mode (one partition per 10 s step of ten control periods);
* the batched env, B = 64 copies at 32² and 64², per preset, on one thread and over every core.

The table gives env-steps/s, agent-steps/s and the ratio to MPE2's env-steps/s. The first step of each worker
pays for the edge tables (docs/model.md §4); the warm-up takes it, the timed window then sees the tables kept,
as an env's steps do.
"""

from __future__ import annotations

import argparse
from typing import Any

from benchmarks.bench_env import _fmt, _run, numba_threads

__all__ = ["main", "SPATIAL_PRESETS"]

#: The presets whose partition is the travel-time one.
SPATIAL_PRESETS = ("vortex", "double_gyre", "coastal")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_spatial", description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="timed window per measurement, s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="smoke test: 0.5 s windows, vortex only, no batched")
    parser.add_argument("--in-process", action="store_true", help="no worker processes")
    args = parser.parse_args(argv)
    seconds = 0.5 if args.quick else args.seconds
    base = {"seconds": seconds, "seed": args.seed}
    presets = SPATIAL_PRESETS[:1] if args.quick else SPATIAL_PRESETS
    rows: list[Any] = []

    def measure(func: str, **kwargs: Any) -> Any:
        result = _run((func, {**base, **kwargs}), args.in_process, timeout=900)
        if result is not None:
            rows.append(result)
        return result

    mpe = measure("bench_mpe2_simple_spread", n_agents=8)
    for preset in presets:
        measure("bench_single", scenario=preset, grid_cells=64, n_vessels=8)
        measure(
            "bench_single",
            scenario=preset,
            grid_cells=64,
            n_vessels=8,
            overrides={"action_mode": "waypoint"},
            name=f"flowcov single env ({preset}, waypoint, n=8, 64²)",
        )
    if not args.quick:
        threads = numba_threads()
        for preset in presets:
            for grid in (32, 64):
                measure("bench_batched", num_envs=64, grid_cells=grid, scenario=preset)
                if threads > 1:
                    measure(
                        "bench_batched",
                        num_envs=64,
                        grid_cells=grid,
                        scenario=preset,
                        parallel=True,
                        name=f"flowcov batched (B=64, {preset}, {grid}², {threads} threads)",
                    )
    lines = [
        "| env | agents | batch | env-steps/s | agent-steps/s | × MPE2 (env-steps) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        ratio = f"{r.env_steps_per_s / mpe.env_steps_per_s:.2f}" if mpe else "n/a"
        lines.append(
            f"| {r.name} | {r.n_agents} | {r.batch} | {_fmt(r.env_steps_per_s)} | {_fmt(r.agent_steps_per_s)} "
            f"| {ratio} |"
        )
    if mpe is None:
        lines.append("| MPE2 simple_spread_v4 (N=8) | | | skipped (pip install mpe2) | | |")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
