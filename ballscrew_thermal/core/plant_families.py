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
Randomised plant: each effect drawn from a family of forms, independent of the library.

The shaft is the paper's model (Eqs 18-32) on the plant grid, stepped here
one step at a time so that heat may depend on the current field; every
effect below is this module's own code, in forms other than those the loop
fits, so that a bench cannot pass by construction. A :class:`Draw` is one
machine: its boundary values x1..x4 and its effects, the same for all
conditions; a data set (:func:`run_draw`, seeded by :func:`dataset_seed`)
adds what differs from run to run: the ambient course, the cold start
temperature, noise and a dropout::

    d = draw(np.random.default_rng(seed), machine)
    for name in '12345':
        data = run_draw(machine, conditions[name], d, seed=dataset_seed(d, name))
        write_dataset(out / name, **data)       # io.dataset; d holds the truth

``on(t)`` is 1 while the axis moves, ``T_a(t)`` the hall's air (the ambient
sensors), ``lp_tau[u]`` the first-order lag ``tau dy/dt = u - y``, rises are
from the cold start ``T_i`` (the machine's ``ambient_c`` +- 2 K, per data set).

Context (every draw, not an effect)
    Ambient: ``T_a = T_i + c(t)``, ``c`` a sum of three slow sinusoids
    (periods 1.5-10 h) with ``c(0) = 0`` scaled to a peak of 0.3-2 K;
    ``ambient_1, 2 = T_a +- delta / 2``, ``|delta| <= 0.1 K``; a draw
    without ambient sensors runs in a hall held at the machine's
    ``ambient_c`` (what a loop must then assume). Motor:
    ``T_m = T_a + lp_tau_m[R_idle + (R_run - R_idle) on]`` (R_idle 1-4 K,
    R_run 12-25 K, tau_m 20-60 min), read by ``motor`` through
    ``lp_tau_ms`` (1-5 min). Structure: beam ``T_b = lp_tau_ba[T_a] +
    lp_tau_b[g_b (T_bearings - T_a)]`` (mean shaft temperature of both
    seats; g_b 0.1-0.3, tau 30-120 min), slide ``T_s = T_a +
    lp_tau_s[R_s on]`` (the nut housing's heat: R_s 0.5-2 K, tau_s 15-60
    min), read by ``beam`` and ``slide``. Without the matching effect the
    motor's heat does not reach the shaft and the structure does not move
    the reading.

ambient_drift (the air round the screw, T0 of Eqs 27, 29: ``T_a + d(t)``)
    ``saturating``: ``d = A (1 - exp(-t / tau))``, tau 30-120 min;
    ``s_curve``: ``d = A (sig((t - t_h) / w) - sig(-t_h / w)) / (1 -
    sig(-t_h / w))``, t_h 50-150 min, w 15-40 min; ``running``: ``d =
    lp_tau[A on]``, tau 30-90 min (warms while the axis runs, cools at
    rest). |A| 0.5-2 K (four in five positive).

motor_heat (heat into the first ``l_c`` = 10-30 mm of the shaft, the coupling)
    ``conductance``: ``P = G (T_m - T_c)``, ``T_c`` the shaft's mean over
    ``l_c``; ``coupling_node``: a lumped coupling ``C dT_k/dt = G1 (T_m -
    T_k) - G2 (T_k - T_c)``, ``P = G2 (T_k - T_c)`` (C 50-300 J/K);
    ``idle_run``: ``P = P_idle + (P_run - P_idle) lp_tau2[lp_tau1[on]]``
    (P_idle 0.3-1.5 W, P_run 2-8 W, tau1 10-40 min, tau2 5-20 min). G, G2
    are drawn so that ``G (R_run - 6 K)`` is 2-7 W (6 K: about the seat's
    rise after 3 h), G1 / G2 0.5-2.

structure_growth (deviation [um] added at axis target x; ``dT`` from t = 0)
    ``beam_linear``: ``k_b (x + e) dT_b``; ``slide_bending``: ``(k_1 (x +
    e) + k_2 (x + e)^2 / 0.8 m) dT_s``; ``beam_and_slide``: ``k_b (x + e)
    dT_b + c_s dT_s``. Lever e 0.05-0.4 m; the gains are set from the
    context so that the deviation at x = 0.8 m after 3 h is 2-6 um.

sensor_lag (housing sensors; per housing i its own tau_i and gain g_i)
    ``first_order``: ``T_a + g_i lp_tau_i[T_shaft - T_a]`` (5-30 min, g
    0.6-0.95); ``second_order``: ``T_a + g_i lp_tau_i2[lp_tau_i1[T_shaft -
    T_a]]``; ``housing_node``: ``lp_tau_i[g_i T_shaft + (1 - g_i) T_a]``
    (a housing losing heat to the air). Without it they read the shaft.

friction_temperature (each source's heat flux times f(dT_lub); Eqs 1-9 unchanged)
    ``exponential``: ``f = exp(-b dT)`` (b 0.025-0.05 /K); ``viscous_share``:
    ``f = 1 - phi + phi exp(-b dT)`` (phi 0.6-0.9, b 0.04-0.07 /K);
    ``lagged_lubricant``: ``f = exp(-b lp_tau[dT])`` (tau 5-20 min). dT is
    the rise of the shaft under the bearing seat, and over the nut's swept
    range of the step for the nut; f is clipped to 0.2..1.2. From b = 0.025
    /K on, the best x1 alone leaves 0.08 degC RMS on the front sensor (2x
    its noise, conditions 1, 2, 4); weaker, the data cannot tell it from x1.

local_source (expected ``unexplained_source``)
    Power P (2-8 W) while the axis runs after ``t_on`` (0-60 min), spread
    over ``[s_c - w / 2, s_c + w / 2]`` (w 20-150 mm) as a ``box``, a
    truncated ``gaussian`` (sigma = w / 4) or a ``triangle``. The interval
    lies where the data can tell it from a bearing's flux: from 0.15 m
    behind the front seat to the end of the nut's travel (0.18-1.38 m on
    the DK-1200); behind the travel only the rear sensor would see it.

boundary (a finding, no effect)
    One of x1..x4 outside Eq 35's box (``1500 <= x1 <= 2500``, ``1000 <= x2
    <= 1800``, ``400 <= x3 <= 1000`` W/m^2, ``50 <= x4 <= 100`` W/(m^2 K)),
    by 5-40 % of its bound; the others lie in the inner 70 % of the box.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from scipy.signal import lfilter

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.growth import deviation_positions_m, growth_at_m
from ballscrew_thermal.core.params import Condition, MachineModel
from ballscrew_thermal.core.plant import EPOCH_S, PlantSettings
from ballscrew_thermal.core.solver import ScrewModel

FloatArray = npt.NDArray[np.float64]

#: Eq 35: the paper's box of x1..x4.
EQ35_BOX = {'q_front_w_per_m2': (1500.0, 2500.0), 'q_rear_w_per_m2': (1000.0, 1800.0),
            'q_nut_w_per_m2': (400.0, 1000.0), 'h_forced_w_per_m2_k': (50.0, 100.0)}
#: Plant family -> the library effect a right answer names (None: a finding only).
FAMILIES = {'ambient_drift': 'ambient_drift', 'sensor_lag': 'sensor_lag',
            'motor_heat': 'motor_heat', 'friction_temperature': 'friction_temperature',
            'structure_growth': 'structure_growth', 'local_source': 'unexplained_source',
            'boundary': None}
EFFECT_FAMILIES = tuple(k for k, v in FAMILIES.items() if v is not None)
#: The forms of each effect family (module notes).
FORMS = {'ambient_drift': ('saturating', 's_curve', 'running'),
         'motor_heat': ('conductance', 'coupling_node', 'idle_run'),
         'structure_growth': ('beam_linear', 'slide_bending', 'beam_and_slide'),
         'sensor_lag': ('first_order', 'second_order', 'housing_node'),
         'friction_temperature': ('exponential', 'viscous_share', 'lagged_lubricant'),
         'local_source': ('box', 'gaussian', 'triangle')}
#: Kinds that leave contract sensors out of every data set of a draw.
MISSING = {'no_motor': ('motor',), 'no_structure': ('slide', 'beam'),
           'no_ambient': ('ambient_1', 'ambient_2')}
CONTRACT_SENSORS = ('front_bearing', 'rear_bearing', 'nut', 'motor', 'slide', 'beam',
                    'ambient_1', 'ambient_2')
HOUSINGS = ('front_bearing', 'rear_bearing', 'nut')


@dataclass(frozen=True)
class Draw:
    """One randomised machine: the truth behind the data sets of all its conditions."""

    seed: int
    boundary: Mapping[str, float]         #: true x1..x4
    effects: Mapping[str, Mapping[str, Any]]  #: plant family -> {'form': ..., **params}
    expected: tuple[str, ...]             #: library effects a right answer names
    expected_findings: tuple[Mapping[str, Any], ...]  #: e.g. at_bound entries
    source_s_m: tuple[float, float] | None  #: interval of a local source [m]
    missing_channels: tuple[str, ...]     #: contract sensors never written
    #: motor and structure behaviour present in every draw (not effects)
    context: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


# ----------------------------------------------------------------- drawing

def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _form(rng: np.random.Generator, family: str, form: str | None) -> str:
    """Draw a form of a family (the draw is taken even when ``form`` forces one)."""
    drawn = str(rng.choice(FORMS[family]))
    return drawn if form is None else form


def _draw_effect(rng: np.random.Generator, family: str, machine: MachineModel,
                 context: Mapping[str, Mapping[str, float]], form: str | None = None
                 ) -> dict[str, Any]:
    """Form and parameters of one effect family (see the module notes)."""
    if family == 'ambient_drift':
        form = _form(rng, 'ambient_drift', form)
        amp = _u(rng, 0.5, 2.0) * (1.0 if rng.random() < 0.8 else -1.0)
        if form == 'saturating':
            return {'form': form, 'amplitude_k': amp, 'tau_s': _u(rng, 1800.0, 7200.0)}
        if form == 's_curve':
            return {'form': form, 'amplitude_k': amp, 't_half_s': _u(rng, 3000.0, 9000.0),
                    'width_s': _u(rng, 900.0, 2400.0)}
        return {'form': form, 'amplitude_k': amp, 'tau_s': _u(rng, 1800.0, 5400.0)}
    if family == 'motor_heat':
        form = _form(rng, 'motor_heat', form)
        out: dict[str, Any] = {'form': form, 'coupling_m': _u(rng, 0.01, 0.03)}
        if form == 'idle_run':
            out.update(p_idle_w=_u(rng, 0.3, 1.5), p_run_w=_u(rng, 2.0, 8.0),
                       tau1_s=_u(rng, 600.0, 2400.0), tau2_s=_u(rng, 300.0, 1200.0))
        else:
            # G (G2) [W/K] so that G (R_run - 6 K) is 2-7 W: 6 K is about the rise
            # of the front bearing seat, where the coupling sits, after 3 h
            out['g_w_per_k'] = _u(rng, 2.0, 7.0) / (context['motor']['rise_run_k'] - 6.0)
            if form == 'coupling_node':
                out.update(capacity_j_per_k=_u(rng, 50.0, 300.0), g1_over_g2=_u(rng, 0.5, 2.0))
        return out
    if family == 'structure_growth':
        # gains set so that the deviation at x = 0.8 m is 2-6 um for the context's
        # structure rises after 3 h of running (bearing seats 5 K above the air)
        form = _form(rng, 'structure_growth', form)
        st, amp, share = context['structure'], _u(rng, 2.0, 6.0), _u(rng, 0.5, 0.8)
        lever = _u(rng, 0.05, 0.4)
        arm = 0.8 + lever
        beam = st['beam_gain'] * 5.0 * -math.expm1(-10800.0 / st['beam_tau_s'])
        slide = st['slide_rise_k'] * -math.expm1(-10800.0 / st['slide_tau_s'])
        out = {'form': form, 'lever_m': lever, 'amplitude_um': amp}
        if form == 'beam_linear':
            out['k_beam_um_per_m_k'] = amp / (arm * beam)
        elif form == 'slide_bending':
            out.update(k1_um_per_m_k=share * amp / (arm * slide),
                       k2_um_per_m_k=(1.0 - share) * amp / (arm ** 2 / 0.8 * slide))
        else:
            out.update(k_beam_um_per_m_k=share * amp / (arm * beam),
                       c_slide_um_per_k=(1.0 - share) * amp / slide)
        return out
    if family == 'sensor_lag':
        form = _form(rng, 'sensor_lag', form)
        out = {'form': form}
        for name in HOUSINGS:
            out[f'{name}_gain'] = _u(rng, 0.6, 0.95)
            if form == 'second_order':
                out[f'{name}_tau1_s'] = _u(rng, 150.0, 900.0)
                out[f'{name}_tau2_s'] = _u(rng, 100.0, 600.0)
            else:
                out[f'{name}_tau_s'] = _u(rng, 300.0, 1800.0)
        return out
    if family == 'friction_temperature':
        form = _form(rng, 'friction_temperature', form)
        # b from 0.025 /K: weaker, the effect is a rescaled x1 within the noise
        if form == 'viscous_share':
            return {'form': form, 'share': _u(rng, 0.6, 0.9), 'b_per_k': _u(rng, 0.04, 0.07)}
        out = {'form': form, 'b_per_k': _u(rng, 0.025, 0.05)}
        if form == 'lagged_lubricant':
            out['tau_s'] = _u(rng, 300.0, 1200.0)
        return out
    if family == 'local_source':
        # where the data can tell it from a bearing's flux: 0.15 m (1.5 fin lengths)
        # off the front seat, and not behind the nut's travel, where only the
        # rear sensor would see it
        width = _u(rng, 0.02, 0.15)
        lo = machine.front_bearing.width_m + 0.15 + width / 2
        hi = min(machine.screw.travel_start_m + machine.screw.travel_m + machine.nut.length_m,
                 machine.screw.length_m - machine.rear_bearing.width_m - 0.15) - width / 2
        return {'form': _form(rng, 'local_source', form),
                'centre_m': _u(rng, lo, hi), 'width_m': width, 'power_w': _u(rng, 2.0, 8.0),
                't_on_s': _u(rng, 0.0, 3600.0)}
    raise ParameterError(f'plant family {family!r} is not one of {", ".join(FAMILIES)}')


def _draw_context(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    return {'motor': {'rise_idle_k': _u(rng, 1.0, 4.0), 'rise_run_k': _u(rng, 12.0, 25.0),
                      'tau_s': _u(rng, 1200.0, 3600.0), 'sensor_tau_s': _u(rng, 60.0, 300.0)},
            'structure': {'beam_gain': _u(rng, 0.1, 0.3), 'beam_tau_s': _u(rng, 2400.0, 7200.0),
                          'beam_ambient_tau_s': _u(rng, 1800.0, 5400.0),
                          'slide_rise_k': _u(rng, 0.5, 2.0),
                          'slide_tau_s': _u(rng, 900.0, 3600.0)}}


def _draw_kinds(rng: np.random.Generator) -> list[str]:
    """Kinds at the bench's frequencies: clean 15 %, box 10 %, pairs 20 %, singles."""
    r = rng.random()
    if r < 0.15:
        kinds: list[str] = []
    elif r < 0.25:
        kinds = ['boundary']
    elif r < 0.45:
        kinds = [str(k) for k in rng.choice(EFFECT_FAMILIES, size=2, replace=False)]
    else:
        kinds = [str(rng.choice(EFFECT_FAMILIES))]
    if rng.random() < 0.25:
        kinds.append(str(rng.choice(list(MISSING))))
    return kinds


def draw(rng: np.random.Generator, machine: MachineModel,
         kinds: Sequence[str] | None = None) -> Draw:
    """
    Draw one machine: boundary values, effects and their expected diagnosis.

    ``kinds`` forces what is injected: plant families (``ambient_drift``,
    ``sensor_lag``, ``motor_heat``, ``friction_temperature``,
    ``structure_growth``, ``local_source``, ``boundary``; ``family:form``
    forces a form too), ``clean``, and ``no_motor``, ``no_structure``,
    ``no_ambient`` for missing channels; None draws them at the bench's
    frequencies.
    """
    seed = int(rng.integers(0, 2**31 - 1))
    asked = _draw_kinds(rng) if kinds is None else [str(k) for k in kinds]
    forced = dict(k.split(':', 1) for k in asked if ':' in k)
    kinds = [k.split(':', 1)[0] for k in asked]
    unknown = [k for k in kinds if k not in FAMILIES and k not in MISSING and k != 'clean']
    if unknown:
        raise ParameterError(f'kinds: unknown {unknown[0]!r} (known: clean, '
                             f'{", ".join(list(FAMILIES) + list(MISSING))})')
    for family, form in forced.items():
        if form not in FORMS.get(family, ()):
            raise ParameterError(f'kinds: {family} has no form {form!r} (known: '
                                 f'{", ".join(FORMS.get(family, ()))})')
    boundary = {}
    for key, (lo, hi) in EQ35_BOX.items():
        boundary[key] = _u(rng, lo + 0.15 * (hi - lo), hi - 0.15 * (hi - lo))
    findings: list[dict[str, Any]] = []
    if 'boundary' in kinds:
        key = str(rng.choice(list(EQ35_BOX)))
        side = str(rng.choice(['lower', 'upper']))
        lo, hi = EQ35_BOX[key]
        boundary[key] = lo * (1.0 - _u(rng, 0.05, 0.4)) if side == 'lower' else \
            hi * (1.0 + _u(rng, 0.05, 0.4))
        findings.append({'kind': 'at_bound', 'param': key, 'side': side,
                         'bound': lo if side == 'lower' else hi})
    context = _draw_context(rng)
    effects = {k: _draw_effect(rng, k, machine, context, forced.get(k)) for k in FAMILIES
               if k in kinds and FAMILIES[k] is not None}
    src = effects.get('local_source')
    interval = None if src is None else (src['centre_m'] - 0.5 * src['width_m'],
                                         src['centre_m'] + 0.5 * src['width_m'])
    missing = tuple(s for k in MISSING if k in kinds for s in MISSING[k])
    return Draw(seed=seed, boundary=boundary, effects=effects,
                expected=tuple(sorted(str(FAMILIES[k]) for k in effects)),
                expected_findings=tuple(findings), source_s_m=interval,
                missing_channels=missing, context=context)


def dataset_seed(d: Draw, condition: str) -> int:
    """Seed of the data set of one condition of a draw (ambient course, noise, dropout)."""
    return int(np.random.default_rng([d.seed, *map(ord, condition)]).integers(0, 2**31 - 1))


# ----------------------------------------------------------------- building blocks

def lag(u: npt.ArrayLike, dt_s: float, tau_s: float, y0: float | None = None) -> FloatArray:
    """First-order lag ``tau dy/dt = u - y`` of samples at step ``dt_s``, exact for held u."""
    u = np.asarray(u, dtype=float)
    a = math.exp(-dt_s / tau_s)
    start = float(u[0]) if y0 is None else float(y0)
    return lfilter([0.0, 1.0 - a], [1.0, -a], u, zi=[start])[0]


def _sigmoid(z: FloatArray) -> FloatArray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def ambient_course(rng: np.random.Generator, t_s: FloatArray) -> FloatArray:
    """Smooth random ambient course c(t) [K], c(0) = 0, peak 0.3-2 K (module notes)."""
    periods = rng.uniform(1.5, 10.0, 3) * 3600.0
    phases = rng.uniform(0.0, 2.0 * math.pi, 3)
    weights = rng.uniform(0.3, 1.0, 3)
    c = np.asarray(sum(w * (np.sin(2.0 * math.pi * t_s / p + f) - math.sin(f))
                       for w, p, f in zip(weights, periods, phases)), dtype=np.float64)
    peak = float(np.max(np.abs(c)))
    return c * (_u(rng, 0.3, 2.0) / peak if peak > 0.0 else 0.0)


def drift(params: Mapping[str, Any], t_s: FloatArray, on: FloatArray, dt_s: float
          ) -> FloatArray:
    """Air round the screw minus the hall's air, d(t) [K] (``ambient_drift``)."""
    amp, form = params['amplitude_k'], params['form']
    if form == 'saturating':
        return amp * -np.expm1(-t_s / params['tau_s'])
    if form == 's_curve':
        th, w = params['t_half_s'], params['width_s']
        s0 = float(_sigmoid(np.array(-th / w)))
        return amp * (_sigmoid((t_s - th) / w) - s0) / (1.0 - s0)
    return amp * lag(on, dt_s, params['tau_s'], 0.0)


def source_profile(params: Mapping[str, Any], faces_m: FloatArray) -> FloatArray:
    """Share of a local source's power in each cell (sums to 1)."""
    c, w = params['centre_m'], params['width_m']
    lo, hi = c - 0.5 * w, c + 0.5 * w
    a, b = np.clip(faces_m[:-1], lo, hi), np.clip(faces_m[1:], lo, hi)
    z = np.linspace(0.0, 1.0, 9)[:, None]  # Simpson-like sub-samples per cell
    s = a + z * (b - a)
    if params['form'] == 'box':
        dens = np.ones_like(s)
    elif params['form'] == 'gaussian':
        dens = np.exp(-0.5 * ((s - c) / (0.25 * w)) ** 2)
    else:
        dens = np.maximum(0.0, 1.0 - np.abs(s - c) / (0.5 * w))
    share = (b - a) * np.trapezoid(dens, z[:, 0], axis=0)
    return share / share.sum()


def _band_weights(faces_m: FloatArray, lo_m: float, hi_m: float) -> FloatArray:
    w = np.clip(faces_m[1:], lo_m, hi_m) - np.clip(faces_m[:-1], lo_m, hi_m)
    return w / w.sum()


def _friction_factor(params: Mapping[str, Any], rise_k: FloatArray) -> FloatArray:
    b = params['b_per_k']
    if params['form'] == 'viscous_share':
        f = 1.0 - params['share'] + params['share'] * np.exp(-b * rise_k)
    else:
        f = np.exp(-b * rise_k)
    return np.clip(f, 0.2, 1.2)


# ----------------------------------------------------------------- simulation

@dataclass(frozen=True)
class PlantRun:
    """Noise-free truth of one data set (for tests and the bench's own checks)."""

    t_s: FloatArray                   #: sensor times from the start [s]
    readings: Mapping[str, FloatArray]  #: noise-free sensor values at t_s [degC]
    shaft: Mapping[str, FloatArray]   #: shaft temperature under each housing at t_s [degC]
    air_c: FloatArray                 #: air round the screw (the shaft's T0) at t_s [degC]
    motor_c: FloatArray               #: the motor (before its sensor's lag) at t_s [degC]
    sweep_t_s: FloatArray             #: sweep times [s]
    deviation_um: FloatArray          #: (sweeps, targets) noise-free deviation [um]
    structure_um: FloatArray          #: the structure's part of it [um]
    step_t_s: FloatArray              #: plant step ends [s]
    motor_w: FloatArray               #: coupling heat of each step [W]
    source_w: FloatArray              #: local source's heat of each step [W]
    energy: Mapping[str, float]       #: heat in, convected, stored [J]
    trajectory: Trajectory
    initial_c: float                  #: the cold start [degC]
    s_m: FloatArray                   #: cell centres [m]
    final_c: FloatArray               #: the field at the end [degC]


def simulate_draw(machine: MachineModel, condition: Condition, d: Draw, *, seed: int,
                  settings: PlantSettings = PlantSettings(),
                  course: Callable[[np.random.Generator, FloatArray], FloatArray]
                  = ambient_course) -> tuple[PlantRun, np.random.Generator]:
    """Run the plant of one data set noise-free; returns the run and the data set's rng."""
    rng = np.random.default_rng(seed)
    ambient0 = machine.ambient_c + float(rng.uniform(-2.0, 2.0))
    base = Trajectory.from_condition(condition)
    t_end = base.end_s + settings.rest_s
    traj = Trajectory(np.r_[base.t_s, t_end], np.r_[base.x_m, base.x_m[-1]])
    dt_f = 1.0 / settings.sensor_rate_hz
    t_f = np.arange(0.0, t_end + 1e-9, dt_f)
    on_f = (np.abs(traj.speed_m_per_s(t_f + 0.5 * dt_f)) > 0.0).astype(float)
    ambient_f = ambient0 + course(rng, t_f)
    if {'ambient_1', 'ambient_2'} <= set(d.missing_channels):
        # no ambient sensor: a climatised hall at the machine's ambient_c, the one
        # assumption a loop can fall back on (the draws above keep the rng's stream)
        ambient0 = machine.ambient_c
        ambient_f = np.full(t_f.size, ambient0)
    truth = replace(condition.apply(machine.with_boundary(**d.boundary)),
                    effects={}, ambient_c=ambient0, initial_c=None)
    eff, ctx = d.effects, d.context
    air_f = ambient_f + (drift(eff['ambient_drift'], t_f, on_f, dt_f)
                         if 'ambient_drift' in eff else 0.0)
    mot = ctx['motor']
    motor_f = ambient_f + lag(mot['rise_idle_k'] + (mot['rise_run_k'] - mot['rise_idle_k'])
                              * on_f, dt_f, mot['tau_s'], 0.0)
    air_int = np.concatenate(([0.0], np.cumsum(0.5 * (air_f[1:] + air_f[:-1]) * dt_f)))

    def mean_of(cum: FloatArray, ta: float, tb: float) -> float:
        return float((np.interp(tb, t_f, cum) - np.interp(ta, t_f, cum)) / (tb - ta))

    motor_int = np.concatenate(([0.0], np.cumsum(0.5 * (motor_f[1:] + motor_f[:-1]) * dt_f)))

    model = ScrewModel(truth, dx_m=settings.dx_m, dt_s=settings.dt_s)
    faces = model.faces_m
    sc = truth.screw
    w_front = _band_weights(faces, 0.0, truth.front_bearing.width_m)
    w_rear = _band_weights(faces, sc.length_m - truth.rear_bearing.width_m, sc.length_m)
    t_init = truth.initial_temperature_c

    # heat that depends on the field: set before each step from the field at its start
    extra = np.zeros(faces.size - 1)
    model.extra_heat_fn = lambda ta, tb: extra
    scale = [1.0, 1.0, 1.0]
    if 'friction_temperature' in eff:
        model.heat_scale = lambda temperature_c, dt_s, nut_heat: (scale[0], scale[1], scale[2])
    fr = eff.get('friction_temperature')
    lub = np.zeros(3)
    mh = eff.get('motor_heat')
    if mh is not None:
        w_coupling = _band_weights(faces, 0.0, mh['coupling_m'])
        g = mh.get('g_w_per_k', 0.0)  # G (or G2)
        node = t_init
        if mh['form'] == 'idle_run':
            p_run_f = mh['p_idle_w'] + (mh['p_run_w'] - mh['p_idle_w']) * lag(
                lag(on_f, dt_f, mh['tau1_s'], 0.0), dt_f, mh['tau2_s'], 0.0)
            p_int = np.concatenate(([0.0], np.cumsum(0.5 * (p_run_f[1:] + p_run_f[:-1]) * dt_f)))
    src = eff.get('local_source')
    if src is not None:
        share = source_profile(src, faces)
        speeds = traj.interval_speeds_m_per_s()

    n_steps = int(math.ceil(t_end / settings.dt_s - 1e-9))
    edges = np.minimum(np.arange(n_steps + 1) * settings.dt_s, t_end)
    cum_faces = np.zeros((n_steps + 1, faces.size))
    front, rear = np.zeros(n_steps + 1), np.zeros(n_steps + 1)
    motor_w, source_w = np.zeros(n_steps), np.zeros(n_steps)
    dx = model.dx_m

    def record(k: int) -> None:
        temp = model.temperature_c
        cum_faces[k, 1:] = np.cumsum(temp) * dx
        front[k], rear[k] = float(w_front @ temp), float(w_rear @ temp)

    record(0)
    start, ln = sc.travel_start_m, truth.nut.length_m
    for k in range(n_steps):
        ta, tb = float(edges[k]), float(edges[k + 1])
        temp = model.temperature_c
        extra[:] = 0.0
        if fr is not None:
            pcs = traj.pieces(ta, tb)
            lo = start + float(min(pcs.x0_m.min(), pcs.x1_m.min()))
            hi = start + float(max(pcs.x0_m.max(), pcs.x1_m.max())) + ln
            rise = np.array([w_front @ temp, w_rear @ temp,
                             _band_weights(faces, lo, hi) @ temp]) - t_init
            if fr['form'] == 'lagged_lubricant':
                lub += (rise - lub) * -math.expm1(-(tb - ta) / fr['tau_s'])
                rise = lub
            scale[:] = _friction_factor(fr, rise).tolist()
        if mh is not None:
            t_c = float(w_coupling @ temp)
            if mh['form'] == 'conductance':
                power = g * (mean_of(motor_int, ta, tb) - t_c)
            elif mh['form'] == 'coupling_node':
                g1 = g * mh['g1_over_g2']
                t_inf = (g1 * mean_of(motor_int, ta, tb) + g * t_c) / (g1 + g)
                decay = math.exp(-(g1 + g) * (tb - ta) / mh['capacity_j_per_k'])
                mean_node = t_inf + (node - t_inf) * mh['capacity_j_per_k'] / (
                    (g1 + g) * (tb - ta)) * (1.0 - decay)
                node = t_inf + (node - t_inf) * decay
                power = g * (mean_node - t_c)
            else:
                power = mean_of(p_int, ta, tb)
            motor_w[k] = power
            extra += power * w_coupling
        if src is not None:
            t_on = max(ta, src['t_on_s'])
            if t_on < tb:  # exact: the moving time of the step after t_on
                pcs = traj.pieces(t_on, tb)
                moving = float(pcs.duration_s @ (speeds[pcs.interval + 1] != 0.0))
                source_w[k] = src['power_w'] * moving / (tb - ta)
            extra += source_w[k] * share
        model.advance(traj, tb, lambda a, b: mean_of(air_int, a, b))
        record(k + 1)

    # shaft temperatures at the sensor times: linear in time between the step ends
    kf = np.clip(np.searchsorted(edges, t_f, side='right') - 1, 0, n_steps - 1)
    frac = ((t_f - edges[kf]) / (edges[kf + 1] - edges[kf]))
    shaft = {'front_bearing': front[kf] + frac * (front[kf + 1] - front[kf]),
             'rear_bearing': rear[kf] + frac * (rear[kf + 1] - rear[kf])}
    u = start + traj.position_m(t_f)

    def under_nut(row: npt.NDArray[np.int_]) -> FloatArray:
        def cum_at(s: FloatArray) -> FloatArray:
            i = np.clip((s / dx).astype(int), 0, faces.size - 2)
            r = (s - faces[i]) / dx
            return cum_faces[row, i] + r * (cum_faces[row, i + 1] - cum_faces[row, i])
        return (cum_at(u + ln) - cum_at(u)) / ln

    shaft['nut'] = under_nut(kf) + frac * (under_nut(kf + 1) - under_nut(kf))
    readings = _housings(shaft, ambient_f, eff.get('sensor_lag'), dt_f)
    readings['motor'] = lag(motor_f, dt_f, mot['sensor_tau_s'])
    st = ctx['structure']
    bearings = 0.5 * (shaft['front_bearing'] + shaft['rear_bearing'])
    beam = lag(ambient_f, dt_f, st['beam_ambient_tau_s']) + lag(
        st['beam_gain'] * (bearings - ambient_f), dt_f, st['beam_tau_s'], 0.0)
    slide = ambient_f + lag(st['slide_rise_k'] * on_f, dt_f, st['slide_tau_s'], 0.0)
    readings['beam'], readings['slide'] = beam, slide
    offset = _u(rng, -0.05, 0.05)
    readings['ambient_1'], readings['ambient_2'] = ambient_f + offset, ambient_f - offset

    sweep_t = np.arange(0.0, t_end + 1e-9, settings.sweep_every_s)
    targets = np.array(settings.targets_m)
    ks = np.clip(np.searchsorted(edges, sweep_t, side='right') - 1, 0, n_steps - 1)
    dev = np.empty((sweep_t.size, targets.size))
    for j, (k, t) in enumerate(zip(ks, sweep_t)):
        r = (t - edges[k]) / (edges[k + 1] - edges[k])  # linear in time between steps
        temp = np.diff((1.0 - r) * cum_faces[k] + r * cum_faces[k + 1]) / dx
        dev[j] = 1e6 * _deviation_m(model, temp, targets)
    structure = np.zeros_like(dev)
    if 'structure_growth' in eff:
        structure = _structure_um(eff['structure_growth'], targets,
                                  np.interp(sweep_t, t_f, beam - beam[0]),
                                  np.interp(sweep_t, t_f, slide - slide[0]))
    stored = model.stored_j()
    run = PlantRun(t_s=t_f, readings=readings, shaft=shaft, air_c=air_f, motor_c=motor_f,
                   sweep_t_s=sweep_t,
                   deviation_um=dev + structure, structure_um=structure,
                   step_t_s=edges[1:], motor_w=motor_w, source_w=source_w,
                   energy={'heat_in_j': model.energy.heat_in_j,
                           'convected_j': model.energy.convected_j, 'stored_j': stored},
                   trajectory=traj, initial_c=t_init, s_m=model.s_m,
                   final_c=model.temperature_c.copy())
    return run, rng


def _deviation_m(model: ScrewModel, temperature_c: FloatArray, targets: FloatArray
                 ) -> FloatArray:
    """Growth at the nut's mid-length (Eqs 31-32) of a given field."""
    pos = deviation_positions_m(model.machine, targets)
    return growth_at_m(model.growth_faces_m(temperature_c), model.faces_m, pos)


def _housings(shaft: Mapping[str, FloatArray], ambient_c: FloatArray,
              params: Mapping[str, Any] | None, dt_s: float) -> dict[str, FloatArray]:
    """Housing sensor readings: the shaft, or lagged per housing (``sensor_lag``)."""
    if params is None:
        return {k: v.copy() for k, v in shaft.items()}
    out = {}
    for name in HOUSINGS:
        g, rise = params[f'{name}_gain'], shaft[name] - ambient_c
        if params['form'] == 'first_order':
            out[name] = ambient_c + g * lag(rise, dt_s, params[f'{name}_tau_s'], 0.0)
        elif params['form'] == 'second_order':
            out[name] = ambient_c + g * lag(lag(rise, dt_s, params[f'{name}_tau1_s'], 0.0),
                                            dt_s, params[f'{name}_tau2_s'], 0.0)
        else:
            out[name] = lag(g * shaft[name] + (1.0 - g) * ambient_c, dt_s,
                            params[f'{name}_tau_s'])
    return out


def _structure_um(params: Mapping[str, Any], targets_m: FloatArray, beam_k: FloatArray,
                  slide_k: FloatArray) -> FloatArray:
    """Deviation of the structure [um], (sweeps, targets), from its temperature rises."""
    arm = targets_m[None, :] + params['lever_m']
    b, s = beam_k[:, None], slide_k[:, None]
    if params['form'] == 'beam_linear':
        return params['k_beam_um_per_m_k'] * arm * b
    if params['form'] == 'slide_bending':
        return (params['k1_um_per_m_k'] * arm + params['k2_um_per_m_k'] * arm ** 2 / 0.8) * s
    return params['k_beam_um_per_m_k'] * arm * b + params['c_slide_um_per_k'] * s


def run_draws(machine: MachineModel, conditions: Mapping[str, Condition], d: Draw,
              names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Simulate a draw's data set of each condition in ``names`` (:func:`run_draw`), by name."""
    return {c: run_draw(machine, conditions[c], d, seed=dataset_seed(d, c)) for c in names}


def run_draw(machine: MachineModel, condition: Condition, d: Draw, *, seed: int,
             settings: PlantSettings = PlantSettings()) -> dict[str, Any]:
    """
    Simulate one data set of a draw; returns the keyword arguments of ``write_dataset``.

    The measurement chain is that of :func:`~ballscrew_thermal.core.plant.run_plant`:
    sensors at ``sensor_rate_hz`` with noise and quantisation, one dropout,
    joint states, sweeps with noise. Nothing of the draw's truth is written.
    """
    run, rng = simulate_draw(machine, condition, d, seed=seed, settings=settings)
    t_s = run.t_s
    t_end = float(t_s[-1])
    drop_name, drop_s = settings.dropout
    drop_at = float(rng.uniform(0.2, 0.7) * t_end)
    var = settings.noise_c ** 2 + settings.quantum_c ** 2 / 12.0
    temps = {}
    for name in CONTRACT_SENSORS:
        values = run.readings[name]
        noisy = values + rng.normal(0.0, settings.noise_c, values.size)
        if name in d.missing_channels:
            continue
        if settings.quantum_c > 0.0:
            noisy = np.round(noisy / settings.quantum_c) * settings.quantum_c
        keep = np.ones(t_s.size, dtype=bool)
        if name == drop_name:
            keep = (t_s < drop_at) | (t_s >= drop_at + drop_s)
        temps[name] = (EPOCH_S + t_s[keep], noisy[keep], np.full(int(keep.sum()), var))
    jt = np.arange(0.0, t_end + 1e-9, 1.0 / settings.joint_rate_hz)
    targets = np.array(settings.targets_m)
    dev = run.deviation_um + rng.normal(0.0, settings.deviation_noise_um,
                                        run.deviation_um.shape)
    sweeps = (np.repeat(EPOCH_S + run.sweep_t_s, targets.size),
              np.tile(targets, run.sweep_t_s.size), dev.ravel())
    return {'joint_stamp_s': EPOCH_S + jt, 'position_m': run.trajectory.position_m(jt),
            'velocity_m_per_s': run.trajectory.speed_m_per_s(jt), 'temperatures': temps,
            'sweeps': sweeps,
            'description': f'plant simulation of condition {condition.name} (seed {seed})'}
