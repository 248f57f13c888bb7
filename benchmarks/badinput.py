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
Every malformed input the package is promised to survive, tried, and what it got.

:func:`run_bad_inputs` builds each malformed input the twin, the bag reader,
the data-set reader and the parameter readers are required to survive (NaN,
out-of-range and misaddressed messages, damaged bags, broken data sets and
parameter files) in a scratch directory, hands it to the
part of the package that reads it (the :class:`~ballscrew_thermal.twin.twin.Twin`
message handlers, the bag reader, the data-set reader, the parameter
readers) and records what came back: the error message, or the rejection
reason and the ``/diagnostics`` entry. Each case also checks that nothing
already recorded was lost: the files it read are unchanged byte for byte,
or the twin's state and counters of good input are as before and the next
good message is accepted.

The table in ``docs/reliability.md`` is :func:`markdown_table` of these rows
(``python -m benchmarks.stress --bad-input-table``), so it cannot drift from
the code; ``test/reliability/test_bad_input.py`` asserts every row.
No rclpy: runs anywhere.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
import tempfile
from typing import Any, Callable, NamedTuple

import numpy as np
import yaml

from ballscrew_thermal.core.errors import ThermalModelError
from ballscrew_thermal.core.params import default_config, load_conditions, load_machine
from ballscrew_thermal.io.bag import BagReader, jazzy_typestore, read_bag
from ballscrew_thermal.io.dataset import KNOWN_SENSORS, load_dataset, write_dataset
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.twin.health import JOINT_INPUT
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

T0 = 1.7e9


class BadInputRow(NamedTuple):
    """One malformed input and what it got."""

    group: str          #: 'message', 'bag', 'data set' or 'config'
    what: str           #: the malformed input
    handler: str        #: what read it
    outcome: str        #: 'rejected', 'handled' or 'refused'
    got: str            #: the message text or diagnostics entry
    kept: bool          #: nothing already recorded was lost

    @property
    def clear(self) -> bool:
        """Return whether the outcome names what is wrong (a message, no traceback)."""
        return bool(self.got) and 'Traceback' not in self.got


# -- messages into the twin ----------------------------------------------------------------


class _Messages:
    """CDR bytes of the input messages (rosbags typestore, exact wire format)."""

    def __init__(self) -> None:
        self.typestore = jazzy_typestore()
        self.kit = messages.rosbags_kit(self.typestore)

    def joint(self, t_s: float, names: list[str], position: list[float],
              velocity: list[float] | None = None) -> bytes:
        kit = self.kit
        msg = kit.new(messages.JOINT_STATE, header=messages.header(kit, t_s), name=names,
                      position=kit.floats(position),
                      velocity=kit.floats(position if velocity is None else velocity),
                      effort=kit.floats([]))
        return bytes(self.typestore.serialize_cdr(msg, messages.JOINT_STATE))

    def temperature(self, t_s: float, frame_id: str, value_c: float) -> bytes:
        msg = messages.temperature(self.kit, t_s, frame_id, value_c)
        return bytes(self.typestore.serialize_cdr(msg, messages.TEMPERATURE))


def _twin_state(twin: Twin) -> tuple[Any, ...]:
    health = {name: (h.accepted, h.last_value, h.last_stamp_s)
              for name, h in twin.inputs.items()}
    return (twin.model.time_s, twin.model.temperature_c.tobytes(), twin.resets,
            sorted(health.items()))


def _message_cases(cdr: _Messages) -> list[tuple[str, str, Callable[[Twin], Any]]]:
    """Return (what, input name, feed(twin) -> Verdict) of every malformed message."""
    t = T0 + 10.0

    def temp(value: float, frame: str = 'nut', stamp: float = t) -> Callable[[Twin], Any]:
        return lambda twin: twin.on_temperature_cdr('nut', cdr.temperature(stamp, frame, value),
                                                    stamp)

    def joint(names: list[str], position: list[float], stamp: float = t,
              velocity: list[float] | None = None) -> Callable[[Twin], Any]:
        return lambda twin: twin.on_joint_state_cdr(cdr.joint(stamp, names, position, velocity),
                                                    stamp)

    return [
        ('temperature NaN', 'nut', temp(math.nan)),
        ('temperature +inf', 'nut', temp(math.inf)),
        ('temperature -inf', 'nut', temp(-math.inf)),
        ('temperature -300 degC', 'nut', temp(-300.0)),
        ('temperature 5000 degC', 'nut', temp(5000.0)),
        ("temperature with unknown frame_id 'spindle'", 'nut', temp(25.0, frame='spindle')),
        ('temperature stamp 0.5 s backwards', 'nut', temp(25.0, stamp=T0 + 4.5)),
        ('temperature stamp repeated', 'nut', temp(25.0, stamp=T0 + 5.0)),
        ('JointState with empty arrays', JOINT_INPUT, joint([], [])),
        ("JointState name ['x'], position []", JOINT_INPUT, joint(['x'], [], velocity=[])),
        ("JointState name ['a', 'x'], position [0.1]", JOINT_INPUT,
         joint(['a', 'x'], [0.1], velocity=[])),
        ("JointState of unknown joint 'y'", JOINT_INPUT, joint(['y'], [0.3])),
        ('JointState position NaN', JOINT_INPUT, joint(['x'], [math.nan])),
        ('JointState position 2 m (outside the 0.8 m travel)', JOINT_INPUT, joint(['x'], [2.0])),
        ('JointState stamp 0.5 s backwards', JOINT_INPUT, joint(['x'], [0.3], stamp=T0 + 4.5)),
        ('JointState stamp repeated', JOINT_INPUT, joint(['x'], [0.3], stamp=T0 + 5.0)),
        ('12 random bytes as JointState', JOINT_INPUT,
         lambda twin: twin.on_joint_state_cdr(bytes(range(7, 19)), t)),
        ('empty message as Temperature', 'nut',
         lambda twin: twin.on_temperature_cdr('nut', b'', t)),
    ]


def _warm_twin(cdr: _Messages) -> Twin:
    """Twin that has accepted 5 s of good input (JointState 10 Hz, nut 1 Hz)."""
    twin = Twin(TwinParams(log_period_s=0.0), log=lambda level, text: None)
    for k in range(51):
        stamp = T0 + 0.1 * k
        twin.on_joint_state_cdr(cdr.joint(stamp, ['x'], [0.3 + 0.001 * k]), stamp)
        if k % 10 == 0:
            twin.on_temperature_cdr('nut', cdr.temperature(stamp, 'nut', 21.0), stamp)
    twin.update()
    twin.diagnostics(T0 + 5.0)  # report what came so far, so the next entry is the case's
    return twin


def _message_rows() -> list[BadInputRow]:
    cdr = _Messages()
    rows = []
    for what, name, feed in _message_cases(cdr):
        twin = _warm_twin(cdr)
        before = _twin_state(twin)
        verdict = feed(twin)
        after = _twin_state(twin)
        status = next(s for s in twin.diagnostics(T0 + 5.0) if s.name.endswith(f'input {name}'))
        good = (twin.on_joint_state_cdr(cdr.joint(T0 + 6.0, ['x'], [0.31]), T0 + 6.0)
                if name == JOINT_INPUT else
                twin.on_temperature_cdr('nut', cdr.temperature(T0 + 6.0, 'nut', 21.5), T0 + 6.0))
        level = ('OK', 'WARN', 'ERROR', 'STALE')[status.level]
        rows.append(BadInputRow(
            'message', what, f'Twin.on_{"joint_state" if name == JOINT_INPUT else "temperature"}'
            '_cdr', 'rejected' if not verdict.accepted else 'accepted',
            f'`rejected_{verdict.reason}`; /diagnostics {level} "{status.message}"',
            before == after and good.accepted))
    rows.append(_clock_jump_row(cdr))
    return rows


def _clock_jump_row(cdr: _Messages) -> BadInputRow:
    """Jump a stamp 1000 s back (a bag played in a loop): the model restarts, says so."""
    logs: list[str] = []
    twin = _warm_twin(cdr)
    twin._log_fn = lambda level, text: logs.append(f'{level}: {text}')
    accepted_before = twin.inputs[JOINT_INPUT].accepted
    verdict = twin.on_joint_state_cdr(cdr.joint(T0 - 1000.0, ['x'], [0.3]), T0)
    said = logs[-1] if logs else ''
    status = next(s for s in twin.diagnostics(T0 + 5.0) if s.name.endswith('model'))
    resets = dict(status.values)['resets']
    return BadInputRow(
        'message', 'JointState stamp 1000 s backwards (bag loop)', 'Twin.on_joint_state_cdr',
        'handled', f'log "{said}"; /diagnostics model resets={resets}',
        verdict.accepted and twin.inputs[JOINT_INPUT].accepted == accepted_before + 1)


# -- files ---------------------------------------------------------------------------------


def _tree_hash(root: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob('*') if p.is_file()):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _refusal(group: str, what: str, handler: str, root: Path,
             call: Callable[[], Any]) -> BadInputRow:
    """
    Run ``call``; it must leave ``root`` unchanged.

    A ThermalModelError is a refusal; a text returned says how the input
    was handled.
    """
    before = _tree_hash(root)
    try:
        result = call()
    except ThermalModelError as err:
        got, outcome = f'{type(err).__name__}: {err}', 'refused'
    except Exception as err:  # what the suite exists to catch
        got, outcome = f'Traceback-worthy {type(err).__name__}: {err}', 'crashed'
    else:
        got, outcome = (result, 'handled') if isinstance(result, str) else ('', 'accepted')
    got = got.replace(str(root.parent) + '/', '')
    return BadInputRow(group, what, handler, outcome, got, _tree_hash(root) == before)


def _small_dataset(path: Path, storage: str = 'mcap', position_scale: float = 1.0,
                   temperature_offset_c: float = 0.0) -> Path:
    """Write 20 s of data (a scale or offset writes them in other units)."""
    js = T0 + np.arange(200) * 0.1
    tt = T0 + np.arange(20) * 1.0
    return write_dataset(
        path, joint_stamp_s=js, position_m=position_scale * (0.4 + 0.3 * np.sin(js - T0)),
        temperatures={s: (tt, temperature_offset_c + 20.0 + 0.01 * np.arange(tt.size))
                      for s in KNOWN_SENSORS[:3]},
        sweeps=(np.r_[np.full(3, T0), np.full(3, T0 + 10.0)], np.tile([0.0, 0.4, 0.8], 2),
                np.array([3.1, 5.4, 7.0, 3.3, 5.6, 7.5])), storage=storage)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _file_rows(tmp: Path) -> list[BadInputRow]:
    rows = []
    for storage, suffix in (('mcap', 'MCAP'), ('sqlite3', 'sqlite3')):
        root = _small_dataset(tmp / f'truncated_{storage}', storage)
        (victim,) = (p for p in (root / 'bag').iterdir() if p.name != 'metadata.yaml')
        _truncate(victim)
        rows.append(_refusal('bag', f'truncated {suffix} bag', 'read_bag', root,
                             lambda bag=root / 'bag': list(read_bag(bag))))
    root = _small_dataset(tmp / 'damaged_mcap')
    (victim,) = (p for p in (root / 'bag').iterdir() if p.suffix == '.mcap')
    data = bytearray(victim.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = np.random.default_rng(3).bytes(64)
    victim.write_bytes(bytes(data))
    rows.append(_refusal('bag', 'MCAP bag with 64 random bytes in the middle', 'read_bag', root,
                         lambda bag=root / 'bag': list(read_bag(bag))))
    root = _small_dataset(tmp / 'no_metadata')
    (root / 'bag' / 'metadata.yaml').unlink()
    rows.append(_refusal('bag', 'bag with no metadata.yaml', 'BagReader', root,
                         lambda: BagReader(root / 'bag')))
    root = _small_dataset(tmp / 'no_deviation')
    (root / 'deviation.csv').unlink()
    rows.append(_refusal('data set', 'data set with no deviation.csv', 'load_dataset', root,
                         lambda: 'Dataset, deviation_measured False: ' + next(
                             n for n in load_dataset(root).notes if 'deviation.csv' in n)))
    csv_cases = [
        ('deviation.csv missing column deviation_um', 'stamp_s,target_m\n1,0\n'),
        ('deviation.csv row missing a value', 'stamp_s,target_m,deviation_um\n1,0,1\n1,0.1\n'),
        ('deviation.csv non-numeric value', 'stamp_s,target_m,deviation_um\n1,0,1\n1,0.1,abc\n'),
        ('deviation.csv duplicated sweep rows',
         'stamp_s,target_m,deviation_um\n1,0,1\n1,0.1,2\n1,0.0,3\n'),
    ]
    csv_cases.append(('deviation.csv sweep on another clock (stamp_s 1 for a bag at 1.7e9 s)',
                      'stamp_s,target_m,deviation_um\n1,0,1\n1,0.4,2\n'))
    for k, (what, text) in enumerate(csv_cases):
        root = _small_dataset(tmp / f'csv_{k}')
        (root / 'deviation.csv').write_text(text)
        rows.append(_refusal('data set', what, 'load_dataset', root,
                             lambda root=root: load_dataset(root)))
    from ballscrew_thermal.core.response import observations_from_dataset
    for what, name, change in (('axis positions in mm', 'in_mm', {'position_scale': 1e3}),
                               ('temperatures in K', 'in_kelvin',
                                {'temperature_offset_c': 273.15})):
        root = _small_dataset(tmp / name, **change)
        rows.append(_refusal('data set', what, 'observations_from_dataset', root,
                             lambda root=root: observations_from_dataset(load_dataset(root),
                                                                         load_machine())))
    return rows


def _edited_machine(tmp: Path, name: str, edit: Callable[[dict[str, Any]], None]) -> Path:
    data = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text(encoding='utf8'))
    edit(data)
    folder = tmp / name
    folder.mkdir()
    path = folder / 'machine.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def _params_file(tmp: Path, name: str, values: dict[str, Any]) -> Path:
    folder = tmp / name
    folder.mkdir()
    path = folder / 'thermal_model.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}))
    return path


def _load_twin_params(path: Path) -> Twin:
    from ballscrew_thermal.nodes.process import read_params_file

    params = TwinParams.from_values(read_params_file(path, 'thermal_model'), f'{path}: ')
    return Twin(params, source=f'{path}: ')


def _config_rows(tmp: Path) -> list[BadInputRow]:
    machine_edits: list[tuple[str, Callable[[dict[str, Any]], None]]] = [
        ('machine file missing key screw.diameter_m', lambda d: d['screw'].pop('diameter_m')),
        ("machine file wrong type screw.lead_m: 'twelve'",
         lambda d: d['screw'].__setitem__('lead_m', 'twelve')),
        ('machine file negative size screw.length_m: -1.8',
         lambda d: d['screw'].__setitem__('length_m', -1.8)),
    ]
    rows = []
    for k, (what, edit) in enumerate(machine_edits):
        path = _edited_machine(tmp, f'machine_{k}', edit)
        rows.append(_refusal('config', what, 'load_machine', path.parent,
                             lambda path=path: load_machine(path)))
    conditions = yaml.safe_load(default_config('working_conditions.yaml').read_text('utf8'))
    conditions['conditions']['2']['segments'][0].pop('duration_s')
    folder = tmp / 'conditions'
    folder.mkdir()
    path = folder / 'working_conditions.yaml'
    path.write_text(yaml.safe_dump(conditions))
    rows.append(_refusal('config', 'conditions file missing key duration_s',
                         'load_conditions', folder, lambda: load_conditions(path)))
    params_cases = [
        ('thermal_model params missing value (dx_m: null)', {'dx_m': None}),
        ("thermal_model params wrong type (dx_m: 'fine')", {'dx_m': 'fine'}),
        ('thermal_model params negative size (dx_m: -0.001)', {'dx_m': -0.001}),
        ('thermal_model params negative limit (max_offset_m: -1e-4)', {'max_offset_m': -1e-4}),
        ('thermal_model params unstable explicit step (explicit, dt_s: 60)',
         {'solver': 'explicit', 'dt_s': 60.0}),
    ]
    for k, (what, values) in enumerate(params_cases):
        path = _params_file(tmp, f'params_{k}', values)
        rows.append(_refusal('config', what, 'TwinParams / Twin', path.parent,
                             lambda path=path: _load_twin_params(path)))
    return rows


def run_bad_inputs(workdir: str | Path | None = None) -> list[BadInputRow]:
    """Try every malformed input; return one row per input (in a temporary dir by default)."""
    with tempfile.TemporaryDirectory(prefix='bad-input-') as scratch:
        tmp = Path(workdir) if workdir is not None else Path(scratch)
        return _message_rows() + _file_rows(tmp) + _config_rows(tmp)


def markdown_table(rows: list[BadInputRow]) -> str:
    """Return the table of the rows, as ``docs/reliability.md`` shows it."""
    lines = ['| input | read by | outcome | what it got | nothing lost |',
             '|---|---|---|---|---|']
    for row in rows:
        got = row.got.replace('|', '\\|').replace('\n', ' ')
        lines.append(f'| {row.what} | `{row.handler}` | {row.outcome} | {got} | '
                     f'{"yes" if row.kept else "NO"} |')
    return '\n'.join(lines)
