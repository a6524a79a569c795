"""Security: MAVLink 2 signing, trust by system id, loopback-only defaults."""

from __future__ import annotations

import asyncio
import ipaddress
from pathlib import Path

from companion.mavlink.codec import GlobalPositionInt, Heartbeat, Parser, Sender
from companion.config import MavlinkConfig
from companion.runtime.link import parse_url
from companion.runtime.service import CompanionService
from tests.fakes.vehicle import FakeVehicle, adsb_at, head_on
from tests.fakes.service import service_config, start_service

KEY = bytes(range(1, 33))
GENUINE, FORGED = 0xA1B2C3, 0xBAD001


def test_forged_future_timestamp_does_not_lock_out_the_genuine_stream() -> None:
    """pymavlink 2.4 records a stream's timestamp before checking the signature: one forged
    packet stamped in the future would make every genuine packet after it 'old'."""
    genuine = Sender(system_id=1, component_id=1, signing_key=KEY)
    forger = Sender(system_id=1, component_id=1, signing_key=bytes(32))  # wrong key
    genuine.set_signing_time(1.7e9)
    forger.set_signing_time(1.7e9 + 86400)  # a day ahead
    p = Parser(signing_key=KEY)
    p.set_signing_time(1.7e9)
    hb = Heartbeat(type=1, autopilot=3)
    assert len(p.feed(genuine.encode(hb))) == 1
    assert p.feed(forger.encode(hb)) == []
    assert len(p.feed(genuine.encode(hb))) == 1  # still accepted
    replay = genuine.encode(hb)
    assert len(p.feed(replay)) == 1 and p.feed(replay) == []  # a replay is refused
    assert p.stats.bad_signature == 2


def test_signed_link_drops_unsigned_and_wrongly_signed_traffic(tmp_path: Path) -> None:
    """With a key configured, an impersonator on the same link (even using the autopilot's own
    system and component ids) can inject neither traffic nor positions."""
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    unsigned = Sender(system_id=1, component_id=1)
    wrong = Sender(system_id=1, component_id=1, signing_key=bytes(range(50, 82)))

    def traffic(t: float, own):  # noqa: ANN001
        return head_on(GENUINE)(t, own)

    async def go() -> None:
        v = FakeVehicle(speedup=5.0, signing_key=KEY, traffic=traffic)
        await v.start()
        cfg = service_config(tmp_path, mavlink={"signing_key_file": str(key_file)})
        run = await start_service(cfg, v, tmp_path)
        try:
            for k in range(40):
                forged = adsb_at(FORGED, 300.0, 0.0, 100.0, vn_mps=-40.0)
                v.send(forged, sender=unsigned)
                v.send(forged, sender=wrong)
                v.send(GlobalPositionInt(time_boot_ms=10**7, lat_deg=10.0, lon_deg=10.0, alt_amsl_m=0.0,
                                         relative_alt_m=0.0), sender=wrong)
                await asyncio.sleep(0.02)
            await run.wait_for(lambda: run.service.core.tracker.predict(run.service._now()).index_of(GENUINE)
                               is not None, 10.0, "the genuine track")
            ts = run.service.core.tracker.predict(run.service._now())
            assert ts.index_of(FORGED) is None
            totals = run.service.link.conn.parser_totals()
            assert totals["unsigned_rejected"] >= 40 and totals["bad_signature"] >= 80, totals
            assert abs(run.service.own.north_m) < 5000  # the forged position never landed
            print(f"\nsigning: dropped {totals['unsigned_rejected']} unsigned and {totals['bad_signature']} "
                  f"wrongly signed packets; genuine traffic tracked")
        finally:
            assert await run.stop() == 0
            v.close()

    asyncio.run(go())


def test_only_the_vehicle_and_trusted_sources_may_report_traffic(tmp_path: Path) -> None:
    other = Sender(system_id=42, component_id=1)
    rogue_gcs = Sender(system_id=255, component_id=190)

    async def go(trusted: list[int]) -> tuple[bool, int]:
        v = FakeVehicle(speedup=5.0)
        await v.start()
        cfg = service_config(tmp_path, mavlink={"trusted_traffic_sources": trusted})
        run = await start_service(cfg, v, tmp_path)
        try:
            for _ in range(10):
                v.send(adsb_at(FORGED, 400.0, 0.0, 100.0, vn_mps=-40.0), sender=other)
                v.send(GlobalPositionInt(time_boot_ms=10**7, lat_deg=10.0, lon_deg=10.0, alt_amsl_m=0.0,
                                         relative_alt_m=0.0), sender=other)
                v.send(GlobalPositionInt(time_boot_ms=10**7, lat_deg=10.0, lon_deg=10.0, alt_amsl_m=0.0,
                                         relative_alt_m=0.0), sender=rogue_gcs)
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.2)
            seen = run.service.core.tracker.predict(run.service._now()).index_of(FORGED) is not None
            assert abs(run.service.own.north_m) < 5000  # positions only ever from the autopilot
            return seen, run.service.counters.untrusted_messages
        finally:
            assert await run.stop() == 0
            v.close()

    seen, untrusted = asyncio.run(go([]))
    assert not seen and untrusted >= 30
    seen, untrusted = asyncio.run(go([42]))
    assert seen and untrusted >= 20  # its positions are still ignored: traffic only


def test_nothing_listens_on_a_non_loopback_address_by_default(tmp_path: Path) -> None:
    url = parse_url(MavlinkConfig().connect)
    assert ipaddress.ip_address(url.host).is_loopback

    async def go() -> str:
        svc = CompanionService(service_config(tmp_path, mavlink={"heartbeat_timeout_s": 1.0}))
        stop = asyncio.Event()
        task = asyncio.get_running_loop().create_task(svc.run(stop))
        await asyncio.sleep(0.3)
        sock = svc.link.conn.transport._transport.get_extra_info("socket")
        host = sock.getsockname()[0]
        stop.set()
        await asyncio.wait_for(task, 10)
        return host

    assert ipaddress.ip_address(asyncio.run(go())).is_loopback
