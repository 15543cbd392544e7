"""The under-actuated 3-DOF surface vessel: kinematics (2) and dynamics (3) of docs/model.md §3.

State, per vessel, as arrays with any leading batch axes ``(..., n_vessels, 3)``:

* η = (x, y, ψ): earth-frame position (m) and heading (rad),
* ν = (u, v, r): surge and sway speed relative to the water (m/s) and yaw rate (rad/s).

Coefficients, ``(..., n_vessels, 6)`` in the order of :data:`COEFFICIENT_NAMES`, so each vessel of each
copy may carry its own (randomised) model. The integrator is a fixed-step RK4 with the input held over
each physics substep and the current evaluated at the vessel's own position at every stage: compiled for a
uniform current tabulated at the stage times (:func:`integrate_uniform_kernel`) and for an analytic spatial
field evaluated at the stage positions (:func:`integrate_field_kernel`), in numpy for any current
(:func:`rk4_substep`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from flowcov_env._numba import njit, prange
from flowcov_env.currents import (
    FIELD_DOUBLE_GYRE,
    FIELD_ISLAND,
    FIELD_JET,
    FIELD_LAMB_OSEEN,
    FIELD_SHEAR_LAYER,
    double_gyre_velocity,
    jet_velocity,
    lamb_oseen_velocity,
    shear_layer_velocity,
    tidal_stream_velocity,
)
from flowcov_env.validation import check_fields, require

FloatArray = NDArray[np.float64]

__all__ = [
    "COEFFICIENT_NAMES",
    "VesselParams",
    "CYBERSHIP2",
    "ASV_10M",
    "body_acceleration",
    "body_rates",
    "earth_rates",
    "kinematic_rates",
    "rk4_combine",
    "rk4_stage",
    "tracking_law",
    "rk4_substep",
    "state_is_sound",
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
        check_fields(self)
        for field in fields(self):
            if field.name != "source":
                require(self, getattr(self, field.name) > 0, field.name, "a positive finite number")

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
            m_u=self.m_u * lam**3,
            m_v=self.m_v * lam**3,
            m_r=self.m_r * lam**5,
            d_u=self.d_u * lam**2.5,
            d_v=self.d_v * lam**2.5,
            d_r=self.d_r * lam**4.5,
            thrust_max=self.thrust_max * lam**3,
            torque_max=self.torque_max * lam**4,
            length=self.length * lam,
            source=source,
        )


#: CyberShip II (a 1:70 supply-ship model, 1.255 m, 23.8 kg), the linear-damping model as quoted in
#: docs/model.md §3 and the under-actuated control literature it cites; thrust and torque bounds chosen so the
#: full-thrust speed is 1.39 m/s and the full-torque yaw rate 0.79 rad/s.
CYBERSHIP2 = VesselParams(
    m_u=25.8,
    m_v=33.8,
    m_r=2.76,
    d_u=0.72,
    d_v=0.86,
    d_r=1.90,
    thrust_max=1.0,
    torque_max=1.5,
    length=1.255,
    source="CyberShip II linear model (docs/model.md §3), actuator bounds set by flowcov_env",
)

#: CyberShip II Froude-scaled by λ = 8 to a 10 m survey ASV: 3.9 m/s at full thrust.
#: The linear model keeps only CyberShip II's linear sway damping (d_v/m_v = 0.009/s at this scale) and drops
#: its dominant quadratic term (Y_|v|v ≈ −36 kg/m at model scale); then a turn at speed builds a sway that lasts
#: ~110 s and whose Munk moment m_uv·u·v exceeds the torque bound. d_v = 6700 kg/s is that quadratic term
#: linearised at |v| = 1 m/s (model scale) and Froude-scaled (× 8^2.5).
ASV_10M = dataclasses.replace(
    CYBERSHIP2.froude_scaled(8.0, source=""),
    d_v=6700.0,
    source="CyberShip II Froude-scaled by λ = 8, sway damping linearised from its quadratic term (flowcov_env)",
)


def body_rates(u, v, r, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r):
    """ν̇ = (u̇, v̇, ṙ) from the dynamics (3), with m_uv = m_u − m_v, component by component.

    Written once for numpy arrays and scalars alike: the numpy functions below and the compiled
    integrator (:func:`integrate_uniform_kernel`, below) both call it.
    """
    u_dot = (tau_u + m_v * v * r - d_u * u) / m_u
    v_dot = (-m_u * u * r - d_v * v) / m_v
    r_dot = (tau_r + (m_u - m_v) * u * v - d_r * r) / m_r
    return u_dot, v_dot, r_dot


def kinematic_rates(psi, u, v, r, w_x, w_y):
    """η̇ = (ẋ, ẏ, ψ̇) from the kinematics (2) with the current (w_x, w_y), component by component."""
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    return u * cos_psi - v * sin_psi + w_x, u * sin_psi + v * cos_psi + w_y, r


def rk4_stage(y, k, step):
    """The state y + step·k at an intermediate RK4 stage (step = h/2 or h)."""
    return y + step * k


def rk4_combine(y, k1, k2, k3, k4, h):
    """The classical RK4 update y + h/6·(k₁ + 2k₂ + 2k₃ + k₄)."""
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def tracking_law(u, v, r, u_star, r_star, m_u, m_v, m_r, d_u, d_r, gain, thrust_max, torque_max):
    """Thrust and torque of the velocity inner loop (see :func:`velocity_tracking_input`), clipped."""
    tau_u = m_u * gain * (u_star - u) + d_u * u - m_v * v * r
    tau_r = m_r * gain * (r_star - r) + d_r * r - (m_u - m_v) * u * v
    return (
        np.minimum(np.maximum(tau_u, -thrust_max), thrust_max),
        np.minimum(np.maximum(tau_r, -torque_max), torque_max),
    )


def state_is_sound(x, y, psi, u, v, r, speed_limit):
    """True where a vessel's state is finite and its surge and sway speeds within ``speed_limit`` (m/s);
    beyond is a numerical blow-up, not physics. For arrays and scalars.
    """
    return (
        np.isfinite(x)
        & np.isfinite(y)
        & np.isfinite(psi)
        & np.isfinite(r)
        & (np.abs(u) <= speed_limit)
        & (np.abs(v) <= speed_limit)
    )


def body_acceleration(nu: FloatArray, tau: FloatArray, coefficients: FloatArray) -> FloatArray:
    """ν̇ from the dynamics (3), with m_uv = m_u − m_v.

    Args:
        nu: (..., 3) body velocities (u, v, r).
        tau: (..., 2) inputs (τ_u in N, τ_r in N·m).
        coefficients: (..., 6) model coefficients, :data:`COEFFICIENT_NAMES`.
    """
    m_u, m_v, m_r, d_u, d_v, d_r = (coefficients[..., k] for k in range(6))
    return np.stack(
        body_rates(nu[..., 0], nu[..., 1], nu[..., 2], tau[..., 0], tau[..., 1], m_u, m_v, m_r, d_u, d_v, d_r), axis=-1
    )


def earth_rates(eta: FloatArray, nu: FloatArray, current: FloatArray) -> FloatArray:
    """η̇ from the kinematics (2): the through-water velocity rotated to earth plus the current (m/s)."""
    return np.stack(
        kinematic_rates(eta[..., 2], nu[..., 0], nu[..., 1], nu[..., 2], current[..., 0], current[..., 1]), axis=-1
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

    half = 0.5 * h
    k1_eta, k1_nu = rates(eta, nu, t)
    k2_eta, k2_nu = rates(rk4_stage(eta, k1_eta, half), rk4_stage(nu, k1_nu, half), t + half)
    k3_eta, k3_nu = rates(rk4_stage(eta, k2_eta, half), rk4_stage(nu, k2_nu, half), t + half)
    k4_eta, k4_nu = rates(rk4_stage(eta, k3_eta, h), rk4_stage(nu, k3_nu, h), t + h)
    return rk4_combine(eta, k1_eta, k2_eta, k3_eta, k4_eta, h), rk4_combine(nu, k1_nu, k2_nu, k3_nu, k4_nu, h)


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
    m_u, m_v, m_r, d_u, _, d_r = nominal
    return np.stack(
        tracking_law(
            nu[..., 0],
            nu[..., 1],
            nu[..., 2],
            setpoint[..., 0],
            setpoint[..., 1],
            m_u,
            m_v,
            m_r,
            d_u,
            d_r,
            gain,
            limits[0],
            limits[1],
        ),
        axis=-1,
    )


# ---------------------------------------------------------------------------------------------- compiled
# The same rate functions, compiled; the integrator below lives in this file so that numba's on-disk cache
# (keyed by the source file of the kernel) is invalidated whenever the physics above changes.
_body_rates = njit(inline="always")(body_rates)
_kinematic_rates = njit(inline="always")(kinematic_rates)
_rk4_stage = njit(inline="always")(rk4_stage)
_rk4_combine = njit(inline="always")(rk4_combine)
_tracking_law = njit(inline="always")(tracking_law)
_state_is_sound = njit(inline="always")(state_is_sound)


@njit(inline="always")
def _substep_input(velocity_mode, u, v, r, b, i, setpoint, tau_fixed, nominal, gain, limits):
    """(τ_u, τ_r) of vessel ``i`` of copy ``b`` for one physics step: the velocity loop's output from the nominal
    model in velocity mode, else the given thrust.
    """
    if velocity_mode:
        return _tracking_law(
            u, v, r, setpoint[b, i, 0], setpoint[b, i, 1], nominal[0], nominal[1], nominal[2], nominal[3],
            nominal[5], gain, limits[0], limits[1],
        )  # fmt: skip
    return tau_fixed[b, i, 0], tau_fixed[b, i, 1]


@njit(inline="always")
def _store_vessel(b, i, x, y, psi, u, v, r, tau_u, tau_r, speed_limit, eta_out, nu_out, tau_mean, sound):
    """Write vessel ``i`` of copy ``b`` after its physics steps: pose, velocities, mean input, soundness."""
    eta_out[b, i, 0], eta_out[b, i, 1], eta_out[b, i, 2] = x, y, psi
    nu_out[b, i, 0], nu_out[b, i, 1], nu_out[b, i, 2] = u, v, r
    tau_mean[b, i, 0] = tau_u
    tau_mean[b, i, 1] = tau_r
    sound[b, i] = _state_is_sound(x, y, psi, u, v, r, speed_limit)


@njit
def _integrate_copy(
    b,
    eta,
    nu,
    coefficients,
    tau_fixed,
    setpoint,
    velocity_mode,
    nominal,
    gain,
    limits,
    currents,
    h,
    speed_limit,
    eta_out,
    nu_out,
    tau_mean,
    sound,
):
    """Copy ``b`` of :func:`integrate_uniform_kernel`."""
    half = 0.5 * h
    substeps = currents.shape[1]
    for i in range(eta.shape[1]):
        x, y, psi = eta[b, i, 0], eta[b, i, 1], eta[b, i, 2]
        u, v, r = nu[b, i, 0], nu[b, i, 1], nu[b, i, 2]
        m_u, m_v, m_r = coefficients[b, i, 0], coefficients[b, i, 1], coefficients[b, i, 2]
        d_u, d_v, d_r = coefficients[b, i, 3], coefficients[b, i, 4], coefficients[b, i, 5]
        sum_u = 0.0
        sum_r = 0.0
        for s in range(substeps):
            tau_u, tau_r = _substep_input(velocity_mode, u, v, r, b, i, setpoint, tau_fixed, nominal, gain, limits)
            w1x, w1y = currents[b, s, 0, 0], currents[b, s, 0, 1]
            w2x, w2y = currents[b, s, 1, 0], currents[b, s, 1, 1]
            w4x, w4y = currents[b, s, 2, 0], currents[b, s, 2, 1]
            k1x, k1y, k1p = _kinematic_rates(psi, u, v, r, w1x, w1y)
            k1u, k1v, k1r = _body_rates(u, v, r, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            p2 = _rk4_stage(psi, k1p, half)  # the rates do not depend on x, y in a uniform current
            u2, v2, r2 = _rk4_stage(u, k1u, half), _rk4_stage(v, k1v, half), _rk4_stage(r, k1r, half)
            k2x, k2y, k2p = _kinematic_rates(p2, u2, v2, r2, w2x, w2y)
            k2u, k2v, k2r = _body_rates(u2, v2, r2, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            p3 = _rk4_stage(psi, k2p, half)
            u3, v3, r3 = _rk4_stage(u, k2u, half), _rk4_stage(v, k2v, half), _rk4_stage(r, k2r, half)
            k3x, k3y, k3p = _kinematic_rates(p3, u3, v3, r3, w2x, w2y)
            k3u, k3v, k3r = _body_rates(u3, v3, r3, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            p4 = _rk4_stage(psi, k3p, h)
            u4, v4, r4 = _rk4_stage(u, k3u, h), _rk4_stage(v, k3v, h), _rk4_stage(r, k3r, h)
            k4x, k4y, k4p = _kinematic_rates(p4, u4, v4, r4, w4x, w4y)
            k4u, k4v, k4r = _body_rates(u4, v4, r4, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            x = _rk4_combine(x, k1x, k2x, k3x, k4x, h)
            y = _rk4_combine(y, k1y, k2y, k3y, k4y, h)
            psi = _rk4_combine(psi, k1p, k2p, k3p, k4p, h)
            u = _rk4_combine(u, k1u, k2u, k3u, k4u, h)
            v = _rk4_combine(v, k1v, k2v, k3v, k4v, h)
            r = _rk4_combine(r, k1r, k2r, k3r, k4r, h)
            sum_u += tau_u
            sum_r += tau_r
        _store_vessel(b, i, x, y, psi, u, v, r, sum_u / substeps, sum_r / substeps, speed_limit, eta_out, nu_out,
                      tau_mean, sound)  # fmt: skip


@njit
def integrate_uniform_kernel(
    eta,
    nu,
    coefficients,
    tau_fixed,
    setpoint,
    velocity_mode,
    nominal,
    gain,
    limits,
    currents,
    h,
    speed_limit,
    eta_out,
    nu_out,
    tau_mean,
    sound,
):
    """``substeps`` RK4 steps of (2)–(3) for (B, n) vessels in a spatially uniform current.

    Args:
        eta, nu: (B, n, 3) states; coefficients (B, n, 6).
        tau_fixed: (B, n, 2) inputs held over the control period (thrust mode).
        setpoint: (B, n, 2) (u*, r*) of the velocity inner loop (velocity mode).
        velocity_mode: track ``setpoint`` with :func:`tracking_law` at every substep.
        nominal: (6,) coefficients the inner loop believes in; gain its bandwidth; limits (2,) the bounds.
        currents: (B, S, 3, 2) w at each substep's start, middle and end (S = substeps).
        h: the physics step, s.
        eta_out, nu_out: (B, n, 3) the states after S steps (headings not wrapped).
        tau_mean: (B, n, 2) the mean input over the control period.
        sound: (B, n) :func:`state_is_sound` of the final state with ``speed_limit``.
    """
    for b in range(eta.shape[0]):
        _integrate_copy(
            b,
            eta,
            nu,
            coefficients,
            tau_fixed,
            setpoint,
            velocity_mode,
            nominal,
            gain,
            limits,
            currents,
            h,
            speed_limit,
            eta_out,
            nu_out,
            tau_mean,
            sound,
        )


@njit(parallel=True)
def integrate_uniform_parallel(
    eta,
    nu,
    coefficients,
    tau_fixed,
    setpoint,
    velocity_mode,
    nominal,
    gain,
    limits,
    currents,
    h,
    speed_limit,
    eta_out,
    nu_out,
    tau_mean,
    sound,
):
    """:func:`integrate_uniform_kernel` with the copies spread over the cores."""
    for b in prange(eta.shape[0]):
        _integrate_copy(
            b,
            eta,
            nu,
            coefficients,
            tau_fixed,
            setpoint,
            velocity_mode,
            nominal,
            gain,
            limits,
            currents,
            h,
            speed_limit,
            eta_out,
            nu_out,
            tau_mean,
            sound,
        )


# ------------------------------------------------------------------------------- compiled, spatial fields
# The analytic fields of flowcov_env.currents, compiled from the same formulas the numpy classes evaluate.
_double_gyre = njit(inline="always")(double_gyre_velocity)
_lamb_oseen = njit(inline="always")(lamb_oseen_velocity)
_jet = njit(inline="always")(jet_velocity)
_shear_layer = njit(inline="always")(shear_layer_velocity)
_tidal_stream = njit(inline="always")(tidal_stream_velocity)


@njit(inline="always")
def _analytic_velocity(code, p, o, x, y, t):
    """w(x, y, t) of the analytic field ``code`` whose parameters start at ``p[o]``."""
    if code == FIELD_DOUBLE_GYRE:
        return _double_gyre(x, y, t, p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4], p[o + 5], p[o + 6])
    if code == FIELD_LAMB_OSEEN:
        return _lamb_oseen(x, y, p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4], p[o + 5])
    if code == FIELD_JET:
        return _jet(y, p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4])
    if code == FIELD_SHEAR_LAYER:
        return _shear_layer(y, p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4])
    return _tidal_stream(x, y, t, p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4], p[o + 5], p[o + 6], p[o + 7])


@njit(inline="always")
def _field_velocity(code, p, x, y, t):
    """w(x, y, t) of the field ``code`` with parameters ``p`` (``SpatialCurrentField.kernel_spec``): an island
    (c, R, the sea flow's code, its parameters) is still water within R of c, as :class:`~flowcov_env.currents.Island`.
    """
    if code == FIELD_ISLAND:
        if math.hypot(x - p[0], y - p[1]) <= p[2]:
            return 0.0, 0.0
        return _analytic_velocity(int(p[3]), p, 4, x, y, t)
    return _analytic_velocity(code, p, 0, x, y, t)


@njit
def _integrate_field_copy(
    b,
    eta,
    nu,
    coefficients,
    tau_fixed,
    setpoint,
    velocity_mode,
    nominal,
    gain,
    limits,
    field_code,
    field_parameters,
    t,
    substeps,
    h,
    speed_limit,
    eta_out,
    nu_out,
    tau_mean,
    sound,
):
    """Copy ``b`` of :func:`integrate_field_kernel`."""
    half = 0.5 * h
    for i in range(eta.shape[1]):
        x, y, psi = eta[b, i, 0], eta[b, i, 1], eta[b, i, 2]
        u, v, r = nu[b, i, 0], nu[b, i, 1], nu[b, i, 2]
        m_u, m_v, m_r = coefficients[b, i, 0], coefficients[b, i, 1], coefficients[b, i, 2]
        d_u, d_v, d_r = coefficients[b, i, 3], coefficients[b, i, 4], coefficients[b, i, 5]
        sum_u = 0.0
        sum_r = 0.0
        for s in range(substeps):
            tau_u, tau_r = _substep_input(velocity_mode, u, v, r, b, i, setpoint, tau_fixed, nominal, gain, limits)
            t1 = t[b] + s * h  # the stage times as the numpy reference adds them
            t2 = t1 + half
            t4 = t1 + h
            w1x, w1y = _field_velocity(field_code, field_parameters, x, y, t1)
            k1x, k1y, k1p = _kinematic_rates(psi, u, v, r, w1x, w1y)
            k1u, k1v, k1r = _body_rates(u, v, r, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            x2, y2, p2 = _rk4_stage(x, k1x, half), _rk4_stage(y, k1y, half), _rk4_stage(psi, k1p, half)
            u2, v2, r2 = _rk4_stage(u, k1u, half), _rk4_stage(v, k1v, half), _rk4_stage(r, k1r, half)
            w2x, w2y = _field_velocity(field_code, field_parameters, x2, y2, t2)
            k2x, k2y, k2p = _kinematic_rates(p2, u2, v2, r2, w2x, w2y)
            k2u, k2v, k2r = _body_rates(u2, v2, r2, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            x3, y3, p3 = _rk4_stage(x, k2x, half), _rk4_stage(y, k2y, half), _rk4_stage(psi, k2p, half)
            u3, v3, r3 = _rk4_stage(u, k2u, half), _rk4_stage(v, k2v, half), _rk4_stage(r, k2r, half)
            w3x, w3y = _field_velocity(field_code, field_parameters, x3, y3, t2)
            k3x, k3y, k3p = _kinematic_rates(p3, u3, v3, r3, w3x, w3y)
            k3u, k3v, k3r = _body_rates(u3, v3, r3, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            x4, y4, p4 = _rk4_stage(x, k3x, h), _rk4_stage(y, k3y, h), _rk4_stage(psi, k3p, h)
            u4, v4, r4 = _rk4_stage(u, k3u, h), _rk4_stage(v, k3v, h), _rk4_stage(r, k3r, h)
            w4x, w4y = _field_velocity(field_code, field_parameters, x4, y4, t4)
            k4x, k4y, k4p = _kinematic_rates(p4, u4, v4, r4, w4x, w4y)
            k4u, k4v, k4r = _body_rates(u4, v4, r4, tau_u, tau_r, m_u, m_v, m_r, d_u, d_v, d_r)
            x = _rk4_combine(x, k1x, k2x, k3x, k4x, h)
            y = _rk4_combine(y, k1y, k2y, k3y, k4y, h)
            psi = _rk4_combine(psi, k1p, k2p, k3p, k4p, h)
            u = _rk4_combine(u, k1u, k2u, k3u, k4u, h)
            v = _rk4_combine(v, k1v, k2v, k3v, k4v, h)
            r = _rk4_combine(r, k1r, k2r, k3r, k4r, h)
            sum_u += tau_u
            sum_r += tau_r
        _store_vessel(b, i, x, y, psi, u, v, r, sum_u / substeps, sum_r / substeps, speed_limit, eta_out, nu_out,
                      tau_mean, sound)  # fmt: skip


@njit
def integrate_field_kernel(
    eta,
    nu,
    coefficients,
    tau_fixed,
    setpoint,
    velocity_mode,
    nominal,
    gain,
    limits,
    field_code,
    field_parameters,
    t,
    substeps,
    h,
    speed_limit,
    eta_out,
    nu_out,
    tau_mean,
    sound,
):
    """``substeps`` RK4 steps of (2)–(3) for (B, n) vessels in an analytic spatial field, felt by each vessel at
    its own position at every stage (the arguments of :func:`integrate_uniform_kernel` but for the current).

    Args:
        field_code, field_parameters: the field, ``SpatialCurrentField.kernel_spec()`` (int, (K,) float).
        t: (B,) each copy's time at the start of the control period, s.
        substeps: RK4 steps of ``h`` s.
    """
    for b in range(eta.shape[0]):
        _integrate_field_copy(
            b,
            eta,
            nu,
            coefficients,
            tau_fixed,
            setpoint,
            velocity_mode,
            nominal,
            gain,
            limits,
            field_code,
            field_parameters,
            t,
            substeps,
            h,
            speed_limit,
            eta_out,
            nu_out,
            tau_mean,
            sound,
        )


@njit(parallel=True)
def integrate_field_parallel(
    eta,
    nu,
    coefficients,
    tau_fixed,
    setpoint,
    velocity_mode,
    nominal,
    gain,
    limits,
    field_code,
    field_parameters,
    t,
    substeps,
    h,
    speed_limit,
    eta_out,
    nu_out,
    tau_mean,
    sound,
):
    """:func:`integrate_field_kernel` with the copies spread over the cores."""
    for b in prange(eta.shape[0]):
        _integrate_field_copy(
            b,
            eta,
            nu,
            coefficients,
            tau_fixed,
            setpoint,
            velocity_mode,
            nominal,
            gain,
            limits,
            field_code,
            field_parameters,
            t,
            substeps,
            h,
            speed_limit,
            eta_out,
            nu_out,
            tau_mean,
            sound,
        )
