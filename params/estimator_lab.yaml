# Estimator settings for a lab's mocap noise (0.5 mm, 0.1 deg): smoothing alpha-beta trackers
# instead of the plain backward differences of estimator.yaml (the same values as
# mocap_noise_lab.yaml's estimator section).
/fts/estimator:
  ros__parameters:
    estimator:
      position_alpha: 0.3
      position_beta: 0.05
      swing_alpha: 0.3
      swing_beta: 0.05
      occlusion_timeout_s: 0.2
      stale_timeout_s: 0.05
      slack_ratio: 0.9
      quaternion_tolerance: 0.001
      gyro_timeout_s: 0.05
      angular_velocity_filter_s: 0.01
      pairing_tolerance_s: 0.004
