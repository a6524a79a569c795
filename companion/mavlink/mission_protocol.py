"""Client side of the MAVLink mission protocol, sans-I/O.

Each operation is one *transfer* object driven by three calls that take the current time ``now``
(seconds, any monotonic origin) and return the messages to send, in order:

* ``start(now)``: validate and begin,
* ``receive(msg, now)``: feed every decoded message from the link (irrelevant ones are ignored:
  other systems, other components, other mission types, other states),
* ``poll(now)``: call when ``now >= deadline`` for timeouts and resends.

``done`` says the transfer is over; ``result`` is its value or raises the typed
:class:`MissionError`; ``error`` is that error (or None). No sockets, no clocks, no sleeps: tests
drive the objects with scripted messages and times.

Each class declares its behaviour as an explicit transition table ``TRANSITIONS`` mapping
``(state, message type)`` to a handler; anything not in the table is ignored. Timeouts are the
``(state, TIMEOUT)`` entries.

Retry rules (``step_timeout_s`` and ``max_retries`` from ``mission.*`` config; defaults 1.5 s and
5 per the MAVLink guide): a step unanswered for ``step_timeout_s`` is re-sent, at most
``max_retries`` times; the next timeout fails the transfer with ``TIMEOUT``. So a silent vehicle
sees exactly ``1 + max_retries`` copies. During an upload a vehicle that keeps re-requesting the
same item without progress is bounded too: no *new* item requested for
``(1 + max_retries) * step_timeout_s`` fails the transfer.

Flavours (checked on ArduPilot 4.7 and PX4 1.16 SITL): ArduPilot keeps home at seq 0 (uploaded as given, never checked or
"moved" by us, excluded from verification because the vehicle reports its live home there);
PX4 has no home item and takes the item flagged ``current=1`` as the active one.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

from companion.mavlink import messages as wire  # the wire vocabulary; no pymavlink here
from companion.mavlink.messages import (
    MAV_CMD_REQUEST_MESSAGE,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_MISSION,
    CommandAck,
    CommandLong,
    Message,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionItemLegacy,
    MissionRequestInt,
    MissionRequestLegacy,
    MissionRequestList,
    MissionSetCurrent,
    MissionWritePartialList,
)
from companion.core.model import Flavour, MissionItem

# --------------------------------------------------------------------------------------------
# Errors


class MissionErrorReason(enum.Enum):
    TIMEOUT = "timeout"  # the vehicle stopped answering
    DENIED = "denied"  # MAV_MISSION_DENIED / command denied (e.g. another peer is uploading)
    INVALID_SEQUENCE = "invalid sequence"  # out-of-range or skipped sequence number
    UNSUPPORTED_FRAME = "unsupported frame"
    UNSUPPORTED = "unsupported"  # command or mission type not supported by the vehicle
    NO_SPACE = "no space"
    INVALID = "invalid"  # vehicle: MAV_MISSION_INVALID or MAV_MISSION_INVALID_PARAMn
    CANCELLED = "cancelled"  # the vehicle (or we) cancelled the operation
    VEHICLE_ERROR = "vehicle error"  # MAV_MISSION_ERROR or an unknown result code
    PROTOCOL_ERROR = "protocol error"  # the peer broke the protocol (early accept, count change)
    INVALID_MISSION = "invalid mission"  # our own validation, before the first byte
    VERIFY_MISMATCH = "verify mismatch"  # downloaded mission differs from what was uploaded
    NOT_CONFIRMED = "not confirmed"  # set-current accepted but MISSION_CURRENT never showed it


_ACK_REASONS: dict[int, MissionErrorReason] = {
    wire.MAV_MISSION_ERROR: MissionErrorReason.VEHICLE_ERROR,
    wire.MAV_MISSION_UNSUPPORTED_FRAME: MissionErrorReason.UNSUPPORTED_FRAME,
    wire.MAV_MISSION_UNSUPPORTED: MissionErrorReason.UNSUPPORTED,
    wire.MAV_MISSION_NO_SPACE: MissionErrorReason.NO_SPACE,
    wire.MAV_MISSION_INVALID: MissionErrorReason.INVALID,
    wire.MAV_MISSION_INVALID_SEQUENCE: MissionErrorReason.INVALID_SEQUENCE,
    wire.MAV_MISSION_DENIED: MissionErrorReason.DENIED,
    wire.MAV_MISSION_OPERATION_CANCELLED: MissionErrorReason.CANCELLED,
}


def reason_for_ack(code: int) -> MissionErrorReason:
    if wire.MAV_MISSION_INVALID_PARAM1 <= code <= wire.MAV_MISSION_INVALID_PARAM7:
        return MissionErrorReason.INVALID
    return _ACK_REASONS.get(code, MissionErrorReason.VEHICLE_ERROR)


class MissionError(Exception):
    """The one failure type of every transfer.

    ``reason``: what went wrong; ``ack_code``: the vehicle's MAV_MISSION_RESULT (or MAV_RESULT
    for set-current commands) when it sent one; ``detail``: one human line; ``restored``: for
    upload-and-verify, whether the last known-good mission was put back (None: not attempted)."""

    def __init__(
        self,
        reason: MissionErrorReason,
        *,
        ack_code: int | None = None,
        detail: str = "",
        restored: bool | None = None,
    ) -> None:
        self.reason = reason
        self.ack_code = ack_code
        self.detail = detail
        self.restored = restored
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = [self.reason.value]
        if self.detail:
            parts.append(self.detail)
        if self.ack_code is not None:
            parts.append(f"vehicle code {self.ack_code}")
        if self.restored is True:
            parts.append("previous mission restored")
        elif self.restored is False:
            parts.append("RESTORING THE PREVIOUS MISSION FAILED")
        return ": ".join(parts[:2]) + "".join(f" ({p})" for p in parts[2:])

    def with_restored(self, restored: bool | None, extra: str = "") -> "MissionError":
        detail = f"{self.detail}; {extra}" if extra else self.detail
        return MissionError(self.reason, ack_code=self.ack_code, detail=detail, restored=restored)


# --------------------------------------------------------------------------------------------
# Parameters shared by all transfers


@dataclass(frozen=True, kw_only=True)
class Peer:
    """Who talks to whom. ``own_*`` are our ids (messages addressed elsewhere are ignored);
    ``target_*`` the vehicle's autopilot."""

    own_system: int
    own_component: int
    target_system: int
    target_component: int = 1
    flavour: Flavour = Flavour.OTHER


@dataclass(frozen=True, kw_only=True)
class Timing:
    step_timeout_s: float = 1.5
    max_retries: int = 5

    def __post_init__(self) -> None:
        if not (self.step_timeout_s > 0 and math.isfinite(self.step_timeout_s)):
            raise ValueError(f"step_timeout_s must be > 0, got {self.step_timeout_s}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")


class _Timeout:
    """Marker event for the transition tables."""


TIMEOUT = _Timeout


# --------------------------------------------------------------------------------------------
# Validation

#: Altitude reference of each global frame. ArduPilot stores only a "relative altitude" (and a
#: "terrain") flag, so an item uploaded in an ``*_INT`` frame downloads in its float twin
#: (6 -> 3, 5 -> 0, 11 -> 10): frames with the same reference mean the same thing.
ALT_REFERENCE: dict[int, str] = {
    MAV_FRAME_GLOBAL: "AMSL", MAV_FRAME_GLOBAL_INT: "AMSL",
    MAV_FRAME_GLOBAL_RELATIVE_ALT: "relative", MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "relative",
    MAV_FRAME_GLOBAL_TERRAIN_ALT: "terrain", MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: "terrain",
}
#: Frames we upload: the global ones (with and without relative / terrain altitude, float and
#: int variants) and MAV_FRAME_MISSION for non-positional commands.
SUPPORTED_FRAMES: frozenset[int] = frozenset(ALT_REFERENCE) | {MAV_FRAME_MISSION}
GLOBAL_FRAMES: frozenset[int] = frozenset(ALT_REFERENCE)
#: NAV commands whose x/y/z are a position: waypoint, loiters (unlim, turns, time, to alt),
#: land, takeoff, continue-and-change-alt, spline waypoint, VTOL takeoff/land. Every other command
#: (RTL, DO_*, CONDITION_*) carries no position: its frame means nothing (ArduPilot reports it as
#: 0, PX4 requires MAV_FRAME_MISSION) and its x/y/z are not compared.
POSITIONAL_COMMANDS: frozenset[int] = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 84, 85})
#: Commands for which lat = lon = 0 means "Null Island", i.e. a bug, on every autopilot.
_NO_NULL_ISLAND: frozenset[int] = frozenset({16, 82})
ALT_RANGE_M = (-1000.0, 20000.0)


def frames_equivalent(a: int, b: int) -> bool:
    """Same frame, or two global frames with the same altitude reference (3 and 6, 0 and 5,
    10 and 11)."""
    return a == b or (a in ALT_REFERENCE and ALT_REFERENCE.get(a) == ALT_REFERENCE.get(b))


def has_position(command: int) -> bool:
    return command in POSITIONAL_COMMANDS


def validate_mission(
    items: Sequence[MissionItem], *, flavour: Flavour, mission_type: int = 0
) -> None:
    """Raise ``MissionError(INVALID_MISSION)`` naming the first bad item, else return."""

    def bad(item: MissionItem | None, why: str) -> MissionError:
        where = f"item {item.seq}: " if item is not None else ""
        return MissionError(MissionErrorReason.INVALID_MISSION, detail=f"{where}{why}")

    if len(items) > 65535:
        raise bad(None, f"{len(items)} items, at most 65535 fit in MISSION_COUNT")
    if flavour is Flavour.ARDUPILOT and mission_type == 0 and not items:
        raise bad(None, "an ArduPilot mission needs home at seq 0")
    for i, it in enumerate(items):
        if it.seq != i:
            raise bad(it, f"sequence numbers must be contiguous from 0; position {i} has seq {it.seq}")
        if it.mission_type != mission_type:
            raise bad(it, f"mission_type {it.mission_type}, the transfer is for type {mission_type}")
        if it.frame not in SUPPORTED_FRAMES:
            raise bad(it, f"unsupported frame {it.frame} (supported: {sorted(SUPPORTED_FRAMES)})")
        if not wire.is_known_command(it.command):
            raise bad(it, f"unknown command {it.command}")
        if it.current not in (0, 1) or it.autocontinue not in (0, 1):
            raise bad(it, f"current/autocontinue must be 0 or 1, got {it.current}/{it.autocontinue}")
        for name in ("param1", "param2", "param3", "param4"):
            v = getattr(it, name)
            if math.isinf(v):
                raise bad(it, f"{name} is infinite")
        for name in ("lat_deg", "lon_deg", "alt_m"):
            if not math.isfinite(getattr(it, name)):
                raise bad(it, f"{name} must be finite, got {getattr(it, name)}")
        if flavour is Flavour.ARDUPILOT and i == 0:
            continue  # home belongs to the vehicle
        if it.command in POSITIONAL_COMMANDS and it.frame in GLOBAL_FRAMES:
            if not (-90.0 <= it.lat_deg <= 90.0 and -180.0 <= it.lon_deg <= 180.0):
                raise bad(it, f"coordinates out of range: lat {it.lat_deg}, lon {it.lon_deg}")
            if it.command in _NO_NULL_ISLAND and it.lat_deg == 0.0 and it.lon_deg == 0.0:
                raise bad(it, "waypoint at lat 0, lon 0")
            if not ALT_RANGE_M[0] <= it.alt_m <= ALT_RANGE_M[1]:
                raise bad(it, f"altitude {it.alt_m} m outside {ALT_RANGE_M}")


def prepare_for_upload(
    items: Sequence[MissionItem], *, flavour: Flavour, current_seq: int | None
) -> tuple[MissionItem, ...]:
    """Flavour rules applied to a mission about to be uploaded. PX4: exactly the item
    ``current_seq`` carries ``current=1`` (PX4 makes the flagged item active on upload;
    unflagged, it keeps the previous index clamped, which after an insertion points elsewhere),
    and commands without a position go in ``MAV_FRAME_MISSION`` (PX4 refuses them in a global
    frame with UNSUPPORTED). Elsewhere items are sent as given (ArduPilot ignores the flag; the
    active item is set afterwards)."""
    if flavour is not Flavour.PX4:
        return tuple(items)
    out = []
    for it in items:
        if not has_position(it.command) and it.frame != MAV_FRAME_MISSION:
            it = replace(it, frame=MAV_FRAME_MISSION)
        if current_seq is not None:
            it = replace(it, current=1 if it.seq == current_seq else 0)
        out.append(it)
    return tuple(out)


FLOAT32_TOL_DEG = 1e-5  # > half a float32 ulp of any longitude (7.6e-6 deg): legacy MISSION_ITEM
ALT_TOL_M = 0.01  # ArduPilot stores altitude in whole cm (int32), truncated: see alt_tolerance_m


def float32_ulp(x: float) -> float:
    """The spacing of float32 values at ``x`` (the wire's precision for a float field), in the
    units of ``x``; that of 1.0 for ``|x| < 1``."""
    _, exp = math.frexp(max(abs(x), 1.0))
    return math.ldexp(1.0, exp - 24)


def alt_tolerance_m(alt_m: float) -> float:
    """How far a read-back altitude may lie from the ``alt_m`` sent and still be the same item.

    ArduPilot's ``AP_Mission`` stores MISSION_ITEM_INT's float32 ``z`` as
    ``int32(z * 100.0f)`` cm, computed in float32 and truncated toward zero, and reports it back
    as ``cm * 0.01f``. A value whose float32 lies just below a whole cm therefore comes back a
    whole cm lower, and the float32 roundings on the way add up to about two ulps: ArduPlane 4.7
    SITL stores 80.2 m and reports 80.18999481 m (1.0005 cm less; reference values in
    ``tests/mission_protocol/test_ardupilot_safety.py``). PX4 keeps the float32 itself. So the
    tolerance is a cm plus three float32 ulps of the altitude."""
    return ALT_TOL_M + 3.0 * float32_ulp(alt_m)


def _same_param(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)  # NaN = "unset / keep heading" on PX4
    return abs(a - b) <= 1e-3 * max(1.0, abs(a))  # float32 on the wire, some params stored rounded


def item_difference(sent: MissionItem, got: MissionItem, *, loose: bool = False) -> str | None:
    """None if the vehicle's ``got`` means the same as ``sent``, else ``"<field> sent X, vehicle
    has Y"`` for the first field that differs. By meaning: frames compared by altitude reference
    (:func:`frames_equivalent`), and not at all for commands without a position (whose x/y/z are
    not compared either); coordinates as degE7 integers (what every autopilot stores), or to
    1e-5 deg when ``loose`` (the item came back as a float32 legacy MISSION_ITEM); altitude to
    the truncated cm (:func:`alt_tolerance_m`); params to float32 precision with NaN equal to
    NaN. ``current``/``autocontinue`` are not compared (the vehicle owns the current flag)."""
    if sent.command != got.command:
        return f"command sent {sent.command}, vehicle has {got.command}"
    if sent.mission_type != got.mission_type:
        return f"mission_type sent {sent.mission_type}, vehicle has {got.mission_type}"
    if has_position(sent.command):
        if not frames_equivalent(sent.frame, got.frame):
            return f"frame sent {sent.frame}, vehicle has {got.frame}"
        for name in ("lat_deg", "lon_deg"):
            a, b = getattr(sent, name), getattr(got, name)
            same = abs(a - b) <= FLOAT32_TOL_DEG if loose else round(a * 1e7) == round(b * 1e7)
            if not same:
                return f"{name} sent {a:.7f}, vehicle has {b:.7f}"
        if not abs(sent.alt_m - got.alt_m) <= (0.05 if loose else alt_tolerance_m(sent.alt_m)):
            return f"alt_m sent {sent.alt_m:.3f}, vehicle has {got.alt_m:.3f}"
    for name in ("param1", "param2", "param3", "param4"):
        a, b = getattr(sent, name), getattr(got, name)
        if not _same_param(a, b):
            return f"{name} sent {a:g}, vehicle has {b:g}"
    return None


def compare_missions(
    sent: Sequence[MissionItem],
    got: Sequence[MissionItem],
    *,
    flavour: Flavour,
    loose_seqs: frozenset[int] = frozenset(),
    prefix_only: bool = False,
) -> str | None:
    """None if ``got`` (downloaded) is the mission ``sent`` by meaning (:func:`item_difference`),
    else one line naming the first difference (``"item 2: lat_deg sent -35.3502592, vehicle has
    -35.3502601"``). ArduPilot's seq 0 is its live home and is not compared. Items in
    ``loose_seqs`` came back over legacy float32 messages. ``prefix_only``: ``got`` may be
    longer (an in-place write before the truncation); only ``sent``'s items are compared."""
    if len(got) < len(sent) or (len(got) != len(sent) and not prefix_only):
        return f"vehicle holds {len(got)} items, {len(sent)} were sent"
    for a, b in zip(sent, got):
        if flavour is Flavour.ARDUPILOT and a.seq == 0:
            continue
        if b.seq != a.seq:
            return f"item {a.seq}: vehicle reported seq {b.seq}"
        diff = item_difference(a, b, loose=a.seq in loose_seqs)
        if diff is not None:
            return f"item {a.seq}: {diff}"
    return None


# --------------------------------------------------------------------------------------------
# Base


class State(enum.Enum):
    IDLE = "idle"
    COUNT_SENT = "count sent"  # upload: waiting for the first request
    SENDING_ITEMS = "sending items"  # upload: answering requests, waiting for the final ack
    LIST_REQUESTED = "list requested"  # download: waiting for MISSION_COUNT
    RECEIVING_ITEMS = "receiving items"  # download
    CLEAR_SENT = "clear sent"
    COMMAND_SENT = "command sent"  # set-current via DO_SET_MISSION_CURRENT
    COMMAND_ACCEPTED = "command accepted"  # ... accepted, waiting for MISSION_CURRENT
    LEGACY_SENT = "legacy set-current sent"  # MISSION_SET_CURRENT, waiting for MISSION_CURRENT
    RUNNING = "running"  # composite transfers
    DONE = "done"
    FAILED = "failed"


Handler = Callable[[Any, Any, float], list[Message]]


class Transfer:
    """Common machinery: addressing filter, deadline, retries, outcome."""

    TRANSITIONS: ClassVar[dict[tuple[State, type], Handler]] = {}

    def __init__(self, peer: Peer, timing: Timing = Timing(), mission_type: int = 0) -> None:
        self.peer = peer
        self.timing = timing
        self.mission_type = mission_type
        self.state = State.IDLE
        self.deadline: float | None = None
        self.retries = 0  # resends of the current step
        self.sent_count = 0  # messages emitted, for reports
        self.error: MissionError | None = None
        self._result: Any = None
        self.log: list[str] = []  # notable events (duplicates, stale acks), for diagnostics

    # -- public API

    @property
    def done(self) -> bool:
        return self.state in (State.DONE, State.FAILED)

    @property
    def result(self) -> Any:
        if self.state is State.FAILED:
            assert self.error is not None
            raise self.error
        if self.state is not State.DONE:
            raise RuntimeError(f"{type(self).__name__} not finished (state {self.state.value})")
        return self._result

    def start(self, now: float) -> list[Message]:
        if self.state is not State.IDLE:
            raise RuntimeError(f"{type(self).__name__} already started")
        try:
            return self._count(self._start(now))
        except MissionError as exc:
            self._fail(exc)
            return []

    def receive(self, msg: Message, now: float) -> list[Message]:
        if self.done or not self._addressed_to_us(msg):
            return []
        handler = self.TRANSITIONS.get((self.state, type(msg)))
        if handler is None:
            return []
        return self._count(handler(self, msg, now))

    def poll(self, now: float) -> list[Message]:
        if self.done or self.deadline is None or now < self.deadline:
            return []
        handler = self.TRANSITIONS.get((self.state, TIMEOUT))
        if handler is None:  # pragma: no cover - every waiting state has a timeout entry
            raise RuntimeError(f"no timeout transition from {self.state}")
        return self._count(handler(self, None, now))

    def cancel(self, now: float, detail: str = "cancelled by us") -> list[Message]:
        """Abandon the transfer; tells the vehicle (MISSION_ACK cancelled) if one is running."""
        if self.done:
            return []
        running = self.state is not State.IDLE
        self._fail(MissionError(MissionErrorReason.CANCELLED, detail=detail))
        return self._count([self._ack(wire.MAV_MISSION_OPERATION_CANCELLED)] if running else [])

    # -- helpers for subclasses

    def _start(self, now: float) -> list[Message]:
        raise NotImplementedError

    def _count(self, out: list[Message]) -> list[Message]:
        self.sent_count += len(out)
        return out

    def _addressed_to_us(self, msg: Message) -> bool:
        p = self.peer
        if msg.src_system != p.target_system or msg.src_component != p.target_component:
            return False
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, p.own_system):
            return False
        tc = getattr(msg, "target_component", None)
        if tc is not None and tc not in (0, p.own_component):
            return False
        mt = getattr(msg, "mission_type", None)
        if mt is not None and mt != self.mission_type:
            return False
        return True

    def _arm(self, now: float, *, reset_retries: bool) -> None:
        if reset_retries:
            self.retries = 0
        self.deadline = now + self.timing.step_timeout_s

    def _fail(self, error: MissionError) -> None:
        self.state = State.FAILED
        self.error = error
        self.deadline = None

    def _succeed(self, result: Any) -> None:
        self.state = State.DONE
        self._result = result
        self.deadline = None

    def _retry_or_fail(self, now: float, resend: Callable[[], list[Message]], what: str,
                       reason: MissionErrorReason = MissionErrorReason.TIMEOUT,
                       ack_code: int | None = None) -> list[Message]:
        if self.retries >= self.timing.max_retries:
            self._fail(MissionError(reason, ack_code=ack_code,
                                    detail=f"no answer to {what} after {1 + self.timing.max_retries} attempts "
                                    f"({self.timing.step_timeout_s:g} s each)"))
            return []
        self.retries += 1
        self._arm(now, reset_retries=False)
        return resend()

    def _ack(self, code: int) -> MissionAck:
        return MissionAck(target_system=self.peer.target_system, target_component=self.peer.target_component,
                          type=code, mission_type=self.mission_type)


# --------------------------------------------------------------------------------------------
# Upload


#: Unanswered MISSION_WRITE_PARTIAL_LIST sends before a partial write gives up (and
#: :class:`UploadAndVerify` falls back to one full upload), fewer than ``1 + max_retries``.
PARTIAL_LIST_ATTEMPTS = 3


@dataclass(frozen=True, kw_only=True)
class UploadResult:
    count: int  # items written (the span's length for a partial write)
    legacy_seqs: frozenset[int]  # always empty: every item goes as MISSION_ITEM_INT (kept for callers)
    duplicates: int  # re-requests answered
    legacy_requests: int = 0  # requests that came as the legacy MISSION_REQUEST (ArduPilot, PX4's first)


class UploadTransfer(Transfer):
    """MISSION_COUNT -> (MISSION_REQUEST[_INT] n -> MISSION_ITEM_INT n)* -> MISSION_ACK.

    With ``span=(start, end)`` it is a partial write instead: MISSION_WRITE_PARTIAL_LIST
    replaces items ``start..end`` (inclusive) in place, the vehicle requesting only those (and
    nothing is truncated); ``items`` is still the whole mission, its items ``start..end`` are sent.

    Every request, the legacy MISSION_REQUEST included, is answered with MISSION_ITEM_INT:
    ArduPilot requests with the legacy message but wants the INT reply (a float32 MISSION_ITEM
    moves a waypoint by up to ~0.7 m, and ArduPilot warns "got MISSION_ITEM; GCS should send
    MISSION_ITEM_INT"); PX4's first request is legacy too. A re-request of an item already sent
    is answered again; a request that skips ahead or is out of range fails with
    INVALID_SEQUENCE (and cancels on the vehicle). An ACK ``MAV_MISSION_INVALID_SEQUENCE`` is
    *not* final: ArduPilot sends it for a duplicate item and keeps the transfer open. ACK
    accepted before every item was requested is a protocol error. ``all_items_sent`` tells a
    caller that a failure happened only at the final ack, and ``final_ack_unknown`` that the
    vehicle may well hold the whole upload: the final ACK never came, or the only answer to a
    resend of the last item was ``MAV_MISSION_ERROR``, which is what ArduPilot answers to an item
    once its upload has finished (checked against ArduPilot 4.7 SITL; PX4 acks such a resend
    ``MAV_MISSION_ACCEPTED`` again). Only a download can tell."""

    def __init__(self, items: Sequence[MissionItem], peer: Peer, timing: Timing = Timing(),
                 mission_type: int = 0, *, span: tuple[int, int] | None = None) -> None:
        super().__init__(peer, timing, mission_type)
        self.items = tuple(items)
        if span is not None and not 0 <= span[0] <= span[1] < len(self.items):
            raise ValueError(f"span {span} outside the {len(self.items)}-item mission")
        self.span = span
        self._first, self._last = span if span is not None else (0, len(self.items) - 1)
        self._next = self._first  # next seq we expect to be asked for
        self._last_sent: Message | None = None
        self._legacy_requests = 0
        self._duplicates = 0
        self._progress_deadline = 0.0
        self._soft_ack: int | None = None  # last non-final error ack (INVALID_SEQUENCE)
        self._last_item_sends = 0  # copies of the last item sent (first send and resends)
        self._late_error = False  # MAV_MISSION_ERROR in answer to a resent last item
        self._legacy: set[int] = set()  # never filled: kept for callers reading it

    @property
    def all_items_sent(self) -> bool:
        return self._next > self._last

    @property
    def final_ack_unknown(self) -> bool:
        err = self.error
        return (err is not None and self.all_items_sent
                and (err.reason is MissionErrorReason.TIMEOUT or self._late_error))

    def _what(self) -> str:
        return "upload" if self.span is None else f"partial write of items {self._first}..{self._last}"

    def _start(self, now: float) -> list[Message]:
        validate_mission(self.items, flavour=self.peer.flavour, mission_type=self.mission_type)
        self.state = State.COUNT_SENT
        self._arm(now, reset_retries=True)
        self._progress_deadline = now + (1 + self.timing.max_retries) * self.timing.step_timeout_s
        return [self._count_msg()]

    def _count_msg(self) -> Message:
        p = self.peer
        if self.span is not None:
            return MissionWritePartialList(target_system=p.target_system, target_component=p.target_component,
                                           start_index=self._first, end_index=self._last,
                                           mission_type=self.mission_type)
        return MissionCount(target_system=p.target_system, target_component=p.target_component,
                            count=len(self.items), mission_type=self.mission_type)

    def _item_msg(self, seq: int) -> Message:
        p = self.peer
        return MissionItemInt(target_system=p.target_system, target_component=p.target_component, item=self.items[seq])

    def _on_request(self, msg: MissionRequestInt | MissionRequestLegacy, now: float) -> list[Message]:
        seq = msg.seq
        if isinstance(msg, MissionRequestLegacy):
            self._legacy_requests += 1
        if self.state is State.COUNT_SENT and seq != self._first:
            # Not an answer to this transfer: a re-request of an earlier one that crossed our
            # MISSION_COUNT / WRITE_PARTIAL_LIST in flight. The vehicle asks for our first item
            # once it has our start message (or we resend it).
            self.log.append(f"ignored request for item {seq} before the first request")
            return []
        if seq > self._last or seq < self._first or seq > self._next:
            what = "out of range" if seq > self._last or seq < self._first else f"skips ahead (expected {self._next})"
            self._fail(MissionError(MissionErrorReason.INVALID_SEQUENCE,
                                    detail=f"vehicle requested item {seq} during the {self._what()} "
                                    f"of {len(self.items)} items: {what}"))
            return [self._ack(wire.MAV_MISSION_OPERATION_CANCELLED)]
        if seq == self._next:
            self._next += 1
            self._progress_deadline = now + (1 + self.timing.max_retries) * self.timing.step_timeout_s
        else:
            self._duplicates += 1
            self.log.append(f"re-request of item {seq}")
            if now >= self._progress_deadline:
                self._fail(MissionError(MissionErrorReason.TIMEOUT,
                                        detail=f"no progress past item {self._next - 1}: vehicle keeps re-requesting"))
                return [self._ack(wire.MAV_MISSION_OPERATION_CANCELLED)]
        self.state = State.SENDING_ITEMS
        self._arm(now, reset_retries=True)
        out = self._item_msg(seq)
        self._last_sent = out
        if seq == self._last:
            self._last_item_sends += 1
        return [out]

    def _on_ack(self, msg: MissionAck, now: float) -> list[Message]:
        code = msg.type
        if code == wire.MAV_MISSION_ACCEPTED:
            if self.all_items_sent:
                self._succeed(UploadResult(count=self._last - self._first + 1, legacy_seqs=frozenset(),
                                           duplicates=self._duplicates, legacy_requests=self._legacy_requests))
            else:
                self._fail(MissionError(MissionErrorReason.PROTOCOL_ERROR, ack_code=code,
                                        detail=f"vehicle accepted the {self._what()} after only "
                                        f"{self._next - self._first} of {self._last - self._first + 1} items"))
            return []
        if code == wire.MAV_MISSION_INVALID_SEQUENCE:
            # ArduPilot's answer to a duplicate item; its transfer is still running.
            self._soft_ack = code
            self.log.append("ack INVALID_SEQUENCE (duplicate item), continuing")
            return []
        if code == wire.MAV_MISSION_ERROR and self.all_items_sent and self._last_item_sends > 1:
            # ArduPilot's answer to an item after its upload finished: the ACK of that finish
            # may have been lost, and the resend that crossed it is what got refused.
            self._late_error = True
            self._fail(MissionError(reason_for_ack(code), ack_code=code,
                                    detail=f"vehicle answered a resend of the last item of the {self._what()} with "
                                    "MAV_MISSION_ERROR (what ArduPilot answers once the upload has finished: "
                                    "the final MISSION_ACK may have been lost)"))
            return []
        self._fail(MissionError(reason_for_ack(code), ack_code=code,
                                detail=f"vehicle rejected the {self._what()} after {self._next - self._first} of "
                                f"{self._last - self._first + 1} items: {wire.mission_result_name(code)}"))
        return []

    def _on_timeout(self, _msg: None, now: float) -> list[Message]:
        if now >= self._progress_deadline:
            self.retries = self.timing.max_retries  # no progress for the whole budget: give up now
        start_msg = "MISSION_COUNT" if self.span is None else "MISSION_WRITE_PARTIAL_LIST"
        what = start_msg if self.state is State.COUNT_SENT else (
            "the last item (waiting for the final MISSION_ACK)" if self.all_items_sent
            else f"item {self._next - 1} (waiting for request {self._next})")
        reason = MissionErrorReason.TIMEOUT
        code = None
        if self._soft_ack is not None and not self.all_items_sent:
            reason, code = MissionErrorReason.INVALID_SEQUENCE, self._soft_ack
        if self.state is State.COUNT_SENT:
            if self.span is not None and self.retries + 1 >= PARTIAL_LIST_ATTEMPTS:
                # Unanswered: most likely a peer without partial writes (the caller falls back
                # to a full upload); do not spend the whole retry budget finding out.
                self._fail(MissionError(MissionErrorReason.TIMEOUT,
                                        detail=f"no answer to {what} after {PARTIAL_LIST_ATTEMPTS} attempts "
                                        f"({self.timing.step_timeout_s:g} s each)"))
                return []
            return self._retry_or_fail(now, lambda: [self._count_msg()], what, reason, code)
        assert self._last_sent is not None
        last = self._last_sent

        def resend() -> list[Message]:
            if self.all_items_sent:
                self._last_item_sends += 1
            return [last]

        return self._retry_or_fail(now, resend, what, reason, code)

    TRANSITIONS = {
        (State.COUNT_SENT, MissionRequestInt): _on_request,
        (State.COUNT_SENT, MissionRequestLegacy): _on_request,
        (State.COUNT_SENT, MissionAck): _on_ack,
        (State.COUNT_SENT, TIMEOUT): _on_timeout,
        (State.SENDING_ITEMS, MissionRequestInt): _on_request,
        (State.SENDING_ITEMS, MissionRequestLegacy): _on_request,
        (State.SENDING_ITEMS, MissionAck): _on_ack,
        (State.SENDING_ITEMS, TIMEOUT): _on_timeout,
    }


# --------------------------------------------------------------------------------------------
# Download


@dataclass(frozen=True, kw_only=True)
class DownloadResult:
    items: tuple[MissionItem, ...]
    legacy_seqs: frozenset[int]  # items that arrived as float MISSION_ITEM


class DownloadTransfer(Transfer):
    """MISSION_REQUEST_LIST -> MISSION_COUNT -> (MISSION_REQUEST_INT n -> MISSION_ITEM_INT n)*
    -> MISSION_ACK(accepted). Legacy MISSION_ITEM answers are accepted. Duplicates and items
    other than the one requested are ignored (the request is repeated on timeout)."""

    def __init__(self, peer: Peer, timing: Timing = Timing(), mission_type: int = 0,
                 *, legacy_requests: bool = False) -> None:
        super().__init__(peer, timing, mission_type)
        self.legacy_requests = legacy_requests
        self._items: list[MissionItem] = []
        self._count_n = -1
        self._legacy: set[int] = set()

    def _start(self, now: float) -> list[Message]:
        self.state = State.LIST_REQUESTED
        self._arm(now, reset_retries=True)
        return [self._list_msg()]

    def _list_msg(self) -> MissionRequestList:
        return MissionRequestList(target_system=self.peer.target_system, target_component=self.peer.target_component,
                                  mission_type=self.mission_type)

    def _request(self, seq: int) -> Message:
        cls = MissionRequestLegacy if self.legacy_requests else MissionRequestInt
        return cls(target_system=self.peer.target_system, target_component=self.peer.target_component, seq=seq,
                   mission_type=self.mission_type)

    def _finish(self) -> list[Message]:
        self._succeed(DownloadResult(items=tuple(self._items), legacy_seqs=frozenset(self._legacy)))
        return [self._ack(wire.MAV_MISSION_ACCEPTED)]

    def _on_count(self, msg: MissionCount, now: float) -> list[Message]:
        if self.state is State.RECEIVING_ITEMS:
            if msg.count != self._count_n:
                self._fail(MissionError(MissionErrorReason.PROTOCOL_ERROR,
                                        detail=f"vehicle changed the count from {self._count_n} to {msg.count} "
                                        "during the download"))
                return [self._ack(wire.MAV_MISSION_OPERATION_CANCELLED)]
            return []  # answer to a resent REQUEST_LIST
        self._count_n = msg.count
        if msg.count == 0:
            return self._finish()
        self.state = State.RECEIVING_ITEMS
        self._arm(now, reset_retries=True)
        return [self._request(0)]

    def _on_item(self, msg: MissionItemInt | MissionItemLegacy, now: float) -> list[Message]:
        item = msg.item
        expected = len(self._items)
        if item.seq != expected:
            self.log.append(f"ignored item {item.seq} while expecting {expected}")
            return []
        self._items.append(item)
        if isinstance(msg, MissionItemLegacy):
            self._legacy.add(item.seq)
        if len(self._items) == self._count_n:
            return self._finish()
        self._arm(now, reset_retries=True)
        return [self._request(len(self._items))]

    def _on_ack(self, msg: MissionAck, now: float) -> list[Message]:
        if msg.type == wire.MAV_MISSION_ACCEPTED:
            return []  # stray accept (e.g. of an earlier upload): not an answer to a download
        self._fail(MissionError(reason_for_ack(msg.type), ack_code=msg.type,
                                detail=f"vehicle refused the download: {wire.mission_result_name(msg.type)}"))
        return []

    def _on_timeout(self, _msg: None, now: float) -> list[Message]:
        if self.state is State.LIST_REQUESTED:
            return self._retry_or_fail(now, lambda: [self._list_msg()], "MISSION_REQUEST_LIST")
        seq = len(self._items)
        return self._retry_or_fail(now, lambda: [self._request(seq)], f"the request for item {seq}")

    TRANSITIONS = {
        (State.LIST_REQUESTED, MissionCount): _on_count,
        (State.LIST_REQUESTED, MissionAck): _on_ack,
        (State.LIST_REQUESTED, TIMEOUT): _on_timeout,
        (State.RECEIVING_ITEMS, MissionCount): _on_count,
        (State.RECEIVING_ITEMS, MissionItemInt): _on_item,
        (State.RECEIVING_ITEMS, MissionItemLegacy): _on_item,
        (State.RECEIVING_ITEMS, MissionAck): _on_ack,
        (State.RECEIVING_ITEMS, TIMEOUT): _on_timeout,
    }


# --------------------------------------------------------------------------------------------
# Clear


class ClearTransfer(Transfer):
    """MISSION_CLEAR_ALL -> MISSION_ACK. (MAVLink has no transaction id: a late accept of an
    earlier operation would be taken as this one's; verify with a download where it matters.)"""

    def _start(self, now: float) -> list[Message]:
        self.state = State.CLEAR_SENT
        self._arm(now, reset_retries=True)
        return [self._clear_msg()]

    def _clear_msg(self) -> MissionClearAll:
        return MissionClearAll(target_system=self.peer.target_system, target_component=self.peer.target_component,
                               mission_type=self.mission_type)

    def _on_ack(self, msg: MissionAck, now: float) -> list[Message]:
        if msg.type == wire.MAV_MISSION_ACCEPTED:
            self._succeed(None)
        else:
            self._fail(MissionError(reason_for_ack(msg.type), ack_code=msg.type,
                                    detail=f"vehicle refused to clear: {wire.mission_result_name(msg.type)}"))
        return []

    def _on_timeout(self, _msg: None, now: float) -> list[Message]:
        return self._retry_or_fail(now, lambda: [self._clear_msg()], "MISSION_CLEAR_ALL")

    TRANSITIONS = {
        (State.CLEAR_SENT, MissionAck): _on_ack,
        (State.CLEAR_SENT, TIMEOUT): _on_timeout,
    }


# --------------------------------------------------------------------------------------------
# Set current

COMMAND_ATTEMPTS_BEFORE_FALLBACK = 2  # unanswered DO_SET_MISSION_CURRENT before MISSION_SET_CURRENT


def next_nav_seq(items: Sequence[MissionItem] | None, seq: int) -> int:
    """The first navigation item (MAV_CMD_NAV_*, ids below 100) at or after ``seq``; ``seq``
    itself when there is none or ``items`` is unknown."""
    if not items:
        return seq
    for k in range(seq, len(items)):
        if items[k].command < 100:
            return k
    return seq


class SetCurrentTransfer(Transfer):
    """Make ``seq`` the active item: COMMAND_LONG(MAV_CMD_DO_SET_MISSION_CURRENT) answered by
    COMMAND_ACK, confirmed by a MISSION_CURRENT showing ``seq`` (requested with
    MAV_CMD_REQUEST_MESSAGE if it does not come by itself). Falls back to the older
    MISSION_SET_CURRENT when the command is UNSUPPORTED or unanswered twice. A MISSION_CURRENT
    showing ``seq`` confirms in any state (the ack may be lost).

    ``accept_through``: when ``seq`` is not a navigation item (e.g. a DO_CHANGE_SPEED), an
    autopilot executes it at once and reports the next navigation item as current (ArduPilot's
    MISSION_CURRENT shows the active nav command); any seq in ``[seq, accept_through]`` then
    confirms."""

    def __init__(self, seq: int, peer: Peer, timing: Timing = Timing(), *, accept_through: int | None = None) -> None:
        super().__init__(peer, timing, 0)
        if not 0 <= seq <= 65535:
            raise ValueError(f"seq must be 0..65535, got {seq}")
        self.seq = seq
        self.accept_through = seq if accept_through is None else max(seq, accept_through)
        self._confirmation = 0
        self._last_current: int | None = None
        self._accepted = False

    def _start(self, now: float) -> list[Message]:
        self.state = State.COMMAND_SENT
        self._arm(now, reset_retries=True)
        return [self._command()]

    def _command(self) -> CommandLong:
        msg = CommandLong(target_system=self.peer.target_system, target_component=self.peer.target_component,
                          command=wire.MAV_CMD_DO_SET_MISSION_CURRENT, confirmation=self._confirmation,
                          param1=float(self.seq), param2=0.0)
        self._confirmation = min(255, self._confirmation + 1)
        return msg

    def _legacy(self) -> MissionSetCurrent:
        return MissionSetCurrent(target_system=self.peer.target_system, target_component=self.peer.target_component,
                                 seq=self.seq)

    def _request_current(self) -> CommandLong:
        return CommandLong(target_system=self.peer.target_system, target_component=self.peer.target_component,
                           command=MAV_CMD_REQUEST_MESSAGE, param1=float(MissionCurrent.MSG_ID))

    def _on_current(self, msg: MissionCurrent, now: float) -> list[Message]:
        self._last_current = msg.seq
        if self.seq <= msg.seq <= self.accept_through:
            self._succeed(msg.seq)
        return []

    def _on_command_ack(self, msg: CommandAck, now: float) -> list[Message]:
        if msg.command != wire.MAV_CMD_DO_SET_MISSION_CURRENT:
            return []
        r = msg.result
        if r in (wire.MAV_RESULT_ACCEPTED, wire.MAV_RESULT_IN_PROGRESS):
            if self.state is State.COMMAND_SENT:
                self._accepted = True
                self.state = State.COMMAND_ACCEPTED
                self._arm(now, reset_retries=True)
                return [self._request_current()]
            return []
        if r == wire.MAV_RESULT_UNSUPPORTED:
            self.log.append("DO_SET_MISSION_CURRENT unsupported: falling back to MISSION_SET_CURRENT")
            self.state = State.LEGACY_SENT
            self._arm(now, reset_retries=True)
            return [self._legacy()]
        self._fail(MissionError(MissionErrorReason.DENIED, ack_code=r,
                                detail=f"vehicle refused to set item {self.seq} current: {wire.command_result_name(r)}"))
        return []

    def _on_timeout(self, _msg: None, now: float) -> list[Message]:
        if self.state is State.COMMAND_SENT:
            if self.retries + 1 >= COMMAND_ATTEMPTS_BEFORE_FALLBACK:
                def fallback() -> list[Message]:
                    self.log.append("DO_SET_MISSION_CURRENT unanswered: falling back to MISSION_SET_CURRENT")
                    self.state = State.LEGACY_SENT
                    return [self._legacy()]

                return self._retry_or_fail(now, fallback, "DO_SET_MISSION_CURRENT")
            return self._retry_or_fail(now, lambda: [self._command()], "DO_SET_MISSION_CURRENT")
        seen = "no MISSION_CURRENT seen" if self._last_current is None else f"vehicle reports item {self._last_current}"
        if self.state is State.COMMAND_ACCEPTED:
            return self._retry_or_fail(now, lambda: [self._request_current()],
                                       f"the request for MISSION_CURRENT showing item {self.seq} ({seen})",
                                       MissionErrorReason.NOT_CONFIRMED)
        reason = MissionErrorReason.NOT_CONFIRMED if (self._accepted or self._last_current is not None) \
            else MissionErrorReason.TIMEOUT
        return self._retry_or_fail(now, lambda: [self._legacy()],
                                   f"MISSION_SET_CURRENT to item {self.seq} ({seen})", reason)

    TRANSITIONS = {
        (State.COMMAND_SENT, MissionCurrent): _on_current,
        (State.COMMAND_SENT, CommandAck): _on_command_ack,
        (State.COMMAND_SENT, TIMEOUT): _on_timeout,
        (State.COMMAND_ACCEPTED, MissionCurrent): _on_current,
        (State.COMMAND_ACCEPTED, CommandAck): _on_command_ack,
        (State.COMMAND_ACCEPTED, TIMEOUT): _on_timeout,
        (State.LEGACY_SENT, MissionCurrent): _on_current,
        (State.LEGACY_SENT, TIMEOUT): _on_timeout,
    }


# --------------------------------------------------------------------------------------------
# Write plans: how to turn the vehicle's mission into the new one without truncating it


@dataclass(frozen=True, kw_only=True)
class WritePlan:
    """How an upload reaches the vehicle.

    ``full``: one MISSION_COUNT upload of the whole mission (PX4, whose uploads are atomic; any
    vehicle whose stored mission we do not know). Otherwise ``spans`` are partial writes
    (MISSION_WRITE_PARTIAL_LIST, inclusive ``(start, end)``), in the order given, and
    ``truncate`` says the new mission is shorter: after the spans are verified, one MISSION_COUNT
    upload of the (by then identical) new mission drops the surplus tail."""

    full: bool
    spans: tuple[tuple[int, int], ...] = ()
    truncate: bool = False

    @property
    def writes(self) -> int:
        return sum(e - s + 1 for s, e in self.spans)


def _runs(seqs: Sequence[int]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for k in seqs:
        if out and k == out[-1][1] + 1:
            out[-1] = (out[-1][0], k)
        else:
            out.append((k, k))
    return out


def plan_writes(
    base: Sequence[MissionItem] | None,
    target: Sequence[MissionItem],
    *,
    flavour: Flavour,
    flying_seq: int | None,
) -> WritePlan:
    """The writes that turn ``base`` (the mission the vehicle holds, None if unknown) into
    ``target`` on ArduPilot without ever truncating it under the vehicle (see
    :class:`UploadAndVerify`): only the items that differ by meaning (or are new) are written;
    those after the flown item ``flying_seq`` first (ascending, so new items append in order),
    then those before it, and the flown item itself last and only if it changes. Home (item 0)
    is never written. ArduPilot accepts a partial write ending at most at its current count
    (one item appended), so a run that grows the mission is split into one-item appends."""
    if flavour is not Flavour.ARDUPILOT or base is None or not base or not target:
        return WritePlan(full=True)
    m, n = len(base), len(target)
    changed = [i for i in range(1, n)
               if i >= m or item_difference(target[i], base[i]) is not None
               or target[i].autocontinue != base[i].autocontinue]
    c = flying_seq if flying_seq is not None and 0 <= flying_seq < m else None
    groups = [changed] if c is None else [[i for i in changed if i > c], [i for i in changed if i < c],
                                          [i for i in changed if i == c]]
    spans: list[tuple[int, int]] = []
    count = m
    count_before_last = m  # the vehicle's count when the last span starts
    for group in groups:
        for s, e in _runs(group):
            while s <= e:
                end = min(e, count)  # ArduPilot: end_index <= item count
                if spans and spans[-1][1] + 1 == s and end <= count_before_last:
                    spans[-1] = (spans[-1][0], end)  # contiguous and still ascending: one write
                else:
                    spans.append((s, end))
                    count_before_last = count
                count = max(count, end + 1)
                s = end + 1
    return WritePlan(full=False, spans=tuple(spans), truncate=n < m)


#: Failures of a partial write's first message that mean "not supported here" rather than "busy".
_PARTIAL_REFUSALS = frozenset({MissionErrorReason.TIMEOUT, MissionErrorReason.VEHICLE_ERROR,
                               MissionErrorReason.UNSUPPORTED})


class _Sequenced(Transfer):
    """A transfer that runs sub-transfers one after another (``self.sub``, the running one):
    messages and timeouts go to it, its deadline is ours, and ``_advance`` moves on once it is
    done."""

    sub: Transfer | None

    @property
    def deadline(self) -> float | None:  # type: ignore[override]
        return None if self.sub is None or self.done else self.sub.deadline

    @deadline.setter
    def deadline(self, value: float | None) -> None:
        pass  # derived from the running sub-transfer

    def receive(self, msg: Message, now: float) -> list[Message]:
        if self.done or self.sub is None:
            return []
        return self._count(self.sub.receive(msg, now) + self._advance(now))

    def poll(self, now: float) -> list[Message]:
        if self.done or self.sub is None:
            return []
        return self._count(self.sub.poll(now) + self._advance(now))

    def _advance(self, now: float) -> list[Message]:
        raise NotImplementedError


class WriteSteps(_Sequenced):
    """Run the partial writes of a :class:`WritePlan` one after the other (each an
    :class:`UploadTransfer` with a ``span``); fails with the first failing write. A write that
    timed out only waiting for its final MISSION_ACK (every item was requested) is not final:
    the next write starts and the verification download decides."""

    def __init__(self, items: Sequence[MissionItem], spans: Sequence[tuple[int, int]], peer: Peer,
                 timing: Timing = Timing()) -> None:
        super().__init__(peer, timing, 0)
        self.items = tuple(items)
        self.spans = tuple(spans)
        self.sub: UploadTransfer | None = None
        self._i = 0
        self.notes: list[str] = []
        self.refused_at_start = False  # failed before the vehicle requested any item of a write

    def _start(self, now: float) -> list[Message]:
        validate_mission(self.items, flavour=self.peer.flavour)
        self.state = State.RUNNING
        return self._next_step(now)

    def _next_step(self, now: float) -> list[Message]:
        if self._i >= len(self.spans):
            self._succeed(UploadResult(count=sum(e - s + 1 for s, e in self.spans), legacy_seqs=frozenset(),
                                       duplicates=0))
            return []
        self.sub = UploadTransfer(self.items, self.peer, self.timing, span=self.spans[self._i])
        self._i += 1
        return self.sub.start(now) + self._advance(now)

    def _advance(self, now: float) -> list[Message]:
        sub = self.sub
        if sub is None or not sub.done:
            return []
        err = sub.error
        if err is not None:
            if sub.final_ack_unknown:
                self.notes.append(f"no final MISSION_ACK for the {sub._what()} ({err.detail}); the download decides")
            else:
                self.refused_at_start = sub.state is State.FAILED and sub._next == sub._first
                self._fail(err)
                return []
        return self._next_step(now)

    def cancel(self, now: float, detail: str = "cancelled by us") -> list[Message]:
        if self.done:
            return []
        out = self.sub.cancel(now, detail) if self.sub is not None else []
        self._fail(MissionError(MissionErrorReason.CANCELLED, detail=detail))
        return self._count(out)


# --------------------------------------------------------------------------------------------
# Upload, verify, set current; restore on failure


@dataclass(frozen=True, kw_only=True)
class VerifiedUpload:
    items: tuple[MissionItem, ...]  # as sent (after flavour preparation)
    current_seq: int | None
    notes: tuple[str, ...] = ()
    plan: WritePlan | None = None  # how the mission was written


class Phase(enum.Enum):
    UPLOAD = "upload"
    VERIFY = "verify"
    SET_CURRENT = "set current"
    TRUNCATE = "truncate"
    RESTORE_DOWNLOAD = "restore download"
    RESTORE_UPLOAD = "restore upload"
    RESTORE_VERIFY = "restore verify"
    RESTORE_SET_CURRENT = "restore set current"
    RESTORE_TRUNCATE = "restore truncate"


_RESTORE_OF = {Phase.UPLOAD: Phase.RESTORE_UPLOAD, Phase.VERIFY: Phase.RESTORE_VERIFY,
               Phase.SET_CURRENT: Phase.RESTORE_SET_CURRENT, Phase.TRUNCATE: Phase.RESTORE_TRUNCATE}


class UploadAndVerify(_Sequenced):
    """Upload ``items``, download the mission back and compare it by meaning, and only then make
    ``current_seq`` active (if given): an unverified mission is never made current. On any
    failure, put ``last_known_good`` back (if given) the same way (write, verify, then
    ``restore_current_seq``); the transfer then fails with the *original* error, ``restored``
    telling whether the vehicle is back on the known-good mission.

    ``last_known_good`` is also taken as what the vehicle holds now, and ``vehicle_current_seq``
    (default ``restore_current_seq``) as the item it is flying; on ArduPilot they decide the
    writes (:func:`plan_writes`).

    Why an ArduPilot upload this way is safe to do under a flying vehicle: ArduPilot's uploads
    are not atomic, and MISSION_COUNT truncates the stored mission at once, so a plain upload of
    a mission shorter than the vehicle's current index (a restore after an avoidance) ends the
    mission on the spot, and any plain upload leaves old and new items mixed while it runs.
    Here MISSION_COUNT is never sent to a vehicle whose mission we know; instead:

    1. Only items that differ by meaning are written, in place, with MISSION_WRITE_PARTIAL_LIST,
       which never truncates. The item count never drops during this step, so the vehicle
       cannot run out of mission.
    2. Items after the flown one are written first, those before it next, the flown item last
       (at most one write to it, none if unchanged). So when the flown item changes, everything
       the vehicle can fly next already holds the new content: it never runs from a new item
       into a stale or half-written one. (Copter restarts its current command when the next
       nav commands change; with this order it restarts once, onto the complete new route.
       Plane keeps flying its loaded command until the set-current.)
    3. Verify by download (by meaning: :func:`compare_missions`).
    4. Shorter mission: if the flown item is beyond the new end, make ``current_seq`` (now
       verified) current first; then MISSION_COUNT(new length) truncates only the surplus
       tail, the prefix being identical already; its items are rewritten with the same content
       (a no-op in meaning) and verified again.
    5. Only then the set-current.

    A write that fails part-way leaves a known-consistent prefix: the restore starts by
    downloading what the vehicle holds and plans its writes from that. PX4 (atomic,
    double-buffered) and unknown vehicles get one plain upload, with PX4's ``current=1`` flag on
    the intended item (PX4 makes it active when it accepts the upload: it has checked the
    items itself, and not flagging it leaves a stale index).

    A timeout waiting only for the final MISSION_ACK (every item was requested) is not final:
    the verification download decides (the ack may simply have been lost).
    """

    def __init__(
        self,
        items: Sequence[MissionItem],
        peer: Peer,
        timing: Timing = Timing(),
        *,
        current_seq: int | None = None,
        last_known_good: Sequence[MissionItem] | None = None,
        restore_current_seq: int | None = None,
        vehicle_current_seq: int | None = None,
        restore_attempts: int = 2,
        phase_attempts: int = 2,
    ) -> None:
        super().__init__(peer, timing, 0)
        self.items = prepare_for_upload(items, flavour=peer.flavour, current_seq=current_seq)
        self.current_seq = current_seq
        self.last_known_good = None if last_known_good is None else prepare_for_upload(
            last_known_good, flavour=peer.flavour, current_seq=restore_current_seq)
        self.restore_current_seq = restore_current_seq
        self.restore_attempts = restore_attempts
        self.phase_attempts = phase_attempts
        self._phase_tries: dict[Phase, int] = {}
        self.phase = Phase.UPLOAD
        self.sub: Transfer | None = None
        self.phases_log: list[str] = []
        self._notes: list[str] = []
        self._original_error: MissionError | None = None
        self._restore_tries = 0
        # What we know the vehicle holds (None: unknown) and which item it flies.
        self._vehicle: tuple[MissionItem, ...] | None = self.last_known_good
        self._flying = vehicle_current_seq if vehicle_current_seq is not None else restore_current_seq
        # The job being run: forward (items) or restore (last_known_good).
        self._restoring = False
        self._target: tuple[MissionItem, ...] = self.items
        self._target_current: int | None = current_seq
        self._ops: list[str] = []
        self._op = ""
        self._plan: WritePlan | None = None
        self._current_done = False
        self._fell_back = False
        self.plans: list[WritePlan] = []  # every plan run, forward and restore (diagnostics, tests)

    def _start(self, now: float) -> list[Message]:
        validate_mission(self.items, flavour=self.peer.flavour)
        if self.current_seq is not None and not 0 <= self.current_seq < len(self.items):
            raise MissionError(MissionErrorReason.INVALID_MISSION,
                               detail=f"current_seq {self.current_seq} outside the {len(self.items)}-item mission")
        if self.last_known_good is not None:
            validate_mission(self.last_known_good, flavour=self.peer.flavour)
        self.state = State.RUNNING
        return self._plan_job(now)

    # -- job = plan + ops

    def _ph(self, phase: Phase) -> Phase:
        return _RESTORE_OF.get(phase, phase) if self._restoring else phase

    def _plan_job(self, now: float) -> list[Message]:
        target, cur = self._target, self._target_current
        plan = plan_writes(self._vehicle, target, flavour=self.peer.flavour, flying_seq=self._flying)
        self._plan = plan
        self.plans.append(plan)
        self._current_done = False
        ops: list[str] = []
        if plan.full or plan.spans:
            ops.append("write")
        if plan.truncate:
            ops.append("verify_prefix")
            if cur is not None and (self._flying is None or self._flying >= len(target)):
                ops.append("set_current")  # before the truncation would end the mission under it
            ops += ["truncate", "verify"]
        else:
            ops.append("verify")
        if cur is not None:
            ops.append("set_current")
        self._ops = ops
        return self._next_op(now)

    def _next_op(self, now: float) -> list[Message]:
        while self._ops:
            op = self._ops.pop(0)
            if op == "set_current" and self._current_done:
                continue
            return self._begin_op(op, now)
        self._job_succeeded()
        return []

    def _begin_op(self, op: str, now: float) -> list[Message]:
        self._op = op
        target = self._target
        if op == "write":
            assert self._plan is not None
            if self._plan.full:
                return self._begin(self._ph(Phase.UPLOAD), UploadTransfer(target, self.peer, self.timing), now)
            return self._begin(self._ph(Phase.UPLOAD), WriteSteps(target, self._plan.spans, self.peer, self.timing), now)
        if op == "truncate":
            return self._begin(self._ph(Phase.TRUNCATE), UploadTransfer(target, self.peer, self.timing), now)
        if op in ("verify", "verify_prefix"):
            return self._begin(self._ph(Phase.VERIFY), DownloadTransfer(self.peer, self.timing), now)
        if op == "download":
            return self._begin(Phase.RESTORE_DOWNLOAD, DownloadTransfer(self.peer, self.timing), now)
        if op == "set_current":
            seq = self._target_current
            assert seq is not None
            return self._begin(self._ph(Phase.SET_CURRENT),
                               SetCurrentTransfer(seq, self.peer, self.timing,
                                                  accept_through=next_nav_seq(target, seq)), now)
        raise AssertionError(op)  # pragma: no cover

    def _begin(self, phase: Phase, sub: Transfer, now: float) -> list[Message]:
        self._phase_tries[phase] = self._phase_tries.get(phase, 0) + 1
        self.phase = phase
        self.sub = sub
        self.phases_log.append(phase.value)
        out = sub.start(now)
        return out + self._advance(now)

    def cancel(self, now: float, detail: str = "cancelled by us") -> list[Message]:
        if self.done:
            return []
        out = self.sub.cancel(now, detail) if self.sub is not None else []
        self._fail(MissionError(MissionErrorReason.CANCELLED, detail=detail,
                                restored=None if self.last_known_good is None else False))
        return self._count(out)

    def _advance(self, now: float) -> list[Message]:
        """Move to the next step when the running sub-transfer has finished."""
        sub = self.sub
        if sub is None or not sub.done:
            return []
        op, err, ph = self._op, sub.error, self.phase
        if op == "download":
            if err is None:
                self._vehicle = sub.result.items
            else:
                self._notes.append(f"restore download failed ({err}); uploading the whole mission")
                self._vehicle = None
            return self._plan_job(now)
        if op in ("write", "truncate"):
            if isinstance(sub, WriteSteps):
                self._notes += sub.notes
            lost_final_ack = isinstance(sub, UploadTransfer) and sub.final_ack_unknown
            if err is None or lost_final_ack:
                if lost_final_ack:
                    self._notes.append(f"final MISSION_ACK not received ({err}); deciding by download")
                self._vehicle = None  # written, not yet verified
                return self._next_op(now)
            if (isinstance(sub, WriteSteps) and sub.refused_at_start
                    and err.reason in _PARTIAL_REFUSALS and not self._fell_back):
                # Not answered, or refused, before a single item was requested: a vehicle
                # without MISSION_WRITE_PARTIAL_LIST (or one whose item count is not what we
                # believed). Fall back to one plain upload, verified like any other.
                self._fell_back = True
                self._notes.append(f"partial write refused ({err}); falling back to a full upload")
                self._plan = WritePlan(full=True)
                self.plans.append(self._plan)
                self._ops = [op for op in self._ops if op not in ("verify_prefix", "truncate")]
                if "verify" not in self._ops:
                    self._ops.insert(0, "verify")
                return self._begin_op("write", now)
            self._vehicle = None  # part-written: unknown until downloaded
            return self._job_failed(err, now)
        if op in ("verify", "verify_prefix"):
            if err is not None and self._may_repeat(ph, err):
                return self._begin(ph, DownloadTransfer(self.peer, self.timing), now)
            if err is not None:
                self._vehicle = None
                return self._job_failed(MissionError(err.reason, ack_code=err.ack_code,
                                                     detail=f"verification download failed: {err.detail}"), now)
            got: DownloadResult = sub.result
            self._vehicle = got.items
            diff = compare_missions(self._target, got.items, flavour=self.peer.flavour, loose_seqs=got.legacy_seqs,
                                    prefix_only=op == "verify_prefix")
            if diff is not None:
                return self._job_failed(MissionError(MissionErrorReason.VERIFY_MISMATCH, detail=diff), now)
            return self._next_op(now)
        if op == "set_current":
            if err is None:
                self._current_done = True
                self._flying = self._target_current
                return self._next_op(now)
            if self._may_repeat(ph, err):
                return self._begin_op("set_current", now)
            return self._job_failed(err, now)
        raise AssertionError(op)  # pragma: no cover

    def _job_succeeded(self) -> None:
        if not self._restoring:
            self._succeed(VerifiedUpload(items=self.items, current_seq=self.current_seq, notes=tuple(self._notes),
                                         plan=self._plan))
            return
        assert self._original_error is not None
        self._fail(self._original_error.with_restored(True))

    def _job_failed(self, err: MissionError, now: float) -> list[Message]:
        if not self._restoring:
            return self._failure(err, now)
        if self.phase is Phase.RESTORE_SET_CURRENT:
            assert self._original_error is not None
            self._fail(self._original_error.with_restored(
                True, f"mission restored but setting item {self.restore_current_seq} failed: {err}"))
            return []
        return self._restore_again(now, f"{self.phase.value} failed: {err}")

    def _may_repeat(self, phase: Phase, err: MissionError) -> bool:
        """A set-current or verification step that only ran out of retries is tried again
        (the mission on the vehicle may well be right) up to ``phase_attempts`` times."""
        if err.reason not in (MissionErrorReason.TIMEOUT, MissionErrorReason.NOT_CONFIRMED):
            return False
        if self._phase_tries.get(phase, 0) >= self.phase_attempts:
            return False
        self._notes.append(f"{phase.value} repeated after: {err}")
        return True

    def _failure(self, err: MissionError, now: float) -> list[Message]:
        detail = f"{self.phase.value}: {err.detail}" if err.detail else self.phase.value
        self._original_error = MissionError(err.reason, ack_code=err.ack_code, detail=detail)
        if self.last_known_good is None:
            self._fail(self._original_error)
            return []
        return self._restore(now)

    def _restore(self, now: float) -> list[Message]:
        assert self.last_known_good is not None
        self._restore_tries += 1
        self._restoring = True
        self._target = self.last_known_good
        self._target_current = self.restore_current_seq
        if self._vehicle is None and self.peer.flavour is Flavour.ARDUPILOT:
            # Plan the restore from what the vehicle really holds now.
            self._ops = []
            self._op = "download"
            return self._begin(Phase.RESTORE_DOWNLOAD, DownloadTransfer(self.peer, self.timing), now)
        return self._plan_job(now)

    def _restore_again(self, now: float, why: str) -> list[Message]:
        self._notes.append(why)
        if self._restore_tries < self.restore_attempts:
            return self._restore(now)
        assert self._original_error is not None
        self._fail(self._original_error.with_restored(False, why))
        return []


__all__ = [
    "ClearTransfer", "DownloadResult", "DownloadTransfer", "Flavour", "MissionError", "MissionErrorReason",
    "Peer", "SetCurrentTransfer", "State", "Timing", "Transfer", "UploadAndVerify", "UploadResult",
    "UploadTransfer", "VerifiedUpload", "WritePlan", "WriteSteps", "compare_missions", "frames_equivalent",
    "alt_tolerance_m", "float32_ulp", "item_difference", "plan_writes", "prepare_for_upload", "reason_for_ack",
    "validate_mission",
]
