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
Safety of the output: the offset a controller applies is bounded or withheld.

The twin (no ROS) and the live node (in-process rclpy): the magnitude is
clamped to ``max_offset_m``, the change per stamp second to
``max_offset_rate_m_per_s``; a model whose state is not finite or not
plausible publishes no offset and no compensation, and ``/diagnostics``
says why at ERROR (WARN when clamped or slewed, STALE when held because
JointState stopped).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.params import load_conditions
from ballscrew_thermal.io.bag import jazzy_typestore
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.twin.health import ERROR, OK, STALE, WARN
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

T0 = 1.7e9


def outputs_status(twin: Twin, now_s: float) -> dict[str, tuple[int, str]]:
    return {s.name.split('output ')[-1]: (s.level, s.message)
            for s in twin.diagnostics(now_s) if ': output ' in s.name}


def warm_twin(seconds: float = 900.0, **changes) -> Twin:
    twin = Twin(TwinParams(log_period_s=0.0, **changes))
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    for k, t in enumerate(np.arange(T0, T0 + seconds, 0.1)):
        assert twin.on_joint_sample(float(t), float(traj.position_m(t)), float(t)).accepted
        if k % 10 == 0:
            twin.update()
    twin.update()
    return twin


def test_normal_offsets_pass_unchanged():
    """Under condition 2 at 10 Hz nothing is clamped or slewed: the guard is invisible."""
    twin = Twin(TwinParams(log_period_s=0.0))
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    worst = 0.0
    for k, t in enumerate(np.arange(T0, T0 + 1800.0, 0.1)):
        twin.on_joint_sample(float(t), float(traj.position_m(t)), float(t))
        if k % 10 == 0:
            twin.update()
        worst = max(worst, abs(twin.safe_offset() - twin.offset_m()))
    assert worst == 0.0
    health = twin.output_health['offset']
    assert health.limited == health.withheld == 0 and health.published == 18000
    assert outputs_status(twin, T0 + 1800.0)['offset'][0] == OK


def test_magnitude_is_clamped_and_warned():
    twin = warm_twin(max_offset_m=2e-6)
    assert twin.offset_m() > 2e-6
    assert twin.safe_offset() == pytest.approx(2e-6)
    line = twin.outputs().compensation
    ends = line[0] + line[1] * (np.array([0.0, 0.8]) - line[2])
    assert np.max(np.abs(ends)) <= 2e-6 * (1 + 1e-9)
    level, message = outputs_status(twin, T0 + 900.0)['offset']
    assert level == WARN and 'clamped to 2.0 um' in message
    assert outputs_status(twin, T0 + 900.0)['offset'][0] == OK  # WARN once per report


def test_a_step_of_the_model_is_slewed():
    """A jump of the model (here: 5 K hotter at once) reaches the output as a ramp."""
    twin = warm_twin(seconds=60.0)
    rate = twin.params.max_offset_rate_m_per_s
    first = twin.safe_offset()
    t = twin.inputs['joint_states'].last_stamp_s
    twin.model.reset(twin.model.temperature_c + 5.0, time_s=twin.model.time_s)
    values = []
    for k in range(1, 40):
        twin.on_joint_sample(t + 0.1 * k, twin.x_m, t + 0.1 * k)
        values.append(twin.safe_offset())
    steps = np.abs(np.diff([first, *values]))
    assert np.all(steps <= rate * 0.1 * (1 + 1e-5))  # stamps at 1.7e9 s: 0.2 us steps
    assert values[-1] == pytest.approx(twin.offset_m())  # caught up after the ramp
    assert twin.output_health['offset'].limited > 0


@pytest.mark.parametrize(('state', 'why'), [
    (math.nan, 'not finite'), (math.inf, 'not finite'), (250.0, 'implausible')])
def test_a_bad_model_state_publishes_nothing(state, why):
    twin = warm_twin(seconds=30.0)
    temps = twin.model.temperature_c.copy()
    temps[900] = state
    twin.model.reset(temps, time_s=twin.model.time_s)
    assert twin.safe_offset() is None
    out = twin.outputs()
    assert out.offset_m is None and out.compensation is None
    kit = messages.rosbags_kit(jazzy_typestore())
    topics = [topic for topic, _ in messages.output_messages(kit, twin.params, out)]
    assert '/axis/thermal/offset' not in topics
    assert '/axis/thermal/linear_compensation' not in topics
    assert '/axis/thermal/temperature_profile' in topics  # what went wrong stays visible
    status = outputs_status(twin, T0 + 30.0)
    assert status['offset'][0] == ERROR and why in status['offset'][1]
    assert status['linear_compensation'][0] == ERROR
    assert outputs_status(twin, T0 + 31.0)['offset'][0] == ERROR  # for as long as it lasts


def test_offset_held_and_flagged_stale_when_joint_states_stop():
    twin = warm_twin(seconds=30.0)
    twin.safe_offset()
    last = twin.inputs['joint_states'].last_receive_s
    level, message = outputs_status(twin, last + 0.5)['offset']
    assert level == OK
    level, message = outputs_status(twin, last + 10.0)['offset']
    assert level == STALE and message.startswith('held at') and '10.0 s' in message


def test_limits_are_node_parameters_with_units(ros_context):
    from ballscrew_thermal.nodes.thermal_model import ThermalModel

    node = ThermalModel(parameter_overrides=[Parameter('checkpoint_period_s', value=0.0)])
    try:
        for name, unit in (('max_offset_m', 'm'), ('max_offset_rate_m_per_s', 'm/s')):
            desc = node.describe_parameter(name)
            assert not desc.read_only and f'[{unit}]' in desc.description  # dynamic
            assert desc.floating_point_range[0].from_value > 0.0
        assert node.params.max_offset_m == 300e-6
        # outside the descriptor's range: refused by rclpy, the guard keeps its limit
        assert not node.set_parameters([Parameter('max_offset_m', value=0.5)])[0].successful
        assert node.twin.guards['offset'].limits.max_offset_m == 300e-6
    finally:
        node.destroy_node()


def test_node_clamps_and_withholds(ros_context, tmp_path):
    """In the live node: clamped offsets on the topic, none once the state is bad."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from ballscrew_thermal.nodes.thermal_model import ThermalModel
    node = ThermalModel(parameter_overrides=[
        Parameter('checkpoint_file', value=str(tmp_path / 'c.npz')),
        Parameter('max_offset_m', value=1e-6)])
    src = rclpy.create_node('guard_source')
    got: list[float] = []
    diags: list = []
    src.create_subscription(Float64, '/axis/thermal/offset', lambda m: got.append(m.data), 100)
    from diagnostic_msgs.msg import DiagnosticArray
    src.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    pub = src.create_publisher(JointState, '/axis/joint_states', 100)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(src)

    def spin(seconds, until):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            executor.spin_once(timeout_sec=0.02)
        return until()

    def send(k):
        msg = JointState(name=['x'], position=[0.4])
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(T0) + k // 10, (k % 10) * 10**8
        pub.publish(msg)

    try:
        assert spin(10.0, lambda: pub.get_subscription_count() > 0)
        send(0)
        assert spin(5.0, lambda: node.twin.started)
        node.twin.model.reset(node.twin.model.temperature_c + 20.0, time_s=T0)  # a hot screw
        for k in range(1, 21):
            send(k)
        assert spin(10.0, lambda: len(got) >= 21)
        assert max(abs(v) for v in got) <= 1e-6 + 1e-15 and got[-1] == pytest.approx(1e-6)
        node.twin.model.reset(np.full(node.twin.model.s_m.size, math.nan),
                              time_s=node.twin.model.time_s)
        count = len(got)
        for k in range(21, 41):
            send(k)
        assert spin(5.0, lambda: node.twin.inputs['joint_states'].accepted >= 41)
        diags.clear()
        assert spin(5.0, lambda: any('output offset' in s.name for d in diags for s in d.status))
        executor.spin_once(timeout_sec=0.2)
        assert len(got) == count  # withheld: nothing published after the state went bad
        status = next(s for d in diags for s in d.status if s.name.endswith('output offset'))
        assert status.level == bytes([ERROR]) and 'not finite' in status.message
        withheld = node.twin.output_health['offset'].withheld
        print(f'offsets received {len(got)}, withheld {withheld}')
    finally:
        executor.shutdown()
        node.destroy_node()
        src.destroy_node()
