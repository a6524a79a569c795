"""Sans-I/O autopilot: telemetry scheduling, commands, modes and traffic output.

:class:`Autopilot` wraps a :class:`VehicleSim` and speaks :class:`Msg` values. The endpoint
calls :meth:`tick` after every integration step (telemetry is scheduled in *sim* time, and every
``time_boot_ms`` is sim time) and :meth:`handle` for every received message; mission protocol
timeouts run on ``wall_s`` (the peer's clock), see :mod:`sim_vehicle.mission_server`.

Default streams (sim-time rates; change with MAV_CMD_SET_MESSAGE_INTERVAL): HEARTBEAT 1 Hz,
SYS_STATUS 1 Hz, GPS_RAW_INT 1 Hz, GLOBAL_POSITION_INT 10 Hz, ATTITUDE 10 Hz, VFR_HUD 4 Hz,
MISSION_CURRENT 1 Hz (and on change), EXTENDED_SYS_STATE 1 Hz; HOME_POSITION at start and on
request; LOCAL_POSITION_NED off. ADSB_VEHICLE and OBSTACLE_DISTANCE_3D go out as the sensors
produce them (the scenario's ``surveillance`` rates); SET_MESSAGE_INTERVAL -1 turns them off and
any other value back on.
"""

from __future__ import annotations

import math
from companion.core.geo import local_to_geodetic
from companion.core.model import TrafficReport
from sim_vehicle.messages import Msg, Peer, out
from sim_vehicle.mission_server import MissionServer
from sim_vehicle.vehicle_sim import DT_S, SimEvent, VehicleSim

# MAVLink numbers (common.xml / ardupilotmega.xml)
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_ACTIVE = 4
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_FRAME_LOCAL_NED = 1
MAV_DISTANCE_SENSOR_RADAR = 3
MAV_LANDED_STATE_IN_AIR = 2
ADSB_ALTITUDE_TYPE_GEOMETRIC = 1
ADSB_FLAGS_VALID_COORDS = 1
ADSB_FLAGS_VALID_ALTITUDE = 2
ADSB_FLAGS_VALID_HEADING = 4
ADSB_FLAGS_VALID_VELOCITY = 8
ADSB_FLAGS_VALID_CALLSIGN = 16
ADSB_FLAGS_SIMULATED = 64
ADSB_FLAGS_VERTICAL_VELOCITY_VALID = 128
MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT = 1
MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT = 2
MAV_PROTOCOL_CAPABILITY_MISSION_INT = 4
MAV_PROTOCOL_CAPABILITY_COMMAND_INT = 8
MAV_PROTOCOL_CAPABILITY_MAVLINK2 = 8192

CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_DO_SET_MODE = 176
CMD_DO_CHANGE_SPEED = 178
CMD_DO_REPOSITION = 192
CMD_DO_SET_MISSION_CURRENT = 224
CMD_MISSION_START = 300
CMD_COMPONENT_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

MSG_IDS = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "GPS_RAW_INT": 24, "ATTITUDE": 30, "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33, "MISSION_CURRENT": 42, "VFR_HUD": 74, "AUTOPILOT_VERSION": 148,
    "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245, "ADSB_VEHICLE": 246, "OBSTACLE_DISTANCE_3D": 11037,
}
_ID_TO_NAME = {v: k for k, v in MSG_IDS.items()}
DEFAULT_INTERVALS_S: dict[str, float | None] = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GPS_RAW_INT": 1.0, "GLOBAL_POSITION_INT": 0.1, "ATTITUDE": 0.1,
    "VFR_HUD": 0.25, "MISSION_CURRENT": 1.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": None,
    "LOCAL_POSITION_NED": None,
}
TRAFFIC_MESSAGES = ("ADSB_VEHICLE", "OBSTACLE_DISTANCE_3D")

# custom_mode numbers per flavour and airframe
ARDUPLANE_MODES = {"AUTO": 10, "RTL": 11, "LOITER": 12, "GUIDED": 15}
ARDUCOPTER_MODES = {"AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6}


def _px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


# PX4 has no GUIDED: a reposition flies in HOLD (AUTO_LOITER), so GUIDED is reported as HOLD.
PX4_MODES = {"AUTO": _px4_mode(4, 4), "LOITER": _px4_mode(4, 3), "RTL": _px4_mode(4, 5), "GUIDED": _px4_mode(4, 3)}

SIM_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255  # reported as 4.5.0-official


class Autopilot:
    """The MAVLink-facing autopilot for one :class:`VehicleSim` (pure; see the module doc)."""

    def __init__(self, sim: VehicleSim, *, system_id: int = 1, component_id: int = 1) -> None:
        self.sim = sim
        self.system_id = system_id
        self.component_id = component_id
        self.mission = MissionServer(sim, system_id=system_id, component_id=component_id)
        self.intervals_s: dict[str, float | None] = dict(DEFAULT_INTERVALS_S)
        self._next_due: dict[str, float] = {name: 0.0 for name in self.intervals_s}
        self.traffic_enabled = {name: True for name in TRAFFIC_MESSAGES}
        self._last_current: tuple[int, int, int] | None = None
        self._started = False
        self._peers_seen: set[Peer] = set()
        if sim.params.multirotor:
            self._modes = PX4_MODES if sim.flavour == "px4" else ARDUCOPTER_MODES
        else:
            self._modes = PX4_MODES if sim.flavour == "px4" else ARDUPLANE_MODES

    # ------------------------------------------------------------------ time

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.sim.t_s * 1000.0))

    def tick(self, wall_s: float) -> list[Msg]:
        """Messages due now: telemetry by schedule, events, traffic and protocol timeouts."""
        msgs: list[Msg] = []
        t = self.sim.t_s
        if not self._started:
            self._started = True
            msgs.append(self.home_position())
        for name, interval in self.intervals_s.items():
            if interval is None:
                continue
            if t >= self._next_due[name] - 1e-9:
                nxt = self._next_due[name] + interval
                self._next_due[name] = nxt if nxt > t else t + interval
                msgs.append(self._build(name))
        for ev in self.sim.pop_events():
            msgs.extend(self._event(ev))
        cur = (self.sim.current_seq, self.sim.store.total, self.sim.mission_state)
        if cur != self._last_current:
            if self._last_current is not None:
                msgs.append(self.mission.mission_current())
            self._last_current = cur
        for rep in self.sim.reports_due():
            m = self._traffic(rep)
            if m is not None and self.traffic_enabled[m.type]:
                msgs.append(m)
        msgs.extend(self.mission.poll(wall_s))
        return msgs

    def next_protocol_deadline(self) -> float | None:
        return self.mission.next_deadline()

    # ------------------------------------------------------------------ telemetry

    def _build(self, name: str) -> Msg:
        return getattr(self, name.lower())()

    def heartbeat(self) -> Msg:
        sim = self.sim
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if sim.mode in ("AUTO", "RTL"):
            base |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
        elif sim.mode in ("GUIDED", "LOITER"):
            base |= MAV_MODE_FLAG_GUIDED_ENABLED
        if sim.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        return out(
            "HEARTBEAT",
            type=MAV_TYPE_QUADROTOR if sim.params.multirotor else MAV_TYPE_FIXED_WING,
            autopilot=MAV_AUTOPILOT_PX4 if sim.flavour == "px4" else MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode=base, custom_mode=self._modes[sim.mode], system_status=MAV_STATE_ACTIVE, mavlink_version=3,
        )

    def sys_status(self) -> Msg:
        sensors = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x400 | 0x800 | 0x1000 | 0x8000 | 0x200000  # IMU, baro, GPS, control, AHRS
        return out("SYS_STATUS", onboard_control_sensors_present=sensors, onboard_control_sensors_enabled=sensors,
                   onboard_control_sensors_health=sensors, load=200, voltage_battery=12600, current_battery=1000,
                   battery_remaining=90, drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0,
                   errors_count3=0, errors_count4=0)

    def _geo(self) -> tuple[float, float, float]:
        s = self.sim.state
        return local_to_geodetic(self.sim.origin, s.north_m, s.east_m, s.alt_m)

    def global_position_int(self) -> Msg:
        s = self.sim.state
        lat, lon, alt_amsl = self._geo()
        return out("GLOBAL_POSITION_INT", time_boot_ms=self.time_boot_ms, lat=int(round(lat * 1e7)),
                   lon=int(round(lon * 1e7)), alt=int(round(alt_amsl * 1000)), relative_alt=int(round(s.alt_m * 1000)),
                   vx=int(round(s.v_north_mps * 100)), vy=int(round(s.v_east_mps * 100)),
                   vz=int(round(-s.climb_mps * 100)), hdg=int(round(math.degrees(s.heading_rad) * 100)) % 36000)

    def gps_raw_int(self) -> Msg:
        s = self.sim.state
        lat, lon, alt_amsl = self._geo()
        return out("GPS_RAW_INT", time_usec=int(round(s.t_s * 1e6)), fix_type=3, lat=int(round(lat * 1e7)),
                   lon=int(round(lon * 1e7)), alt=int(round(alt_amsl * 1000)), eph=100, epv=150,
                   vel=int(round(s.speed_mps * 100)), cog=int(round(math.degrees(s.heading_rad) * 100)) % 36000,
                   satellites_visible=14)

    def local_position_ned(self) -> Msg:
        s = self.sim.state
        return out("LOCAL_POSITION_NED", time_boot_ms=self.time_boot_ms, x=s.north_m, y=s.east_m, z=-s.alt_m,
                   vx=s.v_north_mps, vy=s.v_east_mps, vz=-s.climb_mps)

    def attitude(self) -> Msg:
        s = self.sim.state
        pitch = math.atan2(s.climb_mps, max(s.speed_mps, 0.1))
        return out("ATTITUDE", time_boot_ms=self.time_boot_ms, roll=s.bank_rad, pitch=pitch,
                   yaw=math.remainder(s.heading_rad, 2 * math.pi), rollspeed=0.0, pitchspeed=0.0,
                   yawspeed=s.turn_rate_rad_s)

    def vfr_hud(self) -> Msg:
        s = self.sim.state
        _, _, alt_amsl = self._geo()
        throttle = int(min(100, max(0, 50 + 50 * (s.speed_mps - self.sim.params.cruise_speed_mps) / 10)))
        return out("VFR_HUD", airspeed=s.speed_mps, groundspeed=s.speed_mps,
                   heading=int(round(math.degrees(s.heading_rad))) % 360, throttle=throttle, alt=alt_amsl,
                   climb=s.climb_mps)

    def mission_current(self) -> Msg:
        return self.mission.mission_current()

    def extended_sys_state(self) -> Msg:
        return out("EXTENDED_SYS_STATE", vtol_state=0, landed_state=MAV_LANDED_STATE_IN_AIR)

    def home_position(self, peer: Peer | None = None) -> Msg:
        o = self.sim.origin
        return out("HOME_POSITION", peer, latitude=int(round(o.lat_deg * 1e7)), longitude=int(round(o.lon_deg * 1e7)),
                   altitude=int(round(o.alt_amsl_m * 1000)), x=0.0, y=0.0, z=0.0, q=[1.0, 0.0, 0.0, 0.0],
                   approach_x=0.0, approach_y=0.0, approach_z=0.0, time_usec=int(round(self.sim.t_s * 1e6)))

    def autopilot_version(self, peer: Peer | None = None) -> Msg:
        caps = (MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | MAV_PROTOCOL_CAPABILITY_MISSION_INT | MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        return out("AUTOPILOT_VERSION", peer, capabilities=caps, flight_sw_version=SIM_VERSION, middleware_sw_version=0,
                   os_sw_version=0, board_version=0, flight_custom_version=[0] * 8, middleware_custom_version=[0] * 8,
                   os_custom_version=[0] * 8, vendor_id=0, product_id=0, uid=0x53494D56454849)

    # ------------------------------------------------------------------ events and traffic

    def _event(self, ev: SimEvent) -> list[Msg]:
        if ev.kind == "reached":
            return [out("MISSION_ITEM_REACHED", seq=ev.seq)]
        return [out("STATUSTEXT", severity=ev.severity, text=ev.text[:50])]

    def _traffic(self, rep: TrafficReport) -> Msg | None:
        if rep.source == "radar":
            return out("OBSTACLE_DISTANCE_3D", time_boot_ms=int(round(rep.t_s * 1000)),
                       sensor_type=MAV_DISTANCE_SENSOR_RADAR, frame=MAV_FRAME_LOCAL_NED, obstacle_id=rep.track_id,
                       x=rep.north_m, y=rep.east_m, z=-rep.alt_m, min_distance=0.0,
                       max_distance=self.sim.scenario.surveillance.radar_range_m)
        lat, lon, alt_amsl = local_to_geodetic(self.sim.origin, rep.north_m, rep.east_m, rep.alt_m)
        speed = math.hypot(rep.v_north_mps, rep.v_east_mps)
        flags = (ADSB_FLAGS_VALID_COORDS | ADSB_FLAGS_VALID_ALTITUDE | ADSB_FLAGS_VALID_VELOCITY
                 | ADSB_FLAGS_VERTICAL_VELOCITY_VALID | ADSB_FLAGS_SIMULATED)
        heading = 0
        if speed > 0.1:  # a course over ground only means something when moving
            flags |= ADSB_FLAGS_VALID_HEADING
            heading = int(round(math.degrees(math.atan2(rep.v_east_mps, rep.v_north_mps)) * 100)) % 36000
        if rep.callsign:
            flags |= ADSB_FLAGS_VALID_CALLSIGN
        return out("ADSB_VEHICLE", ICAO_address=rep.track_id, lat=int(round(lat * 1e7)), lon=int(round(lon * 1e7)),
                   altitude_type=ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude=int(round(alt_amsl * 1000)), heading=heading,
                   hor_velocity=int(round(speed * 100)), ver_velocity=int(round(rep.v_up_mps * 100)),
                   callsign=rep.callsign, emitter_type=rep.emitter_type or 0, tslc=0, flags=flags, squawk=0)

    # ------------------------------------------------------------------ input

    def handle(self, msg: Msg, wall_s: float) -> list[Msg]:
        """Process one received message; returns the replies (addressed to the sender)."""
        if msg.source == (self.system_id, self.component_id):
            return []  # our own echo
        greeting: list[Msg] = []
        if msg.source not in self._peers_seen:
            # A peer that connects after start would otherwise wait for HOME_POSITION until it asks.
            self._peers_seen.add(msg.source)
            greeting.append(self.home_position(msg.source))
        return greeting + self._dispatch(msg, wall_s)

    def _dispatch(self, msg: Msg, wall_s: float) -> list[Msg]:
        t = msg.type
        if t.startswith("MISSION_"):
            return self.mission.handle(msg, wall_s)
        f = msg.fields
        if "target_system" in f and f["target_system"] not in (0, self.system_id):
            return []
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if f.get("target_component", 0) not in (0, self.component_id):
                return []
            return self._command(msg)
        if t == "SET_MODE":
            mode = self._mode_name(int(f["custom_mode"]))
            if mode is not None:
                self.sim.set_mode(mode)
            return []
        if t == "ADSB_VEHICLE" and self.sim.flavour == "px4":
            # PX4 turns injected traffic into a transponder report and re-emits it as its own
            # (from the autopilot's ids), besides forwarding the original: a peer sees it twice.
            return [out("ADSB_VEHICLE", **{k: v for k, v in f.items()})]
        if t == "TIMESYNC" and f.get("tc1", 0) == 0:
            return [out("TIMESYNC", msg.source, tc1=int(self.sim.t_s * 1e9) + 1, ts1=f["ts1"])]
        if t == "PARAM_REQUEST_LIST":
            return self._params(msg.source)
        if t == "PARAM_REQUEST_READ":
            return [m for m in self._params(msg.source) if m.fields["param_id"] == f.get("param_id")
                    or m.fields["param_index"] == f.get("param_index")]
        return []

    def _params(self, peer: Peer) -> list[Msg]:
        """A tiny, read-only parameter table so that ground stations do not wait for ever."""
        table = [("SYSID_THISMAV", float(self.system_id)), ("WP_RADIUS", self.sim.params.acceptance_radius_m)]
        return [out("PARAM_VALUE", peer, param_id=name, param_value=value, param_type=9, param_count=len(table),
                    param_index=i) for i, (name, value) in enumerate(table)]

    def _mode_name(self, custom_mode: int) -> str | None:
        for name, num in self._modes.items():
            if num == custom_mode and not (self.sim.flavour == "px4" and name == "GUIDED"):
                return name
        return None

    def _ack(self, msg: Msg, command: int, result: int) -> Msg:
        return out("COMMAND_ACK", msg.source, command=command, result=result, progress=0, result_param2=0,
                   target_system=msg.src_system, target_component=msg.src_component)

    def _command(self, msg: Msg) -> list[Msg]:
        f = msg.fields
        cmd = int(f["command"])
        p = [float(f.get(f"param{i}", 0.0)) for i in range(1, 5)]
        if msg.type == "COMMAND_INT":
            p5, p6, p7 = f["x"] / 1e7, f["y"] / 1e7, float(f["z"])
        else:
            p5, p6, p7 = float(f["param5"]), float(f["param6"]), float(f["param7"])
        sim = self.sim
        extra: list[Msg] = []
        if cmd == CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result = MAV_RESULT_ACCEPTED  # already armed
            else:
                # The point-mass model has no ground: it cannot land, so it will not disarm in flight.
                result = MAV_RESULT_FAILED
                extra.append(out("STATUSTEXT", severity=4, text="Disarm refused: vehicle is flying"))
        elif cmd == CMD_DO_SET_MODE:
            mode = self._mode_name(int(p[1])) if int(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
            result = MAV_RESULT_ACCEPTED if mode is not None and sim.set_mode(mode) else MAV_RESULT_FAILED
        elif cmd == CMD_MISSION_START:
            if not sim.store.has_mission:
                result = MAV_RESULT_FAILED
            else:
                first = int(p[0])
                if first > 0 or sim.completed:
                    sim.set_current(first if first > 0 else sim.store.first_seq)
                sim.set_mode("AUTO")
                result = MAV_RESULT_ACCEPTED
        elif cmd == CMD_DO_SET_MISSION_CURRENT and sim.flavour == "px4":
            # PX4 1.16 answers MAV_CMD_DO_SET_MISSION_CURRENT with UNSUPPORTED and leaves the
            # current item alone (seen on SITL); MISSION_SET_CURRENT (the message) works.
            result = MAV_RESULT_UNSUPPORTED
        elif cmd == CMD_DO_SET_MISSION_CURRENT:
            result = MAV_RESULT_ACCEPTED if sim.set_current(int(p[0])) else MAV_RESULT_DENIED
            extra.append(self.mission.mission_current())
        elif cmd == CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p[0]), p[1])
        elif cmd in (CMD_REQUEST_MESSAGE, CMD_GET_HOME_POSITION, CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = int(p[0]) if cmd == CMD_REQUEST_MESSAGE else (242 if cmd == CMD_GET_HOME_POSITION else 148)
            name = _ID_TO_NAME.get(mid)
            if name is None or name in TRAFFIC_MESSAGES:
                result = MAV_RESULT_DENIED
            else:
                result = MAV_RESULT_ACCEPTED
                if name == "HOME_POSITION":
                    extra.append(self.home_position(msg.source))
                elif name == "AUTOPILOT_VERSION":
                    extra.append(self.autopilot_version(msg.source))
                else:
                    extra.append(self._build(name))
        elif cmd == CMD_NAV_RETURN_TO_LAUNCH:
            result = MAV_RESULT_ACCEPTED if sim.set_mode("RTL") else MAV_RESULT_FAILED
        elif cmd == CMD_NAV_LOITER_UNLIM:
            result = MAV_RESULT_ACCEPTED if sim.set_mode("LOITER") else MAV_RESULT_FAILED
        elif cmd == CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                sim.set_speed(p[1])
            result = MAV_RESULT_ACCEPTED
        elif cmd == CMD_DO_REPOSITION:
            result = self._reposition(p5, p6, p7, int(f.get("frame", 6)) if msg.type == "COMMAND_INT" else 6)
        else:
            result = MAV_RESULT_UNSUPPORTED
        return [self._ack(msg, cmd, result)] + extra

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        name = _ID_TO_NAME.get(msg_id)
        if name is None or name == "AUTOPILOT_VERSION":
            return MAV_RESULT_DENIED
        if name in TRAFFIC_MESSAGES:
            self.traffic_enabled[name] = interval_us != -1
            return MAV_RESULT_ACCEPTED
        if interval_us == -1:
            self.intervals_s[name] = None
        elif interval_us == 0:
            self.intervals_s[name] = DEFAULT_INTERVALS_S[name]
        elif interval_us > 0:
            self.intervals_s[name] = max(interval_us * 1e-6, DT_S)
        else:
            return MAV_RESULT_DENIED
        self._next_due[name] = self.sim.t_s
        return MAV_RESULT_ACCEPTED

    def _reposition(self, lat: float, lon: float, alt: float, frame: int) -> int:
        sim = self.sim
        s = sim.state
        if math.isnan(lat) or math.isnan(lon) or (lat == 0.0 and lon == 0.0):
            north, east = s.north_m, s.east_m
        else:
            from companion.core.geo import geodetic_to_local

            north, east, _ = geodetic_to_local(sim.origin, lat, lon, sim.origin.alt_amsl_m)
        if math.isnan(alt):
            alt_rel = s.alt_m
        else:
            alt_rel = alt - sim.origin.alt_amsl_m if frame in (0, 5) else alt
        sim.guided_goto(north, east, alt_rel)
        return MAV_RESULT_ACCEPTED

