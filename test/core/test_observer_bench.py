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


"""``python -m benchmarks.observer``: its family cases and how they are judged."""

from __future__ import annotations

from benchmarks.observer import cases, DEFAULT_MODE, family_label, judge


def score(rmse_um: float, nis: float = 1.0) -> dict:
    return {'rmse_um': rmse_um, 'mean_nis_all': nis, 'flags': [], 'flux_multipliers': [1.0],
            'observer_step_ms': {'mean': 0.2, 'p99': 0.5}}


def test_family_cases_come_after_the_others_one_condition_each():
    out = cases(1, 1, 1, 1, 6)
    family = [c for c in out if c['case'].startswith('family')]
    assert [c['condition'] for c in family] == ['1', '2', '3', '4', '5', '1']
    assert len({c['family_seed'] for c in family}) == 6
    assert out[:4] == cases(1, 1, 1, 1)  # the other cases unchanged by asking for families


def test_family_label_names_effects_far_boundaries_and_missing_channels():
    held = {'effects': {'motor_heat': 'idle_run'}, 'missing': ['motor'],
            'boundary_over_file': {'q_front_w_per_m2': 1.1, 'h_forced_w_per_m2_k': 0.7}}
    assert family_label(held) == 'motor_heat idle_run, forced x0.70, no motor'
    assert family_label({'effects': {}, 'missing': [], 'boundary_over_file': {}}) == 'no effect'
    at_edge = {'effects': {}, 'missing': [], 'boundary_over_file': {'h_forced_w_per_m2_k': 0.75}}
    assert family_label(at_edge) == 'no effect'  # 25 % off is not far off


def test_judge_reports_the_family_cuts_and_worst_case():
    assert DEFAULT_MODE == 'state'  # the twin's default: the mode the targets judge

    def case(name: str, off: float, sf: float) -> dict:
        # the default (state) scores sf; state+fluxes is three times off: judged, it fails all
        scores = {'off': score(off), 'state': score(sf, nis=1.3),
                  'state+fluxes': score(3.0 * off)}
        if name.startswith('family'):  # after close-loop: off halved, the default at off
            scores['calibrated'] = {'off': score(off / 2), 'state': score(off / 2),
                                    'state+fluxes': score(3.0 * off)}
        return {'case': name, **scores}

    results = [case('clean_0', 1.0, 1.05), case('motor_0', 4.0, 1.0),
               case('family_0', 5.0, 1.0), case('family_1', 2.0, 2.1),
               case('family_2', 3.0, 1.5)]
    verdict = judge(results)
    assert verdict['family_cuts'] == [0.8, -0.05, 0.5]
    assert verdict['family_cut_median'] == 0.5
    assert verdict['family_worse_max'] == 0.05 and verdict['family_met']
    assert verdict['family_nis'] == [1.3, 1.3, 1.3]  # the default mode's
    assert verdict['calibrated_cuts'] == [0.0, 0.0, 0.0] and verdict['calibrated_met']
    assert verdict['cut_met'] and verdict['clean_met']
    worse = judge(results + [case('family_3', 2.0, 2.4)])
    assert worse['family_worse_max'] == 0.2 and not worse['family_met']
    assert 'family_cuts' not in judge(results[:2])
