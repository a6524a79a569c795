"""The whole simulated vehicle, pure: dynamics + guidance + mission + traffic + truth.

:class:`VehicleSim` is what both harnesses drive: the MAVLink endpoint (``sim-vehicle``) and the
companion's in-process fast-time simulator. It has no sockets and no clock: ``step(dt_s)``
advances sim time in fixed 50 Hz integration steps.

Navigation by mode:

- ``AUTO``: fly the stored mission from the current item. DO_CHANGE_SPEED executes at once
  and sequencing moves on; NAV_TAKEOFF counts as reached at once (the vehicle starts airborne;
  its altitude becomes the target altitude); NAV_WAYPOINT is flown as a leg from the previous
  waypoint (or from where the vehicle was when the item was made current) with cross-track
  feedback; NAV_LOITER_UNLIM loiters there for ever; NAV_RETURN_TO_LAUNCH loiters over home.
  After the last item the mission is complete and the vehicle loiters about the last waypoint
  (still in AUTO, MISSION_CURRENT state COMPLETE).
- ``LOITER`` (PX4: HOLD): loiter about the position where the mode was entered.
- ``GUIDED``: loiter where entered until :meth:`guided_goto` gives a target; fly there, loiter.
- ``RTL``: fly to home at the current altitude and loiter over it.

What an upload does to the target being flown (the flavour rules, see ``mission_store``):
ArduPilot fixed wing (Plane) keeps flying the item it had loaded until it reaches it, then
continues with the *stored* mission at the next index; ArduPilot multirotor (Copter) restarts
the current item if its content changed; PX4 reloads the (possibly newly flagged) current item.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from companion.core.geo import GeoOrigin
from companion.core.model import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MissionItem,
    OwnState,
    TrafficReport,
)
from sim_vehicle import dynamics, guidance
from sim_vehicle.dynamics import VehicleParams, VehicleState
from sim_vehicle.guidance import Leg
from sim_vehicle.mission_store import Flavour, MissionStore, scenario_mission_items
from sim_vehicle.scenario import Scenario
from sim_vehicle.traffic import TrafficModel
from sim_vehicle.truth import TruthRecorder

DT_S = 0.02  # fixed integration step: 50 Hz of sim time
MODES: tuple[str, ...] = ("AUTO", "GUIDED", "LOITER", "RTL")

# MISSION_STATE (MAVLink common.xml)
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5


@dataclass(frozen=True, kw_only=True)
class SimEvent:
    """Something notable for the wire: ``reached`` (a mission item, ``seq``) or ``text``
    (a STATUSTEXT with a MAV_SEVERITY ``severity``)."""

    t_s: float
    kind: Literal["reached", "text"]
    seq: int = -1
    text: str = ""
    severity: int = 6  # MAV_SEVERITY_INFO


@dataclass(frozen=True, kw_only=True)
class _Nav:
    """The target being flown: a leg to a waypoint or a loiter about a point."""

    kind: Literal["leg", "loiter"]
    seq: int | None  # the mission item, None outside a mission
    item: MissionItem | None  # the loaded copy of that item
    leg: Leg | None = None
    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0
    acceptance_radius_m: float = 0.0
    final: bool = False  # last positional item: a multirotor stops there


class VehicleSim:
    """Pure simulated vehicle; see the module doc. ``flavour`` is ``ardupilot`` or ``px4``."""

    def __init__(self, scenario: Scenario, flavour: Flavour = "ardupilot", *, keep_truth_rows: bool = True,
                 truth_vertical_gates_m: tuple[float, ...] = (), start_mode: str = "AUTO",
                 fast_forward: bool = True) -> None:
        if start_mode not in MODES:
            raise ValueError(f"start_mode must be one of {MODES}, got {start_mode!r}")
        self.scenario = scenario
        self.flavour: Flavour = flavour
        self.origin: GeoOrigin = scenario.origin
        self.params = VehicleParams.from_spec(scenario.vehicle)
        s = scenario.vehicle.start
        speed0 = s.speed_mps if s.speed_mps is not None else scenario.vehicle.cruise_speed_mps
        self.state = VehicleState(
            t_s=0.0, north_m=s.north_m, east_m=s.east_m, alt_m=s.alt_m,
            heading_rad=math.radians(s.heading_deg) % (2 * math.pi), speed_mps=speed0,
        )
        self.traffic = TrafficModel(scenario)
        self.truth = TruthRecorder(scenario, keep_rows=keep_truth_rows, vertical_gates_m=truth_vertical_gates_m)
        self._truth_index = self.truth.index_of(self.traffic.ids)  # spec order -> recorder slots
        self.store = MissionStore(scenario.origin, flavour, scenario_mission_items(scenario, flavour))
        self.mode = start_mode
        if start_mode != "AUTO" and flavour == "ardupilot":
            self.store.current_seq = 0  # ArduPilot: no current nav command until AUTO starts the mission
        self.armed = True
        self.speed_target_mps = scenario.vehicle.cruise_speed_mps
        self.completed = False
        self.completed_t_s: float | None = None
        self.transfer_open = False  # a mission upload is in progress (set by the mission server)
        self.mission_end_during_upload_t_s: list[float] = []  # sim times the mission ran out under an upload
        # sim seconds spent flying toward the last *stored* item while an upload was open: the
        # ArduPilot non-atomic window (reaching that item then would end the mission)
        self.last_item_under_upload_s = 0.0
        self._events: list[SimEvent] = []
        self._reports_t_s = -0.01  # reports due in (t_prev, t]; the first batch includes t = 0
        self._acc_s = 0.0
        # Steady flight is advanced in batches (:meth:`_steady_steps`, the same numbers); False
        # integrates every step one at a time (the reference the tests compare against).
        self.fast_forward = fast_forward
        self.steady_steps = 0  # integration steps advanced in batches so far
        self._progress_memo: tuple[VehicleState, guidance.Leg, guidance.LegProgress] | None = None
        self._nav: _Nav = self._loiter_here(None)
        if self.mode == "AUTO":
            self._load_current(leg_from=None)
        self._record_truth()

    # ------------------------------------------------------------------ time

    @property
    def t_s(self) -> float:
        return self.state.t_s

    def step(self, dt_s: float) -> None:
        """Advance sim time by ``dt_s`` in fixed :data:`DT_S` steps (a remainder carries over)."""
        if dt_s < 0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s}")
        self._acc_s += dt_s
        n = 0
        while self._acc_s >= DT_S - 1e-9:
            self._acc_s -= DT_S
            n += 1
        done = self._steady_steps(n) if n >= 2 and self.fast_forward else 0
        for _ in range(n - done):
            self._substep()

    def _steady_steps(self, n: int) -> int:
        """Advance ``n`` integration steps at once when they are steady flight, else none; returns
        how many were advanced (``n`` or 0).

        Steady: a fixed wing on a leg whose one step changes nothing but its position (heading,
        speed, bank, climb, turn rate and altitude come out bit-identical) and whose cross-track
        error is the same at every one of the ``n`` positions, none of which reaches the leg's
        end. Then guidance gives the same command at every step, each step adds the same
        increments, and the positions are running sums of them: the same additions in the same
        order as :meth:`_substep` makes, so the same numbers (``tests/sim_vehicle/test_steady_steps.py``
        compares every field of the summaries both ways). Truth is recorded for every step, in one
        batch. In practice: a straight leg along a grid axis (the encounter sets' due-north leg,
        a cross-track of exactly zero); any other leg rounds its cross-track differently from step
        to step and is integrated one step at a time as before."""
        nav = self._nav
        if nav.kind != "leg" or nav.leg is None or self.params.multirotor or self.transfer_open:
            return 0
        leg = nav.leg
        s = self.state
        if leg.length_m < 1e-6:
            return 0
        incs = dynamics.steady_increments(s, self._command(), self.params, DT_S)
        if incs is None:
            return 0
        d_n, d_e = incs
        # The positions after each step: running sums of one step's increments (add.accumulate
        # adds left to right, as the step-by-step integration does).
        inc = np.empty(n + 1)
        inc[0] = s.north_m
        inc[1:] = d_n
        north = np.add.accumulate(inc)[1:]
        inc[0] = s.east_m
        inc[1:] = d_e
        east = np.add.accumulate(inc)[1:]
        inc[0] = s.t_s
        inc[1:] = DT_S
        t = np.add.accumulate(inc)[1:]
        cross, along = guidance.leg_offsets(leg, north, east)
        if not bool(np.all(cross == guidance.leg_progress(s, leg).cross_track_m)):
            return 0
        # No step may reach the leg's end (sequencing is per step): a metre's allowance for the
        # difference between numpy's and math's hypot.
        to_go = np.hypot(leg.to_north_m - north, leg.to_east_m - east)
        if bool(np.any(to_go <= nav.acceptance_radius_m + 1.0)) or bool(np.any(along >= leg.length_m - 1.0)):
            return 0
        self._record_truth_steps(t, north, east, s)
        self.state = VehicleState(
            t_s=float(t[-1]), north_m=float(north[-1]), east_m=float(east[-1]), alt_m=s.alt_m,
            heading_rad=s.heading_rad, speed_mps=s.speed_mps, bank_rad=s.bank_rad, climb_mps=s.climb_mps,
            turn_rate_rad_s=s.turn_rate_rad_s,
        )
        self._progress_memo = None
        self.steady_steps += n
        return n

    def _record_truth_steps(self, t: np.ndarray, north: np.ndarray, east: np.ndarray, s: VehicleState) -> None:
        """:meth:`_record_truth` for each of the ``(k,)`` steady steps at once (altitude, speed and
        heading those of ``s``)."""
        tr = self.traffic
        if tr.piecewise:
            pos = np.stack([tr.positions_all(float(x)) for x in t])
        else:
            pos = tr.positions_over(t)
        present = tr.present_over(t)
        self.truth.record_steps(t, north, east, s.alt_m, s.speed_mps, s.heading_rad, self.store.current_seq,
                                tr.ids, pos, present, index=self._truth_index)

    def _substep(self) -> None:
        if self.transfer_open and self.mode == "AUTO" and not self.completed and self._nav.seq is not None \
                and self._nav.seq >= self.store.count - 1:
            self.last_item_under_upload_s += DT_S
        cmd = self._command()
        self.state = dynamics.step(self.state, cmd, self.params, DT_S)
        self._sequence()
        self._record_truth()

    def _record_truth(self) -> None:
        # Same as traffic.truth(t) + truth.record(...), without re-deriving the slot of every
        # target on every 50 Hz step (the profile's largest single cost).
        t = self.state.t_s
        tr = self.traffic
        mask = tr.present(t)
        pos = tr.positions_all(t)
        if mask is tr.all_present:
            self.truth.record(self.state, self.store.current_seq, tr.ids, pos, index=self._truth_index)
        else:
            self.truth.record(self.state, self.store.current_seq, tr.ids[mask], pos[mask], index=self._truth_index[mask])

    def finished(self, linger_s: float) -> bool:
        """True once the scenario's duration has passed, or ``linger_s`` after completion."""
        if self.state.t_s >= self.scenario.duration_s - 1e-9:
            return True
        return self.completed_t_s is not None and self.completed and self.state.t_s >= self.completed_t_s + linger_s

    # ------------------------------------------------------------------ state out

    def own_state(self) -> OwnState:
        s = self.state
        return OwnState(
            t_s=s.t_s, north_m=s.north_m, east_m=s.east_m, alt_m=s.alt_m,
            v_north_mps=s.v_north_mps, v_east_mps=s.v_east_mps, v_up_mps=s.climb_mps,
        )

    def reports_due(self) -> list[TrafficReport]:
        """Traffic reports that fell due since the previous call (time order)."""
        t = self.state.t_s
        own = np.array([self.state.north_m, self.state.east_m, -self.state.alt_m])
        reps = self.traffic.reports(self._reports_t_s, t, own)
        self._reports_t_s = t
        return reps

    def pop_events(self) -> list[SimEvent]:
        ev, self._events = self._events, []
        return ev

    def _event(self, kind: Literal["reached", "text"], *, seq: int = -1, text: str = "", severity: int = 6) -> None:
        self._events.append(SimEvent(t_s=self.state.t_s, kind=kind, seq=seq, text=text, severity=severity))

    @property
    def mission_state(self) -> int:
        if not self.store.has_mission:
            return MISSION_STATE_NO_MISSION
        if self.completed:
            return MISSION_STATE_COMPLETE
        return MISSION_STATE_ACTIVE if self.mode == "AUTO" else MISSION_STATE_PAUSED

    @property
    def target_seq(self) -> int | None:
        """The mission item actually being flown (it can differ from ``current_seq`` after an
        ArduPilot fixed-wing upload)."""
        return self._nav.seq

    def summary(self) -> dict[str, Any]:
        summ = self.truth.summary(
            completed=self.completed, mission_uploads=self.store.uploads, final_mission=self.store.final_mission()
        )
        summ["mission_end_during_upload_t_s"] = list(self.mission_end_during_upload_t_s)
        summ["last_item_under_upload_s"] = round(self.last_item_under_upload_s, 2)
        return summ

    # ------------------------------------------------------------------ mission API

    @property
    def current_seq(self) -> int:
        return self.store.current_seq

    def mission_items(self) -> list[MissionItem]:
        return self.store.items()

    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the stored mission at once (a completed atomic upload; also the fast-time
        simulator's entry point). Items in wire numbering (ArduPilot: item 0 is home)."""
        self.store.set_mission(items)
        self._after_mission_change(reason=None)  # the mission server says what the autopilot says

    def begin_upload(self, count: int) -> None:
        """ArduPilot streaming upload: truncate now (non-atomic)."""
        self.store.begin_upload(count)
        self._after_mission_change(reason=None)

    def write_item(self, item: MissionItem) -> None:
        self.store.write_item(item)
        self._after_mission_change(reason=None)

    def finish_upload(self) -> None:
        self.store.finish_upload()
        self._after_mission_change(reason=None)

    def clear_mission(self) -> None:
        self.store.clear()
        self.completed = False
        self.completed_t_s = None
        if self.mode == "AUTO":
            self._load_current(leg_from=None)
        # No STATUSTEXT: neither ArduPilot nor PX4 says anything on MISSION_CLEAR_ALL.

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` current and fly to it from here (AUTO). False if ``seq`` is invalid.
        ArduPilot, on a DO item: a running mission starts the DO items up to the next nav item
        (``AP_Mission::advance_current_nav_cmd``), which becomes current."""
        do_items: list[MissionItem] = []
        if self.flavour == "ardupilot" and self.mode == "AUTO":
            i = max(seq, self.store.first_seq)
            while (it := self.store.item(i)) is not None and it.command == MAV_CMD_DO_CHANGE_SPEED:
                do_items.append(it)
                i += 1
        if not self.store.set_current(seq):
            return False
        for it in do_items:
            if it.param2 > 0:
                self.set_speed(it.param2)
        self.completed = False
        self.completed_t_s = None
        if self.mode == "AUTO":
            self._load_current(leg_from=None)
        return True

    def _after_mission_change(self, reason: str | None) -> None:
        if reason:
            self._event("text", text=reason)
        if self.mode != "AUTO" or self.completed and self.flavour == "ardupilot":
            return
        nav_item = self._nav.item
        cur = self.store.item(self.store.current_seq)
        if self.flavour == "px4" or self.params.multirotor:
            if self.completed or self._nav.seq != self.store.current_seq or cur is None or nav_item is None or not cur.same_content(nav_item):
                self.completed = False
                self.completed_t_s = None
                self._load_current(leg_from=None)
        # ArduPilot fixed wing: keep flying the loaded copy (Plane finishes the current item).

    # ------------------------------------------------------------------ modes

    def set_mode(self, mode: str) -> bool:
        """Switch flight mode (one of :data:`MODES`); False if unknown."""
        if mode not in MODES:
            return False
        if mode == self.mode:
            return True
        self.mode = mode
        if mode == "AUTO":
            self.store.start()
            self._load_current(leg_from=None)
        elif mode in ("LOITER", "GUIDED"):
            self._nav = self._loiter_here(None)
        elif mode == "RTL":
            self._nav = _Nav(kind="loiter", seq=None, item=None, north_m=0.0, east_m=0.0, alt_m=self.state.alt_m)
        self._event("text", text=f"Mode {mode}")
        return True

    def guided_goto(self, north_m: float, east_m: float, alt_m: float) -> None:
        """Fly to a point (GUIDED; switches to it), then loiter there."""
        if self.mode != "GUIDED":
            self.mode = "GUIDED"
            self._event("text", text="Mode GUIDED")
        s = self.state
        leg = Leg(from_north_m=s.north_m, from_east_m=s.east_m, to_north_m=north_m, to_east_m=east_m,
                  alt_m=alt_m, speed_mps=self.speed_target_mps)
        self._nav = _Nav(kind="leg", seq=None, item=None, leg=leg, north_m=north_m, east_m=east_m, alt_m=alt_m,
                         acceptance_radius_m=self.params.acceptance_radius_m, final=True)

    def set_speed(self, speed_mps: float) -> None:
        p = self.params
        self.speed_target_mps = min(max(speed_mps, p.min_speed_mps), p.max_speed_mps)
        if self._nav.leg is not None:
            from dataclasses import replace

            self._nav = replace(self._nav, leg=replace(self._nav.leg, speed_mps=self.speed_target_mps))

    # ------------------------------------------------------------------ navigation

    def _loiter_here(self, seq: int | None, item: MissionItem | None = None) -> _Nav:
        s = self.state
        return _Nav(kind="loiter", seq=seq, item=item, north_m=s.north_m, east_m=s.east_m, alt_m=s.alt_m)

    def _load_current(self, leg_from: tuple[float, float] | None) -> None:
        """Load the current item for AUTO, executing DO items and takeoff at once. ``leg_from``
        is the leg start (the previous waypoint); None starts the leg where the vehicle is."""
        store = self.store
        while True:
            seq = store.current_seq
            item = store.item(seq)
            if item is None or seq < store.first_seq:
                self._complete(leg_from)
                return
            if item.command == MAV_CMD_DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.set_speed(item.param2)
                self._next_or_complete(leg_from)
                if self.completed:
                    return
                continue
            if item.command == MAV_CMD_NAV_TAKEOFF:
                self._event("reached", seq=seq)
                self._next_or_complete(leg_from)
                if self.completed:
                    return
                continue
            if item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._nav = _Nav(kind="loiter", seq=seq, item=item, north_m=0.0, east_m=0.0, alt_m=self.state.alt_m)
                return
            north, east, alt = store.local_position(item)
            if item.command == MAV_CMD_NAV_LOITER_UNLIM:
                self._nav = _Nav(kind="loiter", seq=seq, item=item, north_m=north, east_m=east, alt_m=alt)
                return
            start = leg_from if leg_from is not None else (self.state.north_m, self.state.east_m)
            leg = Leg(from_north_m=start[0], from_east_m=start[1], to_north_m=north, to_east_m=east,
                      alt_m=alt, speed_mps=self.speed_target_mps)
            accept = item.param2 if item.param2 > 0 else self.params.acceptance_radius_m
            self._nav = _Nav(kind="leg", seq=seq, item=item, leg=leg, north_m=north, east_m=east, alt_m=alt,
                             acceptance_radius_m=accept, final=self._is_last_nav(seq))
            return

    def _is_last_nav(self, seq: int) -> bool:
        for s in range(seq + 1, self.store.count):
            it = self.store.item(s)
            if it is not None and it.command != MAV_CMD_DO_CHANGE_SPEED:
                return False
        return True

    def _next_or_complete(self, leg_from: tuple[float, float] | None) -> None:
        if self.store.current_seq + 1 >= self.store.count:
            self._complete(leg_from)
        else:
            self.store.advance()

    def _complete(self, at: tuple[float, float] | None) -> None:
        store = self.store
        if store.has_mission:
            store.current_seq = min(max(store.current_seq, store.first_seq), store.count - 1)
            if not self.completed:
                self.completed = True
                self.completed_t_s = self.state.t_s
                if self.transfer_open:
                    self.mission_end_during_upload_t_s.append(round(self.state.t_s, 2))
                self._event("text", text="Mission complete")
        s = self.state
        n, e = at if at is not None else (s.north_m, s.east_m)
        alt = self._nav.alt_m if self._nav.kind == "leg" else s.alt_m
        self._nav = _Nav(kind="loiter", seq=None, item=None, north_m=n, east_m=e, alt_m=alt)

    def _command(self) -> dynamics.ControlCommand:
        nav = self._nav
        if nav.kind == "leg" and nav.leg is not None:
            memo = self._progress_memo
            # the sequencing check after the last step measured this state on this leg already
            known = memo[2] if memo is not None and memo[0] is self.state and memo[1] is nav.leg else None
            return guidance.follow_leg(self.state, nav.leg, self.params, stop_at_end=nav.final, progress=known)
        return guidance.hold_position(
            self.state, north_m=nav.north_m, east_m=nav.east_m, alt_m=nav.alt_m,
            speed_mps=self.speed_target_mps, radius_m=self.params.loiter_radius_m, params=self.params,
        )

    def _sequence(self) -> None:
        nav = self._nav
        if nav.kind != "leg" or nav.leg is None:
            return
        progress = guidance.leg_progress(self.state, nav.leg)
        self._progress_memo = (self.state, nav.leg, progress)
        if not guidance.leg_reached(self.state, nav.leg, nav.acceptance_radius_m, progress):
            return
        here = (nav.north_m, nav.east_m)
        if nav.seq is None:  # a guided target
            self._nav = _Nav(kind="loiter", seq=None, item=None, north_m=nav.north_m, east_m=nav.east_m, alt_m=nav.alt_m)
            self._event("text", text="Reached guided destination")
            return
        self._event("reached", seq=nav.seq)
        # Continue with the *stored* mission after the item just flown (ArduPilot Plane may have
        # been flying a stale copy; the stored list is what counts from here on).
        self.store.current_seq = nav.seq
        self._next_or_complete(here)
        if not self.completed:
            self._load_current(leg_from=here)
