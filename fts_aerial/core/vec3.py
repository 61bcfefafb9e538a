"""3-vectors and 3x3 matrices as tuples of floats, for the per-step maths of the 100 Hz loop.

numpy pays a fixed cost per call (dispatch, a new array) that dwarfs the arithmetic on three
numbers, and a live node pays it again on cold caches after each sleep between states. On these
tuples the controller update is 2.6x cheaper than it was with numpy arrays (135 -> 51 us), the
estimator update 3.3x (45 -> 13.5 us), and the live controller step after a 10 ms sleep about
half (``bench/bench_closed_loop.py``). The per-step interfaces take and return these tuples
(``GeometricController.step``, ``Ftdo``, ``Estimator``, ``Mixer.nominal_feasible_vec3``,
``payload_offset``); the others (``GeometricController.update``, ``Plant``, ``so3``) take and
return numpy arrays and convert at their edge.

A :data:`Vec3` is ``(x, y, z)``; a :data:`Mat3` is the nine entries row by row,
``(m00, m01, m02, m10, ..., m22)``. Frames and units are those of the caller's names.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from fts_aerial.core.jit import jitable

__all__ = ['Vec3', 'Mat3', 'ZERO', 'IDENTITY', 'vec', 'mat', 'array', 'matrix', 'add', 'sub',
           'scale', 'axpy', 'dot', 'cross', 'norm', 'mul', 'mul_t', 'matmul', 'matmul_t',
           'exp_so3', 'rot_z', 'yaw_of', 'column', 'vex', 'log_so3', 'rotation_rate',
           'low_pass', 'rot_to_quat', 'quat_to_rot', 'all_finite']

Vec3 = tuple[float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]

ZERO: Vec3 = (0.0, 0.0, 0.0)
IDENTITY: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def vec(a: Sequence[float] | np.ndarray) -> Vec3:
    """A 3-vector (array, list or tuple) as a tuple of floats."""
    if type(a) is tuple and len(a) == 3:
        return a  # type: ignore[return-value]
    if isinstance(a, np.ndarray):
        a = a.tolist()
    return (float(a[0]), float(a[1]), float(a[2]))


def mat(m: np.ndarray | Mat3) -> Mat3:
    """A (3, 3) array (or a :data:`Mat3` already) as a :data:`Mat3`."""
    if type(m) is tuple and len(m) == 9:
        return m  # type: ignore[return-value]
    return tuple(np.asarray(m, dtype=float).ravel().tolist())  # type: ignore[return-value]


def array(a: Sequence[float]) -> np.ndarray:
    """Back to a numpy array (for the public interfaces)."""
    return np.array(a, dtype=float)


def matrix(m: Mat3) -> np.ndarray:
    """A :data:`Mat3` as a (3, 3) array."""
    return np.array(m, dtype=float).reshape(3, 3)


@jitable
def add(a: Vec3, b: Vec3) -> Vec3:
    """a + b."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jitable
def sub(a: Vec3, b: Vec3) -> Vec3:
    """a - b."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jitable
def scale(k: float, a: Vec3) -> Vec3:
    """k a."""
    return (k * a[0], k * a[1], k * a[2])


@jitable
def axpy(k: float, a: Vec3, b: Vec3) -> Vec3:
    """k a + b."""
    return (k * a[0] + b[0], k * a[1] + b[1], k * a[2] + b[2])


@jitable
def dot(a: Vec3, b: Vec3) -> float:
    """a . b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jitable
def cross(a: Vec3, b: Vec3) -> Vec3:
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jitable
def norm(a: Vec3) -> float:
    """|a|."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jitable
def mul(m: Mat3, v: Vec3) -> Vec3:
    """M v."""
    x, y, z = v
    return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z,
            m[6] * x + m[7] * y + m[8] * z)


@jitable
def mul_t(m: Mat3, v: Vec3) -> Vec3:
    """M^T v."""
    x, y, z = v
    return (m[0] * x + m[3] * y + m[6] * z, m[1] * x + m[4] * y + m[7] * z,
            m[2] * x + m[5] * y + m[8] * z)


@jitable
def matmul_t(a: Mat3, b: Mat3) -> Mat3:
    """A^T B."""
    return (a[0] * b[0] + a[3] * b[3] + a[6] * b[6], a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
            a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
            a[1] * b[0] + a[4] * b[3] + a[7] * b[6], a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
            a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
            a[2] * b[0] + a[5] * b[3] + a[8] * b[6], a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
            a[2] * b[2] + a[5] * b[5] + a[8] * b[8])


@jitable
def matmul(a: Mat3, b: Mat3) -> Mat3:
    """A B."""
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
            a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@jitable
def exp_so3(w: Vec3) -> Mat3:
    """Rodrigues: exp(sk(w)) for a rotation vector w [rad] (:func:`so3.exp_so3` on arrays).

    I + sin(theta) K + (1 - cos(theta)) K^2 with K = sk(w / theta), K^2 = k k^T - I; below
    theta = 1e-9 the first order I + sk(w).
    """
    theta = norm(w)
    if theta < 1e-9:
        return (1.0, -w[2], w[1], w[2], 1.0, -w[0], -w[1], w[0], 1.0)
    x, y, z = w[0] / theta, w[1] / theta, w[2] / theta
    s, c = math.sin(theta), 1.0 - math.cos(theta)
    return (1.0 + c * (x * x - 1.0), -s * z + c * x * y, s * y + c * x * z,
            s * z + c * x * y, 1.0 + c * (y * y - 1.0), -s * x + c * y * z,
            -s * y + c * x * z, s * x + c * y * z, 1.0 + c * (z * z - 1.0))


@jitable
def rot_z(yaw_rad: float) -> Mat3:
    """Rotation about z by ``yaw_rad`` (:func:`so3.rot_z` on arrays)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


@jitable
def yaw_of(r: Mat3) -> float:
    """ZYX yaw of R [rad] (:func:`so3.yaw_of` on arrays)."""
    return math.atan2(r[3], r[0])


@jitable
def column(m: Mat3, j: int) -> Vec3:
    """The j-th column of M (for a rotation, body axis j in the world frame)."""
    return (m[j], m[3 + j], m[6 + j])


@jitable
def vex(m: Mat3) -> Vec3:
    """vex((M - M^T)/2): the inverse of sk(x) y = x cross y on the skew part of any M."""
    return (0.5 * (m[7] - m[5]), 0.5 * (m[2] - m[6]), 0.5 * (m[3] - m[1]))


@jitable
def log_so3(r: Mat3) -> Vec3:
    """Rotation vector w [rad] with exp(sk(w)) = R, |w| <= pi (:func:`so3.log_so3` on arrays)."""
    cos_theta = max(-1.0, min(1.0, (r[0] + r[4] + r[8] - 1.0) * 0.5))
    theta = math.acos(cos_theta)
    v = vex(r)  # sin(theta) axis
    if theta < 1e-7:
        return v
    if math.pi - theta < 1e-4:
        # near pi, sin(theta) -> 0 loses the axis: sym(R) - cos I = (1 - cos) k k^T instead
        # (Rodrigues); take its strongest column
        d0, d1, d2 = r[0] - cos_theta, r[4] - cos_theta, r[8] - cos_theta
        s01, s02, s12 = 0.5 * (r[1] + r[3]), 0.5 * (r[2] + r[6]), 0.5 * (r[5] + r[7])
        if d0 >= d1 and d0 >= d2:
            col = (d0, s01, s02)
        elif d1 >= d2:
            col = (s01, d1, s12)
        else:
            col = (s02, s12, d2)
        n = norm(col)
        k = theta / n if n > 0.0 else math.nan  # not a rotation
        if dot(col, v) < 0.0:  # vex(R) = sin(theta) k fixes the sign
            k = -k
        return scale(k, col)
    return scale(theta / math.sin(theta), v)


@jitable
def rotation_rate(r_prev: Mat3, r: Mat3, dt: float) -> Vec3:
    """Omega = log(R_prev^T R) / dt [rad/s]: the backward difference of R through the log map.

    The body rate (frame of ``r_prev``) that turns ``r_prev`` into ``r`` in ``dt`` [s].
    """
    return scale(1.0 / dt, log_so3(matmul_t(r_prev, r)))


@jitable
def low_pass(y: Vec3, u: Vec3, k: float) -> Vec3:
    """One step of the first-order low-pass y <- y + k (u - y), k = dt / (T_f + dt)."""
    return (y[0] + k * (u[0] - y[0]), y[1] + k * (u[1] - y[1]), y[2] + k * (u[2] - y[2]))


@jitable
def quat_to_rot(q: Sequence[float]) -> Mat3:
    """(w, x, y, z) -> R, the quaternion normalised first (:func:`so3.quat_to_rot` on arrays)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not n > 0.0:
        n = math.nan  # the zero quaternion: a matrix of NaN, as numpy would give
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@jitable
def rot_to_quat(r: Mat3) -> tuple[float, float, float, float]:
    """R -> (w, x, y, z) with w >= 0, Shepperd's method (:func:`so3.rot_to_quat` on arrays).

    Each branch takes the square root of a sum that its condition keeps at 1 or more, so only
    NaN entries give NaN.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    t = r00 + r11 + r22
    if t > 0.0:
        s = math.sqrt(t + 1.0) * 2.0
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def all_finite(*values: Sequence[float] | float) -> bool:
    """Whether every number in the given floats and sequences of floats is finite."""
    isfinite = math.isfinite
    for v in values:
        if isinstance(v, (float, int)):
            if not isfinite(v):
                return False
        elif not all(isfinite(x) for x in v):
            return False
    return True
