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

"""The twin with its observer over plant data: fluxes, the monitor, checkpoints, the air."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from ballscrew_thermal.core.params import load_conditions, load_machine, MachineModel
from ballscrew_thermal.core.plant import EPOCH_S, run_plant
from ballscrew_thermal.io.dataset import Dataset, dataset_in_memory
from ballscrew_thermal.nodes.replay import feed
from ballscrew_thermal.twin.health import OK, WARN
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

pytestmark = pytest.mark.xdist_group('twin_observer')

#: The plant's boundary off the machine file (the fluxes the filter must find).
FACTORS = {'q_front_w_per_m2': 1.2, 'q_nut_w_per_m2': 0.85}
SOURCE_ON_S = 3600.0


def _dataset(machine: MachineModel, effects: Any = None, seed: int = 5,
             factors: Any = None) -> Dataset:
    truth = machine
    if factors:
        truth = dataclasses.replace(machine, boundary=dataclasses.replace(
            machine.boundary, **{k: getattr(machine.boundary, k) * f for k, f in factors.items()}))
    return dataset_in_memory(run_plant(truth, load_conditions()['2'], effects, seed=seed))


@pytest.fixture(scope='module')
def machine() -> MachineModel:
    return load_machine()


@pytest.fixture(scope='module')
def data(machine: MachineModel) -> dict[str, Dataset]:
    source = {'unexplained_source': {'start_m': 0.8, 'step_m': 0.1, 'q_00': 0.0, 'q_01': 40.0,
                                     'q_02': 0.0, 'on_s': SOURCE_ON_S}}
    return {'clean': _dataset(machine), 'boundary': _dataset(machine, factors=FACTORS, seed=6),
            'source': _dataset(machine, source, seed=7)}


def _replay(dataset: Dataset, machine: MachineModel, mode: str, **kw: Any) -> tuple[Twin, float]:
    """
    Run the twin over the data set; return it and the deviation RMSE at the sweeps [um].

    The twin's ``/diagnostics`` when the monitor first flags are kept in ``twin.at_flag``.
    """
    twin = Twin(TwinParams(dx_m=0.01, dt_s=30.0, observer=mode, **kw), machine)
    twin.at_flag = None  # type: ignore[attr-defined]
    sweeps, k, err = list(dataset.sweeps), 0, []
    for stamp in feed(twin, dataset, [s for s in dataset.sensors if s in twin.inputs], 1.0):
        twin.update()
        if twin.monitor is not None and twin.monitor.flags and twin.at_flag is None:
            twin.at_flag = twin.diagnostics(stamp)  # type: ignore[attr-defined]
        while k < len(sweeps) and sweeps[k].stamp_s <= stamp:
            dev = twin.model.deviation_m(sweeps[k].target_m)
            err.append(1e6 * dev - sweeps[k].deviation_um)
            k += 1
    return twin, float(np.sqrt(np.mean(np.concatenate(err) ** 2)))


@pytest.fixture(scope='module')
def replays(data: dict[str, Dataset], machine: MachineModel) -> dict[str, tuple[Twin, float]]:
    return {f'{name}/{mode}': _replay(data[name], machine, mode)
            for name in data for mode in ('off', 'state+fluxes')}


def test_fluxes_converge_to_the_plants(replays: dict[str, tuple[Twin, float]]) -> None:
    """The multipliers end near the plant's x1..x3 over the machine file's, within 3 sd."""
    twin, _ = replays['boundary/state+fluxes']
    assert twin.observer is not None
    truth = np.array([FACTORS.get(k, 1.0) for k in
                      ('q_front_w_per_m2', 'q_rear_w_per_m2', 'q_nut_w_per_m2')])
    est, sd = twin.observer.flux, twin.observer.flux_sd()
    # nearer the plant than the file is, and the plant within 2.5 sd
    moved = truth != 1.0
    assert np.all(np.abs(est - truth)[moved] < 0.6 * np.abs(1.0 - truth)[moved]), (est, sd)
    assert np.all(np.abs(est - truth) < 2.5 * sd), (est, sd)
    assert np.all(sd < 0.1)


def test_observer_cuts_the_error_off_nominal(replays: dict[str, tuple[Twin, float]]) -> None:
    """With the fluxes off by 15-20 %, the deviation error falls to the noise."""
    off, fluxes = replays['boundary/off'][1], replays['boundary/state+fluxes'][1]
    assert fluxes < 0.6 * off, (off, fluxes)


def test_observer_no_worse_on_clean_data(replays: dict[str, tuple[Twin, float]]) -> None:
    off, fluxes = replays['clean/off'][1], replays['clean/state+fluxes'][1]
    assert fluxes < 1.1 * off, (off, fluxes)


def test_monitor_silent_on_clean_data(replays: dict[str, tuple[Twin, float]]) -> None:
    twin, _ = replays['clean/state+fluxes']
    assert twin.monitor is not None
    assert twin.monitor.history == []
    for sensor in twin.observer.sensors:  # type: ignore[union-attr]
        nis, _, count = twin.monitor.window(sensor)
        assert count > 100 and 0.2 < nis < 2.0


def test_monitor_flags_a_source_and_names_it(replays: dict[str, tuple[Twin, float]]) -> None:
    """A 4-W source switched on after an hour: flagged within 30 min, named a source."""
    twin, _ = replays['source/state+fluxes']
    assert twin.monitor is not None and twin.monitor.history
    first = min(twin.monitor.history, key=lambda f: f.flagged_s)
    assert 0.0 < first.flagged_s - EPOCH_S - SOURCE_ON_S <= 1800.0
    assert first.effect.startswith('unexplained_source'), first.text()
    status = [s for s in twin.at_flag if s.name.endswith('observer')]  # type: ignore
    assert status and status[0].level == WARN and 'unexplained_source' in status[0].message
    # consistent again by the end of the run: OK, the finding kept as the last flag
    status = [s for s in twin.diagnostics(twin.model.time_s) if s.name.endswith('observer')]
    assert status[0].level == OK
    assert 'unexplained_source' in dict(status[0].values)['last_flag']


def test_checkpoint_keeps_the_fluxes(tmp_path: Any, replays: dict[str, tuple[Twin, float]],
                                     machine: MachineModel) -> None:
    """A restart from the checkpoint goes on with the adapted multipliers and covariance."""
    twin, _ = replays['boundary/state+fluxes']
    assert twin.observer is not None
    twin.checkpoint_path = tmp_path / 'ckpt.npz'
    saved = twin.save()
    assert saved is not None
    again = Twin(twin.params, machine, checkpoint_path=tmp_path / 'ckpt.npz')
    again.on_joint_sample(saved.time_s + 0.01, saved.x_m, 0.0)  # 10 ms of prediction since
    assert again.observer is not None
    np.testing.assert_allclose(again.observer.flux, twin.observer.flux)
    scale = np.abs(twin.observer.covariance).max()
    np.testing.assert_allclose(again.observer.covariance, twin.observer.covariance,
                               rtol=0.1, atol=0.01 * scale)
    assert np.abs(again.observer.initial_covariance() - twin.observer.covariance).max() \
        > 10.0 * scale  # a cold start would be far off
    assert again.state_origin.startswith('checkpoint')


def test_cold_start_takes_the_air(machine: MachineModel) -> None:
    """The cold field and the growth's reference follow the air over the first minute."""
    twin = Twin(TwinParams(dx_m=0.01), machine)
    twin.on_joint_sample(100.0, 0.1, 0.0)
    assert twin.model.initial_c == machine.ambient_c
    for k, value in enumerate((21.0, 21.6, 21.3, 21.5)):  # the mean, not one of them
        twin.on_temperature('ambient_1', 'ambient_1', 100.0 + k, value, 0.0)
        twin.on_joint_sample(100.5 + k, 0.1, 0.0)
        twin.update()
    assert twin.model.initial_c == pytest.approx(21.35)
    assert twin.offset_m() == pytest.approx(0.0, abs=1e-9)
    twin.on_temperature('ambient_1', 'ambient_1', 200.0, 25.0, 0.0)  # after the minute
    twin.on_joint_sample(200.5, 0.1, 0.0)
    assert twin.model.initial_c == pytest.approx(21.35)


def test_a_new_machine_file_keeps_the_state(tmp_path: Any, machine: MachineModel) -> None:
    """Reloading model.yaml while running: field, time and observer go on, no restart."""
    import yaml

    from ballscrew_thermal.core.errors import ParameterError
    from ballscrew_thermal.core.params import machine_to_mapping

    twin = Twin(TwinParams(dx_m=0.01, log_period_s=0.0, observer='state+fluxes'), machine)
    traj_x = [0.1 + 0.3 * abs(((k * 0.2 * 0.09) % 1.6) - 0.8) for k in range(3000)]
    for k, x in enumerate(traj_x[:1500]):
        twin.on_joint_sample(100.0 + 0.2 * k, x, 0.0)
        if k % 5 == 0:
            twin.on_temperature('nut', 'nut', 100.0 + 0.2 * k, 20.3, 0.0)
            twin.update()
    before = twin.model.temperature_c.copy()
    time_s, offset = twin.model.time_s, twin.offset_m()
    covariance = twin.observer.covariance.copy()  # type: ignore[union-attr]
    calibrated = dataclasses.replace(machine, boundary=dataclasses.replace(
        machine.boundary, q_nut_w_per_m2=500.0))
    path = tmp_path / 'model.yaml'
    path.write_text(yaml.safe_dump(machine_to_mapping(calibrated)))
    twin.reconfigure(dataclasses.replace(twin.params, machine_file=str(path)))
    assert twin.machine.boundary.q_nut_w_per_m2 == 500.0
    np.testing.assert_array_equal(twin.model.temperature_c, before)
    assert twin.model.time_s == time_s and twin.offset_m() == pytest.approx(offset, abs=1e-12)
    r = twin.observer.rates.size  # type: ignore[union-attr]
    np.testing.assert_array_equal(twin.observer.covariance[:r, :r],  # type: ignore[union-attr]
                                  covariance[:r, :r])
    np.testing.assert_array_equal(twin.observer.flux, np.ones(3))  # type: ignore[union-attr]
    obs = twin.observer
    assert obs is not None
    fluxes = obs.flux_index
    np.testing.assert_array_equal(obs.covariance[fluxes, fluxes],
                                  obs.initial_covariance()[fluxes, fluxes])
    obs.flux[0] = 2.0  # the new model's heat takes the new observer's multipliers
    assert twin.model.heat_scale is not None
    assert twin.model.heat_scale(twin.model.temperature_c, 1.0, np.zeros(1))[0] == 2.0
    obs.flux[0] = 1.0
    for k, x in enumerate(traj_x[1500:], start=1500):
        twin.on_joint_sample(100.0 + 0.2 * k, x, 0.0)
    assert twin.update() and twin.resets == 0
    assert twin.model.time_s == pytest.approx(100.0 + 0.2 * 2999)
    # a screw of another length cannot take the state: refused, the running model unchanged
    longer = dataclasses.replace(machine, screw=dataclasses.replace(machine.screw, length_m=2.0))
    other = tmp_path / 'longer.yaml'
    other.write_text(yaml.safe_dump(machine_to_mapping(longer)))
    running = twin.model
    with pytest.raises(ParameterError, match='machine_file: the new screw has 200 cells'):
        twin.reconfigure(dataclasses.replace(twin.params, machine_file=str(other)))
    assert twin.model is running and twin.params.machine_file == str(path)


def test_the_machine_files_effect_heat_adapts(machine: MachineModel) -> None:
    """A file's source at half the plant's: its multiplier goes to 2, published with its sd."""
    def source(q: float) -> dict[str, dict[str, float]]:
        return {'unexplained_source': {'start_m': 0.8, 'step_m': 0.1, 'q_00': 0.0, 'q_01': q,
                                       'q_02': 0.0}}

    data = _dataset(machine, source(40.0), seed=8)
    twin, rmse = _replay(data, dataclasses.replace(machine, effects=source(20.0)), 'state+fluxes')
    assert twin.observer is not None and twin.observer.multipliers == 4
    est, sd = twin.observer.flux, twin.observer.flux_sd()
    assert abs(est[3] - 2.0) < 0.1 and abs(est[3] - 2.0) < 2.5 * sd[3], (est, sd)
    assert np.all(np.abs(est[:3] - 1.0) < 0.05), (est, sd)
    published = twin.flux_estimates()
    assert published is not None and published.size == 8
    assert published[6] == est[3] and published[7] == sd[3]
    status = next(s for s in twin.diagnostics(twin.model.time_s) if s.name.endswith('observer'))
    values = dict(status.values)
    assert values['effects_heat_multiplier'] == f'{est[3]:.4g}'
    assert values['effects_heat_multiplier_sd'] == f'{sd[3]:.3g}'
    _, off = _replay(data, dataclasses.replace(machine, effects=source(20.0)), 'off')
    assert rmse < 0.7 * off, (rmse, off)


def test_the_signatures_follow_every_span(machine: MachineModel) -> None:
    """Readings every 5 s, model steps every second: the monitor's banks take all steps."""
    twin = Twin(TwinParams(dx_m=0.01), machine)
    assert twin.observer is not None and twin.monitor is not None
    steps = []
    banks = twin.monitor._banks
    step = banks.step
    banks.step = lambda inn, rises: (steps.append(len(inn)), step(inn, rises))[1]  # type: ignore
    predicts = []
    predict = twin.observer.predict
    twin.observer.predict = lambda x: (predicts.append(x), predict(x))[1]  # type: ignore
    for k in range(300):
        t = 100.0 + 0.2 * k
        twin.on_joint_sample(t, 0.2 + 0.001 * k, 0.0)
        if k % 25 == 0:
            twin.on_temperature('nut', 'nut', t, 20.1, 0.0)
        if k % 5 == 0:
            twin.update()
    assert len(predicts) > 50 and len(steps) == len(predicts)
    assert 0 < sum(1 for n in steps if n) < len(steps) // 3


@pytest.mark.parametrize('mode', ['state', 'state+fluxes'])
def test_the_observer_status_has_fluxes_only_when_estimated(mode: str) -> None:
    """In state the fluxes are the file's, not estimates: /diagnostics leaves them out."""
    twin = Twin(TwinParams(dx_m=0.01, observer=mode))
    twin.on_joint_sample(EPOCH_S, 0.3, EPOCH_S)
    twin.on_joint_sample(EPOCH_S + 1.0, 0.31, EPOCH_S + 1.0)
    twin.update()
    status = next(s for s in twin.diagnostics(EPOCH_S + 1.0) if s.name.endswith('observer'))
    values = dict(status.values)
    assert values['mode'] == mode
    if mode == 'state':
        assert not any(k.startswith('q_') for k in values)
        assert twin.flux_estimates() is None
    else:
        estimates = twin.flux_estimates()
        assert estimates is not None
        assert float(values['q_front_w_per_m2']) == pytest.approx(estimates[0], rel=1e-5)
        assert float(values['q_nut_w_per_m2_sd']) == pytest.approx(estimates[5], rel=1e-2)


def test_a_reload_that_fails_half_way_leaves_the_running_twin(machine: MachineModel) -> None:
    """A failure after the new model is built: machine, model, observer and geometry as before."""
    from ballscrew_thermal.core.errors import ParameterError

    twin = Twin(TwinParams(dx_m=0.01), machine)
    before = dict(vars(twin))

    def fail() -> None:
        raise ParameterError('observer: cannot start')

    twin._start_observer = fail  # type: ignore[method-assign]
    with pytest.raises(ParameterError, match='cannot start'):
        twin.reload(dataclasses.replace(machine, ambient_c=machine.ambient_c + 1.0))
    del twin._start_observer
    for name in ('machine', 'effects', 'model', 'fingerprint', 'observer', 'monitor',
                 '_targets_m', '_fit_weights', '_s_at_x0', '_faces'):
        assert getattr(twin, name) is before[name], name
