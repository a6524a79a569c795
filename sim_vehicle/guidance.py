"""Pure guidance: follow a straight leg between two waypoints, or hold/loiter about a point.

Leg following is the paper's "adjust heading hold and bank angle command based on cross track
error feedback": the commanded course is the leg's track angle minus a cross-track correction,

    course_cmd = track - chi_inf * (2/pi) * atan(e / L)

(``e`` the signed cross-track error, positive right of the track, ``L`` a length scale tied to
the turn radius, ``chi_inf`` = 60 deg the intercept angle far from the track: a vector-field
path follower). The track-angle error ``course_cmd - heading`` sets a turn-rate demand
``rate = error / tau``, which becomes a bank command through eq (1) inverted,
``bank = atan(v * rate / g)`` (a fixed wing; the dynamics clamp it to max bank) or a yaw-rate
command (a multirotor). Altitude: climb-rate demand proportional to the altitude error.

Sequencing: a waypoint is reached when the vehicle is within the acceptance radius
(horizontally), or when it has passed the end of the leg (along-track distance beyond the leg
length: ArduPlane's "passed waypoint" rule, which stops a vehicle that overshoots a tight
corner from circling back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from sim_vehicle.dynamics import G_MPS2, ControlCommand, VehicleParams, VehicleState, turn_radius_m

CHI_INF_RAD = math.radians(60.0)  # intercept angle far from the track
HEADING_TAU_S = 2.0  # heading-error time constant
ALT_GAIN_PER_S = 0.5  # climb rate demand per metre of altitude error


@dataclass(frozen=True, kw_only=True)
class Leg:
    """A straight leg from ``(from_north_m, from_east_m)`` to the target waypoint."""

    from_north_m: float
    from_east_m: float
    to_north_m: float
    to_east_m: float
    alt_m: float
    speed_mps: float

    # cached: a leg is frozen, and the sim asks for these several times per 50 Hz step
    @cached_property
    def length_m(self) -> float:
        return math.hypot(self.to_north_m - self.from_north_m, self.to_east_m - self.from_east_m)

    @cached_property
    def track_rad(self) -> float:
        return math.atan2(self.to_east_m - self.from_east_m, self.to_north_m - self.from_north_m)


@dataclass(frozen=True, kw_only=True)
class LegProgress:
    """Where the vehicle is relative to a leg: signed cross-track error (m, positive = right of
    the track), along-track distance from the leg start (m) and the horizontal distance to the
    target waypoint (m)."""

    cross_track_m: float
    along_track_m: float
    distance_to_go_m: float


def leg_offsets(leg: Leg, north_m: Any, east_m: Any) -> tuple[Any, Any]:
    """Signed cross-track and along-track offsets (m) of positions from a leg of non-zero
    length: floats, or arrays of positions, with the same operations either way (so an array's
    figures are those :func:`leg_progress` gives each position)."""
    length = leg.length_m
    pn = north_m - leg.from_north_m
    pe = east_m - leg.from_east_m
    un = (leg.to_north_m - leg.from_north_m) / length
    ue = (leg.to_east_m - leg.from_east_m) / length
    return -ue * pn + un * pe, un * pn + ue * pe


def leg_progress(state: VehicleState, leg: Leg) -> LegProgress:
    to_go = math.hypot(leg.to_north_m - state.north_m, leg.to_east_m - state.east_m)
    if leg.length_m < 1e-6:
        return LegProgress(cross_track_m=0.0, along_track_m=0.0, distance_to_go_m=to_go)
    cross, along = leg_offsets(leg, state.north_m, state.east_m)
    return LegProgress(cross_track_m=cross, along_track_m=along, distance_to_go_m=to_go)


def leg_reached(state: VehicleState, leg: Leg, acceptance_radius_m: float, progress: LegProgress | None = None) -> bool:
    """True when the leg's target counts as reached (acceptance radius or passed the end).
    ``progress``: ``leg_progress(state, leg)`` if the caller has it."""
    p = leg_progress(state, leg) if progress is None else progress
    return p.distance_to_go_m <= acceptance_radius_m or p.along_track_m >= leg.length_m


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def _length_scale_m(params: VehicleParams, speed_mps: float) -> float:
    if params.multirotor:
        return max(10.0, 2.0 * speed_mps)
    return max(30.0, turn_radius_m(max(speed_mps, 1.0), params.max_bank_rad))


def _course_command(
    state: VehicleState, course_cmd_rad: float, speed_mps: float, alt_m: float, params: VehicleParams,
    feedforward_rate_rad_s: float = 0.0,
) -> ControlCommand:
    heading_err = _wrap(course_cmd_rad - state.heading_rad)
    rate = feedforward_rate_rad_s + heading_err / HEADING_TAU_S
    climb = ALT_GAIN_PER_S * (alt_m - state.alt_m)
    if params.multirotor:
        # A multirotor slows down to turn sharply (it can turn on the spot), like a copter's
        # WP navigation with a low cornering speed.
        speed = speed_mps * max(0.0, math.cos(heading_err)) if abs(heading_err) > math.radians(30) else speed_mps
        return ControlCommand(yaw_rate_rad_s=rate, climb_mps=climb, speed_mps=speed)
    v = max(state.speed_mps, 1.0)
    bank = math.atan(v * rate / G_MPS2)
    return ControlCommand(bank_rad=bank, climb_mps=climb, speed_mps=speed_mps)


def follow_leg(state: VehicleState, leg: Leg, params: VehicleParams, *, stop_at_end: bool = False,
               progress: LegProgress | None = None) -> ControlCommand:
    """Control command to track ``leg`` (pure). ``stop_at_end`` makes a multirotor decelerate to
    a hover at the target (its last waypoint). ``progress``: ``leg_progress(state, leg)`` if the
    caller has it."""
    p = leg_progress(state, leg) if progress is None else progress
    if leg.length_m < 1e-6:
        course = math.atan2(leg.to_east_m - state.east_m, leg.to_north_m - state.north_m)
    else:
        scale = _length_scale_m(params, leg.speed_mps)
        course = leg.track_rad - CHI_INF_RAD * (2.0 / math.pi) * math.atan(p.cross_track_m / scale)
    speed = leg.speed_mps
    if params.multirotor and stop_at_end:
        speed = min(speed, math.sqrt(2.0 * params.max_accel_mps2 * 0.8 * p.distance_to_go_m))
    return _course_command(state, course, speed, leg.alt_m, params)


def hold_position(
    state: VehicleState, *, north_m: float, east_m: float, alt_m: float, speed_mps: float,
    radius_m: float, params: VehicleParams,
) -> ControlCommand:
    """Loiter about a point (pure). A fixed wing circles clockwise at ``radius_m`` (ArduPilot's
    default loiter direction), with the steady-turn rate ``v / r`` as feed-forward; a multirotor
    flies to the point and hovers there."""
    dn = state.north_m - north_m
    de = state.east_m - east_m
    d = math.hypot(dn, de)
    if params.multirotor:
        if d < 0.5:
            return ControlCommand(yaw_rate_rad_s=0.0, climb_mps=ALT_GAIN_PER_S * (alt_m - state.alt_m), speed_mps=0.0)
        course = math.atan2(-de, -dn)
        speed = min(speed_mps, math.sqrt(2.0 * params.max_accel_mps2 * 0.8 * d))
        return _course_command(state, course, speed, alt_m, params)
    r = max(radius_m, 1.0)
    phi = math.atan2(de, dn)
    course = phi + math.pi / 2.0 + math.atan((d - r) / (0.5 * r))
    ff = state.speed_mps / r if d > 0.5 * r else 0.0
    return _course_command(state, course, speed_mps, alt_m, params, feedforward_rate_rad_s=ff)
