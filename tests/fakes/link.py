"""Loopback helpers: the bundled sim as a subprocess, and a seeded packet-dropping UDP relay."""

from __future__ import annotations

import asyncio
import os
import random
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

LONG_SCENARIO = textwrap.dedent("""\
    name: link_test
    origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
    duration_s: 5000
    vehicle:
      type: fixed_wing
      cruise_speed_mps: 20
      min_speed_mps: 14
      max_speed_mps: 30
      max_bank_deg: 35
      max_climb_mps: 5
      max_descent_mps: 4
      start: {north_m: 0, east_m: 0, alt_m: 100, heading_deg: 0}
    mission:
      - {north_m: 0, east_m: 0, alt_m: 100}
      - {north_m: 40000, east_m: 0, alt_m: 100}
      - {north_m: 40000, east_m: 40000, alt_m: 100}
    traffic: []
""")


class SimProcess:
    def __init__(self, tmp: Path, *, speedup: float = 5.0, flavour: str = "ardupilot") -> None:
        scen = tmp / "link_test.yaml"
        scen.write_text(LONG_SCENARIO)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sim_vehicle", "--scenario", str(scen), "--mavlink", "udpin:127.0.0.1:0",
             "--speedup", str(speedup), "--flavour", flavour],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        deadline = time.monotonic() + 20
        self.port = 0
        lines = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"listening on udpin:127\.0\.0\.1:(\d+)", line)
            if m:
                self.port = int(m.group(1))
                break
        if not self.port:
            self.stop()
            raise RuntimeError("sim_vehicle did not start: " + "".join(lines))

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class LossyRelay:
    """UDP relay on 127.0.0.1: clients send to ``port``; datagrams go to the server and back,
    each dropped with probability ``loss_up`` / ``loss_down`` (seeded).

    Each direction draws from its own generator, so how the two directions interleave (a
    matter of scheduling) does not change which datagrams are lost. ``always_drop`` lists
    1-based datagram indices that are dropped in both directions whatever the draw: with few
    datagrams in a short transfer, a 10 % draw can otherwise lose nothing (0.9**16 = 19 %),
    and a test of loss must see loss."""

    def __init__(self, server_port: int, *, loss_up: float, loss_down: float, seed: int,
                 always_drop: tuple[int, ...] = (3,)) -> None:
        self.server = ("127.0.0.1", server_port)
        self.loss_up, self.loss_down = loss_up, loss_down
        self.rngs = {"up": random.Random(seed), "down": random.Random(seed + 7919)}
        self.always_drop = frozenset(always_drop)
        self.seen = {"up": 0, "down": 0}
        self.client: tuple[str, int] | None = None
        self.dropped = {"up": 0, "down": 0}
        self.passed = {"up": 0, "down": 0}

    async def start(self) -> int:
        loop = asyncio.get_running_loop()
        relay = self

        class Front(asyncio.DatagramProtocol):
            def connection_made(self, transport):
                relay.front = transport

            def datagram_received(self, data, addr):
                relay.client = addr
                if relay.drops("up", relay.loss_up):
                    return
                relay.passed["up"] += 1
                relay.back.sendto(data)

        class Back(asyncio.DatagramProtocol):
            def connection_made(self, transport):
                relay.back = transport

            def datagram_received(self, data, addr):
                if relay.client is None:
                    return
                if relay.drops("down", relay.loss_down):
                    return
                relay.passed["down"] += 1
                relay.front.sendto(data, relay.client)

        await loop.create_datagram_endpoint(Front, local_addr=("127.0.0.1", 0))
        await loop.create_datagram_endpoint(Back, remote_addr=self.server)
        return self.front.get_extra_info("sockname")[1]

    def drops(self, direction: str, loss: float) -> bool:
        """Decide (and count) whether the next datagram in ``direction`` is lost."""
        self.seen[direction] += 1
        lost = self.rngs[direction].random() < loss or self.seen[direction] in self.always_drop
        if lost:
            self.dropped[direction] += 1
        return lost

    def close(self) -> None:
        self.front.close()
        self.back.close()
