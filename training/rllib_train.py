"""Multi-agent PPO on RLlib: one policy shared by all vessels, on one machine or a Ray cluster.

Usage (in a virtual environment with the ``rllib`` extra; see ``docs/rllib.md``)::

    python -m training.rllib_train --scenario default --iterations 200 --out runs/rllib/default_0
    python -m training.rllib_train --scenario default --iterations 50 --num-env-runners 2 --address auto
    python -m training.rllib_train --restore runs/rllib/default_0 --iterations 400
    python -m baselines.evaluate --scenario default --seeds 2 --policy rllib=training.rllib_train:load_policy
        # with FLOWCOV_RLLIB_CHECKPOINT=runs/rllib/default_0 (a run folder or one checkpoint)

RLlib's **new API stack** (RLModule, Learner, ``MultiAgentEnvRunner`` and ConnectorV2: what ray 2.61
defaults to) trains one ``RLModule`` called ``"shared"``: ``policy_mapping_fn`` maps every vessel to it, so
the policy is decentralised (each vessel's action from its own observation row) and shared. The env is
:func:`flowcov_env.parallel_env` behind RLlib's ``ParallelPettingZooEnv``, registered as ``"flowcov"``
with ``ray.tune.registry.register_env``. Its action interface defaults to the SB3 recipes'
(:data:`DEFAULT_ENV_KWARGS`: waypoint actions, a 32 × 32 reward grid, the saturating boundary penalty).

``--centralised-critic`` gives the value function the env's global ``state()`` (every vessel's state, the
density's kernels and the current) beside the vessel's own observation: each vessel then observes
``{"obs": own row, "state": state()}`` during training, the actor reads ``"obs"`` only (execution stays
decentralised, and the evaluation feeds it the plain observation rows), the critic reads both.

Counting: RLlib counts **env steps** (one step of the whole fleet = n_vessels agent-steps);
``train_batch_size_per_learner`` is in env steps, ``minibatch_size`` in agent (module) steps (RLlib refuses a
``minibatch_size`` above ``train_batch_size_per_learner`` all the same).

The run folder ``--out`` (zoo style) holds ``config.json`` (the command line, the run's settings, the
resolved ``ScenarioConfig`` as plain data, RLlib's resolved ``AlgorithmConfig``, the versions and the nodes
the env runners ran on), ``progress.csv`` (one row per iteration) and ``checkpoints/iter_<n>/`` (written by
``algo.save`` to a temporary name and renamed, every ``--checkpoint-every`` iterations and at the end).
``--restore`` takes a run folder (its newest checkpoint) or a checkpoint, rebuilds the run's config from
its ``config.json``, restores weights, optimiser and counters, and trains on up to ``--iterations`` in all.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import re
import shutil
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import ray
import torch
from numpy.typing import NDArray
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModule, RLModuleSpec
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from baselines.arguments import json_object, nonnegative_int, positive_int
from baselines.policy import Actions, Observations
from flowcov_env import parallel_env
from training.envs import scenario_to_data
from training.policies import interface_overrides

__all__ = [
    "ENV_NAME",
    "POLICY_ID",
    "DEFAULT_ENV_KWARGS",
    "DEFAULT_TRAINING",
    "FlowCoverageRLlibEnv",
    "CentralisedCriticModule",
    "make_env",
    "build_config",
    "train",
    "latest_checkpoint",
    "RLlibPolicy",
    "load_policy",
    "main",
]

#: The name the env is registered under, and the one module every vessel maps to.
ENV_NAME = "flowcov"
POLICY_ID = "shared"
#: The environment variable :data:`load_policy` reads the checkpoint (or run folder) from.
CHECKPOINT_VARIABLE = "FLOWCOV_RLLIB_CHECKPOINT"

#: ScenarioConfig overrides of the training env (the SB3 recipes' ``env_kwargs``: training/hyperparams/ppo.yml).
DEFAULT_ENV_KWARGS: dict[str, Any] = {
    "action_mode": "waypoint",
    "grid_cells": 32,
    "boundary_penalty_shape": "saturating",
}

#: ``PPOConfig.training`` arguments (the SB3 recipe's where both have them). RLlib clips the squared value
#: error at ``vf_clip_param``: the returns here are not normalised (~-10 per vessel), so its default of 10
#: would zero the value gradient of most samples early on.
DEFAULT_TRAINING: dict[str, Any] = {
    "train_batch_size_per_learner": 1280,  # env steps: 32 episodes of 40 waypoint decisions, 10 240 agent-steps
    "minibatch_size": 1280,  # agent-steps (RLlib refuses more than train_batch_size_per_learner)
    "num_epochs": 5,
    "lr": 3e-4,
    "gamma": 0.95,
    "lambda_": 0.95,
    "clip_param": 0.2,
    "vf_loss_coeff": 0.5,
    "vf_clip_param": 1000.0,
    "entropy_coeff": 0.0,
    "grad_clip": 0.5,
    "use_kl_loss": False,
}
DEFAULT_HIDDEN = (256, 256)

#: Options a ``--restore`` takes from the run's ``config.json`` (giving them again is refused).
RUN_OPTIONS = ("scenario", "env_kwargs", "training", "hidden", "seed", "centralised_critic", "num_envs_per_env_runner")


# ------------------------------------------------------------------------------------------------ the env
class FlowCoverageRLlibEnv(ParallelPettingZooEnv):
    """``parallel_env(scenario, **env_kwargs)`` as an RLlib ``MultiAgentEnv`` (``ParallelPettingZooEnv``).

    With ``centralised_critic`` every vessel observes ``{"obs": its row, "state": env.state()}``; the wrapper's
    own ``render()`` works as it is (the env accepts the mode it passes).
    """

    def __init__(self, env_config: Mapping[str, Any] | None = None) -> None:
        env_config = dict(env_config or {})
        self.centralised_critic = bool(env_config.get("centralised_critic", False))
        env = parallel_env(scenario=env_config.get("scenario", "default"), **dict(env_config.get("env_kwargs") or {}))
        super().__init__(env)
        if self.centralised_critic:
            spaces = {
                agent: gym.spaces.Dict({"obs": env.observation_space(agent), "state": env.state_space})
                for agent in self.possible_agents
            }
            self.observation_space = gym.spaces.Dict(spaces)

    def _observe(self, observations: dict[str, Any]) -> dict[str, Any]:
        if not self.centralised_critic or not observations:
            return observations
        state = self.par_env.state()
        return {agent: {"obs": obs, "state": state} for agent, obs in observations.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        observations, infos = super().reset(seed=seed, options=options)
        return self._observe(observations), infos

    def step(self, action_dict: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        observations, rewards, terminateds, truncateds, infos = super().step(action_dict)
        return self._observe(observations), rewards, terminateds, truncateds, infos


def make_env(env_config: Mapping[str, Any]) -> FlowCoverageRLlibEnv:
    """The env creator registered as :data:`ENV_NAME` (``env_config``: scenario, env_kwargs, centralised_critic)."""
    return FlowCoverageRLlibEnv(env_config)


# ---------------------------------------------------------------------------------- centralised critic
def _mlp(sizes: Sequence[int], activation: type[torch.nn.Module] = torch.nn.Tanh) -> torch.nn.Sequential:
    layers: list[torch.nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(torch.nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(activation())
    return torch.nn.Sequential(*layers)


class CentralisedCriticModule(TorchRLModule, ValueFunctionAPI):
    """PPO actor on the vessel's own observation, critic on ``[state(), own observation]``.

    The observation space is ``Dict(obs=Box, state=Box)``; the actor also takes a plain observation batch
    (how the evaluation runs it: no state needed). ``model_config``: ``fcnet_hiddens`` (both networks),
    ``log_std_init`` (a state-independent log standard deviation, default -0.5).
    """

    def setup(self) -> None:
        obs_space, state_space = self.observation_space["obs"], self.observation_space["state"]
        hidden = list(self.model_config.get("fcnet_hiddens", DEFAULT_HIDDEN))
        n_actions = int(np.prod(self.action_space.shape))
        self.pi = _mlp([int(np.prod(obs_space.shape)), *hidden, n_actions])
        self.log_std = torch.nn.Parameter(torch.full((n_actions,), float(self.model_config.get("log_std_init", -0.5))))
        if not self.inference_only:
            self.vf = _mlp([int(np.prod(state_space.shape)) + int(np.prod(obs_space.shape)), *hidden, 1])
        self.action_dist_cls = TorchDiagGaussian

    @staticmethod
    def _own(observations: Any) -> torch.Tensor:
        return observations["obs"] if isinstance(observations, Mapping) else observations

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        mean = self.pi(self._own(batch[Columns.OBS]))
        return {Columns.ACTION_DIST_INPUTS: torch.cat([mean, self.log_std.expand_as(mean)], dim=-1)}

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        observations = batch[Columns.OBS]
        return self.vf(torch.cat([observations["state"], observations["obs"]], dim=-1)).squeeze(-1)

    def get_non_inference_attributes(self) -> list[str]:
        return ["vf"]


# ------------------------------------------------------------------------------------------- the config
#: Result key (under ``env_runners``) of the wall-clock time at which the last ``sample()`` call ended.
SAMPLE_END_KEY = "flowcov_sample_end_time"


def _record_sample_end(*, metrics_logger: Any = None, **kwargs: Any) -> None:
    """``on_sample_end``: the time the runner's ``sample()`` returned (the max over runners and calls is when
    the iteration's sampling phase ended; :func:`train` turns it into sampling env-steps/s).
    """
    if metrics_logger is not None:
        metrics_logger.log_value(SAMPLE_END_KEY, time.time(), reduce="max")


def _map_to_shared(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    """``policy_mapping_fn``: every vessel acts with the one shared module."""
    return POLICY_ID


def build_config(
    scenario: str = "default",
    env_kwargs: Mapping[str, Any] | None = None,
    training: Mapping[str, Any] | None = None,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    seed: int = 0,
    num_env_runners: int = 0,
    num_envs_per_env_runner: int = 1,
    centralised_critic: bool = False,
) -> PPOConfig:
    """The multi-agent ``PPOConfig`` (new API stack) of a run; registers the env.

    Args:
        scenario, env_kwargs: the training env (``env_kwargs`` on top of :data:`DEFAULT_ENV_KWARGS`).
        training: ``PPOConfig.training`` arguments on top of :data:`DEFAULT_TRAINING`.
        hidden: hidden layer sizes of the actor and of the critic (separate networks, tanh).
        seed: seeds the learner and the env runners' first resets (runner i: its own offset).
        num_env_runners: remote sampling actors (0: sample in the driver).
        num_envs_per_env_runner: env copies each runner steps (gymnasium's sync vectorisation).
        centralised_critic: the critic also reads ``state()`` (:class:`CentralisedCriticModule`).
    """
    register_env(ENV_NAME, make_env)
    env_config = {
        "scenario": scenario,
        "env_kwargs": {**DEFAULT_ENV_KWARGS, **dict(env_kwargs or {})},
        "centralised_critic": centralised_critic,
    }
    if centralised_critic:
        module = RLModuleSpec(
            module_class=CentralisedCriticModule, model_config={"fcnet_hiddens": list(hidden), "log_std_init": -0.5}
        )
    else:
        module = RLModuleSpec(model_config={"fcnet_hiddens": list(hidden), "fcnet_activation": "tanh"})
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=_map_to_shared)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY_ID: module}))
        .training(**{**DEFAULT_TRAINING, **dict(training or {})})
        .callbacks(on_sample_end=_record_sample_end)
        .debugging(seed=seed)
    )


# ---------------------------------------------------------------------------------------- run folder
def _jsonable(value: Any) -> Any:
    """Anything ``json.dumps`` cannot write (classes, functions, specs) as its ``repr``."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    return repr(value)


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _versions() -> dict[str, str]:
    import pettingzoo

    return {
        "python": platform.python_version(),
        "ray": ray.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "pettingzoo": pettingzoo.__version__,
        "numpy": np.__version__,
    }


def _checkpoint_iteration(path: Path) -> int:
    match = re.fullmatch(r"iter_(\d+)", path.name)
    return int(match.group(1)) if match else -1


def latest_checkpoint(path: str | Path) -> Path:
    """``path`` if it is a checkpoint, else the newest ``checkpoints/iter_<n>`` of the run folder ``path``.

    Raises:
        FileNotFoundError: neither a checkpoint nor a run folder with one.
    """
    path = Path(path)
    if (path / "rllib_checkpoint.json").exists():
        return path
    found = [p for p in (path / "checkpoints").glob("iter_*") if (p / "rllib_checkpoint.json").exists()]
    if not found:
        raise FileNotFoundError(f"{path}: not an RLlib checkpoint, nor a run folder with checkpoints/iter_<n>/")
    return max(found, key=_checkpoint_iteration)


def _run_folder(checkpoint: Path) -> Path:
    """The run folder a checkpoint ``<run>/checkpoints/iter_<n>`` belongs to."""
    return checkpoint.parent.parent


def _save(algo: Algorithm, out: Path) -> Path:
    """``algo.save`` into ``out/checkpoints/iter_<n>`` through a temporary folder (a kill leaves old or new)."""
    final = out / "checkpoints" / f"iter_{algo.iteration:06d}"
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save(str(tmp))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    return final


def _env_runner_nodes(algo: Algorithm) -> list[str]:
    """The Ray node id of every remote env runner (the driver's node when sampling locally)."""
    if algo.env_runner_group.num_remote_env_runners() == 0:
        return [ray.get_runtime_context().get_node_id()]
    return list(
        algo.env_runner_group.foreach_env_runner(
            lambda runner: ray.get_runtime_context().get_node_id(), local_env_runner=False
        )
    )


PROGRESS_COLUMNS = (
    "iteration",
    "env_steps_sampled",
    "env_steps_lifetime",
    "time_s",
    "env_steps_per_s",
    "sampling_env_steps_per_s",
    "episode_return_mean",
    "episode_return_mean_per_vessel",
    "episodes",
)


def _progress_row(result: Mapping[str, Any], started: float, n_vessels: int) -> dict[str, Any]:
    """One ``progress.csv`` row from ``algo.train()``'s result (env steps counted by RLlib); ``started`` is
    the wall-clock time ``train()`` was called at.

    ``env_steps_per_s`` divides by the iteration's time (sampling and learning), ``sampling_env_steps_per_s``
    by the sampling phase's, from ``started`` to the end of the last ``sample()`` call of any runner (RLlib's
    own ``env_runner_sampling_timer`` is an exponential average over iterations; across machines this assumes
    synchronised clocks).
    """
    runners = result.get("env_runners", {})
    lifetime = float(result.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime", 0)))
    sampled = float(runners.get("num_env_steps_sampled", 0))
    seconds = float(result["time_this_iter_s"])
    sampling = float(runners.get(SAMPLE_END_KEY, float("nan"))) - started
    ret = float(runners.get("episode_return_mean", float("nan")))
    return {
        "iteration": int(result["training_iteration"]),
        "env_steps_sampled": int(sampled),
        "env_steps_lifetime": int(lifetime),
        "time_s": round(seconds, 4),
        "env_steps_per_s": round(sampled / seconds, 2) if seconds > 0 else float("nan"),
        "sampling_env_steps_per_s": round(sampled / sampling, 2) if sampling > 0 else float("nan"),
        "episode_return_mean": ret,
        "episode_return_mean_per_vessel": ret / n_vessels,
        "episodes": int(runners.get("num_episodes", 0)),
    }


def train(
    config: PPOConfig,
    iterations: int,
    out: str | Path,
    checkpoint_every: int = 10,
    restore: str | Path | None = None,
    run_info: Mapping[str, Any] | None = None,
    verbose: bool = True,
) -> Path:
    """Train ``config`` up to ``iterations`` (in all, counting a restored run's) into the run folder ``out``.

    Ray must be initialised. Writes ``config.json`` first, a row of ``progress.csv`` and a line on stdout per
    iteration, a checkpoint every ``checkpoint_every`` iterations and at the end; returns the last checkpoint.
    """
    out = Path(out)
    algo = config.build_algo()
    try:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        if restore is not None:
            algo.restore_from_path(str(Path(restore).resolve()))
        env_config = config.env_config
        probe = parallel_env(scenario=env_config["scenario"], **env_config["env_kwargs"])
        n_vessels = len(probe.possible_agents)
        nodes = _env_runner_nodes(algo)
        sessions = []
        if (out / "config.json").exists():
            sessions = json.loads((out / "config.json").read_text(encoding="utf-8")).get("sessions", [])
        sessions.append(
            {
                "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
                "argv": sys.argv[1:],
                "restored_from": str(restore) if restore else None,
                "env_runner_nodes": dict(Counter(nodes)),
                "cluster_cpus": ray.cluster_resources().get("CPU"),
                "ray_nodes": sum(1 for node in ray.nodes() if node.get("Alive")),
            }
        )
        _write_json(
            out / "config.json",
            {
                "run": dict(run_info or {}),
                "env_config": scenario_to_data(probe.config),
                "versions": _versions(),
                "sessions": sessions,
                "api_stack": "new (RLModule + Learner, EnvRunner + ConnectorV2)",
                "rllib_config": config.to_dict(),
            },
        )
        probe.close()
        if verbose:
            where = ", ".join(f"{count} on node {node[:8]}" for node, count in Counter(nodes).items())
            print(f"env runners: {where}; checkpoints in {out / 'checkpoints'}", flush=True)
        progress = out / "progress.csv"
        new_file = not progress.exists()
        last = None
        with open(progress, "a", newline="", encoding="utf-8") as stream:
            writer = csv.DictWriter(stream, PROGRESS_COLUMNS)
            if new_file:
                writer.writeheader()
            while algo.iteration < iterations:
                started = time.time()
                row = _progress_row(algo.train(), started, n_vessels)
                writer.writerow(row)
                stream.flush()
                if verbose:
                    print(
                        f"iter {row['iteration']:4d} | env steps {row['env_steps_lifetime']:8d} "
                        f"(+{row['env_steps_sampled']}) | {row['env_steps_per_s']:8.1f} env-steps/s "
                        f"({row['sampling_env_steps_per_s']:.1f} while sampling) | "
                        f"return mean {row['episode_return_mean']:9.3f} "
                        f"({row['episode_return_mean_per_vessel']:.3f} per vessel) | {row['time_s']:.1f} s",
                        flush=True,
                    )
                if algo.iteration % checkpoint_every == 0:
                    last = _save(algo, out)
        if last is None or _checkpoint_iteration(last) != algo.iteration:
            last = _save(algo, out)
        if verbose:
            print(f"checkpoint: {last}", flush=True)
        return last
    finally:
        algo.stop()


# --------------------------------------------------------------------------------- the policy adaptor
_INFORMATION = "own state, current and density measured at the vessel, neighbours' positions (the env observation)"


class RLlibPolicy:
    """The shared module of an RLlib checkpoint as a :class:`baselines.policy.Policy`.

    Each vessel's action comes from its own observation row (one batched forward pass for the fleet); the
    mean action when ``deterministic``, else a sample seeded by ``reset(seed)``. ``env_overrides`` is the
    training env's action and observation interface (:data:`training.policies.INTERFACE_KEYS`).
    """

    def __init__(
        self,
        module: RLModule,
        name: str = "rllib",
        env_config: Mapping[str, Any] | None = None,
        deterministic: bool = True,
    ) -> None:
        self.module = module.eval()
        self.name = name
        self.env_config = dict(env_config or {})
        self.deterministic = deterministic
        self.information = _INFORMATION
        if self.env_config.get("action_mode") == "waypoint":
            hold = (self.env_config.get("waypoint") or {}).get("hold")
            self.information += f"; waypoint actions held {hold:g} s (the env's line-of-sight guidance)"
        self._generator = torch.Generator().manual_seed(0)
        self.checkpoint: Path | None = None

    @classmethod
    def load(cls, path: str | Path, name: str | None = None, deterministic: bool = True) -> RLlibPolicy:
        """The policy of a run folder (its newest checkpoint) or of one checkpoint written by :func:`train`."""
        checkpoint = latest_checkpoint(path)
        module = RLModule.from_checkpoint(checkpoint / "learner_group" / "learner" / "rl_module" / POLICY_ID)
        config_file = _run_folder(checkpoint) / "config.json"
        env_config = json.loads(config_file.read_text(encoding="utf-8"))["env_config"] if config_file.exists() else {}
        policy = cls(module, name or f"rllib {_run_folder(checkpoint).name}", env_config, deterministic)
        policy.checkpoint = checkpoint
        return policy

    @property
    def env_overrides(self) -> dict[str, Any]:
        """The training env's values of the interface keys (to apply to an evaluation scenario)."""
        return interface_overrides(self.env_config)

    def make_env(self, scenario: str = "default", **kwargs: Any) -> Any:
        """``parallel_env(scenario, **kwargs)`` with this policy's :attr:`env_overrides` on top."""
        return parallel_env(scenario=scenario, **{**kwargs, **self.env_overrides})

    def reset(self, seed: int | None = None) -> None:
        """Seeds the sampling (when not deterministic); the network keeps no state between steps."""
        if seed is not None:
            self._generator.manual_seed(int(seed))

    def actions(self, batch: NDArray[np.float32]) -> NDArray[np.float32]:
        """(n, obs_dim) observation rows → (n, 2) actions in [-1, 1]."""
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: torch.as_tensor(batch, dtype=torch.float32)})
            mean, log_std = out[Columns.ACTION_DIST_INPUTS].chunk(2, dim=-1)
            if self.deterministic:
                action = mean
            else:
                action = mean + log_std.exp() * torch.randn(mean.shape, generator=self._generator)
        return np.clip(action.numpy().astype(np.float32), -1.0, 1.0)

    def act(self, observations: Observations) -> Actions:
        """Every agent's action from its own observation, in one batched forward pass."""
        agents = list(observations)
        if not agents:
            return {}
        actions = self.actions(np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents]))
        return {agent: actions[i] for i, agent in enumerate(agents)}


class _CheckpointLoader:
    """``load_policy``: the policy factory of ``--policy NAME=training.rllib_train:load_policy``.

    Reads the checkpoint (or run folder) from ``$FLOWCOV_RLLIB_CHECKPOINT``, loads it once, and returns the
    same :class:`RLlibPolicy` for every episode's env; ``env_overrides`` is the checkpoint's interface.
    """

    is_policy_factory = True

    def __init__(self) -> None:
        self._policies: dict[str, RLlibPolicy] = {}

    def policy(self, path: str | Path | None = None) -> RLlibPolicy:
        """The (cached) policy of ``path``, by default ``$FLOWCOV_RLLIB_CHECKPOINT``."""
        if path is None:
            path = os.environ.get(CHECKPOINT_VARIABLE)
            if not path:
                raise RuntimeError(f"set {CHECKPOINT_VARIABLE} to an RLlib run folder or checkpoint")
        key = str(Path(path).resolve())
        if key not in self._policies:
            self._policies[key] = RLlibPolicy.load(path, name="rllib")
        return self._policies[key]

    @property
    def env_overrides(self) -> dict[str, Any]:
        return self.policy().env_overrides

    def __call__(self, env: Any = None) -> RLlibPolicy:
        return self.policy()


#: ``--policy rllib=training.rllib_train:load_policy`` with ``FLOWCOV_RLLIB_CHECKPOINT`` set.
load_policy = _CheckpointLoader()


# ---------------------------------------------------------------------------------------------- the CLI
def _hidden(text: str) -> list[int]:
    try:
        sizes = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated layer sizes, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"layer sizes must be ≥ 1, got {text!r}")
    return sizes


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m training.rllib_train", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default=None, help="a flowcov_env preset (default: default)")
    parser.add_argument("--iterations", type=positive_int, default=10, help="training iterations in all (default 10)")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default runs/rllib/<scenario>_<seed>)")
    parser.add_argument("--seed", type=nonnegative_int, default=None, help="seed (default 0)")
    parser.add_argument(
        "--num-env-runners", type=nonnegative_int, default=0, help="remote sampling actors (default 0: in the driver)"
    )
    parser.add_argument(
        "--num-envs-per-env-runner", type=positive_int, default=None, help="env copies per runner (default 1)"
    )
    parser.add_argument(
        "--address",
        default=None,
        help="connect to a running Ray cluster (e.g. auto, 127.0.0.1:6380) instead of a local one",
    )
    parser.add_argument("--num-cpus", type=positive_int, default=None, help="CPUs of the local Ray (default: all)")
    parser.add_argument(
        "--checkpoint-every", type=positive_int, default=10, help="iterations between checkpoints (default 10)"
    )
    parser.add_argument("--restore", type=Path, default=None, help="a run folder (newest checkpoint) or a checkpoint")
    parser.add_argument("--env-kwargs", type=json_object, default=None, help="JSON ScenarioConfig overrides")
    parser.add_argument(
        "--training", type=json_object, default=None, help="JSON PPOConfig.training arguments, e.g. '{\"lr\": 1e-4}'"
    )
    parser.add_argument("--hidden", type=_hidden, default=None, help="hidden layers, e.g. 64,64 (default 256,256)")
    parser.add_argument(
        "--centralised-critic", action="store_true", default=None, help="the critic also reads the env's state()"
    )
    parser.add_argument("--quiet", action="store_true", help="no line per iteration")
    return parser


def main(argv: list[str] | None = None) -> int:
    """The CLI (see the module docstring); returns 0."""
    parser = build_parser()
    args = parser.parse_args(argv)
    given = {name: getattr(args, name) for name in RUN_OPTIONS if getattr(args, name) is not None}
    restore = None
    if args.restore is not None:
        if given:
            parser.error(f"--restore takes the run's settings from its config.json; drop {sorted(given)}")
        try:
            restore = latest_checkpoint(args.restore)
        except FileNotFoundError as error:
            parser.error(f"--restore: {error}")
        config_file = _run_folder(restore) / "config.json"
        if not config_file.exists():
            parser.error(f"--restore: {config_file} not found (a checkpoint of a run folder written by this script)")
        run = json.loads(config_file.read_text(encoding="utf-8"))["run"]
        out = args.out or _run_folder(restore)
    else:
        from flowcov_env import SCENARIOS

        run = {
            "scenario": "default",
            "env_kwargs": {},
            "training": {},
            "hidden": list(DEFAULT_HIDDEN),
            "seed": 0,
            "centralised_critic": False,
            "num_envs_per_env_runner": 1,
            **given,
        }
        if run["scenario"] not in SCENARIOS:
            parser.error(f"unknown scenario {run['scenario']!r}; known: {sorted(SCENARIOS)}")
        try:
            parallel_env(scenario=run["scenario"], **{**DEFAULT_ENV_KWARGS, **run["env_kwargs"]}).close()
        except (TypeError, ValueError) as error:
            parser.error(f"--env-kwargs: {error}")
        out = args.out or Path("runs") / "rllib" / f"{run['scenario']}_{run['seed']}"
        if (out / "checkpoints").exists() and any((out / "checkpoints").iterdir()):
            parser.error(f"{out} already holds checkpoints: pass --restore {out} to continue it, or another --out")
    try:
        config = build_config(
            run["scenario"],
            run["env_kwargs"],
            run["training"],
            run["hidden"],
            run["seed"],
            args.num_env_runners,
            run["num_envs_per_env_runner"],
            run["centralised_critic"],
        )
        config.validate()
    except (TypeError, ValueError) as error:
        parser.error(f"--training: {error}")
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False)
    try:
        train(config, args.iterations, out, args.checkpoint_every, restore, run, verbose=not args.quiet)
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
