"""A single-threaded executor with a short path from a wake-up to the callback.

rclpy's ``SingleThreadedExecutor`` rebuilds its entity lists through generators on every
wake-up, wraps every callback in a coroutine ``Task``, runs one callback per wait, and checks
every QoS-event waitable of every publisher and subscription after every wake-up
(``bench/bench_executor.py`` measures the two side by side, ``bench/bench_live_latency.py
--executors lean,single`` the whole graph under each). :class:`LeanExecutor` keeps rclpy's
semantics where the nodes rely on them:

- one wait set per ``spin_once``, after which everything that is ready runs; a ready
  subscription gives one message per wake-up; within a node, ready entities run in rclpy's
  order: timers, subscriptions in creation order (the estimator relies on this), guard
  conditions, clients, services; QoS-event waitables (which rclpy runs first) come last;
- timers, subscriptions (also ``raw``), services, clients with their futures, guard conditions,
  and waitables (QoS events, looked at ten times a second) are all served; coroutine callbacks
  and ``create_task`` run as rclpy tasks;
- the entity lists are rebuilt only when a node's entities change;
- SIGINT/SIGTERM and ``shutdown()`` wake the wait, ``spin()`` then ends as rclpy's does
  (``ExternalShutdownException`` when the context was shut down).

Everything runs on the calling thread, so callback groups have nothing to exclude.

To do this it reads rclpy's private internals: the node's entity lists (``_subscriptions``,
``_timers``, ``_clients``, ``_services``, ``_guards``, ``_Node__waitables``), the executor's
``_guard``, ``_sigint_gc``, ``_tasks`` and ``_tasks_lock``, a subscription's
``_callback_type``, ``Future._set_executor`` and the C bindings
(``rclpy.impl.implementation_singleton``: ``WaitSet``, the handles' take calls). A release of
rclpy may change any of them. :func:`make_executor` therefore checks them once per process
(:func:`check_internals`: each one present and of the kind expected, then one spin round of a
probe node) and, should one differ, runs rclpy's ``SingleThreadedExecutor`` instead, with one
warning that names the internal. ``FTS_EXECUTOR=single`` chooses rclpy's executor outright.
"""

from __future__ import annotations

import inspect
import os
import threading
import time
from enum import Enum, StrEnum
from typing import Any, Callable, Iterable, Iterator, NamedTuple, Optional

import rclpy.logging
from rclpy.callback_groups import CallbackGroup
from rclpy.client import Client
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import (Executor, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor)
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.task import Future, Task
from rclpy.utilities import get_default_context
from rclpy.waitable import NumberOfEntities

from fts_aerial.core.timing import NS

try:  # private: the C bindings rclpy's own executor waits with
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
except ImportError as _exc:  # pragma: no cover - only on an rclpy that moved it
    _rclpy = None
    _IMPORT_PROBLEM: Optional[str] = (
        f'rclpy.impl.implementation_singleton.rclpy_implementation cannot be imported ({_exc})')
else:
    _IMPORT_PROBLEM = None

__all__ = ['ExecutorKind', 'LeanExecutor', 'NeverExecutes', 'check_internals', 'executor_kind',
           'make_executor']


class ExecutorKind(StrEnum):
    """What ``FTS_EXECUTOR`` may say."""

    LEAN = 'lean'  #: :class:`LeanExecutor` after :func:`check_internals` (the default)
    SINGLE = 'single'  #: rclpy's ``SingleThreadedExecutor``


class NeverExecutes(CallbackGroup):
    """A callback group no executor runs (for subscriptions their node reads when it wants)."""

    def can_execute(self, entity: Any) -> bool:
        """Never: rclpy's executors then leave the entity out of their wait sets."""
        return False

    def beginning_execution(self, entity: Any) -> bool:
        """Never."""
        return False

    def ending_execution(self, entity: Any) -> None:
        """Nothing to end."""


class LeanExecutor(Executor):
    """Runs every callback on the thread that calls :meth:`spin` / :meth:`spin_once`."""

    #: QoS events (incompatible QoS or type, the only ones the nodes register) are looked at
    #: this often [s] instead of on every wake-up: each one in the wait set costs the
    #: middleware an attach and a detach per wait. An event stays pending until taken, so none
    #: is missed; its log line comes up to this much later.
    events_period_s = 0.1

    def __init__(self, *, context: Any = None) -> None:
        super().__init__(context=context)
        self._key: tuple[Any, ...] | None = None
        self._plan: tuple[list[Any], ...] = ([], [], [], [], [], [])
        self._next_events = 0.0

    def _entities(self) -> tuple[list[Any], ...]:
        """subs, timers, clients, services, guards, waitables; rebuilt when the nodes change."""
        nodes = self.get_nodes()
        key = tuple((id(n), len(n._subscriptions), len(n._timers), len(n._clients),
                     len(n._services), len(n._guards), len(n._Node__waitables),
                     id(n._subscriptions[-1]) if n._subscriptions else 0,
                     id(n._timers[-1]) if n._timers else 0) for n in nodes)
        if key != self._key:
            subs: list[Any] = []
            timers: list[Any] = []
            clients: list[Any] = []
            services: list[Any] = []
            guards: list[Any] = []
            waitables: list[Any] = []
            for node in nodes:
                # a subscription its node reads itself is not waited on (rclpy's executors
                # leave it out as well: it can never execute)
                subs.extend(s for s in node._subscriptions
                            if not isinstance(s.callback_group, NeverExecutes))
                timers.extend(node._timers)
                clients.extend(node._clients)
                services.extend(node._services)
                guards.extend(node._guards)
                waitables.extend(node.waitables)
            guards.append(self._guard)
            guards.append(self._sigint_gc)
            self._key = key
            self._plan = (subs, timers, clients, services, guards, waitables)
        return self._plan

    #: the node's lockstep reports (:class:`~fts_aerial.nodes.lockstep.LockstepReporter`),
    #: when it runs on simulated time: after a round that ran anything, one that finds nothing
    #: ready reports the node idle
    lockstep: Any = None

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait for work (at most ``timeout_sec``; None: forever) and execute what is ready.

        In lockstep, once something ran, the next call looks without waiting and, finding
        nothing, reports the node idle (then waits as asked the time after).
        """
        if self.lockstep is not None and self._worked:
            if not self._round(0.0):
                self._worked = False
                self.lockstep.report(self._next_timer_ns())
            return
        if self._round(timeout_sec) and self.lockstep is not None:
            self._worked = True

    _worked = True  # lockstep: report once at the start too

    def _next_timer_ns(self) -> int:
        """When the next of the nodes' timers is due [ns of their clock], -1 for none."""
        soonest = None
        for tmr in self._entities()[1]:
            try:
                left = tmr.time_until_next_call()
            except InvalidHandle:
                continue
            if left is not None and (soonest is None or left < soonest[0]):
                soonest = (left, tmr)
        if soonest is None:
            return -1
        return soonest[1].clock.now().nanoseconds + max(0, soonest[0])

    def _round(self, timeout_sec: Optional[float]) -> bool:
        """One wait (at most ``timeout_sec``) and everything it found ready; whether any ran."""
        self._run_tasks()
        if self._is_shutdown:
            raise ShutdownException()
        all_subs, all_timers, all_clients, all_services, all_guards, all_waitables = \
            self._entities()
        now = time.monotonic()
        with_events = now >= self._next_events
        if with_events:
            self._next_events = now + self.events_period_s
        timeout_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * NS)
        if all_waitables and not with_events:
            # wake up for the events in time
            left = int((self._next_events - now) * NS) + 1
            timeout_ns = left if timeout_ns < 0 else min(timeout_ns, left)
        entered: list[Any] = []

        def enter(entities: list[Any], handles: bool = True) -> list[Any]:
            ok = []
            for e in entities:
                h = e.handle if handles else e
                try:
                    h.__enter__()
                except InvalidHandle:
                    continue  # destroyed meanwhile
                entered.append(h)
                ok.append(e)
            return ok

        try:
            subs = enter(all_subs)
            timers = enter(all_timers)
            clients = enter(all_clients)
            services = enter(all_services)
            guards = enter(all_guards)
            waitables = enter(all_waitables, handles=False) if with_events else []
            n_events = n_subs = n_guards = n_timers = n_clients = n_services = 0
            for w in waitables:
                n = w.get_num_entities()
                n_subs += n.num_subscriptions
                n_guards += n.num_guard_conditions
                n_timers += n.num_timers
                n_clients += n.num_clients
                n_services += n.num_services
                n_events += n.num_events
            self._context.handle.__enter__()
            entered.append(self._context.handle)
            wait_set = _rclpy.WaitSet(len(subs) + n_subs, len(guards) + n_guards,
                                      len(timers) + n_timers, len(clients) + n_clients,
                                      len(services) + n_services, n_events,
                                      self._context.handle)
            sub_idx = [wait_set.add_subscription(s.handle) for s in subs]
            timer_idx = [wait_set.add_timer(t.handle) for t in timers]
            client_idx = [wait_set.add_client(c.handle) for c in clients]
            service_idx = [wait_set.add_service(s.handle) for s in services]
            guard_idx = [wait_set.add_guard_condition(g.handle) for g in guards]
            for w in waitables:
                w.add_to_wait_set(wait_set)
            wait_set.wait(timeout_ns)
            if self._is_shutdown:
                raise ShutdownException()
            if not self._context.ok():
                raise ExternalShutdownException()
            ready = wait_set.is_ready
            ready_timers = [t for t, i in zip(timers, timer_idx) if ready('timer', i)]
            ready_subs = [s for s, i in zip(subs, sub_idx) if ready('subscription', i)]
            ready_guards = [g for g, i in zip(guards, guard_idx) if ready('guard_condition', i)]
            ready_clients = [c for c, i in zip(clients, client_idx) if ready('client', i)]
            ready_services = [s for s, i in zip(services, service_idx) if ready('service', i)]
            ready_waitables = [w for w in waitables if w.is_ready(wait_set)]
            del wait_set

            ran = False
            for tmr in ready_timers:
                # is_timer_ready: rclpy's workaround for a cancelled timer reported ready
                if tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    self._call(tmr.callback)
                    ran = True
            for sub in ready_subs:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    continue
                if sub._callback_type is sub.CallbackType.MessageOnly:
                    self._call(sub.callback, taken[0])
                else:
                    self._call(sub.callback, *taken)
                ran = True
                if self.lockstep is not None:  # taken once its callback has returned
                    self.lockstep.received(sub.topic_name)
            for gc in ready_guards:
                if gc is not self._guard and gc is not self._sigint_gc and \
                        gc.callback is not None:
                    self._call(gc.callback)
                    ran = True
            for client in ready_clients:
                header, response = client.handle.take_response(client.srv_type.Response)
                if header is None:
                    continue
                try:
                    future = client.get_pending_request(header.request_id.sequence_number)
                except KeyError:
                    continue  # the request was cancelled
                future._set_executor(self)
                future.set_result(response)
                ran = True
            for srv in ready_services:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is None:
                    continue
                if inspect.iscoroutinefunction(srv.callback):
                    self.create_task(self._serve_async, srv, request, header)
                else:
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
                ran = True
            for w in ready_waitables:
                data = w.take_data()
                self.create_task(w.execute, data)
        finally:
            for h in reversed(entered):
                h.__exit__(None, None, None)
        self._run_tasks()
        return ran

    def spin_once_until_future_complete(self, future: Any, timeout_sec: Any = None) -> None:
        """As :meth:`spin_once` (the future's done-callback wakes the wait)."""
        self.spin_once(getattr(timeout_sec, 'timeout', timeout_sec))

    def _call(self, callback: Callable[..., Any], *args: Any) -> None:
        if inspect.iscoroutinefunction(callback):
            self.create_task(callback, *args)
        else:
            callback(*args)

    @staticmethod
    async def _serve_async(srv: Any, request: Any, header: Any) -> None:
        response = await srv.callback(request, srv.srv_type.Response())
        srv.send_response(response, header)

    def _run_tasks(self) -> None:
        """Run rclpy tasks (coroutines, futures' done-callbacks) that are ready."""
        if not self._tasks:
            return
        with self._tasks_lock:
            tasks = list(self._tasks)
        for task, _, _ in tasks:
            if not task.executing() and not task.done():
                task()
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done() and not t[0].cancelled()]


# --------------------------------------------------------------------------------------------
# the start-up check of the internals LeanExecutor reads


class _Kind(NamedTuple):
    test: Callable[[Any], bool]
    text: str


_Check = tuple[str, Callable[[], Any], _Kind]  # what is looked up, how, and what it should be


_CALLABLE = _Kind(callable, 'callable')
_LIST = _Kind(lambda v: isinstance(v, list), 'a list')
_BOOL = _Kind(lambda v: isinstance(v, bool), 'a bool')
_INT = _Kind(lambda v: isinstance(v, int), 'an int')
_CLASS = _Kind(inspect.isclass, 'a class')
_PROPERTY = _Kind(lambda v: isinstance(v, property), 'a property')
_LOCK = _Kind(lambda v: all(callable(getattr(v, m, None))
                            for m in ('acquire', 'release', '__enter__', '__exit__')), 'a lock')
_HANDLE = _Kind(lambda v: all(callable(getattr(v, m, None)) for m in ('__enter__', '__exit__')),
                'a handle (a context manager)')
_ENUM_MEMBER = _Kind(lambda v: isinstance(v, Enum), 'an Enum member')
_CONTEXT = _Kind(lambda v: isinstance(v, Context), 'an rclpy Context')
_GUARD = _Kind(lambda v: isinstance(v, GuardCondition), 'a GuardCondition')


def _kind_of(value: Any) -> str:
    return f'a {type(value).__name__}'


def _problem(label: str, get: Callable[[], Any], kind: _Kind) -> Optional[str]:
    """What is wrong with ``get()`` (named ``label``), or None when it is of ``kind``."""
    try:
        value = get()
    except (AttributeError, KeyError, IndexError, TypeError) as exc:
        return f'{label} is missing ({type(exc).__name__}: {exc})'
    if not kind.test(value):
        return f'{label} is {_kind_of(value)}, not {kind.text}'
    return None


def _first(checks: Iterable[_Check]) -> Optional[str]:
    for label, get, kind in checks:
        problem = _problem(label, get, kind)
        if problem is not None:
            return problem
    return None


def _static_checks() -> Iterator[_Check]:
    """The classes' side: what LeanExecutor calls or reads on rclpy's classes and bindings."""
    b = _rclpy
    yield 'rclpy_implementation.WaitSet', lambda: b.WaitSet, _CLASS
    for name in ('add_subscription', 'add_timer', 'add_client', 'add_service',
                 'add_guard_condition', 'wait', 'is_ready'):
        yield f'rclpy_implementation.WaitSet.{name}', lambda n=name: getattr(b.WaitSet, n), \
            _CALLABLE
    for cls, name in (('Timer', 'is_timer_ready'), ('Timer', 'call_timer'),
                      ('Subscription', 'take_message'), ('Client', 'take_response'),
                      ('Service', 'service_take_request')):
        yield f'rclpy_implementation.{cls}.{name}', \
            lambda c=cls, n=name: getattr(getattr(b, c), n), _CALLABLE
    yield 'Subscription.CallbackType.MessageOnly', \
        lambda: Subscription.CallbackType.MessageOnly, _ENUM_MEMBER
    yield 'Node.waitables', lambda: inspect.getattr_static(Node, 'waitables'), _PROPERTY
    yield 'Future._set_executor', lambda: Future._set_executor, _CALLABLE
    yield 'Future.set_result', lambda: Future.set_result, _CALLABLE
    for name in ('executing', 'done', 'cancelled'):
        yield f'Task.{name}', lambda n=name: getattr(Task, n), _CALLABLE
    yield 'Client.get_pending_request', lambda: Client.get_pending_request, _CALLABLE
    yield 'Service.send_response', lambda: Service.send_response, _CALLABLE
    for name in ('create_task', 'get_nodes', 'add_node', 'remove_node', 'shutdown'):
        yield f'Executor.{name}', lambda n=name: getattr(Executor, n), _CALLABLE
    for name in ('num_subscriptions', 'num_guard_conditions', 'num_timers', 'num_clients',
                 'num_services', 'num_events'):
        yield f'NumberOfEntities().{name}', lambda n=name: getattr(NumberOfEntities(), n), _INT


def _executor_checks(ex: LeanExecutor) -> Iterator[_Check]:
    """The executor instance's side (set by rclpy's ``Executor.__init__``)."""
    yield 'Executor._context', lambda: ex._context, _CONTEXT
    yield 'Executor._context.handle', lambda: ex._context.handle, _HANDLE
    yield 'Executor._guard', lambda: ex._guard, _GUARD
    yield 'Executor._sigint_gc', lambda: ex._sigint_gc, _GUARD
    yield 'Executor._tasks', lambda: ex._tasks, _LIST
    yield 'Executor._tasks_lock', lambda: ex._tasks_lock, _LOCK
    yield 'Executor._is_shutdown', lambda: ex._is_shutdown, _BOOL


def _node_checks(node: Node, sub: Subscription, timer: Any,
                 guard: GuardCondition) -> Iterator[_Check]:
    """The probe node's side: its entity lists and what is read of its entities."""
    for name in ('_subscriptions', '_timers', '_clients', '_services', '_guards',
                 '_Node__waitables'):
        yield f'Node.{name}', lambda n=name: getattr(node, n), _LIST
    yield 'Node._subscriptions[-1]', lambda: node._subscriptions[-1], \
        _Kind(lambda v: v is sub, 'the subscription just created')
    yield 'Subscription._callback_type', lambda: sub._callback_type, \
        _Kind(lambda v: isinstance(v, Subscription.CallbackType), 'a Subscription.CallbackType')
    yield 'Subscription.raw', lambda: sub.raw, _BOOL
    for label, get in (('Subscription.msg_type', lambda: sub.msg_type),
                       ('Subscription.callback', lambda: sub.callback),
                       ('Timer.callback', lambda: timer.callback),
                       ('GuardCondition.callback', lambda: guard.callback)):
        yield label, get, _CALLABLE
    for label, get in (('Subscription.handle', lambda: sub.handle),
                       ('Timer.handle', lambda: timer.handle),
                       ('GuardCondition.handle', lambda: guard.handle)):
        yield label, get, _HANDLE
    yield 'Subscription.callback_group', lambda: sub.callback_group, \
        _Kind(lambda v: isinstance(v, CallbackGroup), 'a CallbackGroup')
    for w in node.waitables:
        for name in ('get_num_entities', 'add_to_wait_set', 'is_ready', 'take_data', 'execute',
                     '__enter__', '__exit__'):
            yield f'waitable {type(w).__name__}.{name}', lambda n=name, w=w: getattr(w, n), \
                _CALLABLE
        yield f'waitable {type(w).__name__}.get_num_entities()', w.get_num_entities, \
            _Kind(lambda v: isinstance(v, NumberOfEntities), 'a NumberOfEntities')


def _round_problem(context: Context) -> Optional[str]:
    """Probe node (no parameter services, no rosout), its entities checked, one spin round.

    The round serves a timer, a coroutine guard-condition callback (a task) and a subscription
    with its QoS-event waitables in the wait set.
    """
    from std_msgs.msg import Empty

    try:
        ex = LeanExecutor(context=context)
    except Exception as exc:
        return f'LeanExecutor() failed ({type(exc).__name__}: {exc})'
    node = None
    try:
        problem = _first(_executor_checks(ex))
        if problem is not None:
            return problem
        node = Node('_fts_executor_check', context=context, start_parameter_services=False,
                    enable_rosout=False)
        ran: list[str] = []

        async def on_guard() -> None:
            ran.append('guard')
        sub = node.create_subscription(Empty, '/_fts_executor_check', lambda _: None, 1)
        timer = node.create_timer(0.001, lambda: ran.append('timer'))
        guard = node.create_guard_condition(on_guard)
        problem = _first(_node_checks(node, sub, timer, guard))
        if problem is not None:
            return problem
        ex.add_node(node)
        guard.trigger()
        deadline = time.monotonic() + 5.0
        while len(set(ran)) < 2 and time.monotonic() < deadline:
            ex.spin_once(0.1)
        if len(set(ran)) < 2:
            return (f'a spin round of a probe node ran {sorted(set(ran)) or "nothing"} in 5 s, '
                    'not its timer and its guard condition')
        return None
    except Exception as exc:  # whatever a changed internal raises
        return f'a spin round of a probe node failed ({type(exc).__name__}: {exc})'
    finally:
        try:
            if node is not None:
                ex.remove_node(node)
                node.destroy_node()
            ex.shutdown(timeout_sec=0)
        except Exception:  # a half-made executor: nothing more to undo
            pass


def check_internals(*, context: Optional[Context] = None) -> Optional[str]:
    """What of rclpy's internals differs from what :class:`LeanExecutor` reads, or None.

    Each internal is looked up and its kind checked (a class, a list, a lock, a handle, a
    callable ...); then, when the ``context`` (default: rclpy's) is initialised, a probe node
    goes through one spin round (:func:`_round_problem`). Returns the first difference, named
    (e.g. ``'Subscription._callback_type is missing (AttributeError: ...)'``).
    """
    if _IMPORT_PROBLEM is not None:
        return _IMPORT_PROBLEM
    problem = _first(_static_checks())
    if problem is not None:
        return problem
    context = get_default_context() if context is None else context
    if not context.ok():
        return None  # structure only: no node can be made before rclpy.init
    return _round_problem(context)


def executor_kind(value: Optional[str] = None) -> ExecutorKind:
    """``value`` (default: ``FTS_EXECUTOR``, unset: lean) as an :class:`ExecutorKind`.

    :raises ValueError: naming the variable, its value and the ones allowed.
    """
    text = os.environ.get('FTS_EXECUTOR', ExecutorKind.LEAN.value) if value is None else value
    try:
        return ExecutorKind(text.strip().lower())
    except ValueError:
        allowed = ' or '.join(k.value for k in ExecutorKind)
        raise ValueError(f'FTS_EXECUTOR={text!r}: not an executor (use {allowed})') from None


_checked: dict[str, Optional[str]] = {}  # 'problem': the first check's result, once a process
_check_lock = threading.Lock()


def make_executor(*, context: Optional[Context] = None, logger: Any = None) -> Executor:
    """The executor ``FTS_EXECUTOR`` asks for (lean, the default, or single), for ``context``.

    lean is :class:`LeanExecutor` if :func:`check_internals` finds rclpy's internals as they
    were written against (checked on the first call of a process, after ``rclpy.init``);
    otherwise rclpy's ``SingleThreadedExecutor``, and one warning per process through
    ``logger`` (default: the ROS logger ``fts_aerial.executor``) names the internal. single is
    rclpy's ``SingleThreadedExecutor`` with no check.

    :raises ValueError: ``FTS_EXECUTOR`` is neither (the message names it).
    :raises RuntimeError: the context is not initialised (``rclpy.init`` first).
    """
    kind = executor_kind()
    context = get_default_context() if context is None else context
    if not context.ok():
        raise RuntimeError('make_executor: the rclpy context is not initialised '
                           '(call rclpy.init first)')
    if kind is ExecutorKind.SINGLE:
        return SingleThreadedExecutor(context=context)
    with _check_lock:
        first = 'problem' not in _checked
        if first:
            _checked['problem'] = check_internals(context=context)
        problem = _checked['problem']
    if problem is None:
        return LeanExecutor(context=context)
    if first:
        log = logger if logger is not None else rclpy.logging.get_logger('fts_aerial.executor')
        log.warning(
            f'rclpy differs from what LeanExecutor was written against: {problem}. Using '
            "rclpy's SingleThreadedExecutor instead, which costs latency on every callback "
            '(bench/bench_executor.py, bench/bench_live_latency.py --executors lean,single); '
            'FTS_EXECUTOR=single chooses it without this check.')
    return SingleThreadedExecutor(context=context)
