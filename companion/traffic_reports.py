"""Surveillance messages (ADSB_VEHICLE, OBSTACLE_DISTANCE_3D) -> TrafficReports in the local
frame, or the reason they are refused. Pure: message, home and time in; report or reason out.

What is refused here (before the tracker's own plausibility gates): ADS-B without valid
coordinates or altitude, non-finite values, |lat| > 90 or |lon| > 180, ICAO address 0 (not an
address) or above 24 bits, and radar positions in any frame but MAV_FRAME_LOCAL_NED (the only frame whose origin
we know: the vehicle's home).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from companion.codec import AdsbVehicle, ObstacleDistance3d
from companion.geo import GeoOrigin
from companion.model import TrafficReport

MAV_FRAME_LOCAL_NED = 1
ADSB_FLAGS_VALID_COORDS = 0x01
ADSB_FLAGS_VALID_ALTITUDE = 0x02
ADSB_FLAGS_VALID_HEADING = 0x04
ADSB_FLAGS_VALID_VELOCITY = 0x08
ADSB_EMITTER_TYPE_POINT_OBSTACLE = 19


@dataclass(frozen=True, kw_only=True)
class Refused:
    """A message that cannot become a report; ``reason`` is a counter name."""

    reason: str


@functools.lru_cache(maxsize=8)
def _scales(home: GeoOrigin) -> tuple[float, float]:
    return home.metres_per_deg_lat, home.metres_per_deg_lon


def local_from_geodetic(home: GeoOrigin, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
    """:func:`companion.geo.geodetic_to_local` (the same flat-Earth formula) for one scalar
    position without numpy: this runs for every traffic report, thousands per second in a
    flood, where the array version's overhead dominated. A test keeps the two equal."""
    m_lat, m_lon = _scales(home)
    north = (lat_deg - home.lat_deg) * m_lat
    east = ((lon_deg - home.lon_deg + 180.0) % 360.0 - 180.0) * m_lon
    return north, east, alt_amsl_m - home.alt_amsl_m


def adsb_to_report(msg: AdsbVehicle, home: GeoOrigin, now: float) -> TrafficReport | Refused:
    """ADSB_VEHICLE -> report. Altitude (AMSL, either pressure or geometric) becomes altitude
    above home; heading + horizontal speed become north/east velocity (heading clockwise from
    north); vertical velocity is positive up. Time: ``now`` (the message's ``tslc`` is the time
    since the *transponder* was last heard, not the position's age, so it is not subtracted)."""
    if msg.icao_address == 0:
        return Refused(reason="adsb_icao_zero")
    if msg.icao_address > 0xFFFFFF:
        return Refused(reason="adsb_icao_range")  # ICAO addresses are 24-bit
    if not (msg.flags & ADSB_FLAGS_VALID_COORDS) or not (msg.flags & ADSB_FLAGS_VALID_ALTITUDE):
        return Refused(reason="adsb_invalid_flags")
    values = (msg.lat_deg, msg.lon_deg, msg.alt_m, msg.heading_deg, msg.hor_velocity_mps, msg.ver_velocity_mps)
    if not all(math.isfinite(v) for v in values):
        return Refused(reason="adsb_non_finite")
    if abs(msg.lat_deg) > 90.0 or abs(msg.lon_deg) > 180.0:
        return Refused(reason="adsb_out_of_range")
    north, east, alt = local_from_geodetic(home, msg.lat_deg, msg.lon_deg, msg.alt_m)
    vel_ok = bool(msg.flags & ADSB_FLAGS_VALID_VELOCITY) and bool(msg.flags & ADSB_FLAGS_VALID_HEADING)
    stationary = msg.emitter_type == ADSB_EMITTER_TYPE_POINT_OBSTACLE
    hdg = math.radians(msg.heading_deg)
    v = msg.hor_velocity_mps if vel_ok else 0.0
    return TrafficReport(
        t_s=now, source="adsb", track_id=int(msg.icao_address), north_m=north, east_m=east, alt_m=alt,
        v_north_mps=v * math.cos(hdg), v_east_mps=v * math.sin(hdg),
        v_up_mps=msg.ver_velocity_mps if vel_ok else 0.0,
        # A declared point obstacle does not move: its zero velocity is information.
        velocity_valid=vel_ok or stationary, callsign=msg.callsign, emitter_type=msg.emitter_type,
        stationary=stationary,
    )


def radar_to_report(msg: ObstacleDistance3d, now: float) -> TrafficReport | Refused:
    """OBSTACLE_DISTANCE_3D in MAV_FRAME_LOCAL_NED (metres from home, z down) -> report (no
    velocity: the tracker estimates it from successive positions)."""
    if msg.frame != MAV_FRAME_LOCAL_NED:
        return Refused(reason="radar_unknown_frame")
    if not all(math.isfinite(v) for v in (msg.x_m, msg.y_m, msg.z_m)):
        return Refused(reason="radar_non_finite")
    return TrafficReport(t_s=now, source="radar", track_id=int(msg.obstacle_id), north_m=msg.x_m,
                         east_m=msg.y_m, alt_m=-msg.z_m, velocity_valid=False)
