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
Conversions between nv_core values, plain dicts and the five ``nv_msgs_py`` message types.

The one place where the suite's values meet their wire form; every node uses it, and so would a
hardware driver speaking the same topics. Message -> dict (and the validation of a received
program or batch) is duck-typed and ROS-free: it lives in :mod:`nv_bridge.from_msg` (imported
by the MCAP replay without rclpy). This module holds the direction that needs the message
classes: dict or nv_core value -> message.

In a ``PulseProgram`` message the angles are stored column-wise, as three float64 arrays
``alpha_rad``, ``beta_rad`` and ``gamma_rad`` of length ``depth + 1``: ``euler_rad[k] ==
[alpha_rad[k], beta_rad[k], gamma_rad[k]]``. The dict -> message functions check types and
shapes only; a received program is validated by :func:`program_from_msg` (the wire rules of
:data:`nv_bridge.from_msg.UNSET_IF_ZERO`, then nv_core's).
"""

import array
from typing import Any, Callable, Dict, Mapping, NamedTuple, Optional

from builtin_interfaces.msg import Time as TimeMsg
import numpy as np

from nv_bridge.from_msg import (
    ANGLE_COLUMNS, ConversionError, FISHER_DIAGNOSTICS, MESSAGE_FIELDS, PHOTON_COUNTS,
    program_from_msg, PROGRAM_STATUS, ProgramConversionError, PULSE_PROGRAM, read_value,
    TEMPERATURE_ESTIMATE)
from nv_core.errors import NVCoreError
from nv_core.photons import validate_histogram
from nv_core.programs import PROGRAM_FIELDS, PulseProgram
from nv_msgs_py.msg import (FisherDiagnostics, PhotonCounts, ProgramStatus,
                            TemperatureEstimate)
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg

_NS_PER_S = 10 ** 9
_INT32_RANGE = (-2 ** 31, 2 ** 31 - 1)


def lab_time_msg(lab_s: float) -> TimeMsg:
    """
    Return lab time ``lab_s`` [s] as a ``builtin_interfaces/msg/Time``, rounded to the ns.

    The nodes stamp what they publish about a batch with its lab time (the experiment clock
    from its start), not the wall clock, so that a run at any ``time_scale`` reads the same.
    """
    ns = int(round(float(lab_s) * _NS_PER_S))
    return TimeMsg(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S)


#: Message class of each type name of :data:`nv_bridge.from_msg.MESSAGE_FIELDS`.
MESSAGE_CLASSES = {
    PULSE_PROGRAM: PulseProgramMsg,
    PHOTON_COUNTS: PhotonCounts,
    TEMPERATURE_ESTIMATE: TemperatureEstimate,
    FISHER_DIAGNOSTICS: FisherDiagnostics,
    PROGRAM_STATUS: ProgramStatus,
}


def _check_keys(data: Mapping[str, Any], expected, error: type = ConversionError) -> None:
    if not isinstance(data, Mapping):
        raise error('message', f'expected a mapping, got {type(data).__name__}')
    missing = [key for key in expected if key not in data]
    if missing:
        raise error(missing[0], 'required field is missing')
    unknown = sorted(set(data) - set(expected))
    if unknown:
        raise error(unknown[0], f'unknown field (expected {list(expected)})')


def header_from_dict(data: Mapping[str, Any], header: Any) -> Any:
    """Fill a std_msgs Header in place from ``{'stamp_ns': ..., 'frame_id': ...}``."""
    _check_keys(data, ('stamp_ns', 'frame_id'))
    stamp_ns = data['stamp_ns']
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)):
        raise ConversionError('header', f'stamp_ns: expected an integer, got {stamp_ns!r}')
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    if not _INT32_RANGE[0] <= sec <= _INT32_RANGE[1]:
        raise ConversionError('header', f'stamp_ns: {stamp_ns} is out of the int32 seconds '
                                        'of builtin_interfaces/Time')
    header.stamp.sec = sec
    header.stamp.nanosec = nanosec
    header.frame_id = read_value('header', data['frame_id'], 'string')
    return header


def _fill(msg: Any, type_name: str, data: Mapping[str, Any]) -> Any:
    fields = MESSAGE_FIELDS[type_name]
    _check_keys(data, [name for name, _ in fields])
    for name, kind in fields:
        if kind == 'std_msgs/Header':
            header_from_dict(data[name], msg.header)
        elif kind == 'nv_msgs_py/PulseProgram':
            pulse_program_dict_to_msg(data[name], msg=getattr(msg, name))
        else:
            setattr(msg, name, read_value(name, data[name], kind))
    return msg


# ------------------------------------------------------------------------- programs
def program_dict_to_msg(program: Mapping[str, Any], *, program_id: str = '',
                        content_hash: str = '',
                        msg: Optional[PulseProgramMsg] = None) -> PulseProgramMsg:
    """
    Fill a ``PulseProgram`` message from the plain-dict form of a program.

    Parameters
    ----------
    program : mapping
        The plain-dict form: all keys of :data:`nv_core.programs.PROGRAM_FIELDS`, no others.
    program_id : str
        Label given by the issuing node.
    content_hash : str
        Hex SHA-256 of the program's canonical JSON (see :func:`program_to_msg`).
    msg : PulseProgram message, optional
        Message to fill in place (e.g. the ``program`` field of a ``PhotonCounts``).

    Returns
    -------
    PulseProgram message
        ``msg`` if given, else a new message; its header is left untouched.

    Raises
    ------
    ProgramConversionError
        If a key is missing or unknown, or a value has the wrong type or shape.

    """
    error = ProgramConversionError
    _check_keys(program, PROGRAM_FIELDS, error)
    read_value('protocol', program['protocol'], 'string', error)   # checked in field order
    depth = read_value('depth', program['depth'], 'uint32', error)
    rows = program['euler_rad']
    if isinstance(rows, (str, bytes)) or not hasattr(rows, '__len__') or len(rows) != depth + 1:
        raise error('euler_rad', f'expected depth + 1 = {depth + 1} rows, got {rows!r}')
    for k, row in enumerate(rows):
        if isinstance(row, (str, bytes)) or not hasattr(row, '__len__') or len(row) != 3:
            raise error('euler_rad', f'row {k} must be [alpha, beta, gamma], got {row!r}')
    values = dict(program)
    for column, name in enumerate(ANGLE_COLUMNS):
        values[name] = [read_value(f'euler_rad[{k}][{column}]', row[column], 'double', error)
                        for k, row in enumerate(rows)]
    checked = {name: read_value(name, values[name], kind, error)
               for name, kind in MESSAGE_FIELDS[PULSE_PROGRAM][3:]}
    if msg is None:
        msg = PulseProgramMsg()
    msg.program_id = read_value('program_id', program_id, 'string')
    msg.content_hash = read_value('content_hash', content_hash, 'string')
    for name, value in checked.items():
        setattr(msg, name, value)
    return msg


def pulse_program_dict_to_msg(data: Mapping[str, Any], *,
                              msg: Optional[PulseProgramMsg] = None) -> PulseProgramMsg:
    """Message of the dict form of :func:`nv_bridge.from_msg.pulse_program_msg_to_dict`."""
    _check_keys(data, ('header', 'program_id', 'content_hash', 'program'))
    msg = program_dict_to_msg(data['program'], program_id=data['program_id'],
                              content_hash=data['content_hash'], msg=msg)
    header_from_dict(data['header'], msg.header)
    return msg


def program_to_msg(program: PulseProgram, *, program_id: str = '',
                   msg: Optional[PulseProgramMsg] = None) -> PulseProgramMsg:
    """Message of an ``nv_core.programs.PulseProgram``, with its content hash filled in."""
    return program_dict_to_msg(program.to_dict(), program_id=program_id,
                               content_hash=program.content_hash(), msg=msg)


class ProgramVerdict(NamedTuple):
    """A received program judged: the program if valid, else the suite's error naming why."""

    program: Optional[PulseProgram]
    error: Optional[NVCoreError]

    @property
    def accepted(self) -> bool:
        """Return True if the program is valid."""
        return self.error is None


def judge_program(msg: Any, **options: Any) -> ProgramVerdict:
    """
    Validate a received program; the suite's own errors become a rejection.

    Only :class:`nv_core.errors.NVCoreError` (and so every conversion error) counts as a
    rejection: any other exception is a bug and propagates, so that it is never reported to
    the sender as "program rejected". ``options`` go to :func:`program_from_msg`.
    """
    try:
        return ProgramVerdict(program_from_msg(msg, **options), None)
    except NVCoreError as error:
        return ProgramVerdict(None, error)


def program_status_to_msg(program_msg: Any, verdict: ProgramVerdict,
                          msg: Optional[ProgramStatus] = None) -> ProgramStatus:
    """
    Return the ``ProgramStatus`` answering ``program_msg`` (header stamp left to the caller).

    ``field`` is the error's ``field`` attribute (``nv_core.errors.FieldError``), never parsed
    from the message text; ``reason`` is the error's text.
    """
    msg = ProgramStatus() if msg is None else msg
    msg.program_id = str(program_msg.program_id)
    msg.content_hash = str(program_msg.content_hash)
    msg.header.frame_id = str(program_msg.header.frame_id)
    msg.accepted = verdict.accepted
    msg.field = '' if verdict.accepted else str(getattr(verdict.error, 'field', ''))
    msg.reason = '' if verdict.accepted else str(verdict.error)
    return msg


# ------------------------------------------------------------------------- other messages
def photon_counts_dict_to_msg(data: Mapping[str, Any], *,
                              msg: Optional[PhotonCounts] = None) -> PhotonCounts:
    """Message of the dict form of :func:`nv_bridge.from_msg.photon_counts_msg_to_dict`."""
    return _fill(PhotonCounts() if msg is None else msg, PHOTON_COUNTS, data)


def temperature_estimate_dict_to_msg(data: Mapping[str, Any], *,
                                     msg: Optional[TemperatureEstimate] = None
                                     ) -> TemperatureEstimate:
    """Message of the dict form of :func:`nv_bridge.from_msg.temperature_estimate_msg_to_dict`."""
    return _fill(TemperatureEstimate() if msg is None else msg, TEMPERATURE_ESTIMATE, data)


def fisher_diagnostics_dict_to_msg(data: Mapping[str, Any], *,
                                   msg: Optional[FisherDiagnostics] = None
                                   ) -> FisherDiagnostics:
    """Message of the dict form of :func:`nv_bridge.from_msg.fisher_diagnostics_msg_to_dict`."""
    return _fill(FisherDiagnostics() if msg is None else msg, FISHER_DIAGNOSTICS, data)


def program_status_dict_to_msg(data: Mapping[str, Any], *,
                               msg: Optional[ProgramStatus] = None) -> ProgramStatus:
    """Message of the dict form of :func:`nv_bridge.from_msg.program_status_msg_to_dict`."""
    return _fill(ProgramStatus() if msg is None else msg, PROGRAM_STATUS, data)


#: dict -> msg conversion of each message type, by type name (inverse of ``MSG_TO_DICT``).
DICT_TO_MSG: Dict[str, Callable[..., Any]] = {
    PULSE_PROGRAM: pulse_program_dict_to_msg,
    PHOTON_COUNTS: photon_counts_dict_to_msg,
    TEMPERATURE_ESTIMATE: temperature_estimate_dict_to_msg,
    FISHER_DIAGNOSTICS: fisher_diagnostics_dict_to_msg,
    PROGRAM_STATUS: program_status_dict_to_msg,
}


def dict_to_msg(type_name: str, data: Mapping[str, Any]) -> Any:
    """Message of the suite's type ``type_name`` from its dict form."""
    try:
        convert = DICT_TO_MSG[type_name]
    except KeyError:
        raise ConversionError('type', f'expected one of {sorted(DICT_TO_MSG)}, '
                                      f'got {type_name!r}') from None
    return convert(data)


def photon_counts_to_msg(program: PulseProgram, histogram: Any, *, batch_seq: int,
                         backend_instance_id: str = '',
                         lab_time_start_s: float = 0.0, lab_time_end_s: float = 0.0,
                         program_id: str = '',
                         msg: Optional[PhotonCounts] = None,
                         program_msg: Optional[PulseProgramMsg] = None) -> PhotonCounts:
    """
    Return the ``PhotonCounts`` message of a histogram of photons per shot of ``program``.

    ``shots`` and ``total_photons`` are computed from the histogram (validated by
    :func:`nv_core.photons.validate_histogram`); the header is left to the caller.
    ``program_msg``: the message of ``program`` (and ``program_id``) made before by
    :func:`program_to_msg`, embedded as it is (a backend makes it once per program, not once
    per batch; it must not be changed afterwards).
    """
    hist = validate_histogram(histogram)
    msg = PhotonCounts() if msg is None else msg
    if program_msg is None:
        program_to_msg(program, program_id=program_id, msg=msg.program)
    else:
        msg.program = program_msg
    msg.backend_instance_id = read_value('backend_instance_id', backend_instance_id, 'string')
    msg.batch_seq = read_value('batch_seq', batch_seq, 'uint64')
    counts = array.array('Q')
    counts.frombytes(np.ascontiguousarray(hist, dtype='=u8').tobytes())
    msg.count_histogram = counts
    msg.shots = int(hist.sum())
    msg.total_photons = int(np.dot(np.arange(hist.size, dtype=np.int64), hist))
    msg.lab_time_start_s = read_value('lab_time_start_s', lab_time_start_s, 'double')
    msg.lab_time_end_s = read_value('lab_time_end_s', lab_time_end_s, 'double')
    return msg


#: The fields of a ``TemperatureEstimate`` taken from a posterior summary, by name.
ESTIMATE_FIELDS = ('mean_k', 'std_k', 'mode_k', 'modes', 'main_mode_probability',
                   'credible_level', 'credible_low_k', 'credible_high_k', 'outer_low_k',
                   'outer_high_k', 'shots_used', 'lab_time_used_s', 'content_hash')


def estimate_to_msg(summary: Any, msg: Optional[TemperatureEstimate] = None
                    ) -> TemperatureEstimate:
    """
    Return the ``TemperatureEstimate`` of a posterior summary (the header left to the caller).

    ``summary`` is a :class:`nv_core.inference.PosteriorSummary` (or any object with its
    fields of :data:`ESTIMATE_FIELDS`).
    """
    msg = TemperatureEstimate() if msg is None else msg
    for name in ESTIMATE_FIELDS:
        setattr(msg, name, getattr(summary, name))
    return msg
