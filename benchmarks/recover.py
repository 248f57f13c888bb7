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
What ``recover`` salvages from a cut MCAP file: ``python -m benchmarks.recover``.

Writes ``--messages`` Temperature messages into a one-file MCAP bag, cuts the
file at ``--cut`` of its length (summary, footer and the chunks after the cut
gone, as a killed writer leaves it), runs :func:`recover_bag` and prints how
many messages it salvaged and how long it took.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time
from typing import Sequence

from ballscrew_thermal.commands.argtypes import positive_int
from ballscrew_thermal.io.bag import BagWriter, jazzy_typestore, read_bag, recover_bag

from benchmarks import make_parser, run

TEMPERATURE = 'sensor_msgs/msg/Temperature'


def cut_and_recover(folder: Path, messages: int, cut: float) -> dict[str, float]:
    """Write, cut and recover one bag in ``folder``; return the figures."""
    types = jazzy_typestore().types
    bag = folder / 'bag'
    with BagWriter(bag, split_s=1e9) as writer:
        writer.add_topic('/axis/temperature/nut', TEMPERATURE)
        for k in range(messages):
            stamp_ns = 10**18 + k * 10**7
            header = types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](
                    sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id='nut')
            writer.write('/axis/temperature/nut', stamp_ns,
                         types[TEMPERATURE](header=header, temperature=20.0 + 1e-4 * k,
                                            variance=0.0))
    (storage,) = bag.glob('*.mcap')
    data = storage.read_bytes()
    storage.write_bytes(data[:int(len(data) * cut)])
    t0 = time.perf_counter()
    recover_bag(bag)
    seconds = time.perf_counter() - t0
    salvaged = sum(1 for _ in read_bag(bag, raw=True))
    return {'messages': messages, 'file_bytes': len(data), 'cut_at_bytes': int(len(data) * cut),
            'salvaged': salvaged, 'recover_s': round(seconds, 2)}


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.recover``."""
    p = make_parser('recover',
                    'Write a one-file MCAP bag, cut it as a killed writer would, recover it '
                    'and print how many messages were salvaged.', '--messages 100000 --cut 0.75')
    p.add_argument('--messages', type=positive_int, default=100000,
                   help='Temperature messages written (100000)')
    p.add_argument('--cut', type=float, default=0.75,
                   help='fraction of the file kept (0.75)')
    return p


def cmd_recover(args: argparse.Namespace) -> int:
    """Print the figures as ``key: value`` lines."""
    with tempfile.TemporaryDirectory(prefix='recover-bench-') as folder:
        for key, value in cut_and_recover(Path(folder), args.messages, args.cut).items():
            print(f'{key}: {value}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m benchmarks.recover``; return the exit code."""
    return run(build_parser(), cmd_recover, argv)


if __name__ == '__main__':
    sys.exit(main())
