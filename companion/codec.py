"""MAVLink 2 codec: the only companion module that imports pymavlink.

Everything else in the companion sees the frozen, keyword-only dataclasses defined here, with
units in the field names (``lat_deg``, ``alt_m``, ``speed_mps``). Wire scalings (degE7, mm,
cm/s, cdeg) are converted here and nowhere else.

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

We use the generated dialect module directly (``pymavlink.dialects.v20.ardupilotmega``), not
``mavutil``: no module-global dialect switching, no wall-clock polling, no god object.

``fastcrc``: pymavlink picks its CRC at import time (``x25crc = _x25crc_fast`` if ``fastcrc``
imports, else a pure-Python loop 2-3x slower overall); :func:`crc_implementation` reports which.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as _mav

from companion.model import MissionItem

# --------------------------------------------------------------------------------------------
# Constants the rest of the companion needs (re-exported so that nobody imports pymavlink).

MAV_TYPE_GCS = _mav.MAV_TYPE_GCS
MAV_TYPE_ONBOARD_CONTROLLER = _mav.MAV_TYPE_ONBOARD_CONTROLLER
MAV_AUTOPILOT_GENERIC = _mav.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_ARDUPILOTMEGA = _mav.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4 = _mav.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_INVALID = _mav.MAV_AUTOPILOT_INVALID
MAV_STATE_ACTIVE = _mav.MAV_STATE_ACTIVE
MAV_COMP_ID_AUTOPILOT1 = _mav.MAV_COMP_ID_AUTOPILOT1
MAV_COMP_ID_OBSTACLE_AVOIDANCE = _mav.MAV_COMP_ID_OBSTACLE_AVOIDANCE

MAV_CMD_DO_SET_MISSION_CURRENT = _mav.MAV_CMD_DO_SET_MISSION_CURRENT  # 224
MAV_CMD_SET_MESSAGE_INTERVAL = _mav.MAV_CMD_SET_MESSAGE_INTERVAL  # 511

MAV_RESULT_ACCEPTED = _mav.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = _mav.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = _mav.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = _mav.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = _mav.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS = _mav.MAV_RESULT_IN_PROGRESS

MAV_MISSION_ACCEPTED = _mav.MAV_MISSION_ACCEPTED  # 0
MAV_MISSION_ERROR = _mav.MAV_MISSION_ERROR  # 1
MAV_MISSION_UNSUPPORTED_FRAME = _mav.MAV_MISSION_UNSUPPORTED_FRAME  # 2
MAV_MISSION_UNSUPPORTED = _mav.MAV_MISSION_UNSUPPORTED  # 3
MAV_MISSION_NO_SPACE = _mav.MAV_MISSION_NO_SPACE  # 4
MAV_MISSION_INVALID = _mav.MAV_MISSION_INVALID  # 5
MAV_MISSION_INVALID_PARAM1 = _mav.MAV_MISSION_INVALID_PARAM1  # 6 .. 12 = PARAM7
MAV_MISSION_INVALID_PARAM7 = _mav.MAV_MISSION_INVALID_PARAM7
MAV_MISSION_INVALID_SEQUENCE = _mav.MAV_MISSION_INVALID_SEQUENCE  # 13
MAV_MISSION_DENIED = _mav.MAV_MISSION_DENIED  # 14
MAV_MISSION_OPERATION_CANCELLED = _mav.MAV_MISSION_OPERATION_CANCELLED  # 15

MAV_COLLISION_SRC_ADSB = _mav.MAV_COLLISION_SRC_ADSB
MAV_SEVERITY_WARNING = _mav.MAV_SEVERITY_WARNING
MAV_SEVERITY_INFO = _mav.MAV_SEVERITY_INFO


def mission_result_name(code: int) -> str:
    """``MAV_MISSION_RESULT`` code -> its name (``'MAV_MISSION_DENIED'``), or ``'code N'``."""
    entry = _mav.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"code {code}"


def command_result_name(code: int) -> str:
    """``MAV_RESULT`` code -> its name, or ``'code N'``."""
    entry = _mav.enums["MAV_RESULT"].get(code)
    return entry.name if entry is not None else f"code {code}"


def is_known_command(command: int) -> bool:
    """True if ``command`` is a MAV_CMD of the ardupilotmega dialect."""
    return command in _mav.enums["MAV_CMD"] and not _mav.enums["MAV_CMD"][command].name.endswith("_ENUM_END")


def command_name(command: int) -> str:
    entry = _mav.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"


def crc_implementation() -> str:
    """Which CRC-16/MCRF4XX pymavlink's dialect uses: ``'fastcrc'`` or ``'python'``."""
    return "fastcrc" if getattr(_mav, "mcrf4xx", None) is not None and _mav.x25crc is _mav._x25crc_fast else "python"


# --------------------------------------------------------------------------------------------
# Message dataclasses


@dataclass(frozen=True, kw_only=True)
class Message:
    """Base of every decoded/encodable message. ``src_system``/``src_component`` are the header
    ids of the sender, filled in by :class:`Parser` (ignored by :class:`Sender`, which uses its
    own). ``signed`` is True when the packet carried a signature that verified."""

    MSG_ID: ClassVar[int] = -1
    src_system: int = 0
    src_component: int = 0
    signed: bool = False


@dataclass(frozen=True, kw_only=True)
class Heartbeat(Message):
    MSG_ID: ClassVar[int] = 0
    type: int
    autopilot: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mavlink_version: int = 3


@dataclass(frozen=True, kw_only=True)
class SysStatus(Message):
    """Subset of SYS_STATUS; ``None`` where the vehicle reports "unknown"."""

    MSG_ID: ClassVar[int] = 1
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    load_pct: float = 0.0
    voltage_battery_v: float | None = None
    current_battery_a: float | None = None
    battery_remaining_pct: int | None = None
    drop_rate_comm_pct: float = 0.0
    errors_comm: int = 0


@dataclass(frozen=True, kw_only=True)
class Attitude(Message):
    MSG_ID: ClassVar[int] = 30
    time_boot_ms: int = 0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    rollspeed_radps: float = 0.0
    pitchspeed_radps: float = 0.0
    yawspeed_radps: float = 0.0


@dataclass(frozen=True, kw_only=True)
class GlobalPositionInt(Message):
    """Fused position. ``alt_amsl_m`` AMSL, ``relative_alt_m`` above home; velocities NED
    (``vd_mps`` positive down); ``heading_deg`` None when unknown."""

    MSG_ID: ClassVar[int] = 33
    time_boot_ms: int = 0
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    vn_mps: float = 0.0
    ve_mps: float = 0.0
    vd_mps: float = 0.0
    heading_deg: float | None = None


@dataclass(frozen=True, kw_only=True)
class MissionItemLegacy(Message):
    """MISSION_ITEM (deprecated; float32 coordinates on the wire)."""

    MSG_ID: ClassVar[int] = 39
    target_system: int
    target_component: int
    item: MissionItem


@dataclass(frozen=True, kw_only=True)
class MissionRequestLegacy(Message):
    """MISSION_REQUEST (deprecated): asks for a MISSION_ITEM."""

    MSG_ID: ClassVar[int] = 40
    target_system: int
    target_component: int
    seq: int
    mission_type: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionSetCurrent(Message):
    MSG_ID: ClassVar[int] = 41
    target_system: int
    target_component: int
    seq: int


@dataclass(frozen=True, kw_only=True)
class MissionCurrent(Message):
    MSG_ID: ClassVar[int] = 42
    seq: int
    total: int = 0  # ArduPilot excludes home; 0 = not reported
    mission_state: int = 0
    mission_mode: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionRequestList(Message):
    MSG_ID: ClassVar[int] = 43
    target_system: int
    target_component: int
    mission_type: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionCount(Message):
    MSG_ID: ClassVar[int] = 44
    target_system: int
    target_component: int
    count: int
    mission_type: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionClearAll(Message):
    MSG_ID: ClassVar[int] = 45
    target_system: int
    target_component: int
    mission_type: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionItemReached(Message):
    MSG_ID: ClassVar[int] = 46
    seq: int


@dataclass(frozen=True, kw_only=True)
class MissionAck(Message):
    """``type`` is a MAV_MISSION_RESULT code."""

    MSG_ID: ClassVar[int] = 47
    target_system: int
    target_component: int
    type: int
    mission_type: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionRequestInt(Message):
    MSG_ID: ClassVar[int] = 51
    target_system: int
    target_component: int
    seq: int
    mission_type: int = 0


@dataclass(frozen=True, kw_only=True)
class MissionItemInt(Message):
    """MISSION_ITEM_INT; the codec converts ``item.lat_deg``/``lon_deg`` to and from degE7.
    (For non-global frames x/y are carried with the same 1e7 scaling, which round-trips the
    integers exactly.)"""

    MSG_ID: ClassVar[int] = 73
    target_system: int
    target_component: int
    item: MissionItem


@dataclass(frozen=True, kw_only=True)
class VfrHud(Message):
    MSG_ID: ClassVar[int] = 74
    airspeed_mps: float = 0.0
    groundspeed_mps: float = 0.0
    heading_deg: int = 0
    throttle_pct: int = 0
    alt_m: float = 0.0
    climb_mps: float = 0.0


@dataclass(frozen=True, kw_only=True)
class CommandLong(Message):
    MSG_ID: ClassVar[int] = 76
    target_system: int
    target_component: int
    command: int
    confirmation: int = 0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    param5: float = 0.0
    param6: float = 0.0
    param7: float = 0.0


@dataclass(frozen=True, kw_only=True)
class CommandAck(Message):
    """``result`` is a MAV_RESULT code."""

    MSG_ID: ClassVar[int] = 77
    command: int
    result: int
    progress: int = 0
    result_param2: int = 0
    target_system: int = 0
    target_component: int = 0


@dataclass(frozen=True, kw_only=True)
class HomePosition(Message):
    MSG_ID: ClassVar[int] = 242
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    approach_x_m: float = 0.0
    approach_y_m: float = 0.0
    approach_z_m: float = 0.0
    time_usec: int = 0


@dataclass(frozen=True, kw_only=True)
class AdsbVehicle(Message):
    """ADSB_VEHICLE. ``alt_m`` per ``altitude_type`` (0 = pressure QNH/AMSL, 1 = geometric);
    ``heading_deg`` course over ground; ``ver_velocity_mps`` positive up; ``tslc_s`` time since
    last communication; ``flags`` ADSB_FLAGS bitmask saying which fields are valid."""

    MSG_ID: ClassVar[int] = 246
    icao_address: int
    lat_deg: float
    lon_deg: float
    altitude_type: int = 0
    alt_m: float = 0.0
    heading_deg: float = 0.0
    hor_velocity_mps: float = 0.0
    ver_velocity_mps: float = 0.0
    callsign: str = ""
    emitter_type: int = 0
    tslc_s: int = 0
    flags: int = 0
    squawk: int = 0


@dataclass(frozen=True, kw_only=True)
class Collision(Message):
    MSG_ID: ClassVar[int] = 247
    src: int
    threat_id: int
    action: int
    threat_level: int
    time_to_minimum_delta_s: float
    altitude_minimum_delta_m: float
    horizontal_minimum_delta_m: float


@dataclass(frozen=True, kw_only=True)
class Statustext(Message):
    """``text`` at most 50 bytes UTF-8 (longer text must be split by the caller)."""

    MSG_ID: ClassVar[int] = 253
    severity: int
    text: str
    id: int = 0
    chunk_seq: int = 0


@dataclass(frozen=True, kw_only=True)
class ObstacleDistance3d(Message):
    """OBSTACLE_DISTANCE_3D: one obstacle at ``x_m, y_m, z_m`` in ``frame``."""

    MSG_ID: ClassVar[int] = 11037
    time_boot_ms: int = 0
    sensor_type: int = 0
    frame: int = 1  # MAV_FRAME_LOCAL_NED
    obstacle_id: int = 0
    x_m: float
    y_m: float
    z_m: float
    min_distance_m: float = 0.0
    max_distance_m: float = 0.0


@dataclass(frozen=True, kw_only=True)
class GenericMessage(Message):
    """A CRC-valid message of the dialect that has no dataclass here, passed through with its
    raw (wire-unit) fields as ``(name, value)`` pairs."""

    msg_id: int
    name: str
    fields: tuple[tuple[str, Any], ...] = field(default=())

    def get(self, key: str, default: Any = None) -> Any:
        for k, v in self.fields:
            if k == key:
                return v
        return default


MESSAGE_TYPES: tuple[type[Message], ...] = (
    Heartbeat, SysStatus, Attitude, GlobalPositionInt, MissionItemLegacy, MissionRequestLegacy,
    MissionSetCurrent, MissionCurrent, MissionRequestList, MissionCount, MissionClearAll,
    MissionItemReached, MissionAck, MissionRequestInt, MissionItemInt, VfrHud, CommandLong,
    CommandAck, HomePosition, AdsbVehicle, Collision, Statustext, ObstacleDistance3d,
)


def set_message_interval(
    *, target_system: int, target_component: int, message_id: int, interval_s: float | None
) -> CommandLong:
    """MAV_CMD_SET_MESSAGE_INTERVAL as a COMMAND_LONG; ``interval_s`` None disables the stream."""
    interval_us = -1.0 if interval_s is None else float(round(interval_s * 1e6))
    return CommandLong(
        target_system=target_system,
        target_component=target_component,
        command=MAV_CMD_SET_MESSAGE_INTERVAL,
        param1=float(message_id),
        param2=interval_us,
    )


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
    42: (MissionCurrent, lambda m: dict(seq=m.seq, total=m.total, mission_state=m.mission_state, mission_mode=m.mission_mode)),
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
    246: (AdsbVehicle, lambda m: dict(
        icao_address=m.ICAO_address, lat_deg=m.lat / 1e7, lon_deg=m.lon / 1e7, altitude_type=m.altitude_type,
        alt_m=m.altitude / 1e3, heading_deg=m.heading / 100.0, hor_velocity_mps=m.hor_velocity / 100.0,
        ver_velocity_mps=m.ver_velocity / 100.0, callsign=_text(m.callsign), emitter_type=m.emitter_type,
        tslc_s=m.tslc, flags=m.flags, squawk=m.squawk)),
    247: (Collision, lambda m: dict(src=m.src, threat_id=m.id, action=m.action, threat_level=m.threat_level,
                                    time_to_minimum_delta_s=m.time_to_minimum_delta,
                                    altitude_minimum_delta_m=m.altitude_minimum_delta,
                                    horizontal_minimum_delta_m=m.horizontal_minimum_delta)),
    253: (Statustext, lambda m: dict(severity=m.severity, text=_text(m.text), id=m.id, chunk_seq=m.chunk_seq)),
    11037: (ObstacleDistance3d, lambda m: dict(
        time_boot_ms=m.time_boot_ms, sensor_type=m.sensor_type, frame=m.frame, obstacle_id=m.obstacle_id,
        x_m=m.x, y_m=m.y, z_m=m.z, min_distance_m=m.min_distance, max_distance_m=m.max_distance)),
}


def _text(v: Any) -> str:
    if isinstance(v, (bytes, bytearray)):
        return bytes(v).split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(v)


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

    def __init__(self, *, signing_key: bytes | None = None, allow_unsigned_ids: frozenset[int] = frozenset()) -> None:
        self._mav = _mav.MAVLink(None)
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
                # MAVLink 2 trims trailing zero bytes but always keeps one.
                bad_len = cls is not None and not (1 <= plen <= cls.unpacker.size)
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
            last = self._last_seq.get(key)
            if last is not None:
                gap = (hdr.seq - last - 1) % 256
                if gap < 128:  # larger "gaps" are reorders/duplicates, not losses
                    st.seq_gaps += gap
            self._last_seq[key] = hdr.seq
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

