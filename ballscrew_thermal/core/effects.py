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

Each effect has a name, a few parameters with units and bounds, and acts on
the model in one of four ways (``MachineModel.effects`` holds name ->
parameters, so a ``model.yaml`` with effects runs as it is):

``ambient_drift`` {rate_c_per_h}
    The ambient (T0 of Eqs 27, 29) drifts linearly during the run; the paper
    assumes it constant (Section 5).
``sensor_lag`` {tau_s, gain}
    The sensors sit on the housings (Section 5): each housing sensor reads
    ``T0 + gain * lowpass_tau(T_shaft - T0)``, a thermal resistance and
    capacity between shaft and sensor.
``motor_heat`` {power_w, tau_s}
    Heat through the coupling into the front end face (the paper assumes
    none, Section 2.1): ``power_w * a(t)``, ``a`` the motor's first-order
    warm-up while the axis runs (:class:`Activity`).
``friction_temperature`` {coeff_per_k}
    Friction heat falls as the lubricant warms: each source (Eqs 1-9) is
    scaled by ``max(0, 1 - coeff (T_source - T_init))``; T_source is the mean
    shaft temperature under the bearing, and the hottest cell of the travel
    for the nut.
``structure_growth`` {coeff_um_per_m, tau_s}
    The bed and slide grow too: a deviation ``coeff * x * a(t)`` linear in
    the axis position, ``a`` as above (Section 5: measured curves are
    near-linear in position).
``unexplained_source`` {start_m, step_m, q_00, q_01, ...}
    A non-parametric extra heat per length [W/m] along the screw, piecewise
    linear on knots ``start_m + i * step_m``, active while the axis runs;
    estimated by a regularised inverse from the residual.

:func:`model_kwargs` turns the effects into :class:`ScrewModel` keywords and
:func:`simulate_effects` runs the model with them and applies the output
effects (sensor lag, structure growth); the plant simulator, the
calibration's checks and the ROS node use these.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.duty import overlap_m, Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.growth import deviation_positions_m
from ballscrew_thermal.core.params import MachineModel
from ballscrew_thermal.core.solver import (
    Ambient, Grid, ScrewModel, sensor_temperatures, SENSORS)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class EffectSpec:
    """One effect of the library: parameters, their bounds and how it acts."""

    name: str
    params: tuple[str, ...]           #: fitted parameters
    bounds: tuple[tuple[float, float], ...]  #: plausible range of each
    default: tuple[float, ...]        #: a typical value (plant default)
    kind: str                         #: 'ambient', 'output', 'heat' or 'scale'
    doc: str


REGISTRY: dict[str, EffectSpec] = {spec.name: spec for spec in (
    EffectSpec('ambient_drift', ('rate_c_per_h',), ((-5.0, 5.0),), (0.6,), 'ambient',
               'ambient temperature drifts linearly during the run'),
    EffectSpec('sensor_lag', ('tau_s', 'gain'), ((10.0, 7200.0), (0.2, 1.2)), (900.0, 0.7),
               'output', 'housing sensors lag and attenuate the shaft temperature'),
    EffectSpec('motor_heat', ('power_w', 'tau_s'), ((-50.0, 50.0), (60.0, 30000.0)),
               (4.0, 1800.0), 'heat', 'heat from the motor through the coupling'),
    EffectSpec('friction_temperature', ('coeff_per_k',), ((-0.05, 0.2),), (0.03,), 'scale',
               'friction heat falls as the lubricant warms'),
    EffectSpec('structure_growth', ('coeff_um_per_m', 'tau_s'),
               ((-100.0, 100.0), (60.0, 30000.0)), (15.0, 3600.0), 'output',
               'bed and slide growth, a deviation linear in position'),
    EffectSpec('unexplained_source', ('start_m', 'step_m'), ((0.0, 20.0), (0.01, 2.0)),
               (0.0, 0.1), 'heat',
               'non-parametric extra heat along the screw, from the residual'),
)}


def check_effects(effects: Mapping[str, Mapping[str, float]], where: str = 'effects'
                  ) -> None:
    """Raise :class:`ParameterError` for an unknown effect or parameter, or one off its bounds."""
    for name, params in effects.items():
        spec = REGISTRY.get(name)
        if spec is None:
            raise ParameterError(f'{where}.{name}: unknown effect (known: '
                                 f'{", ".join(REGISTRY)})')
        for key in params:
            if key not in spec.params and not (name == 'unexplained_source'
                                               and key.startswith('q_')):
                raise ParameterError(f'{where}.{name}.{key}: unknown parameter (known: '
                                     f'{", ".join(spec.params)})')
        missing = [p for p in spec.params if p not in params]
        if missing:
            raise ParameterError(f'{where}.{name}.{missing[0]}: missing parameter')
        for key, (lo, hi) in zip(spec.params, spec.bounds):
            if not lo <= params[key] <= hi:  # NaN too
                raise ParameterError(f'{where}.{name}.{key} = {params[key]:g} is outside the '
                                     f'plausible {lo:g}..{hi:g} (the range the loop fits)')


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


def source_knots(params: Mapping[str, float]) -> tuple[FloatArray, FloatArray]:
    """Knots [m] and values [W/m] of an ``unexplained_source`` parameter set."""
    keys = sorted(k for k in params if k.startswith('q_'))
    knots = params['start_m'] + params['step_m'] * np.arange(len(keys))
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


def friction_factors(machine: MachineModel, faces_m: FloatArray, coeff_per_k: float
                     ) -> Callable[[FloatArray], tuple[float, float, float]]:
    """Heat-scale callable of ``friction_temperature`` (see module notes)."""
    a, b = faces_m[:-1], faces_m[1:]
    sc = machine.screw
    wf = overlap_m(0.0, machine.front_bearing.width_m, a, b)
    wr = overlap_m(sc.length_m - machine.rear_bearing.width_m, machine.rear_bearing.width_m,
                   a, b)
    wf, wr = wf / wf.sum(), wr / wr.sum()
    travel = overlap_m(sc.travel_start_m, sc.travel_m + machine.nut.length_m, a, b) > 0.0
    t_init = machine.initial_temperature_c

    def scale(temperature_c: FloatArray) -> tuple[float, float, float]:
        rise = (float(wf @ temperature_c) - t_init, float(wr @ temperature_c) - t_init,
                float(np.max(temperature_c[travel])) - t_init)
        return tuple(max(0.0, 1.0 - coeff_per_k * r) for r in rise)  # type: ignore

    return scale


# ----------------------------------------------------------------- model assembly

class LiveEffects:
    """
    The machine's effects on a model advanced update by update (the node).

    Each update brings the trajectory since the last one; the warm-up
    activities of ``motor_heat`` and ``structure_growth`` and the lagged
    sensor readings of ``sensor_lag`` are carried from one update to the next
    with the exact first-order steps of :class:`Activity` and :func:`lowpass`.
    Build the :class:`ScrewModel` with :attr:`model_kwargs` and call
    :meth:`advance` instead of ``model.advance``. The batch form
    (:func:`model_kwargs`) is this with one update over the whole trajectory.
    """

    def __init__(self, machine: MachineModel, faces_m: FloatArray) -> None:
        eff = machine.effects
        check_effects(eff)
        self.machine = machine
        #: activity a of each warming part at the end of the last update
        self.activity = {name: 0.0 for name in ('motor_heat', 'structure_growth')
                         if name in eff}
        self._act: dict[str, Activity] = {}
        self._lag: dict[str, tuple[float, float]] = {}  # sensor -> (t_s, lagged rise)
        heat_terms: list[Callable[[float, float], FloatArray]] = []
        if 'motor_heat' in eff:
            w = front_end_cells(faces_m) * eff['motor_heat']['power_w']
            heat_terms.append(lambda ta, tb: w * float(self._act['motor_heat'].mean(ta, tb)))
        if 'unexplained_source' in eff:
            knots, q = source_knots(eff['unexplained_source'])
            profile = q @ hat_basis(faces_m, knots)
            heat_terms.append(lambda ta, tb: profile * float(self._act['motion'].mean(ta, tb)))
        #: keywords of the :class:`ScrewModel` that carries these effects
        self.model_kwargs: dict[str, object] = {}
        if heat_terms:
            self.model_kwargs['extra_heat_fn'] = lambda ta, tb: sum(f(ta, tb)
                                                                    for f in heat_terms)
        if 'friction_temperature' in eff:
            self.model_kwargs['heat_scale'] = friction_factors(
                machine, faces_m, eff['friction_temperature']['coeff_per_k'])

    def state(self) -> dict[str, dict[str, Any]]:
        """Return what is carried between updates: the activities and the lagged sensors."""
        return {'activity': dict(self.activity),
                'lag': {name: list(value) for name, value in self._lag.items()}}

    def restore(self, state: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        """Set the carried state from :meth:`state` (None: the cold one, nothing warmed up)."""
        self.activity = dict.fromkeys(self.activity, 0.0)
        self._lag = {}
        if state:
            self.activity.update({k: float(v) for k, v in state.get('activity', {}).items()
                                  if k in self.activity})
            self._lag = {k: (float(t), float(v)) for k, (t, v) in state.get('lag', {}).items()}

    def bind(self, trajectory: Trajectory, *, from_rest: bool = False) -> None:
        """Make ``trajectory`` the motion of the next advance (``from_rest``: a(0) = 0)."""
        eff = self.machine.effects
        for name, a0 in self.activity.items():
            self._act[name] = Activity(trajectory, eff[name]['tau_s'],
                                       None if from_rest else a0)
        if 'unexplained_source' in eff:
            self._act['motion'] = Activity(trajectory, 1e-6, None if from_rest else 0.0)

    def advance(self, model: ScrewModel, trajectory: Trajectory, t_end_s: float,
                ambient: Ambient | None = None) -> None:
        """Advance ``model`` along ``trajectory`` to ``t_end_s`` and carry the states."""
        self.bind(trajectory)
        model.advance(trajectory, t_end_s, ambient)
        for name in self.activity:
            self.activity[name] = float(self._act[name].value(t_end_s))

    def sensor_c(self, name: str, t_s: float, shaft_c: float, ambient_c: float) -> float:
        """Return what a housing sensor reads: the shaft's rise lagged by ``sensor_lag``."""
        p = self.machine.effects.get('sensor_lag')
        if p is None:
            return shaft_c
        rise = shaft_c - ambient_c
        last = self._lag.get(name)
        if last is None or t_s <= last[0]:
            lagged = rise if last is None else last[1]
        else:
            lagged = float(lowpass(np.array([last[0], t_s]), np.array([last[1], rise]),
                                   p['tau_s'])[-1])
        self._lag[name] = (t_s, lagged)
        return ambient_c + p['gain'] * lagged

    def deviation_slope(self) -> float:
        """Deviation the structure adds per metre of axis position x, now [m/m]."""
        p = self.machine.effects.get('structure_growth')
        if p is None:
            return 0.0
        return 1e-6 * p['coeff_um_per_m'] * self.activity['structure_growth']

    def deviation_extra_m(self, x_m: npt.ArrayLike) -> FloatArray:
        """Deviation the structure adds at axis positions x, at the model's time [m]."""
        return self.deviation_slope() * np.asarray(x_m, dtype=float)


def model_kwargs(machine: MachineModel, trajectory: Trajectory, faces_m: FloatArray
                 ) -> dict[str, object]:
    """
    :class:`ScrewModel` keywords and the ``ambient`` of the machine's effects.

    Returns a mapping with ``extra_heat_fn``, ``heat_scale`` and ``ambient``
    (only the keys the effects need) for a run over the whole trajectory from
    rest; output effects are applied by :func:`apply_outputs`.
    """
    live = LiveEffects(machine, faces_m)
    live.bind(trajectory, from_rest=True)
    return {**live.model_kwargs, 'ambient': ambient_fn(machine)}


def ambient_fn(machine: MachineModel) -> Callable[[float, float], float] | float:
    """Ambient of the model: constant, or the drift of ``ambient_drift``."""
    t0 = machine.ambient_c
    if 'ambient_drift' not in machine.effects:
        return t0
    rate = machine.effects['ambient_drift']['rate_c_per_h'] / 3600.0
    return lambda ta, tb: t0 + rate * 0.5 * (ta + tb)


def ambient_at(machine: MachineModel, t_s: npt.ArrayLike) -> FloatArray:
    """Ambient temperature at times t [degC]."""
    t = np.asarray(t_s, dtype=float)
    fn = ambient_fn(machine)
    return fn(t, t) if callable(fn) else np.full(t.shape, fn)


def apply_outputs(machine: MachineModel, trajectory: Trajectory,
                  sensors: Mapping[str, tuple[FloatArray, FloatArray]],
                  sweep_t_s: FloatArray, targets_m: FloatArray, deviation_um: FloatArray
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
            p = eff['sensor_lag']
            amb = ambient_at(machine, t)
            temp = amb + p['gain'] * lowpass(t, temp - amb, p['tau_s'])
        out[name] = temp
    dev = np.array(deviation_um, dtype=float)
    if 'structure_growth' in eff:
        p = eff['structure_growth']
        act = Activity(trajectory, p['tau_s']).value(sweep_t_s)
        dev = dev + p['coeff_um_per_m'] * act[:, None] * np.asarray(targets_m)[None, :]
    return out, dev


def simulate_effects(machine: MachineModel, trajectory: Trajectory,
                     sensor_t_s: Mapping[str, FloatArray], sweep_t_s: FloatArray,
                     targets_m: FloatArray, *, dx_m: float = 0.001, dt_s: float = 10.0,
                     theta: float = 0.5,
                     extra: Callable[[FloatArray], Callable[[float, float], FloatArray]]
                     | None = None) -> tuple[dict[str, FloatArray], FloatArray]:
    """
    Run the model with its effects; readings at arbitrary sensor and sweep times.

    The field is kept at every step end and interpolated linearly in time;
    the nut sensor reads the field under the nut where it is at each sample.
    ``extra(faces_m) -> f(ta, tb)`` adds heat the library does not know (the
    plant's undeclared effects). Returns (sensor readings [degC], deviation
    (sweeps, targets) [um]).
    """
    faces = Grid.from_dx(machine.screw.length_m, dx_m).faces_m
    kw = dict(model_kwargs(machine, trajectory, faces))
    ambient = kw.pop('ambient')
    if extra is not None:
        more = extra(faces)
        known = kw.get('extra_heat_fn')
        kw['extra_heat_fn'] = more if known is None else (
            lambda ta, tb: known(ta, tb) + more(ta, tb))  # type: ignore
    mdl = ScrewModel(machine, dx_m=dx_m, dt_s=dt_s, theta=theta, **kw)  # type: ignore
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
    return apply_outputs(machine, trajectory, raw, sweeps, np.asarray(targets_m), dev)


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
