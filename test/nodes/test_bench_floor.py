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
The compiled floor of ``benchmarks.node``: it builds here and answers as it claims.

Its CPU figure is only worth quoting if it does the work the node does: one
Float64 with the right bytes per JointState, none lost, the other inputs
taken and dropped, nothing answered once detached.
"""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64

from benchmarks.node import build_floor_responder, load_floor_responder

VALUE = 1.25e-6


def test_compiled_floor_answers_each_message_with_its_value(tmp_path) -> None:
    """50 JointStates get 50 offsets of the given value; 5 temperatures are taken; then none."""
    responder = load_floor_responder(build_floor_responder(tmp_path))
    floor_ctx, peer_ctx = rclpy.Context(), rclpy.Context()
    rclpy.init(context=floor_ctx)
    rclpy.init(context=peer_ctx)
    floor = rclpy.create_node('floor', context=floor_ctx)
    peer = rclpy.create_node('peer', context=peer_ctx)
    executor = SingleThreadedExecutor(context=peer_ctx)
    executor.add_node(peer)
    answers: list[float] = []

    def spin(until, timeout_s: float = 10.0) -> bool:
        end = time.monotonic() + timeout_s
        while not until() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        return until()

    try:
        joint = floor.create_subscription(JointState, '/j', lambda m: None, 100, raw=True)
        temp = floor.create_subscription(Temperature, '/t', lambda m: None, 100, raw=True)
        # a history as deep as the burst: a reliable writer that keeps the last 10 drops
        # older answers the loaded reader has not acknowledged yet
        offset = floor.create_publisher(Float64, '/o', 100)
        responder.attach(joint.handle.pointer, offset.handle.pointer, VALUE)
        responder.attach(temp.handle.pointer)
        joint_pub = peer.create_publisher(JointState, '/j', 100)
        temp_pub = peer.create_publisher(Temperature, '/t', 100)
        peer.create_subscription(Float64, '/o', lambda m: answers.append(m.data), 100)
        assert spin(lambda: joint_pub.get_subscription_count() == 1
                    and temp_pub.get_subscription_count() == 1
                    and offset.get_subscription_count() == 1)
        for k in range(50):
            joint_pub.publish(JointState(name=['x'], position=[0.01 * k]))
            if k % 10 == 0:
                temp_pub.publish(Temperature(temperature=20.0))
            executor.spin_once(timeout_sec=0.002)
        assert spin(lambda: len(answers) >= 50)
        # acknowledged: in the floor's queues, so its callback has taken them
        assert temp_pub.wait_for_all_acked(Duration(seconds=10))
        assert joint_pub.wait_for_all_acked(Duration(seconds=10))
        assert answers == [VALUE] * 50
        assert responder.detach_all() == 55
        joint_pub.publish(JointState(name=['x'], position=[0.0]))
        spin(lambda: False, 0.3)
        assert len(answers) == 50
    finally:
        responder.detach_all()
        peer.destroy_node()
        floor.destroy_node()
        rclpy.try_shutdown(context=peer_ctx)
        rclpy.try_shutdown(context=floor_ctx)


def test_floor_build_failures_say_why(tmp_path, monkeypatch) -> None:
    """No rcl headers, or a compiler error: a RuntimeError saying which (bench: not measured)."""
    from benchmarks import node as bench

    broken = tmp_path / 'floor_responder.c'
    broken.write_text('#include <rcl/rcl.h>\nint broken(void) { return }\n')
    monkeypatch.setattr(bench, 'FLOOR_SOURCE', broken)
    with pytest.raises(RuntimeError, match='cannot compile floor_responder.c: .*error'):
        build_floor_responder(tmp_path)
    monkeypatch.setattr(bench, 'ros_prefixes', lambda: [])
    with pytest.raises(RuntimeError, match='no rcl headers under'):
        build_floor_responder(tmp_path)
