"""A single-threaded executor with a short path from a wake-up to the callback.

rclpy's ``SingleThreadedExecutor`` rebuilds its entity lists through generators, wraps every
callback in a coroutine ``Task`` and checks every QoS-event waitable of every publisher and
subscription after every wake-up. On this 2-core machine that is about 0.6 ms per callback, the
largest part of a hop in the live graph (``bench/bench_executor.py`` measures the two side by
side). :class:`LeanExecutor` keeps rclpy's semantics where the nodes rely on them:

- one wait set per ``spin_once``; a ready subscription gives one message per wake-up, and ready
  entities run in the order rclpy runs them: timers, then subscriptions in creation order (the
  estimator relies on this), guard conditions, clients, services, waitables;
- timers, subscriptions (also ``raw``), services, clients with their futures, guard conditions,
  and waitables (QoS events, looked at ten times a second) are all served; coroutine callbacks
  and ``create_task`` run as rclpy tasks;
- the entity lists are rebuilt only when a node's entities change;
- SIGINT/SIGTERM and ``shutdown()`` wake the wait, ``spin()`` then ends as rclpy's does
  (``ExternalShutdownException`` when the context was shut down).

Everything runs on the calling thread, so callback groups have nothing to exclude. The
executor uses rclpy's own bindings (``rclpy.impl.implementation_singleton``) as rclpy's executor
does; :func:`make_executor` falls back to rclpy's executor
(``FTS_EXECUTOR=single``) should a future rclpy change them.
"""

from __future__ import annotations

import inspect
import os
import time
from typing import Any, Callable, Optional

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, ShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

__all__ = ['LeanExecutor', 'NeverExecutes', 'make_executor']

NS = 1_000_000_000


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

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait for work (at most ``timeout_sec``; None: forever) and execute what is ready."""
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

            for tmr in ready_timers:
                # is_timer_ready: rclpy's workaround for a cancelled timer reported ready
                if tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    self._call(tmr.callback)
            for sub in ready_subs:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    continue
                if sub._callback_type is sub.CallbackType.MessageOnly:
                    self._call(sub.callback, taken[0])
                else:
                    self._call(sub.callback, *taken)
            for gc in ready_guards:
                if gc is not self._guard and gc is not self._sigint_gc and \
                        gc.callback is not None:
                    self._call(gc.callback)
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
            for srv in ready_services:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is None:
                    continue
                if inspect.iscoroutinefunction(srv.callback):
                    self.create_task(self._serve_async, srv, request, header)
                else:
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
            for w in ready_waitables:
                data = w.take_data()
                self.create_task(w.execute, data)
        finally:
            for h in reversed(entered):
                h.__exit__(None, None, None)
        self._run_tasks()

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


def make_executor() -> Any:
    """Choose the executor: ``FTS_EXECUTOR`` = lean (default), single or events.

    lean is :class:`fts_aerial.nodes.executor.LeanExecutor`; single is rclpy's
    SingleThreadedExecutor; events is rclpy's experimental C++ events executor, which has less
    overhead still but is not usable with the Jazzy wheels (its ROS-clock timers never fire and
    the graph passed no messages under it).
    """
    kind = os.environ.get('FTS_EXECUTOR', 'lean')
    if kind == 'lean':
        return LeanExecutor()
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except (ImportError, AttributeError):
            pass
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()
