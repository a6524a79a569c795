"""The seed strategy (the paper's section IV): waypoint formulas against hand-computed values."""

from __future__ import annotations

import math

import pytest
from helpers import north_route, own, tracks

from companion.config import CompanionConfig, config_from_dict
from companion.core.model import Manoeuvre, ThreatLevel
from companion.planner import make_planner
from companion.planner.trajectory import curve_time_s, rate_of_turn_rad_s, sidestep, turn_radius_m

CFG = CompanionConfig()
RS = CFG.safety.radius_m
MARGIN = CFG.planner.margin_m
R = 20.0**2 / (9.81 * math.tan(math.radians(35.0)))  # eq 7 at 20 m/s, 35 deg: 58.24 m


def test_turn_equations_7_8_9():
    assert turn_radius_m(20.0, math.radians(35.0)) == pytest.approx(58.24, abs=0.01)
    assert rate_of_turn_rad_s(20.0, math.radians(35.0)) == pytest.approx(20.0 / 58.24, rel=1e-3)
    # eq 9 (fixed): turning until 29.12 m (R/2) sideways takes acos(1 - 0.5) / omega
    om = rate_of_turn_rad_s(20.0, math.radians(35.0))
    assert curve_time_s(R / 2, R, om) == pytest.approx(math.acos(0.5) / om)
    st = sidestep(R, R, 20.0)  # midway R/2: theta = 60 deg, along = 2 R sin 60
    assert st.heading_change_rad == pytest.approx(math.pi / 3)
    assert st.along_m == pytest.approx(2 * R * math.sin(math.pi / 3))
    big = sidestep(180.0, R, 20.0)  # midway 90 > R: two quarter turns, along 2R
    assert big.along_m == pytest.approx(2 * R)


def test_direction_change_waypoints_match_hand_computation():
    # obstacle dead ahead 1000 m, us 20 m/s north: t_Q = 50 s, Q = (1000, 0)
    p = make_planner(CFG, "seed")
    d = p.decide(now=0.0, own=own(), tracks=tracks([[1000, 0, 100]]), route=north_route())
    assert d.action == "avoid" and d.plan.manoeuvre is Manoeuvre.RIGHT
    assert d.plan.t_cpa_s == pytest.approx(50.0)
    s = RS + MARGIN  # eq 10 with zero along/vertical miss, plus margin: 180 m
    along = 2 * R  # sidestep of 180 m: midway 90 > R
    expect = [(1000 - RS - along, 0.0), (1000 - RS, s), (1000 + RS, s), (1000 + RS + along, 0.0)]
    got = [c for w in d.plan.waypoints for c in (w.north_m, w.east_m)]
    assert got == pytest.approx([c for p in expect for c in p], abs=1e-6)
    assert all(w.alt_m == pytest.approx(100.0) for w in d.plan.waypoints)  # altitude held
    assert d.plan.distance_to_first_m == pytest.approx(1000 - RS - along)
    assert d.plan.time_to_first_s == pytest.approx((1000 - RS - along) / 20.0)
    assert d.plan.rate_of_turn_rad_s == pytest.approx(20.0 / R, rel=1e-6)
    assert d.plan.rejoin_index == 0
    assert d.plan.predicted_min_separation_m >= RS


def test_offset_accounts_for_lateral_miss():
    # obstacle 40 m right of track: turn left; s = HT + lat with lat the miss towards the
    # chosen (left) side, -40 m: s = 180 - 40 = 140 m left
    p = make_planner(CFG, "seed")
    d = p.decide(now=0.0, own=own(), tracks=tracks([[1000, 40, 100]]), route=north_route())
    assert d.plan.manoeuvre is Manoeuvre.LEFT
    w_l = d.plan.waypoints[1]
    assert (w_l.north_m, w_l.east_m) == pytest.approx((1000 - RS, -(RS + MARGIN - 40.0)))
    # the CPA distance from the offset track is RS + margin
    assert math.hypot(0.0, w_l.east_m - 40.0) == pytest.approx(RS + MARGIN)


def test_altitude_change_uses_eq10_on_the_vertical_and_climb_rate():
    cfg = config_from_dict({"vehicle": {"min_alt_m": 0.0}})
    p = make_planner(cfg, "seed")
    d = p.decide(now=0.0, own=own(), tracks=tracks([[1000, 0, 180]]), route=north_route())
    assert d.plan.manoeuvre is Manoeuvre.DOWN  # rule f: it passes 80 m above
    low = d.plan.waypoints[1]
    # need a vertical miss of RS + margin = 180: descend 180 - 80 = 100 m
    assert low.alt_m == pytest.approx(0.0)
    assert low.north_m == pytest.approx(1000 - RS)
    assert d.plan.waypoints[0].north_m == pytest.approx(1000 - RS - 100.0 / 4.0 * 20.0)  # descent 4 m/s


def test_speed_change_for_a_crossing_intruder():
    p = make_planner(CFG, "seed")
    d = p.decide(now=0.0, own=own(), tracks=tracks([[1000, 1000, 100]], [[0, -20, 0]]), route=north_route())
    assert d.plan.manoeuvre is Manoeuvre.SLOWER
    assert CFG.vehicle.min_speed_mps <= d.plan.waypoints[0].speed_mps < 20.0
    assert d.plan.waypoints[-1].speed_mps == pytest.approx(CFG.vehicle.cruise_speed_mps)
    assert d.plan.predicted_min_separation_m >= RS


def test_single_threat_only_ignores_the_second_obstacle():
    # the seed's weakness: its detour runs into an obstacle it never looked at
    p = make_planner(CFG, "seed")
    d = p.decide(now=0.0, own=own(), tracks=tracks([[1000, 0, 100], [1000, 180, 100]]), route=north_route())
    assert d.plan.threat_ids == (1,)
    assert not d.plan.feasible and d.plan.predicted_min_separation_m < RS


def test_keep_then_restore_after_the_threat_has_passed():
    p = make_planner(CFG, "seed")
    trk = tracks([[1000, 0, 100]])
    assert p.decide(now=0.0, own=own(), tracks=trk, route=north_route()).action == "avoid"
    assert p.decide(now=1.0, own=own(north=20), tracks=trk, route=north_route()).action == "keep"
    past = own(north=1400, east=0)
    actions = [p.decide(now=70.0 + t, own=past, tracks=trk, route=north_route()).action for t in range(8)]
    assert actions[0] == "keep" and "restore" in actions
    assert actions.index("restore") >= CFG.planner.clear_margin_s  # held for clear_margin_s
