"""Lockstep's ledger (core/lockstep.py) against its definition, and its two wire formats.

The graph has answered an instant T when every node waited for has taken T and, on every
channel, every taker has taken all that the plant and the nodes have sent on it. The reports
travel as diagnostic_msgs/DiagnosticStatus and the time as rosgraph_msgs/Clock: both checked
against rclpy's own serialisation.
"""

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from fts_aerial.core.lockstep import Ledger, Report
from msg_adapters import cdr, ros

EST, CTL = '/fts/estimator', '/fts/controller'
T = 1_500_000_000


def _ledger(*reports):
    ledger = Ledger((EST, CTL))
    for r in reports:
        ledger.take(r)
    return ledger


def test_not_answered_until_every_node_has_reported_and_taken_the_time():
    ledger = _ledger()
    verdict = ledger.answered(T, {}, {})
    assert not verdict.answered and len(verdict.waiting_for) == 2
    assert all('no report yet' in w for w in verdict.waiting_for)
    ledger.take(Report(EST, 1, T, -1))
    ledger.take(Report(CTL, 1, T - 10_000_000, -1))
    verdict = ledger.answered(T, {}, {})
    assert not verdict.answered and verdict.waiting_for == (
        f'{CTL}: has not taken the time 1.500 s (its last: 1.490 s)',)
    ledger.take(Report(CTL, 2, T, -1))
    assert ledger.answered(T, {}, {}).answered


def test_a_message_in_flight_holds_the_instant_until_its_taker_has_taken_it():
    """The plant sent a frame: the estimator has not taken it, then has and sent a state."""
    plant_tx = {'/mocap/quad/pose': 5}
    ledger = _ledger(Report(EST, 1, T, -1, rx={'/mocap/quad/pose': 4}),
                     Report(CTL, 1, T, -1, rx={'/fts/state/odom': 4}, tx={'/fts/cmd': 4}))
    verdict = ledger.answered(T, {'/fts/cmd': 4}, plant_tx)
    assert verdict.waiting_for == (
        f'{EST}: has taken 4 of the 5 messages sent on /mocap/quad/pose',)
    # the estimator took it and sent the fifth state: now the controller is behind
    ledger.take(Report(EST, 2, T, -1, rx={'/mocap/quad/pose': 5},
                       tx={'/fts/state/odom': 5}))
    verdict = ledger.answered(T, {'/fts/cmd': 4}, plant_tx)
    assert verdict.waiting_for == (
        f'{CTL}: has taken 4 of the 5 messages sent on /fts/state/odom',)
    # the controller answered with its command; the plant has not taken it yet
    ledger.take(Report(CTL, 2, T, -1, rx={'/fts/state/odom': 5}, tx={'/fts/cmd': 5}))
    verdict = ledger.answered(T, {'/fts/cmd': 4}, plant_tx)
    assert verdict.waiting_for == ('the plant: has taken 4 of the 5 messages sent on /fts/cmd',)
    assert ledger.answered(T, {'/fts/cmd': 5}, plant_tx).answered


def test_several_senders_on_one_channel_add_up():
    rec = '/fts/recorder'
    ledger = Ledger((EST, CTL, rec))
    for r in (Report(EST, 1, T, -1, tx={'/diagnostics': 3}),
              Report(CTL, 1, T, -1, tx={'/diagnostics': 2}),
              Report(rec, 1, T, -1, rx={'/diagnostics': 4})):
        ledger.take(r)
    verdict = ledger.answered(T, {}, {'/diagnostics': 1})
    assert verdict.waiting_for == (f'{rec}: has taken 4 of the 6 messages sent on /diagnostics',)
    ledger.take(Report(rec, 2, T, -1, rx={'/diagnostics': 6}))
    assert ledger.answered(T, {}, {'/diagnostics': 1}).answered


def test_a_channel_without_a_sender_in_the_graph_does_not_hold_the_flight():
    """An operator's goal comes from outside: nothing in the ledger sent it."""
    ledger = _ledger(Report(EST, 1, T, -1), Report(CTL, 1, T, -1, rx={'/fts/goal': 1}))
    assert ledger.answered(T, {}, {}).answered


def test_an_older_report_is_not_taken_and_an_observer_never_holds_the_flight():
    ledger = _ledger(Report(EST, 5, T, -1), Report(CTL, 1, T, -1))
    assert not ledger.take(Report(EST, 4, T - 1, -1))
    assert not ledger.take(Report(EST, 5, T - 1, -1))
    assert ledger.reports[EST].clock_ns == T
    assert ledger.take(Report('/fts/viz', 1, 0, -1, rx={'/fts/state/odom': 0}))
    assert ledger.observer_clock_ns('/fts/viz') == 0 and ledger.observer_clock_ns('/x') is None
    assert ledger.answered(T, {}, {'/fts/state/odom': 0}).answered


def test_the_next_timer_is_the_earliest_after_the_instant():
    ledger = _ledger(Report(EST, 1, T, T + 7), Report(CTL, 1, T, T + 3))
    assert ledger.next_timer_ns(T) == T + 3
    assert ledger.next_timer_ns(T + 3) == T + 7
    assert ledger.next_timer_ns(T + 7) is None
    assert _ledger(Report(EST, 1, T, -1)).next_timer_ns(0) is None


def test_a_report_round_trips_through_rclpys_diagnostic_status():
    from diagnostic_msgs.msg import DiagnosticStatus
    report = Report('/fts/mavlink_bridge', 42, T, T + 10_000_000,
                    rx={'/fts/cmd': 17, 'mavlink:1/1': 900}, tx={'mavlink:own': 33})
    data = cdr.lockstep_report_cdr(report)
    msg = deserialize_message(data, DiagnosticStatus)
    assert msg.name == '/fts/mavlink_bridge' and msg.message == 'lockstep'
    assert {kv.key: kv.value for kv in msg.values}['rx:mavlink:1/1'] == '900'
    assert cdr.lockstep_report_from_cdr(serialize_message(msg)) == report
    assert cdr.lockstep_report_from_cdr(data) == report


def test_a_payload_that_is_no_report_is_refused_with_a_reason():
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    msg = DiagnosticStatus(name='/fts/x', values=[KeyValue(key='seq', value='1')])
    with pytest.raises(ros.AdapterError, match='lacks clock_ns, next_timer_ns'):
        cdr.lockstep_report_from_cdr(serialize_message(msg))
    msg.values += [KeyValue(key='clock_ns', value='soon'),
                   KeyValue(key='next_timer_ns', value='-1')]
    with pytest.raises(ros.AdapterError, match='is no integer'):
        cdr.lockstep_report_from_cdr(serialize_message(msg))
    with pytest.raises(ros.AdapterError):
        cdr.lockstep_report_from_cdr(b'\x00\x00\x00')


@pytest.mark.parametrize('t_ns', [0, 1, T, 2 ** 31 * 10 ** 9 - 1])
def test_the_clock_round_trips_through_rclpy(t_ns):
    from rosgraph_msgs.msg import Clock
    msg = deserialize_message(cdr.clock_cdr(t_ns), Clock)
    assert ros.time_to_ns(msg.clock) == t_ns
    assert cdr.clock_cdr(t_ns) == serialize_message(msg)
    assert cdr.clock_from_cdr(serialize_message(msg)) == t_ns


def test_counts_start_at_the_baseline_and_the_rest_waits_only_for_the_time():
    """A status report sent before the recorder had found its sender never arrives."""
    rec = '/fts/recorder'
    ledger = Ledger((EST, rec))
    ledger.take(Report(EST, 1, T, -1, tx={'/diagnostics': 1}))
    ledger.take(Report(rec, 1, T, -1, rx={}))
    assert ledger.answered(T, {}, {'/diagnostics': 1}).answered  # no rx yet: not a taker
    ledger.take(Report(rec, 2, T, -1, rx={'/diagnostics': 1}))
    assert not ledger.answered(T, {}, {'/diagnostics': 1}).answered  # one of two
    assert ledger.answered(T, {}, {'/diagnostics': 1}, channels=False).answered
    ledger.baseline({}, {'/diagnostics': 1})
    assert ledger.answered(T, {}, {'/diagnostics': 1}).answered
    ledger.take(Report(EST, 2, T + 1, -1, tx={'/diagnostics': 2}))
    ledger.take(Report(rec, 3, T + 1, -1, rx={'/diagnostics': 1}))
    verdict = ledger.answered(T + 1, {}, {'/diagnostics': 1})
    assert verdict.waiting_for == (f'{rec}: has taken 0 of the 1 messages sent on /diagnostics '
                                   'since the flight began',)
    ledger.take(Report(rec, 4, T + 1, -1, rx={'/diagnostics': 2}))
    assert ledger.answered(T + 1, {}, {'/diagnostics': 1}).answered
