"""The paper's rule table a)-f) (section IV.B): which manoeuvre of M to fly against ONE threat.

M = {left, right, up, down, faster, slower, none} (:class:`companion.core.model.Manoeuvre`).

The paper lists the rules without an order or thresholds; this module fixes both (first match
wins, in the order c, b, f, e, a, d) and states each interpretation:

c) **Intruder crossing altitude -> climb up/down.** The intruder is climbing or descending
   (``|v_up| > LEVEL_RATE_MPS``) and its altitude relative to ours changes sign between now and
   the CPA. Move vertically opposite to its vertical velocity (a climbing intruder ends above
   our level, so we go down), which is also away from where it goes after the CPA.
b) **Intruder climb/descent -> reduce speed, or host descent/climb.** Climbing/descending but not
   crossing our level: slow down (the paper's first option) when our speed can be reduced,
   otherwise climb/descend away from the intruder's altitude at the CPA.
f) **Vertical separation minimum -> change altitude.** (Level intruders.) The loss of
   separation at the closest point of approach (CPA) is mainly vertical: the normalised
   vertical miss ``|miss_up| / vertical_extent`` exceeds the normalised horizontal miss
   ``|miss_h| / RS`` (it passes above or below us). Climb or descend away from it.
e) **Faster aircraft or head-on -> change direction.** Head-on: the horizontal courses differ by
   more than ``HEAD_ON_DEG``; faster: the intruder's ground speed exceeds ours by
   ``FASTER_FACTOR``. Turn left/right (side rule below).
a) **Horizontal separation minimum -> change speed or direction.** A moving, level intruder
   crossing our track (courses differ by ``CROSSING_MIN_DEG`` .. ``HEAD_ON_DEG``): change speed
   when a speed within the limits restores a horizontal miss of at least RS (slower preferred:
   we pass behind it), otherwise change direction.
d) **Intruder in level -> climb up/down or change direction.** Everything else that is level,
   including stationary obstacles and slower traffic on our course: change direction (the
   paper's Figure 3 manoeuvre). Altitude is left to rule f).

Side rule for a direction change: turn away from the side on which the intruder will be at the
CPA (its miss vector's component on our right-hand normal). When that miss is under
``SIDE_TOLERANCE_M`` (dead ahead): a crossing intruder -> turn towards the side it comes from
(pass behind it); head-on or a stationary obstacle -> turn right (rules of the air).
Vertical sense is checked against the altitude floor/ceiling: a blocked sense is swapped for the
other one, and when both are blocked the rule falls back to a direction change.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from companion.core.model import Manoeuvre

LEVEL_RATE_MPS = 1.0  # |vertical rate| below which an intruder counts as level
HEAD_ON_DEG = 135.0  # horizontal course difference above which an encounter is head-on
CROSSING_MIN_DEG = 30.0  # course difference from which a moving intruder is "crossing"
FASTER_FACTOR = 1.05  # intruder ground speed above ours times this: "faster aircraft"
SIDE_TOLERANCE_M = 1.0  # lateral miss below which the intruder is treated as dead ahead
MOVING_MPS = 0.5  # slower than this: a stationary obstacle


class Rule(enum.Enum):
    """The paper's rules, by letter."""

    A = "a"  # horizontal separation minimum
    B = "b"  # intruder climb/descent
    C = "c"  # intruder crossing altitude
    D = "d"  # intruder in level
    E = "e"  # faster aircraft or head-on
    F = "f"  # vertical separation minimum


@dataclass(frozen=True, kw_only=True)
class RuleDecision:
    rule: Rule
    manoeuvre: Manoeuvre
    reason: str


@dataclass(frozen=True, kw_only=True)
class Encounter:
    """One threat relative to the ownship, in local NED metres and m/s.

    ``rel_pos_ned`` (3,): intruder minus own position now. ``miss_ned`` (3,): intruder minus own
    position at the CPA (eq 6), ``t_cpa_s`` its time from now (eq 4).
    """

    own_vel_ned: np.ndarray
    intruder_vel_ned: np.ndarray
    rel_pos_ned: np.ndarray
    miss_ned: np.ndarray
    t_cpa_s: float
    stationary: bool = False


@dataclass(frozen=True, kw_only=True)
class Limits:
    """What the rule table needs to know about the vehicle and the safety volume."""

    radius_m: float  # RS
    vertical_extent_m: float  # RS for a sphere, the half-height for a cylinder
    own_alt_m: float
    min_alt_m: float
    max_alt_m: float
    min_speed_mps: float
    max_speed_mps: float


def encounter(
    own_pos_ned: ArrayLike, own_vel_ned: ArrayLike, pos_ned: ArrayLike, vel_ned: ArrayLike, *, stationary: bool = False
) -> Encounter:
    """Build an :class:`Encounter` from states (eqs 4-6, unmanoeuvred, t_cpa clipped at >= 0)."""
    p0 = np.asarray(own_pos_ned, float)
    v0 = np.asarray(own_vel_ned, float)
    p = np.asarray(pos_ned, float)
    v = np.asarray(vel_ned, float)
    r = p - p0
    w = v - v0
    ww = float(w @ w)
    t = max(0.0, -float(r @ w) / ww) if ww > 1e-12 else 0.0
    return Encounter(own_vel_ned=v0, intruder_vel_ned=v, rel_pos_ned=r, miss_ned=r + w * t, t_cpa_s=t, stationary=stationary)


def right_normal(vel_ned: ArrayLike) -> np.ndarray:
    """Horizontal unit vector to the right of a course (north -> east), shape (3,)."""
    v = np.asarray(vel_ned, float)
    h = math.hypot(v[0], v[1])
    if h < 1e-9:
        return np.array([0.0, 1.0, 0.0])
    return np.array([-v[1] / h, v[0] / h, 0.0])


def _course_diff_deg(a: np.ndarray, b: np.ndarray) -> float:
    ha, hb = math.hypot(a[0], a[1]), math.hypot(b[0], b[1])
    if ha < 1e-9 or hb < 1e-9:
        return 0.0
    c = (a[0] * b[0] + a[1] * b[1]) / (ha * hb)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def horizontal_side(enc: Encounter, *, crossing: bool) -> Manoeuvre:
    """LEFT or RIGHT by the side rule in the module docstring."""
    n = right_normal(enc.own_vel_ned)
    lat = float(enc.miss_ned @ n)
    if lat > SIDE_TOLERANCE_M:
        return Manoeuvre.LEFT
    if lat < -SIDE_TOLERANCE_M:
        return Manoeuvre.RIGHT
    if crossing:
        return Manoeuvre.RIGHT if float(enc.rel_pos_ned @ n) >= 0.0 else Manoeuvre.LEFT
    return Manoeuvre.RIGHT


def _vertical_room(lim: Limits, up: bool, enc: Encounter) -> bool:
    """Is there room for the altitude change eq 10 would ask for, in this sense? Moving away
    from the intruder's altitude at the CPA needs ``extent - |miss_up|``, towards it (crossing)
    ``extent + |miss_up|``."""
    miss_up = float(-enc.miss_ned[2])
    away = (up and miss_up <= 0.0) or (not up and miss_up >= 0.0)
    need = max(lim.vertical_extent_m - abs(miss_up), 1.0) if away else lim.vertical_extent_m + abs(miss_up)
    if up:
        return lim.own_alt_m + need <= lim.max_alt_m
    return lim.own_alt_m - need >= lim.min_alt_m


def _vertical(lim: Limits, enc: Encounter, preferred_up: bool) -> Manoeuvre | None:
    for up in (preferred_up, not preferred_up):
        if _vertical_room(lim, up, enc):
            return Manoeuvre.UP if up else Manoeuvre.DOWN
    return None


def _speed_resolves(enc: Encounter, speed_mps: float, radius_m: float) -> bool:
    """Does flying our course at ``speed_mps`` give a horizontal CPA miss of at least RS?"""
    v0 = enc.own_vel_ned
    h = math.hypot(v0[0], v0[1])
    if h < 1e-9:
        return False
    v_new = np.array([v0[0] / h * speed_mps, v0[1] / h * speed_mps, v0[2]])
    w = (enc.intruder_vel_ned - v_new)[:2]
    r = enc.rel_pos_ned[:2]
    ww = float(w @ w)
    t = max(0.0, -float(r @ w) / ww) if ww > 1e-12 else 0.0
    return float(np.hypot(*(r + w * t))) >= radius_m


def choose_manoeuvre(enc: Encounter, lim: Limits) -> RuleDecision:
    """Apply rules c, b, f, e, a, d (first match wins) to one threat."""
    miss = enc.miss_ned
    miss_up = -float(miss[2])
    miss_h = math.hypot(miss[0], miss[1])
    rel_up_now = -float(enc.rel_pos_ned[2])
    vi = enc.intruder_vel_ned
    v_up_i = -float(vi[2])
    moving = float(np.linalg.norm(vi)) >= MOVING_MPS and not enc.stationary
    level = abs(v_up_i) <= LEVEL_RATE_MPS or not moving
    course_diff = _course_diff_deg(enc.own_vel_ned, vi) if moving else 0.0
    own_gs = math.hypot(enc.own_vel_ned[0], enc.own_vel_ned[1])
    int_gs = math.hypot(vi[0], vi[1])
    crossing = moving and CROSSING_MIN_DEG <= course_diff <= HEAD_ON_DEG

    def turn(rule: Rule, reason: str) -> RuleDecision:
        return RuleDecision(rule=rule, manoeuvre=horizontal_side(enc, crossing=crossing), reason=reason)

    if not level:
        crosses = rel_up_now * miss_up <= 0.0
        if crosses:  # c) intruder crossing our altitude
            m = _vertical(lim, enc, preferred_up=v_up_i < 0)
            if m is not None:
                return RuleDecision(rule=Rule.C, manoeuvre=m, reason="intruder crosses our altitude: climb/descend opposite to it")
            return turn(Rule.C, "intruder crosses our altitude, no altitude room: change direction")
        # b) intruder climbing/descending
        if own_gs > lim.min_speed_mps + 0.5:
            return RuleDecision(rule=Rule.B, manoeuvre=Manoeuvre.SLOWER, reason="intruder climbing/descending: reduce speed")
        m = _vertical(lim, enc, preferred_up=miss_up < 0)
        if m is not None:
            return RuleDecision(rule=Rule.B, manoeuvre=m, reason="intruder climbing/descending, at minimum speed: altitude away")
        return turn(Rule.B, "intruder climbing/descending, no speed or altitude room: change direction")
    # f) vertical separation minimum
    if abs(miss_up) / lim.vertical_extent_m > miss_h / lim.radius_m:
        m = _vertical(lim, enc, preferred_up=miss_up < 0)  # intruder below at CPA -> go up
        if m is not None:
            return RuleDecision(rule=Rule.F, manoeuvre=m, reason="vertical miss dominates: change altitude away")
        return turn(Rule.F, "vertical miss dominates but no altitude room: change direction")
    # e) faster aircraft or head-on
    if moving and (course_diff > HEAD_ON_DEG or int_gs > FASTER_FACTOR * own_gs):
        return turn(Rule.E, "head-on" if course_diff > HEAD_ON_DEG else "faster intruder")
    # a) horizontal separation minimum: a crossing, level, moving intruder
    if crossing:
        if own_gs > lim.min_speed_mps + 0.5 and _speed_resolves(enc, lim.min_speed_mps, lim.radius_m):
            return RuleDecision(rule=Rule.A, manoeuvre=Manoeuvre.SLOWER, reason="crossing: slowing down restores horizontal separation")
        if own_gs < lim.max_speed_mps - 0.5 and _speed_resolves(enc, lim.max_speed_mps, lim.radius_m):
            return RuleDecision(rule=Rule.A, manoeuvre=Manoeuvre.FASTER, reason="crossing: speeding up restores horizontal separation")
        return turn(Rule.A, "crossing: no speed within limits is enough, change direction")
    # d) intruder in level (stationary obstacles, slower traffic on our course)
    return turn(Rule.D, "level intruder or obstacle: change direction")


__all__ = [
    "Encounter",
    "Limits",
    "Rule",
    "RuleDecision",
    "choose_manoeuvre",
    "encounter",
    "horizontal_side",
    "right_normal",
]
