"""Pass sides and the per-threat side rule of the optimal planner (open loop)."""

from __future__ import annotations

import numpy as np
from helpers import north_route, own, tracks

from companion.config import CompanionConfig, config_from_dict
from companion.planner import make_planner
from companion.planner.common import segments_for
from companion.planner.sides import SideMemory, pass_sides
from companion.planner.trajectory import VehicleLimits

CFG = CompanionConfig()
RS = CFG.safety.radius_m
LIM = VehicleLimits.from_config(CFG.vehicle)


def straight_segments(east_offsets_m: list[float], alt_m: float = 100.0):  # noqa: ANN201
    """One trajectory per offset: straight north at 20 m/s, ``east`` metres off the route."""
    paths = [(np.array([[0.0, e, -alt_m], [4000.0, e, -alt_m]]), np.array([20.0, 20.0])) for e in east_offsets_m]
    o = own(east=east_offsets_m[0], alt=alt_m)
    return segments_for(o, paths, LIM, 120.0)


def test_pass_side_signs_for_obstacle_head_on_and_overhead():
    segs = straight_segments([200.0, -200.0, 0.0])
    pos = np.array([[1000.0, 0.0, -100.0], [2400.0, 0.0, -100.0], [1000.0, 0.0, -300.0]])
    vel = np.array([[0.0, 0.0, 0.0], [-30.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    lat, vert, t = pass_sides(segs, pos, vel)
    # passing east of something on the route (we go right of it): > 0, by the lateral miss
    assert lat[0, 0] > 0 and lat[1, 0] < 0
    assert abs(lat[0, 0] - 200.0) < 1.0
    # the same convention for a head-on intruder
    assert lat[0, 1] > 0 and lat[1, 1] < 0
    assert abs(t[0, 1] - 2400.0 / 50.0) < 1.0
    # a track 200 m above: we pass below it, no lateral side
    assert vert[2, 2] < -150.0 and abs(lat[2, 2]) < 1.0


def test_side_memory_reversal_thresholds_and_commit():
    m = SideMemory(75.0, 75.0)
    keys = np.array([10, 11])
    assert m.commit(keys, np.array([200.0, 10.0]), np.array([0.0, 180.0])) == 0
    assert m.lateral == {10: 1} and m.vertical == {11: 1}  # small components are not sides
    lat = np.array([[150.0, 0.0], [-200.0, 0.0], [-60.0, 0.0], [150.0, 0.0]])
    vert = np.array([[0.0, 200.0], [0.0, 200.0], [200.0, 200.0], [0.0, -100.0]])
    # opposite lateral side, a small lateral miss on the other side while going over (allowed),
    # and passing below a threat we committed to pass above
    assert m.reversals(keys, lat, vert).tolist() == [False, True, False, True]
    assert m.commit(keys, np.array([-200.0, 0.0]), np.array([0.0, 0.0])) == 1  # an allowed reversal
    assert m.lateral[10] == -1
    m.forget({10})
    assert m.keys() == {11}


def _first_plan_side(p, trk, route):  # noqa: ANN001, ANN202
    d = p.decide(now=0.0, own=own(), tracks=trk, route=route)
    assert d.action == "avoid" and d.plan.feasible
    east = max((w.east_m for w in d.plan.waypoints), key=abs)
    return 1.0 if east > 0 else -1.0


def test_committed_side_is_kept_when_the_other_side_becomes_cheaper():
    # no absolute-side penalty: only the per-threat memory can keep the side
    cfg = config_from_dict({"planner": {"side_change_penalty": 0.0}})
    route = north_route()
    trk = tracks([[1000, 0, 100]])
    p = make_planner(cfg)
    sign = _first_plan_side(p, trk, route)
    # an obstacle appears on the committed side, right where the detour goes
    trk2 = tracks([[1000, 0, 100], [1000, sign * 300, 100], [1000, sign * 450, 100]])
    o = own(north=100.0, east=sign * 40.0)
    d = p.decide(now=5.0, own=o, tracks=trk2, route=route)
    assert d.action == "avoid" and d.plan.feasible
    kept = max((w.east_m for w in d.plan.waypoints), key=abs)
    assert sign * kept > 0, "reversed the side against obstacle 1"
    assert p.counters["side_reversals"] == 0
    # without the memory the same situation is solved on the other side: the rule did it
    q = make_planner(cfg)
    _first_plan_side(q, trk, route)
    q.sides.clear()
    dq = q.decide(now=5.0, own=o, tracks=trk2, route=route)
    assert sign * max((w.east_m for w in dq.plan.waypoints), key=abs) < 0


def test_side_reverses_only_when_the_old_side_is_infeasible():
    # no room to climb or descend: only lateral detours
    cfg = config_from_dict({"planner": {"side_change_penalty": 0.0}, "vehicle": {"min_alt_m": 60.0, "max_alt_m": 140.0}})
    route = north_route()
    trk = tracks([[1000, 0, 100]])
    p = make_planner(cfg)
    sign = _first_plan_side(p, trk, route)
    # a long wall on the committed side from 120 m out: that side is now blocked everywhere
    wall = [[n, sign * e, 100] for n in range(200, 2001, 100) for e in range(120, 1101, 100)]
    trk2 = tracks([[1000, 0, 100], *wall])
    d = p.decide(now=2.0, own=own(north=40.0), tracks=trk2, route=route)
    assert d.action == "avoid" and d.plan.feasible
    assert sign * max((w.east_m for w in d.plan.waypoints), key=abs) < 0
    assert p.counters["side_reversals"] >= 1


def test_plan_is_kept_through_track_noise():
    rng = np.random.default_rng(7)
    route = north_route()
    p = make_planner(CFG)
    base_pos = np.array([[1200.0, 0.0, 100.0], [1900.0, -300.0, 100.0]])
    d0 = p.decide(now=0.0, own=own(), tracks=tracks(base_pos, [[0, 0, 0], [0, 0, 0]], sigma_m=10.0), route=route)
    assert d0.action == "avoid"
    actions = []
    for k in range(1, 40):
        noisy = base_pos + rng.normal(0.0, 5.0, base_pos.shape)
        vel = rng.normal(0.0, 0.4, base_pos.shape)  # a radar track's velocity wobble
        o = own(north=20.0 * k * 0.5)
        actions.append(p.decide(now=0.5 * k, own=o, tracks=tracks(noisy, vel, sigma_m=10.0), route=route).action)
    assert set(actions) == {"keep"}, actions


def test_best_effort_is_not_reuploaded_without_a_real_improvement():
    pts = [[n, e, a] for n in range(100, 1300, 120) for e in range(-1000, 1001, 120) for a in (60, 200, 340)]
    trk = tracks(pts)
    p = make_planner(CFG)
    d0 = p.decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert d0.action == "avoid" and not d0.plan.feasible
    d1 = p.decide(now=0.5, own=own(north=10.0), tracks=trk, route=north_route())
    assert d1.action == "keep" and d1.plan is d0.plan
    assert p.counters["best_effort_kept"] >= 1
