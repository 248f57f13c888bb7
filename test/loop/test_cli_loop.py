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
The loop end to end on bags: plant -> close-loop -> report -> simulate.

Full-length conditions (3 h and 0.5 h rest), the plant at 2 mm / 15 s
(coarser than the bench's 1 mm / 10 s to keep the tier short, still finer
than the model's 5 mm / 30 s); one test set is written as sqlite3.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
import yaml

from ballscrew_thermal.cli import main


@pytest.fixture(scope='module')
def loop_dir(tmp_path_factory):  # noqa: ANN001, ANN201
    root = tmp_path_factory.mktemp('loop')
    for i, n in enumerate(('1', '2', '4', '3')):
        argv = ['plant', '--condition', n, '--effects', 'structure_growth', '--seed',
                str(40 + i), '--dx-m', '0.002', '--dt-s', '15', '--out', str(root / f'c{n}')]
        if n == '3':
            argv += ['--storage', 'sqlite3']
        assert main(argv) == 0
    out = root / 'loop'
    assert main(['close-loop', '--train', *(str(root / f'c{n}') for n in '124'),
                 '--test', str(root / 'c3'), '--out', str(out), '--workers', '1']) == 0
    return root


def test_report_json_follows_the_schema(loop_dir):  # noqa: ANN001
    report = json.loads((loop_dir / 'loop' / 'report.json').read_text())
    assert set(report) >= {'baseline', 'effects', 'after', 'verdict', 'train', 'test'}
    assert report['verdict'] == 'explained'
    assert [e['name'] for e in report['effects']] == ['structure_growth']
    assert report['effects'][0]['params']['coeff_um_per_m'] == pytest.approx(15.0, rel=0.1)
    assert 'cross-validated' in report['effects'][0]['evidence']
    for part in ('baseline', 'after'):
        assert set(report[part]['rmse']) == {'deviation_um', 'front_bearing_C',
                                             'rear_bearing_C', 'nut_C'}
        assert len(report[part]['params']) == 4
    assert report['after']['rmse']['deviation_um'] < 1.0 < report['baseline']['rmse'][
        'deviation_um']
    assert report['test'] == [str(loop_dir / 'c3')]


def test_report_md_has_the_table_and_its_plots(loop_dir):  # noqa: ANN001
    md = (loop_dir / 'loop' / 'report.md').read_text()
    assert 'Verdict: **explained**; the final model is within the noise' in md
    assert 'structure_growth' in md
    row = re.search(r'\| deviation \[um\] \| ([0-9.]+) \| ([0-9.]+) \|', md)
    assert row and float(row.group(2)) < float(row.group(1))
    for name in re.findall(r'\]\(([^)]+\.png)\)', md):
        assert (loop_dir / 'loop' / name).stat().st_size > 10000, name
    assert len(re.findall(r'\.png\)', md)) == 3


def test_simulate_runs_model_yaml_as_it_is(loop_dir):  # noqa: ANN001
    model = loop_dir / 'loop' / 'model.yaml'
    data = yaml.safe_load(model.read_text())
    p = data['effects']['structure_growth']
    bare = loop_dir / 'bare.yaml'
    bare.write_text(yaml.safe_dump({**data, 'effects': {}}))
    runs = {}
    for name, cfg in (('model', model), ('bare', bare)):
        out = loop_dir / f'sim_{name}'
        assert main(['simulate', '--config', str(cfg), '--condition', '2', '--times',
                     '1800,10800', '--dx', '0.005', '--no-plots', '--out', str(out)]) == 0
        runs[name] = json.loads((out / 'summary.json').read_text())
    assert runs['model']['effects'] == {'structure_growth': pytest.approx(p)}
    x = np.array(runs['model']['targets_m'])
    for k, t in enumerate(runs['model']['t_s']):
        added = np.array(runs['model']['deviation_um'][k]) - np.array(
            runs['bare']['deviation_um'][k])
        # structure_growth: coeff * x * a(t), a = 1 - exp(-t / tau) while the axis runs
        expect = p['coeff_um_per_m'] * x * (1.0 - math.exp(-t / p['tau_s']))
        assert np.max(np.abs(added - expect)) < 1e-3, (t, added, expect)
