"""The test session's stall evidence, and the one retry it may give a failure.

Every live test's worst host stall is measured, and a failure may be retried once when that
evidence shows a stall longer than its behaviour tolerates.

Registered by conftest.py. For a test marked ``live`` it starts the monitors of
:mod:`stall_monitor` (once), and after the test:

- puts the worst lateness of each monitor over the test's setup, call and teardown into its
  report (``user_properties`` ``worst_stall_normal_s`` / ``worst_stall_fifo_s``, and a
  ``stall monitor`` section shown with a failure);
- for a failure, holds that stall against the test's ``stall_tolerance(seconds, why=...,
  monitor='normal'|'fifo')`` marker: the longest stall the behaviour under test tolerates, and
  which processes' stalls count (``fifo``: only the real-time control path's). A failure with a
  longer stall is retried once and the retry is printed in the summary; a failure without that
  evidence (a stall within the tolerance, or a test that declares none) is the product's and is
  never retried.

The summary lists every live test's worst stalls, the worst first, with the CPU time it and the
processes it started (once reaped) took: on a loaded machine CPU, not the clock, bounds the
suite.
"""

from __future__ import annotations

import resource
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from _pytest.runner import runtestprotocol

from stall_monitor import Stall, StallMonitors


@dataclass
class Attempt:
    """One run of a test: its reports and the monitors' worst stalls over it."""

    reports: list[Any]
    stalls: dict[str, Stall]
    t0_s: float
    cpu_s: float  # CPU time of the test and of the processes it started and reaped [s]

    @property
    def failed(self) -> bool:
        return any(r.failed for r in self.reports)

    def first_failure(self) -> str:
        for r in self.reports:
            if r.failed:
                crash = getattr(r.longrepr, 'reprcrash', None)
                text = crash.message if crash is not None else str(r.longrepr)
                lines = text.strip().splitlines()
                return f'{r.when}: {lines[0] if lines else "failed"}'
        return ''


@dataclass
class Evidence:
    """What a failure's stall says: retry (a longer stall than tolerated) or not, and why."""

    retry: bool
    text: str


@dataclass
class StallPlugin:
    """The pytest plugin (conftest.py registers one per session)."""

    monitors: StallMonitors | None = None
    live: dict[str, tuple[str, dict[str, Stall], float]] = field(default_factory=dict)
    retries: list[str] = field(default_factory=list)

    # the monitors -----------------------------------------------------------------------------
    def _started(self) -> StallMonitors:
        if self.monitors is None:
            folder = Path(tempfile.mkdtemp(prefix='fts_stalls_'))
            self.monitors = StallMonitors(folder).start()
        return self.monitors

    def pytest_unconfigure(self, config: Any) -> None:
        if self.monitors is not None:
            self.monitors.stop()

    def _stalls(self, t0_ns: int, t1_ns: int) -> dict[str, Stall]:
        mon = self._started()
        return {kind: mon.worst(kind, t0_ns, t1_ns) for kind in mon.kinds}

    # one live test ----------------------------------------------------------------------------
    def _attempt(self, item: Any, nextitem: Any) -> Attempt:
        t0 = time.monotonic_ns()
        cpu0 = _cpu_s()
        reports = runtestprotocol(item, nextitem=nextitem, log=False)
        cpu = _cpu_s() - cpu0
        stalls = self._stalls(t0, time.monotonic_ns())
        text = self._describe(stalls, t0)
        for r in reports:
            for kind, stall in stalls.items():
                r.user_properties.append((f'worst_stall_{kind}_s', round(stall.worst_s, 4)))
            r.user_properties.append(('cpu_s', round(cpu, 2)))
            r.sections.append(('stall monitor', text))
        return Attempt(reports, stalls, t0 * 1e-9, cpu)

    def _describe(self, stalls: dict[str, Stall], t0_ns: int) -> str:
        mon = self._started()
        parts = []
        for kind, stall in stalls.items():
            at = '' if stall.at_s is None else \
                f' at +{max(0.0, stall.at_s - t0_ns * 1e-9):.1f} s'
            dead = '' if mon.alive(kind) else ' (the monitor has died: no evidence)'
            parts.append(f'{kind} {1e3 * stall.worst_s:.0f} ms{at}{dead}')
        for kind, why in mon.refused.items():
            parts.append(f'{kind}: not running ({why})')
        return 'worst wake-up lateness over the test: ' + ', '.join(parts)

    def _evidence(self, item: Any, attempt: Attempt) -> Evidence:
        marker = item.get_closest_marker('stall_tolerance')
        if marker is None:
            return Evidence(False, 'the test declares no stall tolerance: its failure is the '
                            "product's, not retried")
        seconds = float(marker.args[0])
        why = marker.kwargs.get('why', '')
        kind = marker.kwargs.get('monitor', 'normal')
        if kind not in attempt.stalls:  # fifo refused: the nodes run normal too
            kind = 'normal'
        stall = attempt.stalls.get(kind)
        if stall is None or not self._started().alive(kind):
            return Evidence(False, f'no {kind} stall monitor: no evidence, not retried')
        if stall.worst_s > seconds:
            return Evidence(True, f'{kind} stall {1e3 * stall.worst_s:.0f} ms longer than the '
                            f'{1e3 * seconds:.0f} ms the behaviour tolerates ({why})')
        return Evidence(False, f'{kind} stall {1e3 * stall.worst_s:.0f} ms within the '
                        f'{1e3 * seconds:.0f} ms the behaviour tolerates ({why}): the '
                        "failure is the product's, not retried")

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_protocol(self, item: Any, nextitem: Any) -> bool | None:
        if item.get_closest_marker('live') is None:
            return None
        ihook = item.ihook
        ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
        attempt = self._attempt(item, nextitem)
        if attempt.failed:
            evidence = self._evidence(item, attempt)
            for r in attempt.reports:
                r.sections.append(('stall evidence', evidence.text))
            if evidence.retry:
                first = attempt.first_failure()
                for r in attempt.reports:
                    if r.failed:
                        r.outcome = 'rerun'
                    ihook.pytest_runtest_logreport(report=r)
                _forget_failed_fixtures(item)
                item._initrequest()
                attempt = self._attempt(item, nextitem)
                outcome = 'failed again' if attempt.failed else 'passed'
                self.retries.append(f'{item.nodeid}: retried once, {evidence.text}; first '
                                    f'attempt {first}; the retry {outcome}')
        for r in attempt.reports:
            ihook.pytest_runtest_logreport(report=r)
        outcome = 'failed' if attempt.failed else 'passed'
        self.live[item.nodeid] = (outcome, attempt.stalls, attempt.cpu_s)
        ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
        return True

    def pytest_report_teststatus(self, report: Any) -> tuple[str, str, Any] | None:
        if report.outcome == 'rerun':
            return 'rerun', 'R', ('RERUN', {'yellow': True})
        return None

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        if not self.live:
            return
        tr = terminalreporter
        tr.section('host stalls (live tests, worst wake-up lateness; CPU of the test and its '
                   'processes)')
        mon = self._started()
        for kind, why in mon.refused.items():
            tr.write_line(f'{kind} monitor not running: {why}')
        rows = sorted(self.live.items(), key=lambda kv: -max(
            (s.worst_s for s in kv[1][1].values()), default=0.0))
        for nodeid, (outcome, stalls, cpu) in rows:
            figures = '  '.join(f'{kind} {1e3 * s.worst_s:6.0f} ms' for kind, s in
                                stalls.items())
            tr.write_line(f'{figures}  cpu {cpu:6.1f} s  {outcome:6}  {nodeid}')
        total = sum(cpu for _, _, cpu in self.live.values())
        tr.write_line(f'CPU of the live tests and their processes: {total:.0f} s')
        if self.retries:
            tr.section('retried after a host stall')
            for line in self.retries:
                tr.write_line(line)
        else:
            tr.write_line('no test was retried')


def _cpu_s() -> float:
    """User and system time of this process and of its reaped children [s]."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _forget_failed_fixtures(item: Any) -> None:
    """Let a fixture whose setup failed run again (pytest keeps its exception otherwise)."""
    info = getattr(item, '_fixtureinfo', None)
    for defs in getattr(info, 'name2fixturedefs', {}).values():
        for fixturedef in defs:
            cached = fixturedef.cached_result
            if cached is not None and cached[2] is not None:
                fixturedef.cached_result = None
                getattr(fixturedef, '_finalizers', []).clear()
