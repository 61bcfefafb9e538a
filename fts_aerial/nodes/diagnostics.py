"""What a node reports: rates, windowed percentiles and the /diagnostics status."""

from __future__ import annotations

import math
import time
from typing import Any, Callable

from rclpy.node import Node

from fts_aerial import realtime
from fts_aerial.nodes.clock import now_ns
from fts_aerial.nodes.qos import topic_qos
from msg_adapters.ros import diagnostics_msg

__all__ = ['RateMeter', 'WindowStats', 'Diagnostics']


class RateMeter:
    """Counts events and reports the rate over the last report period.

    ``clock_s``: the clock the rate counts on [s] (a node's: simulated time with
    ``use_sim_time``, so that 100 Hz of simulated time reads 100 Hz however fast it runs).
    """

    def __init__(self, clock_s: Callable[[], float] = time.monotonic) -> None:
        self.total = 0
        self._since = 0
        self._clock_s = clock_s
        self._t0 = clock_s()

    def tick(self, n: int = 1) -> None:
        """Count ``n`` events."""
        self.total += n
        self._since += n

    def rate_hz(self) -> float:
        """Events per second since the last call."""
        t = self._clock_s()
        rate = self._since / max(t - self._t0, 1e-9)
        self._since = 0
        self._t0 = t
        return rate


class WindowStats:
    """Samples collected between two diagnostics reports, summarised as p50 / p99 / max."""

    def __init__(self, limit: int = 10_000) -> None:
        self._values: list[float] = []
        self._limit = limit

    def add(self, value: float) -> None:
        """One sample (beyond ``limit`` samples in a window the oldest are dropped)."""
        self._values.append(value)
        if len(self._values) > self._limit:
            del self._values[:len(self._values) - self._limit]

    def summary(self, prefix: str) -> dict[str, float]:
        """``{prefix}_p50``, ``_p99`` and ``_max`` of the window (NaN if empty); then reset."""
        values = sorted(self._values)
        self._values = []
        if not values:
            nan = float('nan')
            return {f'{prefix}_p50': nan, f'{prefix}_p99': nan, f'{prefix}_max': nan}

        def pct(q: float) -> float:
            return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]
        return {f'{prefix}_p50': pct(0.5), f'{prefix}_p99': pct(0.99),
                f'{prefix}_max': values[-1]}


class Diagnostics:
    """Publishes one DiagnosticStatus per node on /diagnostics once a second.

    ``provider`` returns (level 0..3, message, key/values) for the status.
    """

    def __init__(self, node: Node, provider: Callable[[], tuple[int, str, dict[str, Any]]],
                 period_s: float = 1.0) -> None:
        self.node = node
        self._provider = provider
        self._pub = node.create_publisher(type(diagnostics_msg(0, [])), '/diagnostics',
                                          topic_qos('/diagnostics'))
        self._timer = node.create_timer(period_s, self.publish)

    def publish(self) -> None:
        """Publish the status now."""
        level, text, values = self._provider()
        clean = {k: (f'{v:.6g}' if isinstance(v, float) and math.isfinite(v) else v)
                 for k, v in values.items()}
        clean.setdefault('scheduling', realtime.scheduling())
        self._pub.publish(diagnostics_msg(now_ns(self.node), [
            (self.node.get_fully_qualified_name(), level, text, clean)]))
