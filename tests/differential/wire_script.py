"""One wire-level mission-protocol script, run unchanged against the bundled sim and a real SITL.

The client is plain pymavlink over UDP sockets bound to port 0 on loopback (no companion code).
:func:`run_script` performs a fixed sequence of exchanges (clear, upload, download, a late resend of
the last item, set-current, unsupported command, concurrent uploader, partial write, legacy item reply, out-of-range request)
and returns *normalised* answers: message types, seqs, ack codes, frames, coordinates in 1e-7 deg,
altitudes to the cm, current index, MISSION_CURRENT.total and the STATUSTEXT texts that matter.
The differential test requires the same answers from the sim and from the real autopilot, so
everything that legitimately varies between runs (timing, home altitude from the EKF, message
sequence numbers, telemetry) is left out of the record.

Run by hand: ``python -m tests.differential.wire_script HOST:PORT ardupilot|px4`` against a
sim-vehicle ``udpin`` link (prints the record as JSON).
"""

from __future__ import annotations

import json
import math
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

Addr = tuple[str, int]

# The shared test home (ArduPilot's CMAC field, as ArduPilot's own autotest uses).
HOME_LAT_DEG = -35.363261
HOME_LON_DEG = 149.165230
HOME_ALT_M = 584.0

MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_REQUEST_MESSAGE = 512
UNKNOWN_COMMAND = 5  # a MAV_CMD number no autopilot implements (a gap in common.xml)
MSG_MISSION_CURRENT = 42
MSG_HOME_POSITION = 242

#: STATUSTEXT texts that matter to a mission client (matched by prefix, case-insensitive).
TEXTS_THAT_MATTER = ("flight plan", "got mission_item", "mission", "only ", "wp", "waypoint", "item")
TEXTS_IGNORED = ("prearm", "[logger]", "arm:")

STEP_S = 2.0  # how long to wait for any single expected answer


class Link:
    """One MAVLink link: a UDP socket on 127.0.0.1 port 0, talking to ``remote`` (learned from
    the first datagram when None), as one (system, component)."""

    def __init__(self, system_id: int, component_id: int = 190, remote: Addr | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port: int = self.sock.getsockname()[1]
        self.remote = remote
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.target: tuple[int, int] | None = None  # the autopilot (sys, comp), from its HEARTBEAT
        self.texts: list[str] = []
        self._queue: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        if self.remote is None:
            raise RuntimeError("no remote address yet: wait for the autopilot first")
        self.sock.sendto(msg.pack(self.mav), self.remote)
        self.mav.seq = (self.mav.seq + 1) % 256

    def _pump(self, timeout_s: float) -> None:
        self.sock.settimeout(max(timeout_s, 0.001))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return
        if self.remote is None:
            self.remote = addr
        try:
            msgs = self.parser.parse_buffer(data) or []
        except mavlink2.MAVError:
            return
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                continue
            if t == "STATUSTEXT":
                self.texts.append(m.text)
            if t == "HEARTBEAT" and self.target is None and m.get_srcComponent() == 1:
                self.target = (m.get_srcSystem(), 1)
            self._queue.append(m)

    def recv(self, types: set[str] | str, timeout_s: float = STEP_S,
             where: Callable[[Any], bool] | None = None) -> Any | None:
        """The next message (from the autopilot) of one of ``types``; others are dropped."""
        if isinstance(types, str):
            types = {types}
        deadline = time.monotonic() + timeout_s
        while True:
            while self._queue:
                m = self._queue.pop(0)
                if self.target is not None and m.get_srcSystem() != self.target[0]:
                    continue
                if m.get_type() in types and (where is None or where(m)):
                    return m
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._pump(left)

    def drain(self, wait_s: float = 0.0) -> None:
        """Drop everything received so far (and for ``wait_s`` more)."""
        import select

        deadline = time.monotonic() + wait_s
        while True:
            self._queue.clear()
            left = deadline - time.monotonic()
            if left > 0:
                self._pump(left)
                continue
            if not select.select([self.sock], [], [], 0)[0]:
                self._queue.clear()
                return
            self._pump(0.001)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 0))  # GCS, MAV_AUTOPILOT_INVALID


@dataclass
class Ctx:
    flavour: str  # "ardupilot" | "px4"
    a: Link  # the operator's link (uploader)
    b: Link  # a second peer on another link
    record: dict[str, Any] = field(default_factory=dict)

    @property
    def ts(self) -> int:
        assert self.a.target is not None
        return self.a.target[0]


def wait_for_autopilot(link: Link, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while link.target is None and time.monotonic() < deadline:
        if link.remote is not None:
            link.heartbeat()
        link._pump(0.5)
    if link.target is None:
        raise TimeoutError("no HEARTBEAT from the autopilot")


def wait_for_home(link: Link, timeout_s: float) -> Any:
    """HOME_POSITION (requested once a second): ArduPilot sets home only once the EKF has an
    origin, and item 0 reads back as that home."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert link.target is not None
        link.send(link.mav.command_long_encode(link.target[0], 1, MAV_CMD_REQUEST_MESSAGE, 0,
                                               MSG_HOME_POSITION, 0, 0, 0, 0, 0, 0))
        m = link.recv("HOME_POSITION", 1.0)
        if m is not None and (m.latitude, m.longitude) != (0, 0):
            return m
    raise TimeoutError("no HOME_POSITION from the autopilot")


# ----------------------------------------------------------------------------- items


def offset(north_m: float, east_m: float) -> tuple[int, int]:
    """degE7 of a point north/east of the shared home (small-distance approximation: both sides
    receive the same integers, so the approximation does not matter)."""
    lat = HOME_LAT_DEG + north_m / 111_320.0
    lon = HOME_LON_DEG + east_m / (111_320.0 * math.cos(math.radians(HOME_LAT_DEG)))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


@dataclass(frozen=True)
class Item:
    command: int
    frame: int
    x: int = 0
    y: int = 0
    z: float = 0.0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def wp(north_m: float, east_m: float, alt_m: float, frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> Item:
    x, y = offset(north_m, east_m)
    if frame == MAV_FRAME_GLOBAL_INT:
        alt_m += HOME_ALT_M
    return Item(MAV_CMD_NAV_WAYPOINT, frame, x, y, alt_m)


def mission_one(flavour: str) -> list[Item]:
    """Takeoff, waypoints in relative and AMSL frames, a speed change; ArduPilot: home first."""
    items = [
        Item(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 30.0),
        wp(200, 0, 30),
        Item(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, params=(1.0, 8.0, -1.0, 0.0)),
        wp(200, 150, 40, MAV_FRAME_GLOBAL_INT),
        Item(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, *offset(0, 150), 30.0,
             (0.0, 0.0, 0.0, float("nan"))),  # NaN yaw: "keep heading"
    ]
    if flavour == "ardupilot":
        hx, hy = offset(0, 0)
        items.insert(0, Item(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_INT, hx, hy, HOME_ALT_M))
    return items


def first_seq(flavour: str) -> int:
    return 1 if flavour == "ardupilot" else 0


def item_int(link: Link, ts: int, seq: int, it: Item, current: int = 0) -> Any:
    return link.mav.mission_item_int_encode(ts, 1, seq, it.frame, it.command, current, 1, *it.params,
                                            it.x, it.y, it.z, 0)


def item_float(link: Link, ts: int, seq: int, it: Item) -> Any:
    return link.mav.mission_item_encode(ts, 1, seq, it.frame, it.command, 0, 1, *it.params,
                                        it.x / 1e7, it.y / 1e7, it.z, 0)


def _texts(link: Link, start: int) -> list[str]:
    return [t for t in link.texts[start:]
            if any(w in t.lower() for w in TEXTS_THAT_MATTER) and not t.lower().startswith(TEXTS_IGNORED)]


def _add_request(seen: list[str], m: Any) -> None:
    """Record a request; a repeat of the previous one (a timed re-request) is not recorded, as
    how many fit in a wait is timing, not protocol."""
    r = f"{m.get_type()} {m.seq}"
    if not seen or seen[-1] != r:
        seen.append(r)


def answer_requests(link: Link, ts: int, items: dict[int, Item], *, legacy: bool = False,
                    limit: int | None = None) -> tuple[list[str], Any | None]:
    """Answer item requests until a MISSION_ACK (or ``limit`` answers); returns the requests
    seen as ``"MISSION_REQUEST 3"`` strings and the ack."""
    seen: list[str] = []
    while True:
        m = link.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"})
        if m is None:
            return seen + ["<timeout>"], None
        if m.get_type() == "MISSION_ACK":
            return seen, m
        _add_request(seen, m)
        if limit is not None and len(seen) > limit:
            return seen, None
        it = items.get(m.seq)
        if it is None:
            continue
        link.send(item_float(link, ts, m.seq, it) if legacy else item_int(link, ts, m.seq, it))


def upload(ctx: Ctx, items: list[Item], *, legacy: bool = False, current_flag: int | None = None) -> dict[str, Any]:
    a, ts = ctx.a, ctx.ts
    a.drain()
    ctx.b.drain()
    t0, tb = len(a.texts), len(ctx.b.texts)
    a.send(a.mav.mission_count_encode(ts, 1, len(items), 0))
    table = dict(enumerate(items))

    def send_item(seq: int, it: Item) -> None:
        if legacy:
            a.send(item_float(a, ts, seq, it))
        else:
            a.send(item_int(a, ts, seq, it, current=1 if seq == current_flag else 0))

    seen: list[str] = []
    ack = None
    while True:
        m = a.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"})
        if m is None:
            seen.append("<timeout>")
            break
        if m.get_type() == "MISSION_ACK":
            ack = m
            break
        _add_request(seen, m)
        if m.seq in table:
            send_item(m.seq, table[m.seq])
    a.recv("STATUSTEXT", 0.7, where=lambda m: False)  # let trailing texts arrive
    ctx.b.recv("STATUSTEXT", 0.05, where=lambda m: False)
    return {"requests": seen, "ack": None if ack is None else int(ack.type),
            "texts_uploader": _texts(a, t0), "texts_other_link": _texts(ctx.b, tb)}


def norm_item(m: Any, flavour: str) -> dict[str, Any]:
    d: dict[str, Any] = {"type": m.get_type(), "seq": int(m.seq), "command": int(m.command), "frame": int(m.frame),
                         "current": int(m.current)}
    if m.get_type() == "MISSION_ITEM":
        x, y = float(m.x), float(m.y)
        d["x_degE7"], d["y_degE7"] = int(round(x * 1e7)), int(round(y * 1e7))
    else:
        d["x_degE7"], d["y_degE7"] = int(m.x), int(m.y)
    d["z_cm"] = int(round(m.z * 100))
    d["params"] = ["nan" if math.isnan(p) else round(float(p), 3) for p in (m.param1, m.param2, m.param3, m.param4)]
    if flavour == "ardupilot" and m.seq == 0:
        # home: where the EKF put it (SITL: within centimetres of --home); compare the meaning
        d["x_degE7"] = "home" if abs(int(d["x_degE7"]) - int(round(HOME_LAT_DEG * 1e7))) < 100 else d["x_degE7"]
        d["y_degE7"] = "home" if abs(int(d["y_degE7"]) - int(round(HOME_LON_DEG * 1e7))) < 100 else d["y_degE7"]
        d["z_cm"] = "home" if abs(m.z - HOME_ALT_M) < 5 else d["z_cm"]
    return d


def download(ctx: Ctx, *, legacy: bool = False) -> dict[str, Any]:
    a, ts = ctx.a, ctx.ts
    a.drain()
    a.send(a.mav.mission_request_list_encode(ts, 1, 0))
    c = a.recv({"MISSION_COUNT", "MISSION_ACK"})
    if c is None:
        return {"count": "<timeout>"}
    if c.get_type() == "MISSION_ACK":
        return {"count": f"ACK {c.type}"}
    items = []
    for seq in range(c.count):
        for _ in range(3):
            if legacy:
                a.send(a.mav.mission_request_encode(ts, 1, seq, 0))
            else:
                a.send(a.mav.mission_request_int_encode(ts, 1, seq, 0))
            m = a.recv({"MISSION_ITEM_INT", "MISSION_ITEM"}, where=lambda m, s=seq: m.seq == s)
            if m is not None:
                items.append(norm_item(m, ctx.flavour))
                break
        else:
            items.append({"seq": seq, "type": "<timeout>"})
    a.send(a.mav.mission_ack_encode(ts, 1, 0, 0))
    return {"count": int(c.count), "items": items}


def mission_current(ctx: Ctx) -> dict[str, Any]:
    a, ts = ctx.a, ctx.ts
    a.drain()
    a.send(a.mav.command_long_encode(ts, 1, MAV_CMD_REQUEST_MESSAGE, 0, MSG_MISSION_CURRENT, 0, 0, 0, 0, 0, 0))
    m = a.recv("MISSION_CURRENT")
    return {"seq": None, "total": None} if m is None else {"seq": int(m.seq), "total": int(m.total)}


def command(ctx: Ctx, cmd: int, *params: float) -> int | None:
    a, ts = ctx.a, ctx.ts
    p = list(params) + [0.0] * (7 - len(params))
    a.send(a.mav.command_long_encode(ts, 1, cmd, 0, *p))
    m = a.recv("COMMAND_ACK", where=lambda m: m.command == cmd)
    return None if m is None else int(m.result)


def clear(ctx: Ctx) -> int | None:
    a, ts = ctx.a, ctx.ts
    for _ in range(3):  # PX4 has been seen to ignore the first MISSION_CLEAR_ALL right after boot
        a.drain()
        a.send(a.mav.mission_clear_all_encode(ts, 1, 0))
        m = a.recv("MISSION_ACK")
        if m is not None:
            return int(m.type)
    return None


# ----------------------------------------------------------------------------- the script


def run_script(ctx: Ctx) -> dict[str, Any]:
    """The differential script; returns the normalised record (see the module doc)."""
    f = ctx.flavour
    r = ctx.record
    one = mission_one(f)
    k = first_seq(f)

    r["clear"] = {"ack": clear(ctx), "download": download(ctx), "mission_current": mission_current(ctx)}

    r["upload"] = upload(ctx, one)
    r["upload"]["download"] = download(ctx)
    r["upload"]["mission_current"] = mission_current(ctx)
    r["late_last_item"] = late_last_item(ctx, one)

    # DO_SET_MISSION_CURRENT on a DO item (ArduPilot moves on to the next nav item), out of
    # range; then the MISSION_SET_CURRENT message on a waypoint.
    r["set_current"] = {"ack": command(ctx, MAV_CMD_DO_SET_MISSION_CURRENT, k + 2),
                        "mission_current": mission_current(ctx),
                        "ack_out_of_range": command(ctx, MAV_CMD_DO_SET_MISSION_CURRENT, 40),
                        "after_out_of_range": mission_current(ctx)}
    ctx.a.drain()
    ctx.a.send(ctx.a.mav.mission_set_current_encode(ctx.ts, 1, k + 1))
    m = ctx.a.recv("MISSION_CURRENT", where=lambda m: m.seq == k + 1)
    r["set_current"]["mission_set_current_message"] = {"answered": m is not None, "then": mission_current(ctx)}

    # Uploading never moves the current index on ArduPilot; PX4 keeps it clamped (no flag).
    r["reupload_keeps_current"] = upload(ctx, one)
    r["reupload_keeps_current"]["mission_current"] = mission_current(ctx)

    # A command nobody implements, in the middle of a new 4-item mission.
    bad = one[: k + 1] + [Item(UNKNOWN_COMMAND, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, *offset(50, 50), 30.0)] + one[k + 1:k + 3]
    r["unsupported_command"] = upload(ctx, bad)
    r["unsupported_command"]["download"] = download(ctx)

    # A positionless command in a global frame (PX4 wants MAV_FRAME_MISSION).
    speed_global = [it if it.command != MAV_CMD_DO_CHANGE_SPEED else Item(it.command, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=it.params) for it in one]
    r["positionless_in_global_frame"] = upload(ctx, speed_global)
    r["positionless_in_global_frame"]["download"] = download(ctx)

    # Concurrent uploader: B starts while A's upload is open.
    r["concurrent"] = concurrent(ctx, one)
    r["concurrent"]["download"] = download(ctx)

    # Partial write of items k+1..k+2 (two new waypoints).
    r["partial_write"] = partial_write(ctx, k + 1, k + 2, [wp(300, 0, 50), wp(300, 300, 50)])
    r["partial_write"]["download"] = download(ctx)
    r["partial_write_out_of_range"] = partial_write(ctx, 30, 31, [wp(1, 1, 1), wp(1, 1, 1)])

    # Legacy MISSION_ITEM replies (float32 coordinates).
    r["legacy_items"] = upload(ctx, one, legacy=True)
    r["legacy_items"]["download"] = download(ctx)
    floats = [Item(it.command, {MAV_FRAME_GLOBAL_INT: 0, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 3}.get(it.frame, it.frame),
                   it.x, it.y, it.z, it.params) for it in one]
    r["legacy_items_float_frames"] = upload(ctx, floats, legacy=True)
    r["legacy_items_float_frames"]["download"] = download(ctx)
    r["legacy_download"] = download(ctx, legacy=True)

    # A download request beyond the list.
    r["request_out_of_range"] = request_out_of_range(ctx, 25)

    # Upload with the current flag on the last item (PX4 makes the flagged item current).
    r["current_flag"] = upload(ctx, one, current_flag=len(one) - 1)
    r["current_flag"]["mission_current"] = mission_current(ctx)

    r["final_clear"] = {"ack": clear(ctx), "mission_current": mission_current(ctx)}
    return r


def late_last_item(ctx: Ctx, items: list[Item]) -> dict[str, Any]:
    """The uploader resends the last item after the vehicle has finished the upload: what a
    client does when the final MISSION_ACK was lost on the way back. Records the vehicle's answer
    and whether the mission is still the one uploaded."""
    a, ts = ctx.a, ctx.ts
    a.drain()
    seq = len(items) - 1
    a.send(item_int(a, ts, seq, items[seq]))
    m = a.recv("MISSION_ACK", 1.0)
    return {"ack": None if m is None else int(m.type), "download": download(ctx)}


def concurrent(ctx: Ctx, items: list[Item]) -> dict[str, Any]:
    a, b, ts = ctx.a, ctx.b, ctx.ts
    a.drain()
    b.drain()
    a.send(a.mav.mission_count_encode(ts, 1, len(items), 0))
    first = a.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT"})
    out: dict[str, Any] = {"a_first_request": None if first is None else f"{first.get_type()} {first.seq}"}
    b.send(b.mav.mission_count_encode(ts, 1, 2, 0))
    m = b.recv({"MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"})
    out["b_count_answer"] = None if m is None else (f"ACK {m.type}" if m.get_type() == "MISSION_ACK" else f"{m.get_type()} {m.seq}")
    b.send(b.mav.mission_request_list_encode(ts, 1, 0))
    m = b.recv({"MISSION_ACK", "MISSION_COUNT"})
    out["b_request_list_answer"] = None if m is None else (f"ACK {m.type}" if m.get_type() == "MISSION_ACK" else "MISSION_COUNT")
    b.send(b.mav.mission_clear_all_encode(ts, 1, 0))
    m = b.recv("MISSION_ACK")
    out["b_clear_all_answer"] = None if m is None else int(m.type)
    if first is not None:
        a.send(item_int(a, ts, first.seq, items[first.seq]))
    seen, ack = answer_requests(a, ts, dict(enumerate(items)))
    out["a_requests_after"] = seen
    out["a_ack"] = None if ack is None else int(ack.type)
    return out


def partial_write(ctx: Ctx, start: int, end: int, items: list[Item]) -> dict[str, Any]:
    a, ts = ctx.a, ctx.ts
    a.drain()
    t0 = len(a.texts)
    a.send(a.mav.mission_write_partial_list_encode(ts, 1, start, end, 0))
    seen, ack = answer_requests(a, ts, {start + i: it for i, it in enumerate(items)}, limit=6)
    a.recv("STATUSTEXT", 0.5, where=lambda m: False)
    texts = [t for t in a.texts[t0:] if t.lower().startswith(TEXTS_THAT_MATTER + ("flight plan update",))]
    return {"requests": seen, "ack": None if ack is None else int(ack.type), "texts_uploader": texts}


def request_out_of_range(ctx: Ctx, seq: int) -> dict[str, Any]:
    a, ts = ctx.a, ctx.ts
    a.drain()
    a.send(a.mav.mission_request_int_encode(ts, 1, seq, 0))
    answers = []
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        m = a.recv({"MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT"}, max(0.01, deadline - time.monotonic()))
        if m is None:
            break
        answers.append(f"ACK {m.type}" if m.get_type() == "MISSION_ACK" else
                       (f"MISSION_COUNT {m.count}" if m.get_type() == "MISSION_COUNT" else f"ITEM {m.seq}"))
    return {"answers": answers}


def main(argv: list[str]) -> int:  # pragma: no cover - a manual tool
    host, port = argv[0].rsplit(":", 1)
    flavour = argv[1]
    a = Link(245, remote=(host, int(port)))
    b = Link(246, remote=(host, int(port)))
    try:
        for link in (a, b):
            wait_for_autopilot(link, 10)
        wait_for_home(a, 10)
        print(json.dumps(run_script(Ctx(flavour=flavour, a=a, b=b)), indent=1))
    finally:
        a.close()
        b.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
