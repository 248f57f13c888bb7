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
spin_lean in-process: what it waits on, what it polls, and that it stops.

The lean node runs in its own rclpy context on a thread; the test talks to
it from a second context, as another process would.
"""

from __future__ import annotations

import contextlib
import threading
import time

import pytest
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from ballscrew_thermal.nodes import runtime
from ballscrew_thermal.nodes.runtime import COLD_PERIOD_NS, spin_lean


class Spun:
    """The lean node spun by spin_lean on a thread; how the spin ended."""

    def __init__(self, node, context) -> None:
        self.node, self.context = node, context
        self.thread: threading.Thread | None = None
        self.outcome: list[BaseException] = []

    def start(self, **kwargs) -> None:
        def run():
            try:
                spin_lean(self.node, **kwargs)
            except BaseException as err:  # the thread's end is part of the tests
                self.outcome.append(err)

        self.thread = threading.Thread(target=run)
        self.thread.start()

    def stop(self) -> None:
        """Shut the lean context down (SIGTERM does the same) and join the spin thread."""
        rclpy.try_shutdown(context=self.context)
        if self.thread is not None:
            self.thread.join(10.0)
            assert not self.thread.is_alive()


@pytest.fixture
def lean_and_peer():
    """Make a lean node and a peer node, each in its own context, as two processes would be."""
    lean_ctx, peer_ctx = rclpy.Context(), rclpy.Context()
    rclpy.init(context=lean_ctx)
    rclpy.init(context=peer_ctx)
    lean = rclpy.create_node('lean', context=lean_ctx)
    peer = rclpy.create_node('peer', context=peer_ctx)
    spun = Spun(lean, lean_ctx)
    try:
        yield lean, peer, spun
    finally:
        spun.stop()
        peer.destroy_node()
        rclpy.try_shutdown(context=peer_ctx)
        lean.destroy_node()


@pytest.mark.timing  # a latency and timer rates
def test_spin_lean_serves_urgent_polled_timers_and_parameters(lean_and_peer):
    lean, peer, spun = lean_and_peer
    peer_ctx = peer.context
    lean.declare_parameter('gain', 2.5)
    echo = lean.create_publisher(Float64, '/lean/echo', 100)
    slow_got: list[float] = []
    lean.create_subscription(Float64, '/lean/urgent', echo.publish, 100)
    lean.create_subscription(Float64, '/lean/slow', lambda m: slow_got.append(m.data), 100)
    ticks = {'steady': 0, 'ros': 0}

    def tick(kind: str):
        ticks[kind] += 1

    lean.create_timer(0.02, lambda: tick('steady'), clock=Clock(clock_type=ClockType.STEADY_TIME))
    lean.create_timer(0.05, lambda: tick('ros'))  # ROS clock: in the wait set
    spun.start(urgent_topics=['/lean/urgent'])
    executor = SingleThreadedExecutor(context=peer_ctx)
    executor.add_node(peer)
    urgent = peer.create_publisher(Float64, '/lean/urgent', 100)
    slow = peer.create_publisher(Float64, '/lean/slow', 100)
    latency: list[float] = []
    sent: dict[float, float] = {}
    peer.create_subscription(
        Float64, '/lean/echo', lambda m: latency.append(time.monotonic() - sent[m.data]), 100)

    def spin_until(cond, seconds=10.0):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not cond():
            executor.spin_once(timeout_sec=0.01)
        return cond()

    assert spin_until(lambda: urgent.get_subscription_count() and echo.get_subscription_count()
                      and slow.get_subscription_count())
    start = dict(ticks)
    t_start = time.monotonic()
    for k in range(20):
        sent[float(k)] = time.monotonic()
        urgent.publish(Float64(data=float(k)))
        slow.publish(Float64(data=float(k)))
        spin_until(lambda: len(latency) > k, 2.0)
    assert len(latency) == 20
    # waited on, not polled: answered far sooner than a poll period
    assert sorted(latency)[10] < 0.2 * COLD_PERIOD_NS * 1e-9
    assert spin_until(lambda: len(slow_got) == 20, 2.0)  # polled: all there
    client = AsyncParameterClient(peer, 'lean')
    assert client.wait_for_services(5.0)
    future = client.get_parameters(['gain'])
    assert spin_until(future.done, 5.0)
    assert future.result().values[0].double_value == 2.5
    spin_until(lambda: False, 0.5)
    elapsed = time.monotonic() - t_start
    steady = ticks['steady'] - start['steady']
    ros = ticks['ros'] - start['ros']
    assert 0.5 * elapsed / 0.02 <= steady <= elapsed / 0.02 + 2
    assert 0.5 * elapsed / 0.05 <= ros <= elapsed / 0.05 + 2
    spun.stop()
    assert len(spun.outcome) == 1 and isinstance(spun.outcome[0], ExternalShutdownException)


def test_spin_lean_still_reports_an_incompatible_publisher(lean_and_peer):
    """The QoS events are polled (every EVENT_POLLS polls), not lost."""
    lean, peer, spun = lean_and_peer
    events: list[object] = []
    lean.create_subscription(
        Float64, '/lean/qos', lambda m: None,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=events.append))
    spun.start()
    start = time.monotonic()
    peer.create_publisher(Float64, '/lean/qos', QoSProfile(
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    while not events and time.monotonic() < start + 10.0:
        time.sleep(0.05)
    assert events, 'no incompatible-QoS event within 10 s'
    assert events[0].total_count >= 1


def test_another_rclpy_release_falls_back_to_the_stock_executor(lean_and_peer, monkeypatch):
    """An rclpy the lean loop was not tested on: one warning, and the executor serves the node."""
    assert runtime.lean_unsupported() == ''  # the installed release is a tested one
    assert 'not one of the releases' in runtime.lean_unsupported('7.1.99')
    monkeypatch.setattr(runtime, 'rclpy_version', lambda: '7.1.99')

    def refuse(*args, **kwargs):
        raise AssertionError('spin_lean ran on an untested rclpy')

    monkeypatch.setattr(runtime, 'spin_lean', refuse)
    lean, peer, _ = lean_and_peer
    warnings: list[str] = []

    class Logger:
        def warning(self, text: str) -> None:
            warnings.append(text)

    lean.get_logger = Logger
    got: list[float] = []
    lean.create_subscription(Float64, '/lean/fallback', lambda m: got.append(m.data), 10)
    stop = threading.Event()
    outcome: list[BaseException] = []

    def run():
        try:
            runtime.spin_node(lean, stop.is_set)
        except BaseException as err:  # the thread's end is part of the test
            outcome.append(err)

    thread = threading.Thread(target=run)
    thread.start()
    try:
        pub = peer.create_publisher(Float64, '/lean/fallback', 10)
        end = time.monotonic() + 10.0
        while not pub.get_subscription_count() and time.monotonic() < end:
            time.sleep(0.01)
        for k in range(5):
            pub.publish(Float64(data=float(k)))
        while len(got) < 5 and time.monotonic() < end + 10.0:
            time.sleep(0.01)
    finally:
        stop.set()
        thread.join(10.0)
    assert not thread.is_alive() and outcome == []
    assert got == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert len(warnings) == 1 and 'rclpy 7.1.99' in warnings[0]
    assert 'SingleThreadedExecutor' in warnings[0]


@contextlib.contextmanager
def _flooding(publisher):  # noqa: ANN001, ANN202
    """Publish 0, 1, 2, ... on ``publisher`` every millisecond while inside."""
    on = threading.Event()
    on.set()

    def publish():  # noqa: ANN202
        k = 0.0
        while on.is_set():
            publisher.publish(Float64(data=k))
            k += 1.0
            time.sleep(0.001)

    sender = threading.Thread(target=publish)
    sender.start()
    try:
        yield
    finally:
        on.clear()
        sender.join()


@pytest.mark.parametrize('urgent', [True, False])
def test_spin_lean_serves_every_subscription_beside_a_flood(lean_and_peer, urgent):
    """A flood on the first subscription of a wait set does not starve the next one."""
    lean, peer, spun = lean_and_peer
    flooded: list[float] = []
    trickled: list[float] = []

    def slow(msg):  # 5 ms a message: a queue of 50 takes 250 ms, more than a poll period
        flooded.append(msg.data)
        time.sleep(0.005)

    lean.create_subscription(Float64, '/lean/flood', slow, 50)  # first in the wait set
    lean.create_subscription(Float64, '/lean/trickle', lambda m: trickled.append(m.data), 10)
    stop = threading.Event()
    topics = ['/lean/flood', '/lean/trickle'] if urgent else []
    spun.start(urgent_topics=topics, stopped=stop.is_set)
    flood = peer.create_publisher(Float64, '/lean/flood', 50)
    trickle = peer.create_publisher(Float64, '/lean/trickle', 10)
    end = time.monotonic() + 10.0
    while (flood.get_subscription_count() == 0 or trickle.get_subscription_count() == 0) \
            and time.monotonic() < end:
        time.sleep(0.01)
    with _flooding(flood):
        time.sleep(0.5)  # the flood fills its queue
        for k in range(20):  # one every 50 ms, while the flood goes on
            trickle.publish(Float64(data=float(k)))
            time.sleep(0.05)
        time.sleep(0.3)
        served = len(trickled)
    stop.set()
    assert len(flooded) > 20, 'the flood did not reach its callback'
    # each wake-up that cuts the flood short starts with the trickle next time: all 20
    # arrive, in order (a wait set always starting with the flood would serve none)
    assert served == 20 and trickled == [float(k) for k in range(20)]


@pytest.mark.parametrize('urgent', [True, False])
def test_spin_lean_stops_and_keeps_its_timers_under_a_flood(lean_and_peer, urgent):
    """A publisher faster than the callback neither holds off a stop nor starves a timer."""
    lean, peer, spun = lean_and_peer
    taken: list[float] = []

    def slow(msg):  # 5 ms a message; the flood sends one every 1 ms or faster
        taken.append(msg.data)
        time.sleep(0.005)

    lean.create_subscription(Float64, '/lean/flood', slow, 50)
    ticks: list[float] = []
    lean.create_timer(0.05, lambda: ticks.append(time.monotonic()),
                      clock=Clock(clock_type=ClockType.STEADY_TIME))
    stop = threading.Event()
    spun.start(urgent_topics=['/lean/flood'] if urgent else [], stopped=stop.is_set)
    flood = peer.create_publisher(Float64, '/lean/flood', 50)
    end = time.monotonic() + 10.0
    while flood.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.01)
    with _flooding(flood):
        time.sleep(0.5)  # the flood reaches the queue
        first, t_first = len(ticks), time.monotonic()
        time.sleep(1.5)
        assert len(taken) > 20, 'the flood did not reach the callback'
        flood_ticks, flood_s = len(ticks) - first, time.monotonic() - t_first
        stop.set()
        asked = time.monotonic()
        spun.thread.join(5.0)
        stopped_after = time.monotonic() - asked
    assert not spun.thread.is_alive(), 'spin_lean did not stop while the flood went on'
    assert stopped_after < 0.5
    assert spun.outcome == []  # a stop request, not a shutdown
    # a wake-up drains for COLD_PERIOD_NS at most: the 50-ms timer fires about every
    # 100-150 ms of the flood (a drain to the end of the flood would starve it)
    assert flood_ticks >= 0.3 * flood_s / (COLD_PERIOD_NS * 1e-9)
