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
Shared fixtures: the tools a check needs (skipped locally, required under CI); scheduling.

Tests marked ``timing`` assert how soon or how often something happens (a
latency, a rate held, what a SIGKILL loses within a window). Under
pytest-xdist (``-n 2``) each runs alone: it waits until the other workers'
running tests end, and they start none until it ends (file locks shared by
the workers of one run), so another test's load never enters its figures.

The order of a run under xdist: the ``timing`` tests first (the wait for
them costs least there), then the long tests of :data:`EXPECTED_S`, longest
first, then the rest; the workers take one test at a time in that order
(xdist's ``loadgroup`` scheduler), so the short tests fill in at the end.
The tests of a module that share a module-scoped fixture go to one worker
(an ``xdist_group``), so that the fixture is built once, not once per worker.
"""

from __future__ import annotations

import fcntl
import importlib
import os
from pathlib import Path
import tempfile
from types import ModuleType
from typing import Callable, Iterator

import pytest

INSTALL = "pip install -c config/constraints-jazzy.txt -e '.[ros,test]'"


def under_ci() -> bool:
    """Whether this run is CI's (CI=true, as .ci/run is run): missing tools then fail."""
    return os.environ.get('CI', '').strip().lower() in ('1', 'true', 'yes')


def _missing(what: str) -> None:
    msg = f'{what} is not installed; install the test extra: {INSTALL}'
    if under_ci():
        pytest.fail(f'{msg} (CI=true: a check that cannot run fails, it does not skip)')
    pytest.skip(msg)


@pytest.fixture
def required_module() -> Callable[[str], ModuleType]:
    """Import a checker module, or skip (fail under CI) saying how to install it."""
    def load(name: str) -> ModuleType:
        try:
            return importlib.import_module(name)
        except ImportError as err:
            _missing(f'{name} ({err})')
            raise  # not reached: skip and fail raise
    return load


#: Seconds the longest tests take on an idle machine (node id, or a prefix of it, e.g. a
#: module whose tests share a fixture), from ``pytest -n 2 --durations=40``; for the order
#: only, so a stale figure costs time, never a result.
EXPECTED_S = {
    'test/loop/test_loop.py::test_hot_spot_is_located': 116.0,
    'test/loop/test_cli_loop.py': 110.0,
    'test/nodes/test_ros.py::test_bringup_condition_2_matches_simulate': 100.0,
    'test/loop/test_loop.py::test_two_effects_are_both_found': 90.0,
    'test/reliability/test_stops.py::test_every_command_stops_cleanly_at_random_instants': 70.0,
    'test/nodes/test_ros.py::test_bringup_two_axes_end_to_end': 55.0,
    'test/test_flake8.py': 35.0,
    'test/loop/test_loop.py::test_named_effect_is_identified': 25.0,
    'test/loop/test_recording_dataset.py': 25.0,
    'test/loop/test_calibration.py': 25.0,
    'test/reliability/test_faults.py': 20.0,
    'test/loop/test_findings.py': 15.0,
    'test/test_mypy.py': 15.0,
    'test/test_layers.py': 15.0,
    'test/test_pep257.py': 10.0,
}


def expected_s(item: pytest.Item) -> float:
    """Return the expected seconds of a test (0 for one not in :data:`EXPECTED_S`)."""
    return max((s for key, s in EXPECTED_S.items()
                if item.nodeid == key or item.nodeid.startswith(key + '::')
                or item.nodeid.startswith(key + '[')), default=0.0)


def _shares_a_module_fixture(item: pytest.Item) -> bool:
    info = getattr(item, '_fixtureinfo', None)
    defs = getattr(info, 'name2fixturedefs', {})
    return any(d[-1].scope == 'module' for d in defs.values() if d)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """
    Order the run: ``timing`` tests, then the long ones, longest first; group shared fixtures.

    A worker waiting to run a timing test alone idles while the other
    finishes its current test; at the start that is another timing test
    (seconds), at the end it would be one of the long loop or bringup tests
    (minutes). The longest start next, so that the short ones balance the
    workers at the end instead of one long test running alone.
    """
    for item in items:
        if _shares_a_module_fixture(item) and item.get_closest_marker('xdist_group') is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split('::')[0]))
    items.sort(key=lambda item: (item.get_closest_marker('timing') is None, -expected_s(item)))


def pytest_configure(config: pytest.Config) -> None:
    """Under xdist, schedule with ``loadgroup`` where no ``--dist`` was asked for."""
    if any(arg.startswith('--dist') or arg == '-d' for arg in config.invocation_params.args):
        return
    if hasattr(config, 'workerinput'):
        # a worker parses the command line itself: tell it to send the xdist_group names
        config.option.loadgroup = True
    elif getattr(config.option, 'dist', 'no') == 'load':  # what -n alone means
        config.option.dist = 'loadgroup'
        config.option.loadscopereorder = False  # keep the order above, not largest group first


@pytest.fixture(autouse=True)
def _timing_tests_run_alone(request: pytest.FixtureRequest) -> Iterator[None]:
    """Hold the run's lock: exclusive for a ``timing`` test, shared for the others."""
    workerinput = getattr(request.config, 'workerinput', None)
    if workerinput is None:  # not under xdist: one test at a time anyway
        yield
        return
    stem = Path(tempfile.gettempdir()) / f'ballscrew_thermal_{workerinput["testrunuid"]}'
    exclusive = request.node.get_closest_marker('timing') is not None
    with open(f'{stem}.turnstile', 'a') as turnstile, open(f'{stem}.lock', 'a') as lock:
        # the turnstile lets a waiting timing test in before later tests of other workers
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        fcntl.flock(lock, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
