"""Test doubles for the mission protocol: a scripted autopilot and a virtual-time pump.

``FakeAutopilot`` is written from ArduPilot 4.7's MissionItemProtocol behaviour (its source,
checked on its SITL): MISSION_COUNT truncates at once and items are stored as they arrive (not
atomic); MISSION_WRITE_PARTIAL_LIST replaces ``start..end`` in place, ``end`` at most the item
count (one append), MAV_MISSION_ERROR beyond; items are requested with the legacy
MISSION_REQUEST; altitudes are stored as whole cm truncated from a float32 product (80.2 m comes
back as 80.18999 m); the stored frame keeps only the altitude reference, so downloads report
5 -> 0, 6 -> 3, 11 -> 10, and commands without a position come back in frame 0 with x/y/z 0; a
missing item is re-requested after 1 s, the upload is cancelled after 8 s without an item, a
duplicate item is answered with MISSION_ACK(INVALID_SEQUENCE) and the transfer continues, item 0
downloads as the live home, uploading never moves the current index.

``flavour='px4'`` (PX4 1.16): uploads atomic (double-buffered), the first request legacy and
``_INT`` once an ITEM_INT arrived, a positionless command in a global frame refused with
UNSUPPORTED (old mission kept), the item flagged ``current=1`` becomes current, otherwise the
previous index clamped to the new length; no partial write.

``history`` records ``(t, mission, current_seq)`` after every change, so tests can check what
the vehicle held at every moment. It shares no code with companion.mavlink.mission_protocol.
"""

from __future__ import annotations

import heapq
import itertools
import random
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from companion.mavlink import codec
from companion.mavlink.codec import (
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
from companion.mavlink.mission_protocol import Flavour, Peer, Timing
from companion.core.model import MissionItem

VEHICLE_SYS, VEHICLE_COMP = 1, 1
OUR_SYS, OUR_COMP = 1, 196
HOME = MissionItem(seq=0, frame=0, lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)
# Independent of the protocol module on purpose: the NAV commands that carry a position.
_POSITIONAL = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 84, 85})
_AP_FRAME = {5: 0, 6: 3, 11: 10}  # ArduPilot keeps the altitude reference, not the _INT suffix


def waypoints(n: int, *, start_seq: int = 1, lat0: float = 47.397742, alt_m: float = 100.0) -> list[MissionItem]:
    return [
        MissionItem(seq=start_seq + i, lat_deg=lat0 + 0.001 * (i + 1), lon_deg=8.545594 + 0.0005 * i, alt_m=alt_m + i)
        for i in range(n)
    ]


def ardupilot_mission(n: int, **kw: float) -> list[MissionItem]:
    return [HOME] + waypoints(n, **kw)


def peer(flavour: Flavour = Flavour.ARDUPILOT) -> Peer:
    return Peer(own_system=OUR_SYS, own_component=OUR_COMP, target_system=VEHICLE_SYS,
                target_component=VEHICLE_COMP, flavour=flavour)


TIMING = Timing(step_timeout_s=1.5, max_retries=5)


def from_vehicle(cls: type, **fields) -> Message:
    """A message as the parser would deliver it from the vehicle to us."""
    extra = {}
    if "target_system" in cls.__dataclass_fields__:
        extra = {"target_system": OUR_SYS, "target_component": OUR_COMP}
    return cls(src_system=VEHICLE_SYS, src_component=VEHICLE_COMP, **extra, **fields)


def as_sent_by_us(msg: Message) -> Message:
    return replace(msg, src_system=OUR_SYS, src_component=OUR_COMP)


class FakeAutopilot:
    def __init__(
        self,
        *,
        flavour: str = "ardupilot",
        mission: list[MissionItem] | None = None,
        legacy_requests: bool | None = None,
        supports_set_current_cmd: bool = True,
        streams_mission_current: bool = False,
        corrupt_store: Callable[[MissionItem], MissionItem] | None = None,
        max_items: int = 700,
        supports_partial_write: bool = True,
    ) -> None:
        self.flavour = flavour
        self.mission: list[MissionItem] = list(mission if mission is not None else ([HOME] if flavour == "ardupilot" else []))
        # ArduPilot always requests with the legacy MISSION_REQUEST; PX4 until it saw an ITEM_INT.
        self.legacy_requests = (flavour == "ardupilot") if legacy_requests is None else legacy_requests
        self._seen_item_int = False
        self.legacy_items_received = 0  # float32 MISSION_ITEM replies (ArduPilot warns on each)
        self.history: list[tuple[float, tuple[MissionItem, ...], int]] = []
        self.partial_writes = 0
        self.counts_received = 0
        self.supports_set_current_cmd = supports_set_current_cmd
        self.streams_mission_current = streams_mission_current
        self.corrupt_store = corrupt_store
        self.max_items = max_items
        self.supports_partial_write = supports_partial_write  # False: ignores it (a minimal peer)
        self.current_seq = 1 if flavour == "ardupilot" else 0
        self.home = HOME
        self.uploads_completed = 0
        # upload state
        self.receiving = False
        self.request_i = 0
        self.request_last = -1
        self.staged: list[MissionItem] = []
        self.last_receive = 0.0
        self.last_request = 0.0
        self.peer_ids: tuple[int, int] | None = None
        self.deadline: float | None = None

    # ----------------------------------------------------------------- helpers
    def _to(self, cls: type, **fields) -> Message:
        assert self.peer_ids is not None
        extra = {}
        if "target_system" in cls.__dataclass_fields__:
            extra = {"target_system": self.peer_ids[0], "target_component": self.peer_ids[1]}
        return cls(src_system=VEHICLE_SYS, src_component=VEHICLE_COMP, **extra, **fields)

    def _request(self) -> Message:
        legacy = self.legacy_requests if self.flavour == "ardupilot" else (self.legacy_requests and not self._seen_item_int)
        cls = MissionRequestLegacy if legacy else MissionRequestInt
        return self._to(cls, seq=self.request_i)

    def _record(self, now: float) -> None:
        self.history.append((now, tuple(self.mission), self.current_seq))

    def _store_form(self, item: MissionItem) -> MissionItem:
        """What a download reports for an item as this autopilot stores it."""
        if self.flavour != "ardupilot":
            return item
        if item.command not in _POSITIONAL:
            return replace(item, frame=0, lat_deg=0.0, lon_deg=0.0, alt_m=0.0)
        # AP_Mission: int32 cm truncated from float32(z) * 100.0f, reported as cm * 0.01f (float32)
        cm = int(np.float32(item.alt_m) * np.float32(100.0))
        return replace(item, frame=_AP_FRAME.get(item.frame, item.frame), alt_m=float(np.float32(cm) * np.float32(0.01)))

    def _ack(self, code: int) -> Message:
        return self._to(MissionAck, type=code)

    def _deny(self, sender: tuple[int, int], code: int = codec.MAV_MISSION_DENIED) -> Message:
        return MissionAck(src_system=VEHICLE_SYS, src_component=VEHICLE_COMP, target_system=sender[0],
                          target_component=sender[1], type=code)

    def _stored(self, seq: int) -> MissionItem:
        if self.flavour == "ardupilot" and seq == 0:
            return replace(self.home, seq=0)
        return self.mission[seq]

    # ----------------------------------------------------------------- protocol
    def handle(self, msg: Message, now: float) -> list[Message]:
        if getattr(msg, "target_system", VEHICLE_SYS) not in (0, VEHICLE_SYS):
            return []
        sender = (msg.src_system, msg.src_component)
        t = type(msg)
        if t is MissionCount:
            if self.receiving and sender != self.peer_ids:
                self.peer_ids, saved = sender, self.peer_ids
                out = [self._ack(codec.MAV_MISSION_DENIED)]
                self.peer_ids = saved
                return out
            self.peer_ids = sender
            self.counts_received += 1
            if msg.count > self.max_items:
                return [self._ack(codec.MAV_MISSION_NO_SPACE)]
            if self.flavour == "ardupilot":
                self.mission = self.mission[: msg.count]  # truncates at once: not atomic
                self._record(now)
            self._seen_item_int = False
            self.staged = []
            if msg.count == 0:
                if self.flavour != "ardupilot":
                    self.mission = []
                self._record(now)
                self.uploads_completed += 1
                return [self._ack(codec.MAV_MISSION_ACCEPTED)]
            self.receiving = True
            self.request_i, self.request_last = 0, msg.count - 1
            self.last_receive = self.last_request = now
            self.deadline = now + 1.0
            return [self._request()]
        if t is MissionWritePartialList:
            if self.flavour != "ardupilot" or not self.supports_partial_write:
                return []  # not used on PX4 by the companion; ignore
            if self.receiving and sender != self.peer_ids:
                return [self._to(MissionAck, type=codec.MAV_MISSION_DENIED)]
            self.peer_ids = sender
            n = len(self.mission)
            if msg.start_index > n or msg.end_index > n or msg.end_index < msg.start_index:
                return [self._ack(codec.MAV_MISSION_ERROR)]  # "Flight plan update rejected"
            self.partial_writes += 1
            self.receiving = True
            self.request_i, self.request_last = msg.start_index, msg.end_index
            self.last_receive = self.last_request = now
            self.deadline = now + 1.0
            return [self._request()]
        if t in (MissionItemInt, MissionItemLegacy):
            self.peer_ids = sender if self.peer_ids is None else self.peer_ids
            if not self.receiving:
                # As the real autopilots answer (tests/differential, late_last_item): PX4 acks a
                # resend of the last item it received again; ArduPilot refuses any item outside
                # an upload, that resend included.
                if self.flavour != "ardupilot" and self.uploads_completed and msg.item.seq + 1 == self.request_i:
                    return [self._ack(codec.MAV_MISSION_ACCEPTED)]
                return [self._ack(codec.MAV_MISSION_ERROR)]
            if t is MissionItemInt:
                self._seen_item_int = True
            else:
                self.legacy_items_received += 1
            item = msg.item
            if item.seq != self.request_i:
                return [self._ack(codec.MAV_MISSION_INVALID_SEQUENCE)]
            if sender != self.peer_ids:
                return [self._to(MissionAck, type=codec.MAV_MISSION_DENIED)]
            if t is MissionItemLegacy:  # the vehicle stores degE7 integers
                item = replace(item, lat_deg=round(item.lat_deg * 1e7) / 1e7, lon_deg=round(item.lon_deg * 1e7) / 1e7)
            if self.corrupt_store is not None:
                item = self.corrupt_store(item)
            if self.flavour == "ardupilot":
                item = self._store_form(item)
                if item.seq < len(self.mission):
                    self.mission[item.seq] = item
                elif item.seq == len(self.mission):
                    self.mission.append(item)
                else:
                    self.receiving = False
                    self.deadline = None
                    return [self._ack(codec.MAV_MISSION_ERROR)]
                self._record(now)
            else:
                if item.command not in _POSITIONAL and item.frame != 2:
                    self.receiving = False  # atomic: the old mission stays
                    self.deadline = None
                    return [self._ack(codec.MAV_MISSION_UNSUPPORTED)]
                self.staged.append(item)
            self.last_receive = self.last_request = now
            self.request_i += 1
            if self.request_i > self.request_last:
                self.receiving = False
                self.deadline = None
                if self.flavour != "ardupilot":
                    self.mission = self.staged
                    cur = [it.seq for it in self.mission if it.current == 1]
                    if cur:
                        self.current_seq = cur[0]
                    else:
                        self.current_seq = max(0, min(self.current_seq, len(self.mission) - 1))
                    self._record(now)
                self.uploads_completed += 1
                return [self._ack(codec.MAV_MISSION_ACCEPTED)]
            self.deadline = now + 1.0
            return [self._request()]
        if t is MissionRequestList:
            if self.receiving:  # denied to the asker; the upload's peer stays who it was
                return [self._deny(sender)]
            self.peer_ids = sender
            return [self._to(MissionCount, count=len(self.mission))]
        if t in (MissionRequestInt, MissionRequestLegacy):
            if self.receiving:
                return [self._deny(sender)]
            self.peer_ids = sender
            if msg.seq >= len(self.mission):
                return [self._ack(codec.MAV_MISSION_INVALID_SEQUENCE)]
            item = self._stored(msg.seq)
            if t is MissionRequestLegacy:
                return [self._to(MissionItemLegacy, item=item)]
            return [self._to(MissionItemInt, item=item)]
        if t is MissionAck:
            return []
        if t is MissionClearAll:
            if self.receiving:
                return [self._deny(sender, codec.MAV_MISSION_ERROR)]
            self.peer_ids = sender
            self.mission = self.mission[:1] if self.flavour == "ardupilot" else []
            return [self._ack(codec.MAV_MISSION_ACCEPTED)]
        if t is CommandLong:
            self.peer_ids = sender
            if msg.command == codec.MAV_CMD_DO_SET_MISSION_CURRENT:
                if not self.supports_set_current_cmd:
                    return [self._to(CommandAck, command=msg.command, result=codec.MAV_RESULT_UNSUPPORTED)]
                seq = int(msg.param1)
                if seq >= len(self.mission):
                    return [self._to(CommandAck, command=msg.command, result=codec.MAV_RESULT_DENIED)]
                self.current_seq = seq
                self._record(now)
                out = [self._to(CommandAck, command=msg.command, result=codec.MAV_RESULT_ACCEPTED)]
                if self.streams_mission_current:
                    out.append(self._current())
                return out
            if msg.command == 512 and int(msg.param1) == MissionCurrent.MSG_ID:
                return [self._to(CommandAck, command=512, result=codec.MAV_RESULT_ACCEPTED), self._current()]
            return [self._to(CommandAck, command=msg.command, result=codec.MAV_RESULT_UNSUPPORTED)]
        if t is MissionSetCurrent:
            self.peer_ids = sender
            if msg.seq < len(self.mission):
                self.current_seq = msg.seq
                self._record(now)
            return [self._current()]
        return []

    def _current(self) -> Message:
        total = max(0, len(self.mission) - (1 if self.flavour == "ardupilot" else 0))
        return MissionCurrent(src_system=VEHICLE_SYS, src_component=VEHICLE_COMP, seq=self.current_seq, total=total)

    def poll(self, now: float) -> list[Message]:
        if not self.receiving or self.deadline is None or now < self.deadline:
            return []
        if now - self.last_receive > 8.0:
            self.receiving = False
            self.deadline = None
            return [self._ack(codec.MAV_MISSION_OPERATION_CANCELLED)]
        self.last_request = now
        self.deadline = now + 1.0
        return [self._request()]


class Pump:
    """Runs one transfer against a FakeAutopilot in virtual time, with seeded loss.

    ``loss_up``/``loss_down``: probability that a message to/from the vehicle is lost."""

    def __init__(self, vehicle: FakeAutopilot, *, loss_up: float = 0.0, loss_down: float = 0.0, seed: int = 0,
                 latency_s: float = 0.02, drop_up: Callable[[Message], bool] | None = None,
                 drop_down: Callable[[Message], bool] | None = None) -> None:
        self.vehicle = vehicle
        self.rng = random.Random(seed)
        self.loss_up, self.loss_down = loss_up, loss_down
        self.latency_s = latency_s
        self.drop_up, self.drop_down = drop_up, drop_down
        self.sent_up: list[Message] = []
        self.sent_down: list[Message] = []
        self._q: list[tuple[float, int, str, Message]] = []
        self._tie = itertools.count()

    def _push(self, now: float, direction: str, msgs: list[Message]) -> None:
        for m in msgs:
            if direction == "up":
                m = as_sent_by_us(m)
                self.sent_up.append(m)
                if (self.drop_up and self.drop_up(m)) or self.rng.random() < self.loss_up:
                    continue
            else:
                self.sent_down.append(m)
                if (self.drop_down and self.drop_down(m)) or self.rng.random() < self.loss_down:
                    continue
            heapq.heappush(self._q, (now + self.latency_s, next(self._tie), direction, m))

    def run(self, transfer, *, t0: float = 0.0, limit_s: float = 600.0):
        now = t0
        self._push(now, "up", transfer.start(now))
        while not transfer.done:
            candidates = [t for t in (transfer.deadline, self.vehicle.deadline) if t is not None]
            if self._q:
                candidates.append(self._q[0][0])
            assert candidates, "deadlock: nothing scheduled and transfer not done"
            now = max(now, min(candidates))
            assert now - t0 < limit_s, "transfer ran past the time limit"
            while self._q and self._q[0][0] <= now:
                _, _, direction, m = heapq.heappop(self._q)
                if direction == "up":
                    self._push(now, "down", self.vehicle.handle(m, now))
                else:
                    self._push(now, "up", transfer.receive(m, now))
                if transfer.done:
                    break
            if transfer.done:
                break
            self._push(now, "down", self.vehicle.poll(now))
            if transfer.deadline is not None and now >= transfer.deadline:
                self._push(now, "up", transfer.poll(now))
        # let in-flight messages (final acks) reach the vehicle
        while self._q:
            t, _, direction, m = heapq.heappop(self._q)
            if direction == "up":
                self.vehicle.handle(m, t)
        return now - t0
