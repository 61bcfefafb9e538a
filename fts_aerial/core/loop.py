"""The closed loop's event grid: when the next thing happens, one implementation.

The offline runner (:mod:`fts_aerial.sim.runner`) and the compiled campaign kernel
(:mod:`fts_aerial.campaign.kernel`) advance the plant from one event to the next on the same
int-nanosecond grid; :func:`next_event_ns` says where the next one is, for both. Times are int
nanoseconds from take-off; -1 means "none pending".
"""

from __future__ import annotations

from fts_aerial.core.jit import jitable

__all__ = ['next_event_ns', 'NONE']

#: an event that is not pending
NONE = -1


@jitable
def next_event_ns(t_ns: int, duration_ns: int, next_frame_ns: int, damage_ns: int,
                  delivery_ns: int, command_ns: int, autopilot_ns: int, next_tick_ns: int,
                  stale_due_ns: int) -> int:
    """The next event's instant [ns] after ``t_ns`` (at least ``t_ns + 1``).

    The next mocap frame (and the IMU's report), the end of the run, the next damage event, the
    next frame's delivery after its latency, the next queued command's arrival, the autopilot's
    next period, and the watchdog: its next half-period tick, but not before the state goes
    stale (``stale_due_ns``: the last state's time plus the stale timeout, plus 1). Each of the
    last six may be :data:`NONE`.
    """
    t = min(next_frame_ns, duration_ns)
    for due in (damage_ns, delivery_ns, command_ns, autopilot_ns):
        if due != NONE:
            t = min(t, due)
    if stale_due_ns != NONE:
        t = min(t, max(next_tick_ns, stale_due_ns))
    return max(t, t_ns + 1)
