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
The ``duty_cycle_sim`` node: a working condition played as a running axis.

Publishes the axis JointState and the sensor temperatures of a
:class:`~ballscrew_thermal.twin.axis_sim.Plant` (the same core model, with
measurement noise), stamped in simulated time, which runs ``time_scale``
times faster than the wall clock; with ``publish_clock`` it also publishes
``/clock`` so that nodes with ``use_sim_time`` follow. With ``extra_joints``
it moves several axes, each with its own machine file and screw, in one
JointState naming all joints (as a machine's ``/joint_states`` does), each
axis's temperatures under its own prefix. With ``on_end:
exit`` the node exits (code 0) ``linger_s`` after the end of the condition.

Run: ``duty_cycle_sim --ros-args --params-file ballscrew_thermal/config/duty_cycle_sim.yaml``.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, Temperature

from ballscrew_thermal.nodes import messages
from ballscrew_thermal.nodes.ros_params import declare_params
from ballscrew_thermal.nodes.runtime import run_node
from ballscrew_thermal.twin.axis_sim import axis_plants, JointSample, SimParams


class DutyCycleSim(Node):
    """Publishes a working condition as JointState, temperatures and optionally /clock."""

    def __init__(self, node_name: str = 'duty_cycle_sim', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.params = p = declare_params(self, SimParams)
        self._wall0: float | None = None
        start = p.start_time_s or time.time()
        self.axes = axis_plants(p, start)
        self.plant = self.axes[0][2]  # the first axis sets the time and the end
        self.kit = messages.rclpy_kit()
        self.done = Future()
        self._end_wall: float | None = None
        self._joint_pub = self.create_publisher(JointState, p.joint_topic, 1000)
        self._temp_pubs = {(k, s): self.create_publisher(Temperature, prefix + s, 100)
                           for k, (_, prefix, _) in enumerate(self.axes) for s in p.sensors}
        self._clock_pub = self.create_publisher(ClockMsg, '/clock', 10) if p.publish_clock \
            else None
        self.create_timer(1.0 / p.tick_rate_hz, self.tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        cond = self.plant.condition
        self.get_logger().info(
            f'condition {cond.name} ({cond.description or "no description"}): '
            f'{cond.duration_s:g} s simulated, {cond.duration_s / p.time_scale:g} s at time '
            f'scale {p.time_scale:g}; stamps from {start:.3f} s; joints '
            f'{", ".join(j for j, _, _ in self.axes)}'
            + ('; publishing /clock' if p.publish_clock else ''))

    def sim_time_s(self) -> float:
        """Return the simulated time now [s]."""
        if self._wall0 is None:
            return self.plant.start_s
        return self.plant.start_s + (time.monotonic() - self._wall0) * self.params.time_scale

    def tick(self) -> None:
        """Publish every sample due by now, and /clock."""
        if self.done.done():
            return
        if self._wall0 is None:
            if self._joint_pub.get_subscription_count() < self.params.wait_for_subscribers:
                return
            self._wall0 = time.monotonic()
            if self.params.start_time_s == 0.0:  # stamps start at the wall clock now
                start = time.time()
                for _, _, plant in self.axes:
                    plant.rebase(start)
        now = self.sim_time_s()
        if self._clock_pub is not None:
            self._clock_pub.publish(messages.clock(self.kit, now))
        kit = self.kit
        joints: list[list[JointSample]] = []
        due: list[tuple[float, int, int, Any]] = []  # stamp, joints first, order, sample
        for k, (_, _, plant) in enumerate(self.axes):
            samples = plant.samples_until(now)
            joints.append([s for s in samples if isinstance(s, JointSample)])
            due += [(s[0], 1, len(due), (k, s)) for s in samples
                    if not isinstance(s, JointSample)]
        due += [(s.stamp_s, 0, i, None) for i, s in enumerate(joints[0])]
        names = [joint for joint, _, _ in self.axes]
        for _, _, i, item in sorted(due, key=lambda d: d[:3]):
            if item is None:  # the same stamps on every axis: one JointState of all joints
                at = [axis[i] for axis in joints]
                self._joint_pub.publish(messages.joint_state(
                    kit, at[0].stamp_s, names, [s.x_m for s in at],
                    [s.velocity_m_per_s for s in at]))
            else:
                k, sample = item
                self._temp_pubs[k, sample.sensor].publish(messages.temperature(
                    kit, sample.stamp_s, sample.sensor, sample.temperature_c,
                    sample.variance_c2))
        if self.plant.finished:
            if self._end_wall is None:
                self._end_wall = time.monotonic()
                self.get_logger().info(f'condition {self.plant.condition.name} finished; '
                                       f'exiting in {self.params.linger_s:g} s')
            elif time.monotonic() - self._end_wall >= self.params.linger_s:
                self.done.set_result(0)


def main(args: list[str] | None = None) -> int:
    """Console script ``duty_cycle_sim``."""
    return run_node(DutyCycleSim, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
