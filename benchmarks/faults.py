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
Fault scenarios of the live nodes, each returning the figures it measured.

The node under test runs in its own process (:func:`node_process`); a
:class:`Feeder` in this process plays the machine (JointState, the sensor
temperatures, optionally ``/clock``) and collects what the node publishes
(offsets, ``/diagnostics``, the temperature profile). Each scenario returns a
dict of figures with a ``failed`` list naming every check that did not hold,
so the same code is the test (``test/reliability``, shortened, on sim time
where the scenario allows) and the measurement (``python -m benchmarks.stress
--faults``, real durations).

Scenarios: :func:`run_input_faults` (a sensor silent then back, all sensors
gone, JointState gone, ``/clock`` jumping back and forward),
:func:`run_node_kill` (SIGKILL and restart from the checkpoint, compared with
an uninterrupted twin), :func:`run_recorder_kill` (SIGKILL of ``record``,
then ``recover``), :func:`run_full_disk` (the recorder and the checkpoint on
a full or read-only file system).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import random
import re
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Iterable

import numpy as np

from ballscrew_thermal.io.dataset import KNOWN_SENSORS

#: Stamp (sim time) at which the scenarios start [s].
T0 = 1.7e9
#: A SIGKILLed recorder loses its 1-s split; a check allows 2 s more for the split's
#: thread to get a core on a loaded machine (the figures say what was lost when).
KILL_WINDOW_S = 3.0
STATUS_LEVELS = ('OK', 'WARN', 'ERROR', 'STALE')


def node_process(module: str, params: dict[str, Any], log: Path) -> subprocess.Popen:
    """Start ``python -m module --ros-args -p k:=v ...``; its output goes to ``log``."""
    from ballscrew_thermal.nodes.process import child_env, node_argv

    overrides = {k: (str(v).lower() if isinstance(v, bool) else str(v))
                 for k, v in params.items()}
    env = child_env()
    if module.startswith('benchmarks.'):  # the harness is not installed: found beside it
        root = str(Path(__file__).resolve().parents[1])
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [root, env.get('PYTHONPATH')]))
    with open(log, 'ab') as out:
        return subprocess.Popen(node_argv(module, [], overrides, []), env=env,
                                stdout=out, stderr=subprocess.STDOUT)


def thermal_model_process(params: dict[str, Any], log: Path) -> subprocess.Popen:
    """Start thermal_model with ``params`` (checkpoint, rates, ...)."""
    return node_process('ballscrew_thermal.nodes.thermal_model', params, log)


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> int:
    """Send ``sig``, wait, SIGKILL if it does not exit; return the exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
    return proc.returncode


def rss_mb(pid: int) -> float:
    """Resident memory of a process [MB]."""
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        for line in stream:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


class Feeder:
    """
    The machine side of a test: publishes the node's inputs, collects its outputs.

    Runs its own rclpy context, so it does not disturb an ``rclpy.init()``
    of the caller. Stamps are seconds (float); :meth:`joint` and
    :meth:`temperatures` record what was sent.
    """

    def __init__(self, name: str = 'stress_feeder', *, sensors: Iterable[str] = KNOWN_SENSORS,
                 clock: bool = False, depth: int = 1000) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile

        from ballscrew_thermal.nodes import messages

        self.messages = messages
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.kit = messages.rclpy_kit()
        new = messages.rclpy_type
        self.sensors = tuple(sensors)
        self._joint = self.node.create_publisher(new(messages.JOINT_STATE),
                                                 '/axis/joint_states', depth)
        self._temps = {s: self.node.create_publisher(new(messages.TEMPERATURE),
                                                     f'/axis/temperature/{s}', depth)
                       for s in self.sensors}
        self._clock = self.node.create_publisher(new(messages.CLOCK), '/clock', 10) \
            if clock else None
        self.sent_joint: list[tuple[float, float, float]] = []   # (wall, stamp, x)
        self.sent_temps: list[tuple[float, str, float]] = []     # (stamp, sensor, degC)
        self.offsets: list[tuple[float, float]] = []             # (wall, m)
        self.offset_sequence: list[int] = []                     # the node's numbering
        #: (wall at arrival, the publisher's wall clock at publication [s], degC per cell)
        self.profiles: list[tuple[float, float, np.ndarray]] = []
        self.statuses: dict[str, tuple[int, str, dict[str, str]]] = {}
        self.history: list[tuple[float, str, int, str]] = []     # (wall, name, level, msg)
        self.node.create_subscription(new(messages.FLOAT64), '/axis/thermal/offset',
                                      self._on_offset, depth)
        self.node.create_subscription(new(messages.DIAGNOSTIC_ARRAY), '/diagnostics',
                                      self._on_diagnostics, 100)
        self.node.create_subscription(
            new(messages.FLOAT64_ARRAY), '/axis/thermal/temperature_profile',
            self._on_profile, QoSProfile(depth=100, durability=DurabilityPolicy.VOLATILE))
        self._joint_msg = self.kit.new(messages.JOINT_STATE, name=['x'], position=[0.0],
                                       velocity=[0.0])

    def _on_offset(self, msg: Any, info: dict[str, Any]) -> None:
        self.offsets.append((time.perf_counter(), msg.data))
        self.offset_sequence.append(info.get('publication_sequence_number') or 0)

    def _on_profile(self, msg: Any, info: dict[str, Any]) -> None:
        self.profiles.append((time.perf_counter(), info['source_timestamp'] * 1e-9,
                              np.array(msg.data)))

    def _on_diagnostics(self, msg: Any) -> None:
        now = time.perf_counter()
        for s in msg.status:
            level = s.level[0] if isinstance(s.level, (bytes, bytearray)) else int(s.level)
            self.statuses[s.name] = (level, s.message, {kv.key: kv.value for kv in s.values})
            self.history.append((now, s.name, level, s.message))

    def status(self, suffix: str) -> tuple[int, str, dict[str, str]]:
        """Latest status whose name ends with ``suffix`` (level -1 if none yet)."""
        for name, value in self.statuses.items():
            if name.endswith(suffix):
                return value
        return (-1, '', {})

    def spin(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Process callbacks for ``seconds`` or until ``until()``; return ``until()``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return True
        return bool(until and until())

    def subscribers(self) -> int:
        """Count the subscriptions matched to the JointState publisher (node, recorders)."""
        return self._joint.get_subscription_count()

    def wait_for_node(self, proc: subprocess.Popen | None = None, timeout_s: float = 30.0,
                      probe_s: float = T0 - 1.0) -> bool:
        """
        Wait until the node answers: JointState probes (stamps from ``probe_s``) get an offset.

        Graph counts are not enough: another subscriber (a recorder) counts
        too, and a node still starting loses what it is sent.
        """
        def subscribed() -> bool:
            if proc is not None and proc.poll() is not None:
                raise RuntimeError(f'the node exited with code {proc.returncode}')
            return self._joint.get_subscription_count() > 0

        if not self.spin(timeout_s, subscribed):
            return False
        end = time.monotonic() + timeout_s
        k = 0
        while not self.offsets and time.monotonic() < end:
            self.joint(probe_s + 0.01 * k, 0.0)
            k += 1
            self.spin(0.05, lambda: bool(self.offsets))
        return bool(self.offsets)

    def joint(self, stamp_s: float, x_m: float, velocity_m_per_s: float = 0.0) -> None:
        """Publish one JointState of joint ``x``."""
        msg = self._joint_msg
        msg.header.stamp = self.messages.stamp(self.kit, stamp_s)
        msg.position[0] = x_m
        msg.velocity[0] = velocity_m_per_s
        self.sent_joint.append((time.perf_counter(), stamp_s, x_m))
        self._joint.publish(msg)

    def temperatures(self, stamp_s: float, values_c: dict[str, float]) -> None:
        """Publish one Temperature per sensor in ``values_c``."""
        for sensor, value in values_c.items():
            self._temps[sensor].publish(
                self.messages.temperature(self.kit, stamp_s, sensor, value))
            self.sent_temps.append((stamp_s, sensor, value))

    def clock(self, t_s: float) -> None:
        """Publish ``/clock``."""
        if self._clock is not None:
            self._clock.publish(self.messages.clock(self.kit, t_s))

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


# -- the machine's motion ---------------------------------------------------------------


def _trajectory() -> Any:
    from ballscrew_thermal.core.duty import Trajectory
    from ballscrew_thermal.core.params import load_conditions

    return Trajectory.from_condition(load_conditions()['2'], start_s=T0)


class Phase:
    """Part of a scenario: ``duration_s`` of sim time with some inputs silent."""

    def __init__(self, name: str, duration_s: float, *, joint: bool = True,
                 silent: Iterable[str] = (), values: dict[str, float] | None = None,
                 jump_s: float = 0.0) -> None:
        self.name = name
        self.duration_s = duration_s
        self.joint = joint
        self.silent = set(silent)
        self.values = values or {}
        self.jump_s = jump_s        #: stamps and /clock jump by this at the phase start


def play(feeder: Feeder, phases: list[Phase], *, time_scale: float = 1.0,
         joint_rate_hz: float = 10.0, temperature_rate_hz: float = 1.0,
         start_s: float = T0) -> dict[str, tuple[float, float]]:
    """
    Play the phases; return each phase's wall-clock span (perf_counter).

    Stamps follow sim time ``start_s + time_scale * wall`` (plus the jumps);
    ``/clock`` is published every 10 ms of wall time when the feeder has it.
    """
    traj = _trajectory()
    spans = {}
    sim = start_s
    offset_s = 0.0
    for phase in phases:
        offset_s += phase.jump_s
        wall0 = time.perf_counter()
        sim0 = sim
        next_joint = next_temp = sim0 + 1e-3  # no near-duplicate stamps at the boundary
        while sim < sim0 + phase.duration_s:
            sim = sim0 + (time.perf_counter() - wall0) * time_scale
            stamp = sim + offset_s
            feeder.clock(stamp)
            if phase.joint and sim >= next_joint:
                feeder.joint(stamp, float(traj.position_m(sim)))
                next_joint += 1.0 / joint_rate_hz
            if sim >= next_temp:
                values = {s: phase.values.get(s, 20.0) for s in feeder.sensors
                          if s not in phase.silent}
                feeder.temperatures(stamp, values)
                next_temp += 1.0 / temperature_rate_hz
            feeder.spin(0.002)
        spans[phase.name] = (wall0, time.perf_counter())
    return spans


# -- scenarios ----------------------------------------------------------------------------


def _levels(feeder: Feeder, suffix: str, span: tuple[float, float]) -> list[str]:
    return [STATUS_LEVELS[level] for wall, name, level, _ in feeder.history
            if name.endswith(suffix) and span[0] <= wall <= span[1]]


def _offsets_in(feeder: Feeder, span: tuple[float, float]) -> int:
    return sum(1 for wall, _ in feeder.offsets if span[0] <= wall <= span[1])


#: A returning sensor must not jump the profile: at most this per sim second. The model
#: warms ~0.012 K/s there (condition of _trajectory); a reset or a sensor value taken as
#: the screw's temperature moves it by K in one publication.
MAX_PROFILE_RATE_K_PER_S = 0.03


def run_input_faults(workdir: Path, *, silence_s: float = 300.0, time_scale: float = 1.0,
                     clock_jumps: bool = True, phase_wall_s: float = 5.0) -> dict[str, Any]:
    """
    Fail the inputs of a live thermal_model: a silent sensor, all, JointState, /clock.

    ``nut`` and ``ambient_1`` go silent for ``silence_s`` (sim seconds) and come
    back (ambient_1 0.5 K warmer); then all sensors go; then JointState;
    with ``clock_jumps`` (sim time) the stamps and ``/clock`` jump 1000 s back
    (a bag played in a loop) and 8 days ahead. At ``time_scale`` 1 without
    clock jumps the node runs on wall time, else on ``/clock``. Every phase
    but the silence lasts at least ``phase_wall_s`` of wall time
    (``/diagnostics`` comes once a wall second).
    """
    from ballscrew_thermal.twin.params import TwinParams

    sim_time = time_scale != 1.0 or clock_jumps
    stale_s = 5.0
    params = {'checkpoint_file': workdir / 'faults.npz', 'use_sim_time': sim_time,
              'temperature_stale_s': stale_s, 'joint_stale_s': 1.0, 'log_period_s': 1.0,
              'profile_rate_hz': TwinParams().publish_rate_hz}  # a profile per output
    proc = thermal_model_process(params, workdir / 'thermal_model.log')
    feeder = Feeder(clock=sim_time)
    figures: dict[str, Any] = {'time_scale': time_scale, 'silence_s': silence_s}
    failed: list[str] = []
    try:
        if not feeder.wait_for_node(proc):
            raise RuntimeError('thermal_model did not come up')

        def span(sim_s: float) -> float:
            return max(sim_s, phase_wall_s * time_scale)

        phases = [Phase('warm', span(20.0)),
                  Phase('silent', silence_s, silent={'nut', 'ambient_1'}),
                  Phase('back', span(20.0), values={'ambient_1': 20.5}),
                  Phase('no_sensors', span(20.0), silent=set(feeder.sensors)),
                  Phase('no_joint', span(10.0), joint=False),
                  Phase('joint_back', span(10.0))]
        if clock_jumps:
            phases += [Phase('clock_back', span(10.0), jump_s=-1000.0),
                       Phase('clock_forward', span(10.0), jump_s=8 * 86400.0)]
        spans = play(feeder, phases, time_scale=time_scale)
        feeder.spin(2.0)
        silent, back = spans['silent'], spans['back']
        levels = _levels(feeder, 'input nut', silent)
        figures['nut_levels_while_silent'] = sorted(set(levels))
        if 'STALE' not in levels:
            failed.append('nut never went STALE while silent')
        after = _levels(feeder, 'input nut', (back[0] + 2.0, back[1]))
        figures['nut_levels_after_return'] = sorted(set(after))
        if not after or set(after) != {'OK'}:
            failed.append('nut did not go back to OK')
        figures['offsets_while_silent'] = _offsets_in(feeder, silent)
        if not figures['offsets_while_silent']:
            failed.append('no offsets while a sensor was silent (model stopped)')
        rate = _largest_profile_rate(feeder, (back[0] - 5.0, back[0] + 5.0), time_scale)
        figures['largest_profile_rate_at_return_k_per_s'] = round(rate, 5)
        if not rate <= MAX_PROFILE_RATE_K_PER_S:
            failed.append(f'profile jumped {rate:.3f} K per second when the sensor returned')
        none = spans['no_sensors']
        late = (none[0] + 2.0 * stale_s / time_scale + 1.0, none[1])
        stale_all = all('STALE' in _levels(feeder, f'input {s}', late) for s in feeder.sensors)
        figures['all_sensors_stale_when_gone'] = stale_all
        figures['offsets_with_no_sensors'] = _offsets_in(feeder, late)
        if not (stale_all and figures['offsets_with_no_sensors']):
            failed.append('with all sensors gone: not all STALE, or no offsets (open loop)')
        gone = spans['no_joint']
        late = (gone[0] + 2.0 / time_scale + 1.0, gone[1])
        held = [m for w, n, lv, m in feeder.history
                if n.endswith('output offset') and late[0] <= w <= late[1] and lv == 3]
        figures['offsets_while_joint_gone'] = _offsets_in(feeder, late)
        figures['offset_status_while_joint_gone'] = held[-1] if held else 'not STALE'
        if not held or figures['offsets_while_joint_gone']:
            failed.append('JointState gone: offset not flagged STALE/held, or still published')
        if clock_jumps:
            model = feeder.status('model')[2]
            figures['resets_after_clock_jumps'] = model.get('resets')
            figures['state_origin_after_jumps'] = model.get('state_origin')
            figures['offsets_after_clock_jumps'] = _offsets_in(feeder, spans['clock_forward'])
            if model.get('resets') != '2' or not figures['offsets_after_clock_jumps']:
                failed.append('clock jumps: expected 2 resets and offsets after them')
        figures['node_alive'] = proc.poll() is None
        if not figures['node_alive']:
            failed.append('thermal_model died')
        output = feeder.status('output offset')[2]
        for key in ('published', 'limited', 'withheld'):
            figures[f'offsets_{key}_by_guard'] = output.get(key)
        joint = feeder.status('input joint_states')[2]
        figures['joint_states_sent'] = len(feeder.sent_joint)
        figures['joint_states_accepted_by_node'] = joint.get('accepted')
        figures['joint_states_lost'] = joint.get('lost')
    finally:
        feeder.close()
        figures['exit_code'] = stop(proc)
    figures['failed'] = failed
    return figures


def _largest_profile_rate(feeder: Feeder, span: tuple[float, float],
                          time_scale: float) -> float:
    """
    Largest change of the profile per sim second, over a third of a wall second [K/s].

    Each profile is compared with the last one published at least that long
    before it (and 1 sim s), the time between them the publisher's (DDS source
    timestamps, times ``time_scale``): at 60x a sim second is 17 ms of wall
    time, which the publication of one profile can be late by on a loaded
    machine, while a jump of the kelvins a reset or a sensor taken as the
    screw makes stands out over 20 sim seconds as well (0.05 K/s for 1 K).
    """
    over_s = max(1.0, time_scale / 3.0)
    prof = [(src * time_scale, p) for wall, src, p in feeder.profiles
            if span[0] <= wall <= span[1]]
    rates = []
    j = 0
    for t_b, b in prof:
        while j + 1 < len(prof) and prof[j + 1][0] <= t_b - over_s:
            j += 1
        t_a, a = prof[j]
        if t_a <= t_b - over_s:
            rates.append(float(np.max(np.abs(b - a))) / (t_b - t_a))
    return max(rates) if rates else float('nan')


def _warm_up(feeder: Feeder, seconds: float, rate_hz: float = 2.0) -> float:
    """Send ``seconds`` of condition 2 as a paced burst; return the last stamp."""
    traj = _trajectory()
    stamps = T0 + np.arange(0.0, seconds, 1.0 / rate_hz)
    for k, stamp in enumerate(stamps):
        feeder.joint(float(stamp), float(traj.position_m(stamp)))
        if k % 50 == 0:  # about 1000 messages a second: no queue overflows
            feeder.temperatures(float(stamp), dict.fromkeys(feeder.sensors, 20.0))
            feeder.spin(0.05)
    return float(stamps[-1])


def run_node_kill(workdir: Path, *, warm_s: float = 1800.0, live_s: float = 8.0,
                  checkpoint_period_s: float = 1.0) -> dict[str, Any]:
    """
    SIGKILL thermal_model mid-run, restart it, compare with an uninterrupted twin.

    The machine warms for ``warm_s`` of stamps (a paced burst), then runs in
    real time; ``live_s`` after a fresh checkpoint the node is SIGKILLed, the
    machine keeps publishing, a new node starts on the same checkpoint file
    and runs ``live_s`` more, then stops cleanly (its last checkpoint is the
    state compared). The reference twin gets every message that was sent.
    """
    from ballscrew_thermal.twin.checkpoint import load_checkpoint
    from ballscrew_thermal.twin.params import TwinParams
    from ballscrew_thermal.twin.twin import Twin

    ckpt = workdir / 'kill.npz'
    # the sensors read a constant 20 degC while the screw warms: the observer (off here)
    # would pull both twins to readings no screw gives, by amounts that depend on timing
    params = {'checkpoint_file': ckpt, 'checkpoint_period_s': checkpoint_period_s,
              'observer': 'off'}
    log = workdir / 'thermal_model.log'
    first = thermal_model_process(params, log)
    feeder = Feeder()
    traj = _trajectory()
    figures: dict[str, Any] = {}
    failed: list[str] = []
    second = None

    def run_live(seconds: float, stamp0: float, until: Callable[[], bool] | None = None
                 ) -> float:
        wall0 = time.perf_counter()
        stamp = stamp0
        k = 0
        while time.perf_counter() - wall0 < seconds:
            stamp = stamp0 + (time.perf_counter() - wall0)
            feeder.joint(stamp, float(traj.position_m(stamp)))
            if k % 20 == 0:
                feeder.temperatures(stamp, dict.fromkeys(feeder.sensors, 20.0))
            k += 1
            feeder.spin(0.05)
            if until is not None and until():
                break
        return stamp

    try:
        if not feeder.wait_for_node(first):
            raise RuntimeError('thermal_model did not come up')
        stamp = _warm_up(feeder, warm_s)
        mtime = ckpt.stat().st_mtime if ckpt.exists() else 0.0
        stamp = run_live(3.0 * checkpoint_period_s + 2.0, stamp + 0.05,
                         lambda: ckpt.exists() and ckpt.stat().st_mtime > mtime + 1e-6)
        stamp = run_live(live_s, stamp + 0.05)
        kill_stamp, kill_wall = stamp, time.perf_counter()
        first.send_signal(signal.SIGKILL)
        first.wait(10.0)
        figures['killed_with'] = 'SIGKILL'
        figures['checkpoint_age_at_kill_s'] = round(
            kill_stamp - load_checkpoint(ckpt).time_s, 3)
        feeder.spin(0.3)
        before = len(feeder.offsets)
        second = thermal_model_process(params, log)
        stamp = run_live(30.0, stamp + 0.05, lambda: len(feeder.offsets) > before)
        if len(feeder.offsets) > before:  # the first offset of the new node
            figures['restart_downtime_s'] = round(feeder.offsets[before][0] - kill_wall, 2)
        stamp = run_live(live_s, stamp + 0.05)
        joint = feeder.status('input joint_states')[2]
        figures['joint_states_lost_by_new_node'] = joint.get('lost')
        feeder.spin(1.0)
    finally:
        feeder.close()
        stop(first, signal.SIGKILL)
        code = stop(second) if second is not None else None
    figures['restart_exit_code'] = code
    text = log.read_text(errors='replace')
    figures['restored'] = 'from the checkpoint' in text
    if not figures['restored']:
        failed.append('the restarted node did not restore the checkpoint')
    final = load_checkpoint(ckpt)
    reference = Twin(TwinParams(observer='off'))
    temps = iter(sorted(feeder.sent_temps))
    pending = next(temps, None)
    for _, stamp, x in feeder.sent_joint:
        if stamp > final.time_s:
            break
        while pending is not None and pending[0] <= stamp:
            reference.on_temperature(pending[1], pending[1], pending[0], pending[2], pending[0])
            pending = next(temps, None)
        reference.on_joint_sample(stamp, x, stamp)
    reference.update()
    difference = float(np.max(np.abs(reference.model.temperature_c - final.temperature_c)))
    figures['profile_difference_vs_uninterrupted_k'] = round(difference, 4)
    figures['max_temperature_rise_k'] = round(float(final.temperature_c.max()) - 20.0, 3)
    if not difference <= 0.1:
        failed.append(f'profile after restart differs by {difference:.3f} K (> 0.1 K)')
    figures['failed'] = failed
    return figures


def run_recorder_kill(workdir: Path, *, seconds: float = 3.0, rate_hz: float = 100.0,
                      storage: str = 'mcap') -> dict[str, Any]:
    """SIGKILL ``record`` while JointState flows; ``recover``; count what survived."""
    from ballscrew_thermal.nodes.process import child_env
    from ballscrew_thermal.io.bag import read_bag, recover_bag

    bag = workdir / f'killed_{storage}'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'record', '-o', str(bag), '--storage',
         storage, '/axis/joint_states'], env=child_env(), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    feeder = Feeder(sensors=())
    failed: list[str] = []
    try:
        if not feeder.spin(20.0, lambda: feeder._joint.get_subscription_count() > 0):
            raise RuntimeError('the recorder did not subscribe')
        feeder.spin(0.5)
        wall0 = time.perf_counter()
        k = 0
        while time.perf_counter() - wall0 < seconds:
            feeder.joint(T0 + k / rate_hz, 1e-4 * (k % 1000))
            k += 1
            feeder.spin(max(0.0, wall0 + k / rate_hz - time.perf_counter()))
        kill_wall = time.perf_counter()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10.0)
    finally:
        feeder.close()
        stop(proc, signal.SIGKILL)
    recover_bag(bag)
    stamps = {round(m.data.header.stamp.sec + m.data.header.stamp.nanosec * 1e-9, 3)
              for m in read_bag(bag)}
    sent = [(wall, round(stamp, 3)) for wall, stamp, _ in feeder.sent_joint]
    lost_older = sum(1 for wall, s in sent if wall < kill_wall - 1.0 and s not in stamps)
    lost_last = sum(1 for wall, s in sent if wall >= kill_wall - 1.0 and s not in stamps)
    lost_early = sum(1 for wall, s in sent if wall < kill_wall - KILL_WINDOW_S
                     and s not in stamps)
    if lost_early:
        failed.append(f'{lost_early} messages older than {KILL_WINDOW_S:g} s before the kill '
                      'were lost')
    if stamps != {s for _, s in sent[:len(stamps)]}:
        failed.append('what survived is not the oldest messages sent')
    return {'storage': storage, 'sent': len(sent), 'readable_after_recover': len(stamps),
            'lost_older_than_1s': lost_older, 'lost_in_last_second': lost_last,
            'failed': failed}


# -- the recorder under load -------------------------------------------------------------


def cpu_hogs(count: int) -> list[subprocess.Popen]:
    """Start ``count`` processes that each keep a core busy (``while 1: pass``)."""
    return [subprocess.Popen([sys.executable, '-c', 'while 1: pass']) for _ in range(count)]


def _twin_counts(bag: Path) -> dict[str, Any]:
    """Return thermal_model's inputs and offsets published, from its last /diagnostics."""
    from ballscrew_thermal.io.bag import read_bag

    values: dict[str, dict[str, str]] = {}
    silent: list[str] = []
    for msg in read_bag(bag, topics=['/diagnostics']):
        statuses = {st.name: {kv.key: kv.value for kv in st.values} for st in msg.data.status}
        if 'thermal_model: output offset' in statuses:
            values = statuses
            silent = [st.name for st in msg.data.status if st.message == 'no message yet']
    joint = values.get('thermal_model: input joint_states', {})
    return {'joint_states_received_by_twin': int(joint.get('accepted', 0)),
            'joint_states_lost_to_twin': int(joint.get('lost', 0)),
            'offsets_published': int(values.get('thermal_model: output offset', {}).get(
                'published', 0)),
            'twin_inputs_never_heard': silent}


def run_recorder_load(workdir: Path, *, duration_s: float = 10800.0, time_scale: float = 120.0,
                      hogs: int = 2, storage: str = 'mcap', dataset: bool = False
                      ) -> dict[str, Any]:
    """
    ``bringup --record`` of condition 2's motion while ``hogs`` processes use the CPU.

    The simulator publishes ``duration_s * 10 + 1`` JointStates (10 Hz of
    simulated time); thermal_model answers each with an offset and says in
    its ``/diagnostics`` how many it published. Checks: the bag holds at
    least 99.9 % of both, and what it lacks is exactly what the recorder
    counted as lost (the rest of its figures are in the bag's custom_data).
    With ``dataset`` the recording is the data set ``workdir/recording``
    (``bag/`` and ``dataset.yaml``).
    """
    import yaml

    from ballscrew_thermal.io.bag import BagReader
    from ballscrew_thermal.nodes.process import child_env
    from ballscrew_thermal.core.params import default_config, load_conditions

    segment = dataclasses.asdict(load_conditions(default_config('working_conditions.yaml'))
                                 ['2'].segments[0])
    segment['duration_s'] = duration_s
    conditions = workdir / 'conditions.yaml'
    conditions.write_text(yaml.safe_dump({'conditions': {'load': {
        'description': f'condition 2 motion for {duration_s:g} s', 'segments': [segment]}}}))
    params = workdir / 'sim.yaml'
    params.write_text(yaml.safe_dump({'duty_cycle_sim': {'ros__parameters': {
        'conditions_file': str(conditions)}}}))
    bag = workdir / 'recording' / 'bag' if dataset else workdir / 'bag'
    log = workdir / 'bringup.log'
    busy = cpu_hogs(hogs)
    try:
        with open(log, 'w', encoding='utf8') as out:
            code = subprocess.run(
                [sys.executable, '-m', 'ballscrew_thermal.cli', 'bringup', '--condition',
                 'load', '--time-scale', repr(time_scale), '--record',
                 str(bag.parent if dataset else bag), *(['--dataset'] if dataset else []),
                 '--storage', storage, '--params', str(params)],
                env=child_env(), stdout=out, stderr=subprocess.STDOUT,
                timeout=duration_s / time_scale + 300.0).returncode
    finally:
        for proc in busy:
            stop(proc, signal.SIGKILL)
    info = BagReader(bag).metadata
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    custom = info.get('custom_data') or {}
    lost = dict(item.split(': ') for item in custom.get('recorder.lost_by_topic', '').split(', ')
                if item)
    figures: dict[str, Any] = {
        'time_scale': time_scale, 'cpu_hogs': hogs, 'simulated_s': duration_s,
        'bringup_exit_code': code,
        'joint_states_published': round(duration_s * 10.0) + 1, **_twin_counts(bag)}
    failed = [] if code == 0 else [f'bringup exited with {code} (log {log})']
    if figures['twin_inputs_never_heard']:
        failed.append(f'the twin never heard {figures["twin_inputs_never_heard"]}')
    for name, topic, published in (
            ('joint_states', '/axis/joint_states', figures['joint_states_published']),
            ('offsets', '/axis/thermal/offset', figures['offsets_published'])):
        recorded, counted = counts.get(topic, 0), int(lost.get(topic, 0))
        figures[f'{name}_in_bag'] = recorded
        figures[f'{name}_counted_lost'] = counted
        figures[f'{name}_in_bag_pct'] = round(100.0 * recorded / max(published, 1), 3)
        if recorded < 0.999 * published:
            failed.append(f'{topic}: {recorded} of {published} in the bag (< 99.9 %)')
        if recorded + counted != published:
            failed.append(f'{topic}: {recorded} in the bag + {counted} counted lost != '
                          f'{published} published')
    figures['recorder_custom_data'] = custom
    figures['failed'] = failed
    return figures


# -- stops at random instants ------------------------------------------------------------

#: A line that a clean stop never prints.
ERROR_LINE = re.compile(r'Traceback|Error|ERROR|Failed|failed|[Ee]xception|Aborted')


def _stop_once(argv: list[str], delay_s: float, sig: int, env: dict[str, str],
               timeout_s: float = 120.0) -> tuple[int, list[str]]:
    """Start ``argv``; ``delay_s`` after its first line send ``sig``; return code, error lines."""
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert proc.stdout is not None
    first = proc.stdout.readline()  # the process runs: its signal handlers are in place
    time.sleep(delay_s)
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        rest, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        rest, _ = proc.communicate()
        return -9, [f'did not exit within {timeout_s:g} s of {signal.Signals(sig).name}']
    return proc.returncode, [line for line in (first + rest).splitlines()
                             if ERROR_LINE.search(line)]


def _float_bag(path: Path, count: int = 20, period_s: float = 0.05) -> None:
    from ballscrew_thermal.io.bag import BagWriter, jazzy_typestore

    float64 = jazzy_typestore().types['std_msgs/msg/Float64']
    with BagWriter(path) as writer:
        writer.add_topic('/stops/data', 'std_msgs/msg/Float64')
        for k in range(count):
            writer.write('/stops/data', int(T0 * 1e9) + round(k * period_s * 1e9),
                         float64(data=float(k)))


def run_random_stops(workdir: Path, *, count: int = 20, seed: int = 0, workers: int = 4,
                     window_s: float = 3.0) -> dict[str, Any]:
    """
    Stop each node and command ``count`` times at random instants with SIGINT or SIGTERM.

    Each run is signalled a uniformly random 0..``window_s`` seconds
    (twice that for ``bringup``) after its first line, SIGINT and SIGTERM
    in turn; ``workers`` runs go at once, so the machine is loaded while
    they stop. thermal_model is fed by a ``duty_cycle_sim`` at 120x
    meanwhile. Every stop must exit 0 and print no error line.
    """
    from concurrent.futures import ThreadPoolExecutor

    from ballscrew_thermal.nodes.process import child_env, node_argv

    rng = random.Random(seed)
    bag = workdir / 'play_bag'
    _float_bag(bag)
    cli = [sys.executable, '-m', 'ballscrew_thermal.cli']
    sim = {'time_scale': '120.0', 'publish_clock': 'true', 'on_end': 'hold'}
    kinds: dict[str, Callable[[int], list[str]]] = {
        'thermal_model': lambda i: node_argv(
            'ballscrew_thermal.nodes.thermal_model', [],
            {'checkpoint_file': str(workdir / f'c{i}.npz')}, []),
        'duty_cycle_sim': lambda i: node_argv('ballscrew_thermal.nodes.duty_cycle_sim', [],
                                              sim, []),
        'record': lambda i: [*cli, 'record', '-o', str(workdir / f'rec{i}')],
        'play': lambda i: [*cli, 'play', str(bag), '--loop', '--rate', '4'],
        'bringup': lambda i: [*cli, 'bringup', '--time-scale', '120',
                              *(['--record', str(workdir / f'bringup{i}')] if i % 2 else [])],
    }
    env = child_env()
    figures: dict[str, Any] = {'stops_per_command': count, 'seed': seed}
    failed: list[str] = []
    feeder = subprocess.Popen(node_argv('ballscrew_thermal.nodes.duty_cycle_sim', [], sim, []),
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        for kind, argv in kinds.items():
            window = 2.0 * window_s if kind == 'bringup' else window_s
            plan = [(argv(i), rng.uniform(0.0, window),
                     signal.SIGINT if i % 2 == 0 else signal.SIGTERM) for i in range(count)]
            with ThreadPoolExecutor(workers) as pool:
                results = list(pool.map(lambda p: _stop_once(*p, env), plan))
            codes = [code for code, _ in results]
            figures[f'{kind}_exit_0'] = f'{codes.count(0)} of {count}'
            for (_, delay, sig), (code, errors) in zip(plan, results):
                if code != 0 or errors:
                    failed.append(f'{kind} stopped by {signal.Signals(sig).name} {delay:.2f} s '
                                  f'after its first line: exit {code}; {errors[:3]}')
    finally:
        stop(feeder)
    for rec in sorted(workdir.glob('rec*')) + sorted(workdir.glob('bringup*')):
        if not (rec / 'metadata.yaml').is_file():
            failed.append(f'{rec}: no metadata.yaml after a clean stop')
    figures['failed'] = failed
    return figures


# -- full or read-only file systems -------------------------------------------------------


def mount_tmpfs(path: Path, size: str = '1m') -> bool:
    """Mount a small tmpfs on ``path`` (root only); False when it cannot be done."""
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                          capture_output=True)
    return done.returncode == 0


def remount(path: Path, *, read_only: bool) -> bool:
    """Remount a tmpfs read-only or read-write."""
    done = subprocess.run(['mount', '-o', f'remount,{"ro" if read_only else "rw"}', str(path)],
                          capture_output=True)
    return done.returncode == 0


def unmount(path: Path) -> None:
    """Unmount what :func:`mount_tmpfs` mounted."""
    subprocess.run(['umount', str(path)], capture_output=True)


#: JointState messages per second fed to the recorder on the small tmpfs.
FULL_DISK_RATE_HZ = 1000.0


def _messages_indexed(bag: Path) -> int:
    """Messages in the complete splits that ``bag/metadata.yaml`` lists (0 before any)."""
    from ballscrew_thermal.core.errors import BagError
    from ballscrew_thermal.io.bag import BagReader

    try:
        return int(BagReader(bag).metadata.get('message_count', 0))
    except BagError:  # not written yet
        return 0


def fill(path: Path, leave_bytes: int = 0) -> None:
    """Fill the file system of ``path`` until at most ``leave_bytes`` are free."""
    free = os.statvfs(path).f_bavail * os.statvfs(path).f_frsize
    with open(path / 'filler', 'wb') as stream:
        try:
            stream.write(b'\0' * max(free - leave_bytes, 0))
        except OSError:
            pass


def run_full_disk(workdir: Path, *, read_only: bool = False) -> dict[str, Any]:
    """
    Put the recorder and the checkpoint on a 1 MB tmpfs that fills up (or is read-only).

    The disk is filled once the recorder's first split is on it. The recorder
    must stop with a clear error and a non-zero exit, and every message it
    had on disk stays readable (after ``recover`` once there is space);
    thermal_model must say in ``/diagnostics`` that the checkpoint is not
    written and keep publishing offsets. Needs root (mount); the caller
    skips when :func:`mount_tmpfs` fails.
    """
    from ballscrew_thermal.nodes.process import child_env
    from ballscrew_thermal.core.errors import BagError
    from ballscrew_thermal.io.bag import read_bag, recover_bag

    disk = workdir / 'small_fs'
    mounted = mount_tmpfs(disk)
    if not mounted and not (read_only and os.geteuid() != 0):
        raise PermissionError(f'cannot mount a tmpfs on {disk} (needs root)')
    kind = ('1 MB tmpfs, ' if mounted else 'directory with mode 0555, ') + (
        'read-only' if read_only else 'filled up')
    figures: dict[str, Any] = {'file_system': kind}
    failed: list[str] = []
    rec = node = None
    feeder = None
    try:
        bag = disk / 'bag'
        if read_only and mounted:
            remount(disk, read_only=True)
        elif read_only:  # not root: permissions stop us (they do not stop root)
            disk.chmod(0o555)
        rec = subprocess.Popen(
            [sys.executable, '-m', 'ballscrew_thermal.cli', 'record', '-o', str(bag),
             '--split', '0.2', '/axis/joint_states'], env=child_env(), stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        node = thermal_model_process({'checkpoint_file': disk / 'ckpt' / 'c.npz',
                                      'checkpoint_period_s': 0.5},
                                     workdir / 'thermal_model.log')
        feeder = Feeder()
        if not feeder.wait_for_node(node):
            raise RuntimeError('thermal_model did not come up')
        # the recorder must be recording when the disk fills: on a loaded machine it can
        # take longer to start than the feed lasts, and then it has nothing to keep
        if not feeder.spin(30.0, lambda: feeder.subscribers() >= 2 or rec.poll() is not None):
            raise RuntimeError('the recorder did not subscribe to /axis/joint_states')
        # A paced feed (FULL_DISK_RATE_HZ): the disk is filled only once a split is on
        # it, so that "what was written before" is never empty by a race between the
        # recorder's first split and the checkpoint for the last free bytes.
        written_before_fill = 0
        wall0 = wall_filled = time.perf_counter()
        k = 0
        while time.perf_counter() - wall0 < 12.0:
            feeder.joint(T0 + k * 1e-3, 0.4)
            k += 1
            if k % 20 == 0:
                feeder.spin(20 / FULL_DISK_RATE_HZ)
            if not read_only and not written_before_fill:
                written_before_fill = _messages_indexed(bag)
                if written_before_fill:
                    fill(disk)
                    wall_filled = time.perf_counter()
            if (rec.poll() is not None and (read_only or written_before_fill)
                    and time.perf_counter() - wall_filled > 3.0):
                break
        if not read_only:
            figures['messages_on_disk_when_it_filled'] = written_before_fill
            if not written_before_fill:
                failed.append('the recorder wrote no split to the disk in 12 s')
        feeder.spin(1.5)
        count_before = len(feeder.offsets)
        for j in range(100):
            feeder.joint(T0 + (k + j) * 1e-3, 0.4)
        feeder.spin(1.5, lambda: len(feeder.offsets) >= count_before + 100)
        figures['offsets_after_checkpoint_failed'] = len(feeder.offsets) - count_before
        level, message, _ = feeder.status('model')
        figures['model_status'] = f'{STATUS_LEVELS[level] if level >= 0 else "none"}: {message}'
        if level != 1 or 'cannot write checkpoint' not in message:
            failed.append('thermal_model did not report the checkpoint failure at WARN')
        if figures['offsets_after_checkpoint_failed'] < 100:
            failed.append('thermal_model stopped publishing offsets')
        try:
            _, err = rec.communicate(timeout=15.0)
        except subprocess.TimeoutExpired:
            rec.kill()
            _, err = rec.communicate()
        figures['recorder_exit_code'] = rec.returncode
        lines = [line for line in err.splitlines() if line.startswith('ERROR')]
        figures['recorder_error'] = lines[-1] if lines else err.strip()[-300:]
        if rec.returncode == 0 or not lines or 'Traceback' in err:
            failed.append('the recorder did not stop with a clear ERROR and exit code 1')
    finally:
        if feeder is not None:
            feeder.close()
        for proc in (rec, node):
            if proc is not None:
                stop(proc)
        if read_only:
            remount(disk, read_only=False) if mounted else disk.chmod(0o755)
        (disk / 'filler').unlink(missing_ok=True)
        if mounted and sys.exc_info()[0] is not None:
            unmount(disk)
        if not read_only:
            try:
                recover_bag(bag)
                readable = len(list(read_bag(bag)))
                figures['recorded_messages_readable_after_recover'] = readable
                if readable < figures.get('messages_on_disk_when_it_filled', 0):
                    failed.append('messages on disk before it filled were lost')
            except BagError as err:
                figures['recorded_messages_readable_after_recover'] = f'none: {err}'
                failed.append('nothing the recorder wrote before the disk filled is readable')
        if mounted:
            unmount(disk)
    figures['failed'] = failed
    return figures
