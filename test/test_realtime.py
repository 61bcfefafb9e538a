"""Real-time scheduling from FTS_RT_PRIORITY, stage traces, and the diagnostics window stats."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fts_aerial.nodes.diagnostics import WindowStats
from fts_aerial.nodes.trace import StageTrace, load_trace

PROBE = ('from fts_aerial import realtime; import json; '
         'print(json.dumps([realtime.apply_priority_from_env(), realtime.scheduling()]))')


# runs a command without the capability SCHED_FIFO needs, as an unprivileged user would
NO_SYS_NICE = ['setpriv', '--bounding-set=-sys_nice', '--inh-caps=-sys_nice']


def _in_child(value: str | None, prefix: list[str] | None = None) -> tuple[str | None, str]:
    """apply_priority_from_env() in a child process (never in the test process itself)."""
    env = dict(os.environ)
    env.pop('FTS_RT_PRIORITY', None)
    if value is not None:
        env['FTS_RT_PRIORITY'] = value
    out = subprocess.run([*(prefix or []), sys.executable, '-c', PROBE], env=env,
                         capture_output=True, text=True, timeout=30, check=True).stdout
    message, policy = json.loads(out)
    return message, policy


def _fifo_allowed() -> bool:
    try:
        pid = os.fork()
    except OSError:
        return False
    if pid == 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os._exit(0)
        except OSError:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


@pytest.mark.parametrize('value', [None, '', '0'])
def test_unset_means_normal_scheduling(value):
    assert _in_child(value) == (None, 'SCHED_OTHER')


@pytest.mark.parametrize('value,why', [('fast', 'not an integer'), ('99', 'outside 1..98'),
                                       ('-3', 'outside 1..98')])
def test_bad_priority_is_reported_not_raised(value, why):
    message, policy = _in_child(value)
    assert why in message and policy == 'SCHED_OTHER'


def test_priority_applied_or_refusal_explained():
    message, policy = _in_child('20')
    if _fifo_allowed():
        assert policy == 'SCHED_FIFO 20'
        assert message == 'real-time scheduling: SCHED_FIFO priority 20'
    else:
        assert policy == 'SCHED_OTHER' and 'refused' in message


@pytest.mark.skipif(not shutil.which('setpriv') or not _fifo_allowed(),
                    reason='needs setpriv and the right to SCHED_FIFO to take it away')
def test_refused_without_the_capability():
    message, policy = _in_child('20', NO_SYS_NICE)
    assert policy == 'SCHED_OTHER'
    assert message.startswith('SCHED_FIFO 20 refused') and 'CAP_SYS_NICE' in message


@pytest.mark.live
@pytest.mark.skipif(not shutil.which('setpriv') or not _fifo_allowed(),
                    reason='needs setpriv and the right to SCHED_FIFO to take it away')
def test_bringup_flies_on_when_real_time_is_refused(tmp_path):
    """Without CAP_SYS_NICE the nodes run under the normal scheduler, bringup says so, the
    flight goes on."""
    from live_helpers import ROOT, fresh_domain, live_env
    out = subprocess.run([*NO_SYS_NICE, sys.executable, '-m', 'fts_aerial.bringup',
                          '--scenario', 'hover_blade_damage', '--duration', '4', '--quiet',
                          '--record', str(tmp_path)], env=live_env(fresh_domain()), cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'real-time refused for plant, estimator, controller' in out.stdout, out.stdout
    assert 'SCHED_FIFO 50 refused' in (tmp_path / 'logs' / 'controller.log').read_text()
    record = json.loads((tmp_path / 'metrics.json').read_text())
    # flown and recorded: the flight starts with the first command, once discovery has
    # matched the nodes, which a loaded machine slows (1.7 s of the 4 recorded once)
    assert record['duration_s'] > 1.0


def test_stage_trace_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv('FTS_TRACE_DIR', str(tmp_path))
    trace = StageTrace('estimator')
    for k in range(5):
        trace.mark('quad_rx', 1_000 + k)
        trace.mark('state_published', 1_000 + k)
    trace.mark('quad_rx', 1_000)  # a second mark of a stamp: the first one counts
    trace.close()
    trace.close()  # once only
    got = load_trace(tmp_path / 'estimator.npz')
    assert sorted(got) == ['quad_rx', 'state_published']
    assert sorted(got['quad_rx']) == [1_000 + k for k in range(5)]
    for stamp, wall in got['quad_rx'].items():
        assert got['state_published'][stamp] >= wall  # marked in this order


def test_stage_trace_is_off_without_the_variable(tmp_path, monkeypatch):
    monkeypatch.delenv('FTS_TRACE_DIR', raising=False)
    monkeypatch.chdir(tmp_path)
    trace = StageTrace('controller')
    trace.mark('cmd_published', 1)
    trace.close()
    assert not trace.enabled and list(tmp_path.iterdir()) == []


def test_stage_trace_limit(tmp_path, monkeypatch):
    monkeypatch.setenv('FTS_TRACE_DIR', str(tmp_path))
    trace = StageTrace('plant', limit=10)
    for k in range(100):
        trace.mark('frame_released', k)
    trace.close()
    assert len(load_trace(tmp_path / 'plant.npz')['frame_released']) == 10


def test_window_stats_percentiles_and_reset():
    stats = WindowStats()
    for v in np.random.default_rng(1).permutation(np.arange(1.0, 101.0)):
        stats.add(float(v))
    s = stats.summary('latency_ms')
    # nearest-rank on 1..100: p50 at index 50 (rounded), p99 at index 98
    assert s == {'latency_ms_p50': 51.0, 'latency_ms_p99': 99.0, 'latency_ms_max': 100.0}
    empty = stats.summary('latency_ms')
    assert all(np.isnan(v) for v in empty.values())
