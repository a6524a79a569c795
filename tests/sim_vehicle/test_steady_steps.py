"""Steady flight advanced in batches (``VehicleSim._steady_steps``, ``TruthRecorder.record_steps``).

The batch path must be invisible: every flight here is flown twice, with it and with every 50 Hz
step integrated one at a time (``fast_forward=False``), and the two must agree in every field of
the summary, every truth row and every event, bit for bit (the figures are compared as the
floats they are, not to a tolerance). It must also fire where it is meant to (the encounter
sets' due-north leg) and stay out of the way where its premise fails (a diagonal leg, whose
cross-track error rounds differently from step to step).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.config import CompanionConfig
from companion.sim.eval.encounters import encounter_scenario, sample_encounter
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import load_scenario, scenario_from_dict
from sim_vehicle.truth import TruthRecorder
from sim_vehicle.vehicle_sim import VehicleSim

SCENARIOS = Path(__file__).resolve().parents[2] / "config" / "scenarios"
CFG = CompanionConfig()
ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}


def _assert_same_flight(sc, strategy: str) -> None:  # noqa: ANN001
    a = run_scenario(sc, CFG, strategy, truth_vertical_gates_m=(30.5, 150.0))
    b = run_scenario(sc, CFG, strategy, truth_vertical_gates_m=(30.5, 150.0), fast_forward=False)
    assert a.summary == b.summary, sc.name
    assert a.truth_rows == b.truth_rows, sc.name
    assert a.events == b.events, sc.name


@pytest.mark.parametrize("variant, index", [("straight", 3), ("straight", 8), ("manoeuvring", 2), ("degraded", 5)])
def test_encounters_fly_the_same_with_and_without_the_batches(variant: str, index: int) -> None:
    sc = encounter_scenario(sample_encounter(index, 7, variant))
    for strategy in ("optimal", "none"):
        _assert_same_flight(sc, strategy)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.yaml")))
def test_bundled_scenarios_fly_the_same_with_and_without_the_batches(name: str) -> None:
    _assert_same_flight(load_scenario(SCENARIOS / name), "optimal")


def _leg_scenario(east_end_m: float, traffic: list[dict]) -> object:
    return scenario_from_dict({
        "name": "steady", "origin": ORIGIN, "duration_s": 120,
        "vehicle": {"cruise_speed_mps": 20, "start": {"north_m": 0, "east_m": 0, "alt_m": 100}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 2000, "east_m": east_end_m, "alt_m": 100}],
        "traffic": traffic,
    })


# one target present throughout, one that pops up and vanishes mid-batch (0.5 s cycles of 25
# steps: 30.01 s and 60.03 s fall inside one), one that turns and climbs on a schedule
TRAFFIC = [
    {"id": 1, "sensor": "adsb", "position": {"north_m": 1500, "east_m": 300, "alt_m": 100},
     "velocity": {"north_mps": -20, "east_mps": 0, "up_mps": 0}},
    {"id": 2, "sensor": "radar", "position": {"north_m": 900, "east_m": -200, "alt_m": 120},
     "velocity": {"north_mps": 0, "east_mps": 3, "up_mps": 0}, "appear_s": 30.01, "disappear_s": 60.03},
    {"id": 3, "sensor": "adsb", "position": {"north_m": 2500, "east_m": -400, "alt_m": 80},
     "velocity": {"north_mps": -15, "east_mps": 5, "up_mps": 0},
     "manoeuvres": [{"t_s": 20, "turn_rate_dps": 3, "duration_s": 15, "climb_mps": 2}]},
]


def _fly(sc, fast_forward: bool) -> VehicleSim:  # noqa: ANN001
    sim = VehicleSim(sc, truth_vertical_gates_m=(30.5,), fast_forward=fast_forward)
    while not sim.completed and sim.t_s < sc.duration_s:
        sim.step(0.5)
    return sim


def test_the_due_north_leg_is_batched_and_truth_is_the_same() -> None:
    sc = _leg_scenario(0.0, TRAFFIC)
    fast, slow = _fly(sc, True), _fly(sc, False)
    assert fast.summary() == slow.summary()
    assert fast.truth.rows == slow.truth.rows
    assert fast.state == slow.state
    # the leg is flown in batches but for the step that reaches its end (and what follows it)
    assert fast.steady_steps > 0.9 * round(fast.t_s / 0.02), fast.steady_steps
    assert slow.steady_steps == 0
    # the pop-up was seen only while it existed, and its closest approach counted
    assert set(fast.summary()["closest_approach"]) == {"1", "2", "3"}


def test_a_diagonal_leg_is_integrated_step_by_step() -> None:
    """Off a grid axis the cross-track error of a straight flight is not the same number from
    step to step (rounding), so guidance's command is not provably constant: no batches."""
    sim = _fly(_leg_scenario(700.0, TRAFFIC[:1]), True)
    assert sim.completed and sim.steady_steps == 0


def test_record_steps_is_record_step_by_step() -> None:
    """The recorder fed a batch keeps exactly what it keeps fed the same steps one by one: the
    minima (first one wins), the gated minima, the path length and the rows, across its block
    boundaries and with targets absent at some steps."""
    rng = np.random.default_rng(5)
    sc = _leg_scenario(0.0, TRAFFIC)
    k, n = 300, 3
    t = np.add.accumulate(np.full(k, 0.02))
    north = np.add.accumulate(np.full(k, 0.4))
    east = np.zeros(k)
    pos = rng.uniform(-300.0, 300.0, (k, n, 3)) + np.array([100.0, 0.0, -100.0])
    present = rng.random((k, n)) < 0.7
    present[40:60] = False  # steps with no target at all
    ids = np.array([1, 2, 3], np.int64)
    one = TruthRecorder(sc, vertical_gates_m=(30.5,))
    batch = TruthRecorder(sc, vertical_gates_m=(30.5,))
    from sim_vehicle.dynamics import VehicleState

    for j in range(k):
        st = VehicleState(t_s=float(t[j]), north_m=float(north[j]), east_m=0.0, alt_m=100.0, heading_rad=0.0,
                          speed_mps=20.0)
        m = present[j]
        one.record(st, 1, ids[m], pos[j][m])
    batch.record_steps(t[:170], north[:170], east[:170], 100.0, 20.0, 0.0, 1, ids, pos[:170], present[:170])
    batch.record_steps(t[170:], north[170:], east[170:], 100.0, 20.0, 0.0, 1, ids, pos[170:], present[170:])
    kw = {"completed": True, "mission_uploads": 0, "final_mission": []}
    assert batch.summary(**kw) == one.summary(**kw)
    assert batch.rows == one.rows
