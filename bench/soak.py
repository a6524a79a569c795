"""Fast-time soak: an hour (by default) of random traffic against the companion's decision core
and the bundled sim vehicle, in one process, no sockets. Checks that neither memory nor the
decision cycle time grows.

    python -m bench.soak [--sim-s 3600] [--seed 1] [--window-s 300]

The vehicle flies a 6 x 2 km racetrack for the whole run. Every ``--every-s`` (default 20 s)
a new ADS-B intruder appears 2.5-5 km from where the vehicle will be, converging on that point
with a random heading offset, speed and altitude offset, and disappears 240 s later (so the
number of live tracks is stationary, as in a real airspace). The run is the fast-time closed
loop itself (:func:`companion.sim.fastsim.run_scenario`, the loop every evaluation figure
comes from: a change takes effect 0.3 s after it is decided), measured through its cycle
observer, so that the soak measures the loop that is evaluated rather than a copy of it.

Prints one line per window (``--window-s`` of sim time): live tracks, cycle time p50/p99 (ms),
resident memory (MiB), avoidances, minimum separation; then the growth from the first full
window to the last. ``run_soak`` returns the same figures (the CI test uses a short run).
"""

from __future__ import annotations

import argparse
import math
import random
import time
from dataclasses import dataclass, field
from typing import Any

from companion.config import CompanionConfig
from companion.core.avoidance import AvoidanceCore, CycleResult
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import scenario_from_dict

ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}
LOOP = [(0.0, 0.0), (6000.0, 0.0), (6000.0, 2000.0), (0.0, 2000.0)]
CRUISE_MPS = 20.0


def rss_mib() -> float:
    """Current resident set size of this process (MiB), from /proc (Linux)."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        import os

        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):  # pragma: no cover - not Linux
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _route(laps: int) -> list[tuple[float, float]]:
    pts = [LOOP[0]]
    for _ in range(laps):
        pts += LOOP[1:] + [LOOP[0]]
    return pts


def _along(route: list[tuple[float, float]], dist_m: float) -> tuple[float, float, float]:
    """Point and track angle at ``dist_m`` along the polyline (clamped to its end)."""
    for (n0, e0), (n1, e1) in zip(route, route[1:]):
        seg = math.hypot(n1 - n0, e1 - e0)
        if dist_m <= seg:
            f = dist_m / seg
            return n0 + f * (n1 - n0), e0 + f * (e1 - e0), math.atan2(e1 - e0, n1 - n0)
        dist_m -= seg
    (n0, e0), (n1, e1) = route[-2], route[-1]
    return n1, e1, math.atan2(e1 - e0, n1 - n0)


def build_scenario(sim_s: float, seed: int, every_s: float) -> Any:
    rng = random.Random(seed)
    lap_m = 2 * (6000.0 + 2000.0)
    laps = int(math.ceil(sim_s * CRUISE_MPS / lap_m)) + 1
    route = _route(laps)
    traffic = []
    t = 30.0
    k = 0
    while t < sim_s - 60.0:
        lead_s = rng.uniform(60.0, 110.0)  # meets us this long after it appears
        pn, pe, _ = _along(route, CRUISE_MPS * (t + lead_s))
        speed = rng.uniform(25.0, 70.0)
        bearing = rng.uniform(0.0, 2 * math.pi)  # direction it comes from
        dist = speed * lead_s + rng.uniform(-200.0, 200.0)
        n0, e0 = pn + dist * math.cos(bearing), pe + dist * math.sin(bearing)
        vn, ve = -speed * math.cos(bearing), -speed * math.sin(bearing)
        traffic.append({
            "id": 0x100000 + k, "sensor": "adsb", "callsign": f"S{k:05d}",
            "position": {"north_m": round(n0, 1), "east_m": round(e0, 1), "alt_m": round(100.0 + rng.uniform(-60, 60), 1)},
            "velocity": {"north_mps": round(vn, 2), "east_mps": round(ve, 2), "up_mps": 0.0},
            "appear_s": round(t, 1), "disappear_s": round(t + 240.0, 1),
        })
        k += 1
        t += every_s * rng.uniform(0.5, 1.5)
    doc = {
        "name": "soak", "origin": ORIGIN, "duration_s": sim_s,
        "vehicle": {"type": "fixed_wing", "cruise_speed_mps": CRUISE_MPS, "min_speed_mps": 14, "max_speed_mps": 30,
                    "max_bank_deg": 35, "max_climb_mps": 5, "max_descent_mps": 4,
                    "start": {"north_m": 0, "east_m": 0, "alt_m": 100, "heading_deg": 0}},
        "mission": [{"north_m": n, "east_m": e, "alt_m": 100} for n, e in route],
        "traffic": traffic,
        "surveillance": {"adsb_rate_hz": 1.0, "position_noise_m": 5.0, "altitude_noise_m": 3.0,
                         "dropout_prob": 0.05, "seed": seed},
    }
    return scenario_from_dict(doc, "soak")


@dataclass
class Window:
    t_end_s: float
    tracks_max: int = 0
    cycle_s: list[float] = field(default_factory=list)
    rss_mib: float = 0.0
    avoidances: int = 0

    def p(self, q: float) -> float:
        xs = sorted(self.cycle_s)
        return xs[min(len(xs) - 1, int(q / 100.0 * len(xs)))] if xs else 0.0


def run_soak(sim_s: float = 3600.0, *, seed: int = 1, every_s: float = 20.0, window_s: float = 300.0,
             verbose: bool = False) -> dict[str, Any]:
    """Fly the soak scenario for ``sim_s`` seconds of sim time; windows of ``window_s``."""
    scenario = build_scenario(sim_s, seed, every_s)
    windows: list[Window] = [Window(t_end_s=window_s)]

    def observe(t: float, core: AvoidanceCore, result: CycleResult, cycle_s: float) -> None:
        w = windows[-1]
        w.cycle_s.append(cycle_s)
        w.tracks_max = max(w.tracks_max, len(core.tracker))
        if result.change is not None and result.change.kind == "avoid":
            w.avoidances += 1
        if t >= w.t_end_s:
            w.rss_mib = rss_mib()
            if verbose:
                print(f"t {t:6.0f} s: tracks {w.tracks_max:3d}  cycle p50 {1e3 * w.p(50):6.2f} ms  "
                      f"p99 {1e3 * w.p(99):6.2f} ms  RSS {w.rss_mib:6.1f} MiB  avoidances {w.avoidances}", flush=True)
            windows.append(Window(t_end_s=w.t_end_s + window_s))

    wall0 = time.perf_counter()
    res = run_scenario(scenario, CompanionConfig(), record_truth=False, observer=observe)
    wall_s = time.perf_counter() - wall0
    if not windows[-1].cycle_s:
        windows.pop()
    else:
        windows[-1].rss_mib = rss_mib()
    summary = res.summary
    full = windows[1:] if len(windows) > 2 else windows  # the first window includes start-up
    first, last = full[0], full[-1]
    return {
        "sim_s": round(float(summary.get("sim_time_s", sim_s)), 1), "wall_s": round(wall_s, 1),
        "intruders": len(scenario.traffic), "windows": len(windows),
        "tracks_max": max(w.tracks_max for w in windows),
        "avoidances": sum(w.avoidances for w in windows),
        "min_distance_m": summary.get("min_distance_m"),
        "cycle_p99_first_ms": round(1e3 * first.p(99), 3), "cycle_p99_last_ms": round(1e3 * last.p(99), 3),
        "cycle_p99_max_ms": round(1e3 * max(w.p(99) for w in windows), 3),
        "rss_first_mib": round(first.rss_mib, 1), "rss_last_mib": round(last.rss_mib, 1),
        "rss_growth_mib": round(last.rss_mib - first.rss_mib, 1),
        "tracker": {k: v for k, v in summary.get("tracker", {}).items() if v},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=3600.0, help="sim seconds to fly (default 3600)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every-s", type=float, default=20.0, help="mean seconds between new intruders")
    ap.add_argument("--window-s", type=float, default=300.0, help="measurement window, sim seconds")
    args = ap.parse_args(argv)
    res = run_soak(args.sim_s, seed=args.seed, every_s=args.every_s, window_s=args.window_s, verbose=True)
    for k, v in res.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
