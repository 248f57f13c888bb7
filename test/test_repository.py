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
The repository is self-contained: what its files point to is in it.

The data contract is ``docs/data_contract.md``; no file outside ``docs/``
names a path into a sibling folder of the repository or an absolute path of
a build machine, and every Markdown file a file names exists in the
repository.
"""

from __future__ import annotations

from pathlib import Path
import re
import subprocess

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {'.git', '.venv', 'build', 'install', 'log', 'out', '.pytest_cache',
             '.hypothesis', '.mypy_cache', '__pycache__'}
BINARY_SUFFIXES = {'.mcap', '.db3', '.png', '.npz'}

#: A relative path that leaves the repository for a sibling folder.
SIBLING = re.compile(r'\.\./(?:\.\./)*shared\b')
#: An absolute path under a directory that only exists on some build machine (a ROS 2
#: install's standard prefix, /opt/ros/<distro>, is every Jazzy user's, not one machine's).
MACHINE_PATH = re.compile(
    r'(?<![\w.~-])/(?:work|home|root|Users|mnt|opt(?!/ros/)|srv|scratch)/[\w.-]+'
    r'|\b[A-Z]:\\\w')
#: A Markdown file named in a text (a path or a bare name).
MARKDOWN_NAME = re.compile(r'[\w./-]*\b[\w-]+\.md\b')
#: Markdown files the package writes (close-loop's report), not documents.
WRITTEN_MARKDOWN = {'report.md'}


def repository_files() -> list[Path]:
    """Return the tracked files (git), or every file of the tree outside build folders."""
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True,
                             check=True, timeout=30).stdout.decode()
        files = [ROOT / name for name in out.split('\0') if name]
    except (OSError, subprocess.SubprocessError):
        files = []
    if not files:  # not a git checkout (e.g. a copy made by a build tool)
        files = [p for p in ROOT.rglob('*') if p.is_file()
                 and not SKIP_DIRS.intersection(p.relative_to(ROOT).parts)
                 and not any(part.endswith('.egg-info') for part in p.parts)]
    return sorted(f for f in files if f.is_file() and f.suffix not in BINARY_SUFFIXES)


def text_of(path: Path) -> str | None:
    """Return the file's text, or None for a binary file."""
    try:
        return path.read_text(encoding='utf-8')
    except UnicodeDecodeError:
        return None


def outside_docs() -> list[tuple[str, str]]:
    """Return (relative path, text) of each text file outside docs/, this test excepted."""
    here = Path(__file__).resolve()
    out = []
    for path in repository_files():
        rel = path.relative_to(ROOT)
        if rel.parts[0] == 'docs' or path.resolve() == here:
            continue
        text = text_of(path)
        if text is not None:
            out.append((rel.as_posix(), text))
    return out


def test_the_data_contract_is_in_the_repository():
    contract = ROOT / 'docs' / 'data_contract.md'
    assert contract.is_file()
    text = contract.read_text(encoding='utf-8')
    for heading in ('## Topics in the bag', '## deviation.csv',
                    '## What the model predicts for each measured channel'):
        assert heading in text


def test_no_file_points_outside_the_repository():
    found = []
    for rel, text in outside_docs():
        for lineno, line in enumerate(text.splitlines(), 1):
            for pattern in (SIBLING, MACHINE_PATH):
                found += [f'{rel}:{lineno}: {m.group(0)}' for m in pattern.finditer(line)]
    assert not found, 'paths outside the repository:\n' + '\n'.join(found)


def test_every_markdown_file_named_exists():
    present = {p.name for p in repository_files() if p.suffix == '.md'} | WRITTEN_MARKDOWN
    missing = []
    for rel, text in outside_docs():
        for lineno, line in enumerate(text.splitlines(), 1):
            missing += [f'{rel}:{lineno}: {m.group(0)}' for m in MARKDOWN_NAME.finditer(line)
                        if Path(m.group(0)).name not in present]
    assert not missing, 'Markdown files named but not in the repository:\n' + '\n'.join(missing)


def test_links_of_the_readme_and_docs_resolve():
    link = re.compile(r'\]\(([^)\s]+)\)')
    broken = []
    for page in [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]:
        for target in link.findall(page.read_text(encoding='utf-8')):
            if re.match(r'[a-z]+:', target) or target.startswith('#'):
                continue
            if not (page.parent / target.split('#', 1)[0]).exists():
                broken.append(f'{page.relative_to(ROOT)}: {target}')
    assert not broken, 'broken links:\n' + '\n'.join(broken)


def test_the_machine_path_pattern_allows_only_the_standard_ros_prefix():
    assert not MACHINE_PATH.search('source /opt/ros/jazzy/setup.bash')
    for path in ('/opt/tools/x', '/work/main/config', '/home/me/ws', 'C:\\Users'):
        assert MACHINE_PATH.search(path), path
