"""The stall monitor and the evidence rule of the live tests (stall_monitor.py, stall_plugin.py).

A stall is made real: the monitor process is stopped (SIGSTOP) for a known time, so its next
wake-up is that late, and the monitor must measure it. The retry rule is held in sessions of
their own (pytester, in a subprocess): a failure is retried once only with a measured stall
longer than its test's tolerance, and every retry is printed.
"""

from __future__ import annotations

import os
import signal
import time

from stall_monitor import StallMonitors

HOLD_S = 0.3


def _stop_for(pid: int, seconds: float) -> tuple[int, int]:
    """SIGSTOP ``pid`` for ``seconds``; the monotonic window [ns] around it."""
    t0 = time.monotonic_ns()
    os.kill(pid, signal.SIGSTOP)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(pid, signal.SIGCONT)
    return t0, time.monotonic_ns()


def test_a_stopped_monitor_measures_its_stall_and_the_window_outside_it_does_not(tmp_path):
    mon = StallMonitors(tmp_path).start()
    try:
        assert 'normal' in mon.kinds and mon.alive('normal')
        pid = mon._procs['normal'].pid
        before = time.monotonic_ns()
        t0, t1 = _stop_for(pid, HOLD_S)

        def measured():
            return mon.worst('normal', t0, time.monotonic_ns() + 10**8).worst_s
        deadline = time.monotonic() + 10
        while measured() < HOLD_S - 0.02 and time.monotonic() < deadline:
            time.sleep(0.01)
        stall = mon.worst('normal', t0, time.monotonic_ns())
        # at least the time it was held (its sleep of 2 ms aside), seen where it was held
        assert stall.worst_s >= HOLD_S - 0.01, stall
        assert stall.at_s is not None and t0 * 1e-9 - 0.05 <= stall.at_s <= t1 * 1e-9 + 1.0
        # a window before the hold does not hold it
        assert mon.worst('normal', before - 10**9, before - 10**8).worst_s < HOLD_S / 2
    finally:
        mon.stop()
    assert not mon.kinds


_INNER = '''
import os, signal, time
import pytest

ATTEMPTS = []


def _stall(request, seconds):
    plugin = request.config.pluginmanager.get_plugin('fts-stall-evidence')
    pid = plugin._started()._procs['normal'].pid
    os.kill(pid, signal.SIGSTOP)
    time.sleep(seconds)
    os.kill(pid, signal.SIGCONT)
    time.sleep(0.2)  # its late wake-up recorded


@pytest.mark.live
@pytest.mark.stall_tolerance(0.1, why='a test of the rule')
def test_stalled_then_fine(request):
    ATTEMPTS.append(1)
    if len(ATTEMPTS) == 1:
        _stall(request, 0.4)
        assert False, 'the first attempt fails after the stall'


@pytest.mark.live
@pytest.mark.stall_tolerance(1.0, why='a test of the rule')
def test_fails_within_its_tolerance(request):
    _stall(request, 0.3)
    assert False, 'a product failure'


@pytest.mark.live
def test_fails_with_no_tolerance_declared(request):
    _stall(request, 0.3)
    assert False, 'a product failure too'
'''


def test_only_a_failure_with_a_longer_stall_than_tolerated_is_retried_once(pytester):
    pytester.makeini('[pytest]\nmarkers =\n    live: l\n    stall_tolerance: s\n')
    pytester.makeconftest('''
import sys
sys.path.insert(0, %r)
from stall_plugin import StallPlugin


def pytest_configure(config):
    config.pluginmanager.register(StallPlugin(), 'fts-stall-evidence')
''' % os.path.dirname(__file__))
    pytester.makepyfile(test_inner=_INNER)
    result = pytester.runpytest_subprocess('-p', 'no:cacheprovider', '-rA')
    out = result.stdout.str()
    assert result.ret == 1
    assert result.parseoutcomes() == {'passed': 1, 'failed': 2, 'rerun': 1}, out
    assert 'test_stalled_then_fine: retried once, normal stall' in out
    assert 'longer than the 100 ms the behaviour tolerates (a test of the rule)' in out
    assert 'the retry passed' in out
    assert "within the 1000 ms the behaviour tolerates (a test of the rule): the failure is " \
        "the product's, not retried" in out
    assert "the test declares no stall tolerance: its failure is the product's" in out
    assert 'host stalls (live tests, worst wake-up lateness; CPU' in out
    assert 'CPU of the live tests and their processes: ' in out
    # one retry, printed once
    assert out.count('retried once') == 1
