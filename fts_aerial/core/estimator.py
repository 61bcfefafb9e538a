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
from typing import NamedTuple, Sequence

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import ParamsError, Fields
from fts_aerial.core.plant import PlantState, StateFloats, swing_angles
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['estimator_params_from_mapping', 'swing_from_positions', 'swing_angles',
           'alpha_beta_step', 'AlphaBetaTracker',
           'EstimatorParams', 'Estimator', 'EstimatorMemory', 'estimator_memory',
           'estimator_settings', 'estimator_payload_step', 'estimator_gyro_step',
           'estimator_pose_step', 'FusionParams', 'ESTIMATOR_KINDS', 'fusion_settings',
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
class FusionParams:
    """The fusing estimator's settings (``estimator.fusion``; :mod:`fts_aerial.core.fusion`).

    Attributes:
        position_std_m: the mocap position fix's noise [m, one standard deviation].
        accel_noise_m_s2: the acceleration's white process noise [m/s^2/sqrt(Hz)] (the
            accelerometer's noise and what the model leaves out: vibration, the cable's jerk).
        accel_bias_walk_m_s2: the accelerometer bias's random walk [m/s^2/sqrt(s)].
        swing_std_rad: a frame's swing fix's noise [rad].
        swing_noise_rad_s2: the pendulum model's white process noise [rad/s^2/sqrt(Hz)].
        gate_position_chi2: squared Mahalanobis distance (3 dof) above which a position fix
            is an outlier (16.3: one in a thousand good fixes).
        gate_swing_chi2: the same for a swing fix (2 dof; 13.8).
        orientation_gate_rad: an orientation further than this from the propagated one is an
            outlier [rad].
        reset_after: this many outliers in a row restart that part from the measurement.
        history_s: how far back a late frame is still fused [s].
        swing_trust_std_rad: above this standard deviation the predicted swing is lost [rad].
        coast_timeout_s: with no frame for this long the output stops [s].
        imu_timeout_s: with no IMU report for this long frames are propagated without it [s].
        initial_velocity_std_m_s: the velocity's standard deviation at a (re)start [m/s].
        initial_bias_std_m_s2: the accelerometer bias's at a (re)start [m/s^2].
    """

    position_std_m: float = 5e-4
    accel_noise_m_s2: float = 0.05
    accel_bias_walk_m_s2: float = 0.02
    swing_std_rad: float = 0.001
    swing_noise_rad_s2: float = 0.05
    gate_position_chi2: float = 16.3
    gate_swing_chi2: float = 13.8
    orientation_gate_rad: float = 0.35
    reset_after: int = 5
    history_s: float = 0.25
    swing_trust_std_rad: float = 0.05
    coast_timeout_s: float = 0.5
    imu_timeout_s: float = 0.05
    initial_velocity_std_m_s: float = 1.0
    initial_bias_std_m_s2: float = 0.5


#: the estimators ``estimator.kind`` names
ESTIMATOR_KINDS = ('alpha_beta', 'fusing')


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
        kind: ``alpha_beta`` (the trackers above, the paper's: a state per mocap frame) or
            ``fusing`` (:mod:`fts_aerial.core.fusion`: a state per IMU report, frames fused
            at their capture time); ``fusion`` the latter's settings.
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
    kind: str = 'alpha_beta'
    fusion: FusionParams = FusionParams()
    #: g [m/s^2], the vehicle file's (the fusing estimator's specific force holds it)
    gravity_m_s2: float = 9.81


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
                                  source: str = '<mapping>',
                                  gravity_m_s2: float = 9.81) -> EstimatorParams:
    """Build :class:`EstimatorParams` from the ``estimator`` mapping of a parameter file.

    Keys are the field names; every key is optional, unknown keys are refused.
    """
    f = Fields(mapping, source, 'estimator.')
    values: dict = {}
    for name in ('position_alpha', 'position_beta', 'swing_alpha', 'swing_beta',
                 'occlusion_timeout_s', 'stale_timeout_s', 'slack_ratio', 'quaternion_tolerance',
                 'gyro_timeout_s', 'angular_velocity_filter_s', 'pairing_tolerance_s'):
        if f.has(name):
            values[name] = f.number(name, positive=True)
    if f.has('kind'):
        values['kind'] = f.string('kind', ESTIMATOR_KINDS)
    if f.has('fusion'):
        g = f.sub('fusion')
        fusion: dict = {}
        for name in ('position_std_m', 'accel_noise_m_s2', 'accel_bias_walk_m_s2',
                     'swing_std_rad', 'swing_noise_rad_s2', 'gate_position_chi2',
                     'gate_swing_chi2', 'orientation_gate_rad', 'history_s',
                     'swing_trust_std_rad', 'coast_timeout_s', 'imu_timeout_s',
                     'initial_velocity_std_m_s', 'initial_bias_std_m_s2'):
            if g.has(name):
                fusion[name] = g.number(name, positive=True)
        if g.has('reset_after'):
            n = g.number('reset_after', minimum=1.0, maximum=1000.0)
            if n != int(n):
                raise ParamsError(source, 'estimator.fusion.reset_after',
                                  f'expected a whole number, got {n}')
            fusion['reset_after'] = int(n)
        if g.has('history_s') and fusion['history_s'] > 2.0:
            raise ParamsError(source, 'estimator.fusion.history_s',
                              f'{fusion["history_s"]} s: at most 2 s')
        g.finish()
        values['fusion'] = FusionParams(**fusion)
    f.finish()
    params = EstimatorParams(cable_length_m=cable_length_m, gravity_m_s2=gravity_m_s2,
                             **values)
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


class EstimatorMemory(NamedTuple):
    """What the estimator remembers between samples, as plain data.

    Advanced only by :func:`estimator_payload_step`, :func:`estimator_gyro_step` and
    :func:`estimator_pose_step` (the :class:`Estimator` of the node and ``fts-sim``, and the
    campaign's compiled kernel).

    Stamps are int ns of the mocap clock; a ``has_*`` flag says whether the value beside it was
    ever set. Positions world ENU [m], rotation body->world (row-major), rates body FLU [rad/s],
    swing angles [rad].
    """

    quad_stamp_ns: int
    has_quad: bool
    payload_stamp_ns: int  # the last accepted payload sample
    has_payload: bool
    payload_m: Vec3
    payload_used_ns: int  # the payload sample the swing was last computed from
    has_payload_used: bool
    rotation: Mat3  # of the last accepted quad pose
    has_rotation: bool
    rate_from_pose_rad_s: Vec3
    gyro_rad_s: Vec3
    gyro_stamp_ns: int
    has_gyro: bool
    swing_stamp_ns: int
    has_swing: bool
    position_m: Vec3  # the position tracker (alpha-beta)
    velocity_m_s: Vec3
    position_started: bool
    swing_rad: tuple[float, float]  # the swing tracker (alpha-beta)
    swing_rate_rad_s: tuple[float, float]
    swing_started: bool
    cable_m: float  # the last measured |gamma_p - gamma|
    paired_payload_m: Vec3  # the payload position of that measurement
    has_paired: bool
    restarts: int  # restarts after a dropout longer than the stale timeout


@jitable
def estimator_memory(cable_length_m: float) -> EstimatorMemory:
    """The memory of an estimator that has seen nothing yet (cable ``cable_length_m``, l)."""
    z = (0.0, 0.0, 0.0)
    return EstimatorMemory(0, False, 0, False, z, 0, False, vec3.IDENTITY, False, z, z, 0,
                           False, 0, False, z, z, False, (0.0, 0.0), (0.0, 0.0), False,
                           cable_length_m, z, False, 0)


def estimator_settings(params: EstimatorParams) -> tuple[float, ...]:
    """``params`` as the tuple the step functions read.

    Position alpha, beta, swing alpha, beta, occlusion timeout [s], stale timeout [s],
    quaternion tolerance, gyro timeout [s], rate filter [s], pairing tolerance [s], slack
    length = slack ratio x l [m].
    """
    p = params
    return (p.position_alpha, p.position_beta, p.swing_alpha, p.swing_beta,
            p.occlusion_timeout_s, p.stale_timeout_s, p.quaternion_tolerance, p.gyro_timeout_s,
            p.angular_velocity_filter_s, p.pairing_tolerance_s,
            p.slack_ratio * p.cable_length_m)


def fusion_settings(params: EstimatorParams) -> tuple[float, ...]:
    """``params`` as the settings :mod:`fts_aerial.core.fusion`'s steps read (``S_*``)."""
    u = params.fusion
    return (u.position_std_m, u.accel_noise_m_s2, u.accel_bias_walk_m_s2, u.swing_std_rad,
            u.swing_noise_rad_s2, u.gate_position_chi2, u.gate_swing_chi2,
            u.orientation_gate_rad, float(u.reset_after), u.history_s, u.swing_trust_std_rad,
            u.coast_timeout_s, u.imu_timeout_s, params.cable_length_m,
            params.slack_ratio * params.cable_length_m, params.gravity_m_s2,
            params.quaternion_tolerance, u.initial_velocity_std_m_s, u.initial_bias_std_m_s2)


#: what a step did with its sample (:class:`Rejection` for the codes 1-3)
ACCEPTED, REJECTED_NON_FINITE, REJECTED_NON_UNIT, REJECTED_NOT_INCREASING, NO_OUTPUT = \
    0, 1, 2, 3, 4
#: :class:`SwingStatus` as the step functions return it
SWING_MEASURED, SWING_PREDICTED, SWING_LOST = 0, 1, 2
_REJECTIONS = {REJECTED_NON_FINITE: Rejection.NON_FINITE,
               REJECTED_NON_UNIT: Rejection.NON_UNIT_QUATERNION,
               REJECTED_NOT_INCREASING: Rejection.STAMP_NOT_INCREASING}
_SWING_STATUS = {SWING_MEASURED: SwingStatus.MEASURED, SWING_PREDICTED: SwingStatus.PREDICTED,
                 SWING_LOST: SwingStatus.LOST}


@jitable
def _finite(a: Sequence[float], n: int) -> bool:
    for i in range(n):
        if not math.isfinite(a[i]):
            return False
    return True


@jitable
def _with_payload(m: EstimatorMemory, stamp_ns: int, p: Vec3) -> EstimatorMemory:
    return EstimatorMemory(
        m.quad_stamp_ns, m.has_quad, stamp_ns, True, p, m.payload_used_ns, m.has_payload_used,
        m.rotation, m.has_rotation, m.rate_from_pose_rad_s, m.gyro_rad_s, m.gyro_stamp_ns,
        m.has_gyro, m.swing_stamp_ns, m.has_swing, m.position_m, m.velocity_m_s,
        m.position_started, m.swing_rad, m.swing_rate_rad_s, m.swing_started, m.cable_m,
        m.paired_payload_m, m.has_paired, m.restarts)


@jitable
def estimator_payload_step(m: EstimatorMemory, stamp_ns: int, p: Vec3
                           ) -> tuple[EstimatorMemory, int]:
    """A payload marker position ``p`` (world ENU, m): (memory, ACCEPTED or the rejection)."""
    if not _finite(p, 3):
        return m, REJECTED_NON_FINITE
    if m.has_payload and stamp_ns <= m.payload_stamp_ns:
        return m, REJECTED_NOT_INCREASING
    return _with_payload(m, stamp_ns, p), ACCEPTED


@jitable
def estimator_gyro_step(m: EstimatorMemory, stamp_ns: int, w: Vec3
                        ) -> tuple[EstimatorMemory, int]:
    """A gyro rate ``w`` (body FLU, rad/s): (memory, ACCEPTED or the rejection)."""
    if not _finite(w, 3):
        return m, REJECTED_NON_FINITE
    if m.has_gyro and stamp_ns <= m.gyro_stamp_ns:
        return m, REJECTED_NOT_INCREASING
    return EstimatorMemory(
        m.quad_stamp_ns, m.has_quad, m.payload_stamp_ns, m.has_payload, m.payload_m,
        m.payload_used_ns, m.has_payload_used, m.rotation, m.has_rotation,
        m.rate_from_pose_rad_s, w, stamp_ns, True, m.swing_stamp_ns, m.has_swing, m.position_m,
        m.velocity_m_s, m.position_started, m.swing_rad, m.swing_rate_rad_s, m.swing_started,
        m.cable_m, m.paired_payload_m, m.has_paired, m.restarts), ACCEPTED


@jitable
def estimator_pose_step(m: EstimatorMemory, settings: tuple[float, ...], stamp_ns: int,
                        p: Vec3, q: tuple[float, float, float, float]
                        ) -> tuple[EstimatorMemory, int, StateFloats, int, bool]:
    """A quad pose (world ENU position ``p`` [m], body->world quaternion ``q`` (w, x, y, z)).

    Returns (memory, what was done, the state at ``stamp_ns``, the swing's status, whether the
    cable is slack). The state is meaningful for ACCEPTED only: NO_OUTPUT after the first
    sample and after a gap longer than the stale timeout (the rates are not known yet), 1-3 a
    rejection (the memory unchanged). ``settings``: :func:`estimator_settings`.
    """
    pos_a, pos_b, sw_a, sw_b = settings[0], settings[1], settings[2], settings[3]
    occlusion_s, stale_s, quat_tol, gyro_timeout_s = settings[4], settings[5], settings[6], \
        settings[7]
    rate_filter_s, pairing_s, slack_m = settings[8], settings[9], settings[10]
    nothing = StateFloats(vec3.ZERO, vec3.ZERO, (0.0, 0.0), (0.0, 0.0), vec3.IDENTITY,
                          vec3.ZERO)
    if not (_finite(p, 3) and _finite(q, 4)):
        return m, REJECTED_NON_FINITE, nothing, SWING_LOST, False
    if abs(math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) > quat_tol:
        return m, REJECTED_NON_UNIT, nothing, SWING_LOST, False
    if m.has_quad and stamp_ns <= m.quad_stamp_ns:
        return m, REJECTED_NOT_INCREASING, nothing, SWING_LOST, False
    rotation = vec3.quat_to_rot(q)
    dt = 0.0 if not m.has_quad else (stamp_ns - m.quad_stamp_ns) * 1e-9
    started, has_rotation, rate_pose = m.position_started, m.has_rotation, \
        m.rate_from_pose_rad_s
    restarts = m.restarts
    if dt > stale_s:
        # after a dropout the rates are unknown: start over, publish from the next sample
        started, has_rotation, rate_pose = False, False, vec3.ZERO
        restarts += 1
    fresh_start = not started
    # the position tracker
    if not started:
        px, pv = p, vec3.ZERO
    else:
        h = dt if dt > 0 else 1.0
        x0, v0 = alpha_beta_step(m.position_m[0], m.velocity_m_s[0], p[0], h, pos_a, pos_b)
        x1, v1 = alpha_beta_step(m.position_m[1], m.velocity_m_s[1], p[1], h, pos_a, pos_b)
        x2, v2 = alpha_beta_step(m.position_m[2], m.velocity_m_s[2], p[2], h, pos_a, pos_b)
        px, pv = (x0, x1, x2), (v0, v1, v2)
    if has_rotation and dt > 0.0:
        k = dt / (rate_filter_s + dt)
        rate_pose = vec3.low_pass(rate_pose, vec3.rotation_rate(m.rotation, rotation, dt), k)
    # the swing: measured from a payload sample of the same frame, else predicted or lost
    sx, sv, s_started = m.swing_rad, m.swing_rate_rad_s, m.swing_started
    swing_stamp, has_swing = m.swing_stamp_ns, m.has_swing
    used, has_used = m.payload_used_ns, m.has_payload_used
    cable_m, paired, has_paired = m.cable_m, m.paired_payload_m, m.has_paired
    status = SWING_LOST
    fresh = m.has_payload and (not m.has_payload_used or m.payload_stamp_ns != used) \
        and abs(stamp_ns - m.payload_stamp_ns) <= pairing_s * 1e9
    if fresh:
        d = vec3.sub(m.payload_m, p)
        length = vec3.norm(d)
        if length >= 1e-9:
            theta = swing_angles(d, length)
            cable_m, paired, has_paired = length, m.payload_m, True
            dt_sw = 0.0 if not has_swing else (stamp_ns - swing_stamp) * 1e-9
            if dt_sw > occlusion_s or length < slack_m:
                # the rate before the gap is meaningless, and so is a slack cable's
                s_started = False
            if not s_started:
                sx, sv, s_started = theta, (0.0, 0.0), True
            else:
                h_sw = dt_sw if dt_sw > 0 else 1.0
                a0, b0 = alpha_beta_step(sx[0], sv[0], theta[0], h_sw, sw_a, sw_b)
                a1, b1 = alpha_beta_step(sx[1], sv[1], theta[1], h_sw, sw_a, sw_b)
                sx, sv = (a0, a1), (b0, b1)
            swing_stamp, has_swing = stamp_ns, True
            used, has_used = m.payload_stamp_ns, True
            status = SWING_MEASURED
    if status != SWING_MEASURED and has_swing and (stamp_ns - swing_stamp) * 1e-9 <= occlusion_s:
        status = SWING_PREDICTED  # from the last update, without drifting the tracker
    memory = EstimatorMemory(
        stamp_ns, True, m.payload_stamp_ns, m.has_payload, m.payload_m, used, has_used,
        rotation, True, rate_pose, m.gyro_rad_s, m.gyro_stamp_ns, m.has_gyro, swing_stamp,
        has_swing, px, pv, True, sx, sv, s_started, cable_m, paired, has_paired, restarts)
    if fresh_start:
        return memory, NO_OUTPUT, nothing, status, False
    swing, swing_rate = (0.0, 0.0), (0.0, 0.0)
    if status != SWING_LOST:
        age = (stamp_ns - swing_stamp) * 1e-9
        swing, swing_rate = (sx[0] + sv[0] * age, sx[1] + sv[1] * age), sv
    omega = rate_pose
    if m.has_gyro and abs(stamp_ns - m.gyro_stamp_ns) * 1e-9 <= gyro_timeout_s:
        omega = m.gyro_rad_s
    slack = status != SWING_LOST and cable_m < slack_m
    return memory, ACCEPTED, StateFloats(px, pv, swing, swing_rate, rotation, omega), status, \
        slack


class Estimator:
    """Fuses quad poses, payload positions and (optionally) gyro rates.

    Call :meth:`add_payload` and :meth:`add_gyro` as samples arrive and :meth:`add_quad_pose`
    for each quad pose; the latter returns an :class:`EstimatorOutput`, or ``None`` for the
    first sample and the first one after a gap longer than the stale timeout (the rates are not
    known yet). Rejected samples are counted in :attr:`rejections` and return ``None``. Inputs
    are sequences (arrays, lists, tuples). The memory is an :class:`EstimatorMemory`, advanced
    by the step functions above (those the campaign's kernel compiles).
    """

    def __init__(self, params: EstimatorParams) -> None:
        AlphaBetaTracker(1, params.position_alpha, params.position_beta)  # the gains' range
        AlphaBetaTracker(1, params.swing_alpha, params.swing_beta)
        self.params = params
        self.memory = estimator_memory(params.cable_length_m)
        self._settings = estimator_settings(params)
        self.rejections: dict[Rejection, int] = {r: 0 for r in Rejection}

    @property
    def restarts(self) -> int:
        """Restarts after a dropout longer than the stale timeout."""
        return self.memory.restarts

    def _count(self, code: int) -> bool:
        if code in _REJECTIONS:
            self.rejections[_REJECTIONS[code]] += 1
            return False
        return True

    def add_payload(self, stamp_ns: int, position: Sequence[float]) -> bool:
        """A payload marker position (world, m). Returns whether it was accepted."""
        self.memory, code = estimator_payload_step(self.memory, int(stamp_ns),
                                                   vec3.vec(position))
        return self._count(code)

    def add_gyro(self, stamp_ns: int, angular_velocity: Sequence[float]) -> bool:
        """A body angular velocity (FLU, rad/s) from a gyro. Returns whether it was accepted."""
        self.memory, code = estimator_gyro_step(self.memory, int(stamp_ns),
                                                vec3.vec(angular_velocity))
        return self._count(code)

    def add_quad_pose(self, stamp_ns: int, position: Sequence[float],
                      quaternion_wxyz: Sequence[float]) -> EstimatorOutput | None:
        """A quad pose (world ENU position [m], body->world quaternion (w, x, y, z))."""
        q = tuple(float(c) for c in quaternion_wxyz)
        if len(q) != 4:
            raise ValueError(f'a quaternion has 4 components, not {len(q)}')
        memory, code, floats, status, slack = estimator_pose_step(
            self.memory, self._settings, int(stamp_ns), vec3.vec(position), q)
        self.memory = memory
        if code != ACCEPTED:
            self._count(code)
            return None
        lost = status == SWING_LOST
        return EstimatorOutput(stamp_ns=int(stamp_ns), floats=floats,
                               swing_status=_SWING_STATUS[status], slack_cable=slack,
                               cable_length_measured_m=memory.cable_m,
                               payload_position_m=None if lost or not memory.has_paired
                               else memory.paired_payload_m)

    def is_stale(self, now_ns: int) -> bool:
        """Whether the last accepted quad pose is older than the stale timeout."""
        return not self.memory.has_quad or \
            (now_ns - self.memory.quad_stamp_ns) * 1e-9 > self.params.stale_timeout_s
