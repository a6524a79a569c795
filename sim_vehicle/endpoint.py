"""asyncio UDP endpoint: the only place sim_vehicle does I/O on the network or reads a clock.

Links (``--mavlink``, repeatable):

- ``udpin:HOST:PORT`` binds and answers every peer that has sent to it (a ground station and
  the companion can share one port). Port 0 binds an ephemeral port; :meth:`Endpoint.start`
  returns the bound addresses.
- ``udpout:HOST:PORT`` sends to a listener (and hears its replies).

Routing: a message with ``peer`` set goes only to the link/address where that (system,
component) was last heard (falling back to everyone if never heard); others go everywhere.

Pacing: sim time runs ``speedup`` times faster than the event loop's monotonic clock, in fixed
50 Hz steps; after every step the autopilot's due messages are sent. If the loop cannot keep up
the sim runs as fast as it can and a warning is printed (rate-limited); the largest lag is kept
in :attr:`Endpoint.max_lag_wall_s`.
"""

from __future__ import annotations

import asyncio
import sys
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
        self.endpoint._on_datagram(self, addr, dec.decode(data))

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
                 log: TextIO = sys.stderr) -> None:
        if not speedup > 0:
            raise ValueError(f"--speedup must be > 0, got {speedup}")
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

    def _on_datagram(self, link: _UdpLink, addr: Addr, msgs: list[Msg]) -> None:
        now = asyncio.get_running_loop().time()
        for m in msgs:
            self.messages_received += 1
            self._where[m.source] = (link, addr)
            self.deliver(self.ap.handle(m, now))

    def deliver(self, msgs: list[Msg]) -> None:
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
