"""The closed-form unequipped run (companion.sim.eval.unequipped) against the simulated one.

The closed form replaces the 50 Hz loop for the ``none`` arm of every campaign and evaluation,
so the figures the risk ratio rests on come from it: these tests hold it to the simulated run
on encounters of every variant (flags identical, separations to the millimetre the summary
rounds to), including the ones whose unequipped run penetrates the NMAC volume and the safety
volume, and check that anything outside its model is simulated instead. ``python -m
bench.unequipped`` makes the same comparison on 1,000 encounters per variant.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.config import CompanionConfig
from companion.sim.eval.encounters import encounter_scenario, sample_encounter
from companion.sim.eval.runner import fly, run_encounter
from companion.sim.eval.unequipped import closed_form_reason, fly_unequipped
from sim_vehicle.scenario import scenario_from_dict
from sim_vehicle.traffic import TrafficModel

CFG = CompanionConfig()
FLAGS = ("nmac", "los", "completed", "manoeuvres", "alerts", "flicker", "reversals", "uploads", "restores", "strategy")
FIGURES = ("min_distance_m", "min_h_m", "min_v_m", "path_length_m", "nominal_path_length_m", "sim_time_s", "max_dev_m")


def _both(sc):  # noqa: ANN001, ANN202
    return fly(sc, CFG, "none", unequipped="simulated"), fly(sc, CFG, "none", unequipped="closed-form")


def _assert_same(sim: dict, closed: dict, what: str) -> None:
    for f in FLAGS:
        assert sim[f] == closed[f], f"{what}: {f} {sim[f]} (simulated) != {closed[f]} (closed form)"
    for f in FIGURES:
        assert closed[f] == pytest.approx(sim[f], abs=2e-3), f"{what}: {f}"


def _close_calls(variant: str, want: int, limit: int = 400) -> list[int]:
    """Indices of encounters whose unequipped CPA (as sampled) is within the NMAC volume."""
    out = []
    for i in range(limit):
        e = sample_encounter(i, 1, variant)
        if abs(e.hmd_m) < 152.4 and abs(e.vmd_m) < 30.5:
            out.append(i)
            if len(out) == want:
                break
    return out


@pytest.mark.parametrize("variant", ["straight", "manoeuvring", "degraded"])
def test_closed_form_matches_the_simulated_unequipped_run(variant: str) -> None:
    indices = list(range(4)) + _close_calls(variant, 2)
    nmac = 0
    for i in indices:
        sc = encounter_scenario(sample_encounter(i, 1, variant))
        assert closed_form_reason(sc, CFG) is None
        sim, closed = _both(sc)
        _assert_same(sim, closed, f"{variant} encounter {i}")
        nmac += sim["nmac"]
    if variant != "manoeuvring":  # a manoeuvre may move the sampled CPA out of the volume
        assert nmac >= 2, "the set must include unequipped NMACs, or the flags are not exercised"


def test_positions_over_matches_positions_all_through_manoeuvres() -> None:
    enc = next(sample_encounter(i, 1, "manoeuvring") for i in range(50)
               if len(sample_encounter(i, 1, "manoeuvring").manoeuvres) == 2)
    model = TrafficModel(encounter_scenario(enc))
    times = np.linspace(0.0, 2.0 * enc.t_cpa_s, 997)
    many = model.positions_over(times)
    for k in range(0, len(times), 37):
        np.testing.assert_allclose(many[k], model.positions_all(float(times[k])), rtol=0, atol=1e-9)


def _straight_scenario(**changes) -> object:  # noqa: ANN003
    base = encounter_scenario(sample_encounter(0, 1, "straight"))
    return dataclasses.replace(base, **changes) if changes else base


def test_other_scenarios_are_named_and_simulated_instead() -> None:
    sc = scenario_from_dict({
        "name": "dogleg", "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
        "duration_s": 300.0,
        "vehicle": {"type": "fixed_wing", "start": {"north_m": 0, "east_m": 0, "alt_m": 100, "heading_deg": 0}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 800, "east_m": 0, "alt_m": 100},
                    {"north_m": 800, "east_m": 900, "alt_m": 100}],
        "traffic": [{"id": 7, "sensor": "adsb", "position": {"north_m": 800, "east_m": 1500, "alt_m": 100},
                     "velocity": {"north_mps": 0, "east_mps": -15, "up_mps": 0}}],
    }, source="dogleg")
    reason = closed_form_reason(sc, CFG)
    assert reason is not None and "3 mission points" in reason
    with pytest.raises(ValueError, match="dogleg.*3 mission points"):
        fly_unequipped(sc, CFG)
    sim, auto = _both(sc)  # the default falls back to the loop: same outcome
    assert sim == auto
    slow_cycle = dataclasses.replace(CFG, planner=dataclasses.replace(CFG.planner, cycle_hz=3.0))
    assert "whole number of sim steps" in str(closed_form_reason(_straight_scenario(), slow_cycle))
    veh = _straight_scenario().vehicle
    assert "multirotor" in str(closed_form_reason(_straight_scenario(vehicle=dataclasses.replace(veh, type="multirotor")), CFG))


def test_run_encounter_rejects_an_unknown_engine() -> None:
    with pytest.raises(ValueError, match="unequipped must be one of closed-form, simulated"):
        run_encounter(0, strategies=("none",), unequipped="batch")  # type: ignore[arg-type]
