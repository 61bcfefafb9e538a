"""Estimator maths: swing angles, trackers, rejections, occlusions, slack cable."""

import numpy as np
import pytest

from fts_aerial.core.estimator import (NOISE_FREE_LIMIT_M, AlphaBetaTracker, Estimator,
                                       EstimatorParams, Rejection, SwingStatus, noise_advice,
                                       position_noise_std_m, swing_from_positions)
from fts_aerial.core.plant import payload_offset
from fts_aerial.core.timing import NS

Q_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def test_swing_from_positions_inverts_the_payload_model():
    rng = np.random.default_rng(4)
    for _ in range(100):
        th = rng.uniform(-1.4, 1.4, 2)
        quad = rng.normal(size=3)
        payload = quad + 0.98 * np.array(payload_offset(th))
        theta, length = swing_from_positions(tuple(quad), tuple(payload))
        np.testing.assert_allclose(theta, th, atol=1e-12)
        assert length == pytest.approx(0.98)


def test_tracker_differentiates_a_ramp_exactly():
    tr = AlphaBetaTracker(1, 1.0, 1.0)
    for k in range(10):
        tr.update(np.array([0.5 * k * 0.01]), 0.01)
    assert tr.v[0] == pytest.approx(0.5)
    with pytest.raises(ValueError):
        AlphaBetaTracker(1, 1.5, 0.1)


def _est():
    return Estimator(EstimatorParams(cable_length_m=1.0))


def test_rejections_are_counted_and_nothing_non_finite_comes_out():
    est = _est()
    assert est.add_quad_pose(1, [0, 0, 1.0], Q_LEVEL) is None  # first sample: no rates yet
    assert est.add_quad_pose(2, [0, 0, 1.0], Q_LEVEL) is not None
    assert est.add_quad_pose(3, [np.nan, 0, 1.0], Q_LEVEL) is None
    assert est.add_quad_pose(4, [0, 0, 1.0], [0.9, 0.0, 0.0, 0.0]) is None
    assert est.add_quad_pose(1, [0, 0, 1.0], Q_LEVEL) is None  # backwards stamp
    assert est.add_payload(5, [np.inf, 0, 0]) is False
    assert est.rejections[Rejection.NON_FINITE] == 2
    assert est.rejections[Rejection.NON_UNIT_QUATERNION] == 1
    assert est.rejections[Rejection.STAMP_NOT_INCREASING] == 1
    out = est.add_quad_pose(10_000_000, [0, 0, 1.0], Q_LEVEL)
    assert np.all(np.isfinite(out.state.position)) and np.all(np.isfinite(out.state.swing))


def test_occlusion_is_bridged_then_reported_lost():
    est = _est()
    dt = NS // 100
    for k in range(20):  # swinging: theta_x = 0.1 k dt
        th = np.array([0.1 * k * 0.01, 0.0])
        est.add_payload(k * dt, np.array([0, 0, 2.0]) + payload_offset(th))
        out = est.add_quad_pose(k * dt, [0, 0, 2.0], Q_LEVEL)
        assert k == 0 or out.swing_status is SwingStatus.MEASURED
    # payload hidden from now on: 0.2 s of prediction along the last rate, then lost
    statuses = []
    for k in range(20, 50):
        out = est.add_quad_pose(k * dt, [0, 0, 2.0], Q_LEVEL)
        statuses.append(out.swing_status)
        if out.swing_status is SwingStatus.PREDICTED:
            assert out.state.swing[0] == pytest.approx(0.1 * k * 0.01, abs=1e-9)
    assert statuses[:20] == [SwingStatus.PREDICTED] * 20
    assert statuses[-1] is SwingStatus.LOST


def test_slack_cable_is_flagged():
    est = _est()
    est.add_quad_pose(0, [0, 0, 2.0], Q_LEVEL)
    est.add_payload(1, [0, 0, 1.5])  # 0.5 m below a 1 m cable's anchor
    out = est.add_quad_pose(1, [0, 0, 2.0], Q_LEVEL)
    assert out.slack_cable


def test_angular_velocity_from_orientation_and_gyro():
    from fts_aerial.core.so3 import exp_so3, rot_to_quat
    est = Estimator(EstimatorParams(cable_length_m=1.0, angular_velocity_filter_s=1e-6))
    w = np.array([0.2, -0.1, 0.3])
    for k in range(5):
        out = est.add_quad_pose(k * NS // 100, [0, 0, 1.0], rot_to_quat(exp_so3(w * k * 0.01)))
    np.testing.assert_allclose(out.state.angular_velocity, w, atol=1e-5)
    est.add_gyro(5 * NS // 100, [1.0, 2.0, 3.0])
    out = est.add_quad_pose(5 * NS // 100, [0, 0, 1.0], rot_to_quat(exp_so3(w * 0.05)))
    np.testing.assert_allclose(out.state.angular_velocity, [1.0, 2.0, 3.0])


def test_a_dropout_restarts_the_rates():
    est = _est()
    for k in range(5):
        est.add_quad_pose(k * NS // 100, [0.01 * k, 0, 1.0], Q_LEVEL)
    assert est.add_quad_pose(2 * NS, [5.0, 0, 1.0], Q_LEVEL) is None  # 2 s gap, far away
    out = est.add_quad_pose(2 * NS + NS // 100, [5.01, 0, 1.0], Q_LEVEL)
    np.testing.assert_allclose(out.state.velocity, [1.0, 0, 0], atol=1e-9)
    assert est.restarts == 1


def test_stale_detection():
    est = _est()
    est.add_quad_pose(0, [0, 0, 1.0], Q_LEVEL)
    assert not est.is_stale(40_000_000)
    assert est.is_stale(60_000_000)


def test_payload_of_another_frame_is_not_paired():
    """A payload sample 10 ms older than the quad pose must not give the swing (the positions
    would be of different instants); the swing is predicted instead."""
    est = _est()
    dt = NS // 100
    for k in range(5):
        est.add_payload(k * dt, np.array([0.01 * k, 0, 1.0]) + payload_offset([0.0, 0.0]))
        est.add_quad_pose(k * dt, [0.01 * k, 0, 2.0], Q_LEVEL)
    # the quad has moved on, the payload sample is the previous frame's
    out = est.add_quad_pose(5 * dt, [0.05, 0, 2.0], Q_LEVEL)
    assert out.swing_status is SwingStatus.PREDICTED
    np.testing.assert_allclose(out.state.swing, 0.0, atol=1e-12)


def _manoeuvre(n=900, period_s=0.01):
    """Stamps [ns] and positions [m] of a climb at constant jerk (its third differences are one
    constant) with a sudden stop half way (a few third differences off it)."""
    t = np.arange(n) * period_s
    x = np.stack([0.2 * t ** 3 / 6.0, np.sin(t), 1.5 + 0.1 * t], axis=1)
    x[n // 2:, 0] = x[n // 2, 0]
    return [int(round(v * NS)) for v in t], x


def test_position_noise_from_third_differences_is_the_white_noise_std():
    stamps, x = _manoeuvre()
    rng = np.random.default_rng(11)
    for sigma in (1e-5, 5e-5, 5e-4):
        noisy = x + rng.normal(0.0, sigma, x.shape)
        # Var(d3) = 20 sigma^2; 2700 third differences: the MAD's spread is a few per cent
        assert position_noise_std_m(stamps, [tuple(p) for p in noisy]) == \
            pytest.approx(sigma, rel=0.08)
    # the manoeuvre alone has no noise (sin's third difference is 1e-6 of the 10 ms steps)
    assert position_noise_std_m(stamps, [tuple(p) for p in x]) < 1e-6
    # a lost frame: the runs across the gap are left out, not read as noise
    gap = stamps[:300] + stamps[305:]
    kept = np.concatenate([x[:300], x[305:]]) + rng.normal(0.0, 5e-5, (len(gap), 3))
    assert position_noise_std_m(gap, [tuple(p) for p in kept]) == pytest.approx(5e-5, rel=0.1)
    assert position_noise_std_m(stamps[:10], [tuple(p) for p in x[:10]]) is None


def test_noise_advice_only_for_plain_differences_over_real_noise():
    plain = EstimatorParams(cable_length_m=1.0)
    lab = EstimatorParams(cable_length_m=1.0, position_alpha=0.3, position_beta=0.05)
    advice = noise_advice(5e-4, plain)
    assert advice is not None and '0.500 mm of noise' in advice
    assert 'params/estimator_lab.yaml' in advice and 'tuned for noise-free input' in advice
    assert noise_advice(5e-4, lab) is None
    assert noise_advice(NOISE_FREE_LIMIT_M, plain) is None
    assert noise_advice(0.0, plain) is None
