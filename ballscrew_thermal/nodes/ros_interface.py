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
How the ``thermal_model`` node meets the ROS graph, without rclpy.

:class:`NodeParams` are the node's own parameters beside the twin's: the
reliability of the input subscriptions and whether the stamped outputs are
published. :func:`validity` is the word a stamped output carries (fresh,
limited, held, withheld). :class:`IncompatibleInputs` counts the
incompatible-QoS events of the input subscriptions and turns them into
``/diagnostics`` statuses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import option
from ballscrew_thermal.twin.health import DiagStatus, ERROR, OK

#: ``input_reliability`` values. Best effort matches reliable and best-effort publishers alike.
RELIABILITIES = ('best_effort', 'reliable')
#: ``offset_mode`` values.
OFFSET_MODES = ('per_sample', 'rate')

#: Validity of a stamped output: the model answered this sample within the limits; the guard
#: clamped or slew-limited the value; no new JointState for ``joint_stale_s`` (the value of the
#: last one is repeated); the guard withheld the value (``position`` is empty).
FRESH, LIMITED, HELD, WITHHELD = 'fresh', 'limited', 'held', 'withheld'
VALIDITIES = (FRESH, LIMITED, HELD, WITHHELD)


@dataclass(frozen=True)
class NodeParams:
    """Parameters of the node's ROS side (one ROS parameter per field)."""

    input_reliability: str = option(
        "QoS reliability of the input subscriptions: 'best_effort' matches reliable and "
        "best-effort publishers (as ros2 topic echo); 'reliable' matches reliable "
        'publishers only (an incompatible one is an ERROR in /diagnostics)', 'best_effort')
    offset_mode: str = option(
        "'per_sample': one offset per accepted JointState, the node woken by each; 'rate': "
        'the offset at the latest sample and the line at publish_rate_hz, the samples taken '
        'in batches (a controller that applies offset and slope every cycle)', 'per_sample')
    stamped_outputs: bool = option(
        'also publish offset_stamped and linear_compensation_stamped (sensor_msgs/JointState '
        'with the stamp of the answered sample and the validity in header.frame_id)', True)

    def __post_init__(self) -> None:
        """Check the choices."""
        if self.input_reliability not in RELIABILITIES:
            raise ParameterError(f'input_reliability: {self.input_reliability!r} is not one of '
                                 f'{", ".join(RELIABILITIES)}')
        if self.offset_mode not in OFFSET_MODES:
            raise ParameterError(f'offset_mode: {self.offset_mode!r} is not one of '
                                 f'{", ".join(OFFSET_MODES)}')


def validity(guard_level: str, value_published: bool, held: bool = False) -> str:
    """
    Return the validity word of a stamped output.

    Parameters
    ----------
    guard_level
        The guard's verdict on the value: ``'ok'``, ``'warn'`` (clamped or
        slew-limited) or ``'error'``.
    value_published
        Whether the guard let a value through (False: withheld).
    held
        No new JointState for ``joint_stale_s``: the value is the last one's.

    """
    if not value_published or guard_level == 'error':
        return WITHHELD
    if held:
        return HELD
    return LIMITED if guard_level == 'warn' else FRESH


@dataclass
class _Incompatible:
    topic: str
    events: int = 0                 #: incompatible publishers seen (rmw's total count)
    reported: int = 0               #: events at the last status
    policy: str = ''                #: the last policy that did not match
    now: int = 0                    #: incompatible publishers in the graph at the last look


@dataclass
class IncompatibleInputs:
    """Incompatible-QoS events of the input subscriptions, per input."""

    inputs: dict[str, _Incompatible] = field(default_factory=dict)

    def note(self, name: str, topic: str, total_count: int, policy: str) -> str:
        """Take one event (rmw's cumulative count, the policy's name); return the log line."""
        entry = self.inputs.setdefault(name, _Incompatible(topic))
        entry.events = max(entry.events, int(total_count))
        entry.policy = policy
        return (f'{topic}: a publisher offers a QoS the input subscription cannot match '
                f'({policy}): its messages are not received')

    def look(self, name: str, incompatible_now: int) -> None:
        """Note how many publishers of the input's topic are incompatible now."""
        if name in self.inputs:
            self.inputs[name].now = int(incompatible_now)

    @property
    def topics(self) -> dict[str, str]:
        """Return the inputs with an event so far and their topics."""
        return {name: e.topic for name, e in self.inputs.items()}

    def statuses(self, prefix: str, reliability: str) -> list[DiagStatus]:
        """
        One status per input that had an event: ERROR while one is new or in the graph.

        Back to OK (with the count kept) once no incompatible publisher is left.
        """
        out = []
        for name, e in self.inputs.items():
            new = e.events - e.reported
            e.reported = e.events
            if new or e.now:
                level = ERROR
                message = (f'{e.topic}: {max(new, e.now)} publisher(s) offer a QoS this '
                           f'{reliability} subscription cannot match ({e.policy}); their '
                           'messages are not received'
                           + ('; input_reliability: best_effort matches any reliability'
                              if e.policy == 'RELIABILITY' and reliability == 'reliable'
                              else ''))
            else:
                level, message = OK, f'{e.topic}: no incompatible publisher left'
            out.append(DiagStatus(level, f'{prefix}: input {name} QoS', message, (
                ('topic', e.topic), ('incompatible_qos_events', str(e.events)),
                ('incompatible_publishers_now', str(e.now)), ('last_policy', e.policy),
                ('input_reliability', reliability))))
        return out
