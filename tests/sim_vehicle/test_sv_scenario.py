"""Scenario schema: the shipped scenarios load and genuinely conflict; bad input is named."""

from __future__ import annotations

import pytest
import yaml

from companion.config import ConfigError
from sim_vehicle.scenario import load_scenario, scenario_from_dict
from sim_vehicle.vehicle_sim import VehicleSim
from sv_helpers import SCENARIOS, scenario_dict

SHIPPED = ["head_on", "crossing_right", "overtaking", "climbing_intruder", "stationary_obstacle",
           "obstacle_field", "popup", "multi_threat", "demo"]


def test_all_required_scenarios_are_shipped():
    names = {p.stem for p in SCENARIOS.glob("*.yaml")}
    assert set(SHIPPED) <= names


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_conflicts_without_avoidance(name):
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    assert sc.name == name
    sim = VehicleSim(sc, keep_truth_rows=False)
    while not sim.finished(5.0):
        sim.step(1.0)
    s = sim.summary()
    assert s["completed"], "the unobstructed mission must be flyable within duration_s"
    assert s["min_distance_m"] < 75.0  # well inside RS = 150 m
    assert set(s["closest_approach"]) == {str(t.id) for t in sc.traffic}


def test_demo_has_every_kind_of_threat_and_lasts_four_to_five_minutes():
    sc = load_scenario(SCENARIOS / "demo.yaml")
    kinds = {("popup" if t.appear_s > 0 else "obstacle" if t.stationary else "moving", t.sensor) for t in sc.traffic}
    assert ("popup", "radar") in kinds and ("obstacle", "radar") in kinds and ("moving", "adsb") in kinds
    assert sum(t.stationary for t in sc.traffic) >= 3
    sim = VehicleSim(sc, keep_truth_rows=False)
    while not sim.finished(0.0):
        sim.step(1.0)
    assert 240 <= sim.completed_t_s <= 300
    ca = sim.summary()["closest_approach"]
    assert sum(v["distance_m"] < 75 for v in ca.values()) >= 5


def test_hex_icao_addresses_parse(tmp_path):
    p = tmp_path / "hex.yaml"
    d = scenario_dict(traffic=[{"id": 1, "sensor": "adsb", "position": {"north_m": 1, "east_m": 2, "alt_m": 3}}])
    text = yaml.safe_dump(d).replace("id: 1", "id: 0xA1B2C3")
    p.write_text(text)
    assert load_scenario(p).traffic[0].id == 0xA1B2C3


@pytest.mark.parametrize(
    "mutate,key,reason",
    [
        (lambda d: d["traffic"].append({"id": 5, "sensor": "radar", "position": {"north_m": 0, "east_m": 0, "alt_m": 0},
                                        "velocity": {"north_mps": "fast"}}), "traffic[1].velocity.north_mps", "must be a number"),
        (lambda d: d.update(surprise=1), "surprise", "unknown key"),
        (lambda d: d.update(mission=[]), "mission", "at least one waypoint"),
        (lambda d: d.pop("mission"), "mission", "required key missing"),
        (lambda d: d["traffic"].append({"id": 9, "sensor": "lidar", "position": {"north_m": 0, "east_m": 0, "alt_m": 0}}),
         "traffic[1].sensor", "must be one of"),
        (lambda d: d["traffic"].append({"id": 2**24, "sensor": "adsb", "position": {"north_m": 0, "east_m": 0, "alt_m": 0}}),
         "traffic[1].id", "ICAO"),
        (lambda d: d["traffic"].append({"id": 7, "sensor": "radar", "position": {"north_m": 0, "east_m": 0, "alt_m": 0}}),
         "traffic[1].id", "duplicate id 7"),
        (lambda d: d["vehicle"].update(max_bank_deg=95), "vehicle.max_bank_deg", "(0, 90)"),
        (lambda d: d["vehicle"].update(cruise_speed_mps=40), "vehicle.cruise_speed_mps", "must lie in"),
        (lambda d: d.update(surveillance={"dropout_prob": 1.5}), "surveillance.dropout_prob", "[0, 1)"),
        (lambda d: d["origin"].update(lat_deg=95), "origin", "latitude"),
        (lambda d: d["traffic"][0].update(callsign="WAYTOOLONGCALL"), "traffic[0].callsign", "at most 8"),
    ],
)
def test_invalid_scenarios_name_the_file_key_and_reason(tmp_path, mutate, key, reason):
    d = scenario_dict(traffic=[{"id": 7, "sensor": "radar", "position": {"north_m": 0, "east_m": 0, "alt_m": 0}}])
    mutate(d)
    p = tmp_path / "bad_case.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert msg.startswith(f"bad_case.yaml: {key}: "), msg
    assert reason in msg
    assert "\n" not in msg


def test_yaml_syntax_and_missing_file_errors_name_the_file(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="broken.yaml.*invalid YAML"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="nope.yaml.*cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_dict_source_is_named():
    with pytest.raises(ConfigError, match=r"^<dict>: duration_s: must be > 0"):
        scenario_from_dict(scenario_dict(duration_s=-1))
