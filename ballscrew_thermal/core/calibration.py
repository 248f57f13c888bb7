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
Calibration of x1..x4 and of effect parameters against measured data.

Objective (paper Eq 36, weighted): for each data set and channel (front and
rear bearing, nut, deviation) the mean squared error divided by the
channel's noise variance, averaged over channels and summed over data sets;
with unit weights and one sample per channel and moment it is Eq 36.

The box of x1..x4 is the machine file's ``calibration_box`` (default: Eq 35,
the paper's prior for the DK-1200); :func:`widened_box` gives physically
plausible limits around the machine file's values for a fit that ends on
the box. The measured ambient enters every fit as a known input.

* :func:`rsm_calibrate`: paper Section 3.2. A face-centred central composite
  design over the box, the second-order surface of Eqs 33-34 fitted by
  least squares (R^2 reported), its minimum in the box, then the box shrunk
  around the minimum and the design repeated (Box-Wilson sequential RSM)
  until the minimum stops moving; the optimum is checked by a real
  simulation (:func:`simulated_objective`).
* :func:`fit`: direct least squares of the same four parameters plus any
  effects: x1..x3 and the linear effect amplitudes by bounded linear least
  squares (the model is linear in them, :mod:`~ballscrew_thermal.core.response`),
  x4 and the nonlinear effect parameters by a bounded quasi-Newton search
  (L-BFGS-B) around it;
  :meth:`Fitter.cross_validate` refits the linear ones with one data set
  held out; :meth:`Fitter.standard_errors` gives every parameter's standard error.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
import hashlib
import itertools
import math
from typing import Any, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from scipy import optimize

from ballscrew_thermal.core.effect_specs import (
    air_share_of, COURSE_TERMS, form_name, HOUSINGS, lag_of, NODE_TERMS, REGISTRY,
    STRUCTURE_SENSORS, STRUCTURE_TERMS)
from ballscrew_thermal.core.effects import (
    Activity, course_covered, friction_shape, FrictionScale, lowpass, lowpass_chain,
    simulate_effects,
    source_params)
from ballscrew_thermal.core.errors import CalibrationError
from ballscrew_thermal.core.params import MachineModel
from ballscrew_thermal.core.response import (
    BOUNDARY_KEYS, EQ35_BOUNDS, lagrange, Observations, ON_NODES, Responses, RowSet,
    TAU_NODES)
from ballscrew_thermal.core.solver import SENSORS

FloatArray = npt.NDArray[np.float64]

#: Linear amplitudes of each effect form, in column order.
LINEAR = {('ambient_drift', 'ramp'): ('rate_c_per_h',),
          ('ambient_drift', 'smooth'): ('rate_c_per_h', 'amp_c'),
          ('ambient_drift', 'running'): ('amp_c',),
          ('ambient_drift', 'course'): COURSE_TERMS,
          ('motor_heat', 'warm_up'): ('power_w',),
          ('motor_heat', 'idle'): ('power_w', 'idle_power_w'),
          ('motor_heat', 'idle_lagged'): ('power_w', 'idle_power_w'),
          ('motor_heat', 'two_lag'): ('power_w', 'power2_w', 'idle_power_w'),
          ('motor_heat', 'driven'): ('gain_w_per_k',),
          ('motor_heat', 'coupled'): ('conductance_w_per_k',),
          ('motor_heat', 'node'): NODE_TERMS,
          ('structure_growth', 'warm_up'): ('coeff_um_per_m',),
          ('structure_growth', 'driven'): tuple(f'{c}_{u}' for c in STRUCTURE_SENSORS
                                                for u in STRUCTURE_TERMS)}
#: Nonlinear parameters of each effect form, fitted by the outer search (log scale: True).
NONLINEAR = {('sensor_lag', 'basic'): (('tau_s', True), ('gain', False)),
             ('sensor_lag', 'housing'): tuple((f'{h}_{p}', p == 'tau_s')
                                              for h in HOUSINGS.values()
                                              for p in ('tau_s', 'gain')),
             ('sensor_lag', 'second_order'): tuple((f'{h}_{p}', p != 'gain')
                                                   for h in HOUSINGS.values()
                                                   for p in ('tau_s', 'tau2_s', 'gain')),
             ('sensor_lag', 'housing_air'): tuple((f'{h}_{p}', p == 'tau_s')
                                                  for h in HOUSINGS.values()
                                                  for p in ('tau_s', 'gain'))
             + (('air_share', False),),
             ('friction_temperature', 'basic'): (('coeff_per_k', False),),
             ('friction_temperature', 'saturating'): (('coeff_per_k', False),
                                                      ('decay_per_k', False)),
             ('friction_temperature', 'lagged'): (('coeff_per_k', False), ('tau_s', True)),
             ('unexplained_source', 'switched'): (('on_s', False),),
             ('ambient_drift', 'smooth'): (('tau_s', True),),
             ('ambient_drift', 'running'): (('tau_s', True),),
             **{('motor_heat', f): (('tau_s', True),)
                for f in ('warm_up', 'idle', 'driven', 'coupled', 'node')},
             ('motor_heat', 'idle_lagged'): (('tau_s', True), ('idle_tau_s', True)),
             ('motor_heat', 'two_lag'): (('tau_s', True), ('tau2_s', True),
                                         ('idle_tau_s', True)),
             **{('structure_growth', f): (('tau_s', True),) for f in ('warm_up', 'driven')}}
#: Degree of the polynomial in the lubricant rise that carries the friction shape.
FRICTION_DEGREE = 4
#: Lags of the lubricant whose responses the ``lagged`` friction is interpolated in [s].
FRICTION_TAU_NODES = TAU_NODES[(TAU_NODES > 20.0) & (TAU_NODES < 15000.0)]
#: Effects with linear amplitudes, in the order of their design columns.
LINEAR_ORDER = ('ambient_drift', 'motor_heat', 'structure_growth')
#: Knots of the unexplained source along the screw [m] and its smoothing.
SOURCE_STEP_M = 0.05
SOURCE_SMOOTHING = 3e-4
#: Factor around a start's x4 that a fit from it searches first.
H_WINDOW = 1.3
#: Restarts of a full fit's search that ended on its budget, while each gains RESTART_GAIN.
RESTARTS = 2
RESTART_GAIN = 5e-3
#: The search's forward-difference step, in the units a parameter is searched in (see run:
#: x4 packed -1..1 across its window, a log time constant, a gain, a coefficient, a
#: switch-on time in ON_STEP_S), and its tolerances on the objective and on the gradient
#: (the gradient's rounding noise at that step, about 1e-7, lies above SEARCH_GTOL: the
#: searches end on SEARCH_FTOL or their budget).
SEARCH_EPS = 1e-5
SEARCH_FTOL = 1e-10
SEARCH_GTOL = 1e-8
#: Half-width of the window [s] the unexplained source's switch-on time is searched in
#: around its start (each value between two nodes of ON_NODES costs marches, as x4's).
ON_WINDOW_S = 1500.0
#: Spacing of ON_NODES [s]: the switch-on time's unit in the search.
ON_STEP_S = float(ON_NODES[1] - ON_NODES[0])
#: How far the widened box reaches around the machine file's x1..x4 (factor below, above).
WIDEN = (0.2, 5.0)

Box = tuple[tuple[float, float], ...]


def calibration_box(machine: MachineModel) -> Box:
    """Bounds of x1..x4 the fit keeps to: the machine file's ``calibration_box``, else Eq 35."""
    box = getattr(machine, 'calibration_box', None)
    return EQ35_BOUNDS if box is None else box.bounds()


def widened_box(machine: MachineModel) -> Box:
    """Return the box widened to plausible limits: ``WIDEN`` times the machine's x1..x4."""
    b = machine.boundary
    out = []
    for key, (lo, hi) in zip(BOUNDARY_KEYS, calibration_box(machine)):
        v = float(getattr(b, key))
        out.append((min(lo, WIDEN[0] * v), max(hi, WIDEN[1] * v)))
    # the convection responses are marched at H_NODES: stay inside them
    h_lo, h_hi = out[3]
    out[3] = (max(h_lo, 10.0), min(h_hi, 400.0))
    return tuple(out)


def default_forms(effects: Sequence[str]) -> dict[str, str]:
    """Return the basic form of each effect."""
    return {name: REGISTRY[name].forms[0].name for name in effects}


@dataclass(frozen=True)
class Fit:
    """Calibrated boundary (x1..x4) and effect parameters, with the objective."""

    boundary: Mapping[str, float]
    effects: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    objective: float = math.nan           #: weighted Eq 36 over the fitted data sets
    per_dataset: tuple[float, ...] = ()   #: its terms, one per data set
    box: Box = EQ35_BOUNDS                #: bounds of x1..x4 it was fitted in

    def machine(self, base: MachineModel) -> MachineModel:
        """Return the machine with this fit's boundary and effects."""
        return dataclasses.replace(base.with_boundary(**self.boundary),
                                   effects={k: dict(v) for k, v in self.effects.items()})

    @property
    def forms(self) -> dict[str, str]:
        """Form of each effect (told by its parameters)."""
        return {k: form_name(k, v) for k, v in self.effects.items()}

    @property
    def n_params(self) -> int:
        """Count the fitted parameters (x1..x4 and the effects')."""
        return 4 + sum(len(v) - (2 if k == 'unexplained_source' else 0)
                       for k, v in self.effects.items())

    def at_bounds(self, tol: float = 1e-3) -> list[tuple[str, str, float]]:
        """x1..x4 that end on the box: (key, 'lower' or 'upper', bound)."""
        out = []
        for key, (lo, hi) in zip(BOUNDARY_KEYS, self.box):
            v = self.boundary[key]
            span = hi - lo
            if v <= lo + tol * span:
                out.append((key, 'lower', lo))
            elif v >= hi - tol * span:
                out.append((key, 'upper', hi))
        return out


# ----------------------------------------------------------------- design matrices

def _weights(resp: Responses, which: str = 'fit') -> tuple[FloatArray, float]:
    """
    Row weights and constant term of the objective (each channel's MSE / variance).

    A binned row weighs as many samples as it holds; the constant is the
    samples' scatter about their rows (:meth:`RowSet.binned`).
    """
    rs = resp.rowset(which)
    w = np.empty(rs.n_rows)
    chans = resp.obs.channels
    const = 0.0
    for ch in chans:
        sl = rs.slices[ch]
        n = max(rs.samples[ch], 1)
        w[sl] = np.sqrt(rs.weight[sl]) / (resp.obs.sigma[ch] * math.sqrt(n * len(chans)))
        const += rs.scatter[ch] / (resp.obs.sigma[ch] ** 2 * n * len(chans))
    return w, const


def source_grid_m(machine: MachineModel) -> tuple[float, ...]:
    """Knots [m] of the unexplained source's hats along the screw (``SOURCE_STEP_M`` apart)."""
    n = int(round(machine.screw.length_m / SOURCE_STEP_M))
    return tuple(np.round(np.linspace(0.0, machine.screw.length_m, n + 1), 6))


class Design:
    """Columns of the linear part for one data set, at given nonlinear parameters."""

    def __init__(self, resp: Responses, effects: Sequence[str], which: str = 'fit',
                 forms: Mapping[str, str] | None = None) -> None:
        self.resp = resp
        self.effects = tuple(effects)
        self.forms = {**default_forms(self.effects), **(forms or {})}
        self.which = which
        self.rows = resp.rowset(which)
        self.w, self.const = _weights(resp, which)
        self.y = self.rows.values
        self.fric_hist: FloatArray | None = None
        self._fric_key = ''
        # the design before the sensor lag at the last (h, nl), and per channel its
        # lagged rows and normal-equation terms: a search that moves one lag leaves
        # the other channels and everything before the lag as they were
        self._pre_key: tuple[Any, ...] | None = None
        self._pre: tuple[FloatArray, FloatArray] | None = None
        self._memo: dict[tuple[str, str], tuple[tuple[Any, ...], Any]] = {}  # latest only

    def set_friction(self, hist: FloatArray) -> None:
        """Linearise the friction feedback about the lubricant rise ``hist`` (steps, 3)."""
        self.fric_hist = hist
        # by content: a cached response must never be taken for another history
        self._fric_key = hashlib.sha1(np.ascontiguousarray(hist).tobytes()).hexdigest()
        self._pre_key = None

    def _pre_lag(self, h: float, nl: Mapping[str, Mapping[str, float]]
                 ) -> tuple[FloatArray, FloatArray]:
        """Design and ambient offsets before ``sensor_lag`` (cached for one (h, nl))."""
        key = (h, tuple(sorted((k, tuple(sorted(v.items()))) for k, v in nl.items()
                               if k != 'sensor_lag')))
        if key != self._pre_key or self._pre is None:
            self._pre_key, self._pre, self._memo = key, self._build(h, nl), {}
        return self._pre

    def _channel(self, ch: str, sl: slice, nl: Mapping[str, Mapping[str, float]]
                 ) -> tuple[tuple[Any, ...], FloatArray]:
        """Key and rows of one channel (lagged for a housing sensor with ``sensor_lag``)."""
        assert self._pre is not None  # built by _pre_lag, which its callers call first
        a, off = self._pre
        if 'sensor_lag' not in self.effects or ch == 'deviation':
            return (ch,), a[sl]
        taus, gain = lag_of(nl['sensor_lag'], ch)
        share = air_share_of(nl['sensor_lag'])
        key = (ch, taus, gain, share)
        last = self._memo.get(('rows', ch))
        if last is None or last[0] != key:
            last = (key, _lagged(self.rows, sl, a[sl], off[sl], taus, gain, share))
            self._memo[('rows', ch)] = last
        return key, last[1]

    def columns(self, h: float, nl: Mapping[str, Mapping[str, float]]
                ) -> tuple[FloatArray, FloatArray]:
        """
        Design (rows, K) at forced convection h and nonlinear parameters nl.

        Returns the columns of the fitted amplitudes and the rows of the
        measured ambient course (coefficient 1, not fitted).
        """
        a, _ = self._pre_lag(h, nl)
        if 'sensor_lag' in self.effects:
            a = a.copy()
            for ch, sl in self.rows.slices.items():
                a[sl] = self._channel(ch, sl, nl)[1]
        return a[:, :-1], a[:, -1]

    def normal(self, h: float, nl: Mapping[str, Mapping[str, float]]) -> 'Normal':
        """Build the normal equations at (h, nl), summed over the channels (each cached)."""
        self._pre_lag(h, nl)
        g = b = 0.0
        c = self.const
        for ch, sl in self.rows.slices.items():
            key, rows = self._channel(ch, sl, nl)
            last = self._memo.get(('normal', ch))
            if last is None or last[0] != key:
                wa = rows[:, :-1] * self.w[sl, None]
                wy = (self.y[sl] - rows[:, -1]) * self.w[sl]
                last = (key, (wa.T @ wa, wa.T @ wy, float(wy @ wy)))
                self._memo[('normal', ch)] = last
            part = last[1]
            g, b, c = g + part[0], b + part[1], c + part[2]
        return Normal(np.asarray(g), np.asarray(b), c)

    def _build(self, h: float, nl: Mapping[str, Mapping[str, float]]
               ) -> tuple[FloatArray, FloatArray]:
        """Design before the sensor lag, with the ambient column last, and its offsets."""
        r, rs, which = self.resp, self.rows, self.which
        zeros = np.zeros((rs.n_rows, 1))
        cols: list[FloatArray] = [r.component('sources', h, which)]
        offsets: list[FloatArray] = [np.zeros((rs.n_rows, 3))]
        if 'friction_temperature' in self.effects and self.fric_hist is not None:
            fr = nl['friction_temperature']
            if 'tau_s' in fr:
                cols[0] = cols[0] - fr['coeff_per_k'] * self._fric_lagged(h, fr['tau_s'])
            else:
                for power, a in enumerate(self._fric_poly(fr.get('decay_per_k', 0.0)), 1):
                    if a != 0.0:
                        cols[0] = cols[0] - fr['coeff_per_k'] * a * self._fric(h, power)
        for name in LINEAR_ORDER:
            if name not in self.effects:
                continue
            form = self.forms[name]
            tau = nl.get(name, {}).get('tau_s', math.nan)
            if name == 'ambient_drift' and form == 'running':
                cols.append(r.tau_component('running', h, tau, which))
                offsets.append(r.running_offset(tau, which)[:, None])
            elif name == 'ambient_drift' and form == 'course':
                cols.append(r.component('course', h, which))
                offsets.append(r.course_offset(which))
            elif name == 'ambient_drift':
                cols.append(r.component('ramp', h, which))
                offsets.append(r.ramp_offset(which)[:, None])
                if form == 'smooth':
                    cols.append(r.tau_component('saturating', h, tau, which))
                    offsets.append(r.saturating_offset(tau, which)[:, None])
            elif name == 'motor_heat':
                # one column per linear amplitude (LINEAR), each with its time constant
                p = nl.get(name, {})
                run, idle = ('motor', tau), ('powered', p.get('idle_tau_s', tau))
                for kind, tau_k in {'warm_up': (run,), 'idle': (run, idle),
                                    'idle_lagged': (run, idle),
                                    'two_lag': (run, ('motor', p.get('tau2_s', tau)), idle),
                                    'driven': (('motor_driven', tau),),
                                    'coupled': (('motor_coupled', tau),),
                                    'node': (('gap_now', None), ('motor_coupled', tau),
                                             ('motor_now', None), ('motor_driven', tau))}[form]:
                    cols.append(r.component(kind, h, which) if tau_k is None
                                else r.tau_component(kind, h, tau_k, which))
                    offsets.append(zeros)
            else:
                cols += self._structure(form, tau)
                offsets += [zeros] * (len(cols) - len(offsets))
        if 'unexplained_source' in self.effects:
            on = nl.get('unexplained_source', {}).get('on_s', 0.0)
            b = r.source(source_grid_m(r.machine), h, on, which)
            cols.append(b)
            offsets.append(np.zeros(b.shape))
        cols.append(r.component('ambient', h, which))
        offsets.append(r.ambient_offset(which)[:, None])
        return np.hstack(cols), np.hstack(offsets)

    def _structure(self, form: str, tau_s: float) -> list[FloatArray]:
        """
        Deviation columns of ``structure_growth``.

        x times the warm-up, or per structure sensor x, 1 and x^2 times its
        lagged rise (zero where not measured).
        """
        rs, r = self.rows, self.resp
        drives = []
        if 'deviation' in rs.slices:
            t = rs.times('deviation')
            if form == 'driven':
                meas = r.obs.measured
                drives = [meas.lagged_at(c, tau_s, t) if meas is not None and c in meas.drivers
                          else np.zeros(t.size) for c in STRUCTURE_SENSORS]
            else:
                drives = [Activity(r.obs.trajectory, tau_s).value(t)]
        n = len(STRUCTURE_SENSORS) if form == 'driven' else 1
        x = rs.dev_x
        # per sensor: x, 1 and x^2 times its lagged rise (STRUCTURE_TERMS); warm-up: x a(t)
        shapes = (x, np.ones_like(x), x * x) if form == 'driven' else (x,)
        cols = []
        for k in range(n):
            for shape in shapes:
                col = np.zeros((rs.n_rows, 1))
                if drives:
                    col[rs.slices['deviation'], 0] = drives[k] * shape
                cols.append(col)
        return cols

    def _fric_poly(self, decay_per_k: float) -> FloatArray:
        """
        Coefficients ``a`` of the friction shape as ``sum_k a_k dT^k`` (k = 1..4).

        Fitted by least squares at the lubricant rises of the linearisation
        (the only rises the design evaluates it at), so that the feedback of
        any decay is a sum of four cached responses.
        """
        if decay_per_k <= 0.0:
            return np.array([1.0])
        r = np.concatenate(([0.0], np.asarray(self.fric_hist).ravel()))
        basis = r[:, None] ** np.arange(1, FRICTION_DEGREE + 1)[None, :]
        # float64 already (numpy's stubs say floating): asarray returns the same array
        return np.asarray(np.linalg.lstsq(basis, friction_shape(decay_per_k, r), rcond=None)[0],
                          dtype=np.float64)

    def _fric_lagged(self, h: float, tau_s: float) -> FloatArray:
        """Response to the sources' heat times their lagged rise (``lagged``), (rows, 3)."""
        r = self.resp
        nodes = FRICTION_TAU_NODES
        j, lag = lagrange(np.log(nodes), math.log(tau_s))

        def build(hh: float) -> FloatArray:
            hist = np.asarray(self.fric_hist)
            lagged = np.concatenate([lowpass(r.edges[1:], hist, tau) for tau in nodes], axis=1)
            return r.rows_from_field(r.march(hh, lambda s: np.tile(
                r.heat[:, s].T, (1, nodes.size)) * lagged[s][None, :]), self.which)

        return r.interpolated(('fric_lag', self._fric_key, self.which), h, build,
                              lambda node: np.asarray(
                                  sum(w * node[:, 3 * (j + i):3 * (j + i + 1)]
                                      for i, w in enumerate(lag)), dtype=np.float64))

    def _fric(self, h: float, power: int) -> FloatArray:
        """Response to the sources' heat times their rise to ``power`` (friction), (rows, 3)."""
        r = self.resp
        hist = np.asarray(self.fric_hist) ** power

        def build(hh: float) -> FloatArray:
            return r.rows_from_field(r.march(hh, lambda s: r.heat[:, s].T * hist[s][None, :]),
                                     self.which)

        return r.interpolated(('fric', self._fric_key, power, self.which), h, build)


def _lagged(rs: RowSet, sl: slice, a: FloatArray, off: FloatArray, taus_s: Sequence[float],
            gain: float, air_share: float = 0.0) -> FloatArray:
    """
    Rows of a housing sensor (``sensor_lag``) from the shaft's rows of one channel.

    Value rows: ``off + gain * lowpass(a - off) + air_share * (lowpass(off) -
    off)`` (a cascade for several time constants; ``off`` is the air's part)
    from a cold start (rise 0 at t = 0), held between samples (one per
    second) or linear between the bin means of a binned set. Slope rows: the
    last stage's slope ``(u - y) / tau`` at the bin's mean time. Only the
    columns the rows depend on are lagged: the air's where ``air_share`` is
    not 0 and ``off`` not 0.
    """
    slope_of = rs.slope_of[sl]
    val = slope_of < 0
    every = bool(val.all())
    av, ov = (a, off) if every else (a[val], off[val])
    k_cols = a.shape[1]
    air = np.flatnonzero(np.any(ov != 0.0, axis=0)) if air_share != 0.0 else np.zeros(0, int)
    u = np.hstack((av - ov, ov[:, air])) if air.size else av - ov
    hold = 'zero' if rs.agg is None else 'linear'
    tt = np.concatenate(([0.0], rs.times_s[sl] if every else rs.times_s[sl][val]))
    inp = np.concatenate((np.zeros((1, u.shape[1])), u))
    if len(taus_s) > 1:  # the last stage's input, for its slope
        inp = lowpass_chain(tt, inp, taus_s[:-1], hold)
        hold = 'linear'
    y = lowpass(tt, inp, taus_s[-1], hold)[1:]
    rows = ov + gain * y[:, :k_cols]
    if air.size:
        rows[:, air] += air_share * (y[:, k_cols:] - ov[:, air])
    if every:
        return rows
    out = np.empty_like(a)
    out[val] = rows
    pos = np.full(slope_of.size, -1)
    pos[val] = np.arange(int(val.sum()))
    k = pos[slope_of[~val] - sl.start]
    slope = (inp[1:][k] - y[k]) / taus_s[-1]
    o = off[~val]
    srows = o + gain * slope[:, :k_cols]
    if air.size:
        srows[:, air] += air_share * (slope[:, k_cols:] - o[:, air])
    out[~val] = srows
    return out


def _linear_names(effects: Sequence[str], forms: Mapping[str, str], n_basis: int
                  ) -> list[tuple[str, str]]:
    """(effect or 'boundary', parameter) of each linear parameter, in design order."""
    out = [('boundary', k) for k in BOUNDARY_KEYS[:3]]
    for name in LINEAR_ORDER:
        if name in effects:
            out += [(name, p) for p in LINEAR[(name, forms[name])]]
    if 'unexplained_source' in effects:
        out += [('unexplained_source', f'q_{i:02d}') for i in range(n_basis)]
    return out


def _linear_bounds(effects: Sequence[str], forms: Mapping[str, str], n_basis: int,
                   box: Box) -> tuple[FloatArray, FloatArray]:
    lo = [b[0] for b in box[:3]]
    hi = [b[1] for b in box[:3]]
    for name in LINEAR_ORDER:
        if name in effects:
            form = REGISTRY[name].form(forms[name])
            for p in LINEAR[(name, forms[name])]:
                b = form.bounds[form.params.index(p)]
                lo.append(b[0])
                hi.append(b[1])
    if 'unexplained_source' in effects:
        lo += [-np.inf] * n_basis
        hi += [np.inf] * n_basis
    return np.array(lo), np.array(hi)


@dataclass
class Normal:
    """Normal equations of one data set: G = A'WA, b = A'W(y - f), c = (y - f)'W(y - f)."""

    g: FloatArray
    b: FloatArray
    c: float

    def value(self, theta: FloatArray) -> float:
        """Weighted sum of squares at theta."""
        return float(theta @ self.g @ theta - 2.0 * self.b @ theta + self.c)


def solve(normals: Sequence[Normal], lo: FloatArray, hi: FloatArray,
          reg: FloatArray | None = None) -> FloatArray:
    """Bounded least squares from summed normal equations (plus a penalty ``reg``)."""
    g = sum(n.g for n in normals)
    b = sum(n.b for n in normals)
    if not isinstance(g, np.ndarray) or not isinstance(b, np.ndarray):
        raise CalibrationError('no normal equations to solve (no data set)')
    if reg is not None:
        g = g + reg
    scale = np.sqrt(np.maximum(np.diag(g), 1e-300))
    gs = g / np.outer(scale, scale) + 1e-12 * np.eye(g.shape[0])
    chol = np.linalg.cholesky(gs)  # gs = L L'
    z = np.linalg.solve(chol, b / scale)
    res = optimize.lsq_linear(chol.T, z, bounds=(lo * scale, hi * scale), method='bvls')
    return res.x / scale


def _regulariser(effects: Sequence[str], n_lin: int, n_basis: int,
                 normals: Sequence[Normal]) -> FloatArray | None:
    if 'unexplained_source' not in effects:
        return None
    k0 = n_lin - n_basis
    d2 = np.diff(np.eye(n_basis), 2, axis=0)
    g = sum(n.g for n in normals)
    level = float(np.mean(np.diag(g)[k0:]))
    reg = np.zeros((n_lin, n_lin))
    reg[k0:, k0:] = SOURCE_SMOOTHING * level * (d2.T @ d2 + 1e-3 * np.eye(n_basis))
    return reg


# ----------------------------------------------------------------- fitting

def _nonlinear(effects: Sequence[str], forms: Mapping[str, str]
               ) -> list[tuple[str, str, bool, tuple[float, float]]]:
    """(effect, parameter, log scale, bounds) of each nonlinear parameter, in packed order."""
    out = []
    for name in effects:
        form = REGISTRY[name].form(forms[name])
        for key, log in NONLINEAR.get((name, forms[name]), ()):
            out.append((name, key, log, form.bounds[form.params.index(key)]))
    return out


def _pack(effects: Sequence[str], forms: Mapping[str, str], h: float,
          nl: Mapping[str, Mapping[str, float]], box: Box
          ) -> tuple[FloatArray, list[tuple[float, float]]]:
    lo, hi = box[3]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    vec, bounds = [(min(max(h, lo), hi) - mid) / half], [(-1.0, 1.0)]
    for name, key, log, (b_lo, b_hi) in _nonlinear(effects, forms):
        v = min(max(nl[name][key], b_lo), b_hi)
        if log:
            vec.append(math.log(v))
            bounds.append((math.log(b_lo), math.log(b_hi)))
        else:
            vec.append(v)
            bounds.append((b_lo, b_hi))
    return np.array(vec), bounds


def _unpack(effects: Sequence[str], forms: Mapping[str, str], vec: FloatArray, box: Box
            ) -> tuple[float, dict[str, dict[str, float]]]:
    lo, hi = box[3]
    h = 0.5 * (lo + hi) + 0.5 * (hi - lo) * float(vec[0])
    nl: dict[str, dict[str, float]] = {}
    for i, (name, key, log, _) in enumerate(_nonlinear(effects, forms), start=1):
        nl.setdefault(name, {})[key] = float(math.exp(vec[i]) if log else vec[i])
    return h, nl


def _defaults(effects: Sequence[str], forms: Mapping[str, str]) -> dict[str, dict[str, float]]:
    out = {}
    for name in effects:
        form = REGISTRY[name].form(forms[name])
        out[name] = dict(zip(form.params, form.default))
    return out


class _Windows:
    """
    Where a fit's search looks for x4 and a source's switch-on time.

    Every x4 node and switch-on node the search visits is marched, so from a
    start x4 is searched within a factor ``H_WINDOW`` of it and the switch-on
    time within ``ON_WINDOW_S`` of where the scan leaves it. A result on an
    edge of a window that is not the box's moves the window there (x4's a
    little wider each move: a walk, not a jump to the whole box).
    """

    def __init__(self, box_h: tuple[float, float], h0: float, from_start: bool,
                 on_index: Sequence[int]) -> None:
        self.box_h = box_h
        lo, hi = box_h
        self.h = (max(lo, h0 / H_WINDOW), min(hi, h0 * H_WINDOW)) if from_start else box_h
        self.on_index = tuple(on_index)  #: packed index of the switch-on time, if any
        self.on: tuple[float, float] | None = None
        self.box_on: tuple[float, float] = (0.0, 0.0)
        self.moves = 0

    def narrow(self, vec0: FloatArray, bounds: list[tuple[float, float]]
               ) -> tuple[FloatArray, list[tuple[float, float]]]:
        """Start and bounds of the search with the switch-on time in its window."""
        vec0, bounds = vec0.copy(), list(bounds)
        for k in self.on_index:
            self.box_on = bounds[k]
            if self.on is None:
                self.on = (max(bounds[k][0], vec0[k] - ON_WINDOW_S),
                           min(bounds[k][1], vec0[k] + ON_WINDOW_S))
            bounds[k] = self.on
            vec0[k] = min(max(vec0[k], self.on[0]), self.on[1])
        return vec0, bounds

    def moved(self, h: float, vec: FloatArray) -> bool:
        """Move the windows that ``h`` and ``vec`` end on an inner edge of; True if any."""
        out = False
        for k in self.on_index:
            assert self.on is not None  # set by narrow
            v = float(vec[k])
            if _on_inner_edge(v, self.on, self.box_on):
                self.on = (max(self.box_on[0], v - ON_WINDOW_S),
                           min(self.box_on[1], v + ON_WINDOW_S))
                out = True
        if _on_inner_edge(h, self.h, self.box_h):
            factor = H_WINDOW ** (self.moves + 2)
            self.h = (max(self.box_h[0], h / factor), min(self.box_h[1], h * factor))
            out = True
        self.moves += out
        return out


def _on_inner_edge(v: float, window: tuple[float, float], box: tuple[float, float]) -> bool:
    """Whether v ends on an edge of ``window`` that is not the ``box``'s (0.1 % of it)."""
    span = 1e-3 * (window[1] - window[0])
    return (window[0] > box[0] and v <= window[0] + span
            or window[1] < box[1] and v >= window[1] - span)


class Fitter:
    """Fits x1..x4 and a set of effects to several data sets (see module notes)."""

    def __init__(self, responses: Sequence[Responses], effects: Sequence[str] = (),
                 which: str = 'fit', forms: Mapping[str, str] | None = None,
                 box: Box | None = None) -> None:
        self.effects = tuple(effects)
        self.forms = {**default_forms(self.effects), **{k: v for k, v in (forms or {}).items()
                                                        if k in self.effects}}
        self.box = calibration_box(responses[0].machine) if box is None else tuple(box)
        self._search = self.box  #: the box the search is in (x4 narrowed, see run)
        self.designs = [Design(r, self.effects, which, self.forms) for r in responses]
        self.n_basis = len(source_grid_m(responses[0].machine)) \
            if 'unexplained_source' in effects else 0

    def normals(self, h: float, nl: Mapping[str, Mapping[str, float]]) -> list[Normal]:
        """Build the normal equations of every data set at (h, nl)."""
        return [d.normal(h, nl) for d in self.designs]

    def linear(self, normals: Sequence[Normal], subset: Sequence[int] | None = None
               ) -> FloatArray:
        """Linear parameters fitted on the data sets ``subset`` (default all)."""
        use = [normals[i] for i in (range(len(normals)) if subset is None else subset)]
        if not use:
            raise CalibrationError('no data set to fit')
        n_lin = use[0].g.shape[0]
        lo, hi = _linear_bounds(self.effects, self.forms, self.n_basis, self.box)
        return solve(use, lo, hi, _regulariser(self.effects, n_lin, self.n_basis, use))

    def cost(self, vec: FloatArray) -> float:
        """Objective after the linear solve, at packed nonlinear parameters."""
        h, nl = _unpack(self.effects, self.forms, vec, self._search)
        normals = self.normals(h, nl)
        theta = self.linear(normals)
        return sum(n.value(theta) for n in normals)

    def _friction_history(self, fit: Fit) -> None:
        for d in self.designs:
            r = d.resp
            q = [fit.boundary[k] for k in BOUNDARY_KEYS[:3]]
            fr = fit.effects.get('friction_temperature', {'coeff_per_k': 0.0})
            hist = _friction_scale_history(r, fit.boundary['h_forced_w_per_m2_k'], q, fr)
            d.set_friction(hist)

    def run(self, start: Fit | None = None, maxfev: int | None = None, rounds: int = 2,
            scan: bool = True) -> Fit:
        """
        Fit; ``start`` gives x4 and effect values to start from.

        The search (L-BFGS-B on forward differences, inside the box) gets
        about ``maxfev`` evaluations (default 120, and 60 more for each packed
        nonlinear parameter beyond x4 and one; the budget is looked at after
        each iteration, so the last one can go past it); without
        ``maxfev``, a search that ends on its budget starts again from where
        it is (``RESTARTS`` times at most, while a search lowers the objective
        by ``RESTART_GAIN``).

        With ``friction_temperature`` the feedback is linearised about the
        lubricant rise of the previous round (the first from ``start``);
        ``rounds=0`` keeps the designs' current rise (a cross-validation
        fold of a fit that made it).
        """
        nl0 = _defaults(self.effects, self.forms)
        h0 = 67.0 if start is None else start.boundary['h_forced_w_per_m2_k']
        if start is not None:
            for k, v in start.effects.items():
                if k in nl0:
                    nl0[k].update({p: v[p] for p in nl0[k] if p in v})
        fric = 'friction_temperature' in self.effects
        if fric and start is not None and 'friction_temperature' in start.effects:
            rounds = min(rounds, 1)  # start made its rise: one round re-linearises about it
        fit = start
        windows = _Windows(self.box[3], h0, start is not None,
                           [k for k, p in enumerate(_nonlinear(self.effects, self.forms), start=1)
                            if p[:2] == ('unexplained_source', 'on_s')])
        for i in range(max(rounds, 1) if fric else 1):
            if fric and rounds > 0:
                self._friction_history(fit or self._bare(h0))
            passes = restarts = 0
            while True:
                self._search = self.box[:3] + (windows.h,)
                vec0, bounds = _pack(self.effects, self.forms, h0, nl0, self._search)
                if scan and i == 0 and not passes:
                    vec0 = self._scan(vec0, bounds)
                vec0, bounds = windows.narrow(vec0, bounds)
                budget = maxfev or 120 + 60 * max(0, vec0.size - 2)
                # the switch-on time searched in units of ON_NODES' spacing (its difference
                # step 3 ms, not 10 us), the other parameters as packed
                unit = np.ones(vec0.size)
                unit[list(windows.on_index)] = ON_STEP_S
                res = optimize.minimize(lambda z: self.cost(z * unit), vec0 / unit,
                                        method='L-BFGS-B', bounds=[
                                            (lo / u, hi / u) for (lo, hi), u in zip(bounds, unit)],
                                        options={'maxfun': budget, 'eps': SEARCH_EPS,
                                                 'ftol': SEARCH_FTOL, 'gtol': SEARCH_GTOL})
                # a search is not trusted to end below where it started
                f0 = self.cost(vec0)
                best, f_best = (vec0, f0) if f0 < res.fun else (res.x * unit, float(res.fun))
                fit = self.result(best)
                h0 = fit.boundary['h_forced_w_per_m2_k']
                nl0 = {k: {p: v[p] for p in nl0[k]} for k, v in fit.effects.items()
                       if k in nl0}
                passes += 1
                if windows.moved(h0, best):
                    continue  # the other parameters go on from where they are
                if (maxfev is None and res.nfev >= budget and restarts < RESTARTS
                        and f_best < f0 * (1.0 - RESTART_GAIN)):
                    # a full fit that ran out of evaluations still going down: go on from
                    # there with a fresh curvature memory
                    restarts += 1
                    continue
                break
        self._search = self.box
        assert fit is not None  # the search ran at least once
        return fit

    def _bare(self, h: float) -> Fit:
        return Fit({**dict(zip(BOUNDARY_KEYS[:3], (1788.6, 1027.3, 605.7))),
                    'h_forced_w_per_m2_k': h}, {'friction_temperature': {'coeff_per_k': 0.0}})

    def _scan(self, vec0: FloatArray, bounds: list[tuple[float, float]]) -> FloatArray:
        """
        Coarse scan of each nonlinear effect parameter in turn (avoids local minima).

        A source's switch-on time is scanned at nodes of ``ON_NODES``, where
        its rows are one march, not two.
        """
        best, best_cost = vec0, self.cost(vec0)
        params = _nonlinear(self.effects, self.forms)
        for k in range(1, vec0.size):
            lo, hi = bounds[k]
            values = np.linspace(lo, hi, 6)[1:-1]
            if params[k - 1][:2] == ('unexplained_source', 'on_s'):
                values = ON_NODES[np.abs(ON_NODES[:, None] - values[None, :]).argmin(axis=0)]
            for v in values:
                cand = best.copy()
                cand[k] = v
                c = self.cost(cand)
                if c < best_cost:
                    best, best_cost = cand, c
        return best

    def result(self, vec: FloatArray) -> Fit:
        """Fit object at packed nonlinear parameters."""
        h, nl = _unpack(self.effects, self.forms, vec, self._search)
        normals = self.normals(h, nl)
        theta = self.linear(normals)
        return self._assemble(h, nl, theta, normals)

    def _assemble(self, h: float, nl: Mapping[str, Mapping[str, float]], theta: FloatArray,
                  normals: Sequence[Normal]) -> Fit:
        boundary = dict(zip(BOUNDARY_KEYS[:3], map(float, theta[:3])))
        boundary['h_forced_w_per_m2_k'] = h
        effects: dict[str, dict[str, float]] = {k: dict(v) for k, v in nl.items()}
        names = _linear_names(self.effects, self.forms, self.n_basis)
        for (name, key), value in zip(names[3:], theta[3:]):
            if name != 'unexplained_source':
                effects.setdefault(name, {})[key] = float(value)
        if 'unexplained_source' in self.effects:
            knots = np.array(source_grid_m(self.designs[0].resp.machine))
            effects['unexplained_source'] = {**source_params(knots, theta[-self.n_basis:]),
                                             **nl.get('unexplained_source', {})}
        if self.forms.get('ambient_drift') == 'course':
            effects['ambient_drift'] = self._held_course(effects['ambient_drift'])
        for name in self.effects:  # order each effect's parameters as its form lists them
            form = REGISTRY[name].form(self.forms[name])
            if name != 'unexplained_source':
                effects[name] = {p: effects[name][p] for p in form.params}
        per = tuple(n.value(theta) for n in normals)
        return Fit(boundary, {k: effects[k] for k in self.effects if k in effects},
                   float(sum(per)), per, self.box)

    def _held_course(self, values: Mapping[str, float]) -> dict[str, float]:
        """
        Give the ``course`` knots past the data the value of the last knot the data reach.

        A knot whose hat starts after the longest data set ends moves no row
        (its column is zero): the drift is held there, as after the last knot.
        """
        t_end = max(float(d.resp.edges[-1]) for d in self.designs)
        covered = course_covered(t_end)
        out = dict(values)
        for key in COURSE_TERMS[covered:]:
            out[key] = values[COURSE_TERMS[covered - 1]]
        return out

    def subset(self, keep: Sequence[int]) -> Fitter:
        """Return the same fitter on some of its data sets (designs and caches shared)."""
        out = copy.copy(self)
        out.designs = [self.designs[i] for i in keep]
        return out

    def cross_validate(self, fit: Fit) -> FloatArray:
        """
        Held-out objective of each data set, the linear parameters refitted on the others.

        x1..x3 and the effects' amplitudes (the bulk of the parameters, and
        all of the unexplained source's) are refitted without the held-out
        set; x4 and the nonlinear parameters stay at ``fit``'s, which all
        sets determine together (refitting them too costs a full fit per
        fold). With one data set
        nothing can be held out: its objective under ``fit`` itself
        (in-sample) is returned.
        """
        if len(self.designs) < 2:
            return np.array(fit.per_dataset)
        normals = self.normals(fit.boundary['h_forced_w_per_m2_k'], _nl_of(fit))
        out = []
        for k in range(len(self.designs)):
            others = [i for i in range(len(self.designs)) if i != k]
            out.append(normals[k].value(self.linear(normals, others)))
        return np.array(out)

    def standard_errors(self, fit: Fit) -> dict[str, dict[str, float]]:
        """
        Return the standard error of every fitted parameter (sandwich covariance).

        The fit is a weighted least-squares estimator (each channel's mean
        squared error over its variance, averaged; every 5th nut sample), not
        the maximum-likelihood one, so its covariance is ``A^-1 B A^-1`` with
        ``A = J' W J`` (plus the unexplained source's smoothing) and
        ``B = J' W S W J``: ``J`` the derivatives of the fitted rows in the
        linear parameters (exact) and in x4 and the nonlinear ones (central
        differences), ``W`` the fit's row weights and ``S`` the variance of
        each row's measured value (white noise of the channel's variance over
        the samples behind a bin mean or slope). It is scaled by the reduced
        chi-square where that exceeds 1 (misfit beyond the noise widens the
        intervals). Parameters at a bound keep the interval of the
        unconstrained problem. Returns ``{'boundary': {...}, effect: {...}}``.
        With ``friction_temperature`` the designs keep the feedback
        linearised at ``fit``.
        """
        if 'friction_temperature' in self.effects:
            self._friction_history(fit)  # the feedback linearised at this fit
        h = fit.boundary['h_forced_w_per_m2_k']
        nl = _nl_of(fit)
        theta = linear_vector(fit)
        names = _linear_names(self.effects, self.forms, self.n_basis)
        steps = [('boundary', 'h_forced_w_per_m2_k', max(0.5, 0.01 * h))]
        steps += [(name, key, 0.01 * abs(nl[name][key]) if log else 1e-3 * (b_hi - b_lo))
                  for name, key, log, (b_lo, b_hi) in _nonlinear(self.effects, self.forms)]

        def rows_at(d: Design, hh: float, nn: Mapping[str, Mapping[str, float]]) -> FloatArray:
            a, fixed = d.columns(hh, nn)
            return a @ theta + fixed

        hess: FloatArray | float = 0.0
        meat: FloatArray | float = 0.0
        chi2, samples = 0.0, 0
        for d in self.designs:
            rs = d.rows
            var = np.empty(rs.n_rows)  # variance of each row's measured value
            for ch, sl in rs.slices.items():
                sigma2 = d.resp.obs.sigma[ch] ** 2
                # a bin mean or slope averages samples; a kept nut or sweep row is one
                behind = rs.weight[sl] if ch in SENSORS and ch != 'nut' else 1.0
                var[sl] = sigma2 / behind
                samples += rs.samples[ch]
                chi2 += rs.scatter[ch] / sigma2
            a, fixed = d.columns(h, nl)
            cols = [a]
            for name, key, step in steps:
                up = {k: dict(v) for k, v in nl.items()}
                dn = {k: dict(v) for k, v in nl.items()}
                if name == 'boundary':
                    cols.append(((rows_at(d, h + step, nl) - rows_at(d, h - step, nl))
                                 / (2.0 * step))[:, None])
                    continue
                up[name][key] += step
                dn[name][key] -= step
                cols.append(((rows_at(d, h, up) - rows_at(d, h, dn)) / (2.0 * step))[:, None])
            jac = np.hstack(cols)
            wj = jac * (d.w ** 2)[:, None]
            hess = hess + jac.T @ wj
            meat = meat + wj.T @ (wj * var[:, None])
            res = a @ theta + fixed - d.y
            for ch, sl in rs.slices.items():
                weight = rs.weight[sl] if ch in SENSORS and ch != 'nut' else 1.0
                chi2 += float(np.sum(weight * res[sl] ** 2)) / d.resp.obs.sigma[ch] ** 2
        assert isinstance(hess, np.ndarray)  # a Fitter has a data set (responses[0])
        n_par = hess.shape[0]
        if self.n_basis:
            normals = self.normals(h, nl)
            reg = _regulariser(self.effects, len(names), self.n_basis, normals)
            assert reg is not None  # n_basis > 0: the unexplained source is fitted
            hess[:len(names), :len(names)] += reg
        scale = max(1.0, chi2 / max(samples - n_par, 1))
        inv = np.linalg.pinv(hess)
        cov = inv @ meat @ inv * scale
        err = np.sqrt(np.maximum(np.diag(cov), 0.0))
        out: dict[str, dict[str, float]] = {}
        for (name, key), e in zip(names + [(n, k) for n, k, _ in steps], err):
            out.setdefault(name, {})[key] = float(e)
        if self.forms.get('ambient_drift') == 'course':  # a held knot is as sure as its own
            out['ambient_drift'] = self._held_course(out['ambient_drift'])
        self.covariance = (names + [(n, k) for n, k, _ in steps], cov)
        return out


def _nl_of(result: Fit) -> dict[str, dict[str, float]]:
    """Nonlinear parameters of a fit, by effect."""
    out: dict[str, dict[str, float]] = {}
    for name, params in result.effects.items():
        keys = NONLINEAR.get((name, form_name(name, params)), ())
        if keys:
            out[name] = {k: params[k] for k, _ in keys}
    return out


def _friction_scale_history(r: Responses, h: float, q: Sequence[float],
                            friction: Mapping[str, float]) -> FloatArray:
    """Rise of each source's lubricant per step (before a lag), (steps, 3), for the feedback."""
    law = FrictionScale(r.machine, r.model.faces_m, friction)  # the live model's law
    qv = np.asarray(q, dtype=float)
    rises = []

    def heat(s: int, rise: FloatArray | None) -> FloatArray:
        base = (r.heat[:, s].T * qv[None, :]).sum(axis=1, keepdims=True)
        if rise is None:
            return base
        rr = law.rise_k(rise[:, 0], r.heat[2, s])
        rises.append(rr)  # before the lag: the design lags it at each node
        f = law.of_rise(rr, float(r.edges[s + 1] - r.edges[s]))
        return (r.heat[:, s].T * (qv * f)[None, :]).sum(axis=1, keepdims=True)

    # the lubricant's rise above the cold start, the measured ambient's part with it
    amb = None if r.ambient_rise is None else r.ambient_rise[:, None]
    r.march(h, lambda s: heat(s, None), ambient=amb, scale=heat)  # scale replaces heat
    return np.array(rises)


def fit(responses: Sequence[Responses], effects: Sequence[str] = (),
        start: Fit | None = None, forms: Mapping[str, str] | None = None,
        box: Box | None = None) -> Fit:
    """Direct least-squares fit of x1..x4 and the effects (see :class:`Fitter`)."""
    return Fitter(responses, effects, forms=forms, box=box).run(start)


def predict_rows(resp: Responses, result: Fit, which: str = 'full') -> FloatArray:
    """Model rows (sensor rise and deviation) of a fit on one data set, every sample."""
    fitter = Fitter([resp], tuple(result.effects), which, forms=result.forms, box=result.box)
    d = fitter.designs[0]
    if 'friction_temperature' in result.effects:
        fitter._friction_history(result)  # noqa: SLF001
    a, fixed = d.columns(result.boundary['h_forced_w_per_m2_k'], _nl_of(result))
    return a @ linear_vector(result) + fixed


def linear_vector(result: Fit) -> FloatArray:
    """Linear parameters of a fit in design order (x1..x3, amplitudes, source)."""
    theta = [result.boundary[k] for k in BOUNDARY_KEYS[:3]]
    forms = result.forms
    for name in LINEAR_ORDER:
        if name in result.effects:
            theta += [result.effects[name][p] for p in LINEAR[(name, forms[name])]]
    if 'unexplained_source' in result.effects:
        p = result.effects['unexplained_source']
        theta += [p[k] for k in sorted(p) if k.startswith('q_')]
    return np.array(theta)


def rmse(resp: Responses, rows: FloatArray) -> dict[str, float]:
    """RMSE of model rows against the measurements, per channel (um or degC)."""
    y = resp.full.values
    out = {}
    for ch in resp.obs.channels:
        sl = resp.full.slices[ch]
        out[ch] = float(np.sqrt(np.mean((rows[sl] - y[sl]) ** 2)))
    return out


# ----------------------------------------------------------------- RSM (Section 3.2)

@dataclass(frozen=True)
class RsmResult:
    """Outcome of the sequential response-surface calibration."""

    optimum: Fit                        #: x1..x4 at the surface's minimum
    r2: tuple[float, ...]               #: R^2 of the surface of each iteration
    boxes: tuple[tuple[tuple[float, float], ...], ...]  #: design region per iteration
    surface_value: float                #: the surface's value at the optimum
    evaluations: int                    #: model runs of the designs


def ccd_points(k: int = 4) -> FloatArray:
    """Face-centred central composite design in coded units [-1, 1]^k."""
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=k)))
    axial = np.vstack([np.eye(k), -np.eye(k)])
    return np.vstack([corners, axial, np.zeros((1, k))])


def quadratic_terms(z: FloatArray) -> FloatArray:
    """Regressors of Eq 34: 1, x_i, x_i^2, x_i x_j (i < j)."""
    k = z.shape[1]
    cols = [np.ones(z.shape[0])] + [z[:, i] for i in range(k)] + [z[:, i] ** 2 for i in
                                                                  range(k)]
    cols += [z[:, i] * z[:, j] for i in range(k) for j in range(i + 1, k)]
    return np.column_stack(cols)


def objective_at(normals_at: dict[float, list[Normal]], fitter: Fitter,
                 x: Sequence[float]) -> float:
    """Weighted Eq 36 at x1..x4 (the model run by superposition)."""
    h = float(x[3])
    if h not in normals_at:
        normals_at[h] = fitter.normals(h, {})
    theta = np.asarray(x[:3], dtype=float)
    return sum(n.value(theta) for n in normals_at[h])


def rsm_calibrate(responses: Sequence[Responses], iterations: int = 20,
                  shrink: float = 0.5) -> RsmResult:
    """Sequential RSM over Eq 35 (see module notes)."""
    fitter = Fitter(responses, ())
    region = fitter.box
    box = [list(b) for b in region]
    cache: dict[float, list[Normal]] = {}
    r2s, boxes = [], []
    evaluations = 0
    x_best = None
    surf_val = math.nan
    for _ in range(iterations):
        lo, hi = np.array([b[0] for b in box]), np.array([b[1] for b in box])
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        z = ccd_points()
        xs = centre + z * half
        ys = np.array([objective_at(cache, fitter, x) for x in xs])
        evaluations += len(xs)
        terms = quadratic_terms(z)
        beta, *_ = np.linalg.lstsq(terms, ys, rcond=None)
        pred = terms @ beta
        r2s.append(float(1.0 - np.sum((ys - pred) ** 2) / np.sum((ys - ys.mean()) ** 2)))
        boxes.append(tuple((float(a), float(b)) for a, b in zip(lo, hi)))

        def surface(zz: FloatArray) -> float:
            return float((quadratic_terms(zz[None, :]) @ beta)[0])

        starts = [np.zeros(4), z[int(np.argmin(ys))]]
        best = min((optimize.minimize(surface, s0, method='L-BFGS-B',
                                      bounds=[(-1.0, 1.0)] * 4) for s0 in starts),
                   key=lambda r: r.fun)
        x_new = centre + best.x * half
        # a surface that misleads (a curved ridge): go on from the best point run instead
        k_best = int(np.argmin(ys))
        misled = objective_at(cache, fitter, x_new) > ys[k_best]
        if misled:
            x_new, best.x = xs[k_best], z[k_best]
        evaluations += 1
        surf_val = float(best.fun)
        moved = np.inf if x_best is None else float(np.max(np.abs(x_new - x_best) / (
            np.array([b[1] - b[0] for b in region]))))
        x_best = x_new
        if moved < 2e-4 and np.max(np.abs(best.x)) <= 0.99 and not misled:
            break
        # the surface's minimum on the edge of the region: move the region along
        # (ridge following); inside: shrink around it
        on_edge = np.max(np.abs(best.x)) > 0.99
        for factor in ((1.0, shrink) if on_edge else (shrink,)):
            new_box = []
            for i in range(4):
                a, b = region[i]
                hw = half[i] * factor
                c = float(np.clip(x_new[i], a + hw, b - hw))
                new_box.append([c - hw, c + hw])
            if not np.allclose(new_box, box, rtol=0.0, atol=1e-9 * 1000.0):
                break
        box = new_box
    if x_best is None:
        raise CalibrationError(f'iterations: {iterations}; the RSM needs at least one')
    boundary = dict(zip(BOUNDARY_KEYS, map(float, x_best)))
    value = objective_at(cache, fitter, x_best)
    per = tuple(n.value(np.asarray(x_best[:3])) for n in cache[float(x_best[3])])
    return RsmResult(Fit(boundary, {}, value, per, region), tuple(r2s), tuple(boxes), surf_val,
                     evaluations)


def simulated_objective(machine: MachineModel, result: Fit, obs: Observations, *,
                        dx_m: float = 0.005, dt_s: float = 30.0) -> float:
    """
    Weighted Eq 36 of a fit on one data set, by a real simulation of the model.

    Sweeps may have different targets: the model's deviation (Eqs 31-32) is
    simulated at all of them and each sweep compared at its own.
    """
    m = dataclasses.replace(result.machine(machine), ambient_c=obs.initial_c, initial_c=None)
    sensors = {k: v[0] for k, v in obs.sensors.items()}
    targets = np.unique(np.concatenate(obs.targets_m)) if obs.targets_m else np.zeros(1)
    readings, dev = simulate_effects(m, obs.trajectory, sensors, obs.sweep_t_s, targets,
                                     dx_m=dx_m, dt_s=dt_s, measured=obs.measured)
    chans = obs.channels
    total = 0.0
    for ch in chans:
        if ch == 'deviation':
            own = [row[np.searchsorted(targets, t)] for row, t in zip(dev, obs.targets_m)]
            err = np.concatenate(own) - obs.values(ch)
        else:
            err = readings[ch] - obs.sensors[ch][1]
        total += float(np.mean(err ** 2)) / obs.sigma[ch] ** 2
    return total / len(chans)
