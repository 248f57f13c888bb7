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
The recorder counts what it loses: a burst larger than its queue, in-process.

The recorder is not spun while a publisher sends a burst into a queue of 5
messages, so most of the burst is overwritten; whatever the machine's
speed, the bag holds some and the recorder counts the rest, exactly, in its
report, its ``/diagnostics`` status and the bag's ``custom_data``.
"""

from __future__ import annotations

import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64
import yaml

from ballscrew_thermal.io.bag import BagWriter, read_bag
from ballscrew_thermal.nodes.recorder import Recorder
from ballscrew_thermal.nodes.twin import missed

TOPIC = '/recorder_test/data'
BURST = 500


def test_missed_counts_gaps_of_one_publisher():
    assert [missed(None, 5), missed(4, 5), missed(4, 9), missed(9, 2), missed(3, None),
            missed(0, 7)] == [0, 0, 4, 0, 0, 0]


def test_a_burst_larger_than_the_queue_is_counted_as_lost(tmp_path):
    context = rclpy.Context()
    rclpy.init(context=context)
    writer = BagWriter(tmp_path / 'bag', split_s=0.2)
    writer.start()
    try:
        src = rclpy.create_node('burst_source', context=context)
        pub = src.create_publisher(Float64, TOPIC, BURST)
        rec = Recorder(writer, [TOPIC], depth=5, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(src)
        executor.add_node(rec)

        def spin(until, timeout_s=10.0):
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and not until():
                executor.spin_once(timeout_sec=0.02)
            return until()

        assert spin(lambda: pub.get_subscription_count() > 0)
        pub.publish(Float64(data=0.0))
        assert spin(lambda: rec.counts.get(TOPIC) == 1)
        for k in range(1, BURST):  # nobody takes: the queue of 5 is overwritten
            pub.publish(Float64(data=float(k)))
        assert spin(lambda: rec.counts[TOPIC] + rec.lost[TOPIC] == BURST)
        (tally,) = rec.report()
        (status,) = rec.statuses()
        custom = rec.custom_data()
        for key, value in custom.items():
            writer.set_custom_data(key, value)
        executor.shutdown()
        rec.destroy_node()
        src.destroy_node()
    finally:
        writer.close()
        rclpy.try_shutdown(context=context)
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
        'recorder.lost_by_topic': f'{TOPIC}: {tally.lost}', 'recorder.not_counted': ''}
