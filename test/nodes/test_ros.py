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
ROS tests: the nodes in-process, the recorder killed with SIGKILL, bringup, replay.

Each test run has its own ROS_DOMAIN_ID (conftest.py). The bringup test runs
condition 2 for real at the default time scale (about 95 s).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64, Float64MultiArray

from ballscrew_thermal.cli import main as cli_main
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import default_config, load_conditions, load_machine
from ballscrew_thermal.core.solver import simulate
from ballscrew_thermal.io.bag import BagReader, read_bag
from ballscrew_thermal.io.dataset import write_dataset
from ballscrew_thermal.nodes.process import child_env
from ballscrew_thermal.nodes.ros_params import unknown_overrides
from ballscrew_thermal.nodes.thermal_model import ThermalModel
from ballscrew_thermal.twin.health import ERROR, OK

ROOT = Path(__file__).resolve().parents[2]
#: A SIGKILL loses the 1-s split being written; 2 s more for its thread to get a core.
KILL_WINDOW_S = 3.0


@pytest.fixture
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def spin(executor, seconds, until=None):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
        if until is not None and until():
            return True
    return False


def test_thermal_model_node_in_process(ros, tmp_path):
    node = ThermalModel(parameter_overrides=[
        Parameter('checkpoint_file', value=str(tmp_path / 'c.npz')),
        Parameter('publish_rate_hz', value=20.0), Parameter('profile_rate_hz', value=20.0),
        # nothing but a new subscriber changes what is published once the stamps stop
        Parameter('joint_stale_s', value=3600.0)])
    src = rclpy.create_node('source')
    got: dict[str, list] = {'offset': [], 'profile': [], 'cells': []}
    src.create_subscription(Float64, '/axis/thermal/offset',
                            lambda m: got['offset'].append(m.data), 100)
    src.create_subscription(Float64MultiArray, '/axis/thermal/temperature_profile',
                            lambda m: got['profile'].append(m), 10)
    from rclpy.qos import DurabilityPolicy, QoSProfile
    src.create_subscription(Float64MultiArray, '/axis/thermal/cell_positions',
                            lambda m: got['cells'].append(m), QoSProfile(
                                depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    joint = src.create_publisher(JointState, '/axis/joint_states', 100)
    temp = src.create_publisher(Temperature, '/axis/temperature/nut', 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(src)
    try:  # a failure must not leave the node's subscriptions to the next tests
        assert spin(executor, 10.0, lambda: joint.get_subscription_count() > 0)
        t0 = 1.7e9
        for k in range(50):
            msg = JointState(name=['x'], position=[0.3 + 0.001 * k])
            msg.header.stamp.sec = int(t0) + k // 10
            msg.header.stamp.nanosec = (k % 10) * 10**8
            joint.publish(msg)
        bad = JointState(name=['y'], position=[0.3])
        joint.publish(bad)
        hot = Temperature(temperature=float('nan'))
        hot.header.frame_id = 'nut'
        temp.publish(hot)
        # the latched cell positions may come after the first outputs: wait for all three
        assert spin(executor, 10.0, lambda: len(got['offset']) >= 50 and got['profile']
                    and got['cells'])
        assert got['cells'][0].layout.dim[0].label == 's_m'
        profile = got['profile'][-1]
        assert profile.layout.dim[0].label == 'cell' and profile.layout.dim[0].size == 1800
        # once the stamps stop moving the state: only what has a subscriber is built, and
        # one who comes later gets that same state
        assert spin(executor, 10.0, lambda: inputs_done(node, 51))
        spin(executor, 0.3)
        assert np.array_equal(got['profile'][-1].data, node._outputs.temperature_c)
        assert {t for t, msg in node._built.items() if msg is not None} == {
            '/axis/thermal/temperature_profile'}
        late: list = []
        src.create_subscription(Float64MultiArray, '/axis/thermal/growth_profile',
                                late.append, 10)
        assert spin(executor, 10.0, lambda: late)
        np.testing.assert_array_equal(late[0].data, node._outputs.growth_m)
        assert {t for t, msg in node._built.items() if msg is not None} == {
            '/axis/thermal/temperature_profile', '/axis/thermal/growth_profile'}
        inputs = node.twin.inputs
        assert spin(executor, 10.0, lambda: inputs['joint_states'].rejected
                    and inputs['nut'].rejected)
        assert inputs['joint_states'].rejected == {'no_joint': 1}
        assert inputs['nut'].rejected == {'non_finite': 1}
        node.close()
        assert (tmp_path / 'c.npz').is_file()
    finally:
        executor.shutdown()
        node.destroy_node()
        src.destroy_node()


def inputs_done(node: ThermalModel, joint_states: int) -> bool:
    """Return whether the node has taken that many JointStates, accepted or not."""
    joint = node.twin.inputs['joint_states']
    return joint.accepted + sum(joint.rejected.values()) >= joint_states


def joint_state_at(sec: int, nanosec: int, x_m: float) -> JointState:
    msg = JointState(name=['x'], position=[x_m])
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


@contextlib.contextmanager
def twin_and_source(tmp_path, source: str, **params):
    """Yield a ThermalModel (checkpoint in tmp_path, ``params``), a source node, an executor."""
    node = ThermalModel(parameter_overrides=[
        Parameter('checkpoint_file', value=str(tmp_path / 'c.npz')),
        *(Parameter(k, value=v) for k, v in params.items())])
    src = rclpy.create_node(source)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(src)
    try:  # a failure must not leave the node's subscriptions to the next tests
        yield node, src, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        src.destroy_node()


def test_best_effort_and_reliable_publishers_both_feed_the_node_stamped(ros, tmp_path):
    """A sensor-data (best-effort) and a reliable publisher: every sample answered, stamped."""
    with twin_and_source(tmp_path, 'qos_source', publish_rate_hz=50.0,
                         joint_stale_s=0.5) as (node, src, executor):
        stamped: list[JointState] = []
        offsets: list[float] = []
        lines: list[JointState] = []
        src.create_subscription(JointState, '/axis/thermal/offset_stamped', stamped.append, 1000)
        src.create_subscription(Float64, '/axis/thermal/offset', lambda m: offsets.append(m.data),
                                1000)
        src.create_subscription(JointState, '/axis/thermal/linear_compensation_stamped',
                                lines.append, 100)
        publishers = {'reliable': src.create_publisher(JointState, '/axis/joint_states', 100),
                      'best_effort': src.create_publisher(JointState, '/axis/joint_states',
                                                          qos_profile_sensor_data)}
        assert spin(executor, 20.0, lambda: all(
            pub.get_subscription_count() for pub in publishers.values()))
        sent = []
        t0 = 1_700_000_000
        for k in range(40):
            kind = 'best_effort' if k % 2 else 'reliable'
            msg = joint_state_at(t0 + k // 10, (k % 10) * 100_000_000 + 123, 0.3 + 1e-3 * k)
            for _ in range(3):  # a best-effort sample may be lost on the way: send it again
                publishers[kind].publish(msg)
                if spin(executor, 5.0, lambda: len(stamped) > len(sent)):
                    break
            sent.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
        assert len(stamped) == len(sent) == 40
        assert [(m.header.stamp.sec, m.header.stamp.nanosec) for m in stamped] == sent
        assert all(m.name == ['x'] and len(m.position) == 1 and not m.velocity
                   and not m.effort for m in stamped)
        assert {m.header.frame_id for m in stamped} <= {'fresh', 'limited'}
        assert spin(executor, 10.0, lambda: len(offsets) >= 40)
        assert [m.position[0] for m in stamped] == offsets[:40]
        assert node.twin.inputs['joint_states'].accepted == 40
        # the line: joint-prefixed names, the model time as stamp; held once the samples stop
        assert spin(executor, 10.0, lambda: any(m.header.frame_id == 'fresh' for m in lines))
        line = lines[-1]
        assert line.name == ['x/offset_at_reference_m', 'x/slope_m_per_m',
                             'x/reference_position_m']
        assert line.position[2] == 0.0 and abs(line.position[0]) < 1e-4
        assert t0 <= line.header.stamp.sec <= t0 + 3
        assert spin(executor, 10.0, lambda: lines[-1].header.frame_id == 'held')
        assert len(lines[-1].position) == 3


def test_rate_mode_publishes_the_latest_sample_offset_at_the_rate(ros, tmp_path):
    """offset_mode: rate: not woken by each JointState; the offset of the latest, stamped so."""
    with twin_and_source(tmp_path, 'rate_source', offset_mode='rate',
                         publish_rate_hz=5.0) as (node, src, executor):
        assert node.URGENT_TOPICS == ()  # spin_lean waits on no subscription
        stamped: list[JointState] = []
        src.create_subscription(JointState, '/axis/thermal/offset_stamped', stamped.append, 100)
        pub = src.create_publisher(JointState, '/axis/joint_states', 1000)
        assert spin(executor, 20.0, lambda: pub.get_subscription_count())
        t0 = 1_700_000_000
        for k in range(200):  # 2 s of stamps at 100 Hz, at once
            pub.publish(joint_state_at(t0 + k // 100, (k % 100) * 10_000_000, 0.3 + 1e-4 * k))
        last = (t0 + 1, 990_000_000)
        assert spin(executor, 20.0, lambda: stamped and (
            stamped[-1].header.stamp.sec, stamped[-1].header.stamp.nanosec) == last)
        assert node.twin.inputs['joint_states'].accepted == 200
        assert len(stamped) < 200  # one per timer period, not one per sample
        assert stamped[-1].position[0] == pytest.approx(node.twin.offset_m(0.3 + 0.0199),
                                                        abs=1e-9)


def test_profiles_go_out_at_their_own_rate(ros, tmp_path):
    """The profiles at profile_rate_hz, the other periodic outputs at publish_rate_hz."""
    with twin_and_source(tmp_path, 'profile_source', publish_rate_hz=20.0,
                         profile_rate_hz=2.0) as (node, src, executor):
        profiles: list[float] = []  # the publisher's clock at publication [s]
        lines: list[float] = []
        src.create_subscription(
            Float64MultiArray, '/axis/thermal/temperature_profile',
            lambda m, info: profiles.append(info['source_timestamp'] * 1e-9), 100)
        src.create_subscription(
            Float64MultiArray, '/axis/thermal/linear_compensation',
            lambda m, info: lines.append(info['source_timestamp'] * 1e-9), 100)
        pub = src.create_publisher(JointState, '/axis/joint_states', 1000)
        assert spin(executor, 20.0, lambda: pub.get_subscription_count())
        t0 = 1_700_000_000
        for k in range(50):
            pub.publish(joint_state_at(t0, k * 10_000_000, 0.3 + 1e-4 * k))
        assert spin(executor, 30.0, lambda: len(profiles) >= 5)
        # one profile every round(20 / 2) = 10 outputs, each sent before its output's line:
        # ten lines from one profile to the next
        between = [sum(a < t < b for t in lines) for a, b in zip(profiles, profiles[1:])]
        assert np.median(between) == 10, between
        assert 0.4 < np.median(np.diff(profiles)) < 0.8, profiles  # 10 ticks of 0.05 s
        # a new rate takes at the next output: now a profile with every line
        node.set_parameters([Parameter('profile_rate_hz', value=20.0)])
        count = len(profiles)
        assert spin(executor, 30.0, lambda: len(profiles) >= count + 10)
        late = profiles[count + 1:]
        between = [sum(a < t < b for t in lines) for a, b in zip(late, late[1:])]
        assert np.median(between) == 1, between


def test_incompatible_publisher_is_an_error_in_diagnostics(ros, tmp_path):
    """input_reliability: reliable and a best-effort publisher: ERROR naming topic and policy."""
    with twin_and_source(tmp_path, 'incompatible_source',
                         input_reliability='reliable') as (node, src, executor):
        pub = src.create_publisher(JointState, '/axis/joint_states', qos_profile_sensor_data)
        assert spin(executor, 20.0, lambda: node.incompatible.inputs)
        status = next(s for s in node.statuses(0.0) if s.name.endswith('joint_states QoS'))
        assert status.level == ERROR
        assert '/axis/joint_states' in status.message and 'RELIABILITY' in status.message
        assert 'input_reliability: best_effort' in status.message
        values = dict(status.values)
        assert values['incompatible_qos_events'] == '1'
        assert values['incompatible_publishers_now'] == '1'
        # still in the graph: still an error; gone: OK, the count kept
        assert next(s for s in node.statuses(0.0) if s.name.endswith('QoS')).level == ERROR
        src.destroy_publisher(pub)
        assert spin(executor, 20.0, lambda: not node.count_publishers('/axis/joint_states'))
        status = next(s for s in node.statuses(0.0) if s.name.endswith('QoS'))
        assert status.level == OK and dict(status.values)['incompatible_qos_events'] == '1'


def test_dynamic_parameters_are_checked_and_taken_while_running(ros, tmp_path):
    """``ros2 param set`` on a running node: limits and rates change, the model does not."""
    node = ThermalModel(parameter_overrides=[
        Parameter('checkpoint_file', value=str(tmp_path / 'c.npz'))])
    try:
        ok = node.set_parameters([Parameter('max_offset_m', value=20e-6),
                                  Parameter('publish_rate_hz', value=4.0)])
        assert all(r.successful for r in ok)
        assert node.params.max_offset_m == 20e-6
        assert node.twin.guards['offset'].limits.max_offset_m == 20e-6
        assert node._publish_timer.timer_period_ns == 250_000_000
        # checked like the params file: max below min is refused, with the key named
        bad = node.set_parameters([Parameter('max_temperature_c', value=-60.0)])[0]
        assert not bad.successful and 'min_temperature_c' in bad.reason
        assert node.params.max_temperature_c == 200.0
        # the model's own parameters are read-only
        fixed = node.set_parameters([Parameter('dx_m', value=0.002)])[0]
        assert not fixed.successful and node.twin.model.dx_m == 0.001
        described = node.describe_parameters(['dx_m', 'max_offset_m'])
        assert [d.read_only for d in described] == [True, False]
        # a new machine file: taken with the running field; a missing one refused, named
        field = node.twin.model.temperature_c
        model_yaml = tmp_path / 'model.yaml'
        model_yaml.write_text(default_config('dk1200_x_axis.yaml').read_text().replace(
            'q_nut_w_per_m2: 605.7', 'q_nut_w_per_m2: 500.0', 1))
        ok = node.set_parameters([Parameter('machine_file', value=str(model_yaml))])[0]
        assert ok.successful, ok.reason
        assert node.twin.machine.boundary.q_nut_w_per_m2 == 500.0
        np.testing.assert_array_equal(node.twin.model.temperature_c, field)
        bad = node.set_parameters([Parameter('machine_file', value='nowhere.yaml')])[0]
        assert not bad.successful and 'nowhere.yaml' in bad.reason
        assert node.params.machine_file == str(model_yaml)
    finally:
        node.destroy_node()


def test_bad_parameter_is_a_clear_error(ros):
    with pytest.raises(ParameterError, match='dx_m'):
        ThermalModel(parameter_overrides=[Parameter('dx_m', value=5.0)])
    with pytest.raises(ParameterError, match='solver'):
        ThermalModel(parameter_overrides=[Parameter('solver', value='magic')])
    with pytest.raises(ParameterError, match=r'dx_m: .*INTEGER.*needs a decimal point'):
        ThermalModel(parameter_overrides=[Parameter('dx_m', value=1)])
    # -p joint_name:=y arrives as the boolean true: the error says how to quote it
    with pytest.raises(ParameterError, match=r'joint_name: expected text, got the boolean '
                       r'True: .*-p joint_name:="\'y\'"'):
        ThermalModel(parameter_overrides=[Parameter('joint_name', value=True)])
    # a typo is not an error in ROS (the value is ignored), but the node says so
    node = ThermalModel(parameter_overrides=[Parameter('min_step_sec', value=2.0),
                                             Parameter('min_step_s', value=2.0)])
    try:
        assert unknown_overrides(node) == ['min_step_sec']
        assert node.params.min_step_s == 2.0
    finally:
        node.destroy_node()


def test_example_y_axis_machine_file_runs_a_second_twin(ros, tmp_path):
    """The shipped example Y axis: its own screw, joint y, a quoted name."""
    # a bare name of a package config file is found wherever the node runs
    node = ThermalModel(namespace='/axis_y', parameter_overrides=[
        Parameter('machine_file', value='example_y_axis.yaml'), Parameter('joint_name', value='y'),
        Parameter('checkpoint_file', value=str(tmp_path / 'y.npz'))])
    try:
        assert node.checkpoint_name() == 'axis_y_thermal_model'  # the default file's name
        assert node.twin.machine.screw.length_m == 1.3
        assert node.twin.model.s_m.size == 1300  # 1 mm cells
        assert node.params.joint_name == 'y'
    finally:
        node.destroy_node()


def test_node_process_exits_1_on_bad_params(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    theta: 0.1\n')
    proc = subprocess.run(
        [sys.executable, '-m', 'ballscrew_thermal.nodes.thermal_model', '--ros-args',
         '--params-file', str(bad)], env=child_env(), capture_output=True, text=True,
        timeout=60)
    assert proc.returncode == 1
    assert 'ERROR' in proc.stderr and 'theta' in proc.stderr
    assert 'Traceback' not in proc.stderr


@pytest.mark.timing  # what a SIGKILL loses within a window
def test_recorder_survives_sigkill(ros, tmp_path):
    bag = tmp_path / 'bag'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'record', '-o', str(bag),
         '/axis/joint_states'], env=child_env(), stdout=subprocess.PIPE, text=True)
    src = rclpy.create_node('kill_source')
    pub = src.create_publisher(JointState, '/axis/joint_states', 100)
    executor = SingleThreadedExecutor()
    executor.add_node(src)
    try:
        # the recorder's own subscription, not any subscriber's (a test before may leak one)
        assert spin(executor, 20.0, lambda: any(
            i.node_name == 'recorder'
            for i in src.get_subscriptions_info_by_topic('/axis/joint_states')))
        spin(executor, 0.5)
        sent = []
        # longer than the window, so that messages older than it exist whatever the load
        end = time.monotonic() + KILL_WINDOW_S + 2.0
        k = 0
        while time.monotonic() < end:
            msg = JointState(name=['x'], position=[k * 1e-4], velocity=[0.0], effort=[0.0])
            msg.header.stamp.sec = k
            pub.publish(msg)
            sent.append((time.monotonic(), k))
            k += 1
            spin(executor, 0.01)
        kill_time = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        src.destroy_node()
        if proc.poll() is None:
            proc.kill()
    assert cli_main(['recover', str(bag)]) == 0
    stamps = [m.data.header.stamp.sec for m in read_bag(bag)]
    assert stamps == list(range(len(stamps)))  # the oldest ones, in order, none twice
    older = [k for t, k in sent if t < kill_time - KILL_WINDOW_S]
    assert older and set(older) <= set(stamps)


def test_bringup_condition_2_matches_simulate(tmp_path, capfd):
    bag = tmp_path / 'run'
    env = child_env()
    env['ROS_HOME'] = str(tmp_path / 'home')
    proc = subprocess.run(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'bringup', '--condition', '2',
         '--record', str(bag)], env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert '[thermal_model]' in proc.stdout and '[duty_cycle_sim]' in proc.stdout
    topics = BagReader(bag).topics
    for name in ('temperature_profile', 'growth_profile', 'offset', 'linear_compensation',
                 'predicted/nut'):
        assert f'/axis/thermal/{name}' in topics
    joints = [m.data for m in read_bag(bag, topics=['/axis/joint_states'])]
    offsets = [m.data.data for m in read_bag(bag, topics=['/axis/thermal/offset'])]
    assert len(joints) > 10000 and offsets
    start = joints[0].header.stamp.sec + joints[0].header.stamp.nanosec * 1e-9
    end = joints[-1].header.stamp.sec + joints[-1].header.stamp.nanosec * 1e-9
    cond = load_conditions()['2']
    assert end - start == pytest.approx(cond.duration_s, abs=1.0)
    machine = cond.apply(load_machine())
    traj = Trajectory.from_condition(cond)
    # the last offset against the simulation at the position and time of the JointState it
    # answers (by its stamp: under load the twin's best-effort input loses the last samples
    # of a 120x run, 25 s of them seen beside a CI run; the recorder's reliable one keeps all)
    last = [m.data for m in read_bag(bag, topics=['/axis/thermal/offset_stamped'])][-1]
    stamp = (last.header.stamp.sec, last.header.stamp.nanosec)
    answered = next(j for j in reversed(joints)
                    if (j.header.stamp.sec, j.header.stamp.nanosec) == stamp)
    answered_s = stamp[0] + stamp[1] * 1e-9 - start
    assert end - start - answered_s < 0.02 * cond.duration_s  # the twin ran to the run's end
    ref = simulate(machine, traj, np.append(np.arange(0.0, answered_s, 60.0), answered_s))
    expected_m = ref.deviation_um([answered.position[0]])[-1, 0] * 1e-6
    assert abs(last.position[0] - expected_m) < 1e-6
    assert (tmp_path / 'home' / 'ballscrew_thermal' / 'thermal_model.checkpoint.npz').is_file()


def test_bringup_two_axes_end_to_end(tmp_path):
    """
    Run two axes: one JointState of both joints, a twin per axis in its namespace.

    Half an hour of condition 2's strokes at 60x with 2-Hz JointState (30 s,
    light enough for a loaded machine); each twin's last offset matches
    simulate of its own machine file at its joint's last position, and the
    stamped offset answering the last JointState carries its stamp.
    """
    bag = tmp_path / 'run'
    conditions = tmp_path / 'conditions.yaml'
    conditions.write_text('conditions:\n  short:\n    segments:\n      - {p1_m: 0.0, p2_m: 0.8, '
                          'feed_m_per_min: 5.4, duration_s: 1800}\n')
    params = tmp_path / 'short.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    joint_rate_hz: 2.0\n'
                      f'    conditions_file: {conditions}\n')
    env = child_env()
    env['ROS_HOME'] = str(tmp_path / 'home')
    proc = subprocess.run(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'bringup', '--axes', 'x,y',
         '--condition', 'short', '--time-scale', '60', '--params', str(params),
         '--record', str(bag)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert '[thermal_model_x]' in proc.stdout and '[thermal_model_y]' in proc.stdout
    joints = [m.data for m in read_bag(bag, topics=['/joint_states'])]
    assert len(joints) > 3000 and all(list(j.name) == ['x', 'y'] for j in joints)
    cond = load_conditions(conditions)['short']
    traj = Trajectory.from_condition(cond)
    times = np.arange(0.0, cond.duration_s + 1e-9, 60.0)
    last = {}
    for k, (joint, machine_file) in enumerate([
            ('x', None), ('y', default_config('example_y_axis.yaml'))]):
        offsets = [m.data.data for m in read_bag(bag, topics=[f'/axis_{joint}/thermal/offset'])]
        stamped = [m.data for m in read_bag(bag, topics=[
            f'/axis_{joint}/thermal/offset_stamped'])]
        ref = simulate(cond.apply(load_machine(machine_file)), traj, times)
        expected_m = ref.deviation_um([joints[-1].position[k]])[-1, 0] * 1e-6
        assert abs(offsets[-1] - expected_m) < 1e-6, joint
        stamp = (joints[-1].header.stamp.sec, joints[-1].header.stamp.nanosec)
        answer = [m for m in stamped if (m.header.stamp.sec, m.header.stamp.nanosec) == stamp]
        assert len(answer) == 1 and list(answer[0].name) == [joint]
        assert abs(answer[0].position[0] - expected_m) < 1e-6
        assert (tmp_path / 'home' / 'ballscrew_thermal'
                / f'axis_{joint}_thermal_model.checkpoint.npz').is_file()
        last[joint] = offsets[-1]
    # two different screws: the thinner, shorter Y axis's offset differs from the X axis's
    assert abs(last['x'] - last['y']) > 0.5e-6


def test_bringup_fails_when_a_node_fails(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    dx_m: 7.0\n')
    proc = subprocess.run(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'bringup', '--params', str(bad)],
        env=child_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert 'dx_m' in proc.stdout and 'failed' in proc.stderr


def test_replay_writes_all_outputs(tmp_path, capsys):
    cond = load_conditions()['2']
    t0 = 1.7e9
    traj = Trajectory.from_condition(cond, start_s=t0)
    t = t0 + np.arange(0.0, 600.0, 0.2)
    tt = t0 + np.arange(0.0, 600.0, 1.0)
    temps = {s: (tt, 20.0 + 0.001 * (tt - t0)) for s in ('nut', 'unknown_x')}
    temps['ambient_1'] = (tt, np.full(tt.size, 20.0))  # the boundary simulate assumes
    write_dataset(tmp_path / 'ds', joint_stamp_s=t, position_m=traj.position_m(t),
                  temperatures=temps, sweeps=([t0 + 600.0] * 2, [0.0, 0.8], [1.0, 2.0]))
    out = tmp_path / 'out'
    # the nut reads 20 degC + 1 mK/s, which no screw does: the open-loop model here
    assert cli_main(['replay', str(tmp_path / 'ds'), '--out', str(out), '--params',
                     str(default_config('thermal_model.yaml')), '--observer', 'off']) == 0
    from rosbags.rosbag2 import Reader
    with Reader(out) as reader:
        topics = {c.topic for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    for name in ('temperature_profile', 'growth_profile', 'cell_positions', 'offset',
                 'linear_compensation', 'predicted/front_bearing', 'predicted/rear_bearing',
                 'predicted/nut'):
        assert counts[f'/axis/thermal/{name}'] > 0
    assert {'/axis/joint_states', '/axis/temperature/nut', '/diagnostics'} <= topics
    # what the bag holds last is the offline model of the same 600 s of motion
    last = {m.topic: m.data for m in read_bag(out, topics=[
        '/axis/thermal/offset', '/axis/thermal/temperature_profile'])}
    ref = simulate(load_machine(), traj.shifted(-t0), [0.0, t[-1] - t0])
    x_end = float(traj.position_m(t[-1]))
    want_um = float(ref.deviation_um([x_end])[-1, 0])
    assert want_um > 1.0
    # the twin integrates the 5 Hz samples, simulate the exact motion: 0.11 um and 0.085 K
    # apart here; the offset at the previous output's position would be 1.1 um off
    assert last['/axis/thermal/offset'].data * 1e6 == pytest.approx(want_um, abs=0.25)
    profile = np.asarray(last['/axis/thermal/temperature_profile'].data)
    assert np.max(np.abs(profile - ref.temperature_c[-1])) < 0.15
    assert cli_main(['replay', str(tmp_path / 'ds'), '--out', str(out)]) == 1
    # the shipped params' observer (state) pulls the field toward the nut's readings and
    # writes no flux estimates; state+fluxes writes them too
    off = {m.topic: m.data for m in read_bag(out, topics=['/axis/thermal/predicted/nut'])}
    reading = 20.0 + 0.001 * (tt[-1] - t0)
    for mode, topic_there in (('', False), ('state+fluxes', True)):
        observed = tmp_path / f'observed{mode}'
        assert cli_main(['replay', str(tmp_path / 'ds'), '--out', str(observed), '--params',
                         str(default_config('thermal_model.yaml'))]
                        + (['--observer', mode] if mode else [])) == 0
        last = {m.topic: m.data for m in read_bag(observed)}
        assert ('/axis/thermal/observer/fluxes' in last) is topic_there
        assert abs(last['/axis/thermal/predicted/nut'].temperature - reading) < \
            abs(off['/axis/thermal/predicted/nut'].temperature - reading)
    fluxes = np.asarray(last['/axis/thermal/observer/fluxes'].data)
    assert fluxes.shape == (6,) and np.all(fluxes[3:] > 0.0)
    assert 'exists already' in capsys.readouterr().err


def test_corrupt_bag_is_a_clear_error(tmp_path, capsys):
    (tmp_path / 'b').mkdir()
    (tmp_path / 'b' / 'metadata.yaml').write_text(':: not yaml [')
    assert cli_main(['play', str(tmp_path / 'b')]) == 1
    assert 'metadata.yaml' in capsys.readouterr().err


del os
