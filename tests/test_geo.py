"""Flat-Earth geodesy against the exact WGS-84 ECEF -> ENU transform (evaluated here by hand),
published reference values, round trips, the antimeridian, and the documented error bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core import geo
from companion.core.geo import GeoOrigin


def exact_enu(origin: GeoOrigin, lat_deg, lon_deg, alt_m) -> np.ndarray:
    """East/north/up of geodetic point(s) in the tangent frame at ``origin``: rotate the ECEF
    difference by the standard ENU rotation (independent of the flat-Earth code)."""
    p = geo.geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    o = geo.geodetic_to_ecef(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    la, lo = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    rot = np.array(
        [
            [-math.sin(lo), math.cos(lo), 0.0],
            [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
            [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
        ]
    )
    return (p - o) @ rot.T


def ring_ned(range_m: float, n_dirs: int = 8) -> np.ndarray:
    th = np.radians(np.arange(n_dirs) * 360.0 / n_dirs)
    return np.stack([range_m * np.cos(th), range_m * np.sin(th), np.zeros(n_dirs)], axis=-1)


def flat_vs_exact_horizontal_error(origin: GeoOrigin, ned: np.ndarray) -> np.ndarray:
    lat, lon, alt = geo.ned_to_geodetic(origin, ned)
    enu = exact_enu(origin, lat, lon, alt)
    return np.hypot(enu[..., 0] - ned[..., 1], enu[..., 1] - ned[..., 0])


# --------------------------------------------------------------------------------------------
# Reference values


def test_ecef_known_points():
    np.testing.assert_allclose(geo.geodetic_to_ecef(0.0, 0.0, 0.0), [geo.WGS84_A_M, 0.0, 0.0], atol=1e-6)
    b = geo.WGS84_A_M * (1.0 - geo.WGS84_F)  # polar radius 6356752.314 m
    np.testing.assert_allclose(geo.geodetic_to_ecef(90.0, 0.0, 0.0), [0.0, 0.0, b], atol=1e-6)
    assert b == pytest.approx(6356752.3142, abs=1e-3)
    np.testing.assert_allclose(geo.geodetic_to_ecef(0.0, 90.0, 100.0), [0.0, geo.WGS84_A_M + 100.0, 0.0], atol=1e-6)


def test_metres_per_degree_published_values_at_equator():
    o = GeoOrigin(lat_deg=0.0, lon_deg=0.0)
    # The commonly published lengths of a degree at the equator: 110.574 km and 111.320 km.
    assert o.metres_per_deg_lat == pytest.approx(110574.0, abs=1.0)
    assert o.metres_per_deg_lon == pytest.approx(111320.0, abs=1.0)


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 45.0, 60.0, 75.0, -45.0])
@pytest.mark.parametrize("alt_m", [0.0, 2500.0])
def test_metres_per_degree_match_exact_ellipsoid(lat_deg, alt_m):
    # Independent reference: central difference of the exact ECEF position, +-0.001 deg.
    o = GeoOrigin(lat_deg=lat_deg, lon_deg=10.0, alt_amsl_m=alt_m)
    h = 1e-3
    dlat = np.linalg.norm(geo.geodetic_to_ecef(lat_deg + h, 10.0, alt_m) - geo.geodetic_to_ecef(lat_deg - h, 10.0, alt_m))
    dlon = np.linalg.norm(geo.geodetic_to_ecef(lat_deg, 10.0 + h, alt_m) - geo.geodetic_to_ecef(lat_deg, 10.0 - h, alt_m))
    assert o.metres_per_deg_lat == pytest.approx(dlat / (2 * h), abs=1e-3)
    assert o.metres_per_deg_lon == pytest.approx(dlon / (2 * h), abs=1e-3)


@pytest.mark.parametrize("lat_deg", [0.0, 23.5, 47.0, -55.0, 70.0, 85.0])
def test_first_order_exact_near_origin(lat_deg):
    # Within 10 m of the origin the flat model must agree with the exact transform to well
    # under a millimetre, in every direction and in altitude (radii of curvature are right).
    origin = GeoOrigin(lat_deg=lat_deg, lon_deg=-122.0, alt_amsl_m=350.0)
    ned = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [-7.0, 7.0, -5.0], [3.0, -9.0, 4.0]])
    lat, lon, alt = geo.ned_to_geodetic(origin, ned)
    enu = exact_enu(origin, lat, lon, alt)
    np.testing.assert_allclose(enu, np.stack([ned[:, 1], ned[:, 0], -ned[:, 2]], axis=-1), atol=1e-4)


# --------------------------------------------------------------------------------------------
# The documented error bounds


@pytest.mark.parametrize("lat_deg", [0.0, 47.0, 70.0, -47.0])
def test_horizontal_error_at_10km_within_documented_bound(lat_deg):
    origin = GeoOrigin(lat_deg=lat_deg, lon_deg=8.5, alt_amsl_m=500.0)
    err = flat_vs_exact_horizontal_error(origin, ring_ned(10_000.0))
    assert err.max() <= geo.HORIZONTAL_ERROR_BOUND_AT_10KM_M
    # The docstring's figures: ~8.8 m * |tan(lat)|, 0.006 m at the equator.
    expected = 8.8 * abs(math.tan(math.radians(lat_deg)))
    assert err.max() == pytest.approx(expected, rel=0.1, abs=0.01)


def test_documented_bound_is_tight_not_padded():
    # The bound is meant to describe the truth: the worst case it covers (70 deg) uses most of it.
    err = flat_vs_exact_horizontal_error(GeoOrigin(lat_deg=70.0, lon_deg=0.0), ring_ned(10_000.0))
    assert err.max() > 0.9 * geo.HORIZONTAL_ERROR_BOUND_AT_10KM_M


def test_error_grows_with_square_of_range():
    origin = GeoOrigin(lat_deg=47.0, lon_deg=8.5)
    e10 = flat_vs_exact_horizontal_error(origin, ring_ned(10_000.0)).max()
    e1 = flat_vs_exact_horizontal_error(origin, ring_ned(1_000.0)).max()
    assert e10 / e1 == pytest.approx(100.0, rel=0.05)


@pytest.mark.parametrize("lat_deg", [0.0, 47.0, 70.0])
def test_separation_error_near_10km(lat_deg):
    # Two objects 150 m apart, 10 km from the reference, in 8 directions:
    # their separation as the flat model sees it vs the exact 3-D distance (36 orientations).
    origin = GeoOrigin(lat_deg=lat_deg, lon_deg=8.5)
    base = ring_ned(10_000.0)
    worst = 0.0
    for k in range(36):
        phi = math.radians(10.0 * k)
        other = base + np.array([150.0 * math.cos(phi), 150.0 * math.sin(phi), 0.0])
        e1 = exact_enu(origin, *geo.ned_to_geodetic(origin, base))
        e2 = exact_enu(origin, *geo.ned_to_geodetic(origin, other))
        true_sep = np.linalg.norm(e2 - e1, axis=1)
        worst = max(worst, float(np.max(np.abs(true_sep - 150.0) / 150.0)))
    assert worst <= geo.SEPARATION_ERROR_FRACTION_AT_10KM


def test_down_is_minus_altitude_difference_by_design():
    origin = GeoOrigin(lat_deg=47.0, lon_deg=8.5, alt_amsl_m=400.0)
    ned = geo.geodetic_to_ned(origin, [47.05, 47.0], [8.5, 8.6], [400.0, 520.0])
    np.testing.assert_allclose(ned[:, 2], [0.0, -120.0], atol=1e-9)
    # ...whereas the tangent plane puts a level point 10 km away ~7.8 m below.
    lat, lon, alt = geo.ned_to_geodetic(origin, np.array([10_000.0, 0.0, 0.0]))
    assert exact_enu(origin, lat, lon, alt)[2] == pytest.approx(-7.85, abs=0.05)


# --------------------------------------------------------------------------------------------
# Round trips, shapes, wrap


@settings(max_examples=60, deadline=None)
@given(
    lat0=st.floats(-85.0, 85.0),
    lon0=st.floats(-180.0, 180.0),
    alt0=st.floats(-100.0, 3000.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_round_trip_vectorised(lat0, lon0, alt0, seed):
    origin = GeoOrigin(lat_deg=lat0, lon_deg=lon0, alt_amsl_m=alt0)
    rng = np.random.default_rng(seed)
    ned = rng.uniform(-20_000.0, 20_000.0, (50, 3))
    ned[:, 2] = rng.uniform(-2000.0, 500.0, 50)
    lat, lon, alt = geo.ned_to_geodetic(origin, ned)
    assert lat.shape == lon.shape == alt.shape == (50,)
    assert ((lon >= -180.0) & (lon < 180.0)).all()
    back = geo.geodetic_to_ned(origin, lat, lon, alt)
    assert back.shape == (50, 3)
    np.testing.assert_allclose(back, ned, atol=1e-6)


def test_round_trip_scalar_helpers():
    origin = GeoOrigin(lat_deg=-33.9, lon_deg=151.2, alt_amsl_m=20.0)
    lat, lon, alt = geo.local_to_geodetic(origin, 1234.5, -678.9, 120.0)
    assert alt == pytest.approx(140.0)
    n, e, up = geo.geodetic_to_local(origin, lat, lon, alt)
    assert (n, e, up) == pytest.approx((1234.5, -678.9, 120.0), abs=1e-6)


def test_shapes_broadcast():
    origin = GeoOrigin(lat_deg=10.0, lon_deg=20.0)
    assert geo.geodetic_to_ned(origin, 10.0, 20.0, 0.0).shape == (3,)
    assert geo.geodetic_to_ned(origin, np.zeros((4, 2)) + 10.0, 20.0, 0.0).shape == (4, 2, 3)
    lat, lon, alt = geo.ned_to_geodetic(origin, np.zeros((4, 2, 3)))
    assert lat.shape == (4, 2)
    with pytest.raises(ValueError, match="last axis of length 3"):
        geo.ned_to_geodetic(origin, np.zeros((4, 2)))


def test_antimeridian():
    origin = GeoOrigin(lat_deg=-17.0, lon_deg=179.99)
    # 0.02 deg east across the date line is a short hop east, not 359.98 deg west.
    ned = geo.geodetic_to_ned(origin, -17.0, -179.99, 0.0)
    assert ned[1] == pytest.approx(0.02 * origin.metres_per_deg_lon, rel=1e-9)
    assert ned[1] > 0
    # Flying 5 km east from the origin lands at a longitude wrapped into [-180, 180).
    lat, lon, _ = geo.ned_to_geodetic(origin, np.array([0.0, 5000.0, 0.0]))
    assert -180.0 <= lon < -179.9
    np.testing.assert_allclose(geo.geodetic_to_ned(origin, lat, lon, 0.0), [0.0, 5000.0, 0.0], atol=1e-6)
    # The exact transform agrees that the hop is short.
    assert exact_enu(origin, -17.0, -179.99, 0.0)[0] == pytest.approx(ned[1], abs=0.01)
    # An origin given as -180 and one given as +180 are the same place.
    a = geo.geodetic_to_ned(GeoOrigin(lat_deg=0.0, lon_deg=180.0), 0.0, -179.5, 0.0)
    b = geo.geodetic_to_ned(GeoOrigin(lat_deg=0.0, lon_deg=-180.0), 0.0, -179.5, 0.0)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_origin_validation():
    with pytest.raises(ValueError, match="latitude"):
        GeoOrigin(lat_deg=89.5, lon_deg=0.0)
    with pytest.raises(ValueError, match="latitude"):
        GeoOrigin(lat_deg=float("nan"), lon_deg=0.0)
    with pytest.raises(ValueError, match="longitude"):
        GeoOrigin(lat_deg=0.0, lon_deg=181.0)
    with pytest.raises(ValueError, match="altitude"):
        GeoOrigin(lat_deg=0.0, lon_deg=0.0, alt_amsl_m=float("inf"))


def test_wrap_pi():
    a = geo.wrap_pi(np.array([0.0, math.pi, -math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 7.0, 100.0]))
    assert ((a >= -math.pi) & (a < math.pi)).all()
    raw = np.array([0.0, math.pi, -math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 7.0, 100.0])
    np.testing.assert_allclose(np.cos(a), np.cos(raw), atol=1e-12)
    np.testing.assert_allclose(np.sin(a), np.sin(raw), atol=1e-12)
    np.testing.assert_allclose(a[:5], [0.0, -math.pi, -math.pi, -math.pi / 2, math.pi / 2])
