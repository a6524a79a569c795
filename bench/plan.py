"""Planning-cycle benchmark: ``python -m bench.plan``.

One fresh planning cycle (no active plan, so the full candidate search runs) of the
``optimal`` and ``seed`` strategies for several sizes: ``conflicting`` stationary obstacles on
and near the route ahead (each enters the safety volume on the nominal route) plus background
tracks spread over 10 km that cannot matter within the look-ahead. Prints median and p95 in ms
and how many candidates the search checked. The budget is 50 ms for 50 conflicting of 1,000.

``--crewed``: the moving fifth of the conflicting tracks (and of the background) are crewed
ADS-B aircraft (emitter type LIGHT) and ``safety.crewed_volume`` is enabled, so they are checked
against the 609.6 m well-clear cylinder (per-class volumes; the seed ignores it).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from companion.config import CompanionConfig, config_from_dict
from companion.core.model import OwnState, Waypoint
from companion.planner import RouteContext, make_planner
from companion.core.tracking import NO_EMITTER_TYPE, TrackSet

SIZES = ((1, 10), (10, 100), (50, 1000), (100, 1000), (300, 2000))


def scene(n_conflict: int, n_total: int, seed: int = 1, crewed: bool = False) -> TrackSet:
    rng = np.random.default_rng(seed)
    n_bg = max(n_total - n_conflict, 0)
    # conflicting: a corridor of obstacles on and near the route 300..1100 m ahead, plus movers
    n_mov = n_conflict // 5
    n_st = n_conflict - n_mov
    st = np.column_stack([rng.uniform(300, 1100, n_st), rng.uniform(-120, 120, n_st), rng.uniform(60, 140, n_st)])
    mv = np.column_stack([rng.uniform(1500, 2500, n_mov), rng.uniform(-100, 100, n_mov), np.full(n_mov, 100.0)])
    mv_v = np.column_stack([np.full(n_mov, -25.0), np.zeros(n_mov), np.zeros(n_mov)])
    ang = rng.uniform(0, 2 * np.pi, n_bg)
    rad = rng.uniform(4000, 10000, n_bg)
    bg = np.column_stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(50, 500, n_bg)])
    bg_v = rng.normal(0, 10, (n_bg, 3)) * [1, 1, 0.1]
    pos = np.vstack([st, mv, bg])
    pos[:, 2] *= -1
    vel = np.vstack([np.zeros((n_st, 3)), mv_v, bg_v])
    n = pos.shape[0]
    stationary = np.linalg.norm(vel, axis=1) < 0.5
    is_radar = np.ones(n, bool)
    emitter = np.full(n, NO_EMITTER_TYPE, np.int16)
    if crewed:
        is_radar[~stationary] = False
        emitter[~stationary] = 1  # LIGHT
    return TrackSet(t_s=0.0, ids=np.arange(1, n + 1, dtype=np.int64), is_radar=is_radar, pos_ned=pos,
                    vel_ned=vel, sigma_m=np.full(n, 10.0), stale=np.zeros(n, bool),
                    stationary=stationary, suspect=np.zeros(n, bool), age_s=np.zeros(n), emitter_type=emitter)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--crewed", action="store_true", help="movers are crewed ADS-B traffic, crewed volume on")
    args = ap.parse_args(argv)
    cfg = CompanionConfig()
    if args.crewed:
        cfg = config_from_dict({"safety": {"crewed_volume": {"enabled": True}}})
    own = OwnState(t_s=0.0, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)
    route = RouteContext(leg_start=Waypoint(north_m=0, east_m=0, alt_m=100),
                         waypoints=(Waypoint(north_m=4000, east_m=0, alt_m=100),))
    print(f"{'strategy':8} {'conflict':>8} {'total':>6} {'median_ms':>10} {'p95_ms':>8} {'cands':>6} {'action':>7} {'feasible':>8}")
    for strategy in ("optimal", "seed"):
        for n_c, n_t in SIZES:
            tracks = scene(n_c, n_t, crewed=args.crewed)
            times = []
            for _ in range(args.repeat):
                p = make_planner(cfg, strategy)
                t0 = time.perf_counter()
                d = p.decide(now=0.0, own=own, tracks=tracks, route=route)
                times.append((time.perf_counter() - t0) * 1e3)
            times.sort()
            p95 = times[min(len(times) - 1, int(0.95 * len(times)))]
            cands = getattr(p, "last_candidates", 1)
            feas = d.plan.feasible if d.plan else "-"
            print(f"{strategy:8} {n_c:8d} {n_t:6d} {statistics.median(times):10.1f} {p95:8.1f} {cands:6d} {d.action:>7} {str(feas):>8}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
