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
The ``ballscrew-thermal`` command line: one console script, subcommands.

Each area of the package registers its subcommands from its own module in
:mod:`ballscrew_thermal.commands` (``register(subparsers)``; each parser sets
``func(args) -> int``). Errors a user can cause (:class:`ThermalModelError`,
bad arguments, and an :class:`OSError` such as an ``--out`` that cannot be
created) print ``ERROR: ...`` on stderr and exit 1; a ROS subcommand
(``needs_ros(args)`` true) on a machine without rclpy says what to install
and exits 2. Logging is configured here and nowhere else.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from typing import Sequence

from ballscrew_thermal import __version__
from ballscrew_thermal.core.errors import ThermalModelError
from ballscrew_thermal.nodes.launch import NO_ROS_EXIT, no_ros_message, ros_available

#: Modules of a ROS 2 install whose absence means "no ROS here".
ROS_MODULES = ('rclpy', 'rcl_interfaces', 'sensor_msgs', 'std_msgs', 'diagnostic_msgs',
               'rosgraph_msgs', 'builtin_interfaces')

#: Thread counts of numpy's BLAS that the command line sets to 1 unless the user set them.
BLAS_THREADS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')

#: Modules that register subcommands, in the order they appear in ``--help``.
COMMAND_MODULES = (
    'ballscrew_thermal.commands.sim',
    'ballscrew_thermal.commands.loop',
    'ballscrew_thermal.commands.ros',
)


def build_parser() -> argparse.ArgumentParser:
    """Parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog='ballscrew-thermal',
        description='Thermal twin of a ball-screw axis (Li et al. FDM model) and its tools.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    parser.add_argument('-v', '--verbose', action='store_true', help='debug logging')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def os_error_message(exc: OSError) -> str:
    """Name the file(s) of an OSError and what is wrong, e.g. ``out: File exists``."""
    files = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
    if not files or not exc.strerror:
        return str(exc)
    return f'{" -> ".join(files)}: {exc.strerror}'


def one_blas_thread() -> None:
    """
    Run numpy's BLAS in one thread, unless the environment says otherwise.

    The fits multiply small matrices, where a second thread costs more than it
    saves: a loop of the randomised bench took 76 s on the wall clock and 89 s
    of CPU with OpenBLAS on two cores, 70 s and 70 s in one thread. Read when
    numpy is first imported, so this runs before the commands import it.
    """
    for var in BLAS_THREADS:
        os.environ.setdefault(var, '1')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    one_blas_thread()
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format='%(levelname)s %(name)s: %(message)s')
    if getattr(args, 'needs_ros', lambda _: False)(args) and not ros_available():
        print(no_ros_message(f'ballscrew-thermal {args.command}'), file=sys.stderr)
        return NO_ROS_EXIT
    try:
        return int(args.func(args) or 0)
    except ModuleNotFoundError as exc:
        if exc.name not in ROS_MODULES:
            raise
        print(no_ros_message(f'ballscrew-thermal {args.command}'), file=sys.stderr)
        return NO_ROS_EXIT
    except ThermalModelError as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        logging.getLogger(__name__).debug('traceback of the error below', exc_info=True)
        print(f'ERROR: {os_error_message(exc)}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
