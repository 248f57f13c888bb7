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

"""QoS of bags: the recorded profiles read from metadata.yaml and what ``play`` offers."""

from __future__ import annotations

import logging
from typing import Any, TYPE_CHECKING

from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos
import yaml

from ballscrew_thermal.core.errors import BagError

if TYPE_CHECKING:
    from collections.abc import Sequence

logger = logging.getLogger(__name__)


#: Queue depth of the publishers of ``play`` (DDS discovery does not report
#: history and depth, so a bag never holds them).
PLAY_DEPTH = 1000
#: The offer of ``play`` for a topic whose bag holds no usable QoS.
DEFAULT_PLAY_QOS = Qos(QosHistory.KEEP_LAST, PLAY_DEPTH, QosReliability.RELIABLE,
                       QosDurability.VOLATILE, QosTime(0, 0), QosTime(0, 0),
                       QosLiveliness.SYSTEM_DEFAULT, QosTime(0, 0), False)

#: Durations that mean infinite: RMW_DURATION_INFINITE and the values of Foxy RMWs.
_FOXY_INFINITE = ((9223372036, 854775807), (0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF))
_INFINITE_NS = 2**63 - 1


def parse_offered_qos(value: Any, where: str) -> tuple[Qos, ...]:
    """
    Parse an ``offered_qos_profiles`` entry of metadata.yaml (rosbags' ``parse_qos``).

    Takes what rosbag2 writes: a YAML list of profiles (version 9, Jazzy:
    policies as strings such as ``transient_local``) or a YAML string holding
    such a list (version 8 and older, policies as integers). A policy value
    rosbags does not know becomes ``UNKNOWN`` (:func:`playback_qos` then
    plays the default and says so).

    Parameters
    ----------
    value
        The entry as loaded from YAML (``None``, ``''``, a string or a list).
    where
        What the error messages name, e.g. ``'<bag>/metadata.yaml: topic /x'``.

    Returns
    -------
    tuple of Qos
        The profiles, in the order of the file.

    Raises
    ------
    BagError
        The entry is not valid YAML, not a list of profile mappings, or a
        profile misses a key or has a malformed value.

    """
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as err:
            msg = f'{where}: offered_qos_profiles is not valid YAML: {err}'
            raise BagError(msg) from None
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        msg = (f'{where}: offered_qos_profiles must be a list of QoS profile mappings, '
               f'got {value!r}.')
        raise BagError(msg)
    try:
        return tuple(parse_qos(value))
    except (ReaderError, KeyError, TypeError, AttributeError, ValueError) as err:
        msg = f'{where}: offered_qos_profiles is malformed ({type(err).__name__}: {err}).'
        raise BagError(msg) from None


def qos_time_ns(value: QosTime) -> int:
    """
    Return a QoS duration in nanoseconds, ``2**63 - 1`` meaning infinite.

    Parameters
    ----------
    value
        ``QosTime(sec, nsec)``; Foxy's "infinite" values count as infinite,
        as rosbag2 reads them.

    Returns
    -------
    int
        Nanoseconds, at most ``2**63 - 1`` (``RMW_DURATION_INFINITE``).

    """
    if (value.sec, value.nsec) in _FOXY_INFINITE:
        return _INFINITE_NS
    return min(value.sec * 10**9 + value.nsec, _INFINITE_NS)


def playback_qos(topic: str, profiles: Sequence[Qos], depth: int = PLAY_DEPTH) -> Qos:
    """
    Return the QoS ``play`` offers for a topic, from the profiles the bag recorded.

    Follows rosbag2's rule: when every recorded publisher offered the same
    reliability, durability, deadline, liveliness and lease duration, that
    profile is offered again (so a ``transient_local`` topic stays latched);
    with no profile, or mixed ones (logged as a warning), the default is
    reliable, volatile. History and depth are never recorded by DDS
    discovery: the offer is always ``keep_last`` ``depth``. A policy
    recorded as ``unknown`` falls back to the default, with a warning.

    Parameters
    ----------
    topic
        The topic (for the warnings).
    profiles
        Its recorded profiles (:meth:`BagReader.offered_qos`).
    depth
        Queue depth of the publisher.

    Returns
    -------
    Qos
        The profile to offer (rosbags ``Qos``).

    """
    default = DEFAULT_PLAY_QOS._replace(depth=depth)
    if not profiles:
        return default

    def key(q: Qos) -> tuple[Any, ...]:
        return (q.reliability, q.durability, qos_time_ns(q.deadline), q.liveliness,
                qos_time_ns(q.liveliness_lease_duration))

    if any(key(q) != key(profiles[0]) for q in profiles[1:]):
        logger.warning('not all recorded publishers of %s offered the same QoS; playing it '
                       'reliable, volatile', topic)
        return default
    offer = profiles[0]._replace(history=QosHistory.KEEP_LAST, depth=depth)
    for field, unknown in (('reliability', QosReliability.UNKNOWN),
                           ('durability', QosDurability.UNKNOWN),
                           ('liveliness', QosLiveliness.UNKNOWN)):
        if getattr(offer, field) == unknown:
            logger.warning('%s: recorded %s is unknown; playing it %s', topic, field,
                           getattr(default, field).name.lower())
            offer = offer._replace(**{field: getattr(default, field)})
    return offer
