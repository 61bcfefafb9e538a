# Sec. IV-A2: flight with rotor 2 cut by 10% from the start, 20 s.
/**:
  ros__parameters:
    scenario:
      name: flight_blade_damage
      vehicle_file: vehicle_f450.yaml
      gains_file: gains_flight.yaml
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
        position_noise_std_m: 0.0
        orientation_noise_std_rad: 0.0
        latency_s: 0.0
        seed: 0
