r"""Adaptive backstepping (40)/(44) of docs/model.md §7: thrust and torque that make u → α_u, r → α_r.

With z₁ = u − α_u, z₂ = r − α_r and Θ = [m_u, m_v, m_uv, m_r, d_u, d_r] unknown,

.. math::

    τ_u &= \hat θ_{m_u} \dot α_u - \hat θ_{m_v} v r + \hat θ_{d_u} u - c_β\,β\sin β / e - k_4 z_1,\\
    τ_r &= \hat θ_{m_r} \dot α_r - \hat θ_{m_{uv}} u v + \hat θ_{d_r} r + c_β\,β - k_5 z_2,\\
    \dot{\hat Θ} &= Γ\,Y, \quad Y = [-z_1\dot α_u,\; z_1 v r,\; z_2 u v,\; -z_2 \dot α_r,\; -z_1 u,\; -z_2 r],

so that V = ½c_β β² + ½m_u z₁² + ½m_r z₂² + ½Θ̃ᵀΓ⁻¹Θ̃ has V̇ = −c_β k₂β² − k₄z₁² − k₅z₂² (c_β = 1 is the
paper's V; it only weighs the heading term against the kinetic ones).

**The α̇ route (docs/model.md §7): the 6-parameter law with a numerically filtered derivative of α.** α̇ is
not expanded analytically (that needs v̇, which depends on the unknown m_u, m_v, d_v, and is where the
paper's 8-parameter vector (36) comes from); instead α̇_k = a·α̇_{k−1} + (1 − a)(α_k − α_{k−1})/Δ with
a = τ_f/(τ_f + Δ) (a first-order "dirty derivative" with time constant τ_f, reset to 0 at a change of
guidance mode and clipped to ``alpha_dot_max``). The derivative's error enters V̇ as
−m_u z₁ δα̇_u − m_r z₂ δα̇_r, small when Δ and τ_f are small against the closed loop's time constants.

**Practical additions** (documented, each standard): Θ̂ is projected onto the box
[``theta_lower``, ``theta_upper``] (prior bounds of the vessel class; projection keeps V̇ ≤ the
unprojected value), and the update of a row's parameters is frozen while that row's actuator saturates
in the direction that would push it further out (directional anti-windup: the Lyapunov argument does
not hold while saturated, and a full freeze can trap a wound-up θ̂ at full thrust). With ``adapt=False`` Θ̂ stays at
``theta_initial`` (the known-parameter controller of the Lloyd baselines).

Inputs are computed once per control period and held (the env's zero-order hold); the result is
returned in N and N·m and as the env's normalised ``"thrust"`` action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flowcov_env.validation import check_fields, require, require_non_negative, require_positive

FloatArray = NDArray[np.float64]

__all__ = ["THETA_NAMES", "BacksteppingConfig", "AdaptiveBackstepping", "lyapunov", "theta_of"]

#: Order of Θ, the first six entries of the paper's (36).
THETA_NAMES = ("m_u", "m_v", "m_uv", "m_r", "d_u", "d_r")


def theta_of(coefficients: FloatArray) -> FloatArray:
    """Θ = [m_u, m_v, m_u − m_v, m_r, d_u, d_r] from env coefficients (m_u, m_v, m_r, d_u, d_v, d_r) (..., 6)."""
    c = np.asarray(coefficients, dtype=np.float64)
    return np.stack([c[..., 0], c[..., 1], c[..., 0] - c[..., 1], c[..., 2], c[..., 3], c[..., 5]], axis=-1)


@dataclass(frozen=True)
class BacksteppingConfig:
    """Gains of the adaptive backstepping, SI units.

    Attributes:
        k4: k₄, surge gain on z₁, N per m/s.
        k5: k₅, yaw gain on z₂, N·m per rad/s.
        gamma: diagonal of Γ, one per Θ entry (:data:`THETA_NAMES`), in (unit of θ)² per (V unit · s).
        theta_initial: Θ̂(0) (the paper: 0).
        theta_lower: lower bounds of the projection box.
        theta_upper: upper bounds of the projection box.
        beta_weight: c_β, weight of ½β² in V (1 is the paper's).
        derivative_time_constant: τ_f of the α̇ filter, s (0: plain backward difference).
        alpha_dot_max: bounds on |α̇_u| (m/s²) and |α̇_r| (rad/s²).
        adapt: update Θ̂ (False: fixed Θ̂ = theta_initial).
        freeze_when_saturated: stop the updates that push a saturated actuator further out.
    """

    k4: float
    k5: float
    gamma: tuple[float, ...] = (0.0,) * 6
    theta_initial: tuple[float, ...] = (0.0,) * 6
    theta_lower: tuple[float, ...] = (0.0, 0.0, -math.inf, 0.0, 0.0, 0.0)
    theta_upper: tuple[float, ...] = (math.inf,) * 6
    beta_weight: float = 1.0
    derivative_time_constant: float = 1.0
    alpha_dot_max: tuple[float, float] = (1.0, 1.0)
    adapt: bool = True
    freeze_when_saturated: bool = True

    def __post_init__(self) -> None:
        check_fields(self, allow_infinite=("theta_lower", "theta_upper"))
        for name in ("gamma", "theta_initial", "theta_lower", "theta_upper"):
            require(self, len(getattr(self, name)) == 6, name, f"6 values, one per Θ entry {THETA_NAMES}")
        require_positive(self, "k4", "k5", "alpha_dot_max")
        require_non_negative(self, "gamma", "beta_weight", "derivative_time_constant")
        for index, (low, high) in enumerate(zip(self.theta_lower, self.theta_upper, strict=True)):
            require(self, low <= high, f"theta_lower[{index}]", f"≤ theta_upper[{index}] ({high})", low)
            require(self, low < math.inf, f"theta_lower[{index}]", "< inf", low)
            require(self, high > -math.inf, f"theta_upper[{index}]", "> −inf", high)


def lyapunov(
    beta: FloatArray,
    z: FloatArray,
    theta_error: FloatArray,
    mass: FloatArray,
    config: BacksteppingConfig,
) -> FloatArray:
    """V = ½c_ββ² + ½m_u z₁² + ½m_r z₂² + ½Θ̃ᵀΓ⁻¹Θ̃ (adapted entries only), for tests and diagnostics.

    ``mass`` is (..., 2) (m_u, m_r) of the true vessel; ``theta_error`` (..., 6) is Θ − Θ̂.
    """
    gamma = np.asarray(config.gamma, dtype=np.float64)
    inverse = np.where(gamma > 0, 1.0 / np.where(gamma > 0, gamma, 1.0), 0.0)
    return (
        0.5 * config.beta_weight * beta**2
        + 0.5 * mass[..., 0] * z[..., 0] ** 2
        + 0.5 * mass[..., 1] * z[..., 1] ** 2
        + 0.5 * np.sum(inverse * theta_error**2, axis=-1)
    )


@dataclass
class AdaptiveBackstepping:
    """The low-level controller of n vessels (state: Θ̂, the α filter); row i uses only vessel i's data."""

    config: BacksteppingConfig
    n_vessels: int
    limits: FloatArray  # (2,) thrust_max N, torque_max N·m
    theta_hat: FloatArray = field(init=False)
    alpha_dot: FloatArray = field(init=False)
    z: FloatArray = field(init=False)
    saturated: NDArray[np.bool_] = field(init=False)
    _previous_alpha: FloatArray | None = field(init=False, default=None)
    _previous_mode: NDArray[np.int64] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.limits = np.asarray(self.limits, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        n = self.n_vessels
        self.theta_hat = np.broadcast_to(np.asarray(self.config.theta_initial, dtype=np.float64), (n, 6)).copy()
        self.alpha_dot = np.zeros((n, 2))
        self.z = np.zeros((n, 2))
        self.saturated = np.zeros((n, 2), dtype=bool)
        self._previous_alpha = None
        self._previous_mode = None

    def filter_derivative(self, alpha: FloatArray, mode: NDArray[np.int64], dt: float) -> FloatArray:
        """Advance the filtered α̇ with the new α (n, 2); returns α̇ (n, 2)."""
        config = self.config
        if self._previous_alpha is None:
            self.alpha_dot = np.zeros_like(alpha)
        else:
            raw = (alpha - self._previous_alpha) / dt
            a = config.derivative_time_constant / (config.derivative_time_constant + dt)
            filtered = a * self.alpha_dot + (1.0 - a) * raw
            switched = (mode != self._previous_mode)[:, None]
            self.alpha_dot = np.where(
                switched, 0.0, np.clip(filtered, -np.asarray(config.alpha_dot_max), np.asarray(config.alpha_dot_max))
            )
        self._previous_alpha = alpha.copy()
        self._previous_mode = mode.copy()
        return self.alpha_dot

    def step(
        self,
        body_velocity: FloatArray,
        alpha: FloatArray,
        alpha_dot: FloatArray,
        heading_error: FloatArray,
        cross_term: FloatArray,
        dt: float,
    ) -> FloatArray:
        """τ (n, 2) in N, N·m from ν (n, 3), α, α̇ (n, 2), β (n,), β sin β / e (n,); updates Θ̂ over ``dt``."""
        config = self.config
        u, v, r = body_velocity[:, 0], body_velocity[:, 1], body_velocity[:, 2]
        z1, z2 = u - alpha[:, 0], r - alpha[:, 1]
        a_u, a_r = alpha_dot[:, 0], alpha_dot[:, 1]
        th = self.theta_hat
        c_beta = config.beta_weight
        tau_u = th[:, 0] * a_u - th[:, 1] * v * r + th[:, 4] * u - c_beta * cross_term - config.k4 * z1
        tau_r = th[:, 3] * a_r - th[:, 2] * u * v + th[:, 5] * r + c_beta * heading_error - config.k5 * z2
        tau = np.stack([tau_u, tau_r], axis=-1)
        self.z = np.stack([z1, z2], axis=-1)
        self.saturated = np.abs(tau) > self.limits
        if config.adapt:
            regressor = np.stack([-z1 * a_u, z1 * v * r, z2 * u * v, -z2 * a_r, -z1 * u, -z2 * r], axis=-1)
            rate = np.asarray(config.gamma) * regressor
            if config.freeze_when_saturated:
                # each θ̂_k enters one input with the coefficient below; freeze only the updates that would
                # push a saturated input further out (directional anti-windup)
                row = np.array([0, 0, 1, 1, 0, 1])
                coefficient = np.stack([a_u, -v * r, -u * v, a_r, u, r], axis=-1)
                outward = np.sign(coefficient * rate) == np.sign(tau[:, row])
                rate = np.where(self.saturated[:, row] & outward, 0.0, rate)
            self.theta_hat = np.clip(th + dt * rate, config.theta_lower, config.theta_upper)
        return np.clip(tau, -self.limits, self.limits)
