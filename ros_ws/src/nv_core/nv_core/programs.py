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
Pulse programs: frozen, validated descriptions of one measurement cycle.

A depth-d program applies the Euler blocks U_k = Rz(alpha_k) Rx(beta_k) Rz(gamma_k),
k = 0..d, interleaved with d free-evolution blocks W of duration ``tau_s``:
U = U_d W U_{d-1} ... U_1 W U_0 acting on |0> (U_0 first). Rotations are
R_a(theta) = exp(-i theta sigma_a / 2). Free evolution happens in the rotating frame of the
microwave drive at ``mw_frequency_hz`` (theta = (omega_q(T) - 2 pi f_mw) tau); pulses are
instantaneous in the dynamics and their duration ``t_p_s`` enters only the cycle time

    t_cyc = max(t_init + t_read + t_dead + d tau + n_p t_p, t_dose)    (Eqs. tcyc-qsp/ram/dose)

with n_p = d + 1 for QSP, 2 for Ramsey, 3 for a spin echo and n + 2 for CPMG-n.

The plain JSON form (the wire format mirrored by the ``PulseProgram`` message) is::

    {"protocol": "ramsey" | "qsp" | "spin_echo" | "cpmg", "depth": d, "tau_s": tau,
     "t_p_s": t_p, "euler_rad": [[a0, b0, g0], ..., [ad, bd, gd]], "mw_frequency_hz": f,
     "operating_temperature_k": T, "t_init_s": ..., "t_read_s": ..., "t_dead_s": ...,
     "t_dose_s": ..., "shots": N}

Missing timing fields take the paper's defaults (t_init 2 us, t_read 300 ns, t_dead 0,
no dose floor, t_p 50 ns); a missing ``mw_frequency_hz`` means resonant at the operating
temperature, for the sensor parameters given as ``params=`` to a builder or to
:meth:`PulseProgram.from_dict` (the paper's by default); ``0`` means the lab frame
(theta = omega_q(T) tau, as in the paper's formulas); a missing ``shots`` means 1000.
"""

from dataclasses import dataclass, field, fields, replace
import hashlib
import json
import math
import numbers
from typing import Any, Dict, Optional, Sequence

import numpy as np

from nv_core.checks import real_number
from nv_core.errors import ProgramError
from nv_core.parameters import (DEFAULT_PARAMETERS, DEFAULT_T_DEAD_S,  # noqa: F401 (re-export)
                                DEFAULT_T_DOSE_S, DEFAULT_T_INIT_S, DEFAULT_T_P_S,
                                DEFAULT_T_READ_S, NVParameters, T_TARGET_K, TWO_PI)
from nv_core.transduction import qubit_frequency_rad_s

#: Protocol names understood by the suite.
PROTOCOLS = ('ramsey', 'qsp', 'spin_echo', 'cpmg')
#: Largest depth accepted (number of free-evolution blocks).
MAX_DEPTH = 100
#: Largest number of shots in one program.
MAX_SHOTS = 1_000_000_000
DEFAULT_SHOTS = 1000
#: Longest free-evolution block accepted [s] (10 T1 of the default sensor).
MAX_TAU_S = 1e-3

#: The fields of a program's plain-dict form (:meth:`PulseProgram.to_dict`), in message order.
PROGRAM_FIELDS = ('protocol', 'depth', 'tau_s', 't_p_s', 'euler_rad', 'mw_frequency_hz',
                  'operating_temperature_k', 't_init_s', 't_read_s', 't_dead_s', 't_dose_s',
                  'shots')
_KEYS = PROGRAM_FIELDS


def resonant_frequency_hz(temperature_k: float,
                          params: NVParameters = DEFAULT_PARAMETERS) -> float:
    """Drive frequency f = omega_q(T) / (2 pi) [Hz] resonant with the qubit at T."""
    return float(qubit_frequency_rad_s(temperature_k, params)) / TWO_PI


def _real(name: str, value: Any) -> float:
    # + 0.0 normalises -0.0, so that equal programs hash equally.
    return real_number(name, value, ProgramError) + 0.0


def _all_real(obj: Any) -> bool:
    # True if every leaf of a nested list/tuple/array is a real number (bools excluded).
    if isinstance(obj, np.ndarray):
        return obj.dtype.kind in 'iuf'
    if isinstance(obj, (list, tuple)):
        return all(_all_real(item) for item in obj)
    return isinstance(obj, numbers.Real) and not isinstance(obj, (bool, np.bool_))


def _integer(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ProgramError(name, f'expected an integer, got {value!r}')
    if isinstance(value, numbers.Integral):
        return int(value)
    value = float(value)
    if not math.isfinite(value) or value != int(value):
        raise ProgramError(name, f'expected an integer, got {value!r}')
    return int(value)


@dataclass(frozen=True)
class PulseProgram:
    """
    One validated pulse program (see the module docstring for the conventions).

    Construct with keyword arguments or :meth:`from_dict`; every field is validated and a
    malformed value raises :class:`~nv_core.errors.ProgramError` naming the field and the
    expected value. Instances are immutable and hashable; ``euler_rad`` is stored as a
    tuple of (alpha, beta, gamma) tuples.
    """

    protocol: str
    depth: int
    tau_s: float
    euler_rad: Any
    t_p_s: float = DEFAULT_T_P_S
    mw_frequency_hz: Optional[float] = None
    operating_temperature_k: float = T_TARGET_K
    t_init_s: float = DEFAULT_T_INIT_S
    t_read_s: float = DEFAULT_T_READ_S
    t_dead_s: float = DEFAULT_T_DEAD_S
    t_dose_s: float = DEFAULT_T_DOSE_S
    shots: int = DEFAULT_SHOTS
    _array: np.ndarray = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if not isinstance(self.protocol, str) or self.protocol not in PROTOCOLS:
            raise ProgramError('protocol', f'expected one of {list(PROTOCOLS)}, '
                               f'got {self.protocol!r}')
        depth = _integer('depth', self.depth)
        if not 1 <= depth <= MAX_DEPTH:
            raise ProgramError('depth', f'expected an integer in [1, {MAX_DEPTH}], got {depth}')
        object.__setattr__(self, 'depth', depth)
        if self.protocol == 'ramsey' and depth != 1:
            raise ProgramError('depth', f'a ramsey program has depth 1, got {depth}')
        if self.protocol == 'spin_echo' and depth != 2:
            raise ProgramError('depth', f'a spin_echo program has depth 2, got {depth}')
        if self.protocol == 'cpmg' and depth % 2:
            raise ProgramError('depth', f'a cpmg program has an even depth 2n, got {depth}')

        tau = _real('tau_s', self.tau_s)
        if not 0.0 < tau <= MAX_TAU_S:
            raise ProgramError('tau_s', f'expected 0 < tau_s <= {MAX_TAU_S} s, got {tau!r}')
        object.__setattr__(self, 'tau_s', tau)
        for name in ('t_p_s', 't_init_s', 't_read_s', 't_dead_s', 't_dose_s'):
            value = _real(name, getattr(self, name))
            if value < 0.0:
                raise ProgramError(name, f'expected a duration >= 0 s, got {value!r}')
            object.__setattr__(self, name, value)

        temp = _real('operating_temperature_k', self.operating_temperature_k)
        if temp <= 0.0:
            raise ProgramError('operating_temperature_k', f'expected > 0 K, got {temp!r}')
        object.__setattr__(self, 'operating_temperature_k', temp)
        if self.mw_frequency_hz is None:
            freq = resonant_frequency_hz(temp)
        else:
            freq = _real('mw_frequency_hz', self.mw_frequency_hz)
            if freq < 0.0:
                raise ProgramError('mw_frequency_hz', f'expected >= 0 Hz, got {freq!r}')
        object.__setattr__(self, 'mw_frequency_hz', freq)

        shots = _integer('shots', self.shots)
        if not 1 <= shots <= MAX_SHOTS:
            raise ProgramError('shots', f'expected an integer in [1, {MAX_SHOTS}], got {shots}')
        object.__setattr__(self, 'shots', shots)

        try:
            raw = np.asarray(self.euler_rad)
        except (TypeError, ValueError) as exc:
            raise ProgramError(
                'euler_rad', f'expected a ({depth + 1}, 3) array of real angles, '
                f'got {self.euler_rad!r}') from exc
        if raw.dtype.kind not in 'iuf' or not _all_real(self.euler_rad):
            raise ProgramError(
                'euler_rad', f'expected a ({depth + 1}, 3) array of real angles, got '
                f'{self.euler_rad!r} (element type {raw.dtype})')
        angles = raw.astype(float) + 0.0
        if angles.shape != (depth + 1, 3):
            raise ProgramError('euler_rad', f'expected shape ({depth + 1}, 3) for depth {depth}, '
                               f'got shape {angles.shape}')
        if not np.all(np.isfinite(angles)):
            bad = np.argwhere(~np.isfinite(angles))[0]
            raise ProgramError('euler_rad', f'expected finite angles, got '
                               f'{angles[tuple(bad)]!r} at block {bad[0]}, '
                               f'{"alpha beta gamma".split()[bad[1]]}')
        angles.setflags(write=False)
        object.__setattr__(self, '_array', angles)
        object.__setattr__(self, 'euler_rad', tuple(tuple(float(a) for a in row)
                                                    for row in angles))

    # ------------------------------------------------------------------ derived
    @property
    def angles(self) -> np.ndarray:
        """Euler angles as a read-only (d+1, 3) array [rad]."""
        return self._array

    @property
    def interrogation_time_s(self) -> float:
        """Nominal interrogation time t = d tau [s] (Eq. t-total)."""
        return self.depth * self.tau_s

    @property
    def n_pulses(self) -> int:
        """Return the number of microwave pulses charged t_p each in the cycle time."""
        if self.protocol == 'ramsey':
            return 2
        if self.protocol == 'spin_echo':
            return 3
        if self.protocol == 'cpmg':
            return self.depth // 2 + 2
        return self.depth + 1

    @property
    def overhead_s(self) -> float:
        """Return the fixed per-shot overhead t_ovh = t_init + t_read + t_dead [s] (Eq. tovh)."""
        return self.t_init_s + self.t_read_s + self.t_dead_s

    @property
    def cycle_time_s(self) -> float:
        """Cycle time max(t_ovh + d tau + n_p t_p, t_dose) [s] (Eq. tcyc-dose)."""
        busy = self.overhead_s + self.interrogation_time_s + self.n_pulses * self.t_p_s
        return max(busy, self.t_dose_s)

    @property
    def duty_cycle(self) -> float:
        """Fraction of the cycle spent accumulating signal, d tau / t_cyc."""
        return self.interrogation_time_s / self.cycle_time_s

    # --------------------------------------------------------------- conversions
    def to_dict(self) -> Dict[str, Any]:
        """Plain, JSON-serialisable dict form (the documented wire form)."""
        return {
            'protocol': self.protocol,
            'depth': self.depth,
            'tau_s': self.tau_s,
            't_p_s': self.t_p_s,
            'euler_rad': [list(row) for row in self.euler_rad],
            'mw_frequency_hz': self.mw_frequency_hz,
            'operating_temperature_k': self.operating_temperature_k,
            't_init_s': self.t_init_s,
            't_read_s': self.t_read_s,
            't_dead_s': self.t_dead_s,
            't_dose_s': self.t_dose_s,
            'shots': self.shots,
        }

    @classmethod
    def from_dict(cls, data: Dict[str, Any], *,
                  params: NVParameters = DEFAULT_PARAMETERS) -> 'PulseProgram':
        """
        Validate and build from the plain dict form; unknown keys are rejected.

        A missing ``mw_frequency_hz`` is resolved as resonant at the operating temperature
        for the sensor ``params``.
        """
        if not isinstance(data, dict):
            raise ProgramError('program', f'expected a JSON object, got {type(data).__name__}')
        unknown = sorted(set(data) - set(_KEYS))
        if unknown:
            raise ProgramError('program', f'unknown field(s) {unknown}; expected a subset of '
                               f'{list(_KEYS)}')
        for key in ('protocol', 'tau_s', 'euler_rad'):
            if key not in data:
                raise ProgramError(key, 'required field is missing')
        kwargs = dict(data)
        if 'depth' not in kwargs:
            try:
                kwargs['depth'] = len(kwargs['euler_rad']) - 1
            except TypeError as exc:
                raise ProgramError('euler_rad', 'expected a list of [alpha, beta, gamma] '
                                   f'rows, got {kwargs["euler_rad"]!r}') from exc
        _resolve_frequency(kwargs, params)
        return cls(**kwargs)

    def to_json(self) -> str:
        """Canonical JSON text (sorted keys, exact float repr)."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(',', ':'))

    @classmethod
    def from_json(cls, text: str) -> 'PulseProgram':
        """Parse and validate the JSON form."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ProgramError('program', f'invalid JSON ({exc})') from exc
        return cls.from_dict(data)

    def content_hash(self) -> str:
        """
        Hex SHA-256 of :meth:`to_json`: identical programs share the same id.

        Computed once per (immutable) program and kept on the instance, outside the fields.
        """
        cached = self.__dict__.get('_content_hash')
        if cached is None:
            cached = hashlib.sha256(self.to_json().encode('utf-8')).hexdigest()
            object.__setattr__(self, '_content_hash', cached)
        return cached

    def replace(self, **changes: Any) -> 'PulseProgram':
        """Return a validated copy with some fields changed."""
        names = {f.name for f in fields(self) if f.init}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ProgramError('program', f'unknown field(s) {unknown}')
        return replace(self, **changes)


# ---------------------------------------------------------------------- builders
HALF_PI = 0.5 * math.pi
_PI_X = (0.0, HALF_PI, 0.0)


def _resolve_frequency(kwargs: Dict[str, Any], params: NVParameters) -> None:
    # A missing drive frequency means resonant at the operating temperature of *this* sensor.
    if kwargs.get('mw_frequency_hz') is None:
        temp = _real('operating_temperature_k', kwargs.get('operating_temperature_k', T_TARGET_K))
        if temp > 0.0:
            kwargs['mw_frequency_hz'] = resonant_frequency_hz(temp, params)


def _timing(kwargs: Dict[str, Any]) -> Dict[str, Any]:
    allowed = {'t_p_s', 'mw_frequency_hz', 'operating_temperature_k', 't_init_s', 't_read_s',
               't_dead_s', 't_dose_s', 'shots', 'params'}
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise ProgramError('builder', f'unknown option(s) {unknown}; allowed {sorted(allowed)}')
    kwargs = dict(kwargs)
    params = kwargs.pop('params', DEFAULT_PARAMETERS)
    if not isinstance(params, NVParameters):
        raise ProgramError('params', f'expected NVParameters, got {type(params).__name__}')
    _resolve_frequency(kwargs, params)
    return kwargs


def ramsey(tau_s: float, phase_rad: float = 0.0, **timing: Any) -> PulseProgram:
    """Phase-optimisable Ramsey: U_0 = Rx(pi/2), U_1 = Rx(pi/2) Rz(phase) (depth 1)."""
    euler = [_PI_X, (0.0, HALF_PI, phase_rad)]
    return PulseProgram(protocol='ramsey', depth=1, tau_s=tau_s, euler_rad=euler,
                        **_timing(timing))


def qsp(euler_rad: Sequence[Sequence[float]], tau_s: float, **timing: Any) -> PulseProgram:
    """QSP-inspired depth-d Euler sequence from a (d+1, 3) array of angles."""
    try:
        depth = len(euler_rad) - 1
    except TypeError as exc:
        raise ProgramError('euler_rad', f'expected a (d+1, 3) array, got {euler_rad!r}') from exc
    return PulseProgram(protocol='qsp', depth=depth, tau_s=tau_s, euler_rad=euler_rad,
                        **_timing(timing))


_PI_Y = (HALF_PI, math.pi, -HALF_PI)     # Rz(pi/2) Rx(pi) Rz(-pi/2) = Ry(pi)
_IDENTITY = (0.0, 0.0, 0.0)


def cpmg(n_pi: int, total_time_s: float, phase_rad: float = 0.0,
         **timing: Any) -> PulseProgram:
    """
    CPMG-n: pi/2_x - [t/2n - pi_y - t/2n]^n - pi/2 readout with phase, total free time t.

    Represented with d = 2n equal blocks of tau = t / (2n): the pi_y pulses sit after the odd
    blocks and the even interior blocks carry the identity (they cost no pulse time).
    """
    n = _integer('n_pi', n_pi)
    if not 1 <= n <= MAX_DEPTH // 2:
        raise ProgramError('n_pi', f'expected an integer in [1, {MAX_DEPTH // 2}], got {n}')
    total = _real('total_time_s', total_time_s)
    euler = [_PI_X]
    for k in range(1, 2 * n):
        euler.append(_PI_Y if k % 2 else _IDENTITY)
    euler.append((0.0, HALF_PI, phase_rad))
    return PulseProgram(protocol='cpmg', depth=2 * n, tau_s=total / (2 * n), euler_rad=euler,
                        **_timing(timing))


def spin_echo(total_time_s: float, phase_rad: float = 0.0, **timing: Any) -> PulseProgram:
    """Hahn echo pi/2_x - t/2 - pi_y - t/2 - pi/2 readout (depth 2), total free time t."""
    prog = cpmg(1, total_time_s, phase_rad, **timing)
    return prog.replace(protocol='spin_echo')
