"""PPO in plain torch on the batched env, in one file (CleanRL style): no SB3, only the env's own API.

    python -m training.torch_ppo --scenario still_water --seed 0                  # shared actor and critic (IPPO)
    python -m training.torch_ppo --scenario default --critic state --seed 0       # centralised critic (MAPPO)
    python -m training.torch_ppo --scenario default --total-steps 200000 --out runs/ppo_torch

One actor shared by all vessels maps each vessel's own observation to the mean of a Gaussian over its
action (the env's ``action_mode``, waypoints by default); the critic sees the same observation
(``--critic local``, independent PPO with parameter sharing) or the env's global state ``state()``
beside it (``--critic state``, MAPPO's agent-specific global state: the critic can see the density and
the current that the reward depends on, the actor still acts on what the vessel itself observes).

The rollout lives in arrays: B copies × n vessels act at once (``BatchedFlowCoverageEnv``), the copies
reset themselves at the end of an episode and the truncated steps are bootstrapped with the value of
``infos["final_observation"]`` / ``infos["final_state"]``. Rewards are scaled by the running standard
deviation of the discounted return (SB3's VecNormalize, CleanRL's NormalizeReward). Counting is in
agent-steps (one vessel, one env step), as everywhere in ``training``.

Writes ``<out>/<scenario>_<n>/``: ``config.yml`` (the arguments and the resolved scenario),
``model.pt`` (the actor and critic weights and what is needed to rebuild them), ``progress.csv`` (per
update: agent-steps, seconds, the mean reward per step and H/H_ref at the episodes' ends). The trained
actor is a :class:`TorchPolicy` (``TorchPolicy.load(run_dir)``), which
``python -m baselines.score`` scores beside the baselines.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import nn

from baselines.arguments import finite_float, key_value, nonnegative_int, parse_key_values, positive_int
from flowcov_env import BatchedFlowCoverageEnv, parallel_env

__all__ = ["Arguments", "ActorCritic", "TorchPolicy", "train", "main"]

#: CLI types of the flags that are not positive integers or finite numbers (the rest, by their default's type).
ARGUMENT_TYPES = {"seed": nonnegative_int}


@dataclasses.dataclass
class Arguments:
    """Everything a run depends on (the CLI's flags; units in agent-steps unless said)."""

    scenario: str = "still_water"
    seed: int = 0
    total_steps: int = 2_000_000  # agent-steps
    num_envs: int = 32  # env copies simulated together
    num_steps: int = 40  # env steps per copy per rollout
    critic: str = "local"  # "local" (own observation) or "state" (global state beside it)
    learning_rate: float = 3e-4  # linearly annealed to 0
    gamma: float = 0.95
    gae_lambda: float = 0.95
    update_epochs: int = 5
    num_minibatches: int = 4
    clip_coef: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden: int = 64
    log_std_init: float = -0.5
    threads: int = 1
    out: str = "runs/torch_ppo"
    env_kwargs: dict[str, Any] = dataclasses.field(
        default_factory=lambda: {"action_mode": "waypoint", "grid_cells": 32, "boundary_penalty_shape": "saturating"}
    )


def _mlp(inputs: int, hidden: int, outputs: int, gain: float) -> nn.Sequential:
    def layer(a: int, b: int, std: float) -> nn.Linear:
        linear = nn.Linear(a, b)
        nn.init.orthogonal_(linear.weight, std)
        nn.init.zeros_(linear.bias)
        return linear

    return nn.Sequential(
        layer(inputs, hidden, math.sqrt(2)),
        nn.Tanh(),
        layer(hidden, hidden, math.sqrt(2)),
        nn.Tanh(),
        layer(hidden, outputs, gain),
    )


class ActorCritic(nn.Module):
    """A Gaussian actor on the vessel's observation and a critic on it (and on the global state)."""

    def __init__(self, obs_size: int, state_size: int, hidden: int, log_std_init: float) -> None:
        super().__init__()
        self.obs_size, self.state_size = obs_size, state_size
        self.actor = _mlp(obs_size, hidden, 2, 0.01)
        self.critic = _mlp(obs_size + state_size, hidden, 1, 1.0)
        self.log_std = nn.Parameter(torch.full((2,), float(log_std_init)))

    def value(self, obs: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        inputs = obs if state is None else torch.cat([obs, state], dim=-1)
        return self.critic(inputs).squeeze(-1)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.actor(obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


def _run_dir(out: str, scenario: str) -> Path:
    parent = Path(out)
    parent.mkdir(parents=True, exist_ok=True)
    taken = [int(p.name.rsplit("_", 1)[1]) for p in parent.glob(f"{scenario}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    run_dir = parent / f"{scenario}_{max(taken, default=0) + 1}"
    run_dir.mkdir()
    return run_dir


def train(args: Arguments) -> Path:
    """Train one run (see the module docstring); returns its folder."""
    if args.critic not in ("local", "state"):
        raise ValueError(f"critic must be 'local' or 'state', got {args.critic!r}")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    env = BatchedFlowCoverageEnv(args.num_envs, scenario=args.scenario, **args.env_kwargs)
    B, n = env.num_envs, env.n_agents
    obs_size, state_size = env.single_observation_space.shape[0], env.state_space.shape[0]
    use_state = args.critic == "state"
    agent = ActorCritic(obs_size, state_size if use_state else 0, args.hidden, args.log_std_init)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    run_dir = _run_dir(args.out, args.scenario)
    from training.envs import scenario_to_data

    with open(run_dir / "config.yml", "w", encoding="utf-8") as stream:
        yaml.safe_dump(
            {"algo": "torch_ppo", "arguments": dataclasses.asdict(args), "env_config": scenario_to_data(env.config)},
            stream,
            sort_keys=False,
            allow_unicode=True,
        )

    T, rows = args.num_steps, B * n
    obs_buf = torch.zeros((T, rows, obs_size))
    state_buf = torch.zeros((T, rows, state_size)) if use_state else None
    actions_buf = torch.zeros((T, rows, 2))
    logprob_buf = torch.zeros((T, rows))
    reward_buf = torch.zeros((T, rows))
    done_buf = torch.zeros((T, rows))
    value_buf = torch.zeros((T, rows))
    return_scale = _RunningReturn(rows, args.gamma)

    obs_np, _ = env.reset(seed=args.seed)
    obs = torch.as_tensor(obs_np.reshape(rows, -1))
    state = torch.as_tensor(np.repeat(env.state(), n, axis=0)) if use_state else None
    updates = max(1, args.total_steps // (T * rows))
    started = time.perf_counter()
    progress = open(run_dir / "progress.csv", "w", newline="")
    log = csv.writer(progress)
    log.writerow(["update", "agent_steps", "seconds", "mean_reward", "final_normalized_cost"])
    steps = 0
    for update in range(1, updates + 1):
        for group in optimizer.param_groups:
            group["lr"] = args.learning_rate * (1.0 - (update - 1) / updates)
        rewards_seen, final_costs = [], []
        for t in range(T):
            obs_buf[t] = obs
            if use_state:
                state_buf[t] = state
            with torch.no_grad():
                dist = agent.distribution(obs)
                action = dist.sample()
                logprob_buf[t] = dist.log_prob(action).sum(-1)
                value_buf[t] = agent.value(obs, state)
            actions_buf[t] = action
            next_obs, reward, _, truncated, infos = env.step(action.numpy().reshape(B, n, 2))
            reward = reward.reshape(rows)
            done = np.repeat(infos["done"], n)
            rewards_seen.append(reward.mean())
            if done.any():
                final_costs.extend(infos["normalized_cost"][infos["done"]].tolist())
                # truncation is not termination: bootstrap with the value of the last observation
                final_obs = torch.as_tensor(infos["final_observation"].reshape(rows, -1))
                final_state = torch.as_tensor(np.repeat(infos["final_state"], n, axis=0)) if use_state else None
                with torch.no_grad():
                    bootstrap = agent.value(final_obs, final_state).numpy()
                scaled = return_scale(reward, done)
                scaled = np.where(done, scaled + args.gamma * bootstrap, scaled)
            else:
                scaled = return_scale(reward, done)
            reward_buf[t] = torch.as_tensor(scaled, dtype=torch.float32)
            done_buf[t] = torch.as_tensor(done, dtype=torch.float32)
            obs = torch.as_tensor(next_obs.reshape(rows, -1))
            if use_state:
                state = torch.as_tensor(np.repeat(env.state(), n, axis=0))
        steps += T * rows
        with torch.no_grad():  # generalised advantage estimation over the rollout
            next_value = agent.value(obs, state)
            advantages = torch.zeros_like(reward_buf)
            last = torch.zeros(rows)
            for t in reversed(range(T)):
                following = next_value if t == T - 1 else value_buf[t + 1]
                alive = 1.0 - done_buf[t]
                delta = reward_buf[t] + args.gamma * following * alive - value_buf[t]
                last = delta + args.gamma * args.gae_lambda * alive * last
                advantages[t] = last
            returns = advantages + value_buf
        flat = {
            "obs": obs_buf.reshape(-1, obs_size),
            "actions": actions_buf.reshape(-1, 2),
            "logprob": logprob_buf.reshape(-1),
            "advantages": advantages.reshape(-1),
            "returns": returns.reshape(-1),
        }
        if use_state:
            flat["state"] = state_buf.reshape(-1, state_size)
        size = T * rows
        minibatch = size // args.num_minibatches
        for _ in range(args.update_epochs):
            order = torch.randperm(size)
            for start in range(0, size, minibatch):
                index = order[start : start + minibatch]
                dist = agent.distribution(flat["obs"][index])
                logprob = dist.log_prob(flat["actions"][index]).sum(-1)
                ratio = (logprob - flat["logprob"][index]).exp()
                advantage = flat["advantages"][index]
                advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
                policy_loss = torch.max(
                    -advantage * ratio, -advantage * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
                ).mean()
                value = agent.value(flat["obs"][index], flat["state"][index] if use_state else None)
                value_loss = 0.5 * ((value - flat["returns"][index]) ** 2).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = policy_loss + args.vf_coef * value_loss - args.ent_coef * entropy
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        elapsed = time.perf_counter() - started
        log.writerow(
            [
                update,
                steps,
                round(elapsed, 2),
                float(np.mean(rewards_seen)),
                float(np.mean(final_costs)) if final_costs else "",
            ]
        )
        progress.flush()
    progress.close()
    torch.save(
        {
            "state_dict": agent.state_dict(),
            "obs_size": obs_size,
            "state_size": agent.state_size,
            "hidden": args.hidden,
            "log_std_init": args.log_std_init,
        },
        run_dir / "model.pt",
    )
    return run_dir


class _RunningReturn:
    """Rewards divided by the running standard deviation of the discounted return (per row, Welford)."""

    def __init__(self, rows: int, gamma: float) -> None:
        self.gamma, self.returns = gamma, np.zeros(rows)
        self.count, self.mean, self.m2 = 1e-4, 0.0, 0.0

    def __call__(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        self.returns = self.returns * self.gamma + reward
        batch_mean, batch_var, batch = self.returns.mean(), self.returns.var(), self.returns.size
        delta, total = batch_mean - self.mean, self.count + batch
        self.mean += delta * batch / total
        self.m2 += batch_var * batch + delta**2 * self.count * batch / total
        self.count = total
        self.returns = np.where(done, 0.0, self.returns)
        return reward / math.sqrt(self.m2 / self.count + 1e-8)


class TorchPolicy:
    """A trained actor of this module as a :class:`baselines.policy.Policy` (deterministic: the mean action)."""

    def __init__(self, agent: ActorCritic, env_config: dict[str, Any], name: str = "torch_ppo") -> None:
        self.agent, self.env_config, self.name = agent, env_config, name
        self.information = (
            "own state, current and density measured at the vessel, neighbours' positions "
            "(the env observation); plain-torch PPO"
        )

    @classmethod
    def load(cls, run_dir: str | Path, name: str | None = None) -> TorchPolicy:
        run_dir = Path(run_dir)
        with open(run_dir / "config.yml", encoding="utf-8") as stream:
            config = yaml.safe_load(stream)
        saved = torch.load(run_dir / "model.pt", weights_only=True)
        agent = ActorCritic(saved["obs_size"], saved["state_size"], saved["hidden"], saved["log_std_init"])
        agent.load_state_dict(saved["state_dict"])
        return cls(agent, config["env_config"], name or f"torch_ppo {run_dir.name}")

    @property
    def env_overrides(self) -> dict[str, Any]:
        """The action interface the actor was trained with (to apply to an evaluation scenario)."""
        from training.policies import INTERFACE_KEYS, _as_config_value

        return {k: _as_config_value(self.env_config[k]) for k in INTERFACE_KEYS if k in self.env_config}

    def reset(self, seed: int | None = None) -> None:
        """The actor keeps no state between steps."""

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(observations)
        batch = torch.as_tensor(np.stack([observations[a] for a in agents]), dtype=torch.float32)
        with torch.no_grad():
            mean = self.agent.actor(batch).clamp(-1.0, 1.0).numpy()
        return {agent: mean[i] for i, agent in enumerate(agents)}


def main(argv: Sequence[str] | None = None) -> Path:
    defaults = Arguments()
    parser = argparse.ArgumentParser(prog="python -m training.torch_ppo", description=__doc__.split("\n\n")[0])
    for field in dataclasses.fields(Arguments):
        if field.name == "env_kwargs":
            continue
        default = getattr(defaults, field.name)
        kind = ARGUMENT_TYPES.get(field.name) or {int: positive_int, float: finite_float}.get(type(default), str)
        parser.add_argument(
            f"--{field.name.replace('_', '-')}",
            type=kind,
            default=default,
            choices=("local", "state") if field.name == "critic" else None,
            help=f"(default: {default})",
        )
    parser.add_argument(
        "--env-kwargs",
        nargs="*",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="ScenarioConfig overrides on top of the waypoint recipe's (values by yaml.safe_load)",
    )
    namespace = parser.parse_args(argv)
    values = {k: v for k, v in vars(namespace).items() if k != "env_kwargs"}
    args = Arguments(**values, env_kwargs={**defaults.env_kwargs, **parse_key_values(namespace.env_kwargs)})
    if args.num_minibatches > args.num_envs * args.num_steps:
        parser.error(
            f"--num-minibatches {args.num_minibatches} is more than the rollout's env steps "
            f"(--num-envs × --num-steps = {args.num_envs * args.num_steps})"
        )
    try:
        parallel_env(scenario=args.scenario, **args.env_kwargs)  # refuses a bad override before anything runs
    except (TypeError, ValueError) as error:
        parser.error(f"--scenario/--env-kwargs: {error}")
    run_dir = train(args)
    print(f"run folder: {run_dir}")
    return run_dir


if __name__ == "__main__":
    main()
