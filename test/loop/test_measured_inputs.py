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
Measured inputs: the ambient as boundary, the motor, slide and beam as drivers.

The superposition of :mod:`~ballscrew_thermal.core.response` with the
measured ambient and the driven forms is checked against a direct run of the
solver with the same inputs (``simulate_effects``), the live updates of the
node against the batch run, and the running mean and lag of
:class:`~ballscrew_thermal.core.effects.Measured` against hand calculations.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core import effect_specs, effects
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import load_conditions, load_machine
from ballscrew_thermal.core.response import Responses
from ballscrew_thermal.core.solver import ScrewModel

#: Effects in the forms that take measured drivers, and the smooth ambient drift.
DRIVEN = {'motor_heat': {'gain_w_per_k': 0.4, 'tau_s': 700.0},
          'structure_growth': {'slide_um_per_m_k': 0.0, 'slide_um_per_k': 1.5,
                               'slide_um_per_m2_k': 2.0, 'beam_um_per_m_k': 4.0,
                               'beam_um_per_k': 0.5, 'beam_um_per_m2_k': 0.0, 'tau_s': 300.0},
          'ambient_drift': {'rate_c_per_h': 0.2, 'amp_c': 0.8, 'tau_s': 2400.0},
          'sensor_lag': {'tau_s': 500.0, 'gain': 0.8}}

#: A lumped coupling node: the motor sensor lags the motor, the node the coupling.
NODE = {'gap_w_per_k': 0.5, 'lagged_gap_w_per_k': -0.3, 'rise_w_per_k': -0.4,
        'lagged_rise_w_per_k': 0.45, 'tau_s': 1200.0}
#: A late S-shaped course of the air round the screw (-1.5 K, half of it at 2 h).
COURSE = dict(zip(effect_specs.COURSE_TERMS,
                  (0.0, -0.05, -0.2, -0.75, -1.3, -1.45, -1.5, -1.6)))

#: Table 3's x1..x3 and x4 on an interpolation node of the responses.
BOUNDARY_70 = {'q_front_w_per_m2': 1788.6, 'q_rear_w_per_m2': 1027.3, 'q_nut_w_per_m2': 605.7,
               'h_forced_w_per_m2_k': 70.0}


def _with_inputs(machine, make_responses, seed: int) -> Responses:  # noqa: ANN001
    """Responses of condition 5 with the measured inputs of :func:`inputs`."""
    r0 = make_responses({}, ('5',), seed=seed)[0]
    obs = dataclasses.replace(r0.obs, measured=effects.Measured.from_series(
        r0.obs.t_end_s, inputs(r0.obs.t_end_s, r0.obs.initial_c), r0.obs.initial_c))
    return Responses(machine, obs)


def _solver(machine, fit: cal.Fit, obs):  # noqa: ANN001, ANN202
    """Sensor readings and deviation of ``fit`` run directly by the solver on ``obs``."""
    m = dataclasses.replace(fit.machine(machine), ambient_c=obs.initial_c, initial_c=None)
    return effects.simulate_effects(m, obs.trajectory, {k: v[0] for k, v in obs.sensors.items()},
                                    obs.sweep_t_s, obs.targets_m[0], dx_m=0.005, dt_s=30.0,
                                    measured=obs.measured)


def inputs(t_end_s: float, initial_c: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Sensor series of the inputs: a wavy ambient, a warming motor, slide and beam."""
    t = np.arange(0.0, t_end_s + 1e-9, 1.0)
    amb = initial_c + 0.6 * np.sin(t / 2500.0)
    return {'ambient_1': (t, amb + 0.05), 'ambient_2': (t, amb - 0.05),
            'motor': (t, amb + 12.0 * (1.0 - np.exp(-t / 1500.0))),
            'front_bearing': (t, initial_c + 3.0 * (1.0 - np.exp(-t / 2000.0))),
            'slide': (t, initial_c + 1.5 * (1.0 - np.exp(-t / 3000.0))),
            'beam': (t, initial_c + 0.9 * t / t_end_s)}


def test_running_mean_and_ambient_mean_by_hand():
    t = np.arange(0.0, 1000.0, 1.0)
    v = 2.0 * t + np.where(t % 2 == 0, 0.5, -0.5)  # a line with alternating noise
    # a centred mean of a line is the line; the noise averages out
    mid = effects.smooth(t, v, 100.0)[100:-100]
    assert np.max(np.abs(mid - 2.0 * t[100:-100])) < 0.01
    meas = effects.Measured.from_series(999.0, {'ambient_1': (t, 20.0 + 0.01 * t)}, 20.0)
    # the mean of a linear T0 over [ta, tb] is its value at the midpoint
    assert meas.ambient_mean(100.0, 300.0) == pytest.approx(22.0, abs=1e-9)
    assert meas.ambient_mean(250.0, 250.0) == pytest.approx(22.5, abs=1e-9)
    # the lag of a step held on the grid against 1 - exp(-t / tau)
    step = effects.Measured(np.linspace(0.0, 5000.0, 501), None,
                            {'motor': np.ones(501)})
    step.drivers['motor'][0] = 0.0
    lag = step.lagged('motor', 600.0)
    exact = 1.0 - np.exp(-(step.t_s - 5.0) / 600.0)  # linear rise over the first 10 s
    assert np.max(np.abs(lag[10:] - exact[10:])) < 2e-3


def test_the_course_of_the_air_by_hand():
    d = effects.drift_mean
    # values at the knots, linear between, 0 at the start and held after 4 h
    assert d(COURSE, 7200.0, 7200.0) == pytest.approx(-0.75, abs=1e-12)
    assert d(COURSE, 6300.0, 6300.0) == pytest.approx(-0.475, abs=1e-12)
    assert d(COURSE, 0.0, 0.0) == 0.0
    assert d(COURSE, 20000.0, 20000.0) == pytest.approx(-1.6, abs=1e-12)
    # the mean of a linear piece is its midpoint; across a knot, the trapezoids
    assert d(COURSE, 5400.0, 7200.0) == pytest.approx(-0.475, abs=1e-12)
    assert d(COURSE, 6300.0, 8100.0) == pytest.approx(
        (0.5 * (-0.475 - 0.75) * 900.0 + 0.5 * (-0.75 - 1.025) * 900.0) / 1800.0, abs=1e-12)
    # 400 s of the last piece (-1.5778 K at 14000 s to -1.6 K), then 1600 s held at -1.6 K
    assert d(COURSE, 14000.0, 16000.0) == pytest.approx(
        (400.0 * 0.5 * (-1.5 - 0.1 * 1400.0 / 1800.0 - 1.6) + 1600.0 * -1.6) / 2000.0,
        abs=1e-12)
    # every hat is a partition of one after the first knot
    hats = effects.course_means(np.linspace(1800.0, 20000.0, 50), np.linspace(1900.0, 21000, 50))
    assert hats.sum(axis=1) == pytest.approx(np.ones(50), abs=1e-12)


@pytest.mark.parametrize('motor, drift', [
    ({'gain_w_per_k': 0.4, 'tau_s': 700.0}, DRIVEN['ambient_drift']),
    ({'conductance_w_per_k': 0.6, 'tau_s': 400.0}, {'amp_c': 1.2, 'tau_s': 1500.0}),
    (NODE, {'amp_c': 1.2, 'tau_s': 1500.0}),
    (DRIVEN['motor_heat'], COURSE),
    ({'power_w': 3.0, 'idle_power_w': 1.5, 'tau_s': 900.0, 'idle_tau_s': 100.0},
     DRIVEN['ambient_drift']),
    ({'power_w': 6.0, 'tau_s': 1500.0, 'power2_w': -2.0, 'tau2_s': 500.0, 'idle_power_w': 0.8,
      'idle_tau_s': 2000.0}, DRIVEN['ambient_drift'])])
def test_superposition_with_measured_inputs_matches_the_solver(  # noqa: ANN001
        machine, make_responses, motor, drift):
    r = _with_inputs(machine, make_responses, 31)
    obs = r.obs
    fit = cal.Fit(BOUNDARY_70, {**DRIVEN, 'motor_heat': motor, 'ambient_drift': drift})
    rows = cal.predict_rows(r, fit)
    read, dev = _solver(machine, fit, obs)
    for ch in ('front_bearing', 'rear_bearing', 'nut'):
        ref = read[ch] - obs.initial_c
        assert np.max(np.abs(ref)) > 1.0
        # 70 lies on an interpolation node of x4; the taus between nodes of log tau
        assert np.max(np.abs(rows[r.full.slices[ch]] - ref)) < 5e-3, ch
    assert np.max(np.abs(rows[r.full.slices['deviation']] - dev.ravel())) < 0.02
    # each input does act: without the measured ambient the bearing rows move
    bare = dataclasses.replace(obs, measured=effects.Measured(
        obs.measured.t_s, None, obs.measured.drivers))
    rows_bare = cal.predict_rows(Responses(machine, bare), fit)
    sl = r.full.slices['front_bearing']
    assert np.max(np.abs(rows_bare[sl] - rows[sl])) > 0.3


@pytest.mark.parametrize('form, lag', [
    ('housing_air', {'front_tau_s': 400.0, 'front_gain': 0.8, 'rear_tau_s': 900.0,
                     'rear_gain': 0.6, 'nut_tau_s': 1500.0, 'nut_gain': 0.9, 'air_share': 0.4}),
    ('second_order', {'front_tau_s': 400.0, 'front_tau2_s': 150.0, 'front_gain': 0.8,
                      'rear_tau_s': 900.0, 'rear_tau2_s': 60.0, 'rear_gain': 0.6,
                      'nut_tau_s': 1500.0, 'nut_tau2_s': 300.0, 'nut_gain': 0.9})])
def test_housing_sensor_rows_match_the_solver_sample_by_sample_and_binned(  # noqa: ANN001
        machine, make_responses, form, lag):
    r = _with_inputs(machine, make_responses, 37)
    obs = r.obs
    fit = cal.Fit(BOUNDARY_70, {'ambient_drift': DRIVEN['ambient_drift'], 'sensor_lag': lag})
    assert fit.forms['sensor_lag'] == form
    rows = cal.predict_rows(r, fit)
    read, _ = _solver(machine, fit, obs)
    binned = cal.predict_rows(r, fit, 'fit')
    for ch in ('front_bearing', 'rear_bearing', 'nut'):
        ref = read[ch] - obs.initial_c
        assert np.max(np.abs(ref)) > 1.0
        assert np.max(np.abs(rows[r.full.slices[ch]] - ref)) < 5e-3, ch
        # the fitted rows are those of the samples behind them: a bearing's bin mean within
        # a third of the sensor noise (0.04 K); the nut's every 5th sample, lagged linearly
        # between them, within 0.1 K of the 1-s samples of its strokes
        sl = r.fit.slices[ch]
        slope = r.fit.slope_of[sl] >= 0
        err = np.abs(binned[sl] - r.fit.aggregate(rows)[sl])
        assert err[~slope].max() < (0.1 if ch == 'nut' else 0.015), (ch, err)
        if ch != 'nut':  # and a bin's slope within 1e-4 K/s (rises of 1e-3 K/s)
            assert err[slope].max() < 1e-4, (ch, err)


@pytest.mark.parametrize('motor, drift', [
    (DRIVEN['motor_heat'], DRIVEN['ambient_drift']),
    (DRIVEN['motor_heat'], {'amp_c': 1.2, 'tau_s': 900.0}),
    (NODE, DRIVEN['ambient_drift']),
    (DRIVEN['motor_heat'], COURSE)])
def test_live_driven_effects_reproduce_the_batch_run(motor, drift):  # noqa: ANN001
    machine = dataclasses.replace(load_machine(), effects={
        'motor_heat': motor, 'structure_growth': DRIVEN['structure_growth'],
        'ambient_drift': drift})
    traj = Trajectory.from_condition(load_conditions()['5'])
    end = 2400.0
    series = inputs(end, 20.0)
    meas = effects.Measured.from_series(end, series, 20.0, window_s=1e-6)
    faces = ScrewModel(machine, dx_m=0.004).faces_m
    kw = effects.model_kwargs(machine, traj, faces, meas)
    ambient = kw.pop('ambient')
    batch = ScrewModel(machine, dx_m=0.004, dt_s=60.0, **kw)
    live = effects.LiveEffects(machine, faces)
    model = ScrewModel(machine, dx_m=0.004, dt_s=60.0, **live.model_kwargs)
    edges = np.arange(0.0, end + 1e-9, 5.0)
    for ta, tb in zip(edges[:-1], edges[1:]):
        batch.advance(traj, tb, ambient)
        inner = (traj.t_s > ta) & (traj.t_s < tb)
        t = np.concatenate(([ta], traj.t_s[inner], [tb]))
        readings = {k: float(np.interp(tb, *series[k])) for k in live.needs()}
        amb = 0.5 * (np.interp(tb, *series['ambient_1']) + np.interp(tb, *series['ambient_2']))
        live.advance(model, Trajectory(t, traj.position_m(t)), tb, float(amb), readings)
    rise = batch.temperature_c - 20.0
    assert rise.max() > 3.0
    # the node holds the inputs over an update (5 s) where the batch run averages them
    assert np.abs(model.temperature_c - batch.temperature_c).max() < 1e-3 * rise.max()
    # the structure's deviation: (k x + lever) times the lagged beam and slide rises (the
    # node lags readings 5 s apart, the batch run the inputs on its 10-s grid)
    x = np.array([0.0, 0.8])
    p = DRIVEN['structure_growth']
    want = sum((p[f'{c}_um_per_m_k'] * x + p[f'{c}_um_per_k'] + p[f'{c}_um_per_m2_k'] * x * x)
               * meas.lagged_at(c, 300.0, end) for c in ('slide', 'beam'))
    assert live.deviation_extra_m(x) * 1e6 == pytest.approx(want, rel=5e-3)
    assert live.needs() == ('motor',) + (('front_bearing',) if motor is NODE else ()) + (
        'slide', 'beam')


def test_the_node_form_is_the_transfer_of_a_lumped_coupling_node():
    """
    ``node`` against the node's equation integrated by hand.

    ``C dT_k/dt = G1 (T_m - T_k) - G2 (T_k - T_f)``, ``P = G2 (T_k - T_f)``:
    T_k - T0 is the lag (tau = C / (G1 + G2)) of ``D_r - G2 / (G1 + G2) D_g``,
    so the node's terms are gap G2, lagged gap -G2^2 / (G1 + G2), rise -G2
    and lagged rise G2 (in a steady air; a drifting one adds ``G2 (L[T0] -
    T0)``, 0.02 W for the ambient of :func:`inputs`).
    """
    g1, g2, cap = 0.4, 0.6, 150.0
    tau = cap / (g1 + g2)
    p = {'gap_w_per_k': g2, 'lagged_gap_w_per_k': -g2 * g2 / (g1 + g2), 'rise_w_per_k': -g2,
         'lagged_rise_w_per_k': g2, 'tau_s': tau}
    machine = dataclasses.replace(load_machine(), effects={'motor_heat': p})
    end = 3000.0
    series = inputs(end, 20.0)
    series.update({k: (v[0], 20.0 + 0.0 * v[0]) for k, v in series.items()
                   if k.startswith('ambient')})
    meas = effects.Measured.from_series(end, series, 20.0, window_s=1e-6)
    faces = ScrewModel(machine, dx_m=0.004).faces_m
    heat = effects.model_kwargs(machine, Trajectory.from_condition(load_conditions()['5']),
                                faces, meas)['extra_heat_fn']
    # the node by explicit Euler on a 0.05-s step, the inputs as on the measured grid
    t = np.arange(0.0, end + 1e-9, 0.05)
    t_m = np.interp(t, meas.t_s, meas.ambient_c + meas.drivers['motor'])
    t_f = t_m - np.interp(t, meas.t_s, meas.drivers['motor_gap'])
    t_k = np.empty_like(t)
    t_k[0] = (g1 * t_m[0] + g2 * t_f[0]) / (g1 + g2)  # the node settled at the start
    for i in range(t.size - 1):
        t_k[i + 1] = t_k[i] + 0.05 / cap * (g1 * (t_m[i] - t_k[i]) - g2 * (t_k[i] - t_f[i]))
    power = g2 * (t_k - t_f)
    assert power.max() > 1.0
    for ta in (100.0, 900.0, 2500.0):
        inside = (t >= ta) & (t <= ta + 60.0)
        assert float(np.sum(heat(ta, ta + 60.0))) == pytest.approx(
            float(np.mean(power[inside])), abs=2e-3 * power.max())


def test_driven_effects_without_their_sensor_are_refused():
    machine = dataclasses.replace(load_machine(), effects={'motor_heat': DRIVEN['motor_heat']})
    faces = ScrewModel(machine, dx_m=0.01).faces_m
    live = effects.LiveEffects(machine, faces)
    with pytest.raises(ParameterError, match=r'sensors: effects\.motor_heat is driven by the '
                                             r'measured motor temperature'):
        live.check_sensors(('front_bearing', 'ambient_1'), 'sensors')
    traj = Trajectory.from_condition(load_conditions()['5'])
    with pytest.raises(ParameterError, match='needs the measured motor temperature'):
        effects.model_kwargs(machine, traj, faces, None)


@pytest.mark.parametrize('on', [1500.0, 1350.0])
def test_a_source_switched_on_mid_run_matches_the_solver(  # noqa: ANN001
        machine, make_responses, on):
    """The unexplained source's switch-on (nodes every 300 s, linear between) against a run."""
    r = make_responses({}, ('5',), seed=33)[0]
    q = {f'q_{i:02d}': 0.0 for i in range(37)}
    q.update(q_20=30.0, q_21=60.0, q_22=30.0)  # about 3 W at s = 1.0..1.1 m
    fit = cal.Fit({'q_front_w_per_m2': 1788.6, 'q_rear_w_per_m2': 1027.3,
                   'q_nut_w_per_m2': 605.7, 'h_forced_w_per_m2_k': 70.0},
                  {'unexplained_source': {'start_m': 0.0, 'step_m': 0.05, **q, 'on_s': on}})
    rows = cal.predict_rows(r, fit)
    m = dataclasses.replace(fit.machine(machine), ambient_c=r.obs.initial_c, initial_c=None)
    sensors = {k: v[0] for k, v in r.obs.sensors.items()}

    def run(machine_):  # noqa: ANN001, ANN202
        return effects.simulate_effects(machine_, r.obs.trajectory, sensors, r.obs.sweep_t_s,
                                        r.obs.targets_m[0], dx_m=0.005, dt_s=30.0,
                                        measured=r.obs.measured)

    read, dev = run(m)
    bare = run(dataclasses.replace(m, effects={}))[1]
    sl = r.full.slices['deviation']
    source = np.abs(dev - bare).max()
    assert source > 3.0  # the source shows
    # before the switch-on it adds nothing
    early = r.obs.sweep_t_s < on
    assert early.sum() >= 2 and np.allclose(dev[early], bare[early], atol=1e-9)
    err = np.abs(rows[sl] - dev.ravel())
    if on % 300.0 == 0.0:  # on a node: the superposition is exact
        assert np.max(err) < 0.02
        for ch in ('front_bearing', 'nut'):
            e = rows[r.full.slices[ch]] - (read[ch] - r.obs.initial_c)
            assert np.max(np.abs(e)) < 0.01
    else:  # between: linear in the switch-on, 1 % of the source's effect 15 min after it
        late = np.repeat(r.obs.sweep_t_s >= on + 900.0, r.obs.targets_m[0].size)
        assert np.max(err[late]) < 0.01 * source and np.max(err) < 0.1 * source


def test_course_knots_past_the_data_hold_the_last_the_data_reach(make_responses):  # noqa: ANN001
    train = make_responses({'ambient_drift': {'rate_c_per_h': 0.6}}, ('1', '2'), seed=41)
    t_end = max(r.obs.t_end_s for r in train)
    covered = effects.course_covered(t_end)
    assert covered < len(effect_specs.COURSE_KNOTS_S)  # the data end before the last knot
    fitter = cal.Fitter(train, ('ambient_drift',), forms={'ambient_drift': 'course'})
    fit = fitter.run()
    d = fit.effects['ambient_drift']
    last = effect_specs.COURSE_TERMS[covered - 1]
    # the ramp's 0.6 K/h at the last knot the data reach, held after it
    assert d[last] == pytest.approx(0.6 * effect_specs.COURSE_KNOTS_S[covered - 1] / 3600.0,
                                    abs=0.15)
    err = fitter.standard_errors(fit)['ambient_drift']
    for key in effect_specs.COURSE_TERMS[covered:]:
        assert d[key] == d[last] and err[key] == err[last] > 0.0
