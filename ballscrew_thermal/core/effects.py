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
Effects: small physical extensions of the paper's model (Eqs 18-32).

Each effect is a family of forms; a form is told by its parameter names
(``MachineModel.effects`` holds name -> parameters, so a ``model.yaml`` with
effects runs as it is). Forms with a measured driver use a channel of the
data contract (``motor``, ``slide``, ``beam``); without that channel the loop
fits the parametric form instead. ``a(t)`` is the first-order warm-up of a
part while the axis runs (:class:`Activity`), ``L_tau[u]`` the first-order
lag ``tau dy/dt = u - y`` (:func:`lowpass`), ``t`` the time since the start
of the data set and ``T0(t)`` the measured ambient (mean of the ambient
sensors), else the machine's ``ambient_c``.

``ambient_drift``
    The air around the screw differs from what the ambient sensors read
    (T0 of Eqs 27, 29 becomes ``T0 + d(t)``). ``ramp`` {rate_c_per_h}:
    ``d = rate t``; ``smooth`` {rate_c_per_h, amp_c, tau_s}:
    ``d = rate t + amp (1 - exp(-t / tau))``; ``running`` {amp_c, tau_s}:
    ``d = amp a(t)``, air that warms while the axis runs and cools at rest;
    ``course`` {d_30min_c, ..., d_240min_c}: ``d`` linear between its values
    every half hour (0 at the start, held after 4 h), any smooth course; a
    fit holds it after the last knot its data reach (:func:`course_covered`).
``sensor_lag``
    The sensors sit on the housings (Section 5): each housing sensor reads
    ``T0 + gain * L_tau[T_shaft - T0]``; ``basic`` {tau_s, gain} for all,
    ``housing`` {front_tau_s, front_gain, rear_tau_s, rear_gain, nut_tau_s,
    nut_gain} each housing its own coupling; ``second_order`` {front_tau_s,
    front_tau2_s, front_gain, ...}: ``T0 + gain L_tau2[L_tau[T_shaft - T0]]``,
    a housing and a sensor of their own heat capacity in series;
    ``housing_air`` {front_tau_s, front_gain, ..., air_share}: ``T0 + gain
    L_tau[T_shaft - T0] + share (L_tau[T0] - T0)``, the air reaching the
    sensor through the housing too (share 1: a housing node between shaft
    and air, ``tau dT_h/dt = gain T_shaft + (1 - gain) T0 - T_h``).
``motor_heat``
    Heat through the coupling into the front end face (none in the paper,
    Section 2.1). ``warm_up`` {power_w, tau_s}: ``P = power a(t)``;
    ``idle`` {power_w, idle_power_w, tau_s}: ``P = power a(t) + idle_power
    (1 - exp(-t / tau))`` (a servo is warm while the axis rests);
    ``idle_lagged`` {..., idle_tau_s}: the idle heat on its own time constant
    ``idle_tau`` (short: a motor already warm when the screw starts cold);
    ``two_lag`` {..., power2_w, tau2_s}: ``+ power2 a_tau2(t)``, a second warm-up
    (two lags in series are ``(tau1 a_tau1 - tau2 a_tau2) / (tau1 - tau2)``);
    ``driven`` {gain_w_per_k, tau_s}: ``P = gain L_tau[T_motor - T0]``, from
    the measured motor temperature; ``coupled`` {conductance_w_per_k, tau_s}:
    ``P = G L_tau[T_motor - T_front]``, a conductance across the coupling from
    the motor to the shaft's end, whose temperature the front bearing sensor
    reads; ``node`` {gap_w_per_k, lagged_gap_w_per_k, rise_w_per_k,
    lagged_rise_w_per_k, tau_s}: ``P = G_g D_g + G_gl L_tau[D_g] + G_r D_r +
    G_rl L_tau[D_r]``, D_g = T_motor - T_front and D_r = T_motor - T0, the
    first-order transfer of a lumped coupling node between motor and shaft
    (``C dT_k/dt = G_1 (T_motor - T_k) - G_2 (T_k - T_c)``, ``P = G_2 (T_k -
    T_c)``, T_c read by the front sensor; exact in a steady air, a drifting
    one adds ``G_2 (L_tau[T0] - T0)``); the terms without lag also stand for
    a motor sensor slower than the coupling. It nests ``coupled`` and
    ``driven``; live, it heats once every driver has a reading.
``friction_temperature``
    Friction heat falls as the lubricant warms: each source (Eqs 1-9) is
    scaled by ``f(dT)``, dT = T_source - T_init, T_source the mean shaft
    temperature under the bearing, and for the nut the mean under the nut
    over the step, weighted as its heat enters the shaft (the whole travel
    at rest), the ambient's change included.
    ``basic`` {coeff_per_k}: ``f = max(0, 1 - coeff dT)``; ``saturating``
    {coeff_per_k, decay_per_k}: ``f = max(0, 1 - coeff (1 - exp(-decay dT))
    / decay)``, a viscosity that falls exponentially, a share of the
    friction viscous (``phi exp(-b dT) + 1 - phi`` is coeff = phi b, decay =
    b); decay 0 is the basic form; ``lagged`` {coeff_per_k, tau_s}: ``f =
    max(0, 1 - coeff L_tau[dT])``, a lubricant (grease, rings) of its own
    heat capacity.
``structure_growth``
    The bed and slide grow too (Section 5: measured curves are near-linear
    in position). ``warm_up`` {coeff_um_per_m, tau_s}: a deviation
    ``coeff x a(t)``; ``driven`` {slide_um_per_m_k, slide_um_per_k,
    slide_um_per_m2_k, beam_..., tau_s}: ``sum over c of (k_c x + l_c +
    b_c x^2) L_tau[T_c - T_c(0)]``, c the measured slide and beam
    temperatures (gain per metre of x, lever and bending of each; a channel
    not measured has zero gains).
``unexplained_source`` {start_m, step_m, q_00, q_01, ...}
    A non-parametric extra heat per length [W/m] along the screw, piecewise
    linear on knots ``start_m + i * step_m``, active while the axis runs;
    estimated by a regularised inverse from the residual. ``switched``
    {..., on_s}: active only from ``on_s`` after the start (a source that
    switches on during the run).

:func:`model_kwargs` turns the effects into :class:`ScrewModel` keywords and
:func:`simulate_effects` runs the model with them and applies the output
effects (sensor lag, structure growth); the plant simulator, the
calibration's checks and the ROS node use these.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping, Sequence, TypedDict

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.duty import overlap_m, Trajectory
from ballscrew_thermal.core.effect_specs import (
    air_share_of, check_effects, COURSE_KNOTS_S, COURSE_TERMS, form_name, lag_of, NODE_TERMS,
    REGISTRY, STRUCTURE_SENSORS, STRUCTURE_TERMS)
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.growth import deviation_positions_m
from ballscrew_thermal.core.params import MachineModel
from ballscrew_thermal.core.solver import (
    Ambient, Grid, HeatScale, ScrewModel, sensor_temperatures, SENSORS)

FloatArray = npt.NDArray[np.float64]


class ModelKwargs(TypedDict, total=False):
    """Keywords of the :class:`ScrewModel` that carries the effects (only those needed)."""

    extra_heat_fn: Callable[[float, float], FloatArray]
    heat_scale: HeatScale


class BatchKwargs(ModelKwargs, total=False):
    """
    :func:`model_kwargs`: the model's keywords and the ``ambient`` of the run.

    ``ambient`` is always there; it is not required only so that it may be
    popped before the rest is passed to :class:`ScrewModel`.
    """

    ambient: Ambient


# ----------------------------------------------------------------- building blocks

class Activity:
    """
    First-order response ``a(t)`` of a part that warms while the axis runs.

    ``tau da/dt = on(t) - a``, ``on = 1`` where the trajectory moves, ``a(0) =
    0``; exact for the piecewise constant ``on`` of a piecewise linear
    trajectory. Used by ``motor_heat`` and ``structure_growth``. With
    ``a0_at_start`` given, ``a`` starts from that value at the trajectory's
    first knot instead (one update of a live model, :class:`LiveEffects`).
    """

    def __init__(self, trajectory: Trajectory, tau_s: float,
                 a0_at_start: float | None = None) -> None:
        if not tau_s > 0.0:
            raise ParameterError(f'tau_s: {tau_s} must be positive')
        self.tau_s = float(tau_s)
        t = trajectory.t_s
        x = trajectory.x_m
        # knots with 0 prepended so that a(0) = 0 is defined before the motion
        if a0_at_start is None and t[0] > 0.0:
            self.t_k = np.concatenate(([0.0], t))
        else:
            self.t_k = t.copy()
        a0 = 0.0 if a0_at_start is None else float(a0_at_start)
        on = np.zeros(self.t_k.size)  # input on each interval starting at a knot
        if t.size > 1:
            moving = (np.abs(np.diff(x)) > 0.0).astype(float)
            on[self.t_k.size - t.size:self.t_k.size - 1] = moving
        self.on_k = on
        dur = np.diff(self.t_k)
        # a[k + 1] = on[k] + (a[k] - on[k]) exp(-dur[k] / tau): a lag of on held back
        a = lowpass(self.t_k, np.concatenate(([a0], on[:-1])), self.tau_s)
        step = on[:-1] * dur - (a[:-1] - on[:-1]) * self.tau_s * np.expm1(-dur / self.tau_s)
        self.a_k = a
        self.int_k = np.concatenate(([0.0], np.cumsum(step)))

    def _locate(self, t_s: npt.ArrayLike) -> tuple[FloatArray, npt.NDArray[np.int_]]:
        t = np.asarray(t_s, dtype=float)
        k = np.clip(np.searchsorted(self.t_k, t, side='right') - 1, 0, self.t_k.size - 1)
        return t, k

    def value(self, t_s: npt.ArrayLike) -> FloatArray:
        """Activity a(t) in [0, 1]."""
        t, k = self._locate(t_s)
        d = np.maximum(t - self.t_k[k], 0.0)
        return self.on_k[k] + (self.a_k[k] - self.on_k[k]) * np.exp(-d / self.tau_s)

    def integral(self, t_s: npt.ArrayLike) -> FloatArray:
        """Integral of a from the first knot to t [s]."""
        t, k = self._locate(t_s)
        d = np.maximum(t - self.t_k[k], 0.0)
        on, a0 = self.on_k[k], self.a_k[k]
        return self.int_k[k] + on * d + (a0 - on) * self.tau_s * (1.0 - np.exp(-d / self.tau_s))

    def mean(self, ta_s: npt.ArrayLike, tb_s: npt.ArrayLike) -> FloatArray:
        """Exact mean of a over [ta, tb]."""
        ta, tb = np.asarray(ta_s, dtype=float), np.asarray(tb_s, dtype=float)
        span = np.where(tb > ta, tb - ta, 1.0)
        return np.where(tb > ta, (self.integral(tb) - self.integral(ta)) / span,
                        self.value(ta))


def lowpass(t_s: FloatArray, u: FloatArray, tau_s: float, hold: str = 'zero'
            ) -> FloatArray:
    """
    First-order lag ``tau dy/dt = u - y`` of samples (``y = u[0]`` at the start).

    Exact for ``u`` held constant from each sample back to the previous one
    (``hold='zero'``) or linear between samples (``hold='linear'``, for
    coarse samples of a smooth input); vectorised over trailing axes of ``u``
    and evaluated in blocks so that the exponentials neither overflow nor
    underflow.
    """
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u, dtype=float)
    if t.size == 0:
        return u.copy()
    y = np.empty_like(u)
    # a step longer than 40 tau forgets the past to 4e-18: clipped, so blocks stay long
    rate = np.minimum(np.concatenate(([0.0], np.diff(t))) / tau_s, 40.0)
    shape = (-1,) + (1,) * (u.ndim - 1)
    keep = -np.expm1(-rate).reshape(shape)      # 1 - e_i
    if hold == 'linear':
        # y_i = e_i y_(i-1) + u_i - e_i u_(i-1) - (u_i - u_(i-1)) (1 - e_i) / r_i
        frac = np.where(rate > 1e-12, keep.ravel() / np.maximum(rate, 1e-300), 1.0)
        before = np.concatenate((u[:1], u[:-1]))
        drive = u - (1.0 - keep) * before - (u - before) * frac.reshape(shape)
    else:
        drive = keep * u
    cum = np.cumsum(rate)
    start, prev = 0, u[0]
    while start < t.size:
        base = cum[start] - rate[start]
        stop = max(int(np.searchsorted(cum, base + 600.0, side='right')), start + 1)
        c = (cum[start:stop] - base).reshape(shape)
        y[start:stop] = np.exp(-c) * (prev + np.cumsum(np.exp(c) * drive[start:stop], axis=0))
        prev = y[stop - 1]
        start = stop
    return y


def lowpass_chain(t_s: FloatArray, u: FloatArray, taus_s: Sequence[float], hold: str = 'zero'
                  ) -> FloatArray:
    """
    Cascade of first-order lags (:func:`lowpass`), one per time constant.

    The first stage holds ``u`` as ``hold`` says; the later ones take the
    previous stage's output, a continuous course, as linear between samples.
    """
    y = u
    for i, tau in enumerate(taus_s):
        y = lowpass(t_s, y, tau, hold if i == 0 else 'linear')
    return y


def lag_step(y0: float, u0: float, u1: float, dt_s: float, tau_s: float) -> float:
    """One exact step of ``tau dy/dt = u - y`` over ``dt_s``, ``u`` linear from u0 to u1."""
    r = dt_s / tau_s
    e = math.exp(-r)
    frac = -math.expm1(-r) / r if r > 1e-12 else 1.0
    return e * y0 + u1 - e * u0 - (u1 - u0) * frac


def smooth(t_s: FloatArray, values: FloatArray, window_s: float) -> FloatArray:
    """
    Local linear regression of irregular samples over a centred ``window_s``.

    Zero phase and exact for a linear course, at the ends too (where a
    running mean would lag by half a window of the trend); a window with
    one distinct time keeps its mean.
    """
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.size == 0:
        return v.copy()
    tc = t - t[0]

    def cum(x: FloatArray) -> FloatArray:
        return np.concatenate(([0.0], np.cumsum(x)))

    c0, c1, c2 = cum(np.ones(t.size)), cum(tc), cum(tc * tc)
    cy, cty = cum(v), cum(tc * v)
    lo = np.searchsorted(t, t - 0.5 * window_s, side='left')
    hi = np.searchsorted(t, t + 0.5 * window_s, side='right')
    n, s1, s2 = c0[hi] - c0[lo], c1[hi] - c1[lo], c2[hi] - c2[lo]
    sy, sty = cy[hi] - cy[lo], cty[hi] - cty[lo]
    # moments about each sample's own time
    m1 = s1 - n * tc
    m2 = s2 - 2.0 * tc * s1 + n * tc * tc
    my = sty - tc * sy
    det = n * m2 - m1 * m1
    ok = det > 1e-9 * np.maximum(n * m2, 1e-300)
    return np.where(ok, (sy * m2 - my * m1) / np.where(ok, det, 1.0), sy / n)


#: Spacing of the grid that measured inputs are held on [s].
MEASURED_STEP_S = 10.0
#: Window of the running mean that filters measured inputs to their noise [s].
MEASURED_WINDOW_S = 300.0
#: Driver (a :class:`Measured` channel) of each of ``NODE_TERMS`` and whether it is lagged.
NODE_DRIVES = (('motor_gap', False), ('motor_gap', True), ('motor', False), ('motor', True))
#: Suffix of a driver's key in an update's span: its value as measured, not lagged.
NOW = '.now'
#: Key of the second warm-up of ``motor_heat`` in ``two_lag`` form (the carried activities).
SECOND_WARM_UP = 'motor_heat.tau2'


@dataclass(frozen=True)
class Measured:
    """
    Measured inputs of the model on a uniform grid of the model clock.

    ``ambient_c`` is T0(t), the mean of the ambient sensors; without them
    the constant ``still_air_c`` given (the machine's ``ambient_c``), and
    ``ambient_measured`` is False. ``drivers`` are the rises that drive
    effects [K]: ``motor`` = T_motor - T0, ``motor_gap`` = T_motor -
    T_front_bearing, ``slide`` and ``beam`` their rise since the start.
    Between grid points the inputs are linear; before and after the samples
    they are held.
    """

    t_s: FloatArray
    ambient_c: FloatArray | None
    drivers: Mapping[str, FloatArray]
    ambient_measured: bool = True

    @classmethod
    def from_series(cls, t_end_s: float, series: Mapping[str, tuple[FloatArray, FloatArray]],
                    still_air_c: float, window_s: float = MEASURED_WINDOW_S) -> 'Measured':
        """
        Build from raw sensor series (t [s], degC) of the contract's names.

        Each series is filtered by :func:`smooth` over ``window_s`` and
        interpolated on the grid; the ambient is the mean of ``ambient_*``,
        else ``still_air_c`` [degC].
        """
        n = max(2, int(math.ceil(t_end_s / MEASURED_STEP_S)) + 1)
        grid = np.linspace(0.0, max(t_end_s, MEASURED_STEP_S), n)

        def on_grid(names: list[str]) -> FloatArray:
            rows = [np.interp(grid, series[k][0], smooth(series[k][0], series[k][1], window_s))
                    for k in names]
            return np.mean(rows, axis=0)

        usable = {k: v for k, v in series.items() if np.asarray(v[0]).size >= 2}
        amb_names = sorted(k for k in usable if k.startswith('ambient'))
        ambient = on_grid(amb_names) if amb_names else None
        measured = ambient is not None
        if ambient is None:
            ambient = np.full(grid.size, float(still_air_c))
        readings = {k: on_grid([k]) for k in ('motor', 'front_bearing') + STRUCTURE_SENSORS
                    if k in usable}
        drivers = driver_rises(readings, ambient, {k: v[0] for k, v in readings.items()})
        return cls(grid, ambient, drivers, measured)

    def ambient_mean(self, ta_s: npt.ArrayLike, tb_s: npt.ArrayLike) -> FloatArray:
        """Mean of T0 over [ta, tb] (the grid's linear interpolant) [degC]."""
        assert self.ambient_c is not None
        return self._mean(self.ambient_c, ta_s, tb_s)

    def _mean(self, y: FloatArray, ta_s: npt.ArrayLike, tb_s: npt.ArrayLike) -> FloatArray:
        return linear_mean(self.t_s, y, ta_s, tb_s)

    def mean(self, driver: str, ta_s: npt.ArrayLike, tb_s: npt.ArrayLike) -> FloatArray:
        """Mean of a driver over [ta, tb] [K]."""
        return self._mean(self.drivers[driver], ta_s, tb_s)

    def lagged(self, driver: str, tau_s: float) -> FloatArray:
        """``L_tau`` of a driver on the grid (linear hold between grid points) [K]."""
        return lowpass(self.t_s, self.drivers[driver], tau_s, 'linear')

    def lagged_at(self, driver: str, tau_s: float, t_s: npt.ArrayLike) -> FloatArray:
        """``L_tau`` of a driver at times t [K]."""
        return np.interp(np.asarray(t_s, dtype=float), self.t_s, self.lagged(driver, tau_s))

    def lagged_mean(self, driver: str, tau_s: float, ta_s: npt.ArrayLike,
                    tb_s: npt.ArrayLike) -> FloatArray:
        """Mean of ``L_tau`` of a driver over [ta, tb] [K]."""
        return self._mean(self.lagged(driver, tau_s), ta_s, tb_s)


def source_knots(params: Mapping[str, float]) -> tuple[FloatArray, FloatArray]:
    """Knots [m] and values [W/m] of an ``unexplained_source`` parameter set."""
    keys = sorted(k for k in params if k.startswith('q_'))
    knots = params['start_m'] + params['step_m'] * np.arange(len(keys), dtype=float)
    return knots, np.array([params[k] for k in keys])


def source_params(knots_m: FloatArray, q_w_per_m: FloatArray) -> dict[str, float]:
    """Parameter mapping of an ``unexplained_source`` on uniform knots."""
    out = {'start_m': float(knots_m[0]), 'step_m': float(knots_m[1] - knots_m[0])}
    out.update({f'q_{i:02d}': float(v) for i, v in enumerate(q_w_per_m)})
    return out


def hat_basis(faces_m: FloatArray, knots_m: FloatArray) -> FloatArray:
    """Integral over each cell of each piecewise-linear hat [m], (knots, cells)."""
    a, b = faces_m[:-1], faces_m[1:]
    step = knots_m[1] - knots_m[0]

    def prim(z: FloatArray, k: float) -> FloatArray:
        # antiderivative of the hat centred on k with half-width step
        r = np.clip((z - k) / step, -1.0, 1.0)
        return step * np.where(r < 0.0, 0.5 * (r + 1.0) ** 2, 0.5 + r - 0.5 * r * r)

    return np.array([prim(b, k) - prim(a, k) for k in knots_m])


def front_end_cells(faces_m: FloatArray, depth_m: float = 0.005) -> FloatArray:
    """Fraction of the coupling heat into each cell: uniform over the first ``depth_m``."""
    w = np.clip(faces_m[1:], 0.0, depth_m) - np.clip(faces_m[:-1], 0.0, depth_m)
    return w / w.sum()


def friction_factor(params: Mapping[str, float], rise_k: npt.ArrayLike) -> FloatArray:
    """Scale of a source's friction heat at its lubricant rise [K] (``friction_temperature``)."""
    return np.maximum(0.0, 1.0 - params['coeff_per_k'] * friction_shape(
        params.get('decay_per_k', 0.0), rise_k))


def friction_shape(decay_per_k: float, rise_k: npt.ArrayLike) -> FloatArray:
    """``(1 - exp(-decay dT)) / decay`` [K], ``dT`` at decay 0 (``friction_temperature``)."""
    r = np.asarray(rise_k, dtype=float)
    if decay_per_k <= 0.0:
        return r
    return -np.expm1(-decay_per_k * r) / decay_per_k


def friction_weights(machine: MachineModel, faces_m: FloatArray) -> FloatArray:
    """
    Weights (3, cells) of each source's lubricant temperature (``friction_temperature``).

    The mean shaft temperature under each bearing seat, and over the range
    the nut can sweep (its travel and its length) for the nut at rest
    (:meth:`FrictionScale.rise_k` takes the step's own range when it moves).
    """
    a, b = faces_m[:-1], faces_m[1:]
    sc = machine.screw
    w = np.array([overlap_m(0.0, machine.front_bearing.width_m, a, b),
                  overlap_m(sc.length_m - machine.rear_bearing.width_m,
                            machine.rear_bearing.width_m, a, b),
                  overlap_m(sc.travel_start_m, sc.travel_m + machine.nut.length_m, a, b)])
    return w / w.sum(axis=1, keepdims=True)


class FrictionScale:
    """
    Heat-scale callable of ``friction_temperature``: ``f`` of each source's lubricant rise.

    Called once per model step with the field at the step's start and the
    step [s]; the ``lagged`` form carries its lubricant rise from step to
    step (:attr:`lubricant`, the exact first-order step).
    """

    def __init__(self, machine: MachineModel, faces_m: FloatArray,
                 params: Mapping[str, float]) -> None:
        self.params = dict(params)
        self.weights = friction_weights(machine, faces_m)
        self.t_init = machine.initial_temperature_c
        self.tau_s = params.get('tau_s')
        #: lagged rise of each source's lubricant [K] (front, rear, nut)
        self.lubricant = np.zeros(3)

    def __call__(self, temperature_c: FloatArray, dt_s: float,
                 nut_heat: FloatArray | None = None) -> tuple[float, float, float]:
        """Return the scale of the front, rear and nut friction heat over the next step."""
        factors = self.of_rise(self.rise_k(temperature_c, nut_heat) - self.t_init, dt_s)
        return tuple(factors.tolist())

    def rise_k(self, field: FloatArray, nut_heat: FloatArray | None) -> FloatArray:
        """
        Mean of ``field`` under each source: the seats, and the nut where its heat goes.

        ``nut_heat`` (cells) is the nut's heat of the step in any unit, or
        None; without any (at rest) the nut's weights are the whole travel.
        """
        out = self.weights @ field
        if nut_heat is not None:
            total = float(nut_heat.sum())
            if total > 0.0:
                out[2] = float(nut_heat @ field) / total
        return out

    def of_rise(self, rise_k: FloatArray, dt_s: float) -> FloatArray:
        """Scale of each source's heat from its lubricant's rise [K] (stepped by ``dt_s``)."""
        if self.tau_s is not None:
            self.lubricant = self.lubricant + (rise_k - self.lubricant) * -math.expm1(
                -dt_s / self.tau_s)
            rise_k = self.lubricant
        return friction_factor(self.params, rise_k)


# ----------------------------------------------------------------- model assembly

class LiveEffects:
    """
    The machine's effects on a model advanced update by update (the node).

    Each update brings the trajectory since the last one and the latest
    readings of the drivers (ambient T0, motor, front bearing, slide, beam); the warm-up
    activities, the lagged drivers and the lagged sensor readings of
    ``sensor_lag`` are carried from one update to the next with the exact
    first-order steps of :class:`Activity` and :func:`lowpass` (a driver is
    linear between updates). Build the :class:`ScrewModel` with
    :attr:`model_kwargs` and call :meth:`advance` instead of
    ``model.advance``. The batch form (:func:`model_kwargs`) is this with one
    update over the whole trajectory and the drivers of a :class:`Measured`.
    """

    def __init__(self, machine: MachineModel, faces_m: FloatArray,
                 measured: Measured | None = None) -> None:
        eff = machine.effects
        check_effects(eff)
        self.machine = machine
        self.measured = measured
        self.forms = {name: form_name(name, p) for name, p in eff.items()}
        #: activity a of each warming part at the end of the last update
        self.activity = {name: 0.0 for name in ('motor_heat', 'structure_growth')
                         if name in eff and not REGISTRY[name].form(self.forms[name]).inputs}
        if self.forms.get('motor_heat') == 'two_lag':
            self.activity[SECOND_WARM_UP] = 0.0
        if self.forms.get('ambient_drift') == 'running':
            self.activity['ambient_drift'] = 0.0
        #: lagged driver per 'effect.channel' at the end of the last update: (t, u, lag)
        self.lag_state: dict[str, tuple[float, float, float]] = {}
        #: time of the cold start [s] and the structure's temperatures then [degC]
        self.start_s: float | None = None
        self.reference: dict[str, float] = {}
        self._act: dict[str, Activity] = {}
        self._span: tuple[float, float, dict[str, tuple[float, float]]] = (0.0, 0.0, {})
        self._lag: dict[str, tuple[float, ...]] = {}  # sensor -> (t_s, each stage's rise)
        heat_terms: list[Callable[[float, float], FloatArray]] = []
        if 'motor_heat' in eff:
            p = eff['motor_heat']
            cells = front_end_cells(faces_m)
            if self.forms['motor_heat'] in ('driven', 'coupled'):
                # the form is told by its parameter (check_effects above)
                gain = p['gain_w_per_k'] if 'gain_w_per_k' in p else p['conductance_w_per_k']
                heat_terms.append(lambda ta, tb: cells * gain * self._driven_mean(
                    'motor_heat', ta, tb))
            elif self.forms['motor_heat'] == 'node':
                terms = [(p[k], channel, lagged) for k, (channel, lagged) in
                         zip(NODE_TERMS, NODE_DRIVES) if p[k] != 0.0]
                heat_terms.append(lambda ta, tb: cells * sum(
                    gain * self._driven_mean('motor_heat', ta, tb, channel, lagged)
                    for gain, channel, lagged in terms) if self._has_drivers('motor_heat')
                    else 0.0 * cells)
            else:
                idle = p.get('idle_power_w', 0.0)
                second = p.get('power2_w', 0.0)
                heat_terms.append(lambda ta, tb: cells * (
                    p['power_w'] * float(self._act['motor_heat'].mean(ta, tb))
                    + (second * float(self._act[SECOND_WARM_UP].mean(ta, tb)) if second
                       else 0.0)
                    + idle * self._powered_mean(p.get('idle_tau_s', p['tau_s']), ta, tb)))
        if 'unexplained_source' in eff:
            knots, q = source_knots(eff['unexplained_source'])
            profile = q @ hat_basis(faces_m, knots)
            on = eff['unexplained_source'].get('on_s', 0.0)
            heat_terms.append(lambda ta, tb: profile * self._moving_after(on, ta, tb))
        #: keywords of the :class:`ScrewModel` that carries these effects
        self.model_kwargs: ModelKwargs = {}
        if heat_terms:
            none = np.zeros(faces_m.size - 1)  # per cell, as each term
            self.model_kwargs['extra_heat_fn'] = lambda ta, tb: sum(
                (f(ta, tb) for f in heat_terms), none)
        self._friction: FrictionScale | None = None
        if 'friction_temperature' in eff:
            self._friction = FrictionScale(machine, faces_m, eff['friction_temperature'])
            self.model_kwargs['heat_scale'] = self._friction

    def needs(self) -> tuple[str, ...]:
        """Sensors (contract names) whose readings the effects are driven by."""
        out: list[str] = []
        for name, form in self.forms.items():
            out += [s for s in REGISTRY[name].form(form).drivers if s not in out]
        return tuple(out)

    def check_sensors(self, sensors: Sequence[str], where: str) -> None:
        """Raise :class:`ParameterError` if a driven effect lacks the sensors it needs."""
        have = set(inputs_from(sensors))
        for name, form in self.forms.items():
            f = REGISTRY[name].form(form)
            if f.inputs and not f.served_by(have):
                raise ParameterError(f'{where}: effects.{name} is driven by the measured '
                                     f'{f.sensor_words} temperature; add it')

    def state(self) -> dict[str, Any]:
        """Return what is carried between updates (activities, lagged drivers and sensors)."""
        out = {'activity': dict(self.activity),
               'lag': {name: list(value) for name, value in self._lag.items()},
               'driven': {name: list(value) for name, value in self.lag_state.items()},
               'start_s': self.start_s, 'reference': dict(self.reference)}
        if self._friction is not None and self._friction.tau_s is not None:
            out['lubricant'] = self._friction.lubricant.tolist()
        return out

    def restore(self, state: Mapping[str, Any] | None = None) -> None:
        """Set the carried state from :meth:`state` (None: the cold one, nothing warmed up)."""
        self.activity = dict.fromkeys(self.activity, 0.0)
        self._lag = {}
        self.lag_state = {}
        self.start_s = None
        self.reference = {}
        if self._friction is not None:
            self._friction.lubricant = np.zeros(3)
        if state:
            self.activity.update({k: float(v) for k, v in state.get('activity', {}).items()
                                  if k in self.activity})
            self._lag = {k: tuple(float(x) for x in v) for k, v in state.get('lag', {}).items()}
            self.lag_state = {k: (float(t), float(u), float(y))
                              for k, (t, u, y) in state.get('driven', {}).items()}
            start = state.get('start_s')
            self.start_s = None if start is None else float(start)
            self.reference = {k: float(v) for k, v in state.get('reference', {}).items()}
            if self._friction is not None and 'lubricant' in state:
                self._friction.lubricant = np.array([float(x) for x in state['lubricant']])

    def bind(self, trajectory: Trajectory, *, from_rest: bool = False) -> None:
        """Make ``trajectory`` the motion of the next advance (``from_rest``: a(0) = 0)."""
        eff = self.machine.effects
        if self.start_s is None or from_rest:
            self.start_s = 0.0 if from_rest else float(trajectory.t_s[0])
        for name, a0 in self.activity.items():
            tau = eff['motor_heat']['tau2_s'] if name == SECOND_WARM_UP else eff[name]['tau_s']
            self._act[name] = Activity(trajectory, tau, None if from_rest else a0)
        if 'unexplained_source' in eff:
            self._act['motion'] = Activity(trajectory, 1e-6, None if from_rest else 0.0)

    # -- drivers ----------------------------------------------------------------------

    def driver_values(self, readings: Mapping[str, float], ambient_c: float
                      ) -> dict[str, float]:
        """Driver rises [K] from sensor readings [degC], as :class:`Measured` defines them."""
        for k in STRUCTURE_SENSORS:
            if k in readings:
                self.reference.setdefault(k, float(readings[k]))
        return {k: float(v) for k, v in driver_rises(readings, ambient_c, self.reference).items()}

    def channels(self, name: str) -> tuple[str, ...]:
        """:class:`Measured` drivers of effect ``name`` in its form."""
        return REGISTRY[name].form(self.forms[name]).inputs

    def _has_drivers(self, name: str) -> bool:
        """Whether every driver of ``name`` has a reading (live: none heats with a part)."""
        ends = self._span[2]
        return self.measured is not None or all(f'{name}.{c}' in ends
                                                for c in self.channels(name))

    def _driven_mean(self, name: str, ta: float, tb: float, channel: str | None = None,
                     lagged: bool = True) -> float:
        """Mean over [ta, tb] (this update) of a driver of ``name``, lagged or as measured."""
        channel = self.channels(name)[0] if channel is None else channel
        p = self.machine.effects[name]
        if self.measured is not None:
            a, b = ta - self._t0(), tb - self._t0()
            return float(self.measured.lagged_mean(channel, p['tau_s'], a, b) if lagged
                         else self.measured.mean(channel, a, b))
        key = f'{name}.{channel}' + ('' if lagged else NOW)
        t_a, t_b, ends = self._span
        if key not in ends:
            return 0.0
        ya, yb = ends[key]
        if t_b <= t_a:
            return yb
        w = min(max((0.5 * (ta + tb) - t_a) / (t_b - t_a), 0.0), 1.0)
        return (1.0 - w) * ya + w * yb

    def _moving_after(self, on_s: float, ta: float, tb: float) -> float:
        """Share of [ta, tb] that the axis moves and is ``on_s`` or more past the start."""
        lo = max(ta, self._t0() + on_s)
        if lo >= tb:
            return 0.0 if tb > ta or tb < self._t0() + on_s else float(
                self._act['motion'].value(tb))
        return float(self._act['motion'].mean(lo, tb)) * (tb - lo) / (tb - ta)

    def _t0(self) -> float:
        return 0.0 if self.start_s is None else self.start_s

    def _powered_mean(self, tau_s: float, ta: float, tb: float) -> float:
        """Mean over [ta, tb] of ``1 - exp(-(t - start) / tau)`` (powered since the start)."""
        a, b = ta - self._t0(), tb - self._t0()
        if b <= a:
            return float(-math.expm1(-max(a, 0.0) / tau_s))
        return 1.0 - tau_s * (math.exp(-max(a, 0.0) / tau_s) - math.exp(-max(b, 0.0) / tau_s)
                              ) / (b - a)

    def drift_c(self, ta_s: npt.ArrayLike, tb_s: npt.ArrayLike) -> FloatArray:
        """Mean of the ``ambient_drift`` d(t) over [ta, tb] (0 without it) [K]."""
        p = self.machine.effects.get('ambient_drift')
        if p is not None and self.forms['ambient_drift'] == 'running':  # its own warm-up
            return p['amp_c'] * self._act['ambient_drift'].mean(ta_s, tb_s)
        return drift_mean(p, np.asarray(ta_s, dtype=float) - self._t0(),
                          np.asarray(tb_s, dtype=float) - self._t0())

    def advance(self, model: ScrewModel, trajectory: Trajectory, t_end_s: float,
                ambient: Ambient | None = None,
                readings: Mapping[str, float] | None = None) -> None:
        """
        Advance ``model`` along ``trajectory`` to ``t_end_s`` and carry the states.

        ``ambient`` is the measured T0 (the drift is added here); ``readings``
        the latest driver sensors [degC] (``motor``, ``front_bearing``, ``slide``,
        ``beam``).
        """
        self.bind(trajectory)
        t_a = float(model.time_s)
        ends = {}
        if self.measured is None and readings is not None:
            amb = float(ambient) if ambient is not None and not callable(ambient) \
                else self.machine.ambient_c
            values = self.driver_values(readings, amb)
            for name, form in self.forms.items():
                if not REGISTRY[name].form(form).inputs:
                    continue
                tau = self.machine.effects[name]['tau_s']
                for channel in self.channels(name):
                    if channel not in values:
                        continue
                    key, u = f'{name}.{channel}', values[channel]
                    last = self.lag_state.get(key)
                    if last is None:
                        y = u
                    elif t_end_s > last[0]:
                        y = float(lag_step(last[2], last[1], u, t_end_s - last[0], tau))
                    else:
                        y = last[2]
                    ends[key] = (y if last is None else last[2], y)
                    ends[key + NOW] = (u if last is None else last[1], u)
                    self.lag_state[key] = (float(t_end_s), u, y)
        self._span = (t_a, float(t_end_s), ends)
        if 'ambient_drift' in self.machine.effects and ambient is not None \
                and not callable(ambient):
            base = float(ambient)
            ambient = lambda ta, tb: base + float(self.drift_c(ta, tb))  # noqa: E731
        model.advance(trajectory, t_end_s, ambient)
        for name in self.activity:
            self.activity[name] = float(self._act[name].value(t_end_s))

    def sensor_c(self, name: str, t_s: float, shaft_c: float, ambient_c: float) -> float:
        """Return what a housing sensor reads: the shaft's rise lagged by ``sensor_lag``."""
        p = self.machine.effects.get('sensor_lag')
        if p is None:
            return shaft_c
        ambient_c = ambient_c + float(self.drift_c(t_s, t_s))
        taus, gain = lag_of(p, name)
        n = len(taus)
        inputs = (shaft_c - ambient_c, ambient_c)  # the rise above the air, and the air
        last = self._lag.get(name)
        if last is not None and len(last) == 1 + n:  # before the air was lagged: settled
            last = (*last, *[ambient_c] * n)
        if last is None or len(last) != 1 + 2 * n:  # cold (or another form): settled
            stages = [u for u in inputs for _ in taus]
        elif t_s <= last[0]:
            stages = list(last[1:])
        else:
            dt = t_s - last[0]
            stages = []
            for j, u in enumerate(inputs):
                prev = last[1 + j * n:1 + (j + 1) * n]
                out = [float(lowpass(np.array([last[0], t_s]), np.array([prev[0], u]),
                                     taus[0])[-1])]
                for k in range(1, n):  # later stages: input linear over the step
                    out.append(lag_step(prev[k], prev[k - 1], out[k - 1], dt, taus[k]))
                stages += out
        self._lag[name] = (t_s, *stages)
        share = air_share_of(p)
        return ambient_c + share * (stages[2 * n - 1] - ambient_c) + gain * stages[n - 1]

    def lags(self, sensors: Sequence[str]) -> dict[str, tuple[tuple[float, ...], float]]:
        """Per sensor of ``sensors``: ``sensor_lag``'s stage time constants [s] and gain."""
        p = self.machine.effects.get('sensor_lag')
        return {} if p is None else {name: lag_of(p, name) for name in sensors}

    def shift_lag(self, name: str, rise_k: FloatArray) -> None:
        """Add ``rise_k`` to the lagged rise stages of sensor ``name`` (an observer corrects)."""
        last = self._lag.get(name)
        if last is None:
            return
        n = len(rise_k)
        stages = np.array(last[1:1 + n]) + rise_k
        self._lag[name] = (last[0], *stages.tolist(), *last[1 + n:])

    def _structure(self) -> dict[str, float]:
        """Per channel: lagged rise [K] of the driven ``structure_growth`` (else the activity)."""
        if self.forms.get('structure_growth') == 'driven':
            return {c: self.lag_state.get(f'structure_growth.{c}', (0.0, 0.0, 0.0))[2]
                    for c in STRUCTURE_SENSORS}
        return {'': self.activity['structure_growth']}

    def deviation_terms(self) -> tuple[float, float, float]:
        """
        Return the deviation the structure adds now.

        At x = 0 [m], per metre of x [m/m] and per m^2 of x [m/m^2].
        """
        p = self.machine.effects.get('structure_growth')
        if p is None:
            return 0.0, 0.0, 0.0
        if 'coeff_um_per_m' in p:
            return 0.0, 1e-6 * p['coeff_um_per_m'] * self.activity['structure_growth'], 0.0
        rise = self._structure()
        slope, lever, bend = (1e-6 * sum(p[f'{c}_{u}'] * v for c, v in rise.items())
                              for u in STRUCTURE_TERMS)
        return lever, slope, bend

    def deviation_extra_m(self, x_m: npt.ArrayLike) -> FloatArray:
        """Deviation the structure adds at axis positions x, at the model's time [m]."""
        lever, slope, bend = self.deviation_terms()
        x = np.asarray(x_m, dtype=float)
        return lever + slope * x + bend * x * x


def model_kwargs(machine: MachineModel, trajectory: Trajectory, faces_m: FloatArray,
                 measured: Measured | None = None) -> BatchKwargs:
    """
    :class:`ScrewModel` keywords and the ``ambient`` of the machine's effects.

    Returns a mapping with ``extra_heat_fn``, ``heat_scale`` and ``ambient``
    (only the keys the effects need) for a run over the whole trajectory from
    rest, the ambient and drivers from ``measured``; output effects are
    applied by :func:`apply_outputs`.
    """
    live = LiveEffects(machine, faces_m, measured)
    _need_drivers(live, measured)
    live.bind(trajectory, from_rest=True)
    return {**live.model_kwargs, 'ambient': ambient_fn(machine, measured, trajectory)}


def inputs_from(sensors: Sequence[str]) -> tuple[str, ...]:
    """:class:`Measured` drivers that readings of these sensors give."""
    out = [k for k in ('motor',) + STRUCTURE_SENSORS if k in sensors]
    if 'motor' in sensors and 'front_bearing' in sensors:
        out.append('motor_gap')
    return tuple(out)


def driver_rises(readings: Mapping[str, Any], ambient_c: Any,
                 reference: Mapping[str, Any]) -> dict[str, Any]:
    """
    Return the driver rises [K] from readings [degC] (numbers or arrays).

    ``motor`` = T_motor - T0, ``motor_gap`` = T_motor - T_front_bearing, ``slide`` and
    ``beam`` less their ``reference`` (the cold start).
    """
    out = {}
    if 'motor' in readings:
        out['motor'] = readings['motor'] - ambient_c
        if 'front_bearing' in readings:
            out['motor_gap'] = readings['motor'] - readings['front_bearing']
    for k in STRUCTURE_SENSORS:
        if k in readings:
            out[k] = readings[k] - reference[k]
    return out


def _need_drivers(live: LiveEffects, measured: Measured | None) -> None:
    for name, form in live.forms.items():
        if REGISTRY[name].form(form).inputs:
            have = set() if measured is None else set(measured.drivers)
            if not REGISTRY[name].form(form).served_by(have):
                chans = REGISTRY[name].form(form).sensor_words
                raise ParameterError(f'effects.{name}: the driven form needs the measured '
                                     f'{chans} temperature, which the data lack')


def drift_mean(params: Mapping[str, float] | None, ta_s: npt.ArrayLike,
               tb_s: npt.ArrayLike) -> FloatArray:
    """Mean of the ``ambient_drift`` d(t) over [ta, tb], t since the start (0 for None) [K]."""
    ta, tb = np.asarray(ta_s, dtype=float), np.asarray(tb_s, dtype=float)
    if params is None:
        return np.zeros(np.broadcast(ta, tb).shape)
    if form_name('ambient_drift', params) == 'course':
        return course_means(ta, tb) @ np.array([params[k] for k in COURSE_TERMS])
    out = params['rate_c_per_h'] / 3600.0 * 0.5 * (ta + tb)
    if 'amp_c' in params:
        tau = params['tau_s']
        span = tb - ta
        ea, eb = np.exp(-np.maximum(ta, 0.0) / tau), np.exp(-np.maximum(tb, 0.0) / tau)
        mean = np.where(span > 0.0, 1.0 - tau * (ea - eb) / np.where(span > 0, span, 1.0),
                        1.0 - ea)
        out = out + params['amp_c'] * mean
    return out


def course_covered(t_end_s: float) -> int:
    """
    Count the ``course`` knots the data up to ``t_end_s`` determine.

    A knot counts when the data reach a quarter into the rising flank of its
    hat; the later ones move (almost) no row.
    """
    starts = (0.0,) + COURSE_KNOTS_S[:-1]
    return max(1, sum(a + 0.25 * (b - a) < t_end_s for a, b in zip(starts, COURSE_KNOTS_S)))


def course_means(ta_s: npt.ArrayLike, tb_s: npt.ArrayLike) -> FloatArray:
    """
    Mean over [ta, tb] of each knot's hat of the ``course`` drift, (..., knots).

    A hat is 1 at its knot and 0 at the neighbouring ones (and at t = 0); the
    last is held at 1 after its knot. Where ta = tb, the value at ta.
    """
    ta, tb = np.broadcast_arrays(np.asarray(ta_s, dtype=float), np.asarray(tb_s, dtype=float))
    x = np.concatenate(([0.0], COURSE_KNOTS_S))
    return np.stack([linear_mean(x, hat, ta, tb) for hat in np.eye(x.size)[1:]], axis=-1)


def linear_mean(t_s: FloatArray, y: FloatArray, ta_s: npt.ArrayLike, tb_s: npt.ArrayLike
                ) -> FloatArray:
    """
    Mean over [ta, tb] of the linear interpolant of ``y`` at ``t_s``, held outside it.

    Where ta = tb, the value at ta.
    """
    t = t_s
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))))

    def integral(x: FloatArray) -> FloatArray:
        xc = np.clip(x, t[0], t[-1])
        k = np.clip(np.searchsorted(t, xc, side='right') - 1, 0, t.size - 2)
        d = xc - t[k]
        slope = (y[k + 1] - y[k]) / (t[k + 1] - t[k])
        inside = cum[k] + d * (y[k] + 0.5 * slope * d)
        return inside + (x - xc) * np.where(x > t[-1], y[-1], y[0])

    ta, tb = np.asarray(ta_s, dtype=float), np.asarray(tb_s, dtype=float)
    span = tb - ta
    point = np.interp(ta, t, y)
    return np.where(span > 0.0, (integral(tb) - integral(ta)) / np.where(span > 0, span, 1.0),
                    point)


def _ambient_mean(machine: MachineModel, measured: Measured | None,
                  trajectory: Trajectory | None
                  ) -> Callable[[FloatArray, FloatArray], FloatArray] | float:
    """Mean ambient over [ta, tb], vectorised (a float where it is constant)."""
    p = machine.effects.get('ambient_drift')
    drift: Callable[[FloatArray, FloatArray], FloatArray]
    if p is not None and form_name('ambient_drift', p) == 'running':
        if trajectory is None:
            raise ParameterError('effects.ambient_drift: the running form needs the motion')
        act = Activity(trajectory, p['tau_s'])
        drift = lambda ta, tb: p['amp_c'] * act.mean(ta, tb)  # noqa: E731
    else:
        drift = lambda ta, tb: drift_mean(p, ta, tb)  # noqa: E731
    if measured is not None and measured.ambient_c is not None:
        return lambda ta, tb: measured.ambient_mean(ta, tb) + drift(ta, tb)
    t0 = machine.ambient_c
    if p is None:
        return t0
    return lambda ta, tb: t0 + drift(ta, tb)


def ambient_fn(machine: MachineModel, measured: Measured | None = None,
               trajectory: Trajectory | None = None
               ) -> Callable[[float, float], float] | float:
    """
    Return the ambient of the model: measured T0 (else ``ambient_c``) plus the drift.

    ``ambient_drift``'s ``running`` form follows the motion of ``trajectory``.
    """
    fn = _ambient_mean(machine, measured, trajectory)
    if not callable(fn):
        return fn
    return lambda ta, tb: float(fn(np.asarray(ta, dtype=float), np.asarray(tb, dtype=float)))


def ambient_at(machine: MachineModel, t_s: npt.ArrayLike,
               measured: Measured | None = None,
               trajectory: Trajectory | None = None) -> FloatArray:
    """Ambient temperature at times t [degC]."""
    t = np.asarray(t_s, dtype=float)
    fn = _ambient_mean(machine, measured, trajectory)
    if not callable(fn):
        return np.full(t.shape, fn)
    return np.asarray(fn(t, t), dtype=float).reshape(t.shape)


def apply_outputs(machine: MachineModel, trajectory: Trajectory,
                  sensors: Mapping[str, tuple[FloatArray, FloatArray]],
                  sweep_t_s: FloatArray, targets_m: FloatArray, deviation_um: FloatArray,
                  measured: Measured | None = None
                  ) -> tuple[dict[str, FloatArray], FloatArray]:
    """
    Apply the output effects to raw model outputs.

    ``sensors`` maps a sensor to (times, shaft temperature); ``deviation_um``
    has shape (sweeps, targets). Returns the sensor readings and deviation.
    """
    eff = machine.effects
    out = {}
    for name, (t, temp) in sensors.items():
        if 'sensor_lag' in eff:
            taus, gain = lag_of(eff['sensor_lag'], name)
            amb = ambient_at(machine, t, measured, trajectory)
            share = air_share_of(eff['sensor_lag'])
            air = amb if share == 0.0 else amb + share * (lowpass_chain(t, amb, taus) - amb)
            temp = air + gain * lowpass_chain(t, temp - amb, taus)
        out[name] = temp
    dev = np.array(deviation_um, dtype=float)
    if 'structure_growth' in eff:
        p = eff['structure_growth']
        x = np.asarray(targets_m)[None, :]
        if form_name('structure_growth', p) == 'driven':
            for c in STRUCTURE_SENSORS:
                k, lever, bend = (p[f'{c}_{u}'] for u in STRUCTURE_TERMS)
                if k == 0.0 and lever == 0.0 and bend == 0.0:
                    continue
                if measured is None or c not in measured.drivers:
                    raise ParameterError(f'effects.structure_growth: the driven form needs '
                                         f'the measured {c} temperature, which the data lack')
                rise = measured.lagged_at(c, p['tau_s'], sweep_t_s)[:, None]
                dev = dev + (k * x + lever + bend * x * x) * rise
        else:
            act = Activity(trajectory, p['tau_s']).value(sweep_t_s)
            dev = dev + p['coeff_um_per_m'] * act[:, None] * x
    return out, dev


def simulate_effects(machine: MachineModel, trajectory: Trajectory,
                     sensor_t_s: Mapping[str, FloatArray], sweep_t_s: FloatArray,
                     targets_m: FloatArray, *, dx_m: float = 0.001, dt_s: float = 10.0,
                     theta: float = 0.5,
                     extra: Callable[[FloatArray], Callable[[float, float], FloatArray]]
                     | None = None, measured: Measured | None = None
                     ) -> tuple[dict[str, FloatArray], FloatArray]:
    """
    Run the model with its effects; readings at arbitrary sensor and sweep times.

    The field is kept at every step end and interpolated linearly in time;
    the nut sensor reads the field under the nut where it is at each sample.
    ``extra(faces_m) -> f(ta, tb)`` adds heat the library does not know (the
    plant's undeclared effects); ``measured`` gives the measured ambient and
    drivers. Returns (sensor readings [degC], deviation (sweeps, targets) [um]).
    """
    faces = Grid.from_dx(machine.screw.length_m, dx_m).faces_m
    kw = model_kwargs(machine, trajectory, faces, measured)
    ambient = kw['ambient']
    heat_fn = kw.get('extra_heat_fn')
    if extra is not None:
        more = extra(faces)
        known = heat_fn
        heat_fn = more if known is None else (
            lambda ta, tb: known(ta, tb) + more(ta, tb))
    mdl = ScrewModel(machine, dx_m=dx_m, dt_s=dt_s, theta=theta,
                     heat_scale=kw.get('heat_scale'), extra_heat_fn=heat_fn)
    t_all = [np.asarray(v, dtype=float) for v in sensor_t_s.values()]
    t_end = max([float(np.max(v)) for v in t_all if v.size]
                + [float(np.max(sweep_t_s)) if np.size(sweep_t_s) else 0.0])
    steps = max(1, int(math.ceil(t_end / dt_s - 1e-9)))
    edges = t_end * np.arange(steps + 1) / steps
    field = np.empty((edges.size, mdl.s_m.size))
    field[0] = mdl.temperature_c
    for i, tb in enumerate(edges[1:], start=1):
        mdl.advance(trajectory, float(tb), ambient)
        field[i] = mdl.temperature_c
    raw = {}
    for name, t in sensor_t_s.items():
        raw[name] = (np.asarray(t, dtype=float),
                     field_sensor(mdl, edges, field, name, np.asarray(t, dtype=float),
                                  trajectory))
    sweeps = np.asarray(sweep_t_s, dtype=float)
    dev = np.empty((sweeps.size, len(targets_m)))
    for k, ts in enumerate(sweeps):
        temp = _interp_field(edges, field, ts)
        faces = mdl.growth_faces_m(temp)
        dev[k] = 1e6 * np.interp(deviation_positions_m(machine, targets_m), mdl.faces_m, faces)
    return apply_outputs(machine, trajectory, raw, sweeps, np.asarray(targets_m), dev, measured)


def _interp_field(edges: FloatArray, field: FloatArray, t_s: float) -> FloatArray:
    i = int(np.clip(np.searchsorted(edges, t_s) - 1, 0, edges.size - 2))
    w = float(np.clip((t_s - edges[i]) / (edges[i + 1] - edges[i]), 0.0, 1.0))
    return (1.0 - w) * field[i] + w * field[i + 1]


def field_sensor(model: ScrewModel, edges: FloatArray, field: FloatArray, name: str,
                 t_s: FloatArray, trajectory: Trajectory) -> FloatArray:
    """Model reading of one sensor (paper's T1, T2, T3) at times t from a field history."""
    if name not in SENSORS:
        raise ParameterError(f'sensor {name!r}: the model predicts only {", ".join(SENSORS)}')
    i = np.clip(np.searchsorted(edges, t_s) - 1, 0, edges.size - 2)
    w = np.clip((t_s - edges[i]) / (edges[i + 1] - edges[i]), 0.0, 1.0)
    if name != 'nut':
        series = np.array([sensor_temperatures(model, row, 0.0)[name] for row in field])
        return (1.0 - w) * series[i] + w * series[i + 1]
    x = trajectory.position_m(t_s)
    m = model.machine
    u = m.screw.travel_start_m + x
    a, b = model.faces_m[:-1], model.faces_m[1:]
    out = np.empty(t_s.size)
    for k in range(t_s.size):
        wk = overlap_m(u[k], m.nut.length_m, a, b)
        lo, hi = np.flatnonzero(wk)[[0, -1]]
        seg = slice(lo, hi + 1)
        temp = (1.0 - w[k]) * field[i[k], seg] + w[k] * field[i[k] + 1, seg]
        out[k] = float(wk[seg] @ temp / wk[seg].sum())
    return out
