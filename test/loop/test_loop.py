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
The closed loop names the injected effect (plant finer than the model).

The data sets are the shortened ones of ``conftest`` (1.5 h of each
condition, 0.5 h rest, plant at 2 mm / 15 s): long enough for every effect's
time constant at the plant defaults (sensor lag 900 s, motor warm-up 1800 s,
structure growth 3600 s, about 1.5 time constants), so each effect still
leaves its signature; the bench (``close-loop-bench``) runs the full length.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from ballscrew_thermal.core import diagnosis
from ballscrew_thermal.core import plant
from ballscrew_thermal.core.effect_specs import REGISTRY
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


def test_lowpass_linear_hold_on_coarse_samples():
    """Linear hold on 30-s samples matches the lag of a 0.05-s sampled input."""
    fine = np.arange(0.0, 6000.0, 0.05)
    coarse = np.arange(0.0, 6000.0, 30.0)
    ref = np.interp(coarse, fine, lowpass(fine, np.sin(fine / 300.0), 60.0))
    lin = lowpass(coarse, np.sin(coarse / 300.0), 60.0, 'linear')
    held = lowpass(coarse, np.sin(coarse / 300.0), 60.0)
    assert np.max(np.abs(lin - ref)) < 2e-3
    # the zero hold is 15 s early on the same samples: 30 times worse
    assert np.max(np.abs(held - ref)) > 0.04


def _run(make_responses, effects, seed):  # noqa: ANN001, ANN202
    resp = make_responses(effects, ('1', '2', '4', '3'), seed=seed)
    return diagnosis.close_loop(resp[:3], resp[3:])[0]


def _sensor_after(report):  # noqa: ANN001, ANN202
    return max(v for k, v in report['after']['rmse'].items() if k.endswith('_C'))


_FIT = types.SimpleNamespace(objective=0.0)  # a fit whose objective passes the first test


def _set(errors, sigma):  # noqa: ANN001, ANN202
    """Return a data set stand-in whose prediction misses each channel by ``errors[ch]``."""
    slices, start = {}, 0
    for ch, e in errors.items():
        slices[ch] = slice(start, start + len(e))
        start += len(e)
    full = types.SimpleNamespace(values=np.zeros(start), slices=slices)
    obs = types.SimpleNamespace(channels=tuple(errors), sigma=sigma)
    return types.SimpleNamespace(full=full, obs=obs,
                                 err=np.concatenate([np.asarray(e) for e in errors.values()]))


@pytest.mark.parametrize('dev_chi2, within', [(1.6, False), (1.4, True)])
def test_within_noise_is_every_channel_not_their_mean(monkeypatch, dev_chi2,  # noqa: ANN001
                                                      within):  # noqa: ANN001
    # the nut at its noise (chi2 1), the deviation at dev_chi2: the mean of the two
    # channels, 1.3 or 1.2, is below NOISE_CHI2 = 1.5 either way
    monkeypatch.setattr(diagnosis.cal, 'predict_rows', lambda r, fit: r.full.values + r.err)
    sigma = {'nut': 0.04, 'deviation': 0.5}
    s = _set({'nut': np.full(200, 0.04), 'deviation': np.full(10, 0.5 * np.sqrt(dev_chi2))},
             sigma)
    assert diagnosis.NOISE_CHI2 == 1.5
    assert diagnosis.within_noise([s], _FIT) is within


def test_within_noise_pools_the_samples_of_all_sets(monkeypatch):  # noqa: ANN001
    monkeypatch.setattr(diagnosis.cal, 'predict_rows', lambda r, fit: r.full.values + r.err)
    sigma = {'deviation': 0.5}
    # chi2 2.0 on 10 samples and 1.0 on 30: pooled (20 + 30) / 40 = 1.25, within; the mean
    # of the sets' figures, 1.5, would not be
    a = _set({'deviation': np.full(10, 0.5 * np.sqrt(2.0))}, sigma)
    b = _set({'deviation': np.full(30, 0.5)}, sigma)
    assert diagnosis.within_noise([a, b], _FIT)
    # the objective per set at NOISE_CHI2: not within noise, whatever the channels
    assert not diagnosis.within_noise([a, b], types.SimpleNamespace(objective=3.0))
    c = _set({'deviation': np.full(30, 0.5 * np.sqrt(1.2))}, sigma)  # (20 + 36) / 40 = 1.4
    assert diagnosis.within_noise([a, c], _FIT)
    d = _set({'deviation': np.full(30, 0.5 * np.sqrt(1.4))}, sigma)  # (20 + 42) / 40 = 1.55
    assert not diagnosis.within_noise([a, d], _FIT)
    # a channel without samples (all dropped out) says nothing either way
    sigma = {'deviation': 0.5, 'nut': 0.04}
    e = _set({'deviation': np.full(30, 0.5), 'nut': np.zeros(0)}, sigma)
    assert diagnosis.within_noise([e], _FIT)


def test_clean_data_verdict_none(make_responses):  # noqa: ANN001
    resp = make_responses({}, ('1', '2', '4', '3'), seed=3)
    heard: list[str] = []
    report = diagnosis.close_loop(resp[:3], resp[3:], progress=heard.append)[0]
    assert report['verdict'] == 'none' and report['effects'] == []
    # the progress callback hears of the baseline and of every candidate scored
    assert heard[0].startswith('baseline: cv ')
    assert len(heard) == 1 + len(report['candidates'])
    assert report['baseline_within_noise']
    got = [report['after']['params'][k] for k in sorted(report['after']['params'])]
    # h, q_front, q_nut, q_rear of Table 3 (sorted keys)
    assert np.allclose(got, [67.2, 1788.6, 605.7, 1027.3], rtol=0.02), got


#: Injected parameters per effect (plant defaults) and the relative tolerance of
#: their recovery on the short data sets.
TOLERANCE = {'ambient_drift': 0.05, 'sensor_lag': 0.05, 'motor_heat': 0.15,
             'friction_temperature': 0.15, 'structure_growth': 0.1}


@pytest.mark.parametrize('name', sorted(TOLERANCE))
def test_named_effect_is_identified(make_responses, name):  # noqa: ANN001
    report = _run(make_responses, plant.parse_effects(name), 5)
    assert [e['name'] for e in report['effects']] == [name]
    assert report['verdict'] == 'explained'
    spec = REGISTRY[name]
    got = report['effects'][0]['params']
    for key, truth in zip(spec.params, spec.default):
        assert got[key] == pytest.approx(truth, rel=TOLERANCE[name]), (key, got)
    assert report['after']['rmse']['deviation_um'] < 1.0
    assert _sensor_after(report) < 0.1
    # the baseline misses it: after beats before on the held-out set
    before = report['baseline']['rmse']
    worst_before = max(before['deviation_um'] / 0.5,
                       max(v for k, v in before.items() if k.endswith('_C')) / 0.04)
    assert worst_before > 1.3


def test_two_effects_are_both_found(make_responses):  # noqa: ANN001
    report = _run(make_responses, plant.parse_effects('sensor_lag,structure_growth'), 9)
    assert sorted(e['name'] for e in report['effects']) == ['sensor_lag', 'structure_growth']
    lag = next(e for e in report['effects'] if e['name'] == 'sensor_lag')['params']
    assert lag['tau_s'] == pytest.approx(900.0, rel=0.05)
    assert report['after']['rmse']['deviation_um'] < 1.0
    assert _sensor_after(report) < 0.1


def test_hot_spot_is_located(make_responses):  # noqa: ANN001
    report = _run(make_responses, plant.parse_effects('hot_spot:s_m=1.0:power_w=6'), 7)
    assert report['verdict'] == 'unexplained'
    assert [e['name'] for e in report['effects']] == ['unexplained_source']
    loc = report['effects'][-1]['location_m']
    assert loc[0] - 0.1 <= 1.0 <= loc[1] + 0.1, loc
