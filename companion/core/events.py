"""Typed events: what the companion decided and saw, one frozen dataclass per ``type``.

The events file (``--events``, JSON lines) is a contract with the tools that read it (status
displays, ``companion simulate`` reports, plots, the evaluation campaign): every event is one
JSON object with ``t_s`` (vehicle time, seconds; null when unknown) and ``type``, and the keys
listed on its class. Keys are only ever added, never renamed (docs/events.md).

Pure: no I/O. ``to_json()`` gives the JSON-ready dict (floats rounded, inf/nan as null).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar


def json_float(x: float | None, ndigits: int = 3) -> float | None:
    """JSON-safe float: rounded; inf/nan/None -> None."""
    if x is None:
        return None
    x = float(x)
    return round(x, ndigits) if math.isfinite(x) else None


@dataclass(frozen=True, kw_only=True)
class Event:
    """Base: ``t_s`` vehicle time of the event (seconds). Subclasses set ``TYPE``."""

    TYPE: ClassVar[str] = "event"
    t_s: float | None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t_s": json_float(self.t_s), "type": self.TYPE}
        for f in fields(self):
            if f.name == "t_s":
                continue
            v = getattr(self, f.name)
            if f.metadata.get("omit_none") and v is None:
                continue
            if isinstance(v, float):
                v = json_float(v)
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        extra = out.pop("extra", None)
        if extra:
            out.update(extra)
        return out


def _opt() -> Any:
    """A key written only when set (it did not exist in older files for this event type)."""
    return field(default=None, metadata={"omit_none": True})


@dataclass(frozen=True, kw_only=True)
class ThreatEvent(Event):
    """A track's threat level rose (advisory, corrective, warning). Distances in metres."""

    TYPE: ClassVar[str] = "threat"
    track_id: int
    is_radar: bool
    level: str
    t_cpa_s: float | None
    d_cpa_m: float | None
    horizontal_cpa_m: float | None
    vertical_cpa_m: float | None
    t_entry_s: float | None


@dataclass(frozen=True, kw_only=True)
class ClearEvent(Event):
    """Every threat is gone (the overall level fell to none)."""

    TYPE: ClassVar[str] = "clear"


@dataclass(frozen=True, kw_only=True)
class ManoeuvreEvent(Event):
    """The planner chose an avoidance. ``waypoints``: dicts ``north_m, east_m, alt_m`` (and
    ``speed_mps`` when the manoeuvre changes speed) in the local frame about home."""

    TYPE: ClassVar[str] = "manoeuvre"
    track_id: int | None
    track_ids: tuple[int, ...]
    t_cpa_s: float | None
    d_cpa_m: float | None
    manoeuvre: str
    waypoints: tuple[dict[str, Any], ...]
    rejoin_index: int | None
    distance_to_first_m: float | None
    time_to_first_s: float | None
    rate_of_turn_rad_s: float | None
    manoeuvre_time_s: float | None
    predicted_min_separation_m: float | None
    feasible: bool
    level: str


@dataclass(frozen=True, kw_only=True)
class UploadEvent(Event):
    """An avoidance mission is on the vehicle (uploaded, made current, verified unless
    ``mission.verify_uploads`` is false). ``transfer_s``: wall seconds the transfer took."""

    TYPE: ClassVar[str] = "upload"
    items: int
    current_seq: int
    waypoints: tuple[dict[str, Any], ...]
    transfer_s: float | None = _opt()
    verified: bool | None = _opt()


@dataclass(frozen=True, kw_only=True)
class RestoreEvent(Event):
    """The operator's mission is back on the vehicle, ``current_seq`` current."""

    TYPE: ClassVar[str] = "restore"
    items: int
    current_seq: int
    transfer_s: float | None = _opt()
    verified: bool | None = _opt()
    speed_mps: float | None = _opt()


@dataclass(frozen=True, kw_only=True)
class ErrorEvent(Event):
    """Something failed. ``what``: ``download``, ``avoid upload failed``, ``restore upload
    failed``, ``cycle``, ``feasibility``...; ``reason``: one line (for transfers it starts with the
    :class:`~companion.mavlink.mission_protocol.MissionErrorReason` value)."""

    TYPE: ClassVar[str] = "error"
    what: str
    reason: str
    operator_mission_on_vehicle: bool | None = _opt()


@dataclass(frozen=True, kw_only=True)
class OperatorMissionEvent(Event):
    """The operator's mission was read from the vehicle (on connect, after a change from
    outside, after a reboot). ``why``: ``connect``, ``changed_outside``, ``reboot``..."""

    TYPE: ClassVar[str] = "operator_mission"
    items: int
    why: str | None = _opt()


@dataclass(frozen=True, kw_only=True)
class LinkLostEvent(Event):
    TYPE: ClassVar[str] = "link_lost"


@dataclass(frozen=True, kw_only=True)
class LinkRecoveredEvent(Event):
    TYPE: ClassVar[str] = "link_recovered"


@dataclass(frozen=True, kw_only=True)
class TelemetryLostEvent(Event):
    TYPE: ClassVar[str] = "telemetry_lost"


@dataclass(frozen=True, kw_only=True)
class TelemetryRecoveredEvent(Event):
    TYPE: ClassVar[str] = "telemetry_recovered"


@dataclass(frozen=True, kw_only=True)
class VehicleRebootEvent(Event):
    TYPE: ClassVar[str] = "vehicle_reboot"


@dataclass(frozen=True, kw_only=True)
class HomeMovedEvent(Event):
    """HOME_POSITION moved: the local frame is re-based and tracks are dropped."""

    TYPE: ClassVar[str] = "home_moved"
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True, kw_only=True)
class MissionChangedOutsideEvent(Event):
    """The vehicle's mission changed under us (a ground station uploaded): it is re-read and
    becomes the operator's plan. ``total``: MISSION_CURRENT.total seen, ``expected``: ours."""

    TYPE: ClassVar[str] = "mission_changed_outside"
    total: int
    expected: int


@dataclass(frozen=True, kw_only=True)
class MissionEndMidTransferEvent(Event):
    """The vehicle reported mission end or left AUTO while a transfer was running (ArduPilot's
    non-atomic upload window). After the transfer the next unflown item ``resume_seq`` is made
    current and, if it was flying AUTO, AUTO is set again (``resumed_auto``)."""

    TYPE: ClassVar[str] = "mission_end_mid_transfer"
    cause: str
    resume_seq: int | None = _opt()
    resumed_auto: bool | None = _opt()


@dataclass(frozen=True, kw_only=True)
class SpeedCommandEvent(Event):
    """MAV_CMD_DO_CHANGE_SPEED sent: the operator's speed back after a restore or after a
    failed speed avoidance (``why``: ``restore`` or ``failed_avoidance``)."""

    TYPE: ClassVar[str] = "speed_command"
    speed_mps: float
    why: str


@dataclass(frozen=True, kw_only=True)
class SuspectTrackEvent(Event):
    """A spoof-like track (still avoided). ``icao``: hex address for ADS-B, null for radar."""

    TYPE: ClassVar[str] = "suspect_track"
    track_id: int
    row_id: int
    is_radar: bool
    icao: str | None
    reason: str
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class CountersEvent(Event):
    """Written once at exit: counters, parser/transport statistics, cycle-time figures. The
    summary keys (``counters``, ``parser``, ``transport``, ``bus_drops``, ``tracker``, ``tracks``,
    ``cycle_p99_s``...) are merged into the object."""

    TYPE: ClassVar[str] = "counters"
    extra: dict[str, Any] = field(default_factory=dict)


ALL_EVENTS: tuple[type[Event], ...] = (
    ThreatEvent, ClearEvent, ManoeuvreEvent, UploadEvent, RestoreEvent, ErrorEvent, OperatorMissionEvent,
    LinkLostEvent, LinkRecoveredEvent, TelemetryLostEvent, TelemetryRecoveredEvent, VehicleRebootEvent,
    HomeMovedEvent, MissionChangedOutsideEvent, MissionEndMidTransferEvent, SpeedCommandEvent,
    SuspectTrackEvent, CountersEvent,
)
EVENT_TYPES: dict[str, type[Event]] = {cls.TYPE: cls for cls in ALL_EVENTS}

__all__ = [cls.__name__ for cls in ALL_EVENTS] + ["ALL_EVENTS", "EVENT_TYPES", "Event", "json_float"]
