"""The clear-by-bound cycles (``OptimalPlanner._paths_surely_clear``): a cycle whose traffic
provably cannot reach the route (and, with a plan active, the plan) within the look-ahead skips
the clearance check. It must never change a decision: every case here is decided twice, with
the bound and with the check forced, and the two must be the same (the whole decision: action,
plan, threats with their figures, level), and the bound must have fired often enough for that
to mean something."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from helpers import north_route, own, tracks

from bench.bound import CheckAlways  # the planner as it was before the bound: the check in every cycle
from companion.config import CompanionConfig
from companion.core.model import ThreatLevel, Waypoint
from companion.planner import RouteContext
from companion.planner.optimal import OptimalPlanner
from companion.sim.fastsim import effective_config, run_scenario
from sim_vehicle.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "config" / "scenarios"

CFG = CompanionConfig()


def _crewed_cfg() -> CompanionConfig:
    sc = CFG.safety
    return dataclasses.replace(CFG, safety=dataclasses.replace(
        sc, crewed_volume=dataclasses.replace(sc.crewed_volume, enabled=True)))


def _multirotor_cfg() -> CompanionConfig:
    return dataclasses.replace(CFG, vehicle=dataclasses.replace(
        CFG.vehicle, type="multirotor", cruise_speed_mps=12.0, min_speed_mps=0.0, max_speed_mps=15.0,
        max_climb_mps=3.0, max_descent_mps=2.0, acceptance_radius_m=5.0))


def _cylinder_cfg() -> CompanionConfig:
    return dataclasses.replace(CFG, safety=dataclasses.replace(CFG.safety, volume="cylinder", vertical_margin_m=10.0))


def _random_case(rng: np.random.Generator):  # noqa: ANN202
    """Own ship on a two-leg route, 1-6 tracks anywhere within 5 km, stationary or moving up to
    60 m/s, climbing or level, some with a position uncertainty and some ADS-B emitter types."""
    bend = rng.uniform(-2000.0, 2000.0)
    route = RouteContext(
        leg_start=Waypoint(north_m=0.0, east_m=0.0, alt_m=100.0),
        waypoints=(Waypoint(north_m=2500.0, east_m=0.0, alt_m=100.0),
                   Waypoint(north_m=5000.0, east_m=bend, alt_m=rng.choice([60.0, 100.0, 160.0]),
                            speed_mps=rng.choice([None, 26.0]))),
    )
    hdg = rng.uniform(-0.6, 0.6)
    o = own(north=rng.uniform(0.0, 2000.0), east=rng.uniform(-150.0, 150.0), alt=rng.uniform(70.0, 130.0),
            vn=20.0 * np.cos(hdg), ve=20.0 * np.sin(hdg), vu=rng.uniform(-2.0, 2.0))
    n = int(rng.integers(1, 7))
    pos = np.column_stack([o.north_m + rng.uniform(-5000.0, 5000.0, n), o.east_m + rng.uniform(-5000.0, 5000.0, n),
                           rng.uniform(20.0, 250.0, n)])
    spd = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(5.0, 60.0, n))
    crs = rng.uniform(0.0, 2 * np.pi, n)
    vel = np.column_stack([spd * np.cos(crs), spd * np.sin(crs), np.where(rng.random(n) < 0.3, rng.uniform(-5, 5, n), 0.0)])
    trk = tracks(pos, vel, sigma_m=float(rng.choice([0.0, 15.0, 60.0])))
    trk = dataclasses.replace(trk, emitter_type=rng.choice(np.array([0, 1, 14, 19], np.int16), n))
    return o, route, trk


@pytest.mark.parametrize("cfg_name, cfg", [("default", CFG), ("crewed volume", _crewed_cfg()),
                                           ("cylinder", _cylinder_cfg()), ("multirotor", _multirotor_cfg())])
def test_the_bound_never_changes_a_decision(cfg_name: str, cfg: CompanionConfig) -> None:
    rng = np.random.default_rng(20261224)
    fired = on_segments = cases = 0
    for _ in range(300):
        o, route, trk = _random_case(rng)
        fast, slow = OptimalPlanner(cfg), CheckAlways(cfg)
        a = fast.decide(now=0.0, own=o, tracks=trk, route=route)
        b = slow.decide(now=0.0, own=o, tracks=trk, route=route)
        assert a == b, (cfg_name, o, trk)
        fired += fast.counters["bound_clear"]
        on_segments += fast.counters["segment_clear"]
        cases += 1
    # not vacuous: the bound settles a good share of these cycles, and leaves the rest to the check;
    # the segment bound settles some of those it leaves
    assert 0.2 * cases < fired < 0.9 * cases, (cfg_name, fired, cases)
    assert 0 < on_segments < cases - fired, (cfg_name, on_segments, cases - fired)


def test_far_traffic_is_settled_by_the_bound_and_near_traffic_is_not() -> None:
    far = OptimalPlanner(CFG)
    d = far.decide(now=0.0, own=own(), tracks=tracks([[3500, 2500, 100]], [[0, -20, 0]]), route=north_route())
    assert d.action == "none" and d.level is ThreatLevel.NONE and far.counters["bound_clear"] == 1
    # 1,000 m ahead, closing at 40 m/s: inside the look-ahead, a threat the check must find
    near = OptimalPlanner(CFG)
    d = near.decide(now=0.0, own=own(), tracks=tracks([[1000, 0, 100]], [[-20, 0, 0]]), route=north_route())
    assert near.counters["bound_clear"] == 0 and d.action == "avoid" and d.threats


@pytest.mark.parametrize("lateral_m", [160.0, 175.0, 190.0, 205.0, 230.0, 300.0])
def test_a_pass_abeam_is_settled_on_the_segments(lateral_m: float) -> None:
    """Traffic coming down a line parallel to the route, ``lateral_m`` beside it, within the
    look-ahead: the reachable sphere cannot settle it (the ownship could turn towards it), the
    trajectory can once the pass is wide enough, and the decision is the check's either way.
    The plain volume here is RS + margin_m (150 + 30 m), and the closest approach is the
    lateral offset: the segment bound must leave 160 and 175 m to the check, which finds them
    entered, and settle the passes beyond 181 m (the volume and the metre for rounding)."""
    trk = tracks([[1200.0, lateral_m, 100.0]], [[-20.0, 0.0, 0.0]])
    fast, slow = OptimalPlanner(CFG), CheckAlways(CFG)
    a = fast.decide(now=0.0, own=own(), tracks=trk, route=north_route(length_m=8000.0))
    b = slow.decide(now=0.0, own=own(), tracks=trk, route=north_route(length_m=8000.0))
    assert a == b
    assert fast.counters["bound_clear"] == 0
    plain = CFG.safety.radius_m + CFG.planner.margin_m
    assert fast.counters["segment_clear"] == (1 if lateral_m > plain + 1.0 else 0), fast.counters
    assert bool(a.threats) == (lateral_m < plain)


def test_a_changed_route_gets_its_own_frame() -> None:
    """The planner keeps the last route's frame: a different route must not be judged on it."""
    # head-on along a route bent 31 degrees to the right of north, 800 m out (inside the manoeuvre time)
    u = np.array([1500.0, 900.0]) / np.hypot(1500.0, 900.0)
    trk = tracks([[*(800.0 * u), 100.0]], [[*(-20.0 * u), 0.0]])
    reused = OptimalPlanner(CFG)
    first = reused.decide(now=0.0, own=own(), tracks=trk, route=north_route(length_m=8000.0))
    bent = RouteContext(leg_start=Waypoint(north_m=0.0, east_m=0.0, alt_m=100.0),
                        waypoints=(Waypoint(north_m=3000.0, east_m=1800.0, alt_m=100.0),))
    a = reused.decide(now=0.5, own=own(), tracks=trk, route=bent)
    b = OptimalPlanner(CFG).decide(now=0.5, own=own(), tracks=trk, route=bent)
    assert first.action == "none" and a.action == "avoid"
    assert a.plan is not None and b.plan is not None and a.plan.waypoints == b.plan.waypoints


@pytest.mark.parametrize("speed_mps", [0.0, 20.0, 40.0])
def test_head_on_swept_across_the_edge_of_the_bound(speed_mps: float) -> None:
    """Where the bound is tightest: traffic dead ahead on the route, coming straight at the
    ownship (the direction the bound assumes the ownship flies), swept in 10 m steps from well
    inside the look-ahead to well beyond where the bound settles it."""
    fired = 0
    for d_m in np.arange(1500.0, 5500.0, 10.0):
        trk = tracks([[d_m, 0.0, 100.0]], [[-speed_mps, 0.0, 0.0]])
        fast, slow = OptimalPlanner(CFG), CheckAlways(CFG)
        a = fast.decide(now=0.0, own=own(), tracks=trk, route=north_route(length_m=8000.0))
        b = slow.decide(now=0.0, own=own(), tracks=trk, route=north_route(length_m=8000.0))
        assert a == b, d_m
        fired += fast.counters["bound_clear"]
    assert 0 < fired < 400


class _Counting(OptimalPlanner):
    """The planner as it flies, counting the cycles the bound settles with a plan active."""

    with_plan = 0

    def _paths_surely_clear(self, own, paths, ta) -> bool:  # noqa: ANN001
        ok = super()._paths_surely_clear(own, paths, ta)
        if ok and self.plan is not None:
            self.with_plan += 1
        return ok


@pytest.mark.slow
@pytest.mark.parametrize("name, settles_plan_cycles", [("head_on.yaml", True), ("multi_threat.yaml", False),
                                                      ("obstacle_field.yaml", False)])
def test_closed_loop_flies_the_same_with_and_without_the_bound(name: str, settles_plan_cycles: bool) -> None:
    """Whole flights, avoidance, keeping and restore included: the same truth, events and summary.
    Head-on, the bound also settles cycles with a plan active (the intruder behind, before the
    restore); among obstacles or several threats something stays within reach of the plan."""
    sc = load_scenario(SCENARIOS / name)
    cfg = effective_config(CFG, sc)
    fast, slow = _Counting(cfg), CheckAlways(cfg)
    a = run_scenario(sc, CFG, planner=fast)
    b = run_scenario(sc, CFG, planner=slow)
    # (the summary names the planner class, which differs by construction)
    assert {**a.summary, "strategy": None} == {**b.summary, "strategy": None}
    assert a.events == b.events
    assert a.truth_rows == b.truth_rows
    assert a.summary["avoidances"] >= 1 and fast.counters["bound_clear"] > 0
    assert (fast.with_plan > 0) == settles_plan_cycles, fast.with_plan


@pytest.mark.slow
def test_cycle_sequences_with_a_plan_decide_the_same() -> None:
    """Open-loop sequences: a conflict ahead makes a plan; then 60 one-second cycles with the
    ownship and every track moving straight on (the ownship does not follow the plan, so keep,
    re-plan and restore all occur). Each cycle is decided by both planners, carried along side
    by side, and must be the same; the bound must settle some cycles with a plan active."""
    rng = np.random.default_rng(7)
    with_plan = plans = 0
    for _ in range(20):
        n = int(rng.integers(1, 4))
        pos = np.column_stack([rng.uniform(900.0, 1600.0, n), rng.uniform(-300.0, 300.0, n), rng.uniform(80.0, 120.0, n)])
        spd = rng.uniform(0.0, 40.0, n)
        crs = np.pi + rng.uniform(-1.2, 1.2, n)
        vel = np.column_stack([spd * np.cos(crs), spd * np.sin(crs), np.zeros(n)])
        fast, slow = _Counting(CFG), CheckAlways(CFG)
        route = north_route(length_m=8000.0)
        for k in range(61):
            t = float(k)
            trk = tracks(pos + vel * t, vel, t_s=t)  # (north, east, alt) and (v_north, v_east, v_up)
            o = own(north=20.0 * t, t_s=t)
            a = fast.decide(now=t, own=o, tracks=trk, route=route)
            b = slow.decide(now=t, own=o, tracks=trk, route=route)
            assert a == b, (k, pos, vel)
            plans += a.action == "avoid"
        with_plan += fast.with_plan
    print(f"\n{plans} plans made, {with_plan} cycles with a plan settled by the bound")
    assert plans > 0 and with_plan > 0, (plans, with_plan)


def test_the_benchmark_flies_both_ways_alike(capsys: pytest.CaptureFixture[str]) -> None:
    from bench.bound import main

    assert main(["--encounters", "2", "--variants", "straight"]) == 0
    assert "summaries identical" in capsys.readouterr().out
