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
The ``thermal_model`` node: the live thermal twin of the axis.

Subscribes to the axis JointState and the sensor temperatures (raw CDR,
decoded by :class:`~ballscrew_thermal.twin.twin.Twin`), advances the model
on the message stamps, and publishes the outputs listed in
:mod:`ballscrew_thermal.nodes.messages` at ``publish_rate_hz`` (wall clock;
the profiles at ``profile_rate_hz``; each output built and sent only while it
has a subscriber),
the offset on every JointState (as Float64 and as ``offset_stamped``, with
the JointState's stamp and a validity word), and ``/diagnostics`` once a
second; with ``offset_mode: rate`` the JointStates are taken in batches and
the offset of the latest goes out at ``publish_rate_hz`` instead. The state
is checkpointed every ``checkpoint_period_s`` and on shutdown.

The inputs are subscribed best effort by default (``input_reliability``), so
that reliable and best-effort publishers (``qos_profile_sensor_data``) both
feed the node; a publisher the subscription cannot match anyway (an
incompatible-QoS event) is an ERROR in ``/diagnostics`` naming the topic
and the policy.

What a controller applies (the offset, the linear compensation) is bounded
by :class:`~ballscrew_thermal.core.guard.OffsetGuard` (``max_offset_m``,
``max_offset_rate_m_per_s``) and not published at all while the model state
is not finite or implausible (the stamped outputs then say ``withheld``,
with no value); ``/diagnostics`` says why (status
``<node>: output offset``). Messages lost on the way in are counted from
the publishers' sequence numbers (``lost`` in each input's status).

Run: ``thermal_model --ros-args --params-file ballscrew_thermal/config/thermal_model.yaml``
(or ``ros2 run ballscrew_thermal thermal_model ...`` on a ROS install).
"""

from __future__ import annotations

import functools
import sys
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy, qos_check_compatible, QoSCompatibility, QoSPolicyKind, QoSProfile,
    ReliabilityPolicy)
from sensor_msgs.msg import JointState, Temperature

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.io.bag import jazzy_typestore, RECORD_DEPTH
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.ros_interface import (
    FRESH, HELD, IncompatibleInputs, LIMITED, NodeParams, VALIDITIES, validity, WITHHELD)
from ballscrew_thermal.nodes.ros_params import (
    declare_params, updated_params, warn_unknown_overrides)
from ballscrew_thermal.nodes.runtime import run_node
from ballscrew_thermal.twin.checkpoint import default_checkpoint_path
from ballscrew_thermal.twin.health import JOINT_INPUT
from ballscrew_thermal.twin.params import DYNAMIC_PARAMS, machine_file_path, TwinParams
from ballscrew_thermal.twin.twin import predicted_sensors, Twin

#: Queue depth of the inputs: a burst of this many messages is not dropped.
INPUT_DEPTH = 1000
DIAGNOSTICS_PERIOD_S = 1.0
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)

#: No QoS-event handlers on the outputs: each one costs CPU on every executor
#: wake-up (100 per second with JointState at 100 Hz). The inputs keep theirs,
#: so an incompatible publisher is still reported.
QUIET_PUB = PublisherEventCallbacks(use_default_callbacks=False)


class ThermalModel(Node):
    """
    Live thermal twin: inputs -> :class:`Twin` -> outputs.

    Subclassing :class:`~rclpy.node.Node` keeps the node importable and
    composable (``**kwargs`` go to ``Node``, e.g. ``parameter_overrides``).
    """

    def __init__(self, node_name: str = 'thermal_model', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.params = declare_params(self, TwinParams, DYNAMIC_PARAMS, warn_unknown=False)
        self.ros_params = declare_params(self, NodeParams, warn_unknown=False)
        warn_unknown_overrides(self)
        p, rp = self.params, self.ros_params
        #: ``main()`` spins the node with :func:`~ballscrew_thermal.nodes.runtime.spin_lean`
        self.LEAN_SPIN = p.lean_spin
        path = p.checkpoint_file or default_checkpoint_path(self.checkpoint_name())
        self._where = f'node {self.get_fully_qualified_name()} parameters: '
        sim_time = self.get_parameter('use_sim_time').value
        self.twin = Twin(p, log=self._log, checkpoint_path=path, source=self._where,
                         clock='simulated' if sim_time else '')
        self.kit = messages.rclpy_kit()
        self._pubs: dict[str, Any] = {}
        for topic, typename in messages.output_topics(p, predicted_sensors(),
                                                      rp.stamped_outputs).items():
            # the offset goes out with every JointState: as deep a history as the recorder's
            # queue, so that a reliable subscriber (a recorder) that waited for a core gets
            # them again (1000 were 0.8 s at a 120x bringup, which two CPU hogs outlast)
            qos = LATCHED if topic in messages.latched_topics(p) else \
                RECORD_DEPTH if topic in (p.topic('offset'), p.topic('offset_stamped')) else 10
            self._pubs[topic] = self.create_publisher(
                messages.rclpy_type(typename), topic, qos, event_callbacks=QUIET_PUB)
        self._offset_pub = self._pubs[p.topic('offset')]
        self._periodic = [(topic, pub) for topic, pub in self._pubs.items()
                          if topic not in messages.latched_topics(p)]
        self._stamped_pub = self._pubs.get(p.topic('offset_stamped'))
        #: the offset per JointState goes out as CDR bytes cut from templates
        self._offset_cdr = messages.OffsetCdr(jazzy_typestore(), p.joint_name, VALIDITIES)
        #: the node clock's rcl handle: its time without a Time object per message
        self._clock_handle = self.get_clock().handle
        self._validity: dict[str, str] = {}
        self._outputs: Any = None
        self._built: dict[str, Any] = {}  # the periodic messages of self._outputs built so far
        self._profile_topics = frozenset(p.topic(name) for name in messages.PROFILE_TOPICS)
        self._ticks = 0  # calls of publish_outputs
        self._diagnostics = self.create_publisher(
            messages.rclpy_type(messages.DIAGNOSTIC_ARRAY), '/diagnostics', 10,
            event_callbacks=QUIET_PUB)
        #: QoS of the inputs: best effort matches every publisher, reliable only reliable ones
        self.input_qos = QoSProfile(
            depth=INPUT_DEPTH, durability=DurabilityPolicy.VOLATILE,
            reliability=ReliabilityPolicy.RELIABLE if rp.input_reliability == 'reliable'
            else ReliabilityPolicy.BEST_EFFORT)
        self.incompatible = IncompatibleInputs()
        joint = self._input(JointState, JOINT_INPUT, p.joint_topic, self._on_joint_state)
        #: per_sample: the one input spin_lean waits on (the temperatures wait at most 0.1 s);
        #: rate: none, the queued samples are taken at most every 0.1 s and on the timer
        self._rate = rp.offset_mode == 'rate'
        self.URGENT_TOPICS = () if self._rate else (joint.topic_name,)
        self._per_sample = p.offset_on_joint_state and not self._rate
        self._last_joint: bytes | None = None  # the latest accepted JointState (rate mode)
        for sensor in p.sensors:
            self._input(Temperature, sensor, p.temperature_prefix + sensor,
                        functools.partial(self._on_temperature, sensor))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._publish_timer = self.create_timer(1.0 / p.publish_rate_hz, self.publish_outputs,
                                                clock=steady)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady)
        if p.checkpoint_period_s > 0.0:
            self.create_timer(p.checkpoint_period_s, self.save_checkpoint, clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pubs[p.topic('cell_positions')].publish(
            messages.cell_positions(self.kit, self.twin.model.s_m))
        self.get_logger().info(
            f'{self.twin.model.s_m.size} cells of {self.twin.model.dx_m * 1e3:g} mm, '
            f'solver {p.solver}; axis {p.joint_topic} joint {p.joint_name!r}; sensors '
            f'{", ".join(p.sensors)}; inputs {rp.input_reliability}; observer {p.observer}'
            + (" on the package's machine file (the DK-1200 X axis; for another machine, "
               "close-loop first: the observer trusts the file's sensor model)"
               if p.observer != 'off' and machine_file_path(p.machine_file)
               == machine_file_path('') else '')
            + f'; checkpoint {path}'
            + (' (found, restored if it fits the first stamp)' if self.twin.saved else ''))

    def checkpoint_name(self) -> str:
        """Name of the default checkpoint: the node's, after its namespace (one per axis)."""
        namespace = self.get_namespace().strip('/').replace('/', '_')
        return f'{namespace}_{self.get_name()}' if namespace else self.get_name()

    def _input(self, cls: Any, name: str, topic: str, callback: Any) -> Any:
        """Subscribe to an input (raw CDR); an incompatible publisher is counted and logged."""
        events = SubscriptionEventCallbacks(
            incompatible_qos=functools.partial(self._on_incompatible, name, topic))
        return self.create_subscription(cls, topic, callback, self.input_qos, raw=True,
                                        event_callbacks=events)

    def _on_incompatible(self, name: str, topic: str, event: Any) -> None:
        try:
            policy = QoSPolicyKind(event.last_policy_kind).name
        except ValueError:
            policy = str(event.last_policy_kind)
        self.get_logger().error(self.incompatible.note(name, topic, event.total_count, policy))

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        """Take new values of the dynamic parameters, checked as at start; refuse others."""
        try:
            new = updated_params(self.params, changes, self._where)
            self.twin.reconfigure(new)
        except ParameterError as err:
            return SetParametersResult(successful=False, reason=str(err))
        if new.publish_rate_hz != self.params.publish_rate_hz:
            self._publish_timer.timer_period_ns = int(round(1e9 / new.publish_rate_hz))
        changed = [f'{c.name} = {c.value!r}' for c in changes
                   if c.name in DYNAMIC_PARAMS and c.value != getattr(self.params, c.name)]
        self.params = new
        if changed:
            self.get_logger().info(f'parameters changed: {", ".join(changed)}')
        return SetParametersResult(successful=True)

    def _log(self, level: str, text: str) -> None:
        logger = self.get_logger()  # rclpy wants one severity per call site
        if level == 'info':
            logger.info(text)
        elif level == 'warn':
            logger.warning(text)
        else:
            logger.error(text)

    def _now_s(self) -> float:
        return self._clock_handle.get_now().nanoseconds * 1e-9

    def _on_joint_state(self, data: bytes, info: dict[str, Any]) -> None:
        self.twin.note_sequence(JOINT_INPUT, info.get('publication_sequence_number'))
        verdict = self.twin.on_joint_state_cdr(data, self._now_s())
        if not verdict.accepted:
            return
        if self._per_sample:
            self._publish_offset(data)
        elif self._rate:
            self._last_joint = data

    def _publish_offset(self, joint_cdr: bytes, held: bool = False) -> None:
        """
        Publish the offset at the latest position, stamped as that JointState.

        The stamped offset is built only when a subscriber is matched (its
        history is volatile: nobody could receive it later).
        """
        value = self.twin.safe_offset()
        cdr = self._offset_cdr
        if value is not None:  # withheld: no offset rather than a wrong one
            self._offset_pub.publish(cdr.float64(value))
        stamped = self._stamped_pub
        if stamped is None or not stamped.get_subscription_count():
            return
        if value is None:
            word = WITHHELD
        else:
            level = self.twin.output_health['offset'].last_level
            word = HELD if held else LIMITED if level == 'warn' else FRESH
        stamped.publish(cdr.stamped(joint_cdr, word, value))

    def _joint_stale(self) -> bool:
        joint = self.twin.inputs[JOINT_INPUT]
        return (joint.last_receive_s is None
                or self._now_s() - joint.last_receive_s > self.params.joint_stale_s)

    def _on_temperature(self, sensor: str, data: bytes, info: dict[str, Any]) -> None:
        self.twin.note_sequence(sensor, info.get('publication_sequence_number'))
        self.twin.on_temperature_cdr(sensor, data, self._now_s())

    def publish_outputs(self) -> None:
        """Advance the model (every ``min_step_s`` of stamps) and publish the outputs."""
        self.twin.update(self.params.min_step_s)
        if self._last_joint is not None:  # rate mode: the offset at the latest sample
            self._publish_offset(self._last_joint, self._joint_stale())
        outputs = self.twin.outputs(guard_offset=not self.params.offset_on_joint_state
                                    and not self._rate)
        if outputs is None:
            return
        marks = self.output_validity(outputs)
        if outputs is not self._outputs or marks != self._validity:  # else the same again
            self._outputs, self._validity, self._built = outputs, marks, {}
        every = max(1, round(self.params.publish_rate_hz / self.params.profile_rate_hz))
        self._ticks = tick = self._ticks + 1
        profiles = (tick - 1) % every == 0  # the first output has them
        # nobody listens: no message built, no copy into DDS
        heard = [(topic, pub) for topic, pub in self._periodic
                 if (profiles or topic not in self._profile_topics)
                 and pub.get_subscription_count()]
        built = self._built
        missing = [topic for topic, _ in heard if topic not in built]
        if missing:
            built.update(dict.fromkeys(missing))  # None: not an output of this state
            built.update(messages.output_messages(self.kit, self.params, outputs, marks,
                                                  missing))
        for topic, pub in heard:
            msg = built[topic]
            if msg is not None:
                pub.publish(msg)

    def output_validity(self, outputs: Any) -> dict[str, str]:
        """Return the validity words of the periodic stamped outputs ({} without them)."""
        if not self.ros_params.stamped_outputs:
            return {}
        held = self._joint_stale()
        health = self.twin.output_health
        marks = {'linear_compensation': validity(health['linear_compensation'].last_level,
                                                 outputs.compensation is not None, held)}
        if not self.params.offset_on_joint_state and not self._rate:
            marks['offset'] = validity(health['offset'].last_level,
                                       outputs.offset_m is not None, held)
        return marks

    def statuses(self, now_s: float) -> list[Any]:
        """Return the twin's statuses and one per input with an incompatible publisher."""
        for name, topic in self.incompatible.topics.items():
            self.incompatible.look(name, sum(
                qos_check_compatible(info.qos_profile, self.input_qos)[0]
                == QoSCompatibility.ERROR
                for info in self.get_publishers_info_by_topic(topic)))
        return self.twin.diagnostics(now_s, self.get_name()) + self.incompatible.statuses(
            self.get_name(), self.ros_params.input_reliability)

    def publish_diagnostics(self) -> None:
        """Publish the per-input health and model state."""
        now = self._now_s()
        self._diagnostics.publish(messages.diagnostic_array(self.kit, now, self.statuses(now)))

    def save_checkpoint(self) -> None:
        """Write the checkpoint; a failure is logged, never fatal."""
        try:
            ckpt = self.twin.save()
        except OSError:  # logged (rate-limited) and shown in /diagnostics by the twin
            return
        if ckpt is not None:
            self.get_logger().debug(f'checkpoint of stamp {ckpt.time_s:.3f} s written')

    def close(self) -> None:
        """Save the final checkpoint, publish the final counts (called before destroy_node)."""
        self.publish_diagnostics()
        self.save_checkpoint()
        self.twin.close()
        if self.twin.started and not self.twin.checkpoint_error:
            self.get_logger().info(f'checkpoint written to {self.twin.checkpoint_path}')


def main(args: list[str] | None = None) -> int:
    """Console script ``thermal_model``."""
    return run_node(ThermalModel, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
