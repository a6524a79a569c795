# Overtaking: a faster intruder (35 m/s) comes up from behind on our track, 20 m to the side.
# Without avoidance: CPA ~20 m at t ~ 100 s (closing speed 15 m/s).
name: overtaking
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
  - id: 0x0FA57E
    sensor: adsb
    callsign: FAST1
    position: {north_m: -1500, east_m: 20, alt_m: 100}
    velocity: {north_mps: 35, east_mps: 0, up_mps: 0}
surveillance:
  position_noise_m: 3.0
  altitude_noise_m: 2.0
  seed: 3
