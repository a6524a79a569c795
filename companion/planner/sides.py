"""Which side of each threat a trajectory passes, and the per-threat side commitment.

A *pass side* is a property of the relative motion, so it means the same for an obstacle, a
head-on, a crossing or an overtaking intruder. Along trajectory ``k`` (segments, as checked by
:mod:`clearance`) take the closest approach to track ``n``: the relative position
``r = p_track - p_own`` and relative velocity ``w = v_track - v_own`` there. Then

- ``lateral_m = (w x r)_down / |w_h|``, the signed horizontal miss across the relative path;
  ``> 0``: the threat passes on our left, i.e. we pass it on its right as seen flying towards it
  (an obstacle on the route avoided with ``Manoeuvre.RIGHT`` gives ``> 0``);
- ``vertical_m = r_down``: ``> 0`` we pass above it.

Reversing the side against one threat means its relative path has to sweep across us, which is
how dithering between sides burns time and margin. :class:`SideMemory` keeps, per threat and for
the whole encounter (until the threat is passed), the lateral and vertical sense of every plan
committed against it. A component only counts when it is at least half the volume's extent on
that axis (``min_lateral_m``/``min_vertical_m``): a pass straight over a threat has no lateral
side, and a small lateral miss of a pass above it is not a reversal.

Rule (enforced by ``optimal.py``): a new plan that passes a remembered threat on the opposite
lateral side, or on the opposite vertical sense, is only taken when no plan that keeps every
remembered side is clear.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from companion.planner.trajectory import Segments


def pass_sides(
    segs: Segments, pos_ned: NDArray[np.float64], vel_ned: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pass geometry of ``K`` trajectories against ``n`` tracks (``pos_ned``/``vel_ned``: (n, 3)
    NED at now, straight-line motion). Returns ``lateral_m``, ``vertical_m`` and ``t_s`` (time
    of the closest approach), each ``(K, n)``; see the module docstring for the signs."""
    K, S = segs.t0_s.shape
    n = pos_ned.shape[0]
    if n == 0:
        z = np.zeros((K, 0))
        return z, z.copy(), z.copy()
    t0 = segs.t0_s[:, :, None]  # (K, S, 1)
    dur = segs.dur_s[:, :, None]
    r = pos_ned[None, None] + vel_ned[None, None] * t0[..., None] - segs.pos0_ned[:, :, None, :]  # (K, S, n, 3)
    w = vel_ned[None, None] - segs.vel_ned[:, :, None, :]
    ww = (w * w).sum(-1)
    rw = (r * w).sum(-1)
    ts = np.clip(np.where(ww > 1e-12, -rw / np.where(ww > 1e-12, ww, 1.0), 0.0), 0.0, dur)
    miss = r + w * ts[..., None]
    d = np.linalg.norm(miss, axis=-1)
    # zero-length (padding, or beyond the horizon) segments do not count, except the first
    live = (segs.dur_s > 0.0)[:, :, None]
    live[:, 0] = True
    d = np.where(live, d, np.inf)
    j = np.argmin(d, axis=1)  # (K, n) segment of the closest approach
    kk = np.arange(K)[:, None]
    nn = np.arange(n)[None, :]
    m = miss[kk, j, nn]  # (K, n, 3)
    wv = w[kk, j, nn]
    wh = np.hypot(wv[..., 0], wv[..., 1])
    cross = wv[..., 0] * m[..., 1] - wv[..., 1] * m[..., 0]
    lateral = np.where(wh > 1e-6, cross / np.where(wh > 1e-6, wh, 1.0), 0.0)
    vertical = m[..., 2]
    t_ca = segs.t0_s[kk, j] + ts[kk, j, nn]
    return lateral, vertical, t_ca


class SideMemory:
    """Per-threat committed pass sides for the current encounter (see the module docstring).

    Keys are ``track_id * 2 + is_radar`` (ADS-B and radar id spaces are separate). Signs are
    ``+1``/``-1``; a missing entry means no side committed on that axis."""

    def __init__(self, min_lateral_m: float, min_vertical_m: float) -> None:
        self.min_lateral_m = float(min_lateral_m)
        self.min_vertical_m = float(min_vertical_m)
        self.lateral: dict[int, int] = {}
        self.vertical: dict[int, int] = {}

    def __bool__(self) -> bool:
        return bool(self.lateral or self.vertical)

    def keys(self) -> set[int]:
        return set(self.lateral) | set(self.vertical)

    def clear(self) -> None:
        self.lateral.clear()
        self.vertical.clear()

    def forget(self, keys: set[int]) -> None:
        for k in keys:
            self.lateral.pop(k, None)
            self.vertical.pop(k, None)

    def reversals(self, keys: NDArray[np.int64], lateral_m: NDArray[np.float64], vertical_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``(K,)``: does trajectory ``k`` (``lateral_m``/``vertical_m``: ``(K, n)`` against the
        tracks with ``keys`` (n,)) pass any remembered threat on the opposite side?"""
        K = lateral_m.shape[0]
        out = np.zeros(K, bool)
        for i, key in enumerate(np.asarray(keys).tolist()):
            s = self.lateral.get(key)
            if s is not None:
                out |= s * lateral_m[:, i] <= -self.min_lateral_m
            s = self.vertical.get(key)
            if s is not None:
                out |= s * vertical_m[:, i] <= -self.min_vertical_m
        return out

    def commit(self, keys: NDArray[np.int64], lateral_m: NDArray[np.float64], vertical_m: NDArray[np.float64]) -> int:
        """Remember the sides of the committed trajectory (``lateral_m``/``vertical_m``: ``(n,)``
        against the tracks with ``keys``). A component below the threshold leaves the memory as
        it is; a clear component replaces it (a reversal that was allowed). Returns how many
        remembered sides this reversed."""
        reversed_ = 0
        for i, key in enumerate(np.asarray(keys).tolist()):
            for store, val, thr in ((self.lateral, lateral_m[i], self.min_lateral_m), (self.vertical, vertical_m[i], self.min_vertical_m)):
                if abs(val) >= thr:
                    sgn = 1 if val > 0 else -1
                    if store.get(key, sgn) != sgn:
                        reversed_ += 1
                    store[key] = sgn
        return reversed_


__all__ = ["SideMemory", "pass_sides"]
