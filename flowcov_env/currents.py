"""Sea currents w(q, t), docs/model.md §2.

Every current is a frozen dataclass of parameters plus an explicit state array, so one object serves a
single environment (batch shape ``()``) and a batch of environments (batch shape ``(B,)``) alike:

* ``initial_state(rng, batch_shape)`` draws the state (``(*batch, k)``; ``k = 0`` for deterministic
  currents),
* ``advance(state, t, dt, rng)`` moves a stochastic state forward by one control period,
* ``velocity(state, points, t)`` is w at ``points`` of shape ``(*batch, P, 2)`` in m/s,
* ``max_speed(horizon)`` bounds ‖w‖ over every point of the plane (vessels leave Q) and 0 ≤ t ≤ horizon,
* ``displacement(state, t, durations)`` is D(T) = ∫_t^{t+T} w(τ) dτ in m for a spatially uniform
  current, the drift the flow-warped metric (docs/model.md §4) needs.

Spatially uniform currents (``is_uniform = True``: every vessel feels the same w(t), ``uniform_velocity``):

* :class:`ZeroCurrent`, :class:`ConstantCurrent`, :class:`ExponentialCurrent` (the paper's),
  :class:`RotaryTidalCurrent`, :class:`GaussMarkovCurrent` (the paper's random one), :class:`FrozenUniformCurrent`.

Analytic spatial fields (``is_uniform = False``, :class:`SpatialCurrentField`: each vessel feels w at its own
position; there is no single w(t) and no path-independent drift, so ``uniform_velocity`` and ``displacement``
raise and the flow-warped partition refuses them):

* :class:`DoubleGyre` (the time-periodic double gyre of Shadden et al. 2005, mapped onto a region),
* :class:`LambOseenVortex` (a viscous vortex, optionally drifting with a background current),
* :class:`ShearFlow` (a Poiseuille jet or a tanh shear layer along x),
* :class:`TidalStream` (a progressive tidal wave: the tide's phase varies across Q),
* :class:`Island` (a disk of land in any of these: the flow is zero on it; ``land(points)`` says where it is).

A current that knows land has ``land(points) -> bool`` (and ``land_mask(grid or points)``), like
:class:`Island` and :class:`flowcov_env.gridded.GriddedCurrent`: the env takes the land from it.

Times are in s, velocities in m/s, displacements in m. ``t`` is a scalar or an array of the batch shape
(copies of a batched environment keep their own clocks).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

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
    "SpatialCurrentField",
    "DoubleGyre",
    "LambOseenVortex",
    "ShearFlow",
    "TidalStream",
    "Island",
    "FIG2_CURRENT",
    "ZUO2016_CURRENT",
]


def _expand_time(t: FloatArray | float, target_ndim: int) -> FloatArray:
    """Append trailing singleton axes to ``t`` so it broadcasts against an array of ``target_ndim``."""
    t_arr = np.asarray(t, dtype=np.float64)
    return t_arr.reshape(t_arr.shape + (1,) * (target_ndim - t_arr.ndim))


class CurrentField(ABC):
    """A current w(q, t); subclasses are frozen dataclasses. The paper's currents are spatially uniform, w(t)."""

    #: True for a spatially uniform current w(t): every vessel feels the same w, ``uniform_velocity`` and
    #: ``displacement`` are defined. False for a field w(q, t) (:class:`SpatialCurrentField`).
    is_uniform: bool = True

    #: True when D(T) = T·w(t) for every trip length T (a steady current, or one the metric holds at its
    #: present value), so the warped fixed point of docs/model.md §4 is the frozen-current time itself.
    mean_is_present: bool = False

    #: Width k of the current's state array (0: deterministic, a function of the time alone).
    state_size: int = 0

    @property
    def is_steady(self) -> bool:
        """Whether the travel-time partition samples the current once: it never changes, or the metric holds it at
        its present value over a trip (``mean_is_present``).
        """
        return self.mean_is_present

    def initial_state(self, rng: np.random.Generator, batch_shape: tuple[int, ...] = ()) -> FloatArray:
        """State at t = 0 for ``batch_shape`` copies (deterministic currents carry no state)."""
        return np.zeros(batch_shape + (0,))

    def advance(self, state: FloatArray, t: FloatArray | float, dt: float, rng: np.random.Generator) -> FloatArray:
        """State one control period ``dt`` (s) later; deterministic currents return it unchanged."""
        return state

    @abstractmethod
    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        """w(t) in m/s, shape ``(*batch, 2)`` (a uniform current only)."""

    @abstractmethod
    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        """D(T) = ∫_t^{t+T} w(τ) dτ in m, shape ``(*durations.shape, 2)``.

        ``durations`` has the batch shape as its leading axes followed by any others.
        """

    @abstractmethod
    def max_speed(self, horizon: float) -> float:
        """An upper bound of ‖w(q, t)‖ (m/s) over every point q of the plane and 0 ≤ t ≤ ``horizon`` s."""

    def require_resolved_by(self, physics_step: float) -> None:
        """Refuse (``FieldValueError`` naming the field) a time scale the physics step ``physics_step`` (s)
        cannot resolve; no constraint by default.
        """
        return None

    def kernel_spec(self) -> tuple[int, FloatArray] | None:
        """A spatial field's formula for the compiled integrator: (code, parameters), the ``FIELD_*`` code and the
        formula's arguments after the coordinates. None (the default) integrates a spatial field with the numpy
        reference; a uniform current is tabulated at the stage times instead and never asked.
        """
        return None

    @property
    def has_land(self) -> bool:
        """Whether the current knows land (:meth:`land`); False by default: open sea everywhere."""
        return False

    def land(self, points: FloatArray) -> NDArray[np.bool_]:
        """True where ``points`` (…, 2) m are land, the shape of ``points[..., 0]``; all False by default."""
        return np.zeros(np.shape(points)[:-1], dtype=np.bool_)

    def land_mask(self, grid_points: FloatArray | object) -> NDArray[np.bool_]:
        """The land cells of a partition grid: :meth:`land` at its points ((C, 2) m, or anything with a
        ``points`` attribute, a :class:`~flowcov_env.partition.cells.Grid`), (C,) bool.
        """
        points = getattr(grid_points, "points", grid_points)
        return np.ascontiguousarray(self.land(np.asarray(points, dtype=np.float64)))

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


# ---------------------------------------------------------------------------------------------- spatial fields


class SpatialCurrentField(CurrentField):
    """A current that varies over the plane, w(q, t): each vessel feels it at its own position (docs/model.md §2).

    Deterministic (no state) and analytic; ``max_speed`` bounds ‖w‖ over the whole plane, not only Q. There is
    no single w(t) and the drift ∫ w dτ depends on the path, so :meth:`uniform_velocity` and :meth:`displacement`
    raise ``NotImplementedError``: the flow-warped partition (metric kind ``"warped"``) cannot take a spatial
    field; the travel-time partition (metric kind ``"reach"``) is the one for it.
    """

    is_uniform = False

    def uniform_velocity(self, state: FloatArray, t: FloatArray | float) -> FloatArray:
        raise NotImplementedError(
            f"{type(self).__name__} is a spatially varying current: it has no single w(t) (uniform_velocity); "
            f"evaluate velocity(state, points, t) at the points. {_SPATIAL_PARTITION_HINT}"
        )

    def displacement(self, state: FloatArray, t: FloatArray | float, durations: FloatArray) -> FloatArray:
        raise NotImplementedError(
            f"{type(self).__name__} is a spatially varying current: the drift D(T) = ∫ w dτ of a uniform current "
            f"(displacement) is not defined for it (it depends on the path). {_SPATIAL_PARTITION_HINT}"
        )

    @abstractmethod
    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        """The current w at ``points`` (``(*batch, P, 2)``, m) and time ``t``: m/s, ``(*batch, P, 2)``."""


#: Codes of the analytic fields' formulas for the compiled integrator (:meth:`SpatialCurrentField.kernel_spec`).
FIELD_DOUBLE_GYRE, FIELD_LAMB_OSEEN, FIELD_JET, FIELD_SHEAR_LAYER, FIELD_TIDAL_STREAM, FIELD_ISLAND = 1, 2, 3, 4, 5, 6

_SPATIAL_PARTITION_HINT = (
    "The flow-warped partition (metric kind 'warped') needs a spatially uniform current; use metric kind 'reach' "
    "(the travel-time partition) for a spatial one."
)


def _coordinates(
    state: FloatArray, points: FloatArray, t: FloatArray | float
) -> tuple[FloatArray, FloatArray, FloatArray, tuple[int, ...]]:
    """The coordinates x and y (m) of ``points`` (*batch, P, 2), the clock ``t`` (scalar or the batch shape) with
    a trailing axis against them, and the broadcast shape (*batch, P) of the three with the state's batch.
    """
    points = np.asarray(points, dtype=np.float64)
    t_col = np.asarray(t, dtype=np.float64)[..., None]
    shape = np.broadcast_shapes(points.shape[:-1], t_col.shape, np.shape(state)[:-1] + (1,))
    return points[..., 0], points[..., 1], t_col, shape


def _stacked(u: FloatArray, v: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    """(u, v) broadcast to ``shape`` and stacked on a last axis of 2."""
    out = np.empty(shape + (2,))
    out[..., 0] = u
    out[..., 1] = v
    return out


def _peak_factor(omega: float, horizon: float) -> float:
    """The largest |sin(ωt)| over 0 ≤ t ≤ ``horizon``."""
    reach = omega * max(horizon, 0.0)
    return 1.0 if reach >= 0.5 * math.pi else math.sin(reach)


def double_gyre_velocity(
    x: FloatArray | float,
    y: FloatArray | float,
    t: FloatArray | float,
    amplitude: float,
    epsilon: float,
    omega: float,
    x_min: float,
    half_width: float,
    y_min: float,
    height: float,
) -> tuple[FloatArray, FloatArray]:
    """(u, v) of :class:`DoubleGyre` at (x, y) m and t s, m/s; for numpy arrays and scalars alike.

    x' = (x − x_min)/half_width folded into [0, 2] by odd reflection (period 4), y' = (y − y_min)/height,
    f = a x'² + b x' with a = ε sin ωt, b = 1 − 2ε sin ωt; u = −σ A sin(πf) cos(πy'),
    v = A (height/half_width) cos(πf) sin(πy') ∂f/∂x' (σ = −1 on a mirrored copy).
    """
    wrapped = np.mod((x - x_min) / half_width, 4.0)
    folded = 2.0 - np.abs(2.0 - wrapped)
    sign = 1.0 - 2.0 * (wrapped > 2.0)
    s = np.sin(omega * t)
    a = epsilon * s
    b = 1.0 - 2.0 * a
    f = (a * folded + b) * folded
    df = 2.0 * a * folded + b
    ys = np.pi * (y - y_min) / height
    u = -sign * amplitude * np.sin(np.pi * f) * np.cos(ys)
    v = amplitude * (height / half_width) * np.cos(np.pi * f) * np.sin(ys) * df
    return u, v


@dataclass(frozen=True)
class DoubleGyre(SpatialCurrentField):
    """The time-periodic double gyre (Shadden, Lekien & Marsden 2005) mapped onto a region, docs/model.md §2.

    The region R = (x_min, x_max, y_min, y_max) maps onto the unit domain [0, 2] × [0, 1] by
    x' = (x − x_min)/L with L = (x_max − x_min)/2 (the half-width) and y' = (y − y_min)/H with H = y_max − y_min.
    There the stream function is ψ = (A·H/π)·sin(π f(x', t))·sin(π y') m²/s, with
    f(x', t) = a(t) x'² + b(t) x', a = ε sin ωt, b = 1 − 2ε sin ωt, ω = 2π/period, and
    w = (u, v) = (−∂ψ/∂y, ∂ψ/∂x):

        u = −A sin(πf) cos(πy'),   v = A (H/L) cos(πf) sin(πy') ∂f/∂x',   ∂f/∂x' = 2a x' + b,

    divergence-free. Two counter-rotating gyres fill R (clockwise on the left for A > 0), their common wall
    x' = 1 + O(ε) swinging left and right once per period. A is the peak speed of the steady gyres (ε = 0) when
    R is twice as wide as it is high (H = L); Shadden's A_S on [0, 2] × [0, 1] m is A = π·A_S. Beyond R the field
    continues by odd reflection of ψ in x' about the walls x' = 0 and x' = 2 (the mirrored gyre pair, period 4 in
    x'; continuous velocity) and periodically in y' (the formula itself), so it is bounded everywhere:
    ‖w‖ ≤ A·max(1, (H/L)(1 + 2ε|sin ωt|)).

    Attributes:
        amplitude: A, m/s (≥ 0).
        epsilon: ε, the wall's swing (dimensionless, in [0, 0.5]: f stays monotone on [0, 2]).
        period: 2π/ω, s (> 0).
        region: R = (x_min, x_max, y_min, y_max), m (max > min).
    """

    amplitude: float = 0.2
    epsilon: float = 0.1
    period: float = 600.0
    region: tuple[float, float, float, float] = (0.0, 60.0, 0.0, 60.0)

    def __post_init__(self) -> None:
        check_fields(self)
        require_non_negative(self, "amplitude")
        require(self, 0.0 <= self.epsilon <= 0.5, "epsilon", "in [0, 0.5]")
        require_positive(self, "period")
        x_min, x_max, y_min, y_max = self.region
        require(self, x_max > x_min and y_max > y_min, "region", "(x_min, x_max, y_min, y_max) with max > min, in m")

    @property
    def omega(self) -> float:
        """ω = 2π/period, rad/s."""
        return 2.0 * math.pi / self.period

    @property
    def half_width(self) -> float:
        """L = (x_max − x_min)/2, m: one gyre's width."""
        return 0.5 * (self.region[1] - self.region[0])

    @property
    def height(self) -> float:
        """H = y_max − y_min, m."""
        return self.region[3] - self.region[2]

    def require_resolved_by(self, physics_step: float) -> None:
        """A moving wall (ε > 0) swings once in at least two physics steps (period ≥ 2 × step)."""
        if self.epsilon > 0.0:
            require(self, self.period >= 2.0 * physics_step, "period", f"≥ 2 × the physics step ({physics_step:.3g} s)")

    def stream_function(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        """ψ(q, t) = (A·H/π)·σ·sin(π f(x', t))·sin(π y') at ``points`` (*batch, P, 2), m²/s (σ the reflection)."""
        x, y, t_col, shape = _coordinates(state, points, t)
        x_min, _, y_min, _ = self.region
        wrapped = np.mod((x - x_min) / self.half_width, 4.0)
        folded = 2.0 - np.abs(2.0 - wrapped)
        sign = 1.0 - 2.0 * (wrapped > 2.0)
        a = self.epsilon * np.sin(self.omega * t_col)
        f = (a * folded + 1.0 - 2.0 * a) * folded
        psi = (
            sign
            * (self.amplitude * self.height / math.pi)
            * np.sin(math.pi * f)
            * np.sin(math.pi * (y - y_min) / self.height)
        )
        return np.broadcast_to(psi, shape).copy()

    @property
    def is_steady(self) -> bool:
        """Steady when the walls do not swing (ε = 0)."""
        return self.epsilon == 0.0

    def kernel_spec(self) -> tuple[int, FloatArray]:
        x_min, _, y_min, _ = self.region
        parameters = [self.amplitude, self.epsilon, self.omega, x_min, self.half_width, y_min, self.height]
        return FIELD_DOUBLE_GYRE, np.array(parameters)

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        x, y, t_col, shape = _coordinates(state, points, t)
        x_min, _, y_min, _ = self.region
        u, v = double_gyre_velocity(
            x, y, t_col, self.amplitude, self.epsilon, self.omega, x_min, self.half_width, y_min, self.height
        )
        return _stacked(u, v, shape)

    def max_speed(self, horizon: float) -> float:
        """A·max(1, (H/L)(1 + 2ε·max|sin ωt|)), attained at a wall's midpoint (derivation in the class docstring:
        u² + v² ≤ A²[p q + (H/L)² f′² (1 − p)(1 − q)] with p = sin²πf, q = cos²πy' in [0, 1], a bilinear form
        largest at a corner, and |f′| ≤ 1 + 2ε|sin ωt| on [0, 2]).
        """
        slope = 1.0 + 2.0 * self.epsilon * _peak_factor(self.omega, horizon)
        return float(self.amplitude * max(1.0, self.height / self.half_width * slope))


def _lamb_oseen_peak() -> tuple[float, float]:
    """(ρ*, h*): h(ρ) = (1 − e^{−ρ²})/ρ is largest at ρ*² = z, the positive root of e^z = 1 + 2z (Newton), where
    h* = 2ρ*/(1 + 2ρ*²).
    """
    z = 1.5
    for _ in range(60):
        step = (math.exp(z) - 1.0 - 2.0 * z) / (math.exp(z) - 2.0)
        z -= step
        if abs(step) < 1e-16 * z:
            break
    rho = math.sqrt(z)
    return rho, 2.0 * rho / (1.0 + 2.0 * z)


#: ρ* ≈ 1.1209 (the Lamb–Oseen swirl peaks at r = ρ*·r_c) and h* ≈ 0.6382 (its peak is h*·Γ/(2π r_c)).
LAMB_OSEEN_PEAK_RADIUS, LAMB_OSEEN_PEAK_FACTOR = _lamb_oseen_peak()


#: The least normal double, added to s = r²/r_c² so that g(s) = (1 − e^{−s})/s is exact (1) at the centre.
_TINY = float(np.finfo(np.float64).tiny)


def lamb_oseen_velocity(
    x: FloatArray | float,
    y: FloatArray | float,
    centre_x: float,
    centre_y: float,
    circulation: float,
    core_radius: float,
    background_x: float,
    background_y: float,
) -> tuple[FloatArray, FloatArray]:
    """(u, v) of :class:`LambOseenVortex` at (x, y) m, m/s; for numpy arrays and scalars alike.

    w = b + Γ/(2π r_c²)·g(s)·(−Δy, Δx) with s = r²/r_c², g(s) = (1 − e^{−s})/s (→ 1 at the centre, where
    v_θ ≈ Γ r/(2π r_c²)); g is evaluated as −expm1(−s − δ)/(s + δ), δ the least normal double, exact at s = 0.
    """
    dx = x - centre_x
    dy = y - centre_y
    s = (dx * dx + dy * dy) / (core_radius * core_radius) + _TINY
    scale = circulation / (2.0 * np.pi * core_radius * core_radius) * (-np.expm1(-s) / s)
    return background_x - scale * dy, background_y + scale * dx


@dataclass(frozen=True)
class LambOseenVortex(SpatialCurrentField):
    """A Lamb–Oseen vortex (a viscous line vortex) with an optional uniform drift b, docs/model.md §2.

    Around the centre c, at r = ‖q − c‖, the swirl is azimuthal with

        v_θ(r) = Γ/(2πr)·(1 − e^{−r²/r_c²})   (→ Γ r/(2π r_c²) as r → 0, solid-body rotation in the core),

    so w(q) = b + v_θ(r)·(−(y − c_y), x − c_x)/r: steady and divergence-free. v_θ peaks at r = 1.1209·r_c
    (r²/r_c² the root of e^z = 1 + 2z) at 0.6382·|Γ|/(2π r_c), so ‖w‖ ≤ ‖b‖ + 0.6382·|Γ|/(2π r_c) everywhere.
    The drift b does not carry the vortex along (the centre is fixed): it is a background current.

    Attributes:
        centre: c, m.
        circulation: Γ, m²/s (> 0 counter-clockwise).
        core_radius: r_c, m (> 0).
        background: b, m/s.
    """

    centre: tuple[float, float] = (30.0, 30.0)
    circulation: float = 20.0
    core_radius: float = 10.0
    background: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        check_fields(self)
        require_positive(self, "core_radius")

    @property
    def peak_radius(self) -> float:
        """The radius where v_θ peaks, m (≈ 1.1209 r_c)."""
        return LAMB_OSEEN_PEAK_RADIUS * self.core_radius

    @property
    def peak_swirl_speed(self) -> float:
        """max_r |v_θ(r)| ≈ 0.6382 |Γ|/(2π r_c), m/s."""
        return LAMB_OSEEN_PEAK_FACTOR * abs(self.circulation) / (2.0 * math.pi * self.core_radius)

    def swirl_speed(self, radius: FloatArray | float) -> FloatArray:
        """v_θ(r) = Γ/(2πr)(1 − e^{−r²/r_c²}) at ``radius`` (m), m/s (signed like Γ; the r → 0 limit 0)."""
        r = np.asarray(radius, dtype=np.float64)
        s = (r / self.core_radius) ** 2 + _TINY
        return self.circulation / (2.0 * math.pi * self.core_radius**2) * (-np.expm1(-s) / s) * r

    @property
    def is_steady(self) -> bool:
        """A steady vortex."""
        return True

    def kernel_spec(self) -> tuple[int, FloatArray]:
        return FIELD_LAMB_OSEEN, np.array([*self.centre, self.circulation, self.core_radius, *self.background])

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        x, y, _, shape = _coordinates(state, points, t)
        return _stacked(
            *lamb_oseen_velocity(x, y, *self.centre, self.circulation, self.core_radius, *self.background), shape
        )

    def max_speed(self, horizon: float) -> float:
        return float(math.hypot(*self.background) + self.peak_swirl_speed)


ShearProfile = Literal["jet", "tanh"]


def jet_velocity(
    y: FloatArray | float, speed: float, centre_y: float, half_width: float, background_x: float, background_y: float
) -> tuple[FloatArray, FloatArray]:
    """(u, v) of the ``"jet"`` :class:`ShearFlow`: b + (U·max(0, 1 − η²), 0), η = (y − y_c)/half_width, m/s."""
    eta = (y - centre_y) / half_width
    return background_x + speed * np.maximum(0.0, 1.0 - eta * eta), background_y + 0.0 * eta


def shear_layer_velocity(
    y: FloatArray | float, speed: float, centre_y: float, half_width: float, background_x: float, background_y: float
) -> tuple[FloatArray, FloatArray]:
    """(u, v) of the ``"tanh"`` :class:`ShearFlow`: b + (U·tanh η, 0), η = (y − y_c)/half_width, m/s."""
    eta = (y - centre_y) / half_width
    return background_x + speed * np.tanh(eta), background_y + 0.0 * eta


@dataclass(frozen=True)
class ShearFlow(SpatialCurrentField):
    """A steady current along x whose speed varies across y, plus an optional uniform background b (docs/model.md §2).

    With η = (y − y_c)/half_width, w(q) = b + (U·p(η), 0) and the profile p:

    * ``"jet"``: p = max(0, 1 − η²), a Poiseuille (parabolic) jet of half-width ``half_width``, still water
      beyond it (continuous, its shear jumps at |η| = 1);
    * ``"tanh"``: p = tanh η, a shear layer from −U (below) to +U (above), the steepest shear U/half_width at y_c.

    Divergence-free (u depends on y alone). ‖w‖ ≤ max(‖b‖, ‖b + (U, 0)‖) (jet) or
    √((|b_x| + |U|)² + b_y²) (tanh) everywhere.

    Attributes:
        speed: U, the jet's centreline speed or the layer's far speed, m/s (signed: < 0 flows towards −x).
        centre_y: y_c, m.
        half_width: m (> 0).
        profile: ``"jet"`` or ``"tanh"``.
        background: b, m/s.
    """

    speed: float = 0.3
    centre_y: float = 30.0
    half_width: float = 15.0
    profile: ShearProfile = "jet"
    background: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        check_fields(self)
        require_positive(self, "half_width")

    def along_speed(self, y: FloatArray | float) -> FloatArray:
        """U·p((y − y_c)/half_width), the profile's speed along x at ``y`` (m), m/s (without the background)."""
        formula = jet_velocity if self.profile == "jet" else shear_layer_velocity
        return formula(np.asarray(y, dtype=np.float64), self.speed, self.centre_y, self.half_width, 0.0, 0.0)[0]

    @property
    def is_steady(self) -> bool:
        """A steady profile."""
        return True

    def kernel_spec(self) -> tuple[int, FloatArray]:
        code = FIELD_JET if self.profile == "jet" else FIELD_SHEAR_LAYER
        return code, np.array([self.speed, self.centre_y, self.half_width, *self.background])

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        _, y, _, shape = _coordinates(state, points, t)
        formula = jet_velocity if self.profile == "jet" else shear_layer_velocity
        return _stacked(*formula(y, self.speed, self.centre_y, self.half_width, *self.background), shape)

    def max_speed(self, horizon: float) -> float:
        bx, by = self.background
        if self.profile == "jet":
            return float(max(math.hypot(bx, by), math.hypot(bx + self.speed, by)))
        return float(math.hypot(abs(bx) + abs(self.speed), by))


def tidal_stream_velocity(
    x: FloatArray | float,
    y: FloatArray | float,
    t: FloatArray | float,
    mean: float,
    amplitude: float,
    omega: float,
    wavenumber_x: float,
    wavenumber_y: float,
    phase: float,
    axis_x: float,
    axis_y: float,
) -> tuple[FloatArray, FloatArray]:
    """(u, v) of :class:`TidalStream`: (m + A cos(ωt − k·q + φ₀))·(cos θ, sin θ) at (x, y) m and t s, m/s."""
    speed = mean + amplitude * np.cos(omega * t - (wavenumber_x * x + wavenumber_y * y) + phase)
    return speed * axis_x, speed * axis_y


@dataclass(frozen=True)
class TidalStream(SpatialCurrentField):
    """A rectilinear tidal stream whose phase travels across the region (a progressive tidal wave), docs/model.md §2.

        w(q, t) = (m + A cos(ωt − k·q + φ₀))·(cos θ, sin θ),   ω = 2π/period,   k = (2π/λ)(cos θ_k, sin θ_k),

    q in m in the scenario's frame (φ₀ is the phase at its origin). The stream floods and ebbs along θ while the
    phase advances along θ_k at the wave speed λ/period, so points λ/2 apart along θ_k run in opposite phase.
    With θ_k = θ (a wave travelling along its own stream, the default) the field is not divergence-free (the
    surface rises and falls, shallow-water continuity); with θ_k ⟂ θ it is. A real tide's wavelength is hundreds
    of km; one comparable to Q stands for a phase lag across it (a headland, a channel's bend). ‖w‖ ≤ |m| + A.

    Attributes:
        mean: m, the residual current along θ, m/s (signed).
        amplitude: A, m/s (≥ 0).
        period: s (> 0).
        wavelength: λ, m (> 0).
        direction: θ, the stream's axis, rad.
        wave_direction: θ_k, where the phase travels, rad (None: along θ).
        phase: φ₀, rad.
    """

    mean: float = 0.1
    amplitude: float = 0.2
    period: float = 900.0
    wavelength: float = 240.0
    direction: float = 0.0
    wave_direction: float | None = None
    phase: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self)
        require_non_negative(self, "amplitude")
        require_positive(self, "period", "wavelength")

    def require_resolved_by(self, physics_step: float) -> None:
        """The tide turns once in at least two physics steps (period ≥ 2 × step, the Nyquist limit)."""
        require(self, self.period >= 2.0 * physics_step, "period", f"≥ 2 × the physics step ({physics_step:.3g} s)")

    @property
    def wavenumber(self) -> tuple[float, float]:
        """The wave vector k = (2π/λ)(cos θ_k, sin θ_k), rad/m."""
        angle = self.direction if self.wave_direction is None else self.wave_direction
        size = 2.0 * math.pi / self.wavelength
        return size * math.cos(angle), size * math.sin(angle)

    def along_speed(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        """The signed speed m + A cos(ωt − k·q + φ₀) along θ at ``points`` (*batch, P, 2), m/s."""
        w = self.velocity(state, points, t)
        return w[..., 0] * math.cos(self.direction) + w[..., 1] * math.sin(self.direction)

    @property
    def is_steady(self) -> bool:
        """A tide never is."""
        return False

    def kernel_spec(self) -> tuple[int, FloatArray]:
        return FIELD_TIDAL_STREAM, np.array(self._parameters())

    def _parameters(self) -> tuple[float, ...]:
        """The arguments of :func:`tidal_stream_velocity` after (x, y, t)."""
        omega = 2.0 * math.pi / self.period
        axis = (math.cos(self.direction), math.sin(self.direction))
        return (self.mean, self.amplitude, omega, *self.wavenumber, self.phase, *axis)

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        x, y, t_col, shape = _coordinates(state, points, t)
        return _stacked(*tidal_stream_velocity(x, y, t_col, *self._parameters()), shape)

    def max_speed(self, horizon: float) -> float:
        return float(abs(self.mean) + self.amplitude)


@dataclass(frozen=True)
class Island(SpatialCurrentField):
    """A disk of land, centre c and radius R (m), in a sea current ``flow``: w = flow's w off the disk, 0 on it.

        w(q, t) = 0 if ‖q − c‖ ≤ R, else flow.velocity(q, t).

    A simplification: the flow is cut off at the coast, it does not go round the island (no potential-flow
    deflection, no wake), so the stream is discontinuous there and water "flows into" the coast. The env keeps
    vessels off the land (:meth:`land`), and the travel-time partition never enters it, so that only matters
    within a cell of the coast. The flow's state, time scales and speed bound are the island's; round an analytic
    sea flow the compiled integrator has the cut-off too (:meth:`kernel_spec`), else the vessels are integrated by
    the numpy reference.

    Attributes:
        flow: the sea current around the island (any :class:`CurrentField`).
        centre: c, m.
        radius: R, m (> 0).
    """

    flow: CurrentField = field(default_factory=lambda: TidalStream())
    centre: tuple[float, float] = (38.0, 26.0)
    radius: float = 8.0

    def __post_init__(self) -> None:
        check_fields(self)
        require_positive(self, "radius")
        require(self, isinstance(self.flow, CurrentField), "flow", "a CurrentField", type(self.flow).__name__)

    @property
    def state_size(self) -> int:  # type: ignore[override]
        """The flow's state width k."""
        return self.flow.state_size

    def initial_state(self, rng: np.random.Generator, batch_shape: tuple[int, ...] = ()) -> FloatArray:
        return self.flow.initial_state(rng, batch_shape)

    def advance(self, state: FloatArray, t: FloatArray | float, dt: float, rng: np.random.Generator) -> FloatArray:
        return self.flow.advance(state, t, dt, rng)

    def require_resolved_by(self, physics_step: float) -> None:
        self.flow.require_resolved_by(physics_step)

    @property
    def is_steady(self) -> bool:
        """The sea flow's."""
        return self.flow.is_steady

    def kernel_spec(self) -> tuple[int, FloatArray] | None:
        """(FIELD_ISLAND, [c_x, c_y, R, the sea flow's code, its parameters]) when the sea flow has a formula."""
        spec = self.flow.kernel_spec() if not self.flow.is_uniform else None
        if spec is None:
            return None
        code, parameters = spec
        return FIELD_ISLAND, np.array([*self.centre, self.radius, float(code), *parameters])

    @property
    def has_land(self) -> bool:
        """True: the island."""
        return True

    def land(self, points: FloatArray) -> NDArray[np.bool_]:
        """True where ``points`` (…, 2) m are on the island (‖q − c‖ ≤ R), the shape of ``points[..., 0]``."""
        points = np.asarray(points, dtype=np.float64)
        return np.hypot(points[..., 0] - self.centre[0], points[..., 1] - self.centre[1]) <= self.radius

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        w = np.asarray(self.flow.velocity(state, np.asarray(points, dtype=np.float64), t))
        return np.where(self.land(points)[..., None], 0.0, w)

    def max_speed(self, horizon: float) -> float:
        return float(self.flow.max_speed(horizon))
