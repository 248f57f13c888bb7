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
from typing import Iterator, Sequence, TYPE_CHECKING

import numpy as np

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import DatasetError
from ballscrew_thermal.core.response import check_positions, check_temperatures
from ballscrew_thermal.io.bag import BagReader, BagWriter, cdr
from ballscrew_thermal.io.dataset import JOINT_TOPIC, TEMPERATURE_PREFIX
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.ros_interface import validity
from ballscrew_thermal.twin.health import JOINT_INPUT
from ballscrew_thermal.twin.twin import predicted_sensors, Twin

if TYPE_CHECKING:
    from ballscrew_thermal.core.params import MachineModel
    from ballscrew_thermal.io.dataset import Dataset
    from ballscrew_thermal.twin.params import TwinParams
    from ballscrew_thermal.twin.twin import Outputs


def replay_dataset(dataset: Dataset, params: TwinParams, out: str | os.PathLike[str], *,
                   machine: MachineModel | None = None, period_s: float = 1.0,
                   profile_period_s: float = 10.0, storage: str = 'mcap') -> dict[str, int]:
    """
    Run the twin over a data set and write inputs plus outputs into a new bag.

    Parameters
    ----------
    dataset
        A loaded data set; its input messages are copied from
        :attr:`~ballscrew_thermal.io.dataset.Dataset.messages` when it kept
        them, else read from its bag again.
    params
        Twin parameters (checkpoints are not used offline).
    out
        New bag directory.
    machine
        Machine model; default from ``params.machine_file``.
    period_s, profile_period_s
        Stamp seconds between the small outputs (offset, compensation,
        predicted sensors, diagnostics) and between the profiles; profiles
        go out with the small outputs, so at most one per ``period_s``.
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
    sensors = [s for s in dataset.sensors if s in twin.inputs]
    with BagWriter(out, storage=storage, split_s=1e9) as writer:
        source = BagReader(dataset.path / 'bag')
        for topic, msgtype in source.topics.items():
            writer.add_topic(topic, msgtype)
        writer.write_many(dataset.messages if dataset.messages is not None else (
            (msg.topic, msg.stamp_ns, msg.data) for msg in source.messages(raw=True)))
        for topic, msgtype in messages.output_topics(params, predicted_sensors()).items():
            writer.add_topic(topic, msgtype)
        writer.add_topic('/diagnostics', messages.DIAGNOSTIC_ARRAY)
        encode = _OutputEncoder(params, twin.model.s_m)

        def emit(with_profiles: bool) -> None:
            twin.update()
            outputs = twin.outputs()
            if outputs is not None:
                writer.write_many(encode(twin, outputs, with_profiles))

        next_profile = -np.inf
        for stamp in feed(twin, dataset, sensors, period_s):
            profile = stamp >= next_profile
            emit(profile)
            if profile:
                next_profile = stamp + profile_period_s
        emit(True)
        counts = writer.counts()
    try:
        _check_rejections(twin, dataset, sensors)
    except DatasetError:
        shutil.rmtree(out, ignore_errors=True)  # made by BagWriter: out did not exist
        raise
    return counts


def feed(twin: Twin, dataset: Dataset, sensors: Sequence[str], period_s: float
         ) -> Iterator[float]:
    """
    Give the twin the data set's samples in stamp order, as the node receives them.

    Yields the stamp of an axis sample every ``period_s`` of stamp time (the
    caller updates the twin and takes its outputs there, with the steps
    between these stamps prepared ahead), then nothing more: the caller's
    last outputs follow the last sample.
    """
    stamps = [dataset.joint_stamp_s] + [dataset.temperatures[s].stamp_s for s in sensors]
    kinds = np.concatenate([np.full(a.size, k, dtype=np.int64) for k, a in enumerate(stamps)])
    index = np.concatenate([np.arange(a.size) for a in stamps])
    order = np.argsort(np.concatenate(stamps), kind='stable')
    joint_t, joint_x = dataset.joint_stamp_s.tolist(), dataset.position_m.tolist()
    ahead = _Ahead(twin, dataset, period_s)
    series = [(s, dataset.temperatures[s].stamp_s.tolist(),
               dataset.temperatures[s].temperature_c.tolist(),
               dataset.temperatures[s].variance_c2.tolist()) for s in sensors]
    next_out = -np.inf
    for kind, i in zip(kinds[order].tolist(), index[order].tolist()):
        if kind == 0:
            stamp = joint_t[i]
            twin.on_joint_sample(stamp, joint_x[i], stamp)
            if stamp >= next_out:
                ahead.before_update(stamp)
                yield stamp
                next_out = stamp + period_s
        else:
            sensor, ts, values, variances = series[kind - 1]
            stamp = ts[i]
            twin.on_temperature(sensor, sensor, stamp, values[i], stamp, variances[i])


class _Ahead:
    """
    Prepare the model's steps between the outputs some hundred at a time.

    The twin steps at every output, over the axis samples since the last one;
    :meth:`~ballscrew_thermal.core.solver.ScrewModel.prepare` computes what
    the motion gives those steps in a few array passes. A step whose samples
    the twin did not all take (rejected, a gap) is computed as usual.
    """

    def __init__(self, twin: Twin, dataset: Dataset, period_s: float, steps: int = 500) -> None:
        t = dataset.joint_stamp_s
        self.model, self.steps = twin.model, steps
        order = np.all(np.diff(t) > 0.0) and np.all(np.isfinite(dataset.position_m))
        self.trajectory = Trajectory(t, dataset.position_m) if order and t.size else None
        edges, due = [], -np.inf
        for stamp in t.tolist():  # the stamps the outputs are due at, as replay_dataset's
            if stamp >= due:
                edges.append(stamp)
                due = stamp + period_s
        if t.size and edges[-1] != t[-1]:
            edges.append(float(t[-1]))  # the last output, after the last sample
        self.edges = np.array(edges)
        self.done = 0                   # edges prepared up to (index)

    def before_update(self, stamp_s: float) -> None:
        """Prepare the next steps when the output at ``stamp_s`` is the last one prepared."""
        if self.trajectory is None or self.done >= self.edges.size - 1 or \
                stamp_s < self.edges[self.done]:
            return
        k = int(np.searchsorted(self.edges, stamp_s))
        self.model.prepare(self.trajectory, self.edges[max(k - 1, 0):k + self.steps + 1])
        self.done = k + self.steps


class _OutputEncoder:
    """
    The CDR bytes of the outputs of one model state, as :func:`messages.output_messages`.

    Byte for byte what the typestore makes of the node's messages (checked by
    the tests), built directly: building message objects cost more than the model.
    """

    def __init__(self, params: TwinParams, s_m: np.ndarray) -> None:
        topic = params.topic
        self.joint = params.joint_name
        self.profiles = tuple(topic(name) for name in messages.PROFILE_TOPICS)
        self.offset, self.offset_stamped = topic('offset'), topic('offset_stamped')
        self.line, self.line_stamped = (topic('linear_compensation'),
                                        topic('linear_compensation_stamped'))
        self.line_label = ','.join(messages.COMPENSATION_LABELS)
        self.line_names = messages.compensation_names(self.joint)
        self.predicted = {s: topic(f'predicted/{s}') for s in predicted_sensors()}
        self.fluxes = topic(messages.FLUX_TOPIC)
        self.cells: tuple[str, int, bytes] | None = (
            topic('cell_positions'), 0, cdr.float_array(s_m, 's_m'))

    def __call__(self, twin: Twin, outputs: Outputs,
                 with_profiles: bool) -> list[tuple[str, int, bytes]]:
        """Return ``(topic, stamp_ns, cdr)`` of every output due (profiles when asked)."""
        stamp_ns = int(round(outputs.stamp_s * 1e9))
        sec, nanosec = messages.stamp_parts(outputs.stamp_s)
        health = twin.output_health
        offset, line = outputs.offset_m, outputs.compensation
        batch = []
        if with_profiles:
            batch += [(self.profiles[0], stamp_ns, cdr.float_array(outputs.temperature_c, 'cell')),
                      (self.profiles[1], stamp_ns, cdr.float_array(outputs.growth_m, 'cell'))]
        if offset is not None:
            batch.append((self.offset, stamp_ns, cdr.float64(offset)))
        if line is not None:
            batch.append((self.line, stamp_ns, cdr.float_array(line, self.line_label)))
        batch += [
            (self.offset_stamped, stamp_ns, cdr.joint_state(
                sec, nanosec, validity(health['offset'].last_level, offset is not None),
                [self.joint], [] if offset is None else [offset])),
            (self.line_stamped, stamp_ns, cdr.joint_state(
                sec, nanosec, validity(health['linear_compensation'].last_level,
                                       line is not None),
                self.line_names, [] if line is None else line.tolist()))]
        for sensor, value in outputs.predicted_c.items():
            batch.append((self.predicted[sensor], stamp_ns,
                          cdr.temperature(sec, nanosec, sensor, value)))
        if outputs.fluxes is not None:
            batch.append((self.fluxes, stamp_ns, cdr.float_array(
                outputs.fluxes, messages.flux_label(outputs.fluxes))))
        batch.append(('/diagnostics', stamp_ns, cdr.diagnostic_array(
            sec, nanosec, twin.diagnostics(outputs.stamp_s, 'replay'), 'ballscrew')))
        if self.cells is not None:  # latched: once, with the first outputs
            batch.append(self.cells[:1] + (stamp_ns,) + self.cells[2:])
            self.cells = None
        return batch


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
