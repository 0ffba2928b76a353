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
Tests of the device rules of nv_pulse_streamer: each rule rejects with the field named.

One class per device rule: a violating program (or, for a rule the compiler
meets by construction, a hand-made ``pulsestreamer.Sequence`` given to ``validate_sequence``
or parts given to ``assemble``) raises ``CompileError`` with its ``field`` and reason, and a
program or sequence at the boundary passes, so that every check can fail. Then the interlock
of the backend on the device, and the errors of the hardware configuration.
"""

import math
from pathlib import Path

import numpy as np
from nv_core.errors import InterlockError
from nv_core.programs import qsp, ramsey, spin_echo
from nv_core.simulation import BackendLimits, ConstantTrajectory
from nv_pulse_streamer.compiler import assemble, compile_program, validate_sequence
from nv_pulse_streamer.config import (ANALOG_ROLES, DIGITAL_ROLES, HardwareConfig,
                                      load_config, load_parameters)
from nv_pulse_streamer.device import PulseStreamerBackend
from nv_pulse_streamer.errors import CompileError, ConfigError
from nv_pulse_streamer.simulated_device import (make_sample, SimulatedCounter,
                                                SimulatedPulseStreamer)
from pulsestreamer import Sequence
import pytest

NS = 1e-9
US = 1e-6
CONFIG = HardwareConfig()
F_SOURCE = CONFIG.mw_source_frequency_hz
SHIPPED_YAML = (Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'nv_pulse_streamer'
                / 'config' / 'pulse_streamer.yaml')


def _ramsey(tau_s=1 * US, phase_rad=0.0, **timing):
    timing.setdefault('mw_frequency_hz', F_SOURCE)
    return ramsey(tau_s, phase_rad, **timing)


def _qsp(euler_rad, tau_s=1 * US, **timing):
    timing.setdefault('mw_frequency_hz', F_SOURCE)
    return qsp(euler_rad, tau_s, **timing)


def _no_pulses(tau_s):
    # A depth-1 program without rotations: no microwave pulse, only the tau rounding matters.
    return _qsp([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], tau_s)


def _shot(duration_ns, config=CONFIG, **patterns):
    """
    Return a hand-made one-shot sequence: every role's channel set for ``duration_ns``.

    ``patterns`` maps a role to its ``[(duration_ns, level), ...]``; other roles stay 0.
    """
    sequence = Sequence()
    for role in DIGITAL_ROLES:
        sequence.setDigital(config.channel(role),
                            patterns.get(role, [(duration_ns, 0)]))
    for role in ANALOG_ROLES:
        sequence.setAnalog(config.channel(role),
                           patterns.get(role, [(duration_ns, 0.0)]))
    return sequence


def _rises(compiled, role):
    return [t for t, level in compiled.edges(role) if level]


def _error(excinfo, field, phrase):
    error = excinfo.value
    assert error.field == field, str(error)
    assert phrase in error.reason, str(error)


# ----------------------------------------------------------------- 1. whole nanoseconds
class TestWholeNanoseconds:
    """Edges are absolute times rounded once; tau is played (and reported) in whole ns."""

    def test_first_pulse_rounded_from_absolute_time(self):
        # round(1000.4 + 0.4) = 1001; round(1000.4) + round(0.4) = 1000 (and truncation 1000).
        compiled = compile_program(_ramsey(t_init_s=1000.4 * NS, t_dead_s=0.4 * NS), CONFIG)
        assert compiled.lead_ns == 0
        assert _rises(compiled, 'mw_switch')[0] == 1001
        assert compiled.edges('laser')[:2] == [(0, 1.0), (1000, 0.0)]

    def test_tau_rounded_not_truncated(self):
        compiled = compile_program(_ramsey(1000.6 * NS), CONFIG)
        rises = _rises(compiled, 'mw_switch')
        assert rises[1] - rises[0] == 1001
        np.testing.assert_allclose(compiled.program.tau_s, 1001 * NS, rtol=1e-12)
        np.testing.assert_allclose(compiled.requested.tau_s, 1000.6 * NS, rtol=1e-12)

    def test_whole_tau_kept(self):
        program = _ramsey(1000 * NS)
        compiled = compile_program(program, CONFIG)
        assert compiled.program == program

    def test_tau_rounding_to_one_ns_passes(self):
        compiled = compile_program(_no_pulses(0.6 * NS), CONFIG)
        np.testing.assert_allclose(compiled.program.tau_s, 1 * NS, rtol=1e-12)

    @pytest.mark.parametrize('name, value', [
        pytest.param('laser_delay_s', 100e-9, id='laser-delay'),
        pytest.param('mw_switch_delay_s', 30e-9, id='switch-delay'),
        pytest.param('iq_settle_s', 21e-9, id='settle'),
        pytest.param('gate_start_s', 1e-9, id='gate-start'),
    ])
    def test_whole_ns_config_passes(self, name, value):
        assert getattr(HardwareConfig(**{name: value}), name) == value


class TestWholeNanosecondsErrors:
    """A tau that rounds to 0 ns and configuration times off the ns grid are rejected."""

    @pytest.mark.parametrize('tau_s', [
        pytest.param(0.4 * NS, id='0.4ns'),
        pytest.param(1e-12, id='1ps'),
    ])
    def test_tau_rounds_to_zero(self, tau_s):
        program = _no_pulses(tau_s)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, 'tau_s', 'rounds to 0 ns')

    @pytest.mark.parametrize('name, value', [
        pytest.param('laser_delay_s', 100.5e-9, id='laser-delay'),
        pytest.param('mw_switch_delay_s', 30.2e-9, id='switch-delay'),
        pytest.param('iq_settle_s', 20.5e-9, id='settle'),
        pytest.param('gate_start_s', 0.3e-9, id='gate-start'),
        pytest.param('sync_pulse_s', 10.5e-9, id='sync-pulse'),
    ])
    def test_config_time_not_whole_ns(self, name, value):
        with pytest.raises(ConfigError) as excinfo:
            HardwareConfig(**{name: value})
        _error(excinfo, name, 'whole nanoseconds')


# ------------------------------------------------------------- 2. digital pulses >= 2 ns
class TestMinDigitalPulse:
    """Laser windows and pulses of min_digital_pulse_s (2 ns) pass; the wrap joins levels."""

    def test_init_of_two_ns_passes(self):
        compiled = compile_program(_ramsey(t_init_s=2 * NS), CONFIG)
        laser = compiled.played.windows['laser']
        assert laser[0][1] - laser[0][0] == 2

    def test_readout_of_two_ns_passes(self):
        # A 2 ns readout is legal; the I/Q hold (10 ns) then outlasts the readout window.
        compiled = compile_program(_ramsey(t_read_s=2 * NS), CONFIG)
        laser = compiled.played.windows['laser']
        assert laser[-1][1] - laser[-1][0] == 2

    def test_pulse_of_two_ns_passes(self):
        config = HardwareConfig(rabi_frequency_hz=200e6)
        compiled = compile_program(_ramsey(t_p_s=2 * NS), config)
        assert [off - on for on, off in compiled.played.windows['mw_switch']] == [2, 2]

    @pytest.mark.parametrize('role, pattern', [
        pytest.param('laser', [(10, 0), (2, 1), (88, 0)], id='laser-high'),
        pytest.param('laser', [(10, 1), (2, 0), (88, 1)], id='laser-low'),
        pytest.param('sync', [(2, 1), (98, 0)], id='sync-high'),
    ])
    def test_two_ns_level_passes(self, role, pattern):
        validate_sequence(_shot(100, **{role: pattern}), CONFIG)

    def test_wrap_joins_a_low_end_and_start(self):
        # 1 ns low at the end and at the start are one 2 ns level across the repetition, and
        # next to the outputs' 0 state at the ends of a batch.
        played = validate_sequence(_shot(100, laser=[(1, 0), (98, 1), (1, 0)]), CONFIG)
        assert len(played.runs['laser']) == 3

    def test_high_ends_long_enough_alone_pass(self):
        validate_sequence(_shot(100, laser=[(2, 1), (96, 0), (2, 1)]), CONFIG)

    def test_eight_ns_analog_level_passes(self):
        validate_sequence(_shot(100, i=[(50, 0.0), (8, 0.1), (42, 0.0)]), CONFIG)


class TestMinDigitalPulseErrors:
    """A digital level shorter than 2 ns is rejected: the program field or the channel."""

    def test_high_wrap_join_split_at_the_batch_ends(self):
        # Between shots 1 + 1 ns high are one level, but the first shot of a batch starts
        # with 1 ns high after the idle 0 state (and the last one ends with it).
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(_shot(100, laser=[(1, 1), (98, 0), (1, 1)]), CONFIG)
        _error(excinfo, 'laser', 'a level lasts 1 ns')

    @pytest.mark.parametrize('timing, field', [
        pytest.param({'t_read_s': 1 * NS}, 't_read_s', id='t_read'),
        pytest.param({'t_init_s': 1 * NS}, 't_init_s', id='t_init'),
        pytest.param({'t_init_s': 1.4 * NS}, 't_init_s', id='t_init-rounds-to-1'),
    ])
    def test_short_laser_window(self, timing, field):
        program = _ramsey(**timing)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, field, 'shorter than min_digital_pulse_s')

    def test_short_amplitude_mode_pulse(self):
        program = _ramsey(t_p_s=1 * NS)
        config = HardwareConfig(rabi_frequency_hz=200e6)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, config)
        _error(excinfo, 't_p_s', 'shorter than min_digital_pulse_s')

    @pytest.mark.parametrize('role, pattern', [
        pytest.param('laser', [(10, 0), (1, 1), (89, 0)], id='laser-glitch'),
        pytest.param('laser', [(10, 1), (1, 0), (89, 1)], id='laser-low-gap'),
        pytest.param('laser', [(1, 1), (99, 0)], id='laser-at-start'),
        pytest.param('counter_gate', [(50, 0), (1, 1), (49, 0)], id='gate-glitch'),
        pytest.param('mw_switch', [(50, 0), (1, 1), (49, 0)], id='switch-glitch'),
    ])
    def test_short_digital_level(self, role, pattern):
        sequence = _shot(100, **{role: pattern})
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, role, 'a level lasts 1 ns')

    @pytest.mark.parametrize('role', [
        pytest.param('i', id='i'),
        pytest.param('q', id='q'),
    ])
    def test_short_analog_level(self, role):
        sequence = _shot(100, **{role: [(50, 0.0), (7, 0.1), (43, 0.0)]})
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, role, 'a level lasts 7 ns')


# -------------------------------------------------- 3. analog segments and guard times
class TestIQGuards:
    """Pulses just far enough apart for I/Q holding and settling (and 8 ns levels) pass."""

    def test_exact_minimum_spacing_passes(self):
        # t_p 50 ns, hold 10 + settle 20: centres 80 ns apart leave exactly 30 ns.
        compiled = compile_program(_ramsey(80 * NS, 1.0), CONFIG)
        (on0, off0), (on1, _) = compiled.played.windows['mw_switch']
        assert on1 - off0 == 30
        changes = [t for t, _ in compiled.edges('i')]
        assert off0 + 10 in changes

    def test_min_analog_segment_spacing_passes(self):
        config = HardwareConfig(iq_settle_s=0.0, iq_hold_s=0.0, rabi_frequency_hz=200e6)
        compiled = compile_program(_ramsey(8 * NS, 1.0, t_p_s=2 * NS), config)
        starts = [t for t, _ in compiled.edges('i')]
        assert min(np.diff(starts[1:])) == 8

    def test_level_held_over_settle_and_hold_passes(self):
        # Switch open [100, 150): I set at 80 (settle 20 before), back at 160 (hold 10).
        sequence = _shot(200, mw_switch=[(100, 0), (50, 1), (50, 0)],
                         i=[(80, 0.0), (80, 0.25), (40, 0.0)],
                         q=[(80, 0.0), (80, -0.25), (40, 0.0)])
        played = validate_sequence(sequence, CONFIG)
        assert played.pulses[0].i_v == pytest.approx(0.25, abs=1e-4)


class TestIQGuardsErrors:
    """Pulses too close, and I/Q changes near an open switch, are rejected."""

    def test_pulses_too_close_for_hold_and_settle(self):
        program = _ramsey(79 * NS, 1.0)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, 'tau_s', 'the pulses are 29 ns apart')

    def test_pulses_too_close_for_analog_segment(self):
        config = HardwareConfig(iq_settle_s=0.0, iq_hold_s=0.0, rabi_frequency_hz=200e6)
        program = _ramsey(7 * NS, 1.0, t_p_s=2 * NS)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, config)
        _error(excinfo, 'tau_s', 'min_analog_segment_s (8 ns)')

    @pytest.mark.parametrize('role, pattern', [
        pytest.param('i', [(81, 0.0), (79, 0.25), (40, 0.0)], id='i-within-settle'),
        pytest.param('i', [(80, 0.0), (40, 0.25), (40, 0.3), (40, 0.0)], id='i-while-open'),
        pytest.param('i', [(80, 0.0), (79, 0.25), (41, 0.0)], id='i-within-hold'),
        pytest.param('q', [(81, 0.0), (79, 0.25), (40, 0.0)], id='q-within-settle'),
        pytest.param('q', [(80, 0.0), (40, 0.25), (40, -0.25), (40, 0.0)], id='q-while-open'),
    ])
    def test_level_changes_near_open_switch(self, role, pattern):
        sequence = _shot(200, mw_switch=[(100, 0), (50, 1), (50, 0)], **{role: pattern})
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, role, 'level changes within the 20 ns before or 10 ns after')

    def test_settle_span_leaves_the_shot(self):
        # The switch opens 10 ns into the shot: the 20 ns settling would start before it.
        sequence = _shot(200, mw_switch=[(10, 0), (50, 1), (140, 0)])
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, 'i', 'that span leaves the shot')


# ----------------------------------------------------------------- 4. amplitude limit
class TestAmplitudeLimit:
    """|I|, |Q| up to amplitude_limit_v pass (beta = pi in t_p = 1 / (2 f_Rabi))."""

    def test_pi_at_the_limit_passes(self):
        # 2 pi f_R t_p = pi at 10 MHz and 50 ns: beta = pi needs exactly A_R = 0.5 V.
        compiled = compile_program(_qsp([[0.0, 0.0, 0.0], [0.0, math.pi, 0.0]]), CONFIG)
        np.testing.assert_allclose([p.amplitude_v for p in compiled.pulses], [0.5])
        assert compiled.played.pulses[0].i_v == pytest.approx(0.5, abs=1e-4)

    def test_limit_applies_to_i_and_q_not_the_amplitude(self):
        # beta 4 at the axis pi/4: A = 0.637 V but |I| = |Q| = 0.450 V.
        compiled = compile_program(_qsp([[0.0, 4.0, -math.pi / 4], [0.0, 0.0, 0.0]]),
                                   CONFIG)
        pulse = compiled.pulses[0]
        np.testing.assert_allclose([pulse.i_v, pulse.q_v], [0.4502, 0.4502], atol=1e-4)

    def test_detuned_pulse_within_limit_passes(self):
        # beta 3.5 at the axis 0 needs A = 0.557 V; 0.625 MHz detuned, block 2's drive phase
        # is advanced by 2 pi 0.625e6 200e-9 = pi / 4, so |I| = |Q| = 0.394 V are played.
        program = _qsp([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 3.5, 0.0]], 100 * NS,
                       mw_frequency_hz=F_SOURCE + 0.625e6)
        compiled = compile_program(program, CONFIG)
        pulse = compiled.played.pulses[0]
        np.testing.assert_allclose([pulse.i_v, pulse.q_v], [0.394, 0.394], atol=1e-3)

    def test_sequence_at_the_limit_passes(self):
        validate_sequence(_shot(100, i=[(50, 0.0), (50, 0.5)], q=[(50, 0.0), (50, -0.5)]),
                          CONFIG)

    def test_config_limits_pass(self):
        config = HardwareConfig(amplitude_limit_v=1.0, rabi_amplitude_v=1.0)
        assert (config.amplitude_limit_v, config.rabi_amplitude_v) == (1.0, 1.0)


class TestAmplitudeLimitErrors:
    """A rotation needing |I| or |Q| above the limit names euler_rad and its block."""

    def test_beta_too_large_for_t_p(self):
        program = _qsp([[0.0, 0.0, 0.0], [0.0, 3.5, 0.0]])
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, 'euler_rad', 'block 1: beta 3.5 rad in 50 ns')

    def test_negative_beta_too_large(self):
        program = _qsp([[0.0, -3.2, 0.0], [0.0, 0.0, 0.0]])
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, 'euler_rad', 'block 0')

    def test_detuned_pulse_above_limit(self):
        # beta 4 at the axis pi/4 (|I| = |Q| = 0.450 V in the program's frame), 0.625 MHz
        # detuned: the drive phase of block 2 is pi/4 + pi/4, so |Q| = 0.637 V is needed.
        program = _qsp([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 4.0, -math.pi / 4]],
                       100 * NS, mw_frequency_hz=F_SOURCE + 0.625e6)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, 'euler_rad', 'block 2')

    @pytest.mark.parametrize('role', [
        pytest.param('i', id='i'),
        pytest.param('q', id='q'),
    ])
    def test_sequence_above_limit(self, role):
        sequence = _shot(100, **{role: [(50, 0.0), (50, -0.8)]})
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, role, 'exceeds amplitude_limit_v 0.5 V')

    def test_limit_above_device_range(self):
        with pytest.raises(ConfigError) as excinfo:
            HardwareConfig(amplitude_limit_v=1.2)
        _error(excinfo, 'amplitude_limit_v', 'device range')

    def test_rabi_amplitude_above_limit(self):
        with pytest.raises(ConfigError) as excinfo:
            HardwareConfig(rabi_amplitude_v=0.6, amplitude_limit_v=0.5)
        _error(excinfo, 'rabi_amplitude_v', 'at most amplitude_limit_v')


# ---------------------------------------------------------------- 5. sequence steps
def _depth10():
    rng = np.random.default_rng(0)
    return _qsp(rng.uniform(-1.5, 1.5, (11, 3)), 500 * NS)


class TestSequenceSteps:
    """A program of exactly max_sequence_steps steps passes (and with the default 2e6)."""

    def test_default_limit_passes(self):
        compiled = compile_program(_depth10(), CONFIG)
        assert 20 < compiled.steps == len(compiled.sequence.getData())

    def test_exact_limit_passes(self):
        steps = compile_program(_depth10(), CONFIG).steps
        compiled = compile_program(_depth10(), HardwareConfig(max_sequence_steps=steps))
        assert compiled.steps == steps


class TestSequenceStepsErrors:
    """More steps than max_sequence_steps: 'depth' for a program, 'sequence' for a sequence."""

    def test_program_too_many_steps(self):
        program = _depth10()
        config = HardwareConfig(max_sequence_steps=20)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, config)
        _error(excinfo, 'depth', 'more than max_sequence_steps 20')

    def test_one_step_too_many(self):
        program = _depth10()
        config = HardwareConfig(max_sequence_steps=compile_program(program, CONFIG).steps - 1)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, config)
        _error(excinfo, 'depth', 'more than max_sequence_steps')

    def test_sequence_too_many_steps(self):
        sequence = _shot(100, laser=[(20, 1), (20, 0), (20, 1), (40, 0)])
        config = HardwareConfig(max_sequence_steps=3)
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, config)
        _error(excinfo, 'sequence', '4 steps, more than max_sequence_steps 3')


# --------------------------------------------------------------- 6. delays, lead pad
DELAYED = HardwareConfig(laser_delay_s=500e-9)


class TestDelays:
    """Edges move earlier by their delay behind a lead pad; the period grows if needed."""

    def test_laser_programmed_earlier_than_switch(self):
        plain = compile_program(_ramsey(), CONFIG)
        delayed = compile_program(_ramsey(), DELAYED)
        for compiled, expected in ((plain, 0), (delayed, 500)):
            laser_off = compiled.edges('laser')[1][0]
            assert _rises(compiled, 'mw_switch')[0] - laser_off == expected
        assert delayed.lead_ns == 500
        assert all(t >= 0 for role in DIGITAL_ROLES + ANALOG_ROLES
                   for t, _ in delayed.edges(role))

    def test_effective_windows_shifted_by_lead(self):
        plain = compile_program(_ramsey(), CONFIG)
        delayed = compile_program(_ramsey(), DELAYED)
        assert plain.lead_ns == 0
        for role in DIGITAL_ROLES:
            shifted = [(on + 500, off + 500) for on, off in plain.played.windows[role]]
            assert delayed.played.windows[role] == shifted, role

    def test_period_lengthened_without_idle(self):
        program = _ramsey()
        compiled = compile_program(program, DELAYED)
        assert compile_program(program, CONFIG).period_ns == 3400
        assert compiled.period_ns == 500 + 3350
        np.testing.assert_allclose(compiled.program.t_dose_s, 3850 * NS, rtol=1e-12)
        np.testing.assert_allclose(compiled.program.cycle_time_s, compiled.period_ns * NS,
                                   rtol=1e-12)
        assert compiled.requested.t_dose_s == program.t_dose_s == 0.0

    @pytest.mark.parametrize('t_dose_s', [
        pytest.param(3850 * NS, id='exactly-the-need'),
        pytest.param(5 * US, id='more'),
    ])
    def test_dose_floor_keeps_period(self, t_dose_s):
        program = _ramsey(t_dose_s=t_dose_s)
        compiled = compile_program(program, DELAYED)
        assert compiled.program == program
        assert compiled.period_ns == round(t_dose_s * 1e9)

    def test_window_ending_at_shot_end_passes(self):
        # Programmed [400, 500) + 500 ns delay = [900, 1000): ends with the shot.
        played = validate_sequence(_shot(1000, laser=[(400, 0), (100, 1), (500, 0)]), DELAYED)
        assert played.windows['laser'] == [(900, 1000)]


class TestDelaysErrors:
    """An effective window (programmed edge + delay) past the end of the shot wraps."""

    @pytest.mark.parametrize('pattern', [
        pytest.param([(600, 0), (100, 1), (300, 0)], id='past-the-end'),
        pytest.param([(401, 0), (100, 1), (499, 0)], id='one-ns-past'),
    ])
    def test_window_wraps(self, pattern):
        sequence = _shot(1000, laser=pattern)
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, DELAYED)
        _error(excinfo, 'laser', 'wraps past the end of the shot')

    def test_switch_window_wraps(self):
        config = HardwareConfig(mw_switch_delay_s=50e-9)
        sequence = _shot(1000, mw_switch=[(900, 0), (60, 1), (40, 0)])
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, config)
        _error(excinfo, 'mw_switch', 'wraps')


# ------------------------------------------------------------ 7. every channel, every part
def _part(duration_ns, laser_level=0):
    return _shot(duration_ns, laser=[(duration_ns, laser_level)])


class TestAssemble:
    """Parts that set every channel for their whole duration concatenate."""

    def test_all_set_equals_concatenation(self):
        first, second = _part(100, 1), _part(60)
        assembled = assemble([first, second], CONFIG)
        assert assembled.getData() == (first + second).getData()
        assert assembled.getDuration() == 160

    def test_single_part_is_itself(self):
        part = _part(100, 1)
        assert assemble([part], CONFIG).getData() == part.getData()


class TestAssembleErrors:
    """A part that leaves a role's channel unset (or set too short) names the role."""

    @pytest.mark.parametrize('role, pattern', [
        pytest.param('laser', None, id='laser-unset'),
        pytest.param('laser', [(50, 1)], id='laser-short'),
        pytest.param('sync', None, id='sync-unset'),
        pytest.param('q', None, id='q-unset'),
        pytest.param('i', [(99, 0.0)], id='i-short'),
    ])
    def test_channel_not_set_in_part(self, role, pattern):
        second = Sequence()
        for other in DIGITAL_ROLES:
            if other != role:
                second.setDigital(CONFIG.channel(other), [(100, 0)])
        for other in ANALOG_ROLES:
            if other != role:
                second.setAnalog(CONFIG.channel(other), [(100, 0.0)])
        if pattern is not None:
            if role in DIGITAL_ROLES:
                second.setDigital(CONFIG.channel(role), pattern)
            else:
                second.setAnalog(CONFIG.channel(role), pattern)
        parts = [_part(100, 1), second]
        with pytest.raises(CompileError) as excinfo:
            assemble(parts, CONFIG)
        _error(excinfo, role, 'part 1 of the sequence sets the')

    def test_no_parts(self):
        with pytest.raises(CompileError) as excinfo:
            assemble([], CONFIG)
        _error(excinfo, 'sequence', 'at least one part')


# -------------------------------------------------------- 8. no microwaves under the laser
GUARDED = HardwareConfig(laser_mw_guard_s=100e-9)


class TestLaserMicrowaveGuard:
    """A dead time covering laser_mw_guard_s passes; the readout waits the guard."""

    def test_dead_time_equal_to_guard_passes(self):
        compiled = compile_program(_ramsey(t_dead_s=100 * NS), GUARDED)
        laser = compiled.played.windows['laser']
        mw = compiled.played.windows['mw_switch']
        assert mw[0][0] - laser[0][1] == 100
        assert laser[1][0] - mw[-1][1] == 100

    @pytest.mark.parametrize('pattern', [
        pytest.param([(100, 0), (30, 1), (70, 0)], id='back-to-back'),
        pytest.param([(200, 0)], id='no-microwaves'),
    ])
    def test_no_overlap_passes(self, pattern):
        validate_sequence(_shot(200, laser=[(100, 1), (100, 0)], mw_switch=pattern), CONFIG)

    def test_guard_kept_on_both_sides_passes(self):
        # Laser [0, 100) and [330, 400); switch [200, 230): 100 ns on either side.
        sequence = _shot(400, laser=[(100, 1), (230, 0), (70, 1)],
                         mw_switch=[(200, 0), (30, 1), (170, 0)])
        validate_sequence(sequence, GUARDED)


class TestLaserMicrowaveGuardErrors:
    """Microwaves under the laser (or within the guard) are rejected."""

    def test_dead_time_shorter_than_guard(self):
        program = _ramsey(t_dead_s=50 * NS)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, GUARDED)
        _error(excinfo, 't_dead_s', 'laser_mw_guard_s')

    def test_dead_time_one_ns_short(self):
        program = _ramsey(t_dead_s=99 * NS)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, GUARDED)
        _error(excinfo, 't_dead_s', 'laser_mw_guard_s')

    def test_overlap(self):
        sequence = _shot(200, laser=[(100, 1), (100, 0)], mw_switch=[(90, 0), (30, 1), (80, 0)])
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, 'mw_switch', 'meet the laser')

    @pytest.mark.parametrize('laser, mw_switch', [
        pytest.param([(100, 1), (230, 0), (70, 1)], [(199, 0), (30, 1), (171, 0)],
                     id='after-the-laser'),
        pytest.param([(100, 1), (229, 0), (71, 1)], [(200, 0), (30, 1), (170, 0)],
                     id='before-the-laser'),
    ])
    def test_within_guard(self, laser, mw_switch):
        sequence = _shot(400, laser=laser, mw_switch=mw_switch)
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, GUARDED)
        _error(excinfo, 'mw_switch', 'guard 100 ns')

    def test_within_guard_of_next_shot(self):
        # Switch [200, 390) ends 10 ns before the next shot's laser (at 400 = 0 + period).
        sequence = _shot(400, laser=[(100, 1), (300, 0)], mw_switch=[(200, 0), (190, 1), (10, 0)])
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, GUARDED)
        _error(excinfo, 'mw_switch', 'meet the laser')


# ----------------------------------------------------------- 9. gate inside the readout
GATED = HardwareConfig(gate_start_s=100e-9, gate_length_s=300e-9)


class TestCounterGate:
    """A gate that fits the readout window passes."""

    def test_gate_fits_readout(self):
        compiled = compile_program(_ramsey(t_read_s=400 * NS), GATED)
        (read_on, read_off) = compiled.played.windows['laser'][1]
        assert compiled.played.windows['counter_gate'] == [(read_on + 100, read_off)]

    def test_gate_to_end_of_window(self):
        config = HardwareConfig(gate_start_s=298e-9)
        compiled = compile_program(_ramsey(t_read_s=300 * NS), config)
        (on, off), = compiled.played.windows['counter_gate']
        assert off - on == 2

    def test_hand_made_gate_on_laser_edges_passes(self):
        validate_sequence(_shot(500, laser=[(100, 0), (300, 1), (100, 0)],
                                counter_gate=[(100, 0), (300, 1), (100, 0)]), CONFIG)


class TestCounterGateErrors:
    """A gate outside the readout window is rejected."""

    @pytest.mark.parametrize('t_read_s', [
        pytest.param(300 * NS, id='300ns'),
        pytest.param(399 * NS, id='one-ns-short'),
    ])
    def test_gate_longer_than_readout(self, t_read_s):
        program = _ramsey(t_read_s=t_read_s)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, GATED)
        _error(excinfo, 't_read_s', 'inside the readout window')

    def test_gate_start_leaves_too_short_a_gate(self):
        program = _ramsey(t_read_s=300 * NS)
        config = HardwareConfig(gate_start_s=299e-9)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, config)
        _error(excinfo, 't_read_s', 'inside the readout window')

    @pytest.mark.parametrize('gate', [
        pytest.param([(99, 0), (200, 1), (201, 0)], id='starts-early'),
        pytest.param([(300, 0), (101, 1), (99, 0)], id='ends-late'),
        pytest.param([(420, 1), (80, 0)], id='outside'),
    ])
    def test_gate_outside_laser(self, gate):
        sequence = _shot(500, laser=[(100, 0), (300, 1), (100, 0)], counter_gate=gate)
        with pytest.raises(CompileError) as excinfo:
            validate_sequence(sequence, CONFIG)
        _error(excinfo, 'counter_gate', 'not inside a laser window')


# ---------------------------------------------------------------- 10. drive frequency
MAX_DETUNING = CONFIG.max_detuning_hz


class TestDriveFrequency:
    """A drive frequency up to max_detuning_hz from the source's carrier passes."""

    @pytest.mark.parametrize('detuning_hz', [
        pytest.param(MAX_DETUNING, id='+max'),
        pytest.param(-MAX_DETUNING, id='-max'),
        pytest.param(0.0, id='resonant'),
    ])
    def test_within_detuning(self, detuning_hz):
        program = _ramsey(mw_frequency_hz=F_SOURCE + detuning_hz)
        assert compile_program(program, CONFIG).program == program


class TestDriveFrequencyErrors:
    """A drive frequency beyond max_detuning_hz names mw_frequency_hz."""

    @pytest.mark.parametrize('detuning_hz', [
        pytest.param(MAX_DETUNING + 1.0, id='+max+1Hz'),
        pytest.param(-MAX_DETUNING - 1.0, id='-max-1Hz'),
        pytest.param(100e6, id='far'),
    ])
    def test_beyond_detuning(self, detuning_hz):
        program = _ramsey(mw_frequency_hz=F_SOURCE + detuning_hz)
        with pytest.raises(CompileError) as excinfo:
            compile_program(program, CONFIG)
        _error(excinfo, 'mw_frequency_hz', 'beyond max_detuning_hz')


# ------------------------------------------------------------------ 11. the interlock
def _backend(**limits):
    transport = SimulatedPulseStreamer()
    sample = make_sample(ConstantTrajectory(305.0), np.random.default_rng(0))
    counter = SimulatedCounter(transport, sample, CONFIG)
    return PulseStreamerBackend(CONFIG, transport, counter, limits=BackendLimits(**limits))


class TestInterlock:
    """The backend's duty interlock applies unchanged: stretch raises t_dose_s."""

    @pytest.mark.parametrize('limits, busy_s, ceiling', [
        pytest.param({'optical_duty_max': 0.2}, 2.3 * US, 0.2, id='optical'),
        pytest.param({'microwave_duty_max': 0.02}, 100 * NS, 0.02, id='microwave'),
    ])
    def test_stretch_raises_dose(self, limits, busy_s, ceiling):
        backend = _backend(on_duty_violation='stretch', **limits)
        report = backend.arm(_ramsey())
        np.testing.assert_allclose(report.program.t_dose_s, busy_s / ceiling, rtol=1e-9)
        assert report.stretched and report.requested == _ramsey()
        assert backend.compiled.period_ns == round(busy_s / ceiling * 1e9)
        np.testing.assert_allclose(backend.compiled.program.cycle_time_s, report.cycle_time_s,
                                   rtol=1e-12)

    def test_within_ceilings_passes(self):
        report = _backend(optical_duty_max=0.7, microwave_duty_max=0.03).arm(_ramsey())
        assert not report.stretched and report.program == _ramsey()


class TestInterlockErrors:
    """A duty above its ceiling is rejected (field the duty); the armed program is kept."""

    @pytest.mark.parametrize('limits, field', [
        pytest.param({'optical_duty_max': 0.2}, 'optical_duty', id='optical'),
        pytest.param({'microwave_duty_max': 0.02}, 'microwave_duty', id='microwave'),
    ])
    def test_reject(self, limits, field):
        backend = _backend(**limits)
        program = _ramsey()
        with pytest.raises(InterlockError) as excinfo:
            backend.arm(program)
        _error(excinfo, field, 'exceeds the ceiling')
        assert backend.armed is None and backend.compiled is None

    @pytest.mark.parametrize('program, error, field', [
        pytest.param(_ramsey(), InterlockError, 'optical_duty', id='interlock'),
        pytest.param(_ramsey(t_dose_s=20 * US, mw_frequency_hz=F_SOURCE + 6e6),
                     CompileError, 'mw_frequency_hz', id='compile'),
    ])
    def test_armed_program_kept(self, program, error, field):
        backend = _backend(optical_duty_max=0.2)
        report = backend.arm(_ramsey(t_dose_s=20 * US))
        compiled = backend.compiled
        with pytest.raises(error) as excinfo:
            backend.arm(program)
        assert excinfo.value.field == field
        assert backend.armed is report and backend.compiled is compiled
        assert backend.armed.program == _ramsey(t_dose_s=20 * US)


# ----------------------------------------------------------- the hardware configuration
class TestHardwareConfig:
    """The shipped parameter file loads; extra node parameters are allowed on request."""

    def test_shipped_file_loads(self):
        assert load_config(SHIPPED_YAML) == HardwareConfig(address='192.168.1.100')

    def test_from_dict_round_trip(self):
        config = HardwareConfig(laser_delay_s=300e-9, pulse_mode='duration')
        assert HardwareConfig.from_dict(config.to_dict()) == config

    def test_extra_allowed(self):
        config = HardwareConfig.from_dict({'transport': 'simulated', 'laser_channel': 4},
                                          allow_extra=True)
        assert config.laser_channel == 4

    def test_other_programs_compile(self):
        compiled = compile_program(spin_echo(2 * US, mw_frequency_hz=F_SOURCE),
                                   HardwareConfig(iq_phase_sign=-1, laser_channel=7))
        assert len(compiled.pulses) == 3


class TestHardwareConfigErrors:
    """Malformed configuration values name the value."""

    @pytest.mark.parametrize('values, field, phrase', [
        pytest.param({'mw_switch_channel': 0}, 'mw_switch_channel', 'already laser_channel',
                     id='duplicate-digital'),
        pytest.param({'q_channel': 0}, 'q_channel', 'already i_channel',
                     id='duplicate-analog'),
        pytest.param({'laser_channel': 8}, 'laser_channel', 'in [0, 7]', id='digital-range'),
        pytest.param({'i_channel': 2}, 'i_channel', 'in [0, 1]', id='analog-range'),
        pytest.param({'iq_phase_sign': 0}, 'iq_phase_sign', '+1 or -1', id='sign-0'),
        pytest.param({'iq_phase_sign': True}, 'iq_phase_sign', '+1 or -1', id='sign-bool'),
        pytest.param({'pulse_mode': 'width'}, 'pulse_mode', 'expected one of', id='mode'),
        pytest.param({'laser_delay_s': -1e-9}, 'laser_delay_s', '>= 0', id='negative-delay'),
        pytest.param({'max_sequence_steps': 2_000_001}, 'max_sequence_steps',
                     'in [1, 2000000]', id='steps'),
    ])
    def test_bad_value(self, values, field, phrase):
        with pytest.raises(ConfigError) as excinfo:
            HardwareConfig(**values)
        _error(excinfo, field, phrase)

    def test_unknown_key(self):
        values = {'laser_channel': 0, 'lazer_delay_s': 1e-7}
        with pytest.raises(ConfigError) as excinfo:
            HardwareConfig.from_dict(values)
        _error(excinfo, 'lazer_delay_s', 'unknown hardware configuration value')

    def test_file_without_ros_parameters(self, tmp_path):
        path = tmp_path / 'bad.yaml'
        path.write_text('/**:\n  laser_channel: 0\n', encoding='utf-8')
        with pytest.raises(ConfigError) as excinfo:
            load_parameters(path)
        _error(excinfo, 'file', 'ros__parameters')

    def test_file_with_two_nodes(self, tmp_path):
        path = tmp_path / 'two.yaml'
        path.write_text('a:\n  ros__parameters: {}\nb:\n  ros__parameters: {}\n',
                        encoding='utf-8')
        with pytest.raises(ConfigError) as excinfo:
            load_parameters(path)
        _error(excinfo, 'file', 'expected one node entry')
