"""Helpers for tests over real DDS: a bringup run in the background and a probe node.

Readiness is waited for, never slept for: discovery between two processes on this machine
takes from under a millisecond to one participant announcement period (about 3 s with Fast DDS,
loaded or not), so every wait here polls for what it needs (a matched endpoint, a first message,
a log line, a diagnostics value) up to a generous deadline.

ROS domains: each test takes one with :func:`fresh_domain`. The search starts at
``FTS_TEST_DOMAIN_BASE`` when set (else at a place spread by the process id) and skips the
session's own ``ROS_DOMAIN_ID``, the domains another test session holds (a lock file per domain
under the temporary directory, held until the process ends) and the domains where some DDS
participant is already running, so two sessions at once never share a domain.
"""

from __future__ import annotations

import fcntl
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any, Callable

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

ROOT = Path(__file__).resolve().parents[1]

DOMAIN_MIN, DOMAIN_MAX = 1, 101  # ROS 2's safe domain ids on Linux; 0 is everyone's default
CLAIMS_DIR = Path(tempfile.gettempdir()) / 'fts_aerial_test_domains'
_claims: dict[int, IO[str]] = {}  # the domains this session holds, lock files kept open

#: a flight through the control path (plant, estimator, controller, bridge under SCHED_FIFO)
#: tolerates no stall of it longer than the controller's stale-state timeout (50 ms,
#: params/controller.yaml): past that it flies its failsafe instead (test/stall_plugin.py)
CONTROL_PATH_STALL = pytest.mark.stall_tolerance(
    0.05, monitor='fifo', why="the control path's stale-state timeout, params/controller.yaml")


def _domain_base() -> int:
    """Where the search for a free domain starts."""
    text = os.environ.get('FTS_TEST_DOMAIN_BASE', '').strip()
    if not text:
        return 10 + os.getpid() % 40
    try:
        base = int(text)
    except ValueError:
        raise ValueError(f'FTS_TEST_DOMAIN_BASE={text!r}: not an integer') from None
    if not DOMAIN_MIN <= base <= DOMAIN_MAX:
        raise ValueError(f'FTS_TEST_DOMAIN_BASE={base}: outside {DOMAIN_MIN}-{DOMAIN_MAX}')
    return base


_next_domain = [_domain_base()]


def participants_in(domain: int, participant_ids: int = 4) -> bool:
    """Whether a DDS participant of this machine runs in ``domain``.

    Looked up without sending anything: RTPS gives participant ``i`` of domain ``d`` the
    metatraffic unicast port 7400 + 250 d + 10 + 2 i, which it binds; a port that cannot be
    bound on 127.0.0.1 is taken.
    """
    for pid in range(participant_ids):
        port = 7400 + 250 * domain + 10 + 2 * pid
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(('127.0.0.1', port))
            except OSError:
                return True
    return False


def _claim(domain: int) -> bool:
    """Hold ``domain`` for this session if no one else holds or uses it."""
    if domain in _claims or str(domain) == os.environ.get('ROS_DOMAIN_ID', '').strip():
        return False
    CLAIMS_DIR.mkdir(parents=True, exist_ok=True)
    lock = open(CLAIMS_DIR / f'{domain}.lock', 'a')
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        return False  # another test session holds it
    if participants_in(domain):
        lock.close()  # (closing releases the lock)
        return False
    _claims[domain] = lock
    return True


def fresh_domain() -> int:
    """A ROS_DOMAIN_ID that no other test, of this session or another, uses."""
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    for _ in range(span):
        domain = _next_domain[0]
        _next_domain[0] = DOMAIN_MIN + (domain + 1 - DOMAIN_MIN) % span
        if _claim(domain):
            return domain
    raise AssertionError(f'no free ROS domain in {DOMAIN_MIN}-{DOMAIN_MAX}: this session holds '
                         f'{len(_claims)}, other sessions or running graphs the rest')


def live_env(domain: int) -> dict[str, str]:
    """Environment for child processes: loopback discovery, our domain."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def loaded_host_preflight(folder: Path) -> Path:
    """A /fts/preflight section for a shared 2-core test host (give it with ``--params``).

    A loaded machine's receive latencies (p95 up to 30 ms seen), the Python plant's stalls
    (frames up to 160 ms apart, once 333 ms, which took the rate over the 3 s check to
    89 Hz; once 666 ms in a busy CI run, the frames and the IMU stopped together while the
    SCHED_FIFO probe woke within 1 ms: 78 Hz over the check) and the stale-state failsafe
    commands a stall brings are not the failures under test; the lab thresholds are tested on
    their own (test_preflight.py).
    """
    path = Path(folder) / 'preflight_loaded_host.yaml'
    path.write_text('/fts/preflight:\n  ros__parameters:\n    preflight:\n'
                    '      max_latency_s: 0.1\n      max_gap_periods: 80.0\n'
                    '      rate_tolerance: 0.3\n      max_failsafe_commands: 40\n')
    return path


def run_preflight(env: dict[str, str], params_file: Path, *args: str, discovery: float = 60.0,
                  duration: float = 2.0) -> tuple[int, dict[str, dict[str, str]], str]:
    """``fts-preflight`` as a user runs it, with a parameter file (the loaded-host thresholds).

    Returns (exit code, its rows by check when ``--json`` is among ``args``, what it printed).
    """
    import json
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.preflight', *args, '--duration',
                           str(duration), '--discovery-timeout', str(discovery),
                           '--params-file', str(params_file)], cwd=ROOT, capture_output=True,
                          text=True, timeout=discovery + duration + 90.0, env=env)
    rows = {}
    if '--json' in args and proc.stdout.strip():
        rows = {r['check']: r for r in json.loads(proc.stdout)['rows']}
    return proc.returncode, rows, proc.stdout + proc.stderr


class Bringup:
    """``fts-bringup`` as a child process (stopped with SIGINT like a user's Ctrl-C)."""

    started: list['Bringup'] = []  # for :meth:`stop_leftovers`

    def __init__(self, args: list[str], domain: int, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.out_path = run_dir / 'bringup.out'
        run_dir.mkdir(parents=True, exist_ok=True)
        self._out = open(self.out_path, 'wb')
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'fts_aerial.bringup', '--record', str(run_dir),
             '--domain-id', str(domain), '--quiet', *args],
            cwd=ROOT, env=live_env(domain), stdout=self._out, stderr=subprocess.STDOUT)
        Bringup.started.append(self)

    @classmethod
    def stop_leftovers(cls) -> None:
        """Stop every bringup a test left running (an assertion failed before it stopped it).

        A graph left running would go on publishing on its domain, transient-local goal
        included, into whichever later test is given that domain.
        """
        for run in cls.started:
            if run.proc.poll() is None:
                run.proc.send_signal(signal.SIGINT)
                try:
                    run.proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    run.kill()
            if not run._out.closed:
                run._out.close()
        cls.started.clear()

    def output(self) -> str:
        """What bringup printed so far."""
        if not self._out.closed:
            self._out.flush()
        return self.out_path.read_text(errors='replace')

    def wait_up(self, timeout: float = 60.0) -> None:
        """Wait until bringup reports every node up (its line ``graph up: ...``)."""
        self._wait_text(lambda: self.output(), '  graph up: ', timeout, 'the graph to come up')

    def log(self, node: str) -> str:
        """What ``node`` logged so far (bringup writes each node's output to logs/NODE.log)."""
        path = self.run_dir / 'logs' / f'{node}.log'
        return path.read_text(errors='replace') if path.exists() else ''

    def wait_log(self, node: str, text: str, timeout: float = 60.0) -> None:
        """Wait until ``node`` has logged ``text``."""
        self._wait_text(lambda: self.log(node), text, timeout, f'{node} to log {text!r}')

    def _wait_text(self, read: Callable[[], str], text: str, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while text not in read():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                state = 'bringup ended' if self.proc.poll() is not None else 'timed out'
                raise AssertionError(f'{state} waiting for {what}:\n{self.output()}')
            time.sleep(0.1)

    def pid_of(self, node: str) -> int:
        """The pid bringup printed for ``node``."""
        m = re.search(rf'{node}\s+up \(pid (\d+)\)', self.output())
        assert m, self.output()
        return int(m.group(1))

    def stop(self, timeout: float = 60.0) -> int:
        """SIGINT and wait for the summary."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self._out.close()
        return code

    def kill(self) -> None:
        """SIGKILL bringup and the nodes it started.

        The nodes run in their own sessions: they would outlive bringup and load, or publish
        into, the tests after this one.
        """
        self.proc.kill()
        self.proc.wait()
        for pid in map(int, re.findall(r' up \(pid (\d+)\)', self.output())):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float) -> int:
        """Wait for bringup to end by itself (--duration)."""
        code = self.proc.wait(timeout=timeout)
        self._out.close()
        return code


class Probe:
    """A test-side rclpy node on a given domain, spun in a background thread."""

    def __init__(self, domain: int, name: str = 'probe') -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 -- shutdown while spinning
            pass

    def subscribe(self, msg_type: Any, topic: str, qos: Any,
                  callback: Callable[[Any], None]) -> Any:
        """A subscription whose callback runs in the spin thread."""
        return self.node.create_subscription(msg_type, topic, callback, qos)

    def stop_spinning(self) -> None:
        """Run no more callbacks; what is still queued stays for :meth:`take_queued`."""
        self.executor.shutdown(timeout_sec=10.0)
        self._thread.join(timeout=10.0)

    @staticmethod
    def take_queued(sub: Any) -> list[Any]:
        """The messages still queued on ``sub``, oldest first (after :meth:`stop_spinning`)."""
        out = []
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return out
            out.append(taken[0])

    def close(self) -> None:
        """Leave the graph."""
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def _all_floats(obj: Any, depth: int = 0) -> Any:
    """Every float inside a decoded message."""
    if depth > 12:
        return
    if isinstance(obj, float):
        yield obj
    elif isinstance(obj, (list, tuple)):
        for item in obj:
            yield from _all_floats(item, depth + 1)
    elif hasattr(obj, '__slots__') or hasattr(obj, '__dict__'):
        names = getattr(obj, '__slots__', None) or list(vars(obj))
        for name in names:
            if not name.startswith('__'):
                yield from _all_floats(getattr(obj, name, None), depth + 1)


def assert_bag_finite(path: Path, injected: tuple[str, ...] = ()) -> None:
    """No node published a non-finite number, in a bag of more than 1000 messages.

    The test's own bad inputs, on ``injected``, aside.
    """
    import math

    from fts_aerial.bag.reader import BagReader
    count = 0
    with BagReader(path) as bag:
        for m in bag.messages():
            if m.topic in injected:
                continue
            for value in _all_floats(m.message):
                assert math.isfinite(value), f'non-finite value on {m.topic}'
            count += 1
    assert count > 1000


def wait_for(predicate: Callable[[], bool], timeout: float, what: str,
             step: float = 0.02) -> None:
    """Poll ``predicate`` every ``step`` s until true, else fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what}')
        time.sleep(step)


class DiagnosticsWatch:
    """The latest /diagnostics values of every node the probe hears (values as floats)."""

    def __init__(self, probe: Probe) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from fts_aerial.nodes.qos import topic_qos
        self._lock = threading.Lock()
        self._latest: dict[str, dict[str, str]] = {}
        self._reports: dict[str, int] = {}
        probe.subscribe(DiagnosticArray, '/diagnostics', topic_qos('/diagnostics'), self._on)

    def _on(self, msg: Any) -> None:
        with self._lock:
            for status in msg.status:
                self._latest[status.name] = {kv.key: kv.value for kv in status.values}
                self._reports[status.name] = self._reports.get(status.name, 0) + 1

    def reports(self, node: str) -> int:
        """How many reports of ``node`` came so far."""
        with self._lock:
            return self._reports.get(node, 0)

    def wait_report(self, node: str, timeout: float = 60.0) -> dict[str, str]:
        """Wait for a report of ``node`` made after this call (the next one); its values."""
        seen = self.reports(node)
        wait_for(lambda: self.reports(node) > seen, timeout, f'a report of {node}', 0.05)
        return self.values(node)

    def values(self, node: str) -> dict[str, str]:
        """The last report of ``node`` (e.g. '/fts/plant'), empty before the first."""
        with self._lock:
            return dict(self._latest.get(node, {}))

    def number(self, node: str, key: str) -> float | None:
        """One value of the last report as a float, None if absent or not a number."""
        try:
            return float(self.values(node)[key])
        except (KeyError, ValueError):
            return None

    def wait(self, node: str, key: str, predicate: Callable[[float], bool], timeout: float,
             what: str) -> float:
        """Wait until ``predicate(value)`` holds for ``node``'s ``key``; that value."""
        def ready() -> bool:
            value = self.number(node, key)
            return value is not None and predicate(value)
        try:
            wait_for(ready, timeout, what, 0.05)
        except AssertionError as exc:
            raise AssertionError(f'{exc} ({node} {key}: last {self.number(node, key)})') from None
        value = self.number(node, key)
        assert value is not None
        return value


#: how closely a lockstep flight's commands and ground truth follow fts-sim's rows: the same
#: steps in the same order, only a few sums taken in another order (5e-12 N measured)
LOCKSTEP_TOLERANCE = 1e-9


def lockstep_vs_offline(bag: Path, scenario: str, overlays: list[str], duration_s: float,
                        controller: str = 'proposed') -> dict[str, Any]:
    """A lockstep flight's bag against fts-sim's flight of the same scenario.

    The commands (/fts/cmd) row by row at the same instants from the first (t = 0) and the
    plant's ground truth (/sim/truth/odom) where its capture instant is a row's, and the
    estimator's states (/fts/state/odom) against the estimate each row used, at its stamp:
    the counts, whether the instants are the same, and the largest differences (thrust [N],
    torque [N m], position and estimated position [m]; nan: none to compare).
    """
    import numpy as np

    from fts_aerial.bag.reader import BagReader
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.runner import run_closed_loop
    from msg_adapters import cdr
    cmds, odom, states = [], [], []
    with BagReader(bag) as reader:
        for m in reader.messages(['/fts/cmd', '/sim/truth/odom', '/fts/state/odom'],
                                 decode=False):
            if m.topic == '/fts/cmd':
                c = cdr.cmd_floats_from_cdr(m.data)
                cmds.append((c.stamp_ns, c.thrust_n, *c.torque_nm))
            else:
                t, s = cdr.odom_parts_from_cdr(m.data)
                (odom if m.topic == '/sim/truth/odom' else states).append((t, *s.position))
    live, truth, est = np.array(cmds), np.array(odom), np.array(states)
    t0 = int(live[0, 0])
    rows = run_closed_loop(load_scenario(scenario, overlays), controller,
                           duration_s=duration_s).arrays()
    n = min(len(live), len(rows['stamp_ns']))
    at = np.array([int(c[0]) - t0 for c in cmds[:n]], dtype=np.int64)

    def match(samples: list[Any], stamps: Any) -> tuple[Any, Any]:
        seen = np.array([int(o[0]) - t0 for o in samples], dtype=np.int64)
        k = np.searchsorted(stamps, seen)
        return k, (k < len(stamps)) & (stamps[np.minimum(k, len(stamps) - 1)] == seen)
    k, matched = match(odom, rows['stamp_ns'])
    # the estimate each row's command used, at its own stamp (a stamp used by two rows once)
    first_use = np.unique(rows['est_stamp_ns'], return_index=True)[1]
    est_rows = {int(rows['est_stamp_ns'][i]): i for i in first_use}
    est_k = np.array([est_rows.get(int(o[0]) - t0, -1) for o in states])
    on_row = est_k >= 0
    return {'commands': len(live), 'rows': len(rows['stamp_ns']),
            'same_instants': bool(np.array_equal(at, rows['stamp_ns'][:n])),
            'thrust_n': float(np.abs(live[:n, 1] - rows['thrust_n'][:n]).max()),
            'torque_nm': float(np.abs(live[:n, 2:5] - rows['torque_nm'][:n]).max()),
            'truth_matched': int(matched.sum()), 'truth_sent': len(odom),
            'position_m': float(np.abs(truth[matched, 1:4] - rows['position_m'][k[matched]]
                                       ).max()) if matched.any() else float('nan'),
            'states_matched': int(on_row.sum()), 'states_sent': len(states),
            'state_m': float(np.abs(est[on_row, 1:4] - rows['est_position_m'][est_k[on_row]]
                                    ).max()) if on_row.any() else float('nan')}
