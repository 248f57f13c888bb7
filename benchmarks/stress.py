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
The reliability figures of ``docs/reliability.md``, measured: ``python -m benchmarks.stress``.

``python -m benchmarks.stress --bad-input-table`` prints the table of every
malformed input tried and what it got (:mod:`benchmarks.badinput`);
``--load`` runs thermal_model under JointState at 1 kHz and 8 temperatures
at 10 Hz (:func:`benchmarks.node.run_bench`); ``--record-load``
runs ``bringup --record`` beside busy-loop processes
(:func:`benchmarks.faults.run_recorder_load`); ``--stops``
stops every node and command at random instants
(:func:`benchmarks.faults.run_random_stops`); ``--faults``
runs the fault scenarios of :mod:`benchmarks.faults` at their
real durations. Each prints its figures as ``key: value`` lines.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Any, Sequence

from ballscrew_thermal.commands.argtypes import positive_float
from ballscrew_thermal.commands.progress import bar

from benchmarks import make_parser, run


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.stress``."""
    p = make_parser(
        'stress',
        'Run the reliability scenarios and print their figures as key: value lines; exit 1 '
        "when a scenario's checks fail. Without options: the bad-input table.",
        '--bad-input-table', '--record-load 10800 --hogs 2', '--stops 20', '--load 60',
        '--faults')
    p.add_argument('--bad-input-table', action='store_true',
                   help='print the markdown table of every malformed input and what it got')
    p.add_argument('--load', type=positive_float, metavar='S',
                   help='seconds of JointState at --joint-rate and temperatures at '
                        '--temperature-rate into thermal_model')
    p.add_argument('--joint-rate', type=positive_float, default=1000.0,
                   help='JointState rate of --load [Hz] (1000)')
    p.add_argument('--temperature-rate', type=positive_float, default=10.0,
                   help='Hz per sensor, 8 sensors (10)')
    p.add_argument('--record-load', type=positive_float, metavar='S',
                   help='simulated seconds of condition 2 through bringup --record at '
                        '--record-time-scale while --hogs processes keep cores busy; '
                        'e.g. 10800 (the whole condition, 90 s at 120x)')
    p.add_argument('--record-time-scale', type=positive_float, default=120.0,
                   help='simulated seconds per wall second of --record-load (120)')
    p.add_argument('--hogs', type=int, default=2, metavar='N',
                   help='busy-loop processes running beside --record-load (2: both cores)')
    p.add_argument('--stops', type=int, metavar='N',
                   help='stop each node and command N times at random instants (SIGINT, '
                        'SIGTERM); all must exit 0 with no error line; e.g. 20')
    p.add_argument('--faults', action='store_true',
                   help='run the fault scenarios (silent sensor, kills, full disk)')
    p.add_argument('--silence', type=positive_float, default=300.0, metavar='S',
                   help='seconds a sensor stays silent in --faults (300)')
    p.add_argument('--time-scale', type=positive_float, default=1.0,
                   help='sim-time speed-up of the silent-sensor scenario (1 = real time)')
    return p


def needs_ros(args: argparse.Namespace) -> bool:
    """Return whether the run asked for starts nodes."""
    return bool(args.load or args.faults or args.record_load or args.stops)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m benchmarks.stress``; return the exit code."""
    return run(build_parser(), cmd_stress, argv, needs_ros)


def _print(title: str, figures: dict[str, Any]) -> None:
    print(f'## {title}')
    for key, value in figures.items():
        print(f'{key}: {value}')


def cmd_stress(args: argparse.Namespace) -> int:
    """Run what was asked; print the figures; 1 if a scenario's checks failed."""
    if not (args.bad_input_table or args.load or args.faults or args.record_load
            or args.stops):
        args.bad_input_table = True
    ok = True
    if args.bad_input_table:
        from benchmarks.badinput import markdown_table, run_bad_inputs

        rows = run_bad_inputs()
        print(markdown_table(rows))
        ok &= all(row.clear and row.kept and row.outcome != 'crashed' for row in rows)
    if args.load or args.faults or args.record_load or args.stops:
        ok &= _run_nodes(args)
    return 0 if ok else 1


def _run_nodes(args: argparse.Namespace) -> bool:
    """Run the load and fault scenarios on a ROS graph of their own; True if all held."""
    import tempfile

    from ballscrew_thermal.nodes.process import isolate_ros_graph

    from benchmarks import faults
    from benchmarks.node import run_bench

    isolate_ros_graph()
    ok = True
    if args.load:
        _print(f'load: JointState {args.joint_rate:g} Hz, 8 temperatures '
               f'{args.temperature_rate:g} Hz, {args.load:g} s',
               run_bench(args.load, args.joint_rate, args.temperature_rate))
    if args.record_load:
        with tempfile.TemporaryDirectory(prefix='stress-') as workdir:
            figures = faults.run_recorder_load(Path(workdir), duration_s=args.record_load,
                                               time_scale=args.record_time_scale,
                                               hogs=args.hogs)
        _print(f'recorder: bringup --record, {args.record_load:g} s of condition 2 at '
               f'{args.record_time_scale:g}x, {args.hogs} CPU hogs', figures)
        ok &= not figures['failed']
    if args.stops:
        with tempfile.TemporaryDirectory(prefix='stress-') as workdir:
            figures = faults.run_random_stops(Path(workdir), count=args.stops)
        _print(f'stops: each command {args.stops} times at random instants', figures)
        ok &= not figures['failed']
    if args.faults:
        scenarios = [
            (f'inputs: sensor silent {args.silence:g} s, all sensors gone, JointState gone '
             f'(time scale {args.time_scale:g})',
             lambda w: faults.run_input_faults(w, silence_s=args.silence,
                                               time_scale=args.time_scale,
                                               clock_jumps=args.time_scale != 1.0)),
            ('/clock jumping back 1000 s and forward 8 days (sim time, 10x)',
             lambda w: faults.run_input_faults(w, silence_s=100.0, time_scale=10.0)),
            ('thermal_model SIGKILLed and restarted', faults.run_node_kill),
            ('recorder SIGKILLed (mcap)', lambda w: faults.run_recorder_kill(w)),
            ('recorder SIGKILLed (sqlite3)',
             lambda w: faults.run_recorder_kill(w, storage='sqlite3')),
            ('disk full (recorder and checkpoint)', faults.run_full_disk),
            ('read-only disk (recorder and checkpoint)',
             lambda w: faults.run_full_disk(w, read_only=True)),
        ]
        for title, scenario in bar(scenarios, 'scenario'):
            with tempfile.TemporaryDirectory(prefix='stress-') as workdir:
                try:
                    figures = scenario(Path(workdir))
                except PermissionError as err:
                    figures = {'skipped': str(err), 'failed': []}
            _print(title, figures)
            ok &= not figures['failed']
    return ok


if __name__ == '__main__':
    sys.exit(main())
