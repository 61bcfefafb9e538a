"""When to release a frame's output so that the outputs keep the frames' period.

A controller that publishes each command the moment it is computed passes on the variation of
everything before it (mocap, estimator, two middleware hops, its own compute): the commands'
period error is that variation. :class:`ReleaseClock` holds each output until a fixed phase
after its frame's stamp instead: the stamp plus a recent high percentile of how long outputs
took to be ready. Outputs ready before that instant all leave at the same phase (period error:
the release's own jitter); the few ready later leave at once, as before. The transport delay
the vehicle sees becomes nearly constant, at the cost of the median latency rising to that
percentile. The phase follows the machine: it is re-estimated over a sliding window, so a
busier machine moves it later and a quieter one earlier, and a constant offset between the
stamps' clock and the local clock is absorbed in it. ``max_hold_ns`` bounds how long any
output is held. Frames more than ``max_hold_ns`` later than the window's median (a stall, the
start-up) do not count towards the percentile: released at once anyway, they would otherwise
hold every output by up to ``max_hold_ns`` for as long as they stay in the window.

Pure timing logic on integers [ns], no ROS: the node feeds it stamps and instants.
"""

from __future__ import annotations

import bisect
from collections import deque

__all__ = ['NS', 'ReleaseClock']

NS = 1_000_000_000  #: nanoseconds per second


class ReleaseClock:
    """The release instant of each output: stamp + the ``percentile`` of recent readiness.

    Args:
        percentile: of (ready - stamp) over the window, in (0, 100]; 0 turns the hold off
            (every output is released when it is ready).
        window: how many recent frames the percentile is taken over.
        max_hold_ns: an output is never held longer than this after it is ready [ns].
        warmup: frames seen before any output is held (until then, released when ready).
    """

    def __init__(self, percentile: float, window: int = 200, max_hold_ns: int = 1_500_000,
                 warmup: int = 50) -> None:
        if not 0.0 <= percentile <= 100.0:
            raise ValueError(f'percentile must be in [0, 100], got {percentile}')
        if window < 1 or max_hold_ns < 0 or warmup < 0:
            raise ValueError('window must be >= 1, max_hold_ns and warmup >= 0')
        self.percentile = float(percentile)
        self.window = int(window)
        self.max_hold_ns = int(max_hold_ns)
        self.warmup = max(int(warmup), 1)
        self._recent: deque[int] = deque()
        self._sorted: list[int] = []

    @property
    def enabled(self) -> bool:
        """Whether outputs are held at all."""
        return self.percentile > 0.0 and self.max_hold_ns > 0

    def phase_ns(self) -> int | None:
        """The current release phase after the stamp [ns]; None while warming up or off."""
        n = len(self._sorted)
        if not self.enabled or n < self.warmup:
            return None
        median = self._sorted[(n - 1) // 2]
        counted = bisect.bisect_right(self._sorted, median + self.max_hold_ns)
        return self._sorted[int(round(self.percentile / 100.0 * (counted - 1)))]

    def release_ns(self, stamp_ns: int, ready_ns: int) -> int:
        """The instant to release the output of the frame ``stamp_ns``, ready at ``ready_ns``.

        Never before ``ready_ns``, never more than ``max_hold_ns`` after it. The frame's own
        readiness joins the window after its release is decided.
        """
        phase = self.phase_ns()
        release = ready_ns
        if phase is not None:
            release = max(ready_ns, min(stamp_ns + phase, ready_ns + self.max_hold_ns))
        self._add(ready_ns - stamp_ns)
        return release

    def reset(self) -> None:
        """Forget the window (e.g. after a gap in the frames)."""
        self._recent.clear()
        self._sorted.clear()

    def _add(self, latency_ns: int) -> None:
        if not self.enabled:
            return
        self._recent.append(latency_ns)
        bisect.insort(self._sorted, latency_ns)
        if len(self._recent) > self.window:
            old = self._recent.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, old)]
