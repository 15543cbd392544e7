"""The under-actuated 3-DOF surface vessel: kinematics (2) and dynamics (3) of MODEL.md §3.

State, per vessel, as arrays with any leading batch axes ``(..., n_vessels, 3)``:

* η = (x, y, ψ): earth-frame position (m) and heading (rad),
* ν = (u, v, r): surge and sway speed relative to the water (m/s) and yaw rate (rad/s).

Coefficients, ``(..., n_vessels, 6)`` in the order of :data:`COEFFICIENT_NAMES`, so each vessel of each
copy may carry its own (randomised) model. The integrator is a fixed-step RK4 with the input held over
each physics substep and the current evaluated at the vessel's own position at every stage.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "COEFFICIENT_NAMES",
    "VesselParams",
    "CYBERSHIP2",
    "ASV_10M",
    "body_acceleration",
    "earth_rates",
    "rk4_substep",
    "velocity_tracking_input",
]

#: Order of the model coefficients in a coefficient array (kg, kg, kg·m², kg/s, kg/s, kg·m²/s).
COEFFICIENT_NAMES = ("m_u", "m_v", "m_r", "d_u", "d_v", "d_r")


@dataclass(frozen=True)
class VesselParams:
    """Model and actuator limits of one vessel type, (3) of the paper.

    Attributes:
        m_u: surge mass incl. added mass, kg.
        m_v: sway mass incl. added mass, kg.
        m_r: yaw inertia incl. added inertia, kg·m².
        d_u: linear surge damping, kg/s (N per m/s).
        d_v: linear sway damping, kg/s.
        d_r: linear yaw damping, kg·m²/s (N·m per rad/s).
        thrust_max: bound on |τ_u|, N.
        torque_max: bound on |τ_r|, N·m.
        length: hull length, m (drawing only).
        source: where the numbers come from.
    """

    m_u: float
    m_v: float
    m_r: float
    d_u: float
    d_v: float
    d_r: float
    thrust_max: float
    torque_max: float
    length: float
    source: str = ""

    def __post_init__(self) -> None:
        for field in fields(self):
            if field.name == "source":
                continue
            value = getattr(self, field.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"VesselParams.{field.name} must be a positive finite number, got {value!r}")

    @property
    def m_uv(self) -> float:
        """m_uv = m_u − m_v, the Munk-moment coefficient of (3), kg."""
        return self.m_u - self.m_v

    @property
    def coefficients(self) -> FloatArray:
        """(m_u, m_v, m_r, d_u, d_v, d_r) as an array, the layout of :data:`COEFFICIENT_NAMES`."""
        return np.array([getattr(self, name) for name in COEFFICIENT_NAMES], dtype=np.float64)

    @property
    def max_surge_speed(self) -> float:
        """Steady surge speed at full thrust, τ_max/d_u, m/s (straight line, v = r = 0)."""
        return self.thrust_max / self.d_u

    @property
    def max_yaw_rate(self) -> float:
        """Steady yaw rate at full torque, τ_r,max/d_r, rad/s (u = v = 0)."""
        return self.torque_max / self.d_r

    def froude_scaled(self, scale: float, source: str) -> VesselParams:
        """The same hull scaled by length ratio ``scale`` under Froude similarity.

        Masses ∝ λ³, inertias ∝ λ⁵, linear damping ∝ λ^2.5 (force over speed), yaw damping ∝ λ^4.5,
        forces ∝ λ³, torques ∝ λ⁴; so speeds grow by √λ and time constants by √λ.
        """
        lam = float(scale)
        return VesselParams(
            m_u=self.m_u * lam**3, m_v=self.m_v * lam**3, m_r=self.m_r * lam**5,
            d_u=self.d_u * lam**2.5, d_v=self.d_v * lam**2.5, d_r=self.d_r * lam**4.5,
            thrust_max=self.thrust_max * lam**3, torque_max=self.torque_max * lam**4,
            length=self.length * lam, source=source,
        )


#: CyberShip II (a 1:70 supply-ship model, 1.255 m, 23.8 kg), the linear-damping model as quoted in
#: MODEL.md §3 and the under-actuated control literature it cites; thrust and torque bounds chosen so the
#: full-thrust speed is 1.39 m/s and the full-torque yaw rate 0.79 rad/s.
CYBERSHIP2 = VesselParams(
    m_u=25.8, m_v=33.8, m_r=2.76, d_u=0.72, d_v=0.86, d_r=1.90,
    thrust_max=1.0, torque_max=1.5, length=1.255,
    source="CyberShip II linear model (MODEL.md §3), actuator bounds set by flowcov_env",
)

#: CyberShip II Froude-scaled by λ = 8 to a 10 m survey ASV: 3.9 m/s at full thrust.
ASV_10M = CYBERSHIP2.froude_scaled(8.0, source="CyberShip II Froude-scaled by λ = 8 (flowcov_env)")


def body_acceleration(nu: FloatArray, tau: FloatArray, coefficients: FloatArray) -> FloatArray:
    """ν̇ from the dynamics (3), with m_uv = m_u − m_v.

    Args:
        nu: (..., 3) body velocities (u, v, r).
        tau: (..., 2) inputs (τ_u in N, τ_r in N·m).
        coefficients: (..., 6) model coefficients, :data:`COEFFICIENT_NAMES`.
    """
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    m_u, m_v, m_r, d_u, d_v, d_r = (coefficients[..., k] for k in range(6))
    u_dot = (tau[..., 0] + m_v * v * r - d_u * u) / m_u
    v_dot = (-m_u * u * r - d_v * v) / m_v
    r_dot = (tau[..., 1] + (m_u - m_v) * u * v - d_r * r) / m_r
    return np.stack([u_dot, v_dot, r_dot], axis=-1)


def earth_rates(eta: FloatArray, nu: FloatArray, current: FloatArray) -> FloatArray:
    """η̇ from the kinematics (2): the through-water velocity rotated to earth plus the current (m/s)."""
    cos_psi, sin_psi = np.cos(eta[..., 2]), np.sin(eta[..., 2])
    u, v = nu[..., 0], nu[..., 1]
    return np.stack(
        [u * cos_psi - v * sin_psi + current[..., 0], u * sin_psi + v * cos_psi + current[..., 1], nu[..., 2]],
        axis=-1,
    )


CurrentAt = Callable[[FloatArray, float], FloatArray]


def rk4_substep(
    eta: FloatArray,
    nu: FloatArray,
    tau: FloatArray,
    coefficients: FloatArray,
    current_at: CurrentAt,
    t: float | FloatArray,
    h: float,
) -> tuple[FloatArray, FloatArray]:
    """One classical RK4 step of (2)–(3) over ``h`` s with ``tau`` held.

    ``current_at(positions, time)`` returns w (m/s) at earth positions ``(..., 2)``; it is called at the
    four RK4 stages, so a time-varying or spatially varying current is felt where the vessel is.
    """
    def rates(eta_s: FloatArray, nu_s: FloatArray, t_s: float | FloatArray) -> tuple[FloatArray, FloatArray]:
        return earth_rates(eta_s, nu_s, current_at(eta_s[..., :2], t_s)), body_acceleration(nu_s, tau, coefficients)

    k1_eta, k1_nu = rates(eta, nu, t)
    k2_eta, k2_nu = rates(eta + 0.5 * h * k1_eta, nu + 0.5 * h * k1_nu, t + 0.5 * h)
    k3_eta, k3_nu = rates(eta + 0.5 * h * k2_eta, nu + 0.5 * h * k2_nu, t + 0.5 * h)
    k4_eta, k4_nu = rates(eta + h * k3_eta, nu + h * k3_nu, t + h)
    eta_next = eta + (h / 6.0) * (k1_eta + 2.0 * k2_eta + 2.0 * k3_eta + k4_eta)
    nu_next = nu + (h / 6.0) * (k1_nu + 2.0 * k2_nu + 2.0 * k3_nu + k4_nu)
    return eta_next, nu_next


def velocity_tracking_input(
    nu: FloatArray, setpoint: FloatArray, nominal: FloatArray, gain: float, limits: FloatArray
) -> FloatArray:
    """Inputs that track a surge-speed and yaw-rate set-point (the env's ``action_mode="velocity"``).

    Feedback linearisation of the surge and yaw rows of (3) on the *nominal* model, with first-order
    error dynamics of rate ``gain`` (1/s), then clipped to the actuator limits:
    τ_u = m_u·k(u* − u) + d_u u − m_v v r,  τ_r = m_r·k(r* − r) + d_r r − m_uv u v.

    Args:
        nu: (..., 3) body velocities.
        setpoint: (..., 2) (u*, r*) in m/s and rad/s.
        nominal: (6,) nominal coefficients the inner loop believes in.
        gain: k, 1/s.
        limits: (2,) (thrust_max, torque_max).
    """
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    m_u, m_v, m_r, d_u, _, d_r = nominal
    tau_u = m_u * gain * (setpoint[..., 0] - u) + d_u * u - m_v * v * r
    tau_r = m_r * gain * (setpoint[..., 1] - r) + d_r * r - (m_u - m_v) * u * v
    return np.clip(np.stack([tau_u, tau_r], axis=-1), -limits, limits)
