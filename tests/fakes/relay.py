"""A hostile UDP relay on 127.0.0.1 for the loopback tests (generalises tests/link's LossyRelay).

Clients (the companion) send to ``port``; datagrams go on to the server (the sim) and back.
Each direction can drop datagrams (probability), delay them (uniform, so they also reorder),
black out completely, and have mutated datagrams (see ``fuzz.Fuzzer``) injected next to the real
ones, appearing to come from the same peer. It runs its own event loop in a thread, so a test
can block on subprocesses while it works. Seeded: the same seed makes the same decisions.
"""

from __future__ import annotations

import asyncio
import random
import threading
from dataclasses import dataclass
from typing import Any

from tests.fakes.fuzz import Fuzzer


@dataclass
class Direction:
    loss: float = 0.0
    delay_s: tuple[float, float] = (0.0, 0.0)
    inject: float = 0.0  # probability of a mutated datagram after each real one
    blackout: bool = False
    passed: int = 0
    dropped: int = 0
    injected: int = 0


class Relay:
    def __init__(self, server_port: int, *, seed: int = 1) -> None:
        self.server = ("127.0.0.1", server_port)
        self.rng = random.Random(seed)
        self.fuzzer = Fuzzer(seed, system_id=77)
        self.up = Direction()  # client -> server
        self.down = Direction()  # server -> client
        self.client: tuple[str, int] | None = None
        self.port = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._lock = threading.Lock()

    def set(self, direction: str, **kw: Any) -> None:
        """Change a direction's faults (``loss``, ``delay_s``, ``inject``, ``blackout``)."""
        with self._lock:
            for k, v in kw.items():
                setattr(getattr(self, direction), k, v)

    def both(self, **kw: Any) -> None:
        self.set("up", **kw)
        self.set("down", **kw)

    # ------------------------------------------------------------------ thread
    def start(self) -> int:
        self._thread = threading.Thread(target=self._main, daemon=True)
        self._thread.start()
        if not self._ready.wait(5.0):
            raise RuntimeError("relay did not start")
        return self.port

    def close(self) -> None:
        loop = self._loop
        if loop is not None:
            loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(5.0)

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        relay = self

        class Front(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                relay.client = addr
                relay._forward(relay.up, data, lambda d: relay._back.sendto(d))

        class Back(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                if relay.client is not None:
                    client = relay.client
                    relay._forward(relay.down, data, lambda d: relay._front.sendto(d, client))

        async def setup() -> None:
            self._front, _ = await loop.create_datagram_endpoint(Front, local_addr=("127.0.0.1", 0))
            self._back, _ = await loop.create_datagram_endpoint(Back, remote_addr=self.server)
            self.port = self._front.get_extra_info("sockname")[1]

        loop.run_until_complete(setup())
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            self._front.close()
            self._back.close()
            loop.close()

    def _forward(self, d: Direction, data: bytes, send: Any) -> None:
        with self._lock:
            if d.blackout or self.rng.random() < d.loss:
                d.dropped += 1
                return
            d.passed += 1
            delay = self.rng.uniform(*d.delay_s) if d.delay_s[1] > 0 else 0.0
            junk = self.fuzzer.datagram() if d.inject and self.rng.random() < d.inject else None
        if delay > 0:
            assert self._loop is not None
            self._loop.call_later(delay, send, data)
        else:
            send(data)
        if junk is not None:
            d.injected += 1
            send(junk)
