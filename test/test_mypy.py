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
mypy over the numerical core and the I/O layer (configuration in setup.cfg).

Every flag of ``--strict`` except ``warn_return_any``; the known findings, each
disabled in its own module, are listed in setup.cfg and docs/development.md.
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.linter
@pytest.mark.mypy
def test_mypy(required_module, tmp_path, monkeypatch):
    api = required_module('mypy.api')
    monkeypatch.chdir(ROOT)  # the files in setup.cfg are relative to the repository
    out, err, rc = api.run(['--config-file', str(ROOT / 'setup.cfg'),
                            '--cache-dir', str(tmp_path / 'mypy_cache')])
    assert rc == 0, f'mypy found errors:\n{out}{err}'
    assert 'no issues found' in out
