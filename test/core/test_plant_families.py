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

"""The randomised plant against hand calculations, today's plant and its own contract."""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ballscrew_thermal.core import plant, plant_families as pf
from ballscrew_thermal.core.params import load_conditions, load_machine

MACHINE = load_machine()
CONDITIONS = load_conditions()
#: 5 mm / 30 s and sensors at 0.1 Hz: for checks that do not need the plant's grid
COARSE = dataclasses.replace(plant.PlantSettings(), sensor_rate_hz=0.1, dx_m=0.005, dt_s=30.0)


def _flat(t_s):  # noqa: ANN001, ANN202 - a constant hall, for comparisons
    return np.zeros_like(t_s)


def _draw(kinds, seed=11):  # noqa: ANN001, ANN202
    return pf.draw(np.random.default_rng(seed), MACHINE, kinds)


def _run(d, condition='2', seed=2, course=lambda rng, t: _flat(t),  # noqa: ANN001, ANN202
         settings=plant.PlantSettings()):
    return pf.simulate_draw(MACHINE, CONDITIONS[condition], d, seed=seed, course=course,
                            settings=settings)[0]


def test_module_imports_none_of_the_library_it_tests():
    tree = ast.parse(Path(pf.__file__).read_text(encoding='utf8'))
    names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    banned = {f'ballscrew_thermal.core.{m}' for m in
              ('effects', 'calibration', 'response', 'diagnosis')}
    assert not names & banned


def test_draws_and_data_sets_are_deterministic_per_seed():
    a, b = _draw(None, 5), _draw(None, 5)
    assert a == b
    seeds = {pf.dataset_seed(a, c) for c in '12345'}
    assert len(seeds) == 5 and pf.dataset_seed(b, '3') == pf.dataset_seed(a, '3')
    d = _draw(['motor_heat', 'ambient_drift'])
    one = pf.run_draw(MACHINE, CONDITIONS['4'], d, seed=3, settings=COARSE)
    two = pf.run_draw(MACHINE, CONDITIONS['4'], d, seed=3, settings=COARSE)
    other = pf.run_draw(MACHINE, CONDITIONS['4'], d, seed=4, settings=COARSE)
    for name, (t, v, _) in one['temperatures'].items():
        np.testing.assert_array_equal(v, two['temperatures'][name][1])
    np.testing.assert_array_equal(one['sweeps'][2], two['sweeps'][2])
    # another data set of the same machine: another hall course and another cold start
    amb = one['temperatures']['ambient_1'][1]
    amb_other = other['temperatures']['ambient_1'][1]
    assert abs(float(np.mean(amb) - np.mean(amb_other))) > 0.05


def test_kinds_set_expected_names_and_missing_channels():
    d = _draw(['local_source', 'friction_temperature', 'no_motor', 'no_ambient'])
    assert d.expected == ('friction_temperature', 'unexplained_source')
    assert d.missing_channels == ('motor', 'ambient_1', 'ambient_2')
    lo, hi = d.source_s_m
    src = d.effects['local_source']
    assert hi - lo == pytest.approx(src['width_m'])
    assert MACHINE.front_bearing.width_m + 0.15 <= lo < hi <= 0.46 + 0.8 + 0.12
    assert _draw(['clean']).expected == () and _draw([]).effects == {}
    with pytest.raises(ValueError, match="kinds: unknown 'hot_spot'"):
        _draw(['hot_spot'])


def test_random_kinds_have_the_bench_frequencies_and_eq35_is_kept():
    rng = np.random.default_rng(0)
    draws = [pf.draw(rng, MACHINE) for _ in range(600)]
    clean = sum(not d.expected and not d.expected_findings for d in draws) / 600
    boxed = sum(bool(d.expected_findings) for d in draws) / 600
    pairs = sum(len(d.expected) == 2 for d in draws) / 600
    missing = sum(bool(d.missing_channels) for d in draws) / 600
    assert 0.11 < clean < 0.19 and 0.07 < boxed < 0.13 and 0.16 < pairs < 0.24
    assert 0.2 < missing < 0.3
    for d in draws:
        outside = {k for k, (lo, hi) in pf.EQ35_BOX.items()
                   if not lo <= d.boundary[k] <= hi}
        assert outside == {f['param'] for f in d.expected_findings}
        for f in d.expected_findings:
            lo, hi = pf.EQ35_BOX[f['param']]
            value = d.boundary[f['param']]
            assert (value < lo) if f['side'] == 'lower' else (value > hi)
            assert f['bound'] == (lo if f['side'] == 'lower' else hi)
            assert 0.6 * lo <= value <= 1.4 * hi


def test_clean_draw_equals_todays_plant_within_noise():
    """Same boundary, no effect, a constant hall: core.plant's data within noise."""
    d = _draw(['clean'])
    run = _run(d, seed=5)
    ref = plant.run_plant(MACHINE.with_boundary(**d.boundary), CONDITIONS['2'], {}, seed=5)
    noise = math.sqrt(0.03 ** 2 + 0.1 ** 2 / 12.0)
    for name in ('front_bearing', 'rear_bearing', 'nut'):
        t, v, _ = ref['temperatures'][name]
        diff = v - np.interp(t - pf.EPOCH_S, run.t_s, run.readings[name])
        assert abs(float(diff.mean())) < 0.01
        assert float(np.sqrt(np.mean(diff ** 2))) < 1.2 * noise
    dev = ref['sweeps'][2].reshape(run.deviation_um.shape) - run.deviation_um
    assert float(np.sqrt(np.mean(dev ** 2))) < 0.6
    assert 20.0 < float(run.deviation_um.max()) < 45.0


def test_local_source_energy_against_the_heat_balance():
    d = _draw(['local_source'])
    src = dict(d.effects['local_source'], power_w=5.0, t_on_s=1234.0)
    with_src = _run(dataclasses.replace(d, effects={'local_source': src}), settings=COARSE)
    without = _run(dataclasses.replace(d, effects={}), settings=COARSE)
    # hand: 5 W while the axis runs after t_on; condition 2 runs 0..10800 s
    energy = 5.0 * (10800.0 - 1234.0)
    assert float(np.sum(with_src.source_w) * 30.0) == pytest.approx(energy, rel=1e-9)
    # the field: stored + convected grows by exactly the source's energy
    gain = sum(with_src.energy[k] - without.energy[k] for k in ('stored_j', 'convected_j'))
    assert gain == pytest.approx(energy, rel=2e-3)
    # and the warmest change of the field lies at the source's interval (30 min after
    # the source stopped: diffused by sqrt(a t) = 20 mm)
    lo, hi = src['centre_m'] - src['width_m'] / 2, src['centre_m'] + src['width_m'] / 2
    peak = with_src.s_m[np.argmax(with_src.final_c - without.final_c)]
    assert lo - 0.02 <= peak <= hi + 0.02


def test_motor_coupling_heat_sign_and_size_by_a_fin_estimate():
    """P = G (T_m - T_c); the seat's rise from it as a fin fed at its end."""
    d = _draw(['motor_heat'])
    mh = dict(d.effects['motor_heat'], form='conductance', g_w_per_k=0.4, coupling_m=0.02)
    run = _run(dataclasses.replace(d, effects={'motor_heat': mh}))
    ref = _run(dataclasses.replace(d, effects={}))
    k = int(np.searchsorted(run.step_t_s, 10800.0))
    power = run.motor_w[k]
    # heat flows from the warmer to the colder side: in at the end of the run, out
    # early on while the seat warms faster than the motor (tau 20-60 min)
    assert power > 0.3
    at = run.step_t_s.astype(int) - 10  # the step starts: P is set from the field there
    gap = run.motor_c[at] - run.shaft['front_bearing'][at]
    clear = np.abs(gap) > 0.2
    assert np.any(gap[clear] < 0.0) and np.any(gap[clear] > 0.0)
    np.testing.assert_array_equal(np.sign(run.motor_w[clear]), np.sign(gap[clear]))
    assert power == pytest.approx(0.4 * (run.readings['motor'][10800]
                                         - run.shaft['front_bearing'][10800]), rel=0.15)
    # at rest the motor falls to its idle level, below the shaft: heat flows back
    assert run.motor_w[-1] < power
    # hand: quasi-steady fin, length sqrt(lambda A / (h pi d)), plus half the seat
    dia, lam = MACHINE.screw.diameter_m, MACHINE.material.conductivity_w_per_m_k
    area = math.pi * dia ** 2 / 4.0
    fin = math.sqrt(lam * area / (d.boundary['h_forced_w_per_m2_k'] * math.pi * dia))
    rise = power * (fin + MACHINE.front_bearing.width_m / 2.0) / (lam * area)
    seen = run.shaft['front_bearing'][10800] - ref.shaft['front_bearing'][10800]
    assert seen == pytest.approx(rise, rel=0.1)
    assert float(np.sum(run.motor_w) * 10.0) == pytest.approx(
        run.energy['heat_in_j'] - ref.energy['heat_in_j'], rel=1e-9)


def test_lag_is_the_exact_first_order_step_response():
    t = np.arange(0.0, 3000.0, 1.0)
    y = pf.lag(np.ones_like(t), 1.0, 400.0, 0.0)
    np.testing.assert_allclose(y, -np.expm1(-t / 400.0), atol=1e-12)


def test_sensor_lag_per_housing_against_the_trapezoidal_rule():
    d = _draw(['sensor_lag'])
    params = {'form': 'first_order'}
    taus = {'front_bearing': 300.0, 'rear_bearing': 900.0, 'nut': 1500.0}
    gains = {'front_bearing': 0.9, 'rear_bearing': 0.75, 'nut': 0.6}
    for name in pf.HOUSINGS:
        params[f'{name}_tau_s'], params[f'{name}_gain'] = taus[name], gains[name]
    run = _run(dataclasses.replace(d, effects={'sensor_lag': params}),
               course=lambda rng, t: 0.5 * np.sin(t / 3000.0))
    amb = 0.5 * (run.readings['ambient_1'] + run.readings['ambient_2'])
    for name in pf.HOUSINGS:
        # independent: the trapezoidal rule (input linear between samples), not the
        # exact hold of pf.lag; the two differ by half a sample of delay
        u, k = run.shaft[name] - amb, 0.5 / taus[name]
        y = np.zeros_like(u)
        for n in range(1, u.size):
            y[n] = (y[n - 1] * (1.0 - k) + k * (u[n] + u[n - 1])) / (1.0 + k)
        assert np.max(np.abs(run.readings[name] - (amb + gains[name] * y))) < 0.01
    # different couplings: the 5 min housing follows its shaft closer than the 15 min one
    late = 3600
    ratio = {n: (run.readings[n][late] - amb[late]) / (run.shaft[n][late] - amb[late])
             for n in ('front_bearing', 'rear_bearing')}
    assert ratio['front_bearing'] > ratio['rear_bearing'] + 0.1


@pytest.mark.parametrize('form, check', [
    ('saturating', lambda p, t: p['amplitude_k'] * (1 - math.exp(-t / p['tau_s']))),
    ('s_curve', None), ('running', None)])
def test_ambient_drift_is_the_air_the_ambient_sensors_miss(form, check):  # noqa: ANN001
    d = _draw(['ambient_drift'])
    base = {'amplitude_k': 1.5, 'tau_s': 3600.0, 't_half_s': 5400.0, 'width_s': 1200.0}
    run = _run(dataclasses.replace(d, effects={'ambient_drift': dict(base, form=form)}),
               condition='4', settings=COARSE)
    amb = 0.5 * (run.readings['ambient_1'] + run.readings['ambient_2'])
    d_t = run.air_c - amb  # at 0.1 Hz: sample i is 10 i seconds
    assert d_t[0] == pytest.approx(0.0, abs=1e-12)
    if check is not None:
        assert d_t[360] == pytest.approx(check(base, 3600.0), rel=1e-9)
    if form == 's_curve':
        assert d_t[540] == pytest.approx(0.75, rel=0.2)  # half way
    if form == 'running':  # warms while running, cools in the 30 min rest
        assert d_t[1080] > 1.0 and d_t[-1] < d_t[1080]


def test_friction_falls_with_the_lubricant_temperature():
    d = _draw(['friction_temperature'])
    fr = {'form': 'exponential', 'b_per_k': 0.03}
    run = _run(dataclasses.replace(d, effects={'friction_temperature': fr}), settings=COARSE)
    ref = _run(dataclasses.replace(d, effects={}), settings=COARSE)
    ratio = run.energy['heat_in_j'] / ref.energy['heat_in_j']
    # hand: the front seat (most of the heat) rises ~8 K, so its heat falls ~20 % at
    # the end and ~10 % on average; the nut's range barely warms
    assert 0.8 < ratio < 0.97
    drop = ref.shaft['front_bearing'][1080] - run.shaft['front_bearing'][1080]
    assert drop > 0.5
    assert pf._friction_factor({'form': 'viscous_share', 'share': 0.6, 'b_per_k': 0.05},
                               np.array([10.0]))[0] == pytest.approx(0.4 + 0.6 * math.exp(-0.5))


def test_structure_growth_follows_the_lagged_structure_temperatures():
    d = _draw(['structure_growth'], seed=4)
    run = _run(d, settings=COARSE)
    sg = d.effects['structure_growth']
    beam = np.interp(run.sweep_t_s, run.t_s, run.readings['beam'] - run.readings['beam'][0])
    slide = np.interp(run.sweep_t_s, run.t_s, run.readings['slide'] - run.readings['slide'][0])
    np.testing.assert_allclose(
        run.structure_um, pf._structure_um(sg, np.array(plant.PlantSettings().targets_m),
                                           beam, slide))
    top = float(np.max(np.abs(run.structure_um)))
    assert 1.0 < top < 12.0  # a few um
    # the structure lags the running: still rising an hour into the run
    assert abs(run.structure_um[12, -1]) > abs(run.structure_um[6, -1])


def test_written_data_sets_hold_no_truth(tmp_path):  # noqa: ANN001
    from ballscrew_thermal.io.dataset import load_dataset, write_dataset
    d = _draw(['motor_heat', 'local_source', 'no_structure'])
    coarse = dataclasses.replace(plant.PlantSettings(), sensor_rate_hz=0.1, joint_rate_hz=0.5,
                                 dx_m=0.005, dt_s=30.0)
    data = pf.run_draw(MACHINE, CONDITIONS['4'], d, seed=9, settings=coarse)
    root = write_dataset(tmp_path / 'set', **data)
    assert sorted(load_dataset(root).temperatures) == [
        'ambient_1', 'ambient_2', 'front_bearing', 'motor', 'nut', 'rear_bearing']
    blob = b''.join(p.read_bytes() for p in root.rglob('*') if p.is_file()).lower()
    words = {'power_w', 'centre', 'coupling', 'truth', 'unexplained', 'local_source'}
    for family, params in d.effects.items():
        words |= {family} | set(params) - {'form'}
        words |= {repr(float(v))[:8] for v in params.values() if isinstance(v, float)}
    for word in words:
        assert word.lower().encode() not in blob, word


@pytest.mark.parametrize('kind', [f'{family}:{form}' for family, forms in pf.FORMS.items()
                                  for form in forms])
def test_every_form_runs_and_moves_its_channels(kind):  # noqa: ANN001
    d = _draw([kind])
    assert d.effects[kind.split(':')[0]]['form'] == kind.split(':')[1]
    quick = dataclasses.replace(COARSE, sensor_rate_hz=1.0 / 60.0, dt_s=60.0)
    run = pf.simulate_draw(MACHINE, CONDITIONS['4'], d, seed=1, settings=quick)[0]
    ref = pf.simulate_draw(MACHINE, CONDITIONS['4'], dataclasses.replace(d, effects={}),
                           seed=1, settings=quick)[0]
    sens = max(float(np.max(np.abs(run.readings[k] - ref.readings[k]))) for k in pf.HOUSINGS)
    dev = float(np.max(np.abs(run.deviation_um - ref.deviation_um)))
    assert np.all(np.isfinite(run.deviation_um))
    assert sens > 0.2 or dev > 1.0  # well above the noise (0.04 degC, 0.5 um)
    assert sens < 15.0 and dev < 40.0  # and still a plausible machine
    with pytest.raises(ValueError, match="has no form 'linear'"):
        _draw([kind.split(':')[0] + ':linear'])


def test_the_model_under_test_reproduces_a_clean_draw_on_its_coarse_grid():
    """5 mm / 30 s with the measured ambient: the plant's own discretisation is no residual."""
    from ballscrew_thermal.core.solver import simulate
    d = _draw(['clean'], seed=3)
    run = pf.simulate_draw(MACHINE, CONDITIONS['5'], d, seed=5)[0]  # with an ambient course
    truth = dataclasses.replace(CONDITIONS['5'].apply(MACHINE.with_boundary(**d.boundary)),
                                ambient_c=run.initial_c)
    amb = 0.5 * (run.readings['ambient_1'] + run.readings['ambient_2'])
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (amb[1:] + amb[:-1]))))

    def ambient(ta, tb):  # noqa: ANN001, ANN202
        return float((np.interp(tb, run.t_s, cum) - np.interp(ta, run.t_s, cum)) / (tb - ta))

    times = np.arange(30.0, run.t_s[-1] + 1e-9, 30.0)
    res = simulate(truth, run.trajectory, times, dx_m=0.005, dt_s=30.0, ambient=ambient)
    for name in pf.HOUSINGS:
        ref = np.interp(times, run.t_s, run.readings[name])
        assert float(np.sqrt(np.mean((res.sensors_c[name] - ref) ** 2))) < 0.01
    dev = res.deviation_um(np.array(plant.PlantSettings().targets_m))
    rows = np.searchsorted(times, run.sweep_t_s[1:])
    assert float(np.max(np.abs(dev[rows] - run.deviation_um[1:]))) < 0.05


def test_without_ambient_sensors_the_hall_is_the_machines_ambient():
    from ballscrew_thermal.io.dataset import dataset_in_memory
    d = _draw(['no_ambient'])
    run = pf.simulate_draw(MACHINE, CONDITIONS['4'], d, seed=1, settings=COARSE)[0]
    assert run.initial_c == MACHINE.ambient_c
    np.testing.assert_array_equal(run.air_c, MACHINE.ambient_c)
    data = pf.run_draw(MACHINE, CONDITIONS['4'], d, seed=1, settings=COARSE)
    assert 'ambient_1' not in data['temperatures'] and 'motor' in data['temperatures']
    assert sorted(dataset_in_memory(data).temperatures) == [
        'beam', 'front_bearing', 'motor', 'nut', 'rear_bearing', 'slide']


def test_the_weakest_friction_is_not_a_rescaled_front_flux():
    """At b = 0.025 /K the best x1 alone leaves more than the sensor noise (0.042 degC)."""
    from scipy.optimize import minimize_scalar
    d = _draw(['friction_temperature'])
    weak = dataclasses.replace(d, effects={'friction_temperature': {
        'form': 'exponential', 'b_per_k': 0.025}})
    front = _run(weak, settings=COARSE).readings['front_bearing']

    def misfit(scale):  # noqa: ANN001, ANN202
        b = dict(d.boundary, q_front_w_per_m2=scale * d.boundary['q_front_w_per_m2'])
        ref = _run(dataclasses.replace(d, effects={}, boundary=b), settings=COARSE)
        return float(np.sqrt(np.mean((front - ref.readings['front_bearing']) ** 2)))

    best = minimize_scalar(misfit, bounds=(0.7, 1.0), method='bounded',
                           options={'xatol': 2e-3})
    assert 0.8 < best.x < 0.9
    assert misfit(best.x) > 1.5 * 0.042
