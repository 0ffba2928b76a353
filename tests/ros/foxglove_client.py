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
A client of the Foxglove WebSocket protocol, for the tests and the benchmark of ``nv-live``.

The WebSocket itself is the ``websockets`` package's (its sync client, in a thread of its
own); this module speaks only the Foxglove protocol over it (the JSON ops ``serverInfo``,
``advertise``, ``unadvertise``, ``subscribe``, and the binary *message data* frame: opcode
0x01, uint32 subscription id, uint64 log time [ns], payload, little-endian). The CDR payloads
are decoded with ``rosbags`` from the schema the server advertises (``ros2msg`` text), never
with the ROS type itself: what the Foxglove app gets is what is checked.
"""

import json
import socket
import struct
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

#: The subprotocol of the Foxglove SDK's server.
SUBPROTOCOL = 'foxglove.sdk.v1'
#: Opcode of a server's binary *message data* frame, and its header (after the opcode).
MESSAGE_DATA = 0x01
_HEADER = struct.Struct('<IQ')


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that is free now (the OS's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def connect_when_listening(url: str, timeout: float) -> Any:
    """Open the WebSocket to ``url`` once the server listens (retried until ``timeout``)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            # legacy=True: the connection itself (closed by FoxgloveClient.close), not a
            # context manager (websockets 17 warns about the former use without it).
            return connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5,
                           max_size=None, legacy=True)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class FoxgloveClient:
    """
    Connected to a Foxglove WebSocket server; subscribes to every channel it advertises.

    ``topics``: subscribe only to these (default: all). Received messages collect per topic
    as ``(log_time_ns, payload)`` in :attr:`received`; :meth:`decode` turns a payload into a
    rosbags message with the channel's advertised schema.
    """

    def __init__(self, url: str, *, topics: Optional[List[str]] = None,
                 timeout: float = 20.0) -> None:
        self.url = url
        self._wanted = None if topics is None else set(topics)
        self._lock = threading.Lock()
        self.server_info: Dict[str, Any] = {}
        self.channels: Dict[int, Dict[str, Any]] = {}      # channel id -> advertisement
        self._subscriptions: Dict[int, int] = {}           # subscription id -> channel id
        self.received: Dict[str, List[Tuple[int, bytes]]] = {}
        self._stores: Dict[str, Any] = {}
        self.error: Optional[BaseException] = None
        self._ws = connect_when_listening(url, timeout)
        self.subprotocol = self._ws.subprotocol
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    # -- the protocol ------------------------------------------------------------------------
    def _read(self) -> None:
        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                elif frame and frame[0] == MESSAGE_DATA:
                    subscription, log_time = _HEADER.unpack_from(frame, 1)
                    with self._lock:
                        channel = self.channels.get(self._subscriptions.get(subscription))
                        if channel is not None:
                            self.received.setdefault(channel['topic'], []).append(
                                (log_time, bytes(frame[1 + _HEADER.size:])))
        except ConnectionClosed:
            pass
        except BaseException as error:             # noqa: B902 (reported to the test)
            self.error = error

    def _on_json(self, message: Dict[str, Any]) -> None:
        op = message.get('op')
        if op == 'serverInfo':
            self.server_info = message
        elif op == 'advertise':
            wanted = []
            with self._lock:
                for channel in message['channels']:
                    self.channels[channel['id']] = channel
                    if self._wanted is None or channel['topic'] in self._wanted:
                        subscription = len(self._subscriptions) + 1
                        self._subscriptions[subscription] = channel['id']
                        wanted.append({'id': subscription, 'channelId': channel['id']})
            if wanted:
                self._ws.send(json.dumps({'op': 'subscribe', 'subscriptions': wanted}))
        elif op == 'unadvertise':
            with self._lock:
                for channel_id in message.get('channelIds', ()):
                    self.channels.pop(channel_id, None)

    # -- for the tests -----------------------------------------------------------------------
    def advertised(self) -> Dict[str, Dict[str, Any]]:
        """Return the advertised channels by topic."""
        with self._lock:
            return {c['topic']: dict(c) for c in self.channels.values()}

    def messages(self, topic: str) -> List[Tuple[int, bytes]]:
        """Return a copy of the ``(log_time_ns, payload)`` received on ``topic``."""
        with self._lock:
            return list(self.received.get(topic, ()))

    def count(self, topic: str) -> int:
        """Return the number of messages received on ``topic``."""
        with self._lock:
            return len(self.received.get(topic, ()))

    def wait_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Wait until ``condition()`` holds; fail after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            if self.error is not None:
                raise AssertionError(f'the client failed: {self.error!r}')
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what} '
                                     f'(advertised {sorted(self.advertised())}, received '
                                     f'{ {t: self.count(t) for t in self.received} })')
            time.sleep(0.02)

    def decode(self, topic: str, payload: bytes) -> Any:
        """Return ``payload`` of ``topic`` decoded with its advertised ``ros2msg`` schema."""
        channel = self.advertised()[topic]
        assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
        name = channel['schemaName']
        store = self._stores.get(name)
        if store is None:
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(channel['schema'], name))
            self._stores[name] = store
        return store.deserialize_cdr(payload, name)

    def close(self) -> None:
        """Close the connection and wait for the reading thread."""
        self._ws.close()
        self._thread.join(timeout=5.0)
