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
Conversions between pulse programs and ``nv_msgs_py/msg/PulseProgram`` messages.

This is the one place where the plain-dict form of a pulse program (the form of
``nv_core.programs.PulseProgram.to_dict()``) meets its wire form. Every node of the suite uses it:
the sequencer to publish programs, the simulated backend to read them, the estimator to read the
program embedded in a ``PhotonCounts`` batch.

The plain-dict form is::

    {'protocol': 'ramsey' | 'qsp' | 'spin_echo' | 'cpmg', 'depth': d, 'tau_s': tau,
     't_p_s': t_p, 'euler_rad': [[alpha_0, beta_0, gamma_0], ..., [alpha_d, beta_d, gamma_d]],
     'mw_frequency_hz': f, 'operating_temperature_k': T, 't_init_s': ..., 't_read_s': ...,
     't_dead_s': ..., 't_dose_s': ..., 'shots': N}

In the message the angles are stored column-wise, as three float64 arrays ``alpha_rad``,
``beta_rad`` and ``gamma_rad`` of length ``depth + 1``: ``euler_rad[k] == [alpha_rad[k],
beta_rad[k], gamma_rad[k]]``. Conversions here check the shape of the data only; the physics
validation (ranges, protocol rules) belongs to :meth:`nv_core.programs.PulseProgram.from_dict`,
which :func:`program_from_msg` calls.
"""

import numbers
from typing import Any, Dict, Mapping, Optional

from nv_core.programs import PulseProgram
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg

#: Keys of the plain-dict form, in their documented order.
PROGRAM_KEYS = ('protocol', 'depth', 'tau_s', 't_p_s', 'euler_rad', 'mw_frequency_hz',
                'operating_temperature_k', 't_init_s', 't_read_s', 't_dead_s', 't_dose_s',
                'shots')

_FLOAT_KEYS = ('tau_s', 't_p_s', 'mw_frequency_hz', 'operating_temperature_k', 't_init_s',
               't_read_s', 't_dead_s', 't_dose_s')
_UINT32_MAX = 2 ** 32 - 1


class ConversionError(ValueError):
    """A program cannot be converted; the message starts with the offending field's name."""


def _float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConversionError(f'{name}: expected a real number, got {value!r}')
    return float(value)


def _uint32(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConversionError(f'{name}: expected an integer, got {value!r}')
    if not 0 <= int(value) <= _UINT32_MAX:
        raise ConversionError(f'{name}: expected an integer in [0, {_UINT32_MAX}], got {value!r}')
    return int(value)


def program_dict_to_msg(program: Mapping[str, Any], *, program_id: str = '',
                        content_hash: str = '',
                        msg: Optional[PulseProgramMsg] = None) -> PulseProgramMsg:
    """
    Fill a ``PulseProgram`` message from the plain-dict form.

    Parameters
    ----------
    program : mapping
        The plain-dict form (all keys of :data:`PROGRAM_KEYS`, no others).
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
    ConversionError
        If a key is missing or unknown, or a value has the wrong type or shape.

    """
    missing = [key for key in PROGRAM_KEYS if key not in program]
    if missing:
        raise ConversionError(f'{missing[0]}: required field is missing')
    unknown = sorted(set(program) - set(PROGRAM_KEYS))
    if unknown:
        raise ConversionError(f'{unknown[0]}: unknown field (expected {list(PROGRAM_KEYS)})')
    if not isinstance(program['protocol'], str):
        raise ConversionError(f'protocol: expected a string, got {program["protocol"]!r}')
    depth = _uint32('depth', program['depth'])
    rows = program['euler_rad']
    if isinstance(rows, (str, bytes)) or not hasattr(rows, '__len__') or len(rows) != depth + 1:
        raise ConversionError(f'euler_rad: expected depth + 1 = {depth + 1} rows, got {rows!r}')
    for k, row in enumerate(rows):
        if isinstance(row, (str, bytes)) or not hasattr(row, '__len__') or len(row) != 3:
            raise ConversionError(f'euler_rad: row {k} must be [alpha, beta, gamma], got {row!r}')
    if msg is None:
        msg = PulseProgramMsg()
    msg.program_id = str(program_id)
    msg.content_hash = str(content_hash)
    msg.protocol = program['protocol']
    msg.depth = depth
    for key in _FLOAT_KEYS:
        setattr(msg, key, _float(key, program[key]))
    msg.alpha_rad = [_float(f'euler_rad[{k}][0]', row[0]) for k, row in enumerate(rows)]
    msg.beta_rad = [_float(f'euler_rad[{k}][1]', row[1]) for k, row in enumerate(rows)]
    msg.gamma_rad = [_float(f'euler_rad[{k}][2]', row[2]) for k, row in enumerate(rows)]
    msg.shots = _uint32('shots', program['shots'])
    return msg


def program_msg_to_dict(msg: PulseProgramMsg) -> Dict[str, Any]:
    """
    Plain-dict form of a ``PulseProgram`` message (inverse of :func:`program_dict_to_msg`).

    Raises
    ------
    ConversionError
        If the three angle arrays do not all have length ``depth + 1``.

    """
    depth = int(msg.depth)
    rows = depth + 1
    for name in ('alpha_rad', 'beta_rad', 'gamma_rad'):
        if len(getattr(msg, name)) != rows:
            raise ConversionError(f'{name}: expected depth + 1 = {rows} angles, '
                                  f'got {len(getattr(msg, name))}')
    euler = [[float(a), float(b), float(g)]
             for a, b, g in zip(msg.alpha_rad, msg.beta_rad, msg.gamma_rad)]
    return {
        'protocol': msg.protocol,
        'depth': depth,
        'tau_s': float(msg.tau_s),
        't_p_s': float(msg.t_p_s),
        'euler_rad': euler,
        'mw_frequency_hz': float(msg.mw_frequency_hz),
        'operating_temperature_k': float(msg.operating_temperature_k),
        't_init_s': float(msg.t_init_s),
        't_read_s': float(msg.t_read_s),
        't_dead_s': float(msg.t_dead_s),
        't_dose_s': float(msg.t_dose_s),
        'shots': int(msg.shots),
    }


def program_to_msg(program: PulseProgram, *, program_id: str = '',
                   msg: Optional[PulseProgramMsg] = None) -> PulseProgramMsg:
    """Message of an ``nv_core.programs.PulseProgram``, with its content hash filled in."""
    return program_dict_to_msg(program.to_dict(), program_id=program_id,
                               content_hash=program.content_hash(), msg=msg)


def program_from_msg(msg: PulseProgramMsg) -> PulseProgram:
    """
    Validate a message and return it as an ``nv_core.programs.PulseProgram``.

    Raises
    ------
    ConversionError
        If the message's arrays are inconsistent.
    nv_core.errors.ProgramError
        If nv_core rejects the program (the message names the field).

    """
    return PulseProgram.from_dict(program_msg_to_dict(msg))


def error_field(error: Exception) -> str:
    """Name of the field an nv_core or conversion error message starts with ('' if none)."""
    head, sep, _ = str(error).partition(':')
    if not sep or not head or any(c.isspace() for c in head):
        return ''
    return head.split('[', 1)[0]
