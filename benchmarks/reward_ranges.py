"""The rewards each preset pays, measured: ``python -m benchmarks.reward_ranges`` prints the table of docs/model.md.

For every preset, in the default interface (thrust actions, linear boundary penalty) and in the training
recipes' (waypoint actions, saturating penalty), the zero action (drifting with thrust actions, holding
station with waypoints) and uniformly random actions are run
on ``--seeds`` copies of the batched env over a whole episode. Printed per row: the per-step team reward
(min, median, max over steps, vessels and copies), the return per vessel of an episode, H/H_ref at the
start and the end, and the largest boundary penalty paid by one vessel in one step.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from flowcov_env import SCENARIOS, BatchedFlowCoverageEnv
from flowcov_env.core import distance_outside

INTERFACES = {
    "thrust, linear penalty": {},
    "waypoint, saturating penalty": {"action_mode": "waypoint", "boundary_penalty_shape": "saturating"},
}


def measure(scenario: str, overrides: dict, policy: str, seeds: int, grid_cells: int) -> dict[str, float]:
    """One row of the table (see the module docstring)."""
    env = BatchedFlowCoverageEnv(seeds, scenario=scenario, grid_cells=grid_cells, **overrides)
    _, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    start = infos["normalized_cost"].copy()
    rewards, penalties = [], []
    model = env.simulation.model
    scale = np.sqrt(model.area / env.n_agents)
    shape = env.config.boundary_penalty_shape
    for _ in range(env.config.max_cycles // env.config.hold_periods):
        actions = (
            rng.uniform(-1, 1, (seeds, env.n_agents, 2)) if policy == "random" else np.zeros((seeds, env.n_agents, 2))
        )
        _, reward, _, _, infos = env.step(actions)
        rewards.append(reward)
        outside = distance_outside(model, infos["position"]) / scale
        penalties.append(env.config.boundary_penalty * (np.tanh(outside) if shape == "saturating" else outside))
    rewards = np.stack(rewards)
    return {
        "min": float(rewards.min()),
        "median": float(np.median(rewards)),
        "max": float(rewards.max()),
        "return": float(rewards.sum(0).mean()),
        "start": float(np.median(start)),
        "end": float(np.median(infos["normalized_cost"])),
        "penalty": float(np.max(penalties)),
    }


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.reward_ranges", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=4, help="copies (seeds 0, 1, ...) per row")
    parser.add_argument("--grid-cells", type=int, default=32)
    args = parser.parse_args(argv)
    print(
        "| preset | interface | policy | reward per step (min / median / max) | return per vessel | "
        "H/H_ref start → end (median) | largest penalty per step |"
    )
    print("|---|---|---|---|---:|---|---:|")
    for scenario in SCENARIOS:
        for interface, overrides in INTERFACES.items():
            for policy in ("zero", "random"):
                r = measure(scenario, overrides, policy, args.seeds, args.grid_cells)
                print(
                    f"| `{scenario}` | {interface} | {policy} | {r['min']:.3g} / {r['median']:.3g} / {r['max']:.3g} | "
                    f"{r['return']:.4g} | {r['start']:.3f} → {r['end']:.3f} | {r['penalty']:.3g} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
