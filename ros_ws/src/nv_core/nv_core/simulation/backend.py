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

r"""
The backend interface: what a simulated sensor and a hardware driver both implement.

A backend executes pulse programs like a pulse sequencer does: :meth:`Backend.arm` loads a
program (validated against the backend's :class:`BackendLimits` and its safety interlock),
then each :meth:`Backend.run` executes N shots of it and returns a :class:`Batch`, the
photon-count histogram with the lab-time span it covered. The running program repeats, batch
after batch, until another one is armed (replacement at a batch boundary: ``arm`` between two
``run`` calls). A Swabian Pulse Streamer, a Quantum Machines OPX or a Qudi pulser driver
implements the same three members; :class:`~nv_core.simulation.SimulatedSensor` is the
simulated one.

Cycle time and lab time. One shot occupies the program's cycle time with the dose floor
(Eq. tcyc-dose of the paper),

.. math:: t_{cyc} = \max(t_{init} + t_{read} + t_{dead} + d\,\tau + n_p t_p,\; t_{dose}),

with n_p the number of microwave pulses (d + 1 for QSP and Ramsey; see
:attr:`~nv_core.programs.PulseProgram.n_pulses`), so a batch of N shots covers N t_cyc of lab
time; consecutive batches are contiguous (the start of one is the end of the previous).

Interlock. Laser and microwaves drive a living sample, so the backend enforces ceilings on

.. math:: D_{opt} = \frac{t_{init} + t_{read}}{t_{cyc}}, \qquad
          D_{mw} = \frac{n_p\,t_p}{t_{cyc}}.

Above a ceiling the program is rejected (:class:`~nv_core.errors.InterlockError` with field
``'optical_duty'`` or ``'microwave_duty'``), or, with ``on_duty_violation='stretch'``, run with
its dose floor raised to t_dose' = max(t_laser / D_opt,max, n_p t_p / D_mw,max), the least
cycle that meets both ceilings (the idle time grows, nothing else changes); the
:class:`ArmReport` carries the stretched program and the stretch factor t_cyc' / t_cyc.
"""

import abc
from collections import deque
from dataclasses import dataclass
import math
import numbers
import time
from typing import Callable, Optional

import numpy as np
from nv_core.errors import InterlockError, LimitError, OptionError, ProgramError
from nv_core.programs import MAX_DEPTH, MAX_SHOTS, PulseProgram

#: Values of :attr:`BackendLimits.on_duty_violation`.
DUTY_POLICIES = ('reject', 'stretch')


@dataclass(frozen=True)
class BackendLimits:
    """
    Resource limits and safety ceilings of a backend (frozen, validated).

    Attributes
    ----------
    max_depth
        Largest program depth d accepted (default :data:`~nv_core.programs.MAX_DEPTH`, 100).
    max_shots_per_batch
        Largest number of shots of one batch, for a program's ``shots`` and for
        :meth:`Backend.run` (default :data:`~nv_core.programs.MAX_SHOTS`, 1e9).
    max_programs_per_s
        Rate r > 0 of programs armed (accepted) on the backend's wall clock (default 100):
        at most floor(r) within any 1 s window for r >= 1, at most one within any 1 / r
        seconds for r < 1 (see :class:`ProgramRateLimiter`); a rejected program does not
        count.
    optical_duty_max
        Ceiling on the optical duty (t_init + t_read) / t_cyc, in (0, 1] (default 1: off).
    microwave_duty_max
        Ceiling on the microwave duty n_p t_p / t_cyc, in (0, 1] (default 1: off).
    on_duty_violation
        ``'reject'`` (default) or ``'stretch'`` (raise t_dose_s to meet the ceilings).

    """

    max_depth: int = MAX_DEPTH
    max_shots_per_batch: int = MAX_SHOTS
    max_programs_per_s: float = 100.0
    optical_duty_max: float = 1.0
    microwave_duty_max: float = 1.0
    on_duty_violation: str = 'reject'

    def __post_init__(self) -> None:
        for name, upper in (('max_depth', MAX_DEPTH), ('max_shots_per_batch', MAX_SHOTS)):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, numbers.Integral)
                    or not 1 <= value <= upper):
                raise OptionError(f'{name}: expected an integer in [1, {upper}], got {value!r}')
            object.__setattr__(self, name, int(value))
        rate = self.max_programs_per_s
        if isinstance(rate, bool) or not isinstance(rate, numbers.Real) or not rate > 0.0:
            raise OptionError(f'max_programs_per_s: expected a number > 0, got {rate!r}')
        object.__setattr__(self, 'max_programs_per_s', float(rate))
        for name in ('optical_duty_max', 'microwave_duty_max'):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, numbers.Real)
                    or not 0.0 < value <= 1.0):
                raise OptionError(f'{name}: expected a number in (0, 1], got {value!r}')
            object.__setattr__(self, name, float(value))
        if self.on_duty_violation not in DUTY_POLICIES:
            raise OptionError(f'on_duty_violation: expected one of {list(DUTY_POLICIES)}, '
                              f'got {self.on_duty_violation!r}')


def optical_duty(program: PulseProgram) -> float:
    """Return the optical duty (t_init + t_read) / t_cyc of ``program`` (laser-on fraction)."""
    return (program.t_init_s + program.t_read_s) / program.cycle_time_s


def microwave_duty(program: PulseProgram) -> float:
    """Return the microwave duty n_p t_p / t_cyc of ``program`` (pulse-on fraction)."""
    return program.n_pulses * program.t_p_s / program.cycle_time_s


@dataclass(frozen=True)
class ArmReport:
    """
    What :meth:`Backend.arm` accepted.

    Attributes
    ----------
    program
        The program actually run (``requested`` with ``t_dose_s`` raised if stretched).
    requested
        The program as armed.
    stretch_factor
        t_cyc(program) / t_cyc(requested), 1.0 if not stretched.
    optical_duty, microwave_duty
        Duties of the program actually run.
    cycle_time_s
        Its cycle time t_cyc [s] (Eq. tcyc-dose); every shot covers this much lab time.
    content_hash
        ``program.content_hash()`` (the program run, so a stretched one has its own hash).

    """

    program: PulseProgram
    requested: PulseProgram
    stretch_factor: float
    optical_duty: float
    microwave_duty: float
    cycle_time_s: float
    content_hash: str

    @property
    def stretched(self) -> bool:
        """Whether the interlock stretched the cycle."""
        return self.program is not self.requested


@dataclass(frozen=True, eq=False)
class Batch:
    """
    One batch of shots of the armed program: the count histogram and its lab-time span.

    Compared by identity (it holds an array); compare fields explicitly.

    Attributes
    ----------
    histogram
        Read-only int64 array, ``histogram[k]`` = shots that gave k photons (trimmed to the last
        non-zero bin, length >= 1); ``histogram.sum() == shots``.
    shots
        Number of shots N.
    program_hash
        Content hash of the program run (:attr:`ArmReport.content_hash`).
    batch_seq
        Index of the batch since the backend was created (0, 1, 2, ...).
    lab_start_s, lab_end_s
        Lab time the batch covered [s]: lab_end_s - lab_start_s = N t_cyc.
    true_temperature_k
        Simulator only, for evaluation: the true temperature at the batch's midpoint [K]
        (mean over the sub-steps if the simulator uses several; ``None`` from hardware).
    true_z
        Simulator only: the true <sigma_z> the counts were drawn with (mean over sub-steps).

    """

    histogram: np.ndarray
    shots: int
    program_hash: str
    batch_seq: int
    lab_start_s: float
    lab_end_s: float
    true_temperature_k: Optional[float] = None
    true_z: Optional[float] = None


def apply_limits(program: PulseProgram, limits: BackendLimits) -> ArmReport:
    """
    Check ``program`` against ``limits`` and the interlock; return what would run.

    The checks every backend applies in :meth:`Backend.arm` (the rate of programs aside, which
    needs the backend's clock). Order: depth, shots, then the interlock.

    Raises
    ------
    ProgramError
        ``program`` is not a :class:`~nv_core.programs.PulseProgram`.
    LimitError
        Depth (field ``'depth'``) or shots (``'shots'``) above the limits.
    InterlockError
        A duty above its ceiling with ``on_duty_violation='reject'`` (field
        ``'optical_duty'`` or ``'microwave_duty'``).

    """
    if not isinstance(program, PulseProgram):
        raise ProgramError('program', f'expected a PulseProgram, got {type(program).__name__}')
    if program.depth > limits.max_depth:
        raise LimitError('depth', f'expected a depth <= {limits.max_depth} (backend limit), '
                         f'got {program.depth}')
    if program.shots > limits.max_shots_per_batch:
        raise LimitError('shots', f'expected shots <= {limits.max_shots_per_batch} per batch '
                         f'(backend limit), got {program.shots}')
    laser_s = program.t_init_s + program.t_read_s
    pulses_s = program.n_pulses * program.t_p_s
    t_cyc = program.cycle_time_s
    needed = _least_cycle(laser_s, limits.optical_duty_max)
    needed = max(needed, _least_cycle(pulses_s, limits.microwave_duty_max))
    run = program
    if needed > t_cyc:
        if limits.on_duty_violation == 'reject':
            for name, busy, ceiling in (('optical_duty', laser_s, limits.optical_duty_max),
                                        ('microwave_duty', pulses_s, limits.microwave_duty_max)):
                if busy / t_cyc > ceiling:
                    raise InterlockError(
                        name, f'{busy / t_cyc:.6g} exceeds the ceiling {ceiling:.6g} '
                        f'(t_cyc {t_cyc:.6g} s); a t_dose_s >= {needed:.6g} s meets it')
        run = program.replace(t_dose_s=needed)
    return ArmReport(program=run, requested=program,
                     stretch_factor=run.cycle_time_s / t_cyc,
                     optical_duty=optical_duty(run), microwave_duty=microwave_duty(run),
                     cycle_time_s=run.cycle_time_s, content_hash=run.content_hash())


def batch_shots(shots: Optional[int], program: PulseProgram, limits: BackendLimits) -> int:
    """
    Return the shots of a batch: ``shots``, or the program's if ``None``.

    What every :meth:`Backend.run` checks: an integer in [1, ``limits.max_shots_per_batch``],
    else :class:`~nv_core.errors.LimitError` (field ``'shots'``).
    """
    shots = program.shots if shots is None else shots
    if (isinstance(shots, bool) or not isinstance(shots, numbers.Integral)
            or not 1 <= shots <= limits.max_shots_per_batch):
        raise LimitError('shots', f'expected an integer in [1, '
                         f'{limits.max_shots_per_batch}], got {shots!r}')
    return int(shots)


def _least_cycle(busy_s: float, ceiling: float) -> float:
    # The least t_cyc with busy / t_cyc <= ceiling in floating point.
    if busy_s <= 0.0:
        return 0.0
    t = busy_s / ceiling
    while busy_s / t > ceiling:
        t = math.nextafter(t, math.inf)
    return t


class ProgramRateLimiter:
    """
    At most ``rate`` accepted programs per second of a wall clock, over a sliding window.

    The rule, for a rate r > 0: with r >= 1, at most floor(r) programs within any 1 s
    window (a non-integer rate rounds down: 2.5 allows 2 per second); with r < 1, at most
    one program within any 1 / r seconds (0.01: one per 100 s). In both cases at least one
    program is always allowed per window, and a window is half-open: a program accepted at
    wall time t leaves it at t + window. Only :meth:`record` counts a program, so a
    rejected one never uses up the allowance. An infinite rate sets no limit.

    ``clock`` returns seconds (default :func:`time.monotonic`); pass another for tests.
    """

    def __init__(self, rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        self._rate = float(rate)
        if not self._rate > 0.0:
            raise OptionError(f'max_programs_per_s: expected a number > 0, got {rate!r}')
        #: Programs allowed per window, and the window [s].
        self.capacity = max(1, int(min(self._rate, 2.0 ** 62)))     # floor; inf: no limit
        self.window_s = 1.0 if self._rate >= 1.0 else 1.0 / self._rate
        self._clock = clock
        self._times = deque()

    def check(self) -> float:
        """
        Return the wall time now if one more program is within the rate.

        Raises :class:`~nv_core.errors.LimitError` (field ``'program'``) otherwise.
        """
        now = float(self._clock())
        while self._times and now - self._times[0] >= self.window_s:
            self._times.popleft()
        if len(self._times) >= self.capacity:
            noun = 'program' if self.capacity == 1 else 'programs'
            raise LimitError('program', f'expected at most {self.capacity} {noun} within '
                             f'{self.window_s:g} s (backend limit max_programs_per_s '
                             f'{self._rate:g})')
        return now

    def record(self, now: float) -> None:
        """Count a program accepted at wall time ``now``."""
        self._times.append(now)


class Backend(abc.ABC):
    """
    A pulse-program executor: arm a program, run batches of shots, report lab time.

    Contract (every implementation, simulated or hardware):

    * :attr:`limits` are fixed for the backend's life.
    * :meth:`arm` validates the program (``apply_limits`` plus the rate of programs) and
      either raises a :class:`~nv_core.errors.ProgramError` subclass naming the field and the
      reason, leaving the running program untouched, or replaces it from the next batch on and
      returns the :class:`ArmReport`.
    * :meth:`run` executes N shots of the armed program (N = the program's ``shots`` by
      default) and returns a :class:`Batch` whose lab span is N t_cyc and starts where the
      previous batch ended; before any ``arm`` it raises
      :class:`~nv_core.errors.NotArmedError`.
    * Errors are typed (:class:`~nv_core.errors.NVCoreError`); a rejected program never
      stops the backend.
    """

    @property
    @abc.abstractmethod
    def limits(self) -> BackendLimits:
        """Resource limits and interlock ceilings of this backend."""

    @property
    @abc.abstractmethod
    def lab_time_s(self) -> float:
        """Lab time [s] at the end of the last batch (where the next one starts)."""

    @property
    @abc.abstractmethod
    def armed(self) -> Optional[ArmReport]:
        """Report of the running program, ``None`` while idle."""

    @abc.abstractmethod
    def arm(self, program: PulseProgram) -> ArmReport:
        """Validate ``program`` and run it from the next batch on; return what runs."""

    @abc.abstractmethod
    def run(self, shots: Optional[int] = None) -> Batch:
        """Execute ``shots`` shots (default: the program's) and return the batch."""
