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

:func:`spin_lean` is a lighter spin loop for a node with a fixed set of
entities (``thermal_model``): rclpy's ``SingleThreadedExecutor`` rebuilds its
wait set in Python and wraps every callback in a ``Task`` on each wake-up,
which at 100 wake-ups per second costs ~4 % of a core of this machine before
the node does anything; this loop keeps one wait set, drains every ready
subscription, and calls the callbacks directly (about a third of that).
"""

from __future__ import annotations

import inspect
import sys
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities

from ballscrew_thermal.core.errors import ThermalModelError


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None) -> int:
    """
    Init rclpy, build the node, spin it, shut down; return the exit code.

    The node may have a ``done`` future (spinning stops when it completes,
    its result is the exit code) and a ``close()`` method (run before
    ``destroy_node``, also after SIGINT or SIGTERM). A bad parameter
    (:class:`ThermalModelError`) prints ``ERROR: ...`` and returns 1. A node
    without ``done`` whose class sets ``LEAN_SPIN = True`` is spun by
    :func:`spin_lean` instead of ``SingleThreadedExecutor.spin``.
    """
    try:
        rclpy.init(args=list(args) if args is not None else None)
    except Exception as err:  # rcl reports a bad --ros-args or params file this way
        print(f'ERROR: cannot start ROS: {err}', file=sys.stderr)
        return 1
    node = None
    code = 0
    executor = SingleThreadedExecutor()  # see ROS_WHEELS.md; EventsExecutor spins idle
    try:
        node = factory()
        executor.add_node(node)
        done = getattr(node, 'done', None)
        if done is None and getattr(node, 'LEAN_SPIN', False):
            spin_lean(node)
        elif done is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(done)
            code = done.result() if done.done() else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ThermalModelError as err:
        print(f'ERROR: {err}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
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


def spin_lean(node: Any) -> None:
    """
    Spin one node until its context shuts down, with one wait set.

    Handles the node's subscriptions (every ready one is drained: all its
    queued messages per wake-up), timers, services and waitables (the QoS
    event handlers); the entity set is re-read when the node's counts change.
    Callbacks run in this thread, one at a time (callback groups are moot).
    Not supported: clients, guard conditions, coroutine callbacks that await.
    Raises ``ExternalShutdownException`` when the context is shut down
    (SIGTERM), ``KeyboardInterrupt`` on SIGINT, like ``executor.spin()``.
    """
    context = node.context
    sigint = SignalHandlerGuardCondition(context)
    try:
        while context.ok():
            _spin_entities(node, context, sigint)
    finally:
        sigint.destroy()
    raise ExternalShutdownException()


def _counts(node: Any) -> tuple[int, ...]:
    return tuple(sum(1 for _ in group) for group in (
        node.subscriptions, node.timers, node.services, node.waitables, node.clients,
        node.guards))


def _spin_entities(node: Any, context: Any, sigint: Any) -> None:
    counts = _counts(node)
    if counts[4] or counts[5]:
        raise RuntimeError('spin_lean does not handle clients or guard conditions')
    subs = [(s.handle, s.handle.pointer, s.msg_type, s.raw,
             s._callback_type is Subscription.CallbackType.MessageOnly, s.callback)
            for s in node.subscriptions]
    timers = [(t.handle, t.handle.pointer, t.callback) for t in node.timers]
    services = [(v.handle, v.handle.pointer, v) for v in node.services]
    waitables = list(node.waitables)
    n = NumberOfEntities(len(subs), 1, len(timers), 0, len(services))
    for waitable in waitables:
        n += waitable.get_num_entities()
    handles = [h for h, *_ in subs + timers + services] + [sigint.handle, context.handle]
    for handle in handles:
        handle.__enter__()
    for waitable in waitables:
        waitable.__enter__()
    try:
        wait_set = _rclpy.WaitSet(n.num_subscriptions, n.num_guard_conditions,
                                  n.num_timers, n.num_clients, n.num_services,
                                  n.num_events, context.handle)
        while context.ok():
            wait_set.clear_entities()
            for handle, *_ in subs:
                wait_set.add_subscription(handle)
            for handle, *_ in timers:
                wait_set.add_timer(handle)
            for handle, *_ in services:
                wait_set.add_service(handle)
            wait_set.add_guard_condition(sigint.handle)
            for waitable in waitables:
                waitable.add_to_wait_set(wait_set)
            wait_set.wait(-1)
            if not context.ok():
                return
            ready = wait_set.get_ready_entities('timer')
            for handle, pointer, callback in timers:
                if pointer in ready and handle.is_timer_ready():
                    handle.call_timer()
                    _run(callback())
            ready = wait_set.get_ready_entities('subscription')
            for handle, pointer, msg_type, raw, message_only, callback in subs:
                if pointer in ready:
                    while (taken := handle.take_message(msg_type, raw)) is not None:
                        _run(callback(taken[0]) if message_only else callback(*taken))
            ready = wait_set.get_ready_entities('service')
            for handle, pointer, srv in services:
                if pointer in ready:
                    request, header = handle.service_take_request(srv.srv_type.Request)
                    if header is not None:
                        srv.send_response(srv.callback(request, srv.srv_type.Response()),
                                          header)
            for waitable in waitables:
                if waitable.is_ready(wait_set):
                    data = waitable.take_data()
                    _run(waitable.execute(data))
            if _counts(node) != counts:
                return
    finally:
        for waitable in waitables:
            waitable.__exit__(None, None, None)
        for handle in reversed(handles):
            handle.__exit__(None, None, None)
