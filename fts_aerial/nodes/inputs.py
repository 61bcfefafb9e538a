"""Subscriptions on the control path, taken raw (CDR) and decoded by msg_adapters.cdr."""

from __future__ import annotations

from collections import deque
from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile

from fts_aerial.nodes.executor import NeverExecutes
from msg_adapters.ros import AdapterError

__all__ = ['CdrInputs', 'PolledSubscription', 'BufferedSubscription']


class CdrInputs:
    """A node's subscriptions taken raw (CDR) and read by a :mod:`msg_adapters.cdr` decoder.

    Taking the serialized payload and unpacking it skips the rclpy message object, which costs
    10-70 us a message here (see msg_adapters/cdr.py). A payload the decoder refuses is never
    passed on: it is logged (the first of a topic, then every 100th) and counted per topic in
    :attr:`rejected`, for the node's diagnostics.
    """

    def __init__(self, node: Node, *, buffered: bool = False) -> None:
        self.node = node
        self.rejected: dict[str, int] = {}
        #: polled subscriptions taken at once into a buffer instead (lockstep: every message
        #: a node takes is counted once its callback returns, and the wake-up costs nothing)
        self.buffered = buffered

    def subscribe(self, msg_type: Any, topic: str, decode: Callable[[bytes], Any],
                  callback: Callable[[Any], None], qos: QoSProfile) -> Any:
        """``callback(decode(payload))`` for every payload on ``topic`` that decodes."""
        def on_payload(data: bytes) -> None:
            value = self.decode(topic, decode, data)
            if value is not None:
                callback(value)
        return self.node.create_subscription(msg_type, topic, on_payload, qos, raw=True)

    def polled(self, msg_type: Any, topic: str, decode: Callable[[bytes], Any],
               qos: QoSProfile) -> 'PolledSubscription':
        """A :class:`PolledSubscription` whose :meth:`~PolledSubscription.take_all` decodes.

        With ``buffered``: one that takes each message as it comes (same :meth:`take_all`).
        """
        if self.buffered:
            return BufferedSubscription(self, msg_type, topic, decode, qos)
        return PolledSubscription(self.node, msg_type, topic, qos,
                                  lambda data: self.decode(topic, decode, data))

    def decode(self, topic: str, decode: Callable[[bytes], Any], data: bytes) -> Any:
        """``decode(data)``, or None (logged, counted) if it is not a valid payload."""
        try:
            return decode(data)
        except AdapterError as exc:
            n = self.rejected.get(topic, 0) + 1
            self.rejected[topic] = n
            if n % 100 == 1:
                self.node.get_logger().warning(f'{topic}: malformed message rejected ({n} so '
                                               f'far): {exc}')
            return None

    @property
    def total_rejected(self) -> int:
        """Payloads rejected on all topics."""
        return sum(self.rejected.values())


class PolledSubscription:
    """A subscription that never wakes the node: it is read when the node wants it.

    For a stream a node only needs at the moment another message arrives (the estimator's gyro
    when the quad pose comes) or in a rare case (the controller's IMU attitude for its failsafe):
    each wake-up of a Python node for a message costs about 0.1 ms here, at the moment the
    control path is busiest. The middleware keeps the last ``depth`` messages (the topic's QoS)
    until :meth:`take_all`. Messages are taken raw and read by ``decode``, which returns None
    for one to drop.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile,
                 decode: Callable[[bytes], Any]) -> None:
        self._type = msg_type
        self._decode = decode
        self._sub = node.create_subscription(msg_type, topic, lambda _msg: None, qos,
                                             callback_group=NeverExecutes(), raw=True)

    def take_all(self) -> list[Any]:
        """The decoded messages that came since the last call, oldest first."""
        out = []
        with self._sub.handle:
            while True:
                taken = self._sub.handle.take_message(self._type, True)
                if taken is None:
                    return out
                value = self._decode(taken[0])
                if value is not None:
                    out.append(value)


class BufferedSubscription:
    """A :class:`PolledSubscription`'s interface on a subscription taken as messages come.

    For lockstep, where every message a node is sent must be taken before simulated time moves
    on: the decoded messages wait in a buffer until :meth:`take_all`, the last ``depth`` of
    them as the middleware would keep them.
    """

    def __init__(self, inputs: CdrInputs, msg_type: Any, topic: str,
                 decode: Callable[[bytes], Any], qos: QoSProfile) -> None:
        self._buffer: deque[Any] = deque(maxlen=max(1, int(qos.depth)))
        inputs.subscribe(msg_type, topic, decode, self._buffer.append, qos)

    def take_all(self) -> list[Any]:
        """The decoded messages that came since the last call, oldest first."""
        out = list(self._buffer)
        self._buffer.clear()
        return out
