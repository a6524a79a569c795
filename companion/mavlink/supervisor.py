"""The vehicle supervisor, sans-I/O: every decision the companion service makes about one
vehicle, driven by ``receive(msg, now)`` and ``poll(now)`` and answering with typed actions.

In the style of h11 / aioquic and of :mod:`companion.mavlink.mission_protocol`: no sockets, no
clock, no sleeps. ``now`` is the caller's monotonic wall time in seconds; the vehicle's own time
base (``time_boot_ms``, the one decisions run on) is estimated inside with
:class:`companion.core.clock.VehicleClock`. The runtime (:mod:`companion.runtime.service`) only
moves bytes, keeps the timers (``deadline``) and carries out the actions:

- :class:`Send`: put a message on the link;
- :class:`WriteState`: write the state file (``mission.state_file``), *before* any later action
  in the same list (so it is on disk before the first avoidance byte leaves);
- :class:`Emit`: append a :mod:`companion.core.events` event to the events file;
- :class:`Announce`: a STATUSTEXT to the ground (already rate-limited here) and a log line.

State machines (enums below, one transition table :data:`TRANSITIONS`; a trigger not in the
table for the current state changes nothing, as in ``mission_protocol``):

- **link** SEARCHING -> UP -> LOST -> UP (heartbeats of the discovered autopilot,
  :class:`~companion.mavlink.vehicle_state.VehicleMonitor`);
- **home** NONE -> KNOWN <-> MOVED (HOME_POSITION; a move re-bases the frame and drops tracks);
- **mission** (the operator's) UNKNOWN -> DOWNLOADING -> KNOWN -> CHANGED_OUTSIDE ->
  DOWNLOADING...; a reboot or a restore from the state file sends it back to UNKNOWN (re-read);
- **transfer** IDLE -> RUNNING -> IDLE, or -> BACKOFF (after a failure: wait
  ``mission.retry_backoff_s``, doubling up to ``retry_backoff_max_s``) -> IDLE. One transfer at a
  time; a newer plan supersedes a queued one;
- **blind** SEEING, NO_HEARTBEAT (link lost), STALE_TELEMETRY (heartbeats, no position for
  ``mavlink.heartbeat_timeout_s``): no decisions and no new transfers while blind;
- **reboot** RUNNING -> REBOOTED (``time_boot_ms`` went backwards) -> RUNNING (first position on
  the new time base).

Transfers: the supervisor drives the :mod:`~companion.mavlink.mission_protocol` transfer objects
itself (it feeds them the mission messages it receives and polls them at their deadline) rather
than asking the runtime to run them. Why: everything that must happen *around* a transfer (the
state file before the first byte; a mission end or a mode change reported while ArduPilot's
non-atomic upload window is open; PX4's feasibility STATUSTEXT after an accepted upload; the
speed command after a failed speed avoidance; a newer plan arriving meanwhile) depends on
messages interleaved with the transfer's own. Driving both from one ``receive`` keeps that
ordering exact and the whole thing testable in scripted time with no event loop.

The decision core (:class:`~companion.core.avoidance.AvoidanceCore`) is driven only through its
methods; the supervisor never writes its attributes.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from companion.config import CompanionConfig
from companion.core.avoidance import AvoidanceCore, MissionChange
from companion.core.clock import VehicleClock
from companion.core.events import (
    ErrorEvent,
    Event,
    HomeMovedEvent,
    LinkLostEvent,
    LinkRecoveredEvent,
    ManoeuvreEvent,
    MissionChangedOutsideEvent,
    MissionEndMidTransferEvent,
    OperatorMissionEvent,
    SpeedCommandEvent,
    SuspectTrackEvent,
    TelemetryLostEvent,
    TelemetryRecoveredEvent,
    VehicleRebootEvent,
)
from companion.core.geo import GeoOrigin, geodetic_to_local
from companion.core.model import Flavour, MissionItem, OwnState, ThreatLevel
from companion.core.tracking import SuspectEvent, base_track_id, is_shadow_id
from companion.mavlink.messages import (
    MAV_AUTOPILOT_PX4,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COLLISION_ACTION_ASCEND_OR_DESCEND,
    MAV_COLLISION_ACTION_MOVE_HORIZONTALLY,
    MAV_COLLISION_ACTION_REPORT,
    MAV_COLLISION_SRC_ADSB,
    MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_NOTICE,
    MAV_SEVERITY_WARNING,
    MISSION_STATE_COMPLETE,
    AdsbVehicle,
    Collision,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    Message,
    MissionCurrent,
    MissionItemReached,
    ObstacleDistance3d,
    Statustext,
)
from companion.mavlink.mission_protocol import (
    DownloadTransfer,
    MissionError,
    MissionErrorReason,
    Peer,
    SetCurrentTransfer,
    Timing,
    Transfer,
    UploadAndVerify,
    UploadTransfer,
    next_nav_seq,
    prepare_for_upload,
)
from companion.mavlink.traffic_reports import Refused, adsb_to_report, radar_to_report
from companion.mavlink.vehicle_state import STREAM_RATES_HZ, LinkEvent, VehicleInfo, VehicleMonitor

log = logging.getLogger("companion")

# MAVLink numbers come from the wire vocabulary, typed once there.
MSG_HOME_POSITION = HomePosition.MSG_ID
#: Stream rates asked for on discovery and after a reboot (ArduCopter streams nothing unasked).
STREAMS_HZ = STREAM_RATES_HZ
COLLISION_PERIOD_S = 1.0
#: Suspect-track STATUSTEXT: at most one per address in this long, and one per 2 s overall.
SUSPECT_ALERT_PER_TRACK_S = 10.0
SUSPECT_ALERT_ANY_S = 2.0
#: A repeated bad-input log line (same reason) at most this often, with the running count.
LOG_EVERY_S = 10.0
_TRACKER_REJECTIONS = ("rejected_nan", "rejected_range", "rejected_speed", "rejected_jump", "rejected_old",
                       "rejected_time", "own_echo")

# ArduPilot AUTO mode numbers by firmware (HEARTBEAT.custom_mode); PX4 packs main/sub mode.
_ARDU_AUTO_PLANE = 10  # ArduPlane (and Rover)
_ARDU_AUTO_COPTER = 3  # ArduCopter (and Sub)
_COPTER_TYPES = frozenset({2, 3, 4, 12, 13, 14, 15})  # quad, coax, heli, sub, hexa, octo, tri
_PX4_MAIN_AUTO, _PX4_SUB_MISSION = 4, 4


def auto_custom_mode(flavour: Flavour, vehicle_type: int) -> int:
    """HEARTBEAT.custom_mode of AUTO (mission) for this autopilot and vehicle type."""
    if flavour is Flavour.PX4:
        return (_PX4_MAIN_AUTO << 16) | (_PX4_SUB_MISSION << 24)
    return _ARDU_AUTO_COPTER if vehicle_type in _COPTER_TYPES else _ARDU_AUTO_PLANE


def is_auto(flavour: Flavour, vehicle_type: int, custom_mode: int) -> bool:
    if flavour is Flavour.PX4:
        return ((custom_mode >> 16) & 0xFF) == _PX4_MAIN_AUTO and ((custom_mode >> 24) & 0xFF) == _PX4_SUB_MISSION
    return custom_mode == auto_custom_mode(flavour, vehicle_type)


def expected_total(items: Sequence[MissionItem], flavour: str) -> int:
    """MISSION_CURRENT.total for a stored mission: ArduPilot excludes home."""
    return len(items) - 1 if flavour == "ardupilot" else len(items)


def flavour_name(flavour: Flavour) -> str:
    return "px4" if flavour is Flavour.PX4 else "ardupilot"


# --------------------------------------------------------------------------------------------
# Actions


@dataclass(frozen=True, kw_only=True)
class Send:
    """Put ``msg`` on the link (the link fills in our system/component ids)."""

    msg: Message


@dataclass(frozen=True, kw_only=True)
class WriteState:
    """Write the state file now (atomically), before carrying out any later action."""

    operator_mission: tuple[MissionItem, ...]
    avoidance_active: bool
    resume_seq: int | None
    vehicle_system_id: int | None
    flavour: str


@dataclass(frozen=True, kw_only=True)
class Emit:
    """Append ``event`` to the events file."""

    event: Event


@dataclass(frozen=True, kw_only=True)
class Announce:
    """Tell the ground: STATUSTEXT ``text`` (at most 50 characters) at ``severity``, and log it."""

    text: str
    severity: int


Action = Send | WriteState | Emit | Announce


# --------------------------------------------------------------------------------------------
# States and the transition table


class Machine(enum.Enum):
    LINK = "link"
    HOME = "home"
    MISSION = "mission"
    TRANSFER = "transfer"
    BLIND = "blind"
    REBOOT = "reboot"


class LinkState(enum.Enum):
    SEARCHING = "searching"
    UP = "up"
    LOST = "lost"


class HomeState(enum.Enum):
    NONE = "none"
    KNOWN = "known"
    MOVED = "moved"  # a new home arrived; re-based at once, tracks dropped


class MissionState(enum.Enum):
    UNKNOWN = "unknown"  # must be read from the vehicle
    DOWNLOADING = "downloading"
    KNOWN = "known"
    CHANGED_OUTSIDE = "changed outside"  # MISSION_CURRENT.total disagrees: a ground station uploaded


class TransferState(enum.Enum):
    IDLE = "idle"
    RUNNING = "running"
    BACKOFF = "backoff"  # after a failure, waiting before the next attempt


class BlindState(enum.Enum):
    SEEING = "seeing"
    NO_HEARTBEAT = "no heartbeat"
    STALE_TELEMETRY = "stale telemetry"


class RebootState(enum.Enum):
    RUNNING = "running"
    REBOOTED = "rebooted"  # time_boot_ms went back; waiting for a position on the new time base


#: (machine, state, trigger) -> next state. Anything else is ignored (no change).
TRANSITIONS: dict[tuple[Machine, enum.Enum, str], enum.Enum] = {
    (Machine.LINK, LinkState.SEARCHING, "discovered"): LinkState.UP,
    (Machine.LINK, LinkState.UP, "heartbeat_timeout"): LinkState.LOST,
    (Machine.LINK, LinkState.LOST, "heartbeat"): LinkState.UP,
    (Machine.HOME, HomeState.NONE, "home"): HomeState.KNOWN,
    (Machine.HOME, HomeState.KNOWN, "home_moved"): HomeState.MOVED,
    (Machine.HOME, HomeState.MOVED, "home_moved"): HomeState.MOVED,
    (Machine.HOME, HomeState.MOVED, "rebased"): HomeState.KNOWN,
    (Machine.MISSION, MissionState.UNKNOWN, "download_started"): MissionState.DOWNLOADING,
    (Machine.MISSION, MissionState.CHANGED_OUTSIDE, "download_started"): MissionState.DOWNLOADING,
    (Machine.MISSION, MissionState.DOWNLOADING, "download_ok"): MissionState.KNOWN,
    (Machine.MISSION, MissionState.DOWNLOADING, "download_failed"): MissionState.UNKNOWN,
    (Machine.MISSION, MissionState.UNKNOWN, "recovered_from_state_file"): MissionState.KNOWN,
    (Machine.MISSION, MissionState.KNOWN, "total_mismatch"): MissionState.CHANGED_OUTSIDE,
    (Machine.MISSION, MissionState.KNOWN, "reread"): MissionState.UNKNOWN,
    (Machine.MISSION, MissionState.CHANGED_OUTSIDE, "reread"): MissionState.UNKNOWN,
    (Machine.TRANSFER, TransferState.IDLE, "start"): TransferState.RUNNING,
    (Machine.TRANSFER, TransferState.RUNNING, "done"): TransferState.IDLE,
    (Machine.TRANSFER, TransferState.RUNNING, "failed"): TransferState.BACKOFF,
    (Machine.TRANSFER, TransferState.BACKOFF, "backoff_over"): TransferState.IDLE,
    (Machine.TRANSFER, TransferState.BACKOFF, "shutdown"): TransferState.IDLE,
    (Machine.BLIND, BlindState.SEEING, "heartbeat_lost"): BlindState.NO_HEARTBEAT,
    (Machine.BLIND, BlindState.STALE_TELEMETRY, "heartbeat_lost"): BlindState.NO_HEARTBEAT,
    (Machine.BLIND, BlindState.NO_HEARTBEAT, "heartbeat_back"): BlindState.SEEING,
    (Machine.BLIND, BlindState.SEEING, "telemetry_stale"): BlindState.STALE_TELEMETRY,
    (Machine.BLIND, BlindState.STALE_TELEMETRY, "telemetry_back"): BlindState.SEEING,
    (Machine.REBOOT, RebootState.RUNNING, "time_went_back"): RebootState.REBOOTED,
    (Machine.REBOOT, RebootState.REBOOTED, "time_went_back"): RebootState.REBOOTED,
    (Machine.REBOOT, RebootState.REBOOTED, "position"): RebootState.RUNNING,
}


@dataclass
class SupervisorCounters:
    """What the supervisor saw and did; logged at exit and shown by status displays."""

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
    downloads_failed: int = 0
    restores: int = 0
    cycle_overruns: int = 0
    max_cycle_s: float = 0.0
    suspect_tracks: int = 0
    suspect_alerts_suppressed: int = 0
    internal_errors: int = 0
    blind_cycles: int = 0
    reboots: int = 0
    unchanged_plans_skipped: int = 0
    feasibility_rejections: int = 0
    mission_end_mid_transfer: int = 0
    duplicate_reports: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def bump(self, reason: str) -> int:
        """Count ``reason`` in ``extra``; returns the new count."""
        n = self.extra.get(reason, 0) + 1
        self.extra[reason] = n
        return n


class RateLimitedLog:
    """One log line per reason per ``every_s`` (the caller's seconds), carrying the running
    count, so a flood of bad input is visible without flooding the log."""

    def __init__(self, logger: logging.Logger, every_s: float = LOG_EVERY_S) -> None:
        self._log = logger
        self._every_s = every_s
        self._last: dict[str, float] = {}

    def __call__(self, now: float, level: int, reason: str, count: int, what: str) -> None:
        last = self._last.get(reason)
        if last is not None and now - last < self._every_s:
            return
        if len(self._last) > 1000:
            self._last.clear()
        self._last[reason] = now
        self._log.log(level, "%s (%s; %d so far)", what, reason, count)


# --------------------------------------------------------------------------------------------
# Jobs (one transfer each)


class UploadThenSetCurrent:
    """``mission.verify_uploads: false``: upload, then make ``current_seq`` current; no
    verification download and no restore on failure (the supervisor puts the operator's mission
    back with a fresh transfer instead). Same interface as a mission_protocol Transfer."""

    def __init__(self, items: Sequence[MissionItem], peer: Peer, timing: Timing, *, current_seq: int) -> None:
        self.peer, self.timing = peer, timing
        self.items = prepare_for_upload(items, flavour=peer.flavour, current_seq=current_seq)
        self.current_seq = current_seq
        self.sub: Transfer = UploadTransfer(self.items, peer, timing)
        self.phase = "upload"

    @property
    def deadline(self) -> float | None:
        return None if self.done else self.sub.deadline

    @property
    def done(self) -> bool:
        return self.sub.done and (self.phase == "set current" or self.sub.error is not None)

    @property
    def error(self) -> MissionError | None:
        return self.sub.error

    @property
    def result(self) -> Any:
        return self.sub.result

    def start(self, now: float) -> list[Message]:
        return self.sub.start(now) + self._advance(now)

    def receive(self, msg: Message, now: float) -> list[Message]:
        return self.sub.receive(msg, now) + self._advance(now)

    def poll(self, now: float) -> list[Message]:
        return self.sub.poll(now) + self._advance(now)

    def cancel(self, now: float, detail: str = "cancelled by us") -> list[Message]:
        return self.sub.cancel(now, detail)

    def _advance(self, now: float) -> list[Message]:
        if self.phase == "upload" and self.sub.done and self.sub.error is None:
            self.phase = "set current"
            self.sub = SetCurrentTransfer(self.current_seq, self.peer, self.timing,
                                          accept_through=next_nav_seq(self.items, self.current_seq))
            return self.sub.start(now)
        return []


@dataclass
class _Job:
    kind: str  # "download" | "apply" | "set_current"
    transfer: Any
    started_wall_s: float
    change: MissionChange | None = None
    previous_active: Any = None
    known_good: tuple[MissionItem, ...] = ()
    restore_current_seq: int | None = None
    why: str = ""
    was_auto: bool = False
    rejected_text: str | None = None
    recovery: bool = False  # the restore from the state file at start


@dataclass
class _Aftermath:
    """The vehicle reported mission end / left AUTO while a transfer was running."""

    cause: str
    was_auto: bool
    resume_seq: int | None = None


# --------------------------------------------------------------------------------------------
# The supervisor


class Supervisor:
    """One companion's view of one vehicle. See the module docstring.

    ``recovered_mission`` / ``recovered_resume_seq``: from a state file left by a run that ended
    during an avoidance: the operator's mission goes back (current ``recovered_resume_seq``)
    before anything else, then the vehicle's mission is read afresh."""

    def __init__(
        self,
        cfg: CompanionConfig,
        *,
        planner: Any = None,
        recovered_mission: Sequence[MissionItem] | None = None,
        recovered_resume_seq: int | None = None,
    ) -> None:
        self.cfg = cfg
        self.own_system = cfg.mavlink.system_id
        self.own_component = cfg.mavlink.component_id
        self.monitor = VehicleMonitor(heartbeat_timeout_s=cfg.mavlink.heartbeat_timeout_s,
                                      target_system=cfg.mavlink.target_system,
                                      target_component=cfg.mavlink.target_component)
        self.clock = VehicleClock()
        self.counters = SupervisorCounters()
        self.timing = Timing(step_timeout_s=cfg.mission.step_timeout_s, max_retries=cfg.mission.max_retries)
        self._planner = planner
        self._recovered = tuple(recovered_mission) if recovered_mission else None
        self._recovered_resume = recovered_resume_seq

        self.link_state = LinkState.SEARCHING
        self.home_state = HomeState.NONE
        self.mission_state = MissionState.UNKNOWN
        self.transfer_state = TransferState.IDLE
        self.blind_state = BlindState.SEEING
        self.reboot_state = RebootState.RUNNING
        self.history: list[tuple[float, Machine, str, str, str]] = []  # (now, machine, from, trigger, to)

        self.vehicle: VehicleInfo | None = None
        self.flavour = "ardupilot"
        self.custom_mode: int | None = None
        self.home: GeoOrigin | None = None
        self.own: OwnState | None = None
        self.core: AvoidanceCore | None = None
        self.current_seq = 0
        self.reached_seq: int | None = None
        self.vehicle_total: int | None = None
        self.ready = False
        self.stopping = False

        self._job: _Job | None = None
        # What the vehicle holds, as far as we know (None: unknown, e.g. after a transfer that
        # failed without restoring, or at start). Transfers plan their writes from it.
        self._vehicle_holds: tuple[MissionItem, ...] | None = None
        self._queued: MissionChange | None = None
        self._queued_recovery = False
        self._reread_after: bool = False
        self._aftermath: _Aftermath | None = None
        self._resume_auto_pending = False
        self._expected_total: int | None = None
        self._total_mismatch = 0
        self._backoff_s = cfg.mission.retry_backoff_s
        self._backoff_until: float | None = None
        self._feasibility: tuple[float, MissionChange] | None = None  # (until wall s, applied change)
        self._download_why = "connect"

        self._next_cycle: float | None = None
        self._last_cycle = -math.inf
        self.last_cycle_late_s: float | None = None
        self._wake = False
        self._next_collision: float | None = None
        self._next_home_request: float | None = None
        self._last_statustext = -math.inf
        self._suspect_last: dict[int, float] = {}
        self._suspect_last_any = -math.inf
        self._ratelog = RateLimitedLog(log)
        self._out: list[Action] = []
        self._now = 0.0

    # ------------------------------------------------------------------ public API
    @property
    def deadline(self) -> float | None:
        """When ``poll`` must next be called (wall seconds), or None."""
        ds: list[float] = []
        for d in (self.monitor.deadline, self._next_collision, self._next_home_request, self._backoff_until):
            if d is not None:
                ds.append(d)
        if self._job is not None and self._job.transfer.deadline is not None:
            ds.append(self._job.transfer.deadline)
        if self._feasibility is not None:
            ds.append(self._feasibility[0])
        if self._next_cycle is not None and not self.stopping:
            ds.append(self._next_cycle)
            if self._wake:
                ds.append(self._last_cycle + self.cfg.service.min_wake_spacing_s)
        return min(ds) if ds else None

    @property
    def transfer_running(self) -> bool:
        return self._job is not None

    @property
    def settled(self) -> bool:
        """No transfer running, none queued, no retry waiting."""
        return self._job is None and self._queued is None and self.transfer_state is TransferState.IDLE \
            and self._aftermath is None

    @property
    def blind(self) -> bool:
        return self.blind_state is BlindState.NO_HEARTBEAT

    @property
    def telemetry_stale(self) -> bool:
        return self.blind_state is BlindState.STALE_TELEMETRY

    @property
    def shutdown_complete(self) -> bool:
        """After :meth:`shutdown`: nothing of ours is left on the vehicle (or nothing more can
        be done now: the caller's timeout decides)."""
        return self.stopping and self._job is None and self._queued is None and \
            (self.core is None or self.core.active is None)

    def vehicle_now(self, now: float) -> float:
        """Vehicle time (seconds since its boot) at wall time ``now``."""
        return self.clock.now(now)

    def receive(self, msg: Message, now: float) -> list[Action]:
        """Handle one decoded message from the link, received at wall time ``now``."""
        self._now = now
        try:
            self._receive(msg, now)
        except Exception as exc:  # noqa: BLE001 - one bad message must not stop the supervisor
            self.counters.internal_errors += 1
            log.exception("error handling %s; carrying on", type(msg).__name__)
            self._emit(ErrorEvent(t_s=self._vnow(), what="message", reason=repr(exc)[:200]))
        self._schedule(now)
        return self._take()

    def poll(self, now: float) -> list[Action]:
        """Timeouts, retries, the decision cycle, COLLISION reports: call at ``deadline``."""
        self._now = now
        try:
            self._poll(now)
        except Exception as exc:  # noqa: BLE001 - the supervisor must outlive one bad step
            self.counters.internal_errors += 1
            log.exception("supervisor step failed; carrying on")
            self._emit(ErrorEvent(t_s=self._vnow(), what="poll", reason=repr(exc)[:200]))
            if self._job is not None and self._job.transfer.done:
                self._job = None
        return self._take()

    def _poll(self, now: float) -> None:
        for ev in self.monitor.poll(now):
            self._on_link_event(ev, now)
        if self._job is not None:
            self._send_all(self._job.transfer.poll(now))
            self._check_job(now)
        if self._backoff_until is not None and now >= self._backoff_until:
            self._backoff_until = None
            self._go(Machine.TRANSFER, "backoff_over")
        if self._feasibility is not None and now >= self._feasibility[0]:
            self._feasibility = None
        if self._next_home_request is not None and now >= self._next_home_request:
            self._request_message(MSG_HOME_POSITION)
            self._next_home_request = now + self.cfg.service.home_request_interval_s
        if self._next_collision is not None and now >= self._next_collision:
            self._next_collision = now + COLLISION_PERIOD_S
            self._collision_reports()
        if self._next_cycle is not None and not self.stopping:
            scheduled = now >= self._next_cycle
            woken = self._wake and now - self._last_cycle >= self.cfg.service.min_wake_spacing_s
            if scheduled or woken:
                self._wake = False
                self._last_cycle = now
                # How late a scheduled cycle started (woken extra cycles have no schedule).
                self.last_cycle_late_s = now - self._next_cycle if scheduled else None
                if scheduled:
                    period = self.clock.wall_interval(1.0 / self.cfg.planner.cycle_hz)
                    self._next_cycle += period
                    if self._next_cycle < now:
                        self._next_cycle = now + period
                        self.counters.cycle_overruns += 1
                self._cycle(now)
        self._schedule(now)

    def shutdown(self, now: float) -> list[Action]:
        """Stop deciding; put the operator's mission back if an avoidance is (or may be) on the
        vehicle. Then keep calling ``receive``/``poll`` until :attr:`shutdown_complete`."""
        self._now = now
        self.stopping = True
        core = self.core
        if core is not None and (core.active is not None or self._job is not None):
            if core.active is not None:
                log.warning("shutting down with an avoidance active: restoring the operator's mission")
            change = core.restore_now(self.current_seq)
            if change is not None:
                self._queue_own(change)
        elif core is not None and self._queued is not None and self._queued.kind == "avoid":
            self._queued = None
            core.drop_wanted()
        if self.transfer_state is TransferState.BACKOFF:
            self._backoff_until = None
            self._go(Machine.TRANSFER, "shutdown")
        self._schedule(now)
        return self._take()

    # ------------------------------------------------------------------ state machinery
    def _go(self, machine: Machine, trigger: str) -> bool:
        attr = f"{machine.value}_state"
        state = getattr(self, attr)
        new = TRANSITIONS.get((machine, state, trigger))
        if new is None:
            return False
        if new is not state:
            self.history.append((self._now, machine, state.value, trigger, new.value))
            if len(self.history) > 1000:
                del self.history[:500]
        setattr(self, attr, new)
        return True

    def _take(self) -> list[Action]:
        out, self._out = self._out, []
        return out

    def _vnow(self) -> float:
        return self.clock.now(self._now)

    def _emit(self, ev: Event) -> None:
        self._out.append(Emit(event=ev))

    def _send(self, msg: Message) -> None:
        self._out.append(Send(msg=msg))

    def _send_all(self, msgs: Sequence[Message]) -> None:
        for m in msgs:
            self._send(m)

    def _announce(self, text: str, severity: int = MAV_SEVERITY_NOTICE, *, force: bool = False) -> None:
        if not force and self._now - self._last_statustext < self.cfg.service.statustext_min_interval_s:
            return
        self._last_statustext = self._now
        self._out.append(Announce(text=text[:50], severity=severity))

    def _command(self, command: int, *params: float) -> None:
        assert self.vehicle is not None
        p = list(params) + [0.0] * (7 - len(params))
        self._send(CommandLong(target_system=self.vehicle.system_id, target_component=self.vehicle.component_id,
                               command=command, param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                               param5=p[4], param6=p[5], param7=p[6]))

    def _request_streams(self) -> None:
        for msg_id, hz in STREAMS_HZ:
            self._command(MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)

    def _request_message(self, msg_id: int) -> None:
        self._command(MAV_CMD_REQUEST_MESSAGE, float(msg_id))

    def _peer(self) -> Peer:
        assert self.vehicle is not None
        return Peer(own_system=self.own_system, own_component=self.own_component,
                    target_system=self.vehicle.system_id, target_component=self.vehicle.component_id,
                    flavour=self.vehicle.flavour)

    def _write_state(self, active: bool) -> None:
        core = self.core
        assert core is not None and core.operator_items is not None
        resume = core.active.operator_current_seq if active and core.active is not None else None
        self._out.append(WriteState(operator_mission=tuple(core.operator_items), avoidance_active=active,
                                    resume_seq=resume, vehicle_system_id=self.vehicle.system_id if self.vehicle else None,
                                    flavour=self.flavour))

    # ------------------------------------------------------------------ intake
    def _trusted_vehicle(self, msg: Message) -> bool:
        v = self.vehicle
        return v is not None and msg.src_system == v.system_id and msg.src_component == v.component_id

    def _trusted_traffic(self, msg: Message) -> bool:
        v = self.vehicle
        return v is not None and (msg.src_system == v.system_id or msg.src_system in self.cfg.mavlink.trusted_traffic_sources)

    def _untrusted(self, msg: Message) -> None:
        n = self.counters.untrusted_messages = self.counters.untrusted_messages + 1
        self._ratelog(self._now, logging.WARNING, f"untrusted_{type(msg).__name__}", n,
                      f"ignoring {type(msg).__name__} from system {msg.src_system} component {msg.src_component}")

    def _receive(self, msg: Message, now: float) -> None:
        if isinstance(msg, Heartbeat):
            for ev in self.monitor.on_message(msg, now):
                self._on_link_event(ev, now)
            if self._trusted_vehicle(msg):
                self._on_heartbeat(msg)
            return
        if self._job is not None and self._trusted_vehicle(msg):
            self._send_all(self._job.transfer.receive(msg, now))
        if isinstance(msg, GlobalPositionInt) and self._trusted_vehicle(msg):
            if self.clock.observe(now, msg.time_boot_ms):
                self._on_reboot(now)
        vnow = self.clock.now(now)
        if isinstance(msg, (AdsbVehicle, ObstacleDistance3d)):
            if not self._trusted_traffic(msg):
                self._untrusted(msg)
            else:
                self._on_traffic(msg, vnow)
        elif isinstance(msg, (GlobalPositionInt, HomePosition, MissionCurrent, MissionItemReached, Statustext)):
            if not self._trusted_vehicle(msg):
                self._untrusted(msg)
            elif isinstance(msg, GlobalPositionInt):
                self._on_position(msg, vnow)
            elif isinstance(msg, HomePosition):
                self._on_home(msg, now)
            elif isinstance(msg, MissionCurrent):
                self._on_mission_current(msg)
            elif isinstance(msg, MissionItemReached):
                self._on_item_reached(msg)
            else:
                self._on_statustext(msg, now)
        if self._job is not None:
            self._check_job(now)

    def _on_link_event(self, ev: LinkEvent, now: float) -> None:
        vnow = self.clock.now(now)
        if ev is LinkEvent.DISCOVERED:
            self._vehicle_holds = None
            self._go(Machine.LINK, "discovered")
            self.vehicle = self.monitor.vehicle
            assert self.vehicle is not None
            self.flavour = flavour_name(self.vehicle.flavour)
            log.info("vehicle: system %d component %d, %s", self.vehicle.system_id, self.vehicle.component_id,
                     self.flavour)
            self._request_streams()
            if self.home is None:
                self._request_message(MSG_HOME_POSITION)
                self._next_home_request = now + self.cfg.service.home_request_interval_s
        elif ev is LinkEvent.LOST:
            self._go(Machine.LINK, "heartbeat_timeout")
            self._go(Machine.BLIND, "heartbeat_lost")
            log.warning("link lost: no heartbeat for %.1f s; no mission changes while blind",
                        self.cfg.mavlink.heartbeat_timeout_s)
            self._emit(LinkLostEvent(t_s=vnow))
        elif ev is LinkEvent.RECOVERED:
            self._go(Machine.LINK, "heartbeat")
            self._go(Machine.BLIND, "heartbeat_back")
            log.warning("link recovered")
            self._emit(LinkRecoveredEvent(t_s=vnow))
            if self.core is not None:
                self.core.restart_listening()  # every track is "new" again: not pop-ups
            self._announce("AVOID: link to companion recovered", MAV_SEVERITY_WARNING, force=True)

    def _on_heartbeat(self, hb: Heartbeat) -> None:
        prev = self.custom_mode
        self.custom_mode = int(hb.custom_mode)
        job = self._job
        if job is not None and job.kind == "apply" and job.was_auto and prev is not None and self.vehicle is not None \
                and not is_auto(self.vehicle.flavour, self.vehicle.vehicle_type, self.custom_mode) \
                and self._aftermath is None:
            self._mission_end_mid_transfer("left AUTO")

    def _on_reboot(self, now: float) -> None:
        """``time_boot_ms`` went backwards: the autopilot restarted. Everything stamped on the old
        time base is void; the autopilot has also forgotten our message rates."""
        self._go(Machine.REBOOT, "time_went_back")
        self.counters.reboots += 1
        log.warning("the vehicle's clock jumped backwards (reboot?): dropping tracks and re-syncing")
        self._emit(VehicleRebootEvent(t_s=self.clock.now(now)))
        self.own = None
        self.reached_seq = None
        if self.vehicle is not None:
            self._request_streams()
            self._request_message(MSG_HOME_POSITION)
        core = self.core
        if core is None:
            return
        core.reset_tracks()
        if core.active is not None:
            change = core.restore_now(self.current_seq)
            if change is not None:
                self._submit(change)
        elif core.operator_items is not None and self._job is None and self._queued is None:
            self._download_why = "reboot"
            self._go(Machine.MISSION, "reread")  # what survived the reboot is the truth

    def _on_home(self, msg: HomePosition, now: float) -> None:
        if abs(msg.lat_deg) < 1e-7 and abs(msg.lon_deg) < 1e-7:
            return
        if not (math.isfinite(msg.lat_deg) and math.isfinite(msg.lon_deg) and abs(msg.lat_deg) <= 89.0):
            return
        home = GeoOrigin(lat_deg=msg.lat_deg, lon_deg=msg.lon_deg, alt_amsl_m=msg.alt_amsl_m)
        if self.home is None:
            log.info("home: %.7f %.7f %.1f m AMSL", home.lat_deg, home.lon_deg, home.alt_amsl_m)
            self.home = home
            self._go(Machine.HOME, "home")
            self._next_home_request = None
            self._start_core(now)
        elif abs(home.lat_deg - self.home.lat_deg) > 1e-6 or abs(home.lon_deg - self.home.lon_deg) > 1e-6:
            self._go(Machine.HOME, "home_moved")
            log.warning("home moved; re-basing the local frame and dropping tracks")
            self.home = home
            if self.core is not None:
                self.core.rebase_home(home)
            self._emit(HomeMovedEvent(t_s=self._vnow(), lat_deg=home.lat_deg, lon_deg=home.lon_deg,
                                      alt_amsl_m=home.alt_amsl_m))
            self._go(Machine.HOME, "rebased")

    def _start_core(self, now: float) -> None:
        assert self.home is not None
        self.core = AvoidanceCore(self.cfg, home=self.home, flavour=self.flavour, planner=self._planner)
        self._next_cycle = now
        self._next_collision = now + COLLISION_PERIOD_S
        if self._recovered is not None:
            log.warning("the previous run ended during an avoidance: restoring the operator's mission "
                        "from the state file")
            items = list(self._recovered)
            self.core.set_operator_mission(items)
            self._go(Machine.MISSION, "recovered_from_state_file")
            self._expected_total = None
            r = self._recovered_resume
            resume = r if r is not None and 0 <= r < len(items) else min(1, len(items) - 1)
            change = MissionChange(kind="restore", items=tuple(items), current_seq=resume)
            self.core.want(change)
            self._queued = change
            self._queued_recovery = True

    def _on_position(self, msg: GlobalPositionInt, vnow: float) -> None:
        if self.home is None:
            return
        if abs(msg.lat_deg) < 1e-7 and abs(msg.lon_deg) < 1e-7:
            self.counters.zero_positions += 1  # no EKF origin yet: not a place
            return
        if not (abs(msg.lat_deg) <= 90.0 and abs(msg.lon_deg) <= 180.0):
            n_bad = self.counters.bump("bad_position")
            self._ratelog(self._now, logging.WARNING, "bad_position", n_bad,
                          f"ignoring GLOBAL_POSITION_INT at lat {msg.lat_deg} lon {msg.lon_deg}")
            return
        n, e, _ = geodetic_to_local(self.home, msg.lat_deg, msg.lon_deg, msg.alt_amsl_m)
        self.own = OwnState(t_s=msg.time_boot_ms / 1000.0 if self.clock.synced else vnow, north_m=n, east_m=e,
                            alt_m=msg.relative_alt_m, v_north_mps=msg.vn_mps, v_east_mps=msg.ve_mps,
                            v_up_mps=-msg.vd_mps)
        self.counters.positions += 1
        self._go(Machine.REBOOT, "position")

    def _on_traffic(self, msg: AdsbVehicle | ObstacleDistance3d, vnow: float) -> None:
        if self.home is None or self.core is None:
            return
        if isinstance(msg, AdsbVehicle):
            self.counters.adsb_reports += 1
            report = adsb_to_report(msg, self.home, vnow)
        else:
            self.counters.radar_reports += 1
            report = radar_to_report(msg, vnow)
        if isinstance(report, Refused):
            self.counters.rejected_reports += 1
            if report.reason == "radar_unknown_frame":
                self.counters.unknown_radar_frames += 1
            n = self.counters.bump(report.reason)
            self._ratelog(self._now, logging.WARNING, report.reason, n, f"refused {type(msg).__name__} from {_label(msg)}")
            return
        tracker = self.core.tracker
        known = len(tracker)
        before = [tracker.counters[k] for k in _TRACKER_REJECTIONS]
        dup_before = tracker.counters.get("duplicate_reports", 0)
        accepted = self.core.on_report(report, vnow, self.own)
        if not accepted:
            if tracker.counters.get("duplicate_reports", 0) != dup_before:
                self.counters.duplicate_reports += 1  # one report heard twice: not a rejection
            else:
                self.counters.rejected_reports += 1
                for k, b in zip(_TRACKER_REJECTIONS, before):
                    if tracker.counters[k] != b:
                        level = logging.INFO if k in ("rejected_old", "own_echo") else logging.WARNING
                        self._ratelog(self._now, level, f"tracker_{k}", tracker.counters[k],
                                      f"tracker refused a report from {_label(msg)}")
        elif len(tracker) > known:
            self._wake = True  # a new track: decide now rather than at the next cycle
        if tracker.suspect_events:
            for ev in tracker.drain_suspect_events():
                self._on_suspect(ev, vnow)
            self._wake = True

    def _on_suspect(self, ev: SuspectEvent, vnow: float) -> None:
        """A spoof-like track: it stays in the picture (and is avoided), but say so, loudly."""
        self.counters.suspect_tracks += 1
        self.counters.bump(f"suspect_{ev.reason}")
        label = f"{ev.track_id:06X}" if not ev.is_radar else str(ev.track_id)
        kind = "radar" if ev.is_radar else "ADS-B"
        log.warning("suspect %s %s (%s) at north %.0f m east %.0f m alt %.0f m: still avoided",
                    kind, label, ev.reason, ev.north_m, ev.east_m, ev.alt_m)
        self._emit(SuspectTrackEvent(t_s=vnow, track_id=ev.track_id, row_id=ev.row_id, is_radar=ev.is_radar,
                                     icao=label if not ev.is_radar else None, reason=ev.reason,
                                     north_m=round(ev.north_m, 1), east_m=round(ev.east_m, 1), alt_m=round(ev.alt_m, 1)))
        now = self._now
        last = self._suspect_last.get(ev.track_id, -math.inf)
        if now - last < SUSPECT_ALERT_PER_TRACK_S or now - self._suspect_last_any < SUSPECT_ALERT_ANY_S:
            self.counters.suspect_alerts_suppressed += 1
            return
        if len(self._suspect_last) > 1000:
            self._suspect_last.clear()
        self._suspect_last[ev.track_id] = now
        self._suspect_last_any = now
        self._announce(f"AVOID: suspect {kind} {label} ({ev.reason})", MAV_SEVERITY_WARNING, force=True)

    def _on_mission_current(self, msg: MissionCurrent) -> None:
        self.current_seq = int(msg.seq)
        job = self._job
        if job is not None and job.kind == "apply" and msg.mission_state == MISSION_STATE_COMPLETE \
                and self._aftermath is None:
            self._mission_end_mid_transfer("mission complete")
        if not msg.total:
            # 0: not reported, or no mission at all (PX4's 65535, delivered as 0 by the decoder).
            # Neither is a mission changed from outside.
            return
        self.vehicle_total = int(msg.total)
        exp = self._expected_total
        if exp is None or self._job is not None or self._queued is not None \
                or self.transfer_state is not TransferState.IDLE or self.mission_state is not MissionState.KNOWN:
            self._total_mismatch = 0
            return
        # Two disagreeing reports in a row: the mission was changed from outside.
        self._total_mismatch = self._total_mismatch + 1 if msg.total != exp else 0
        if self._total_mismatch >= 2:
            log.warning("the vehicle's mission changed from outside (%d items, expected %d): "
                        "adopting it as the operator's plan", msg.total, exp)
            self._total_mismatch = 0
            self._emit(MissionChangedOutsideEvent(t_s=self._vnow(), total=int(msg.total), expected=exp))
            self._download_why = "changed_outside"
            self._vehicle_holds = None
            self._go(Machine.MISSION, "total_mismatch")

    def _on_item_reached(self, msg: MissionItemReached) -> None:
        self.reached_seq = int(msg.seq)
        job = self._job
        if job is None or job.kind != "apply" or self._aftermath is not None or self.vehicle_total is None:
            return
        last = self.vehicle_total if self.flavour == "ardupilot" else self.vehicle_total - 1
        if msg.seq >= last:
            self._mission_end_mid_transfer("last item reached")

    def _on_statustext(self, msg: Statustext, now: float) -> None:
        if "rejected" not in msg.text.lower():
            return
        job = self._job
        if job is not None and job.kind == "apply":
            job.rejected_text = msg.text
            return
        if self._feasibility is not None and now <= self._feasibility[0]:
            _, change = self._feasibility
            self._feasibility = None
            self._rejected_after_upload(change, msg.text)

    def _mission_end_mid_transfer(self, cause: str) -> None:
        job = self._job
        assert job is not None
        ch = job.change
        if ch is not None and ch.kind == "restore" and ch.current_seq >= len(ch.items) - 1:
            # The hand-back at the end of the route: the mission really is over; whatever the
            # vehicle does at mission end (loiter, RTL, land) is the operator's choice.
            return
        self.counters.mission_end_mid_transfer += 1
        log.warning("the vehicle reported %s while a mission transfer was running: resuming after it", cause)
        self._aftermath = _Aftermath(cause=cause, was_auto=job.was_auto)

    # ------------------------------------------------------------------ decisions
    def _can_decide(self) -> bool:
        return (self.link_state is LinkState.UP and self.blind_state is BlindState.SEEING
                and self.home_state is HomeState.KNOWN and self.mission_state is MissionState.KNOWN
                and self.reboot_state is RebootState.RUNNING and self.core is not None
                and self.core.operator_items is not None and self.own is not None)

    def _check_telemetry(self, vnow: float) -> None:
        """Heartbeats but no position for ``heartbeat_timeout_s`` (vehicle time): as blind."""
        own = self.own
        stale = own is not None and vnow - own.t_s > self.cfg.mavlink.heartbeat_timeout_s * max(self.clock.rate, 1e-3)
        if stale and self.blind_state is BlindState.SEEING:
            self._go(Machine.BLIND, "telemetry_stale")
            log.warning("no position telemetry for %.1f s: no decisions until it is back", vnow - own.t_s)  # type: ignore[union-attr]
            self._emit(TelemetryLostEvent(t_s=vnow))
        elif not stale and self.blind_state is BlindState.STALE_TELEMETRY:
            self._go(Machine.BLIND, "telemetry_back")
            log.warning("position telemetry is back")
            self._emit(TelemetryRecoveredEvent(t_s=vnow))

    def _cycle(self, now: float) -> None:
        vnow = self.clock.now(now)
        self._check_telemetry(vnow)
        if self.blind_state is not BlindState.SEEING:
            self.counters.blind_cycles += 1
            return
        if not self._can_decide():
            return
        core = self.core
        assert core is not None and self.own is not None
        try:
            active = core.active
            complete = (active is not None and self.reached_seq is not None
                        and self.reached_seq >= len(active.items) - 1)
            result = core.cycle(vnow, self.own, self.current_seq, mission_complete=complete)
        except Exception as exc:  # noqa: BLE001 - keep deciding on the next cycle
            self.counters.internal_errors += 1
            log.exception("decision cycle failed; carrying on")
            self._emit(ErrorEvent(t_s=vnow, what="cycle", reason=repr(exc)[:200]))
            return
        self.counters.cycles += 1
        for ev in result.typed_events:
            self._emit(ev)
            if isinstance(ev, ManoeuvreEvent):
                self._announce_manoeuvre(ev)
        if result.change is not None:
            self._submit(result.change)
        elif self._queued is not None and core.wanted is None:
            self._queued = None  # dropped by the core (never reached the vehicle)

    def _announce_manoeuvre(self, ev: ManoeuvreEvent) -> None:
        tid = ev.track_id
        # A shadow track (the same address seen elsewhere) shows as its address with a '*'.
        label = f"{base_track_id(tid):06X}{'*' if is_shadow_id(tid) else ''}" if isinstance(tid, int) else "?"
        what = ev.manoeuvre
        if what in ("up", "down") and ev.waypoints and self.own is not None:
            what = f"{'climb' if what == 'up' else 'descend'} {abs(ev.waypoints[0]['alt_m'] - self.own.alt_m):.0f} m"
        cpa = f", CPA {ev.t_cpa_s:.0f} s" if isinstance(ev.t_cpa_s, (int, float)) else ""
        self._announce(f"AVOID: {what} for {label}{cpa}", MAV_SEVERITY_WARNING)

    def _submit(self, change: MissionChange) -> None:
        """Queue ``change`` (a newer plan supersedes a queued one); never re-upload a plan the
        vehicle already has or is being given (ArduCopter restarts the command it is flying
        whenever that item is rewritten)."""
        core = self.core
        assert core is not None
        running = self._job.change if self._job is not None and self._job.kind == "apply" else None
        same_as_active = change.kind == "avoid" and core.active is not None and running is None \
            and _same_mission(change.items, core.active.items)
        same_as_running = running is not None and running.kind == change.kind and _same_mission(change.items, running.items)
        if same_as_active or same_as_running:
            self.counters.unchanged_plans_skipped += 1
            core.drop_wanted()
            self._queued = None
            return
        self._queued = change

    def _collision_reports(self) -> None:
        """COLLISION at 1 Hz for each active threat."""
        core = self.core
        if core is None or self.vehicle is None or self.link_state is not LinkState.UP:
            return
        d = core.last_decision
        if d is None:
            return
        action = MAV_COLLISION_ACTION_REPORT
        if d.plan is not None or core.active is not None:
            kind = d.plan.manoeuvre.value if d.plan is not None else "left"
            action = MAV_COLLISION_ACTION_ASCEND_OR_DESCEND if kind in ("up", "down") else MAV_COLLISION_ACTION_MOVE_HORIZONTALLY
        for th in d.threats:
            if th.level == ThreatLevel.NONE:
                continue
            self._send(Collision(
                src=MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT if th.is_radar else MAV_COLLISION_SRC_ADSB,
                threat_id=int(th.track_id) & 0xFFFFFFFF, action=action,
                threat_level=1 if th.level == ThreatLevel.ADVISORY else 2,
                time_to_minimum_delta_s=float(th.t_cpa_s) if math.isfinite(th.t_cpa_s) else 0.0,
                altitude_minimum_delta_m=float(th.vertical_cpa_m),
                horizontal_minimum_delta_m=float(th.horizontal_cpa_m),
            ))

    # ------------------------------------------------------------------ transfers
    def _schedule(self, now: float) -> None:
        """Start the next transfer if one is due and allowed."""
        if self._job is not None or self.transfer_state is not TransferState.IDLE:
            return
        if self.vehicle is None or self.core is None or self.link_state is not LinkState.UP:
            return
        if self.blind_state is not BlindState.SEEING:
            return  # retried once the link / telemetry is back
        if self._aftermath is not None and self._aftermath.resume_seq is not None:
            seq = self._aftermath.resume_seq
            t = SetCurrentTransfer(seq, self._peer(), self.timing,
                                   accept_through=next_nav_seq(self.core.active.items if self.core.active is not None
                                                               else self.core.operator_items, seq))
            self._start_job(_Job(kind="set_current", transfer=t, started_wall_s=now), now)
            return
        if self._queued is not None:
            change, self._queued = self._queued, None
            recovery, self._queued_recovery = self._queued_recovery, False
            self._start_apply(change, now, recovery=recovery)
            return
        if self.stopping:
            return
        if self.mission_state in (MissionState.UNKNOWN, MissionState.CHANGED_OUTSIDE):
            self._go(Machine.MISSION, "download_started")
            self._start_job(_Job(kind="download", transfer=DownloadTransfer(self._peer(), self.timing),
                                 started_wall_s=now, why=self._download_why), now)

    def _start_job(self, job: _Job, now: float) -> None:
        log.debug("transfer: %s%s", job.kind, f" ({job.change.kind}, {len(job.change.items)} items)" if job.change else "")
        self._job = job
        self._go(Machine.TRANSFER, "start")
        self._send_all(job.transfer.start(now))
        self._check_job(now)

    def _start_apply(self, change: MissionChange, now: float, *, recovery: bool = False) -> None:
        core = self.core
        assert core is not None and core.operator_items is not None and self.vehicle is not None
        previous = core.active
        # The known-good mission to fall back on is what the vehicle holds (when we know it).
        known_good = self._vehicle_holds if self._vehicle_holds is not None else ()
        restore_seq = min(self.current_seq, len(known_good) - 1) if known_good else None
        if change.kind == "avoid":
            self._write_state(active=True)  # before the first byte reaches the vehicle
        if self.cfg.mission.verify_uploads:
            transfer: Any = UploadAndVerify(list(change.items), self._peer(), self.timing, current_seq=change.current_seq,
                                            last_known_good=list(known_good) if known_good else None,
                                            restore_current_seq=restore_seq, vehicle_current_seq=self.current_seq)
        else:
            transfer = UploadThenSetCurrent(change.items, self._peer(), self.timing, current_seq=change.current_seq)
        was_auto = self.custom_mode is not None and is_auto(self.vehicle.flavour, self.vehicle.vehicle_type, self.custom_mode)
        self._start_job(_Job(kind="apply", transfer=transfer, started_wall_s=now, change=change,
                             previous_active=previous, known_good=known_good, restore_current_seq=restore_seq,
                             was_auto=was_auto, recovery=recovery), now)

    def _queue_own(self, change: MissionChange) -> None:
        """Queue a change the supervisor made itself (restores), booked with the core so that a
        decision cycle does not drop it as stale."""
        assert self.core is not None
        self.core.want(change)
        self._queued = change

    def abort(self, now: float) -> list[Action]:
        """Exit: cancel a running transfer (tells the vehicle). Nothing else happens after this."""
        self._now = now
        self.stopping = True
        if self._job is not None:
            self._send_all(self._job.transfer.cancel(now, "cancelled (shutdown)"))
            self._job = None
        return self._take()

    def _check_job(self, now: float) -> None:
        job = self._job
        if job is None or not job.transfer.done:
            return
        self._job = None
        err: MissionError | None = job.transfer.error
        log.debug("transfer %s done after %.3f s: %s", job.kind, now - job.started_wall_s, err or "ok")
        if job.kind == "download":
            self._download_done(job, err, now)
        elif job.kind == "apply":
            self._apply_done(job, err, now)
        else:
            self._set_current_done(job, err, now)
        core = self.core
        if self.stopping and core is not None and core.active is not None and self._queued is None:
            change = core.restore_now(self.current_seq)  # an avoidance landed during shutdown
            if change is not None:
                self._queue_own(change)

    def _failed_transfer(self, now: float) -> None:
        self._go(Machine.TRANSFER, "failed")
        if self.stopping:
            self._go(Machine.TRANSFER, "shutdown")  # no waiting: the shutdown timeout bounds it
            return
        self._backoff_until = now + self._backoff_s
        self._backoff_s = min(2.0 * self._backoff_s, self.cfg.mission.retry_backoff_max_s)

    def _succeeded_transfer(self) -> None:
        self._go(Machine.TRANSFER, "done")
        self._backoff_s = self.cfg.mission.retry_backoff_s

    def _download_done(self, job: _Job, err: MissionError | None, now: float) -> None:
        core = self.core
        assert core is not None
        vnow = self.clock.now(now)
        if err is not None:
            self.counters.downloads_failed += 1
            log.error("mission download failed: %s; retrying", err)
            self._emit(ErrorEvent(t_s=vnow, what="download", reason=str(err)))
            self._go(Machine.MISSION, "download_failed")
            self._failed_transfer(now)
            return
        self._succeeded_transfer()
        items = list(job.transfer.result.items)
        self.counters.downloads += 1
        self._go(Machine.MISSION, "download_ok")
        self._expected_total = expected_total(items, self.flavour)
        self._total_mismatch = 0
        self._vehicle_holds = tuple(items)
        core.set_operator_mission(items)
        if self._queued is not None and self._queued.kind == "avoid":
            self._queued = None  # planned on the old mission
        log.info("operator mission: %d items", len(items))
        self._emit(OperatorMissionEvent(t_s=vnow, items=len(items), why=job.why))
        self._download_why = "changed_outside"
        self.ready = True

    def _apply_done(self, job: _Job, err: MissionError | None, now: float) -> None:
        core = self.core
        assert core is not None and job.change is not None
        change = job.change
        vnow = self.clock.now(now)
        if err is None and job.rejected_text is not None:
            self._rejected_during_upload(job, job.rejected_text, now)
        elif err is None:
            self._succeeded_transfer()
            self.counters.uploads_ok += 1
            verified = self.cfg.mission.verify_uploads
            if change.speed_mps is not None:
                self._command(MAV_CMD_DO_CHANGE_SPEED, 0.0, float(change.speed_mps), -1.0)
                self._emit(SpeedCommandEvent(t_s=vnow, speed_mps=float(change.speed_mps), why="restore"))
            self._expected_total = expected_total(change.items, self.flavour)
            self._vehicle_holds = tuple(change.items)
            self.reached_seq = None  # progress through the previous mission means nothing in this one
            self._emit(core.applied_event(change, vnow, transfer_s=round(now - job.started_wall_s, 3),
                                          verified=verified))
            if change.kind == "restore":
                self.counters.restores += 1
                self._write_state(active=False)
                self._announce("AVOID: clear of traffic, operator mission restored", MAV_SEVERITY_INFO, force=True)
            else:
                self._write_state(active=True)
                self._feasibility = (now + self.cfg.mission.feasibility_window_s, change)
            if self._aftermath is not None:
                self._aftermath.resume_seq = change.current_seq
        else:
            self._upload_failed(job, err, now)
        if job.recovery:
            self.ready = True
            self._download_why = "after_recovery"
            self._go(Machine.MISSION, "reread")  # then take whatever is on the vehicle as the plan

    def _upload_failed(self, job: _Job, err: MissionError, now: float) -> None:
        core = self.core
        assert core is not None and job.change is not None
        change = job.change
        vnow = self.clock.now(now)
        self.counters.uploads_failed += 1
        log.error("%s upload failed: %s", change.kind, err)
        back_on_operator = err.restored is True and job.previous_active is None
        self._emit(core.failed_event(change, vnow, str(err), operator_mission_on_vehicle=back_on_operator))
        self._announce(f"AVOID: mission upload failed ({err.reason.value})", MAV_SEVERITY_WARNING, force=True)
        self._speed_back_after_failed_avoidance(change, vnow)
        self._vehicle_holds = job.known_good if err.restored is True else None
        if err.restored is True:
            self._expected_total = expected_total(job.known_good, self.flavour)
            if back_on_operator:
                self._write_state(active=False)
            if self._aftermath is not None:
                self._aftermath.resume_seq = job.restore_current_seq
        if core.active is not None or err.restored is not True:
            # Still on an avoidance, or the vehicle's mission is unknown: the operator's
            # mission must go back (the planner may also send a fresh avoidance first).
            again = core.restore_now(self.current_seq) if core.active is not None else self._operator_restore()
            if self._queued is None and (change.kind == "restore" or err.restored is not True):
                self._queue_own(again)
        self._failed_transfer(now)

    def _operator_restore(self) -> MissionChange:
        """The operator's mission back when we do not know what the vehicle holds: current is the
        item it reports, clamped into the operator's mission (never home on ArduPilot)."""
        core = self.core
        assert core is not None
        items = tuple(core.operator_items or ())
        first = 1 if self.flavour == "ardupilot" and len(items) > 1 else 0
        cur = min(max(self.current_seq, first), max(len(items) - 1, 0))
        return MissionChange(kind="restore", items=items, current_seq=cur)

    def _speed_back_after_failed_avoidance(self, change: MissionChange, vnow: float) -> None:
        """A speed avoidance that failed may still have changed the speed: its DO_CHANGE_SPEED
        runs as soon as the item becomes current (before verification can fail)."""
        if change.kind != "avoid" or change.spliced is None or change.spliced.restore_speed_mps is None:
            return
        if self.core is not None and self.core.active is not None:
            return  # an older avoidance is still flown: its own restore commands the speed
        speed = float(change.spliced.restore_speed_mps)
        self._command(MAV_CMD_DO_CHANGE_SPEED, 0.0, speed, -1.0)
        self._emit(SpeedCommandEvent(t_s=vnow, speed_mps=speed, why="failed_avoidance"))

    def _rejected_during_upload(self, job: _Job, text: str, now: float) -> None:
        """The upload was accepted (and verified) but the autopilot said it rejects it (PX4's
        feasibility check): as a failed transfer; put the last known-good mission back."""
        core = self.core
        assert core is not None and job.change is not None
        change = job.change
        vnow = self.clock.now(now)
        self.counters.uploads_failed += 1
        self.counters.feasibility_rejections += 1
        reason = f"{MissionErrorReason.INVALID.value}: rejected by the vehicle after upload: {text}"
        log.error("%s upload rejected by the vehicle: %s", change.kind, text)
        self._vehicle_holds = tuple(change.items)  # verified there, but not to be flown
        self._emit(core.failed_event(change, vnow, reason, operator_mission_on_vehicle=False))
        self._announce("AVOID: vehicle rejected the mission", MAV_SEVERITY_WARNING, force=True)
        self._speed_back_after_failed_avoidance(change, vnow)
        if change.kind == "avoid":
            again = core.restore_now(self.current_seq) if core.active is not None else \
                MissionChange(kind="restore", items=job.known_good or tuple(core.operator_items or ()),
                              current_seq=job.restore_current_seq if job.restore_current_seq is not None
                              else self._operator_restore().current_seq,
                              speed_mps=change.spliced.restore_speed_mps if change.spliced is not None else None)
            self._queue_own(again)
        # A rejected restore (the operator's own mission fails the check) is reported, not retried.
        self._failed_transfer(now)

    def _rejected_after_upload(self, change: MissionChange, text: str) -> None:
        core = self.core
        if core is None:
            return
        vnow = self._vnow()
        self.counters.feasibility_rejections += 1
        log.error("the vehicle rejected the avoidance mission after accepting it: %s", text)
        self._announce("AVOID: vehicle rejected the mission", MAV_SEVERITY_WARNING, force=True)
        again = core.restore_now(self.current_seq)
        self._emit(core.revoke(vnow, f"{MissionErrorReason.INVALID.value}: rejected by the vehicle after upload: {text}"))
        if change.spliced is not None and change.spliced.restore_speed_mps is not None and again is not None \
                and again.speed_mps is None:
            again = MissionChange(kind="restore", items=again.items, current_seq=again.current_seq,
                                  speed_mps=change.spliced.restore_speed_mps)
        if again is not None:
            self._queue_own(again)

    def _set_current_done(self, job: _Job, err: MissionError | None, now: float) -> None:
        after = self._aftermath
        self._aftermath = None
        vnow = self.clock.now(now)
        if err is not None:
            log.error("could not set the next item current after the mission ended: %s", err)
            self._emit(ErrorEvent(t_s=vnow, what="resume", reason=str(err)))
            self._failed_transfer(now)
            self._aftermath = after  # try again after the back-off
            return
        self._succeeded_transfer()
        resumed = False
        v = self.vehicle
        if after is not None and after.was_auto and v is not None and self.custom_mode is not None \
                and not is_auto(v.flavour, v.vehicle_type, self.custom_mode):
            mode = auto_custom_mode(v.flavour, v.vehicle_type)
            if v.flavour is Flavour.PX4:
                self._command(MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                              float(_PX4_MAIN_AUTO), float(_PX4_SUB_MISSION))
            else:
                self._command(MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode))
            resumed = True
        self._emit(MissionEndMidTransferEvent(t_s=vnow, cause=after.cause if after else "?",
                                              resume_seq=after.resume_seq if after else None, resumed_auto=resumed))
        self._announce("AVOID: mission resumed after upload", MAV_SEVERITY_WARNING, force=True)


def _same_mission(a: Sequence[MissionItem], b: Sequence[MissionItem]) -> bool:
    if len(a) != len(b):
        return False
    return all(x.same_content(y, tol_deg=2e-7, tol_m=0.01) for x, y in zip(a, b))


def _label(msg: AdsbVehicle | ObstacleDistance3d) -> str:
    if isinstance(msg, AdsbVehicle):
        return f"ADS-B {msg.icao_address & 0xFFFFFFFF:06X}"
    return f"radar obstacle {msg.obstacle_id}"


__all__ = [
    "Action", "Announce", "BlindState", "Emit", "HomeState", "LinkState", "Machine", "MissionState",
    "RebootState", "Send", "Supervisor", "SupervisorCounters", "TRANSITIONS", "TransferState",
    "UploadThenSetCurrent", "WriteState", "auto_custom_mode", "expected_total", "flavour_name", "is_auto",
]
