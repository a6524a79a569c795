"""Heading escapes (``planner.escape_turns_deg``, ``planner.escape_hold_s``, strategy ``optimal``).

The route-following family only steers towards points ahead on the route. Against an intruder
that turns towards us late, every such point can lie towards it, and the best effort then picks
the least bad of them. When nothing that follows the route is clear of a moving threat, the
planner also tries turning away from the current course (45, 90 and 135 degrees either side, held
10, 20 or 30 s, level or with the first altitude offset) and checks those candidates like every
other. Manoeuvring encounters 198, 254 and 278 (seed 1) lost separation without them (98.5,
106.5 and 99.5 m); so did 342 with the rules of the air on (68.9 m).
"""

from __future__ import annotations

import pytest
from helpers import north_route, own, plan_min_sep, tracks

from companion.config import CompanionConfig, ConfigError, PlannerConfig, config_from_dict
from companion.planner import make_planner

CFG = CompanionConfig()
OFF = CompanionConfig(planner=PlannerConfig(escape_turns_deg=()))
RS = CFG.safety.radius_m


def _late_crossing():  # noqa: ANN202
    # 430 m ahead-right, 34 m/s towards the south-west: it crosses our path 12 s from now, and
    # every point ahead on the route is on its side
    return tracks([[350.0, 250.0, 100.0]], [[-20.0, -28.0, 0.0]])


def test_a_late_crossing_that_nothing_ahead_clears_is_escaped_by_turning_away() -> None:
    ts = _late_crossing()
    off = make_planner(OFF)
    d_off = off.decide(now=0.0, own=own(), tracks=ts, route=north_route())
    assert d_off.action == "avoid" and not d_off.plan.feasible  # the old best effort
    assert plan_min_sep(d_off.plan, ts) < RS

    on = make_planner(CFG)
    d = on.decide(now=0.0, own=own(), tracks=ts, route=north_route())
    assert on.counters["escapes"] == 1
    assert d.action == "avoid" and d.plan.feasible
    assert plan_min_sep(d.plan, ts) >= RS + CFG.planner.margin_m
    first = d.plan.waypoints[0]
    # an escape: the first waypoint is off the forward cone, not a point ahead on the route
    assert first.east_m > 2.0 * max(first.north_m, 0.0)


def test_escapes_are_not_tried_while_a_route_following_plan_is_clear() -> None:
    ts = tracks([[1000.0, 60.0, 100.0]], [[-20.0, 0.0, 0.0]])  # head-on, 25 s away (the volume 22 s)
    on, off = make_planner(CFG), make_planner(OFF)
    d_on = on.decide(now=0.0, own=own(), tracks=ts, route=north_route())
    d_off = off.decide(now=0.0, own=own(), tracks=ts, route=north_route())
    assert on.counters["escapes"] == 0
    assert d_on.action == "avoid" and d_on.plan.feasible
    assert d_on.plan.waypoints == d_off.plan.waypoints


@pytest.mark.parametrize("noise_velocity", [None, [[0.9, -0.8, 0.0]] * 3])
def test_escapes_are_not_tried_against_obstacles(noise_velocity: list | None) -> None:
    # a wall just ahead, nothing clear: as stationary tracks, and as young radar tracks not yet
    # known to be stationary, with the 1.2 m/s a noisy position gives them
    ts = tracks([[200.0, 0.0, 100.0], [260.0, 120.0, 100.0], [260.0, -120.0, 100.0]], noise_velocity, radar=True)
    p = make_planner(CFG)
    d = p.decide(now=0.0, own=own(), tracks=ts, route=north_route())
    assert d.action == "avoid" and not d.plan.feasible
    assert p.counters["escapes"] == 0


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"escape_turns_deg": [0]}, "planner.escape_turns_deg[0]"),
        ({"escape_turns_deg": [90, 200]}, "planner.escape_turns_deg[1]"),
        ({"escape_hold_s": [10, -1]}, "planner.escape_hold_s[1]"),
        ({"escape_hold_s": []}, "planner.escape_hold_s"),
    ],
)
def test_a_bad_escape_setting_is_named(data: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        config_from_dict({"planner": data})


def test_escapes_can_be_turned_off_and_are_on_by_default() -> None:
    assert CFG.planner.escape_turns_deg == (45.0, 90.0, 135.0)
    assert config_from_dict({"planner": {"escape_turns_deg": []}}).planner.escape_turns_deg == ()


@pytest.mark.slow
@pytest.mark.parametrize(("index", "rules_of_air"), [(198, False), (254, False), (278, False), (342, True)])
def test_closed_loop_late_turning_intruders_are_kept_out_of_the_volume(index: int, rules_of_air: bool) -> None:
    """Manoeuvring encounters (seed 1) that lost separation before the escapes: the intruder
    turned towards the vehicle after the decision. True 3-D separation now stays >= RS.
    Flown with the manoeuvre time and trigger uncertainty they were found with (35 s, the
    configured 10 m sigma: ``tracking.adsb_noise_prior_reports`` null): with today's 25 s two of
    them (278, 342) keep separation even without escapes; today's defaults keep it in all four."""
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.fastsim import run_scenario

    planner = {"rules_of_air": {"enabled": rules_of_air}, "manoeuvre_within_s": 35.0}
    found = {"adsb_noise_prior_reports": None}
    cfg = config_from_dict({"planner": planner, "tracking": found})
    sc = encounter_scenario(sample_encounter(index, 1, "manoeuvring"))
    res = run_scenario(sc, cfg, strategy="optimal", record_truth=False)
    assert res.summary["completed"]
    assert res.summary["min_distance_m"] >= RS
    # and with today's default manoeuvre time too
    today = config_from_dict({"planner": {"rules_of_air": {"enabled": rules_of_air}}})
    assert run_scenario(sc, today, strategy="optimal", record_truth=False).summary["min_distance_m"] >= RS
    off = config_from_dict({"planner": {**planner, "escape_turns_deg": []}, "tracking": found})
    assert run_scenario(sc, off, strategy="optimal", record_truth=False).summary["min_distance_m"] < RS
