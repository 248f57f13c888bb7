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
Helper process of test_bag.py: write a bag until killed.

Usage: ``python _kill_writer.py BAG STORAGE [MERGE_EVERY]``. Prints ``ready`` once the
bag is open, then ``<stamp_ns>`` after every message written; the stamps
are wall-clock times (``time.time_ns()``), used both as receive time and
as ``header.stamp``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ballscrew_thermal.io.bag import BagWriter, jazzy_typestore


def main() -> None:
    """Write JointState at 200 Hz and a Temperature at 10 Hz forever."""
    bag, storage = sys.argv[1], sys.argv[2]
    merge_every = int(sys.argv[3]) if len(sys.argv) > 3 else 60
    ts = jazzy_typestore()
    joint_state = ts.types['sensor_msgs/msg/JointState']
    temperature = ts.types['sensor_msgs/msg/Temperature']
    header = ts.types['std_msgs/msg/Header']
    stamp = ts.types['builtin_interfaces/msg/Time']
    with BagWriter(bag, storage=storage, merge_every=merge_every) as writer:
        writer.add_topic('/axis/joint_states', 'sensor_msgs/msg/JointState')
        writer.add_topic('/axis/temperature/nut', 'sensor_msgs/msg/Temperature')
        print('ready', flush=True)
        k = 0
        while True:
            now = time.time_ns()
            hdr = header(stamp=stamp(sec=now // 10**9, nanosec=now % 10**9), frame_id='')
            msg = joint_state(header=hdr, name=['x'], position=np.array([k * 1e-4]),
                              velocity=np.array([0.02]), effort=np.array([], dtype=float))
            writer.write('/axis/joint_states', now, msg)
            print(now, flush=True)
            if k % 20 == 0:
                hdr = header(stamp=stamp(sec=now // 10**9, nanosec=now % 10**9),
                             frame_id='nut')
                writer.write('/axis/temperature/nut', now + 1,
                             temperature(header=hdr, temperature=20.0 + k * 1e-3, variance=0.0))
                print(now + 1, flush=True)
            k += 1
            time.sleep(0.005)


if __name__ == '__main__':
    main()
