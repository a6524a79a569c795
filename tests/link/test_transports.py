"""asyncio transports on loopback (port 0, read back), Connection, run_transfer, VehicleLink."""

from __future__ import annotations

import asyncio
import importlib.util
import os
import sys

import pytest

from companion.mavlink import codec
from companion.mavlink.codec import Heartbeat, MissionAck, MissionCount, Parser, Sender
from companion.config import MavlinkConfig
from companion.runtime.link import Connection, LinkError, LinkUrl, SerialTransport, parse_url
from companion.core.model import MissionItem
from companion.mavlink.mission_protocol import DownloadTransfer, MissionError, MissionErrorReason, Peer, Timing, UploadTransfer
from companion.runtime.vehicle_link import VehicleLink, load_signing_key, run_transfer
from companion.mavlink.vehicle_state import LinkEvent

AP_HB = Heartbeat(type=1, autopilot=codec.MAV_AUTOPILOT_ARDUPILOTMEGA)


def test_udpin_answers_every_peer_and_counts_garbage():
    async def go():
        async with Connection("udpin:127.0.0.1:0", system_id=1, component_id=196) as conn:
            url = parse_url(conn.local_url())
            assert url.port != 0 and conn.transport.stats.rcvbuf_bytes > 200_000
            assert not conn.send(our := Heartbeat(type=18, autopilot=8))  # no peer yet: dropped, counted
            assert conn.transport.stats.send_drops == 1
            loop = asyncio.get_running_loop()
            got: dict[int, list[bytes]] = {0: [], 1: []}
            peers = []
            for i in range(2):
                q = got[i]

                class P(asyncio.DatagramProtocol):
                    def datagram_received(self, data, addr, q=q):
                        q.append(data)

                t, _ = await loop.create_datagram_endpoint(P, remote_addr=("127.0.0.1", url.port))
                peers.append(t)
            sub = conn.bus.subscribe([Heartbeat])
            vs = Sender(system_id=1, component_id=1)
            peers[0].sendto(b"\x00garbage\xfd\x05" + vs.encode(AP_HB))
            peers[1].sendto(Sender(system_id=2, component_id=1).encode(AP_HB))
            a = await asyncio.wait_for(sub.get(), 2)
            b = await asyncio.wait_for(sub.get(), 2)
            assert {a.src_system, b.src_system} == {1, 2}
            assert conn.send(our)
            await asyncio.sleep(0.05)
            assert all(len(got[i]) == 1 for i in range(2))
            assert Parser().feed(got[0][0])[0].src_component == 196
            assert conn.parser_totals()["garbage_bytes"] > 0 and conn.transport.stats.peers == 2
            for t in peers:
                t.close()

    asyncio.run(go())


def test_tcp_client_exchanges_and_reconnects():
    async def go():
        conns = []

        async def handle(reader, writer):
            conns.append(writer)
            writer.write(Sender(system_id=1, component_id=1).encode(AP_HB))
            await writer.drain()
            data = await reader.read(1000)
            conns.append(data)

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        async with Connection(f"tcp:127.0.0.1:{port}", system_id=1, component_id=196) as conn:
            sub = conn.bus.subscribe([Heartbeat])
            assert (await asyncio.wait_for(sub.get(), 2)).src_component == 1
            conn.send(Heartbeat(type=18, autopilot=8))
            for _ in range(100):
                if len(conns) >= 2:
                    break
                await asyncio.sleep(0.01)
            assert Parser().feed(conns[1])[0].type == 18
            conns[0].close()  # server drops us: the client reconnects
            assert (await asyncio.wait_for(sub.get(), 5)).src_component == 1
            assert conn.transport.stats.reconnects == 1
        server.close()

    asyncio.run(go())


def test_tcp_connect_refused_is_a_clear_error():
    async def go():
        with pytest.raises(LinkError, match="cannot connect to tcp:127.0.0.1:1"):
            await Connection("tcp:127.0.0.1:1", system_id=1, component_id=196).open()

    asyncio.run(go())


def test_serial_without_pyserial_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "serial", None)

    async def go():
        with pytest.raises(LinkError, match="needs pyserial"):
            await SerialTransport(LinkUrl(kind="serial", device="/dev/ttyS99"), lambda d, p: None).open()

    asyncio.run(go())


@pytest.mark.skipif(importlib.util.find_spec("serial") is None, reason="pyserial not installed (extra 'serial')")
def test_serial_over_a_pty():
    master, slave = os.openpty()
    name = os.ttyname(slave)

    async def go():
        async with Connection(f"{name},115200", system_id=1, component_id=196) as conn:
            sub = conn.bus.subscribe([Heartbeat])
            os.write(master, Sender(system_id=1, component_id=1).encode(AP_HB))
            assert (await asyncio.wait_for(sub.get(), 2)).src_component == 1
            conn.send(Heartbeat(type=18, autopilot=8))
            await asyncio.sleep(0.05)
            assert Parser().feed(os.read(master, 1000))[0].type == 18

    try:
        asyncio.run(go())
    finally:
        os.close(master)
        os.close(slave)


def test_run_transfer_cancellation_cancels_on_the_vehicle():
    async def go():
        async with Connection("udpin:127.0.0.1:0", system_id=1, component_id=1) as veh:
            port = parse_url(veh.local_url()).port
            async with Connection(f"udpout:127.0.0.1:{port}", system_id=1, component_id=196) as ours:
                vsub = veh.bus.subscribe()
                peer = Peer(own_system=1, own_component=196, target_system=1, target_component=1)
                up = UploadTransfer([MissionItem(seq=0, lat_deg=47, lon_deg=8, alt_m=10)], peer,
                                    Timing(step_timeout_s=5, max_retries=0))
                task = asyncio.create_task(run_transfer(ours, up))
                first = await asyncio.wait_for(vsub.get(), 2)
                assert isinstance(first, MissionCount)
                task.cancel()
                with pytest.raises(asyncio.CancelledError):
                    await task
                last = await asyncio.wait_for(vsub.get(), 2)
                assert isinstance(last, MissionAck) and last.type == codec.MAV_MISSION_OPERATION_CANCELLED
                assert up.error.reason is MissionErrorReason.CANCELLED

    asyncio.run(go())


def test_vehicle_link_heartbeat_discovery_and_loss():
    async def go():
        async with Connection("udpin:127.0.0.1:0", system_id=1, component_id=1) as veh:
            port = parse_url(veh.local_url()).port
            events = []
            cfg = MavlinkConfig(heartbeat_timeout_s=0.3)
            async with VehicleLink(cfg, url=f"udpout:127.0.0.1:{port}", on_event=lambda e, v: events.append(e)) as link:
                vsub = veh.bus.subscribe([Heartbeat])
                ours = await asyncio.wait_for(vsub.get(), 2)  # sent at once on open
                assert (ours.type, ours.src_component) == (codec.MAV_TYPE_ONBOARD_CONTROLLER, 196)
                veh.send(AP_HB)
                info = await link.wait_for_vehicle(2)
                assert info.flavour.value == "ardupilot" and link.peer().target_system == 1
                await asyncio.sleep(0.5)  # vehicle silent > 0.3 s
                assert events == [LinkEvent.DISCOVERED, LinkEvent.LOST]
                veh.send(AP_HB)
                await asyncio.sleep(0.1)
                assert events[-1] is LinkEvent.RECOVERED
                with pytest.raises(MissionError) as ei:
                    await run_transfer(link, DownloadTransfer(link.peer(), Timing(step_timeout_s=0.05, max_retries=1)))
                assert ei.value.reason is MissionErrorReason.TIMEOUT

    asyncio.run(go())


def test_signed_link_end_to_end(tmp_path):
    keyfile = tmp_path / "key"
    keyfile.write_text(bytes(range(32)).hex())
    key = load_signing_key(keyfile)

    async def go():
        async with Connection("udpin:127.0.0.1:0", system_id=1, component_id=1, signing_key=key) as veh:
            port = parse_url(veh.local_url()).port
            cfg = MavlinkConfig(signing_key_file=str(keyfile))
            async with VehicleLink(cfg, url=f"udpout:127.0.0.1:{port}") as link:
                vsub = veh.bus.subscribe([Heartbeat])
                got = await asyncio.wait_for(vsub.get(), 2)
                assert got.signed
                veh.send(AP_HB)
                await link.wait_for_vehicle(2)

    asyncio.run(go())
    bad = tmp_path / "bad"
    bad.write_bytes(b"123")
    with pytest.raises(LinkError, match=f"{bad}: expected 32 raw bytes"):
        load_signing_key(bad)


def test_udp_datagrams_waiting_together_are_drained_in_order(monkeypatch):
    """The datagram protocol reads on while the socket has datagrams (link.DRAIN_DATAGRAMS per
    readiness callback at most): every datagram arrives, once, in order, and no callback takes
    more than the cap."""
    import socket

    from companion.mavlink.codec import AdsbVehicle
    from companion.runtime import link

    per_callback: list[int] = []
    original = link._DatagramProtocol.datagram_received

    def counting(self, data, addr):
        before = self.owner.stats.chunks_in
        original(self, data, addr)
        per_callback.append(self.owner.stats.chunks_in - before)

    monkeypatch.setattr(link._DatagramProtocol, "datagram_received", counting)

    async def go():
        async with Connection("udpin:127.0.0.1:0", system_id=1, component_id=196) as conn:
            port = parse_url(conn.local_url()).port
            sub = conn.bus.subscribe([AdsbVehicle], maxsize=1000)
            s = Sender(system_id=1, component_id=1)
            tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            n = 3 * link.DRAIN_DATAGRAMS + 5
            for k in range(n):  # all queued in the socket before the loop runs again
                tx.sendto(s.encode(AdsbVehicle(icao_address=k + 1, lat_deg=1.0, lon_deg=2.0, flags=3)),
                          ("127.0.0.1", port))
            got = []
            while len(got) < n:
                got += await asyncio.wait_for(sub.get_batch(1000), 2)
            tx.close()
            assert [m.icao_address for m in got] == list(range(1, n + 1))
            assert conn.transport.stats.chunks_in == n and conn.parser_totals()["seq_gaps"] == 0
            assert sum(per_callback) == n and max(per_callback) <= link.DRAIN_DATAGRAMS
            assert len(per_callback) < n  # several datagrams per callback: the drain ran

    asyncio.run(go())
