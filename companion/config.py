"""The companion's one configuration schema: typed, frozen dataclasses loaded from YAML.

Every key is optional; the defaults below are the documented defaults (``config/companion.yaml``
repeats them with comments, and a test keeps the two in step). Unknown keys, wrong types and
out-of-range values raise :class:`ConfigError`, whose message names the file and the key path,
e.g. ``config.yaml: safety.radius_m: must be > 0, got -5``.

No other module reads YAML or environment variables for configuration.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, Union, get_args, get_origin, get_type_hints

import yaml


class ConfigError(ValueError):
    """A configuration (or scenario) file is invalid. ``str()`` is a one-line message that names
    the file, the key path and what was expected."""

    def __init__(self, message: str, *, source: str = "", key: str = "") -> None:
        self.source = source
        self.key = key
        self.reason = message
        prefix = ": ".join(p for p in (source, key) if p)
        # The one-line promise holds whatever a file holds: a value or a path with a newline in it
        # is shown escaped, never as a second line.
        super().__init__(_one_line(f"{prefix}: {message}" if prefix else message))


def _one_line(text: str) -> str:
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _check(cond: bool, key: str, message: str) -> None:
    if not cond:
        raise ConfigError(message, key=key)


# --------------------------------------------------------------------------------------------
# Sections


@dataclass(frozen=True, kw_only=True)
class MavlinkConfig:
    connect: str = "udpout:127.0.0.1:14555"  # where the autopilot (or sim-vehicle) listens
    system_id: int = 1  # our system id: the vehicle's, as a companion computer
    component_id: int = 196  # MAV_COMP_ID_OBSTACLE_AVOIDANCE
    target_system: int = 0  # 0: take the system id of the first autopilot heartbeat
    target_component: int = 1
    heartbeat_timeout_s: float = 5.0  # no vehicle heartbeat this long -> link lost
    signing_key_file: str | None = None  # 32-byte key (raw or 64 hex chars); enables signing
    tlog_file: str | None = None  # record every message in and out (.tlog)
    trusted_traffic_sources: tuple[int, ...] = ()  # system ids allowed to send traffic; () = vehicle only

    def __post_init__(self) -> None:
        _check(1 <= self.system_id <= 255, "system_id", f"must be 1..255, got {self.system_id}")
        _check(1 <= self.component_id <= 255, "component_id", f"must be 1..255, got {self.component_id}")
        _check(0 <= self.target_system <= 255, "target_system", f"must be 0..255, got {self.target_system}")
        _check(self.heartbeat_timeout_s > 0, "heartbeat_timeout_s", f"must be > 0, got {self.heartbeat_timeout_s}")


@dataclass(frozen=True, kw_only=True)
class CrewedVolumeConfig:
    """``safety.crewed_volume``: a larger well-clear volume against crewed traffic than against
    drones and obstacles (strategy ``optimal``; docs/planner.md, "Per-class volumes"). A
    cylinder; the defaults are the ASTM F3442 small-UAS well clear (2000 ft horizontally, 250 ft
    above and below). Crewed traffic is kept out of it and out of the main volume (their union:
    never less room than a drone gets). ``safety.horizontal_margin_m`` / ``vertical_margin_m`` (sensor and
    altimetry error) are added to it as to the main volume. Who is crewed:
    ``planner.rules_of_air.crewed_emitter_types`` and ``unknown_is_crewed`` (whether or not the
    rules of the air are enabled); radar tracks never are. Off by default: every ADS-B intruder of
    the bundled scenarios and encounter sets reports a crewed type (LIGHT), so turning it on
    changes every figure measured with them."""

    enabled: bool = False
    radius_m: float = 609.6  # horizontal radius of the well-clear cylinder
    height_m: float = 76.2  # half-height: it extends this far above and below us

    def __post_init__(self) -> None:
        for name in ("radius_m", "height_m"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), name, f"must be a finite number > 0, got {v}")


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    radius_m: float = 150.0  # RS: radius of the safety sphere (or the cylinder's horizontal radius)
    volume: Literal["sphere", "cylinder"] = "sphere"
    height_m: float = 50.0  # cylinder half-height: it extends this far above and below us
    lookahead_s: float = 60.0
    horizontal_margin_m: float = 0.0  # sensor-error gap added to the horizontal extent
    vertical_margin_m: float = 0.0  # altimetry-error gap added to the vertical extent
    advisory_s: float = 60.0  # time to entry at or below which a conflict is an advisory
    corrective_s: float = 35.0  # ... corrective
    warning_s: float = 20.0  # ... warning
    hysteresis_s: float = 3.0  # a level drops only once time to entry exceeds its threshold by this
    clear_dwell_s: float = 3.0  # 'clear' (and forgetting a track's alert) only after this long without a threat
    crewed_volume: CrewedVolumeConfig = field(default_factory=CrewedVolumeConfig)  # well clear of crewed traffic

    def __post_init__(self) -> None:
        for name in ("radius_m", "height_m", "lookahead_s"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), name, f"must be a finite number > 0, got {v}")
        for name in ("horizontal_margin_m", "vertical_margin_m", "hysteresis_s", "clear_dwell_s"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), name, f"must be a finite number >= 0, got {v}")
        _check(
            0 < self.warning_s <= self.corrective_s <= self.advisory_s,
            "warning_s",
            "alert thresholds must satisfy 0 < warning_s <= corrective_s <= advisory_s, got "
            f"{self.warning_s}, {self.corrective_s}, {self.advisory_s}",
        )


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    type: Literal["fixed_wing", "multirotor"] = "fixed_wing"
    cruise_speed_mps: float = 20.0
    min_speed_mps: float = 14.0
    max_speed_mps: float = 30.0
    max_bank_deg: float = 35.0
    max_climb_mps: float = 5.0
    max_descent_mps: float = 4.0
    min_alt_m: float = 30.0  # altitude floor relative to home for avoidance waypoints
    max_alt_m: float = 400.0  # altitude ceiling relative to home
    acceptance_radius_m: float = 30.0  # waypoint acceptance radius the autopilot uses

    def __post_init__(self) -> None:
        for name in ("cruise_speed_mps", "max_speed_mps", "max_climb_mps", "max_descent_mps", "acceptance_radius_m"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), name, f"must be a finite number > 0, got {v}")
        _check(self.min_speed_mps >= 0, "min_speed_mps", f"must be >= 0, got {self.min_speed_mps}")
        _check(
            self.min_speed_mps <= self.max_speed_mps,
            "min_speed_mps",
            f"must be <= max_speed_mps ({self.max_speed_mps}), got {self.min_speed_mps}",
        )
        _check(
            self.min_speed_mps <= self.cruise_speed_mps <= self.max_speed_mps,
            "cruise_speed_mps",
            f"must lie in [min_speed_mps, max_speed_mps] = [{self.min_speed_mps}, {self.max_speed_mps}], "
            f"got {self.cruise_speed_mps}",
        )
        _check(0 < self.max_bank_deg < 90, "max_bank_deg", f"must be in (0, 90) degrees, got {self.max_bank_deg}")
        _check(self.min_alt_m < self.max_alt_m, "min_alt_m", f"must be < max_alt_m ({self.max_alt_m}), got {self.min_alt_m}")


#: ADSB_EMITTER_TYPE values (MAVLink common.xml) of aircraft with a crew on board: LIGHT,
#: SMALL, LARGE, HIGH_VORTEX_LARGE, HEAVY, HIGHLY_MANUV, ROTOCRAFT, GLIDER, LIGHTER_AIR,
#: PARACHUTE, ULTRA_LIGHT. Not crewed: UAV (14), SPACE (15), the surface vehicles (17, 18) and
#: POINT_OBSTACLE (19); unknown: NO_INFO (0) and the unassigned values (8, 13, 16).
CREWED_EMITTER_TYPES = (1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12)


@dataclass(frozen=True, kw_only=True)
class RulesOfAirConfig:
    """``planner.rules_of_air``: give way to crewed traffic the way a pilot expects (strategy
    ``optimal``; docs/planner.md, "Rules of the air"). A preference among equally safe plans,
    never a constraint on safety. On by default since 2026-12-24, when the heading escapes
    (``planner.escape_turns_deg``) removed the one loss of separation it had cost in 1,000
    manoeuvring encounters (docs/planner.md); ``enabled: false`` treats every intruder alike."""

    enabled: bool = True
    crewed_emitter_types: tuple[int, ...] = CREWED_EMITTER_TYPES  # ADSB_EMITTER_TYPE values that carry a crew
    unknown_is_crewed: bool = False  # ADS-B with no type (NO_INFO 0, unassigned 8, 13, 16) counts as crewed
    head_on_within_deg: float = 30.0  # tracks within this of opposite, intruder ahead: head-on
    overtaking_within_deg: float = 70.0  # approaching from behind within this of the other's tail (and faster): overtaking
    level_band_m: float = 30.0  # a crewed aircraft within this height of us is at our level (no sense to cross)

    def __post_init__(self) -> None:
        for i, v in enumerate(self.crewed_emitter_types):
            _check(0 <= v <= 19, f"crewed_emitter_types[{i}]", f"must be an ADSB_EMITTER_TYPE 0..19, got {v}")
        _check(0 < self.head_on_within_deg < 90, "head_on_within_deg", f"must be in (0, 90) degrees, got {self.head_on_within_deg}")
        _check(0 < self.overtaking_within_deg < 90, "overtaking_within_deg",
               f"must be in (0, 90) degrees, got {self.overtaking_within_deg}")
        _check(self.level_band_m >= 0 and math.isfinite(self.level_band_m), "level_band_m",
               f"must be a finite number >= 0, got {self.level_band_m}")


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    #: Old key names still accepted (config keys are a contract): old -> new.
    ALIASES: ClassVar[dict[str, str]] = {"lateral_offsets_m": "lateral_offsets_rs",
                                         "altitude_offsets_m": "altitude_offsets_extent"}

    strategy: Literal["seed", "optimal", "none"] = "optimal"
    cycle_hz: float = 2.0  # decision cycle rate
    lateral_offsets_rs: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 4.5)  # in multiples of RS (alias: lateral_offsets_m)
    altitude_offsets_extent: tuple[float, ...] = (1.0, 1.5, 2.5)  # in multiples of the vertical extent (alias: altitude_offsets_m)
    speed_factors: tuple[float, ...] = (0.75, 1.3)  # of cruise speed, clamped to the limits
    side_change_penalty: float = 0.3  # cost (in fractions of the nominal leg) of reversing sides
    clear_margin_s: float = 5.0  # threats must be diverging for this long before restoring
    margin_m: float = 30.0  # path-following allowance added to RS in planned clearances (and the seed's offset)
    # The manoeuvre trigger's allowance: with no plan active, ``optimal`` manoeuvres only when the
    # route as flown enters the volume inflated by sigma_factor * sigma + alert_margin_m. The route
    # is what the vehicle flies, so no path-following allowance is needed there; margin_m still
    # applies to every plan, to keeping and restoring one, and to the threat report (a traffic
    # advisory without a manoeuvre). alert_margin_m >= margin_m is the trigger of margin_m.
    alert_margin_m: float = 0.0
    # An active plan is kept while its remaining path stays out of the volume inflated by
    # sigma_factor * sigma + keep_margin_m (default 15 m: half the path-following margin; 0 is
    # the alert volume, whose entry starts a manoeuvre). A new plan is built clear of margin_m
    # (+ the commit margin); the gap between the two is the hysteresis that stops a re-plan for
    # every small change of a track's prediction. keep_margin_m >= margin_m: kept only while
    # clear of margin_m, as before 2026-12-24.
    keep_margin_m: float = 15.0
    # ... and, for moving ADS-B traffic judged by the main volume, only once that entry is this
    # close in time (seconds; null: safety.lookahead_s, the trigger before this key). Further out
    # the conflict is a traffic advisory: waiting lets a manoeuvring intruder show where it is
    # going. Radar tracks, stationary tracks and crewed traffic under safety.crewed_volume (a
    # wider volume needs the longer manoeuvre) trigger within the whole look-ahead. 25 s since
    # 2026-12-24 evening (35 s, the corrective level, before): with the heading escapes a late
    # turn towards us is met, and the later trigger cut the manoeuvring set's nuisance from
    # 20.6 to 14.8 % with no loss of separation (docs/planner.md).
    manoeuvre_within_s: float | None = 25.0
    # ... but never later than this vehicle can still get out of the way: the trigger above is
    # raised to the time a bank-limited turn and a straight run at cruise speed need to put
    # the main volume's horizontal extent plus margin_m beside the old track
    # (trajectory.sideways_escape_s), plus this allowance (seconds: a decision cycle, a verified
    # upload, the autopilot's response). 20 m/s and a 150 m sphere need 10.7 + 5 s (the 25 s
    # stands); a 5 m/s quad 235 m aside (config/px4.yaml) needs 47.4 + 5 s. Climbs are not counted: the
    # altitude band or a crewed aircraft's level may forbid them (docs/planner.md).
    manoeuvre_reaction_s: float = 5.0
    # The trigger for a moving ADS-B track (judged by the main volume, not stale) counts the
    # uncertainty grown since its last report (tracking.coast_sigma_growth_mps) for at most this
    # many seconds: the report interval, so that a missed report alone does not start a manoeuvre
    # (a plan is still built, kept and re-planned with all of it). null: all of it.
    alert_coast_cap_s: float | None = 1.0
    sigma_factor: float = 2.0  # the volume is inflated by this many track 1-sigma uncertainties
    commit_extra_m: float = 20.0  # a new plan must clear a volume inflated this much more (margin hysteresis)...
    commit_growth_mps: float = 1.0  # ... plus this much per second of prediction (track velocity error)
    commit_guard_fraction: float = 0.25  # ... and stay clear this fraction of the look-ahead past it
    max_side_tracks: int = 8  # pass sides are remembered against at most this many most imminent threats
    # When no candidate of the fixed family resolves the threats, optimal searches a lattice of the
    # predicted free space this far either side of the route for a gap (metres; 0: off).
    gap_search_half_width_m: float = 1500.0
    # When nothing else is clear, the gap search also tries paths that change height on the way
    # (levels between the floor and the ceiling, within the climb and descent gradients).
    gap_search_climb: bool = True
    # When nothing that follows the route is clear of a moving threat, optimal also tries heading
    # escapes: turns of these many degrees either side of the current course ([]: off), each held
    # for each of escape_hold_s seconds before rejoining, level or with the altitude offsets' first
    # step. The route-following family only steers towards points ahead on the route, which
    # against a late turn towards us can mean flying towards the threat.
    escape_turns_deg: tuple[float, ...] = (45.0, 90.0, 135.0)
    escape_hold_s: tuple[float, ...] = (10.0, 20.0, 30.0)
    rules_of_air: RulesOfAirConfig = field(default_factory=RulesOfAirConfig)  # give way to crewed traffic

    @property
    def lateral_offsets_m(self) -> tuple[float, ...]:
        """Old name of :attr:`lateral_offsets_rs` (the values were always multiples of RS)."""
        return self.lateral_offsets_rs

    @property
    def altitude_offsets_m(self) -> tuple[float, ...]:
        """Old name of :attr:`altitude_offsets_extent` (the values were always multiples of the
        volume's vertical extent, not metres)."""
        return self.altitude_offsets_extent

    def __post_init__(self) -> None:
        for name in ("commit_extra_m", "commit_growth_mps", "commit_guard_fraction"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), name, f"must be a finite number >= 0, got {v}")
        _check(self.max_side_tracks >= 1, "max_side_tracks", f"must be >= 1, got {self.max_side_tracks}")
        _check(self.gap_search_half_width_m >= 0 and math.isfinite(self.gap_search_half_width_m), "gap_search_half_width_m",
               f"must be a finite number >= 0, got {self.gap_search_half_width_m}")
        _check(0 < self.cycle_hz <= 50, "cycle_hz", f"must be in (0, 50], got {self.cycle_hz}")
        _check(self.margin_m >= 0 and math.isfinite(self.margin_m), "margin_m", f"must be a finite number >= 0, got {self.margin_m}")
        _check(self.alert_margin_m >= 0 and math.isfinite(self.alert_margin_m), "alert_margin_m",
               f"must be a finite number >= 0, got {self.alert_margin_m}")
        _check(self.keep_margin_m >= 0 and math.isfinite(self.keep_margin_m), "keep_margin_m",
               f"must be a finite number >= 0, got {self.keep_margin_m}")
        _check(self.alert_coast_cap_s is None or (self.alert_coast_cap_s >= 0 and math.isfinite(self.alert_coast_cap_s)),
               "alert_coast_cap_s", f"must be a finite number >= 0 (or null: no cap), got {self.alert_coast_cap_s}")
        _check(self.manoeuvre_within_s is None or (self.manoeuvre_within_s > 0 and math.isfinite(self.manoeuvre_within_s)),
               "manoeuvre_within_s", f"must be a finite number > 0 (or null: the look-ahead), got {self.manoeuvre_within_s}")
        _check(self.manoeuvre_reaction_s >= 0 and math.isfinite(self.manoeuvre_reaction_s), "manoeuvre_reaction_s",
               f"must be a finite number >= 0 (seconds), got {self.manoeuvre_reaction_s}")
        _check(
            self.sigma_factor >= 0 and math.isfinite(self.sigma_factor),
            "sigma_factor",
            f"must be a finite number >= 0, got {self.sigma_factor}",
        )
        for name in ("lateral_offsets_rs", "altitude_offsets_extent", "speed_factors"):
            vals = getattr(self, name)
            _check(all(v > 0 and math.isfinite(v) for v in vals), name, f"entries must be finite and > 0, got {list(vals)}")
        for i, v in enumerate(self.escape_turns_deg):
            _check(0 < v <= 180 and math.isfinite(v), f"escape_turns_deg[{i}]", f"must be in (0, 180] degrees, got {v}")
        for i, v in enumerate(self.escape_hold_s):
            _check(v > 0 and math.isfinite(v), f"escape_hold_s[{i}]", f"must be a finite number > 0 (seconds), got {v}")
        _check(bool(self.escape_hold_s) or not self.escape_turns_deg, "escape_hold_s",
               "must not be empty while escape_turns_deg is set (use escape_turns_deg: [] to turn escapes off)")
        _check(self.side_change_penalty >= 0, "side_change_penalty", f"must be >= 0, got {self.side_change_penalty}")
        _check(self.clear_margin_s >= 0, "clear_margin_s", f"must be >= 0, got {self.clear_margin_s}")


@dataclass(frozen=True, kw_only=True)
class TrackingConfig:
    stale_after_s: float = 3.0  # no report this long: the track is coasting (dead-reckoned)
    drop_after_s: float = 10.0  # no report this long: the track is dropped
    max_speed_mps: float = 350.0  # plausibility ceiling on reported/estimated speed
    max_tracks: int = 20000  # hard bound on memory: beyond it the oldest tracks are evicted
    own_icao: int | None = None  # our own ADS-B address, ignored as traffic
    position_sigma_m: float = 10.0  # assumed report position uncertainty (1-sigma)
    coast_sigma_growth_mps: float = 5.0  # uncertainty growth while coasting
    max_range_m: float = 1.0e6  # plausibility: reports farther than this from home are rejected
    max_abs_alt_m: float = 1.0e5  # plausibility: |altitude| beyond this is rejected
    jump_gate_m: float = 100.0  # base gate on the innovation vs the dead-reckoned position
    max_accel_mps2: float = 15.0  # traffic manoeuvre allowance in the jump gate (0.5 a dt^2)
    radar_alpha: float = 0.5  # alpha-beta filter gain for velocity estimated from positions
    # An ADS-B track's position is filtered with its reported velocity (x <- x_p + gain (z - x_p),
    # x_p dead-reckoned with the mean of the last two reported velocities): the least-squares
    # mean 1/k of the first reports until it falls to this gain. 0.2 (the default) cuts white
    # report noise to a third (docs/tracking_fastsim.md); 1: every report's position as it
    # stands (no filter, as before 2026-12-24).
    adsb_position_gain: float = 0.2
    # The planner's manoeuvre trigger judges an ADS-B track by the uncertainty its filtered
    # position has (TrackSet.sigma_report_m): the report noise measured from the filter's own
    # innovations, with position_sigma_m counted as this many reports of prior, cut by what the
    # filter averages out, plus the lag a biased reported velocity leaves (core/tracking.py).
    # Plans keep position_sigma_m. null: the trigger takes position_sigma_m as well (as before
    # 2026-12-25); so does every track while adsb_position_gain is 1.
    adsb_noise_prior_reports: float | None = 10.0
    # ... and never below this (m, 1-sigma): what the innovations cannot see, an error all of a
    # track's reports share (its own GNSS error; NACp 10 is EPU < 10 m at 95 %, 4 m per axis)
    adsb_sigma_floor_m: float = 4.0
    stationary_speed_mps: float = 0.5  # below this (after 3 updates) a track is observed static
    # A position-only (radar) track's positions of the last this many seconds (at most 20 of them,
    # evenly spaced whatever the report rate) decide whether it is stationary (a least-squares
    # slope test, see core/tracking.py) once there are STATIONARY_WINDOW_MIN of them; 0: the
    # alpha-beta speed alone, as before (about 0.2 sigma / T of noise per axis).
    stationary_window_s: float = 20.0
    own_echo_distance_m: float = 50.0  # an ADS-B track this close to us ...
    own_echo_speed_mps: float = 5.0  # ... and moving with us within this is our own echo
    future_tolerance_s: float = 1.0  # reports stamped further than this ahead of now are rejected
    jump_reinit_count: int = 3  # consecutive jump rejections after which a track is re-initialised (suspect)
    velocity_check_mps: float = 10.0  # ADS-B velocity vs position change: allowed mismatch (plus 4.3 sigma / dt)
    duplicate_window_s: float = 0.5  # the same ICAO at the same position within this: one report seen twice
    duplicate_distance_m: float = 1.0  # ... "the same position": within this distance

    def __post_init__(self) -> None:
        for name in ("future_tolerance_s", "velocity_check_mps", "duplicate_window_s", "duplicate_distance_m"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), name, f"must be a finite number >= 0, got {v}")
        _check(self.jump_reinit_count >= 1, "jump_reinit_count", f"must be >= 1, got {self.jump_reinit_count}")
        for name in ("max_range_m", "max_abs_alt_m", "jump_gate_m"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), name, f"must be a finite number > 0, got {v}")
        for name in ("max_accel_mps2", "stationary_speed_mps", "own_echo_distance_m", "own_echo_speed_mps"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), name, f"must be a finite number >= 0, got {v}")
        _check(self.stationary_window_s >= 0 and math.isfinite(self.stationary_window_s), "stationary_window_s",
               f"must be a finite number >= 0 (0: off), got {self.stationary_window_s}")
        _check(0 < self.radar_alpha <= 1, "radar_alpha", f"must be in (0, 1], got {self.radar_alpha}")
        _check(0 < self.adsb_position_gain <= 1, "adsb_position_gain", f"must be in (0, 1], got {self.adsb_position_gain}")
        if self.adsb_noise_prior_reports is not None:
            v = self.adsb_noise_prior_reports
            _check(v > 0 and math.isfinite(v), "adsb_noise_prior_reports",
                   f"must be a finite number > 0 (null: off), got {v}")
        _check(self.adsb_sigma_floor_m >= 0 and math.isfinite(self.adsb_sigma_floor_m), "adsb_sigma_floor_m",
               f"must be a finite number >= 0, got {self.adsb_sigma_floor_m}")
        _check(self.stale_after_s > 0, "stale_after_s", f"must be > 0, got {self.stale_after_s}")
        _check(
            self.drop_after_s >= self.stale_after_s,
            "drop_after_s",
            f"must be >= stale_after_s ({self.stale_after_s}), got {self.drop_after_s}",
        )
        _check(self.max_speed_mps > 0, "max_speed_mps", f"must be > 0, got {self.max_speed_mps}")
        _check(self.max_tracks >= 1, "max_tracks", f"must be >= 1, got {self.max_tracks}")
        _check(self.own_icao is None or 0 < self.own_icao < 2**24, "own_icao", f"must be a 24-bit address, got {self.own_icao}")
        _check(self.position_sigma_m >= 0, "position_sigma_m", f"must be >= 0, got {self.position_sigma_m}")
        _check(self.coast_sigma_growth_mps >= 0, "coast_sigma_growth_mps", f"must be >= 0, got {self.coast_sigma_growth_mps}")


@dataclass(frozen=True, kw_only=True)
class MissionConfig:
    state_file: str = "companion-state.json"  # operator mission + avoidance state, written atomically
    step_timeout_s: float = 1.5  # mission protocol: time to wait for each answer
    max_retries: int = 5  # mission protocol: resends before a transfer fails
    # False: upload and set current without the verification download. Faster, but a mission
    # corrupted or truncated on the way (or changed by another uploader) is flown unnoticed.
    verify_uploads: bool = True
    retry_backoff_s: float = 1.0  # first wait before retrying a failed transfer (doubles each failure)
    retry_backoff_max_s: float = 8.0  # longest wait between retries
    feasibility_window_s: float = 3.0  # an autopilot STATUSTEXT "...rejected..." this soon after an upload fails it

    def __post_init__(self) -> None:
        _check(self.step_timeout_s > 0, "step_timeout_s", f"must be > 0, got {self.step_timeout_s}")
        _check(0 <= self.max_retries <= 100, "max_retries", f"must be 0..100, got {self.max_retries}")
        for name in ("retry_backoff_s", "retry_backoff_max_s", "feasibility_window_s"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), name, f"must be a finite number > 0, got {v}")
        _check(self.retry_backoff_max_s >= self.retry_backoff_s, "retry_backoff_max_s",
               f"must be >= retry_backoff_s ({self.retry_backoff_s}), got {self.retry_backoff_max_s}")


@dataclass(frozen=True, kw_only=True)
class ServiceConfig:
    intake_queue_size: int = 20000  # vehicle messages buffered for the supervisor (oldest dropped beyond)
    intake_batch: int = 200  # messages handled between yields to the event loop under a flood
    home_request_interval_s: float = 2.0  # re-ask HOME_POSITION this often until it comes
    min_wake_spacing_s: float = 0.1  # extra (woken by a new track) decision cycles at most this often
    statustext_min_interval_s: float = 1.0  # routine STATUSTEXT at most this often
    shutdown_restore_timeout_s: float = 20.0  # on SIGINT/SIGTERM, restoring the operator's mission may take this long

    def __post_init__(self) -> None:
        _check(self.intake_queue_size >= 16, "intake_queue_size", f"must be >= 16, got {self.intake_queue_size}")
        _check(self.intake_batch >= 1, "intake_batch", f"must be >= 1, got {self.intake_batch}")
        for name in ("home_request_interval_s", "shutdown_restore_timeout_s"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), name, f"must be a finite number > 0, got {v}")
        for name in ("min_wake_spacing_s", "statustext_min_interval_s"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), name, f"must be a finite number >= 0, got {v}")


@dataclass(frozen=True, kw_only=True)
class LoggingConfig:
    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    events_file: str | None = None  # JSON lines of decisions (also --events)


@dataclass(frozen=True, kw_only=True)
class CompanionConfig:
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)


# --------------------------------------------------------------------------------------------
# Generic typed loader (shared with sim_vehicle's scenario schema)


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is tuple:
        return f"list of {_type_name(get_args(tp)[0])}"
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "mapping"
    return getattr(tp, "__name__", str(tp))


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"must be one of {_type_name(tp)}, got {value!r}", key=key)
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None:
            if type(None) in args:
                return None
            raise ConfigError(f"must be {_type_name(tp)}, got null", key=key)
        arms = [a for a in args if a is not type(None)]
        if len(arms) == 1:
            # Optional[X]: X's own error is the precise one (it may name a nested key).
            return _coerce(arms[0], value, key)
        for a in arms:
            try:
                return _coerce(a, value, key)
            except ConfigError:
                continue
        raise ConfigError(f"must be {_type_name(tp)}, got {value!r}", key=key)
    if origin is tuple:
        (elem, _ellipsis) = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"must be a list, got {value!r}", key=key)
        return tuple(_coerce(elem, v, f"{key}[{i}]") for i, v in enumerate(value))
    if dataclasses.is_dataclass(tp):
        return build_dataclass(tp, value, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"must be true or false, got {value!r}", key=key)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"must be an integer, got {value!r}", key=key)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"must be a number, got {value!r}", key=key)
        try:
            v = float(value)
        except OverflowError:
            raise ConfigError(f"must be a finite number, got {value!r}", key=key) from None
        if not math.isfinite(v):
            raise ConfigError(f"must be a finite number, got {value!r}", key=key)
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"must be a string, got {value!r}", key=key)
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported config type {tp!r} at {key}")  # a schema bug, not user input


def build_dataclass(cls: type, data: Any, key: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping, checking keys and types; errors name ``key``."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"must be a mapping, got {type(data).__name__} {data!r}", key=key or "(top level)")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    aliases: dict[str, str] = getattr(cls, "ALIASES", {})
    written: dict[Any, str] = {}  # field -> the key as the file spells it (errors name that)
    if aliases and any(k in aliases for k in data):
        renamed: dict[Any, Any] = {}
        for k, v in data.items():
            new = aliases.get(k, k) if isinstance(k, str) else k
            if new in renamed:
                raise ConfigError(f"given twice (as {new} and its old name {k})", key=_join(key, str(k)))
            renamed[new] = v
            written[new] = str(k)
        data = renamed
    for k in data:
        if k not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"unknown key (expected one of: {known})", key=_join(key, str(k)))
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _coerce(hints[name], value, _join(key, written.get(name, name)))
    missing = [
        n
        for n, f in fields.items()
        if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError("required key missing", key=_join(key, missing[0]))
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(exc.reason, key=_join(key, exc.key)) from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc), key=key or "(top level)") from None


_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:[.\[][A-Za-z0-9_\]]+)*")


def _join(prefix: str, name: str) -> str:
    """Key path ``a.b[0]``; a key that is not a plain name is shown with ``repr``: ``a['\\n']``."""
    if not name:
        return prefix
    if name.startswith("["):
        return f"{prefix}{name}"
    if not _PLAIN_KEY.fullmatch(name):
        return f"{prefix}[{name!r}]"
    return f"{prefix}.{name}" if prefix else name


def load_yaml_file(path: str | Path) -> Any:
    """Read a YAML file; I/O and syntax errors become :class:`ConfigError` naming the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read file: {exc.strerror or exc}", source=str(p)) from None
    except UnicodeDecodeError:
        raise ConfigError("file is not UTF-8 text", source=str(p)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"invalid YAML: {where}{problem}", source=str(p)) from None


def load_config(path: str | Path | None = None) -> CompanionConfig:
    """Load the companion configuration from ``path`` (None: all defaults)."""
    if path is None:
        return CompanionConfig()
    data = load_yaml_file(path)
    try:
        return build_dataclass(CompanionConfig, data)
    except ConfigError as exc:
        raise ConfigError(exc.reason, source=str(path), key=exc.key) from None


def config_from_dict(data: dict[str, Any], source: str = "<dict>") -> CompanionConfig:
    try:
        return build_dataclass(CompanionConfig, data)
    except ConfigError as exc:
        raise ConfigError(exc.reason, source=source, key=exc.key) from None


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """The dataclass tree as plain YAML-able values (tuples become lists)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    return conv(cfg)


__all__ = [
    "CREWED_EMITTER_TYPES",
    "CompanionConfig",
    "ConfigError",
    "LoggingConfig",
    "MavlinkConfig",
    "MissionConfig",
    "PlannerConfig",
    "RulesOfAirConfig",
    "SafetyConfig",
    "ServiceConfig",
    "TrackingConfig",
    "VehicleConfig",
    "build_dataclass",
    "config_from_dict",
    "config_to_dict",
    "load_config",
    "load_yaml_file",
]
