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
The plant of the duty-cycle simulator, without ROS.

:class:`Plant` plays a working condition (``ballscrew_thermal/config/working_conditions.yaml``,
paper Tables 4-5) as axis motion and runs the same core model as the twin
as the "machine": it yields the JointState samples (``joint_rate_hz`` in
simulated time) and the sensor temperatures (``temperature_rate_hz``) that a
real axis would publish, the modelled sensors (bearings, nut) from the
model plus Gaussian noise, the ambient sensors as the machine's ambient plus
noise. Sensors the plant does not model (motor, slide, beam) are refused.
:func:`axis_plants` makes one plant per axis of a multi-axis simulator
(``extra_joints``): each axis its own machine and screw, all on the same
condition, seed offset by the axis's place.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import (
    CELL_SIZE_M, check_condition, default_config, load_conditions, load_machine, option,
    quantity)
from ballscrew_thermal.core.solver import ScrewModel, SENSORS
from ballscrew_thermal.twin.params import machine_path

#: Sensors whose reading is the ambient temperature.
AMBIENT_SENSORS = ('ambient_1', 'ambient_2')
MODELLED_SENSORS = SENSORS + AMBIENT_SENSORS


@dataclass(frozen=True)
class SimParams:
    """Parameters of the ``duty_cycle_sim`` node (one ROS parameter per field)."""

    condition: str = option('working condition to play (a key of the conditions file)', '2')
    conditions_file: str = option("working-conditions file ('' = the package's Tables 4-5)", '')
    machine_file: str = option("machine parameter file ('' = the package's DK-1200 X axis)", '')
    time_scale: float = quantity('1', 0.001, 100000.0, 'simulated seconds per wall-clock second',
                                 default=1.0)
    publish_clock: bool = option('publish /clock (simulated time) for use_sim_time nodes', False)
    tick_rate_hz: float = quantity('Hz', 1.0, 1000.0,
                                   'wall-clock rate of publishing (and of /clock)', default=50.0)
    joint_rate_hz: float = quantity('Hz', 0.1, 10000.0, 'JointState rate in simulated time',
                                    default=10.0)
    temperature_rate_hz: float = quantity('Hz', 0.001, 1000.0,
                                          'temperature rate per sensor in simulated time',
                                          default=1.0)
    noise_std_c: float = quantity('degC', 0.0, 10.0, 'standard deviation of the sensor noise',
                                  default=0.05)
    seed: int = option('seed of the noise', 0)
    joint_name: str = option('name of the axis joint in JointState.name', 'x')
    sensors: tuple[str, ...] = option('sensors to publish', MODELLED_SENSORS)
    joint_topic: str = option('axis JointState topic', '/axis/joint_states')
    temperature_prefix: str = option('prefix of the temperature topics (+ sensor name)',
                                     '/axis/temperature/')
    start_time_s: float = quantity('s', 0.0, 1e10,
                                   'stamp of the start of the condition (0 = wall clock now)',
                                   default=0.0)
    on_end: str = option("at the end of the condition: 'exit' or 'hold' (rest, keep publishing)",
                         'exit')
    linger_s: float = quantity('s', 0.0, 3600.0, 'wall-clock wait between the end and exiting',
                               default=1.0)
    wait_for_subscribers: int = option(
        'start the condition once the JointState topic has this many subscribers', 0)
    solver: str = option("plant FDM solver: 'implicit' or 'explicit'", 'implicit')
    dx_m: float = quantity(**{**CELL_SIZE_M, 'doc': 'plant cell size'}, default=0.001)
    dt_s: float = quantity('s', 1e-3, 3600.0, 'largest plant time step', default=60.0)
    extra_joints: tuple[str, ...] = option(
        'further joints moved in the same JointState as joint_name, each on a screw of its own '
        '(quote YAML booleans such as y)', ())
    extra_machine_files: tuple[str, ...] = option(
        "machine file of each extra joint ('' = the package's DK-1200 X axis)", ())
    extra_temperature_prefixes: tuple[str, ...] = option(
        'temperature topic prefix of each extra joint', ())

    def __post_init__(self) -> None:
        """Check the non-numeric fields."""
        if self.on_end not in ('exit', 'hold'):
            raise ParameterError(f"on_end: '{self.on_end}' is not one of exit, hold")
        sensors = tuple(self.sensors)
        unknown = [s for s in sensors if s not in MODELLED_SENSORS]
        if unknown:
            raise ParameterError(f'sensors: {unknown[0]!r} is not modelled by the plant '
                                 f'(modelled: {", ".join(MODELLED_SENSORS)})')
        object.__setattr__(self, 'sensors', sensors)
        for name in ('extra_joints', 'extra_machine_files', 'extra_temperature_prefixes'):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        joints = (self.joint_name, *self.extra_joints)
        if len(set(joints)) < len(joints) or not all(joints):
            raise ParameterError(f'extra_joints: {list(self.extra_joints)} must be distinct, '
                                 f'non-empty and other than joint_name {self.joint_name!r}')
        for name in ('extra_machine_files', 'extra_temperature_prefixes'):
            if len(getattr(self, name)) != len(self.extra_joints):
                raise ParameterError(f'{name}: one per extra joint {list(self.extra_joints)}, '
                                     f'got {list(getattr(self, name))}')
        for name in ('seed', 'wait_for_subscribers'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ParameterError(f'{name}: expected an integer >= 0, got {value!r}')


class JointSample(NamedTuple):
    """One axis sample: stamp [s], position x [m], velocity [m/s]."""

    stamp_s: float
    x_m: float
    velocity_m_per_s: float


class TemperatureSample(NamedTuple):
    """One sensor reading: stamp [s], sensor, temperature [degC], variance [degC^2]."""

    stamp_s: float
    sensor: str
    temperature_c: float
    variance_c2: float


class Plant:
    """
    A working condition played on the core model, sample by sample.

    Parameters
    ----------
    params
        Validated simulator parameters.
    start_s
        Stamp of the start of the condition [s].

    """

    def __init__(self, params: SimParams, start_s: float) -> None:
        self.params = params
        conditions_file = params.conditions_file or str(default_config('working_conditions.yaml'))
        conditions = load_conditions(conditions_file)
        if params.condition not in conditions:
            raise ParameterError(f'{conditions_file}: conditions.{params.condition}: no such '
                                 f'condition (known: {", ".join(conditions)})')
        self.condition = conditions[params.condition]
        machine = load_machine(machine_path(params.machine_file))
        check_condition(self.condition, machine, f'{conditions_file}: ')
        self.machine = self.condition.apply(machine)
        self.start_s = float(start_s)
        self.end_s = self.start_s + self.condition.duration_s
        self.trajectory = Trajectory.from_condition(self.condition, start_s=self.start_s)
        self.model = ScrewModel(self.machine, solver=params.solver, dx_m=params.dx_m,
                                dt_s=params.dt_s)
        self.model.reset(time_s=self.start_s)
        self._rng = np.random.default_rng(params.seed)
        self._joint_k = 0
        self._temp_k = 0
        self.finished = False

    def rebase(self, start_s: float) -> None:
        """Move the start of the condition to ``start_s`` (before any sample was taken)."""
        self.start_s = float(start_s)
        self.end_s = self.start_s + self.condition.duration_s
        self.trajectory = Trajectory.from_condition(self.condition, start_s=self.start_s)
        self.model.reset(time_s=self.start_s)

    def _times(self, k0: int, rate_hz: float, until_s: float) -> np.ndarray:
        """Sample times start + k / rate for k >= k0 up to until_s."""
        k1 = int(math.floor((until_s - self.start_s) * rate_hz + 1e-9))
        return self.start_s + np.arange(k0, k1 + 1) / rate_hz

    def samples_until(self, t_s: float) -> list[JointSample | TemperatureSample]:
        """Every sample with a stamp up to ``t_s`` not given before, in stamp order."""
        p = self.params
        until = t_s if p.on_end == 'hold' else min(t_s, self.end_s)
        joints = self._times(self._joint_k, p.joint_rate_hz, until)
        temps = self._times(self._temp_k, p.temperature_rate_hz, until)
        self._joint_k += joints.size
        self._temp_k += temps.size
        if p.on_end == 'exit' and t_s >= self.end_s and not self.finished:
            self.finished = True
            if not joints.size or joints[-1] < self.end_s:
                joints = np.append(joints, self.end_s)
        x = self.trajectory.position_m(joints)
        v = self.trajectory.speed_m_per_s(joints)
        out: list[JointSample | TemperatureSample] = [
            JointSample(float(t), float(xx), float(vv)) for t, xx, vv in zip(joints, x, v)]
        for t in temps:
            out.extend(self._readings(float(t)))
        out.sort(key=lambda s: s[0])
        return out

    def _readings(self, t_s: float) -> list[TemperatureSample]:
        self.model.advance(self.trajectory, t_s)
        truth = self.model.sensors_c(float(self.trajectory.position_m(t_s)))
        std = self.params.noise_std_c
        out = []
        for sensor in self.params.sensors:
            value = truth.get(sensor, self.machine.ambient_c)
            if std > 0.0:
                value += float(self._rng.normal(0.0, std))
            out.append(TemperatureSample(t_s, sensor, value, std * std))
        return out


def axis_plants(params: SimParams, start_s: float) -> list[tuple[str, str, Plant]]:
    """Return (joint, temperature prefix, plant) of every axis: joint_name, then the extras."""
    axes = [(params.joint_name, params.temperature_prefix, Plant(params, start_s))]
    for k, (joint, machine, prefix) in enumerate(zip(
            params.extra_joints, params.extra_machine_files, params.extra_temperature_prefixes)):
        axis = dataclasses.replace(params, joint_name=joint, machine_file=machine,
                                   temperature_prefix=prefix, seed=params.seed + k + 1,
                                   extra_joints=(), extra_machine_files=(),
                                   extra_temperature_prefixes=())
        axes.append((joint, prefix, Plant(axis, start_s)))
    return axes
