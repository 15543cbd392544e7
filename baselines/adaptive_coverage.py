r"""The paper's adaptive coverage controller (Zuo et al. 2016, §4; docs/model.md §5–§7) as a decentralised Policy.

Per vessel i, at every decision (period Δ = the scenario's ``control_period``; the env holds the inputs
over its ``physics_substeps``):

1. **Observation** (by name, ``env.observation_layout.unpack``): own position, heading, body velocity
   (u, v, r), the current w measured at the vessel, the density φ(p_i) measured there, the other vessels'
   relative positions.
2. **Density estimate** (:mod:`baselines.estimator`): Lemma 2 in the Λ/λ form, projection (16) keeping
   â ≥ a_min, optional consensus ζ with the Voronoi neighbours (their â_j of the previous decision are
   *shared by communication* when ζ > 0; the neighbours and the weights l_ij = shared boundary length come
   from vessel i's own partition; a neighbour is identified by the position it broadcasts with its â_j).
3. **Cell** (:mod:`baselines.local_cells`): vessel i's warped cell (10) among the positions it observes,
   computed with the env's partition code (:func:`flowcov_env.partition.partition_statistics`)
   and the current it measures, frozen (Euclidean cells in a Euclidean scenario); its estimated mass and
   centroid Ĉ_i (17) use φ̂_i = Kᵀâ_i.
4. **Guidance** (:mod:`baselines.guidance`): (19) towards Ĉ_i (kept inside Q: an empty cell's
   "centroid" is the vessel's own position, which may lie outside; and at sea: a target on the current's land
   goes to the nearest coast point, pushed out to sea by the departure radius plus half a grid cell,
   :func:`baselines.land.project_to_water`) with the speed bound, the arrival radius and station keeping
   against the current.
5. **Adaptive backstepping** (:mod:`baselines.backstepping`): (40)/(44) with the 6-parameter Θ and a
   numerically filtered α̇ (the α̇ route is stated there), Θ̂(0) = 0, output τ_u, τ_r normalised into the
   env's ``action_mode="thrust"`` action τ/τ_max.

The kernel basis K (centres and widths, not the weights), Q, the grid, U, the actuator bounds and Δ are
the scenario's known structure, read from the env at :meth:`CoverageController.reset` (call it after
``env.reset``). The arrays of all vessels are stacked for speed; row i depends only on vessel i's
observation and on what its neighbours broadcast.

The same machinery, with another target source or fixed parameters, is the Lloyd baselines of
:mod:`baselines.lloyd`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from baselines.backstepping import AdaptiveBackstepping, BacksteppingConfig, theta_of
from baselines.estimator import DensityEstimator, EstimatorConfig
from baselines.guidance import STATION, GuidanceConfig, guidance
from baselines.land import Shore, default_margin, project_to_water
from baselines.local_cells import boundary_weights, descent_targets, local_partition, view_positions, with_density
from baselines.policy import Actions, Observations
from flowcov_env.currents import ZeroCurrent
from flowcov_env.density import gaussian_kernels
from flowcov_env.scenarios import ScenarioConfig
from flowcov_env.validation import FieldError, check_fields

FloatArray = NDArray[np.float64]

__all__ = [
    "AdaptiveCoverageConfig",
    "PRESETS",
    "preset_for",
    "CoverageController",
    "EstimatedCentroids",
    "TrueCentroids",
    "AdaptiveCoveragePolicy",
    "ADAPTIVE_INFORMATION",
]


@dataclass(frozen=True)
class AdaptiveCoverageConfig:
    """Everything the controller is tuned by (frozen; see each section's class for units).

    Attributes:
        guidance: the kinematic law (19) and its guards.
        estimator: the density estimate (Lemma 2).
        backstepping: the adaptive backstepping (40)/(44).
        notes: how the numbers were chosen.
    """

    guidance: GuidanceConfig
    estimator: EstimatorConfig
    backstepping: BacksteppingConfig
    notes: str = ""

    def __post_init__(self) -> None:
        check_fields(self)

    def replace(self, **sections: Any) -> AdaptiveCoverageConfig:
        """A copy with sections replaced or updated by dict (``guidance={"k3": 0.0}``); an error in a section
        names it (``AdaptiveCoverageConfig.guidance.k1: GuidanceConfig.k1 must be ...``).
        """
        changes = {}
        for name, value in sections.items():
            current = getattr(self, name)
            try:
                changes[name] = dataclasses.replace(current, **value) if isinstance(value, dict) else value
            except FieldError as error:
                raise error.within("AdaptiveCoverageConfig.", name) from None
        return dataclasses.replace(self, **changes)


def _cybership_config() -> AdaptiveCoverageConfig:
    # CyberShip II (m_u = 25.8 kg, m_r = 2.76 kg·m², d_r = 1.9): τ_max = 1 N gives 0.039 m/s² at most, so
    # k₄ = 2 N/(m/s) saturates only for |z₁| > 0.5 m/s; the yaw loop (k₅ = 2, d_r = 1.9) stays stable under
    # the 1 s zero-order hold (discrete pole ≈ 0.5 − 0.26·k₅/… > −1). Γ makes each Θ entry reach its
    # order of magnitude in ~100 s for typical regressors. Estimator: the paper's γ = 3000 and c_F = 1 in
    # the paper's km, with the region's length unit L = side/10 = 6 m (γ·L², c_F/L³), ξ = 1.
    length_unit = 6.0
    return AdaptiveCoverageConfig(
        guidance=GuidanceConfig(
            k1=0.1,
            k2=0.3,
            k3=1.3 * length_unit,
            speed_max=1.0,
            yaw_rate_max=0.5,
            arrival_radius=1.0,
            departure_radius=2.5,
            station_gain=0.1,
            station_speed_max=0.3,
            hold_speed=0.02,
            turn_slowdown=True,
        ),
        estimator=EstimatorConfig(gamma=3000.0, xi=1.0, f_gain=1.0, zeta=0.0, a_min=0.02).rescaled(length_unit),
        backstepping=BacksteppingConfig(
            k4=2.0,
            k5=2.0,
            gamma=(100.0, 200.0, 20.0, 3.0, 0.2, 1.0),
            theta_initial=(0.0,) * 6,
            theta_lower=(0.0, 0.0, -100.0, 0.0, 0.0, 0.0),
            theta_upper=(100.0, 100.0, 100.0, 10.0, 5.0, 10.0),
            beta_weight=1.0,
            derivative_time_constant=1.0,
            alpha_dot_max=(0.2, 1.0),
        ),
        notes="CyberShip II gains designed for the 1 s decision period; estimator = paper's, rescaled to L = 6 m",
    )


def _zuo2016_config() -> AdaptiveCoverageConfig:
    # The paper's §5 gains, with the rescaling units and the vessel demand:
    # * k1 = 0.4, k2 = 0.8: rates (1/s), independent of the length unit: kept.
    # * k3 = 1.3: a speed per density, and density ∝ 1/length, so ×1000 for lengths in m.
    # * γ = 3000, c_F = 1 (km): ×1000² and /1000³ for m (see baselines.estimator).
    # * k4 = 1000 N·s/m: kept (surge bandwidth k4/m_u = 0.076/s on the 13 t ASV_10M).
    # * k5 = 500 N·m·s is ~1/40 of this hull's own yaw damping (d_r = 21 790) and gives the yaw loop a
    #   bandwidth of 0.006/s, far below the heading loop's k2 = 0.8/s that backstepping needs it to beat;
    #   with Θ̂(0) = 0 the helm then has no authority. k5 = 1.2·10⁵ N·m·s (×240): yaw bandwidth
    #   (d_r + k5)/m_r = 1.6/s, zero-order-hold pole at Δ = 1 s ≈ −0.4 (stable below k5 ≈ 1.8·10⁵).
    # * Γ: the first six entries of the paper's diag{10, 20, 30, 1.3, 3.5, 3.6, 5.2, 4.9}·10³, without the
    #   factor 10³: as printed, θ̂_d_u (true 130 kg/s) moves by 3500 kg/s per second per unit regressor and
    #   winds into its bound within a second (then τ_u stays at full thrust); without it d_u adapts in ~100 s.
    #   Θ̂(0) = 0, Λ(0) = λ(0) = 0 (the paper's J(0) = 0).
    # * guards: speed bound 3 m/s (= the metric's U), yaw rate ≤ 0.2 rad/s and ≤ 0.1 m/s² / u (turn radius
    #   ≥ 90 m at 3 m/s), arrival radius 60 m (0.4 grid cell), station keeping with k_s = 0.01/s.
    # * Θ̂ is projected on [0, 3×] the ASV_10M nominal values (±3|m_uv|), the prior of the vessel class.
    length_unit = 1000.0
    nominal = np.array([13209.6, 17305.6, 4096.0, 90439.7, 130.3, 21792.5])
    return AdaptiveCoverageConfig(
        guidance=GuidanceConfig(
            k1=0.4,
            k2=0.8,
            k3=1.3 * length_unit,
            speed_max=3.0,
            yaw_rate_max=0.2,
            arrival_radius=60.0,
            departure_radius=150.0,
            station_gain=0.01,
            station_speed_max=0.5,
            hold_speed=0.05,
            turn_slowdown=True,
            lateral_accel_max=0.1,
        ),
        estimator=EstimatorConfig(gamma=3000.0, xi=1.0, f_gain=1.0, zeta=0.0, a_min=0.02).rescaled(length_unit),
        backstepping=BacksteppingConfig(
            k4=1000.0,
            k5=1.2e5,
            gamma=(10.0, 20.0, 30.0, 1.3, 3.5, 3.6),
            theta_initial=(0.0,) * 6,
            theta_lower=(0.0, 0.0, -3 * nominal[2], 0.0, 0.0, 0.0),
            theta_upper=tuple(float(x) for x in 3 * nominal),
            beta_weight=1.0,
            derivative_time_constant=2.0,
            alpha_dot_max=(0.2, 0.2),
        ),
        notes="the paper's §5 gains, rescaled from its km to m where units demand; k5 scaled to the hull",
    )


def _cybership_current_config() -> AdaptiveCoverageConfig:
    # Inside its arrival radius a vessel follows its moving centroid at the station-keeping gain, so the
    # fleet's motion is continuous Lloyd, ṗ ≈ k_s(C(p) − p), which nears the fixed point only at k_s(1 − ρ),
    # ρ ≲ 1 the contraction of the centroid map. With k_s = 0.1/s the fleet on `default` was still converging
    # at 400 s: final H/H_CVT 1.124 (seeds 0–5), and Lloyd's iteration from the final positions moved vessels
    # by up to 10 m. Bow into the current, the hull holds a point firmly, so k_s = 0.5/s (ground speed ≤ 0.5
    # m/s) and k₁ = 0.3/s: final H/H_CVT 1.033. In still water the same gains limit-cycle (holding a point
    # there means turning on the spot: final e 1.6 m, H/H_CVT 1.04), so still water keeps k_s = 0.1/s.
    still = _cybership_config()
    return dataclasses.replace(
        still.replace(guidance={"k1": 0.3, "station_gain": 0.5, "station_speed_max": 0.5}),
        notes="CyberShip II gains for a current: stiffer station keeping (k_s = 0.5/s, k1 = 0.3/s); estimator "
        "and backstepping as in still water",
    )


#: Presets per scenario name; other scenarios get one by whether they have a current (:func:`preset_for`).
PRESETS: dict[str, AdaptiveCoverageConfig] = {
    "default": _cybership_current_config(),
    "still_water": _cybership_config(),
    "gauss_markov": _cybership_current_config(),
    "zuo2016": _zuo2016_config(),
    "dataset": _zuo2016_config(),  # the same 10 m ASV at km scale
}


def preset_for(scenario: str | ScenarioConfig) -> AdaptiveCoverageConfig:
    """The preset of a scenario by name; a config of another name gets the CyberShip preset for a current
    (``default``'s) unless its current is zero (``still_water``'s), and a bare unknown name ``default``'s.
    """
    if isinstance(scenario, str):
        return PRESETS.get(scenario, PRESETS["default"])
    if scenario.name in PRESETS:
        return PRESETS[scenario.name]
    return PRESETS["still_water" if isinstance(scenario.current, ZeroCurrent) else "default"]


class TargetSource(Protocol):
    """Where a controller's targets come from (estimated or true centroids)."""

    def reset(self, env: Any) -> None: ...

    def update(self, parts: dict[str, FloatArray], dt: float) -> tuple[FloatArray, FloatArray]:
        """Targets (n, 2) m and density errors φ̃ (n,) from the unpacked observations."""


class EstimatedCentroids:
    """Targets Ĉ_i from each vessel's own density estimate and its own view of its cell (steps 2–3).

    With ``target="descent"`` the target is instead the H-descent point p_i − ∇_{p_i}Ĥ_i / 2M̂_i of the same
    cell and estimate (:func:`baselines.local_cells.descent_targets`): Ĉ_i in a Euclidean scenario, and
    in a current the point that lowers the warped cost rather than the warped centroid (not the paper's).
    """

    def __init__(self, config: EstimatorConfig, target: str = "centroid") -> None:
        if target not in ("centroid", "descent"):
            raise ValueError(f"target must be 'centroid' or 'descent', got {target!r}")
        self.target = target
        self.config = config
        self.estimator: DensityEstimator | None = None

    def reset(self, env: Any) -> None:
        centres, sigmas, _ = env.kernel_parameters  # the basis K only; the true weights are not read
        self._centres, self._sigmas = np.asarray(centres), np.asarray(sigmas)
        self._grid = env.grid
        self._points = env.grid.points
        self._metric = env.config.metric
        self._grid_kernels = gaussian_kernels(self._points, self._centres, self._sigmas)  # (C, m)
        self._kernel_moments = (self._grid_kernels[:, :, None] * self._points[:, None, :]).reshape(
            len(self._points), -1
        )
        self.n_vessels = env.config.n_vessels
        self.estimator = DensityEstimator(self.config, self.n_vessels, self._centres.shape[0])
        self.view = None
        self.estimated_mass = np.zeros(self.n_vessels)

    def estimated_density(self) -> FloatArray:
        """φ̂_i on the grid, (n, C)."""
        assert self.estimator is not None
        return self.estimator.density_on(self._grid_kernels)

    def update(self, parts: dict[str, FloatArray], dt: float) -> tuple[FloatArray, FloatArray]:
        estimator = self.estimator
        assert estimator is not None, "reset(env) first"
        position, measured, current = parts["position"], parts["density"], parts["current"]
        kernels_here = gaussian_kernels(position, self._centres, self._sigmas)  # (n, m)
        estimator.record(kernels_here, measured, dt)
        positions = view_positions(position, parts["neighbours"])
        view = local_partition(positions, current, self._metric, self._grid, self.estimated_density())
        # F_i from the cell and the estimate before this update: ∫_{V_i} K(q)(q − p_i)ᵀ dq, as two products
        cell = view.own_mask * self._grid.cell_area  # (n, C)
        first_moment = (cell @ self._kernel_moments).reshape(-1, self._centres.shape[0], 2) - (
            cell @ self._grid_kernels
        )[:, :, None] * position[:, None, :]
        f_matrix = estimator.f_matrix(first_moment, view.mass)
        # neighbours: boundary weights in the view, identities by the broadcast positions
        lengths = boundary_weights(view.stats.labels, self._grid, self.n_vessels)[:, 1:]  # (n, n−1)
        distance = np.linalg.norm(positions[:, 1:, None, :] - position[None, None, :, :], axis=-1)  # (n, n−1, n)
        who = np.argmin(distance, axis=-1)
        neighbour_estimates = estimator.weights[who]  # (n, n−1, m), the previous decision's broadcast
        estimator.update(dt, f_matrix, lengths, neighbour_estimates)
        density = self.estimated_density()
        self.view = with_density(view, density, self._grid)
        self.estimated_mass = self.view.mass
        error = np.einsum("nm,nm->n", kernels_here, estimator.weights) - measured
        if self.target == "descent" and self._metric.kind == "warped":
            return descent_targets(self.view, current, self._metric, self._grid, density, self._points), error
        return self.view.centroid, error


class TrueCentroids:
    """Clairvoyant targets: each vessel's true cell centroid from the env's own partition (privileged)."""

    def reset(self, env: Any) -> None:
        self._env = env

    def update(self, parts: dict[str, FloatArray], dt: float) -> tuple[FloatArray, FloatArray]:
        centroids = self._env.partition_statistics().centroids
        return np.asarray(centroids, dtype=np.float64), np.zeros(centroids.shape[0])


class CoverageController:
    """Target source → guidance (19) → backstepping (40)/(44) → normalised thrust action, per vessel.

    Args:
        env: the :class:`flowcov_env.FlowCoverageEnv` it controls (``action_mode="thrust"``).
        config: gains; the scenario's preset by default.
        source: the target source (:class:`EstimatedCentroids` with the config's estimator by default).
        name: the policy's name in tables.
        information: what it uses, for tables.
    """

    def __init__(
        self,
        env: Any,
        config: AdaptiveCoverageConfig | None = None,
        source: TargetSource | None = None,
        name: str = "adaptive",
        information: str = "",
    ) -> None:
        if env.config.action_mode != "thrust":
            raise ValueError("the coverage controller outputs thrust and torque: use action_mode='thrust'")
        self.env = env
        self.config = preset_for(env.config) if config is None else config
        self.source = EstimatedCentroids(self.config.estimator) if source is None else source
        self.name = name
        self.information = information
        vessel = env.config.vessel
        self._limits = np.array([vessel.thrust_max, vessel.torque_max])
        self._dt = float(env.config.control_period)
        x_min, x_max, y_min, y_max = env.region
        half = 0.5 * np.array([(x_max - x_min) / env.grid.cells_x, (y_max - y_min) / env.grid.cells_y])
        self._target_box = (np.array([x_min, y_min]) + half, np.array([x_max, y_max]) - half)
        self._shore = Shore.of(env.config.current, env.grid)  # None without land
        # a target projected off the land keeps the departure radius (the farthest a station-keeping vessel
        # strays from its target before it cruises back) plus half a cell clear of the coast
        self._coast_margin = default_margin(env.grid) + self.config.guidance.departure_radius
        self.low_level = AdaptiveBackstepping(self.config.backstepping, env.config.n_vessels, self._limits)
        self.diagnostics: dict[str, FloatArray] = {}
        self._mode: NDArray[np.int64] | None = None

    def reset(self, seed: int | None = None) -> None:
        """Start an episode (after ``env.reset``): clear the estimator, Θ̂ and the filters."""
        self.source.reset(self.env)
        self.low_level.reset()
        self._mode = None
        self.diagnostics = {}

    def act(self, observations: Observations) -> Actions:
        env = self.env
        agents = [a for a in env.possible_agents if a in observations]
        if len(agents) != len(env.possible_agents):
            raise ValueError("the coverage controller needs every vessel's observation (vessels never leave)")
        stacked = np.stack([observations[a] for a in agents])
        parts = env.observation_layout.unpack(stacked, env.observation_scales)
        target, density_error = self.source.update(parts, self._dt)
        # a vessel whose cell is empty (e.g. swept outside Q) gets its own position as "centroid" from
        # cell_statistics and would hold station there; every target is kept inside Q (by half a grid
        # spacing, which never moves a true centroid: it is a weighted mean of grid points)
        target = np.clip(target, self._target_box[0], self._target_box[1])
        # a target on land (a cell wrapping round an island, an estimated cell that ignores the land) goes to
        # the nearest coast point, the coast margin out to sea (baselines.land)
        target = project_to_water(target, self._shore, self._coast_margin, self._target_box)
        heading, body = parts["heading"], parts["body_velocity"]
        out = guidance(
            self.config.guidance,
            parts["position"],
            heading,
            body[:, 1],
            parts["current"],
            target,
            density_error,
            self._mode,
            surge=body[:, 0],
        )
        self._mode = out.mode
        alpha_dot = self.low_level.filter_derivative(out.alpha, out.mode, self._dt)
        tau = self.low_level.step(body, out.alpha, alpha_dot, out.heading_error, out.cross_term, self._dt)
        action = np.nan_to_num(tau / self._limits, nan=0.0, posinf=1.0, neginf=-1.0).astype(np.float32)
        self.diagnostics = {
            "target": target,
            "distance": out.distance,
            "heading_error": out.heading_error,
            "station": out.mode == STATION,
            "alpha": out.alpha,
            "z": self.low_level.z.copy(),
            "theta_hat": self.low_level.theta_hat.copy(),
            "tau": tau,
        }
        if isinstance(self.source, EstimatedCentroids) and self.source.estimator is not None:
            self.diagnostics["weights"] = self.source.estimator.weights.copy()
            self.diagnostics["estimated_mass"] = self.source.estimated_mass.copy()
        return {agent: action[i] for i, agent in enumerate(agents)}


ADAPTIVE_INFORMATION = (
    "own state, measured current and density, others' relative positions (obs); kernel basis K, Q, U, Δ; "
    "vessel parameters unknown (adapted)"
)


class AdaptiveCoveragePolicy(CoverageController):
    """The paper's controller: estimated centroids, guidance (19), adaptive backstepping with Θ̂(0) from the preset.

    Args:
        env: the env it controls.
        config: gains (the scenario's preset by default).
        target: ``"centroid"`` (the paper's Ĉ_i) or ``"descent"`` (the H-descent point of the same estimated
            cell, policy ``adaptive_descent``; identical in a Euclidean scenario).
    """

    def __init__(self, env: Any, config: AdaptiveCoverageConfig | None = None, target: str = "centroid") -> None:
        config = preset_for(env.config) if config is None else config
        information = ADAPTIVE_INFORMATION
        if config.estimator.zeta > 0:
            information += "; neighbours' estimates â_j shared (consensus ζ)"
        name = "adaptive" if target == "centroid" else "adaptive_descent"
        super().__init__(env, config, EstimatedCentroids(config.estimator, target), name=name, information=information)


def known_parameter_config(config: AdaptiveCoverageConfig, env: Any) -> AdaptiveCoverageConfig:
    """The same gains with Θ̂ fixed at the vessel's nominal parameters (no adaptation)."""
    theta = tuple(float(x) for x in theta_of(env.config.vessel.coefficients))
    return config.replace(
        backstepping={
            "theta_initial": theta,
            "adapt": False,
            "theta_lower": tuple(min(a, b) for a, b in zip(theta, config.backstepping.theta_lower, strict=True)),
            "theta_upper": tuple(max(a, b) for a, b in zip(theta, config.backstepping.theta_upper, strict=True)),
        }
    )


del math
