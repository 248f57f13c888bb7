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
Shared fixtures: the tools a check needs (skipped locally, required under CI); timing alone.

Tests marked ``timing`` assert how soon or how often something happens (a
latency, a rate held, what a SIGKILL loses within a window). Under
pytest-xdist (``-n 2``) each runs alone: it waits until the other workers'
running tests end, and they start none until it ends (file locks shared by
the workers of one run), so another test's load never enters its figures.
They are collected first, so that the wait for them costs least.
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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """
    Run the ``timing`` tests first.

    A worker waiting to run one alone idles while the other finishes its
    current test; at the start that is another timing test (seconds), at the
    end it would be one of the long loop or bringup tests (minutes).
    """
    items.sort(key=lambda item: item.get_closest_marker('timing') is None)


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
