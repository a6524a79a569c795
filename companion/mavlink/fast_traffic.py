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

__all__ = ["STX_V1", "STX_V2", "FastTable", "TrafficSpec", "check_fields", "dict_setter", "prepare", "scan"]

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


def dict_setter(cls: type) -> Callable[[Any, dict[str, Any]], None]:
    """``set(obj, d)``: install ``d`` as the instance dict of ``obj`` (an instance of ``cls``),
    what ``object.__setattr__(obj, "__dict__", d)`` does, through the ``__dict__`` descriptor
    itself: without the generic attribute lookup that finds it first (a fifth of the cost of a
    traffic message's construction). For the classes :func:`check_fields` accepts."""
    for klass in cls.__mro__:
        descr = klass.__dict__.get("__dict__")
        if descr is not None:
            return descr.__set__  # type: ignore[no-any-return]
    raise TypeError(f"{cls.__name__} instances have no __dict__")


_ZEROS = bytes(255)
#: MAVLink 2 header: payload length, incompat flags, seq, system, component, and the 24-bit message
#: id read as the low three bytes of a little-endian uint32 (skipping STX and compat flags). The
#: fourth byte is the frame's next one (payload or CRC), masked off: a frame has at least 12
#: bytes, so reading 11 needs no more than the shortest complete frame.
_HDR_V2 = struct.Struct("<xBBxBBBI").unpack_from
_ID_MASK = 0xFFFFFF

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
    decoded = gaps = 0  # written back to stats once, at the end
    # The sequence bookkeeping of the current run of frames from one source (a datagram of
    # ADS-B reports comes from one system/component): its key's entry of last_seq is kept in
    # src_last and written back when the source changes and at the end, instead of a tuple, a
    # dict read and a dict write per frame. last_seq ends the same.
    src_sys = src_comp = -1  # no source yet
    src_last: int | None = None
    while i + 8 <= n:  # the shortest frame (MAVLink 1, empty payload) is 8 bytes
        stx = buf[i]
        if stx == STX_V2:
            if i + 12 > n:  # not even a complete empty frame (header 10 + CRC 2): incomplete
                break
            plen, incompat, seq, sysid, compid, msg_id = _HDR_V2(buf, i)
            if incompat:  # signed, or flags we do not know
                break
            entry = get(msg_id & _ID_MASK)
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
        if sysid != src_sys or compid != src_comp:
            if src_last is not None:
                last_seq[(src_sys, src_comp)] = src_last
            src_sys, src_comp = sysid, compid
            src_last = last_seq.get((sysid, compid))
        if src_last is not None:
            gap = (seq - src_last - 1) % 256
            if gap < 128:  # larger "gaps" are reorders/duplicates, not losses
                gaps += gap
        src_last = seq
        decoded += 1
        out.append(msg)
    if src_last is not None:
        last_seq[(src_sys, src_comp)] = src_last
    if decoded:
        stats.messages += decoded
        stats.seq_gaps += gaps
    return i
