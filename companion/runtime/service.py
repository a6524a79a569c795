"""The companion service: the asyncio pump around the sans-I/O vehicle supervisor
(:class:`companion.mavlink.supervisor.Supervisor`). Everything about the vehicle is decided
there; this module only does I/O:

- **link**: :class:`~companion.runtime.vehicle_link.VehicleLink` (our 1 Hz HEARTBEAT, the
  transport, signing); every decoded message goes to ``supervisor.receive(msg, now)``;
- **timer**: ``supervisor.poll(now)`` at ``supervisor.deadline`` (decision cycles, transfer
  timeouts and retries, COLLISION at 1 Hz, link-loss detection);
- **actions**: messages to send, the state file (written before any later action: so before the
  first avoidance byte), the events file (JSON lines, docs/events.md), STATUSTEXT and log lines;
- **files**: ``--events``, ``mavlink.tlog_file``, ``mission.state_file`` (read at start: a
  previous run that died mid-avoidance has its operator mission put back first);
- **signals**: SIGINT/SIGTERM stop deciding and restore the operator's mission within
  ``service.shutdown_restore_timeout_s`` (20 s by default).

Under a flood the intake yields to the event loop every ``service.intake_batch`` messages so the
timer (decision cycles, transfers) keeps its timing. See docs/reliability.md.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import signal
import struct
import time
from collections import deque
from pathlib import Path
from typing import Any, TextIO

from companion.config import CompanionConfig
from companion.core.avoidance import AvoidanceCore
from companion.core.clock import VehicleClock
from companion.core.detection import warm_up
from companion.core.events import CountersEvent, Event
from companion.core.model import OwnState
from companion.mavlink.codec import (
    AdsbVehicle,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    MissionItemReached,
    ObstacleDistance3d,
    Statustext,
)
from companion.mavlink.supervisor import (
    Announce,
    Emit,
    Send,
    Supervisor,
    SupervisorCounters,
    WriteState,
    expected_total,
    flavour_name,
)
from companion.mavlink.vehicle_state import VehicleInfo
from companion.planner.optimal import manoeuvre_times
from companion.runtime.link import LinkError
from companion.runtime.state_file import AvoidanceState, StateFileError, quarantine, read_state, write_state
from companion.runtime.vehicle_link import MISSION_KINDS, VehicleLink

log = logging.getLogger("companion")

#: Cycle durations kept for the p99 figure (a ring: memory stays bounded).
CYCLE_SAMPLES = 4096
ServiceCounters = SupervisorCounters  # the name status tools and older tests know
#: What the supervisor is given (everything else on the link is not its business).
INTAKE_KINDS: frozenset[type] = frozenset({Heartbeat, GlobalPositionInt, HomePosition, AdsbVehicle, ObstacleDistance3d,
                                           MissionItemReached, Statustext}) | MISSION_KINDS

__all__ = ["CompanionService", "EventLog", "ServiceCounters", "TlogWriter", "expected_total", "flavour_name",
           "percentile", "preflight", "run_from_cli"]


def percentile(values: Any, q: float) -> float:
    """The ``q``-th percentile (0..100) of ``values`` (nearest rank), 0.0 when empty."""
    xs = sorted(values)
    if not xs:
        return 0.0
    k = min(len(xs) - 1, max(0, math.ceil(q / 100.0 * len(xs)) - 1))
    return float(xs[k])


class EventLog:
    """JSON lines, one object per event, flushed per line (a kill loses at most one line)."""

    def __init__(self, path: str | None) -> None:
        self._fh: TextIO | None = open(path, "a", encoding="utf-8") if path else None  # noqa: SIM115

    def write(self, event: Event | dict[str, Any]) -> None:
        if self._fh is None:
            return
        obj = event.to_json() if isinstance(event, Event) else event
        self._fh.write(json.dumps(obj, allow_nan=False, default=str) + "\n")
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class TlogWriter:
    """pymavlink's .tlog: an 8-byte big-endian microsecond wall-clock time before each packet.

    Simplification: the link hands over whole datagrams/stream chunks, so a record holds what one
    read returned (one packet per datagram on UDP, which is what autopilots send)."""

    def __init__(self, path: str) -> None:
        self._fh = open(path, "ab")  # noqa: SIM115

    def tap(self, _direction: str, data: bytes) -> None:
        self._fh.write(struct.pack(">Q", int(time.time() * 1e6)) + data)

    def close(self) -> None:
        self._fh.close()


def _recovered_state(path: Path) -> AvoidanceState | None:
    try:
        st = read_state(path)
    except StateFileError as exc:
        dest = quarantine(path)
        log.error("%s; moved aside to %s", exc, dest)
        return None
    return st if st is not None and st.avoidance_active else None


class CompanionService:
    """One companion attached to one vehicle. ``run(stop)`` returns an exit status."""

    def __init__(self, cfg: CompanionConfig, *, url: str | None = None, events_path: str | None = None) -> None:
        self.cfg = cfg
        self.url = url or cfg.mavlink.connect
        self.events = EventLog(events_path or cfg.logging.events_file)
        self.link: VehicleLink | None = None
        self.supervisor: Supervisor | None = None
        self.ready = asyncio.Event()  # set once home is known and the mission is in hand
        self.cycle_times_s: deque[float] = deque(maxlen=CYCLE_SAMPLES)  # decision compute times
        self.cycle_lateness_s: deque[float] = deque(maxlen=CYCLE_SAMPLES)  # start vs schedule
        self._kick = asyncio.Event()  # wakes the timer: its deadline moved earlier
        self._waiting_for: float | None = None  # the deadline the timer sleeps until
        self._tlog: TlogWriter | None = None
        self._counters_fallback = SupervisorCounters()

    # ------------------------------------------------------------------ views of the supervisor
    @property
    def counters(self) -> SupervisorCounters:
        return self.supervisor.counters if self.supervisor is not None else self._counters_fallback

    @property
    def core(self) -> AvoidanceCore | None:
        return self.supervisor.core if self.supervisor is not None else None

    @property
    def own(self) -> OwnState | None:
        return self.supervisor.own if self.supervisor is not None else None

    @property
    def vehicle(self) -> VehicleInfo | None:
        return self.supervisor.vehicle if self.supervisor is not None else None

    @property
    def clock(self) -> VehicleClock:
        assert self.supervisor is not None
        return self.supervisor.clock

    @property
    def blind(self) -> bool:
        return self.supervisor is not None and self.supervisor.blind

    def _now(self) -> float:
        """Vehicle time, seconds (see :mod:`companion.core.clock`)."""
        return self.clock.now(asyncio.get_running_loop().time())

    # ------------------------------------------------------------------ lifecycle
    async def run(self, stop: asyncio.Event) -> int:
        loop = asyncio.get_running_loop()
        try:
            self.link = VehicleLink(self.cfg.mavlink, url=self.url)
        except LinkError as exc:
            log.error("%s", exc)
            return 1
        st = _recovered_state(Path(self.cfg.mission.state_file))
        self.supervisor = Supervisor(self.cfg, recovered_mission=st.operator_mission if st else None,
                                     recovered_resume_seq=st.resume_seq if st else None)
        if self.cfg.mavlink.tlog_file:
            self._tlog = TlogWriter(self.cfg.mavlink.tlog_file)
            self.link.conn.taps.append(self._tlog.tap)
        try:
            await self.link.open()
        except (LinkError, OSError) as exc:
            log.error("cannot open %s: %s", self.url, exc)
            return 1
        log.info("listening for a vehicle on %s", self.link.conn.local_url())
        if self.cfg.planner.strategy == "optimal":
            escape_s, within_s = manoeuvre_times(self.cfg)
            log.info("moving ADS-B traffic: an advisory until the alert volume is %s ahead (planner.manoeuvre_within_s "
                     "%s; this vehicle gets out of the way sideways in %.1f s with planner.manoeuvre_reaction_s)",
                     "the look-ahead" if within_s is None else f"{within_s:.1f} s", self.cfg.planner.manoeuvre_within_s,
                     escape_s)
        if self.cfg.safety.crewed_volume.enabled and self.cfg.planner.strategy != "optimal":
            log.warning("safety.crewed_volume is only used by planner.strategy optimal; %s checks every track "
                        "against the main volume", self.cfg.planner.strategy)
        svc = self.cfg.service
        # Three queues, each drained by its own task: heartbeats (link supervision) and
        # mission-protocol replies are never held up or pushed out by a flood of telemetry.
        subs = [self.link.bus.subscribe([Heartbeat], maxsize=64),
                self.link.bus.subscribe(MISSION_KINDS, maxsize=512),
                self.link.bus.subscribe(INTAKE_KINDS - MISSION_KINDS - {Heartbeat}, maxsize=svc.intake_queue_size)]
        tasks = [loop.create_task(self._intake(subs[0]), name="heartbeat-intake"),
                 loop.create_task(self._intake(subs[1]), name="mission-intake"),
                 loop.create_task(self._intake(subs[2]), name="intake"),
                 loop.create_task(self._timer(), name="timer")]
        try:
            stop_task = loop.create_task(stop.wait())
            done, _ = await asyncio.wait([stop_task, *tasks], return_when=asyncio.FIRST_COMPLETED)
            for t in done:
                if t is not stop_task and t.exception() is not None:
                    raise t.exception()  # type: ignore[misc]
            stop_task.cancel()
            await self._shutdown()
            return 0
        finally:
            if self.supervisor is not None:
                self._dispatch(self.supervisor.abort(loop.time()))
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
            for s in subs:
                s.close()
            await self.link.aclose()
            summary = self.stats()
            with contextlib.suppress(Exception):
                self.events.write(CountersEvent(t_s=self._now(), extra=summary))
            self.events.close()
            if self._tlog:
                self._tlog.close()
            log.info("counters: %s", {k: v for k, v in vars(self.counters).items() if v})
            log.info("link: %s", summary["parser"])

    async def _shutdown(self) -> None:
        """Stop deciding; if an avoidance is on the vehicle, put the operator's mission back."""
        sup = self.supervisor
        assert sup is not None
        loop = asyncio.get_running_loop()
        log.info("stopping")
        self._dispatch(sup.shutdown(loop.time()))
        self._kick.set()
        if sup.shutdown_complete:
            return
        deadline = loop.time() + self.cfg.service.shutdown_restore_timeout_s
        while not sup.shutdown_complete and loop.time() < deadline:
            await asyncio.sleep(0.05)
        if sup.core is not None and sup.core.active is not None:
            log.error("could not restore the operator's mission before exit; the state file keeps it "
                      "and the next start restores it")
        else:
            log.info("operator's mission restored")

    def stats(self) -> dict[str, Any]:
        """Counters, link/parser statistics and cycle-time figures (JSON-able)."""
        out: dict[str, Any] = {"counters": {k: v for k, v in vars(self.counters).items() if v}}
        if self.link is not None:
            conn = self.link.conn
            out["parser"] = {k: v for k, v in conn.parser_totals().items() if v}
            out["transport"] = {k: v for k, v in vars(conn.transport.stats).items() if v}
            out["bus_drops"] = conn.bus.total_drops()
        else:
            out["parser"] = {}
        if self.core is not None:
            out["tracker"] = {k: v for k, v in self.core.tracker.counters.items() if v}
            out["tracks"] = len(self.core.tracker)
        out["cycle_p99_s"] = round(percentile(self.cycle_times_s, 99), 6)
        out["cycle_max_s"] = round(self.counters.max_cycle_s, 6)
        out["cycle_late_p99_s"] = round(percentile(self.cycle_lateness_s, 99), 6)
        return out

    # ------------------------------------------------------------------ pump
    async def _intake(self, sub: Any) -> None:
        """Every message of ``sub`` to the supervisor, in order. Messages are taken from the
        queue as many at a time as are waiting (up to the yield point): the same messages in
        the same order as one ``get`` each, without an await per message in a flood."""
        sup = self.supervisor
        assert sup is not None
        loop = asyncio.get_running_loop()
        batch = self.cfg.service.intake_batch
        handled = 0
        while True:
            try:
                msgs = await sub.get_batch(batch - handled % batch)
            except EOFError:
                return  # the subscription was closed
            for msg in msgs:
                self._dispatch(sup.receive(msg, loop.time()))
                d = sup.deadline
                if d is not None and (self._waiting_for is None or d < self._waiting_for):
                    self._kick.set()  # the timer must wake earlier than it planned
            handled += len(msgs)
            if handled % batch == 0:
                await asyncio.sleep(0)  # let the timer (cycles, transfers) run under a flood

    async def _timer(self) -> None:
        sup = self.supervisor
        assert sup is not None
        loop = asyncio.get_running_loop()
        while True:
            d = sup.deadline
            now = loop.time()
            if d is None or d > now:
                self._kick.clear()
                self._waiting_for = d
                # call_at + Event.wait rather than wait_for: a cancellation that races the
                # event being set is never swallowed (Python 3.11 wait_for can), so shutdown
                # always ends this task.
                handle = loop.call_at(d, self._kick.set) if d is not None else None
                try:
                    await self._kick.wait()
                finally:
                    self._waiting_for = None
                    if handle is not None:
                        handle.cancel()
                continue
            cycles = sup.counters.cycles
            t0 = time.perf_counter()
            actions = sup.poll(now)
            dt = time.perf_counter() - t0
            if sup.counters.cycles != cycles:
                self.cycle_times_s.append(dt)
                if sup.last_cycle_late_s is not None:
                    self.cycle_lateness_s.append(max(0.0, sup.last_cycle_late_s))
                sup.counters.max_cycle_s = max(sup.counters.max_cycle_s, dt)
            self._dispatch(actions)
            await asyncio.sleep(0)

    def _dispatch(self, actions: list[Any]) -> None:
        """Carry out the supervisor's actions, in order."""
        link = self.link
        for a in actions:
            if isinstance(a, Send):
                if link is not None:
                    link.send(a.msg)
            elif isinstance(a, Emit):
                self.events.write(a.event)
            elif isinstance(a, WriteState):
                self._write_state(a)
            elif isinstance(a, Announce):
                if link is not None:
                    link.send(Statustext(severity=a.severity, text=a.text[:50]))
                log.info("STATUSTEXT: %s", a.text)
        sup = self.supervisor
        if sup is not None and sup.ready and not self.ready.is_set():
            self.ready.set()

    def _write_state(self, a: WriteState) -> None:
        st = AvoidanceState(operator_mission=a.operator_mission, avoidance_active=a.avoidance_active,
                            resume_seq=a.resume_seq, vehicle_system_id=a.vehicle_system_id, flavour=a.flavour,
                            t_s=time.time())
        try:
            write_state(self.cfg.mission.state_file, st)
        except (OSError, StateFileError) as exc:
            # Avoiding matters more than the record of it: carry on, loudly.
            self.counters.internal_errors += 1
            log.error("cannot write the state file %s: %s", self.cfg.mission.state_file, exc)


# ---------------------------------------------------------------------------------------------
# CLI entry


def preflight(cfg: CompanionConfig, events_path: str | None) -> str | None:
    """Check the files the service must write before touching the vehicle: a state file that
    cannot be written would otherwise surface only at the first avoidance. Returns the problem
    as one line, or None."""
    state_dir = Path(cfg.mission.state_file).resolve().parent
    try:
        state_dir.mkdir(parents=True, exist_ok=True)
        probe = state_dir / f".companion-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        return f"mission.state_file {cfg.mission.state_file}: directory not writable ({exc.strerror or exc})"
    for what, path in (("--events / logging.events_file", events_path or cfg.logging.events_file),
                       ("mavlink.tlog_file", cfg.mavlink.tlog_file)):
        if path:
            try:
                with open(path, "ab"):
                    pass
            except OSError as exc:
                return f"{what} {path}: cannot write ({exc.strerror or exc})"
    return None


def run_from_cli(cfg: CompanionConfig, args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, cfg.logging.level), format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")
    url = getattr(args, "connect", None) or cfg.mavlink.connect
    try:
        from companion.runtime.link import parse_url

        parse_url(url)
    except LinkError as exc:
        log.error("%s", exc)
        return 1
    events_path = getattr(args, "events", None)
    problem = preflight(cfg, events_path)
    if problem is not None:
        log.error("%s", problem)
        return 1
    # Compile (or load from cache) the detection kernels before the first decision cycle: a
    # first compile takes seconds, and inside a cycle it would stall the event loop.
    t0 = time.monotonic()
    try:
        backend = warm_up()
    except (ImportError, ValueError) as exc:
        log.error("%s", exc)
        return 1
    except Exception as exc:  # noqa: BLE001 - a kernel that does not compile must not fly
        log.error("the compiled detection kernels failed to build (%s: %s); COMPANION_KERNEL=numpy runs without them",
                  type(exc).__name__, str(exc).splitlines()[0] if str(exc) else "")
        return 1
    log.info("detection backend %s (ready in %.1f s)", backend, time.monotonic() - t0)
    service = CompanionService(cfg, url=url, events_path=events_path)

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, stop.set)
        return await service.run(stop)

    return asyncio.run(main())
