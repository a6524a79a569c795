"""The traffic fast path (companion.mavlink.fast_traffic) decodes exactly what the general path
(pymavlink's decode) does: messages, counters, sequence bookkeeping, buffered bytes.

Property tests build byte streams by hand (not with our Sender, so that every field value, zero
truncation, longer payloads, MAVLink 1, signatures and unknown flags occur) and feed the same
chunks to ``Parser()`` and ``Parser(fast_traffic=False)``. Deterministic in CI through the
``ci`` Hypothesis profile (tests/conftest.py: ``derandomize=True`` when ``CI`` is set).
"""

from __future__ import annotations

import dataclasses
import math
import struct

from fastcrc.crc16 import mcrf4xx
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.mavlink import codec, fast_traffic
from companion.mavlink.codec import AdsbVehicle, GlobalPositionInt, Heartbeat, ObstacleDistance3d, Parser, Sender

ADSB_ID, OBST3D_ID = 246, 11037
ADSB_FMT, OBST3D_FMT = struct.Struct("<IiiiHHhHHB9sBB"), struct.Struct("<IfffffHBB")
#: CRC extras from the MAVLink message definitions (common.xml), independent of pymavlink.
CRC_EXTRA = {ADSB_ID: 184, OBST3D_ID: 130, 0: 50}

# ---------------------------------------------------------------------------------------------
# Frame building


def _crc(body: bytes, extra: int) -> bytes:
    return struct.pack("<H", mcrf4xx(bytes((extra,)), mcrf4xx(body)))


def frame_v2(msg_id: int, payload: bytes, *, seq: int = 0, sysid: int = 1, compid: int = 1, incompat: int = 0,
             compat: int = 0, trim: bool = True, extra: int | None = None, signature: bytes = b"",
             bad_crc: bool = False) -> bytes:
    """A MAVLink 2 frame; ``trim``: drop trailing zero bytes (MAVLink 2 zero truncation)."""
    if trim:
        payload = payload.rstrip(b"\x00")
    hdr = struct.pack("<BBBBBBB", len(payload), incompat, compat, seq, sysid, compid, msg_id & 0xFF) + \
        struct.pack("<H", msg_id >> 8)
    crc = bytearray(_crc(hdr + payload, CRC_EXTRA[msg_id] if extra is None else extra))
    if bad_crc:
        crc[0] ^= 0x5A
    return b"\xfd" + hdr + payload + bytes(crc) + signature


def frame_v1(msg_id: int, payload: bytes, *, seq: int = 0, sysid: int = 1, compid: int = 1,
             bad_crc: bool = False) -> bytes:
    hdr = struct.pack("<BBBBB", len(payload), seq, sysid, compid, msg_id)
    crc = bytearray(_crc(hdr + payload, CRC_EXTRA[msg_id]))
    if bad_crc:
        crc[1] ^= 0xA5
    return b"\xfe" + hdr + payload + bytes(crc)


u8, u16, u32 = (st.integers(0, 2**k - 1) for k in (8, 16, 32))
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)
#: float32 values (struct 'f' round trip), NaN, infinities and signed zeros included.
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


def _extreme(ints: st.SearchStrategy[int], lo: int, hi: int) -> st.SearchStrategy[int]:
    return st.one_of(st.sampled_from([lo, hi, 0, 1]), ints)


adsb_payloads = st.builds(
    lambda *v: ADSB_FMT.pack(*v),
    _extreme(u32, 0, 2**32 - 1), _extreme(i32, -(2**31), 2**31 - 1), _extreme(i32, -(2**31), 2**31 - 1),
    _extreme(i32, -(2**31), 2**31 - 1), _extreme(u16, 0, 65535), _extreme(u16, 0, 65535),
    _extreme(i16, -(2**15), 2**15 - 1), _extreme(u16, 0, 65535), _extreme(u16, 0, 65535), u8,
    st.one_of(st.binary(min_size=9, max_size=9), st.sampled_from([b"INTR1\x00\x00\x00\x00", b"\x00" * 9,
                                                                 b"\xff\xfe" + b"A" * 7, b"AB\x00CD\x00\x00\x00\x00"])),
    u8, u8)
obst3d_payloads = st.builds(lambda *v: OBST3D_FMT.pack(*v), u32, f32, f32, f32, f32, f32, u16, u8, u8)


@st.composite
def pieces(draw: st.DrawFn) -> bytes:
    """One piece of a stream: a traffic frame in one of its forms, another message, or noise."""
    kind = draw(st.sampled_from(["adsb2", "adsb2", "obst2", "obst2", "adsb1", "other", "garbage"]))
    seq, sysid, compid = draw(u8), draw(st.sampled_from([1, 1, 2, 255])), draw(st.sampled_from([1, 1, 196, 0]))
    if kind == "garbage":
        noise = st.sampled_from([b"\xfd", b"\xfe", b"\xfd\x26\x00", b"\xfe\x05"])  # false starts
        return draw(st.one_of(st.binary(max_size=40), noise))
    if kind == "other":
        s = Sender(system_id=sysid or 1, component_id=compid)
        msg = draw(st.sampled_from([Heartbeat(type=1, autopilot=3),
                                    GlobalPositionInt(lat_deg=47.4, lon_deg=8.5, alt_amsl_m=500.0, relative_alt_m=12.0,
                                                      heading_deg=None)]))
        return s.encode(msg)
    bad_crc = draw(st.booleans()) and draw(st.booleans())
    if kind == "adsb1":
        payload = draw(adsb_payloads)
        cut = draw(st.sampled_from([38, 38, 38, 37, 20, 1, 0]))  # short MAVLink 1 payloads; 0 is a bad frame
        return frame_v1(ADSB_ID, payload[:cut], seq=seq, sysid=sysid, compid=compid, bad_crc=bad_crc)
    msg_id = ADSB_ID if kind == "adsb2" else OBST3D_ID
    payload = draw(adsb_payloads if kind == "adsb2" else obst3d_payloads)
    form = draw(st.sampled_from(["trim", "trim", "full", "longer", "signed", "flags", "shorter"]))
    if form == "longer":  # a newer dialect's extension fields
        return frame_v2(msg_id, payload + draw(st.binary(min_size=1, max_size=8)), seq=seq, sysid=sysid,
                        compid=compid, trim=False, bad_crc=bad_crc)
    if form == "shorter":  # cut anywhere, not only zeros: the CRC covers what was sent
        return frame_v2(msg_id, payload[: draw(st.integers(0, len(payload)))], seq=seq, sysid=sysid,
                        compid=compid, trim=False, bad_crc=bad_crc)
    if form == "signed":
        return frame_v2(msg_id, payload, seq=seq, sysid=sysid, compid=compid, incompat=0x01,
                        signature=draw(st.binary(min_size=13, max_size=13)), bad_crc=bad_crc)
    if form == "flags":
        return frame_v2(msg_id, payload, seq=seq, sysid=sysid, compid=compid,
                        incompat=draw(st.sampled_from([2, 4, 0x80])), bad_crc=bad_crc)
    return frame_v2(msg_id, payload, seq=seq, sysid=sysid, compid=compid, trim=form == "trim",
                    compat=draw(st.sampled_from([0, 0, 1])), bad_crc=bad_crc)


def _observed(p: Parser, out: list) -> tuple:
    # repr, not ==: NaN fields (OBSTACLE_DISTANCE_3D floats) never compare equal to themselves.
    return ([(type(m).__name__, repr(m)) for m in out], vars(p.stats), dict(p._last_seq), p.buffered)


def _both(chunks: list[bytes], *, datagrams: bool, **kw: object) -> tuple[tuple, tuple]:
    fast, general = Parser(**kw), Parser(fast_traffic=False, **kw)  # type: ignore[arg-type]
    out_f, out_g = [], []
    for c in chunks:
        out_f += fast.feed(c, end_of_datagram=datagrams)
        out_g += general.feed(c, end_of_datagram=datagrams)
    return _observed(fast, out_f), _observed(general, out_g)


def _split(data: bytes, cuts: list[int]) -> list[bytes]:
    idx = sorted({min(len(data), c) for c in cuts})
    out, prev = [], 0
    for k in idx:
        out.append(data[prev:k])
        prev = k
    out.append(data[prev:])
    return out


# ---------------------------------------------------------------------------------------------
# Properties

PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(st.lists(pieces(), min_size=1, max_size=25), st.lists(st.integers(0, 2000), max_size=8))
def test_a_byte_stream_decodes_identically_however_it_is_chunked(parts: list[bytes], cuts: list[int]) -> None:
    """Serial/TCP: frames split across reads anywhere, garbage between them."""
    data = b"".join(parts)
    fast, general = _both(_split(data, cuts), datagrams=False)
    assert fast == general


@PROPERTY
@given(st.lists(st.lists(pieces(), min_size=1, max_size=12), min_size=1, max_size=6),
       st.lists(st.integers(0, 60), max_size=6))
def test_datagrams_decode_identically_including_cut_short_frames(grams: list[list[bytes]], cut: list[int]) -> None:
    """UDP: each datagram whole frames, some cut short at the end (discarded, counted)."""
    chunks = []
    for k, g in enumerate(grams):
        d = b"".join(g)
        if k < len(cut) and cut[k]:
            d = d[: max(0, len(d) - cut[k])]
        chunks.append(d)
    fast, general = _both(chunks, datagrams=True)
    assert fast == general


@settings(max_examples=50, deadline=None)
@given(st.lists(pieces(), min_size=1, max_size=10))
def test_with_a_signing_key_every_frame_takes_the_general_path(parts: list[bytes]) -> None:
    fast, general = _both([b"".join(parts)], datagrams=True, signing_key=bytes(range(32)))
    assert fast == general


@settings(max_examples=100, deadline=None)
@given(adsb_payloads, st.integers(1, 255), st.integers(0, 255))
def test_every_valid_adsb_frame_decodes_on_the_fast_path_too(payload: bytes, sysid: int, compid: int) -> None:
    """Not merely equal: a valid frame is decoded (not dropped by both paths alike)."""
    data = frame_v2(ADSB_ID, payload, sysid=sysid, compid=compid) + frame_v1(ADSB_ID, payload, seq=1, sysid=sysid,
                                                                              compid=compid)
    fast, general = _both([data], datagrams=True)
    assert fast == general
    assert len(fast[0]) == 2 and fast[1]["messages"] == 2 and fast[1]["bad_crc"] == 0


def test_the_fast_path_really_runs() -> None:
    """A stream of traffic frames is decoded without pymavlink's decode (which we poison)."""
    p = Parser()
    p._mav.decode = None  # type: ignore[assignment]  # any general-path decode would raise
    s = Sender(system_id=1, component_id=1)
    data = b"".join(s.encode(m) for m in (AdsbVehicle(icao_address=1, lat_deg=1.0, lon_deg=2.0, flags=3),
                                          ObstacleDistance3d(obstacle_id=3, x_m=1.0, y_m=2.0, z_m=-3.0)))
    out = p.feed(data, end_of_datagram=True)
    assert [type(m) for m in out] == [AdsbVehicle, ObstacleDistance3d]
    assert p.stats.decode_errors == 0 and p.stats.messages == 2


def test_signed_and_flagged_frames_are_left_to_the_general_path() -> None:
    table = fast_traffic.prepare(codec.FAST_TRAFFIC_SPECS)
    payload = ADSB_FMT.pack(0xABCDEF, 1, 2, 3, 4, 5, 6, 3, 0, 0, b"X" * 9, 1, 0)
    for data in (frame_v2(ADSB_ID, payload, incompat=1, signature=bytes(13)), frame_v2(ADSB_ID, payload, incompat=2),
                 frame_v2(ADSB_ID, payload)[:-1], frame_v1(ADSB_ID, b""), frame_v2(0, bytes(9))):
        st_ = codec.ParserStats()
        out: list = []
        assert fast_traffic.scan(bytearray(data), 0, table, st_, {}, out) == 0
        assert not out and st_ == codec.ParserStats()


def test_sequence_gaps_and_sources_are_tracked_across_both_paths() -> None:
    """Traffic (fast) and other messages (general) of one sender share its sequence count."""
    s = Sender(system_id=7, component_id=1)
    frames = [s.encode(AdsbVehicle(icao_address=5, lat_deg=1.0, lon_deg=1.0, flags=3)),
              s.encode(Heartbeat(type=1, autopilot=3))]
    s.encode(Heartbeat(type=1, autopilot=3))  # lost
    frames.append(s.encode(AdsbVehicle(icao_address=5, lat_deg=1.0, lon_deg=1.0, flags=3)))
    p = Parser()
    out = p.feed(b"".join(frames), end_of_datagram=True)
    assert [m.src_system for m in out] == [7, 7, 7] and p.stats.seq_gaps == 1 and p._last_seq == {(7, 1): 3}


# ---------------------------------------------------------------------------------------------
# Reference values: the scalings, the CRC extras


def test_adsb_scalings_reference_values() -> None:
    payload = ADSB_FMT.pack(0xA1B2C3, 473977420, -85455940, 588123, 35999, 4050, -250, 0x1F, 7700, 1,
                            b"INTR1\x00\x00\x00\x00", 14, 3)
    for data in (frame_v2(ADSB_ID, payload, sysid=1, compid=1), frame_v1(ADSB_ID, payload, sysid=1, compid=1)):
        for p in (Parser(), Parser(fast_traffic=False)):
            (m,) = p.feed(data, end_of_datagram=True)
            assert m == AdsbVehicle(src_system=1, src_component=1, icao_address=0xA1B2C3, lat_deg=47.397742,
                                    lon_deg=-8.545594, altitude_type=1, alt_m=588.123, heading_deg=359.99,
                                    hor_velocity_mps=40.5, ver_velocity_mps=-2.5, callsign="INTR1", emitter_type=14,
                                    tslc_s=3, flags=0x1F, squawk=7700)
            # Built without the dataclass __init__: every field is there, and it equals one built with it.
            rebuilt = AdsbVehicle(**{f.name: getattr(m, f.name) for f in dataclasses.fields(AdsbVehicle)})
            assert m == rebuilt and hash(m) == hash(rebuilt) and repr(m) == repr(rebuilt)


def test_adsb_zero_truncated_payload_is_padded_with_zeros() -> None:
    payload = ADSB_FMT.pack(0x123456, 10, 20, 30, 0, 0, 0, 0, 0, 0, b"\x00" * 9, 0, 0)
    data = frame_v2(ADSB_ID, payload)
    assert len(data) == 12 + 13  # the 25 trailing zero bytes of the 38 are trimmed
    for p in (Parser(), Parser(fast_traffic=False)):
        (m,) = p.feed(data, end_of_datagram=True)
        got = (m.icao_address, m.lat_deg, m.lon_deg, m.alt_m, m.callsign, m.flags)
        assert got == (0x123456, 1e-6, 2e-6, 0.03, "", 0)


def test_obstacle_distance_3d_reference_values() -> None:
    payload = OBST3D_FMT.pack(123456, 100.5, -50.25, -10.0, 0.5, 10000.0, 77, 3, 1)
    for p in (Parser(), Parser(fast_traffic=False)):
        (m,) = p.feed(frame_v2(OBST3D_ID, payload, sysid=1, compid=196), end_of_datagram=True)
        assert m == ObstacleDistance3d(src_system=1, src_component=196, time_boot_ms=123456, sensor_type=3, frame=1,
                                       obstacle_id=77, x_m=100.5, y_m=-50.25, z_m=-10.0, min_distance_m=0.5,
                                       max_distance_m=10000.0)


def test_obstacle_floats_keep_nan_and_float32_values() -> None:
    payload = OBST3D_FMT.pack(0, math.nan, 0.1, -math.inf, 0.0, 0.0, 1, 0, 1)
    (m,) = Parser().feed(frame_v2(OBST3D_ID, payload), end_of_datagram=True)
    assert math.isnan(m.x_m) and m.y_m == struct.unpack("<f", struct.pack("<f", 0.1))[0] and m.z_m == -math.inf


def test_fast_table_matches_the_dialect_and_the_spec() -> None:
    specs = codec.FAST_TRAFFIC_SPECS
    assert set(specs) == {ADSB_ID, OBST3D_ID}
    assert specs[ADSB_ID].crc_extra == CRC_EXTRA[ADSB_ID] and specs[OBST3D_ID].crc_extra == CRC_EXTRA[OBST3D_ID]
    assert specs[ADSB_ID].unpacker.format == ADSB_FMT.format and specs[OBST3D_ID].unpacker.format == OBST3D_FMT.format
    assert specs[ADSB_ID].mavlink1 and not specs[OBST3D_ID].mavlink1


def test_wrong_crc_extra_is_a_crc_failure_on_both_paths() -> None:
    payload = ADSB_FMT.pack(1, 2, 3, 4, 5, 6, 7, 3, 0, 0, b"A" * 9, 0, 0)
    fast, general = _both([frame_v2(ADSB_ID, payload, extra=0)], datagrams=True)
    assert fast == general and fast[1]["bad_crc"] == 1 and not fast[0]
