"""The fusing estimator (core.fusion): closed-form motion, late frames, outliers, occlusions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fts_aerial.core import fusion, vec3
from fts_aerial.core.estimator import (EstimatorParams, FusionParams, fusion_settings,
                                       estimator_params_from_mapping)
from fts_aerial.core.params import ParamsError
from fts_aerial.core.plant import payload_offset

G = 9.81
CABLE = 0.98
IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)


def _settings(**fusion_keys) -> tuple[float, ...]:
    return fusion_settings(EstimatorParams(cable_length_m=CABLE, kind='fusing',
                                           fusion=FusionParams(**fusion_keys), gravity_m_s2=G))


def _fly(settings, truth, duration_s: float, imu_hz: float = 100.0, frame_hz: float = 30.0,
         latency_s: float = 0.0, payload_seen=lambda t: True, outliers=()):
    """Feed the estimator as a vehicle would: IMU reports at ``imu_hz`` and frames captured at
    ``frame_hz`` and delivered ``latency_s`` later, in the order they arrive.

    ``truth(t)`` -> (position [m], velocity [m/s], acceleration [m/s^2], swing [rad]) of a
    level vehicle; ``outliers`` frame indices whose position is 0.5 m off. Returns the
    memory and the outputs [(t [s], state floats, swing status)].
    """
    m = fusion.fusion_memory()
    events = []
    # the IMU goes on until every frame was delivered (up to 0.1 s late)
    for k in range(int((duration_s + 0.12) * imu_hz) + 1):
        events.append((round(k * 1e9 / imu_hz), 1, k))
    for k in range(int(duration_s * frame_hz) + 1):
        events.append((round(k * 1e9 / frame_hz + latency_s * 1e9), 0, k))
    events.sort()
    outputs = []
    for t_ns, kind, k in events:
        if kind == 1:
            p, v, a, th = truth(t_ns * 1e-9)
            code = fusion.fusion_imu_step(m, settings, t_ns, (0.0, 0.0, 0.0),
                                          (a[0], a[1], a[2] + G), True)
            if code == fusion.OUTPUT:
                est, status, _ = fusion.fusion_output(m, settings, t_ns)
                outputs.append((t_ns * 1e-9, est, status))
        else:
            stamp = round(k * 1e9 / frame_hz)
            p, v, a, th = truth(stamp * 1e-9)
            q = tuple(p)
            if k in outliers:
                q = (p[0] + 0.5, p[1], p[2])
            payload = tuple(np.asarray(p) + CABLE * np.asarray(payload_offset(th)))
            fusion.fusion_frame_step(m, settings, stamp, q, IDENTITY_Q, payload,
                                     payload_seen(stamp * 1e-9))
    return m, outputs


def _accelerating(t):
    """Constant acceleration (0.4, -0.2, 0.1) m/s^2 from rest at (0, 0, 1), hanging payload
    (its swing is what a level vehicle accelerating so would have at rest: small, here 0)."""
    a = np.array([0.4, -0.2, 0.1])
    return np.array([0.0, 0.0, 1.0]) + 0.5 * a * t * t, a * t, a, (0.0, 0.0)


def test_constant_acceleration_is_tracked_between_slow_frames():
    """With the accelerometer, the state between 10 Hz frames is the closed form's: the
    propagation of a constant acceleration is exact, so the error is what the frames leave."""
    m, out = _fly(_settings(), _accelerating, 4.0, frame_hz=10.0)
    assert out[0][0] == 0.0  # a state per IMU report from the first frame on
    late = [(t, e) for t, e, _ in out if 2.0 < t <= 4.0]
    assert len(late) == 200  # every IMU report, not every frame
    for t, est in late:
        p, v, _, _ = _accelerating(t)
        assert np.abs(np.array(est.position) - p).max() < 1e-6
        assert np.abs(np.array(est.velocity) - v).max() < 1e-5


def test_a_late_frame_is_fused_at_its_capture_time():
    """Frames delivered 80 ms late (with IMU reports in between) give the same state, once
    delivered, as the same frames on time: each is fused where it belongs."""
    def swinging(t):
        p, v, a, _ = _accelerating(t)
        return p, v, a, (0.05 * math.cos(3.0 * t), 0.0)
    s = _settings()
    m0, on_time = _fly(s, swinging, 3.0, frame_hz=30.0, latency_s=0.0)
    m1, late = _fly(s, swinging, 3.0, frame_hz=30.0, latency_s=0.08)
    assert m1.k[fusion.K_FUSED] == m0.k[fusion.K_FUSED] == 91
    assert m1.k[fusion.K_TOO_OLD] == 0
    # the same IMU instants; after the last frame's delivery (3.08 s) the two agree
    a = {round(t, 3): e for t, e, _ in on_time}
    b = {round(t, 3): e for t, e, _ in late}
    assert not np.allclose(a[3.05].swing, b[3.05].swing, atol=1e-6)  # the last not yet in
    for t in (3.09, 3.1):
        assert np.allclose(a[t].position, b[t].position, atol=1e-12)
        assert np.allclose(a[t].velocity, b[t].velocity, atol=1e-12)
        assert np.allclose(a[t].swing, b[t].swing, atol=1e-12)
        assert np.allclose(a[t].swing_rate, b[t].swing_rate, atol=1e-12)


def test_a_frame_older_than_the_history_is_dropped_and_counted():
    s = _settings(history_s=0.05)
    m, _ = _fly(s, _accelerating, 1.0, frame_hz=20.0, latency_s=0.2)
    assert m.k[fusion.K_TOO_OLD] > 0
    # and a frame not newer than the last fused one is refused
    last = int(m.k[fusion.K_LAST_FRAME])
    assert fusion.fusion_frame_step(m, s, last, (0.0, 0.0, 1.0), IDENTITY_Q, (0.0, 0.0, 0.0),
                                    False) == fusion.REJECTED_NOT_INCREASING


def test_an_outlier_is_gated_and_counted_and_a_run_of_them_restarts_the_position():
    s = _settings()
    m, out = _fly(s, _accelerating, 3.0, frame_hz=30.0, outliers=(40,))
    assert m.k[fusion.K_GATED_POS] == 1 and m.k[fusion.K_RESETS] == 0
    for t, est, _ in out:
        assert np.abs(np.array(est.position) - _accelerating(t)[0]).max() < 1e-3
    # five in a row: the filter restarts from the measurement (the truth moved, not the fix)
    m, out = _fly(s, _accelerating, 3.0, frame_hz=30.0, outliers=range(40, 91))
    assert m.k[fusion.K_RESETS] >= 1
    assert m.k[fusion.K_GATED_POS] < 51


def test_through_an_occlusion_the_swing_follows_the_pendulum_and_is_lost_when_untrusted():
    """A hovering vehicle, its payload swinging 0.03 rad (small: theta = A cos(w t), w^2 =
    g / l), hidden from 1 s on: the predicted swing follows the pendulum, its covariance
    grows, and past swing_trust_std_rad it is reported lost."""
    w = math.sqrt(G / CABLE)

    def hover(t):
        return np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), \
            (0.03 * math.cos(w * t), 0.0)
    s = _settings(swing_trust_std_rad=0.01)
    m, out = _fly(s, hover, 4.0, frame_hz=30.0, payload_seen=lambda t: t < 1.0)
    statuses = {round(t, 2): st for t, _, st in out}
    assert statuses[0.5] == fusion.SWING_MEASURED
    assert statuses[1.2] == fusion.SWING_PREDICTED
    assert statuses[3.9] == fusion.SWING_LOST
    for t, est, st in out:
        if 1.0 < t < 1.5:  # half a second of prediction, from the model alone
            assert abs(est.swing[0] - 0.03 * math.cos(w * t)) < 2e-3
    assert est.swing == (0.0, 0.0)  # a lost swing is not reported


def test_without_an_imu_it_outputs_at_each_frame():
    s = _settings()
    m = fusion.fusion_memory()
    codes = [fusion.fusion_frame_step(m, s, k * 10_000_000, (0.01 * k, 0.0, 1.0), IDENTITY_Q,
                                      (0.01 * k, 0.0, 1.0 - CABLE), True) for k in range(50)]
    assert codes[0] == fusion.INITIALISED and set(codes[1:]) == {fusion.OUTPUT}
    est, status, slack = fusion.fusion_output(m, s, 49 * 10_000_000)
    assert est.velocity[0] == pytest.approx(1.0, abs=0.05)  # 0.01 m per 10 ms
    assert status == fusion.SWING_MEASURED and not slack


def test_bad_input_is_refused_and_counted():
    s = _settings()
    m = fusion.fusion_memory()
    nan = float('nan')
    assert fusion.fusion_frame_step(m, s, 1, (nan, 0.0, 1.0), IDENTITY_Q, (0.0, 0.0, 0.0),
                                    False) == fusion.REJECTED_NON_FINITE
    assert fusion.fusion_frame_step(m, s, 1, (0.0, 0.0, 1.0), (0.9, 0.0, 0.0, 0.0),
                                    (0.0, 0.0, 0.0), False) == fusion.REJECTED_NON_UNIT
    assert fusion.fusion_imu_step(m, s, 1, (nan, 0.0, 0.0), (0.0, 0.0, G), True) == \
        fusion.REJECTED_NON_FINITE
    assert m.k[fusion.K_NON_FINITE] == 2 and m.k[fusion.K_NON_UNIT] == 1
    assert m.k[fusion.K_INIT] == 0


def test_the_keys_are_strict():
    p = estimator_params_from_mapping({'kind': 'fusing', 'fusion': {'history_s': 0.5,
                                                                    'reset_after': 3}}, CABLE)
    assert p.kind == 'fusing' and p.fusion.history_s == 0.5 and p.fusion.reset_after == 3
    with pytest.raises(ParamsError, match='kind'):
        estimator_params_from_mapping({'kind': 'kalman'}, CABLE)
    with pytest.raises(ParamsError, match='fusion.histroy_s'):
        estimator_params_from_mapping({'fusion': {'histroy_s': 0.5}}, CABLE)
    with pytest.raises(ParamsError, match='reset_after'):
        estimator_params_from_mapping({'fusion': {'reset_after': 2.5}}, CABLE)
    with pytest.raises(ParamsError, match='history_s'):
        estimator_params_from_mapping({'fusion': {'history_s': 5.0}}, CABLE)


def test_the_attitude_is_integrated_from_the_gyro_between_frames():
    """A vehicle yawing at 0.5 rad/s, frames at 10 Hz: between them the attitude is the gyro's
    integral (exact for a constant rate)."""
    s = _settings()
    m = fusion.fusion_memory()
    rate = 0.5
    for k in range(0, 101):
        t_ns = k * 10_000_000
        fusion.fusion_imu_step(m, s, t_ns, (0.0, 0.0, rate), (0.0, 0.0, G), True)
        if k % 10 == 0:
            q = vec3.rot_to_quat(vec3.rot_z(rate * t_ns * 1e-9))
            fusion.fusion_frame_step(m, s, t_ns, (0.0, 0.0, 1.0), q, (0.0, 0.0, 1.0 - CABLE),
                                     True)
    for k in range(101, 110):
        t_ns = k * 10_000_000
        assert fusion.fusion_imu_step(m, s, t_ns, (0.0, 0.0, rate), (0.0, 0.0, G), True) == \
            fusion.OUTPUT
        est, _, _ = fusion.fusion_output(m, s, t_ns)
        assert np.allclose(est.rotation, vec3.rot_z(rate * t_ns * 1e-9), atol=1e-12)
