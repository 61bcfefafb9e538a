"""A node's side of lockstep simulated time (:mod:`fts_aerial.core.lockstep`): its reports.

A node that runs with ``use_sim_time`` takes its time from ``/clock``, which the simulated
plant publishes instant by instant; the plant moves on only once every node of the control path
has answered. :class:`LockstepReporter` is how a node answers: it counts every message the
node's publishers send (each publisher's ``publish`` is counted from the start) and every
message its executor has handed to a callback that has returned (:meth:`received`), and
publishes a :class:`~fts_aerial.core.lockstep.Report` on ``/fts/lockstep`` whenever the
node's executor finds nothing more to do (:class:`~fts_aerial.nodes.executor.LeanExecutor`
calls :meth:`report`), and whenever another thread of the node (the MAVLink bridge's receive
thread) has finished a message (that one only when something changed since the last).

Channels besides topics (a MAVLink link's peers) come in through :meth:`add_counters`.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

from rclpy.node import Node

from fts_aerial.core.lockstep import Report
from fts_aerial.nodes.qos import topic_qos
from msg_adapters import cdr

__all__ = ['LockstepReporter', 'PublishCounts', 'LOCKSTEP_TOPIC', 'sim_time']

LOCKSTEP_TOPIC = '/fts/lockstep'
#: topics whose messages are not the graph's work (time itself, the reports, ROS's own)
_UNCOUNTED = frozenset({'/clock', LOCKSTEP_TOPIC, '/rosout', '/parameter_events'})


def sim_time(node: Node) -> bool:
    """Whether ``node`` runs on simulated time (``use_sim_time`` true)."""
    return bool(node.has_parameter('use_sim_time') and
                node.get_parameter('use_sim_time').value)


class PublishCounts:
    """How many messages a node's publishers have sent, per topic (each ``publish`` counted).

    :meth:`count` wraps the publishers made so far (and not yet counted); a message counts the
    moment it has been handed to the middleware.
    """

    def __init__(self, node: Node, lock: threading.Lock | None = None) -> None:
        self.node = node
        self.lock = lock if lock is not None else threading.Lock()
        self.tx: dict[str, int] = {}
        self._counted: set[int] = set()

    def skip(self, pub: Any) -> None:
        """Never count ``pub`` (a node's own lockstep reports)."""
        self._counted.add(id(pub))

    def count(self) -> None:
        """Count every message the node's publishers (not yet counted) send from now on."""
        for pub in list(self.node.publishers):
            if id(pub) in self._counted or pub.topic_name in _UNCOUNTED:
                continue
            self._counted.add(id(pub))
            self._wrap(pub)

    def _wrap(self, pub: Any) -> None:
        publish, topic = pub.publish, pub.topic_name

        def counted_publish(msg: Any) -> None:
            publish(msg)
            with self.lock:
                self.tx[topic] = self.tx.get(topic, 0) + 1
        pub.publish = counted_publish  # this publisher's, for the node's whole life


class LockstepReporter:
    """Counts what a node takes and sends, and reports it when the node is idle.

    Construct it once the node has made its publishers (the ones made later are not
    counted: :meth:`count_publishers` again counts the new ones).
    """

    def __init__(self, node: Node) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus
        self.node = node
        self.name = node.get_fully_qualified_name()
        self._lock = threading.Lock()
        self._rx: dict[str, int] = {}
        self._sent = PublishCounts(node, self._lock)
        self._extra: list[Callable[[], tuple[dict[str, int], dict[str, int]]]] = []
        self._seq = 0
        self._last: tuple[Any, ...] | None = None
        self._pub = node.create_publisher(DiagnosticStatus, LOCKSTEP_TOPIC,
                                          topic_qos(LOCKSTEP_TOPIC))
        self._sent.skip(self._pub)
        self.count_publishers()

    def count_publishers(self) -> None:
        """Count every message the node's publishers (not yet counted) send from now on."""
        self._sent.count()

    def add_counters(self, counters: Callable[[], tuple[dict[str, int], dict[str, int]]]
                     ) -> None:
        """More channels: ``counters()`` gives (taken, sent) per channel (e.g. a MAVLink link)."""
        self._extra.append(counters)

    def received(self, topic: str) -> None:
        """One message of ``topic`` has been through its callback."""
        if topic in _UNCOUNTED:
            return
        with self._lock:
            self._rx[topic] = self._rx.get(topic, 0) + 1

    def report(self, next_timer_ns: int = -1, clock_ns: int | None = None) -> None:
        """Publish where the node stands, if anything changed since the last report.

        The executor's, when it finds nothing more to do: ``next_timer_ns``, when its next
        timer is due [ns of its clock] (-1: none); ``clock_ns``: the simulated time it has
        reached (None: the node clock's now, the last ``/clock`` its executor took, every
        timer due by then fired).
        """
        if clock_ns is None:
            clock_ns = self.node.get_clock().now().nanoseconds
        self._idle = (clock_ns, next_timer_ns)
        # even unchanged: the plant sends /clock again while it waits, because a report (or
        # the time) can be lost before discovery has matched the two ends
        self._publish(clock_ns, next_timer_ns, again=True)

    def report_from_thread(self) -> None:
        """The node's other thread has finished a message: its counts.

        At the time and timer of the executor's last report (a time the executor has not
        answered yet is not claimed).
        """
        clock_ns, next_timer_ns = self._idle
        self._publish(clock_ns, next_timer_ns)

    _idle = (-1, -1)

    def _publish(self, clock_ns: int, next_timer_ns: int, again: bool = False) -> None:
        with self._lock:
            rx, tx = dict(self._rx), dict(self._sent.tx)
            for counters in self._extra:
                more_rx, more_tx = counters()
                rx.update(more_rx)
                tx.update(more_tx)
            key = (clock_ns, next_timer_ns, tuple(sorted(rx.items())),
                   tuple(sorted(tx.items())))
            if key == self._last and not again:
                return
            self._last = key
            self._seq += 1
            report = Report(self.name, self._seq, clock_ns, next_timer_ns, rx, tx)
            self._pub.publish(cdr.lockstep_report_cdr(report))
