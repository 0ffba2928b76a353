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
The ROS-free half of the bridge: messages -> plain dicts, and the wire rules of a program.

This module imports nothing from ROS (no rclpy, no nv_msgs_py): it reads messages by attribute
access only, so a message of the generated Python classes, a message decoded from an MCAP file
by ``mcap_ros2`` (plain objects whose arrays may be lists, tuples, ``array.array`` or numpy
arrays, whose headers have ``.stamp.sec`` and ``.stamp.nanosec``) or any object with the same
attributes converts through the same code. The other direction (dict -> message) needs the
message classes and lives in :mod:`nv_bridge.to_msg`.

The dict form of each of the five ``nv_msgs_py`` types is the message's fields by name, with

- ``header`` as ``{'stamp_ns': sec * 10**9 + nanosec, 'frame_id': str}``;
- a ``PulseProgram`` as ``{'header', 'program_id', 'content_hash', 'program'}``, where
  ``program`` is the plain-dict form of :class:`nv_core.programs.PulseProgram` (keys
  :data:`nv_core.programs.PROGRAM_FIELDS`; the message's three angle columns ``alpha_rad``,
  ``beta_rad``, ``gamma_rad`` become the rows ``euler_rad[k] = [alpha_k, beta_k, gamma_k]``);
- the program embedded in a ``PhotonCounts`` as that same ``PulseProgram`` dict;
- arrays as lists of Python ``int`` or ``float``.

A message has no "missing" field, so the wire gives a zero a meaning (:data:`UNSET_IF_ZERO`):
in a ``PulseProgram`` message ``tau_s``, ``mw_frequency_hz``, ``operating_temperature_k``,
``t_init_s``, ``t_read_s`` and ``shots`` equal to 0 mean *unset*, and :func:`program_from_msg`
rejects them naming the field (a lab-frame program, ``mw_frequency_hz = 0`` in nv_core, cannot
be sent). ``t_p_s = 0`` (the paper's instantaneous pulses), ``t_dead_s = 0`` and
``t_dose_s = 0`` (no dead time, no dose floor) are the paper's own values and are accepted.
Errors are reported in field order (the order of ``PROGRAM_FIELDS``, the message's order), so
the first field named is the first one the sender got wrong.
"""

import array
from collections import OrderedDict
import math
import numbers
from typing import Any, Callable, Dict, List, NamedTuple, Tuple

import numpy as np

from nv_core.errors import FieldError, HistogramError, ProgramError
from nv_core.parameters import DEFAULT_PARAMETERS, DEFAULT_T_DEAD_S, DEFAULT_T_DOSE_S, \
    DEFAULT_T_INIT_S, DEFAULT_T_P_S, DEFAULT_T_READ_S, NVParameters, T_TARGET_K
from nv_core.photons import validate_histogram
from nv_core.programs import DEFAULT_SHOTS, MAX_DEPTH, PROGRAM_FIELDS, PulseProgram


class ConversionError(FieldError):
    """A message or dict field has the wrong type or shape; ``error.field`` names it."""


class ProgramConversionError(ConversionError, ProgramError):
    """A pulse program cannot be converted (also a :class:`nv_core.errors.ProgramError`)."""


#: Names of the suite's message types, as in an MCAP schema or ``ros2 interface show``.
PULSE_PROGRAM = 'nv_msgs_py/msg/PulseProgram'
PHOTON_COUNTS = 'nv_msgs_py/msg/PhotonCounts'
TEMPERATURE_ESTIMATE = 'nv_msgs_py/msg/TemperatureEstimate'
FISHER_DIAGNOSTICS = 'nv_msgs_py/msg/FisherDiagnostics'
PROGRAM_STATUS = 'nv_msgs_py/msg/ProgramStatus'

#: Fields of each message type with their rosidl types, in message order (the same table as
#: the classes' ``get_fields_and_field_types()``, which a test checks).
MESSAGE_FIELDS: Dict[str, Tuple[Tuple[str, str], ...]] = {
    PULSE_PROGRAM: (
        ('header', 'std_msgs/Header'), ('program_id', 'string'), ('content_hash', 'string'),
        ('protocol', 'string'), ('depth', 'uint32'), ('tau_s', 'double'), ('t_p_s', 'double'),
        ('alpha_rad', 'sequence<double>'), ('beta_rad', 'sequence<double>'),
        ('gamma_rad', 'sequence<double>'), ('mw_frequency_hz', 'double'),
        ('operating_temperature_k', 'double'), ('t_init_s', 'double'), ('t_read_s', 'double'),
        ('t_dead_s', 'double'), ('t_dose_s', 'double'), ('shots', 'uint32')),
    PHOTON_COUNTS: (
        ('header', 'std_msgs/Header'), ('program', 'nv_msgs_py/PulseProgram'),
        ('backend_instance_id', 'string'), ('batch_seq', 'uint64'), ('shots', 'uint64'),
        ('count_histogram', 'sequence<uint64>'), ('total_photons', 'uint64'),
        ('lab_time_start_s', 'double'), ('lab_time_end_s', 'double')),
    TEMPERATURE_ESTIMATE: (
        ('header', 'std_msgs/Header'), ('mean_k', 'double'), ('std_k', 'double'),
        ('mode_k', 'double'), ('modes', 'uint32'), ('main_mode_probability', 'double'),
        ('credible_level', 'double'), ('credible_low_k', 'double'),
        ('credible_high_k', 'double'), ('outer_low_k', 'double'), ('outer_high_k', 'double'),
        ('shots_used', 'uint64'), ('lab_time_used_s', 'double'), ('content_hash', 'string')),
    FISHER_DIAGNOSTICS: (
        ('header', 'std_msgs/Header'), ('content_hash', 'string'), ('temperature_k', 'double'),
        ('info_binary_per_shot_k2', 'double'), ('info_photon_per_shot_k2', 'double'),
        ('info_per_second_k2_s', 'double'), ('info_per_photon_k2', 'double'),
        ('eta_t_k_sqrt_hz', 'double'), ('duty_cycle', 'double'),
        ('gain_over_ramsey', 'double'), ('cramer_rao_variance_k2', 'double'),
        ('posterior_variance_k2', 'double'), ('efficiency', 'double'),
        ('shots_used', 'uint64')),
    PROGRAM_STATUS: (
        ('header', 'std_msgs/Header'), ('program_id', 'string'), ('content_hash', 'string'),
        ('accepted', 'boolean'), ('field', 'string'), ('reason', 'string')),
}

#: Fields added to a message after the first release, by type: a message decoded with an
#: older recording's schema lacks them and reads as this value.
ADDED_FIELDS: Dict[str, Dict[str, Any]] = {
    TEMPERATURE_ESTIMATE: {'outer_low_k': math.nan, 'outer_high_k': math.nan},
}

#: Largest value of each unsigned integer type of the messages.
UINT_MAX = {'uint32': 2 ** 32 - 1, 'uint64': 2 ** 64 - 1}
#: The message's angle columns, in order; together they are the program's ``euler_rad``.
ANGLE_COLUMNS = ('alpha_rad', 'beta_rad', 'gamma_rad')
#: The program fields of a ``PulseProgram`` message (its fields minus header, id and hash).
_PROGRAM_MSG_FIELDS = MESSAGE_FIELDS[PULSE_PROGRAM][3:]

_NS_PER_S = 10 ** 9


#: Program fields whose zero means "unset" in a message, with the reason given to the sender.
UNSET_IF_ZERO: Dict[str, str] = {
    'tau_s': '0 means unset in a message; set the free-evolution time (> 0 s)',
    'mw_frequency_hz': (
        '0 means unset in a message (a lab-frame program cannot be sent); set the drive '
        'frequency, e.g. resonant: nv_core.programs.resonant_frequency_hz(T)'),
    'operating_temperature_k': (
        '0 means unset in a message; set the temperature the program was designed for '
        f'(e.g. nv_core.parameters.T_TARGET_K = {T_TARGET_K} K)'),
    't_init_s': (
        "0 means unset in a message; set the optical initialisation time (the paper's: "
        f'nv_core.parameters.DEFAULT_T_INIT_S = {DEFAULT_T_INIT_S} s)'),
    't_read_s': (
        "0 means unset in a message; set the optical readout time (the paper's: "
        f'nv_core.parameters.DEFAULT_T_READ_S = {DEFAULT_T_READ_S} s)'),
    'shots': f'0 means unset in a message; set the number of shots (e.g. {DEFAULT_SHOTS})',
}

# Valid stand-ins for a field already found wrong, so that validation goes on to find out
# whether an *earlier* field is wrong too (the report names the first wrong field).
_STAND_INS: Dict[str, Any] = {
    'tau_s': 1e-6, 't_p_s': DEFAULT_T_P_S, 'mw_frequency_hz': None,
    'operating_temperature_k': T_TARGET_K, 't_init_s': DEFAULT_T_INIT_S,
    't_read_s': DEFAULT_T_READ_S, 't_dead_s': DEFAULT_T_DEAD_S, 't_dose_s': DEFAULT_T_DOSE_S,
    'shots': DEFAULT_SHOTS,
}


# ------------------------------------------------------------------------- reading values
def _attribute(msg: Any, name: str, error: type) -> Any:
    try:
        return getattr(msg, name)
    except AttributeError:
        raise error(name, f'missing from the message ({type(msg).__name__})') from None


def _sequence(name: str, value: Any, error: type) -> List[Any]:
    if isinstance(value, (str, bytes, bytearray)):
        raise error(name, f'expected an array, got {value!r}')
    try:
        return list(value)
    except TypeError:
        raise error(name, f'expected an array, got {value!r}') from None


def _real(name: str, value: Any, error: type) -> float:
    if type(value) is float:     # what rclpy hands over: no ABC check (~1 us a field)
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise error(name, f'expected a real number, got {value!r}')
    return float(value)


def _uint(name: str, value: Any, kind: str, error: type) -> int:
    if type(value) is int and 0 <= value <= UINT_MAX[kind]:     # rclpy's: no ABC check
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise error(name, f'expected an integer, got {value!r}')
    if not 0 <= int(value) <= UINT_MAX[kind]:
        raise error(name, f'expected an integer in [0, {UINT_MAX[kind]}] ({kind}), '
                          f'got {value!r}')
    return int(value)


def read_value(name: str, value: Any, kind: str, error: type = ConversionError) -> Any:
    """
    Return the plain Python form of one message value of rosidl type ``kind``.

    ``kind`` is a type of :data:`MESSAGE_FIELDS` other than the nested messages: ``string``,
    ``boolean``, ``double``, ``uint32``, ``uint64``, ``sequence<double>`` or
    ``sequence<uint64>``. Raises ``error(name, reason)`` (a :class:`ConversionError` by
    default) for a value of the wrong type.
    """
    if kind == 'string':
        if not isinstance(value, str):
            raise error(name, f'expected a string, got {value!r}')
        return value
    if kind == 'boolean':
        if not isinstance(value, (bool, np.bool_)):
            raise error(name, f'expected a boolean, got {value!r}')
        return bool(value)
    if kind == 'double':
        return _real(name, value, error)
    if kind in UINT_MAX:
        return _uint(name, value, kind, error)
    if kind == 'sequence<double>':
        typed = isinstance(value, array.array) or (
            isinstance(value, np.ndarray) and value.ndim == 1)
        if typed:
            # What rclpy and numpy hand over: typed buffers, converted in one call (a depth-1e6
            # program must not cost seconds before its depth is rejected).
            values = np.asarray(value)
            if values.dtype.kind in 'fiu':
                return values.astype(float).tolist()
        return [_real(f'{name}[{k}]', v, error) for k, v in enumerate(
            _sequence(name, value, error))]
    if kind == 'sequence<uint64>':
        if isinstance(value, array.array) and value.typecode in 'BHILQ':
            return value.tolist()    # what rclpy hands over: unsigned, in range by its type
        return [_uint(f'{name}[{k}]', v, 'uint64', error) for k, v in enumerate(
            _sequence(name, value, error))]
    raise ValueError(f'unknown field type {kind!r}')   # a bug of MESSAGE_FIELDS, not of data


def header_to_dict(header: Any) -> Dict[str, Any]:
    """Return ``{'stamp_ns': sec * 10**9 + nanosec, 'frame_id': ...}`` of a std_msgs Header."""
    stamp = _attribute(header, 'stamp', ConversionError)
    sec = _attribute(stamp, 'sec', ConversionError)
    nanosec = _attribute(stamp, 'nanosec', ConversionError)
    if isinstance(sec, bool) or not isinstance(sec, numbers.Integral):
        raise ConversionError('header', f'stamp.sec: expected an integer, got {sec!r}')
    nanosec = _uint('header', nanosec, 'uint32', ConversionError)
    return {'stamp_ns': int(sec) * _NS_PER_S + nanosec,
            'frame_id': read_value('header', _attribute(header, 'frame_id', ConversionError),
                                   'string')}


def _fields_to_dict(msg: Any, type_name: str, error: type = ConversionError,
                    skip: Tuple[str, ...] = ()) -> Dict[str, Any]:
    result: Dict[str, Any] = {}
    added = ADDED_FIELDS.get(type_name, {})
    for name, kind in MESSAGE_FIELDS[type_name]:
        if name in skip:
            continue
        if name in added and not hasattr(msg, name):
            result[name] = added[name]
            continue
        value = _attribute(msg, name, error)
        if kind == 'std_msgs/Header':
            result[name] = header_to_dict(value)
        elif kind == 'nv_msgs_py/PulseProgram':
            result[name] = pulse_program_msg_to_dict(value)
        else:
            result[name] = read_value(name, value, kind, error)
    return result


# ------------------------------------------------------------------------- programs
def program_msg_to_dict(msg: Any) -> Dict[str, Any]:
    """
    Plain-dict form of a ``PulseProgram`` message (keys ``nv_core.programs.PROGRAM_FIELDS``).

    A faithful copy of what the message holds (zeros stay zeros): the physics checks, and the
    wire rules of :data:`UNSET_IF_ZERO`, are those of :func:`program_from_msg`.

    Raises
    ------
    ProgramConversionError
        If a value has the wrong type, or an angle array does not have length ``depth + 1``.

    """
    values = {}
    for name, kind in _PROGRAM_MSG_FIELDS:
        values[name] = read_value(name, _attribute(msg, name, ProgramConversionError), kind,
                                  ProgramConversionError)
    rows = values['depth'] + 1
    for name in ANGLE_COLUMNS:
        if len(values[name]) != rows:
            raise ProgramConversionError(
                name, f'expected depth + 1 = {rows} angles, got {len(values[name])}')
    values['euler_rad'] = [list(row) for row in zip(*(values.pop(n) for n in ANGLE_COLUMNS))]
    return {key: values[key] for key in PROGRAM_FIELDS}


def pulse_program_msg_to_dict(msg: Any) -> Dict[str, Any]:
    """Return the dict form of a ``PulseProgram`` message (header, ids and the program)."""
    return {'header': header_to_dict(_attribute(msg, 'header', ConversionError)),
            'program_id': read_value('program_id', _attribute(msg, 'program_id',
                                                              ConversionError), 'string'),
            'content_hash': read_value('content_hash', _attribute(msg, 'content_hash',
                                                                  ConversionError), 'string'),
            'program': program_msg_to_dict(msg)}


def _slot(field: str) -> int:
    # Position of a field (program or message name) in the field order of PROGRAM_FIELDS.
    base = field.split('[', 1)[0]
    base = 'euler_rad' if base in ANGLE_COLUMNS else base
    return PROGRAM_FIELDS.index(base) if base in PROGRAM_FIELDS else -1


#: Programs validated by :func:`program_from_msg`, by the values their messages hold (the
#: most recent first out): every count batch embeds its program, and a run uses few.
_PROGRAMS: 'OrderedDict[Tuple[Any, ...], PulseProgram]' = OrderedDict()
#: Most programs kept in :data:`_PROGRAMS`.
PROGRAM_CACHE_SIZE = 64


#: Valid programs by the exact values their messages hold as rclpy makes them (see
#: :func:`_message_key`): a batch's program found without reading its fields one by one.
_PROGRAMS_BY_MESSAGE: 'OrderedDict[Tuple[Any, ...], PulseProgram]' = OrderedDict()
#: The Python type of each scalar field kind in an rclpy message.
_RCLPY_TYPES = {'string': str, 'double': float, 'uint32': int, 'uint64': int}


def _message_key(msg: Any, params: NVParameters) -> Any:
    # The program message's values if each has exactly the type rclpy gives its field (a
    # float, an int, a str; the angle arrays array('d'), by their bytes), else None. Two such
    # messages with equal keys hold equal values of the same types, so they validate alike:
    # a key found in _PROGRAMS_BY_MESSAGE (where only valid programs go) is that program.
    # Only a program of a valid shape has a key (none is copied for a depth of 10^6).
    depth = getattr(msg, 'depth', None)
    if type(depth) is not int or not 1 <= depth <= MAX_DEPTH:
        return None
    key: List[Any] = [params]
    for name, kind in _PROGRAM_MSG_FIELDS:
        value = getattr(msg, name, None)
        if kind == 'sequence<double>':
            if type(value) is not array.array or value.typecode != 'd' \
                    or len(value) != depth + 1:
                return None
            key.append(value.tobytes())
        elif type(value) is _RCLPY_TYPES.get(kind):
            key.append(value)
        else:
            return None
    return tuple(key)


def _program_key(values: Dict[str, Any], params: NVParameters) -> Tuple[Any, ...]:
    # What the program is made of: the message's values (arrays as tuples) and the sensor.
    return (params,) + tuple(tuple(v) if isinstance(v, (list, tuple, array.array)) else v
                             for v in values.values())


def program_from_msg(msg: Any, *, params: NVParameters = DEFAULT_PARAMETERS) -> PulseProgram:
    """
    Validate a ``PulseProgram`` message (or any object with its attributes) as a program.

    The wire rules come first, in field order, merged with nv_core's validation so that the
    error names the first wrong field: a zero in a field of :data:`UNSET_IF_ZERO` means unset,
    each angle array needs ``depth + 1`` finite entries, and the rest is
    :meth:`nv_core.programs.PulseProgram.from_dict` (for the sensor ``params``).

    Raises
    ------
    nv_core.errors.ProgramError
        Naming the field (``error.field``): a :class:`ProgramConversionError` for a value of
        the wrong type or shape or an unset field, else nv_core's own error.

    """
    message_key = _message_key(msg, params)
    known = None if message_key is None else _PROGRAMS_BY_MESSAGE.get(message_key)
    if known is not None:            # this message's values were validated before
        _PROGRAMS_BY_MESSAGE.move_to_end(message_key)
        return known
    result = _program_from_values(msg, params)
    if message_key is not None:
        _PROGRAMS_BY_MESSAGE[message_key] = result
        if len(_PROGRAMS_BY_MESSAGE) > PROGRAM_CACHE_SIZE:
            _PROGRAMS_BY_MESSAGE.popitem(last=False)
    return result


def _program_from_values(msg: Any, params: NVParameters) -> PulseProgram:
    # program_from_msg's work: the wire rules, then nv_core's validation (or the cache).
    values: Dict[str, Any] = {}
    errors: List[ProgramError] = []
    for name, kind in _PROGRAM_MSG_FIELDS:
        values[name] = read_value(name, _attribute(msg, name, ProgramConversionError), kind,
                                  ProgramConversionError)
    depth = values['depth']
    # Only a program of a valid shape is looked up (and kept): the key of a malformed one
    # (depth 10^6, say) would cost a copy of its arrays for a program about to be rejected.
    key = (_program_key(values, params) if 1 <= depth <= MAX_DEPTH and all(
        len(values[name]) == depth + 1 for name in ANGLE_COLUMNS) else None)
    known = None if key is None else _PROGRAMS.get(key)
    if known is not None:            # validated before (only valid programs are kept)
        _PROGRAMS.move_to_end(key)
        return known
    columns = [values.pop(name) for name in ANGLE_COLUMNS]
    for name, column in zip(ANGLE_COLUMNS, columns):
        if len(column) != depth + 1:
            errors.append(ProgramConversionError(
                name, f'expected depth + 1 = {depth + 1} angles, got {len(column)}'))
            continue
        bad = np.flatnonzero(~np.isfinite(np.asarray(column, dtype=float)))
        if bad.size:
            first = int(bad[0])
            errors.append(ProgramConversionError(
                name, f'expected finite angles, got {column[first]!r} at block {first}'))
    if errors or not 1 <= depth <= MAX_DEPTH:
        # Stand-in angles of a valid shape, so that nv_core checks the rest (and rejects an
        # out-of-range depth without building its rows).
        values['euler_rad'] = [[0.0, 0.0, 0.0]] * (min(depth, MAX_DEPTH) + 1)
    else:
        values['euler_rad'] = [list(row) for row in zip(*columns)]
    for name, reason in UNSET_IF_ZERO.items():
        if values[name] == 0:
            errors.append(ProgramConversionError(name, reason))
            values[name] = _STAND_INS[name]
    program = {key: values[key] for key in PROGRAM_FIELDS}
    replaced = set()
    while True:
        try:
            result = PulseProgram.from_dict(program, params=params)
        except ProgramError as error:
            errors.append(error)
            if error.field not in _STAND_INS or error.field in replaced:
                break       # protocol, depth (checked first) or no stand-in: stop here
            replaced.add(error.field)
            program[error.field] = _STAND_INS[error.field]
        else:
            break
    if errors:
        raise min(errors, key=lambda e: _slot(e.field))   # the first of a slot: wire rules
    if key is not None:
        _PROGRAMS[key] = result
        if len(_PROGRAMS) > PROGRAM_CACHE_SIZE:
            _PROGRAMS.popitem(last=False)
    return result


# ------------------------------------------------------------------------- other messages
def photon_counts_msg_to_dict(msg: Any) -> Dict[str, Any]:
    """Return the dict form of a ``PhotonCounts`` message (its program as a PulseProgram dict)."""
    return _fields_to_dict(msg, PHOTON_COUNTS)


def temperature_estimate_msg_to_dict(msg: Any) -> Dict[str, Any]:
    """Return the dict form of a ``TemperatureEstimate`` message."""
    return _fields_to_dict(msg, TEMPERATURE_ESTIMATE)


def fisher_diagnostics_msg_to_dict(msg: Any) -> Dict[str, Any]:
    """Return the dict form of a ``FisherDiagnostics`` message."""
    return _fields_to_dict(msg, FISHER_DIAGNOSTICS)


def program_status_msg_to_dict(msg: Any) -> Dict[str, Any]:
    """Return the dict form of a ``ProgramStatus`` message."""
    return _fields_to_dict(msg, PROGRAM_STATUS)


#: msg -> dict conversion of each message type, by type name (the replay dispatches on it).
MSG_TO_DICT: Dict[str, Callable[[Any], Dict[str, Any]]] = {
    PULSE_PROGRAM: pulse_program_msg_to_dict,
    PHOTON_COUNTS: photon_counts_msg_to_dict,
    TEMPERATURE_ESTIMATE: temperature_estimate_msg_to_dict,
    FISHER_DIAGNOSTICS: fisher_diagnostics_msg_to_dict,
    PROGRAM_STATUS: program_status_msg_to_dict,
}


def msg_to_dict(type_name: str, msg: Any) -> Dict[str, Any]:
    """Return the dict form of a message of type ``type_name`` (e.g. an MCAP schema name)."""
    try:
        convert = MSG_TO_DICT[type_name]
    except KeyError:
        raise ConversionError('type', f'expected one of {sorted(MSG_TO_DICT)}, '
                                      f'got {type_name!r}') from None
    return convert(msg)


class CountBatch(NamedTuple):
    """A validated ``PhotonCounts`` batch: the program and its histogram of photons per shot."""

    program: PulseProgram
    histogram: np.ndarray
    batch_seq: int
    backend_instance_id: str = ''


def photon_counts_from_msg(msg: Any, *,
                           params: NVParameters = DEFAULT_PARAMETERS) -> CountBatch:
    """
    Validate a ``PhotonCounts`` message: its program, histogram and the totals it states.

    Raises
    ------
    nv_core.errors.FieldError
        A :class:`ConversionError` naming ``shots``, ``count_histogram`` or ``total_photons``
        if they disagree or are malformed, or the program's error (``error.field`` is the
        program's field, e.g. ``tau_s``).

    """
    program = program_from_msg(_attribute(msg, 'program', ConversionError), params=params)
    record = _fields_to_dict(msg, PHOTON_COUNTS, skip=('header', 'program'))
    try:
        histogram = validate_histogram(record['count_histogram'])
    except HistogramError as error:
        raise ConversionError('count_histogram', error.reason) from None
    if int(histogram.sum()) != record['shots']:
        raise ConversionError('shots', f'the histogram holds {int(histogram.sum())} shots, '
                                       f'the message says {record["shots"]}')
    photons = int(np.dot(np.arange(histogram.size, dtype=np.int64), histogram))
    if photons != record['total_photons']:
        raise ConversionError('total_photons', f'the histogram holds {photons} photons, the '
                                               f'message says {record["total_photons"]}')
    return CountBatch(program, histogram, record['batch_seq'], record['backend_instance_id'])
