"""``recorder`` node: every named topic (or every topic it discovers) into one MCAP bag.

Messages are taken raw (CDR bytes, never deserialised) with log_time = receive time and
publish_time = the DDS source timestamp. On simulated time (``use_sim_time``) the receive time
is simulated too: a message's log_time is the ``/clock`` that had arrived when it arrived (the
receive timestamps of both are the machine's), so a lockstep flight's bag plays back in its own
time; the recorder then answers in lockstep as the control path does (``/fts/lockstep``: the
simulated plant moves on once the bag has every message of the contract's topics sent so far,
so a lockstep flight's bag is complete whatever the machine does). The contract topics
(docs/design.md section 4) are subscribed at start with their contract QoS, so the first
messages of a node are not missed; any
other topic is picked up by discovery, with a QoS that follows what its publishers offer (best
effort if any publisher is, transient local if all are). The bag is written in rosbag2's
layout by :class:`fts_aerial.bag.writer.BagWriter`, chunked and compressed, flushed to disk at
least once a second (so a SIGKILL loses at most the last second) and finalised on SIGINT/SIGTERM.
At the end it logs, per topic, what it received and wrote.

The subscriptions live on a second node that no executor waits on; a thread drains them all in
turn (log_time is the DDS receive timestamp, so polling adds no error). An rclpy executor would
wake and rebuild its wait set for every message, which at ~1600 messages/s cost 40% of a core.
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fts_aerial.bag.errors import BagError
from fts_aerial.bag.writer import BagWriter
from fts_aerial.nodes.clock import now_ns
from fts_aerial.nodes.diagnostics import Diagnostics
from fts_aerial.nodes.entry import opened, run
from fts_aerial.nodes.lockstep import LockstepReporter, sim_time
from fts_aerial.nodes.params import declare, refuse_unknown_parameters
from fts_aerial.nodes.qos import message_type, qos_profile
from fts_aerial.topics import TOPICS, QosSpec
from msg_adapters import cdr
from msg_adapters.ros import AdapterError

__all__ = ['RecorderNode', 'main']

_IGNORED = {'/rosout', '/parameter_events', '/fts/lockstep'}
CLOCK = '/clock'
#: the /clock samples kept to give the messages their simulated receive time
_CLOCK_KEPT = 4096


class RecorderNode(Node):
    """Raw MCAP recorder."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        super().__init__('recorder', namespace='/fts')
        self.wanted = [t for t in declare(self, 'topics', [''],
                                          'topics to record; empty = all discovered') if t]
        default_out = f'fts_{time.strftime("%Y%m%d_%H%M%S")}.mcap'
        self.output = Path(declare(self, 'output', default_out, 'bag file to write'))
        self.flush_period_s = declare(self, 'flush_period_s', 0.5,
                                      'flush to disk at least this often [s]', minimum=0.05,
                                      maximum=1.0)
        self.depth = declare(self, 'queue_depth', 1000, 'subscription history depth',
                             minimum=10, maximum=100000)
        self.metadata_json = declare(self, 'metadata_json', '{}',
                                     'JSON object stored as the fts_aerial metadata record')
        self.compression = declare(self, 'compression', 'zstd', 'zstd, lz4 or none')
        self.discovery_period_s = declare(self, 'discovery_period_s', 0.2,
                                          'topic discovery period [s]', minimum=0.05,
                                          maximum=10.0)
        refuse_unknown_parameters(self, args)
        try:
            self.extra_metadata = json.loads(self.metadata_json)
            if not isinstance(self.extra_metadata, dict):
                raise ValueError('not an object')
        except ValueError as exc:
            from fts_aerial.core.params import ParamsError
            raise ParamsError(f'node {self.get_fully_qualified_name()} parameters',
                              'metadata_json', f'must be a JSON object: {exc}') from exc
        self.bag: Any = None
        self.received: dict[str, int] = {}
        self.write_errors = 0
        self._subs: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._start_ns = now_ns(self)
        self._data = Node('recorder_data', namespace='/fts', context=self.context,
                          start_parameter_services=False)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.sim = sim_time(self)
        self._clock_map: deque[tuple[int, int]] = deque(maxlen=_CLOCK_KEPT)  # (rx wall, sim)
        self._reporter: LockstepReporter | None = None
        self._thread = threading.Thread(target=self._poll, name='recorder-poll', daemon=True)

    def open(self) -> 'RecorderNode':
        """Open the bag, subscribe, start the polling thread and the timers."""
        self.bag = BagWriter(self.output, compression=self.compression).open()
        self.create_timer(self.discovery_period_s, self._discover)
        self.create_timer(self.flush_period_s, self._flush)
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(f'recording {"all topics" if not self.wanted else self.wanted} '
                               f'to {self.output}')
        self._subscribe_contract()
        self._discover()
        if self.sim:
            self._reporter = LockstepReporter(self)
        self._thread.start()
        return self

    def _qos_for(self, topic: str) -> tuple[QoSProfile, QosSpec]:
        infos = self.get_publishers_info_by_topic(topic)
        best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                          for i in infos)
        latched = bool(infos) and all(i.qos_profile.durability ==
                                      DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        depth = max([self.depth] + [int(i.qos_profile.depth) for i in infos])
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                         else DurabilityPolicy.VOLATILE)
        offered = QosSpec('best_effort' if best_effort else 'reliable',
                          'transient_local' if latched else 'volatile',
                          max([1] + [int(i.qos_profile.depth) for i in infos]))
        return qos, offered

    def _subscribe_contract(self) -> None:
        """Subscribe to the contract topics at once, with the contract QoS.

        Nothing a node sends before discovery would have found it is then missed.
        """
        for topic in TOPICS.values():
            if (self.wanted and topic.name not in self.wanted) or topic.name in _IGNORED:
                continue  # (the lockstep reports are the graph's plumbing, not the flight's)
            self._subscribe(topic.name, topic.type_name, qos_profile(topic.qos, self.depth),
                            topic.qos)

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile, offered: QosSpec) -> None:
        try:
            msg_type = message_type(type_name)
            self.bag.add_topic(topic, type_name, offered)
        except (BagError, ImportError, AttributeError, ValueError) as exc:
            self._skipped.add(topic)
            self.get_logger().error(f'not recording {topic} ({type_name}): {exc}')
            return
        self.received[topic] = 0
        # on the data node, which no executor waits on: the poll thread drains it
        self._subs[topic] = self._data.create_subscription(
            msg_type, topic, lambda *_: None, qos, raw=True)
        self.get_logger().info(f'recording {topic} [{type_name}]')

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped or topic in _IGNORED:
                continue
            if self.wanted and topic not in self.wanted:
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            qos, offered = self._qos_for(topic)
            self._subscribe(topic, types[0], qos, offered)

    def _poll(self) -> None:
        """Drain every subscription; sleep a little when nothing came.

        One pass takes all queued messages of all topics, so the cost per message stays small
        however many topics there are (an executor wakes and rebuilds its wait set per message).
        """
        while not self._stop.is_set():
            got = 0
            if self.sim:
                while self._take_clock():
                    got += 1
            for topic, sub in list(self._subs.items()):
                if self.sim and topic == CLOCK:
                    continue
                while True:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    self._on_message(topic, taken[0], taken[1])
                    got += 1
            if got and self._reporter is not None and self._clock_map:
                self._reporter.report(clock_ns=self._clock_map[-1][1])
            if not got:
                time.sleep(0.001)

    def _take_clock(self) -> bool:
        """Take one /clock sample (recorded at its own time); whether there was one."""
        sub = self._subs.get(CLOCK)
        if sub is None:
            return False
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, True)
        if taken is None:
            return False
        data, info = taken
        try:
            t = cdr.clock_from_cdr(data)
        except AdapterError:
            t = self._clock_map[-1][1] if self._clock_map else 0
        rx = info.get('received_timestamp') if isinstance(info, dict) else None
        self._clock_map.append((int(rx or time.time_ns()), t))
        self._write(CLOCK, data, t, info)
        return True

    def _sim_log_time(self, received_ns: int) -> int:
        """The simulated time when a message arrived at ``received_ns`` (machine clock).

        The last /clock that had arrived by then; the samples not taken yet are taken until
        one arrived after it.
        """
        while (not self._clock_map or self._clock_map[-1][0] <= received_ns) and \
                self._take_clock():
            pass
        i = bisect.bisect_right(self._clock_map, (received_ns, 2 ** 63)) - 1
        return self._clock_map[max(i, 0)][1] if self._clock_map else 0

    def _on_message(self, topic: str, data: bytes, info: Any) -> None:
        log_time = None
        if isinstance(info, dict):
            log_time = info.get('received_timestamp') or None
        if log_time is None:
            log_time = time.time_ns()
        if self.sim:
            log_time = self._sim_log_time(log_time)
        self._write(topic, data, log_time, info)

    def _write(self, topic: str, data: bytes, log_time: int, info: Any) -> None:
        publish_time = info.get('source_timestamp') or None if isinstance(info, dict) else None
        self.received[topic] += 1
        with self._lock:
            try:
                self.bag.write(topic, data, log_time, publish_time)
            except BagError as exc:
                self.write_errors += 1
                if self.write_errors == 1:
                    self.get_logger().error(f'write failed: {exc}')
        if self._reporter is not None and topic in TOPICS:
            # the contract's topics, subscribed before the flight, are the ones the plant
            # counts it in on (a topic found later may have sent before it was found)
            self._reporter.received(topic)

    def _flush(self) -> None:
        with self._lock:
            if self.bag.is_open:
                self.bag.flush()

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        lost = sum(self.received.values()) - sum(self.bag.counts.values())
        level = 1 if lost or self.write_errors else 0
        return level, f'recording {len(self._subs)} topics', {
            'output': str(self.output), 'topics': len(self._subs),
            'received': sum(self.received.values()),
            'written': sum(self.bag.counts.values()), 'lost': lost,
            'write_errors': self.write_errors,
            # per topic, the publishers matched to this subscription (the bringup starts a
            # flight only once every publisher it knows of has been matched here)
            'matched_publishers': json.dumps(
                {t: sub.get_publisher_count() for t, sub in sorted(self._subs.items())})}

    def close(self) -> None:
        """Finalise the bag and report what was recorded."""
        self._stop.set()
        if self._thread.ident is not None:  # started
            self._thread.join(timeout=5.0)
        if self.bag is None or not self.bag.is_open:
            return
        meta = {'source': 'recorder', 'recorder_start_ns': self._start_ns,
                **self.extra_metadata}
        self.bag.add_metadata('fts_aerial', meta)
        counts = dict(self.bag.counts)
        self.bag.close()
        total_rx = sum(self.received.values())
        total_w = sum(counts.values())
        lost = total_rx - total_w
        lines = [f'  {t}: received {self.received.get(t, 0)}, written {n}'
                 + (f', LOST {self.received.get(t, 0) - n}' if self.received.get(t, 0) != n
                    else '') for t, n in sorted(counts.items())]
        # the context may already be shut down: print, the log may be gone
        print(f'[recorder] {self.output}: {len(counts)} topics, {total_rx} received, '
              f'{total_w} written, {lost} lost, {self.write_errors} write errors\n'
              + '\n'.join(lines), flush=True)
        self._data.destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial recorder``."""
    return run(opened(RecorderNode), argv)


if __name__ == '__main__':
    raise SystemExit(main())
