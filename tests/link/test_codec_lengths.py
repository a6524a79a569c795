"""MAVLink 2 payload lengths as a newer autopilot sends them: longer than our dialect's
definition (extension fields we do not know: PX4 1.16's MISSION_COUNT is 9 bytes, pymavlink
2.4.50 knows 5) or zero-trimmed shorter. MAVLink 2 says a receiver ignores trailing bytes it
does not know and pads a short payload with zeros. Our parser is compared with pymavlink's own
``decode`` on such frames, with CRC failures, truncation and signing mixed in."""

from __future__ import annotations

import hashlib
import struct

from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.mavlink import codec
from companion.mavlink.codec import MissionAck, MissionCount, MissionCurrent, Parser, Sender
from companion.core.model import MissionItem

KEY = bytes(range(32))


def reframe(frame: bytes, payload: bytes, *, key: bytes | None = None) -> bytes:
    """``frame`` (MAVLink 2) with its payload replaced by ``payload`` and the CRC (and, for a
    signed frame, the signature with ``key``) recomputed."""
    assert frame[0] == 0xFD
    signed = bool(frame[2] & 0x01)
    header = bytearray(frame[:10])
    header[1] = len(payload)
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    crc = mav.x25crc(bytes(header[1:]) + payload)
    crc.accumulate(bytes([mav.mavlink_map[msg_id].crc_extra]))
    body = bytes(header) + payload + struct.pack("<H", crc.crc)
    if not signed:
        return body
    sig_head = frame[-13:-6]  # link id + 6-byte timestamp
    assert key is not None
    return body + sig_head + hashlib.sha256(key + body + sig_head).digest()[:6]


def payload_of(frame: bytes) -> bytes:
    return frame[10:10 + frame[1]]


def encode(msg, **kw) -> bytes:
    return Sender(system_id=1, component_id=1, **kw).encode(msg)


def test_px4_mission_count_ack_current_with_unknown_extension_bytes_decode():
    # PX4 1.16: MISSION_COUNT 9 bytes (+opaque_id), MISSION_ACK 8 (+opaque_id), MISSION_CURRENT 10.
    count = encode(MissionCount(target_system=1, target_component=196, count=5))
    ack = encode(MissionAck(target_system=1, target_component=196, type=0))
    cur = encode(MissionCurrent(seq=2, total=7, mission_state=3))
    longer = [
        reframe(count, payload_of(count).ljust(5, b"\0") + b"\x11\x22\x33\x44"),
        reframe(ack, payload_of(ack).ljust(4, b"\0") + b"\xaa\xbb\xcc\xdd"),
        reframe(cur, payload_of(cur).ljust(6, b"\0") + b"\x01\x02\x03\x04"),
    ]
    assert [f[1] for f in longer] == [9, 8, 10]
    p = Parser()
    out = p.feed(b"".join(longer), end_of_datagram=True)
    assert [type(m) for m in out] == [MissionCount, MissionAck, MissionCurrent], p.stats
    assert out[0].count == 5 and out[1].type == 0 and (out[2].seq, out[2].total) == (2, 7)
    assert p.stats.errors() == 0


def test_mission_current_total_65535_means_no_mission():
    raw = encode(MissionCurrent(seq=0, total=0))
    frame = reframe(raw, struct.pack("<HH", 0, 65535))
    assert Parser().feed(frame)[0].total == 0


def test_zero_trimmed_payload_is_padded():
    item = MissionItem(seq=0, lat_deg=0.0, lon_deg=0.0, alt_m=0.0, frame=0, command=16, autocontinue=0)
    raw = encode(codec.MissionItemInt(target_system=0, target_component=0, item=item))
    assert raw[1] < mav.MAVLink_mission_item_int_message.unpacker.size  # pymavlink trimmed it already
    got = Parser().feed(reframe(raw, payload_of(raw)[:1]))  # trimmed even further, to one byte
    assert got and got[0].item.seq == 0 and got[0].item.command == 0


SAMPLES = [
    codec.Heartbeat(type=1, autopilot=12, base_mode=29, custom_mode=0x04040000, system_status=4),
    MissionCount(target_system=1, target_component=196, count=12),
    MissionAck(target_system=1, target_component=196, type=14),
    MissionCurrent(seq=3, total=9, mission_state=3),
    codec.MissionItemInt(target_system=1, target_component=196,
                         item=MissionItem(seq=4, lat_deg=47.3977421, lon_deg=8.5455941, alt_m=120.5, param4=1.5)),
    codec.GlobalPositionInt(time_boot_ms=99, lat_deg=47.39, lon_deg=8.54, alt_amsl_m=590.0, relative_alt_m=100.0),
    codec.AdsbVehicle(icao_address=0xA1B2C3, lat_deg=47.4, lon_deg=8.5, alt_m=600.0, callsign="X1", flags=3, tslc_s=2),
    codec.Statustext(severity=6, text="Mission: 3 WP"),
]

OPS = st.one_of(
    st.tuples(st.just("none")),
    st.tuples(st.just("extend"), st.binary(min_size=1, max_size=24)),
    st.tuples(st.just("trim"), st.integers(1, 40)),
    st.tuples(st.just("crc"), st.integers(0, 300)),
    st.tuples(st.just("truncate"), st.integers(1, 60)),
    st.tuples(st.just("sig"), st.integers(0, 5)),
)


def _mutate(frame: bytes, op: tuple, key: bytes | None) -> bytes:
    kind = op[0]
    if kind == "extend":
        return reframe(frame, payload_of(frame) + op[1], key=key)
    if kind == "trim":
        pl = payload_of(frame)
        return reframe(frame, pl[: max(0, len(pl) - op[1])], key=key)
    if kind == "crc":  # flip one bit of header/payload/CRC without fixing the CRC
        end = 12 + frame[1]
        b = bytearray(frame)
        b[1 + op[1] % (end - 1)] ^= 0x10
        return bytes(b)
    if kind == "truncate":
        return frame[: max(1, len(frame) - op[1])]
    if kind == "sig" and frame[2] & 1:
        b = bytearray(frame)
        b[-1 - op[1]] ^= 0x01
        return bytes(b)
    return frame


@settings(max_examples=300)
@given(case=st.lists(st.tuples(st.integers(0, len(SAMPLES) - 1), OPS), min_size=1, max_size=5),
       signed=st.booleans())
# found by a random (dev-profile) run: a signed frame cut by one byte, followed by another frame
@example(case=[(0, ("none",)), (5, ("truncate", 1)), (0, ("none",))], signed=True)
def test_our_decode_matches_pymavlinks_on_longer_shorter_corrupt_truncated_and_signed_frames(case, signed):
    key = KEY if signed else None
    sender = Sender(system_id=1, component_id=1, signing_key=key)
    sender.set_signing_time(1.8e9)
    # A datagram is cut short only at its end (UDP delivers whole datagrams; a short receive
    # buffer loses the tail). A frame truncated in the middle is not a thing the wire does, and
    # the frame-by-frame oracle cannot model it: the parser rightly reads the missing bytes from
    # the next frame, and a signed frame cut by one byte then verifies whenever the next frame's
    # magic byte equals the lost signature byte (1 in 256; the example above).
    last = len(case) - 1
    frames = [_mutate(sender.encode(SAMPLES[i]), op if op[0] != "truncate" or j == last else ("none",), key)
              for j, (i, op) in enumerate(case)]
    # The oracle: pymavlink's own decode, frame by frame, with the same key.
    oracle = mav.MAVLink(None)
    if key is not None:
        oracle.signing.secret_key = key
    expected = []
    for f in frames:
        try:
            pm = oracle.decode(bytearray(f))
        except Exception:  # noqa: BLE001 - pymavlink refuses it: so must we
            continue
        # pymavlink hands out an id it has no definition for (no CRC_EXTRA: unverifiable) as
        # "UNKNOWN_n"; we refuse those.
        if pm.get_msgId() in mav.mavlink_map:
            expected.append(codec._from_pymavlink(pm))
    got = Parser(signing_key=key).feed(b"".join(frames), end_of_datagram=True)
    assert got == expected
