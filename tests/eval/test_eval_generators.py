"""Encounter and arena generators: seeded by index, the stated geometry, the stated placement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import CompanionConfig, ConfigError
from companion.sim.eval.arena import arena_from_dict, arena_scenario, load_arena
from companion.sim.eval.encounters import (
    MIN_REL_SPEED_MPS,
    MIN_START_RANGE_M,
    OWN_ALT_M,
    OWN_SPEED_MPS,
    encounter_scenario,
    sample_encounter,
)
from companion.sim.eval.runner import fly


def test_encounters_depend_on_the_index_alone():
    forward = [sample_encounter(i, 7, "degraded") for i in range(30)]
    backward = [sample_encounter(i, 7, "degraded") for i in reversed(range(30))][::-1]
    assert forward == backward
    assert sample_encounter(3, 7) != sample_encounter(3, 8)
    assert sample_encounter(3, 7, "straight").hmd_m != sample_encounter(3, 7, "manoeuvring").hmd_m
    with pytest.raises(ValueError, match="unknown encounter variant 'curvy'"):
        sample_encounter(0, 1, "curvy")


@pytest.mark.parametrize("index", range(12))
def test_back_projection_puts_the_intruder_at_the_sampled_miss_at_t_cpa(index):
    e = sample_encounter(index, 3)
    t = e.t_cpa_s
    intr = np.array(e.start_ned) + np.array(e.velocity_ned) * t
    own = np.array([OWN_SPEED_MPS * t, 0.0, -OWN_ALT_M])
    rel = intr - own
    vrel = np.array(e.velocity_ned[:2]) - np.array([OWN_SPEED_MPS, 0.0])
    assert math.hypot(rel[0], rel[1]) == pytest.approx(abs(e.hmd_m), abs=1e-6)
    assert -rel[2] == pytest.approx(e.vmd_m, abs=1e-6)
    assert abs(float(np.dot(rel[:2], vrel))) < 1e-6 * max(1.0, np.linalg.norm(vrel) * abs(e.hmd_m))  # a horizontal CPA


def test_unequipped_flight_reproduces_the_sampled_horizontal_miss():
    for i in range(3):
        e = sample_encounter(i, 11)
        o = fly(encounter_scenario(e), CompanionConfig(), "none")
        assert o["completed"] and o["manoeuvres"] == 0
        # The 3-D closest approach of straight flight is no farther than the sampled miss
        # vector and no nearer than its horizontal part (both fly straight at constant speed).
        assert abs(e.hmd_m) - 1.0 <= o["min_distance_m"] <= math.hypot(e.hmd_m, e.vmd_m) + 1.0


def test_sampled_distributions_match_the_stated_ones():
    es = [sample_encounter(i, 5) for i in range(3000)]
    hmd = np.abs([e.hmd_m for e in es])
    vmd = np.array([e.vmd_m for e in es])
    assert hmd.min() >= 0 and hmd.max() <= 600 and abs(np.mean(hmd) - 300) < 15
    assert vmd.min() >= -90 and vmd.max() <= 90 and abs(np.mean(vmd)) < 5
    assert all(40 <= e.t_cpa_s <= 70 for e in es)
    assert 0.45 < np.mean([e.intruder_vz_mps == 0 for e in es]) < 0.55
    for e in es[:500]:
        vrel = np.array(e.velocity_ned[:2]) - np.array([OWN_SPEED_MPS, 0.0])
        assert np.linalg.norm(vrel) >= MIN_REL_SPEED_MPS - 1e-9
        start = np.array(e.start_ned) - np.array([0.0, 0.0, -OWN_ALT_M])
        assert np.linalg.norm(start) >= MIN_START_RANGE_M - 1e-9
    deg = [sample_encounter(i, 5, "degraded") for i in range(200)]
    assert all(1.0 <= e.latency_s <= 2.0 and e.dropout_prob == 0.2 for e in deg)
    man = [sample_encounter(i, 5, "manoeuvring") for i in range(200)]
    assert all(1 <= len(e.manoeuvres) <= 2 for e in man)
    for e in man:
        ends = [m.t_s + m.duration_s for m in e.manoeuvres]
        assert all(b.t_s >= a_end - 1e-9 for a_end, b in zip(ends, e.manoeuvres[1:]))


def test_the_well_clear_set_is_sampled_around_the_crewed_volume():
    es = [sample_encounter(i, 5, "well_clear") for i in range(1500)]
    hmd = np.abs([e.hmd_m for e in es])
    vmd = np.array([e.vmd_m for e in es])
    # uniform before the start-range rejection, which favours the larger misses (a small miss
    # with a slow closure starts too near): mean about 1,320 m rather than 1,219 m
    assert hmd.max() <= 4 * 609.6 and 2 * 609.6 < np.mean(hmd) < 1400
    assert np.abs(vmd).max() <= 3 * 76.2 and abs(np.mean(vmd)) < 10
    assert all(60 <= e.t_cpa_s <= 100 and not e.manoeuvres and e.latency_s == 0 for e in es)
    for e in es[:300]:
        start = np.array(e.start_ned) - np.array([0.0, 0.0, -OWN_ALT_M])
        assert np.linalg.norm(start) >= 4 * 609.6 - 1e-9
    # its own stream: not the straight set's draws rescaled
    assert sample_encounter(0, 5, "well_clear").approach_deg != sample_encounter(0, 5).approach_deg


def test_arena_obstacles_lie_in_the_corridor_outside_the_keep_outs():
    arena = load_arena()
    sc = arena_scenario(arena, 200, 0, 0)
    st = arena.stationary
    goal = (arena.route[-1].north_m, arena.route[-1].east_m)
    assert len(sc.traffic) == 200
    for t in sc.traffic:
        p = t.position
        assert abs(p.east_m) <= st.corridor_half_width_m + 1e-6 and 0 <= p.north_m <= goal[0]
        assert math.hypot(p.north_m, p.east_m) >= st.keep_out_m
        assert math.hypot(p.north_m - goal[0], p.east_m - goal[1]) >= st.keep_out_m
        assert st.alt_min_m <= p.alt_m <= st.alt_max_m and t.stationary
    assert arena_scenario(arena, 200, 0, 0) == sc and arena_scenario(arena, 200, 0, 1) != sc
    assert sc.duration_s == pytest.approx(arena.time_limit_factor * arena.nominal_time_s)


def test_moving_arena_obstacles_cross_the_route_where_the_vehicle_would_be():
    arena = load_arena()
    mv = arena.moving
    sc = arena_scenario(arena, 0, 40, 2)
    for t in sc.traffic:
        v = t.velocity
        speed = math.hypot(v.north_mps, v.east_mps)
        assert mv.speed_min_mps <= speed <= mv.speed_max_mps and v.up_mps == 0
        # time at which it crosses the route (east = 0) and where along it
        t_x = -t.position.east_m / v.east_mps
        n_x = t.position.north_m + v.north_mps * t_x
        assert mv.crossing_time_min_frac * arena.nominal_time_s - 1e-6 <= t_x <= mv.crossing_time_max_frac * arena.nominal_time_s + 1e-6
        assert abs(n_x - arena.cruise_speed_mps * t_x) <= mv.crossing_offset_m + 1e-6
        angle = math.degrees(math.atan2(abs(v.east_mps), v.north_mps))
        assert mv.crossing_angle_min_deg - 1e-6 <= angle <= mv.crossing_angle_max_deg + 1e-6


def test_bad_arena_files_name_the_key():
    base = {"origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_amsl_m": 400.0},
            "route": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 1000, "east_m": 0, "alt_m": 100}]}
    with pytest.raises(ConfigError, match=r"^a.yaml: stationary.keep_out_m: must be >= 0"):
        arena_from_dict({**base, "stationary": {"keep_out_m": -1}}, "a.yaml")
    with pytest.raises(ConfigError, match=r"^a.yaml: vehicle.max_bank_deg: must be in \(0, 90\)"):
        arena_from_dict({**base, "vehicle": {"max_bank_deg": 95}}, "a.yaml")
    with pytest.raises(ConfigError, match=r"^a.yaml: route: must list at least two points"):
        arena_from_dict({**base, "route": base["route"][:1]}, "a.yaml")
    with pytest.raises(ConfigError, match=r"^a.yaml: bogus: unknown key"):
        arena_from_dict({**base, "bogus": 1}, "a.yaml")
    with pytest.raises(ConfigError, match=r"^a.yaml: surveillance.position_noise_m: must be >= 0, got -3"):
        arena_from_dict({**base, "surveillance": {"position_noise_m": -3}}, "a.yaml")
    with pytest.raises(ConfigError, match=r"^a.yaml: surveillance.altitude_noise_m: must be a finite number, got nan"):
        arena_from_dict({**base, "surveillance": {"altitude_noise_m": float("nan")}}, "a.yaml")
    with pytest.raises(ConfigError, match=r"^a.yaml: surveillance.radar_rate_hz: must be > 0, got 0"):
        arena_from_dict({**base, "surveillance": {"radar_rate_hz": 0}}, "a.yaml")


def test_arena_report_noise_reaches_the_scenario_and_the_table1_bench() -> None:
    import dataclasses

    from bench import table1 as t1_bench

    arena = load_arena()
    assert arena.surveillance.position_noise_m == 0.0 == arena.surveillance.altitude_noise_m  # the paper's ideal
    noisy = dataclasses.replace(arena, surveillance=dataclasses.replace(
        arena.surveillance, position_noise_m=3.0, altitude_noise_m=2.0))
    sv = arena_scenario(noisy, 10, 0, 0).surveillance
    assert (sv.position_noise_m, sv.altitude_noise_m) == (3.0, 2.0)
    # the bench's override, and a bad one named
    res = t1_bench.run([(2, 0)], 1, strategies=("none",), workers=1, quiet=True, noise_m=4.0)
    assert res["noise_m"] == [4.0, 4.0] and res["rows"][0]["none"]["arenas"] == 1
    with pytest.raises(ValueError, match="--noise-m"):
        t1_bench.run([(2, 0)], 1, strategies=("none",), workers=1, quiet=True, noise_m=-1.0)
