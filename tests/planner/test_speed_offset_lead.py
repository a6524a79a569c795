"""A speed-and-offset candidate ("faster, 150 m right") is flown at its new speed from the start
of its entry leg (a speed item takes effect when the leg to its knot starts), so the lead into
the offset is sized with the turn radius at that speed, not at cruise. With the cruise radius
the entry S-turn was tighter than the vehicle could fly at 26 m/s, the vehicle lagged it, and
the plan was blocked and re-planned a few seconds later (straight encounter 494: two avoidances
for one threat)."""

from __future__ import annotations


import pytest
from helpers import north_route, own, tracks

from companion.config import CompanionConfig, config_from_dict
from companion.planner import make_planner
from companion.planner.trajectory import VehicleLimits, sidestep

CFG = CompanionConfig()
LIM = VehicleLimits.from_config(CFG.vehicle)


def _encounter_494_at_31_s():  # noqa: ANN202
    # straight encounter 494 (seed 1) as the planner saw it when it first manoeuvred: we fly
    # north at 20 m/s at 150 m, it comes from the left front, climbing at 2.9 m/s
    ts = tracks([[1905.7, -1297.6, 111.5]], [[-14.83, 33.52, 2.91]], sigma_m=CFG.tracking.position_sigma_m)
    return own(north=620.0, alt=150.0), ts, north_route(length_m=2751.0, alt=150.0)


def test_the_entry_lead_of_a_faster_offset_uses_the_faster_turn_radius() -> None:
    # the snapshot was taken with the 35 s manoeuvre time of the day (31 s from the volume);
    # with today's 25 s that cycle is an advisory, and the plan comes later
    at_35_s = config_from_dict({"planner": {"manoeuvre_within_s": 35.0}})
    me, ts, route = _encounter_494_at_31_s()
    d = make_planner(at_35_s).decide(now=0.0, own=me, tracks=ts, route=route)
    assert d.action == "avoid" and d.plan.feasible
    first = d.plan.waypoints[0]
    assert d.plan.manoeuvre.value == "faster" and first.speed_mps == pytest.approx(26.0)
    dy = abs(first.east_m)
    want = sidestep(dy, LIM.turn_radius_m(26.0), 26.0).along_m
    assert want > sidestep(dy, LIM.turn_radius_m(20.0), 20.0).along_m + 50.0  # the fix matters here
    assert first.north_m - me.north_m == pytest.approx(want, abs=1.0)


@pytest.mark.slow
def test_closed_loop_encounter_494_is_one_avoidance_and_one_restore() -> None:
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.fastsim import run_scenario

    res = run_scenario(encounter_scenario(sample_encounter(494, 1, "straight")), CFG, strategy="optimal",
                       record_truth=False)
    actions = [d.action for _, d in res.decisions if d.action != "keep"]
    assert actions == ["avoid", "restore"]
    assert res.summary["mission_uploads"] == 2 and res.summary["completed"]
    assert res.summary["min_distance_m"] >= CFG.safety.radius_m + CFG.planner.margin_m
