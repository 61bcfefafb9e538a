"""``viz`` node: the flight as RViz 2, Foxglove and Lichtblick draw it, at a viewer's rate.

Thin: the estimator's and (when the plant is simulated) the truth topics in, through
``msg_adapters``, into :class:`fts_aerial.core.viz.VizScene`; at ``rate_hz`` (30) the scene's
frame out, through :func:`msg_adapters.viz.viz_messages`, on ``/tf`` (``world -> base_link``,
``world -> payload``, ``truth/...`` beside them, an identity ``map -> world``),
``/fts/viz/markers`` (cable, payload, rotors coloured by health, arms, goal, geofence, the
FTDO's force estimate and the true one), ``/fts/viz/path`` and ``/fts/viz/payload_path``. A
node of its own, off the control path: it runs under the normal scheduler, subscribes at the
state's rate and publishes at the viewer's, so the control path's processes do no drawing;
nothing is published before the first pose.

Parameters: the vehicle file's ``vehicle`` section (arm, propeller radius, cable length) and
``rate_hz``, ``fence_min_m``, ``fence_max_m`` (fts-bringup passes the controller's geofence),
``track_poses``, ``force_scale_m_per_n``; strict, like every node's.
"""

from __future__ import annotations

from typing import Any, Sequence

from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import ParamsError, vehicle_from_mapping
from fts_aerial.core.vec3 import rot_to_quat
from fts_aerial.core.viz import VizParams, VizScene
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter
from fts_aerial.nodes.entry import run
from fts_aerial.nodes.params import node_parameters
from fts_aerial.nodes.qos import topic_qos
from msg_adapters import ros
from msg_adapters.viz import VIZ_TOPICS, viz_messages

__all__ = ['VizNode', 'viz_config', 'main']


def viz_config(params: NodeParameters) -> tuple[VizParams, float]:
    """(what the scene is drawn with, the publishing rate [Hz]) (strict; ParamsError)."""
    source = params.source
    vehicle = vehicle_from_mapping(params.section('vehicle'), source)
    f = params.fields(('rate_hz', 'fence_min_m', 'fence_max_m', 'track_poses',
                       'force_scale_m_per_n'))
    rate = f.number('rate_hz', positive=True, maximum=200.0) if f.has('rate_hz') else 30.0
    lo = tuple(f.vector('fence_min_m', 3)) if f.has('fence_min_m') else (-5.0, -5.0, 0.0)
    hi = tuple(f.vector('fence_max_m', 3)) if f.has('fence_max_m') else (5.0, 5.0, 4.0)
    if any(a >= b for a, b in zip(lo, hi)):
        raise ParamsError(source, 'fence_max_m', 'must exceed fence_min_m on every axis')
    poses = int(f.number('track_poses', minimum=2, maximum=100000)) \
        if f.has('track_poses') else 600
    scale = f.number('force_scale_m_per_n', positive=True, maximum=10.0) \
        if f.has('force_scale_m_per_n') else 0.1
    f.finish()
    params.finish()
    radius = vehicle.propeller_radius_m if vehicle.propeller_radius_m is not None else 0.12
    return VizParams(vehicle.arm_length_m, radius, vehicle.cable_length_m,
                     (float(lo[0]), float(lo[1]), float(lo[2])),
                     (float(hi[0]), float(hi[1]), float(hi[2])),
                     force_scale_m_per_n=scale, track_poses=poses), rate


class VizNode(Node):
    """State topics in, the viewer's topics out at ``rate_hz``."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        super().__init__('viz', namespace='/fts')
        params, rate = viz_config(node_parameters(self, args))
        self.scene = VizScene(params)
        self.rate_hz = rate
        self.rejected = 0
        self.frames = RateMeter()
        self._pubs = {t: self.create_publisher(_type(t), t, topic_qos(t)) for t in VIZ_TOPICS}
        sub = self.create_subscription
        sub(Odometry, '/fts/state/odom', lambda m: self._odom(m, False),
            topic_qos('/fts/state/odom'))
        sub(Odometry, '/sim/truth/odom', lambda m: self._odom(m, True),
            topic_qos('/sim/truth/odom'))
        sub(JointState, '/fts/state/swing', lambda m: self._swing(m, False),
            topic_qos('/fts/state/swing'))
        sub(JointState, '/sim/truth/swing', lambda m: self._swing(m, True),
            topic_qos('/sim/truth/swing'))
        sub(PointStamped, '/fts/goal', self._goal, topic_qos('/fts/goal'))
        sub(Vector3Stamped, '/fts/disturbance/force', lambda m: self._force(m, False),
            topic_qos('/fts/disturbance/force'))
        sub(Vector3Stamped, '/sim/truth/disturbance/force', lambda m: self._force(m, True),
            topic_qos('/sim/truth/disturbance/force'))
        sub(Float64MultiArray, '/sim/rotor_health', self._health, topic_qos('/sim/rotor_health'))
        self.create_timer(1.0 / rate, self._publish)
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(f'drawing at {rate:g} Hz on {", ".join(VIZ_TOPICS)}')

    # inputs (a message that does not convert is counted and dropped) ----------------------------
    def _take(self, fn: Any) -> None:
        try:
            fn()
        except (ros.AdapterError, ValueError, IndexError) as exc:
            self.rejected += 1
            if self.rejected == 1:
                self.get_logger().warning(f'a message was rejected: {exc}')

    def _odom(self, msg: Odometry, truth: bool) -> None:
        def take() -> None:
            stamp, state = ros.odom_parts_from_msg(msg)
            self.scene.set_pose(stamp, state.position, rot_to_quat(state.rotation),
                                truth=truth)
        self._take(take)

    def _swing(self, msg: JointState, truth: bool) -> None:
        def take() -> None:
            _, swing, _, cable = ros.swing_cable_from_msg(msg)
            self.scene.set_swing(swing, cable, truth=truth)
        self._take(take)

    def _goal(self, msg: PointStamped) -> None:
        def take() -> None:
            _, goal, _ = ros.goal_from_msg(msg)
            if all(v == v for v in goal):  # a NaN goal is the controller's to refuse
                self.scene.goal_m = (float(goal[0]), float(goal[1]), float(goal[2]))
        self._take(take)

    def _force(self, msg: Vector3Stamped, truth: bool) -> None:
        def take() -> None:
            _, vec, _ = ros.vector3_from_msg(msg)
            value = (float(vec[0]), float(vec[1]), float(vec[2]))
            if truth:
                self.scene.force_true_n = value
            else:
                self.scene.force_hat_n = value
        self._take(take)

    def _health(self, msg: Float64MultiArray) -> None:
        def take() -> None:
            zeta = ros.float_array_from_msg(msg)
            if len(zeta) == 4:
                self.scene.health = (float(zeta[0]), float(zeta[1]), float(zeta[2]),
                                     float(zeta[3]))
        self._take(take)

    # output -------------------------------------------------------------------------------------
    def _publish(self) -> None:
        frame = self.scene.frame()
        if frame is None:
            return
        for topic, msg in viz_messages(frame):
            self._pubs[topic].publish(msg)
        self.frames.tick()

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        drawing = self.scene.has_pose
        return (0 if drawing else 1, 'drawing' if drawing else 'waiting for the first pose',
                {'rate_hz': self.rate_hz, 'frame_rate_hz': round(self.frames.rate_hz(), 1),
                 'frames': self.frames.total, 'rejected': self.rejected})


def _type(topic: str) -> Any:
    from fts_aerial.nodes.qos import message_type
    from fts_aerial.topics import TOPICS
    return message_type(TOPICS[topic].type_name)


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial viz``."""
    return run(VizNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
