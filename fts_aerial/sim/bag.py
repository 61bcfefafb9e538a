"""An offline run as a bag of ROS 2 messages, with the topic contract (docs/design.md section 4).

The run is a :class:`fts_aerial.sim.runner.SimLog`. The live graph and the offline simulator
so produce the same kind of bag. The messages are built by ``msg_adapters`` (the one place that
knows their layouts), imported when a bag is written: the rest of the simulator loads no ROS.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fts_aerial.bag.writer import BagWriter
from fts_aerial.core.controllers import ControlOutput
from fts_aerial.core.plant import PlantState
from fts_aerial.core.scenario import Scenario
from fts_aerial.sim.runner import SimLog
from fts_aerial.topics import TOPICS

__all__ = ['write_sim_bag']


def write_sim_bag(path: str | Path, log: SimLog, scenario: Scenario,
                  extra_metadata: dict[str, Any] | None = None) -> dict[str, int]:
    """Write ``log`` to ``path``; returns the message count per topic."""
    from rclpy.serialization import serialize_message

    from msg_adapters import cdr, ros
    latency_ns = int(round(scenario.mocap.latency_s * 1e9))
    with BagWriter(path) as bag:
        for t in TOPICS.values():
            if t.name != '/diagnostics':
                bag.add_topic(t.name, t.type_name, t.qos)

        def put(name: str, msg: Any, log_time_ns: int) -> None:
            bag.write(name, serialize_message(msg), log_time_ns)

        a = log.arrays()
        # the goal is latched before the first control step
        put('/fts/goal', ros.goal_msg(0, scenario.goal_m), 0)
        mocap = iter(log.mocap)
        pending = next(mocap, None)
        imu = iter(log.imu)
        report = next(imu, None)
        for k, t_ns in enumerate(log.stamp_ns):
            while report is not None and report[0] <= t_ns:  # the reports at their frames
                put('/fts/imu', ros.imu_msg(report[0], report[1], None, report[2]), report[0])
                report = next(imu, None)
            while pending is not None and pending.stamp_ns + latency_ns <= t_ns:
                at = pending.stamp_ns + latency_ns
                put('/mocap/quad/pose', ros.pose_msg(pending.stamp_ns, pending.quad_position_m,
                                                     pending.quad_quaternion_wxyz), at)
                if pending.payload_position_m is not None:  # not occluded
                    put('/mocap/payload/pose', ros.pose_msg(pending.stamp_ns,
                                                            pending.payload_position_m,
                                                            (1.0, 0.0, 0.0, 0.0)), at)
                pending = next(mocap, None)
            est_ns = int(a['est_stamp_ns'][k])
            truth = PlantState(position=a['position_m'][k], velocity=a['velocity_m_s'][k],
                               swing=a['swing_rad'][k], swing_rate=a['swing_rate_rad_s'][k],
                               rotation=a['rotation'][k],
                               angular_velocity=a['angular_velocity_rad_s'][k])
            est = PlantState(position=a['est_position_m'][k], velocity=a['est_velocity_m_s'][k],
                             swing=a['est_swing_rad'][k], swing_rate=a['est_swing_rate_rad_s'][k],
                             rotation=a['rotation'][k],
                             angular_velocity=a['angular_velocity_rad_s'][k])
            cmd = ControlOutput(
                thrust_n=float(a['thrust_n'][k]), torque_nm=a['torque_nm'][k],
                rotation_desired=a['rotation_desired'][k],
                angular_velocity_desired=a['angular_velocity_desired_rad_s'][k],
                virtual_goal_m=a['virtual_goal_m'][k], force_disturbance_hat_n=a['force_hat_n'][k],
                torque_disturbance_hat_nm=a['torque_hat_nm'][k], f_gamma_n=a['force_hat_n'][k])
            put('/fts/state/odom', ros.odom_msg(est_ns, est), t_ns)
            # JointState through cdr.py, as the nodes publish it: rclpy's serializer pads it
            # with 4 bytes that rosbags refuses (msg_adapters/cdr.py's module doc)
            bag.write('/fts/state/swing', cdr.swing_cdr(est_ns, est.swing, est.swing_rate), t_ns)
            put('/fts/cmd', ros.cmd_msg(est_ns, cmd), t_ns)
            put('/fts/disturbance/force', ros.vector3_msg(est_ns, ros.WORLD_FRAME,
                                                          cmd.force_disturbance_hat_n), t_ns)
            put('/fts/disturbance/torque', ros.vector3_msg(est_ns, ros.BODY_FRAME,
                                                           cmd.torque_disturbance_hat_nm), t_ns)
            put('/sim/truth/odom', ros.odom_msg(t_ns, truth), t_ns)
            bag.write('/sim/truth/swing', cdr.swing_cdr(t_ns, truth.swing, truth.swing_rate), t_ns)
            put('/sim/truth/disturbance/force', ros.vector3_msg(t_ns, ros.WORLD_FRAME,
                                                                a['force_true_n'][k]), t_ns)
            put('/sim/truth/disturbance/torque', ros.vector3_msg(t_ns, ros.BODY_FRAME,
                                                                 a['torque_true_nm'][k]), t_ns)
            put('/sim/rotor_health', ros.float_array_msg(a['zeta_f'][k], 'zeta_f'), t_ns)
            put('/sim/motor_speeds', ros.float_array_msg(a['motor_speeds_rad_s'][k],
                                                         'motor_speed_rad_s'), t_ns)
        meta: dict[str, Any] = {
            'scenario': scenario.name, 'controller': log.controller,
            'source': 'fts-sim', 'scenario_file': scenario.source, 'start_ns': 0,
            'wall_time_s': log.wall_time_s,
            'damage': [{'stamp_ns': int(round(d.time_s * 1e9)), 'rotor': d.rotor,
                        'fraction': d.fraction} for d in scenario.damage],
            'goal_m': list(scenario.goal_m)}
        meta.update(extra_metadata or {})
        bag.add_metadata('fts_aerial', meta)
        counts = dict(bag.counts)
    return counts
