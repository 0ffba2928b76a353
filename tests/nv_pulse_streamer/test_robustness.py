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
Any valid program either compiles into a sequence the device rules accept, or is refused.

Random programs (every protocol, depths 1-40, tau from sub-ns to 100 us, angles of any sign,
odd timings) on random configurations (delays, modes, settle/hold, guard, gate, detuning):
``compile_program`` returns a sequence that ``validate_sequence`` accepts, whose period is the
played program's cycle, whose edges are whole ns within the shot; or it raises a
``CompileError`` with a field and a reason. Never another exception (the vendor client's own
asserts included: one of them, a negative duration, was found this way).
"""

import math

import numpy as np
from nv_core.programs import cpmg, qsp, ramsey, spin_echo
from nv_pulse_streamer.compiler import compile_program, validate_sequence
from nv_pulse_streamer.config import HardwareConfig
from nv_pulse_streamer.errors import CompileError
import pytest

F_SOURCE = 2.87e9


def random_config(rng):
    ns = 1e-9
    return HardwareConfig(
        laser_delay_s=int(rng.integers(0, 800)) * ns,
        mw_switch_delay_s=int(rng.integers(0, 60)) * ns,
        counter_gate_delay_s=int(rng.integers(0, 40)) * ns,
        sync_delay_s=int(rng.integers(0, 20)) * ns, iq_delay_s=int(rng.integers(0, 30)) * ns,
        pulse_mode=str(rng.choice(['amplitude', 'duration'])),
        rabi_frequency_hz=float(rng.uniform(2e6, 60e6)), rabi_amplitude_v=0.5,
        amplitude_limit_v=float(rng.uniform(0.5, 1.0)),
        iq_phase_sign=int(rng.choice([-1, 1])),
        iq_settle_s=int(rng.integers(0, 30)) * ns, iq_hold_s=int(rng.integers(0, 20)) * ns,
        mw_source_frequency_hz=F_SOURCE, max_detuning_hz=5e6,
        laser_mw_guard_s=int(rng.choice([0, 0, 50, 200])) * ns,
        gate_start_s=int(rng.choice([0, 0, 50])) * ns,
        gate_length_s=int(rng.choice([0, 0, 200])) * ns)


def random_program(rng):
    timing = {
        't_p_s': float(rng.choice([1e-9, 4.6e-9, 20e-9, 50e-9, 123.4e-9])),
        't_init_s': float(rng.choice([1.2e-9, 500e-9, 2e-6, 2e-6])),
        't_read_s': float(rng.choice([1e-9, 2.4e-9, 300e-9, 1e-6])),
        't_dead_s': float(rng.choice([0.0, 0.3e-9, 60e-9, 1e-6])),
        't_dose_s': float(rng.choice([0.0, 0.0, 5e-6, 1e-3])),
        'mw_frequency_hz': F_SOURCE + float(rng.uniform(-5.5e6, 5.5e6)),
        'shots': 1000}
    tau = float(10 ** rng.uniform(-9.5, -4))
    kind = rng.integers(4)
    if kind == 0:
        return ramsey(tau, float(rng.uniform(-7, 7)), **timing)
    if kind == 1:
        return spin_echo(2 * tau, float(rng.uniform(-7, 7)), **timing)
    if kind == 2:
        return cpmg(int(rng.integers(1, 8)), 2 * tau * int(rng.integers(1, 8)), **timing)
    depth = int(rng.integers(1, 40))
    angles = rng.uniform(-2 * math.pi, 2 * math.pi, size=(depth + 1, 3))
    angles[rng.random(depth + 1) < 0.1, 1] = 0.0
    return qsp(angles.tolist(), tau, **timing)


@pytest.mark.parametrize('seed', range(8))
def test_random_programs_compile_or_are_refused_with_a_field(seed):
    rng = np.random.default_rng(seed)
    compiled_count = 0
    for _ in range(100):
        config, program = random_config(rng), random_program(rng)
        try:
            compiled = compile_program(program, config)
        except CompileError as error:
            assert error.field and error.reason, repr(error)
            continue
        compiled_count += 1
        played = validate_sequence(compiled.sequence, config)
        assert played.duration_ns == compiled.period_ns
        assert compiled.program.cycle_time_s == pytest.approx(compiled.period_ns * 1e-9,
                                                              rel=1e-12)
        for role, runs in played.runs.items():
            assert runs[0][0] == 0 and runs[-1][1] == compiled.period_ns, role
        assert len(compiled.pulses) == sum(abs(b) > 1e-12 for _, b, _ in program.euler_rad)
    assert compiled_count >= 8            # the generator also makes playable programs
