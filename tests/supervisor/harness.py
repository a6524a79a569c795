"""A scripted vehicle for the sans-I/O supervisor, in virtual time: no sockets, no sleeps.

``Bench`` owns a :class:`~companion.mavlink.supervisor.Supervisor` and a scripted vehicle: the
mission store is ``tests.fakes.autopilot.FakeAutopilot`` (ArduPilot-like non-atomic uploads, or
PX4 double-buffered), and around it a point-mass ownship flying north at ``speed_mps``
(simplification: it does not follow the mission geometry; these tests are about what the
supervisor puts on the vehicle and when, not about flying), HEARTBEAT at 1 Hz with
``custom_mode``, GLOBAL_POSITION_INT at 10 Hz (``time_boot_ms`` = vehicle time), MISSION_CURRENT
at 2 Hz, HOME_POSITION on request, ADS-B from ``traffic(t)`` at 1 Hz. Faults are switches:
``blackout``, ``position_silent``, ``mission_mode`` (``normal`` | ``nack`` | ``silent``),
``reboot()``, ``hooks_up`` (called with every message reaching the vehicle).

Messages travel with ``latency_s`` each way through one time-ordered queue.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from companion.config import CompanionConfig, config_from_dict
from companion.core.events import Event
from companion.core.geo import GeoOrigin, local_to_geodetic
from companion.core.model import MissionItem
from companion.mavlink import messages as m
from companion.mavlink.supervisor import Announce, Emit, Send, Supervisor, WriteState
from tests.fakes.autopilot import HOME, OUR_COMP, OUR_SYS, VEHICLE_COMP, VEHICLE_SYS, FakeAutopilot

ORIGIN = GeoOrigin(lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg, alt_amsl_m=HOME.alt_m)
PLANE_AUTO = 10
PLANE_RTL = 11


def route(points: list[tuple[float, float, float]], *, flavour: str = "ardupilot") -> list[MissionItem]:
    """Operator mission through local (north_m, east_m, alt_m) points (ArduPilot: home first)."""
    items: list[MissionItem] = []
    if flavour == "ardupilot":
        items.append(MissionItem(seq=0, frame=0, lat_deg=ORIGIN.lat_deg, lon_deg=ORIGIN.lon_deg, alt_m=ORIGIN.alt_amsl_m))
    for n, e, a in points:
        lat, lon, _ = local_to_geodetic(ORIGIN, n, e, a)
        items.append(MissionItem(seq=len(items), frame=6, lat_deg=lat, lon_deg=lon, alt_m=a))
    return items


NORTH_ROUTE = [(0.0, 0.0, 100.0), (2000.0, 0.0, 100.0), (4000.0, 0.0, 100.0), (6000.0, 0.0, 100.0)]


def head_on(icao: int = 0xA1B2C3, *, start_north_m: float = 3000.0, speed_mps: float = 40.0,
            src_system: int = VEHICLE_SYS, src_component: int = VEHICLE_COMP) -> Callable[[float], list[m.Message]]:
    def fn(t: float) -> list[m.Message]:
        north = start_north_m - speed_mps * t
        lat, lon, alt = local_to_geodetic(ORIGIN, north, 0.0, 100.0)
        return [m.AdsbVehicle(src_system=src_system, src_component=src_component, icao_address=icao,
                              lat_deg=lat, lon_deg=lon, alt_m=alt, heading_deg=180.0, hor_velocity_mps=speed_mps,
                              flags=0x0F)]
    return fn


def cfg(tmp_state: str = "unused-state.json", **sections: dict[str, Any]) -> CompanionConfig:
    data: dict[str, Any] = {"mission": {"state_file": tmp_state, "step_timeout_s": 0.5, "max_retries": 3},
                            "mavlink": {"heartbeat_timeout_s": 2.0}}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return config_from_dict(data)


class Bench:
    def __init__(
        self,
        config: CompanionConfig | None = None,
        *,
        flavour: str = "ardupilot",
        mission: list[MissionItem] | None = None,
        traffic: Callable[[float], list[m.Message]] | None = None,
        speed_mps: float = 20.0,
        custom_mode: int = PLANE_AUTO,
        latency_s: float = 0.01,
        planner: Any = None,
        recovered_mission: list[MissionItem] | None = None,
        recovered_resume_seq: int | None = None,
        **ap_kw: Any,
    ) -> None:
        self.cfg = config or cfg()
        self.flavour = flavour
        mission = mission if mission is not None else route(NORTH_ROUTE, flavour=flavour)
        self.ap = FakeAutopilot(flavour=flavour, mission=list(mission), **ap_kw)
        self.sup = Supervisor(self.cfg, planner=planner, recovered_mission=recovered_mission,
                              recovered_resume_seq=recovered_resume_seq)
        self.traffic = traffic
        self.speed_mps = speed_mps
        self.custom_mode = custom_mode
        self.latency_s = latency_s
        self.t = 0.0
        self.boot_offset_s = 0.0  # vehicle time = t - boot_offset_s
        self.blackout = False
        self.position_silent = False
        self.mission_mode = "normal"
        self.mission_state = 3  # MISSION_STATE_ACTIVE
        self.hooks_up: list[Callable[[m.Message, float], None]] = []
        self.up: list[tuple[float, m.Message]] = []  # everything the supervisor sent (even if lost)
        self.events: list[Event] = []
        self.announced: list[str] = []
        self.state_writes: list[WriteState] = []
        self.order: list[str] = []  # "state" / "mission:<type>" in the order they happened
        self._q: list[tuple[float, int, str, m.Message]] = []
        self._tie = itertools.count()
        self._next = {"hb": 0.0, "pos": 0.0, "cur": 0.0, "adsb": 0.5}
        self.north_m = 0.0

    # ------------------------------------------------------------------ vehicle side
    @property
    def vehicle_time_s(self) -> float:
        return self.t - self.boot_offset_s

    def reboot(self) -> None:
        """``time_boot_ms`` starts again from ~0; the mission store survives (ArduPilot)."""
        self.boot_offset_s = self.t
        self.ap.current_seq = 1 if self.flavour == "ardupilot" else 0

    def _from_vehicle(self, cls: type, **fields: Any) -> m.Message:
        return cls(src_system=VEHICLE_SYS, src_component=VEHICLE_COMP, **fields)

    def _down(self, msgs: list[m.Message]) -> None:
        for msg in msgs:
            if self.blackout:
                continue
            heapq.heappush(self._q, (self.t + self.latency_s, next(self._tie), "down", msg))

    def _vehicle_handle(self, msg: m.Message) -> list[m.Message]:
        for hook in self.hooks_up:
            hook(msg, self.t)
        if isinstance(msg, m.CommandLong) and msg.command == 512 and int(msg.param1) == 242:
            return [self._from_vehicle(m.CommandAck, command=512, result=0, target_system=OUR_SYS,
                                       target_component=OUR_COMP),
                    self._from_vehicle(m.HomePosition, lat_deg=ORIGIN.lat_deg, lon_deg=ORIGIN.lon_deg,
                                       alt_amsl_m=ORIGIN.alt_amsl_m)]
        if isinstance(msg, m.CommandLong) and msg.command in (511, 178, 176):
            if msg.command == 176:
                self.custom_mode = int(msg.param2)
            return [self._from_vehicle(m.CommandAck, command=msg.command, result=0, target_system=OUR_SYS,
                                       target_component=OUR_COMP)]
        mission_msg = isinstance(msg, (m.MissionCount, m.MissionItemInt, m.MissionItemLegacy, m.MissionRequestList,
                                       m.MissionRequestInt, m.MissionRequestLegacy, m.MissionClearAll,
                                       m.MissionSetCurrent, m.MissionAck)) or \
            (isinstance(msg, m.CommandLong) and msg.command in (224, 512))
        if mission_msg and self.mission_mode == "silent":
            return []
        if isinstance(msg, (m.MissionCount, m.MissionWritePartialList)) and self.mission_mode == "nack":
            return [self._from_vehicle(m.MissionAck, target_system=msg.src_system, target_component=msg.src_component,
                                       type=m.MAV_MISSION_ERROR)]
        return self.ap.handle(msg, self.t)

    def _ticks(self) -> None:
        t = self.t
        nx = self._next
        if t >= nx["hb"]:
            nx["hb"] = t + 1.0
            self._down([self._from_vehicle(m.Heartbeat, type=1, autopilot=12 if self.flavour == "px4" else 3,
                                           base_mode=217, custom_mode=self.custom_mode, system_status=4)])
        if t >= nx["pos"]:
            nx["pos"] = t + 0.1
            self.north_m = self.speed_mps * t
            if not self.position_silent:
                lat, lon, alt = local_to_geodetic(ORIGIN, self.north_m, 0.0, 100.0)
                self._down([self._from_vehicle(m.GlobalPositionInt, time_boot_ms=int(1000 * self.vehicle_time_s),
                                               lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, relative_alt_m=100.0,
                                               vn_mps=self.speed_mps)])
        if t >= nx["cur"]:
            nx["cur"] = t + 0.5
            total = len(self.ap.mission) - (1 if self.flavour == "ardupilot" else 0)
            self._down([self._from_vehicle(m.MissionCurrent, seq=self.ap.current_seq, total=total,
                                           mission_state=self.mission_state)])
        if t >= nx["adsb"]:
            nx["adsb"] = t + 1.0
            if self.traffic is not None:
                self._down(self.traffic(self.vehicle_time_s))

    def send_down(self, msg: m.Message, delay_s: float = 0.0) -> None:
        """Make the vehicle (or anyone on the link) send ``msg`` now (plus ``delay_s``)."""
        heapq.heappush(self._q, (self.t + self.latency_s + delay_s, next(self._tie), "down", msg))

    # ------------------------------------------------------------------ supervisor side
    def _actions(self, actions: list[Any]) -> None:
        for a in actions:
            if isinstance(a, Send):
                msg = replace(a.msg, src_system=OUR_SYS, src_component=OUR_COMP)
                self.up.append((self.t, msg))
                self.order.append(f"send:{type(msg).__name__}")
                if not self.blackout:
                    heapq.heappush(self._q, (self.t + self.latency_s, next(self._tie), "up", msg))
            elif isinstance(a, Emit):
                self.events.append(a.event)
            elif isinstance(a, Announce):
                self.announced.append(a.text)
            elif isinstance(a, WriteState):
                self.state_writes.append(a)
                self.order.append("state")

    def step(self) -> None:
        cands = [self._next["hb"], self._next["pos"], self._next["cur"], self._next["adsb"]]
        d = self.sup.deadline
        if d is not None:
            cands.append(d)
        if self._q:
            cands.append(self._q[0][0])
        if self.ap.deadline is not None:
            cands.append(self.ap.deadline)
        self.t = max(self.t, min(cands))
        while self._q and self._q[0][0] <= self.t:
            _, _, direction, msg = heapq.heappop(self._q)
            if direction == "up":
                if not self.blackout:
                    self._down(self._vehicle_handle(msg))
            elif not self.blackout:
                self._actions(self.sup.receive(msg, self.t))
        self._down(self.ap.poll(self.t))
        self._ticks()
        d = self.sup.deadline
        if d is not None and self.t >= d:
            self._actions(self.sup.poll(self.t))

    def run_until(self, pred: Callable[[], bool], limit_s: float, what: str) -> float:
        end = self.t + limit_s
        while not pred():
            assert self.t < end, f"no {what} within {limit_s} s (t={self.t:.1f}); events {self.kinds()}"
            self.step()
        return self.t

    def run_for(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end:
            self.step()

    def shutdown(self) -> None:
        self._actions(self.sup.shutdown(self.t))

    # ------------------------------------------------------------------ views
    def kinds(self) -> list[str]:
        return [e.TYPE for e in self.events]

    def of(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.TYPE == kind]

    def sent(self, cls: type, since: float = -1.0) -> list[m.Message]:
        return [msg for t, msg in self.up if isinstance(msg, cls) and t >= since]

    def commands(self, command: int, since: float = -1.0) -> list[m.CommandLong]:
        return [msg for msg in self.sent(m.CommandLong, since) if msg.command == command]  # type: ignore[misc]

    def holds(self, items: list[MissionItem] | tuple[MissionItem, ...]) -> bool:
        from companion.mavlink.mission_protocol import Flavour, compare_missions

        fl = Flavour.PX4 if self.flavour == "px4" else Flavour.ARDUPILOT
        return compare_missions(list(items), self.ap.mission, flavour=fl) is None
