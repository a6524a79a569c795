# Demo: a mixed encounter set on a two-leg route (3 km north, then 2.5 km east), about 4.5
# minutes at 20 m/s. In order: a head-on intruder on leg 1 (ADS-B), a pop-up threat that
# radar first sees at t = 100 s, a crossing intruder from the right on leg 2 (ADS-B), and a
# cluster of four stationary obstacles on leg 2 (radar). Every one of them comes well inside
# the 150 m safety radius if nobody avoids (see docs/sim_vehicle.md for the measured CPAs).
name: demo
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
duration_s: 420  # a time limit, not a target: the avoided route takes 310-335 s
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
  - {north_m: 3000, east_m: 0, alt_m: 100}
  - {north_m: 3000, east_m: 2500, alt_m: 100}
traffic:
  - id: 0xD00001          # head-on on leg 1
    sensor: adsb
    callsign: HEAD1
    position: {north_m: 3200, east_m: 30, alt_m: 100}
    velocity: {north_mps: -25, east_mps: 0, up_mps: 0}
  - id: 77                # pop-up, seen by radar from t = 100 s
    sensor: radar
    position: {north_m: 2710, east_m: -350, alt_m: 100}
    velocity: {north_mps: 0, east_mps: 10, up_mps: 0}
    appear_s: 100
  - id: 0xD00002          # crossing from the right on leg 2 (flying north)
    sensor: adsb
    callsign: XING2
    position: {north_m: 880, east_m: 1220, alt_m: 100}
    velocity: {north_mps: 10, east_mps: 0, up_mps: 0}
  - {id: 101, sensor: radar, position: {north_m: 3010, east_m: 1850, alt_m: 100}}   # obstacle cluster
  - {id: 102, sensor: radar, position: {north_m: 2950, east_m: 1920, alt_m: 100}}
  - {id: 103, sensor: radar, position: {north_m: 3060, east_m: 1970, alt_m: 100}}
  - {id: 104, sensor: radar, position: {north_m: 2990, east_m: 2060, alt_m: 100}}
surveillance:
  adsb_rate_hz: 1.0
  radar_rate_hz: 1.0
  radar_range_m: 3000
  position_noise_m: 3.0
  altitude_noise_m: 2.0
  dropout_prob: 0.02
  seed: 11
