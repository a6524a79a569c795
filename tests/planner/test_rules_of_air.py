"""The rules of the air towards crewed traffic (``planner.rules_of_air``, strategy ``optimal``).

Unit tests of the encounter classification, the crewed mask and the compliance test; open-loop
tests of the preference tier (a preference, never at the cost of safety); closed-loop tests in
fast time (``companion.sim.fastsim``) judged on the sim's ground truth: which side the intruder
passed on, whether we passed behind it, whether we crossed its level, the true separation and
mission completion. Each geometry is also flown with the intruder a UAV (emitter type 14),
which the rules leave alone, to show that the rule is what made the choice.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from geometries import base, mover
from helpers import north_route, own, tracks

from companion.config import CompanionConfig, ConfigError, RulesOfAirConfig, config_from_dict
from companion.core.model import TrafficReport
from companion.core.tracking import NO_EMITTER_TYPE, Tracker, TrackSet
from companion.planner import make_planner
from companion.planner.rules_of_air import Encounter, classify, complies, crewed_mask
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import scenario_from_dict

ON = {"planner": {"rules_of_air": {"enabled": True}}}
CFG = config_from_dict(ON)  # the default since 2026-12-24; ON keeps the tests explicit
RS = CFG.safety.radius_m
ROA = RulesOfAirConfig(enabled=True)
LIGHT, UAV, NO_INFO, POINT_OBSTACLE = 1, 14, 0, 19
OFF = {"planner": {"rules_of_air": {"enabled": False}}}
NORTH = np.array([1.0, 0.0, 0.0])


def test_rules_are_on_by_default() -> None:
    # the default README, docs/planner.md and config/companion.yaml state (config.py says why)
    assert CompanionConfig().planner.rules_of_air.enabled
    assert RulesOfAirConfig().enabled
    assert not config_from_dict(OFF).planner.rules_of_air.enabled


# ------------------------------------------------------------------------------ classification
def _classify_one(rel_ne: tuple[float, float], vel_ne: tuple[float, float], own_speed: float = 20.0) -> Encounter:
    rel = np.array([[rel_ne[0], rel_ne[1], 0.0]])
    vel = np.array([[vel_ne[0], vel_ne[1], 0.0]])
    return classify(NORTH, own_speed, rel, vel, ROA)[0]


@pytest.mark.parametrize(
    ("rel", "vel", "expected"),
    [
        ((3000.0, 0.0), (-40.0, 0.0), Encounter.HEAD_ON),
        ((3000.0, 300.0), (-40.0, -10.0), Encounter.HEAD_ON),  # 14 deg off reciprocal, ahead right
        ((2000.0, 2500.0), (0.0, -25.0), Encounter.CONVERGING_RIGHT),
        ((2000.0, -2500.0), (0.0, 25.0), Encounter.CONVERGING_LEFT),
        ((2400.0, 600.0), (-20.0, -20.0), Encounter.CONVERGING_RIGHT),  # 45 deg off reciprocal: not head-on
        ((800.0, 0.0), (10.0, 0.0), Encounter.OVERTAKING),  # slower, dead ahead on our track
        ((800.0, 500.0), (10.0, 0.0), Encounter.OVERTAKING),  # 32 deg off its tail
        ((800.0, 2500.0), (10.0, 0.0), Encounter.CONVERGING_RIGHT),  # 72 deg off its tail: not overtaking
        # dead ahead on our own track, neither side and no crossing motion: the tie goes to "from
        # the right" (we pass behind it, it passes on our left: the turn-right answer)
        ((800.0, 0.0), (30.0, 0.0), Encounter.CONVERGING_RIGHT),
        ((-1500.0, 0.0), (35.0, 0.0), Encounter.OVERTAKEN),  # faster, from behind
        ((-1500.0, 300.0), (35.0, -5.0), Encounter.OVERTAKEN),
        ((1500.0, 0.0), (0.0, -25.0), Encounter.CONVERGING_RIGHT),  # dead ahead, moving right to left: from the right
        ((1500.0, 0.0), (0.0, 25.0), Encounter.CONVERGING_LEFT),
        ((1500.0, 100.0), (0.5, 0.0), Encounter.NONE),  # hovering: no track to classify against
    ],
)
def test_encounter_classes(rel: tuple, vel: tuple, expected: Encounter) -> None:
    assert _classify_one(rel, vel) == expected


def test_head_on_and_overtaking_angles_come_from_config() -> None:
    wide = RulesOfAirConfig(enabled=True, head_on_within_deg=50.0, overtaking_within_deg=30.0)
    rel = np.array([[2400.0, 600.0, 0.0], [800.0, 600.0, 0.0]])
    vel = np.array([[-20.0, -20.0, 0.0], [10.0, 0.0, 0.0]])  # 45 deg off reciprocal; 37 deg off its tail
    assert classify(NORTH, 20.0, rel, vel, ROA) == [Encounter.CONVERGING_RIGHT, Encounter.OVERTAKING]
    assert classify(NORTH, 20.0, rel, vel, wide) == [Encounter.HEAD_ON, Encounter.CONVERGING_RIGHT]


def test_crewed_mask_by_emitter_type_and_sensor() -> None:
    et = np.array([LIGHT, 5, 7, 9, UAV, POINT_OBSTACLE, NO_INFO, -1, LIGHT], np.int16)
    radar = np.array([False] * 8 + [True])
    assert crewed_mask(et, radar, ROA).tolist() == [True, True, True, True, False, False, False, False, False]
    unknown = RulesOfAirConfig(enabled=True, unknown_is_crewed=True)
    assert crewed_mask(et, radar, unknown).tolist() == [True, True, True, True, False, False, True, True, False]
    assert not crewed_mask(et, radar, RulesOfAirConfig(enabled=False)).any()
    assert not crewed_mask(et, radar, RulesOfAirConfig(enabled=True, crewed_emitter_types=())).any()


def test_compliance_lateral_side_and_level_crossing() -> None:
    # three candidates against one head-on crewed intruder 40 m above us (NED down -140, we at -100):
    # right turn (it passes on our left), left turn, climb over it with no side
    lat = np.array([[300.0], [-300.0], [0.0]])
    vert = np.array([[-40.0], [-40.0], [160.0]])  # > 0: we pass above it
    t_ca = np.full((3, 1), 60.0)
    pos, vel = np.array([[3000.0, 0.0, -140.0]]), np.array([[-40.0, 0.0, 0.0]])
    kw = dict(min_lateral_m=75.0, level_band_m=30.0)
    assert complies(lat, vert, t_ca, [Encounter.HEAD_ON], pos, vel, -100.0, **kw).tolist() == [True, False, False]
    # no lateral preference (a hovering crewed aircraft): only the climb across its level fails
    assert complies(lat, vert, t_ca, [Encounter.NONE], pos, vel, -100.0, **kw).tolist() == [True, True, False]
    # within the level band there is no sense to cross: climbing away is allowed
    level = np.array([[3000.0, 0.0, -110.0]])
    assert complies(lat, vert, t_ca, [Encounter.NONE], level, vel, -100.0, **kw).tolist() == [True, True, True]
    # its own descent puts it 80 m below our altitude by the closest approach (down -140 + 2 m/s *
    # 60 s = -20): passing above it keeps that sense, passing under it would cross its level
    sinking = np.array([[-40.0, 0.0, 2.0]])
    assert complies(np.zeros((2, 1)), np.array([[60.0], [-60.0]]), np.full((2, 1), 60.0), [Encounter.NONE], pos,
                    sinking, -100.0, **kw).tolist() == [True, False]
    # converging from the left: it must pass on our right
    assert complies(lat, vert, t_ca, [Encounter.CONVERGING_LEFT], pos, vel, -140.0, **kw).tolist() == [False, True, False]


# ------------------------------------------------------------------------------ plumbing and config
def _adsb(t: float, icao: int, north: float, emitter: int | None) -> TrafficReport:
    return TrafficReport(t_s=t, source="adsb", track_id=icao, north_m=north, east_m=0.0, alt_m=100.0,
                         v_north_mps=-30.0, emitter_type=emitter)


def test_tracker_keeps_the_latest_emitter_type_per_track() -> None:
    tr = Tracker(CFG.tracking)
    tr.update(_adsb(0.0, 0xA1, 3000.0, LIGHT), 0.0)
    tr.update(_adsb(0.0, 0xA2, 5000.0, UAV), 0.0)
    tr.update(_adsb(0.0, 0xA3, 7000.0, None), 0.0)
    tr.update(TrafficReport(t_s=0.0, source="radar", track_id=0xA1, north_m=900.0, east_m=0.0, alt_m=100.0,
                            velocity_valid=False), 0.0)
    ts = tr.predict(0.5)
    types = {(bool(r), int(i)): int(e) for r, i, e in zip(ts.is_radar, ts.ids, ts.emitter_type)}
    assert types == {(False, 0xA1): LIGHT, (False, 0xA2): UAV, (False, 0xA3): NO_EMITTER_TYPE, (True, 0xA1): NO_EMITTER_TYPE}
    assert ts.emitter_type.dtype == np.int16 and ts.emitter_type.shape == (4,)
    # a later report with another type: the latest wins; and removing a row keeps the others right
    tr.update(_adsb(1.0, 0xA1, 2970.0, 2), 1.0)
    ts = tr.predict(1.0)
    assert int(ts.emitter_type[ts.index_of(0xA1, is_radar=False)]) == 2
    tr.update(_adsb(12.0, 0xA3, 7000.0 - 360.0, 3), 12.0)  # the others are dropped (10 s unheard)
    ts = tr.predict(12.0)
    assert ts.ids.tolist() == [0xA3] and ts.emitter_type.tolist() == [3]


def test_trackset_without_emitter_types_is_all_unknown() -> None:
    ts = tracks([(3000.0, 0.0, 100.0)], [(-40.0, 0.0, 0.0)])  # built by hand, as tests and benchmarks do
    assert ts.emitter_type.tolist() == [NO_EMITTER_TYPE]
    assert TrackSet.empty(0.0).emitter_type.shape == (0,)


@pytest.mark.parametrize(
    ("data", "key", "words"),
    [
        ({"crewed_emitter_types": [1, 20]}, "planner.rules_of_air.crewed_emitter_types[1]", "0..19"),
        ({"crewed_emitter_types": "light"}, "planner.rules_of_air.crewed_emitter_types", "list"),
        ({"enabled": "yes"}, "planner.rules_of_air.enabled", "true or false"),
        ({"unknown_is_crewed": 1}, "planner.rules_of_air.unknown_is_crewed", "true or false"),
        ({"head_on_within_deg": 90}, "planner.rules_of_air.head_on_within_deg", "(0, 90)"),
        ({"overtaking_within_deg": 0}, "planner.rules_of_air.overtaking_within_deg", "(0, 90)"),
        ({"level_band_m": -1}, "planner.rules_of_air.level_band_m", ">= 0"),
        ({"crewed": [1]}, "planner.rules_of_air.crewed", "unknown key"),
    ],
)
def test_config_errors_name_the_key(data: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict({"planner": {"rules_of_air": data}}, source="bad.yaml")
    msg = str(info.value)
    assert msg.startswith(f"bad.yaml: {key}: ") and words in msg, msg


# ------------------------------------------------------------------------------ open loop
def _typed(ts: TrackSet, emitter: int) -> TrackSet:
    return dataclasses.replace(ts, emitter_type=np.full(len(ts), emitter, np.int16))


def _first_plan(cfg: CompanionConfig, ts: TrackSet):  # noqa: ANN202
    d = make_planner(cfg, "optimal").decide(now=0.0, own=own(), tracks=ts, route=north_route())
    assert d.action == "avoid" and d.plan is not None and d.plan.feasible
    return d.plan


def _side_of(plan) -> float:  # noqa: ANN001
    return max((w.east_m for w in plan.waypoints), key=abs)


def test_open_loop_head_on_offset_right_turns_right_only_when_crewed() -> None:
    # a head-on 30 m right of our track, 22.5 s from the volume (inside planner.manoeuvre_within_s):
    # without the rules the planner passes away from the miss (left)
    ts = tracks([(1500.0, 30.0, 100.0)], [(-40.0, 0.0, 0.0)])
    assert _side_of(_first_plan(CFG, _typed(ts, UAV))) < -RS
    assert _side_of(_first_plan(CFG, _typed(ts, LIGHT))) > RS
    off = config_from_dict(OFF)
    assert _first_plan(off, _typed(ts, LIGHT)) == _first_plan(CFG, _typed(ts, UAV))


def test_open_loop_rule_yields_when_no_compliant_plan_is_clear() -> None:
    # the right side is walled off by obstacles from 200 m to 1100 m east along the encounter:
    # the only clear plans pass the crewed head-on on our right. Safety first: the same plan as
    # for a UAV, clear and feasible
    head_on = [(1500.0, 30.0, 100.0)]
    wall = [(float(n), float(e), 100.0) for n in range(300, 3001, 150) for e in range(200, 1101, 150)]
    ts = tracks(head_on + wall, [(-40.0, 0.0, 0.0)] + [(0.0, 0.0, 0.0)] * len(wall))
    radar = np.array([False] + [True] * len(wall))
    ts = dataclasses.replace(ts, is_radar=radar)
    crewed = dataclasses.replace(ts, emitter_type=np.where(radar, -1, LIGHT).astype(np.int16))
    uav = dataclasses.replace(ts, emitter_type=np.where(radar, -1, UAV).astype(np.int16))
    plan = _first_plan(CFG, crewed)
    assert plan == _first_plan(CFG, uav)
    assert _side_of(plan) < 0.0


# ------------------------------------------------------------------------------ closed loop
def _intruder(emitter: int, n: float, e: float, alt: float, vn: float, ve: float) -> dict:
    t = mover(1, n, e, alt, vn, ve)
    t["emitter_type"] = emitter
    return t


def _fly(scenario: dict, cfg: CompanionConfig = CFG, gate_m: float | None = None) -> tuple[dict, list[dict]]:
    res = run_scenario(scenario_from_dict(scenario), cfg, strategy="optimal",
                       truth_vertical_gates_m=(gate_m,) if gate_m is not None else ())
    return res.summary, res.truth_rows


def _relative(rows: list[dict], tid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """From the truth log: times (T,), intruder minus own position (T, 3) north/east/up, metres,
    own position (T, 3) and intruder position (T, 3)."""
    t, own_p, trk_p = [], [], []
    for r in rows:
        for x in r["traffic"]:
            if x["id"] == tid:
                o = r["own"]
                t.append(r["t_s"])
                own_p.append((o["north_m"], o["east_m"], o["alt_m"]))
                trk_p.append((x["north_m"], x["east_m"], x["alt_m"]))
    own_a, trk_a = np.array(own_p), np.array(trk_p)
    return np.array(t), trk_a - own_a, own_a, trk_a


def passes_on_our_left_m(rows: list[dict], tid: int) -> float:
    """The signed horizontal miss at the true closest approach: > 0 the intruder passed on our
    left (the sign convention of companion.planner.sides), recomputed from the truth log."""
    _, rel, _, _ = _relative(rows, tid)
    k = int(np.argmin(np.linalg.norm(rel, axis=1)))
    k = min(max(k, 1), len(rel) - 2)
    w = rel[k + 1] - rel[k - 1]  # relative velocity direction (north, east)
    r = rel[k]
    return float((w[0] * r[1] - w[1] * r[0]) / max(math.hypot(w[0], w[1]), 1e-9))


def where_we_cross_its_track(rows: list[dict], tid: int) -> float:
    """Along its track, where we were when we crossed its ground track: < 0 behind it (it had
    already passed that point), metres."""
    _, _, own_p, trk_p = _relative(rows, tid)
    v = trk_p[-1, :2] - trk_p[0, :2]
    v = v / np.linalg.norm(v)
    d = own_p[:, :2] - trk_p[:, :2]
    side = v[0] * d[:, 1] - v[1] * d[:, 0]  # > 0: we are on its right
    k = int(np.flatnonzero(np.diff(np.sign(side)) != 0)[0])
    return float(d[k] @ v)


def our_side_as_we_draw_level(rows: list[dict], tid: int) -> float:
    """Our lateral position relative to its track (> 0: on its right) when we draw level with
    it (overtaking), metres."""
    _, _, own_p, trk_p = _relative(rows, tid)
    v = trk_p[-1, :2] - trk_p[0, :2]
    v = v / np.linalg.norm(v)
    d = own_p[:, :2] - trk_p[:, :2]
    along = d @ v
    k = int(np.flatnonzero((along[:-1] < 0.0) & (along[1:] >= 0.0))[0])
    return float(v[0] * d[k, 1] - v[1] * d[k, 0])


def vertical_senses(rows: list[dict], tid: int, within_m: float = 3000.0) -> set[int]:
    """The signs of (its altitude - ours) while it is within ``within_m`` horizontally (> 5 m)."""
    _, rel, _, _ = _relative(rows, tid)
    near = np.hypot(rel[:, 0], rel[:, 1]) < within_m
    dz = rel[near, 2]
    return set(np.sign(dz[np.abs(dz) > 5.0]).astype(int).tolist())


def _check_safe(s: dict) -> None:
    assert s["min_distance_m"] >= RS, f"true min separation {s['min_distance_m']:.1f} m < RS"
    assert s["completed"]


def head_on_right_of_track(emitter: int) -> dict:
    # 60 m right of our track: the unconstrained planner passes away from the miss, to the left
    # (at 30 m both sides tie once the manoeuvre waits for planner.manoeuvre_within_s)
    return base("roa_head_on", [_intruder(emitter, 4000, 60, 100, -40, 0)])


def crossing_from_right_late(emitter: int) -> dict:
    # it crosses our track 150 m behind where we will be: the cheap way is to pass ahead of it
    return base("roa_crossing_right", [_intruder(emitter, 1850, 2500, 100, 0, -25)])


def crossing_from_left_late(emitter: int) -> dict:
    return base("roa_crossing_left", [_intruder(emitter, 1850, -2500, 100, 0, 25)])


def overtaking_slower(emitter: int) -> dict:
    # a slower aircraft 800 m ahead, 40 m right of our track, on the same course
    return base("roa_overtaking", [_intruder(emitter, 800, 40, 100, 10, 0)])


@pytest.mark.slow
def test_crewed_head_on_we_turn_right_and_it_passes_on_our_left() -> None:
    s, rows = _fly(head_on_right_of_track(LIGHT))
    _check_safe(s)
    assert passes_on_our_left_m(rows, 0xA00001) >= RS
    uav_s, uav_rows = _fly(head_on_right_of_track(UAV))
    _check_safe(uav_s)
    assert passes_on_our_left_m(uav_rows, 0xA00001) <= -RS  # a drone: the planner's own choice, left


@pytest.mark.slow
def test_crewed_crossing_from_the_right_we_pass_behind_it() -> None:
    s, rows = _fly(crossing_from_right_late(LIGHT))
    _check_safe(s)
    assert where_we_cross_its_track(rows, 0xA00001) < -RS
    assert passes_on_our_left_m(rows, 0xA00001) >= RS  # it passed ahead of us, on our left
    uav_s, uav_rows = _fly(crossing_from_right_late(UAV))
    _check_safe(uav_s)
    assert where_we_cross_its_track(uav_rows, 0xA00001) > RS  # a drone: we passed ahead of it


@pytest.mark.slow
def test_crewed_crossing_from_the_left_we_pass_behind_it() -> None:
    s, rows = _fly(crossing_from_left_late(LIGHT))
    _check_safe(s)
    assert where_we_cross_its_track(rows, 0xA00001) < -RS
    assert passes_on_our_left_m(rows, 0xA00001) <= -RS  # it passed ahead of us, on our right
    uav_s, uav_rows = _fly(crossing_from_left_late(UAV))
    _check_safe(uav_s)
    assert where_we_cross_its_track(uav_rows, 0xA00001) > RS


@pytest.mark.slow
def test_overtaking_a_slower_crewed_aircraft_we_pass_it_on_its_right() -> None:
    s, rows = _fly(overtaking_slower(LIGHT))
    _check_safe(s)
    assert our_side_as_we_draw_level(rows, 0xA00001) >= RS
    assert passes_on_our_left_m(rows, 0xA00001) >= RS
    uav_s, uav_rows = _fly(overtaking_slower(UAV))
    _check_safe(uav_s)
    assert our_side_as_we_draw_level(uav_rows, 0xA00001) <= -RS  # a drone: passed on its left


# A cylinder volume (50 m half-height) makes vertical escapes cheap, so the planner considers
# them; with the separation judged as the volume is: horizontal >= RS whenever within 50 m vertically.
CYLINDER = {"safety": {"volume": "cylinder", "height_m": 50.0}, **ON}


def _check_safe_cylinder(s: dict) -> None:
    gated = s["gated_closest_approach"][0]["horizontal_m"]["%d" % 0xA00001]
    assert gated is None or gated >= RS, f"inside the cylinder: {gated} m horizontally"
    assert s["completed"]


@pytest.mark.slow
def test_crewed_head_on_just_above_us_a_turn_not_a_climb_across_its_level() -> None:
    # lateral offsets of 3 RS and more and altitude offsets of 2 extents and more: the cheapest
    # clear plan for a drone 40 m above us is to climb over it, across its level. That climb
    # (100 m) needs the manoeuvre to start at the whole look-ahead; from 35 s
    # (planner.manoeuvre_within_s) it is out of reach and the drone does not climb across either
    cfg = config_from_dict({**CYLINDER, "planner": {"lateral_offsets_rs": [3.0, 4.5],
                                                    "altitude_offsets_extent": [2.0, 3.0, 4.0],
                                                    "manoeuvre_within_s": None,
                                                    **ON["planner"]}})
    sc = lambda et: base("roa_above", [_intruder(et, 4000, 0, 140, -40, 0)])  # noqa: E731
    uav_s, uav_rows = _fly(sc(UAV), cfg, gate_m=50.0)
    _check_safe_cylinder(uav_s)
    assert vertical_senses(uav_rows, 0xA00001) == {1, -1}  # the drone: climbed across its level
    s, rows = _fly(sc(LIGHT), cfg, gate_m=50.0)
    _check_safe_cylinder(s)
    assert vertical_senses(rows, 0xA00001) == {1}  # it stayed above us throughout
    assert passes_on_our_left_m(rows, 0xA00001) >= RS  # a right turn


@pytest.mark.slow
def test_crewed_head_on_just_below_us_a_turn_right() -> None:
    # the drone's climb over it fits from 35 s out (planner.manoeuvre_within_s); from 25 s the
    # cheapest clear plan for a drone is a turn as well, and the contrast is gone
    cfg = config_from_dict({**CYLINDER, "planner": {"manoeuvre_within_s": 35.0, **ON["planner"]}})
    sc = lambda et: base("roa_below", [_intruder(et, 4000, 0, 70, -40, 0)])  # noqa: E731
    uav_s, uav_rows = _fly(sc(UAV), cfg, gate_m=50.0)
    _check_safe_cylinder(uav_s)
    assert abs(passes_on_our_left_m(uav_rows, 0xA00001)) < 0.5 * RS  # the drone: a climb over it, no turn
    s, rows = _fly(sc(LIGHT), cfg, gate_m=50.0)
    _check_safe_cylinder(s)
    assert vertical_senses(rows, 0xA00001) == {-1}  # it stayed below us
    assert passes_on_our_left_m(rows, 0xA00001) >= RS


def _decisions(scenario: dict, cfg: CompanionConfig) -> list[tuple]:
    res = run_scenario(scenario_from_dict(scenario), cfg, strategy="optimal", record_truth=False)
    return [(t, d.action, d.plan) for t, d in res.decisions] + [res.summary["min_distance_m"]]


@pytest.mark.slow
@pytest.mark.parametrize("geometry", [head_on_right_of_track, crossing_from_right_late])
def test_rules_disabled_decide_as_without_the_rules(geometry) -> None:  # noqa: ANN001
    # disabled, a crewed intruder gets exactly the decisions the planner makes for a drone (which
    # the rules never touch); enabled, they differ (the tests above show how)
    off = config_from_dict(OFF)
    assert _decisions(geometry(LIGHT), off) == _decisions(geometry(UAV), CFG)
    assert _decisions(geometry(LIGHT), CFG) != _decisions(geometry(UAV), CFG)
