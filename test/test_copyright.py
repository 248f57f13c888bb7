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

The check is made here, not by ament_copyright, which is not on PyPI: each
``.py`` and ``.c`` file of the package (its config tree too), the benchmarks, the tests and
``setup.py`` starts with the copyright line and the license notice of this
file (as ``#`` or C comments).
"""

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTICE = [
    'Licensed under the Apache License, Version 2.0 (the "License");',
    'you may not use this file except in compliance with the License.',
    'You may obtain a copy of the License at',
    'http://www.apache.org/licenses/LICENSE-2.0',
    'Unless required by applicable law or agreed to in writing, software',
    'distributed under the License is distributed on an "AS IS" BASIS,',
    'WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.',
    'See the License for the specific language governing permissions and',
    'limitations under the License.',
]
COPYRIGHT = re.compile(r'^Copyright (\d{4})(-\d{4})? \S.*$')


def source_files() -> list[Path]:
    """Return the .py and .c files that must carry the header."""
    files = [ROOT / 'setup.py']
    for top in ('ballscrew_thermal', 'benchmarks', 'test'):
        for pattern in ('*.py', '*.c'):
            files += sorted((ROOT / top).rglob(pattern))
    return [f for f in files if '__pycache__' not in f.parts]


def header_problem(path: Path) -> str | None:
    """Say what is wrong with the file's header; None if nothing is."""
    text = path.read_text(encoding='utf-8')
    if not text.strip():
        return None  # an empty __init__.py holds nothing to license
    lines = []
    for line in text.splitlines()[:20]:
        line = line.strip()
        if line.startswith(('/*', '*/')):
            continue
        if not line.startswith(('#', '*')):
            break
        lines.append(line.lstrip('#*').strip())
    lines = [line for line in lines if line]
    if not lines or not COPYRIGHT.match(lines[0]):
        return 'no copyright line at the top'
    if lines[1:1 + len(NOTICE)] != NOTICE:
        return 'no Apache-2.0 license notice after the copyright line'
    return None


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    files = source_files()
    assert len(files) > 50
    problems = [f'{f.relative_to(ROOT)}: {why}' for f in files
                if (why := header_problem(f)) is not None]
    assert not problems, 'files without the license header:\n' + '\n'.join(problems)
