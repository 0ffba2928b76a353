# Copyright 2026 The NV Thermometry Suite Authors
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
The topics of a namespace, as the recorder and the live view find and subscribe to them.

Both nodes (:mod:`nv_recording.recorder`, :mod:`nv_recording.live`) look at the ROS graph
every ``discovery_period_s`` (:class:`TopicWatch`): every topic under the namespace and
``/diagnostics`` (:data:`EXTRA_TOPICS`) that has a publisher, one type and is not yet taken
is handed over once; a topic of several types is skipped with one warning. Each is described
by :func:`describe_topic` (its Python class, its ``ros2msg`` schema text with every
dependency, :func:`nv_recording.bag.message_definition`, and its RIHS01 hash) and subscribed
raw with :func:`subscription_qos`: reliable if every publisher is, transient-local if every
publisher is (rosbag2's rule), keep last :data:`SUBSCRIPTION_DEPTH`.
"""

import importlib
from typing import Any, Callable, List, NamedTuple, Set, Tuple

from nv_recording import bag
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Depth of every subscription (keep last).
SUBSCRIPTION_DEPTH = 1000
#: Topics taken whatever the namespace.
EXTRA_TOPICS = ('/diagnostics',)


def in_namespace(topic: str, namespace: str) -> bool:
    """Return whether ``topic`` is under ``namespace`` (no trailing slash) or an extra topic."""
    return topic in EXTRA_TOPICS or topic.startswith(namespace + '/')


def subscription_qos(offered: List[QoSProfile], depth: int = SUBSCRIPTION_DEPTH) -> QoSProfile:
    """Return a QoS that connects to every publisher of ``offered`` (rosbag2's rule)."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE
                                     for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                    for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def message_class(type_name: str) -> Any:
    """Return the Python class of ``pkg/msg/Type``."""
    package, name = bag.split_type_name(type_name)
    return getattr(importlib.import_module(f'{package}.msg'), name)


class TopicType(NamedTuple):
    """What a subscriber needs of a topic's type: class, ``ros2msg`` schema, RIHS01 hash."""

    msg_type: Any
    definition: str
    type_hash: str


#: What :func:`describe_topic` raises for a type it cannot describe.
DESCRIBE_ERRORS = (ImportError, AttributeError, bag.BagError)


def describe_topic(type_name: str, publishers: List[Any]) -> TopicType:
    """
    Return the class, schema text and hash of ``type_name``; raise one of DESCRIBE_ERRORS.

    The hash is the type's ``.json``'s, else the one a publisher announces, else ''.
    """
    msg_type = message_class(type_name)
    definition = bag.message_definition(type_name)
    type_hash = bag.type_description_hash(type_name) or hash_text(publishers)
    return TopicType(msg_type, definition, type_hash)


def hash_text(publishers: List[Any]) -> str:
    """Return the first ``RIHS...`` type hash the publishers announce, '' if none."""
    for publisher in publishers:
        text = str(getattr(publisher, 'topic_type_hash', '') or '')
        if text.startswith('RIHS'):
            return text
    return ''


def info_time(info: Any, key: str) -> int:
    """Return a timestamp of a message info (a dict of a raw take, or rclpy's) [ns], 0 if none."""
    if isinstance(info, dict):
        return int(info.get(key) or 0)
    return int(getattr(info, key, 0) or 0)


class TopicWatch:
    """
    The topics of ``namespace`` not yet taken, from the graph of a node.

    ``verb`` words the one warning about a topic skipped (``'recording'``: "not recording
    /nv/x: several types [...]"); ``warn(text)`` logs it.
    """

    def __init__(self, namespace: str, verb: str, warn: Callable[[str], None]) -> None:
        self.namespace = namespace.rstrip('/')
        self.taken: Set[str] = set()
        self._verb = verb
        self._warn = warn
        self._skipped: Set[str] = set()

    def skip(self, topic: str, text: str) -> None:
        """Warn once about ``topic`` (``text``), which is not taken."""
        if topic not in self._skipped:
            self._skipped.add(topic)
            self._warn(text)

    def new_topics(self, node: Any) -> List[Tuple[str, str, List[Any]]]:
        """
        Return ``(topic, type name, publishers info)`` of each topic to take now.

        A topic is returned while it is not in :attr:`taken` (the caller adds it once
        subscribed): under the namespace or in :data:`EXTRA_TOPICS`, of one type, with at
        least one publisher.
        """
        found = []
        for topic, types in node.get_topic_names_and_types():
            if topic in self.taken or not in_namespace(topic, self.namespace):
                continue
            if len(types) != 1:
                self.skip(topic, f'not {self._verb} {topic}: several types {types}')
                continue
            publishers = node.get_publishers_info_by_topic(topic)
            if publishers:
                found.append((topic, types[0], publishers))
        return found


__all__: List[str] = [
    'DESCRIBE_ERRORS', 'describe_topic', 'EXTRA_TOPICS', 'hash_text', 'in_namespace',
    'info_time', 'message_class', 'SUBSCRIPTION_DEPTH',
    'subscription_qos', 'TopicType', 'TopicWatch']
