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

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flowcov_env._numba import njit, prange

FloatArray = NDArray[np.float64]

__all__ = [
    "ObservationLayout",
    "ObservationScales",
    "StateLayout",
    "build_observations",
    "build_observations_compiled",
    "FAR_BOUND",
]

#: Normalised positions, speeds and the current are clipped to ±FAR_BOUND (a vessel 1.5 sides outside Q,
#: or 4 × its full-thrust speed); relative positions to twice that.
FAR_BOUND = 4.0


@functools.lru_cache(maxsize=64)
def _feature_bounds(
    features: tuple[tuple[str, int, float, float], ...],
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Per-entry (low, high) of a layout's ``features`` (name, width, low, high), made once (read-only)."""
    low = np.concatenate([np.full(width, lo) for _, width, lo, _ in features]).astype(np.float32)
    high = np.concatenate([np.full(width, hi) for _, width, _, hi in features]).astype(np.float32)
    low.setflags(write=False)
    high.setflags(write=False)
    return low, high


@dataclass(frozen=True)
class ObservationScales:
    """Divisors that map physical quantities into the observation (units in the names).

    ``density_peak`` is a float for one environment, or one value per copy ((B,)) for a batch of them.
    """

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
        base = (
            ("position", 2, -far, far),
            ("heading", 2, -1.0, 1.0),
            ("body_velocity", 3, -far, far),
            ("current", 2, -far, far),
            ("density", 1, 0.0, 1.0),
            ("neighbours", 2 * (self.n_vessels - 1), -2 * far, 2 * far),
            ("time", 1, 0.0, 1.0),
        )
        return base + tuple((name, 2, -2 * far, 2 * far) for name in ("centroid",) if name in self.extras)

    @functools.cached_property
    def kernel_constants(self) -> tuple[NDArray[np.int64], NDArray[np.float32], NDArray[np.float32]]:
        """The compiled kernel's start columns of every feature (−1 if absent) and the bounds, made once."""
        slices = self.slices()
        names = ("position", "heading", "body_velocity", "current", "density", "neighbours", "time", "centroid")
        offsets = np.array([slices[name].start if name in slices else -1 for name in names], dtype=np.int64)
        return (offsets, *self.bounds())

    def bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Per-entry low and high of the observation vector (float32, read-only)."""
        return _feature_bounds(self.features)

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
        peak = np.asarray(scales.density_peak, dtype=np.float64)
        if peak.ndim:  # one peak per copy of a batch: (B,) against observations (B, n, size)
            peak = peak.reshape(peak.shape + (1,) * (obs.ndim - 1 - peak.ndim))
        out = {
            "position": np.asarray(scales.centre_m) + parts["position"] * np.asarray(scales.half_extent_m),
            "heading": np.arctan2(parts["heading"][..., 1], parts["heading"][..., 0]),
            "body_velocity": parts["body_velocity"]
            * np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps]),
            "current": parts["current"] * scales.current_mps,
            "density": parts["density"][..., 0] * peak,
            "neighbours": parts["neighbours"].reshape(obs.shape[:-1] + (self.n_vessels - 1, 2)) * scales.relative_m,
            "time": parts["time"][..., 0] * scales.episode_cycles,
        }
        if "centroid" in parts:
            out["centroid"] = out["position"] + parts["centroid"] * scales.relative_m
        return out


@dataclass(frozen=True)
class StateLayout:
    """Ordered features of the global state ``env.state()`` for centralised critics: (name, width, low, high).

    It carries everything the reward depends on, so a critic can predict it (also with random weights):
      ``vessels`` (8n) per vessel, as in its observation: position (2), heading (2), body velocity (3),
      measured density (1);
      ``kernel_centres`` (2m) the density's kernel centres μ_j mapped like positions (Q → [−1, 1]²);
      ``kernel_weights`` (m) its weights a_j / max_j a_j;
      ``current`` (2) w(t) / U (a uniform current's whole state, with the time; for a spatial current w at Q's
      centre, the field's phase: the current at each vessel is in its observation);
      ``time`` (1) the episode's fraction elapsed.
    Entries are clipped to the bounds, which are also ``state_space``'s (finite).
    """

    n_vessels: int
    n_kernels: int

    @property
    def features(self) -> tuple[tuple[str, int, float, float], ...]:
        far = FAR_BOUND
        return (
            ("vessels", 8 * self.n_vessels, -far, far),
            ("kernel_centres", 2 * self.n_kernels, -far, far),
            ("kernel_weights", self.n_kernels, 0.0, 1.0),
            ("current", 2, -far, far),
            ("time", 1, 0.0, 1.0),
        )

    @property
    def size(self) -> int:
        return sum(feature[1] for feature in self.features)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, width, _, _ in self.features:
            out[name] = slice(start, start + width)
            start += width
        return out

    def bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Per-entry low and high of the state vector (float32, read-only)."""
        return _feature_bounds(self.features)

    def unpack(self, state: FloatArray, scales: ObservationScales) -> dict[str, FloatArray]:
        """Physical quantities from states (..., size): kernel centres in m, weights relative, w in m/s."""
        x = np.asarray(state, dtype=np.float64)
        parts = {name: x[..., s] for name, s in self.slices().items()}
        centre, half = np.asarray(scales.centre_m), np.asarray(scales.half_extent_m)
        vessels = parts["vessels"].reshape(x.shape[:-1] + (self.n_vessels, 8))
        return {
            "position": centre + vessels[..., 0:2] * half,
            "heading": np.arctan2(vessels[..., 3], vessels[..., 2]),
            "kernel_centres": centre + parts["kernel_centres"].reshape(x.shape[:-1] + (self.n_kernels, 2)) * half,
            "kernel_weights": parts["kernel_weights"],
            "current": parts["current"] * scales.current_mps,
            "time": parts["time"][..., 0] * scales.episode_cycles,
        }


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
    time = np.broadcast_to(
        np.asarray(cycle, dtype=np.float64)[..., None, None] / scales.episode_cycles, batch_shape + (n, 1)
    )
    columns = [
        (positions - np.asarray(scales.centre_m)) / np.asarray(scales.half_extent_m),
        np.stack([np.cos(eta[..., 2]), np.sin(eta[..., 2])], axis=-1),
        nu / np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps]),
        current / scales.current_mps,
        density[..., None] / np.asarray(scales.density_peak, dtype=np.float64)[..., None, None],
        neighbours / scales.relative_m,
        time,
    ]
    if "centroid" in layout.extras:
        if centroids is None:
            raise ValueError("the 'centroid' observation extra needs the cell centroids")
        columns.append((centroids - positions) / scales.relative_m)
    low, high = layout.bounds()
    return np.clip(np.concatenate(columns, axis=-1).astype(np.float32), low, high)


# ---------------------------------------------------------------------------------------------- compiled
@njit(inline="always")
def _observe_copy(
    b,
    eta,
    nu,
    current,
    current_stride,
    density,
    cycle,
    centroids,
    with_centroid,
    centre,
    half,
    relative,
    body_scale,
    current_scale,
    density_peak,
    episode_cycles,
    low,
    high,
    offsets,
    out,
    distance,
    order,
):
    """Row ``b`` of :func:`_observation_kernel`; ``distance`` and ``order`` are (n,) work arrays."""
    n = eta.shape[1]
    time = np.float64(cycle[b]) / episode_cycles
    for i in range(n):
        row = out[b, i]
        px, py = eta[b, i, 0], eta[b, i, 1]
        values = (
            (offsets[0], (px - centre[0]) / half[0]),
            (offsets[0] + 1, (py - centre[1]) / half[1]),
            (offsets[1], math.cos(eta[b, i, 2])),
            (offsets[1] + 1, math.sin(eta[b, i, 2])),
            (offsets[2], nu[b, i, 0] / body_scale[0]),
            (offsets[2] + 1, nu[b, i, 1] / body_scale[1]),
            (offsets[2] + 2, nu[b, i, 2] / body_scale[2]),
            (offsets[3], current[b, i * current_stride, 0] / current_scale),
            (offsets[3] + 1, current[b, i * current_stride, 1] / current_scale),
            (offsets[4], density[b, i] / density_peak[b]),
            (offsets[6], time),
        )
        for column, value in values:
            row[column] = min(max(np.float32(value), low[column]), high[column])
        # the others, nearest first, ties by index (the reference's stable argsort)
        count = 0
        for j in range(n):
            if j == i:
                continue
            dx = eta[b, j, 0] - px
            dy = eta[b, j, 1] - py
            d = dx * dx + dy * dy
            k = count
            while k > 0 and distance[k - 1] > d:
                distance[k] = distance[k - 1]
                order[k] = order[k - 1]
                k -= 1
            distance[k] = d
            order[k] = j
            count += 1
        for k in range(n - 1):
            j = order[k]
            column = offsets[5] + 2 * k
            value_x = np.float32((eta[b, j, 0] - px) / relative)
            value_y = np.float32((eta[b, j, 1] - py) / relative)
            row[column] = min(max(value_x, low[column]), high[column])
            row[column + 1] = min(max(value_y, low[column + 1]), high[column + 1])
        if with_centroid:
            column = offsets[7]
            value_x = np.float32((centroids[b, i, 0] - px) / relative)
            value_y = np.float32((centroids[b, i, 1] - py) / relative)
            row[column] = min(max(value_x, low[column]), high[column])
            row[column + 1] = min(max(value_y, low[column + 1]), high[column + 1])


@njit
def _observation_kernel(
    eta,
    nu,
    current,
    current_stride,
    density,
    cycle,
    centroids,
    with_centroid,
    centre,
    half,
    relative,
    body_scale,
    current_scale,
    density_peak,
    episode_cycles,
    low,
    high,
    offsets,
    out,
):
    """:func:`build_observations` for (B, n) vessels into ``out`` (B, n, size) float32.

    ``offsets`` are the start columns of position, heading, body_velocity, current, density, neighbours,
    time and centroid (from :meth:`ObservationLayout.slices`); ``current`` is (B, n, 2) with
    ``current_stride`` 1, or (B, 1, 2) with stride 0 for a uniform current.
    """
    n = eta.shape[1]
    distance = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    for b in range(eta.shape[0]):
        _observe_copy(
            b,
            eta,
            nu,
            current,
            current_stride,
            density,
            cycle,
            centroids,
            with_centroid,
            centre,
            half,
            relative,
            body_scale,
            current_scale,
            density_peak,
            episode_cycles,
            low,
            high,
            offsets,
            out,
            distance,
            order,
        )


@njit(parallel=True)
def _observation_parallel(
    eta,
    nu,
    current,
    current_stride,
    density,
    cycle,
    centroids,
    with_centroid,
    centre,
    half,
    relative,
    body_scale,
    current_scale,
    density_peak,
    episode_cycles,
    low,
    high,
    offsets,
    out,
):
    """:func:`_observation_kernel` with the copies spread over the cores (the same values)."""
    n = eta.shape[1]
    for b in prange(eta.shape[0]):
        distance = np.empty(n)
        order = np.empty(n, dtype=np.int64)
        _observe_copy(
            b,
            eta,
            nu,
            current,
            current_stride,
            density,
            cycle,
            centroids,
            with_centroid,
            centre,
            half,
            relative,
            body_scale,
            current_scale,
            density_peak,
            episode_cycles,
            low,
            high,
            offsets,
            out,
            distance,
            order,
        )


def build_observations_compiled(
    layout: ObservationLayout,
    scales: ObservationScales,
    eta: FloatArray,
    nu: FloatArray,
    current: FloatArray,
    density: FloatArray,
    cycle: FloatArray,
    centroids: FloatArray | None = None,
    parallel: bool = False,
) -> NDArray[np.float32]:
    """:func:`build_observations` through the compiled kernel, for arrays with one batch axis (B, n, ·);
    ``parallel`` spreads the copies over the cores.

    ``current`` is (B, n, 2) or, for a uniform current, (B, 2); ``cycle`` and a per-copy ``density_peak``
    are (B,). Same values as the reference (tested); needs numba.
    """
    batch, n = eta.shape[0], eta.shape[1]
    with_centroid = "centroid" in layout.extras
    if with_centroid and centroids is None:
        raise ValueError("the 'centroid' observation extra needs the cell centroids")
    offsets, low, high = layout.kernel_constants
    stride = 1
    if current.ndim == 2:
        current, stride = current[:, None, :], 0
    peak = np.asarray(scales.density_peak, dtype=np.float64)
    if peak.shape != (batch,):
        peak = np.full(batch, float(peak))
    cycle = np.asarray(cycle, dtype=np.float64)
    if cycle.shape != (batch,):
        cycle = np.full(batch, float(cycle))
    out = np.empty((batch, n, layout.size), dtype=np.float32)
    run = _observation_parallel if parallel and batch > 1 else _observation_kernel
    run(
        eta,
        nu,
        current,
        stride,
        density,
        cycle,
        centroids if with_centroid else eta[..., :2],
        with_centroid,
        np.asarray(scales.centre_m, dtype=np.float64),
        np.asarray(scales.half_extent_m, dtype=np.float64),
        float(scales.relative_m),
        np.array([scales.speed_mps, scales.speed_mps, scales.yaw_rate_radps]),
        float(scales.current_mps),
        peak,
        float(scales.episode_cycles),
        low,
        high,
        offsets,
        out,
    )
    return out
