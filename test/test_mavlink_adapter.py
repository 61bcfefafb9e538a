"""ENU/FLU <-> NED/FRD and the thrust model: known cases, round trips, a fuzzed encoder."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fts_aerial.core.command import AttitudeThrustCommand
from fts_aerial.core.so3 import exp_so3, quat_to_rot, rot_x, rot_y, rot_z
from msg_adapters.mavlink import (TYPE_MASKS, ThrustModel, decode_attitude_target,
                                  encode_attitude_target, limit_tilt, rates_flu_to_frd,
                                  rotation_enu_to_ned, rotation_ned_to_enu)

HOVER = ThrustModel('hover', hover_thrust_n=16.072, hover_throttle=0.55)
QUAD = ThrustModel('quadratic', hover_thrust_n=16.072, max_thrust_n=48.04)


def _yaw_pitch_roll(r_ned):
    return (math.degrees(math.atan2(r_ned[1, 0], r_ned[0, 0])),
            math.degrees(-math.asin(r_ned[2, 0])),
            math.degrees(math.atan2(r_ned[2, 1], r_ned[2, 2])))


def test_yaw_zero_in_enu_is_plus_90_in_ned():
    yaw, pitch, roll = _yaw_pitch_roll(rotation_enu_to_ned(np.eye(3)))
    assert (yaw, pitch, roll) == pytest.approx((90.0, 0.0, 0.0), abs=1e-9)
    yaw, _, _ = _yaw_pitch_roll(rotation_enu_to_ned(rot_z(math.radians(90))))  # nose north
    assert yaw == pytest.approx(0.0, abs=1e-9)


def test_roll_right_and_pitch_nose_down():
    # roll right: positive about FLU x (forward): the left side (+y) goes up
    _, _, roll = _yaw_pitch_roll(rotation_enu_to_ned(rot_x(math.radians(10))))
    assert roll == pytest.approx(10.0, abs=1e-9)
    # nose down: FLU rotation about +y (left) by a positive angle
    _, pitch, _ = _yaw_pitch_roll(rotation_enu_to_ned(rot_y(math.radians(10))))
    assert pitch == pytest.approx(-10.0, abs=1e-9)
    np.testing.assert_allclose(rates_flu_to_frd([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])


def test_rotation_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(50):
        r = exp_so3(rng.uniform(-3, 3, 3))
        np.testing.assert_allclose(rotation_ned_to_enu(rotation_enu_to_ned(r)), r, atol=1e-12)
        assert np.linalg.det(rotation_enu_to_ned(r)) == pytest.approx(1.0)


@pytest.mark.parametrize('model', [HOVER, QUAD])
def test_thrust_model_round_trip_and_clamps(model):
    assert model.normalise(HOVER.hover_thrust_n) == pytest.approx(
        0.55 if model is HOVER else math.sqrt(16.072 / 48.04))
    for f in np.linspace(0.0, 25.0, 26):
        assert model.newtons(model.normalise(f)) == pytest.approx(f, abs=1e-9)
    assert model.normalise(1e9) == 1.0 and model.normalise(-5.0) == 0.0
    assert model.normalise(float('nan')) == 0.0
    with pytest.raises(ValueError):
        ThrustModel('linear', 1.0)


class _Msg:
    def __init__(self, t):
        self.q = list(t.q_wxyz)
        self.body_roll_rate, self.body_pitch_rate, self.body_yaw_rate = t.body_rates_frd
        self.thrust = t.thrust
        self.type_mask = t.type_mask


def test_encode_decode_round_trip():
    rd = exp_so3(np.array([0.1, -0.2, 1.0]))
    cmd = AttitudeThrustCommand(5, 15.0, np.zeros(3), rd, np.array([0.1, 0.2, -0.3]), np.zeros(3))
    t = encode_attitude_target(cmd, HOVER, type_mask=TYPE_MASKS['attitude_thrust'],
                               tilt_max_rad=1.0, max_rate_rad_s=5.0, max_thrust_n=40.0)
    r, w, f, mask = decode_attitude_target(_Msg(t), HOVER)
    np.testing.assert_allclose(r, rd, atol=1e-12)
    np.testing.assert_allclose(w, [0.1, 0.2, -0.3], atol=1e-12)
    assert f == pytest.approx(15.0) and mask == 7


def test_tilt_is_limited_keeping_the_heading():
    r = rot_z(0.7) @ rot_x(1.2)
    lim = limit_tilt(r, math.radians(30))
    assert math.degrees(math.acos(lim[2, 2])) == pytest.approx(30.0)
    np.testing.assert_allclose(lim.T @ lim, np.eye(3), atol=1e-12)
    horiz = r[:2, 2] / np.linalg.norm(r[:2, 2])
    np.testing.assert_allclose(lim[:2, 2] / np.linalg.norm(lim[:2, 2]), horiz, atol=1e-12)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1e12, 1e12))


@settings(max_examples=400, deadline=None)
@given(q=st.lists(finite_or_not, min_size=4, max_size=4),
       rates=st.lists(finite_or_not, min_size=3, max_size=3), thrust=finite_or_not,
       model=st.sampled_from([HOVER, QUAD]))
def test_fuzzed_commands_never_put_a_bad_field_on_the_wire(q, rates, thrust, model):
    qa = np.array(q)
    with np.errstate(all='ignore'):
        norm = float(np.linalg.norm(qa)) if np.all(np.isfinite(qa)) else float('nan')
        rd = quat_to_rot(qa) if math.isfinite(norm) and 1e-6 < norm < 1e150 \
            else np.full((3, 3), float('nan'))
    cmd = AttitudeThrustCommand(0, thrust, np.zeros(3), rd, np.array(rates), np.zeros(3))
    t = encode_attitude_target(cmd, model, type_mask=7, tilt_max_rad=math.radians(35),
                               max_rate_rad_s=4.0, max_thrust_n=40.0)
    if t is None:
        assert not (np.all(np.isfinite(rd)) and np.all(np.isfinite(rates))
                    and math.isfinite(thrust))
        return
    assert all(math.isfinite(v) for v in (*t.q_wxyz, *t.body_rates_frd, t.thrust))
    assert abs(math.sqrt(sum(v * v for v in t.q_wxyz)) - 1.0) < 1e-9
    assert 0.0 <= t.thrust <= 1.0
    assert all(abs(v) <= 4.0 for v in t.body_rates_frd)
    r_enu = rotation_ned_to_enu(quat_to_rot(np.array(t.q_wxyz)))
    assert math.degrees(math.acos(min(1.0, r_enu[2, 2]))) <= 35.0 + 1e-6


def test_quaternion_path_is_the_matrix_conversion_p_r_f():
    """The bridge's float path (q_P q q_F) against R_ned = P R F on matrices, tilted beyond the
    limit or not, with any quaternion norm and sign."""
    from fts_aerial.core.so3 import rot_to_quat
    from msg_adapters.mavlink import encode_attitude_target_floats
    rng = np.random.default_rng(4)
    tilt_max = math.radians(35)
    for _ in range(300):
        r = exp_so3(rng.normal(scale=0.8, size=3))
        q_enu = rot_to_quat(r) * rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)
        rates = rng.normal(size=3) * 3.0
        t = encode_attitude_target_floats(tuple(q_enu), tuple(rates), 20.0, HOVER, type_mask=0,
                                          tilt_max_rad=tilt_max, max_rate_rad_s=2.0,
                                          max_thrust_n=40.0)
        expected = rot_to_quat(rotation_enu_to_ned(limit_tilt(r, tilt_max)))
        np.testing.assert_allclose(t.q_wxyz, expected, atol=1e-12)
        np.testing.assert_allclose(t.body_rates_frd, np.clip(rates_flu_to_frd(rates), -2, 2))
        assert t.thrust == pytest.approx(HOVER.normalise(20.0))
