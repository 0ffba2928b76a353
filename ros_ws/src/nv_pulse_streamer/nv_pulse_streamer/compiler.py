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
Compile a pulse program into one shot of a Swabian Pulse Streamer 8/2 (pure, ROS-free).

:func:`compile` returns the ``pulsestreamer.Sequence`` of one shot; the driver streams it
with ``stream(sequence, n_runs=shots)``, so a batch of N shots is N repetitions of one
sequence, never an unrolled one. :func:`compile_program` returns it with what was decided
(:class:`CompiledProgram`: the program as played, the period, the pulses, the edges).

One shot, in the time of the sample (*effective* time; each channel is then programmed
earlier by its delay, see below)::

    sync   |#|
    laser  |##### t_init #####|   t_dead   |             |   |## t_read ##|   idle
    gate                                   |             |   | |# gate #|  |
    mw                                     |#|  tau  |#| .. |#|
    I/Q                              settle [ A_0 ][ A_1 ] ... [A_d] hold

* **Initialisation**: laser on for ``t_init_s``, then the dead time ``t_dead_s`` (which must
  cover the configuration's ``laser_mw_guard_s``).
* **The Euler blocks**: block k's x-rotation is a pulse centred at c_0 + k tau', tau' =
  ``tau_s`` rounded to whole ns (so pulse centres are exactly tau' apart, the free evolution
  W(tau') of the model between instantaneous pulses). In ``'amplitude'`` mode every pulse
  lasts t_p (``t_p_s`` in whole ns) at the amplitude A = A_R |beta| / (2 pi f_R t_p); in
  ``'duration'`` mode it lasts |beta| / (2 pi f_R) rounded up to an even number of ns (the
  centre stays on the grid) at A_R scaled down by the rounding. A block with beta = 0 plays
  no pulse.
* **Virtual Z**: z-rotations are frame changes. With Phi the sum of every z-angle applied
  before it (gamma_0, alpha_0, gamma_1, ... in the order U = U_d W ... W U_0 applies them),
  block k's x-rotation is played about the axis phi_k = -Phi (+ pi for beta < 0), since
  Rx(beta) Rz(Phi) = Rz(Phi) R_{-Phi}(beta) and W commutes with Rz; the last frame change
  Rz(Phi_d) stands before a population readout and is dropped.
* **Drive frame**: the source's carrier is fixed at f_s (``mw_source_frequency_hz``); the
  program's rotating frame at f_mw is realised by advancing each pulse phase by
  2 pi (f_mw - f_s)(c_k - c_0), exact for instantaneous pulses (|f_mw - f_s| <=
  ``max_detuning_hz``). The I/Q values are I = A cos(s phi), Q = A sin(s phi), s =
  ``iq_phase_sign``; they are set ``iq_settle_s`` before the switch opens and held
  ``iq_hold_s`` after it closes (the next pulse's values follow directly, the last pulse's
  return to 0).
* **Readout**: ``laser_mw_guard_s`` after the last pulse, laser on for ``t_read_s`` with the
  counter gate inside it (``gate_start_s``, ``gate_length_s`` of the configuration).
* **Idle**: up to the program's cycle time (its dose floor), in whole ns.

Whole nanoseconds: every edge is computed as an absolute time from the start of the shot and
rounded once (the client would silently truncate durations, and a chain of rounded durations
drifts). Delays: the output of a channel with delay delta is programmed delta earlier; all
edges are shifted by a lead pad of the largest delay (plus any I/Q settling before the
shot), so no shifted edge lands before the shot's start and wraps into the previous one. The
lead pad and the readout guard count against the idle time: the period is the program's cycle
time unless the device needs more, and then the played program has its ``t_dose_s`` raised to
the period (like the interlock's stretch), so counts report the cycle really run.

The played program (:attr:`CompiledProgram.program`) is the requested one with tau' and, if
needed, the raised t_dose: what the counts of the driver carry, so the estimator models what
the device did. Every check a device needs raises :class:`~nv_pulse_streamer.errors.CompileError`
naming the field (see :func:`compile_program` and :func:`validate_sequence`).
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence as SequenceType, Tuple

from nv_core.programs import PulseProgram
from pulsestreamer import Sequence

from .config import ANALOG_ROLES, DIGITAL_ROLES, HardwareConfig, ns
from .errors import CompileError
from .played import ANALOG_FULL_SCALE, decode, Played

#: |beta| below this is no rotation (no pulse played) [rad].
ZERO_ANGLE_RAD = 1e-12
ROLES = DIGITAL_ROLES + ANALOG_ROLES
#: Times closer than this to their whole-ns value are taken as whole (floating-point noise) [s].
ROUNDING_S = 1e-15


@dataclass(frozen=True)
class PulsePlan:
    """
    One x-rotation as compiled (effective times, ns from the start of the shot).

    ``axis_rad`` is the rotation axis in the program's frame (virtual Z), ``drive_phase_rad``
    the phase played in the source's frame (axis plus the drive-frame advance).
    """

    block: int
    on_ns: int
    off_ns: int
    beta_rad: float
    axis_rad: float
    drive_phase_rad: float
    amplitude_v: float
    i_v: float
    q_v: float


@dataclass(frozen=True, eq=False)
class CompiledProgram:
    """
    A compiled program: the sequence of one shot and what it plays.

    Attributes
    ----------
    sequence
        The ``pulsestreamer.Sequence`` of one shot (stream it with ``n_runs=shots``).
    program
        The program as played: the requested one with ``tau_s`` in whole ns and, if the
        device needs a longer cycle, ``t_dose_s`` raised to the period.
    requested
        The program as given.
    period_ns
        Length of one shot [ns] (= ``program.cycle_time_s`` in ns).
    lead_ns
        The lead pad: effective time of the shot's first event [ns].
    pulses
        The x-rotations played (:class:`PulsePlan`), in time order.
    final_phase_rad
        The dropped last frame change Phi_d [rad].
    played
        The sequence read back (:func:`~nv_pulse_streamer.played.decode`).

    """

    sequence: Sequence
    program: PulseProgram
    requested: PulseProgram
    period_ns: int
    lead_ns: int
    pulses: Tuple[PulsePlan, ...]
    final_phase_rad: float
    played: Played

    @property
    def steps(self) -> int:
        """Rows of the sequence (``len(getData())``), at most ``max_sequence_steps``."""
        return self.played.steps

    def edges(self, role: str) -> List[Tuple[int, float]]:
        """Return the programmed edges of ``role`` [(t_ns, level from t on)], from t = 0."""
        return self.played.edges(role)


def compile(program: PulseProgram, config: HardwareConfig):  # noqa: A001
    """Return the ``pulsestreamer.Sequence`` of one shot of ``program`` (see the module)."""
    return compile_program(program, config).sequence


def compile_program(program: PulseProgram, config: HardwareConfig) -> CompiledProgram:
    """
    Compile ``program`` for the device of ``config`` (see the module docstring).

    Raises :class:`~nv_pulse_streamer.errors.CompileError` naming the field:
    ``mw_frequency_hz`` (more than ``max_detuning_hz`` from the source), ``tau_s`` (rounds to
    0 ns; pulses, I/Q settling and holding do not fit between two pulses; an I/Q level
    shorter than ``min_analog_segment_s``), ``t_p_s`` (an amplitude-mode pulse shorter than
    ``min_digital_pulse_s``), ``euler_rad`` (a pulse needs |I| or |Q| above
    ``amplitude_limit_v``), ``t_init_s`` / ``t_read_s`` (a laser window shorter than
    ``min_digital_pulse_s``; the gate not inside the readout window), ``t_dead_s`` (shorter
    than ``laser_mw_guard_s``), ``depth`` (more than ``max_sequence_steps`` steps), or a
    channel name from :func:`validate_sequence`.
    """
    if not isinstance(program, PulseProgram):
        raise CompileError('program', f'expected a PulseProgram, got {type(program).__name__}')
    detuning_hz = program.mw_frequency_hz - config.mw_source_frequency_hz
    if abs(detuning_hz) > config.max_detuning_hz:
        raise CompileError('mw_frequency_hz', f'{program.mw_frequency_hz:.9g} Hz is '
                           f'{detuning_hz:+.6g} Hz from the source at '
                           f'{config.mw_source_frequency_hz:.9g} Hz, beyond max_detuning_hz '
                           f'{config.max_detuning_hz:g}')
    tau_ns = ns(program.tau_s)
    if tau_ns < 1:
        raise CompileError('tau_s', f'{program.tau_s!r} s rounds to 0 ns')
    min_pulse = ns(config.min_digital_pulse_s)
    plans = _plan_rotations(program, config)

    # Initialisation and dead time (absolute times, rounded once).
    init_end = ns(program.t_init_s)
    _check_length('t_init_s', init_end, min_pulse, 'the initialisation laser pulse')
    evolution = ns(program.t_init_s + program.t_dead_s)
    guard = ns(config.laser_mw_guard_s)
    if plans and evolution - init_end < guard:
        raise CompileError('t_dead_s', f'expected t_dead_s >= laser_mw_guard_s '
                           f'{config.laser_mw_guard_s:g} s (microwaves must not reach the '
                           f'sample while the laser is on), got {program.t_dead_s!r}')

    # Pulses on the grid c_k = c_0 + k tau'; c_0 puts the first pulse's start at `evolution`.
    pulses: List[PulsePlan] = []
    if plans:
        first_block, first_width = plans[0][0], plans[0][1]
        centre0_2 = 2 * evolution + first_width - 2 * first_block * tau_ns   # 2 c_0 [ns]
        for block, width, beta, axis, amplitude in plans:
            centre_2 = centre0_2 + 2 * block * tau_ns
            on = (centre_2 - width) // 2
            advance = 2.0 * math.pi * detuning_hz * (block * tau_ns) * 1e-9
            phase = axis + advance
            i_v = amplitude * math.cos(config.iq_phase_sign * phase)
            q_v = amplitude * math.sin(config.iq_phase_sign * phase)
            limit = config.amplitude_limit_v
            if max(abs(i_v), abs(q_v)) > limit * (1 + 1e-12):
                raise CompileError(
                    'euler_rad', f'block {block}: beta {beta:.6g} rad in {width} ns at drive '
                    f'phase {phase:.4g} rad needs |I|, |Q| up to {max(abs(i_v), abs(q_v)):.4g} '
                    f'V, above amplitude_limit_v {limit:g} V (lengthen t_p_s or use '
                    f'pulse_mode duration)')
            pulses.append(PulsePlan(block, on, on + width, beta, axis, phase, amplitude,
                                    i_v, q_v))
        _check_spacing(pulses, config, tau_ns)
        read_on = pulses[-1].off_ns + guard
    else:
        read_on = evolution
    read_off = read_on + ns(program.t_read_s)
    _check_length('t_read_s', read_off - read_on, min_pulse, 'the readout laser pulse')
    gate_on = read_on + ns(config.gate_start_s)
    gate_off = gate_on + ns(config.gate_length_s) if config.gate_length_s else read_off
    if gate_off > read_off or gate_off - gate_on < min_pulse:
        raise CompileError('t_read_s', f'the counter gate (gate_start_s '
                           f'{config.gate_start_s:g} s, gate_length_s '
                           f'{config.gate_length_s:g} s) must lie inside the readout window '
                           f'of {program.t_read_s!r} s and last >= '
                           f'{config.min_digital_pulse_s:g} s')

    # Effective windows and I/Q levels, before the lead pad.
    windows = {'sync': [(0, ns(config.sync_pulse_s))],
               'laser': [(0, init_end), (read_on, read_off)],
               'counter_gate': [(gate_on, gate_off)],
               'mw_switch': [(p.on_ns, p.off_ns) for p in pulses]}
    levels = _iq_levels(pulses, config)
    earliest = min([0] + [t for t, _, _ in levels])
    lead = max(config.delay_ns(role) for role in ROLES) - earliest
    end_eff = lead + max([read_off, ns(config.sync_pulse_s), gate_off]
                         + [t for t, _, _ in levels[-1:]])

    # The period: the program's cycle (tau in whole ns), or more if the device needs it.
    played = program
    if abs(tau_ns * 1e-9 - program.tau_s) > ROUNDING_S:
        played = program.replace(tau_s=tau_ns * 1e-9)
    period = max(int(math.ceil(played.cycle_time_s * 1e9 - 1e-6)), end_eff)
    if abs(period * 1e-9 - played.cycle_time_s) > ROUNDING_S:
        played = played.replace(t_dose_s=period * 1e-9)

    body = _body(windows, levels, lead, end_eff, config)
    parts = [body]
    if period > end_eff:
        idle = Sequence()
        for role in DIGITAL_ROLES:
            idle.setDigital(config.channel(role), [(period - end_eff, 0)])
        for role in ANALOG_ROLES:
            idle.setAnalog(config.channel(role), [(period - end_eff, 0.0)])
        parts.append(idle)
    sequence = assemble(parts, config)
    shifted = tuple(PulsePlan(p.block, p.on_ns + lead, p.off_ns + lead, p.beta_rad,
                              p.axis_rad, p.drive_phase_rad, p.amplitude_v, p.i_v, p.q_v)
                    for p in pulses)
    decoded = decode(sequence, config)
    if decoded.steps > config.max_sequence_steps:
        raise CompileError('depth', f'depth {program.depth} needs {decoded.steps} sequence '
                           f'steps, more than max_sequence_steps {config.max_sequence_steps}')
    validate_sequence(sequence, config, played=decoded)
    final = sum(a + g for a, _, g in program.euler_rad)
    return CompiledProgram(sequence, played, program, period, lead, shifted, final, decoded)


def _plan_rotations(program: PulseProgram,
                    config: HardwareConfig) -> List[Tuple[int, int, float, float, float]]:
    # (block, width_ns, |beta|, axis, amplitude) of every block with a rotation; virtual Z.
    plans = []
    frame = 0.0
    two_pi_f = 2.0 * math.pi * config.rabi_frequency_hz
    min_pulse = ns(config.min_digital_pulse_s)
    for block, (alpha, beta, gamma) in enumerate(program.euler_rad):
        frame += gamma
        if abs(beta) > ZERO_ANGLE_RAD:
            axis = -frame + (math.pi if beta < 0.0 else 0.0)
            if config.pulse_mode == 'amplitude':
                width = ns(program.t_p_s)
                if width < min_pulse:
                    raise CompileError('t_p_s', f'a {program.t_p_s!r} s pulse is shorter '
                                       f'than min_digital_pulse_s '
                                       f'{config.min_digital_pulse_s:g} s')
            else:
                width = 2 * int(math.ceil(abs(beta) / two_pi_f * 0.5e9 - 1e-9))
                width = max(width, 2 * ((min_pulse + 1) // 2))
            amplitude = config.rabi_amplitude_v * abs(beta) / (two_pi_f * width * 1e-9)
            plans.append((block, width, abs(beta), axis, amplitude))
        frame += alpha
    return plans


def _check_length(field: str, length_ns: int, min_ns: int, what: str) -> None:
    if length_ns < min_ns:
        raise CompileError(field, f'{what} lasts {length_ns} ns, shorter than '
                           f'min_digital_pulse_s ({min_ns} ns)')


def _check_spacing(pulses: SequenceType[PulsePlan], config: HardwareConfig,
                   tau_ns: int) -> None:
    settle, hold = ns(config.iq_settle_s), ns(config.iq_hold_s)
    min_segment = ns(config.min_analog_segment_s)
    min_gap = ns(config.min_digital_pulse_s)
    for before, after in zip(pulses, pulses[1:]):
        gap = after.on_ns - before.off_ns
        if gap < max(settle + hold, min_gap) or after.on_ns - before.on_ns < min_segment:
            raise CompileError(
                'tau_s', f'blocks {before.block} and {after.block}: the pulses are {gap} ns '
                f'apart (tau {tau_ns} ns), less than the iq_hold_s + iq_settle_s '
                f'({hold + settle} ns), min_digital_pulse_s ({min_gap} ns) or '
                f'min_analog_segment_s ({min_segment} ns) the device needs')


def _iq_levels(pulses: SequenceType[PulsePlan],
               config: HardwareConfig) -> List[Tuple[int, float, float]]:
    # (t_ns, I, Q) from t on, effective time: each pulse's values from settle before it.
    settle, hold = ns(config.iq_settle_s), ns(config.iq_hold_s)
    levels = [(p.on_ns - settle, p.i_v, p.q_v) for p in pulses]
    if pulses:
        last = pulses[-1]
        back = max(last.off_ns + hold, last.on_ns - settle + ns(config.min_analog_segment_s))
        levels.append((back, 0.0, 0.0))
    return levels


def _body(windows: Dict[str, List[Tuple[int, int]]], levels: List[Tuple[int, float, float]],
          lead: int, end_eff: int, config: HardwareConfig) -> Sequence:
    # The shot up to its last effective event, every channel set over the whole of it.
    body = Sequence()
    for role in DIGITAL_ROLES:
        shift = lead - config.delay_ns(role)
        pattern, now = [], 0
        for on, off in windows[role]:
            pattern += [(on + shift - now, 0), (off - on, 1)]
            now = off + shift
        pattern.append((end_eff - now, 0))
        body.setDigital(config.channel(role), pattern)
    shift = lead - config.delay_ns('i')
    for index, role in enumerate(ANALOG_ROLES):
        pattern, now, value = [], 0, 0.0
        for t, i_v, q_v in levels:
            pattern.append((t + shift - now, value))
            now, value = t + shift, (i_v, q_v)[index]
        pattern.append((end_eff - now, value))
        body.setAnalog(config.channel(role), pattern)
    return body


def assemble(parts: SequenceType[Sequence], config: HardwareConfig) -> Sequence:
    """
    Concatenate ``parts`` after checking that each sets every channel of the configuration.

    The client's concatenation keeps the last level of a channel that a later part does not
    set (a laser left on through the next part): every role's channel must span the whole of
    every part, or :class:`~nv_pulse_streamer.errors.CompileError` names the role.
    """
    if not parts:
        raise CompileError('sequence', 'expected at least one part')
    digital = [(role, config.channel(role)) for role in DIGITAL_ROLES]
    analog = [(role, config.channel(role)) for role in ANALOG_ROLES]
    for number, part in enumerate(parts):
        duration = part.getDuration()
        channels = part.getDigital(as_ndarray=True)
        levels = part.getAnalog(as_ndarray=True)
        for kind, roles, data in (('digital', digital, channels), ('analog', analog, levels)):
            for role, channel in roles:
                set_for = int(data[channel][2][-1])
                if set_for != duration:
                    raise CompileError(role, f'part {number} of the sequence sets the {kind} '
                                       f'channel {channel} ({role}) for {set_for} ns of its '
                                       f'{duration} ns (every part must set every channel)')
    sequence = parts[0]
    for part in parts[1:]:
        sequence = sequence + part
    return sequence


def validate_sequence(sequence: Sequence, config: HardwareConfig, *,
                      played: Optional[Played] = None) -> Played:
    """
    Check one shot's ``sequence`` against the device rules; return it decoded.

    Checked on the sequence itself (also one not made by :func:`compile_program`), each
    raising :class:`~nv_pulse_streamer.errors.CompileError` with the role as the field:
    at most ``max_sequence_steps`` steps (``'sequence'``); every digital level, the wrap to
    the next shot included, lasts >= ``min_digital_pulse_s`` and every analog level >=
    ``min_analog_segment_s``; |I|, |Q| <= ``amplitude_limit_v``; every effective window
    ends within the shot (an edge moved by its delay must not wrap into the next one); no
    microwave window overlaps a laser window (within ``laser_mw_guard_s``:
    ``'mw_switch'``); each counter-gate window lies inside a laser window
    (``'counter_gate'``); the I/Q values are constant from ``iq_settle_s`` before each
    microwave window to ``iq_hold_s`` after it (``'i'`` / ``'q'``).
    """
    played = decode(sequence, config) if played is None else played
    duration = played.duration_ns
    if played.steps > config.max_sequence_steps:
        raise CompileError('sequence', f'{played.steps} steps, more than '
                           f'max_sequence_steps {config.max_sequence_steps}')
    for role in ROLES:
        runs = played.runs[role]
        shortest = ns(config.min_analog_segment_s if role in ANALOG_ROLES
                      else config.min_digital_pulse_s)
        lengths = [end - start for start, end, _ in runs]
        # Between two shots the wrap joins the last and the first level; at the ends of a
        # batch they stand alone next to the outputs' 0 state, so a non-zero one must be
        # long enough by itself.
        ends = [length for length, (_, _, level) in ((lengths[0], runs[0]),
                                                     (lengths[-1], runs[-1])) if level]
        if len(runs) > 1 and runs[0][2] == runs[-1][2]:
            lengths = [lengths[0] + lengths[-1]] + lengths[1:-1]
        if len(runs) > 1 and min(lengths + ends) < shortest:
            raise CompileError(role, f'a level lasts {min(lengths + ends)} ns, shorter than '
                               f'the {shortest} ns the device plays')
        if role in ANALOG_ROLES:
            peak = max(abs(level) for _, _, level in runs)
            if peak > config.amplitude_limit_v + 1.0 / ANALOG_FULL_SCALE:
                raise CompileError(role, f'{peak:.6g} V exceeds amplitude_limit_v '
                                   f'{config.amplitude_limit_v:g} V')
    for role, windows in played.windows.items():
        for on, off in windows:
            if off > duration:
                raise CompileError(role, f'the window [{on}, {off}) ns at the sample, after '
                                   f'the {config.delay_ns(role)} ns delay, wraps past the '
                                   f'end of the shot ({duration} ns)')
    guard = ns(config.laser_mw_guard_s)
    lasers = [(on + shift, off + shift) for on, off in played.windows['laser']
              for shift in (-duration, 0, duration)]          # the shots before and after too
    for on, off in played.windows['mw_switch']:
        for laser_on, laser_off in lasers:
            if on < laser_off + guard and laser_on < off + guard:
                raise CompileError('mw_switch', f'microwaves [{on}, {off}) ns meet the laser '
                                   f'[{laser_on}, {laser_off}) ns at the sample (guard '
                                   f'{guard} ns)')
    for on, off in played.windows['counter_gate']:
        if not any(l_on <= on and off <= l_off for l_on, l_off in played.windows['laser']):
            raise CompileError('counter_gate', f'the gate [{on}, {off}) ns at the sample is '
                               f'not inside a laser window')
    settle, hold = ns(config.iq_settle_s), ns(config.iq_hold_s)
    delay = config.delay_ns('i')
    for on, off in played.windows['mw_switch']:
        start, end = on - settle - delay, off + hold - delay
        for role in ANALOG_ROLES:
            changes = [s for s, _, _ in played.runs[role] if start < s < end]
            if start < 0 or end > duration or changes:
                raise CompileError(role, f'the {role.upper()} level changes within the '
                                   f'{settle} ns before or {hold} ns after the microwave '
                                   f'window [{on}, {off}) ns (or that span leaves the shot)')
    return played
