"""Fast-time closed loop: the sim vehicle and the companion's core in one process, no sockets.

:func:`run_scenario` flies one scenario with ``sim_vehicle.vehicle_sim.VehicleSim`` (dynamics,
guidance, traffic, ground truth, mission store) and the companion's pure core, exchanging the
same dataclasses the MAVLink path carries:

1. The sim advances in chunks of one planner cycle (``1 / planner.cycle_hz`` seconds of sim
   time, integrated by the sim at its own fixed step).
2. At each cycle the traffic reports that fell due since the last cycle (at the scenario's
   report rates, with their own time stamps) go into the :class:`~companion.tracking.Tracker`
   with the ownship state (own-echo rejection); the tracks are predicted to ``now``.
3. The planner decides (``none`` / ``avoid`` / ``keep`` / ``restore``) from the ownship, the
   tracks and the operator's remaining route (:func:`companion.mission.route_context`, always
   in the operator's numbering, whatever mission the vehicle is flying; while an avoidance is
   active, the route as it was at the splice, so that the plan's ``rejoin_index`` keeps its
   meaning).
4. ``avoid``: :func:`companion.mission.splice_avoidance` builds the mission, ``restore``:
   :func:`companion.mission.restore_mission`. Either is applied as an autopilot would see it
   after a mission transfer: after ``transfer_delay_s`` (default 0.3 s, about a 10-item upload
   over a fast link) the sim gets ``set_mission(items)`` and then ``set_current(seq)``
   (ArduPilot semantics: an upload never moves the current index, so it is set explicitly).
   A newer decision made while a transfer is still pending replaces it (the service would abort
   a transfer that has become stale). The delay is a fixed model, not a simulated protocol.
5. The run ends when the vehicle has completed its mission (reached the last item) or at the
   scenario's ``duration_s``.

Strategy ``none`` flies the mission with no avoidance (the paired baseline).

The scenario's vehicle limits replace the config's ``vehicle`` section (type, speeds, bank,
climb/descent, acceptance radius; the altitude floor/ceiling stay the config's) so the planner
plans with the airframe the sim flies.

Events (DESIGN.md section 5, JSON-able dicts): ``threat`` (a track's threat level rose),
``manoeuvre`` (a new or changed plan: track ids, t_cpa_s, d_cpa_m, manoeuvre, new waypoints,
distance and time to the first one, rate of turn, manoeuvre time), ``upload`` (the spliced
mission took effect), ``restore`` (the operator's mission took effect again), ``clear`` (threat
level back to none).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.config import CompanionConfig
from companion.mission import (
    SplicedMission,
    restore_mission,
    route_context,
    splice_avoidance,
)
from companion.model import MissionItem, ThreatLevel, Waypoint
from companion.planner import Decision, Planner, make_planner
from companion.tracking import Tracker

DEFAULT_TRANSFER_DELAY_S = 0.3


@dataclass(frozen=True, kw_only=True)
class FastSimResult:
    """One closed-loop run.

    ``summary``: the sim-vehicle summary (DESIGN.md section 5) plus ``strategy``,
    ``max_path_deviation_m`` (largest horizontal distance of the flown path from the nominal
    route polyline), ``avoidances`` (manoeuvre events), ``tracker`` (counters) and
    ``safety_radius_m``. ``truth_rows``: the truth log (10 Hz; empty when not recorded).
    ``events``: the event dicts in time order. ``decisions``: ``(t_s, Decision)`` for every
    cycle whose action was not ``none``.
    """

    summary: dict[str, Any]
    truth_rows: list[dict[str, Any]]
    events: list[dict[str, Any]]
    decisions: list[tuple[float, Decision]] = field(default_factory=list)


def effective_config(cfg: CompanionConfig, scenario: Any) -> CompanionConfig:
    """``cfg`` with its vehicle limits replaced by the scenario's (altitude limits kept)."""
    v = scenario.vehicle
    veh = dataclasses.replace(
        cfg.vehicle,
        type=v.type,
        cruise_speed_mps=v.cruise_speed_mps,
        min_speed_mps=v.min_speed_mps,
        max_speed_mps=v.max_speed_mps,
        max_bank_deg=v.max_bank_deg,
        max_climb_mps=v.max_climb_mps,
        max_descent_mps=v.max_descent_mps,
        acceptance_radius_m=getattr(v, "acceptance_radius_m", cfg.vehicle.acceptance_radius_m),
    )
    return dataclasses.replace(cfg, vehicle=veh)


def _route_polyline(scenario: Any) -> np.ndarray:
    s = scenario.vehicle.start
    pts = [(s.north_m, s.east_m)] + [(p.north_m, p.east_m) for p in scenario.mission]
    return np.array(pts, dtype=float)


def _distance_to_polyline(p: tuple[float, float], poly: np.ndarray) -> float:
    if len(poly) == 1:
        return math.hypot(p[0] - poly[0, 0], p[1] - poly[0, 1])
    a = poly[:-1]
    b = poly[1:]
    ab = b - a
    ap = np.asarray(p) - a
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    u = np.clip(np.einsum("ij,ij->i", ap, ab) / denom, 0.0, 1.0)
    closest = a + ab * u[:, None]
    return float(np.min(np.hypot(*(np.asarray(p) - closest).T)))


def _wp_dict(wp: Waypoint) -> dict[str, Any]:
    d = {"north_m": round(wp.north_m, 2), "east_m": round(wp.east_m, 2), "alt_m": round(wp.alt_m, 2)}
    if wp.speed_mps is not None:
        d["speed_mps"] = round(wp.speed_mps, 2)
    return d


def _f(x: float) -> float | None:
    """JSON-safe float (inf/nan -> None)."""
    return round(float(x), 3) if math.isfinite(x) else None


class _Loop:
    """State of one closed-loop run (kept in one object so that the loop body stays readable)."""

    def __init__(self, scenario: Any, cfg: CompanionConfig, strategy: str | None, *, flavour: str,
                 transfer_delay_s: float, record_truth: bool, planner: Planner | None) -> None:
        from sim_vehicle.vehicle_sim import VehicleSim

        self.scenario = scenario
        self.cfg = effective_config(cfg, scenario)
        self.strategy = strategy if strategy is not None else cfg.planner.strategy
        self.flavour = flavour
        self.delay = transfer_delay_s
        self.sim = VehicleSim(scenario, flavour=flavour, keep_truth_rows=record_truth)
        self.planner = planner if planner is not None else make_planner(self.cfg, self.strategy)
        if planner is not None and strategy is None:
            self.strategy = type(planner).__name__
        self.tracker = Tracker(self.cfg.tracking)
        self.home = scenario.origin
        self.operator_items: list[MissionItem] = list(self.sim.mission_items())
        self.active: SplicedMission | None = None  # the avoidance the vehicle is flying
        self.pending: tuple[float, str, Any] | None = None  # (apply at t_s, kind, payload)
        self.events: list[dict[str, Any]] = []
        self.decisions: list[tuple[float, Decision]] = []
        self.levels: dict[tuple[bool, int], ThreatLevel] = {}
        self.overall = ThreatLevel.NONE
        self.poly = _route_polyline(scenario)
        self.max_dev = 0.0
        self.avoidances = 0

    # ------------------------------------------------------------------ mission state
    def operator_current(self) -> int | None:
        """The operator seq the route context starts at (None: nothing left to fly).

        While an avoidance is active this is the operator's current seq *at the splice*: the
        planner's ``plan.rejoin_index`` indexes the route it was given then, so the route must
        not shift under an active plan (the planner projects the ownship onto it itself)."""
        if self.active is not None:
            return self.active.operator_current_seq
        cur = int(self.sim.current_seq)
        return cur if cur < len(self.operator_items) else None

    def apply_pending(self, now: float) -> None:
        if self.pending is None or self.pending[0] > now + 1e-9:
            return
        t_apply, kind, payload = self.pending
        self.pending = None
        if kind == "upload":
            spliced: SplicedMission = payload
            self.sim.set_mission(list(spliced.items))
            self.sim.set_current(spliced.current_seq)
            self.active = spliced
            self.events.append({"t_s": _f(t_apply), "type": "upload", "items": len(spliced.items),
                                "current_seq": spliced.current_seq,
                                "waypoints": [_wp_dict(w) for w in spliced.waypoints]})
        else:
            items, cur, speed = payload
            self.sim.set_mission(items)
            self.sim.set_current(cur)
            if speed is not None:
                # The operator's mission has no speed item at the resume point: command the
                # speed in force there (a MAV_CMD_DO_CHANGE_SPEED on the wire).
                self.sim.set_speed(speed)
            self.active = None
            self.events.append({"t_s": _f(t_apply), "type": "restore", "items": len(items), "current_seq": cur})

    # ------------------------------------------------------------------ one cycle
    def cycle(self, now: float) -> None:
        own = self.sim.own_state()
        for rep in self.sim.reports_due():
            self.tracker.update(rep, now, own)
        tracks = self.tracker.predict(now)
        op_cur = self.operator_current()
        if op_cur is None:
            return
        try:
            route = route_context(self.operator_items, op_cur, own, self.home, flavour=self.flavour)
        except ValueError:
            return
        if not route.waypoints:
            return
        decision = self.planner.decide(now=now, own=own, tracks=tracks, route=route)
        self.note_threats(now, decision)
        if decision.action != "none":
            self.decisions.append((now, decision))
        if decision.action == "avoid" and decision.plan is not None:
            plan = decision.plan
            spliced = splice_avoidance(self.operator_items, op_cur, plan, self.home, self.flavour,
                                       cruise_speed_mps=self.cfg.vehicle.cruise_speed_mps)
            self.avoidances += 1
            self.events.append({
                "t_s": _f(now), "type": "manoeuvre", "track_id": plan.threat_ids[0] if plan.threat_ids else None,
                "track_ids": list(plan.threat_ids), "t_cpa_s": _f(plan.t_cpa_s), "d_cpa_m": _f(plan.d_cpa_m),
                "manoeuvre": plan.manoeuvre.value, "waypoints": [_wp_dict(w) for w in plan.waypoints],
                "rejoin_index": plan.rejoin_index,
                "distance_to_first_m": _f(plan.distance_to_first_m), "time_to_first_s": _f(plan.time_to_first_s),
                "rate_of_turn_rad_s": _f(plan.rate_of_turn_rad_s), "manoeuvre_time_s": _f(plan.manoeuvre_time_s),
                "predicted_min_separation_m": _f(plan.predicted_min_separation_m), "feasible": plan.feasible,
                "level": decision.level.name.lower(),
            })
            self.pending = (now + self.delay, "upload", spliced)
        elif decision.action == "restore" and self.active is not None:
            reached = int(self.sim.current_seq) - 1
            items, cur = restore_mission(self.operator_items, self.active, reached)
            speed = self.active.restore_speed_mps
            self.pending = (now + self.delay, "restore", (items, cur, speed))
        elif decision.action == "restore" and self.pending is not None and self.pending[1] == "upload":
            self.pending = None  # the avoidance never took effect: nothing to hand back

    def note_threats(self, now: float, decision: Decision) -> None:
        seen: dict[tuple[bool, int], ThreatLevel] = {}
        for th in decision.threats:
            key = (th.is_radar, th.track_id)
            seen[key] = th.level
            if th.level > self.levels.get(key, ThreatLevel.NONE):
                self.events.append({
                    "t_s": _f(now), "type": "threat", "track_id": th.track_id, "is_radar": th.is_radar,
                    "level": th.level.name.lower(), "t_cpa_s": _f(th.t_cpa_s), "d_cpa_m": _f(th.d_cpa_m),
                    "horizontal_cpa_m": _f(th.horizontal_cpa_m), "vertical_cpa_m": _f(th.vertical_cpa_m),
                    "t_entry_s": _f(th.t_entry_s),
                })
        self.levels = seen
        if decision.level == ThreatLevel.NONE and self.overall != ThreatLevel.NONE:
            self.events.append({"t_s": _f(now), "type": "clear"})
        self.overall = decision.level

    # ------------------------------------------------------------------ run
    def run(self) -> FastSimResult:
        cycle_s = 1.0 / self.cfg.planner.cycle_hz
        duration = float(self.scenario.duration_s)
        t = 0.0
        k = 0
        self.cycle(t)
        while t < duration - 1e-9 and not self.sim.completed:
            t_next = min((k + 1) * cycle_s, duration)
            if self.pending is not None and self.pending[0] < t_next - 1e-9:
                self.sim.step(self.pending[0] - t)
                t = self.pending[0]
                self.apply_pending(t)
            self.sim.step(t_next - t)
            t = t_next
            k += 1
            own = self.sim.own_state()
            self.max_dev = max(self.max_dev, _distance_to_polyline((own.north_m, own.east_m), self.poly))
            self.apply_pending(t)
            if not self.sim.completed:
                self.cycle(t)
        summary = dict(self.sim.summary())
        summary["strategy"] = self.strategy
        summary["safety_radius_m"] = self.cfg.safety.radius_m
        summary["max_path_deviation_m"] = round(self.max_dev, 3)
        summary["avoidances"] = self.avoidances
        summary["tracker"] = dict(self.tracker.counters)
        return FastSimResult(summary=summary, truth_rows=list(self.sim.truth.rows),
                             events=self.events, decisions=self.decisions)


def run_scenario(
    scenario: Any,
    cfg: CompanionConfig | None = None,
    strategy: str | None = None,
    *,
    flavour: str = "ardupilot",
    transfer_delay_s: float = DEFAULT_TRANSFER_DELAY_S,
    record_truth: bool = True,
    planner: Planner | None = None,
) -> FastSimResult:
    """Fly ``scenario`` (a ``sim_vehicle.scenario.Scenario``) in fast time with the companion's
    core in the loop. ``strategy``: ``seed`` | ``optimal`` | ``none`` (None: the config's).
    ``transfer_delay_s``: sim time between a decision and the mission taking effect.
    ``record_truth`` False skips the truth rows (faster; the summary is unchanged).
    ``planner``: use this planner object instead of ``make_planner(cfg, strategy)`` (tests,
    experiments); it is driven exactly like the built-in ones.
    Deterministic: the same inputs give the same result."""
    if transfer_delay_s < 0 or not math.isfinite(transfer_delay_s):
        raise ValueError(f"transfer_delay_s must be a finite number >= 0, got {transfer_delay_s}")
    loop = _Loop(scenario, cfg or CompanionConfig(), strategy, flavour=flavour,
                 transfer_delay_s=transfer_delay_s, record_truth=record_truth, planner=planner)
    return loop.run()


__all__ = ["DEFAULT_TRANSFER_DELAY_S", "FastSimResult", "effective_config", "run_scenario"]
