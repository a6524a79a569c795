# Companion preset for PX4 fixed wing (v1.14 or later). Load with:
#   companion --config config/px4plane.yaml --connect URL
# Every key not listed keeps its default (config/companion.yaml). The vehicle limits are read back
# from PX4 1.16's SIH plane (airframe 10041 sihsim_airplane: FW_AIRSPD_MIN 10, FW_AIRSPD_TRIM 15,
# FW_AIRSPD_MAX 20, FW_R_LIM 50, FW_T_CLMB_MAX 5, FW_T_SINK_MAX 5, NAV_ACC_RAD 10). A real
# airframe flies faster: copy its FW_AIRSPD_* and limits into the vehicle keys.
# PX4 refuses a fixed-wing mission without a landing unless MIS_TKO_LAND_REQ is 0 (or the
# operator's mission lands). Autopilot parameters: docs/deployment.md.

mavlink:
  # TELEM2 in Onboard mode (MAV_1_CONFIG TELEM 2, MAV_1_MODE Onboard, SER_TEL2_BAUD 921600).
  # Against PX4 SITL: udpin:0.0.0.0:14540 (PX4's onboard/API link sends there).
  connect: "/dev/serial0,921600"
  system_id: 1                # = MAV_SYS_ID (PX4 SITL instance N boots with N+1)
  component_id: 196           # MAV_COMP_ID_OBSTACLE_AVOIDANCE
  target_system: 1
  heartbeat_timeout_s: 3.0

safety:
  volume: cylinder            # separate horizontal and vertical separation, like NMAC / well clear
  radius_m: 250.0             # a plane turns wide: more than the multicopter's 200 m
  height_m: 50.0              # NMAC 30.5 m plus margin
  horizontal_margin_m: 20.0
  vertical_margin_m: 15.0     # pressure (ADS-B) vs GPS/baro altitude
  lookahead_s: 60.0

vehicle:
  type: fixed_wing
  cruise_speed_mps: 15.0      # FW_AIRSPD_TRIM
  min_speed_mps: 10.0         # FW_AIRSPD_MIN: never plan below it (stall margin)
  max_speed_mps: 20.0         # FW_AIRSPD_MAX
  max_bank_deg: 35.0          # planned turns at 35 deg inside FW_R_LIM 50 deg: room for wind
  max_climb_mps: 4.0          # FW_T_CLMB_MAX 5 m/s, less a margin
  max_descent_mps: 4.0        # FW_T_SINK_MAX 5 m/s, less a margin
  min_alt_m: 40.0
  max_alt_m: 120.0            # set to your authorisation
  acceptance_radius_m: 30.0   # NAV_ACC_RAD 10 m, but the path controller switches a turn radius early

planner:
  strategy: optimal
  cycle_hz: 2.0
  margin_m: 30.0              # path-following error, a few tens of metres in wind
  # moving ADS-B traffic: the shared 25 s trigger (planner.manoeuvre_within_s) is raised to
  #   this vehicle's sideways escape, 300 m at 15 m/s: 21.2 s + 5 s reaction = 26.2 s (docs/planner.md)

tracking:
  stale_after_s: 3.0
  drop_after_s: 10.0
  own_icao: null              # ADSB_ICAO_ID if this aircraft carries a transponder

mission:
  state_file: companion-state.json  # relative to the working directory (a volume in the container)
  step_timeout_s: 1.5         # PX4 times out a transfer after ~5 s; 1.5 s x 5 retries stays inside
  max_retries: 5
  verify_uploads: true        # PX4 uploads are atomic, but the read-back also confirms current=1 took

logging:
  level: INFO
