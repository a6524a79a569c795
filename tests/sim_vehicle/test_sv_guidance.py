"""Guidance: cross-track feedback on straight legs, corners within the turn envelope, loiter."""

from __future__ import annotations

import math

import pytest

from sim_vehicle.dynamics import VehicleParams, VehicleState, step, turn_radius_m
from sim_vehicle.guidance import Leg, follow_leg, hold_position, leg_progress, leg_reached
from sim_vehicle.scenario import VehicleSpec

DT = 0.02


@pytest.mark.parametrize("offset_m,heading_deg", [(50.0, 0.0), (-120.0, 30.0), (200.0, 180.0), (0.0, 90.0)])
def test_straight_leg_is_captured_and_followed_with_bounded_cross_track(offset_m, heading_deg):
    params = VehicleParams.from_spec(VehicleSpec())
    leg = Leg(from_north_m=0, from_east_m=0, to_north_m=6000, to_east_m=0, alt_m=100, speed_mps=20)
    s = VehicleState(t_s=0, north_m=0, east_m=offset_m, alt_m=100, heading_rad=math.radians(heading_deg), speed_mps=20)
    worst_after_capture = 0.0
    for i in range(int(120 / DT)):
        s = step(s, follow_leg(s, leg, params), params, DT)
        if s.t_s > 60:
            worst_after_capture = max(worst_after_capture, abs(leg_progress(s, leg).cross_track_m))
    assert worst_after_capture < 1.0
    assert abs(leg_progress(s, leg).cross_track_m) < 1.0


def test_ninety_degree_corner_is_flown_within_the_turn_radius_envelope():
    spec = VehicleSpec()
    params = VehicleParams.from_spec(spec)
    r_min = turn_radius_m(spec.cruise_speed_mps, math.radians(spec.max_bank_deg))
    legs = [
        Leg(from_north_m=0, from_east_m=0, to_north_m=1500, to_east_m=0, alt_m=100, speed_mps=20),
        Leg(from_north_m=1500, from_east_m=0, to_north_m=1500, to_east_m=1500, alt_m=100, speed_mps=20),
    ]
    s = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=100, heading_rad=0, speed_mps=20)
    i, worst = 0, 0.0
    reached = []
    while s.t_s < 300 and i < 2:
        s = step(s, follow_leg(s, legs[i], params), params, DT)
        # distance from the planned polyline (two legs meeting at the corner)
        d1 = abs(s.east_m) if s.north_m <= 1500 else math.hypot(s.north_m - 1500, s.east_m)
        d2 = abs(s.north_m - 1500) if s.east_m >= 0 else math.hypot(s.north_m - 1500, s.east_m)
        worst = max(worst, min(d1, d2))
        if leg_reached(s, legs[i], params.acceptance_radius_m):
            reached.append((i, s.t_s))
            i += 1
    assert [r[0] for r in reached] == [0, 1]
    assert worst <= r_min  # eq (7): the corner cannot be cut tighter than R; we stay inside R
    assert abs(math.degrees(s.heading_rad) - 90) < 2


def test_passing_a_waypoint_counts_as_reached():
    leg = Leg(from_north_m=0, from_east_m=0, to_north_m=100, to_east_m=0, alt_m=100, speed_mps=20)
    beside = VehicleState(t_s=0, north_m=101, east_m=80, alt_m=100, heading_rad=0, speed_mps=20)
    before = VehicleState(t_s=0, north_m=90, east_m=80, alt_m=100, heading_rad=0, speed_mps=20)
    assert leg_reached(beside, leg, 30.0)
    assert not leg_reached(before, leg, 30.0)


def test_fixed_wing_loiter_settles_on_the_loiter_circle():
    params = VehicleParams.from_spec(VehicleSpec())
    s = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=100, heading_rad=0, speed_mps=20)
    r = params.loiter_radius_m
    dists = []
    for _ in range(int(180 / DT)):
        s = step(s, hold_position(s, north_m=400, east_m=0, alt_m=120, speed_mps=20, radius_m=r, params=params), params, DT)
        if s.t_s > 100:
            dists.append(math.hypot(s.north_m - 400, s.east_m))
    assert min(dists) > 0.9 * r and max(dists) < 1.1 * r
    assert s.alt_m == pytest.approx(120, abs=0.5)


def test_multirotor_stops_at_the_point_it_holds():
    params = VehicleParams.from_spec(VehicleSpec(type="multirotor", min_speed_mps=0, cruise_speed_mps=10, max_speed_mps=15))
    s = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=50, heading_rad=math.pi, speed_mps=0)
    for _ in range(int(60 / DT)):
        s = step(s, hold_position(s, north_m=100, east_m=50, alt_m=50, speed_mps=10, radius_m=0, params=params), params, DT)
    assert math.hypot(s.north_m - 100, s.east_m - 50) < 1.0
    assert s.speed_mps < 0.5
