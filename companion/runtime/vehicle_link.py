"""asyncio side of the vehicle link: our 1 Hz heartbeat, discovery and link-loss supervision
(the decisions live in :mod:`companion.mavlink.vehicle_state`), signing-key loading, and the thin driver
that runs one sans-I/O mission transfer over a link.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from companion.runtime.bus import Bus
from companion.mavlink.codec import (
    CommandAck,
    Heartbeat,
    Message,
    MissionAck,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionItemLegacy,
    MissionRequestInt,
    MissionRequestLegacy,
    parse_signing_key,
)
from companion.config import MavlinkConfig, MissionConfig
from companion.runtime.link import Connection, LinkError
from companion.mavlink.mission_protocol import Peer, Timing, Transfer
from companion.mavlink.vehicle_state import HeartbeatSchedule, LinkEvent, VehicleInfo, VehicleMonitor, our_heartbeat

log = logging.getLogger(__name__)

MISSION_KINDS: frozenset[type] = frozenset({
    MissionRequestInt, MissionRequestLegacy, MissionAck, MissionCount, MissionItemInt, MissionItemLegacy,
    MissionCurrent, CommandAck,
})


def load_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key file (32 raw bytes or 64 hex characters)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LinkError(f"{p}: cannot read signing key file: {exc.strerror or exc}") from None
    try:
        return parse_signing_key(data, source=str(p))
    except ValueError as exc:
        raise LinkError(str(exc)) from None


class MessageLink(Protocol):
    bus: Bus

    def send(self, msg: Message) -> bool: ...


class VehicleLink:
    """One connection to a vehicle: sends our HEARTBEAT at 1 Hz, discovers the autopilot,
    tracks link loss. ``events`` collects (time, LinkEvent) for the service to read;
    ``on_event`` is called for each as it happens."""

    def __init__(
        self,
        cfg: MavlinkConfig,
        *,
        url: str | None = None,
        on_event: Callable[[LinkEvent, VehicleInfo | None], None] | None = None,
    ) -> None:
        key = load_signing_key(cfg.signing_key_file) if cfg.signing_key_file else None
        self.cfg = cfg
        self.conn = Connection(url or cfg.connect, system_id=cfg.system_id, component_id=cfg.component_id,
                               signing_key=key)
        self.monitor = VehicleMonitor(heartbeat_timeout_s=cfg.heartbeat_timeout_s,
                                      target_system=cfg.target_system, target_component=cfg.target_component)
        self.on_event = on_event
        self.events: list[tuple[float, LinkEvent]] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._discovered = asyncio.Event()
        self._schedule = HeartbeatSchedule()

    @property
    def bus(self) -> Bus:
        return self.conn.bus

    @property
    def vehicle(self) -> VehicleInfo | None:
        return self.monitor.vehicle

    def send(self, msg: Message) -> bool:
        return self.conn.send(msg)

    async def open(self) -> "VehicleLink":
        await self.conn.open()
        loop = asyncio.get_running_loop()
        self._hb_sub = self.bus.subscribe([Heartbeat], maxsize=64)
        self._tasks = [loop.create_task(self._heartbeat_loop()), loop.create_task(self._monitor_loop())]
        return self

    async def _heartbeat_loop(self) -> None:
        loop = asyncio.get_running_loop()
        hb = our_heartbeat()
        while True:
            now = loop.time()
            if self._schedule.due(now):
                self.conn.send(hb)
            assert self._schedule.next_s is not None
            await asyncio.sleep(max(0.0, self._schedule.next_s - loop.time()))

    def _emit(self, events: list[LinkEvent], now: float) -> None:
        for ev in events:
            self.events.append((now, ev))
            if ev is LinkEvent.DISCOVERED:
                self._discovered.set()
            if self.on_event is not None:
                self.on_event(ev, self.monitor.vehicle)

    async def _monitor_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            d = self.monitor.deadline
            timeout = None if d is None else max(0.0, d - loop.time())
            try:
                msg = await self._hb_sub.get_within(timeout)
            except EOFError:
                return  # closed
            now = loop.time()
            if msg is not None:
                self._emit(self.monitor.on_message(msg, now), now)
            self._emit(self.monitor.poll(now), now)

    async def wait_for_vehicle(self, timeout_s: float) -> VehicleInfo:
        """The discovered autopilot; raises LinkError if no heartbeat arrives in time."""
        try:
            await asyncio.wait_for(self._discovered.wait(), timeout_s)
        except TimeoutError:
            raise LinkError(f"no heartbeat from an autopilot on {self.conn.local_url()} within {timeout_s:g} s") from None
        assert self.monitor.vehicle is not None
        return self.monitor.vehicle

    def peer(self) -> Peer:
        v = self.monitor.vehicle
        if v is None:
            raise LinkError("no vehicle discovered yet")
        return Peer(own_system=self.conn.system_id, own_component=self.conn.component_id,
                    target_system=v.system_id, target_component=v.component_id, flavour=v.flavour)

    def close(self) -> None:
        sub = getattr(self, "_hb_sub", None)
        if sub is not None:
            sub.close()
        for t in self._tasks:
            t.cancel()
        self._tasks = []
        self.conn.close()

    async def aclose(self, *, timeout_s: float = 2.0) -> None:
        """Stop our tasks and close the connection; returns within ``timeout_s`` whatever the
        vehicle did (a task that ignores its cancellation is abandoned, not waited for)."""
        tasks, self._tasks = self._tasks, []
        sub = getattr(self, "_hb_sub", None)
        if sub is not None:
            sub.close()  # the monitor loop ends on its own even if a cancel were lost
        for t in tasks:
            t.cancel()
        try:
            if tasks:
                await asyncio.wait(tasks, timeout=timeout_s)
        finally:
            for t in tasks:
                if not t.done():
                    log.warning("vehicle link task %s did not stop within %g s; abandoned", t.get_name(), timeout_s)
                elif not t.cancelled() and t.exception() is not None:
                    log.error("vehicle link task %s had failed: %r", t.get_name(), t.exception())
            self.conn.close()

    async def __aenter__(self) -> "VehicleLink":
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()


def timing_from_config(cfg: MissionConfig) -> Timing:
    return Timing(step_timeout_s=cfg.step_timeout_s, max_retries=cfg.max_retries)


async def run_transfer(link: MessageLink, transfer: Transfer, *, clock: Callable[[], float] | None = None) -> Any:
    """Run ``transfer`` to completion over ``link`` and return its result (raises its
    MissionError). Cancelling the task cancels the transfer on the vehicle too."""
    loop = asyncio.get_running_loop()
    now_fn = clock or loop.time
    sub = link.bus.subscribe(MISSION_KINDS, maxsize=512)
    try:
        for m in transfer.start(now_fn()):
            link.send(m)
        while not transfer.done:
            d = transfer.deadline
            timeout = None if d is None else max(0.0, d - now_fn())
            msg = await sub.get_within(timeout)
            now = now_fn()
            out = transfer.receive(msg, now) if msg is not None else []
            out += transfer.poll(now)
            for m in out:
                link.send(m)
        return transfer.result
    except asyncio.CancelledError:
        for m in transfer.cancel(now_fn(), "cancelled (shutdown)"):
            link.send(m)
        raise
    finally:
        sub.close()
