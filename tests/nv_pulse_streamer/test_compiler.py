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
The compiler's output, edge by edge, and the physics it plays.

Golden tests: for a Ramsey, a spin echo and a QSP d = 5 program the compiled sequence's
per-channel edges (``getData()`` read back) equal edge lists computed by hand in the comments,
with channel delays, the lead pad, the laser/microwave guard and both pulse modes in play.
Physics: the played pulses (decoded from the sequence alone), composed with the free evolution
in the source's frame, reproduce the program's unitary U_d W ... W U_0 up to the dropped final
z-rotation (virtual Z) and the frame change to the program's drive frequency; and nv_core's
Lindblad response of the decoded program equals the played program's.
"""

import math

import numpy as np
from nv_core.programs import qsp, ramsey, spin_echo
from nv_core.response import response
from nv_core.transduction import qubit_frequency_rad_s
from nv_pulse_streamer import compiler
from nv_pulse_streamer.compiler import compile_program
from nv_pulse_streamer.config import HardwareConfig
from nv_pulse_streamer.played import ANALOG_FULL_SCALE, decode, played_program
from pulsestreamer import Sequence
import pytest

F_SOURCE_HZ = 2.87e9
#: Delays that show in every edge: laser 300 ns, switch 20 ns, I/Q 10 ns; guard 100 ns.
GOLDEN = HardwareConfig(laser_delay_s=300e-9, mw_switch_delay_s=20e-9, iq_delay_s=10e-9,
                        iq_settle_s=20e-9, iq_hold_s=10e-9, laser_mw_guard_s=100e-9,
                        rabi_frequency_hz=10e6, rabi_amplitude_v=0.5, amplitude_limit_v=0.5,
                        mw_source_frequency_hz=F_SOURCE_HZ, max_detuning_hz=5e6)
TIMING = {'t_init_s': 2e-6, 't_read_s': 300e-9, 't_p_s': 50e-9, 'mw_frequency_hz': F_SOURCE_HZ}
LSB = 1.0 / ANALOG_FULL_SCALE


def quantised(volts):
    """Return ``volts`` as the device's 16-bit analog output plays it."""
    return round(volts * ANALOG_FULL_SCALE) / ANALOG_FULL_SCALE


def assert_edges(compiled, expected):
    for role, edges in expected.items():
        got = compiled.edges(role)
        assert [t for t, _ in got] == [t for t, _ in edges], role
        np.testing.assert_allclose([v for _, v in got], [quantised(v) for _, v in edges],
                                   atol=1.01 * LSB, err_msg=role)


class TestGoldenEdges:

    def test_ramsey(self):
        # Effective times (at the sample), before the lead pad: sync [0, 10), laser [0, 2000),
        # t_dead 1000 -> pulses [3000, 3050) and [4000, 4050) (tau 1000 between centres),
        # guard 100 -> readout laser and gate [4150, 4450); I/Q of pulse k set 20 ns before
        # it, back to 0 at 4050 + 10. Lead pad = the largest delay, 300 ns; programmed = lead
        # + effective - delay: laser -300, switch -20, I/Q -10 (+300 each). End 4750 > cycle
        # 4400 ns: the period is 4750 and the played program's t_dose_s says so.
        # A = 0.5 V * (pi / 2) / (2 pi 10 MHz 50 ns) = 0.25 V; pulse 1 about -phi = -pi / 2.
        program = ramsey(1e-6, math.pi / 2, t_dead_s=1e-6, **TIMING)
        compiled = compile_program(program, GOLDEN)
        assert_edges(compiled, {
            'sync': [(0, 0), (300, 1), (310, 0)],
            'laser': [(0, 1), (2000, 0), (4150, 1), (4450, 0)],
            'mw_switch': [(0, 0), (3280, 1), (3330, 0), (4280, 1), (4330, 0)],
            'counter_gate': [(0, 0), (4450, 1)],
            'i': [(0, 0.0), (3270, 0.25), (4270, 0.0)],
            'q': [(0, 0.0), (4270, -0.25), (4350, 0.0)],
        })
        assert (compiled.period_ns, compiled.lead_ns) == (4750, 300)
        assert compiled.program.t_dose_s == pytest.approx(4750e-9, abs=1e-18)
        assert compiled.program.cycle_time_s == pytest.approx(4750e-9, abs=1e-18)
        assert compiled.program.replace(t_dose_s=0.0) == program
        assert compiled.sequence.getDuration() == 4750

    def test_spin_echo(self):
        # pi/2_x - tau - pi_y - tau - pi/2_x (phase 0), tau 1000 ns, t_dead 200 ns: pulses
        # [2200, 2250), [3200, 3250), [4200, 4250); readout [4350, 4650) after the guard;
        # I/Q at 2180, 3180, 4180, back to 0 at 4260. pi_y = Rz(pi/2) Rx(pi) Rz(-pi/2): the
        # frame is -pi/2 at it, so it plays about +pi/2 (Q) at A = 0.5 V; the frames cancel
        # after it and the last pi/2 plays about x again. Programmed: + 300 - delay.
        program = spin_echo(2e-6, 0.0, t_dead_s=200e-9, **TIMING)
        compiled = compile_program(program, GOLDEN)
        assert_edges(compiled, {
            'sync': [(0, 0), (300, 1), (310, 0)],
            'laser': [(0, 1), (2000, 0), (4350, 1), (4650, 0)],
            'mw_switch': [(0, 0), (2480, 1), (2530, 0), (3480, 1), (3530, 0), (4480, 1),
                          (4530, 0)],
            'counter_gate': [(0, 0), (4650, 1)],
            'i': [(0, 0.0), (2470, 0.25), (3470, 0.0), (4470, 0.25), (4550, 0.0)],
            'q': [(0, 0.0), (3470, 0.5), (4470, 0.0)],
        })
        assert compiled.period_ns == 4950

    def test_qsp_depth_5_duration_mode(self):
        # Blocks (alpha, beta, gamma); block 2 has no x-rotation (no pulse), block 3 a
        # negative one. Frames Phi before each x-rotation (sum of the z-angles applied so
        # far, gamma_0, alpha_0, gamma_1, ...): 0.2, 0.7, (1.1), 1.0, 1.8, 1.6 -> axes -0.2,
        # -0.7, -, -1.0 + pi, -1.8, -1.6; final frame 2.2 dropped.
        # Duration mode: |beta| / (2 pi 10 MHz) rounded up to even ns: 0.5 -> 8, 1.0 -> 16,
        # 0.8 -> 14, 1.2 -> 20, 0.9 -> 16 ns; A = 0.5 V |beta| / (2 pi 10 MHz w).
        # Centres c_k = 2204 + 400 k (first pulse starts at t_init + t_dead = 2200): pulses
        # [2200, 2208), [2596, 2612), [3397, 3411), [3794, 3814), [4196, 4212); readout
        # [4312, 4612); I/Q at 2180, 2576, 3377, 3774, 4176, 0 at 4222. Programmed: + 300 -
        # delay (switch +280, I/Q +290, laser +0, gate and sync +300); period 4912 > 4800.
        blocks = [(0.1, 0.5, 0.2), (-0.3, 1.0, 0.4), (0.0, 0.0, 0.7), (0.5, -0.8, -0.1),
                  (0.2, 1.2, 0.3), (0.6, 0.9, -0.4)]
        config = HardwareConfig(**{**GOLDEN.to_dict(), 'pulse_mode': 'duration'})
        program = qsp(blocks, 400e-9, t_dead_s=200e-9, **TIMING)
        compiled = compile_program(program, config)
        axes = [-0.2, -0.7, -1.0 + math.pi, -1.8, -1.6]
        betas = [0.5, 1.0, 0.8, 1.2, 0.9]
        widths = [8, 16, 14, 20, 16]
        amps = [0.5 * b / (2 * math.pi * 10e6 * w * 1e-9) for b, w in zip(betas, widths)]
        i_v = [a * math.cos(x) for a, x in zip(amps, axes)]
        q_v = [a * math.sin(x) for a, x in zip(amps, axes)]
        iq_times = [2470, 2866, 3667, 4064, 4466]
        assert_edges(compiled, {
            'sync': [(0, 0), (300, 1), (310, 0)],
            'laser': [(0, 1), (2000, 0), (4312, 1), (4612, 0)],
            'mw_switch': [(0, 0), (2480, 1), (2488, 0), (2876, 1), (2892, 0), (3677, 1),
                          (3691, 0), (4074, 1), (4094, 0), (4476, 1), (4492, 0)],
            'counter_gate': [(0, 0), (4612, 1)],
            'i': [(0, 0.0)] + list(zip(iq_times, i_v)) + [(4512, 0.0)],
            'q': [(0, 0.0)] + list(zip(iq_times, q_v)) + [(4512, 0.0)],
        })
        assert compiled.period_ns == 4912
        assert [p.block for p in compiled.pulses] == [0, 1, 3, 4, 5]
        assert compiled.final_phase_rad == pytest.approx(2.2)
        np.testing.assert_allclose([p.beta_rad for p in decode(compiled.sequence,
                                                               config).pulses],
                                   betas, rtol=2 * LSB / min(amps))

    def test_compile_returns_the_sequence(self):
        program = ramsey(1e-6, 0.0, t_dead_s=100e-9, **TIMING)
        sequence = compiler.compile(program, GOLDEN)
        assert isinstance(sequence, Sequence)
        assert sequence.getData() == compile_program(program, GOLDEN).sequence.getData()

    def test_idle_time_absorbs_the_lead_pad(self):
        # A dose floor of 10 us leaves idle time: the 300 ns lead pad and the guard fit, the
        # period is the program's cycle and the program plays unchanged.
        program = ramsey(1e-6, 0.0, t_dose_s=10e-6, t_dead_s=100e-9, **TIMING)
        compiled = compile_program(program, GOLDEN)
        assert compiled.period_ns == 10000
        assert compiled.program is program


def rz_matrix(angle):
    """Rz(angle) = exp(-i angle sigma_z / 2) (SU(2), written out: an independent reference)."""
    return np.diag([np.exp(-0.5j * angle), np.exp(0.5j * angle)])


def rx_matrix(angle):
    """Rx(angle) = exp(-i angle sigma_x / 2)."""
    c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
    return np.array([[c, -1j * s], [-1j * s, c]])


def euler_matrix(alpha, beta, gamma):
    """U = Rz(alpha) Rx(beta) Rz(gamma)."""
    return rz_matrix(alpha) @ rx_matrix(beta) @ rz_matrix(gamma)


def program_unitary(program, omega_q_rad_s):
    """U = U_d W ... W U_0 in the program's frame, W = exp(-i theta sigma_z / 2)."""
    theta = (omega_q_rad_s - 2 * math.pi * program.mw_frequency_hz) * program.tau_s
    unitary = euler_matrix(*program.euler_rad[0])
    for block in program.euler_rad[1:]:
        unitary = euler_matrix(*block) @ rz_matrix(theta) @ unitary
    return unitary


def played_unitary(pulses, start_ns, end_ns, omega_q_rad_s, f_source_hz):
    """Pulses (instantaneous at their centres) and free evolution in the source's frame."""
    detuning = omega_q_rad_s - 2 * math.pi * f_source_hz
    unitary, now = np.eye(2, dtype=complex), start_ns
    for pulse in pulses:
        unitary = rz_matrix(detuning * (pulse.centre_ns - now) * 1e-9) @ unitary
        phi = pulse.drive_phase_rad
        unitary = rz_matrix(phi) @ euler_matrix(0.0, pulse.beta_rad, 0.0) @ rz_matrix(-phi) \
            @ unitary
        now = pulse.centre_ns
    return rz_matrix(detuning * (end_ns - now) * 1e-9) @ unitary


def assert_same_up_to_phase(a, b, atol):
    overlap = np.trace(a.conj().T @ b)
    phase = overlap / abs(overlap)
    np.testing.assert_allclose(a * phase, b, atol=atol)


def random_program(rng, depth, *, zero_block=None):
    blocks = rng.uniform(-math.pi, math.pi, size=(depth + 1, 3))
    blocks[:, 1] = rng.uniform(0.3, 3.0, size=depth + 1) * rng.choice([-1, 1], depth + 1)
    if zero_block is not None:
        blocks[zero_block, 1] = 0.0
    detuning = rng.uniform(-4e6, 4e6)
    tau = rng.uniform(200e-9, 3e-6)
    return qsp(blocks.tolist(), tau, t_p_s=60e-9, mw_frequency_hz=F_SOURCE_HZ + detuning)


class TestVirtualZ:
    CASES = [
        pytest.param(1, 'amplitude', 1, None, id='d1-amplitude'),
        pytest.param(3, 'amplitude', -1, None, id='d3-amplitude-sign-'),
        pytest.param(5, 'duration', 1, 2, id='d5-duration-no-pulse-in-block-2'),
        pytest.param(10, 'duration', -1, None, id='d10-duration-sign-'),
        pytest.param(10, 'amplitude', 1, 0, id='d10-no-pulse-in-block-0'),
    ]

    @pytest.mark.parametrize('depth, mode, sign, zero_block', CASES)
    def test_played_pulses_reproduce_the_program_unitary(self, depth, mode, sign, zero_block):
        # From the sequence alone (decode): U_prog = Rz(Phi_d) Rz(-Delta (c_d - c_0)) U_played
        # with Delta = 2 pi (f_mw - f_source) the frame change and Phi_d the dropped frame.
        rng = np.random.default_rng(100 + depth)
        config = HardwareConfig(pulse_mode=mode, iq_phase_sign=sign, amplitude_limit_v=1.0,
                                rabi_amplitude_v=1.0, rabi_frequency_hz=20e6,
                                laser_delay_s=400e-9, mw_switch_delay_s=30e-9,
                                iq_delay_s=12e-9, mw_source_frequency_hz=F_SOURCE_HZ,
                                max_detuning_hz=5e6)
        program = random_program(rng, depth, zero_block=zero_block)
        compiled = compile_program(program, config)
        played = compiled.program
        pulses = decode(compiled.sequence, config).pulses
        assert len(pulses) == depth + 1 - (zero_block is not None)
        first = compiled.pulses[0]
        tau_ns = played.tau_s * 1e9
        c0 = 0.5 * (first.on_ns + first.off_ns) - first.block * tau_ns
        cd = c0 + depth * tau_ns
        delta = 2 * math.pi * (played.mw_frequency_hz - F_SOURCE_HZ)
        for temperature in (300.0, 305.0, 310.0):
            omega_q = float(qubit_frequency_rad_s(temperature))
            expected = program_unitary(played, omega_q)
            got = (rz_matrix(compiled.final_phase_rad) @ rz_matrix(-delta * (cd - c0) * 1e-9)
                   @ played_unitary(pulses, c0, cd, omega_q, F_SOURCE_HZ))
            # 16-bit I/Q: phases and angles good to ~1e-4 rad.
            assert_same_up_to_phase(got, expected, atol=2e-3 * (depth + 1))

    def test_a_wrong_phase_sign_breaks_it(self):
        # The same check, decoding with the other iq_phase_sign: the unitary differs.
        rng = np.random.default_rng(7)
        program = random_program(rng, 3)
        config = HardwareConfig(mw_source_frequency_hz=F_SOURCE_HZ, amplitude_limit_v=1.0,
                                rabi_amplitude_v=1.0, rabi_frequency_hz=20e6,
                                max_detuning_hz=5e6)
        compiled = compile_program(program, config)
        wrong = HardwareConfig(**{**config.to_dict(), 'iq_phase_sign': -1})
        pulses = decode(compiled.sequence, wrong).pulses
        first = compiled.pulses[0]
        c0 = 0.5 * (first.on_ns + first.off_ns)
        cd = c0 + 3 * compiled.program.tau_s * 1e9
        omega_q = float(qubit_frequency_rad_s(305.0))
        delta = 2 * math.pi * (compiled.program.mw_frequency_hz - F_SOURCE_HZ)
        got = (rz_matrix(compiled.final_phase_rad) @ rz_matrix(-delta * (cd - c0) * 1e-9)
               @ played_unitary(pulses, c0, cd, omega_q, F_SOURCE_HZ))
        expected = program_unitary(compiled.program, omega_q)
        overlap = abs(np.trace(got.conj().T @ expected)) / 2
        assert overlap < 0.99


class TestPlayedProgram:

    @pytest.mark.parametrize('mode', ['amplitude', 'duration'])
    def test_lindblad_response_of_the_decoded_program_equals_the_played_one(self, mode):
        # Decoherence (T1 by detailed balance, dephasing) commutes with z-rotations, so the
        # decoded program in the source's frame has the same z(T) as the played program.
        rng = np.random.default_rng(3)
        config = HardwareConfig(pulse_mode=mode, amplitude_limit_v=1.0, rabi_amplitude_v=1.0,
                                rabi_frequency_hz=20e6, laser_delay_s=200e-9,
                                mw_source_frequency_hz=F_SOURCE_HZ,
                                max_detuning_hz=5e6)
        program = random_program(rng, 6)
        compiled = compile_program(program, config)
        decoded = played_program(decode(compiled.sequence, config), config)
        temps = np.linspace(300.0, 310.0, 9)
        np.testing.assert_allclose(response(decoded, temps).z,
                                   response(compiled.program, temps).z, atol=2e-4)
        assert decoded.cycle_time_s == pytest.approx(compiled.program.cycle_time_s,
                                                     abs=1e-18)

    def test_the_ramsey_fringe_of_the_simulated_device_is_the_model_fringe(self):
        # A resonant Ramsey with readout phase pi/2 sits on the fringe's steepest point z ~ 0
        # at the operating temperature, decoded or not.
        program = ramsey(1e-6, math.pi / 2, t_dead_s=100e-9, mw_frequency_hz=F_SOURCE_HZ)
        compiled = compile_program(program, GOLDEN)
        decoded = played_program(decode(compiled.sequence, GOLDEN), GOLDEN)
        temps = np.array([304.9, 305.0, 305.1])
        np.testing.assert_allclose(response(decoded, temps).z,
                                   response(compiled.program, temps).z, atol=2e-4)
