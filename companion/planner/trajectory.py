"""Flyable trajectories: the paper's turn equations (7-9) and vectorised time-stamped paths.

Equations (paper section II-D and IV-B):

- eq 7, turn radius: ``R = V^2 / (g tan(bank))``;
- eq 8 (and eq 1), rate of turn: ``omega = g tan(bank) / V`` (rad/s);
- eq 9, curve time: the paper prints ``(1/bank) acos(1 - Midway/Radius)``, which is not
  dimensionally a time. Read with the rate of turn in place of the bank angle it is the time to
  turn through ``theta = acos(1 - m/R)``, the heading change after which an arc of radius ``R``
  has moved ``m`` sideways. An S-shaped sidestep of ``offset`` made of two such opposite arcs has
  ``m = offset / 2`` ("midway"), so it needs ``2 theta / omega`` seconds and
  ``2 R sin(theta)`` metres along the original track (:func:`sidestep`). For ``m > R`` the arcs
  are capped at 90 degrees with a straight perpendicular run between them.

Path model (:func:`build_segments`): a candidate is a polyline ``start -> v_1 -> ... -> v_M``
flown at a given horizontal speed per leg, continued straight past the last vertex for the
rest of the horizon. It is turned into ``S`` straight, constant-velocity segments per candidate:

- the start: an arc of radius ``R`` (eq 7 at the first leg's speed) from the current course
  towards the first leg, as two chords;
- every interior vertex: a fillet tangent to both legs, as two chords (tangent point, arc
  midpoint, tangent point). The tangent length is ``max(R tan(delta/2), acceptance radius)``
  because waypoint guidance switches legs at the acceptance radius and so starts its turn at
  least that early; it is capped at half of each adjacent leg;
- altitude is interpolated along each leg; a segment's duration is the longer of its horizontal
  length over the speed and its height change over the climb/descent limit.

Arrays: ``K`` candidates, ``M`` vertices each (pad a shorter candidate by repeating its last
vertex: zero-length legs add zero-duration segments), ``S = 3 M + 3`` segments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.config import VehicleConfig

G_MPS2 = 9.81


def turn_radius_m(speed_mps: float, bank_rad: float) -> float:
    """Eq 7: radius of a coordinated level turn, metres."""
    return speed_mps * speed_mps / (G_MPS2 * math.tan(bank_rad))


def rate_of_turn_rad_s(speed_mps: float, bank_rad: float) -> float:
    """Eq 8 (= eq 1): rate of change of heading, rad/s."""
    return G_MPS2 * math.tan(bank_rad) / max(speed_mps, 1e-6)


def curve_time_s(midway_m: float, radius_m: float, rate_rad_s: float) -> float:
    """Eq 9 (fixed, see module docstring): time to turn until ``midway_m`` sideways, seconds."""
    ratio = min(max(midway_m, 0.0) / radius_m, 1.0)
    return math.acos(1.0 - ratio) / rate_rad_s


@dataclass(frozen=True, kw_only=True)
class Sidestep:
    """Geometry of an S-shaped lateral sidestep (two opposite arcs; eq 9)."""

    heading_change_rad: float  # theta of each arc
    along_m: float  # distance along the original track the sidestep needs
    time_s: float  # time to fly it (arcs plus any straight part)
    curve_time_s: float  # eq 9: one arc


def sidestep(offset_m: float, radius_m: float, speed_mps: float) -> Sidestep:
    """Sidestep ``offset_m`` (>= 0) sideways with turns of ``radius_m`` at ``speed_mps``."""
    off = abs(offset_m)
    rate = speed_mps / radius_m
    mid = off / 2.0
    if mid <= radius_m:
        theta = math.acos(1.0 - mid / radius_m)
        along = 2.0 * radius_m * math.sin(theta)
        t = 2.0 * theta / rate
    else:  # two quarter turns with a perpendicular straight run between them
        theta = math.pi / 2.0
        along = 2.0 * radius_m
        t = math.pi / rate + (off - 2.0 * radius_m) / speed_mps
    return Sidestep(heading_change_rad=theta, along_m=along, time_s=t, curve_time_s=theta / rate)


def sideways_escape_s(offset_m: float, radius_m: float, speed_mps: float) -> float:
    """Seconds a vehicle flying straight at ``speed_mps`` needs to be ``offset_m`` (>= 0) to one
    side of its old track: a turn of ``radius_m`` (eq 7) of up to 90 degrees, then straight
    on the new heading. Turning further would bring it back, so offsets beyond ``radius_m``
    are flown perpendicular to the old track after the quarter turn."""
    off = abs(offset_m)
    if off <= radius_m:
        return radius_m * math.acos(1.0 - off / radius_m) / speed_mps
    return (0.5 * math.pi * radius_m + off - radius_m) / speed_mps


@dataclass(frozen=True, kw_only=True)
class VehicleLimits:
    """The vehicle limits the planner respects (speeds m/s, bank rad, rates m/s, altitudes m)."""

    cruise_speed_mps: float
    min_speed_mps: float
    max_speed_mps: float
    max_bank_rad: float
    max_climb_mps: float
    max_descent_mps: float
    min_alt_m: float
    max_alt_m: float
    acceptance_radius_m: float

    @classmethod
    def from_config(cls, v: VehicleConfig) -> "VehicleLimits":
        return cls(
            cruise_speed_mps=v.cruise_speed_mps,
            min_speed_mps=max(v.min_speed_mps, 0.5),
            max_speed_mps=v.max_speed_mps,
            max_bank_rad=math.radians(v.max_bank_deg),
            max_climb_mps=v.max_climb_mps,
            max_descent_mps=v.max_descent_mps,
            min_alt_m=v.min_alt_m,
            max_alt_m=v.max_alt_m,
            acceptance_radius_m=v.acceptance_radius_m,
        )

    def turn_radius_m(self, speed_mps: float) -> float:
        return turn_radius_m(speed_mps, self.max_bank_rad)

    def rate_of_turn_rad_s(self, speed_mps: float) -> float:
        return rate_of_turn_rad_s(speed_mps, self.max_bank_rad)


@dataclass(frozen=True, kw_only=True)
class Segments:
    """``K`` trajectories of ``S`` constant-velocity segments, times from now.

    ``t0_s`` (K, S): segment start time; ``dur_s`` (K, S): duration (clipped to the horizon);
    ``pos0_ned`` (K, S, 3): position at the start; ``vel_ned`` (K, S, 3): velocity;
    ``length_m`` (K,): horizontal path length up to the horizon.
    """

    t0_s: NDArray[np.float64]
    dur_s: NDArray[np.float64]
    pos0_ned: NDArray[np.float64]
    vel_ned: NDArray[np.float64]
    length_m: NDArray[np.float64]

    def take(self, k: NDArray[np.int64]) -> "Segments":
        """The trajectories with indices ``k`` (1-D integer array)."""
        return Segments(t0_s=self.t0_s[k], dur_s=self.dur_s[k], pos0_ned=self.pos0_ned[k], vel_ned=self.vel_ned[k],
                        length_m=self.length_m[k])

    def position_at(self, k: int, t_s: float) -> NDArray[np.float64]:
        """Position (3,) of trajectory ``k`` at ``t_s`` (clamped to its span)."""
        t0, dur = self.t0_s[k], self.dur_s[k]
        j = int(np.clip(np.searchsorted(t0, t_s, side="right") - 1, 0, t0.shape[0] - 1))
        tau = float(np.clip(t_s - t0[j], 0.0, dur[j]))
        return self.pos0_ned[k, j] + self.vel_ned[k, j] * tau


def _unit2(v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = np.hypot(v[..., 0], v[..., 1])
    safe = np.where(n > 1e-9, n, 1.0)
    u = v[..., :2] / safe[..., None]
    return np.where((n > 1e-9)[..., None], u, 0.0), n


def build_segments(
    start_pos_ned: NDArray[np.float64],
    start_vel_ned: NDArray[np.float64],
    vertices_ned: NDArray[np.float64],
    leg_speed_mps: NDArray[np.float64],
    limits: VehicleLimits,
    horizon_s: float,
) -> Segments:
    """Time-stamped flyable segments for ``K`` polylines (see the module docstring).

    ``start_pos_ned``/``start_vel_ned``: (3,). ``vertices_ned``: (K, M, 3), M >= 1.
    ``leg_speed_mps``: (K, M) horizontal speed on the leg ending at each vertex (the last one
    also for the straight continuation).
    """
    V = np.asarray(vertices_ned, float)
    K, M, _ = V.shape
    spd = np.asarray(leg_speed_mps, float)
    p0 = np.broadcast_to(np.asarray(start_pos_ned, float), (K, 1, 3))
    # continuation: straight on along the last non-degenerate leg for the whole horizon
    P = np.concatenate([p0, V], axis=1)  # (K, M+1, 3)
    legs = P[:, 1:] - P[:, :-1]  # (K, M, 3)
    du, dl = _unit2(legs)
    # fill degenerate directions forward from the previous leg (or the current course)
    v0 = np.asarray(start_vel_ned, float)
    h0 = math.hypot(v0[0], v0[1])
    course0 = np.array([v0[0] / h0, v0[1] / h0]) if h0 > 1e-6 else None
    # (each degenerate leg takes the direction of the last good one before it: a forward fill
    # by index, the same copies as a loop over the legs)
    first = course0 if course0 is not None else np.array([1.0, 0.0])
    last_good = np.maximum.accumulate(np.where(dl > 1e-9, np.arange(M)[None, :], -1), axis=1)  # (K, M)
    if (last_good != np.arange(M)[None, :]).any():
        filled = np.take_along_axis(du, np.maximum(last_good, 0)[..., None], axis=1)
        du = np.where((last_good >= 0)[..., None], filled, first)
    ext_len = spd[:, -1] * horizon_s
    end = P[:, -1].copy()
    end[:, :2] += du[:, -1] * ext_len[:, None]
    P = np.concatenate([P, end[:, None, :]], axis=1)  # (K, M+2, 3)
    legs = P[:, 1:] - P[:, :-1]  # (K, M+1, 3)
    _, dl = _unit2(legs)
    du = np.concatenate([du, du[:, -1:]], axis=1)  # (K, M+1, 2)
    spd_full = np.concatenate([spd, spd[:, -1:]], axis=1)  # (K, M+1)

    radius = spd_full**2 / (G_MPS2 * math.tan(limits.max_bank_rad))  # (K, M+1) eq 7 per leg

    # start arc from the current course towards leg 0
    if course0 is None:
        c0 = du[:, 0]
    else:
        c0 = np.broadcast_to(course0, (K, 2))
    d0 = du[:, 0]
    cross = c0[:, 0] * d0[:, 1] - c0[:, 1] * d0[:, 0]  # > 0: turn right (clockwise, NED)
    dot = np.clip((c0 * d0).sum(-1), -1.0, 1.0)
    delta0 = np.arccos(dot)
    sgn = np.where(cross >= 0, 1.0, -1.0)
    n0 = np.stack([-c0[:, 1], c0[:, 0]], -1) * sgn[:, None]  # unit normal towards the turn
    r0 = radius[:, 0]
    # the arc may not be longer than the first leg allows (then the vehicle turns tighter or
    # overshoots; the margin covers it)
    def arc_point(ang: NDArray[np.float64]) -> NDArray[np.float64]:
        q = p0[:, 0].copy()
        q[:, :2] += r0[:, None] * (np.sin(ang)[:, None] * c0 + (1.0 - np.cos(ang))[:, None] * n0)
        return q

    arc_len = r0 * delta0
    frac0 = np.clip(arc_len / np.maximum(dl[:, 0], 1e-9), 0.0, 1.0)
    A_mid = arc_point(delta0 / 2.0)
    A_end = arc_point(delta0)
    zA = P[:, 0, 2] + frac0 * legs[:, 0, 2]
    A_mid[:, 2] = P[:, 0, 2] + 0.5 * frac0 * legs[:, 0, 2]
    A_end[:, 2] = zA

    # fillets at the interior vertices 1..M
    din = du[:, :-1]  # (K, M, 2) leg j-1 into vertex j
    dout = du[:, 1:]
    cosd = np.clip((din * dout).sum(-1), -1.0, 1.0)
    delta = np.arccos(cosd)  # (K, M)
    half = np.minimum(delta / 2.0, math.radians(85.0))
    r_in = radius[:, :-1]
    lt = np.maximum(r_in * np.tan(half), np.where(delta > 1e-3, limits.acceptance_radius_m, 0.0))
    lin = dl[:, :-1]
    lout = dl[:, 1:]
    lt = np.minimum(lt, np.minimum(0.5 * lin, 0.5 * lout))
    Vt = P[:, 1:-1]  # (K, M, 3)
    fin = np.where(lin > 1e-9, lt / np.maximum(lin, 1e-9), 0.0)
    fout = np.where(lout > 1e-9, lt / np.maximum(lout, 1e-9), 0.0)
    T1 = Vt - fin[..., None] * legs[:, :-1]
    T2 = Vt + fout[..., None] * legs[:, 1:]
    bis = dout - din
    bn = np.hypot(bis[..., 0], bis[..., 1])
    bis = np.where((bn > 1e-9)[..., None], bis / np.maximum(bn, 1e-9)[..., None], 0.0)
    mid_dev = lt * np.tan(half / 2.0)
    Mid = Vt.copy()
    Mid[..., :2] += bis * mid_dev[..., None]

    # assemble the point sequence: P0, A_mid, A_end, (T1, Mid, T2) x M, end
    pts = np.empty((K, 3 + 3 * M + 1, 3))
    pts[:, 0] = p0[:, 0]
    pts[:, 1] = A_mid
    pts[:, 2] = A_end
    tri = np.stack([T1, Mid, T2], axis=2).reshape(K, 3 * M, 3)
    pts[:, 3 : 3 + 3 * M] = tri
    pts[:, -1] = P[:, -1]
    # segment speeds: arc and the first straight on leg 0; T1->Mid on leg j-1, Mid->T2 on leg j
    S = pts.shape[1] - 1
    seg_spd = np.empty((K, S))
    seg_spd[:, 0] = spd_full[:, 0]
    seg_spd[:, 1] = spd_full[:, 0]
    tri_spd = seg_spd[:, 2 : 2 + 3 * M].reshape(K, M, 3)  # a view: per vertex j ...
    tri_spd[:, :, 0] = spd_full[:, :M]  # ... straight into vertex j+1 (on leg j)
    tri_spd[:, :, 1] = spd_full[:, :M]  # ... T1 -> Mid
    tri_spd[:, :, 2] = spd_full[:, 1 : M + 1]  # ... Mid -> T2
    seg_spd[:, -1] = spd_full[:, -1]
    delta_p = pts[:, 1:] - pts[:, :-1]
    hl = np.hypot(delta_p[..., 0], delta_p[..., 1])
    dz = delta_p[..., 2]
    vrate = np.where(dz > 0, limits.max_descent_mps, limits.max_climb_mps)  # NED: dz > 0 is descent
    dur = np.maximum(hl / np.maximum(seg_spd, 1e-6), np.abs(dz) / vrate)
    with np.errstate(invalid="ignore", divide="ignore"):
        vel = np.where((dur > 1e-9)[..., None], delta_p / np.maximum(dur, 1e-9)[..., None], 0.0)
    t0 = np.concatenate([np.zeros((K, 1)), np.cumsum(dur, axis=1)[:, :-1]], axis=1)
    dur_c = np.clip(np.minimum(dur, horizon_s - t0), 0.0, None)
    frac = np.where(dur > 1e-9, dur_c / np.maximum(dur, 1e-9), 0.0)
    length = (hl * frac).sum(axis=1)
    return Segments(t0_s=t0, dur_s=dur_c, pos0_ned=pts[:, :-1], vel_ned=vel, length_m=length)


__all__ = [
    "G_MPS2",
    "Segments",
    "Sidestep",
    "VehicleLimits",
    "build_segments",
    "curve_time_s",
    "rate_of_turn_rad_s",
    "sidestep",
    "turn_radius_m",
]
