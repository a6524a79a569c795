"""Per-class safety volumes: a well-clear cylinder against crewed traffic (``safety.crewed_volume``,
strategy ``optimal``) beside the main volume for drones and obstacles.

Unit tests of the configuration, the volume, the per-class clearance check (against one
:func:`clearance.check` per class) and the gap search's per-track volume shape; closed-loop tests
in fast time judged on the sim's ground truth: with the crewed volume on, a crewed intruder is
never inside 609.6 m horizontally while within 76.2 m vertically (the ASTM F3442 well clear),
nor inside the main 150 m sphere (a crewed track is kept out of the union); a drone intruder
(emitter type 14) is flown exactly as without it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from geometries import base, mover
from helpers import north_route, own, tracks
from test_clearance_equivalence import OPTIONS, _assert_same, _random_problem

from companion.config import CompanionConfig, ConfigError, RulesOfAirConfig, config_from_dict
from companion.core.detection import SafetyVolume
from companion.core.tracking import NO_EMITTER_TYPE, TrackSet
from companion.planner import clearance, make_planner
from companion.planner.common import TrackArrays
from companion.planner.gap_search import Lattice, TrackField, blocked_cells
from companion.planner.rules_of_air import crewed_mask, is_crewed
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import scenario_from_dict

ON = config_from_dict({"safety": {"crewed_volume": {"enabled": True}}})
OFF = CompanionConfig()
WELL_CLEAR_H_M, WELL_CLEAR_V_M = 609.6, 76.2
LIGHT, UAV, NO_INFO = 1, 14, 0
TID = 0xA00001


# ------------------------------------------------------------------------------ configuration
def test_off_by_default_with_the_astm_figures() -> None:
    cv = CompanionConfig().safety.crewed_volume
    assert not cv.enabled
    assert (cv.radius_m, cv.height_m) == (WELL_CLEAR_H_M, WELL_CLEAR_V_M)
    assert SafetyVolume.crewed_from_config(OFF.safety) is None


def test_the_crewed_volume_is_a_cylinder_with_the_safety_margins() -> None:
    cfg = config_from_dict({"safety": {"horizontal_margin_m": 15.0, "vertical_margin_m": 8.0,
                                       "crewed_volume": {"enabled": True, "radius_m": 1000.0, "height_m": 100.0}}})
    vol = SafetyVolume.crewed_from_config(cfg.safety)
    assert vol is not None and vol.kind == "cylinder"
    assert (vol.horizontal_extent_m, vol.vertical_extent_m) == (1015.0, 108.0)


@pytest.mark.parametrize(("data", "key"), [
    ({"radius_m": -1.0}, "safety.crewed_volume.radius_m"),
    ({"height_m": 0.0}, "safety.crewed_volume.height_m"),
    ({"height_m": float("nan")}, "safety.crewed_volume.height_m"),
    ({"enabled": "yes please"}, "safety.crewed_volume.enabled"),
    ({"radius": 600.0}, "safety.crewed_volume.radius"),
])
def test_config_errors_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        config_from_dict({"safety": {"crewed_volume": data}})
    assert exc.value.key == key


def test_who_is_crewed_does_not_depend_on_the_rules_of_the_air_being_on() -> None:
    et = np.array([LIGHT, UAV, NO_INFO, NO_EMITTER_TYPE, LIGHT])
    radar = np.array([False, False, False, False, True])
    off = RulesOfAirConfig(enabled=False)
    assert is_crewed(et, radar, off).tolist() == [True, False, False, False, False]
    assert is_crewed(et, radar, RulesOfAirConfig(unknown_is_crewed=True)).tolist() == [True, False, True, True, False]
    assert not crewed_mask(et, radar, off).any()  # the rules' own tier stays off


def _typed(ts: TrackSet, emitter: list[int]) -> TrackSet:
    return dataclasses.replace(ts, emitter_type=np.array(emitter, np.int16))


def test_track_arrays_put_crewed_adsb_traffic_in_class_1() -> None:
    ts = _typed(tracks([[1000, 0, 100], [2000, 0, 100], [3000, 0, 100]], [[-20, 0, 0]] * 3), [LIGHT, UAV, LIGHT])
    crewed = is_crewed(ts.emitter_type, ts.is_radar, RulesOfAirConfig())
    assert TrackArrays(ts, 2.0, crewed=crewed).volume_class.tolist() == [1, 0, 1]
    # selected with the tracks the pre-filter keeps
    keep = np.array([False, True, True])
    assert TrackArrays(ts, 2.0, keep, crewed=crewed).volume_class.tolist() == [0, 1]
    assert TrackArrays(ts, 2.0).volume_class.tolist() == [0, 0, 0]  # no crewed volume: one class


# ------------------------------------------------------------------------------ clearance by class
CREWED = SafetyVolume(kind="cylinder", radius_m=WELL_CLEAR_H_M, half_height_m=WELL_CLEAR_V_M)
MAIN = SafetyVolume(kind="sphere", radius_m=150.0)


@pytest.mark.parametrize("seed", range(6))
def test_check_classes_keeps_a_class_1_track_out_of_the_union_with_the_main_volume(seed: int) -> None:
    rng = np.random.default_rng(900 + seed)
    segs, pos, vel, inflate = _random_problem(rng)
    N = pos.shape[0]
    cls = (rng.random(N) < 0.3).astype(np.int8)
    for opts in OPTIONS:
        got = clearance.check_classes(segs, pos, vel, (MAIN, CREWED), cls, inflate, **opts)
        # every track in class 0: exactly the single check
        _assert_same(clearance.check_classes(segs, pos, vel, (MAIN, CREWED), np.zeros(N, np.int8), inflate, **opts),
                     clearance.check(segs, pos, vel, MAIN, inflate, **opts))
        main = clearance.check(segs, pos, vel, MAIN, inflate, **opts)
        idx = np.flatnonzero(cls == 1)
        want = main.track_entry_s.copy()
        want_x = main.track_entry_extra_s.copy()
        if idx.size:
            part = clearance.check(segs, pos[idx], vel[idx], CREWED, inflate[idx], **opts)
            want[:, idx] = np.minimum(want[:, idx], part.track_entry_s)
            want_x[:, idx] = np.minimum(want_x[:, idx], part.track_entry_extra_s)
            assert np.all(got.min_margin_m <= np.minimum(main.min_margin_m, part.min_margin_m))
        assert np.array_equal(got.track_entry_s, want)
        assert np.array_equal(got.track_entry_extra_s, want_x)
        assert np.array_equal(got.first_entry_s, want.min(axis=1, initial=np.inf))


def test_check_classes_takes_per_track_growth_by_class_and_rejects_bad_classes() -> None:
    rng = np.random.default_rng(3)
    segs, pos, vel, inflate = _random_problem(rng)
    while pos.shape[0] < 25:
        segs, pos, vel, inflate = _random_problem(rng)
    N = pos.shape[0]
    cls = np.arange(N) % 2
    growth = rng.uniform(0.0, 3.0, N)
    kw = {"extra_m": 10.0, "margin_horizon_s": 60.0}
    got = clearance.check_classes(segs, pos, vel, (MAIN, CREWED), cls, inflate, extra_growth_mps=growth, **kw)
    idx = np.flatnonzero(cls == 1)
    main = clearance.check(segs, pos, vel, MAIN, inflate, extra_growth_mps=growth, **kw)
    part = clearance.check(segs, pos[idx], vel[idx], CREWED, inflate[idx], extra_growth_mps=growth[idx], **kw)
    assert np.array_equal(got.track_entry_extra_s[:, idx],
                          np.minimum(main.track_entry_extra_s[:, idx], part.track_entry_extra_s))
    with pytest.raises(ValueError, match="volume_class"):
        clearance.check_classes(segs, pos, vel, (MAIN, CREWED), np.full(N, 2), inflate)
    with pytest.raises(ValueError, match="at least one volume"):
        clearance.check_classes(segs, pos, vel, (), None, inflate)


def test_a_crewed_track_above_the_cylinder_but_inside_the_main_sphere_is_still_a_conflict() -> None:
    # a crewed aircraft 100 m above our level, head-on along our track: over the cylinder's
    # 76.2 m half-height, inside the 150 m sphere (entered 22 s ahead, within
    # planner.manoeuvre_within_s). The crewed volume adds to the main one.
    ts = _typed(tracks([[1000, 0, 200]], [[-20, 0, 0]]), [LIGHT])
    for cfg in (OFF, ON):
        assert make_planner(cfg, "optimal").decide(now=0.0, own=own(), tracks=ts, route=north_route()).action == "avoid"


def test_a_crewed_track_outside_the_main_volume_but_inside_the_well_clear_one_is_a_conflict() -> None:
    # a crewed aircraft flying parallel 400 m off our track, at our level: clear of the 150 m
    # sphere, inside the 609.6 m well-clear cylinder
    ts = _typed(tracks([[1500, 400, 100]], [[-20, 0, 0]]), [LIGHT])
    for cfg, conflict in ((OFF, False), (ON, True)):
        d = make_planner(cfg, "optimal").decide(now=0.0, own=own(), tracks=ts, route=north_route())
        assert (d.action == "avoid") == conflict, (cfg.safety.crewed_volume.enabled, d.action)
    # the same aircraft reporting itself as a drone: the main volume only
    d = make_planner(ON, "optimal").decide(now=0.0, own=own(), tracks=_typed(ts, [UAV]), route=north_route())
    assert d.action == "none"


# ------------------------------------------------------------------------------ gap search
def test_gap_search_blocks_each_track_with_its_own_volume_shape() -> None:
    lat = Lattice.build(s0_m=0.0, y0_m=0.0, h0_m=0.0, layers_h_m=(0.0, 60.0), s_end_m=1500.0, ds_m=50.0, dy_m=25.0,
                        half_width_m=800.0, climb_gradient=0.2, descent_gradient=0.16)

    def field(s, y, h, rh, rv, sphere) -> TrackField:  # noqa: ANN001
        n = len(s)
        z = np.zeros(n)
        return TrackField(s_m=np.array(s, float), y_m=np.array(y, float), h_m=np.array(h, float), vs_mps=z, vy_mps=z,
                          vh_mps=z, rh_m=np.array(rh, float), rv_m=np.array(rv, float), sphere=sphere)

    def blocked(fld: TrackField) -> np.ndarray:
        n = fld.s_m.size
        return blocked_cells(lat, fld, s0_m=0.0, speed_mps=20.0, inflate_m=np.zeros((1, n)),
                             extra_m=np.zeros((1, lat.s_m.size)), buffer_m=0.0)[0]

    both = blocked(field([500, 1000], [0, 200], [0, 0], [150, 609.6], [150, 76.2], np.array([True, False])))
    sphere_only = blocked(field([500], [0], [0], [150], [150], True))
    cylinder_only = blocked(field([1000], [200], [0], [609.6], [76.2], False))
    assert np.array_equal(both, sphere_only | cylinder_only)
    assert cylinder_only[0].sum() > sphere_only[0].sum() > 0
    # 60 m up: inside the cylinder's 76.2 m half-height at its full radius
    assert cylinder_only[1].sum() == cylinder_only[0].sum()


def test_gap_search_tracks_that_cannot_reach_the_lattice_change_nothing() -> None:
    # the far-traffic screen in blocked_cells: the same cells with and without tracks that stay
    # kilometres off the lattice, including one that moves towards it but not far enough
    lat = Lattice.build(s0_m=0.0, y0_m=0.0, h0_m=0.0, layers_h_m=(0.0,), s_end_m=2000.0, ds_m=50.0, dy_m=25.0,
                        half_width_m=1000.0, climb_gradient=0.2, descent_gradient=0.16)

    def field(rows: list[tuple[float, float, float, float]]) -> TrackField:
        a = np.array(rows, float)
        n = a.shape[0]
        z = np.zeros(n)
        return TrackField(s_m=a[:, 0], y_m=a[:, 1], h_m=z, vs_mps=a[:, 2], vy_mps=a[:, 3], vh_mps=z,
                          rh_m=np.full(n, 609.6), rv_m=np.full(n, 76.2), sphere=False)

    near = [(800.0, 100.0, 0.0, 0.0), (1500.0, -900.0, -10.0, 15.0)]
    far = [(800.0, 9000.0, 0.0, -20.0), (-8000.0, 0.0, 5.0, 0.0), (20000.0, 20000.0, 0.0, 0.0)]

    def blocked(rows: list) -> np.ndarray:  # noqa: ANN001
        n = len(rows)
        return blocked_cells(lat, field(rows), s0_m=0.0, speed_mps=20.0, inflate_m=np.full((2, n), 20.0),
                             extra_m=np.stack([np.full(lat.s_m.size, 30.0), np.zeros(lat.s_m.size)]), buffer_m=12.5)

    got = blocked(near + far)
    assert np.array_equal(got, blocked(near)) and got.any()
    assert not blocked(far).any()


# ------------------------------------------------------------------------------ closed loop
def _intruder(emitter: int, n: float, e: float, alt: float, vn: float, ve: float) -> dict:
    t = mover(1, n, e, alt, vn, ve)
    t["emitter_type"] = emitter
    return t


GEOMETRIES = {
    "head_on": lambda et: base("cv_head_on", [_intruder(et, 4000, 30, 100, -40, 0)], length_m=6000, duration_s=500),
    "crossing_right": lambda et: base("cv_cross", [_intruder(et, 2000, 2500, 100, 0, -25)], length_m=6000, duration_s=500),
    "overtaken": lambda et: base("cv_overtaken", [_intruder(et, -2500, 0, 100, 45, 0)], length_m=6000, duration_s=500),
    "level_above": lambda et: base("cv_above", [_intruder(et, 4000, 0, 160, -40, 0)], length_m=6000, duration_s=500),
}


def _fly(scenario: dict, cfg: CompanionConfig):  # noqa: ANN202
    return run_scenario(scenario_from_dict(scenario), cfg, strategy="optimal", record_truth=False,
                        truth_vertical_gates_m=(WELL_CLEAR_V_M,))


def _gated_h_m(res) -> float:  # noqa: ANN001
    """Smallest true horizontal distance while within 76.2 m vertically (inf: never)."""
    v = res.summary["gated_closest_approach"][0]["horizontal_m"]["%d" % TID]
    return float("inf") if v is None else float(v)


def _decisions(res) -> list:  # noqa: ANN001
    return [(t, d.action, d.plan) for t, d in res.decisions] + [res.summary["min_distance_m"]]


@pytest.mark.slow
@pytest.mark.parametrize("geometry", sorted(GEOMETRIES))
def test_a_crewed_intruder_is_kept_well_clear(geometry: str) -> None:
    sc = GEOMETRIES[geometry]
    off = _fly(sc(LIGHT), OFF)
    assert _gated_h_m(off) < WELL_CLEAR_H_M  # without the crewed volume, inside the well clear
    res = _fly(sc(LIGHT), ON)
    s = res.summary
    assert _gated_h_m(res) >= WELL_CLEAR_H_M, f"{_gated_h_m(res):.1f} m horizontally within {WELL_CLEAR_V_M} m vertically"
    assert s["min_distance_m"] >= OFF.safety.radius_m  # and out of the main sphere: the union
    assert s["completed"]
    avoids = sum(1 for _, d in res.decisions if d.action == "avoid")
    restores = sum(1 for _, d in res.decisions if d.action == "restore")
    assert (avoids, restores) == (1, 1), (avoids, restores)  # one avoid, one restore
    # a drone in the same place: exactly the decisions made without the crewed volume
    assert _decisions(_fly(sc(UAV), ON)) == _decisions(_fly(sc(UAV), OFF))


# ------------------------------------------------------------------------------ evaluation
def _summary(ca: dict[str, tuple[float, float, float]], gated: dict[float, dict[str, float | None]]) -> dict:
    return {"min_distance_m": min(c[0] for c in ca.values()), "strategy": "optimal", "completed": True,
            "sim_time_s": 1.0, "path_length_m": 1.0, "nominal_path_length_m": 1.0, "max_path_deviation_m": 0.0,
            "closest_approach": {k: {"distance_m": d, "horizontal_m": h, "vertical_m": v} for k, (d, h, v) in ca.items()},
            "gated_closest_approach": [{"vertical_gate_m": g, "horizontal_m": hm} for g, hm in gated.items()]}


def test_a_crewed_intruder_is_judged_by_the_union_with_the_well_clear_volume_and_a_drone_by_rs() -> None:
    from types import SimpleNamespace

    from companion.sim.eval.runner import NMAC_V_M, crewed_track_ids, outcome

    def out(ca, gated, crewed):  # noqa: ANN001, ANN202
        return outcome(SimpleNamespace(summary=_summary(ca, gated), events=[]), ON, frozenset(crewed))["los"]

    # 400 m horizontally at our level: inside the well clear, outside the 150 m sphere
    ca = {"1": (400.0, 400.0, 0.0)}
    gated = {NMAC_V_M: {"1": 400.0}, WELL_CLEAR_V_M: {"1": 400.0}}
    assert out(ca, gated, {"1"}) and not out(ca, gated, set())
    # 100 m above at 100 m horizontally: outside the cylinder's half-height, inside the 150 m
    # sphere: a loss for both (a crewed intruder is kept out of the union)
    ca = {"1": (141.4, 100.0, 100.0)}
    gated = {NMAC_V_M: {"1": None}, WELL_CLEAR_V_M: {"1": None}}
    assert out(ca, gated, {"1"}) and out(ca, gated, set())
    # 100 m above at 200 m horizontally: outside both
    ca = {"1": (223.6, 200.0, 100.0)}
    assert not out(ca, gated, {"1"}) and not out(ca, gated, set())
    # two intruders: a drone inside RS is a loss whichever the crewed one does
    ca = {"1": (700.0, 700.0, 0.0), "2": (120.0, 120.0, 0.0)}
    gated = {NMAC_V_M: {"1": 700.0, "2": 120.0}, WELL_CLEAR_V_M: {"1": 700.0, "2": 120.0}}
    assert out(ca, gated, {"1"}) and not out({"1": ca["1"]}, gated, {"1"})
    # who is crewed in a scenario: ADS-B of a crewed type, only with the crewed volume on
    sc = scenario_from_dict(base("ids", [_intruder(LIGHT, 4000, 0, 100, -40, 0),
                                         {**_intruder(UAV, 4000, 500, 100, -40, 0), "id": 0xA00002}]))
    assert crewed_track_ids(sc, ON) == {"%d" % TID}
    assert crewed_track_ids(sc, OFF) == frozenset()
