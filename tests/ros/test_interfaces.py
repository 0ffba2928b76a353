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
The interfaces of nv_msgs_py: installed where ROS tools look, documented, usable.

Each custom type is also published by this process, relayed by another, and received back.
"""

import math
from pathlib import Path
import re

from ament_index_python.packages import get_package_share_directory
from nv_bridge.to_msg import program_to_msg
from nv_core.programs import qsp, ramsey
from nv_msgs_py.msg import (FisherDiagnostics, PhotonCounts, ProgramStatus, PulseProgram,
                            TemperatureEstimate)
import pytest

SOURCE_MSG_DIR = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'nv_msgs_py' / 'msg'
TYPES = {
    'PulseProgram': PulseProgram,
    'PhotonCounts': PhotonCounts,
    'TemperatureEstimate': TemperatureEstimate,
    'FisherDiagnostics': FisherDiagnostics,
    'ProgramStatus': ProgramStatus,
}
#: Suffixes that name a unit; float64 fields must end with one (or be listed as unitless).
UNIT_SUFFIXES = ('_s', '_k', '_hz', '_rad', '_k2', '_k2_s', '_k_sqrt_hz')
UNITLESS = {'duty_cycle', 'gain_over_ramsey', 'credible_level', 'main_mode_probability',
            'efficiency'}
FIELD = re.compile(r'^(?P<type>[\w/]+(\[\d*\])?)\s+(?P<name>\w+)\s*(?P<rest>.*)$')


def _fields(text):
    """(type, name, has_comment) of each field of a .msg text (constants excluded)."""
    result = []
    previous_comment = False
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped:
            previous_comment = False
            continue
        if stripped.startswith('#'):
            previous_comment = True
            continue
        match = FIELD.match(stripped)
        assert match, f'unparsed line {line!r}'
        if '=' not in match['name'] and not match['rest'].startswith('='):
            result.append((match['type'], match['name'],
                           previous_comment or '#' in match['rest']))
        previous_comment = False
    return result


def test_every_type_has_a_source_file():
    assert sorted(p.stem for p in SOURCE_MSG_DIR.glob('*.msg')) == sorted(TYPES)


@pytest.mark.parametrize('name', sorted(TYPES))
def test_msg_text_is_installed(name):
    share = Path(get_package_share_directory('nv_msgs_py')) / 'msg'
    source = (SOURCE_MSG_DIR / f'{name}.msg').read_text(encoding='utf-8')
    assert (share / f'{name}.msg').read_text(encoding='utf-8') == source
    assert (share / f'{name}.idl').is_file()
    assert 'RIHS01_' in (share / f'{name}.json').read_text(encoding='utf-8')


@pytest.mark.parametrize('name', sorted(TYPES))
def test_every_field_has_a_comment(name):
    fields = _fields((SOURCE_MSG_DIR / f'{name}.msg').read_text(encoding='utf-8'))
    assert fields
    undocumented = [field for _, field, documented in fields if not documented]
    assert not undocumented


@pytest.mark.parametrize('name', sorted(TYPES))
def test_float_fields_carry_their_unit(name):
    fields = _fields((SOURCE_MSG_DIR / f'{name}.msg').read_text(encoding='utf-8'))
    bad = [field for kind, field, _ in fields if kind.startswith('float64')
           and not field.endswith(UNIT_SUFFIXES) and field not in UNITLESS]
    assert not bad


@pytest.mark.parametrize('name', sorted(TYPES))
def test_generated_fields_match_the_msg_text(name):
    fields = _fields((SOURCE_MSG_DIR / f'{name}.msg').read_text(encoding='utf-8'))
    assert list(TYPES[name].get_fields_and_field_types()) == [f for _, f, _ in fields]


def test_protocol_constants():
    assert [PulseProgram.PROTOCOL_RAMSEY, PulseProgram.PROTOCOL_QSP,
            PulseProgram.PROTOCOL_SPIN_ECHO, PulseProgram.PROTOCOL_CPMG] == [
                'ramsey', 'qsp', 'spin_echo', 'cpmg']


def _samples():
    program = program_to_msg(qsp([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], 1e-6), program_id='s')
    program.header.frame_id = 'nv'
    program.header.stamp.sec = 12
    counts = PhotonCounts(batch_seq=3, shots=6, count_histogram=[3, 2, 1], total_photons=4,
                          lab_time_start_s=0.5, lab_time_end_s=0.75)
    program_to_msg(ramsey(2e-6), msg=counts.program)
    estimate = TemperatureEstimate(mean_k=305.01, std_k=0.02, mode_k=305.0, modes=1,
                                   main_mode_probability=0.999, credible_level=0.95,
                                   credible_low_k=304.97,
                                   credible_high_k=305.05, shots_used=10 ** 6,
                                   lab_time_used_s=3.5, content_hash='f' * 64)
    fisher = FisherDiagnostics(content_hash='e' * 64, temperature_k=305.0,
                               info_binary_per_shot_k2=0.1, info_photon_per_shot_k2=0.08,
                               info_per_second_k2_s=1.2e4, info_per_photon_k2=3.0,
                               eta_t_k_sqrt_hz=1 / math.sqrt(1.2e4), duty_cycle=0.3,
                               gain_over_ramsey=1.4, cramer_rao_variance_k2=1e-5,
                               posterior_variance_k2=1.1e-5, efficiency=1e-5 / 1.1e-5,
                               shots_used=10 ** 6)
    status = ProgramStatus(program_id='bad', content_hash='', accepted=False, field='tau_s',
                           reason='tau_s: expected a positive number')
    return {'PulseProgram': program, 'PhotonCounts': counts, 'TemperatureEstimate': estimate,
            'FisherDiagnostics': fisher, 'ProgramStatus': status}


@pytest.mark.parametrize('name', sorted(TYPES))
def test_type_crosses_two_processes(name, ros_processes, ros_probe):
    relay = ros_processes.start_python(Path(__file__).with_name('relay.py'),
                                       f'nv_msgs_py/msg/{name}', 'to_relay', 'from_relay',
                                       name='relay')
    relay.wait_for_log('relay ready')
    inbox = ros_probe.subscribe(TYPES[name], 'from_relay')
    publisher = ros_probe.publisher(TYPES[name], 'to_relay')
    ros_probe.wait_for_subscribers(publisher)
    ros_probe.wait_for_publishers('from_relay')
    sample = _samples()[name]
    received = ros_probe.publish_until_received(publisher, sample, inbox,
                                                what=f'{name} back from the relay')
    assert received[0] == sample
