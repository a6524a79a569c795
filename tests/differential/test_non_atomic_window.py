"""The ArduPilot non-atomic upload window, hit on purpose: the real ``companion`` service against
``sim-vehicle --flavour ardupilot`` with a slow, lossy mission link.

ArduPilot truncates the stored mission at MISSION_COUNT and writes items as they arrive, so while
an upload is open the vehicle may be flying toward the last item *stored so far*; reaching it
then ends the mission early (Copter holds, Plane loiters). ``--mission-delay-s`` sends every
mission-protocol reply late and ``--mission-loss`` loses uploaded items (each costs ArduPilot's
1 s re-request), so every avoidance and restore upload lasts several seconds of flight.

The sim measures, in its summary, how long the vehicle flew toward the last stored item with an
upload open (``last_item_under_upload_s``: the window was really open) and when the mission ran
out under an upload (``mission_end_during_upload_t_s``). What must hold: the window was hit,
the mission never ran out during a transfer, the whole operator route was flown to its last
waypoint, and the operator's mission is what the vehicle holds at the end.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import yaml

from companion.sim.demo import operator_mission_matches
from sim_vehicle.scenario import load_scenario
from tests.fakes.sim_process import start_sim

#: A multirotor (ArduCopter semantics: a changed current item is restarted at once) on a short
#: route whose last waypoint is close when the head-on intruder forces an avoidance.
WINDOW_SCENARIO = {
    "name": "non_atomic_window",
    "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
    "duration_s": 300,
    "vehicle": {"type": "multirotor", "cruise_speed_mps": 15, "min_speed_mps": 0, "max_speed_mps": 20,
                "max_bank_deg": 30, "max_climb_mps": 4, "max_descent_mps": 3,
                "start": {"north_m": 0, "east_m": 0, "alt_m": 60, "heading_deg": 0, "speed_mps": 15}},
    "mission": [{"north_m": 0, "east_m": 0, "alt_m": 60}, {"north_m": 1600, "east_m": 0, "alt_m": 60}],
    "traffic": [{"id": 0xA1B2C3, "sensor": "adsb", "callsign": "INTR1",
                 "position": {"north_m": 3400, "east_m": 20, "alt_m": 60},
                 "velocity": {"north_mps": -30, "east_mps": 0, "up_mps": 0}}],
    "surveillance": {"adsb_rate_hz": 1.0, "seed": 1},
}
KNOBS = ("--mission-delay-s", "0.4", "--mission-loss", "0.3", "--mission-loss-seed", "3")
SPEEDUP = 4.0
ACCEPTANCE_M = 30.0  # the scenario's waypoint acceptance radius (the default)


def test_slow_lossy_uploads_never_leave_the_vehicle_without_a_mission(tmp_path: Path) -> None:
    scen = tmp_path / "window.yaml"
    scen.write_text(yaml.safe_dump(WINDOW_SCENARIO))
    run = start_sim(tmp_path, scen, speedup=SPEEDUP, extra=KNOBS)
    run.start_companion()
    summary = run.finish(timeout_s=200.0)
    out = run.companion.output()[-4000:] if run.companion else ""
    kinds = [e["type"] for e in run.events()]
    assert "upload" in kinds and "restore" in kinds, (kinds, out)
    # the knobs did their job: uploads overlapped the vehicle flying toward its last stored item
    assert summary["last_item_under_upload_s"] > 0.0, summary
    # ...and the mission never ran out while a transfer was in progress
    assert summary["mission_end_during_upload_t_s"] == [], (summary["mission_end_during_upload_t_s"], out)
    # the whole operator route was flown: its last waypoint reached, the operator's mission held
    rows = [json.loads(line) for line in (tmp_path / "truth.jsonl").read_text().splitlines() if line.strip()]
    last = WINDOW_SCENARIO["mission"][-1]
    closest = min(math.hypot(r["own"]["north_m"] - last["north_m"], r["own"]["east_m"] - last["east_m"]) for r in rows)
    assert closest <= ACCEPTANCE_M, closest
    assert summary["completed"], summary
    assert operator_mission_matches(load_scenario(scen), summary), summary["final_mission"]
