"""The manoeuvre trigger (``planner.alert_margin_m``): ``optimal`` manoeuvres only when the route
as flown enters the volume inflated by the tracks' uncertainty plus the alert margin. A pass
between that and the planning margin (``planner.margin_m``) is reported as a threat, with no
manoeuvre; once triggered, the plan still clears RS + margin_m."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import north_route, own, plan_min_sep, tracks

from companion.config import CompanionConfig, ConfigError, config_from_dict
from companion.planner import make_planner
from companion.planner.optimal import manoeuvre_times
from companion.planner.trajectory import sideways_escape_s

CFG = CompanionConfig()
RS = CFG.safety.radius_m
MARGIN = CFG.planner.margin_m


def with_alert_margin(m: float) -> CompanionConfig:
    return dataclasses.replace(CFG, planner=dataclasses.replace(CFG.planner, alert_margin_m=m))


def decide(cfg: CompanionConfig, trk):  # noqa: ANN001, ANN201
    return make_planner(cfg).decide(now=0.0, own=own(), tracks=trk, route=north_route())


def test_the_default_trigger_has_no_path_following_allowance() -> None:
    assert CFG.planner.alert_margin_m == 0.0 < MARGIN


def test_a_pass_outside_the_alert_volume_is_an_advisory_without_a_manoeuvre() -> None:
    # an obstacle 165 m to the side of the route: outside RS (150), inside RS + margin (180)
    trk = tracks([[1000, 165, 100]])
    d = decide(CFG, trk)
    assert d.action == "none" and d.plan is None
    assert [t.track_id for t in d.threats] == [1]  # still reported: a traffic advisory
    # the old trigger (allowance = the planning margin) manoeuvres for it
    d_old = decide(with_alert_margin(MARGIN), trk)
    assert d_old.action == "avoid" and d_old.plan is not None


def test_uncertainty_still_triggers_a_manoeuvre() -> None:
    # the same pass with a 10 m track sigma: RS + 2 sigma = 170 m > 165 m
    d = decide(CFG, tracks([[1000, 165, 100]], sigma_m=10.0))
    assert d.action == "avoid"


@pytest.mark.parametrize("alert_margin_m", [0.0, 10.0, MARGIN])
def test_once_triggered_the_plan_clears_rs_plus_the_planning_margin(alert_margin_m: float) -> None:
    trk = tracks([[1000, 120, 100]])  # inside RS on the route
    d = decide(with_alert_margin(alert_margin_m), trk)
    assert d.action == "avoid" and d.plan.feasible
    assert plan_min_sep(d.plan, trk) >= RS + MARGIN - 1e-6


def test_alert_margin_between_the_two_is_honoured() -> None:
    trk = tracks([[1000, 165, 100]])
    assert decide(with_alert_margin(10.0), trk).action == "none"  # 165 > 160
    assert decide(with_alert_margin(20.0), trk).action == "avoid"  # 165 < 170


def test_a_bad_alert_margin_is_named() -> None:
    with pytest.raises(ConfigError, match="planner.alert_margin_m"):
        config_from_dict({"planner": {"alert_margin_m": -1.0}})


def with_updates(trk, n: int):  # noqa: ANN001, ANN201
    return dataclasses.replace(trk, updates=np.full(len(trk), n, np.int64))


def test_a_young_radar_track_alerts_on_the_planning_margin() -> None:
    # A radar track's velocity rests on two noisy positions until its third report (the pop-up
    # case): the sigma term does not cover that error, so its trigger is the plan's margin. The
    # same pass once the track has three reports, or from ADS-B (velocity reported), is an advisory.
    def slow(radar: bool):  # noqa: ANN202
        return tracks([[1000, 165, 100]], [[-1.0, 0.0, 0.0]], radar=radar)

    assert decide(CFG, with_updates(slow(True), 2)).action == "avoid"
    assert decide(CFG, with_updates(slow(True), 3)).action == "none"
    assert decide(CFG, with_updates(slow(False), 2)).action == "none"
    # a hand-built track set does not count reports: taken as settled
    assert decide(CFG, slow(True)).action == "none"


# ------------------------------------------------- planner.manoeuvre_within_s: an advisory first
WITHIN = CFG.planner.manoeuvre_within_s
LIGHT, UAV = 1, 14


def with_within(s: float | None, base: CompanionConfig = CFG) -> CompanionConfig:
    return dataclasses.replace(base, planner=dataclasses.replace(base.planner, manoeuvre_within_s=s))


def head_on_at(range_m: float, **kw):  # noqa: ANN003, ANN201
    # closing at 60 m/s (we fly 20 north, it 40 south): enters the 150 m sphere (range - 150) / 60 s ahead
    return tracks([[range_m, 0, 100]], [[-40, 0, 0]], **kw)


def test_the_default_manoeuvre_time_lies_between_the_warning_and_corrective_levels() -> None:
    assert CFG.safety.warning_s < WITHIN == 25.0 < CFG.safety.corrective_s < CFG.safety.lookahead_s


def test_a_moving_adsb_conflict_beyond_the_manoeuvre_time_is_an_advisory() -> None:
    far = head_on_at(2800.0)  # enters in 44 s: inside the look-ahead, beyond 25 s
    d = decide(CFG, far)
    assert d.action == "none" and d.plan is None
    assert [t.track_id for t in d.threats] == [1]  # reported: a traffic advisory
    assert d.level.name == "ADVISORY"
    # the whole look-ahead (the trigger before the key) manoeuvres for it at once
    assert decide(with_within(None), far).action == "avoid"
    # 31 s out (at the corrective level) it is still an advisory; the old 35 s acted on it
    corrective = head_on_at(2000.0)
    assert decide(CFG, corrective).action == "none"
    assert decide(with_within(35.0), corrective).action == "avoid"
    # and once it is within 25 s it is a manoeuvre with the default too
    near = decide(CFG, head_on_at(1500.0))  # 22.5 s
    assert near.action == "avoid" and near.plan.feasible


@pytest.mark.parametrize("within_s", [60.0, 120.0])
def test_a_manoeuvre_time_at_or_past_the_look_ahead_is_the_old_trigger(within_s: float) -> None:
    for trk in (head_on_at(2800.0), head_on_at(3700.0), tracks([[1000, 165, 100]], sigma_m=10.0)):
        a = decide(with_within(within_s), trk)
        b = decide(with_within(None), trk)
        assert (a.action, a.plan) == (b.action, b.plan)


def test_radar_tracks_and_obstacles_still_trigger_within_the_look_ahead() -> None:
    # a radar mover (no reported velocity, perhaps a pop-up) 44 s out, settled or young
    radar = head_on_at(2800.0, radar=True)
    assert decide(CFG, radar).action == "avoid"
    assert decide(CFG, with_updates(radar, 2)).action == "avoid"
    # an obstacle on the route 44 s ahead at our 20 m/s: it will not turn away
    assert decide(CFG, tracks([[1030, 0, 100]])).action == "avoid"


def test_crewed_traffic_under_the_crewed_volume_triggers_within_the_look_ahead() -> None:
    # a LIGHT aircraft head-on, 3,300 m out: its 609.6 m cylinder is entered in 45 s, so with
    # safety.crewed_volume on it is avoided now (the wider detour needs the time); the same
    # aircraft reporting itself as a drone is judged by the main volume (52 s): an advisory
    on = config_from_dict({"safety": {"crewed_volume": {"enabled": True}}})
    trk = head_on_at(3300.0)
    crewed = dataclasses.replace(trk, emitter_type=np.array([LIGHT], np.int16))
    drone = dataclasses.replace(trk, emitter_type=np.array([UAV], np.int16))
    assert decide(on, crewed).action == "avoid"
    assert decide(on, drone).action == "none"
    # with the crewed volume off a crewed aircraft is judged by the main volume like any other
    assert decide(CFG, crewed).action == "none"


# ------------------------------- planner.manoeuvre_reaction_s: the vehicle's own escape time
@pytest.mark.parametrize(("offset_m", "expected_s"), [
    (0.0, 0.0),
    (50.0, 100.0 * math.acos(0.5) / 10.0),  # inside the turn: 10.472 s
    (100.0, 0.5 * math.pi * 100.0 / 10.0),  # a quarter turn exactly: 15.708 s
    (300.0, (0.5 * math.pi * 100.0 + 200.0) / 10.0),  # then 200 m straight across: 35.708 s
])
def test_the_sideways_escape_time_is_a_quarter_turn_then_straight(offset_m: float, expected_s: float) -> None:
    # radius 100 m at 10 m/s
    assert sideways_escape_s(offset_m, 100.0, 10.0) == pytest.approx(expected_s, abs=1e-9)
    assert sideways_escape_s(-offset_m, 100.0, 10.0) == pytest.approx(expected_s, abs=1e-9)


SLOW_QUAD = {"vehicle": {"type": "multirotor", "cruise_speed_mps": 5.0, "min_speed_mps": 0.0, "max_speed_mps": 10.0}}


def test_a_slow_vehicle_manoeuvres_as_early_as_its_escape_needs() -> None:
    quad = config_from_dict(SLOW_QUAD)
    assert quad.planner.manoeuvre_within_s == 25.0  # configured: the shared default
    # 180 m (RS + margin_m) sideways at 5 m/s after a 3.6 m quarter turn: 36.4 s, + 5 s reaction
    r = 25.0 / (9.81 * math.tan(math.radians(35.0)))
    escape = (0.5 * math.pi * r + 180.0 - r) / 5.0 + 5.0
    assert make_planner(quad).manoeuvre_within_s == pytest.approx(escape, abs=0.01)
    assert 41.0 < escape < 42.0
    # the default 20 m/s vehicle's 10.7 + 5 s needs nothing past the configured 25 s
    assert make_planner(CFG).manoeuvre_within_s == 25.0
    assert manoeuvre_times(CFG) == (pytest.approx(15.66, abs=0.01), 25.0)
    # null (the whole look-ahead) stays null: nothing is later than that
    assert manoeuvre_times(with_within(None, quad))[1] is None

    def head_on(entry_s: float):  # noqa: ANN202 - we fly 5 north, it 40 south: closing at 45 m/s
        return tracks([[RS + 45.0 * entry_s, 0, 100]], [[-40, 0, 0]])

    def decide_quad(trk, cfg=quad):  # noqa: ANN001, ANN202
        return make_planner(cfg).decide(now=0.0, own=own(vn=5.0), tracks=trk, route=north_route())

    # 35 s from the volume: the quad manoeuvres (at 25 s it could no longer leave the volume)
    assert decide_quad(head_on(35.0)).action == "avoid"
    # 45 s from it, past its escape time: a traffic advisory still
    d = decide_quad(head_on(45.0))
    assert d.action == "none" and [t.track_id for t in d.threats] == [1]
    # a longer reaction allowance brings that forward too
    slower_link = config_from_dict({**SLOW_QUAD, "planner": {"manoeuvre_reaction_s": 10.0}})
    assert decide_quad(head_on(45.0), slower_link).action == "avoid"


def test_the_presets_escape_times() -> None:
    from pathlib import Path

    from companion.config import load_config

    root = Path(__file__).resolve().parents[2] / "config"
    within = {name: make_planner(load_config(root / f"{name}.yaml")).manoeuvre_within_s
              for name in ("arducopter", "arduplane", "px4", "px4plane")}
    # the 5 m/s PX4 quad needs 47.4 + 5 s (it lost separation at 25 s in the preset tests),
    # the 10 m/s copter 24.5 + 5, the 15 m/s PX4 plane 21.3 + 5; ArduPlane's 15.5 + 5 s fits
    # inside the shared 25 s
    assert within["px4"] == pytest.approx(52.4, abs=0.1)
    assert within["arducopter"] == pytest.approx(29.5, abs=0.1)
    assert within["px4plane"] == pytest.approx(26.2, abs=0.1)
    assert within["arduplane"] == 25.0


@pytest.mark.parametrize("value", [-1.0, float("inf"), float("nan")])
def test_a_bad_reaction_allowance_is_named(value: float) -> None:
    with pytest.raises(ConfigError, match="planner.manoeuvre_reaction_s"):
        config_from_dict({"planner": {"manoeuvre_reaction_s": value}})


@pytest.mark.parametrize("value", [0.0, -5.0, float("inf"), float("nan")])
def test_a_bad_manoeuvre_time_is_named(value: float) -> None:
    with pytest.raises(ConfigError, match="planner.manoeuvre_within_s"):
        config_from_dict({"planner": {"manoeuvre_within_s": value}})


def test_a_null_manoeuvre_time_is_the_whole_look_ahead() -> None:
    assert config_from_dict({"planner": {"manoeuvre_within_s": None}}).planner.manoeuvre_within_s is None


def _crossing_that_turns_away(turn: bool) -> dict:
    from geometries import base, mover

    # from the right on a collision course (we meet at 1,000 m north after 50 s; the volume is
    # entered 47 s ahead), then at 5 s it turns 90 degrees right over 30 s and flies north
    # 1,000 m east of our track: unequipped, nothing comes near
    it = mover(1, 1000, 2000, 100, 0, -40)
    if turn:
        it["manoeuvres"] = [{"t_s": 5.0, "duration_s": 30.0, "turn_rate_dps": 3.0}]
    return base("turns_away", [it], length_m=3000.0, duration_s=300.0)


def _fly(scenario: dict, cfg: CompanionConfig) -> dict:
    from sim_vehicle.scenario import scenario_from_dict

    from companion.sim.fastsim import run_scenario

    return run_scenario(scenario_from_dict(scenario), cfg, strategy="optimal", record_truth=False).summary


@pytest.mark.slow
def test_closed_loop_an_intruder_that_turns_away_before_the_manoeuvre_time_costs_no_manoeuvre() -> None:
    turns = _crossing_that_turns_away(True)
    unequipped = _fly(turns, dataclasses.replace(CFG, planner=dataclasses.replace(CFG.planner, strategy="none")))
    assert unequipped["min_distance_m"] > 500.0  # it would have stayed clear: a manoeuvre is a nuisance
    s = _fly(turns, CFG)
    assert s["avoidances"] == 0 and s["mission_uploads"] == 0
    assert s["completed"] and s["min_distance_m"] == pytest.approx(unequipped["min_distance_m"], abs=1.0)
    # the whole look-ahead manoeuvred for it in the first second (and restored afterwards)
    old = _fly(turns, with_within(None))
    assert old["avoidances"] >= 1 and old["mission_uploads"] >= 2
    # the same intruder flying straight on is avoided, later, with separation to spare
    straight = _fly(_crossing_that_turns_away(False), CFG)
    assert straight["avoidances"] == 1 and straight["mission_uploads"] == 2
    assert straight["completed"] and straight["min_distance_m"] >= RS + MARGIN
