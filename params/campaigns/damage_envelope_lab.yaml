# The damage envelope of damage_envelope.yaml in the lab's world (params/world_lab_f450.yaml:
# the F450's motor lag, rotor and body drag, the payload's drag, the lab's turbulence, the gyro's
# noise, the lab's mocap, PX4's loop; docs/world.md), each seed on a vehicle as built: the
# masses measured to 3 %, the cable to 2 %, the inertia (a bifilar pendulum's) to 10 %, the
# rotor coefficients (a thrust stand's) to 5 % and 10 %, the arm to 1 % and the centre of mass to
# 5 mm, one standard deviation each. The controllers keep the vehicle file as their model.
# 1917 runs of 20 s, as damage_envelope.yaml; put the two summaries side by side.
/**:
  ros__parameters:
    campaign:
      name: damage_envelope_lab
      scenario_file: ../flight_blade_damage.yaml   # its damage is replaced by each case's
      params_files: [../world_lab_f450.yaml]
      duration_s: 20.0
      initial_position_m: [0.0, 0.0, 1.5]
      goal_m: [0.0, 0.0, 1.5]
      controllers: [proposed, pd_ftdo, ec]
      seeds: 3
      parameters:
        mocap_latency_s: 0.006
      vehicle_spread:
        relative: {mass_quad_kg: 0.03, mass_payload_kg: 0.03, cable_length_m: 0.02,
                   inertia_kg_m2: 0.1, thrust_coeff: 0.05, torque_coeff: 0.1,
                   arm_length_m: 0.01}
        com_offset_m: 0.005
      cases:
        one_rotor:
          time_s: 5.0
          fraction:
            rotor_1: {start: 0.0, stop: 0.6, step: 0.05}
        two_adjacent:
          time_s: 5.0
          fraction:
            rotor_1: {start: 0.0, stop: 0.45, step: 0.05}
            rotor_2: {start: 0.0, stop: 0.45, step: 0.05}
        two_opposite:
          time_s: 5.0
          fraction:
            rotor_1: {start: 0.0, stop: 0.45, step: 0.05}
            rotor_3: {start: 0.0, stop: 0.45, step: 0.05}
