r"""Kinematic guidance (19) towards a target point, with the guards a real vessel needs (docs/model.md §6).

With θ = atan2(y_c − y, x_c − x), e = ‖C − p‖, β = wrap(θ − ψ) and the measured current w
(V_c = ‖w‖, φ_c its direction), the law (19) is

.. math::

    α_u = k_1 e - V_c\cos(ψ - φ_c) + k_3\tilde φ, \qquad
    α_r = \frac{α_u \sin β - v\cos β + V_c \sin(θ - φ_c)}{e} + k_2 β,

which gives β̇ = −k₂β when u = α_u, r = α_r ((20) for a static target). The guards, none of which touches
that identity while they are inactive:

* **speed bound**: α_u is clipped to [0, ``speed_max``] (no astern), and, with ``turn_slowdown``,
  multiplied by max(cos β, 0) so a vessel facing away turns before it runs. α_r is computed from the
  *final* α_u, so β̇ = −k₂β holds whatever α_u is; only the yaw-rate bound |α_r| ≤ ``yaw_rate_max``
  breaks it.
* **lateral acceleration** (optional): |α_r| ≤ ``lateral_accel_max``/|u| as well.
* **singularity**: the 1/e terms use e ≥ ``arrival_radius`` (guaranteed in cruise by the mode logic).
* **arrival and station keeping**: inside ``arrival_radius`` the vessel switches to station keeping and
  stays there until e > ``departure_radius`` (hysteresis). Station keeping asks for the ground velocity
  v_g = k_s(C − p) (|v_g| ≤ ``station_speed_max``), so the through-water velocity v_w = v_g − w: the
  heading set-point is ψ_d = atan2(v_w) (bow into the current when holding still against it), the heading
  error β_s = wrap(ψ_d − ψ), α_u = ‖v_w‖·max(cos β_s, 0), α_r = k₂β_s (ψ̇_d is neglected: the current and
  the target move slowly); the heading demand is off below ``hold_speed`` and ramps in up to twice it,
  so a vessel holding a point in still water does not chase the bearing of a target centimetres away
  (which swings with every movement and made the known-parameter controller limit-cycle). Then
  β̇_s = −k₂β_s − z₂, and the backstepping's cross term in τ_u is 0.

Nothing here divides by a quantity that can vanish, so no NaN or inf can come out of finite inputs.
All functions take arrays with a leading vessel axis (any batch shape).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env.validation import check_fields, require, require_non_negative, require_positive

FloatArray = NDArray[np.float64]

__all__ = ["GuidanceConfig", "GuidanceOutput", "wrap_angle", "kinematic_law", "guidance"]

CRUISE, STATION = 0, 1


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Angle wrapped into (−π, π]."""
    wrapped = np.mod(np.asarray(angle) + math.pi, 2.0 * math.pi) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)


@dataclass(frozen=True)
class GuidanceConfig:
    """Gains and guards of the kinematic law (19), SI units.

    Attributes:
        k1: k₁, surge gain on e, 1/s.
        k2: k₂, heading gain on β, 1/s.
        k3: k₃, gain on the density error φ̃ = φ̂(p) − φ(p), m/s per density unit.
        speed_max: bound on α_u, m/s (a little below the full-thrust speed).
        yaw_rate_max: bound on |α_r|, rad/s.
        arrival_radius: e below which the vessel station-keeps, m (> 0).
        departure_radius: e above which it cruises again, m (≥ arrival_radius).
        station_gain: k_s of station keeping, 1/s.
        station_speed_max: bound on the station-keeping ground speed, m/s.
        hold_speed: through-water demand below which station keeping does not steer (full at 2×), m/s (> 0).
        turn_slowdown: scale α_u by max(cos β, 0) in cruise.
        lateral_accel_max: bound on |u·α_r|, m/s² (the yaw-rate bound at speed u is min(yaw_rate_max,
            lateral_accel_max/|u|)); limits the sway a turn builds up in a hull with little sway damping,
            whose Munk moment m_uv·u·v can otherwise exceed the torque bound (inf: off).
    """

    k1: float = 0.1
    k2: float = 0.3
    k3: float = 0.0
    speed_max: float = 1.0
    yaw_rate_max: float = 0.5
    arrival_radius: float = 1.0
    departure_radius: float = 2.0
    station_gain: float = 0.1
    station_speed_max: float = 0.3
    hold_speed: float = 0.02
    turn_slowdown: bool = True
    lateral_accel_max: float = math.inf

    def __post_init__(self) -> None:
        check_fields(self, allow_infinite=("lateral_accel_max",))
        require_positive(
            self,
            "k1",
            "k2",
            "speed_max",
            "yaw_rate_max",
            "arrival_radius",
            "station_gain",
            "station_speed_max",
            "hold_speed",
            "lateral_accel_max",
        )
        require_non_negative(self, "k3")
        require(self, self.departure_radius >= self.arrival_radius, "departure_radius", "≥ arrival_radius")


@dataclass(frozen=True)
class GuidanceOutput:
    """Virtual controls and the errors they act on, per vessel.

    Attributes:
        alpha: (..., 2) (α_u in m/s, α_r in rad/s).
        distance: (...,) e, m.
        heading_error: (...,) β in cruise, β_s in station keeping, rad.
        cross_term: (...,) β sin β / e in cruise, 0 in station keeping (the τ_u cross term of (40)).
        mode: (...,) 0 cruise, 1 station keeping.
    """

    alpha: FloatArray
    distance: FloatArray
    heading_error: FloatArray
    cross_term: FloatArray
    mode: NDArray[np.int64]


def kinematic_law(
    distance: FloatArray,
    bearing: FloatArray,
    heading: FloatArray,
    sway: FloatArray,
    current: FloatArray,
    density_error: FloatArray,
    k1: float,
    k2: float,
    k3: float,
    surge: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The bare law (19), no guards: (α_u, α_r) from e > 0, θ, ψ, v, w (..., 2) and φ̃.

    ``surge`` replaces α_u in α_r when given (the guarded, bounded α_u), which keeps β̇ = −k₂β.
    """
    beta = wrap_angle(bearing - heading)
    along = current[..., 0] * np.cos(heading) + current[..., 1] * np.sin(heading)  # V_c cos(ψ − φ_c)
    across = current[..., 0] * np.sin(bearing) - current[..., 1] * np.cos(bearing)  # V_c sin(θ − φ_c)
    alpha_u = k1 * distance - along + k3 * density_error
    u = alpha_u if surge is None else surge
    alpha_r = (u * np.sin(beta) - sway * np.cos(beta) + across) / distance + k2 * beta
    return alpha_u, alpha_r


def guidance(
    config: GuidanceConfig,
    position: FloatArray,
    heading: FloatArray,
    sway: FloatArray,
    current: FloatArray,
    target: FloatArray,
    density_error: FloatArray,
    previous_mode: NDArray[np.int64] | None = None,
    surge: FloatArray | None = None,
) -> GuidanceOutput:
    """Guarded guidance for vessels at ``position`` (..., 2) with heading ψ, sway v, measured w, towards ``target``.

    ``previous_mode`` carries the hysteresis between calls (None: decide from e alone); ``surge`` (the
    measured u) is needed by the lateral-acceleration bound only.
    """
    offset = target - position
    distance = np.hypot(offset[..., 0], offset[..., 1])
    bearing = np.arctan2(offset[..., 1], offset[..., 0])
    if previous_mode is None:
        station = distance <= config.arrival_radius
    else:
        station = np.where(
            previous_mode == STATION, distance <= config.departure_radius, distance <= config.arrival_radius
        )
    safe_distance = np.maximum(distance, config.arrival_radius)

    # cruise: (19) with the speed bound and the turn slowdown
    beta = wrap_angle(bearing - heading)
    raw_u, _ = kinematic_law(
        safe_distance, bearing, heading, sway, current, density_error, config.k1, config.k2, config.k3
    )
    cruise_u = np.clip(raw_u, 0.0, config.speed_max)
    if config.turn_slowdown:
        cruise_u = cruise_u * np.maximum(np.cos(beta), 0.0)
    _, cruise_r = kinematic_law(
        safe_distance, bearing, heading, sway, current, density_error, config.k1, config.k2, config.k3, surge=cruise_u
    )
    cruise_cross = beta * np.sin(beta) / safe_distance

    # station keeping: hold the target against the current
    ground = config.station_gain * offset
    ground_speed = np.hypot(ground[..., 0], ground[..., 1])
    ground = ground * np.minimum(1.0, config.station_speed_max / np.maximum(ground_speed, 1e-300))[..., None]
    water = ground - current
    demand = np.hypot(water[..., 0], water[..., 1])
    desired_heading = np.arctan2(water[..., 1], water[..., 0])
    beta_s = np.where(demand > 0.0, wrap_angle(desired_heading - heading), 0.0)
    fade = np.clip(demand / config.hold_speed - 1.0, 0.0, 1.0)  # dead band below hold_speed, full above 2×
    station_u = np.minimum(demand * np.maximum(np.cos(beta_s), 0.0), config.speed_max)
    station_r = config.k2 * beta_s * fade

    alpha_u = np.where(station, station_u, cruise_u)
    yaw_bound = np.full_like(distance, config.yaw_rate_max)
    if surge is not None and math.isfinite(config.lateral_accel_max):
        yaw_bound = np.minimum(yaw_bound, config.lateral_accel_max / np.maximum(np.abs(surge), 1e-3))
    alpha_r = np.clip(np.where(station, station_r, cruise_r), -yaw_bound, yaw_bound)
    return GuidanceOutput(
        alpha=np.stack([alpha_u, alpha_r], axis=-1),
        distance=distance,
        heading_error=np.where(station, beta_s * fade, beta),
        cross_term=np.where(station, 0.0, cruise_cross),
        mode=np.where(station, STATION, CRUISE).astype(np.int64),
    )
