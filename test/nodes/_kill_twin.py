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
Helper process of test_buffer.py: a twin buffering its inputs until killed.

Usage: ``python _kill_twin.py BUFFER_DIR``. Feeds the twin CDR JointStates at
200 Hz and nut temperatures at 10 Hz, as the node's callbacks do; prints
``ready``, then the receive stamp [ns] of each message given.
"""

from __future__ import annotations

import sys
import time

from ballscrew_thermal.io.bag import cdr
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin


def main() -> None:
    """Feed the twin forever."""
    twin = Twin(TwinParams(dx_m=0.01, buffer_dir=sys.argv[1], observer='off'))
    assert twin.buffer is not None
    twin.buffer.writer.split_s = 0.2
    print('ready', flush=True)
    k = 0
    while True:
        now = time.time_ns()
        sec, nsec = divmod(now, 10**9)
        twin.on_joint_state_cdr(cdr.joint_state(sec, nsec, '', ['x'], [0.1 + 1e-5 * k], [0.0]),
                                now * 1e-9)
        print(now, flush=True)
        if k % 20 == 0:
            twin.on_temperature_cdr('nut', cdr.temperature(sec, nsec, 'nut', 20.0 + 1e-3 * k),
                                    (now + 1) * 1e-9)
            print(now + 1, flush=True)
        k += 1
        time.sleep(0.005)


if __name__ == '__main__':
    main()
