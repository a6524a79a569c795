"""Point-mass vehicle dynamics (the paper, section III.D), integrated with a fixed time step.

Conventions. Heading is measured clockwise from north (the navigation and MAVLink convention:
``GLOBAL_POSITION_INT.hdg``, ``VFR_HUD.heading``), so the velocity components are

    v_north = v cos(heading),   v_east = v sin(heading).

The paper writes north = v sin(heading), east = v cos(heading); that is the same model with the
heading measured anticlockwise from east (the mathematician's angle). We use the navigation
convention so that headings on the wire need no conversion. Speed is airspeed = ground speed
(no wind is simulated).

Fixed wing: the heading changes only through bank, at the rate of turn of eqs (1) and (8),
``d heading/dt = g tan(bank) / v``, so a steady turn has radius ``v^2 / (g tan(bank))``
(eqs 2 and 7). Bank follows the command at a limited roll rate and is clamped to +-max bank.
Multirotor: the heading follows a commanded yaw rate (limited), so it can turn on the spot;
its reported bank is the coordinated-turn bank for that rate (``atan(v * rate / g)``), capped.
Both: speed moves to its target at a limited acceleration between min and max speed; the climb
rate moves to its target at a limited vertical acceleration and is clamped to the climb and
descent limits.

Integration: one explicit step per ``dt_s`` (the simulator uses 50 Hz); the horizontal position
advances along the chord of the arc (midpoint heading), which is second-order accurate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_vehicle.scenario import VehicleSpec

G_MPS2 = 9.81  # the paper's g


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """Vehicle limits in SI units (radians); build with :meth:`from_spec`."""

    multirotor: bool
    cruise_speed_mps: float
    min_speed_mps: float
    max_speed_mps: float
    max_bank_rad: float
    max_bank_rate_rad_s: float
    max_climb_mps: float
    max_descent_mps: float
    max_accel_mps2: float
    max_vert_accel_mps2: float
    max_yaw_rate_rad_s: float
    acceptance_radius_m: float
    loiter_radius_m: float

    @classmethod
    def from_spec(cls, spec: VehicleSpec) -> "VehicleParams":
        max_bank = math.radians(spec.max_bank_deg)
        multirotor = spec.type == "multirotor"
        min_radius = turn_radius_m(spec.cruise_speed_mps, max_bank)
        loiter = spec.loiter_radius_m if spec.loiter_radius_m is not None else (
            max(30.0, 1.5 * min_radius) if not multirotor else 0.0
        )
        return cls(
            multirotor=multirotor,
            cruise_speed_mps=spec.cruise_speed_mps,
            min_speed_mps=0.0 if multirotor else spec.min_speed_mps,
            max_speed_mps=spec.max_speed_mps,
            max_bank_rad=max_bank,
            max_bank_rate_rad_s=math.radians(spec.max_bank_rate_deg_s),
            max_climb_mps=spec.max_climb_mps,
            max_descent_mps=spec.max_descent_mps,
            max_accel_mps2=spec.max_accel_mps2,
            max_vert_accel_mps2=spec.max_vert_accel_mps2,
            max_yaw_rate_rad_s=math.radians(spec.max_yaw_rate_deg_s),
            acceptance_radius_m=spec.acceptance_radius_m,
            loiter_radius_m=loiter,
        )


@dataclass(frozen=True, kw_only=True)
class VehicleState:
    """Kinematic state at ``t_s``: local position (alt up from the origin), heading clockwise
    from north, speed along the heading, bank (positive right wing down = turning right) and
    climb rate (positive up)."""

    t_s: float
    north_m: float
    east_m: float
    alt_m: float
    heading_rad: float
    speed_mps: float
    bank_rad: float = 0.0
    climb_mps: float = 0.0
    turn_rate_rad_s: float = 0.0

    @property
    def v_north_mps(self) -> float:
        return self.speed_mps * math.cos(self.heading_rad)

    @property
    def v_east_mps(self) -> float:
        return self.speed_mps * math.sin(self.heading_rad)


@dataclass(frozen=True, kw_only=True)
class ControlCommand:
    """What guidance asks of the airframe for the next step.

    ``bank_rad``: commanded bank (fixed wing). ``yaw_rate_rad_s``: commanded heading rate
    (multirotor; a fixed wing ignores it). ``climb_mps``: commanded climb rate (positive up).
    ``speed_mps``: target speed."""

    bank_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    climb_mps: float = 0.0
    speed_mps: float = 0.0


def rate_of_turn_rad_s(speed_mps: float, bank_rad: float) -> float:
    """Eqs (1)/(8): heading rate ``g tan(bank) / v`` (rad/s); 0 at zero speed."""
    if speed_mps <= 0.0:
        return 0.0
    return G_MPS2 * math.tan(bank_rad) / speed_mps


def turn_radius_m(speed_mps: float, bank_rad: float) -> float:
    """Eqs (2)/(7): turn radius ``v^2 / (g tan(bank))`` (metres); inf at zero bank."""
    t = math.tan(abs(bank_rad))
    return math.inf if t == 0.0 else speed_mps * speed_mps / (G_MPS2 * t)


def _approach(value: float, target: float, max_delta: float) -> float:
    if target > value + max_delta:
        return value + max_delta
    if target < value - max_delta:
        return value - max_delta
    return target


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _advance(state: VehicleState, command: ControlCommand, params: VehicleParams,
             dt_s: float) -> tuple[float, float, float, float, float, float, float, float]:
    """One step's new speed, bank, turn rate, heading and climb, and its north, east and up
    increments (metres): :func:`step` and :func:`steady_increments` share it."""
    speed_target = _clamp(command.speed_mps, params.min_speed_mps, params.max_speed_mps)
    speed = _approach(state.speed_mps, speed_target, params.max_accel_mps2 * dt_s)
    v_mid = 0.5 * (state.speed_mps + speed)

    if params.multirotor:
        rate = _approach(
            state.turn_rate_rad_s,
            _clamp(command.yaw_rate_rad_s, -params.max_yaw_rate_rad_s, params.max_yaw_rate_rad_s),
            4.0 * params.max_yaw_rate_rad_s * dt_s,  # yaw acceleration limit: full rate in 0.25 s
        )
        bank = _clamp(math.atan2(v_mid * rate, G_MPS2), -params.max_bank_rad, params.max_bank_rad)
    else:
        bank_cmd = _clamp(command.bank_rad, -params.max_bank_rad, params.max_bank_rad)
        bank = _approach(state.bank_rad, bank_cmd, params.max_bank_rate_rad_s * dt_s)
        rate = rate_of_turn_rad_s(v_mid, 0.5 * (state.bank_rad + bank))

    heading_mid = state.heading_rad + 0.5 * rate * dt_s
    heading = math.remainder(state.heading_rad + rate * dt_s, 2.0 * math.pi) % (2.0 * math.pi)

    climb_target = _clamp(command.climb_mps, -params.max_descent_mps, params.max_climb_mps)
    climb = _approach(state.climb_mps, climb_target, params.max_vert_accel_mps2 * dt_s)
    return (speed, bank, rate, heading, climb, v_mid * math.cos(heading_mid) * dt_s,
            v_mid * math.sin(heading_mid) * dt_s, 0.5 * (state.climb_mps + climb) * dt_s)


def step(state: VehicleState, command: ControlCommand, params: VehicleParams, dt_s: float) -> VehicleState:
    """Advance ``state`` by ``dt_s`` seconds under ``command`` (pure)."""
    speed, bank, rate, heading, climb, d_north, d_east, d_up = _advance(state, command, params, dt_s)
    # Every field is set, so the constructor directly (dataclasses.replace costs a field walk).
    return VehicleState(
        t_s=state.t_s + dt_s,
        north_m=state.north_m + d_north,
        east_m=state.east_m + d_east,
        alt_m=state.alt_m + d_up,
        heading_rad=heading,
        speed_mps=speed,
        bank_rad=bank,
        climb_mps=climb,
        turn_rate_rad_s=rate,
    )


def steady_increments(state: VehicleState, command: ControlCommand, params: VehicleParams,
                      dt_s: float) -> tuple[float, float] | None:
    """The north and east increments (metres) :func:`step` adds under ``command`` when that step
    changes nothing but the horizontal position (speed, bank, turn rate, heading, climb and
    altitude come out bit-identical), else None. Under the same command every later step then
    adds the same increments."""
    speed, bank, rate, heading, climb, d_north, d_east, d_up = _advance(state, command, params, dt_s)
    if (speed == state.speed_mps and bank == state.bank_rad and rate == state.turn_rate_rad_s
            and heading == state.heading_rad and climb == state.climb_mps and state.alt_m + d_up == state.alt_m):
        return d_north, d_east
    return None
