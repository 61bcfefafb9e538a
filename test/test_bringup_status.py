"""fts-bringup's status line reads what the nodes report on /diagnostics."""

from __future__ import annotations

import math

from fts_aerial.bringup import StatusBoard
from msg_adapters.ros import diagnostics_msg


def test_status_line_from_diagnostics():
    status = StatusBoard([1.0, 1.0, 1.0])
    status.update(diagnostics_msg(0, [
        ('/fts/estimator', 0, 'ok', {'position_m': [1.0, 1.0, 1.3],
                                     'swing_deg': [1.5, -2.0], 'swing_max_deg': [4.0, 6.5]}),
        ('/fts/controller', 0, 'flying to the goal', {'cmd_rate_hz': '100.0'})]))
    assert status.position == [1.0, 1.0, 1.3]  # no plant: the estimate
    assert status.max_swing_deg == 6.5
    line = status.line(3.0)
    assert 'error  0.300 m' in line and 'cmd 100.0 Hz' in line and '(max  6.5)' in line
    # the plant's truth wins over the estimate once flying, and gives the damage
    status.update(diagnostics_msg(0, [
        ('/fts/plant', 0, 'flying', {'sim_time_s': 4.0, 'position_m': [1.0, 1.0, 1.0],
                                     'rotor_damage': [0.3, 0.0, 0.0, 0.0]}),
        ('/fts/estimator', 0, 'ok', {'position_m': [9.0, 9.0, 9.0], 'swing_deg': [0.0, 0.0],
                                     'swing_max_deg': [1.0, 1.0]})]))
    assert status.position == [1.0, 1.0, 1.0]
    assert status.max_swing_deg == 6.5  # a maximum over the run
    assert 'damage r1 30%' in status.line(4.0)


def test_unparsable_values_are_ignored():
    status = StatusBoard([0.0, 0.0, 1.0])
    status.update(diagnostics_msg(0, [
        ('/fts/estimator', 1, 'swing lost', {'position_m': 'n/a', 'swing_deg': [math.nan] * 2,
                                             'swing_max_deg': 'x'}),
        ('/fts/controller', 0, 'x', {'cmd_rate_hz': 'fast'})]))
    assert status.position is None and status.max_swing_deg == 0.0
    assert 'error    nan m' in status.line(1.0)


def test_the_recorders_matched_publishers_are_counted_per_report():
    status = StatusBoard([0.0, 0.0, 1.0])
    status.update(diagnostics_msg(0, [
        ('/fts/recorder', 0, 'recording 2 topics',
         {'matched_publishers': '{"/fts/cmd": 1, "/sim/truth/odom": 0}'})]))
    assert status.recorder_matched == {'/fts/cmd': 1, '/sim/truth/odom': 0}
    assert status.recorder_reports == 1
    # a report that cannot be read changes nothing
    status.update(diagnostics_msg(0, [
        ('/fts/recorder', 0, 'recording 2 topics', {'matched_publishers': '{oops'})]))
    assert status.recorder_reports == 1 and status.recorder_matched['/fts/cmd'] == 1
