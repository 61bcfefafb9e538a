"""What 3D viewers draw (core/viz.py, msg_adapters/viz.py), offline: geometry and messages.

The scene against its closed forms (the payload at gamma + l p(Theta), the hubs at the arm's
length in the body's attitude, the arrow's tip at gamma + k F, a slack cable as long as the
cable), and its messages decoded by rclpy and by rosbags' Jazzy typestore alike, from a
fts-sim bag whose transforms are the truth topics' poses at the same stamps.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fts_aerial.core import vec3
from fts_aerial.core.flight import payload_position
from fts_aerial.core.viz import (VizParams, VizScene, cable_points, fence_edges,
                                 health_color)

PARAMS = VizParams(arm_length_m=0.225, propeller_radius_m=0.127, cable_length_m=0.6,
                   fence_min_m=(-5.0, -5.0, 0.0), fence_max_m=(5.0, 5.0, 4.0),
                   force_scale_m_per_n=0.1, track_poses=5, track_step_m=0.01)


def _length(points) -> float:
    return sum(math.dist(a, b) for a, b in zip(points, points[1:]))


def test_a_taut_cable_is_straight_and_a_slack_one_sags_with_its_length():
    top, bottom = (0.0, 0.0, 1.0), (0.0, 0.0, 0.4)
    assert cable_points(top, bottom, 0.6) == (top, bottom)
    near = (0.1, 0.0, 0.7)  # 0.316 m apart: 0.6 m of cable hangs
    pts = cable_points(top, near, 0.6)
    assert pts[0] == top and pts[-1] == pytest.approx(near)
    assert _length(pts) == pytest.approx(0.6, rel=1e-3)
    mid = pts[len(pts) // 2]
    assert mid[2] < 0.5 * (top[2] + near[2]) - 0.05


def test_fence_box_and_health_colours():
    edges = fence_edges((-1.0, -2.0, 0.0), (1.0, 2.0, 3.0))
    assert len(edges) == 24
    lengths = sorted(round(math.dist(a, b), 9) for a, b in zip(edges[::2], edges[1::2]))
    assert lengths == [2.0] * 4 + [3.0] * 4 + [4.0] * 4
    assert health_color(1.0) == (0.0, 1.0, 0.0, 1.0)
    assert health_color(0.5) == (1.0, 0.0, 0.0, 1.0)
    assert health_color(0.9) == pytest.approx((0.2, 0.8, 0.0, 1.0))


def test_a_path_packed_at_once_reads_as_rclpy_writes_it():
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import deserialize_message

    from msg_adapters.cdr import path_cdr
    pts = [(0.01 * k, -0.02 * k, 1.5 + 0.001 * k) for k in range(50)]
    for frame in ('world', 'map_x', 'm'):  # a fixed-size record, or rclpy's packing
        msg = deserialize_message(path_cdr(7_000_000_123, frame, pts), PathMsg)
        assert msg.header.frame_id == frame and len(msg.poses) == 50
        assert msg.poses[0].header.stamp.sec == 7 and msg.poses[0].header.stamp.nanosec == 123
        assert [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in msg.poses] \
            == pts
        assert all(p.pose.orientation.w == 1.0 and p.header.frame_id == frame
                   for p in msg.poses)
    assert deserialize_message(path_cdr(5, 'world', []), PathMsg).poses == []


def test_the_scene_draws_the_state_it_was_given():
    scene = VizScene(PARAMS)
    assert scene.frame() is None  # nothing before the first pose
    yaw = 0.4
    q = vec3.rot_to_quat(vec3.rot_z(yaw))
    scene.set_pose(10, (1.0, 2.0, 1.5), q)
    scene.set_swing((0.1, -0.05), None)
    scene.goal_m = (1.0, 1.2, 1.8)
    scene.force_hat_n = (0.0, 0.0, -2.0)
    scene.health = (1.0, 0.8, 1.0, 1.0)
    frame = scene.frame()
    tf = {t.child: t for t in frame.transforms}
    assert set(tf) == {'world', 'base_link', 'payload'}  # no truth without a simulated plant
    assert tf['world'].parent == 'map' and tf['base_link'].translation_m == (1.0, 2.0, 1.5)
    assert tf['payload'].translation_m == pytest.approx(
        payload_position((1.0, 2.0, 1.5), (0.1, -0.05), 0.6))
    by = {(m.ns, m.id): m for m in frame.markers}
    assert by[('cable', 0)].points[-1] == pytest.approx(tf['payload'].translation_m)
    for i in range(4):
        hub = by[('rotors', i)]
        assert math.dist(hub.position, (1.0, 2.0, 1.5)) == pytest.approx(0.225)
        assert hub.position[2] == pytest.approx(1.5)  # level: the hubs in the body's plane
    assert by[('rotors', 1)].color == pytest.approx(health_color(0.8))
    assert by[('disturbance', 0)].points[1] == pytest.approx((1.0, 2.0, 1.3))
    assert by[('goal', 0)].position == (1.0, 1.2, 1.8)
    # the truth beside the estimate once a simulated plant reports it
    scene.set_pose(12, (1.01, 2.0, 1.5), q, truth=True)
    scene.set_swing((0.0, 0.0), (0.6, 0.9), truth=True)
    assert {t.child for t in scene.frame().transforms} >= {'truth/base_link', 'truth/payload'}
    # the tracks keep their last poses, a pose at least a step from the previous
    for k in range(10):
        scene.set_pose(20 + k, (1.0 + 0.05 * k, 2.0, 1.5), q)
        track = scene.frame().vehicle_track
    assert len(track) == 5 and track[-1] == (1.45, 2.0, 1.5)


def check_viz_bag(bag: Path) -> dict[str, int]:
    """The viz topics of ``bag`` decode in rclpy and in rosbags' Jazzy typestore alike, and
    every transform of the vehicle is the odometry pose of its stamp (``base_link``:
    /fts/state/odom; ``truth/base_link``: /sim/truth/odom); the message count per topic."""
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from nav_msgs.msg import Path as PathMsg
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    store = get_typestore(Stores.ROS2_JAZZY)
    poses: dict[str, dict[int, tuple]] = {'/sim/truth/odom': {}, '/fts/state/odom': {}}
    tf: list = []
    counts: dict[str, int] = {}
    last_markers: list = []
    with AnyReader([Path(bag)], default_typestore=store) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic in poses:
                m = reader.deserialize(raw, conn.msgtype)
                stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                p, q = m.pose.pose.position, m.pose.pose.orientation
                poses[conn.topic][stamp] = (p.x, p.y, p.z, q.w, q.x, q.y, q.z)
            elif conn.topic == '/tf':
                ours = deserialize_message(raw, TFMessage)
                theirs = reader.deserialize(raw, conn.msgtype)
                assert [t.child_frame_id for t in ours.transforms] == \
                    [t.child_frame_id for t in theirs.transforms]
                tf.append(ours)
            elif conn.topic in ('/fts/viz/path', '/fts/viz/payload_path'):
                ours = deserialize_message(raw, PathMsg)
                theirs = reader.deserialize(raw, conn.msgtype)
                assert [(p.pose.position.x, p.pose.position.z, p.pose.orientation.w)
                        for p in ours.poses] == \
                    [(p.pose.position.x, p.pose.position.z, p.pose.orientation.w)
                     for p in theirs.poses]
            elif conn.topic == '/fts/viz/markers':
                ours = deserialize_message(raw, MarkerArray)
                last_markers[:] = ours.markers
                theirs = reader.deserialize(raw, conn.msgtype)
                assert [(m.ns, m.id, len(m.points)) for m in ours.markers] == \
                    [(m.ns, m.id, len(m.points)) for m in theirs.markers]
    source = {'base_link': '/fts/state/odom', 'truth/base_link': '/sim/truth/odom'}
    checked = {'base_link': 0, 'truth/base_link': 0}
    for msg in tf:
        for t in msg.transforms:
            if t.child_frame_id not in source:
                continue
            stamp = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
            tr, r = t.transform.translation, t.transform.rotation
            assert np.allclose((tr.x, tr.y, tr.z, r.w, r.x, r.y, r.z),
                               poses[source[t.child_frame_id]][stamp], atol=1e-9)
            checked[t.child_frame_id] += 1
    # every message draws the estimate; the truth from the simulated plant's take-off on: in
    # every message after the first that has it (how many come before depends on how long the
    # graph took to start flying, not on the viz node), and in most of a flight's
    has_truth = ['truth/base_link' in [t.child_frame_id for t in msg.transforms] for msg in tf]
    assert tf and checked['base_link'] == len(tf) and True in has_truth
    first = has_truth.index(True)
    assert all(has_truth[first:]) and checked['truth/base_link'] == len(tf) - first
    assert len(tf) - first > 0.5 * len(tf)
    counts['rotor_colors'] = [(m.color.r, m.color.g) for m in last_markers  # type: ignore
                              if m.ns == 'rotors']
    return counts


def test_an_offline_bag_holds_the_viz_topics_that_rclpy_and_rosbags_decode(tmp_path):
    """fts-sim --mcap: /tf and markers at 30 Hz, the tracks at 5 Hz (:func:`check_viz_bag`)."""
    from fts_aerial.sim.cli import simulate
    bag = tmp_path / 'run.mcap'
    simulate('flight_blade_damage', ['proposed'], duration=3.0, mcap=str(bag))
    counts = check_viz_bag(bag)
    assert counts['/tf'] == pytest.approx(30 * 3, abs=2) and \
        counts['/fts/viz/markers'] == counts['/tf']
    # the tracks at 5 Hz
    assert counts['/fts/viz/path'] == counts['/fts/viz/payload_path'] == \
        pytest.approx(5 * 3, abs=1)
    # rotor 2 lost 10 % of its blades (zeta_f 0.9ish): drawn with red in it, the others green
    colors = counts['rotor_colors']
    assert colors[1][0] > 0.05 and all(c == (0.0, 1.0) for i, c in enumerate(colors) if i != 1)


def test_a_float_array_payload_reads_as_rclpy_writes_it():
    from rclpy.serialization import serialize_message

    from msg_adapters.cdr import float_array_from_cdr
    from msg_adapters.ros import AdapterError, float_array_msg
    data = serialize_message(float_array_msg([1.0, 0.9, 1.0, 0.75], 'zeta_f'))
    assert float_array_from_cdr(data).tolist() == [1.0, 0.9, 1.0, 0.75]
    with pytest.raises(AdapterError):
        float_array_from_cdr(b'\x00\x01')
