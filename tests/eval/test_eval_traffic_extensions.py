"""Scenario extensions for the evaluation: intruder manoeuvres, report latency, gated truth."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from companion.config import ConfigError
from sim_vehicle.scenario import scenario_from_dict
from sim_vehicle.traffic import TrafficModel
from sim_vehicle.vehicle_sim import VehicleSim

BASE = {
    "name": "ext",
    "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
    "duration_s": 200,
    "vehicle": {"start": {"north_m": 0, "east_m": 0, "alt_m": 100, "heading_deg": 0}},
    "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 4000, "east_m": 0, "alt_m": 100}],
    "traffic": [],
}


def _sc(traffic, **kw):
    d = copy.deepcopy(BASE)
    d["traffic"] = traffic
    d.update(kw)
    return scenario_from_dict(d, source="ext.yaml")


def test_a_turn_flies_an_exact_arc_and_keeps_the_new_course():
    # 20 m/s north, then a right turn at 3 deg/s for 30 s: 90 degrees, radius v / omega.
    sc = _sc([{"id": 1, "sensor": "adsb", "position": {"north_m": 0, "east_m": 0, "alt_m": 100},
               "velocity": {"north_mps": 20}, "manoeuvres": [{"t_s": 10, "duration_s": 30, "turn_rate_dps": 3}]}])
    m = TrafficModel(sc)
    r = 20 / math.radians(3)
    _, pos, vel = m.truth(40.0)
    assert pos[0] == pytest.approx([200 + r, r, -100], abs=1e-6)
    assert vel[0] == pytest.approx([0, 20, 0], abs=1e-9)
    _, pos, vel = m.truth(50.0)  # straight east after the turn
    assert pos[0] == pytest.approx([200 + r, r + 200, -100], abs=1e-6)
    # halfway through the turn the course is 45 degrees and the speed unchanged
    _, _, vel = m.truth(25.0)
    assert math.degrees(math.atan2(vel[0, 1], vel[0, 0])) == pytest.approx(45.0)
    assert np.hypot(vel[0, 0], vel[0, 1]) == pytest.approx(20.0)


def test_a_climb_holds_its_rate_then_the_previous_vertical_rate_returns():
    sc = _sc([{"id": 2, "sensor": "adsb", "position": {"north_m": 0, "east_m": 0, "alt_m": 100},
               "velocity": {"east_mps": 10, "up_mps": -1},
               "manoeuvres": [{"t_s": 5, "duration_s": 10, "climb_mps": 3}]}])
    m = TrafficModel(sc)
    _, pos, vel = m.truth(15.0)
    assert -pos[0, 2] == pytest.approx(100 - 5 + 30)
    assert -m.truth(14.0)[2][0, 2] == pytest.approx(3.0)
    _, pos, vel = m.truth(25.0)
    assert -pos[0, 2] == pytest.approx(125 - 10) and -vel[0, 2] == pytest.approx(-1.0)
    assert pos[0, 1] == pytest.approx(250.0)


def test_adsb_reports_carry_the_manoeuvring_velocity():
    sc = _sc([{"id": 3, "sensor": "adsb", "position": {"north_m": 0, "east_m": 0, "alt_m": 100},
               "velocity": {"north_mps": 20}, "manoeuvres": [{"t_s": 0, "duration_s": 30, "turn_rate_dps": -3}]}])
    reps = TrafficModel(sc).reports(29.5, 30.5, np.zeros(3))
    assert len(reps) == 1 and reps[0].t_s == pytest.approx(30.0)
    assert (reps[0].v_north_mps, reps[0].v_east_mps) == pytest.approx((0.0, -20.0), abs=1e-9)


def test_latency_delivers_stale_positions_stamped_on_arrival():
    traffic = [{"id": 4, "sensor": "adsb", "position": {"north_m": 1000, "east_m": 0, "alt_m": 100},
                "velocity": {"north_mps": -30}}]
    fresh = TrafficModel(_sc(traffic)).reports(9.5, 10.5, np.zeros(3))
    late = TrafficModel(_sc(traffic, surveillance={"latency_s": 1.5})).reports(9.5, 10.5, np.zeros(3))
    assert [r.t_s for r in late] == [r.t_s for r in fresh] == [10.0]
    assert fresh[0].north_m == pytest.approx(1000 - 300)
    assert late[0].north_m == pytest.approx(1000 - 30 * 8.5)
    # nothing is delivered before the first measurement plus the latency
    assert TrafficModel(_sc(traffic, surveillance={"latency_s": 1.5})).reports(-0.01, 1.2, np.zeros(3)) == []


@pytest.mark.parametrize(
    ("manoeuvres", "velocity", "key"),
    [
        ([{"t_s": 10, "duration_s": 20, "turn_rate_dps": 2}, {"t_s": 25, "duration_s": 5, "climb_mps": 1}],
         {"north_mps": 10}, "traffic[0].manoeuvres[1].t_s"),
        ([{"t_s": 10, "duration_s": 0, "turn_rate_dps": 2}], {"north_mps": 10}, "traffic[0].manoeuvres[0].duration_s"),
        ([{"t_s": 10, "duration_s": 5}], {"north_mps": 10}, "traffic[0].manoeuvres[0].turn_rate_dps"),
        ([{"t_s": 10, "duration_s": 5, "turn_rate_dps": 2}], None, "traffic[0].manoeuvres"),
    ],
)
def test_bad_manoeuvres_are_one_line_errors_naming_the_key(manoeuvres, velocity, key):
    t = {"id": 5, "sensor": "adsb", "position": {"north_m": 0, "east_m": 0, "alt_m": 100}, "manoeuvres": manoeuvres}
    if velocity:
        t["velocity"] = velocity
    with pytest.raises(ConfigError) as ei:
        _sc([t])
    assert str(ei.value).startswith(f"ext.yaml: {key}:") and "\n" not in str(ei.value)


def test_negative_latency_is_rejected_by_name():
    with pytest.raises(ConfigError, match=r"ext.yaml: surveillance.latency_s: must be >= 0"):
        _sc([], surveillance={"latency_s": -1})


def test_gated_closest_approach_tells_a_cylinder_penetration_from_a_3d_distance():
    # Ownship flies north at 100 m; A passes 100 m overhead (3-D 100 m, never within 30.5 m
    # vertically), B passes 120 m to the side 20 m above (inside an NMAC cylinder).
    traffic = [
        {"id": 10, "sensor": "radar", "position": {"north_m": 1000, "east_m": 0, "alt_m": 200}},
        {"id": 11, "sensor": "radar", "position": {"north_m": 1500, "east_m": 120, "alt_m": 120}},
    ]
    sim = VehicleSim(_sc(traffic), keep_truth_rows=False, truth_vertical_gates_m=(30.5,))
    sim.step(100.0)
    s = sim.summary()
    assert s["closest_approach"]["10"]["distance_m"] == pytest.approx(100.0, abs=0.5)
    (gate,) = s["gated_closest_approach"]
    assert gate["vertical_gate_m"] == 30.5
    assert gate["horizontal_m"]["10"] is None
    assert gate["horizontal_m"]["11"] == pytest.approx(120.0, abs=0.5)
    assert "gated_closest_approach" not in VehicleSim(_sc(traffic), keep_truth_rows=False).summary()
