"""The companion's decision core, shared by both harnesses (the MAVLink service and the
fast-time simulator): tracking -> planner -> mission splicing -> the mission to put on the
vehicle, plus the decision events. Pure: it takes ``now`` and data and returns data; the
harness carries the returned :class:`MissionChange` to the vehicle (a mission transfer, or
``VehicleSim.set_mission`` in fast time) and reports back with :meth:`AvoidanceCore.applied`
or :meth:`AvoidanceCore.failed`.

Mission bookkeeping, always in the operator's numbering for the planner:

- ``operator_items``: the operator's mission (as downloaded; ArduPilot item 0 = home).
- ``active``: the :class:`~companion.core.splice.SplicedMission` the vehicle is flying, or None
  when it flies the operator's mission.
- While an avoidance is active the planner is given the operator route as it was *at the
  splice*, so that the plan's ``rejoin_index`` keeps its meaning.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from companion.config import CompanionConfig
from companion.core.events import ClearEvent, ErrorEvent, Event, ManoeuvreEvent, RestoreEvent, ThreatEvent, UploadEvent
from companion.core.geo import GeoOrigin
from companion.core.splice import (
    SplicedMission, item_to_waypoint, mission_waypoints, restore_mission, route_context, splice_avoidance,
)
from companion.core.model import MAV_CMD_NAV_WAYPOINT, MissionItem, OwnState, ThreatLevel, TrafficReport, Waypoint
from companion.planner import Decision, Planner, make_planner
from companion.core.tracking import Tracker, TrackSet


@dataclass(frozen=True, kw_only=True)
class MissionChange:
    """A mission to put on the vehicle: upload ``items``, then make ``current_seq`` current.

    ``kind`` ``avoid``: a spliced avoidance mission (``spliced`` set); ``restore``: the
    operator's mission back (``speed_mps``: a speed to command afterwards, when the avoidance
    changed speed and the operator mission sets none at the resume point).
    """

    kind: Literal["avoid", "restore"]
    items: tuple[MissionItem, ...]
    current_seq: int
    spliced: SplicedMission | None = None
    speed_mps: float | None = None


@dataclass(frozen=True, kw_only=True)
class CycleResult:
    """``typed_events``: the cycle's :mod:`companion.core.events`; ``events``: the same as JSON
    dicts (the events-file form, for harnesses that write or inspect JSON lines)."""

    decision: Decision | None  # None: nothing to decide on (no mission, route finished)
    change: MissionChange | None  # the mission the vehicle should now have, if it must change
    typed_events: tuple[Event, ...]
    tracks: TrackSet

    @property
    def events(self) -> tuple[dict[str, Any], ...]:
        return tuple(e.to_json() for e in self.typed_events)


def wp_dict(wp: Waypoint) -> dict[str, Any]:
    d: dict[str, Any] = {"north_m": round(wp.north_m, 2), "east_m": round(wp.east_m, 2), "alt_m": round(wp.alt_m, 2)}
    if wp.speed_mps is not None:
        d["speed_mps"] = round(wp.speed_mps, 2)
    return d


def json_float(x: float) -> float | None:
    """JSON-safe float (inf/nan -> None)."""
    return round(float(x), 3) if math.isfinite(x) else None


class AvoidanceCore:
    """Tracking, planning and mission splicing for one vehicle. See the module docstring."""

    def __init__(
        self,
        cfg: CompanionConfig,
        *,
        home: GeoOrigin,
        flavour: str = "ardupilot",
        strategy: str | None = None,
        planner: Planner | None = None,
    ) -> None:
        self.cfg = cfg
        self.home = home
        self.flavour = flavour
        self.strategy = strategy if strategy is not None else cfg.planner.strategy
        self.planner = planner if planner is not None else make_planner(cfg, self.strategy)
        self.tracker = Tracker(cfg.tracking)
        # Pop-up spoof suspicion is part of the tracker that flies, so every harness that builds a
        # core (service, fast time, soak) gets it: a new ADS-B track already inside the volume.
        sc = cfg.safety
        self.tracker.set_popup_volume(
            sc.radius_m + sc.horizontal_margin_m,
            (sc.height_m if sc.volume == "cylinder" else sc.radius_m) + sc.vertical_margin_m,
            sphere=sc.volume == "sphere")
        self.operator_items: list[MissionItem] | None = None
        self._operator_wps: list[tuple[int, Waypoint]] | None = None
        self._first_wp: tuple[tuple[int, GeoOrigin], Waypoint | None] | None = None
        self.active: SplicedMission | None = None
        self.wanted: MissionChange | None = None  # handed out, not yet applied
        # per track: the last reported level and when it was last a threat
        self.levels: dict[tuple[bool, int], tuple[ThreatLevel, float]] = {}
        self.overall = ThreatLevel.NONE
        self._none_since: float | None = None  # no threat since then, 'clear' not yet reported
        self.avoidances = 0
        self.last_decision: Decision | None = None

    # ------------------------------------------------------------------ inputs
    def set_operator_mission(self, items: Sequence[MissionItem], *, avoidance_active: SplicedMission | None = None) -> None:
        """Adopt ``items`` as the operator's plan (downloaded on connect, or changed from outside).
        A new operator plan ends any avoidance bookkeeping: the planner re-plans on it."""
        self.operator_items = list(items)
        self._operator_wps = None  # its waypoints, converted once (_operator_waypoints)
        self._first_wp = None  # one item's waypoint, converted once (_item_waypoint)
        self.active = avoidance_active
        self.wanted = None
        if avoidance_active is None:
            self._reset_planner()  # its plan, if any, is not what the vehicle flies now

    def on_report(self, report: TrafficReport, now: float, own: OwnState | None) -> bool:
        return self.tracker.update(report, now, own)

    def operator_current(self, vehicle_current_seq: int) -> int | None:
        """The operator seq the planner's route starts at (None: nothing left to fly)."""
        if self.operator_items is None:
            return None
        if self.active is not None:
            return self.active.operator_current_seq
        cur = int(vehicle_current_seq)
        return cur if cur < len(self.operator_items) else None

    def _past_start_point(self, op_cur: int, own: OwnState) -> int:
        """``op_cur``, or the next waypoint's seq when ``op_cur`` is the mission's first waypoint,
        a plain ``NAV_WAYPOINT``, and the vehicle is already at it (within the acceptance radius
        horizontally and vertically), with more to fly. An autopilot that starts AUTO on its own
        start point sequences past it on its first step; a decision made before that must not
        take it for the next waypoint: the route would begin behind the vehicle (as seen from
        anywhere along the detour), and every re-plan of an avoidance spliced there would steer
        back to the start. A takeoff item, or a vehicle still on the ground below its first
        waypoint, keeps the item (it is not yet reached, and must not be skipped)."""
        if self.active is not None or self.operator_items is None:
            return op_cur
        item = self.operator_items[op_cur]
        if item.command != MAV_CMD_NAV_WAYPOINT:
            return op_cur
        # the vehicle at the current item first (one conversion): the whole mission is converted
        # only in the rare cycle where that holds, not in every cycle
        first = self._item_waypoint(op_cur)
        r = self.cfg.vehicle.acceptance_radius_m
        if first is None or math.hypot(first.north_m - own.north_m, first.east_m - own.east_m) > r \
                or abs(first.alt_m - own.alt_m) > r:
            return op_cur
        wps = self._operator_waypoints()
        if len(wps) < 2 or wps[0][0] != op_cur:
            return op_cur
        return wps[1][0]

    def _item_waypoint(self, seq: int) -> Waypoint | None:
        """``item_to_waypoint`` of the operator's item ``seq``, converted once per mission and home
        (asked for in every cycle)."""
        key = (seq, self.home)
        if self._first_wp is None or self._first_wp[0] != key:
            assert self.operator_items is not None
            self._first_wp = (key, item_to_waypoint(self.operator_items[seq], self.home))
        return self._first_wp[1]

    def _operator_waypoints(self) -> list[tuple[int, Waypoint]]:
        """``mission_waypoints`` of the operator's mission, converted from lat/lon once per mission
        (raises as it does, every time, for a mission it cannot convert)."""
        if self._operator_wps is None:
            assert self.operator_items is not None
            self._operator_wps = mission_waypoints(self.operator_items, self.home, flavour=self.flavour)  # type: ignore[arg-type]
        return self._operator_wps

    # ------------------------------------------------------------------ one decision cycle
    def cycle(self, now: float, own: OwnState, vehicle_current_seq: int, *, mission_complete: bool = False) -> CycleResult:
        """One decision. ``mission_complete``: the vehicle reached the last item of the mission it
        flies; with an avoidance active that mission is ours, so the operator's goes back at once
        (current = its last item) rather than being left on the vehicle after the flight."""
        tracks = self.tracker.predict(now)
        events: list[Event] = []
        if mission_complete and self.active is not None and self.operator_items is not None:
            if self.wanted is not None and self.wanted.kind == "restore":
                return CycleResult(decision=None, change=None, typed_events=(), tracks=tracks)
            items, cur = restore_mission(self.operator_items, self.active, len(self.active.items) - 1)
            change = MissionChange(kind="restore", items=tuple(items), current_seq=cur,
                                   speed_mps=self.active.restore_speed_mps)
            self.wanted = change
            self._reset_planner()
            return CycleResult(decision=None, change=change, typed_events=(), tracks=tracks)
        op_cur = self.operator_current(vehicle_current_seq)
        if op_cur is None or self.operator_items is None:
            return CycleResult(decision=None, change=None, typed_events=(), tracks=tracks)
        op_cur = self._past_start_point(op_cur, own)
        try:
            route = route_context(self.operator_items, op_cur, own, self.home, flavour=self.flavour,  # type: ignore[arg-type]
                                  waypoints=self._operator_waypoints())
        except ValueError:
            return CycleResult(decision=None, change=None, typed_events=(), tracks=tracks)
        if not route.waypoints:
            return CycleResult(decision=None, change=None, typed_events=(), tracks=tracks)
        decision = self.planner.decide(now=now, own=own, tracks=tracks, route=route)
        self.last_decision = decision
        events.extend(self._threat_events(now, decision))
        change: MissionChange | None = None
        if decision.action == "avoid" and decision.plan is not None:
            plan = decision.plan
            spliced = splice_avoidance(
                self.operator_items, op_cur, plan, self.home, self.flavour,  # type: ignore[arg-type]
                cruise_speed_mps=self.cfg.vehicle.cruise_speed_mps,
            )
            self.avoidances += 1
            events.append(ManoeuvreEvent(
                t_s=now, track_id=plan.threat_ids[0] if plan.threat_ids else None,
                track_ids=tuple(plan.threat_ids), t_cpa_s=json_float(plan.t_cpa_s),
                d_cpa_m=json_float(plan.d_cpa_m), manoeuvre=plan.manoeuvre.value,
                waypoints=tuple(wp_dict(w) for w in plan.waypoints), rejoin_index=plan.rejoin_index,
                distance_to_first_m=json_float(plan.distance_to_first_m),
                time_to_first_s=json_float(plan.time_to_first_s),
                rate_of_turn_rad_s=json_float(plan.rate_of_turn_rad_s),
                manoeuvre_time_s=json_float(plan.manoeuvre_time_s),
                predicted_min_separation_m=json_float(plan.predicted_min_separation_m),
                feasible=plan.feasible, level=decision.level.name.lower(),
            ))
            change = MissionChange(kind="avoid", items=tuple(spliced.items), current_seq=spliced.current_seq, spliced=spliced)
        elif decision.action == "restore" and self.active is not None:
            reached = int(vehicle_current_seq) - 1
            items, cur = restore_mission(self.operator_items, self.active, reached)
            change = MissionChange(kind="restore", items=tuple(items), current_seq=cur, speed_mps=self.active.restore_speed_mps)
        elif decision.action == "restore" and self.wanted is not None and self.wanted.kind == "avoid":
            # The avoidance never reached the vehicle: nothing to hand back; drop it.
            self.wanted = None
            return CycleResult(decision=decision, change=None, typed_events=tuple(events), tracks=tracks)
        if change is not None:
            self.wanted = change
        return CycleResult(decision=decision, change=change, typed_events=tuple(events), tracks=tracks)

    def restore_now(self, vehicle_current_seq: int) -> MissionChange | None:
        """The operator's mission back regardless of the planner (shutdown, link recovery)."""
        if self.operator_items is None or self.active is None:
            return None
        items, cur = restore_mission(self.operator_items, self.active, int(vehicle_current_seq) - 1)
        change = MissionChange(kind="restore", items=tuple(items), current_seq=cur, speed_mps=self.active.restore_speed_mps)
        self.wanted = change
        return change

    # ------------------------------------------------------------------ harness feedback
    def applied_event(self, change: MissionChange, now: float, **extra: Any) -> UploadEvent | RestoreEvent:
        """The vehicle now has ``change`` (uploaded, current set, verified). Returns the event;
        ``extra``: optional event keys the harness knows (``transfer_s``, ``verified``...)."""
        if self.wanted is change:
            self.wanted = None
        if change.kind == "avoid":
            assert change.spliced is not None
            self.active = change.spliced
            return UploadEvent(t_s=now, items=len(change.items), current_seq=change.current_seq,
                               waypoints=tuple(wp_dict(w) for w in change.spliced.waypoints), **extra)
        self.active = None
        return RestoreEvent(t_s=now, items=len(change.items), current_seq=change.current_seq, **extra)

    def applied(self, change: MissionChange, now: float) -> dict[str, Any]:
        """:meth:`applied_event` as its JSON dict (for harnesses that keep JSON lines)."""
        return self.applied_event(change, now).to_json()

    def failed_event(self, change: MissionChange, now: float, reason: str, *,
                     operator_mission_on_vehicle: bool) -> ErrorEvent:
        """A transfer of ``change`` failed. ``operator_mission_on_vehicle``: the protocol put the
        operator's mission back (verified), so no avoidance is active any more."""
        if self.wanted is change:
            self.wanted = None
        if operator_mission_on_vehicle:
            self.active = None
        if self.active is None:
            self._reset_planner()  # the plan never reached the vehicle: plan afresh next cycle
        return ErrorEvent(t_s=now, what=f"{change.kind} upload failed", reason=reason,
                          operator_mission_on_vehicle=operator_mission_on_vehicle)

    def failed(self, change: MissionChange, now: float, reason: str, *, operator_mission_on_vehicle: bool) -> dict[str, Any]:
        """:meth:`failed_event` as its JSON dict."""
        return self.failed_event(change, now, reason, operator_mission_on_vehicle=operator_mission_on_vehicle).to_json()

    def revoke(self, now: float, reason: str) -> ErrorEvent:
        """An applied avoidance turned out not to be flyable (e.g. PX4 rejected it in its
        feasibility check after accepting the upload): the vehicle may hold anything, so the
        planner starts afresh; the harness must put the operator's mission back
        (:meth:`restore_now` before calling this)."""
        self._reset_planner()
        return ErrorEvent(t_s=now, what="feasibility", reason=reason)

    # ------------------------------------------------------------------ supervisor controls
    def reset_tracks(self) -> None:
        """Forget every track and threat level (vehicle reboot, home moved: the old time base or
        frame is void)."""
        self.tracker.reset()
        self.levels = {}

    def rebase_home(self, home: GeoOrigin) -> None:
        """A new home re-bases the local frame; tracks are in the old one, so they go."""
        self.home = home
        self.reset_tracks()

    def restart_listening(self) -> None:
        """After a blind spell every track is new again: not pop-ups."""
        self.tracker.restart_listening()

    def want(self, change: MissionChange) -> None:
        """The harness is about to put ``change`` on the vehicle on its own initiative (restore
        from a state file): book it as handed out."""
        self.wanted = change

    def drop_wanted(self) -> None:
        """A handed-out change will not be applied (superseded, or the harness gave up)."""
        self.wanted = None

    def _reset_planner(self) -> None:
        reset = getattr(self.planner, "reset", None)  # optional for scripted test planners
        if reset is not None:
            reset()

    # ------------------------------------------------------------------ events
    def _threat_events(self, now: float, decision: Decision) -> list[Event]:
        """A threat event when a track's level rises, a clear event once nothing has been a
        threat for ``safety.clear_dwell_s``. A track that drops out of the threats is remembered
        at its last level for the dwell: a pass at the edge of the inflated volume goes in and
        out as the track's uncertainty changes between reports, and is one alert, not many."""
        out: list[Event] = []
        dwell = self.cfg.safety.clear_dwell_s
        for th in decision.threats:
            key = (th.is_radar, th.track_id)
            raised = th.level > self.levels.get(key, (ThreatLevel.NONE, now))[0]
            self.levels[key] = (th.level, now)
            if raised:
                out.append(ThreatEvent(
                    t_s=now, track_id=th.track_id, is_radar=th.is_radar, level=th.level.name.lower(),
                    t_cpa_s=json_float(th.t_cpa_s), d_cpa_m=json_float(th.d_cpa_m),
                    horizontal_cpa_m=json_float(th.horizontal_cpa_m), vertical_cpa_m=json_float(th.vertical_cpa_m),
                    t_entry_s=json_float(th.t_entry_s),
                ))
        # this cycle's threats were seen at now, so only the absent ones can have aged out
        self.levels = {k: v for k, v in self.levels.items() if now - v[1] <= dwell}
        if decision.level != ThreatLevel.NONE:
            self._none_since = None
            self.overall = decision.level
        elif self.overall != ThreatLevel.NONE:
            if self._none_since is None:
                self._none_since = now
            if now - self._none_since >= dwell:
                out.append(ClearEvent(t_s=now))
                self.overall = ThreatLevel.NONE
                self._none_since = None
        return out
