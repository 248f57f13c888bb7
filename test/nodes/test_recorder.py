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
The recorder in-process: what it loses is counted; later publishers add their QoS.

The recorder is not spun while a publisher sends a burst into a queue of 5
messages, so most of the burst is overwritten; whatever the machine's
speed, the bag holds some and the recorder counts the rest, exactly, in its
report, its ``/diagnostics`` status and the bag's ``custom_data``.
"""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64
import yaml

from ballscrew_thermal.cli import main as cli_main
from ballscrew_thermal.io.bag import BagReader, BagWriter, jazzy_typestore, read_bag
from ballscrew_thermal.nodes.process import child_env
from ballscrew_thermal.nodes.recorder import Recorder
from ballscrew_thermal.twin.health import missed

TOPIC = '/recorder_test/data'
BURST = 500
INFINITE = QosTime(9223372036, 854775807)


def test_missed_counts_gaps_of_one_publisher():
    assert [missed(None, 5), missed(4, 5), missed(4, 9), missed(9, 2), missed(3, None),
            missed(0, 7)] == [0, 0, 4, 0, 0, 0]


class InProcess:
    """A source node and a :class:`Recorder` in one rclpy context, spun by hand."""

    def __init__(self, bag: Path, topics: list[str], **kwargs) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.writer = BagWriter(bag, split_s=0.2)
        self.writer.start()
        self.src = rclpy.create_node('recorder_source', context=self.context)
        self.rec = Recorder(self.writer, topics, context=self.context, **kwargs)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.src)
        self.executor.add_node(self.rec)

    def spin(self, until, timeout_s: float = 10.0) -> bool:
        """Spin until ``until()`` holds (at most ``timeout_s``); return whether it does."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not until():
            self.executor.spin_once(timeout_sec=0.02)
        return until()

    def close(self) -> None:
        """Destroy the nodes, close the bag, shut the context down."""
        self.executor.shutdown()
        self.rec.destroy_node()
        self.src.destroy_node()
        self.writer.close()
        rclpy.try_shutdown(context=self.context)


def test_a_burst_larger_than_the_queue_is_counted_as_lost(tmp_path):
    run = InProcess(tmp_path / 'bag', [TOPIC], depth=5)
    try:
        rec, spin = run.rec, run.spin
        pub = run.src.create_publisher(Float64, TOPIC, BURST)
        assert spin(lambda: pub.get_subscription_count() > 0)
        pub.publish(Float64(data=0.0))
        assert spin(lambda: rec.counts.get(TOPIC) == 1)
        for k in range(1, BURST):  # nobody takes: the queue of 5 is overwritten
            pub.publish(Float64(data=float(k)))
        assert spin(lambda: rec.counts[TOPIC] + rec.lost[TOPIC] == BURST)
        (tally,) = rec.report()
        (status,) = rec.statuses()
        for key, value in rec.custom_data().items():
            run.writer.set_custom_data(key, value)
    finally:
        run.close()
    print(tally, status.message)
    assert tally.recorded + tally.lost == BURST
    assert 2 <= tally.recorded <= BURST - 5
    values = dict(status.values)
    assert status.level == 1  # WARN
    assert status.message == f'{tally.lost} messages lost of {BURST}'
    assert values[f'{TOPIC} lost'] == str(tally.lost)
    data = [m.data.data for m in read_bag(tmp_path / 'bag')]
    assert len(data) == tally.recorded and data[0] == 0.0 and data[-1] == BURST - 1.0
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['custom_data'] == {
        'recorder.recorded': str(tally.recorded), 'recorder.lost': str(tally.lost),
        'recorder.lost_by_topic': f'{TOPIC}: {tally.lost}', 'recorder.not_counted': '',
        'recorder.unmatched_publishers': ''}


def test_recorder_receives_later_publishers_whatever_their_qos(tmp_path):
    """Publishers appearing later add their profile; a best-effort one is subscribed for."""
    run = InProcess(tmp_path / 'bag', [TOPIC])
    try:
        rec, spin, src = run.rec, run.spin, run.src
        first = src.create_publisher(Float64, TOPIC, 10)
        assert spin(lambda: first.get_subscription_count() > 0)
        second = src.create_publisher(Float64, TOPIC, QoSProfile(
            depth=10, lifespan=Duration(seconds=5)))
        third = src.create_publisher(Float64, TOPIC, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        assert spin(lambda: second.get_subscription_count() > 0
                    and third.get_subscription_count() > 0
                    and len(rec._publisher_gids[TOPIC]) == 3)
        for k, pub in enumerate((first, second, third)):
            pub.publish(Float64(data=float(k)))
        # the reliable ones reach both subscriptions: written once
        assert spin(lambda: rec.counts[TOPIC] == 3 and rec.duplicates[TOPIC] == 2)
        offered = list(rec.writer.offered_qos(TOPIC))
        (tally,) = rec.report()
        custom = rec.custom_data()
    finally:
        run.close()
    assert [q.lifespan for q in offered] == [INFINITE, QosTime(5, 0), INFINITE]
    assert [q.reliability.name for q in offered] == ['RELIABLE', 'RELIABLE', 'BEST_EFFORT']
    assert BagReader(tmp_path / 'bag').offered_qos(TOPIC) == tuple(offered)
    assert sorted(m.data.data for m in read_bag(tmp_path / 'bag')) == [0.0, 1.0, 2.0]
    assert tally.lost is None and tally.publishers == 3  # several publishers: not counted
    assert tally.subscriptions == 2 and tally.unmatched == 0
    assert custom['recorder.unmatched_publishers'] == ''


def test_a_latched_publisher_appearing_later_is_recorded_with_its_latched_message(tmp_path):
    """A transient-local publisher after a volatile one: its message from before is kept."""
    run = InProcess(tmp_path / 'bag', [TOPIC])
    try:
        rec, spin, src = run.rec, run.spin, run.src
        live = src.create_publisher(Float64, TOPIC, 10)
        assert spin(lambda: live.get_subscription_count() > 0)
        latched = src.create_publisher(Float64, TOPIC, QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(Float64(data=7.0))  # before the recorder has seen the publisher
        assert spin(lambda: rec.counts[TOPIC] == 1)
        live.publish(Float64(data=8.0))
        assert spin(lambda: rec.counts[TOPIC] == 2 and len(rec._subscription_qos[TOPIC]) == 2)
        (tally,) = rec.report()
    finally:
        run.close()
    # 7.0 came through the transient-local subscription (history) and maybe, when the volatile
    # one matched before the publication, through that one too: written once either way
    assert [m.data.data for m in read_bag(tmp_path / 'bag')] == [7.0, 8.0]
    assert tally.subscriptions == 2 and tally.unmatched == 0


def bag_message_count(bag: Path) -> int:
    """Return the messages metadata.yaml of a bag being written lists (0 before a split)."""
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    except (OSError, yaml.YAMLError):
        return 0
    return int((info or {}).get('rosbag2_bagfile_information', {}).get('message_count', 0))


def read_all_ways(bag: Path, topic: str) -> dict[str, list[float]]:
    """Return the values of ``topic`` as rosbags' Reader, AnyReader and mcap read the bag."""
    store = jazzy_typestore()
    out: dict[str, list[float]] = {}
    with Reader(bag) as reader:
        out['Reader'] = [store.deserialize_cdr(d, c.msgtype).data
                         for c, _, d in reader.messages() if c.topic == topic]
    with AnyReader([bag], default_typestore=store) as reader:
        out['AnyReader'] = [reader.deserialize(d, c.msgtype).data for c, _, d in
                            reader.messages([c for c in reader.connections if c.topic == topic])]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    out['mcap'] = []
    for name in info['relative_file_paths']:
        with (bag / name).open('rb') as stream:
            out['mcap'] += [m.data for _, _, _, m in make_reader(
                stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                    topics=[topic])]
    return {k: sorted(v) for k, v in out.items()}


@pytest.mark.parametrize('stop', ['sigint', 'sigkill'])
def test_record_process_takes_a_best_effort_publisher_appearing_later(tmp_path, stop):
    """
    A reliable publisher, then a best-effort one: 20 of 20 in every reader.

    ``ballscrew-thermal record`` as a process, stopped cleanly or killed
    (then ``recover``); the bag is read with rosbags' Reader and AnyReader
    and with mcap.
    """
    bag = tmp_path / 'bag'
    topic = '/recorder_qos/data'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'record', '-o', str(bag), topic,
         '--split', '0.2'], env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    src = rclpy.create_node('qos_change_source', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(src)

    def spin_until(condition, timeout_s: float = 30.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not condition():
            executor.spin_once(timeout_sec=0.02)
        return bool(condition())

    try:
        reliable = src.create_publisher(Float64, topic, 10)
        assert spin_until(lambda: reliable.get_subscription_count() > 0)
        for k in range(10):
            reliable.publish(Float64(data=float(k)))
        assert spin_until(lambda: bag_message_count(bag) == 10)
        best_effort = src.create_publisher(Float64, topic, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        # the recorder subscribes again for it: wait until that subscription matched
        assert spin_until(lambda: best_effort.get_subscription_count() > 0)
        for k in range(10, 20):
            best_effort.publish(Float64(data=float(k)))
        assert spin_until(lambda: bag_message_count(bag) == 20)
        if stop == 'sigint':
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=60)
            assert proc.returncode == 0, out
            assert 'recorded 20 messages' in out
        else:
            proc.kill()
            proc.communicate(timeout=60)
            assert cli_main(['recover', str(bag)]) == 0
    finally:
        executor.shutdown()
        src.destroy_node()
        rclpy.try_shutdown(context=context)
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert read_all_ways(bag, topic) == {
        name: [float(k) for k in range(20)] for name in ('Reader', 'AnyReader', 'mcap')}
    reliabilities = [q.reliability.name for q in BagReader(bag).offered_qos(topic)]
    assert reliabilities == ['RELIABLE', 'BEST_EFFORT']
