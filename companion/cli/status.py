"""``companion status``: a live terminal table of the tracks and threats seen on a MAVLink link.

For a person watching a flight: connect to the vehicle the way a ground station does (the sim's
shared ``udpin`` port, an ArduPilot telemetry port, a MAVProxy ``--out``) and redraw, once a
second, what is flying around us and what the companion thinks of it.

Two halves, kept apart:

- :class:`StatusBoard` (pure): fed decoded :mod:`companion.mavlink.codec` messages and ``now`` (seconds,
  the caller's monotonic clock), it keeps the vehicle, ownship, traffic (ADSB_VEHICLE,
  OBSTACLE_DISTANCE_3D), the COLLISION reports (from the companion, or from the autopilot's own
  avoidance) and recent STATUSTEXTs; :meth:`StatusBoard.rows` builds the table rows and
  :func:`render` turns a snapshot into text. No sockets, no clock.
- :func:`run` (I/O): a :class:`companion.runtime.link.Connection`, a 1 Hz HEARTBEAT as a ground station
  (``MAV_TYPE_GCS``; a ``udpin`` vehicle only talks to peers it has heard; ``--passive`` sends
  nothing), one HOME_POSITION request until home is known, and the redraw loop.

Columns: the *threat* columns (level, time to and horizontal/vertical miss distance at the
closest approach, action) are what the last COLLISION for that track said (the companion sends
them at 1 Hz per active threat; a report older than :data:`THREAT_EXPIRY_S` is dropped). The
``EST`` columns are this tool's own constant-velocity estimate of the CPA (eqs 3-6, via
:func:`companion.core.detection.closest_approach`) from the latest reports, so a watcher sees the
geometry even when no companion is running. Positions are about home (HOME_POSITION); radar
reports (LOCAL_NED relative to home) are placed only once home is known.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from companion.mavlink import codec
from companion.mavlink.codec import (
    AdsbVehicle,
    Collision,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    Message,
    MissionCurrent,
    ObstacleDistance3d,
    Statustext,
)
from companion.config import CompanionConfig, TrackingConfig, load_config
from companion.core.detection import closest_approach
from companion.core.geo import GeoOrigin, geodetic_to_local
from companion.runtime.link import Connection, LinkError, parse_url
from companion.mavlink.messages import (
    ADSB_FLAGS_VALID_ALTITUDE,
    ADSB_FLAGS_VALID_COORDS,
    ADSB_FLAGS_VALID_HEADING,
    ADSB_FLAGS_VALID_VELOCITY,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_COLLISION_SRC_ADSB,
    MAV_COMP_ID_OBSTACLE_AVOIDANCE,
    MAV_FRAME_LOCAL_NED,
    HomePosition,
)
from companion.mavlink.vehicle_state import VehicleMonitor, stream_requests

#: A threat not re-reported for this long is dropped from the table (COLLISION comes at 1 Hz).
THREAT_EXPIRY_S = 3.0
#: ``--check``: the companion counts as alive if its heartbeat was seen this recently.
COMPANION_ALIVE_S = 5.0
#: STATUSTEXT lines kept for the footer.
TEXT_LINES = 5
MSG_HOME_POSITION = HomePosition.MSG_ID
COLLISION_SRC_ADSB = MAV_COLLISION_SRC_ADSB
THREAT_NAMES = {0: "none", 1: "LOW", 2: "HIGH"}
ACTION_NAMES = {0: "none", 1: "report", 2: "climb/desc", 3: "horizontal", 4: "perpendic", 5: "rtl", 6: "hover"}
SEVERITY_NAMES = ("EMERG", "ALERT", "CRIT", "ERROR", "WARN", "NOTICE", "INFO", "DEBUG")

Key = tuple[str, int]  # ("adsb" | "radar", id)


# --------------------------------------------------------------------------------------------
# Pure state


@dataclass(kw_only=True)
class _Traffic:
    kind: str  # "adsb" | "radar"
    track_id: int
    callsign: str
    north_m: float | None  # about home; None until home is known (radar) or no fix yet
    east_m: float | None
    alt_m: float | None
    v_north_mps: float
    v_east_mps: float
    v_up_mps: float
    velocity_valid: bool
    last_s: float
    lat_deg: float | None = None  # ADS-B: kept so the row can be re-placed once home arrives
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    reports: int = 0


@dataclass(frozen=True, kw_only=True)
class ThreatReport:
    """The last COLLISION about one track: who said it, when, and what."""

    reporter: tuple[int, int]
    level: int
    action: int
    t_cpa_s: float
    horizontal_cpa_m: float
    vertical_cpa_m: float
    last_s: float


@dataclass(frozen=True, kw_only=True)
class StatusRow:
    """One table row. Distances in metres, speeds m/s, angles degrees (0-360, from north),
    ``rel_alt_m`` positive when the track is above us; None where unknown."""

    kind: str
    track_id: int
    callsign: str
    range_m: float | None
    bearing_deg: float | None
    rel_alt_m: float | None
    speed_mps: float | None
    course_deg: float | None
    age_s: float
    stale: bool
    threat: ThreatReport | None
    est_t_cpa_s: float | None
    est_d_cpa_m: float | None

    @property
    def label(self) -> str:
        return f"{self.track_id:06X}" if self.kind == "adsb" else f"R{self.track_id}"


@dataclass(frozen=True, kw_only=True)
class OwnView:
    north_m: float
    east_m: float
    alt_m: float
    ground_speed_mps: float
    heading_deg: float
    last_s: float


@dataclass(frozen=True, kw_only=True)
class Snapshot:
    """Everything :func:`render` draws, at ``now``."""

    now: float
    url: str
    vehicle: str | None
    vehicle_age_s: float | None
    link_ok: bool
    companion_age_s: float | None
    home_known: bool
    own: OwnView | None
    mission: tuple[int, int] | None
    rows: tuple[StatusRow, ...]
    texts: tuple[str, ...]
    dropped_tracks: int


@dataclass(kw_only=True)
class StatusBoard:
    """Pure state of the status display (see the module doc). ``observe`` every message;
    ``snapshot(now)`` for a table. Track ageing follows ``tracking.stale_after_s`` /
    ``tracking.drop_after_s``."""

    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    heartbeat_timeout_s: float = 5.0
    url: str = ""

    def __post_init__(self) -> None:
        self.monitor = VehicleMonitor(heartbeat_timeout_s=self.heartbeat_timeout_s)
        self.home: GeoOrigin | None = None
        self.own: OwnView | None = None
        self._own_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)  # north, east, up m/s
        self.mission: tuple[int, int] | None = None
        self.traffic: dict[Key, _Traffic] = {}
        self.threats: dict[Key, ThreatReport] = {}
        self.texts: deque[str] = deque(maxlen=TEXT_LINES)
        self.companion_last_s: float | None = None
        self.dropped_tracks = 0
        self.messages = 0

    # -------------------------------------------------------------------- intake
    def _from_vehicle(self, msg: Message) -> bool:
        v = self.monitor.vehicle
        return v is not None and (msg.src_system, msg.src_component) == (v.system_id, v.component_id)

    def observe(self, msg: Message, now: float) -> None:
        self.messages += 1
        self.monitor.on_message(msg, now)
        self.monitor.poll(now)
        if isinstance(msg, Heartbeat):
            if msg.src_component == MAV_COMP_ID_OBSTACLE_AVOIDANCE or msg.type == codec.MAV_TYPE_ONBOARD_CONTROLLER:
                self.companion_last_s = now
        elif isinstance(msg, HomePosition) and self._from_vehicle(msg):
            if (msg.lat_deg, msg.lon_deg) != (0.0, 0.0) and abs(msg.lat_deg) <= 89.0:
                new_home = GeoOrigin(lat_deg=msg.lat_deg, lon_deg=msg.lon_deg, alt_amsl_m=msg.alt_amsl_m)
                if new_home != self.home:
                    self.home = new_home
                    self._replace_adsb()
        elif isinstance(msg, GlobalPositionInt) and self._from_vehicle(msg):
            self._on_position(msg, now)
        elif isinstance(msg, MissionCurrent) and self._from_vehicle(msg):
            self.mission = (int(msg.seq), int(msg.total))
        elif isinstance(msg, AdsbVehicle):
            self._on_adsb(msg, now)
        elif isinstance(msg, ObstacleDistance3d):
            self._on_radar(msg, now)
        elif isinstance(msg, Collision):
            kind = "adsb" if msg.src == COLLISION_SRC_ADSB else "radar"
            key = (kind, int(msg.threat_id))
            prev = self.threats.get(key)
            if prev is not None and prev.reporter != (msg.src_system, msg.src_component) and \
                    prev.level > msg.threat_level and now - prev.last_s <= THREAT_EXPIRY_S:
                return  # two reporters (companion and AVD_*): show the more severe while it is fresh
            self.threats[key] = ThreatReport(
                reporter=(msg.src_system, msg.src_component), level=int(msg.threat_level), action=int(msg.action),
                t_cpa_s=float(msg.time_to_minimum_delta_s), horizontal_cpa_m=float(msg.horizontal_minimum_delta_m),
                vertical_cpa_m=float(msg.altitude_minimum_delta_m), last_s=now)
        elif isinstance(msg, Statustext):
            who = "companion" if msg.src_component == MAV_COMP_ID_OBSTACLE_AVOIDANCE else f"{msg.src_system}/{msg.src_component}"
            sev = SEVERITY_NAMES[msg.severity] if 0 <= msg.severity < len(SEVERITY_NAMES) else str(msg.severity)
            self.texts.append(f"{who} {sev}: {msg.text}")

    def _on_position(self, msg: GlobalPositionInt, now: float) -> None:
        if (msg.lat_deg, msg.lon_deg) == (0.0, 0.0) or self.home is None:
            return  # 0/0 is "no fix", never a place; positions are shown about home
        n, e, alt = geodetic_to_local(self.home, msg.lat_deg, msg.lon_deg, msg.alt_amsl_m)
        gs = math.hypot(msg.vn_mps, msg.ve_mps)
        hdg = msg.heading_deg if msg.heading_deg is not None else math.degrees(math.atan2(msg.ve_mps, msg.vn_mps))
        self.own = OwnView(north_m=n, east_m=e, alt_m=alt, ground_speed_mps=gs, heading_deg=hdg % 360.0, last_s=now)
        self._own_vel = (msg.vn_mps, msg.ve_mps, -msg.vd_mps)

    def _on_adsb(self, msg: AdsbVehicle, now: float) -> None:
        if not (msg.flags & ADSB_FLAGS_VALID_COORDS and msg.flags & ADSB_FLAGS_VALID_ALTITUDE):
            return
        if not all(math.isfinite(v) for v in (msg.lat_deg, msg.lon_deg, msg.alt_m)) or abs(msg.lat_deg) > 90:
            return
        vel_ok = bool(msg.flags & ADSB_FLAGS_VALID_VELOCITY and msg.flags & ADSB_FLAGS_VALID_HEADING)
        hdg = math.radians(msg.heading_deg)
        v = msg.hor_velocity_mps if vel_ok else 0.0
        key = ("adsb", int(msg.icao_address))
        t = self.traffic.get(key)
        reports = (t.reports if t else 0) + 1
        t = _Traffic(kind="adsb", track_id=key[1], callsign=msg.callsign.strip(), north_m=None, east_m=None,
                     alt_m=None, v_north_mps=v * math.cos(hdg), v_east_mps=v * math.sin(hdg),
                     v_up_mps=msg.ver_velocity_mps if vel_ok else 0.0, velocity_valid=vel_ok, last_s=now,
                     lat_deg=msg.lat_deg, lon_deg=msg.lon_deg, alt_amsl_m=msg.alt_m, reports=reports)
        self._place(t)
        self.traffic[key] = t

    def _place(self, t: _Traffic) -> None:
        if self.home is not None and t.lat_deg is not None and t.lon_deg is not None and t.alt_amsl_m is not None:
            t.north_m, t.east_m, t.alt_m = geodetic_to_local(self.home, t.lat_deg, t.lon_deg, t.alt_amsl_m)

    def _replace_adsb(self) -> None:
        for t in self.traffic.values():
            if t.kind == "adsb":
                self._place(t)

    def _on_radar(self, msg: ObstacleDistance3d, now: float) -> None:
        if msg.frame != MAV_FRAME_LOCAL_NED or not all(math.isfinite(v) for v in (msg.x_m, msg.y_m, msg.z_m)):
            return
        key = ("radar", int(msg.obstacle_id))
        old = self.traffic.get(key)
        vn = ve = vu = 0.0
        valid = False
        if old is not None and old.north_m is not None and now > old.last_s:
            # Radar gives positions only: a two-point velocity, good enough for a display.
            dt = now - old.last_s
            vn, ve, vu = (msg.x_m - old.north_m) / dt, (msg.y_m - old.east_m) / dt, (-msg.z_m - old.alt_m) / dt  # type: ignore[operator]
            valid = True
        self.traffic[key] = _Traffic(kind="radar", track_id=key[1], callsign="", north_m=msg.x_m, east_m=msg.y_m,
                                     alt_m=-msg.z_m, v_north_mps=vn, v_east_mps=ve, v_up_mps=vu,
                                     velocity_valid=valid, last_s=now, reports=(old.reports if old else 0) + 1)

    # -------------------------------------------------------------------- output
    def _expire(self, now: float) -> None:
        for key in [k for k, t in self.traffic.items() if now - t.last_s > self.tracking.drop_after_s]:
            del self.traffic[key]
            self.dropped_tracks += 1
        for key in [k for k, th in self.threats.items() if now - th.last_s > THREAT_EXPIRY_S]:
            del self.threats[key]

    def rows(self, now: float) -> list[StatusRow]:
        """Table rows at ``now``: threats first (highest level, then soonest CPA), then by range."""
        self._expire(now)
        keys = list(self.traffic) + [k for k in self.threats if k not in self.traffic]
        own = self.own
        placed = [k for k in keys if k in self.traffic and self.traffic[k].north_m is not None]
        est: dict[Key, tuple[float, float, float, float]] = {}
        if own is not None and placed:
            pos = np.array([[self.traffic[k].north_m, self.traffic[k].east_m, -self.traffic[k].alt_m] for k in placed])  # type: ignore[operator]
            age = np.array([now - self.traffic[k].last_s for k in placed])
            vel = np.array([[self.traffic[k].v_north_mps, self.traffic[k].v_east_mps, -self.traffic[k].v_up_mps] for k in placed])
            pos = pos + vel * age[:, None]  # dead-reckon to now, as the tracker does
            vo = self._own_vel
            own_pos = np.array([own.north_m, own.east_m, -own.alt_m]) + \
                np.array([vo[0], vo[1], -vo[2]]) * max(0.0, now - own.last_s)
            # numpy: a handful of tracks, and a watcher should not wait for a kernel compile
            cpa = closest_approach(own_pos, np.array([vo[0], vo[1], -vo[2]]), pos, vel, backend="numpy")
            for i, k in enumerate(placed):
                rel = pos[i] - own_pos
                brg = math.degrees(math.atan2(rel[1], rel[0])) % 360.0
                est[k] = (float(cpa.range_m[i]), brg, float(cpa.t_cpa_s[i]), float(cpa.d_cpa_m[i]))
        out: list[StatusRow] = []
        for k in keys:
            t = self.traffic.get(k)
            th = self.threats.get(k)
            e = est.get(k)
            rel_alt = None
            if t is not None and t.alt_m is not None and own is not None:
                rel_alt = t.alt_m - own.alt_m
            speed = course = None
            if t is not None and t.velocity_valid:
                speed = math.hypot(t.v_north_mps, t.v_east_mps)
                course = math.degrees(math.atan2(t.v_east_mps, t.v_north_mps)) % 360.0
            age = now - (t.last_s if t is not None else th.last_s)  # type: ignore[union-attr]
            out.append(StatusRow(
                kind=k[0], track_id=k[1], callsign=t.callsign if t else "", range_m=e[0] if e else None,
                bearing_deg=e[1] if e else None, rel_alt_m=rel_alt, speed_mps=speed, course_deg=course,
                age_s=age, stale=age > self.tracking.stale_after_s, threat=th,
                est_t_cpa_s=e[2] if e else None, est_d_cpa_m=e[3] if e else None))
        out.sort(key=lambda r: (-(r.threat.level if r.threat else -1),
                                r.threat.t_cpa_s if r.threat else 0.0,
                                r.range_m if r.range_m is not None else math.inf, r.kind, r.track_id))
        return out

    def snapshot(self, now: float) -> Snapshot:
        self.monitor.poll(now)
        v = self.monitor.vehicle
        name = None
        if v is not None:
            ap = {codec.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot", codec.MAV_AUTOPILOT_PX4: "PX4"}.get(v.autopilot, f"autopilot {v.autopilot}")
            name = f"system {v.system_id} ({ap}, MAV_TYPE {v.vehicle_type})"
        last = self.monitor.last_heartbeat_s
        return Snapshot(
            now=now, url=self.url, vehicle=name, vehicle_age_s=None if last is None else now - last,
            link_ok=self.monitor.connected, companion_age_s=None if self.companion_last_s is None else now - self.companion_last_s,
            home_known=self.home is not None, own=self.own, mission=self.mission, rows=tuple(self.rows(now)),
            texts=tuple(self.texts), dropped_tracks=self.dropped_tracks)


# --------------------------------------------------------------------------------------------
# Rendering (pure)

_COLUMNS = ("TRACK", "SRC", "CALLSIGN", "RANGE_M", "BRG", "REL_ALT_M", "GS_MPS", "CRS", "AGE_S",
            "THREAT", "T_CPA_S", "H_CPA_M", "V_CPA_M", "ACTION", "BY", "EST_T_CPA_S", "EST_D_CPA_M")


_TEXT_COLUMNS = frozenset({"TRACK", "SRC", "CALLSIGN", "THREAT", "ACTION", "BY"})  # left-aligned; numbers right


def _f(v: float | None, fmt: str) -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, fmt)


def _reporter(th: ThreatReport) -> str:
    """Who sent the COLLISION: the companion, the autopilot's own avoidance (AVD_*), or other."""
    if th.reporter[1] == MAV_COMP_ID_OBSTACLE_AVOIDANCE:
        return "companion"
    return "autopilot" if th.reporter[1] == 1 else f"{th.reporter[0]}/{th.reporter[1]}"


def _cells(r: StatusRow) -> tuple[str, ...]:
    th = r.threat
    return (
        r.label, r.kind.upper(), r.callsign or "-", _f(r.range_m, ".0f"), _f(r.bearing_deg, "03.0f"),
        _f(r.rel_alt_m, "+.0f"), _f(r.speed_mps, ".1f"), _f(r.course_deg, "03.0f"),
        _f(r.age_s, ".1f") + ("*" if r.stale else ""),
        THREAT_NAMES.get(th.level, str(th.level)) if th else "-",
        _f(th.t_cpa_s, ".0f") if th else "-", _f(th.horizontal_cpa_m, ".0f") if th else "-",
        _f(th.vertical_cpa_m, ".0f") if th else "-", ACTION_NAMES.get(th.action, str(th.action)) if th else "-",
        _reporter(th) if th else "-",
        _f(r.est_t_cpa_s, ".0f"), _f(r.est_d_cpa_m, ".0f"),
    )


def render(snap: Snapshot) -> str:
    """The status screen as text (no terminal control codes)."""
    lines = [f"companion status  {snap.url}  {time.strftime('%H:%M:%S')}"]
    if snap.vehicle is None:
        lines.append("vehicle: waiting for an autopilot heartbeat")
    else:
        state = "OK" if snap.link_ok else "LOST"
        lines.append(f"vehicle: {snap.vehicle}  link {state} (heartbeat {_f(snap.vehicle_age_s, '.1f')} s ago)")
    comp = "not seen" if snap.companion_age_s is None else \
        f"{'online' if snap.companion_age_s < COMPANION_ALIVE_S else 'SILENT'} (heartbeat {snap.companion_age_s:.1f} s ago)"
    lines.append(f"companion: {comp}")
    if snap.own is None:
        lines.append("own: " + ("no position yet" if snap.home_known else "waiting for the home position"))
    else:
        o = snap.own
        mission = f"  mission item {snap.mission[0]}/{snap.mission[1]}" if snap.mission else ""
        lines.append(f"own: N {o.north_m:.0f} m  E {o.east_m:.0f} m  alt {o.alt_m:.0f} m  "
                     f"gs {o.ground_speed_mps:.1f} m/s  hdg {o.heading_deg:03.0f}{mission}")
    n_threats = sum(1 for r in snap.rows if r.threat is not None and r.threat.level > 0)
    lines.append(f"tracks: {len(snap.rows)}  threats: {n_threats}  (* = stale, coasting)")
    table = [_COLUMNS] + [_cells(r) for r in snap.rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(_COLUMNS))]
    for row in table:
        lines.append("  ".join(c.ljust(w) if _COLUMNS[i] in _TEXT_COLUMNS else c.rjust(w)
                               for i, (c, w) in enumerate(zip(row, widths))).rstrip())
    if not snap.rows:
        lines.append("(no traffic)")
    if snap.texts:
        lines.append("recent messages:")
        lines.extend(f"  {t}" for t in snap.texts)
    return "\n".join(lines) + "\n"


def health_problem(snap: Snapshot) -> str | None:
    """Why ``--check`` fails for this snapshot, or None when the vehicle link is live and the
    companion's heartbeat is fresh."""
    if snap.vehicle is None:
        return f"no autopilot heartbeat on {snap.url}"
    if not snap.link_ok:
        return f"autopilot heartbeat lost on {snap.url}"
    if snap.companion_age_s is None:
        return f"no companion heartbeat seen on {snap.url}"
    if snap.companion_age_s >= COMPANION_ALIVE_S:
        return f"companion heartbeat {snap.companion_age_s:.0f} s old on {snap.url}"
    return None


# --------------------------------------------------------------------------------------------
# CLI (I/O)


def configure(parser: argparse.ArgumentParser) -> None:
    # SUPPRESS: an absent sub-command flag must not overwrite the global ``--connect``.
    parser.add_argument("--connect", metavar="URL", default=argparse.SUPPRESS,
                        help="link URL, as for the service (default: mavlink.connect from --config); "
                             "e.g. udpout:127.0.0.1:14555 for the bundled sim's shared port")
    parser.add_argument("--interval", type=float, default=1.0, metavar="S", help="redraw period, seconds (default 1)")
    parser.add_argument("--count", type=int, default=0, metavar="N", help="exit after N redraws (default 0: until Ctrl-C)")
    parser.add_argument("--system-id", type=int, default=254, metavar="ID",
                        help="our MAVLink system id (default 254: not the GCS's 255, not the vehicle's)")
    parser.add_argument("--component-id", type=int, default=190, metavar="ID", help="our component id (default 190, a GCS)")
    parser.add_argument("--passive", action="store_true",
                        help="send nothing (no heartbeat, no requests): only for links that already deliver to us")
    parser.add_argument("--request-streams", action="store_true",
                        help="ask the autopilot for position, mission and ADS-B streams on this link "
                             "(ArduCopter sends almost nothing until asked; on the bundled sim the rates are global)")
    parser.add_argument("--plain", action="store_true", help="never clear the screen; print each table after the last")
    parser.add_argument("--check", action="store_true",
                        help="health probe: no table; after --count redraw periods (default 3) exit 0 if the "
                             "vehicle's heartbeat is live and the companion's heartbeat was seen in the last "
                             f"{COMPANION_ALIVE_S:g} s, else 1 with the reason on stderr")


def _check_args(args: argparse.Namespace) -> str | None:
    if not (args.interval > 0 and math.isfinite(args.interval)):
        return f"--interval must be > 0, got {args.interval}"
    if args.count < 0:
        return f"--count must be >= 0, got {args.count}"
    for name in ("system_id", "component_id"):
        v = getattr(args, name)
        if not 1 <= v <= 255:
            return f"--{name.replace('_', '-')} must be 1..255, got {v}"
    return None


def run(args: argparse.Namespace) -> int:
    problem = _check_args(args)
    if problem:
        print(f"companion status: error: {problem}", file=sys.stderr)
        return 2
    cfg = load_config(args.config)  # ConfigError -> one line from the dispatcher
    url = getattr(args, "connect", None) or cfg.mavlink.connect
    try:
        parse_url(url)
    except LinkError as exc:
        print(f"companion status: error: {exc}", file=sys.stderr)
        return 1
    try:
        return asyncio.run(_watch(args, cfg, url, sys.stdout))
    except LinkError as exc:
        print(f"companion status: error: {exc}", file=sys.stderr)
        return 1


async def _watch(args: argparse.Namespace, cfg: CompanionConfig, url: str, out: TextIO) -> int:
    from companion.runtime.vehicle_link import load_signing_key

    key = load_signing_key(cfg.mavlink.signing_key_file) if cfg.mavlink.signing_key_file else None
    conn = Connection(url, system_id=args.system_id, component_id=args.component_id, signing_key=key)
    await conn.open()
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    board = StatusBoard(tracking=cfg.tracking, heartbeat_timeout_s=cfg.mavlink.heartbeat_timeout_s,
                        url=conn.local_url())
    sub = conn.bus.subscribe(None, maxsize=20000)
    clear = out.isatty() and not args.plain
    hb = Heartbeat(type=codec.MAV_TYPE_GCS, autopilot=codec.MAV_AUTOPILOT_INVALID, system_status=codec.MAV_STATE_ACTIVE)
    next_draw = loop.time() + args.interval
    next_hb = loop.time()
    next_ask = loop.time()
    streams_asked = False
    draws = 0
    count = args.count or (3 if args.check else 0)
    try:
        while not stop.is_set():
            now = loop.time()
            if not args.passive:
                if now >= next_hb:
                    conn.send(hb)
                    next_hb = now + 1.0
                v = board.monitor.vehicle
                if v is not None and board.home is None and now >= next_ask:
                    conn.send(CommandLong(target_system=v.system_id, target_component=v.component_id,
                                          command=MAV_CMD_REQUEST_MESSAGE, param1=float(MSG_HOME_POSITION)))
                    next_ask = now + 2.0
                if v is not None and args.request_streams and not streams_asked:
                    for cmd in stream_requests(target_system=v.system_id, target_component=v.component_id):
                        conn.send(cmd)
                    streams_asked = True
            if now >= next_draw:
                snap = board.snapshot(now)
                if not args.check:
                    text = render(snap)
                    out.write(("\x1b[H\x1b[2J" + text) if clear else text + "\n")
                    out.flush()
                draws += 1
                next_draw += args.interval
                if next_draw < now:
                    next_draw = now + args.interval
                if count and draws >= count:
                    if args.check:
                        problem = health_problem(snap)
                        if problem:
                            print(f"companion status: unhealthy: {problem}", file=sys.stderr)
                            return 1
                    break
            timeout = max(0.0, min(next_draw, next_hb if not args.passive else next_draw) - loop.time())
            msg = await sub.get_within(timeout)  # not wait_for: see Subscription.get_within
            while msg is not None:
                board.observe(msg, loop.time())
                msg = sub.get_nowait()
    finally:
        sub.close()
        conn.close()
    return 0
