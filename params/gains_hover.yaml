# Control and observer gains of the paper's Sec. IV-A1. Read by the controller node and fts-sim.
/fts/controller:
  ros__parameters:
    gains:
      kp: [1.0, 1.0, 1.2]          # K_p of (35)
      kd: [2.5, 2.5, 2.8]          # K_d of (35)
      vartheta: 1.5                # enhanced-coupling weight of (24)
      k_r: 5.0                     # k_R of (37)
      k_omega: 0.6                 # k_Omega of (37)
      yaw_desired_rad: 0.0         # psi_d of r_1a
      omega_d_filter_s: 0.04       # low-pass on the differentiated R_d (DESIGN.md section 5)
      rate_hz: 100.0
      ftdo:
        c_alpha_chi: [5.0, 5.0, 5.0]
        c_beta_chi: [5.0, 5.0, 5.0]
        alpha_chi: 0.5
        beta_chi: 2.0
        eta_kappa_chi: [0.5, 0.5, 15.0]       # eta_dchi + kappa_dchi of (14)
        c_alpha_omega: [2.0, 2.0, 2.0]
        c_beta_omega: [1.0, 1.0, 1.0]
        alpha_omega: 0.5
        beta_omega: 2.0
        eta_kappa_omega: [40.0, 40.0, 5.0]    # eta_domega + kappa_domega of (16)
        switching: tanh            # sgn or tanh(k s) (Remark 7)
        switching_gain: 10.0       # k
