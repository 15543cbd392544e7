"""Frames per second of ``env.render()`` with ``render_mode="rgb_array"``: ``python -m benchmarks.bench_render``.

The default scenario at its default size (n = 8, a 64² grid, a 600 × 600 frame) unless told otherwise. The
random actions are drawn before the clock starts; the env steps once between frames (so every frame shows a
new state: partition, tracks, headings, text) and only ``render()`` is timed, over ``--frames`` frames after
``--warmup`` frames (the first one draws the static background). The renderer before figure reuse, which
rebuilt every artist, contours and the layout per frame, drew 3.6–6.3 frames/s on the development machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.arguments import nonnegative_int, positive_int

__all__ = ["bench_render", "main"]


def bench_render(
    frames: int = 60, warmup: int = 5, scenario: str = "default", seed: int = 0, **overrides: Any
) -> dict[str, Any]:
    """Time ``frames`` calls of ``env.render()`` after ``warmup``; frames/s, ms per frame and the frame shape."""
    from flowcov_env import parallel_env

    env = parallel_env(scenario=scenario, render_mode="rgb_array", **overrides)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (warmup + frames, len(env.possible_agents), 2)).astype(np.float32)
    times: list[float] = []
    frame = env.render()
    for index, action in enumerate(actions):
        if not env.agents:
            env.reset()
        env.step(dict(zip(env.agents, action, strict=True)))
        started = time.perf_counter()
        frame = env.render()
        if index >= warmup:
            times.append(time.perf_counter() - started)
    env.close()
    total = sum(times)
    return {
        "frames": frames,
        "fps": frames / total,
        "ms_mean": 1e3 * total / frames,
        "ms_median": 1e3 * statistics.median(times),
        "ms_max": 1e3 * max(times),
        "shape": tuple(frame.shape),
        "dtype": str(frame.dtype),
    }


def build_parser() -> argparse.ArgumentParser:
    from flowcov_env.scenarios import SCENARIOS

    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_render", description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=positive_int, default=60, help="timed frames (60)")
    parser.add_argument("--warmup", type=nonnegative_int, default=5, help="frames drawn before the clock (5)")
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="default")
    parser.add_argument("--grid-cells", type=positive_int, default=None, help="grid points per side (scenario's)")
    parser.add_argument("--n-vessels", type=positive_int, default=None, help="vessels (scenario's)")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Print the frame rate of the rgb_array renderer."""
    args = build_parser().parse_args(argv)
    overrides = {
        name: value for name, value in (("grid_cells", args.grid_cells), ("n_vessels", args.n_vessels)) if value
    }
    result = bench_render(args.frames, args.warmup, args.scenario, args.seed, **overrides)
    height, width, channels = result["shape"]
    print(
        f"render rgb_array ({args.scenario}{''.join(f', {k}={v}' for k, v in overrides.items())}): "
        f"{result['fps']:.1f} frames/s over {result['frames']} frames after {args.warmup} warm-up; "
        f"{result['ms_mean']:.1f} ms mean, {result['ms_median']:.1f} median, {result['ms_max']:.1f} max; "
        f"frame {height} × {width} × {channels} {result['dtype']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
