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

"""How every node of the package runs: the Jazzy ``main()`` pattern, once."""

from __future__ import annotations

import sys
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from ballscrew_thermal.core.errors import ThermalModelError


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None) -> int:
    """
    Init rclpy, build the node, spin it, shut down; return the exit code.

    The node may have a ``done`` future (spinning stops when it completes,
    its result is the exit code) and a ``close()`` method (run before
    ``destroy_node``, also after SIGINT or SIGTERM). A bad parameter
    (:class:`ThermalModelError`) prints ``ERROR: ...`` and returns 1.
    """
    try:
        rclpy.init(args=list(args) if args is not None else None)
    except Exception as err:  # rcl reports a bad --ros-args or params file this way
        print(f'ERROR: cannot start ROS: {err}', file=sys.stderr)
        return 1
    node = None
    code = 0
    executor = SingleThreadedExecutor()  # see ROS_WHEELS.md; EventsExecutor spins idle
    try:
        node = factory()
        executor.add_node(node)
        done = getattr(node, 'done', None)
        if done is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(done)
            code = done.result() if done.done() else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ThermalModelError as err:
        print(f'ERROR: {err}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return int(code or 0)
