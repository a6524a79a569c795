"""The companion service: asyncio wiring of link -> ownship/tracks -> decision core -> mission
transfers, plus ground-station reporting. The only place (with the link layer and the CLIs)
that does I/O or reads the clock; every decision is made by the pure
:class:`companion.avoidance.AvoidanceCore` and the sans-I/O mission protocol.

Tasks (one process, one event loop):

- **intake**: every vehicle message is converted at once (positions into the local frame about
  HOME_POSITION, traffic into TrafficReports fed to the tracker) so telemetry is never held up
  by a slow step; a report from a new track wakes the decision loop early.
- **decide**: the decision cycle at ``planner.cycle_hz`` (and on wake-ups) asks the core for a
  decision; a requested mission change goes to the mission worker (a newer one supersedes a
  queued one).
- **mission worker**: one transfer at a time (download on connect and when the mission changes
  from outside; upload-and-verify of avoidance and restore missions). The state file is written
  *before* the first avoidance upload and after every completed change.
- **report**: COLLISION at 1 Hz per active threat, STATUSTEXT on manoeuvres/restores
  (rate-limited), the ``--events`` JSON lines.

Trust: telemetry and mission traffic are accepted only from the vehicle's autopilot (system id
of the first autopilot heartbeat, component 1); traffic reports from the vehicle's system id and
``mavlink.trusted_traffic_sources``. Anything else on the link is counted and ignored, because a
second system on the same radio link must not be able to inject threats or positions.

Hardening (docs/reliability.md):

- Bad input never stops a task: every refused or untrusted message is counted (``counters``,
  also written as a ``counters`` event at exit) and logged at most once per
  :data:`LOG_EVERY_S` per reason with the running count; an exception while handling one message
  or one decision cycle is logged, counted (``internal_errors``) and the task carries on.
- Suspect (spoof-like) ADS-B tracks are avoided like any other track (a false avoidance is
  cheaper than a collision) but each raises a ``suspect_track`` event with its reason, a
  ``suspect_tracks`` counter and a rate-limited STATUSTEXT ``AVOID: suspect ADS-B A1B2C3
  (teleport)``.
- Blind: no vehicle heartbeat for ``mavlink.heartbeat_timeout_s`` (link lost), or no position
  telemetry for that long while heartbeats still arrive: no decisions and no uploads until it
  is back; then a STATUSTEXT warning, and tracks that aged out meanwhile are dropped at the
  first cycle (they are dead-reckoned on the vehicle clock, which keeps running while blind).
- Vehicle reboot (``time_boot_ms`` jumps back): tracks, the ownship state and pop-up judgement
  are reset; the message rates and HOME_POSITION are requested again (an autopilot forgets them);
  an active avoidance is restored, otherwise the mission is downloaded afresh.
- Under a flood the intake yields to the event loop every :data:`INTAKE_BATCH` messages so the
  decision cycle and mission transfers keep their timing.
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from companion.avoidance import AvoidanceCore, MissionChange
from companion.codec import (
    AdsbVehicle,
    Collision,
    CommandLong,
    GlobalPositionInt,
    HomePosition,
    MissionCurrent,
    MissionItemReached,
    ObstacleDistance3d,
    Statustext,
)
from companion.config import CompanionConfig
from companion.geo import GeoOrigin, geodetic_to_local
from companion.link import LinkError
from companion.mission_protocol import (
    DownloadTransfer,
    Flavour,
    MissionError,
    UploadAndVerify,
)
from companion.model import MissionItem, OwnState, ThreatLevel
from companion.state_file import AvoidanceState, StateFileError, quarantine, read_state, write_state
from companion.tracking import SuspectEvent, base_track_id, is_shadow_id
from companion.traffic_reports import Refused, adsb_to_report, radar_to_report
from companion.vehicle_clock import VehicleClock
from companion.vehicle_link import VehicleLink, run_transfer, timing_from_config
from companion.vehicle_state import LinkEvent, VehicleInfo

log = logging.getLogger("companion")

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_DO_CHANGE_SPEED = 178
MSG_GLOBAL_POSITION_INT = 33
MSG_MISSION_CURRENT = 42
MSG_HOME_POSITION = 242
MSG_ADSB_VEHICLE = 246
MAV_COLLISION_SRC_ADSB = 0
MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT = 1
MAV_COLLISION_ACTION_REPORT = 1
MAV_COLLISION_ACTION_ASCEND_OR_DESCEND = 2
MAV_COLLISION_ACTION_MOVE_HORIZONTALLY = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6

_TRACKER_REJECTIONS = ("rejected_nan", "rejected_range", "rejected_speed", "rejected_jump", "rejected_old",
                       "rejected_time", "own_echo")

SHUTDOWN_RESTORE_TIMEOUT_S = 20.0
STATUSTEXT_MIN_INTERVAL_S = 1.0
#: Suspect-track STATUSTEXT: at most one per address in this long, and one per 2 s overall.
SUSPECT_ALERT_PER_TRACK_S = 10.0
SUSPECT_ALERT_ANY_S = 2.0
#: A repeated bad-input log line (same reason) at most this often, with the running count.
LOG_EVERY_S = 10.0
#: Messages handled by the intake between yields to the event loop.
INTAKE_BATCH = 200
#: Extra (woken) decision cycles at most this often, wall seconds.
MIN_WAKE_SPACING_S = 0.1
#: Cycle durations kept for the p99 figure (a ring: memory stays bounded).
CYCLE_SAMPLES = 4096


@dataclass
class ServiceCounters:
    """What the service saw and did; logged at exit and shown by status displays."""

    positions: int = 0
    adsb_reports: int = 0
    radar_reports: int = 0
    rejected_reports: int = 0
    untrusted_messages: int = 0
    unknown_radar_frames: int = 0
    zero_positions: int = 0
    cycles: int = 0
    uploads_ok: int = 0
    uploads_failed: int = 0
    downloads: int = 0
    restores: int = 0
    cycle_overruns: int = 0
    max_cycle_s: float = 0.0
    suspect_tracks: int = 0
    suspect_alerts_suppressed: int = 0
    internal_errors: int = 0
    blind_cycles: int = 0
    reboots: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def bump(self, reason: str) -> int:
        """Count ``reason`` in ``extra``; returns the new count."""
        n = self.extra.get(reason, 0) + 1
        self.extra[reason] = n
        return n


class RateLimitedLog:
    """One log line per reason per ``every_s`` (wall seconds), carrying the running count, so a
    flood of bad input is visible without flooding the log."""

    def __init__(self, logger: logging.Logger, every_s: float = LOG_EVERY_S) -> None:
        self._log = logger
        self._every_s = every_s
        self._last: dict[str, float] = {}

    def __call__(self, level: int, reason: str, count: int, what: str) -> None:
        now = time.monotonic()
        last = self._last.get(reason)
        if last is not None and now - last < self._every_s:
            return
        if len(self._last) > 1000:
            self._last.clear()
        self._last[reason] = now
        self._log.log(level, "%s (%s; %d so far)", what, reason, count)


def percentile(values: Any, q: float) -> float:
    """The ``q``-th percentile (0..100) of ``values`` (nearest rank), 0.0 when empty."""
    xs = sorted(values)
    if not xs:
        return 0.0
    k = min(len(xs) - 1, max(0, math.ceil(q / 100.0 * len(xs)) - 1))
    return float(xs[k])


class EventLog:
    """JSON lines, one object per decision, flushed per line (a kill loses at most one line)."""

    def __init__(self, path: str | None) -> None:
        self._fh: TextIO | None = open(path, "a", encoding="utf-8") if path else None  # noqa: SIM115

    def write(self, event: dict[str, Any]) -> None:
        if self._fh is None:
            return
        self._fh.write(json.dumps(event, allow_nan=False, default=str) + "\n")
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


def flavour_name(flavour: Flavour) -> str:
    return "px4" if flavour is Flavour.PX4 else "ardupilot"


def expected_total(items: tuple[MissionItem, ...] | list[MissionItem], flavour: str) -> int:
    """MISSION_CURRENT.total for a stored mission: ArduPilot excludes home."""
    return len(items) - 1 if flavour == "ardupilot" else len(items)


class CompanionService:
    """One companion attached to one vehicle. ``run(stop)`` returns an exit status."""

    def __init__(self, cfg: CompanionConfig, *, url: str | None = None, events_path: str | None = None) -> None:
        self.cfg = cfg
        self.url = url or cfg.mavlink.connect
        self.events = EventLog(events_path or cfg.logging.events_file)
        self.counters = ServiceCounters()
        self.link: VehicleLink | None = None
        self.vehicle: VehicleInfo | None = None
        self.home: GeoOrigin | None = None
        self.own: OwnState | None = None
        self.core: AvoidanceCore | None = None
        self.flavour = "ardupilot"
        self.current_seq = 0
        self.reached_seq: int | None = None
        self.vehicle_total: int | None = None
        self.blind = False
        self._wake = asyncio.Event()
        self._mission_wanted = asyncio.Event()
        self._pending: MissionChange | None = None
        self._need_download = True
        self._transfer_running = False
        self._expected_total: int | None = None
        self._total_mismatch = 0
        self._last_statustext = -math.inf
        self._last_collision: dict[tuple[bool, int], float] = {}
        self._tlog: TlogWriter | None = None
        self.clock = VehicleClock()  # decisions run on the vehicle's time base (sim time in SITL)
        self.ready = asyncio.Event()  # set once home is known and the mission is in hand
        self.cycle_times_s: deque[float] = deque(maxlen=CYCLE_SAMPLES)  # decision compute times
        self.cycle_lateness_s: deque[float] = deque(maxlen=CYCLE_SAMPLES)  # start vs schedule
        self.telemetry_stale = False
        self._ratelog = RateLimitedLog(log)
        self._suspect_last: dict[int, float] = {}
        self._suspect_last_any = -math.inf

    # ------------------------------------------------------------------ lifecycle
    async def run(self, stop: asyncio.Event) -> int:
        loop = asyncio.get_running_loop()
        try:
            self.link = VehicleLink(self.cfg.mavlink, url=self.url, on_event=self._on_link_event)
        except LinkError as exc:
            log.error("%s", exc)
            return 1
        if self.cfg.mavlink.tlog_file:
            self._tlog = TlogWriter(self.cfg.mavlink.tlog_file)
            self.link.conn.taps.append(self._tlog.tap)
        try:
            await self.link.open()
        except (LinkError, OSError) as exc:
            log.error("cannot open %s: %s", self.url, exc)
            return 1
        log.info("listening for a vehicle on %s", self.link.conn.local_url())
        tasks: list[asyncio.Task[Any]] = []
        try:
            vehicle = await self._wait_vehicle(stop)
            if vehicle is None:
                return 0
            self.vehicle = vehicle
            self.flavour = flavour_name(vehicle.flavour)
            log.info("vehicle: system %d component %d, %s", vehicle.system_id, vehicle.component_id, self.flavour)
            tasks.append(loop.create_task(self._intake(), name="intake"))
            self._request_streams()
            if not await self._wait_home(stop):
                return 0
            assert self.home is not None
            self.core = AvoidanceCore(self.cfg, home=self.home, flavour=self.flavour)
            sc = self.cfg.safety
            radius = sc.radius_m + sc.horizontal_margin_m
            self.core.tracker.set_popup_volume(
                radius, (sc.height_m if sc.volume == "cylinder" else sc.radius_m) + sc.vertical_margin_m,
                sphere=sc.volume == "sphere")
            tasks.append(loop.create_task(self._mission_worker(), name="mission"))
            await self._recover_from_state_file()
            tasks.append(loop.create_task(self._decide_loop(), name="decide"))
            tasks.append(loop.create_task(self._report_loop(), name="report"))
            stop_task = loop.create_task(stop.wait())
            done, _ = await asyncio.wait([stop_task, *tasks], return_when=asyncio.FIRST_COMPLETED)
            for t in done:
                if t is not stop_task and t.exception() is not None:
                    raise t.exception()  # type: ignore[misc]
            stop_task.cancel()
            await self._shutdown(tasks)
            return 0
        finally:
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
            await self.link.aclose()
            summary = self.stats()
            with contextlib.suppress(Exception):
                self._event({"t_s": round(self._now(), 3), "type": "counters", **summary})
            self.events.close()
            if self._tlog:
                self._tlog.close()
            log.info("counters: %s", {k: v for k, v in vars(self.counters).items() if v})
            log.info("link: %s", summary["parser"])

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
        times = list(self.cycle_times_s)
        out["cycle_p99_s"] = round(percentile(times, 99), 6)
        out["cycle_max_s"] = round(self.counters.max_cycle_s, 6)
        out["cycle_late_p99_s"] = round(percentile(self.cycle_lateness_s, 99), 6)
        return out

    async def _wait_vehicle(self, stop: asyncio.Event) -> VehicleInfo | None:
        assert self.link is not None
        while not stop.is_set():
            try:
                return await self.link.wait_for_vehicle(5.0)
            except LinkError as exc:
                log.warning("%s; still waiting", exc)
        return None

    async def _wait_home(self, stop: asyncio.Event) -> bool:
        """Wait for HOME_POSITION (never take lat/lon 0/0 as a place). Re-ask every 2 s."""
        while self.home is None and not stop.is_set():
            self._request_message(MSG_HOME_POSITION)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), 2.0)
            self._wake.clear()
            if self.home is None:
                log.info("waiting for the vehicle's home position")
        return self.home is not None

    async def _shutdown(self, tasks: list[asyncio.Task[Any]]) -> None:
        """Stop deciding; if an avoidance is on the vehicle, put the operator's mission back."""
        for t in tasks:
            if t.get_name() in ("decide", "report"):
                t.cancel()
        core = self.core
        if core is None:
            return
        if core.active is None and not self._transfer_running:
            return
        log.warning("shutting down with an avoidance active: restoring the operator's mission")
        # Let a running transfer finish (bounded), then restore.
        deadline = asyncio.get_running_loop().time() + SHUTDOWN_RESTORE_TIMEOUT_S
        change = core.restore_now(self.current_seq)
        if change is not None:
            self._submit(change)
        while (core.active is not None or self._pending is not None or self._transfer_running) and \
                asyncio.get_running_loop().time() < deadline:
            await asyncio.sleep(0.1)
        if core.active is not None:
            log.error("could not restore the operator's mission before exit; the state file keeps it "
                      "and the next start restores it")
        else:
            log.info("operator's mission restored")

    # ------------------------------------------------------------------ outgoing helpers
    def _target(self) -> tuple[int, int]:
        assert self.vehicle is not None
        return self.vehicle.system_id, self.vehicle.component_id

    def _command(self, command: int, *params: float) -> None:
        assert self.link is not None
        ts, tc = self._target()
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send(CommandLong(target_system=ts, target_component=tc, command=command,
                                   param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                                   param5=p[4], param6=p[5], param7=p[6]))

    def _request_streams(self) -> None:
        """ArduCopter streams almost nothing until asked: ask for what we use."""
        for msg_id, hz in ((MSG_GLOBAL_POSITION_INT, 10.0), (MSG_MISSION_CURRENT, 2.0), (MSG_ADSB_VEHICLE, 5.0)):
            self._command(MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)

    def _request_message(self, msg_id: int) -> None:
        self._command(MAV_CMD_REQUEST_MESSAGE, float(msg_id))

    def _statustext(self, text: str, severity: int = MAV_SEVERITY_NOTICE, *, force: bool = False) -> None:
        now = asyncio.get_running_loop().time()
        if not force and now - self._last_statustext < STATUSTEXT_MIN_INTERVAL_S:
            return
        self._last_statustext = now
        assert self.link is not None
        self.link.send(Statustext(severity=severity, text=text[:50]))
        log.info("STATUSTEXT: %s", text)

    def _event(self, ev: dict[str, Any]) -> None:
        self.events.write(ev)

    def _now(self) -> float:
        """Vehicle time, seconds (see :mod:`companion.vehicle_clock`)."""
        return self.clock.now(asyncio.get_running_loop().time())

    # ------------------------------------------------------------------ intake
    def _trusted_vehicle(self, msg: Any) -> bool:
        v = self.vehicle
        return v is not None and msg.src_system == v.system_id and msg.src_component == v.component_id

    def _trusted_traffic(self, msg: Any) -> bool:
        v = self.vehicle
        return v is not None and (msg.src_system == v.system_id or msg.src_system in self.cfg.mavlink.trusted_traffic_sources)

    async def _intake(self) -> None:
        assert self.link is not None
        kinds = [GlobalPositionInt, HomePosition, AdsbVehicle, ObstacleDistance3d, MissionCurrent, MissionItemReached]
        sub = self.link.bus.subscribe(kinds, maxsize=20000)
        loop = asyncio.get_running_loop()
        handled = 0
        async for msg in sub:
            try:
                self._take(msg, loop.time())
            except Exception:  # noqa: BLE001 - one bad message must not stop the intake
                self.counters.internal_errors += 1
                log.exception("error handling %s; carrying on", type(msg).__name__)
            handled += 1
            if handled % INTAKE_BATCH == 0:
                await asyncio.sleep(0)  # let the decision cycle and transfers run under a flood

    def _untrusted(self, msg: Any) -> None:
        n = self.counters.untrusted_messages = self.counters.untrusted_messages + 1
        self._ratelog(logging.WARNING, f"untrusted_{type(msg).__name__}", n,
                      f"ignoring {type(msg).__name__} from system {msg.src_system} component {msg.src_component}")

    def _take(self, msg: Any, wall: float) -> None:
        """One vehicle message (any kind the intake subscribes to), received at ``wall``."""
        if isinstance(msg, GlobalPositionInt) and self._trusted_vehicle(msg):
            if self.clock.observe(wall, msg.time_boot_ms):
                self._on_reboot(wall)
        now = self.clock.now(wall)
        if isinstance(msg, (AdsbVehicle, ObstacleDistance3d)):
            if not self._trusted_traffic(msg):
                self._untrusted(msg)
                return
            self._on_traffic(msg, now)
            return
        if not self._trusted_vehicle(msg):
            self._untrusted(msg)
            return
        if isinstance(msg, GlobalPositionInt):
            self._on_position(msg, now)
        elif isinstance(msg, HomePosition):
            self._on_home(msg)
        elif isinstance(msg, MissionCurrent):
            self._on_mission_current(msg)
        elif isinstance(msg, MissionItemReached):
            self.reached_seq = msg.seq

    def _on_reboot(self, wall: float) -> None:
        """``time_boot_ms`` went backwards: the autopilot restarted. Everything stamped on the old
        time base is void; the autopilot has also forgotten our message rates."""
        self.counters.reboots += 1
        log.warning("the vehicle's clock jumped backwards (reboot?): dropping tracks and re-syncing")
        self._event({"t_s": round(self.clock.now(wall), 3), "type": "vehicle_reboot"})
        self.own = None
        self.reached_seq = None
        if self.vehicle is not None:
            self._request_streams()
            self._request_message(MSG_HOME_POSITION)
        core = self.core
        if core is None:
            return
        core.tracker.reset()
        core.levels = {}
        if core.active is not None:
            change = core.restore_now(self.current_seq)
            if change is not None:
                self._submit(change)
        elif core.operator_items is not None and not self._transfer_running and self._pending is None:
            self._need_download = True  # re-read the plan: what survived the reboot is the truth
            self._mission_wanted.set()

    def _on_home(self, msg: HomePosition) -> None:
        if abs(msg.lat_deg) < 1e-7 and abs(msg.lon_deg) < 1e-7:
            return
        if not (math.isfinite(msg.lat_deg) and math.isfinite(msg.lon_deg) and abs(msg.lat_deg) <= 89.0):
            return
        home = GeoOrigin(lat_deg=msg.lat_deg, lon_deg=msg.lon_deg, alt_amsl_m=msg.alt_amsl_m)
        if self.home is None:
            log.info("home: %.7f %.7f %.1f m AMSL", home.lat_deg, home.lon_deg, home.alt_amsl_m)
            self.home = home
            self._wake.set()
        elif self.core is not None and (abs(home.lat_deg - self.home.lat_deg) > 1e-6 or abs(home.lon_deg - self.home.lon_deg) > 1e-6):
            # A new home re-bases the local frame; the tracks are in the old one, so drop them.
            log.warning("home moved; re-basing the local frame and dropping tracks")
            self.home = home
            self.core.home = home
            self.core.tracker.reset()

    def _on_position(self, msg: GlobalPositionInt, now: float) -> None:
        if self.home is None:
            return
        if abs(msg.lat_deg) < 1e-7 and abs(msg.lon_deg) < 1e-7:
            self.counters.zero_positions += 1  # no EKF origin yet: not a place
            return
        if not (abs(msg.lat_deg) <= 90.0 and abs(msg.lon_deg) <= 180.0):
            n_bad = self.counters.bump("bad_position")
            self._ratelog(logging.WARNING, "bad_position", n_bad,
                          f"ignoring GLOBAL_POSITION_INT at lat {msg.lat_deg} lon {msg.lon_deg}")
            return
        n, e, _ = geodetic_to_local(self.home, msg.lat_deg, msg.lon_deg, msg.alt_amsl_m)
        self.own = OwnState(t_s=msg.time_boot_ms / 1000.0 if self.clock.synced else now, north_m=n, east_m=e, alt_m=msg.relative_alt_m,
                            v_north_mps=msg.vn_mps, v_east_mps=msg.ve_mps, v_up_mps=-msg.vd_mps)
        self.counters.positions += 1

    def _on_traffic(self, msg: AdsbVehicle | ObstacleDistance3d, now: float) -> None:
        if self.home is None or self.core is None:
            return
        if isinstance(msg, AdsbVehicle):
            self.counters.adsb_reports += 1
            report = adsb_to_report(msg, self.home, now)
        else:
            self.counters.radar_reports += 1
            report = radar_to_report(msg, now)
        if isinstance(report, Refused):
            self.counters.rejected_reports += 1
            if report.reason == "radar_unknown_frame":
                self.counters.unknown_radar_frames += 1
            n = self.counters.bump(report.reason)
            self._ratelog(logging.WARNING, report.reason, n, f"refused {type(msg).__name__} from {self._label(msg)}")
            return
        tracker = self.core.tracker
        known = len(tracker)
        before = [tracker.counters[k] for k in _TRACKER_REJECTIONS]
        accepted = self.core.on_report(report, now, self.own)
        if not accepted:
            self.counters.rejected_reports += 1
            for k, b in zip(_TRACKER_REJECTIONS, before):
                if tracker.counters[k] != b:
                    self._log_tracker_rejection(k, msg)
        elif len(tracker) > known:
            self._wake.set()  # a new track: decide now rather than at the next cycle
        if tracker.suspect_events:
            for ev in tracker.drain_suspect_events():
                self._on_suspect(ev, now)
            self._wake.set()

    @staticmethod
    def _label(msg: AdsbVehicle | ObstacleDistance3d) -> str:
        if isinstance(msg, AdsbVehicle):
            return f"ADS-B {msg.icao_address & 0xFFFFFFFF:06X}"
        return f"radar obstacle {msg.obstacle_id}"

    def _log_tracker_rejection(self, counter: str, msg: AdsbVehicle | ObstacleDistance3d) -> None:
        assert self.core is not None
        # Own echoes and resends are routine: INFO; failed plausibility gates: WARNING.
        level = logging.INFO if counter in ("rejected_old", "own_echo") else logging.WARNING
        self._ratelog(level, f"tracker_{counter}", self.core.tracker.counters[counter],
                      f"tracker refused a report from {self._label(msg)}")

    def _on_suspect(self, ev: SuspectEvent, now: float) -> None:
        """A spoof-like track: it stays in the picture (and is avoided), but say so, loudly."""
        self.counters.suspect_tracks += 1
        self.counters.bump(f"suspect_{ev.reason}")
        label = f"{ev.track_id:06X}" if not ev.is_radar else str(ev.track_id)
        kind = "radar" if ev.is_radar else "ADS-B"
        log.warning("suspect %s %s (%s) at north %.0f m east %.0f m alt %.0f m: still avoided",
                    kind, label, ev.reason, ev.north_m, ev.east_m, ev.alt_m)
        self._event({"t_s": round(now, 3), "type": "suspect_track", "track_id": ev.track_id,
                     "row_id": ev.row_id, "is_radar": ev.is_radar, "icao": label if not ev.is_radar else None,
                     "reason": ev.reason, "north_m": round(ev.north_m, 1), "east_m": round(ev.east_m, 1),
                     "alt_m": round(ev.alt_m, 1)})
        wall = asyncio.get_running_loop().time()
        last = self._suspect_last.get(ev.track_id, -math.inf)
        if wall - last < SUSPECT_ALERT_PER_TRACK_S or wall - self._suspect_last_any < SUSPECT_ALERT_ANY_S:
            self.counters.suspect_alerts_suppressed += 1
            return
        if len(self._suspect_last) > 1000:
            self._suspect_last.clear()
        self._suspect_last[ev.track_id] = wall
        self._suspect_last_any = wall
        if self.link is not None and self.vehicle is not None:
            self._statustext(f"AVOID: suspect {kind} {label} ({ev.reason})", MAV_SEVERITY_WARNING, force=True)

    def _on_mission_current(self, msg: MissionCurrent) -> None:
        self.current_seq = int(msg.seq)
        if msg.total:
            self.vehicle_total = int(msg.total)
            exp = self._expected_total
            if exp is not None and not self._transfer_running and self._pending is None:
                # Two disagreeing reports in a row: the mission was changed from outside.
                self._total_mismatch = self._total_mismatch + 1 if msg.total != exp else 0
                if self._total_mismatch >= 2 and not self._need_download:
                    log.warning("the vehicle's mission changed from outside (%d items, expected %d): "
                                "adopting it as the operator's plan", msg.total, exp)
                    self._total_mismatch = 0
                    self._need_download = True
                    self._mission_wanted.set()

    def _on_link_event(self, ev: LinkEvent, _info: VehicleInfo | None) -> None:
        if ev is LinkEvent.LOST:
            self.blind = True
            log.warning("link lost: no heartbeat for %.1f s; no mission changes while blind",
                        self.cfg.mavlink.heartbeat_timeout_s)
            self._event({"t_s": round(self._now(), 3), "type": "link_lost"})
        elif ev is LinkEvent.RECOVERED:
            self.blind = False
            log.warning("link recovered")
            self._event({"t_s": round(self._now(), 3), "type": "link_recovered"})
            if self.core is not None:
                self.core.tracker.restart_listening()  # every track is "new" again: not pop-ups
            if self.link is not None and self.vehicle is not None:
                self._statustext("AVOID: link to companion recovered", MAV_SEVERITY_WARNING, force=True)
            self._mission_wanted.set()

    # ------------------------------------------------------------------ decisions
    async def _decide_loop(self) -> None:
        assert self.core is not None
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        last_cycle = -math.inf
        while True:
            period = self.clock.wall_interval(1.0 / self.cfg.planner.cycle_hz)
            timeout = max(0.0, next_t - loop.time())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout)
            wall = loop.time()
            if wall < next_t and wall - last_cycle < MIN_WAKE_SPACING_S:
                # Woken early again (a burst of new tracks): at most one extra cycle per spacing.
                await asyncio.sleep(min(MIN_WAKE_SPACING_S - (wall - last_cycle), next_t - wall))
                wall = loop.time()
            self._wake.clear()
            last_cycle = wall
            scheduled = wall >= next_t
            lateness = wall - next_t
            if scheduled:
                next_t += period
                if next_t < wall:
                    next_t = wall + period
                    self.counters.cycle_overruns += 1
            now = self.clock.now(wall)
            if self._telemetry_stale(now):
                continue
            if self.own is None or self.core.operator_items is None or self._need_download or self.blind:
                if self.blind:
                    self.counters.blind_cycles += 1
                continue
            if scheduled:
                self.cycle_lateness_s.append(lateness)  # how late a scheduled cycle started
            t0 = time.perf_counter()
            try:
                active = self.core.active
                complete = (active is not None and self.reached_seq is not None
                            and self.reached_seq >= len(active.items) - 1)
                result = self.core.cycle(now, self.own, self.current_seq, mission_complete=complete)
            except Exception as exc:  # noqa: BLE001 - keep deciding on the next cycle
                self.counters.internal_errors += 1
                log.exception("decision cycle failed; carrying on")
                self._event({"t_s": round(now, 3), "type": "error", "what": "cycle", "reason": repr(exc)[:200]})
                continue
            dt = time.perf_counter() - t0
            self.counters.cycles += 1
            self.cycle_times_s.append(dt)
            self.counters.max_cycle_s = max(self.counters.max_cycle_s, dt)
            for ev in result.events:
                self._event(ev)
                if ev["type"] == "manoeuvre":
                    self._announce_manoeuvre(ev)
            if result.change is not None:
                self._submit(result.change)
            elif self._pending is not None and self.core.wanted is None:
                self._pending = None  # dropped by the core (never reached the vehicle)

    def _telemetry_stale(self, now: float) -> bool:
        """Heartbeats but no position for ``heartbeat_timeout_s`` (vehicle time): as blind."""
        own = self.own
        stale = own is not None and now - own.t_s > self.cfg.mavlink.heartbeat_timeout_s * max(self.clock.rate, 1e-3)
        if stale != self.telemetry_stale:
            self.telemetry_stale = stale
            if stale:
                log.warning("no position telemetry for %.1f s: no decisions until it is back", now - own.t_s)
                self._event({"t_s": round(now, 3), "type": "telemetry_lost"})
            else:
                log.warning("position telemetry is back")
                self._event({"t_s": round(now, 3), "type": "telemetry_recovered"})
                self._mission_wanted.set()
        if stale:
            self.counters.blind_cycles += 1
        return stale

    def _announce_manoeuvre(self, ev: dict[str, Any]) -> None:
        tid = ev.get("track_id")
        # A shadow track (the same address seen elsewhere) shows as its address with a '*'.
        label = f"{base_track_id(tid):06X}{'*' if is_shadow_id(tid) else ''}" if isinstance(tid, int) else "?"
        wps = ev.get("waypoints") or []
        what = ev.get("manoeuvre", "?")
        if what in ("up", "down") and wps and self.own is not None:
            what = f"{'climb' if what == 'up' else 'descend'} {abs(wps[0]['alt_m'] - self.own.alt_m):.0f} m"
        t_cpa = ev.get("t_cpa_s")
        cpa = f", CPA {t_cpa:.0f} s" if isinstance(t_cpa, (int, float)) else ""
        self._statustext(f"AVOID: {what} for {label}{cpa}", MAV_SEVERITY_WARNING)

    def _submit(self, change: MissionChange) -> None:
        self._pending = change  # a newer plan supersedes a queued one
        self._mission_wanted.set()

    # ------------------------------------------------------------------ mission worker
    async def _mission_worker(self) -> None:
        while True:
            await self._mission_wanted.wait()
            self._mission_wanted.clear()
            if self.blind or self.telemetry_stale:
                continue  # retried on link / telemetry recovery
            if self._need_download:
                await self._download_operator_mission()
                continue
            change, self._pending = self._pending, None
            if change is not None:
                await self._apply(change)

    async def _download_operator_mission(self) -> None:
        assert self.link is not None and self.core is not None
        self._transfer_running = True
        try:
            result = await run_transfer(self.link, DownloadTransfer(self.link.peer(), timing_from_config(self.cfg.mission)))
        except MissionError as exc:
            log.error("mission download failed: %s; retrying", exc)
            self._event({"t_s": round(self._now(), 3), "type": "error", "what": "download", "reason": str(exc)})
            await asyncio.sleep(1.0)
            self._mission_wanted.set()
            return
        finally:
            self._transfer_running = False
        items = list(result.items)
        self.counters.downloads += 1
        self._need_download = False
        self._expected_total = expected_total(items, self.flavour)
        self.core.set_operator_mission(items)
        self._pending = None
        log.info("operator mission: %d items", len(items))
        self._event({"t_s": round(self._now(), 3), "type": "operator_mission", "items": len(items)})
        self.ready.set()

    def _save_state(self, active: bool) -> None:
        assert self.core is not None and self.core.operator_items is not None
        resume = None
        if active and self.core.active is not None:
            resume = self.core.active.operator_current_seq
        st = AvoidanceState(operator_mission=tuple(self.core.operator_items), avoidance_active=active,
                            resume_seq=resume, vehicle_system_id=self.vehicle.system_id if self.vehicle else None,
                            flavour=self.flavour, t_s=time.time())
        write_state(self.cfg.mission.state_file, st)

    async def _apply(self, change: MissionChange) -> None:
        """Upload ``change``, make its item current, verify; on failure the protocol puts back
        what the vehicle had (the active avoidance, else the operator's mission)."""
        assert self.link is not None and self.core is not None and self.core.operator_items is not None
        loop = asyncio.get_running_loop()
        previous = self.core.active
        known_good = list(previous.items) if previous is not None else list(self.core.operator_items)
        if change.kind == "avoid":
            self._save_state(active=True)  # before the first byte reaches the vehicle
        transfer = UploadAndVerify(
            list(change.items), self.link.peer(), timing_from_config(self.cfg.mission),
            current_seq=change.current_seq, last_known_good=known_good,
            restore_current_seq=min(self.current_seq, len(known_good) - 1),
        )
        self._transfer_running = True
        t0 = loop.time()
        try:
            await run_transfer(self.link, transfer)
        except MissionError as exc:
            self.counters.uploads_failed += 1
            log.error("%s upload failed: %s", change.kind, exc)
            back_on_operator = exc.restored is True and previous is None
            self._event(self.core.failed(change, self._now(), str(exc), operator_mission_on_vehicle=back_on_operator))
            self._statustext(f"AVOID: mission upload failed ({exc.reason.value})", MAV_SEVERITY_WARNING, force=True)
            if exc.restored is True:
                self._expected_total = expected_total(known_good, self.flavour)
                if back_on_operator:
                    self._save_state(active=False)
            if self.core.active is not None or exc.restored is not True:
                # Still on an avoidance, or the vehicle's mission is unknown: the operator's
                # mission must go back (the planner may also send a fresh avoidance first).
                await asyncio.sleep(1.0)
                again = self.core.restore_now(self.current_seq) if self.core.active is not None else \
                    MissionChange(kind="restore", items=tuple(self.core.operator_items), current_seq=max(self.current_seq, 0))
                if self._pending is None and (change.kind == "restore" or exc.restored is not True):
                    self._submit(again)
            return
        finally:
            self._transfer_running = False
        self.counters.uploads_ok += 1
        if change.speed_mps is not None:
            self._command(MAV_CMD_DO_CHANGE_SPEED, 0.0, float(change.speed_mps), -1.0)
        self._expected_total = expected_total(list(change.items), self.flavour)
        self.reached_seq = None  # progress through the previous mission means nothing in this one
        ev = self.core.applied(change, self._now())
        ev["transfer_s"] = round(loop.time() - t0, 3)
        self._event(ev)
        if change.kind == "restore":
            self.counters.restores += 1
            self._save_state(active=False)
            self._statustext("AVOID: clear of traffic, operator mission restored", MAV_SEVERITY_INFO, force=True)
        else:
            self._save_state(active=True)

    async def _recover_from_state_file(self) -> None:
        """A previous run died mid-avoidance: put its operator mission back before anything else."""
        assert self.core is not None
        path = Path(self.cfg.mission.state_file)
        try:
            st = read_state(path)
        except StateFileError as exc:
            dest = quarantine(path)
            log.error("%s; moved aside to %s", exc, dest)
            st = None
        if st is None or not st.avoidance_active:
            self._mission_wanted.set()  # download the operator's mission
            return
        log.warning("the previous run ended during an avoidance: restoring the operator's mission from %s", path)
        items = list(st.operator_mission)
        self.core.set_operator_mission(items)
        self._need_download = False
        resume = st.resume_seq if st.resume_seq is not None and 0 <= st.resume_seq < len(items) else min(1, len(items) - 1)
        change = MissionChange(kind="restore", items=tuple(items), current_seq=resume)
        self.core.wanted = change
        await self._apply(change)
        self.ready.set()
        self._need_download = True  # then take whatever is on the vehicle as the plan
        self._mission_wanted.set()

    # ------------------------------------------------------------------ reporting
    async def _report_loop(self) -> None:
        """COLLISION at 1 Hz for each active threat."""
        assert self.core is not None and self.link is not None
        while True:
            await asyncio.sleep(1.0)
            d = self.core.last_decision
            if d is None:
                continue
            action = MAV_COLLISION_ACTION_REPORT
            if d.plan is not None or self.core.active is not None:
                plan = d.plan
                kind = plan.manoeuvre.value if plan is not None else "left"
                action = MAV_COLLISION_ACTION_ASCEND_OR_DESCEND if kind in ("up", "down") else MAV_COLLISION_ACTION_MOVE_HORIZONTALLY
            for th in d.threats:
                if th.level == ThreatLevel.NONE:
                    continue
                self.link.send(Collision(
                    src=MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT if th.is_radar else MAV_COLLISION_SRC_ADSB,
                    threat_id=int(th.track_id) & 0xFFFFFFFF, action=action,
                    threat_level=1 if th.level == ThreatLevel.ADVISORY else 2,
                    time_to_minimum_delta_s=float(th.t_cpa_s) if math.isfinite(th.t_cpa_s) else 0.0,
                    altitude_minimum_delta_m=float(th.vertical_cpa_m),
                    horizontal_minimum_delta_m=float(th.horizontal_cpa_m),
                ))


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
        from companion.link import parse_url

        parse_url(url)
    except LinkError as exc:
        log.error("%s", exc)
        return 1
    events_path = getattr(args, "events", None)
    problem = preflight(cfg, events_path)
    if problem is not None:
        log.error("%s", problem)
        return 1
    service = CompanionService(cfg, url=url, events_path=events_path)

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, stop.set)
        return await service.run(stop)

    return asyncio.run(main())
