"""The closed loop's event grid: when the next thing happens, one implementation.

The offline closed loop (:mod:`fts_aerial.core.closed_loop`: the runner's and the compiled
campaign kernel's) advances the plant from one event to the next on the same int-nanosecond
grid; :func:`next_event_ns` says where the next one is, the world's events
(:func:`~fts_aerial.core.world_loop.world_next_ns`) with the controller's watchdog. Times are int
nanoseconds from take-off; -1 means "none pending".
"""

from __future__ import annotations

from fts_aerial.core.jit import jitable

__all__ = ['next_event_ns', 'NONE']

#: an event that is not pending
NONE = -1


@jitable
def next_event_ns(t_ns: int, duration_ns: int, world_ns: int, next_tick_ns: int,
                  stale_due_ns: int) -> int:
    """The next event's instant [ns] after ``t_ns`` (at least ``t_ns + 1``).

    The world's next event (:func:`~fts_aerial.core.world_loop.world_next_ns`: the next mocap
    frame or IMU report, damage event, delivery after the latency, queued command, autopilot
    period), the end of the run, and the watchdog: its next half-period tick, but not before
    the state goes stale (``stale_due_ns``: the last state's time plus the stale timeout,
    plus 1; :data:`NONE` before the first state).
    """
    t = min(world_ns, duration_ns)
    if stale_due_ns != NONE:
        t = min(t, max(next_tick_ns, stale_due_ns))
    return max(t, t_ns + 1)
