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
Offline replay: the twin over a measured data set, as fast as it goes.

:func:`replay_dataset` feeds the samples of a
:class:`~ballscrew_thermal.io.dataset.Dataset` to a
:class:`~ballscrew_thermal.twin.twin.Twin` in stamp order (no DDS, no
clock), and writes a new bag with the data set's input messages (copied
byte for byte) and the twin's outputs (the topics of the live node,
received at the model time), so that Foxglove and PlotJuggler show
measured and predicted side by side. If the twin's bad-input rules took no
axis sample, or rejected most samples of an input (positions in mm are
outside the travel, temperatures in K outside the plausible range), the
replay raises :class:`~ballscrew_thermal.core.errors.DatasetError` saying
why and leaves no bag.
"""

from __future__ import annotations

import os
import shutil
from typing import TYPE_CHECKING

import numpy as np

from ballscrew_thermal.core.errors import DatasetError
from ballscrew_thermal.core.response import check_positions, check_temperatures
from ballscrew_thermal.io.bag import BagReader, BagWriter, jazzy_typestore
from ballscrew_thermal.io.dataset import JOINT_TOPIC, TEMPERATURE_PREFIX
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.ros_interface import validity
from ballscrew_thermal.twin.health import JOINT_INPUT
from ballscrew_thermal.twin.twin import predicted_sensors, Twin

if TYPE_CHECKING:
    from ballscrew_thermal.core.params import MachineModel
    from ballscrew_thermal.io.dataset import Dataset
    from ballscrew_thermal.twin.params import TwinParams


def replay_dataset(dataset: Dataset, params: TwinParams, out: str | os.PathLike[str], *,
                   machine: MachineModel | None = None, period_s: float = 1.0,
                   profile_period_s: float = 10.0, storage: str = 'mcap') -> dict[str, int]:
    """
    Run the twin over a data set and write inputs plus outputs into a new bag.

    Parameters
    ----------
    dataset
        A loaded data set.
    params
        Twin parameters (checkpoints are not used offline).
    out
        New bag directory.
    machine
        Machine model; default from ``params.machine_file``.
    period_s, profile_period_s
        Stamp seconds between the small outputs (offset, compensation,
        predicted sensors, diagnostics) and between the profiles.
    storage
        ``'mcap'`` or ``'sqlite3'``.

    Returns
    -------
    dict
        Messages written per topic.

    Raises
    ------
    DatasetError
        The twin took no axis sample or rejected most samples of an input.

    """
    twin = Twin(params, machine)
    kit = messages.rosbags_kit(jazzy_typestore())
    sensors = [s for s in dataset.sensors if s in twin.inputs]
    stamps = [dataset.joint_stamp_s] + [dataset.temperatures[s].stamp_s for s in sensors]
    kinds = np.concatenate([np.full(a.size, k, dtype=np.int64) for k, a in enumerate(stamps)])
    index = np.concatenate([np.arange(a.size) for a in stamps])
    order = np.argsort(np.concatenate(stamps), kind='stable')
    counts: dict[str, int] = {}
    profiles = {params.topic('temperature_profile'), params.topic('growth_profile')}
    with BagWriter(out, storage=storage, split_s=1e9) as writer:
        source = BagReader(dataset.path / 'bag')
        for topic, msgtype in source.topics.items():
            writer.add_topic(topic, msgtype)
        for msg in source.messages(raw=True):
            writer.write(msg.topic, msg.stamp_ns, msg.data)
            counts[msg.topic] = counts.get(msg.topic, 0) + 1
        for topic, msgtype in messages.output_topics(params, predicted_sensors()).items():
            writer.add_topic(topic, msgtype)
        writer.add_topic('/diagnostics', messages.DIAGNOSTIC_ARRAY)

        def emit(with_profiles: bool) -> None:
            twin.update()
            outputs = twin.outputs()
            if outputs is None:
                return
            stamp_ns = int(round(outputs.stamp_s * 1e9))
            health = twin.output_health
            batch = messages.output_messages(kit, params, outputs, {
                'offset': validity(health['offset'].last_level, outputs.offset_m is not None),
                'linear_compensation': validity(health['linear_compensation'].last_level,
                                                outputs.compensation is not None)})
            batch.append(('/diagnostics', messages.diagnostic_array(
                kit, outputs.stamp_s, twin.diagnostics(outputs.stamp_s, 'replay'))))
            if not counts.get(params.topic('cell_positions')):
                batch.append((params.topic('cell_positions'),
                              messages.cell_positions(kit, twin.model.s_m)))
            for topic, msg in batch:
                if topic in profiles and not with_profiles:
                    continue
                writer.write(topic, stamp_ns, msg)
                counts[topic] = counts.get(topic, 0) + 1

        joint = dataset.joint_stamp_s, dataset.position_m
        series = [dataset.temperatures[s] for s in sensors]
        next_out = next_profile = -np.inf
        for k in order:
            kind, i = int(kinds[k]), int(index[k])
            if kind == 0:
                stamp = float(joint[0][i])
                twin.on_joint_sample(stamp, float(joint[1][i]), stamp)
                if stamp >= next_out:
                    profile = stamp >= next_profile
                    emit(profile)
                    next_out = stamp + period_s
                    if profile:
                        next_profile = stamp + profile_period_s
            else:
                ts = series[kind - 1]
                stamp = float(ts.stamp_s[i])
                twin.on_temperature(sensors[kind - 1], sensors[kind - 1], stamp,
                                    float(ts.temperature_c[i]), stamp)
        emit(True)
    try:
        _check_rejections(twin, dataset, sensors)
    except DatasetError:
        shutil.rmtree(out, ignore_errors=True)  # made by BagWriter: out did not exist
        raise
    return counts


def _check_rejections(twin: Twin, dataset: Dataset, sensors: list[str]) -> None:
    """Raise if the twin took no axis sample or rejected most samples of an input."""
    p = twin.params
    inputs = [(JOINT_INPUT, JOINT_TOPIC, dataset.joint_stamp_s.size)] + [
        (s, TEMPERATURE_PREFIX + s, dataset.temperatures[s].stamp_s.size) for s in sensors]
    for name, topic, total in inputs:
        health = twin.inputs[name]
        rejected = health.dropped
        if sum(rejected.values()) <= health.accepted and (health.accepted or name != JOINT_INPUT):
            continue
        why = (f'the twin accepted {health.accepted} of {total} samples (rejected: '
               f"{', '.join(f'{k} {v}' for k, v in sorted(rejected.items())) or 'none'}; "
               f'last: {health.last_reason or "-"}); no bag written')
        try:  # the range found and the unit, where values are out of range
            if name == JOINT_INPUT:
                check_positions(dataset, twin.machine, p.travel_margin_m)
            else:
                check_temperatures(dataset, [name], (p.min_temperature_c, p.max_temperature_c))
        except DatasetError as err:
            raise DatasetError(f'{err}; {why}') from None
        raise DatasetError(f'{dataset.path}: {topic}: {why}')
