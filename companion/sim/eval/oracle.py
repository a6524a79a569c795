"""An offline path oracle for static obstacle fields: does a path with separation >= RS exist
from the start to the goal inside the altitude band, and how long is the shortest one found?

Pure: arrays in, a result out; no sim, no planner. It knows the whole field in advance (the
planner under test does not) and is used to judge the Table 1 arenas (``bench/table1.py``):
the share of *feasible* arenas a strategy solves, and its flown path against the oracle's.

Method. A 3-D lattice over the field: cells of ``cell_m`` horizontally, layers ``layer_m`` apart
inside ``[min_alt_m, max_alt_m]``. A node is free when every obstacle centre is at least
``sqrt(RS^2 + (L/2)^2)`` away, ``L`` the longest lattice edge: then every point of every edge
between two free nodes is at least RS from every obstacle (the closest point of a segment to a
point lies within ``L/2`` of one of its ends), so a lattice path is a true clear path. Edges join
the 8 horizontal neighbours, each level or one layer up or down when the climb (descent)
gradient of the airframe allows that over the edge's horizontal length; no vertical-only move
(a fixed wing cannot hover). A* with the straight-line distance as the heuristic finds the
shortest lattice path; it is then shortened by line of sight (greedy: from each point, the
farthest later point whose straight segment is exactly clear of every sphere and within the
gradient limits), which removes most of the lattice's zig-zag.

What it is, precisely:

* ``feasible = True`` is a proof: the returned polyline keeps >= RS from every obstacle centre
  (checked exactly on every segment) and stays inside the band.
* ``feasible = False`` means no path on this lattice (or, for a goal off the lattice, no clear
  hop from its nearest node): a gap narrower than the lattice can
  resolve (a few metres at the default 50 m cells) may still exist. The oracle errs on the side
  of calling an arena infeasible, which makes "success among feasible arenas" a fair figure.
* ``path_length_m`` is the length of the polyline found, an upper bound on the true shortest
  path (a few per cent above it). The turn radius is not modelled (58 m at 20 m/s and 35 deg of
  bank, small against the 300 m gaps that matter), nor is the time of flight: this is for
  stationary obstacles only. :mod:`companion.sim.eval.timed_oracle` adds moving traffic (and
  the turn limit) on the same lattice (:func:`build_lattice`); :func:`arena_oracle` picks
  between the two.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from companion.sim.eval.arena import ArenaSpec

__all__ = ["ARENA_WEIGHT", "Lattice", "OracleResult", "arena_oracle", "build_lattice", "clear_nodes", "segment_clearance_m",
           "static_oracle"]

ARENA_WEIGHT = 1.2  # arena_oracle's A* weight with movers (see companion.sim.eval.timed_oracle)

# Horizontal moves of the lattice (north, east steps in cells).
_MOVES = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0))


@dataclass(frozen=True, kw_only=True)
class OracleResult:
    """``feasible``: a clear path was found (see the module docstring for what False means).
    ``path_length_m``: 3-D length of ``waypoints`` (None when infeasible). ``waypoints``:
    ``(k, 3)`` rows of north, east, altitude (metres), start to goal. ``expanded``: lattice
    nodes A* expanded (a measure of the search's work). ``cell_m``/``layer_m``: the lattice."""

    feasible: bool
    path_length_m: float | None
    waypoints: NDArray[np.float64]
    expanded: int
    cell_m: float
    layer_m: float


def segment_clearance_m(a: ArrayLike, b: ArrayLike, centres: ArrayLike) -> float:
    """Smallest distance (metres) from the segment ``a``-``b`` (``(3,)`` each, any consistent
    Cartesian frame) to any of ``centres`` (``(n, 3)``); +inf when there are none."""
    p0 = np.asarray(a, dtype=np.float64)
    d = np.asarray(b, dtype=np.float64) - p0
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(c) == 0:
        return math.inf
    dd = float(d @ d)
    rel = c - p0
    t = np.clip(rel @ d / dd, 0.0, 1.0) if dd > 0.0 else np.zeros(len(c))
    gap = rel - t[:, None] * d
    return float(np.sqrt(np.min(np.einsum("ij,ij->i", gap, gap))))


@dataclass(frozen=True, kw_only=True)
class Lattice:
    """The oracles' search lattice (:func:`build_lattice`). ``north`` (ni,), ``east`` (nj,),
    ``alt`` (nk,): node coordinates (m); ``free`` (ni, nj, nk): nodes at least ``need_m`` from
    every obstacle centre, so that every edge between free nodes is >= RS from every obstacle;
    ``moves``: ``(di, dj, dk, length_m)`` of every edge (8 horizontal neighbours, level or one
    layer up or down where the gradient allows); ``edge_m``: the longest edge; the validated
    ``obstacles`` (n, 3), ``start`` and ``goal`` (3,)."""

    north: NDArray[np.float64]
    east: NDArray[np.float64]
    alt: NDArray[np.float64]
    free: NDArray[np.bool_]
    moves: tuple[tuple[int, int, int, float], ...]
    edge_m: float
    need_m: float
    min_alt_m: float
    cell_m: float
    layer_m: float
    obstacles: NDArray[np.float64]
    start: NDArray[np.float64]
    goal: NDArray[np.float64]

    def node_of(self, p: NDArray[np.float64]) -> tuple[int, int, int]:
        """The node nearest ``p`` (north, east, alt), its layer clamped into the band."""
        nk = self.alt.shape[0]
        return (int(round((p[0] - self.north[0]) / self.cell_m)), int(round((p[1] - self.east[0]) / self.cell_m)),
                int(min(max(round((p[2] - self.min_alt_m) / self.layer_m), 0), nk - 1)))

    def position(self, node: tuple[int, int, int]) -> NDArray[np.float64]:
        """``(3,)`` north, east, alt (m) of ``node``."""
        return np.array([self.north[node[0]], self.east[node[1]], self.alt[node[2]]])


def build_lattice(obstacles: ArrayLike, start: ArrayLike, goal: ArrayLike, *, rs_m: float, min_alt_m: float,
                  max_alt_m: float, climb_gradient: float, descent_gradient: float, cell_m: float = 50.0,
                  layer_m: float = 10.0, margin_m: float | None = None) -> Lattice:
    """Validate the oracle's arguments (see :func:`static_oracle`; ValueError naming the bad one)
    and build its lattice, anchored on the start and reaching ``margin_m`` beyond the obstacles,
    start and goal."""
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    s = np.asarray(start, dtype=np.float64)
    g = np.asarray(goal, dtype=np.float64)
    for name, v in (("rs_m", rs_m), ("cell_m", cell_m), ("layer_m", layer_m), ("climb_gradient", climb_gradient),
                    ("descent_gradient", descent_gradient)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a finite number > 0, got {v}")
    if not (math.isfinite(min_alt_m) and math.isfinite(max_alt_m) and min_alt_m < max_alt_m):
        raise ValueError(f"min_alt_m, max_alt_m: need min < max, got {min_alt_m}, {max_alt_m}")
    if s.shape != (3,) or g.shape != (3,) or not (np.isfinite(s).all() and np.isfinite(g).all()):
        raise ValueError("start, goal: must be finite (north, east, alt) triples")
    if not np.isfinite(obs).all():
        raise ValueError("obstacles: non-finite coordinates")
    for name, p in (("start", s), ("goal", g)):
        if not min_alt_m <= p[2] <= max_alt_m:
            raise ValueError(f"{name}: altitude {p[2]} m is outside [{min_alt_m}, {max_alt_m}]")
        if len(obs) and float(np.min(np.linalg.norm(obs - p, axis=1))) < rs_m:
            raise ValueError(f"{name}: closer than rs_m to an obstacle")
    margin = rs_m + 3 * cell_m if margin_m is None else float(margin_m)
    pts = np.vstack([obs[:, :2], s[None, :2], g[None, :2]])
    # The lattice is anchored on the start (a node exactly there), and reaches margin beyond
    # everything.
    lo = s[:2] - cell_m * np.ceil((s[:2] - (pts.min(axis=0) - margin)) / cell_m)
    hi = pts.max(axis=0) + margin
    ni = int(math.ceil((hi[0] - lo[0]) / cell_m)) + 1
    nj = int(math.ceil((hi[1] - lo[1]) / cell_m)) + 1
    nk = int(math.floor((max_alt_m - min_alt_m) / layer_m)) + 1
    north = lo[0] + cell_m * np.arange(ni)
    east = lo[1] + cell_m * np.arange(nj)
    alt = min_alt_m + layer_m * np.arange(nk)
    # Longest edge: a diagonal with one layer of climb or descent.
    edge_m = math.sqrt(2.0 * cell_m * cell_m + layer_m * layer_m)
    need = math.sqrt(rs_m * rs_m + 0.25 * edge_m * edge_m)
    free = clear_nodes(obs, north, east, alt, need)
    # Moves: (di, dj, dk, length); a climb or descent of one layer only where the gradient allows.
    moves = []
    for di, dj in _MOVES:
        h = cell_m * math.hypot(di, dj)
        moves.append((di, dj, 0, h))
        if layer_m <= climb_gradient * h:
            moves.append((di, dj, 1, math.hypot(h, layer_m)))
        if layer_m <= descent_gradient * h:
            moves.append((di, dj, -1, math.hypot(h, layer_m)))
    return Lattice(north=north, east=east, alt=alt, free=free, moves=tuple(moves), edge_m=edge_m, need_m=need,
                   min_alt_m=float(min_alt_m), cell_m=float(cell_m), layer_m=float(layer_m), obstacles=obs, start=s,
                   goal=g)


def clear_nodes(obs: NDArray[np.float64], north: NDArray[np.float64], east: NDArray[np.float64],
                alt: NDArray[np.float64], need_m: float) -> NDArray[np.bool_]:
    """``(ni, nj, nk)`` bool: lattice nodes at least ``need_m`` from every centre of ``obs``."""
    cell_n = float(north[1] - north[0]) if len(north) > 1 else 1.0
    cell_e = float(east[1] - east[0]) if len(east) > 1 else 1.0
    ni, nj, nk = len(north), len(east), len(alt)
    free = np.ones((ni, nj, nk), dtype=bool)
    reach_i, reach_j = int(math.ceil(need_m / cell_n)), int(math.ceil(need_m / cell_e))
    for on, oe, oa in obs:
        ci = int(round((on - north[0]) / cell_n))
        cj = int(round((oe - east[0]) / cell_e))
        i0, i1 = max(ci - reach_i, 0), min(ci + reach_i + 1, ni)
        j0, j1 = max(cj - reach_j, 0), min(cj + reach_j + 1, nj)
        if i0 >= i1 or j0 >= j1:
            continue
        dn = (north[i0:i1] - on)[:, None, None]
        de = (east[j0:j1] - oe)[None, :, None]
        da = (alt - oa)[None, None, :]
        free[i0:i1, j0:j1, :] &= dn * dn + de * de + da * da >= need_m * need_m
    return free


def static_oracle(
    obstacles: ArrayLike,
    start: ArrayLike,
    goal: ArrayLike,
    *,
    rs_m: float,
    min_alt_m: float,
    max_alt_m: float,
    climb_gradient: float,
    descent_gradient: float,
    cell_m: float = 50.0,
    layer_m: float = 10.0,
    margin_m: float | None = None,
) -> OracleResult:
    """The oracle for ``obstacles`` (``(n, 3)``: north, east, altitude of each centre, metres)
    between ``start`` and ``goal`` (``(3,)`` each, same frame; both must be clear by RS and
    inside the band). ``rs_m``: required separation (m). ``climb_gradient`` /
    ``descent_gradient``: the largest altitude change per metre flown horizontally (e.g. max
    climb rate / cruise speed). ``cell_m``, ``layer_m``: lattice spacing (m). ``margin_m``: how
    far beyond the obstacles, start and goal the lattice reaches (default RS + 3 cells, so that
    a path around the whole field is on it). Raises ValueError naming a bad argument."""
    lat = build_lattice(obstacles, start, goal, rs_m=rs_m, min_alt_m=min_alt_m, max_alt_m=max_alt_m,
                        climb_gradient=climb_gradient, descent_gradient=descent_gradient, cell_m=cell_m,
                        layer_m=layer_m, margin_m=margin_m)
    obs, s, g = lat.obstacles, lat.start, lat.goal
    north, east, alt, free, moves = lat.north, lat.east, lat.alt, lat.free, lat.moves
    ni, nj, nk = free.shape
    src, dst = lat.node_of(s), lat.node_of(g)
    if not (free[src] and free[dst]):
        return OracleResult(feasible=False, path_length_m=None, waypoints=np.zeros((0, 3)), expanded=0,
                            cell_m=cell_m, layer_m=layer_m)
    gi, gj, gk = dst
    gpos = (north[gi], east[gj], alt[gk])

    def heuristic(i: int, j: int, k: int) -> float:
        return math.sqrt((north[i] - gpos[0]) ** 2 + (east[j] - gpos[1]) ** 2 + (alt[k] - gpos[2]) ** 2)

    free_l = free.tolist()  # nested lists: indexing them from Python is several times faster
    best: dict[tuple[int, int, int], float] = {src: 0.0}
    parent: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    heap = [(heuristic(*src), 0.0, src)]
    expanded = 0
    done: set[tuple[int, int, int]] = set()
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node in done:
            continue
        done.add(node)
        expanded += 1
        if node == dst:
            break
        i, j, k = node
        for di, dj, dk, length in moves:
            a, b, c = i + di, j + dj, k + dk
            if not (0 <= a < ni and 0 <= b < nj and 0 <= c < nk) or not free_l[a][b][c]:
                continue
            nxt = (a, b, c)
            ncost = cost + length
            if ncost < best.get(nxt, math.inf):
                best[nxt] = ncost
                parent[nxt] = node
                heapq.heappush(heap, (ncost + heuristic(a, b, c), ncost, nxt))
    if dst not in done:
        return OracleResult(feasible=False, path_length_m=None, waypoints=np.zeros((0, 3)), expanded=expanded,
                            cell_m=cell_m, layer_m=layer_m)
    chain = [dst]
    while chain[-1] != src:
        chain.append(parent[chain[-1]])
    chain.reverse()
    lattice = np.array([[north[i], east[j], alt[k]] for i, j, k in chain])
    # The true start and goal are joined to their lattice nodes (the same point when they lie
    # on the lattice, as the start always does).
    path = np.vstack([s[None, :], lattice, g[None, :]])
    path = path[np.r_[True, np.any(np.diff(path, axis=0) != 0.0, axis=1)]]
    path = _shortcut(path, obs, rs_m, climb_gradient, descent_gradient)
    # The proof: every segment exactly clear and flyable (only a hop from an off-lattice goal to
    # its node can fail here; the lattice's own edges cannot).
    if not all(_segment_ok(a, b, obs, rs_m, climb_gradient, descent_gradient) for a, b in zip(path, path[1:])):
        return OracleResult(feasible=False, path_length_m=None, waypoints=np.zeros((0, 3)), expanded=expanded,
                            cell_m=cell_m, layer_m=layer_m)
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return OracleResult(feasible=True, path_length_m=length, waypoints=path, expanded=expanded,
                        cell_m=cell_m, layer_m=layer_m)


def _segment_ok(a: NDArray[np.float64], b: NDArray[np.float64], obs: NDArray[np.float64], rs_m: float,
                climb: float, descent: float) -> bool:
    h = math.hypot(b[0] - a[0], b[1] - a[1])
    dz = b[2] - a[2]
    if dz > climb * h + 1e-9 or -dz > descent * h + 1e-9:
        return False
    return segment_clearance_m(a, b, obs) >= rs_m


def _shortcut(path: NDArray[np.float64], obs: NDArray[np.float64], rs_m: float, climb: float,
              descent: float) -> NDArray[np.float64]:
    """Greedy line-of-sight shortening of a polyline: from each kept point, jump to the
    farthest later point joined by a clear, flyable segment (else to the next point). Straight
    segments between points inside the band stay inside it, so the band needs no check."""
    out = [path[0]]
    i = 0
    n = len(path)
    while i < n - 1:
        nxt = i + 1
        for j in range(n - 1, i + 1, -1):
            if _segment_ok(path[i], path[j], obs, rs_m, climb, descent):
                nxt = j
                break
        out.append(path[nxt])
        i = nxt
    return np.array(out)


def arena_oracle(arena: "ArenaSpec", obstacles: ArrayLike, *, movers_pos: ArrayLike | None = None,
                 movers_vel: ArrayLike | None = None, cell_m: float = 50.0, layer_m: float = 10.0,
                 max_expansions: int | None = None, weight: float = ARENA_WEIGHT,
                 turn_limited: bool = False) -> dict[str, object]:
    """The oracle for a Table 1 arena (``companion.sim.eval.arena.ArenaSpec``) whose stationary
    obstacle centres are ``obstacles`` (``(n, 3)`` north, east, altitude, metres) and, for the
    mixed rows, whose movers start at ``movers_pos`` (``(m, 3)``, at time 0) and fly straight at
    ``movers_vel`` (``(m, 3)``, m/s): :func:`static_oracle` without movers, else
    :func:`companion.sim.eval.timed_oracle.timed_oracle` from time 0 at cruise speed, by the
    arena's time limit, loitering on the airframe's turn radius, with A* ``weight`` (1.2 by
    default: the timed oracle's lengths are then upper bounds, within 1.2 times the best on the
    lattice, at a small fraction of plain A*'s cost in dense fields). Leg by leg along the arena's
    route (with movers, each leg starts when the last one arrived), the band and the gradients of
    its airframe. A JSON-able dict: ``feasible`` (every leg), ``path_length_m`` (their sum, None
    if infeasible), ``legs``, ``expanded`` (search nodes, all legs), ``cell_m``, ``layer_m``, and
    with movers ``time_s`` (arrival), ``loiter_s``, ``exhausted`` (a leg's search hit its
    budget), ``movers`` and ``weight``. ``turn_limited``: use the timed search (and its turn
    limit) without movers as well. A route point closer than RS to an obstacle makes the arena infeasible (the mission
    must fly through it)."""
    from companion.sim.eval.timed_oracle import DEFAULT_MAX_EXPANSIONS, timed_oracle

    cruise = arena.cruise_speed_mps
    climb = float(arena.vehicle.get("max_climb_mps", 5.0)) / cruise
    descent = float(arena.vehicle.get("max_descent_mps", 4.0)) / cruise
    m0 = np.zeros((0, 3)) if movers_pos is None else np.asarray(movers_pos, np.float64).reshape(-1, 3)
    vm = np.zeros((0, 3)) if movers_vel is None else np.asarray(movers_vel, np.float64).reshape(-1, 3)
    timed = len(m0) > 0 or turn_limited  # turn_limited: the timed search without movers too
    bank = math.radians(float(arena.vehicle.get("max_bank_deg", 35.0)))
    turn_r = cruise * cruise / (9.80665 * math.tan(bank))
    t_max = arena.time_limit_factor * arena.nominal_time_s
    pts = [np.array([p.north_m, p.east_m, p.alt_m], dtype=np.float64) for p in arena.route]
    total, expanded, feasible, t, loiter, exhausted = 0.0, 0, True, 0.0, 0.0, False
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    # a route point inside an obstacle's RS: the mission must fly through it (checked here rather
    # than by catching the oracles' ValueError, which would hide a bad argument)
    if len(obs) and any(float(np.min(np.linalg.norm(obs - p, axis=1))) < arena.safety_radius_m for p in pts):
        feasible = False
        pts = pts[:1]
    for a, b in zip(pts, pts[1:]):
        if timed:
            r = timed_oracle(obstacles, m0, vm, a, b, rs_m=arena.safety_radius_m, min_alt_m=arena.min_alt_m,
                             max_alt_m=arena.max_alt_m, climb_gradient=climb, descent_gradient=descent,
                             speed_mps=cruise, min_speed_mps=float(arena.vehicle.get("min_speed_mps", 14.0)),
                             turn_radius_m=turn_r, t0_s=t, t_max_s=t_max, cell_m=cell_m, layer_m=layer_m,
                             max_expansions=max_expansions or DEFAULT_MAX_EXPANSIONS, weight=weight)
        else:
            r = static_oracle(obstacles, a, b, rs_m=arena.safety_radius_m, min_alt_m=arena.min_alt_m,
                              max_alt_m=arena.max_alt_m, climb_gradient=climb, descent_gradient=descent,
                              cell_m=cell_m, layer_m=layer_m)
        expanded += r.expanded
        if not r.feasible:
            feasible = False
            exhausted = bool(getattr(r, "exhausted", False))
            break
        total += float(r.path_length_m or 0.0)
        if timed:
            t, loiter = float(r.time_s), loiter + float(r.loiter_s)
    out: dict[str, object] = {"feasible": feasible, "path_length_m": round(total, 1) if feasible else None,
                              "legs": len(arena.route) - 1, "expanded": expanded, "cell_m": cell_m, "layer_m": layer_m}
    if timed:
        out.update({"time_s": round(t, 2) if feasible else None, "loiter_s": round(loiter, 2) if feasible else None,
                    "exhausted": exhausted, "movers": len(m0), "weight": weight})
    return out
