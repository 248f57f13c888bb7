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
The library's effects as specifications: names, forms, parameters and bounds.

The physics of each form is in :mod:`ballscrew_thermal.core.effects`; this
module holds only what a parameter file is checked against, so loading a
``model.yaml`` does not load the solver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Collection, Mapping

from ballscrew_thermal.core.errors import ParameterError


@dataclass(frozen=True)
class Form:
    """One form of an effect: its parameters, their plausible bounds and what drives it."""

    name: str
    params: tuple[str, ...]           #: parameters, in the order of ``bounds``
    bounds: tuple[tuple[float, float], ...]  #: plausible range of each (the loop's box)
    default: tuple[float, ...]        #: a typical value (plant default)
    drivers: tuple[str, ...] = ()     #: contract sensors behind its inputs
    inputs: tuple[str, ...] = ()      #: :class:`Measured` drivers it uses
    every: bool = False               #: it needs every one of ``inputs`` (else any one)

    @property
    def sensor_words(self) -> str:
        """Name the sensors it needs in words: all of them for one input or ``every``."""
        return (' and ' if len(self.inputs) == 1 or self.every else ' or ').join(self.drivers)

    def served_by(self, drivers: Collection[str]) -> bool:
        """Whether measured ``drivers`` give it the inputs it needs."""
        have = set(self.inputs) & set(drivers)
        return have == set(self.inputs) if self.every else bool(have)


@dataclass(frozen=True)
class EffectSpec:
    """One effect of the library: its basic form, other forms and how it acts."""

    name: str
    params: tuple[str, ...]           #: parameters of the basic form
    bounds: tuple[tuple[float, float], ...]  #: plausible range of each
    default: tuple[float, ...]        #: a typical value (plant default)
    kind: str                         #: 'ambient', 'output', 'heat' or 'scale'
    doc: str
    more: tuple[Form, ...] = ()       #: the other forms
    basic_name: str = 'basic'         #: name of the basic form

    @property
    def forms(self) -> tuple[Form, ...]:
        """Every form, the basic one first."""
        return (Form(self.basic_name, self.params, self.bounds, self.default),) + self.more

    def form(self, name: str) -> Form:
        """Return the form called ``name``."""
        for f in self.forms:
            if f.name == name:
                return f
        raise ParameterError(f'{self.name}: no form {name!r} (forms: '
                             f'{", ".join(f.name for f in self.forms)})')

    def form_of(self, params: Mapping[str, float]) -> Form:
        """Return the form whose parameters ``params`` are (told by their names)."""
        keys = {k for k in params if not (self.name == 'unexplained_source'
                                          and k.startswith('q_'))}
        for f in self.forms:
            if keys == set(f.params):
                return f
        best = min(self.forms, key=lambda f: len(keys ^ set(f.params)))
        extra = sorted(keys - set(best.params))
        if extra:
            raise ParameterError(f'{extra[0]}: unknown parameter (known: '
                                 f'{", ".join(best.params)}; forms: {_forms_text(self)})')
        missing = [p for p in best.params if p not in keys]
        raise ParameterError(f'{missing[0]}: missing parameter (forms: {_forms_text(self)})')


#: Largest decay of the ``saturating`` friction law [1/K] (the fit's polynomial in the
#: rise holds it to 1e-3 up to 20 K).
DECAY_MAX_PER_K = 0.1
#: Latest switch-on of the ``switched`` unexplained source [s].
SOURCE_ON_MAX_S = 7200.0
#: Sensors of the structure (slide, bed) that drive ``structure_growth``.
STRUCTURE_SENSORS = ('slide', 'beam')
#: Terms of the driven ``structure_growth`` per sensor: per metre of x, lever, per m^2 of x.
STRUCTURE_TERMS = ('um_per_m_k', 'um_per_k', 'um_per_m2_k')
#: Knots of the ``course`` form of ``ambient_drift`` [s]: every half hour to 4 h.
COURSE_KNOTS_S = tuple(1800.0 * k for k in range(1, 9))
#: The drift at each knot [K], the parameters of the ``course`` form.
COURSE_TERMS = tuple(f'd_{round(k / 60.0)}min_c' for k in COURSE_KNOTS_S)
#: Linear terms of the ``node`` form of ``motor_heat``: its driver now and lagged, per driver.
NODE_TERMS = ('gap_w_per_k', 'lagged_gap_w_per_k', 'rise_w_per_k', 'lagged_rise_w_per_k')
#: Housing sensors and the prefix of their own lag in the ``housing`` form of ``sensor_lag``.
HOUSINGS = {'front_bearing': 'front', 'rear_bearing': 'rear', 'nut': 'nut'}


def air_share_of(params: Mapping[str, float]) -> float:
    """Share of the air's course that reaches a housing sensor through the lag (``sensor_lag``)."""
    return float(params.get('air_share', 0.0))


def lag_of(params: Mapping[str, float], sensor: str) -> tuple[tuple[float, ...], float]:
    """(time constants of the cascade [s], gain) of ``sensor_lag`` for one housing sensor."""
    if 'tau_s' in params:
        return (params['tau_s'],), params['gain']
    prefix = HOUSINGS[sensor]
    taus: tuple[float, ...] = (params[f'{prefix}_tau_s'],)
    if f'{prefix}_tau2_s' in params:
        taus += (params[f'{prefix}_tau2_s'],)
    return taus, params[f'{prefix}_gain']


def _forms_text(spec: EffectSpec) -> str:
    return '; '.join(f'{f.name} {{{", ".join(f.params)}}}' for f in spec.forms)


REGISTRY: dict[str, EffectSpec] = {spec.name: spec for spec in (
    EffectSpec('ambient_drift', ('rate_c_per_h',), ((-5.0, 5.0),), (0.6,), 'ambient',
               'the air around the screw drifts from what the ambient sensors read',
               (Form('smooth', ('rate_c_per_h', 'amp_c', 'tau_s'),
                     ((-5.0, 5.0), (-10.0, 10.0), (300.0, 10800.0)), (0.0, 1.0, 3600.0)),
                Form('running', ('amp_c', 'tau_s'), ((-10.0, 10.0), (300.0, 30000.0)),
                     (1.0, 3600.0)),
                Form('course', COURSE_TERMS, ((-10.0, 10.0),) * len(COURSE_TERMS),
                     (0.0,) * len(COURSE_TERMS))),
               'ramp'),
    EffectSpec('sensor_lag', ('tau_s', 'gain'), ((10.0, 7200.0), (0.2, 1.2)), (900.0, 0.7),
               'output', 'housing sensors lag and attenuate the shaft temperature',
               (Form('housing', tuple(f'{h}_{p}' for h in HOUSINGS.values()
                                      for p in ('tau_s', 'gain')),
                     ((10.0, 7200.0), (0.2, 1.2)) * 3, (900.0, 0.7) * 3),
                Form('second_order', tuple(f'{h}_{p}' for h in HOUSINGS.values()
                                           for p in ('tau_s', 'tau2_s', 'gain')),
                     ((10.0, 7200.0), (10.0, 3600.0), (0.2, 1.2)) * 3,
                     (900.0, 120.0, 0.7) * 3),
                Form('housing_air', tuple(f'{h}_{p}' for h in HOUSINGS.values()
                                          for p in ('tau_s', 'gain')) + ('air_share',),
                     ((10.0, 7200.0), (0.2, 1.2)) * 3 + ((0.0, 1.0),),
                     (900.0, 0.7) * 3 + (0.0,)))),
    EffectSpec('motor_heat', ('power_w', 'tau_s'), ((-50.0, 50.0), (60.0, 30000.0)),
               (4.0, 1800.0), 'heat', 'heat from the motor through the coupling',
               (Form('idle', ('power_w', 'idle_power_w', 'tau_s'),
                     ((-50.0, 50.0), (-50.0, 50.0), (60.0, 30000.0)), (4.0, 1.0, 1800.0)),
                Form('idle_lagged', ('power_w', 'idle_power_w', 'tau_s', 'idle_tau_s'),
                     ((-50.0, 50.0), (-50.0, 50.0), (60.0, 30000.0), (40.0, 30000.0)),
                     (4.0, 1.0, 1800.0, 1800.0)),
                Form('two_lag', ('power_w', 'tau_s', 'power2_w', 'tau2_s', 'idle_power_w',
                                 'idle_tau_s'),
                     ((-50.0, 50.0), (60.0, 30000.0), (-50.0, 50.0), (60.0, 30000.0),
                      (-50.0, 50.0), (40.0, 30000.0)), (4.0, 1800.0, 0.0, 600.0, 1.0, 1800.0)),
                Form('driven', ('gain_w_per_k', 'tau_s'), ((-5.0, 5.0), (60.0, 30000.0)),
                     (0.3, 600.0), ('motor',), ('motor',)),
                Form('coupled', ('conductance_w_per_k', 'tau_s'),
                     ((-5.0, 5.0), (60.0, 30000.0)), (0.5, 600.0), ('motor', 'front_bearing'),
                     ('motor_gap',)),
                Form('node', NODE_TERMS + ('tau_s',), ((-5.0, 5.0),) * 4 + ((60.0, 30000.0),),
                     (0.0, 0.5, 0.0, 0.0, 600.0), ('motor', 'front_bearing'),
                     ('motor_gap', 'motor'), every=True)),
               'warm_up'),
    EffectSpec('friction_temperature', ('coeff_per_k',), ((-0.05, 0.2),), (0.03,), 'scale',
               'friction heat falls as the lubricant warms',
               (Form('saturating', ('coeff_per_k', 'decay_per_k'),
                     ((-0.05, 0.2), (0.0, DECAY_MAX_PER_K)), (0.03, 0.0)),
                Form('lagged', ('coeff_per_k', 'tau_s'), ((-0.05, 0.2), (60.0, 7200.0)),
                     (0.03, 600.0)))),
    EffectSpec('structure_growth', ('coeff_um_per_m', 'tau_s'),
               ((-100.0, 100.0), (60.0, 30000.0)), (15.0, 3600.0), 'output',
               'bed and slide growth, a deviation linear in position',
               (Form('driven', tuple(f'{c}_{u}' for c in STRUCTURE_SENSORS
                                     for u in STRUCTURE_TERMS) + ('tau_s',),
                     ((-50.0, 50.0), (-20.0, 20.0), (-50.0, 50.0)) * 2 + ((1.0, 30000.0),),
                     (0.0, 0.0, 0.0, 5.0, 1.0, 0.0, 600.0), STRUCTURE_SENSORS,
                     STRUCTURE_SENSORS),),
               'warm_up'),
    EffectSpec('unexplained_source', ('start_m', 'step_m'), ((0.0, 20.0), (0.01, 2.0)),
               (0.0, 0.1), 'heat',
               'non-parametric extra heat along the screw, from the residual',
               (Form('switched', ('start_m', 'step_m', 'on_s'),
                     ((0.0, 20.0), (0.01, 2.0), (0.0, SOURCE_ON_MAX_S)), (0.0, 0.1, 0.0)),)),
)}


def form_name(name: str, params: Mapping[str, float]) -> str:
    """Name of the form of effect ``name`` that ``params`` are."""
    return REGISTRY[name].form_of(params).name


def check_effects(effects: Mapping[str, Mapping[str, float]], where: str = 'effects'
                  ) -> None:
    """Raise :class:`ParameterError` for an unknown effect, form or parameter, or off bounds."""
    for name, params in effects.items():
        spec = REGISTRY.get(name)
        if spec is None:
            raise ParameterError(f'{where}.{name}: unknown effect (known: '
                                 f'{", ".join(REGISTRY)})')
        try:
            form = spec.form_of(params)
        except ParameterError as exc:
            raise ParameterError(f'{where}.{name}.{exc}') from None
        for key, (lo, hi) in zip(form.params, form.bounds):
            if not lo <= params[key] <= hi:  # NaN too
                raise ParameterError(f'{where}.{name}.{key} = {params[key]:g} is outside the '
                                     f'plausible {lo:g}..{hi:g} (the range the loop fits)')
