"""Recorder and replay over real DDS: nothing lost, SIGKILL leaves a readable bag, timing kept."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from fts_aerial.bag.reader import BagReader
from fts_aerial.bag.writer import BagWriter
from fts_aerial.topics import RELIABLE, SENSOR_DATA
from msg_adapters import ros

from live_helpers import ROOT, Probe, fresh_domain, live_env, wait_for

pytestmark = pytest.mark.live

# a dozen topics at 100-1000 Hz
STREAMS = [(f'/test/pose{i}', PoseStamped, rate) for i, rate in enumerate([1000, 1000, 500])] + \
    [(f'/test/imu{i}', Imu, rate) for i, rate in enumerate([500, 200, 200])] + \
    [(f'/test/vec{i}', Vector3Stamped, rate) for i, rate in enumerate([200, 100, 100])] + \
    [(f'/test/joint{i}', JointState, rate) for i, rate in enumerate([100, 100, 100])]

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def _recorder(path, domain, topics):
    return subprocess.Popen(
        [sys.executable, '-m', 'fts_aerial.nodes.recorder', '--ros-args', '-p',
         f'output:={path}', '-p', f'topics:={topics}'], cwd=ROOT, env=live_env(domain),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _publish(probe, streams, seconds):
    pubs = {name: probe.node.create_publisher(t, name, QOS) for name, t, _ in streams}
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20,
             'the recorder to match every topic')
    time.sleep(0.5)
    sent = {name: 0 for name, _, _ in streams}
    t0 = time.monotonic()
    while (now := time.monotonic() - t0) < seconds:
        for name, msg_type, rate in streams:
            while sent[name] < int(now * rate):
                msg = msg_type()
                msg.header.stamp = ros.ns_to_time(time.time_ns())
                pubs[name].publish(msg)
                sent[name] += 1
        time.sleep(0.0005)
    for p in pubs.values():
        p.wait_for_all_acked()
    return sent


def test_recorder_keeps_every_message(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / 'all.mcap'
    names = [name for name, _, _ in STREAMS]
    rec = _recorder(bag, domain, '[' + ','.join(names) + ']')
    probe = Probe(domain)
    try:
        sent = _publish(probe, STREAMS, 3.0)
        time.sleep(1.0)
    finally:
        probe.close()
    rec.send_signal(signal.SIGINT)
    out = rec.communicate(timeout=30)[0].decode()
    assert rec.returncode == 0, out
    assert sum(sent.values()) > 10_000
    with BagReader(bag) as reader:
        assert reader.finalised
        counts = reader.message_counts()
        assert set(counts) >= set(names)
    for name in names:
        assert counts[name] == sent[name], (name, counts[name], sent[name], out)
    assert ' 0 lost, 0 write errors' in out


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / 'killed.mcap'
    streams = STREAMS[6:9]
    rec = _recorder(bag, domain, '[' + ','.join(n for n, _, _ in streams) + ']')
    probe = Probe(domain)
    try:
        sent = _publish(probe, streams, 3.0)
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        probe.close()
    with BagReader(bag) as reader:
        assert not reader.finalised
        counts = reader.message_counts()
        stamps = [m.log_time_ns for m in reader.messages()]
    assert stamps == sorted(stamps)
    for name, _, rate in streams:
        assert counts[name] >= sent[name] - rate * 1.0, (name, counts[name], sent[name])


def test_replay_keeps_timing_and_filters_topics(tmp_path):
    """A bag of 100 mocap poses at 100 Hz (plus another topic) replayed at rate 2 with a topic
    filter: every pose arrives, 5 ms apart, nothing else."""
    bag = tmp_path / 'mocap.mcap'
    with BagWriter(bag) as w:
        w.add_topic('/mocap/quad/pose', 'geometry_msgs/msg/PoseStamped', SENSOR_DATA)
        w.add_topic('/other', 'geometry_msgs/msg/PointStamped', RELIABLE)
        for k in range(100):
            t = 1_000_000_000 + k * 10_000_000
            w.write('/mocap/quad/pose', serialize_message(
                ros.pose_msg(t, [k * 0.01, 0, 1], [1, 0, 0, 0])), t)
            w.write('/other', serialize_message(PointStamped()), t)
    domain = fresh_domain()
    probe = Probe(domain)
    got, other = [], []
    try:
        probe.subscribe(PoseStamped, '/mocap/quad/pose',
                        QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT),
                        lambda m: got.append((time.monotonic(), ros.pose_from_msg(m))))
        probe.subscribe(PointStamped, '/other', QoSProfile(depth=200),
                        lambda m: other.append(m))
        proc = subprocess.run(
            [sys.executable, '-m', 'fts_aerial.nodes.replay', '--ros-args', '-p',
             f'bag:={bag}', '-p', 'rate:=2.0', '-p', 'topics:=[/mocap/quad/pose]'],
            cwd=ROOT, env=live_env(domain), capture_output=True, text=True, timeout=60)
        time.sleep(0.3)
    finally:
        probe.close()
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert len(got) >= 98 and not other
    xs = [p[1][0] for _, p in got]
    assert xs == sorted(xs)
    gaps = np.diff([t for t, _ in got])
    assert np.median(gaps) == pytest.approx(0.005, abs=0.0015)
    assert (got[-1][0] - got[0][0]) == pytest.approx(0.495, abs=0.1)


def test_replay_refuses_a_bad_bag(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'nope')
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.nodes.replay', '--ros-args',
                           '-p', f'bag:={junk}'], cwd=ROOT, env=live_env(fresh_domain()),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'junk.mcap' in proc.stderr and 'not a readable MCAP file' in proc.stderr
