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
Round trips of pulse programs: plain dict <-> PulseProgram message <-> CDR bytes <-> message.

No node is spun: the serialisation is rclpy's (the one the middleware uses). CDR bytes are not
compared (padding bytes are undefined); the deserialised messages and dicts are.
"""

import math

from nv_bridge.from_msg import ConversionError, program_from_msg, program_msg_to_dict
from nv_bridge.to_msg import program_dict_to_msg, program_to_msg
from nv_core.errors import ProgramError
from nv_core.programs import PROGRAM_FIELDS, PulseProgram, qsp, ramsey
from nv_msgs_py.msg import PhotonCounts
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest
from rclpy.serialization import deserialize_message, serialize_message


def _cdr_round_trip(msg):
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    return deserialize_message(data, type(msg))


def _plain(protocol='ramsey', depth=1, **changes):
    program = {
        'protocol': protocol,
        'depth': depth,
        'tau_s': 1.25e-6,
        't_p_s': 5e-8,
        'euler_rad': [[0.1 * k, math.pi / 2, -0.3 * k] for k in range(depth + 1)],
        'mw_frequency_hz': 2.87e9 + 0.123456789,
        'operating_temperature_k': 305.0,
        't_init_s': 2e-6,
        't_read_s': 3e-7,
        't_dead_s': 1e-7,
        't_dose_s': 0.0,
        'shots': 1000,
    }
    program.update(changes)
    return program


PLAIN_CASES = [
    pytest.param(_plain(), id='ramsey-depth-1'),
    pytest.param(_plain('qsp', 4), id='qsp-depth-4'),
    pytest.param(_plain('cpmg', 8, shots=2 ** 32 - 1), id='cpmg-depth-8-max-shots'),
    pytest.param(_plain('spin_echo', 2, tau_s=5e-324, mw_frequency_hz=1.0000000000000002),
                 id='extreme-floats'),
    pytest.param(_plain('qsp', 0, shots=0), id='depth-0'),
]


class TestPlainDictRoundTrip:

    @pytest.mark.parametrize('program', PLAIN_CASES)
    def test_dict_msg_cdr_msg_dict(self, program):
        msg = program_dict_to_msg(program, program_id='test/1', content_hash='ab' * 32)
        back = _cdr_round_trip(msg)
        assert back == msg
        assert program_msg_to_dict(back) == program
        assert back.program_id == 'test/1'
        assert back.content_hash == 'ab' * 32

    @pytest.mark.parametrize('program', PLAIN_CASES)
    def test_angles_are_stored_column_wise(self, program):
        msg = program_dict_to_msg(program)
        rows = program['euler_rad']
        assert list(msg.alpha_rad) == [row[0] for row in rows]
        assert list(msg.beta_rad) == [row[1] for row in rows]
        assert list(msg.gamma_rad) == [row[2] for row in rows]

    def test_dict_keys_are_the_documented_ones(self):
        msg = program_dict_to_msg(_plain())
        assert tuple(program_msg_to_dict(msg)) == PROGRAM_FIELDS

    def test_fills_a_given_message_in_place(self):
        counts = PhotonCounts()
        program_dict_to_msg(_plain('qsp', 2), msg=counts.program)
        assert counts.program.depth == 2
        assert len(counts.program.alpha_rad) == 3


CORE_CASES = [
    pytest.param(ramsey(1e-6), id='ramsey'),
    pytest.param(ramsey(2.5e-6, 0.7, shots=500, t_dead_s=1e-6), id='ramsey-phase-timing'),
    pytest.param(qsp([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], 1.5e-6),
                 id='qsp-depth-2'),
]


class TestCoreProgramRoundTrip:

    @pytest.mark.parametrize('program', CORE_CASES)
    def test_program_msg_cdr_msg_program(self, program):
        msg = program_to_msg(program, program_id='core')
        back = program_from_msg(_cdr_round_trip(msg))
        assert isinstance(back, PulseProgram)
        assert back.to_dict() == program.to_dict()
        assert back.content_hash() == program.content_hash() == msg.content_hash

    @pytest.mark.parametrize('program', CORE_CASES)
    def test_to_dict_is_what_the_message_carries(self, program):
        assert program_msg_to_dict(program_to_msg(program)) == program.to_dict()

    def test_identical_programs_have_the_same_hash(self):
        first = program_to_msg(ramsey(1e-6), program_id='a')
        second = program_to_msg(ramsey(1e-6), program_id='b')
        other = program_to_msg(ramsey(1.000001e-6))
        assert first.content_hash == second.content_hash
        assert first.content_hash != other.content_hash
        assert len(first.content_hash) == 64

    def test_photon_counts_carry_the_program(self):
        program = qsp([[0.0, 1.0, 0.0], [0.5, 1.0, 0.5]], 1e-6)
        counts = PhotonCounts(batch_seq=7, shots=10, count_histogram=[7, 2, 1],
                              total_photons=4, lab_time_start_s=1.5, lab_time_end_s=1.6)
        program_to_msg(program, msg=counts.program)
        back = _cdr_round_trip(counts)
        assert back == counts
        assert program_from_msg(back.program).to_dict() == program.to_dict()
        assert list(back.count_histogram) == [7, 2, 1]


class TestDictToMsgErrors:

    def test_missing_key(self):
        program = _plain()
        del program['t_dose_s']
        with pytest.raises(ConversionError, match='^t_dose_s: required'):
            program_dict_to_msg(program)

    def test_unknown_key(self):
        with pytest.raises(ConversionError, match='^colour: unknown field'):
            program_dict_to_msg(_plain(colour='blue'))

    def test_too_few_rows(self):
        with pytest.raises(ConversionError, match='^euler_rad: expected depth'):
            program_dict_to_msg(_plain(depth=2, euler_rad=[[0.0, 0.0, 0.0]] * 2))

    def test_row_of_two_angles(self):
        with pytest.raises(ConversionError, match='^euler_rad: row 1'):
            program_dict_to_msg(_plain(euler_rad=[[0.0, 0.0, 0.0], [0.0, 0.0]]))

    def test_text_for_a_number(self):
        with pytest.raises(ConversionError, match='^tau_s: expected a real number'):
            program_dict_to_msg(_plain(tau_s='1e-6'))

    def test_bool_for_depth(self):
        with pytest.raises(ConversionError, match='^depth: expected an integer'):
            program_dict_to_msg(_plain(depth=True))

    def test_negative_shots(self):
        with pytest.raises(ConversionError, match='^shots: expected an integer in'):
            program_dict_to_msg(_plain(shots=-1))

    def test_protocol_not_text(self):
        with pytest.raises(ConversionError, match='^protocol: expected a string'):
            program_dict_to_msg(_plain(protocol=1))


class TestMsgToProgramErrors:

    def test_angle_arrays_of_wrong_length(self):
        msg = program_dict_to_msg(_plain('qsp', 2))
        msg.gamma_rad = [0.0, 0.0]
        with pytest.raises(ConversionError, match='^gamma_rad: expected depth'):
            program_msg_to_dict(msg)

    def test_nv_core_rejects_a_negative_tau(self):
        msg = program_to_msg(ramsey(1e-6))
        msg.tau_s = -1e-6
        with pytest.raises(ProgramError, match='tau_s') as info:
            program_from_msg(msg)
        assert info.value.field == 'tau_s'

    def test_empty_message(self):
        with pytest.raises(ProgramError) as info:
            program_from_msg(PulseProgramMsg())
        assert info.value.field == 'protocol'

    def test_conversion_errors_are_program_errors_with_the_field(self):
        with pytest.raises(ProgramError) as info:
            program_dict_to_msg(_plain(tau_s='1e-6'))
        assert isinstance(info.value, ConversionError)
        assert info.value.field == 'tau_s'
        assert info.value.reason.startswith('expected a real number')
