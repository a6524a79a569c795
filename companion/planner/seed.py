"""Strategy ``seed``: the paper's section IV as written. The baseline.

Per cycle (pure; ``now`` in seconds):

1. Detection as in the paper: straight-line CPA of every track on the current velocity
   (eqs 3-6, :func:`companion.core.detection.detect_conflicts`, no uncertainty inflation). Threats are
   the tracks entering the safety volume within the look-ahead ("d < RS").
2. The single most imminent threat (smallest ``t_Q``) is the primary; the manoeuvre comes from
   the rule table a)-f) (:mod:`companion.core.manoeuvre`).
3. Waypoints (direction change): ``Q`` is our position at ``t_Q`` on the original (straight)
   track; ``t1 = Q - RS u`` and ``t2 = Q + RS u`` lie at distance RS before and after it
   (``u`` our course). They are offset sideways by the horizontal travel of eq 10,
   altitude held: ``w_l = t1 + s n``, ``w_l+1 = t2 + s n`` (eqs 11-12).

   **Geometry fixed.** Eq 10, ``HT = sqrt(RS^2 - R_yt^2 - R_zt^2)`` for motion along y, is the
   lateral distance at which a point with the miss vector's along-track and vertical components
   lies exactly RS away. Eqs 11-12 add it to the track point, which is right only when the
   intruder's lateral miss is zero. We offset so that the intruder's position at ``t_Q`` is
   ``RS + margin`` from our offset position: with ``lat`` the lateral miss towards the chosen
   side, ``s = HT' + lat`` where ``HT' = sqrt((RS + margin)^2 - along^2 - vertical^2)``
   (cylinder: ``HT' = RS + margin`` while the vertical miss is inside the height).
   The intruder's motion after we move is ignored, as in the paper.

4. Eqs 7-9 decide where the turn begins: the S-shaped sidestep of ``s`` with radius ``R``
   (eq 7) needs ``2 R sin(theta)`` along the track, ``theta = acos(1 - (s/2)/R)`` (eq 9), so the
   turn starts at ``t_um1 = t1 - 2 R sin(theta) u`` (a waypoint, unless we are already past it:
   then it starts now, the pop-up weakness) and the path rejoins the original track at
   ``t_um2 = t2 + 2 R sin(theta) u``. Altitude changes use the same points with the climb or
   descent rate in place of the turn (``VT`` from eq 10 on the vertical axis); speed changes
   pick the smallest speed change within limits that makes the CPA ``RS + margin`` (the limit
   when none does) and hold it until RS past the new CPA.
5. While a plan is active the seed keeps it; it re-plans only when a *different* track becomes
   the most imminent threat (the paper's "correction"), and restores once the primary is
   behind and diverging and nothing threatens for ``planner.clear_margin_s``.

It handles one threat at a time and never checks its new path against the other tracks: that
is the weakness the optimal strategy fixes. ``predicted_min_separation_m`` and ``feasible`` are
computed honestly (its trajectory against every track) for the record only.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import CompanionConfig
from companion.core.detection import AlertState, SafetyVolume, detect_conflicts
from companion.core.manoeuvre import Encounter, Limits, RuleDecision, choose_manoeuvre, encounter, right_normal
from companion.core.model import Manoeuvre, OwnState, ThreatLevel, Waypoint
from companion.planner import AvoidancePlan, Decision, RouteContext
from companion.planner.common import (
    TrackArrays,
    check_paths,
    first_leg_figures,
    own_course,
    path_vertices,
    threat_report,
)
from companion.planner.route import RouteFrame
from companion.planner.trajectory import VehicleLimits, sidestep

SPEED_STEPS = 41  # speeds tried between the current speed and the limit


def _wp(p: np.ndarray, speed: float | None = None) -> Waypoint:
    return Waypoint(north_m=float(p[0]), east_m=float(p[1]), alt_m=float(-p[2]), speed_mps=speed)


class SeedPlanner:
    """The paper's single-threat algorithm (see the module docstring)."""

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.volume = SafetyVolume.from_config(cfg.safety)
        self.limits = VehicleLimits.from_config(cfg.vehicle)
        self.alerts = AlertState()
        self.plan: AvoidancePlan | None = None
        self.primary: tuple[int, bool] | None = None
        self.clear_since: float | None = None
        self.last_rule: RuleDecision | None = None

    def reset(self) -> None:
        """Forget the active plan (see :meth:`companion.planner.Planner.reset`)."""
        self.plan, self.primary, self.clear_since = None, None, None

    # ---------------------------------------------------------------- geometry (the paper)
    def rule_limits(self, own: OwnState) -> Limits:
        return Limits(
            radius_m=self.volume.horizontal_extent_m,
            vertical_extent_m=self.volume.vertical_extent_m,
            own_alt_m=own.alt_m,
            min_alt_m=self.limits.min_alt_m,
            max_alt_m=self.limits.max_alt_m,
            min_speed_mps=self.limits.min_speed_mps,
            max_speed_mps=self.limits.max_speed_mps,
        )

    def build_plan(
        self, own: OwnState, route: RouteContext, enc: Encounter, rule: RuleDecision, track_id: int
    ) -> tuple[tuple[Waypoint, ...], float, float, float]:
        """Waypoints, rate of turn (rad/s), manoeuvre time (s) and the along-track distance of the
        last waypoint from the ownship, for the rule's manoeuvre against one encounter."""
        u, v = own_course(own, route, self.limits)
        p0 = own.pos_ned.copy()
        rs = self.volume.horizontal_extent_m
        rs_t = rs + self.cfg.planner.margin_m
        t_q = enc.t_cpa_s
        q = p0 + u * v * t_q
        q[2] = p0[2]
        miss = enc.miss_ned
        radius = self.limits.turn_radius_m(v)
        omega = self.limits.rate_of_turn_rad_s(v)
        acc = self.limits.acceptance_radius_m
        m = rule.manoeuvre
        t1 = q - rs * u
        t2 = q + rs * u
        along_of = lambda p: float((p - p0) @ u)  # noqa: E731
        if m in (Manoeuvre.LEFT, Manoeuvre.RIGHT):
            n = right_normal(u) * (1.0 if m is Manoeuvre.RIGHT else -1.0)
            along = float(miss @ u)
            vert = float(-miss[2])
            lat = float(miss @ n)
            if self.volume.kind == "sphere":
                ht = math.sqrt(max(rs_t**2 - along**2 - vert**2, 0.0))
            else:
                ht = rs_t if abs(vert) < self.volume.vertical_extent_m else 0.0
            s = max(ht + lat, 0.0)
            step = sidestep(s, radius, v)
            w_l = t1 + s * n
            w_l1 = t2 + s * n
            t_um1 = t1 - step.along_m * u
            t_um2 = t2 + step.along_m * u
            pts = ([t_um1] if along_of(t_um1) > acc else []) + [w_l, w_l1, t_um2]
            wps = tuple(_wp(p) for p in pts)
            mtime = 2.0 * step.time_s + float(np.linalg.norm(w_l1 - w_l)) / v
            return wps, omega, mtime, along_of(t_um2)
        if m in (Manoeuvre.UP, Manoeuvre.DOWN):
            sgn = 1.0 if m is Manoeuvre.UP else -1.0
            vert = float(-miss[2])
            horiz = math.hypot(miss[0], miss[1])
            if self.volume.kind == "sphere":
                vt = math.sqrt(max(rs_t**2 - horiz**2, 0.0))
            else:
                vt = self.volume.vertical_extent_m + self.cfg.planner.margin_m
            shift = vt + sgn * vert
            alt = float(np.clip(own.alt_m + sgn * shift, self.limits.min_alt_m, self.limits.max_alt_m))
            dz = abs(alt - own.alt_m)
            rate_up = self.limits.max_climb_mps if sgn > 0 else self.limits.max_descent_mps
            rate_back = self.limits.max_descent_mps if sgn > 0 else self.limits.max_climb_mps
            d_in = dz / rate_up * v
            d_out = dz / rate_back * v
            t_um1 = t1 - d_in * u
            t_um2 = t2 + d_out * u
            hi1, hi2 = t1.copy(), t2.copy()
            hi1[2] = hi2[2] = -alt
            pts = ([t_um1] if along_of(t_um1) > acc else []) + [hi1, hi2, t_um2]
            wps = tuple(_wp(p) for p in pts)
            mtime = (d_in + d_out + 2.0 * rs) / v
            return wps, 0.0, mtime, along_of(t_um2)
        # speed change
        faster = m is Manoeuvre.FASTER
        limit = self.limits.max_speed_mps if faster else self.limits.min_speed_mps
        best_v, best_t = limit, t_q
        for cand in np.linspace(v, limit, SPEED_STEPS)[1:]:
            e2 = encounter(p0, u * cand, p0 + enc.rel_pos_ned, enc.intruder_vel_ned)
            if float(np.linalg.norm(e2.miss_ned)) >= rs_t:
                best_v, best_t = float(cand), e2.t_cpa_s
                break
        else:
            best_t = encounter(p0, u * limit, p0 + enc.rel_pos_ned, enc.intruder_vel_ned).t_cpa_s
        q2 = p0 + u * best_v * best_t
        w_l = q2 + rs * u
        w_l1 = w_l + rs * u
        w_l[2] = w_l1[2] = p0[2]
        wps = (_wp(w_l, best_v), _wp(w_l1, self.limits.cruise_speed_mps))
        mtime = along_of(w_l) / best_v + rs / self.limits.cruise_speed_mps
        return wps, 0.0, mtime, along_of(w_l1)

    # ---------------------------------------------------------------- decision cycle
    def decide(self, *, now: float, own: OwnState, tracks, route: RouteContext) -> Decision:  # noqa: ANN001
        ta = TrackArrays(tracks, 0.0)
        look = self.cfg.safety.lookahead_s
        if len(ta):
            conf = detect_conflicts(own.pos_ned, own.vel_ned, ta.pos, ta.vel, self.volume, look)
            entry = conf.t_entry_s
            t_cpa = conf.cpa.t_cpa_s
            diverging = conf.cpa.diverging
        else:
            entry = t_cpa = np.zeros(0)
            diverging = np.zeros(0, bool)
        threats, level = threat_report(own, ta, entry, self.alerts, self.cfg.safety)
        is_threat = np.isfinite(entry)
        primary_idx = None
        if is_threat.any():
            cand = np.flatnonzero(is_threat)
            primary_idx = int(cand[np.argmin(t_cpa[cand])])

        def key(i: int) -> tuple[int, bool]:
            return (int(ta.ids[i]), bool(ta.is_radar[i]))

        if self.plan is not None:
            new_primary = primary_idx is not None and key(primary_idx) != self.primary
            if new_primary and not self._primary_still_threat(ta, is_threat):
                # the paper's correction: a different track is now the most imminent threat
                return self._new_plan(now, own, route, ta, primary_idx, threats, level)
            prim = self._find(ta, self.primary)
            passed = prim is None or (bool(diverging[prim]) and not bool(is_threat[prim]))
            if passed and primary_idx is None:
                if self.clear_since is None:
                    self.clear_since = now
                if now - self.clear_since >= self.cfg.planner.clear_margin_s:
                    self.plan, self.primary, self.clear_since = None, None, None
                    return Decision(action="restore", plan=None, threats=threats, level=level)
            else:
                self.clear_since = None
            return Decision(action="keep", plan=self.plan, threats=threats, level=level)
        if primary_idx is None:
            return Decision(action="none", plan=None, threats=threats, level=level)
        return self._new_plan(now, own, route, ta, primary_idx, threats, level)

    def _find(self, ta: TrackArrays, k: tuple[int, bool] | None) -> int | None:
        if k is None:
            return None
        hit = np.flatnonzero((ta.ids == k[0]) & (ta.is_radar == k[1]))
        return int(hit[0]) if hit.size else None

    def _primary_still_threat(self, ta: TrackArrays, is_threat: np.ndarray) -> bool:
        i = self._find(ta, self.primary)
        return i is not None and bool(is_threat[i])

    def _new_plan(self, now, own, route, ta, i, threats, level) -> Decision:  # noqa: ANN001
        enc = encounter(own.pos_ned, own.vel_ned, ta.pos[i], ta.vel[i], stationary=bool(ta.stationary[i]))
        rule = choose_manoeuvre(enc, self.rule_limits(own))
        self.last_rule = rule
        wps, omega, mtime, along_last = self.build_plan(own, route, enc, rule, int(ta.ids[i]))
        frame = RouteFrame(route)
        s_last, _ = frame.project(wps[-1].pos_ned)
        rejoin = frame.first_route_index_after(s_last)
        _, v = own_course(own, route, self.limits)
        paths = [path_vertices(wps, route, rejoin, v)]
        full = TrackArrays(ta_source(ta), self.cfg.planner.sigma_factor)
        _, clr = check_paths(own, paths, full, self.volume, self.limits, self.cfg.safety.lookahead_s, 0.0)
        dist, t_first = first_leg_figures(own, wps, v)
        plan = AvoidancePlan(
            manoeuvre=rule.manoeuvre,
            waypoints=wps,
            rejoin_index=rejoin,
            threat_ids=(int(ta.ids[i]),),
            t_cpa_s=float(enc.t_cpa_s),
            d_cpa_m=float(np.linalg.norm(enc.miss_ned)),
            distance_to_first_m=dist,
            time_to_first_s=t_first,
            rate_of_turn_rad_s=omega,
            manoeuvre_time_s=mtime,
            predicted_min_separation_m=float(clr.min_sep_m[0]),
            feasible=bool(clr.clear[0]),
        )
        self.plan = plan
        self.primary = (int(ta.ids[i]), bool(ta.is_radar[i]))
        self.clear_since = None
        return Decision(action="avoid", plan=plan, threats=threats, level=level)


class _View:
    """Adapter so a TrackArrays can be re-read as a TrackSet-like object."""

    def __init__(self, ta: TrackArrays) -> None:
        self.ids, self.is_radar, self.pos_ned, self.vel_ned = ta.ids, ta.is_radar, ta.pos, ta.vel
        self.sigma_m, self.stationary, self.emitter_type = ta.sigma, ta.stationary, ta.emitter_type
        self.updates, self.sigma_report_m, self.stale = ta.updates, ta.sigma_report, ta.stale
        self.age_s = ta.age


def ta_source(ta: TrackArrays) -> _View:
    return _View(ta)


__all__ = ["SeedPlanner"]
