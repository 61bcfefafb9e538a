# Estimator settings (alpha-beta trackers; alpha = beta = 1 is the plain backward difference).
/fts/estimator:
  ros__parameters:
    estimator:
      position_alpha: 1.0
      position_beta: 1.0
      swing_alpha: 1.0
      swing_beta: 1.0
      occlusion_timeout_s: 0.2     # payload occlusion bridged by prediction
      stale_timeout_s: 0.05        # quad pose gap after which the rates restart
      slack_ratio: 0.9             # cable shorter than 0.9 l is reported slack
      quaternion_tolerance: 0.001
      gyro_timeout_s: 0.05
      angular_velocity_filter_s: 0.01
      pairing_tolerance_s: 0.004   # payload and quad poses of one frame
