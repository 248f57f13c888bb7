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
package.xml is a valid format-3 package manifest that declares what the code imports.

ament_xmllint is not on PyPI, so the checks are made here: the file is
well-formed XML, follows the structure of REP 149 (format 3: the required
tags in their order, known tags only, an ament_python export), agrees with
``setup.py``, and names every ROS package the code imports; catkin_pkg,
the parser colcon and rosdep use, reads it without warnings. Where
``xmllint`` is installed (Debian's libxml2-utils) libxml2 checks it too.
"""

from __future__ import annotations

from pathlib import Path
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / 'package.xml'
REQUIRED = ['name', 'version', 'description', 'maintainer', 'license']
OPTIONAL = {'url', 'author', 'buildtool_depend', 'buildtool_export_depend', 'build_depend',
            'build_export_depend', 'depend', 'doc_depend', 'exec_depend', 'test_depend',
            'conflict', 'replace', 'group_depend', 'member_of_group', 'export'}
RUN_DEPENDS = {'depend', 'exec_depend'}


def manifest() -> ET.Element:
    """Parse package.xml (raises if it is not well-formed) and return its root."""
    return ET.parse(MANIFEST).getroot()


def setup_value(name: str) -> str:
    """Return a string assigned in setup.py (package_name, version=...)."""
    text = (ROOT / 'setup.py').read_text(encoding='utf-8')
    match = re.search(rf"\b{name}\s*=\s*'([^']+)'", text)
    assert match, f'setup.py sets no {name}'
    return match.group(1)


def ros_packages_imported() -> set[str]:
    """Return the ROS packages the code imports or names as message types ('pkg/msg/T')."""
    found: set[str] = set()
    for path in (ROOT / 'ballscrew_thermal').rglob('*.py'):
        text = path.read_text(encoding='utf-8')
        for module in re.findall(r'^\s*(?:from|import)\s+(\w+)', text, re.MULTILINE):
            ros = module in ('rclpy', 'rcl_interfaces')
            if ros or module.endswith(('_msgs', '_interfaces')):
                found.add(module)
        found.update(re.findall(r"'(\w+)/msg/\w+'", text))
    return found


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_is_format_3_with_the_required_tags():
    root = manifest()
    assert root.tag == 'package' and root.get('format') == '3'
    head = MANIFEST.read_text(encoding='utf-8')
    assert 'package_format3.xsd' in head.split('<package', 1)[0], 'no format-3 xml-model'
    tags = [child.tag for child in root if isinstance(child.tag, str)]
    # REP 149: name, version, description, then maintainer(s), then license(s), first
    firsts = [t for t in tags if t in REQUIRED]
    assert sorted(set(firsts), key=REQUIRED.index) == REQUIRED, f'missing: {REQUIRED}'
    assert firsts == sorted(firsts, key=REQUIRED.index), f'out of order: {firsts}'
    assert tags[:len(firsts)] == firsts, 'a required tag comes after an optional one'
    assert tags.count('name') == tags.count('version') == tags.count('description') == 1
    unknown = set(tags) - set(REQUIRED) - OPTIONAL
    assert not unknown, f'unknown tags: {sorted(unknown)}'
    for child in root:
        if child.tag in REQUIRED:
            assert (child.text or '').strip(), f'<{child.tag}> is empty'
    for maintainer in root.iter('maintainer'):
        assert re.fullmatch(r'[^@\s]+@[^@\s]+', maintainer.get('email', '')), \
            'a maintainer needs an email'
    assert root.findtext('export/build_type') == 'ament_python'


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_agrees_with_setup_py():
    root = manifest()
    assert root.findtext('name') == setup_value('package_name')
    assert (ROOT / 'resource' / root.findtext('name')).is_file()
    assert root.findtext('version') == setup_value('version')
    assert re.fullmatch(r'\d+\.\d+\.\d+', root.findtext('version'))


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_declares_the_ros_packages_imported():
    root = manifest()
    declared = {e.text.strip() for tag in RUN_DEPENDS for e in root.iter(tag) if e.text}
    imported = ros_packages_imported()
    assert {'rclpy', 'sensor_msgs', 'std_msgs'} <= imported  # the scan finds something
    assert not imported - declared, f'imported but not in package.xml: {imported - declared}'
    names = [e.text for tag in OPTIONAL if tag.endswith('depend') for e in root.iter(tag)]
    assert len(names) == len(set(names)), 'a key is declared twice'


@pytest.mark.linter
@pytest.mark.xmllint
def test_catkin_pkg_reads_package_xml(required_module):
    package = required_module('catkin_pkg.package')
    warnings: list[str] = []
    pkg = package.parse_package_string(MANIFEST.read_text(encoding='utf-8'),
                                       filename=str(MANIFEST), warnings=warnings)
    assert pkg.package_format == 3 and pkg.name == 'ballscrew_thermal'
    assert not warnings, warnings
    pkg.validate()


@pytest.mark.linter
@pytest.mark.xmllint
def test_xmllint_reads_package_xml():
    xmllint = shutil.which('xmllint')
    if xmllint is None:
        pytest.skip('xmllint is not installed (Debian: apt-get install libxml2-utils); '
                    'the checks above do not need it')
    done = subprocess.run([xmllint, '--noout', '--nonet', str(MANIFEST)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
