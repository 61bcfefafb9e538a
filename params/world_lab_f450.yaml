# The F450 lab of the paper's Sec. IV-B as a simulated world: give it to fts-sim, fts-campaign
# (params_files) or fts-bringup with --params. Every number's source is beside it; docs/world.md
# gives each effect's equation. The scenario's own keys (damage, goal, initial state, mocap seed)
# stay the scenario's.
/fts/plant:
  ros__parameters:
    scenario:
      mocap:
        # the paper's motion capture at 100 Hz; Qualisys publishes a frame under 6 ms after
        # its capture at 160 Hz (the ETH flying machine arena measured 6-7 ms); white noise
        # as params/mocap_noise_lab.yaml (0.5 mm, 0.1 deg, a lab system's residuals)
        rate_hz: 100.0
        latency_s: 0.006
        position_noise_std_m: 0.0005
        orientation_noise_std_rad: 0.001745
      motors:
        # PX4's Gazebo iris and x500, RotorS and the CTU MRS F450 model: 0.0125 s up, 0.025 s
        # down (first-order lag of the rotor speed to its command)
        time_constant_up_s: 0.0125
        time_constant_down_s: 0.025
      drag:
        # PX4's Gazebo models: rotorDragCoefficient 8.06428e-5 (iris, x500) to 1.75e-4, and
        # rollingMomentCoefficient 1e-6; 1e-4 sits in that range for a 10-inch F450 rotor
        rotor_drag_coefficient: 1.0e-4
        rolling_moment_coefficient: 1.0e-6
        # the thrust an axial air speed takes (rotorpy's induced-inflow k_z): blade element and
        # momentum theory at hover, dT/dv_z = -rho A w R (2 sigma a lambda_i)/(16 lambda_i +
        # sigma a) = 0.24 N/(m/s) per rotor for a 10-inch two-blade rotor (solidity 0.1, lift
        # slope 5.7 /rad) at 650 rad/s (lambda_i 0.069): k_z = 3.6e-4; Forster's identified
        # Crazyflie has the same order of k_z / k_r (6.4)
        axial_drag_coefficient: 3.6e-4
        # 1/2 rho C_d A of the F450's frame and electronics: C_d ~ 1 on about 0.05 m^2 seen
        # from the side (a bluff body), rho 1.204 kg/m^3 at 20 C
        body_drag_n_s2_m2: 0.03
      payload_drag:
        # the 0.18 kg payload taken as a 6 cm sphere: C_d 0.47 on pi (0.03 m)^2
        drag_area_m2: 0.00133
      wind:
        # a closed lab: no mean wind; the recirculation its walls and the vehicle's own wash
        # make, in the indoor form over the room's 1 m. No source gives its intensity: it is
        # the one number the lab world fits, on the proposed method's row of Table II
        # (fig7d_one, its three steady-state errors) only: bench/fit_lab_turbulence.py gave
        # 0.81 m/s (docs/world.md); the other rows and cases are the validation
        turbulence:
          model: indoor
          intensity_m_s: 0.8
          length_m: 1.0
      ground_effect: {}   # near the floor every world has (0.045 % more thrust at 1.5 m)
      imu:
        # the flight controller's gyro: RotorS' ADIS16448 noise density (0.0003394
        # rad/s/sqrt(Hz)) and bias random walk (3.8785e-5 rad/s^2/sqrt(Hz)); PX4 reports its
        # rates with EKF2's bias estimate taken out, so the raw sensor's turn-on bias (0.0087
        # rad/s) is not in the reports (docs/world.md says what such a bias does)
        gyro_noise_density: 0.0003394
        gyro_random_walk: 3.8785e-5
        gyro_turn_on_bias_sigma_rad_s: 0.0
      attitude_loop:
        # PX4's loop in the chain, as params/attitude_loop_px4.yaml (read by fts-sim; live, the
        # sitl profile's PX4 is the loop)
        rate_hz: 500.0
        tilt_max_deg: 35.0
        thrust_model: hover
        hover_throttle: 0.5
# With the mocap noise above the raw backward differences are too noisy for the derivative
# terms and the observer: smoothing trackers and the slower R_d filter of mocap_noise_lab.yaml.
/fts/estimator:
  ros__parameters:
    estimator:
      position_alpha: 0.3
      position_beta: 0.05
      swing_alpha: 0.3
      swing_beta: 0.05
/fts/controller:
  ros__parameters:
    gains:
      omega_d_filter_s: 0.1
