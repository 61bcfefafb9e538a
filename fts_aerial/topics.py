"""The topic contract of DESIGN.md section 4: names, message types and QoS, as plain data.

Users, bags and tests rely on these names and meanings. Nodes build rclpy QoS profiles from
:class:`QosSpec` in ``fts_aerial.nodes.qos``; the bag writer stores them as
``offered_qos_profiles``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ['QosSpec', 'SENSOR_DATA', 'RELIABLE', 'LATCHED', 'Topic', 'TOPICS', 'topic']


@dataclass(frozen=True)
class QosSpec:
    """reliability: 'reliable' | 'best_effort'; durability: 'volatile' | 'transient_local'."""

    reliability: str
    durability: str
    depth: int


#: Sensor-data QoS as vrpn_mocap offers it (best effort, volatile, keep last 5).
SENSOR_DATA = QosSpec('best_effort', 'volatile', 5)
RELIABLE = QosSpec('reliable', 'volatile', 10)
#: Goals: reliable, transient local, depth 1 (a late subscriber gets the last goal).
LATCHED = QosSpec('reliable', 'transient_local', 1)


@dataclass(frozen=True)
class Topic:
    """One entry of the contract."""

    name: str
    type_name: str
    qos: QosSpec


TOPICS: dict[str, Topic] = {t.name: t for t in [
    Topic('/mocap/quad/pose', 'geometry_msgs/msg/PoseStamped', SENSOR_DATA),
    Topic('/mocap/payload/pose', 'geometry_msgs/msg/PoseStamped', SENSOR_DATA),
    Topic('/fts/goal', 'geometry_msgs/msg/PointStamped', LATCHED),
    Topic('/fts/state/odom', 'nav_msgs/msg/Odometry', RELIABLE),
    Topic('/fts/state/swing', 'sensor_msgs/msg/JointState', RELIABLE),
    Topic('/fts/cmd', 'sensor_msgs/msg/MultiDOFJointState', RELIABLE),
    Topic('/fts/disturbance/force', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
    Topic('/fts/disturbance/torque', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
    Topic('/fts/imu', 'sensor_msgs/msg/Imu', SENSOR_DATA),
    Topic('/sim/truth/odom', 'nav_msgs/msg/Odometry', RELIABLE),
    Topic('/sim/truth/swing', 'sensor_msgs/msg/JointState', RELIABLE),
    Topic('/sim/truth/disturbance/force', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
    Topic('/sim/truth/disturbance/torque', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
    Topic('/sim/rotor_health', 'std_msgs/msg/Float64MultiArray', RELIABLE),
    # internal: the four motor speeds the mixer commands [rad/s]
    Topic('/sim/motor_speeds', 'std_msgs/msg/Float64MultiArray', RELIABLE),
    Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', RELIABLE),
    # internal: the MAVLink bridge says whether the vehicle is armed and in OFFBOARD
    Topic('/fts/vehicle/offboard_active', 'std_msgs/msg/Bool', RELIABLE),
    # internal: the flight controller's attitude estimate (ATTITUDE_QUATERNION), ENU/FLU
    Topic('/fts/vehicle/attitude', 'geometry_msgs/msg/QuaternionStamped', SENSOR_DATA),
]}


def topic(name: str) -> Topic:
    """The contract entry of ``name`` (KeyError names the topic)."""
    try:
        return TOPICS[name]
    except KeyError:
        raise KeyError(f'{name} is not in the topic contract') from None
