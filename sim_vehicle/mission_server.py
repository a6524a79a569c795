"""Sans-I/O autopilot side of the MAVLink mission protocol (our own implementation).

Drive it with received :class:`Msg` values and ``now`` (seconds on the *peer's* clock, i.e.
wall time: protocol timeouts concern the peer, not the simulated vehicle); it returns the
messages to send and exposes :meth:`next_deadline` for re-requests and cancellation.

What each flavour does was checked message by message against ArduPilot 4.7 SITL (Copter) and
PX4 1.16 SITL (SIH quad) with one wire-level script (``tests/differential``); the ArduPilot rules
follow ``MissionItemProtocol`` in the ArduPilot 4.7 source.

Upload (MISSION_COUNT -> item requests -> MISSION_ACK), both flavours:

- a missing item is re-requested after ``retry_s`` (ArduPilot 1 s, PX4 0.25 s); after
  ``timeout_s`` without progress (ArduPilot 8 s, PX4 5 s) the upload is cancelled with
  ``MAV_MISSION_OPERATION_CANCELLED`` (ArduPilot adds "Mission upload timeout").
- an unknown command gets ``MAV_MISSION_UNSUPPORTED`` and ends the upload (no STATUSTEXT).
  ``MAV_MISSION_UNSUPPORTED_FRAME``, ``INVALID_PARAM5_X``/``6_Y``/``7`` likewise; more than the
  storage limit: ``MAV_MISSION_NO_SPACE``.
- a MISSION_ACK from the uploader mid-transfer means it gave up: the upload ends.

ArduPilot flavour:

- items are requested with the legacy ``MISSION_REQUEST`` whatever the peer sends back.
- ``MISSION_COUNT`` truncates the stored mission at once and items are written as they arrive
  (not atomic). A different (system, component) sending ``MISSION_COUNT``, ``MISSION_CLEAR_ALL``,
  an item, or asking for a download while an upload is open gets ``MAV_MISSION_DENIED``; so does
  the uploader itself asking for a download. The uploader's new ``MISSION_COUNT`` restarts.
- an item whose seq is not the one requested (a duplicate too) gets
  ``MAV_MISSION_INVALID_SEQUENCE``; the transfer stays open and the re-request timer runs.
- a legacy ``MISSION_ITEM`` is accepted with the STATUSTEXT "got MISSION_ITEM; GCS should send
  MISSION_ITEM_INT" (to every link, once per upload); its coordinates are converted in float32
  (``int32(float32(deg) * 1e7f)``), losing up to ~0.7 m.
- "Flight plan received" goes only to the uploader (no STATUSTEXT at all on PX4).
- ``MISSION_WRITE_PARTIAL_LIST(start, end)``: rejected with ``MAV_MISSION_ERROR`` and the
  STATUSTEXT "Flight plan update rejected" (to every link) when ``start`` or ``end`` is beyond
  the stored count or ``end < start``; otherwise items ``start..end`` are requested and each
  replaces the stored item (or appends at the end); nothing is truncated; "Flight plan received"
  and ``MAV_MISSION_ACCEPTED`` at the end.
- a download request beyond the list is answered with ``MISSION_COUNT`` (to educate the peer)
  and ``MAV_MISSION_INVALID_SEQUENCE``; item 0 (home) can always be read.
- a downloaded item's ``current`` is 1 where its command id equals the current nav index (what
  ``MissionItemProtocol_Waypoints::get_item`` compares), i.e. practically never: read
  MISSION_CURRENT instead. MISSION_CLEAR_ALL leaves no items at all (home comes back with the
  next upload's item 0).

PX4 flavour:

- item requests use the dialect the peer last used: the legacy ``MISSION_REQUEST`` until it has
  sent a ``MISSION_ITEM_INT`` or ``MISSION_REQUEST_INT``, legacy again after a ``MISSION_ITEM``
  or ``MISSION_REQUEST``.
- uploads are buffered and replace the mission only on success (atomic).
- positionless commands must be in ``MAV_FRAME_MISSION``: anything else, and an ``_INT`` frame
  in a legacy ``MISSION_ITEM``, is refused (UNSUPPORTED / UNSUPPORTED_FRAME).
- another peer's ``MISSION_COUNT`` during an upload gets ``MAV_MISSION_ERROR``, its
  ``MISSION_CLEAR_ALL`` no answer; downloads are served meanwhile.
- a duplicate item (a resend that crossed the next request) is ignored; after the upload, a
  resend of its last item (the uploader lost the final ACK) is acked ``MAV_MISSION_ACCEPTED``
  again. ArduPilot answers that resend, like any item outside an upload, ``MAV_MISSION_ERROR``.
- ``MISSION_WRITE_PARTIAL_LIST`` is ignored; a download request beyond the list is not answered.
- ``MISSION_CURRENT.total`` is 65535 when there is no mission.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST(seq) ->
MISSION_ITEM_INT / MISSION_ITEM (ArduPilot frames without ``_INT`` in both; PX4 ``_INT`` frames
in MISSION_ITEM_INT and float frames in MISSION_ITEM).
Fence and rally plans are not stored: their download is empty, their upload unsupported.
Also MISSION_CLEAR_ALL (-> MISSION_ACK) and MISSION_SET_CURRENT (-> MISSION_CURRENT).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from companion.core.model import MAV_MISSION_TYPE_MISSION, MissionItem
from sim_vehicle import mission_store as ms
from sim_vehicle.messages import Msg, Peer, out
from sim_vehicle.vehicle_sim import VehicleSim

MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2
MAV_MISSION_TYPE_ALL = 255
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6

TIMINGS = {"ardupilot": (1.0, 8.0), "px4": (0.25, 5.0)}  # (retry_s, timeout_s)


@dataclass(kw_only=True)
class _Upload:
    peer: Peer
    count: int  # items expected in all (full upload) or the last seq + 1 (partial write)
    expected: int = 0
    last_progress_s: float = 0.0
    last_request_s: float = 0.0
    partial: bool = False  # ArduPilot MISSION_WRITE_PARTIAL_LIST
    warned_legacy: bool = False
    buffer: list[MissionItem] = field(default_factory=list)


def _f32_degE7(deg: float) -> float:
    """ArduPilot's MISSION_ITEM -> MISSION_ITEM_INT conversion, done in float32 arithmetic."""
    v = np.float32(deg) * np.float32(1e7)
    return int(v) / 1e7 if np.isfinite(v) else float(deg)


def item_from_fields(msg: Msg, flavour: str = "px4") -> MissionItem:
    """MISSION_ITEM_INT (degE7) or legacy MISSION_ITEM (float degrees) -> MissionItem."""
    f = msg.fields
    if msg.type == "MISSION_ITEM_INT":
        lat, lon = f["x"] / 1e7, f["y"] / 1e7
    elif flavour == "ardupilot":
        lat, lon = _f32_degE7(float(f["x"])), _f32_degE7(float(f["y"]))
    else:
        lat, lon = float(f["x"]), float(f["y"])
    return MissionItem(
        seq=int(f["seq"]), command=int(f["command"]), frame=int(f["frame"]), current=int(f["current"]),
        autocontinue=int(f["autocontinue"]), param1=float(f["param1"]), param2=float(f["param2"]),
        param3=float(f["param3"]), param4=float(f["param4"]), lat_deg=lat, lon_deg=lon, alt_m=float(f["z"]),
        mission_type=int(f.get("mission_type", 0)),
    )


def item_message(item: MissionItem, peer: Peer, *, legacy: bool, current: bool) -> Msg:
    frame = item.frame
    if legacy:
        frame = ms.FLOAT_FRAME.get(frame, frame)  # PX4 stores _INT frames; ArduPilot has none to map
    common = dict(
        target_system=peer[0], target_component=peer[1], seq=item.seq, frame=frame, command=item.command,
        current=1 if current else 0, autocontinue=item.autocontinue, param1=item.param1, param2=item.param2,
        param3=item.param3, param4=item.param4, z=item.alt_m, mission_type=item.mission_type,
    )
    if legacy:
        return out("MISSION_ITEM", peer, x=item.lat_deg, y=item.lon_deg, **common)
    return out("MISSION_ITEM_INT", peer, x=int(round(item.lat_deg * 1e7)), y=int(round(item.lon_deg * 1e7)), **common)


class MissionServer:
    """Autopilot side of the mission protocol for one vehicle (see the module doc)."""

    def __init__(self, sim: VehicleSim, *, system_id: int = 1, component_id: int = 1) -> None:
        self.sim = sim
        self.system_id = system_id
        self.component_id = component_id
        self.ardupilot = sim.flavour == "ardupilot"
        self.retry_s, self.timeout_s = TIMINGS[sim.flavour]
        self.__upload: _Upload | None = None
        self._int_peers: set[Peer] = set()  # PX4: peers whose last item was a MISSION_ITEM_INT
        # PX4's _transfer_seq outside a transfer: one past the last item it received or sent.
        # A late resend of that item (the uploader lost the final ACK) is acked ACCEPTED again.
        self._px4_transfer_seq = 0

    @property
    def _upload(self) -> _Upload | None:
        return self.__upload

    @_upload.setter
    def _upload(self, up: _Upload | None) -> None:
        # The vehicle learns when a transfer is open, so that the summary can say whether the
        # mission ran out under an upload (the ArduPilot non-atomic window).
        self.__upload = up
        self.sim.transfer_open = up is not None

    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    # ---------------------------------------------------------------- helpers

    def _ack(self, peer: Peer, result: int, mission_type: int = MAV_MISSION_TYPE_MISSION) -> Msg:
        return out("MISSION_ACK", peer, target_system=peer[0], target_component=peer[1], type=result, mission_type=mission_type)

    def _request(self, up: _Upload, now: float) -> Msg:
        up.last_request_s = now
        legacy = self.ardupilot or up.peer not in self._int_peers
        t = "MISSION_REQUEST" if legacy else "MISSION_REQUEST_INT"
        return out(t, up.peer, target_system=up.peer[0], target_component=up.peer[1], seq=up.expected,
                   mission_type=MAV_MISSION_TYPE_MISSION)

    def _text(self, text: str, severity: int = MAV_SEVERITY_INFO, peer: Peer | None = None) -> Msg:
        return out("STATUSTEXT", peer, severity=severity, text=text[:50])

    def mission_current(self, peer: Peer | None = None) -> Msg:
        sim = self.sim
        return out("MISSION_CURRENT", peer, seq=sim.current_seq, total=sim.store.reported_total,
                   mission_state=sim.mission_state, mission_mode=1 if sim.mode == "AUTO" else 0)

    def _fail(self, up: _Upload, result: int) -> list[Msg]:
        # Neither autopilot explains a refused item in a STATUSTEXT: the ACK code is all there is.
        self._upload = None  # ArduPilot: the items already written stay (non-atomic); PX4: discarded
        return [self._ack(up.peer, result)]

    def _busy_with_other(self, peer: Peer) -> bool:
        return self._upload is not None and self._upload.peer != peer

    # ---------------------------------------------------------------- entry points

    def handle(self, msg: Msg, now: float) -> list[Msg]:
        """Process one received message; returns the replies."""
        f = msg.fields
        if "target_system" in f and f["target_system"] not in (0, self.system_id):
            return []
        if "target_component" in f and f["target_component"] not in (0, self.component_id):
            return []
        peer = msg.source
        t = msg.type
        if not self.ardupilot and t in ("MISSION_ITEM_INT", "MISSION_REQUEST_INT", "MISSION_ITEM", "MISSION_REQUEST"):
            # PX4 answers in the dialect the peer last used (it starts with the legacy one)
            if t.endswith("_INT"):
                self._int_peers.add(peer)
            else:
                self._int_peers.discard(peer)
        if t == "MISSION_COUNT":
            return self._on_count(peer, int(f["count"]), int(f.get("mission_type", 0)), now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, peer, now)
        if t == "MISSION_WRITE_PARTIAL_LIST":
            return self._on_partial(peer, int(f["start_index"]), int(f["end_index"]), int(f.get("mission_type", 0)), now)
        if t == "MISSION_REQUEST_LIST":
            mt = int(f.get("mission_type", 0))
            if self.ardupilot and self._upload is not None:
                return [self._ack(peer, ms.MAV_MISSION_DENIED, mt)]
            n = self.sim.store.count if mt == MAV_MISSION_TYPE_MISSION else 0
            return [out("MISSION_COUNT", peer, target_system=peer[0], target_component=peer[1], count=n, mission_type=mt)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(peer, int(f["seq"]), int(f.get("mission_type", 0)), legacy=t == "MISSION_REQUEST")
        if t == "MISSION_ACK":
            up = self._upload
            if up is not None and up.peer == peer:
                self._upload = None
            return []  # otherwise the end of a download: nothing to do
        if t == "MISSION_CLEAR_ALL":
            mt = int(f.get("mission_type", 0))
            if self._busy_with_other(peer):
                return [self._ack(peer, ms.MAV_MISSION_DENIED, mt)] if self.ardupilot else []
            if mt in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
                self._upload = None
                self.sim.clear_mission()
            return [self._ack(peer, ms.MAV_MISSION_ACCEPTED, mt), self.mission_current()]
        if t == "MISSION_SET_CURRENT":
            ok = self.sim.set_current(int(f["seq"]))
            replies = [self.mission_current()]
            if not ok:
                replies.append(self._text(f"Mission set-current {int(f['seq'])} rejected: no such item", MAV_SEVERITY_WARNING, peer))
            return replies
        return []

    def poll(self, now: float) -> list[Msg]:
        """Timeouts: re-request a missing item, or cancel a stalled upload."""
        up = self._upload
        if up is None:
            return []
        if now - up.last_progress_s >= self.timeout_s:
            self._upload = None
            replies = [self._ack(up.peer, ms.MAV_MISSION_OPERATION_CANCELLED)]
            if self.ardupilot:
                replies.append(self._text("Mission upload timeout", MAV_SEVERITY_WARNING, up.peer))
            return replies
        if now - up.last_request_s >= self.retry_s:
            return [self._request(up, now)]
        return []

    def next_deadline(self) -> float | None:
        up = self._upload
        if up is None:
            return None
        return min(up.last_request_s + self.retry_s, up.last_progress_s + self.timeout_s)

    # ---------------------------------------------------------------- upload

    def _on_count(self, peer: Peer, count: int, mission_type: int, now: float) -> list[Msg]:
        if self._busy_with_other(peer):
            return [self._ack(peer, ms.MAV_MISSION_DENIED if self.ardupilot else ms.MAV_MISSION_ERROR, mission_type)]
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, ms.MAV_MISSION_UNSUPPORTED, mission_type)]
        if count > ms.MAX_ITEMS:
            self._upload = None
            return [self._ack(peer, ms.MAV_MISSION_NO_SPACE)]
        if count < 0:
            return [self._ack(peer, ms.MAV_MISSION_ERROR)]
        self._upload = None
        if count == 0:
            self.sim.clear_mission()
            self.sim.store.uploads += 1
            replies = [self._ack(peer, ms.MAV_MISSION_ACCEPTED), self.mission_current()]
            if self.ardupilot:
                replies.insert(0, self._text("Flight plan received", MAV_SEVERITY_INFO, peer))
            return replies
        up = _Upload(peer=peer, count=count, last_progress_s=now)
        self._upload = up
        self._px4_transfer_seq = 0
        if self.ardupilot:
            self.sim.begin_upload(count)
        return [self._request(up, now)]

    def _on_partial(self, peer: Peer, start: int, end: int, mission_type: int, now: float) -> list[Msg]:
        if not self.ardupilot:
            return []  # PX4 1.16 does not answer MISSION_WRITE_PARTIAL_LIST
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, ms.MAV_MISSION_UNSUPPORTED, mission_type)]
        if self._busy_with_other(peer):
            return [self._ack(peer, ms.MAV_MISSION_DENIED)]
        n = self.sim.store.count
        if start > n or end > n or end < start or start < 0:
            return [self._text("Flight plan update rejected", MAV_SEVERITY_WARNING),
                    self._ack(peer, ms.MAV_MISSION_ERROR)]
        up = _Upload(peer=peer, count=end + 1, expected=start, last_progress_s=now, partial=True)
        self._upload = up
        return [self._request(up, now)]

    def _check(self, item: MissionItem, legacy: bool) -> int:
        if self.ardupilot and item.seq == 0:
            return ms.MAV_MISSION_ACCEPTED  # home: accepted and ignored
        if not self.ardupilot:
            if legacy and item.frame in ms.FLOAT_FRAME:
                return ms.MAV_MISSION_UNSUPPORTED_FRAME  # an _INT frame in a float item
            positional = item.command in ms.NAV_COMMANDS and item.command != ms.MAV_CMD_NAV_RETURN_TO_LAUNCH
            if not positional and item.frame != ms.MAV_FRAME_MISSION:
                return ms.MAV_MISSION_UNSUPPORTED
            if legacy and item.frame in ms.INT_FRAME:
                item = dataclasses.replace(item, frame=ms.INT_FRAME[item.frame])
        return ms.check_item(item)

    def _on_item(self, msg: Msg, peer: Peer, now: float) -> list[Msg]:
        up = self._upload
        try:
            item = item_from_fields(msg, self.sim.flavour)
        except (KeyError, TypeError, ValueError):
            return [self._ack(peer, ms.MAV_MISSION_ERROR)]
        legacy = msg.type == "MISSION_ITEM"
        if up is None:
            if item.current == 2:
                return self._guided_item(item, peer)
            if not self.ardupilot and item.seq + 1 == self._px4_transfer_seq:
                return [self._ack(peer, ms.MAV_MISSION_ACCEPTED, item.mission_type)]
            # ArduPilot: any item outside an upload, its late last item included
            return [self._ack(peer, ms.MAV_MISSION_ERROR, item.mission_type)]
        if self.ardupilot:
            # MissionItemProtocol::handle_mission_item: the sequence check comes first
            if item.seq != up.expected:
                return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE, item.mission_type)]
            if up.peer != peer:
                return [self._ack(peer, ms.MAV_MISSION_DENIED, item.mission_type)]
        else:
            if up.peer != peer:
                return [self._ack(peer, ms.MAV_MISSION_DENIED, item.mission_type)]
            if item.seq < up.expected:
                return []  # a duplicate (a resend that crossed our request): ignored
            if item.seq > up.expected:
                return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE), self._request(up, now)]
        if item.mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE, item.mission_type)]
        replies: list[Msg] = []
        if legacy and self.ardupilot and not up.warned_legacy:
            up.warned_legacy = True
            replies.append(self._text("got MISSION_ITEM; GCS should send MISSION_ITEM_INT", MAV_SEVERITY_WARNING))
        result = self._check(item, legacy)
        if result != ms.MAV_MISSION_ACCEPTED:
            return replies + self._fail(up, result)
        up.last_progress_s = now
        if self.ardupilot:
            self.sim.write_item(item)
        else:
            if legacy and item.frame in ms.INT_FRAME:
                item = dataclasses.replace(item, frame=ms.INT_FRAME[item.frame])
            up.buffer.append(item)
        up.expected += 1
        self._px4_transfer_seq = up.expected
        if up.expected < up.count:
            return replies + [self._request(up, now)]
        self._upload = None
        if self.ardupilot:
            self.sim.finish_upload()
            replies += [self._text("Flight plan received", MAV_SEVERITY_INFO, peer), self._ack(peer, ms.MAV_MISSION_ACCEPTED)]
        else:
            self.sim.set_mission(up.buffer)
            replies.append(self._ack(peer, ms.MAV_MISSION_ACCEPTED))
        return replies + [self.mission_current()]

    def _guided_item(self, item: MissionItem, peer: Peer) -> list[Msg]:
        """ArduPilot's "fly to here": a MISSION_ITEM with current=2 outside an upload."""
        if item.frame not in ms.POSITION_FRAMES or not (math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg)):
            return [self._ack(peer, ms.MAV_MISSION_UNSUPPORTED_FRAME)]
        n, e, alt = self.sim.store.local_position(item)
        self.sim.guided_goto(n, e, alt)
        return [self._ack(peer, ms.MAV_MISSION_ACCEPTED)]

    # ---------------------------------------------------------------- download

    def _on_request(self, peer: Peer, seq: int, mission_type: int, *, legacy: bool) -> list[Msg]:
        if self.ardupilot and self._upload is not None:
            return [self._ack(peer, ms.MAV_MISSION_DENIED, mission_type)]
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        item = self.sim.store.item(seq)
        if item is None:
            if not self.ardupilot:
                return []  # PX4 outside a download transfer: silence
            return [out("MISSION_COUNT", peer, target_system=peer[0], target_component=peer[1],
                        count=self.sim.store.count, mission_type=mission_type),
                    self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE)]
        if self.ardupilot:
            # MissionItemProtocol_Waypoints::get_item compares the item's *command id* with the
            # current nav index, so "current" is 1 only where the two numbers happen to agree.
            current = item.command == self.sim.current_seq
        else:
            current = seq == self.sim.current_seq
        self._px4_transfer_seq = seq + 1
        return [item_message(item, peer, legacy=legacy, current=current)]
