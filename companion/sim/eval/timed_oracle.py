"""The path oracle with moving traffic: does a path exist that keeps >= RS from every stationary
obstacle *and* from every moving one, which the oracle knows the whole future of?

Pure: arrays in, a result out; no sim, no planner. :func:`companion.sim.eval.oracle.static_oracle`
answers for a static field; this one adds time, for the Table 1 rows with crossing traffic
(``bench/table1.py``). Traffic moves in straight lines at constant velocity, as in the arenas.

Method (a safe-interval search, "SIPP", over the static oracle's 3-D lattice,
:func:`companion.sim.eval.oracle.build_lattice`):

* The vehicle flies the lattice's edges at ``speed_mps`` (its cruise speed), starting at
  ``t0_s`` on the course to the goal. Its time at a node is the length flown so far divided by
  the speed, plus any time spent *loitering*.
* **Turns**: a move may turn at most 45 degrees (one of the 8 horizontal headings) from the one
  before it; on 50 m cells that is a turn radius of about 65 m, against the 58 m of a 20 m/s
  airframe at 35 degrees of bank. Simplification, stated: the corners of the shortened path
  below are not filleted, so the path flown through a corner is a chord, not an arc.
* **Loitering** is how a fixed wing waits: a circle of ``turn_radius_m`` beside the node, i.e.
  it stays within ``2 turn_radius_m`` of it, for at least one orbit (``2 pi r / v``: 18 s at
  20 m/s and 35 degrees of bank), after which it may leave on any heading at any time within the
  node's *safe interval*: every stationary obstacle and every mover at least RS + 2 turn radii
  from the node (the intervals are computed in closed form per node and mover). A wait that the
  vehicle cannot fly (the back-and-forth of a lattice path to pass time) is impossible under the
  turn limit.
* **An edge** departing node ``a`` at time ``tau`` for node ``b`` is clear of a mover exactly
  when the mover, seen from the vehicle, stays RS away from the segment it flies: in the
  vehicle's frame the mover's position at departure moves along a line as ``tau`` varies, and the
  departures that bring the two within RS are that line's intersection with a capsule (convex):
  one interval per mover (:func:`departure_blocks`, closed form). The earliest clear departure
  within the vehicle's window at ``a`` (now, or until its loiter interval there ends) gives the
  arrival at ``b``.
* **States**: (node, heading, time bin of one cell's flight time) flying through, keeping the
  earliest arrival per bin, and (node, safe interval) loitering, where the earliest start of a
  loiter dominates every later one in the same interval. A* on arrival time, with the
  straight-line time to the goal at ``speed_mps`` times ``weight`` as the heuristic, stops at
  the goal; a state from which even the straight line cannot reach the goal by ``t_max_s`` is
  dropped (exact, and what makes a proof of infeasibility cheap). Without movers time matters
  only for the deadline, so the states drop the time bin: (node, heading), exactly.
  ``weight = 1`` is plain A*; ``weight > 1`` (weighted A*) returns an arrival within ``weight``
  times the best in this state space and is far faster in dense fields: on the 100 + 20 arenas
  1.2 cut the search from over 400,000 expansions (two of three arenas tried) to
  2,000-160,000, and on the one arena both finished the shortened length differed by 0.05 %.
* **Shortening** (greedy line of sight, like the static oracle's) keeps every kept point's times:
  a shortcut from ``i`` to ``j`` is flown at the speed that arrives at ``j`` when the lattice
  path did (never below ``min_speed_mps``), and kept only when it is exactly clear of the
  obstacles and of every mover at those times.

What it is, precisely:

* ``feasible = True`` is a proof: every segment of the returned path, flown at its times, keeps
  >= RS from every obstacle centre and every mover (checked exactly, by
  :func:`timed_segment_clearance_m`, independently of the search), every loiter keeps RS + 2
  turn radii, the path stays in the band and within its gradients and speeds, and the goal is
  reached by ``t_max_s``.
* ``feasible = False`` means none was found: none on the lattice, or one the keyed-by-bin states
  or the ``max_expansions`` budget (``exhausted``) left out. Like the static oracle it errs on the
  side of calling an arena infeasible, which keeps "success among feasible arenas" fair.
* ``path_length_m`` is what the vehicle flies: the segments plus ``speed_mps`` times the time
  spent loitering; ``time_s`` the arrival at the goal. With ``weight > 1`` both are upper
  bounds on the best (a longer reference path flatters a planner's path ratio: read them so).
"""

from __future__ import annotations

import bisect
import heapq
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.sim.eval.oracle import build_lattice, clear_nodes, segment_clearance_m

__all__ = ["TimedOracleResult", "departure_blocks", "loiter_clearance_m", "timed_oracle", "timed_segment_clearance_m"]

SEARCH_SPARE_M = 1e-3  # the search keeps this much beyond RS, so that the exact proof never fails on rounding
DEFAULT_MAX_EXPANSIONS = 400_000


@dataclass(frozen=True, kw_only=True)
class TimedOracleResult:
    """``feasible``: a clear path was found (see the module docstring). ``path_length_m``: the
    length flown, loiters included (None when infeasible); ``time_s``: arrival at the goal (s,
    the movers' clock); ``loiter_s``: time spent loitering. ``waypoints`` ``(k, 3)`` north, east,
    altitude (m) and ``times_s`` ``(k, 2)`` arrival and departure at each (they differ where it
    loiters). ``expanded``: search states expanded; ``exhausted``: the search stopped at its
    budget (counted as infeasible)."""

    feasible: bool
    path_length_m: float | None
    time_s: float | None
    loiter_s: float
    waypoints: NDArray[np.float64]
    times_s: NDArray[np.float64]
    expanded: int
    exhausted: bool
    cell_m: float
    layer_m: float


def timed_segment_clearance_m(a: ArrayLike, b: ArrayLike, t0_s: float, t1_s: float, movers_pos: ArrayLike,
                              movers_vel: ArrayLike) -> float:
    """Smallest distance (m) between a vehicle flying straight from ``a`` at ``t0_s`` to ``b`` at
    ``t1_s`` (constant velocity; ``(3,)`` points) and the movers, ``movers_pos`` ``(n, 3)`` at
    time 0 moving at ``movers_vel`` ``(n, 3)`` (m/s); +inf without movers."""
    pa, pb = np.asarray(a, np.float64), np.asarray(b, np.float64)
    m0 = np.asarray(movers_pos, np.float64).reshape(-1, 3)
    vm = np.asarray(movers_vel, np.float64).reshape(-1, 3)
    if len(m0) == 0:
        return math.inf
    rel0 = pa - (m0 + vm * t0_s)  # vehicle minus mover at t0
    w = (pb - pa) - vm * (t1_s - t0_s)  # its change over the segment
    ww = np.einsum("ij,ij->i", w, w)
    s = np.where(ww > 0.0, np.clip(-np.einsum("ij,ij->i", rel0, w) / np.where(ww > 0.0, ww, 1.0), 0.0, 1.0), 0.0)
    d = rel0 + s[:, None] * w
    return float(np.sqrt(np.min(np.einsum("ij,ij->i", d, d))))


def loiter_clearance_m(p: ArrayLike, t0_s: float, t1_s: float, movers_pos: ArrayLike, movers_vel: ArrayLike) -> float:
    """Smallest distance (m) from the point ``p`` ``(3,)`` to the movers over ``[t0_s, t1_s]``;
    +inf without movers."""
    return timed_segment_clearance_m(p, p, t0_s, t1_s, movers_pos, movers_vel)


def _below(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Where ``a t^2 + b t + c < 0``, elementwise, as ``(lo, hi)`` (empty where ``lo >= hi``).
    Needs ``a >= 0``, and ``b = 0`` wherever ``a = 0`` (a quadratic in the squared distance of a
    point moving linearly: a point at rest is inside for all time or never)."""
    disc = b * b - 4.0 * a * c
    moving = a > 0.0
    root = np.sqrt(np.where(moving & (disc > 0.0), disc, 0.0))
    den = np.where(moving, 2.0 * a, 1.0)
    lo = np.where(moving, np.where(disc > 0.0, (-b - root) / den, np.inf), np.where(c < 0.0, -np.inf, np.inf))
    hi = np.where(moving, np.where(disc > 0.0, (-b + root) / den, -np.inf), np.where(c < 0.0, np.inf, -np.inf))
    return lo, hi


def departure_blocks(p0: NDArray[np.float64], q: NDArray[np.float64], e: NDArray[np.float64], r_m: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The times ``tau`` at which the point ``p0 + q tau`` is inside the capsule of radius ``r_m``
    around the segment from the origin to ``e`` (all ``(..., 3)``, broadcast), as ``(lo, hi)``
    (open interval; empty where ``lo >= hi``). The capsule is convex, so the set is one
    interval: the hull of the line's intervals in the two end spheres and in the cylinder
    between them.

    For an edge: ``p0`` = the edge's start minus the mover's position at time 0, ``q`` = minus
    the mover's velocity, ``e`` = minus (the edge vector minus the mover's velocity times the
    edge's duration); the result is the departures at which the mover comes within ``r_m``."""
    qq = np.einsum("...i,...i->...", q, q)
    r2 = r_m * r_m
    lo0, hi0 = _below(qq, 2.0 * np.einsum("...i,...i->...", q, p0), np.einsum("...i,...i->...", p0, p0) - r2)
    pe = p0 - e
    lo1, hi1 = _below(qq, 2.0 * np.einsum("...i,...i->...", q, pe), np.einsum("...i,...i->...", pe, pe) - r2)
    ee = np.einsum("...i,...i->...", e, e)
    elen = np.sqrt(ee)
    unit = e / np.where(elen > 0.0, elen, 1.0)[..., None]
    p_ax = np.einsum("...i,...i->...", p0, unit)
    q_ax = np.einsum("...i,...i->...", q, unit)
    pp = p0 - p_ax[..., None] * unit
    qp = q - q_ax[..., None] * unit
    qpqp = np.einsum("...i,...i->...", qp, qp)
    # parallel motion along the axis leaves qp = 0 (up to rounding): a point at rest radially
    qpqp = np.where(qpqp > 1e-12 * np.maximum(qq, 1e-300), qpqp, 0.0)
    bp = np.where(qpqp > 0.0, 2.0 * np.einsum("...i,...i->...", qp, pp), 0.0)
    lo2, hi2 = _below(qpqp, bp, np.einsum("...i,...i->...", pp, pp) - r2)
    # ... inside the slab 0 < p_ax + q_ax tau < |e|
    with np.errstate(divide="ignore", invalid="ignore"):
        t_a = -p_ax / q_ax
        t_b = (elen - p_ax) / q_ax
    slab_in = (p_ax > 0.0) & (p_ax < elen)
    s_lo = np.where(q_ax > 0.0, t_a, np.where(q_ax < 0.0, t_b, np.where(slab_in, -np.inf, np.inf)))
    s_hi = np.where(q_ax > 0.0, t_b, np.where(q_ax < 0.0, t_a, np.where(slab_in, np.inf, -np.inf)))
    has_axis = elen > 0.0
    lo2 = np.where(has_axis, np.maximum(lo2, s_lo), np.inf)
    hi2 = np.where(has_axis, np.minimum(hi2, s_hi), -np.inf)
    los = np.stack(np.broadcast_arrays(lo0, lo1, lo2))
    his = np.stack(np.broadcast_arrays(hi0, hi1, hi2))
    nonempty = los < his
    lo = np.min(np.where(nonempty, los, np.inf), axis=0)
    hi = np.max(np.where(nonempty, his, -np.inf), axis=0)
    return lo, hi


def _safe_intervals(p: NDArray[np.float64], m0: NDArray[np.float64], vm: NDArray[np.float64], r_m: float,
                    t0_s: float, t1_s: float) -> list[tuple[float, float]]:
    """The sub-intervals of ``[t0_s, t1_s]`` in which every mover is at least ``r_m`` from ``p``."""
    if len(m0) == 0:
        return [(t0_s, t1_s)]
    rel = p - m0
    lo, hi = _below(np.einsum("ij,ij->i", vm, vm), -2.0 * np.einsum("ij,ij->i", vm, rel),
                    np.einsum("ij,ij->i", rel, rel) - r_m * r_m)
    keep = lo < hi
    out: list[tuple[float, float]] = []
    t = t0_s
    for a, b in sorted(zip(lo[keep].tolist(), hi[keep].tolist())):
        if b <= t:
            continue
        if a > t:
            out.append((t, min(a, t1_s)))
        t = max(t, b)
        if t >= t1_s:
            break
    if t < t1_s:
        out.append((t, t1_s))
    return [iv for iv in out if iv[1] > iv[0]]


def _bin(t_s: float, bin_s: float) -> int:
    return 0 if math.isinf(bin_s) else int(t_s // bin_s)


def _infeasible(expanded: int, exhausted: bool, cell_m: float, layer_m: float) -> TimedOracleResult:
    return TimedOracleResult(feasible=False, path_length_m=None, time_s=None, loiter_s=0.0, waypoints=np.zeros((0, 3)),
                             times_s=np.zeros((0, 2)), expanded=expanded, exhausted=exhausted, cell_m=cell_m,
                             layer_m=layer_m)


def timed_oracle(
    obstacles: ArrayLike,
    movers_pos: ArrayLike,
    movers_vel: ArrayLike,
    start: ArrayLike,
    goal: ArrayLike,
    *,
    rs_m: float,
    min_alt_m: float,
    max_alt_m: float,
    climb_gradient: float,
    descent_gradient: float,
    speed_mps: float,
    min_speed_mps: float,
    turn_radius_m: float,
    t_max_s: float,
    t0_s: float = 0.0,
    cell_m: float = 50.0,
    layer_m: float = 10.0,
    margin_m: float | None = None,
    max_expansions: int = DEFAULT_MAX_EXPANSIONS,
    weight: float = 1.0,
) -> TimedOracleResult:
    """The oracle for stationary ``obstacles`` (``(n, 3)`` centres: north, east, altitude, m) and
    movers (``movers_pos`` ``(m, 3)`` at time 0, ``movers_vel`` ``(m, 3)`` m/s, straight lines),
    flying from ``start`` at ``t0_s`` to ``goal`` by ``t_max_s`` (s). ``speed_mps``: the speed
    flown on the lattice; ``min_speed_mps``: the slowest a shortcut may be flown;
    ``turn_radius_m``: the loiter's (``2 turn_radius_m`` around the node, one orbit at least);
    ``weight`` (>= 1): the A* heuristic's (see the module docstring). The other arguments as
    :func:`companion.sim.eval.oracle.static_oracle`. Raises ValueError naming a bad argument."""
    lat = build_lattice(obstacles, start, goal, rs_m=rs_m, min_alt_m=min_alt_m, max_alt_m=max_alt_m,
                        climb_gradient=climb_gradient, descent_gradient=descent_gradient, cell_m=cell_m,
                        layer_m=layer_m, margin_m=margin_m)
    m0 = np.asarray(movers_pos, np.float64).reshape(-1, 3)
    vm = np.asarray(movers_vel, np.float64).reshape(-1, 3)
    if m0.shape != vm.shape:
        raise ValueError(f"movers_pos, movers_vel: need the same shape, got {m0.shape} and {vm.shape}")
    if not (np.isfinite(m0).all() and np.isfinite(vm).all()):
        raise ValueError("movers_pos, movers_vel: non-finite values")
    for name, v in (("speed_mps", speed_mps), ("min_speed_mps", min_speed_mps)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a finite number > 0, got {v}")
    if min_speed_mps > speed_mps:
        raise ValueError(f"min_speed_mps: must be <= speed_mps ({speed_mps}), got {min_speed_mps}")
    if not (math.isfinite(turn_radius_m) and turn_radius_m >= 0):
        raise ValueError(f"turn_radius_m: must be a finite number >= 0, got {turn_radius_m}")
    if not (math.isfinite(t0_s) and math.isfinite(t_max_s) and t_max_s > t0_s):
        raise ValueError(f"t0_s, t_max_s: need finite t0_s < t_max_s, got {t0_s}, {t_max_s}")
    if max_expansions < 1:
        raise ValueError(f"max_expansions: must be >= 1, got {max_expansions}")
    if not (math.isfinite(weight) and weight >= 1.0):
        raise ValueError(f"weight: must be a finite number >= 1, got {weight}")
    obs, s, g = lat.obstacles, lat.start, lat.goal
    v = float(speed_mps)
    r_search = rs_m + SEARCH_SPARE_M
    loiter_r = rs_m + 2.0 * turn_radius_m
    free = lat.free
    ni, nj, nk = free.shape
    loiter_ok = clear_nodes(obs, lat.north, lat.east, lat.alt, loiter_r)
    src, dst = lat.node_of(s), lat.node_of(g)
    if not (free[src] and free[dst]) or loiter_clearance_m(s, t0_s, t0_s, m0, vm) < rs_m:
        return _infeasible(0, False, cell_m, layer_m)
    step = np.array([[di, dj, dk] for di, dj, dk, _ in lat.moves], np.int64)
    delta = step * np.array([cell_m, cell_m, layer_m])
    dur = np.array([length for *_, length in lat.moves]) / v
    moves = [(di, dj, dk, length / v) for di, dj, dk, length in lat.moves]
    d_max = float(dur.max())
    # without movers nothing depends on time but the deadline, so the earliest arrival at a
    # (node, heading) dominates every later one: one bin (exact, and 10-50x fewer states)
    bin_s = cell_m / v if len(m0) else math.inf
    orbit_s = 2.0 * math.pi * turn_radius_m / v
    # headings: the 8 horizontal directions in angular order; a move may turn at most one step
    # (45 degrees) from the last one, except out of a loiter (and at a leg's start: the course
    # to the goal's direction)
    dirs = sorted({(di, dj) for di, dj, _, _ in lat.moves}, key=lambda d: math.atan2(d[1], d[0]))
    dir_of = [dirs.index((di, dj)) for di, dj, _, _ in lat.moves]
    n_dirs = len(dirs)
    turnable = [np.array([m for m, dm in enumerate(dir_of) if min((dm - hd) % n_dirs, (hd - dm) % n_dirs) <= 1])
                for hd in range(n_dirs)]
    every = np.arange(len(moves))
    course = math.atan2(g[1] - s[1], g[0] - s[0])
    h0 = -1 if math.hypot(g[0] - s[0], g[1] - s[1]) < cell_m else min(
        range(n_dirs), key=lambda k: abs(math.remainder(math.atan2(dirs[k][1], dirs[k][0]) - course, math.tau)))
    gpos = lat.position(dst)
    north, east, alt = lat.north, lat.east, lat.alt
    free_l = free.tolist()
    loiter_l = loiter_ok.tolist()
    intervals: dict[tuple[int, int, int], list[tuple[float, float]]] = {}
    vv = np.einsum("ij,ij->i", vm, vm)

    def safe(node: tuple[int, int, int]) -> list[tuple[float, float]]:
        iv = intervals.get(node)
        if iv is None:
            iv = _safe_intervals(lat.position(node), m0, vm, loiter_r, t0_s, t_max_s)
            intervals[node] = iv
        return iv

    def loiter_interval(node: tuple[int, int, int], t: float) -> int:
        """The index of the loiter-safe interval at ``node`` that contains ``t``; -1 if none."""
        if not loiter_l[node[0]][node[1]][node[2]]:
            return -1
        iv = safe(node)
        k = bisect.bisect_right(iv, (t, math.inf)) - 1
        return k if k >= 0 and iv[k][0] <= t <= iv[k][1] else -1

    def to_goal_s(i: int, j: int, k: int) -> float:
        """A lower bound on the flight time from node (i, j, k) to the goal (s)."""
        return math.sqrt((north[i] - gpos[0]) ** 2 + (east[j] - gpos[1]) ** 2 + (alt[k] - gpos[2]) ** 2) / v

    def h(i: int, j: int, k: int) -> float:
        return weight * to_goal_s(i, j, k)

    # States: (i, j, k, heading, time bin) flying through, and (i, j, k, -2, interval) loitering
    # (the earliest start of a loiter in a safe interval dominates: after an orbit any heading
    # and any later departure within the interval are possible).
    key0 = (*src, h0, _bin(t0_s, bin_s))
    best: dict[tuple, float] = {key0: t0_s}
    parent: dict[tuple, tuple[tuple, float]] = {}
    heap = [(t0_s + h(*src), t0_s, 0, key0)]
    tie = 0
    expanded = 0
    goal_key = None

    def push(key: tuple, node: tuple[int, int, int], cand: NDArray[np.int64], t_lo: float, t_hi: float) -> None:
        """Successors of ``key`` at ``node`` by the moves ``cand``, departing at the earliest time
        in ``[t_lo, t_hi]`` at which the edge is clear of every mover."""
        nonlocal tie
        i, j, k = node
        a = lat.position(node)
        rel = a - m0
        tc = np.clip(np.where(vv > 0.0, np.einsum("ij,ij->i", rel, vm) / np.where(vv > 0.0, vv, 1.0), t_lo),
                     t_lo, t_hi + d_max)
        close = rel - vm * tc[:, None]
        near = np.flatnonzero(np.einsum("ij,ij->i", close, close) < (r_search + lat.edge_m) ** 2)
        if near.size:
            p0 = (a - m0[near])[None, :, :]
            e = -(delta[cand][:, None, :] - vm[near][None, :, :] * dur[cand][:, None, None])
            lo, hi = departure_blocks(p0, -vm[near][None, :, :], e, r_search)
            tau = np.full(len(cand), t_lo)
            for _ in range(near.size + 1):
                inside = (lo < tau[:, None]) & (tau[:, None] < hi)
                hit = inside.any(axis=1)
                if not hit.any():
                    break
                tau = np.where(hit, np.max(np.where(inside, hi, -np.inf), axis=1), tau)
            deps = tau.tolist()
        else:
            deps = [t_lo] * len(cand)
        for m, dep in zip(cand.tolist(), deps):
            if dep > t_hi:
                continue
            di, dj, dk, d = moves[m]
            an, bn, cn = i + di, j + dj, k + dk
            if not (0 <= an < ni and 0 <= bn < nj and 0 <= cn < nk) or not free_l[an][bn][cn]:
                continue
            tb = dep + d
            if tb + to_goal_s(an, bn, cn) > t_max_s:  # cannot make the deadline from there
                continue
            nxt = (an, bn, cn, dir_of[m], _bin(tb, bin_s))
            if tb < best.get(nxt, math.inf):
                best[nxt] = tb
                parent[nxt] = (key, dep)
                tie += 1
                heapq.heappush(heap, (tb + h(an, bn, cn), tb, tie, nxt))

    while heap:
        _, t, _, key = heapq.heappop(heap)
        if t > best.get(key, math.inf):
            continue
        node = key[:3]
        if node == dst and key[3] != -2:
            goal_key = key
            break
        expanded += 1
        if expanded > max_expansions:
            return _infeasible(expanded - 1, True, cell_m, layer_m)
        if key[3] == -2:  # out of a loiter begun at t - orbit_s: any heading, any time in the interval
            push(key, node, every, t, safe(node)[key[4]][1])
            continue
        push(key, node, every if key[3] < 0 else turnable[key[3]], t, t)
        kl = loiter_interval(node, t)
        if kl >= 0 and t + orbit_s <= safe(node)[kl][1]:
            lkey = (*node, -2, kl)
            if t + orbit_s + to_goal_s(*node) <= t_max_s and t + orbit_s < best.get(lkey, math.inf):
                best[lkey] = t + orbit_s
                parent[lkey] = (key, t)
                tie += 1
                heapq.heappush(heap, (t + orbit_s + h(*node), t + orbit_s, tie, lkey))
    if goal_key is None:
        return _infeasible(expanded, False, cell_m, layer_m)
    chain = [goal_key]
    departs = [best[goal_key]]
    while chain[-1] != key0:
        prev, dep = parent[chain[-1]]
        chain.append(prev)
        departs.append(dep)
    chain.reverse()
    departs.reverse()  # departs[i]: when the vehicle left chain[i] (the goal's: its arrival)
    arrive_l = [best[c] for c in chain]
    pts_l, arr_l, dep_l = [], [], []
    for c, ta, td in zip(chain, arrive_l, departs):
        if c[3] == -2:  # the loiter's own state: the wait at the node it began at
            dep_l[-1] = td
            continue
        pts_l.append(lat.position(c[:3]))
        arr_l.append(ta)
        dep_l.append(td)
    pts, arrive, depart = np.array(pts_l), np.array(arr_l), np.array(dep_l)
    if np.any(g != pts[-1]):  # an off-lattice goal: one more hop at cruise
        hop = float(np.linalg.norm(g - pts[-1]))
        pts = np.vstack([pts, g[None, :]])
        arrive = np.append(arrive, depart[-1] + hop / v)
        depart = np.append(depart, arrive[-1])
    pts, arrive, depart = _shortcut(pts, arrive, depart, obs, m0, vm, rs_m=rs_m, climb=climb_gradient,
                                    descent=descent_gradient, v_max=v, v_min=float(min_speed_mps))
    if not _proved(pts, arrive, depart, obs, m0, vm, rs_m=rs_m, loiter_r=loiter_r, climb=climb_gradient,
                   descent=descent_gradient, v_max=v, v_min=float(min_speed_mps), t_max=t_max_s):
        return _infeasible(expanded, False, cell_m, layer_m)
    seg = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    loiter = float(np.sum(depart - arrive))
    return TimedOracleResult(feasible=True, path_length_m=seg + v * loiter, time_s=float(arrive[-1]), loiter_s=loiter,
                             waypoints=pts, times_s=np.stack([arrive, depart], axis=1), expanded=expanded,
                             exhausted=False, cell_m=cell_m, layer_m=layer_m)


def _segment_ok(a: NDArray[np.float64], b: NDArray[np.float64], t0: float, t1: float, obs: NDArray[np.float64],
                m0: NDArray[np.float64], vm: NDArray[np.float64], *, rs_m: float, climb: float, descent: float,
                v_max: float, v_min: float) -> bool:
    """Segment ``a``-``b`` flown from ``t0`` to ``t1``: within the gradients and the speeds, and
    exactly clear of the obstacles and the movers."""
    hz = math.hypot(b[0] - a[0], b[1] - a[1])
    dz = b[2] - a[2]
    if dz > climb * hz + 1e-9 or -dz > descent * hz + 1e-9:
        return False
    length = float(np.linalg.norm(b - a))
    dt = t1 - t0
    if dt <= 0.0 or length > v_max * dt * (1.0 + 1e-9) or length < v_min * dt * (1.0 - 1e-9):
        return False
    return segment_clearance_m(a, b, obs) >= rs_m and timed_segment_clearance_m(a, b, t0, t1, m0, vm) >= rs_m


def _shortcut(pts: NDArray[np.float64], arrive: NDArray[np.float64], depart: NDArray[np.float64],
              obs: NDArray[np.float64], m0: NDArray[np.float64], vm: NDArray[np.float64], *, rs_m: float,
              climb: float, descent: float, v_max: float, v_min: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Greedy line-of-sight shortening that keeps every kept point's arrival and departure: from
    each kept point, the farthest later point reached by a clear segment flown in the time the
    lattice path took (at a speed in ``[v_min, v_max]``), else the next point."""
    keep = [0]
    i, n = 0, len(pts)
    while i < n - 1:
        nxt = i + 1
        for j in range(n - 1, i + 1, -1):
            if _segment_ok(pts[i], pts[j], float(depart[i]), float(arrive[j]), obs, m0, vm, rs_m=rs_m, climb=climb,
                           descent=descent, v_max=v_max, v_min=v_min):
                nxt = j
                break
        keep.append(nxt)
        i = nxt
    idx = np.array(keep)
    return pts[idx], arrive[idx], depart[idx]


def _proved(pts: NDArray[np.float64], arrive: NDArray[np.float64], depart: NDArray[np.float64],
            obs: NDArray[np.float64], m0: NDArray[np.float64], vm: NDArray[np.float64], *, rs_m: float,
            loiter_r: float, climb: float, descent: float, v_max: float, v_min: float, t_max: float) -> bool:
    """The proof, independent of the search: every segment clear at its times, every loiter
    clear by ``loiter_r`` of obstacles and movers, the goal reached by ``t_max``."""
    if arrive[-1] > t_max + 1e-9:
        return False
    for a, b, t0, t1 in zip(pts, pts[1:], depart, arrive[1:]):
        if not _segment_ok(a, b, float(t0), float(t1), obs, m0, vm, rs_m=rs_m, climb=climb, descent=descent,
                           v_max=v_max, v_min=v_min):
            return False
    for p, ta, td in zip(pts, arrive, depart):
        if td > ta:
            if len(obs) and float(np.min(np.linalg.norm(obs - p, axis=1))) < loiter_r:
                return False
            if loiter_clearance_m(p, float(ta), float(td), m0, vm) < loiter_r:
                return False
    return True
