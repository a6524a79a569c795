"""Ground-station view, end to end: sim-vehicle, the companion and a pymavlink "ground station"
share the sim's one udpin port (as QGC/MAVProxy and a companion share an ArduPilot). During an
avoidance the ground station must see the companion's HEARTBEAT, COLLISION and STATUSTEXT
(routed by the sim like ArduPilot), never the companion's mission traffic to the autopilot, and
``companion status`` must show the intruder as a threat."""

from __future__ import annotations

import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.sim.demo import operator_mission_matches
from sim_vehicle.scenario import load_scenario
from tests.fakes.sim_process import SCENARIOS, Proc, start_sim

pytestmark = pytest.mark.timeout(120)
INTRUDER = 0xA1B2C3
COMPANION = (1, 196)


class GroundStation:
    """A GCS on 127.0.0.1 port 0 (system 255, component 190) talking to the sim's port: sends a
    1 Hz HEARTBEAT (so the sim knows it) and records every message it receives."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.dest = ("127.0.0.1", port)
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = mav.MAVLink(None)
        self.msgs: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                hb = self.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
                self.sock.sendto(bytes(hb.pack(self.mav)), self.dest)
                next_hb = now + 1.0
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.msgs.extend(m for m in (self.rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def from_companion(self, type_: str) -> list[Any]:
        return [m for m in self.msgs if m.get_type() == type_ and (m.get_srcSystem(), m.get_srcComponent()) == COMPANION]


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_ground_station_and_status_see_the_companions_avoidance(tmp_path: Path, flavour: str) -> None:
    # --linger-s is sim time: the default 1 s is 50 ms of wall time at 20x, and the restore's
    # STATUSTEXT follows its read-back, which on a loaded machine (4 test workers on 2 cores)
    # once came after the sim had gone; 60 s of sim time keeps it routing for 3 s more
    run = start_sim(tmp_path, "head_on.yaml", speedup=20.0, flavour=flavour, extra=("--linger-s", "60"))
    gcs = GroundStation(run.port)
    status = Proc.start([sys.executable, "-m", "companion", "status", "--connect", f"udpout:127.0.0.1:{run.port}",
                         "--interval", "0.5", "--plain"])
    try:
        run.start_companion()
        summary = run.finish()
    finally:
        status_rc = status.stop(signal.SIGINT)
        gcs.close()

    # The flight itself went as it must (so the messages below describe a real avoidance).
    assert summary["min_distance_m"] >= 150.0 and summary["completed"]
    assert operator_mission_matches(load_scenario(SCENARIOS / "head_on.yaml"), summary)

    # The ground station saw the companion: heartbeat, COLLISION about the intruder, STATUSTEXTs.
    hbs = gcs.from_companion("HEARTBEAT")
    assert hbs and all(h.type == mav.MAV_TYPE_ONBOARD_CONTROLLER for h in hbs)
    collisions = gcs.from_companion("COLLISION")
    assert collisions and {c.id for c in collisions} == {INTRUDER}
    assert {c.threat_level for c in collisions} <= {mav.MAV_COLLISION_THREAT_LEVEL_LOW, mav.MAV_COLLISION_THREAT_LEVEL_HIGH}
    assert any(c.action == mav.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY or c.action == mav.MAV_COLLISION_ACTION_ASCEND_OR_DESCEND
               for c in collisions)
    texts = [t.text for t in gcs.from_companion("STATUSTEXT")]
    assert any(t.startswith("AVOID: ") and "A1B2C3" in t for t in texts), texts
    assert any("operator mission restored" in t for t in texts), texts
    # ... but not the companion's conversation with the autopilot, which is addressed to it.
    for private in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST", "COMMAND_LONG", "MISSION_ACK"):
        assert not gcs.from_companion(private), private
    # The autopilot's own telemetry still reaches the ground station as before.
    assert any(m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcComponent() == 1 for m in gcs.msgs)

    # companion status: the same picture in a terminal table.
    assert status_rc == 0, status.output()[-2000:]
    out = status.output()
    screens = [s for s in out.split("companion status  ") if s.strip()]
    assert len(screens) >= 10
    threat_lines = [ln for ln in out.splitlines() if ln.startswith("A1B2C3") and (" HIGH " in ln or " LOW " in ln)]
    assert threat_lines, out[-3000:]
    assert "companion: online" in out and "INTR1" in out
    assert "AVOID: " in out  # the STATUSTEXT footer
