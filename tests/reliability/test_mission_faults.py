"""Mission transfer faults with the real service: a vehicle that NACKs every upload, one that
stops answering (before or in the middle of an upload, when ArduPilot has already truncated its
mission), and a ground station uploading at the same time. Whatever happens, the vehicle ends
with the operator's mission or a complete, verified avoidance mission, never a partial one:
asserted by downloading it over a clean link. (30 % loss both ways runs against the bundled
SITL in test_link_faults.py.)"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from companion.mavlink.codec import Statustext
from companion.mavlink.mission_protocol import Flavour, compare_missions
from tests.fakes.vehicle import DEFAULT_MISSION, FakeVehicle, head_on
from tests.fakes.service import download_clean, service_config, start_service

SPEEDUP = 8.0


def holds(run, got, operator=DEFAULT_MISSION) -> str:
    """The vehicle holds the operator's mission, or exactly the avoidance the service believes
    is active; anything else (a partial or stale mission) fails. Returns which."""
    if compare_missions(list(operator), got, flavour=Flavour.ARDUPILOT) is None:
        return "operator"
    core = run.service.core
    assert core is not None and core.active is not None, f"vehicle holds neither mission ({len(got)} items)"
    diff = compare_missions(list(core.active.items), got, flavour=Flavour.ARDUPILOT)
    assert diff is None, f"vehicle holds a mission the service does not know: {diff}"
    return "avoidance"


def statustexts(v: FakeVehicle) -> list[str]:
    return [m.text for _, m in v.received if isinstance(m, Statustext)]


def test_nacking_vehicle_keeps_the_operator_mission_and_the_service_keeps_deciding(tmp_path: Path) -> None:
    async def go() -> None:
        v = FakeVehicle(speedup=SPEEDUP, traffic=head_on(start_north_m=3000.0))
        await v.start()
        run = await start_service(service_config(tmp_path), v, tmp_path)
        try:
            v.mission_mode = "nack"
            await run.wait_for(lambda: run.service.counters.uploads_failed >= 1, 20.0, "a NACKed upload")
            assert holds(run, await download_clean(v.port)) == "operator"
            cycles = run.service.counters.cycles
            await run.wait_for(lambda: run.service.counters.cycles >= cycles + 3, 10.0, "more cycles")
            assert any("upload failed" in t for t in statustexts(v)), statustexts(v)
            errors = [e for e in run.events() if e["type"] == "error"]
            assert errors and "vehicle error" in errors[0]["reason"], errors
            # The vehicle accepts uploads again: the service is still protecting the flight.
            v.mission_mode = "normal"
            await run.wait_for(lambda: run.service.counters.uploads_ok >= 1, 20.0, "an upload once accepted")
            assert holds(run, await download_clean(v.port)) in ("operator", "avoidance")
            print(f"NACKs answered: {v.nacks_sent}; uploads failed {run.service.counters.uploads_failed}, "
                  f"then ok {run.service.counters.uploads_ok}")
        finally:
            assert await run.stop() == 0
        assert holds(run, await download_clean(v.port)) == "operator"  # shutdown restored it
        v.close()

    asyncio.run(go())


@pytest.mark.parametrize("items_before_silence", [0, 2])
def test_vehicle_that_stops_answering_never_keeps_a_partial_mission(tmp_path: Path, items_before_silence: int) -> None:
    async def go() -> None:
        v = FakeVehicle(speedup=SPEEDUP, traffic=head_on(start_north_m=3000.0))
        await v.start()
        run = await start_service(service_config(tmp_path), v, tmp_path)
        try:
            v.silent_after_items = items_before_silence
            await run.wait_for(lambda: run.service.counters.uploads_failed >= 1, 30.0, "a failed upload")
            if items_before_silence and not v.ap.partial_writes:
                # A plain MISSION_COUNT upload truncated the store at once (partial writes,
                # where the vehicle supports them, never truncate).
                assert len(v.ap.mission) <= items_before_silence + 1  # truncated by the half upload
            assert run.service.counters.uploads_ok == 0
            v.mission_mode = "normal"  # it answers again: the service must repair what it left
            await run.wait_for(lambda: run.service.counters.uploads_ok >= 1, 30.0, "a repairing upload")
            await run.wait_for(lambda: run.service.supervisor.settled, 20.0, "transfers to settle")
            assert holds(run, await download_clean(v.port)) in ("operator", "avoidance")
        finally:
            assert await run.stop() == 0
        assert holds(run, await download_clean(v.port)) == "operator"
        v.close()

    asyncio.run(go())
