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

from benchmarks import round_order
from benchmarks.node import median_rounds, variants_json


def figures(cpu: float) -> dict:
    return {'cpu_percent_of_one_core': cpu, 'latency_ms_median': 1.0, 'latency_ms_p99': 3.0,
            'latency_ms_max': 9.0, 'joint_states_sent': 2000,
            'joint_states_accepted_by_node': 2000, 'offsets_received': 2000,
            'machine_load_average_1min': 1.5, 'rss_mb_max': 80.0}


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


def test_rounds_take_turns_and_the_targets_are_judged_on_medians():
    """Three rounds: each variant first once; the medians judge, every round's share kept."""
    names = ['compiled_floor', 'python_floor', 'per_sample']
    orders = [round_order(names, k) for k in range(3)]
    assert [order[0] for order in orders] == names
    assert all(sorted(order) == sorted(names) for order in orders)
    cpu = {'python_floor': [3.0, 4.0, 5.0], 'per_sample': [4.5, 6.5, 5.0],
           'rate': [1.9, 2.4, 1.8]}
    rounds = [{name: figures(values[k]) for name, values in cpu.items()} for k in range(3)]
    rounds[1]['rate']['latency_ms_p99'] = 40.0
    merged = median_rounds(rounds)
    assert merged['per_sample']['cpu_percent_of_one_core'] == 5.0  # not the mean, 5.33
    assert merged['rate']['latency_ms_p99'] == 3.0
    assert merged['rate']['joint_states_sent'] == 6000
    assert merged['rate']['rounds'] == 3 and merged['rate']['latency_rounds'] == 3
    out = variants_json(merged)
    assert out['variants']['per_sample']['cpu_percent_rounds'] == [4.5, 6.5, 5.0]
    targets = out['targets']
    assert targets['per_sample_over_python_floor_rounds'] == [1.5, 1.625, 1.0]
    assert targets['per_sample_over_python_floor'] == 1.5  # the rounds' median ratio
    assert targets['per_sample_over_python_floor_of_medians'] == 1.25  # 5.0 / 4.0
    assert not targets['per_sample_met'] and targets['rate_met']  # rate: 1.9, the median
    rounds[2]['rate']['latency_ms_median'] = 'no stamped offset received'
    assert median_rounds(rounds)['rate']['latency_rounds'] == 2
    failed = median_rounds([{'compiled_floor': {'not measured': 'no compiler'}}] * 2)
    assert failed['compiled_floor'] == {'not measured': 'no compiler'}
    # a variant that failed in a later round only keeps the reason
    later = median_rounds([{'x': figures(1.0)}, {'x': {'not measured': 'r'}}])
    assert later['x'] == {'not measured': 'r'}
    rounds[1]['rate']['rss_mb_max'] = 120.0
    assert median_rounds(rounds)['rate']['rss_mb_max'] == 120.0  # the largest, any round
