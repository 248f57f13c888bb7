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

"""Shared fixtures: the tools a check needs, skipped locally but required under CI."""

from __future__ import annotations

import importlib
import os
from types import ModuleType
from typing import Callable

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
