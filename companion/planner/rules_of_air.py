"""The rules of the air towards crewed traffic: which encounter it is, and which passes comply.

Pure geometry, no state (the planner keeps the per-threat memory). Used by strategy ``optimal``
as a *preference* among clear candidates (``planner.rules_of_air``; docs/planner.md, "Rules of
the air"): a compliant clear candidate beats a non-compliant one in the same safety tier, and
with no compliant clear candidate the planner's usual order applies.

**Who is crewed** (:func:`crewed_mask`): an ADS-B track whose emitter type is in
``crewed_emitter_types``; with ``unknown_is_crewed``, also one that reports no type (NO_INFO,
an unassigned value, or none at all). Radar tracks never are: the sensor gives no type, and
radar traffic is mostly the obstacles of a field.

**Encounter classes** (:func:`classify`), from the horizontal geometry now: our course ``u``
and speed, the intruder's velocity ``v_i`` and its position ``r`` relative to us. In order:

- ``HEAD_ON``: its track within ``head_on_within_deg`` of the opposite of ours, and it is ahead
  (``r . u > 0``);
- ``OVERTAKING``: we approach it from behind, within ``overtaking_within_deg`` of its tail
  (the angle between ``r`` and ``v_i``), and we are faster;
- ``OVERTAKEN``: it approaches us from behind within that angle of our tail, and it is faster;
- ``CONVERGING_RIGHT`` / ``CONVERGING_LEFT``: the rest, by the side of our course it is on (within
  :data:`DEAD_AHEAD_RAD` of dead ahead or astern: the side it is coming from, i.e. against the
  sense its track crosses ours; on our own track, ``CONVERGING_RIGHT``, whose answer is the
  turn to the right);
- ``NONE``: it hardly moves (below :data:`MIN_TRACK_SPEED_MPS`), so it has no track to classify
  against: no lateral preference, only the vertical rule.

**What complies** (:func:`complies`), on the pass sides of :func:`companion.planner.sides.pass_sides`
(``lateral_m > 0``: the threat passes on our left):

- ``HEAD_ON``: we turn right, it passes on our left (``lateral_m > 0``);
- ``CONVERGING_RIGHT``: we give way and pass behind it, so it passes ahead, on our left
  (``> 0``); ``CONVERGING_LEFT``: likewise behind it, it passes on our right (``< 0``). An
  uncrewed aircraft gives way to crewed traffic from either side;
- ``OVERTAKING``: we pass it on its right, keeping it on our left (``> 0``);
- ``OVERTAKEN``: the aircraft overtaking must alter to its right and pass us on our right; we
  keep out of its way to the left (``< 0``);

a lateral side counts from ``min_lateral_m`` (the side memory's threshold, half of RS: a pass
straight over it has no side). And for every class: no climb or descent *across* its level. Its
height relative to our **current** altitude, predicted to the candidate's closest approach,
gives the sense we would pass it in by holding our altitude (none while within
``level_band_m``); a candidate that passes it in the opposite vertical sense by at least
``level_band_m`` crosses its level and does not comply.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import NDArray

from companion.config import RulesOfAirConfig
from companion.core.tracking import NO_EMITTER_TYPE

#: ADSB_EMITTER_TYPE values that say nothing about the aircraft: NO_INFO, the unassigned
#: values; and the tracker's "no type reported" (``TrackSet.emitter_type``).
UNKNOWN_EMITTER_TYPES = (NO_EMITTER_TYPE, 0, 8, 13, 16)
#: Below this horizontal speed (m/s) a crewed track has no course to classify against.
MIN_TRACK_SPEED_MPS = 2.0
#: Within this angle (radians) of dead ahead or dead astern the side an intruder is on is
#: noise: the side it comes from decides instead.
DEAD_AHEAD_RAD = math.radians(5.0)


class Encounter(enum.IntEnum):
    """The encounter with one crewed intruder (see the module docstring)."""

    NONE = 0
    HEAD_ON = 1
    OVERTAKING = 2
    OVERTAKEN = 3
    CONVERGING_RIGHT = 4
    CONVERGING_LEFT = 5


#: The sign of ``lateral_m`` that complies per encounter (+1: it passes on our left), 0: any.
PASS_SIDE: dict[Encounter, int] = {
    Encounter.NONE: 0,
    Encounter.HEAD_ON: 1,
    Encounter.OVERTAKING: 1,
    Encounter.OVERTAKEN: -1,
    Encounter.CONVERGING_RIGHT: 1,
    Encounter.CONVERGING_LEFT: -1,
}


def crewed_mask(emitter_type: NDArray[np.integer], is_radar: NDArray[np.bool_], cfg: RulesOfAirConfig) -> NDArray[np.bool_]:
    """``(n,)``: which tracks count as crewed (``emitter_type``/``is_radar``: ``(n,)``, as in
    ``TrackSet``). All False when the rules are disabled."""
    if not cfg.enabled:
        return np.zeros(np.shape(emitter_type), bool)
    return is_crewed(emitter_type, is_radar, cfg)


def is_crewed(emitter_type: NDArray[np.integer], is_radar: NDArray[np.bool_], cfg: RulesOfAirConfig) -> NDArray[np.bool_]:
    """``(n,)``: which tracks carry a crew by ``cfg.crewed_emitter_types`` and
    ``cfg.unknown_is_crewed``, whether or not the rules are enabled (the crewed well-clear
    volume, ``safety.crewed_volume``, classifies with it too). Radar tracks never are."""
    et = np.asarray(emitter_type)
    crewed = np.isin(et, np.asarray(cfg.crewed_emitter_types, dtype=np.int64))
    if cfg.unknown_is_crewed:
        crewed |= np.isin(et, np.asarray(UNKNOWN_EMITTER_TYPES, dtype=np.int64))
    return crewed & ~np.asarray(is_radar, bool)


def classify(
    own_course: NDArray[np.float64],
    own_speed_mps: float,
    rel_pos_ned: NDArray[np.float64],
    vel_ned: NDArray[np.float64],
    cfg: RulesOfAirConfig,
) -> list[Encounter]:
    """The encounter class of each of ``n`` intruders. ``own_course``: our unit horizontal
    course (3,) NED; ``own_speed_mps``: our ground speed; ``rel_pos_ned`` (n, 3): intruder
    minus own position, metres; ``vel_ned`` (n, 3): intruder velocity, m/s. Horizontal
    components only."""
    u = np.asarray(own_course, float)[:2]
    u = u / max(float(np.hypot(u[0], u[1])), 1e-9)
    r = np.asarray(rel_pos_ned, float).reshape(-1, 3)[:, :2]
    v = np.asarray(vel_ned, float).reshape(-1, 3)[:, :2]
    d = np.maximum(np.hypot(r[:, 0], r[:, 1]), 1e-9)
    s_i = np.hypot(v[:, 0], v[:, 1])
    moving = s_i >= MIN_TRACK_SPEED_MPS
    s_safe = np.where(moving, s_i, 1.0)
    cos_tracks = (v @ u) / s_safe  # cosine of the angle between its track and ours
    ahead = r @ u > 0.0
    head_on = moving & ahead & (cos_tracks <= -math.cos(math.radians(cfg.head_on_within_deg)))
    cos_ot = math.cos(math.radians(cfg.overtaking_within_deg))
    # we are behind it, within the angle of its tail: r (us -> it) along its velocity
    overtaking = moving & ((r * v).sum(axis=1) / (d * s_safe) >= cos_ot) & (own_speed_mps > s_i)
    # it is behind us, within the angle of our tail: r against our course
    overtaken = moving & (-(r @ u) / d >= cos_ot) & (s_i > own_speed_mps)
    cross_pos = (u[0] * r[:, 1] - u[1] * r[:, 0]) / d  # sin of its bearing: > 0 on our right
    cross_vel = (u[0] * v[:, 1] - u[1] * v[:, 0]) / s_safe  # > 0: it moves towards our right
    # nearly dead ahead or astern: the side it comes from (moving to our left -> from our right)
    from_right = np.where(np.abs(cross_pos) >= math.sin(DEAD_AHEAD_RAD), cross_pos > 0.0, cross_vel <= 0.0)
    out: list[Encounter] = []
    for i in range(r.shape[0]):
        if not moving[i]:
            out.append(Encounter.NONE)
        elif head_on[i]:
            out.append(Encounter.HEAD_ON)
        elif overtaking[i]:
            out.append(Encounter.OVERTAKING)
        elif overtaken[i]:
            out.append(Encounter.OVERTAKEN)
        else:
            out.append(Encounter.CONVERGING_RIGHT if from_right[i] else Encounter.CONVERGING_LEFT)
    return out


def complies(
    lateral_m: NDArray[np.float64],
    vertical_m: NDArray[np.float64],
    t_ca_s: NDArray[np.float64],
    encounters: list[Encounter],
    track_pos_ned: NDArray[np.float64],
    track_vel_ned: NDArray[np.float64],
    own_down_m: float,
    *,
    min_lateral_m: float,
    level_band_m: float,
) -> NDArray[np.bool_]:
    """``(K,)``: does trajectory ``k`` pass every one of ``m`` crewed threats as the rules of the
    air prefer? ``lateral_m``, ``vertical_m``, ``t_ca_s`` (K, m): :func:`sides.pass_sides`
    against them; ``encounters`` (m,); ``track_pos_ned``/``track_vel_ned`` (m, 3) now;
    ``own_down_m``: our current NED down coordinate (metres). See the module docstring."""
    lateral = np.asarray(lateral_m, float)
    vertical = np.asarray(vertical_m, float)
    K = lateral.shape[0]
    if lateral.shape[1] == 0:
        return np.ones(K, bool)
    side = np.array([PASS_SIDE[e] for e in encounters], float)[None, :]  # (1, m)
    lat_ok = (side == 0.0) | (side * lateral >= min_lateral_m)
    pos = np.asarray(track_pos_ned, float).reshape(-1, 3)
    vel = np.asarray(track_vel_ned, float).reshape(-1, 3)
    # its height against our current altitude at each candidate's closest approach (> 0: below us)
    ref = pos[None, :, 2] + vel[None, :, 2] * np.asarray(t_ca_s, float) - own_down_m
    sense = np.where(np.abs(ref) >= level_band_m, np.sign(ref), 0.0)
    crosses = sense * vertical <= -max(level_band_m, 1e-9)
    return (lat_ok & ~crosses).all(axis=1)


__all__ = ["DEAD_AHEAD_RAD", "MIN_TRACK_SPEED_MPS", "PASS_SIDE", "UNKNOWN_EMITTER_TYPES", "Encounter", "classify",
           "complies", "crewed_mask", "is_crewed"]
