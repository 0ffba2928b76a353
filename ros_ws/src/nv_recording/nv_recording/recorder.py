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
The recorder node: every topic of the sensor's namespace into a bag in the rosbag2 layout.

Every ``discovery_period_s`` the node looks at the ROS graph and subscribes to each topic
under ``namespace_filter`` (default: its own namespace, ``/nv``) and to ``/diagnostics`` that
has a publisher and is not yet recorded, so topics that appear later are picked up. Each
subscription is raw (:class:`nv_bridge.publisher_gid.GidSubscription` with ``raw=True``: the
CDR bytes as the publisher serialised them, written unchanged, taken up to a thousand per wake-up
of the executor) and has a QoS compatible with every publisher: reliable if all of them are,
transient-local if all of them are (so the latched ``program`` is recorded), keep last
:data:`SUBSCRIPTION_DEPTH` (:mod:`nv_recording.topics`, shared with the live view).

The bag is a directory ``output`` (default ``recordings/nv_<UTC time>``) with
``<name>_0.mcap`` (then ``_1``, ... when ``split_size_bytes`` or ``split_duration_s`` start a
new file) and ``metadata.yaml`` (rosbag2 version 9), written with :mod:`nv_recording.bag`:
profile ``ros2``, ``ros2msg`` schemas with the full dependency text, ``cdr`` channels with
``offered_qos_profiles`` and ``topic_type_hash``, zstd chunks, summary and indexes. The log
time of a message is its reception time and the publish time its source time (system clock,
ns since the epoch).

Splits follow rosbag2: a new file once the current one holds ``split_size_bytes`` or more, or
when a message arrives whose log time is ``split_duration_s`` or more after the log time of the
file's first message (a file of a split every 0.4 s spans 0.4 s of arrivals, whatever the
machine's load). Every file is complete in itself (schemas, channels, run metadata, summary,
rosbag2's own metadata record). There is no limit on the number of files or the bag's duration
(rosbag2's ``max_bagfile_*`` are the split sizes; nothing is ever deleted): a split bag grows
until the recorder stops. The files are written by a thread of their own
(:class:`nv_recording.bag_writer.BackgroundWriter`): the callbacks only queue, so closing a
file and opening the next never holds up the subscriptions (nothing is lost at a split).

Run metadata: the parameters of every node under the namespace (through its
``list_parameters`` / ``get_parameters`` services, at start and whenever a node appears),
the seeds among them (``seed``, ``*_seed``), package versions and the git commit of the
source tree when known go into an MCAP metadata record ``nv_run`` (written again whenever it
changes; the last one holds everything) and into ``metadata.yaml``'s ``custom_data``.

Stop and crash safety. On SIGINT or SIGTERM the recorder first takes what its
subscriptions still hold (until none has come for :data:`DRAIN_IDLE_S`, at most
:data:`DRAIN_S`: the last messages of publishers that stopped just before it), then the
writer thread writes everything queued and finishes the file (last chunk, summary, indexes)
and ``metadata.yaml``; a write is never interrupted half-way (the signals are blocked in that
thread). After a SIGKILL the file holds every chunk written so far: a chunk is written when it
reaches ``chunk_size_bytes`` (uncompressed) or when ``flush_period_s`` has passed, so at most
the last ``flush_period_s`` (or one chunk) of messages are lost, and the file reads with an
MCAP stream reader up to its last complete chunk; ``nv-replay repair`` (or
:func:`nv_recording.bag.repair`) then rebuilds the summary, indexes and ``metadata.yaml``.
Data is handed to the operating system at each chunk (it survives the process, not a power
cut: no fsync).

``/diagnostics`` (once a second): the file, topics recorded, messages, bytes, messages lost
(the middleware's count, read at each discovery look, where supported), the writer's backlog
(messages queued for the disk, and its peak), and the same as key/values (``files``, ``backlog``,
``peak_backlog``, ``count <topic>``, ...); ERROR if the bag cannot be written (a full disk).
"""

import datetime
from pathlib import Path
import sys
import time
from typing import Any, Dict, List, Optional, Set

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.writer import CompressionType
from nv_bridge.node_runtime import (Component, declare_parameters, health,
                                    InvalidParameterError, parameter_values, ParameterSpec,
                                    run_component)
from nv_bridge.publisher_gid import GidSubscription
from nv_bridge.qos import DEFAULT_QOS
from nv_core.errors import FieldError
from nv_recording import bag
from nv_recording.bag_writer import BackgroundWriter, BagWriter
# The discovery, QoS and type descriptions the live view shares (nv_recording.topics);
# message_class, SUBSCRIPTION_DEPTH and EXTRA_TOPICS stay importable from here.
from nv_recording.topics import DESCRIBE_ERRORS, describe_topic, info_time, subscription_qos, \
    TopicWatch
from nv_recording.topics import EXTRA_TOPICS, message_class, SUBSCRIPTION_DEPTH  # noqa: F401
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile

#: Name of the executable (console script).
PROGRAM = 'nv-recorder'
#: What the executable does (its ``--help``).
DESCRIPTION = ('NV thermometry recorder: every topic of the namespace and /diagnostics into a '
               'rosbag2-layout MCAP bag.')
#: Period of the ``/diagnostics`` messages [s].
DIAGNOSTICS_PERIOD_S = 1.0
#: Packages whose versions go into the run metadata.
VERSION_PACKAGES = ('nv_core', 'nv_bridge', 'nv_msgs_py', 'nv_sequencer', 'nv_sim_backend',
                    'nv_estimator', 'rclpy', 'mcap', 'mcap-ros2-support', 'numpy', 'scipy')
#: Compression of the chunks, by parameter value.
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}
#: A QoS duration at least this long [ns] is infinite (DDS spells infinity differently).
INFINITE_NS = 2 ** 31 * 10 ** 9 - 10 ** 9
#: After the stop, the longest the recorder goes on taking messages [s] ...
DRAIN_S = 2.0
#: ... and how long it waits without one before it ends the bag [s].
DRAIN_IDLE_S = 0.2

#: Parameters of the node.
PARAMETERS = {
    'output': ParameterSpec(
        '', 'Bag directory to create (must not exist or be empty; default '
        'recordings/nv_<UTC time>).', read_only=True),
    'namespace_filter': ParameterSpec(
        '', "Record every topic under this namespace (default: the node's namespace).",
        read_only=True),
    'discovery_period_s': ParameterSpec(
        0.5, 'Period of the look for new topics and nodes [s].', (0.01, 60.0),
        read_only=True),
    'chunk_size_bytes': ParameterSpec(
        1024 * 1024, 'Uncompressed size at which a chunk is written [bytes] (bounds the loss '
        'of a SIGKILL).', (1024, 1024 ** 3), read_only=True),
    'flush_period_s': ParameterSpec(
        1.0, 'Longest time a message waits in memory before its chunk is written [s] (0: '
        'only at chunk_size_bytes).', (0.0, 3600.0), read_only=True),
    'split_size_bytes': ParameterSpec(
        0, 'Start a new MCAP file after this many bytes (0: off).', (0, 2 ** 62),
        read_only=True),
    'split_duration_s': ParameterSpec(
        0.0, 'Start a new MCAP file after this much recording time [s] (0: off).',
        (0.0, 1e9), read_only=True),
    'compression': ParameterSpec(
        'zstd', 'Chunk compression: zstd, lz4 or none.', read_only=True),
}


def check_parameters(values: Dict[str, Any]) -> None:
    """Check the parameter values together; raise FieldError naming the parameter."""
    if values['compression'] not in COMPRESSIONS:
        raise FieldError('compression', f'expected one of {sorted(COMPRESSIONS)}, got '
                         f'{values["compression"]!r}')
    output = values['output']
    if output and Path(output).exists() and (
            not Path(output).is_dir() or any(Path(output).iterdir())):
        raise FieldError('output', f'{output!r} exists and is not an empty directory')
    name = values['namespace_filter']
    if name and not name.startswith('/'):
        raise FieldError('namespace_filter', f'expected an absolute namespace, got {name!r}')


def default_output(now: Optional[datetime.datetime] = None) -> str:
    """Return ``recordings/nv_<UTC time>``, e.g. ``recordings/nv_20260101T120000Z``."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    return f'recordings/nv_{now.strftime("%Y%m%dT%H%M%SZ")}'


def _duration(value: Any) -> Dict[str, int]:
    nanoseconds = int(getattr(value, 'nanoseconds', 0))
    if nanoseconds >= INFINITE_NS:
        return dict(bag.INFINITE_DURATION)
    return bag.duration_dict(nanoseconds)


def qos_to_dict(qos: QoSProfile) -> Dict[str, Any]:
    """Return an rclpy QoS profile as rosbag2's version-9 dict."""
    return bag.qos_dict(
        history=qos.history.name.lower(), depth=qos.depth,
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        deadline=_duration(qos.deadline), lifespan=_duration(qos.lifespan),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=_duration(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


class RecorderNode(Node):
    """Subscribes to every topic of the namespace and writes them to a bag."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_recorder', namespace='nv', **node_options)
        self._bag: Optional[BagWriter] = None
        self._writer: Optional[BackgroundWriter] = None
        self._recording = False                  # messages are queued for the bag
        self._received = 0                       # messages taken from the subscriptions
        self._lost: Dict[str, int] = {}
        self._error_logged = False
        values = declare_parameters(self, PARAMETERS, check=check_parameters)
        self._namespace = (values['namespace_filter'] or self.get_namespace()).rstrip('/')
        output = Path(values['output'] or default_output())
        flush_period = values['flush_period_s']
        self._recorded: Dict[str, Any] = {}
        self._matched: Dict[str, int] = {}      # publishers matched, as last logged
        self._watch = TopicWatch(self._namespace, 'recording', self.get_logger().warning)
        self._nodes: Set[str] = set()
        self._pending: Dict[str, Any] = {}
        self._node_parameters: Dict[str, Dict[str, Any]] = {}
        self._started_utc = datetime.datetime.now(datetime.timezone.utc).isoformat()
        self._versions = bag.package_versions(VERSION_PACKAGES)
        self._commit = bag.git_commit(Path(__file__).resolve().parent)
        try:
            self._bag = BagWriter(
                output, chunk_size=values['chunk_size_bytes'],
                compression=COMPRESSIONS[values['compression']],
                split_size_bytes=values['split_size_bytes'],
                split_duration_ns=int(round(values['split_duration_s'] * 1e9)))
        except OSError as error:
            self.destroy_node()
            raise InvalidParameterError('output', f'cannot create {str(output)!r}: '
                                        f'{error}') from None
        self._writer = BackgroundWriter(self._bag)
        self._recording = True
        self._node_parameters[self.get_fully_qualified_name()] = parameter_values(self, PARAMETERS)
        self._write_run_metadata()
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._discovery_timer = self.create_timer(values['discovery_period_s'], self._discover)
        self._flush_timer = (self.create_timer(flush_period, self._flush)
                             if flush_period > 0.0 else None)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S,
                                                    self._publish_diagnostics)
        self._discover()
        self.get_logger().info(
            f'recording {self._namespace}/* and /diagnostics to {self._bag.path} (chunks of '
            f'{values["chunk_size_bytes"]} bytes, flushed every {flush_period} s)')

    # -- discovery ------------------------------------------------------------------------

    def _discover(self) -> None:
        if not self._recording:
            return
        for topic, type_name, publishers in self._watch.new_topics(self):
            self._subscribe(topic, type_name, publishers)
        self._poll_subscriptions()
        self._discover_nodes()

    def _subscribe(self, topic: str, type_name: str, publishers: List[Any]) -> None:
        try:
            msg_type, definition, type_hash = describe_topic(type_name, publishers)
        except DESCRIBE_ERRORS as error:
            self._watch.skip(topic, f'not recording {topic} ({type_name}): {error}')
            return
        offered = [p.qos_profile for p in publishers]
        # Queued before the subscription exists: registered before its first message.
        self._writer.submit('add_topic', topic, type_name, definition, bag.channel_metadata(
            [qos_to_dict(q) for q in offered], type_hash))
        qos = subscription_qos(offered)
        # Raw CDR bytes, taken up to a thousand per wake-up of the executor (GidSubscription:
        # an rclpy subscription hands over one message per spin, which bounds the rate); the
        # messages lost and the publishers matched are polled (no event callbacks: see
        # nv_bridge.publisher_gid, the events executor), at each discovery look.
        subscription = GidSubscription(
            self, msg_type, topic,
            lambda data, info, name=topic: self._on_message(name, data, info), qos, raw=True,
            track_lost=True)
        self._recorded[topic] = subscription
        self._watch.taken.add(topic)
        self.get_logger().info(
            f'recording {topic} ({type_name}, {qos.reliability.name.lower()}, '
            f'{qos.durability.name.lower()})')

    def _discover_nodes(self) -> None:
        # Every node of the namespace that appears is asked for its parameters once its
        # parameter services answer (asked again if it disappears and comes back).
        present = set()
        for name, namespace in self.get_node_names_and_namespaces():
            full = f'{namespace.rstrip("/")}/{name}'
            if full != self.get_fully_qualified_name() and (
                    namespace.rstrip('/') == self._namespace
                    or namespace.startswith(self._namespace + '/')):
                present.add(full)
        for full in sorted(present - self._nodes):
            self._drop_pending(full)
            self._pending[full] = {
                'list': self.create_client(ListParameters, f'{full}/list_parameters'),
                'get': self.create_client(GetParameters, f'{full}/get_parameters'),
                'asked': False}
        for full, pending in list(self._pending.items()):
            if full not in present:
                self._drop_pending(full)
            elif not pending['asked'] and pending['list'].service_is_ready() and (
                    pending['get'].service_is_ready()):
                pending['asked'] = True
                future = pending['list'].call_async(ListParameters.Request())
                future.add_done_callback(lambda f, n=full: self._on_list(n, f))
        self._nodes = present

    def _on_list(self, full: str, future: Any) -> None:
        if full not in self._pending or future.result() is None:
            return
        names = list(future.result().result.names)
        reply = self._pending[full]['get'].call_async(GetParameters.Request(names=names))
        reply.add_done_callback(lambda f, n=full, k=names: self._on_get(n, k, f))

    def _on_get(self, full: str, names: List[str], future: Any) -> None:
        if full not in self._pending or future.result() is None:
            return
        values = [parameter_value_to_python(v) for v in future.result().values]
        self._node_parameters[full] = dict(zip(names, values))
        self._drop_pending(full)
        if self._recording:
            self._write_run_metadata()
            self.get_logger().info(f'parameters of {full} recorded ({len(names)})')

    def _drop_pending(self, full: str) -> None:
        pending = self._pending.pop(full, None)
        if pending is not None:
            self.destroy_client(pending['list'])
            self.destroy_client(pending['get'])

    def run_metadata(self) -> Dict[str, str]:
        """Return the current run metadata map (``nv_run``)."""
        seeds = {f'{node}/{name}': value for node, values in self._node_parameters.items()
                 for name, value in values.items() if name == 'seed' or name.endswith('_seed')}
        return bag.run_metadata(
            parameters=self._node_parameters, seeds=seeds, versions=self._versions,
            commit=self._commit, recorder=self.get_fully_qualified_name(),
            namespace=self._namespace, started_utc=self._started_utc)

    def _write_run_metadata(self) -> None:
        self._writer.submit('set_run_metadata', self.run_metadata())

    # -- recording ------------------------------------------------------------------------

    def _on_message(self, topic: str, data: bytes, info: Any) -> None:
        if not self._recording:
            return
        self._received += 1
        received = info_time(info, 'received_timestamp') or time.time_ns()
        source = info_time(info, 'source_timestamp') or received
        self._writer.submit('write', topic, data, received, source)

    def _poll_subscriptions(self) -> None:
        # Messages lost (the middleware's count) and publishers matched, per subscription.
        # "matched <topic>": from here on the publishers' messages reach the bag (a test's
        # barrier, too); logged when more publishers are matched than last logged.
        for topic, subscription in self._recorded.items():
            lost = subscription.take_lost()
            if lost:
                self._lost[topic] = self._lost.get(topic, 0) + lost
            count = subscription.subscription.get_publisher_count()
            if count > self._matched.get(topic, 0):
                self.get_logger().info(f'matched {topic} ({count} publishers)')
            self._matched[topic] = count

    def _flush(self) -> None:
        if self._recording:
            self._writer.submit('flush')

    def _publish_diagnostics(self) -> None:
        if not self._recording:
            return
        error = self._writer.error
        if error is not None and not self._error_logged:
            self._error_logged = True
            self.get_logger().error(f'the bag cannot be written ({error}): nothing more is '
                                    f'recorded')
        topics = list(self._bag.topics.values())
        lost = sum(self._lost.values())
        text = (f'recording to {self._bag.path}: {len(topics)} topics, '
                f'{self._bag.messages} messages, {self._bag.bytes} bytes'
                + (f', {lost} messages lost' if lost else '')
                + (f', {self._writer.backlog} waiting for the disk' if self._writer.backlog
                   else ''))
        level = DiagnosticStatus.WARN if lost else DiagnosticStatus.OK
        if error is not None:
            level, text = DiagnosticStatus.ERROR, f'not recording: {error}; {text}'
        array = health(self, level, text, 'nv_recorder')
        values = {'file': str(self._bag.path), 'files': self._bag.file_count,
                  'topics': len(topics), 'messages': self._bag.messages,
                  'bytes': self._bag.bytes, 'lost': lost, 'backlog': self._writer.backlog,
                  'peak_backlog': self._writer.peak_backlog}
        values.update({f'count {t.name}': t.count for t in topics})
        values.update({f'lost {name}': n for name, n in self._lost.items() if n})
        array.status[0].values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self._diagnostics_pub.publish(array)

    def drain(self, executor: Any, stop_after_s: float = DRAIN_S) -> int:
        """
        Take what the subscriptions still hold (after the stop); return the messages taken.

        Spins ``executor`` until no message has come for :data:`DRAIN_IDLE_S`, at most
        ``stop_after_s``: the publishers' last messages (a stopping node flushes them to its
        subscribers before it exits) reach the bag even when the stop came first.
        """
        start, deadline = self._received, time.monotonic() + stop_after_s
        idle_since = time.monotonic()
        while self._recording and time.monotonic() < deadline:
            before = self._received
            executor.spin_once(timeout_sec=DRAIN_IDLE_S / 4)
            if self._received != before:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since >= DRAIN_IDLE_S:
                break
        return self._received - start

    def close(self) -> Optional[Path]:
        """Finish the bag (idempotent): the thread writes what is queued, then the end."""
        if not self._recording:
            return None
        self._recording = False
        if not self._writer.close():
            self.get_logger().error(f'the bag writer did not finish within '
                                    f'{BackgroundWriter.CLOSE_TIMEOUT_S} s')
            return None
        if self._writer.error is not None:
            self.get_logger().error(f'the bag could not be written: {self._writer.error}')
        self.get_logger().info(f'recorded {self._bag.messages} messages on '
                               f'{len(self._bag.topics)} topics to {self._bag.bag_dir}')
        return self._bag.bag_dir / bag.METADATA_FILE

    def destroy_node(self) -> None:
        """Finish the bag, then destroy the node."""
        self.close()
        super().destroy_node()


#: The node as a component (``nv-container``, entry point group ``nv_bridge.components``):
#: once stopped it takes what its subscriptions still hold.
COMPONENT = Component(RecorderNode, PROGRAM, DESCRIPTION, PARAMETERS, fast_discovery=True,
                      on_stop=lambda node, executor: node.drain(executor))


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_recording nv-recorder``."""
    return run_component(COMPONENT, args)


if __name__ == '__main__':
    sys.exit(main())
