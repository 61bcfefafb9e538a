# The lab's chain between the controller and the rotors, offline: the controller's attitude
# command goes to the rotors as through fts-bringup's sitl profile (bridge -> MAVLink -> PX4),
# by the model the emulated PX4 runs (fts_aerial/core/autopilot.py): R_d clamped to the bridge's
# 35 deg tilt, body rates ignored (the bridge's attitude_thrust setpoint), the thrust through
# the bridge's hover thrust model both ways, then PX4's attitude and rate loops at 500 Hz on the
# vehicle's true attitude and rates. Give it to fts-sim with --params, or list it in a
# campaign's params_files. Not modelled: MAVLink's float32 fields and the link's own delay.
/fts/plant:
  ros__parameters:
    scenario:
      attitude_loop:
        rate_hz: 500.0
        tilt_max_deg: 35.0
        thrust_model: hover
        hover_throttle: 0.5
