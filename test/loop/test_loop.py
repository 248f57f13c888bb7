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

"""The closed loop names the injected effect (plant finer than the model)."""

from __future__ import annotations

import numpy as np
import pytest

from ballscrew_thermal.core import diagnosis
from ballscrew_thermal.core import plant
from ballscrew_thermal.core.effects import lowpass


def test_lowpass_is_the_exact_recursion():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 5000.0, 2000))
    u = np.sin(t / 300.0)
    ref = np.empty_like(u)
    ref[0] = u[0]
    for i in range(1, t.size):
        e = np.exp(-(t[i] - t[i - 1]) / 20.0)
        ref[i] = e * ref[i - 1] + (1.0 - e) * u[i]
    assert np.max(np.abs(lowpass(t, u, 20.0) - ref)) < 1e-12


def _run(make_responses, effects, seed):  # noqa: ANN001, ANN202
    resp = make_responses(effects, ('1', '2', '4', '3'), seed=seed)
    return diagnosis.close_loop(resp[:3], resp[3:])[0]


def test_clean_data_verdict_none(make_responses):  # noqa: ANN001
    report = _run(make_responses, {}, 3)
    assert report['verdict'] == 'none' and report['effects'] == []


@pytest.mark.parametrize('name', ['sensor_lag', 'structure_growth'])
def test_named_effect_is_identified(make_responses, name):  # noqa: ANN001
    report = _run(make_responses, plant.parse_effects(name), 5)
    assert [e['name'] for e in report['effects']] == [name]
    assert report['after']['rmse']['deviation_um'] < 1.0
    assert max(v for k, v in report['after']['rmse'].items() if k.endswith('_C')) < 0.1


def test_hot_spot_is_located(make_responses):  # noqa: ANN001
    report = _run(make_responses, plant.parse_effects('hot_spot:s_m=1.0:power_w=6'), 7)
    assert report['verdict'] == 'unexplained'
    loc = report['effects'][-1]['location_m']
    assert loc[0] - 0.1 <= 1.0 <= loc[1] + 0.1, loc
