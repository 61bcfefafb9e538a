"""Round trips through every ROS adapter, via real CDR serialisation."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from fts_aerial.core.controllers import ControlOutput
from fts_aerial.core.plant import PlantState
from fts_aerial.core.so3 import exp_so3, rot_to_quat
from msg_adapters import ros


def _cdr(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_time_round_trip():
    for ns in [0, 1, 999_999_999, 1_000_000_000, 1_733_000_000_123_456_789]:
        assert ros.time_to_ns(_cdr(ros.ns_to_time(ns))) == ns


def test_pose_round_trip():
    q = rot_to_quat(exp_so3(np.array([0.1, -0.4, 2.0])))
    stamp, p, q2 = ros.pose_from_msg(_cdr(ros.pose_msg(123, [1.0, -2.0, 3.5], q)))
    assert stamp == 123
    np.testing.assert_allclose(p, [1.0, -2.0, 3.5])
    np.testing.assert_allclose(q2, q)


def test_odom_twist_is_in_the_body_frame():
    rot = exp_so3(np.array([0.0, 0.0, np.pi / 2]))  # yaw 90 deg: body x = world y
    st = PlantState(position=np.array([1, 2, 3.0]), velocity=np.array([0.0, 1.0, 0.0]),
                    rotation=rot, angular_velocity=np.array([0.1, 0.2, 0.3]))
    msg = _cdr(ros.odom_msg(5, st))
    assert msg.header.frame_id == 'world' and msg.child_frame_id == 'base_link'
    assert msg.twist.twist.linear.x == pytest.approx(1.0)  # forward in the body
    stamp, back = ros.odom_from_msg(msg)
    np.testing.assert_allclose(back.velocity, st.velocity, atol=1e-12)
    np.testing.assert_allclose(back.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(back.angular_velocity, st.angular_velocity)


def test_swing_round_trip_and_layout_check():
    msg = _cdr(ros.swing_msg(7, [0.1, -0.2], [0.3, 0.4]))
    assert list(msg.name) == ['theta_x', 'theta_y']
    stamp, th, w = ros.swing_from_msg(msg)
    np.testing.assert_allclose(th, [0.1, -0.2])
    np.testing.assert_allclose(w, [0.3, 0.4])
    msg.name = ['a', 'b']
    with pytest.raises(ros.AdapterError):
        ros.swing_from_msg(msg)


def test_cmd_round_trip():
    rd = exp_so3(np.array([0.05, -0.1, 0.3]))
    out = ControlOutput(thrust_n=7.1, torque_nm=np.array([0.01, -0.02, 0.003]),
                        rotation_desired=rd, angular_velocity_desired=np.array([0.1, 0.0, -0.2]),
                        virtual_goal_m=np.array([0.5, 0.3, 1.5]),
                        force_disturbance_hat_n=np.zeros(3),
                        torque_disturbance_hat_nm=np.zeros(3), f_gamma_n=np.zeros(3))
    msg = _cdr(ros.cmd_msg(42, out))
    assert list(msg.joint_names) == ['base_link']
    assert msg.wrench[0].force.x == 0.0 and msg.wrench[0].force.y == 0.0
    cmd = ros.cmd_from_msg(msg)
    assert cmd.stamp_ns == 42 and cmd.thrust_n == pytest.approx(7.1)
    np.testing.assert_allclose(cmd.rotation_desired, rd, atol=1e-12)
    np.testing.assert_allclose(cmd.torque_nm, out.torque_nm)
    np.testing.assert_allclose(cmd.angular_velocity_desired, out.angular_velocity_desired)
    np.testing.assert_allclose(cmd.virtual_goal_m, out.virtual_goal_m)
    msg.wrench = []
    with pytest.raises(ros.AdapterError):
        ros.cmd_from_msg(msg)


def test_goal_vector_imu_array_round_trips():
    s, g, f = ros.goal_from_msg(_cdr(ros.goal_msg(9, [1, 2, 3])))
    assert (s, f) == (9, 'world') and list(g) == [1, 2, 3]
    s, v, f = ros.vector3_from_msg(_cdr(ros.vector3_msg(3, 'base_link', [0.1, 0.2, 0.3])))
    assert f == 'base_link' and list(v) == [0.1, 0.2, 0.3]
    s, q = ros.attitude_from_msg(_cdr(ros.attitude_msg(6, [0.5, 0.5, -0.5, 0.5])))
    assert s == 6 and list(q) == [0.5, 0.5, -0.5, 0.5]
    s, w, q = ros.imu_from_msg(_cdr(ros.imu_msg(4, [1, 2, 3])))
    assert q is None and list(w) == [1, 2, 3]
    s, w, q = ros.imu_from_msg(_cdr(ros.imu_msg(4, [1, 2, 3], [1, 0, 0, 0])))
    assert list(q) == [1, 0, 0, 0]
    np.testing.assert_allclose(ros.float_array_from_msg(_cdr(ros.float_array_msg([1, 0.5]))),
                               [1, 0.5])
    diag = _cdr(ros.diagnostics_msg(1, [('fts/x', 2, 'bad', {'rate_hz': 99.5})]))
    assert diag.status[0].level == b'\x02' and diag.status[0].values[0].value == '99.5'
