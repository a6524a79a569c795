"""Fast-time simulator throughput: scenarios per second and sim-seconds per wall-second.

    python -m bench.fastsim [--repeat N] [--strategy none,seed,optimal] [SCENARIO.yaml ...]

Without scenario files it runs every ``config/scenarios/*.yaml`` plus two built-in cases: a
5-minute head-on flight (the "5-minute scenario in well under a second" budget) and a
5-minute corridor with 100 stationary radar obstacles. Truth rows are not recorded (as in a
Monte Carlo batch); the summary is computed all the same. Prints one line per scenario and
strategy: median wall time per run, runs per second, sim-seconds per wall-second.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import CompanionConfig, ConfigError
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}


def five_minute_head_on() -> dict[str, Any]:
    return {
        "name": "bench_head_on_300s",
        "origin": ORIGIN,
        "duration_s": 300,
        "vehicle": {"cruise_speed_mps": 20, "start": {"north_m": 0, "east_m": 0, "alt_m": 100}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 7000, "east_m": 0, "alt_m": 100}],
        "traffic": [{"id": 0xA1B2C3, "sensor": "adsb", "position": {"north_m": 6000, "east_m": 0, "alt_m": 100},
                     "velocity": {"north_mps": -40, "east_mps": 0, "up_mps": 0}}],
    }


def five_minute_field(n: int = 100, seed: int = 4) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    north = rng.uniform(800, 6000, n)
    east = rng.uniform(-600, 600, n)
    return {
        "name": f"bench_field_{n}_300s",
        "origin": ORIGIN,
        "duration_s": 300,
        "vehicle": {"cruise_speed_mps": 20, "start": {"north_m": 0, "east_m": 0, "alt_m": 100}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 7000, "east_m": 0, "alt_m": 100}],
        "traffic": [{"id": i + 1, "sensor": "radar", "position": {"north_m": float(north[i]),
                     "east_m": float(east[i]), "alt_m": 100.0}} for i in range(n)],
        "surveillance": {"radar_range_m": 3000},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help="scenario files (default: config/scenarios/*.yaml + built-ins)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--strategy", default="none,seed,optimal")
    args = ap.parse_args(argv)

    cases: list[Any] = []
    try:
        paths = [Path(p) for p in args.scenarios] or sorted((ROOT / "config" / "scenarios").glob("*.yaml"))
        cases += [load_scenario(p) for p in paths]
    except ConfigError as exc:
        print(f"bench.fastsim: error: {exc}", file=sys.stderr)
        return 1
    if not args.scenarios:
        cases += [scenario_from_dict(five_minute_head_on()), scenario_from_dict(five_minute_field())]
    strategies = []
    for s in args.strategy.split(","):
        if s in ("seed", "optimal") and importlib.util.find_spec(f"companion.planner.{s}") is None:
            print(f"(strategy {s}: planner module not built, skipped)")
            continue
        strategies.append(s)
    cfg = CompanionConfig()
    print(f"{'scenario':28s} {'strategy':8s} {'sim_s':>7s} {'median_ms':>10s} {'runs/s':>8s} {'sim_s/wall_s':>12s}")
    total_runs = 0
    total_wall = 0.0
    for sc in cases:
        for strat in strategies:
            walls = []
            sim_s = 0.0
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                res = run_scenario(sc, cfg, strat, record_truth=False)
                walls.append(time.perf_counter() - t0)
                sim_s = res.summary["sim_time_s"]
            med = statistics.median(walls)
            total_runs += len(walls)
            total_wall += sum(walls)
            print(f"{sc.name[:28]:28s} {strat:8s} {sim_s:7.1f} {1000 * med:10.1f} {1 / med:8.2f} {sim_s / med:12.0f}")
    if total_wall > 0:
        print(f"overall: {total_runs / total_wall:.2f} scenarios/s over {total_runs} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
