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
Starting node processes: their command line, environment, log and stop; their params files.

The ``bringup`` command, the tests and the benchmarks start nodes the same
way: :func:`node_argv` and :func:`child_env` (a child that bootstraps its own
ROS libraries), :class:`Child` (log prefix, SIGINT then SIGTERM then
SIGKILL), :func:`isolate_ros_graph` (a ROS domain, localhost discovery and
log directories of this process's own) and :func:`read_params_file`.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
import threading
from typing import Any, Sequence

import yaml

from ballscrew_thermal.core.errors import ParameterError

STOP_TIMEOUT_S = 10.0


def child_env() -> dict[str, str]:
    """
    Environment for a child Python that may belong to another venv.

    The ROS wheels' bootstrapper marks a process with
    ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` after setting LD_LIBRARY_PATH for
    *its* venv; a child inheriting both would skip its own bootstrap and
    load this venv's libraries. Both are undone so that the child
    bootstraps itself; on a ROS install (no marker) nothing changes.
    """
    env = dict(os.environ)
    if env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None) is None:
        return env
    prefix = os.path.realpath(sys.prefix)
    ours = {os.path.join(prefix, 'lib'), os.path.join(sys.prefix, 'lib')}
    parts = [part for part in env.get('LD_LIBRARY_PATH', '').split(os.pathsep)
             if part and part not in ours
             and not (os.path.realpath(part).startswith(prefix)
                      and os.path.basename(part).startswith('ros_')
                      and part.endswith('.libs'))]
    if parts:
        env['LD_LIBRARY_PATH'] = os.pathsep.join(parts)
    else:
        env.pop('LD_LIBRARY_PATH', None)
    return env


class Child:
    """One node process with a log prefix."""

    def __init__(self, name: str, argv: Sequence[str], out: Any = None, *,
                 stop_timeout_s: float = STOP_TIMEOUT_S) -> None:
        self.name = name
        self.argv = list(argv)
        self.stop_timeout_s = stop_timeout_s
        self._out = out if out is not None else sys.stdout
        self.proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=child_env(),
            start_new_session=True, text=True, bufsize=1)
        self.ready = threading.Event()
        self._said = threading.Condition()
        self._lines: list[str] = []
        self._thread = threading.Thread(target=self._pump, name=f'log {name}', daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.ready.set()
            self._out.write(f'[{self.name}] {line}')
            self._out.flush()
            with self._said:
                self._lines.append(line)
                self._said.notify_all()
        self.ready.set()
        with self._said:
            self._said.notify_all()

    def wait_for_line(self, text: str, timeout_s: float) -> bool:
        """Wait until the child printed a line containing ``text`` (or exited)."""
        with self._said:
            return self._said.wait_for(lambda: any(text in line for line in self._lines)
                                       or self.proc.poll() is not None, timeout_s) \
                and any(text in line for line in self._lines)

    def signal(self, sig: int) -> None:
        """Send a signal if the process still runs."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def stop(self) -> int:
        """
        SIGINT, then SIGTERM, then SIGKILL, ``stop_timeout_s`` apart; return the exit code.

        A child is signalled once it has printed its first line: before
        that it may still be importing, with Python's own handlers.
        """
        self.ready.wait(self.stop_timeout_s)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            self.signal(sig)
            try:
                self.proc.wait(self.stop_timeout_s)
                break
            except subprocess.TimeoutExpired:
                continue
        self._thread.join(2.0)
        return self.proc.returncode


def node_argv(module: str, params: Sequence[str | Path], overrides: dict[str, str],
              remaps: Sequence[str]) -> list[str]:
    """Command line of one node process."""
    argv = [sys.executable, '-m', module, '--ros-args']
    for path in params:
        argv += ['--params-file', str(path)]
    for key, value in overrides.items():
        argv += ['-p', f'{key}:={value}']
    for remap in remaps:
        argv += ['-r', remap]
    return argv


def read_params_file(path: str | Path, node_name: str) -> dict[str, Any]:
    """Return the ``ros__parameters`` of ``node_name`` (and ``/**``) in a ROS params file."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding='utf8'))
    except FileNotFoundError:
        raise ParameterError(f'{path}: no such file') from None
    except yaml.YAMLError as err:
        raise ParameterError(f'{path}: not valid YAML: {err}') from None
    if not isinstance(data, dict):
        raise ParameterError(f'{path}: not a ROS params file (expected node: ros__parameters)')
    values: dict[str, Any] = {}
    for key in ('/**', node_name, f'/{node_name}'):
        section = data.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'),
                                                           dict):
            raise ParameterError(f'{path}: {key}: expected a ros__parameters mapping')
        values.update(section['ros__parameters'])
    for key, value in values.items():
        if isinstance(value, list):
            values[key] = tuple(value)
    return values


_DOMAIN_LOCKS: list[int] = []


def free_domain_id() -> int:
    """
    Return a ROS_DOMAIN_ID that no other run on this machine holds, and hold it.

    Each run takes a lock file per id (in the temp directory, kept until
    the process exits), so two test runs at the same time never share a
    graph; a random id only when all 101 are taken.
    """
    ids = list(range(1, 102))
    random.shuffle(ids)
    for domain in ids:
        path = os.path.join(tempfile.gettempdir(), f'ballscrew_thermal_domain_{domain}.lock')
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _DOMAIN_LOCKS.append(fd)
        return domain
    return ids[0]


def isolate_ros_graph() -> None:
    """Give this process (and its children) a ROS graph of its own: domain, localhost, logs."""
    os.environ['ROS_DOMAIN_ID'] = str(free_domain_id())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='ros-log-'))
    os.environ['ROS_HOME'] = tempfile.mkdtemp(prefix='ros-home-')
