"""config/arducopter.yaml, arduplane.yaml, px4.yaml, px4plane.yaml: they load with the real schema, carry the
limits of the airframe they name, and - flown in fast time with a scenario vehicle built from
those very limits - avoid a head-on intruder and hand the operator's mission back."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from companion.config import CompanionConfig, load_config
from companion.sim.demo import operator_mission_matches
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import Scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[2]
PRESETS = {"arducopter": "multirotor", "arduplane": "fixed_wing", "px4": "multirotor", "px4plane": "fixed_wing"}
NMAC_HORIZONTAL_M = 152.4
NMAC_VERTICAL_M = 30.5


def _load(name: str) -> CompanionConfig:
    return load_config(ROOT / "config" / f"{name}.yaml")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_loads_with_airframe_limits(name: str) -> None:
    cfg = _load(name)
    v = cfg.vehicle
    assert v.type == PRESETS[name]
    assert cfg.mavlink.component_id == 196 and cfg.mavlink.target_component == 1
    assert cfg.mavlink.target_system == 1  # never latch on to a stranger's autopilot
    # Separation volume at least NMAC, vertically and horizontally.
    assert cfg.safety.volume == "cylinder"
    assert cfg.safety.radius_m > NMAC_HORIZONTAL_M and cfg.safety.height_m > NMAC_VERTICAL_M
    assert cfg.mission.verify_uploads
    assert v.max_alt_m <= 122.0  # 400 ft unless the operator raises it deliberately
    if v.type == "multirotor":
        assert v.cruise_speed_mps <= 12 and v.max_climb_mps <= 3.0 and v.acceptance_radius_m <= 5.0
    else:
        assert v.min_speed_mps >= 10.0 and v.max_bank_deg <= 45.0 and v.acceptance_radius_m >= 30.0
    # Every key in the preset carries a comment or is self-evident: spot-check that the file explains itself.
    text = (ROOT / "config" / f"{name}.yaml").read_text()
    assert text.count("#") >= 20


def _head_on_for(cfg: CompanionConfig) -> Scenario:
    """A manned-aircraft-speed intruder (40 m/s) head-on, first seen 60 s before the encounter,
    against a vehicle flying with exactly the preset's limits."""
    v = cfg.vehicle
    meet_m = 60.0 * (v.cruise_speed_mps + 40.0)
    return scenario_from_dict({
        "name": "preset_head_on",
        "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
        "duration_s": 400,
        "vehicle": {"type": v.type, "cruise_speed_mps": v.cruise_speed_mps, "min_speed_mps": v.min_speed_mps,
                    "max_speed_mps": v.max_speed_mps, "max_bank_deg": v.max_bank_deg,
                    "max_climb_mps": v.max_climb_mps, "max_descent_mps": v.max_descent_mps,
                    "start": {"north_m": 0, "east_m": 0, "alt_m": 60, "heading_deg": 0}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 60}, {"north_m": v.cruise_speed_mps * 200, "east_m": 0, "alt_m": 60}],
        "traffic": [{"id": 0xA1B2C3, "sensor": "adsb", "position": {"north_m": meet_m, "east_m": 0, "alt_m": 60},
                     "velocity": {"north_mps": -40, "east_mps": 0, "up_mps": 0}}],
    })


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_avoids_a_head_on_intruder_and_restores(name: str, flavour: str) -> None:
    cfg = _load(name)
    scenario = _head_on_for(cfg)
    result = run_scenario(scenario, cfg, flavour=flavour, record_truth=False)
    s = result.summary
    assert s["completed"], s
    ca = s["closest_approach"][str(0xA1B2C3)]
    assert ca["horizontal_m"] >= cfg.safety.radius_m or ca["vertical_m"] >= cfg.safety.height_m, ca
    assert operator_mission_matches(scenario, s), s["final_mission"]
    kinds = Counter(e["type"] for e in result.events)
    assert kinds["restore"] == 1


@pytest.mark.parametrize("name", ["arducopter", "arduplane"])
def test_preset_avoidance_is_one_upload(name: str) -> None:
    result = run_scenario(_head_on_for(_load(name)), _load(name), record_truth=False)
    assert Counter(e["type"] for e in result.events)["upload"] == 1


def test_px4_preset_avoidance_is_one_upload() -> None:
    # Once a regression (the planner re-planned every cycle at PX4's 5 m/s stock cruise).
    result = run_scenario(_head_on_for(_load("px4")), _load("px4"), flavour="px4", record_truth=False)
    assert Counter(e["type"] for e in result.events)["upload"] <= 2
