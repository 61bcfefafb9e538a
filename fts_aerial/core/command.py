"""What one ``/fts/cmd`` message carries, as a core object (DESIGN.md section 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['AttitudeThrustCommand']


@dataclass(frozen=True)
class AttitudeThrustCommand:
    """One control step as sent on the wire.

    Attributes:
        stamp_ns: stamp of the state sample the command was computed from [ns].
        thrust_n: collective thrust f [N] along body +z.
        torque_nm: tau (3,) [N m], body FLU.
        rotation_desired: R_d (3, 3), body -> world (ENU).
        angular_velocity_desired: Omega_d (3,) [rad/s], body.
        virtual_goal_m: Gamma_d (3,) [m], world.
    """

    stamp_ns: int
    thrust_n: float
    torque_nm: np.ndarray
    rotation_desired: np.ndarray
    angular_velocity_desired: np.ndarray
    virtual_goal_m: np.ndarray

    def is_finite(self) -> bool:
        """Whether every number in the command is finite."""
        return bool(np.isfinite(self.thrust_n) and np.all(np.isfinite(self.torque_nm))
                    and np.all(np.isfinite(self.rotation_desired))
                    and np.all(np.isfinite(self.angular_velocity_desired))
                    and np.all(np.isfinite(self.virtual_goal_m)))
