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
What a received ``PulseProgram`` message means, and how the nodes answer a bad one.

- A zero in ``tau_s``, ``mw_frequency_hz``, ``operating_temperature_k``, ``t_init_s``,
  ``t_read_s`` or ``shots`` means unset (a message has no "missing" field) and is rejected
  naming the field; ``t_p_s``, ``t_dead_s``, ``t_dose_s`` = 0 are the paper's values.
- Errors are reported in field order: the first field named is the first one wrong
  (``{protocol: bogus}`` names ``protocol``, not ``alpha_rad``).
- ``ProgramStatus.field`` is ``error.field``; only the suite's own errors are a rejection, any
  other exception in the conversion is a bug and propagates (in-process nodes, monkeypatched).
"""

import itertools
import math
import time
from types import SimpleNamespace

from nv_bridge import from_msg, to_msg
from nv_bridge.from_msg import program_from_msg, ProgramConversionError, UNSET_IF_ZERO
from nv_bridge.to_msg import judge_program, program_status_to_msg, program_to_msg
from nv_core.errors import ProgramError
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.programs import PROGRAM_FIELDS, qsp, ramsey, resonant_frequency_hz
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest


def _good_program():
    return qsp([[0.0, 1.5, 0.0], [0.3, 1.2, -0.4], [0.0, 1.5, 0.7]], 1.5e-6)


def _good():
    return program_to_msg(_good_program(), program_id='good')


def _field_of(msg):
    with pytest.raises(ProgramError) as info:
        program_from_msg(msg)
    return info.value


#: One wrong value per message field, in message order (angles: the euler_rad slot).
WRONG = {
    'protocol': 'bogus',
    'depth': 0,
    'tau_s': 0.0,
    't_p_s': -1e-9,
    'alpha_rad': [0.0, math.nan, 0.0],
    'mw_frequency_hz': 0.0,
    'operating_temperature_k': -5.0,
    't_init_s': 0.0,
    't_read_s': -1e-9,
    't_dead_s': -1e-9,
    't_dose_s': -1e-9,
    'shots': 0,
}


class TestUnsetFields:

    def test_the_unset_fields_are_the_documented_ones(self):
        assert sorted(UNSET_IF_ZERO) == sorted(
            ['tau_s', 'mw_frequency_hz', 'operating_temperature_k', 't_init_s', 't_read_s',
             'shots'])

    @pytest.mark.parametrize('field', sorted(UNSET_IF_ZERO))
    def test_zero_means_unset_and_is_rejected_naming_the_field(self, field):
        msg = _good()
        setattr(msg, field, type(getattr(msg, field))(0))
        error = _field_of(msg)
        assert isinstance(error, ProgramConversionError)
        assert error.field == field
        assert error.reason.startswith('0 means unset in a message')

    def test_zero_frequency_says_how_to_set_a_resonant_drive(self):
        msg = _good()
        msg.mw_frequency_hz = 0.0
        assert 'resonant_frequency_hz' in _field_of(msg).reason

    def test_zero_timing_tells_the_paper_value(self):
        msg = _good()
        msg.t_init_s = 0.0
        assert 'DEFAULT_T_INIT_S = 2e-06 s' in _field_of(msg).reason

    @pytest.mark.parametrize('field', ['t_p_s', 't_dead_s', 't_dose_s'])
    def test_zero_is_a_paper_value_here(self, field):
        msg = _good()
        setattr(msg, field, 0.0)
        assert getattr(program_from_msg(msg), field) == 0.0

    def test_a_set_drive_frequency_is_kept(self):
        msg = _good()
        msg.mw_frequency_hz = resonant_frequency_hz(305.0) + 1e6
        assert program_from_msg(msg).mw_frequency_hz == msg.mw_frequency_hz


class TestFieldOrder:

    def test_bogus_protocol_with_all_else_default_names_protocol(self):
        error = _field_of(PulseProgramMsg(protocol='bogus'))
        assert error.field == 'protocol'
        assert 'bogus' in error.reason

    def test_default_message_names_protocol(self):
        assert _field_of(PulseProgramMsg()).field == 'protocol'

    def test_protocol_and_depth_right_names_tau(self):
        msg = PulseProgramMsg(protocol='ramsey', depth=1, alpha_rad=[0.0, 0.0],
                              beta_rad=[1.5, 1.5], gamma_rad=[0.0, 0.0])
        assert _field_of(msg).field == 'tau_s'

    @pytest.mark.parametrize('field', list(WRONG))
    def test_each_wrong_value_alone_is_named(self, field):
        msg = _good()
        setattr(msg, field, WRONG[field])
        assert _field_of(msg).field == field

    @pytest.mark.parametrize('first, second', [
        pytest.param(a, b, id=f'{a}+{b}') for a, b in itertools.combinations(WRONG, 2)])
    def test_of_two_wrong_fields_the_first_is_named(self, first, second):
        msg = _good()
        setattr(msg, first, WRONG[first])
        setattr(msg, second, WRONG[second])
        assert _field_of(msg).field == first

    def test_wrong_angle_count_names_the_array(self):
        msg = _good()
        msg.gamma_rad = [0.0, 0.0]
        assert _field_of(msg).field == 'gamma_rad'

    def test_message_order_is_the_core_field_order(self):
        names = [n for n in PulseProgramMsg.get_fields_and_field_types()
                 if n not in ('header', 'program_id', 'content_hash', 'beta_rad', 'gamma_rad')]
        assert [('euler_rad' if n == 'alpha_rad' else n) for n in names] == list(PROGRAM_FIELDS)


class TestVerdicts:

    def test_accepted(self):
        verdict = judge_program(_good())
        assert verdict.accepted
        status = program_status_to_msg(_good(), verdict)
        assert (status.accepted, status.field, status.reason) == (True, '', '')
        assert status.program_id == 'good'

    def test_rejected_field_is_the_error_attribute(self, monkeypatch):
        msg = _good()

        def rejecting(msg, **options):
            raise ProgramError('shots', 'not parsed from the text: t_p_s: here')

        monkeypatch.setattr(to_msg, 'program_from_msg', rejecting)
        status = program_status_to_msg(msg, judge_program(msg))
        assert (status.accepted, status.field) == (False, 'shots')
        assert status.reason == 'shots: not parsed from the text: t_p_s: here'

    @pytest.mark.parametrize('bug', [
        pytest.param(ValueError('operands could not be broadcast'), id='ValueError'),
        pytest.param(TypeError('unsupported operand'), id='TypeError'),
        pytest.param(ZeroDivisionError('float division by zero'), id='ZeroDivisionError'),
    ])
    def test_a_bug_is_not_a_rejection(self, bug, monkeypatch):

        def broken(msg, **options):
            raise bug

        monkeypatch.setattr(to_msg, 'program_from_msg', broken)
        with pytest.raises(type(bug)):
            judge_program(_good())


class TestKnownPrograms:
    """A message validated before is found by its values; any other value is validated."""

    def test_the_same_values_are_the_same_program(self):
        msg = _good()
        first = program_from_msg(msg)
        assert program_from_msg(_good()) is first
        assert first == _good_program()

    def test_a_changed_value_is_validated_again(self):
        msg = _good()
        first = program_from_msg(msg)
        msg.tau_s = 2.5e-6
        second = program_from_msg(msg)
        assert second.tau_s == 2.5e-6 and first.tau_s == 1.5e-6
        msg.beta_rad[1] = 0.9               # in place, in the array
        assert program_from_msg(msg).euler_rad[1][1] == 0.9
        msg.shots = 0                       # unset: refused, though its neighbours were known
        assert _field_of(msg).field == 'shots'

    def test_a_value_of_another_type_is_not_taken_for_a_known_one(self):
        # depth 3.0 equals depth 3 of a program validated before: the wire rule still speaks.
        msg = _good()
        program_from_msg(msg)
        duck = SimpleNamespace(**{name: getattr(msg, name)
                                  for name in PulseProgramMsg.get_fields_and_field_types()})
        duck.depth = float(msg.depth)
        assert _field_of(duck).field == 'depth'
        duck.depth, duck.alpha_rad = msg.depth, list(msg.alpha_rad)     # a list: read as before
        assert program_from_msg(duck) == program_from_msg(msg)

    def test_other_sensor_parameters_validate_again(self, monkeypatch):
        msg = _good()
        program_from_msg(msg)
        validated = []
        real = from_msg._program_from_values
        monkeypatch.setattr(from_msg, '_program_from_values',
                            lambda *args: validated.append(args[1]) or real(*args))
        program_from_msg(msg)
        assert validated == []
        other = DEFAULT_PARAMETERS.replace(t2_star_s=3.0e-6)
        assert program_from_msg(msg, params=other) == _good_program()
        assert validated == [other]


class TestHugePrograms:
    """A program far beyond the limits is rejected at once, without reading it block by block."""

    def test_depth_of_a_million_with_matching_arrays(self):
        # Found by the backend fuzz: 3e6 angles were converted one by one (8-10 s in-process,
        # the node's executor blocked) before the depth was rejected.
        msg = _good()
        msg.depth = 10 ** 6
        for name in ('alpha_rad', 'beta_rad', 'gamma_rad'):
            setattr(msg, name, [0.0] * (10 ** 6 + 1))
        started = time.perf_counter()
        verdict = judge_program(msg)
        elapsed = time.perf_counter() - started
        assert (verdict.accepted, verdict.error.field) == (False, 'depth')
        assert elapsed < 2.0, f'{elapsed:.2f} s to reject a depth-1e6 program'

    def test_a_wrong_protocol_is_still_named_first(self):
        msg = _good()
        msg.protocol = 'bogus'
        msg.depth = 10 ** 6
        for name in ('alpha_rad', 'beta_rad', 'gamma_rad'):
            setattr(msg, name, [0.0] * (10 ** 6 + 1))
        assert judge_program(msg).error.field == 'protocol'


class TestNodesDoNotReportBugsAsRejections:
    """The nodes' callbacks in-process, with a bug planted in the conversion."""

    def test_backend(self, ros_context, monkeypatch):
        from nv_sim_backend.sim_backend_node import SimBackendNode

        node = SimBackendNode(context=ros_context, start_parameter_services=False)
        published = []
        monkeypatch.setattr(node._status_pub, 'publish', published.append)
        try:
            node._on_program(PulseProgramMsg(protocol='bogus'))
            assert [(s.accepted, s.field) for s in published] == [(False, 'protocol')]

            def value_bug(msg, **options):
                raise ValueError('a plain ValueError from numpy is a bug')

            monkeypatch.setattr(to_msg, 'program_from_msg', value_bug)
            with pytest.raises(ValueError, match='is a bug'):
                node._on_program(_good())
            assert len(published) == 1 and isinstance(published[0], ProgramStatus)
        finally:
            node.destroy_node()

    def test_estimator(self, ros_context, monkeypatch):
        from nv_estimator import estimator_node

        node = estimator_node.EstimatorNode(context=ros_context, start_parameter_services=False)
        published = []
        monkeypatch.setattr(node._diagnostics_pub, 'publish', published.append)
        counts = PhotonCounts(batch_seq=0, shots=3, count_histogram=[2, 1], total_photons=1)
        program_to_msg(ramsey(1e-6), msg=counts.program)
        try:
            node._on_counts(counts)
            assert 'batches' in published[-1].status[0].message

            def value_bug(msg, **options):
                raise ValueError('a plain ValueError from numpy is a bug')

            monkeypatch.setattr(estimator_node, 'photon_counts_from_msg', value_bug)
            with pytest.raises(ValueError, match='is a bug'):
                node._on_counts(counts)
            assert len(published) == 1
        finally:
            node.destroy_node()
