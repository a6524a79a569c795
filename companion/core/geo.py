"""Flat-Earth geodesy: geodetic lat/lon/alt <-> local north/east/down about a reference point.

Earth model: WGS-84 ellipsoid, linearised at the reference point (a local tangent plane, as the
paper assumes for radar ranges under 10 km). North and east are arc lengths along the meridian
and the parallel using the ellipsoid's radii of curvature at the reference latitude; "down" is
minus the altitude difference, so a point at the reference altitude has ``down = 0`` whatever
its distance. That is deliberate: separation standards are stated in altitude, not in height
above a tangent plane (which would put a level intruder 10 km away 7.8 m "below" us).

Error of the approximation (measured in ``tests/test_geo.py`` against the exact WGS-84
ECEF -> ENU transform, 8 directions): the horizontal position of a point 10 km from the
reference is off by about ``8.8 m * |tan(lat)|`` (0.006 m at the equator, 9.4 m at 47 deg, 24 m
at 70 deg; it grows with the square of the range: 0.24 m at 1 km and 70 deg). The bound
``HORIZONTAL_ERROR_BOUND_AT_10KM_M`` covers |lat| <= 70 deg. What separation depends on, the
geometry between two nearby objects mapped by the same projection, is distorted far less: a
150 m separation 10 km from the reference is misjudged by at most 0.43 % (0.64 m) at 70 deg
and 0.17 % at 47 deg; see ``SEPARATION_ERROR_FRACTION_AT_10KM``. Use a reference point near
the operating area.

All functions are pure and vectorised: inputs broadcast, so scalars, ``(n,)`` columns or
``(n, 3)`` arrays all work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

#: Documented, tested bound on the horizontal error of the flat-Earth model at 10 km range,
#: for reference latitudes |lat| <= 70 deg (measured maximum 24.0 m, at 70 deg).
HORIZONTAL_ERROR_BOUND_AT_10KM_M = 25.0
#: Tested bound on the relative error of a short separation 10 km from the reference,
#: |lat| <= 70 deg (measured maximum 0.43 %).
SEPARATION_ERROR_FRACTION_AT_10KM = 0.005


@dataclass(frozen=True, kw_only=True)
class GeoOrigin:
    """The reference point of the local frame (home, or a scenario origin).

    ``alt_amsl_m`` is the altitude above mean sea level (treated as ellipsoid height: the
    difference cancels in the local frame, which only uses altitude differences).
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.lat_deg) or abs(self.lat_deg) > 89.0:
            raise ValueError(f"origin latitude {self.lat_deg} deg must be finite and within +-89 deg")
        if not np.isfinite(self.lon_deg) or abs(self.lon_deg) > 180.0:
            raise ValueError(f"origin longitude {self.lon_deg} deg must be within +-180 deg")
        if not np.isfinite(self.alt_amsl_m):
            raise ValueError("origin altitude must be finite")

    @property
    def meridian_radius_m(self) -> float:
        """Radius of curvature in the meridian (north-south) at the origin, metres."""
        s = np.sin(np.radians(self.lat_deg))
        return float(WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s * s) ** 1.5)

    @property
    def prime_vertical_radius_m(self) -> float:
        """Radius of curvature in the prime vertical (east-west) at the origin, metres."""
        s = np.sin(np.radians(self.lat_deg))
        return float(WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * s * s))

    @property
    def metres_per_deg_lat(self) -> float:
        return float((self.meridian_radius_m + self.alt_amsl_m) * np.pi / 180.0)

    @property
    def metres_per_deg_lon(self) -> float:
        return float(
            (self.prime_vertical_radius_m + self.alt_amsl_m)
            * np.cos(np.radians(self.lat_deg))
            * np.pi
            / 180.0
        )


def _wrap_lon_deg(dlon_deg: NDArray[np.float64]) -> NDArray[np.float64]:
    return (dlon_deg + 180.0) % 360.0 - 180.0


def geodetic_to_ned(
    origin: GeoOrigin, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_amsl_m: ArrayLike
) -> NDArray[np.float64]:
    """Geodetic position(s) to local NED metres about ``origin``.

    Returns an array of shape ``broadcast(lat, lon, alt).shape + (3,)``: north, east, down.
    """
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    alt = np.asarray(alt_amsl_m, dtype=float)
    north = (lat - origin.lat_deg) * origin.metres_per_deg_lat
    east = _wrap_lon_deg(lon - origin.lon_deg) * origin.metres_per_deg_lon
    down = -(alt - origin.alt_amsl_m)
    north, east, down = np.broadcast_arrays(north, east, down)
    return np.stack([north, east, down], axis=-1)


def ned_to_geodetic(
    origin: GeoOrigin, ned_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Local NED metres (shape ``(..., 3)``) to ``(lat_deg, lon_deg, alt_amsl_m)`` arrays."""
    ned = np.asarray(ned_m, dtype=float)
    if ned.shape[-1] != 3:
        raise ValueError(f"ned_m must have a last axis of length 3, got shape {ned.shape}")
    lat = origin.lat_deg + ned[..., 0] / origin.metres_per_deg_lat
    lon = _wrap_lon_deg(origin.lon_deg + ned[..., 1] / origin.metres_per_deg_lon)
    alt = origin.alt_amsl_m - ned[..., 2]
    return lat, lon, alt


def local_to_geodetic(
    origin: GeoOrigin, north_m: float, east_m: float, alt_m: float
) -> tuple[float, float, float]:
    """Scalar helper: local north/east and altitude above the origin -> lat, lon, AMSL alt."""
    lat, lon, alt = ned_to_geodetic(origin, np.array([north_m, east_m, -alt_m]))
    return float(lat), float(lon), float(alt)


def geodetic_to_local(
    origin: GeoOrigin, lat_deg: float, lon_deg: float, alt_amsl_m: float
) -> tuple[float, float, float]:
    """Scalar helper: lat, lon, AMSL alt -> local north, east and altitude above the origin."""
    ned = geodetic_to_ned(origin, lat_deg, lon_deg, alt_amsl_m)
    return float(ned[0]), float(ned[1]), float(-ned[2])


def geodetic_to_ecef(
    lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike
) -> NDArray[np.float64]:
    """Exact WGS-84 geodetic -> ECEF (metres), shape ``broadcast + (3,)``. Used to measure the
    flat-Earth error; not on any hot path."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    h = np.asarray(h_m, dtype=float)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    x = (n + h) * np.cos(lat) * np.cos(lon)
    y = (n + h) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * np.sin(lat)
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1)


def wrap_pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angle(s) to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi
