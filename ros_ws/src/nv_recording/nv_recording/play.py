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
The ``play`` executable: republish a recording on its topics, at the recorded pace or faster.

``ros2 run nv_recording nv-bag-play --ros-args -p bag:=<dir>`` reads a bag in the rosbag2 layout (a
directory with ``metadata.yaml`` and its ``.mcap`` files, or one bare ``.mcap`` file) with the
``mcap`` reader and publishes every message on its recorded topic, as the recorded CDR bytes
(``Publisher.publish`` of the serialized data: nothing is decoded or encoded again), so that a
live estimator, or Foxglove through ``foxglove_bridge``, can be fed from a file.

Pace. Message i is published at wall time ``t0 + (log_time_i - log_time_first) / rate``
(``log_time``: when the recorder received it), on absolute deadlines so that delays do not
accumulate; ``rate`` 0 publishes as fast as possible. ``start_offset_s`` skips the first
seconds of the recording (log time); the last message before the offset of each latched
topic (transient-local, e.g. ``/nv/program``) is published first, so that a late start still
sees the running program. ``loop`` plays the recording again and again (a live estimator then
rejects the repeated ``batch_seq`` of the same backend instance: restart it, or use it for
display only). ``topics`` (a comma- or space-separated list; empty: all) selects topics.

QoS. Each topic is offered with the profile its publishers offered when it was recorded (the
channel's ``offered_qos_profiles``, YAML, or the topic's entry in ``metadata.yaml``; rosbag2
version 9 writes the policies as names, older bags as integers, both are read): reliability,
durability (``/nv/program`` is latched: transient-local, keep last 1) and history depth. If
the recorded publishers disagree, as rosbag2's player does: reliable only if all were,
transient-local only if all were; with no recorded profile, the ROS default (reliable,
volatile, keep last 10).

Start and end. The publishers are created first; ``wait_for_subscribers`` > 0 then waits until
every played topic has at least that many matched subscriptions (a reliable, volatile
publisher drops what it publishes before its subscribers are matched), and ``delay_s`` waits a
further fixed time. At the end of the recording the player waits up to ``ack_timeout_s`` until
its reliable subscribers acknowledged every message, logs a summary and exits with code 0
(SIGINT or SIGTERM stop it earlier, also with 0; an unreadable bag or a bad parameter: 2).
"""

import importlib
import math
from pathlib import Path
import sys
import threading
import time
from typing import Any, Dict, Iterable, Iterator, List, NamedTuple, Optional, Sequence, Tuple

from mcap.reader import make_reader
from nv_bridge.node_runtime import declare_parameters, InvalidParameterError, ParameterSpec, \
    run_node, SPIN_PERIOD_S
from nv_recording import bag as bag_module
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
import yaml

#: Name of the executable (console script).
PROGRAM = 'nv-bag-play'
#: What the executable does (its ``--help``).
DESCRIPTION = ('Republish a recording (rosbag2 layout, MCAP) on its topics at the recorded '
               'pace x rate, as the recorded serialized bytes.')
#: Nanoseconds per second.
NS_PER_S = 1_000_000_000
#: Waits shorter than this [s] are slept rather than spent spinning the executor.
SLEEP_BELOW_S = 0.002

PARAMETERS = {
    'bag': ParameterSpec('', 'The recording: a bag directory (metadata.yaml + .mcap files) or '
                         'one .mcap file.', read_only=True),
    'rate': ParameterSpec(1.0, 'Speed factor on the recorded pace (log-time deltas / rate); '
                          '0: as fast as possible.', (0.0, 1e6), read_only=True),
    'topics': ParameterSpec('', 'Topics to play, separated by commas or spaces (empty: all '
                            'topics of the recording).', read_only=True),
    'loop': ParameterSpec(False, 'Play the recording again from its start when it ends.',
                          read_only=True),
    'start_offset_s': ParameterSpec(0.0, 'Skip the first seconds of the recording (log '
                                    'time); latched topics get their last earlier message.',
                                    (0.0, 1e9), read_only=True),
    'wait_for_subscribers': ParameterSpec(0, 'Before playing, wait until every played topic '
                                          'has at least this many matched subscriptions.',
                                          (0, 1000), read_only=True),
    'delay_s': ParameterSpec(0.0, 'Wall time to wait after the publishers were created (and '
                             'the subscribers matched) before the first message [s].',
                             (0.0, 3600.0), read_only=True),
    'ack_timeout_s': ParameterSpec(5.0, 'At the end, wait at most this long for reliable '
                                   'subscribers to acknowledge every message [s].',
                                   (0.0, 3600.0), read_only=True),
}


class PlayError(Exception):
    """The recording cannot be played (missing, unreadable, a type that is not installed)."""


class Topic(NamedTuple):
    """A recorded topic: its name, type (``pkg/msg/Type``) and offered QoS profiles."""

    name: str
    type_name: str
    offered: Tuple[Dict[str, Any], ...]


# ------------------------------------------------------------------------------ the recording

def get_message(type_name: str) -> Any:
    """
    Return the message class of ``pkg/msg/Type`` (as rosidl_runtime_py's get_message does).

    Raises ``ValueError`` for a name that is not of that form, ``ImportError`` /
    ``AttributeError`` for a type that is not installed.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'expected a message type pkg/msg/Type, got {type_name!r}')
    return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])


def mcap_files(bag: str) -> List[Path]:
    """
    Return the ``.mcap`` files of a recording, in the order to play them.

    ``bag`` is a bag directory (:func:`nv_recording.bag.mcap_paths`: its ``metadata.yaml``'s
    ``relative_file_paths``, or without one its ``.mcap`` files in split order) or one
    ``.mcap`` file.
    """
    path = Path(bag).expanduser()
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise PlayError(f'bag {bag!r}: no such file or directory')
    try:
        files = bag_module.mcap_paths(path)
    except bag_module.BagError as error:
        raise PlayError(str(error)) from None
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise PlayError(f'bag {bag!r}: missing file(s) {missing}')
    return files


def parse_offered_qos(text: Any) -> Tuple[Dict[str, Any], ...]:
    """Return the profiles of an ``offered_qos_profiles`` (YAML text or a parsed list)."""
    try:
        profiles = bag_module.load_qos_profiles(text)
    except (yaml.YAMLError, TypeError, ValueError):
        return ()
    return tuple(profiles)


_POLICIES = {
    'history': (HistoryPolicy, {'system_default': 0, 'keep_last': 1, 'keep_all': 2}),
    'reliability': (ReliabilityPolicy,
                    {'system_default': 0, 'reliable': 1, 'best_effort': 2,
                     'best_available': 4}),
    'durability': (DurabilityPolicy,
                   {'system_default': 0, 'transient_local': 1, 'volatile': 2,
                    'best_available': 4}),
}


def _policy(profile: Dict[str, Any], key: str) -> Optional[int]:
    # rosbag2 version 9 writes names ('reliable'), older versions the integers of rmw.
    value = profile.get(key)
    names = _POLICIES[key][1]
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, str):
        return names.get(value.strip().lower())
    return None


def playback_qos(offered: Sequence[Dict[str, Any]]) -> QoSProfile:
    """
    Return the profile to offer for a topic recorded with the ``offered`` profiles.

    Reliable if every recorded publisher was reliable, transient-local if every one was,
    keep last the largest recorded depth (keep all if a publisher kept all); no profile: the
    ROS default (reliable, volatile, keep last 10).
    """
    if not offered:
        return QoSProfile(depth=10)
    reliable = all(_policy(p, 'reliability') == ReliabilityPolicy.RELIABLE for p in offered)
    latched = all(_policy(p, 'durability') == DurabilityPolicy.TRANSIENT_LOCAL
                  for p in offered)
    keep_all = any(_policy(p, 'history') == HistoryPolicy.KEEP_ALL for p in offered)
    depths = [int(p['depth']) for p in offered
              if isinstance(p.get('depth'), int) and not isinstance(p.get('depth'), bool)
              and p['depth'] > 0]
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=max(depths) if depths else 10,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def _metadata_topics(files: Sequence[Path]) -> Dict[str, Tuple[Dict[str, Any], ...]]:
    # The offered profiles of metadata.yaml, for channels without them.
    try:
        metadata = bag_module.read_metadata(files[0].parent)
    except bag_module.BagError:
        return {}
    out = {}
    for entry in metadata.get('topics_with_message_count', []) or []:
        meta = (entry or {}).get('topic_metadata', {}) or {}
        if meta.get('name'):
            out[meta['name']] = parse_offered_qos(meta.get('offered_qos_profiles', ''))
    return out


def recorded_topics(files: Sequence[Path]) -> Dict[str, Topic]:
    """Return the topics of the recording (from each file's summary, or by reading it)."""
    from_metadata = _metadata_topics(files)
    topics: Dict[str, Topic] = {}
    for path in files:
        with open(path, 'rb') as stream:
            reader = make_reader(stream)
            try:
                summary = reader.get_summary()
            except Exception:                          # noqa: B902 (a truncated file)
                summary = None
            if summary is not None and summary.channels:
                pairs = [(summary.schemas.get(c.schema_id), c)
                         for c in summary.channels.values()]
            else:
                pairs = _scan_channels(path)
        for schema, channel in pairs:
            if channel.topic in topics or schema is None:
                continue
            offered = parse_offered_qos(channel.metadata.get('offered_qos_profiles', ''))
            topics[channel.topic] = Topic(channel.topic, schema.name,
                                          offered or from_metadata.get(channel.topic, ()))
    return topics


def _scan_channels(path: Path) -> List[Tuple[Any, Any]]:
    # A file without a summary (an unfinished recording): read it through once.
    seen = {}
    with open(path, 'rb') as stream:
        for schema, channel, _ in make_reader(stream).iter_messages(log_time_order=False):
            seen.setdefault(channel.id, (schema, channel))
    return list(seen.values())


def iter_recording(files: Sequence[Path], topics: Iterable[str]
                   ) -> Iterator[Tuple[str, int, bytes]]:
    """Yield ``(topic, log_time_ns, cdr_bytes)`` of the chosen topics, in log-time order."""
    wanted = list(topics)
    for path in files:
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(
                    topics=wanted, log_time_order=True):
                yield channel.topic, message.log_time, bytes(message.data)


def parse_topics(text: str) -> List[str]:
    """Return the topic names of the ``topics`` parameter (commas or spaces between)."""
    return [t for t in text.replace(',', ' ').split() if t]


# ------------------------------------------------------------------------------ the node
class PlayNode(Node):
    """The player: one publisher per played topic, with its recorded QoS."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_play', **node_options)
        values = declare_parameters(self, PARAMETERS, check=_check)
        self.rate = float(values['rate'])
        self.loop = bool(values['loop'])
        self.start_offset_ns = int(round(values['start_offset_s'] * NS_PER_S))
        self.wait_for_subscribers = int(values['wait_for_subscribers'])
        self.delay_s = float(values['delay_s'])
        self.ack_timeout_s = float(values['ack_timeout_s'])
        self.files = mcap_files(values['bag'])
        recorded = recorded_topics(self.files)
        chosen = parse_topics(values['topics'])
        missing = [t for t in chosen if t not in recorded]
        if missing:
            self.get_logger().warning(f'not in the recording, not played: {missing}')
        names = [t for t in (chosen or sorted(recorded)) if t in recorded]
        self.topics = {name: recorded[name] for name in names}
        self.qos = {name: playback_qos(topic.offered) for name, topic in self.topics.items()}
        self.publishers_by_topic = {}
        for name, topic in self.topics.items():
            try:
                msg_type = get_message(topic.type_name)
            except (AttributeError, ModuleNotFoundError, ValueError) as error:
                raise PlayError(f'topic {name}: message type {topic.type_name!r} is not '
                                f'installed ({error})') from None
            self.publishers_by_topic[name] = self.create_publisher(msg_type, name,
                                                                   self.qos[name])
        self.published = dict.fromkeys(self.topics, 0)
        self.get_logger().info(
            f'play started: {len(self.files)} file(s) of {values["bag"]}, '
            f'{len(self.topics)} topic(s) {list(self.topics)}, rate {self.rate:g}'
            + (', loop' if self.loop else ''))

    def latched_topics(self) -> List[str]:
        """Return the played topics offered with transient-local durability."""
        return [name for name, qos in self.qos.items()
                if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL]

    def subscribers_matched(self) -> bool:
        """Return whether every played topic has ``wait_for_subscribers`` subscriptions."""
        return all(p.get_subscription_count() >= self.wait_for_subscribers
                   for p in self.publishers_by_topic.values())

    def publish(self, topic: str, data: bytes) -> None:
        """Publish one recorded message (its serialized bytes) on ``topic``."""
        self.publishers_by_topic[topic].publish(data)
        self.published[topic] += 1

    def wait_for_acks(self) -> bool:
        """Wait up to ``ack_timeout_s`` for every reliable subscriber's acknowledgements."""
        deadline = time.monotonic() + self.ack_timeout_s
        done = True
        for name, publisher in self.publishers_by_topic.items():
            if self.qos[name].reliability != ReliabilityPolicy.RELIABLE:
                continue
            left = max(0.0, deadline - time.monotonic())
            done = publisher.wait_for_all_acked(
                Duration(nanoseconds=int(left * NS_PER_S))) and done
        return done


def _check(values: Dict[str, Any]) -> None:
    if not values['bag']:
        raise InvalidParameterError('bag', 'expected the path of a recording (-p bag:=DIR)')
    if not math.isfinite(values['rate']):
        raise InvalidParameterError('rate', f'expected a finite rate, got {values["rate"]!r}')


# ------------------------------------------------------------------------------ playing
class Player:
    """The playback loop of a :class:`PlayNode` (waits spin the executor)."""

    def __init__(self, node: PlayNode, executor: SingleThreadedExecutor,
                 stop: Optional[threading.Event] = None) -> None:
        self.node = node
        self.executor = executor
        self.stop = threading.Event() if stop is None else stop

    def _check_stop(self) -> None:
        if self.stop.is_set():
            raise _Stopped()

    def wait_until(self, deadline: float) -> None:
        """Wait until monotonic time ``deadline``, serving the node's services meanwhile."""
        while True:
            self._check_stop()
            left = deadline - time.monotonic()
            if left <= 0.0:
                return
            if left < SLEEP_BELOW_S:
                time.sleep(left)
            else:
                self.executor.spin_once(timeout_sec=min(left, SPIN_PERIOD_S))

    def wait_for(self, condition, what: str) -> None:
        """Spin until ``condition()`` holds, logging every 5 s what it waits for."""
        next_log = time.monotonic()
        while not condition():
            self._check_stop()
            if time.monotonic() >= next_log:
                self.node.get_logger().info(f'waiting for {what}')
                next_log += 5.0
            self.executor.spin_once(timeout_sec=SPIN_PERIOD_S)

    def play_once(self) -> int:
        """Play the recording once; return the number of messages published."""
        node = self.node
        files, topics = node.files, list(node.topics)
        latched = set(node.latched_topics())
        first_log: Optional[int] = None
        t0 = 0.0
        pending: Dict[str, bytes] = {}          # latched messages before the offset
        sent = 0
        for topic, log_time, data in iter_recording(files, topics):
            if first_log is None:
                first_log = log_time
            offset = log_time - first_log
            if offset < node.start_offset_ns:
                if topic in latched:
                    pending[topic] = data
                continue
            if sent == 0:
                for late_topic, late_data in pending.items():
                    node.publish(late_topic, late_data)
                    sent += 1
                t0 = time.monotonic()
            if node.rate > 0.0:
                self.wait_until(t0 + (offset - node.start_offset_ns) / NS_PER_S / node.rate)
            else:
                self._check_stop()
            node.publish(topic, data)
            sent += 1
        if sent == 0:
            for late_topic, late_data in pending.items():
                node.publish(late_topic, late_data)
                sent += 1
        return sent

    def run(self) -> None:
        """
        Wait for the subscribers, play (again if ``loop``), wait for the acknowledgements.

        SIGINT or SIGTERM (the ``stop`` event) stop the playback between two messages; the
        summary is logged either way.
        """
        node = self.node
        started = time.monotonic()
        passes = 0
        acked = True
        try:
            if node.wait_for_subscribers:
                self.wait_for(node.subscribers_matched,
                              f'{node.wait_for_subscribers} subscription(s) on each of '
                              f'{list(node.topics)}')
            self.wait_until(time.monotonic() + node.delay_s)
            started = time.monotonic()
            while True:
                passes += 1
                sent = self.play_once()
                if not node.loop or sent == 0:
                    break
            wall = time.monotonic() - started
            acked = node.wait_for_acks()
            verb = 'finished'
        except _Stopped:
            wall = time.monotonic() - started
            verb = 'stopped'
        total = sum(node.published.values())
        node.get_logger().info(
            f'play {verb}: {total} messages in {wall:.3f} s ({passes} pass(es)); '
            + ', '.join(f'{t} {n}' for t, n in node.published.items())
            + ('' if acked else '; not every message was acknowledged'))


class _Stopped(Exception):
    """The playback was asked to stop (SIGINT or SIGTERM)."""


def _play(node: PlayNode, executor: SingleThreadedExecutor, stop: threading.Event) -> None:
    Player(node, executor, stop).run()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_recording nv-bag-play``: play the bag, then exit."""
    return run_node(PlayNode, program=PROGRAM, description=DESCRIPTION, parameters=PARAMETERS,
                    args=args, body=_play, fatal_errors=(PlayError, OSError))


if __name__ == '__main__':
    sys.exit(main())
