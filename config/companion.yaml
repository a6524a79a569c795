# Companion configuration: every key is optional; the values below are the defaults.
# Unknown keys, wrong types and out-of-range values are errors naming the key.
# Units are in the key names (_m metres, _s seconds, _mps metres/second, _deg degrees).

mavlink:
  connect: "udpout:127.0.0.1:14555"   # udpin:HOST:PORT | udpout:HOST:PORT | tcp:HOST:PORT | /dev/ttyX[,BAUD]
  system_id: 1                # our system id (a companion shares the vehicle's)
  component_id: 196           # MAV_COMP_ID_OBSTACLE_AVOIDANCE
  target_system: 0            # vehicle system id; 0 = the first autopilot heartbeat seen
  target_component: 1         # the autopilot component
  heartbeat_timeout_s: 5.0    # no vehicle heartbeat for this long = link lost (no uploads while blind)
  signing_key_file: null      # MAVLink 2 signing key file (32 raw bytes or 64 hex characters)
  tlog_file: null             # record every MAVLink message in and out to this .tlog
  trusted_traffic_sources: [] # extra system ids allowed to report traffic; [] = the vehicle only

safety:
  radius_m: 150.0             # RS, radius of the safety sphere (cylinder: horizontal radius)
  volume: sphere              # sphere | cylinder
  height_m: 50.0              # cylinder half-height (extends this far above and below)
  lookahead_s: 60.0           # how far ahead conflicts are predicted
  horizontal_margin_m: 0.0    # sensor-error gap added horizontally
  vertical_margin_m: 0.0      # altimetry-error gap added vertically
  advisory_s: 60.0            # time to entry of the volume at or below which: advisory
  corrective_s: 35.0          #   ... corrective
  warning_s: 20.0             #   ... warning
  hysteresis_s: 3.0           # a level drops only when time to entry exceeds its threshold by this
  clear_dwell_s: 3.0          # 'clear' only after this long with no threat (one alert, not many, at the volume's edge)
  crewed_volume:              # a larger well-clear volume against crewed traffic (optimal only; docs/planner.md)
    enabled: false            # true: crewed ADS-B traffic (planner.rules_of_air.crewed_emitter_types) is kept out of this cylinder too
    radius_m: 609.6           # horizontal radius: ASTM F3442 small-UAS well clear, 2000 ft
    height_m: 76.2            # half-height (above and below): 250 ft; the margins above are added to both

vehicle:
  type: fixed_wing            # fixed_wing | multirotor
  cruise_speed_mps: 20.0
  min_speed_mps: 14.0
  max_speed_mps: 30.0
  max_bank_deg: 35.0          # must be below 90
  max_climb_mps: 5.0
  max_descent_mps: 4.0
  min_alt_m: 30.0             # floor for avoidance waypoints, relative to home
  max_alt_m: 400.0            # ceiling for avoidance waypoints, relative to home
  acceptance_radius_m: 30.0   # the autopilot's waypoint acceptance radius

planner:
  strategy: optimal           # optimal (multi-threat) | seed (the paper, single threat) | none
  cycle_hz: 2.0               # decision cycle rate
  lateral_offsets_rs: [1.0, 1.5, 2.0, 3.0, 4.5] # candidate side offsets, multiples of RS (old name lateral_offsets_m still accepted)
  altitude_offsets_extent: [1.0, 1.5, 2.5]      # candidate altitude offsets, multiples of the vertical extent (old name: altitude_offsets_m)
  speed_factors: [0.75, 1.3]  # candidate speed changes, fractions of cruise (clamped to limits)
  side_change_penalty: 0.3    # extra cost for reversing the side already committed to
  clear_margin_s: 5.0         # threats must be behind and diverging this long before restoring
  margin_m: 30.0              # path-following allowance added to RS in planned clearances (and the seed's offset)
  alert_margin_m: 0.0         # optimal manoeuvres only when the route enters RS + sigma_factor*sigma + this
                              #   (a pass between that and margin_m is a traffic advisory, no manoeuvre)
  manoeuvre_within_s: 25.0    # ...and, for moving ADS-B traffic, only once that entry is this close
                              #   (an advisory before; null: the whole look-ahead; radar tracks,
                              #   obstacles and crewed traffic under safety.crewed_volume keep it)
  manoeuvre_reaction_s: 5.0   # ...raised to the time this vehicle needs to be RS + margins beside its track
                              #   (a bank-limited quarter turn, then straight at cruise) plus this:
                              #   15.7 s here, so 25 s stands; a 5 m/s quad needs 52 s (docs/planner.md)
  alert_coast_cap_s: 1.0      # ...counting a moving ADS-B track's uncertainty growth since its last report
                              #   for at most this long (the report interval: a missed report alone starts
                              #   no manoeuvre) until it goes stale; plans keep all of it. null: no cap
  keep_margin_m: 15.0         # optimal keeps an active plan while it stays out of RS + sigma_factor*sigma + this
                              #   (0: the alert volume); new plans still clear margin_m (+ commit margins)
  sigma_factor: 2.0           # the safety volume is inflated by this many track 1-sigma uncertainties
  commit_extra_m: 20.0        # a new plan must clear a volume inflated this much more (margin hysteresis)...
  commit_growth_mps: 1.0      # ...plus this much per second of prediction (track velocity error)
  commit_guard_fraction: 0.25 # ...and stay clear this fraction of the look-ahead beyond it
  max_side_tracks: 8          # pass sides are remembered against at most this many most imminent threats
  gap_search_half_width_m: 1500.0 # no fixed candidate resolves the threats: search the predicted free space this far either side of the route (0: off; docs/planner.md)
  gap_search_climb: true         # nothing else clear: also search paths that change height on the way, under one obstacle and over the next (docs/planner.md)
  escape_turns_deg: [45.0, 90.0, 135.0] # nothing that follows the route is clear of a moving threat: also try turning this far from the course, either side ([]: off)
  escape_hold_s: [10.0, 20.0, 30.0]     # ...holding the escape heading this long before rejoining
  rules_of_air:               # give way to crewed traffic as a pilot expects (optimal only; docs/planner.md)
    enabled: true             # false: every intruder alike (on by default since 2026-12-24, docs/planner.md)
    crewed_emitter_types: [1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12] # ADSB_EMITTER_TYPE values with a crew (LIGHT ... ULTRA_LIGHT; not UAV 14, obstacles 19)
    unknown_is_crewed: false  # true: ADS-B traffic with no type (NO_INFO 0, unassigned 8/13/16) counts as crewed; radar never does
    head_on_within_deg: 30.0  # tracks within this of opposite, the intruder ahead: head-on (we turn right)
    overtaking_within_deg: 70.0 # from behind within this of the slower one's tail: overtaking (we pass it on its right)
    level_band_m: 30.0        # crewed traffic within this height of us is at our level (climbing or descending away crosses nothing)

tracking:
  stale_after_s: 3.0          # no report for this long: coast (dead-reckon)
  drop_after_s: 10.0          # no report for this long: drop the track
  max_speed_mps: 350.0        # plausibility ceiling on traffic speed
  max_tracks: 20000           # memory bound; the oldest tracks are evicted beyond it
  own_icao: null              # our own ADS-B ICAO address (ignored as traffic)
  position_sigma_m: 10.0      # report position uncertainty, 1-sigma
  coast_sigma_growth_mps: 5.0 # uncertainty growth while coasting
  max_range_m: 1000000.0      # plausibility: reports farther than this from home are rejected
  max_abs_alt_m: 100000.0     # plausibility: |altitude| beyond this is rejected
  jump_gate_m: 100.0          # base gate on a report's distance from the dead-reckoned track
  max_accel_mps2: 15.0        # manoeuvre allowance added to the jump gate (0.5 a dt^2)
  radar_alpha: 0.5            # alpha-beta gain when velocity is estimated from positions
  adsb_position_gain: 0.2     # ADS-B position filter gain with the reported velocity (1: each report as it
                              #   stands, no filter; see docs/tracking_fastsim.md)
  adsb_noise_prior_reports: 10.0 # the manoeuvre trigger judges a filtered ADS-B track by the uncertainty its
                              #   filter measures (position_sigma_m worth this many reports of prior); plans
                              #   keep position_sigma_m. null: position_sigma_m for the trigger too
  adsb_sigma_floor_m: 4.0     # ...never below this: an error all of a track's reports share (its own GNSS
                              #   error; NACp 10 is EPU < 10 m at 95 %) leaves no trace in the innovations
  stationary_speed_mps: 0.5   # slower than this (after 3 updates): observed static obstacle
  stationary_window_s: 20.0   # a radar track's positions of the last 20 s (20 at most) test it stationary; 0: off
  own_echo_distance_m: 50.0   # an ADS-B track this close to us...
  own_echo_speed_mps: 5.0     # ...and moving with us within this is our own echo
  future_tolerance_s: 1.0     # reports stamped further than this ahead of now are rejected
  jump_reinit_count: 3        # consecutive jump rejections before a track is re-initialised (and flagged suspect)
  velocity_check_mps: 10.0    # ADS-B velocity vs its own position change: allowed mismatch (plus 4.3 sigma / dt)
  duplicate_window_s: 0.5     # the same ICAO at the same position within this long is one report seen twice
  duplicate_distance_m: 1.0   # ...where "the same position" means within this distance

mission:
  state_file: companion-state.json  # operator mission + avoidance state (atomic write + rename)
  step_timeout_s: 1.5         # mission protocol: wait per step
  max_retries: 5              # mission protocol: resends before a transfer fails
  # Download back after each upload and compare before trusting it. false: upload and set current
  # without verifying: faster, but a mission corrupted or truncated on the way, or overwritten by
  # another uploader, is flown unnoticed.
  verify_uploads: true
  retry_backoff_s: 1.0        # first wait before retrying a failed transfer (doubles each failure)
  retry_backoff_max_s: 8.0    # longest wait between retries
  feasibility_window_s: 3.0   # an autopilot STATUSTEXT containing "rejected" this soon after an upload fails it (PX4)

service:
  intake_queue_size: 20000    # vehicle messages buffered for the supervisor (oldest dropped beyond)
  intake_batch: 200           # messages handled between yields to the event loop under a flood
  home_request_interval_s: 2.0  # re-ask HOME_POSITION this often until it comes
  min_wake_spacing_s: 0.1     # extra decision cycles (woken by a new track) at most this often
  statustext_min_interval_s: 1.0  # routine STATUSTEXT at most this often (alerts are not limited)
  shutdown_restore_timeout_s: 20.0  # on SIGINT/SIGTERM, restoring the operator's mission may take this long

logging:
  level: INFO                 # DEBUG | INFO | WARNING | ERROR
  events_file: null           # JSON lines of decisions (same as --events)
