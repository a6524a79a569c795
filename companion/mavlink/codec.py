"""MAVLink 2 codec: the only companion module that imports pymavlink.

Everything else in the companion sees the frozen, keyword-only dataclasses of
:mod:`companion.mavlink.messages`, with units in the field names (``lat_deg``, ``alt_m``,
``speed_mps``). Wire scalings (degE7, mm, cm/s, cdeg) are converted here and nowhere else.

Payload lengths follow MAVLink 2: a payload longer than our dialect's definition (a newer
autopilot's extension fields: PX4 1.16 sends MISSION_COUNT with 9 bytes where pymavlink 2.4.50
knows 5, MISSION_ACK 8 vs 4, MISSION_CURRENT 10 vs 6) is decoded with the unknown trailing bytes
ignored, and a zero-trimmed shorter payload is padded with zeros; the CRC covers the bytes as
received either way. MAVLink 1 frames carry no extensions and must not be longer than the
definition.

Two objects do the work:

* :class:`Sender` (one per link): owns the outgoing sequence counter, our system/component id
  and optional MAVLink 2 signing; ``encode(msg) -> bytes``.
* :class:`Parser` (one per peer): ``feed(data) -> list[Message]``. It does its own framing on
  top of pymavlink's ``decode`` so that garbage never stalls later packets: any byte span that
  does not verify (bad CRC, bad length, unknown message id, bad incompat flags) is skipped *one
  byte at a time* and the scan resumes at the next start marker, so a false start marker inside
  noise can delay a following packet until enough bytes arrive (at most one maximum frame, 280
  bytes) but never swallow it. pymavlink's own parser consumes a whole bogus frame instead.
  Everything skipped is counted in :class:`ParserStats`. For UDP the link passes
  ``end_of_datagram=True``: a frame never spans datagrams, so a frame cut short cannot reach into
  the next datagram's packet. (On a byte stream without a signing key, a *signed* frame cut short
  inside its 13-byte signature can still hide the start of the packet behind it, since the
  signature cannot be checked; with a key it is checked and the bytes are rescanned.)

**Traffic fast path.** ADSB_VEHICLE and OBSTACLE_DISTANCE_3D, the flood on a companion link,
are decoded without pymavlink when that gives the same answer: on a parser without a signing key,
unsigned MAVLink 2 frames (incompat flags 0) and MAVLink 1 ADSB_VEHICLE frames are checked (CRC
with the message's CRC extra, via ``fastcrc``) and unpacked straight from the buffer by
:mod:`companion.mavlink.fast_traffic`; signed frames, other flags, incomplete frames and every
other id take the general path above. Both paths build the messages with the same functions
(``_adsb_from_wire``, ``_obst3d_from_wire``: the scalings live there, once), and
``tests/link/test_traffic_fast_path.py`` decodes random streams both ways and compares messages,
counters and sequence bookkeeping.

We use the generated dialect module directly (``pymavlink.dialects.v20.ardupilotmega``), not
``mavutil``: no module-global dialect switching, no wall-clock polling, no god object.

``fastcrc``: pymavlink picks its CRC at import time (``x25crc = _x25crc_fast`` if ``fastcrc``
imports, else a pure-Python loop 2-3x slower overall); :func:`crc_implementation` reports which.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import operator
import struct
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as _mav

from companion.core.model import MissionItem
from companion.mavlink import fast_traffic as _fast

# --------------------------------------------------------------------------------------------
# The wire vocabulary (dataclasses and constants) lives in companion.mavlink.messages; it is
# re-exported here so that codec users need one import.
from companion.mavlink.messages import *  # noqa: F403
from companion.mavlink.messages import MESSAGE_TYPES, CommandLong, GenericMessage, Message  # noqa: F401

def command_name(command: int) -> str:
    entry = _mav.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"


def crc_implementation() -> str:
    """Which CRC-16/MCRF4XX pymavlink's dialect uses: ``'fastcrc'`` or ``'python'``."""
    return "fastcrc" if getattr(_mav, "mcrf4xx", None) is not None and _mav.x25crc is _mav._x25crc_fast else "python"


# --------------------------------------------------------------------------------------------
# Conversions

_U16_MAX = 0xFFFF
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1


class EncodeError(ValueError):
    """A message cannot be put on the wire (value out of the field's range, text too long)."""


def _deg_to_e7(value_deg: float, what: str) -> int:
    if not math.isfinite(value_deg):
        raise EncodeError(f"{what} must be finite, got {value_deg}")
    v = int(round(value_deg * 1e7))
    if not _I32_MIN <= v <= _I32_MAX:
        raise EncodeError(f"{what} out of int32 degE7 range: {value_deg}")
    return v


def _round_i(value: float, scale: float, lo: int, hi: int, what: str) -> int:
    if not math.isfinite(value):
        raise EncodeError(f"{what} must be finite, got {value}")
    v = int(round(value * scale))
    if not lo <= v <= hi:
        raise EncodeError(f"{what} out of range: {value}")
    return v


def _item_from_int(m: Any) -> MissionItem:
    return MissionItem(
        seq=m.seq, command=m.command, frame=m.frame, current=m.current, autocontinue=m.autocontinue,
        param1=m.param1, param2=m.param2, param3=m.param3, param4=m.param4,
        lat_deg=m.x / 1e7, lon_deg=m.y / 1e7, alt_m=m.z, mission_type=m.mission_type,
    )


def _item_from_float(m: Any) -> MissionItem:
    return MissionItem(
        seq=m.seq, command=m.command, frame=m.frame, current=m.current, autocontinue=m.autocontinue,
        param1=m.param1, param2=m.param2, param3=m.param3, param4=m.param4,
        lat_deg=float(m.x), lon_deg=float(m.y), alt_m=m.z, mission_type=m.mission_type,
    )


def _opt(v: int, unknown: int, scale: float) -> float | None:
    return None if v == unknown else v * scale


# msg id -> function(pymavlink message) -> dict of dataclass fields (header fields added later)
_DECODERS: dict[int, tuple[type[Message], Callable[[Any], dict[str, Any]]]] = {
    0: (Heartbeat, lambda m: dict(type=m.type, autopilot=m.autopilot, base_mode=m.base_mode,
                                  custom_mode=m.custom_mode, system_status=m.system_status,
                                  mavlink_version=m.mavlink_version)),
    1: (SysStatus, lambda m: dict(
        sensors_present=m.onboard_control_sensors_present, sensors_enabled=m.onboard_control_sensors_enabled,
        sensors_health=m.onboard_control_sensors_health, load_pct=m.load / 10.0,
        voltage_battery_v=_opt(m.voltage_battery, _U16_MAX, 1e-3), current_battery_a=_opt(m.current_battery, -1, 1e-2),
        battery_remaining_pct=None if m.battery_remaining == -1 else m.battery_remaining,
        drop_rate_comm_pct=m.drop_rate_comm / 100.0, errors_comm=m.errors_comm)),
    30: (Attitude, lambda m: dict(time_boot_ms=m.time_boot_ms, roll_rad=m.roll, pitch_rad=m.pitch, yaw_rad=m.yaw,
                                  rollspeed_radps=m.rollspeed, pitchspeed_radps=m.pitchspeed, yawspeed_radps=m.yawspeed)),
    33: (GlobalPositionInt, lambda m: dict(
        time_boot_ms=m.time_boot_ms, lat_deg=m.lat / 1e7, lon_deg=m.lon / 1e7, alt_amsl_m=m.alt / 1e3,
        relative_alt_m=m.relative_alt / 1e3, vn_mps=m.vx / 100.0, ve_mps=m.vy / 100.0, vd_mps=m.vz / 100.0,
        heading_deg=_opt(m.hdg, _U16_MAX, 0.01))),
    39: (MissionItemLegacy, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                           item=_item_from_float(m))),
    40: (MissionRequestLegacy, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                              seq=m.seq, mission_type=m.mission_type)),
    41: (MissionSetCurrent, lambda m: dict(target_system=m.target_system, target_component=m.target_component, seq=m.seq)),
    38: (MissionWritePartialList, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                                 start_index=m.start_index, end_index=m.end_index,
                                                 mission_type=m.mission_type)),
    42: (MissionCurrent, lambda m: dict(seq=m.seq, total=0 if m.total == MISSION_CURRENT_TOTAL_NO_MISSION else m.total,
                                        mission_state=m.mission_state, mission_mode=m.mission_mode)),
    43: (MissionRequestList, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                            mission_type=m.mission_type)),
    44: (MissionCount, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                      count=m.count, mission_type=m.mission_type)),
    45: (MissionClearAll, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                         mission_type=m.mission_type)),
    46: (MissionItemReached, lambda m: dict(seq=m.seq)),
    47: (MissionAck, lambda m: dict(target_system=m.target_system, target_component=m.target_component, type=m.type,
                                    mission_type=m.mission_type)),
    51: (MissionRequestInt, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                           seq=m.seq, mission_type=m.mission_type)),
    73: (MissionItemInt, lambda m: dict(target_system=m.target_system, target_component=m.target_component,
                                        item=_item_from_int(m))),
    74: (VfrHud, lambda m: dict(airspeed_mps=m.airspeed, groundspeed_mps=m.groundspeed, heading_deg=m.heading,
                                throttle_pct=m.throttle, alt_m=m.alt, climb_mps=m.climb)),
    76: (CommandLong, lambda m: dict(target_system=m.target_system, target_component=m.target_component, command=m.command,
                                     confirmation=m.confirmation, param1=m.param1, param2=m.param2, param3=m.param3,
                                     param4=m.param4, param5=m.param5, param6=m.param6, param7=m.param7)),
    77: (CommandAck, lambda m: dict(command=m.command, result=m.result, progress=m.progress,
                                    result_param2=m.result_param2, target_system=m.target_system,
                                    target_component=m.target_component)),
    242: (HomePosition, lambda m: dict(
        lat_deg=m.latitude / 1e7, lon_deg=m.longitude / 1e7, alt_amsl_m=m.altitude / 1e3, x_m=m.x, y_m=m.y, z_m=m.z,
        q=tuple(float(v) for v in m.q), approach_x_m=m.approach_x, approach_y_m=m.approach_y,
        approach_z_m=m.approach_z, time_usec=m.time_usec)),
    247: (Collision, lambda m: dict(src=m.src, threat_id=m.id, action=m.action, threat_level=m.threat_level,
                                    time_to_minimum_delta_s=m.time_to_minimum_delta,
                                    altitude_minimum_delta_m=m.altitude_minimum_delta,
                                    horizontal_minimum_delta_m=m.horizontal_minimum_delta)),
    253: (Statustext, lambda m: dict(severity=m.severity, text=_text(m.text), id=m.id, chunk_seq=m.chunk_seq)),
}


def _text(v: Any) -> str:
    if isinstance(v, (bytes, bytearray)):
        return bytes(v).split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(v)


# --------------------------------------------------------------------------------------------
# Traffic messages (ADSB_VEHICLE, OBSTACLE_DISTANCE_3D): one builder per message from the
# payload's wire-order values, used by both the general path (pymavlink's decoded object) and the
# fast path (companion.mavlink.fast_traffic: one struct unpack), so the scalings exist once and
# the two paths cannot disagree.

_ADSB = _mav.MAVLink_adsb_vehicle_message
_OBST3D = _mav.MAVLink_obstacle_distance_3d_message
#: Wire order of the payloads (pymavlink's ``ordered_fieldnames``); checked against the dialect
#: below, since the builders index the unpacked tuple by position.
_ADSB_WIRE = ("ICAO_address", "lat", "lon", "altitude", "heading", "hor_velocity", "ver_velocity", "flags",
              "squawk", "altitude_type", "callsign", "emitter_type", "tslc")
_OBST3D_WIRE = ("time_boot_ms", "x", "y", "z", "min_distance", "max_distance", "obstacle_id", "sensor_type", "frame")
if tuple(_ADSB.ordered_fieldnames) != _ADSB_WIRE or tuple(_OBST3D.ordered_fieldnames) != _OBST3D_WIRE:
    raise ImportError("pymavlink's ADSB_VEHICLE / OBSTACLE_DISTANCE_3D layout is not the one the codec knows")
_adsb_wire_values = operator.attrgetter(*_ADSB_WIRE)
_obst3d_wire_values = operator.attrgetter(*_OBST3D_WIRE)

# The two builders below install the instance dict of the frozen dataclass directly (see
# fast_traffic.check_fields: the dataclass __init__ costs more than decoding the frame); the
# field names they set are checked against the classes here, at import.
_fast.check_fields(AdsbVehicle, (
    "src_system", "src_component", "signed", "icao_address", "lat_deg", "lon_deg", "altitude_type", "alt_m",
    "heading_deg", "hor_velocity_mps", "ver_velocity_mps", "callsign", "emitter_type", "tslc_s", "flags", "squawk"))
_fast.check_fields(ObstacleDistance3d, (
    "src_system", "src_component", "signed", "time_boot_ms", "sensor_type", "frame", "obstacle_id", "x_m", "y_m",
    "z_m", "min_distance_m", "max_distance_m"))
_new = object.__new__
_set_adsb_dict = _fast.dict_setter(AdsbVehicle)
_set_obst3d_dict = _fast.dict_setter(ObstacleDistance3d)

#: Callsign (the fast path's raw bytes, or pymavlink's text) -> text. A busy sky has a few
#: hundred callsigns, each repeated every second; bounded (cleared when full) so that random
#: bytes cannot grow it.
_CALLSIGNS: dict[bytes | str, str] = {}
_CALLSIGNS_MAX = 4096


def _callsign(raw: bytes | str) -> str:
    # As pymavlink (2.4.50) turns a char array into text: up to the first NUL, decoded as ASCII
    # with replacement characters; the general path gets that text, the fast path the bytes.
    text = raw if isinstance(raw, str) else raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
    if len(_CALLSIGNS) >= _CALLSIGNS_MAX:
        _CALLSIGNS.clear()
    _CALLSIGNS[raw] = text
    return text


def _adsb_from_wire(w: tuple[Any, ...], src_system: int, src_component: int, signed: bool = False) -> AdsbVehicle:
    """ADSB_VEHICLE from its payload values in wire order. Scalings: lat/lon degE7, altitude mm,
    heading cdeg, horizontal and vertical velocity cm/s; the callsign ends at its first NUL.
    ``w`` comes from the fast path's struct unpack or from a pymavlink message (``_WIRE_DECODERS``)."""
    icao, lat, lon, alt, hdg, hvel, vvel, flags, squawk, alt_type, callsign, emitter, tslc = w
    text = _CALLSIGNS.get(callsign)
    msg = _new(AdsbVehicle)
    _set_adsb_dict(msg, {
        "src_system": src_system, "src_component": src_component, "signed": signed, "icao_address": icao,
        "lat_deg": lat / 1e7, "lon_deg": lon / 1e7, "altitude_type": alt_type, "alt_m": alt / 1e3,
        "heading_deg": hdg / 100.0, "hor_velocity_mps": hvel / 100.0, "ver_velocity_mps": vvel / 100.0,
        "callsign": _callsign(callsign) if text is None else text, "emitter_type": emitter, "tslc_s": tslc,
        "flags": flags, "squawk": squawk,
    })
    return msg


def _obst3d_from_wire(w: tuple[Any, ...], src_system: int, src_component: int,
                      signed: bool = False) -> ObstacleDistance3d:
    """OBSTACLE_DISTANCE_3D from its payload values in wire order (already SI: m, ms)."""
    t_ms, x, y, z, dmin, dmax, obstacle_id, sensor_type, frame = w
    msg = _new(ObstacleDistance3d)
    _set_obst3d_dict(msg, {
        "src_system": src_system, "src_component": src_component, "signed": signed, "time_boot_ms": t_ms,
        "sensor_type": sensor_type, "frame": frame, "obstacle_id": obstacle_id, "x_m": x, "y_m": y, "z_m": z,
        "min_distance_m": dmin, "max_distance_m": dmax,
    })
    return msg


#: msg id -> (wire values of a pymavlink message, builder): the general path's traffic decoders.
_WIRE_DECODERS: dict[int, tuple[Callable[[Any], tuple[Any, ...]], Callable[..., Message]]] = {
    246: (_adsb_wire_values, _adsb_from_wire),
    11037: (_obst3d_wire_values, _obst3d_from_wire),
}

#: The fast path's table (see companion.mavlink.fast_traffic): layout and CRC extra from the
#: dialect, the builders above.
FAST_TRAFFIC_SPECS: dict[int, _fast.TrafficSpec] = {
    cls.id: _fast.TrafficSpec(msg_id=cls.id, crc_extra=cls.crc_extra, unpacker=struct.Struct(cls.unpacker.format),
                              build=build)
    for cls, build in ((_ADSB, _adsb_from_wire), (_OBST3D, _obst3d_from_wire))
}
_FAST_TABLE = _fast.prepare(FAST_TRAFFIC_SPECS)


def _bytes_field(text: str, size: int, what: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > size:
        raise EncodeError(f"{what} is {len(raw)} bytes, at most {size} fit: {text!r}")
    return raw


def _mission_item_args(item: MissionItem) -> tuple[Any, ...]:
    return (item.seq, item.frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4)


def _to_pymavlink(msg: Message) -> Any:
    """Build the pymavlink message object for ``msg`` (wire units)."""
    M = _mav
    t = type(msg)
    if t is Heartbeat:
        return M.MAVLink_heartbeat_message(msg.type, msg.autopilot, msg.base_mode, msg.custom_mode,
                                           msg.system_status, msg.mavlink_version)
    if t is MissionItemInt:
        it = msg.item
        return M.MAVLink_mission_item_int_message(
            msg.target_system, msg.target_component, *_mission_item_args(it),
            _deg_to_e7(it.lat_deg, f"item {it.seq} lat_deg"), _deg_to_e7(it.lon_deg, f"item {it.seq} lon_deg"),
            it.alt_m, it.mission_type)
    if t is MissionItemLegacy:
        it = msg.item
        return M.MAVLink_mission_item_message(msg.target_system, msg.target_component, *_mission_item_args(it),
                                              it.lat_deg, it.lon_deg, it.alt_m, it.mission_type)
    if t is MissionRequestInt:
        return M.MAVLink_mission_request_int_message(msg.target_system, msg.target_component, msg.seq, msg.mission_type)
    if t is MissionRequestLegacy:
        return M.MAVLink_mission_request_message(msg.target_system, msg.target_component, msg.seq, msg.mission_type)
    if t is MissionCount:
        return M.MAVLink_mission_count_message(msg.target_system, msg.target_component, msg.count, msg.mission_type)
    if t is MissionRequestList:
        return M.MAVLink_mission_request_list_message(msg.target_system, msg.target_component, msg.mission_type)
    if t is MissionAck:
        return M.MAVLink_mission_ack_message(msg.target_system, msg.target_component, msg.type, msg.mission_type)
    if t is MissionWritePartialList:
        return M.MAVLink_mission_write_partial_list_message(msg.target_system, msg.target_component, msg.start_index,
                                                            msg.end_index, msg.mission_type)
    if t is MissionClearAll:
        return M.MAVLink_mission_clear_all_message(msg.target_system, msg.target_component, msg.mission_type)
    if t is MissionSetCurrent:
        return M.MAVLink_mission_set_current_message(msg.target_system, msg.target_component, msg.seq)
    if t is MissionCurrent:
        return M.MAVLink_mission_current_message(msg.seq, msg.total, msg.mission_state, msg.mission_mode)
    if t is MissionItemReached:
        return M.MAVLink_mission_item_reached_message(msg.seq)
    if t is CommandLong:
        return M.MAVLink_command_long_message(msg.target_system, msg.target_component, msg.command, msg.confirmation,
                                              msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                              msg.param6, msg.param7)
    if t is CommandAck:
        return M.MAVLink_command_ack_message(msg.command, msg.result, msg.progress, msg.result_param2,
                                             msg.target_system, msg.target_component)
    if t is GlobalPositionInt:
        hdg = _U16_MAX if msg.heading_deg is None else _round_i(msg.heading_deg % 360.0, 100, 0, 35999, "heading_deg")
        return M.MAVLink_global_position_int_message(
            msg.time_boot_ms, _deg_to_e7(msg.lat_deg, "lat_deg"), _deg_to_e7(msg.lon_deg, "lon_deg"),
            _round_i(msg.alt_amsl_m, 1e3, _I32_MIN, _I32_MAX, "alt_amsl_m"),
            _round_i(msg.relative_alt_m, 1e3, _I32_MIN, _I32_MAX, "relative_alt_m"),
            _round_i(msg.vn_mps, 100, -32768, 32767, "vn_mps"), _round_i(msg.ve_mps, 100, -32768, 32767, "ve_mps"),
            _round_i(msg.vd_mps, 100, -32768, 32767, "vd_mps"), hdg)
    if t is HomePosition:
        return M.MAVLink_home_position_message(
            _deg_to_e7(msg.lat_deg, "lat_deg"), _deg_to_e7(msg.lon_deg, "lon_deg"),
            _round_i(msg.alt_amsl_m, 1e3, _I32_MIN, _I32_MAX, "alt_amsl_m"), msg.x_m, msg.y_m, msg.z_m, list(msg.q),
            msg.approach_x_m, msg.approach_y_m, msg.approach_z_m, msg.time_usec)
    if t is AdsbVehicle:
        return M.MAVLink_adsb_vehicle_message(
            msg.icao_address, _deg_to_e7(msg.lat_deg, "lat_deg"), _deg_to_e7(msg.lon_deg, "lon_deg"),
            msg.altitude_type, _round_i(msg.alt_m, 1e3, _I32_MIN, _I32_MAX, "alt_m"),
            _round_i(msg.heading_deg % 360.0, 100, 0, 35999, "heading_deg"),
            _round_i(msg.hor_velocity_mps, 100, 0, _U16_MAX, "hor_velocity_mps"),
            _round_i(msg.ver_velocity_mps, 100, -32768, 32767, "ver_velocity_mps"),
            _bytes_field(msg.callsign, 9, "callsign"), msg.emitter_type, msg.tslc_s, msg.flags, msg.squawk)
    if t is ObstacleDistance3d:
        return M.MAVLink_obstacle_distance_3d_message(msg.time_boot_ms, msg.sensor_type, msg.frame, msg.obstacle_id,
                                                      msg.x_m, msg.y_m, msg.z_m, msg.min_distance_m, msg.max_distance_m)
    if t is Collision:
        return M.MAVLink_collision_message(msg.src, msg.threat_id, msg.action, msg.threat_level,
                                           msg.time_to_minimum_delta_s, msg.altitude_minimum_delta_m,
                                           msg.horizontal_minimum_delta_m)
    if t is Statustext:
        return M.MAVLink_statustext_message(msg.severity, _bytes_field(msg.text, 50, "STATUSTEXT text"), msg.id,
                                            msg.chunk_seq)
    if t is SysStatus:
        return M.MAVLink_sys_status_message(
            msg.sensors_present, msg.sensors_enabled, msg.sensors_health, _round_i(msg.load_pct, 10, 0, _U16_MAX, "load_pct"),
            _U16_MAX if msg.voltage_battery_v is None else _round_i(msg.voltage_battery_v, 1e3, 0, _U16_MAX - 1, "voltage_battery_v"),
            -1 if msg.current_battery_a is None else _round_i(msg.current_battery_a, 100, -32768, 32767, "current_battery_a"),
            -1 if msg.battery_remaining_pct is None else msg.battery_remaining_pct,
            _round_i(msg.drop_rate_comm_pct, 100, 0, _U16_MAX, "drop_rate_comm_pct"), msg.errors_comm, 0, 0, 0, 0)
    if t is Attitude:
        return M.MAVLink_attitude_message(msg.time_boot_ms, msg.roll_rad, msg.pitch_rad, msg.yaw_rad,
                                          msg.rollspeed_radps, msg.pitchspeed_radps, msg.yawspeed_radps)
    if t is VfrHud:
        return M.MAVLink_vfr_hud_message(msg.airspeed_mps, msg.groundspeed_mps, msg.heading_deg, msg.throttle_pct,
                                         msg.alt_m, msg.climb_mps)
    if t is GenericMessage:
        cls = _mav.mavlink_map.get(msg.msg_id)
        if cls is None:
            raise EncodeError(f"unknown message id {msg.msg_id}")
        return cls(**dict(msg.fields))
    raise EncodeError(f"no encoder for {t.__name__}")


def _generic(m: Any) -> GenericMessage:
    fields = tuple((name, getattr(m, name)) for name in m.get_fieldnames())
    return GenericMessage(msg_id=m.get_msgId(), name=m.get_type(), fields=fields)


def _from_pymavlink(m: Any) -> Message:
    hdr = m.get_header()
    wire = _WIRE_DECODERS.get(hdr.msgId)
    if wire is not None:
        values, build = wire
        return build(values(m), hdr.srcSystem, hdr.srcComponent, bool(m._signed))
    entry = _DECODERS.get(hdr.msgId)
    if entry is None:
        base = _generic(m)
        return GenericMessage(msg_id=base.msg_id, name=base.name, fields=base.fields,
                              src_system=hdr.srcSystem, src_component=hdr.srcComponent, signed=bool(m._signed))
    cls, conv = entry
    return cls(src_system=hdr.srcSystem, src_component=hdr.srcComponent, signed=bool(m._signed), **conv(m))


# --------------------------------------------------------------------------------------------
# Signing

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink 2 signing epoch


def signing_timestamp(unix_time_s: float) -> int:
    """MAVLink 2 signing timestamp (10 microsecond units since 2015-01-01) for a Unix time."""
    return max(0, int((unix_time_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def parse_signing_key(data: bytes, *, source: str = "signing key") -> bytes:
    """A 32-byte secret from a key file's contents: 32 raw bytes, or 64 hex characters
    (surrounding whitespace ignored). Raises ValueError naming ``source``."""
    stripped = data.strip()
    if len(stripped) == 64:
        try:
            return bytes.fromhex(stripped.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return bytes(data)
    raise ValueError(f"{source}: expected 32 raw bytes or 64 hex characters, got {len(data)} bytes")


# --------------------------------------------------------------------------------------------
# Sender


class Sender:
    """Encodes messages for one link: sequence counter, our ids, optional signing.

    ``signing_key`` (32 bytes) signs every MAVLink 2 packet; call :meth:`set_signing_time`
    with the wall clock before sending (the codec itself never reads a clock)."""

    def __init__(
        self,
        *,
        system_id: int,
        component_id: int,
        signing_key: bytes | None = None,
        link_id: int = 0,
        mavlink1: bool = False,
    ) -> None:
        if not (1 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(f"bad ids: system {system_id}, component {component_id}")
        self._mav = _mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mavlink1 = mavlink1
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("signing key must be 32 bytes")
            self._mav.signing.secret_key = bytes(signing_key)
            self._mav.signing.link_id = link_id & 0xFF
            self._mav.signing.sign_outgoing = True
        self.packets_sent = 0
        self.bytes_sent = 0

    @property
    def system_id(self) -> int:
        return self._mav.srcSystem

    @property
    def component_id(self) -> int:
        return self._mav.srcComponent

    @property
    def seq(self) -> int:
        """Sequence number the next packet will carry."""
        return self._mav.seq

    @property
    def signing(self) -> bool:
        return self._mav.signing.sign_outgoing

    def set_signing_time(self, unix_time_s: float) -> None:
        """Advance the signing timestamp to the wall clock (it never goes backwards)."""
        self._mav.signing.timestamp = max(self._mav.signing.timestamp, signing_timestamp(unix_time_s))

    def encode(self, msg: Message) -> bytes:
        """One packet for ``msg``; raises :class:`EncodeError` for values that do not fit."""
        pm = _to_pymavlink(msg)
        try:
            data = pm.pack(self._mav, force_mavlink1=self._mavlink1)
        except struct.error as exc:
            raise EncodeError(f"{type(msg).__name__}: {exc}") from None
        self._mav.seq = (self._mav.seq + 1) % 256
        self.packets_sent += 1
        self.bytes_sent += len(data)
        return data


# --------------------------------------------------------------------------------------------
# Parser

_STX_V1 = 0xFE
_STX_V2 = 0xFD
_SIGNED = 0x01
_MAX_FRAME = 10 + 255 + 2 + 13


@dataclass(kw_only=True)
class ParserStats:
    """Counters of one :class:`Parser` (mutable, read them any time)."""

    bytes_in: int = 0
    messages: int = 0
    garbage_bytes: int = 0  # bytes skipped while looking for a start marker
    bad_crc: int = 0  # candidate frames whose CRC did not match (noise, corruption)
    bad_frames: int = 0  # bad incompat flags or impossible length for the message id
    unknown_id: int = 0  # candidate frames with a message id the dialect does not know
    bad_signature: int = 0  # signed, CRC ok, signature wrong or replayed
    unsigned_rejected: int = 0  # signing enabled and the packet was not signed
    decode_errors: int = 0  # CRC ok but the payload did not unpack/convert
    seq_gaps: int = 0  # packets missed according to the senders' sequence numbers
    truncated_bytes: int = 0  # an incomplete frame left at the end of a datagram (discarded)

    def errors(self) -> int:
        return self.bad_crc + self.bad_frames + self.bad_signature + self.unsigned_rejected + self.decode_errors


class Parser:
    """Stream parser for the bytes of one peer. ``feed`` returns the messages completed by the
    new bytes, in order; it never raises on bad input.

    With ``signing_key`` set, only correctly signed packets are accepted, except message ids in
    ``allow_unsigned_ids`` (e.g. RADIO_STATUS, 109, which radios inject unsigned)."""

    def __init__(
        self,
        *,
        signing_key: bytes | None = None,
        allow_unsigned_ids: frozenset[int] = frozenset(),
        fast_traffic: bool = True,
    ) -> None:
        self._mav = _mav.MAVLink(None)
        # The traffic fast path (companion.mavlink.fast_traffic) decodes unsigned ADSB_VEHICLE /
        # OBSTACLE_DISTANCE_3D frames identically to the general path; with a signing key every
        # frame needs the signature rules, so it is off. ``fast_traffic=False`` is for the tests
        # that compare the two paths.
        self._fast = _FAST_TABLE if fast_traffic and signing_key is None else None
        self._buf = bytearray()
        self.stats = ParserStats()
        self._last_seq: dict[tuple[int, int], int] = {}
        self._signing = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("signing key must be 32 bytes")
            self._mav.signing.secret_key = bytes(signing_key)
            allowed = frozenset(allow_unsigned_ids)
            self._mav.signing.allow_unsigned_callback = lambda _mav_obj, msg_id: msg_id in allowed
            # pymavlink 2.4's check_signature records a stream's timestamp *before* checking the
            # signature, so one forged packet with a future timestamp makes every genuine packet
            # after it "old" (a denial of service on a signed link). Ours checks first.
            self._mav.check_signature = self._check_signature  # type: ignore[method-assign]
        self._check_crc_ourselves = bool(_mav.MAVLINK_IGNORE_CRC)  # MAV_IGNORE_CRC set in the environment

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """MAVLink 2 signature check: the SHA-256 signature first, then the timestamp rules (a
        stream's timestamps must increase; a new stream may be at most 60 s behind our time);
        state is updated only for a packet that passed both."""
        signing = self._mav.signing
        expected = hashlib.sha256(bytes(signing.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            return False
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        key = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                return False  # replayed or reordered
        elif timestamp + 6_000_000 < signing.timestamp:
            return False  # a "new" stream from more than a minute ago: a replay
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    def set_signing_time(self, unix_time_s: float) -> None:
        """Reject signed packets more than a minute older than this (new streams only)."""
        self._mav.signing.timestamp = max(self._mav.signing.timestamp, signing_timestamp(unix_time_s))

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes, *, end_of_datagram: bool = False) -> list[Message]:
        """Parse ``data``. ``end_of_datagram``: ``data`` is one whole UDP datagram, and a frame
        never spans datagrams, so an incomplete frame left at its end is discarded (counted in
        ``truncated_bytes``) instead of waiting for bytes that would belong to the next datagram.
        Without this a truncated frame could swallow the start of the next, valid, packet
        (e.g. a signed frame cut inside its signature, which is not checked without a key)."""
        out = self._feed(data, end_of_datagram)
        if end_of_datagram and self._buf:  # trailing bytes with no start marker at all
            self.stats.garbage_bytes += len(self._buf)
            self._buf.clear()
        return out

    def _feed(self, data: bytes, final: bool) -> list[Message]:
        st = self.stats
        st.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Message] = []
        n = len(buf)
        i = 0
        mavlink_map = _mav.mavlink_map
        fast = self._fast
        last_seq = self._last_seq
        while i < n:
            a = buf.find(b"\xfd", i)
            b = buf.find(b"\xfe", i)
            if a < 0 and b < 0:
                st.garbage_bytes += n - i
                i = n
                break
            j = a if b < 0 else b if a < 0 else min(a, b)
            st.garbage_bytes += j - i
            i = j
            if fast is not None:
                # A run of traffic frames (a datagram of ADS-B reports) in one tight loop; it
                # returns i unchanged for a frame that is not its to decode.
                k = _fast.scan(buf, i, fast, st, last_seq, out)
                if k != i:
                    i = k
                    continue
            if buf[i] == _STX_V2:
                if n - i < 10:
                    if final:  # cannot complete: skip the marker, scan on
                        st.truncated_bytes += 1
                        i += 1
                        continue
                    break
                plen = buf[i + 1]
                incompat = buf[i + 2]
                if incompat & ~_SIGNED:
                    st.bad_frames += 1
                    i += 1
                    continue
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
                total = 12 + plen + (13 if incompat & _SIGNED else 0)
                cls = mavlink_map.get(msg_id)
                # Any MAVLink 2 length is legal: longer = extension fields we do not know
                # (ignored), shorter = trailing zeros trimmed (padded back); the CRC decides.
                bad_len = False
                signed = bool(incompat & _SIGNED)
            else:
                if n - i < 6:
                    if final:
                        st.truncated_bytes += 1
                        i += 1
                        continue
                    break
                plen = buf[i + 1]
                msg_id = buf[i + 5]
                total = 8 + plen
                cls = mavlink_map.get(msg_id)
                bad_len = cls is not None and not (1 <= plen <= cls.unpacker.size)
                signed = False
            if cls is None:
                # Cannot verify a frame of an unknown id (no CRC_EXTRA): never consume it.
                st.unknown_id += 1
                i += 1
                continue
            if bad_len:
                st.bad_frames += 1
                i += 1
                continue
            if n - i < total:
                if final:  # the rest would be in the next datagram: this cannot be a frame
                    st.truncated_bytes += 1
                    i += 1
                    continue
                break  # wait for the rest of this candidate frame
            frame = buf[i : i + total]
            if self._check_crc_ourselves and not _crc_ok(frame, cls.crc_extra, signed):
                st.bad_crc += 1
                i += 1
                continue
            try:
                pm = self._mav.decode(frame)
            except _mav.MAVError as exc:
                text = exc.message
                if "CRC" in text:
                    st.bad_crc += 1
                    i += 1
                elif "signature" in text:
                    # CRC was fine: a genuine frame we refuse. Skip it, but rescan a signed
                    # frame's 13 signature bytes: a frame cut short inside its signature must
                    # not swallow the start of the packet behind it.
                    if signed:
                        st.bad_signature += 1
                        i += total - 13
                    else:
                        st.unsigned_rejected += 1
                        i += total
                else:
                    st.decode_errors += 1
                    i += 1
                continue
            except Exception:  # noqa: BLE001 - a malformed payload must not kill the link
                st.decode_errors += 1
                i += 1
                continue
            i += total
            try:
                msg = _from_pymavlink(pm)
            except Exception:  # noqa: BLE001
                st.decode_errors += 1
                continue
            hdr = pm.get_header()
            key = (hdr.srcSystem, hdr.srcComponent)
            last = last_seq.get(key)
            if last is not None:
                gap = (hdr.seq - last - 1) % 256
                if gap < 128:  # larger "gaps" are reorders/duplicates, not losses
                    st.seq_gaps += gap
            last_seq[key] = hdr.seq
            st.messages += 1
            out.append(msg)
        del buf[:i]
        if len(buf) > 4 * _MAX_FRAME:  # cannot happen with the loop above; belt and braces
            st.garbage_bytes += len(buf)
            buf.clear()
        return out


def _crc_ok(frame: bytearray, crc_extra: int, signed: bool) -> bool:
    end = len(frame) - (13 if signed else 0)
    crc = _mav.x25crc(frame[1 : end - 2])
    crc.accumulate(bytes([crc_extra]))
    return crc.crc == (frame[end - 2] | (frame[end - 1] << 8))


def message_id(kind: type[Message]) -> int:
    """MAVLink id of a message dataclass (for SET_MESSAGE_INTERVAL)."""
    return kind.MSG_ID

