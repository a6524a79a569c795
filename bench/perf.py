"""Performance figures: ``python -m bench.perf [--quick] [--json FILE]``.

1. Detection time versus N tracks (1 ... 10,000) beside the numpy floor (``bench.detect``).
   Targets: <= 3x the floor at 10,000 tracks, <= 10x at 100.
2. One planning cycle (fresh plan: the full candidate search) versus the number of conflicting
   tracks (``bench.plan``'s scene), both strategies. Target: <= 15 ms for ``optimal`` at 100
   conflicting of 1,000 tracks.
3. MAVLink ingest over loopback UDP: ADSB_VEHICLE frames sent to a companion
   :class:`companion.runtime.link.Connection` (``udpin`` on 127.0.0.1, port 0), decoded by the codec
   (its traffic fast path, as in the service), published on the bus, read in batches as the
   service's intake reads them, turned into reports (``traffic_reports.adsb_to_report``) and fed
   to the :class:`companion.core.tracking.Tracker`, timed from the first datagram sent to the last
   report tracked; beside it, in the same run, raw pymavlink decode (``MAVLink.parse_buffer``) of the
   same bytes in the same datagram chunks, run before and after each of three companion runs
   (ratio: the median over the runs of the companion rate over the mean of the raw rates around
   it). Target: >= 1.0 of raw decode (beat the library we wrap) and >= 10,000 msg/s.
4. Reaction latency over loopback: ``sim-vehicle`` and ``companion`` as two processes (real
   time, ``--speedup 1``) on ``config/scenarios/popup.yaml`` with the pop-up moved earlier (it
   appears at t = 20 s instead of 80 s, same geometry relative to the vehicle). Latency = sim
   time of the ``upload`` event (replacement mission accepted, verified and made current) minus
   the time of the first radar report of the threat. Target: under 0.5 s beyond the next
   decision cycle (``1 / planner.cycle_hz``).

The report opens with a table of the live-path ratios against their targets (:func:`targets`).

The fast-time simulator's throughput (encounters per second per core) comes from the encounter
runs (``bench.encounters``), which time every encounter.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import statistics
import sys
import time
from typing import Any

import numpy as np

INGEST_TARGET_RATIO = 1.0
PLAN_TARGET_MS = 15.0  # one optimal cycle, 100 conflicting of 1,000 tracks
INGEST_TARGET_MPS = 10_000.0


def detection(quick: bool) -> dict[str, Any]:
    from bench import detect

    return detect.run(quick=quick)


def planning(quick: bool) -> list[dict[str, Any]]:
    from bench.plan import scene
    from companion.config import CompanionConfig
    from companion.core.model import OwnState, Waypoint
    from companion.planner import RouteContext, make_planner

    cfg = CompanionConfig()
    own = OwnState(t_s=0.0, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)
    route = RouteContext(leg_start=Waypoint(north_m=0, east_m=0, alt_m=100),
                         waypoints=(Waypoint(north_m=4000, east_m=0, alt_m=100),))
    sizes = ((1, 10), (10, 100), (50, 1000), (100, 1000)) + (() if quick else ((300, 2000),))
    repeat = 5 if quick else 20
    rows = []
    for strategy in ("optimal", "seed"):
        for n_c, n_t in sizes:
            tracks = scene(n_c, n_t)
            times = []
            for _ in range(repeat):
                p = make_planner(cfg, strategy)
                t0 = time.perf_counter()
                p.decide(now=0.0, own=own, tracks=tracks, route=route)
                times.append((time.perf_counter() - t0) * 1e3)
            times.sort()
            rows.append({"strategy": strategy, "conflicting": n_c, "total": n_t, "median_ms": statistics.median(times),
                         "p95_ms": times[min(len(times) - 1, int(0.95 * len(times)))]})
    return rows


def _adsb_frames(n: int, n_aircraft: int = 200) -> list[bytes]:
    from companion.mavlink.codec import AdsbVehicle, Sender

    s = Sender(system_id=1, component_id=1)
    rng = np.random.default_rng(7)
    lat0, lon0 = 47.397742, 8.545594
    base = rng.uniform(-0.05, 0.05, (n_aircraft, 2))
    hdg = rng.uniform(0, 360, n_aircraft)
    frames = []
    for k in range(n):
        a = k % n_aircraft
        t = k // n_aircraft  # one report per aircraft per "second"
        lat = lat0 + base[a, 0] + 1e-5 * t * np.cos(np.radians(hdg[a]))
        lon = lon0 + base[a, 1] + 1e-5 * t * np.sin(np.radians(hdg[a]))
        frames.append(s.encode(AdsbVehicle(icao_address=0x100000 + a, lat_deg=float(lat), lon_deg=float(lon),
                                           alt_m=600.0, heading_deg=float(hdg[a]), hor_velocity_mps=30.0,
                                           callsign=f"T{a:04d}", emitter_type=1, flags=0x1F)))
    return frames


def _datagrams(frames: list[bytes], max_bytes: int = 1400) -> list[bytes]:
    out, cur = [], b""
    for f in frames:
        if len(cur) + len(f) > max_bytes:
            out.append(cur)
            cur = b""
        cur += f
    if cur:
        out.append(cur)
    return out


def _raw_decode_rate(datagrams: list[bytes], n: int) -> float:
    from pymavlink.dialects.v20 import ardupilotmega as apm

    mav = apm.MAVLink(None)
    mav.robust_parsing = True
    t0 = time.perf_counter()
    got = 0
    for d in datagrams:
        msgs = mav.parse_buffer(d)
        if msgs:
            got += len(msgs)
    dt = time.perf_counter() - t0
    if got != n:
        raise RuntimeError(f"raw decode got {got} of {n} messages")
    return n / dt


async def _companion_ingest(datagrams: list[bytes], n: int, timeout_s: float = 60.0) -> dict[str, Any]:
    """The service's ingest path for ADS-B: the link (:class:`Connection` with the Parser the
    service's :class:`~companion.runtime.vehicle_link.VehicleLink` gets: no signing key, so the
    traffic fast path is on; its datagram protocol reads up to ``link.DRAIN_DATAGRAMS`` waiting
    datagrams per readiness callback, as in the service), the bus (``publish_many`` per
    datagram), the intake's batched queue reads (``get_batch(service.intake_batch)``, as
    ``CompanionService._intake``), then per message what the supervisor's ``_on_traffic`` does
    with it: ``adsb_to_report`` and ``Tracker.update``. Not included: the supervisor's own
    bookkeeping around that call (trust check, counters, rate-limited logs)."""
    from companion.mavlink.codec import Heartbeat
    from companion.config import CompanionConfig
    from companion.runtime.service import INTAKE_KINDS
    from companion.runtime.vehicle_link import MISSION_KINDS
    from companion.core.geo import GeoOrigin
    from companion.runtime.link import Connection
    from companion.core.tracking import Tracker
    from companion.mavlink.traffic_reports import Refused, adsb_to_report

    cfg = CompanionConfig()
    home = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
    tracker = Tracker(cfg.tracking)
    done = asyncio.get_running_loop().create_future()
    counts = {"tracked": 0, "refused": 0}
    conn = Connection("udpin:127.0.0.1:0", system_id=1, component_id=196)
    await conn.open()
    # The service's subscribers (VehicleLink's heartbeat monitor, then CompanionService.run's
    # three intake queues): every published datagram is offered to each of them. The traffic
    # queue is made large enough never to drop here (the service's is intake_queue_size).
    others = [conn.bus.subscribe([Heartbeat], maxsize=64), conn.bus.subscribe([Heartbeat], maxsize=64),
              conn.bus.subscribe(MISSION_KINDS, maxsize=512)]
    sub = conn.bus.subscribe(INTAKE_KINDS - MISSION_KINDS - {Heartbeat},
                             maxsize=max(n + 10, cfg.service.intake_queue_size))
    t_first = [0.0]
    batch = cfg.service.intake_batch

    async def consume() -> None:
        k = refused = 0
        update = tracker.update
        while k < n:
            msgs = await sub.get_batch(batch)
            now = time.perf_counter() - t_first[0]
            for msg in msgs:
                rep = adsb_to_report(msg, home, now)
                if type(rep) is Refused:
                    refused += 1
                else:
                    update(rep, now, None)
            k += len(msgs)
        counts["refused"], counts["tracked"] = refused, k - refused
        if not done.done():
            done.set_result(time.perf_counter())

    task = asyncio.create_task(consume())
    port = int(conn.local_url().rsplit(":", 1)[1])
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setblocking(True)
    loop = asyncio.get_running_loop()
    t_first[0] = time.perf_counter()
    # Send in bursts and yield to the loop between them, as a radio link would deliver.
    for i in range(0, len(datagrams), 64):
        for d in datagrams[i:i + 64]:
            tx.sendto(d, ("127.0.0.1", port))
        await asyncio.sleep(0)
    try:
        t_end = await asyncio.wait_for(done, timeout_s)
        ok = True
    except asyncio.TimeoutError:
        t_end, ok = loop.time(), False
        task.cancel()
    tx.close()
    for o in others:
        o.close()
    conn.close()
    elapsed = t_end - t_first[0]
    return {"ok": ok, "messages": n, "tracked": counts["tracked"], "refused": counts["refused"],
            "tracks": len(tracker), "elapsed_s": elapsed, "msgs_per_s": n / elapsed if ok else None,
            "bus_drops": sub.drops, "parser": conn.parser_totals(),
            "transport": vars(conn.transport.stats) if hasattr(conn.transport, "stats") else {}}


def ingest(quick: bool) -> dict[str, Any]:
    n = 20_000 if quick else 100_000
    frames = _adsb_frames(n)
    grams = _datagrams(frames)
    raws, comps, ratios = [_raw_decode_rate(grams, n)], [], []
    details = None
    for _ in range(3):  # interleaved repeats; medians reported
        details = asyncio.run(_companion_ingest(grams, n))
        comps.append(details["msgs_per_s"] or 0.0)
        raws.append(_raw_decode_rate(grams, n))
        # Each companion run against the raw decode runs just before and after it: on a loaded
        # machine the speed drifts by tens of percent within seconds, and bracketing cancels
        # most of that drift out of the ratio.
        ratios.append(comps[-1] / (0.5 * (raws[-2] + raws[-1])))
    raw, comp = statistics.median(raws), statistics.median(comps)
    ratio = statistics.median(ratios)
    return {"messages": n, "datagrams": len(grams), "raw_decode_msgs_per_s": raw, "companion_msgs_per_s": comp,
            "ratio": ratio, "ratios": ratios, "last_run": details,
            "target": {"ratio": INGEST_TARGET_RATIO, "msgs_per_s": INGEST_TARGET_MPS,
                       "ratio_met": ratio is not None and ratio >= INGEST_TARGET_RATIO,
                       "rate_met": comp >= INGEST_TARGET_MPS}}


POPUP_SHIFT_S = 60.0  # appear at 20 s instead of 80 s


def reaction(timeout_s: float = 90.0) -> dict[str, Any]:
    import re
    import signal
    import subprocess
    import tempfile
    import threading
    from pathlib import Path

    import yaml

    from companion.config import CompanionConfig

    root = Path(__file__).resolve().parents[1]
    data = yaml.safe_load((root / "config" / "scenarios" / "popup.yaml").read_text())
    tr = data["traffic"][0]
    appear = float(tr["appear_s"]) - POPUP_SHIFT_S
    tr["appear_s"] = appear
    tr["position"]["north_m"] -= data["vehicle"]["cruise_speed_mps"] * POPUP_SHIFT_S
    data["duration_s"] = 120
    cycle_s = 1.0 / CompanionConfig().planner.cycle_hz
    with tempfile.TemporaryDirectory(prefix="bench-reaction-") as tmp_s:
        tmp = Path(tmp_s)
        (tmp / "popup_early.yaml").write_text(yaml.safe_dump(data))
        (tmp / "companion.yaml").write_text(yaml.safe_dump({"mission": {"state_file": str(tmp / "state.json")}}))
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        lines: list[str] = []

        def start(argv: list[str]) -> subprocess.Popen[str]:
            p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 text=True, env=env, cwd=root)
            threading.Thread(target=lambda: [lines.append(ln) for ln in p.stdout], daemon=True).start()  # type: ignore[union-attr]
            return p

        sim = start([sys.executable, "-m", "sim_vehicle", "--scenario", str(tmp / "popup_early.yaml"),
                     "--mavlink", "udpin:127.0.0.1:0", "--speedup", "1", "--summary", str(tmp / "summary.json")])
        comp = None
        events_path = tmp / "events.jsonl"
        try:
            port = None
            deadline = time.monotonic() + 20
            while port is None and time.monotonic() < deadline:
                for ln in list(lines):
                    m = re.search(r"listening on udpin:127\.0\.0\.1:(\d+)", ln)
                    if m:
                        port = int(m.group(1))
                time.sleep(0.05)
            if port is None:
                return {"ok": False, "error": "sim-vehicle did not report its port", "output": lines[-20:]}
            comp = start([sys.executable, "-m", "companion", "--config", str(tmp / "companion.yaml"),
                          "--connect", f"udpout:127.0.0.1:{port}", "--events", str(events_path)])
            events: list[dict[str, Any]] = []
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                if events_path.exists():
                    events = [json.loads(x) for x in events_path.read_text().splitlines() if x.strip()]
                    if any(e.get("type") == "upload" for e in events):
                        break
                time.sleep(0.05)
        finally:
            for p in (comp, sim):
                if p is not None and p.poll() is None:
                    p.send_signal(signal.SIGINT)
                    try:
                        p.wait(timeout=20)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()

    def first(kind: str) -> float | None:
        ts = [e["t_s"] for e in events if e.get("type") == kind and e.get("t_s") is not None
              and e["t_s"] >= appear - 1e-6]
        return min(ts) if ts else None

    t_threat, t_man, t_up = first("threat"), first("manoeuvre"), first("upload")
    latency = None if t_up is None else t_up - appear
    return {"ok": latency is not None, "first_report_s": appear, "threat_s": t_threat, "manoeuvre_s": t_man,
            "upload_s": t_up, "latency_s": latency, "cycle_s": cycle_s,
            "target_s": cycle_s + 0.5, "met": latency is not None and latency <= cycle_s + 0.5}


def run(quick: bool = False) -> dict[str, Any]:
    return {"detection": detection(quick), "planning": planning(quick), "ingest": ingest(quick),
            "reaction": reaction(), "cpus": os.cpu_count(), "load_average": list(os.getloadavg())}


def targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The live-path figures side by side with their targets (all measured in this run)."""
    d = res["detection"]["target"]
    rows_by_n = {r["n_tracks"]: r for r in res["detection"]["rows"]}
    out: list[dict[str, Any]] = []
    g = res["ingest"]
    out.append({"figure": "ADS-B ingest over UDP (codec + link + tracker) / raw pymavlink decode of the same bytes",
                "value": f"{g['ratio']:.2f}" if g["ratio"] is not None else "n/a",
                "target": f">= {INGEST_TARGET_RATIO:g}", "met": bool(g["target"]["ratio_met"])})
    for n, limit, met_key in ((d["n_tracks"], d["max_ratio"], "ratio_met"),
                              (d["small_n_tracks"], d["small_max_ratio"], "small_ratio_met")):
        r = rows_by_n[n]
        out.append({"figure": f"detection ({d.get('backend', 'numpy')} backend), {n:,} tracks / numpy floor (one dot product)",
                    "value": f"{r['sphere_ratio']:.1f}x sphere, {r['cylinder_ratio']:.1f}x cylinder",
                    "target": f"<= {limit:g}x", "met": bool(d[met_key])})
    plan = next((p for p in res["planning"] if p["strategy"] == "optimal" and p["conflicting"] == 100
                 and p["total"] == 1000), None)
    if plan is not None:
        out.append({"figure": "one planning cycle (optimal), 100 conflicting of 1,000 tracks",
                    "value": f"{plan['median_ms']:.1f} ms median", "target": f"<= {PLAN_TARGET_MS:g} ms",
                    "met": plan["median_ms"] <= PLAN_TARGET_MS})
    return out


def markdown(res: dict[str, Any], command: str = "") -> str:
    from bench import detect

    lines = ["### Performance", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += ["Live-path figures against their targets (same run, same machine load):", "",
              "| figure | this run | target | |", "|---|---|---|---|"]
    for t in targets(res):
        lines.append(f"| {t['figure']} | {t['value']} | {t['target']} | {'met' if t['met'] else '**missed**'} |")
    lines.append("")
    lines += ["Detection (`companion.core.detection.detect_conflicts`) versus the numpy floor:", "", "```",
              detect.format_table(res["detection"]), "```", "",
              "One planning cycle (fresh plan, full candidate search):", "",
              "| strategy | conflicting | total tracks | median ms | p95 ms |", "|---|---|---|---|---|"]
    for r in res["planning"]:
        lines.append(f"| {r['strategy']} | {r['conflicting']} | {r['total']} | {r['median_ms']:.1f} | {r['p95_ms']:.1f} |")
    g = res["ingest"]
    t = g["target"]
    lines += ["", f"MAVLink ingest over loopback UDP ({g['messages']} ADSB_VEHICLE in {g['datagrams']} datagrams): "
              f"companion codec + link + bus + tracker {g['companion_msgs_per_s']:,.0f} msg/s; raw pymavlink decode of "
              f"the same bytes {g['raw_decode_msgs_per_s']:,.0f} msg/s; ratio {g['ratio']:.2f} "
              f"(target >= {t['ratio']}: {'met' if t['ratio_met'] else 'MISSED'}; >= {t['msgs_per_s']:,.0f} msg/s: "
              f"{'met' if t['rate_met'] else 'MISSED'}).", ""]
    r = res.get("reaction")
    if r:
        if r.get("ok"):
            lines += [f"Reaction latency over loopback (pop-up first reported at t = {r['first_report_s']:.1f} s, "
                      f"real time): threat at {r['threat_s']:.2f} s, manoeuvre at {r['manoeuvre_s']:.2f} s, replacement "
                      f"mission accepted and current at {r['upload_s']:.2f} s: **{r['latency_s']:.2f} s** "
                      f"(target <= {r['target_s']:.1f} s = next decision cycle {r['cycle_s']:.1f} s + 0.5 s: "
                      f"{'met' if r['met'] else 'MISSED'}).", ""]
        else:
            lines += [f"Reaction latency: run failed ({r.get('error', 'no upload event')}).", ""]
    lines.append(f"({res['cpus']} CPUs, load average {res['load_average'][0]:.2f} at the end.)")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.perf", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    res = run(quick=args.quick)
    print(markdown(res))
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2, default=str)
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
