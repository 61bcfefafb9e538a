# Sec. IV-A1: hover, rotor 1 cut by 30% at 10 s, rotor 2 cut by 20% at 20 s, 30 s in all.
# Copy and edit: file names are relative to this file.
/**:
  ros__parameters:
    scenario:
      name: hover_blade_damage
      vehicle_file: vehicle_hover.yaml
      gains_file: gains_hover.yaml
      duration_s: 30.0
      initial_position_m: [-0.5, 1.3, 1.0]
      initial_yaw_rad: 0.0
      goal_m: [0.5, 0.3, 1.5]
      damage:                      # parallel lists, one entry per event
        time_s: [10.0, 20.0]
        rotor: [1, 2]              # 1..4, numbered as the mixer of Remark 2
        fraction: [0.3, 0.2]       # Delta H / H
      mocap:
        rate_hz: 100.0
        position_noise_std_m: 0.0
        orientation_noise_std_rad: 0.0
        latency_s: 0.0
        seed: 0
