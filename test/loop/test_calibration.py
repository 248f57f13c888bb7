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

"""RSM (Section 3.2) and direct calibration recover Table 3 from plant data."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core.effect_specs import DECAY_MAX_PER_K
from ballscrew_thermal.core.effects import friction_factor, friction_shape, simulate_effects
from ballscrew_thermal.core.response import BOUNDARY_KEYS, H_NODES, lagrange, TAU_NODES
from ballscrew_thermal.io.dataset import dataset_in_memory

TABLE3 = (1788.6, 1027.3, 605.7, 67.2)
# the values are recovered within 0.19 % (Table 3) and 0.26 % (moved truth): 2x margin
RTOL = 5e-3


@pytest.fixture(scope='module')
def clean(make_responses):  # noqa: ANN001, ANN201
    return make_responses({}, ('1', '2', '4'), seed=11)


def test_superposition_matches_the_solver(machine, clean):  # noqa: ANN001
    r = clean[0]
    rows = r.component('sources', 67.2, 'full') @ np.array(TABLE3[:3])
    m = machine.with_boundary(**dict(zip(BOUNDARY_KEYS, TABLE3)))
    m = dataclasses.replace(m, ambient_c=r.obs.initial_c)
    sensors = {k: v[0] for k, v in r.obs.sensors.items()}
    read, dev = simulate_effects(m, r.obs.trajectory, sensors, r.obs.sweep_t_s,
                                 r.obs.targets_m[0], dx_m=0.005, dt_s=30.0)
    for ch in ('front_bearing', 'nut'):
        ref = read[ch] - r.obs.initial_c
        # 67.2 lies between the interpolation nodes of x4
        assert np.max(np.abs(rows[r.full.slices[ch]] - ref)) < 2e-3
    assert np.max(np.abs(rows[r.full.slices['deviation']] - dev.ravel())) < 0.02


def test_rsm_recovers_table3(clean):  # noqa: ANN001
    res = cal.rsm_calibrate(clean)
    got = [res.optimum.boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got, TABLE3, rtol=RTOL), got
    assert res.r2[-1] > 0.99
    direct = cal.fit(clean)
    got_d = [direct.boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got_d, TABLE3, rtol=RTOL), got_d
    # the optimum, checked by a real simulation, agrees with the superposition
    sim = cal.simulated_objective(clean[0].machine, res.optimum, clean[0].obs)
    assert sim == pytest.approx(res.optimum.per_dataset[0], rel=0.05)


def test_rsm_moves_with_the_truth(machine, make_responses, plant_tools):  # noqa: ANN001
    """A plant with other boundary values is not answered with Table 3."""
    from ballscrew_thermal.core import plant
    from ballscrew_thermal.core.params import load_conditions
    from ballscrew_thermal.core.response import observations_from_dataset, Responses
    settings, short = plant_tools
    truth = machine.with_boundary(q_front_w_per_m2=2200.0, q_rear_w_per_m2=1300.0,
                                  q_nut_w_per_m2=800.0, h_forced_w_per_m2_k=85.0)
    conds = load_conditions()
    resp = []
    for i, n in enumerate(('1', '2', '4')):
        data = plant.run_plant(truth, short(conds[n]), {}, seed=20 + i, settings=settings)
        resp.append(Responses(machine, observations_from_dataset(dataset_in_memory(data),
                                                                 machine)))
    res = cal.rsm_calibrate(resp)
    got = [res.optimum.boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got, (2200.0, 1300.0, 800.0, 85.0), rtol=RTOL), got
    assert res.r2[-1] > 0.99
    got_d = [cal.fit(resp).boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got_d, (2200.0, 1300.0, 800.0, 85.0), rtol=RTOL), got_d


def test_saturating_friction_is_an_exponential_viscosity_and_nests_the_basic_law():
    rise = np.linspace(0.0, 20.0, 41)
    b, phi = 0.05, 0.7
    # coeff = decay = b: exp(-b dT); coeff = phi b: a viscous share phi
    assert friction_factor({'coeff_per_k': b, 'decay_per_k': b}, rise) == pytest.approx(
        np.exp(-b * rise), rel=1e-12)
    assert friction_factor({'coeff_per_k': phi * b, 'decay_per_k': b}, rise) == \
        pytest.approx(1.0 - phi + phi * np.exp(-b * rise), rel=1e-12)
    # decay 0 is the basic law, and the law is continuous there
    basic = friction_factor({'coeff_per_k': 0.02}, rise)
    assert friction_factor({'coeff_per_k': 0.02, 'decay_per_k': 0.0}, rise) == \
        pytest.approx(basic, abs=0.0)
    assert friction_factor({'coeff_per_k': 0.02, 'decay_per_k': 1e-7}, rise) == \
        pytest.approx(basic, abs=0.02 * 1e-7 * 20.0 ** 2 / 2.0 * 1.01)  # c d dT^2 / 2
    assert friction_factor({'coeff_per_k': 0.2}, [2.0, 10.0]) == pytest.approx([0.6, 0.0])


def test_the_fit_carries_any_decay_as_a_polynomial_in_the_rise(clean):  # noqa: ANN001
    fitter = cal.Fitter(clean[:1], ('friction_temperature',),
                        forms={'friction_temperature': 'saturating'})
    d = fitter.designs[0]
    rng = np.random.default_rng(4)
    d.set_friction(np.sort(rng.uniform(0.0, 20.0, (300, 3)), axis=0))
    r = np.concatenate(([0.0], d.fric_hist.ravel()))
    for decay in (0.0, 0.01, 0.05, DECAY_MAX_PER_K):
        a = d._fric_poly(decay)  # noqa: SLF001
        approx = sum(ak * r ** (k + 1) for k, ak in enumerate(a))
        # within 1e-3 of the shape's value at 20 K at every rise of the linearisation
        assert np.max(np.abs(approx - friction_shape(decay, r))) < 1e-3 * friction_shape(
            decay, 20.0), decay


@pytest.mark.parametrize('form, truth', [
    ('saturating', {'coeff_per_k': 0.05, 'decay_per_k': 0.05}),  # exp(-0.05 dT)
    ('lagged', {'coeff_per_k': 0.04, 'tau_s': 900.0})])
def test_friction_fit_is_the_solver(machine, make_responses, form, truth):  # noqa: ANN001
    train = make_responses({'friction_temperature': truth}, ('1', '2'), seed=83)
    fitter = cal.Fitter(train, ('friction_temperature',),
                        forms={'friction_temperature': form})
    fit = fitter.run()
    assert fit.objective < 1.3 * len(train)  # at the noise (about 1 per data set)
    # a fresh fitter (as the report's) linearises the feedback at the fit for the errors
    err = cal.Fitter(train, ('friction_temperature',), forms=fitter.forms).standard_errors(
        fit)['friction_temperature']
    assert all(v > 0.0 for v in err.values()), err
    got = fit.effects['friction_temperature']
    if form == 'lagged':
        assert got['tau_s'] == pytest.approx(truth['tau_s'], rel=0.25), (got, err)
        assert got['coeff_per_k'] == pytest.approx(truth['coeff_per_k'], rel=0.15), got
    else:
        # what the data fix is the heat over the rises they reach, q f(dT) (the law's
        # two coefficients trade against each other and against x1 within the noise)
        rises = np.linspace(0.0, max(float(d.fric_hist[:, 0].max())
                                     for d in fitter.designs), 50)
        assert rises[-1] > 5.0
        heat = fit.boundary['q_front_w_per_m2'] * friction_factor(got, rises)
        assert np.max(np.abs(heat / (TABLE3[0] * friction_factor(truth, rises)) - 1.0)) < 0.03
    # the fit's linearised feedback is the nonlinear model's: simulate the fit itself
    r = train[0]
    rows = cal.predict_rows(r, fit)
    m = dataclasses.replace(fit.machine(machine), ambient_c=r.obs.initial_c)
    read, _ = simulate_effects(m, r.obs.trajectory, {k: v[0] for k, v in r.obs.sensors.items()},
                               r.obs.sweep_t_s, r.obs.targets_m[0], dx_m=0.005, dt_s=30.0)
    for ch in ('front_bearing', 'nut'):
        assert np.max(np.abs(rows[r.full.slices[ch]] - (read[ch] - r.obs.initial_c))) < 0.01


def test_lagrange_weights_reproduce_cubics_on_both_node_sets():
    rng = np.random.default_rng(5)
    for nodes in (H_NODES, np.log(TAU_NODES)):
        for x in np.concatenate((rng.uniform(nodes[0], nodes[-1], 200), nodes[[0, 7, -1]])):
            j, w = lagrange(nodes, float(x))
            c = rng.normal(size=4)  # any cubic is interpolated exactly
            got = w @ np.polyval(c, nodes[j:j + w.size])
            assert got == pytest.approx(np.polyval(c, x), rel=1e-9, abs=1e-9)
            assert w.sum() == pytest.approx(1.0) and 0 <= j <= nodes.size - w.size
            if w.size == 1:  # on a node: its value alone
                assert nodes[j] == pytest.approx(x, abs=1e-9)


class _Search:
    """A stand-in for the bounded search: each call ends where ``step`` says (on its budget)."""

    def __init__(self, step, capped=True):  # noqa: ANN001
        self.step, self.calls, self.capped = step, [], capped

    def __call__(self, fun, x0, method, bounds, options):  # noqa: ANN001, ANN204
        self.calls.append((x0.copy(), list(bounds)))
        x = np.clip(self.step(x0, len(self.calls)), [b[0] for b in bounds],
                    [b[1] for b in bounds])
        return types.SimpleNamespace(x=x, fun=fun(x),
                                     nfev=options['maxfun'] if self.capped else 1)


def test_a_fit_never_ends_worse_than_it_starts(clean, monkeypatch):  # noqa: ANN001
    fitter = cal.Fitter(clean, ('motor_heat',), box=cal.widened_box(clean[0].machine))
    start = cal.Fit(dict(zip(BOUNDARY_KEYS, TABLE3)), {'motor_heat': {
        'power_w': 0.0, 'tau_s': 1800.0}})
    # a search that ends far off and worse than its start: the start is kept
    search = _Search(lambda x0, n: x0 + np.array([0.0, 1.5]))
    monkeypatch.setattr(cal.optimize, 'minimize', search)
    fit = fitter.run(start, scan=False)
    assert len(search.calls) == 1  # worse: no restart
    assert fit.effects['motor_heat']['tau_s'] == pytest.approx(1800.0)
    assert fit.boundary['h_forced_w_per_m2_k'] == pytest.approx(TABLE3[3])


def test_a_full_fit_on_its_budget_restarts_while_it_gains(clean, monkeypatch):  # noqa: ANN001
    fitter = cal.Fitter(clean, ('motor_heat',), box=cal.widened_box(clean[0].machine))
    far = cal.Fit(dict(zip(BOUNDARY_KEYS, TABLE3)), {'motor_heat': {
        'power_w': 0.0, 'tau_s': 1800.0}})
    far = dataclasses.replace(far, boundary={**far.boundary, 'h_forced_w_per_m2_k': 80.0})
    # each search halves the distance of x4 to 67.2 (packed: the window's coordinate)
    def halve(x0, n):  # noqa: ANN001, ANN202, E306
        lo, hi = fitter._search[3]
        target = (TABLE3[3] - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
        return np.array([0.5 * (x0[0] + target), x0[1]])
    search = _Search(halve)
    monkeypatch.setattr(cal.optimize, 'minimize', search)
    fitter.run(far, scan=False)
    assert len(search.calls) == 3  # two restarts: each gained, the budget ran out each time
    search = _Search(halve)
    monkeypatch.setattr(cal.optimize, 'minimize', search)
    fitter.run(far, scan=False, maxfev=40)  # a screening fit: its budget is its budget
    assert len(search.calls) == 1


def test_the_x4_window_walks_off_its_own_edges_not_the_box(clean, monkeypatch):  # noqa: ANN001
    box = cal.widened_box(clean[0].machine)
    fitter = cal.Fitter(clean, (), box=box)
    start = cal.Fit(dict(zip(BOUNDARY_KEYS, TABLE3)))
    # every search ends on the lower edge of its window, better there than where it started
    # (the objective falls with x4): it walks to the box's bound, and stops there
    windows = []
    search = _Search(lambda x0, n: windows.append(fitter._search[3]) or np.array([-1.0]),
                     capped=False)
    monkeypatch.setattr(cal.optimize, 'minimize', search)
    monkeypatch.setattr(fitter, 'cost', lambda vec: float(vec[0]))
    fit = fitter.run(start, scan=False)
    assert fit.boundary['h_forced_w_per_m2_k'] == pytest.approx(box[3][0])
    # 67.2 / 1.3, then / 1.3^2, / 1.3^3 ...: on the box's bound within four moves, then no more
    lows = [w[0] for w in windows]
    assert lows[0] == pytest.approx(TABLE3[3] / cal.H_WINDOW)
    assert 2 <= len(lows) <= 5 and lows[-1] == box[3][0]
    assert all(a > b for a, b in zip(lows[:-1], lows[1:]))


def test_the_switch_on_time_is_searched_in_steps_of_its_nodes(clean, monkeypatch):  # noqa: ANN001
    fitter = cal.Fitter(clean, ('unexplained_source',), forms={'unexplained_source': 'switched'},
                        box=cal.widened_box(clean[0].machine))
    start = cal.Fit(dict(zip(BOUNDARY_KEYS, TABLE3)), {'unexplained_source': {'on_s': 1200.0}})
    # a search that moves the switch-on time by one unit of its own, to a lower objective
    search = _Search(lambda x0, n: x0 + np.array([0.0, 1.0]), capped=False)
    monkeypatch.setattr(cal.optimize, 'minimize', search)
    monkeypatch.setattr(fitter, 'cost', lambda vec: -float(vec[1]))
    fit = fitter.run(start, scan=False)
    x0, bounds = search.calls[0]
    step = cal.ON_STEP_S
    assert step == pytest.approx(300.0)  # ON_NODES every 300 s
    assert x0[1] == pytest.approx(1200.0 / step)  # 4 steps
    assert bounds[1] == pytest.approx((0.0, (1200.0 + cal.ON_WINDOW_S) / step))
    assert fit.effects['unexplained_source']['on_s'] == pytest.approx(1500.0)
