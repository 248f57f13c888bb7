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
How fast ``replay`` runs over a 3.5-h data set: ``python -m benchmarks.replay``.

Makes the data set with ``plant --condition 2`` (12600 s: JointState at 5 Hz,
five temperatures at 1 Hz) unless ``--dataset`` names one, then runs
``ballscrew-thermal replay`` on it as a user does (a process of its own,
start-up included) with the default outputs and with ``--profile-rate-hz``,
the variants taking turns ``--repeat`` times, and prints one JSON object:
wall and CPU seconds (the process and its threads), the real-time factor
(data-set seconds per wall second, and per CPU second, which other work on a
shared machine does not change; target >= 1000 with all outputs) and the
messages written, of each variant's fastest run. ``--package-root`` runs
another checkout's replay beside it (the figures before a change).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any, Sequence

from ballscrew_thermal.commands.argtypes import positive_float, positive_int
from ballscrew_thermal.core.errors import ThermalModelError
from ballscrew_thermal.io.dataset import load_dataset

from benchmarks import make_parser, package_env, run

#: Real-time factor the default outputs must reach.
TARGET_REALTIME_FACTOR = 1000.0
_COUNT = re.compile(r'^(/\S+): (\d+)$', re.MULTILINE)


def make_dataset(folder: Path) -> Path:
    """Write the 3.5-h plant data set of condition 2 into ``folder``; return its path."""
    out = folder / 'ds'
    subprocess.run([sys.executable, '-m', 'ballscrew_thermal.cli', 'plant', '--condition', '2',
                    '--out', str(out)], check=True, stdout=subprocess.DEVNULL)
    return out


def time_replay(dataset: Path, out: Path, options: Sequence[str],
                package_root: str | None = None) -> dict[str, Any]:
    """Run ``replay`` in a process of its own; return its wall and CPU seconds and counts."""
    env = package_env(package_root)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, '-m', 'ballscrew_thermal.cli', 'replay',
                           str(dataset.resolve()), '--out', str(out.resolve()), *options],
                          env=env, capture_output=True, text=True, check=False,
                          cwd=out.parent)  # not the checkout: -m would import from there
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise ThermalModelError(f'replay {" ".join(options)} failed: {proc.stderr.strip()}')
    counts = {topic: int(n) for topic, n in _COUNT.findall(proc.stdout)}
    shutil.rmtree(out)
    return {'wall_s': wall,
            'cpu_s': (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            'counts': counts}


def summary(fastest: dict[str, Any], duration_s: float, profile_topic: str) -> dict[str, Any]:
    """Return the figures of one variant from its fastest run."""
    counts = fastest['counts']
    return {'wall_s': round(fastest['wall_s'], 2), 'cpu_s': round(fastest['cpu_s'], 2),
            'realtime_factor': round(duration_s / fastest['wall_s']),
            'realtime_factor_per_cpu_s': round(duration_s / fastest['cpu_s']),
            'messages_written': sum(counts.values()),
            'profile_messages': counts.get(profile_topic, 0),
            'topics': len(counts)}


def cmd_replay(args: argparse.Namespace) -> int:
    """Make or load the data set, time the variants, print the JSON object."""
    with tempfile.TemporaryDirectory(prefix='replay-bench-') as tmp:
        folder = Path(tmp)
        dataset = Path(args.dataset) if args.dataset else make_dataset(folder)
        ds = load_dataset(dataset)
        duration_s = float(ds.joint_stamp_s[-1] - ds.joint_stamp_s[0])
        rate = ['--profile-period', f'{1.0 / args.profile_rate_hz:.12g}']  # older replays too
        variants: dict[str, tuple[list[str], str | None]] = {
            'default': ([], None), f'profile_rate_{args.profile_rate_hz:g}_hz': (rate, None)}
        if args.package_root:
            variants.update({f'{name}_of_package_root': (options, args.package_root)
                             for name, (options, _) in list(variants.items())})
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name in variants}
        for k in range(args.repeat):
            for name, (options, root) in variants.items():
                runs[name].append(time_replay(dataset, folder / f'out_{k}', options, root))
        figures = {name: summary(min(r, key=lambda f: f['wall_s']), duration_s,
                                 '/axis/thermal/temperature_profile')
                   for name, r in runs.items()}
    default = figures['default']
    print(json.dumps({
        'dataset': str(args.dataset or 'plant --condition 2 (made for the run)'),
        'dataset_duration_s': round(duration_s, 1),
        'input_messages': int(ds.joint_stamp_s.size
                              + sum(ts.stamp_s.size for ts in ds.temperatures.values())),
        'repeat': args.repeat,
        'machine_load_average_1min': round(os.getloadavg()[0], 2),
        'variants': figures,
        'target': {'realtime_factor_min': TARGET_REALTIME_FACTOR,
                   'met': default['realtime_factor'] >= TARGET_REALTIME_FACTOR,
                   # wall time counts what other work leaves of a core; CPU time does not
                   'met_per_cpu_s': default['realtime_factor_per_cpu_s']
                   >= TARGET_REALTIME_FACTOR},
    }, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.replay``."""
    p = make_parser('replay',
                    'Time ballscrew-thermal replay over a 3.5-h data set with the default '
                    'outputs and with more profiles; print wall and CPU seconds, the '
                    'real-time factor and the messages written as JSON.',
                    '', '--profile-rate-hz 1 --repeat 3',
                    '--package-root /path/to/other/checkout   # before and after, side by side')
    p.add_argument('--dataset', metavar='DIR',
                   help='data set to replay (default: plant --condition 2, made for the run)')
    p.add_argument('--profile-rate-hz', type=positive_float, default=1.0, metavar='HZ',
                   help='profile rate of the second variant (default 1: every output)')
    p.add_argument('--repeat', type=positive_int, default=1, metavar='N',
                   help='runs of each variant, taking turns; the fastest counts (default 1)')
    p.add_argument('--package-root', metavar='DIR',
                   help="also time this checkout's replay (its ballscrew_thermal first on "
                   'PYTHONPATH), same data set, same turns')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m benchmarks.replay``; return the exit code."""
    return run(build_parser(), cmd_replay, argv)


if __name__ == '__main__':
    sys.exit(main())
