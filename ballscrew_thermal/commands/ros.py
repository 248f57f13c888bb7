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
ROS subcommands: ``bringup``, ``record``, ``recover``, ``play``, ``replay``.

``bringup`` starts each node in its own process, the way ``launch`` would
(parameters files, remaps, ``[name]`` log prefixes, SIGINT/SIGTERM
forwarded, all stopped when one exits, non-zero exit when one fails).
``record``/``play`` are small stand-ins for ``ros2 bag`` built on rosbags;
``replay`` runs the twin offline over a data set (no DDS) into a new bag.
rclpy is imported only by the subcommands that need it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Any, Callable, Sequence


from ballscrew_thermal.commands import add_command
from ballscrew_thermal.commands.argtypes import positive_float, positive_int
from ballscrew_thermal.core.errors import BagError, ParameterError
from ballscrew_thermal.core.observer import MODES as OBSERVER_MODES
from ballscrew_thermal.core.params import (
    default_config, DEFAULT_MACHINE_FILE, load_machine, shipped_config_dir)
from ballscrew_thermal.io.bag import RECORD_DEPTH
from ballscrew_thermal.nodes.process import Child, node_argv, read_params_file

#: Nodes of ``bringup`` in start order (the recorder, if any, starts first).
NODE_MODULES = {
    'thermal_model': 'ballscrew_thermal.nodes.thermal_model',
    'duty_cycle_sim': 'ballscrew_thermal.nodes.duty_cycle_sim',
}
#: The recorder merges its splits into one file when it stops: it gets longer.
RECORDER_STOP_TIMEOUT_S = 120.0
#: What bringup waits for the recorder to subscribe to before the simulator starts.
OFFSET_TOPIC = '/axis/thermal/offset'
#: bringup sizes the recorder's queues to hold this many seconds of JointState.
RECORD_QUEUE_S = 10.0


def register(subparsers: Any) -> None:
    """Add the ROS subcommands."""
    p = add_command(
        subparsers, 'bringup', 'start duty_cycle_sim, thermal_model (and record)',
        'Start the simulator and the twin (and the recorder first, with --record), each in '
        'a process of its own with the package params files, as launch would; SIGINT or '
        'SIGTERM stops them all (exit 0), a node that fails stops the rest (exit 1).',
        '--condition 2 --time-scale 120 --record run1   # 3 h in 90 s',
        '--record run1 --dataset   # run1/bag/ and run1/dataset.yaml: a data set')
    p.add_argument('--condition', default='2',
                   help='working condition of the shipped working_conditions.yaml (default 2)')
    p.add_argument('--time-scale', type=positive_float, default=120.0,
                   help='simulated seconds per wall second (default 120)')
    p.add_argument('--record', metavar='DIR', help='record every topic into this new bag')
    p.add_argument('--dataset', action='store_true',
                   help='with --record: make DIR a data set (DIR/bag/ and DIR/dataset.yaml '
                   'naming the condition and the machine file), ready for close-loop')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='bag storage format of --record (default mcap)')
    p.add_argument('--params', metavar='FILE', action='append', default=[],
                   help='ROS params file for every node (after the package defaults)')
    p.add_argument('--remap', metavar='FROM:=TO', action='append', default=[],
                   help='topic remap for every node')
    p.add_argument('--grace', type=positive_float, default=2.0,
                   help='seconds the others run on after the simulator ends (default 2)')
    p.add_argument('--axes', type=axis_list, default=('x',), metavar='J1,J2,...',
                   help='joints of the cell (default x: one axis, topics under /axis/); with '
                   'several, one twin per joint in namespace /axis_<joint> on /joint_states, '
                   'the simulator moving all of them')
    p.add_argument('--machine', metavar='JOINT=FILE', action='append', default=[],
                   help="machine file of a joint of --axes (default: x the package's DK-1200 "
                   'X axis, y the shipped example Y axis example_y_axis.yaml)')
    p.set_defaults(func=cmd_bringup, needs_ros=_always)

    p = add_command(
        subparsers, 'record', 'record topics into a crash-safe rosbag2',
        'Record topics (all but /rosout and /parameter_events by default) into a rosbag2 '
        'that a SIGKILL leaves readable up to its last split; messages lost on the way are '
        'counted per topic and reported at the end, on /diagnostics and in the bag.',
        '-o run1 /axis/joint_states /axis/thermal/offset', '-o run1 --dataset')
    p.add_argument('-o', '--output', required=True, metavar='DIR', help='new bag directory')
    p.add_argument('topics', nargs='*', help='topics (default: all)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='storage format (default mcap)')
    p.add_argument('--split', type=positive_float, default=1.0, metavar='S',
                   help='seconds per split: at most this is lost on a kill (default 1)')
    p.add_argument('--dataset', action='store_true',
                   help='make DIR a data set: the bag in DIR/bag/ and DIR/dataset.yaml (see '
                   '--description, --machine-file), which close-loop and calibrate read')
    p.add_argument('--description', metavar='TEXT',
                   help='with --dataset: the text of dataset.yaml (default: when and what)')
    p.add_argument('--machine-file', metavar='FILE',
                   help='with --dataset: the machine parameter file the data set refers to')
    p.add_argument('--queue-depth', type=positive_int, default=RECORD_DEPTH, metavar='N',
                   help='messages each subscription holds while the recorder waits for a '
                   f'core (default {RECORD_DEPTH}: 8 s at 1200 Hz)')
    p.set_defaults(func=cmd_record, needs_ros=_always)

    p = add_command(
        subparsers, 'recover', 'make a bag whose writer died readable',
        'Rebuild metadata.yaml of a bag whose writer was killed from its complete storage '
        'files, salvage what the incomplete ones hold, and move the rest to set_aside/.',
        'run1')
    p.add_argument('bag', metavar='DIR', help='the bag directory')
    p.set_defaults(func=cmd_recover)

    p = add_command(
        subparsers, 'play', "publish a bag's messages with their timing",
        "Publish a bag's messages with their recorded timing and QoS, scaled by --rate; "
        'SIGINT or SIGTERM ends it between two messages (exit 0, the count printed).',
        'run1 --rate 10 --clock', 'run1 --loop --wait-for-subscribers /axis/joint_states')
    p.add_argument('bag', metavar='DIR', help='the bag directory')
    p.add_argument('--rate', type=positive_float, default=1.0,
                   help='bag seconds per wall second (default 1)')
    p.add_argument('--clock', action='store_true',
                   help="publish /clock at 100 Hz from the bag time (instead of the bag's own)")
    p.add_argument('--loop', action='store_true', help='play again until stopped')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    p.add_argument('--discovery-wait', type=positive_float, default=0.5, metavar='S',
                   help='seconds between creating the publishers and the first message, for '
                   'subscribers to discover them (default 0.5)')
    p.add_argument('--wait-for-subscribers', nargs='*', metavar='TOPIC',
                   help='before that, wait until each TOPIC has a subscriber (no TOPIC: until '
                   'any topic played has one)')
    p.set_defaults(func=cmd_play, needs_ros=_always)

    p = add_command(
        subparsers, 'replay', 'run the model over a data set into a new bag',
        'Run the twin offline (no DDS) over a data set: its inputs and every output of '
        'thermal_model, stamped as the node would, into a new bag.',
        'ds2 --out replay2 --params ballscrew_thermal/config/thermal_model.yaml')
    p.add_argument('dataset', metavar='DATASET', help='data-set directory (or a bag directory)')
    p.add_argument('--out', required=True, metavar='DIR', help='new bag: inputs and outputs')
    p.add_argument('--params', metavar='FILE', help='thermal_model params file')
    p.add_argument('--period-s', '--period', dest='period', type=positive_float,
                   default=1.0, metavar='S', help='stamp seconds between the offset, '
                   'compensation, predicted sensors and /diagnostics (default 1)')
    rate = p.add_mutually_exclusive_group()
    rate.add_argument('--profile-rate-hz', type=positive_float, metavar='HZ',
                      help='temperature and growth profiles per stamp second, at most one '
                      'per --period-s (default 0.1: one every 10 s; 16 bytes per cell each)')
    rate.add_argument('--profile-period', type=positive_float, metavar='S',
                      help='instead: stamp seconds between profiles (default 10)')
    p.add_argument('--observer', choices=OBSERVER_MODES,
                   help="the twin's observer (default: the params file's, else "
                   'state; state+fluxes also writes its flux estimates)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='storage format (default mcap)')
    p.set_defaults(func=cmd_replay)


def _always(_args: argparse.Namespace) -> bool:
    return True


# -- processes ------------------------------------------------------------------------


def sim_machine_file(sim_params: Sequence[str | Path]) -> str:
    """Return the machine file the simulator uses (the package's by default)."""
    name = ''
    for path in sim_params:
        name = str(read_params_file(path, 'duty_cycle_sim').get('machine_file', name))
    return name or DEFAULT_MACHINE_FILE


def record_depth(sim_params: Sequence[str | Path], time_scale: float) -> int:
    """Return a recorder queue depth holding RECORD_QUEUE_S of the simulator's JointState."""
    rate_hz = 10.0
    for path in sim_params:
        rate_hz = float(read_params_file(path, 'duty_cycle_sim').get('joint_rate_hz', rate_hz))
    return max(RECORD_DEPTH, math.ceil(RECORD_QUEUE_S * rate_hz * time_scale))


#: Machine files of the joints of ``bringup --axes`` without ``--machine``.
AXIS_MACHINES = {'x': '', 'y': 'example_y_axis.yaml'}


def axis_list(text: str) -> tuple[str, ...]:
    """Return the joints of ``--axes`` (argparse type): distinct names, comma separated."""
    joints = tuple(j.strip() for j in text.split(','))
    if not all(joints) or len(set(joints)) < len(joints):
        raise argparse.ArgumentTypeError(f'{text!r}: expected distinct joint names, e.g. x,y')
    bad = [j for j in joints if not j.replace('_', '').isalnum()]
    if bad:
        raise argparse.ArgumentTypeError(f'{bad[0]!r} is not a joint name (letters, digits, _)')
    return joints


def axis_machines(axes: Sequence[str], given: Sequence[str]) -> dict[str, str]:
    """Return the machine file of each joint: ``--machine JOINT=FILE``, else the defaults."""
    files: dict[str, str] = {}
    for item in given:
        joint, sep, path = item.partition('=')
        if not sep or joint not in axes:
            raise ParameterError(f'--machine {item!r}: expected JOINT=FILE with JOINT one of '
                                 f'--axes {",".join(axes)}')
        _check_files([path], 'machine file')
        files[joint] = str(Path(path).resolve())
    for joint in axes:
        if joint not in files:
            if joint not in AXIS_MACHINES:
                raise ParameterError(f'--axes: no machine file for joint {joint!r}: give '
                                     f'--machine {joint}=FILE')
            name = AXIS_MACHINES[joint]
            files[joint] = str(default_config(name)) if name else ''
    return files


def _yaml_list(items: Sequence[str]) -> str:
    """Return a ``-p`` value: a YAML list of quoted strings (a bare y would be a boolean)."""
    return '[' + ', '.join("'" + item.replace("'", "''") + "'" for item in items) + ']'


def _check_files(paths: Sequence[str | Path], what: str) -> None:
    for path in paths:
        if not Path(path).is_file():
            raise ParameterError(f'{path}: no such {what}')


def cmd_bringup(args: argparse.Namespace) -> int:
    """Start the nodes, supervise them, stop them all when one exits."""
    _check_files(args.params, 'params file')
    for remap in args.remap:
        if ':=' not in remap:
            raise ParameterError(f'--remap {remap!r}: expected FROM:=TO')
    if args.record and Path(args.record).exists():
        raise BagError(f'{args.record} exists already; a bag is never overwritten.')
    if args.dataset and not args.record:
        raise ParameterError('--dataset: needs --record DIR (the data set to write)')
    axes = tuple(args.axes)
    several = len(axes) > 1 or axes != ('x',)
    if several and args.dataset:
        raise ParameterError('--dataset: a data set describes one axis; record several '
                             'axes without --dataset')
    machines = axis_machines(axes, args.machine) if several else {}
    sim_clock = args.time_scale != 1.0
    subscribers = len(axes) + (1 if args.record else 0)
    twin = {'use_sim_time': str(sim_clock).lower(),
            # staleness is judged on the node clock (simulated): 1 s / 5 s of wall time
            'joint_stale_s': repr(max(1.0, float(args.time_scale))),
            'temperature_stale_s': repr(max(5.0, 5.0 * args.time_scale))}
    sim = {'condition': f"'{args.condition}'", 'time_scale': repr(float(args.time_scale)),
           'publish_clock': str(sim_clock).lower(), 'wait_for_subscribers': str(subscribers)}
    twin_params = [default_config('thermal_model.yaml'), *args.params]
    sim_params = [default_config('duty_cycle_sim.yaml'), *args.params]
    # (log name, node, params files, -p overrides, remaps)
    specs: list[tuple[str, str, list[Any], dict[str, str], list[str]]] = []
    offsets = [OFFSET_TOPIC]
    if not several:
        specs.append(('thermal_model', 'thermal_model', twin_params, twin, []))
    else:
        offsets = [f'/axis_{j}/thermal/offset' for j in axes]
        for joint in axes:
            specs.append((f'thermal_model_{joint}', 'thermal_model', twin_params, {
                **twin, 'joint_name': f"'{joint}'", 'joint_topic': '/joint_states',
                'machine_file': f"'{machines[joint]}'",
                'temperature_prefix': f'/axis_{joint}/temperature/',
                'output_prefix': f'/axis_{joint}/thermal/'}, [f'__ns:=/axis_{joint}']))
        sim.update({'joint_name': f"'{axes[0]}'", 'joint_topic': '/joint_states',
                    'machine_file': f"'{machines[axes[0]]}'",
                    'temperature_prefix': f'/axis_{axes[0]}/temperature/'})
        if len(axes) > 1:
            sim.update({
                'extra_joints': _yaml_list(axes[1:]),
                'extra_machine_files': _yaml_list([machines[j] for j in axes[1:]]),
                'extra_temperature_prefixes': _yaml_list(
                    [f'/axis_{j}/temperature/' for j in axes[1:]])})
    specs.append(('duty_cycle_sim', 'duty_cycle_sim', sim_params, sim, []))
    children: list[Child] = []
    stopping = threading.Event()

    def forward(signum: int, _frame: Any) -> None:
        print(f'bringup: {signal.Signals(signum).name}, stopping all nodes', file=sys.stderr)
        stopping.set()

    old = {sig: signal.signal(sig, forward) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.record:
            depth = record_depth(sim_params, args.time_scale)
            dataset = ['--dataset', '--description',
                       f'ballscrew-thermal bringup of condition {args.condition} at time scale '
                       f'{args.time_scale:g} ({time.strftime("%Y-%m-%d %H:%M:%S")})',
                       '--machine-file', sim_machine_file(sim_params)] if args.dataset else []
            rec = Child('recorder', [sys.executable, '-m', 'ballscrew_thermal.cli', 'record',
                                     '-o', args.record, '--storage', args.storage,
                                     '--queue-depth', str(depth), *dataset],
                        stop_timeout_s=RECORDER_STOP_TIMEOUT_S)
            children.append(rec)
            rec.ready.wait(20.0)
        for name, node, params, overrides, remaps in specs:
            if stopping.is_set():
                break
            if node == 'duty_cycle_sim' and args.record:
                # the recorder takes the twins' outputs from their first message on
                for topic in offsets:
                    children[0].wait_for_line(f'recording {topic} ', 20.0)
            child = Child(name, node_argv(NODE_MODULES[node], params, overrides,
                                          [*args.remap, *remaps]))
            children.append(child)
            child.ready.wait(20.0)
        return _supervise(children, stopping, args.grace)
    finally:
        for child in reversed(children):
            child.stop()
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _supervise(children: list[Child], stopping: threading.Event, grace_s: float) -> int:
    """Wait until a child exits or a signal comes; stop the others; return the exit code."""
    sim = next((c for c in children if c.name == 'duty_cycle_sim'), None)
    first: Child | None = None
    while not stopping.wait(0.1):
        first = next((c for c in children if c.proc.poll() is not None), None)
        if first is not None:
            break
    failed = []
    if first is not None:
        code = first.proc.returncode
        print(f'bringup: {first.name} exited with code {code}', file=sys.stderr)
        if code != 0:
            failed.append((first.name, code))
        elif first is sim:
            stopping.wait(grace_s)
    for child in children[::-1]:  # the recorder stops last
        if child.proc.poll() is None:
            code = child.stop()
            if code not in (0, -signal.SIGINT):
                failed.append((child.name, code))
    if failed:
        print('bringup: failed: ' + ', '.join(f'{n} (exit {c})' for n, c in failed),
              file=sys.stderr)
        return 1
    return 0


# -- record, recover, play ------------------------------------------------------------------


def cmd_record(args: argparse.Namespace) -> int:
    """Record until SIGINT/SIGTERM; the bag is complete up to the last split."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from ballscrew_thermal.io.bag import BagWriter
    from ballscrew_thermal.nodes.recorder import Recorder
    from ballscrew_thermal.nodes.runtime import init_ros, spin_node, StopSignals

    if args.dataset and Path(args.output).exists():
        raise BagError(f'{args.output} exists already; a data set is never overwritten.')
    bag = Path(args.output) / 'bag' if args.dataset else Path(args.output)
    writer = BagWriter(bag, storage=args.storage, split_s=args.split)
    try:
        writer.start()
        if args.dataset:
            from ballscrew_thermal.io.dataset import write_description

            write_description(args.output, args.description or (
                f'recorded by ballscrew-thermal record from {time.strftime("%Y-%m-%d %H:%M:%S")}'
                + (f': {", ".join(args.topics)}' if args.topics else ', every topic')),
                args.machine_file)
    except OSError as err:  # a read-only or full file system, no permission
        raise BagError(f'cannot create bag {bag}: {err}') from None
    node = None
    with StopSignals() as stop:
        init_ros()
        try:
            node = Recorder(writer, args.topics or None, depth=args.queue_depth)
            print(f'recording to {bag} ({args.storage}, splits of {args.split:g} s, '
                  f'{args.queue_depth} messages queued per topic)', flush=True)
            try:
                spin_node(node, stop)
            except ExternalShutdownException:
                pass
            node.drain()  # what arrived before the stop is recorded too
        finally:
            if node is not None:
                for key, value in node.custom_data().items():
                    writer.set_custom_data(key, value)
                node.destroy_node()
            rclpy.try_shutdown()
            writer.close()
    tallies = node.report()
    lost = sum(t.lost or 0 for t in tallies)
    recorded = sum(t.recorded for t in tallies)
    print(f'recorded {recorded} messages on {len(tallies)} topics to {bag}, '
          + (f'{lost} lost:' if lost else 'none lost'), flush=True)
    for t in tallies:
        if t.lost or t.lost is None:
            print(f'  {t.topic}: {t.recorded} recorded, '
                  + (f'{t.lost} lost' if t.lost is not None
                     else f'losses not counted ({t.publishers} publishers)'), flush=True)
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Rebuild a bag's metadata and salvage its last split."""
    from ballscrew_thermal.io.bag import BagReader, recover_bag

    path = recover_bag(args.bag)
    reader = BagReader(path)
    info = reader.metadata
    print(f'{path}: readable, {info["message_count"]} messages on {len(reader.topics)} topics')
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    """Publish a bag's messages with their original timing and QoS, scaled by --rate."""
    import rclpy

    from ballscrew_thermal.io.bag import BagReader, playback_qos
    from ballscrew_thermal.nodes import messages
    from ballscrew_thermal.nodes.recorder import rclpy_qos
    from ballscrew_thermal.nodes.runtime import init_ros, StopSignals, wait_for_acks

    reader = BagReader(args.bag)
    topics = dict(reader.topics) if not args.topics else {
        t: reader.topics[t] for t in args.topics if t in reader.topics}
    missing = sorted(set(args.topics or ()) - set(topics))
    if missing:
        raise BagError(f'{args.bag}: no topic {missing[0]} (topics: {", ".join(reader.topics)})')
    if args.clock:  # one /clock: the one made from the bag time
        topics.pop('/clock', None)
    offers = {t: playback_qos(t, reader.offered_qos(t)) for t in topics}
    classes = {}
    for topic, msgtype in topics.items():
        try:
            classes[topic] = messages.rclpy_type(msgtype)
        except (ImportError, AttributeError, ValueError) as err:
            raise BagError(f'{args.bag}: topic {topic}: message type {msgtype} is not '
                           f'available to rclpy ({err})') from None
    waited_for = args.wait_for_subscribers
    unknown = sorted(set(waited_for or ()) - set(topics) - ({'/clock'} if args.clock else set()))
    if unknown:
        raise BagError(f'--wait-for-subscribers: {args.bag} plays no topic {unknown[0]} '
                       f'(it plays: {", ".join(topics)})')
    with StopSignals() as stop:
        init_ros()
        context = rclpy.get_default_context()

        def ok() -> bool:
            return context.ok() and not stop()

        node = rclpy.create_node('player')
        count = [0]  # messages published, counted as they go (a signal may end a pass)
        try:
            pubs = {}
            for topic, cls in classes.items():
                try:
                    pubs[topic] = node.create_publisher(cls, topic, rclpy_qos(offers[topic]))
                except Exception as err:  # rclpy raises assorted errors on a QoS it refuses
                    raise BagError(f'{Path(args.bag) / "metadata.yaml"}: topic {topic}: '
                                   f'cannot offer its recorded QoS: {err}') from None
            clock_pub = node.create_publisher(
                messages.rclpy_type(messages.CLOCK), '/clock', 10) if args.clock else None
            every = {**pubs, **({'/clock': clock_pub} if clock_pub is not None else {})}
            if waited_for is not None:
                _wait_for_subscribers(every, waited_for, ok)
            print(f'playing {len(topics)} topics of {args.bag} at rate {args.rate:g}'
                  + (' in a loop' if args.loop else ''), flush=True)
            _sleep_while(ok, args.discovery_wait)  # subscribers discover the publishers
            kit = messages.rclpy_kit()
            while ok():
                passed = _play_once(reader, topics, pubs, clock_pub, kit, args.rate, count, ok)
                if not args.loop or not passed:  # an empty bag is not looped over
                    break
            wait_for_acks(every.values())
            print(f'played {count[0]} messages from {args.bag}'
                  + ('' if not stop() else ' (stopped)'), flush=True)
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    return 0


def _wait_for_subscribers(pubs: dict[str, Any], names: Sequence[str],
                          ok: Callable[[], bool]) -> None:
    """Wait until each topic of ``names`` has a subscriber (none named: any one topic)."""
    chosen = [pubs[n] for n in dict.fromkeys(names)] if names else list(pubs.values())
    need = all if names else any

    def met() -> bool:
        return need(p.get_subscription_count() > 0 for p in chosen)

    if met():
        return
    what = ', '.join(p.topic_name for p in chosen if p.get_subscription_count() == 0)
    print(f'waiting for a subscriber on {what}' if names or len(chosen) == 1
          else f'waiting for a subscriber on any of {what}', flush=True)
    while ok() and not met():
        time.sleep(0.01)


def _sleep_while(ok: Callable[[], bool], seconds: float, poll_s: float = 0.05) -> None:
    """Sleep ``seconds``, or less when ``ok()`` turns false (checked every ``poll_s``)."""
    end = time.monotonic() + seconds
    while ok() and time.monotonic() < end:
        time.sleep(min(poll_s, max(end - time.monotonic(), 0.0)))


def _play_once(reader: Any, topics: dict[str, str], pubs: dict[str, Any], clock_pub: Any,
               kit: Any, rate: float, tally: list[int], ok: Callable[[], bool]) -> int:
    """
    Publish the bag once, paced by its receive stamps over ``rate``.

    ``/clock`` (when ``clock_pub``) carries the bag time: the first and the
    last message's stamp exactly and, in between, 100 times per wall second
    the time interpolated between messages, never going back. Adds each
    message published to ``tally[0]`` as it goes and returns how many this
    pass published; returns early, between two messages, when ``ok()``
    turns false (a stop asked for).
    """
    from ballscrew_thermal.nodes import messages

    clock_period_s = 0.01  # wall seconds between /clock messages
    poll_s = 0.05          # longest sleep between two checks of ok()
    start_wall = time.monotonic()
    first_ns = None
    last_ns = None
    clock = {'ns': -1, 'next': 0.0}  # last /clock published, wall time of the next one
    before = tally[0]

    def publish_clock(stamp_ns: int, now: float) -> None:
        clock['next'] = now + clock_period_s
        if stamp_ns > clock['ns']:
            clock['ns'] = stamp_ns
            clock_pub.publish(messages.clock_ns(kit, stamp_ns))

    def wait_until(wall: float, stamp_ns: int) -> bool:
        while ok():
            now = time.monotonic()
            if clock_pub is not None and first_ns is not None and now >= clock['next']:
                bag_ns = first_ns + int((now - start_wall) * rate * 1e9)
                publish_clock(min(bag_ns, stamp_ns), now)
            remaining = wall - now
            if remaining <= 0.0:
                return True
            step = min(remaining, poll_s)
            if clock_pub is not None:
                step = min(step, max(clock['next'] - now, 0.001))
            time.sleep(step)
        return False

    for msg in reader.messages(topics, raw=True):
        if first_ns is None:
            first_ns = msg.stamp_ns
            start_wall = time.monotonic()
        if not wait_until(start_wall + (msg.stamp_ns - first_ns) * 1e-9 / rate, msg.stamp_ns):
            break
        if clock_pub is not None and (last_ns is None or time.monotonic() >= clock['next']):
            publish_clock(msg.stamp_ns, time.monotonic())
        pubs[msg.topic].publish(bytes(msg.data))
        tally[0] += 1
        last_ns = msg.stamp_ns
    else:
        if clock_pub is not None and last_ns is not None:
            publish_clock(last_ns, time.monotonic())
    return tally[0] - before


# -- replay ------------------------------------------------------------------------------


#: Stamp seconds between the profiles of ``replay`` by default.
REPLAY_PROFILE_PERIOD_S = 10.0


def replay_profile_period_s(args: argparse.Namespace) -> float:
    """
    Return the stamp seconds between the profiles of ``replay`` from its options.

    Raises
    ------
    ParameterError
        The rate asked for is above that of the other outputs, which the
        profiles go out with.

    """
    if args.profile_rate_hz is not None:
        period_s, asked = 1.0 / args.profile_rate_hz, f'--profile-rate-hz {args.profile_rate_hz:g}'
    elif args.profile_period is not None:
        period_s, asked = args.profile_period, f'--profile-period {args.profile_period:g}'
    else:
        return max(REPLAY_PROFILE_PERIOD_S, args.period)
    if period_s < args.period * (1.0 - 1e-9):
        raise ParameterError(
            f'{asked}: more profiles than outputs; profiles go out with the outputs, one '
            f'every --period-s {args.period:g} s at most (--profile-rate-hz '
            f'{1.0 / args.period:g} or lower)')
    return period_s


def cmd_replay(args: argparse.Namespace) -> int:
    """Run the twin offline over a data set; write inputs and outputs into a new bag."""
    from ballscrew_thermal.io.dataset import load_dataset
    from ballscrew_thermal.nodes.replay import replay_dataset
    from ballscrew_thermal.core.params import from_mapping
    from ballscrew_thermal.nodes.ros_interface import NodeParams
    from ballscrew_thermal.twin.params import TwinParams

    profile_period_s = replay_profile_period_s(args)
    values = read_params_file(args.params, 'thermal_model') if args.params else {}
    where = f'{args.params}: ' if args.params else 'defaults: '
    values.pop('use_sim_time', None)
    if args.observer is not None:
        values['observer'] = args.observer
    # the node's ROS side (input QoS, offset mode) has no meaning offline: checked, then dropped
    from_mapping(NodeParams, {f.name: values.pop(f.name) for f in dataclasses.fields(NodeParams)
                              if f.name in values}, where)
    params = TwinParams.from_values(values, where)
    if Path(args.out).exists():
        raise BagError(f'{args.out} exists already; a bag is never overwritten.')
    dataset = load_dataset(args.dataset, joint=params.joint_name, keep_messages=True)
    machine = None
    if not params.machine_file and dataset.machine_file:
        # beside the data set, else a shipped config file by its name
        candidate = Path(args.dataset) / dataset.machine_file
        shipped = shipped_config_dir() / Path(dataset.machine_file).name
        if not candidate.is_file() and not shipped.is_file():
            raise ParameterError(f'{dataset.machine_file}: no such machine file (looked in '
                                 f'{candidate.parent} and {shipped.parent})')
        machine = load_machine(candidate if candidate.is_file() else shipped)
    summary = replay_dataset(dataset, params, args.out, machine=machine,
                             period_s=args.period, profile_period_s=profile_period_s,
                             storage=args.storage)
    for topic, count in sorted(summary.items()):
        print(f'{topic}: {count}')
    print(f'wrote {args.out}')
    return 0
