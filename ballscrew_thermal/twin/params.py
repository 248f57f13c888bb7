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

"""Parameters of the twin (the ``thermal_model`` node's ROS parameters), without ROS."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, TYPE_CHECKING

import numpy as np

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.observer import MODES as OBSERVER_MODES
from ballscrew_thermal.core.params import (
    CELL_SIZE_M, default_config, DEFAULT_MACHINE_FILE, from_mapping, option, quantity,
    shipped_config_dir)
from ballscrew_thermal.core.response import TRAVEL_MARGIN_M
from ballscrew_thermal.core.solver import SOLVERS
from ballscrew_thermal.io.dataset import KNOWN_SENSORS

if TYPE_CHECKING:
    from collections.abc import Mapping

    import numpy.typing as npt

    FloatArray = npt.NDArray[np.float64]

#: Parameters that may change while the node runs (the others fix the model or topics).
DYNAMIC_PARAMS = frozenset({
    'publish_rate_hz', 'profile_rate_hz', 'min_step_s', 'min_temperature_c', 'max_temperature_c',
    'travel_margin_m', 'joint_stale_s', 'temperature_stale_s', 'max_gap_s',
    'max_backward_jump_s', 'max_forward_jump_s', 'checkpoint_max_age_s', 'restart_bridge_s',
    'reference_position_m', 'log_period_s', 'max_offset_m', 'max_offset_rate_m_per_s',
    'monitor_window_s', 'monitor_hold_s', 'monitor_nis', 'machine_file'})


def machine_path(name: str) -> str | None:
    """
    Return the machine file a ``machine_file`` parameter names (None: the package's default).

    A path is taken as it is (relative to the working directory); a bare
    file name that is not there is looked up among the package's config
    files (``example_y_axis.yaml``), since a node started by ``ros2 run`` or
    a launch file has no predictable working directory; one in neither place
    is an error that names both.
    """
    if not name:
        return None
    path = Path(name)
    if path.exists() or path.name != name:
        return name
    shipped = shipped_config_dir() / name
    if not shipped.is_file():
        raise ParameterError(f'{name}: no such file (looked for {path.absolute()} and in '
                             f'{shipped.parent})')
    return str(shipped)


def machine_file_path(name: str) -> Path:
    """Return the absolute path of the machine file a ``machine_file`` parameter names."""
    return Path(machine_path(name) or default_config(DEFAULT_MACHINE_FILE)).resolve()


@dataclass(frozen=True)
class TwinParams:
    """Parameters of the ``thermal_model`` node (one ROS parameter per field)."""

    machine_file: str = option("machine parameter file ('' = the package's DK-1200 X axis)", '')
    solver: str = option("FDM solver: 'implicit' or 'explicit'", 'implicit')
    dx_m: float = quantity(**CELL_SIZE_M, default=0.001)
    dt_s: float = quantity('s', 1e-3, 3600.0, 'largest model time step', default=60.0)
    theta: float = quantity('1', 0.5, 1.0, 'implicitness (0.5 Crank-Nicolson, 1 backward Euler)',
                            default=0.5)
    joint_name: str = option('name of the axis joint in JointState.name', 'x')
    sensors: tuple[str, ...] = option('temperature sensors to subscribe to', KNOWN_SENSORS)
    ambient_sensors: tuple[str, ...] = option(
        'sensors whose mean is the boundary (ambient) temperature', ('ambient_1', 'ambient_2'))
    joint_topic: str = option('axis JointState topic', '/axis/joint_states')
    temperature_prefix: str = option('prefix of the temperature topics (+ sensor name)',
                                     '/axis/temperature/')
    output_prefix: str = option('prefix of the output topics', '/axis/thermal/')
    publish_rate_hz: float = quantity(
        'Hz', 0.01, 1000.0, 'rate of the periodic outputs but the profiles (wall clock)',
        default=10.0)
    profile_rate_hz: float = quantity(
        'Hz', 0.01, 1000.0, 'rate of the temperature and growth profiles: one every '
        'round(publish_rate_hz / profile_rate_hz) outputs, at least one per output',
        default=1.0)
    min_step_s: float = quantity(
        's', 0.0, 3600.0, 'stamp time gathered before the model advances (publications in '
        'between repeat the last state; the offset follows every position)', default=1.0)
    offset_on_joint_state: bool = option('publish the offset on every JointState', True)
    min_temperature_c: float = quantity('degC', -273.15, 1000.0,
                                        'lowest plausible sensor temperature', default=-50.0)
    max_temperature_c: float = quantity('degC', -273.15, 1000.0,
                                        'highest plausible sensor temperature', default=200.0)
    travel_margin_m: float = quantity('m', 0.0, 1.0, 'tolerance on positions outside the travel',
                                      default=TRAVEL_MARGIN_M)
    joint_stale_s: float = quantity('s', 0.01, 3600.0, 'joint states older than this are stale',
                                    default=1.0)
    temperature_stale_s: float = quantity('s', 0.01, 86400.0,
                                          'temperatures older than this are stale', default=5.0)
    max_gap_s: float = quantity('s', 0.01, 86400.0,
                                'longer gaps between axis samples: the nut rests', default=5.0)
    max_backward_jump_s: float = quantity(
        's', 0.0, 86400.0, 'a stamp further back than this resets the model', default=1.0)
    max_forward_jump_s: float = quantity(
        's', 1.0, 3.2e7, 'a stamp further ahead than this resets the model', default=604800.0)
    checkpoint_file: str = option(
        "checkpoint file ('' = $ROS_HOME/ballscrew_thermal/<node>.checkpoint.npz)", '')
    checkpoint_period_s: float = quantity(
        's', 0.0, 86400.0, 'wall-clock period of checkpoints (0 = only on shutdown)',
        default=60.0)
    checkpoint_max_age_s: float = quantity(
        's', 0.0, 3.2e7, 'a checkpoint older than this (in stamp time) is not restored',
        default=3600.0)
    restore_checkpoint: bool = option('restore the checkpoint on start when it fits', True)
    restart_bridge_s: float = quantity(
        's', 0.0, 3600.0, 'a restart at most this long after the checkpoint takes the nut '
        'straight on to its new position (longer: the nut rests over the downtime)',
        default=30.0)
    reference_position_m: float = quantity(
        'm', -20.0, 20.0, 'axis position x of the reference of the linear compensation',
        default=0.0)
    log_period_s: float = quantity('s', 0.0, 3600.0,
                                   'at most one log line per input and reason this often',
                                   default=5.0)
    max_offset_m: float = quantity('m', 1e-6, 0.01,
                                   'largest offset magnitude published (larger: clamped)',
                                   default=300e-6)
    max_offset_rate_m_per_s: float = quantity(
        'm/s', 1e-9, 0.01, 'largest change of the published offset per stamp second '
        '(slew limit; includes the change from axis motion)', default=50e-6)
    observer: str = option(
        "Kalman filter on the bearing and nut sensors: 'off', 'state' (the field) or "
        "'state+fluxes' (and the three boundary fluxes)", 'state', false_is='off')
    monitor_window_s: float = quantity('s', 10.0, 86400.0,
                                       'window of the residual monitor', default=600.0)
    monitor_hold_s: float = quantity(
        's', 0.0, 86400.0, 'a window mean NIS above monitor_nis this long is flagged',
        default=300.0)
    monitor_nis: float = quantity('1', 1.0, 1e6, 'window mean NIS above which a sensor is '
                                  'inconsistent (1: consistent)', default=4.0)
    buffer_dir: str = option(
        'directory of the rolling bag of the inputs and of the data sets kept from it when '
        "the residual monitor flags ('' = none)", '')
    buffer_keep_s: float = quantity('s', 60.0, 604800.0,
                                    'stamp seconds of inputs the rolling bag keeps',
                                    default=14400.0)
    lean_spin: bool = option("spin with the package's lean loop (one wait set, about half "
                             "the CPU of rclpy's executor); false: SingleThreadedExecutor", True)

    def __post_init__(self) -> None:
        """Check the non-numeric fields."""
        if self.solver not in SOLVERS:
            raise ParameterError(f"solver: '{self.solver}' is not one of {', '.join(SOLVERS)}")
        for name in ('sensors', 'ambient_sensors'):
            value = getattr(self, name)
            if not isinstance(value, (list, tuple)):
                raise ParameterError(f'{name}: expected a list of sensor names, got {value!r}')
            value = tuple(value)
            bad = [s for s in value if not s or not isinstance(s, str) or '/' in s]
            if bad:
                raise ParameterError(f'{name}: {bad[0]!r} is not a sensor name')
            object.__setattr__(self, name, value)
        missing = [s for s in self.ambient_sensors if s not in self.sensors]
        if missing:
            raise ParameterError(f'ambient_sensors: {missing[0]!r} is not in sensors')
        if self.observer not in OBSERVER_MODES:
            raise ParameterError(f'observer: {self.observer!r} is not one of '
                                 f"{', '.join(OBSERVER_MODES)}")
        if not self.joint_name:
            raise ParameterError('joint_name: must not be empty')
        for name in ('joint_topic', 'temperature_prefix', 'output_prefix'):
            if not getattr(self, name):
                raise ParameterError(f'{name}: must not be empty')
        if self.min_temperature_c >= self.max_temperature_c:
            raise ParameterError('min_temperature_c: must be below max_temperature_c')

    @classmethod
    def from_values(cls, values: Mapping[str, Any], where: str) -> TwinParams:
        """Build and validate from a mapping; errors name ``where`` and the key."""
        return from_mapping(cls, values, where)

    def topic(self, name: str) -> str:
        """Output topic ``name`` under ``output_prefix``."""
        return self.output_prefix.rstrip('/') + '/' + name
