# A field of 14 stationary obstacles seen by radar (3 km range) around the route:
# four on or near the track (CPA 0-60 m), the rest 200-600 m off it, constraining the detours.
name: obstacle_field
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
duration_s: 330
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
  - {north_m: 5500, east_m: 0, alt_m: 100}
traffic:
  - {id: 1, sensor: radar, position: {north_m: 1500, east_m: 10, alt_m: 100}}
  - {id: 2, sensor: radar, position: {north_m: 1800, east_m: -250, alt_m: 100}}
  - {id: 3, sensor: radar, position: {north_m: 2000, east_m: 300, alt_m: 100}}
  - {id: 4, sensor: radar, position: {north_m: 2300, east_m: -40, alt_m: 90}}
  - {id: 5, sensor: radar, position: {north_m: 2500, east_m: 220, alt_m: 110}}
  - {id: 6, sensor: radar, position: {north_m: 2700, east_m: -400, alt_m: 100}}
  - {id: 7, sensor: radar, position: {north_m: 3000, east_m: 60, alt_m: 100}}
  - {id: 8, sensor: radar, position: {north_m: 3200, east_m: -220, alt_m: 100}}
  - {id: 9, sensor: radar, position: {north_m: 3300, east_m: 450, alt_m: 100}}
  - {id: 10, sensor: radar, position: {north_m: 3600, east_m: -600, alt_m: 100}}
  - {id: 11, sensor: radar, position: {north_m: 3900, east_m: 0, alt_m: 120}}
  - {id: 12, sensor: radar, position: {north_m: 4100, east_m: 250, alt_m: 100}}
  - {id: 13, sensor: radar, position: {north_m: 4300, east_m: -300, alt_m: 100}}
  - {id: 14, sensor: radar, position: {north_m: 4700, east_m: 600, alt_m: 100}}
surveillance:
  radar_rate_hz: 1.0
  radar_range_m: 3000
  position_noise_m: 3.0
  altitude_noise_m: 3.0
  dropout_prob: 0.05
  seed: 6
