"""What one ``/fts/cmd`` message carries, as a core object (docs/design.md section 4)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.vec3 import Vec3

__all__ = ['AttitudeThrustCommand', 'CommandFloats']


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


class CommandFloats(NamedTuple):
    """:class:`AttitudeThrustCommand` as floats, the attitude as the wire carries it.

    ``quaternion_wxyz`` is R_d (body -> world ENU) as (w, x, y, z), not necessarily of unit
    norm (the adapters refuse a degenerate one); the other fields as in the class above, as
    :data:`vec3.Vec3`. For the nodes that only pass a command on (the MAVLink bridge, the plant).
    """

    stamp_ns: int
    thrust_n: float
    torque_nm: Vec3
    quaternion_wxyz: tuple[float, float, float, float]
    angular_velocity_desired: Vec3
    virtual_goal_m: Vec3

    def is_finite(self) -> bool:
        """Whether every number in the command is finite."""
        return math.isfinite(self.thrust_n) and vec3.all_finite(
            self.torque_nm, self.quaternion_wxyz, self.angular_velocity_desired,
            self.virtual_goal_m)

    def to_command(self) -> AttitudeThrustCommand:
        """The same command with R_d as a matrix (numpy)."""
        return AttitudeThrustCommand(
            stamp_ns=self.stamp_ns, thrust_n=float(self.thrust_n),
            torque_nm=np.array(self.torque_nm, dtype=float),
            rotation_desired=vec3.matrix(vec3.quat_to_rot(self.quaternion_wxyz)),
            angular_velocity_desired=np.array(self.angular_velocity_desired, dtype=float),
            virtual_goal_m=np.array(self.virtual_goal_m, dtype=float))
