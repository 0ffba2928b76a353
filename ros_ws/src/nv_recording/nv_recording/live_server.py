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
The live view's server: ROS messages as raw CDR over the Foxglove WebSocket protocol.

ROS-free (the Foxglove SDK for Python, ``foxglove-sdk``, and :mod:`nv_recording.bag`'s
constants): :class:`LiveServer` starts the SDK's WebSocket server (subprotocol
``foxglove.sdk.v1``, what the Foxglove app speaks) in a :class:`foxglove.Context` of its own
and advertises one channel per topic (:meth:`LiveServer.advertise`): the topic's name, message
encoding ``cdr``, and the schema the recorder writes into a bag (name ``pkg/msg/Type``,
encoding ``ros2msg``, the ``.msg`` text with every dependency:
:func:`nv_recording.bag.message_definition`). So the app decodes the live messages as it
decodes a recording, and the shipped layout (``foxglove/nv_thermometry.json``) works the same
on both. :meth:`LiveServer.publish` hands the CDR bytes as received to the server, stamped with
the reception time (as the recorder's log time), only while some client subscribes to the
channel.

A topic advertised ``latched`` (the node's ``latched_topics``: ``/nv/program``, published
once per change) keeps its last message, which is sent again when a client subscribes to its
channel, so an app that connects later shows the running program at once (the SDK's log goes
to every subscriber of the channel: the others receive that message a second time).

A refused subscription is healed. The SDK (0.30.3, and its main branch as of 2026-12) queues a
channel's ``advertise`` to a connected client *before* it registers the channel for that
client, so a client that answers at once (the app subscribes to the topics its layout needs
on their advertisement) can be told ``Unknown channel ID`` and never gets the topic: seen for
10-25 % of the channels advertised to a connected client on a loaded 2-core machine. The
server's log says which channel (logger ``foxglove.websocket.connected_client``); the channel
is then advertised again under a new id (:meth:`LiveServer.heal`, from the node's discovery
timer), which the client subscribes to as to any new channel.
"""

import ipaddress
import logging
import re
import threading
from typing import Any, Dict, List, Optional, Set, Tuple

import foxglove
from nv_core.errors import FieldError
from nv_recording.bag.constants import MESSAGE_ENCODING, SCHEMA_ENCODING

#: The address and port the server listens on by default: the Foxglove app's default
#: connection, ``ws://127.0.0.1:8765``, reachable from this host only.
DEFAULT_ADDRESS = '127.0.0.1'
DEFAULT_PORT = 8765
#: The WebSocket subprotocol of the SDK's server (a client must offer it).
SUBPROTOCOL = 'foxglove.sdk.v1'
#: Messages buffered per client by default (the SDK drops the oldest when a client is slow).
DEFAULT_BACKLOG_MESSAGES = 1024
#: The SDK's logger of a client's session, and its line about a refused subscription.
SDK_CLIENT_LOGGER = 'foxglove.websocket.connected_client'
_REFUSED = re.compile(r'subscribe to unknown channel: (\d+)')


class LiveServerError(RuntimeError):
    """The server could not start (e.g. the port is taken)."""


def check_address(address: str) -> str:
    """Return ``address`` if it is an IP address (IPv4 or IPv6), else raise FieldError."""
    try:
        ipaddress.ip_address(address)
    except ValueError:
        raise FieldError('address', f'expected an IP address such as 127.0.0.1 (this host '
                         f'only) or 0.0.0.0 (every interface), got {address!r}') from None
    return address


def check_port(port: int) -> int:
    """Return ``port`` if it is a TCP port (0: any free one), else raise FieldError."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise FieldError('port', f'expected a TCP port in [0, 65535] (0: any free port), got '
                         f'{port!r}')
    return port


def websocket_url(address: str, port: int) -> str:
    """Return ``ws://address:port`` (an IPv6 address in brackets)."""
    host = f'[{address}]' if ':' in address else address
    return f'ws://{host}:{port}'


class _RefusedSubscriptions(logging.Handler):
    """Collects the channel ids of subscriptions the SDK refused (its error log lines)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.ids: Set[int] = set()
        self._ids_lock = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        match = _REFUSED.search(record.getMessage())
        if match:
            with self._ids_lock:
                self.ids.add(int(match.group(1)))

    def take(self) -> Set[int]:
        with self._ids_lock:
            ids, self.ids = self.ids, set()
        return ids


#: One collector for every server of the process (the SDK's logger is global).
_REFUSALS = _RefusedSubscriptions()


def _watch_refusals() -> None:
    """Route the SDK's log to Python logging (once) and collect refused subscriptions."""
    logger = logging.getLogger(SDK_CLIENT_LOGGER)
    if _REFUSALS not in logger.handlers:
        logger.addHandler(_REFUSALS)
    foxglove.set_log_level('WARNING')        # only the first call of the process counts


class _Listener:
    """The SDK's server listener: subscriptions counted, latched messages sent again."""

    def __init__(self, server: 'LiveServer') -> None:
        self._server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._server._on_subscribe(client.id, channel.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self._server._on_unsubscribe(client.id, channel.id)


class LiveServer:
    """
    A Foxglove WebSocket server of raw CDR messages, one channel per topic.

    Listens on ``address``:``port`` (0: any free port; :attr:`port` says which) and names
    itself ``name`` to the clients; ``backlog_messages`` per client are buffered. Raises
    :class:`LiveServerError` if it cannot listen there. Thread-safe: the SDK calls the
    listener from its own threads.
    """

    def __init__(self, *, address: str = DEFAULT_ADDRESS, port: int = DEFAULT_PORT,
                 name: str = 'nv_live',
                 backlog_messages: int = DEFAULT_BACKLOG_MESSAGES) -> None:
        check_address(address)
        check_port(port)
        self.address = address
        self._lock = threading.Lock()
        self._context = foxglove.Context()
        self._channels: Dict[str, Any] = {}
        self._topics: Dict[int, str] = {}
        self._latched: Dict[str, Optional[Tuple[bytes, int]]] = {}
        self._schemas: Dict[str, Tuple[str, str]] = {}
        self._subscriptions: Set[Tuple[int, int]] = set()
        self.sent = 0
        self.healed = 0
        _watch_refusals()
        try:
            self._server = foxglove.start_server(
                name=name, host=address, port=port, server_listener=_Listener(self),
                context=self._context, message_backlog_size=backlog_messages)
        except RuntimeError as error:
            raise LiveServerError(f'cannot listen on {websocket_url(address, port)}: '
                                  f'{error}') from None
        self.port = self._server.port

    @property
    def url(self) -> str:
        """Return the server's ``ws://`` URL."""
        return websocket_url(self.address, self.port)

    @property
    def topics(self) -> Tuple[str, ...]:
        """Return the topics advertised, in order."""
        return tuple(self._channels)

    def advertise(self, topic: str, type_name: str, definition: str, *,
                  latched: bool = False) -> None:
        """
        Advertise ``topic`` of ``type_name`` (``pkg/msg/Type``) with its ``ros2msg`` text.

        ``latched``: keep its last message for clients that subscribe later. Advertising a
        topic twice does nothing.
        """
        if topic in self._channels:
            return
        with self._lock:
            self._schemas[topic] = (type_name, definition)
            if latched:
                self._latched[topic] = None
        self._open_channel(topic)

    def _open_channel(self, topic: str) -> None:
        type_name, definition = self._schemas[topic]
        schema = foxglove.Schema(name=type_name, encoding=SCHEMA_ENCODING,
                                 data=definition.encode('utf-8'))
        channel = foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING,
                                   context=self._context)
        with self._lock:
            self._channels[topic] = channel
            self._topics[channel.id()] = topic

    def heal(self) -> List[str]:
        """
        Advertise again, under a new id, each channel whose subscription the SDK refused.

        Returns their topics (the module's doc: the SDK's advertise race). The old channel is
        closed (the clients get ``unadvertise``), then the new one advertised. Call it from
        the thread that publishes.
        """
        with self._lock:
            topics = sorted({self._topics[i] for i in _REFUSALS.take() if i in self._topics})
        for topic in topics:
            old = self._channels[topic]
            with self._lock:
                del self._topics[old.id()]
            old.close()
            self._open_channel(topic)
            self.healed += 1
        return topics

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> bool:
        """Send the CDR ``data`` of ``topic`` to its subscribers; return whether any."""
        channel = self._channels[topic]
        if topic in self._latched:
            self._latched[topic] = (data, log_time_ns)
        if not channel.has_sinks():
            return False
        channel.log(data, log_time=log_time_ns)
        self.sent += 1
        return True

    def subscriptions(self) -> Tuple[int, int]:
        """Return (clients, subscriptions): clients that subscribe to at least one channel."""
        with self._lock:
            return len({client for client, _ in self._subscriptions}), len(self._subscriptions)

    def stop(self) -> None:
        """Stop the server (idempotent): the clients are disconnected."""
        self._server.stop()

    # -- the listener's callbacks (the SDK's threads) --------------------------------------
    def _on_subscribe(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            self._subscriptions.add((client_id, channel_id))
            topic = self._topics.get(channel_id)
            last = self._latched.get(topic) if topic is not None else None
        if last is not None:
            self._channels[topic].log(last[0], log_time=last[1])

    def _on_unsubscribe(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            self._subscriptions.discard((client_id, channel_id))
