"""PPO training throughput on a flowcov_env scenario, in agent-steps per second.

Run ``python -m benchmarks.bench_training`` (default scenario, the recipe's PPO hyperparameters from
``training/hyperparams/ppo.yml``, in-process and subprocess env copies, n_envs = 1 and 2), or e.g.
``python -m benchmarks.bench_training --n-envs 1 2 4 --vec-env dummy subproc batched --timesteps 16384``.

Definitions:

``agent_steps_per_s``
    SB3 timesteps (one per vessel per decision: ``num_envs = n_envs × n_vessels`` rows) trained per
    wall-clock second, everything included: rollouts (env steps and policy forward passes) and PPO updates.
``rollout_share``
    The fraction of that wall time spent collecting rollouts (the rest is the gradient updates).

Protocol: build the VecEnv and the model, train one rollout to warm up (not timed), then time
``model.learn`` for ``--timesteps`` agent-steps (rounded up to whole rollouts) with one torch thread.
No evaluation or checkpoint callbacks run, so this is the ceiling of ``training.train``'s speed.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from training.envs import VEC_ENV_KINDS, batched_available, make_vec_env
from training.train import algo_kwargs, load_hyperparams, parse_key_values


class _RolloutTimer(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.rollout_seconds = 0.0
        self._start = 0.0

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.rollout_seconds += time.perf_counter() - self._start

    def _on_step(self) -> bool:
        return True


def measure(scenario: str, vec_env: str, n_envs: int, timesteps: int, env_kwargs: dict, seed: int = 0) -> dict:
    """Train PPO for ``timesteps`` agent-steps and return the throughput (see the module docstring)."""
    hyper = load_hyperparams("ppo", scenario)
    env_overrides = {**(hyper.get("env_kwargs") or {}), **env_kwargs}
    venv = make_vec_env(scenario, env_overrides, n_envs, seed=seed, vec_env=vec_env)
    try:
        model = PPO(hyper.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu", verbose=0, **algo_kwargs(hyper))
        rollout = model.n_steps * venv.num_envs
        model.learn(total_timesteps=rollout)  # warm-up
        timer = _RolloutTimer()
        start_steps = model.num_timesteps
        start = time.perf_counter()
        model.learn(total_timesteps=max(timesteps, rollout), reset_num_timesteps=False, callback=timer)
        elapsed = time.perf_counter() - start
        steps = model.num_timesteps - start_steps
    finally:
        venv.close()
    return {"vec_env": vec_env, "n_envs": n_envs, "rows": venv.num_envs, "agent_steps": steps,
            "seconds": elapsed, "agent_steps_per_s": steps / elapsed, "rollout_share": timer.rollout_seconds / elapsed}


def main(argv: Sequence[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_training", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="default")
    parser.add_argument("--vec-env", nargs="+", choices=VEC_ENV_KINDS, default=["dummy", "subproc"])
    parser.add_argument("--n-envs", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--timesteps", type=int, default=8192, help="timed agent-steps per configuration")
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                        help="overrides on top of the YAML's env_kwargs (values by yaml.safe_load)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    env_kwargs = parse_key_values(args.env_kwargs)
    hyper = load_hyperparams("ppo", args.scenario)
    print(f"PPO training throughput, scenario {args.scenario!r}, env_kwargs "
          f"{ {**(hyper.get('env_kwargs') or {}), **env_kwargs} }, n_steps {hyper.get('n_steps')} per row, "
          f"{hyper.get('n_epochs')} epochs, batch {hyper.get('batch_size')}, 1 torch thread")
    print()
    print("| vec env | env copies | rows | agent-steps/s | rollout share | timed agent-steps | s |")
    print("|---|---|---|---|---|---|---|")
    results = []
    for vec_env in args.vec_env:
        if vec_env == "batched" and not batched_available():
            print("| batched | - | - | flowcov_env.batched not installed | - | - | - |")
            continue
        for n_envs in args.n_envs:
            r = measure(args.scenario, vec_env, n_envs, args.timesteps, env_kwargs)
            results.append(r)
            print(f"| {r['vec_env']} | {r['n_envs']} | {r['rows']} | {r['agent_steps_per_s']:.0f} | "
                  f"{r['rollout_share']:.0%} | {r['agent_steps']} | {r['seconds']:.1f} |", flush=True)
    return results


if __name__ == "__main__":
    main()
