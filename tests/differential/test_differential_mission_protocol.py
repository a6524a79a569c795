"""Differential test: one wire-level mission-protocol script (``wire_script.run_script``), run
against the bundled sim and against the real autopilot, must get the same normalised answers.

- ``test_sim_matches_real_*`` runs the script against real SITL (ArduPilot 4.7 Copter, PX4 1.16
  SIH quad) and against ``sim-vehicle`` of the same flavour, and compares. Skipped, with the
  reason, when the SITL binaries are absent (``ARDUPILOT_SITL_DIR`` / ``PX4_SITL_DIR``).
- ``test_sim_matches_recorded_*`` compares the sim with the answers recorded from that real SITL
  (``recorded_*.json``, refreshed by hand with ``python -m tests.differential.record``), so that
  the sim cannot drift where no SITL is installed. The real-SITL test also checks that the
  recording is still what the real autopilot says.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tests.differential import targets
from tests.differential.wire_script import Ctx, run_script

HERE = Path(__file__).resolve().parent
RECORDED = {"ardupilot": HERE / "recorded_ardupilot_copter.json", "px4": HERE / "recorded_px4_sih_quad.json"}


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Paths (``upload.download.items[3].frame``) where two records differ, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'sim' if k in a else 'real'}")
            else:
                out += differences(a[k], b[k], f"{path}.{k}" if path else k)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: sim {a!r} != real {b!r}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: sim {a!r} != real {b!r}"]


def sim_record(flavour: str) -> dict[str, Any]:
    with targets.sim_target(flavour) as (a, b):
        return run_script(Ctx(flavour=flavour, a=a, b=b))


def assert_same(sim: dict[str, Any], real: dict[str, Any], what: str) -> None:
    diffs = differences(sim, real)
    assert not diffs, f"sim differs from {what} in {len(diffs)} places:\n" + "\n".join(diffs)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_sim_matches_recorded(flavour: str) -> None:
    recorded = json.loads(RECORDED[flavour].read_text())
    assert_same(sim_record(flavour), recorded, f"the recorded answers of real {flavour}")


def test_sim_matches_real_ardupilot() -> None:
    d, why = targets.ardupilot_dir()
    if d is None:
        pytest.skip(why)
    with targets.ardupilot_target(d) as (a, b):
        real = run_script(Ctx(flavour="ardupilot", a=a, b=b))
    assert_same(sim_record("ardupilot"), real, "ArduPilot Copter SITL")
    assert_same(json.loads(RECORDED["ardupilot"].read_text()), real,
                "ArduPilot Copter SITL (the recording is stale: re-record it)")


def test_sim_matches_real_px4() -> None:
    d, why = targets.px4_dir()
    if d is None:
        pytest.skip(why)
    with targets.px4_target(d) as (a, b):
        real = run_script(Ctx(flavour="px4", a=a, b=b))
    assert_same(sim_record("px4"), real, "PX4 SIH quad SITL")
    assert_same(json.loads(RECORDED["px4"].read_text()), real, "PX4 SIH quad SITL (the recording is stale: re-record it)")
