# Crossing from the right: an intruder flying west crosses our track 40 m ahead of us.
# Without avoidance: CPA ~24 m at t ~ 101 s.
name: crossing_right
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
duration_s: 320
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
  - {north_m: 5000, east_m: 0, alt_m: 100}
traffic:
  - id: 0xC0FFEE
    sensor: adsb
    callsign: XING1
    position: {north_m: 2040, east_m: 1500, alt_m: 100}
    velocity: {north_mps: 0, east_mps: -15, up_mps: 0}
surveillance:
  position_noise_m: 3.0
  altitude_noise_m: 2.0
  seed: 2
