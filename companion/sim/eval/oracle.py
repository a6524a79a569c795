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
  stationary obstacles only.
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

__all__ = ["OracleResult", "arena_oracle", "segment_clearance_m", "static_oracle"]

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
    free = np.ones((ni, nj, nk), dtype=bool)
    reach = int(math.ceil(need / cell_m))
    for on, oe, oa in obs:
        ci = int(round((on - lo[0]) / cell_m))
        cj = int(round((oe - lo[1]) / cell_m))
        i0, i1 = max(ci - reach, 0), min(ci + reach + 1, ni)
        j0, j1 = max(cj - reach, 0), min(cj + reach + 1, nj)
        dn = (north[i0:i1] - on)[:, None, None]
        de = (east[j0:j1] - oe)[None, :, None]
        da = (alt - oa)[None, None, :]
        free[i0:i1, j0:j1, :] &= dn * dn + de * de + da * da >= need * need

    def node_of(p: NDArray[np.float64]) -> tuple[int, int, int]:
        return (int(round((p[0] - lo[0]) / cell_m)), int(round((p[1] - lo[1]) / cell_m)),
                int(min(max(round((p[2] - min_alt_m) / layer_m), 0), nk - 1)))

    src, dst = node_of(s), node_of(g)
    if not (free[src] and free[dst]):
        return OracleResult(feasible=False, path_length_m=None, waypoints=np.zeros((0, 3)), expanded=0,
                            cell_m=cell_m, layer_m=layer_m)
    # Moves: (di, dj, dk, length); a climb or descent of one layer only where the gradient allows.
    moves = []
    for di, dj in _MOVES:
        h = cell_m * math.hypot(di, dj)
        moves.append((di, dj, 0, h))
        if layer_m <= climb_gradient * h:
            moves.append((di, dj, 1, math.hypot(h, layer_m)))
        if layer_m <= descent_gradient * h:
            moves.append((di, dj, -1, math.hypot(h, layer_m)))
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


def arena_oracle(arena: "ArenaSpec", obstacles: ArrayLike, *, cell_m: float = 50.0,
                 layer_m: float = 10.0) -> dict[str, object]:
    """:func:`static_oracle` for a Table 1 arena (``companion.sim.eval.arena.ArenaSpec``) whose
    stationary obstacle centres are ``obstacles`` (``(n, 3)`` north, east, altitude, metres):
    leg by leg along the arena's route, the band and the gradients of its airframe. A JSON-able
    dict: ``feasible`` (every leg), ``path_length_m`` (their sum, None if infeasible),
    ``legs``, ``expanded`` (A* nodes, all legs), ``cell_m``, ``layer_m``. A route point closer
    than RS to an obstacle makes the arena infeasible (the mission must fly through it)."""
    cruise = arena.cruise_speed_mps
    climb = float(arena.vehicle.get("max_climb_mps", 5.0)) / cruise
    descent = float(arena.vehicle.get("max_descent_mps", 4.0)) / cruise
    pts = [np.array([p.north_m, p.east_m, p.alt_m], dtype=np.float64) for p in arena.route]
    total, expanded, feasible = 0.0, 0, True
    for a, b in zip(pts, pts[1:]):
        try:
            r = static_oracle(obstacles, a, b, rs_m=arena.safety_radius_m, min_alt_m=arena.min_alt_m,
                              max_alt_m=arena.max_alt_m, climb_gradient=climb, descent_gradient=descent,
                              cell_m=cell_m, layer_m=layer_m)
        except ValueError:  # a route point inside an obstacle's RS
            feasible = False
            break
        expanded += r.expanded
        if not r.feasible:
            feasible = False
            break
        total += float(r.path_length_m or 0.0)
    return {"feasible": feasible, "path_length_m": round(total, 1) if feasible else None, "legs": len(pts) - 1,
            "expanded": expanded, "cell_m": cell_m, "layer_m": layer_m}
