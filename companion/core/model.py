"""Domain dataclasses shared by the companion's core (and, as leaf types, by sim_vehicle).

Conventions: local frame about the home/origin, ``north_m``/``east_m`` horizontal and ``alt_m``
altitude *up* relative to the origin; velocities ``v_north_mps``/``v_east_mps``/``v_up_mps``.
Internally numeric code uses NED arrays; the ``pos_ned``/``vel_ned`` properties convert.
Headings are radians clockwise from north (``heading_rad``), so velocity north is
``v cos(heading)`` and east is ``v sin(heading)``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

SensorSource = Literal["adsb", "radar"]


class Manoeuvre(enum.Enum):
    """The paper's manoeuvre set M = {left, right, up, down, faster, slower, none}."""

    LEFT = "left"
    RIGHT = "right"
    UP = "up"
    DOWN = "down"
    FASTER = "faster"
    SLOWER = "slower"
    NONE = "none"


class ThreatLevel(enum.IntEnum):
    """Alert levels by time to entering the safety volume (DO-365 style naming)."""

    NONE = 0
    ADVISORY = 1  # preventive: a conflict exists inside the look-ahead, no action needed yet
    CORRECTIVE = 2  # act now
    WARNING = 3  # entry imminent



class Flavour(str, enum.Enum):
    """Which autopilot's conventions a peer follows (the one type for it everywhere).

    A ``str`` enum so that it compares equal to its value (``Flavour.PX4 == "px4"``) and
    round-trips through config, state files and CLI flags as a plain string."""

    ARDUPILOT = "ardupilot"  # item 0 is home, waypoints from 1
    PX4 = "px4"  # no home item, seq 0 is the first waypoint
    OTHER = "other"  # an autopilot we know nothing special about

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True, kw_only=True)
class OwnState:
    """Ownship kinematic state at ``t_s`` in the local frame."""

    t_s: float
    north_m: float
    east_m: float
    alt_m: float
    v_north_mps: float
    v_east_mps: float
    v_up_mps: float = 0.0

    @property
    def pos_ned(self) -> NDArray[np.float64]:
        return np.array([self.north_m, self.east_m, -self.alt_m])

    @property
    def vel_ned(self) -> NDArray[np.float64]:
        return np.array([self.v_north_mps, self.v_east_mps, -self.v_up_mps])

    @property
    def ground_speed_mps(self) -> float:
        return math.hypot(self.v_north_mps, self.v_east_mps)

    @property
    def heading_rad(self) -> float:
        """Track angle over ground, clockwise from north."""
        return math.atan2(self.v_east_mps, self.v_north_mps)


@dataclass(frozen=True, kw_only=True)
class TrafficReport:
    """One surveillance report about another aircraft or an obstacle, in the local frame.

    ``velocity_valid`` is False when the sensor gives no velocity (radar positions only, or an
    ADS-B report without the velocity flag); the tracker then estimates it.
    ``track_id`` is the ICAO address for ADS-B or the obstacle id for radar.
    """

    t_s: float
    source: SensorSource
    track_id: int
    north_m: float
    east_m: float
    alt_m: float
    v_north_mps: float = 0.0
    v_east_mps: float = 0.0
    v_up_mps: float = 0.0
    velocity_valid: bool = True
    callsign: str = ""
    emitter_type: int | None = None
    stationary: bool = False  # declared a static obstacle (e.g. ADSB_EMITTER_TYPE_POINT_OBSTACLE)

    @property
    def pos_ned(self) -> NDArray[np.float64]:
        return np.array([self.north_m, self.east_m, -self.alt_m])

    @property
    def vel_ned(self) -> NDArray[np.float64]:
        return np.array([self.v_north_mps, self.v_east_mps, -self.v_up_mps])


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    """A point to fly through in the local frame; ``speed_mps`` None keeps the current speed."""

    north_m: float
    east_m: float
    alt_m: float
    speed_mps: float | None = None

    @property
    def pos_ned(self) -> NDArray[np.float64]:
        return np.array([self.north_m, self.east_m, -self.alt_m])


# MAVLink numbers used by the mission model (kept here so that the core needs no pymavlink).
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_MISSION_TYPE_MISSION = 0


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    """One mission item as the MAVLink mission protocol carries it (MISSION_ITEM_INT semantics,
    with coordinates in degrees rather than degE7). ``alt_m`` is interpreted per ``frame``:
    relative to home for the ``*_RELATIVE_ALT*`` frames, AMSL for the global frames."""

    seq: int
    command: int = MAV_CMD_NAV_WAYPOINT
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    mission_type: int = MAV_MISSION_TYPE_MISSION

    def with_seq(self, seq: int) -> "MissionItem":
        from dataclasses import replace

        return replace(self, seq=seq)

    def same_content(self, other: "MissionItem", *, tol_deg: float = 2e-7, tol_m: float = 0.01) -> bool:
        """Equal as the vehicle stores it: degE7 rounding on lat/lon, float32 on alt/params."""
        if (self.seq, self.command, self.frame, self.mission_type) != (
            other.seq,
            other.command,
            other.frame,
            other.mission_type,
        ):
            return False
        if abs(self.lat_deg - other.lat_deg) > tol_deg or abs(self.lon_deg - other.lon_deg) > tol_deg:
            return False
        if abs(self.alt_m - other.alt_m) > tol_m:
            return False
        for a, b in (
            (self.param1, other.param1),
            (self.param2, other.param2),
            (self.param3, other.param3),
            (self.param4, other.param4),
        ):
            if not (abs(a - b) <= 1e-3 * max(1.0, abs(a)) or (math.isnan(a) and math.isnan(b))):
                return False
        return True
