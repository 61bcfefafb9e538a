"""vec3: the tuple arithmetic behind the 100 Hz loop agrees with numpy's matrix algebra."""

import math

import numpy as np
import pytest

from fts_aerial.core import vec3
from fts_aerial.core.so3 import exp_so3, sk


@pytest.fixture
def rng():
    return np.random.default_rng(3)


def test_products_match_numpy(rng):
    for _ in range(50):
        a, b = rng.normal(size=3), rng.normal(size=3)
        m, n = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        ta, tb, tm, tn = vec3.vec(a), vec3.vec(b), vec3.mat(m), vec3.mat(n)
        np.testing.assert_allclose(vec3.cross(ta, tb), np.cross(a, b), atol=1e-14)
        assert vec3.dot(ta, tb) == pytest.approx(a @ b, abs=1e-14)
        assert vec3.norm(ta) == pytest.approx(np.linalg.norm(a), abs=1e-14)
        np.testing.assert_allclose(vec3.mul(tm, ta), m @ a, atol=1e-13)
        np.testing.assert_allclose(vec3.mul_t(tm, ta), m.T @ a, atol=1e-13)
        np.testing.assert_allclose(vec3.matrix(vec3.matmul_t(tm, tn)), m.T @ n, atol=1e-13)
        np.testing.assert_allclose(vec3.column(tm, 2), m[:, 2])
        np.testing.assert_allclose(vec3.axpy(0.3, ta, tb), 0.3 * a + b, atol=1e-15)
        # vex inverts sk(x) y = x cross y, and reads the skew part of any matrix
        np.testing.assert_allclose(vec3.vex(vec3.mat(sk(a) + 0.5 * (m + m.T))), a, atol=1e-14)


def test_rotation_rate_recovers_a_constant_body_rate(rng):
    for _ in range(50):
        r_prev = exp_so3(rng.normal(size=3))
        omega, dt = rng.normal(size=3), 0.01
        r = r_prev @ exp_so3(omega * dt)
        np.testing.assert_allclose(vec3.rotation_rate(vec3.mat(r_prev), vec3.mat(r), dt), omega,
                                   atol=1e-10)


def test_low_pass_step_response():
    """y_n = u (1 - (1 - k)^n) for a step u from y_0 = 0."""
    k, u, y = 0.2, (1.0, -2.0, 0.5), vec3.ZERO
    for n in range(1, 30):
        y = vec3.low_pass(y, u, k)
        np.testing.assert_allclose(y, np.array(u) * (1.0 - (1.0 - k) ** n), atol=1e-14)


def test_rotation_conversions_round_trip(rng):
    for _ in range(200):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, math.pi - 1e-6) / np.linalg.norm(w)
        r = exp_so3(w)
        np.testing.assert_allclose(vec3.log_so3(vec3.mat(r)), w, atol=1e-6)
        q = vec3.rot_to_quat(vec3.mat(r))
        assert q[0] >= 0.0 and math.isclose(sum(c * c for c in q), 1.0)
        np.testing.assert_allclose(vec3.matrix(vec3.quat_to_rot(q)), r, atol=1e-12)
    # a quaternion that is not unit is normalised first
    np.testing.assert_allclose(vec3.matrix(vec3.quat_to_rot((0.0, 0.0, 0.0, 2.0))),
                               np.diag([-1.0, -1.0, 1.0]), atol=1e-15)


def test_log_near_pi_picks_the_axis_and_its_sign():
    axis = np.array([0.48, -0.6, 0.64])
    for theta in (math.pi - 1e-5, math.pi):
        w = vec3.log_so3(vec3.mat(exp_so3(theta * axis)))
        assert vec3.norm(w) == pytest.approx(theta, abs=1e-7)  # acos loses digits at -1
        np.testing.assert_allclose(np.abs(np.array(w) / vec3.norm(w)), np.abs(axis), atol=1e-6)


def test_what_is_not_a_rotation_gives_nan_not_an_exception():
    assert all(math.isnan(v) for v in vec3.quat_to_rot((0.0, 0.0, 0.0, 0.0)))
    assert all(math.isnan(v) for v in vec3.rot_to_quat((math.nan,) * 9))
    assert not vec3.all_finite(1.0, (0.0, math.inf, 0.0))
    assert not vec3.all_finite(math.nan)
    assert vec3.all_finite(1.0, 2, (0.0, 1.0, 2.0), vec3.IDENTITY)
