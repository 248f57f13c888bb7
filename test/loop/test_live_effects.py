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


"""The live (update by update) form of the effects agrees with the batch form."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballscrew_thermal.core import effects
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.params import load_conditions, load_machine
from ballscrew_thermal.core.solver import ScrewModel

EFFECTS = {'motor_heat': {'power_w': 4.0, 'tau_s': 900.0},
           'structure_growth': {'coeff_um_per_m': 15.0, 'tau_s': 1200.0},
           'sensor_lag': {'tau_s': 600.0, 'gain': 0.7},
           'friction_temperature': {'coeff_per_k': 0.03},
           'unexplained_source': {'start_m': 0.9, 'step_m': 0.1, 'q_00': 0.0, 'q_01': 2.0,
                                  'q_02': 0.0}}


def _slice(traj: Trajectory, ta: float, tb: float) -> Trajectory:
    """Cut the motion over [ta, tb] as the node sees it: its samples since the last update."""
    inner = (traj.t_s > ta) & (traj.t_s < tb)
    t = np.concatenate(([ta], traj.t_s[inner], [tb]))
    return Trajectory(t, traj.position_m(t))


@pytest.mark.parametrize('motor', [EFFECTS['motor_heat'], {
    'power_w': 3.0, 'idle_power_w': 1.5, 'tau_s': 900.0, 'idle_tau_s': 150.0}, {
    'power_w': 6.0, 'tau_s': 900.0, 'power2_w': -2.0, 'tau2_s': 300.0, 'idle_power_w': 0.5,
    'idle_tau_s': 150.0}])
def test_live_updates_reproduce_the_batch_run(motor):  # noqa: ANN001
    machine = dataclasses.replace(load_machine(), effects={**EFFECTS, 'motor_heat': motor})
    cond = load_conditions()['5']
    traj = Trajectory.from_condition(cond)
    end = 2400.0  # across the change from the first to the second segment
    faces = ScrewModel(machine, dx_m=0.004).faces_m
    kw = effects.model_kwargs(machine, traj, faces)
    ambient = kw.pop('ambient')
    batch = ScrewModel(machine, dx_m=0.004, dt_s=60.0, **kw)
    live = effects.LiveEffects(machine, faces)
    model = ScrewModel(machine, dx_m=0.004, dt_s=60.0, **live.model_kwargs)
    edges = np.arange(0.0, end + 1e-9, 7.3)  # updates that do not align with the steps
    readings_live = []
    for ta, tb in zip(edges[:-1], edges[1:]):
        # the same step edges for both: the batch model is advanced update by update too
        batch.advance(traj, tb, ambient)
        live.advance(model, _slice(traj, ta, tb), tb, ambient)
        shaft = model.sensors_c(float(traj.position_m(tb)))['front_bearing']
        readings_live.append(live.sensor_c('front_bearing', tb, shaft, 20.0))
    # the same to rounding (the activity restarts each update from its carried value)
    assert np.abs(model.temperature_c - batch.temperature_c).max() < 1e-6
    assert model.temperature_c.max() > 25.0  # the effects did heat the screw
    # structure growth: the carried activity is the batch activity at the end
    act = effects.Activity(traj, 1200.0).value(edges[-1])
    assert live.activity['structure_growth'] == pytest.approx(float(act), rel=1e-9)
    assert live.deviation_extra_m([0.8])[0] == pytest.approx(15e-6 * 0.8 * float(act))
    # sensor lag: the same first-order lag of the same readings
    shaft_series = np.array(readings_live)  # lagged, compare with the batch lowpass
    raw = []
    check = ScrewModel(machine, dx_m=0.004, dt_s=60.0, **kw)
    for tb in edges[1:]:
        check.advance(traj, tb, ambient)
        raw.append(check.sensors_c(float(traj.position_m(tb)))['front_bearing'])
    batch_lag = 20.0 + 0.7 * effects.lowpass(edges[1:], np.array(raw) - 20.0, 600.0)
    assert np.abs(shaft_series - batch_lag).max() < 1e-9


def test_second_order_lag_is_the_analytic_cascade():
    # unit step through tau1 = 300 s then tau2 = 120 s:
    # y = 1 - (t1 exp(-t/t1) - t2 exp(-t/t2)) / (t1 - t2)
    t = np.linspace(0.0, 3000.0, 3001)
    u = np.ones_like(t)
    u[0] = 0.0
    y = effects.lowpass_chain(t, u, (300.0, 120.0))
    exact = 1.0 - (300.0 * np.exp(-t / 300.0) - 120.0 * np.exp(-t / 120.0)) / 180.0
    assert np.abs(y - exact).max() < 2e-3  # the second stage's linear hold, at 1 s
    # the cascade commutes: the order of the stages does not matter
    assert np.abs(effects.lowpass_chain(t, u, (120.0, 300.0)) - y).max() < 2e-3
    # one time constant is the plain first-order lag
    np.testing.assert_array_equal(effects.lowpass_chain(t, u, (300.0,)),
                                  effects.lowpass(t, u, 300.0))


def test_live_second_order_lag_follows_the_batch_cascade():
    p = {f'{h}_{k}': v for h in ('front', 'rear', 'nut')
         for k, v in (('tau_s', 400.0), ('tau2_s', 150.0), ('gain', 0.8))}
    machine = dataclasses.replace(load_machine(), effects={'sensor_lag': p})
    faces = ScrewModel(machine, dx_m=0.004).faces_m
    live = effects.LiveEffects(machine, faces)
    t = np.arange(0.0, 3600.0, 7.3)
    shaft = 20.0 + 5.0 * (1.0 - np.exp(-t / 900.0)) + 0.5 * np.sin(t / 200.0)
    got = np.array([live.sensor_c('rear_bearing', float(a), float(s), 20.0)
                    for a, s in zip(t, shaft)])
    want = 20.0 + 0.8 * effects.lowpass_chain(t, shaft - 20.0, (400.0, 150.0))
    assert np.abs(got - want).max() < 1e-9
    # the carried state restores: the same readings go on from a checkpoint
    state = live.state()
    again = effects.LiveEffects(machine, faces)
    again.restore(state)
    nxt = 3600.0
    assert again.sensor_c('nut', nxt, 26.0, 20.0) == pytest.approx(
        live.sensor_c('nut', nxt, 26.0, 20.0), abs=1e-12)


def test_lagged_friction_steps_its_lubricant_and_resumes_from_the_state():
    machine = dataclasses.replace(load_machine(), effects={
        'friction_temperature': {'coeff_per_k': 0.04, 'tau_s': 600.0}})
    faces = ScrewModel(machine, dx_m=0.004).faces_m
    live = effects.LiveEffects(machine, faces)
    scale = live.model_kwargs['heat_scale']
    rng = np.random.default_rng(2)
    dt = rng.uniform(5.0, 90.0, 80)
    rise = np.concatenate(([0.0], np.cumsum(rng.uniform(0.0, 0.4, dt.size - 1))))
    t0 = machine.initial_temperature_c
    got = [scale(np.full(faces.size - 1, t0 + r), d) for r, d in zip(rise, dt)]
    # the exact first-order step of each rise: the lag of the samples at the steps' ends
    lub = effects.lowpass(np.cumsum(dt), rise, 600.0)
    assert np.array(got)[:, 0] == pytest.approx(1.0 - 0.04 * lub, rel=1e-12)
    assert 1.0 - got[-1][0] < 0.04 * rise[-1] * 0.9  # the lag holds the fall back
    # a twin restored from the state goes on where this one is
    again = effects.LiveEffects(machine, faces)
    again.restore(live.state())
    hot = np.full(faces.size - 1, t0 + 20.0)
    resumed = again.model_kwargs['heat_scale'](hot, 30.0)
    assert resumed == pytest.approx(scale(hot, 30.0), rel=1e-15)


@pytest.mark.parametrize('solver', ['implicit', 'explicit'])
def test_the_nut_lubricant_is_the_shaft_where_the_nut_heats_it(solver):
    # a short stroke at the travel's start: the nut's lubricant reads the shaft it runs
    # over, not the whole travel; at rest (no nut heat) it is the whole travel's mean
    machine = dataclasses.replace(load_machine(), effects={
        'friction_temperature': {'coeff_per_k': 0.04}})
    model = ScrewModel(machine, dx_m=0.004, dt_s=0.25, solver=solver)
    law = effects.LiveEffects(machine, model.faces_m).model_kwargs['heat_scale']
    t0 = machine.initial_temperature_c
    rise = 10.0 * model.s_m / machine.screw.length_m  # a field rising along the shaft
    seen = []

    def heat_scale(temperature_c, dt_s, nut_heat):  # noqa: ANN001, ANN202
        seen.append(nut_heat.copy())
        return law(temperature_c, dt_s, nut_heat)

    model.heat_scale = heat_scale
    model.temperature_c = t0 + rise
    x0, x1 = 0.05, 0.15  # the stroke [m], from the travel's start
    model.advance(Trajectory(np.array([0.0, 0.25]), np.array([x0, x1])), 0.25, t0)  # 24 m/min
    nut = seen[0]
    lo = machine.screw.travel_start_m + x0
    # the implicit step sweeps the stroke; the explicit solver's first step starts at x0
    hi = machine.screw.travel_start_m + (x1 if solver == 'implicit' else x0) + machine.nut.length_m
    inside = (model.s_m > lo + 0.004) & (model.s_m < hi - 0.004)
    outside = (model.s_m < lo - 0.004) | (model.s_m > hi + 0.004)
    assert np.all(nut[inside] > 0.0) and np.all(nut[outside] == 0.0)
    got = law(t0 + rise, 1.0, nut)[2]
    mean_under = float(nut @ rise / nut.sum())
    assert got == pytest.approx(1.0 - 0.04 * mean_under, rel=1e-12)
    # hand check: a uniform sweep's mean lies at the swept band's middle, within a cell
    assert mean_under == pytest.approx(10.0 * 0.5 * (lo + hi) / machine.screw.length_m,
                                       abs=10.0 * 0.004 / machine.screw.length_m)
    travel = effects.friction_weights(machine, model.faces_m)[2] @ rise
    assert law(t0 + rise, 1.0, np.zeros_like(nut))[2] == pytest.approx(1.0 - 0.04 * travel)
    assert law(t0 + rise, 1.0, None)[2] == pytest.approx(1.0 - 0.04 * travel)


@pytest.mark.parametrize('share', [0.0, 0.4, 1.0])
def test_the_air_reaches_a_housing_sensor_by_its_share_of_the_lag(share):
    # the shaft held at the cold start T_c, the air ramped T0 = T_c + r t: the sensor reads
    # T0 + g L[T_c - T0] + share (L[T0] - T0), L[r t] = r (t - tau (1 - exp(-t / tau)));
    # share 1 is a housing node, tau dT_h/dt = g T_shaft + (1 - g) T0 - T_h
    tau, g, r = 900.0, 0.7, 1.0 / 3600.0
    params = {f'{h}_{k}': v for h in ('front', 'rear', 'nut')
              for k, v in (('tau_s', tau), ('gain', g))}
    machine = dataclasses.replace(load_machine(), effects={
        'sensor_lag': {**params, 'air_share': share}})
    live = effects.LiveEffects(machine, ScrewModel(machine, dx_m=0.004).faces_m)
    cold = machine.initial_temperature_c
    t = np.arange(0.0, 7200.0 + 1e-9, 2.0)
    lag = r * (t - tau * -np.expm1(-t / tau))
    want = cold + r * t - g * lag + share * (lag - r * t)
    got = np.array([live.sensor_c('front_bearing', tt, cold, cold + r * tt) for tt in t])
    assert np.max(np.abs(got - want)) < 2e-4  # the steps' hold: r dt / 2 at most
    # the batch form of the same housing (the plant's outputs, the node's replay)
    measured = effects.Measured.from_series(t[-1], {'ambient_1': (t, cold + r * t)}, cold)
    traj = Trajectory(np.array([0.0, t[-1]]), np.zeros(2))
    read, _ = effects.apply_outputs(machine, traj, {'front_bearing': (t, np.full(t.size, cold))},
                                    np.zeros(0), np.zeros(1), np.zeros((0, 1)), measured)
    assert np.max(np.abs(read['front_bearing'] - want)) < 2e-4
