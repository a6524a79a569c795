"""Faults on the link, with the real service in-process against a FakeVehicle: radio blackout,
dead telemetry stream, autopilot reboot (``time_boot_ms`` back to 0), and a stream of hostile
datagrams from the vehicle's own address while an encounter is being decided."""

from __future__ import annotations

import asyncio
from pathlib import Path

from companion.mavlink.codec import CommandLong, Statustext
from companion.mavlink.mission_protocol import Flavour, compare_missions
from tests.fakes.vehicle import DEFAULT_MISSION, FakeVehicle, head_on
from tests.fakes.fuzz import Fuzzer
from tests.fakes.service import download_clean, service_config, start_service

SPEEDUP = 5.0


def holds_avoidance_or_operator(run, got) -> bool:  # noqa: ANN001
    core = run.service.core
    if compare_missions(DEFAULT_MISSION, got, flavour=Flavour.ARDUPILOT) is None:
        return True
    return core.active is not None and compare_missions(list(core.active.items), got,
                                                        flavour=Flavour.ARDUPILOT) is None


def index(kinds: list[str], kind: str) -> int:
    return kinds.index(kind) if kind in kinds else -1


def test_link_loss_no_uploads_while_blind_tracks_age_warning_and_recovery(tmp_path: Path) -> None:
    async def go() -> None:
        # 5 km head-on: a threat only ~20 s (sim) from now, while the link is down.
        v = FakeVehicle(speedup=SPEEDUP, traffic=head_on(start_north_m=5000.0))
        await v.start()
        run = await start_service(service_config(tmp_path, mavlink={"heartbeat_timeout_s": 1.0}), v, tmp_path)
        svc = run.service
        try:
            await run.wait_for(lambda: len(svc.core.tracker) == 1, 10.0, "the intruder's track")
            assert "upload" not in run.kinds()
            v.blackout = True
            await run.wait_event("link_lost", 5.0)
            cycles = svc.counters.cycles
            await asyncio.sleep(4.0)  # 20 s of sim time: the track ages past drop_after_s
            assert svc.counters.cycles == cycles  # no decisions while blind
            assert "upload" not in run.kinds() and v.mission_msgs_during_blackout == 0
            dropped = svc.core.tracker.counters["dropped"]
            v.blackout = False
            await run.wait_event("link_recovered", 5.0)
            await run.wait_event("upload", 20.0)  # protecting the flight again
            kinds = run.kinds()
            assert index(kinds, "link_lost") < index(kinds, "link_recovered") < index(kinds, "upload")
            assert svc.core.tracker.counters["dropped"] > dropped  # aged out, then re-acquired
            texts = [m.text for _, m in v.received if isinstance(m, Statustext)]
            assert any("link to companion recovered" in t for t in texts), texts
        finally:
            assert await run.stop() == 0
        assert compare_missions(DEFAULT_MISSION, await download_clean(v.port), flavour=Flavour.ARDUPILOT) is None
        v.close()

    asyncio.run(go())


def test_dead_telemetry_stream_stops_decisions_until_it_returns(tmp_path: Path) -> None:
    async def go() -> None:
        v = FakeVehicle(speedup=SPEEDUP)
        await v.start()
        run = await start_service(service_config(tmp_path, mavlink={"heartbeat_timeout_s": 1.0}), v, tmp_path)
        svc = run.service
        try:
            await run.wait_for(lambda: svc.counters.cycles > 2, 5.0, "cycles")
            v.position_silent = True
            await run.wait_event("telemetry_lost", 5.0)
            cycles = svc.counters.cycles
            await asyncio.sleep(1.0)
            assert svc.counters.cycles == cycles and not svc.blind  # heartbeats still arrive
            v.position_silent = False
            await run.wait_event("telemetry_recovered", 5.0)
            await run.wait_for(lambda: svc.counters.cycles > cycles + 2, 5.0, "cycles again")
        finally:
            assert await run.stop() == 0
            v.close()

    asyncio.run(go())


def test_autopilot_reboot_resets_state_cleanly(tmp_path: Path) -> None:
    async def go() -> None:
        v = FakeVehicle(speedup=SPEEDUP, traffic=head_on(start_north_m=3000.0))
        await v.start()
        run = await start_service(service_config(tmp_path), v, tmp_path)
        svc = run.service
        try:
            await run.wait_event("upload", 20.0)
            before = svc._now()
            t_reboot = v.sim_time()
            v.reboot()
            await run.wait_event("vehicle_reboot", 5.0)
            assert svc.clock.reboots == 1 and svc._now() < before  # the new time base
            await run.wait_for(lambda: "restore" in run.kinds(), 20.0, "the avoidance to be restored")
            kinds = run.kinds()
            assert index(kinds, "vehicle_reboot") < len(kinds) - 1 - kinds[::-1].index("restore")
            again = [m for t, m in v.received if t > t_reboot and isinstance(m, CommandLong)]
            assert {511, 512} <= {m.command for m in again}  # rates and home asked for again
            cycles = svc.counters.cycles
            await run.wait_for(lambda: svc.counters.cycles > cycles + 2, 5.0, "decisions after the reboot")
        finally:
            assert await run.stop() == 0
        assert compare_missions(DEFAULT_MISSION, await download_clean(v.port), flavour=Flavour.ARDUPILOT) is None
        v.close()

    asyncio.run(go())


def test_service_keeps_deciding_through_hostile_datagrams_from_the_vehicle_address(tmp_path: Path) -> None:
    async def go() -> None:
        v = FakeVehicle(speedup=SPEEDUP, traffic=head_on(start_north_m=3000.0))
        await v.start()
        run = await start_service(service_config(tmp_path), v, tmp_path)
        fz = Fuzzer(seed=21, system_id=77)  # its intact packets are from an untrusted system
        sent = 0

        async def spray() -> None:
            nonlocal sent
            while True:
                for _ in range(20):
                    v.send_raw(fz.datagram())
                    sent += 1
                await asyncio.sleep(0.01)

        task = asyncio.get_running_loop().create_task(spray())
        try:
            await run.wait_event("upload", 30.0)
            await run.wait_for(lambda: sent > 5000, 20.0, "5000 hostile datagrams")
            assert holds_avoidance_or_operator(run, await download_clean(v.port))
        finally:
            task.cancel()
            assert await run.stop() == 0  # and the shutdown restores the operator's mission
        totals = run.service.link.conn.parser_totals()
        print(f"\nservice under fuzz: {sent} hostile datagrams; avoided, then restored at exit; parser {totals}")
        assert sent > 5000 and totals["bad_crc"] > 100 and run.service.counters.internal_errors == 0
        assert compare_missions(DEFAULT_MISSION, await download_clean(v.port), flavour=Flavour.ARDUPILOT) is None
        v.close()

    asyncio.run(go())
