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

"""Tests of the twin logic without ROS: bad input, clock jumps, checkpoints, outputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import default_config, load_conditions, load_machine
from ballscrew_thermal.core.solver import ScrewModel, sensor_temperatures, simulate
from ballscrew_thermal.io.bag import jazzy_typestore
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.ros_interface import NodeParams
from ballscrew_thermal.twin.health import JOINT_INPUT, STALE, WARN
from ballscrew_thermal.twin.params import DYNAMIC_PARAMS, machine_path, TwinParams
from ballscrew_thermal.twin.twin import interp, STEP_SAMPLES, Twin

T0 = 1.7e9
KIT = messages.rosbags_kit(jazzy_typestore())
TS = jazzy_typestore()


def joint_cdr(t_s: float, x_m: float, name: str = 'x') -> bytes:
    msg = messages.joint_state(KIT, t_s, name, x_m, 0.0)
    return bytes(TS.serialize_cdr(msg, messages.JOINT_STATE))


def temp_cdr(t_s: float, frame: str, value: float) -> bytes:
    return bytes(TS.serialize_cdr(messages.temperature(KIT, t_s, frame, value),
                                  messages.TEMPERATURE))


def make_twin(tmp_path=None, **changes) -> tuple[Twin, list[tuple[str, str]]]:
    logs: list[tuple[str, str]] = []
    params = TwinParams(**{'log_period_s': 0.0, **changes})
    path = None if tmp_path is None else tmp_path / 'ckpt.npz'
    twin = Twin(params, log=lambda level, text: logs.append((level, text)),
                checkpoint_path=path)
    return twin, logs


def feed(twin: Twin, trajectory: Trajectory, t0: float, t1: float, rate_hz: float = 10.0):
    for t in np.arange(t0, t1, 1.0 / rate_hz):
        assert twin.on_joint_sample(float(t), float(trajectory.position_m(t)), float(t))
        if int(round(t * rate_hz)) % int(rate_hz) == 0:
            twin.update()
    twin.update()


def test_joint_state_bad_inputs_are_rejected_and_counted():
    twin, logs = make_twin()
    assert twin.on_joint_state_cdr(joint_cdr(T0, 0.1), T0).accepted
    cases = [
        (joint_cdr(T0 + 0.1, 0.1, name='y'), 'no_joint'),
        (joint_cdr(T0 + 0.2, float('nan')), 'non_finite'),
        (joint_cdr(T0 + 0.3, float('inf')), 'non_finite'),
        (joint_cdr(T0 + 0.4, 0.9), 'outside_travel'),
        (joint_cdr(T0 + 0.5, -0.1), 'outside_travel'),
        (joint_cdr(T0, 0.1), 'duplicate_stamp'),
        (joint_cdr(T0 - 0.5, 0.1), 'stamp_backwards'),
        (b'\x00\x01\x00\x00\x01', 'undecodable'),
    ]
    for data, reason in cases:
        verdict = twin.on_joint_state_cdr(data, T0)
        assert verdict == (False, reason)
    health = twin.inputs[JOINT_INPUT]
    assert health.accepted == 1 and health.rejected_total == len(cases)
    assert health.rejected['outside_travel'] == 2
    assert sum('rejected' in text for _, text in logs) == len(cases)
    status = twin.diagnostics(T0 + 0.1)[0]
    assert status.level == WARN and 'rejected' in status.message
    assert ('rejected_no_joint', '1') in status.values
    assert [k for k, _ in status.values] == ['accepted', 'lost', 'rejected', *(
        f'rejected_{k}' for k in sorted(health.rejected)), 'last_value', 'age_s']
    assert [k for k, _ in twin.diagnostics(T0 + 0.1)[1].values] == [  # none rejected
        'accepted', 'lost', 'rejected', 'last_value', 'age_s']


def test_temperature_bad_inputs_are_rejected_and_counted():
    twin, _ = make_twin()
    assert twin.on_temperature_cdr('nut', temp_cdr(T0, 'nut', 25.0), T0).accepted
    cases = [
        (temp_cdr(T0 + 1, 'bogus', 25.0), 'unknown_frame_id'),
        (temp_cdr(T0 + 2, 'nut', float('nan')), 'non_finite'),
        (temp_cdr(T0 + 3, 'nut', float('-inf')), 'non_finite'),
        (temp_cdr(T0 + 4, 'nut', -60.0), 'out_of_range'),
        (temp_cdr(T0 + 5, 'nut', 250.0), 'out_of_range'),
        (temp_cdr(T0 - 0.5, 'nut', 25.0), 'stamp_backwards'),
    ]
    for data, reason in cases:
        assert twin.on_temperature_cdr('nut', data, T0) == (False, reason)
    assert twin.inputs['nut'].rejected_total == len(cases)
    assert twin.inputs['nut'].last_value == 25.0


def test_log_lines_are_rate_limited():
    clock = [0.0]
    logs = []
    twin = Twin(TwinParams(log_period_s=5.0), log=lambda lv, text: logs.append(text),
                monotonic=lambda: clock[0])
    for k in range(100):
        twin.on_temperature('nut', 'nut', T0 + k, float('nan'), T0 + k)
    assert len(logs) == 1
    clock[0] = 6.0
    twin.on_temperature('nut', 'nut', T0 + 200, float('nan'), T0 + 200)
    assert len(logs) == 2 and '99 more' in logs[1]
    assert twin.inputs['nut'].rejected['non_finite'] == 101


def test_ambient_sensors_set_the_boundary():
    twin, _ = make_twin()
    assert twin.ambient_c() == twin.machine.ambient_c
    twin.on_temperature('ambient_1', 'ambient_1', T0, 22.0, T0)
    twin.on_temperature('ambient_2', 'ambient_2', T0, 24.0, T0)
    assert twin.ambient_c() == pytest.approx(23.0)


def test_stale_inputs_are_reported():
    twin, logs = make_twin()
    statuses = {s.name.split('input ')[-1]: s for s in twin.diagnostics(T0)}
    assert statuses[JOINT_INPUT].level == STALE
    twin.on_joint_sample(T0, 0.1, T0)
    assert twin.diagnostics(T0 + 0.5)[0].level == 0
    assert twin.diagnostics(T0 + 3.0)[0].level == STALE
    assert any('stale' in text for _, text in logs)


def test_ages_are_told_in_the_clock_of_the_node():
    """Under sim time a stale input's age is simulated seconds, and says so."""
    logs: list[tuple[str, str]] = []
    twin = Twin(TwinParams(log_period_s=0.0), log=lambda level, text: logs.append((level, text)),
                clock='simulated')
    twin.on_joint_sample(T0, 0.1, T0)
    assert twin.diagnostics(T0 + 0.5)[0].message == 'ok'
    status = twin.diagnostics(T0 + 129.7)[0]
    assert status.message == 'stale: last 129.7 s of simulated time ago'
    assert ('warn', 'joint_states: stale, no message for 129.7 s of simulated time') in logs
    plain, _ = make_twin()
    plain.on_joint_sample(T0, 0.1, T0)
    assert plain.diagnostics(T0 + 3.0)[0].message == 'stale: last 3.0 s ago'


def test_shipped_params_expect_what_the_simulator_publishes():
    """The demo's twin hears every sensor it expects (no input stays 'no message yet')."""
    from ballscrew_thermal.nodes.process import read_params_file
    from ballscrew_thermal.core.params import default_config

    twin = read_params_file(default_config('thermal_model.yaml'), 'thermal_model')
    sim = read_params_file(default_config('duty_cycle_sim.yaml'), 'duty_cycle_sim')
    assert twin['sensors'] == sim['sensors'] == (
        'front_bearing', 'rear_bearing', 'nut', 'ambient_1', 'ambient_2')


def test_a_sensor_outside_table_6_is_monitored_with_a_warning():
    """A misspelt sensor is not an error (the contract allows others), but it is said."""
    twin, logs = make_twin(sensors=('front_bearin', 'ambient_1', 'ambient_2'))
    assert [level for level, text in logs if "'front_bearin'" in text] == ['warn']
    assert 'front_bearin' in twin.inputs and len(logs) == 1
    assert make_twin()[1] == []


def test_matches_simulate_and_bursts_are_buffered():
    machine = load_machine()
    cond = load_conditions()['2']
    traj = Trajectory.from_condition(cond, start_s=T0)
    twin, _ = make_twin()
    # one burst of 600 s of samples, then 10 Hz with updates every second
    for t in np.arange(T0, T0 + 600.0, 0.1):
        twin.on_joint_sample(float(t), float(traj.position_m(t)), T0)
    feed(twin, traj, T0 + 600.0, T0 + 1200.0)
    ref = simulate(machine, traj.shifted(-T0), [0.0, twin.model.time_s - T0])
    assert np.max(np.abs(twin.model.temperature_c - ref.temperature_c[-1])) < 0.05
    out = twin.outputs()
    assert out.offset_m == pytest.approx(float(ref.deviation_um([out.x_m])[-1, 0]) * 1e-6,
                                         abs=0.1e-6)
    # the straight line is the least-squares fit of the offline deviation over the travel
    targets = np.linspace(0.0, machine.screw.travel_m, 81)
    want_slope, want_offset = np.polyfit(targets, ref.deviation_um(targets)[-1] * 1e-6, 1)
    offset, slope, ref_x = out.compensation
    assert ref_x == 0.0
    assert offset == pytest.approx(want_offset, abs=0.1e-6)
    assert slope == pytest.approx(want_slope, abs=0.2e-6)
    assert abs(slope - offset) > 1e-6  # a swap of the two would not pass
    # what the sensors should read: the offline field, the nut where the axis is now
    want_c = sensor_temperatures(twin.model, ref.temperature_c[-1], out.x_m)
    assert set(out.predicted_c) == set(want_c) == {'front_bearing', 'rear_bearing', 'nut'}
    for name, value in want_c.items():
        assert out.predicted_c[name] == pytest.approx(value, abs=0.05)


def test_stepping_every_second_is_as_good_as_every_sample():
    """
    The node advances the model every ``min_step_s`` (1 s), not every 0.1 s.

    Against a twin stepped on every sample, the offset published in between
    (from a state up to 1 s old, at the current position) is within 0.1 um,
    and once both are at the same time their states agree within 0.01 K.
    """
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    every, lazy = make_twin()[0], make_twin()[0]
    worst, steps = 0.0, 0
    for t in np.arange(T0, T0 + 300.0, 0.1):
        x = float(traj.position_m(t))
        every.on_joint_sample(float(t), x, T0)
        lazy.on_joint_sample(float(t), x, T0)
        every.update()
        before = lazy.model.time_s
        if lazy.update(min_span_s=1.0):
            steps += 1
            assert lazy.model.time_s - before >= 1.0
        else:
            assert lazy.model.time_s == before
        worst = max(worst, abs(every.offset_m() - lazy.offset_m()))
    assert 250 <= steps <= 300
    assert 0.0 < worst < 0.1e-6
    lazy.update()
    assert lazy.model.time_s == every.model.time_s
    assert np.max(np.abs(every.model.temperature_c - lazy.model.temperature_c)) < 0.01


def test_a_fast_axis_steps_every_step_samples():
    """At 1 kHz the model steps every STEP_SAMPLES samples, not once per second."""
    twin, _ = make_twin()
    twin.on_joint_sample(T0, 0.3, T0)
    for k in range(1, STEP_SAMPLES):
        twin.on_joint_sample(T0 + 0.001 * k, 0.3 + 1e-5 * k, T0)
    assert not twin.update(min_span_s=1.0)
    twin.on_joint_sample(T0 + 0.001 * STEP_SAMPLES, 0.301, T0)
    assert twin.update(min_span_s=1.0)
    assert twin.model.time_s == pytest.approx(T0 + 0.1)


def test_outputs_are_one_object_per_state():
    """Publications between model steps repeat the same outputs (built once)."""
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    twin, _ = make_twin()
    feed(twin, traj, T0, T0 + 5.0)
    out = twin.outputs()
    assert twin.outputs() is out
    twin.on_joint_sample(T0 + 5.5, 0.3, T0)
    assert not twin.update(min_span_s=1.0) and twin.outputs() is out
    assert twin.update(min_span_s=0.4)
    new = twin.outputs()
    assert new is not out and new.stamp_s == T0 + 5.5 and new.x_m == 0.3


def test_reconfigure_takes_limits_and_refuses_the_model_parameters():
    twin, _ = make_twin()
    twin.on_joint_sample(T0, 0.3, T0)
    assert not twin.on_joint_sample(T0 + 0.1, 0.806, T0).accepted  # 1 mm beyond the margin
    twin.reconfigure(dataclasses.replace(twin.params, travel_margin_m=0.01,
                                         max_offset_m=1e-6))
    assert twin.on_joint_sample(T0 + 0.2, 0.806, T0).accepted
    assert twin.guards['offset'].limits.max_offset_m == 1e-6
    with pytest.raises(ParameterError, match='dx_m: cannot change while running'):
        twin.reconfigure(dataclasses.replace(twin.params, dx_m=0.002))


def test_reconfigure_applies_to_the_outputs_of_the_current_state():
    """A new reference position shows in the line of the same state, without a model step."""
    twin, _ = make_twin()
    for k in range(30):
        twin.on_joint_sample(T0 + 0.1 * k, 0.2 + 0.01 * k, T0)
    twin.update()
    before = twin.outputs()
    offset, slope, ref = before.compensation
    twin.reconfigure(dataclasses.replace(twin.params, reference_position_m=0.4))
    after = twin.outputs()
    assert after is not before and after.stamp_s == before.stamp_s
    # the same line told from the new reference (its offset there slew-limited from the
    # last one published, at no stamp time since: held)
    assert ref == 0.0 and after.compensation[2] == 0.4
    assert after.compensation[1] == pytest.approx(slope, rel=1e-12)
    assert after.compensation[0] == offset


def test_config_marks_exactly_the_dynamic_parameters():
    """The shipped thermal_model.yaml says which parameters are [dynamic]: the same as the code."""
    marked = set()
    keys = set()
    for line in default_config('thermal_model.yaml').read_text().splitlines():
        key = line.strip().split(':')[0]
        if line.startswith('    ') and ':' in line:
            keys.add(key)
            if '[dynamic]' in line:
                marked.add(key)
    assert keys == {f.name for f in dataclasses.fields(TwinParams)} | {
        f.name for f in dataclasses.fields(NodeParams)}
    assert marked == DYNAMIC_PARAMS


def test_gap_rests_the_nut_and_jumps_reset():
    twin, logs = make_twin()
    twin.on_joint_sample(T0, 0.2, T0)
    twin.on_joint_sample(T0 + 0.1, 0.21, T0)
    assert twin.on_joint_sample(T0 + 60.0, 0.5, T0).accepted
    assert twin.inputs[JOINT_INPUT].rejected['gap'] == 1
    assert twin.model.time_s == T0 + 60.0
    warm = twin.model.temperature_c.max()
    assert twin.on_joint_sample(T0 + 10.0, 0.5, T0).accepted  # 50 s back: clock jump
    assert twin.resets == 1 and twin.model.time_s == T0 + 10.0
    assert twin.model.temperature_c.max() <= warm
    assert any('clock jump back' in text and 'initial state' in text for _, text in logs)
    assert twin.on_joint_sample(T0 + 1e7, 0.5, T0).accepted  # far ahead: clock jump
    assert twin.resets == 2


def test_restart_with_checkpoint_is_within_0p1_k(tmp_path):
    cond = load_conditions()['2']
    traj = Trajectory.from_condition(cond, start_s=T0)
    whole, _ = make_twin()
    first, _ = make_twin(tmp_path)
    feed(whole, traj, T0, T0 + 1900.0, rate_hz=5.0)
    feed(first, traj, T0, T0 + 1800.0, rate_hz=5.0)
    assert first.save() is not None
    # the node is down for 3 s, then restarts and reads the checkpoint
    second, logs = make_twin(tmp_path)
    cold, _ = make_twin(tmp_path, restore_checkpoint=False)
    assert second.saved is not None and cold.saved is None
    for twin in (second, cold):
        feed(twin, traj, T0 + 1803.0, T0 + 1900.0, rate_hz=5.0)
    assert second.restored == 1
    assert any('from the checkpoint' in text for _, text in logs)
    assert np.max(np.abs(second.model.temperature_c - whole.model.temperature_c)) <= 0.1
    assert np.max(np.abs(cold.model.temperature_c - whole.model.temperature_c)) > 1.0


def test_stale_or_foreign_checkpoint_is_not_restored(tmp_path):
    first, _ = make_twin(tmp_path)
    first.on_joint_sample(T0, 0.2, T0)
    first.save()
    late, logs = make_twin(tmp_path)
    late.on_joint_sample(T0 + 7200.0, 0.2, T0)
    assert late.restored == 0 and 'initial state' in late.state_origin
    other, logs = make_twin(tmp_path, dx_m=0.002)
    assert other.saved is None
    assert any('another machine' in text for _, text in logs)
    (tmp_path / 'ckpt.npz').write_bytes(b'garbage')
    broken, logs = make_twin(tmp_path)
    assert broken.saved is None and any('not a thermal_model checkpoint' in t for _, t in logs)


def test_bad_parameters_name_the_key():
    with pytest.raises(ParameterError, match='solver'):
        TwinParams(solver='magic')
    with pytest.raises(ParameterError, match='ambient_sensors'):
        TwinParams(sensors=('nut',))
    with pytest.raises(ParameterError, match='dx_m'):
        TwinParams.from_values({'dx_m': -1.0}, 'f.yaml: ')


def test_the_twin_runs_a_model_file_with_effects(tmp_path):
    """A model.yaml from close-loop (effects included) runs in the node as it is."""
    import dataclasses

    import yaml

    from ballscrew_thermal.core import effects
    from ballscrew_thermal.core.params import default_config, machine_to_mapping
    machine = dataclasses.replace(load_machine(), effects={
        'structure_growth': {'coeff_um_per_m': 20.0, 'tau_s': 600.0},
        'sensor_lag': {'tau_s': 300.0, 'gain': 0.5},
        'motor_heat': {'power_w': 5.0, 'tau_s': 600.0}})
    model_file = tmp_path / 'model.yaml'
    model_file.write_text(yaml.safe_dump(machine_to_mapping(machine)))
    assert default_config('dk1200_x_axis.yaml').exists()
    cond = load_conditions()['2']
    traj = Trajectory.from_condition(cond).shifted(T0)
    plain, _ = make_twin(dx_m=0.004)
    with_effects, _ = make_twin(dx_m=0.004, machine_file=str(model_file))
    feed(plain, traj, T0, T0 + 1800.0)
    lag = []  # (model time, shaft's rise) at each read, as the node reads at each publication
    for start in np.arange(T0, T0 + 1800.0, 10.0):
        feed(with_effects, traj, float(start), float(start) + 10.0)
        x = with_effects.x_m
        shaft = with_effects.model.sensors_c(x)['front_bearing']
        read = with_effects.predicted_sensors_c(x)['front_bearing']
        lag.append((with_effects.model.time_s, shaft - 20.0))
    # the same model run in one go by the batch form of the effects
    kw = effects.model_kwargs(machine, traj, with_effects.model.faces_m)
    ambient = kw.pop('ambient')
    batch = ScrewModel(machine, dx_m=0.004, **kw)
    batch.reset(time_s=T0)
    batch.advance(traj, with_effects.model.time_s, ambient)
    act = float(effects.Activity(traj, 600.0).value(with_effects.model.time_s))
    expected = float(batch.deviation_m([x])[0]) + 20e-6 * x * act
    assert with_effects.offset_m(x) == pytest.approx(expected, abs=0.3e-6)
    assert with_effects.offset_m(x) > plain.offset_m(x) + 5e-6
    assert with_effects.model.temperature_c[0] > plain.model.temperature_c[0] + 0.5
    # the housing sensor reads half the shaft's rise through a 300 s first-order lag, each
    # read's rise held since the previous read: y_k = y_(k-1) a_k + rise_k (1 - a_k)
    lagged = lag[0][1]
    for (t_prev, _), (t_k, rise_k) in zip(lag, lag[1:]):
        a_k = np.exp(-(t_k - t_prev) / 300.0)
        lagged = lagged * a_k + rise_k * (1.0 - a_k)
    assert read == pytest.approx(20.0 + 0.5 * lagged, abs=1e-9)
    assert read < 20.0 + 0.5 * (shaft - 20.0) - 0.05  # the lag shows: the shaft is warming
    assert with_effects.outputs().predicted_c['front_bearing'] == pytest.approx(read)


def test_effect_states_are_checkpointed_and_reset_cold(tmp_path):
    """Warm-up activities and lagged sensors survive a restart; a cold start clears them."""
    import yaml

    from ballscrew_thermal.core import effects
    from ballscrew_thermal.core.params import machine_to_mapping
    machine = dataclasses.replace(load_machine(), effects={
        'structure_growth': {'coeff_um_per_m': 20.0, 'tau_s': 600.0},
        'sensor_lag': {'tau_s': 300.0, 'gain': 0.5}})
    model_file = tmp_path / 'model.yaml'
    model_file.write_text(yaml.safe_dump(machine_to_mapping(machine)))
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    first, _ = make_twin(tmp_path, dx_m=0.004, machine_file=str(model_file))
    feed(first, traj, T0, T0 + 600.0)
    first.predicted_sensors_c(first.x_m)
    saved = first.save()
    # the live activity is the batch form's first-order lag of the motion, at the same time
    want = float(effects.Activity(traj, 600.0).value(first.model.time_s))
    assert saved.effects['activity']['structure_growth'] == pytest.approx(want, abs=1e-3)
    assert want > 0.5
    assert set(saved.effects['lag']) == {'front_bearing', 'rear_bearing', 'nut'}
    second, _ = make_twin(tmp_path, dx_m=0.004, machine_file=str(model_file))
    second.on_joint_sample(T0 + 600.5, float(traj.position_m(T0 + 600.5)), T0)
    assert second.restored == 1
    assert second.effects.activity == pytest.approx(first.effects.activity, abs=1e-3)
    x = second.x_m
    assert second.offset_m(x) == pytest.approx(first.offset_m(x), abs=0.05e-6)
    second.on_joint_sample(T0, 0.3, T0)  # 600 s back: a clock jump, no checkpoint fits
    assert second.resets == 1 and second.effects.activity == {'structure_growth': 0.0}


def test_the_twin_drives_effects_by_the_measured_motor_and_structure(tmp_path):
    """A model.yaml with driven forms: the node's inputs drive motor heat and structure growth."""
    import yaml

    from ballscrew_thermal.core.params import machine_to_mapping
    machine = dataclasses.replace(load_machine(), effects={
        'motor_heat': {'gain_w_per_k': 0.5, 'tau_s': 300.0},
        'structure_growth': {'slide_um_per_m_k': 0.0, 'slide_um_per_k': 0.0,
                             'slide_um_per_m2_k': 0.0, 'beam_um_per_m_k': 5.0,
                             'beam_um_per_k': 1.0, 'beam_um_per_m2_k': 0.0, 'tau_s': 60.0}})
    model_file = tmp_path / 'model.yaml'
    model_file.write_text(yaml.safe_dump(machine_to_mapping(machine)))
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    driven, _ = make_twin(dx_m=0.004, machine_file=str(model_file))
    plain, _ = make_twin(dx_m=0.004)
    for twin in (driven, plain):
        for k, t in enumerate(np.arange(T0, T0 + 1800.0, 0.1)):
            twin.on_joint_sample(float(t), float(traj.position_m(t)), float(t))
            if k % 10 == 0:  # 1 Hz: the motor 15 K above the air, the beam 2 K warmer later
                for name, value in (('ambient_1', 20.0), ('motor', 35.0), ('beam', 20.0 + (
                        2.0 if t > T0 + 60.0 else 0.0))):
                    twin.on_temperature(name, name, float(t), value, float(t))
                twin.update()
    # the coupling heat (0.5 W/K x 15 K = 7.5 W at the front end) warms the front seat
    assert driven.model.temperature_c[0] > plain.model.temperature_c[0] + 1.0
    # the beam's 2 K rise since the cold start, lagged 60 s and long settled, adds
    # (5 um/m/K x + 1 um/K) 2 K
    x = driven.x_m
    extra = driven.offset_m(x) - driven.model.deviation_m([x])[0]
    assert extra == pytest.approx(1e-6 * (5.0 * x + 1.0) * 2.0, rel=1e-3)
    # a driven machine file with no motor topic is refused, naming the parameter
    with pytest.raises(ParameterError, match=r'sensors: effects\.motor_heat is driven by the '
                                             r'measured motor'):
        make_twin(dx_m=0.004, machine_file=str(model_file),
                  sensors=('front_bearing', 'rear_bearing', 'nut', 'ambient_1', 'ambient_2',
                           'beam'))


def test_the_twin_drives_the_node_form_by_the_motor_and_the_front_bearing(tmp_path):
    """A lumped coupling node live: its heat from the motor, front bearing and air sensors."""
    import yaml

    from ballscrew_thermal.core.params import machine_to_mapping
    # steady readings: 0.4 W/K x (35 - 22) K + 0.1 W/K x (35 - 20) K = 6.7 W, which the
    # driven form gives as 6.7 / 15 W/K times the motor's 15 K (its lag starts settled)
    forms = {'node': {'gap_w_per_k': 0.4, 'lagged_gap_w_per_k': 0.0, 'rise_w_per_k': 0.1,
                      'lagged_rise_w_per_k': 0.0, 'tau_s': 300.0},
             'driven': {'gain_w_per_k': 6.7 / 15.0, 'tau_s': 60.0}}
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    twins = {}
    for name, motor in forms.items():
        model_file = tmp_path / f'{name}.yaml'
        model_file.write_text(yaml.safe_dump(machine_to_mapping(dataclasses.replace(
            load_machine(), effects={'motor_heat': motor}))))
        twins[name], _ = make_twin(dx_m=0.004, machine_file=str(model_file), observer='off')
    twins['plain'], _ = make_twin(dx_m=0.004, observer='off')  # the effect, not a filter
    for twin in twins.values():
        for k, t in enumerate(np.arange(T0, T0 + 900.0, 0.1)):
            twin.on_joint_sample(float(t), float(traj.position_m(t)), float(t))
            if k % 10 == 0:
                for name, value in (('ambient_1', 20.0), ('motor', 35.0),
                                    ('front_bearing', 22.0)):
                    twin.on_temperature(name, name, float(t), value, float(t))
                twin.update()
    rise = twins['node'].model.temperature_c - twins['plain'].model.temperature_c
    assert rise[0] > 1.0
    assert np.abs(twins['node'].model.temperature_c - twins['driven'].model.temperature_c
                  ).max() < 1e-3 * rise[0]
    with pytest.raises(ParameterError, match=r'sensors: effects\.motor_heat is driven by the '
                                             r'measured motor and front_bearing'):
        make_twin(dx_m=0.004, machine_file=str(tmp_path / 'node.yaml'),
                  sensors=('rear_bearing', 'nut', 'ambient_1', 'ambient_2', 'motor'))


def test_interp_of_one_value_is_numpys():
    """The per-sample offset's interpolation gives np.interp's value bit for bit."""
    rng = np.random.default_rng(3)
    xp = np.linspace(0.0, 1.2, 1801)
    fp = rng.normal(0.0, 1e-5, xp.size)
    xs = [*rng.uniform(-0.1, 1.3, 5000).tolist(), *xp.tolist(), -1e-12, 1.2 + 1e-12]
    for values in (fp, np.where(np.arange(xp.size) % 97 == 5, np.inf, fp)):
        for fps in (values.tolist(), values):  # the floats, or the array (a state's first)
            got = np.array([interp(x, xp.tolist(), fps) for x in xs])
            np.testing.assert_array_equal(got, np.interp(xs, xp, values))
    assert np.isnan(interp(float('nan'), xp.tolist(), fp.tolist()))


def test_a_state_s_first_offset_is_its_later_ones():
    """The first offset of a state reads the growth array, the later ones its floats."""
    twin, _ = make_twin(dx_m=0.004)
    for t in np.arange(T0, T0 + 60.0, 0.1):
        twin.on_joint_sample(float(t), 0.4 + 0.3 * np.sin(float(t - T0) / 5.0), float(t))
    twin.update()
    xs = [-0.05, 0.0, 0.123, 0.4, 0.8, 0.85, *np.linspace(0.0, 0.8, 101).tolist()]
    for x in xs:
        twin._view = None  # a new view: the state's first offset again
        first = twin.offset_m(x)
        assert [twin.offset_m(x) for _ in range(2)] == [first, first]
        assert type(first) is float


def test_machine_file_is_a_path_or_a_shipped_name(tmp_path, monkeypatch):
    """A path as given; a bare name not there is a shipped file; neither names both places."""
    monkeypatch.chdir(tmp_path)
    assert machine_path('') is None
    assert machine_path('example_y_axis.yaml') == str(default_config('example_y_axis.yaml'))
    (tmp_path / 'example_y_axis.yaml').write_text('mine')
    assert machine_path('example_y_axis.yaml') == 'example_y_axis.yaml'  # the user's own
    assert machine_path('sub/my.yaml') == 'sub/my.yaml'  # a path: load_machine says if missing
    with pytest.raises(ParameterError) as err:
        machine_path('nope.yaml')
    assert str(err.value) == (f'nope.yaml: no such file (looked for {tmp_path / "nope.yaml"} '
                              f'and in {default_config("dk1200_x_axis.yaml").parent})')
