"""An offline run as a bag of ROS 2 messages, with the topic contract (docs/design.md section 4).

The run is a :class:`fts_aerial.sim.runner.SimLog`. The live graph and the offline simulator
so produce the same kind of bag. The messages are built by ``msg_adapters`` (the one place that
knows their layouts), imported when a bag is written: the rest of the simulator loads no ROS.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fts_aerial.bag.writer import BagWriter
from fts_aerial.core import vec3
from fts_aerial.core.controllers import ControlOutput
from fts_aerial.core.plant import PlantState
from fts_aerial.core.scenario import Scenario
from fts_aerial.core.vec3 import rot_to_quat
from fts_aerial.core.viz import VizParams, VizScene
from fts_aerial.sim.runner import SimLog
from fts_aerial.topics import TOPICS

__all__ = ['write_sim_bag', 'VIZ_PERIOD_NS']

#: the viz topics' period in an offline bag, as the viz node's default rate (30 Hz) [ns]
VIZ_PERIOD_NS = 33_333_333


def _scene(scenario: Scenario) -> VizScene:
    """The viz node's scene for ``scenario``'s vehicle, fence and goal."""
    veh, sup = scenario.vehicle, scenario.supervisor
    lo = sup.fence_min_m if sup is not None else (-5.0, -5.0, 0.0)
    hi = sup.fence_max_m if sup is not None else (5.0, 5.0, 4.0)
    radius = veh.propeller_radius_m if veh.propeller_radius_m is not None else 0.12
    scene = VizScene(VizParams(veh.arm_length_m, radius, veh.cable_length_m, vec3.vec(lo),
                               vec3.vec(hi)))
    scene.goal_m = vec3.vec(scenario.goal_m)
    return scene


def write_sim_bag(path: str | Path, log: SimLog, scenario: Scenario,
                  extra_metadata: dict[str, Any] | None = None) -> dict[str, int]:
    """Write ``log`` to ``path``; returns the message count per topic."""
    from rclpy.serialization import serialize_message

    from msg_adapters import cdr, ros
    from msg_adapters.viz import viz_payloads
    latency_ns = int(round(scenario.mocap.latency_s * 1e9))
    scene = _scene(scenario)
    next_viz, viz_k = 0, 0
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
            # what the viz node draws, at its rate, from the same state
            quat = rot_to_quat(vec3.mat(a['rotation'][k]))
            scene.set_pose(est_ns, est.position, quat)
            scene.set_swing(est.swing, None)
            scene.set_pose(t_ns, truth.position, quat, truth=True)
            payload = a['payload_position_m'][k]
            scene.set_swing(truth.swing, (float(np.linalg.norm(payload - truth.position)),
                                          float(payload[2])), truth=True)
            scene.force_hat_n = vec3.vec(a['force_hat_n'][k])
            scene.force_true_n = vec3.vec(a['force_true_n'][k])
            zeta = a['zeta_f'][k]
            scene.health = (float(zeta[0]), float(zeta[1]), float(zeta[2]), float(zeta[3]))
            if t_ns >= next_viz:
                frame = scene.frame()
                if frame is not None:  # the tracks at the node's default 5 Hz
                    for name, payload in viz_payloads(frame, paths=viz_k % 6 == 0):
                        bag.write(name, payload, t_ns)
                    viz_k += 1
                while next_viz <= t_ns:  # on the viewer's grid: 30 Hz on average
                    next_viz += VIZ_PERIOD_NS
        meta: dict[str, Any] = {
            'scenario': scenario.name, 'controller': log.controller,
            'source': 'fts-sim', 'scenario_file': scenario.source, 'start_ns': 0,
            'wall_time_s': log.wall_time_s,
            'damage': [{'stamp_ns': int(round(d.time_s * 1e9)), 'rotor': d.rotor,
                        'fraction': d.fraction} for d in scenario.damage],
            'goal_m': list(scenario.goal_m),
            'crash': None if log.crash is None else {
                'time_s': log.crash.time_s, 'speed_m_s': log.crash.speed_m_s,
                'vertical_speed_m_s': log.crash.vertical_speed_m_s}}
        meta.update(extra_metadata or {})
        bag.add_metadata('fts_aerial', meta)
        counts = dict(bag.counts)
    return counts
