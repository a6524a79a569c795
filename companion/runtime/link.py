"""asyncio MAVLink transports and the connection that joins transport, codec and bus.

URLs (``parse_url``):

* ``udpin:HOST:PORT``  listen on HOST:PORT; reply to every peer that has sent to us
  (port 0 picks a free port: read it back from ``Connection.local_url``),
* ``udpout:HOST:PORT`` send to a listener at HOST:PORT (and receive its answers),
* ``tcp:HOST:PORT``    TCP client (ArduPilot SITL listens on tcp:5760); reconnects every
  second after the connection drops,
* ``/dev/ttyX[,BAUD]`` serial device (default 57600 baud); needs ``pyserial`` (extra ``serial``).

Nothing here blocks the event loop or grows without bound: receive callbacks parse and publish
synchronously into the bus (whose subscriber queues drop their oldest entries), UDP sockets get
large receive buffers (4 MiB requested; the kernel may cap it, see ``TransportStats``), and
writes that would pile up in a transport buffer beyond ``MAX_WRITE_BUFFER`` are dropped and
counted instead of queued.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, Literal

from companion.runtime.bus import Bus
from companion.mavlink.codec import Message, Parser, Sender

RCVBUF_BYTES = 4 * 1024 * 1024
MAX_WRITE_BUFFER = 256 * 1024
MAX_UDP_PEERS = 16
DEFAULT_BAUD = 57600
TCP_RECONNECT_S = 1.0

Kind = Literal["udpin", "udpout", "tcp", "serial"]


class LinkError(Exception):
    """A link cannot be opened or its URL is malformed; ``str()`` is one line."""


@dataclass(frozen=True, kw_only=True)
class LinkUrl:
    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.kind}:{host}:{self.port}"


_EXPECTED = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyX[,BAUD]"


def parse_url(url: str) -> LinkUrl:
    """Parse a link URL; raises :class:`LinkError` ("bad URL 'udpx:1': expected ...")."""

    def bad(why: str = "") -> LinkError:
        return LinkError(f"bad URL {url!r}: {why + '; ' if why else ''}{_EXPECTED}")

    if not isinstance(url, str) or not url.strip():
        raise bad("empty")
    u = url.strip()
    if u.startswith("/"):
        device, _, baud_s = u.partition(",")
        baud = DEFAULT_BAUD
        if baud_s:
            if not baud_s.isdigit() or int(baud_s) <= 0:
                raise bad(f"baud rate {baud_s!r} is not a positive integer")
            baud = int(baud_s)
        return LinkUrl(kind="serial", device=device, baud=baud)
    scheme, sep, rest = u.partition(":")
    if not sep or scheme not in ("udpin", "udpout", "tcp"):
        raise bad()
    rest = rest.removeprefix("//")
    if rest.startswith("["):  # [IPv6]:PORT
        host, close, port_s = rest[1:].partition("]")
        if not close or not port_s.startswith(":"):
            raise bad("IPv6 host must be [ADDR]:PORT")
        port_s = port_s[1:]
    else:
        host, sep2, port_s = rest.rpartition(":")
        if not sep2:
            raise bad("missing port")
    if not host:
        raise bad("missing host")
    if not port_s.isdigit() or not 0 <= int(port_s) <= 65535:
        raise bad(f"port {port_s!r} is not 0..65535")
    port = int(port_s)
    if port == 0 and scheme != "udpin":
        raise bad("port 0 only makes sense for udpin")
    return LinkUrl(kind=scheme, host=host, port=port)  # type: ignore[arg-type]


@dataclass(kw_only=True)
class TransportStats:
    bytes_in: int = 0
    bytes_out: int = 0
    chunks_in: int = 0  # datagrams or read() chunks
    send_drops: int = 0  # writes dropped: no peer yet, disconnected, or buffer full
    send_errors: int = 0
    rcvbuf_bytes: int = 0  # receive buffer the kernel granted (UDP)
    reconnects: int = 0  # TCP
    peers: int = 0  # udpin


DataCallback = Callable[[bytes, Hashable], None]


class Transport:
    """Base transport: ``open`` then ``send(bytes)``; received bytes go to ``on_data(data, peer)``."""

    def __init__(self, url: LinkUrl, on_data: DataCallback) -> None:
        self.url = url
        self.on_data = on_data
        self.stats = TransportStats()
        self.closed = False

    async def open(self) -> None:
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.closed = True

    @property
    def connected(self) -> bool:
        return not self.closed

    def local_url(self) -> str:
        return str(self.url)

    def _received(self, data: bytes, peer: Hashable) -> None:
        self.stats.bytes_in += len(data)
        self.stats.chunks_in += 1
        self.on_data(data, peer)


#: Datagrams handled per readiness callback at most. asyncio's datagram transport reads one
#: datagram per callback, so a flood costs a loop iteration (selector poll, callback, and a
#: wake-up of each subscriber's reader) per datagram, comparable to decoding its ~28 ADS-B
#: frames. The protocol reads on while the socket has more, up to this many: the same
#: datagrams in the same order, in fewer iterations; other tasks (the planner's timer) wait at
#: most one such callback (~220 reports, about a millisecond of decoding). Not more: the
#: messages of one drained burst wait in the bus queues until the intake runs, and beyond
#: ~300 of them the garbage collector's young generation (700 objects) fills and collects
#: while they wait (measured: 16 datagrams a callback cost 40 collections per 20,000 reports,
#: 8 cost one).
DRAIN_DATAGRAMS = 8
#: recvfrom buffer size, as asyncio's datagram transport (``max_size``).
MAX_DATAGRAM_BYTES = 256 * 1024


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: "_UdpBase", sock: socket.socket) -> None:
        self.owner = owner
        self._recvfrom = sock.recvfrom  # the transport's own (non-blocking) socket
        self._transport: asyncio.BaseTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        owner = self.owner
        owner._datagram(data, addr)
        # Read on while datagrams are waiting (see DRAIN_DATAGRAMS), handling each, and any
        # error, exactly as the transport's own read would (asyncio's _read_ready).
        t = self._transport
        recvfrom = self._recvfrom
        for _ in range(DRAIN_DATAGRAMS - 1):
            if t is None or t.is_closing():
                return
            try:
                data, addr = recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return  # drained: the selector calls us again when more arrive
            except OSError as exc:
                self.error_received(exc)
                return
            owner._datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.owner.stats.send_errors += 1  # e.g. ICMP port unreachable on udpout


async def _resolve(host: str, port: int, *, passive: bool) -> tuple[int, Any]:
    loop = asyncio.get_running_loop()
    try:
        infos = await loop.getaddrinfo(host, port, type=socket.SOCK_DGRAM,
                                       flags=socket.AI_PASSIVE if passive else 0)
    except socket.gaierror as exc:
        raise LinkError(f"cannot resolve host {host!r}: {exc.strerror}") from None
    family, _, _, _, addr = infos[0]
    return family, addr


class _UdpBase(Transport):
    _transport: asyncio.DatagramTransport | None = None

    def _make_socket(self, family: int) -> socket.socket:
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass
        self.stats.rcvbuf_bytes = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        sock.setblocking(False)
        return sock

    def _datagram(self, data: bytes, addr: Any) -> None:
        self._received(data, addr)

    def _sendto(self, data: bytes, addr: Any | None) -> None:
        t = self._transport
        if t is None or t.is_closing():
            self.stats.send_drops += 1
            return
        if t.get_write_buffer_size() > MAX_WRITE_BUFFER:
            self.stats.send_drops += 1
            return
        try:
            if addr is None:
                t.sendto(data)
            else:
                t.sendto(data, addr)
        except OSError:
            self.stats.send_errors += 1
            return
        self.stats.bytes_out += len(data)

    def close(self) -> None:
        super().close()
        if self._transport is not None:
            self._transport.close()


class UdpInTransport(_UdpBase):
    """Listens; every peer that has sent to us receives what we send (most recent 16 peers)."""

    def __init__(self, url: LinkUrl, on_data: DataCallback) -> None:
        super().__init__(url, on_data)
        self.peers: OrderedDict[Any, None] = OrderedDict()
        self._local: Any = None

    async def open(self) -> None:
        family, addr = await _resolve(self.url.host, self.url.port, passive=True)
        sock = self._make_socket(family)
        try:
            sock.bind(addr)
        except OSError as exc:
            sock.close()
            raise LinkError(f"cannot listen on {self.url}: {exc.strerror or exc}") from None
        self._local = sock.getsockname()
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(lambda: _DatagramProtocol(self, sock), sock=sock)

    def local_url(self) -> str:
        if self._local is None:
            return str(self.url)
        return str(LinkUrl(kind="udpin", host=self._local[0], port=self._local[1]))

    def _datagram(self, data: bytes, addr: Any) -> None:
        if addr in self.peers:
            self.peers.move_to_end(addr)
        else:
            self.peers[addr] = None
            while len(self.peers) > MAX_UDP_PEERS:
                self.peers.popitem(last=False)
            self.stats.peers = len(self.peers)
        self._received(data, addr)

    def send(self, data: bytes) -> None:
        if not self.peers:
            self.stats.send_drops += 1
            return
        for addr in self.peers:
            self._sendto(data, addr)


class UdpOutTransport(_UdpBase):
    """Sends to a listener; receives only from that address (a connected UDP socket)."""

    async def open(self) -> None:
        family, addr = await _resolve(self.url.host, self.url.port, passive=False)
        sock = self._make_socket(family)
        try:
            sock.connect(addr)
        except OSError as exc:
            sock.close()
            raise LinkError(f"cannot send to {self.url}: {exc.strerror or exc}") from None
        self._remote = addr
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(lambda: _DatagramProtocol(self, sock), sock=sock)

    def send(self, data: bytes) -> None:
        self._sendto(data, None)


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: "TcpTransport") -> None:
        self.owner = owner

    def data_received(self, data: bytes) -> None:
        self.owner._received(data, "tcp")

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._lost()


class TcpTransport(Transport):
    """TCP client. ``open`` fails if the first connect fails; later drops reconnect."""

    def __init__(self, url: LinkUrl, on_data: DataCallback) -> None:
        super().__init__(url, on_data)
        self._transport: asyncio.Transport | None = None
        self._reconnect_task: asyncio.Task[None] | None = None

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()
        t, _ = await loop.create_connection(lambda: _StreamProtocol(self), self.url.host, self.url.port)
        sock = t.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._transport = t  # type: ignore[assignment]

    async def open(self) -> None:
        try:
            await self._connect()
        except OSError as exc:
            raise LinkError(f"cannot connect to {self.url}: {exc.strerror or exc}") from None

    def _lost(self) -> None:
        self._transport = None
        if not self.closed and self._reconnect_task is None:
            self._reconnect_task = asyncio.get_running_loop().create_task(self._reconnect())

    async def _reconnect(self) -> None:
        try:
            while not self.closed:
                await asyncio.sleep(TCP_RECONNECT_S)
                try:
                    await self._connect()
                    self.stats.reconnects += 1
                    return
                except OSError:
                    continue
        finally:
            self._reconnect_task = None

    @property
    def connected(self) -> bool:
        return self._transport is not None and not self.closed

    def send(self, data: bytes) -> None:
        t = self._transport
        if t is None or t.is_closing() or t.get_write_buffer_size() > MAX_WRITE_BUFFER:
            self.stats.send_drops += 1
            return
        t.write(data)
        self.stats.bytes_out += len(data)

    def close(self) -> None:
        super().close()
        if self._reconnect_task is not None:
            self._reconnect_task.cancel()
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class SerialTransport(Transport):
    """Serial device via pyserial (optional dependency: ``pip install 'daa-companion[serial]'``).
    Reads and writes go through the event loop's reader/writer callbacks on the descriptor."""

    def __init__(self, url: LinkUrl, on_data: DataCallback) -> None:
        super().__init__(url, on_data)
        self._ser: Any = None
        self._out = bytearray()
        self._fd = -1

    async def open(self) -> None:
        try:
            import serial  # type: ignore[import-not-found]
        except ImportError:
            raise LinkError(
                f"serial link {self.url} needs pyserial: pip install 'daa-companion[serial]' (or pyserial)"
            ) from None
        try:
            self._ser = serial.Serial(port=self.url.device, baudrate=self.url.baud, timeout=0, write_timeout=0,
                                      exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial device {self.url.device}: {exc}") from None
        self._fd = self._ser.fileno()
        asyncio.get_running_loop().add_reader(self._fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            self.stats.send_errors += 1
            self.close()
            return
        if data:
            self._received(data, "serial")

    def send(self, data: bytes) -> None:
        if self._ser is None or self.closed or len(self._out) + len(data) > MAX_WRITE_BUFFER:
            self.stats.send_drops += 1
            return
        was_empty = not self._out
        self._out += data
        if was_empty:
            self._writable()

    def _writable(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            n = os.write(self._fd, self._out)
        except BlockingIOError:
            n = 0
        except OSError:
            self.stats.send_errors += 1
            self._out.clear()
            loop.remove_writer(self._fd)
            return
        self.stats.bytes_out += n
        del self._out[:n]
        if self._out:
            loop.add_writer(self._fd, self._writable)
        else:
            loop.remove_writer(self._fd)

    def close(self) -> None:
        super().close()
        if self._ser is not None:
            loop = asyncio.get_event_loop()
            loop.remove_reader(self._fd)
            loop.remove_writer(self._fd)
            self._ser.close()
            self._ser = None


def make_transport(url: LinkUrl, on_data: DataCallback) -> Transport:
    cls: type[Transport] = {
        "udpin": UdpInTransport, "udpout": UdpOutTransport, "tcp": TcpTransport, "serial": SerialTransport,
    }[url.kind]
    return cls(url, on_data)


# --------------------------------------------------------------------------------------------
# Connection: transport + codec + bus


@dataclass(kw_only=True)
class ConnectionStats:
    messages_in: int = 0
    messages_out: int = 0
    encode_errors: int = 0
    parser_peers: int = 0
    extra: dict[str, int] = field(default_factory=dict)


class Connection:
    """A MAVLink link: ``send(msg)`` encodes and writes; received packets are parsed per peer
    and published on ``bus``. Use ``async with Connection(...) as conn:``."""

    def __init__(
        self,
        url: str | LinkUrl,
        *,
        system_id: int,
        component_id: int,
        signing_key: bytes | None = None,
        allow_unsigned_ids: frozenset[int] = frozenset({109}),  # RADIO_STATUS from radios
        bus: Bus | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.url = parse_url(url) if isinstance(url, str) else url
        self.bus = bus if bus is not None else Bus()
        self.sender = Sender(system_id=system_id, component_id=component_id, signing_key=signing_key)
        self._signing_key = signing_key
        self._allow_unsigned = allow_unsigned_ids
        self._wall_clock = wall_clock
        self.parsers: OrderedDict[Hashable, Parser] = OrderedDict()
        self.stats = ConnectionStats()
        self.transport = make_transport(self.url, self._on_data)
        self._datagrams = self.url.kind in ("udpin", "udpout")
        self.taps: list[Callable[[str, bytes], None]] = []  # raw bytes in/out, e.g. for a tlog

    @property
    def system_id(self) -> int:
        return self.sender.system_id

    @property
    def component_id(self) -> int:
        return self.sender.component_id

    async def open(self) -> "Connection":
        await self.transport.open()
        return self

    def local_url(self) -> str:
        return self.transport.local_url()

    def _parser(self, peer: Hashable) -> Parser:
        p = self.parsers.get(peer)
        if p is None:
            p = Parser(signing_key=self._signing_key, allow_unsigned_ids=self._allow_unsigned)
            if self._signing_key is not None:
                p.set_signing_time(self._wall_clock())
            self.parsers[peer] = p
            while len(self.parsers) > MAX_UDP_PEERS:
                self.parsers.popitem(last=False)
            self.stats.parser_peers = len(self.parsers)
        else:
            self.parsers.move_to_end(peer)
        return p

    def _on_data(self, data: bytes, peer: Hashable) -> None:
        for tap in self.taps:
            tap("in", data)
        # UDP: one datagram holds whole frames, so a frame cut short ends with its datagram.
        msgs = self._parser(peer).feed(data, end_of_datagram=self._datagrams)
        if msgs:
            self.stats.messages_in += len(msgs)
            self.bus.publish_many(msgs)  # a datagram of ADS-B reports in one step

    def send(self, msg: Message) -> bool:
        """Encode and send ``msg``; False (and counted) if it cannot be encoded or written."""
        if self.sender.signing:
            self.sender.set_signing_time(self._wall_clock())
        try:
            data = self.sender.encode(msg)
        except ValueError:
            self.stats.encode_errors += 1
            return False
        for tap in self.taps:
            tap("out", data)
        before = self.transport.stats.send_drops
        self.transport.send(data)
        self.stats.messages_out += 1
        return self.transport.stats.send_drops == before

    def parser_totals(self) -> dict[str, int]:
        """ParserStats summed over peers (for status displays and tests)."""
        tot: dict[str, int] = {}
        for p in self.parsers.values():
            for k, v in vars(p.stats).items():
                tot[k] = tot.get(k, 0) + v
        return tot

    def close(self) -> None:
        self.transport.close()

    async def __aenter__(self) -> "Connection":
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        self.close()
