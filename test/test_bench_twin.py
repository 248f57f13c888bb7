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

"""The twin bench: every part counted once, each tree measured from its own package."""

from __future__ import annotations

import shutil

import pytest

from benchmarks import twin as bench


def test_parts_add_up_and_each_tree_imports_its_own_package(tmp_path):
    other = tmp_path / 'other'
    shutil.copytree(bench.ROOT / 'ballscrew_thermal', other / 'ballscrew_thermal')
    figures = bench.run_bench({'this': bench.ROOT, 'other': other}, 1, 2.0, 5.0)
    assert figures['packages'] == {'this': str(bench.ROOT / 'ballscrew_thermal'),
                                   'other': str(other / 'ballscrew_thermal')}
    assert set(figures['variants']) == {'this/state', 'this/off', 'other/state', 'other/off'}
    for variant in figures['variants'].values():
        parts = [v for k, v in variant.items() if k not in ('total', 'total_rounds')]
        assert len(parts) == 6 and all(v > 0.0 for v in parts)
        assert variant['total'] == pytest.approx(sum(parts), abs=1e-3)
        assert variant['total_rounds'] == [variant['total']]


def test_a_tree_without_the_package_is_refused(tmp_path, capsys):
    assert bench.main(['--package-root', str(tmp_path), '--seconds', '1']) == 1
    assert 'no ballscrew_thermal/ in it' in capsys.readouterr().err
