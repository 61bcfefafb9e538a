"""Bags and payloads that other tools read: rosbags (a pure-Python reader) and rmw subscribers.

rosbags is a second implementation of the bag format and of CDR: it opens our MCAP file with its
own reader, decodes each message with the Jazzy message definitions it ships, and refuses a
payload with more than 3 bytes after its data (``CDR message size mismatch``). Each decoded
message must equal, field by field and bit for bit, what our own reader (the bag's schemas,
``mcap_ros2``) decodes from the same bytes. The payloads the nodes publish raw must also arrive
over real DDS as typed messages at an rclpy subscriber.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from fts_aerial.bag.reader import BagReader
from fts_aerial.core.controllers import ControlOutput
from fts_aerial.core.plant import PlantState
from fts_aerial.core.so3 import exp_so3, rot_to_quat
from fts_aerial.sim.cli import main as fts_sim
from msg_adapters import cdr, ros

from live_helpers import Probe, fresh_domain, wait_for

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
SWING_TOPICS = ('/fts/state/swing', '/sim/truth/swing')


def _assert_same_value(theirs, ours, where):
    """A rosbags value (dataclass, numpy array, list, scalar) equals our reader's, exactly."""
    if dataclasses.is_dataclass(theirs):
        _, fields = TYPESTORE.fielddefs[theirs.__msgtype__]  # (constants, fields)
        names = [name for name, _ in fields]
        assert sorted(names) == sorted(ours.__slots__), where
        for name in names:
            _assert_same_value(getattr(theirs, name), getattr(ours, name), f'{where}.{name}')
    elif isinstance(theirs, np.ndarray):
        mine = np.frombuffer(ours, dtype=np.uint8) if isinstance(ours, (bytes, bytearray)) \
            else np.asarray(ours, dtype=theirs.dtype)
        assert mine.shape == theirs.shape, where
        # bit for bit (NaN included): both decode the same bytes
        assert mine.tobytes() == theirs.tobytes(), where
    elif isinstance(theirs, (list, tuple)):
        assert len(theirs) == len(ours), where
        for i, (a, b) in enumerate(zip(theirs, ours)):
            _assert_same_value(a, b, f'{where}[{i}]')
    elif isinstance(theirs, float):
        assert theirs == ours or (math.isnan(theirs) and math.isnan(ours)), where
    else:
        assert theirs == ours, where


def _check_bag(path: Path) -> dict[str, int]:
    """Every message of ``path`` through rosbags, against our reader; the count per topic."""
    theirs = defaultdict(list)
    with Reader(path) as bag:
        types = {c.topic: c.msgtype for c in bag.connections}
        for con, log_time, raw in bag.messages():
            # no allowance: deserialize_cdr raises on more than 3 bytes after the data
            theirs[con.topic].append(
                (log_time, bytes(raw), TYPESTORE.deserialize_cdr(raw, con.msgtype)))
        total = bag.message_count
    ours = defaultdict(list)
    with BagReader(path) as bag:
        assert bag.topics() == types
        for m in bag.messages():
            ours[m.topic].append((m.log_time_ns, m.data, m.message))
    assert sum(len(v) for v in ours.values()) == total
    assert sorted(theirs) == sorted(ours)
    for topic in theirs:
        a = sorted(theirs[topic], key=lambda x: x[:2])
        b = sorted(ours[topic], key=lambda x: x[:2])
        assert [x[:2] for x in a] == [x[:2] for x in b], topic
        for k, ((_, _, msg_a), (_, _, msg_b)) in enumerate(zip(a, b)):
            _assert_same_value(msg_a, msg_b, f'{topic}#{k}')
    return {topic: len(v) for topic, v in ours.items()}


def _assert_swing_decoded(path: Path) -> None:
    """The swing topics hold our joints, and rosbags sees ``effort`` empty.

    Two joints, or with the cable status (the estimator's, the truth over a floor) four.
    """
    from msg_adapters import cdr
    sizes = {tuple(ros.SWING_JOINTS): 96,  # closed form, test_cdr.test_payload_ends_with_its_data
             tuple(ros.SWING_JOINTS + ros.CABLE_JOINTS):
             len(cdr.swing_cdr(0, (0.0, 0.0), (0.0, 0.0), (1.0, 0.5)))}
    with Reader(path) as bag:
        wanted = [c for c in bag.connections if c.topic in SWING_TOPICS]
        for con, _, raw in bag.messages(connections=wanted):
            msg = TYPESTORE.deserialize_cdr(raw, con.msgtype)
            names = tuple(msg.name)
            assert names in sizes and msg.effort.size == 0, names
            assert len(raw) == sizes[names]


def test_offline_bag_reads_with_rosbags(tmp_path):
    """``fts-sim --mcap``: every message of every topic, rosbags against our reader."""
    path = tmp_path / 'hover.mcap'
    assert fts_sim(['hover_blade_damage', '--duration', '1.5', '--mcap', str(path),
                    '--quiet']) == 0
    counts = _check_bag(path)
    for topic in (*SWING_TOPICS, '/fts/cmd', '/fts/state/odom', '/mocap/quad/pose',
                  '/fts/imu', '/sim/rotor_health'):
        assert counts[topic] > 100, (topic, counts)
    _assert_swing_decoded(path)


@pytest.mark.live
def test_live_bag_reads_with_rosbags(fault_flight):
    """A live flight's bag (recorder, plant, estimator, controller over DDS: the session's
    shared fault flight), the same."""
    assert fault_flight.code == 0, fault_flight.output
    path = fault_flight.bag
    counts = _check_bag(path)
    for topic in (*SWING_TOPICS, '/fts/cmd', '/fts/state/odom', '/mocap/quad/pose',
                  '/diagnostics'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    _assert_swing_decoded(path)


def _payloads():
    """(topic, message type, our raw payload, the rclpy message it must arrive as)."""
    rng = np.random.default_rng(3)
    stamp = 1_733_000_000_123_456_789
    rot = exp_so3(rng.normal(size=3))
    q, p, w = rot_to_quat(rot), rng.normal(size=3), rng.normal(size=3)
    state = PlantState(position=p, velocity=rng.normal(size=3), rotation=rot,
                       angular_velocity=w)
    out = ControlOutput(thrust_n=9.5, torque_nm=rng.normal(size=3), rotation_desired=rot,
                        angular_velocity_desired=w, virtual_goal_m=p,
                        force_disturbance_hat_n=np.zeros(3),
                        torque_disturbance_hat_nm=np.zeros(3), f_gamma_n=np.zeros(3))
    swing, rate = (0.1, -0.2), (0.3, 0.4)
    cases = [
        ('pose', cdr.pose_cdr(stamp, p, q), ros.pose_msg(stamp, p, q)),
        ('imu', cdr.imu_cdr(stamp, w, q), ros.imu_msg(stamp, w, q)),
        ('odom', cdr.odom_cdr(stamp, state), ros.odom_msg(stamp, state)),
        ('swing', cdr.swing_cdr(stamp, swing, rate), ros.swing_msg(stamp, swing, rate)),
        ('cmd', cdr.cmd_cdr(stamp, out), ros.cmd_msg(stamp, out)),
        ('vector3', cdr.vector3_cdr(stamp, ros.WORLD_FRAME, w),
         ros.vector3_msg(stamp, ros.WORLD_FRAME, w)),
        ('health', cdr.float_array_cdr([1.0, 0.343, 1.0, 1.0], 'zeta_f'),
         ros.float_array_msg([1.0, 0.343, 1.0, 1.0], 'zeta_f')),
        ('empty', cdr.float_array_cdr([], ''), ros.float_array_msg([], '')),
    ]
    return [(f'/interop/{name}', type(msg), data, msg) for name, data, msg in cases]


@pytest.mark.live
def test_raw_payloads_arrive_typed_over_dds():
    """Each encoder's payload, published raw, reaches a typed rclpy subscriber unchanged."""
    domain = fresh_domain()
    sender, receiver = Probe(domain, 'interop_sender'), Probe(domain, 'interop_receiver')
    try:
        cases = _payloads()
        got = defaultdict(list)
        pubs = []
        for topic, msg_type, _, _ in cases:
            receiver.subscribe(msg_type, topic, 10,
                               lambda msg, topic=topic: got[topic].append(msg))
            pubs.append(sender.node.create_publisher(msg_type, topic, 10))
        wait_for(lambda: all(pub.get_subscription_count() > 0 for pub in pubs), 30.0,
                 'the typed subscribers to match the raw publishers')
        for pub, (topic, _, data, _) in zip(pubs, cases):
            # volatile: a sample sent before the reader has matched the writer is lost, so
            # send until the first one arrives
            wait_for(lambda pub=pub, data=data, topic=topic: pub.publish(data) or got[topic],
                     30.0, f'{topic} at the typed subscriber')
        for topic, _, _, expected in cases:
            assert got[topic][0] == expected, topic
    finally:
        sender.close()
        receiver.close()
