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
Rosbag2 I/O: the one package that reads and writes bags (rosbags 0.11; no rclpy).

:mod:`~ballscrew_thermal.io.bag.writer` writes bags that survive a kill,
:mod:`~ballscrew_thermal.io.bag.reader` reads them,
:mod:`~ballscrew_thermal.io.bag.qos` holds the recorded QoS and what ``play``
offers, :mod:`~ballscrew_thermal.io.bag.recover` makes a killed recording
readable again. Bags are version 9 with the ``Stores.ROS2_JAZZY`` typestore;
the design is in ``docs/bags.md``.
"""

from ballscrew_thermal.io.bag.qos import (
    DEFAULT_PLAY_QOS, parse_offered_qos, PLAY_DEPTH, playback_qos, qos_time_ns)
from ballscrew_thermal.io.bag.reader import (
    BagMessage, BagReader, damaged_message_error, read_bag)
from ballscrew_thermal.io.bag.recover import recover_bag
from ballscrew_thermal.io.bag.writer import (
    BagWriter, jazzy_typestore, RECORD_DEPTH, STORAGE_SUFFIX, UNREADABLE_DIR, WRITING_DIR)

__all__ = [
    'BagMessage', 'BagReader', 'BagWriter', 'damaged_message_error', 'DEFAULT_PLAY_QOS',
    'jazzy_typestore', 'parse_offered_qos', 'PLAY_DEPTH', 'playback_qos', 'qos_time_ns',
    'read_bag', 'RECORD_DEPTH', 'recover_bag', 'STORAGE_SUFFIX', 'UNREADABLE_DIR',
    'WRITING_DIR',
]
