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

"""ament_flake8 over the package, as every ROS 2 Python package runs it."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(required_module):
    main_with_errors = required_module('ament_flake8.main').main_with_errors
    rc, errors = main_with_errors(argv=[
        '--config', str(ROOT / 'test' / 'flake8.ini'),
        str(ROOT / 'ballscrew_thermal'), str(ROOT / 'benchmarks'), str(ROOT / 'test'),
        str(ROOT / 'setup.py')])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
