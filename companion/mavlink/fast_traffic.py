"""The traffic fast path of :class:`companion.mavlink.codec.Parser`: ADSB_VEHICLE and
OBSTACLE_DISTANCE_3D frames decoded straight from the receive buffer with one ``struct`` unpack,
without pymavlink.

Why: traffic is the flood on a companion link (hundreds of ADS-B reports a second from a busy
receiver), and pymavlink's ``decode`` plus our generic frame scan cost several times what the
rest of the ingest path does. This module holds only the framing (the header layout, the
CRC-16/MCRF4XX with the message's CRC extra via ``fastcrc``, MAVLink 2 zero-truncation): the
field layouts, CRC extras and the wire scalings come from the codec (its ``FAST_TRAFFIC_SPECS``,
:class:`TrafficSpec` entries built from the pymavlink dialect), which stays the only pymavlink
importer and the one place where scalings live.

The contract: for every frame it decodes, :func:`scan` does exactly what the codec's general
path would do (same message, same counters, same sequence bookkeeping), and it hands every frame
it is not sure about back to the general path *without consuming it*. It decodes only:

* MAVLink 2 frames with incompat flags 0 (so never signed frames nor unknown flags) of a fast id;
* MAVLink 1 frames of a fast id whose payload length is 1..full (the general path calls other
  lengths bad frames);
* frames wholly in the buffer (an incomplete frame is the general path's: it waits or, at the end
  of a datagram, discards);

and only on a parser without a signing key (with a key every frame needs the signature check or
the unsigned-allowed rule, which are the general path's). A frame whose CRC does not verify is
counted in ``bad_crc`` and skipped by one byte, as the general path does. Tests
(``tests/link/test_traffic_fast_path.py``) decode random streams both ways and compare.

Sans-I/O: no sockets, no clocks.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, Protocol

from fastcrc.crc16 import mcrf4xx

__all__ = ["STX_V1", "STX_V2", "FastTable", "TrafficSpec", "check_fields", "prepare", "scan"]

STX_V1 = 0xFE
STX_V2 = 0xFD


class _Stats(Protocol):
    """The :class:`companion.mavlink.codec.ParserStats` counters this module touches."""

    messages: int
    bad_crc: int
    decode_errors: int
    seq_gaps: int


@dataclass(frozen=True, kw_only=True)
class TrafficSpec:
    """How to decode one message id on the fast path.

    ``unpacker`` is the payload's wire layout (fields in wire order, ``payload_len`` bytes);
    ``build(values, src_system, src_component)`` turns the unpacked tuple into the domain
    message (the codec's scalings); ``mavlink1``: the id fits a MAVLink 1 header (< 256)."""

    msg_id: int
    crc_extra: int
    unpacker: struct.Struct
    build: Callable[[tuple[Any, ...], int, int], Any]

    @property
    def payload_len(self) -> int:
        return self.unpacker.size

    @property
    def mavlink1(self) -> bool:
        return self.msg_id < 256


def check_fields(cls: type, names: tuple[str, ...]) -> None:
    """Check that the frozen dataclass ``cls`` may be built by installing its instance dict
    (``obj = object.__new__(cls); object.__setattr__(obj, "__dict__", {...})``) with keys
    ``names``; raises TypeError otherwise.

    Why build that way: a frozen dataclass's ``__init__`` parses keyword arguments and sets each
    field through ``object.__setattr__``, several microseconds for the 16 fields of an
    ADSB_VEHICLE, more than decoding its frame. The dict gives an equal object (``==``,
    ``hash``, ``repr`` read the fields) in a fraction of that. Allowed only for classes without
    ``__post_init__`` or slots, and ``names`` must be exactly the fields: a field added to the
    class later must fail at import, not be silently missing. The codec's traffic builders and
    :mod:`companion.mavlink.traffic_reports` use it."""
    if getattr(cls, "__post_init__", None) is not None or "__slots__" in cls.__dict__:
        raise TypeError(f"{cls.__name__}: a dict-built dataclass needs no __post_init__ and no slots")
    expected = {f.name for f in fields(cls)}
    if set(names) != expected or len(names) != len(expected):
        raise TypeError(f"{cls.__name__}: builder fields {sorted(names)} != dataclass fields {sorted(expected)}")


_ZEROS = bytes(255)
#: MAVLink 2 header: STX, payload length, incompat flags, compat flags, seq, system, component,
#: message id (24 bits, little-endian: low 16 bits, high 8 bits).
_HDR_V2 = struct.Struct("<BBBBBBBHB").unpack_from

#: msg id -> (CRC extra as one byte, unpacker, payload length, build, MAVLink 1 allowed): the
#: :class:`TrafficSpec` fields :func:`scan` needs, unpacked once.
FastTable = dict[int, tuple[bytes, struct.Struct, int, Callable[[tuple[Any, ...], int, int], Any], bool]]


def prepare(specs: dict[int, TrafficSpec]) -> FastTable:
    """The table :func:`scan` takes."""
    return {mid: (bytes((s.crc_extra,)), s.unpacker, s.payload_len, s.build, s.mavlink1) for mid, s in specs.items()}



def scan(
    buf: bytearray,
    i: int,
    table: FastTable,
    stats: _Stats,
    last_seq: dict[tuple[int, int], int],
    out: list[Any],
) -> int:
    """Decode the run of fast-path frames that starts at ``buf[i]``; returns the index of the
    first byte it did not consume (``i`` itself when the frame there is not for the fast path).

    ``table`` from :func:`prepare`. Appends the decoded messages to ``out`` and updates ``stats``
    (``messages``, ``bad_crc``, ``seq_gaps``; ``decode_errors`` should a builder ever fail) and
    ``last_seq`` exactly as the general path does.
    Stops at the first byte that is not the start of a complete, unsigned fast-id frame, and
    right after a CRC failure (the bytes after a false start are the general scan's to count)."""
    n = len(buf)
    get = table.get
    last_get = last_seq.get
    decoded = gaps = 0  # written back to stats once, at the end
    while i + 8 <= n:  # the shortest frame (MAVLink 1, empty payload) is 8 bytes
        stx = buf[i]
        if stx == STX_V2:
            if i + 10 > n:  # header incomplete
                break
            _, plen, incompat, _, seq, sysid, compid, id_low, id_high = _HDR_V2(buf, i)
            if incompat:  # signed, or flags we do not know
                break
            entry = get(id_low | (id_high << 16))
            if entry is None:
                break
            start = i + 10
        elif stx == STX_V1:
            entry = get(buf[i + 5])
            if entry is None or not entry[4]:
                break
            if not 1 <= buf[i + 1] <= entry[2]:  # the general path's bad_frames
                break
            start = i + 6
            plen, seq, sysid, compid = buf[i + 1], buf[i + 2], buf[i + 3], buf[i + 4]
        else:
            break
        extra, unpacker, size, build, _ = entry
        end = start + plen  # the CRC's two bytes follow the payload
        if end + 2 > n:
            break  # incomplete: the general path waits for it or discards it
        # CRC-16/MCRF4XX over header (without the start marker) and payload, then the CRC extra.
        if mcrf4xx(extra, mcrf4xx(buf[i + 1:end])) != buf[end] | (buf[end + 1] << 8):
            stats.bad_crc += 1
            i += 1
            break
        if plen >= size:  # longer: extension fields we do not know, ignored
            values = unpacker.unpack_from(buf, start)
        else:  # MAVLink 2 zero-truncation (or a short MAVLink 1 payload): pad back with zeros
            values = unpacker.unpack(buf[start:end] + _ZEROS[: size - plen])
        i = end + 2
        try:
            msg = build(values, sysid, compid)
        except Exception:  # noqa: BLE001 - as the general path: a bad payload must not kill the link
            stats.decode_errors += 1
            continue
        key = (sysid, compid)
        last = last_get(key)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:  # larger "gaps" are reorders/duplicates, not losses
                gaps += gap
        last_seq[key] = seq
        decoded += 1
        out.append(msg)
    if decoded:
        stats.messages += decoded
        stats.seq_gaps += gaps
    return i
