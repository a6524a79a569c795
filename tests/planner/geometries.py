"""Closed-loop encounter geometries (scenario dicts, docs/interfaces.md format).

The ownship flies north from (0, 0) to (4000, 0) at 100 m, 20 m/s; RS = 150 m (the default
config). Each builder returns a scenario dict for ``sim_vehicle.scenario.scenario_from_dict``.
"""

from __future__ import annotations

import numpy as np

ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}


def base(name: str, traffic: list[dict], length_m: float = 4000.0, duration_s: float = 400.0) -> dict:
    return {
        "name": name,
        "origin": ORIGIN,
        "duration_s": duration_s,
        "vehicle": {"type": "fixed_wing", "cruise_speed_mps": 20, "min_speed_mps": 14, "max_speed_mps": 30,
                    "max_bank_deg": 35, "max_climb_mps": 5, "max_descent_mps": 4,
                    "start": {"north_m": 0, "east_m": 0, "alt_m": 100, "heading_deg": 0}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": length_m, "east_m": 0, "alt_m": 100}],
        "traffic": traffic,
        "surveillance": {"adsb_rate_hz": 1.0, "radar_rate_hz": 1.0, "radar_range_m": 10000},
    }


def mover(i: int, n: float, e: float, alt: float, vn: float, ve: float, vu: float = 0.0, appear_s: float | None = None) -> dict:
    t = {"id": 0xA00000 + i, "sensor": "adsb", "position": {"north_m": n, "east_m": e, "alt_m": alt},
         "velocity": {"north_mps": vn, "east_mps": ve, "up_mps": vu}}
    if appear_s is not None:
        t["appear_s"] = appear_s
    return t


def obstacle(i: int, n: float, e: float, alt: float = 100.0, appear_s: float | None = None) -> dict:
    t = {"id": 1000 + i, "sensor": "radar", "position": {"north_m": n, "east_m": e, "alt_m": alt}}
    if appear_s is not None:
        t["appear_s"] = appear_s
    return t


def head_on() -> dict:
    return base("head_on", [mover(1, 4000, 0, 100, -40, 0)])


def crossing_from_right() -> dict:
    # meets us at (2000, 0) at t = 100 s, coming from the east
    return base("crossing_right", [mover(1, 2000, 2500, 100, 0, -25)])


def crossing_from_left() -> dict:
    return base("crossing_left", [mover(1, 2000, -2500, 100, 0, 25)])


def overtaking() -> dict:
    # a faster aircraft from behind on our track
    return base("overtaking", [mover(1, -1500, 0, 100, 35, 0)])


def climbing_through() -> dict:
    # head-on-ish at an angle, climbing through our level at the meeting point (t = 60 s)
    return base("climbing", [mover(1, 2400, 600, 40, -20, -10, 1.0)])


def obstacle_on_track() -> dict:
    return base("obstacle_on_track", [obstacle(1, 2000, 0)])


def obstacle_off_track() -> dict:
    return base("obstacle_off_track", [obstacle(1, 2000, 90)])


def popup_inside_turn() -> dict:
    # appears 350 m ahead when we are at ~1000 m: inside the point where the paper's turn must
    # begin (t_um1, RS + the eq-9 sidestep before the CPA, ~ 380 m), 20 m right of the track
    return base("popup", [obstacle(1, 1350, 20, appear_s=50.0)])


def two_opposite() -> dict:
    # two crossing intruders from opposite sides meeting at our track at about the same time
    return base("two_opposite", [mover(1, 2000, 2000, 100, 0, -20), mover(2, 2000, -2000, 100, 0, 20)])


def wall_with_gap() -> dict:
    # a wall across the track at north 2000 from east -1500 to 1500, obstacles every 100 m,
    # with one gap (obstacles missing) centred at east 600
    tr = []
    i = 0
    for e in np.arange(-1500, 1501, 100.0):
        if abs(e - 600) < 300:
            continue
        tr.append(obstacle(i, 2000, float(e)))
        i += 1
    return base("wall_gap", tr)


def field(n: int, seed: int = 1, moving: int = 0) -> dict:
    """``n`` stationary obstacles at random in a corridor north 800..3200, east -600..600,
    altitude 60..140 m, plus ``moving`` crossing intruders. None within 300 m of the start or end."""
    rng = np.random.default_rng(seed)
    tr = []
    for i in range(n):
        tr.append(obstacle(i, float(rng.uniform(800, 3200)), float(rng.uniform(-600, 600)), float(rng.uniform(60, 140))))
    for j in range(moving):
        side = 1 if j % 2 else -1
        tr.append(mover(j, float(rng.uniform(1000, 3000)), side * 2000.0, 100.0, 0.0, -side * 20.0))
    return base(f"field_{n}_{moving}", tr)


GEOMETRIES = {
    "head_on": head_on,
    "crossing_right": crossing_from_right,
    "crossing_left": crossing_from_left,
    "overtaking": overtaking,
    "climbing": climbing_through,
    "obstacle_on_track": obstacle_on_track,
    "obstacle_off_track": obstacle_off_track,
    "popup": popup_inside_turn,
    "two_opposite": two_opposite,
    "wall_gap": wall_with_gap,
    "field_100": lambda: field(100),
}
