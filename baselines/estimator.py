r"""The online density estimate of Lemma 2 (docs/model.md §5), per vessel, in the Λ/λ form.

Each vessel i measures φ(p_i) where it is and keeps

.. math::

    Λ_i = \int_0^t ω K(p_i)K(p_i)^T dτ, \qquad λ_i = \int_0^t ω K(p_i) φ(p_i) dτ,

    \dot{\hat a}_{pre,i} = -c_F F_i \hat a_i - γ(Λ_i \hat a_i - λ_i) - ζ \sum_{j∈N_i} l_{ij}(\hat a_i - \hat a_j),

    \dot{\hat a}_i = Ξ(\dot{\hat a}_{pre,i} - I_{proj,i}\dot{\hat a}_{pre,i}),

with F_i = [∫_{W_i} K (q − p_i)ᵀ dq][∫_{W_i} (q − p_i) Kᵀ dq] / ∫_{W_i} φ̂_i dq and Ξ = ξ·I.

**Discretisation.** The data (Λ, λ) are accumulated by the rectangle rule at the control period Δ. The
weight ODE is stiff (γΛ grows with time), so it is advanced by one backward-Euler step per period,
``(I + Δξ(c_F F + γΛ + ζ Σ l_ij I)) â⁺ = â + Δξ(γλ + ζ Σ l_ij â_j)``, with the neighbours' â_j of the
previous period (a Jacobi step, stable for any gains), followed by the projection (16) in its discrete
form: components below a_min are set to a_min (the projected step of a box constraint, which is what
zeroing the outward rate of (16) does in continuous time). With ζ = 0 this is the paper's (14).

**Units.** F has units of (length)³ per unit of weight and γΛ of (length)⁻² · s · γ, so the paper's
numbers (γ = 3000, c_F = 1, in km) carry over to a region in m with the length unit L (m per paper km):
γ_SI = γ·L², c_F,SI = c_F·L⁻³ (see :meth:`EstimatorConfig.rescaled`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env.validation import check_fields, require, require_non_negative, require_positive

FloatArray = NDArray[np.float64]

__all__ = ["EstimatorConfig", "DensityEstimator"]


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the online density estimate (Lemma 2), SI units.

    Attributes:
        gamma: γ, weight of the data term, s⁻¹ per (K² · s) (scales as length²).
        xi: Ξ = ξ·I, the adaptation gain (1/s in the discretised law).
        f_gain: c_F, the coefficient of F_i (1 in the paper's km units; scales as length⁻³).
        zeta: ζ, consensus gain with the Voronoi neighbours (0 is the paper's law; > 0 needs the
            neighbours' estimates, shared by communication).
        a_min: lower bound of every weight, projection (16) (≥ 0).
        omega: ω, the sampling weight (constant, > 0).
        initial: â_i(0): a number for every weight, or ``None`` for the uniform weights that fit the
            vessel's first measurement, â(0) = φ(p_i(0)) / Σ_j K_j(p_i(0)).
    """

    gamma: float = 3000.0
    xi: float = 1.0
    f_gain: float = 1.0
    zeta: float = 0.0
    a_min: float = 0.02
    omega: float = 1.0
    initial: float | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        require_non_negative(self, "gamma", "xi", "f_gain", "zeta", "a_min")
        require_positive(self, "omega")
        require(self, self.initial is None or self.initial >= self.a_min, "initial", "None or ≥ a_min")

    def rescaled(self, length_unit_m: float) -> EstimatorConfig:
        """The same law for lengths in m when these numbers were stated per ``length_unit_m`` metres."""
        return dataclasses.replace(self, gamma=self.gamma * length_unit_m**2, f_gain=self.f_gain / length_unit_m**3)


class DensityEstimator:
    """Λ_i, λ_i and â_i of n vessels (stacked; row i uses only vessel i's data and its neighbours' â_j).

    Args:
        config: the law's settings.
        n_vessels: n.
        n_kernels: m.
    """

    def __init__(self, config: EstimatorConfig, n_vessels: int, n_kernels: int) -> None:
        self.config = config
        self.n_vessels = n_vessels
        self.n_kernels = n_kernels
        self.reset()

    def reset(self) -> None:
        n, m = self.n_vessels, self.n_kernels
        self.data_matrix = np.zeros((n, m, m))  # Λ_i
        self.data_vector = np.zeros((n, m))  # λ_i
        self.weights = np.full((n, m), np.nan)  # â_i, set by the first measurement
        self.samples = 0

    def initialise(self, kernels_at_vessel: FloatArray, measured: FloatArray) -> None:
        """â_i(0) from the configured value or from the first measurement (see :class:`EstimatorConfig`)."""
        if self.config.initial is not None:
            self.weights = np.full((self.n_vessels, self.n_kernels), float(self.config.initial))
        else:
            level = measured / np.maximum(kernels_at_vessel.sum(axis=-1), 1e-300)
            self.weights = np.repeat(np.maximum(level, self.config.a_min)[:, None], self.n_kernels, axis=1)

    def record(self, kernels_at_vessel: FloatArray, measured: FloatArray, dt: float) -> None:
        """Accumulate Λ_i, λ_i with the samples K(p_i) (n, m) and φ(p_i) (n,) over ``dt`` s."""
        if np.isnan(self.weights).any():
            self.initialise(kernels_at_vessel, measured)
        w = self.config.omega * dt
        self.data_matrix += w * kernels_at_vessel[:, :, None] * kernels_at_vessel[:, None, :]
        self.data_vector += w * kernels_at_vessel * measured[:, None]
        self.samples += 1

    @staticmethod
    def f_matrix(first_moment: FloatArray, estimated_mass: FloatArray) -> FloatArray:
        """F_i = G_i G_iᵀ / M̂_i from G_i = ∫_{W_i} K (q − p_i)ᵀ dq (n, m, 2) and M̂_i (n,)."""
        safe_mass = np.maximum(estimated_mass, 1e-300)
        return np.einsum("nak,nbk->nab", first_moment, first_moment) / safe_mass[:, None, None]

    def update(
        self,
        dt: float,
        f_matrix: FloatArray | None = None,
        neighbour_weights: FloatArray | None = None,
        neighbour_estimates: FloatArray | None = None,
    ) -> FloatArray:
        """One backward-Euler step of the weight law; returns the new â (n, m).

        Args:
            dt: the control period Δ, s.
            f_matrix: (n, m, m) F_i, or None to leave the F term out.
            neighbour_weights: (n, J) l_ij of each vessel's neighbours (0 for none).
            neighbour_estimates: (n, J, m) the neighbours' â_j (previous period).
        """
        config, n, m = self.config, self.n_vessels, self.n_kernels
        step = dt * config.xi
        system = np.broadcast_to(np.eye(m), (n, m, m)) + step * config.gamma * self.data_matrix
        rhs = self.weights + step * config.gamma * self.data_vector
        if f_matrix is not None and config.f_gain > 0:
            system = system + step * config.f_gain * f_matrix
        if config.zeta > 0 and neighbour_weights is not None and neighbour_estimates is not None:
            total = neighbour_weights.sum(axis=-1)
            system = system + (step * config.zeta * total)[:, None, None] * np.eye(m)
            rhs = rhs + step * config.zeta * np.einsum("nj,njm->nm", neighbour_weights, neighbour_estimates)
        new = np.linalg.solve(system, rhs[..., None])[..., 0]
        self.weights = np.maximum(new, config.a_min)
        return self.weights

    def density_on(self, kernels: FloatArray) -> FloatArray:
        """φ̂_i at points where the kernels are ``kernels`` (P, m): (n, P)."""
        return self.weights @ kernels.T
