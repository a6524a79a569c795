"""The Table 1 arena: a fixed route through a field of stationary obstacles and crossing
traffic (``config/arena.yaml``), and the seeded scenario for one arena of a row.

Placement (arena ``index`` of a row with ``n_static`` stationary and ``n_moving`` moving
obstacles; every draw from ``default_rng([seed, n_static, n_moving, index])``):

- Stationary: uniform in a corridor ``corridor_half_width_m`` either side of the route polyline
  (uniform along the route's length, uniform across it), rejected and redrawn if within
  ``keep_out_m`` of the start or the last waypoint; altitude uniform in
  ``[alt_min_m, alt_max_m]``.
- Moving: straight level lines crossing the route. A crossing time ``t_x`` is drawn uniform in
  ``[crossing_time_min_frac, crossing_time_max_frac]`` of the nominal flight time; the crossing
  point is where the vehicle would be at ``t_x`` on the nominal route, moved along the route by
  U[-``crossing_offset_m``, +``crossing_offset_m``], at the route altitude +- U[``alt_spread_m``];
  the course crosses the route at U[``crossing_angle_min_deg``, ``crossing_angle_max_deg``]
  from either side; the speed is uniform in ``[speed_min_mps, speed_max_mps]``. The start is
  the crossing point minus ``t_x`` times the velocity.

Success of a run: the true 3-D separation never below RS and the mission completed within
``time_limit_factor`` x the nominal time (the scenario's ``duration_s``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from companion.config import CompanionConfig, ConfigError, build_dataclass, load_yaml_file
from companion.core.geo import GeoOrigin
from sim_vehicle.scenario import Scenario, scenario_from_dict

DEFAULT_ARENA = Path(__file__).resolve().parents[3] / "config" / "arena.yaml"

#: The paper's Table 1 rows (stationary, moving) and the extension beyond them.
PAPER_ROWS: tuple[tuple[int, int], ...] = (
    (10, 0), (20, 0), (30, 0), (40, 0), (60, 0), (70, 0), (10, 2), (20, 4), (30, 6), (40, 8),
)
EXTENDED_ROWS: tuple[tuple[int, int], ...] = (
    (100, 0), (150, 0), (200, 0), (300, 0), (60, 12), (80, 16), (100, 20),
)


@dataclass(frozen=True, kw_only=True)
class RoutePoint:
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class StationarySpec:
    corridor_half_width_m: float = 1000.0
    keep_out_m: float = 300.0
    alt_min_m: float = 50.0
    alt_max_m: float = 150.0
    sensor: Literal["radar", "adsb"] = "radar"

    def __post_init__(self) -> None:
        if not self.corridor_half_width_m > 0:
            raise ConfigError(f"must be > 0, got {self.corridor_half_width_m}", key="corridor_half_width_m")
        if self.keep_out_m < 0:
            raise ConfigError(f"must be >= 0, got {self.keep_out_m}", key="keep_out_m")
        if self.alt_max_m < self.alt_min_m:
            raise ConfigError(f"must be >= alt_min_m ({self.alt_min_m}), got {self.alt_max_m}", key="alt_max_m")


@dataclass(frozen=True, kw_only=True)
class MovingSpec:
    speed_min_mps: float = 15.0
    speed_max_mps: float = 40.0
    crossing_angle_min_deg: float = 30.0
    crossing_angle_max_deg: float = 150.0
    alt_spread_m: float = 30.0
    crossing_time_min_frac: float = 0.1
    crossing_time_max_frac: float = 0.9
    crossing_offset_m: float = 300.0
    sensor: Literal["radar", "adsb"] = "adsb"

    def __post_init__(self) -> None:
        if not 0 < self.speed_min_mps <= self.speed_max_mps:
            raise ConfigError(f"need 0 < speed_min_mps <= speed_max_mps, got {self.speed_min_mps}", key="speed_min_mps")
        if not 0 < self.crossing_angle_min_deg <= self.crossing_angle_max_deg < 180:
            raise ConfigError("need 0 < crossing_angle_min_deg <= crossing_angle_max_deg < 180",
                              key="crossing_angle_min_deg")
        if not 0 <= self.crossing_time_min_frac <= self.crossing_time_max_frac <= 1:
            raise ConfigError("need 0 <= crossing_time_min_frac <= crossing_time_max_frac <= 1",
                              key="crossing_time_min_frac")
        if self.alt_spread_m < 0 or self.crossing_offset_m < 0:
            raise ConfigError("must be >= 0", key="alt_spread_m" if self.alt_spread_m < 0 else "crossing_offset_m")


@dataclass(frozen=True, kw_only=True)
class ArenaSurveillance:
    """The arena's ``surveillance``: report rates (Hz), radar range (m), report noise (m, 1-sigma)."""

    adsb_rate_hz: float = 1.0
    radar_rate_hz: float = 1.0
    radar_range_m: float = 3000.0
    position_noise_m: float = 0.0  # report position noise, 1-sigma per horizontal axis (0: ideal, as in the paper)
    altitude_noise_m: float = 0.0  # report altitude noise, 1-sigma

    def __post_init__(self) -> None:
        # Checked where the file is read, so that a bad value is named with its file and key
        # instead of failing later inside a worker's scenario (the type check rejects nan/inf).
        for name in ("adsb_rate_hz", "radar_rate_hz", "radar_range_m"):
            v = getattr(self, name)
            if not v > 0:
                raise ConfigError(f"must be > 0, got {v}", key=name)
        for name in ("position_noise_m", "altitude_noise_m"):
            v = getattr(self, name)
            if not v >= 0:
                raise ConfigError(f"must be >= 0, got {v}", key=name)


@dataclass(frozen=True, kw_only=True)
class ArenaSpec:
    """``config/arena.yaml`` (see the file's comments)."""

    name: str = "table1_arena"
    origin: GeoOrigin
    vehicle: Any = field(default_factory=dict)  # a scenario ``vehicle`` mapping (without ``start``)
    route: tuple[RoutePoint, ...]
    safety_radius_m: float = 150.0
    min_alt_m: float = 30.0
    max_alt_m: float = 200.0
    time_limit_factor: float = 2.0
    stationary: StationarySpec = field(default_factory=StationarySpec)
    moving: MovingSpec = field(default_factory=MovingSpec)
    surveillance: ArenaSurveillance = field(default_factory=ArenaSurveillance)

    def __post_init__(self) -> None:
        if len(self.route) < 2:
            raise ConfigError("must list at least two points (start and goal)", key="route")
        if not self.safety_radius_m > 0:
            raise ConfigError(f"must be > 0, got {self.safety_radius_m}", key="safety_radius_m")
        if not self.time_limit_factor >= 1:
            raise ConfigError(f"must be >= 1, got {self.time_limit_factor}", key="time_limit_factor")
        if not self.min_alt_m < self.max_alt_m:
            raise ConfigError(f"must be < max_alt_m ({self.max_alt_m}), got {self.min_alt_m}", key="min_alt_m")

    @property
    def cruise_speed_mps(self) -> float:
        return float(self.vehicle.get("cruise_speed_mps", 20.0))

    @property
    def route_length_m(self) -> float:
        pts = [(p.north_m, p.east_m, p.alt_m) for p in self.route]
        return float(sum(math.dist(a, b) for a, b in zip(pts, pts[1:])))

    @property
    def nominal_time_s(self) -> float:
        return self.route_length_m / self.cruise_speed_mps


def load_arena(path: str | Path = DEFAULT_ARENA) -> ArenaSpec:
    """Read and validate an arena file; errors are :class:`ConfigError` naming file and key."""
    p = Path(path)
    return arena_from_dict(load_yaml_file(p), source=p.name)


def arena_from_dict(data: Any, source: str = "<dict>") -> ArenaSpec:
    """Build and validate an :class:`ArenaSpec` from plain data (as YAML gives it)."""
    try:
        spec = build_dataclass(ArenaSpec, data)
    except ConfigError as exc:
        raise ConfigError(exc.reason, source=source, key=exc.key) from None
    if not isinstance(spec.vehicle, dict):
        raise ConfigError(f"must be a mapping, got {spec.vehicle!r}", source=source, key="vehicle")
    try:  # the vehicle is checked by the scenario schema (one source of truth for airframes)
        scenario_from_dict({"name": "check", "origin": dataclasses.asdict(spec.origin), "duration_s": 1,
                            "vehicle": spec.vehicle, "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}]})
    except ConfigError as exc:
        raise ConfigError(exc.reason, source=source, key=exc.key) from None
    return spec


def companion_config(arena: ArenaSpec, base: CompanionConfig | None = None) -> CompanionConfig:
    """The companion config the arena prescribes: RS (sphere) and the altitude limits."""
    cfg = base or CompanionConfig()
    safety = dataclasses.replace(cfg.safety, radius_m=arena.safety_radius_m, volume="sphere")
    vehicle = dataclasses.replace(cfg.vehicle, min_alt_m=arena.min_alt_m, max_alt_m=arena.max_alt_m)
    return dataclasses.replace(cfg, safety=safety, vehicle=vehicle)


def _route_arrays(arena: ArenaSpec) -> tuple[np.ndarray, np.ndarray]:
    pts = np.array([[p.north_m, p.east_m] for p in arena.route], dtype=float)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    return pts, np.concatenate([[0.0], np.cumsum(seg)])


def _route_point(pts: np.ndarray, cum: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent at arc length ``s`` along the route polyline (clamped)."""
    s = min(max(s, 0.0), float(cum[-1]))
    k = int(min(np.searchsorted(cum, s, side="right") - 1, len(pts) - 2))
    d = pts[k + 1] - pts[k]
    length = float(np.hypot(*d))
    u = d / length if length > 0 else np.array([1.0, 0.0])
    return pts[k] + u * (s - cum[k]), u


def arena_scenario(arena: ArenaSpec, n_static: int, n_moving: int, index: int, seed: int = 1) -> Scenario:
    """Arena ``index`` of the row ``(n_static, n_moving)`` (see the module doc)."""
    if n_static < 0 or n_moving < 0 or index < 0:
        raise ValueError(f"counts and index must be >= 0, got {n_static}, {n_moving}, {index}")
    rng = np.random.default_rng([int(seed), int(n_static), int(n_moving), int(index)])
    pts, cum = _route_arrays(arena)
    total = float(cum[-1])
    start, goal = pts[0], pts[-1]
    alt0 = arena.route[0].alt_m
    st = arena.stationary
    traffic: list[dict[str, Any]] = []
    for i in range(n_static):
        for _ in range(10_000):
            p, u = _route_point(pts, cum, rng.uniform(0.0, total))
            q = p + np.array([-u[1], u[0]]) * rng.uniform(-st.corridor_half_width_m, st.corridor_half_width_m)
            if min(np.hypot(*(q - start)), np.hypot(*(q - goal))) >= st.keep_out_m:
                break
        else:  # pragma: no cover - only for a corridor entirely inside the keep-out discs
            raise ValueError("the arena's keep_out_m leaves no room for stationary obstacles")
        traffic.append({"id": i + 1 if st.sensor == "radar" else 0x100000 + i + 1, "sensor": st.sensor,
                        "position": {"north_m": float(q[0]), "east_m": float(q[1]),
                                     "alt_m": float(rng.uniform(st.alt_min_m, st.alt_max_m))}})
    mv = arena.moving
    t_nom = arena.nominal_time_s
    for j in range(n_moving):
        t_x = rng.uniform(mv.crossing_time_min_frac, mv.crossing_time_max_frac) * t_nom
        s_x = t_x * arena.cruise_speed_mps + rng.uniform(-mv.crossing_offset_m, mv.crossing_offset_m)
        p, u = _route_point(pts, cum, s_x)
        route_course = math.atan2(u[1], u[0])
        cross = math.radians(rng.uniform(mv.crossing_angle_min_deg, mv.crossing_angle_max_deg))
        course = route_course + (cross if rng.random() < 0.5 else -cross)
        speed = rng.uniform(mv.speed_min_mps, mv.speed_max_mps)
        v = np.array([speed * math.cos(course), speed * math.sin(course)])
        p0 = p - v * t_x
        alt = alt0 + rng.uniform(-mv.alt_spread_m, mv.alt_spread_m)
        traffic.append({"id": (0xA00000 + j + 1) if mv.sensor == "adsb" else 30000 + j + 1, "sensor": mv.sensor,
                        "position": {"north_m": float(p0[0]), "east_m": float(p0[1]), "alt_m": float(alt)},
                        "velocity": {"north_mps": float(v[0]), "east_mps": float(v[1]), "up_mps": 0.0}})
    first = arena.route[0]
    heading = math.degrees(math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0]))
    sv = arena.surveillance
    data = {
        "name": f"{arena.name}_{n_static}s_{n_moving}m_{index}",
        "origin": dataclasses.asdict(arena.origin),
        "duration_s": arena.time_limit_factor * t_nom,
        "vehicle": {**arena.vehicle, "start": {"north_m": first.north_m, "east_m": first.east_m, "alt_m": first.alt_m,
                                               "heading_deg": heading}},
        "mission": [{"north_m": p.north_m, "east_m": p.east_m, "alt_m": p.alt_m} for p in arena.route],
        "traffic": traffic,
        "surveillance": {"adsb_rate_hz": sv.adsb_rate_hz, "radar_rate_hz": sv.radar_rate_hz,
                         "radar_range_m": sv.radar_range_m, "position_noise_m": sv.position_noise_m,
                         "altitude_noise_m": sv.altitude_noise_m, "seed": int(seed)},
    }
    return scenario_from_dict(data, source=data["name"])


__all__ = ["DEFAULT_ARENA", "EXTENDED_ROWS", "PAPER_ROWS", "ArenaSpec", "arena_from_dict", "arena_scenario",
           "companion_config", "load_arena"]
