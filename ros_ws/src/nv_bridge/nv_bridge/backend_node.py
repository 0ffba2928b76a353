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
What every backend node does the same way: receive, judge and answer programs; batch messages.

A backend node (the simulated backend, a hardware driver) receives programs with their
senders and runs only those of its ``program_sources`` (:class:`ProgramReceiver`; the rules in
:mod:`nv_bridge.program_sources`), judges each program, arms it on its backend, answers on
``program_status`` and keeps a tally of the rejections (logged once per kind, counted on
``/diagnostics``): :class:`ProgramDesk`. Each batch becomes
a ``PhotonCounts`` message (and, for a simulated truth, a ``sensor_msgs/Temperature`` stamped
with the lab time of the batch midpoint): :func:`counts_msg`, :func:`true_temperature_msg`.
"""

from collections import deque
import time
from typing import Any, Callable, Deque, Dict, Optional, Tuple

from nv_bridge.program_sources import ProgramSources, sender_of
from nv_bridge.publisher_gid import GidSubscription
from nv_bridge.qos import PROGRAM_SUBSCRIPTION_QOS
from nv_bridge.to_msg import (judge_program, lab_time_msg, photon_counts_to_msg,
                              program_status_to_msg, program_to_msg, ProgramVerdict)
from nv_core.errors import FieldError, NVCoreError
from nv_core.parameters import ZERO_CELSIUS_K
from nv_core.programs import PulseProgram
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rclpy.node import Node
from sensor_msgs.msg import Temperature

#: The field of a program rejected for the backend's state, not the program's (a managed
#: backend that is not active: ``ProgramStatus.field``); the sequencer does not fall back.
BACKEND_STATE_FIELD = 'backend_state'
#: Longest wait for the ROS graph to name the sender of a program [s] (start-up: the latched
#: program of the sequencer can arrive before the graph knows the sequencer's node).
SOURCE_WAIT_S = 2.0
#: Period of the look at the graph while a program waits for its sender's name [s].
SOURCE_RECHECK_S = 0.05
#: Most publisher GIDs whose node names are remembered.
SENDERS_MEMO_SIZE = 256

#: ``on_program(msg, source_error)``: source_error None for a trusted sender.
ProgramCallback = Callable[[Any, Optional[FieldError]], None]


class ProgramReceiver:
    """
    Receive programs on ``topic`` (latched), each with its sender judged by ``sources``.

    The sender of a program is the node of the publisher that sent it: its GID (taken with the
    message, :class:`nv_bridge.publisher_gid.GidSubscription`) looked up in the graph's
    publishers of the topic (``node.get_publishers_info_by_topic``), remembered per GID. Each
    program goes to ``on_program(msg, source_error)`` in the order received: ``source_error``
    is None for a trusted sender, else the rejection (field ``source``, naming the sender).
    A program whose sender the graph does not name yet (discovery still under way, e.g. the
    sequencer's latched program reaching a backend that has just started) waits, and the
    programs after it with it, until the graph names it or :data:`SOURCE_WAIT_S` has passed
    (then it is rejected as from an unnamed publisher); the graph is looked at again every
    :data:`SOURCE_RECHECK_S`. With ``['*']`` no sender is looked up.
    """

    def __init__(self, node: Node, sources: ProgramSources, on_program: ProgramCallback, *,
                 topic: str = 'program', wait_s: float = SOURCE_WAIT_S) -> None:
        self._node = node
        self.sources = sources
        self._on_program = on_program
        self._wait_s = wait_s
        self._gids = GidSubscription(node, PulseProgramMsg, topic, self._received,
                                     PROGRAM_SUBSCRIPTION_QOS)
        #: The rclpy subscription (``topic_name``, ``get_publisher_count()``).
        self.subscription = self._gids.subscription
        self._senders: Dict[bytes, str] = {}
        self._waiting: Deque[Tuple[Any, bytes, float]] = deque()
        self._timer = node.create_timer(SOURCE_RECHECK_S, self._drain)
        self._timer.cancel()

    def sender(self, gid: bytes) -> Optional[str]:
        """Return the fully qualified name of the node of publisher ``gid`` (None: unknown)."""
        name = self._senders.get(gid)
        if name is None:
            endpoints = self._node.get_publishers_info_by_topic(self.subscription.topic_name)
            name = sender_of(gid, endpoints)
            if name is not None:
                if len(self._senders) >= SENDERS_MEMO_SIZE:
                    self._senders.clear()
                self._senders[gid] = name
        return name

    def _received(self, msg: Any, gid: bytes) -> None:
        if self.sources.any_sender:
            self._on_program(msg, None)
            return
        self._waiting.append((msg, gid, time.monotonic()))
        self._drain()

    def _drain(self) -> None:
        while self._waiting:
            msg, gid, since = self._waiting[0]
            sender = self.sender(gid)
            waited_s = time.monotonic() - since
            if sender is None and waited_s < self._wait_s:
                if self._timer.is_canceled():
                    self._timer.reset()
                return
            self._waiting.popleft()
            if waited_s >= SOURCE_RECHECK_S:
                self._node.get_logger().info(
                    f'program {msg.program_id!r} waited {waited_s:.2f} s for the graph to name '
                    f'its sender: {sender or "not named"}')
            trusted = self.sources.trusts(sender)
            self._on_program(msg, None if trusted
                             else self.sources.refusal(sender, gid, waited_s))
        self._timer.cancel()


class ProgramDesk:
    """
    Judge, arm and answer received programs; tally what was accepted and rejected.

    ``logger`` is the node's logger: an accepted program is logged at INFO, the first
    rejection of each kind (the error's field, or its type) at WARN; later ones of that kind
    are only counted (:meth:`tally`).
    """

    def __init__(self, logger: Any) -> None:
        self._logger = logger
        self.accepted = 0
        self.rejected = 0
        self.kinds: Dict[str, int] = {}

    def answer(self, msg: Any, arm: Callable[[PulseProgram], Any],
               accepted_reason: Callable[[], str],
               source_error: Optional[NVCoreError] = None) -> ProgramStatus:
        """
        Return the ``ProgramStatus`` for ``msg`` (header stamp left to the caller).

        ``source_error`` (from :class:`ProgramReceiver`: an untrusted sender) rejects the
        program before anything else is looked at, so a foreign program uses none of the
        backend's program rate. ``arm(program)`` arms a program that passed the message
        checks; an :class:`~nv_core.errors.NVCoreError` it raises (limits, rate, interlock,
        device checks) is a rejection, anything else a bug that propagates.
        ``accepted_reason()`` is the reason of an accepted status (what the backend changed,
        or ``''``).
        """
        verdict = (judge_program(msg) if source_error is None
                   else ProgramVerdict(None, source_error))
        if verdict.accepted:
            try:
                arm(verdict.program)
            except NVCoreError as error:
                verdict = ProgramVerdict(None, error)
        status = program_status_to_msg(msg, verdict)
        if verdict.accepted:
            status.reason = accepted_reason()
            self.accepted += 1
            self._logger.info(f'accepted program {msg.program_id!r}'
                              + (f': {status.reason}' if status.reason else ''))
        else:
            self.rejected += 1
            kind = str(getattr(verdict.error, 'field', '')) or type(verdict.error).__name__
            seen = self.kinds.get(kind, 0)
            self.kinds[kind] = seen + 1
            if not seen:
                self._logger.warning(
                    f'rejected program {msg.program_id!r}: {verdict.error} (further '
                    f'rejections for {kind!r} are counted on /diagnostics, not logged)')
        return status

    def tally(self) -> str:
        """Return ``'N programs accepted, M rejected (field: n, ...)'`` for ``/diagnostics``."""
        kinds = ', '.join(f'{k}: {n}' for k, n in sorted(self.kinds.items()))
        return (f'{self.accepted} programs accepted, {self.rejected} rejected'
                + (f' ({kinds})' if kinds else ''))


#: The embedded program message of the last (program, program_id) of :func:`counts_msg`.
_LAST_PROGRAM_MSG: Dict[Tuple[str, str], PulseProgramMsg] = {}


def counts_msg(program: PulseProgram, batch: Any, *, instance_id: str, program_id: str,
               frame_id: str, stamp: Any, out: Optional[PhotonCounts] = None) -> PhotonCounts:
    """
    Return the ``PhotonCounts`` of ``batch`` (a :class:`nv_core.simulation.Batch`).

    ``out``: a message to fill instead of a new one (a backend reuses one for all its
    batches: ``publish`` serialises it at once, and a new message costs three nested message
    constructions, ~40 us here).
    """
    key = (program.content_hash(), program_id)
    program_msg = _LAST_PROGRAM_MSG.get(key)
    if program_msg is None:          # a new program: its message once, for all its batches
        program_msg = program_to_msg(program, program_id=program_id)
        _LAST_PROGRAM_MSG.clear()
        _LAST_PROGRAM_MSG[key] = program_msg
    msg = photon_counts_to_msg(
        program, batch.histogram, batch_seq=batch.batch_seq, backend_instance_id=instance_id,
        lab_time_start_s=batch.lab_start_s, lab_time_end_s=batch.lab_end_s,
        program_id=program_id, program_msg=program_msg, msg=out)
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def true_temperature_msg(batch: Any, temperature_k: float, frame_id: str) -> Temperature:
    """Return the simulated truth of ``batch`` [K -> C], stamped at its lab-time midpoint."""
    msg = Temperature()
    msg.header.stamp = lab_time_msg(0.5 * (batch.lab_start_s + batch.lab_end_s))
    msg.header.frame_id = frame_id
    msg.temperature = temperature_k - ZERO_CELSIUS_K
    return msg
