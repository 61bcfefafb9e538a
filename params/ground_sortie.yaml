# A whole sortie from the floor (issue 12): the F450 stands on its gear with the payload on the
# floor 0.4 m beside it, the cable slack. fts-bringup (profiles sim and sitl) arms, switches to
# OFFBOARD, takes off (up with the cable slack, over the payload, a slow lift until the cable
# is taut and the payload off the floor, then to 1.4 m), flies to the goal, cuts rotor 2's
# blades by 10 % 4 s into the mission, lands beside the payload after 14 s of mission and
# disarms. The floor is z = 0 (docs/cable.md); the flight phases are docs/flight.md's.
/**:
  ros__parameters:
    scenario:
      name: ground_sortie
      vehicle_file: vehicle_f450.yaml
      gains_file: gains_flight.yaml
      estimator_file: estimator_lab.yaml
      duration_s: 120.0               # the sortie's time limit
      initial_position_m: [0.0, 0.0, 0.1]
      initial_yaw_rad: 0.0
      initial_payload_position_m: [0.4, 0.0, 0.0]
      goal_m: [0.8, 0.6, 1.6]
      ground:
        floor_z_m: 0.0
        vehicle_contact_height_m: 0.1
        crash_speed_m_s: 1.0
        crash_tilt_deg: 30.0
        payload_friction: 0.5
        payload_lift_speed_m_s: 0.25
      damage:                         # the sortie's damage comes in flight (sortie below)
        time_s: []
        rotor: []
        fraction: []
      mocap:
        rate_hz: 100.0
        position_noise_std_m: 0.0005
        orientation_noise_std_rad: 0.001745
        latency_s: 0.0
        seed: 3
      sortie:
        takeoff_height_m: 1.4
        mission_s: 14.0
        damage_after_s: 4.0
        rotor_damage: [0.0, 0.1, 0.0, 0.0]
        flight:
          landing_offset_m: 0.5       # touchdown 0.5 m from the payload (rotor tips at 0.35 m)
