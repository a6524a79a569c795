"""Keep hysteresis (``planner.keep_margin_m``): a plan is built clear of RS + ``margin_m`` (+ the
commit margin) but kept while it stays out of the smaller volume of ``keep_margin_m`` (default
15 m, half the path-following margin; 0 would be the alert volume, whose entry starts a manoeuvre). A track's prediction that
moves by less than the gap between the two no longer costs a re-plan and an upload."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from helpers import north_route, own, plan_min_sep, tracks

from companion.config import CompanionConfig, ConfigError, config_from_dict
from companion.planner import make_planner

CFG = CompanionConfig()
RS = CFG.safety.radius_m
MARGIN = CFG.planner.margin_m
SCENARIOS = Path(__file__).resolve().parents[2] / "config" / "scenarios"


def with_keep_margin(m: float) -> CompanionConfig:
    return dataclasses.replace(CFG, planner=dataclasses.replace(CFG.planner, keep_margin_m=m))


def _plan_then_move_obstacle(cfg: CompanionConfig, pass_m: float):  # noqa: ANN202
    """An obstacle on the route is avoided; then it turns out to be nearer the plan's side, so
    that the plan passes it at about ``pass_m``. Returns (second decision, the first plan's miss
    of the moved obstacle, the moved obstacle)."""
    planner = make_planner(cfg)
    trk = tracks([[1000, 20, 100]])
    first = planner.decide(now=0.0, own=own(), tracks=trk, route=north_route())
    assert first.action == "avoid" and first.plan is not None
    miss = plan_min_sep(first.plan, trk)
    assert miss >= RS + MARGIN - 1e-6
    side = float(np.sign(np.mean([w.east_m for w in first.plan.waypoints])))
    moved = tracks([[1000, 20 + side * (miss - pass_m), 100]])
    new_miss = plan_min_sep(first.plan, moved)
    second = planner.decide(now=0.5, own=own(), tracks=moved, route=north_route())
    return second, new_miss, moved


def test_the_default_keeps_a_plan_outside_the_keep_volume() -> None:
    keep = CFG.planner.keep_margin_m
    assert 0.0 <= keep < MARGIN
    d, miss, _ = _plan_then_move_obstacle(CFG, RS + 0.5 * (keep + MARGIN))
    assert RS + keep < miss < RS + MARGIN  # inside the margin plans are built with, outside the keep volume
    assert d.action == "keep"


def test_keep_margin_at_the_planning_margin_replans_as_before() -> None:
    keep = CFG.planner.keep_margin_m
    d, miss, moved = _plan_then_move_obstacle(with_keep_margin(MARGIN), RS + 0.5 * (keep + MARGIN))
    assert RS + keep < miss < RS + MARGIN
    assert d.action == "avoid" and plan_min_sep(d.plan, moved) >= RS + MARGIN - 1e-6  # clear of RS + margin again


def test_a_plan_entering_the_keep_volume_is_replanned() -> None:
    d, miss, moved = _plan_then_move_obstacle(CFG, RS - 10.0)
    assert miss < RS
    assert d.action == "avoid" and plan_min_sep(d.plan, moved) >= RS + MARGIN - 1e-6


@pytest.mark.parametrize("value", [-1.0, float("inf"), float("nan")])
def test_a_bad_keep_margin_is_named(value: float) -> None:
    with pytest.raises(ConfigError, match="planner.keep_margin_m"):
        config_from_dict({"planner": {"keep_margin_m": value}})


@pytest.mark.slow
def test_the_obstacle_fields_budget_holds_over_surveillance_seeds() -> None:
    """``obstacle_field`` (radar obstacles with 3 m noise) flown with surveillance seeds 1-12:
    the budget of 4 uploads (3 avoidances and the restore) holds on 10 of them (4.2 uploads on
    average). With plans kept only while clear of the planning margin it held on 5 (4.6)."""
    from companion.sim.fastsim import effective_config, run_scenario
    from sim_vehicle.scenario import load_scenario

    base = load_scenario(SCENARIOS / "obstacle_field.yaml")
    uploads = []
    for seed in range(1, 13):
        sc = dataclasses.replace(base, surveillance=dataclasses.replace(base.surveillance, seed=seed))
        res = run_scenario(sc, effective_config(CFG, sc), strategy="optimal", record_truth=False)
        assert res.summary["completed"]
        assert res.summary["min_distance_m"] >= RS
        uploads.append(res.summary["mission_uploads"])
    assert sum(u <= 4 for u in uploads) >= 10, uploads
