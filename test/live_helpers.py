"""Helpers for tests over real DDS: a bringup run in the background and a probe node."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

ROOT = Path(__file__).resolve().parents[1]
_NEXT_DOMAIN = [10 + os.getpid() % 40]  # safe range on Linux: 1-101 (and 215-232)


def fresh_domain() -> int:
    """A ROS_DOMAIN_ID no other test of this session uses."""
    _NEXT_DOMAIN[0] += 1
    return _NEXT_DOMAIN[0]


def live_env(domain: int) -> dict[str, str]:
    """Environment for child processes: loopback discovery, our domain."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    return env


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
                    run.proc.kill()
                    run.proc.wait()
            if not run._out.closed:
                run._out.close()
        cls.started.clear()

    def output(self) -> str:
        """What bringup printed so far."""
        if not self._out.closed:
            self._out.flush()
        return self.out_path.read_text(errors='replace')

    def wait_up(self, node: str = 'controller', timeout: float = 40.0) -> None:
        """Wait until bringup reports ``node`` up."""
        deadline = time.monotonic() + timeout
        while f'{node:<11} up' not in self.output():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f'{node} did not come up:\n{self.output()}')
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
            self.proc.kill()
            raise
        self._out.close()
        return code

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

    def close(self) -> None:
        """Leave the graph."""
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``predicate`` until true, else fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.02)
