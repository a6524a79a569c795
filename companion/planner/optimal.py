"""Strategy ``optimal`` (the default): multi-threat candidate search with a committed plan.

Frame: the operator's route as ``(s, y, h)`` -- along-route distance, lateral offset (right
positive) and height above the route's altitude (:class:`RouteFrame`). The ownship is at
``(s0, y0, h0)``. ``H`` is ``safety.lookahead_s``; ``H2 = ENCOUNTER_HORIZON_FACTOR * H`` the
encounter horizon.

**Trigger.** The *nominal* trajectory is "rejoin the route now" (straight back onto the route
at a 50-degree intercept, then the route, at cruise speed). It is checked in time against every
(pre-filtered) track with the volume inflated by ``sigma_factor * sigma + margin_m``: an entry
within ``H`` is a threat (reported). With no plan active, a manoeuvre starts only when the
nominal trajectory also enters the smaller *alert volume* within ``H``, inflated by
``sigma_factor * sigma + planner.alert_margin_m`` (default 0: the route is what the vehicle
flies, so the trigger needs the tracks' uncertainty but no path-following allowance; a radar
track with fewer than three reports, whose velocity rests on two positions, gets ``margin_m``
instead). A
predicted pass between the two is a traffic advisory without a manoeuvre, which is most of what
the nuisance rate counted. For moving ADS-B traffic judged by the main volume the alert must
also come within ``planner.manoeuvre_within_s`` (25 s) rather than ``H``: an advisory first, a
manoeuvre between the corrective (35 s) and warning (20 s) levels, by when a turning or climbing
intruder has shown it (radar tracks, obstacles and crewed traffic under ``safety.crewed_volume``
keep ``H``; a vehicle that needs longer to get out of the way sideways, plus
``planner.manoeuvre_reaction_s``, manoeuvres that much earlier), and its alert volume counts the
uncertainty grown since its last report for at most ``planner.alert_coast_cap_s`` (1 s, the
report interval) until it is stale: a missed report alone starts no manoeuvre
(``TrackSet.sigma_report_m``). No entry, or no plan and no alert: action ``none``. Plans, and
keeping and restoring them, use ``margin_m`` throughout.

**Candidates** (all in one vectorised check, ``(K candidates, S segments, N tracks)``):

- *offset targets* ``(y, h)``: ``y`` in ``{0, y0, +-f RS}`` for ``f`` in
  ``planner.lateral_offsets_m``, ``h`` in ``{0, h0, +-f E}`` for ``f`` in
  ``planner.altitude_offsets_extent`` (``E`` the volume's vertical extent), plus the offsets the
  active plan is flying to (so that "the same detour, held longer" is a candidate: a plan is
  extended rather than flipped), all combinations, those outside the altitude floor/ceiling
  dropped; plus speed changes ``planner.speed_factors`` on the route and combined with the
  smallest offsets on either side;
- each held until one of three ends: just past the last conflict, three RS further, or the end
  of the look-ahead (no rejoin inside the window; small penalty);
- *gap search* (second stage, only if no first-stage candidate resolves the threats and keeps
  every remembered side; :mod:`gap_search`, ``planner.gap_search_half_width_m``): the shortest
  path through a lattice of the predicted free space, per altitude layer and inflation --
  detours the offsets cannot express (a gap far to the side, staggered gaps);
- *chains* (third stage, only when the gap search has nothing to offer: disabled, or no way
  through at any inflation): lateral ``y1 -> y2`` and "climb, then sidestep", switching at
  a third, a half or two thirds of the look-ahead distance -- detours that thread a gap;
- *heading escapes* (only when nothing so far is clear and a threat moves;
  ``planner.escape_turns_deg``): turns away from the course, held, then a rejoin;
- *climbing gap search* (last, only when still nothing is clear; ``planner.gap_search_climb``):
  the gap search over evenly spaced height levels, a path changing level within the climb and
  descent gradients -- under one obstacle and over the next, which no single layer passes.

Each candidate becomes knots ``entry (s0 + lead, y, h) -> hold end -> rejoin (s + lead, 0, 0)``
where ``lead`` respects the turn (the eq 9 sidestep length for eq 7's radius, and at most a
50-degree intercept, 75 for a multirotor) and the climb/descent rate (with 20% spare). The knots and the following
route waypoints become flyable segments (:mod:`trajectory`: arcs and fillets of the turn radius,
rate-limited altitude) and are checked against every track in time over ``H2``
(:mod:`clearance`).

**Choice.** A candidate is *clear* when nothing enters the inflated volume within ``H`` (the
hard requirement, as before). Clear candidates are ranked in preference tiers, and the
cheapest of the first non-empty tier wins:

1. it *resolves* the threats: no track in conflict on the nominal trajectory enters the volume
   within ``H2`` (a detour that only pushes the conflict past the look-ahead -- the rest of a
   head-on, or a slow approach -- would be re-planned as the window slides);
2. it keeps every remembered pass side (below);
3. it *clears the static field*: no stationary track enters the volume within ``H2`` either
   (in an obstacle field the cheapest detour around one obstacle often rejoins the route into
   the next, past the look-ahead; it would be kept until that obstacle came within ``H`` and then
   re-planned, one more mission upload each time);
4. it *lasts*: clear, within ``H + planner.commit_guard_fraction * H``, of the volume inflated by the
   *commit margin* ``planner.commit_extra_m + planner.commit_growth_mps * t`` on top of the plain inflation
   (``t`` the time of the closest approach: prediction error grows with time, e.g. a radar
   track's velocity wobbles by 1-2 m/s). Plans are made with this spare margin and kept while
   clear with the plain one, so path-following error and track noise do not re-plan them.

in the order (1, 2, 3, 4), (1, 2, 3), (1, 2, 4), (1, 2), (1, 3, 4), ..., (4), none of them (the
criteria as the bits of a binary count down). When crewed traffic (``planner.rules_of_air``,
:mod:`rules_of_air`) is among the threats, a criterion *complies* (passes every crewed threat on
the side the rules of the air prefer and does not climb or descend across its level) sits
between 2 and 3: (1, 2, c, 3, 4), (1, 2, c, 3), ... -- a preference among equally safe
candidates; without crewed threats the order above is unchanged. The gap search (second stage)
runs when no first-stage candidate meets 1, 2 and 3.

Per-class volumes (``safety.crewed_volume``): when enabled, every check above keeps each crewed
track out of the union of the well-clear cylinder and the main volume, and every other track
out of the main volume (:func:`clearance.check_classes`, :attr:`TrackArrays.volume_class`); the
gap search blocks a crewed track's cells with both volumes, and against a crewed threat the
fixed family gets offsets sized by the cylinder (:data:`CREWED_MULTIPLES`). Without crewed
tracks in view the decisions are those of the main volume alone.

Cost (metres) =
extra path length + altitude change (climb and return) + time lost to a slower speed (times
cruise speed) + ``side_change_penalty * look-ahead distance`` when its side of the route is
opposite the side already committed to + ``RS`` when it does not rejoin inside the window + up to
``FUTURE_PENALTY_RS * RS`` when it enters the volume of any track between ``H`` and ``H2``, the
more the sooner (the next obstacle of a field). None clear, and a threat moving (at least
``ESCAPE_MIN_SPEED_MPS``): one more stage of *heading escapes* (:meth:`OptimalPlanner._escape_candidates`:
turns of ``planner.escape_turns_deg`` away from the current course, held ``planner.escape_hold_s``,
then back onto the route), because every other candidate steers to points ahead on the route,
which against a late turn towards us can all lie towards the threat. Still none clear: best
effort, the candidate maximising the minimum predicted margin (distance minus inflated radius)
within ``H``, sides aside, ``feasible=False`` and level WARNING.

**Side rule** (:mod:`sides`). Every committed plan records on which side (lateral; above or
below) it passes each of its most imminent threats (``planner.max_side_tracks``), for the whole
encounter: until that threat is behind, diverging and clear of the volume, or gone -- a restore
does not end it. A candidate passing a remembered threat on the opposite side is only taken when
no clear candidate keeps every remembered side (the old side became infeasible: walled off, or
only deferring the conflict); ``counters["side_reversals"]`` counts those.

**Keep, replace, restore.** While a plan is active its remaining waypoints are re-checked every
cycle (plain margin, within ``H``, at the speed actually in force). Clear -> ``keep``: a clear
plan is never replaced, not for a cheaper one and not for float noise. Not clear -> re-plan
from the current position (the tiers above; the active plan's own offsets are candidates, so
the plan is extended rather than flipped); the result replaces the plan only if it differs,
and a best effort replaces a blocked plan only when it improves the predicted margin by
``BEST_EFFORT_GAIN_M``. The danger has passed -> ``restore``: every track the plan was made for
is diverging and beyond the volume, and the nominal "rejoin now" lasts (as in tier 3; plain
clear suffices once the plan has been flown to its end), continuously for
``planner.clear_margin_s``. If the detour becomes blocked while "rejoin now" lasts and keeps
every remembered side, the route is handed back at once; otherwise the blocked detour is
re-planned.

**Cost control.** Tracks that cannot come within reach of anywhere the ownship can be within
``H2`` are dropped by a bounding test (:func:`common.prefilter`); the clearance check itself
only solves exactly the ``(k, s, n)`` triples whose bounding boxes overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from companion.config import CompanionConfig
from companion.core.detection import AlertState, SafetyVolume, closest_approach
from companion.core.model import Manoeuvre, OwnState, ThreatLevel, Waypoint
from companion.planner import AvoidancePlan, Decision, RouteContext
from companion.planner.clearance import check_classes
from companion.planner.gap_search import (
    SLACK,
    Lattice,
    TrackField,
    blocked_cells,
    build_levels,
    forward_costs,
    forward_costs_levels,
    level_steps,
    path_ends,
    path_ends_levels,
    shorten,
    shorten_levels,
    trace_levels,
    trace_rows,
)
from companion.planner.common import (
    MAX_TAIL_WAYPOINTS,
    TrackArrays,
    first_leg_figures,
    own_course,
    path_vertices,
    prefilter,
    remaining_waypoints,
    same_plan,
    segments_for,
    threat_report,
)
from companion.planner.route import RouteFrame, waypoints_ned
from companion.planner.rules_of_air import MIN_TRACK_SPEED_MPS, Encounter, classify, complies, crewed_mask, is_crewed
from companion.planner.sides import SideMemory, pass_sides
from companion.planner.trajectory import Segments, VehicleLimits, build_segments, sideways_escape_s, sidestep

MAX_INTERCEPT_RAD = math.radians(50.0)  # steepest planned crossing angle onto an offset line
MAX_INTERCEPT_MULTIROTOR_RAD = math.radians(75.0)  # a multirotor can fly (almost) sideways
CLIMB_SPARE = 0.8  # plan climbs/descents at this fraction of the rate limit
NO_REJOIN_PENALTY_RS = 1.0  # cost (in RS) of a candidate that does not rejoin inside the window
ALT_WEIGHT = 1.0  # cost per metre of altitude change (each way)
OFFSET_EPS_M = 1.0
ENCOUNTER_HORIZON_FACTOR = 2.0  # candidates are checked over this many look-aheads
BOUND_SAMPLES = 30  # samples over the horizon of the clear-by-bound test (_surely_clear)
BOUND_ROUNDING_M = 1.0  # the bound's allowance for rounding (m)
# The commit margin (planner.commit_extra_m, commit_growth_mps, commit_guard_fraction) and the side
# memory bound (planner.max_side_tracks) are config keys.
FUTURE_PENALTY_RS = 2.0  # cost (in RS) of a conflict just past the look-ahead (tapering to 0 at H2)
#: A threat this fast (horizontal, m/s) counts as moving for the heading escapes (the rules of the
#: air's "hardly moves" speed: a radar obstacle's noise gives it less).
ESCAPE_MIN_SPEED_MPS = MIN_TRACK_SPEED_MPS
BEST_EFFORT_GAIN_M = 10.0  # a best effort replaces a blocked plan only if its margin is this much better
SIDE_MIN_FRACTION = 0.5  # a pass-side component counts from this fraction of the volume's extent
# The gap search's lattice (planner.gap_search_half_width_m sets its width; see gap_search.py)
GAP_DS_M = 50.0  # column spacing along the route
GAP_DY_M = 25.0  # row spacing across it
GAP_MAX_STEP = 3  # rows per column: crossings up to atan(3 * 25 / 50) = 56 degrees
GAP_BUFFER_M = 0.5 * GAP_DY_M  # half a row
GAP_ALT_SPARE_M = 5.0  # the floor and ceiling layers sit this far inside the altitude limits
GAP_VELOCITY_BASE_S = 10.0  # a track's route-frame velocity: its positions now and this much later
GAP_MIN_LEVEL_M = 5.0  # the climbing search's levels are at least this far apart ...
GAP_MAX_LEVELS_EACH_WAY = 20  # ... and at most this many above and below the ownship's height
# Against a crewed threat (safety.crewed_volume) the fixed family also gets this many of the
# smallest multiples above 1 of planner.lateral_offsets_rs (altitude_offsets_extent) times the
# crewed volume's radius (half-height), on the axes where it is larger than the main volume: a pass
# at 1x its extent never clears it with the margins, and the larger multiples are kilometres off
# the route (the gap search covers what lies between)
CREWED_MULTIPLES = 2


def _crewed_multiples(mults: tuple[float, ...]) -> list[float]:
    """The offset multiples used against a crewed threat (see :data:`CREWED_MULTIPLES`)."""
    return sorted(f for f in mults if f > 1.0)[:CREWED_MULTIPLES]


class _Cand(NamedTuple):
    """One candidate in route coordinates: knots (s, y, h, speed or None) after the ownship.
    (Immutable; a named tuple because hundreds are made per cycle, and a frozen dataclass's
    constructor cost more than the rest of building one.)"""

    knots: tuple[tuple[float, float, float, float | None], ...]
    side: int  # side of the route of the first offset: -1 left, +1 right, 0 none
    kind: Manoeuvre
    rejoins: bool
    base_cost: float  # metres


@dataclass(frozen=True, kw_only=True)
class _Choice:
    """The search result: the candidate, its waypoints and what the check said about it.
    ``lateral_m``/``vertical_m``: its pass sides against the side tracks (see :mod:`sides`)."""

    cand: _Cand
    wps: tuple[Waypoint, ...]
    rejoin: int
    min_sep_m: float
    min_margin_m: float
    feasible: bool
    reverses: bool
    lateral_m: NDArray[np.float64]
    vertical_m: NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class _CrewedThreats:
    """The crewed tracks among the threats of one re-plan: ``idx`` (m,) indices into the
    :class:`TrackArrays`, ``encounters`` (m,) their classes (:mod:`rules_of_air`)."""

    idx: NDArray[np.int64]
    encounters: list[Encounter]


class _Stage(NamedTuple):
    """One search stage (first: single offsets; second: chains) as checked: its ``K``
    candidates, their waypoints (``batch``), segments and clearance, ``cost`` (K,) metres, and
    the (K,) masks and (K, n) pass sides the preference tiers are built from."""

    cands: list[_Cand]
    batch: "_KnotBatch"
    clr: object  # clearance.Clearance
    cost: NDArray[np.float64]
    clear: NDArray[np.bool_]  # nothing enters the inflated volume within H
    reverses: NDArray[np.bool_]  # passes a remembered threat on the opposite side
    lateral: NDArray[np.float64]  # (K, n) pass sides against the side tracks (see sides.py)
    vertical: NDArray[np.float64]
    lasting: NDArray[np.bool_]  # clear with the commit margin past the guard
    segs: object  # trajectory.Segments
    resolves: NDArray[np.bool_]  # no threat enters the volume within H2
    complying: NDArray[np.bool_]  # passes every crewed threat as the rules of the air prefer
    static_clear: NDArray[np.bool_]  # no stationary track enters the volume within H2


class _KnotBatch:
    """Knot sequences ``(s, y, h, speed)`` (route frame: metres, m/s or None) of ``K``
    candidates, converted to the local frame in one vectorised pass.

    ``ned`` (T, 3) and ``alt`` (T,): every knot of every candidate (NED metres; altitude up, the
    route's altitude at ``s`` plus ``h``), candidate ``k``'s at ``ned[start[k] : start[k] +
    count[k]]``; ``rejoin`` (K,): the route index each rejoins at (0 without knots). The
    arithmetic is the scalar per-knot conversion's, element for element, so the waypoints are
    bit-identical to it."""

    def __init__(self, frame: RouteFrame, knots: list[tuple[tuple[float, float, float, float | None], ...]]) -> None:
        count = [len(kn) for kn in knots]
        self.count = count
        self.start = np.concatenate(([0], np.cumsum(count[:-1], dtype=np.int64))).astype(np.int64) if knots else np.zeros(0, np.int64)
        flat = [kn for seq in knots for kn in seq]
        self.speed = [kn[3] for kn in flat]
        self.rejoin = np.zeros(len(knots), np.int64)
        if flat:
            syh = np.array([kn[:3] for kn in flat], dtype=float)  # (T, 3): s, y, h
            s = syh[:, 0]
            self.alt = frame.alt_at(s) + syh[:, 2]
            self.ned = frame.to_ned(s, syh[:, 1], self.alt)
            has = np.asarray(count) > 0
            s_last = s[(self.start + np.asarray(count) - 1)[has]]
            self.rejoin[has] = frame.first_route_indices_after(s_last)
        else:
            self.alt = np.zeros(0)
            self.ned = np.zeros((0, 3))

    def waypoints(self, k: int) -> tuple[Waypoint, ...]:
        """Candidate ``k``'s knots as waypoints."""
        lo = int(self.start[k])
        return tuple(
            Waypoint(north_m=float(self.ned[i, 0]), east_m=float(self.ned[i, 1]), alt_m=float(self.alt[i]), speed_mps=self.speed[i])
            for i in range(lo, lo + self.count[k])
        )

    def paths(self, route: RouteContext, speed_mps: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Vertices (K, M, 3) NED and leg speeds (K, M) of "fly candidate k's knots, then the
        route from its rejoin index" for every candidate, padded to a common M by repeating the
        last vertex: what :func:`common.path_vertices` and :func:`common.segments_for` build from
        the waypoint objects, without making them (the same values, gathered; a waypoint's
        speed holds until the next one that sets a speed, ``speed_mps`` before the first)."""
        wps = route.waypoints
        K = len(self.count)
        T = self.ned.shape[0]
        count = np.asarray(self.count, dtype=np.int64)
        n_tail = np.clip(np.minimum(self.rejoin + MAX_TAIL_WAYPOINTS, len(wps)) - self.rejoin, 0, None)
        length = count + n_tail
        if K == 0 or not (length > 0).all():
            return self._paths_slow(route, speed_mps)
        table = np.concatenate([self.ned, waypoints_ned(wps) if wps else np.zeros((0, 3))], axis=0)
        # speeds of the table rows, NaN where a waypoint keeps the speed in force
        table_spd = np.array([np.nan if v is None else v for v in self.speed] + [np.nan if w.speed_mps is None else w.speed_mps for w in wps])
        M = int(length.max())
        jj = np.minimum(np.arange(M)[None, :], (length - 1)[:, None])  # (K, M): padding repeats the last
        idx = np.where(jj < count[:, None], self.start[:, None] + jj, T + self.rejoin[:, None] + (jj - count[:, None]))
        raw = table_spd[idx]
        # carry each set speed forward (the first ones keep speed_mps)
        last = np.maximum.accumulate(np.where(np.isnan(raw), -1, np.arange(M)[None, :]), axis=1)
        spd = np.where(last >= 0, np.take_along_axis(raw, np.maximum(last, 0), axis=1), speed_mps)
        return table[idx], spd

    def _paths_slow(self, route: RouteContext, speed_mps: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`paths` one candidate at a time, for the cases the vectorised one leaves out
        (no candidates; a candidate with nothing to fly, which then holds the leg start)."""
        wps = route.waypoints
        T = self.ned.shape[0]
        table = np.concatenate([self.ned, waypoints_ned(list(wps) + [route.leg_start])], axis=0)
        leg_start_row = T + len(wps)
        tail_spd = [w.speed_mps for w in wps]
        rows: list[list[int]] = []
        speeds: list[list[float]] = []
        for k in range(len(self.count)):
            lo = int(self.start[k])
            rej = int(self.rejoin[k])
            tail = range(rej, min(rej + MAX_TAIL_WAYPOINTS, len(wps)))
            idx = list(range(lo, lo + self.count[k])) + [T + i for i in tail]
            spds = self.speed[lo : lo + self.count[k]] + [tail_spd[i] for i in tail]
            if not idx:  # nothing to fly: the leg start, as path_vertices
                idx, spds = [leg_start_row], [route.leg_start.speed_mps]
            sp: list[float] = []
            cur = speed_mps
            for w_spd in spds:
                if w_spd is not None:
                    cur = w_spd
                sp.append(cur)
            rows.append(idx)
            speeds.append(sp)
        if not rows:
            return np.zeros((0, 1, 3)), np.zeros((0, 1))
        M = max(len(r) for r in rows)
        for r, sp in zip(rows, speeds):
            r.extend([r[-1]] * (M - len(r)))
            sp.extend([sp[-1]] * (M - len(sp)))
        return table[np.array(rows)], np.array(speeds, dtype=float)


def manoeuvre_times(cfg: CompanionConfig) -> tuple[float, float | None]:
    """``(escape_s, within_s)``: the seconds this vehicle needs to be the main volume's horizontal
    extent plus ``planner.margin_m`` beside its track (a bank-limited quarter turn, then straight
    at cruise speed: :func:`~companion.planner.trajectory.sideways_escape_s`) plus
    ``planner.manoeuvre_reaction_s``; and the trigger time for moving ADS-B traffic,
    ``planner.manoeuvre_within_s`` raised to ``escape_s`` (None: the whole look-ahead)."""
    volume = SafetyVolume.from_config(cfg.safety)
    limits = VehicleLimits.from_config(cfg.vehicle)
    escape_s = sideways_escape_s(volume.horizontal_extent_m + cfg.planner.margin_m,
                                 limits.turn_radius_m(limits.cruise_speed_mps),
                                 limits.cruise_speed_mps) + cfg.planner.manoeuvre_reaction_s
    within = cfg.planner.manoeuvre_within_s
    return escape_s, None if within is None else max(within, escape_s)


class OptimalPlanner:
    """Multi-threat planner (see the module docstring).

    ``counters`` (for tests and reports): ``plans`` (avoid decisions), ``replans`` (of those,
    replacing an active plan), ``side_reversals`` (remembered sides a committed plan reversed,
    only when no side-keeping plan was clear), ``best_effort_kept`` (a blocked plan kept because
    the best effort was not better), ``gap_searches``, ``escapes`` and ``climb_searches``
    (searches that added the gap search's, the heading escapes' or the climbing gap search's
    stage)."""

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.volume = SafetyVolume.from_config(cfg.safety)
        # per-class volumes (clearance.check_classes): class 0 the main volume, class 1 the
        # well-clear volume of crewed traffic when safety.crewed_volume is enabled, which a
        # crewed track is kept out of as well as the main volume (the union)
        self.crewed_volume = SafetyVolume.crewed_from_config(cfg.safety)
        self.volumes = (self.volume,) if self.crewed_volume is None else (self.volume, self.crewed_volume)
        # per volume: extents (m) and shape, for the gap search's blocked cells
        self._vol_h_m = np.array([vol.horizontal_extent_m for vol in self.volumes])
        self._vol_v_m = np.array([vol.vertical_extent_m for vol in self.volumes])
        self._vol_sphere = np.array([vol.kind == "sphere" for vol in self.volumes])
        # per class (index: TrackArrays.volume_class), the union with the main volume: how far it
        # reaches horizontally, and its bounding radius (m)
        self._class_h_m = np.maximum(self._vol_h_m, self.volume.horizontal_extent_m)
        self._class_bound_m = np.maximum([vol.bounding_radius_m for vol in self.volumes], self.volume.bounding_radius_m)
        self.limits = VehicleLimits.from_config(cfg.vehicle)
        self.alerts = AlertState()
        self.plan: AvoidancePlan | None = None
        self.plan_next = 0  # index of the next plan waypoint not yet reached
        self.plan_tracks: tuple[int, ...] = ()
        self.side = 0
        self.clear_since: float | None = None
        self.sides = SideMemory(
            SIDE_MIN_FRACTION * self.volume.horizontal_extent_m, SIDE_MIN_FRACTION * self.volume.vertical_extent_m
        )
        self.commit_extra_m = min(cfg.planner.commit_extra_m, *(e for vol in self.volumes
                                                                 for e in (vol.horizontal_extent_m, vol.vertical_extent_m)))
        self.commit_guard_s = cfg.planner.commit_guard_fraction * cfg.safety.lookahead_s
        self.escape_s, self.manoeuvre_within_s = manoeuvre_times(cfg)
        self._max_intercept_rad = MAX_INTERCEPT_MULTIROTOR_RAD if cfg.vehicle.type == "multirotor" else MAX_INTERCEPT_RAD
        # rules of the air: the encounter class of each crewed threat (key as in SideMemory),
        # fixed when first classified and kept for the encounter (as the pass sides are): our
        # own avoidance turn would otherwise re-classify it (after turning right away from a
        # head-on, the intruder converges from our left)
        self.encounters: dict[int, Encounter] = {}
        self._frame: tuple[RouteContext, RouteFrame] | None = None  # the last route's frame (_frame_of)
        self.counters = {"plans": 0, "replans": 0, "side_reversals": 0, "best_effort_kept": 0, "gap_searches": 0,
                         "escapes": 0, "climb_searches": 0, "bound_clear": 0, "segment_clear": 0}
        self.last_candidates = 0  # how many candidates the last search checked (for benchmarks)
        self._v_force = self.limits.cruise_speed_mps  # speed the vehicle holds (m/s)
        self._plan_base_speed = self.limits.cruise_speed_mps  # speed in force when the plan was made
        self._plan_origin = (0.0, 0.0)  # where the plan was made (start of the leg to waypoint 0)

    # ---------------------------------------------------------------- helpers
    @property
    def horizon_s(self) -> float:
        return self.cfg.safety.lookahead_s

    @property
    def encounter_horizon_s(self) -> float:
        return ENCOUNTER_HORIZON_FACTOR * self.cfg.safety.lookahead_s

    def _clearance(self, segs: Segments, ta: TrackArrays, inflate_m: NDArray[np.float64], **kw):  # noqa: ANN003, ANN202
        """:func:`clearance.check_classes` of ``segs`` against ``ta``, each track against its
        class's volume (keywords as :func:`clearance.check`)."""
        return check_classes(segs, ta.pos, ta.vel, self.volumes, ta.volume_class if len(self.volumes) > 1 else None,
                             inflate_m, **kw)

    def _lead(self, dy: float, dh: float, v: float) -> float:
        r = self.limits.turn_radius_m(v)
        lead = 0.0
        if abs(dy) > OFFSET_EPS_M:
            lead = max(sidestep(abs(dy), r, v).along_m, abs(dy) / math.tan(self._max_intercept_rad))
        if abs(dh) > OFFSET_EPS_M:
            rate = (self.limits.max_climb_mps if dh > 0 else self.limits.max_descent_mps) * CLIMB_SPARE
            lead = max(lead, abs(dh) / rate * v)
        return lead

    def _knots_to_wps(self, frame: RouteFrame, knots) -> tuple[Waypoint, ...]:  # noqa: ANN001
        """Waypoints of one knot sequence ``(s, y, h, speed)`` (route frame, metres, m/s)."""
        if not knots:
            return ()
        return _KnotBatch(frame, [tuple(knots)]).waypoints(0)

    def _nominal_knots(self, s0: float, y0: float, h0: float, v: float, length_m: float) -> tuple:
        """"Back onto the route now": one knot on the route a turn's lead ahead, or none (straight
        to the next route waypoint) when already on the route, or when that knot would lie past
        the route's end (``length_m``): the vehicle then heads for the last waypoint directly,
        whatever the angle, and that is the trajectory to check."""
        if abs(y0) <= self.limits.acceptance_radius_m and abs(h0) <= 10.0:
            return ()
        s_in = s0 + self._lead(y0, h0, v)
        if s_in >= length_m:
            return ()
        return ((s_in, 0.0, 0.0, None),)

    def _kind(self, knots, y0: float, h0: float, speed: float | None, rs: float, ext: float) -> Manoeuvre:  # noqa: ANN001
        """The manoeuvre a plan is reported as: a speed change, else the side of the route (or the
        altitude sense) of its largest excursion, normalised by RS and E (``rs``, ``ext``: the
        volume's horizontal and vertical extents, metres). A plan that only returns to the route
        is named by the direction of that move."""
        cruise = self.limits.cruise_speed_mps
        if speed is not None and abs(speed - cruise) > 0.5:
            return Manoeuvre.FASTER if speed > cruise else Manoeuvre.SLOWER
        y_big = max((k[1] for k in knots), key=abs, default=0.0)
        h_big = max((k[2] for k in knots), key=abs, default=0.0)
        if abs(h_big) / ext >= abs(y_big) / rs and abs(h_big) > OFFSET_EPS_M:
            return Manoeuvre.UP if h_big > 0 else Manoeuvre.DOWN
        if abs(y_big) > OFFSET_EPS_M:
            return Manoeuvre.RIGHT if y_big > 0 else Manoeuvre.LEFT
        if abs(h0) / ext >= abs(y0) / rs and abs(h0) > OFFSET_EPS_M:
            return Manoeuvre.DOWN if h0 > 0 else Manoeuvre.UP
        return Manoeuvre.LEFT if y0 > 0 else Manoeuvre.RIGHT

    def _escape_candidates(self, own: OwnState, route: RouteContext, frame: RouteFrame, s0: float, y0: float, h0: float,
                           v: float) -> list[_Cand]:
        """Heading escapes: from the ownship, a turn of each of ``planner.escape_turns_deg``
        either side of its current course (:func:`common.own_course`), held for
        each of ``planner.escape_hold_s`` seconds at ``v`` to an escape point, level or with the
        first altitude offset either way, then back onto the route with the usual lead. The
        escape point is a knot like any other (route frame ``(s, y)`` by projection), so the
        candidate is flown and checked exactly as its waypoints say; it may lie behind the
        ownship along the route. Cost: the extra distance flown (metres), plus ALT_WEIGHT per
        metre of height, as for the family."""
        pc = self.cfg.planner
        rs = self.volume.horizontal_extent_m
        ext = self.volume.vertical_extent_m
        D = v * self.horizon_s
        c, _ = own_course(own, route, self.limits)
        course = math.atan2(float(c[1]), float(c[0]))
        dh_opts = [0.0]
        if pc.altitude_offsets_extent:
            step = min(pc.altitude_offsets_extent) * ext
            dh_opts += [step, -step]
        out: list[_Cand] = []
        for turn in pc.escape_turns_deg:
            for sgn in (1.0, -1.0):  # right (clockwise) first
                psi = course + sgn * math.radians(turn)
                for hold in pc.escape_hold_s:
                    L = v * hold
                    sE, yE = frame.project((own.pos_ned[0] + L * math.cos(psi), own.pos_ned[1] + L * math.sin(psi)))
                    for dh in dh_opts:
                        hE = h0 + dh
                        if not (self.limits.min_alt_m <= float(frame.alt_at(sE)) + hE <= self.limits.max_alt_m):
                            continue
                        back = self._lead(yE, hE, v)
                        s_rej = max(sE, s0) + back
                        if s_rej > frame.length_m - 1.0:
                            continue  # no room to come back before the route ends (as for the family)
                        knots = self._at_cruise([(sE, yE, hE, None), (s_rej, 0.0, 0.0, None)], self._v_force)
                        cost = L + math.hypot(s_rej - sE, yE) - (s_rej - s0) + ALT_WEIGHT * abs(hE - h0)
                        side = 1 if yE > OFFSET_EPS_M else (-1 if yE < -OFFSET_EPS_M else 0)
                        out.append(_Cand(tuple(knots), side, self._kind(knots, y0, h0, None, rs, ext), s_rej <= s0 + D, cost))
        return out

    def _at_cruise(self, knots: list, v_force: float) -> list:  # noqa: ANN001
        """``knots`` (route frame ``(s, y, h, speed_mps | None)``), with cruise commanded at the
        first knot when the vehicle holds another speed an earlier plan set (``v_force``, m/s) and
        that knot sets none: a candidate without a speed change flies at cruise."""
        cruise = self.limits.cruise_speed_mps
        if knots and knots[0][3] is None and abs(v_force - cruise) > 0.5:
            return [(*knots[0][:3], cruise), *knots[1:]]
        return knots

    def _plan_offsets(self, frame: RouteFrame) -> tuple[list[float], list[float]]:
        """Lateral and vertical offsets (route frame) of the active plan's remaining waypoints."""
        lat, alt = [], []
        if self.plan is None:
            return lat, alt
        for w in self.plan.waypoints[self.plan_next :]:
            s, y = frame.project(w.pos_ned)
            h = w.alt_m - float(frame.alt_at(s))
            if abs(y) > OFFSET_EPS_M:
                lat.append(round(y, 1))
            if abs(h) > OFFSET_EPS_M:
                alt.append(round(h, 1))
        return lat, alt

    # ---------------------------------------------------------------- candidates
    def _candidates(
        self,
        frame: RouteFrame,
        s0: float,
        y0: float,
        h0: float,
        v: float,
        s_conf_end: float,
        chains: bool,
        v_force: float,
        extra_lat: list[float] = (),  # type: ignore[assignment]
        extra_alt: list[float] = (),  # type: ignore[assignment]
    ) -> list[_Cand]:
        rs = self.volume.horizontal_extent_m
        ext = self.volume.vertical_extent_m
        pc = self.cfg.planner
        cruise = self.limits.cruise_speed_mps
        D = v * self.horizon_s
        s_route_end = frame.length_m
        lat = sorted({0.0, round(y0, 1), *extra_lat, *(f * rs for f in pc.lateral_offsets_m), *(-f * rs for f in pc.lateral_offsets_m)})
        alt = sorted({0.0, round(h0, 1), *extra_alt, *(f * ext for f in pc.altitude_offsets_extent), *(-f * ext for f in pc.altitude_offsets_extent)})
        speeds = sorted({min(max(f * cruise, self.limits.min_speed_mps), self.limits.max_speed_mps) for f in pc.speed_factors} - {cruise})
        ends = (s_conf_end, s_conf_end + 3.0 * rs, s0 + D)
        out: list[_Cand] = []
        # (s, h) points whose altitude must lie within the vehicle's floor and ceiling, per
        # candidate in `out`: checked in one vectorised pass at the end (a scalar np.interp per
        # point cost more than building the candidate)
        alt_checks: list[list[tuple[float, float]]] = []
        min_alt, max_alt = self.limits.min_alt_m, self.limits.max_alt_m
        # on a route at one altitude the route's altitude is that constant everywhere (np.interp
        # of constant values returns them exactly): the check is then immediate
        const_alt = frame.const_alt_m
        leads: dict[tuple[float, float, float], float] = {}  # _lead per (dy, dh, speed flown)

        def lead_of(dy: float, dh: float, spd: float | None = None) -> float:
            # a speed item takes effect when the leg to its knot starts: the entry turn into a
            # "faster" offset is flown at that speed, with its wider turn radius
            speed = v if spd is None else spd
            key = (dy, dh, speed)
            got = leads.get(key)
            if got is None:
                got = leads[key] = self._lead(dy, dh, speed)
            return got

        def add(targets: list[tuple[float, float, float | None]], s_switch: list[float], end: float, side: int) -> None:
            knots = []
            carry = None
            s, y, h = s0, y0, h0
            cost = 0.0
            spd_used = None
            checks: list[tuple[float, float]] = []
            for i, (ty, th, spd) in enumerate(targets):
                lead = lead_of(ty - y, th - h, spd)
                s_in = s + lead if i == 0 else max(s_switch[i - 1], s + 1.0) + lead
                if i > 0:
                    knots.append((max(s_switch[i - 1], s + 1.0), y, h, None))
                if const_alt is None:
                    checks.append((s_in, th))
                elif not (min_alt <= const_alt + th <= max_alt):
                    return  # outside the altitude floor/ceiling
                if lead > 1.0 or i > 0:
                    knots.append((s_in, ty, th, spd))
                elif spd is not None:
                    carry = spd
                cost += math.hypot(lead, ty - y) - lead + ALT_WEIGHT * abs(th - h)
                spd_used = spd if spd is not None else spd_used
                s, y, h = s_in, ty, th
            back = lead_of(y, h)
            s_end = min(max(end, s + 1.0), s_route_end - back)
            if s_end > s + 1.0:
                knots.append((s_end, y, h, carry))
                carry = None
            elif s_end < s - 1.0:
                return  # no room before the route ends to hold and come back
            s_rej = max(s_end, s) + back
            rejoins = s_rej <= s0 + D
            if abs(y) > OFFSET_EPS_M or abs(h) > OFFSET_EPS_M or spd_used is not None:
                knots.append((s_rej, 0.0, 0.0, cruise if spd_used is not None else None))
            cost += math.hypot(back, y) - back + ALT_WEIGHT * abs(h)
            if spd_used is not None:
                hold = max(s_rej - s0, 0.0)
                cost += max(hold / spd_used - hold / cruise, 0.0) * cruise + 0.25 * abs(hold / spd_used - hold / cruise) * cruise
            if not rejoins:
                cost += NO_REJOIN_PENALTY_RS * rs
            if carry is not None or not knots:
                return
            if spd_used is not None and not rejoins:
                return  # a speed change that only defers the conflict past the window
            kind = self._kind(knots, y0, h0, spd_used, rs, ext)
            knots = self._at_cruise(knots, v_force)
            if side < 0:
                cost += 1.0  # ties go right (rules of the air)
            out.append(_Cand(tuple(knots), side, kind, rejoins, cost))
            alt_checks.append(checks)

        def sgn(y: float) -> int:
            if abs(y) <= OFFSET_EPS_M:
                return 0
            return 1 if y > 0 else -1

        for end in ends if not chains else ():
            for y in lat:
                for h in alt:
                    if abs(y) <= OFFSET_EPS_M and abs(h) <= OFFSET_EPS_M:
                        continue
                    add([(y, h, None)], [], end, sgn(y))
            small = min(pc.lateral_offsets_m) * rs if pc.lateral_offsets_m else 0.0
            for sp in speeds:
                for y in (0.0, small, -small):
                    add([(y, 0.0, sp)], [], end, sgn(y))
        if chains:
            for frac in (1.0 / 3.0, 0.5, 2.0 / 3.0):
                sw = s0 + frac * D
                for y1 in lat:
                    for y2 in lat:
                        if abs(y1 - y2) <= OFFSET_EPS_M or abs(y1) <= OFFSET_EPS_M and abs(y0) <= OFFSET_EPS_M:
                            continue
                        add([(y1, 0.0, None), (y2, 0.0, None)], [sw], s0 + D, sgn(y1) or sgn(y2))
                for h in alt:
                    if abs(h) > OFFSET_EPS_M:  # climb over the first part, then sidestep
                        for y2 in lat:
                            add([(0.0, h, None), (y2, h, None)], [sw], s0 + D, sgn(y2))
        if not out or const_alt is not None:
            return out
        # drop the candidates with a knot outside the altitude floor/ceiling (order kept)
        n_chk = [len(c) for c in alt_checks]
        pts = np.array([p for c in alt_checks for p in c])  # (P, 2): s, h
        a = frame.alt_at(pts[:, 0]) + pts[:, 1]
        ok = (min_alt <= a) & (a <= max_alt)
        ok_c = np.logical_and.reduceat(ok, np.cumsum([0] + n_chk[:-1]))
        return [c for c, keep in zip(out, ok_c.tolist()) if keep]

    def _gap_field(self, frame: RouteFrame, ta: TrackArrays) -> tuple[TrackField, NDArray[np.int64]]:
        """The tracks in the route frame for the gap search: positions, and velocities from the
        positions now and ``GAP_VELOCITY_BASE_S`` later (so a curved route frame is followed);
        and ``rows``, the index into ``ta`` of each of the field's entries. A track of a class
        > 0 is in the field twice, with the main volume and with its class's (the union the
        clearance check keeps it out of)."""
        extra_rows = np.flatnonzero(ta.volume_class > 0)
        rows = np.concatenate([np.arange(len(ta)), extra_rows])
        vol = np.concatenate([np.zeros(len(ta), np.int64), ta.volume_class[extra_rows].astype(np.int64)])
        s_n, y_n = frame.project_many(ta.pos)
        h_n = -ta.pos[:, 2] - frame.alt_at(s_n)
        ahead = ta.pos + ta.vel * GAP_VELOCITY_BASE_S
        s_f, y_f = frame.project_many(ahead)
        h_f = -ahead[:, 2] - frame.alt_at(s_f)
        field = TrackField(
            s_m=s_n[rows], y_m=y_n[rows], h_m=h_n[rows], vs_mps=((s_f - s_n) / GAP_VELOCITY_BASE_S)[rows],
            vy_mps=((y_f - y_n) / GAP_VELOCITY_BASE_S)[rows], vh_mps=((h_f - h_n) / GAP_VELOCITY_BASE_S)[rows],
            rh_m=self._vol_h_m[vol], rv_m=self._vol_v_m[vol], sphere=self._vol_sphere[vol],
        )
        return field, rows

    def _gap_candidates(self, frame: RouteFrame, ta: TrackArrays, s0: float, y0: float, h0: float, v: float) -> list[_Cand]:
        """Candidates from the gap search (:mod:`gap_search`): the shortest lattice path through
        the predicted free space at each layer (the current height, the route's, the floor and
        the ceiling) and inflation (the commit margin: a path that also lasts; the plain margin;
        and, only when those leave no way through, for the best effort: the track uncertainty
        alone and the bare volume), shortened by line of sight and ended by a rejoin. Empty when
        disabled (``planner.gap_search_half_width_m`` 0), without tracks, or with no room left."""
        pc = self.cfg.planner
        if pc.gap_search_half_width_m <= 0 or len(ta) == 0:
            return []
        s_far = self._lattice_end(frame, s0, v)
        lo_h, hi_h = self._lattice_band(frame, s0)
        if s_far is None or lo_h > hi_h:
            return []
        layers = tuple(sorted({round(min(max(h, lo_h), hi_h), 1) for h in (h0, 0.0, lo_h, hi_h)}))
        lat = Lattice.build(
            s0_m=s0, y0_m=y0, h0_m=h0, layers_h_m=layers, s_end_m=s_far, ds_m=GAP_DS_M, dy_m=GAP_DY_M,
            half_width_m=pc.gap_search_half_width_m, climb_gradient=self.limits.max_climb_mps * CLIMB_SPARE / v,
            descent_gradient=self.limits.max_descent_mps * CLIMB_SPARE / v,
        )
        blocked = self._gap_blocked(lat, frame, ta, s0, v)
        n_layers = len(layers)
        free_all = ~blocked.reshape(blocked.shape[0] * n_layers, *blocked.shape[2:])
        ends: list[tuple[int, int, int]] = []
        for lo in (0, 2 * n_layers):  # the full margins first; the smaller ones only when they leave no way
            free = free_all[lo:lo + 2 * n_layers]
            cost_to, back = forward_costs(free, lat, y0_m=y0, max_step=GAP_MAX_STEP)
            ends = path_ends(cost_to, lat, route_length_m=frame.length_m, **self._rejoin_costs())
            if ends:
                break
        paths: dict[tuple, tuple[int, NDArray[np.int64]]] = {}
        for p, c_end, r_end in ends:
            rows = trace_rows(back[p], c_end, r_end, max_step=GAP_MAX_STEP)
            paths.setdefault((p % n_layers, rows.tobytes()), (p, rows))  # the same cells in another grid: once
        knot_lists = []
        for p, rows in paths.values():
            cols = shorten(free[p], lat, rows, y0_m=y0)
            knot_lists.append([(float(lat.s_m[c]), float(lat.y_m[rows[c]]), float(lat.h_m[p % n_layers, c]), None)
                               for c in cols])
        return self._gap_candidates_from(knot_lists, s0, y0, h0, v)

    def _lattice_end(self, frame: RouteFrame, s0: float, v: float) -> float | None:
        """Where (m along the route) a gap-search lattice from ``s0`` ends: the distance flown at
        ``v`` over the encounter horizon. None when there is no room for one (fewer than two
        columns), or at the route's end (as for the fixed family: no room to come back)."""
        s_far = s0 + v * self.encounter_horizon_s
        if s_far - s0 < 2.0 * GAP_DS_M or frame.length_m - s0 < self.volume.horizontal_extent_m:
            return None
        return s_far

    def _lattice_band(self, frame: RouteFrame, s0: float) -> tuple[float, float]:
        """The heights (m, relative to the route's height at ``s0``) a gap-search lattice may use:
        the altitude floor and ceiling, each ``GAP_ALT_SPARE_M`` inside (empty when low > high)."""
        alt0 = float(frame.alt_at(s0))
        return self.limits.min_alt_m - alt0 + GAP_ALT_SPARE_M, self.limits.max_alt_m - alt0 - GAP_ALT_SPARE_M

    def _rejoin_costs(self) -> dict[str, float]:
        """The gap searches' ``path_ends`` keywords for a path's rejoin: the steepest intercept
        (``tan_max``, lateral per metre along), the extra path per metre of offset it costs, and
        the penalty when it cannot be done before the route ends."""
        tan_max = math.tan(self._max_intercept_rad)
        return {"tan_max": tan_max, "rejoin_per_m": 1.0 / math.sin(self._max_intercept_rad) - 1.0 / tan_max,
                "late_penalty_m": NO_REJOIN_PENALTY_RS * self.volume.horizontal_extent_m}

    def _gap_candidates_from(self, knot_lists: list[list], s0: float, y0: float, h0: float, v: float) -> list[_Cand]:
        """The gap searches' paths (knots ``(s, y, h, None)`` each) as candidates
        (:meth:`_gap_candidate`), without the route itself and without duplicates."""
        out: list[_Cand] = []
        seen: set[tuple] = set()
        for knots in knot_lists:
            if all(abs(k[1]) <= 0.5 * GAP_DY_M and abs(k[2]) <= GAP_ALT_SPARE_M for k in knots):
                continue  # the route itself, within a cell: no manoeuvre to offer
            cand = self._gap_candidate(knots, s0, y0, h0, v)
            key = tuple((round(k[0]), round(k[1]), round(k[2])) for k in cand.knots)
            if key not in seen:
                seen.add(key)
                out.append(cand)
        return out

    def _gap_blocked(self, lat: Lattice, frame: RouteFrame, ta: TrackArrays, s0: float, v: float,
                     grids: int = 4) -> NDArray[np.bool_]:
        """The gap search's blocked cells ``(grids, L, C, R)`` of ``lat``, one grid per inflation,
        the first ``grids`` of: the commit margin where the plan must last (H plus the guard, as
        the check applies it), the plain margin, the tracks' uncertainty alone, the bare volume."""
        pc = self.cfg.planner
        rs, ext = self.volume.horizontal_extent_m, self.volume.vertical_extent_m
        t_col = SLACK * (lat.s_m - s0) / v
        lasting = np.where(t_col <= self.horizon_s + self.commit_guard_s,
                           np.minimum(self.commit_extra_m + pc.commit_growth_mps * t_col, min(rs, ext)), 0.0)
        plain = ta.inflate + pc.margin_m
        inflate = np.stack([plain, plain, ta.inflate, np.zeros(len(ta))])
        extra = np.stack([lasting, *np.zeros((3, lasting.shape[0]))])
        field, rows = self._gap_field(frame, ta)
        return blocked_cells(lat, field, s0_m=s0, speed_mps=v, inflate_m=inflate[:grids, rows], extra_m=extra[:grids],
                             buffer_m=GAP_BUFFER_M)

    def _climb_candidates(self, frame: RouteFrame, ta: TrackArrays, s0: float, y0: float, h0: float, v: float) -> list[_Cand]:
        """Candidates from the climbing gap search (:mod:`gap_search`, ``planner.gap_search_climb``):
        as :meth:`_gap_candidates`, but over evenly spaced height levels between the floor and the
        ceiling, a path changing level from column to column within the climb and descent
        gradients, so that it can go under one obstacle and over the next. Asked for only when
        no other stage has a clear candidate: it costs several times the layered search."""
        pc = self.cfg.planner
        if not pc.gap_search_climb or pc.gap_search_half_width_m <= 0 or len(ta) == 0:
            return []
        s_far = self._lattice_end(frame, s0, v)
        if s_far is None:
            return []
        climb_g = self.limits.max_climb_mps * CLIMB_SPARE / v
        descent_g = self.limits.max_descent_mps * CLIMB_SPARE / v
        dz = max(min(climb_g, descent_g) * GAP_DS_M, GAP_MIN_LEVEL_M)
        floor_h, ceiling_h = self._lattice_band(frame, s0)
        lo_h = max(floor_h, h0 - GAP_MAX_LEVELS_EACH_WAY * dz)
        hi_h = min(ceiling_h, h0 + GAP_MAX_LEVELS_EACH_WAY * dz)
        up, down = level_steps(dz_m=dz, ds_m=GAP_DS_M, climb_gradient=climb_g, descent_gradient=descent_g)
        if lo_h > hi_h or up + down == 0:
            return []
        lat, l0 = build_levels(s0_m=s0, y0_m=y0, h0_m=h0, lo_h_m=lo_h, hi_h_m=hi_h, dz_m=dz, s_end_m=s_far,
                               ds_m=GAP_DS_M, dy_m=GAP_DY_M, half_width_m=pc.gap_search_half_width_m)
        if lat.h_m.shape[0] < 2:
            return []
        # the full margins only: a best effort through levels would change from cycle to cycle
        # (each one a mission transfer) where the other stages' best efforts already hold
        free = ~self._gap_blocked(lat, frame, ta, s0, v, grids=2)
        cost_to, back_r, back_l = forward_costs_levels(free, lat, y0_m=y0, level0=l0, max_step=GAP_MAX_STEP, up=up,
                                                       down=down, alt_weight=ALT_WEIGHT)
        ends = path_ends_levels(cost_to, lat, route_length_m=frame.length_m, alt_weight=ALT_WEIGHT,
                                **self._rejoin_costs())
        knot_lists = []
        for p, l_end, c_end, r_end in ends:
            levels, rows = trace_levels(back_r[p], back_l[p], c_end, l_end, r_end)
            cols = shorten_levels(free[p], lat, levels, rows, y0_m=y0, level0=l0)
            knot_lists.append([(float(lat.s_m[c]), float(lat.y_m[rows[c]]), float(lat.h_m[levels[c], c]), None)
                               for c in cols])
        return self._gap_candidates_from(knot_lists, s0, y0, h0, v)

    def _gap_candidate(self, knots: list, s0: float, y0: float, h0: float, v: float) -> _Cand:  # noqa: ANN001
        """One gap-search path's knots ``(s, y, h, None)`` as a candidate: a rejoin leg added,
        costed like the fixed family's (extra path, altitude change, no rejoin inside the
        window), sided by its first offset."""
        rs, ext = self.volume.horizontal_extent_m, self.volume.vertical_extent_m
        s_l, y_l, h_l = knots[-1][:3]
        s_rej = s_l + self._lead(y_l, h_l, v)
        if abs(y_l) > OFFSET_EPS_M or abs(h_l) > OFFSET_EPS_M:
            knots = [*knots, (s_rej, 0.0, 0.0, None)]
        cost, s, y, h = 0.0, s0, y0, h0
        for ks, ky, kh, _ in knots:
            cost += math.hypot(ks - s, ky - y) - (ks - s) + ALT_WEIGHT * abs(kh - h)
            s, y, h = ks, ky, kh
        rejoins = s_rej <= s0 + v * self.horizon_s
        if not rejoins:
            cost += NO_REJOIN_PENALTY_RS * rs
        side = next((1 if k[1] > 0 else -1 for k in knots if abs(k[1]) > OFFSET_EPS_M), 0)
        if side < 0:
            cost += 1.0  # ties go right (rules of the air)
        knots = self._at_cruise(knots, self._v_force)
        return _Cand(tuple(knots), side, self._kind(knots, y0, h0, None, rs, ext), rejoins, cost)

    # ---------------------------------------------------------------- evaluation
    def _commit_growth(self, ta: TrackArrays) -> NDArray[np.float64]:
        """(n,) m/s: the commit margin's growth per track, ``planner.commit_growth_mps`` (a
        settled track's velocity error) times how much larger a young radar track's is
        (:func:`common.young_velocity_factor`): a plan made on a pop-up's fourth report then has
        to last against 2.3 times the allowance, instead of being re-planned when its velocity
        settles."""
        return self.cfg.planner.commit_growth_mps * ta.velocity_error_factor

    def _check_segments(self, segs: Segments, ta: TrackArrays):  # noqa: ANN202
        """Check the trajectories ``segs`` (built over the encounter horizon); separation
        statistics within ``H``."""
        return self._clearance(
            segs, ta, ta.inflate + self.cfg.planner.margin_m,
            extra_m=self.commit_extra_m, extra_growth_mps=self._commit_growth(ta), margin_horizon_s=self.horizon_s,
        )

    def _evaluate(self, own: OwnState, route: RouteContext, frame: RouteFrame, ta: TrackArrays, cands: list[_Cand]):  # noqa: ANN202
        """Segments of every candidate over the encounter horizon and their clearance; the
        candidates' waypoints as a :class:`_KnotBatch` (only the chosen one is made objects)."""
        batch = _KnotBatch(frame, [c.knots for c in cands])
        verts, spd = batch.paths(route, self._v_force)
        segs = build_segments(own.pos_ned, own.vel_ned, verts, spd, self.limits, self.encounter_horizon_s)
        clr = self._clearance(
            segs, ta, ta.inflate + self.cfg.planner.margin_m,
            extra_m=self.commit_extra_m, extra_growth_mps=self._commit_growth(ta), margin_horizon_s=self.horizon_s,
        )
        return batch, segs, clr

    def _search(
        self, own: OwnState, route: RouteContext, frame: RouteFrame, ta: TrackArrays, v: float, s_conf_end: float,
        side_idx: NDArray[np.int64], threat_idx: NDArray[np.int64], crewed: _CrewedThreats | None = None,
    ) -> _Choice | None:
        """The cheapest candidate of the first non-empty preference tier (see the module
        docstring), else the best effort. ``side_idx``: indices into ``ta`` of the tracks whose
        pass sides are remembered or are to be committed; ``threat_idx``: the tracks in conflict
        on the nominal trajectory (to be cleared over the whole encounter horizon); ``crewed``:
        the crewed ones among them and their encounters (None: no rules-of-the-air tier)."""
        s0, y0 = frame.project(own.pos_ned)
        h0 = own.alt_m - float(frame.alt_at(s0))
        H, H2 = self.horizon_s, self.encounter_horizon_s
        rs = self.volume.horizontal_extent_m
        D = v * H
        pen = self.cfg.planner.side_change_penalty * D
        extra_lat, extra_alt = self._plan_offsets(frame)
        if self.crewed_volume is not None and threat_idx.size and ta.volume_class[threat_idx].any():
            # a crewed threat's well-clear volume is larger than the family's offsets were made for
            pc, cv = self.cfg.planner, self.crewed_volume
            for extra, mults, ext_c, ext in ((extra_lat, pc.lateral_offsets_rs, cv.horizontal_extent_m, rs),
                                             (extra_alt, pc.altitude_offsets_extent, cv.vertical_extent_m,
                                              self.volume.vertical_extent_m)):
                if ext_c > ext:
                    extra.extend(sg * f * ext_c for f in _crewed_multiples(mults) for sg in (1.0, -1.0))
        keys = ta.keys[side_idx]
        static_idx = np.flatnonzero(ta.stationary)

        def stage(cands: list[_Cand]) -> _Stage:
            batch, segs, clr = self._evaluate(own, route, frame, ta, cands)
            first = clr.first_entry_s
            clear = first > H
            # clear of the threats being avoided for the whole encounter, not merely deferred
            resolves = clear & (clr.track_entry_s[:, threat_idx].min(axis=1, initial=np.inf) > H2)
            # clear of every stationary track over the whole encounter horizon: a plan whose rejoin
            # leads into the next obstacle of a field would be re-planned once it comes within H
            static_clear = clear & (clr.track_entry_s[:, static_idx].min(axis=1, initial=np.inf) > H2)
            lasting = clr.track_entry_extra_s.min(axis=1, initial=np.inf) > H + self.commit_guard_s
            late = np.isfinite(first) & clear
            future = np.where(late, np.clip((H2 - first) / max(H2 - H, 1e-6), 0.0, 1.0), 0.0)
            cost = np.array([c.base_cost + (pen if self.side and c.side == -self.side else 0.0) for c in cands])
            cost = cost + FUTURE_PENALTY_RS * rs * future
            # pass sides only matter among clear candidates (the best effort gets its own below)
            lateral = np.zeros((len(cands), side_idx.size))
            vertical = np.zeros((len(cands), side_idx.size))
            reverses = np.zeros(len(cands), bool)
            ck = np.flatnonzero(clear)
            if ck.size and side_idx.size:
                lateral[ck], vertical[ck], _ = pass_sides(segs.take(ck), ta.pos[side_idx], ta.vel[side_idx])
                if self.sides:
                    reverses[ck] = self.sides.reversals(keys, lateral[ck], vertical[ck])
            complying = self._complying(own, ta, segs, clear | lasting, crewed)
            return _Stage(cands=cands, batch=batch, clr=clr, cost=cost, clear=clear, reverses=reverses,
                          lateral=lateral, vertical=vertical, lasting=lasting, segs=segs, resolves=resolves,
                          complying=complying, static_clear=static_clear)

        stages: list[_Stage] = []

        def resolved() -> bool:
            # a side-keeping candidate that resolves the threats and clears the static field: no
            # further stage needed
            return any((st.resolves & ~st.reverses & st.static_clear).any() for st in stages)

        def add(cands: list[_Cand]) -> bool:
            if cands:
                stages.append(stage(cands))
            return bool(cands)

        # single offsets; then, when none resolves the threats (keeping the sides, clear of the
        # static field), the gap search of the predicted
        # free space; the chains only when the gap search has nothing (disabled, or no way
        # through at any margin): in a dense field it finds what the chains would, and the
        # chains' few hundred candidates cost more than it does
        add(self._candidates(frame, s0, y0, h0, v, s_conf_end, False, self._v_force, extra_lat, extra_alt))
        if not resolved():
            if add(self._gap_candidates(frame, ta, s0, y0, h0, v)):
                self.counters["gap_searches"] += 1
            else:
                add(self._candidates(frame, s0, y0, h0, v, s_conf_end, True, self._v_force, extra_lat, extra_alt))
        if (self.cfg.planner.escape_turns_deg and threat_idx.size and not any(st.clear.any() for st in stages)
                and bool((np.hypot(ta.vel[threat_idx, 0], ta.vel[threat_idx, 1]) >= ESCAPE_MIN_SPEED_MPS).any())):
            # nothing that follows the route is clear of a moving threat: try turning away from
            # it as well (checked like every candidate, against every track). Not against
            # obstacles: a young radar track is not yet known to be stationary, but its speed
            # says so (noise gives it 0.6-1.7 m/s), and turning back in a field only meets the
            # field again
            if add(self._escape_candidates(own, route, frame, s0, y0, h0, v)):
                self.counters["escapes"] += 1
        if not any(st.clear.any() for st in stages) and add(self._climb_candidates(frame, ta, s0, y0, h0, v)):
            # still nothing clear: a path that changes height on the way (under, then over)
            self.counters["climb_searches"] += 1
        total = sum(len(st.cands) for st in stages)
        self.last_candidates = total
        if not stages:
            return None

        def choice(st: _Stage, k: int, feasible: bool) -> _Choice:
            lateral, vertical = st.lateral, st.vertical
            wps, rej = st.batch.waypoints(k), int(st.batch.rejoin[k])
            if not st.clear[k] and side_idx.size:
                lat_k, vert_k, _ = pass_sides(st.segs.take(np.array([k])), ta.pos[side_idx], ta.vel[side_idx])
                lateral, vertical = lateral.copy(), vertical.copy()
                lateral[k], vertical[k] = lat_k[0], vert_k[0]
            return _Choice(cand=st.cands[k], wps=wps, rejoin=rej, min_sep_m=float(st.clr.min_sep_m[k]),
                           min_margin_m=float(st.clr.min_margin_m[k]), feasible=feasible, reverses=bool(st.reverses[k]),
                           lateral_m=lateral[k], vertical_m=vertical[k])

        # preference tiers, all clear within H: resolves the threats over the encounter horizon,
        # then keeps every remembered side, then (crewed threats only) complies with the rules
        # of the air, then clears the static field over H2, then lasts (commit margin) past the guard
        rules = (True, False) if crewed is not None else (False,)
        tiers = [(r, k, c, f, la) for r in (True, False) for k in (True, False) for c in rules for f in (True, False)
                 for la in (True, False)]
        for resolves, keep_sides, complies, field, lasts in tiers:
            best = None
            for st in stages:
                ok = (st.lasting if lasts else st.clear) & (~st.reverses if keep_sides else True) \
                    & (st.resolves if resolves else True) & (st.complying if complies else True) \
                    & (st.static_clear if field else True)
                if ok.any():
                    k = int(np.flatnonzero(ok)[np.argmin(st.cost[ok])])
                    if best is None or st.cost[k] < best[0]:
                        best = (float(st.cost[k]), st, k)
            if best is not None:
                return choice(best[1], best[2], True)
        # nothing clear: maximise the minimum margin (safety first, sides aside)
        fallback = None
        for st in stages:
            k = int(np.argmax(st.clr.min_margin_m - 1e-6 * st.cost))
            if fallback is None or st.clr.min_margin_m[k] > fallback[0]:
                fallback = (float(st.clr.min_margin_m[k]), st, k)
        return choice(fallback[1], fallback[2], False)

    def _complying(
        self, own: OwnState, ta: TrackArrays, segs, candidates: NDArray[np.bool_], crewed: _CrewedThreats | None,  # noqa: ANN001
    ) -> NDArray[np.bool_]:
        """``(K,)``: which of the ``candidates`` (mask over the stage's ``K``) pass every crewed
        threat as the rules of the air prefer (:func:`rules_of_air.complies`); False for the
        others. All True without crewed threats (the tier then changes nothing)."""
        K = candidates.shape[0]
        if crewed is None:
            return np.ones(K, bool)
        out = np.zeros(K, bool)
        ck = np.flatnonzero(candidates)
        if ck.size:
            idx = crewed.idx
            lat, vert, t_ca = pass_sides(segs.take(ck), ta.pos[idx], ta.vel[idx])
            out[ck] = complies(lat, vert, t_ca, crewed.encounters, ta.pos[idx], ta.vel[idx], float(own.pos_ned[2]),
                               min_lateral_m=self.sides.min_lateral_m, level_band_m=self.cfg.planner.rules_of_air.level_band_m)
        return out

    # ---------------------------------------------------------------- decision cycle
    def decide(self, *, now: float, own: OwnState, tracks, route: RouteContext) -> Decision:  # noqa: ANN001
        pc = self.cfg.planner
        H = self.horizon_s
        _, v_now = own_course(own, route, self.limits)
        v = self.limits.cruise_speed_mps
        sig = np.asarray(tracks.sigma_m, float)
        sig_reach = pc.margin_m + (pc.sigma_factor * float(sig.max()) if sig.size else 0.0)
        reach_speed = max(v_now, self.limits.max_speed_mps)
        keep_mask = prefilter(own, tracks, self.volume.bounding_radius_m + sig_reach, self.encounter_horizon_s, reach_speed)
        crewed = None  # (n,) over tracks: which get the crewed volume as well (classified once)
        if self.crewed_volume is not None and sig.size:
            crewed = is_crewed(tracks.emitter_type, tracks.is_radar, pc.rules_of_air)
            if crewed.any():
                # crewed traffic is kept out to the reach of its larger volume (the others exactly
                # as without per-class volumes)
                keep_mask |= crewed & prefilter(own, tracks, self.crewed_volume.bounding_radius_m + sig_reach,
                                                self.encounter_horizon_s, reach_speed)
        ta = TrackArrays(tracks, pc.sigma_factor, keep_mask, radar_alpha=self.cfg.tracking.radar_alpha, crewed=crewed)
        frame = self._frame_of(route)
        s0, y0 = frame.project(own.pos_ned)
        h0 = own.alt_m - float(frame.alt_at(s0))
        self._expire_encounters(own, frame, ta)

        # the nominal trajectory: back onto the route now, then the route
        nominal_wps = self._knots_to_wps(frame, self._nominal_knots(s0, y0, h0, v, frame.length_m))
        paths = [path_vertices(nominal_wps, route, frame.first_route_index_after(s0 + 1.0) if nominal_wps else 0, v)]
        active_wps: tuple[Waypoint, ...] = ()
        self._v_force = v
        if self.plan is not None:
            self.plan_next = remaining_waypoints(
                own, self.plan.waypoints, self.plan_next, self.limits.acceptance_radius_m, self._plan_origin
            )
            active_wps = self.plan.waypoints[self.plan_next :]
            self._v_force = self._plan_base_speed
            for w in self.plan.waypoints[: self.plan_next + 1]:
                if w.speed_mps is not None:
                    # the speed in force: a speed item takes effect when its leg starts
                    self._v_force = w.speed_mps
            paths.append(path_vertices(active_wps, route, self.plan.rejoin_index, self._v_force))
        mem_idx = self._memory_indices(ta)
        nominal_keeps_sides = True
        plan_margin = math.inf
        if len(ta) and self._paths_surely_clear(own, paths, ta):
            # what the check below would find, without it: no entry within H on the route (nor of
            # the commit volume up to the guard) or on the plan, so no threat, and with a plan
            # active nothing past keep or restore (the figures of the check left unset are
            # used only on the way to a re-plan)
            self.counters["bound_clear"] += 1
            nominal_entry = np.full(len(ta), np.inf)
            nominal_clear = nominal_lasting = plan_clear = True
        elif len(ta) and self._paths_segments_clear(segs := segments_for(own, paths, self.limits,
                                                                          self.encounter_horizon_s), ta):
            # the same proof on the trajectories themselves (the bound above assumes the ownship
            # anywhere it could reach): built, but not checked
            self.counters["segment_clear"] += 1
            nominal_entry = np.full(len(ta), np.inf)
            nominal_clear = nominal_lasting = plan_clear = True
        elif len(ta):
            clr = self._check_segments(segs, ta)
            nominal_entry = np.where(clr.track_entry_s[0] <= H, clr.track_entry_s[0], np.inf)
            nominal_clear = bool(clr.first_entry_s[0] > H)
            nominal_extra = float(clr.track_entry_extra_s[0].min(initial=np.inf))
            # the route stays clear with the commit margin past the guard
            nominal_lasting = nominal_clear and nominal_extra > H + self.commit_guard_s
            plan_clear = bool(clr.first_entry_s[1] > H) if self.plan is not None else True
            if not plan_clear and pc.keep_margin_m < pc.margin_m:
                # hysteresis: a plan built clear of margin_m is kept while it stays out of the
                # smaller volume of keep_margin_m
                keep = self._clearance(segs.take(np.ones(1, np.int64)), ta, ta.inflate + pc.keep_margin_m)
                plan_clear = bool(keep.first_entry_s[0] > H)
            if self.plan is not None:
                plan_margin = float(clr.min_margin_m[1])
            if mem_idx.size:
                lat, vert, _ = pass_sides(segs, ta.pos[mem_idx], ta.vel[mem_idx])
                nominal_keeps_sides = not bool(self.sides.reversals(ta.keys[mem_idx], lat[:1], vert[:1])[0])
        else:
            nominal_entry = np.zeros(0)
            nominal_clear = nominal_lasting = plan_clear = True
        threats, level = threat_report(own, ta, nominal_entry, self.alerts, self.cfg.safety)

        if self.plan is None:
            if nominal_clear or not self._route_alerts(segs, ta):
                return Decision(action="none", plan=None, threats=threats, level=level)
            return self._replan(now, own, route, frame, ta, v, nominal_entry, threats, level, plan_margin)

        # an avoidance is active. Restoring onto a route that is clear only up to the edge of the
        # look-ahead would be undone a few cycles later: ask for the commit margin past the guard,
        # unless the plan has been flown to its end (the vehicle is back on the route anyway)
        flown = self.plan_next >= len(self.plan.waypoints)
        if (nominal_lasting or (nominal_clear and flown)) and self._plan_tracks_diverging(own, ta):
            if self.clear_since is None:
                self.clear_since = now
            if now - self.clear_since >= pc.clear_margin_s:
                self._end_plan()
                return Decision(action="restore", plan=None, threats=threats, level=level)
            if plan_clear:
                return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        else:
            self.clear_since = None
        if plan_clear:
            # still clear with the plain margin: keep it, however much cheaper a new plan might be
            return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        if nominal_lasting and nominal_keeps_sides:
            # the detour itself now conflicts while the route is clear with the commit margin past
            # the guard (and passes every threat on its remembered side): hand back at once
            self._end_plan()
            return Decision(action="restore", plan=None, threats=threats, level=level)
        return self._replan(now, own, route, frame, ta, v, nominal_entry, threats, level, plan_margin)

    def _proof_targets(self, ta: TrackArrays) -> list[tuple[int, NDArray[np.float64], float]]:
        """What a bound must prove absent for the check's answer to lead to no decision beyond
        none, keep or restore, as ``(path row, inflation (n,) m, horizon s)``: the route
        (row 0) entered by no track within ``H`` (inflated as the check inflates), and with a
        plan active (row 1) the route clear of the commit volume too up to the guard past ``H``,
        and the plan clear within ``H``."""
        H = self.horizon_s
        plain = ta.inflate + self.cfg.planner.margin_m
        if self.plan is None:
            return [(0, plain, H)]
        # the commit volume grows with the time of the pair's closest approach on a segment,
        # which is at most the end of the encounter horizon
        commit = plain + self.commit_extra_m + self._commit_growth(ta) * self.encounter_horizon_s
        return [(0, commit, H + self.commit_guard_s), (1, plain, H)]

    def _paths_surely_clear(self, own: OwnState, paths: list, ta: TrackArrays) -> bool:
        """Whether a bound (:meth:`_surely_clear`) proves what the check of ``paths`` would
        find when it leads to no decision beyond none, keep or restore (:meth:`_proof_targets`).
        Most cycles of a flight have traffic in the encounter horizon that cannot reach the route
        within ``H`` (before a conflict, and once it is behind), and the check is the largest
        part of such a cycle."""
        return all(self._surely_clear(own, paths[k], ta, inflate, h) for k, inflate, h in self._proof_targets(ta))

    def _paths_segments_clear(self, segs: Segments, ta: TrackArrays) -> bool:
        """:meth:`_paths_surely_clear`'s proof made on the trajectories ``segs`` (row 0 the route,
        row 1 the plan when one is active) instead of on everywhere the ownship could reach:
        :meth:`_segments_surely_clear` for the same :meth:`_proof_targets`."""
        return all(self._segments_surely_clear(segs, k, ta, inflate, h) for k, inflate, h in self._proof_targets(ta))

    def _segments_surely_clear(self, segs: Segments, k: int, ta: TrackArrays, inflate_m: NDArray[np.float64],
                               horizon_s: float) -> bool:
        """Whether no track can enter its volume inflated by ``inflate_m`` (n,) within
        ``horizon_s`` along trajectory ``k`` of ``segs``, proved without the clearance check.

        On each segment the motion of a track relative to the trajectory is a straight line, so
        its closest approach over the part of the segment before ``horizon_s`` is exact (one
        projection, clamped to the segment). An entry into the volume at a time ``t <=
        horizon_s`` would put the track within the radius of the sphere that contains that
        volume (:meth:`_reach_m`) at ``t``; a closest approach beyond that radius plus a metre
        for rounding on every segment rules it out. False whenever it cannot be shown (the check
        then runs). The check examines the same segments, so what it would find is what this
        proves absent; ``tests/planner/test_nominal_bound.py`` decides every case both ways."""
        t0 = segs.t0_s[k]
        dur = np.minimum(segs.dur_s[k], horizon_s - t0)  # (S,) the part before the horizon
        live = dur > 0.0
        if not live.any():
            return True
        t0, dur = t0[live], dur[live]
        r0 = ta.pos[None, :, :] + ta.vel[None, :, :] * t0[:, None, None] - segs.pos0_ned[k][live][:, None, :]  # (S, N, 3)
        w = ta.vel[None, :, :] - segs.vel_ned[k][live][:, None, :]
        ww = np.einsum("snj,snj->sn", w, w)
        rw = np.einsum("snj,snj->sn", r0, w)
        moving = ww > 1e-12
        tau = np.clip(np.where(moving, -rw / np.where(moving, ww, 1.0), 0.0), 0.0, dur[:, None])
        closest = np.linalg.norm(r0 + w * tau[:, :, None], axis=-1).min(axis=0)  # (N,)
        return bool((closest > self._reach_m(ta, inflate_m) + BOUND_ROUNDING_M).all())

    def _reach_m(self, ta: TrackArrays, inflate_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,): the radius of a sphere containing each track's volumes inflated by ``inflate_m``
        (a sphere's largest extent, a cylinder's corner; the main volume always, the track's
        class's as well)."""
        hv = self._vol_h_m[None, :] + inflate_m[:, None]
        vv = self._vol_v_m[None, :] + inflate_m[:, None]
        radius = np.where(self._vol_sphere[None, :], np.maximum(hv, vv), np.hypot(hv, vv))
        reach = radius[:, 0]
        if radius.shape[1] > 1:
            reach = np.where(ta.volume_class > 0, np.maximum(reach, radius[:, 1:].max(axis=1)), reach)
        return reach

    def _surely_clear(self, own: OwnState, path: tuple[NDArray[np.float64], NDArray[np.float64]],
                      ta: TrackArrays, inflate_m: NDArray[np.float64], horizon_s: float) -> bool:
        """Whether no track can enter its volume inflated by ``inflate_m`` (n,) within
        ``horizon_s`` along ``path`` (``path_vertices``' vertices and leg speeds), proved by a
        bound instead of the clearance check.

        The bound: the trajectory :func:`build_segments` makes of ``path`` starts at the ownship
        and moves no faster than ``S`` (the largest leg speed horizontally, with the larger of
        the climb and descent rates vertically), so at ``t`` it is within ``S t`` of where the
        ownship is now, and a track (straight on its velocity, as the check predicts it) is at
        least ``f(t) = |q + w t| - S t`` from it (``q``, ``w``: the track's position relative to
        the ownship and its velocity). ``f`` is Lipschitz with constant ``|w| + S``; sampled every
        ``dt`` over ``[0, H]``, its minimum is at least the smallest mean of neighbouring samples
        less ``(|w| + S) dt / 2``. That must exceed the radius of a sphere containing each of the
        track's inflated volumes (a sphere's largest extent, a cylinder's corner), plus a metre
        for rounding. False whenever it cannot be shown: the check then runs as before, so the
        decision is the same either way. (:func:`common.prefilter` is the looser test of the same
        kind, against the whole reachable sphere at once: it decides which tracks the planner
        looks at, this one whether the check is needed.)"""
        H = horizon_s
        lim = self.limits
        s_h = float(np.max(path[1])) if path[1].size else lim.cruise_speed_mps
        S = math.hypot(s_h, max(lim.max_climb_mps, lim.max_descent_mps))
        q = ta.pos - own.pos_ned  # (N, 3)
        w = ta.vel
        steps = BOUND_SAMPLES
        dt = H / steps
        t = np.arange(steps + 1) * dt  # (T,)
        f = np.linalg.norm(q[:, None, :] + w[:, None, :] * t[None, :, None], axis=-1) - S * t  # (N, T)
        lipschitz = np.linalg.norm(w, axis=-1) + S  # (N,)
        low = (0.5 * (f[:, 1:] + f[:, :-1])).min(axis=1) - 0.5 * lipschitz * dt
        return bool((low > self._reach_m(ta, inflate_m) + BOUND_ROUNDING_M).all())

    def _route_alerts(self, segs: Segments, ta: TrackArrays) -> bool:
        """Whether the nominal trajectory (row 0 of ``segs``, already known to enter the volume
        inflated by ``margin_m``) enters, within ``H``, the smaller *alert* volume: inflated by
        the tracks' uncertainty plus ``planner.alert_margin_m`` only -- and, for a moving ADS-B
        track judged by the main volume, within ``planner.manoeuvre_within_s`` (raised to this
        vehicle's sideways escape time, :attr:`escape_s`) rather than ``H``,
        with its coasting growth capped at ``planner.alert_coast_cap_s`` while it is not stale.
        For such a track the configured uncertainty (``tracking.position_sigma_m``) times the
        entry, and the uncertainty it has (``TrackSet.sigma_report_m``, measured by a filtered
        ADS-B track) decides whether the volume is entered at all. A predicted pass outside
        either is a traffic advisory (reported as a threat) but no manoeuvre."""
        pc = self.cfg.planner
        within = self.horizon_s if self.manoeuvre_within_s is None else min(self.horizon_s, self.manoeuvre_within_s)
        if pc.alert_margin_m >= pc.margin_m and within >= self.horizon_s and pc.alert_coast_cap_s is None:
            return True
        # A young radar track (fewer than three reports) has a velocity from two positions whose
        # error (sqrt(2) sigma / dt per axis) the sigma term does not cover: its alert uses the
        # plan's margin, so a pop-up is avoided at its second report, not its third.
        allowance = np.where(ta.young, pc.margin_m, pc.alert_margin_m)
        # waiting buys information only about traffic that reports its own velocity and may
        # manoeuvre; a radar track (noisy, perhaps a pop-up), an obstacle, or a crewed aircraft
        # kept out of the wider cylinder (a longer manoeuvre) is acted on within the look-ahead
        acts_now = ta.is_radar | ta.stationary | (ta.volume_class != 0)
        limit = np.where(acts_now, self.horizon_s, within)
        # Whether and when. *When*: the alert volume inflated by the configured uncertainty
        # (tracking.position_sigma_m at the last report) is entered within the limit. *Whether*:
        # the predicted miss with the uncertainty the track has (the measured one of a filtered
        # ADS-B track, tracking.adsb_noise_prior_reports) falls inside the volume at all, within
        # the look-ahead. A pass outside the measured band is an advisory; a conflict is acted on
        # exactly when it was before, since a smaller volume is entered later.
        moving = ~acts_now & ~ta.stale
        cap = pc.alert_coast_cap_s
        # a missed report alone does not start a manoeuvre: the coasting growth counts for at
        # most alert_coast_cap_s (the report interval) until the track goes stale; never more
        # uncertainty than the plans' own sigma
        grown = self.cfg.tracking.coast_sigma_growth_mps * (ta.age if cap is None else np.minimum(ta.age, cap))
        configured = np.maximum(ta.sigma_report, self.cfg.tracking.position_sigma_m)
        when = np.where(moving, pc.sigma_factor * np.minimum(ta.sigma, configured + grown), ta.inflate)
        nominal = segs.take(np.zeros(1, np.int64))
        soon = self._clearance(nominal, ta, when + allowance).track_entry_s[0] <= limit
        if not soon.any():
            return False
        whether = np.where(moving, pc.sigma_factor * np.minimum(ta.sigma, ta.sigma_report + grown), ta.inflate)
        if bool((whether[soon] >= when[soon]).all()):
            return True
        inside = self._clearance(nominal, ta, whether + allowance).track_entry_s[0] <= self.horizon_s
        return bool((soon & inside).any())

    def _remaining_plan(self) -> AvoidancePlan | None:
        if self.plan is None:
            return None
        return replace(self.plan, waypoints=self.plan.waypoints[self.plan_next :])

    def _frame_of(self, route: RouteContext) -> RouteFrame:
        """``RouteFrame(route)``, built again only when the route changed (it is the same from
        cycle to cycle along a leg; a frame is never modified once built)."""
        if self._frame is None or self._frame[0] != route:
            self._frame = (route, RouteFrame(route))
        return self._frame[1]

    def reset(self) -> None:
        """Forget the active plan, the remembered sides and encounter classes (see
        :meth:`companion.planner.Planner.reset`)."""
        self._end_plan()
        self.sides.clear()
        self.encounters.clear()

    def _end_plan(self) -> None:
        """The plan ends (restore or reset). Remembered sides stay until each threat is passed:
        a fresh avoidance of the same threat keeps its side."""
        self.plan, self.plan_next, self.plan_tracks, self.side, self.clear_since = None, 0, (), 0, None

    def _memory_indices(self, ta: TrackArrays) -> NDArray[np.int64]:
        if not self.sides or len(ta) == 0:
            return np.zeros(0, np.int64)
        return np.flatnonzero(np.isin(ta.keys, np.array(sorted(self.sides.keys()), np.int64)))

    def _expire_encounters(self, own: OwnState, frame: RouteFrame, ta: TrackArrays) -> None:
        """End the encounter with remembered threats (pass sides, rules-of-the-air classes) that
        are gone (dropped or out of reach) or passed: farther than the inflated volume and behind
        both on our velocity and on the route's direction (so that a turn away during the detour
        does not count as passed)."""
        remembered = self.sides.keys() | self.encounters.keys()
        if not remembered:
            return
        present = set(ta.keys.tolist()) if len(ta) else set()
        done = remembered - present
        idx = np.flatnonzero(np.isin(ta.keys, np.array(sorted(remembered), np.int64))) if len(ta) else np.zeros(0, np.int64)
        if idx.size:
            s0, _ = frame.project(own.pos_ned)
            leg = int(frame.leg_index(s0))
            speed = max(math.hypot(own.vel_ned[0], own.vel_ned[1]), self.limits.cruise_speed_mps)
            v_route = np.array([frame.dir[leg, 0] * speed, frame.dir[leg, 1] * speed, 0.0])
            pos, vel = ta.pos[idx], ta.vel[idx]
            a = closest_approach(own.pos_ned, own.vel_ned, pos, vel)
            b = closest_approach(own.pos_ned, v_route, pos, vel)
            far = a.range_m > self._class_bound_m[ta.volume_class[idx]] + self.cfg.planner.margin_m + ta.inflate[idx]
            passed = far & (a.diverging | (a.t_cpa_s <= 0.0)) & (b.diverging | (b.t_cpa_s <= 0.0))
            done |= set(ta.keys[idx][passed].tolist())
        self.sides.forget(done)
        for key in done:
            self.encounters.pop(key, None)

    def _crewed_threats(self, own: OwnState, route: RouteContext, ta: TrackArrays,
                        conflicting: NDArray[np.int64]) -> _CrewedThreats | None:
        """The crewed tracks among ``conflicting`` (indices into ``ta``) and their encounter
        classes: remembered for the encounter, else classified from the geometry now (our
        course and speed, their velocity and relative position). None: none crewed, or the
        rules are disabled."""
        roa = self.cfg.planner.rules_of_air
        if not roa.enabled or conflicting.size == 0:
            return None
        idx = conflicting[crewed_mask(ta.emitter_type[conflicting], ta.is_radar[conflicting], roa)]
        if idx.size == 0:
            return None
        keys = ta.keys[idx].tolist()
        new = [i for i, key in zip(idx.tolist(), keys) if key not in self.encounters]
        if new:
            course, speed = own_course(own, route, self.limits)
            rel = ta.pos[new] - own.pos_ned
            for i, enc in zip(new, classify(course, speed, rel, ta.vel[new], roa)):
                self.encounters[int(ta.keys[i])] = enc
        return _CrewedThreats(idx=idx.astype(np.int64), encounters=[self.encounters[key] for key in keys])

    def _plan_tracks_diverging(self, own: OwnState, ta: TrackArrays) -> bool:
        if not self.plan_tracks or len(ta) == 0:
            return True
        sel = np.isin(ta.ids, np.array(self.plan_tracks, dtype=ta.ids.dtype))
        if not sel.any():
            return True  # dropped or filtered out: no longer within reach
        cpa = closest_approach(own.pos_ned, own.vel_ned, ta.pos[sel], ta.vel[sel])
        far = cpa.range_m > self._class_bound_m[ta.volume_class[sel]] + self.cfg.planner.margin_m
        return bool(np.all((cpa.diverging | (cpa.t_cpa_s <= 0.0)) & far))

    def _replan(self, now, own, route, frame, ta, v, nominal_entry, threats, level, plan_margin) -> Decision:  # noqa: ANN001
        conflicting = np.flatnonzero(np.isfinite(nominal_entry))
        s0, _ = frame.project(own.pos_ned)
        rs = self.volume.horizontal_extent_m
        if conflicting.size:
            # along-route position of each conflicting track when we would meet it
            t_e = nominal_entry[conflicting]
            p_e = ta.pos[conflicting] + ta.vel[conflicting] * t_e[:, None]
            s_e, _ = frame.project_many(p_e)
            rs_e = float(self._class_h_m[ta.volume_class[conflicting]].max())  # a crewed threat's is larger
            s_conf_end = float(max(s_e.max(), s0)) + rs_e + self.cfg.planner.margin_m
        else:
            s_conf_end = s0 + rs
        # pass sides matter for the tracks remembered and the most imminent ones this plan is for
        imminent = conflicting[np.argsort(nominal_entry[conflicting])][:self.cfg.planner.max_side_tracks]
        side_idx = np.union1d(self._memory_indices(ta), imminent).astype(np.int64)
        crewed = self._crewed_threats(own, route, ta, conflicting.astype(np.int64))
        found = self._search(own, route, frame, ta, v, s_conf_end, side_idx, conflicting.astype(np.int64), crewed)
        if found is None:
            return Decision(action="keep" if self.plan else "none", plan=self.plan, threats=threats, level=ThreatLevel.WARNING)
        if not found.feasible:
            level = ThreatLevel.WARNING
            if self.plan is not None and found.min_margin_m <= plan_margin + BEST_EFFORT_GAIN_M:
                # nothing is clear and the best effort is no real improvement on the plan being
                # flown: do not churn the vehicle's mission for it
                self.counters["best_effort_kept"] += 1
                return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        cand, wps, rejoin = found.cand, found.wps, found.rejoin
        primary = conflicting[np.argmin(nominal_entry[conflicting])] if conflicting.size else None
        if primary is not None:
            cpa = closest_approach(own.pos_ned, own.vel_ned, ta.pos[primary : primary + 1], ta.vel[primary : primary + 1])
            t_cpa, d_cpa = float(cpa.t_cpa_s[0]), float(cpa.d_cpa_m[0])
        else:
            t_cpa, d_cpa = 0.0, float("inf")
        dist, t_first = first_leg_figures(own, wps, v)
        mtime = 0.0
        prev = own.pos_ned
        for w in wps:
            mtime += math.hypot(w.north_m - prev[0], w.east_m - prev[1]) / (w.speed_mps or v)
            prev = w.pos_ned
        ids = tuple(int(ta.ids[i]) for i in conflicting[np.argsort(nominal_entry[conflicting])])
        plan = AvoidancePlan(
            manoeuvre=cand.kind,
            waypoints=wps,
            rejoin_index=rejoin,
            threat_ids=ids,
            t_cpa_s=t_cpa,
            d_cpa_m=d_cpa,
            distance_to_first_m=dist,
            time_to_first_s=t_first,
            rate_of_turn_rad_s=self.limits.rate_of_turn_rad_s(v),
            manoeuvre_time_s=mtime,
            predicted_min_separation_m=found.min_sep_m,
            feasible=found.feasible,
        )
        if self.plan is not None and same_plan(plan, self._remaining_plan()):
            return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        self.counters["plans"] += 1
        if self.plan is not None:
            self.counters["replans"] += 1
        self.counters["side_reversals"] += self.sides.commit(ta.keys[side_idx], found.lateral_m, found.vertical_m)
        self._plan_base_speed = self._v_force
        self._plan_origin = (own.north_m, own.east_m)
        self.plan = plan
        self.plan_next = 0
        self.plan_tracks = tuple(sorted(set(ids) | set(self.plan_tracks)))
        if cand.side:
            self.side = cand.side
        self.clear_since = None
        return Decision(action="avoid", plan=plan, threats=threats, level=level)


__all__ = ["OptimalPlanner"]
