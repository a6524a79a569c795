"""The lane's encounter placement (no SITL needed): every geometry puts each intruder on a
zero-miss collision course with a vehicle that keeps its reported velocity, from the side the
name says, so a run without avoidance loses separation by construction."""

from __future__ import annotations

import math

import pytest

from tests.autopilot.encounter import GEOMETRIES, place, separation

RADIUS_M, HEIGHT_M = 100.0, 50.0


def _straight(vn: float, ve: float, alt: float, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
    return [(t0 + k, vn * k, ve * k, alt) for k in range(int(t1 - t0) + 1)]


@pytest.mark.parametrize("geometry", GEOMETRIES)
@pytest.mark.parametrize("own", [(10.0, 0.0), (0.0, -22.0), (3.5, 3.5)])
def test_unavoided_vehicle_loses_separation(geometry: str, own: tuple[float, float]) -> None:
    vn, ve = own
    intruders = place(geometry, own_north_m=0.0, own_east_m=0.0, own_alt_amsl_m=664.0, own_vn_mps=vn, own_ve_mps=ve,
                      t0_s=100.0, t_conflict_s=45.0)
    assert len(intruders) == (2 if geometry == "two_intruders" else 1)
    track = _straight(vn, ve, 664.0, 100.0, 200.0)
    for it in intruders:
        s = separation(track, it, radius_m=RADIUS_M, height_m=HEIGHT_M)
        assert s.lost and s.min_3d_m < 1.0, (geometry, s)
        # First reported well outside the volume: the companion has time to act (overtaking
        # closes slowly, so it starts nearer: 0.75 x 45 s x the vehicle's speed ahead).
        n, e, a = it.at(100.0)
        assert math.hypot(n, e) > 1.5 * RADIUS_M or abs(a - 664.0) >= HEIGHT_M


@pytest.mark.parametrize("geometry,side", [("crossing_left", -1), ("crossing_right", 1)])
def test_crossing_traffic_comes_from_the_named_side(geometry: str, side: int) -> None:
    (it,) = place(geometry, own_north_m=0.0, own_east_m=0.0, own_alt_amsl_m=600.0, own_vn_mps=10.0, own_ve_mps=0.0,
                  t0_s=0.0, t_conflict_s=45.0)
    assert math.copysign(1, it.east0_m) == side  # flying north: east is the right
    assert it.ve_mps * side < 0  # and flying towards the route


def test_overtaking_intruder_is_ahead_and_slower_and_climber_climbs() -> None:
    (slow,) = place("overtaking", own_north_m=0.0, own_east_m=0.0, own_alt_amsl_m=600.0, own_vn_mps=10.0,
                    own_ve_mps=0.0, t0_s=0.0, t_conflict_s=45.0)
    assert slow.north0_m > 0 and 0 < slow.vn_mps < 10.0 and slow.ve_mps == 0
    (climber,) = place("climbing", own_north_m=0.0, own_east_m=0.0, own_alt_amsl_m=600.0, own_vn_mps=10.0,
                       own_ve_mps=0.0, t0_s=0.0, t_conflict_s=45.0)
    assert climber.alt0_amsl_m < 600.0 - HEIGHT_M and climber.vu_mps > 0


def test_separation_is_measured_between_reports() -> None:
    # Two reports 1 s apart straddle the intruder's passage: interpolation sees the close pass.
    (it,) = place("head_on", own_north_m=0.0, own_east_m=0.0, own_alt_amsl_m=600.0, own_vn_mps=20.0, own_ve_mps=0.0,
                  t0_s=0.0, t_conflict_s=10.5)
    s = separation([(10.0, 200.0, 0.0, 600.0), (11.0, 220.0, 0.0, 600.0)], it, radius_m=RADIUS_M, height_m=HEIGHT_M)
    assert s.min_horizontal_m < 1.0 and s.lost


def test_vertical_separation_counts_for_a_cylinder() -> None:
    (it,) = place("head_on", own_north_m=0.0, own_east_m=0.0, own_alt_amsl_m=600.0, own_vn_mps=10.0, own_ve_mps=0.0,
                  t0_s=0.0, t_conflict_s=45.0)
    track = [(t, n, e, 600.0 + HEIGHT_M + 5.0) for t, n, e, _ in _straight(10.0, 0.0, 600.0, 0.0, 90.0)]
    s = separation(track, it, radius_m=RADIUS_M, height_m=HEIGHT_M)
    assert not s.lost and s.min_horizontal_m < 1.0 and s.min_horizontal_in_layer_m == math.inf


def test_unknown_geometry_is_named() -> None:
    with pytest.raises(ValueError, match="unknown geometry 'spiral'"):
        place("spiral", own_north_m=0, own_east_m=0, own_alt_amsl_m=0, own_vn_mps=5, own_ve_mps=0, t0_s=0,
              t_conflict_s=10)
