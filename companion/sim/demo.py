"""``companion demo``: the bundled SITL vehicle and the companion as two processes on loopback.

Runs ``sim-vehicle`` (listening on a loopback port it picks itself, read back from its stdout)
and the companion service (``udpout`` to that port) with the demo scenario sped up, shows a
progress line, then prints a short report and writes into ``--out``: ``summary.json`` (the sim's
ground-truth summary), ``truth.jsonl``, ``events.jsonl`` (the companion's decisions),
``companion.yaml`` (the config the companion ran with), logs of both processes, and
``demo.png`` (top view and altitude profile).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from companion.config import CompanionConfig, ConfigError, config_to_dict, load_config
from companion.core.geo import GeoOrigin, local_to_geodetic

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_SCENARIO = ROOT / "config" / "scenarios" / "demo.yaml"
_LISTEN_RE = re.compile(r"listening on (udpin:[\d.]+:(\d+))")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="FILE", default=str(DEFAULT_SCENARIO),
                        help="scenario YAML (default: config/scenarios/demo.yaml)")
    parser.add_argument("--out", metavar="DIR", default="out", help="output directory (default: out)")
    parser.add_argument("--speedup", type=float, default=10.0,
                        help="sim time per wall second (default: 10)")
    parser.add_argument("--flavour", choices=("ardupilot", "px4"), default="ardupilot",
                        help="autopilot flavour the sim emulates (default: ardupilot)")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")


def _load_scenario(path: str) -> Any:
    from sim_vehicle.scenario import load_scenario

    return load_scenario(path)


def companion_config_for(scenario: Any, base: CompanionConfig, state_file: Path) -> dict[str, Any]:
    """The companion config for a scenario: vehicle limits as the scenario's vehicle flies."""
    doc = config_to_dict(base)
    v = scenario.vehicle
    for key in ("type", "cruise_speed_mps", "min_speed_mps", "max_speed_mps", "max_bank_deg",
                "max_climb_mps", "max_descent_mps"):
        if hasattr(v, key):
            doc["vehicle"][key] = getattr(v, key)
    doc["mission"]["state_file"] = str(state_file)
    return doc


class _Proc:
    """A child process whose stdout is copied to a log file and scanned line by line."""

    def __init__(self, name: str, argv: list[str], log_path: Path, env: dict[str, str]) -> None:
        self.name = name
        self.log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            text=True, env=env, bufsize=1,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            self.lines.append(line.rstrip("\n"))

    def stop(self, timeout_s: float) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=2.0)
        self.log.close()
        return self.proc.returncode

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if not self.log.closed:
            self.log.close()


def run(args: argparse.Namespace) -> int:
    scenario = _load_scenario(args.scenario)
    base = load_config(args.config) if getattr(args, "config", None) else CompanionConfig()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "summary": out / "summary.json",
        "truth": out / "truth.jsonl",
        "events": out / "events.jsonl",
        "config": out / "companion.yaml",
        "state": out / "companion-state.json",
        "png": out / "demo.png",
    }
    for key in ("summary", "truth", "events", "state", "png"):
        paths[key].unlink(missing_ok=True)
    cfg_doc = companion_config_for(scenario, base, paths["state"])
    paths["config"].write_text(yaml.safe_dump(cfg_doc, sort_keys=False), encoding="utf-8")
    cfg = load_config(paths["config"])

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim = _Proc(
        "sim-vehicle",
        [sys.executable, "-m", "sim_vehicle", "--scenario", str(args.scenario), "--mavlink", "udpin:127.0.0.1:0",
         "--speedup", str(args.speedup), "--flavour", args.flavour,
         # the flight starts when the companion is up, so the report shows the same flight on
         # a fast machine and a loaded one
         "--hold-until-heartbeat", str(cfg.mavlink.component_id),
         "--truth", str(paths["truth"]), "--summary", str(paths["summary"])],
        out / "sim-vehicle.log", env,
    )
    comp: _Proc | None = None
    try:
        port = _wait_for_port(sim, timeout_s=20.0)
        print(f"demo: {scenario.name}: sim-vehicle on udpin:127.0.0.1:{port} ({args.flavour}, {args.speedup:g}x), "
              f"companion connecting with udpout:127.0.0.1:{port}")
        comp = _Proc(
            "companion",
            [sys.executable, "-m", "companion", "--config", str(paths["config"]),
             "--connect", f"udpout:127.0.0.1:{port}", "--events", str(paths["events"])],
            out / "companion.log", env,
        )
        _wait_with_progress(sim, comp, scenario.duration_s, args.speedup)
    finally:
        rc_comp = comp.stop(timeout_s=15.0) if comp else None
        sim.stop(timeout_s=10.0)
        sim.close()
        if comp:
            comp.close()
    if not paths["summary"].exists():
        print(f"demo: error: the sim wrote no summary; see {out / 'sim-vehicle.log'}", file=sys.stderr)
        return 1
    summary = json.loads(paths["summary"].read_text())
    events = _read_jsonl(paths["events"])
    report_ok = print_report(scenario, cfg, summary, events)
    if rc_comp not in (0, None, -signal.SIGINT, 130):
        print(f"demo: warning: companion exited with status {rc_comp}; see {out / 'companion.log'}")
    if not args.no_plot:
        _plot(scenario, cfg, summary, events, paths)
    for key in ("summary", "events", "truth", "png"):
        if paths[key].exists():
            print(f"  wrote {paths[key]}")
    return 0 if report_ok else 1


def _wait_for_port(sim: _Proc, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in list(sim.lines):
            m = _LISTEN_RE.search(line)
            if m:
                return int(m.group(2))
        if sim.proc.poll() is not None:
            break
        time.sleep(0.05)
    tail = "\n".join(sim.lines[-5:])
    raise ConfigError(f"sim-vehicle did not report its port within {timeout_s:g} s:\n{tail}")


def _wait_with_progress(sim: _Proc, comp: _Proc, duration_s: float, speedup: float) -> None:
    t0 = time.monotonic()
    tty = sys.stdout.isatty()
    last_print = -1.0
    while sim.proc.poll() is None:
        elapsed = time.monotonic() - t0
        sim_t = min(duration_s, elapsed * speedup)
        if comp.proc.poll() is not None:
            print(f"\ndemo: the companion exited early (status {comp.proc.returncode}); see its log", file=sys.stderr)
            break
        if tty or elapsed - last_print >= 5.0:
            line = f"demo: sim time ~{sim_t:5.0f} / {duration_s:.0f} s ({100 * sim_t / duration_s:3.0f}%)"
            print(("\r" + line) if tty else line, end="" if tty else "\n", flush=True)
            last_print = elapsed
        time.sleep(0.25)
    if tty:
        print()


def _read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if line:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a line cut by a kill: the rest is still worth reporting
    return rows


def operator_mission_matches(scenario: Any, summary: dict[str, Any], tol_m: float = 1.0) -> bool:
    """True if the vehicle's final mission is the scenario's (operator's) mission."""
    final = [m for m in summary.get("final_mission", []) if int(m.get("command", 16)) == 16]
    origin = GeoOrigin(lat_deg=scenario.origin.lat_deg, lon_deg=scenario.origin.lon_deg,
                       alt_amsl_m=scenario.origin.alt_amsl_m)
    want = [local_to_geodetic(origin, w.north_m, w.east_m, w.alt_m) for w in scenario.mission]
    if final and len(final) == len(want) + 1:
        final = final[1:]  # ArduPilot: item 0 is home
    if len(final) != len(want):
        return False
    m_lat = origin.metres_per_deg_lat
    m_lon = origin.metres_per_deg_lon
    for f, (lat, lon, _alt) in zip(final, want):
        if math.hypot((f["lat_deg"] - lat) * m_lat, (f["lon_deg"] - lon) * m_lon) > tol_m:
            return False
    return True


def print_report(scenario: Any, cfg: CompanionConfig, summary: dict[str, Any], events: list[dict[str, Any]]) -> bool:
    rs = cfg.safety.radius_m
    manoeuvres: dict[str, list[str]] = {}
    for ev in events:
        if ev.get("type") == "manoeuvre":
            kind = str(ev.get("manoeuvre", "?"))
            for tid in ev.get("threat_ids", [ev.get("track_id")]):
                if tid is None:
                    continue
                lst = manoeuvres.setdefault(str(tid), [])
                if not lst or lst[-1] != kind:
                    lst.append(kind)
    sensors = {str(t.id): t.sensor for t in scenario.traffic}
    ca = summary.get("closest_approach", {})
    print(f"\n{scenario.name}: {summary.get('sim_time_s', 0):.0f} s of sim time, safety radius RS = {rs:g} m")
    print(f"  {'traffic':>10}  {'sensor':6}  {'manoeuvre':18}  {'closest':>9}  {'horiz':>7}  {'vert':>6}  result")
    ok = True
    for tid in sorted(ca, key=lambda k: ca[k]["distance_m"]):
        c = ca[tid]
        clear = c["distance_m"] >= rs
        ok &= clear
        label = f"{int(tid):06X}" if sensors.get(tid) == "adsb" else tid
        man = ",".join(manoeuvres.get(tid, [])) or "-"
        print(f"  {label:>10}  {sensors.get(tid, '?'):6}  {man:18}  {c['distance_m']:7.0f} m  "
              f"{c['horizontal_m']:5.0f} m  {c['vertical_m']:4.0f} m  {'clear' if clear else 'LOSS OF SEPARATION'}")
    completed = bool(summary.get("completed"))
    restored = operator_mission_matches(scenario, summary)
    nominal = summary.get("nominal_path_length_m") or 0.0
    flown = summary.get("path_length_m") or 0.0
    dev = 100.0 * (flown - nominal) / nominal if nominal else float("nan")
    print(f"  minimum separation {summary.get('min_distance_m', float('nan')):.0f} m (RS {rs:g} m); "
          f"mission uploads {summary.get('mission_uploads', 0)}")
    print(f"  mission completed: {'yes' if completed else 'NO'}; "
          f"final mission is the operator's: {'yes' if restored else 'NO'}")
    print(f"  path flown {flown:.0f} m vs nominal {nominal:.0f} m ({dev:+.1f}%)")
    return ok and completed and restored


def _plot(scenario: Any, cfg: CompanionConfig, summary: dict[str, Any], events: list[dict[str, Any]],
          paths: dict[str, Path]) -> None:
    try:
        from companion.sim.plot import PlotInput, render_png, waypoints_from_events
    except ImportError:  # pragma: no cover
        return
    rows = _read_jsonl(paths["truth"])
    if not rows:
        print("demo: no truth log to plot")
        return
    try:
        render_png(paths["png"], PlotInput(
            title=f"{scenario.name}: companion ({cfg.planner.strategy}) against sim-vehicle over MAVLink",
            truth_rows=rows,
            route=[{"north_m": w.north_m, "east_m": w.east_m, "alt_m": w.alt_m} for w in scenario.mission],
            avoidance_waypoints=waypoints_from_events(events),
            closest_approach=summary.get("closest_approach"),
            safety_radius_m=cfg.safety.radius_m,
            safety_half_height_m=cfg.safety.height_m if cfg.safety.volume == "cylinder" else None,
        ))
    except Exception as exc:  # a plotting failure must not hide the report above
        print(f"demo: could not draw the plot: {exc}", file=sys.stderr)
