# The paper's experiments (Sec. IV-B, Fig. 7, Table II): the F450 with its payload (the vehicle
# of Sec. IV-A2, params/vehicle_f450.yaml) flies from (0, 0, 1.5) to (1.0, 1.2, 1.8) m on cut
# propellers, controlled at 100 Hz with the gains of Sec. IV-A2, through a lab's motion
# capture: the noise of mocap_noise_lab.yaml (0.5 mm, 0.1 deg) and 6 ms from capture to
# delivery (a Qualisys-class system at 100-200 Hz), and through PX4's attitude loop as in the
# lab (attitude_loop_px4.yaml: the model the emulated PX4 of fts-bringup's sitl profile runs).
# This file flies them in the ideal world of the model (1)-(8) (no motor lag, drag or moving
# air); paper_experiment.yaml flies them in the lab's. Every controller on every case, 20 noise
# seeds each.
#
# Rotors are numbered as the mixer of Remark 2 (fts_aerial/core/damage.py): 1 rear left,
# 2 rear right, 3 front right, 4 front left (x forward, y left), so 1-3 and 2-4 are the
# opposite pairs and 1-2 an adjacent one. The paper does not say which propellers it cut; the
# one of the comparison test is taken as rotor 2, the rotor its flight simulation damages.
# A cut of 1 cm (2 cm) at each blade tip shortens the blade radius by that much: the damage
# fraction is the cut over the propeller radius of vehicle_f450.yaml. The propellers were cut
# before take-off: the damage is there from t = 0.
/**:
  ros__parameters:
    campaign:
      name: paper_experiment_ideal
      scenario_file: ../flight_blade_damage.yaml   # its damage is replaced by each case's
      params_files: [../mocap_noise_lab.yaml, ../attitude_loop_px4.yaml]  # lab noise (and the
                                                   # trackers it needs), PX4's attitude loop
      duration_s: 20.0
      controllers: [proposed, pd_ftdo, ec]
      seeds: 20
      parameters:
        mocap_latency_s: 0.006
      cases:
        fig7a_opposite:              # basic performance test: two opposite propellers
          time_s: 0.0
          cut_m: {rotor_1: 0.01, rotor_3: 0.01}
        fig7b_adjacent:              # two adjacent propellers
          time_s: 0.0
          cut_m: {rotor_1: 0.01, rotor_2: 0.01}
        fig7c_three:                 # three propellers
          time_s: 0.0
          cut_m: {rotor_1: 0.01, rotor_2: 0.01, rotor_3: 0.01}
        fig7d_one:                   # comparison test (Table II): one propeller cut 2 cm
          time_s: 0.0
          cut_m: {rotor_2: 0.02}
