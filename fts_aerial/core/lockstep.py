"""Lockstep simulated time: when every node of the graph has answered an instant.

A simulated flight in lockstep is driven by its plant, which owns the simulated clock: at an
instant ``T`` (int ns of the ROS clock) it publishes ``/clock`` = T, waits until every node of
the control path has taken that time (and fired the timers due by it), publishes what the world
gives at T (mocap frames, IMU reports, the emulated PX4's messages), and waits again until the
graph has answered: every message sent because of them has been taken and everything it caused
has been sent and taken too. Then the commands of the instant are in, and the plant moves the
world on. So the flight is a function of its scenario and seed, whatever the machine does (the
convention of PX4 SITL's and Gazebo's lockstep; ROS 2 nodes follow ``/clock`` with
``use_sim_time``).

The nodes say where they stand in reports (the ``/fts/lockstep`` topic, :class:`Report`): each
node, whenever its executor has nothing left to do, reports the last simulated time it took,
when its next timer is due, and how many messages it has taken (``rx``) and sent (``tx``) on
each channel (a topic's name, a service's ``srv:`` name, a MAVLink peer's ``mavlink:SYS/COMP``).
A message is counted as taken only once its callback has returned, and as sent the moment it is
published, so every report is a consistent cut of the node's work.

:class:`Ledger` holds the latest report of each node and the plant's own counts, and decides
(:meth:`Ledger.answered`): the graph has answered instant T when every node expected has
reported a time >= T and, on every channel, every node that takes it has taken at least what
all the nodes (the plant included) have sent on it. By induction from the plant, whose counts
are exact: a node that has taken everything sent to it has sent, in that same report,
everything it will send because of it. Channels fed from outside the graph (an operator's goal,
a test's injected samples) have no sender in the ledger and do not hold the flight up. The
counts start as the flight does (:meth:`Ledger.baseline`): before it, while discovery settles,
a message can be sent before its taker has found the sender and never arrive, so the vehicle
at rest waits only for every node to take its time.

Pure logic, no ROS: the plant node feeds it; ``test/test_lockstep.py`` holds it to its
definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

__all__ = ['Report', 'Ledger', 'Verdict', 'RX', 'TX']

#: the prefixes of a report's counters: taken, sent
RX, TX = 'rx:', 'tx:'


@dataclass(frozen=True)
class Report:
    """One node's word on where it stands.

    ``node``: its fully qualified name; ``seq``: its reports so far (increasing); ``clock_ns``:
    the last simulated time it took [ns of the ROS clock] (-1: none yet); ``next_timer_ns``:
    when its next timer is due (-1: none); ``rx`` and ``tx``: messages taken and sent per
    channel, since the node started.
    """

    node: str
    seq: int
    clock_ns: int
    next_timer_ns: int
    rx: Mapping[str, int] = field(default_factory=dict)
    tx: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    """Whether the graph has answered an instant, and if not, who it waits for (one line each)."""

    answered: bool
    waiting_for: tuple[str, ...] = ()


class Ledger:
    """The latest reports of the nodes the plant waits for, against its own counts.

    ``nodes``: the fully qualified names of the nodes in lockstep (estimator, controller, the
    MAVLink bridge); a report of any other node is kept apart (an observer: the recorder's
    progress) and never holds the flight up.
    """

    def __init__(self, nodes: Sequence[str]) -> None:
        self.nodes = tuple(nodes)
        self.reports: dict[str, Report] = {}
        self.observers: dict[str, Report] = {}
        self._base_sent: dict[str, int] = {}
        self._base_rx: dict[str, Mapping[str, int]] = {}

    def _sent(self, own_tx: Mapping[str, int]) -> dict[str, int]:
        sent: dict[str, int] = dict(own_tx)
        for r in self.reports.values():
            for channel, n in r.tx.items():
                sent[channel] = sent.get(channel, 0) + n
        return sent

    def _takers(self, own_rx: Mapping[str, int]) -> list[tuple[str, Mapping[str, int]]]:
        return [('the plant', own_rx)] + [(name, r.rx) for name, r in self.reports.items()]

    def baseline(self, own_rx: Mapping[str, int], own_tx: Mapping[str, int]) -> None:
        """Count from here: what was sent and taken so far is left out of :meth:`answered`.

        The plant calls it as the flight starts, once discovery has settled: a message a node
        sent before its takers had found it (a status report at start-up) never arrives, and
        must not hold the flight for ever.
        """
        self._base_sent = self._sent(own_tx)
        self._base_rx = {name: dict(rx) for name, rx in self._takers(own_rx)}

    def take(self, report: Report) -> bool:
        """Keep ``report`` if it is newer than the one held; whether it was kept."""
        into = self.reports if report.node in self.nodes else self.observers
        held = into.get(report.node)
        if held is not None and report.seq <= held.seq:
            return False
        into[report.node] = report
        return True

    def answered(self, t_ns: int, own_rx: Mapping[str, int], own_tx: Mapping[str, int],
                 channels: bool = True) -> Verdict:
        """Whether the graph has answered the instant ``t_ns`` (see the module docstring).

        ``own_rx``, ``own_tx``: the plant's own counts (exact), since :meth:`baseline` as the
        nodes' are. ``channels`` False: only whether every node has taken the time (the
        vehicle at rest before its flight, while discovery may still be settling).
        """
        waiting: list[str] = []
        for name in self.nodes:
            r = self.reports.get(name)
            if r is None:
                waiting.append(f'{name}: no report yet')
            elif r.clock_ns < t_ns:
                waiting.append(f'{name}: has not taken the time {t_ns * 1e-9:.3f} s (its last: '
                               f'{r.clock_ns * 1e-9:.3f} s)')
        if not channels:
            return Verdict(not waiting, tuple(waiting))
        sent = self._sent(own_tx)
        for name, rx in self._takers(own_rx):
            base = self._base_rx.get(name, {})
            for channel, n in rx.items():
                out = sent.get(channel)
                if out is None:
                    continue
                taken = n - base.get(channel, 0)
                due = out - self._base_sent.get(channel, 0)
                if taken < due:
                    waiting.append(f'{name}: has taken {taken} of the {due} messages sent on '
                                   f'{channel}' + (' since the flight began' if self._base_sent
                                                   else ''))
        return Verdict(not waiting, tuple(waiting))

    def next_timer_ns(self, after_ns: int) -> int | None:
        """The earliest timer of a node in lockstep due after ``after_ns`` [ns], if any."""
        due = [r.next_timer_ns for r in self.reports.values() if r.next_timer_ns > after_ns]
        return min(due) if due else None

    def observer_clock_ns(self, node: str) -> int | None:
        """The last simulated time an observer (not waited for) reported, if it did."""
        r = self.observers.get(node)
        return None if r is None else r.clock_ns
