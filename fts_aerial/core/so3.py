"""SO(3) helpers. Rotations R map body (FLU) vectors to world (ENU) vectors.

Quaternions in this module are scalar-first (w, x, y, z) unit quaternions; ROS messages carry
(x, y, z, w) and MAVLink (w, x, y, z) in NED/FRD -- the adapters in ``msg_adapters`` convert.
"""

from __future__ import annotations

import math

import numpy as np

from fts_aerial.core import vec3

__all__ = ['cross', 'sk', 'exp_so3', 'log_so3', 'quat_to_rot', 'rot_to_quat', 'project_to_so3',
           'yaw_of', 'rot_z', 'rot_x', 'rot_y']


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross is slow on this size)."""
    return np.array(vec3.cross(vec3.vec(a), vec3.vec(b)))


def sk(x: np.ndarray) -> np.ndarray:
    """sk(x): R^3 -> so(3) with sk(x) y = x cross y (paper notation); inverse :func:`vec3.vex`."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues: exp(sk(w)) for a rotation vector w [rad] (:func:`vec3.exp_so3`)."""
    return vec3.matrix(vec3.exp_so3(vec3.vec(w)))


def log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation vector w with exp_so3(w) = r, |w| <= pi (:func:`vec3.log_so3`)."""
    return np.array(vec3.log_so3(vec3.mat(r)))


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> R. The quaternion is normalised first."""
    return vec3.matrix(vec3.quat_to_rot(np.asarray(q, dtype=float).tolist()))


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """R -> (w, x, y, z) with w >= 0 (Shepperd's method, :func:`vec3.rot_to_quat`)."""
    return np.array(vec3.rot_to_quat(vec3.mat(r)))


_I3 = np.eye(3)


def project_to_so3(r: np.ndarray) -> np.ndarray:
    """Nearest rotation to ``r`` in the Frobenius norm (polar decomposition by SVD).

    A matrix that already is a rotation to 1e-12 is returned as it is (the SVD is the dearest
    step of a command's way to the wire, and a command decoded from a quaternion is one).
    """
    r = np.asarray(r, dtype=float)
    if np.abs(r.T @ r - _I3).max() <= 1e-12 and np.linalg.det(r) > 0.0:
        return r
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def rot_x(a: float) -> np.ndarray:
    """Rotation about world/body x by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation about y by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation about z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(r: np.ndarray) -> float:
    """ZYX yaw of R [rad] (ENU: 0 = body x along world east)."""
    return math.atan2(r[1, 0], r[0, 0])
