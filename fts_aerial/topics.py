"""The topic contract of docs/design.md section 4: names, message types and QoS, as plain data.

Users, bags and tests rely on these names and meanings. The nodes build their rclpy QoS
profiles from a :class:`QosSpec` (``qos_profile`` of ``fts_aerial.nodes``); the bag writer
stores it as ``offered_qos_profiles``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

__all__ = ['Reliability', 'Durability', 'QosSpec', 'SENSOR_DATA', 'RELIABLE', 'LATCHED', 'TF',
           'LOCKSTEP',
           'Topic', 'TOPICS']


class Reliability(StrEnum):
    """QoS reliability; the values are rosbag2's names (``offered_qos_profiles``)."""

    RELIABLE = 'reliable'
    BEST_EFFORT = 'best_effort'


class Durability(StrEnum):
    """QoS durability; the values are rosbag2's names (``offered_qos_profiles``)."""

    VOLATILE = 'volatile'
    TRANSIENT_LOCAL = 'transient_local'


@dataclass(frozen=True)
class QosSpec:
    """Reliability, durability and the keep-last depth of one topic.

    Strings are taken as the members of that value (``QosSpec('reliable', 'volatile', 10)``);
    a member compares and prints as its string.
    """

    reliability: Reliability
    durability: Durability
    depth: int

    def __post_init__(self) -> None:
        object.__setattr__(self, 'reliability', Reliability(self.reliability))
        object.__setattr__(self, 'durability', Durability(self.durability))


#: Sensor-data QoS as vrpn_mocap offers it (best effort, volatile, keep last 5).
SENSOR_DATA = QosSpec(Reliability.BEST_EFFORT, Durability.VOLATILE, 5)
RELIABLE = QosSpec(Reliability.RELIABLE, Durability.VOLATILE, 10)
#: Goals: reliable, transient local, depth 1 (a late subscriber gets the last goal).
LATCHED = QosSpec(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, 1)
#: /tf as tf2's broadcasters offer it (reliable, volatile, keep last 100).
TF = QosSpec(Reliability.RELIABLE, Durability.VOLATILE, 100)
#: lockstep reports: reliable, keep last 100 (every node's reports share the topic's one
#: instance in a reader's history, so it must hold a burst of them until the plant takes them)
LOCKSTEP = QosSpec(Reliability.RELIABLE, Durability.VOLATILE, 100)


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
    # what 3D viewers draw (the viz node; fts-sim --mcap writes the same)
    Topic('/tf', 'tf2_msgs/msg/TFMessage', TF),
    Topic('/fts/viz/markers', 'visualization_msgs/msg/MarkerArray', RELIABLE),
    Topic('/fts/viz/path', 'nav_msgs/msg/Path', RELIABLE),
    Topic('/fts/viz/payload_path', 'nav_msgs/msg/Path', RELIABLE),
    Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', RELIABLE),
    # internal: the MAVLink bridge says whether the vehicle is armed and in OFFBOARD
    Topic('/fts/vehicle/offboard_active', 'std_msgs/msg/Bool', RELIABLE),
    # internal: the flight controller's attitude estimate (ATTITUDE_QUATERNION), ENU/FLU
    Topic('/fts/vehicle/attitude', 'geometry_msgs/msg/QuaternionStamped', SENSOR_DATA),
    # the flight phase of the controller (idle, takeoff, mission, landing, landed, abort)
    Topic('/fts/flight/phase', 'std_msgs/msg/String', LATCHED),
    # the last pre-flight check's table as JSON (fts-bringup's and fts-preflight's)
    Topic('/fts/preflight/report', 'std_msgs/msg/String', LATCHED),
    # simulated time: the simulated plant publishes it instant by instant (``--clock sim``)
    Topic('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE),
    # internal: each node's lockstep report (core/lockstep.py): the time it took, its counts
    Topic('/fts/lockstep', 'diagnostic_msgs/msg/DiagnosticStatus', LOCKSTEP),
]}
