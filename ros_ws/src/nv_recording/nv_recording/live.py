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
The live view node: the namespace's topics served to the Foxglove app over its WebSocket protocol.

The topics are those the recorder records, found and subscribed the same way
(:mod:`nv_recording.topics`: every topic under ``namespace_filter``, default the node's
namespace, and ``/diagnostics``, looked for every ``discovery_period_s``; raw subscriptions,
the CDR bytes as published, with the recorder's QoS rule). Each becomes a channel of a
Foxglove WebSocket server (:class:`nv_recording.live_server.LiveServer`, the official
Foxglove SDK) on ``address``:``port`` (default ``127.0.0.1:8765``, the app's default
connection), with the ``ros2msg`` schema the recorder writes into a bag; messages are sent as
received, stamped with their reception time, only while a client subscribes to their channel.
They are taken from the subscriptions every ``poll_period_s`` (20 ms: a viewer sees no
delay), all that wait at once, instead of one executor wake-up per message: that wake-up is
most of rclpy's cost per message (~0.3 ms here, ~300 messages/s in the suite), and the
reception time of each comes with it from the middleware.
A viewer needs only the Foxglove app (no ROS): *Open connection* -> *Foxglove WebSocket* ->
``ws://127.0.0.1:8765``, and the layout ``foxglove/nv_thermometry.json``. The last message of
each of ``latched_topics`` (default ``program``) goes to a client when it subscribes, so the
running program shows at once.

``/diagnostics`` (once a second): the URL, topics served, clients and subscriptions,
messages sent (and as key/values); a port that cannot be listened on is a one-line error and
exit code 2, as a bad parameter.
"""

import sys
import time
from typing import Any, Dict, List, Optional, Set

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nv_bridge.node_runtime import (Component, declare_parameters, health,
                                    InvalidParameterError, ParameterSpec, run_component)
from nv_bridge.publisher_gid import GidSubscription
from nv_bridge.qos import DEFAULT_QOS
from nv_core.errors import FieldError
from nv_recording.live_server import (check_address, DEFAULT_ADDRESS, DEFAULT_BACKLOG_MESSAGES,
                                      DEFAULT_PORT, LiveServer, LiveServerError)
from nv_recording.topics import DESCRIBE_ERRORS, describe_topic, info_time, \
    subscription_qos, TopicWatch
from rclpy.node import Node

#: Name of the executable (console script).
PROGRAM = 'nv-live'
#: What the executable does (its ``--help``).
DESCRIPTION = ('NV thermometry live view: every topic of the namespace and /diagnostics served '
               'over the Foxglove WebSocket protocol (raw CDR, ros2msg schemas).')
#: Period of the ``/diagnostics`` messages [s].
DIAGNOSTICS_PERIOD_S = 1.0
#: Most messages taken from one subscription per poll (its depth: all that can wait).
TAKE_LIMIT = 1000

#: Parameters of the node.
PARAMETERS = {
    'address': ParameterSpec(
        DEFAULT_ADDRESS, 'IP address the WebSocket server listens on (127.0.0.1: this host '
        'only; 0.0.0.0: every interface, anyone who reaches it sees the topics).',
        read_only=True),
    'port': ParameterSpec(
        DEFAULT_PORT, 'TCP port of the WebSocket server (0: any free port, logged).',
        (0, 65535), read_only=True),
    'namespace_filter': ParameterSpec(
        '', "Serve every topic under this namespace (default: the node's namespace).",
        read_only=True),
    'discovery_period_s': ParameterSpec(
        0.5, 'Period of the look for new topics [s].', (0.01, 60.0), read_only=True),
    'latched_topics': ParameterSpec(
        ['program'], 'Topics (relative to namespace_filter, or absolute) whose last message a '
        'client gets when it subscribes (the latched program: the running one at once).',
        read_only=True),
    'poll_period_s': ParameterSpec(
        0.02, 'Period at which waiting messages are taken and sent [s] (the delay a viewer '
        'sees at most).', (0.001, 1.0), read_only=True),
    'backlog_messages': ParameterSpec(
        DEFAULT_BACKLOG_MESSAGES, 'Messages buffered per client (a slow client loses the '
        'oldest).', (16, 1 << 20), read_only=True),
}


def check_parameters(values: Dict[str, Any]) -> None:
    """Check the parameter values together; raise FieldError naming the parameter."""
    check_address(values['address'])
    name = values['namespace_filter']
    if name and not name.startswith('/'):
        raise FieldError('namespace_filter', f'expected an absolute namespace, got {name!r}')
    for topic in values['latched_topics']:
        if not topic.strip('/'):
            raise FieldError('latched_topics', f'expected topic names, got {topic!r}')


def resolve_topics(names: List[str], namespace: str) -> Set[str]:
    """Return ``names`` as absolute topics: a relative one under ``namespace``."""
    return {name if name.startswith('/') else f'{namespace.rstrip("/")}/{name}'
            for name in names}


class LiveNode(Node):
    """Subscribes to every topic of the namespace and serves it to Foxglove clients."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_live', namespace='nv', **node_options)
        self._server: Optional[LiveServer] = None
        values = declare_parameters(self, PARAMETERS, check=check_parameters)
        self._namespace = (values['namespace_filter'] or self.get_namespace()).rstrip('/')
        self._latched = resolve_topics(values['latched_topics'], self._namespace)
        try:
            self._server = LiveServer(address=values['address'], port=values['port'],
                                      name=self.get_fully_qualified_name(),
                                      backlog_messages=values['backlog_messages'])
        except LiveServerError as error:
            self.destroy_node()
            raise InvalidParameterError('port', str(error)) from None
        self._served: Dict[str, GidSubscription] = {}
        self._received = 0
        self._watch = TopicWatch(self._namespace, 'serving', self.get_logger().warning)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._discovery_timer = self.create_timer(values['discovery_period_s'], self._discover)
        self._poll_timer = self.create_timer(values['poll_period_s'], self._forward)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S,
                                                    self._publish_diagnostics)
        self._discover()
        self.get_logger().info(f'serving {self._namespace}/* and /diagnostics on '
                               f'{self._server.url} (Foxglove WebSocket)')

    def _discover(self) -> None:
        for topic, type_name, publishers in self._watch.new_topics(self):
            self._subscribe(topic, type_name, publishers)
        for topic in self._server.heal():
            self.get_logger().info(f'advertised {topic} again: the server refused a '
                                   f"client's subscription (the SDK's advertise race)")

    def _subscribe(self, topic: str, type_name: str, publishers: List[Any]) -> None:
        try:
            msg_type, definition, _ = describe_topic(type_name, publishers)
        except DESCRIBE_ERRORS as error:
            self._watch.skip(topic, f'not serving {topic} ({type_name}): {error}')
            return
        latched = topic in self._latched
        self._server.advertise(topic, type_name, definition, latched=latched)
        qos = subscription_qos([p.qos_profile for p in publishers])
        # No callback: taken by _forward (raw: the CDR bytes and the reception time).
        self._served[topic] = GidSubscription(self, msg_type, topic, None, qos, raw=True)
        self._watch.taken.add(topic)
        self.get_logger().info(f'serving {topic} ({type_name}'
                               + (', latched)' if latched else ')'))

    def _forward(self) -> None:
        # Every waiting message of every topic, in reception order per topic (taken and
        # dropped by the server while no client subscribes to its channel).
        for topic, subscription in self._served.items():
            for _ in range(TAKE_LIMIT):
                item = subscription.take()
                if item is None:
                    break
                data, info = item
                self._received += 1
                self._server.publish(topic, data,
                                     info_time(info, 'received_timestamp') or time.time_ns())

    def _publish_diagnostics(self) -> None:
        clients, subscriptions = self._server.subscriptions()
        text = (f'serving {len(self._served)} topics on {self._server.url}: {clients} '
                f'clients, {subscriptions} subscriptions, {self._server.sent} messages sent')
        array = health(self, DiagnosticStatus.OK, text, 'nv_live')
        values = {'url': self._server.url, 'topics': len(self._served),
                  'clients': clients, 'subscriptions': subscriptions,
                  'received': self._received, 'sent': self._server.sent,
                  'advertised again': self._server.healed}
        array.status[0].values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self._diagnostics_pub.publish(array)

    def destroy_node(self) -> None:
        """Stop the server (the clients are disconnected), then destroy the node."""
        if self._server is not None:
            self._server.stop()
            self._server = None
        super().destroy_node()


#: The node as a component (``nv-container``, entry point group ``nv_bridge.components``).
COMPONENT = Component(LiveNode, PROGRAM, DESCRIPTION, PARAMETERS)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_recording nv-live``."""
    return run_component(COMPONENT, args)


if __name__ == '__main__':
    sys.exit(main())
