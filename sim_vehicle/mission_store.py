"""The vehicle's stored mission and the semantics of changing it, per autopilot flavour.

``ardupilot`` (default):
  - seq 0 is home (a NAV_WAYPOINT in MAV_FRAME_GLOBAL, AMSL altitude); waypoints start at 1.
    An uploaded item 0 is accepted on the wire but never moves home: item 0 is always home.
  - uploads are **not atomic**: :meth:`begin_upload` truncates the stored list at once and
    :meth:`write_item` writes each item in place as it arrives, so an upload that fails half way
    leaves new items ``[0, k)`` followed by old ones.
  - uploading never moves the current index (it is clamped only by :class:`VehicleSim`'s
    navigation when it runs off the end). The current index is ArduPilot's current *nav* command:
    0 means "none" (after MISSION_CLEAR_ALL, or before a mission was started), and making a DO
    command current moves on to the next nav command.
  - items are stored the way ``AP_Mission`` stores them: coordinates as int32 degE7, the altitude
    as int32 cm truncated from a float32 product and read back in float32 (:func:`ap_stored_alt_m`:
    80.2 m comes back as 80.18999481 m, as on ArduPlane 4.7 SITL), the altitude reference as a
    flag, so frames come back without the ``_INT`` suffix (6 -> 3, 5 -> 0, 11 -> 10) and positionless commands (DO_CHANGE_SPEED ...) as frame 0; NaN params as 0.
``px4``:
  - no home item: seq 0 is the first real item.
  - uploads are atomic (double-buffered): :meth:`set_mission` at the end of a successful
    transfer; a failed transfer leaves the old mission untouched.
  - on upload the item flagged ``current=1`` becomes current; if none is flagged the previous
    index is kept, clamped to the new length.
  - frames are kept as uploaded, with a float-frame twin of MISSION_ITEM (3, 0, 10) stored as its
    ``_INT`` frame; params (NaN yaw included) as uploaded.

Items are :class:`companion.core.model.MissionItem` in wire numbering. This module is pure.
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace

from companion.core.geo import GeoOrigin, local_to_geodetic
from companion.core.model import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    Flavour,
    MissionItem,
)
from sim_vehicle.scenario import Scenario

FLAVOURS: tuple[str, ...] = ("ardupilot", "px4")

MAV_FRAME_MISSION = 2

#: Commands the simulated autopilot can fly. NAV_LAND is deliberately absent: the point-mass
#: model has no ground, so a landing cannot be simulated honestly and is refused at upload.
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_TAKEOFF})
DO_COMMANDS = frozenset({MAV_CMD_DO_CHANGE_SPEED})
SUPPORTED_COMMANDS = NAV_COMMANDS | DO_COMMANDS
GLOBAL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
POSITION_FRAMES = GLOBAL_FRAMES | RELATIVE_FRAMES

#: ArduPilot reports the altitude reference only: the frame without the ``_INT`` suffix.
AP_FRAME_REPORTED = {MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
                     11: 10}
#: The ``_INT`` frame of each float frame (and back), as PX4 stores / reports them.
INT_FRAME = {MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 10: 11}
FLOAT_FRAME = {v: k for k, v in INT_FRAME.items()}

MAX_ITEMS = 700  # storage limit; a bigger MISSION_COUNT gets MAV_MISSION_NO_SPACE

# MAV_MISSION_RESULT values (MAVLink common.xml), kept here so that the core needs no pymavlink.
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID = 5
MAV_MISSION_INVALID_PARAM5_X = 10
MAV_MISSION_INVALID_PARAM6_Y = 11
MAV_MISSION_INVALID_PARAM7 = 12
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15


def check_item(item: MissionItem) -> int:
    """MAV_MISSION_RESULT for storing ``item``: ACCEPTED or the reason it cannot be flown."""
    if item.command not in SUPPORTED_COMMANDS:
        return MAV_MISSION_UNSUPPORTED
    if item.command in NAV_COMMANDS and item.command != MAV_CMD_NAV_RETURN_TO_LAUNCH:
        if item.frame not in POSITION_FRAMES:
            return MAV_MISSION_UNSUPPORTED_FRAME
        if item.command != MAV_CMD_NAV_TAKEOFF or (item.lat_deg, item.lon_deg) != (0.0, 0.0):
            if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
                return MAV_MISSION_INVALID_PARAM5_X
            if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
                return MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.alt_m):
            return MAV_MISSION_INVALID_PARAM7
    return MAV_MISSION_ACCEPTED


def _degE7(deg: float) -> float:
    return int(round(deg * 1e7)) / 1e7 if math.isfinite(deg) else deg


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def ap_stored_alt_m(alt_m: float) -> float:
    """The altitude ArduPilot reports back for a MISSION_ITEM_INT ``z`` of ``alt_m``, in m.

    ``AP_Mission`` converts it to ``Location.alt`` (int32 cm) as ``z * 100.0f`` in float32,
    truncated toward zero as C does, and reports ``alt * 0.01f`` in float32. Both float32 steps
    are a float32 rounding of an exact double product, which is what :func:`_f32` of the double
    product gives."""
    if not math.isfinite(alt_m):
        return alt_m
    cm = math.trunc(_f32(_f32(alt_m) * _f32(100.0)))
    return _f32(cm * _f32(0.01))


def stored_form(item: MissionItem, flavour: Flavour) -> MissionItem:
    """``item`` as the flavour's storage keeps it (see the module doc); ``current`` cleared."""
    if flavour == "ardupilot":
        located = item.command in NAV_COMMANDS and item.command != MAV_CMD_NAV_RETURN_TO_LAUNCH
        # no location: AP_Mission has no frame to report
        frame = AP_FRAME_REPORTED.get(item.frame, item.frame) if located else MAV_FRAME_GLOBAL
        p = [0.0 if math.isnan(v) else v for v in (item.param1, item.param2, item.param3, item.param4)]
        return replace(item, frame=frame, current=0, lat_deg=_degE7(item.lat_deg), lon_deg=_degE7(item.lon_deg),
                       alt_m=ap_stored_alt_m(item.alt_m) if located else item.alt_m,
                       param1=p[0], param2=p[1], param3=p[2], param4=p[3])
    return replace(item, frame=INT_FRAME.get(item.frame, item.frame), current=0, lat_deg=_degE7(item.lat_deg),
                   lon_deg=_degE7(item.lon_deg))


def home_item(origin: GeoOrigin) -> MissionItem:
    return MissionItem(
        seq=0,
        command=MAV_CMD_NAV_WAYPOINT,
        frame=MAV_FRAME_GLOBAL,
        lat_deg=origin.lat_deg,
        lon_deg=origin.lon_deg,
        alt_m=origin.alt_amsl_m,
    )


def scenario_mission_items(scenario: Scenario, flavour: Flavour) -> list[MissionItem]:
    """The scenario mission as stored items: (ardupilot) home first, then for every mission
    point an optional DO_CHANGE_SPEED (when it sets ``speed_mps``) and a NAV_WAYPOINT in
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT."""
    items: list[MissionItem] = [home_item(scenario.origin)] if flavour == "ardupilot" else []
    for p in scenario.mission:
        if p.speed_mps is not None:
            items.append(
                MissionItem(
                    seq=len(items), command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION,
                    param1=0.0, param2=p.speed_mps, param3=-1.0,
                )
            )
        lat, lon, _ = local_to_geodetic(scenario.origin, p.north_m, p.east_m, p.alt_m)
        items.append(
            MissionItem(seq=len(items), frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat_deg=lat, lon_deg=lon, alt_m=p.alt_m)
        )
    return items


class MissionStore:
    """Stored mission (wire numbering) plus the current index; see the module doc for the
    flavour semantics. ``revision`` increments on every change so that navigation can notice."""

    def __init__(self, origin: GeoOrigin, flavour: Flavour = "ardupilot", items: list[MissionItem] | None = None) -> None:
        if flavour not in FLAVOURS:
            raise ValueError(f"flavour must be one of {FLAVOURS}, got {flavour!r}")
        self.origin = origin
        self.flavour: Flavour = flavour
        self._home = stored_form(home_item(origin), flavour)
        self._items: list[MissionItem] = [self._home] if flavour == "ardupilot" else []
        self.current_seq = self.first_seq
        self.revision = 0
        self.uploads = 0
        if items:
            self._replace(items)
            self.current_seq = self.first_seq

    # ---- queries

    @property
    def first_seq(self) -> int:
        """Seq of the first real (flyable) item: 1 with ArduPilot (0 is home), 0 with PX4."""
        return 1 if self.flavour == "ardupilot" else 0

    @property
    def count(self) -> int:
        """Number of items on the wire (MISSION_COUNT), home included for ArduPilot."""
        return len(self._items)

    @property
    def total(self) -> int:
        """MISSION_CURRENT.total: ArduPilot excludes home, PX4 counts every item."""
        return len(self._items) - self.first_seq

    @property
    def reported_total(self) -> int:
        """MISSION_CURRENT.total as sent: PX4 says 65535 (UINT16_MAX) for "no mission"."""
        if self.flavour == "px4" and not self._items:
            return 65535
        return max(0, self.total)

    @property
    def has_mission(self) -> bool:
        return len(self._items) > self.first_seq

    def items(self) -> list[MissionItem]:
        return list(self._items)

    def item(self, seq: int) -> MissionItem | None:
        if seq == 0 and self.flavour == "ardupilot":
            return self._home  # always readable, even after MISSION_CLEAR_ALL
        return self._items[seq] if 0 <= seq < len(self._items) else None

    # ---- changes

    def _changed(self) -> None:
        self.revision += 1

    def _replace(self, items: list[MissionItem]) -> None:
        new = [replace(stored_form(it, self.flavour), seq=i) for i, it in enumerate(items)]
        if self.flavour == "ardupilot":
            new = [self._home] + new[1:] if new else [self._home]
        self._items = new

    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the whole mission at once (a completed upload), applying the flavour's rule
        for the current index. Items are renumbered by position. Counts as one upload."""
        flagged = [i for i, it in enumerate(items) if it.current == 1]
        self._replace(items)
        if self.flavour == "px4":
            if flagged:
                self.current_seq = flagged[0]
            else:
                self.current_seq = max(0, min(self.current_seq, len(self._items) - 1))
        # ArduPilot: the current index is left alone.
        self.uploads += 1
        self._changed()

    def begin_upload(self, count: int) -> None:
        """ArduPilot: MISSION_COUNT truncates the stored mission at once (``AP_Mission::truncate``)."""
        self._items = self._items[: max(0, min(count, len(self._items)))]
        self._changed()

    def write_item(self, item: MissionItem) -> None:
        """ArduPilot: write one received item in place (seq <= count, checked by the caller)."""
        it = stored_form(item, self.flavour)
        if item.seq == 0 and self.flavour == "ardupilot":
            it = self._home  # home stays where it is (but occupies slot 0 again after a clear)
        if item.seq < len(self._items):
            self._items[item.seq] = it
        elif item.seq == len(self._items):
            self._items.append(it)
        else:
            raise ValueError(f"item seq {item.seq} beyond the stored mission ({len(self._items)} items)")
        self._changed()

    def write_span(self, item: MissionItem) -> None:
        """ArduPilot MISSION_WRITE_PARTIAL_LIST: replace (or append at the end) one item in place;
        nothing is truncated. Item 0 is home and stays home."""
        self.write_item(item)

    def finish_upload(self) -> None:
        self.uploads += 1
        self._changed()

    def clear(self) -> None:
        """MISSION_CLEAR_ALL: remove every item (ArduPilot too reports 0 items; home is still
        readable as item 0). Current: 0 (ArduPilot: no nav command)."""
        self._items = []
        self.current_seq = 0
        self._changed()

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` current; False (unchanged) if it is not a valid item. ArduPilot maps
        seq 0 (home) to 1, the first waypoint, and a DO command to the next nav command."""
        if self.flavour == "ardupilot" and seq == 0:
            seq = 1
        if not (self.first_seq <= seq < len(self._items)):
            return False
        if self.flavour == "ardupilot":
            nxt = next((i for i in range(seq, len(self._items)) if self._items[i].command in NAV_COMMANDS), None)
            if nxt is None:
                return False
            seq = nxt
        self.current_seq = seq
        self._changed()
        return True

    def start(self) -> None:
        """ArduPilot: entering AUTO with no current nav command starts at the first item."""
        if self.flavour == "ardupilot" and self.current_seq < self.first_seq and self.has_mission:
            self.current_seq = self.first_seq
            self._changed()

    def advance(self) -> None:
        """Move to the next item (navigation sequencing); may run past the end."""
        self.current_seq += 1
        self._changed()

    def local_position(self, item: MissionItem) -> tuple[float, float, float]:
        """North, east and altitude above home (m) of a positional item, per its frame."""
        from companion.core.geo import geodetic_to_local

        north, east, _ = geodetic_to_local(self.origin, item.lat_deg, item.lon_deg, self.origin.alt_amsl_m)
        alt = item.alt_m - self.origin.alt_amsl_m if item.frame in GLOBAL_FRAMES else item.alt_m
        return north, east, alt

    def final_mission(self) -> list[dict[str, float | int]]:
        """Summary form: ``{seq, command, lat_deg, lon_deg, alt_m}`` per stored item."""
        return [
            {"seq": it.seq, "command": it.command, "lat_deg": round(it.lat_deg, 8), "lon_deg": round(it.lon_deg, 8),
             "alt_m": round(it.alt_m, 3)}
            for it in self._items
        ]
