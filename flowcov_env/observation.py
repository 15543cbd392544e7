"""Per-vessel observations: one flat vector whose layout is defined here and only here.

Build with :func:`build_observations` (any leading batch axes), read by name with
:meth:`ObservationLayout.unpack`, which also undoes the normalisation, so a policy never slices by a
magic index and gets physical units back (m, rad, m/s, rad/s).

Normalisation scales (all from the scenario): positions by the half-sides of Q around its centre
(Q maps to [−1, 1]²), relative positions by the longer half-side, body speeds by the full-thrust surge
speed, yaw rate by the full-torque yaw rate, the current by the metric speed U, the density by its peak
on the grid, time by the episode length. Every feature is then clipped to the bounds in
:attr:`ObservationLayout.features`, which are also the observation space's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["ObservationLayout", "ObservationScales", "build_observations", "FAR_BOUND"]

#: Normalised positions, speeds and the current are clipped to ±FAR_BOUND (a vessel 1.5 sides outside Q,
#: or 4 × its full-thrust speed); relative positions to twice that.
FAR_BOUND = 4.0


@dataclass(frozen=True)
class ObservationScales:
    """Divisors that map physical quantities into the observation (units in the names)."""

    centre_m: tuple[float, float]
    half_extent_m: tuple[float, float]
    relative_m: float
    speed_mps: float
    yaw_rate_radps: float
    current_mps: float
    density_peak: float
    episode_cycles: int


@dataclass(frozen=True)
class ObservationLayout:
    """Ordered features of one vessel's observation: (name, width) pairs and the slices they occupy.

    Features, in order:
      ``position`` (2) own (x, y) mapped to [−1, 1]² over Q;
      ``heading`` (2) (cos ψ, sin ψ);
      ``body_velocity`` (3) (u, v) / u_max and r / r_max;
      ``current`` (2) w at the vessel / U;
      ``density`` (1) φ at the vessel / max φ;
      ``neighbours`` (2(n−1)) the other vessels' positions relative to this one, nearest first, / half-side;
      ``time`` (1) decisions taken / max_cycles;
      ``centroid`` (2, optional) own cell's true-density centroid relative to the vessel, / half-side.
    """

    n_vessels: int
    extras: tuple[str, ...] = ()

    @property
    def features(self) -> tuple[tuple[str, int, float, float], ...]:
        """(name, width, low, high): the clipping bounds, which are also the observation space's."""
        far = FAR_BOUND
        base = (("position", 2, -far, far), ("heading", 2, -1.0, 1.0), ("body_velocity", 3, -far, far),
                ("current", 2, -far, far), ("density", 1, 0.0, 1.0),
                ("neighbours", 2 * (self.n_vessels - 1), -2 * far, 2 * far), ("time", 1, 0.0, 1.0))
        return base + tuple((name, 2, -2 * far, 2 * far) for name in ("centroid",) if name in self.extras)

    def bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Per-entry low and high of the observation vector (float32)."""
        low = np.concatenate([np.full(width, lo) for _, width, lo, _ in self.features]).astype(np.float32)
        high = np.concatenate([np.full(width, hi) for _, width, _, hi in self.features]).astype(np.float32)
        return low, high

    @property
    def size(self) -> int:
        return sum(feature[1] for feature in self.features)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, width, _, _ in self.features:
            out[name] = slice(start, start + width)
            start += width
        return out

    def unpack(self, observation: FloatArray, scales: ObservationScales) -> dict[str, FloatArray]:
        """Physical quantities from observations (..., size): m, rad, m/s, rad/s, density units, cycles."""
        obs = np.asarray(observation, dtype=np.float64)
        parts = {name: obs[..., s] for name, s in self.slices().items()}
        out = {
            "position": np.asarray(scales.centre_m) + parts["position"] * np.asarray(scales.half_extent_m),
            "heading": np.arctan2(parts["heading"][..., 1], parts["heading"][..., 0]),
            "body_velocity": parts["body_velocity"] * np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps]),
            "current": parts["current"] * scales.current_mps,
            "density": parts["density"][..., 0] * scales.density_peak,
            "neighbours": parts["neighbours"].reshape(obs.shape[:-1] + (self.n_vessels - 1, 2)) * scales.relative_m,
            "time": parts["time"][..., 0] * scales.episode_cycles,
        }
        if "centroid" in parts:
            out["centroid"] = out["position"] + parts["centroid"] * scales.relative_m
        return out


def build_observations(
    layout: ObservationLayout,
    scales: ObservationScales,
    eta: FloatArray,
    nu: FloatArray,
    current: FloatArray,
    density: FloatArray,
    cycle: FloatArray | int,
    centroids: FloatArray | None = None,
) -> FloatArray:
    """Observations (*batch, n, size) as float32.

    Args:
        eta: (*batch, n, 3) positions (m) and headings (rad).
        nu: (*batch, n, 3) body velocities.
        current: (*batch, n, 2) w at each vessel, m/s.
        density: (*batch, n) φ at each vessel.
        cycle: decisions taken so far, scalar or (*batch,).
        centroids: (*batch, n, 2) true-density cell centroids (needed when ``"centroid"`` is an extra).
    """
    n = layout.n_vessels
    positions = eta[..., :2]
    batch_shape = eta.shape[:-2]
    rel = positions[..., None, :, :] - positions[..., :, None, :]  # [i, j] = p_j − p_i
    distance = np.einsum("...k,...k->...", rel, rel)
    distance[..., np.arange(n), np.arange(n)] = np.inf
    # stable sort so ties (coincident vessels) resolve by index, reproducibly
    order = np.argsort(distance, axis=-1, kind="stable")[..., : n - 1]
    neighbours = np.take_along_axis(rel, order[..., None], axis=-2).reshape(batch_shape + (n, 2 * (n - 1)))
    time = np.broadcast_to(np.asarray(cycle, dtype=np.float64)[..., None, None] / scales.episode_cycles, batch_shape + (n, 1))
    columns = [
        (positions - np.asarray(scales.centre_m)) / np.asarray(scales.half_extent_m),
        np.stack([np.cos(eta[..., 2]), np.sin(eta[..., 2])], axis=-1),
        nu / np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps]),
        current / scales.current_mps,
        density[..., None] / scales.density_peak,
        neighbours / scales.relative_m,
        time,
    ]
    if "centroid" in layout.extras:
        if centroids is None:
            raise ValueError("the 'centroid' observation extra needs the cell centroids")
        columns.append((centroids - positions) / scales.relative_m)
    low, high = layout.bounds()
    return np.clip(np.concatenate(columns, axis=-1).astype(np.float32), low, high)
