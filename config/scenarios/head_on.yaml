# Head-on: an intruder flying the reciprocal of our track, 30 m to the side.
# Without avoidance: CPA ~30 m at t ~ 66.7 s (closing speed 60 m/s).
name: head_on
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
duration_s: 300
vehicle:
  type: fixed_wing
  cruise_speed_mps: 20
  min_speed_mps: 14
  max_speed_mps: 30
  max_bank_deg: 35
  max_climb_mps: 5
  max_descent_mps: 4
  start: {north_m: 0, east_m: 0, alt_m: 100, heading_deg: 0}
mission:
  - {north_m: 0, east_m: 0, alt_m: 100}
  - {north_m: 4000, east_m: 0, alt_m: 100}
traffic:
  - id: 0xA1B2C3
    sensor: adsb
    callsign: INTR1
    position: {north_m: 4000, east_m: 30, alt_m: 100}
    velocity: {north_mps: -40, east_mps: 0, up_mps: 0}
surveillance:
  adsb_rate_hz: 1.0
  position_noise_m: 3.0
  altitude_noise_m: 2.0
  dropout_prob: 0.05
  seed: 1
