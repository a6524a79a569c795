"""Sans-I/O autopilot side of the MAVLink mission protocol (our own implementation).

Drive it with received :class:`Msg` values and ``now`` (seconds on the *peer's* clock, i.e.
wall time: protocol timeouts concern the peer, not the simulated vehicle); it returns the
messages to send and exposes :meth:`next_deadline` for re-requests and cancellation.

Upload (MISSION_COUNT -> MISSION_REQUEST_INT(seq)... -> MISSION_ACK):

- one upload at a time; a MISSION_COUNT from a second peer while one is in progress gets
  ``MAV_MISSION_DENIED`` (the first carries on); the same peer sending a new MISSION_COUNT
  restarts its upload.
- a missing item is re-requested after ``retry_s`` (ArduPilot ~1 s, PX4 0.25 s); after
  ``timeout_s`` without progress (ArduPilot 8 s, PX4 5 s) the upload is cancelled with
  ``MAV_MISSION_OPERATION_CANCELLED`` and a STATUSTEXT.
- an item ahead of the expected seq gets ``MAV_MISSION_INVALID_SEQUENCE`` and the transfer stays
  open (the expected item is requested again); a duplicate of an item already stored (a resend
  that crossed our next request) is ignored and the expected item re-requested.
- an item whose command cannot be flown gets ``MAV_MISSION_UNSUPPORTED``, an unsupported frame
  ``MAV_MISSION_UNSUPPORTED_FRAME``, bad coordinates ``MAV_MISSION_INVALID_PARAM5_X``/``6_Y``/``7``;
  each ends the upload. More than the storage limit: ``MAV_MISSION_NO_SPACE``.
- a MISSION_ACK from the uploader mid-transfer means it gave up: the upload ends.
- ArduPilot flavour: not atomic (see ``mission_store``); what was written stays written when
  an upload fails. PX4 flavour: items are buffered and replace the mission only on success.
- legacy peers: MISSION_ITEM (float lat/lon) is accepted; once a peer answers with MISSION_ITEM
  we request with legacy MISSION_REQUEST too.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST(seq) ->
MISSION_ITEM_INT / MISSION_ITEM; a seq beyond the list gets MAV_MISSION_INVALID_SEQUENCE.
Fence and rally plans are not stored: their download is empty, their upload unsupported.
Also MISSION_CLEAR_ALL (-> MISSION_ACK) and MISSION_SET_CURRENT (-> MISSION_CURRENT).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.model import MAV_MISSION_TYPE_MISSION, MissionItem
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
    count: int
    expected: int = 0
    legacy: bool = False
    last_progress_s: float = 0.0
    last_request_s: float = 0.0
    buffer: list[MissionItem] = field(default_factory=list)


def item_from_fields(msg: Msg) -> MissionItem:
    """MISSION_ITEM_INT (degE7) or legacy MISSION_ITEM (float degrees) -> MissionItem."""
    f = msg.fields
    if msg.type == "MISSION_ITEM_INT":
        lat, lon = f["x"] / 1e7, f["y"] / 1e7
    else:
        lat, lon = float(f["x"]), float(f["y"])
    return MissionItem(
        seq=int(f["seq"]), command=int(f["command"]), frame=int(f["frame"]), current=int(f["current"]),
        autocontinue=int(f["autocontinue"]), param1=float(f["param1"]), param2=float(f["param2"]),
        param3=float(f["param3"]), param4=float(f["param4"]), lat_deg=lat, lon_deg=lon, alt_m=float(f["z"]),
        mission_type=int(f.get("mission_type", 0)),
    )


def item_message(item: MissionItem, peer: Peer, *, legacy: bool, current: bool) -> Msg:
    common = dict(
        target_system=peer[0], target_component=peer[1], seq=item.seq, frame=item.frame, command=item.command,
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
        self.retry_s, self.timeout_s = TIMINGS[sim.flavour]
        self._upload: _Upload | None = None
        self._legacy_peers: set[Peer] = set()

    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    # ---------------------------------------------------------------- helpers

    def _ack(self, peer: Peer, result: int, mission_type: int = MAV_MISSION_TYPE_MISSION) -> Msg:
        return out("MISSION_ACK", peer, target_system=peer[0], target_component=peer[1], type=result, mission_type=mission_type)

    def _request(self, up: _Upload, now: float) -> Msg:
        up.last_request_s = now
        t = "MISSION_REQUEST" if up.legacy else "MISSION_REQUEST_INT"
        return out(t, up.peer, target_system=up.peer[0], target_component=up.peer[1], seq=up.expected,
                   mission_type=MAV_MISSION_TYPE_MISSION)

    def _text(self, text: str, severity: int = MAV_SEVERITY_INFO, peer: Peer | None = None) -> Msg:
        return out("STATUSTEXT", peer, severity=severity, text=text[:50])

    def mission_current(self, peer: Peer | None = None) -> Msg:
        sim = self.sim
        return out("MISSION_CURRENT", peer, seq=sim.current_seq, total=sim.store.total,
                   mission_state=sim.mission_state, mission_mode=1 if sim.mode == "AUTO" else 0)

    def _fail(self, up: _Upload, result: int, why: str) -> list[Msg]:
        self._upload = None  # ArduPilot: the items already written stay (non-atomic); PX4: discarded
        return [self._ack(up.peer, result), self._text(f"Mission upload failed: {why}", MAV_SEVERITY_WARNING, up.peer)]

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
        if t == "MISSION_COUNT":
            return self._on_count(peer, int(f["count"]), int(f.get("mission_type", 0)), now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, peer, now)
        if t == "MISSION_REQUEST_LIST":
            mt = int(f.get("mission_type", 0))
            n = self.sim.store.count if mt == MAV_MISSION_TYPE_MISSION else 0
            return [out("MISSION_COUNT", peer, target_system=peer[0], target_component=peer[1], count=n, mission_type=mt)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(peer, int(f["seq"]), int(f.get("mission_type", 0)), legacy=t == "MISSION_REQUEST")
        if t == "MISSION_ACK":
            up = self._upload
            if up is not None and up.peer == peer:
                self._upload = None
                return [self._text("Mission upload cancelled by peer", MAV_SEVERITY_WARNING, peer)]
            return []  # the end of a download: nothing to do
        if t == "MISSION_CLEAR_ALL":
            mt = int(f.get("mission_type", 0))
            if self._upload is not None and self._upload.peer != peer:
                return [self._ack(peer, ms.MAV_MISSION_DENIED, mt)]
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
            return [self._ack(up.peer, ms.MAV_MISSION_OPERATION_CANCELLED),
                    self._text("Mission upload timeout", MAV_SEVERITY_WARNING, up.peer)]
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
        if self._upload is not None and self._upload.peer != peer:
            return [self._ack(peer, ms.MAV_MISSION_DENIED, mission_type)]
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
            return [self._ack(peer, ms.MAV_MISSION_ACCEPTED), self.mission_current()]
        up = _Upload(peer=peer, count=count, legacy=peer in self._legacy_peers, last_progress_s=now)
        self._upload = up
        if self.sim.flavour == "ardupilot":
            self.sim.begin_upload(count)
        return [self._request(up, now)]

    def _on_item(self, msg: Msg, peer: Peer, now: float) -> list[Msg]:
        up = self._upload
        try:
            item = item_from_fields(msg)
        except (KeyError, TypeError, ValueError):
            return [self._ack(peer, ms.MAV_MISSION_ERROR)]
        if up is None or up.peer != peer:
            if item.current == 2:
                return self._guided_item(item, peer)
            return [self._ack(peer, ms.MAV_MISSION_DENIED if up is not None else ms.MAV_MISSION_ERROR, item.mission_type)]
        if item.mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE, item.mission_type)]
        if msg.type == "MISSION_ITEM" and not up.legacy:
            up.legacy = True
            self._legacy_peers.add(peer)
        if item.seq < up.expected:
            return [self._request(up, now)]  # a duplicate: ask again for what we need
        if item.seq > up.expected:
            return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE), self._request(up, now)]
        is_home = self.sim.flavour == "ardupilot" and item.seq == 0
        result = ms.MAV_MISSION_ACCEPTED if is_home else ms.check_item(item)
        if result != ms.MAV_MISSION_ACCEPTED:
            why = {
                ms.MAV_MISSION_UNSUPPORTED: f"item {item.seq}: command {item.command} not supported",
                ms.MAV_MISSION_UNSUPPORTED_FRAME: f"item {item.seq}: frame {item.frame} not supported",
            }.get(result, f"item {item.seq}: invalid coordinates")
            return self._fail(up, result, why)
        up.last_progress_s = now
        if self.sim.flavour == "ardupilot":
            self.sim.write_item(item)
        else:
            up.buffer.append(item)
        up.expected += 1
        if up.expected < up.count:
            return [self._request(up, now)]
        self._upload = None
        if self.sim.flavour == "ardupilot":
            self.sim.finish_upload()
        else:
            self.sim.set_mission(up.buffer)
        return [self._ack(peer, ms.MAV_MISSION_ACCEPTED), self._text("Flight plan received", MAV_SEVERITY_INFO, peer),
                self.mission_current()]

    def _guided_item(self, item: MissionItem, peer: Peer) -> list[Msg]:
        """ArduPilot's "fly to here": a MISSION_ITEM with current=2 outside an upload."""
        if item.frame not in ms.POSITION_FRAMES or not (math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg)):
            return [self._ack(peer, ms.MAV_MISSION_UNSUPPORTED_FRAME)]
        n, e, alt = self.sim.store.local_position(item)
        self.sim.guided_goto(n, e, alt)
        return [self._ack(peer, ms.MAV_MISSION_ACCEPTED)]

    # ---------------------------------------------------------------- download

    def _on_request(self, peer: Peer, seq: int, mission_type: int, *, legacy: bool) -> list[Msg]:
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        item = self.sim.store.item(seq)
        if item is None:
            return [self._ack(peer, ms.MAV_MISSION_INVALID_SEQUENCE)]
        return [item_message(item, peer, legacy=legacy, current=seq == self.sim.current_seq)]
