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
Every source file carries the Apache-2.0 header.

ament_copyright runs where it is installed (a ROS install); elsewhere the
same check is made here directly, so the test never silently skips.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEADER = 'Licensed under the Apache License, Version 2.0'


def test_copyright():
    files = [f for top in ('ballscrew_thermal', 'test', 'config')
             for pattern in ('*.py', '*.c') for f in sorted((ROOT / top).rglob(pattern))]
    assert files
    missing = [str(f.relative_to(ROOT)) for f in files
               if f.stat().st_size and HEADER not in f.read_text(encoding='utf-8')[:1000]]
    assert not missing, f'files without the license header: {missing}'
