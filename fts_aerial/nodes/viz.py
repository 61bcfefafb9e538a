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
``rate_hz``, ``path_rate_hz`` (5: the tracks change slowly and are the largest messages),
``fence_min_m``, ``fence_max_m`` (fts-bringup passes the controller's geofence),
``track_poses``, ``force_scale_m_per_n``; strict, like every node's.
"""

from __future__ import annotations

import math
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
from fts_aerial.nodes.clock import clock_s
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter
from fts_aerial.nodes.entry import run
from fts_aerial.nodes.inputs import CdrInputs
from fts_aerial.nodes.params import node_parameters
from fts_aerial.nodes.qos import topic_qos
from msg_adapters import cdr, ros
from msg_adapters.viz import VIZ_TOPICS, viz_payloads

__all__ = ['VizNode', 'viz_config', 'main']


def viz_config(params: NodeParameters) -> tuple[VizParams, float, float]:
    """(what the scene is drawn with, the publishing rate, the tracks' rate [Hz]) (strict)."""
    source = params.source
    vehicle = vehicle_from_mapping(params.section('vehicle'), source)
    f = params.fields(('rate_hz', 'path_rate_hz', 'fence_min_m', 'fence_max_m', 'track_poses',
                       'force_scale_m_per_n'))
    rate = f.number('rate_hz', positive=True, maximum=200.0) if f.has('rate_hz') else 30.0
    path_rate = f.number('path_rate_hz', positive=True, maximum=rate) \
        if f.has('path_rate_hz') else min(5.0, rate)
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
                     force_scale_m_per_n=scale, track_poses=poses), rate, path_rate


class VizNode(Node):
    """State topics in (polled at the viewer's rate), the viewer's topics out at ``rate_hz``."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        super().__init__('viz', namespace='/fts')
        params, rate, path_rate = viz_config(node_parameters(self, args))
        self.scene = VizScene(params)
        self.rate_hz, self.path_rate_hz = rate, path_rate
        self.frames = RateMeter(clock_s(self))
        self._pubs = {t: self.create_publisher(_type(t), t, topic_qos(t)) for t in VIZ_TOPICS}
        # polled, never waking the node: each topic is read when a frame is drawn, its newest
        # message used (a 100 Hz stream costs a decode, not a wake-up)
        self.inputs = CdrInputs(self)
        polled = self.inputs.polled
        self._polled = [
            (polled(Odometry, t, cdr.odom_parts_from_cdr, topic_qos(t)), fn)
            for t, fn in (('/fts/state/odom', self._pose(False)),
                          ('/sim/truth/odom', self._pose(True)))] + [
            (polled(JointState, t, cdr.swing_cable_from_cdr, topic_qos(t)), fn)
            for t, fn in (('/fts/state/swing', self._swing(False)),
                          ('/sim/truth/swing', self._swing(True)))] + [
            (polled(Vector3Stamped, t, cdr.vector3_from_cdr, topic_qos(t)), fn)
            for t, fn in (('/fts/disturbance/force', self._force(False)),
                          ('/sim/truth/disturbance/force', self._force(True)))] + [
            (polled(Float64MultiArray, '/sim/rotor_health', cdr.float_array_from_cdr,
                    topic_qos('/sim/rotor_health')), self._health)]
        self.create_subscription(PointStamped, '/fts/goal', self._goal, topic_qos('/fts/goal'))
        self.create_timer(1.0 / rate, self._publish)
        self._path_every = max(1, round(rate / path_rate))
        self._drawn = 0
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(f'drawing at {rate:g} Hz (the tracks at {path_rate:g} Hz) on '
                               f'{", ".join(VIZ_TOPICS)}')

    # inputs -------------------------------------------------------------------------------------
    def _pose(self, truth: bool) -> Any:
        def take(value: Any) -> None:
            stamp, state = value
            self.scene.set_pose(stamp, state.position, rot_to_quat(state.rotation),
                                truth=truth)
        return take

    def _swing(self, truth: bool) -> Any:
        def take(value: Any) -> None:
            self.scene.set_swing(value[1], value[3], truth=truth)
        return take

    def _force(self, truth: bool) -> Any:
        def take(value: Any) -> None:
            vec = (float(value[1][0]), float(value[1][1]), float(value[1][2]))
            if truth:
                self.scene.force_true_n = vec
            else:
                self.scene.force_hat_n = vec
        return take

    def _health(self, zeta: Any) -> None:
        if len(zeta) == 4:
            self.scene.health = (float(zeta[0]), float(zeta[1]), float(zeta[2]), float(zeta[3]))

    def _goal(self, msg: PointStamped) -> None:
        try:
            _, goal, _ = ros.goal_from_msg(msg)
        except ros.AdapterError:
            return  # the controller refuses it and says why
        if all(math.isfinite(v) for v in goal):
            self.scene.goal_m = (float(goal[0]), float(goal[1]), float(goal[2]))

    # output -------------------------------------------------------------------------------------
    def _publish(self) -> None:
        for sub, take in self._polled:
            values = sub.take_all()
            if values:
                take(values[-1])
        frame = self.scene.frame()
        if frame is None:
            return
        paths = self._drawn % self._path_every == 0
        self._drawn += 1
        for topic, payload in viz_payloads(frame, paths=paths):
            self._pubs[topic].publish(payload)
        self.frames.tick()

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        drawing = self.scene.has_pose
        return (0 if drawing else 1, 'drawing' if drawing else 'waiting for the first pose',
                {'rate_hz': self.rate_hz, 'frame_rate_hz': round(self.frames.rate_hz(), 1),
                 'frames': self.frames.total, 'rejected': self.inputs.total_rejected})


def _type(topic: str) -> Any:
    from fts_aerial.nodes.qos import message_type
    from fts_aerial.topics import TOPICS
    return message_type(TOPICS[topic].type_name)


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial viz``."""
    return run(VizNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
