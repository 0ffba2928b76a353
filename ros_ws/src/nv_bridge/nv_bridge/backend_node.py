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
What every backend node does the same way: answer programs, build the batch messages.

A backend node (the simulated backend, a hardware driver) judges each received program,
arms it on its backend, answers on ``program_status`` and keeps a tally of the rejections
(logged once per kind, counted on ``/diagnostics``): :class:`ProgramDesk`. Each batch becomes
a ``PhotonCounts`` message (and, for a simulated truth, a ``sensor_msgs/Temperature`` stamped
with the lab time of the batch midpoint): :func:`counts_msg`, :func:`true_temperature_msg`.
"""

from typing import Any, Callable, Dict

from nv_bridge.to_msg import (judge_program, lab_time_msg, photon_counts_to_msg,
                              program_status_to_msg, ProgramVerdict)
from nv_core.errors import NVCoreError
from nv_core.parameters import ZERO_CELSIUS_K
from nv_core.programs import PulseProgram
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from sensor_msgs.msg import Temperature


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
               accepted_reason: Callable[[], str]) -> ProgramStatus:
        """
        Return the ``ProgramStatus`` for ``msg`` (header stamp left to the caller).

        ``arm(program)`` arms a program that passed the message checks; an
        :class:`~nv_core.errors.NVCoreError` it raises (limits, rate, interlock, device
        checks) is a rejection, anything else a bug that propagates. ``accepted_reason()``
        is the reason of an accepted status (what the backend changed, or ``''``).
        """
        verdict = judge_program(msg)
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


def counts_msg(program: PulseProgram, batch: Any, *, instance_id: str, program_id: str,
               frame_id: str, stamp: Any) -> PhotonCounts:
    """Return the ``PhotonCounts`` of ``batch`` (a :class:`nv_core.simulation.Batch`)."""
    msg = photon_counts_to_msg(
        program, batch.histogram, batch_seq=batch.batch_seq, backend_instance_id=instance_id,
        lab_time_start_s=batch.lab_start_s, lab_time_end_s=batch.lab_end_s,
        program_id=program_id)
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
