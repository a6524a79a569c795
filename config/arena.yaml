# The Table 1 arena (bench/table1.py): fixed once for every strategy, never tuned per strategy.
# Units in the key names. See docs/evaluation.md for how obstacles are placed and fly.
name: table1_arena
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
vehicle:                      # the airframe the sim flies and the planner plans with
  type: fixed_wing
  cruise_speed_mps: 20
  min_speed_mps: 14
  max_speed_mps: 30
  max_bank_deg: 35
  max_climb_mps: 5
  max_descent_mps: 4
route:                        # flown in order from the first point (the start), altitude above the origin
  - {north_m: 0, east_m: 0, alt_m: 100}
  - {north_m: 5000, east_m: 0, alt_m: 100}
safety_radius_m: 150          # RS (sphere), for the planner and for success (true separation >= RS)
min_alt_m: 30                 # avoidance altitude floor
max_alt_m: 200                # avoidance altitude ceiling (a low-level corridor: no climbing over everything)
time_limit_factor: 2.0        # success needs the mission completed within this times the nominal time
stationary:
  corridor_half_width_m: 1000 # uniform in a band this wide either side of the route ...
  keep_out_m: 300             # ... none within this of the start or the last waypoint (2 RS)
  alt_min_m: 50               # uniform altitude band of the obstacles
  alt_max_m: 150
  sensor: radar               # radar | adsb (adsb: point obstacles, emitter type 19)
moving:
  speed_min_mps: 15           # horizontal speed, uniform
  speed_max_mps: 40
  crossing_angle_min_deg: 30  # angle between the intruder's course and the route, uniform, either side
  crossing_angle_max_deg: 150
  alt_spread_m: 30            # crossing altitude uniform within +- this of the route altitude, level flight
  crossing_time_min_frac: 0.1 # crosses the route at a uniform fraction of the nominal flight time ...
  crossing_time_max_frac: 0.9 # ... at the point the vehicle would be then (a collision course unless it avoids)
  crossing_offset_m: 300      # ... shifted along the route by U[-this, +this] (not every one is dead on)
  sensor: adsb
surveillance:                 # ideal, as in the paper (1 Hz reports, no noise)
  adsb_rate_hz: 1.0
  radar_rate_hz: 1.0
  radar_range_m: 3000
  position_noise_m: 0         # report noise, 1-sigma per horizontal axis (bench.table1 --noise-m overrides both)
  altitude_noise_m: 0
