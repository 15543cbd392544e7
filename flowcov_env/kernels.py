"""Compiled kernels (numba) of the partition and the vessel integrator; numpy references elsewhere.

Nothing here is public: :mod:`flowcov_env.fastpath` prepares the inputs and calls these, and falls back
to the numpy reference implementations (:func:`flowcov_env.metric.travel_cost`,
:func:`flowcov_env.partition.cell_statistics`, :func:`flowcov_env.vessel.rk4_substep`) where a kernel
does not apply. Every kernel takes a leading batch axis ``B`` (copies of an environment); the ``*_serial``
and ``*_parallel`` entry points differ only in looping over the copies with ``range`` or ``prange``.

The partition kernel (:func:`partition_serial`) computes, in one pass over the grid, what
``travel_cost`` + ``cell_statistics`` compute from a materialised ``(n, C)`` cost array: labels, masses,
first moments and cell costs. It never evaluates a vessel at a grid point where that vessel provably
cannot win: the grid is cut into small tiles, each vessel gets a lower and an upper bound of its travel
cost over each tile, and only vessels whose lower bound does not exceed the least upper bound are
evaluated there (exactly, the same formulas as the reference). The bounds are rigorous:

* Euclidean, f = ‖q − p‖²: the distance from p to the tile's bounding box, and to its farthest corner.
* Warped, f = (U·T)²: the frozen-current time T₀(d) (the current held at w₀ = w(t)) is the gauge of the
  disc of radius U centred at w₀, convex and 1/(U − ‖w₀‖)-Lipschitz, so over a tile of half-diagonal r
  around z it lies in [T₀(z) − ‖∇T₀(z)‖r, T₀(z) + r/(U − ‖w₀‖)] (and above dist(p, tile)/(U + ‖w₀‖)).
  The fixed-point iterates T_k = T(d, m(T_{k−1})) use the mean current over the trip m(τ) = D(τ)/τ; with
  ε(τ) ≥ sup_{τ' ≤ τ} ‖m(τ') − w₀‖ the ground speed changes by at most κε, κ = U/√(U² − W²) (W ≥ every
  ‖m‖), so every iterate lies in [T₀/(1 + η), T₀/(1 − η)] with η = κε/(U − ‖w₀‖), by induction over k once
  the upper end is a fixed point of hi = T₀,hi/(1 − η(hi)).

For the Euclidean metric, :class:`flowcov_env.fastpath.FastPartition` calls :func:`euclidean_serial` (a
brute-force pass point by point, cheaper than the tiles' bookkeeping at these sizes) instead; the tile
kernel's Euclidean branch is kept for direct callers.

The mean current m(τ) enters the kernel as polynomial panels (degree PANEL_COEFFS − 1 in the local
variable s ∈ [−1, 1]); panel j covers τ ∈ [jΔ, (j + 2)Δ], so every tile whose iterates span less than Δ
evaluates them with one panel's coefficients held in registers (a vectorisable loop); other tiles pick a
panel per point. :mod:`flowcov_env.fastpath` fits the panels to the current's exact displacement and
checks the fit at twice as many points; a kernel that needs a panel outside the table, or a failed one,
reports it in ``status`` and the caller recomputes that copy with the numpy reference.
"""

from __future__ import annotations

import math

import numpy as np

from flowcov_env._numba import njit, prange

#: Coefficients per panel polynomial of the mean current (degree 5).
PANEL_COEFFS = 6

#: Relative safety margin on the tile bounds (rounding in the bound arithmetic itself).
BOUND_MARGIN = 1e-9

#: status bits
STATUS_OK = 0
STATUS_OUT_OF_TABLE = 1
STATUS_BAD_PANEL = 2
STATUS_PANEL_RANGE = 4


@njit(inline="always")
def _travel_time(dx, dy, dd, wx, wy, speed_sq):
    """The reference :func:`flowcov_env.metric.travel_time`, one offset, branch-free."""
    dw = dx * wx + dy * wy
    ww = wx * wx + wy * wy
    disc = dw * dw + (speed_sq - ww) * dd
    root = math.sqrt(max(disc, 0.0))
    denominator = dw + root
    reachable = (disc >= 0.0) & (denominator > 0.0)
    times = dd / (denominator if reachable else 1.0)
    times = times if reachable else math.inf
    return 0.0 if dd == 0.0 else times


@njit(inline="always")
def _horner(c0, c1, c2, c3, c4, c5, s):
    return ((((c5 * s + c4) * s + c3) * s + c2) * s + c1) * s + c0


@njit(inline="always")
def _band_index(tau, n_panels, inv_delta):
    """Index of the band row that bounds ‖m − w₀‖ over [0, τ]: panel rows 0..J−1, then the far row J."""
    if not tau * inv_delta < n_panels + 1.0:
        return n_panels
    j = int(math.ceil(tau * inv_delta)) - 2
    return j if j > 0 else 0


@njit(inline="always")
def _frozen_bounds(vx, vy, n, x_lo, x_hi, y_lo, y_hi, radius, w0x, w0y, speed, speed_sq, lipschitz, inv_fast,
                   t0_lo, t0_hi):
    """Bounds of the frozen-current time T₀ of every vessel over one tile (a loop the compiler vectorises)."""
    cx = 0.5 * (x_lo + x_hi)
    cy = 0.5 * (y_lo + y_hi)
    slack = speed_sq - (w0x * w0x + w0y * w0y)
    for i in range(n):
        zx = cx - vx[i]
        zy = cy - vy[i]
        dd = zx * zx + zy * zy
        dw = zx * w0x + zy * w0y
        root = math.sqrt(max(dw * dw + slack * dd, 0.0))
        t_z = dd / max(dw + root, 1e-300)
        # ‖∇T₀(z)‖ = U·T₀/√disc, at most the Lipschitz constant
        gradient = min(lipschitz, speed * t_z / max(root, 1e-300))
        ox = max(x_lo - vx[i], 0.0, vx[i] - x_hi)
        oy = max(y_lo - vy[i], 0.0, vy[i] - y_hi)
        t0_lo[i] = max(t_z - gradient * radius, math.sqrt(ox * ox + oy * oy) * inv_fast, 0.0)
        t0_hi[i] = t_z + lipschitz * radius


@njit(inline="always")
def _band_row(t0_hi, band_up, n_panels, inv_delta):
    """The band row whose ε covers every iterate: the least row j with T₀,hi·up[j] inside row j's reach."""
    row = _band_index(t0_hi, n_panels, inv_delta)
    for _ in range(n_panels + 1):  # the row only moves up, to the far row at most
        following = _band_index(t0_hi * band_up[row], n_panels, inv_delta)
        if following <= row:
            break
        row = following
    return row


@njit(inline="always")
def _euclidean_bounds(vx, vy, n, x_lo, x_hi, y_lo, y_hi, lo, hi):
    for i in range(n):
        ox = max(x_lo - vx[i], 0.0, vx[i] - x_hi)
        oy = max(y_lo - vy[i], 0.0, vy[i] - y_hi)
        fx = max(abs(x_lo - vx[i]), abs(x_hi - vx[i]))
        fy = max(abs(y_lo - vy[i]), abs(y_hi - vy[i]))
        lo[i] = (ox * ox + oy * oy) * (1.0 - BOUND_MARGIN)
        hi[i] = (fx * fx + fy * fy) * (1.0 + BOUND_MARGIN)


@njit
def _partition_one(b, positions, tile_x, tile_y, tile_start, tile_box, tile_radius, tile_point, density,
                   cell_area, warped, speed, iterations, w0, panels, panel_ok, n_panels, delta, band_up, band_dn,
                   labels, masses, centroids, cell_costs, unreachable, status, work, label_t, first_cost):
    """Partition and statistics of copy ``b``; writes row ``b`` of the outputs.

    Per tile: bounds of every vessel; the vessels whose lower bound does not exceed the least upper
    bound are the candidates. Warped metric: the candidate likeliest to own the tile gets its frozen-current
    time T₀ at every point; every other candidate j is ruled out at a point q by the reachability test
    ‖q − p_j − w₀τ‖ > Uτ (vessel j has not reached q by τ: T₀,j > τ), with τ the least upper end of the
    bands there over the lower band factor of j, and otherwise gets its T₀ there. The fixed-point iterations
    then run only where a candidate's band [T₀·dn, T₀·up] reaches the least upper end. Euclidean metric:
    every candidate's cost at every point of the tile. Masses, first moments and costs are summed tile by
    tile.
    """
    n = positions.shape[1]
    n_tiles = tile_start.shape[0] - 1
    speed_sq = speed * speed
    best = work[0]
    gx = work[1]
    gy = work[2]
    gt = work[3]
    ceiling = work[4]
    weight = work[5]
    lab = label_t[0]
    index = label_t[1]
    lo = np.empty(n)
    hi = np.empty(n)
    rows = np.empty(n, dtype=np.int64)
    candidates = np.empty(n, dtype=np.int64)
    list_size = np.empty(n, dtype=np.int64)
    point_list = np.empty((n, label_t.shape[1]), dtype=np.int64)
    w0x = w0[b, 0]
    w0y = w0[b, 1]
    w0n = math.sqrt(w0x * w0x + w0y * w0y)
    copy_panels = n_panels[b]
    copy_delta = delta[b]
    inv_delta = 1.0 / copy_delta
    up = band_up[b]
    dn = band_dn[b]
    prune = (not warped) or w0n < speed
    lipschitz = 1.0 / (speed - w0n) if prune else math.inf
    inv_fast = 1.0 / (speed + w0n)
    iterate = warped and iterations > 0
    flags = 0
    first = np.zeros((n, 2))
    vx = np.empty(n)
    vy = np.empty(n)
    for i in range(n):
        vx[i] = positions[b, i, 0]
        vy[i] = positions[b, i, 1]
        masses[b, i] = 0.0
        cell_costs[b, i] = 0.0
    missing = 0.0
    for tile in range(n_tiles):
        k0 = tile_start[tile]
        k1 = tile_start[tile + 1]
        size = k1 - k0
        x_lo = tile_box[tile, 0]
        x_hi = tile_box[tile, 1]
        y_lo = tile_box[tile, 2]
        y_hi = tile_box[tile, 3]
        if not prune:
            for i in range(n):
                lo[i] = 0.0
                hi[i] = math.inf
                rows[i] = copy_panels
        elif warped:
            _frozen_bounds(vx, vy, n, x_lo, x_hi, y_lo, y_hi, tile_radius[tile], w0x, w0y, speed, speed_sq,
                           lipschitz, inv_fast, lo, hi)
            for i in range(n):
                row = _band_row(hi[i], up, copy_panels, inv_delta)
                rows[i] = row
                lo[i] *= dn[row]
                hi[i] *= up[row]
        else:
            _euclidean_bounds(vx, vy, n, x_lo, x_hi, y_lo, y_hi, lo, hi)
            for i in range(n):
                rows[i] = 0
        least_hi = math.inf
        for i in range(n):
            least_hi = min(least_hi, hi[i])
        n_cand = 0
        likeliest = 0
        for i in range(n):
            if lo[i] <= least_hi:
                if n_cand == 0 or lo[i] + hi[i] < lo[candidates[likeliest]] + hi[candidates[likeliest]]:
                    likeliest = n_cand
                candidates[n_cand] = i
                n_cand += 1
        for k in range(size):
            best[k] = math.inf
            lab[k] = -1
        if not warped:
            # Euclidean: every candidate everywhere, in index order (ties to the first, as argmin)
            for c in range(n_cand):
                i = candidates[c]
                for k in range(size):
                    dx = tile_x[k0 + k] - vx[i]
                    dy = tile_y[k0 + k] - vy[i]
                    cost = dx * dx + dy * dy
                    better = cost < best[k]
                    best[k] = cost if better else best[k]
                    lab[k] = i if better else lab[k]
        else:
            # T₀ of the likeliest owner everywhere; the least upper end of the bands at each point
            owner = candidates[likeliest]
            _first_costs(tile_x, tile_y, k0, k1, vx[owner], vy[owner], True, w0x, w0y, speed_sq, first_cost, likeliest)
            factor = up[rows[owner]] if iterate else 1.0 + BOUND_MARGIN
            for k in range(size):
                ceiling[k] = first_cost[likeliest, k] * factor
            # the others where they may reach a point in time: compact lists (point index, T₀)
            for c in range(n_cand):
                if c == likeliest:
                    continue
                i = candidates[c]
                if prune:
                    stretch = (1.0 / dn[rows[i]] if dn[rows[i]] > 0.0 else math.inf) if iterate else 1.0
                    m = _reachable(tile_x, tile_y, k0, size, vx[i], vy[i], w0x, w0y, speed_sq, stretch, ceiling,
                                   point_list, c)
                else:
                    m = size
                    for k in range(size):
                        point_list[c, k] = k
                upper = up[rows[i]] if iterate else 1.0 + BOUND_MARGIN
                for q in range(m):
                    k = point_list[c, q]
                    dx = tile_x[k0 + k] - vx[i]
                    dy = tile_y[k0 + k] - vy[i]
                    value = _travel_time(dx, dy, dx * dx + dy * dy, w0x, w0y, speed_sq)
                    first_cost[c, q] = value
                    ceiling[k] = min(ceiling[k], value * upper)
                list_size[c] = m
            # final times where the band reaches the ceiling, then least cost in index order
            for c in range(n_cand):
                i = candidates[c]
                lower = dn[rows[i]] if iterate else 1.0 - BOUND_MARGIN
                m = 0
                if c == likeliest:
                    # the whole tile, in place; the points outside the band are then skipped
                    for k in range(size):
                        gx[k] = tile_x[k0 + k] - vx[i]
                        gy[k] = tile_y[k0 + k] - vy[i]
                        gt[k] = first_cost[c, k]
                    if iterate:
                        flags |= _iterate(gx, gy, gt, size, w0x, w0y, speed_sq, iterations, lo[i], hi[i], panels,
                                          panel_ok, b, copy_panels, copy_delta)
                    for k in range(size):
                        cost = (speed * gt[k]) * (speed * gt[k])
                        better = (cost < best[k]) & (first_cost[c, k] * lower <= ceiling[k])
                        best[k] = cost if better else best[k]
                        lab[k] = i if better else lab[k]
                    continue
                else:
                    for q in range(list_size[c]):
                        k = point_list[c, q]
                        if first_cost[c, q] * lower <= ceiling[k]:
                            index[m] = k
                            gt[m] = first_cost[c, q]
                            m += 1
                if iterate and m > 0:
                    for q in range(m):
                        gx[q] = tile_x[k0 + index[q]] - vx[i]
                        gy[q] = tile_y[k0 + index[q]] - vy[i]
                    flags |= _iterate(gx, gy, gt, m, w0x, w0y, speed_sq, iterations, lo[i], hi[i], panels, panel_ok,
                                      b, copy_panels, copy_delta)
                for q in range(m):
                    k = index[q]
                    cost = (speed * gt[q]) * (speed * gt[q])
                    if cost < best[k]:
                        best[k] = cost
                        lab[k] = i
        for k in range(size):
            c = tile_point[k0 + k]
            weight[k] = density[b, c] * cell_area
            labels[b, c] = lab[k]
        for c in range(n_cand):
            i = candidates[c]
            mass, fx, fy, cost = _sum_cell(weight, best, lab, tile_x, tile_y, k0, size, i)
            masses[b, i] += mass
            first[i, 0] += fx
            first[i, 1] += fy
            cell_costs[b, i] += cost
        missing += _sum_cell(weight, best, lab, tile_x, tile_y, k0, size, -1)[0]
    for i in range(n):
        if masses[b, i] > 0.0:
            centroids[b, i, 0] = first[i, 0] / masses[b, i]
            centroids[b, i, 1] = first[i, 1] / masses[b, i]
        else:  # an empty cell's centroid is the vessel itself
            centroids[b, i, 0] = positions[b, i, 0]
            centroids[b, i, 1] = positions[b, i, 1]
    unreachable[b] = missing
    status[b] = flags


@njit(inline="always")
def _reachable(tile_x, tile_y, k0, size, px, py, w0x, w0y, speed_sq, stretch, ceiling, point_list, c):
    """Points of the tile that the vessel at (px, py) may reach within τ = ceiling·stretch under the frozen
    current: the complement of ‖q − p − w₀τ‖² > (Uτ)² (with a rounding margin). Their indices go to
    ``point_list[c]``; returns their count."""
    m = 0
    for k in range(size):
        tau = ceiling[k] * stretch
        ex = tile_x[k0 + k] - px - w0x * tau
        ey = tile_y[k0 + k] - py - w0y * tau
        if not (ex * ex + ey * ey > speed_sq * tau * tau * (1.0 + BOUND_MARGIN) + 1e-300):
            point_list[c, m] = k
            m += 1
    return m


@njit(inline="always")
def _first_costs(tile_x, tile_y, k0, k1, ppx, ppy, warped, w0x, w0y, speed_sq, out, c):
    """Euclidean cost, or the frozen-current time T₀, of one vessel at the points k0..k1, into out[c]."""
    if warped:
        for k in range(k0, k1):
            dx = tile_x[k] - ppx
            dy = tile_y[k] - ppy
            out[c, k - k0] = _travel_time(dx, dy, dx * dx + dy * dy, w0x, w0y, speed_sq)
    else:
        for k in range(k0, k1):
            dx = tile_x[k] - ppx
            dy = tile_y[k] - ppy
            out[c, k - k0] = dx * dx + dy * dy


@njit(fastmath={"reassoc", "nsz", "contract"}, inline="always")
def _sum_cell(weight, best, lab, tile_x, tile_y, k0, size, owner):
    """Σ w, Σ w·x, Σ w·y, Σ w·f over the tile's points labelled ``owner`` (−1: only Σ w is meaningful)."""
    mass = 0.0
    fx = 0.0
    fy = 0.0
    cost = 0.0
    for k in range(size):
        w = weight[k] if lab[k] == owner else 0.0
        mass += w
        fx += w * tile_x[k0 + k]
        fy += w * tile_y[k0 + k]
        cost += w * (best[k] if lab[k] == owner else 0.0)
    return mass, fx, fy, cost


@njit(fastmath={"contract"})
def _iterate(gx, gy, gt, m, w0x, w0y, speed_sq, iterations, lo, hi, panels, panel_ok, b, n_panels, delta):
    """The fixed-point iterations of :func:`flowcov_env.metric.warped_travel_time` on m offsets (gx, gy)
    whose frozen-current times are in gt (overwritten by the final times); returns status bits.

    When every iterate lies in [lo, hi] inside one panel, that panel's coefficients stay in registers over
    the whole (vectorised) loop; otherwise the panel is chosen per point. A time of 0 (a grid point on the
    vessel) stays 0 whatever the mean current.
    """
    if m == 0:
        return 0
    flags = 0
    j = int(lo / delta) if lo < math.inf else n_panels
    if hi <= (j + 2) * delta and j < n_panels:
        if not panel_ok[b, j]:
            return STATUS_BAD_PANEL
        centre = (j + 1) * delta
        inv_half = 1.0 / delta
        cx0, cx1, cx2 = panels[b, j, 0, 0], panels[b, j, 0, 1], panels[b, j, 0, 2]
        cx3, cx4, cx5 = panels[b, j, 0, 3], panels[b, j, 0, 4], panels[b, j, 0, 5]
        cy0, cy1, cy2 = panels[b, j, 1, 0], panels[b, j, 1, 1], panels[b, j, 1, 2]
        cy3, cy4, cy5 = panels[b, j, 1, 3], panels[b, j, 1, 4], panels[b, j, 1, 5]
        outside = 0
        for _ in range(iterations):
            for q in range(m):
                dx = gx[q]
                dy = gy[q]
                u = (gt[q] - centre) * inv_half
                mx = _horner(cx0, cx1, cx2, cx3, cx4, cx5, u)
                my = _horner(cy0, cy1, cy2, cy3, cy4, cy5, u)
                gt[q] = _travel_time(dx, dy, dx * dx + dy * dy, mx, my, speed_sq)
        # every iterate lies in [lo, hi] by the bounds (finite: the tile is pruned only when U beats the
        # current); the final times are checked as a safety net
        for q in range(m):
            outside += (gt[q] < lo) | (gt[q] > hi) | (gt[q] != gt[q])
        if outside > 0:
            flags |= STATUS_PANEL_RANGE
        return flags
    # iterates span more than one panel: choose the panel per point
    for _ in range(iterations):
        for q in range(m):
            dx = gx[q]
            dy = gy[q]
            times = gt[q]
            mx = w0x
            my = w0y
            if times > 0.0 and times < math.inf:
                jj = int(times / delta)
                if jj >= n_panels:
                    jj = n_panels - 1
                if jj < 0 or times > (jj + 2) * delta:
                    flags |= STATUS_OUT_OF_TABLE
                else:
                    if not panel_ok[b, jj]:
                        flags |= STATUS_BAD_PANEL
                    s = (times - (jj + 1) * delta) / delta
                    mx = _horner(panels[b, jj, 0, 0], panels[b, jj, 0, 1], panels[b, jj, 0, 2], panels[b, jj, 0, 3],
                                 panels[b, jj, 0, 4], panels[b, jj, 0, 5], s)
                    my = _horner(panels[b, jj, 1, 0], panels[b, jj, 1, 1], panels[b, jj, 1, 2], panels[b, jj, 1, 3],
                                 panels[b, jj, 1, 4], panels[b, jj, 1, 5], s)
            gt[q] = _travel_time(dx, dy, dx * dx + dy * dy, mx, my, speed_sq)
    return flags


@njit(inline="always")
def _largest_tile(tile_start):
    largest = 0
    for tile in range(tile_start.shape[0] - 1):
        largest = max(largest, tile_start[tile + 1] - tile_start[tile])
    return largest


@njit
def partition_serial(positions, tile_x, tile_y, tile_start, tile_box, tile_radius, tile_point, density, cell_area,
                     warped, speed, iterations, w0, panels, panel_ok, n_panels, delta, band_up, band_dn,
                     labels, masses, centroids, cell_costs, unreachable, status):
    """:func:`_partition_one` for every copy, one after the other."""
    largest = _largest_tile(tile_start)
    work = np.empty((6, largest))
    label_t = np.empty((2, largest), dtype=np.int64)
    first_cost = np.empty((positions.shape[1], largest))
    for b in range(positions.shape[0]):
        _partition_one(b, positions, tile_x, tile_y, tile_start, tile_box, tile_radius, tile_point, density,
                       cell_area, warped, speed, iterations, w0, panels, panel_ok, n_panels, delta, band_up, band_dn,
                       labels, masses, centroids, cell_costs, unreachable, status, work, label_t, first_cost)


@njit(parallel=True)
def partition_parallel(positions, tile_x, tile_y, tile_start, tile_box, tile_radius, tile_point, density,
                       cell_area, warped, speed, iterations, w0, panels, panel_ok, n_panels, delta, band_up, band_dn,
                       labels, masses, centroids, cell_costs, unreachable, status):
    """:func:`_partition_one` for every copy, the copies spread over the cores."""
    largest = _largest_tile(tile_start)
    for b in prange(positions.shape[0]):
        work = np.empty((6, largest))
        label_t = np.empty((2, largest), dtype=np.int64)
        first_cost = np.empty((positions.shape[1], largest))
        _partition_one(b, positions, tile_x, tile_y, tile_start, tile_box, tile_radius, tile_point, density,
                       cell_area, warped, speed, iterations, w0, panels, panel_ok, n_panels, delta, band_up, band_dn,
                       labels, masses, centroids, cell_costs, unreachable, status, work, label_t, first_cost)



@njit(fastmath={"reassoc", "nsz", "contract"}, inline="always")
def _euclidean_one(b, positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs,
                   unreachable, vx, vy, mass, first_x, first_y, cost_sum):
    """Euclidean partition of copy ``b`` by brute force, point by point: every vessel's ‖q − p‖² (ties to
    the lowest index, as argmin), and the point's weight, first moment and cost added to its owner. No
    tiles and no bounds: at a handful of vessels this costs less than the tiles' bookkeeping. ``vx`` …
    ``cost_sum`` are (n,) scratch arrays."""
    n = positions.shape[1]
    n_cells = grid_x.shape[0]
    for i in range(n):
        vx[i] = positions[b, i, 0]
        vy[i] = positions[b, i, 1]
        mass[i] = 0.0
        first_x[i] = 0.0
        first_y[i] = 0.0
        cost_sum[i] = 0.0
    missing = 0.0
    for c in range(n_cells):
        x = grid_x[c]
        y = grid_y[c]
        best = math.inf
        owner = -1
        for i in range(n):
            dx = x - vx[i]
            dy = y - vy[i]
            cost = dx * dx + dy * dy
            if cost < best:
                best = cost
                owner = i
        labels[b, c] = owner
        w = density[b, c] * cell_area
        if owner < 0:
            missing += w
        else:
            mass[owner] += w
            first_x[owner] += w * x
            first_y[owner] += w * y
            cost_sum[owner] += w * best
    for i in range(n):
        masses[b, i] = mass[i]
        cell_costs[b, i] = cost_sum[i]
        if mass[i] > 0.0:
            centroids[b, i, 0] = first_x[i] / mass[i]
            centroids[b, i, 1] = first_y[i] / mass[i]
        else:  # an empty cell's centroid is the vessel itself
            centroids[b, i, 0] = vx[i]
            centroids[b, i, 1] = vy[i]
    unreachable[b] = missing


@njit
def euclidean_serial(positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs,
                     unreachable, status):
    """:func:`_euclidean_one` for every copy, one after the other."""
    n = positions.shape[1]
    scratch = np.empty((6, n))
    for b in range(positions.shape[0]):
        _euclidean_one(b, positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs,
                       unreachable, scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5])
        status[b] = 0


@njit(parallel=True)
def euclidean_parallel(positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs,
                       unreachable, status):
    """:func:`_euclidean_one` for every copy, the copies spread over the cores (each copy's arithmetic is
    the serial one, so the results are bit-identical to :func:`euclidean_serial`)."""
    n = positions.shape[1]
    for b in prange(positions.shape[0]):
        scratch = np.empty((6, n))
        _euclidean_one(b, positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs,
                       unreachable, scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5])
        status[b] = 0
