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
Fuzzing what the other fuzz tests do not: deviation.csv, dataset.yaml, params, messages.

The machine and conditions YAML are fuzzed in test/core/test_params_fuzz.py;
its mutation helpers are reused here for the thermal_model params file.
Fixed numbers of examples, derandomised (repeatable in CI). Whatever the
input, the reader either accepts it or refuses it with its own error naming
the file; the message handlers return a verdict and never raise, and the
twin still accepts the next good message.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

from hypothesis import example, given, HealthCheck, settings, strategies as st
import numpy as np
import yaml

from ballscrew_thermal.core.errors import DatasetError, ParameterError
from ballscrew_thermal.core.params import default_config
from ballscrew_thermal.io.dataset import load_dataset
from ballscrew_thermal.nodes.process import read_params_file
from ballscrew_thermal.twin.health import JOINT_INPUT
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

from benchmarks.badinput import _Messages, _small_dataset, T0

_SPEC = importlib.util.spec_from_file_location(
    'params_fuzz', Path(__file__).resolve().parents[1] / 'core' / 'test_params_fuzz.py')
params_fuzz = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(params_fuzz)

SETTINGS = settings(max_examples=150, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])
# sweeps on the clock of the data set's bag (T0 = 1.7e9 s)
CSV = ('stamp_s,target_m,deviation_um\n1700000001.0,0.0,3.1\n1700000001.0,0.4,5.4\n'
       '1700000002.0,0.0,3.3\n1700000002.0,0.4,5.6\n')
CELLS = st.one_of(st.sampled_from(['', 'nan', 'inf', '-1e400', 'x', '1.0', ' 2 ', '#', '"']),
                  st.text(alphabet='0123456789.,-e#x\n ', max_size=6))
CDR = _Messages()


@st.composite
def csv_texts(draw):
    """Draw a valid deviation.csv with cells, lines and columns changed, or any text."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.text(max_size=120))
    rows = [line.split(',') for line in CSV.splitlines()]
    for _ in range(draw(st.integers(1, 4))):
        r = draw(st.integers(0, len(rows) - 1))
        action = draw(st.sampled_from(['cell', 'drop_cell', 'drop_line', 'dup_line', 'add']))
        if action == 'cell' and rows[r]:
            rows[r][draw(st.integers(0, len(rows[r]) - 1))] = draw(CELLS)
        elif action == 'drop_cell' and rows[r]:
            rows[r].pop(draw(st.integers(0, len(rows[r]) - 1)))
        elif action == 'drop_line' and len(rows) > 1:
            rows.pop(r)
        elif action == 'dup_line':
            rows.insert(r, list(rows[r]))
        else:
            rows[r].append(draw(CELLS))
    return '\n'.join(','.join(row) for row in rows) + '\n'


_DATASET: dict[str, Path] = {}


def dataset(tmp_path_factory) -> Path:
    if 'root' not in _DATASET:
        _DATASET['root'] = _small_dataset(tmp_path_factory.mktemp('fuzz') / 'ds')
    return _DATASET['root']


def _loaded_or_refused(root: Path, name: str) -> None:
    try:
        ds = load_dataset(root)
    except DatasetError as err:
        assert name in str(err) or 'bag' in str(err)
    else:
        for sweep in ds.sweeps:
            assert math.isfinite(sweep.stamp_s)
            assert np.all(np.isfinite(sweep.target_m))
            assert np.all(np.isfinite(sweep.deviation_um))
            assert sweep.target_m.shape == sweep.deviation_um.shape


@SETTINGS
@given(csv_texts())
@example(CSV.replace(',5.4\n', ',nan\n'))  # the draw seldom makes one of these loadable
@example(CSV.replace('1700000002.0,0.4', 'inf,0.4'))
@example(CSV.replace('0.0,3.3', '-inf,3.3'))
def test_fuzzed_deviation_csv_is_loaded_or_refused_by_name(tmp_path_factory, text):
    root = dataset(tmp_path_factory)
    (root / 'deviation.csv').write_text(text)
    _loaded_or_refused(root, 'deviation.csv')


@SETTINGS
@given(st.one_of(st.text(max_size=80), st.dictionaries(
    st.sampled_from(['description', 'machine_file', 'other']),
    st.one_of(st.none(), st.integers(), st.text(max_size=5),
              st.lists(st.integers(), max_size=2)),
    max_size=3).map(yaml.safe_dump)))
def test_fuzzed_dataset_yaml_is_loaded_or_refused_by_name(tmp_path_factory, text):
    root = dataset(tmp_path_factory)
    (root / 'deviation.csv').write_text(CSV)
    (root / 'dataset.yaml').write_text(text)
    try:
        _loaded_or_refused(root, 'dataset.yaml')
    finally:
        (root / 'dataset.yaml').unlink()


PARAMS = yaml.safe_load(default_config('thermal_model.yaml').read_text())


@SETTINGS
@given(st.sampled_from(list(params_fuzz._paths(PARAMS))),
       st.sampled_from(['drop', 'add', 'set']), params_fuzz.values)
def test_mutated_thermal_model_params_are_loaded_or_refused_by_name(
        tmp_path_factory, path, action, value):
    data = params_fuzz._mutate(PARAMS, path, action, value)
    target = tmp_path_factory.mktemp('fuzz') / 'thermal_model.yaml'
    target.write_text(yaml.safe_dump(data))
    try:
        values = read_params_file(target, 'thermal_model')
        values.pop('use_sim_time', None)
        TwinParams.from_values(values, f'{target}: ')
    except ParameterError as err:
        assert str(err).startswith(f'{target}: ')


def _twin() -> Twin:
    twin = Twin(TwinParams(log_period_s=0.0))
    twin.on_joint_state_cdr(CDR.joint(T0, ['x'], [0.3]), T0)
    twin.on_temperature_cdr('nut', CDR.temperature(T0, 'nut', 21.0), T0)
    return twin


TWIN = _twin()
GOOD_JOINT = CDR.joint(T0 + 1.0, ['x'], [0.35])
GOOD_TEMP = CDR.temperature(T0 + 1.0, 'nut', 21.5)


@st.composite
def damaged(draw, good: bytes):
    """Draw arbitrary bytes, or a good message with bytes flipped, cut or appended."""
    kind = draw(st.integers(0, 2))
    if kind == 0:
        return draw(st.binary(max_size=96))
    data = bytearray(good)
    if kind == 1:
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(data)
    return bytes(data[:draw(st.integers(0, len(data)))]) + draw(st.binary(max_size=8))


@settings(max_examples=400, derandomize=True, deadline=None)
@given(damaged(GOOD_JOINT), damaged(GOOD_TEMP))
def test_message_handlers_never_raise(joint, temp):
    twin = TWIN
    verdict = twin.on_joint_state_cdr(joint, T0 + 0.5)
    assert isinstance(verdict.accepted, bool)
    assert verdict.accepted or verdict.reason
    verdict = twin.on_temperature_cdr('nut', temp, T0 + 0.5)
    assert verdict.accepted or verdict.reason
    assert math.isfinite(twin.inputs['nut'].last_value)
    assert twin.model.temperature_c.size and np.all(np.isfinite(twin.model.temperature_c))


def test_twin_still_works_after_the_fuzz():
    twin = TWIN
    twin.diagnostics(T0 + 1.0)
    accepted = twin.inputs[JOINT_INPUT].accepted
    late = twin.inputs[JOINT_INPUT].last_stamp_s + 1.0
    assert twin.on_joint_state_cdr(CDR.joint(late, ['x'], [0.35]), late).accepted
    assert twin.inputs[JOINT_INPUT].accepted == accepted + 1
    assert twin.safe_offset() is not None
