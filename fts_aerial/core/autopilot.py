"""An autopilot-style attitude controller, as a PX4 flight controller runs it.

For the plant's MAVLink mode: attitude P to a rate setpoint, rate PID to a torque.

    Omega_sp = K_att e_att + Omega_ff,     e_att = log(R^T R_sp)^vee (body, rad)
    tau = J (K_p e_w + K_i int e_w + K_d de_w/dt) + Omega x J Omega,   e_w = Omega_sp - Omega

The integral (clamped) absorbs a constant torque such as the one a damaged blade leaves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fts_aerial.core.so3 import cross, log_so3

__all__ = ['AutopilotGains', 'AttitudeRateController']


@dataclass(frozen=True)
class AutopilotGains:
    """Gains per body axis (FLU): attitude P [1/s], rate P [1/s], I [1/s^2], D [-]."""

    k_att: tuple[float, float, float] = (6.5, 6.5, 2.8)
    k_rate_p: tuple[float, float, float] = (25.0, 25.0, 10.0)
    k_rate_i: tuple[float, float, float] = (150.0, 150.0, 40.0)
    k_rate_d: tuple[float, float, float] = (0.3, 0.3, 0.0)
    rate_max_rad_s: float = 4.0
    integral_max: float = 30.0


class AttitudeRateController:
    """Attitude and rate loops; :meth:`torque` is called at the autopilot rate."""

    def __init__(self, inertia: np.ndarray, gains: AutopilotGains | None = None) -> None:
        self.gains = gains or AutopilotGains()
        self._j = np.asarray(inertia, dtype=float)
        self._k_att = np.asarray(self.gains.k_att)
        self._kp = np.asarray(self.gains.k_rate_p)
        self._ki = np.asarray(self.gains.k_rate_i)
        self._kd = np.asarray(self.gains.k_rate_d)
        self.reset()

    def reset(self) -> None:
        """Clear the integral and the derivative memory."""
        self._integral = np.zeros(3)
        self._e_prev: np.ndarray | None = None

    def torque(self, rotation: np.ndarray, omega: np.ndarray, rotation_sp: np.ndarray,
               omega_ff: np.ndarray, dt: float) -> np.ndarray:
        """Body torque [N m] towards ``rotation_sp`` (both body FLU -> world ENU)."""
        e_att = log_so3(rotation.T @ rotation_sp)
        w_sp = np.clip(self._k_att * e_att + omega_ff, -self.gains.rate_max_rad_s,
                       self.gains.rate_max_rad_s)
        e_w = w_sp - omega
        self._integral = np.clip(self._integral + e_w * dt, -self.gains.integral_max,
                                 self.gains.integral_max)
        d = np.zeros(3) if self._e_prev is None else (e_w - self._e_prev) / dt
        self._e_prev = e_w
        return self._j @ (self._kp * e_w + self._ki * self._integral + self._kd * d) \
            + cross(omega, self._j @ omega)
