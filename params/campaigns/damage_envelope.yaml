# The damage envelope: the F450 with its payload (params/vehicle_f450.yaml, gains of the
# paper's Sec. IV-A2) hovers at (0, 0, 1.5) m through a lab's mocap noise
# (mocap_noise_lab.yaml) with 6 ms latency; at t = 5 s the blades of one rotor (Delta H / H
# from 0 to 0.6), of two adjacent rotors or of two opposite rotors (each from 0 to 0.45) are
# cut, in steps of 0.05. Every controller, 3 noise seeds per damage: 3 x 3 x (13 + 100 + 100)
# = 1917 runs of 20 s. Rotors are numbered as the mixer of Remark 2 (1-2 adjacent, 1-3
# opposite). The commands reach the rotors through PX4's attitude loop, as in the lab and in
# paper_experiment.yaml (attitude_loop_px4.yaml; summary.json's attitude_chain says so). The
# world is the ideal one of the paper's model (1)-(8); damage_envelope_lab.yaml flies the same
# cases in the lab's world, on vehicles as built.
/**:
  ros__parameters:
    campaign:
      name: damage_envelope
      scenario_file: ../flight_blade_damage.yaml   # its damage is replaced by each case's
      params_files: [../mocap_noise_lab.yaml, ../attitude_loop_px4.yaml]
      duration_s: 20.0
      initial_position_m: [0.0, 0.0, 1.5]
      goal_m: [0.0, 0.0, 1.5]
      controllers: [proposed, pd_ftdo, ec]
      seeds: 3
      parameters:
        mocap_latency_s: 0.006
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
