"""Running one episode of one policy and recording what the evaluation needs (the evaluation's worker).

:func:`run_episode` is a pure function of its arguments (scenario, overrides, policy name, seed), so
episodes can run in worker processes; it returns an :class:`EpisodeRecord` of plain arrays.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from baselines.adaptive_coverage import AdaptiveCoveragePolicy, CoverageController, EstimatedCentroids
from baselines.backstepping import theta_of
from baselines.lloyd import ClairvoyantLloydPolicy, EstimatedLloydPolicy
from baselines.policy import Policy, RandomPolicy, ZeroThrustPolicy
from flowcov_env import FlowCoverageEnv, SimulationError

FloatArray = NDArray[np.float64]

__all__ = ["POLICY_FACTORIES", "PolicySource", "EpisodeRecord", "run_episode", "make_env", "single_blas_thread"]

#: Policy name → factory(env). The order is the table's.
POLICY_FACTORIES: dict[str, Callable[[FlowCoverageEnv], Policy]] = {
    "adaptive": AdaptiveCoveragePolicy,
    "adaptive_descent": lambda env: AdaptiveCoveragePolicy(env, target="descent"),
    "lloyd_estimate": EstimatedLloydPolicy,
    "lloyd_clairvoyant": ClairvoyantLloydPolicy,
    "drift": lambda env: ZeroThrustPolicy(),
    "random": lambda env: RandomPolicy(),
}


def single_blas_thread() -> None:
    """Limit BLAS to one thread in this process (the initializer of every worker pool here).

    The controllers' matrices are small (8 × 4096 at most), and OpenBLAS's threads spinning against the
    other workers, or anything else on the machine, made an episode up to 100× slower than one thread.
    """
    threadpool_limits(limits=1, user_api="blas")


@dataclass
class EpisodeRecord:
    """Everything recorded from one episode (arrays over decisions k = 0..T; per vessel on the last axis)."""

    scenario: str
    policy: str
    information: str
    seed: int
    times: FloatArray  # (T+1,) s
    cost: FloatArray  # (T+1,) H
    current: FloatArray  # (T+1, 2) w at the decision times, m/s
    final_positions: FloatArray  # (n, 2)
    effort: FloatArray  # (n,) ∫(τ/τ_max)² dt, s
    true_distance: FloatArray  # (T+1, n) ‖p_i − C_i‖ to the true centroid, m
    heading_error: FloatArray  # (T+1, n) the policy's β (NaN if it has none)
    mass_error: FloatArray  # (T+1, n) (M̂_i − M_i)/M_i on the true cells (NaN if no estimate)
    theta_hat: FloatArray | None  # (T+1, n, 6) Θ̂ (adaptive controllers)
    theta_true: FloatArray  # (n, 6) the vessels' nominal Θ (exact when parameter_spread = 0)
    density_grid: FloatArray  # (C,) the true φ on the grid this episode
    failed: bool = False
    failure: str = ""
    wall_time: float = 0.0
    full: dict[str, Any] = field(default_factory=dict)  # figure seed only: tracks, inputs, snapshots, ...


def make_env(scenario: str, overrides: dict[str, Any]) -> FlowCoverageEnv:
    """The env of a scenario with the evaluation's overrides (``on_numerical_failure="truncate"``)."""
    return FlowCoverageEnv(scenario=scenario, **{"on_numerical_failure": "truncate", **overrides})


def _estimated_masses(policy: Any, env: FlowCoverageEnv, labels: NDArray[np.int64]) -> FloatArray | None:
    """M̂_i = ∫_{W_i} φ̂_i on the true cells W_i, or None for a policy without an estimate."""
    if not isinstance(policy, CoverageController) or not isinstance(policy.source, EstimatedCentroids):
        return None
    density = policy.source.estimated_density()  # (n, C)
    n = density.shape[0]
    own = labels[None, :] == np.arange(n)[:, None]
    return np.sum(np.where(own, density, 0.0), axis=-1) * env.grid.cell_area


#: What an episode runs: a baseline's name (:data:`POLICY_FACTORIES`), or a factory ``env → policy``.
PolicySource = str | Callable[[FlowCoverageEnv], Policy]


def run_episode(
    scenario: str,
    overrides: dict[str, Any],
    policy_name: PolicySource,
    seed: int,
    full: bool = False,
    frame_every: int = 0,
    label: str | None = None,
) -> EpisodeRecord:
    """One seeded episode; ``full`` also keeps the per-step detail for the figures (and snapshots every
    ``frame_every`` steps for the animation).

    ``policy_name`` is a baseline's name or a factory that makes the policy for the episode's env (any
    :class:`~baselines.policy.Policy`; :func:`baselines.scoring.as_policy` turns a plain callable into one);
    ``label`` names it in the record (default: the baseline's name, or the policy's ``name``).
    """
    started = time.perf_counter()
    env = make_env(scenario, overrides)
    factory = POLICY_FACTORIES[policy_name] if isinstance(policy_name, str) else policy_name
    policy = factory(env)
    policy_name = label or (policy_name if isinstance(policy_name, str) else getattr(policy, "name", "policy"))
    observations, _ = env.reset(seed=seed)
    policy.reset(seed)
    n = env.config.n_vessels
    centres, sigmas, _ = env.kernel_parameters
    rows: dict[str, list[Any]] = {
        k: []
        for k in (
            "time",
            "cost",
            "current",
            "distance",
            "beta",
            "mass",
            "theta",
            "tracks",
            "headings",
            "inputs",
            "target_e",
            "z",
        )
    }
    snapshots: list[dict[str, Any]] = []
    failure, failed = "", False

    def record(diagnostics: dict[str, Any]) -> None:
        stats = env.partition_statistics()
        eta, _ = env.vessel_states
        rows["time"].append(env.time)
        rows["cost"].append(float(stats.total_cost))
        rows["current"].append(env.current(np.zeros((1, 2)))[0])
        rows["distance"].append(np.linalg.norm(stats.centroids - eta[:, :2], axis=-1))
        rows["beta"].append(diagnostics.get("heading_error", np.full(n, np.nan)))
        estimated = _estimated_masses(policy, env, stats.labels)
        rows["mass"].append(
            np.full(n, np.nan) if estimated is None else (estimated - stats.masses) / np.maximum(stats.masses, 1e-300)
        )
        rows["theta"].append(diagnostics.get("theta_hat"))
        if full:
            rows["tracks"].append(eta[:, :2].copy())
            rows["headings"].append(eta[:, 2].copy())
            rows["inputs"].append(env.last_inputs)
            rows["target_e"].append(diagnostics.get("distance", np.full(n, np.nan)))
            rows["z"].append(diagnostics.get("z", np.full((n, 2), np.nan)))
            k = len(rows["time"]) - 1
            if frame_every and (k % frame_every == 0 or not env.agents):
                snapshots.append(
                    {
                        "time": env.time,
                        "positions": eta[:, :2].copy(),
                        "headings": eta[:, 2].copy(),
                        "labels": stats.labels.copy(),
                        "centroids": stats.centroids.copy(),
                        "current": rows["current"][-1].copy(),
                        "cost": rows["cost"][-1],
                        "tracks_upto": k,
                    }
                )

    diagnostics: dict[str, Any] = {}
    record(diagnostics)
    first_labels = env.partition_statistics().labels.copy()
    while env.agents:
        try:
            actions = policy.act(observations)
            observations, _, _, _, infos = env.step(actions)
        except (SimulationError, FloatingPointError, np.linalg.LinAlgError) as error:
            failed, failure = True, f"{type(error).__name__}: {error}"
            break
        diagnostics = getattr(policy, "diagnostics", {})
        if any(info.get("numerical_failure") for info in infos.values()):
            failed, failure = True, next(i.get("failure_message", "") for i in infos.values())
            break
        record(diagnostics)

    theta_rows = rows["theta"]
    theta = None
    if any(t is not None for t in theta_rows):
        theta = np.stack([np.full((n, 6), np.nan) if t is None else t for t in theta_rows])
    result = EpisodeRecord(
        scenario=scenario,
        policy=policy_name,
        information=policy.information,
        seed=seed,
        times=np.asarray(rows["time"]),
        cost=np.asarray(rows["cost"]),
        current=np.asarray(rows["current"]),
        final_positions=env.vessel_states[0][:, :2],
        effort=env.control_effort,
        true_distance=np.asarray(rows["distance"]),
        heading_error=np.asarray(rows["beta"], dtype=np.float64),
        mass_error=np.asarray(rows["mass"]),
        theta_hat=theta,
        theta_true=theta_of(np.broadcast_to(env.config.vessel.coefficients, (n, 6))),
        density_grid=env.density_grid.copy(),
        failed=failed,
        failure=failure,
    )
    if full:
        stats = env.partition_statistics()
        extra: dict[str, Any] = {
            "tracks": np.asarray(rows["tracks"]),
            "headings": np.asarray(rows["headings"]),
            "inputs": np.asarray(rows["inputs"]),
            "target_distance": np.asarray(rows["target_e"], dtype=np.float64),
            "z": np.asarray(rows["z"], dtype=np.float64),
            "first_labels": first_labels,
            "final_labels": stats.labels.copy(),
            "final_centroids": stats.centroids.copy(),
            "density_grid": env.density_grid.copy(),
            "region": env.region,
            "grid_shape": (env.grid.cells_x, env.grid.cells_y),
            "snapshots": snapshots,
            "limits": (env.config.vessel.thrust_max, env.config.vessel.torque_max),
            "kernel_centres": np.asarray(centres),
            "kernel_sigmas": np.asarray(sigmas),
        }
        if isinstance(policy, CoverageController) and isinstance(policy.source, EstimatedCentroids):
            extra["estimated_density"] = policy.source.estimated_density()
            extra["weights"] = policy.source.estimator.weights.copy()
        result.full = extra
    result.wall_time = time.perf_counter() - started
    return result
