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

    def put_many(self, msgs: list[Any]) -> None:
        """``put_nowait`` of each message in turn, in one step: the queue ends holding the same
        newest ``maxsize`` messages and ``drops`` counts the same oldest ones pushed out."""
        if self.closed or not msgs:
            return
        q = self._q
        q.extend(msgs)
        over = len(q) - self.maxsize
        if over > 0:
            self.drops += over
            for _ in range(over):
                q.popleft()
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

    async def get_batch(self, max_n: int) -> list[Any]:
        """Wait for at least one message, then take up to ``max_n`` (oldest first) without
        waiting again: what ``max_n`` calls of :meth:`get` return while the queue holds them,
        without an await per message. Raises EOFError once closed and empty."""
        if max_n < 1:
            raise ValueError(f"max_n must be >= 1, got {max_n}")
        q = self._q
        while not q:  # as get(): our own future, so a cancellation always propagates
            if self.closed:
                raise EOFError("subscription closed")
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        if len(q) <= max_n:
            out = list(q)
            q.clear()
        else:
            out = [q.popleft() for _ in range(max_n)]
        self.delivered += len(out)
        return out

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

    async def get_within(self, timeout_s: float | None) -> Any | None:
        """The next message, or None if none arrives within ``timeout_s`` (None: wait forever).

        Use this rather than ``asyncio.wait_for(sub.get(), t)``: on Python 3.11 ``wait_for``
        returns the inner result instead of raising when the task is cancelled in the same loop
        iteration as a message arrives, so a cancelled loop built on it keeps running and
        whoever awaits the cancelled task waits forever (the ``VehicleLink.aclose`` hang). Here
        the task awaits our own future directly: cancellation always propagates, and a message
        that arrived meanwhile stays queued."""
        if self._q:
            self.delivered += 1
            return self._q.popleft()
        if self.closed:
            raise EOFError("subscription closed")
        loop = asyncio.get_running_loop()
        waiter: asyncio.Future[None] = loop.create_future()
        self._waiter = waiter
        handle = None if timeout_s is None else loop.call_later(
            max(0.0, timeout_s), lambda: waiter.done() or waiter.set_result(None))
        try:
            await waiter
        finally:
            self._waiter = None
            if handle is not None:
                handle.cancel()
        if self._q:
            self.delivered += 1
            return self._q.popleft()
        if self.closed:
            raise EOFError("subscription closed")
        return None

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

    def publish_many(self, msgs: list[Any]) -> None:
        """:meth:`publish` of each message in turn (one datagram's worth), in one step: every
        subscriber gets the messages it wants in order, with the same drops, and ``latest``
        ends the same; nothing can run in between either way (publish never awaits)."""
        if not msgs:
            return
        self.published += len(msgs)
        kind = type(msgs[0])
        if len(set(map(type, msgs))) == 1:  # (in C: no generator step per message)
            # One kind (a datagram of ADS-B reports, the flood case): each subscriber's filter
            # is asked once, not once per message.
            self._latest[kind] = msgs[-1]
            for sub in self._subs:
                kinds = sub.kinds
                if kinds is None or kind in kinds:
                    sub.put_many(msgs)
            return
        latest = self._latest
        for m in msgs:
            latest[type(m)] = m
        for sub in self._subs:
            kinds = sub.kinds
            if kinds is None:
                sub.put_many(msgs)
            else:
                wanted = [m for m in msgs if type(m) in kinds]
                if wanted:
                    sub.put_many(wanted)

    def latest(self, kind: type[M]) -> M | None:
        """Most recent message of type ``kind`` seen, or None."""
        return self._latest.get(kind)

    @property
    def subscriber_count(self) -> int:
        return len(self._subs)

    def total_drops(self) -> int:
        return sum(s.drops for s in self._subs)
