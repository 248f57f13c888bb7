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

"""The Kalman filter on the screw model: hand checks and the reduced model's bound."""

from __future__ import annotations

from typing import Callable

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.sparse.linalg import expm_multiply

from ballscrew_thermal.core.effects import front_end_cells
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.observer import (
    _exp_and_integral, _modes, Observer, ObserverSettings, Reading, reference_heat_w,
    rest_conductance_w_per_k, truncation_bound)
from ballscrew_thermal.core.params import load_machine
from ballscrew_thermal.core.solver import ScrewModel


@pytest.fixture(scope='module')
def model() -> ScrewModel:
    return ScrewModel(load_machine(), dx_m=0.01, dt_s=30.0)


def _operator(model: ScrewModel) -> np.ndarray:
    """Build the full (N, N) matrix of C dT/dt = -K T + q at rest, over C, independently."""
    n = model.s_m.size
    g = model.conductance_w_per_k
    lap = np.diag(np.r_[g, np.full(n - 2, 2 * g), g]) - g * (np.eye(n, k=1) + np.eye(n, k=-1))
    return (lap + np.diag(rest_conductance_w_per_k(model))) / model.capacity_j_per_k


def test_two_mode_filter_by_hand(model: ScrewModel) -> None:
    """Prediction and one update of a two-mode filter equal the textbook formulas."""
    obs = Observer(model, ['front_bearing'], settings=ObserverSettings(mode='state', n_modes=2))
    assert obs.size == 2
    p0 = np.array([[0.3, 0.1], [0.1, 0.2]])
    obs.covariance = p0.copy()
    span = 60.0
    model.record = obs.record
    obs.record.clear()
    obs.record.span_s = span        # the axis at rest: no heat, rest convection
    obs.record.h_j_per_m2_k = span * model.machine.boundary.h_free_w_per_m2_k
    obs.predict(0.0)
    lam = obs.rates
    f = np.diag(np.exp(-lam * span))
    gamma = np.diag((1 - np.exp(-lam * span)) / lam)
    q = gamma @ obs.heat_psd @ gamma / span
    np.testing.assert_allclose(obs.covariance, f @ p0 @ f + q, rtol=1e-9, atol=1e-15)
    p1 = obs.covariance.copy()
    h = model.bearing_weights['front_bearing'] @ obs.shapes
    r = 0.04 ** 2
    nu = 0.7
    corr = obs.update(0.0, {'front_bearing': Reading(20.7, 20.0, r)}, 0.0)
    s = h @ p1 @ h + r
    k = p1 @ h / s
    np.testing.assert_allclose(corr.field_k, obs.shapes @ (k * nu), rtol=1e-12)
    np.testing.assert_allclose(obs.covariance, p1 - np.outer(k, k) * s, rtol=1e-9, atol=1e-14)
    assert corr.innovations[0].value_k == pytest.approx(nu)
    assert corr.innovations[0].variance_k2 == pytest.approx(s)
    # the corrected field, read by the sensor, moves by the gain's share of the innovation
    shift = model.bearing_weights['front_bearing'] @ corr.field_k
    assert shift == pytest.approx(nu * (h @ p1 @ h) / s, rel=1e-9)


def test_two_sensors_one_after_the_other_by_hand(model: ScrewModel) -> None:
    """The second reading's innovation is taken after the first one's correction."""
    obs = Observer(model, ['front_bearing', 'rear_bearing'],
                   settings=ObserverSettings(mode='state', n_modes=2))
    p = np.array([[0.3, 0.1], [0.1, 0.2]])
    obs.covariance = p.copy()
    h1 = model.bearing_weights['front_bearing'] @ obs.shapes
    h2 = model.bearing_weights['rear_bearing'] @ obs.shapes
    r1, r2 = 0.04 ** 2, 0.05 ** 2
    corr = obs.update(0.0, {'front_bearing': Reading(20.7, 20.0, r1),
                            'rear_bearing': Reading(20.2, 20.0, r2)}, 0.0)
    k1 = p @ h1 / (h1 @ p @ h1 + r1)
    x1 = k1 * 0.7
    p1 = p - np.outer(k1, h1 @ p)
    nu2 = 0.2 - h2 @ x1
    s2 = h2 @ p1 @ h2 + r2
    k2 = p1 @ h2 / s2
    assert corr.innovations[1].value_k == pytest.approx(nu2, rel=1e-9)
    assert corr.innovations[1].variance_k2 == pytest.approx(s2, rel=1e-9)
    np.testing.assert_allclose(corr.field_k, obs.shapes @ (x1 + k2 * nu2), rtol=1e-9)
    np.testing.assert_allclose(obs.covariance, p1 - np.outer(k2, h2 @ p1), rtol=1e-9,
                               atol=1e-15)


@pytest.mark.parametrize('span_s', [60.0, 3600.0, 86400.0])
def test_process_noise_is_the_integral_of_the_white_heat(
        model: ScrewModel, span_s: float) -> None:
    """Q over a span is int exp(-As) W exp(-As) ds (quadrature), short spans and long."""
    from scipy.integrate import quad_vec

    obs = Observer(model, ['front_bearing'], settings=ObserverSettings(mode='state', n_modes=6))
    obs.record.clear()
    obs.record.span_s = span_s
    obs.record.h_j_per_m2_k = span_s * model.machine.boundary.h_free_w_per_m2_k
    _, _, _, q = obs.transition(span_s, obs.record, 0.0)
    a = np.diag(obs.rates)
    want, _ = quad_vec(lambda t: expm(-a * t) @ obs.heat_psd @ expm(-a * t), 0.0, span_s,
                       epsrel=1e-9)
    np.testing.assert_allclose(q, want, rtol=0.01 if span_s < 100 else 1e-6,
                               atol=1e-6 * np.abs(want).max())


def test_modes_are_those_of_the_operator(model: ScrewModel) -> None:
    """The reduced model's rates and shapes solve the full eigenproblem."""
    a = _operator(model)
    rates, shapes = _modes(model, 6)
    np.testing.assert_allclose(a @ shapes, shapes * rates, atol=1e-12 * rates.max())
    np.testing.assert_allclose(shapes.T @ shapes, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(rates, np.sort(np.linalg.eigvalsh(a))[:6], rtol=1e-9)


@pytest.mark.parametrize('n_modes', [4, 16])
@pytest.mark.parametrize('source,sensor', [('motor', 'front_bearing'), ('front', 'front_bearing'),
                                           ('rear', 'rear_bearing'), ('nut', 'rear_bearing')])
def test_reduced_response_within_its_bound(model: ScrewModel, n_modes: int, source: str,
                                           sensor: str) -> None:
    """
    A step of heat: the reduced sensor response is within the stated bound of the full.

    The full response is the matrix exponential of the operator (scipy), not the modes.
    """
    heat = front_end_cells(model.faces_m) if source == 'motor' else reference_heat_w(model)[
        ('front', 'rear', 'nut').index(source)]
    w = model.bearing_weights[sensor]
    bound, gain = truncation_bound(model, n_modes, heat, w)
    a = _operator(model)
    u = heat / model.capacity_j_per_k
    steady = np.linalg.solve(a, u)
    assert w @ steady == pytest.approx(gain, rel=1e-9)
    times = np.array([60.0, 600.0, 1800.0, 3600.0, 4 * 3600.0])
    # T(t) = (I - exp(-A t)) A^-1 u
    full = np.array([w @ (steady - expm_multiply(-a * t, steady))
                     for t in times])
    rates, shapes = _modes(model, n_modes)
    b = shapes.T @ u
    reduced = np.array([(w @ shapes) @ ((1 - np.exp(-rates * t)) / rates * b) for t in times])
    err = np.abs(full - reduced)
    assert np.all(err <= bound * (1 + 1e-9) + 1e-12)
    assert bound < (0.4 if n_modes == 4 else 0.08) * abs(gain)
    # and the bound is not loose by orders of magnitude
    assert err.max() >= 0.02 * bound


def test_bound_falls_with_modes(model: ScrewModel) -> None:
    """More modes, a smaller bound (each neglected mode adds a non-negative term)."""
    heat = front_end_cells(model.faces_m)
    w = model.bearing_weights['front_bearing']
    bounds = [truncation_bound(model, n, heat, w)[0] for n in (2, 4, 8, 16, 32)]
    assert all(b1 <= b0 for b0, b1 in zip(bounds, bounds[1:]))
    assert bounds[-1] < 0.2 * bounds[0]


def test_transition_matches_expm_with_forced_convection(model: ScrewModel) -> None:
    """While moving (forced convection), the modes move with exp of the projected operator."""
    obs = Observer(model, ['front_bearing'], settings=ObserverSettings(mode='state', n_modes=5))
    span = 120.0
    obs.record.clear()
    obs.record.span_s = span
    obs.record.h_j_per_m2_k = span * 3.0 * model.machine.boundary.h_free_w_per_m2_k
    f, _, _, _ = obs.transition(span, obs.record, 0.0)
    a_full = _operator(model) + np.diag(2.0 * rest_conductance_w_per_k(model)) / \
        model.capacity_j_per_k
    expected = obs.shapes.T @ a_full @ obs.shapes
    np.testing.assert_allclose(f, expm(-expected * span), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('span_s', [1.0, 30.0, 3600.0])
def test_exponential_and_its_integral(model: ScrewModel, span_s: float) -> None:
    """The short-step series and the long-step Pade agree with quadrature of expm."""
    from scipy.integrate import quad_vec

    obs = Observer(model, ['front_bearing'], settings=ObserverSettings(mode='state'))
    a = np.diag(obs.rates) + 4.0 * obs.convection_projection
    fzz, integral = _exp_and_integral(a, span_s)
    np.testing.assert_allclose(fzz, expm(-a * span_s), rtol=1e-8, atol=1e-12)
    want, _ = quad_vec(lambda t: expm(-a * t), 0.0, span_s, epsrel=1e-10)
    np.testing.assert_allclose(integral, want, rtol=1e-7, atol=1e-9 * span_s)


def test_settings_and_sensors_are_checked(model: ScrewModel) -> None:
    with pytest.raises(ParameterError, match="observer: 'kalman'"):
        ObserverSettings(mode='kalman')
    with pytest.raises(ParameterError, match='observer_modes'):
        ObserverSettings(n_modes=0)
    with pytest.raises(ParameterError, match="'slide' is not one the model predicts"):
        Observer(model, ['slide'])
    explicit = ScrewModel(load_machine(), solver='explicit', dx_m=0.05)
    with pytest.raises(ParameterError, match='needs solver implicit'):
        Observer(explicit, ['nut'])


def test_checkpoint_state_round_trip(model: ScrewModel) -> None:
    """The multipliers and covariance come back; a misfit state is a cold start."""
    obs = Observer(model, ['front_bearing', 'nut'], settings=ObserverSettings(n_modes=4))
    obs.flux = np.array([1.2, 0.9, 1.1])
    obs.covariance = obs.covariance * 2.0
    state = obs.state()
    other = Observer(model, ['front_bearing', 'nut'], settings=ObserverSettings(n_modes=4))
    other.restore(state)
    np.testing.assert_array_equal(other.flux, obs.flux)
    np.testing.assert_array_equal(other.covariance, obs.covariance)
    other.restore({'flux': [1.0, 1.0], 'covariance': []})
    np.testing.assert_array_equal(other.flux, np.ones(3))
    np.testing.assert_allclose(other.covariance, other.initial_covariance())
    # a state of another size of either part is a cold start too
    other.restore({'flux': [1.2, 0.9], 'covariance': state['covariance']})
    np.testing.assert_array_equal(other.flux, np.ones(3))
    np.testing.assert_allclose(other.covariance, other.initial_covariance())
    other.restore({'flux': state['flux'], 'covariance': [[1.0]]})
    np.testing.assert_array_equal(other.flux, np.ones(3))


def _monitored(plant: ScrewModel, read: Callable[[float, dict], dict],
               until_s: float = 2400.0, mode: str = 'state+fluxes') -> tuple[list, float]:
    """
    Run the monitor on a filter of ``plant``'s FDM over a moving nut; return its ranking.

    ``read(t, truth)`` turns the plant's sensors into readings; 0.03 K of
    noise every second is added.
    """
    from ballscrew_thermal.core.duty import Trajectory
    from ballscrew_thermal.core.monitor import ResidualMonitor

    model = ScrewModel(plant.machine, dx_m=plant.dx_m, dt_s=plant.dt_s)
    obs = Observer(model, ['front_bearing', 'rear_bearing', 'nut'],
                   settings=ObserverSettings(mode))
    monitor = ResidualMonitor(obs)
    rng = np.random.default_rng(0)

    def position(t: float) -> float:  # 0 .. 0.8 m and back at 5.4 m/min
        phase = (t * 0.09) % 1.6
        return phase if phase <= 0.8 else 1.6 - phase

    for t in np.arange(1.0, until_s):
        x = position(t)
        trajectory = Trajectory(np.array([t - 1.0, t]), np.array([position(t - 1.0), x]))
        plant.advance(trajectory, t)
        model.advance(trajectory, t)
        obs.predict(x)
        truth, predicted = read(t, plant.sensors_c(x)), model.sensors_c(x)
        readings = {k: Reading(truth[k] + rng.normal(0.0, 0.03), predicted[k], 0.03 ** 2)
                    for k in obs.sensors}
        corr = obs.update(t, readings, x)
        model.temperature_c = model.temperature_c + corr.field_k
        monitor.add(t, corr.innovations, {k: predicted[k] - 20.0 for k in obs.sensors})
    found = monitor.ranking(until_s - 1.0)
    assert found is not None
    return found[0], monitor.glr_threshold


def test_the_monitor_names_a_source_and_its_power() -> None:
    """
    A 4-W band source switched on under a moving nut: its signature fits best.

    Plant and model are the same FDM, the plant with the source; exact readings
    with 0.03 K of noise every second; the source's place and power come back.
    """
    plant = ScrewModel(load_machine(), dx_m=0.01, dt_s=1.0)
    faces = plant.faces_m
    band = np.clip(faces[1:], 0.85, 0.95) - np.clip(faces[:-1], 0.85, 0.95)
    heat = 4.0 * band / band.sum()
    onset = 600.0
    plant.extra_heat_fn = lambda ta, tb: heat * max(0.0, tb - max(ta, onset)) / (tb - ta)
    ranking, threshold = _monitored(plant, lambda t, truth: truth)
    (name, ratio, amplitude), *rest = ranking
    assert name == 'unexplained_source at s = 0.9 m', ranking[:3]
    neighbours = ('unexplained_source at s = 0.85 m', 'unexplained_source at s = 0.95 m')
    assert ratio > max(r for n, r, _ in rest if n not in neighbours)
    assert 3.0 < amplitude < 5.0
    assert ratio > threshold


def test_one_gain_of_every_housing_needs_two_housing_sensors(model: ScrewModel) -> None:
    from ballscrew_thermal.core.monitor import candidates

    def names(sensors: list[str]) -> list[str]:
        return [c.name for c in candidates(Observer(model, sensors)) if 'every' in c.name]

    assert names(['nut']) == []
    assert names(['front_bearing', 'nut']) == ['sensor_lag gain of every housing sensor']
    both = candidates(Observer(model, ['front_bearing', 'nut']))[-1]
    assert both.gain_of == ('front_bearing', 'nut')


@pytest.mark.parametrize('mode', ['state', 'state+fluxes'])
def test_the_monitor_names_housing_sensors_that_read_a_part_of_the_rise(mode: str) -> None:
    """
    From 600 s on, all three housing sensors read 0.8 of their rise above the air.

    The filter takes them for the shaft; 600 s later the signature of one gain
    on every housing fits better than any single sensor's gain, the air or a
    source (or, in ``state``, a flux), its amplitude of the gain error's sign
    and at most its size (-0.2; the filter has taken a part of it into the
    field and the fluxes).
    """
    plant = ScrewModel(load_machine(), dx_m=0.01, dt_s=1.0)
    air = plant.machine.ambient_c

    def read(t: float, truth: dict) -> dict:
        gain = 0.8 if t >= 600.0 else 1.0
        return {k: air + gain * (v - air) for k, v in truth.items()}

    ranking, threshold = _monitored(plant, read, until_s=1200.0, mode=mode)
    (name, ratio, amplitude), *_ = ranking
    assert name == 'sensor_lag gain of every housing sensor', ranking[:6]
    assert ratio > threshold
    assert -0.25 < amplitude < -0.05
