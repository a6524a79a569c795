"""A minimal ground station written straight on pymavlink (not on the companion's protocol
client, so that it checks the companion against an independent peer): UDP on 127.0.0.1, port 0."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.geo import GeoOrigin, local_to_geodetic


class Gcs:
    def __init__(self, port: int, *, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.seen: list[mavlink2.MAVLink_message] = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def heartbeat(self) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def recv(self, timeout_s: float) -> list[mavlink2.MAVLink_message]:
        deadline = time.monotonic() + timeout_s
        out = []
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink2.MAVError:
                continue
            out.extend(msgs)
            self.seen.extend(msgs)
            if out:
                return out
        return out

    def upload(self, origin: GeoOrigin, waypoints: list[tuple[float, float, float]], timeout_s: float = 20.0) -> int:
        """Upload home + ``waypoints`` (north_m, east_m, alt_m) the ArduPilot way; returns the ACK type."""
        items = [(origin.lat_deg, origin.lon_deg, 0.0)] + [local_to_geodetic(origin, n, e, a)[:2] + (a,) for n, e, a in waypoints]
        self.heartbeat()
        self.send(mavlink2.MAVLink_mission_count_message(1, 1, len(items), 0))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.recv(0.5):
                t = m.get_type()
                if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.target_system == self.mav.srcSystem:
                    lat, lon, alt = items[m.seq]
                    frame = mavlink2.MAV_FRAME_GLOBAL if m.seq == 0 else mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                    self.send(mavlink2.MAVLink_mission_item_int_message(
                        1, 1, m.seq, frame, mavlink2.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                        int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0))
                elif t == "MISSION_ACK" and m.target_system == self.mav.srcSystem:
                    return int(m.type)
        raise AssertionError("GCS upload got no MISSION_ACK")
