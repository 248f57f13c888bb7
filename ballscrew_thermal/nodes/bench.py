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
Benchmark of the ``thermal_model`` node: CPU share and offset latency.

:func:`run_bench` starts ``thermal_model`` in its own process (default
parameters, checkpoints into a temporary directory), publishes JointState
at ``joint_rate_hz`` and 8 temperatures at ``temperature_rate_hz`` from this
process, and measures over ``duration_s``: the node's CPU time (utime +
stime of ``/proc/<pid>/stat``) per wall second, and the latency from
publishing each JointState to receiving the offset the node publishes for
it (both clocks are this process's, so no clock offset enters).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from ballscrew_thermal.io.dataset import KNOWN_SENSORS

WARMUP_S = 3.0


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat', encoding='ascii') as stream:
        fields = stream.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_bench(duration_s: float = 30.0, joint_rate_hz: float = 100.0,
              temperature_rate_hz: float = 1.0) -> dict[str, Any]:
    """Run the benchmark; return the figures (CPU %, latency percentiles in ms)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64

    from ballscrew_thermal.commands.ros import child_env

    tmp = tempfile.mkdtemp(prefix='node-bench-')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ballscrew_thermal.nodes.thermal_model', '--ros-args',
         '-p', f'checkpoint_file:={tmp}/bench.npz'],
        env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node('node_bench')
    sent: list[float] = []
    received: list[float] = []
    joint_pub = node.create_publisher(JointState, '/axis/joint_states', 1000)
    temp_pubs = {s: node.create_publisher(Temperature, f'/axis/temperature/{s}', 10)
                 for s in KNOWN_SENSORS}
    node.create_subscription(Float64, '/axis/thermal/offset',
                             lambda _msg: received.append(time.perf_counter()), 1000)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    msg = JointState(name=['x'], position=[0.0], velocity=[0.09])
    temp = Temperature(temperature=20.5, variance=0.0)
    state = {'k': 0}

    def joint_tick() -> None:
        k = state['k']
        state['k'] = k + 1
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.position[0] = 0.4 + 0.3 * np.sin(k / joint_rate_hz * 0.3)
        sent.append(time.perf_counter())
        joint_pub.publish(msg)

    def temperature_tick() -> None:
        temp.header.stamp = node.get_clock().now().to_msg()
        for sensor, pub in temp_pubs.items():
            temp.header.frame_id = sensor
            pub.publish(temp)

    try:
        deadline = time.monotonic() + 30.0
        while joint_pub.get_subscription_count() < 1 or node.count_publishers(
                '/axis/thermal/offset') < 1:
            executor.spin_once(timeout_sec=0.1)
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError('thermal_model did not come up')
        joint_timer = node.create_timer(1.0 / joint_rate_hz, joint_tick)
        node.create_timer(1.0 / temperature_rate_hz, temperature_tick)
        _spin_for(executor, WARMUP_S)
        joint_timer.cancel()
        _spin_for(executor, 0.5)  # let the offsets in flight arrive
        n0 = len(sent)
        offset = len(received) - n0  # offsets of JointStates sent before the node listened
        joint_timer.reset()
        cpu0, wall0 = _cpu_s(proc.pid), time.monotonic()
        _spin_for(executor, duration_s)
        cpu1, wall1 = _cpu_s(proc.pid), time.monotonic()
        n1 = len(sent)
        _spin_for(executor, 0.5)
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        proc.send_signal(2)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
    count = min(n1 - n0, len(received) - n0 - offset)
    arrived = np.array(received[n0 + offset:n0 + offset + count])
    latency_ms = 1e3 * (arrived - np.array(sent[n0:n0 + count]))
    return {
        'duration_s': round(wall1 - wall0, 2),
        'joint_states_sent': n1 - n0,
        'offsets_received': count,
        'cpu_percent_of_one_core': round(100.0 * (cpu1 - cpu0) / (wall1 - wall0), 2),
        'latency_ms_median': round(float(np.median(latency_ms)), 3),
        'latency_ms_p99': round(float(np.percentile(latency_ms, 99)), 3),
        'latency_ms_max': round(float(latency_ms.max()), 3),
    }


def _spin_for(executor: Any, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
