"""Two real processes on loopback: ``sim-vehicle`` (port 0, read back) and ``companion``."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from companion.mavlink.messages import MAV_COMP_ID_OBSTACLE_AVOIDANCE

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "config" / "scenarios"
_PORT_RE = re.compile(r"listening on udpin:127\.0\.0\.1:(\d+)")


@dataclass
class Proc:
    popen: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    _thread: threading.Thread | None = None

    @classmethod
    def start(cls, argv: list[str]) -> "Proc":
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             text=True, env=env, cwd=ROOT)
        proc = cls(popen=p)
        proc._thread = threading.Thread(target=proc._read, daemon=True)
        proc._thread.start()
        return proc

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))

    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, pattern: re.Pattern[str], timeout_s: float) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = pattern.search(line)
                if m:
                    return m
            if self.popen.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"no {pattern.pattern!r} within {timeout_s} s; output:\n{self.output()}")

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 30.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        if self._thread:
            self._thread.join(timeout=2)
        return self.popen.returncode


@dataclass
class Run:
    """One sim + companion run; ``summary`` and ``events`` are read after ``finish``."""

    tmp: Path
    sim: Proc
    port: int
    companion: Proc | None = None
    summary: dict[str, Any] | None = None

    @property
    def events_path(self) -> Path:
        return self.tmp / "events.jsonl"

    @property
    def state_path(self) -> Path:
        return self.tmp / "state.json"

    def events(self) -> list[dict[str, Any]]:
        if not self.events_path.exists():
            return []
        out = []
        for line in self.events_path.read_text().splitlines():
            if line.strip():
                out.append(json.loads(line))
        return out

    def start_companion(self, **config: Any) -> Proc:
        cfg = {"mission": {"state_file": str(self.state_path)}, "logging": {"level": "INFO"}}
        for section, values in config.items():
            cfg.setdefault(section, {}).update(values)
        cfg_path = self.tmp / "companion.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg))
        self.companion = Proc.start([
            sys.executable, "-m", "companion", "--config", str(cfg_path),
            "--connect", f"udpout:127.0.0.1:{self.port}", "--events", str(self.events_path),
        ])
        return self.companion

    def wait_event(self, kind: str, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for ev in self.events():
                if ev.get("type") == kind:
                    return ev
            if self.sim.popen.poll() is not None:
                break
            time.sleep(0.05)
        out = self.companion.output() if self.companion else ""
        raise AssertionError(f"no {kind!r} event within {timeout_s} s; companion output:\n{out}")

    def finish(self, timeout_s: float = 120.0) -> dict[str, Any]:
        try:
            self.sim.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.sim.stop()
            raise AssertionError(f"sim did not finish in {timeout_s} s:\n{self.sim.output()}") from None
        if self.companion is not None:
            rc = self.companion.stop()
            assert rc == 0, f"companion exited {rc}:\n{self.companion.output()}"
        self.summary = json.loads((self.tmp / "summary.json").read_text())
        return self.summary


def start_sim(tmp: Path, scenario: str | Path, *, speedup: float = 20.0, flavour: str = "ardupilot",
              extra: tuple[str, ...] = (), hold_for_companion: bool = True) -> Run:
    """Start ``sim-vehicle`` on a scenario (``udpin`` on port 0, read back).

    ``hold_for_companion``: the sim clock waits at t = 0 for the companion's first HEARTBEAT
    (component 196), so the encounter is the same however long the companion takes to start; at
    20x a head-on lasts ~3 s of wall time, and a loaded machine once spent that starting Python."""
    path = Path(scenario)
    if not path.is_absolute():
        path = SCENARIOS / path
    sim = Proc.start([
        sys.executable, "-m", "sim_vehicle", "--scenario", str(path), "--mavlink", "udpin:127.0.0.1:0",
        "--speedup", str(speedup), "--flavour", flavour, "--linger-s", "1",
        "--summary", str(tmp / "summary.json"), "--truth", str(tmp / "truth.jsonl"), *extra,
        *(("--hold-until-heartbeat", str(MAV_COMP_ID_OBSTACLE_AVOIDANCE)) if hold_for_companion else ()),
    ])
    port = int(sim.wait_for(_PORT_RE, 20.0).group(1))
    return Run(tmp=tmp, sim=sim, port=port)


def operator_waypoints(summary: dict[str, Any]) -> list[tuple[float, float, float]]:
    return [(round(m["lat_deg"], 6), round(m["lon_deg"], 6), round(m["alt_m"], 1))
            for m in summary["final_mission"] if m["command"] == 16]
