"""The lane flies a flight once more only when the first attempt failed before any encounter
(the SITL's own trouble), never on a failure the companion could be judged on (no SITL needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.autopilot.flight import NO_ENCOUNTER, FlightError, FlightResult, fly_retrying


def _scripted(*outcomes):
    calls: list[Path] = []

    def fly_fn(vehicle, geometry, *, companion, workdir):
        calls.append(workdir)
        out = outcomes[len(calls) - 1]
        if isinstance(out, Exception):
            raise out
        return FlightResult(vehicle=vehicle, geometry=geometry, companion=companion, workdir=workdir)

    return fly_fn, calls


def test_a_flight_that_never_reached_its_encounter_is_flown_once_more(tmp_path) -> None:
    fly_fn, calls = _scripted(FlightError(f"px4quad: the vehicle never settled on the long leg ({NO_ENCOUNTER})\nlog"),
                              "ok")
    res = fly_retrying("px4quad", "head_on", companion=True, workdir=tmp_path / "a", fly_fn=fly_fn)
    assert [p.name for p in calls] == ["a", "a-retry"] and res.workdir == tmp_path / "a-retry"
    assert any("flown a second time" in n and "never settled" in n for n in res.notes)


def test_other_failures_and_a_second_one_are_raised(tmp_path) -> None:
    fly_fn, calls = _scripted(FlightError("px4quad: SITL exited during the flight"))
    with pytest.raises(FlightError, match="SITL exited"):
        fly_retrying("px4quad", "head_on", companion=True, workdir=tmp_path / "b", fly_fn=fly_fn)
    assert len(calls) == 1
    twice = FlightError(f"never settled ({NO_ENCOUNTER})")
    fly_fn, calls = _scripted(twice, twice)
    with pytest.raises(FlightError, match=NO_ENCOUNTER):
        fly_retrying("px4quad", "head_on", companion=True, workdir=tmp_path / "c", fly_fn=fly_fn)
    assert len(calls) == 2
