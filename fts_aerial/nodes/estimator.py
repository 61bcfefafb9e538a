"""``estimator`` node: mocap (quad pose, payload marker) and gyro -> /fts/state/odom, swing.

Thin: messages in through ``msg_adapters`` (taken and published as CDR, ``msg_adapters.cdr``),
the core's estimator, messages out. ``estimator.kind`` chooses it (docs/estimation.md):

- ``alpha_beta`` (:class:`fts_aerial.core.estimator.Estimator`): it publishes on each accepted
  quad pose, with that pose's stamp, so it stops by itself when the quad pose goes stale;
- ``fusing`` (:class:`fts_aerial.core.fusion.FusingEstimator`): it publishes on each
  ``/fts/imu`` report, with the report's stamp (the state propagated from the IMU), fuses
  each mocap frame (the quad pose with the payload marker of its stamp) at its capture time,
  and stops while no frame was fused for the coast timeout; the odometry carries the
  position's and velocity's covariance.

The swing is published while it is measured or predicted (through an occlusion) and withheld
once it is lost. The swing carries the cable status too (joints ``cable_length``, the measured
|gamma_p - gamma| [m], and ``payload_height``, the payload's z [m], both of the last paired
payload sample): the controller's flight phases read it; a slack cable is flagged, not rejected.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from fts_aerial.core.estimator import (Estimator, EstimatorOutput, EstimatorParams, Rejection,
                                       SwingStatus, estimator_params_from_mapping)
from fts_aerial.core.fusion import FusingEstimator
from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import vehicle_from_mapping
from fts_aerial.nodes.clock import clock_s, now_ns
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter, WindowStats
from fts_aerial.nodes.entry import run
from fts_aerial.nodes.inputs import CdrInputs
from fts_aerial.nodes.lockstep import sim_time
from fts_aerial.nodes.params import node_parameters
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import cdr

__all__ = ['EstimatorNode', 'estimator_config', 'main']


def estimator_config(params: NodeParameters) -> EstimatorParams:
    """The estimator's settings from ``vehicle.*`` and ``estimator.*`` (strict).

    Of the vehicle it uses the cable length l (the whole section is checked); the estimator's
    filters and timeouts each have a documented default
    (:class:`fts_aerial.core.estimator.EstimatorParams`).
    """
    vehicle = vehicle_from_mapping(params.section('vehicle'), params.source)
    mapping = params.section('estimator') if params.has('estimator') else {}
    out = estimator_params_from_mapping(mapping, vehicle.cable_length_m, params.source,
                                        vehicle.gravity_m_s2)
    params.finish()
    return out


class EstimatorNode(Node):
    """Mocap-to-state estimator."""

    #: on simulated time it answers in lockstep (fts_aerial.nodes.lockstep)
    LOCKSTEP = True

    def __init__(self, args: Sequence[str] = ()) -> None:
        # no parameter services: parameters come from the files at start, and six fewer
        # entities in the wait set take a millisecond off the p99 latency of this hop
        super().__init__('estimator', namespace='/fts', start_parameter_services=False)
        params = estimator_config(node_parameters(self, args))
        self.core = Estimator(params)
        self.fusing = FusingEstimator(params) if params.kind == 'fusing' else None
        self.trace = StageTrace('estimator')
        self._odom_pub = self.create_publisher(Odometry, '/fts/state/odom',
                                               topic_qos('/fts/state/odom'))
        self._swing_pub = self.create_publisher(JointState, '/fts/state/swing',
                                                topic_qos('/fts/state/swing'))
        # the gyro is read when a quad pose comes (it only matters then), so it does not wake
        # the node; created in this order so that, when a frame's payload and quad pose are
        # ready together, the executor takes the payload before the quad pose that triggers
        # the output
        self._inputs = CdrInputs(self, buffered=sim_time(self))
        self._imu_in = RateMeter(clock_s(self))
        # fusing: the payload sample waiting for the quad pose of its frame (stamp, position)
        self._payload_wait: tuple[int, Any] | None = None
        self._unpaired_payload = 0
        self._last_out_ns = -1  # fusing: the stamp of the last state published
        if self.fusing is None:
            self._imu_sub = self._inputs.polled(Imu, '/fts/imu', cdr.imu_from_cdr,
                                                topic_qos('/fts/imu'))
        else:  # each report gives a state
            self._inputs.subscribe(Imu, '/fts/imu', cdr.imu_force_from_cdr, self._on_imu,
                                   topic_qos('/fts/imu'))
        self._inputs.subscribe(PoseStamped, '/mocap/payload/pose', cdr.pose_from_cdr,
                               self._on_payload, topic_qos('/mocap/payload/pose'))
        self._inputs.subscribe(PoseStamped, '/mocap/quad/pose', cdr.pose_from_cdr,
                               self._on_quad, topic_qos('/mocap/quad/pose'))
        self._in = RateMeter(clock_s(self))
        self._out = RateMeter(clock_s(self))
        self._status = SwingStatus.LOST
        self._slack = False
        self._slack_reported = False
        self._latency_ms = WindowStats()
        self._position = [float('nan')] * 3
        self._swing_deg = [float('nan')] * 2
        self._swing_max_deg = [0.0, 0.0]
        self._lost_reported = False
        self._cable_length_m: float | None = None
        self._payload_m: list[float] | None = None
        Diagnostics(self, self._diagnostics)

    def _on_payload(self, pose: tuple[int, Any, Any]) -> None:
        stamp, position, _ = pose
        self.trace.mark('payload_rx', stamp)
        if self.fusing is not None:
            if self._payload_wait is not None:
                self._unpaired_payload += 1  # no quad pose came for the one before
            self._payload_wait = (stamp, position)
            return
        self.core.add_payload(stamp, position)

    def _on_imu(self, report: tuple[int, Any, Any]) -> None:
        """Fusing: an IMU report gives the state at its stamp."""
        assert self.fusing is not None
        stamp, omega, force = report
        self.trace.mark('imu_rx', stamp)
        self._imu_in.tick()
        out = self.fusing.add_imu(stamp, omega, force)
        if out is not None and out.stamp_ns > self._last_out_ns:
            self._last_out_ns = out.stamp_ns
            self._publish(out.stamp_ns, out)

    def _on_quad(self, pose: tuple[int, Any, Any]) -> None:
        self._in.tick()
        stamp, position, quat = pose
        self.trace.mark('quad_rx', stamp)
        if self.fusing is not None:
            payload = None
            wait = self._payload_wait
            if wait is not None and abs(wait[0] - stamp) * 1e-9 <= \
                    self.core.params.pairing_tolerance_s:
                payload, self._payload_wait = wait[1], None
            elif wait is not None and wait[0] < stamp:
                self._payload_wait = None
                self._unpaired_payload += 1
            out = self.fusing.add_frame(stamp, position, quat, payload)
            if out is not None:  # no IMU stream: a state at each frame
                self._publish(stamp, out)
            return
        for t_imu, omega, _ in self._imu_sub.take_all():
            self.trace.mark('imu_rx', t_imu)
            self._imu_in.tick()
            self.core.add_gyro(t_imu, omega)
        out = self.core.add_quad_pose(stamp, position, quat)
        if out is None:
            return
        self._publish(stamp, out)

    def _publish(self, stamp: int, out: EstimatorOutput) -> None:
        """Publish a state (the swing while not lost, then the odometry) and keep its figures."""
        self._status = out.swing_status
        # both payloads first, then the two publications back to back: the controller, woken
        # by the swing, finds the odometry that triggers its update already there
        measured = out.swing_status is not SwingStatus.LOST
        state = out.floats
        payload = out.payload_position_m
        cable = None if payload is None else (out.cable_length_measured_m, payload[2])
        swing = cdr.swing_cdr(stamp, state.swing, state.swing_rate, cable) if measured \
            else None
        if self.fusing is not None:
            pose_cov, twist_cov = self.fusing.covariances()
            odom = cdr.odom_cdr(stamp, state, pose_cov, twist_cov)
        else:
            odom = cdr.odom_cdr(stamp, state)
        if swing is not None:
            self._swing_pub.publish(swing)
        self._odom_pub.publish(odom)
        self.trace.mark('state_published', stamp)
        if measured:
            self._lost_reported = False
            self._swing_deg = [math.degrees(a) for a in state.swing]
            self._swing_max_deg = [max(m, abs(a)) for m, a in
                                   zip(self._swing_max_deg, self._swing_deg)]
        elif not self._lost_reported:
            self.get_logger().warning('payload not seen for longer than the occlusion timeout:'
                                      ' swing reported lost')
            self._lost_reported = True
        self._latency_ms.add((now_ns(self) - stamp) * 1e-6)
        self._out.tick()
        self._position = list(state.position)
        if out.slack_cable and not self._slack_reported:
            self.get_logger().warning(
                f'slack cable: payload {out.cable_length_measured_m:.3f} m from the quad, '
                f'cable {self.core.params.cable_length_m:.3f} m (Assumption 2 broken)')
        self._slack = out.slack_cable
        self._slack_reported = out.slack_cable
        self._cable_length_m = out.cable_length_measured_m if measured else None
        self._payload_m = None if payload is None else list(payload)

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        rej = self.core.rejections
        level, text = 0, 'ok'
        if self._status is SwingStatus.LOST:
            level, text = 1, 'swing lost'
        if self._slack:
            level, text = 1, 'slack cable'
        stale = self.core.is_stale(now_ns(self)) if self.fusing is None else \
            self.fusing.is_stale(now_ns(self))
        if stale:
            level, text = 2, 'quad pose stale: no state published'
        swing_max, self._swing_max_deg = self._swing_max_deg, [0.0, 0.0]
        extra: dict[str, Any] = {'estimator_kind': self.core.params.kind,
                                 'imu_rate_hz': self._imu_in.rate_hz()}
        if self.fusing is not None:
            counts = self.fusing.counters
            rej = {Rejection.NON_FINITE: counts['rejected_non_finite'],
                   Rejection.NON_UNIT_QUATERNION: counts['rejected_non_unit_quaternion'],
                   Rejection.STAMP_NOT_INCREASING: counts['rejected_stamp_not_increasing']}
            pose_cov, twist_cov = self.fusing.covariances()
            extra.update({k: v for k, v in counts.items() if not k.startswith('rejected_')
                          and k != 'restarts_after_dropout'})
            extra['payload_unpaired'] = self._unpaired_payload
            extra['position_std_m'] = [round(math.sqrt(max(pose_cov[7 * i], 0.0)), 6)
                                       for i in range(3)]
            extra['position_std_max_m'] = max(extra['position_std_m'])
            extra['velocity_std_m_s'] = [round(math.sqrt(max(twist_cov[7 * i], 0.0)), 6)
                                         for i in range(3)]
            extra['swing_std_deg'] = round(math.degrees(self.fusing.swing_std_rad()), 4)
            extra['fusion_position_std_m'] = self.core.params.fusion.position_std_m
        restarts = self.core.restarts if self.fusing is None else \
            self.fusing.counters['restarts_after_dropout']
        return level, text, {
            **extra,
            'position_m': [round(v, 4) for v in self._position],
            'swing_deg': [round(v, 3) for v in self._swing_deg],
            'swing_max_deg': [round(v, 3) for v in swing_max],
            'quad_pose_rate_hz': self._in.rate_hz(), 'state_rate_hz': self._out.rate_hz(),
            'states_published': self._out.total, 'swing_status': self._status.value,
            'slack_cable': self._slack,
            'cable_length_m': None if self._cable_length_m is None
            else round(self._cable_length_m, 4),
            'payload_position_m': None if self._payload_m is None
            else [round(v, 4) for v in self._payload_m],
            **self._latency_ms.summary('latency_ms'),
            'rejected_non_finite': rej[Rejection.NON_FINITE],
            'rejected_non_unit_quaternion': rej[Rejection.NON_UNIT_QUATERNION],
            'rejected_stamp_not_increasing': rej[Rejection.STAMP_NOT_INCREASING],
            'rejected_malformed': self._inputs.total_rejected,
            'restarts_after_dropout': restarts,
            # the tracker, for the pre-flight check's mocap noise row
            'position_alpha': self.core.params.position_alpha,
            'position_beta': self.core.params.position_beta}


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial estimator``."""
    return run(EstimatorNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
