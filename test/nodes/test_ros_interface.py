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

"""The node's ROS side without spinning: validity words, stamped messages, QoS counts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.io.bag import jazzy_typestore
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.ros_interface import (
    FRESH, HELD, IncompatibleInputs, LIMITED, NodeParams, VALIDITIES, validity, WITHHELD)
from ballscrew_thermal.twin.health import ERROR, OK
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin


def test_validity_words():
    assert validity('ok', True) == FRESH
    assert validity('warn', True) == LIMITED
    assert validity('ok', True, held=True) == HELD
    assert validity('warn', True, held=True) == HELD
    assert validity('error', False) == WITHHELD
    assert validity('error', False, held=True) == WITHHELD


def test_node_params_are_checked():
    assert NodeParams().input_reliability == 'best_effort'
    with pytest.raises(ParameterError, match="input_reliability: 'sometimes' is not one of"):
        NodeParams(input_reliability='sometimes')


def test_stamped_messages_round_trip_through_cdr():
    """What a controller decodes: the exact stamp, the joint, the value, the validity."""
    store = jazzy_typestore()
    kit = messages.rosbags_kit(store)
    msg = messages.offset_stamped(kit, 1_700_000_123, 999_999_999, 'y', 12.5e-6, LIMITED)
    data = store.serialize_cdr(msg, messages.JOINT_STATE)
    assert messages.cdr_stamp(data) == (1_700_000_123, 999_999_999)
    back = store.deserialize_cdr(data, messages.JOINT_STATE)
    assert back.name == ['y'] and back.position.tolist() == [12.5e-6]
    assert back.header.frame_id == 'limited' and back.velocity.size == back.effort.size == 0
    withheld = store.deserialize_cdr(store.serialize_cdr(messages.offset_stamped(
        kit, 1, 2, 'y', None, WITHHELD), messages.JOINT_STATE), messages.JOINT_STATE)
    assert withheld.position.size == 0 and withheld.header.frame_id == 'withheld'


def test_offset_cdr_is_the_typestores_cdr_with_the_answered_stamp():
    """The per-sample offsets cut from templates: byte for byte what the typestore writes."""
    store = jazzy_typestore()
    kit = messages.rosbags_kit(store)
    rng = np.random.default_rng(7)
    for joint in ('x', 'axis_long_name', ''):
        cdr = messages.OffsetCdr(store, joint, VALIDITIES)
        for _ in range(20):
            t_s = float(rng.uniform(0.0, 2e9))
            answered = bytes(store.serialize_cdr(messages.joint_state(
                kit, t_s, ['a', 'x'], [0.1, 0.2], [0.0, 0.0]), messages.JOINT_STATE))
            sec, nanosec = messages.stamp_parts(t_s)
            value = float(rng.normal(0.0, 1e-5))
            assert cdr.float64(value) == bytes(store.serialize_cdr(
                messages.float64(kit, value), messages.FLOAT64))
            for word in VALIDITIES:
                for offset in (value, None):
                    assert cdr.stamped(answered, word, offset) == bytes(store.serialize_cdr(
                        messages.offset_stamped(kit, sec, nanosec, joint, offset, word),
                        messages.JOINT_STATE))


def test_periodic_outputs_carry_the_stamped_line_with_the_model_time():
    twin = Twin(TwinParams(log_period_s=0.0))
    t0 = 1.7e9
    for k in range(30):
        twin.on_joint_sample(t0 + 0.1 * k, 0.2 + 0.01 * k, t0)
    twin.update()
    out = twin.outputs()
    kit = messages.rosbags_kit(jazzy_typestore())
    batch = dict(messages.output_messages(kit, twin.params, out, {
        'offset': FRESH, 'linear_compensation': HELD}))
    line = batch['/axis/thermal/linear_compensation_stamped']
    assert line.name == messages.compensation_names('x')
    assert np.array_equal(line.position, out.compensation)
    assert line.header.frame_id == 'held'
    assert line.header.stamp.sec + line.header.stamp.nanosec * 1e-9 == pytest.approx(
        out.stamp_s, abs=1e-6)
    offset = batch['/axis/thermal/offset_stamped']
    assert offset.position.tolist() == [out.offset_m]
    assert '/axis/thermal/offset_stamped' not in dict(
        messages.output_messages(kit, twin.params, out))  # not asked for: not built
    # a subset of the topics: those messages, equal to the whole batch's, in its order
    store = jazzy_typestore()
    out = dataclasses.replace(out, fluxes=np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]))
    words = {'offset': FRESH, 'linear_compensation': HELD}
    every = messages.output_messages(kit, twin.params, out, words)
    assert len(every) == 10  # the profiles, the line, both stamped, 3 sensors, the fluxes
    assert messages.output_messages(kit, twin.params, out, words, ()) == []
    for topic, _ in every:  # each alone
        assert [t for t, _ in messages.output_messages(kit, twin.params, out, words,
                                                       {topic})] == [topic]
    rng = np.random.default_rng(4)
    for _ in range(5):
        some = {topic for topic, _ in every if rng.uniform() < 0.5} | {'/not/an/output'}
        part = messages.output_messages(kit, twin.params, out, words, some)
        assert [topic for topic, _ in part] == [topic for topic, _ in every if topic in some]
        whole = dict(every)
        for topic, msg in part:
            typename = type(msg).__msgtype__
            assert bytes(store.serialize_cdr(msg, typename)) == bytes(
                store.serialize_cdr(whole[topic], typename))


def test_incompatible_inputs_error_while_present_ok_once_gone():
    inc = IncompatibleInputs()
    line = inc.note('nut', '/axis/temperature/nut', 1, 'RELIABILITY')
    assert '/axis/temperature/nut' in line and 'RELIABILITY' in line
    inc.look('nut', 1)
    (status,) = inc.statuses('tm', 'reliable')
    assert status.level == ERROR and status.name == 'tm: input nut QoS'
    assert 'input_reliability: best_effort' in status.message
    inc.look('nut', 0)
    (status,) = inc.statuses('tm', 'reliable')
    assert status.level == OK and dict(status.values)['incompatible_qos_events'] == '1'
    inc.note('nut', '/axis/temperature/nut', 2, 'DURABILITY')
    (status,) = inc.statuses('tm', 'reliable')
    assert status.level == ERROR and 'DURABILITY' in status.message
    assert 'input_reliability' not in status.message  # not the fix for durability


def test_extra_joints_of_the_simulator_are_checked():
    """One machine file and temperature prefix per extra joint; joints distinct."""
    from ballscrew_thermal.twin.axis_sim import SimParams

    ok = SimParams(extra_joints=('y',), extra_machine_files=('',),
                   extra_temperature_prefixes=('/axis_y/temperature/',))
    assert ok.extra_joints == ('y',)
    with pytest.raises(ParameterError, match=r"extra_machine_files: one per extra joint \['y'\]"):
        SimParams(extra_joints=('y',), extra_temperature_prefixes=('/y/',))
    with pytest.raises(ParameterError, match='must be distinct'):
        SimParams(extra_joints=('x',), extra_machine_files=('',),
                  extra_temperature_prefixes=('/x/',))
