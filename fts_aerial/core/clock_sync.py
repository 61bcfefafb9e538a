"""The autopilot's clock on this machine's: TIMESYNC round trips, else the boot-time bound.

A flight controller stamps its messages on its own clock (MAVLink's ``time_boot_ms``,
``time_usec``: since its boot). To put its IMU reports at their capture time on this machine's
clock (the clock the mocap frames are stamped on) the bridge needs the offset
``local = remote + offset``.

- **TIMESYNC** (MAVLink's two-way exchange, as PX4 answers it): this side sends ``ts1`` = its
  time [ns]; the autopilot answers ``tc1`` = its own time [ns] with ``ts1`` echoed. With the
  round trip ``rtt = now - ts1``, the autopilot's ``tc1`` was taken near ``ts1 + rtt / 2``, so
  ``offset = ts1 + rtt / 2 - tc1``, within +-rtt / 2. Of the recent answers the one with the
  shortest round trip is kept (the queues of a busy link only lengthen it).
- **Boot time** (no TIMESYNC answer): every message arrives after it was stamped, so
  ``arrival - remote`` is an upper bound of the offset; the smallest over a window is the best
  estimate (too late by the link's shortest delay).
- Neither yet: unknown; the bridge stamps with the arrival time and says so.

Pure integer maths [ns]; the node feeds it its clock's readings.
"""

from __future__ import annotations

from collections import deque

__all__ = ['ClockOffset', 'TIMESYNC', 'BOOT_TIME', 'UNKNOWN']

TIMESYNC, BOOT_TIME, UNKNOWN = 'timesync', 'boot_time', 'unknown'


class ClockOffset:
    """``local = remote + offset`` [ns], from TIMESYNC answers or message arrival bounds.

    Args:
        window: how many recent TIMESYNC answers (and arrival bounds) are kept.
        max_rtt_ns: a TIMESYNC round trip longer than this is not used [ns].
    """

    def __init__(self, window: int = 32, max_rtt_ns: int = 50_000_000) -> None:
        self._sync: deque[tuple[int, int]] = deque(maxlen=window)  # (rtt, offset)
        self._bounds: deque[int] = deque(maxlen=window * 8)  # arrival - remote
        self.max_rtt_ns = max_rtt_ns

    def timesync(self, ts1_ns: int, tc1_ns: int, now_ns: int) -> bool:
        """An answer to our TIMESYNC request sent at ``ts1_ns`` (local); whether it was used."""
        rtt = now_ns - ts1_ns
        if rtt < 0 or rtt > self.max_rtt_ns or tc1_ns <= 0:
            return False
        self._sync.append((rtt, ts1_ns + rtt // 2 - tc1_ns))
        return True

    def arrival(self, remote_ns: int, now_ns: int) -> None:
        """A message stamped ``remote_ns`` on the autopilot's clock arrived at ``now_ns``."""
        self._bounds.append(now_ns - remote_ns)

    @property
    def source(self) -> str:
        """Where the offset comes from: ``timesync``, ``boot_time`` or ``unknown``."""
        return TIMESYNC if self._sync else BOOT_TIME if self._bounds else UNKNOWN

    @property
    def offset_ns(self) -> int | None:
        """The offset [ns] (None while unknown)."""
        if self._sync:
            return min(self._sync)[1]
        if self._bounds:
            return min(self._bounds)
        return None

    @property
    def uncertainty_ns(self) -> int | None:
        """Half the best round trip with TIMESYNC [ns]; None otherwise (one-sided bound)."""
        return min(self._sync)[0] // 2 if self._sync else None

    def local_ns(self, remote_ns: int, fallback_ns: int) -> int:
        """``remote_ns`` on the local clock, or ``fallback_ns`` while the offset is unknown."""
        offset = self.offset_ns
        return fallback_ns if offset is None else remote_ns + offset
