# Climbing intruder: crosses from the left while climbing at 0.8 m/s from 20 m, passing
# through our altitude (100 m) right where it crosses our track.
# Without avoidance: CPA ~18 m (almost all horizontal) at t ~ 101 s.
name: climbing_intruder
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
  - id: 0x5C1B01
    sensor: adsb
    callsign: CLMB1
    position: {north_m: 2030, east_m: -1500, alt_m: 20}
    velocity: {north_mps: 0, east_mps: 15, up_mps: 0.8}
surveillance:
  position_noise_m: 3.0
  altitude_noise_m: 2.0
  seed: 4
