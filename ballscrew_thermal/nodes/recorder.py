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
are given) as soon as they have a publisher in the graph, and writes the
exact wire bytes with :class:`~ballscrew_thermal.io.bag.BagWriter` (splits
of ``split_s`` seconds, so a SIGKILL loses at most that much). The receive
time is the middleware's reception time of each message.

Keeping up: the node is spun by
:func:`~ballscrew_thermal.nodes.runtime.spin_lean`, which drains every
ready subscription on each wake-up (rclpy's executor takes one message per
wait); each subscription holds ``depth`` messages (at 1200 Hz, 10000 are
8 s) while the process waits for a core; storage I/O happens in the
writer's own thread. What is lost anyway is counted per topic from the
publishers' sequence numbers (a topic with one publisher; with several the
numbers interleave and the topic's loss is reported as not counted), in
:meth:`Recorder.report`, on ``/diagnostics`` once a second, and in the
bag's ``custom_data`` (:meth:`Recorder.custom_data`).

QoS, as ``ros2 bag record`` on Jazzy: the subscription adapts to the
publishers found (best effort if any of them is, ``transient_local`` if all
of them are, so a latched message published before the recorder started is
recorded), and each topic's ``offered_qos_profiles`` in metadata.yaml (and
in the MCAP channels) lists the profiles of its publishers, so that
``play`` can offer them again. Publishers that appear later add their
profile; one whose QoS the subscription cannot match is logged.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Iterable, NamedTuple

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, LivelinessPolicy, qos_check_compatible, QoSCompatibility,
    QoSProfile, ReliabilityPolicy)
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)

from ballscrew_thermal.core.errors import BagError
from ballscrew_thermal.io.bag import BagWriter, qos_time_ns, RECORD_DEPTH
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.messages import rclpy_type
from ballscrew_thermal.twin.health import DiagStatus, missed, OK, WARN

DISCOVERY_PERIOD_S = 0.2
DIAGNOSTICS_PERIOD_S = 1.0
#: Graph topics never recorded unless named.
SKIPPED = ('/rosout', '/parameter_events')


def subscription_qos(infos: Iterable[Any], depth: int = RECORD_DEPTH) -> QoSProfile:
    """Return a QoS matching every publisher: best effort if any is, latched if all are."""
    infos = list(infos)
    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                      for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _qos_time(duration: Duration) -> QosTime:
    sec, nsec = divmod(max(0, int(duration.nanoseconds)), 10**9)
    return QosTime(sec, nsec)


def rosbags_qos(profile: QoSProfile) -> Qos:
    """
    Convert an rclpy QoS profile to the rosbags ``Qos`` a bag records.

    Parameters
    ----------
    profile
        For instance ``TopicEndpointInfo.qos_profile`` of a publisher
        (history ``unknown`` and depth 0: DDS discovery does not carry them).

    Returns
    -------
    Qos
        The same policies; infinite durations become ``RMW_DURATION_INFINITE``
        (9223372036 s 854775807 ns), as Jazzy's rosbag2 writes them.

    """
    return Qos(QosHistory[profile.history.name], profile.depth,
               QosReliability[profile.reliability.name], QosDurability[profile.durability.name],
               _qos_time(profile.deadline), _qos_time(profile.lifespan),
               QosLiveliness[profile.liveliness.name],
               _qos_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def rclpy_qos(qos: Qos) -> QoSProfile:
    """
    Convert a rosbags ``Qos`` (e.g. from :func:`~ballscrew_thermal.io.bag.playback_qos`).

    Parameters
    ----------
    qos
        The profile; its history must be ``keep_last``/``keep_all``/
        ``system_default``.

    Returns
    -------
    QoSProfile
        The rclpy profile.

    Raises
    ------
    ValueError
        A policy that rclpy does not know (``manual_by_node``, ``unknown``
        history) or an out-of-range value.

    """
    try:
        return QoSProfile(
            history=HistoryPolicy[qos.history.name], depth=qos.depth,
            reliability=ReliabilityPolicy[qos.reliability.name],
            durability=DurabilityPolicy[qos.durability.name],
            deadline=Duration(nanoseconds=qos_time_ns(qos.deadline)),
            lifespan=Duration(nanoseconds=qos_time_ns(qos.lifespan)),
            liveliness=LivelinessPolicy[qos.liveliness.name],
            liveliness_lease_duration=Duration(
                nanoseconds=qos_time_ns(qos.liveliness_lease_duration)),
            avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))
    except KeyError as err:
        msg = f'QoS policy {err.args[0].lower()} is not supported by rclpy'
        raise ValueError(msg) from None


class TopicTally(NamedTuple):
    """What the recorder did with one topic."""

    topic: str
    recorded: int
    lost: int | None       #: None: not counted (several publishers)
    publishers: int        #: most publishers the topic had at a time


class Recorder(Node):
    """
    Records topics raw into a :class:`BagWriter` that the caller opened.

    Spin it with :func:`~ballscrew_thermal.nodes.runtime.spin_lean`
    (``LEAN_SPIN``); ``depth`` is each subscription's queue depth.
    """

    LEAN_SPIN = True

    def __init__(self, writer: BagWriter, topics: Iterable[str] | None = None,
                 node_name: str = 'recorder', *, depth: int = RECORD_DEPTH,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.writer = writer
        self.wanted = None if topics is None else set(topics)
        self.depth = int(depth)
        self.counts: dict[str, int] = {}
        self.lost: dict[str, int] = {}
        self._last_sequence: dict[str, int | None] = {}
        self._subscription_qos: dict[str, QoSProfile] = {}
        self._publisher_gids: dict[str, set[bytes]] = {}
        self._most: dict[str, int] = {}  # most publishers a topic had at a time
        self._refused: set[str] = set()
        self._kit = messages.rclpy_kit()
        self._diagnostics = self.create_publisher(
            rclpy_type(messages.DIAGNOSTIC_ARRAY), '/diagnostics', 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD_S, self.discover, clock=steady)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady)
        self.discover()

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher; note new publishers' QoS."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._refused:
                continue
            if topic in self.counts:
                if self.count_publishers(topic) != len(self._publisher_gids[topic]):
                    self._update_publishers(topic)
                continue
            if self.wanted is None and topic in SKIPPED:
                continue
            if self.wanted is not None and topic not in self.wanted:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:  # only subscribers so far: wait for a publisher and its QoS
                continue
            msgtype = types[0]
            offered = [rosbags_qos(i.qos_profile) for i in infos]
            try:
                cls = rclpy_type(msgtype)
                self.writer.add_topic(topic, msgtype, offered_qos=offered)
            except (ImportError, AttributeError, ValueError, BagError) as err:
                self._refused.add(topic)
                self.get_logger().warning(f'not recording {topic} ({msgtype}): {err}')
                continue
            qos = subscription_qos(infos, self.depth)
            self.counts[topic] = 0
            self.lost[topic] = 0
            self._last_sequence[topic] = None
            self._subscription_qos[topic] = qos
            self._note_publishers(topic, {bytes(i.endpoint_gid) for i in infos})
            self.create_subscription(cls, topic, functools.partial(self._on_message, topic),
                                     qos, raw=True)
            self.get_logger().info(
                f'recording {topic} ({msgtype}, {qos.reliability.name.lower()}, '
                f'{qos.durability.name.lower()})')

    def _update_publishers(self, topic: str) -> None:
        """Record the QoS of publishers that appeared after the subscription."""
        infos = self.get_publishers_info_by_topic(topic)
        current = {bytes(i.endpoint_gid): i for i in infos}
        new = [info for gid, info in current.items() if gid not in self._publisher_gids[topic]]
        self._note_publishers(topic, set(current))
        known = self.writer.offered_qos(topic)
        offered = list(known)
        subscribed = self._subscription_qos[topic]
        for info in new:
            compatible, reason = qos_check_compatible(info.qos_profile, subscribed)
            if compatible == QoSCompatibility.ERROR:
                self.get_logger().warning(
                    f'a new publisher of {topic} ({info.node_namespace.rstrip("/")}/'
                    f'{info.node_name}) offers a QoS the recording subscription cannot '
                    f'match; its messages are not recorded: {reason}')
                continue
            qos = rosbags_qos(info.qos_profile)
            if qos not in offered:
                offered.append(qos)
        if len(offered) > len(known):
            self.writer.set_offered_qos(topic, offered)

    def _note_publishers(self, topic: str, gids: set[bytes]) -> None:
        self._publisher_gids[topic] = gids
        self._most[topic] = max(len(gids), self._most.get(topic, 0))

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        self.writer.write(topic, info.get('received_timestamp') or time.time_ns(), data)
        self.counts[topic] += 1
        sequence = info.get('publication_sequence_number')
        self.lost[topic] += missed(self._last_sequence[topic], sequence)
        self._last_sequence[topic] = sequence

    def drain(self) -> int:
        """Record every message already queued (when stopping); return how many."""
        count = 0
        for sub in self.subscriptions:
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                    sub.callback(*taken)
                    count += 1
        return count

    def report(self) -> list[TopicTally]:
        """Per topic: recorded, lost on the way (None: not counted), most publishers at once."""
        return [TopicTally(topic, count, None if self._most[topic] > 1 else self.lost[topic],
                           self._most[topic])
                for topic, count in sorted(self.counts.items())]

    def custom_data(self) -> dict[str, str]:
        """Return the bag's ``custom_data`` entries: totals and per-topic losses."""
        tallies = self.report()
        lost = {t.topic: t.lost for t in tallies if t.lost}
        return {
            'recorder.recorded': str(sum(t.recorded for t in tallies)),
            'recorder.lost': str(sum(lost.values())),
            'recorder.lost_by_topic': ', '.join(f'{k}: {v}' for k, v in lost.items()),
            'recorder.not_counted': ', '.join(t.topic for t in tallies if t.lost is None),
        }

    def statuses(self) -> list[DiagStatus]:
        """Return the ``/diagnostics`` status: WARN once any message was lost."""
        tallies = self.report()
        lost = sum(t.lost or 0 for t in tallies)
        recorded = sum(t.recorded for t in tallies)
        level, text = (WARN, f'{lost} messages lost of {recorded + lost}') if lost else \
            (OK, f'{recorded} messages recorded, none lost')
        values = [('bag', str(self.writer.path)), ('recorded', str(recorded)),
                  ('lost', str(lost))]
        for t in tallies:
            values.append((f'{t.topic} recorded', str(t.recorded)))
            values.append((f'{t.topic} lost', 'not counted' if t.lost is None else str(t.lost)))
        return [DiagStatus(level, f'{self.get_name()}: recording', text, tuple(values))]

    def publish_diagnostics(self) -> None:
        """Publish :meth:`statuses` on ``/diagnostics``."""
        now = self.get_clock().now().nanoseconds * 1e-9
        self._diagnostics.publish(messages.diagnostic_array(self._kit, now, self.statuses(),
                                                            hardware_id='recorder'))
