# A single stationary obstacle (e.g. a mast or a tethered balloon announced over ADS-B as
# ADSB_EMITTER_TYPE_POINT_OBSTACLE) 15 m beside the route. Without avoidance: CPA ~15 m at t ~ 100 s.
name: stationary_obstacle
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
duration_s: 260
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
  - id: 0x0B0001
    sensor: adsb
    callsign: MAST1
    position: {north_m: 2000, east_m: 15, alt_m: 100}
surveillance:
  position_noise_m: 2.0
  seed: 5
