# Companion preset for ArduPlane (fixed wing), 4.3 or later. Load with:
#   companion --config config/arduplane.yaml --connect URL
# Every key not listed keeps its default (config/companion.yaml). The vehicle limits are those of
# ArduPlane 4.7's stock SITL plane (its plane.parm: AIRSPEED_CRUISE 22, AIRSPEED_MIN 10,
# AIRSPEED_MAX 30, ROLL_LIMIT_DEG 65, WP_RADIUS 50; it flies 22-24 m/s over the ground).
# Speeds must match YOUR airframe: copy AIRSPEED_MIN / AIRSPEED_CRUISE / AIRSPEED_MAX
# (ARSPD_FBW_MIN, TRIM_ARSPD_CM, ARSPD_FBW_MAX before 4.5) into the vehicle keys.
# Autopilot parameters: docs/deployment.md.

mavlink:
  # TELEM2 (SERIAL2_PROTOCOL 2, SERIAL2_BAUD 921); udpin:0.0.0.0:14550 over a network;
  # tcp:127.0.0.1:5760 against SITL.
  connect: "/dev/serial0,921600"
  system_id: 1                # = SYSID_THISMAV
  component_id: 196           # MAV_COMP_ID_OBSTACLE_AVOIDANCE
  target_system: 1
  heartbeat_timeout_s: 3.0

safety:
  volume: cylinder            # separate horizontal and vertical separation, like NMAC / well clear
  radius_m: 250.0             # a plane turns wide and closes fast: more than the copter's 200 m
  height_m: 50.0
  horizontal_margin_m: 20.0
  vertical_margin_m: 15.0     # pressure (ADS-B) vs GPS/baro altitude
  lookahead_s: 60.0

vehicle:
  type: fixed_wing
  cruise_speed_mps: 22.0      # AIRSPEED_CRUISE (ArduPlane's default: 22 m/s)
  min_speed_mps: 10.0         # AIRSPEED_MIN: never plan below it (stall margin)
  max_speed_mps: 30.0         # AIRSPEED_MAX
  max_bank_deg: 35.0          # planned turns at 35 deg, well inside ROLL_LIMIT_DEG (65 in SITL, 45 stock): room for wind
  max_climb_mps: 4.0          # TECS_CLMB_MAX 5 m/s, less a margin
  max_descent_mps: 4.0        # TECS_SINK_MAX 5 m/s, less a margin
  min_alt_m: 40.0
  max_alt_m: 120.0            # set to your authorisation
  acceptance_radius_m: 50.0   # WP_RADIUS 50 (SITL's value; stock 90 m cuts avoidance legs short: set 50)

planner:
  strategy: optimal
  cycle_hz: 2.0
  margin_m: 30.0              # L1/TECS path-following error, a few tens of metres in wind
  # moving ADS-B traffic: the shared 25 s trigger (planner.manoeuvre_within_s) stands: this
  #   vehicle's sideways escape, 300 m at 22 m/s, is 15.5 s + 5 s reaction (docs/planner.md)

tracking:
  stale_after_s: 3.0
  drop_after_s: 10.0
  own_icao: null              # ADSB_ICAO_ID if this aircraft carries a transponder

mission:
  state_file: companion-state.json  # relative to the working directory (a volume in the container)
  step_timeout_s: 1.5
  max_retries: 5
  verify_uploads: true        # non-atomic uploads: always read back

logging:
  level: INFO
