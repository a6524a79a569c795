"""A plain pymavlink ground station for the real-autopilot lane.

Deliberately independent of the companion's own protocol client: it is the yardstick. It
uploads the operator's mission with MISSION_ITEM_INT, downloads it back, sets modes, arms,
injects ADS-B traffic, and records what the autopilot reports about itself
(GLOBAL_POSITION_INT, its simulated truth), STATUSTEXT and mission progress.
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

# Frames that mean the same altitude reference; ArduPilot reports 6 back as 3, 5 as 0, 11 as 10.
_FRAME_MEANING = {0: "global", 5: "global", 3: "relative", 6: "relative", 10: "terrain", 11: "terrain", 2: "mission"}


class GcsError(RuntimeError):
    """A ground-station step the harness needs did not complete (names the step)."""


@dataclass(frozen=True, kw_only=True)
class Item:
    """One mission item as the wire carries it (MISSION_ITEM_INT): lat/lon in 1e-7 deg, alt in m."""

    command: int
    frame: int = 6
    x: int = 0
    y: int = 0
    z: float = 0.0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: int = 1

    def same_meaning(self, other: "Item") -> bool:
        """Equal by meaning: frame family, command, position to 1e-7 deg, altitude to the cm,
        params with NaN == NaN."""
        def same(a: float, b: float) -> bool:
            return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-3

        return (self.command == other.command
                and _FRAME_MEANING.get(self.frame, self.frame) == _FRAME_MEANING.get(other.frame, other.frame)
                and self.x == other.x and self.y == other.y and abs(self.z - other.z) <= 0.01
                and all(same(getattr(self, p), getattr(other, p)) for p in ("param1", "param2", "param3", "param4")))


@dataclass(frozen=True, kw_only=True)
class Fix:
    """One GLOBAL_POSITION_INT: autopilot time (s), position, NED velocity (m/s)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float


@dataclass
class Record:
    """Everything the ground station heard that a test judges on."""

    fixes: list[Fix] = field(default_factory=list)
    statustext: list[tuple[float, int, str]] = field(default_factory=list)  # (t_s, src comp, text)
    reached: list[tuple[float, int]] = field(default_factory=list)  # MISSION_ITEM_REACHED (t_s, seq)
    current: list[tuple[float, int, int]] = field(default_factory=list)  # changes of (seq, total)
    home: tuple[float, float, float] | None = None
    custom_mode: int | None = None
    armed: bool = False


class Gcs:
    """Ground station on one UDP link. ``url`` is a pymavlink URL (``udpin:127.0.0.1:0`` binds a
    port, read back with :attr:`port`; ``udpout:...`` talks to PX4's ground-station port)."""

    def __init__(self, url: str, *, target_system: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega",
                                               autoreconnect=False)
        self.target_system = target_system
        self.rec = Record()
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._q: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._last_t_s = 0.0
        self._reader = threading.Thread(target=self._read_loop, daemon=True, name="gcs-reader")
        self._beat = threading.Thread(target=self._heartbeat_loop, daemon=True, name="gcs-heartbeat")
        self._reader.start()
        self._beat.start()

    @property
    def port(self) -> int:
        return int(self.conn.port.getsockname()[1])

    @property
    def t_s(self) -> float:
        """The autopilot's latest time stamp (sim seconds since boot)."""
        return self._last_t_s

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2)
        self._beat.join(timeout=2)
        self.conn.close()

    # ------------------------------------------------------------------ background
    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(0.5):
            self.send("heartbeat_send", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def send(self, method: str, *args) -> None:
        with self._send_lock:
            try:
                getattr(self.conn.mav, method)(*args)
            except OSError:
                pass  # the autopilot is gone (end of test); the reader will notice nothing more comes

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except OSError:
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.target_system:
                continue
            self._note(msg)
            self._q.put(msg)

    def _note(self, msg) -> None:
        t = msg.get_type()
        with self._lock:
            if t == "GLOBAL_POSITION_INT" and msg.get_srcComponent() == 1:
                self._last_t_s = msg.time_boot_ms / 1000.0
                if msg.lat == 0 and msg.lon == 0:
                    return
                self.rec.fixes.append(Fix(t_s=self._last_t_s, lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
                                          alt_amsl_m=msg.alt / 1000.0, rel_alt_m=msg.relative_alt / 1000.0,
                                          vn_mps=msg.vx / 100.0, ve_mps=msg.vy / 100.0, vd_mps=msg.vz / 100.0))
            elif t == "STATUSTEXT":
                self.rec.statustext.append((self._last_t_s, msg.get_srcComponent(), msg.text))
            elif t == "MISSION_ITEM_REACHED":
                self.rec.reached.append((self._last_t_s, msg.seq))
            elif t == "MISSION_CURRENT":
                total = getattr(msg, "total", 0)
                if not self.rec.current or self.rec.current[-1][1:] != (msg.seq, total):
                    self.rec.current.append((self._last_t_s, msg.seq, total))
            elif t == "HOME_POSITION":
                self.rec.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude / 1000.0)
            elif t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.rec.custom_mode = msg.custom_mode
                self.rec.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    # ------------------------------------------------------------------ synchronous steps
    def wait(self, types: set[str] | str, timeout_s: float, cond=None):
        """The next message of ``types`` (satisfying ``cond``) within ``timeout_s`` wall seconds, or None."""
        types = {types} if isinstance(types, str) else types
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            try:
                msg = self._q.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if msg.get_type() in types and (cond is None or cond(msg)):
                return msg

    def drain(self) -> None:
        while True:
            try:
                self._q.get_nowait()
            except queue.Empty:
                return

    def snapshot(self) -> Record:
        with self._lock:
            r = self.rec
            return Record(fixes=list(r.fixes), statustext=list(r.statustext), reached=list(r.reached),
                          current=list(r.current), home=r.home, custom_mode=r.custom_mode, armed=r.armed)

    def statustexts(self) -> list[str]:
        with self._lock:
            return [s for _, _, s in self.rec.statustext]

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0, tries: int = 3) -> int | None:
        """COMMAND_LONG; returns the COMMAND_ACK result (None if never acknowledged)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.drain()
            self.send("command_long_send", self.target_system, 1, cmd, attempt, *p)
            ack = self.wait("COMMAND_ACK", timeout_s, lambda m: m.command == cmd)
            if ack is not None:
                return int(ack.result)
        return None

    def set_interval(self, msg_id: int, hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, timeout_s=1.5)

    def set_param(self, name: str, value: float, *, tries: int = 5) -> bool:
        for _ in range(tries):
            self.drain()
            self.send("param_set_send", self.target_system, 1, name.encode(), float(value),
                      mavlink.MAV_PARAM_TYPE_REAL32 if isinstance(value, float) else mavlink.MAV_PARAM_TYPE_INT32)
            m = self.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
            if m is not None:
                return True
        return False

    def get_param(self, name: str, *, tries: int = 3) -> float | None:
        for _ in range(tries):
            self.drain()
            self.send("param_request_read_send", self.target_system, 1, name.encode(), -1)
            m = self.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
            if m is not None:
                return float(m.param_value)
        return None

    def upload(self, items: list[Item], *, tries: int = 3) -> None:
        """Upload ``items`` (seq = index) with MISSION_ITEM_INT whichever request comes; raises
        GcsError naming the ack or the silence."""
        last = "no answer"
        for _ in range(tries):
            self.drain()
            self.send("mission_count_send", self.target_system, 1, len(items), 0)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                m = self.wait({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}, 2.0)
                if m is None:
                    break
                if m.get_type() == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        return
                    last = f"MISSION_ACK {m.type}"
                    break
                if getattr(m, "mission_type", 0) != 0 or not 0 <= m.seq < len(items):
                    continue
                it = items[m.seq]
                self.send("mission_item_int_send", self.target_system, 1, m.seq, it.frame, it.command,
                          1 if m.seq == 0 else 0, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                          it.x, it.y, it.z, 0)
            time.sleep(1.0)
        raise GcsError(f"mission upload failed: {last}")

    def download(self, *, tries: int = 4) -> list[Item]:
        """The vehicle's mission (seq order) with MISSION_REQUEST_INT; raises GcsError."""
        for _ in range(tries):
            self.drain()
            self.send("mission_request_list_send", self.target_system, 1, 0)
            cnt = self.wait("MISSION_COUNT", 2.0, lambda m: getattr(m, "mission_type", 0) == 0)
            if cnt is None:
                continue
            out: list[Item] = []
            ok = True
            for seq in range(cnt.count):
                got = None
                for _ in range(5):
                    self.send("mission_request_int_send", self.target_system, 1, seq, 0)
                    got = self.wait("MISSION_ITEM_INT", 1.0, lambda m, s=seq: m.seq == s)
                    if got is not None:
                        break
                if got is None:
                    ok = False
                    break
                out.append(Item(command=got.command, frame=got.frame, x=got.x, y=got.y, z=float(got.z),
                                param1=got.param1, param2=got.param2, param3=got.param3, param4=got.param4,
                                autocontinue=got.autocontinue))
            if ok:
                self.send("mission_ack_send", self.target_system, 1, mavlink.MAV_MISSION_ACCEPTED, 0)
                return out
            time.sleep(1.0)
        raise GcsError("mission download failed")

    def send_adsb(self, *, icao: int, lat_deg: float, lon_deg: float, alt_amsl_m: float, heading_rad: float,
                  speed_mps: float, climb_mps: float, callsign: str) -> None:
        flags = (mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_ALTITUDE | mavlink.ADSB_FLAGS_VALID_HEADING
                 | mavlink.ADSB_FLAGS_VALID_VELOCITY | mavlink.ADSB_FLAGS_VALID_CALLSIGN)
        hdg_cdeg = int(round(math.degrees(heading_rad) % 360.0 * 100)) % 36000
        self.send("adsb_vehicle_send", icao, int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)),
                  mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC, int(round(alt_amsl_m * 1000)), hdg_cdeg,
                  int(round(speed_mps * 100)), int(round(climb_mps * 100)), callsign.encode()[:8].ljust(8, b"\0"),
                  mavlink.ADSB_EMITTER_TYPE_LIGHT, 1, flags, 1200)
