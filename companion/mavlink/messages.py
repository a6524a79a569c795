"""MAVLink wire vocabulary without pymavlink: the message dataclasses and the numbers the
companion uses.

Frozen, keyword-only dataclasses with units in the field names (``lat_deg``, ``alt_m``,
``speed_mps``); :mod:`companion.mavlink.codec` converts them to and from the wire (the only
module that imports pymavlink). The constants are the ``ardupilotmega`` dialect's values, typed
here once so that no module re-types a MAVLink number (``tests/link/test_codec.py`` checks them
against pymavlink).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

# The mission-item numbers belong to the core's MissionItem vocabulary and are typed there once;
# they are re-exported here with the rest of the wire numbers.
from companion.core.model import (  # noqa: F401 - re-exported
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
)

# --------------------------------------------------------------------------------------------
# Constants

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_OBSTACLE_AVOIDANCE = 196

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11


MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_COMMAND_LONG_ONLY = 7
MAV_RESULT_COMMAND_INT_ONLY = 8

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID = 5
MAV_MISSION_INVALID_PARAM1 = 6
MAV_MISSION_INVALID_PARAM2 = 7
MAV_MISSION_INVALID_PARAM3 = 8
MAV_MISSION_INVALID_PARAM4 = 9
MAV_MISSION_INVALID_PARAM5_X = 10
MAV_MISSION_INVALID_PARAM6_Y = 11
MAV_MISSION_INVALID_PARAM7 = 12
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15

#: Every MAV_CMD id of the ardupilotmega dialect (pymavlink 2.4.50), for validating missions
#: without importing pymavlink; ``tests/link/test_codec.py`` checks it against the dialect.
MAV_CMD_IDS: frozenset[int] = frozenset({
    16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 30, 31, 32, 33, 34, 35, 36, 80, 81, 82, 83, 84, 85, 92,
    93, 94, 95, 112, 113, 114, 115, 159, 176, 177, 178, 179, 180, 181, 182, 183, 184, 185, 186,
    187, 188, 189, 190, 191, 192, 193, 194, 195, 196, 197, 198, 200, 201, 202, 203, 204, 205, 206,
    207, 208, 209, 210, 211, 212, 213, 214, 215, 216, 217, 218, 220, 221, 222, 223, 224, 240, 241,
    242, 243, 245, 246, 252, 260, 262, 300, 310, 311, 400, 401, 405, 406, 410, 420, 500, 510, 511,
    512, 519, 520, 521, 522, 525, 526, 527, 528, 529, 530, 531, 532, 533, 534, 600, 601, 1000,
    1001, 2000, 2001, 2002, 2003, 2004, 2005, 2010, 2500, 2501, 2502, 2503, 2504, 2505, 2510, 2511,
    2520, 2600, 2800, 3000, 3001, 4000, 4001, 4501, 5000, 5001, 5002, 5003, 5004, 5100, 5200, 5300,
    10001, 10151, 30001, 30002, 31000, 31001, 31002, 31003, 31004, 31005, 31006, 31007, 31008,
    31009, 31010, 31011, 31012, 31013, 31014, 32000, 42000, 42001, 42002, 42003, 42004, 42005,
    42006, 42007, 42424, 42425, 42426, 42427, 42428, 42429, 42501, 42502, 42503, 42505, 42600,
    42650, 42651, 42700, 42701, 42702, 42703, 43000, 43001, 43002, 43003, 43005,
})

MAV_COLLISION_SRC_ADSB = 0
MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT = 1
MAV_COLLISION_ACTION_REPORT = 1
MAV_COLLISION_ACTION_ASCEND_OR_DESCEND = 2
MAV_COLLISION_ACTION_MOVE_HORIZONTALLY = 3
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MISSION_STATE_COMPLETE = 5  # MISSION_CURRENT.mission_state

ADSB_FLAGS_VALID_COORDS = 0x01
ADSB_FLAGS_VALID_ALTITUDE = 0x02
ADSB_FLAGS_VALID_HEADING = 0x04
ADSB_FLAGS_VALID_VELOCITY = 0x08
ADSB_EMITTER_TYPE_POINT_OBSTACLE = 19

#: ``MISSION_CURRENT.total`` on the wire when the vehicle has no mission (PX4 sends it; the
#: codec decodes it as ``total=0``). Not a pymavlink constant.
MISSION_CURRENT_TOTAL_NO_MISSION = 65535
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6



def _names(prefix: str, exclude: tuple[str, ...] = ()) -> dict[int, str]:
    return {v: k for k, v in sorted(globals().items())
            if k.startswith(prefix) and isinstance(v, int) and not any(k.startswith(e) for e in exclude)}


_MISSION_RESULT_NAMES = _names("MAV_MISSION_", exclude=("MAV_MISSION_TYPE_",))
_RESULT_NAMES = _names("MAV_RESULT_")


def mission_result_name(code: int) -> str:
    """``MAV_MISSION_RESULT`` code -> its name (``'MAV_MISSION_DENIED'``), or ``'code N'``."""
    return _MISSION_RESULT_NAMES.get(code, f"code {code}")


def command_result_name(code: int) -> str:
    """``MAV_RESULT`` code -> its name, or ``'code N'``."""
    return _RESULT_NAMES.get(code, f"code {code}")


def is_known_command(command: int) -> bool:
    """True if ``command`` is a MAV_CMD of the ardupilotmega dialect."""
    return command in MAV_CMD_IDS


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
class MissionWritePartialList(Message):
    """MISSION_WRITE_PARTIAL_LIST: replace items ``start_index..end_index`` (inclusive) in place.
    ArduPilot accepts ``end_index`` up to its current item count (so one item may be appended)
    and answers MAV_MISSION_ERROR beyond; the companion uses it on ArduPilot only."""

    MSG_ID: ClassVar[int] = 38
    target_system: int
    target_component: int
    start_index: int
    end_index: int
    mission_type: int = 0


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
    """MISSION_CURRENT. ``total``: number of mission items; ArduPilot excludes home (item 0).
    ``total == 0`` means "no mission" or "not reported": PX4's wire value 65535 ("no mission")
    decodes to 0, so no consumer mistakes it for a 65535-item mission."""

    MSG_ID: ClassVar[int] = 42
    seq: int
    total: int = 0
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
    Heartbeat, SysStatus, Attitude, GlobalPositionInt, MissionWritePartialList, MissionItemLegacy, MissionRequestLegacy,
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
