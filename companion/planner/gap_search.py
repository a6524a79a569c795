"""Gap search: a shortest path through the predicted free space, for fields the fixed candidate
family of :mod:`companion.planner.optimal` cannot thread.

Frame: the route frame ``(s, y, h)`` (along-route distance, lateral offset right positive,
height above the route's altitude; metres) of :class:`companion.planner.route.RouteFrame`.

**Lattice.** Columns every ``ds_m`` ahead of the ownship (``s0``) up to the encounter horizon or
the route's end; rows every ``dy_m`` across the route within ``half_width_m``; one grid per
*layer* (a target height, reached at the climb gradient from the ownship's height ``h0``; the
planner asks for a few: the current height, the route's, the floor and the ceiling).

**Free space.** A cell is blocked when some track, predicted in a straight line (its velocity in
the route frame), is inside its inflated volume plus ``buffer_m`` at any time the ownship could
be at that column: between ``(s - s0) / v`` (straight along the route) and ``SLACK`` times that
(a detour is longer). Moving tracks are sampled at ``SAMPLES`` times over that window, each
disc widened by half the distance the track covers between samples, so the blocked set is a
superset of the swept one. Stationary tracks need one sample. Several grids are built at once,
each with its own inflation per track and per column: the planner asks for its commit margin
(a path that also *lasts*), its plain margin, and two smaller ones for the best effort when no
path clears the full one.

**Path.** Dynamic programming column by column (:func:`forward_costs`): only forward moves, at
most ``max_step`` rows per column (a crossing angle of at most ``atan(max_step dy / ds)``: 56
degrees with the planner's 3 rows of 25 m per 50 m column), cost = length. The caller picks the end cell (the planner: the cheapest of
length plus a rejoin allowance at the last column, and the route's own row at its end when the
route ends inside the lattice) and traces the path back (:func:`trace_rows`); it is then
shortened by line of sight over the same grid (:func:`shorten`: a segment is kept only if every
column it crosses is free at both neighbouring rows).

**Climbing search** (:func:`build_levels`, :func:`forward_costs_levels`, :func:`trace_levels`,
:func:`path_ends_levels`, :func:`shorten_levels`): the same columns and rows over evenly spaced
constant-height levels, the path changing level between columns within the gradients (below).

**What it promises.** Nothing by itself: the result is a *proposal*. The planner turns it into
knots and checks it like any other candidate, in continuous time, on the flyable trajectory
(turn arcs, rate-limited climbs), so a discretisation error can cost a candidate, never
separation. Simplifications (stated, not hidden): tracks move straight in the *route frame*
(exact on a straight leg; approximate near a route's corners), and the ownship's time at a column
is bracketed, not computed from the path.

Pure: arrays in, arrays out; no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

SLACK = 1.4  # the ownship reaches a column at most this many times later than straight along the route
SAMPLES = 4  # samples of a moving track's position over a column's time window
STATIONARY_MPS = 0.05  # slower than this (route-frame speed): one sample suffices
VERTICAL_BUFFER_M = 5.0  # the layers' heights are where the plan flies, within this
INF = np.inf


@dataclass(frozen=True, kw_only=True)
class Lattice:
    """The search grid. ``s_m`` (C,) column stations, ``y_m`` (R,) row offsets (ascending,
    evenly ``dy_m`` apart, 0 among them), ``h_m`` (L, C) each layer's height at each column."""

    s_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    h_m: NDArray[np.float64]
    ds_m: float
    dy_m: float

    @staticmethod
    def build(*, s0_m: float, y0_m: float, h0_m: float, layers_h_m: tuple[float, ...], s_end_m: float,
              ds_m: float, dy_m: float, half_width_m: float, climb_gradient: float, descent_gradient: float) -> "Lattice":
        """Columns from ``s0 + ds`` to ``s_end_m`` (at least one), rows covering ``half_width_m``
        and the ownship's own offset, layers ramping from ``h0`` to each target height at the
        given gradients (metres of height per metre along)."""
        n_cols = max(int((s_end_m - s0_m) // ds_m), 1)
        s = s0_m + ds_m * np.arange(1, n_cols + 1)
        w = max(half_width_m, abs(y0_m) + 2.0 * dy_m)
        n_half = int(np.ceil(w / dy_m))
        y = dy_m * np.arange(-n_half, n_half + 1, dtype=float)
        along = s - s0_m
        h = np.empty((len(layers_h_m), n_cols))
        for i, target in enumerate(layers_h_m):
            grad = climb_gradient if target > h0_m else descent_gradient
            dh = target - h0_m
            h[i] = target if grad <= 0 else h0_m + np.sign(dh) * np.minimum(along * grad, abs(dh))
        return Lattice(s_m=s, y_m=y, h_m=h, ds_m=float(ds_m), dy_m=float(dy_m))


@dataclass(frozen=True, kw_only=True)
class TrackField:
    """Tracks in the route frame, each ``(n,)``: position ``s_m``, ``y_m``, ``h_m`` and velocity
    ``vs_mps``, ``vy_mps``, ``vh_mps``; ``rh_m`` / ``rv_m`` the horizontal and vertical extents of
    each one's volume before inflation (metres). ``sphere``: the volume is a spheroid with those
    semi-axes, else a cylinder (one bool for every track, or ``(n,)`` one per track: per-class
    volumes)."""

    s_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    h_m: NDArray[np.float64]
    vs_mps: NDArray[np.float64]
    vy_mps: NDArray[np.float64]
    vh_mps: NDArray[np.float64]
    rh_m: NDArray[np.float64]
    rv_m: NDArray[np.float64]
    sphere: bool | NDArray[np.bool_]


def blocked_cells(lat: Lattice, field: TrackField, *, s0_m: float, speed_mps: float, inflate_m: NDArray[np.float64],
                  extra_m: NDArray[np.float64], buffer_m: float) -> NDArray[np.bool_]:
    """``(G, L, C, R)`` bool: cell ``(l, c, r)`` of grid ``g`` is blocked (see the module doc).
    Grid ``g`` inflates track ``n``'s extents by ``inflate_m[g, n]`` (G, n) plus ``extra_m[g, c]``
    (G, C) at column ``c`` (metres; the sum >= 0)."""
    G = extra_m.shape[0]
    L, C = lat.h_m.shape
    R = lat.y_m.shape[0]
    out = np.zeros((G, L, C, R), bool)
    n = field.s_m.shape[0]
    if n == 0 or C == 0:
        return out
    along = lat.s_m - s0_m
    t_lo = along / speed_mps
    t_hi = SLACK * t_lo + lat.ds_m / speed_mps
    speed_h = np.hypot(field.vs_mps, field.vy_mps)
    moving = (speed_h > STATIONARY_MPS) | (np.abs(field.vh_mps) > STATIONARY_MPS)
    # A track whose inflated disc cannot reach the lattice's box at any sampled time blocks no
    # cell: leave it out (the result is the same; traffic far off the route costs nothing).
    # Bounds over every sample time: the track's extent plus the largest inflation, the buffer
    # and the largest sweep widening (half the distance between samples, below).
    t0, t1 = min(float(t_lo.min()), 0.0), float(t_hi.max())
    sweep_max = speed_h * float((t_hi - t_lo).max()) / (2.0 * (SAMPLES - 1))
    reach = field.rh_m + float(extra_m.max()) + inflate_m.max(axis=0) + buffer_m + sweep_max
    s_a, s_b = field.s_m + field.vs_mps * t0, field.s_m + field.vs_mps * t1
    y_a, y_b = field.y_m + field.vy_mps * t0, field.y_m + field.vy_mps * t1
    near = ((np.maximum(s_a, s_b) > lat.s_m[0] - reach) & (np.minimum(s_a, s_b) < lat.s_m[-1] + reach)
            & (np.maximum(y_a, y_b) > lat.y_m[0] - reach) & (np.minimum(y_a, y_b) < lat.y_m[-1] + reach))
    counts = np.zeros(G * L * C * (R + 1), np.int64)
    for group, k in ((~moving, 1), (moving, SAMPLES)):
        idx = np.flatnonzero(group & near)
        if idx.size == 0:
            continue
        frac = np.linspace(0.0, 1.0, k) if k > 1 else np.zeros(1)
        tau = t_lo[:, None] + (t_hi - t_lo)[:, None] * frac[None, :]  # (C, k)
        # half the distance between samples widens each disc (the swept set is covered)
        sweep = (speed_h[idx][None, :] * ((t_hi - t_lo) / max(k - 1, 1))[:, None] * 0.5) if k > 1 else np.zeros((C, idx.size))
        vsweep = (np.abs(field.vh_mps[idx])[None, :] * ((t_hi - t_lo) / max(k - 1, 1))[:, None] * 0.5) if k > 1 else sweep
        S = field.s_m[idx][None, None, :] + field.vs_mps[idx][None, None, :] * tau[:, :, None]  # (C, k, m)
        Y = field.y_m[idx][None, None, :] + field.vy_mps[idx][None, None, :] * tau[:, :, None]
        Hn = field.h_m[idx][None, None, :] + field.vh_mps[idx][None, None, :] * tau[:, :, None]
        d_s = S - lat.s_m[:, None, None]  # (C, k, m)
        dv = Hn[None, None] - lat.h_m[None, :, :, None, None]  # (1, L, C, k, m)
        ex = extra_m[:, None, :, None, None] + inflate_m[:, idx][:, None, None, None, :]  # (G, 1, C, 1, m)
        rh = field.rh_m[idx][None, None, None, None, :] + ex + buffer_m + sweep[None, None, :, None, :]
        rv = field.rv_m[idx][None, None, None, None, :] + ex + VERTICAL_BUFFER_M + vsweep[None, None, :, None, :]
        sph = np.broadcast_to(np.asarray(field.sphere, bool), (n,))[idx]
        r2 = None
        if sph.any():
            q = 1.0 - (dv / rv) ** 2
            r2 = np.where(q > 0.0, rh * rh * q, -1.0)
        if not sph.all():
            r2_cyl = np.where(np.abs(dv) < rv, rh * rh, -1.0)
            r2 = r2_cyl if r2 is None else np.where(sph, r2, r2_cyl)
        w2 = r2 - d_s[None, None] ** 2  # (G, L, C, k, m): half-chord squared across the column
        g_i, l_i, c_i, k_i, m_i = np.nonzero(w2 > 0.0)
        if g_i.size == 0:
            continue
        w = np.sqrt(w2[g_i, l_i, c_i, k_i, m_i])
        yc = Y[c_i, k_i, m_i]
        lo = np.clip(np.ceil((yc - w - lat.y_m[0]) / lat.dy_m), 0, R).astype(np.int64)
        hi = np.clip(np.floor((yc + w - lat.y_m[0]) / lat.dy_m) + 1, 0, R).astype(np.int64)
        keep = hi > lo
        base = ((g_i * L + l_i) * C + c_i) * (R + 1)
        counts += np.bincount((base + lo)[keep], minlength=counts.size)
        counts -= np.bincount((base + hi)[keep], minlength=counts.size)
    cum = np.cumsum(counts.reshape(G, L, C, R + 1), axis=-1)[..., :R]
    return cum > 0


def forward_costs(free: NDArray[np.bool_], lat: Lattice, *, y0_m: float, max_step: int) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    """Dynamic programming over each grid of ``free`` ``(P, C, R)``: ``cost`` (P, C, R), the
    length (metres) of the shortest forward cell path from the ownship at ``(s0, y0_m)`` (one
    column before the first) to each cell (inf: unreachable), and ``back`` (P, C, R), the step
    index (into ``-max_step .. max_step``) it arrived by."""
    P, C, R = free.shape
    ds, dy = lat.ds_m, lat.dy_m
    steps = np.arange(-max_step, max_step + 1)
    step_len = np.hypot(ds, steps * dy)  # (S,)
    out = np.full((P, C, R), INF)
    back = np.zeros((P, C, R), np.int8)
    cost = np.where(np.abs(lat.y_m - y0_m)[None, :] <= max_step * dy + 1e-9,
                    np.hypot(ds, lat.y_m - y0_m)[None, :], INF)
    out[:, 0] = np.where(free[:, 0], cost, INF)
    pad = np.full((P, R + 2 * max_step), INF)
    for c in range(1, C):
        pad[:, max_step:max_step + R] = out[:, c - 1]
        # option j arrives at row r from row r - steps[j]
        opts = np.stack([pad[:, max_step - s:max_step - s + R] + step_len[j] for j, s in enumerate(steps)], axis=0)
        j_best = np.argmin(opts, axis=0)  # (P, R)
        best = np.take_along_axis(opts, j_best[None], axis=0)[0]
        out[:, c] = np.where(free[:, c], best, INF)
        back[:, c] = j_best
        if not np.isfinite(out[:, c]).any():
            break  # walled off in every grid: nothing beyond is reachable (it stays inf)
    return out, back


def trace_rows(back: NDArray[np.int8], c_end: int, r_end: int, *, max_step: int) -> NDArray[np.int64]:
    """The row of each column ``0 .. c_end`` on the path :func:`forward_costs` found to cell
    ``(c_end, r_end)`` of one grid (``back`` (C, R))."""
    rows = np.empty(c_end + 1, np.int64)
    r = int(r_end)
    for c in range(c_end, -1, -1):
        rows[c] = r
        r -= int(back[c, r]) - max_step
    return rows


def path_ends(cost_to: NDArray[np.float64], lat: Lattice, *, route_length_m: float, rejoin_per_m: float,
              late_penalty_m: float, tan_max: float) -> list[tuple[int, int, int]]:
    """Where each grid's path should end, as ``(grid, column, row)`` (grids with no way through
    left out), from :func:`forward_costs`' ``cost_to`` (P, C, R). When the route ends inside the
    lattice: on the route (row ``y = 0``) at its end. Otherwise, or when that cell is out of
    reach (better to fly past the end and come back than to hit something): the cheapest cell
    of the last column, counting the rejoin it still needs (``rejoin_per_m`` metres per metre of
    offset, plus ``late_penalty_m`` when the rejoin, at ``tan_max`` lateral per metre along,
    cannot be done before the route ends)."""
    P, C, _ = cost_to.shape
    y_abs = np.abs(lat.y_m)
    c_route_end = int(np.searchsorted(lat.s_m, route_length_m - 0.5 * lat.ds_m))
    r0 = int(np.argmin(y_abs))
    ends = []
    if c_route_end < C - 1:
        ends = [(p, c_route_end, r0) for p in range(P) if np.isfinite(cost_to[p, c_route_end, r0])]
    if not ends:
        late = lat.s_m[-1] + y_abs / tan_max > route_length_m
        end_cost = cost_to[:, -1] + rejoin_per_m * y_abs + np.where(late, late_penalty_m, 0.0)
        ends = [(p, C - 1, int(np.argmin(end_cost[p]))) for p in range(P) if np.isfinite(end_cost[p].min())]
    return ends


def shorten(free: NDArray[np.bool_], lat: Lattice, rows: NDArray[np.int64], *, y0_m: float) -> list[int]:
    """Line-of-sight shortening of one cell path ``rows`` (columns ``0 .. C-1`` of it) through
    ``free`` (>= C, R): the columns kept as vertices (ascending; the last always). A straight
    segment between two kept vertices crosses only columns that are free at both rows either
    side of it. (:func:`shorten_levels` with one level.)"""
    return shorten_levels(free[None], lat, np.zeros_like(rows), rows, y0_m=y0_m, level0=0)


# ------------------------------------------------------------------ climbing search (levels)
#
# The layered search above flies each path at one target height (reached at the climb gradient):
# it cannot express "down under this, then up over that". The climbing search gives the lattice
# evenly spaced height *levels* instead (:func:`build_levels`: every layer a constant height,
# ``dz_m`` apart, the ownship's height among them) and lets the dynamic programme change level
# between columns by at most the climb / descent gradient allows, so a path is a cell sequence in
# (column, level, row). Cost: length along plus ``alt_weight`` per metre of height change.


def level_steps(*, dz_m: float, ds_m: float, climb_gradient: float, descent_gradient: float) -> tuple[int, int]:
    """Levels a path may climb / descend per column: ``(up, down)``, each at least 0."""
    return int(climb_gradient * ds_m / dz_m + 1e-9), int(descent_gradient * ds_m / dz_m + 1e-9)


def build_levels(*, s0_m: float, y0_m: float, h0_m: float, lo_h_m: float, hi_h_m: float, dz_m: float, s_end_m: float,
                 ds_m: float, dy_m: float, half_width_m: float) -> tuple[Lattice, int]:
    """A lattice whose layers are constant heights ``h0 + k dz`` within ``[lo_h, hi_h]`` (the
    ownship's height ``h0`` is one of them even when outside the band), and the index of the
    ownship's level. Columns and rows as :meth:`Lattice.build`."""
    k_lo = -int(np.floor((h0_m - lo_h_m) / dz_m + 1e-9)) if h0_m > lo_h_m else 0
    k_hi = int(np.floor((hi_h_m - h0_m) / dz_m + 1e-9)) if hi_h_m > h0_m else 0
    heights = h0_m + dz_m * np.arange(k_lo, k_hi + 1, dtype=float)
    flat = Lattice.build(s0_m=s0_m, y0_m=y0_m, h0_m=h0_m, layers_h_m=(h0_m,), s_end_m=s_end_m, ds_m=ds_m, dy_m=dy_m,
                         half_width_m=half_width_m, climb_gradient=0.0, descent_gradient=0.0)
    h = np.repeat(heights[:, None], flat.s_m.shape[0], axis=1)
    return Lattice(s_m=flat.s_m, y_m=flat.y_m, h_m=h, ds_m=flat.ds_m, dy_m=flat.dy_m), -k_lo


def forward_costs_levels(free: NDArray[np.bool_], lat: Lattice, *, y0_m: float, level0: int, max_step: int, up: int,
                         down: int, alt_weight: float) -> tuple[NDArray[np.float64], NDArray[np.int8], NDArray[np.int8]]:
    """Dynamic programming over each grid of ``free`` ``(P, L, C, R)`` (levels of
    :func:`build_levels`): ``cost`` (P, L, C, R) of the cheapest forward path from the ownship at
    ``(s0, level0, y0_m)`` (one column before the first) to each cell (inf: unreachable), and the
    row step (``-max_step .. max_step``) and level step (``-down .. up``) it arrived by."""
    P, L, C, R = free.shape
    ds, dy = lat.ds_m, lat.dy_m
    dz = float(lat.h_m[1, 0] - lat.h_m[0, 0]) if L > 1 else 0.0
    r_steps = np.arange(-max_step, max_step + 1)
    l_steps = np.arange(-down, up + 1)
    step_len = np.hypot(ds, r_steps * dy)
    out = np.full((P, L, C, R), INF)
    back_r = np.zeros((P, L, C, R), np.int8)
    back_l = np.zeros((P, L, C, R), np.int8)
    lv = np.arange(L)
    dl0 = lv - level0
    ok_l = (dl0 >= -down) & (dl0 <= up)
    ok_r = np.abs(lat.y_m - y0_m) <= max_step * dy + 1e-9
    c0 = np.hypot(ds, lat.y_m - y0_m)[None, :] + alt_weight * dz * np.abs(dl0)[:, None]
    out[:, :, 0] = np.where(free[:, :, 0] & ok_l[None, :, None] & ok_r[None, None, :], c0[None], INF)
    # separable: the row step's length does not depend on the level step, so the cheapest row
    # step into each (source level, row) first, then the cheapest level step over those
    mr, ml = max_step, max(down, up)
    pad_r = np.full((P, L, R + 2 * mr), INF)
    pad_m = np.full((P, L + 2 * ml, R), INF)
    pad_j = np.zeros((P, L + 2 * ml, R), np.int64)
    l_cost = alt_weight * dz * np.abs(l_steps)
    for c in range(1, C):
        pad_r[:, :, mr:mr + R] = out[:, :, c - 1]
        opts_r = np.stack([pad_r[:, :, mr - dr:mr - dr + R] + step_len[j] for j, dr in enumerate(r_steps)])
        j_r = np.argmin(opts_r, axis=0)  # (P, L, R): the row step into (source level, r)
        pad_m[:, ml:ml + L] = np.take_along_axis(opts_r, j_r[None], axis=0)[0]
        pad_j[:, ml:ml + L] = j_r
        opts_l = np.stack([pad_m[:, ml - dl:ml - dl + L] + l_cost[i] for i, dl in enumerate(l_steps)])
        j_l = np.argmin(opts_l, axis=0)  # (P, L, R): the level step into (l, r)
        best = np.take_along_axis(opts_l, j_l[None], axis=0)[0]
        src_j = np.take_along_axis(np.stack([pad_j[:, ml - dl:ml - dl + L] for dl in l_steps]), j_l[None], axis=0)[0]
        out[:, :, c] = np.where(free[:, :, c], best, INF)
        back_r[:, :, c] = r_steps[src_j]
        back_l[:, :, c] = l_steps[j_l]
        if not np.isfinite(out[:, :, c]).any():
            break  # walled off in every grid: nothing beyond is reachable (it stays inf)
    return out, back_r, back_l


def trace_levels(back_r: NDArray[np.int8], back_l: NDArray[np.int8], c_end: int, l_end: int,
                 r_end: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The (level, row) of each column ``0 .. c_end`` on the path :func:`forward_costs_levels`
    found to cell ``(l_end, c_end, r_end)`` of one grid (``back_*`` (L, C, R))."""
    levels = np.empty(c_end + 1, np.int64)
    rows = np.empty(c_end + 1, np.int64)
    lv, r = int(l_end), int(r_end)
    for c in range(c_end, -1, -1):
        levels[c], rows[c] = lv, r
        lv, r = lv - int(back_l[lv, c, r]), r - int(back_r[lv, c, r])
    return levels, rows


def path_ends_levels(cost_to: NDArray[np.float64], lat: Lattice, *, route_length_m: float, rejoin_per_m: float,
                     late_penalty_m: float, tan_max: float, alt_weight: float) -> list[tuple[int, int, int, int]]:
    """:func:`path_ends` for the climbing search: ``(grid, level, column, row)`` per grid with a
    way through. On the route at its end (row ``y = 0``, the level nearest the route's height)
    when the route ends inside the lattice and that cell is reached; else the cheapest cell of
    the last column counting the lateral rejoin (as :func:`path_ends`) and ``alt_weight`` per
    metre back to the route's height."""
    P, L, C, _ = cost_to.shape
    y_abs = np.abs(lat.y_m)
    h_abs = np.abs(lat.h_m[:, -1])
    c_route_end = int(np.searchsorted(lat.s_m, route_length_m - 0.5 * lat.ds_m))
    r0, l0 = int(np.argmin(y_abs)), int(np.argmin(h_abs))
    ends: list[tuple[int, int, int, int]] = []
    if c_route_end < C - 1:
        ends = [(p, l0, c_route_end, r0) for p in range(P) if np.isfinite(cost_to[p, l0, c_route_end, r0])]
    if not ends:
        late = lat.s_m[-1] + y_abs / tan_max > route_length_m
        end_cost = (cost_to[:, :, -1] + (rejoin_per_m * y_abs + np.where(late, late_penalty_m, 0.0))[None, None, :]
                    + alt_weight * h_abs[None, :, None])  # (P, L, R)
        for p in range(P):
            k = int(np.argmin(end_cost[p]))
            if np.isfinite(end_cost[p].flat[k]):
                ends.append((p, k // end_cost.shape[2], C - 1, k % end_cost.shape[2]))
    return ends


def shorten_levels(free: NDArray[np.bool_], lat: Lattice, levels: NDArray[np.int64], rows: NDArray[np.int64], *,
                   y0_m: float, level0: int) -> list[int]:
    """:func:`shorten` for a climbing path through ``free`` ``(L, >= C, R)``: the columns kept as
    vertices. A straight segment (in row and in height) between two kept vertices crosses only
    columns free at both rows and both levels either side of it; the gradient of a segment is the
    mean of the steps it replaces, so it stays within the climb and descent limits."""
    C = rows.shape[0]
    L, _, R = free.shape
    ys = np.concatenate(([y0_m], lat.y_m[rows]))
    ks = np.concatenate(([float(level0)], levels.astype(float)))  # heights as level indices
    ss = np.concatenate(([lat.s_m[0] - lat.ds_m], lat.s_m))
    kept: list[int] = []
    a = 0
    while a < C:
        # the farthest j whose straight segment from vertex a stays free: candidate end vertices
        # js, and the vertices of the columns crossed, the same indices (vertex v is column v - 1;
        # vertex 0 the ownship)
        js = cols = np.arange(a + 1, C + 1)
        frac = (ss[cols][None, :] - ss[a]) / (ss[js][:, None] - ss[a])  # (J, V)
        fi = (ys[a] + frac * (ys[js][:, None] - ys[a]) - lat.y_m[0]) / lat.dy_m
        fk = ks[a] + frac * (ks[js][:, None] - ks[a])
        r_lo = np.clip(np.floor(fi), 0, R - 1).astype(np.int64)
        r_hi = np.clip(np.ceil(fi), 0, R - 1).astype(np.int64)
        k_lo = np.clip(np.floor(fk + 1e-9), 0, L - 1).astype(np.int64)
        k_hi = np.clip(np.ceil(fk - 1e-9), 0, L - 1).astype(np.int64)
        c_idx = np.broadcast_to(cols - 1, fi.shape)
        ok = (free[k_lo, c_idx, r_lo] & free[k_lo, c_idx, r_hi] & free[k_hi, c_idx, r_lo] & free[k_hi, c_idx, r_hi]
              & (fi >= 0) & (fi <= R - 1))
        ok |= frac > 1.0 + 1e-9
        good = ok.all(axis=1)
        j = int(js[np.flatnonzero(good)].max()) if good.any() else a + 1
        kept.append(j - 1)
        a = j
    return kept


__all__ = ["Lattice", "TrackField", "blocked_cells", "build_levels", "forward_costs", "forward_costs_levels", "level_steps",
           "path_ends", "path_ends_levels", "shorten", "shorten_levels", "trace_levels", "trace_rows"]
