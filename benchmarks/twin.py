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
What the twin costs per second of input, on warm caches: ``python -m benchmarks.twin``.

Feeds a :class:`~ballscrew_thermal.twin.twin.Twin` in one process the way
``thermal_model`` calls it, with no ROS: JointState CDR at 100 Hz (each one's
sequence number counted, decoded, checked and answered with its guarded
offset), eight temperatures at 1 Hz, the model's update and outputs at
10 Hz, ``/diagnostics`` at 1 Hz; the nut on the triangle wave of paper
condition 2 with a following error of 0.3 um, as a 0.1-um encoder reads it
(every sample a knot of the trajectory, as measured positions are). After a
warm-up, each part is timed with ``time.thread_time`` and reported in ms of
CPU per second of input, for each observer mode.

The node bench (``benchmarks.node``) measures the whole node, where the
twin's work is a small part of a share that moves by a quarter with the
machine; this one measures the twin's Python work alone, so that a change to
it shows.
``--package-root DIR`` runs another checkout beside this one, each run in a
fresh process, the trees taking turns ``--repeat`` times; the medians are
printed as one JSON object.
"""

from __future__ import annotations

import argparse
import inspect
import json
from pathlib import Path
import statistics
import subprocess
import sys
from typing import Any, Sequence

from ballscrew_thermal.commands.argtypes import positive_float, positive_int

from benchmarks import make_parser, package_env, round_order, run

ROOT = Path(__file__).resolve().parents[1]
MODES = ('state', 'off')


def _measure(mode: str, warmup_s: float, seconds: float) -> dict[str, float]:
    """Feed a twin ``warmup_s`` then ``seconds`` of input; return ms of CPU per input second."""
    import time

    import numpy as np

    from ballscrew_thermal.core.duty import triangle_position_m
    from ballscrew_thermal.io.bag import cdr
    from ballscrew_thermal.twin.params import TwinParams
    from ballscrew_thermal.twin.twin import Twin

    twin = Twin(TwinParams(observer=mode, checkpoint_file='', log_period_s=3600.0))
    sensors = list(twin.params.sensors)
    t0, rate_hz = 1.7e9, 100
    total = int(round((warmup_s + seconds) * rate_hz))
    ticks = [k / rate_hz for k in range(total)]
    # with a servo's following error of a fraction of a micrometre, read by a 0.1-um
    # encoder: no three samples in line, every one a knot, as measured positions are
    wobble = np.random.default_rng(1).normal(0.0, 0.3e-6, len(ticks))
    xs = (np.round((triangle_position_m(ticks, 0.0, 0.8, 0.09) + wobble) / 1e-7)
          * 1e-7).clip(0.0, 0.8).tolist()
    joints, temps = [], []
    for k, (t, x) in enumerate(zip(ticks, xs)):
        sec, nanosec = int(t0) + int(t), int(round((t % 1.0) * 1e9))
        joints.append(cdr.joint_state(sec, nanosec, '', ['x'], [x], [0.09]))
        temps.append([cdr.temperature(sec, nanosec, s, 20.0 + 1e-4 * k) for s in sensors]
                     if k % rate_hz == 0 else None)
    parts = dict.fromkeys(('joint_state', 'offset', 'temperatures', 'update', 'outputs',
                           'diagnostics'), 0.0)
    clock = time.thread_time
    start = int(round(warmup_s * rate_hz))
    for k in range(total):
        receive = t0 + ticks[k]
        measured = k >= start
        a = clock()
        twin.note_sequence('joint_states', k + 1)
        twin.on_joint_state_cdr(joints[k], receive)
        b = clock()
        twin.safe_offset()
        c = clock()
        if measured:
            parts['joint_state'] += b - a
            parts['offset'] += c - b
        if temps[k] is not None:
            a = clock()
            for sensor, data in zip(sensors, temps[k]):
                twin.on_temperature_cdr(sensor, data, receive)
            if measured:
                parts['temperatures'] += clock() - a
        if k % (rate_hz // 10) == 0:
            a = clock()
            twin.update(twin.params.min_step_s)
            b = clock()
            twin.outputs(guard_offset=False)
            c = clock()
            if measured:
                parts['update'] += b - a
                parts['outputs'] += c - b
        if k % rate_hz == rate_hz // 2:
            a = clock()
            twin.diagnostics(receive)
            if measured:
                parts['diagnostics'] += clock() - a
    out = {name: 1e3 * value / seconds for name, value in parts.items()}
    out['total'] = sum(out.values())
    return out


def measure_in_process(root: Path, mode: str, warmup_s: float, seconds: float
                       ) -> dict[str, float]:
    """Run :func:`_measure` in a fresh Python process importing the package from ``root``."""
    code = ('import json\nimport ballscrew_thermal\nprint(ballscrew_thermal.__path__[0])\n'
            + inspect.getsource(_measure)
            + f'print(json.dumps(_measure({mode!r}, {warmup_s!r}, {seconds!r})))\n')
    env = dict(package_env(root), OPENBLAS_NUM_THREADS='1')
    # in root: ``-c`` puts the working directory first on the path
    done = subprocess.run([sys.executable, '-c', code], env=env, cwd=root, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f'the twin of {root} failed:\n{done.stderr[-2000:]}')
    lines = done.stdout.strip().splitlines()
    if Path(lines[0]).resolve() != (root / 'ballscrew_thermal').resolve():
        raise RuntimeError(f'the process for {root} imported the package from {lines[0]}')
    return json.loads(lines[-1])


def run_bench(roots: dict[str, Path], repeat: int, warmup_s: float,
              seconds: float) -> dict[str, Any]:
    """Return the medians of ``repeat`` rounds, the trees and modes taking turns."""
    rounds: dict[str, list[dict[str, float]]] = {}
    for k in range(repeat):
        for tree, mode in round_order([(tree, mode) for tree in roots for mode in MODES], k):
            rounds.setdefault(f'{tree}/{mode}', []).append(
                measure_in_process(roots[tree], mode, warmup_s, seconds))
    variants: dict[str, dict[str, Any]] = {
        name: {part: round(statistics.median(r[part] for r in runs), 4) for part in runs[0]}
        for name, runs in rounds.items()}
    for name, runs in rounds.items():
        variants[name]['total_rounds'] = [round(r['total'], 4) for r in runs]
    return {'unit': 'ms of CPU per second of input (JointState at 100 Hz)',
            'packages': {tree: str(root / 'ballscrew_thermal') for tree, root in roots.items()},
            'seconds_measured': seconds, 'repeat': repeat, 'variants': variants}


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.twin``."""
    p = make_parser(
        'twin',
        'Feed a twin in one process as thermal_model calls it (JointState at 100 Hz, 8 '
        'temperatures at 1 Hz, outputs at 10 Hz) and print the CPU of each part per second '
        'of input, on warm caches, as one JSON object.',
        '--repeat 3', '--package-root ../before --repeat 5')
    p.add_argument('--seconds', type=positive_float, default=300.0,
                   help='seconds of input measured, after the warm-up (300)')
    p.add_argument('--warmup', type=positive_float, default=60.0,
                   help='seconds of input before the measurement (60)')
    p.add_argument('--repeat', type=positive_int, default=3, metavar='N',
                   help='rounds, each variant in a fresh process; medians printed (3)')
    p.add_argument('--package-root', type=Path, metavar='DIR',
                   help='another checkout, measured beside this one (e.g. the tree before a '
                   'change)')
    return p


def cmd_twin_bench(args: argparse.Namespace) -> int:
    """Print the figures of :func:`run_bench` as JSON."""
    roots = {'this': ROOT}
    if args.package_root is not None:
        if not (args.package_root / 'ballscrew_thermal').is_dir():
            print(f'ERROR: --package-root {args.package_root}: no ballscrew_thermal/ in it',
                  file=sys.stderr)
            return 1
        roots['package_root'] = args.package_root.resolve()
    print(json.dumps(run_bench(roots, args.repeat, args.warmup, args.seconds), indent=2))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m benchmarks.twin``."""
    return run(build_parser(), cmd_twin_bench, argv)


if __name__ == '__main__':
    sys.exit(main())
