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
A subscription whose callback gets, with each message, the GID of the publisher that sent it.

rmw gives every taken message the GID of its publisher (``rmw_message_info_t.publisher_gid``),
but rclpy in Jazzy leaves it out of the ``MessageInfo`` it passes to a callback (it has the
timestamps and sequence numbers only: ros2/rclpy#1465). :class:`GidSubscription` therefore
takes the messages itself, with ``rcl_take_serialized_message`` through ``ctypes`` (the
library rclpy has already loaded), and deserialises them with ``rclpy.serialization``:

- the node creates an ordinary rclpy subscription (so QoS, matching, the graph and
  ``ros2 topic info`` are as for any other), in a callback group the executor never runs,
  and it is then taken off the node's list of subscriptions (``Node.subscriptions``): the
  events executor (:func:`nv_bridge.node_runtime.make_executor`) would otherwise take its
  messages itself, whatever its callback group; it is destroyed with
  :meth:`GidSubscription.destroy`, or else with the object;
- a :class:`rclpy.waitable.Waitable` puts that subscription in the executor's wait set, takes
  each message with its GID when it is ready, and calls ``callback(msg, gid)`` in the
  executor's thread, like any subscription callback (so a single-threaded executor still
  runs one callback at a time);
- without a callback the subscription is not waited on: its owner takes messages when it
  wants them (:meth:`GidSubscription.latest`, e.g. from a timer, with a keep-last-1 QoS: a
  look at the newest message of a fast topic costs nothing per message in Python);
- with ``raw=True`` the messages are not deserialised: ``callback(data, info)`` gets the CDR
  bytes and a dict of the message info (``source_timestamp``, ``received_timestamp`` [ns],
  ``publisher_gid``), as an rclpy ``raw`` subscription with a two-argument callback does, but
  up to :data:`TAKE_BATCH` messages are taken per wake-up of the executor instead of one (the
  recorder: the executor's per-message cost, not the take, bounds a raw subscription's rate);
- with ``track_lost=True`` the middleware's count of lost messages is read when asked
  (:meth:`GidSubscription.take_lost`: polled, no event callback). The recorder polls: in
  rclpy's events executor a message-lost event callback can deadlock (seen at 2,000+
  batches/s: the executor's thread blocked in ``DataReaderImpl::get_sample_lost_status`` of
  Fast DDS 2.14 inside the event's ``take_data``, the recorder never stopping); a poll from a
  timer registers nothing with the middleware's listener.

The ``ctypes`` structures mirror ``rmw/types.h`` of Jazzy (``RMW_GID_STORAGE_SIZE`` = 16).
When rclpy's ``MessageInfo`` carries ``publisher_gid`` (newer distributions), a plain
subscription with a ``(msg, info)`` callback replaces this module.
"""

import ctypes
from typing import Any, Callable, Optional

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import QoSSubscriptionEventType, SubscriptionEventCallbacks
from rclpy.event_handler import UnsupportedEventTypeError
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.waitable import NumberOfEntities, Waitable

#: ``RMW_GID_STORAGE_SIZE`` of Jazzy's rmw.
GID_SIZE = 16
#: ``RCL_RET_OK`` and ``RCL_RET_SUBSCRIPTION_TAKE_FAILED`` (nothing to take).
_RET_OK, _RET_TAKE_FAILED = 0, 401
#: Most messages taken per wake-up (the executor serves timers in between): as many as the
#: recorder's subscriptions hold (keep last 1000), so one wake-up empties one. The events
#: executor does not hand a waitable that still holds messages over again until a new one
#: arrives: with 100, a burst of 1000 batches/s (``time_scale`` 0) left messages behind and
#: the recorder's bag held 80 % of the batches; with 1000, 90-99 % (bench (s)).
TAKE_BATCH = 1000
#: Capacity of the reused serialisation buffer [bytes] (rmw grows it for a larger message).
BUFFER_BYTES = 4096
#: A buffer grown beyond this by a large message is shrunk back after it [bytes].
SHRINK_ABOVE_BYTES = 1 << 20


class GidError(RuntimeError):
    """The publisher GID of a message could not be read (rcl or its libraries failed)."""


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):
    # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    # rmw_message_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


_LIBRARIES: Optional[Any] = None


def _libraries() -> Any:
    """Return (librcl, librcutils) with the prototypes set (loaded once)."""
    global _LIBRARIES
    if _LIBRARIES is None:
        try:
            rcl = ctypes.CDLL('librcl.so')
            rcutils = ctypes.CDLL('librcutils.so')
        except OSError as error:
            raise GidError(f'cannot load rcl for the publisher GID: {error}') from None
        rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
            ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_SerializedMessage), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_SerializedMessage)]
        rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_resize.argtypes = [ctypes.POINTER(_SerializedMessage),
                                                       ctypes.c_size_t]
        rcutils.rcutils_uint8_array_resize.restype = ctypes.c_int
        _LIBRARIES = (rcl, rcutils)
    return _LIBRARIES


class _NeverCallbackGroup(CallbackGroup):
    """A callback group the executor never runs: the waitable takes its messages."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class GidSubscription(Waitable):
    """
    Subscribe ``node`` to ``topic``; call ``callback(msg, gid)`` for each message.

    ``gid`` is the sending publisher's GID (``bytes``, :data:`GID_SIZE` long), the same value
    as ``endpoint_gid`` of that publisher in ``node.get_publishers_info_by_topic(topic)``.
    With ``callback`` None nothing is called: the owner takes messages with :meth:`take` or
    :meth:`latest`. :attr:`subscription` is the rclpy subscription (its ``topic_name``,
    counts, QoS).
    """

    def __init__(self, node: Node, msg_type: Any, topic: str,
                 callback: Optional[Callable[[Any, Any], None]], qos: QoSProfile, *,
                 raw: bool = False, track_lost: bool = False) -> None:
        super().__init__(node.default_callback_group)
        self._rcl, self._rcutils = _libraries()
        self._msg_type = msg_type
        self._callback = callback
        self._raw = raw
        self.subscription = node.create_subscription(
            msg_type, topic, self._never_called, qos, callback_group=_NeverCallbackGroup(),
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        # Not the node's to run (an events executor runs every subscription of the node's
        # list): this object takes its messages and destroys it.
        listed = getattr(node, '_subscriptions', None)
        if listed is not None and self.subscription in listed:
            listed.remove(self.subscription)
        self._lost_event: Optional[Any] = None
        if track_lost:
            try:
                with self.subscription.handle:
                    self._lost_event = _rclpy.EventHandle(
                        self.subscription.handle,
                        QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)
            except UnsupportedEventTypeError:
                pass                # the middleware cannot tell: take_lost() is 0
        self._buffer = _SerializedMessage()
        allocator = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._buffer), BUFFER_BYTES,
                                                  ctypes.byref(allocator)) != _RET_OK:
            raise GidError('cannot allocate the buffer of serialised messages')
        self._index: Optional[int] = None
        self._ready = False
        if callback is not None:
            node.add_waitable(self)

    @staticmethod
    def _never_called(msg: Any) -> None:      # pragma: no cover (its group never runs)
        raise AssertionError('GidSubscription: the executor ran the inner subscription')

    # -- the Waitable interface (called by the executor) ------------------------------------
    def __enter__(self) -> None:
        self.subscription.handle.__enter__()

    def __exit__(self, *exc: Any) -> None:
        self.subscription.handle.__exit__(*exc)

    def get_num_entities(self) -> NumberOfEntities:
        """Return one subscription."""
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        """Add the inner subscription to the executor's wait set."""
        self._index = wait_set.add_subscription(self.subscription.handle)

    def is_ready(self, wait_set: Any) -> bool:
        """Return whether the inner subscription has data."""
        if self._index is not None and wait_set.is_ready('subscription', self._index):
            self._ready = True
        return self._ready

    def take_data(self) -> Any:
        """Take up to :data:`TAKE_BATCH` messages with their publishers' GIDs."""
        if not self._ready:
            return None
        self._ready = False
        taken = []
        for _ in range(TAKE_BATCH):
            item = self.take()
            if item is None:
                break
            taken.append(item)
        return taken

    async def execute(self, taken_data: Any) -> None:
        """Call the callback for each message taken."""
        for msg, gid in taken_data or ():
            self._callback(msg, gid)

    # -- taking ------------------------------------------------------------------------------
    def take(self) -> Optional[Any]:
        """Return ``(msg, gid)`` (raw: ``(data, info)``) of the next message, or None."""
        info = _MessageInfo()
        with self.subscription.handle:
            ret = self._rcl.rcl_take_serialized_message(
                self.subscription.handle.pointer, ctypes.byref(self._buffer),
                ctypes.byref(info), None)
        if ret == _RET_TAKE_FAILED:
            return None
        if ret != _RET_OK:
            raise GidError(f'rcl_take_serialized_message failed on '
                           f'{self.subscription.topic_name} (rcl error {ret})')
        data = ctypes.string_at(self._buffer.buffer, self._buffer.buffer_length)
        if self._buffer.buffer_capacity > SHRINK_ABOVE_BYTES:
            # Give a large message's memory back (best effort: kept if the resize fails).
            self._rcutils.rcutils_uint8_array_resize(ctypes.byref(self._buffer), BUFFER_BYTES)
        if self._raw:
            return data, {'source_timestamp': info.source_timestamp,
                          'received_timestamp': info.received_timestamp,
                          'publisher_gid': bytes(info.publisher_gid.data)}
        return (deserialize_message(data, self._msg_type),
                bytes(info.publisher_gid.data))

    def take_lost(self) -> int:
        """Return the messages lost since the last call (0 where the middleware cannot tell)."""
        if self._lost_event is None:
            return 0
        with self._lost_event:
            info = self._lost_event.take_event()
        return int(getattr(info, 'total_count_change', 0) or 0) if info is not None else 0

    def latest(self) -> Optional[Any]:
        """Take every message there is; return ``(msg, gid)`` of the newest, or None."""
        newest = None
        while True:
            item = self.take()
            if item is None:
                return newest
            newest = item

    def destroy(self, node: Node) -> None:
        """Remove the waitable and the subscription from ``node``; free the buffer."""
        if self._callback is not None:
            node.remove_waitable(self)
        if self._lost_event is not None:
            self._lost_event.destroy_when_not_in_use()
            self._lost_event = None
        self.subscription.destroy()
        if self._buffer.buffer_capacity:
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buffer))
