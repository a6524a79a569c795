"""Pure vehicle-link state: our heartbeat schedule, target discovery, autopilot flavour and
link-loss detection. Fed messages and ``now`` (seconds); no I/O, no clock.

Discovery: the first HEARTBEAT from component ``target_component`` (1, the autopilot) whose
``autopilot`` is not MAV_AUTOPILOT_INVALID and whose type is not a GCS or an onboard
controller; if ``target_system`` is non-zero only that system counts. After that only the
discovered vehicle's heartbeats keep the link alive: none for ``heartbeat_timeout_s`` -> LOST;
the next one -> RECOVERED.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from companion.core.model import Flavour
from companion.mavlink import messages as wire  # the wire vocabulary; no pymavlink here
from companion.mavlink.messages import (
    AdsbVehicle,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    Message,
    MissionCurrent,
    set_message_interval,
)

HEARTBEAT_PERIOD_S = 1.0

#: The one stream-rate table (message id -> rate, Hz) asked for with
#: MAV_CMD_SET_MESSAGE_INTERVAL on discovery and after a vehicle reboot, by the service and by
#: ``companion status --request-streams``: ArduCopter streams almost nothing until asked, and
#: ArduPlane's defaults are too slow for conflict prediction. HOME_POSITION is asked once with
#: MAV_CMD_REQUEST_MESSAGE instead (it changes rarely).
STREAM_RATES_HZ: tuple[tuple[int, float], ...] = (
    (GlobalPositionInt.MSG_ID, 10.0),
    (MissionCurrent.MSG_ID, 2.0),
    (AdsbVehicle.MSG_ID, 5.0),
)


def stream_requests(*, target_system: int, target_component: int) -> list[CommandLong]:
    """The SET_MESSAGE_INTERVAL commands for :data:`STREAM_RATES_HZ`."""
    return [set_message_interval(target_system=target_system, target_component=target_component,
                                 message_id=msg_id, interval_s=1.0 / hz) for msg_id, hz in STREAM_RATES_HZ]
_NOT_AUTOPILOT_TYPES = frozenset({wire.MAV_TYPE_GCS, wire.MAV_TYPE_ONBOARD_CONTROLLER})


def flavour_from_heartbeat(hb: Heartbeat) -> Flavour:
    if hb.autopilot == wire.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Flavour.ARDUPILOT
    if hb.autopilot == wire.MAV_AUTOPILOT_PX4:
        return Flavour.PX4
    return Flavour.OTHER


def our_heartbeat() -> Heartbeat:
    """HEARTBEAT of the companion: MAV_TYPE_ONBOARD_CONTROLLER, no autopilot, active."""
    return Heartbeat(type=wire.MAV_TYPE_ONBOARD_CONTROLLER, autopilot=wire.MAV_AUTOPILOT_INVALID,
                     base_mode=0, custom_mode=0, system_status=wire.MAV_STATE_ACTIVE)


@dataclass(frozen=True, kw_only=True)
class VehicleInfo:
    system_id: int
    component_id: int
    flavour: Flavour
    autopilot: int
    vehicle_type: int


class LinkEvent(enum.Enum):
    DISCOVERED = "discovered"
    LOST = "lost"
    RECOVERED = "recovered"


class LinkState(enum.Enum):
    SEARCHING = "searching"
    CONNECTED = "connected"
    LOST = "lost"


class VehicleMonitor:
    def __init__(self, *, heartbeat_timeout_s: float, target_system: int = 0, target_component: int = 1) -> None:
        if heartbeat_timeout_s <= 0:
            raise ValueError(f"heartbeat_timeout_s must be > 0, got {heartbeat_timeout_s}")
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.target_system = target_system
        self.target_component = target_component
        self.state = LinkState.SEARCHING
        self.vehicle: VehicleInfo | None = None
        self.last_heartbeat_s: float | None = None
        self.losses = 0

    @property
    def deadline(self) -> float | None:
        """When ``poll`` must next be called (None while searching or lost)."""
        if self.state is LinkState.CONNECTED and self.last_heartbeat_s is not None:
            return self.last_heartbeat_s + self.heartbeat_timeout_s
        return None

    @property
    def connected(self) -> bool:
        return self.state is LinkState.CONNECTED

    def _is_candidate(self, hb: Heartbeat) -> bool:
        if hb.src_component != self.target_component or hb.autopilot == wire.MAV_AUTOPILOT_INVALID:
            return False
        if hb.type in _NOT_AUTOPILOT_TYPES:
            return False
        return self.target_system == 0 or hb.src_system == self.target_system

    def on_message(self, msg: Message, now: float) -> list[LinkEvent]:
        if not isinstance(msg, Heartbeat):
            return []
        if self.vehicle is None:
            if not self._is_candidate(msg):
                return []
            self.vehicle = VehicleInfo(system_id=msg.src_system, component_id=msg.src_component,
                                       flavour=flavour_from_heartbeat(msg), autopilot=msg.autopilot,
                                       vehicle_type=msg.type)
            self.last_heartbeat_s = now
            self.state = LinkState.CONNECTED
            return [LinkEvent.DISCOVERED]
        if (msg.src_system, msg.src_component) != (self.vehicle.system_id, self.vehicle.component_id):
            return []
        if msg.autopilot != self.vehicle.autopilot and msg.autopilot != wire.MAV_AUTOPILOT_INVALID:
            self.vehicle = VehicleInfo(system_id=msg.src_system, component_id=msg.src_component,
                                       flavour=flavour_from_heartbeat(msg), autopilot=msg.autopilot,
                                       vehicle_type=msg.type)
        self.last_heartbeat_s = now
        if self.state is LinkState.LOST:
            self.state = LinkState.CONNECTED
            return [LinkEvent.RECOVERED]
        return []

    def poll(self, now: float) -> list[LinkEvent]:
        d = self.deadline
        if d is not None and now >= d:
            self.state = LinkState.LOST
            self.losses += 1
            return [LinkEvent.LOST]
        return []


class HeartbeatSchedule:
    """1 Hz schedule for our own HEARTBEAT: ``due(now)`` is True once per period (a late call
    does not cause a burst)."""

    def __init__(self, period_s: float = HEARTBEAT_PERIOD_S) -> None:
        self.period_s = period_s
        self.next_s: float | None = None

    def due(self, now: float) -> bool:
        if self.next_s is None or now >= self.next_s:
            self.next_s = now + self.period_s if self.next_s is None or now - self.next_s > self.period_s \
                else self.next_s + self.period_s
            return True
        return False
