"""Shared helpers for the sim_vehicle tests (a uniquely named module, not a conftest)."""

from __future__ import annotations

import collections
import copy
import itertools
from pathlib import Path
from typing import Any

from sim_vehicle.scenario import Scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "config" / "scenarios"

BASE: dict[str, Any] = {
    "name": "unit",
    "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
    "duration_s": 400,
    "vehicle": {"start": {"north_m": 0, "east_m": 0, "alt_m": 100, "heading_deg": 0}},
    "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 4000, "east_m": 0, "alt_m": 100}],
    "traffic": [],
}


def scenario(**overrides: Any) -> Scenario:
    d = copy.deepcopy(BASE)
    d.update(copy.deepcopy(overrides))
    return scenario_from_dict(d)


def scenario_dict(**overrides: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    d.update(copy.deepcopy(overrides))
    return d


import os
import subprocess
import sys
import time


class SimProcess:
    """A ``python -m sim_vehicle`` child bound to an ephemeral loopback port."""

    def __init__(self, scenario_path: Path | str, *args: str, speedup: float = 10.0) -> None:
        cmd = [sys.executable, "-m", "sim_vehicle", "--scenario", str(scenario_path),
               "--mavlink", "udpin:127.0.0.1:0", "--speedup", str(speedup), *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     cwd=str(REPO), env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.port = 0
        self._ended: tuple[int, str, str] | None = None
        deadline = time.monotonic() + 15
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.startswith("sim-vehicle: listening on udpin:127.0.0.1:"):
                self.port = int(line.strip().rsplit(":", 1)[1])
                break
        if not self.port:
            self.proc.kill()
            raise RuntimeError(f"sim-vehicle did not start: {self.proc.stderr.read() if self.proc.stderr else ''}")

    def stop(self, timeout: float = 10.0) -> tuple[int, str, str]:
        """Terminate (if running) and collect the output; a second call returns the first's."""
        if self._ended is None:
            if self.proc.poll() is None:
                self.proc.terminate()
            out, err = self.proc.communicate(timeout=timeout)
            self._ended = (self.proc.returncode, out, err)
        return self._ended

    def stop_and_describe(self) -> str:
        """For failure messages: stop the sim (if still running) and say how it ended: its last
        stdout line (``finished at t=..., completed=...``) and its stderr (which names every peer
        address it heard)."""
        running = self.proc.poll() is None
        try:
            rc, out, err = self.stop()
        except subprocess.TimeoutExpired as exc:
            return f"could not be stopped: {exc}"
        how = "was running; stopped" if running else "had exited"
        last = out.strip().splitlines()[-1] if out.strip() else ""
        return f"{how} (code {rc}); its last line: {last!r}; its stderr: {err[-3000:]!r}"

    def wait(self, timeout: float = 30.0) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        self._ended = (self.proc.returncode, out, err)
        return self._ended


# Client system ids: each client its own, and none the usual ground-station id 255. The sim, like
# ArduPilot's routing, sends a reply to wherever its (system, component) was heard last; a
# (255, 190) heartbeat from anything else on loopback that reaches the sim's port (a stray from an
# earlier test whose ephemeral port the kernel handed to this sim) would take the replies away
# from the test's own client. Such a heartbeat reproduces what a fresh-clone CI run once saw (a
# MISSION_ACK that never came within 30 s); where that run's stray came from was not found.
_client_ids = itertools.cycle(range(200, 250))


def client(port: int, source_system: int | None = None, source_component: int = 190):
    """A pymavlink client that has announced itself to the sim (so that the sim answers it).
    ``source_system`` None: the next of the ids 200-249 in turn, so clients of one test differ."""
    from pymavlink import mavutil

    sysid = next(_client_ids) if source_system is None else source_system
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                   source_component=source_component, dialect="ardupilotmega")
    m.mav.heartbeat_send(6, 8, 0, 0, 0)
    return m


def recv(m, type_, timeout: float = 5.0, cond=None):
    """The next ``type_`` message (that meets ``cond``) within ``timeout`` s of wall time. On
    failure the message lists what did arrive, by type and source, so a CI log says whether the
    link was dead, flooded or answering someone else."""
    deadline = time.monotonic() + timeout
    seen: collections.Counter = collections.Counter()
    while (now := time.monotonic()) < deadline:
        msg = m.recv_match(blocking=True, timeout=max(0.01, deadline - now))
        if msg is None:
            continue
        seen[f"{msg.get_type()} from {msg.get_srcSystem()}/{msg.get_srcComponent()}"] += 1
        if msg.get_type() == type_ and (cond is None or cond(msg)):
            return msg
    got = ", ".join(f"{k}: {n}" for k, n in seen.most_common(12)) or "nothing"
    raise AssertionError(f"no {type_} within {timeout} s (client {m.mav.srcSystem}/{m.mav.srcComponent}); "
                         f"received instead: {got}")
