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
Read a compiled ``pulsestreamer.Sequence`` back: levels, windows and pulses as played.

The inverse of :mod:`~nv_pulse_streamer.compiler`, from nothing but ``getData()`` and the
:class:`~nv_pulse_streamer.config.HardwareConfig`: the device rules of
:func:`~nv_pulse_streamer.compiler.validate_sequence` are checked on it, the golden tests
compare its edges with hand-computed ones, and the simulated counter
(:mod:`~nv_pulse_streamer.simulated_device`) simulates the sample on :func:`played_program`, so a
wrong compiler shows as wrong counts.

Times are integer nanoseconds from the start of the sequence. *Programmed* times are where
the device switches an output; *effective* times are where the effect reaches the sample,
the programmed time plus the channel's delay.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Tuple

import numpy as np
from nv_core.programs import PulseProgram

from .config import ANALOG_ROLES, DIGITAL_ROLES, HardwareConfig
from .errors import CompileError

#: Analog full scale of the client's conversion (the 8/2's DACs resolve 14 bits of it).
ANALOG_FULL_SCALE = 0x7FFF

Run = Tuple[int, int, float]


@dataclass(frozen=True)
class PlayedPulse:
    """
    One microwave pulse as the device plays it.

    Attributes
    ----------
    on_ns, off_ns
        Effective switch-open window [ns from the start of the sequence].
    i_v, q_v
        The I and Q values during the window [V].
    amplitude_v
        sqrt(I^2 + Q^2) [V].
    drive_phase_rad
        Phase of the drive in the source's frame: I = A cos(s phi), Q = A sin(s phi) with s
        the configuration's ``iq_phase_sign``.
    beta_rad
        Rotation angle 2 pi f_Rabi (A / A_Rabi) (off - on) [rad].

    """

    on_ns: int
    off_ns: int
    i_v: float
    q_v: float
    amplitude_v: float
    drive_phase_rad: float
    beta_rad: float

    @property
    def centre_ns(self) -> float:
        """Centre of the window [ns]."""
        return 0.5 * (self.on_ns + self.off_ns)


@dataclass(frozen=True)
class Played:
    """
    A decoded sequence: per-role level runs (programmed), windows (effective), pulses.

    Attributes
    ----------
    duration_ns
        Length of the sequence (one shot) [ns].
    steps
        Rows of ``getData()``.
    runs
        Role -> list of (start_ns, end_ns, level) with the level constant on [start, end),
        programmed times, consecutive runs of different levels, covering [0, duration).
    windows
        Digital role -> effective high windows [(on_ns, off_ns)].
    pulses
        The microwave pulses in time order.

    """

    duration_ns: int
    steps: int
    runs: Dict[str, List[Run]]
    windows: Dict[str, List[Tuple[int, int]]]
    pulses: Tuple[PlayedPulse, ...]

    def edges(self, role: str) -> List[Tuple[int, float]]:
        """Return the programmed edges of ``role``: [(t_ns, level from t on)], from t = 0."""
        return [(start, level) for start, _, level in self.runs[role]]

    def level_at(self, role: str, t_ns: float) -> float:
        """Return the programmed level of ``role`` at time ``t_ns`` (within the sequence)."""
        for start, end, level in self.runs[role]:
            if start <= t_ns < end:
                return level
        raise CompileError(role, f'time {t_ns} ns outside the sequence [0, '
                           f'{self.duration_ns})')


def decode(sequence, config: HardwareConfig) -> Played:
    """Return the :class:`Played` form of ``sequence`` (a ``pulsestreamer.Sequence``)."""
    data = np.asarray(sequence.getData(as_ndarray=True))
    counts = data['count'].astype(np.int64)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    duration = int(counts.sum())
    runs: Dict[str, List[Run]] = {}
    for role in DIGITAL_ROLES:
        bits = (data['digi'].astype(np.int64) >> config.channel(role)) & 1
        runs[role] = _runs(starts, duration, bits.astype(float))
    for role, column in zip(ANALOG_ROLES, _analog_columns(config)):
        runs[role] = _runs(starts, duration, data[column].astype(float) / ANALOG_FULL_SCALE)
    windows = {role: [(s + config.delay_ns(role), e + config.delay_ns(role))
                      for s, e, level in runs[role] if level]
               for role in DIGITAL_ROLES}
    played = Played(duration, len(data), runs, windows, ())
    pulses = tuple(_pulse(played, on, off, config) for on, off in windows['mw_switch'])
    return Played(duration, len(data), runs, windows, pulses)


def _analog_columns(config: HardwareConfig) -> Tuple[str, str]:
    return ('a0' if config.i_channel == 0 else 'a1', 'a0' if config.q_channel == 0 else 'a1')


def _runs(starts: np.ndarray, duration: int, values: np.ndarray) -> List[Run]:
    runs: List[Run] = []
    for start, value in zip(starts.tolist(), values.tolist()):
        if runs and runs[-1][2] == value:
            continue
        if runs:
            runs[-1] = (runs[-1][0], start, runs[-1][2])
        runs.append((start, duration, value))
    return runs


def _pulse(played: Played, on: int, off: int, config: HardwareConfig) -> PlayedPulse:
    delay = config.delay_ns('i')
    i_v = played.level_at('i', min(max(on - delay, 0), played.duration_ns - 1))
    q_v = played.level_at('q', min(max(on - delay, 0), played.duration_ns - 1))
    amplitude = math.hypot(i_v, q_v)
    phase = config.iq_phase_sign * math.atan2(q_v, i_v)
    beta = (2.0 * math.pi * config.rabi_frequency_hz * (amplitude / config.rabi_amplitude_v)
            * (off - on) * 1e-9)
    return PlayedPulse(on, off, i_v, q_v, amplitude, phase, beta)


def played_program(played: Played, config: HardwareConfig, *,
                   tolerance_ns: float = 0.01) -> PulseProgram:
    """
    Return the program the sample sees, in the source's rotating frame.

    Pulses become instantaneous rotations R_phi(beta) = Rz(phi) Rx(beta) Rz(-phi) at their
    centres (the model's convention); the centres must lie on a grid of equal spacing (the
    shortest gap) within ``tolerance_ns``, empty grid points becoming identity blocks; the
    drive frequency is ``mw_source_frequency_hz``; ``t_init_s`` is the first laser window,
    ``t_read_s`` the first counter-gate window, ``t_dose_s`` the sequence length (so the
    cycle time is the device's period) and ``t_p_s`` 0 (the pulses' time is in the
    spacing). With fewer than two pulses there is no free evolution: depth 1 with the pulse
    (if any) and an identity 1 ns later. Centres off a grid raise
    :class:`~nv_pulse_streamer.errors.CompileError` (field ``'mw_switch'``).
    """
    pulses = played.pulses
    laser, gate = played.windows['laser'], played.windows['counter_gate']
    if not laser or not gate:
        raise CompileError('laser' if not laser else 'counter_gate',
                           'expected a laser and a counter-gate window')
    timing = {'t_p_s': 0.0, 'mw_frequency_hz': config.mw_source_frequency_hz,
              't_init_s': (laser[0][1] - laser[0][0]) * 1e-9,
              't_read_s': (gate[0][1] - gate[0][0]) * 1e-9, 't_dead_s': 0.0,
              't_dose_s': played.duration_ns * 1e-9}
    if len(pulses) < 2:
        # No free evolution between pulses: one block (or none) and an identity after 1 ns.
        blocks = [(p.drive_phase_rad, p.beta_rad, -p.drive_phase_rad) for p in pulses]
        blocks = (blocks + [(0.0, 0.0, 0.0)] * 2)[:2]
        return PulseProgram(protocol='qsp', depth=1, tau_s=1e-9, euler_rad=blocks, **timing)
    centres = np.array([p.centre_ns for p in pulses])
    gaps = np.diff(centres)
    base = float(gaps.min())
    slots = np.rint(gaps / base)
    if base <= 0.0 or np.any(np.abs(gaps - slots * base) > tolerance_ns * slots):
        raise CompileError('mw_switch', f'pulse centres {centres.tolist()} ns are not on a '
                           f'grid of equal spacing')
    depth = int(slots.sum())
    tau_ns = (centres[-1] - centres[0]) / depth
    blocks = [(0.0, 0.0, 0.0)] * (depth + 1)
    index = np.concatenate(([0], np.cumsum(slots))).astype(int)
    for k, pulse in zip(index, pulses):
        phase = pulse.drive_phase_rad
        blocks[k] = (phase, pulse.beta_rad, -phase)
    return PulseProgram(protocol='qsp', depth=depth, tau_s=tau_ns * 1e-9, euler_rad=blocks,
                        **timing)
