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
(n) Compiling pulse programs for the Pulse Streamer: time per program, against the vendor floor.

``nv_pulse_streamer.compiler.compile_program`` (plan, virtual Z, drive-frame advance, edges,
the device checks, the read-back that validates them) on Ramsey, a spin echo, the QSP d = 3
and d = 10 targets of the library and a random QSP d = 100, with the default configuration
plus delays. Baseline, same statistic (a warm-up run, then the median of 5 runs): the
**vendor floor**, the least a hand-written lab script does for the same shot -- the finished
per-channel patterns handed to ``pulsestreamer.Sequence.setDigital`` / ``setAnalog`` and
``getData()`` (the client's own merge, which every upload needs), no checks at all. Also: the
shot unrolled for a batch of 10^4 shots with the client's ``Sequence.repeat`` (what a script
without ``n_runs`` would stream) against ``stream(sequence, n_runs=...)``, which sends one
shot; and the compile time next to the batch it serves (10^4 shots of the program).
Results go to ``bench/results/bench_pulse_streamer.json``.
"""

import _common  # noqa: F401  (import paths, nv_pulse_streamer's too; single-threaded BLAS)

import numpy as np  # noqa: I100, I202
from nv_core.library import build_program
from nv_core.programs import qsp, ramsey, spin_echo
from nv_pulse_streamer.compiler import compile_program
from nv_pulse_streamer.config import ANALOG_ROLES, DIGITAL_ROLES, HardwareConfig
from pulsestreamer import Sequence

CONFIG = HardwareConfig(laser_delay_s=300e-9, mw_switch_delay_s=20e-9, iq_delay_s=10e-9,
                        rabi_frequency_hz=20e6, amplitude_limit_v=1.0, rabi_amplitude_v=1.0)
F_MW = CONFIG.mw_source_frequency_hz
BATCH_SHOTS = 10_000


def programs():
    """Return the benchmarked programs, by name."""
    rng = np.random.default_rng(5)
    deep = rng.uniform(-np.pi, np.pi, size=(101, 3))
    deep[:, 1] = rng.uniform(0.5, 3.0, size=101)
    timing = {'mw_frequency_hz': F_MW}
    return {
        'ramsey': ramsey(1e-6, np.pi / 2, **timing),
        'spin_echo': spin_echo(2e-6, 0.0, **timing),
        'qsp d=3': build_program('qsp', depth=3).replace(mw_frequency_hz=F_MW),
        'qsp d=10': build_program('qsp', depth=10).replace(mw_frequency_hz=F_MW),
        'qsp d=100': qsp(deep.tolist(), 400e-9, **timing),
    }


def patterns(compiled):
    """Return the finished per-channel patterns [(duration, level), ...] of a compiled shot."""
    out = {}
    period = compiled.period_ns
    for role in DIGITAL_ROLES + ANALOG_ROLES:
        edges = compiled.edges(role)
        times = [t for t, _ in edges] + [period]
        out[role] = [(times[k + 1] - times[k], level) for k, (_, level) in enumerate(edges)]
    return out


def vendor_floor(pattern_map):
    """Build the shot from finished patterns with the client alone, and merge it."""
    sequence = Sequence()
    for role in DIGITAL_ROLES:
        sequence.setDigital(CONFIG.channel(role),
                            [(d, int(v)) for d, v in pattern_map[role]])
    for role in ANALOG_ROLES:
        sequence.setAnalog(CONFIG.channel(role), pattern_map[role])
    return sequence.getData()


def main():
    """Run the benchmark, print the ratios and write the JSON."""
    _common.header('(n) Pulse Streamer compiler: per program, against the vendor floor')
    results = {'config': 'default + delays 300/20/10 ns', 'batch_shots': BATCH_SHOTS,
               'programs': []}
    for name, program in programs().items():
        compiled = compile_program(program, CONFIG)
        pattern_map = patterns(compiled)
        t_ours = _common.median_time(lambda: compile_program(program, CONFIG), number=20)
        t_floor = _common.median_time(lambda: vendor_floor(pattern_map), number=20)
        batch_s = BATCH_SHOTS * compiled.program.cycle_time_s
        row = {'program': name, 'steps': compiled.steps, 'period_ns': compiled.period_ns,
               'compile_s': t_ours, 'vendor_floor_s': t_floor, 'ratio': t_ours / t_floor,
               'batch_s': batch_s, 'compile_over_batch': t_ours / batch_s}
        print(f'{name:10s}: {compiled.steps:4d} steps, compile {t_ours * 1e3:6.2f} ms, vendor '
              f'floor {t_floor * 1e3:6.2f} ms ({t_ours / t_floor:4.1f}x), batch of '
              f'{BATCH_SHOTS} shots {batch_s * 1e3:6.1f} ms (compile {t_ours / batch_s:.1%})')
        results['programs'].append(row)
    # Unrolled batch (no n_runs) against one shot streamed n_runs times.
    program = programs()['qsp d=10']
    shot = compile_program(program, CONFIG).sequence
    for shots in (100, 1000):
        t_unroll = _common.median_time(lambda: Sequence.repeat(shot, shots).getData(),
                                       repeats=3)
        steps = len(Sequence.repeat(shot, shots).getData())
        print(f'qsp d=10 unrolled x {shots:5d}: {steps:7d} steps, {t_unroll * 1e3:8.1f} ms to '
              f'build (one shot: {len(shot.getData())} steps; n_runs sends it once); '
              f'10^4 shots would be {steps * BATCH_SHOTS // shots} steps')
        results.setdefault('unrolled', []).append(
            {'shots': shots, 'steps': steps, 'build_s': t_unroll})
    _common.write_json('bench_pulse_streamer', results)
    return results


if __name__ == '__main__':
    main()
