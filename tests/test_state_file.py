"""State file: atomic, validated, never silently lost."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from companion.core.model import MissionItem
from companion.runtime.state_file import AvoidanceState, StateFileError, quarantine, read_state, write_state

MISSION = tuple(
    MissionItem(seq=i, lat_deg=47.39 + i * 1e-3, lon_deg=8.54, alt_m=100.0 + i, current=1 if i == 1 else 0)
    for i in range(4)
)


def test_round_trip(tmp_path: Path) -> None:
    st = AvoidanceState(operator_mission=MISSION, avoidance_active=True, resume_seq=2, vehicle_system_id=1)
    p = tmp_path / "sub" / "state.json"
    write_state(p, st)
    assert read_state(p) == st
    assert not [f for f in p.parent.iterdir() if f.name.endswith(".tmp")]


def test_nan_and_infinite_params_survive_a_round_trip_in_strict_json(tmp_path: Path) -> None:
    # PX4 reports NaN yaw ("keep heading") in param4 of ordinary waypoints: the state file
    # must store such a mission (the crash seen against PX4 1.16 SITL) and give it back.
    import math

    px4 = tuple(MissionItem(seq=i, lat_deg=47.39 + i * 1e-3, lon_deg=8.54, alt_m=50.0, param4=math.nan,
                            param2=math.inf if i == 1 else 0.0, param3=-math.inf if i == 2 else 0.0)
                for i in range(3))
    p = tmp_path / "state.json"
    write_state(p, AvoidanceState(operator_mission=px4, avoidance_active=True, resume_seq=1, flavour="px4"))
    json.loads(p.read_text(), parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    back = read_state(p)
    assert back is not None and len(back.operator_mission) == 3
    assert all(math.isnan(it.param4) for it in back.operator_mission)
    assert back.operator_mission[1].param2 == math.inf and back.operator_mission[2].param3 == -math.inf
    assert [(it.lat_deg, it.alt_m) for it in back.operator_mission] == [(it.lat_deg, it.alt_m) for it in px4]


def test_non_finite_is_refused_where_an_integer_belongs(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    write_state(p, AvoidanceState(operator_mission=MISSION))
    doc = json.loads(p.read_text())
    doc["operator_mission"][1]["command"] = "NaN"
    p.write_text(json.dumps(doc))
    with pytest.raises(StateFileError, match=r"operator_mission\[1\]\.command: expected a number"):
        read_state(p)


def test_absent_file_is_none(tmp_path: Path) -> None:
    assert read_state(tmp_path / "none.json") is None


@pytest.mark.parametrize(
    "text",
    [
        "",
        "{",
        "[]",
        json.dumps({"format_version": 99}),
        json.dumps({"format_version": 1, "operator_mission": [{"seq": 1}], "avoidance_active": False}),
        json.dumps({"format_version": 1, "operator_mission": [], "avoidance_active": "yes"}),
        json.dumps({"format_version": 1, "operator_mission": [{"seq": 0, "lat_deg": "x"}], "avoidance_active": False}),
    ],
)
def test_invalid_file_raises_naming_it(tmp_path: Path, text: str) -> None:
    p = tmp_path / "state.json"
    p.write_text(text)
    with pytest.raises(StateFileError) as info:
        read_state(p)
    assert str(p) in str(info.value)


def test_quarantine_keeps_the_bad_file(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    p.write_text("{garbage")
    dest = quarantine(p)
    assert not p.exists() and dest.read_text() == "{garbage"


def test_killed_writers_never_leave_a_corrupt_file(tmp_path: Path) -> None:
    # A writer killed at a random point leaves either the old or the new complete state.
    p = tmp_path / "state.json"
    write_state(p, AvoidanceState(operator_mission=MISSION[:2]))
    script = (
        "import sys\n"
        "from companion.core.model import MissionItem\n"
        "from companion.runtime.state_file import AvoidanceState, write_state\n"
        "m = tuple(MissionItem(seq=i, lat_deg=47.0, lon_deg=8.0, alt_m=float(i)) for i in range(400))\n"
        "while True:\n"
        "    write_state(sys.argv[1], AvoidanceState(operator_mission=m, avoidance_active=True))\n"
    )
    for i in range(5):
        proc = subprocess.Popen([sys.executable, "-c", script, str(p)])
        try:
            proc.wait(timeout=0.3 + 0.07 * i)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        st = read_state(p)
        assert st is not None and len(st.operator_mission) in (2, 400)
    os.sync()
