"""Sea currents w(q, t), docs/model.md §2.

Every current is a frozen dataclass of parameters plus an explicit state array, so one object serves a
single environment (batch shape ``()``) and a batch of environments (batch shape ``(B,)``) alike:

* ``initial_state(rng, batch_shape)`` draws the state (``(*batch, k)``; ``k = 0`` for deterministic
  currents),
* ``advance(state, t, dt, rng)`` moves a stochastic state forward by one control period,
* ``velocity(state, points, t)`` is w at ``points`` of shape ``(*batch, P, 2)`` in m/s,
* ``displacement(state, t, durations)`` is D(T) = ∫_t^{t+T} w(τ) dτ in m for a spatially uniform
  current, the drift the flow-warped metric (docs/model.md §4) needs.

Times are in s, velocities in m/s, displacements in m. ``t`` is a scalar or an array of the batch shape
(copies of a batched environment keep their own clocks).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env.validation import check_fields, require, require_non_negative, require_positive

FloatArray = NDArray[np.float64]

__all__ = [
    "CurrentField",
    "ZeroCurrent",
    "ConstantCurrent",
    "ExponentialCurrent",
    "RotaryTidalCurrent",
    "GaussMarkovCurrent",
    "FrozenUniformCurrent",
    "FIG2_CURRENT",
    "ZUO2016_CURRENT",
]


def _expand_time(t: FloatArray | float, target_ndim: int) -> FloatArray:
    """Append trailing singleton axes to ``t`` so it broadcasts against an array of ``target_ndim``."""
    t_arr = np.asarray(t, dtype=np.float64)
    return t_arr.reshape(t_arr.shape + (1,) * (target_ndim - t_arr.ndim))


class CurrentField(ABC):
    """A spatially uniform current w(t) (the paper's model); subclasses are frozen dataclasses."""

    #: True when D(T) = T·w(t) for every trip length T (a steady current, or one the metric holds at its
    #: present value), so the warped fixed point of docs/model.md §4 is the frozen-current time itself.
    mean_is_present: bool = False

    #: Width k of the current's state array (0: deterministic, a function of the time alone).
    state_size: int = 0

    def initial_state(self, rng: np.random.Generator, batch_shape: tuple[int, ...] = ()) -> FloatArray:
        """State at t = 0 for ``batch_shape`` copies (deterministic currents carry no state)."""
        return np.zeros(batch_shape + (0,))

    def advance(self, state: FloatArray, t: FloatArray | float, dt: float, rng: np.random.Generator) -> FloatArray:
        """State one control period ``dt`` (s) later; deterministic currents return it unchanged."""
        return state

    @abstractmethod
    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        """w(t) in m/s, shape ``(*batch, 2)``."""

    @abstractmethod
    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        """D(T) = ∫_t^{t+T} w(τ) dτ in m, shape ``(*durations.shape, 2)``.

        ``durations`` has the batch shape as its leading axes followed by any others.
        """

    @abstractmethod
    def max_speed(self, horizon: float) -> float:
        """An upper bound of ‖w(t)‖ (m/s) over 0 ≤ t ≤ ``horizon`` s."""

    def require_resolved_by(self, physics_step: float) -> None:
        """Refuse (``FieldValueError`` naming the field) a time scale the physics step ``physics_step`` (s)
        cannot resolve; no constraint by default.
        """
        return None

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        """The current w at ``points`` (``(*batch, P, 2)``, m) and time ``t``: m/s, the shape of ``points``."""
        w = self.uniform_velocity(state, t)
        return np.broadcast_to(w[..., None, :], np.broadcast_shapes(points.shape, w[..., None, :].shape))


@dataclass(frozen=True)
class ConstantCurrent(CurrentField):
    """A steady uniform current.

    Attributes:
        velocity_xy: (w_x, w_y) in m/s.
    """

    velocity_xy: tuple[float, float] = (0.0, 0.0)

    mean_is_present = True

    def __post_init__(self) -> None:
        check_fields(self)

    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        batch = np.broadcast_shapes(np.shape(t), state.shape[:-1])
        return np.broadcast_to(np.asarray(self.velocity_xy, dtype=np.float64), batch + (2,)).copy()

    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        return np.asarray(durations, dtype=np.float64)[..., None] * np.asarray(self.velocity_xy)

    def max_speed(self, horizon: float) -> float:
        return float(math.hypot(*self.velocity_xy))


@dataclass(frozen=True)
class FrozenUniformCurrent(CurrentField):
    """A uniform current held at a measured value; its state ``(*batch, 2)`` *is* w in m/s.

    One instance serves a batch that each measured a different w (a vessel's own view of the partition,
    :mod:`baselines.local_cells`): D(T) = T·w, so the warped travel time is the closed form of docs/model.md §4.
    """

    mean_is_present = True

    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        return np.asarray(state, dtype=np.float64)

    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        durations = np.asarray(durations, dtype=np.float64)
        w = np.asarray(state, dtype=np.float64)
        w = w.reshape(w.shape[:-1] + (1,) * (durations.ndim - (w.ndim - 1)) + (2,))
        return durations[..., None] * w

    def max_speed(self, horizon: float) -> float:
        return math.inf  # whatever was measured; not known in advance


@dataclass(frozen=True)
class ZeroCurrent(ConstantCurrent):
    """Still water: w ≡ 0 (``velocity_xy`` must be (0, 0); a steady current is a :class:`ConstantCurrent`)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self, self.velocity_xy == (0.0, 0.0), "velocity_xy", "(0, 0) (use kind 'constant' for a current)")


@dataclass(frozen=True)
class ExponentialCurrent(CurrentField):
    """The paper's deterministic forms, per component: w(t) = c + a·e^{−b·t} + s·t (docs/model.md §2).

    Fig. 2 is c = 0, a = (−0.6, −0.4), b = (1, 1), s = (0.3, 0.6); §5 is c = (1, 1), a = (0.2, 0.3),
    b = (0.6, 0.4), s = 0. The paper gives no units; here w is in m/s and t in s, divided by
    ``time_scale`` (s) first, so ``time_scale = 60`` reads the paper's t in minutes.

    Attributes:
        offset: c, m/s.
        amplitude: a, m/s.
        decay_rate: b, per unit of scaled time (must be ≥ 0).
        slope: s, m/s per unit of scaled time.
        time_scale: seconds per unit of the paper's time.
    """

    offset: tuple[float, float] = (0.0, 0.0)
    amplitude: tuple[float, float] = (0.0, 0.0)
    decay_rate: tuple[float, float] = (1.0, 1.0)
    slope: tuple[float, float] = (0.0, 0.0)
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        check_fields(self)
        require_positive(self, "time_scale")
        require_non_negative(self, "decay_rate")

    def require_resolved_by(self, physics_step: float) -> None:
        """The fastest transient e^{−b·t/time_scale} with a ≠ 0 lasts time_scale/b ≥ one physics step."""
        for k in range(2):
            if self.amplitude[k] != 0.0 and self.decay_rate[k] > 0.0:
                decay_time = self.time_scale / self.decay_rate[k]
                require(
                    self,
                    decay_time >= physics_step,
                    "time_scale",
                    f"≥ decay_rate[{k}] × the physics step ({physics_step:.3g} s) so the transient of "
                    f"component {k} (time_scale/decay_rate = {decay_time:.3g} s) is resolved",
                )

    def _coefficients(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        return (
            np.asarray(self.offset, float),
            np.asarray(self.amplitude, float),
            np.asarray(self.decay_rate, float),
            np.asarray(self.slope, float),
        )

    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        c, a, b, s = self._coefficients()
        tau = np.asarray(t, dtype=np.float64)[..., None] / self.time_scale
        w = c + a * np.exp(-b * tau) + s * tau
        return np.broadcast_to(w, np.broadcast_shapes(w.shape, state.shape[:-1] + (2,))).copy()

    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        c, a, b, s = self._coefficients()
        durations = np.asarray(durations, dtype=np.float64)
        t0 = _expand_time(t, durations.ndim)[..., None] / self.time_scale
        length = durations[..., None] / self.time_scale
        # ∫ a e^{−bτ} dτ over [t0, t0 + L]; the b → 0 limit is a·L.
        safe_b = np.where(b > 0, b, 1.0)
        exp_part = np.where(b > 0, a * np.exp(-b * t0) * -np.expm1(-safe_b * length) / safe_b, a * length)
        integral = c * length + exp_part + s * (t0 * length + 0.5 * length**2)
        return integral * self.time_scale

    def max_speed(self, horizon: float) -> float:
        times = np.linspace(0.0, horizon, 2049)
        speeds = np.linalg.norm(self.uniform_velocity(np.zeros((0,)), times), axis=-1)
        # ‖w‖ is a sum of monotone terms per component, so a fine sample plus the endpoints is tight.
        return float(speeds.max())


@dataclass(frozen=True)
class RotaryTidalCurrent(CurrentField):
    """A residual drift plus a rotary tidal stream: w(t) = m + A·[cos(2πt/P + φ₀), sin(2πt/P + φ₀)].

    Rotary tides are the usual offshore form of a periodic current: the tidal vector turns once per
    period while keeping its length.

    Attributes:
        mean: residual (non-tidal) current m, m/s.
        amplitude: tidal speed A, m/s (≥ 0).
        period: P, s (> 0).
        phase: φ₀, rad.
    """

    mean: tuple[float, float] = (0.0, 0.0)
    amplitude: float = 0.0
    period: float = 600.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self)
        require_non_negative(self, "amplitude")
        require_positive(self, "period")

    def require_resolved_by(self, physics_step: float) -> None:
        """The tide turns once in at least two physics steps (period ≥ 2 × step, the Nyquist limit)."""
        require(self, self.period >= 2.0 * physics_step, "period", f"≥ 2 × the physics step ({physics_step:.3g} s)")

    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        angle = 2.0 * math.pi * np.asarray(t, dtype=np.float64) / self.period + self.phase
        w = np.stack(
            [self.mean[0] + self.amplitude * np.cos(angle), self.mean[1] + self.amplitude * np.sin(angle)], axis=-1
        )
        return np.broadcast_to(w, np.broadcast_shapes(w.shape, state.shape[:-1] + (2,))).copy()

    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        durations = np.asarray(durations, dtype=np.float64)
        omega = 2.0 * math.pi / self.period
        start = omega * _expand_time(t, durations.ndim) + self.phase
        end = start + omega * durations
        scale = self.amplitude / omega
        return np.stack(
            [
                self.mean[0] * durations + scale * (np.sin(end) - np.sin(start)),
                self.mean[1] * durations - scale * (np.cos(end) - np.cos(start)),
            ],
            axis=-1,
        )

    def max_speed(self, horizon: float) -> float:
        return float(math.hypot(*self.mean) + self.amplitude)


@dataclass(frozen=True)
class GaussMarkovCurrent(CurrentField):
    """The first-order Gauss–Markov current of (1), V̇_c + g·V_c = ω, in Fossen's bounded form.

    Speed V_c and direction φ_c are independent Ornstein–Uhlenbeck processes around their means, sampled
    exactly once per control period (x_{k+1} = μ + (x_k − μ)e^{−gΔ} + σ√((1 − e^{−2gΔ})/(2g))·ξ) and
    reflected into their bounds; within a control period the current is held (zero-order hold). The
    flow-warped metric freezes w at its present value (the future of a random current is unknown).

    Attributes:
        mean_speed: μ_V, m/s.
        speed_rate: g, 1/s (> 0).
        speed_noise: σ_V, m/s/√s (≥ 0).
        speed_bounds: (V_min, V_max), m/s, 0 ≤ V_min ≤ μ_V ≤ V_max.
        mean_direction: μ_φ, rad.
        direction_rate: 1/s (> 0).
        direction_noise: rad/√s (≥ 0).
        direction_spread: the direction stays within μ_φ ± this, rad.
    """

    mean_speed: float = 0.3
    speed_rate: float = 0.01
    speed_noise: float = 0.01
    speed_bounds: tuple[float, float] = (0.0, 0.5)
    mean_direction: float = 0.0
    direction_rate: float = 0.01
    direction_noise: float = 0.03
    direction_spread: float = math.pi / 2

    mean_is_present = True
    state_size = 2  # (V_c, φ_c − μ_φ)

    def __post_init__(self) -> None:
        check_fields(self)
        low, high = self.speed_bounds
        require(
            self,
            0.0 <= low <= self.mean_speed <= high,
            "speed_bounds",
            f"(V_min, V_max) with 0 ≤ V_min ≤ mean_speed ({self.mean_speed}) ≤ V_max, in m/s",
        )
        require_positive(self, "speed_rate", "direction_rate")
        require_non_negative(self, "speed_noise", "direction_noise", "direction_spread")

    def initial_state(self, rng: np.random.Generator, batch_shape: tuple[int, ...] = ()) -> FloatArray:
        """Speed and direction drawn from the stationary distributions, reflected into the bounds."""
        speed = self.mean_speed + self.speed_noise / math.sqrt(2 * self.speed_rate) * rng.standard_normal(batch_shape)
        direction = self.direction_noise / math.sqrt(2 * self.direction_rate) * rng.standard_normal(batch_shape)
        return self._reflect(np.stack([speed, direction], axis=-1))

    def advance(self, state: FloatArray, t: FloatArray | float, dt: float, rng: np.random.Generator) -> FloatArray:
        rates = np.array([self.speed_rate, self.direction_rate])
        noises = np.array([self.speed_noise, self.direction_noise])
        decay = np.exp(-rates * dt)
        spread = noises * np.sqrt(-np.expm1(-2.0 * rates * dt) / (2.0 * rates))
        mean = np.array([self.mean_speed, 0.0])
        new = mean + (state - mean) * decay + spread * rng.standard_normal(state.shape)
        return self._reflect(new)

    def _reflect(self, state: FloatArray) -> FloatArray:
        """Mirror speed into [V_min, V_max] and the direction offset into ±spread (reflecting walls)."""
        low, high = self.speed_bounds
        out = state.copy()
        out[..., 0] = _reflect_into(out[..., 0], low, high)
        out[..., 1] = _reflect_into(out[..., 1], -self.direction_spread, self.direction_spread)
        return out

    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        speed = state[..., 0]
        direction = self.mean_direction + state[..., 1]
        return np.stack([speed * np.cos(direction), speed * np.sin(direction)], axis=-1)

    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        durations = np.asarray(durations, dtype=np.float64)
        w = self.uniform_velocity(state, t)
        w = w.reshape(w.shape[:-1] + (1,) * (durations.ndim - (w.ndim - 1)) + (2,))
        return durations[..., None] * w

    def max_speed(self, horizon: float) -> float:
        return float(self.speed_bounds[1])


def _reflect_into(values: FloatArray, low: float, high: float) -> FloatArray:
    """Fold ``values`` into [low, high] by mirror reflection at the walls."""
    if high <= low:
        return np.full_like(values, low)
    width = high - low
    folded = np.mod(values - low, 2.0 * width)
    return low + np.where(folded > width, 2.0 * width - folded, folded)


#: The current of the paper's Fig. 2, t in s (docs/model.md §2).
FIG2_CURRENT = ExponentialCurrent(offset=(0.0, 0.0), amplitude=(-0.6, -0.4), decay_rate=(1.0, 1.0), slope=(0.3, 0.6))

#: The current of the paper's §5, w(t) = [1 + 0.2e^{−0.6t}, 1 + 0.3e^{−0.4t}] m/s, t in s (docs/model.md §2).
ZUO2016_CURRENT = ExponentialCurrent(offset=(1.0, 1.0), amplitude=(0.2, 0.3), decay_rate=(0.6, 0.4), slope=(0.0, 0.0))
