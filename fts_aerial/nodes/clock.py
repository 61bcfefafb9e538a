"""Time in the nodes: the node clock, short busy waits, and a watchdog deadline."""

from __future__ import annotations

import time
from typing import Callable

from rclpy.node import Node

from fts_aerial.core.timing import NS

__all__ = ['now_ns', 'clock_s', 'poll_for', 'Deadline']


def now_ns(node: Node) -> int:
    """The node clock now [ns]."""
    return node.get_clock().now().nanoseconds


def clock_s(node: Node) -> Callable[[], float]:
    """The node clock as a function giving seconds (simulated time with ``use_sim_time``)."""
    clock = node.get_clock()
    return lambda: clock.now().nanoseconds * 1e-9


def poll_for(wait_ns: int) -> None:
    """Busy-wait ``wait_ns`` [ns] on the system clock (nothing if <= 0).

    For waits below a millisecond: a sleep ends 0.1-0.5 ms late here and leaves the process's
    caches cold for what follows. Relative, so it holds when the node clock is sim time.
    """
    deadline = time.time_ns() + wait_ns
    while time.time_ns() < deadline:
        pass


class Deadline:
    """A watchdog timer: ``callback`` runs ``timeout_s`` after the last :meth:`restart`.

    From then on it runs every ``repeat_s`` until the next restart. No wake-up of its own
    while the stream it watches flows (a periodic check would delay the message it coincides
    with), and none before the first restart.
    """

    def __init__(self, node: Node, timeout_s: float, repeat_s: float,
                 callback: Callable[[], None]) -> None:
        self._timeout_ns = int(round(timeout_s * NS))
        self._repeat_ns = int(round(repeat_s * NS))
        self._callback = callback
        self._timer = node.create_timer(timeout_s, self._fire, autostart=False)

    def restart(self) -> None:
        """The watched stream is alive now: the deadline is ``timeout_s`` from here."""
        if self._timer.timer_period_ns != self._timeout_ns:
            self._timer.timer_period_ns = self._timeout_ns
        self._timer.reset()

    def cancel(self) -> None:
        """No more calls until the next :meth:`restart`."""
        self._timer.cancel()

    def _fire(self) -> None:
        if self._timer.timer_period_ns != self._repeat_ns:
            # rcl applies a new period only after the next call, which it has already set a
            # timeout ahead: counted again from now, the repeat is repeat_s, not timeout_s
            self._timer.timer_period_ns = self._repeat_ns
            self._timer.reset()
        self._callback()
