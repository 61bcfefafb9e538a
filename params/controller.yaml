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
