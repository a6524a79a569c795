"""Scenario files: the typed schema of docs/interfaces.md, loaded from YAML.

A scenario describes one encounter: where the local frame is (``origin``), how long to fly
(``duration_s``), the vehicle and its limits, the mission it flies, the traffic (intruders and
obstacles) and how imperfect the surveillance is. Everything is validated on load; errors are
:class:`companion.config.ConfigError` whose one-line message names the file and key path, e.g.
``head_on.yaml: traffic[1].velocity.north_mps: must be a number, got 'fast'``.

Fields beyond docs/interfaces.md (all optional, additive): ``vehicle.acceptance_radius_m``,
``vehicle.max_bank_rate_deg_s``, ``vehicle.max_accel_mps2``, ``vehicle.max_yaw_rate_deg_s``,
``vehicle.loiter_radius_m``, ``vehicle.start.speed_mps``, ``traffic[].disappear_s``,
``traffic[].emitter_type``, ``traffic[].manoeuvres`` (intruder turns and climbs, see
:class:`ManoeuvreSpec`) and ``surveillance.latency_s`` (report delivery delay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from companion.config import ConfigError, build_dataclass, load_yaml_file
from companion.core.geo import GeoOrigin

#: ADSB_EMITTER_TYPE values used as defaults (MAVLink common.xml).
ADSB_EMITTER_TYPE_LIGHT = 1
ADSB_EMITTER_TYPE_POINT_OBSTACLE = 19


def _finite(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"must be finite, got {value}", key=name)
    if positive and value <= 0:
        raise ConfigError(f"must be > 0, got {value}", key=name)
    if nonneg and value < 0:
        raise ConfigError(f"must be >= 0, got {value}", key=name)


@dataclass(frozen=True, kw_only=True)
class StartSpec:
    """Initial vehicle state: position in the local frame (alt above the origin), heading in
    degrees clockwise from north; ``speed_mps`` None means cruise speed (0 for a multirotor
    would be a hover start: give it explicitly)."""

    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 100.0
    heading_deg: float = 0.0
    speed_mps: float | None = None


@dataclass(frozen=True, kw_only=True)
class VehicleSpec:
    type: Literal["fixed_wing", "multirotor"] = "fixed_wing"
    cruise_speed_mps: float = 20.0
    min_speed_mps: float = 14.0
    max_speed_mps: float = 30.0
    max_bank_deg: float = 35.0
    max_climb_mps: float = 5.0
    max_descent_mps: float = 4.0
    acceptance_radius_m: float = 30.0  # waypoint acceptance radius (ArduPlane WP_RADIUS)
    max_bank_rate_deg_s: float = 45.0  # roll-rate limit on the bank angle
    max_accel_mps2: float = 2.0  # along-track acceleration limit
    max_vert_accel_mps2: float = 3.0  # limit on changes of the climb rate
    max_yaw_rate_deg_s: float = 90.0  # multirotor only: turn-on-the-spot rate limit
    loiter_radius_m: float | None = None  # None: 1.5 x the minimum turn radius at cruise
    start: StartSpec = field(default_factory=StartSpec)

    def __post_init__(self) -> None:
        for name in (
            "cruise_speed_mps",
            "max_speed_mps",
            "max_climb_mps",
            "max_descent_mps",
            "acceptance_radius_m",
            "max_bank_rate_deg_s",
            "max_accel_mps2",
            "max_vert_accel_mps2",
            "max_yaw_rate_deg_s",
        ):
            _finite(name, getattr(self, name), positive=True)
        _finite("min_speed_mps", self.min_speed_mps, nonneg=True)
        if self.type == "fixed_wing" and self.min_speed_mps <= 0:
            raise ConfigError("must be > 0 for a fixed_wing (it cannot hover)", key="min_speed_mps")
        if not self.min_speed_mps <= self.cruise_speed_mps <= self.max_speed_mps:
            raise ConfigError(
                f"must lie in [min_speed_mps, max_speed_mps] = [{self.min_speed_mps}, {self.max_speed_mps}], "
                f"got {self.cruise_speed_mps}",
                key="cruise_speed_mps",
            )
        if not 0 < self.max_bank_deg < 90:
            raise ConfigError(f"must be in (0, 90) degrees, got {self.max_bank_deg}", key="max_bank_deg")
        if self.loiter_radius_m is not None:
            _finite("loiter_radius_m", self.loiter_radius_m, positive=True)
        s = self.start.speed_mps
        if s is not None and not (self.min_speed_mps <= s <= self.max_speed_mps):
            raise ConfigError(
                f"must lie in [{self.min_speed_mps}, {self.max_speed_mps}], got {s}", key="start.speed_mps"
            )


@dataclass(frozen=True, kw_only=True)
class MissionPoint:
    """A mission waypoint in the local frame; ``speed_mps`` sets the speed from here on."""

    north_m: float
    east_m: float
    alt_m: float
    speed_mps: float | None = None

    def __post_init__(self) -> None:
        if self.speed_mps is not None:
            _finite("speed_mps", self.speed_mps, positive=True)


@dataclass(frozen=True, kw_only=True)
class PositionSpec:
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class VelocitySpec:
    north_mps: float = 0.0
    east_mps: float = 0.0
    up_mps: float = 0.0


@dataclass(frozen=True, kw_only=True)
class ManoeuvreSpec:
    """One intruder manoeuvre: from sim time ``t_s`` for ``duration_s`` seconds the target turns
    at ``turn_rate_dps`` (degrees per second, positive = clockwise seen from above, at constant
    horizontal speed; the new course is kept afterwards) and, if ``climb_mps`` is given, holds
    that vertical rate (positive up; afterwards the vertical rate it had before comes back)."""

    t_s: float
    duration_s: float
    turn_rate_dps: float = 0.0
    climb_mps: float | None = None

    def __post_init__(self) -> None:
        _finite("t_s", self.t_s, nonneg=True)
        _finite("duration_s", self.duration_s, positive=True)
        _finite("turn_rate_dps", self.turn_rate_dps)
        if abs(self.turn_rate_dps) > 90.0:
            raise ConfigError(f"must be within +-90 deg/s, got {self.turn_rate_dps}", key="turn_rate_dps")
        if self.climb_mps is not None:
            _finite("climb_mps", self.climb_mps)
        if self.turn_rate_dps == 0.0 and self.climb_mps is None:
            raise ConfigError("a manoeuvre needs turn_rate_dps or climb_mps", key="turn_rate_dps")


@dataclass(frozen=True, kw_only=True)
class TrafficSpec:
    """One intruder or obstacle, flying a straight line at constant velocity (the paper's
    assumption: intruders do not manoeuvre). ``position`` is where it is at ``appear_s``
    (0 unless it pops up); ``velocity`` omitted (or zero) makes it a stationary obstacle."""

    id: int
    sensor: Literal["adsb", "radar"]
    position: PositionSpec
    # Not Optional: the shared loader reports errors inside an Optional mapping only as "must be
    # mapping or null"; a missing (or null) velocity is the zero vector, i.e. stationary.
    velocity: VelocitySpec = field(default_factory=VelocitySpec)
    callsign: str = ""
    appear_s: float = 0.0
    disappear_s: float | None = None
    emitter_type: int | None = None  # ADS-B only; default LIGHT (1), POINT_OBSTACLE (19) if stationary
    manoeuvres: tuple[ManoeuvreSpec, ...] = ()  # in time order, not overlapping, from appear_s on

    def __post_init__(self) -> None:
        if self.sensor == "adsb" and not 0 < self.id < 2**24:
            raise ConfigError(f"an ADS-B ICAO address must be in 1..0xFFFFFF, got {self.id}", key="id")
        if self.sensor == "radar" and not 0 <= self.id < 2**16:
            # OBSTACLE_DISTANCE_3D.obstacle_id is a uint16
            raise ConfigError(f"a radar obstacle id must be in 0..65535, got {self.id}", key="id")
        if len(self.callsign) > 8 or not all(c.isascii() and c.isprintable() for c in self.callsign):
            raise ConfigError(f"must be at most 8 printable ASCII characters, got {self.callsign!r}", key="callsign")
        _finite("appear_s", self.appear_s, nonneg=True)
        if self.disappear_s is not None and self.disappear_s <= self.appear_s:
            raise ConfigError(f"must be > appear_s ({self.appear_s}), got {self.disappear_s}", key="disappear_s")
        if self.emitter_type is not None and not 0 <= self.emitter_type <= 19:
            raise ConfigError(f"must be an ADSB_EMITTER_TYPE 0..19, got {self.emitter_type}", key="emitter_type")
        if self.manoeuvres and self.stationary:
            raise ConfigError("a stationary obstacle cannot manoeuvre (give it a velocity)", key="manoeuvres")
        t_free = self.appear_s
        for j, m in enumerate(self.manoeuvres):
            if m.t_s < t_free - 1e-9:
                raise ConfigError(
                    f"must start at or after {t_free} (appear_s or the end of the previous manoeuvre), got {m.t_s}",
                    key=f"manoeuvres[{j}].t_s",
                )
            t_free = m.t_s + m.duration_s

    @property
    def stationary(self) -> bool:
        v = self.velocity
        return v.north_mps == 0 and v.east_mps == 0 and v.up_mps == 0

    @property
    def adsb_emitter_type(self) -> int:
        if self.emitter_type is not None:
            return self.emitter_type
        return ADSB_EMITTER_TYPE_POINT_OBSTACLE if self.stationary else ADSB_EMITTER_TYPE_LIGHT


@dataclass(frozen=True, kw_only=True)
class SurveillanceSpec:
    adsb_rate_hz: float = 1.0  # the paper: "TCAS details are obtained at a time interval of 1 s"
    radar_rate_hz: float = 1.0
    radar_range_m: float = 10000.0
    position_noise_m: float = 0.0  # 1-sigma, per horizontal axis
    altitude_noise_m: float = 0.0  # 1-sigma
    dropout_prob: float = 0.0  # probability that one report is lost
    seed: int = 1
    latency_s: float = 0.0  # each report is delivered (and time-stamped) this long after its measurement

    def __post_init__(self) -> None:
        for name in ("adsb_rate_hz", "radar_rate_hz", "radar_range_m"):
            _finite(name, getattr(self, name), positive=True)
        if self.adsb_rate_hz > 50 or self.radar_rate_hz > 50:
            raise ConfigError("report rates must be <= 50 Hz (the integration rate)", key="adsb_rate_hz")
        for name in ("position_noise_m", "altitude_noise_m"):
            _finite(name, getattr(self, name), nonneg=True)
        if not 0.0 <= self.dropout_prob < 1.0:
            raise ConfigError(f"must be in [0, 1), got {self.dropout_prob}", key="dropout_prob")
        _finite("latency_s", self.latency_s, nonneg=True)
        if self.latency_s > 30.0:
            raise ConfigError(f"must be <= 30 s, got {self.latency_s}", key="latency_s")


@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    origin: GeoOrigin
    duration_s: float
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    mission: tuple[MissionPoint, ...]
    traffic: tuple[TrafficSpec, ...] = ()
    surveillance: SurveillanceSpec = field(default_factory=SurveillanceSpec)

    def __post_init__(self) -> None:
        _finite("duration_s", self.duration_s, positive=True)
        if not self.mission:
            raise ConfigError("must list at least one waypoint", key="mission")
        seen: dict[int, int] = {}
        for i, t in enumerate(self.traffic):
            if t.id in seen:
                raise ConfigError(f"duplicate id {t.id} (also traffic[{seen[t.id]}])", key=f"traffic[{i}].id")
            seen[t.id] = i


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """Build and validate a :class:`Scenario` from plain data (as YAML gives it)."""
    try:
        return build_dataclass(Scenario, data)
    except ConfigError as exc:
        raise ConfigError(exc.reason, source=source, key=exc.key) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file; errors name the file (by its base name) and key."""
    p = Path(path)
    data = load_yaml_file(p)
    return scenario_from_dict(data, source=p.name)


__all__ = [
    "ManoeuvreSpec",
    "MissionPoint",
    "PositionSpec",
    "Scenario",
    "StartSpec",
    "SurveillanceSpec",
    "TrafficSpec",
    "VehicleSpec",
    "VelocitySpec",
    "load_scenario",
    "scenario_from_dict",
]
