"""``replay`` node: republish a bag with its original timing, like ``ros2 bag play``.

Parameters: ``bag`` (path), ``rate`` (time factor), ``topics`` (only these; empty = all),
``start_offset_s`` (skip the first seconds), ``exit_when_done``, ``wait_for_subscribers_s``
(playing starts once every topic played has a subscriber, or after this long: 5 s, as
discovery between processes takes up to about 3 s here; 0 starts at once). At the end it waits
(up to a second) until reliable subscribers have every message. Messages go out as the raw CDR
recorded, on publishers with the QoS the bag's ``offered_qos_profiles`` gives, so the estimator
and the controller can be re-run on recorded mocap.
"""

from __future__ import annotations

import time
from typing import Any, Iterator, Sequence

import rclpy
import yaml
from rclpy.node import Node

from fts_aerial.bag.errors import BagError
from fts_aerial.bag.reader import BagMessage, BagReader
from fts_aerial.core.params import ParamsError
from fts_aerial.nodes.entry import opened, run
from fts_aerial.nodes.params import declare, refuse_unknown_parameters
from fts_aerial.nodes.qos import message_type, qos_profile
from fts_aerial.topics import QosSpec

__all__ = ['ReplayNode', 'main', 'qos_from_offered']


def qos_from_offered(text: str) -> QosSpec:
    """Choose the QoS to republish with, from ``offered_qos_profiles`` YAML.

    Reliable unless every publisher was best effort; transient local if every one was.
    """
    try:
        profiles = yaml.safe_load(text) or []
    except yaml.YAMLError:
        profiles = []
    rel = [str(p.get('reliability', 'reliable')) for p in profiles if isinstance(p, dict)]
    dur = [str(p.get('durability', 'volatile')) for p in profiles if isinstance(p, dict)]
    depth = max([10] + [int(p.get('depth', 10)) for p in profiles if isinstance(p, dict)])
    best_effort = bool(rel) and all(r in ('best_effort', '2') for r in rel)
    latched = bool(dur) and all(d in ('transient_local', '1') for d in dur)
    return QosSpec('best_effort' if best_effort else 'reliable',
                   'transient_local' if latched else 'volatile', depth)


class ReplayNode(Node):
    """Bag player."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        super().__init__('replay', namespace='/fts')
        source = f'node {self.get_fully_qualified_name()} parameters'
        path = declare(self, 'bag', '', 'bag to play')
        self.rate = declare(self, 'rate', 1.0, 'playback rate factor', minimum=0.01,
                            maximum=100.0)
        wanted = [t for t in declare(self, 'topics', [''], 'topics to play; empty = all') if t]
        offset = declare(self, 'start_offset_s', 0.0, 'skip this much of the bag [s]',
                         minimum=0.0, maximum=1e6)
        self.exit_when_done = declare(self, 'exit_when_done', True, 'shut down at the end')
        self.wait_for_subscribers_s = declare(
            self, 'wait_for_subscribers_s', 5.0, 'play once every topic has a subscriber, or '
            'after this long [s] (discovery between processes can take seconds)', minimum=0.0,
            maximum=600.0)
        refuse_unknown_parameters(self, args)
        if not path:
            raise ParamsError(source, 'bag', 'give the bag to play (-p bag:=FILE.mcap)')
        self._source, self._path, self._wanted = source, path, wanted
        self._offset_ns = int(offset * 1e9)
        self.reader: Any = None

    def open(self) -> 'ReplayNode':
        """Open the bag, create a publisher per topic played and start playing."""
        source, path, wanted = self._source, self._path, self._wanted
        try:
            self.reader = BagReader(path).open()
            topics = self.reader.topics()
            metadata = self.reader.channel_metadata()
        except BagError as exc:
            raise ParamsError(source, 'bag', str(exc)) from exc
        unknown = [t for t in wanted if t not in topics]
        if unknown:
            raise ParamsError(source, 'topics', f'not in the bag: {", ".join(unknown)}')
        self.pubs = {}
        for topic, type_name in topics.items():
            if wanted and topic not in wanted:
                continue
            spec = qos_from_offered(metadata.get(topic, {}).get('offered_qos_profiles', ''))
            self.pubs[topic] = self.create_publisher(message_type(type_name), topic,
                                                     qos_profile(spec))
        self._iter: Iterator[BagMessage] = self.reader.messages(list(self.pubs), decode=False)
        self._next: BagMessage | None = None
        self._t0_log: int | None = None
        self._t0_wall = 0.0
        self.published = 0
        self.done = False
        # give subscribers a moment to match before the first message
        self._start_by = time.monotonic() + self.wait_for_subscribers_s
        self._started = False
        self.create_timer(0.001, self._tick)
        self.get_logger().info(f'playing {len(self.pubs)} topics from {path} at x{self.rate}')
        return self

    def _tick(self) -> None:
        if self.done or not self._ready():
            return
        now = time.monotonic()
        while True:
            if self._next is None:
                self._next = next(self._iter, None)
                if self._next is None:
                    self._finish()
                    return
            m = self._next
            if self._t0_log is None:
                self._t0_log = m.log_time_ns + self._offset_ns
                self._t0_wall = now
            if m.log_time_ns < self._t0_log:
                self._next = None
                continue
            due = self._t0_wall + (m.log_time_ns - self._t0_log) * 1e-9 / self.rate
            if due > now:
                return
            self.pubs[m.topic].publish(m.data)
            self.published += 1
            self._next = None

    def _ready(self) -> bool:
        """Whether to play: every publisher matched, or the wait is over."""
        if not self._started:
            self._started = time.monotonic() >= self._start_by or all(
                pub.get_subscription_count() > 0 for pub in self.pubs.values())
        return self._started

    def _finish(self) -> None:
        self.done = True
        for pub in self.pubs.values():
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=1.0 / max(len(self.pubs), 1)))
        self.get_logger().info(f'replay finished: {self.published} messages')
        self.reader.close()
        if self.exit_when_done:
            rclpy.try_shutdown()

    def close(self) -> None:
        """Close the bag."""
        if self.reader is not None:
            self.reader.close()


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial replay --ros-args -p bag:=FILE.mcap``."""
    return run(opened(ReplayNode), argv)


if __name__ == '__main__':
    raise SystemExit(main())
