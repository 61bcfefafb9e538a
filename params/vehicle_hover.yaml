# Vehicle of the paper's Sec. IV-A1 (blade damage during hovering). SI units, FLU body frame.
/**:
  ros__parameters:
    vehicle:
      mass_quad_kg: 0.625          # M
      mass_payload_kg: 0.075       # m
      cable_length_m: 0.5          # l
      gravity_m_s2: 9.8            # g
      inertia_diag_kg_m2: [0.01379, 0.01379, 0.02507]   # J
      arm_length_m: 0.225          # d, half the motor-to-motor distance
      thrust_coeff: 1.201e-5       # c_T [N/(rad/s)^2]
      torque_coeff: 1.606e-7       # c_tau [N m/(rad/s)^2]
      motor_speed_min_rad_s: 0.0
      motor_speed_max_rad_s: 1000.0
