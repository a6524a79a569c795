"""Fan-out message bus: every subscriber has its own bounded queue.

A slow subscriber never slows the link or the other subscribers: when its queue is full the
*oldest* message in it is dropped and counted (``Subscription.drops``). Subscribers can ask for
only some message types (the mission-protocol driver takes only MISSION_* and COMMAND_ACK, so
telemetry floods cannot push protocol answers out of its queue). ``latest(kind)`` keeps the most
recent message of each type for one-shot reads.

``publish`` is synchronous and must be called from the event-loop thread (the link's protocol
callbacks); only ``Subscription.get`` awaits.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Iterable
from typing import Any, TypeVar

M = TypeVar("M")


class Subscription:
    """One subscriber's bounded queue. Iterate with ``async for`` or call ``get``."""

    def __init__(self, bus: "Bus", kinds: frozenset[type] | None, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self._bus = bus
        self.kinds = kinds
        self.maxsize = maxsize
        self._q: deque[Any] = deque()
        self._waiter: asyncio.Future[None] | None = None
        self.drops = 0
        self.delivered = 0
        self.closed = False

    def wants(self, msg: Any) -> bool:
        return self.kinds is None or type(msg) in self.kinds

    def put_nowait(self, msg: Any) -> None:
        if self.closed:
            return
        if len(self._q) >= self.maxsize:
            self._q.popleft()
            self.drops += 1
        self._q.append(msg)
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)

    def __len__(self) -> int:
        return len(self._q)

    def get_nowait(self) -> Any | None:
        """The oldest queued message, or None if the queue is empty."""
        if not self._q:
            return None
        self.delivered += 1
        return self._q.popleft()

    def drain(self) -> list[Any]:
        out = list(self._q)
        self._q.clear()
        self.delivered += len(out)
        return out

    async def get(self) -> Any:
        """Wait for the next message. Cancelling the wait loses nothing."""
        while not self._q:
            if self.closed:
                raise EOFError("subscription closed")
            loop = asyncio.get_running_loop()
            self._waiter = loop.create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        self.delivered += 1
        return self._q.popleft()

    def __aiter__(self) -> "Subscription":
        return self

    async def __anext__(self) -> Any:
        try:
            return await self.get()
        except EOFError:
            raise StopAsyncIteration from None

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._bus._remove(self)
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Bus:
    """Fan-out of decoded messages to subscribers, plus the latest message of each type."""

    def __init__(self) -> None:
        self._subs: list[Subscription] = []
        self._latest: dict[type, Any] = {}
        self.published = 0

    def subscribe(self, kinds: Iterable[type] | None = None, *, maxsize: int = 1000) -> Subscription:
        sub = Subscription(self, None if kinds is None else frozenset(kinds), maxsize)
        self._subs.append(sub)
        return sub

    def _remove(self, sub: Subscription) -> None:
        try:
            self._subs.remove(sub)
        except ValueError:
            pass

    def publish(self, msg: Any) -> None:
        self.published += 1
        self._latest[type(msg)] = msg
        for sub in self._subs:
            if sub.wants(msg):
                sub.put_nowait(msg)

    def latest(self, kind: type[M]) -> M | None:
        """Most recent message of type ``kind`` seen, or None."""
        return self._latest.get(kind)

    @property
    def subscriber_count(self) -> int:
        return len(self._subs)

    def total_drops(self) -> int:
        return sum(s.drops for s in self._subs)
