"""Shared helpers for the sim_vehicle tests (a uniquely named module, not a conftest)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from sim_vehicle.scenario import Scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "config" / "scenarios"

BASE: dict[str, Any] = {
    "name": "unit",
    "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
    "duration_s": 400,
    "vehicle": {"start": {"north_m": 0, "east_m": 0, "alt_m": 100, "heading_deg": 0}},
    "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 4000, "east_m": 0, "alt_m": 100}],
    "traffic": [],
}


def scenario(**overrides: Any) -> Scenario:
    d = copy.deepcopy(BASE)
    d.update(copy.deepcopy(overrides))
    return scenario_from_dict(d)


def scenario_dict(**overrides: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    d.update(copy.deepcopy(overrides))
    return d
