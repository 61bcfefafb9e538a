# Slow, late feedback (issue: flying when the real-time feedback is slow): motion capture at
# 30 Hz with 40 ms from capture to delivery (a congested Wi-Fi hop, a low-cost system), the
# vehicle's IMU stream at 100 Hz, and the fusing estimator (docs/estimation.md), which gives a
# state at each IMU report and fuses each frame at its capture time. Give it to fts-sim,
# fts-bringup (sim, sitl) or a campaign with --params, over the scenario (and the lab's world).
/fts/plant:
  ros__parameters:
    scenario:
      imu_rate_hz: 100.0
      mocap:
        rate_hz: 30.0
        latency_s: 0.040
/fts/estimator:
  ros__parameters:
    estimator:
      kind: fusing
/fts/preflight:
  ros__parameters:
    preflight:
      max_latency_s: 0.06   # the frames are 40 ms late by design: the check's limit above it
