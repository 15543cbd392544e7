"""The density of interest φ(q) = K(q)ᵀa, a Gaussian mixture, (11) and docs/model.md §1.

K_j(q) = exp(−‖q − μ_j‖² / (2σ_j²)) / (σ_j √(2π)), the paper's normalisation (one-dimensional, kept as
printed so the §5 numbers mean what they say). Lengths are in m; φ is in (mass units)/m² per unit of
weight, and only ratios of H matter.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env._numba import njit, prange
from flowcov_env.validation import check_fields, require, require_non_negative, require_positive

FloatArray = NDArray[np.float64]

__all__ = ["DensityConfig", "ZUO2016_SIGMAS_KM", "gaussian_kernels", "mixture_density", "grid_centres"]

#: Largest kernel weight a_j accepted: H is a sum of weight × squared distance × area, and only ratios matter.
MAX_WEIGHT = 1e12

#: σ_j of the §5 preset, in km on the paper's 10 km × 10 km region (docs/model.md §1).
ZUO2016_SIGMAS_KM = (2.0, 2.3, 2.4, 2.6, 3.6, 2.9, 2.6, 1.5, 3.0)


def grid_centres(region: tuple[float, float, float, float], rows: int, cols: int) -> FloatArray:
    """Centres of a rows × cols split of the region, row-major from the lower-left corner, (rows·cols, 2) m."""
    x_min, x_max, y_min, y_max = region
    xs = x_min + (np.arange(cols) + 0.5) * (x_max - x_min) / cols
    ys = y_min + (np.arange(rows) + 0.5) * (y_max - y_min) / rows
    return np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1).reshape(-1, 2)


@functools.lru_cache(maxsize=64)
def _fixed_centres(region: tuple[float, float, float, float], rows: int, cols: int) -> FloatArray:
    """:func:`grid_centres`, computed once per split (read-only: callers copy)."""
    centres = grid_centres(region, rows, cols)
    centres.setflags(write=False)
    return centres


_SQRT_2PI = math.sqrt(2.0 * math.pi)


def kernel_value(squared, sigma):
    """K_j = exp(−‖q − μ_j‖² / (2σ_j²)) / (σ_j √(2π)) from the squared distance, for arrays and scalars."""
    return np.exp(-squared / (2.0 * sigma**2)) / (sigma * _SQRT_2PI)


def gaussian_kernels(points: FloatArray, centres: FloatArray, sigmas: FloatArray) -> FloatArray:
    """K(q) at ``points`` (..., P, 2) for kernels ``centres`` (..., m, 2) and ``sigmas`` (m,): (..., P, m)."""
    squared = np.sum((points[..., :, None, :] - centres[..., None, :, :]) ** 2, axis=-1)
    return kernel_value(squared, sigmas)


def mixture_density(points: FloatArray, centres: FloatArray, sigmas: FloatArray, weights: FloatArray) -> FloatArray:
    """φ(q) = K(q)ᵀa at ``points`` (..., P, 2) with weights (..., m): (..., P)."""
    return np.einsum("...pm,...m->...p", gaussian_kernels(points, centres, sigmas), weights)


@dataclass(frozen=True)
class DensityConfig:
    """How a scenario draws its density each episode.

    The kernel centres are the cells of a ``rows × cols`` split of Q (the §5 preset is 3 × 3); the
    kernel widths σ_j are given as fractions of the region's longer side (the §5 σ in km over 10 km).

    Attributes:
        rows: kernel rows.
        cols: kernel columns.
        sigma_fractions: σ_j / (longer side of Q), one per kernel.
        weights: a_j (dimensionless, 0 ≤ a_j ≤ 1e12, not all 0), used unless ``random_weights``.
        random_weights: draw a_j ~ U(weight_range) per episode (seeded).
        weight_range: (low, high) for random weights, 0 ≤ low ≤ high.
        centre_jitter: each centre moves by U(−j, j)·(cell size) per axis per episode, 0 ≤ j ≤ 0.5.
    """

    rows: int = 3
    cols: int = 3
    sigma_fractions: tuple[float, ...] = tuple(s / 10.0 for s in ZUO2016_SIGMAS_KM)
    weights: tuple[float, ...] = (1.0,) * 9
    random_weights: bool = False
    weight_range: tuple[float, float] = (0.2, 1.0)
    centre_jitter: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self)
        require_positive(self, "rows", "cols")
        m = self.rows * self.cols
        for name in ("sigma_fractions", "weights"):
            require(
                self, len(getattr(self, name)) == m, name, f"{m} values, one per kernel ({self.rows} × {self.cols})"
            )
        require_positive(self, "sigma_fractions")
        require_non_negative(self, "weights", "weight_range")
        for name in ("weights", "weight_range"):  # only ratios matter; huge values overflow H's sums
            require(self, max(getattr(self, name)) <= MAX_WEIGHT, name, f"at most {MAX_WEIGHT:g} (only ratios matter)")
        require(self, max(self.weights) > 0, "weights", "not all 0")
        low, high = self.weight_range
        require(self, low <= high and high > 0, "weight_range", "(low, high) with 0 ≤ low ≤ high, high > 0")
        require(self, 0 <= self.centre_jitter <= 0.5, "centre_jitter", "in [0, 0.5]")

    @property
    def n_kernels(self) -> int:
        return self.rows * self.cols

    def sigmas(self, region: tuple[float, float, float, float]) -> FloatArray:
        """σ_j in m for ``region``."""
        side = max(region[1] - region[0], region[3] - region[2])
        return np.asarray(self.sigma_fractions, dtype=np.float64) * side

    def sample(
        self, region: tuple[float, float, float, float], rng: np.random.Generator, batch_shape: tuple[int, ...] = ()
    ) -> tuple[FloatArray, FloatArray]:
        """Centres (*batch, m, 2) in m and weights (*batch, m) for one episode per batch entry."""
        centres = np.broadcast_to(
            _fixed_centres(tuple(region), self.rows, self.cols), batch_shape + (self.n_kernels, 2)
        ).copy()
        if self.centre_jitter > 0:
            cell = np.array([(region[1] - region[0]) / self.cols, (region[3] - region[2]) / self.rows])
            centres += rng.uniform(-self.centre_jitter, self.centre_jitter, centres.shape) * cell
        if self.random_weights:
            weights = rng.uniform(*self.weight_range, size=batch_shape + (self.n_kernels,))
        else:
            weights = np.broadcast_to(
                np.asarray(self.weights, dtype=np.float64), batch_shape + (self.n_kernels,)
            ).copy()
        return centres, weights


_kernel_value = njit(inline="always")(kernel_value)


@njit(inline="always")
def _mixture_density_copy(b, points, centres, sigmas, weights, out):
    for p in range(points.shape[1]):
        total = 0.0
        for j in range(centres.shape[1]):
            dx = points[b, p, 0] - centres[b, j, 0]
            dy = points[b, p, 1] - centres[b, j, 1]
            total += _kernel_value(dx * dx + dy * dy, sigmas[j]) * weights[b, j]
        out[b, p] = total


@njit
def mixture_density_kernel(points, centres, sigmas, weights, out):
    """:func:`mixture_density` for one batch axis: points (B, P, 2), centres (B, m, 2), weights (B, m) -> out (B, P)."""
    for b in range(points.shape[0]):
        _mixture_density_copy(b, points, centres, sigmas, weights, out)


@njit(parallel=True)
def mixture_density_parallel(points, centres, sigmas, weights, out):
    """:func:`mixture_density_kernel` with the copies spread over the cores (the same values)."""
    for b in prange(points.shape[0]):
        _mixture_density_copy(b, points, centres, sigmas, weights, out)
