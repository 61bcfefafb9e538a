"""State estimation from motion capture: multirotor pose plus payload swing angles.

Swing angles from the two positions (docs/design.md section 3): u = (gamma_p - gamma)/|gamma_p -
gamma|, theta_y = asin(u_y), theta_x = atan2(u_x, -u_z), the inverse of gamma_p = gamma +
l [Sx Cy, Sy, -Cx Cy]. Velocities come from alpha-beta trackers (constant-velocity Kalman filter
in steady state), which also predict through short payload occlusions. The angular velocity
comes from a gyro when one reports, else from the orientation stream through the SO(3) log map.

A slack cable (measured length below ``slack_ratio`` l; on the ground, at take-off and landing)
is neither rejected nor an error: its swing angles are the direction of gamma_p - gamma, the
swing tracker restarts on each such measurement (the rate of a slack cable's direction is no
pendulum's, and the direction may wrap through +-pi), and the output flags it with the measured
length and the payload position (the cable status the flight phases read).

Everything here is pure maths; the ``estimator`` node only converts messages and calls it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from functools import cached_property
from typing import Sequence

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import ParamsError, Fields
from fts_aerial.core.plant import PlantState, StateFloats, swing_angles
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['estimator_params_from_mapping', 'swing_from_positions', 'swing_angles',
           'alpha_beta_step', 'AlphaBetaTracker',
           'EstimatorParams', 'Estimator',
           'SwingStatus', 'Rejection', 'EstimatorOutput', 'NOISE_FREE_LIMIT_M',
           'position_noise_std_m', 'differences_plainly', 'noise_advice']

#: Position noise [m, one standard deviation] above which the plain backward differences of
#: alpha = beta = 1 (params/estimator.yaml: tuned for the paper's noise-free simulations) spoil
#: the derivative terms and the FTDO. flight_blade_damage (fts-sim, proposed) with white
#: position noise ends this far from its goal with plain differences: noise-free 0.07 mm,
#: 0.01 mm 2.5 mm, 0.05 mm 7.9 mm, 0.5 mm 42 mm; with estimator_lab.yaml's trackers 0.13, 0.16
#: (0.05 mm) and 4.0 mm (0.5 mm).
NOISE_FREE_LIMIT_M = 1e-5
#: sum of the squared weights (1, -3, 3, -1) of a third difference: Var = 20 sigma^2
_D3_GAIN = 20.0


def swing_from_positions(quad_position: Vec3, payload_position: Vec3
                         ) -> tuple[tuple[float, float], float]:
    """(Theta = (theta_x, theta_y) [rad], measured cable length |gamma_p - gamma| [m]).

    The inverse of gamma_p = gamma + l p(Theta) (:func:`~fts_aerial.core.plant.payload_offset`).
    """
    d = vec3.sub(payload_position, quad_position)
    length = vec3.norm(d)
    if length < 1e-9:
        raise ValueError('payload and multirotor positions coincide')
    return swing_angles(d, length), length


@jitable
def alpha_beta_step(x: float, v: float, z: float, dt: float, alpha: float, beta: float
                    ) -> tuple[float, float]:
    """One alpha-beta update of a component: predict x + v dt, correct with the measurement z."""
    xp = x + v * dt
    r = z - xp
    return xp + alpha * r, v + beta / dt * r


class AlphaBetaTracker:
    """Alpha-beta filter per component: predict x += v dt, then correct with gains alpha, beta.

    ``x`` (the filtered value) and ``v`` (its rate, per second) are tuples of floats.
    """

    def __init__(self, size: int, alpha: float, beta: float) -> None:
        if not 0.0 < alpha <= 1.0 or not 0.0 < beta < 4.0 - 2.0 * alpha:
            raise ValueError(f'alpha-beta gains out of the stable range: alpha={alpha}, '
                             f'beta={beta}')
        self.alpha = alpha
        self.beta = beta
        self.x: tuple[float, ...] = (0.0,) * size
        self.v: tuple[float, ...] = (0.0,) * size
        self.initialised = False

    def reset(self, x: Sequence[float]) -> None:
        """Start at ``x`` with zero rate."""
        self.x = tuple(float(c) for c in x)
        self.v = (0.0,) * len(self.x)
        self.initialised = True

    def update(self, z: Sequence[float], dt: float) -> None:
        """Predict by ``dt`` then correct with the measurement ``z`` (the first one: start)."""
        if not self.initialised:
            self.reset(z)
            return
        a, b = self.alpha, self.beta
        pairs = [alpha_beta_step(xi, vi, zi, dt, a, b) for zi, xi, vi in zip(z, self.x, self.v)]
        self.x = tuple(p[0] for p in pairs)
        self.v = tuple(p[1] for p in pairs)


class SwingStatus(Enum):
    """How the swing angles are known."""

    MEASURED = 'measured'
    PREDICTED = 'predicted'  # payload occluded for less than the occlusion timeout
    LOST = 'lost'


class Rejection(Enum):
    """Why an input sample was rejected."""

    NON_FINITE = 'non_finite'
    NON_UNIT_QUATERNION = 'non_unit_quaternion'
    STAMP_NOT_INCREASING = 'stamp_not_increasing'


@dataclass(frozen=True)
class EstimatorParams:
    """Estimator settings.

    Attributes:
        cable_length_m: l, nominal cable length [m].
        position_alpha, position_beta: alpha-beta gains of the position tracker.
        swing_alpha, swing_beta: alpha-beta gains of the swing tracker.
        occlusion_timeout_s: how long the swing is predicted through a payload occlusion [s].
        stale_timeout_s: quad pose older than this stops the state output [s].
        slack_ratio: measured cable length below slack_ratio * l flags a slack cable.
        quaternion_tolerance: | |q| - 1 | above this rejects an orientation sample.
        gyro_timeout_s: a gyro sample older than this is not used [s].
        angular_velocity_filter_s: low-pass time constant for the rate from orientation [s].
        pairing_tolerance_s: a payload sample pairs with a quad pose of a stamp at most this
            far away (both bodies of one mocap frame); otherwise the swing is predicted, never
            computed from positions of different instants.
    """

    cable_length_m: float
    position_alpha: float = 1.0
    position_beta: float = 1.0
    swing_alpha: float = 1.0
    swing_beta: float = 1.0
    occlusion_timeout_s: float = 0.2
    stale_timeout_s: float = 0.05
    slack_ratio: float = 0.9
    quaternion_tolerance: float = 1e-3
    gyro_timeout_s: float = 0.05
    angular_velocity_filter_s: float = 0.01
    pairing_tolerance_s: float = 0.004


def position_noise_std_m(stamps_ns: Sequence[int], positions_m: Sequence[Vec3]
                         ) -> float | None:
    """The white noise on a stream of mocap positions [m, one standard deviation per axis].

    Third differences d = x[k+3] - 3 x[k+2] + 3 x[k+1] - x[k] of four consecutive frames on a
    uniform grid (each interval within 10 % of the median one) take out the motion up to a
    constant jerk and leave Var(d) = 20 sigma^2 of white noise; sigma = 1.4826 MAD(d) / sqrt(20)
    over every axis, so that a manoeuvre's few large values do not count. None with fewer than
    20 such runs.
    """
    if len(stamps_ns) < 4:
        return None
    steps = sorted(b - a for a, b in zip(stamps_ns, stamps_ns[1:]))
    period = steps[len(steps) // 2]
    if period <= 0:
        return None
    uniform = [abs((b - a) - period) <= 0.1 * period for a, b in zip(stamps_ns, stamps_ns[1:])]
    d3: list[float] = []
    for k in range(len(positions_m) - 3):
        if uniform[k] and uniform[k + 1] and uniform[k + 2]:
            p0, p1, p2, p3 = positions_m[k:k + 4]
            for axis in range(3):
                value = p3[axis] - 3.0 * p2[axis] + 3.0 * p1[axis] - p0[axis]
                if math.isfinite(value):
                    d3.append(value)
    if len(d3) < 60:
        return None
    d3.sort()
    median = d3[len(d3) // 2]
    mad = sorted(abs(v - median) for v in d3)[len(d3) // 2]
    return 1.4826 * mad / math.sqrt(_D3_GAIN)


def differences_plainly(params: 'EstimatorParams') -> bool:
    """Whether the position tracker is the plain backward difference (alpha = beta = 1)."""
    return params.position_alpha == 1.0 and params.position_beta == 1.0


def noise_advice(noise_std_m: float, params: 'EstimatorParams') -> str | None:
    """What to say of ``noise_std_m`` [m] of position noise to an estimator with ``params``.

    None when they suit each other, else why not and what to do.
    """
    if noise_std_m <= NOISE_FREE_LIMIT_M or not differences_plainly(params):
        return None
    return (f'the estimator differentiates plainly (estimator.position_alpha = position_beta '
            f'= 1: tuned for noise-free input) but the mocap positions carry '
            f'{noise_std_m * 1e3:.3f} mm of noise (above {NOISE_FREE_LIMIT_M * 1e3:g} mm): the '
            f'derivative terms and the FTDO will be noisy (flight_blade_damage ends 4 cm from '
            f'its goal with 0.5 mm); fly with the smoothing trackers of '
            f'params/estimator_lab.yaml (--params), or set estimator.position_alpha/beta')


def estimator_params_from_mapping(mapping: dict, cable_length_m: float,
                                  source: str = '<mapping>') -> EstimatorParams:
    """Build :class:`EstimatorParams` from the ``estimator`` mapping of a parameter file.

    Keys are the field names; every key is optional, unknown keys are refused.
    """
    f = Fields(mapping, source, 'estimator.')
    values = {}
    for name in ('position_alpha', 'position_beta', 'swing_alpha', 'swing_beta',
                 'occlusion_timeout_s', 'stale_timeout_s', 'slack_ratio', 'quaternion_tolerance',
                 'gyro_timeout_s', 'angular_velocity_filter_s', 'pairing_tolerance_s'):
        if f.has(name):
            values[name] = f.number(name, positive=True)
    f.finish()
    params = EstimatorParams(cable_length_m=cable_length_m, **values)
    try:
        AlphaBetaTracker(1, params.position_alpha, params.position_beta)
        AlphaBetaTracker(1, params.swing_alpha, params.swing_beta)
    except ValueError as exc:
        raise ParamsError(source, 'estimator', str(exc)) from None
    return params


@dataclass(frozen=True)
class EstimatorOutput:
    """The estimated state at the stamp of the mocap sample it comes from.

    ``floats`` is the state as floats (what the live node encodes); ``state`` the same as a
    :class:`PlantState` (numpy), built when first asked for.
    """

    stamp_ns: int
    floats: StateFloats
    swing_status: SwingStatus
    slack_cable: bool
    cable_length_measured_m: float
    #: the last measured payload position (world, m); None until the payload was paired
    payload_position_m: Vec3 | None = None

    @cached_property
    def state(self) -> PlantState:
        """The estimated state (numpy arrays)."""
        return self.floats.to_state()


class Estimator:
    """Fuses quad poses, payload positions and (optionally) gyro rates.

    Call :meth:`add_payload` and :meth:`add_gyro` as samples arrive and :meth:`add_quad_pose`
    for each quad pose; the latter returns an :class:`EstimatorOutput`, or ``None`` for the
    first sample and the first one after a gap longer than the stale timeout (the rates are not
    known yet). Rejected samples are counted in :attr:`rejections` and return ``None``. Inputs
    are sequences (arrays, lists, tuples); the arithmetic runs on floats
    (:mod:`fts_aerial.core.vec3`).
    """

    def __init__(self, params: EstimatorParams) -> None:
        self.params = params
        self.position = AlphaBetaTracker(3, params.position_alpha, params.position_beta)
        self.swing = AlphaBetaTracker(2, params.swing_alpha, params.swing_beta)
        self.rejections: dict[Rejection, int] = {r: 0 for r in Rejection}
        self._quad_stamp: int | None = None
        self._payload_stamp: int | None = None
        self._payload_position: Vec3 | None = None
        self._payload_used_stamp: int | None = None
        self._rotation: Mat3 | None = None
        self._rate_from_pose: Vec3 = vec3.ZERO
        self._gyro: Vec3 | None = None
        self._gyro_stamp: int | None = None
        self._swing_stamp: int | None = None
        self.cable_length_measured_m = params.cable_length_m
        self.payload_position_m: Vec3 | None = None  # the last one paired with a quad pose
        self.restarts = 0

    def _reject(self, why: Rejection) -> None:
        self.rejections[why] += 1

    def add_payload(self, stamp_ns: int, position: Sequence[float]) -> bool:
        """A payload marker position (world, m). Returns whether it was accepted."""
        p = vec3.vec(position)
        if not vec3.all_finite(p):
            self._reject(Rejection.NON_FINITE)
            return False
        if self._payload_stamp is not None and stamp_ns <= self._payload_stamp:
            self._reject(Rejection.STAMP_NOT_INCREASING)
            return False
        self._payload_stamp = stamp_ns
        self._payload_position = p
        return True

    def add_gyro(self, stamp_ns: int, angular_velocity: Sequence[float]) -> bool:
        """A body angular velocity (FLU, rad/s) from a gyro. Returns whether it was accepted."""
        w = vec3.vec(angular_velocity)
        if not vec3.all_finite(w):
            self._reject(Rejection.NON_FINITE)
            return False
        if self._gyro_stamp is not None and stamp_ns <= self._gyro_stamp:
            self._reject(Rejection.STAMP_NOT_INCREASING)
            return False
        self._gyro = w
        self._gyro_stamp = stamp_ns
        return True

    def add_quad_pose(self, stamp_ns: int, position: Sequence[float],
                      quaternion_wxyz: Sequence[float]) -> EstimatorOutput | None:
        """A quad pose (world ENU position [m], body->world quaternion (w, x, y, z))."""
        p = vec3.vec(position)
        q = tuple(float(c) for c in quaternion_wxyz)
        if not vec3.all_finite(p, q):
            self._reject(Rejection.NON_FINITE)
            return None
        if abs(math.sqrt(sum(c * c for c in q)) - 1.0) > self.params.quaternion_tolerance:
            self._reject(Rejection.NON_UNIT_QUATERNION)
            return None
        if self._quad_stamp is not None and stamp_ns <= self._quad_stamp:
            self._reject(Rejection.STAMP_NOT_INCREASING)
            return None
        rotation = vec3.quat_to_rot(q)
        dt = 0.0 if self._quad_stamp is None else (stamp_ns - self._quad_stamp) * 1e-9
        self._quad_stamp = stamp_ns
        if dt > self.params.stale_timeout_s:
            # after a dropout the rates are unknown: start over, publish from the next sample
            self.position.initialised = False
            self._rotation = None
            self._rate_from_pose = vec3.ZERO
            self.restarts += 1
        fresh_start = not self.position.initialised
        self.position.update(p, dt if dt > 0 else 1.0)
        if self._rotation is not None and dt > 0.0:
            k = dt / (self.params.angular_velocity_filter_s + dt)
            self._rate_from_pose = vec3.low_pass(
                self._rate_from_pose, vec3.rotation_rate(self._rotation, rotation, dt), k)
        self._rotation = rotation
        status = self._update_swing(stamp_ns, p)
        if fresh_start:
            return None
        cable = self.cable_length_measured_m
        slack = status is not SwingStatus.LOST and self._is_slack(cable)
        if status is SwingStatus.LOST:
            swing, swing_rate = (0.0, 0.0), (0.0, 0.0)
        else:
            swing, swing_rate = self._predicted_swing(stamp_ns)
        floats = StateFloats(self.position.x, self.position.v,  # type: ignore[arg-type]
                             swing, swing_rate, rotation, self._angular_velocity(stamp_ns))
        return EstimatorOutput(stamp_ns=stamp_ns, floats=floats, swing_status=status,
                               slack_cable=slack, cable_length_measured_m=cable,
                               payload_position_m=self.payload_position_m
                               if status is not SwingStatus.LOST else None)

    def _is_slack(self, length_m: float) -> bool:
        return length_m < self.params.slack_ratio * self.params.cable_length_m

    def _angular_velocity(self, stamp_ns: int) -> Vec3:
        if self._gyro is not None and self._gyro_stamp is not None and \
                abs(stamp_ns - self._gyro_stamp) * 1e-9 <= self.params.gyro_timeout_s:
            return self._gyro
        return self._rate_from_pose

    def _update_swing(self, stamp_ns: int, quad_position: Vec3) -> SwingStatus:
        fresh = self._payload_stamp is not None and \
            self._payload_stamp != self._payload_used_stamp and \
            abs(stamp_ns - self._payload_stamp) <= self.params.pairing_tolerance_s * NS
        if fresh and self._payload_position is not None:
            try:
                theta, length = swing_from_positions(quad_position, self._payload_position)
            except ValueError:
                fresh = False
            else:
                self.cable_length_measured_m = length
                self.payload_position_m = self._payload_position
                dt = 0.0 if self._swing_stamp is None else (stamp_ns - self._swing_stamp) * 1e-9
                if dt > self.params.occlusion_timeout_s or self._is_slack(length):
                    # the rate before the gap is meaningless, and so is a slack cable's
                    self.swing.initialised = False
                self.swing.update(theta, dt if dt > 0 else 1.0)
                self._swing_stamp = stamp_ns
                self._payload_used_stamp = self._payload_stamp
                return SwingStatus.MEASURED
        if self._swing_stamp is None:
            return SwingStatus.LOST
        age = (stamp_ns - self._swing_stamp) * 1e-9
        if age <= self.params.occlusion_timeout_s:
            # predict from the last update without drifting the tracker state
            return SwingStatus.PREDICTED
        return SwingStatus.LOST

    def _predicted_swing(self, stamp_ns: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """Swing angle and rate extrapolated to ``stamp_ns`` from the last measurement."""
        if self._swing_stamp is None:
            return (0.0, 0.0), (0.0, 0.0)
        age = (stamp_ns - self._swing_stamp) * 1e-9
        (x0, x1), (v0, v1) = self.swing.x, self.swing.v
        return (x0 + v0 * age, x1 + v1 * age), (v0, v1)

    def is_stale(self, now_ns: int) -> bool:
        """Whether the last accepted quad pose is older than the stale timeout."""
        return self._quad_stamp is None or \
            (now_ns - self._quad_stamp) * 1e-9 > self.params.stale_timeout_s
