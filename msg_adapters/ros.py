"""Core objects <-> ROS 2 messages (docs/design.md section 4).

Conventions: world frame ``world`` (ENU), body frame ``base_link`` (FLU); core quaternions are
(w, x, y, z), ROS quaternions (x, y, z, w); stamps are int nanoseconds in the core. The
``*_from_msg`` functions only read attributes, so they accept rclpy messages and the objects the
MCAP ROS 2 decoder returns alike.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (PointStamped, PoseStamped, Quaternion, QuaternionStamped,
                               Transform, Twist, Vector3, Vector3Stamped, Wrench)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fts_aerial.core import vec3
from fts_aerial.core.command import AttitudeThrustCommand, CommandFloats
from fts_aerial.core.controllers import ControlOutput, ControlStep
from fts_aerial.core.plant import PlantState, StateFloats
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Vec3

WORLD_FRAME = 'world'
BODY_FRAME = 'base_link'
SWING_JOINTS = ('theta_x', 'theta_y')
#: the cable status the estimator adds to the swing: |gamma_p - gamma| [m], payload z [m]
CABLE_JOINTS = ('cable_length', 'payload_height')
CMD_JOINT = 'base_link'

__all__ = ['WORLD_FRAME', 'BODY_FRAME', 'SWING_JOINTS', 'CABLE_JOINTS', 'ns_to_time', 'time_to_ns',
           'pose_msg', 'pose_from_msg', 'goal_msg', 'goal_from_msg', 'odom_msg',
           'odom_from_msg', 'odom_fields', 'odom_parts',
           'odom_parts_from_msg', 'swing_msg', 'swing_from_msg',
           'swing_from_fields', 'cable_from_fields', 'swing_cable_from_msg', 'cmd_msg',
           'cmd_from_msg', 'cmd_fields',
           'cmd_floats_from_fields', 'cmd_floats_from_msg',
           'vector3_msg', 'vector3_from_msg', 'imu_msg', 'imu_from_msg', 'float_array_msg',
           'imu_acceleration_from_msg',
           'float_array_from_msg', 'diagnostics_msg', 'attitude_msg', 'attitude_from_msg',
           'AdapterError']


class AdapterError(ValueError):
    """A message does not have the layout the contract says."""


# time -----------------------------------------------------------------------------------------
def ns_to_time(stamp_ns: int) -> Time:
    """int nanoseconds -> builtin_interfaces/Time."""
    stamp_ns = int(stamp_ns)
    return Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS)


def time_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> int nanoseconds."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def _xyz(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _vector3(v: Sequence[float]) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat_msg_from_wxyz(q: Sequence[float]) -> Quaternion:
    return Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3]))


def _wxyz(q: Any) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


# mocap ------------------------------------------------------------------------------------------
def pose_msg(stamp_ns: int, position: Sequence[float], quaternion_wxyz: Sequence[float],
             frame_id: str = WORLD_FRAME) -> PoseStamped:
    """A mocap pose: position [m] and body->world quaternion (w, x, y, z) in ``frame_id``."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, position)
    msg.pose.orientation = _quat_msg_from_wxyz(quaternion_wxyz)
    return msg


def pose_from_msg(msg: Any) -> tuple[int, Vec3, tuple[float, float, float, float]]:
    """PoseStamped -> (stamp_ns, position [m], quaternion (w, x, y, z)), as floats."""
    p, q = msg.pose.position, msg.pose.orientation
    return (time_to_ns(msg.header.stamp), (float(p.x), float(p.y), float(p.z)),
            (float(q.w), float(q.x), float(q.y), float(q.z)))


# goal -------------------------------------------------------------------------------------------
def goal_msg(stamp_ns: int, goal_m: Sequence[float], frame_id: str = WORLD_FRAME) -> PointStamped:
    """gamma_d [m] in ``frame_id``."""
    msg = PointStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = map(float, goal_m)
    return msg


def goal_from_msg(msg: Any) -> tuple[int, np.ndarray, str]:
    """PointStamped -> (stamp_ns, gamma_d [m], frame_id)."""
    return time_to_ns(msg.header.stamp), _xyz(msg.point), str(msg.header.frame_id)


# state ------------------------------------------------------------------------------------------
def odom_fields(state: PlantState | StateFloats
                ) -> tuple[Vec3, tuple[float, float, float, float], Vec3, Vec3]:
    """What an Odometry carries of ``state`` (numpy or float fields alike), as floats.

    Position [m] (world), quaternion (w, x, y, z), linear velocity R^T gamma' [m/s] and angular
    velocity Omega [rad/s] (both base_link).
    """
    rot = vec3.mat(state.rotation)
    return (vec3.vec(state.position), vec3.rot_to_quat(rot),
            vec3.mul_t(rot, vec3.vec(state.velocity)), vec3.vec(state.angular_velocity))


def odom_parts(position: Sequence[float], quaternion_wxyz: Sequence[float],
               linear_body: Sequence[float], angular_body: Sequence[float]) -> StateFloats:
    """The state (zero swing) an Odometry's numbers describe, as floats; inverse of odom_fields.

    The velocity is R times the message's base_link twist (world frame).
    """
    rot = vec3.quat_to_rot(quaternion_wxyz)
    return StateFloats(vec3.vec(position), vec3.mul(rot, vec3.vec(linear_body)), (0.0, 0.0),
                       (0.0, 0.0), rot, vec3.vec(angular_body))


def odom_msg(stamp_ns: int, state: PlantState) -> Odometry:
    """Odometry: pose in ``world``, twist in ``base_link`` (REP-105).

    twist.linear = R^T gamma', twist.angular = Omega.
    """
    position, quat, linear_body, angular = odom_fields(state)
    msg = Odometry()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = map(float, position)
    p.orientation = _quat_msg_from_wxyz(quat)
    msg.twist.twist.linear = _vector3(linear_body)
    msg.twist.twist.angular = _vector3(angular)
    return msg


def odom_from_msg(msg: Any) -> tuple[int, PlantState]:
    """Odometry -> (stamp_ns, PlantState with zero swing)."""
    stamp_ns, parts = odom_parts_from_msg(msg)
    return stamp_ns, parts.to_state()


def odom_parts_from_msg(msg: Any) -> tuple[int, StateFloats]:
    """Odometry -> (stamp_ns, :class:`StateFloats` with zero swing)."""
    return time_to_ns(msg.header.stamp), odom_parts(
        _xyz(msg.pose.pose.position), _wxyz(msg.pose.pose.orientation),
        _xyz(msg.twist.twist.linear), _xyz(msg.twist.twist.angular))


def swing_msg(stamp_ns: int, swing_rad: Sequence[float], swing_rate_rad_s: Sequence[float],
              cable: Sequence[float] | None = None) -> JointState:
    """Swing angles as JointState ``theta_x``, ``theta_y``: position [rad], velocity [rad/s].

    With ``cable`` = (measured cable length |gamma_p - gamma| [m], payload z [m]) two more
    joints, ``cable_length`` and ``payload_height``, carry them as positions (velocity 0).
    """
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.name = list(SWING_JOINTS)
    position = [float(v) for v in swing_rad]
    velocity = [float(v) for v in swing_rate_rad_s]
    if cable is not None:
        msg.name += list(CABLE_JOINTS)
        position += [float(cable[0]), float(cable[1])]
        velocity += [0.0, 0.0]
    msg.position = position
    msg.velocity = velocity
    return msg


def swing_from_fields(stamp_ns: int, names: Sequence[str], position: Sequence[float],
                      velocity: Sequence[float]
                      ) -> tuple[int, tuple[float, float], tuple[float, float]]:
    """A swing JointState's fields -> (stamp_ns, (theta_x, theta_y) [rad], rates [rad/s])."""
    names = list(names)
    try:
        ix, iy = names.index('theta_x'), names.index('theta_y')
    except ValueError:
        raise AdapterError(f'swing JointState must name theta_x and theta_y, got {names}') \
            from None
    if len(position) < len(names) or len(velocity) < len(names):
        raise AdapterError('swing JointState needs a position and a velocity per joint')
    return (stamp_ns, (float(position[ix]), float(position[iy])),
            (float(velocity[ix]), float(velocity[iy])))


def swing_from_msg(msg: Any) -> tuple[int, tuple[float, float], tuple[float, float]]:
    """JointState -> (stamp_ns, (theta_x, theta_y) [rad], rates [rad/s])."""
    return swing_from_fields(time_to_ns(msg.header.stamp), msg.name, list(msg.position),
                             list(msg.velocity))


def cable_from_fields(names: Sequence[str], position: Sequence[float]
                      ) -> tuple[float, float] | None:
    """(cable length [m], payload z [m]) of a swing JointState, None if it does not name them."""
    names = list(names)
    if not all(n in names for n in CABLE_JOINTS):
        return None
    il, ih = names.index(CABLE_JOINTS[0]), names.index(CABLE_JOINTS[1])
    if len(position) < len(names):
        raise AdapterError('swing JointState needs a position per joint')
    return float(position[il]), float(position[ih])


def swing_cable_from_msg(msg: Any) -> tuple[int, tuple[float, float], tuple[float, float],
                                            tuple[float, float] | None]:
    """JointState -> :func:`swing_from_msg`'s tuple and :func:`cable_from_fields`'s status."""
    stamp, swing, rate = swing_from_msg(msg)
    return stamp, swing, rate, cable_from_fields(msg.name, list(msg.position))


# command ----------------------------------------------------------------------------------------
def cmd_fields(out: ControlOutput | ControlStep
               ) -> tuple[Vec3, tuple[float, float, float, float], Vec3, float, Vec3]:
    """What /fts/cmd carries of ``out`` (numpy or float fields alike), as floats.

    Gamma_d [m] (world), q_d (w, x, y, z), Omega_d [rad/s] (body), thrust f [N] along body z,
    tau [N m] (body).
    """
    return (vec3.vec(out.virtual_goal_m), vec3.rot_to_quat(vec3.mat(out.rotation_desired)),
            vec3.vec(out.angular_velocity_desired), float(out.thrust_n), vec3.vec(out.torque_nm))


def cmd_floats_from_fields(stamp_ns: int, translation: Sequence[float],
                           quaternion_wxyz: Sequence[float], angular: Sequence[float],
                           thrust_n: float, torque_nm: Sequence[float]) -> CommandFloats:
    """/fts/cmd's numbers -> :class:`CommandFloats` (a degenerate quaternion refused).

    The inverse of :func:`cmd_fields`.
    """
    q = (float(quaternion_wxyz[0]), float(quaternion_wxyz[1]), float(quaternion_wxyz[2]),
         float(quaternion_wxyz[3]))
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not math.isfinite(norm) or norm < 1e-6:
        raise AdapterError('/fts/cmd rotation is not a quaternion')
    return CommandFloats(stamp_ns, float(thrust_n), vec3.vec(torque_nm), q, vec3.vec(angular),
                         vec3.vec(translation))


def cmd_msg(stamp_ns: int, out: ControlOutput) -> MultiDOFJointState:
    """One control step (docs/design.md section 4, ``/fts/cmd``)."""
    translation, quat, angular, thrust, torque = cmd_fields(out)
    msg = MultiDOFJointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.joint_names = [CMD_JOINT]
    tf = Transform()
    tf.translation = _vector3(translation)
    tf.rotation = _quat_msg_from_wxyz(quat)
    tw = Twist()
    tw.angular = _vector3(angular)
    wr = Wrench()
    wr.force = _vector3((0.0, 0.0, thrust))
    wr.torque = _vector3(torque)
    msg.transforms = [tf]
    msg.twist = [tw]
    msg.wrench = [wr]
    return msg


def cmd_floats_from_msg(msg: Any) -> CommandFloats:
    """MultiDOFJointState -> :class:`CommandFloats` (layout checked)."""
    if len(msg.transforms) < 1 or len(msg.twist) < 1 or len(msg.wrench) < 1:
        raise AdapterError('/fts/cmd needs one transform, one twist and one wrench')
    tf, tw, wr = msg.transforms[0], msg.twist[0], msg.wrench[0]
    return cmd_floats_from_fields(time_to_ns(msg.header.stamp), _xyz(tf.translation),
                                  _wxyz(tf.rotation), _xyz(tw.angular), wr.force.z,
                                  _xyz(wr.torque))


def cmd_from_msg(msg: Any) -> AttitudeThrustCommand:
    """MultiDOFJointState -> :class:`AttitudeThrustCommand` (layout checked)."""
    return cmd_floats_from_msg(msg).to_command()


# vectors, imu, arrays ---------------------------------------------------------------------
def attitude_msg(stamp_ns: int, quaternion_wxyz: Sequence[float],
                 frame_id: str = WORLD_FRAME) -> QuaternionStamped:
    """A body (FLU) -> ``frame_id`` (ENU) attitude as QuaternionStamped (x, y, z, w)."""
    msg = QuaternionStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.quaternion = _quat_msg_from_wxyz(quaternion_wxyz)
    return msg


def attitude_from_msg(msg: Any) -> tuple[int, np.ndarray]:
    """QuaternionStamped -> (stamp_ns, quaternion (w, x, y, z))."""
    return time_to_ns(msg.header.stamp), _wxyz(msg.quaternion)


def vector3_msg(stamp_ns: int, frame_id: str, vec: Sequence[float]) -> Vector3Stamped:
    """A stamped 3-vector in ``frame_id``."""
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.vector = _vector3(vec)
    return msg


def vector3_from_msg(msg: Any) -> tuple[int, np.ndarray, str]:
    """Vector3Stamped -> (stamp_ns, vector, frame_id)."""
    return time_to_ns(msg.header.stamp), _xyz(msg.vector), str(msg.header.frame_id)


def imu_msg(stamp_ns: int, angular_velocity_rad_s: Sequence[float],
            quaternion_wxyz: Sequence[float] | None = None,
            linear_acceleration_m_s2: Sequence[float] | None = None) -> Imu:
    """Body angular velocity (FLU) and, when known, the orientation and the specific force.

    ``linear_acceleration_m_s2``: what an accelerometer reads, body FLU [m/s^2] (g up at
    rest). Unknown parts carry covariance[0] = -1 as sensor_msgs/Imu prescribes.
    """
    msg = Imu()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = BODY_FRAME
    msg.angular_velocity = _vector3(angular_velocity_rad_s)
    unknown = [-1.0] + [0.0] * 8  # sensor_msgs/Imu: covariance[0] = -1 -> field unknown
    if linear_acceleration_m_s2 is None:
        msg.linear_acceleration_covariance = unknown
    else:
        msg.linear_acceleration = _vector3(linear_acceleration_m_s2)
    if quaternion_wxyz is None:
        msg.orientation_covariance = list(unknown)
    else:
        msg.orientation = _quat_msg_from_wxyz(quaternion_wxyz)
    return msg


def imu_acceleration_from_msg(msg: Any) -> tuple[float, float, float] | None:
    """An Imu's specific force (body FLU, m/s^2), None where it says it has none."""
    if msg.linear_acceleration_covariance[0] == -1.0:
        return None
    a = msg.linear_acceleration
    return float(a.x), float(a.y), float(a.z)


def imu_from_msg(msg: Any
                 ) -> tuple[int, Vec3, tuple[float, float, float, float] | None]:
    """Imu -> (stamp_ns, angular velocity [rad/s], quaternion (w, x, y, z) or None), floats."""
    o, w = msg.orientation, msg.angular_velocity
    q = None if msg.orientation_covariance[0] == -1.0 else \
        (float(o.w), float(o.x), float(o.y), float(o.z))
    return time_to_ns(msg.header.stamp), (float(w.x), float(w.y), float(w.z)), q


def float_array_msg(values: Sequence[float], label: str = '') -> Float64MultiArray:
    """A flat Float64MultiArray (one dimension labelled ``label``)."""
    msg = Float64MultiArray()
    values = [float(v) for v in values]
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(values), stride=len(values))]
    msg.data = values
    return msg


def float_array_from_msg(msg: Any) -> np.ndarray:
    """Float64MultiArray -> its data."""
    return np.array(list(msg.data), dtype=float)


def diagnostics_msg(stamp_ns: int, statuses: Sequence[tuple[str, int, str, dict[str, Any]]]
                    ) -> DiagnosticArray:
    """DiagnosticArray from (name, level 0..3, message, key/values) tuples."""
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_time(stamp_ns)
    out = []
    for name, level, text, values in statuses:
        st = DiagnosticStatus()
        st.level = bytes([int(level)])
        st.name = name
        st.message = text
        st.hardware_id = 'fts_aerial'
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        out.append(st)
    msg.status = out
    return msg
