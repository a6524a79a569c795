"""The operator's route as a frame: along-route distance ``s`` and lateral offset ``y``.

The reference polyline is ``leg_start -> waypoints[0] -> waypoints[1] -> ...`` (horizontal,
NED metres), extended straight past its end. ``y`` is positive to the right of the route.
Altitude along the route is interpolated linearly between waypoint altitudes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.core.model import Waypoint
from companion.planner import RouteContext

EXTEND_M = 1.0e5  # the last leg is extended this far (a straight continuation)


class RouteFrame:
    def __init__(self, route: RouteContext, own_pos_ned: ArrayLike | None = None) -> None:
        pts = [route.leg_start, *route.waypoints]
        xyz = np.array([[w.north_m, w.east_m, w.alt_m] for w in pts], float)
        # drop consecutive duplicates (zero-length legs have no direction)
        keep = [0]
        for i in range(1, len(xyz)):
            if np.hypot(*(xyz[i, :2] - xyz[keep[-1], :2])) > 1e-6:
                keep.append(i)
        self.index_map = np.array(keep)  # frame vertex -> index into [leg_start, *waypoints]
        xyz = xyz[keep]
        if len(xyz) == 1:  # a route with no direction: use north (or the ownship's course)
            xyz = np.vstack([xyz, xyz[0] + [1.0, 0.0, 0.0]])
            self.index_map = np.array([0, 0])
        d = xyz[1:, :2] - xyz[:-1, :2]
        seg_len = np.hypot(d[:, 0], d[:, 1])
        self.dir = d / seg_len[:, None]  # (L, 2)
        self.normal = np.stack([-self.dir[:, 1], self.dir[:, 0]], axis=1)  # right-hand normal
        self.pts = xyz  # (L+1, 3) north, east, alt
        self.s = np.concatenate([[0.0], np.cumsum(seg_len)])  # along distance of each vertex
        self.length_m = float(self.s[-1])
        self.n_waypoints = len(route.waypoints)
        # the altitude when every vertex has the same one (alt_at is then exactly it), else None
        self.const_alt_m: float | None = float(xyz[0, 2]) if bool(np.all(xyz[:, 2] == xyz[0, 2])) else None

    def project(self, pos_ned: ArrayLike) -> tuple[float, float]:
        """``(s, y)`` of a position on the route, using the nearest leg (first leg preferred on ties)."""
        p = np.asarray(pos_ned, float)[:2]
        best = (np.inf, 0.0, 0.0)
        for i in range(len(self.dir)):
            rel = p - self.pts[i, :2]
            a = float(rel @ self.dir[i])
            last = i == len(self.dir) - 1
            hi = np.inf if last else self.s[i + 1] - self.s[i]
            lo = -np.inf if i == 0 else 0.0
            ac = min(max(a, lo), hi)
            y = float(rel @ self.normal[i])
            dist = float(np.hypot(a - ac, y))
            if dist < best[0] - 1e-6:
                best = (dist, self.s[i] + ac, y)
        return float(best[1]), float(best[2])

    def project_many(self, pos_ned: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`project` of each of ``P`` positions ``(P, >=2)`` (NED metres): ``(s, y)``, (P,)
        each. Same arithmetic as :meth:`project` (the dot products written out as ``a0 b0 +
        a1 b1``, which is what the scalar ``@`` computes; a batched matmul may round
        differently), so the results are bit-identical to it."""
        p = np.asarray(pos_ned, float).reshape(-1, np.shape(pos_ned)[-1])
        px, py = p[:, 0], p[:, 1]
        best_d = np.full(px.shape, np.inf)
        best_s = np.zeros(px.shape)
        best_y = np.zeros(px.shape)
        n_legs = len(self.dir)
        for i in range(n_legs):
            r0 = px - self.pts[i, 0]
            r1 = py - self.pts[i, 1]
            a = r0 * self.dir[i, 0] + r1 * self.dir[i, 1]
            hi = np.inf if i == n_legs - 1 else self.s[i + 1] - self.s[i]
            lo = -np.inf if i == 0 else 0.0
            ac = np.minimum(np.maximum(a, lo), hi)
            y = r0 * self.normal[i, 0] + r1 * self.normal[i, 1]
            dist = np.hypot(a - ac, y)
            better = dist < best_d - 1e-6
            best_d = np.where(better, dist, best_d)
            best_s = np.where(better, self.s[i] + ac, best_s)
            best_y = np.where(better, y, best_y)
        return best_s, best_y

    def leg_index(self, s: ArrayLike) -> NDArray[np.int64]:
        return np.clip(np.searchsorted(self.s, np.asarray(s, float), side="right") - 1, 0, len(self.dir) - 1)

    def alt_at(self, s: ArrayLike) -> NDArray[np.float64]:
        return np.interp(np.asarray(s, float), self.s, self.pts[:, 2])

    def to_ned(self, s: ArrayLike, y: ArrayLike, alt_m: ArrayLike) -> NDArray[np.float64]:
        """NED points ``(..., 3)`` at along-route ``s``, lateral ``y`` and altitude ``alt_m`` (up)."""
        s = np.asarray(s, float)
        y = np.asarray(y, float)
        i = self.leg_index(s)
        base = self.pts[i, :2] + self.dir[i] * (s - self.s[i])[..., None] + self.normal[i] * y[..., None]
        out = np.empty(np.broadcast_shapes(s.shape, y.shape, np.shape(alt_m)) + (3,))
        out[..., :2] = base
        out[..., 2] = -np.asarray(alt_m, float)
        return out

    def first_route_index_after(self, s: float) -> int:
        """Index into ``RouteContext.waypoints`` of the first waypoint lying beyond ``s`` along the
        route (the rejoin index). ``len(waypoints)`` when all lie behind: rejoin at the end."""
        for v in range(1, len(self.s)):
            if self.s[v] > s + 1e-6:
                return max(int(self.index_map[v]) - 1, 0)
        return self.n_waypoints  # past the last waypoint

    def first_route_indices_after(self, s: ArrayLike) -> NDArray[np.int64]:
        """:meth:`first_route_index_after` of each along-route distance in ``s`` (metres), (P,)."""
        x = np.asarray(s, float) + 1e-6
        v = np.searchsorted(self.s[1:], x, side="right") + 1  # first vertex with self.s[v] > x
        inside = v < len(self.s)
        out = np.full(x.shape, self.n_waypoints, dtype=np.int64)
        out[inside] = np.maximum(self.index_map[v[inside]] - 1, 0)
        return out

    def route_tail(self, index: int, waypoints: tuple[Waypoint, ...]) -> list[Waypoint]:
        return list(waypoints[index:])


def waypoints_ned(wps: list[Waypoint] | tuple[Waypoint, ...]) -> NDArray[np.float64]:
    return np.array([[w.north_m, w.east_m, -w.alt_m] for w in wps], float).reshape(-1, 3)


__all__ = ["RouteFrame", "waypoints_ned"]
