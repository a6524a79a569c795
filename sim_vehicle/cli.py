"""``sim-vehicle`` command line (also ``python -m sim_vehicle``).

Runs a scenario as a MAVLink autopilot on UDP until the mission is complete (plus ``--linger-s``
of sim time), ``duration_s`` has passed, or SIGINT/SIGTERM; then writes ``--truth`` and
``--summary`` atomically (temporary file + rename). Exit status: 0 after a normal end or a
signal, 1 for errors the user can fix (bad scenario, bad URL, port in use), 2 for usage errors.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.config import ConfigError
from companion.atomic_file import write_atomic  # a shared leaf, like companion.core.geo
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.endpoint import Endpoint, LinkURL, parse_url
from sim_vehicle.mission_store import FLAVOURS
from sim_vehicle.scenario import Scenario, load_scenario
from sim_vehicle.vehicle_sim import VehicleSim

DEFAULT_URL = "udpin:127.0.0.1:14555"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-vehicle",
        description="Point-mass SITL autopilot: flies a scenario, speaks MAVLink 2 (ardupilotmega) as "
        "system 1 component 1, and simulates the scenario's ADS-B and radar traffic.",
    )
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML (see docs/sim_vehicle.md)")
    p.add_argument("--mavlink", action="append", metavar="URL",
                   help=f"udpin:HOST:PORT or udpout:HOST:PORT; repeatable (default {DEFAULT_URL})")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K", help="run sim time K times faster than wall time")
    p.add_argument("--truth", metavar="FILE", help="write the ground-truth log (JSON lines, 10 Hz of sim time)")
    p.add_argument("--summary", metavar="FILE", help="write the run summary (JSON)")
    p.add_argument("--flavour", choices=FLAVOURS, default="ardupilot",
                   help="mission semantics to emulate (default ardupilot: home at seq 0, non-atomic uploads)")
    p.add_argument("--linger-s", type=float, default=5.0, metavar="S",
                   help="sim seconds to keep running after the mission is complete (default 5)")
    p.add_argument("--start-mode", choices=("AUTO", "LOITER", "GUIDED"), default="AUTO",
                   help="flight mode at start (default AUTO: flying the scenario mission; LOITER: holding, "
                   "mission not started)")
    p.add_argument("--mission-delay-s", type=float, default=0.0, metavar="S",
                   help="send every mission-protocol reply (requests, acks...) S wall seconds late (default 0)")
    p.add_argument("--mission-loss", type=float, default=0.0, metavar="P",
                   help="lose each uploaded mission item received with probability P (default 0)")
    p.add_argument("--mission-loss-seed", type=int, default=1, metavar="N",
                   help="seed of the --mission-loss draws (default 1)")
    p.add_argument("--hold-until-heartbeat", type=int, default=None, metavar="COMPID",
                   help="hold the sim clock at t=0 (mission protocol answered, nothing flying) until a HEARTBEAT "
                   "from this component id arrives, e.g. 196 for the companion (default: fly at once)")
    p.add_argument("--system-id", type=int, default=1, metavar="ID", help="MAVLink system id (default 1)")
    return p


def write_outputs(sim: VehicleSim, truth: str | None, summary: str | None) -> dict[str, Any]:
    summ = sim.summary()
    if truth:
        write_atomic(truth, "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in sim.truth.rows))
    if summary:
        write_atomic(summary, json.dumps(summ, indent=2) + "\n")
    return summ


async def _run(args: argparse.Namespace, scenario: Scenario, urls: list[LinkURL]) -> int:
    for out_path in (args.truth, args.summary):
        if out_path and not Path(out_path).resolve().parent.is_dir():
            raise ConfigError(f"output directory does not exist: {Path(out_path).parent}", source=out_path)
    sim = VehicleSim(scenario, flavour=args.flavour, start_mode=args.start_mode)
    ap = Autopilot(sim, system_id=args.system_id)
    try:
        ep = Endpoint(ap, urls, speedup=args.speedup, linger_s=args.linger_s, mission_delay_s=args.mission_delay_s,
                      mission_loss=args.mission_loss, mission_loss_seed=args.mission_loss_seed,
                      hold_until_component=args.hold_until_heartbeat)
    except ValueError as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return 2
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        bound = await ep.start()
    except OSError as exc:
        print(f"sim-vehicle: error: cannot open link: {exc.strerror or exc}", file=sys.stderr)
        return 1
    for b in bound:
        verb = "listening on" if b.startswith("udpin") else "sending to"
        print(f"sim-vehicle: {verb} {b}", flush=True)
    print(f"sim-vehicle: scenario {scenario.name!r}, flavour {args.flavour}, speedup {args.speedup:g}", flush=True)
    try:
        await ep.run(stop)
    finally:
        ep.close()
        summ = write_outputs(sim, args.truth, args.summary)
    md = summ["min_distance_m"]
    print(
        f"sim-vehicle: finished at t={sim.t_s:.1f} s, completed={summ['completed']}, "
        f"min_distance_m={'none' if md is None else f'{md:.1f}'}, uploads={summ['mission_uploads']}, "
        f"max_lag_s={ep.max_lag_wall_s:.3f}, mission_messages_lost={ep.mission_messages_lost}, "
        f"mission_end_during_upload={len(summ['mission_end_during_upload_t_s'])}",
        flush=True,
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.speedup > 0:
        print(f"sim-vehicle: error: --speedup must be > 0, got {args.speedup}", file=sys.stderr)
        return 2
    if not 1 <= args.system_id <= 255:
        print(f"sim-vehicle: error: --system-id must be 1..255, got {args.system_id}", file=sys.stderr)
        return 2
    try:
        urls = [parse_url(u) for u in (args.mavlink or [DEFAULT_URL])]
    except ValueError as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        return asyncio.run(_run(args, scenario, urls))
    except ConfigError as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
