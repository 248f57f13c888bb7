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

"""The twin's thermal state on disk: written atomically, read back with its fingerprint."""

from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import json
import os
from pathlib import Path
import tempfile
from typing import Any, TYPE_CHECKING

import numpy as np

from ballscrew_thermal.core.params import machine_to_mapping
from ballscrew_thermal.core.solver import ScrewModel

if TYPE_CHECKING:
    from collections.abc import Mapping

    import numpy.typing as npt

    FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Checkpoint:
    """Thermal state saved to disk."""

    time_s: float                   #: model time (stamp clock) [s]
    x_m: float                      #: axis position at that time [m]
    temperature_c: FloatArray       #: per cell [degC]
    fingerprint: str                #: configuration the state belongs to
    saved_wall_s: float             #: wall-clock time of saving [s]
    #: state of the machine file's effects (``LiveEffects.state``; {} without effects)
    effects: Mapping[str, Any] = field(default_factory=dict)
    #: the observer's carried state (``Observer.state``; {} without an observer)
    observer: Mapping[str, Any] = field(default_factory=dict)


def model_fingerprint(model: ScrewModel) -> str:
    """Hash of everything a saved state depends on (machine, grid, solver)."""
    text = repr((sorted(machine_to_mapping(model.machine).items()), model.solver,
                 model.theta, model.s_m.size, model.dx_m))
    return hashlib.sha256(text.encode('utf8')).hexdigest()[:16]


def default_checkpoint_path(node_name: str) -> Path:
    """``$ROS_HOME/ballscrew_thermal/<node>.checkpoint.npz`` (ROS_HOME: ~/.ros)."""
    home = os.environ.get('ROS_HOME') or os.path.join(os.path.expanduser('~'), '.ros')
    return Path(home) / 'ballscrew_thermal' / f'{node_name}.checkpoint.npz'


def save_checkpoint(path: str | os.PathLike[str], checkpoint: Checkpoint) -> None:
    """Write a checkpoint atomically (temporary file, fsync, rename)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{target.name}.', dir=target.parent)
    try:
        with os.fdopen(fd, 'wb') as stream:
            np.savez(stream, time_s=checkpoint.time_s, x_m=checkpoint.x_m,
                     temperature_c=checkpoint.temperature_c,
                     fingerprint=checkpoint.fingerprint, saved_wall_s=checkpoint.saved_wall_s,
                     effects_json=json.dumps(checkpoint.effects),
                     observer_json=json.dumps(checkpoint.observer))
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """
    Read a checkpoint.

    Raises
    ------
    FileNotFoundError
        There is none.
    ValueError
        The file is not a checkpoint (the message names it).

    """
    target = Path(path)
    try:
        with np.load(target, allow_pickle=False) as data:
            effects = json.loads(str(data['effects_json'])) if 'effects_json' in data else {}
            observer = json.loads(str(data['observer_json'])) if 'observer_json' in data \
                else {}
            return Checkpoint(float(data['time_s']), float(data['x_m']),
                              np.array(data['temperature_c'], dtype=float),
                              str(data['fingerprint']), float(data['saved_wall_s']), effects,
                              observer)
    except FileNotFoundError:
        raise
    except Exception as err:  # numpy raises assorted errors on a bad file
        raise ValueError(f'{target}: not a thermal_model checkpoint ({err})') from None
