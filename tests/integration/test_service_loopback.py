"""The companion service against the bundled SITL over real UDP on 127.0.0.1 (two processes).

Each run asserts what matters to a person flying: the sim's ground truth never has the
intruders inside the safety radius, the mission completes, and the vehicle ends with the
operator's original mission.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from companion.sim.demo import operator_mission_matches
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import load_scenario

from tests.fakes.sim_process import SCENARIOS, start_sim

RS_M = 150.0

GEOMETRIES = [
    "head_on.yaml",
    "crossing_right.yaml",
    "overtaking.yaml",
    "climbing_intruder.yaml",
    "stationary_obstacle.yaml",
    "popup.yaml",
    "demo.yaml",
]


@pytest.mark.parametrize("scenario", GEOMETRIES)
def test_separation_held_and_mission_restored(tmp_path: Path, scenario: str) -> None:
    run = start_sim(tmp_path, scenario)
    run.start_companion()
    summary = run.finish()
    events = run.events()
    assert summary["min_distance_m"] >= RS_M, (summary["closest_approach"], run.companion.output()[-3000:])
    assert summary["completed"], summary
    assert operator_mission_matches(load_scenario(SCENARIOS / scenario), summary), summary["final_mission"]
    kinds = [e["type"] for e in events]
    assert "manoeuvre" in kinds and "upload" in kinds and "restore" in kinds, kinds
    assert kinds.index("upload") < len(kinds) - 1 - kinds[::-1].index("restore")


def test_parity_with_fast_time_simulation(tmp_path: Path) -> None:
    """The same scenario flown in-process and over MAVLink chooses the same manoeuvre kinds.

    (Crossing from the right, not head-on: head-on is symmetric, so left and right are equally
    good there and the tie may fall either way on slightly different timing.)"""
    scenario = "crossing_right.yaml"
    fast = run_scenario(load_scenario(SCENARIOS / scenario), strategy="optimal", record_truth=False)
    fast_kinds = [e["manoeuvre"] for e in fast.events if e["type"] == "manoeuvre"]
    run = start_sim(tmp_path, scenario)
    run.start_companion()
    run.finish()
    wire_kinds = [e["manoeuvre"] for e in run.events() if e["type"] == "manoeuvre"]
    assert fast_kinds and wire_kinds
    assert wire_kinds[0] == fast_kinds[0]
    assert set(wire_kinds) == set(fast_kinds)


def test_px4_flavour(tmp_path: Path) -> None:
    run = start_sim(tmp_path, "head_on.yaml", flavour="px4")
    run.start_companion()
    summary = run.finish()
    assert summary["min_distance_m"] >= RS_M
    assert summary["completed"]
    assert operator_mission_matches(load_scenario(SCENARIOS / "head_on.yaml"), summary)


def test_sigkill_mid_avoidance_then_restart_restores(tmp_path: Path) -> None:
    run = start_sim(tmp_path, "head_on.yaml", speedup=10.0)
    comp = run.start_companion()
    run.wait_event("upload", timeout_s=60)
    comp.stop(signal.SIGKILL)
    assert run.state_path.exists()
    # The vehicle is left flying the avoidance mission; a new companion must put the
    # operator's mission back from the state file, then carry on protecting the flight.
    run.events_path.unlink()
    run.start_companion()
    restored = run.wait_event("restore", timeout_s=60)
    assert restored["items"] == 3
    summary = run.finish()
    assert summary["completed"]
    assert operator_mission_matches(load_scenario(SCENARIOS / "head_on.yaml"), summary)


def test_sigint_mid_avoidance_restores_before_exit(tmp_path: Path) -> None:
    run = start_sim(tmp_path, "head_on.yaml", speedup=5.0)
    comp = run.start_companion()
    run.wait_event("upload", timeout_s=60)
    rc = comp.stop(signal.SIGINT)
    assert rc == 0, comp.output()
    assert any(e["type"] == "restore" for e in run.events()), comp.output()
    run.companion = None
    run.sim.stop()
    run.sim.popen.wait(timeout=30)
    summary = run.finish()
    assert operator_mission_matches(load_scenario(SCENARIOS / "head_on.yaml"), summary)


def test_ground_station_mission_mid_avoidance_becomes_the_plan(tmp_path: Path) -> None:
    """An operator replacing the mission from a ground station while an avoidance is active:
    the companion adopts the new mission as the plan, keeps protecting the flight on it, and
    never "restores" the old one over it."""
    from companion.core.geo import GeoOrigin

    from tests.fakes.gcs import Gcs

    scenario = load_scenario(SCENARIOS / "head_on.yaml")
    origin = GeoOrigin(lat_deg=scenario.origin.lat_deg, lon_deg=scenario.origin.lon_deg,
                       alt_amsl_m=scenario.origin.alt_amsl_m)
    new_route = [(0.0, 0.0, 100.0), (2500.0, 0.0, 100.0), (2500.0, 1500.0, 100.0)]
    run = start_sim(tmp_path, "head_on.yaml", speedup=8.0)
    run.start_companion()
    run.wait_event("upload", timeout_s=60)
    gcs = Gcs(run.port)
    try:
        assert gcs.upload(origin, new_route) == 0  # MAV_MISSION_ACCEPTED
    finally:
        gcs.close()
    summary = run.finish()
    events = run.events()
    adopted = [e for e in events if e["type"] == "operator_mission"]
    assert len(adopted) >= 2 and adopted[-1]["items"] == 4, adopted
    final = [(m["lat_deg"], m["lon_deg"]) for m in summary["final_mission"]][1:]
    want = [local_to_geodetic_2(origin, n, e) for n, e, _ in new_route]
    assert len(final) == len(want)
    for (lat, lon), (wl, wo) in zip(final, want):
        assert abs(lat - wl) < 2e-6 and abs(lon - wo) < 2e-6
    assert summary["completed"]
    assert summary["min_distance_m"] >= RS_M, summary["closest_approach"]


def local_to_geodetic_2(origin, north_m: float, east_m: float) -> tuple[float, float]:  # noqa: ANN001
    from companion.core.geo import local_to_geodetic

    lat, lon, _ = local_to_geodetic(origin, north_m, east_m, 0.0)
    return lat, lon
