"""Load: a flood of distinct ADS-B tracks plus unrelated telemetry into the running service.

    python -m bench.load [--tracks 10000] [--telemetry-hz 5000] [--duration-s 30]

The service (companion.runtime.service.CompanionService, in this process, ``udpin:127.0.0.1:0``) flies
with the in-process fake autopilot of tests/reliability (heartbeat, position at 10 Hz, mission
protocol). A second *process* floods the service from its own socket with the vehicle's system
id: ``--tracks`` ADS-B aircraft each reported at 1 Hz (random positions within 40 km of home,
random velocities) and ``--telemetry-hz`` messages per second of telemetry the service does not
use (ATTITUDE, VFR_HUD, SYS_STATUS). After ``--duration-s`` the flood stops and the run waits
for the tracks to age out (``tracking.drop_after_s``).

Prints: messages decoded per second, the decision cycle's compute time p99 and its start
lateness p99 against the period, cycle overruns, the service process's RSS at the start of the flood and its sampled peak and
growth during it, the largest
track count, tracks left after the drop timeout, bus drops. ``run_load`` returns the same
(the CI test in tests/reliability runs a small one).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import multiprocessing as mp
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # the load bench drives the tests' FakeVehicle (tests/fakes)

from bench.soak import rss_mib  # noqa: E402 - after the path fix-up above


def _flood(port: int, tracks: int, telemetry_hz: float, duration_s: float, ready: Any) -> None:
    """Child process: send the flood to 127.0.0.1:port, paced in 10 ms ticks."""
    import random

    from companion.mavlink.codec import AdsbVehicle, Attitude, Sender, SysStatus, VfrHud
    from companion.core.geo import GeoOrigin, local_to_geodetic

    origin = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
    rng = random.Random(1)
    pos = [(rng.uniform(-40e3, 40e3), rng.uniform(-40e3, 40e3), rng.uniform(300, 3000)) for _ in range(tracks)]
    vel = [(rng.uniform(-120, 120), rng.uniform(-120, 120)) for _ in range(tracks)]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 * 2**20)
    snd = Sender(system_id=1, component_id=1)
    tele = [snd.encode(Attitude(time_boot_ms=1, roll_rad=0.1)), snd.encode(VfrHud()), snd.encode(SysStatus())] \
        if telemetry_hz > 0 else []
    ready.set()
    t0 = time.monotonic()
    tick = 0.01
    next_t = t0
    tele_acc = 0.0
    cursor = 0.0
    sent = 0
    while time.monotonic() - t0 < duration_s:
        now = time.monotonic()
        t = now - t0
        # Each track reports once a second, spread evenly; positions are those of *now*, so
        # report times and positions agree (as a real receiver's would).
        target = t * tracks
        while cursor < target:
            i = int(cursor) % tracks
            cursor += 1.0
            n, e, a = pos[i][0] + vel[i][0] * t, pos[i][1] + vel[i][1] * t, pos[i][2]
            lat, lon, _ = local_to_geodetic(origin, n, e, a)
            hdg = math.degrees(math.atan2(vel[i][1], vel[i][0])) % 360
            tx.sendto(snd.encode(AdsbVehicle(
                icao_address=0x200000 + i, lat_deg=lat, lon_deg=lon, altitude_type=1, alt_m=488.0 + a,
                heading_deg=hdg, hor_velocity_mps=math.hypot(*vel[i]), ver_velocity_mps=0.0,
                callsign=f"L{i:05d}", emitter_type=1, tslc_s=1, flags=0x0F)), ("127.0.0.1", port))
            sent += 1
        tele_acc += telemetry_hz * tick
        while tele_acc >= 1.0 and tele:
            tx.sendto(tele[sent % len(tele)], ("127.0.0.1", port))
            tele_acc -= 1.0
            sent += 1
        next_t += tick
        time.sleep(max(0.0, next_t - time.monotonic()))
    tx.close()


def run_load(tracks: int = 10000, telemetry_hz: float = 5000.0, duration_s: float = 30.0, *,
             drop_after_s: float = 10.0, verbose: bool = False) -> dict[str, Any]:
    from companion.config import config_from_dict
    from companion.core.detection import warm_up
    from companion.runtime.service import CompanionService, percentile
    from tests.fakes.vehicle import FakeVehicle

    # As `companion --connect` does before it starts the service: the detection kernels are
    # compiled or loaded from cache first, so that no decision cycle pays for it (loading alone
    # took 0.4-1.0 s on a loaded machine, one overrun in a short run).
    warm_up()

    async def go() -> dict[str, Any]:
        tmp = Path(tempfile.mkdtemp(prefix="load-"))
        cfg = config_from_dict({
            "mavlink": {"connect": "udpin:127.0.0.1:0", "heartbeat_timeout_s": 3.0},
            "mission": {"state_file": str(tmp / "state.json")},
            "tracking": {"drop_after_s": drop_after_s, "stale_after_s": min(3.0, drop_after_s)},
            "logging": {"level": "WARNING"},
        })
        svc = CompanionService(cfg, events_path=str(tmp / "events.jsonl"))
        stop = asyncio.Event()
        task = asyncio.get_running_loop().create_task(svc.run(stop))
        while svc.link is None or svc.link.conn.transport.stats.rcvbuf_bytes == 0:
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.1)
        port = int(svc.link.conn.local_url().rsplit(":", 1)[1])
        v = FakeVehicle(speedup=1.0)
        await v.start()
        v.connect_to(port)
        deadline = time.monotonic() + 20
        while not svc.ready.is_set():
            if time.monotonic() > deadline:
                raise RuntimeError("service not ready")
            await asyncio.sleep(0.05)
        ctx = mp.get_context("spawn")
        ready = ctx.Event()
        proc = ctx.Process(target=_flood, args=(port, tracks, telemetry_hz, duration_s, ready), daemon=True)
        proc.start()
        await asyncio.get_running_loop().run_in_executor(None, ready.wait, 30)
        svc.cycle_times_s.clear()
        svc.cycle_lateness_s.clear()
        rss_start = rss_peak = rss_mib()
        msgs0 = svc.link.conn.stats.messages_in
        t0 = time.monotonic()
        tracks_max = 0
        overruns0 = svc.counters.cycle_overruns
        while proc.is_alive():
            await asyncio.sleep(0.5)
            tracks_max = max(tracks_max, len(svc.core.tracker))
            rss_peak = max(rss_peak, rss_mib())
            if verbose:
                print(f"  t {time.monotonic() - t0:5.1f} s: tracks {len(svc.core.tracker):6d}, "
                      f"cycle p99 {1e3 * percentile(svc.cycle_times_s, 99):7.1f} ms", flush=True)
        elapsed = time.monotonic() - t0
        msgs = svc.link.conn.stats.messages_in - msgs0
        cycle_times = list(svc.cycle_times_s)
        lateness = list(svc.cycle_lateness_s)
        overruns = svc.counters.cycle_overruns - overruns0
        await asyncio.sleep(drop_after_s + 1.5)  # the flood has stopped: every track must age out
        left = len(svc.core.tracker)
        stats = svc.stats()
        stop.set()
        await asyncio.wait_for(task, 30)
        v.close()
        period = 1.0 / cfg.planner.cycle_hz
        return {
            "tracks": tracks, "telemetry_hz": telemetry_hz, "duration_s": round(elapsed, 1),
            "decoded_per_s": round(msgs / elapsed), "cycles": len(cycle_times), "period_s": period,
            "cycle_p50_s": round(percentile(cycle_times, 50), 4), "cycle_p99_s": round(percentile(cycle_times, 99), 4),
            "cycle_max_s": round(max(cycle_times, default=0.0), 4),
            "late_p99_s": round(percentile(lateness, 99), 4), "overruns": overruns,
            "tracks_max": tracks_max, "tracks_left": left, "bus_drops": stats["bus_drops"],
            # Sampled current RSS, not ru_maxrss: in a pytest process the lifetime peak belongs to
            # whichever earlier test used the most memory (556 MiB once on CI after the eval tests).
            "rss_start_mib": round(rss_start, 1), "peak_rss_mib": round(rss_peak, 1),
            "rss_growth_mib": round(rss_peak - rss_start, 1),
            "tracker": stats.get("tracker", {}), "rcvbuf_bytes": svc.link.conn.transport.stats.rcvbuf_bytes,
        }

    return asyncio.run(go())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", type=int, default=10000)
    ap.add_argument("--telemetry-hz", type=float, default=5000.0)
    ap.add_argument("--duration-s", type=float, default=30.0)
    ap.add_argument("--drop-after-s", type=float, default=10.0)
    args = ap.parse_args(argv)
    res = run_load(args.tracks, args.telemetry_hz, args.duration_s, drop_after_s=args.drop_after_s, verbose=True)
    for k, val in res.items():
        print(f"{k}: {val}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
