# Control and observer gains of the paper's Sec. IV-A2 (also used in its experiments).
/fts/controller:
  ros__parameters:
    gains:
      kp: [5.0, 5.0, 8.0]
      kd: [6.0, 6.0, 8.0]
      vartheta: 0.2
      k_r: 1.92
      k_omega: 0.3
      yaw_desired_rad: 0.0
      omega_d_filter_s: 0.04
      rate_hz: 100.0
      ftdo:
        c_alpha_chi: [5.0, 5.0, 5.0]
        c_beta_chi: [5.0, 5.0, 5.0]
        alpha_chi: 0.5
        beta_chi: 2.0
        eta_kappa_chi: [0.35, 0.35, 3.5]
        c_alpha_omega: [2.0, 2.0, 2.0]
        c_beta_omega: [1.0, 1.0, 1.0]
        alpha_omega: 0.5
        beta_omega: 2.0
        eta_kappa_omega: [20.0, 20.0, 2.0]
        switching: tanh
        switching_gain: 10.0
