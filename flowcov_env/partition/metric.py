"""Travel cost from a vessel to a point: Euclidean, or the flow-warped c′ = U·T of docs/model.md §4, (8).

A vessel at p that heads straight for q at through-water speed U while a uniform current drifts it by
D(T) = ∫_t^{t+T} w dτ arrives when ‖(q − p) − D(T)‖ = U·T. For a constant w this is the quadratic
(U² − ‖w‖²)T² + 2(d·w)T − ‖d‖² = 0 with d = q − p, solved in closed form; for a time-varying w the mean
current over the trip, w̄ = D(T)/T, depends on T and the fixed point T ← T(d, D(T)/T) is iterated from the
current frozen at t. Points a vessel cannot reach (U ≤ ‖w‖ against the flow) cost +inf.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from flowcov_env.currents import CurrentField

FloatArray = NDArray[np.float64]
MetricName = Literal["euclidean", "warped"]

__all__ = ["MetricConfig", "travel_time", "warped_travel_time", "travel_cost"]


@dataclass(frozen=True)
class MetricConfig:
    """Which travel cost partitions Q.

    Attributes:
        kind: ``"euclidean"`` (f = ‖q − p‖², (5)) or ``"warped"`` (f = c′², c′ = U·T, (8)–(10)).
        speed: U, the through-water speed the metric assumes, m/s (> 0; must beat the current).
        fixed_point_iterations: refinements of T with the mean current over the trip; 0 freezes w at t.
    """

    kind: MetricName = "euclidean"
    speed: float = 1.0
    fixed_point_iterations: int = 3

    def __post_init__(self) -> None:
        if self.kind not in ("euclidean", "warped"):
            raise ValueError(f"MetricConfig.kind must be 'euclidean' or 'warped', got {self.kind!r}")
        if not (np.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"MetricConfig.speed must be a positive number of m/s, got {self.speed}")
        if not 0 <= self.fixed_point_iterations <= 50:
            raise ValueError(
                f"MetricConfig.fixed_point_iterations must be in [0, 50], got {self.fixed_point_iterations}"
            )


def travel_time(offset: FloatArray, current: FloatArray, speed: float) -> FloatArray:
    """Straight-line travel time T (s) over ``offset`` d = q − p (..., 2) m in a constant ``current`` (..., 2).

    The positive root of (U² − ‖w‖²)T² + 2(d·w)T − ‖d‖² = 0 in the cancellation-free form
    T = ‖d‖² / (d·w + √((d·w)² + (U² − ‖w‖²)‖d‖²)), which is also the earliest arrival when
    U ≤ ‖w‖; +inf where no positive root exists.
    """
    dd = np.einsum("...k,...k->...", offset, offset)
    dw = np.einsum("...k,...k->...", offset, current)
    ww = np.einsum("...k,...k->...", current, current)
    disc = dw * dw + (speed * speed - ww) * dd
    root = np.sqrt(np.maximum(disc, 0.0))
    denominator = dw + root
    reachable = (disc >= 0.0) & (denominator > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        times = np.where(reachable, dd / np.where(reachable, denominator, 1.0), np.inf)
    return np.where(dd == 0.0, 0.0, times)


def warped_travel_time(
    offset: FloatArray,
    current: CurrentField,
    current_state: FloatArray,
    t: float | FloatArray,
    speed: float,
    iterations: int,
) -> FloatArray:
    """T solving ‖d − D(T)‖ = U·T for a uniform time-varying current, by the fixed point of docs/model.md §4.

    ``offset`` is (*batch, ..., 2) with the current's batch shape leading; returns (*batch, ...) s.
    """
    w_now = current.uniform_velocity(current_state, t)
    w_now = w_now.reshape(w_now.shape[:-1] + (1,) * (offset.ndim - w_now.ndim) + (2,))
    times = travel_time(offset, w_now, speed)
    for _ in range(iterations):
        finite = np.isfinite(times) & (times > 0.0)
        safe_times = np.where(finite, times, 1.0)
        mean_current = np.where(
            finite[..., None], current.displacement(current_state, t, safe_times) / safe_times[..., None], w_now
        )
        times = travel_time(offset, mean_current, speed)
    return times


def travel_cost(
    positions: FloatArray,
    points: FloatArray,
    metric: MetricConfig,
    current: CurrentField,
    current_state: FloatArray,
    t: float | FloatArray,
) -> FloatArray:
    """f(p_i, q) for every vessel and grid point: (*batch, n, C) from positions (*batch, n, 2), points (C, 2).

    Euclidean: ‖q − p‖² (m²). Warped: c′² = (U·T)² (m²), +inf where unreachable.
    """
    offset = points[None, :, :] - positions[..., :, None, :]
    if metric.kind == "euclidean":
        return np.einsum("...k,...k->...", offset, offset)
    times = warped_travel_time(offset, current, current_state, t, metric.speed, metric.fixed_point_iterations)
    return (metric.speed * times) ** 2
