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

"""The randomised bench grades a case by the effects, the located source and the findings."""

from __future__ import annotations

import numpy as np

from ballscrew_thermal.commands.loop import finding_text, judge_draw, unit_of
from ballscrew_thermal.core import plant_families
from ballscrew_thermal.core.params import load_machine


def _report(found, findings=(), location=None):  # noqa: ANN001, ANN202
    effects = [{'name': n, 'form': 'basic', 'params': {}, 'stderr': {}} for n in found]
    for e in effects:
        if e['name'] == 'unexplained_source':
            e['location_m'] = location
    rmse = {'deviation_um': 0.6, 'front_bearing_C': 0.05}
    return {'effects': effects, 'findings': list(findings), 'baseline': {'rmse': rmse},
            'after': {'rmse': rmse}, 'noise': {'deviation_um': 0.5, 'temperature_c': 0.04}}


def test_a_case_is_right_only_with_the_expected_effects_and_findings():
    machine = load_machine()
    rng = np.random.default_rng(5)
    d = plant_families.draw(rng, machine, ['motor_heat'])
    assert judge_draw(d, _report(['motor_heat']))['right']
    case = judge_draw(d, _report(['motor_heat', 'ambient_drift']))
    assert not case['right'] and case['spurious'] == ['ambient_drift']
    # a boundary value reported off that is not: wrong
    off = {'kind': 'at_bound', 'param': 'q_rear_w_per_m2', 'side': 'lower', 'bound': 1000.0,
           'value': 1000.0}
    assert not judge_draw(d, _report(['motor_heat'], [off]))['right']
    b = plant_families.draw(rng, machine, ['boundary'])
    (want,) = b.expected_findings
    hit = {**off, 'param': want['param'], 'side': want['side']}
    assert judge_draw(b, _report([], [hit]))['right']
    assert not judge_draw(b, _report([]))['right']
    s = plant_families.draw(rng, machine, ['local_source'])
    a, z = s.source_s_m
    assert judge_draw(s, _report(['unexplained_source'], location=[a - 0.05, z]))['right']
    assert not judge_draw(s, _report(['unexplained_source'], location=[z + 0.3, z + 0.4]))['right']


def test_findings_read_in_words_with_units():
    f = {'kind': 'at_bound', 'param': 'q_rear_w_per_m2', 'side': 'lower', 'bound': 1000.0,
         'value': 1000.0, 'widened_box': [205.46, 5136.5], 'widened_value': 812.3,
         'widened_stderr': 4.2}
    text = finding_text(f)
    assert 'x2, rear bearing heat flux ended on the lower bound 1000 W/m^2' in text
    assert '812.3 +- 4.2 W/m^2' in text
    assert unit_of('beam_um_per_m2_k') == 'um/(m^2 K)' and unit_of('gain') == '1'
