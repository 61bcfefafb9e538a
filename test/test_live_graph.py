"""The live graph over real DDS (loopback, a domain per test): flights, bad input, failures."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import MultiDOFJointState

from fts_aerial.analysis.cli import analyze_bag
from fts_aerial.bag.reader import BagReader
from fts_aerial.core.plant import PlantState
from fts_aerial.nodes.qos import topic_qos
from msg_adapters import ros

from test_viz import check_viz_bag
from live_helpers import (CONTROL_PATH_STALL, LOCKSTEP_TOLERANCE, Bringup, DiagnosticsWatch, Probe,
                          assert_bag_finite, fresh_domain, lockstep_vs_offline, wait_for)

pytestmark = pytest.mark.live

GOAL = np.array([1.0, 1.2, 1.8])


def test_live_graph_agrees_with_the_offline_simulator(tmp_path):
    """In lockstep (bringup's default clock) the live graph flies fts-sim's flight.

    Every command at fts-sim's instant and within the sums' rounding of its value, the ground
    truth too; so the metrics are the offline ones. The bag starts with the flight and holds
    the viz node's topics.
    """
    from fts_aerial.sim.cli import simulate
    run = Bringup(['--scenario', 'flight_blade_damage', '--duration', '15'], fresh_domain(),
                  tmp_path / 'live')
    offline, _ = simulate('flight_blade_damage', ['proposed'], duration=15.0)
    assert run.wait(timeout=180) == 0, run.output()
    assert 'flight over: its 15 s are flown' in run.output(), run.output()
    assert re.search(r'real-time factor \d+\.\d\d', run.output()), run.output()
    live = json.loads((tmp_path / 'live' / 'metrics.json').read_text())
    off = offline[0]
    same = lockstep_vs_offline(tmp_path / 'live' / 'run.mcap', 'flight_blade_damage', [], 15.0)
    assert same['commands'] == same['rows'] == 1501 and same['same_instants'], same
    assert same['truth_matched'] == same['truth_sent'] == 1501, same  # 100 Hz frames
    assert max(same['thrust_n'], same['torque_nm'], same['position_m'],
               same['state_m']) < LOCKSTEP_TOLERANCE, same
    # the bag holds the estimates from the flight's first instant on
    first: dict[str, int] = {}
    with BagReader(tmp_path / 'live' / 'run.mcap') as bag:
        for m in bag.messages(['/sim/truth/odom', '/fts/disturbance/force',
                               '/fts/disturbance/torque', '/sim/truth/disturbance/force',
                               '/fts/cmd']):
            first.setdefault(m.topic, m.log_time_ns)
    assert len(first) == 5 and len(set(first.values())) == 1, first  # all at take-off
    # the viz node's topics: decoded by rclpy and rosbags, the state topics' poses, 30 Hz of
    # the flight's (simulated) time
    counts = check_viz_bag(tmp_path / 'live' / 'run.mcap')
    assert counts['/tf'] > 20 * 15 and counts['/fts/viz/markers'] > 20 * 15, counts
    assert counts['/fts/viz/path'] > 3 * 15, counts  # the tracks at 5 Hz
    colors = counts['rotor_colors']  # the plant's rotor health: rotor 2 cut
    assert colors[1][0] > 0.05 and colors[0] == (0.0, 1.0), colors
    assert live['final_position_m'] == pytest.approx(off['final_position_m'], abs=1e-9)
    assert live['max_swing_deg'] == pytest.approx(off['max_swing_deg'], abs=1e-6)
    # the observer settles as fast live as offline after each cut (the bag's damage marks sit
    # on the frame that shows the damage)
    for ev_live, ev_off in zip(live['observer_convergence_s'], off['observer_convergence_s'],
                               strict=True):
        assert ev_live['rotor'] == ev_off['rotor']
        for a, b in zip([ev_live['thrust_s'], *ev_live['torque_s']],
                        [ev_off['thrust_s'], *ev_off['torque_s']]):
            assert a is not None and b is not None and abs(a - b) < 0.011, (ev_live, ev_off)


@CONTROL_PATH_STALL
def test_bad_input_never_crashes_nor_leaks_non_finite_values(tmp_path):
    """NaN pose, non-unit quaternion, 0.3 s payload occlusion, 2 s mocap dropout, goal outside
    the fence, NaN goal -- in one flight."""
    overlay = tmp_path / 'faults.yaml'
    overlay.write_text(
        '/fts/plant:\n  ros__parameters:\n    scenario:\n      mocap:\n'
        '        payload_occlusions_s: [3.0, 3.3]\n        dropouts_s: [6.0, 8.0]\n'
        '/fts/controller:\n  ros__parameters:\n    failsafe:\n      descent_fraction: 0.02\n')
    domain = fresh_domain()
    run = Bringup(['--scenario', 'flight_blade_damage', '--duration', '0', '--params',
                   str(overlay)], domain, tmp_path / 'bad')
    run.wait_up()
    probe = Probe(domain)
    try:
        watch = DiagnosticsWatch(probe)
        quad_pub = probe.node.create_publisher(PoseStamped, '/mocap/quad/pose',
                                               topic_qos('/mocap/quad/pose'))
        goal_pub = probe.node.create_publisher(PointStamped, '/fts/goal',
                                               topic_qos('/fts/goal'))
        cmds = []
        probe.subscribe(MultiDOFJointState, '/fts/cmd', topic_qos('/fts/cmd'),
                        lambda m: cmds.append(ros.cmd_from_msg(m)))
        wait_for(lambda: len(cmds) > 50, 60, 'commands')
        wait_for(lambda: quad_pub.get_subscription_count() >= 2
                 and goal_pub.get_subscription_count() >= 2, 60, 'the probe to be matched')
        # best effort: the bad samples go again until the estimator has counted both kinds (its
        # side of the match can come after ours)
        bad = ros.pose_msg(time.time_ns(), [float('nan'), 0.0, 1.5], [1.0, 0.0, 0.0, 0.0])
        skewed = ros.pose_msg(time.time_ns(), [0.0, 0.0, 1.5], [0.8, 0.1, 0.0, 0.0])

        def rejected() -> bool:
            quad_pub.publish(bad)
            quad_pub.publish(skewed)
            return all((watch.number('/fts/estimator', key) or 0) >= 1 for key in (
                'rejected_non_finite', 'rejected_non_unit_quaternion'))
        wait_for(rejected, 60, 'the estimator to reject the bad poses', 0.05)
        # reliable and latched, depth 1: the second goal only once the first was counted
        now = time.time_ns()
        goal_pub.publish(ros.goal_msg(now, [50.0, 0.0, 1.0]))  # outside the fence
        watch.wait('/fts/controller', 'goals_rejected', lambda n: n >= 1, 60, 'the fence')
        nan_goal = ros.goal_msg(now, [1.0, 1.2, 1.8])
        nan_goal.point.y = float('nan')
        goal_pub.publish(nan_goal)
        watch.wait('/fts/controller', 'goals_rejected', lambda n: n >= 2, 60, 'the NaN goal')
        # through the occlusion (3 s) and the dropout (6-8 s) and back to the goal, in the
        # plant's time
        watch.wait('/fts/plant', 'sim_time_s', lambda t: t >= 16.0, 120, 'the flight')
        assert run.proc.poll() is None, run.output()
        for c in cmds:
            assert c.is_finite()
    finally:
        probe.close()
    assert run.stop() == 0, run.output()
    logs = {p.stem: p.read_text() for p in (tmp_path / 'bad' / 'logs').glob('*.log')}
    assert 'rejected: outside the geofence' in logs['controller']
    assert 'rejected: non-finite coordinate' in logs['controller']
    assert 'failsafe' in logs['controller'] and 'state is back' in logs['controller']
    assert 'swing reported lost' in logs['estimator']
    bag = tmp_path / 'bad' / 'run.mcap'
    assert BagReader(bag).open().finalised  # SIGINT to bringup leaves a finalised bag
    assert_bag_finite(bag, injected=('/mocap/quad/pose', '/fts/goal'))
    diag = {}
    with BagReader(bag) as reader:
        for m in reader.messages(['/diagnostics']):
            for st in m.message.status:
                diag[st.name] = {kv.key: kv.value for kv in st.values}
    assert int(diag['/fts/estimator']['rejected_non_finite']) >= 1
    assert int(diag['/fts/estimator']['rejected_non_unit_quaternion']) >= 1
    assert int(diag['/fts/controller']['goals_rejected']) == 2
    assert int(diag['/fts/controller']['failsafe_commands']) > 0  # through the dropout
    record, _ = analyze_bag(bag)
    # the accepted goal (the scenario's) is still flown to after the dropout
    assert np.linalg.norm(np.array(record['final_position_m']) - GOAL) < 0.05, record


@CONTROL_PATH_STALL
def test_estimator_killed_in_flight(tmp_path):
    """The controller goes to its failsafe once the state is stale (50 ms without one, the
    stale timeout), never sooner, and its first failsafe command comes well before the
    vehicle's own failsafe (PX4's 1 s without setpoints); bringup reports the dead node and
    exits non-zero.

    In real time (``--clock wall``): the failsafe is the wall clock's, a vehicle's; in lockstep
    a dead node stops simulated time (the next test).
    """
    domain = fresh_domain()
    run = Bringup(['--scenario', 'flight_blade_damage', '--duration', '0', '--clock', 'wall'],
                  domain, tmp_path / 'kill')
    run.wait_up()
    probe = Probe(domain)
    states, cmds = [], []
    try:
        probe.subscribe(Odometry, '/fts/state/odom', topic_qos('/fts/state/odom'),
                        lambda m: states.append((time.monotonic(), ros.time_to_ns(
                            m.header.stamp))))
        probe.subscribe(MultiDOFJointState, '/fts/cmd', topic_qos('/fts/cmd'),
                        lambda m: cmds.append((time.monotonic(), ros.time_to_ns(
                            m.header.stamp), m)))
        # 4 s of control: the observer has converged on the blade damage (about 2.5 s), so
        # the failsafe's hover thrust is the damaged vehicle's
        wait_for(lambda: len(cmds) > 400, 60, 'commands')
        os.kill(run.pid_of('estimator'), signal.SIGKILL)
        # until bringup, seeing the dead node, has stopped the rest
        wait_for(lambda: run.proc.poll() is not None, 60, 'bringup to stop', 0.05)
    finally:
        probe.close()
    code = run.wait(timeout=60)
    assert code == 1
    assert 'node estimator exited with code -9' in run.output()
    last_rx, last_stamp = states[-1]
    state_stamps = {s for _, s in states}
    failsafe = [(rx, stamp, m) for rx, stamp, m in cmds if rx > last_rx
                and stamp not in state_stamps]
    assert failsafe, 'no failsafe command after the estimator died'
    first_rx, first_stamp, first = failsafe[0]
    # stamped when sent: not before the stale timeout after the last state's stamp
    assert (first_stamp - last_stamp) * 1e-9 >= 0.050, f'{(first_stamp - last_stamp) * 1e-6} ms'
    assert first_rx - last_rx < 1.0, f'{(first_rx - last_rx) * 1e3:.1f} ms'
    # level attitude at a thrust just below hover
    cmd = ros.cmd_from_msg(first)
    assert abs(cmd.rotation_desired[2, 2] - 1.0) < 1e-9
    assert 0.9 * 16.07 < cmd.thrust_n < 16.07 * 1.1
    for _, _, m in failsafe:
        assert ros.cmd_from_msg(m).is_finite()


def test_in_lockstep_a_node_that_stops_answering_is_named_and_the_run_ends(tmp_path):
    """SIGSTOP the controller in lockstep: simulated time stops with it (no failsafe: no time
    passes), the plant's watchdog names it after ``lockstep.timeout_s`` of the wall clock and
    exits 3, bringup says why and exits 1, and the bag so far is finalised."""
    overlay = tmp_path / 'watchdog.yaml'
    overlay.write_text('/fts/plant:\n  ros__parameters:\n    lockstep:\n      timeout_s: 2.0\n')
    domain = fresh_domain()
    run = Bringup(['--scenario', 'hover_blade_damage', '--duration', '0', '--params',
                   str(overlay)], domain, tmp_path / 'hang')
    run.wait_up()
    probe = Probe(domain)
    try:
        watch = DiagnosticsWatch(probe)
        watch.wait('/fts/plant', 'sim_time_s', lambda t: t >= 1.0, 60, 'the flight')
        pid = run.pid_of('controller')
        os.kill(pid, signal.SIGSTOP)
        try:
            code = run.wait(timeout=60)
        finally:
            with contextlib.suppress(ProcessLookupError):  # bringup has killed it
                os.kill(pid, signal.SIGCONT)
    finally:
        probe.close()
    out = run.output()
    assert code == 1, out
    assert 'node plant exited with code 3 (a node stopped answering in lockstep' in out, out
    plant_log = (tmp_path / 'hang' / 'logs' / 'plant.log').read_text()
    line = next(ln for ln in plant_log.splitlines() if 'lockstep: no answer for 2 s' in ln)
    assert '/fts/controller' in line, line
    assert '/fts/estimator: has not' not in line, line  # the one that hangs, not the others
    with BagReader(tmp_path / 'hang' / 'run.mcap') as bag:
        assert bag.finalised


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, exited but not reaped, does not)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def test_ctrl_c_pressed_again_while_the_nodes_stop_leaves_none_running(tmp_path):
    """The nodes run in their own sessions, so only bringup hears a Ctrl-C. Pressed again and
    again while bringup stops them (as an impatient user, or a test's stop racing a dead
    node's), it still stops every node before it exits, and the bag is finalised."""
    run = Bringup(['--scenario', 'hover_blade_damage', '--duration', '0'], fresh_domain(),
                  tmp_path / 'stop')
    pids = []
    try:
        run.wait_up()
        pids = [run.pid_of(n) for n in ('recorder', 'plant', 'estimator', 'controller')]
        run.wait_log('recorder', 'recording /fts/cmd')
        while run.proc.poll() is None:  # a Ctrl-C every 20 ms until bringup has ended
            run.proc.send_signal(signal.SIGINT)
            try:
                run.proc.wait(timeout=0.02)
            except subprocess.TimeoutExpired:
                pass
        code = run.wait(timeout=60)
        left = [pid for pid in pids if _alive(pid)]
    finally:
        if any(_alive(pid) for pid in pids):
            run.kill()
    assert not left, (left, run.output())
    # the Ctrl-Cs that came after the stop cut the bag's summary short, with a word, not a
    # traceback (exit 130, as a shell gives an interrupted command)
    out = run.output()
    assert 'fts-bringup: stopped on request' in out and 'Traceback' not in out, out
    assert code == 0 or (code == 130 and 'summary interrupted; the bag is complete' in out), out
    with BagReader(tmp_path / 'stop' / 'run.mcap') as bag:
        assert bag.finalised


def test_controller_waits_for_a_subscriber_that_applies_the_commands(tmp_path):
    """Recorders only watch /fts/cmd: with only them subscribed the controller must not run
    its observer on commands nobody applies (it would wind up and hit the vehicle when the
    plant matches late, as DDS discovery under load can). Once a consumer matches, control
    starts with the observer from zero."""
    overlay = tmp_path / 'monitors.yaml'
    overlay.write_text("/fts/controller:\n  ros__parameters:\n"
                       "    cmd_monitors: ['/fts/recorder_data', '/watch']\n")
    domain = fresh_domain()
    run = Bringup(['--only', 'controller,recorder', '--duration', '0', '--params', str(overlay)],
                  domain, tmp_path / 'monitors')
    run.wait_up()
    watch = Probe(domain, name='watch')
    consumer = None
    try:
        odom_pub = watch.node.create_publisher(Odometry, '/fts/state/odom',
                                               topic_qos('/fts/state/odom'))
        cmds, force = [], []
        watch.subscribe(MultiDOFJointState, '/fts/cmd', topic_qos('/fts/cmd'),
                        lambda m: cmds.append(m))
        watch.subscribe(Vector3Stamped, '/fts/disturbance/force',
                        topic_qos('/fts/disturbance/force'),
                        lambda m: force.append(ros.vector3_from_msg(m)[1]))
        # held 0.3 m below the goal's height (hover_blade_damage: z = 1.5 m): the controller
        # asks for more than hover thrust, the states do not rise, and the observer takes the
        # difference for a disturbance (level states alone would leave its estimate at zero)
        hover = PlantState(position=np.array([0.0, 0.0, 1.2]), velocity=np.zeros(3),
                           rotation=np.eye(3), angular_velocity=np.zeros(3))
        wait_for(lambda: odom_pub.get_subscription_count() >= 1, 60, 'the controller')

        def states(until):
            """Hover states at 100 Hz (a pacing, not a wait) until ``until()``, up to 60 s."""
            end = time.monotonic() + 60.0
            while time.monotonic() < end and not until():
                odom_pub.publish(ros.odom_msg(time.time_ns(), hover))
                time.sleep(0.01)
            assert until(), run.output()
        # the controller has the states and refuses to control: it says so once
        states(lambda: 'nothing that applies /fts/cmd has subscribed yet' in run.log('controller'))
        sent_refused = time.monotonic()
        states(lambda: time.monotonic() - sent_refused > 1.0)  # one more second of them
        assert cmds == [] and force == [], 'commands or estimates while only monitors subscribe'
        consumer = Probe(domain, name='consumer')
        consumer.subscribe(MultiDOFJointState, '/fts/cmd', topic_qos('/fts/cmd'),
                           lambda m: None)
        states(lambda: len(cmds) > 50 and len(force) > 50)  # once the consumer's name is known
        # the observer started when the consumer came, from its reset value; the states do not
        # follow the commands towards the goal, so from there it estimates a disturbance
        np.testing.assert_array_equal(force[0], np.zeros(3))
        assert max(np.linalg.norm(f) for f in force) > 0.01, force[-1]
    finally:
        if consumer is not None:
            consumer.close()
        watch.close()
    run.stop()
    log = (tmp_path / 'monitors' / 'logs' / 'controller.log').read_text()
    assert 'nothing that applies /fts/cmd has subscribed yet' in log
