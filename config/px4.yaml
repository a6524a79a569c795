# Companion preset for PX4 multicopters (v1.14 or later). Load with:
#   companion --config config/px4.yaml --connect URL
# Every key not listed keeps its default (config/companion.yaml). The vehicle limits are PX4's
# stock multicopter values, read back from PX4 1.16's SIH quad (airframe 10040 sihsim_quadx):
# copy your MPC_* parameters if you changed them. A PX4 fixed wing: config/px4plane.yaml.
# Autopilot parameters: docs/deployment.md.

mavlink:
  # TELEM2 in Onboard mode (MAV_1_CONFIG TELEM 2, MAV_1_MODE Onboard, SER_TEL2_BAUD 921600).
  # Against PX4 SITL: udpin:0.0.0.0:14540 (PX4's onboard/API link sends there).
  connect: "/dev/serial0,921600"
  system_id: 1                # = MAV_SYS_ID (PX4 SITL instance N boots with N+1)
  component_id: 196           # MAV_COMP_ID_OBSTACLE_AVOIDANCE
  target_system: 1
  heartbeat_timeout_s: 3.0

safety:
  volume: cylinder
  radius_m: 200.0             # NMAC 152.4 m plus margin
  height_m: 50.0              # NMAC 30.5 m plus margin
  horizontal_margin_m: 20.0
  vertical_margin_m: 15.0
  lookahead_s: 60.0

vehicle:
  type: multirotor
  cruise_speed_mps: 5.0       # MPC_XY_CRUISE
  min_speed_mps: 0.0
  max_speed_mps: 12.0         # MPC_XY_VEL_MAX
  max_bank_deg: 35.0          # MPC_TILTMAX_AIR 45 deg, less a margin
  max_climb_mps: 3.0          # MPC_Z_VEL_MAX_UP
  max_descent_mps: 1.5        # MPC_Z_VEL_MAX_DN 1.5 in 1.16 (1.0 in some releases: check yours)
  min_alt_m: 20.0
  max_alt_m: 120.0
  acceptance_radius_m: 2.0    # NAV_ACC_RAD for multicopter missions

planner:
  strategy: optimal
  cycle_hz: 2.0
  margin_m: 15.0
  # moving ADS-B traffic: the shared 25 s trigger (planner.manoeuvre_within_s) is raised to
  #   this vehicle's sideways escape, 235 m at 5 m/s: 47.4 s + 5 s reaction = 52.4 s (docs/planner.md)

tracking:
  stale_after_s: 3.0
  drop_after_s: 10.0
  own_icao: null              # ADSB_ICAO_ID if this vehicle has a transponder

mission:
  state_file: companion-state.json  # relative to the working directory (a volume in the container)
  step_timeout_s: 1.5         # PX4 times out a transfer after ~5 s; 1.5 s x 5 retries stays inside
  max_retries: 5
  verify_uploads: true        # PX4 uploads are atomic, but the read-back also confirms current=1 took

logging:
  level: INFO
