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
Pulse timing diagrams (``nv-pulse-streamer diagram``): the drawn edges are the sequence's.

Ramsey, spin echo, QSP d = 5 and CPMG-4, compiled with delays on every channel: each row's
step line is compared with the edges read back from the ``pulsestreamer.Sequence``'s own
``getData()`` (decoded here again, independently of the compiler's record); one label per
pulse, tau' marked, no overlapping text; each channel's trace at the sample is its programmed
one later by its delay. The command line: JSON on stdout, a PNG, and one
line with exit code 2 on bad input.
"""

import json
import math

import numpy as np
from nv_core import library
from nv_pulse_streamer import diagram
from nv_pulse_streamer.compiler import compile_program
from nv_pulse_streamer.config import ANALOG_ROLES, DIGITAL_ROLES, HardwareConfig
from nv_pulse_streamer.played import ANALOG_FULL_SCALE
from nv_pulse_streamer.pulse_streamer_node import main as node_main
from nv_recording.replay import text_overlaps
import pytest

CONFIG = HardwareConfig(laser_delay_s=300e-9, mw_switch_delay_s=20e-9, iq_delay_s=10e-9,
                        counter_gate_delay_s=40e-9, sync_delay_s=5e-9, iq_settle_s=20e-9,
                        iq_hold_s=10e-9, laser_mw_guard_s=100e-9, rabi_frequency_hz=10e6,
                        rabi_amplitude_v=0.5, amplitude_limit_v=0.5)
PROGRAMS = {
    'ramsey': {'protocol': 'ramsey'},
    'spin_echo': {'protocol': 'spin_echo'},
    'qsp-5': {'protocol': 'qsp', 'depth': 5},
    'cpmg-4': {'protocol': 'cpmg', 'depth': 4},
}


def _program(spec):
    return library.build_program(**spec, t_init_s=2e-6, t_read_s=300e-9, t_dead_s=1e-6,
                                 t_p_s=50e-9)


def _sequence_edges(sequence, role):
    # The edges of one role straight from getData(): (start_ns, level) where the level changes.
    data = np.asarray(sequence.getData(as_ndarray=True))
    counts = data['count'].astype(np.int64)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    if role in DIGITAL_ROLES:
        values = ((data['digi'].astype(np.int64) >> CONFIG.channel(role)) & 1).astype(float)
    else:
        column = ('a0' if (CONFIG.i_channel if role == 'i' else CONFIG.q_channel) == 0
                  else 'a1')
        values = data[column].astype(float) / ANALOG_FULL_SCALE
    edges = []
    for start, value in zip(starts.tolist(), values.tolist()):
        if not edges or edges[-1][1] != value:
            edges.append((float(start), value))
    return edges, float(counts.sum())


@pytest.mark.parametrize('name', list(PROGRAMS))
def test_the_drawn_edges_are_the_sequences(name):
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    compiled = compile_program(_program(PROGRAMS[name]), CONFIG)
    fig = diagram.draw_shot(compiled, CONFIG)
    try:
        for role in DIGITAL_ROLES + ANALOG_ROLES:
            line = fig.nv_lines[role]
            xs, ys = list(line.get_xdata()), list(line.get_ydata())
            edges, duration = _sequence_edges(compiled.sequence, role)
            assert list(zip(xs[:-1], ys[:-1])) == edges, role
            assert xs[-1] == duration == compiled.period_ns
            # The delay drawn: the same edges, later by the channel's delay (at the sample).
            shifted = fig.nv_at_sample[role]
            delay = CONFIG.delay_ns(role)
            assert delay > 0
            assert list(shifted.get_xdata()) == [x + delay for x in xs], role
            assert list(shifted.get_ydata()) == ys, role
        # One label per pulse with its rotation, tau' marked, no text over another.
        texts = [t.get_text() for t in fig.findobj(Text) if t.get_visible()]
        labels = [t for t in texts if t.endswith(' x') or '@' in t]
        assert len(labels) == len(compiled.pulses) == (
            sum(1 for block in range(compiled.program.depth + 1)
                if abs(compiled.program.euler_rad[block][1]) > 1e-12))
        if len(compiled.pulses) > 1:
            tau = round(compiled.program.tau_s * 1e9)
            assert f"τ' = {tau} ns" in texts
        assert fig.axes[1].get_ylabel() == 'laser\n(delay 300 ns)'
        assert text_overlaps(fig) == []
    finally:
        plt.close(fig)


def test_rotation_labels():
    assert diagram.rotation_label(math.pi / 2, 0.0) == '0.5π x'
    assert diagram.rotation_label(-math.pi, math.pi / 2) == '1π @0.5π'


def test_the_command_writes_the_diagram(tmp_path, capsys):
    path = tmp_path / 'qsp.json'
    path.write_text(_program(PROGRAMS['qsp-5']).to_json(), encoding='utf-8')
    out = tmp_path / 'shot.png'
    assert node_main(['nv-pulse-streamer', 'diagram', str(path), '--out', str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['protocol'] == 'qsp' and result['depth'] == 5 and result['pulses'] == 6
    assert result['runs']['laser'] == 4 and result['period_ns'] > 0
    assert out.read_bytes().startswith(b'\x89PNG\r\n\x1a\n')


@pytest.mark.parametrize('argv, message', [
    (['missing.json', '--out', 'x.png'], 'missing.json'),
    (['bad.json', '--out', 'x.png'], 'invalid JSON'),
    (['good.json', '--out', 'x.png', '--config', 'nothere.yaml'], 'nothere.yaml'),
    (['good.json'], '--out'),
    (['good.json', '--out', 'no/such/dir/x.png'], 'no directory'),
])
def test_bad_input_gives_one_line_and_exit_2(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'bad.json').write_text('{not json', encoding='utf-8')
    (tmp_path / 'good.json').write_text(_program(PROGRAMS['ramsey']).to_json(),
                                        encoding='utf-8')
    assert diagram.main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('nv-pulse-streamer diagram: error: ')
    assert message in lines[0]
