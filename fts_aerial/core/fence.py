"""The geofence: one decision whether a point may be a setpoint, for whoever writes one.

The controller's goals (:meth:`fts_aerial.core.supervisor.Supervisor.set_goal`) and the flight
phases' setpoints (:mod:`fts_aerial.core.flight`) both go through :func:`fence_check`; a phase
setpoint outside is brought in by :func:`fence_clamp`. Positions world ENU [m]; the box is
the controller's ``geofence`` (params/controller.yaml), its bounds inside.
"""

from __future__ import annotations

import math

from fts_aerial.core.jit import jitable
from fts_aerial.core.vec3 import Vec3

__all__ = ['FENCE_INSIDE', 'FENCE_NON_FINITE', 'FENCE_OUTSIDE', 'fence_check', 'fence_clamp']

#: what :func:`fence_check` says of a point
FENCE_INSIDE, FENCE_NON_FINITE, FENCE_OUTSIDE = 0, 1, 2


@jitable
def fence_check(point_m: Vec3, fence_min_m: Vec3, fence_max_m: Vec3) -> int:
    """Whether ``point_m`` (world, m) is inside the geofence box: FENCE_INSIDE, else why not.

    FENCE_NON_FINITE for a coordinate that is not finite, FENCE_OUTSIDE for one outside
    [min, max] (the bounds belong to the fence). The one decision of the fence, for the goals
    (:meth:`~fts_aerial.core.supervisor.Supervisor.set_goal`) and for the phases' setpoints.
    """
    for k in range(3):
        if not math.isfinite(point_m[k]):
            return FENCE_NON_FINITE
    for k in range(3):
        if not fence_min_m[k] <= point_m[k] <= fence_max_m[k]:
            return FENCE_OUTSIDE
    return FENCE_INSIDE


@jitable
def fence_clamp(point_m: Vec3, last_m: Vec3, fence_min_m: Vec3, fence_max_m: Vec3) -> Vec3:
    """The setpoint the controller gets for ``point_m`` outside the fence [m].

    Each coordinate clamped into [min, max]: the nearest point of the box, so a ramp that runs
    into the fence slides along it, still a ramp (the clamp moves no coordinate faster than
    the ramp moves it) and never a jump when the ramp comes back inside. A point with a
    coordinate that is not finite has no nearest point: ``last_m`` (the last setpoint sent,
    inside) is held instead.
    """
    for k in range(3):
        if not math.isfinite(point_m[k]):
            return (min(max(last_m[0], fence_min_m[0]), fence_max_m[0]),
                    min(max(last_m[1], fence_min_m[1]), fence_max_m[1]),
                    min(max(last_m[2], fence_min_m[2]), fence_max_m[2]))
    return (min(max(point_m[0], fence_min_m[0]), fence_max_m[0]),
            min(max(point_m[1], fence_min_m[1]), fence_max_m[1]),
            min(max(point_m[2], fence_min_m[2]), fence_max_m[2]))
