# Companion preset for ArduCopter (multirotor), 4.3 or later. Load with:
#   companion --config config/arducopter.yaml --connect URL
# Every key not listed keeps its default (config/companion.yaml). The vehicle limits below are
# ArduCopter's stock values: if you changed the parameter named in a comment, change the key too.
# Autopilot parameters to set first (AVD_*, ADSB_*, SRn_*/MAVn_*): docs/deployment.md.

mavlink:
  # A companion computer wired to TELEM2 (SERIAL2_PROTOCOL 2, SERIAL2_BAUD 921). Over a network
  # or mavlink-router use udpin:0.0.0.0:14550; against SITL tcp:127.0.0.1:5760 (see the docs).
  connect: "/dev/serial0,921600"
  system_id: 1                # = the vehicle's SYSID_THISMAV: a companion shares its vehicle's id
  component_id: 196           # MAV_COMP_ID_OBSTACLE_AVOIDANCE: not 1 (MAVSDK/QGC take 1 for the autopilot)
  target_system: 1            # accept only this autopilot; 0 would take the first one heard
  heartbeat_timeout_s: 3.0    # ArduPilot heartbeats at 1 Hz; 3 missed = blind, no uploads while blind

safety:
  # A cylinder, not a sphere: a multirotor's climb rate is small, so treating vertical and
  # horizontal separation separately (like NMAC, 500 ft x 100 ft) avoids needless lateral moves.
  volume: cylinder
  radius_m: 200.0             # NMAC 152.4 m plus margin
  height_m: 50.0              # half-height; NMAC 30.5 m plus margin
  horizontal_margin_m: 20.0   # GPS + ADS-B position error (NACp 8 is < 93 m 95%: most traffic is far better)
  vertical_margin_m: 15.0     # ADS-B reports pressure altitude, the vehicle GPS/baro: they differ
  lookahead_s: 60.0           # a 10 m/s copter needs the time: it cannot outrun anything

vehicle:
  type: multirotor
  cruise_speed_mps: 10.0      # WPNAV_SPEED 1000 cm/s
  min_speed_mps: 0.0          # a multirotor can stop; "slower" may mean hovering
  max_speed_mps: 15.0         # keep below what the frame and battery sustain (WPNAV_SPEED can be raised this far)
  max_bank_deg: 30.0          # ANGLE_MAX 3000 cdeg
  max_climb_mps: 2.5          # WPNAV_SPEED_UP 250 cm/s
  max_descent_mps: 1.5        # WPNAV_SPEED_DN 150 cm/s
  min_alt_m: 20.0             # avoidance waypoints never lower than this above home (trees, masts)
  max_alt_m: 120.0            # 400 ft: the usual open-category ceiling; set to your authorisation
  acceptance_radius_m: 2.0    # WPNAV_RADIUS 200 cm

planner:
  strategy: optimal
  cycle_hz: 2.0
  margin_m: 15.0              # path-following allowance: a copter tracks its line within a few metres
  # moving ADS-B traffic: the shared 25 s trigger (planner.manoeuvre_within_s) is raised to
  #   this vehicle's sideways escape, 235 m at 10 m/s: 24.5 s + 5 s reaction = 29.5 s (docs/planner.md)

tracking:
  stale_after_s: 3.0
  drop_after_s: 10.0
  own_icao: null              # set to ADSB_ICAO_ID if this vehicle carries a transponder (our own echo)

mission:
  state_file: companion-state.json  # relative to the working directory (/var/lib/companion in the container, a volume)
  step_timeout_s: 1.5         # MAVLink guide value; ArduPilot re-requests after ~1 s itself
  max_retries: 5
  verify_uploads: true        # ArduPilot uploads are not atomic: always read the mission back

logging:
  level: INFO
