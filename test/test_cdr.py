"""The raw-CDR codec of the control-path messages against rclpy's own serialisation.

Each payload msg_adapters.cdr writes must deserialize, through the rmw, into the very message
msg_adapters.ros builds from the same numbers, and end where its data ends: byte for byte what
rosbags (an independent XCDR implementation) serializes for the message it decodes, so with no
trailing padding. Each payload the rmw writes must decode to what the ros adapters read from the
message.
"""

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from fts_aerial.core.controllers import ControlOutput
from fts_aerial.core.plant import PlantState
from fts_aerial.core.so3 import exp_so3, rot_to_quat
from msg_adapters import cdr, ros

STAMP = 1_733_000_000_123_456_789
RNG = np.random.default_rng(7)
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _rotation():
    return exp_so3(RNG.normal(size=3))


def _state():
    return PlantState(position=RNG.normal(size=3), velocity=RNG.normal(size=3),
                      rotation=_rotation(), angular_velocity=RNG.normal(size=3))


def _output():
    return ControlOutput(thrust_n=float(RNG.uniform(1, 20)), torque_nm=RNG.normal(size=3),
                         rotation_desired=_rotation(), angular_velocity_desired=RNG.normal(size=3),
                         virtual_goal_m=RNG.normal(size=3), force_disturbance_hat_n=np.zeros(3),
                         torque_disturbance_hat_nm=np.zeros(3), f_gamma_n=np.zeros(3))


def _type_name(msg):
    """``sensor_msgs/msg/JointState`` for a JointState."""
    return f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'


def _same_as_rclpy(payload, msg):
    """``payload`` carries ``msg`` for the rmw, and for rosbags with no byte to spare."""
    assert payload[:4] == cdr.CDR_LE
    assert deserialize_message(payload, type(msg)) == msg
    name = _type_name(msg)
    assert bytes(TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(payload, name), name)) \
        == payload
    # the rmw's own payload is as long, or 4 bytes longer where it pads after an empty float64[]
    assert len(serialize_message(msg)) - len(payload) in (0, 4)


def _both_ways(payload, msg):
    """After :func:`_same_as_rclpy`: our payload and the rmw's for ``msg``, to decode alike."""
    _same_as_rclpy(payload, msg)
    return payload, serialize_message(msg)


def _assert_tuples_equal(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y


@pytest.mark.parametrize('frame', ['world', 'map', '', 'mocap_frame_with_a_long_name'])
def test_pose_both_ways(frame):
    q = rot_to_quat(_rotation())
    p = RNG.normal(size=3)
    payload = cdr.pose_cdr(STAMP, p, q, frame)
    _same_as_rclpy(payload, ros.pose_msg(STAMP, p, q, frame))
    _assert_tuples_equal(cdr.pose_from_cdr(payload), ros.pose_from_msg(ros.pose_msg(STAMP, p, q)))
    rmw = serialize_message(ros.pose_msg(STAMP, p, q, frame))
    _assert_tuples_equal(cdr.pose_from_cdr(rmw), ros.pose_from_msg(ros.pose_msg(STAMP, p, q)))


@pytest.mark.parametrize('with_orientation', [True, False])
def test_imu_both_ways(with_orientation):
    q = rot_to_quat(_rotation()) if with_orientation else None
    w = RNG.normal(size=3)
    msg = ros.imu_msg(STAMP, w, q)
    for data in _both_ways(cdr.imu_cdr(STAMP, w, q), msg):
        _assert_tuples_equal(cdr.imu_from_cdr(data), ros.imu_from_msg(msg))
        assert (cdr.imu_from_cdr(data)[2] is None) == (q is None)


def test_odom_both_ways():
    st = _state()
    for data in _both_ways(cdr.odom_cdr(STAMP, st), ros.odom_msg(STAMP, st)):
        stamp, back = cdr.odom_from_cdr(data)
        assert stamp == STAMP
        np.testing.assert_allclose(back.position, st.position, rtol=0, atol=0)
        np.testing.assert_allclose(back.velocity, st.velocity, atol=1e-12)
        np.testing.assert_allclose(back.rotation, st.rotation, atol=1e-12)
        np.testing.assert_allclose(back.angular_velocity, st.angular_velocity, atol=0)


def test_swing_both_ways_and_any_joint_order():
    payload = cdr.swing_cdr(STAMP, [0.1, -0.2], [0.3, 0.4])
    msg = ros.swing_msg(STAMP, [0.1, -0.2], [0.3, 0.4])
    _same_as_rclpy(payload, msg)
    _assert_tuples_equal(cdr.swing_from_cdr(payload), ros.swing_from_msg(msg))
    # another publisher may name more joints, in another order, with effort
    msg.name = ['rope', 'theta_y', 'theta_x']
    msg.position = [9.0, -0.2, 0.1]
    msg.velocity = [9.0, 0.4, 0.3]
    msg.effort = [1.0, 2.0, 3.0]
    _assert_tuples_equal(cdr.swing_from_cdr(serialize_message(msg)), ros.swing_from_msg(msg))
    msg.name = ['a', 'b']
    with pytest.raises(ros.AdapterError, match='theta_x'):
        cdr.swing_from_cdr(serialize_message(msg))


def test_cmd_both_ways_and_layout_check():
    out = _output()
    msg = ros.cmd_msg(STAMP, out)
    for data in _both_ways(cdr.cmd_cdr(STAMP, out), msg):
        a, b = cdr.cmd_from_cdr(data), ros.cmd_from_msg(msg)
        assert a.stamp_ns == b.stamp_ns == STAMP and a.thrust_n == b.thrust_n
        for field in ('torque_nm', 'rotation_desired', 'angular_velocity_desired',
                      'virtual_goal_m'):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    msg.wrench = []
    with pytest.raises(ros.AdapterError, match='one wrench'):
        cdr.cmd_from_cdr(serialize_message(msg))


def test_vector3_and_float_array():
    v = RNG.normal(size=3)
    payload = cdr.vector3_cdr(STAMP, ros.BODY_FRAME, v)
    _same_as_rclpy(payload, ros.vector3_msg(STAMP, ros.BODY_FRAME, v))
    _assert_tuples_equal(cdr.vector3_from_cdr(payload), (STAMP, v, ros.BODY_FRAME))
    for values in ([], [0.5], [1.0, 0.7, 1.0, 1.0]):
        for label in ('', 'zeta_f', 'motor_speed_rad_s'):
            _same_as_rclpy(cdr.float_array_cdr(values, label),
                           ros.float_array_msg(values, label))


@pytest.mark.parametrize('label, length', [('', 32), ('abc', 32), ('abcd', 36)])
def test_payload_ends_with_its_data(label, length):
    """Closed-form lengths: encapsulation, then each field at its alignment, then nothing.

    JointState (theta_x, theta_y; no effort): 4 + header (8 + 4 + 1 -> 16) + names (4 + 12 + 12
    -> 44) + position (4 -> 48, 16 -> 64) + velocity (4 -> 68, pad to 72, 16 -> 88) + effort
    count (4 -> 92) = 96 bytes. An empty Float64MultiArray with one dimension: 4 + 4 + label
    (4 + len + NUL, to a multiple of 4) + size, stride, data_offset, data count (16).
    """
    assert len(cdr.swing_cdr(STAMP, [0.1, -0.2], [0.3, 0.4])) == 96
    assert len(cdr.float_array_cdr([], label)) == length


def test_non_finite_numbers_pass_unchanged():
    # the nodes reject them; the codec must neither drop nor alter them
    p = np.array([np.nan, np.inf, -np.inf])
    _, back, _ = cdr.pose_from_cdr(cdr.pose_cdr(STAMP, p, (1.0, 0.0, 0.0, 0.0)))
    assert np.isnan(back[0]) and back[1] == np.inf and back[2] == -np.inf


def test_big_endian_payload_is_read_through_rclpy():
    # a big-endian publisher's PoseStamped, written by hand as plain CDR (encapsulation 00 00)
    frame = b'world\0'
    body = struct.pack('>iII', STAMP // 10**9, STAMP % 10**9, len(frame)) + frame
    body += b'\0' * (-len(body) % 8) + struct.pack('>7d', 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)
    stamp, p, q = cdr.pose_from_cdr(b'\x00\x00\x00\x00' + body)
    assert stamp == STAMP
    np.testing.assert_array_equal(p, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(q, [1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize('cut', [0, 3, 4, 10, 30, 90])
def test_truncated_or_garbage_payload_is_an_adapter_error(cut):
    payload = cdr.odom_cdr(STAMP, _state())
    with pytest.raises(ros.AdapterError):
        cdr.odom_from_cdr(payload[:cut])
    with pytest.raises(ros.AdapterError):
        cdr.swing_from_cdr(cdr.swing_cdr(STAMP, [0.0, 0.0], [0.0, 0.0])[:cut])
    garbage = cdr.CDR_LE + bytes([0xff]) * cut
    with pytest.raises(ros.AdapterError):
        cdr.cmd_from_cdr(garbage)
