# Pop-up threat: an intruder that radar first sees at t = 80 s, 400 m to our right and 800 m
# ahead, crossing toward our track at 10 m/s. Without avoidance: CPA ~9 m at t ~ 121 s,
# only 40 s after it appears.
name: popup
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
  - {north_m: 5000, east_m: 0, alt_m: 100}
traffic:
  - id: 42
    sensor: radar
    position: {north_m: 2420, east_m: 400, alt_m: 100}
    velocity: {north_mps: 0, east_mps: -10, up_mps: 0}
    appear_s: 80
surveillance:
  radar_rate_hz: 1.0
  radar_range_m: 5000
  position_noise_m: 3.0
  altitude_noise_m: 3.0
  seed: 7
