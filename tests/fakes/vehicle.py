"""An in-process autopilot on loopback UDP for fast service tests with scripted faults.

``FakeVehicle`` speaks real MAVLink 2 bytes on 127.0.0.1, port 0: what it sends is packed by
pymavlink directly (:class:`PymavlinkEncoder`, not the companion's codec, so the service meets an
independent encoder); what it receives is decoded with companion.mavlink.codec's Parser,
answering every peer that has sent to it (like ``udpin``). The mission protocol is the scripted
ArduPilot-like ``FakeAutopilot`` of tests/mission_protocol (non-atomic uploads, home at seq 0);
the ownship flies a crude point-mass guidance toward the current mission item at
``speed_mps`` (no turn limits: the tests here are about what reaches the vehicle, not flying).
Sim time runs ``speedup`` times faster than wall time and is what ``time_boot_ms`` reports.

Faults, switchable at any time:

* ``mission_mode``: ``"normal"``; ``"nack"`` (every MISSION_COUNT / MISSION_WRITE_PARTIAL_LIST is answered with
  MAV_MISSION_ERROR and the stored mission is left alone); ``"silent"`` (mission-protocol
  messages are ignored: a vehicle that never answers).
* ``blackout``: the vehicle neither sends nor receives (a dead radio link).
* ``position_silent``: heartbeats continue but no GLOBAL_POSITION_INT (a dead telemetry stream).
* ``reboot()``: ``time_boot_ms`` starts again from ~0 (the mission store survives, as on
  ArduPilot, and the current item goes back to 1).

``traffic(t_s, own_ned)`` returns the surveillance messages due at sim time ``t_s`` (called at
1 Hz); ``extra_senders`` lets a test speak as other systems on the same socket.
"""

from __future__ import annotations

import asyncio
import math
import time as _time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink import codec
from companion.mavlink.codec import (
    AdsbVehicle,
    CommandAck,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    Message,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionItemLegacy,
    MissionRequestInt,
    MissionRequestLegacy,
    MissionRequestList,
    MissionSetCurrent,
    MissionWritePartialList,
    ObstacleDistance3d,
    Parser,
    Sender,
    Statustext,
)
from companion.core.geo import GeoOrigin, geodetic_to_local, local_to_geodetic
from companion.core.model import MissionItem
from tests.fakes.autopilot import HOME, FakeAutopilot

ORIGIN = GeoOrigin(lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg, alt_amsl_m=HOME.alt_m)
MISSION_KINDS = (MissionCount, MissionItemInt, MissionItemLegacy, MissionRequestInt, MissionRequestLegacy,
                 MissionRequestList, MissionClearAll, MissionSetCurrent, MissionWritePartialList)
ADSB_FLAGS_ALL = 0x01 | 0x02 | 0x04 | 0x08  # coords, altitude, heading, velocity valid
MAV_TYPE_FIXED_WING = 1


def operator_mission(points: list[tuple[float, float, float]]) -> list[MissionItem]:
    """Home (seq 0, frame 0) + NAV_WAYPOINTs at (north_m, east_m, alt_m) about ORIGIN."""
    items = [MissionItem(seq=0, frame=0, lat_deg=ORIGIN.lat_deg, lon_deg=ORIGIN.lon_deg, alt_m=ORIGIN.alt_amsl_m)]
    for i, (n, e, a) in enumerate(points, start=1):
        lat, lon, _ = local_to_geodetic(ORIGIN, n, e, a)
        items.append(MissionItem(seq=i, lat_deg=lat, lon_deg=lon, alt_m=a))
    return items


DEFAULT_MISSION = operator_mission([(0.0, 0.0, 100.0), (12000.0, 0.0, 100.0)])


def adsb_at(icao: int, north_m: float, east_m: float, alt_m: float, *, vn_mps: float = 0.0, ve_mps: float = 0.0,
            vu_mps: float = 0.0, callsign: str = "INTR", flags: int = ADSB_FLAGS_ALL) -> AdsbVehicle:
    """ADSB_VEHICLE for a position in the local frame (altitude above home -> AMSL)."""
    lat, lon, _ = local_to_geodetic(ORIGIN, north_m, east_m, alt_m)
    return AdsbVehicle(icao_address=icao, lat_deg=lat, lon_deg=lon, altitude_type=1,
                       alt_m=ORIGIN.alt_amsl_m + alt_m, heading_deg=math.degrees(math.atan2(ve_mps, vn_mps)) % 360.0,
                       hor_velocity_mps=math.hypot(vn_mps, ve_mps), ver_velocity_mps=vu_mps, callsign=callsign,
                       emitter_type=1, tslc_s=1, flags=flags)


def head_on(icao: int = 0xA1B2C3, *, start_north_m: float = 3500.0, speed_mps: float = 40.0,
            appear_s: float = 0.0) -> Callable[[float, Any], list[Message]]:
    """An intruder flying south along our track (at 100 m), heard from ``appear_s`` on."""

    def fn(t: float, _own: Any) -> list[Message]:
        if t < appear_s:
            return []
        return [adsb_at(icao, start_north_m - speed_mps * t, 0.0, 100.0, vn_mps=-speed_mps)]

    return fn


class FakeVehicle:
    def __init__(
        self,
        *,
        mission: list[MissionItem] | None = None,
        speedup: float = 1.0,
        speed_mps: float = 20.0,
        signing_key: bytes | None = None,
        traffic: Callable[[float, Any], list[Message]] | None = None,
        system_id: int = 1,
    ) -> None:
        self.ap = FakeAutopilot(mission=list(mission or DEFAULT_MISSION))
        self.speedup = speedup
        self.speed_mps = speed_mps
        self.sender = Sender(system_id=system_id, component_id=1, signing_key=signing_key)  # ids/key only
        self.encoder = PymavlinkEncoder(system_id=system_id, component_id=1, signing_key=signing_key)
        self._encoders: dict[int, PymavlinkEncoder] = {}
        self.parser = Parser(signing_key=signing_key)
        self.signing_key = signing_key
        self.traffic = traffic
        self.mission_mode = "normal"
        self.silent_after_items: int | None = None  # go "silent" after this many upload items
        self._items_seen = 0
        self.blackout = False
        self.position_silent = False
        self.pos = [0.0, 0.0, 100.0]  # north, east, alt (m) about ORIGIN
        self.vel = [0.0, 0.0, 0.0]
        self.received: list[tuple[float, Message]] = []  # (sim time, message) from peers
        self.mission_msgs_during_blackout = 0
        self.nacks_sent = 0
        self._peers: list[Any] = []
        self._boot_t0 = 0.0  # sim time at the last boot
        self._task: asyncio.Task[None] | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._t0 = 0.0
        self.port = 0

    # ------------------------------------------------------------------ time
    def sim_time(self) -> float:
        return (asyncio.get_running_loop().time() - self._t0) * self.speedup

    def time_boot_ms(self) -> int:
        return int((self.sim_time() - self._boot_t0) * 1000.0)

    def reboot(self) -> None:
        self._boot_t0 = self.sim_time()
        self.ap.current_seq = 1

    # ------------------------------------------------------------------ I/O
    async def start(self) -> int:
        loop = asyncio.get_running_loop()
        self._t0 = loop.time()
        owner = self

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                owner._datagram(data, addr)

        self._transport, _ = await loop.create_datagram_endpoint(Proto, local_addr=("127.0.0.1", 0))
        self.port = self._transport.get_extra_info("sockname")[1]
        self._task = loop.create_task(self._run())
        return self.port

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._transport is not None:
            self._transport.close()

    def connect_to(self, port: int) -> None:
        """Also send to a listener at 127.0.0.1:``port`` (a companion on ``udpin``)."""
        self._peers.append(("127.0.0.1", port))

    def send(self, msg: Message, sender: Sender | None = None) -> None:
        if self.blackout or self._transport is None:
            return
        if sender is None or sender is self.sender:
            enc = self.encoder
        else:
            enc = self._encoders.get(id(sender))
            if enc is None:
                enc = self._encoders[id(sender)] = PymavlinkEncoder.like(sender)
        data = enc.encode(msg)
        for addr in self._peers:
            self._transport.sendto(data, addr)

    def send_raw(self, data: bytes) -> None:
        if self._transport is not None:
            for addr in self._peers:
                self._transport.sendto(data, addr)

    def _datagram(self, data: bytes, addr: Any) -> None:
        if addr not in self._peers:
            self._peers.append(addr)
        if self.blackout:
            for m in self.parser.feed(data):
                if isinstance(m, MISSION_KINDS):
                    self.mission_msgs_during_blackout += 1
            return
        now = self.sim_time()
        for m in self.parser.feed(data):
            self.received.append((now, m))
            for out in self._handle(m, now):
                self.send(out)

    def _handle(self, m: Message, now: float) -> list[Message]:
        if isinstance(m, CommandLong):
            if m.command == 512 and int(m.param1) == HomePosition.MSG_ID:
                return [CommandAck(target_system=m.src_system, target_component=m.src_component, command=512,
                                   result=codec.MAV_RESULT_ACCEPTED), self.home_position()]
            if m.command in (511, 178):  # SET_MESSAGE_INTERVAL, DO_CHANGE_SPEED
                return [CommandAck(target_system=m.src_system, target_component=m.src_component, command=m.command,
                                   result=codec.MAV_RESULT_ACCEPTED)]
        if isinstance(m, MISSION_KINDS):
            if self.mission_mode == "silent":
                return []
            if self.silent_after_items is not None and isinstance(m, (MissionItemInt, MissionItemLegacy)):
                self._items_seen += 1
                if self._items_seen > self.silent_after_items:
                    self.mission_mode = "silent"  # mid-upload: ArduPilot has truncated already
                    self.silent_after_items = None
                    self._items_seen = 0
                    return []
            if self.mission_mode == "nack" and isinstance(m, (MissionCount, MissionWritePartialList)):
                self.nacks_sent += 1
                return [codec.MissionAck(target_system=m.src_system, target_component=m.src_component,
                                         type=codec.MAV_MISSION_ERROR)]
        return self.ap.handle(m, now)

    # ------------------------------------------------------------------ telemetry
    def home_position(self) -> HomePosition:
        return HomePosition(lat_deg=ORIGIN.lat_deg, lon_deg=ORIGIN.lon_deg, alt_amsl_m=ORIGIN.alt_amsl_m)

    def heartbeat(self) -> Heartbeat:
        return Heartbeat(type=MAV_TYPE_FIXED_WING, autopilot=codec.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=217,
                         custom_mode=10, system_status=codec.MAV_STATE_ACTIVE)

    def global_position(self) -> GlobalPositionInt:
        lat, lon, _ = local_to_geodetic(ORIGIN, self.pos[0], self.pos[1], self.pos[2])
        return GlobalPositionInt(time_boot_ms=self.time_boot_ms(), lat_deg=lat, lon_deg=lon,
                                 alt_amsl_m=ORIGIN.alt_amsl_m + self.pos[2], relative_alt_m=self.pos[2],
                                 vn_mps=self.vel[0], ve_mps=self.vel[1], vd_mps=-self.vel[2])

    def _guide(self, dt: float) -> None:
        """Fly at speed_mps toward the current item; sequence within 30 m (crude, no turn limit)."""
        mission = self.ap.mission
        seq = self.ap.current_seq
        if not (1 <= seq < len(mission)):
            self.vel = [0.0, 0.0, 0.0]
            return
        item = mission[seq]
        if item.command != 16:  # not a NAV_WAYPOINT: skip it
            self.ap.current_seq = min(seq + 1, len(mission) - 1) if seq + 1 < len(mission) else seq
            return
        n, e, _ = geodetic_to_local(ORIGIN, item.lat_deg, item.lon_deg, 0.0)
        d = [n - self.pos[0], e - self.pos[1], item.alt_m - self.pos[2]]
        dist = math.sqrt(sum(x * x for x in d))
        if dist < 30.0 and seq + 1 < len(mission):
            self.ap.current_seq = seq + 1
        k = self.speed_mps / max(dist, 1e-6)
        self.vel = [d[0] * k, d[1] * k, max(-4.0, min(5.0, d[2] * k))]
        if dist > 1e-6:
            step = min(1.0, self.speed_mps * dt / dist)
            self.pos = [self.pos[i] + d[i] * step for i in range(3)]

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        last = self.sim_time()
        next_hb = next_cur = next_traffic = 0.0
        while True:
            await asyncio.sleep(0.1 / self.speedup if self.speedup > 1 else 0.1)
            now = self.sim_time()
            self._guide(now - last)
            last = now
            for out in self.ap.poll(now):
                self.send(out)
            if self.blackout:
                continue
            wall = loop.time()
            if wall >= next_hb:
                next_hb = wall + 1.0
                self.send(self.heartbeat())
            if not self.position_silent:
                self.send(self.global_position())
            if now >= next_cur:
                next_cur = now + 0.5
                self.send(self.ap._current())
            if self.traffic is not None and now >= next_traffic:
                next_traffic = now + 1.0
                for m in self.traffic(now, tuple(self.pos)):
                    self.send(m)


# --------------------------------------------------------------------------------------------
# Encoding with pymavlink directly (not the companion's codec): the service under test meets an
# independent encoder, so a symmetric bug in our codec cannot hide.


def _deg_e7(x: float) -> int:
    return int(round(x * 1e7))


class PymavlinkEncoder:
    """Our message dataclasses -> bytes, packed by pymavlink (MAVLink 2, optional signing)."""

    def __init__(self, *, system_id: int, component_id: int, signing_key: bytes | None = None) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if signing_key is not None:
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.link_id = 0
            self.mav.signing.sign_outgoing = True
            # 10 microsecond units since 2015-01-01 (the MAVLink signing epoch)
            self.mav.signing.timestamp = int((_time.time() - 1420070400) * 100000)

    @classmethod
    def like(cls, sender: Sender) -> "PymavlinkEncoder":
        """An encoder with the ids and signing key of a codec ``Sender`` (test senders)."""
        sig = sender._mav.signing  # noqa: SLF001 - read the key the test gave its sender
        key = sig.secret_key if sig.sign_outgoing else None
        return cls(system_id=sender.system_id, component_id=sender.component_id, signing_key=key)

    def encode(self, msg: Message) -> bytes:
        mav = self.mav
        if mav.signing.sign_outgoing:
            mav.signing.timestamp = max(mav.signing.timestamp, int((_time.time() - 1420070400) * 100000))
        return self._build(msg).pack(mav)

    def _build(self, msg: Message) -> Any:  # noqa: C901 - one branch per message type
        mav = self.mav
        if isinstance(msg, Heartbeat):
            return mav.heartbeat_encode(msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status,
                                        msg.mavlink_version)
        if isinstance(msg, GlobalPositionInt):
            hdg = 65535 if msg.heading_deg is None else int(round(msg.heading_deg * 100)) % 36000
            return mav.global_position_int_encode(msg.time_boot_ms, _deg_e7(msg.lat_deg), _deg_e7(msg.lon_deg),
                                                  int(round(msg.alt_amsl_m * 1000)), int(round(msg.relative_alt_m * 1000)),
                                                  int(round(msg.vn_mps * 100)), int(round(msg.ve_mps * 100)),
                                                  int(round(msg.vd_mps * 100)), hdg)
        if isinstance(msg, HomePosition):
            return mav.home_position_encode(_deg_e7(msg.lat_deg), _deg_e7(msg.lon_deg), int(round(msg.alt_amsl_m * 1000)),
                                            msg.x_m, msg.y_m, msg.z_m, list(msg.q), msg.approach_x_m, msg.approach_y_m,
                                            msg.approach_z_m, msg.time_usec)
        if isinstance(msg, MissionCurrent):
            return mav.mission_current_encode(msg.seq, msg.total, msg.mission_state, msg.mission_mode)
        if isinstance(msg, MissionCount):
            return mav.mission_count_encode(msg.target_system, msg.target_component, msg.count, msg.mission_type)
        if isinstance(msg, MissionAck):
            return mav.mission_ack_encode(msg.target_system, msg.target_component, msg.type, msg.mission_type)
        if isinstance(msg, MissionRequestInt):
            return mav.mission_request_int_encode(msg.target_system, msg.target_component, msg.seq, msg.mission_type)
        if isinstance(msg, MissionRequestLegacy):
            return mav.mission_request_encode(msg.target_system, msg.target_component, msg.seq, msg.mission_type)
        if isinstance(msg, (MissionItemInt, MissionItemLegacy)):
            it = msg.item
            args = (msg.target_system, msg.target_component, it.seq, it.frame, it.command, it.current, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4)
            if isinstance(msg, MissionItemInt):
                return mav.mission_item_int_encode(*args, _deg_e7(it.lat_deg), _deg_e7(it.lon_deg), it.alt_m, it.mission_type)
            return mav.mission_item_encode(*args, it.lat_deg, it.lon_deg, it.alt_m, it.mission_type)
        if isinstance(msg, CommandAck):
            return mav.command_ack_encode(msg.command, msg.result, msg.progress, msg.result_param2, msg.target_system,
                                          msg.target_component)
        if isinstance(msg, AdsbVehicle):
            return mav.adsb_vehicle_encode(msg.icao_address, _deg_e7(msg.lat_deg), _deg_e7(msg.lon_deg), msg.altitude_type,
                                           int(round(msg.alt_m * 1000)), int(round(msg.heading_deg * 100)) % 36000,
                                           int(round(msg.hor_velocity_mps * 100)), int(round(msg.ver_velocity_mps * 100)),
                                           msg.callsign.encode()[:9], msg.emitter_type, msg.tslc_s, msg.flags, msg.squawk)
        if isinstance(msg, ObstacleDistance3d):
            return mav.obstacle_distance_3d_encode(msg.time_boot_ms, msg.sensor_type, msg.frame, msg.obstacle_id,
                                                   msg.x_m, msg.y_m, msg.z_m, msg.min_distance_m, msg.max_distance_m)
        if isinstance(msg, Statustext):
            return mav.statustext_encode(msg.severity, msg.text.encode()[:50], msg.id, msg.chunk_seq)
        raise TypeError(f"FakeVehicle cannot encode {type(msg).__name__} with pymavlink (add it here)")
