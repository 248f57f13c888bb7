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

"""``python -m benchmarks.node --json``: one object, four variants, the targets judged."""

from __future__ import annotations

from benchmarks.node import variants_json


def figures(cpu: float) -> dict:
    return {'cpu_percent_of_one_core': cpu, 'latency_ms_median': 1.0, 'latency_ms_p99': 3.0,
            'latency_ms_max': 9.0, 'joint_states_sent': 2000,
            'joint_states_accepted_by_node': 2000, 'offsets_received': 2000,
            'machine_load_average_1min': 1.5}


def test_variants_json_has_the_figures_and_judges_the_targets():
    out = variants_json({'compiled_floor': figures(1.6), 'python_floor': figures(3.3),
                         'per_sample': figures(4.0), 'rate': figures(1.9)})
    assert list(out['variants']) == ['compiled_floor', 'python_floor', 'per_sample', 'rate']
    assert out['variants']['rate'] == {
        'cpu_percent': 1.9, 'latency_ms': {'p50': 1.0, 'p99': 3.0, 'max': 9.0}, 'sent': 2000,
        'accepted': 2000, 'offsets_received': 2000, 'machine_load_average_1min': 1.5}
    targets = out['targets']
    assert targets['rate_met'] and targets['per_sample_met']
    assert targets['per_sample_over_python_floor'] == round(4.0 / 3.3, 3)
    worse = variants_json({'compiled_floor': {'not measured': 'no C compiler'},
                           'python_floor': figures(3.3), 'per_sample': figures(5.5),
                           'rate': figures(2.3)})
    assert worse['variants']['compiled_floor'] == {'not_measured': 'no C compiler'}
    assert not worse['targets']['rate_met'] and not worse['targets']['per_sample_met']
    assert worse['targets']['observer_cpu_ratio'] is None and not worse['targets']['observer_met']


def test_variants_json_judges_the_observers_cpu():
    base = {'python_floor': figures(3.3), 'per_sample': figures(4.2)}
    out = variants_json({**base, 'per_sample_observer_off': figures(4.0)})
    assert out['targets']['observer_cpu_ratio'] == round(4.2 / 4.0, 3)
    assert out['targets']['observer_met']
    out = variants_json({**base, 'per_sample_observer_off': figures(2.0)})
    assert not out['targets']['observer_met']
