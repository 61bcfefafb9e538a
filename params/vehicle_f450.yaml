# Vehicle of the paper's Sec. IV-A2 and IV-B (F450 with payload). The paper gives no d, c_T,
# c_tau for it: the F450 values of Sec. IV-A1 are used (DESIGN.md section 5).
/**:
  ros__parameters:
    vehicle:
      mass_quad_kg: 1.46
      mass_payload_kg: 0.18
      cable_length_m: 0.98
      gravity_m_s2: 9.8
      inertia_diag_kg_m2: [0.0117, 0.0120, 0.0184]
      arm_length_m: 0.225
      thrust_coeff: 1.201e-5
      torque_coeff: 1.606e-7
      motor_speed_min_rad_s: 0.0
      motor_speed_max_rad_s: 1000.0
      # H of Remark 2. The paper gives no propeller size; 10-inch propellers (radius 0.127 m)
      # are usual on an F450. Its cuts of 1 cm and 2 cm at each blade tip are then damage
      # fractions Delta H / H of 0.0787 and 0.157.
      propeller_radius_m: 0.127
