"""What a 3D viewer draws of a flight: transforms, markers and tracks, as plain data.

One implementation for the live ``viz`` node and for ``fts-sim --mcap``'s bags; the messages
(``tf2_msgs/TFMessage``, ``visualization_msgs/MarkerArray``, ``nav_msgs/Path``) are built from
these by ``msg_adapters.viz``. Frames: world ENU [m] (the contract's ``world`` frame, REP-103),
the vehicle's body FLU (``base_link``), quaternions (w, x, y, z) body to world.

:class:`VizScene` holds the latest of what the topics said (the estimate, the truth when the
plant is simulated, the goal, the rotors' health, the disturbance estimate and truth) and
returns a :class:`VizFrame` on demand: the transforms ``world -> base_link`` and ``world ->
payload`` (and ``truth/base_link``, ``truth/payload``), an identity ``map -> world`` (a viewer
whose fixed frame is REP-105's ``map`` finds the tree), the markers and the two tracks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

from fts_aerial.core import vec3
from fts_aerial.core.effects import ROTOR_POSITIONS_UNIT
from fts_aerial.core.flight import payload_position
from fts_aerial.core.vec3 import Vec3

__all__ = ['VizParams', 'Transform', 'MarkerSpec', 'VizFrame', 'VizScene', 'cable_points',
           'health_color', 'fence_edges', 'WORLD', 'MAP', 'BODY', 'PAYLOAD', 'TRUTH_PREFIX']

WORLD, MAP, BODY, PAYLOAD = 'world', 'map', 'base_link', 'payload'
#: the truth frames' prefix (``truth/base_link``, ``truth/payload``)
TRUTH_PREFIX = 'truth/'

Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class VizParams:
    """What the scene is drawn with.

    The arm length and propeller radius [m] of the vehicle, the cable length l [m], the
    geofence (world, m), the arrows' scale [m/N], the tracks' length (poses) and the least
    distance between two of their poses [m].
    """

    arm_length_m: float
    propeller_radius_m: float
    cable_length_m: float
    fence_min_m: Vec3
    fence_max_m: Vec3
    force_scale_m_per_n: float = 0.1
    track_poses: int = 600
    track_step_m: float = 0.01


@dataclass(frozen=True)
class Transform:
    """``child`` in ``parent`` at ``stamp_ns``: its origin [m] and orientation (w, x, y, z)."""

    parent: str
    child: str
    translation_m: Vec3
    rotation_wxyz: tuple[float, float, float, float]
    stamp_ns: int = 0


@dataclass(frozen=True)
class MarkerSpec:
    """One visualization_msgs/Marker: ``kind`` one of :data:`MarkerSpec.KINDS`.

    ``points`` for line strips, line lists and arrows (tail, head; world, m); ``position`` and
    ``orientation_wxyz`` the pose of spheres and cylinders; ``scale`` as the Marker's (for
    lines x is the width; for arrows shaft diameter, head diameter, head length).
    """

    KINDS = ('arrow', 'sphere', 'cylinder', 'line_strip', 'line_list', 'text')

    ns: str
    id: int
    kind: str
    color: Rgba
    scale: Vec3
    position: Vec3 = vec3.ZERO
    orientation_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    points: tuple[Vec3, ...] = ()
    text: str = ''


@dataclass(frozen=True)
class VizFrame:
    """Everything drawn at one instant ``stamp_ns``."""

    stamp_ns: int
    transforms: tuple[Transform, ...]
    markers: tuple[MarkerSpec, ...]
    vehicle_track: tuple[Vec3, ...]
    payload_track: tuple[Vec3, ...]


def health_color(health: float) -> Rgba:
    """Green for a whole rotor (zeta = 1), red from half its thrust lost, linear between."""
    lost = min(1.0, max(0.0, (1.0 - health) / 0.5))
    return (lost, 1.0 - lost, 0.0, 1.0)


def cable_points(vehicle_m: Vec3, payload_m: Vec3, length_m: float, n: int = 17
                 ) -> tuple[Vec3, ...]:
    """The cable from the vehicle to the payload: straight when taut, sagging when slack.

    Slack (the two ends closer than ``length_m``): the straight chord lowered by
    s 4 u (1 - u) (u along it), s found by bisection so that the polyline is ``length_m``
    long (a parabola standing in for the catenary).
    """
    chord = [payload_m[i] - vehicle_m[i] for i in range(3)]
    d = math.sqrt(sum(c * c for c in chord))
    if d >= length_m - 1e-3:
        return (tuple(vehicle_m), tuple(payload_m))  # type: ignore[return-value]

    def polyline(s: float) -> list[Vec3]:
        out = []
        for k in range(n):
            u = k / (n - 1)
            out.append((vehicle_m[0] + u * chord[0], vehicle_m[1] + u * chord[1],
                        vehicle_m[2] + u * chord[2] - s * 4.0 * u * (1.0 - u)))
        return out

    def length(pts: list[Vec3]) -> float:
        return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))

    lo, hi = 0.0, length_m
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if length(polyline(mid)) < length_m:
            lo = mid
        else:
            hi = mid
    return tuple(polyline(0.5 * (lo + hi)))


def fence_edges(lo: Vec3, hi: Vec3) -> tuple[Vec3, ...]:
    """The 12 edges of the box [lo, hi] as 24 points (a line list)."""
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    out: list[Vec3] = []
    for i, a in enumerate(corners):
        for b in corners[i + 1:]:
            if sum(1 for p, q in zip(a, b) if p != q) == 1:
                out += [a, b]
    return tuple(out)


@dataclass
class _Body:
    """One vehicle's latest pose and cable (estimate or truth)."""

    stamp_ns: int = -1
    position_m: Vec3 = vec3.ZERO
    quaternion_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    swing_rad: tuple[float, float] | None = None
    cable_m: float | None = None  # the measured |gamma_p - gamma| (a slack cable is shorter)
    payload_z_m: float | None = None


@dataclass
class VizScene:
    """The latest state the viewer draws; :meth:`frame` draws it (see the module docstring)."""

    params: VizParams
    estimate: _Body = field(default_factory=_Body)
    truth: _Body = field(default_factory=_Body)
    goal_m: Vec3 | None = None
    health: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    force_hat_n: Vec3 | None = None
    force_true_n: Vec3 | None = None
    _tracks: dict[str, deque] = field(default_factory=dict)

    # inputs -----------------------------------------------------------------------------------
    def set_pose(self, stamp_ns: int, position_m: Sequence[float],
                 quaternion_wxyz: Sequence[float], *, truth: bool = False) -> None:
        """The vehicle's pose (world, m; body to world (w, x, y, z))."""
        body = self.truth if truth else self.estimate
        body.stamp_ns = int(stamp_ns)
        body.position_m = vec3.vec(position_m)
        body.quaternion_wxyz = (float(quaternion_wxyz[0]), float(quaternion_wxyz[1]),
                                float(quaternion_wxyz[2]), float(quaternion_wxyz[3]))

    def set_swing(self, swing_rad: Sequence[float], cable: tuple[float, float] | None, *,
                  truth: bool = False) -> None:
        """The swing (theta_x, theta_y) [rad] and the cable's status (length, payload z) [m]."""
        body = self.truth if truth else self.estimate
        body.swing_rad = (float(swing_rad[0]), float(swing_rad[1]))
        if cable is not None:
            body.cable_m, body.payload_z_m = float(cable[0]), float(cable[1])

    @property
    def has_pose(self) -> bool:
        """Whether a pose (estimate or truth) has come: :meth:`frame` draws something."""
        return self.estimate.stamp_ns >= 0 or self.truth.stamp_ns >= 0

    # the drawing ------------------------------------------------------------------------------
    def _payload(self, body: _Body) -> Vec3 | None:
        if body.swing_rad is None:
            return None
        length = body.cable_m if body.cable_m is not None else self.params.cable_length_m
        p = payload_position(body.position_m, body.swing_rad, length)
        return (float(p[0]), float(p[1]), float(p[2]))

    def _track(self, name: str, point: Vec3 | None) -> tuple[Vec3, ...]:
        track = self._tracks.setdefault(name, deque(maxlen=self.params.track_poses))
        if point is not None and (not track or math.dist(track[-1], point) >=
                                  self.params.track_step_m):
            track.append(point)
        return tuple(track)

    def frame(self) -> VizFrame | None:
        """What is drawn now (None before the first pose); its stamp is the newest pose's."""
        shown = self.truth if self.truth.stamp_ns >= 0 else self.estimate
        if self.estimate.stamp_ns < 0 and self.truth.stamp_ns < 0:
            return None
        stamp = max(self.estimate.stamp_ns, self.truth.stamp_ns)
        transforms = [Transform(MAP, WORLD, vec3.ZERO, (1.0, 0.0, 0.0, 0.0), stamp)]
        for body, prefix in ((self.estimate, ''), (self.truth, TRUTH_PREFIX)):
            if body.stamp_ns < 0:
                continue  # each transform carries the stamp of the pose it draws
            transforms.append(Transform(WORLD, prefix + BODY, body.position_m,
                                        body.quaternion_wxyz, body.stamp_ns))
            payload = self._payload(body)
            if payload is not None:
                transforms.append(Transform(WORLD, prefix + PAYLOAD, payload,
                                            (1.0, 0.0, 0.0, 0.0), body.stamp_ns))
        markers = self._markers(shown)
        est = self.estimate if self.estimate.stamp_ns >= 0 else shown
        return VizFrame(stamp, tuple(transforms), tuple(markers),
                        self._track('vehicle', est.position_m),
                        self._track('payload', self._payload(est)))

    def _markers(self, body: _Body) -> list[MarkerSpec]:
        p = self.params
        out: list[MarkerSpec] = []
        payload = self._payload(body)
        if payload is not None:
            length = p.cable_length_m
            slack = body.cable_m is not None and body.cable_m < p.cable_length_m - 0.01
            out.append(MarkerSpec('cable', 0, 'line_strip',
                                  (1.0, 0.6, 0.0, 1.0) if slack else (0.9, 0.9, 0.9, 1.0),
                                  (0.01, 0.0, 0.0), points=cable_points(body.position_m,
                                                                        payload, length)))
            out.append(MarkerSpec('payload', 0, 'sphere', (0.2, 0.4, 1.0, 1.0),
                                  (0.06, 0.06, 0.06), position=payload))
        rot = vec3.quat_to_rot(body.quaternion_wxyz)
        for i in range(4):
            local = (ROTOR_POSITIONS_UNIT[i][0] * p.arm_length_m,
                     ROTOR_POSITIONS_UNIT[i][1] * p.arm_length_m, 0.0)
            hub = vec3.add(body.position_m, vec3.mul(rot, local))
            diameter = 2.0 * p.propeller_radius_m
            out.append(MarkerSpec('rotors', i, 'cylinder', health_color(self.health[i]),
                                  (diameter, diameter, 0.01), position=hub,
                                  orientation_wxyz=body.quaternion_wxyz))
        out.append(MarkerSpec('arms', 0, 'line_list', (0.3, 0.3, 0.3, 1.0), (0.015, 0.0, 0.0),
                              points=self._arm_points(body)))
        if self.goal_m is not None:
            out.append(MarkerSpec('goal', 0, 'sphere', (0.1, 0.9, 0.1, 0.5), (0.1, 0.1, 0.1),
                                  position=self.goal_m))
        out.append(MarkerSpec('fence', 0, 'line_list', (1.0, 1.0, 0.0, 0.6), (0.01, 0.0, 0.0),
                              points=fence_edges(p.fence_min_m, p.fence_max_m)))
        for k, (force, color) in enumerate(((self.force_hat_n, (1.0, 0.0, 1.0, 1.0)),
                                            (self.force_true_n, (0.0, 1.0, 1.0, 1.0)))):
            if force is None:
                continue
            tip = vec3.add(body.position_m, vec3.scale(p.force_scale_m_per_n, force))
            out.append(MarkerSpec('disturbance', k, 'arrow', color, (0.02, 0.04, 0.05),
                                  points=(body.position_m, tip)))
        return out

    def _arm_points(self, body: _Body) -> tuple[Vec3, ...]:
        """The two arms, hub to hub through the centre (a line list)."""
        rot = vec3.quat_to_rot(body.quaternion_wxyz)
        hubs = [vec3.add(body.position_m, vec3.mul(rot, (
            ROTOR_POSITIONS_UNIT[i][0] * self.params.arm_length_m,
            ROTOR_POSITIONS_UNIT[i][1] * self.params.arm_length_m, 0.0))) for i in range(4)]
        return (hubs[0], hubs[2], hubs[1], hubs[3])
