"""Encounter geometry for the real-autopilot lane: intruders placed from the vehicle's own
reported position and velocity so that, without avoidance, they pass through the point the
vehicle will occupy ``t_conflict_s`` later (a miss distance of zero), and the separation
judged afterwards on the autopilot's own positions. Pure; flat earth around a reference point
(errors well under a metre over the few kilometres of a test route)."""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_R_M = 6378137.0

GEOMETRIES = ("head_on", "crossing_left", "crossing_right", "overtaking", "climbing", "two_intruders")


def to_ne(lat_deg: float, lon_deg: float, ref: tuple[float, float]) -> tuple[float, float]:
    """(north_m, east_m) of a point from ``ref`` (lat_deg, lon_deg)."""
    n = math.radians(lat_deg - ref[0]) * EARTH_R_M
    e = math.radians(lon_deg - ref[1]) * EARTH_R_M * math.cos(math.radians(ref[0]))
    return n, e


def from_ne(north_m: float, east_m: float, ref: tuple[float, float]) -> tuple[float, float]:
    lat = ref[0] + math.degrees(north_m / EARTH_R_M)
    lon = ref[1] + math.degrees(east_m / (EARTH_R_M * math.cos(math.radians(ref[0]))))
    return lat, lon


@dataclass(frozen=True, kw_only=True)
class Intruder:
    """A straight-line intruder: position at autopilot time ``t0_s`` and constant velocity."""

    icao: int
    callsign: str
    north0_m: float
    east0_m: float
    alt0_amsl_m: float
    vn_mps: float
    ve_mps: float
    vu_mps: float
    t0_s: float

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(north_m, east_m, alt_amsl_m) at autopilot time ``t_s``."""
        dt = t_s - self.t0_s
        return (self.north0_m + self.vn_mps * dt, self.east0_m + self.ve_mps * dt, self.alt0_amsl_m + self.vu_mps * dt)

    @property
    def heading_rad(self) -> float:
        return math.atan2(self.ve_mps, self.vn_mps) % (2 * math.pi)

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.vn_mps, self.ve_mps)


def place(geometry: str, *, own_north_m: float, own_east_m: float, own_alt_amsl_m: float, own_vn_mps: float,
          own_ve_mps: float, t0_s: float, t_conflict_s: float, climb_from_m: float = 60.0) -> list[Intruder]:
    """Intruders for ``geometry`` aimed at the vehicle's own position ``t_conflict_s`` ahead,
    dead-reckoned from its reported velocity (level flight). Speeds: head-on 30 m/s, crossing
    25 m/s at 90 deg, overtaking a slower aircraft at 25 % of the vehicle's ground speed,
    climbing: crossing at 20 m/s while climbing through the route from ``climb_from_m`` below;
    two intruders: head-on and crossing from the right, 8 s apart."""
    if geometry not in GEOMETRIES:
        raise ValueError(f"unknown geometry {geometry!r}; one of {', '.join(GEOMETRIES)}")
    speed = math.hypot(own_vn_mps, own_ve_mps)
    if speed < 1.0:
        raise ValueError(f"vehicle ground speed {speed:.1f} m/s: too slow to aim an encounter at")
    un, ue = own_vn_mps / speed, own_ve_mps / speed  # along-track unit vector
    rn, re = -ue, un  # to the vehicle's right

    def aimed(icao: int, callsign: str, vn: float, ve: float, vu: float, t_c: float, dz0: float = 0.0) -> Intruder:
        pn = own_north_m + own_vn_mps * t_c
        pe = own_east_m + own_ve_mps * t_c
        return Intruder(icao=icao, callsign=callsign, north0_m=pn - vn * t_c, east0_m=pe - ve * t_c,
                        alt0_amsl_m=own_alt_amsl_m + dz0, vn_mps=vn, ve_mps=ve, vu_mps=vu, t0_s=t0_s)

    T = t_conflict_s
    if geometry == "head_on":
        return [aimed(0xC0FFEE, "HEADON", -30 * un, -30 * ue, 0.0, T)]
    if geometry == "crossing_left":  # comes from the vehicle's left, flying to its right
        return [aimed(0xC0FF01, "XLEFT", 25 * rn, 25 * re, 0.0, T)]
    if geometry == "crossing_right":
        return [aimed(0xC0FF02, "XRIGHT", -25 * rn, -25 * re, 0.0, T)]
    if geometry == "overtaking":
        return [aimed(0xC0FF03, "SLOW", 0.25 * speed * un, 0.25 * speed * ue, 0.0, T)]
    if geometry == "climbing":
        vu = climb_from_m / T
        return [aimed(0xC0FF04, "CLIMB", -20 * rn, -20 * re, vu, T, dz0=-climb_from_m)]
    return [aimed(0xC0FF05, "HEADON2", -30 * un, -30 * ue, 0.0, T),
            aimed(0xC0FF06, "XRIGHT2", -25 * rn, -25 * re, 0.0, T + 8.0)]


@dataclass(frozen=True, kw_only=True)
class Separation:
    """Closest approach of the vehicle (its reported positions) to one intruder."""

    icao: int
    min_horizontal_m: float  # over the whole record
    min_3d_m: float
    min_horizontal_in_layer_m: float  # horizontal distance while also vertically inside the volume (inf: never)
    lost: bool  # inside the cylinder radius_m x height_m at some instant


def separation(track: list[tuple[float, float, float, float]], intruder: Intruder, *, radius_m: float,
               height_m: float, substeps: int = 10) -> Separation:
    """``track``: the vehicle's (t_s, north_m, east_m, alt_amsl_m), time ordered. Linear
    interpolation between samples (``substeps`` per interval) so that a fast closure between two
    position reports is not missed."""
    best_h = best_3d = best_layer = math.inf
    lost = False
    for (t0, n0, e0, a0), (t1, n1, e1, a1) in zip(track, track[1:] or track):
        steps = substeps if t1 > t0 else 1
        for k in range(steps + 1):
            f = k / steps
            t, n, e, a = t0 + (t1 - t0) * f, n0 + (n1 - n0) * f, e0 + (e1 - e0) * f, a0 + (a1 - a0) * f
            inn, ine, ina = intruder.at(t)
            h = math.hypot(n - inn, e - ine)
            dz = abs(a - ina)
            best_h = min(best_h, h)
            best_3d = min(best_3d, math.hypot(h, dz))
            if dz < height_m:
                best_layer = min(best_layer, h)
                if h < radius_m:
                    lost = True
    return Separation(icao=intruder.icao, min_horizontal_m=best_h, min_3d_m=best_3d,
                      min_horizontal_in_layer_m=best_layer, lost=lost)
