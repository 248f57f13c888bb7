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

"""Offline replay: bad data sets refused, the profile rate, the node's messages (no ROS graph)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballscrew_thermal.cli import main
from ballscrew_thermal.core.duty import overlap_m, Trajectory
from ballscrew_thermal.core.errors import DatasetError
from ballscrew_thermal.core.params import load_conditions
from ballscrew_thermal.io.bag import jazzy_typestore, read_bag
from ballscrew_thermal.io.dataset import load_dataset, write_dataset
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.replay import replay_dataset
from ballscrew_thermal.nodes.ros_interface import validity
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

T0 = 1.7e9


def _write(path, scale_x=1.0, kelvin=0.0):  # noqa: ANN001, ANN202
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    t = T0 + np.arange(0.0, 300.0, 0.2)
    tt = T0 + np.arange(0.0, 300.0, 1.0)
    temps = {s: (tt, np.full(tt.size, 20.0 + kelvin)) for s in ('nut', 'ambient_1')}
    return write_dataset(path, joint_stamp_s=t, position_m=scale_x * traj.position_m(t),
                         temperatures=temps, sweeps=([T0 + 300.0] * 2, [0.0, 0.8], [1.0, 2.0]))


def test_positions_in_mm_fail_with_the_reason(tmp_path, capsys):  # noqa: ANN001
    """Positions x1000 replayed with exit 0 and no /axis/thermal/* output."""
    _write(tmp_path / 'ds', scale_x=1000.0)
    out = tmp_path / 'out'
    assert main(['replay', str(tmp_path / 'ds'), '--out', str(out)]) == 1
    err = capsys.readouterr().err
    assert '/axis/joint_states: positions' in err and 'outside the travel 0..0.8 m' in err
    # the two samples at x = 0 pass: most rejected is enough
    assert 'in metres' in err and 'accepted 2 of 1500 samples (rejected: outside_travel' in err
    assert not out.exists()


def test_temperatures_in_kelvin_fail_with_the_reason(tmp_path):  # noqa: ANN001
    ds = load_dataset(_write(tmp_path / 'ds', kelvin=273.15))
    with pytest.raises(DatasetError, match=r'/axis/temperature/(ambient_1|nut): temperatures '
                       r'293\.15\.\.293\.15 degC .*not K.*out_of_range 300'):
        replay_dataset(ds, TwinParams(), tmp_path / 'out')
    assert not (tmp_path / 'out').exists()


def test_most_axis_samples_rejected_fails(tmp_path):  # noqa: ANN001
    """Rejections of any reason count: here one stamp repeated (duplicate_stamp)."""
    ds = load_dataset(_write(tmp_path / 'ds'))
    same = dataclasses.replace(ds, joint_stamp_s=np.full(ds.joint_stamp_s.size, T0))
    with pytest.raises(DatasetError, match=r'/axis/joint_states: the twin accepted 1 of 1500 '
                       r'samples \(rejected: duplicate_stamp 1499; last: duplicate_stamp'):
        replay_dataset(same, TwinParams(), tmp_path / 'out')
    assert not (tmp_path / 'out').exists()
    counts = replay_dataset(ds, TwinParams(), tmp_path / 'good')
    assert counts['/axis/thermal/offset'] > 0


def test_a_bundled_data_set_replays_with_the_machine_file_it_names(tmp_path, capsys):
    """dataset.yaml's ``machine_file: config/dk1200_x_axis.yaml`` is the package's file."""
    from ballscrew_thermal.core.params import default_config
    src = default_config('paper_measured') / 'cond5'
    assert load_dataset(src).machine_file == 'config/dk1200_x_axis.yaml'
    assert main(['replay', str(src), '--out', str(tmp_path / 'out')]) == 0
    assert 'wrote' in capsys.readouterr().out


def test_the_kept_messages_are_the_bag_s_and_replay_the_same(tmp_path):
    """load_dataset(keep_messages=True): the bag's raw messages; the replay copies them."""
    from ballscrew_thermal.io.bag import BagReader
    path = _write(tmp_path / 'ds')
    kept = load_dataset(path, keep_messages=True)
    assert load_dataset(path).messages is None
    assert kept.messages == tuple((m.topic, m.stamp_ns, bytes(m.data))
                                  for m in BagReader(path / 'bag').messages(raw=True))
    counts = [replay_dataset(ds, TwinParams(), tmp_path / name)
              for ds, name in ((kept, 'kept'), (load_dataset(path), 'read'))]
    assert counts[0] == counts[1]
    bags = [[(m.topic, m.stamp_ns, bytes(m.data)) for m in read_bag(tmp_path / name, raw=True)]
            for name in ('kept', 'read')]
    assert bags[0] == bags[1]


def _profile_stamps(out):  # noqa: ANN001, ANN202
    stamps = {}
    for msg in read_bag(out, raw=True, topics=[
            '/axis/thermal/temperature_profile', '/axis/thermal/growth_profile',
            '/axis/thermal/offset']):
        stamps.setdefault(msg.topic.rsplit('/', 1)[1], []).append((msg.stamp_ns - T0 * 1e9) / 1e9)
    return {k: np.array(v) for k, v in stamps.items()}


@pytest.mark.parametrize('options, every_s', [
    ([], 10.0), (['--profile-rate-hz', '0.05'], 20.0), (['--profile-rate-hz', '1'], 1.0),
    (['--profile-period', '30'], 30.0)])
def test_profile_rate_gives_the_profiles_asked_for(tmp_path, options, every_s):
    """300 s, outputs every 1 s: a profile every 1/rate s from the first, and at the end."""
    _write(tmp_path / 'ds')
    assert main(['replay', str(tmp_path / 'ds'), '--out', str(tmp_path / 'out'), *options]) == 0
    got = _profile_stamps(tmp_path / 'out')
    want = np.arange(0.0, 300.0, every_s)
    for name in ('temperature_profile', 'growth_profile'):
        assert got[name].size == want.size + 1
        assert np.allclose(got[name][:-1], want, atol=1e-6)
        assert got[name][-1] == pytest.approx(299.8)  # the last state, as the other outputs
    assert got['offset'].size == 301  # every output still written


def test_profile_rate_above_the_output_rate_is_refused(tmp_path, capsys):  # noqa: ANN001
    _write(tmp_path / 'ds')
    out = tmp_path / 'out'
    assert main(['replay', str(tmp_path / 'ds'), '--out', str(out), '--profile-rate-hz', '2']
                ) == 1
    err = capsys.readouterr().err
    assert err.startswith('ERROR: --profile-rate-hz 2: more profiles than outputs')
    assert '--period-s 1 s' in err and not out.exists()
    assert main(['replay', str(tmp_path / 'ds'), '--out', str(out), '--period-s', '5',
                 '--profile-period', '2']) == 1
    assert '--profile-period 2:' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['replay', str(tmp_path / 'ds'), '--out', str(out), '--profile-rate-hz', '0'])
    assert "argument --profile-rate-hz: '0' must be positive" in capsys.readouterr().err


def test_outputs_are_the_per_sample_messages_of_the_node(tmp_path):
    """
    The replay's bytes against the node's builders on the same twin, sample by sample.

    The reference steps a twin of its own through the samples, fits the line with
    np.polyfit and takes the sensors from the cells' overlaps over the whole screw (the
    computations before the closed forms), and serialises the node's message objects:
    same topics, counts and stamps; values within 1e-15 m and 1e-9 degC.
    """
    ds = load_dataset(_write(tmp_path / 'ds'))
    params = TwinParams()
    counts = replay_dataset(ds, params, tmp_path / 'out')
    ts = jazzy_typestore()
    kit = messages.rosbags_kit(ts)
    twin = Twin(params)
    joints = zip(ds.joint_stamp_s.tolist(), ds.position_m.tolist())
    events = sorted([(t, 0, x) for t, x in joints]
                    + [(t, 1 + k, (s, v)) for k, s in enumerate(ds.sensors)
                       for t, v in zip(ds.temperatures[s].stamp_s.tolist(),
                                       ds.temperatures[s].temperature_c.tolist())],
                    key=lambda e: e[:2])
    want: dict[str, list] = {}
    due = -np.inf

    def output(profiles: bool) -> None:
        twin.update()
        out = twin.outputs()
        x = np.linspace(0.0, twin.machine.screw.travel_m, 81)
        slope, offset = np.polyfit(x, twin.model.deviation_m(x), 1)
        assert out.compensation[:2] == pytest.approx([offset, slope], rel=0, abs=1e-15)
        a, b = twin.model.faces_m[:-1], twin.model.faces_m[1:]
        front = overlap_m(0.0, twin.machine.front_bearing.width_m, a, b)
        assert out.predicted_c['front_bearing'] == pytest.approx(
            front @ out.temperature_c / front.sum(), rel=0, abs=1e-9)
        batch = messages.output_messages(kit, params, out, {
            k: validity(twin.output_health[k].last_level, v is not None)
            for k, v in (('offset', out.offset_m), ('linear_compensation', out.compensation))})
        batch.append(('/diagnostics', messages.diagnostic_array(
            kit, out.stamp_s, twin.diagnostics(out.stamp_s, 'replay'))))
        for topic, msg in batch:
            if profiles or not topic.endswith('_profile'):
                want.setdefault(topic, []).append((int(round(out.stamp_s * 1e9)), msg))

    for t, kind, value in events:
        if kind:
            twin.on_temperature(value[0], value[0], t, value[1], t)
            continue
        twin.on_joint_sample(t, value, t)
        if t >= due:
            output(profiles=(t - T0) % 10.0 < 0.1)
            due = t + 1.0
    output(profiles=True)
    got: dict[str, list] = {}
    for msg in read_bag(tmp_path / 'out'):
        got.setdefault(msg.topic, []).append((msg.stamp_ns, msg.data))
    assert set(want) | {'/axis/thermal/cell_positions'} | {
        f'/axis/temperature/{s}' for s in ds.sensors} | {'/axis/joint_states'} == set(got)
    assert {t: len(v) for t, v in got.items()} == counts
    for topic, msgs in want.items():
        assert [s for s, _ in got[topic]] == [s for s, _ in msgs], topic
        for (_, a), (_, b) in zip(got[topic], msgs):
            if topic == '/diagnostics':
                assert bytes(ts.serialize_cdr(a, messages.DIAGNOSTIC_ARRAY)) == bytes(
                    ts.serialize_cdr(b, messages.DIAGNOSTIC_ARRAY))
            else:
                (va, wa), (vb, wb) = _values(a), _values(b)
                assert wa == wb and len(va) == len(vb), topic
                assert np.allclose(va, vb, rtol=0, atol=1e-9), topic


def _values(msg):  # noqa: ANN001, ANN202
    """Return the numbers of an output message (data, temperature or position), its words."""
    for field in ('data', 'temperature', 'position'):
        if hasattr(msg, field):
            words = (msg.header.frame_id,) if hasattr(msg, 'header') else ()
            return np.atleast_1d(getattr(msg, field)), words
    raise AssertionError(msg)


def test_the_benchmark_counts_what_replay_wrote(tmp_path):
    """benchmarks.replay: a run's counts are replay's, its figures follow from them."""
    from benchmarks.replay import summary, time_replay
    _write(tmp_path / 'ds')
    run = time_replay(tmp_path / 'ds', tmp_path / 'out', ['--profile-period', '20'])
    assert not (tmp_path / 'out').exists()  # removed after the count
    assert run['counts']['/axis/thermal/temperature_profile'] == 16
    assert run['counts']['/axis/joint_states'] == 1500
    figures = summary(run, 300.0, '/axis/thermal/temperature_profile')
    assert figures['messages_written'] == sum(run['counts'].values())
    assert figures['profile_messages'] == 16 and figures['topics'] == len(run['counts'])
    assert figures['realtime_factor'] == round(300.0 / run['wall_s'])
