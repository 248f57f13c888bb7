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
The recorder node: raw CDR of ROS topics into a crash-safe rosbag2.

Subscribes with ``raw=True`` to the topics asked for (all topics when none
are given) as soon as they appear in the graph, and writes the exact wire
bytes with :class:`~ballscrew_thermal.io.bag.BagWriter` (splits of
``split_s`` seconds, so a SIGKILL loses at most that much). The receive
time is the wall clock, as ``ros2 bag record`` does.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Iterable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ballscrew_thermal.core.errors import BagError
from ballscrew_thermal.io.bag import BagWriter
from ballscrew_thermal.nodes.messages import rclpy_type

DEPTH = 1000
DISCOVERY_PERIOD_S = 0.2
#: Graph topics never recorded unless named.
SKIPPED = ('/rosout', '/parameter_events')


def subscription_qos(infos: Iterable[Any]) -> QoSProfile:
    """Return a QoS matching every publisher: best effort if any is, latched if all are."""
    infos = list(infos)
    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                      for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        depth=DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder(Node):
    """Records topics raw into a :class:`BagWriter` that the caller opened."""

    def __init__(self, writer: BagWriter, topics: Iterable[str] | None = None,
                 node_name: str = 'recorder', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.writer = writer
        self.wanted = None if topics is None else set(topics)
        self.counts: dict[str, int] = {}
        self._refused: set[str] = set()
        self.create_timer(DISCOVERY_PERIOD_S, self.discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()

    def discover(self) -> None:
        """Subscribe to every wanted topic that has appeared."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.counts or topic in self._refused:
                continue
            if self.wanted is None and topic in SKIPPED:
                continue
            if self.wanted is not None and topic not in self.wanted:
                continue
            msgtype = types[0]
            try:
                cls = rclpy_type(msgtype)
                self.writer.add_topic(topic, msgtype)
            except (ImportError, AttributeError, ValueError, BagError) as err:
                self._refused.add(topic)
                self.get_logger().warning(f'not recording {topic} ({msgtype}): {err}')
                continue
            qos = subscription_qos(self.get_publishers_info_by_topic(topic))
            self.counts[topic] = 0
            self.create_subscription(cls, topic, functools.partial(self._on_message, topic),
                                     qos, raw=True)
            self.get_logger().info(f'recording {topic} ({msgtype})')

    def _on_message(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, time.time_ns(), data)
        self.counts[topic] += 1
