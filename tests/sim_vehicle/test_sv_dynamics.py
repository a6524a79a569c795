"""Point-mass dynamics: eqs (1), (7)/(8) of the paper and the rate limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.dynamics import (
    G_MPS2,
    ControlCommand,
    VehicleParams,
    VehicleState,
    rate_of_turn_rad_s,
    step,
    turn_radius_m,
)
from sim_vehicle.scenario import VehicleSpec

DT = 0.02


def _fly(state, cmd, params, seconds):
    states = []
    for _ in range(int(round(seconds / DT))):
        state = step(state, cmd, params, DT)
        states.append(state)
    return state, states


@pytest.mark.parametrize("speed,bank_deg", [(20.0, 30.0), (14.0, 35.0), (28.0, 20.0)])
def test_steady_turn_rate_and_radius_match_eqs_1_and_7(speed, bank_deg):
    params = VehicleParams.from_spec(VehicleSpec(max_bank_deg=40))
    bank = math.radians(bank_deg)
    s0 = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=100, heading_rad=0, speed_mps=speed)
    cmd = ControlCommand(bank_rad=bank, speed_mps=speed)
    s, _ = _fly(s0, cmd, params, 5.0)  # roll in
    assert s.bank_rad == pytest.approx(bank, abs=1e-9)
    h0, t0 = s.heading_rad, s.t_s
    s, traj = _fly(s, cmd, params, 20.0)
    measured_rate = (np.unwrap([h0] + [x.heading_rad for x in traj])[-1] - h0) / (s.t_s - t0)
    expected_rate = G_MPS2 * math.tan(bank) / speed  # eq (1) / (8)
    assert measured_rate == pytest.approx(expected_rate, rel=1e-3)
    # Fit the circle: every point of the steady turn is R from the centre (eq 7).
    pts = np.array([[x.north_m, x.east_m] for x in traj])
    a = np.c_[2 * pts, np.ones(len(pts))]
    b = (pts**2).sum(axis=1)
    cn, ce, c = np.linalg.lstsq(a, b, rcond=None)[0]
    radius = math.sqrt(c + cn**2 + ce**2)
    assert radius == pytest.approx(speed**2 / (G_MPS2 * math.tan(bank)), rel=2e-3)
    assert radius == pytest.approx(turn_radius_m(speed, bank), rel=2e-3)
    assert rate_of_turn_rad_s(speed, bank) == pytest.approx(expected_rate)


def test_heading_convention_north_is_cos_east_is_sin():
    params = VehicleParams.from_spec(VehicleSpec())
    s0 = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=100, heading_rad=math.radians(60), speed_mps=20)
    s, _ = _fly(s0, ControlCommand(speed_mps=20), params, 10.0)
    assert s.north_m == pytest.approx(200 * math.cos(math.radians(60)), abs=1e-6)
    assert s.east_m == pytest.approx(200 * math.sin(math.radians(60)), abs=1e-6)


def test_bank_is_rate_limited_and_clamped():
    params = VehicleParams.from_spec(VehicleSpec(max_bank_deg=35, max_bank_rate_deg_s=45))
    s = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=100, heading_rad=0, speed_mps=20)
    s = step(s, ControlCommand(bank_rad=math.radians(80), speed_mps=20), params, 0.2)
    assert s.bank_rad == pytest.approx(math.radians(9.0))  # 45 deg/s for 0.2 s
    s, _ = _fly(s, ControlCommand(bank_rad=math.radians(80), speed_mps=20), params, 3.0)
    assert s.bank_rad == pytest.approx(math.radians(35))


def test_speed_and_climb_limits():
    params = VehicleParams.from_spec(VehicleSpec(max_accel_mps2=2, max_climb_mps=5, max_descent_mps=4))
    s0 = VehicleState(t_s=0, north_m=0, east_m=0, alt_m=100, heading_rad=0, speed_mps=20)
    s, _ = _fly(s0, ControlCommand(speed_mps=100, climb_mps=50), params, 2.0)
    assert s.speed_mps == pytest.approx(24.0)  # 2 m/s^2
    s, _ = _fly(s, ControlCommand(speed_mps=100, climb_mps=50), params, 20.0)
    assert s.speed_mps == pytest.approx(30.0)  # max speed
    assert s.climb_mps == pytest.approx(5.0)
    s, _ = _fly(s, ControlCommand(speed_mps=0, climb_mps=-50), params, 20.0)
    assert s.speed_mps == pytest.approx(14.0)  # a fixed wing never goes below min speed
    assert s.climb_mps == pytest.approx(-4.0)


def test_multirotor_hovers_and_turns_on_the_spot_at_the_yaw_rate_limit():
    params = VehicleParams.from_spec(VehicleSpec(type="multirotor", min_speed_mps=0, max_yaw_rate_deg_s=60))
    s0 = VehicleState(t_s=0, north_m=5, east_m=5, alt_m=50, heading_rad=0, speed_mps=0)
    s, traj = _fly(s0, ControlCommand(yaw_rate_rad_s=10.0, speed_mps=0), params, 2.0)
    assert (s.north_m, s.east_m) == (5, 5)
    assert s.turn_rate_rad_s == pytest.approx(math.radians(60))
    assert abs(s.bank_rad) < 1e-9  # no speed, no bank
