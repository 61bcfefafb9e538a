"""LeanExecutor keeps rclpy's executor semantics (over real DDS, one process, own domain)."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool

from fts_aerial.nodes.executor import LeanExecutor
from live_helpers import fresh_domain

pytestmark = pytest.mark.live


@pytest.fixture()
def graph():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=fresh_domain())
    node = rclpy.create_node('lean_test', context=ctx)
    executor = LeanExecutor(context=ctx)
    executor.add_node(node)
    yield ctx, node, executor
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(executor, predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        executor.spin_once(0.05)
    return predicate()


def matched(executor, pub, n=1):
    return spin_until(executor, lambda: pub.get_subscription_count() >= n)


def test_timer_fires_at_its_period(graph):
    _, node, executor = graph
    ticks: list[float] = []
    node.create_timer(0.02, lambda: ticks.append(time.monotonic()))
    spin_until(executor, lambda: len(ticks) >= 11, timeout=3.0)
    assert len(ticks) >= 11
    periods = [b - a for a, b in zip(ticks, ticks[1:])]
    assert sum(periods) / len(periods) == pytest.approx(0.02, abs=0.005)


def test_messages_in_order_and_subscriptions_in_creation_order(graph):
    _, node, executor = graph
    qos = QoSProfile(depth=50)
    got: list[tuple[str, float]] = []
    pub_a = node.create_publisher(Float64, '/lean/a', qos)
    pub_b = node.create_publisher(Float64, '/lean/b', qos)
    node.create_subscription(Float64, '/lean/a', lambda m: got.append(('a', m.data)), qos)
    node.create_subscription(Float64, '/lean/b', lambda m: got.append(('b', m.data)), qos)
    assert matched(executor, pub_a) and matched(executor, pub_b)
    # b is published first, but when both are ready in one wake-up a (created first) runs first
    pub_b.publish(Float64(data=1.0))
    pub_a.publish(Float64(data=1.0))
    time.sleep(0.1)
    executor.spin_once(0.5)
    assert got[:2] == [('a', 1.0), ('b', 1.0)]
    got.clear()
    for i in range(20):
        pub_a.publish(Float64(data=float(i)))
    assert spin_until(executor, lambda: len(got) == 20)
    assert [v for _, v in got] == [float(i) for i in range(20)]  # none lost, none reordered


def test_raw_subscription_gets_cdr_bytes(graph):
    _, node, executor = graph
    from rclpy.serialization import deserialize_message
    qos = QoSProfile(depth=5)
    raw: list[bytes] = []
    pub = node.create_publisher(String, '/lean/raw', qos)
    node.create_subscription(String, '/lean/raw', raw.append, qos, raw=True)
    assert matched(executor, pub)
    pub.publish(String(data='blade'))
    assert spin_until(executor, lambda: raw)
    assert isinstance(raw[0], bytes)
    assert deserialize_message(raw[0], String).data == 'blade'


def test_service_and_client_round_trip(graph):
    _, node, executor = graph
    calls: list[bool] = []

    def handle(request, response):
        calls.append(request.data)
        response.success = True
        response.message = f'got {request.data}'
        return response

    node.create_service(SetBool, '/lean/arm', handle)
    client = node.create_client(SetBool, '/lean/arm')
    assert spin_until(executor, client.service_is_ready)
    future = client.call_async(SetBool.Request(data=True))
    executor.spin_until_future_complete(future, timeout_sec=5.0)
    assert future.done() and future.result().message == 'got True'
    assert calls == [True]


def test_coroutine_callbacks_and_guard_conditions(graph):
    _, node, executor = graph
    qos = QoSProfile(depth=5)
    seen: list[str] = []

    async def on_msg(msg):
        seen.append(msg.data)

    pub = node.create_publisher(String, '/lean/async', qos)
    node.create_subscription(String, '/lean/async', on_msg, qos)
    guard = node.create_guard_condition(lambda: seen.append('guard'))
    assert matched(executor, pub)
    pub.publish(String(data='coroutine'))
    guard.trigger()
    assert spin_until(executor, lambda: 'coroutine' in seen and 'guard' in seen)


def test_incompatible_qos_event_is_reported(graph):
    _, node, executor = graph
    from rclpy.event_handler import PublisherEventCallbacks
    events: list[object] = []
    node.create_publisher(String, '/lean/qos', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        event_callbacks=PublisherEventCallbacks(incompatible_qos=events.append))
    node.create_subscription(String, '/lean/qos', lambda m: None, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE))
    # events are looked at ten times a second: it comes within a few periods of matching
    assert spin_until(executor, lambda: events, timeout=5.0)


def test_shutdown_of_the_context_ends_spin(graph):
    ctx, node, executor = graph
    ended: list[str] = []

    def spin():
        try:
            executor.spin()
            ended.append('returned')
        except ExternalShutdownException:
            ended.append('external shutdown')  # what rclpy's own executors raise
        except BaseException as exc:  # anything else is a failure of the executor
            ended.append(repr(exc))

    thread = threading.Thread(target=spin)
    thread.start()
    time.sleep(0.2)
    t0 = time.monotonic()
    rclpy.try_shutdown(context=ctx)  # as the SIGINT handler does
    thread.join(timeout=2.0)
    assert not thread.is_alive()
    assert time.monotonic() - t0 < 1.0
    assert ended in (['returned'], ['external shutdown']), ended


@pytest.mark.parametrize('kind', ['lean', 'single'])
def test_polled_subscription_is_read_not_waited_on(graph, kind):
    from rclpy.executors import SingleThreadedExecutor

    from fts_aerial.nodes.common import PolledSubscription
    ctx, node, executor = graph
    if kind == 'single':
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
    qos = QoSProfile(depth=5)
    pub = node.create_publisher(Float64, '/lean/polled', qos)
    from rclpy.serialization import deserialize_message

    def decode(data):  # taken raw; a decoder's None drops the message
        value = deserialize_message(data, Float64).data
        return None if value == 5.0 else value
    polled = PolledSubscription(node, Float64, '/lean/polled', qos, decode)
    woken: list[float] = []
    node.create_timer(0.01, lambda: woken.append(time.monotonic()))
    assert matched(executor, pub)
    assert polled.take_all() == []
    for i in range(8):
        pub.publish(Float64(data=float(i)))
    time.sleep(0.1)
    # spinning does not consume them (the timer shows the executor ran meanwhile)
    spin_until(executor, lambda: len(woken) >= 5)
    got = polled.take_all()
    assert got == [3.0, 4.0, 6.0, 7.0]  # the last depth=5, in order, 5.0 dropped
    assert polled.take_all() == []
    if kind == 'single':
        executor.shutdown(timeout_sec=1.0)
