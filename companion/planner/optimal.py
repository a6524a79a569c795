"""Strategy ``optimal`` (the default): multi-threat candidate search, re-planned every cycle.

Frame: the operator's route as ``(s, y, h)`` -- along-route distance, lateral offset (right
positive) and height above the route's altitude (:class:`RouteFrame`). The ownship is at
``(s0, y0, h0)``.

**Trigger.** The *nominal* trajectory is "rejoin the route now" (straight back onto the route
at a 50-degree intercept, then the route, at cruise speed). It is checked in time against every
(pre-filtered) track with the volume inflated by ``sigma_factor * sigma + margin_m``. No entry
within the look-ahead and no plan active: action ``none``.

**Candidates** (all in one vectorised check, ``(K candidates, S segments, N tracks)``):

- *offset targets* ``(y, h)``: ``y`` in ``{0, y0, +-f RS}`` for ``f`` in
  ``planner.lateral_offsets_m``, ``h`` in ``{0, h0, +-f E}`` for ``f`` in
  ``planner.altitude_offsets_m`` (``E`` the volume's vertical extent), all combinations, those
  outside the altitude floor/ceiling dropped; plus speed changes ``planner.speed_factors`` on
  the route and combined with the smallest offsets on either side;
- each held until one of three ends: just past the last conflict, three RS further, or the end
  of the look-ahead (no rejoin inside the window; small penalty);
- *chains* (second stage, only if nothing in the first stage is clear): lateral ``y1 -> y2``
  switching at a third or two thirds of the look-ahead distance -- detours that thread a gap.

Each candidate becomes knots ``entry (s0 + lead, y, h) -> hold end -> rejoin (s + lead, 0, 0)``
where ``lead`` respects the turn (the eq 9 sidestep length for eq 7's radius, and at most a
50-degree intercept) and the climb/descent rate (with 20% spare). The knots and the following
route waypoints become flyable segments (:mod:`trajectory`: arcs and fillets of the turn radius,
rate-limited altitude) and are checked against every track in time (:mod:`clearance`).

**Choice.** Cost (metres) = extra path length + altitude change (climb and return) + time lost
to a slower speed (times cruise speed) + ``side_change_penalty * look-ahead distance`` when the
candidate's side is opposite the side already committed to + ``RS`` when it does not rejoin
inside the window. The cheapest clear candidate wins. None clear: the one maximising the
minimum predicted margin (distance minus inflated radius), ``feasible=False`` and level WARNING.

**Hysteresis and restore.** While a plan is active its remaining waypoints are re-checked every
cycle: still clear -> ``keep`` (never flip sides while the current detour works). Not clear ->
re-plan from the current position (the side penalty discourages reversing). When the nominal
"rejoin now" is clear and every track the plan was made for is diverging, continuously for
``planner.clear_margin_s``, the danger has passed -> ``restore``.

**Cost control.** Tracks that cannot come within reach of anywhere the ownship can be in the
look-ahead are dropped by a bounding test (:func:`common.prefilter`); the clearance check itself
only solves exactly the ``(k, s, n)`` triples whose bounding boxes overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from companion.config import CompanionConfig
from companion.detection import AlertState, SafetyVolume, closest_approach
from companion.model import Manoeuvre, OwnState, ThreatLevel, Waypoint
from companion.planner import AvoidancePlan, Decision, RouteContext
from companion.planner.common import (
    TrackArrays,
    check_paths,
    first_leg_figures,
    own_course,
    path_vertices,
    prefilter,
    remaining_waypoints,
    same_plan,
    threat_report,
)
from companion.planner.route import RouteFrame
from companion.planner.trajectory import VehicleLimits, sidestep

MAX_INTERCEPT_RAD = math.radians(50.0)  # steepest planned crossing angle onto an offset line
CLIMB_SPARE = 0.8  # plan climbs/descents at this fraction of the rate limit
NO_REJOIN_PENALTY_RS = 1.0  # cost (in RS) of a candidate that does not rejoin inside the window
ALT_WEIGHT = 1.0  # cost per metre of altitude change (each way)
OFFSET_EPS_M = 1.0


@dataclass(frozen=True, kw_only=True)
class _Cand:
    """One candidate in route coordinates: knots (s, y, h, speed or None) after the ownship."""

    knots: tuple[tuple[float, float, float, float | None], ...]
    side: int  # -1 left, +1 right, 0 none
    kind: Manoeuvre
    rejoins: bool
    base_cost: float


class OptimalPlanner:
    """Multi-threat planner (see the module docstring)."""

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.volume = SafetyVolume.from_config(cfg.safety)
        self.limits = VehicleLimits.from_config(cfg.vehicle)
        self.alerts = AlertState()
        self.plan: AvoidancePlan | None = None
        self.plan_next = 0  # index of the next plan waypoint not yet reached
        self.plan_tracks: tuple[int, ...] = ()
        self.side = 0
        self.clear_since: float | None = None
        self.last_candidates = 0  # how many candidates the last search checked (for benchmarks)
        self._v_force = self.limits.cruise_speed_mps  # speed the vehicle holds (m/s)
        self._plan_base_speed = self.limits.cruise_speed_mps  # speed in force when the plan was made
        self._plan_origin = (0.0, 0.0)  # where the plan was made (start of the leg to waypoint 0)

    # ---------------------------------------------------------------- helpers
    @property
    def horizon_s(self) -> float:
        return self.cfg.safety.lookahead_s

    def _lead(self, dy: float, dh: float, v: float) -> float:
        r = self.limits.turn_radius_m(v)
        lead = 0.0
        if abs(dy) > OFFSET_EPS_M:
            lead = max(sidestep(abs(dy), r, v).along_m, abs(dy) / math.tan(MAX_INTERCEPT_RAD))
        if abs(dh) > OFFSET_EPS_M:
            rate = (self.limits.max_climb_mps if dh > 0 else self.limits.max_descent_mps) * CLIMB_SPARE
            lead = max(lead, abs(dh) / rate * v)
        return lead

    def _alt_ok(self, frame: RouteFrame, s: float, h: float) -> bool:
        a = float(frame.alt_at(s)) + h
        return self.limits.min_alt_m <= a <= self.limits.max_alt_m

    def _knots_to_wps(self, frame: RouteFrame, knots) -> tuple[Waypoint, ...]:  # noqa: ANN001
        out = []
        for s, y, h, spd in knots:
            alt = float(frame.alt_at(s)) + h
            p = frame.to_ned(s, y, alt)
            out.append(Waypoint(north_m=float(p[0]), east_m=float(p[1]), alt_m=alt, speed_mps=spd))
        return tuple(out)

    def _rejoin_index(self, frame: RouteFrame, cand: _Cand) -> int:
        return frame.first_route_index_after(cand.knots[-1][0]) if cand.knots else 0

    def _nominal_knots(self, s0: float, y0: float, h0: float, v: float) -> tuple:
        if abs(y0) <= self.limits.acceptance_radius_m and abs(h0) <= 10.0:
            return ()
        return ((s0 + self._lead(y0, h0, v), 0.0, 0.0, None),)

    # ---------------------------------------------------------------- candidates
    def _candidates(
        self, frame: RouteFrame, s0: float, y0: float, h0: float, v: float, s_conf_end: float, chains: bool, v_force: float
    ) -> list[_Cand]:
        rs = self.volume.horizontal_extent_m
        ext = self.volume.vertical_extent_m
        pc = self.cfg.planner
        cruise = self.limits.cruise_speed_mps
        D = v * self.horizon_s
        s_route_end = frame.length_m
        lat = sorted({0.0, round(y0, 1), *(f * rs for f in pc.lateral_offsets_m), *(-f * rs for f in pc.lateral_offsets_m)})
        alt = sorted({0.0, round(h0, 1), *(f * ext for f in pc.altitude_offsets_m), *(-f * ext for f in pc.altitude_offsets_m)})
        speeds = sorted({min(max(f * cruise, self.limits.min_speed_mps), self.limits.max_speed_mps) for f in pc.speed_factors} - {cruise})
        ends = (s_conf_end, s_conf_end + 3.0 * rs, s0 + D)
        out: list[_Cand] = []

        def add(targets: list[tuple[float, float, float | None]], s_switch: list[float], end: float, kind: Manoeuvre, side: int) -> None:
            knots = []
            carry = None
            s, y, h = s0, y0, h0
            cost = 0.0
            spd_used = None
            for i, (ty, th, spd) in enumerate(targets):
                lead = self._lead(ty - y, th - h, v)
                s_in = s + lead if i == 0 else max(s_switch[i - 1], s + 1.0) + lead
                if i > 0:
                    knots.append((max(s_switch[i - 1], s + 1.0), y, h, None))
                if not self._alt_ok(frame, s_in, th):
                    return
                if lead > 1.0 or i > 0:
                    knots.append((s_in, ty, th, spd))
                elif spd is not None:
                    carry = spd
                cost += math.hypot(lead, ty - y) - lead + ALT_WEIGHT * abs(th - h)
                spd_used = spd if spd is not None else spd_used
                s, y, h = s_in, ty, th
            back = self._lead(y, h, v)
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
            if knots[0][3] is None and abs(v_force - cruise) > 0.5:
                # the vehicle holds a speed an earlier plan set: command cruise explicitly
                knots[0] = (*knots[0][:3], cruise)
            if side < 0:
                cost += 1.0  # ties go right (rules of the air)
            out.append(_Cand(knots=tuple(knots), side=side, kind=kind, rejoins=rejoins, base_cost=cost))

        def kind_of(y: float, h: float) -> Manoeuvre:
            if abs(h - h0) / ext >= abs(y - y0) / rs and abs(h) > OFFSET_EPS_M:
                return Manoeuvre.UP if h > h0 or (abs(h - h0) < OFFSET_EPS_M and h > 0) else Manoeuvre.DOWN
            if abs(y) > OFFSET_EPS_M:
                return Manoeuvre.RIGHT if y > y0 or (abs(y - y0) < OFFSET_EPS_M and y > 0) else Manoeuvre.LEFT
            return Manoeuvre.NONE

        for end in ends if not chains else ():
            for y in lat:
                for h in alt:
                    if abs(y) <= OFFSET_EPS_M and abs(h) <= OFFSET_EPS_M:
                        continue
                    add([(y, h, None)], [], end, kind_of(y, h), int(np.sign(y)) if abs(y) > OFFSET_EPS_M else 0)
            small = min(pc.lateral_offsets_m) * rs if pc.lateral_offsets_m else 0.0
            for sp in speeds:
                kind = Manoeuvre.FASTER if sp > cruise else Manoeuvre.SLOWER
                for y in (0.0, small, -small):
                    add([(y, 0.0, sp)], [], end, kind, int(np.sign(y)))
        if chains:
            for frac in (1.0 / 3.0, 0.5, 2.0 / 3.0):
                sw = s0 + frac * D
                for y1 in lat:
                    for y2 in lat:
                        if abs(y1 - y2) <= OFFSET_EPS_M or abs(y1) <= OFFSET_EPS_M and abs(y0) <= OFFSET_EPS_M:
                            continue
                        add([(y1, 0.0, None), (y2, 0.0, None)], [sw], s0 + D, kind_of(y1, 0.0), int(np.sign(y1)) if abs(y1) > OFFSET_EPS_M else 0)
                for h in alt:
                    if abs(h) > OFFSET_EPS_M:  # climb over the first part, then sidestep
                        for y2 in lat:
                            add([(0.0, h, None), (y2, h, None)], [sw], s0 + D, kind_of(0.0, h), int(np.sign(y2)))
        return out

    # ---------------------------------------------------------------- evaluation
    def _evaluate(self, own: OwnState, route: RouteContext, frame: RouteFrame, ta: TrackArrays, cands: list[_Cand], v: float):  # noqa: ANN202
        paths = []
        wps_list = []
        for c in cands:
            wps = self._knots_to_wps(frame, c.knots)
            rej = self._rejoin_index(frame, c)
            wps_list.append((wps, rej))
            paths.append(path_vertices(wps, route, rej, self._v_force))
        segs, clr = check_paths(own, paths, ta, self.volume, self.limits, self.horizon_s, self.cfg.planner.margin_m)
        return wps_list, segs, clr

    def _search(self, own: OwnState, route: RouteContext, frame: RouteFrame, ta: TrackArrays, v: float, s_conf_end: float):  # noqa: ANN202
        s0, y0 = frame.project(own.pos_ned)
        h0 = own.alt_m - float(frame.alt_at(s0))
        D = v * self.horizon_s
        pen = self.cfg.planner.side_change_penalty * D
        best = None
        fallback = None
        total = 0
        for chains in (False, True):
            cands = self._candidates(frame, s0, y0, h0, v, s_conf_end, chains, self._v_force)
            if not cands:
                continue
            total += len(cands)
            wps_list, segs, clr = self._evaluate(own, route, frame, ta, cands, v)
            cost = np.array([c.base_cost + (pen if self.side and c.side == -self.side else 0.0) for c in cands])
            ok = clr.clear
            if ok.any():
                k = int(np.flatnonzero(ok)[np.argmin(cost[ok])])
                best = (cands[k], wps_list[k], float(clr.min_sep_m[k]), True)
                break
            k = int(np.argmax(clr.min_margin_m - 1e-6 * cost))
            score = float(clr.min_margin_m[k])
            if fallback is None or score > fallback[0]:
                fallback = (score, (cands[k], wps_list[k], float(clr.min_sep_m[k]), False))
        self.last_candidates = total
        if best is None:
            if fallback is None:
                return None
            best = fallback[1]
        return best

    # ---------------------------------------------------------------- decision cycle
    def decide(self, *, now: float, own: OwnState, tracks, route: RouteContext) -> Decision:  # noqa: ANN001
        pc = self.cfg.planner
        _, v_now = own_course(own, route, self.limits)
        v = self.limits.cruise_speed_mps
        sig = np.asarray(tracks.sigma_m, float)
        reach = self.volume.bounding_radius_m + pc.margin_m + (pc.sigma_factor * float(sig.max()) if sig.size else 0.0)
        keep_mask = prefilter(own, tracks, reach, self.horizon_s, max(v_now, self.limits.max_speed_mps))
        ta = TrackArrays(tracks, pc.sigma_factor, keep_mask)
        frame = RouteFrame(route)
        s0, y0 = frame.project(own.pos_ned)
        h0 = own.alt_m - float(frame.alt_at(s0))

        # the nominal trajectory: back onto the route now, then the route
        nominal_wps = self._knots_to_wps(frame, self._nominal_knots(s0, y0, h0, v))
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
        if len(ta):
            _, clr = check_paths(own, paths, ta, self.volume, self.limits, self.horizon_s, pc.margin_m)
            nominal_entry = clr.track_entry_s[0]
            nominal_clear = bool(clr.clear[0])
            plan_clear = bool(clr.clear[1]) if self.plan is not None else True
        else:
            nominal_entry = np.zeros(0)
            nominal_clear = plan_clear = True
        threats, level = threat_report(own, ta, nominal_entry, self.alerts, self.cfg.safety)

        if self.plan is None:
            if nominal_clear:
                return Decision(action="none", plan=None, threats=threats, level=level)
            return self._replan(now, own, route, frame, ta, v, nominal_entry, threats, level)

        # an avoidance is active
        if nominal_clear and self._plan_tracks_diverging(own, ta):
            if self.clear_since is None:
                self.clear_since = now
            if now - self.clear_since >= pc.clear_margin_s:
                self._reset()
                return Decision(action="restore", plan=None, threats=threats, level=level)
            if plan_clear:
                return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        else:
            self.clear_since = None
        if plan_clear and self.plan.feasible:
            return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        if nominal_clear and not plan_clear:
            # the detour itself now conflicts while the route is clear: hand back at once
            self._reset()
            return Decision(action="restore", plan=None, threats=threats, level=level)
        return self._replan(now, own, route, frame, ta, v, nominal_entry, threats, level)

    def _remaining_plan(self) -> AvoidancePlan | None:
        if self.plan is None:
            return None
        return replace(self.plan, waypoints=self.plan.waypoints[self.plan_next :])

    def reset(self) -> None:
        """Forget the active plan (see :meth:`companion.planner.Planner.reset`)."""
        self._reset()

    def _reset(self) -> None:
        self.plan, self.plan_next, self.plan_tracks, self.side, self.clear_since = None, 0, (), 0, None

    def _plan_tracks_diverging(self, own: OwnState, ta: TrackArrays) -> bool:
        if not self.plan_tracks or len(ta) == 0:
            return True
        sel = np.isin(ta.ids, np.array(self.plan_tracks, dtype=ta.ids.dtype))
        if not sel.any():
            return True  # dropped or filtered out: no longer within reach
        cpa = closest_approach(own.pos_ned, own.vel_ned, ta.pos[sel], ta.vel[sel])
        far = cpa.range_m > self.volume.bounding_radius_m + self.cfg.planner.margin_m
        return bool(np.all((cpa.diverging | (cpa.t_cpa_s <= 0.0)) & far))

    def _replan(self, now, own, route, frame, ta, v, nominal_entry, threats, level) -> Decision:  # noqa: ANN001
        conflicting = np.flatnonzero(np.isfinite(nominal_entry))
        s0, _ = frame.project(own.pos_ned)
        rs = self.volume.horizontal_extent_m
        if conflicting.size:
            # along-route position of each conflicting track when we would meet it
            t_e = nominal_entry[conflicting]
            p_e = ta.pos[conflicting] + ta.vel[conflicting] * t_e[:, None]
            s_e = np.array([frame.project(p)[0] for p in p_e])
            s_conf_end = float(max(s_e.max(), s0)) + rs + self.cfg.planner.margin_m
        else:
            s_conf_end = s0 + rs
        found = self._search(own, route, frame, ta, v, s_conf_end)
        if found is None:
            return Decision(action="keep" if self.plan else "none", plan=self.plan, threats=threats, level=ThreatLevel.WARNING)
        cand, (wps, rejoin), min_sep, feasible = found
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
            predicted_min_separation_m=min_sep,
            feasible=feasible,
        )
        if not feasible:
            level = ThreatLevel.WARNING
        if self.plan is not None and same_plan(plan, self._remaining_plan()):
            return Decision(action="keep", plan=self.plan, threats=threats, level=level)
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
