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


"""Solvers: Eq 28 by hand, stability, energy, convergence, cross-checks, growth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ballscrew_thermal.core import heat
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError, StabilityError
from ballscrew_thermal.core.growth import (
    free_growth_faces_m, growth_at_m, installed_growth_faces_m)
from ballscrew_thermal.core.params import (
    Condition, Installation, load_conditions, load_machine, Segment)
from ballscrew_thermal.core.solver import Grid, ScrewModel, simulate

M = load_machine()
COND = load_conditions()
RHO_C = 7850.0 * 448.0


def _run(machine, name, times, **kw):
    cond = COND[name]
    return simulate(machine, Trajectory.from_condition(cond), times, **kw)


def test_explicit_step_is_eq28_by_hand():
    model = ScrewModel(M, solver='explicit', dx_m=0.01)
    rng = np.random.default_rng(0)
    t0 = 20.0 + rng.uniform(0.0, 2.0, model.s_m.size)
    model.reset(t0)
    dt = 0.5 * model.dt_s
    x_nut = 0.3
    traj = Trajectory(np.array([0.0, 100.0]), np.array([x_nut, x_nut + 9.0]))  # 0.09 m/s
    model.advance(traj, dt)
    dx, d = 0.01, 0.037
    gamma = 70.0 * dt / (RHO_C * dx * dx)
    beta = 4.0 * dt / (RHO_C * d)
    h = 67.2
    s = model.s_m
    nut = (s >= 0.46 + x_nut) & (s <= 0.58 + x_nut)
    q = np.where(s <= 0.026, 1788.6, 0.0) + np.where(s >= 1.8 - 0.009, 1027.3, 0.0)
    q = q + np.where(nut, 605.7, 0.0)
    free = (s > 0.026) & (s < 1.8 - 0.009) & ~nut
    q = q - np.where(free, h * (t0 - 20.0), 0.0)
    n = s.size - 1
    expect = np.empty_like(t0)
    expect[0] = (1 - gamma) * t0[0] + gamma * t0[1] + beta * q[0]
    for i in range(1, n):
        expect[i] = gamma * (t0[i - 1] + t0[i + 1]) + (1 - 2 * gamma) * t0[i] + beta * q[i]
    expect[n] = (gamma * t0[n - 1] + (1 - gamma) * t0[n]
                 + beta * d / (4 * dx) * h * (20.0 - t0[n]) + beta * q[n])
    assert np.abs(model.temperature_c - expect).max() < 1e-12


def test_unstable_explicit_step_names_the_largest_stable_step():
    limit = 1.0 / (2 * 70.0 / (RHO_C * 0.001 ** 2) + 4 * 67.2 / (RHO_C * 0.037))
    assert ScrewModel(M, solver='explicit').dt_s == pytest.approx(limit)
    assert limit == pytest.approx(0.025119, rel=1e-4)
    with pytest.raises(StabilityError, match=r'largest stable step is dt_s = 0\.02511'):
        ScrewModel(M, solver='explicit', dt_s=0.05)
    ScrewModel(M, solver='explicit', dt_s=limit)  # at the limit: accepted


def test_bad_solver_settings():
    with pytest.raises(ParameterError, match="solver: 'magic'"):
        ScrewModel(M, solver='magic')
    with pytest.raises(ParameterError, match='dx_m: 0.25 m does not divide'):
        Grid.from_dx(1.8, 0.25)
    with pytest.raises(ParameterError, match='only 4 cells'):
        Grid.from_dx(1.8, 0.45)
    with pytest.raises(ParameterError, match='dt_s'):
        ScrewModel(M, dt_s=-1.0)


@pytest.mark.parametrize('solver, tol', [('implicit', 1e-9), ('explicit', 0.01)])
def test_adiabatic_screw_stores_exactly_the_heat_put_in(solver, tol):
    """With no convection, stored heat = q pi d L t of each source (Eqs 10, 20)."""
    m = dataclasses.replace(M, boundary=dataclasses.replace(
        M.boundary, h_forced_w_per_m2_k=0.0, h_free_w_per_m2_k=0.0))
    t_end = 300.0
    res = _run(m, '4', [t_end], solver=solver)
    b = m.boundary
    watts = (b.q_front_w_per_m2 * 0.026 + b.q_rear_w_per_m2 * 0.009
             + b.q_nut_w_per_m2 * 0.12) * math.pi * 0.037
    expected = watts * t_end
    stored = res.energy['stored_j']
    assert stored == pytest.approx(expected, rel=tol)
    assert res.energy['convected_j'] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize('solver, name, dx, t_end', [('implicit', '2', 0.001, 10800.0),
                                                     ('implicit', '5', 0.002, 5400.0),
                                                     ('explicit', '4', 0.004, 900.0)])
def test_energy_is_conserved(solver, name, dx, t_end):
    res = _run(M, name, [t_end], solver=solver, dx_m=dx)
    e = res.energy
    assert e['heat_in_j'] > 0 and e['convected_j'] > 0
    # heat in = stored + convected, exact up to rounding
    assert abs(e['heat_in_j'] - e['stored_j'] - e['convected_j']) < 1e-9 * e['heat_in_j']
    stored = 7850 * 448 * math.pi * 0.037 ** 2 / 4 * dx * np.sum(res.temperature_c[-1] - 20.0)
    assert e['stored_j'] == pytest.approx(stored, rel=1e-12)


def test_implicit_agrees_with_the_literal_explicit_scheme():
    # at 1 mm the bearing seats are whole cells for both (Eq 29 at the centres)
    times = [300.0, 600.0, 900.0]
    exp = _run(M, '4', times, solver='explicit')
    imp = _run(M, '4', times)
    assert np.abs(imp.temperature_c - exp.temperature_c).max() < 0.05
    assert 1e6 * np.abs(imp.growth_faces_m - exp.growth_faces_m).max() < 0.02


def test_halving_dx_and_dt_changes_results_below_tolerance():
    times = np.arange(1800.0, 10801.0, 1800.0)
    base = _run(M, '1', times)
    fine = _run(M, '1', times, dx_m=0.0005, dt_s=30.0)
    coarse_t = fine.temperature_c.reshape(times.size, -1, 2).mean(axis=2)
    assert np.abs(base.temperature_c - coarse_t).max() < 0.01
    assert 1e6 * np.abs(base.growth_faces_m - fine.growth_faces_m[:, ::2]).max() < 0.02
    for k in base.sensors_c:
        assert np.abs(base.sensors_c[k] - fine.sensors_c[k]).max() < 0.01


def test_crank_nicolson_is_second_order_in_time():
    m = M.with_boundary(q_nut_w_per_m2=0.0)  # forcing constant in time
    ref = _run(m, '2', [1200.0], dx_m=0.002, dt_s=0.5).temperature_c
    dts = np.array([240.0, 120.0, 60.0, 30.0])
    errs = [np.abs(_run(m, '2', [1200.0], dx_m=0.002, dt_s=dt).temperature_c - ref).max()
            for dt in dts]
    rate = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 1.8 < rate < 2.4


def test_cells_are_second_order_in_space():
    m = M.with_boundary(q_nut_w_per_m2=0.0)
    ref = _run(m, '2', [1200.0], dx_m=0.000125, dt_s=20.0)
    dxs = np.array([0.002, 0.001, 0.0005])
    errs = []
    for dx in dxs:
        res = _run(m, '2', [1200.0], dx_m=dx, dt_s=20.0)
        k = int(round(dx / 0.000125))
        errs.append(np.abs(res.temperature_c
                           - ref.temperature_c.reshape(1, -1, k).mean(axis=2)).max())
    rate = np.polyfit(np.log(dxs), np.log(errs), 1)[0]
    assert rate > 1.8


def test_heat_and_convection_follow_the_segment_feed():
    cond = Condition('mix', (Segment(600.0, 5.4, 0.0, 0.8), Segment(600.0, 2.7, 0.0, 0.8),
                             Segment(600.0)))
    traj = Trajectory.from_condition(cond)
    model = ScrewModel(M)
    pdx = math.pi * 0.037 * 0.001
    full = model.forcing(traj, 100.0, 160.0, 20.0)
    half = model.forcing(traj, 700.0, 760.0, 20.0)
    idle = model.forcing(traj, 1300.0, 1360.0, 20.0)
    nut_heat = math.pi * 0.037 * 0.12 * 605.7
    front_heat = math.pi * 0.037 * 0.026 * 1788.6
    rear_heat = math.pi * 0.037 * 0.009 * 1027.3
    assert full.heat_w.sum() == pytest.approx(nut_heat + front_heat + rear_heat)
    assert half.heat_w[400:1500].sum() == pytest.approx(0.5 * nut_heat)  # Eq 6: Q ~ n
    # bearings at 225 of 450 r/min by Eqs 1-4 (factors checked by hand in
    # test_heat_convection); at 1 mm cells 0-25 are the 26 mm front seat, the last 9 the rear
    half_front = front_heat * float(heat.bearing_speed_factor(M.front_bearing, 225.0, 450.0))
    half_rear = rear_heat * float(heat.bearing_speed_factor(M.rear_bearing, 225.0, 450.0))
    assert half_front == pytest.approx(1.8677, rel=1e-4)
    assert half_rear == pytest.approx(0.36574, rel=1e-4)
    assert half.heat_w[:26].sum() == pytest.approx(half_front, rel=1e-9)
    assert half.heat_w[-9:].sum() == pytest.approx(half_rear, rel=1e-9)
    assert half.heat_w.sum() == pytest.approx(half_front + half_rear + 0.5 * nut_heat)
    assert idle.heat_w.sum() == 0.0
    # convection of a free cell: h P dx with h(n) ~ n^(2/3) (Eq 17), 9 W/m2K at rest
    assert full.conductance_w_per_k[300] == pytest.approx(67.2 * pdx)
    assert half.conductance_w_per_k[300] == pytest.approx(67.2 * 0.5 ** (2 / 3) * pdx)
    assert idle.conductance_w_per_k[300] == pytest.approx(9.0 * pdx)


def test_sensors_of_a_linear_profile():
    """A window's mean of a linear profile is its value at the window's centre."""
    model = ScrewModel(M)
    model.reset(20.0 + 10.0 * model.s_m)  # exact cell means of T(s) = 20 + 10 s
    # front [0, 26 mm], rear [1.791, 1.8 m], nut at x = 0.4: [0.46 + 0.4, + 0.12 m]
    assert model.sensors_c(0.4) == pytest.approx(
        {'front_bearing': 20.0 + 10.0 * 0.013, 'rear_bearing': 20.0 + 10.0 * 1.7955,
         'nut': 20.0 + 10.0 * 0.92}, abs=1e-9)
    assert model.sensors_c(0.4) == pytest.approx(
        {'front_bearing': 20.13, 'rear_bearing': 37.955, 'nut': 29.2}, abs=1e-9)


def test_growth_eqs_31_32_by_hand():
    faces = np.linspace(0.0, 1.8, 181)
    dT = np.linspace(0.0, 10.0, 180)  # K per cell
    free = free_growth_faces_m(dT, 0.01, 12e-6)
    assert free[-1] == pytest.approx(12e-6 * 0.01 * dT.sum())
    assert free[50] == pytest.approx(12e-6 * 0.01 * dT[:50].sum())
    assert growth_at_m(free, faces, 0.505) == pytest.approx(0.5 * (free[50] + free[51]))


def test_installation_methods():
    faces = np.linspace(0.0, 1.8, 181)
    free = free_growth_faces_m(np.full(180, 5.0), 0.01, 12e-6)  # 108 um at the rear end
    fs = installed_growth_faces_m(free, faces, Installation('fixed_supported'))
    assert fs[-1] == pytest.approx(108e-6)
    held = installed_growth_faces_m(free, faces, Installation('fixed_fixed', 150e-6))
    assert np.abs(held).max() < 1e-15  # uniform warming fully held by the pre-stretch
    used_up = installed_growth_faces_m(free, faces, Installation('fixed_fixed', 30e-6))
    assert used_up[-1] == pytest.approx(78e-6)  # the excess over the pre-stretch grows
    assert used_up[90] == pytest.approx(54e-6 - 15e-6)
    with pytest.raises(ParameterError, match="'glued'"):
        Installation('glued')


def test_fixed_fixed_model_deviation_is_smaller():
    ff = dataclasses.replace(M, installation=Installation('fixed_fixed', 40e-6))
    free_run = _run(M, '2', [10800.0], dx_m=0.002)
    free = free_run.deviation_um([0.8])[0, 0]
    held = _run(ff, '2', [10800.0], dx_m=0.002).deviation_um([0.8])[0, 0]
    # Eq 32 held at both ends: u(s) = E(s) - s / L * min(E(L), pre-stretch),
    # nut middle at s = 0.46 + 0.8 + 0.06 = 1.32 m
    free_end = 1e6 * free_run.growth_faces_m[-1, -1]
    assert free_end < 40.0  # the 40 um pre-stretch is not used up
    assert held == pytest.approx(free - 1.32 / 1.8 * free_end, abs=1e-3)  # about 4.702 um
    assert 0.0 < held < free - 10.0


def test_stroke_cache_overflow_keeps_every_key_of_the_step():
    """A full cache is cleared without losing the intervals of the step being computed."""
    x = np.concatenate(([0.1, 0.2, 0.1, 0.2], np.linspace(0.25, 0.7, 40)))
    traj = Trajectory(np.arange(x.size, dtype=float), x)
    full = ScrewModel(M, dx_m=0.002)
    full._cache_full_pieces([(0.1, 0.2)])  # a stroke seen before ...
    for i in range(510):  # ... in a cache about to overflow
        full._overlap_cache[(-1.0, float(i))] = (0, 1, np.zeros(1))
    got = full.forcing(traj, 0.0, float(x.size - 1), 20.0)
    want = ScrewModel(M, dx_m=0.002).forcing(traj, 0.0, float(x.size - 1), 20.0)
    assert np.array_equal(got.heat_w, want.heat_w)
    assert np.array_equal(got.conductance_w_per_k, want.conductance_w_per_k)
    assert len(full._overlap_cache) < 60


def test_measured_positions_stop_the_stroke_cache_and_agree_with_it():
    """Positions that never repeat end the caching; the forcing is the cached one to 1e-12."""
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 200.0, 0.2)
    x = 0.4 + 0.35 * np.sin(t / 3.0) + rng.normal(0.0, 1e-5, t.size)
    traj = Trajectory(t, x)
    live = ScrewModel(M, dx_m=0.002)
    cached = ScrewModel(M, dx_m=0.002)
    for k in range(199):  # 1-s steps of 5 samples, as a live update makes them
        got = live.forcing(traj, float(k), float(k + 1), 20.0)
        cached._cache_lookups = 0  # keeps caching
        want = cached.forcing(traj, float(k), float(k + 1), 20.0)
        for a, b in ((got.heat_w, want.heat_w),
                     (got.conductance_w_per_k, want.conductance_w_per_k)):
            assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    assert live._cache_hits == 0 and 512 <= live._cache_lookups < 520
    assert len(cached._overlap_cache) > 0
    # a triangle wave repeats its strokes: it keeps the cache
    wave = ScrewModel(M, dx_m=0.002)
    tri = Trajectory(np.arange(0.0, 400.0, 2.0), np.tile([0.1, 0.5], 100))
    for k in range(39):  # 10 strokes a step
        wave.forcing(tri, 10.0 * k, 10.0 * k + 20.0, 20.0)
    assert wave._cache_hits == wave._cache_lookups - 2 > 0  # only the first two strokes miss


def test_steps_prepared_ahead_give_the_forcing_of_each_step():
    """prepare(): each step's forcing as computed alone, to 1e-12; other steps as before."""
    rng = np.random.default_rng(2)
    t = 50.0 + np.arange(0.0, 300.0, 0.2)
    x = np.clip(0.4 + 0.35 * np.sin(t / 3.0) + rng.normal(0.0, 1e-5, t.size), 0.0, 0.8)
    x[500:540] = 0.3  # resting
    edges = t[::5]
    ahead, alone = ScrewModel(M, dx_m=0.002), ScrewModel(M, dx_m=0.002)
    ahead.prepare(Trajectory(t, x), edges)
    assert len(ahead._prepared) == edges.size - 1
    for k in range(edges.size - 1):
        i = slice(5 * k, 5 * k + 6)
        step = Trajectory(t[i], x[i] + (1e-6 if k == 7 else 0.0))  # step 7: other motion
        got = ahead.forcing(step, float(edges[k]), float(edges[k + 1]), 20.0)
        want = alone.forcing(step, float(edges[k]), float(edges[k + 1]), 20.0)
        for a, b in ((got.heat_w, want.heat_w),
                     (got.conductance_w_per_k, want.conductance_w_per_k)):
            assert np.allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())
    assert not ahead._prepared  # each taken once (step 7's dropped)
    ahead.prepare(Trajectory(t, x), edges + 0.1)  # not at knots: nothing prepared
    assert not ahead._prepared
