"""Core objects <-> serialized CDR of the control-path messages, without rclpy message objects.

The same conversions as :mod:`msg_adapters.ros`, on the bytes the middleware carries: nodes
publish these bytes and take raw subscriptions. Building an rclpy message and having it
converted costs 10-70 us a message here (an Odometry is built, converted, taken and read in
about 140 us); packing its CDR with one precompiled :class:`struct.Struct` costs 2-3 us. On the
mocap -> state -> command path that is ten conversions a frame.

Wire format: what rmw_fastrtps writes for ROS 2 types, plain CDR (XCDR1) little-endian,
encapsulation ``00 01 00 00``. After the four encapsulation bytes, each primitive starts at a
multiple of its size (8 for float64); a string is a uint32 length counting its NUL, the bytes,
the NUL; a sequence is a uint32 count, then its elements. A payload ends where its data ends.
Fast CDR (and so rclpy's serializer) does not: after an empty trailing float64 sequence (the
``effort`` of a JointState, the ``data`` of an empty Float64MultiArray) it aligns for the next
float64 and adds 4 bytes, while XCDR readers such as rosbags allow at most 3 bytes after the
data (the padding to the next multiple of 4) and refuse the message. The rmw reads payloads
without that padding alike. A payload in any other encapsulation (big-endian, XCDR2) is decoded
through rclpy (:func:`rclpy.serialization.deserialize_message`) and the ``ros`` adapters, so
every publisher is understood; the result is the same.

The ``*_from_cdr`` functions return exactly what their ``ros.*_from_msg`` counterparts return
and raise :class:`~msg_adapters.ros.AdapterError` for a payload that does not parse.
"""

from __future__ import annotations

import struct
from functools import lru_cache
from typing import Any, Callable, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState

from fts_aerial.core.command import AttitudeThrustCommand, CommandFloats
from fts_aerial.core.controllers import ControlOutput, ControlStep
from fts_aerial.core.plant import PlantState, StateFloats
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Vec3
from msg_adapters import ros
from msg_adapters.ros import AdapterError

__all__ = ['CDR_LE', 'pose_cdr', 'pose_from_cdr', 'imu_cdr', 'imu_from_cdr', 'imu_force_from_cdr',
           'odom_cdr',
           'odom_from_cdr', 'odom_parts_from_cdr', 'swing_cdr', 'swing_from_cdr',
           'swing_cable_from_cdr', 'cmd_cdr',
           'cmd_from_cdr', 'cmd_floats_from_cdr',
           'vector3_cdr', 'vector3_from_cdr', 'float_array_cdr', 'lockstep_report_cdr',
           'lockstep_report_from_cdr', 'clock_cdr', 'clock_from_cdr']

CDR_LE = b'\x00\x01\x00\x00'  # encapsulation: plain CDR, little-endian, no options
_UNKNOWN_COV = (-1.0,) + (0.0,) * 8  # sensor_msgs/Imu: covariance[0] = -1 -> field unknown
_ZERO_COV9 = (0.0,) * 9
_ZERO_COV36 = (0.0,) * 36


# layout ---------------------------------------------------------------------------------------
class _Layout:
    """The struct format of one CDR payload, laid out field by field with its alignment.

    Offsets count from the end of the encapsulation, which the format starts with (``4s``).
    Constant parts (strings, counts) are arguments like the numbers; :meth:`build` returns the
    Struct that packs them all in the order they were laid out, and nothing after the last.
    """

    _SIZES = {'i': 4, 'I': 4, 'd': 8}

    def __init__(self) -> None:
        self._fmt = ['<4s']
        self._at = 0

    def num(self, code: str, count: int = 1) -> '_Layout':
        """``count`` primitives (``i`` int32, ``I`` uint32, ``d`` float64) at their alignment."""
        if count == 0:  # an empty sequence's elements take no bytes, not even alignment
            return self
        size = self._SIZES[code]
        pad = -self._at % size
        if pad:
            self._fmt.append(f'{pad}x')
        self._fmt.append(f'{count}{code}')
        self._at += pad + size * count
        return self

    def text(self, value: str) -> '_Layout':
        """A string: its length (with the NUL) then its bytes and NUL, one ``s`` argument."""
        n = len(value.encode()) + 1
        self.num('I')
        self._fmt.append(f'{n}s')
        self._at += n
        return self

    def build(self) -> struct.Struct:
        """The Struct; it ends with the last field (no trailing padding, see the module doc)."""
        return struct.Struct(''.join(self._fmt))


def _text_args(value: str) -> tuple[int, bytes]:
    raw = value.encode() + b'\0'
    return len(raw), raw


def _stamp_args(stamp_ns: int) -> tuple[int, int]:
    stamp_ns = int(stamp_ns)
    return stamp_ns // NS, stamp_ns % NS


class _Reader:
    """Reads a plain-CDR little-endian payload in order (offsets as in :class:`_Layout`)."""

    __slots__ = ('_buf', '_at')

    def __init__(self, data: bytes) -> None:
        self._buf = data
        self._at = 0

    def _align(self, size: int) -> int:
        self._at += -self._at % size
        return self._at + 4

    def u32(self) -> int:
        at = self._align(4)
        self._at += 4
        return _U32.unpack_from(self._buf, at)[0]

    def stamp_ns(self) -> int:
        at = self._align(4)
        self._at += 8
        sec, nsec = _STAMP.unpack_from(self._buf, at)
        return sec * NS + nsec

    def text(self) -> str:
        n = self.u32()
        at = self._at + 4
        if n < 1 or at + n > len(self._buf):
            raise AdapterError(f'string of {n} bytes does not fit the payload')
        self._at += n
        return self._buf[at:at + n - 1].decode(errors='replace')

    def texts(self) -> list[str]:
        n = self.u32()
        if n > len(self._buf):
            raise AdapterError(f'sequence of {n} strings does not fit the payload')
        return [self.text() for _ in range(n)]

    def f64(self, count: int) -> tuple[float, ...]:
        if count == 0:
            return ()
        at = self._align(8)
        if at + 8 * count > len(self._buf):
            raise AdapterError(f'{count} float64 do not fit the payload')
        self._at += 8 * count
        return _doubles(count).unpack_from(self._buf, at)

    def f64_seq(self) -> tuple[float, ...]:
        return self.f64(self.u32())


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


@lru_cache(maxsize=64)
def _doubles(count: int) -> struct.Struct:
    return struct.Struct(f'<{count}d')


def _decode(data: bytes, msg_type: Any, read: Callable[[_Reader], Any],
            from_msg: Callable[[Any], Any]) -> Any:
    """``read`` a plain-CDR LE payload; other encapsulations through rclpy and ``from_msg``."""
    data = bytes(data)
    if data[:2] != CDR_LE[:2]:
        if len(data) < 4:
            raise AdapterError(f'a {msg_type.__name__} payload of {len(data)} bytes')
        try:
            msg = deserialize_message(data, msg_type)
        except Exception as exc:  # the rmw names the failure; any is a bad payload to us
            raise AdapterError(f'{msg_type.__name__} payload does not deserialize: {exc}') \
                from None
        return from_msg(msg)
    try:
        return read(_Reader(data))
    except (struct.error, UnicodeError) as exc:
        raise AdapterError(f'{msg_type.__name__} payload of {len(data)} bytes is truncated '
                           f'or malformed: {exc}') from None


# mocap ------------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _pose_struct(frame_id: str) -> struct.Struct:
    return _Layout().num('i').num('I').text(frame_id).num('d', 7).build()


def pose_cdr(stamp_ns: int, position: Sequence[float], quaternion_wxyz: Sequence[float],
             frame_id: str = ros.WORLD_FRAME) -> bytes:
    """:func:`ros.pose_msg` as a PoseStamped payload."""
    w, x, y, z = quaternion_wxyz
    return _pose_struct(frame_id).pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(frame_id),
                                       *position, x, y, z, w)


def _read_pose(r: _Reader) -> tuple[int, Vec3, tuple[float, float, float, float]]:
    stamp = r.stamp_ns()
    r.text()
    px, py, pz, x, y, z, w = r.f64(7)
    return stamp, (px, py, pz), (w, x, y, z)


def pose_from_cdr(data: bytes) -> tuple[int, Vec3, tuple[float, float, float, float]]:
    """PoseStamped payload -> :func:`ros.pose_from_msg`'s (stamp_ns, position, quat wxyz)."""
    return _decode(data, PoseStamped, _read_pose, ros.pose_from_msg)


# imu --------------------------------------------------------------------------------------------
_IMU = _Layout().num('i').num('I').text(ros.BODY_FRAME).num('d', 4 + 9 + 3 + 9 + 3 + 9).build()


def imu_cdr(stamp_ns: int, angular_velocity_rad_s: Sequence[float],
            quaternion_wxyz: Sequence[float] | None = None,
            linear_acceleration_m_s2: Sequence[float] | None = None) -> bytes:
    """:func:`ros.imu_msg` as an Imu payload (unknown parts: covariance[0] = -1)."""
    if quaternion_wxyz is None:
        quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
        orientation_cov = _UNKNOWN_COV
    else:
        w, x, y, z = quaternion_wxyz
        quat_xyzw, orientation_cov = (x, y, z, w), _ZERO_COV9
    acc, acc_cov = ((0.0, 0.0, 0.0), _UNKNOWN_COV) if linear_acceleration_m_s2 is None else \
        (tuple(linear_acceleration_m_s2), _ZERO_COV9)
    return _IMU.pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(ros.BODY_FRAME), *quat_xyzw,
                     *orientation_cov, *angular_velocity_rad_s, *_ZERO_COV9, *acc, *acc_cov)


def _read_imu(r: _Reader) -> tuple[int, Vec3, tuple[float, float, float, float] | None]:
    stamp = r.stamp_ns()
    r.text()
    v = r.f64(4 + 9 + 3)
    quat = None if v[4] == -1.0 else (v[3], v[0], v[1], v[2])
    return stamp, (v[13], v[14], v[15]), quat


def imu_from_cdr(data: bytes) -> tuple[int, Vec3, tuple[float, float, float, float] | None]:
    """Imu payload -> :func:`ros.imu_from_msg`'s (stamp_ns, omega [rad/s], quat wxyz or None)."""
    return _decode(data, Imu, _read_imu, ros.imu_from_msg)


def _read_imu_force(r: _Reader) -> tuple[int, Vec3, Vec3 | None]:
    stamp = r.stamp_ns()
    r.text()
    v = r.f64(4 + 9 + 3 + 9 + 3 + 9)
    force = None if v[28] == -1.0 else (v[25], v[26], v[27])
    return stamp, (v[13], v[14], v[15]), force


def _imu_force_from_msg(msg: Any) -> tuple[int, Vec3, Vec3 | None]:
    stamp, omega, _ = ros.imu_from_msg(msg)
    return stamp, omega, ros.imu_acceleration_from_msg(msg)


def imu_force_from_cdr(data: bytes) -> tuple[int, Vec3, Vec3 | None]:
    """Imu payload -> (stamp_ns, body rate [rad/s], specific force [m/s^2] or None), body FLU.

    The specific force is None where the message says it has none (covariance[0] = -1).
    """
    return _decode(data, Imu, _read_imu_force, _imu_force_from_msg)


# state ------------------------------------------------------------------------------------------
_ODOM = _Layout().num('i').num('I').text(ros.WORLD_FRAME).text(ros.BODY_FRAME) \
    .num('d', 7 + 36 + 6 + 36).build()


def odom_cdr(stamp_ns: int, state: PlantState | StateFloats,
             pose_covariance: Sequence[float] | None = None,
             twist_covariance: Sequence[float] | None = None) -> bytes:
    """:func:`ros.odom_msg` as an Odometry payload (pose in world, twist in base_link).

    The covariances (36 each, row-major 6x6: x, y, z, rotation about x, y, z) are zero unless
    given.
    """
    position, (w, x, y, z), linear_body, angular = ros.odom_fields(state)
    pose_cov = _ZERO_COV36 if pose_covariance is None else tuple(pose_covariance)
    twist_cov = _ZERO_COV36 if twist_covariance is None else tuple(twist_covariance)
    if len(pose_cov) != 36 or len(twist_cov) != 36:
        raise AdapterError('an odometry covariance has 36 entries')
    return _ODOM.pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(ros.WORLD_FRAME),
                      *_text_args(ros.BODY_FRAME), *position, x, y, z, w, *pose_cov,
                      *linear_body, *angular, *twist_cov)


def _read_odom_parts(r: _Reader) -> tuple[int, StateFloats]:
    stamp = r.stamp_ns()
    r.text()
    r.text()
    pose = r.f64(7)
    r.f64(36)
    twist = r.f64(6)
    x, y, z, w = pose[3:7]
    return stamp, ros.odom_parts(pose[0:3], (w, x, y, z), twist[0:3], twist[3:6])


def _read_odom(r: _Reader) -> tuple[int, PlantState]:
    stamp, parts = _read_odom_parts(r)
    return stamp, parts.to_state()


def odom_from_cdr(data: bytes) -> tuple[int, PlantState]:
    """Odometry payload -> :func:`ros.odom_from_msg`'s (stamp_ns, PlantState, zero swing)."""
    return _decode(data, Odometry, _read_odom, ros.odom_from_msg)


def odom_parts_from_cdr(data: bytes) -> tuple[int, StateFloats]:
    """Odometry payload -> :func:`ros.odom_parts_from_msg`'s (stamp_ns, StateFloats)."""
    return _decode(data, Odometry, _read_odom_parts, ros.odom_parts_from_msg)


_SWING = _Layout().num('i').num('I').text('').num('I').text(ros.SWING_JOINTS[0]) \
    .text(ros.SWING_JOINTS[1]).num('I').num('d', 2).num('I').num('d', 2).num('I').build()


_SWING_CABLE = _Layout().num('i').num('I').text('').num('I') \
    .text(ros.SWING_JOINTS[0]).text(ros.SWING_JOINTS[1]) \
    .text(ros.CABLE_JOINTS[0]).text(ros.CABLE_JOINTS[1]) \
    .num('I').num('d', 4).num('I').num('d', 4).num('I').build()
_SWING_CABLE_NAMES = tuple(a for name in (*ros.SWING_JOINTS, *ros.CABLE_JOINTS)
                           for a in _text_args(name))


def swing_cdr(stamp_ns: int, swing_rad: Sequence[float], swing_rate_rad_s: Sequence[float],
              cable: Sequence[float] | None = None) -> bytes:
    """:func:`ros.swing_msg` as a JointState payload (theta_x, theta_y; no effort).

    With ``cable`` = (cable length [m], payload z [m]): also ``cable_length``,
    ``payload_height`` (velocity 0).
    """
    if cable is None:
        return _SWING.pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(''), 2,
                           *_text_args(ros.SWING_JOINTS[0]), *_text_args(ros.SWING_JOINTS[1]),
                           2, *swing_rad, 2, *swing_rate_rad_s, 0)
    return _SWING_CABLE.pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(''), 4,
                             *_SWING_CABLE_NAMES, 4, *swing_rad, cable[0], cable[1],
                             4, *swing_rate_rad_s, 0.0, 0.0, 0)


def _read_swing_fields(r: _Reader) -> tuple[int, list[str], tuple[float, ...],
                                            tuple[float, ...]]:
    stamp = r.stamp_ns()
    r.text()
    names = r.texts()
    position = r.f64_seq()
    velocity = r.f64_seq()
    return stamp, names, position, velocity


def _read_swing(r: _Reader) -> tuple[int, tuple[float, float], tuple[float, float]]:
    return ros.swing_from_fields(*_read_swing_fields(r))


def _read_swing_cable(r: _Reader) -> tuple[int, tuple[float, float], tuple[float, float],
                                           tuple[float, float] | None]:
    stamp, names, position, velocity = _read_swing_fields(r)
    return (*ros.swing_from_fields(stamp, names, position, velocity),
            ros.cable_from_fields(names, position))


def swing_from_cdr(data: bytes) -> tuple[int, tuple[float, float], tuple[float, float]]:
    """JointState payload -> :func:`ros.swing_from_msg`'s (stamp_ns, swing [rad], rates)."""
    return _decode(data, JointState, _read_swing, ros.swing_from_msg)


def swing_cable_from_cdr(data: bytes) -> tuple[int, tuple[float, float], tuple[float, float],
                                               tuple[float, float] | None]:
    """JointState payload -> :func:`ros.swing_cable_from_msg`'s tuple (cable status or None)."""
    return _decode(data, JointState, _read_swing_cable, ros.swing_cable_from_msg)


# command ----------------------------------------------------------------------------------------
_CMD = _Layout().num('i').num('I').text(ros.WORLD_FRAME).num('I').text(ros.CMD_JOINT) \
    .num('I').num('d', 7).num('I').num('d', 6).num('I').num('d', 6).build()


def cmd_cdr(stamp_ns: int, out: ControlOutput | ControlStep) -> bytes:
    """:func:`ros.cmd_msg` as a MultiDOFJointState payload (docs/design.md section 4)."""
    translation, (w, x, y, z), angular, thrust, torque = ros.cmd_fields(out)
    return _CMD.pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(ros.WORLD_FRAME), 1,
                     *_text_args(ros.CMD_JOINT), 1, *translation, x, y, z, w, 1, 0.0, 0.0, 0.0,
                     *angular, 1, 0.0, 0.0, thrust, *torque)


def _read_cmd_floats(r: _Reader) -> CommandFloats:
    stamp = r.stamp_ns()
    r.text()
    r.texts()
    parts = []
    for size in (7, 6, 6):  # transforms, twist, wrench: the first of each
        count = r.u32()
        if count < 1:
            raise AdapterError('/fts/cmd needs one transform, one twist and one wrench')
        parts.append(r.f64(size * count)[:size])
    tf, tw, wr = parts
    x, y, z, w = tf[3:7]
    return ros.cmd_floats_from_fields(stamp, tf[0:3], (w, x, y, z), tw[3:6], wr[2], wr[3:6])


def cmd_from_cdr(data: bytes) -> AttitudeThrustCommand:
    """MultiDOFJointState payload -> :func:`ros.cmd_from_msg`'s command (layout checked)."""
    return _decode(data, MultiDOFJointState, lambda r: _read_cmd_floats(r).to_command(),
                   ros.cmd_from_msg)


def cmd_floats_from_cdr(data: bytes) -> CommandFloats:
    """MultiDOFJointState payload -> :func:`ros.cmd_floats_from_msg`'s command."""
    return _decode(data, MultiDOFJointState, _read_cmd_floats, ros.cmd_floats_from_msg)


# estimates and ground truth ---------------------------------------------------------------------
@lru_cache(maxsize=16)
def _vector3_struct(frame_id: str) -> struct.Struct:
    return _Layout().num('i').num('I').text(frame_id).num('d', 3).build()


def vector3_cdr(stamp_ns: int, frame_id: str, vec: Sequence[float]) -> bytes:
    """:func:`ros.vector3_msg` as a Vector3Stamped payload."""
    return _vector3_struct(frame_id).pack(CDR_LE, *_stamp_args(stamp_ns), *_text_args(frame_id),
                                          *vec)


def _read_vector3(r: _Reader) -> tuple[int, np.ndarray, str]:
    stamp = r.stamp_ns()
    frame = r.text()
    return stamp, np.array(r.f64(3)), frame


def vector3_from_cdr(data: bytes) -> tuple[int, np.ndarray, str]:
    """Vector3Stamped payload -> :func:`ros.vector3_from_msg`'s (stamp_ns, vector, frame_id)."""
    return _decode(data, Vector3Stamped, _read_vector3, ros.vector3_from_msg)


@lru_cache(maxsize=16)
def _float_array_struct(label: str, count: int) -> struct.Struct:
    return _Layout().num('I').text(label).num('I', 2).num('I').num('I').num('d', count).build()


def float_array_cdr(values: Sequence[float], label: str = '') -> bytes:
    """:func:`ros.float_array_msg` as a Float64MultiArray payload (one dimension)."""
    n = len(values)
    return _float_array_struct(label, n).pack(CDR_LE, 1, *_text_args(label), n, n, 0, n,
                                              *values)


def float_array_from_cdr(data: bytes) -> np.ndarray:
    """:func:`ros.float_array_from_msg` of a Float64MultiArray payload.

    Through rclpy's deserializer: a stream read at a viewer's rate, not on the control path.
    """
    from std_msgs.msg import Float64MultiArray

    from msg_adapters import ros
    try:
        return ros.float_array_from_msg(deserialize_message(data, Float64MultiArray))
    except Exception as exc:  # noqa: BLE001 - a payload rclpy cannot read
        raise ros.AdapterError(f'not a Float64MultiArray: {exc}') from None


def path_cdr(stamp_ns: int, frame_id: str, points: Sequence[Sequence[float]]) -> bytes:
    """A nav_msgs/Path payload: the header, then one PoseStamped per point (identity orientation).

    Every pose takes the path's stamp and frame. The poses are packed at once (a 600-pose track
    through rclpy messages took 5 ms): each is a fixed-size record when the first one starts at
    a multiple of 8 (so for the frame ``world``); otherwise rclpy's serializer packs the path.
    """
    sec, nsec = _stamp_args(stamp_ns)
    length, raw = _text_args(frame_id)
    head = struct.pack(f'<4siII{length}s', CDR_LE, sec, nsec, length, raw)
    at = len(head) - 4
    at += -at % 4
    first = at + 4  # after the poses' count
    h = 8 + 4 + length  # a pose's stamp and frame
    pad = -(first + h) % 8
    size = h + pad + 56
    if first % 8 or size % 8:
        from geometry_msgs.msg import PoseStamped as _Pose
        from nav_msgs.msg import Path
        from msg_adapters.ros import ns_to_time
        msg = Path()
        msg.header.stamp, msg.header.frame_id = ns_to_time(stamp_ns), frame_id
        for p in points:
            pose = _Pose()
            pose.header = msg.header
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = \
                float(p[0]), float(p[1]), float(p[2])
            pose.pose.orientation.w = 1.0
            msg.poses.append(pose)
        from rclpy.serialization import serialize_message
        return serialize_message(msg)
    dtype = np.dtype({'names': ['sec', 'nsec', 'len', 'frame', 'xyz', 'xyzw'],
                      'formats': ['<i4', '<u4', '<u4', f'S{length}', ('<f8', 3), ('<f8', 4)],
                      'offsets': [0, 4, 8, 12, h + pad, h + pad + 24], 'itemsize': size})
    poses = np.zeros(len(points), dtype)
    poses['sec'], poses['nsec'], poses['len'], poses['frame'] = sec, nsec, length, raw
    if len(points):
        poses['xyz'] = np.asarray(points, dtype=float).reshape(-1, 3)
    poses['xyzw'][:, 3] = 1.0  # geometry_msgs/Quaternion: x, y, z, w
    return head + bytes(-(len(head) - 4) % 4) + struct.pack('<I', len(points)) + poses.tobytes()


# lockstep -------------------------------------------------------------------------------------
#: a lockstep report's own keys (the counters are ``rx:CHANNEL`` and ``tx:CHANNEL``)
_REPORT_KEYS = ('seq', 'clock_ns', 'next_timer_ns')


def lockstep_report_cdr(report: Any) -> bytes:
    """A :class:`~fts_aerial.core.lockstep.Report` as a diagnostic_msgs/DiagnosticStatus payload.

    ``name`` the node, ``message`` 'lockstep', the values ``seq``, ``clock_ns``,
    ``next_timer_ns`` and one ``rx:CHANNEL`` / ``tx:CHANNEL`` per counter (decimal integers),
    so ``ros2 topic echo /fts/lockstep`` reads as it is.
    """
    values = [('seq', report.seq), ('clock_ns', report.clock_ns),
              ('next_timer_ns', report.next_timer_ns)]
    values += [(f'rx:{k}', n) for k, n in report.rx.items()]
    values += [(f'tx:{k}', n) for k, n in report.tx.items()]
    out = bytearray(CDR_LE)
    out.append(0)  # level OK

    def text(value: str) -> None:
        raw = value.encode() + b'\0'
        out.extend(bytes(-(len(out) - 4) % 4))
        out.extend(_U32.pack(len(raw)))
        out.extend(raw)
    text(report.node)
    text('lockstep')
    text('')
    out.extend(bytes(-(len(out) - 4) % 4))
    out.extend(_U32.pack(len(values)))
    for key, value in values:
        text(key)
        text(str(int(value)))
    return bytes(out)


def lockstep_report_from_cdr(data: bytes) -> Any:
    """:func:`lockstep_report_cdr`'s inverse: the :class:`~fts_aerial.core.lockstep.Report`.

    Raises :class:`~msg_adapters.ros.AdapterError` for a payload that is no report (another
    encapsulation, a missing key, a value that is not an integer).
    """
    from fts_aerial.core.lockstep import RX, TX, Report
    data = bytes(data)
    if data[:2] != CDR_LE[:2] or len(data) < 5:
        raise AdapterError('a lockstep report must be plain CDR, little-endian')
    try:
        r = _Reader(data)
        r._at = 1  # after the level byte
        node = r.text()
        r.text(), r.text()  # its message and hardware id
        n = r.u32()
        if n > len(data):
            raise AdapterError(f'{n} values do not fit the payload')
        values = [(r.text(), r.text()) for _ in range(n)]
    except (struct.error, UnicodeError) as exc:
        raise AdapterError(f'lockstep report of {len(data)} bytes is malformed: {exc}') from None
    own: dict[str, int] = {}
    rx: dict[str, int] = {}
    tx: dict[str, int] = {}
    for key, value in values:
        try:
            number = int(value)
        except ValueError:
            raise AdapterError(f'lockstep report of {node}: {key} = {value!r} is no integer') \
                from None
        if key.startswith(RX):
            rx[key[len(RX):]] = number
        elif key.startswith(TX):
            tx[key[len(TX):]] = number
        else:
            own[key] = number
    missing = [k for k in _REPORT_KEYS if k not in own]
    if missing:
        raise AdapterError(f'lockstep report of {node!r} lacks {", ".join(missing)}')
    return Report(node, own['seq'], own['clock_ns'], own['next_timer_ns'], rx, tx)


_CLOCK = struct.Struct('<4siI')


def clock_cdr(t_ns: int) -> bytes:
    """A rosgraph_msgs/Clock payload: simulated time ``t_ns`` [ns of the ROS clock]."""
    return _CLOCK.pack(CDR_LE, *_stamp_args(t_ns))


def clock_from_cdr(data: bytes) -> int:
    """:func:`clock_cdr`'s inverse [ns]; AdapterError for a payload that is no Clock."""
    from rosgraph_msgs.msg import Clock

    def read(r: _Reader) -> int:
        return r.stamp_ns()
    return _decode(data, Clock, read, lambda msg: ros.time_to_ns(msg.clock))
