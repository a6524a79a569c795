"""The optimal strategy, open loop: plans clear every track, hysteresis, restore, best effort."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import north_route, own, tracks

from companion.config import CompanionConfig
from companion.core.detection import SafetyVolume
from companion.core.model import Manoeuvre, ThreatLevel
from companion.planner import NullPlanner, make_planner
from companion.planner.clearance import check
from companion.planner.common import path_vertices, segments_for
from companion.planner.optimal import OptimalPlanner
from companion.planner.trajectory import VehicleLimits

CFG = CompanionConfig()
RS = CFG.safety.radius_m
LIM = VehicleLimits.from_config(CFG.vehicle)


def predicted_min_sep(o, plan, route, trk) -> float:
    """Independent re-check of a plan's trajectory against every track (uninflated)."""
    segs = segments_for(o, [path_vertices(plan.waypoints, route, plan.rejoin_index, 20.0)], LIM, CFG.safety.lookahead_s)
    vol = SafetyVolume.from_config(CFG.safety)
    clr = check(segs, trk.pos_ned, trk.vel_ned, vol, np.zeros(len(trk)))
    assert clr.clear[0]
    return float(clr.min_sep_m[0])


def test_make_planner_strategies_and_error():
    assert type(make_planner(CFG)).__name__ == "OptimalPlanner"
    assert type(make_planner(CFG, "seed")).__name__ == "SeedPlanner"
    assert isinstance(make_planner(CFG, "none"), NullPlanner)
    with pytest.raises(ValueError, match="strategy"):
        make_planner(CFG, "fancy")


def test_no_threat_no_action():
    d = make_planner(CFG).decide(now=0.0, own=own(), tracks=tracks([[1000, 800, 100]]), route=north_route())
    assert d.action == "none" and d.plan is None and d.level is ThreatLevel.NONE


def test_plan_clears_every_track_where_the_seed_does_not():
    # an obstacle on the track and one where the seed's right detour goes
    trk = tracks([[1000, 0, 100], [1000, 180, 100], [900, 260, 100]])
    d = make_planner(CFG).decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert d.action == "avoid" and d.plan.feasible
    assert set(d.plan.threat_ids) >= {1}
    assert predicted_min_sep(own(), d.plan, north_route(), trk) >= RS + CFG.planner.margin_m - 1e-6
    assert d.plan.manoeuvre in (Manoeuvre.LEFT, Manoeuvre.UP, Manoeuvre.DOWN)


def test_moving_and_stationary_mix_clear_in_time():
    trk = tracks([[1200, 0, 100], [2500, 300, 100], [800, -1500, 100]], [[0, 0, 0], [-30, 0, 0], [0, 25, 0]])
    d = make_planner(CFG).decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert d.plan.feasible
    assert predicted_min_sep(own(), d.plan, north_route(), trk) >= RS


def test_uncertainty_inflates_the_clearance():
    trk_sharp = tracks([[1000, 0, 100]], sigma_m=0.0)
    trk_blur = tracks([[1000, 0, 100]], sigma_m=60.0)
    a = make_planner(CFG).decide(now=0.0, own=own(), tracks=trk_sharp, route=north_route()).plan
    b = make_planner(CFG).decide(now=0.0, own=own(), tracks=trk_blur, route=north_route()).plan
    off = lambda p: max(abs(w.east_m) for w in p.waypoints) + max(abs(w.alt_m - 100) for w in p.waypoints)  # noqa: E731
    assert off(b) > off(a)


def test_altitude_floor_and_ceiling_respected():
    trk = tracks([[1000, y, 100] for y in np.arange(-900, 901, 100)])  # a wide wall: climb over
    d = make_planner(CFG).decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert d.plan.feasible and d.plan.manoeuvre is Manoeuvre.UP
    assert all(CFG.vehicle.min_alt_m <= w.alt_m <= CFG.vehicle.max_alt_m for w in d.plan.waypoints)


def test_infeasible_gives_best_effort_and_warning():
    # obstacles all around, at every altitude we could reach
    pts = [[n, e, a] for n in range(100, 1300, 120) for e in range(-1000, 1001, 120) for a in (60, 200, 340)]
    trk = tracks(pts)
    d = make_planner(CFG).decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert d.action == "avoid" and not d.plan.feasible
    assert d.level is ThreatLevel.WARNING


def test_hysteresis_keeps_the_plan_and_does_not_flip_sides():
    p = make_planner(CFG)
    trk = tracks([[1000, 0, 100]])
    d0 = p.decide(now=0.0, own=own(), tracks=trk, route=north_route())
    side0 = d0.plan.manoeuvre
    assert side0 in (Manoeuvre.LEFT, Manoeuvre.RIGHT)
    sign = 1.0 if side0 is Manoeuvre.RIGHT else -1.0
    # fly the first part of the detour; a new obstacle appears just beyond the current side
    actions = []
    for k in range(1, 8):
        o = own(north=20.0 * k, east=sign * 10.0 * k)
        actions.append(p.decide(now=float(k), own=o, tracks=trk, route=north_route()).action)
    assert set(actions) == {"keep"}
    # now the plan is blocked on its own side near the route: a re-plan must not reverse sides
    trk2 = tracks([[1000, 0, 100], [1000, sign * 190, 100]])
    d = p.decide(now=8.0, own=own(north=160, east=sign * 80), tracks=trk2, route=north_route())
    assert d.action == "avoid" and d.plan.feasible
    east = [w.east_m for w in d.plan.waypoints]
    assert sign * max(east, key=abs) > 0  # still on the committed side, further out


def test_restore_once_threats_are_behind_and_diverging():
    p = make_planner(CFG)
    trk = tracks([[1000, 0, 100]])
    assert p.decide(now=0.0, own=own(), tracks=trk, route=north_route()).action == "avoid"
    past = own(north=1500, east=0)
    acts = [p.decide(now=80.0 + 0.5 * k, own=past, tracks=trk, route=north_route()).action for k in range(14)]
    assert "restore" in acts
    assert acts.index("restore") * 0.5 >= CFG.planner.clear_margin_s
    assert p.decide(now=90.0, own=past, tracks=trk, route=north_route()).action == "none"


def test_far_tracks_are_filtered_and_do_not_change_the_plan():
    rng = np.random.default_rng(3)
    ang = rng.uniform(0, 2 * np.pi, 1000)
    far = np.column_stack([6000 * np.cos(ang) + 2000, 6000 * np.sin(ang), np.full(1000, 100.0)])
    near = [[1000, 0, 100]]
    a = make_planner(CFG).decide(now=0.0, own=own(), tracks=tracks(near), route=north_route())
    b = make_planner(CFG).decide(now=0.0, own=own(), tracks=tracks(np.vstack([near, far])), route=north_route())
    assert [w.east_m for w in a.plan.waypoints] == pytest.approx([w.east_m for w in b.plan.waypoints])


def test_past_the_routes_end_the_way_back_to_its_last_waypoint_is_what_gets_checked() -> None:
    # The vehicle is 300 m past the end of a 2 km route and 800 m to its left (a detour that ran
    # long); an obstacle sits halfway between it and the last waypoint. "Back onto the route" is
    # then straight to that waypoint (the autopilot heads for it whatever the angle): the
    # obstacle is a threat. (Checked along the route's extension instead, it was not.)
    planner = OptimalPlanner(CompanionConfig())
    d = planner.decide(now=0.0, own=own(north=2300.0, east=-800.0), tracks=tracks([(2150.0, -400.0, 100.0)]),
                       route=north_route(2000.0))
    assert [t.track_id for t in d.threats] == [1]


@pytest.mark.parametrize("second_m", [(1900.0, 0.0), (2000.0, -100.0), (2100.0, 50.0)])
def test_a_plan_does_not_rejoin_into_the_next_obstacle_of_a_static_field(second_m) -> None:
    # An obstacle on the route within the look-ahead, a second one past it (entered only after H
    # on the route, so not a threat yet) where the cheapest detour around the first would come back.
    # The plan must be clear of both over the encounter horizon: a plan that rejoins into the
    # second would be re-planned (one more upload) as soon as it comes within H.
    trk = tracks([[1000, 0, 100], [second_m[0], second_m[1], 100]])
    planner = OptimalPlanner(CFG)
    d = planner.decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert d.action == "avoid" and d.plan.feasible
    h2 = 2.0 * CFG.safety.lookahead_s
    segs = segments_for(own(), [path_vertices(d.plan.waypoints, north_route(), d.plan.rejoin_index, 20.0)], LIM, h2)
    vol = SafetyVolume.from_config(CFG.safety)
    clr = check(segs, trk.pos_ned, trk.vel_ned, vol, np.full(len(trk), CFG.planner.margin_m))
    assert clr.first_entry_s[0] > h2, f"the plan enters an obstacle at {clr.first_entry_s[0]:.1f} s (track entries {clr.track_entry_s[0]})"
