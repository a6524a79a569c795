"""Codec: round trips with units, and a parser that survives garbage without losing packets."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.mavlink import codec
from companion.mavlink.codec import (
    AdsbVehicle,
    CommandLong,
    GenericMessage,
    GlobalPositionInt,
    Heartbeat,
    MissionItemInt,
    MissionItemLegacy,
    MissionRequestInt,
    Parser,
    Sender,
    Statustext,
    SysStatus,
)
from companion.core.model import MissionItem


def sender(**kw) -> Sender:
    return Sender(system_id=1, component_id=196, **kw)


SAMPLES = [
    Heartbeat(type=18, autopilot=8, system_status=4),
    GlobalPositionInt(time_boot_ms=1234, lat_deg=47.3977421, lon_deg=8.5455941, alt_amsl_m=588.123,
                      relative_alt_m=100.5, vn_mps=19.5, ve_mps=-0.25, vd_mps=1.0, heading_deg=359.99),
    AdsbVehicle(icao_address=0xA1B2C3, lat_deg=47.4, lon_deg=8.5, alt_m=600.0, heading_deg=180.0,
                hor_velocity_mps=40.0, ver_velocity_mps=-2.5, callsign="INTR1", emitter_type=19, flags=0x1F),
    MissionItemInt(target_system=1, target_component=1,
                   item=MissionItem(seq=7, lat_deg=-33.8688197, lon_deg=151.2092955, alt_m=123.25, param4=float("nan"))),
    codec.ObstacleDistance3d(obstacle_id=7, x_m=100.0, y_m=-50.0, z_m=-10.0, max_distance_m=10000.0),
    Statustext(severity=4, text="DAA: avoiding 0xA1B2C3"),
    SysStatus(voltage_battery_v=12.6, current_battery_a=None, battery_remaining_pct=None, load_pct=45.3),
    codec.set_message_interval(target_system=1, target_component=1, message_id=33, interval_s=0.2),
    codec.Collision(src=0, threat_id=0xA1B2C3, action=2, threat_level=2, time_to_minimum_delta_s=30.0,
                    altitude_minimum_delta_m=0.0, horizontal_minimum_delta_m=10.0),
    codec.HomePosition(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0),
    codec.MissionCurrent(seq=3, total=5, mission_state=3),
    codec.CommandAck(command=224, result=0),
    codec.Attitude(roll_rad=0.1, pitch_rad=-0.2, yaw_rad=3.0),
    codec.VfrHud(airspeed_mps=20.0, groundspeed_mps=19.0, heading_deg=90, throttle_pct=55, alt_m=100.0, climb_mps=0.5),
]


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (a != a and b != b) or abs(a - b) <= 1e-3 * max(1.0, abs(a))
    if isinstance(a, MissionItem):
        return a.same_content(b) and a.current == b.current
    if isinstance(a, tuple):
        return all(_close(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_preserves_fields_in_si_units(msg):
    out = Parser().feed(sender().encode(msg))
    assert len(out) == 1
    got = out[0]
    assert type(got) is type(msg) and (got.src_system, got.src_component) == (1, 196)
    for name in msg.__dataclass_fields__:
        if name in ("src_system", "src_component", "signed"):
            continue
        assert _close(getattr(msg, name), getattr(got, name)), (name, getattr(msg, name), getattr(got, name))


def test_degE7_conversion_is_exact_to_the_integer():
    it = MissionItem(seq=1, lat_deg=47.3977421, lon_deg=-122.0000001, alt_m=50.0)
    got = Parser().feed(sender().encode(MissionItemInt(target_system=1, target_component=1, item=it)))[0].item
    assert round(got.lat_deg * 1e7) == 473977421 and round(got.lon_deg * 1e7) == -1220000001


def test_legacy_mission_item_carries_float32_coordinates():
    it = MissionItem(seq=1, lat_deg=47.3977421, lon_deg=8.5455941, alt_m=50.0)
    got = Parser().feed(sender().encode(MissionItemLegacy(target_system=1, target_component=1, item=it)))[0]
    assert isinstance(got, MissionItemLegacy)
    assert abs(got.item.lat_deg - it.lat_deg) < 4e-6 and got.item.lat_deg != it.lat_deg


def test_encode_errors_are_named():
    with pytest.raises(codec.EncodeError, match="lat_deg"):
        sender().encode(GlobalPositionInt(lat_deg=float("nan"), lon_deg=0, alt_amsl_m=0, relative_alt_m=0))
    with pytest.raises(codec.EncodeError, match="at most 50"):
        sender().encode(Statustext(severity=4, text="x" * 51))


def test_sequence_numbers_wrap_and_ids_are_ours():
    s = sender()
    frames = [s.encode(Heartbeat(type=18, autopilot=8)) for _ in range(300)]
    assert frames[0][4] == 0 and frames[255][4] == 255 and frames[256][4] == 0
    assert s.seq == 300 % 256
    p = Parser()
    assert len(p.feed(b"".join(frames))) == 300 and p.stats.seq_gaps == 0
    p.feed(frames[5])  # replayed old frame: counted as a big backwards jump, not a loss
    assert p.stats.seq_gaps == 0


def test_fastcrc_is_the_crc_pymavlink_uses():
    assert codec.crc_implementation() == "fastcrc"


def stream(n: int = 50, seed: int = 0):
    rng = random.Random(seed)
    s = sender()
    s1 = Sender(system_id=1, component_id=196, mavlink1=True)
    msgs, frames = [], []
    for i in range(n):
        m = SAMPLES[rng.randrange(len(SAMPLES))]
        if isinstance(m, (AdsbVehicle, codec.ObstacleDistance3d, codec.HomePosition)) or rng.random() < 0.7:
            frames.append(s.encode(m))
        else:
            frames.append(s1.encode(m))  # MAVLink 1 mixed in
        msgs.append(type(m))
    return msgs, frames


def test_garbage_between_packets_never_loses_a_packet():
    rng = random.Random(42)
    kinds, frames = stream(200)
    data = bytearray()
    for f in frames:
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
        if rng.random() < 0.3:
            junk += b"\xfd" + bytes(rng.randrange(256) for _ in range(5))  # false v2 start marker
        if rng.random() < 0.2:
            junk += b"\xfe\x09"  # false v1 start marker
        data += junk + f
    data += frames[0]  # a trailing packet flushes any false start at the end
    p = Parser()
    out = []
    i = 0
    while i < len(data):  # random chunking, like serial reads
        k = rng.randrange(1, 64)
        out += p.feed(bytes(data[i : i + k]))
        i += k
    assert [type(m) for m in out] == kinds + [kinds[0]]
    assert p.stats.garbage_bytes > 0 and p.stats.messages == len(kinds) + 1


def test_bad_crc_and_truncated_frames_are_counted_and_skipped():
    s = sender()
    good = [s.encode(Heartbeat(type=18, autopilot=8)) for _ in range(3)]
    corrupt = bytearray(s.encode(CommandLong(target_system=1, target_component=1, command=400)))
    corrupt[12] ^= 0xFF
    truncated = s.encode(MissionRequestInt(target_system=1, target_component=1, seq=1))[:-4]
    p = Parser()
    out = p.feed(good[0] + bytes(corrupt) + good[1] + truncated + good[2])
    assert [type(m) for m in out] == [Heartbeat, Heartbeat, Heartbeat]
    assert p.stats.bad_crc >= 2


def test_unknown_message_id_is_counted_never_consumed():
    s = sender()
    hb = s.encode(Heartbeat(type=18, autopilot=8))
    fake = bytearray(hb)
    fake[7:10] = (0x123456).to_bytes(3, "little")  # an id no dialect has
    p = Parser()
    out = p.feed(bytes(fake[:-1]) + hb)  # the bogus frame claims bytes that belong to hb
    assert [type(m) for m in out] == [Heartbeat] and p.stats.unknown_id == 1


def test_valid_but_unmapped_messages_pass_through_as_generic():
    from pymavlink.dialects.v20 import ardupilotmega as m  # test-only: craft a foreign message

    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = m.MAVLink_system_time_message(123456, 789).pack(mav)
    out = Parser().feed(raw)
    assert isinstance(out[0], GenericMessage) and out[0].name == "SYSTEM_TIME" and out[0].get("time_boot_ms") == 789


@settings(max_examples=200, deadline=None)
@given(junk=st.binary(max_size=600), split=st.integers(min_value=1, max_value=700))
def test_any_garbage_prefix_then_good_packets_all_decode(junk, split):
    s = sender()
    good = b"".join(s.encode(Heartbeat(type=18, autopilot=8)) for _ in range(20))
    data = junk + good
    p = Parser()
    out = p.feed(data[:split]) + p.feed(data[split:])
    hbs = [m for m in out if isinstance(m, Heartbeat) and m.src_component == 196]
    # Random junk could, with negligible probability, contain a CRC-valid frame; it can never
    # hide one of ours: at most the 280 bytes after the last false start are still buffered,
    # and here 20 packets follow, so at least the last ones must come out.
    assert len(hbs) >= 20 - (280 // len(good[: len(good) // 20]) + 1)
    assert p.buffered <= 280


def test_signing_accepts_signed_rejects_unsigned_and_wrong_key():
    key = bytes(range(32))
    signed = Sender(system_id=1, component_id=196, signing_key=key)
    signed.set_signing_time(1.7e9)
    p = Parser(signing_key=key)
    p.set_signing_time(1.7e9)
    a = signed.encode(Heartbeat(type=18, autopilot=8))
    out = p.feed(a)
    assert len(out) == 1 and out[0].signed
    assert p.feed(sender().encode(Heartbeat(type=18, autopilot=8))) == []
    assert p.stats.unsigned_rejected == 1
    wrong = Sender(system_id=1, component_id=196, signing_key=bytes(32))
    wrong.set_signing_time(1.7e9)
    assert p.feed(wrong.encode(Heartbeat(type=18, autopilot=8))) == []
    assert p.stats.bad_signature == 1
    assert p.feed(a) == []  # replay of an old timestamp
    # an unsigned RADIO_STATUS is allowed when listed
    from pymavlink.dialects.v20 import ardupilotmega as m

    radio = m.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7).pack(m.MAVLink(None, 51, 68))
    q = Parser(signing_key=key, allow_unsigned_ids=frozenset({109}))
    assert len(q.feed(radio)) == 1


def test_signing_key_file_formats():
    key = bytes(range(32))
    assert codec.parse_signing_key(key) == key
    assert codec.parse_signing_key(key.hex().encode() + b"\n") == key
    with pytest.raises(ValueError, match="keyfile: expected 32 raw bytes or 64 hex"):
        codec.parse_signing_key(b"short", source="keyfile")


def test_the_wire_numbers_typed_in_messages_are_the_dialects() -> None:
    # companion.mavlink.messages types MAVLink numbers once, without pymavlink; they must be the
    # ardupilotmega dialect's own values.
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from companion.mavlink import messages

    names = [n for n in vars(messages) if n.startswith(("MAV_", "ADSB_")) and n != "MAV_CMD_IDS"]
    assert len(names) >= 50
    for name in names:
        assert getattr(messages, name) == getattr(mav, name), name
    known = {k for k, v in mav.enums["MAV_CMD"].items() if not v.name.endswith("_ENUM_END")}
    assert messages.MAV_CMD_IDS == known
    for code, entry in mav.enums["MAV_MISSION_RESULT"].items():
        if not entry.name.endswith("_ENUM_END"):
            assert messages.mission_result_name(code) == entry.name
    for code, entry in mav.enums["MAV_RESULT"].items():
        if not entry.name.endswith("_ENUM_END"):
            assert messages.command_result_name(code) == entry.name
    assert messages.mission_result_name(99) == "code 99"
