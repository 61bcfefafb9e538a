"""LeanExecutor keeps rclpy's executor semantics (over real DDS, own domain); make_executor
picks it only when rclpy's internals are what it reads, else rclpy's executor."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import threading
import time
from contextlib import ExitStack

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool

from fts_aerial.nodes import executor as executor_module
from fts_aerial.nodes.executor import (ExecutorKind, LeanExecutor, check_internals,
                                       executor_kind, make_executor)
from live_helpers import ROOT, fresh_domain, live_env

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


def all_ready(ctx, subs, timeout=5.0):
    """Wait (without taking anything) until every one of ``subs`` has a message."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with ExitStack() as stack:
            for h in [ctx.handle, *(s.handle for s in subs)]:
                stack.enter_context(h)
            wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, ctx.handle)
            idx = [wait_set.add_subscription(s.handle) for s in subs]
            wait_set.wait(50_000_000)
            if all(wait_set.is_ready('subscription', i) for i in idx):
                return True
    return False


@pytest.mark.stall_tolerance(0.05, why='a 20 ms timer held to 5 ms over 10 periods')
def test_timer_fires_at_its_period(graph):
    _, node, executor = graph
    ticks: list[float] = []
    node.create_timer(0.02, lambda: ticks.append(time.monotonic()))
    spin_until(executor, lambda: len(ticks) >= 11, timeout=3.0)
    assert len(ticks) >= 11
    periods = [b - a for a, b in zip(ticks, ticks[1:])]
    assert sum(periods) / len(periods) == pytest.approx(0.02, abs=0.005)


def test_messages_in_order_and_subscriptions_in_creation_order(graph):
    ctx, node, executor = graph
    qos = QoSProfile(depth=50)
    got: list[tuple[str, float]] = []
    pub_a = node.create_publisher(Float64, '/lean/a', qos)
    pub_b = node.create_publisher(Float64, '/lean/b', qos)
    sub_a = node.create_subscription(Float64, '/lean/a', lambda m: got.append(('a', m.data)), qos)
    sub_b = node.create_subscription(Float64, '/lean/b', lambda m: got.append(('b', m.data)), qos)
    assert matched(executor, pub_a) and matched(executor, pub_b)
    # b is published first, but when both are ready in one wake-up a (created first) runs first
    pub_b.publish(Float64(data=1.0))
    pub_a.publish(Float64(data=1.0))
    assert all_ready(ctx, [sub_a, sub_b])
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

    spinning = threading.Event()
    node.create_guard_condition(spinning.set).trigger()
    thread = threading.Thread(target=spin)
    thread.start()
    assert spinning.wait(timeout=10.0)  # spin() is serving the node
    t0 = time.monotonic()
    rclpy.try_shutdown(context=ctx)  # as the SIGINT handler does
    thread.join(timeout=5.0)
    assert not thread.is_alive()
    assert time.monotonic() - t0 < 2.0  # woken, not left waiting (a margin for a busy host)
    assert ended in (['returned'], ['external shutdown']), ended


@pytest.mark.parametrize('kind', ['lean', 'single'])
def test_polled_subscription_is_read_not_waited_on(graph, kind):
    from rclpy.executors import SingleThreadedExecutor

    from fts_aerial.nodes.inputs import PolledSubscription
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
    served: list[float] = []
    node.create_subscription(Float64, '/lean/polled', lambda m: served.append(m.data),
                             QoSProfile(depth=10))
    assert matched(executor, pub, n=2)
    assert polled.take_all() == []
    for i in range(8):
        pub.publish(Float64(data=float(i)))
    # spinning does not consume them: the executor serves the other subscription of the
    # topic meanwhile, all eight, and leaves the polled one alone
    assert spin_until(executor, lambda: len(served) == 8)
    got = polled.take_all()
    assert got == [3.0, 4.0, 6.0, 7.0]  # the last depth=5, in order, 5.0 dropped
    assert polled.take_all() == []
    if kind == 'single':
        executor.shutdown(timeout_sec=1.0)


# --------------------------------------------------------------------------------------------
# make_executor: the check of rclpy's internals, the fallback, FTS_EXECUTOR


class Warnings:
    """A logger that keeps what it is told."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)


def test_with_this_rclpy_the_check_passes_and_lean_is_chosen(graph, monkeypatch):
    ctx, _, _ = graph
    monkeypatch.delenv('FTS_EXECUTOR', raising=False)
    monkeypatch.setattr(executor_module, '_checked', {})  # as in a fresh process
    assert check_internals(context=ctx) is None
    log = Warnings()
    executor = make_executor(context=ctx, logger=log)
    try:
        assert type(executor) is LeanExecutor
        assert executor_module._checked == {'problem': None}
        assert log.lines == []
    finally:
        executor.shutdown(timeout_sec=1.0)


def _without_tasks_lock(monkeypatch):
    init = LeanExecutor.__init__

    def __init__(self, *, context=None):
        init(self, context=context)
        del self._tasks_lock
    monkeypatch.setattr(LeanExecutor, '__init__', __init__)


def _node_waitables_in_a_deque(monkeypatch):
    from collections import deque

    from rclpy.node import Node
    init = Node.__init__

    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._Node__waitables = deque(self._Node__waitables)  # works for rclpy, not a list
    monkeypatch.setattr(Node, '__init__', __init__)


@pytest.mark.parametrize('change, named', [
    (lambda mp: mp.delattr('rclpy.task.Future._set_executor'), 'Future._set_executor'),
    (lambda mp: mp.delattr(executor_module._rclpy.WaitSet, 'is_ready'),
     'WaitSet.is_ready'),
    (lambda mp: mp.delattr('rclpy.subscription.Subscription.CallbackType'),
     'Subscription.CallbackType'),
    (_without_tasks_lock, 'Executor._tasks_lock'),
    (_node_waitables_in_a_deque, 'Node._Node__waitables is a deque, not a list'),
])
def test_the_check_names_an_internal_that_differs(graph, monkeypatch, change, named):
    ctx, _, _ = graph
    change(monkeypatch)
    problem = check_internals(context=ctx)
    assert problem is not None and named in problem, problem


def test_fts_executor_single_and_unknown(graph, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor
    ctx, _, _ = graph
    assert executor_kind('lean') is ExecutorKind.LEAN and ExecutorKind.LEAN == 'lean'
    monkeypatch.setenv('FTS_EXECUTOR', 'single')
    executor = make_executor(context=ctx)
    assert type(executor) is SingleThreadedExecutor
    executor.shutdown(timeout_sec=1.0)
    monkeypatch.setenv('FTS_EXECUTOR', 'events')
    with pytest.raises(ValueError, match=r"FTS_EXECUTOR='events': not an executor "
                                         r'\(use lean or single\)'):
        make_executor(context=ctx)


def test_make_executor_before_init_says_so():
    with pytest.raises(RuntimeError, match='rclpy.init'):
        make_executor(context=Context())


# A relay node in a process of its own whose rclpy has the subscription's private
# ``_callback_type`` renamed, consistently in rclpy's own code, as a release of rclpy may do.
RELAY = textwrap.dedent('''
    import rclpy
    import rclpy.executors
    from rclpy.exceptions import InvalidHandle
    from rclpy.executors import ExternalShutdownException, await_or_execute
    from rclpy.subscription import Subscription
    from std_msgs.msg import String

    rclpy_init = Subscription.__init__


    def __init__(self, *args, **kwargs):
        rclpy_init(self, *args, **kwargs)
        self._callback_kind = self.__dict__.pop('_callback_type')


    def _take_subscription(self, sub):  # rclpy's, reading the renamed attribute
        try:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:
            return None
        if taken is None:
            return None
        if sub._callback_kind is Subscription.CallbackType.MessageOnly:
            taken = (taken[0],)

        async def _execute():
            await await_or_execute(sub.callback, *taken)
        return _execute


    Subscription.__init__ = __init__
    rclpy.executors.Executor._take_subscription = _take_subscription

    from fts_aerial.nodes.executor import make_executor

    rclpy.init()
    node = rclpy.create_node('relay')
    out = node.create_publisher(String, '/exec_check/out', 10)
    node.create_subscription(String, '/exec_check/in',
                             lambda m: out.publish(String(data=m.data + ' relayed')), 10)
    executor = make_executor()
    executor = make_executor()  # a second call: no second check, no second warning
    executor.add_node(node)
    print('executor', type(executor).__name__, flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


def test_changed_internals_fall_back_to_rclpys_executor_with_one_warning(tmp_path):
    domain = fresh_domain()
    env = live_env(domain)
    env.pop('FTS_EXECUTOR', None)
    out_path, err_path = tmp_path / 'relay.out', tmp_path / 'relay.err'
    with open(out_path, 'wb') as out, open(err_path, 'wb') as err:
        relay = subprocess.Popen([sys.executable, '-c', RELAY], cwd=ROOT, env=env,
                                 stdout=out, stderr=err)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('relay_probe', context=ctx)
    executor = LeanExecutor(context=ctx)
    executor.add_node(node)
    got: list[str] = []
    try:
        pub = node.create_publisher(String, '/exec_check/in', 10)
        sub = node.create_subscription(String, '/exec_check/out', lambda m: got.append(m.data),
                                       10)
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1
                          and sub.get_publisher_count() >= 1, timeout=60.0), \
            err_path.read_text()
        end = time.monotonic() + 30.0
        i = 0
        while len(got) < 5 and time.monotonic() < end:
            pub.publish(String(data=f'm{i}'))
            i += 1
            spin_until(executor, lambda n=len(got): len(got) > n, timeout=0.2)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        relay.send_signal(signal.SIGINT)
        try:
            relay.wait(timeout=30)
        except subprocess.TimeoutExpired:
            relay.kill()
            relay.wait()
    stdout, stderr = out_path.read_text(), err_path.read_text()
    assert 'executor SingleThreadedExecutor' in stdout, stdout + stderr
    warnings = [line for line in stderr.splitlines()
                if 'differs from what LeanExecutor was written against' in line]
    assert len(warnings) == 1, stderr
    assert 'Subscription._callback_type is missing' in warnings[0]
    assert "rclpy's SingleThreadedExecutor" in warnings[0] and 'latency' in warnings[0]
    assert len(got) >= 5 and all(m.endswith(' relayed') for m in got), (got, stderr)
