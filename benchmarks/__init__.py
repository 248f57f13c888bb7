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
Benchmarks and stress runs of ballscrew_thermal: not part of the package.

Run from the repository root, each as a module: ``python -m benchmarks.node``
(CPU share and latency of thermal_model), ``python -m benchmarks.stress``
(bad input, load, faults, stops), ``python -m benchmarks.solver`` (the
solvers side by side), ``python -m benchmarks.recover`` (a cut MCAP file
recovered), ``python -m benchmarks.replay`` (``replay`` of a 3.5-h data set).
:mod:`benchmarks.faults` and :mod:`benchmarks.badinput` are the scenarios the
reliability tests run too. The harness imports the package; the package never
imports the harness.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
import sys
import textwrap
from typing import Callable, Sequence, TypeVar

from ballscrew_thermal.core.errors import ThermalModelError
from ballscrew_thermal.nodes.launch import NO_ROS_EXIT, no_ros_message, ros_available


T = TypeVar('T')


def package_env(package_root: str | Path | None) -> dict[str, str]:
    """
    Return this process's environment with ``package_root`` first on ``PYTHONPATH``.

    A child run in it imports that checkout's ``ballscrew_thermal``, unless its
    working directory holds another (``-m`` and ``-c`` put it first).
    """
    env = dict(os.environ)
    if package_root:
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(package_root),
                                                          env.get('PYTHONPATH')]))
    return env


def round_order(names: Sequence[T], k: int) -> list[T]:
    """Order of the variants in round ``k``: rotated by ``k`` (none always first or last)."""
    shift = k % len(names)
    return list(names[shift:]) + list(names[:shift])


def make_parser(module: str, description: str, *examples: str) -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.MODULE`` with its description and examples."""
    prog = f'python -m benchmarks.{module}'
    lines = '\n'.join(f'  {prog} {example}' for example in examples)
    return argparse.ArgumentParser(
        prog=prog, description=textwrap.fill(description, 79),
        epilog=f'example{"s" if len(examples) > 1 else ""}:\n{lines}',
        formatter_class=argparse.RawDescriptionHelpFormatter)


def run(parser: argparse.ArgumentParser, func: Callable[[argparse.Namespace], int],
        argv: Sequence[str] | None = None,
        needs_ros: Callable[[argparse.Namespace], bool] = lambda _: False) -> int:
    """Parse ``argv``, run ``func``; exit codes as ``ballscrew-thermal`` (1 error, 2 no ROS)."""
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format='%(levelname)s %(name)s: %(message)s')
    if needs_ros(args) and not ros_available():
        print(no_ros_message(parser.prog), file=sys.stderr)
        return NO_ROS_EXIT
    try:
        return int(func(args) or 0)
    except ThermalModelError as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
