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
Tests of ``ballscrew-thermal play`` and of the QoS that ``record`` stores for it.

``play`` runs as a subprocess (``python -m ballscrew_thermal.cli play``) on a
small bag written with :class:`~ballscrew_thermal.io.bag.BagWriter`; a
:class:`Listener` with an rclpy context of its own, spun in a thread,
timestamps what arrives. Each test run has its own ROS_DOMAIN_ID
(conftest.py). Tolerances are wide enough for a loaded 2-core machine and
still tell the measured behaviour from the broken one (``--rate`` ignored,
``/clock`` only at messages, a traceback on SIGINT, a volatile re-offer of a
latched topic). Pacing is judged on the publisher's own send times (the
DDS source timestamp): play never sends early, whatever the load; a late
send only delays, so the upper bounds sit halfway to the broken behaviour.
"""

from __future__ import annotations

from pathlib import Path
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
import yaml

from ballscrew_thermal.cli import main as cli_main
from ballscrew_thermal.io.bag import BagReader, BagWriter, jazzy_typestore, read_bag
from ballscrew_thermal.nodes.process import child_env

TS = jazzy_typestore()
FLOAT64 = 'std_msgs/msg/Float64'
DATA = '/play/data'
LATCHED = '/play/latched'
T0_NS = 1_700_000_000 * 10**9
INFINITE = QosTime(9223372036, 854775807)
#: What the recorder stores for a latched rclpy publisher (DDS gives no history or depth).
LATCHED_QOS = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                  INFINITE, INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)
LATCHED_VALUE = 42.0


def float64(value: float) -> Any:
    """Return a rosbags Float64."""
    return TS.types[FLOAT64](data=value)


def write_bag(path: Path, count: int, period_s: float, *, latched_qos: Any = None) -> list[int]:
    """
    Write ``count`` Float64 messages (data = 0, 1, ...) ``period_s`` apart on DATA.

    With ``latched_qos`` (a list of rosbags Qos, possibly empty) the bag
    starts with one LATCHED message offered with that QoS. Returns the stamps
    of all messages [ns].
    """
    stamps = []
    with BagWriter(path) as writer:
        writer.add_topic(DATA, FLOAT64)
        if latched_qos is not None:
            writer.add_topic(LATCHED, FLOAT64, offered_qos=latched_qos)
            writer.write(LATCHED, T0_NS, float64(LATCHED_VALUE))
            stamps.append(T0_NS)
        for k in range(count):
            stamp = T0_NS + round(k * period_s * 1e9)
            writer.write(DATA, stamp, float64(float(k)))
            stamps.append(stamp)
    return stamps


class Listener:
    """Subscriptions in a context of their own, spun in a thread, with arrival times."""

    def __init__(self, name: str = 'play_listener') -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.RLock()  # callbacks run under it
        self.got: dict[str, list[tuple[float, Any]]] = {}
        self.sent: dict[str, list[int]] = {}  # source timestamps [ns]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def subscribe(self, topic: str, cls: Any, qos: Any = 1000, key: str = '') -> None:
        """Collect ``(monotonic arrival, message)`` of a topic under ``key`` (the topic)."""
        key = key or topic
        self.got.setdefault(key, [])
        self.sent.setdefault(key, [])

        def callback(msg: Any, info: dict[str, Any]) -> None:
            with self.lock:
                self.got[key].append((time.monotonic(), msg))
                self.sent[key].append(info['source_timestamp'])

        with self.lock:
            self.node.create_subscription(cls, topic, callback, qos)

    def received(self, key: str) -> list[tuple[float, Any]]:
        """Return what arrived so far under ``key``."""
        with self.lock:
            return list(self.got[key])

    def wait(self, until: Any, timeout_s: float) -> bool:
        """Wait until ``until()`` holds; return whether it did."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if until():
                return True
            time.sleep(0.01)
        return bool(until())

    def _spin(self) -> None:
        while not self._stop.is_set():
            with self.lock:
                self.executor.spin_once(timeout_sec=0.0)
            time.sleep(0.001)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self._stop.set()
        self._thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def listener():
    lis = Listener()
    yield lis
    lis.close()


def start_play(bag: Path, *args: str) -> subprocess.Popen:
    """
    Start ``ballscrew-thermal play --wait-for-subscribers`` in a subprocess.

    Discovery between two processes usually takes 0.1 s but now and then a
    DDS announcement period (3 s): the subscribers of the test must exist
    before, and play waits for them, so that no message is lost to it.
    """
    return subprocess.Popen(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'play', str(bag),
         '--wait-for-subscribers', '--discovery-wait', '0.3', *args],
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout_s: float = 20.0) -> tuple[int, str, str]:
    """Wait for play to end by itself; return exit code, stdout, stderr."""
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f'play did not end within {timeout_s} s: {out} {err}')
    return proc.returncode, out, err


def played(out: str) -> int:
    """Return N of play's ``played N messages`` line."""
    match = re.search(r'played (\d+) messages', out)
    assert match, out
    return int(match.group(1))


def test_rate_scales_the_timing(tmp_path, listener):
    """Messages 0.1 s apart in the bag arrive 0.05 s apart at --rate 2, 1.0 s in all."""
    bag = tmp_path / 'bag'
    write_bag(bag, 21, 0.1)
    listener.subscribe(DATA, Float64)
    code, out, err = finish(start_play(bag, '--rate', '2'))
    assert code == 0, err
    assert played(out) == 21
    assert listener.wait(lambda: len(listener.received(DATA)) >= 21, 5.0)
    got = listener.received(DATA)
    assert [m.data for _, m in got] == [float(k) for k in range(21)]
    sent = [(ns - listener.sent[DATA][0]) * 1e-9 for ns in listener.sent[DATA]]
    gaps = [b - a for a, b in zip(sent, sent[1:])]
    print(f'median gap {statistics.median(gaps) * 1e3:.1f} ms (expected 50), total '
          f'{sent[-1]:.3f} s (expected 1.000)')
    assert all(t >= 0.05 * k - 0.002 for k, t in enumerate(sent)), 'sent early'
    assert sent[-1] < 1.5  # --rate ignored: 2.0 s


def test_clock_carries_the_bag_time(tmp_path, listener):
    """--clock: /clock rises from the first to the last stamp, between messages too."""
    bag = tmp_path / 'bag'
    stamps = write_bag(bag, 11, 0.1)
    listener.subscribe('/clock', Clock, 100)
    listener.subscribe(DATA, Float64)
    code, out, err = finish(start_play(bag, '--clock'))  # after the acknowledgements
    assert code == 0, err
    assert len(listener.received(DATA)) == 11
    clocks = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in listener.received('/clock')]
    print(f'{len(clocks)} /clock messages, first {(clocks[0] - stamps[0]) * 1e-6:+.3f} ms, '
          f'last {(clocks[-1] - stamps[-1]) * 1e-6:+.3f} ms from the bag stamps')
    assert all(b > a for a, b in zip(clocks, clocks[1:])), 'the clock went back or stood'
    assert abs(clocks[0] - stamps[0]) <= 10**7
    assert abs(clocks[-1] - stamps[-1]) <= 10**7
    # 1 s of bag at 100 Hz: between the message stamps too, never more than one per 10 ms
    between = [c for c in clocks if c not in stamps]
    sent = listener.sent['/clock']
    assert len(between) >= 20
    assert len(clocks) <= (sent[-1] - sent[0]) / 10**7 + 12


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_loop_plays_again_until_stopped(tmp_path, listener, sig):
    """--loop replays the bag; a signal ends it cleanly (exit 0, count printed)."""
    bag = tmp_path / 'bag'
    write_bag(bag, 5, 0.1)  # 0.4 s of bag, 0.1 s per pass at --rate 4
    listener.subscribe(DATA, Float64)
    proc = start_play(bag, '--loop', '--rate', '4')
    try:
        assert listener.wait(lambda: len(listener.received(DATA)) >= 3 * 5, 15.0), \
            'play --loop did not play the bag three times'
    finally:
        proc.send_signal(sig)
    code, out, err = finish(proc, 10.0)
    assert code == 0, err
    assert err == ''
    assert '(stopped)' in out
    count = played(out)  # exact: a signal ends play between two messages
    assert listener.wait(lambda: len(listener.received(DATA)) >= count, 5.0)
    got = [m.data for _, m in listener.received(DATA)]
    print(f'received {len(got)}, play reports {count}')
    assert count >= 15
    assert got == ([0.0, 1.0, 2.0, 3.0, 4.0] * (count // 5 + 1))[:count]


@pytest.mark.parametrize('recorded', [True, False], ids=['latched_qos', 'no_qos'])
def test_latched_topic_reaches_a_late_subscriber(tmp_path, listener, recorded):
    """A topic recorded transient_local is re-offered so: a late subscriber gets it."""
    bag = tmp_path / 'bag'
    write_bag(bag, 31, 0.1, latched_qos=[LATCHED_QOS] if recorded else [])
    listener.subscribe(DATA, Float64)
    listener.subscribe(LATCHED, Float64, key='early')  # volatile: matches either offer
    proc = start_play(bag)
    try:
        # the latched message went out at the start: join 1 s of bag later
        assert listener.wait(lambda: len(listener.received(DATA)) >= 10, 15.0)
        listener.subscribe(LATCHED, Float64, QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    finally:
        code, out, err = finish(proc)  # play ends once its subscribers acknowledged
    late = [m.data for _, m in listener.received(LATCHED)]
    assert code == 0, err
    print(f'late transient_local subscriber got {late}')
    assert [m.data for _, m in listener.received('early')] == [LATCHED_VALUE]
    assert late == ([LATCHED_VALUE] if recorded else [])


def test_record_stores_the_publishers_qos(tmp_path):
    """
    A latched message published before ``record`` started is recorded, with its QoS.

    The QoS recorded is LATCHED_QOS, which the test above plays.
    """
    bag = tmp_path / 'rec'
    src = Listener('play_source')  # the publishers, in a context of their own
    try:
        latched = src.node.create_publisher(
            Float64, LATCHED, QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        data = src.node.create_publisher(Float64, DATA, 100)
        latched.publish(Float64(data=LATCHED_VALUE))
        rec = subprocess.Popen(
            [sys.executable, '-m', 'ballscrew_thermal.cli', 'record', '-o', str(bag),
             '--split', '0.5', LATCHED, DATA],
            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            assert src.wait(lambda: latched.get_subscription_count() > 0
                            and data.get_subscription_count() > 0, 20.0)
            for k in range(15):
                data.publish(Float64(data=float(k)))
            # in the recorder's queue once acknowledged; record takes its queue before it stops
            assert data.wait_for_all_acked(Duration(seconds=20))
        finally:
            rec.send_signal(signal.SIGINT)
            out, _ = rec.communicate(timeout=20.0)
        assert rec.returncode == 0, out
    finally:
        src.close()
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert topics[LATCHED]['message_count'] == 1
    assert topics[DATA]['message_count'] == 15
    (offered,) = topics[LATCHED]['topic_metadata']['offered_qos_profiles']
    print(f'recorded QoS of {LATCHED}: {offered}')
    assert offered == {
        'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
        'durability': 'transient_local',
        'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807},
        'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}
    (offered_data,) = topics[DATA]['topic_metadata']['offered_qos_profiles']
    assert offered_data['durability'] == 'volatile'
    assert BagReader(bag).offered_qos(LATCHED) == (LATCHED_QOS,)
    assert [m.data.data for m in read_bag(bag, topics=[LATCHED])] == [LATCHED_VALUE]
    assert [m.data.data for m in read_bag(bag, topics=[DATA])] == [float(k) for k in range(15)]


def test_unknown_qos_policy_is_played_with_the_default(tmp_path, capsys, caplog):
    """A policy value nobody knows: the topic is played with the default, and it says so."""
    bag = tmp_path / 'bag'
    write_bag(bag, 3, 0.1, latched_qos=[LATCHED_QOS])
    meta = bag / 'metadata.yaml'
    meta.write_text(meta.read_text().replace('transient_local', 'sometimes'))
    assert cli_main(['play', str(bag), '--topics', LATCHED, '--discovery-wait', '0.1']) == 0
    assert 'played 1 messages' in capsys.readouterr().out
    assert f'{LATCHED}: recorded durability is unknown; playing it volatile' in caplog.text


@pytest.mark.parametrize('edit, expected', [
    (('liveliness: automatic', 'liveliness: manual_by_node'),
     ['cannot offer its recorded QoS', 'manual_by_node is not supported by rclpy']),
    (('deadline:', 'dead_line:'), ['offered_qos_profiles is malformed', 'deadline']),
], ids=['unsupported_policy', 'malformed'])
def test_bad_qos_in_metadata_is_a_clear_error(tmp_path, capsys, edit, expected):
    """An unsupported or malformed QoS in metadata.yaml names the file and the topic."""
    bag = tmp_path / 'bag'
    write_bag(bag, 3, 0.1, latched_qos=[LATCHED_QOS])
    meta = bag / 'metadata.yaml'
    text = meta.read_text()
    assert edit[0] in text
    meta.write_text(text.replace(edit[0], edit[1]))
    assert cli_main(['play', str(bag), '--topics', LATCHED]) == 1
    err = capsys.readouterr().err
    print(err)
    assert 'ERROR' in err and str(meta) in err and f'topic {LATCHED}' in err
    assert all(part in err for part in expected)
    assert 'Traceback' not in err


def test_wait_for_the_named_subscribers_each_listed_once(tmp_path, listener):
    """--wait-for-subscribers TOPIC...: play waits for those, names each once, then plays."""
    bag = tmp_path / 'bag'
    write_bag(bag, 5, 0.1, latched_qos=[])
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ballscrew_thermal.cli', 'play', str(bag), '--clock',
         '--wait-for-subscribers', DATA, '/clock', DATA, '--discovery-wait', '0.3'],
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    first = proc.stdout.readline().strip()
    assert first == f'waiting for a subscriber on {DATA}, /clock'
    listener.subscribe(DATA, Float64)
    listener.subscribe('/clock', Clock, 100)
    code, out, err = finish(proc)
    assert code == 0, err
    assert played(out) == 6  # LATCHED too: only DATA and /clock were waited for
    assert [m.data for _, m in listener.received(DATA)] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_wait_for_a_topic_not_played_is_a_clear_error(tmp_path, capsys):
    bag = tmp_path / 'bag'
    write_bag(bag, 2, 0.1)
    assert cli_main(['play', str(bag), '--wait-for-subscribers', '/nope']) == 1
    err = capsys.readouterr().err
    assert f'ERROR: --wait-for-subscribers: {bag} plays no topic /nope (it plays: {DATA})' \
        in err
