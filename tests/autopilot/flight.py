"""One flight against a real autopilot: SITL, ground station, the ``companion`` process,
ADS-B intruders, and the facts a test judges (separation on the autopilot's own positions,
uploads, STATUSTEXT, the mission left on the vehicle, completion).

A flight collects facts and does not assert: the tests do. A harness step that cannot be done
(SITL does not boot, refuses to arm) raises FlightError with the SITL log tail.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from tests.autopilot import sitl
from tests.autopilot.encounter import Intruder, Separation, place, separation, to_ne, from_ne
from tests.autopilot.gcs import Gcs, GcsError, Item, mavlink

ROOT = sitl.ROOT
HOME = (-35.363261, 149.165230, 584.0)
RADIUS_M = 100.0  # safety.radius_m for every flight, as in the issue
# Faster than real time, but not so fast that the test itself starves the companion: at PX4's
# speed factor 4 the companion (sharing 2 cores with two autopilots) fell behind PX4's onboard
# stream (decision cycles up to 9 s wall, heartbeats missed, transfers timed out); at 2 it kept up.
ARDUPILOT_SPEEDUP = int(os.environ.get("ARDUPILOT_SPEEDUP", "4"))
PX4_SPEEDUP = int(os.environ.get("PX4_SPEEDUP", "2"))
T_CONFLICT_S = 45.0  # first ADS-B report this long (vehicle time) before the zero-miss point
AFTER_S = 40.0  # the route goes on this long past the conflict point


class FlightError(RuntimeError):
    """The harness could not fly the mission (not a finding about the companion)."""


@dataclass(frozen=True, kw_only=True)
class Vehicle:
    name: str
    autopilot: str  # "ardupilot" | "px4"
    kind: str  # ardupilot: "copter"/"plane"; px4: "quad"/"plane"
    preset: str
    alt_m: float
    first_leg_m: float
    speed_param: str  # the autopilot parameter the cruise speed comes from
    speed_scale: float  # parameter units -> m/s
    wall_budget_s: float


VEHICLES = {
    "arducopter": Vehicle(name="arducopter", autopilot="ardupilot", kind="copter", preset="arducopter.yaml", alt_m=60.0,
                          first_leg_m=100.0, speed_param="WPNAV_SPEED", speed_scale=0.01, wall_budget_s=420),
    "arduplane": Vehicle(name="arduplane", autopilot="ardupilot", kind="plane", preset="arduplane.yaml", alt_m=80.0,
                         first_leg_m=500.0, speed_param="AIRSPEED_CRUISE", speed_scale=1.0, wall_budget_s=420),
    "px4quad": Vehicle(name="px4quad", autopilot="px4", kind="quad", preset="px4.yaml", alt_m=60.0,
                       first_leg_m=60.0, speed_param="MPC_XY_CRUISE", speed_scale=1.0, wall_budget_s=480),
    "px4plane": Vehicle(name="px4plane", autopilot="px4", kind="plane", preset="px4plane.yaml", alt_m=80.0,
                        first_leg_m=500.0, speed_param="FW_AIRSPD_TRIM", speed_scale=1.0, wall_budget_s=480),
}


@dataclass
class FlightResult:
    vehicle: str
    geometry: str
    companion: bool
    workdir: Path
    radius_m: float = RADIUS_M
    height_m: float = 0.0
    cruise_mps: float = 0.0
    separations: list[Separation] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    statustext: list[str] = field(default_factory=list)
    operator_mission: list[Item] = field(default_factory=list)
    final_mission: list[Item] | None = None
    final_mission_error: str | None = None
    completed: bool = False
    first_report_t_s: float | None = None
    wall_s: float = 0.0
    sim_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    companion_exit: int | None = None  # the companion's exit status if it died during the flight

    # ---- the facts, as the tests and the results table use them
    def uploads(self) -> list[dict]:
        return [e for e in self.events if e.get("type") == "upload"]

    def failed_uploads(self) -> list[dict]:
        return [e for e in self.events if e.get("type") == "error" and "upload" in str(e.get("what", ""))]

    def restores(self) -> list[dict]:
        return [e for e in self.events if e.get("type") == "restore"]

    def report_to_accept_s(self) -> float | None:
        ups = self.uploads()
        if not ups or self.first_report_t_s is None:
            return None
        return float(ups[0]["t_s"]) - self.first_report_t_s

    def mission_restored(self) -> tuple[bool, str]:
        if self.final_mission is None:
            return False, f"could not download the mission: {self.final_mission_error}"
        want = self.operator_mission[1:] if self.autopilot == "ardupilot" else self.operator_mission
        got = self.final_mission[1:] if self.autopilot == "ardupilot" else self.final_mission
        if len(want) != len(got):
            return False, f"{len(got)} items on the vehicle, operator mission has {len(want)}: {got}"
        for i, (w, g) in enumerate(zip(want, got)):
            if not w.same_meaning(g):
                return False, f"item {i} differs: wanted {w}, vehicle has {g}"
        return True, "same as uploaded"

    @property
    def autopilot(self) -> str:
        return VEHICLES[self.vehicle].autopilot

    def protocol_complaints(self) -> list[str]:
        return [s for s in self.statustext if "got MISSION_ITEM" in s or "Mission rejected" in s]

    def summary(self) -> str:
        seps = ", ".join(f"{s.icao:06X}: h {s.min_horizontal_m:.1f} m / 3-D {s.min_3d_m:.1f} m" for s in self.separations)
        return (f"{self.vehicle} {self.geometry} companion={self.companion}: {seps}; uploads {len(self.uploads())} ok "
                f"{len(self.failed_uploads())} failed, restores {len(self.restores())}, report->accept "
                f"{self.report_to_accept_s()}, completed {self.completed}, restored {self.mission_restored()[0]}, "
                f"complaints {self.protocol_complaints()}, wall {self.wall_s:.0f} s sim {self.sim_s:.0f} s; "
                f"notes {self.notes}; files {self.workdir}")

    def as_row(self) -> dict:
        return {"vehicle": self.vehicle, "geometry": self.geometry, "companion": self.companion,
                "min_horizontal_m": [round(s.min_horizontal_m, 1) for s in self.separations],
                "min_3d_m": [round(s.min_3d_m, 1) for s in self.separations],
                "lost": [s.lost for s in self.separations], "uploads_ok": len(self.uploads()),
                "uploads_failed": len(self.failed_uploads()), "restores": len(self.restores()),
                "report_to_accept_s": self.report_to_accept_s(), "completed": self.completed,
                "restored": self.mission_restored()[0],
                "restored_detail": self.mission_restored()[1], "complaints": self.protocol_complaints(),
                "wall_s": round(self.wall_s, 1), "sim_s": round(self.sim_s, 1), "notes": self.notes,
                "cruise_mps": self.cruise_mps, "companion_exit": self.companion_exit}


def preset_config(v: Vehicle) -> dict:
    """The vehicle's preset file (config/<preset>), as YAML data."""
    return yaml.safe_load((ROOT / "config" / v.preset).read_text())


def _preset_for(v: Vehicle, workdir: Path, sysid: int) -> tuple[Path, float]:
    """The vehicle's preset with ``safety.radius_m`` 100 (like the issue), the vehicle's system
    id and a state file in the flight's directory. Returns (path, safety.height_m)."""
    cfg = preset_config(v)
    cfg.setdefault("safety", {})["radius_m"] = RADIUS_M
    cfg.setdefault("mavlink", {}).update(system_id=sysid, target_system=sysid)
    cfg["mavlink"].pop("connect", None)
    cfg.setdefault("mission", {})["state_file"] = str(workdir / "companion-state.json")
    path = workdir / "companion.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path, float(cfg["safety"].get("height_m", 50.0))


def _mission(v: Vehicle, cruise_mps: float) -> list[Item]:
    """A straight route north of home: takeoff, WP A ``first_leg_m`` out, WP B far enough for the
    encounter (``T_CONFLICT_S`` + ``AFTER_S`` at cruise beyond A)."""
    ref = HOME[:2]
    leg_m = cruise_mps * 1.15 * (T_CONFLICT_S + AFTER_S) + 150.0

    def at(north_m: float) -> tuple[int, int]:
        lat, lon = from_ne(north_m, 0.0, ref)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    ax, ay = at(v.first_leg_m)
    bx, by = at(v.first_leg_m + leg_m)
    nan = float("nan")
    if v.autopilot == "ardupilot":
        hx, hy = at(0.0)
        items = [Item(command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=0, x=hx, y=hy, z=HOME[2])]
        items.append(Item(command=mavlink.MAV_CMD_NAV_TAKEOFF, frame=6, z=v.alt_m,
                          param1=15.0 if v.kind == "plane" else 0.0))
        items += [Item(command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=6, x=ax, y=ay, z=v.alt_m),
                  Item(command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=6, x=bx, y=by, z=v.alt_m)]
        return items
    tx, ty = at(0.0 if v.kind == "quad" else 250.0)
    return [Item(command=mavlink.MAV_CMD_NAV_TAKEOFF, frame=6, x=tx, y=ty, z=v.alt_m, param4=nan),
            Item(command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=6, x=ax, y=ay, z=v.alt_m, param4=nan),
            Item(command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=6, x=bx, y=by, z=v.alt_m, param4=nan)]


def _last_error(log: Path) -> str:
    """The last exception line (or last line) of the companion's log."""
    with contextlib.suppress(OSError):
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
        errs = [ln for ln in lines if "Error" in ln or "Exception" in ln]
        return (errs or lines or [""])[-1][:300]
    return ""


def _read_events(path: Path) -> list[dict]:
    out = []
    with contextlib.suppress(OSError):
        for line in path.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(line))
    return out


NO_ENCOUNTER = "no encounter was flown"


def fly_retrying(vehicle: str, geometry: str, *, companion: bool, workdir: Path,
                 fly_fn: Callable[..., FlightResult] | None = None) -> FlightResult:
    """:func:`fly`, and once more in a fresh ``workdir`` when the first attempt failed before
    any encounter was flown (the SITL's own trouble, nothing the companion is judged on: PX4's
    SIH once lost its simulated baro, compass and battery during the climb with two flights
    sharing 2 cores). The retried flight says so in its notes; any other failure, or a second
    one, is raised."""
    fly_fn = fly_fn or fly
    try:
        return fly_fn(vehicle, geometry, companion=companion, workdir=workdir)
    except FlightError as exc:
        if NO_ENCOUNTER not in str(exc):
            raise
        first = str(exc).splitlines()[0]
    res = fly_fn(vehicle, geometry, companion=companion, workdir=workdir.with_name(workdir.name + "-retry"))
    res.notes.append(f"flown a second time: the first attempt failed before the encounter ({first})")
    return res


def fly(vehicle: str, geometry: str, *, companion: bool, workdir: Path) -> FlightResult:
    v = VEHICLES[vehicle]
    workdir.mkdir(parents=True, exist_ok=True)
    res = FlightResult(vehicle=vehicle, geometry=geometry, companion=companion, workdir=workdir)
    wall0 = time.monotonic()
    procs: list[sitl.Process] = []
    comp: subprocess.Popen | None = None
    gcs: Gcs | None = None
    comp_res: sitl.UdpReservation | None = None
    try:
        if v.autopilot == "ardupilot":
            gcs = Gcs("udpin:127.0.0.1:0", target_system=1)
            comp_res = sitl.reserve_udp_port() if companion else None
            comp_port = comp_res.port if comp_res else None
            proc, _n = sitl.start_ardupilot(v.kind, workdir, gcs_port=gcs.port, companion_port=comp_port, home=HOME,
                                            speedup=ARDUPILOT_SPEEDUP)
            sysid = 1
            comp_url = f"udpin:127.0.0.1:{comp_port}"
        else:
            proc, n = sitl.start_px4(v.kind, workdir, home=HOME, speed_factor=PX4_SPEEDUP)
            sysid = n + 1
            gcs = Gcs(f"udpout:127.0.0.1:{18570 + n}", target_system=sysid)
            comp_url = f"udpin:127.0.0.1:{14540 + n}"
        procs.append(proc)
        deadline = wall0 + v.wall_budget_s

        def need(ok, what: str) -> None:
            if not ok:
                raise FlightError(f"{vehicle}: {what}\n--- SITL log tail:\n{proc.log_tail()}\n--- STATUSTEXT: "
                                  f"{gcs.statustexts()[-15:]}")

        need(gcs.wait("HEARTBEAT", 60.0, lambda m: m.get_srcComponent() == 1), "no heartbeat within 60 s")
        for msg_id, hz in ((33, 10.0), (42, 2.0), (242, 1.0), (24, 1.0)):
            gcs.set_interval(msg_id, hz)
        if v.autopilot == "px4":
            for name, value in (("COM_RC_IN_MODE", 4), ("NAV_DLL_ACT", 0), ("NAV_RCL_ACT", 0),
                                ("MIS_TKO_LAND_REQ", 0), ("COM_RCL_EXCEPT", 4)):
                gcs.set_param(name, value)
        raw = gcs.get_param(v.speed_param)
        need(raw is not None, f"cannot read {v.speed_param}")
        res.cruise_mps = raw * v.speed_scale
        t_home = time.monotonic() + 120.0
        while gcs.rec.home is None and time.monotonic() < t_home:
            gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242, timeout_s=1.0, tries=1)
            time.sleep(1.0)
        need(gcs.rec.home is not None, "no HOME_POSITION within 120 s")
        res.operator_mission = _mission(v, res.cruise_mps)
        try:
            gcs.upload(res.operator_mission)
        except GcsError as exc:
            need(False, str(exc))
        time.sleep(1.0)
        if companion:
            cfg_path, res.height_m = _preset_for(v, workdir, sysid)
            events = workdir / "events.jsonl"
            if comp_res is not None:
                comp_res.release()  # the companion binds it now
            with open(workdir / "companion.log", "wb") as log:
                comp = subprocess.Popen([sys.executable, "-m", "companion", "--config", str(cfg_path), "--connect",
                                         comp_url, "--events", str(events)], cwd=workdir, stdout=log,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=sitl.die_with_parent,
                                        env=dict(os.environ, PYTHONPATH=str(ROOT)))
            t_dl = time.monotonic() + 60.0
            while time.monotonic() < t_dl and not any(e.get("type") == "operator_mission" for e in _read_events(events)):
                need(comp.poll() is None, f"companion exited with {comp.returncode}: "
                     f"{(workdir / 'companion.log').read_text()[-2000:]}")
                time.sleep(0.5)
            if not any(e.get("type") == "operator_mission" for e in _read_events(events)):
                # A finding about the companion, not the harness: fly on and let the test judge.
                res.notes.append("the companion had not downloaded the operator mission 60 s after it started")
        else:
            res.height_m = float(preset_config(v)["safety"]["height_m"])
        _launch(v, gcs, need)

        # Fly: wait for the long leg, then place the intruders from the vehicle's own report.
        last_seq = len(res.operator_mission) - 1
        ref = HOME[:2]
        leg_a_n = v.first_leg_m
        intruders: list[Intruder] = []
        next_report = math.inf
        conflict_t = math.inf
        while time.monotonic() < deadline:
            need(proc.alive(), "SITL exited during the flight")
            snap = gcs.rec
            fix = snap.fixes[-1] if snap.fixes else None
            if fix is not None and not intruders:
                cur = snap.current[-1][1] if snap.current else -1
                n, e = to_ne(fix.lat_deg, fix.lon_deg, ref)
                gs = math.hypot(fix.vn_mps, fix.ve_mps)
                if cur == last_seq and n > leg_a_n + 30.0 and gs > 0.7 * res.cruise_mps and abs(fix.rel_alt_m - v.alt_m) < 8:
                    intruders = place(geometry, own_north_m=n, own_east_m=e, own_alt_amsl_m=fix.alt_amsl_m,
                                      own_vn_mps=fix.vn_mps, own_ve_mps=fix.ve_mps, t0_s=fix.t_s,
                                      t_conflict_s=T_CONFLICT_S)
                    res.first_report_t_s = fix.t_s
                    next_report = fix.t_s
                    conflict_t = fix.t_s + T_CONFLICT_S + (8.0 if geometry == "two_intruders" else 0.0)
            if intruders and gcs.t_s >= next_report:
                for it in intruders:
                    pn, pe, pa = it.at(gcs.t_s)
                    lat, lon = from_ne(pn, pe, ref)
                    gcs.send_adsb(icao=it.icao, lat_deg=lat, lon_deg=lon, alt_amsl_m=pa, heading_rad=it.heading_rad,
                                  speed_mps=it.speed_mps, climb_mps=it.vu_mps, callsign=it.callsign)
                next_report += 1.0
            if intruders and gcs.t_s > conflict_t + 10.0 and _completed(gcs, v, res.operator_mission, conflict_t):
                break
            time.sleep(0.02)
        need(intruders, f"the vehicle never settled on the long leg ({NO_ENCOUNTER})")
        res.completed = _completed(gcs, v, res.operator_mission, conflict_t)
        if not res.completed:
            res.notes.append(f"last waypoint not reached by sim t {gcs.t_s:.0f} s (conflict at {conflict_t:.0f} s)")
        if companion:
            # The restore may trail the arrival slightly: give it 15 s of vehicle time.
            t_end = gcs.t_s + 15.0
            while gcs.t_s < t_end and time.monotonic() < deadline + 30 and \
                    not any(e.get("type") == "restore" for e in _read_events(workdir / "events.jsonl")):
                time.sleep(0.2)
        try:
            res.final_mission = gcs.download()
        except GcsError as exc:
            res.final_mission_error = str(exc)
        snap = gcs.snapshot()
        track = [(f.t_s, *to_ne(f.lat_deg, f.lon_deg, ref), f.alt_amsl_m) for f in snap.fixes
                 if f.t_s >= (res.first_report_t_s or 0.0)]
        res.separations = [separation(track, it, radius_m=RADIUS_M, height_m=res.height_m) for it in intruders]
        res.statustext = [s for _, _, s in snap.statustext]
        res.sim_s = gcs.t_s
    finally:
        if comp_res is not None:
            comp_res.release()
        if comp is not None:
            if comp.poll() is not None:
                res.companion_exit = comp.returncode
                res.notes.append(f"companion exited during the flight with {comp.returncode}: "
                                 + _last_error(workdir / "companion.log"))
            if comp.poll() is None:
                comp.send_signal(signal.SIGTERM)
                try:
                    comp.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    comp.kill()
                    comp.wait(timeout=5)
            res.events = _read_events(workdir / "events.jsonl")
        for p in procs:
            p.stop()
        if gcs is not None:
            gcs.close()
        res.wall_s = time.monotonic() - wall0
        with contextlib.suppress(Exception):
            (workdir / "result.json").write_text(json.dumps(res.as_row(), indent=1))
    return res


FINISHED_TEXTS = ("Mission complete", "Mission finished")  # ArduPilot, PX4


def _completed(gcs: Gcs, v: Vehicle, mission: list[Item], after_t_s: float) -> bool:
    """The vehicle flew the route to its end after the encounter: it came within reach of the
    final waypoint (its own positions; 120 m covers a plane's loiter circle) and the autopilot
    said so (MISSION_ITEM_REACHED of the last item, or its mission-finished STATUSTEXT)."""
    last = mission[-1]
    ref = HOME[:2]
    fn, fe = to_ne(last.x * 1e-7, last.y * 1e-7, ref)
    near = any(f.t_s > after_t_s and math.hypot(*(a - b for a, b in zip(to_ne(f.lat_deg, f.lon_deg, ref), (fn, fe)))) < 120.0
               for f in gcs.rec.fixes[-3000:])
    said = any(seq == len(mission) - 1 and t > after_t_s for t, seq in gcs.rec.reached) or \
        any(t > after_t_s and any(w in text for w in FINISHED_TEXTS) for t, _, text in gcs.rec.statustext)
    return near and said


def _launch(v: Vehicle, gcs: Gcs, need) -> None:
    """Arm and start the mission the way each autopilot's documentation says."""
    def arm() -> None:
        t_arm = time.monotonic() + 150.0
        while time.monotonic() < t_arm:
            if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout_s=2.0, tries=1) == 0:
                return
            time.sleep(2.0)
        need(False, "arming refused for 150 s")

    def mode(*params: float) -> None:
        # PX4 refuses AUTO.MISSION for a few seconds after an upload (mission feasibility check).
        t_mode = time.monotonic() + 30.0
        while time.monotonic() < t_mode:
            if gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, *params) == 0:
                return
            time.sleep(1.0)
        need(False, f"mode {params} refused for 30 s; STATUSTEXT {gcs.statustexts()[-5:]}")

    if v.autopilot == "ardupilot" and v.kind == "copter":
        mode(4.0)  # GUIDED
        arm()
        need(gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, v.alt_m) == 0, "takeoff refused")
        t_up = time.monotonic() + 120.0
        while time.monotonic() < t_up and not (gcs.rec.fixes and gcs.rec.fixes[-1].rel_alt_m > v.alt_m - 3.0):
            time.sleep(0.2)
        need(gcs.rec.fixes and gcs.rec.fixes[-1].rel_alt_m > v.alt_m - 3.0, "takeoff did not reach route altitude")
        mode(3.0)  # AUTO
    elif v.autopilot == "ardupilot":
        mode(0.0)  # MANUAL
        arm()
        mode(10.0)  # AUTO: flies the takeoff item
    else:
        time.sleep(2.0)
        rejected = [s for s in gcs.statustexts() if "Mission rejected" in s]
        need(not rejected, f"PX4 rejected the operator mission: {rejected}")
        mode(4.0, 4.0)  # AUTO.MISSION
        arm()
