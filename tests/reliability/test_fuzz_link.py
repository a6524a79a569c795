"""Hostile bytes on the link: random data, truncated frames, bad CRCs, MAVLink 1 and 2 mixed,
unknown ids, bad flags. The codec and the link must decode every valid packet that travels with
the garbage, count what they skipped, and never raise or stall."""

from __future__ import annotations

import asyncio
import socket
import time

from companion.runtime.bus import Bus
from companion.mavlink.codec import Heartbeat, Parser, Sender
from companion.runtime.link import Connection
from tests.fakes.fuzz import MUTATIONS, Fuzzer

N_CODEC = 100_000
N_LINK = 20_000


def marker(k: int, sender: Sender) -> bytes:
    """A valid packet that says which one it is (custom_mode = k)."""
    return sender.encode(Heartbeat(type=1, autopilot=3, custom_mode=k, system_status=4))


def run_codec_fuzz(n: int, *, seed: int, datagrams: bool, key: bytes | None) -> tuple[list[int], list[int], Parser, Fuzzer, int, float]:
    """Feed ``n`` mutated datagrams, one valid marker packet after every fourth (MAVLink 1
    and 2 alternating; signed when ``key``). Returns (sent, decoded markers, parser, fuzzer,
    max buffered bytes, seconds)."""
    fz = Fuzzer(seed=seed, signing_key=key or bytes(range(32)))
    v2 = Sender(system_id=1, component_id=1, signing_key=key)
    v1 = Sender(system_id=1, component_id=1, mavlink1=True)
    if key is not None:
        v2.set_signing_time(1.7e9)
    parser = Parser(signing_key=key)
    if key is not None:
        parser.set_signing_time(1.7e9 - 10)
    sent: list[int] = []
    got: list[int] = []
    max_buffer = 0

    def feed(data: bytes) -> None:
        for m in parser.feed(data, end_of_datagram=datagrams):
            if isinstance(m, Heartbeat) and m.custom_mode >= 1_000_000:
                got.append(m.custom_mode)

    t0 = time.perf_counter()
    for i in range(n):
        feed(fz.datagram())
        max_buffer = max(max_buffer, parser.buffered)
        if i % 4 == 3:  # valid traffic continues: one real packet per four hostile ones
            k = 1_000_000 + i
            sent.append(k)
            feed(marker(k, v1 if (i % 8 == 7 and key is None) else v2))
    for j in range(3):  # a stream may hold the last packet back until more bytes arrive
        feed(marker(10 + j, v2))
    return sent, got, parser, fz, max_buffer, time.perf_counter() - t0


def test_codec_decodes_all_valid_traffic_among_100k_mutated_datagrams() -> None:
    sent, got, parser, fz, max_buffer, elapsed = run_codec_fuzz(N_CODEC, seed=8, datagrams=True, key=None)
    st = parser.stats
    print(f"\ncodec fuzz (datagrams): {N_CODEC} mutated datagrams ({dict(fz.counts)}) + {len(sent)} valid "
          f"in {elapsed:.1f} s; valid decoded {len(set(got) & set(sent))}/{len(sent)}; garbage bytes "
          f"{st.garbage_bytes}, bad CRC {st.bad_crc}, bad frames {st.bad_frames}, unknown ids {st.unknown_id}, "
          f"truncated bytes {st.truncated_bytes}, decode errors {st.decode_errors}")
    assert got == sent  # every valid packet, exactly once, in order, none held back
    assert all(fz.counts[m] > 0 for m in MUTATIONS)
    assert st.bad_crc > 1000 and st.unknown_id > 1000 and st.garbage_bytes > 1_000_000
    assert max_buffer == 0  # nothing is carried over from one datagram to the next


def test_codec_stream_with_signing_key_decodes_all_signed_traffic() -> None:
    """A byte stream (serial, TCP): no datagram boundaries; with a key every signature is
    checked, so even frames cut inside their signature cannot hide the packet behind them."""
    key = bytes(range(100, 132))
    n = N_CODEC // 4
    sent, got, parser, fz, max_buffer, elapsed = run_codec_fuzz(n, seed=11, datagrams=False, key=key)
    st = parser.stats
    print(f"\ncodec fuzz (signed stream): {n} mutated + {len(sent)} valid in {elapsed:.1f} s; decoded "
          f"{len(set(got) & set(sent))}/{len(sent)}; unsigned refused {st.unsigned_rejected}, bad signature "
          f"{st.bad_signature}, max buffer {max_buffer} B")
    assert sorted(set(got) & set(sent)) == sent and got == sorted(got)
    assert st.unsigned_rejected > 50 and st.bad_signature > 500
    assert max_buffer <= 4 * 280  # bounded: at most one false frame's worth is ever waited for


def test_link_decodes_all_valid_traffic_among_mutated_datagrams_over_udp() -> None:
    """The same over a real loopback socket into ``companion.runtime.link.Connection`` (udpin, port 0),
    with MAVLink 1 and 2 valid packets interleaved with the garbage from the same peer."""

    async def go() -> None:
        bus = Bus()
        conn = Connection("udpin:127.0.0.1:0", system_id=1, component_id=196, bus=bus)
        await conn.open()
        port = int(conn.local_url().rsplit(":", 1)[1])
        sub = bus.subscribe([Heartbeat], maxsize=100_000)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.setblocking(False)
        fz = Fuzzer(seed=9)
        v2 = Sender(system_id=1, component_id=1)
        v1 = Sender(system_id=1, component_id=1, mavlink1=True)
        sent = []
        datagrams = 0

        async def caught_up() -> None:
            # Flow control, so that the kernel's socket buffer never overflows: any valid packet
            # missing at the end was lost by the link code, not by the loopback interface.
            deadline = time.monotonic() + 5.0
            while conn.transport.stats.chunks_in < datagrams and time.monotonic() < deadline:
                await asyncio.sleep(0.0005)

        try:
            for i in range(N_LINK):
                tx.sendto(fz.datagram(), ("127.0.0.1", port))
                datagrams += 1
                if i % 4 == 3:
                    k = 1_000_000 + i
                    sent.append(k)
                    tx.sendto(marker(k, v1 if i % 8 == 7 else v2), ("127.0.0.1", port))
                    datagrams += 1
                if i % 64 == 63:
                    await caught_up()
            await caught_up()
            assert conn.transport.stats.chunks_in == datagrams
            deadline = time.monotonic() + 10.0
            got: list[int] = []
            while time.monotonic() < deadline:
                got += [m.custom_mode for m in sub.drain() if m.custom_mode >= 1_000_000]
                if len(set(got) & set(sent)) == len(sent):
                    break
                await asyncio.sleep(0.05)
            totals = conn.parser_totals()
            print(f"\nlink fuzz: {N_LINK} mutated + {len(sent)} valid datagrams over UDP; valid decoded "
                  f"{len(set(got) & set(sent))}/{len(sent)}; parser {totals}")
            assert sorted(set(got) & set(sent)) == sent
            assert totals["bad_crc"] > 100 and totals["garbage_bytes"] > 100_000
        finally:
            tx.close()
            conn.close()

    asyncio.run(go())


def test_frame_cut_inside_its_signature_does_not_swallow_the_next_datagram() -> None:
    """Found by the fuzz test: without datagram boundaries, a signed frame cut short inside its
    13-byte signature (which cannot be checked without a key) took the next packet's first
    bytes as its signature, and the next packet was lost."""
    signed = Sender(system_id=1, component_id=1, signing_key=bytes(32))
    signed.set_signing_time(1.7e9)
    cut = signed.encode(Heartbeat(type=1, autopilot=3))[:-5]
    nxt = marker(1_000_001, Sender(system_id=1, component_id=1))
    p = Parser()
    assert p.feed(cut, end_of_datagram=True) == [] and p.stats.truncated_bytes > 0
    assert [m.custom_mode for m in p.feed(nxt, end_of_datagram=True)] == [1_000_001]
