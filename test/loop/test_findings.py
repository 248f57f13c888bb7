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
Honest bounds and uncertainties.

A value off the box is a finding, every parameter has a standard error that
resampling confirms, and an effect within two standard errors of zero is
dropped.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core import diagnosis, effects, plant
from ballscrew_thermal.core.params import load_conditions
from ballscrew_thermal.core.response import BOUNDARY_KEYS, observations_from_dataset, Responses
from ballscrew_thermal.io.dataset import dataset_in_memory


def _sets(machine, truth, names, seed, plant_tools, effects_=None):  # noqa: ANN001, ANN202
    settings, short = plant_tools
    conds = load_conditions()
    out = []
    for i, n in enumerate(names):
        data = plant.run_plant(truth, short(conds[n]), effects_ or {}, seed=seed + i,
                               settings=settings)
        out.append(Responses(machine, observations_from_dataset(
            dataset_in_memory(data, f'cond{n}'), machine)))
    return out


def test_a_boundary_value_below_the_box_is_a_finding(machine, plant_tools):  # noqa: ANN001
    truth = machine.with_boundary(q_rear_w_per_m2=700.0)  # Eq 35: 1000..1800
    sets = _sets(machine, truth, ('1', '2', '4', '3'), 41, plant_tools)
    report, base, final = diagnosis.close_loop(sets[:3], sets[3:], workers=1)
    assert report['effects'] == [] and report['verdict'] == 'none'
    (f,) = [f for f in report['findings'] if f['param'] == 'q_rear_w_per_m2']
    assert (f['kind'], f['side'], f['bound']) == ('at_bound', 'lower', 1000.0)
    assert f['value'] == pytest.approx(1000.0)
    assert f['widened_value'] == pytest.approx(700.0, rel=0.02)
    # the true value lies within three of its standard errors
    assert abs(f['widened_value'] - 700.0) < 3.0 * f['widened_stderr'] + 2.0
    assert report['after']['params']['q_rear_w_per_m2'] == pytest.approx(700.0, rel=0.02)
    assert report['after']['rmse']['deviation_um'] < 1.0
    assert not [g for g in report['findings'] if g['param'] != 'q_rear_w_per_m2']


def test_standard_errors_agree_with_resampling(machine, plant_tools):  # noqa: ANN001
    """Fisher standard errors of x1..x4 against refits on 40 noise draws of the same data."""
    (r,) = _sets(machine, machine, ('2',), 51, plant_tools)
    fitter = cal.Fitter([r])
    fit0 = fitter.run()
    se = fitter.standard_errors(fit0)['boundary']
    truth_rows = cal.predict_rows(r, fit0, 'full')
    rng = np.random.default_rng(7)
    sigma = np.empty(r.full.n_rows)
    for ch, sl in r.full.slices.items():
        sigma[sl] = r.obs.sigma[ch]
    d = fitter.designs[0]
    got = []
    for _ in range(40):
        d.y = r.fit.aggregate(truth_rows + sigma * rng.standard_normal(sigma.size))
        f = fitter.run(fit0, scan=False)
        got.append([f.boundary[k] for k in BOUNDARY_KEYS])
    spread = np.std(got, axis=0, ddof=1)
    ratio = spread / np.array([se[k] for k in BOUNDARY_KEYS])
    # 40 draws estimate a standard deviation within about +-25 % (2 sigma)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


def test_a_near_zero_effect_is_pruned(machine, plant_tools):  # noqa: ANN001
    clean = _sets(machine, machine, ('1', '2', '4'), 61, plant_tools)
    setup = diagnosis.Setup(diagnosis.choose_forms(clean)[0], cal.calibration_box(machine))
    forms = {'motor_heat': 'warm_up'}
    cand = diagnosis.evaluate(clean, ('motor_heat',), None, setup, forms)
    assert abs(cand.fit.effects['motor_heat']['power_w']) < 1.0
    assert 'motor_heat' in diagnosis.insignificant(clean, cand, setup)
    heated = _sets(machine, machine, ('1', '2', '4'), 61, plant_tools,
                   plant.parse_effects('motor_heat'))
    real = diagnosis.evaluate(heated, ('motor_heat',), None, setup, forms)
    assert real.fit.effects['motor_heat']['power_w'] == pytest.approx(4.0, rel=0.15)
    assert diagnosis.insignificant(heated, real, setup) == {}
    # an amplitude the search carries (friction's coefficient): the same test on it
    fric = diagnosis.evaluate(clean, ('friction_temperature',), None, setup)
    why = diagnosis.insignificant(clean, fric, setup)
    assert set(why) == {'friction_temperature'}, (fric.fit.effects, why)


def test_forms_follow_the_channels_of_the_data(machine, make_responses):  # noqa: ANN001
    (r,) = make_responses({}, ('5',), seed=71)
    t = np.arange(0.0, r.obs.t_end_s, 1.0)
    full = {'ambient_1': (t, 20.0 + 0 * t), 'motor': (t, 25.0 + 0 * t),
            'slide': (t, 20.0 + 0 * t), 'beam': (t, 20.0 + 0 * t)}

    def with_inputs(names):  # noqa: ANN001, ANN202
        meas = effects.Measured.from_series(r.obs.t_end_s, {k: full[k] for k in names}, 20.0)
        return types.SimpleNamespace(obs=dataclasses.replace(r.obs, measured=meas))

    options, notes = diagnosis.choose_forms([with_inputs(full)])
    assert options['motor_heat'] == ('driven', 'warm_up', 'idle', 'idle_lagged', 'two_lag')
    assert options['structure_growth'] == ('driven', 'warm_up')
    assert notes == [f'motor_heat: no motor and front_bearing sensor in cond5: the {f} '
                     'form is not tried' for f in ('coupled', 'node')]
    full['front_bearing'] = (t, 20.0 + 0 * t)
    options, notes = diagnosis.choose_forms([with_inputs(full)])
    assert options['motor_heat'] == ('driven', 'coupled', 'node', 'warm_up', 'idle',
                                     'idle_lagged', 'two_lag')
    assert notes == []
    options, notes = diagnosis.choose_forms([with_inputs(full), with_inputs(['ambient_1'])])
    assert options['motor_heat'] == ('warm_up', 'idle', 'idle_lagged', 'two_lag')
    assert options['structure_growth'] == ('warm_up',)
    assert any('motor_heat: no motor sensor' in n for n in notes)
    assert 'motor_heat: its warm_up or idle or idle_lagged or two_lag form stands in' in notes
    assert any('structure_growth: no slide or beam sensor' in n for n in notes)
    # a data set without ambient sensors says it keeps the ambient constant
    data = plant.run_plant(machine, load_conditions()['5'], {}, seed=3)
    hall = float(np.mean(data['temperatures']['ambient_1'][1]))  # this plant's hall
    data['temperatures'] = {k: v for k, v in data['temperatures'].items()
                            if not k.startswith('ambient')}
    at_hall = dataclasses.replace(machine, ambient_c=round(hall, 1))
    obs = observations_from_dataset(dataset_in_memory(data), at_hall)
    # without ambient sensors the air and the cold start are the machine's ambient_c
    assert not obs.measured.ambient_measured
    np.testing.assert_array_equal(obs.measured.ambient_c, at_hall.ambient_c)
    assert obs.initial_c == at_hall.ambient_c
    assert any('no ambient sensors' in n and 'ambient_c' in n for n in obs.notes)
    assert not any('first minute' in n for n in obs.notes)
    # a machine file whose ambient_c is not the hall's: said, with the sensors' reading
    off = dataclasses.replace(machine, ambient_c=round(hall, 1) + 3.0)
    obs = observations_from_dataset(dataset_in_memory(data), off)
    assert obs.initial_c == off.ambient_c
    assert any('first minute' in n and '-2.' in n for n in obs.notes), obs.notes


def _objective(train, fit_, forms):  # noqa: ANN001, ANN202
    """Weighted Eq 36 at a fit's nonlinear parameters, the linear ones refitted."""
    fitter = cal.Fitter(train, tuple(forms), forms=forms)
    nl = {k: dict(v) for k, v in fit_.effects.items()}
    normals = fitter.normals(fit_.boundary['h_forced_w_per_m2_k'], nl)
    theta = fitter.linear(normals)
    return sum(n.value(theta) for n in normals)


def test_a_richer_form_starts_where_the_simpler_fit_ended(machine, make_responses):  # noqa: ANN001
    lag = {'sensor_lag': {'tau_s': 600.0, 'gain': 0.7}}
    train = make_responses(lag, ('1', '2'), seed=81)
    basic = cal.Fitter(train, ('sensor_lag',)).run()
    assert basic.effects['sensor_lag']['tau_s'] == pytest.approx(600.0, rel=0.1)
    # basic -> housing: every housing at the basic lag is the same model
    housing = diagnosis.refined_start(basic, 'sensor_lag', 'housing')
    assert housing.forms['sensor_lag'] == 'housing'
    assert _objective(train, housing, {'sensor_lag': 'housing'}) == pytest.approx(
        basic.objective, rel=1e-9)
    # housing -> second_order: the lag split in two, each housing's sum of lags kept
    second = diagnosis.refined_start(housing, 'sensor_lag', 'second_order')
    p = second.effects['sensor_lag']
    assert second.forms['sensor_lag'] == 'second_order'
    assert p['front_tau_s'] + p['front_tau2_s'] == pytest.approx(600.0, rel=0.1)
    # and back: the simpler form refitted from a richer fit starts at the same lags
    back = diagnosis.nested_start(second, 'sensor_lag', 'housing').effects['sensor_lag']
    assert back == pytest.approx(housing.effects['sensor_lag'], rel=1e-12)
    basic_again = diagnosis.nested_start(housing, 'sensor_lag', 'basic').effects['sensor_lag']
    assert basic_again == pytest.approx(basic.effects['sensor_lag'], rel=1e-12)
    # housing -> housing_air: the air's share 0 is the same model, and back
    air = diagnosis.refined_start(housing, 'sensor_lag', 'housing_air')
    assert air.forms['sensor_lag'] == 'housing_air'
    assert _objective(train, air, {'sensor_lag': 'housing_air'}) == pytest.approx(
        basic.objective, rel=1e-9)
    back = diagnosis.nested_start(air, 'sensor_lag', 'housing').effects['sensor_lag']
    assert back == pytest.approx(housing.effects['sensor_lag'], rel=1e-12)
    # a second stage of 10 s is the first-order model, to its share of the lag
    short_ = dataclasses.replace(second, effects={'sensor_lag': {
        **p, **{f'{h}_{k}': housing.effects['sensor_lag'][f'{h}_{k}']
                for h in ('front', 'rear', 'nut') for k in ('tau_s', 'gain')},
        **{f'{h}_tau2_s': 10.0 for h in ('front', 'rear', 'nut')}}})
    first = _objective(train, housing, {'sensor_lag': 'housing'})
    # (objective ~2 for two data sets at the noise: a 10-s stage adds less than 10 %)
    assert _objective(train, short_, {'sensor_lag': 'second_order'}) == pytest.approx(
        first, rel=0.1)


def test_two_warm_ups_start_from_one_at_each_ratio_of_lags(  # noqa: ANN001
        machine, make_responses):
    train = make_responses({'motor_heat': {'power_w': 4.0, 'tau_s': 1200.0}}, ('1', '2'),
                           seed=83)
    one = cal.Fitter(train, ('motor_heat',)).run()
    starts = diagnosis.refined_starts(one, 'motor_heat', 'two_lag')
    tau = one.effects['motor_heat']['tau_s']
    assert [s.effects['motor_heat']['tau2_s'] / tau for s in starts] == pytest.approx(
        list(diagnosis.SECOND_LAG_RATIOS))
    for s in starts:
        assert s.forms['motor_heat'] == 'two_lag'
        # the second warm-up of no power and the idle heat refitted: no worse than one
        assert _objective(train, s, {'motor_heat': 'two_lag'}) <= one.objective * (1 + 1e-6)
    assert len(diagnosis.refined_starts(one, 'motor_heat', 'idle')) == 1


def test_a_parameter_on_its_plausible_range_is_a_finding_a_physical_end_is_not():
    lag = {**{f'{h}_tau_s': 600.0 for h in ('front', 'rear', 'nut')},
           **{f'{h}_gain': 0.7 for h in ('front', 'rear', 'nut')}}
    lag['rear_gain'] = 1.2  # the top of the plausible gains
    fit = cal.Fit({}, {'sensor_lag': {**lag, 'air_share': 1.0},
                       'friction_temperature': {'coeff_per_k': 0.03, 'decay_per_k': 0.0}})
    found = diagnosis._param_findings(fit, fit.forms)  # noqa: SLF001
    # a share of 1 (a housing node) and no decay (the basic law) are ends of the physics
    assert [(f['param'], f['side'], f['bound']) for f in found] == [
        ('sensor_lag.rear_gain', 'upper', 1.2)]


def _trace_on_scores(machine, monkeypatch, scores, motor_forms,  # noqa: ANN001, ANN202
                     lag_forms=('basic',)):  # noqa: ANN001
    """:func:`diagnosis.trace` where each model scores as ``scores`` says (else 400)."""
    setup = diagnosis.Setup({**{e: ('basic',) for e in diagnosis.NAMED}, 'sensor_lag': lag_forms,
                             'ambient_drift': ('ramp',), 'structure_growth': ('warm_up',),
                             'motor_heat': motor_forms,
                             'unexplained_source': ('switched',)}, cal.EQ35_BOUNDS)
    boundary = dict(zip(BOUNDARY_KEYS, (1788.6, 1027.3, 605.7, 67.2)))
    train = [types.SimpleNamespace(machine=machine)] * 3

    def evaluate(train_, effects_, start, setup_=None,  # noqa: ANN001, ANN202
                 forms=None, quick=False):  # noqa: ANN001
        forms_ = setup.forms(effects_, forms)
        params = {e: dict(zip(spec.params, spec.default)) for e in effects_
                  for spec in [diagnosis.REGISTRY[e].form(forms_[e])]}
        score = scores.get(tuple(sorted(forms_.items())), 400.0)
        return diagnosis.Candidate(tuple(effects_), cal.Fit(boundary, params, 3.0 * score),
                                   score, score)

    monkeypatch.setattr(diagnosis, 'evaluate', evaluate)
    monkeypatch.setattr(diagnosis, 'insignificant', lambda *a: {})
    monkeypatch.setattr(diagnosis, '_source_as_boundary', lambda tr, cur, st, *a: (cur, st))
    return diagnosis.trace(train, setup=setup)


def test_richer_forms_are_tried_again_beside_a_source(machine, monkeypatch):  # noqa: ANN001
    # scores of a loop like draw 4 of the randomised bench (a motor of two lags in series
    # and a source): two_lag does no better than idle alone, but beside the source it is
    # the model (2.0 against idle's 6.1), and only beside it is the source where it is
    scores = {(): 464.0, (('motor_heat', 'warm_up'),): 112.0,
              (('motor_heat', 'idle'),): 24.3, (('motor_heat', 'idle_lagged'),): 24.0,
              (('motor_heat', 'two_lag'),): 25.0,
              (('motor_heat', 'idle'), ('unexplained_source', 'switched')): 6.06,
              (('motor_heat', 'idle_lagged'), ('unexplained_source', 'switched')): 5.05,
              (('motor_heat', 'two_lag'), ('unexplained_source', 'switched')): 2.02}
    _, chosen, tried, _ = _trace_on_scores(
        machine, monkeypatch, scores, ('warm_up', 'idle', 'idle_lagged', 'two_lag'))
    assert chosen.forms == {'motor_heat': 'two_lag', 'unexplained_source': 'switched'}
    assert chosen.score == pytest.approx(2.02)
    # two_lag was tried alone from each start (and not kept), then again beside the source
    two_lag = [t['effects'] for t in tried if t['forms'].get('motor_heat') == 'two_lag']
    n = len(diagnosis.SECOND_LAG_RATIOS)
    assert two_lag[:2 * n] == [['motor_heat']] * n + [['motor_heat', 'unexplained_source']] * n


def test_a_form_that_loses_the_round_can_refine_past_the_winner(
        machine, monkeypatch):  # noqa: ANN001
    # like draw 20 of seed 1 (a motor heated at idle and through two lags in series): the
    # driven form wins the round, but warm_up refines to two_lag, which beats it
    scores = {(): 1620.0, (('motor_heat', 'driven'),): 13.8,
              (('motor_heat', 'warm_up'),): 22.1, (('motor_heat', 'idle'),): 5.3,
              (('motor_heat', 'two_lag'),): 1.6, (('motor_heat', 'idle_lagged'),): 5.4}
    _, chosen, _, _ = _trace_on_scores(
        machine, monkeypatch, scores, ('driven', 'warm_up', 'idle', 'idle_lagged', 'two_lag'))
    assert chosen.forms == {'motor_heat': 'two_lag'}
    assert chosen.score == pytest.approx(1.6)
    # and where what the others refine to scores worse, the winner stays
    scores[(('motor_heat', 'two_lag'),)] = 20.0
    scores[(('motor_heat', 'idle'),)] = 21.0
    _, chosen, _, _ = _trace_on_scores(
        machine, monkeypatch, scores, ('driven', 'warm_up', 'idle', 'idle_lagged', 'two_lag'))
    assert chosen.forms == {'motor_heat': 'driven'}


def test_a_form_is_refined_again_beside_the_richer_form_of_another(
        machine, monkeypatch):  # noqa: ANN001
    # the lag's own housings gain only beside the motor's two lags: warm_up refines to
    # two_lag after the lag's housings were tried beside warm_up, so they are tried again
    lag, motor = 'sensor_lag', 'motor_heat'
    scores = {(): 500.0, ((lag, 'basic'),): 100.0, ((lag, 'housing'),): 99.0,
              ((motor, 'driven'), (lag, 'basic')): 50.0,
              ((motor, 'driven'), (lag, 'housing')): 49.0,
              ((motor, 'warm_up'), (lag, 'basic')): 60.0,
              ((motor, 'two_lag'), (lag, 'basic')): 10.0,
              ((motor, 'two_lag'), (lag, 'housing')): 2.0}
    _, chosen, _, _ = _trace_on_scores(machine, monkeypatch, scores,
                                       ('driven', 'warm_up', 'idle', 'idle_lagged', 'two_lag'),
                                       ('basic', 'housing'))
    assert chosen.forms == {lag: 'housing', motor: 'two_lag'}
    assert chosen.score == pytest.approx(2.0)
