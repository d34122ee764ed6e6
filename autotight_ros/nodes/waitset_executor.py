"""A single-threaded rclpy executor with a cached wait set (``executor:=waitset``).

``rclpy.executors.SingleThreadedExecutor`` rebuilds, per ``spin_once``, the lists of every
subscription, timer, service, client, guard condition and waitable of every node, enters each
handle, allocates a new ``WaitSet``, waits, and then dispatches ONE ready entity through a
``Task`` wrapping a coroutine; the generator then comes back for the next ready entity. With a
node's ~20 entities that is most of the executor's per-message cost (docs/performance.md,
"Node"). :class:`WaitSetExecutor` keeps the same model -- one thread, every message taken from
the middleware's KEEP_LAST queue, so the backlog stays bounded by the QoS depth (the
EventsExecutor's C++ event queue has no bound) -- but:

- the entity lists and the ``WaitSet`` are built once and rebuilt only when the executor is
  woken (rclpy's nodes wake it on every create/destroy of an entity, ``Node._wake_executor``)
  or a node is added / removed;
- one wait serves every ready entity: each ready subscription is drained (up to
  ``MAX_TAKES_PER_WAIT`` messages, at most the QoS depth are queued), each message handed to its
  callback directly, without a ``Task`` (a coroutine callback still runs as a ``Task``);
- ready timers, services, clients, node guard conditions and waitables (QoS event handlers) are
  handled as rclpy does (the calls of ``Executor._take_*``).

Callback groups only order callbacks across threads; with one thread every callback already runs
alone, so they are not consulted. Tasks from :meth:`create_task` run first, as in rclpy.
"""

from __future__ import annotations

import inspect
from typing import Any

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.task import Task
from rclpy.utilities import timeout_sec_to_nsec

#: messages taken from one subscription per wait (a flood cannot keep one spin busy forever;
#: the KEEP_LAST depth bounds what is queued anyway)
MAX_TAKES_PER_WAIT = 64


class WaitSetExecutor(Executor):
    """Single-threaded executor reusing its wait set between spins (module docstring)."""

    def __init__(self, *, context: Any = None) -> None:
        super().__init__(context=context)
        self._dirty = True
        self._wait_set: Any = None
        self._subs: list = []
        self._timers: list = []
        self._services: list = []
        self._clients: list = []
        self._guards: list = []  # nodes' guard conditions
        self._waitables: list = []

    # -- entity bookkeeping ---------------------------------------------------------------------
    def add_node(self, node: Any) -> bool:
        added = super().add_node(node)
        self._dirty = True
        return added

    def remove_node(self, node: Any) -> None:
        super().remove_node(node)
        self._dirty = True

    def _rebuild(self) -> None:
        """Entity lists and a new wait set sized for them (rclpy's ``NumberOfEntities``)."""
        subs, timers, services, clients, guards, waitables = [], [], [], [], [], []
        for node in self.get_nodes():
            subs.extend(node.subscriptions)
            timers.extend(node.timers)
            services.extend(node.services)
            clients.extend(node.clients)
            guards.extend(node.guards)
            waitables.extend(node.waitables)
        n_events = 0
        n_subs, n_guards, n_timers = len(subs), len(guards) + 2, len(timers)
        n_clients, n_services = len(clients), len(services)
        for wt in waitables:
            count = wt.get_num_entities()
            n_subs += count.num_subscriptions
            n_guards += count.num_guard_conditions
            n_timers += count.num_timers
            n_clients += count.num_clients
            n_services += count.num_services
            n_events += count.num_events
        self._subs, self._timers, self._services = subs, timers, services
        self._clients, self._guards, self._waitables = clients, guards, waitables
        with self._context.handle:
            self._wait_set = _rclpy.WaitSet(
                n_subs, n_guards, n_timers, n_clients, n_services, n_events, self._context.handle
            )
        self._dirty = False

    def wake(self) -> None:
        """Wake a waiting spin (entities changed, a task was created, shutdown)."""
        self._dirty = True
        super().wake()

    # -- spinning -------------------------------------------------------------------------------
    def spin_once(self, timeout_sec: float | None = None) -> None:
        if self._is_shutdown:
            return
        if self._run_tasks():
            return
        if self._dirty or self._wait_set is None:
            self._rebuild()
        try:
            ws = self._filled()
        except InvalidHandle:  # destroyed since the last rebuild without a wake: rebuild now
            self._rebuild()
            ws = self._filled()
        ws.wait(timeout_sec_to_nsec(timeout_sec))
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        try:
            self._dispatch(ws)
        except InvalidHandle:
            # an entity was destroyed by a callback of this dispatch (the executor was woken, so
            # the next spin rebuilds the wait set without it); what is still ready is served then
            self._dirty = True

    def _filled(self) -> Any:
        """The cached wait set with every entity added again (rcl clears it after a wait)."""
        ws = self._wait_set
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        for tmr in self._timers:
            ws.add_timer(tmr.handle)
        for srv in self._services:
            ws.add_service(srv.handle)
        for cli in self._clients:
            ws.add_client(cli.handle)
        for gc in self._guards:
            ws.add_guard_condition(gc.handle)
        ws.add_guard_condition(self._guard.handle)
        ws.add_guard_condition(self._sigint_gc.handle)
        for wt in self._waitables:
            wt.add_to_wait_set(ws)
        return ws

    def spin_once_until_future_complete(self, future: Any, timeout_sec: Any = None) -> None:
        future.add_done_callback(lambda _: self.wake())
        self.spin_once(timeout_sec)

    def _run_tasks(self) -> bool:
        """Run the pending tasks (create_task, coroutine callbacks) once; whether any ran."""
        with self._tasks_lock:
            tasks = [t for t, _, _ in self._tasks if not t.executing() and not t.done()]
        for task in tasks:
            task()
        if tasks:
            with self._tasks_lock:
                self._tasks = [e for e in self._tasks if not (e[0].done() or e[0].cancelled())]
            for task in tasks:
                if task.done() and task.exception() is not None:
                    raise task.exception()
        return bool(tasks)

    def _dispatch(self, ws: Any) -> None:
        ready_timers = ws.get_ready_entities("timer")
        if ready_timers:
            for tmr in self._timers:
                if tmr.handle.pointer in ready_timers and tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    self._call(tmr.callback, ())
        ready_subs = ws.get_ready_entities("subscription")
        if ready_subs:
            for sub in self._subs:
                if sub.handle.pointer in ready_subs:
                    self._drain(sub)
        ready_guards = ws.get_ready_entities("guard_condition")
        if ready_guards:
            for gc in self._guards:
                if gc.handle.pointer in ready_guards and gc.callback is not None:
                    self._call(gc.callback, ())
        ready_services = ws.get_ready_entities("service")
        if ready_services:
            for srv in self._services:
                if srv.handle.pointer in ready_services:
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                    if header is not None:
                        response = srv.callback(request, srv.srv_type.Response())
                        srv.send_response(response, header)
        ready_clients = ws.get_ready_entities("client")
        if ready_clients:
            for cli in self._clients:
                if cli.handle.pointer in ready_clients:
                    self._take_response(cli)
        for wt in self._waitables:
            if wt.is_ready(ws):
                data = wt.take_data()
                for future in wt._futures:
                    future._set_executor(self)
                self._run_now(Task(wt.execute, (data,), executor=self))

    def _drain(self, sub: Any) -> None:
        """Take the queued messages of one ready subscription (bounded) into its callback."""
        with_info = sub._callback_type is not sub.CallbackType.MessageOnly
        for _ in range(MAX_TAKES_PER_WAIT):
            msg_info = sub.handle.take_message(sub.msg_type, sub.raw)
            if msg_info is None:
                return
            self._call(sub.callback, msg_info if with_info else (msg_info[0],))

    def _take_response(self, cli: Any) -> None:
        header, response = cli.handle.take_response(cli.srv_type.Response)
        if header is None:
            return
        try:
            future = cli.get_pending_request(header.request_id.sequence_number)
        except KeyError:  # the request was cancelled
            return
        future._set_executor(self)
        future.set_result(response)

    def _call(self, callback: Any, args: tuple) -> None:
        if inspect.iscoroutinefunction(callback):
            self._run_now(Task(callback, args, executor=self))
        else:
            callback(*args)

    def _run_now(self, task: Task) -> None:
        """Run a task one step now; one that awaits something stays queued for later spins."""
        task()
        if not task.done():
            with self._tasks_lock:
                self._tasks.append((task, None, None))
        elif task.exception() is not None:
            raise task.exception()
