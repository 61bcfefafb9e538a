# Controller safety settings.
/fts/controller:
  ros__parameters:
    geofence:
      min_m: [-5.0, -5.0, 0.0]     # goals outside this box (world, m) are rejected
      max_m: [5.0, 5.0, 4.0]
    stale_timeout_s: 0.05          # no state for this long: failsafe
    # /fts/cmd subscribers that only watch (the controller waits for one that applies it)
    cmd_monitors: ['/fts/recorder_data', '/rosbag2_recorder', '/foxglove_bridge']
    swing_timeout_s: 0.25          # swing older than this is taken as zero
    failsafe:
      descent_fraction: 0.05       # failsafe thrust = (1 - this) x last hover thrust
      imu_timeout_s: 0.1
    cmd_release:
      percentile: 95.0             # commands leave at stamp + this percentile of readiness (0: at once)
      max_hold_s: 0.0015           # longest a computed command is held
    # Flight phases (docs/flight.md): every key may be left out, the values below are the
    # defaults (fts_aerial/core/flight.py FLIGHT_DEFAULTS); fts-bringup enables them for a
    # scenario with a sortie (params/ground_sortie.yaml).
    flight:
      enabled: false               # true: idle on the ground, takeoff/land/abort services
      takeoff_height_m: 1.5        # above the floor; fts-flight takeoff --height overrides
      climb_speed_m_s: 0.3
      lift_speed_m_s: 0.1          # the slow climb while the cable comes taut
      descent_speed_m_s: 0.2
      horizontal_speed_m_s: 0.2
      slack_hover_height_m: 0.3    # above the floor, < l: the move over the payload
      taut_tolerance_m: 0.02       # taut: measured length >= l - this
      payload_floor_tolerance_m: 0.02   # on the floor: payload z <= floor + this
      landing_offset_m: 0.3        # touchdown this far from the payload (< l)
      floor_z_m: 0.0
      vehicle_rest_height_m: 0.1   # the landed vehicle's CoM above the floor
      position_tolerance_m: 0.05   # a setpoint is reached within this
      touchdown_tolerance_m: 0.02  # thrust cut below rest height + this
      condition_timeout_s: 20.0    # a step not done this long after its setpoint stopped: abort
      abort_descent_speed_m_s: 0.3
      state_timeout_s: 0.25        # takeoff needs a state younger than this
