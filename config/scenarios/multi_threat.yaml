# Multi-threat: a head-on intruder, a crossing intruder from the left and a stationary
# obstacle, CPAs within 26 s of each other. Without avoidance every CPA is under 50 m.
name: multi_threat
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
  - id: 0xA00001
    sensor: adsb
    callsign: HEAD1
    position: {north_m: 4000, east_m: 40, alt_m: 100}
    velocity: {north_mps: -25, east_mps: 0, up_mps: 0}
  - id: 0xA00002
    sensor: adsb
    callsign: XLEFT
    position: {north_m: 2020, east_m: -1500, alt_m: 100}
    velocity: {north_mps: 0, east_mps: 15, up_mps: 0}
  - id: 0xA00003
    sensor: adsb
    callsign: TOWER
    position: {north_m: 2300, east_m: -30, alt_m: 100}
surveillance:
  position_noise_m: 3.0
  altitude_noise_m: 2.0
  dropout_prob: 0.05
  seed: 8
