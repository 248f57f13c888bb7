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
Plant simulator: synthetic measured data sets for tests and benchmarks.

The plant is the core model (Eqs 18-32) on a finer grid and a smaller step
than the model under test, plus injected effects (the library's, and
``hot_spot``, an effect the library does not know), with the measurement
chain of the data contract: bearing and nut sensors on 1 Hz with Gaussian
noise and quantisation, ambient sensors, one sensor dropout, joint states at
5 Hz and interferometer sweeps with noise. The machine starts cold at a
random ambient. Nothing of the truth is written into the data set.

Injected parameters must be plausible (:func:`check_injected`): a library
effect's within its ``EffectSpec.bounds`` (the range the loop fits: a drift
of 5 degC/h is 17 K over a 3.5-h run, beyond any workshop), a hot spot on the
screw ``[0, screw.length_m]`` with a width up to the screw's length and at
most the library's largest extra heat (``motor_heat``'s 50 W, six times
the largest source: the nut's 606 W/m^2 of Table 3 over its 0.014 m^2).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.effect_specs import check_effects, REGISTRY
from ballscrew_thermal.core.effects import Activity, simulate_effects
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import Condition, MachineModel

FloatArray = npt.NDArray[np.float64]

#: Effects only the plant knows, with their parameters and defaults.
UNDECLARED = {'hot_spot': {'s_m': 1.0, 'width_m': 0.04, 'power_w': 6.0}}
EPOCH_S = 1767254400.0


@dataclasses.dataclass(frozen=True)
class PlantSettings:
    """Measurement chain and numerics of the plant."""

    dx_m: float = 0.001
    dt_s: float = 10.0
    rest_s: float = 1800.0           #: idle after the condition (cool-down)
    joint_rate_hz: float = 5.0
    sensor_rate_hz: float = 1.0
    sweep_every_s: float = 600.0
    targets_m: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 0.8, 17), 3))
    noise_c: float = 0.03
    quantum_c: float = 0.1
    deviation_noise_um: float = 0.5
    dropout: tuple[str, float] = ('rear_bearing', 600.0)  #: sensor, duration [s]


def parse_effects(text: str) -> dict[str, dict[str, float]]:
    """
    Parse ``NAME[:k=v:k=v],NAME...`` into effect parameters (defaults filled).

    Example: ``sensor_lag:tau_s=600,motor_heat``.
    """
    out: dict[str, dict[str, float]] = {}
    for item in filter(None, (p.strip() for p in text.split(','))):
        name, *pairs = item.split(':')
        if name in REGISTRY:
            spec = REGISTRY[name]
            params = dict(zip(spec.params, spec.default))
        elif name in UNDECLARED:
            params = dict(UNDECLARED[name])
        else:
            raise ParameterError(f'--effects: unknown effect {name!r} (known: '
                                 f'{", ".join(list(REGISTRY) + list(UNDECLARED))})')
        if name == 'unexplained_source':
            raise ParameterError('--effects: unexplained_source is what the loop estimates; '
                                 'inject hot_spot instead')
        for pair in pairs:
            key, _, val = pair.partition('=')
            if key not in params:
                raise ParameterError(f'--effects: {name} has no parameter {key!r} (known: '
                                     f'{", ".join(params)})')
            try:
                params[key] = float(val)
            except ValueError:
                raise ParameterError(f'--effects: {name}.{key}: {val!r} is not a number'
                                     ) from None
        out[name] = params
    return out


def check_injected(machine: MachineModel, effects: Mapping[str, Mapping[str, float]],
                   where: str = '--effects') -> None:
    """Raise :class:`ParameterError` for an injected effect that is unknown or not plausible."""
    check_effects({k: v for k, v in effects.items() if k in REGISTRY}, where)
    length = machine.screw.length_m
    p_lo, p_hi = REGISTRY['motor_heat'].bounds[0]
    bounds = {  # hot_spot, the effect in no list
        's_m': (0.0, length, f'the screw 0..{length:g} m (screw.length_m)'),
        'width_m': (1e-6, length, f'1e-06..{length:g} m (up to the screw length)'),
        'power_w': (p_lo, p_hi, f'{p_lo:g}..{p_hi:g} W (as motor_heat.power_w)')}
    for key, value in effects.get('hot_spot', {}).items():
        if key in bounds and not bounds[key][0] <= value <= bounds[key][1]:  # NaN too
            raise ParameterError(f'{where}.hot_spot.{key} = {value:g} is outside '
                                 f'{bounds[key][2]}')


def _hot_spot(trajectory: Trajectory, p: Mapping[str, float]
              ) -> Callable[[FloatArray], Callable[[float, float], FloatArray]]:
    """Heat of ``power_w`` spread uniformly over ``s_m +- width_m / 2`` while running."""
    motion = Activity(trajectory, 1e-6)

    def factory(faces: FloatArray) -> Callable[[float, float], FloatArray]:
        lo, hi = p['s_m'] - 0.5 * p['width_m'], p['s_m'] + 0.5 * p['width_m']
        w = np.clip(faces[1:], lo, hi) - np.clip(faces[:-1], lo, hi)
        w = p['power_w'] * w / w.sum()
        return lambda ta, tb: w * float(motion.mean(ta, tb))

    return factory


def run_plant(machine: MachineModel, condition: Condition,
              effects: Mapping[str, Mapping[str, float]] | None = None, *, seed: int = 0,
              settings: PlantSettings = PlantSettings()) -> dict[str, Any]:
    """
    Simulate one data set; returns the keyword arguments of ``write_dataset``.

    ``machine.boundary`` holds the true x1..x4; ``effects`` the injected
    effects (library names or ``hot_spot``).
    """
    rng = np.random.default_rng(seed)
    effects = dict(effects or {})
    known = {k: v for k, v in effects.items() if k in REGISTRY}
    check_injected(machine, effects)
    ambient0 = machine.ambient_c + float(rng.uniform(-2.0, 2.0))
    truth = dataclasses.replace(condition.apply(machine), effects=known, ambient_c=ambient0,
                                initial_c=None)
    traj = Trajectory.from_condition(condition)
    t_end = traj.end_s + settings.rest_s
    traj = Trajectory(np.r_[traj.t_s, t_end], np.r_[traj.x_m, traj.x_m[-1]])
    extra = _hot_spot(traj, effects['hot_spot']) if 'hot_spot' in effects else None
    t_s = np.arange(0.0, t_end + 1e-9, 1.0 / settings.sensor_rate_hz)
    names = ('front_bearing', 'rear_bearing', 'nut')
    sweep_t = np.arange(0.0, t_end + 1e-9, settings.sweep_every_s)
    targets = np.array(settings.targets_m)
    readings, dev = simulate_effects(truth, traj, {k: t_s for k in names}, sweep_t, targets,
                                     dx_m=settings.dx_m, dt_s=settings.dt_s, extra=extra)
    # the ambient sensors read the room; an ambient_drift is air they do not see
    readings['ambient_1'] = np.full(t_s.size, ambient0)
    readings['ambient_2'] = np.full(t_s.size, ambient0)
    temps = {}
    drop_name, drop_s = settings.dropout
    drop_at = float(rng.uniform(0.2, 0.7) * t_end)
    for name, values in readings.items():
        noisy = values + rng.normal(0.0, settings.noise_c, values.size)
        if settings.quantum_c > 0.0:
            noisy = np.round(noisy / settings.quantum_c) * settings.quantum_c
        keep = np.ones(t_s.size, dtype=bool)
        if name == drop_name:
            keep = (t_s < drop_at) | (t_s >= drop_at + drop_s)
        var = settings.noise_c ** 2 + settings.quantum_c ** 2 / 12.0
        temps[name] = (EPOCH_S + t_s[keep], noisy[keep], np.full(int(keep.sum()), var))
    jt = np.arange(0.0, t_end + 1e-9, 1.0 / settings.joint_rate_hz)
    dev = dev + rng.normal(0.0, settings.deviation_noise_um, dev.shape)
    sweeps = (np.repeat(EPOCH_S + sweep_t, targets.size), np.tile(targets, sweep_t.size),
              dev.ravel())
    return {'joint_stamp_s': EPOCH_S + jt, 'position_m': traj.position_m(jt),
            'velocity_m_per_s': traj.speed_m_per_s(jt), 'temperatures': temps,
            'sweeps': sweeps,
            'description': f'plant simulation of condition {condition.name} (seed {seed})'}
