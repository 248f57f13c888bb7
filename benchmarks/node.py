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
Benchmark of the ``thermal_model`` node: load held, CPU share, latency, memory.

``python -m benchmarks.node --duration 30 --executor all`` prints the figures
(:func:`main`); started with ``--ros-args`` it is the floor node
(:func:`floor_main`).

:func:`run_bench` starts ``thermal_model`` in its own process (default
parameters, checkpoints into a temporary directory), publishes JointState
at ``joint_rate_hz`` and 8 temperatures at ``temperature_rate_hz`` from this
process (a :class:`~benchmarks.faults.Feeder`), and measures
over ``duration_s``: the messages sent and those the node accepted and lost
(its ``/diagnostics`` counters, losses from the publisher's sequence
numbers), the node's CPU time (utime + stime of ``/proc/<pid>/stat``) per
wall second, that of its main thread alone (the spin loop; the rest is the
middleware's threads), its resident memory once a second, and the latency from
publishing each JointState to receiving the offset the node publishes for
it (both clocks are this process's, so no clock offset enters).

Two floors run :func:`floor_main` instead of ``thermal_model``, with the
same subscriptions and QoS, each JointState answered by a constant offset
and nothing else done. ``bare``: in Python, by the node's own spin loop;
measured beside the node, it says how much of the node's CPU is the
rclpy/DDS cost of this design. ``compiled``: in C (``floor_responder.c``,
compiled here against the rcl headers of the ROS install, see
:func:`build_floor_responder`), from the middleware's thread with no Python
per message: what answering JointState costs a process at all.

``rate`` runs ``thermal_model`` with ``offset_mode: rate`` (not woken by each
JointState; offset and line at ``publish_rate_hz``): its latency is from a
JointState to the stamped offset answering it (``offset_stamped`` carries
the sample's stamp), over the samples answered. ``--json`` runs the four
variants a controller chooses between in one run and prints one JSON object
(:func:`variants_json`) with the targets: rate <= 2.0 % of a core,
per_sample <= 1.3 times the Python floor of the same run. With ``--repeat N``
the variants take turns N times (each round in another order) and the
targets are judged on the medians (:func:`median_rounds`; per_sample's on the
median of its ratio to the floor round by round): one round's CPU share moves
by a quarter with what else runs on a shared machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
from typing import Any, Sequence

import numpy as np

from ballscrew_thermal.commands.argtypes import positive_float, positive_int
from ballscrew_thermal.commands.progress import bar

from benchmarks import make_parser, round_order, run

WARMUP_S = 3.0
#: What ``--executor`` measures: the node (lean or stock spin, or rate mode) or a floor.
VARIANTS = ('bare', 'compiled', 'lean', 'stock', 'rate', 'lean_observer_off')
#: ``--json``: its names of the variants, measured in this order.
JSON_VARIANTS = {'compiled_floor': 'compiled', 'python_floor': 'bare', 'per_sample': 'lean',
                 'rate': 'rate', 'per_sample_observer_off': 'lean_observer_off'}
#: Targets of ``--json``: rate mode's CPU [% of a core]; per_sample over the Python floor.
RATE_CPU_TARGET = 2.0
PER_SAMPLE_OVER_FLOOR_TARGET = 1.3
#: The node with its observer (the default) over the node without, per_sample mode.
OBSERVER_CPU_RATIO_TARGET = 1.5
FLOOR_SOURCE = Path(__file__).with_name('floor_responder.c')


def _cpu_s(pid: int, thread: bool = False) -> float:
    """CPU time of process ``pid`` [s] (``thread``: of its main thread only)."""
    path = f'/proc/{pid}/task/{pid}/stat' if thread else f'/proc/{pid}/stat'
    with open(path, encoding='ascii') as stream:
        fields = stream.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _counters(feeder: Any) -> dict[str, int]:
    """Return the accepted, lost and rejected messages the node reports, by kind."""
    out = {'joint_accepted': 0, 'joint_lost': 0, 'temperature_accepted': 0,
           'temperature_lost': 0, 'rejected': 0}
    for name, (_, _, values) in feeder.statuses.items():
        if ': input ' not in name:
            continue
        kind = 'joint' if name.endswith('joint_states') else 'temperature'
        out[f'{kind}_accepted'] += int(values.get('accepted', 0))
        out[f'{kind}_lost'] += int(values.get('lost', 0))
        out['rejected'] += int(values.get('rejected', 0))
    return out


def _fresh_counters(feeder: Any, timeout_s: float = 5.0) -> dict[str, int]:
    """Counters from a /diagnostics that arrived after this call."""
    feeder.statuses.clear()
    feeder.spin(timeout_s, lambda: any(': input joint_states' in n for n in feeder.statuses)
                and sum(': input ' in n for n in feeder.statuses) >= 9)
    return _counters(feeder)


def _settled_counters(feeder: Any, timeout_s: float = 20.0) -> dict[str, int]:
    """Counters once two reports in a row agree (a node behind works off its queue first)."""
    end = time.monotonic() + timeout_s
    last = _fresh_counters(feeder)
    while time.monotonic() < end:
        now = _fresh_counters(feeder)
        if now == last:
            break
        last = now
    return last


def ros_prefixes() -> list[Path]:
    """Install prefixes holding rcl's headers: this venv (PyPI wheels), then AMENT_PREFIX_PATH."""
    candidates = [Path(sys.prefix)]
    candidates += [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                   if p]
    return [p for p in candidates if (p / 'include' / 'rcl' / 'rcl' / 'rcl.h').is_file()
            or (p / 'include' / 'rcl' / 'rcl.h').is_file()]


def build_floor_responder(directory: str | Path) -> Path:
    """
    Compile ``floor_responder.c`` into ``directory``; return the extension module's path.

    Uses this Python's C compiler and headers, and rcl's headers and
    libraries from :func:`ros_prefixes`. Raises RuntimeError saying why
    when they are missing or the compiler fails.
    """
    prefixes = ros_prefixes()
    if not prefixes:
        raise RuntimeError(f'no rcl headers under {sys.prefix} or AMENT_PREFIX_PATH')
    out = Path(directory) / ('floor_responder' + sysconfig.get_config_var('EXT_SUFFIX'))
    cmd = (sysconfig.get_config_var('CC') or 'cc').split()
    cmd += ['-O2', '-shared', '-fPIC', '-o', str(out), str(FLOOR_SOURCE),
            '-I' + sysconfig.get_paths()['include']]
    for prefix in prefixes:
        include = prefix / 'include'
        cmd += ['-I' + str(include)] + sorted('-I' + str(d) for d in include.iterdir()
                                              if d.is_dir())
        cmd += ['-L' + str(prefix / 'lib')]
    cmd += ['-lrcl', '-lrmw', '-lrcutils']
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as err:
        raise RuntimeError(f'cannot run the C compiler {cmd[0]}: {err}') from err
    if done.returncode != 0:
        tail = ' | '.join(done.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f'cannot compile {FLOOR_SOURCE.name}: {tail}')
    return out


def load_floor_responder(path: str | Path) -> Any:
    """Import the compiled floor (after rclpy, whose libraries resolve its rcl symbols)."""
    spec = importlib.util.spec_from_file_location('floor_responder', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def floor_main(args: list[str] | None = None) -> int:
    """
    Run a floor node: thermal_model's inputs, a constant offset, no model.

    ROS parameters: ``floor`` (``python``: answered by the lean spin loop;
    ``compiled``: by the extension at ``library``, no Python spins).
    """
    import rclpy
    import rclpy.node
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64

    from ballscrew_thermal.nodes.runtime import run_node
    from ballscrew_thermal.nodes.thermal_model import INPUT_DEPTH
    from ballscrew_thermal.twin.params import TwinParams

    p = TwinParams()  # thermal_model's default topics and sensors

    class Floor(rclpy.node.Node):
        LEAN_SPIN = True

        def __init__(self) -> None:
            super().__init__('thermal_model')
            self.declare_parameter('floor', 'python')  # read from argv, before rclpy.init
            self.library = self.declare_parameter('library', '').value
            self.offset = self.create_publisher(Float64, p.topic('offset'), 10)
            msg = Float64(data=0.0)
            self.joint = self.create_subscription(
                JointState, p.joint_topic, lambda data: self.offset.publish(msg), INPUT_DEPTH,
                raw=True)
            self.temperatures = [
                self.create_subscription(Temperature, p.temperature_prefix + sensor,
                                         lambda data: None, INPUT_DEPTH, raw=True)
                for sensor in p.sensors]
            self.URGENT_TOPICS = (self.joint.topic_name,)

    argv = sys.argv if args is None else args
    if 'floor:=compiled' not in argv:  # decided before rclpy.init: who handles signals
        return run_node(Floor, argv)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = Floor()
    responder = load_floor_responder(node.library)
    try:
        responder.attach(node.joint.handle.pointer, node.offset.handle.pointer, 0.0)
        for sub in node.temperatures:
            responder.attach(sub.handle.pointer)
        while not stop.wait(1.0):
            pass
    finally:
        responder.detach_all()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_bench(duration_s: float = 30.0, joint_rate_hz: float = 100.0,
              temperature_rate_hz: float = 1.0,
              node_params: dict[str, Any] | None = None, *, variant: str = 'lean'
              ) -> dict[str, Any]:
    """
    Run the benchmark; return the figures (counts, CPU %, latency in ms, memory in MB).

    ``variant``: one of :data:`VARIANTS`; ``bare`` and ``compiled`` measure
    :func:`floor_main` instead of ``thermal_model`` (they publish no
    ``/diagnostics``: their counts are those of the offsets). ``compiled``
    raises RuntimeError when the responder cannot be built here.
    """
    from benchmarks.faults import (
        Feeder, node_process, rss_mb, stop, T0, thermal_model_process)

    if variant not in VARIANTS:
        raise ValueError(f'variant {variant!r} is not one of {", ".join(VARIANTS)}')
    tmp = tempfile.mkdtemp(prefix='node-bench-')
    log = os.path.join(tmp, 'thermal_model.log')
    bare = variant in ('bare', 'compiled')
    if variant == 'compiled':
        library = build_floor_responder(tmp)
        proc = node_process('benchmarks.node',
                            {'floor': 'compiled', 'library': library}, log)
    elif bare:
        proc = node_process('benchmarks.node', {'floor': 'python'}, log)
    else:
        mode: dict[str, Any] = {'offset_mode': 'rate'} if variant == 'rate' else {}
        if variant == 'lean_observer_off':
            mode['observer'] = 'off'
        proc = thermal_model_process({'checkpoint_file': f'{tmp}/bench.npz',
                                      'lean_spin': variant != 'stock', **mode,
                                      **(node_params or {})}, log)
    counters = _offset_counters if bare else _settled_counters
    feeder = Feeder('node_bench')
    answers: list[tuple[float, float]] = []  # (wall, stamp of the answered JointState)
    if variant == 'rate':
        from sensor_msgs.msg import JointState
        feeder.node.create_subscription(
            JointState, '/axis/thermal/offset_stamped', lambda m: answers.append((
                time.perf_counter(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)), 100)
    try:
        if not feeder.wait_for_node(proc):
            raise RuntimeError('thermal_model did not come up')
        stamp0 = T0 + 1.0
        _feed(feeder, WARMUP_S, joint_rate_hz, temperature_rate_hz, stamp0)
        feeder.spin(0.5)  # let the offsets in flight arrive
        before = counters(feeder)
        n0, r0 = len(feeder.sent_joint), len(feeder.offsets)
        temps0 = len(feeder.sent_temps)
        rss = [rss_mb(proc.pid)]
        cpu0, wall0 = _cpu_s(proc.pid), time.monotonic()
        spin0 = _cpu_s(proc.pid, thread=True)
        start = stamp0 + WARMUP_S + 1.0
        _feed(feeder, duration_s, joint_rate_hz, temperature_rate_hz, start,
              every_second=lambda: rss.append(rss_mb(proc.pid)))
        feeder.joint(start + duration_s + 1.0, 0.4)  # a loss at the very end shows as a gap
        cpu1, wall1 = _cpu_s(proc.pid), time.monotonic()
        spin1 = _cpu_s(proc.pid, thread=True)
        rss.append(rss_mb(proc.pid))
        feeder.spin(1.0)
        after = counters(feeder)
        n1, r1 = len(feeder.sent_joint), len(feeder.offsets)
        sent_temps = len(feeder.sent_temps) - temps0
    finally:
        feeder.close()
        stop(proc)
    sent, received = n1 - n0, r1 - r0
    figures: dict[str, Any] = {
        'duration_s': round(wall1 - wall0, 2),
        'joint_states_sent': sent,
        'joint_rate_achieved_hz': round(sent / (wall1 - wall0), 1),
        'joint_states_accepted_by_node': after['joint_accepted'] - before['joint_accepted'],
        'joint_states_lost': after['joint_lost'] - before['joint_lost'],
        'temperatures_sent': sent_temps,
        'temperatures_accepted_by_node': (after['temperature_accepted']
                                          - before['temperature_accepted']),
        'temperatures_lost': after['temperature_lost'] - before['temperature_lost'],
        'offsets_received': received,
        'cpu_percent_of_one_core': round(100.0 * (cpu1 - cpu0) / (wall1 - wall0), 2),
        # the Python thread that spins (the rest: the middleware's threads)
        'cpu_percent_spin_thread': round(100.0 * (spin1 - spin0) / (wall1 - wall0), 2),
        'rss_mb_start': round(rss[0], 1),
        'rss_mb_end': round(rss[-1], 1),
        'rss_mb_max': round(max(rss), 1),
        'rss_mb_per_minute': round(60.0 * float(np.polyfit(np.arange(len(rss)), rss, 1)[0]), 3),
        'machine_load_average_1min': round(os.getloadavg()[0], 2),  # others share the cores
    }
    figures['offsets_lost_on_the_way'] = _sequence_gaps(feeder.offset_sequence[r0:r1])
    if bare:
        for key in ('temperatures_accepted_by_node', 'temperatures_lost'):
            figures[key] = f'not counted ({variant})'
    if variant == 'rate':  # from each answered JointState to its stamped offset
        sent_at = {round(stamp, 6): wall for wall, stamp, _ in feeder.sent_joint[n0:n1]}
        first: dict[float, float] = {}  # the first answer; later ones repeat it (held)
        for wall, stamp in answers:
            first.setdefault(round(stamp, 6), wall)
        latency_ms = 1e3 * np.array([wall - sent_at[key] for key, wall in first.items()
                                     if key in sent_at])
        figures['offsets_received'] = int(latency_ms.size)
        if latency_ms.size:
            figures.update({
                'latency_samples': int(latency_ms.size),
                'latency_ms_median': round(float(np.median(latency_ms)), 3),
                'latency_ms_p99': round(float(np.percentile(latency_ms, 99)), 3),
                'latency_ms_max': round(float(latency_ms.max()), 3)})
        else:
            figures['latency_ms_median'] = 'no stamped offset received'
    elif figures['joint_states_lost'] == 0:
        # The node publishes its q-th offset for the q-th JointState it accepted (none are
        # withheld here); the offsets' publication sequence numbers give q even when some
        # offsets were lost between the node and here.
        index = np.array(feeder.offset_sequence[r0:r1]) - before['joint_accepted'] - 1
        keep = (index >= 0) & (index < sent)
        arrived = np.array([w for w, _ in feeder.offsets[r0:r1]])[keep]
        sent_at = np.array([w for w, _, _ in feeder.sent_joint[n0:n1]])[index[keep]]
        latency_ms = 1e3 * (arrived - sent_at)
        figures.update({
            'latency_samples': int(keep.sum()),
            'latency_ms_median': round(float(np.median(latency_ms)), 3),
            'latency_ms_p99': round(float(np.percentile(latency_ms, 99)), 3),
            'latency_ms_max': round(float(latency_ms.max()), 3)})
    else:
        figures['latency_ms_median'] = 'not matched (JointStates were lost)'
    return figures


def _offset_counters(feeder: Any) -> dict[str, int]:
    """Counters of the bare node: one offset per JointState it took (none lost here)."""
    answered = feeder.offset_sequence[-1] if feeder.offset_sequence else 0
    return {'joint_accepted': answered, 'joint_lost': 0,
            'temperature_accepted': 0, 'temperature_lost': 0, 'rejected': 0}


def _sequence_gaps(sequence: list[int]) -> int:
    """Messages missing from a run of publication sequence numbers."""
    seq = np.array(sequence)
    steps = np.diff(seq)
    return int(np.sum(steps[steps > 1] - 1)) if seq.size > 1 else 0


def _feed(feeder: Any, seconds: float, joint_rate_hz: float, temperature_rate_hz: float,
          stamp0: float, every_second: Any = None) -> None:
    """Publish at the given rates for ``seconds``, on a schedule (no drift), spinning between."""
    wall0 = time.perf_counter()
    k = j = 0
    next_second = 1.0
    while True:
        elapsed = time.perf_counter() - wall0
        if elapsed >= seconds:
            return
        while k / joint_rate_hz <= elapsed:
            t = k / joint_rate_hz
            feeder.joint(stamp0 + t, 0.4 + 0.3 * np.sin(0.3 * t), 0.09 * np.cos(0.3 * t))
            k += 1
        while j / temperature_rate_hz <= elapsed:
            feeder.temperatures(stamp0 + j / temperature_rate_hz,
                                dict.fromkeys(feeder.sensors, 20.5))
            j += 1
        if every_second is not None and elapsed >= next_second:
            every_second()
            next_second += 1.0
        feeder.executor.spin_once(timeout_sec=max(0.0, min(
            (k / joint_rate_hz) - (time.perf_counter() - wall0), 0.001)))


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.node``."""
    p = make_parser(
        'node',
        'Feed thermal_model (in a process of its own) JointState and 8 temperatures; print '
        'its CPU share, the JointState -> offset latency and the counts.',
        '--duration 30 --executor all', '--json --duration 20 --repeat 3')
    p.add_argument('--duration', type=positive_float, default=30.0,
                   help='seconds measured (30)')
    p.add_argument('--joint-rate', type=positive_float, default=100.0,
                   help='JointState rate [Hz] (100)')
    p.add_argument('--executor', choices=(*VARIANTS, 'both', 'all'), default='lean',
                   help="the node's lean spin loop, rclpy's SingleThreadedExecutor, the bare "
                   'floor (same inputs and loop, no model), the compiled floor (same inputs, '
                   'answered in C, no Python per message), rate (offset_mode: rate), both = '
                   'lean + stock, all = compiled + bare + lean + stock + rate, one after the '
                   'other; lean_observer_off: lean with observer off')
    p.add_argument('--json', action='store_true',
                   help='run compiled_floor, python_floor, per_sample and rate in one run and '
                   'print one JSON object with their figures and the targets')
    p.add_argument('--temperature-rate', type=positive_float, default=1.0,
                   help='Hz per temperature sensor (8 sensors)')
    p.add_argument('--repeat', type=positive_int, default=1, metavar='N',
                   help='--json: the variants take turns N times, each round in another '
                   'order; the targets are judged on the medians (1)')
    return p


#: Figures of a round that :func:`median_rounds` takes the median of, and those it sums.
MEDIAN_KEYS = ('cpu_percent_of_one_core', 'cpu_percent_spin_thread', 'latency_ms_median',
               'latency_ms_p99', 'latency_ms_max', 'machine_load_average_1min')
SUMMED_KEYS = ('duration_s', 'joint_states_sent', 'joint_states_accepted_by_node',
               'joint_states_lost', 'temperatures_sent', 'temperatures_accepted_by_node',
               'temperatures_lost', 'offsets_received', 'offsets_lost_on_the_way',
               'latency_samples')


def median_rounds(rounds: Sequence[dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """
    Merge rounds of :func:`run_bench` figures by variant: the median of :data:`MEDIAN_KEYS`.

    Counts are summed over the rounds, memory is the largest; each variant
    keeps its CPU share of every round (``cpu_percent_rounds``) and the number
    of rounds its latency median is of (a round that matched none has text
    there). A variant not measured in some round keeps the reason.
    """
    merged: dict[str, dict[str, Any]] = {}
    for name in rounds[0]:
        runs = [r[name] for r in rounds]
        failed = [f for f in runs if 'not measured' in f]
        if failed:
            merged[name] = failed[0]
            continue
        out: dict[str, Any] = {'rounds': len(runs)}
        for key in MEDIAN_KEYS:
            values = [f[key] for f in runs if isinstance(f.get(key), (int, float))]
            out[key] = round(float(np.median(values)), 3) if values else runs[0].get(key)
        out['latency_rounds'] = sum(isinstance(f.get('latency_ms_median'), (int, float))
                                    for f in runs)
        for key in SUMMED_KEYS:
            values = [f[key] for f in runs if isinstance(f.get(key), (int, float))]
            out[key] = sum(values) if values else runs[0].get(key)
        out['rss_mb_max'] = max(f['rss_mb_max'] for f in runs)
        out['cpu_percent_rounds'] = [f['cpu_percent_of_one_core'] for f in runs]
        merged[name] = out
    return merged


def variants_json(figures: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """
    Return ``{"variants": {name: {cpu_percent, latency_ms, sent, accepted}}, "targets": ...}``.

    ``figures``: :func:`run_bench`'s figures by ``--json`` name
    (:data:`JSON_VARIANTS`); a variant not measured keeps its reason.
    """
    out: dict[str, Any] = {}
    for name, f in figures.items():
        if 'not measured' in f:
            out[name] = {'not_measured': f['not measured']}
            continue
        latency = {key: f.get(f'latency_ms_{key}') for key in ('median', 'p99', 'max')}
        out[name] = {'cpu_percent': f['cpu_percent_of_one_core'],
                     'latency_ms': {'p50': latency['median'], 'p99': latency['p99'],
                                    'max': latency['max']},
                     'sent': f['joint_states_sent'],
                     'accepted': f['joint_states_accepted_by_node'],
                     'offsets_received': f['offsets_received'],
                     'machine_load_average_1min': f['machine_load_average_1min']}
        if 'cpu_percent_spin_thread' in f:
            out[name]['spin_thread_cpu_percent'] = f['cpu_percent_spin_thread']
        if 'cpu_percent_rounds' in f:
            out[name]['cpu_percent_rounds'] = f['cpu_percent_rounds']
    cpu = {name: v.get('cpu_percent') for name, v in out.items()}
    ratio = (cpu['per_sample'] / cpu['python_floor']
             if cpu.get('per_sample') is not None and cpu.get('python_floor') else None)
    rounds = {name: out.get(name, {}).get('cpu_percent_rounds')
              for name in ('per_sample', 'python_floor')}
    by_round = (None if None in rounds.values() else
                [round(a / b, 3) for a, b in zip(rounds['per_sample'], rounds['python_floor'])])
    of_medians = ratio
    if by_round:  # the rounds are pairs measured minutes apart: judge their median ratio
        ratio = float(np.median(by_round))
    observer = (cpu['per_sample'] / cpu['per_sample_observer_off']
                if cpu.get('per_sample') is not None and cpu.get('per_sample_observer_off')
                else None)
    return {'variants': out, 'targets': {
        'rate_cpu_percent_max': RATE_CPU_TARGET,
        'rate_met': cpu.get('rate') is not None and cpu['rate'] <= RATE_CPU_TARGET,
        'per_sample_over_python_floor_max': PER_SAMPLE_OVER_FLOOR_TARGET,
        'per_sample_over_python_floor': None if ratio is None else round(ratio, 3),
        **({} if by_round is None else {
            'per_sample_over_python_floor_rounds': by_round,
            'per_sample_over_python_floor_of_medians': round(of_medians, 3)
            if of_medians is not None else None}),
        'per_sample_met': ratio is not None and ratio <= PER_SAMPLE_OVER_FLOOR_TARGET,
        'observer_cpu_ratio_max': OBSERVER_CPU_RATIO_TARGET,
        'observer_cpu_ratio': None if observer is None else round(observer, 3),
        'observer_met': observer is not None and observer <= OBSERVER_CPU_RATIO_TARGET}}


def cmd_node_bench(args: argparse.Namespace) -> int:
    """Measure thermal_model's CPU share and JointState -> offset latency; print them."""
    if args.json:
        names = list(JSON_VARIANTS)
        rounds: list[dict[str, dict[str, Any]]] = [{} for _ in range(args.repeat)]
        turns = [(k, name) for k in range(args.repeat) for name in round_order(names, k)]
        for k, name in bar(turns, 'variant'):
            try:
                rounds[k][name] = run_bench(args.duration, args.joint_rate,
                                            args.temperature_rate, variant=JSON_VARIANTS[name])
            except RuntimeError as err:  # the compiled floor needs a compiler and rcl headers
                if name != 'compiled_floor':
                    raise
                rounds[k][name] = {'not measured': str(err)}
        measured = median_rounds([{name: r[name] for name in names} for r in rounds])
        print(json.dumps(variants_json(measured if args.repeat > 1 else rounds[0])))
        return 0
    variants = {'both': ['lean', 'stock'],
                'all': ['compiled', 'bare', 'lean', 'stock', 'rate']}.get(
        args.executor, [args.executor])
    for variant in bar(variants, 'variant'):
        try:
            figures = run_bench(args.duration, args.joint_rate, args.temperature_rate,
                                variant=variant)
        except RuntimeError as err:  # the compiled floor needs a C compiler and rcl headers
            if variant != 'compiled':
                raise
            figures = {'not measured': str(err)}
        for key, value in figures.items():
            print(f'{variant} {key}: {value}' if len(variants) > 1 else f'{key}: {value}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m benchmarks.node``; return the exit code."""
    return run(build_parser(), cmd_node_bench, argv, lambda _args: True)


if __name__ == '__main__':
    sys.exit(floor_main() if '--ros-args' in sys.argv else main())
