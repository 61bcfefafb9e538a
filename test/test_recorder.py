"""Recorder and replay over real DDS: nothing lost, SIGKILL leaves a readable bag, timing kept."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from fts_aerial.bag.errors import BagError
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


def _in_bag(bag, since_ns=0):
    """Messages per topic the recorder has flushed so far that were published from
    ``since_ns`` on (the bag is read while it is written: up to its last complete chunk)."""
    counts = {}
    try:
        with BagReader(bag) as reader:
            for m in reader.messages(decode=False):
                if m.publish_time_ns >= since_ns:
                    counts[m.topic] = counts.get(m.topic, 0) + 1
    except BagError:
        pass  # not written yet
    return counts


def _publish(probe, streams, seconds, bag):
    """Stream every topic at its rate for ``seconds`` once the recorder records them all.

    The recorder subscribes to a topic only once it has discovered its publisher; the
    publisher's side of the match can come before the recorder's, and what is sent between
    the two is not delivered. So one message per topic is sent again until the bag holds every
    topic; only what is published after that counts. The published count per topic and the
    publication time of the first counted message [ns] are returned.
    """
    pubs = {name: probe.node.create_publisher(t, name, QOS) for name, t, _ in streams}
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 60,
             'the recorder to match every topic')

    def warm() -> bool:
        for name, msg_type, _ in streams:
            pubs[name].publish(msg_type())
        return set(_in_bag(bag)) >= set(pubs)
    wait_for(warm, 60, 'a first message of every topic in the bag', step=0.1)
    start_ns = time.time_ns()
    sent = {name: 0 for name, _, _ in streams}
    t0 = time.monotonic()
    while (now := time.monotonic() - t0) < seconds:
        for name, msg_type, rate in streams:
            while sent[name] < int(now * rate):
                msg = msg_type()
                msg.header.stamp = ros.ns_to_time(time.time_ns())
                pubs[name].publish(msg)
                sent[name] += 1
        time.sleep(0.0005)  # the publication rate's resolution
    for p in pubs.values():
        assert p.wait_for_all_acked(Duration(seconds=60)), 'the recorder did not acknowledge'
    return sent, start_ns


def test_recorder_keeps_every_message(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / 'all.mcap'
    names = [name for name, _, _ in STREAMS]
    rec = _recorder(bag, domain, '[' + ','.join(names) + ']')
    probe = Probe(domain)
    try:
        sent, start_ns = _publish(probe, STREAMS, 3.0, bag)
        # acknowledged means in the recorder's queue: wait until it has written them all
        try:
            wait_for(lambda: _in_bag(bag, start_ns) == sent, 60, 'every message in the bag',
                     step=0.25)
        except AssertionError:
            pass  # the counts below say which are missing
    finally:
        probe.close()
    rec.send_signal(signal.SIGINT)
    out = rec.communicate(timeout=60)[0].decode()
    assert rec.returncode == 0, out
    assert sum(sent.values()) > 10_000
    with BagReader(bag) as reader:
        assert reader.finalised
        assert set(reader.message_counts()) >= set(names)
    counts = _in_bag(bag, start_ns)
    for name in names:
        assert counts[name] == sent[name], (name, counts[name], sent[name], out)
    assert ' 0 lost, 0 write errors' in out


@pytest.mark.stall_tolerance(0.5, why='the recorder flushes every 0.5 s')
def test_sigkill_loses_at_most_the_last_second(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / 'killed.mcap'
    streams = STREAMS[6:9]
    rec = _recorder(bag, domain, '[' + ','.join(n for n, _, _ in streams) + ']')
    probe = Probe(domain)
    try:
        sent, start_ns = _publish(probe, streams, 3.0, bag)
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=30)
    finally:
        probe.close()
    with BagReader(bag) as reader:
        assert not reader.finalised
        stamps = [m.log_time_ns for m in reader.messages()]
    assert stamps == sorted(stamps)
    counts = _in_bag(bag, start_ns)
    for name, _, rate in streams:
        # flushed every 0.5 s: what came in the last second at most is lost
        assert sent[name] - rate * 1.0 <= counts.get(name, 0) <= sent[name], \
            (name, counts.get(name), sent[name])


@pytest.mark.stall_tolerance(0.5, why='the replay keeps its timing within 0.5 s')
def test_replay_keeps_timing_and_filters_topics(tmp_path):
    """A bag of mocap poses at 100 Hz (plus another topic) replayed at rate 2 with a topic
    filter: every pose arrives, in order, 5 ms apart for 5 s (best effort; the replay exits right
    after its last one: at most 2 lost at the end), and the other topic is not even offered.

    The replay starts once its topic has a subscriber (discovery here takes up to about 3 s),
    so the probe hears the bag from its first poses on: the replay's side of a match can come a
    moment before the probe's, and a best-effort pose sent in between is not taken (seen once
    for the first pose in a loaded run).
    """
    poses = 1000
    bag = tmp_path / 'mocap.mcap'
    with BagWriter(bag) as w:
        w.add_topic('/mocap/quad/pose', 'geometry_msgs/msg/PoseStamped', SENSOR_DATA)
        w.add_topic('/other', 'geometry_msgs/msg/PointStamped', RELIABLE)
        for k in range(poses):
            t = 1_000_000_000 + k * 10_000_000
            w.write('/mocap/quad/pose', serialize_message(
                ros.pose_msg(t, [k * 0.01, 0, 1], [1, 0, 0, 0])), t)
            w.write('/other', serialize_message(PointStamped()), t)
    domain = fresh_domain()
    probe = Probe(domain)
    got, other, offered = [], [], []

    def on_pose(msg):
        got.append((time.monotonic(), ros.pose_from_msg(msg)))
    try:
        poses_sub = probe.subscribe(
            PoseStamped, '/mocap/quad/pose',
            QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT), on_pose)
        probe.subscribe(PointStamped, '/other', QoSProfile(depth=200),
                        lambda m: other.append(m))
        proc = subprocess.Popen(
            [sys.executable, '-m', 'fts_aerial.nodes.replay', '--ros-args', '-p',
             f'bag:={bag}', '-p', 'rate:=2.0', '-p', 'topics:=[/mocap/quad/pose]'],
            cwd=ROOT, env=live_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        try:
            # while the poses come, the replay's node is known to the probe: its topics too
            wait_for(lambda: got or proc.poll() is not None, 60, 'the first replayed pose')
            offered.append(probe.node.count_publishers('/other'))
            out = proc.communicate(timeout=60)[0]
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 0, out
        # everything it sent is with the probe once it has left; take what is still queued
        wait_for(lambda: probe.node.count_publishers('/mocap/quad/pose') == 0, 30,
                 'the replay to leave the graph')
        probe.stop_spinning()
        for msg in probe.take_queued(poses_sub):
            on_pose(msg)
    finally:
        probe.close()
    assert offered == [0] and not other
    ks = [round(p[1][0] / 0.01) for _, p in got]
    assert ks and ks[0] < 10, f'the first pose heard is number {ks[:1]}'
    assert ks == list(range(ks[0], ks[0] + len(ks))), 'poses lost or out of order'
    assert len(ks) >= poses - ks[0] - 2, f'the last {poses - ks[0] - len(ks)} poses lost'
    gaps = np.diff([t for t, _ in got])
    assert np.median(gaps) == pytest.approx(0.005, abs=0.0015)
    # rate 2: the bag's time between the first pose heard and the last, halved
    # (10 %: a loaded machine can hold the probe's first poses back by a third of a second)
    assert got[-1][0] - got[0][0] == pytest.approx((ks[-1] - ks[0]) * 0.005, abs=0.5)


def test_replay_refuses_a_bad_bag(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'nope')
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.nodes.replay', '--ros-args',
                           '-p', f'bag:={junk}'], cwd=ROOT, env=live_env(fresh_domain()),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'junk.mcap' in proc.stderr and 'not a readable MCAP file' in proc.stderr
