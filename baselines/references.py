"""H_CVT(t): the static optimum of a scenario's density and metric at given times, for the evaluation.

The metric at time t is the env's: the scenario's current with its time course for a deterministic
current (it carries no state), and, for a stochastic current (a state drawn by the env), the current
measured at t held constant, which is exactly what the env's metric does with a Gauss–Markov current
(it freezes w at its present value). References are computed by :func:`baselines.lloyd.best_cvt`
(random restarts plus warm starts) and refined on H itself (H*, the cost minimum near the best CVT; equal to
H_CVT for the Euclidean metric): by :func:`baselines.lloyd.refine_cost` for the warped metric, by
:func:`baselines.lloyd.refine_reach` for the travel-time metric (kind ``"reach"``, whose centroids are as
heuristic a target as the warped ones). The travel-time metric depends on the time through the current unless
the current is steady (:attr:`~flowcov_env.currents.CurrentField.is_steady`), so H_CVT(t) is computed at each
sample time then.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from baselines.lloyd import best_cvt, refine_cost, refine_reach
from flowcov_env.currents import ConstantCurrent, CurrentField
from flowcov_env.partition import Grid
from flowcov_env.scenarios import ScenarioConfig

FloatArray = NDArray[np.float64]

__all__ = ["ReferenceTask", "ReferenceResult", "reference_task", "solve_reference"]


@dataclass(frozen=True)
class ReferenceTask:
    """One H_CVT to compute: density, metric, current and time (hashable by ``key``)."""

    key: str
    density: FloatArray
    grid: Grid
    n_vessels: int
    config: ScenarioConfig
    current: CurrentField
    current_state: FloatArray
    t: float


@dataclass(frozen=True)
class ReferenceResult:
    """H_CVT (best centroidal configuration), H* (refined on H) and their positions."""

    key: str
    t: float
    cost: float
    refined_cost: float
    positions: FloatArray
    restart_costs: FloatArray


def reference_task(
    config: ScenarioConfig, grid: Grid, density: FloatArray, measured_current: FloatArray, t: float
) -> ReferenceTask:
    """The task for the scenario's metric at time ``t`` with the current measured then (m/s)."""
    current: CurrentField = config.current
    state = np.zeros((0,))
    if config.current.state_size > 0:  # stochastic: freeze the measured w
        current = ConstantCurrent(velocity_xy=(float(measured_current[0]), float(measured_current[1])))
    kind = config.metric.kind
    # the metric changes with t: the warped one unless w is constant, the travel time unless the flow is steady
    time_matters = (kind == "warped" and not isinstance(current, ConstantCurrent)) or (
        kind == "reach" and not current.is_steady
    )
    digest = hashlib.sha1()
    digest.update(np.ascontiguousarray(density).tobytes())
    digest.update(repr((config.metric, grid, config.n_vessels)).encode())
    if kind in ("warped", "reach"):
        digest.update(repr(current).encode())
    if time_matters:
        digest.update(repr(round(float(t), 6)).encode())
    return ReferenceTask(
        digest.hexdigest()[:16],
        density,
        grid,
        config.n_vessels,
        config,
        current,
        state,
        float(t) if time_matters else 0.0,
    )


def solve_reference(
    task: ReferenceTask,
    restarts: int,
    iterations: int,
    warm_starts: FloatArray | None = None,
    seed: int = 0,
    refine: bool = True,
) -> ReferenceResult:
    """best_cvt with ``restarts`` random and the given warm starts, then H* from the best: ``refine_cost`` (warped)
    or ``refine_reach`` (travel time), never above H_CVT; H* = H_CVT for the Euclidean metric or ``refine=False``.
    """
    metric = task.config.metric
    speed_bound = task.current.max_speed(2.0 * task.config.episode_duration + task.t)  # the env's bound
    result = best_cvt(
        task.density,
        task.grid,
        task.n_vessels,
        metric,
        task.current,
        task.current_state,
        task.t,
        restarts=restarts,
        iterations=iterations,
        seed=seed,
        initial=warm_starts,
        batch_size=16,
        speed_bound=speed_bound,
    )
    refined = result.cost
    if refine and metric.kind == "warped":
        _, refined = refine_cost(
            result.positions, task.density, task.grid, metric, task.current, task.current_state, task.t
        )
        refined = min(refined, result.cost)
    elif refine and metric.kind == "reach":
        _, refined = refine_reach(
            result.positions, task.density, task.grid, metric, task.current, task.current_state, task.t
        )
        refined = min(refined, result.cost)
    return ReferenceResult(task.key, task.t, result.cost, float(refined), result.positions, result.restart_costs)
