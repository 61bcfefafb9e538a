"""Bags: rosbag2 layout, independent readers, and fts-analyze reproducing fts-sim."""

import json
import subprocess
import sys

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message

from fts_aerial.analysis.cli import analyze_bag
from fts_aerial.bag.errors import BagError
from fts_aerial.bag.reader import BagReader
from fts_aerial.bag.writer import BagWriter
from fts_aerial.sim.bag import write_sim_bag
from fts_aerial.topics import TOPICS
from msg_adapters import ros

from conftest import ROOT, run_metrics


@pytest.fixture(scope='module')
def hover_bag(tmp_path_factory, hover_scenario):
    record, log = run_metrics(hover_scenario, 'proposed')
    path = tmp_path_factory.mktemp('bags') / 'hover.mcap'
    counts = write_sim_bag(path, log, hover_scenario)
    return path, counts, record, log


def test_layout_is_what_rosbag2_writes(hover_bag):
    path, counts, _, _ = hover_bag
    with open(path, 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.chunk_count >= 1
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr'
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == 'ros2msg'
            assert schema.name == TOPICS[ch.topic].type_name
            qos = yaml.safe_load(ch.metadata['offered_qos_profiles'])
            assert qos[0]['reliability'] in ('reliable', 'best_effort')
        # full dependency text: Odometry carries the Header and Pose definitions
        odom_schema = next(s for s in summary.schemas.values()
                           if s.name == 'nav_msgs/msg/Odometry')
        text = odom_schema.data.decode()
        assert 'MSG: std_msgs/Header' in text and 'MSG: geometry_msgs/PoseWithCovariance' in text
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    info = yaml.safe_load(meta['rosbag2']['serialized_metadata'])['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'mcap'
    assert info['message_count'] == sum(counts.values())
    per_topic = {t['topic_metadata']['name']: t['message_count']
                 for t in info['topics_with_message_count']}
    assert per_topic == counts
    # 30 s at 100 Hz: a command at t = 0 (the first, which starts the flight) and one at each
    # period to 30 s; a frame at each too
    assert counts['/fts/cmd'] == 3001 and counts['/mocap/quad/pose'] == 3001


def test_dynamic_decoder_and_rclpy_agree(hover_bag):
    """The schema text in the bag decodes to the same values rclpy deserialises."""
    path = hover_bag[0]
    from nav_msgs.msg import Odometry
    with BagReader(path) as bag:
        for i, m in enumerate(bag.messages(['/sim/truth/odom'])):
            native = deserialize_message(m.data, Odometry)
            assert m.message.pose.pose.position.x == native.pose.pose.position.x
            assert m.message.twist.twist.angular.z == native.twist.twist.angular.z
            if i > 50:
                break


def test_fts_analyze_reproduces_fts_sim(hover_bag):
    path, _, sim_record, _ = hover_bag
    record, series = analyze_bag(path)
    for key in ('steady_state_error_m', 'rise_time_s', 'max_swing_deg', 'rms_swing_deg',
                'swing_settle_s', 'final_position_m', 'min_altitude_m', 'max_motor_speed_rad_s',
                'observer_convergence_s', 'duration_s', 'scenario', 'controller'):
        assert record[key] == sim_record[key], key


def test_cli_json_and_plot(tmp_path, hover_bag):
    path = hover_bag[0]
    out = tmp_path / 'm.json'
    png = tmp_path / 'fig.png'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.analysis.cli', str(path), '--json',
                           str(out), '--plot', str(png)], capture_output=True, text=True,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())['controller'] == 'proposed'
    assert png.stat().st_size > 20_000


def test_raw_write_read_round_trip(tmp_path):
    path = tmp_path / 'raw.mcap'
    msgs = [ros.goal_msg(i, [i, 2 * i, 3.0]) for i in range(100)]
    with BagWriter(path) as bag:
        bag.add_topic('/fts/goal', 'geometry_msgs/msg/PointStamped', TOPICS['/fts/goal'].qos)
        for i, m in enumerate(msgs):
            bag.write('/fts/goal', serialize_message(m), 1000 + i, 900 + i)
    with BagReader(path) as bag:
        got = list(bag.messages())
        assert bag.message_counts() == {'/fts/goal': 100}
    assert [g.log_time_ns for g in got] == [1000 + i for i in range(100)]
    assert [g.publish_time_ns for g in got] == [900 + i for i in range(100)]
    assert [ros.goal_from_msg(g.message)[1][1] for g in got] == [2.0 * i for i in range(100)]


def test_bad_bags_are_named(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='junk.mcap'):
        BagReader(junk).open()
    with pytest.raises(BagError, match='cannot open'):
        BagReader(tmp_path / 'missing.mcap').open()
    with pytest.raises(BagError, match='unknown compression'):
        BagWriter(tmp_path / 'x.mcap', compression='gzip')
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.analysis.cli', str(junk)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and 'junk.mcap' in proc.stderr


def test_unknown_type_has_a_clear_error(tmp_path):
    with BagWriter(tmp_path / 'x.mcap') as bag:
        with pytest.raises(BagError, match='not installed'):
            bag.add_topic('/x', 'no_such_msgs/msg/Thing', TOPICS['/fts/goal'].qos)
