# The flight of Sec. IV-A2 (rotor 2 cut by 10% from the start) through a lab's mocap faults: lab
# noise (0.5 mm, 0.1 deg), a 0.3 s dropout of every marker at 6 s (the controller's stale-state
# failsafe flies it), a 0.2 s payload occlusion at 3 s (the estimator bridges it) and 1 % of the
# frames lost at random. fts-sim and fts-bringup --profile sim fly the same world from this file.
/**:
  ros__parameters:
    scenario:
      name: flight_mocap_faults
      vehicle_file: vehicle_f450.yaml
      gains_file: gains_flight.yaml
      estimator_file: estimator_lab.yaml  # the trackers for lab noise
      duration_s: 20.0
      initial_position_m: [0.0, 0.0, 1.5]
      initial_yaw_rad: 0.0
      goal_m: [1.0, 1.2, 1.8]
      damage:
        time_s: [0.0]
        rotor: [2]
        fraction: [0.1]
      mocap:
        rate_hz: 100.0
        position_noise_std_m: 0.0005
        orientation_noise_std_rad: 0.001745
        latency_s: 0.0
        seed: 7
        dropout_probability: 0.01
        dropouts_s: [6.0, 6.3]
        payload_occlusions_s: [3.0, 3.2]
