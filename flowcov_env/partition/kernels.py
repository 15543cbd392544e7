"""Compiled kernels (numba) of the partition; the numpy references are beside them in this package.

:mod:`flowcov_env.partition.fast` prepares the inputs and calls these, and falls back to the numpy
references (:func:`flowcov_env.partition.travel_cost`, :func:`flowcov_env.partition.cell_statistics`)
where a kernel does not apply; the public entry is :func:`flowcov_env.partition.partition_statistics`.
The vessel integrator's kernel lives with the physics it integrates, in :mod:`flowcov_env.vessel`. Every
kernel takes a leading batch axis ``B`` (copies of an environment); the ``*_serial``
and ``*_parallel`` entry points differ only in looping over the copies with ``range`` or ``prange``.

The warped partition kernel (:func:`partition_serial`) computes, in one pass over the grid, what
``travel_cost`` + ``cell_statistics`` compute from a materialised ``(n, C)`` cost array: labels, masses,
first moments and cell costs. It never evaluates a vessel at a grid point where that vessel provably
cannot win. The grid is cut into small tiles; each vessel gets a lower and an upper bound of its travel
time over each tile, and only vessels whose lower bound does not exceed the least upper bound are
candidates there. The likeliest candidate gets its final time T̃ at every point of the tile (exactly, the
same formulas as the reference); each other candidate is then ruled out point by point by one disc test,
and gets its own final time only where the test fails. The bounds and the tests are rigorous:

* the frozen-current time T₀(d) (the current held at w₀ = w(t)) is the gauge of the disc of radius U
  centred at w₀, convex and 1/(U − ‖w₀‖)-Lipschitz, so over a tile of half-diagonal r around z it lies in
  [T₀(z) − ‖∇T₀(z)‖r, T₀(z) + r/(U − ‖w₀‖)] (and above dist(p, tile)/(U + ‖w₀‖));
* the fixed-point iterates T_k = T(d, m(T_{k−1})) use the mean current over the trip m(τ) = D(τ)/τ; with
  ε(τ) ≥ sup_{τ' ≤ τ} ‖m(τ') − w₀‖ the ground speed changes by at most κε, κ = U/√(U² − W²) (W ≥ every
  ‖m‖), so every iterate lies in [T₀/(1 + η), T₀/(1 − η)] with η = κε/(U − ‖w₀‖), by induction over k once
  the upper end is a fixed point of hi = T₀,hi/(1 − η(hi)). The band row of each vessel and tile is read
  from a per-copy table of bins in T₀,hi (each bin takes the row of its upper edge: the rows only widen);
  the fixed point T* itself lies in the same band;
* the disc test. The set a vessel at p reaches within τ is the disc of radius Uτ centred at p + D(τ); the
  discs grow with τ while ‖D′‖ < U, so a vessel outside the disc of radius Uτ centred at q − D(τ) has
  T* > τ. The map τ ↦ T(d, m(τ)) has slope at most T·‖m′‖/(U − W), so over a tile where vessel j's band is
  [lo_j, hi_j] the k-th iterate is within ε_j = L_j^k·(hi_j − lo_j) of T*_j, L_j = min(1, hi_j·‖m′‖/(U − W)).
  With τ = T̃ + max_j ε_j (plus a relative margin for rounding and for the 1e-10·U panel fits), every j
  outside its disc has T̃_j ≥ T*_j − ε_j > T̃: it cannot win. Only points within about ε of a border, and
  those on the far side of a border that crosses the tile, fail the test. Where the drifted discs do not
  apply (no iterations, ‖D̃′‖ ≤ W + τ‖m′‖ not below U, or τ past the panel table) the test uses the frozen
  discs instead: T₀,j > T̃/dn_j, which bounds every iterate of j above T̃.

Where time goes (1,024 copies × 8 vessels × 32², default scenario, one core, about 60 ms a call): the
likeliest owner's T₀ and three fixed-point iterations over each tile (two degree-5 polynomials, a square
root and a division per point and iteration; a vectorised loop) about 20 ms; the tile bounds and
candidates about 9; the disc tests about 8; the other candidates' final times where the tests fail
(mostly tiles a border crosses: about a fifth of the points) about 10, of which their arithmetic at the
floor's rate is about 3 and the rest the short loops that gather and compare; the sums about 5. The
iterations alone have a floor of about 15 ns per point on this machine's AVX2, 16 ms a call (the float64
polynomials and quadratic; the square root and the division are about 3 ms of it). Each extra short loop
per tile costs 1–3 ms a call, which is why a per-point guess of the owner, though it cuts the failed tests
from 22 % to 3 %, is slower (the README lists what was measured).

For the Euclidean metric, :class:`flowcov_env.partition.fast.FastPartition` calls :func:`euclidean_serial` (a
brute-force pass point by point, cheaper than tiles at these sizes) instead.

The mean current m(τ) enters the kernel as polynomial panels (degree PANEL_COEFFS − 1 in the local
variable s ∈ [−1, 1]); panel j covers τ ∈ [jΔ, (j + 2)Δ], so every tile whose iterates span less than Δ
evaluates them with one panel's coefficients held in registers (a vectorisable loop); other tiles pick a
panel per point. :mod:`flowcov_env.partition.fast` fits the panels to the current's exact displacement and
checks the fit at twice as many points; a kernel that needs a panel outside the table, or a failed one,
reports it in ``status`` and the caller recomputes that copy with the numpy reference.
"""

from __future__ import annotations

import math

import numpy as np

from flowcov_env._numba import njit, prange

#: Coefficients per panel polynomial of the mean current (degree 5).
PANEL_COEFFS = 6

#: Band-row bins per panel width Δ (finer bins: band factors closer to each tile's own).
BINS_PER_PANEL = 4

#: Chunks of copies the parallel kernels hand to the threads (each chunk allocates its work arrays once).
PARALLEL_CHUNKS = 64

#: Relative safety margin on the tile bounds (rounding in the bound arithmetic itself).
BOUND_MARGIN = 1e-9

#: Relative margin of the discs that rule a candidate out (rounding, and the 1e-10·U panel fits, which
#: differ from panel to panel where panels overlap).
CERTIFY_MARGIN = 1e-8

#: status bits
STATUS_OK = 0
STATUS_OUT_OF_TABLE = 1
STATUS_BAD_PANEL = 2
STATUS_PANEL_RANGE = 4
STATUS_NO_CONTRACTION = 8

#: Fixed-point iterations a tile runs at most on the strength of the a-priori bound; a candidate that needs
#: more is certified point by point from its residual after them (the a-priori bound is pessimistic).
ITERATION_BUDGET = 3

#: Further iterations a point may take before its copy goes to the bracketed reference instead.
MAX_ITERATIONS = 40


@njit(inline="always")
def straight_travel_time(dx, dy, dd, wx, wy, speed_sq):
    """The frozen-current travel time T of docs/model.md §4 for one offset (d, ‖d‖²), branch-free; the compiled
    form of :func:`flowcov_env.partition.metric.travel_time`.
    """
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
def horner(c0, c1, c2, c3, c4, c5, s):
    """The degree-5 polynomial c0 + c1·s + … + c5·s⁵ (a panel of the fitted mean current)."""
    return ((((c5 * s + c4) * s + c3) * s + c2) * s + c1) * s + c0


@njit(inline="always")
def _panel_coefficients(panels, b, j):
    """Copy b's panel j: the six coefficients of m̃_x, then the six of m̃_y (held in registers over a loop)."""
    return (
        panels[b, j, 0, 0],
        panels[b, j, 0, 1],
        panels[b, j, 0, 2],
        panels[b, j, 0, 3],
        panels[b, j, 0, 4],
        panels[b, j, 0, 5],
        panels[b, j, 1, 0],
        panels[b, j, 1, 1],
        panels[b, j, 1, 2],
        panels[b, j, 1, 3],
        panels[b, j, 1, 4],
        panels[b, j, 1, 5],
    )


@njit(inline="always")
def _band_index(tau, n_panels, inv_delta):
    """Index of the band row that bounds ‖m − w₀‖ over [0, τ]: panel rows 0..J−1, then the far row J."""
    if not tau * inv_delta < n_panels + 1.0:
        return n_panels
    j = int(math.ceil(tau * inv_delta)) - 2
    return j if j > 0 else 0


@njit(inline="always")
def _frozen_bounds(
    vx, vy, n, x_lo, x_hi, y_lo, y_hi, radius, w0x, w0y, speed, speed_sq, lipschitz, inv_fast, t0_lo, t0_hi
):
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


@njit(fastmath={"contract"}, inline="always")
def _iterate(gx, gy, gt, m, w0x, w0y, speed_sq, iterations, lo, hi, panels, panel_ok, b, n_panels, delta):
    """The fixed-point iterations of :func:`flowcov_env.partition.metric.warped_travel_time` on m offsets (gx, gy)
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
        cx0, cx1, cx2, cx3, cx4, cx5, cy0, cy1, cy2, cy3, cy4, cy5 = _panel_coefficients(panels, b, j)
        outside = 0
        for _ in range(iterations):
            for q in range(m):
                dx = gx[q]
                dy = gy[q]
                u = (gt[q] - centre) * inv_half
                mx = horner(cx0, cx1, cx2, cx3, cx4, cx5, u)
                my = horner(cy0, cy1, cy2, cy3, cy4, cy5, u)
                gt[q] = straight_travel_time(dx, dy, dx * dx + dy * dy, mx, my, speed_sq)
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
                fitted_x, fitted_y, jj = _panel_mean(times, panels, b, n_panels, delta)
                if jj < 0:
                    flags |= STATUS_OUT_OF_TABLE
                else:
                    if not panel_ok[b, jj]:
                        flags |= STATUS_BAD_PANEL
                    mx = fitted_x
                    my = fitted_y
            gt[q] = straight_travel_time(dx, dy, dx * dx + dy * dy, mx, my, speed_sq)
    return flags


@njit(fastmath={"contract"})  # called, not inlined: two call sites, inlined they doubled the compile
def _final_times(gx, gy, gt, m, w0x, w0y, speed_sq, iterations, lo, hi, panels, panel_ok, b, n_panels, delta):
    """The reference's final times (:func:`flowcov_env.partition.metric.warped_travel_time`) at m offsets (gx, gy)
    into gt: the frozen-current time T₀, then the fixed-point iterations (:func:`_iterate`); returns status
    bits.
    """
    for q in range(m):
        gt[q] = straight_travel_time(gx[q], gy[q], gx[q] * gx[q] + gy[q] * gy[q], w0x, w0y, speed_sq)
    if iterations == 0:
        return 0
    return _iterate(gx, gy, gt, m, w0x, w0y, speed_sq, iterations, lo, hi, panels, panel_ok, b, n_panels, delta)


@njit(inline="always")
def _band_bins(band_up, n_panels, delta, bins_per_panel, out):
    """``out[k]``: the band row (:func:`_band_row`) of T₀,hi at the upper edge of bin k, bins Δ/bins_per_panel
    wide. The row is non-decreasing in T₀,hi and the factors widen with the row, so the bin's row is
    rigorous for every T₀,hi inside the bin; past the last bin it is the far row.
    """
    width = delta / bins_per_panel
    inv_delta = 1.0 / delta
    for k in range(out.shape[0]):
        out[k] = _band_row((k + 1) * width, band_up, n_panels, inv_delta)


@njit(inline="always")
def _panel_mean(tau, panels, b, n_panels, delta):
    """m̃(τ) from the panel that covers τ ≥ 0 (panel j covers [jΔ, (j + 2)Δ]) and that panel's index; the
    index is −1 past the table.
    """
    jj = int(tau / delta)
    if jj >= n_panels:
        jj = n_panels - 1
    if not (tau >= 0.0 and tau <= (jj + 2) * delta):
        return 0.0, 0.0, -1
    s = (tau - (jj + 1) * delta) / delta
    cx0, cx1, cx2, cx3, cx4, cx5, cy0, cy1, cy2, cy3, cy4, cy5 = _panel_coefficients(panels, b, jj)
    return horner(cx0, cx1, cx2, cx3, cx4, cx5, s), horner(cy0, cy1, cy2, cy3, cy4, cy5, s), jj


@njit(fastmath={"contract"}, inline="always")
def _drifted_discs(
    tile_x, tile_y, k0, size, tau, low, high, centre_x, centre_y, radius_sq, speed_sq, panels, b, n_panels, delta
):
    """The discs that certify the likeliest owner at each point k of a tile, in the frame of the vessels:
    centre q_k − D̃(τ_k), squared radius (U·τ_k)² (with the margin), D̃(τ) = τ·m̃(τ); every τ_k is in
    [low, high]. A vessel at p outside the disc has not reached q_k by τ_k. Returns False when a τ_k falls
    outside the panel table.
    """
    j = int(low / delta)
    if high <= (j + 2) * delta and j < n_panels:  # one panel covers the tile: its coefficients in registers
        centre = (j + 1) * delta
        inv_half = 1.0 / delta
        cx0, cx1, cx2, cx3, cx4, cx5, cy0, cy1, cy2, cy3, cy4, cy5 = _panel_coefficients(panels, b, j)
        for k in range(size):
            u = (tau[k] - centre) * inv_half
            centre_x[k] = tile_x[k0 + k] - tau[k] * horner(cx0, cx1, cx2, cx3, cx4, cx5, u)
            centre_y[k] = tile_y[k0 + k] - tau[k] * horner(cy0, cy1, cy2, cy3, cy4, cy5, u)
            radius_sq[k] = speed_sq * tau[k] * tau[k] * (1.0 + CERTIFY_MARGIN)
        return True
    for k in range(size):
        mx, my, jj = _panel_mean(tau[k], panels, b, n_panels, delta)
        if jj < 0:
            return False
        centre_x[k] = tile_x[k0 + k] - tau[k] * mx
        centre_y[k] = tile_y[k0 + k] - tau[k] * my
        radius_sq[k] = speed_sq * tau[k] * tau[k] * (1.0 + CERTIFY_MARGIN)
    return True


@njit(inline="always")
def _not_ruled_out(size, px, py, centre_x, centre_y, radius_sq, point_list, c):
    """Points k of a tile whose disc (centre_k, radius_k) holds the vessel at (px, py), i.e. where the
    vessel is not ruled out. Their indices go to ``point_list[c]``; returns their count.
    """
    count = 0
    for k in range(size):  # a vectorised count first: most candidates are ruled out at every point
        ex = centre_x[k] - px
        ey = centre_y[k] - py
        count += not (ex * ex + ey * ey > radius_sq[k] + 1e-300)
    if count == 0:
        return 0
    m = 0
    for k in range(size):
        ex = centre_x[k] - px
        ey = centre_y[k] - py
        point_list[c, m] = k  # branch-free: the slot is kept only where the point passes
        m += not (ex * ex + ey * ey > radius_sq[k] + 1e-300)
    return m


@njit(inline="always")
def _iterations_needed(
    candidates, n_cand, lo, hi, upper, lower, slope_tail, n_panels, delta, slack, tolerance, certified
):
    """Fixed-point iterations k after which every certifiable candidate's iterate is within ``tolerance``
    (relative) of its exact time at every point of the tile.

    At a point q the iterates and the exact time T* all lie in [T₀(q)·dn, T₀(q)·up] (the candidate's band
    factors ``lower``, ``upper``; module docstring), so the start is within (up − dn)/dn of T* relatively, and
    each iteration shrinks the error by L = hi·rate at least, rate = sup ‖m̃′‖ over the panels from the
    candidate's lower bound on (``slope_tail``) / (U − W): k is the least with L^k·(up − dn)/dn ≤ tolerance. A
    candidate whose map does not provably contract there (L ≥ 1, an unbounded band) or needs more than
    ITERATION_BUDGET is marked uncertified: it gets the budget, and its times are then certified point by
    point (:func:`_refine`). Writes ``certified[c]``; returns k.
    """
    needed = 0
    for c in range(n_cand):
        i = candidates[c]
        panel = min(int(lo[i] / delta), n_panels - 1)
        rate = slope_tail[panel] / slack if slack > 0.0 else math.inf
        certified[c] = 0
        gap = (upper[i] - lower[i]) / lower[i] if lower[i] > 0.0 else math.inf
        if gap <= tolerance:
            certified[c] = 1
            continue
        contraction = hi[i] * rate
        if not contraction < 1.0:
            continue
        k = 0
        while gap > tolerance and k <= ITERATION_BUDGET:
            gap *= contraction
            k += 1
        if gap <= tolerance:
            certified[c] = 1
            needed = max(needed, k)
        else:
            needed = ITERATION_BUDGET
    return needed


@njit(fastmath={"contract"})  # called, not inlined: two call sites, inlined they doubled the compile
def _refine(
    gx, gy, gt, m, speed, speed_sq, mean_bound, slope_tail, tolerance, floor, panels, panel_ok, b, n_panels, delta
):
    """Certify the times gt of m offsets (gx, gy) point by point, iterating further where needed; returns
    status bits.

    g̃(τ) = U·τ − ‖d − τ·m̃(τ)‖ has g̃′ ≥ s = U − W − τ·sup‖m̃′‖ wherever that is positive, so a time T with
    |g̃(T)| ≤ e·s (e = ``tolerance``·max(T, floor), s taken over [T/2, T + e]) is within e of the root. A point
    that is not certified after MAX_ITERATIONS further iterations is reported (STATUS_NO_CONTRACTION), one
    whose time leaves the panel table too (STATUS_OUT_OF_TABLE).
    """
    flags = 0
    for q in range(m):
        dx = gx[q]
        dy = gy[q]
        dd = dx * dx + dy * dy
        times = gt[q]
        done = False
        for _ in range(MAX_ITERATIONS + 1):
            if not (times > 0.0 and times < math.inf):
                done = True
                break
            mx, my, jj = _panel_mean(times, panels, b, n_panels, delta)
            if jj < 0:
                flags |= STATUS_OUT_OF_TABLE
                done = True
                break
            if not panel_ok[b, jj]:
                flags |= STATUS_BAD_PANEL
            error = tolerance * max(times, floor)
            panel = min(int(0.5 * times / delta), n_panels - 1)
            slack = speed - mean_bound - (times + error) * slope_tail[panel]
            ex = dx - times * mx
            ey = dy - times * my
            residual = speed * times - math.sqrt(ex * ex + ey * ey)
            if slack > 0.0 and abs(residual) <= error * slack:
                done = True
                break
            times = straight_travel_time(dx, dy, dd, mx, my, speed_sq)
        gt[q] = times
        if not done:
            flags |= STATUS_NO_CONTRACTION
    return flags


@njit(fastmath={"contract"})
def _partition_one(
    b,
    positions,
    tile_x,
    tile_y,
    tile_start,
    tile_box,
    tile_radius,
    tile_point,
    density,
    cell_area,
    speed,
    tolerance,
    w0,
    panels,
    panel_ok,
    n_panels,
    delta,
    band_up,
    band_dn,
    mean_bounds,
    slope_tail,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    status,
    work,
    bins_of,
):
    """Warped partition and statistics of copy ``b``; writes row ``b`` of the outputs.

    Per tile: bounds of every vessel's time over the tile; the vessels whose lower bound does not exceed
    the least upper bound are the candidates. The candidate likeliest to own the tile gets its final time
    T̃ (T₀ and the fixed-point iterations) at every point. Every other candidate j is then ruled out at a
    point q by one disc test that certifies T̃_j > T̃ (see the module docstring: the drifted disc
    ‖q − p_j − D̃(τ)‖ > Uτ with τ = (T̃ + ε)·(1 + margin), or the frozen-current disc at τ = T̃/dn_j), and
    gets its own final time only where it is not. Least costs and labels are kept per point (tile order,
    ties to the lowest index as argmin), and the masses, first moments and cell costs are summed in one
    pass over the copy's points at the end.

    ``work`` is the tuple of work arrays of :func:`_work_arrays`; its band bins were last filled for copy
    ``bins_of`` (−1: never) and are reused when this copy's band table is the same (copies in lockstep).
    Returns the copy whose bins ``work`` now holds.
    """
    scratch, point_list, tile_label, tile_cost, bins, per_vessel, per_vessel_int, sums = work
    n = positions.shape[1]
    n_tiles = tile_start.shape[0] - 1
    speed_sq = speed * speed
    tau = scratch[0]
    centre_x = scratch[1]
    best = scratch[2]
    gx = scratch[3]
    gy = scratch[4]
    gt = scratch[5]
    owner_x = scratch[6]
    owner_y = scratch[7]
    owner_final = scratch[8]
    centre_y = scratch[9]
    radius_sq = scratch[10]
    lo = per_vessel[0]
    hi = per_vessel[1]
    upper = per_vessel[2]
    lower = per_vessel[3]
    vx = per_vessel[4]
    vy = per_vessel[5]
    candidates = per_vessel_int[0]
    list_size = per_vessel_int[1]
    certified = per_vessel_int[2]
    w0x = w0[b, 0]
    w0y = w0[b, 1]
    w0n = math.sqrt(w0x * w0x + w0y * w0y)
    copy_panels = n_panels[b]
    copy_delta = delta[b]
    up = band_up[b]
    dn = band_dn[b]
    prune = w0n < speed
    lipschitz = 1.0 / (speed - w0n) if prune else math.inf
    inv_fast = 1.0 / (speed + w0n)
    iterate = copy_panels > 0  # the copy has mean-current panels: the exact time, by the fixed point
    iterations = 0
    floor = 0.0
    mean_bound = mean_bounds[b, 0]
    slope_bound = mean_bounds[b, 1]
    # |dΦ̃/dτ| ≤ Φ̃·|m̃′|/(U − W): the contraction of the fixed point per second of travel time
    slack = speed - mean_bound
    tail = slope_tail[b]
    if iterate and not _same_bands(bins_of, b, n_panels, delta, band_up):
        _band_bins(up, copy_panels, copy_delta, BINS_PER_PANEL, bins)
        bins_of = b
    inv_bin = BINS_PER_PANEL / copy_delta
    last_bin = min(bins.shape[0], (copy_panels + 1) * BINS_PER_PANEL)
    flags = 0
    for i in range(n):
        vx[i] = positions[b, i, 0]
        vy[i] = positions[b, i, 1]
    for tile in range(n_tiles):
        k0 = tile_start[tile]
        size = tile_start[tile + 1] - k0
        if prune:
            _frozen_bounds(
                vx,
                vy,
                n,
                tile_box[tile, 0],
                tile_box[tile, 1],
                tile_box[tile, 2],
                tile_box[tile, 3],
                tile_radius[tile],
                w0x,
                w0y,
                speed,
                speed_sq,
                lipschitz,
                inv_fast,
                lo,
                hi,
            )
            for i in range(n):
                if iterate:
                    position = hi[i] * inv_bin
                    row = bins[int(position)] if position < last_bin else copy_panels
                    upper[i] = up[row]
                    lower[i] = dn[row]
                else:
                    upper[i] = 1.0 + BOUND_MARGIN
                    lower[i] = 1.0 - BOUND_MARGIN
                lo[i] *= lower[i]
                hi[i] *= upper[i]
        else:  # the current beats U somewhere: no bounds, every vessel everywhere
            for i in range(n):
                lo[i] = 0.0
                hi[i] = math.inf
                upper[i] = math.inf
                lower[i] = 0.0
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
        if iterate:
            floor = tile_radius[tile] / speed
            iterations = _iterations_needed(
                candidates, n_cand, lo, hi, upper, lower, tail, copy_panels, copy_delta, slack, tolerance, certified
            )
        # the likeliest owner's final time everywhere
        owner = candidates[likeliest]
        for k in range(size):
            owner_x[k] = tile_x[k0 + k] - vx[owner]
            owner_y[k] = tile_y[k0 + k] - vy[owner]
        flags |= _final_times(
            owner_x,
            owner_y,
            owner_final,
            size,
            w0x,
            w0y,
            speed_sq,
            iterations,
            lo[owner],
            hi[owner],
            panels,
            panel_ok,
            b,
            copy_panels,
            copy_delta,
        )
        if iterate and not certified[likeliest]:
            flags |= _refine(
                owner_x, owner_y, owner_final, size, speed, speed_sq, mean_bound, tail, tolerance, floor, panels,
                panel_ok, b, copy_panels, copy_delta,
            )  # fmt: skip
        for k in range(size):
            cost = (speed * owner_final[k]) * (speed * owner_final[k])
            best[k] = cost
            tile_cost[k0 + k] = cost
            tile_label[k0 + k] = owner if cost < math.inf else -1
        if n_cand == 1:
            continue
        # the discs that rule the others out: drifted (D̃) when the fixed point contracts enough, else frozen
        drifted = False
        if iterate and prune:
            # the owner's time is certified within e = tolerance·max(T̃, floor): τ = T̃ + e bounds its exact time
            low = math.inf
            high = 0.0
            for k in range(size):
                tau[k] = (owner_final[k] + tolerance * max(owner_final[k], floor)) * (1.0 + CERTIFY_MARGIN)
                low = min(low, tau[k])
                high = max(high, tau[k])
            # the drifted discs are nested while |D̃′| ≤ W + τ·|m̃′| stays below U
            if high < math.inf and mean_bound + high * (1.0 + CERTIFY_MARGIN) * slope_bound < speed * (
                1.0 - CERTIFY_MARGIN
            ):
                drifted = _drifted_discs(
                    tile_x,
                    tile_y,
                    k0,
                    size,
                    tau,
                    low,
                    high,
                    centre_x,
                    centre_y,
                    radius_sq,
                    speed_sq,
                    panels,
                    b,
                    copy_panels,
                    copy_delta,
                )
        for c in range(n_cand):
            list_size[c] = 0
            if c == likeliest:
                continue
            i = candidates[c]
            if not drifted:  # frozen discs: T₀,j > T̃/dn_j rules j out (its iterates are ≥ T₀,j·dn_j)
                stretch = (1.0 + CERTIFY_MARGIN) / lower[i] if lower[i] > 0.0 else math.inf
                for k in range(size):
                    reach_k = (owner_final[k] + tolerance * max(owner_final[k], floor) * iterate) * stretch
                    centre_x[k] = tile_x[k0 + k] - w0x * reach_k
                    centre_y[k] = tile_y[k0 + k] - w0y * reach_k
                    radius_sq[k] = speed_sq * reach_k * reach_k * (1.0 + CERTIFY_MARGIN)
            list_size[c] = _not_ruled_out(size, vx[i], vy[i], centre_x, centre_y, radius_sq, point_list, c)
        # the others' final times where they are not ruled out; least cost, ties to the lowest index
        for c in range(n_cand):
            m = list_size[c]
            if m == 0:
                continue
            i = candidates[c]
            for q in range(m):
                k = point_list[c, q]
                gx[q] = tile_x[k0 + k] - vx[i]
                gy[q] = tile_y[k0 + k] - vy[i]
            flags |= _final_times(
                gx,
                gy,
                gt,
                m,
                w0x,
                w0y,
                speed_sq,
                iterations,
                lo[i],
                hi[i],
                panels,
                panel_ok,
                b,
                copy_panels,
                copy_delta,
            )
            if iterate and not certified[c]:
                flags |= _refine(
                    gx, gy, gt, m, speed, speed_sq, mean_bound, tail, tolerance, floor, panels, panel_ok, b,
                    copy_panels, copy_delta,
                )  # fmt: skip
            for q in range(m):
                k = point_list[c, q]
                cost = (speed * gt[q]) * (speed * gt[q])
                label = tile_label[k0 + k]
                if cost < best[k] or (cost == best[k] and cost < math.inf and i < label):
                    best[k] = cost
                    tile_cost[k0 + k] = cost
                    tile_label[k0 + k] = i
    _accumulate(
        b,
        positions,
        tile_x,
        tile_y,
        tile_point,
        density,
        cell_area,
        tile_label,
        tile_cost,
        labels,
        masses,
        centroids,
        cell_costs,
        unreachable,
        sums,
    )
    status[b] = flags
    return bins_of


@njit(inline="always")
def _same_bands(other, b, n_panels, delta, band_up):
    """Whether copy ``other`` (−1: none) has the band table of copy ``b``."""
    if other < 0 or n_panels[other] != n_panels[b] or delta[other] != delta[b]:
        return False
    for row in range(n_panels[b] + 1):
        if band_up[other, row] != band_up[b, row]:
            return False
    return True


@njit(inline="always")
def _accumulate(
    b,
    positions,
    tile_x,
    tile_y,
    tile_point,
    density,
    cell_area,
    tile_label,
    tile_cost,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    sums,
):
    """Masses, centroids, cell costs and the unreachable mass of copy ``b`` from its per-point labels and
    costs (tile order), and the labels in grid order; ``sums`` is an (n, 4) work array.
    """
    n = positions.shape[1]
    for i in range(n):
        for column in range(4):
            sums[i, column] = 0.0
    missing = 0.0
    for k in range(tile_point.shape[0]):
        point = tile_point[k]
        owner = tile_label[k]
        labels[b, point] = owner
        weight = density[b, point] * cell_area
        if owner >= 0:
            sums[owner, 0] += weight
            sums[owner, 1] += weight * tile_x[k]
            sums[owner, 2] += weight * tile_y[k]
            sums[owner, 3] += weight * tile_cost[k]
        else:
            missing += weight
    for i in range(n):
        mass = sums[i, 0]
        masses[b, i] = mass
        cell_costs[b, i] = sums[i, 3]
        if mass > 0.0:
            centroids[b, i, 0] = sums[i, 1] / mass
            centroids[b, i, 1] = sums[i, 2] / mass
        else:  # an empty cell's centroid is the vessel itself
            centroids[b, i, 0] = positions[b, i, 0]
            centroids[b, i, 1] = positions[b, i, 1]
    unreachable[b] = missing


@njit(inline="always")
def _work_arrays(n, tile_start, n_cells, n_panels):
    """The work arrays of :func:`_partition_one`, sized for the largest tile and the longest panel table."""
    largest = 0
    for tile in range(tile_start.shape[0] - 1):
        largest = max(largest, tile_start[tile + 1] - tile_start[tile])
    most_panels = 0
    for b in range(n_panels.shape[0]):
        most_panels = max(most_panels, n_panels[b])
    return (
        np.empty((11, largest)),
        np.empty((n, largest), dtype=np.int64),
        np.empty(n_cells, dtype=np.int64),
        np.empty(n_cells),
        np.empty((most_panels + 1) * BINS_PER_PANEL, dtype=np.int64),
        np.empty((6, n)),
        np.empty((3, n), dtype=np.int64),
        np.empty((n, 4)),
    )


@njit
def partition_serial(
    positions,
    tile_x,
    tile_y,
    tile_start,
    tile_box,
    tile_radius,
    tile_point,
    density,
    cell_area,
    speed,
    tolerance,
    w0,
    panels,
    panel_ok,
    n_panels,
    delta,
    band_up,
    band_dn,
    mean_bounds,
    slope_tail,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    status,
):
    """:func:`_partition_one` for every copy, one after the other."""
    work = _work_arrays(positions.shape[1], tile_start, tile_x.shape[0], n_panels)
    bins_of = np.int64(-1)  # not a literal: a literal -1 fed back would compile _partition_one twice
    for b in range(positions.shape[0]):
        bins_of = _partition_one(
            b,
            positions,
            tile_x,
            tile_y,
            tile_start,
            tile_box,
            tile_radius,
            tile_point,
            density,
            cell_area,
            speed,
            tolerance,
            w0,
            panels,
            panel_ok,
            n_panels,
            delta,
            band_up,
            band_dn,
            mean_bounds,
            slope_tail,
            labels,
            masses,
            centroids,
            cell_costs,
            unreachable,
            status,
            work,
            bins_of,
        )


@njit(parallel=True)
def partition_parallel(
    positions,
    tile_x,
    tile_y,
    tile_start,
    tile_box,
    tile_radius,
    tile_point,
    density,
    cell_area,
    speed,
    tolerance,
    w0,
    panels,
    panel_ok,
    n_panels,
    delta,
    band_up,
    band_dn,
    mean_bounds,
    slope_tail,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    status,
):
    """:func:`_partition_one` for every copy, the copies spread over the cores in contiguous chunks (each
    copy's arithmetic is the serial one: the results are bit-identical to :func:`partition_serial`).
    """
    batch = positions.shape[0]
    chunks = min(batch, PARALLEL_CHUNKS)
    for chunk in prange(chunks):
        work = _work_arrays(positions.shape[1], tile_start, tile_x.shape[0], n_panels)
        bins_of = np.int64(-1)  # not a literal: a literal -1 fed back would compile _partition_one twice
        for b in range(chunk * batch // chunks, (chunk + 1) * batch // chunks):
            bins_of = _partition_one(
                b,
                positions,
                tile_x,
                tile_y,
                tile_start,
                tile_box,
                tile_radius,
                tile_point,
                density,
                cell_area,
                speed,
                tolerance,
                w0,
                panels,
                panel_ok,
                n_panels,
                delta,
                band_up,
                band_dn,
                mean_bounds,
                slope_tail,
                labels,
                masses,
                centroids,
                cell_costs,
                unreachable,
                status,
                work,
                bins_of,
            )


@njit(fastmath={"reassoc", "nsz", "contract"}, inline="always")
def _euclidean_one(
    b,
    positions,
    grid_x,
    grid_y,
    density,
    cell_area,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    vx,
    vy,
    mass,
    first_x,
    first_y,
    cost_sum,
):
    """Euclidean partition of copy ``b`` by brute force, point by point: every vessel's ‖q − p‖² (ties to
    the lowest index, as argmin), and the point's weight, first moment and cost added to its owner. No
    tiles and no bounds: at a handful of vessels this costs less than the tiles' bookkeeping. ``vx`` …
    ``cost_sum`` are (n,) scratch arrays.
    """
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
def euclidean_serial(
    positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs, unreachable, status
):
    """:func:`_euclidean_one` for every copy, one after the other."""
    n = positions.shape[1]
    scratch = np.empty((6, n))
    for b in range(positions.shape[0]):
        _euclidean_one(
            b,
            positions,
            grid_x,
            grid_y,
            density,
            cell_area,
            labels,
            masses,
            centroids,
            cell_costs,
            unreachable,
            scratch[0],
            scratch[1],
            scratch[2],
            scratch[3],
            scratch[4],
            scratch[5],
        )
        status[b] = 0


@njit(parallel=True)
def euclidean_parallel(
    positions, grid_x, grid_y, density, cell_area, labels, masses, centroids, cell_costs, unreachable, status
):
    """:func:`_euclidean_one` for every copy, the copies spread over the cores (each copy's arithmetic is
    the serial one, so the results are bit-identical to :func:`euclidean_serial`).
    """
    n = positions.shape[1]
    for b in prange(positions.shape[0]):
        scratch = np.empty((6, n))
        _euclidean_one(
            b,
            positions,
            grid_x,
            grid_y,
            density,
            cell_area,
            labels,
            masses,
            centroids,
            cell_costs,
            unreachable,
            scratch[0],
            scratch[1],
            scratch[2],
            scratch[3],
            scratch[4],
            scratch[5],
        )
        status[b] = 0


#: Relative margin by which a vessel's least squared distance to a tile must exceed the least farthest one
#: before the Euclidean kernel leaves it out of the tile (rounding in the box arithmetic).
EUCLIDEAN_MARGIN = 1e-9


@njit(fastmath={"reassoc", "nsz", "contract"}, inline="always")
def _euclidean_tiles_one(
    b,
    positions,
    tile_x,
    tile_y,
    tile_start,
    tile_box,
    tile_point,
    density,
    cell_area,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    vx,
    vy,
    candidates,
    sums,
    best,
    owner_of,
):
    """Euclidean partition of copy ``b`` tile by tile: a vessel whose least squared distance to a tile's box
    exceeds the least farthest squared distance of any vessel owns none of its points and is left out; a tile
    with one candidate goes to it whole (no comparisons), the others compare their candidates only, candidate
    by candidate over the tile's points (a vectorised loop; ties to the lowest index, as argmin).
    ``vx``, ``vy`` (n,), ``candidates`` (n,) int, ``sums`` (n, 4), ``best`` and ``owner_of`` (largest tile,)
    are work arrays.
    """
    n = positions.shape[1]
    for i in range(n):
        vx[i] = positions[b, i, 0]
        vy[i] = positions[b, i, 1]
        for column in range(4):
            sums[i, column] = 0.0
    for tile in range(tile_start.shape[0] - 1):
        x_lo = tile_box[tile, 0]
        x_hi = tile_box[tile, 1]
        y_lo = tile_box[tile, 2]
        y_hi = tile_box[tile, 3]
        least_far = math.inf
        for i in range(n):
            far_x = max(vx[i] - x_lo, x_hi - vx[i])
            far_y = max(vy[i] - y_lo, y_hi - vy[i])
            least_far = min(least_far, far_x * far_x + far_y * far_y)
        least_far *= 1.0 + EUCLIDEAN_MARGIN
        n_cand = 0
        for i in range(n):
            near_x = max(x_lo - vx[i], 0.0, vx[i] - x_hi)
            near_y = max(y_lo - vy[i], 0.0, vy[i] - y_hi)
            if near_x * near_x + near_y * near_y <= least_far:
                candidates[n_cand] = i
                n_cand += 1
        k0 = tile_start[tile]
        size = tile_start[tile + 1] - k0
        first = candidates[0]
        px = vx[first]
        py = vy[first]
        for k in range(size):
            dx = tile_x[k0 + k] - px
            dy = tile_y[k0 + k] - py
            best[k] = dx * dx + dy * dy
            owner_of[k] = first
        for c in range(1, n_cand):
            i = candidates[c]
            px = vx[i]
            py = vy[i]
            for k in range(size):
                dx = tile_x[k0 + k] - px
                dy = tile_y[k0 + k] - py
                cost = dx * dx + dy * dy
                closer = cost < best[k]
                best[k] = cost if closer else best[k]
                owner_of[k] = i if closer else owner_of[k]
        for k in range(size):
            owner = owner_of[k]
            point = tile_point[k0 + k]
            labels[b, point] = owner
            weight = density[b, point] * cell_area
            sums[owner, 0] += weight
            sums[owner, 1] += weight * tile_x[k0 + k]
            sums[owner, 2] += weight * tile_y[k0 + k]
            sums[owner, 3] += weight * best[k]
    for i in range(n):
        mass = sums[i, 0]
        masses[b, i] = mass
        cell_costs[b, i] = sums[i, 3]
        if mass > 0.0:
            centroids[b, i, 0] = sums[i, 1] / mass
            centroids[b, i, 1] = sums[i, 2] / mass
        else:  # an empty cell's centroid is the vessel itself
            centroids[b, i, 0] = vx[i]
            centroids[b, i, 1] = vy[i]
    unreachable[b] = 0.0


@njit(inline="always")
def _euclidean_work(n, tile_start):
    """The work arrays of :func:`_euclidean_tiles_one`."""
    largest = 0
    for tile in range(tile_start.shape[0] - 1):
        largest = max(largest, tile_start[tile + 1] - tile_start[tile])
    return (
        np.empty((2, n)),
        np.empty(n, dtype=np.int64),
        np.empty((n, 4)),
        np.empty(largest),
        np.empty(largest, dtype=np.int64),
    )


@njit
def euclidean_tiles_serial(
    positions,
    tile_x,
    tile_y,
    tile_start,
    tile_box,
    tile_point,
    density,
    cell_area,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    status,
):
    """:func:`_euclidean_tiles_one` for every copy, one after the other."""
    scratch, candidates, sums, best, owner_of = _euclidean_work(positions.shape[1], tile_start)
    for b in range(positions.shape[0]):
        _euclidean_tiles_one(
            b,
            positions,
            tile_x,
            tile_y,
            tile_start,
            tile_box,
            tile_point,
            density,
            cell_area,
            labels,
            masses,
            centroids,
            cell_costs,
            unreachable,
            scratch[0],
            scratch[1],
            candidates,
            sums,
            best,
            owner_of,
        )
        status[b] = 0


@njit(parallel=True)
def euclidean_tiles_parallel(
    positions,
    tile_x,
    tile_y,
    tile_start,
    tile_box,
    tile_point,
    density,
    cell_area,
    labels,
    masses,
    centroids,
    cell_costs,
    unreachable,
    status,
):
    """:func:`euclidean_tiles_serial` with the copies spread over the cores in contiguous chunks (each copy's
    arithmetic is the serial one: bit-identical results).
    """
    batch = positions.shape[0]
    chunks = min(batch, PARALLEL_CHUNKS)
    for chunk in prange(chunks):
        scratch, candidates, sums, best, owner_of = _euclidean_work(positions.shape[1], tile_start)
        for b in range(chunk * batch // chunks, (chunk + 1) * batch // chunks):
            _euclidean_tiles_one(
                b,
                positions,
                tile_x,
                tile_y,
                tile_start,
                tile_box,
                tile_point,
                density,
                cell_area,
                labels,
                masses,
                centroids,
                cell_costs,
                unreachable,
                scratch[0],
                scratch[1],
                candidates,
                sums,
                best,
                owner_of,
            )
            status[b] = 0
