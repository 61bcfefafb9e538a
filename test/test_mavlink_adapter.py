"""ENU/FLU <-> NED/FRD, the thrust model, the MAVLink link and the emulated PX4.

Frames and thrust: known cases, round trips, a fuzzed encoder. The link and the emulator over
real UDP sockets on 127.0.0.1, without ROS.
"""

import errno
import math
import os
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fts_aerial.core.command import AttitudeThrustCommand
from fts_aerial.core.params import ParamsError
from fts_aerial.core.so3 import exp_so3, quat_to_rot, rot_to_quat, rot_x, rot_y, rot_z
from fts_aerial.sim.px4_emulator import Px4Emulator
from msg_adapters.mavlink import (PX4_MAIN_MODE_OFFBOARD, TYPE_MASKS, SetpointKind, ThrustKind,
                                  ThrustModel, decode_attitude_target, encode_attitude_target,
                                  encode_attitude_target_floats, limit_tilt, rates_flu_to_frd,
                                  rotation_enu_to_ned, rotation_ned_to_enu)
from msg_adapters.mavlink_link import MavlinkLink, check_url, load_signing_key

from conftest import PARAMS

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


def test_thrust_kind_is_an_enum_that_reads_as_the_parameter_string():
    assert HOVER.kind is ThrustKind.HOVER and QUAD.kind is ThrustKind.QUADRATIC
    assert HOVER.kind == 'hover' and f'{QUAD.kind}' == 'quadratic' and str(HOVER.kind) == 'hover'
    assert ThrustModel(ThrustKind.HOVER, 16.072, 0.55) == HOVER
    with pytest.raises(ValueError, match="'hover' or 'quadratic', got 'linear'"):
        ThrustModel('linear', 1.0)
    # the setpoint kinds key the type masks by their parameter strings too
    assert SetpointKind('rates_thrust').type_mask == TYPE_MASKS['rates_thrust'] == 128
    assert [str(k) for k in SetpointKind] == list(TYPE_MASKS)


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


# -- the link, over UDP on 127.0.0.1 ---------------------------------------------------------

DEADLINE_S = 10.0  # generous: the machine may be busy


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _wait_for(predicate, what, timeout=DEADLINE_S):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'{what}: not within {timeout} s'
        time.sleep(0.005)


class _Inbox:
    """Collects what a link's receive thread hands over."""

    def __init__(self):
        self.messages = []
        self.errors = []

    def __call__(self, msg):
        self.messages.append(msg)

    def of(self, kind):
        return [m for m in self.messages if m.get_type() == kind]


def _heartbeat(m):
    m.heartbeat_send(18, 8, 0, 0, 4)


def _key_file(tmp_path, name, key):
    path = tmp_path / name
    path.write_bytes(key)
    return path


def _open_fds():
    return len(os.listdir('/proc/self/fd'))


@pytest.mark.parametrize('url', ['udpin:127.0.0.1:14540', 'udpout:localhost:14580',
                                 'tcp:127.0.0.1:5760', 'tcpin:0.0.0.0:5760', '/dev/ttyACM0'])
def test_good_urls_pass(url):
    assert check_url(url) == url


@pytest.mark.parametrize('url, why', [('', 'not a MAVLink URL'), ('http://x:1', 'not a MAVLink'),
                                      ('udpin:14540', 'HOST:PORT'),
                                      ('udpout:127.0.0.1:70000', '1..65535'),
                                      ('udpout:127.0.0.1:port', 'HOST:PORT')])
def test_bad_urls_name_the_parameter_and_the_url(url, why):
    with pytest.raises(ParamsError, match=why) as info:
        MavlinkLink(url, system_id=1, component_id=1, on_message=print, source='vehicle.yaml',
                    url_key='mavlink.url')
    assert info.value.source == 'vehicle.yaml' and info.value.key == 'mavlink.url'
    assert repr(url) in str(info.value)


def test_signing_key_raw_or_hex_else_refused_with_the_file_named(tmp_path):
    key = bytes(range(32))
    assert load_signing_key(_key_file(tmp_path, 'raw.bin', key)) == key
    assert load_signing_key(_key_file(tmp_path, 'hex.txt', key.hex().encode() + b'\n')) == key
    short = _key_file(tmp_path, 'short.bin', key[:31])
    with pytest.raises(ParamsError, match='32 raw bytes or 64 hexadecimal') as info:
        load_signing_key(short, source='node /fts/plant parameters',
                         key='mavlink.signing_key_file')
    assert info.value.key == 'mavlink.signing_key_file' and 'short.bin' in str(info.value)
    with pytest.raises(ParamsError, match='cannot read'):
        load_signing_key(tmp_path / 'missing.bin')


def test_constructor_opens_nothing_open_binds_close_releases(tmp_path):
    port = _free_port()
    fds, threads = _open_fds(), threading.active_count()
    link = MavlinkLink(f'udpin:127.0.0.1:{port}', system_id=1, component_id=1,
                       on_message=_Inbox(), signing_key_file=tmp_path / 'not_read_yet.bin')
    assert (_open_fds(), threading.active_count()) == (fds, threads) and not link.is_open
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', port))  # the port is still free
    with pytest.raises(RuntimeError, match='not open'):
        link.send(_heartbeat)
    with pytest.raises(ParamsError, match='not_read_yet.bin'):  # open() reads the key file
        link.open()
    assert not link.is_open and threading.active_count() == threads

    link = MavlinkLink(f'udpin:127.0.0.1:{port}', system_id=1, component_id=1,
                       on_message=_Inbox())
    with link:
        assert link.is_open and threading.active_count() == threads + 1
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            with pytest.raises(OSError) as info:
                s.bind(('127.0.0.1', port))
            assert info.value.errno == errno.EADDRINUSE
        with pytest.raises(RuntimeError, match='already open'):
            link.open()
    assert not link.is_open and threading.active_count() == threads
    assert _open_fds() == fds
    link.close()  # again: nothing


def test_a_port_in_use_is_a_params_error_at_open():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        url = f'udpin:127.0.0.1:{s.getsockname()[1]}'
        link = MavlinkLink(url, system_id=1, component_id=1, on_message=_Inbox())
        with pytest.raises(ParamsError, match='cannot open') as info:
            link.open()
    assert info.value.key == 'url' and url in str(info.value)


def test_udpin_and_udpout_exchange_messages_both_ways():
    port = _free_port()
    vehicle, computer = _Inbox(), _Inbox()
    with MavlinkLink(f'udpin:127.0.0.1:{port}', system_id=1, component_id=1,
                     on_message=vehicle) as listening, \
            MavlinkLink(f'udpout:127.0.0.1:{port}', system_id=7, component_id=191,
                        on_message=computer) as sending:
        assert listening.send(_heartbeat)  # nobody heard yet: nothing goes out
        _wait_for(lambda: sending.send(_heartbeat) and vehicle.of('HEARTBEAT'), 'heartbeat in')
        got = vehicle.of('HEARTBEAT')[0]
        assert (got.get_srcSystem(), got.get_srcComponent(), got.type) == (7, 191, 18)
        # the listening side now answers whoever it heard
        listening.send(lambda m: m.statustext_send(6, b'hello'))
        _wait_for(lambda: computer.of('STATUSTEXT'), 'reply out')
        assert computer.of('STATUSTEXT')[0].text == 'hello'
        assert 0 <= sending.time_boot_ms() < 1000 * DEADLINE_S


def test_answering_while_new_peers_arrive():
    """A udpin link sends to every peer heard; peers heard meanwhile must not break a send."""
    port = _free_port()
    inbox, failures = _Inbox(), []
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(200)]
    with MavlinkLink(f'udpin:127.0.0.1:{port}', system_id=1, component_id=1,
                     on_message=inbox) as listening, \
            MavlinkLink(f'udpout:127.0.0.1:{port}', system_id=2, component_id=1,
                        on_message=_Inbox()) as first:
        _wait_for(lambda: first.send(_heartbeat) and inbox.of('HEARTBEAT'), 'first peer')
        datagram = inbox.of('HEARTBEAT')[0].get_msgbuf()
        stop = threading.Event()

        def answer():
            while not stop.is_set():
                try:
                    listening.send(_heartbeat)
                except Exception as exc:  # noqa: BLE001 -- what the test looks for
                    failures.append(exc)
        thread = threading.Thread(target=answer)
        thread.start()
        try:
            for k in range(0, len(peers), 20):  # each from its own port: a new peer
                for peer in peers[k:k + 20]:
                    peer.sendto(datagram, ('127.0.0.1', port))
                _wait_for(lambda: len(inbox.of('HEARTBEAT')) >= 1 + k + 20, 'the peers heard')
        finally:
            stop.set()
            thread.join()
            for peer in peers:
                peer.close()
    assert failures == []


def test_a_handler_that_raises_is_reported_and_the_thread_goes_on():
    port = _free_port()
    seen, errors = [], []

    def handler(msg):
        seen.append(msg)
        if len(seen) == 1:
            raise KeyError('first')

    with MavlinkLink(f'udpin:127.0.0.1:{port}', system_id=1, component_id=1,
                     on_message=handler, on_error=errors.append), \
            MavlinkLink(f'udpout:127.0.0.1:{port}', system_id=2, component_id=1,
                        on_message=_Inbox()) as sending:
        _wait_for(lambda: sending.send(_heartbeat) and len(seen) >= 2, 'two heartbeats')
    assert isinstance(errors[0], KeyError) and len(errors) == 1


@pytest.mark.parametrize('accept_unsigned', [False, True])
def test_signing_refuses_unsigned_and_wrong_keys_unless_told(tmp_path, accept_unsigned):
    key, other = bytes(range(32)), bytes(range(1, 33))
    port = _free_port()
    inbox = _Inbox()
    with MavlinkLink(f'udpin:127.0.0.1:{port}', system_id=1, component_id=1, on_message=inbox,
                     signing_key_file=_key_file(tmp_path, 'key.bin', key),
                     accept_unsigned=accept_unsigned) as vehicle:
        def heard(sysid):
            return any(m.get_srcSystem() == sysid for m in inbox.of('HEARTBEAT'))

        def counter(name):
            return vehicle.signing_counters()[name]

        # each sender sends until the vehicle has taken or refused its heartbeat
        for sysid, k, done in ((2, None, lambda: heard(2) or counter('rejected_unsigned')),
                               (3, other, lambda: counter('bad_signatures')),
                               (4, key, lambda: heard(4))):
            key_file = None if k is None else _key_file(tmp_path, f'{sysid}.bin', k)
            with MavlinkLink(f'udpout:127.0.0.1:{port}', system_id=sysid, component_id=191,
                             on_message=_Inbox(), signing_key_file=key_file) as sender:
                _wait_for(lambda: sender.send(_heartbeat) and done(), f'sender {sysid}')
        counts = vehicle.signing_counters()
    taken = {m.get_srcSystem() for m in inbox.of('HEARTBEAT')}
    assert counts['bad_signatures'] >= 1  # the wrong key
    if accept_unsigned:
        assert taken == {2, 3, 4} and counts['rejected_unsigned'] == 0
    else:
        assert taken == {4} and counts['rejected_unsigned'] >= 2  # unsigned and wrong key


# -- the emulated PX4, driven from a link as the bridge drives it -----------------------------

class _Log:
    def __init__(self):
        self.lines = []

    def info(self, message):
        self.lines.append(message)

    warning = info


def _command(link, command, *params):
    p = list(params) + [0.0] * (7 - len(params))
    link.send(lambda m: m.command_long_send(1, 1, command, 0, *p))


def _ack(inbox, command, n):
    """The n-th COMMAND_ACK (from 1) for ``command``, waited for."""
    _wait_for(lambda: len([a for a in inbox.of('COMMAND_ACK') if a.command == command]) >= n,
              f'COMMAND_ACK {n} for {command}')
    return [a for a in inbox.of('COMMAND_ACK') if a.command == command][n - 1].result


def test_emulator_arms_refuses_offboard_without_a_stream_flies_it_and_fails_safe():
    port = _free_port()
    log, inbox = _Log(), _Inbox()
    px4 = Px4Emulator(f'udpin:127.0.0.1:{port}', HOVER, system_id=1, loss_timeout_s=0.3,
                      signing_key_file=None, logger=log)
    assert not px4.link.is_open  # constructed, nothing open
    rd = rot_z(0.4) @ rot_x(0.1)
    target = encode_attitude_target_floats(tuple(rot_to_quat(rd)), (0.1, -0.2, 0.3), 12.0, HOVER,
                                           type_mask=TYPE_MASKS['attitude_thrust'],
                                           tilt_max_rad=1.0, max_rate_rad_s=4.0,
                                           max_thrust_n=40.0)

    def send_setpoint(m):
        m.set_attitude_target_send(0, 1, 1, target.type_mask, list(target.q_wxyz),
                                   *target.body_rates_frd, target.thrust)

    with px4, MavlinkLink(f'udpout:127.0.0.1:{port}', system_id=1, component_id=191,
                          on_message=inbox) as bridge:
        _command(bridge, 400, 1.0)  # arm
        assert _ack(inbox, 400, 1) == 0 and px4.armed
        _command(bridge, 176, 1.0, float(PX4_MAIN_MODE_OFFBOARD))
        assert _ack(inbox, 176, 1) == 1 and not px4.offboard  # no stream: temporarily rejected
        _wait_for(lambda: bridge.send(send_setpoint) and px4.streaming(), 'setpoint stream')
        sp = px4.setpoint()
        np.testing.assert_allclose(sp.rotation, rd, atol=1e-6)  # float32 on the wire
        assert sp.thrust_n == pytest.approx(12.0, rel=1e-6)
        assert sp.use_attitude and not sp.use_rates
        _command(bridge, 176, 1.0, float(PX4_MAIN_MODE_OFFBOARD))
        assert _ack(inbox, 176, 2) == 0 and px4.offboard and px4.flying
        px4.send_heartbeat()
        _wait_for(lambda: inbox.of('HEARTBEAT'), 'heartbeat')
        beat = inbox.of('HEARTBEAT')[-1]
        assert beat.base_mode & 128 and (beat.custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD
        # the stream stops: after the loss timeout the vehicle fails safe, reported as AUTO.LAND
        _wait_for(px4.check_loss, 'offboard-loss failsafe')
        assert not px4.streaming(window_s=px4.loss_timeout_s) and px4.flying
        px4.send_heartbeat()
        _wait_for(lambda: (inbox.of('HEARTBEAT')[-1].custom_mode >> 16) & 0xFF == 4, 'AUTO')
        assert inbox.of('HEARTBEAT')[-1].custom_mode >> 24 == 6  # LAND
        _command(bridge, 31000)
        assert _ack(inbox, 31000, 1) == 3  # unsupported
    assert not px4.link.is_open
    assert px4.counters() == {'setpoints_accepted': px4.accepted, 'setpoints_invalid': 0,
                              'rejected_unsigned': 0, 'bad_signatures': 0}
    assert any('failsafe' in line for line in log.lines)


# -- the bridge's parameters (strict; builds the configuration only, no DDS) ------------------

def _bridge_config(files, **overrides):
    from fts_aerial.core.node_params import NodeParameters
    from fts_aerial.nodes.mavlink_bridge import bridge_config
    return bridge_config(NodeParameters.from_files('/fts/mavlink_bridge', files,
                                                   overrides.items()))


def test_bridge_config_defaults_and_overrides():
    from fts_aerial.nodes.mavlink_bridge import StaleBehaviour
    vehicle = PARAMS / 'vehicle_f450.yaml'
    cfg = _bridge_config([vehicle], url='udpout:127.0.0.1:14580')
    assert cfg.url == 'udpout:127.0.0.1:14580' and cfg.component_id == 191
    assert cfg.thrust.kind is ThrustKind.HOVER and cfg.stale_behaviour is StaleBehaviour.STOP
    assert cfg.setpoint is SetpointKind.ATTITUDE_THRUST and cfg.setpoint.type_mask == 7
    f_max = 4 * 1.201e-5 * 1000.0 ** 2  # 4 c_T w_max^2 of vehicle_f450.yaml
    assert cfg.thrust_max_n == pytest.approx(0.9 * f_max)
    assert cfg.thrust.max_thrust_n == pytest.approx(f_max)
    assert cfg.tilt_max_rad == pytest.approx(math.radians(35.0))
    cfg = _bridge_config([vehicle], url='udpin:127.0.0.1:14540', stale_behaviour='hover',
                         thrust_model='quadratic', setpoint='rates_thrust',
                         accept_unsigned='false', system_id='7', tilt_max_deg='20')
    assert cfg.stale_behaviour is StaleBehaviour.HOVER and f'{cfg.stale_behaviour}' == 'hover'
    assert cfg.thrust.kind is ThrustKind.QUADRATIC and cfg.setpoint.type_mask == 128
    assert cfg.accept_unsigned is False and cfg.system_id == 7
    assert cfg.tilt_max_rad == pytest.approx(math.radians(20.0))


@pytest.mark.parametrize('overrides, key, why', [
    ({}, 'url', 'missing'),
    ({'url': 'udpout:127.0.0.1'}, 'url', 'HOST:PORT'),
    ({'stale_behaviour': 'land'}, 'stale_behaviour', 'one of stop, hover'),
    ({'thrust_model': 'linear'}, 'thrust_model', 'one of hover, quadratic'),
    ({'setpoint': 'rates'}, 'setpoint', 'attitude_thrust, rates_thrust'),
    ({'system_id': '0'}, 'system_id', 'integer in 1..255'),
    ({'accept_unsigned': 'maybe'}, 'accept_unsigned', 'true or false'),
    ({'stale_behavior': 'hover'}, 'stale_behavior', 'unknown'),
    ({'hover_throttle': '0.99'}, 'hover_throttle', '<= 0.95'),
])
def test_bridge_config_names_the_bad_key(overrides, key, why):
    overrides = {'url': 'udpout:127.0.0.1:14580', **overrides}
    if key == 'url' and why == 'missing':
        overrides.pop('url')
    with pytest.raises(ParamsError, match=why) as info:
        _bridge_config([PARAMS / 'vehicle_f450.yaml'], **overrides)
    assert info.value.key == key and 'vehicle_f450.yaml' in info.value.source


def test_bridge_config_refuses_a_vehicle_file_without_a_required_key(tmp_path):
    import yaml
    data = yaml.safe_load((PARAMS / 'vehicle_f450.yaml').read_text())
    del data['/**']['ros__parameters']['vehicle']['cable_length_m']
    bad = tmp_path / 'vehicle.yaml'
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ParamsError, match='missing') as info:
        _bridge_config([bad], url='udpout:127.0.0.1:14580')
    assert info.value.key == 'vehicle.cable_length_m' and str(bad) in str(info.value)
