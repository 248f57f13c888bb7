# Copyright 2026 The ballscrew_thermal authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
How every node of the package runs: the Jazzy ``main()`` pattern, once.

Signals: rclpy's own handlers shut the context down from a thread of their
own the moment SIGINT or SIGTERM arrives (a publish in progress then fails
with "publisher's context is invalid", the last log lines with "Failed to
publish log message to rosout"), and SIGINT raises ``KeyboardInterrupt``
between any two statements. :class:`StopSignals` replaces them: a signal
only asks the spin loop to stop between two callbacks; the node then shuts
down on a valid context, at any moment of a run, with exit code 0.

:func:`spin_lean` is a lighter spin loop for a node with a fixed set of
entities (``thermal_model``): rclpy's ``SingleThreadedExecutor`` rebuilds its
wait set in Python and wraps every callback in a ``Task`` on each wake-up,
and waits on every entity of the node each time; at 100 wake-ups per second
that costs several per cent of a core of this machine before the node does
anything. This loop waits only on what needs an answer at once and polls
the rest (see :func:`spin_lean`). It uses rclpy internals, so it runs only
on the rclpy releases it was tested on (:data:`LEAN_TESTED_RCLPY`);
:func:`spin_node` falls back to ``SingleThreadedExecutor`` on any other,
with one warning.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import math
import signal
import sys
import threading
import time
from typing import Any, Callable, Collection, Iterable, NamedTuple, Sequence

import rclpy
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import HistoryPolicy
from rclpy.signals import SignalHandlerGuardCondition, SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities

from ballscrew_thermal.core.errors import ThermalModelError

#: What spin_lean polls (see there) is served at most this often [ns].
COLD_PERIOD_NS = 100_000_000
#: QoS events (an incompatible publisher, ...) only every this many polls (1 s).
EVENT_POLLS = 10
#: Longest wait of a spin loop between two looks at the stop request [s].
STOP_POLL_S = 0.1
#: rclpy releases spin_lean was tested on. It uses their internals (``_rclpy.WaitSet``,
#: ``Subscription._callback_type``, the entities' ``handle``), which a patch release may change.
LEAN_TESTED_RCLPY = ('7.1.5', '7.1.6')


class StopSignals:
    """
    SIGINT and SIGTERM as a request to stop, for the loop to check (a context manager).

    Installs Python handlers that only set :attr:`event`; leaving the
    ``with`` block restores the previous handlers. Outside the main thread
    it installs nothing (Python allows signal handlers only there).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.event = threading.Event()
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            self._old = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        self._old = {}

    def _handle(self, _signum: int, _frame: Any) -> None:
        self.event.set()

    def __call__(self) -> bool:
        """Return whether a stop was asked for."""
        return self.event.is_set()


#: Longest wait at shutdown for subscribers to acknowledge the last messages [s].
ACK_TIMEOUT_S = 5.0


def wait_for_acks(publishers: Iterable[Any], timeout_s: float = ACK_TIMEOUT_S) -> None:
    """
    Wait until reliable subscribers acknowledged every message (at most ``timeout_s`` in all).

    DDS sends asynchronously: a writer destroyed right after its last
    message can lose it. Best-effort publishers return at once.
    """
    end = time.monotonic() + timeout_s
    for pub in publishers:
        left = max(0.0, end - time.monotonic())
        pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def init_ros(args: Sequence[str] | None = None, **kwargs: Any) -> None:
    """``rclpy.init`` without rclpy's signal handlers (see :class:`StopSignals`)."""
    rclpy.init(args=list(args) if args is not None else None,
               signal_handler_options=SignalHandlerOptions.NO, **kwargs)


def spin_until_stopped(executor: Any, stopped: Callable[[], bool], done: Any = None) -> None:
    """Spin ``executor`` until ``stopped()``, the context ends or ``done`` completes."""
    context = executor.context
    while context.ok() and not stopped() and not (done is not None and done.done()):
        executor.spin_once(timeout_sec=STOP_POLL_S)


def rclpy_version() -> str:
    """Return the installed rclpy's version ('' when no distribution says it)."""
    for dist in ('rclpy', 'ros-rclpy'):  # a ROS install's egg-info; the PyPI wheel
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return ''


def lean_unsupported(version: str | None = None) -> str:
    """Return why :func:`spin_lean` must not run on this rclpy ('' when it may)."""
    version = rclpy_version() if version is None else version
    if version not in LEAN_TESTED_RCLPY:
        return (f'rclpy {version or "(version unknown)"} is not one of the releases the lean '
                f'spin loop was tested on ({", ".join(LEAN_TESTED_RCLPY)})')
    if not (hasattr(_rclpy, 'WaitSet') and hasattr(Subscription, 'CallbackType')):
        return f'rclpy {version} lacks the internals the lean spin loop uses'
    return ''


def spin_node(node: Any, stopped: Callable[[], bool], executor: Any = None,
              urgent_topics: Collection[str] | None = None) -> None:
    """
    Spin ``node`` with :func:`spin_lean`, or ``executor`` where this rclpy is not supported.

    On an rclpy release the lean loop was not tested on, the node logs one
    warning and is spun by ``executor`` (a new ``SingleThreadedExecutor``
    if None) until ``stopped()``. Raises ``ExternalShutdownException``
    when the context shuts down first, as :func:`spin_lean` does.
    """
    why = lean_unsupported()
    if not why:
        spin_lean(node, urgent_topics, stopped=stopped)
        return
    node.get_logger().warning(f'{why}: spinning with rclpy SingleThreadedExecutor instead '
                              '(about twice the CPU)')
    own = executor is None
    if own:
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
    try:
        spin_until_stopped(executor, stopped)
    finally:
        if own:
            executor.remove_node(node)
            executor.shutdown()
    if not stopped():
        raise ExternalShutdownException()


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None) -> int:
    """
    Init rclpy, build the node, spin it, shut down; return the exit code.

    The node may have a ``done`` future (spinning stops when it completes,
    its result is the exit code) and a ``close()`` method (run before
    ``destroy_node``, also after SIGINT or SIGTERM). A bad parameter
    (:class:`ThermalModelError`) prints ``ERROR: ...`` and returns 1. A node
    without ``done`` whose class sets ``LEAN_SPIN = True`` is spun by
    :func:`spin_lean` (with the node's ``URGENT_TOPICS``, if it has them)
    instead of ``SingleThreadedExecutor`` (on an rclpy release it was tested
    on, :func:`spin_node`). SIGINT and SIGTERM stop the spin
    between callbacks (:class:`StopSignals`): exit code 0, no error lines.
    """
    with StopSignals() as stop:
        try:
            init_ros(args)
        except Exception as err:  # rcl reports a bad --ros-args or params file this way
            print(f'ERROR: cannot start ROS: {err}', file=sys.stderr)
            return 1
        node = None
        code = 0
        executor = SingleThreadedExecutor()  # see docs/development.md; EventsExecutor spins idle
        try:
            node = factory()
            executor.add_node(node)
            done = getattr(node, 'done', None)
            if done is None and getattr(node, 'LEAN_SPIN', False):
                spin_node(node, stop, executor, getattr(node, 'URGENT_TOPICS', None))
            else:
                spin_until_stopped(executor, stop, done)
                code = done.result() if done is not None and done.done() else 0
        except ExternalShutdownException:
            pass
        except ThermalModelError as err:
            print(f'ERROR: {err}', file=sys.stderr)
            code = 1
        finally:
            if node is not None:
                close = getattr(node, 'close', None)
                if close is not None:
                    close()
                wait_for_acks(node.publishers)
                node.destroy_node()
            executor.shutdown()
            rclpy.try_shutdown()
    return int(code or 0)


def _run(result: Any) -> None:
    """Finish a callback's result: drive a coroutine to its end (no awaiting on futures)."""
    if inspect.iscoroutine(result):
        try:
            result.send(None)
        except StopIteration:
            return
        result.close()
        raise RuntimeError('spin_lean cannot run a callback that awaits')


def spin_lean(node: Any, urgent_topics: Collection[str] | None = None,
              stopped: Callable[[], bool] | None = None) -> None:
    """
    Spin one node until its context shuts down, waiting on as little as possible.

    Each entity in a wait set costs on every wait (rmw attaches and detaches
    it), and at 100 wake-ups per second that is most of a small node's CPU.
    So only the subscriptions of ``urgent_topics`` (default: all) and the
    SIGINT guard are waited on; timers on the steady clock set the wait's
    timeout instead of joining the wait set (other timers join it); the
    other subscriptions and the services (parameter requests) are polled
    every ``COLD_PERIOD_NS`` (up to half a period later or earlier, to
    share the wake-up of a steady timer, and before that timer's callback,
    which thus sees what the poll took), the waitables (QoS events: an
    incompatible publisher, a lost message) every ``EVENT_POLLS`` polls.
    A ready subscription is drained of at most its queue depth of messages
    (what it could hold at the wake-up), the subscriptions of one wake-up
    for at most ``COLD_PERIOD_NS`` (the next wake-up starting with the one
    after a subscription so cut short), and the stop request is looked at after
    every callback: publishers faster than the callbacks can neither starve
    the timers (late by about two periods at most: the urgent drain's and
    the poll's) nor hold off a stop. The
    steady timers' deadlines are read after each poll and each timer
    callback (a timer that an urgent subscription's callback resets or
    changes keeps its old deadline until then). The entity set is re-read
    when the node's counts change. Callbacks run in this thread, one at a
    time (callback groups are moot). Not supported:
    clients, guard conditions, coroutine callbacks that await. Returns when
    ``stopped()`` turns true (looked at least every ``COLD_PERIOD_NS`` and
    after every callback);
    raises ``ExternalShutdownException`` when the context is shut down, like
    ``executor.spin()``.
    """
    context = node.context
    stopped = stopped if stopped is not None else (lambda: False)
    sigint = SignalHandlerGuardCondition(context)
    try:
        while context.ok() and not stopped():
            _spin_entities(node, context, sigint, urgent_topics, stopped)
    finally:
        sigint.destroy()
    if not stopped():
        raise ExternalShutdownException()


def _counts(node: Any) -> tuple[int, ...]:
    return tuple(sum(1 for _ in group) for group in (
        node.subscriptions, node.timers, node.services, node.waitables, node.clients,
        node.guards))


class _Entities(NamedTuple):
    """The rcl handles of one wait set's entities, with what their dispatch needs."""

    subs: list[tuple[Any, Any, Any, bool, bool, Callable[..., Any], int]]
    timers: list[tuple[Any, Any, Callable[[], Any]]]
    services: list[tuple[Any, Any, Any]]
    waitables: list[Any]
    #: the subscription a dispatch starts with: the one after the last cut short
    turn: list[int]

    def wait_set(self, context: Any, guards: int = 0) -> Any:
        n = NumberOfEntities(len(self.subs), guards, len(self.timers), 0, len(self.services))
        for waitable in self.waitables:
            n += waitable.get_num_entities()
        return _rclpy.WaitSet(n.num_subscriptions, n.num_guard_conditions, n.num_timers,
                              n.num_clients, n.num_services, n.num_events, context.handle)

    def add_to(self, wait_set: Any) -> None:
        wait_set.clear_entities()
        for handle, *_ in self.subs:
            wait_set.add_subscription(handle)
        for handle, *_ in self.timers:
            wait_set.add_timer(handle)
        for handle, *_ in self.services:
            wait_set.add_service(handle)
        for waitable in self.waitables:
            waitable.add_to_wait_set(wait_set)

    def poll(self, wait_set: Any, stopped: Callable[[], bool],
             due_ns: float = math.inf) -> None:
        """Run the callbacks of what is ready now, without waiting."""
        if self.subs or self.timers or self.services or self.waitables:
            self.add_to(wait_set)
            wait_set.wait(0)
            self.dispatch(wait_set, stopped, due_ns)

    def dispatch(self, wait_set: Any, stopped: Callable[[], bool],
                 due_ns: float = math.inf) -> None:
        """
        Run the callbacks of what is ready in ``wait_set``.

        A subscription's draining ends at its depth; the subscriptions'
        at ``stopped()`` (then nothing else runs) or at ``due_ns``
        (monotonic). What is left keeps them ready for the next wait.
        """
        if self.timers:
            ready = wait_set.get_ready_entities('timer')
            _fire([t for t in self.timers if t[1] in ready])
        if self.subs:
            ready = wait_set.get_ready_entities('subscription')
            n = len(self.subs)
            for k in range(self.turn[0], self.turn[0] + n):
                sub = self.subs[k % n]
                if sub[1] in ready and not _drain(sub, stopped, due_ns):
                    # the others first next time: a flood on one starves none of them
                    self.turn[0] = (k + 1) % n
                    break
            if stopped():
                return
        if self.services:
            ready = wait_set.get_ready_entities('service')
            for handle, pointer, srv in self.services:
                if pointer in ready:
                    request, header = handle.service_take_request(srv.srv_type.Request)
                    if header is not None:
                        srv.send_response(srv.callback(request, srv.srv_type.Response()),
                                          header)
        for waitable in self.waitables:
            if waitable.is_ready(wait_set):
                _run(waitable.execute(waitable.take_data()))


#: Messages taken from a KEEP_ALL subscription per wake-up (it has no depth).
KEEP_ALL_BATCH = 1000


def _queue_depth(sub: Any) -> int:
    """Return how many messages one wake-up takes from ``sub``: its KEEP_LAST depth."""
    qos = sub.qos_profile
    if qos.history == HistoryPolicy.KEEP_ALL or qos.depth <= 0:
        return KEEP_ALL_BATCH
    return int(qos.depth)


def _drain(sub: tuple[Any, Any, Any, bool, bool, Callable[..., Any], int],
           stopped: Callable[[], bool], due_ns: float) -> bool:
    """Take up to a depth of messages; return False when stopped or at ``due_ns``."""
    handle, _, msg_type, raw, message_only, callback, depth = sub
    for _ in range(depth):
        if (taken := handle.take_message(msg_type, raw)) is None:
            return True
        _run(callback(taken[0]) if message_only else callback(*taken))
        if stopped() or time.monotonic_ns() >= due_ns:
            return False
    return True


def _fire(timers: list[tuple[Any, Any, Callable[[], Any]]]) -> None:
    for handle, _, callback in timers:
        if handle.is_timer_ready():
            handle.call_timer()
            _run(callback())


def _next_due_ns(timers: list[tuple[Any, Any, Callable[[], Any]]]) -> float:
    """Return when the first of the steady ``timers`` is due [monotonic ns] (inf: none)."""
    now = time.monotonic_ns()
    dues = [due for handle, *_ in timers
            if (due := handle.time_until_next_call()) is not None]
    return now + min(dues) if dues else math.inf


def _spin_entities(node: Any, context: Any, sigint: Any,
                   urgent_topics: Collection[str] | None, stopped: Callable[[], bool]) -> None:
    """Spin until the node's entity counts change (then the caller starts over)."""
    counts = _counts(node)
    if counts[4] or counts[5]:
        raise RuntimeError('spin_lean does not handle clients or guard conditions')
    hot, cold = _Entities([], [], [], [], [0]), _Entities([], [], [], [], [0])
    events = _Entities([], [], [], list(node.waitables), [0])
    for sub in node.subscriptions:
        urgent = urgent_topics is None or sub.topic_name in urgent_topics
        (hot if urgent else cold).subs.append((
            sub.handle, sub.handle.pointer, sub.msg_type, sub.raw,
            sub._callback_type is Subscription.CallbackType.MessageOnly, sub.callback,
            _queue_depth(sub)))
    steady = []
    for timer in node.timers:
        entry = (timer.handle, timer.handle.pointer, timer.callback)
        (steady if timer.clock.clock_type == ClockType.STEADY_TIME else hot.timers).append(entry)
    cold.services.extend((v.handle, v.handle.pointer, v) for v in node.services)
    handles = [e[0] for e in hot.subs + cold.subs + hot.timers + steady + cold.services]
    handles += [sigint.handle, context.handle]
    for handle in handles:
        handle.__enter__()
    for waitable in events.waitables:
        waitable.__enter__()
    try:
        hot_set, cold_set = hot.wait_set(context, guards=1), cold.wait_set(context)
        event_set = events.wait_set(context)
        next_cold = polls = 0
        next_due = _next_due_ns(steady)
        while context.ok() and not stopped():
            hot.add_to(hot_set)
            hot_set.add_guard_condition(sigint.handle)
            now = time.monotonic_ns()
            timeout = next_cold - now
            if next_due - now <= timeout + COLD_PERIOD_NS // 2:
                # a timer before the poll or soon after it: both in one wake-up
                timeout = int(next_due - now)
            hot_set.wait(max(timeout, 0))
            if not context.ok() or stopped():
                return
            hot.dispatch(hot_set, stopped, time.monotonic_ns() + COLD_PERIOD_NS)
            if stopped():
                return
            now = time.monotonic_ns()
            if now >= next_cold or now >= max(next_due, next_cold - COLD_PERIOD_NS // 2):
                # polled before the timers fire, so that they see what it took
                next_cold = now + COLD_PERIOD_NS
                cold.poll(cold_set, stopped, now + COLD_PERIOD_NS)
                if polls % EVENT_POLLS == 0:
                    events.poll(event_set, stopped)
                polls += 1
                if _counts(node) != counts:
                    return
                next_due = _next_due_ns(steady)  # a service may have set a new period
            if now >= next_due:
                _fire(steady)
                next_due = _next_due_ns(steady)
    finally:
        for waitable in events.waitables:
            waitable.__exit__(None, None, None)
        for handle in reversed(handles):
            handle.__exit__(None, None, None)
