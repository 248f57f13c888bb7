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

QoS: the first subscription of a topic adapts to the publishers found, as
``ros2 bag record`` on Jazzy does (best effort if any of them is,
``transient_local`` if all of them are, so a latched message published
before the recorder started is recorded). Every publisher is received,
whatever it offers and whenever it appears: one that no subscription of
the topic matches (a best-effort one under a reliable subscription, a
volatile one under a transient-local one), or a transient-local one with
only volatile subscriptions (its latched messages would be missed), gets
a further subscription with its own reliability and durability, at once
on the incompatible-QoS event or at the next graph poll. A message that
reaches the recorder through two subscriptions is written once (the same
source timestamp and publication sequence number). Each topic's
``offered_qos_profiles`` in metadata.yaml (and in the MCAP channels) lists
the profiles of all its publishers seen, so that ``play`` can offer them
again. A publisher no subscription could match would be counted
(``unmatched``; none is known to exist).
"""

from __future__ import annotations

import collections
import functools
import time
from typing import Any, Iterable, NamedTuple

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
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


def covers(subscription: QoSProfile, publisher: QoSProfile) -> bool:
    """Return whether a subscription receives everything a publisher offers (latched too)."""
    compatible, _ = qos_check_compatible(publisher, subscription)
    if compatible == QoSCompatibility.ERROR:
        return False
    return (publisher.durability != DurabilityPolicy.TRANSIENT_LOCAL
            or subscription.durability == DurabilityPolicy.TRANSIENT_LOCAL)


class TopicTally(NamedTuple):
    """What the recorder did with one topic."""

    topic: str
    recorded: int
    lost: int | None       #: None: not counted (several publishers)
    publishers: int        #: most publishers the topic had at a time
    subscriptions: int = 1  #: subscriptions it took to receive every publisher
    unmatched: int = 0     #: publishers no subscription matches (their messages are lost)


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
        self._subscription_qos: dict[str, list[QoSProfile]] = {}
        self._seen: dict[str, tuple[collections.deque[Any], set[Any]]] = {}
        self.duplicates: dict[str, int] = {}    #: messages that came through two subscriptions
        self.incompatible_events: dict[str, int] = {}
        self.unmatched: dict[str, int] = {}
        self._publisher_gids: dict[str, set[bytes]] = {}
        self._most: dict[str, int] = {}  # most publishers a topic had at a time
        self._refused: set[str] = set()
        self._types: dict[str, tuple[Any, str]] = {}  # message class and type name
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
            self.counts[topic] = 0
            self.lost[topic] = 0
            self.duplicates[topic] = 0
            self.incompatible_events[topic] = 0
            self.unmatched[topic] = 0
            self._last_sequence[topic] = None
            self._subscription_qos[topic] = []
            self._seen[topic] = (collections.deque(), set())
            self._types[topic] = (cls, msgtype)
            self._note_publishers(topic, {bytes(i.endpoint_gid) for i in infos})
            self._subscribe(topic, subscription_qos(infos, self.depth))
            self._cover(topic, infos)

    def _subscribe(self, topic: str, qos: QoSProfile) -> None:
        """Add a subscription of ``qos`` to a topic (raw CDR, incompatible events counted)."""
        again = bool(self._subscription_qos[topic])
        self._subscription_qos[topic].append(qos)
        self.create_subscription(
            self._types[topic][0], topic, functools.partial(self._on_message, topic), qos,
            raw=True, event_callbacks=SubscriptionEventCallbacks(
                incompatible_qos=functools.partial(self._on_incompatible, topic)))
        self.get_logger().info(
            f'recording {topic} ({self._types[topic][1]}, {qos.reliability.name.lower()}, '
            f'{qos.durability.name.lower()})'
            + (': a further subscription, for a publisher the others do not fully receive'
               if again else ''))

    def _cover(self, topic: str, infos: Iterable[Any]) -> None:
        """Subscribe again for each publisher that no subscription of the topic covers."""
        for info in infos:
            if not any(covers(qos, info.qos_profile) for qos in self._subscription_qos[topic]):
                self._subscribe(topic, subscription_qos([info], self.depth))
        self.unmatched[topic] = sum(
            not any(qos_check_compatible(i.qos_profile, qos)[0] != QoSCompatibility.ERROR
                    for qos in self._subscription_qos[topic])
            for i in self.get_publishers_info_by_topic(topic))

    def _on_incompatible(self, topic: str, event: Any) -> None:
        """Take an incompatible-QoS event: subscribe for the publisher at once."""
        self.incompatible_events[topic] += event.total_count_change or 1
        self._update_publishers(topic)

    def _update_publishers(self, topic: str) -> None:
        """Receive and record the QoS of publishers that appeared after the subscription."""
        infos = self.get_publishers_info_by_topic(topic)
        current = {bytes(i.endpoint_gid): i for i in infos}
        new = [info for gid, info in current.items() if gid not in self._publisher_gids[topic]]
        self._note_publishers(topic, set(current))
        self._cover(topic, new)
        known = self.writer.offered_qos(topic)
        offered = list(known)
        for info in new:
            qos = rosbags_qos(info.qos_profile)
            if qos not in offered:
                offered.append(qos)
        if len(offered) > len(known):
            self.writer.set_offered_qos(topic, offered)

    def _note_publishers(self, topic: str, gids: set[bytes]) -> None:
        self._publisher_gids[topic] = gids
        self._most[topic] = max(len(gids), self._most.get(topic, 0))

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        if len(self._subscription_qos[topic]) > 1 and self._again(topic, info):
            self.duplicates[topic] += 1
            return
        self.writer.write(topic, info.get('received_timestamp') or time.time_ns(), data)
        self.counts[topic] += 1
        sequence = info.get('publication_sequence_number')
        self.lost[topic] += missed(self._last_sequence[topic], sequence)
        self._last_sequence[topic] = sequence

    def _again(self, topic: str, info: dict[str, Any]) -> bool:
        """Return whether a message already came through another subscription of its topic."""
        key = (info.get('source_timestamp'), info.get('publication_sequence_number'))
        order, seen = self._seen[topic]
        if key in seen:
            return True
        seen.add(key)
        order.append(key)
        # a copy arrives at most a full queue of every subscription later
        if len(order) > self.depth * len(self._subscription_qos[topic]):
            seen.discard(order.popleft())
        return False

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
                           self._most[topic], len(self._subscription_qos[topic]),
                           self.unmatched[topic])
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
            'recorder.unmatched_publishers': ', '.join(
                f'{t.topic}: {t.unmatched}' for t in tallies if t.unmatched),
        }

    def statuses(self) -> list[DiagStatus]:
        """Return the ``/diagnostics`` status: WARN once any message was lost."""
        tallies = self.report()
        lost = sum(t.lost or 0 for t in tallies)
        recorded = sum(t.recorded for t in tallies)
        unmatched = sum(t.unmatched for t in tallies)
        level, text = (WARN, f'{lost} messages lost of {recorded + lost}') if lost else \
            (OK, f'{recorded} messages recorded, none lost')
        if unmatched:
            level, text = WARN, f'{text}; {unmatched} publishers not received (QoS)'
        values = [('bag', str(self.writer.path)), ('recorded', str(recorded)),
                  ('lost', str(lost)), ('unmatched_publishers', str(unmatched))]
        for t in tallies:
            values.append((f'{t.topic} recorded', str(t.recorded)))
            values.append((f'{t.topic} lost', 'not counted' if t.lost is None else str(t.lost)))
            if t.subscriptions > 1:
                values.append((f'{t.topic} subscriptions', str(t.subscriptions)))
        return [DiagStatus(level, f'{self.get_name()}: recording', text, tuple(values))]

    def publish_diagnostics(self) -> None:
        """Publish :meth:`statuses` on ``/diagnostics``."""
        now = self.get_clock().now().nanoseconds * 1e-9
        self._diagnostics.publish(messages.diagnostic_array(self._kit, now, self.statuses(),
                                                            hardware_id='recorder'))
