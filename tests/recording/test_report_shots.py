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
``nv-replay report`` draws one shot of each protocol the run used (pulse timing diagrams).

On the synthetic closed loop of tests/recording/conftest.py (Ramsey localisation stages and
check blocks, the QSP d = 3 target retuned at every batch): one diagram per protocol and
depth, of its program with the most batches as the batches carry it, compiled with the
``--hardware-config`` file (or the default configuration) by the driver's ``nv-pulse-streamer
diagram`` (a subprocess: node packages do not import each other): the period and pulse count
the report gives are the compiler's for that program, and the PNG is the diagram's. A program the
device cannot play (the loop's 20 ns Ramsey checks between 50 ns pulses) is named with the
compiler's reason, not drawn. A bad ``--hardware-config`` is one line and exit code 2.
"""

import json
from pathlib import Path

from nv_bridge.from_msg import photon_counts_from_msg
from nv_core.errors import NVCoreError
from nv_pulse_streamer.compiler import compile_program
from nv_pulse_streamer.config import HardwareConfig, load_config
from nv_recording import replay
from nv_recording.replay.shots import representative_programs, shot_file
import pytest

#: A rig file: the driver's parameter section with a faster drive than the default.
RIG = """nv_pulse_streamer:
  ros__parameters:
    rabi_frequency_hz: 5.0e+7
    iq_settle_s: 2.0e-9
    iq_hold_s: 2.0e-9
    laser_delay_s: 300.0e-9
"""


@pytest.fixture
def loop_report(tmp_path, share_prefix, loop_bag_writer):
    def make(*options):
        bag_dir = tmp_path / 'bag'
        if not bag_dir.exists():
            loop_bag_writer(bag_dir, share_prefix, 6.0, 20000, check_every_s=2.0)
        out = tmp_path / f'report{len(list(tmp_path.glob("report*")))}'
        code = replay.main(['report', '--quiet', str(bag_dir), '--out', str(out), *options])
        return code, bag_dir, out
    return make


def _expected(bag_dir, config):
    # What the report must say of each (protocol, depth): from the recording and the compiler.
    rec = replay.Recording(replay.Bag(str(bag_dir)))
    expected = {}
    for row in representative_programs(rec.programs_used()):
        program = photon_counts_from_msg(rec.first_batch(row['content_hash'])).program
        try:
            compiled = compile_program(program, config)
            expected[(row['protocol'], row['depth'])] = (
                row['program_id'], compiled.period_ns, len(compiled.pulses), '')
        except NVCoreError as error:
            expected[(row['protocol'], row['depth'])] = (row['program_id'], None, None,
                                                         str(error))
    return expected


@pytest.mark.parametrize('with_rig', [pytest.param(False, id='default-configuration'),
                                      pytest.param(True, id='rig-file')])
def test_one_shot_of_each_protocol_is_drawn_as_compiled(capsys, tmp_path, loop_report,
                                                        with_rig):
    options, config = (), HardwareConfig()
    if with_rig:
        rig = tmp_path / 'rig.yaml'
        rig.write_text(RIG)
        options, config = ('--hardware-config', str(rig)), load_config(rig)
    code, bag_dir, out = loop_report(*options)
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    entries = json.loads((out / 'summary.json').read_text())['shot_diagrams']
    expected = _expected(bag_dir, config)
    assert {(e['protocol'], e['depth']) for e in entries} == set(expected) == {
        ('ramsey', 1), ('qsp', 3)}
    text = (out / 'summary.md').read_text()
    assert '## Pulse timing diagrams' in text
    for entry in entries:
        program_id, period_ns, pulses, error = expected[(entry['protocol'], entry['depth'])]
        assert entry['program_id'] == program_id
        assert (entry['period_ns'], entry['pulses']) == (period_ns, pulses)
        if period_ns is None:
            assert entry['file'] is None and error in entry['error']
            assert f'not drawn, {entry["error"]}' in text
        else:
            name = shot_file(entry['protocol'], entry['depth'])
            assert entry['file'] == name and (out / name).stat().st_size > 10_000
            assert f'[{name}]({name})' in text
            assert name in result['shots']
    # The QSP target is playable; the Ramsey check blocks (tau 20 ns between 50 ns pulses)
    # are not, on any configuration: named with the compiler's field.
    drawn = {(e['protocol'], e['depth']) for e in entries if e['file']}
    assert drawn == {('qsp', 3)}
    (ramsey,) = [e for e in entries if e['protocol'] == 'ramsey']
    assert ramsey['error'].startswith('not playable on the Pulse Streamer with the '
                                      + ('configuration of' if with_rig else 'default'))
    assert 'tau_s: blocks 0 and 1: the pulses are -30 ns apart' in ramsey['error']


@pytest.mark.parametrize('content, text', [
    pytest.param(None, 'no such file', id='missing'),
    pytest.param('nv_pulse_streamer:\n  ros__parameters:\n    laser_channel: 12\n',
                 'laser_channel', id='bad-value'),
])
def test_a_bad_hardware_config_is_one_line_and_exit_2(capsys, tmp_path, loop_report, content,
                                                      text):
    path = Path(tmp_path / 'rig.yaml')
    if content is not None:
        path.write_text(content)
    code, _, out = loop_report('--hardware-config', str(path))
    err = capsys.readouterr().err
    assert code == 2 and err.count('\n') == 1 and err.startswith('error: --hardware-config')
    assert text in err
    assert not (out / 'summary.md').exists()         # stopped before the report was written
