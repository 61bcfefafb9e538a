# Realistic motion-capture noise for the simulated plant: 0.5 mm on positions, 0.1 deg on the
# orientation (one standard deviation per axis, white, 100 Hz). Add with --params.
/fts/plant:
  ros__parameters:
    scenario:
      mocap:
        position_noise_std_m: 0.0005
        orientation_noise_std_rad: 0.001745
        seed: 1
# With that noise the raw backward differences are too noisy for the derivative terms and the
# observer: smoothing trackers, and a slower low-pass on the differentiated R_d.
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
