"""asyncio UDP endpoint: the only place sim_vehicle does I/O on the network or reads a clock.

Links (``--mavlink``, repeatable):

- ``udpin:HOST:PORT`` binds and answers every peer that has sent to it (a ground station and
  the companion can share one port). Port 0 binds an ephemeral port; :meth:`Endpoint.start`
  returns the bound addresses.
- ``udpout:HOST:PORT`` sends to a listener (and hears its replies).

Routing of the sim's own messages: a message with ``peer`` set goes only to the link/address
where that (system, component) was last heard (falling back to everyone if never heard); others
go everywhere.

Forwarding between peers (what ArduPilot's ``MAVLink_routing`` does, so that a ground station on
the same port sees the companion's COLLISION, STATUSTEXT and HEARTBEAT): every channel (one
``udpin`` peer address, or one ``udpout`` link) learns the (system, component) pairs heard on it;
a received frame is re-sent byte for byte (sequence, source ids and any signature untouched) to
every *other* channel that :meth:`Router.forward_channels` selects: broadcasts (no
``target_system`` field, or 0) to every channel with a known peer; addressed messages only to the
channels where their target was heard. Messages for the sim itself (its system and component) are
never forwarded, nor RADIO/RADIO_STATUS (a radio's link report is about that one hop).
Simplification: only frames that arrive whole inside one datagram are forwarded (MAVLink over UDP
puts whole frames in a datagram); a frame split across datagrams is still processed, not
forwarded.

Mission-transfer faults (``--mission-delay-s``, ``--mission-loss``, for tests of the ArduPilot
non-atomic upload window): every mission-protocol message the sim sends (``MISSION_*`` except the
MISSION_CURRENT / MISSION_ITEM_REACHED telemetry) leaves ``mission_delay_s`` of wall time late,
in order; every uploaded item received (MISSION_ITEM / MISSION_ITEM_INT) is lost with probability
``mission_loss``, drawn from a generator seeded with ``mission_loss_seed`` (so the same item
sequence loses the same items), which makes the autopilot re-request it after its retry time. A
lost item is not forwarded either. Downloads and the rest of the protocol are never lost.

Pacing: sim time runs ``speedup`` times faster than the event loop's monotonic clock, in fixed
50 Hz steps; after every step the autopilot's due messages are sent. If the loop cannot keep up
the sim runs as fast as it can and a warning is printed (rate-limited); the largest lag is kept
in :attr:`Endpoint.max_lag_wall_s`. Each (system, component) heard at a new address is logged
(the first ``MAX_PEER_LINES`` times), since replies follow that address. With
``hold_until_component`` the clock starts only when a HEARTBEAT from that component id arrives
(the tests' harness holds for the companion, 196), so a slow process start on a loaded machine
cannot eat an encounter that lasts seconds of wall time.
"""

from __future__ import annotations

import asyncio
import random
import sys
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Literal, TextIO

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.messages import Msg, Peer
from sim_vehicle.vehicle_sim import DT_S
from sim_vehicle.wire import Decoder, Encoder

Addr = tuple[str, int]
MAX_STEPS_PER_WAKE = 250  # keep the loop responsive to datagrams while catching up
MIN_SLEEP_S = 0.004
LAG_WARN_WALL_S = 0.25
MAX_PEER_LINES = 32  # peer-address lines on the log (a flood of new talkers must not flood it)
MAX_ROUTES = 64  # learned (channel, system, component) routes; the oldest is forgotten beyond it
NOT_FORWARDED = frozenset({"RADIO", "RADIO_STATUS"})  # per-hop link reports (ArduPilot does the same)
_STX_V1, _STX_V2 = 0xFE, 0xFD
_SIGNED_FLAG = 0x01
_SIGNATURE_LEN = 13
UPLOAD_ITEMS = frozenset({"MISSION_ITEM", "MISSION_ITEM_INT"})
NOT_PROTOCOL = frozenset({"MISSION_CURRENT", "MISSION_ITEM_REACHED"})  # telemetry, not the transfer


def is_mission_protocol(msg_type: str) -> bool:
    return msg_type.startswith("MISSION_") and msg_type not in NOT_PROTOCOL


@dataclass(frozen=True, kw_only=True)
class LinkURL:
    mode: Literal["udpin", "udpout"]
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_url(url: str) -> LinkURL:
    """Parse ``udpin:HOST:PORT`` / ``udpout:HOST:PORT``; ValueError with a one-line reason."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout"):
        raise ValueError(f"--mavlink {url!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    mode, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"--mavlink {url!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
        raise ValueError(f"--mavlink {url!r}: port must be 1..65535 (0 allowed for udpin)")
    if not host:
        raise ValueError(f"--mavlink {url!r}: empty host")
    return LinkURL(mode=mode, host=host, port=port)  # type: ignore[arg-type]


def split_frames(data: bytes) -> tuple[list[bytes], bytes]:
    """Cut a datagram into whole MAVLink 1/2 frames by their headers (no CRC check: the decoder
    does that). Returns ``(frames, rest)``: ``rest`` is what follows the last whole frame (a
    partial frame, or bytes with no start marker), kept for the decoder but never forwarded."""
    frames: list[bytes] = []
    i, n = 0, len(data)
    while i < n:
        stx = data[i]
        if stx == _STX_V2 and i + 3 <= n:
            size = 10 + data[i + 1] + 2 + (_SIGNATURE_LEN if data[i + 2] & _SIGNED_FLAG else 0)
        elif stx == _STX_V1 and i + 2 <= n:
            size = 6 + data[i + 1] + 2
        elif stx in (_STX_V1, _STX_V2):
            break  # a header cut short
        else:
            i += 1  # noise before a start marker
            continue
        if i + size > n:
            break
        frames.append(bytes(data[i:i + size]))
        i += size
    return frames, bytes(data[i:])


class Router:
    """ArduPilot-style MAVLink routing table (pure: channels are any hashable keys).

    ``learn(channel, source)`` records that ``source`` (system, component) was heard on
    ``channel``; ``forward_channels(msg, channel_in)`` lists the other channels ``msg`` must be
    re-sent on (see the module doc). The sim's own ids are never learned, so a message addressed
    exactly to the sim is never forwarded."""

    def __init__(self, own: Peer, *, max_routes: int = MAX_ROUTES) -> None:
        self.own = own
        self.max_routes = max_routes
        self._routes: OrderedDict[tuple[Hashable, int, int], None] = OrderedDict()

    def learn(self, channel: Hashable, source: Peer) -> None:
        if source == self.own or source[0] == 0:
            return
        key = (channel, source[0], source[1])
        if key in self._routes:
            self._routes.move_to_end(key)
            return
        self._routes[key] = None
        while len(self._routes) > self.max_routes:
            self._routes.popitem(last=False)

    def forget(self, channel: Hashable) -> None:
        for key in [k for k in self._routes if k[0] == channel]:
            del self._routes[key]

    def routes(self) -> list[tuple[Hashable, int, int]]:
        return list(self._routes)

    def forward_channels(self, msg: Msg, channel_in: Hashable) -> list[Hashable]:
        if msg.type in NOT_FORWARDED or msg.source == self.own:
            return []
        f = msg.fields
        t_sys = int(f.get("target_system", 0) or 0)
        has_comp = "target_component" in f
        t_comp = int(f.get("target_component", 0) or 0) if has_comp else 0
        broadcast_sys = t_sys == 0
        if not broadcast_sys and t_sys == self.own[0] and has_comp and t_comp == self.own[1]:
            return []  # for the sim alone
        match_sys = broadcast_sys or t_sys == self.own[0]
        out: list[Hashable] = []
        for chan, sys_id, comp_id in self._routes:
            if chan == channel_in or chan in out:
                continue
            if broadcast_sys or (sys_id == t_sys and (not has_comp or t_comp == 0 or t_comp == comp_id or not match_sys)):
                out.append(chan)
        return out


class _UdpLink(asyncio.DatagramProtocol):
    def __init__(self, endpoint: "Endpoint", url: LinkURL) -> None:
        self.endpoint = endpoint
        self.url = url
        self.transport: asyncio.DatagramTransport | None = None
        self.peers: dict[Addr, Decoder] = {}
        self.remote: Addr | None = (url.host, url.port) if url.mode == "udpout" else None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        dec = self.peers.get(addr)
        if dec is None:
            dec = self.peers[addr] = Decoder()
        frames, rest = split_frames(data)
        decoded: list[tuple[Msg, bytes | None]] = []
        for frame in frames:
            msgs = dec.decode(frame)
            raw = frame if len(msgs) == 1 else None  # forward only what decoded as exactly this frame
            decoded.extend((m, raw) for m in msgs)
        if rest:
            decoded.extend((m, None) for m in dec.decode(rest))
        self.endpoint._on_datagram(self, addr, decoded)

    def channel(self, addr: Addr) -> tuple["_UdpLink", Addr | None]:
        """Routing channel: one per peer address on udpin, the link itself on udpout."""
        return (self, addr if self.url.mode == "udpin" else None)

    def error_received(self, exc: Exception) -> None:
        pass  # e.g. ICMP port unreachable while a udpout listener is not up yet: keep going

    def send(self, data: bytes, addr: Addr | None = None) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        if self.url.mode == "udpout":
            self.transport.sendto(data, self.remote)
        elif addr is not None:
            self.transport.sendto(data, addr)
        else:
            for a in self.peers:
                self.transport.sendto(data, a)


class Endpoint:
    """Runs an :class:`Autopilot` over UDP links in (accelerated) real time."""

    def __init__(self, autopilot: Autopilot, urls: list[LinkURL], *, speedup: float = 1.0, linger_s: float = 5.0,
                 log: TextIO = sys.stderr, mission_delay_s: float = 0.0, mission_loss: float = 0.0,
                 mission_loss_seed: int = 1, hold_until_component: int | None = None) -> None:
        if not speedup > 0:
            raise ValueError(f"--speedup must be > 0, got {speedup}")
        if not mission_delay_s >= 0:
            raise ValueError(f"--mission-delay-s must be >= 0, got {mission_delay_s}")
        if not 0.0 <= mission_loss < 1.0:
            raise ValueError(f"--mission-loss must be in [0, 1), got {mission_loss}")
        self.mission_delay_s = mission_delay_s
        self.mission_loss = mission_loss
        self._loss_rng = random.Random(mission_loss_seed)
        self.mission_messages_lost = 0
        self.ap = autopilot
        self.sim = autopilot.sim
        self.urls = urls
        self.speedup = speedup
        self.linger_s = linger_s
        self.log = log
        self.encoder = Encoder(autopilot.system_id, autopilot.component_id)
        self.links: list[_UdpLink] = []
        self._where: dict[Peer, tuple[_UdpLink, Addr]] = {}
        self.max_lag_wall_s = 0.0
        self._last_warn = -1e9
        self.messages_sent = 0
        self.messages_received = 0
        self.router = Router((autopilot.system_id, autopilot.component_id))
        self.messages_forwarded = 0
        self._peer_lines = 0
        # --hold-until-heartbeat: the sim clock stays at t = 0 until this component says HEARTBEAT.
        if hold_until_component is not None and not 1 <= hold_until_component <= 255:
            raise ValueError(f"--hold-until-heartbeat must be a component id 1..255, got {hold_until_component}")
        self.hold_until_component = hold_until_component
        self._released = asyncio.Event()
        if hold_until_component is None:
            self._released.set()

    async def start(self) -> list[str]:
        """Open every link; returns their descriptions with the bound ports filled in."""
        loop = asyncio.get_running_loop()
        described = []
        for url in self.urls:
            link = _UdpLink(self, url)
            if url.mode == "udpin":
                transport, _ = await loop.create_datagram_endpoint(lambda link=link: link, local_addr=(url.host, url.port))
                host, port = transport.get_extra_info("sockname")[:2]
                described.append(f"udpin:{host}:{port}")
            else:
                await loop.create_datagram_endpoint(lambda link=link: link, remote_addr=(url.host, url.port))
                described.append(str(url))
            self.links.append(link)
        return described

    def close(self) -> None:
        for link in self.links:
            if link.transport is not None:
                link.transport.close()

    # ---------------------------------------------------------------- traffic in and out

    def _on_datagram(self, link: _UdpLink, addr: Addr, msgs: list[tuple[Msg, bytes | None]]) -> None:
        now = asyncio.get_running_loop().time()
        chan_in = link.channel(addr)
        for m, raw in msgs:
            self.messages_received += 1
            if self.mission_loss and m.type in UPLOAD_ITEMS and self._loss_rng.random() < self.mission_loss:
                self.mission_messages_lost += 1
                continue
            before = self._where.get(m.source)
            if before != (link, addr):
                self._log_peer(m.source, addr, None if before is None else before[1])
                self._where[m.source] = (link, addr)
            self.router.learn(chan_in, m.source)
            if m.type == "HEARTBEAT" and m.src_component == self.hold_until_component:
                self._released.set()
            if raw is not None:
                self.forward(m, raw, chan_in)
            self.deliver(self.ap.handle(m, now))

    def _log_peer(self, source: Peer, addr: Addr, was: Addr | None) -> None:
        # Replies follow the address a (system, component) was heard at last, so a second talker
        # under the same ids takes them away: say when that address is first learnt or moves.
        self._peer_lines += 1
        if self._peer_lines > MAX_PEER_LINES:
            return
        at = f"{addr[0]}:{addr[1]}"
        where = f"heard at {at}" if was is None else f"now at {at} (was {was[0]}:{was[1]})"
        print(f"sim-vehicle: system {source[0]} component {source[1]} {where}", file=self.log, flush=True)
        if self._peer_lines == MAX_PEER_LINES:
            print("sim-vehicle: further peer addresses not logged", file=self.log, flush=True)

    def forward(self, msg: Msg, raw: bytes, chan_in: tuple[_UdpLink, Addr | None]) -> None:
        """Re-send a received frame unchanged to the other channels the router selects."""
        for chan in self.router.forward_channels(msg, chan_in):
            out_link, out_addr = chan  # type: ignore[misc]
            out_link.send(raw, out_addr)
            self.messages_forwarded += 1

    def deliver(self, msgs: list[Msg]) -> None:
        if self.mission_delay_s > 0 and any(is_mission_protocol(m.type) for m in msgs):
            # the protocol replies, and the STATUSTEXTs that go with them ("Flight plan received")
            loop = asyncio.get_running_loop()
            late = [m for m in msgs if is_mission_protocol(m.type) or m.type == "STATUSTEXT"]
            msgs = [m for m in msgs if not (is_mission_protocol(m.type) or m.type == "STATUSTEXT")]
            loop.call_later(self.mission_delay_s, self._send, late)
        self._send(msgs)

    def _send(self, msgs: list[Msg]) -> None:
        for m in msgs:
            data = self.encoder.encode(m)
            self.messages_sent += 1
            where = self._where.get(m.peer) if m.peer is not None else None
            if where is not None:
                where[0].send(data, where[1] if where[0].url.mode == "udpin" else None)
            else:
                for link in self.links:
                    link.send(data)

    # ---------------------------------------------------------------- pacing

    async def run(self, stop: asyncio.Event) -> None:
        """Step the sim in real time x speedup until it finishes or ``stop`` is set."""
        loop = asyncio.get_running_loop()
        if not self._released.is_set():
            # Held at t = 0: the mission protocol is answered (datagrams are handled as they come)
            # but nothing flies, so a test's encounter cannot begin before its companion is up.
            print(f"sim-vehicle: holding at t=0 until a HEARTBEAT from component {self.hold_until_component}",
                  file=self.log, flush=True)
            while not (self._released.is_set() or stop.is_set()):
                self.deliver([self.ap.heartbeat()])  # alive on the ground: clients can find us
                held = asyncio.ensure_future(self._released.wait())
                stopped = asyncio.ensure_future(stop.wait())
                await asyncio.wait({held, stopped}, timeout=1.0, return_when=asyncio.FIRST_COMPLETED)
                held.cancel()
                stopped.cancel()
            if stop.is_set():
                return
            print(f"sim-vehicle: component {self.hold_until_component} is up: flying", file=self.log, flush=True)
        t0 = loop.time() - self.sim.t_s / self.speedup
        self.deliver(self.ap.tick(loop.time()))
        while not stop.is_set():
            now = loop.time()
            target = (now - t0) * self.speedup
            steps = 0
            while self.sim.t_s + DT_S <= target + 1e-9 and steps < MAX_STEPS_PER_WAKE:
                self.sim.step(DT_S)
                self.deliver(self.ap.tick(loop.time()))
                steps += 1
                if self.sim.finished(self.linger_s):
                    stop.set()
                    break
            if stop.is_set():
                break
            now = loop.time()
            lag_wall = (now - t0) - self.sim.t_s / self.speedup
            if lag_wall > self.max_lag_wall_s:
                self.max_lag_wall_s = lag_wall
            if lag_wall > LAG_WARN_WALL_S and now - self._last_warn > 5.0:
                self._last_warn = now
                print(f"sim-vehicle: warning: falling behind real time by {lag_wall:.2f} s "
                      f"(speedup {self.speedup:g}); sim time runs slower than asked", file=self.log, flush=True)
            if steps == 0 or lag_wall < 0.05:
                next_step_wall = t0 + (self.sim.t_s + DT_S) / self.speedup
                delay = max(MIN_SLEEP_S, next_step_wall - now)
                try:
                    await asyncio.wait_for(stop.wait(), timeout=delay)
                except asyncio.TimeoutError:
                    pass
            else:
                await asyncio.sleep(0)  # behind: let datagrams in, then keep stepping
