# Flying on slow, late feedback (docs/estimation.md): the F450 with its payload hovers in the
# lab's world (world_lab_f450.yaml: motors, drags, the lab's turbulence, the gyro's noise,
# 0.5 mm / 0.1 deg of mocap noise, PX4's attitude loop) on a damaged rotor, its IMU at 100 Hz,
# while the motion capture comes at 100, 60, 30, 20 or 10 Hz and 6, 20, 40 or 80 ms after
# its capture. Both estimators (the alpha-beta trackers of estimator_lab.yaml, the paper's;
# the fusing estimator), the proposed controller and PD + FTDO, 5 seeds each.
# summary.json gives per case, controller/estimator and (rate, latency) the recovered
# fraction and the medians; slowest_rate_recovered_every_seed says where each combination
# stops; feedback_<case>.png draws it.
/**:
  ros__parameters:
    campaign:
      name: feedback_envelope
      scenario_file: ../flight_blade_damage.yaml      # its damage is replaced by each case's
      # the lab's world, the alpha-beta trackers for its noise, the IMU at 100 Hz (the rate,
      # the latency and the estimator of mocap_30hz.yaml are each run's below)
      params_files: [../world_lab_f450.yaml, ../estimator_lab.yaml, ../mocap_30hz.yaml]
      duration_s: 15.0
      initial_position_m: [0.0, 0.0, 1.5]
      goal_m: [0.0, 0.0, 1.5]                         # a hover
      controllers: [proposed, pd_ftdo]
      estimators: [alpha_beta, fusing]
      seeds: 5
      parameters:
        mocap_rate_hz: [100.0, 60.0, 30.0, 20.0, 10.0]
        mocap_latency_s: [0.006, 0.020, 0.040, 0.080]
      cases:
        one_rotor_0.2:               # one rotor loses 20 % of its blade, in the hover
          time_s: 3.0
          fraction: {rotor_1: 0.2}
        fig7d_one:                   # the comparison test's cut: one propeller 2 cm, from t = 0
          time_s: 0.0
          cut_m: {rotor_2: 0.02}
