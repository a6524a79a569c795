"""MAVLink routing in the sim's endpoint: a ground station sharing the sim's port sees what the
companion broadcasts (COLLISION, STATUSTEXT, HEARTBEAT), the way ArduPilot forwards between its
links, and nothing addressed to the autopilot itself leaks to the other peers."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.endpoint import Endpoint, Router, parse_url, split_frames
from sim_vehicle.messages import Msg
from sim_vehicle.vehicle_sim import VehicleSim
from sv_helpers import scenario

pytestmark = pytest.mark.timeout(30)

SIM = (1, 1)
COMPANION = (1, 196)
GCS = (255, 190)


def _msg(type_: str, sender: tuple[int, int], **fields: Any) -> Msg:
    return Msg(type=type_, fields=fields, src_system=sender[0], src_component=sender[1])


# --------------------------------------------------------------------------- Router (pure)


def _router() -> Router:
    r = Router(SIM)
    r.learn("companion", COMPANION)
    r.learn("gcs", GCS)
    return r


def test_broadcasts_go_to_every_other_channel_never_back() -> None:
    r = _router()
    for m in (_msg("COLLISION", COMPANION, src=0, threat_id=1), _msg("STATUSTEXT", COMPANION, severity=4, text="AVOID"),
              _msg("HEARTBEAT", COMPANION, type=18)):
        assert r.forward_channels(m, "companion") == ["gcs"]
    # A command to every system (target 0) is forwarded too (and processed by the sim).
    cmd = _msg("COMMAND_LONG", GCS, target_system=0, target_component=0, command=511)
    assert r.forward_channels(cmd, "gcs") == ["companion"]


def test_messages_for_the_sim_itself_are_not_forwarded() -> None:
    r = _router()
    for m in (_msg("MISSION_COUNT", COMPANION, target_system=1, target_component=1, count=3),
              _msg("COMMAND_LONG", GCS, target_system=1, target_component=1, command=512)):
        assert r.forward_channels(m, "companion") == []
        assert r.forward_channels(m, "gcs") == []


def test_addressed_messages_go_only_where_the_target_was_heard() -> None:
    r = _router()
    r.learn("other-gcs", (254, 190))
    to_companion = _msg("COMMAND_LONG", GCS, target_system=1, target_component=196, command=1)
    assert r.forward_channels(to_companion, "gcs") == ["companion"]
    to_gcs = _msg("MISSION_ACK", COMPANION, target_system=255, target_component=190, type=0)
    assert r.forward_channels(to_gcs, "companion") == ["gcs"]
    # Another system's any component (ArduPilot rule: a foreign system id matches on system alone).
    to_gcs_any = _msg("COMMAND_LONG", COMPANION, target_system=255, target_component=5, command=1)
    assert r.forward_channels(to_gcs_any, "companion") == ["gcs"]
    # Every component of our system (target component 0): the companion, not the GCSs.
    to_our_components = _msg("COMMAND_LONG", GCS, target_system=1, target_component=0, command=1)
    assert r.forward_channels(to_our_components, "gcs") == ["companion"]
    unknown = _msg("COMMAND_LONG", GCS, target_system=9, target_component=1, command=1)
    assert r.forward_channels(unknown, "gcs") == []


def test_radio_status_own_echo_and_unlearned_channels() -> None:
    r = _router()
    assert r.forward_channels(_msg("RADIO_STATUS", GCS, rssi=200), "gcs") == []
    assert r.forward_channels(_msg("HEARTBEAT", SIM, type=1), "gcs") == []
    r.learn("sim-echo", SIM)  # the sim's own ids are never a route
    assert all(chan != "sim-echo" for chan, *_ in r.routes())
    r.forget("companion")
    assert r.forward_channels(_msg("STATUSTEXT", GCS, severity=6, text="x"), "gcs") == []


def test_route_table_is_bounded() -> None:
    r = Router(SIM, max_routes=4)
    for k in range(10):
        r.learn(f"chan{k}", (100 + k, 1))
    assert [c for c, *_ in r.routes()] == ["chan6", "chan7", "chan8", "chan9"]


def test_split_frames_cuts_v1_v2_and_signed_frames_and_keeps_the_rest() -> None:
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=196)
    a = enc.statustext_encode(4, b"AVOID: right").pack(enc)
    b = enc.collision_encode(0, 0xABC, 3, 2, 12.0, -5.0, 40.0).pack(enc)
    signer = mav.MAVLink(None, srcSystem=1, srcComponent=196)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signed = signer.heartbeat_encode(18, 8, 0, 0, 4).pack(signer)
    v1 = mav.MAVLink(None, srcSystem=1, srcComponent=196)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    v1_frame = bytes(v1.heartbeat_encode(18, 8, 0, 0, 4).pack(v1, force_mavlink1=True))
    assert v1_frame[0] == 0xFE and len(signed) == 10 + 9 + 2 + 13  # header, HEARTBEAT payload, CRC, signature
    frames, rest = split_frames(b"\x00\x11" + bytes(a) + bytes(b) + bytes(signed) + v1_frame + bytes(a)[:7])
    assert frames == [bytes(a), bytes(b), bytes(signed), v1_frame]
    assert rest == bytes(a)[:7]


# --------------------------------------------------------------------------- over UDP


class _Peer(asyncio.DatagramProtocol):
    """A test client on 127.0.0.1 port 0 that records raw datagrams and decoded messages."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.rx = mav.MAVLink(None)
        self.datagrams: list[bytes] = []
        self.msgs: list[Any] = []
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.datagrams.append(data)
        self.msgs.extend(self.rx.parse_buffer(data) or [])

    def send(self, m: Any) -> bytes:
        data = bytes(m.pack(self.mav))
        assert self.transport is not None
        self.transport.sendto(data)
        return data

    def of(self, type_: str) -> list[Any]:
        return [m for m in self.msgs if m.get_type() == type_]


async def _until(cond: Any, timeout_s: float = 3.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.01)


def test_gcs_on_the_same_udpin_port_sees_the_companions_messages_byte_for_byte() -> None:
    async def main() -> None:
        ap = Autopilot(VehicleSim(scenario()))
        ep = Endpoint(ap, [parse_url("udpin:127.0.0.1:0")])
        (bound,) = await ep.start()
        port = int(bound.rsplit(":", 1)[1])
        loop = asyncio.get_running_loop()
        peers = []
        for ids in (COMPANION, GCS):
            _, p = await loop.create_datagram_endpoint(lambda ids=ids: _Peer(*ids), remote_addr=("127.0.0.1", port))
            peers.append(p)
        comp, gcs = peers
        try:
            # Announce: the sim answers (and routes to) only peers it has heard. The companion's
            # first heartbeat reaches nobody (no other peer is known yet), its second the GCS.
            for p in (comp, gcs, comp):
                p.send(p.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER if p is comp else mav.MAV_TYPE_GCS,
                                              mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE))
                await asyncio.sleep(0.05)
            await _until(lambda: gcs.of("HEARTBEAT") and comp.of("HEARTBEAT"))
            assert [(m.get_srcSystem(), m.get_srcComponent()) for m in gcs.of("HEARTBEAT")] == [COMPANION]
            assert [(m.get_srcSystem(), m.get_srcComponent()) for m in comp.of("HEARTBEAT")] == [GCS]

            sent_collision = comp.send(comp.mav.collision_encode(
                mav.MAV_COLLISION_SRC_ADSB, 0xA1B2C3, mav.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY,
                mav.MAV_COLLISION_THREAT_LEVEL_HIGH, 21.0, -3.0, 55.0))
            sent_text = comp.send(comp.mav.statustext_encode(mav.MAV_SEVERITY_WARNING, b"AVOID: right for A1B2C3, CPA 21 s"))
            # Addressed to the autopilot: answered by it, seen by nobody else.
            comp.send(comp.mav.command_long_encode(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0))
            # From the GCS to the companion (and nothing else): forwarded only to the companion.
            gcs.send(gcs.mav.command_long_encode(1, 196, mav.MAV_CMD_USER_1, 0, 7, 0, 0, 0, 0, 0, 0))
            gcs.send(gcs.mav.radio_status_encode(200, 190, 80, 10, 10, 0, 0))
            await _until(lambda: gcs.of("STATUSTEXT") and comp.of("COMMAND_LONG") and comp.of("COMMAND_ACK"))
            await asyncio.sleep(0.2)  # anything wrongly forwarded would have arrived by now

            assert sent_collision in gcs.datagrams and sent_text in gcs.datagrams  # unchanged bytes
            (col,) = gcs.of("COLLISION")
            assert (col.get_srcSystem(), col.get_srcComponent()) == COMPANION
            assert col.id == 0xA1B2C3 and col.time_to_minimum_delta == pytest.approx(21.0)
            assert gcs.of("STATUSTEXT")[0].text.startswith("AVOID: right")
            assert not gcs.of("COMMAND_LONG") and not gcs.of("COMMAND_ACK")
            (cmd,) = comp.of("COMMAND_LONG")
            assert cmd.command == mav.MAV_CMD_USER_1 and (cmd.get_srcSystem(), cmd.get_srcComponent()) == GCS
            ack = comp.of("COMMAND_ACK")
            assert [a.command for a in ack] == [mav.MAV_CMD_REQUEST_MESSAGE]  # the sim ignored USER_1 for 196
            assert not comp.of("RADIO_STATUS") and not comp.of("COLLISION") and not comp.of("STATUSTEXT")
            assert ep.messages_forwarded == 5  # 2 heartbeats, COLLISION, STATUSTEXT, USER_1
        finally:
            for p in peers:
                assert p.transport is not None
                p.transport.close()
            ep.close()

    asyncio.run(main())
