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
Fuzzing the parameter readers: any mutated file is loaded or refused by name.

A fixed number of hypothesis examples per test (derandomised, so CI is
repeatable): whatever the mutation, the loader either returns a validated
model or raises :class:`ParameterError`; it never lets another exception
out.
"""

from __future__ import annotations

import copy

from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
import yaml

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import (
    default_config, load_conditions, load_machine, machine_from_mapping)

MACHINE = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text())
CONDITIONS = yaml.safe_load(default_config('working_conditions.yaml').read_text())

values = st.one_of(
    st.none(), st.booleans(), st.integers(-10 ** 6, 10 ** 6),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=4), st.integers(),
                                                         max_size=2))


def _paths(tree, prefix=()):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _mutate(tree, path, action, value):
    tree = copy.deepcopy(tree)
    node = tree
    for key in path[:-1]:
        node = node[key]
    if action == 'drop' and isinstance(node, dict):
        node.pop(path[-1])
    elif action == 'add' and isinstance(node, dict):
        node['unexpected_key'] = value
    else:
        node[path[-1]] = value
    return tree


SETTINGS = settings(max_examples=150, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.sampled_from(list(_paths(MACHINE))), st.sampled_from(['drop', 'add', 'set']), values)
def test_mutated_machine_is_loaded_or_refused_by_name(path, action, value):
    data = _mutate(MACHINE, path, action, value)
    try:
        machine_from_mapping(data, 'fuzz.yaml')
    except ParameterError as exc:
        assert str(exc).startswith('fuzz.yaml: ')


@SETTINGS
@given(st.sampled_from(list(_paths(CONDITIONS))), st.sampled_from(['drop', 'add', 'set']),
       values)
def test_mutated_conditions_are_loaded_or_refused_by_name(tmp_path_factory, path, action,
                                                          value):
    path_file = tmp_path_factory.mktemp('fuzz') / 'conditions.yaml'
    path_file.write_text(yaml.safe_dump(_mutate(CONDITIONS, path, action, value)))
    try:
        load_conditions(path_file)
    except ParameterError as exc:
        assert str(exc).startswith(f'{path_file}: ')


@settings(max_examples=100, derandomize=True, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_is_loaded_or_refused(tmp_path_factory, text):
    path = tmp_path_factory.mktemp('fuzz') / 'machine.yaml'
    path.write_text(text)
    with pytest.raises(ParameterError, match=str(path)):
        load_machine(path)
