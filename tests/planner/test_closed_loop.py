"""Closed-loop geometry tests in fast time (companion.sim.fastsim): sim dynamics + tracking + planner.

``optimal`` must keep the TRUE minimum separation (sim ground truth) >= RS, complete the
mission and stay within DEVIATION_BOUND_M of the nominal route. ``seed`` is flown on the same
cases; where it loses separation or does not complete, the test is an expected failure (xfail)
whose reason records the finding -- a seed failure is a finding, not a test failure.
"""

from __future__ import annotations

import pytest
from geometries import GEOMETRIES

from companion.config import CompanionConfig
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import scenario_from_dict

RS = CompanionConfig().safety.radius_m
DEVIATION_BOUND_M = 5.0 * RS  # largest horizontal distance of the flown path from the route


def _run(name: str, strategy: str) -> dict:
    return run_scenario(scenario_from_dict(GEOMETRIES[name]()), strategy=strategy, record_truth=False).summary


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_optimal_holds_separation(name: str) -> None:
    s = _run(name, "optimal")
    assert s["min_distance_m"] >= RS, f"{name}: true min separation {s['min_distance_m']:.1f} m < RS"
    assert s["completed"], f"{name}: mission not completed in {s['sim_time_s']} s"
    assert s["max_path_deviation_m"] <= DEVIATION_BOUND_M, f"{name}: deviation {s['max_path_deviation_m']:.0f} m"


def test_no_avoidance_baseline_really_conflicts() -> None:
    # the geometries are real conflicts: without avoidance separation is lost in each
    for name in ("head_on", "crossing_right", "obstacle_on_track", "field_100"):
        assert _run(name, "none")["min_distance_m"] < RS, name


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_seed_on_the_same_geometry(name: str) -> None:
    s = _run(name, "seed")
    ok = s["min_distance_m"] >= RS and s["completed"]
    if not ok:
        pytest.xfail(f"seed finding on {name}: min separation {s['min_distance_m']:.1f} m "
                     f"(RS {RS:.0f}), completed={s['completed']}")
    assert s["min_distance_m"] >= RS
