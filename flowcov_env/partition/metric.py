"""Travel cost from a vessel to a point: Euclidean, or the flow-warped c′ = U·T of docs/model.md §4, (8).

A vessel at p that heads straight for q at through-water speed U while a uniform current drifts it by
D(T) = ∫_t^{t+T} w dτ arrives when ‖(q − p) − D(T)‖ = U·T. For a constant w this is the quadratic
(U² − ‖w‖²)T² + 2(d·w)T − ‖d‖² = 0 with d = q − p, solved in closed form (:func:`travel_time`). For a
time-varying w there are two readings (``MetricConfig.travel_time``):

* ``"exact"``: the root of g(T) = U·T − ‖d − D(T)‖. While U beats the current, g′ ≥ U − ‖w‖ > 0, so g is
  strictly increasing from g(0) = −‖d‖ and the root is unique; :func:`exact_travel_time` brackets it and
  closes the bracket (Illinois regula falsi), the reference. The compiled path iterates the fixed point
  T ← T(d, D(T)/T) instead, as many times as its certified error bound needs to meet ``tolerance``, and
  hands a copy to the reference wherever the fixed point does not provably contract (a current that turns
  fast within a trip: there the plain fixed point may not converge at all).
* ``"frozen"``: the current held at its value w(t) when the vessel decides: the closed form at w(t).

Points a vessel cannot reach (U ≤ ‖w‖ against the flow) cost +inf.

A third kind, ``"reach"``, is not computed here: the travel-time partition through any current, uniform or
spatial (Zermelo's problem on the grid graph, :func:`flowcov_env.partition.reach.reach_partition`), configured by
the reach fields of :class:`MetricConfig` (:meth:`MetricConfig.reach_config`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from flowcov_env.currents import CurrentField, _expand_time
from flowcov_env.partition.reach import ReachConfig
from flowcov_env.validation import check_fields, require

FloatArray = NDArray[np.float64]
MetricName = Literal["euclidean", "warped", "reach"]
TravelTimeReading = Literal["exact", "frozen"]

__all__ = ["MetricConfig", "travel_time", "exact_travel_time", "warped_travel_time", "travel_cost"]

#: Least ``MetricConfig.tolerance``: ten times the compiled path's fit of the mean current (1e-10·U).
MIN_TOLERANCE = 1e-9

#: Closing iterations :func:`exact_travel_time` allows before it reports that the root was not found.
MAX_BRACKET_STEPS = 200


@dataclass(frozen=True)
class MetricConfig:
    """Which travel cost partitions Q.

    Attributes:
        kind: ``"euclidean"`` (f = ‖q − p‖², (5)), ``"warped"`` (f = c′², c′ = U·T, (8)–(10), a uniform current)
            or ``"reach"`` (f = (U·min(T, T_sat))² with T the least travel time through the flow on the grid
            graph, any current below U over Q, uniform or spatial: :mod:`flowcov_env.partition.reach`). With
            ``"reach"`` points no vessel reaches (water land cuts off) have label −1, their mass in
            ``CellStatistics.unreachable_mass``, and cost the saturated (U·T_sat)² (``unreached_cost``, part of H).
        speed: U, the through-water speed the metric assumes, m/s (> 0; must beat the current for ``"warped"``).
        travel_time: ``"exact"`` (the root of U·T = ‖d − D(T)‖ over the trip's actual current) or
            ``"frozen"`` (the current held at its value when the vessel decides); the same for a steady current.
        tolerance: bound of the relative error of an exact travel time T (of the time to cross a partition
            tile at U, where T is shorter), in [1e-9, 1e-2] (the compiled path's panels fit the mean current to
            1e-10·U).
        stencil_radius: ``"reach"`` only: R, the graph stencil's reach in cells (≥ 1); None: max(4, round(√(N/2.5)))
            for a grid N cells wide (:class:`~flowcov_env.partition.reach.ReachConfig`).
        time_step: ``"reach"`` only: Δt between the current's samples on the grid, s (> 0); None: a 32nd of the
            current's period or time scale, else a 64th of the time to cross Q at U.
    """

    kind: MetricName = "euclidean"
    speed: float = 1.0
    travel_time: TravelTimeReading = "exact"
    tolerance: float = 1e-6
    stencil_radius: int | None = None
    time_step: float | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.speed > 0, "speed", "> 0 m/s")
        require(self, MIN_TOLERANCE <= self.tolerance <= 1e-2, "tolerance", f"in [{MIN_TOLERANCE:g}, 1e-2]")
        require(self, self.stencil_radius is None or self.stencil_radius >= 1, "stencil_radius", "None or ≥ 1")
        require(self, self.time_step is None or self.time_step > 0, "time_step", "None or > 0 s")

    def reach_config(self, steady: bool | None = None) -> ReachConfig:
        """The :class:`~flowcov_env.partition.reach.ReachConfig` of the ``"reach"`` kind (``steady``: sample the
        current once; None lets the current say).
        """
        return ReachConfig(stencil_radius=self.stencil_radius, time_step=self.time_step, steady=steady)

    @property
    def frozen(self) -> bool:
        """Whether the travel time holds the current at its value at the decision time."""
        return self.travel_time == "frozen"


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


def _present_current(current: CurrentField, current_state: FloatArray, t: float | FloatArray, ndim: int) -> FloatArray:
    """w(t), shaped to broadcast against offsets of ``ndim`` axes."""
    w_now = current.uniform_velocity(current_state, t)
    return w_now.reshape(w_now.shape[:-1] + (1,) * (ndim - w_now.ndim) + (2,))


def exact_travel_time(
    offset: FloatArray,
    current: CurrentField,
    current_state: FloatArray,
    t: float | FloatArray,
    speed: float,
    rtol: float = 4e-15,
) -> FloatArray:
    """T solving ‖d − D(T)‖ = U·T for a uniform time-varying current, by a bracketed solve (docs/model.md §4).

    ``offset`` is (*batch, ..., 2) with the current's batch shape leading; returns (*batch, ...) s. Two
    fixed-point iterations from the frozen-current time give a guess T₂ and the bracket [T₂(1 − δ), T₂(1 + δ)]
    (δ = 1e-3); where g(T) = U·T − ‖d − D(T)‖ does not change sign over it, the bracket is [0, T₂] with the
    upper end doubled until g ≥ 0 there. The Illinois variant of regula falsi then closes every bracket to
    ``rtol`` relative. While U exceeds ‖w‖ over the trip the root is unique (g is strictly increasing). A
    point whose bracket never closes (U ≤ ‖w‖ against the flow) is unreachable: +inf.

    Raises:
        FloatingPointError: the current's displacement is not finite, or a bracket did not close.
    """
    offset = np.asarray(offset, dtype=np.float64)
    if current.mean_is_present:  # D(T) = T·w(t): the closed form is the root
        return travel_time(offset, _present_current(current, current_state, t, offset.ndim), speed)
    shape = offset.shape[:-1]
    state = np.asarray(current_state, dtype=np.float64)
    state = state.reshape(state.shape[:-1] + (1,) * (len(shape) - (state.ndim - 1)) + state.shape[-1:])
    # one flat batch axis: every point carries its own clock and state (the currents' batch convention)
    count = int(np.prod(shape, dtype=np.int64))
    flat_state = np.broadcast_to(state, shape + state.shape[-1:]).reshape(count, state.shape[-1])
    flat_t = np.broadcast_to(_expand_time(t, len(shape)), shape).reshape(-1)
    flat = offset.reshape(-1, 2)
    distance = np.sqrt(np.einsum("pk,pk->p", flat, flat))

    def residual(index: NDArray[np.int64], times: FloatArray) -> FloatArray:
        drift = current.displacement(flat_state[index], flat_t[index], times)
        if not np.all(np.isfinite(drift)):
            raise FloatingPointError(f"{type(current).__name__}.displacement is not finite over the trip")
        gap = flat[index] - drift
        return speed * times - np.sqrt(np.einsum("pk,pk->p", gap, gap))

    result = np.zeros(distance.shape)
    moving = np.flatnonzero(distance > 0.0)
    guess = warped_travel_time(flat[moving], current, flat_state[moving], flat_t[moving], speed, 2)
    guess = np.where(np.isfinite(guess) & (guess > 0.0), guess, distance[moving] / speed)
    low, high = guess * (1.0 - 1e-3), guess * (1.0 + 1e-3)
    g_low, g_high = residual(moving, low), residual(moving, high)
    wide = ~((g_low <= 0.0) & (g_high >= 0.0))
    if wide.any():  # the guess is off: [0, T₂], the upper end doubled until g ≥ 0
        index = moving[wide]
        low[wide], g_low[wide], high[wide] = 0.0, -distance[index], guess[wide]
        g_wide = residual(index, high[wide])
        for _ in range(64):  # ‖D(T)‖ ≤ max‖w‖·T: the doubling stops once U·T beats that
            short = g_wide < 0.0
            if not short.any():
                break
            grow = np.flatnonzero(wide)[short]
            high[grow] *= 2.0
            g_wide[short] = residual(moving[grow], high[grow])
        g_high[wide] = g_wide
    reachable = g_high >= 0.0
    side = np.zeros(moving.shape, dtype=np.int8)  # the end that moved last (Illinois: halve the other's g)
    answer = 0.5 * (low + high)  # the last point evaluated (the bracket may close from one side only)
    open_ = np.flatnonzero(reachable & (high - low > rtol * high))
    for _ in range(MAX_BRACKET_STEPS):
        if not open_.size:
            break
        lo, hi, g_lo, g_hi = low[open_], high[open_], g_low[open_], g_high[open_]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        x = np.where((x > lo) & (x < hi), x, 0.5 * (lo + hi))
        g_x = residual(moving[open_], x)
        answer[open_] = x
        up = g_x < 0.0
        last = side[open_]
        g_high[open_] = np.where(up & (last == -1), 0.5 * g_hi, g_hi)
        g_low[open_] = np.where(~up & (last == 1), 0.5 * g_lo, g_lo)
        low[open_] = np.where(up, x, lo)
        g_low[open_] = np.where(up, g_x, g_low[open_])
        high[open_] = np.where(up, hi, x)
        g_high[open_] = np.where(up, g_high[open_], g_x)
        side[open_] = np.where(up, -1, 1)
        open_ = open_[(high[open_] - low[open_] > rtol * high[open_]) & (g_x != 0.0)]
    else:
        raise FloatingPointError(f"the travel-time bracket did not close in {MAX_BRACKET_STEPS} steps")
    result[moving] = np.where(reachable, answer, np.inf)
    return result.reshape(shape)


def warped_travel_time(
    offset: FloatArray,
    current: CurrentField,
    current_state: FloatArray,
    t: float | FloatArray,
    speed: float,
    iterations: int,
) -> FloatArray:
    """The k-th fixed-point iterate T_k = T(d, D(T_{k−1})/T_{k−1}) from the frozen-current time T₀.

    The iterates the compiled partition runs (its certified error bound decides k); with enough iterations
    they converge to :func:`exact_travel_time` where the map contracts, and may not converge elsewhere.
    ``offset`` is (*batch, ..., 2) with the current's batch shape leading; returns (*batch, ...) s.
    """
    w_now = _present_current(current, current_state, t, offset.ndim)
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

    Euclidean: ‖q − p‖² (m²). Warped: c′² = (U·T)² (m²) with T exact or frozen as ``metric`` says, +inf
    where unreachable.
    """
    if metric.kind == "reach":
        raise ValueError(
            "metric kind 'reach' has no pointwise travel cost: use flowcov_env.partition.reach.reach_partition"
        )
    offset = points[None, :, :] - positions[..., :, None, :]
    if metric.kind == "euclidean":
        return np.einsum("...k,...k->...", offset, offset)
    if metric.frozen:
        times = travel_time(offset, _present_current(current, current_state, t, offset.ndim), metric.speed)
    else:
        times = exact_travel_time(offset, current, current_state, t, metric.speed)
    return (metric.speed * times) ** 2
