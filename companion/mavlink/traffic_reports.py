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

from companion.core.geo import GeoOrigin
from companion.core.model import TrafficReport
from companion.mavlink.fast_traffic import check_fields, dict_setter
from companion.mavlink.messages import (
    ADSB_EMITTER_TYPE_POINT_OBSTACLE,
    ADSB_FLAGS_VALID_ALTITUDE,
    ADSB_FLAGS_VALID_COORDS,
    ADSB_FLAGS_VALID_HEADING,
    ADSB_FLAGS_VALID_VELOCITY,
    MAV_FRAME_LOCAL_NED,
    AdsbVehicle,
    ObstacleDistance3d,
)

__all__ = [  # the flag names are re-exported for existing importers
    "ADSB_EMITTER_TYPE_POINT_OBSTACLE", "ADSB_FLAGS_VALID_ALTITUDE", "ADSB_FLAGS_VALID_COORDS",
    "ADSB_FLAGS_VALID_HEADING", "ADSB_FLAGS_VALID_VELOCITY", "MAV_FRAME_LOCAL_NED", "Refused",
    "adsb_to_report", "local_from_geodetic", "radar_to_report",
]


@dataclass(frozen=True, kw_only=True)
class Refused:
    """A message that cannot become a report; ``reason`` is a counter name."""

    reason: str


@functools.lru_cache(maxsize=8)
def _scales_of(home: GeoOrigin) -> tuple[float, float]:
    return home.metres_per_deg_lat, home.metres_per_deg_lon


# The last home asked about, with its scales and coordinates: every report of a flood uses the
# same GeoOrigin object, and hashing a frozen dataclass for the LRU cache costs more than the
# arithmetic. [home, (m_lat, m_lon), (m_lat, m_lon, lat0, lon0, alt0)]
_last_home: list[object] = [None, (0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0)]


def _scales(home: GeoOrigin) -> tuple[float, float]:
    if home is _last_home[0]:
        return _last_home[1]  # type: ignore[return-value]
    sc = _scales_of(home)
    _last_home[0], _last_home[1], _last_home[2] = home, sc, (*sc, home.lat_deg, home.lon_deg, home.alt_amsl_m)
    return sc


def local_from_geodetic(home: GeoOrigin, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
    """:func:`companion.core.geo.geodetic_to_local` (the same flat-Earth formula) for one scalar
    position without numpy: this runs for every traffic report, thousands per second in a
    flood, where the array version's overhead dominated. A test keeps the two equal."""
    m_lat, m_lon = _scales(home)
    north = (lat_deg - home.lat_deg) * m_lat
    east = ((lon_deg - home.lon_deg + 180.0) % 360.0 - 180.0) * m_lon
    return north, east, alt_amsl_m - home.alt_amsl_m


# TrafficReport is built without its dataclass __init__ (which costs microseconds a report in a
# flood): the instance dict is installed directly (see companion.mavlink.fast_traffic.check_fields,
# which checks the field names here, at import).
check_fields(TrafficReport, (
    "t_s", "source", "track_id", "north_m", "east_m", "alt_m", "v_north_mps", "v_east_mps", "v_up_mps",
    "velocity_valid", "callsign", "emitter_type", "stationary"))
_new = object.__new__
_set_dict = dict_setter(TrafficReport)
_VALID_POSITION = ADSB_FLAGS_VALID_COORDS | ADSB_FLAGS_VALID_ALTITUDE
_VALID_VELOCITY = ADSB_FLAGS_VALID_VELOCITY | ADSB_FLAGS_VALID_HEADING
_REFUSED = {reason: Refused(reason=reason) for reason in (
    "adsb_icao_zero", "adsb_icao_range", "adsb_invalid_flags", "adsb_non_finite", "adsb_out_of_range",
    "radar_unknown_frame", "radar_non_finite")}
_isfinite = math.isfinite
_cos, _sin = math.cos, math.sin
#: math.radians(x) is x * (pi / 180) in one C multiplication (CPython's mathmodule.c), so this
#: gives the same floats without a call per report.
_DEG_TO_RAD = math.pi / 180.0


def adsb_to_report(msg: AdsbVehicle, home: GeoOrigin, now: float) -> TrafficReport | Refused:
    """ADSB_VEHICLE -> report. Altitude (AMSL, either pressure or geometric) becomes altitude
    above home; heading + horizontal speed become north/east velocity (heading clockwise from
    north); vertical velocity is positive up. Time: ``now - tslc_s``: ``tslc`` (time since last
    communication, whole seconds) is how old the receiver's data for this aircraft is, so a
    report relayed from a stale entry (ArduPilot re-sends its traffic list at ~1 Hz, PX4
    re-emits what it heard) is stamped when the position was heard, and the tracker extrapolates
    it (or drops it as too old) instead of taking an old position for a current one.

    Runs for every ADS-B report (a flood is thousands a second), hence written flat: no
    generators, shared :class:`Refused` instances, no dataclass ``__init__``."""
    icao = msg.icao_address
    if icao == 0:
        return _REFUSED["adsb_icao_zero"]
    if icao > 0xFFFFFF:
        return _REFUSED["adsb_icao_range"]  # ICAO addresses are 24-bit
    flags = msg.flags
    if flags & _VALID_POSITION != _VALID_POSITION:
        return _REFUSED["adsb_invalid_flags"]
    lat, lon, alt_amsl = msg.lat_deg, msg.lon_deg, msg.alt_m
    hdg_deg, speed, v_up = msg.heading_deg, msg.hor_velocity_mps, msg.ver_velocity_mps
    # A finite sum means every term is finite (NaN and inf propagate); only a non-finite sum
    # (or an overflowing one) needs the term-by-term check.
    if not _isfinite(lat + lon + alt_amsl + hdg_deg + speed + v_up) and not (
            _isfinite(lat) and _isfinite(lon) and _isfinite(alt_amsl) and _isfinite(hdg_deg) and _isfinite(speed)
            and _isfinite(v_up)):
        return _REFUSED["adsb_non_finite"]
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):  # abs(lat) > 90 or abs(lon) > 180 (finite here)
        return _REFUSED["adsb_out_of_range"]
    # local_from_geodetic, inlined (the same expressions, so the same floats).
    if home is not _last_home[0]:
        _scales(home)
    m_lat, m_lon, lat0, lon0, alt0 = _last_home[2]  # type: ignore[misc]
    north = (lat - lat0) * m_lat
    east = ((lon - lon0 + 180.0) % 360.0 - 180.0) * m_lon
    vel_ok = flags & _VALID_VELOCITY == _VALID_VELOCITY
    emitter = msg.emitter_type
    stationary = emitter == ADSB_EMITTER_TYPE_POINT_OBSTACLE
    hdg = hdg_deg * _DEG_TO_RAD  # math.radians(hdg_deg)
    v = speed if vel_ok else 0.0
    report = _new(TrafficReport)
    _set_dict(report, {
        "t_s": now - float(msg.tslc_s), "source": "adsb", "track_id": int(icao), "north_m": north,
        "east_m": east, "alt_m": alt_amsl - alt0, "v_north_mps": v * _cos(hdg),
        "v_east_mps": v * _sin(hdg), "v_up_mps": v_up if vel_ok else 0.0,
        # A declared point obstacle does not move: its zero velocity is information.
        "velocity_valid": vel_ok or stationary, "callsign": msg.callsign, "emitter_type": emitter,
        "stationary": stationary,
    })
    return report


def radar_to_report(msg: ObstacleDistance3d, now: float) -> TrafficReport | Refused:
    """OBSTACLE_DISTANCE_3D in MAV_FRAME_LOCAL_NED (metres from home, z down) -> report (no
    velocity: the tracker estimates it from successive positions)."""
    if msg.frame != MAV_FRAME_LOCAL_NED:
        return _REFUSED["radar_unknown_frame"]
    x, y, z = msg.x_m, msg.y_m, msg.z_m
    if not (_isfinite(x) and _isfinite(y) and _isfinite(z)):
        return _REFUSED["radar_non_finite"]
    report = _new(TrafficReport)
    _set_dict(report, {
        "t_s": now, "source": "radar", "track_id": int(msg.obstacle_id), "north_m": x, "east_m": y, "alt_m": -z,
        "v_north_mps": 0.0, "v_east_mps": 0.0, "v_up_mps": 0.0, "velocity_valid": False, "callsign": "",
        "emitter_type": None, "stationary": False,
    })
    return report
