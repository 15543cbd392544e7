"""PPO training throughput on a flowcov_env scenario, in agent-steps per second, with the time split.

Run ``python -m benchmarks.bench_training`` (the default scenario and the recipe's PPO hyperparameters from
``training/hyperparams/ppo.yml``, for 8, 32 and 64 env copies and 1 and 2 torch threads), or e.g.
``python -m benchmarks.bench_training --scenario still_water --n-envs 32 --threads 1 --timesteps 400000``.

Definitions:

``agent_steps_per_s``
    SB3 timesteps (one per vessel per env step: ``num_envs = n_envs × n_vessels`` rows) trained per
    wall-clock second, everything included: rollouts (env steps, policy forward passes, the VecEnv
    wrappers) and PPO updates.
``rollout`` / ``update``
    The shares of that wall time spent collecting rollouts and in the gradient updates; ``env`` is the
    share of it inside the batched env's ``step`` itself (the rest of the rollout is SB3: the policy's
    forward pass, the buffer, VecMonitor and VecNormalize).

Protocol: build the VecEnv (the recipe's ``env_kwargs``: waypoint actions, 32² grid) and the model, train
one rollout to warm up (not timed, compiles the kernels), then time ``model.learn`` for ``--timesteps``
agent-steps (rounded up to whole rollouts). No evaluation or checkpoint runs, so this is the ceiling of
``training.train``'s speed (its evaluations add about 3 % at the recipe's frequency).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from training.envs import make_vec_env
from training.train import algo_kwargs, load_hyperparams, parse_key_values


class _Timer(BaseCallback):
    """Wall time inside rollouts, and inside the env's own ``step`` (patched on the base VecEnv)."""

    def __init__(self, base_env) -> None:
        super().__init__()
        self.rollout_seconds = self.env_seconds = 0.0
        self._start = 0.0
        step = base_env.env.step

        def timed(actions):
            start = time.perf_counter()
            try:
                return step(actions)
            finally:
                self.env_seconds += time.perf_counter() - start

        base_env.env.step = timed

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.rollout_seconds += time.perf_counter() - self._start

    def _on_step(self) -> bool:
        return True


def measure(
    scenario: str,
    n_envs: int,
    timesteps: int,
    env_kwargs: dict,
    threads: int = 1,
    seed: int = 0,
    hyperparams: dict | None = None,
) -> dict:
    """Train PPO for ``timesteps`` agent-steps and return the throughput (see the module docstring)."""
    torch.set_num_threads(threads)
    hyper = load_hyperparams("ppo", scenario, overrides=hyperparams)
    env_overrides = {**(hyper.get("env_kwargs") or {}), **env_kwargs}
    venv = make_vec_env(scenario, env_overrides, n_envs, seed=seed)
    try:
        model = PPO(hyper.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu", verbose=0, **algo_kwargs(hyper))
        rollout = model.n_steps * venv.num_envs
        model.learn(total_timesteps=rollout)  # warm-up
        timer = _Timer(venv.unwrapped)
        start_steps = model.num_timesteps
        start = time.perf_counter()
        model.learn(total_timesteps=max(timesteps, rollout), reset_num_timesteps=False, callback=timer)
        elapsed = time.perf_counter() - start
        steps = model.num_timesteps - start_steps
    finally:
        venv.close()
    return {
        "n_envs": n_envs,
        "rows": venv.num_envs,
        "threads": threads,
        "agent_steps": steps,
        "seconds": elapsed,
        "agent_steps_per_s": steps / elapsed,
        "rollout_share": timer.rollout_seconds / elapsed,
        "env_share": timer.env_seconds / elapsed,
        "update_share": 1.0 - timer.rollout_seconds / elapsed,
    }


def main(argv: Sequence[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_training", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="default")
    parser.add_argument("--n-envs", nargs="+", type=int, default=[8, 32, 64], help="env copies")
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2], help="torch threads")
    parser.add_argument("--timesteps", type=int, default=600_000, help="timed agent-steps per configuration")
    parser.add_argument(
        "--env-kwargs",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="overrides on top of the YAML's env_kwargs (values by yaml.safe_load)",
    )
    parser.add_argument(
        "--hyperparams",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="hyperparameter overrides on top of the YAML's (values by yaml.safe_load)",
    )
    args = parser.parse_args(argv)
    env_kwargs = parse_key_values(args.env_kwargs)
    overrides = parse_key_values(args.hyperparams)
    hyper = load_hyperparams("ppo", args.scenario, overrides=overrides)
    print(
        f"PPO training throughput, scenario {args.scenario!r}, env_kwargs "
        f"{ {**(hyper.get('env_kwargs') or {}), **env_kwargs} }, n_steps {hyper.get('n_steps')} per row, "
        f"{hyper.get('n_epochs')} epochs, batch {hyper.get('batch_size')}"
    )
    print()
    print("| env copies | rows | torch threads | agent-steps/s | rollout (env) | update | timed agent-steps | s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    results = []
    for n_envs in args.n_envs:
        for threads in args.threads:
            r = measure(args.scenario, n_envs, args.timesteps, env_kwargs, threads, hyperparams=overrides)
            results.append(r)
            print(
                f"| {r['n_envs']} | {r['rows']} | {r['threads']} | {r['agent_steps_per_s']:,.0f} | "
                f"{r['rollout_share']:.0%} ({r['env_share']:.0%}) | {r['update_share']:.0%} | {r['agent_steps']:,} | "
                f"{r['seconds']:.1f} |",
                flush=True,
            )
    return results


if __name__ == "__main__":
    main()
