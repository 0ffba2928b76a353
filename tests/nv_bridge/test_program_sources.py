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
The trust rules of ``nv_bridge.program_sources``, without ROS.

Name resolution (relative names in the backend's namespace, absolute names, ``*``), the
sender of a GID among graph endpoints (duck-typed, as rclpy's ``TopicEndpointInfo``), the
rejection's field and text, and whether counts carry a program the sequencer issued, as a
backend plays it.
"""

from types import SimpleNamespace

from nv_bridge.program_sources import (ANY_SOURCE, DEFAULT_SOURCES, FIELD, gid_key, gid_text,
                                       played_from, ProgramSources, resolve_source,
                                       sender_of)
from nv_core.errors import FieldError
from nv_core.programs import ramsey
import pytest

GID_A = bytes(range(16))
GID_B = bytes(range(16, 32))


def _endpoint(name, namespace, gid):
    return SimpleNamespace(node_name=name, node_namespace=namespace, endpoint_gid=list(gid))


class TestResolveSource:

    @pytest.mark.parametrize('name, namespace, expected', [
        pytest.param('nv_sequencer', '/nv', '/nv/nv_sequencer', id='relative'),
        pytest.param('nv_sequencer', '/lab/nv3', '/lab/nv3/nv_sequencer', id='nested-ns'),
        pytest.param('scripts/scan', '/nv', '/nv/scripts/scan', id='relative-path'),
        pytest.param('nv_sequencer', '/', '/nv_sequencer', id='root-namespace'),
        pytest.param('/nv_test_probe', '/nv', '/nv_test_probe', id='absolute'),
        pytest.param(' /lab/seq ', '/nv', '/lab/seq', id='spaces-stripped'),
    ])
    def test_names(self, name, namespace, expected):
        assert resolve_source(name, namespace) == expected

    def test_the_default_is_the_sequencer_of_the_namespace(self):
        sources = ProgramSources.from_parameter(list(DEFAULT_SOURCES), '/nv0')
        assert sources.nodes == ('/nv0/nv_sequencer',)
        assert sources.trusts('/nv0/nv_sequencer')
        assert not sources.trusts('/nv1/nv_sequencer')
        assert not sources.trusts('/nv_sequencer')


class TestResolveSourceErrors:

    @pytest.mark.parametrize('name', [
        pytest.param('', id='empty'),
        pytest.param('1seq', id='leading-digit'),
        pytest.param('nv-sequencer', id='dash'),
        pytest.param('a//b', id='empty-token'),
        pytest.param('~/seq', id='tilde'),
    ])
    def test_not_a_node_name(self, name):
        with pytest.raises(FieldError) as info:
            resolve_source(name, '/nv')
        assert info.value.field == 'program_sources'


class TestProgramSources:

    def test_any_trusts_every_sender_and_unknown_ones(self):
        sources = ProgramSources.from_parameter([ANY_SOURCE], '/nv')
        assert sources.any_sender and sources.nodes == ()
        assert sources.trusts('/somebody') and sources.trusts(None)
        assert sources.describe() == 'any sender'

    def test_names_are_kept_once_in_order(self):
        sources = ProgramSources.from_parameter(
            ['nv_sequencer', '/nv_test_probe', '/nv/nv_sequencer'], '/nv')
        assert sources.nodes == ('/nv/nv_sequencer', '/nv_test_probe')
        assert sources.describe() == '/nv/nv_sequencer, /nv_test_probe'

    def test_an_unknown_sender_is_not_trusted(self):
        assert not ProgramSources.from_parameter(['nv_sequencer'], '/nv').trusts(None)

    def test_the_refusal_names_the_field_and_the_sender(self):
        sources = ProgramSources.from_parameter(['nv_sequencer'], '/nv')
        error = sources.refusal('/nv_test_probe', GID_A, 0.0)
        assert error.field == FIELD == 'source'
        assert str(error) == ('source: program from node /nv_test_probe, which is not a '
                              'trusted source (program_sources: /nv/nv_sequencer)')

    def test_the_refusal_of_an_unnamed_publisher_gives_its_gid(self):
        error = ProgramSources.from_parameter(['nv_sequencer'], '/nv').refusal(None, GID_A, 2.0)
        assert error.field == 'source'
        assert 'did not name within 2 s' in error.reason
        assert gid_text(GID_A) in error.reason


class TestProgramSourcesErrors:

    def test_any_among_names(self):
        with pytest.raises(FieldError) as info:
            ProgramSources.from_parameter([ANY_SOURCE, 'nv_sequencer'], '/nv')
        assert info.value.field == 'program_sources'

    def test_empty(self):
        with pytest.raises(FieldError) as info:
            ProgramSources.from_parameter([], '/nv')
        assert info.value.field == 'program_sources'


class TestSenderOf:

    def test_the_endpoint_with_the_gid_names_the_node(self):
        endpoints = [_endpoint('nv_test_probe', '/', GID_B),
                     _endpoint('nv_sequencer', '/nv', GID_A)]
        assert sender_of(GID_A, endpoints) == '/nv/nv_sequencer'
        assert sender_of(list(GID_B), endpoints) == '/nv_test_probe'

    def test_a_gid_not_in_the_graph_is_unknown(self):
        assert sender_of(GID_A, [_endpoint('nv_sequencer', '/nv', GID_B)]) is None
        assert sender_of(GID_A, []) is None

    @pytest.mark.parametrize('name, namespace', [
        pytest.param('_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_', id='unknown-node'),
        pytest.param('', '/nv', id='empty-name'),
    ])
    def test_an_endpoint_whose_node_is_not_known_yet_is_unknown(self, name, namespace):
        assert sender_of(GID_A, [_endpoint(name, namespace, GID_A)]) is None

    def test_gid_forms(self):
        assert gid_key([1, 2, 255]) == b'\x01\x02\xff'
        assert gid_text(b'\x01\x0f\xff') == '01.0f.ff'


class TestPlayedFrom:

    ISSUED = ramsey(1.3333333333e-6, shots=1000)

    def test_the_same_program(self):
        assert played_from(self.ISSUED, self.ISSUED)

    @pytest.mark.parametrize('changes', [
        pytest.param({'t_dose_s': 4.75e-6}, id='idle-stretched'),
        pytest.param({'tau_s': 1.333e-6}, id='tau-on-the-device-clock'),
        pytest.param({'tau_s': 1.333e-6, 't_dose_s': 1e-5}, id='both'),
    ])
    def test_what_a_backend_may_change(self, changes):
        assert played_from(self.ISSUED, self.ISSUED.replace(**changes))

    @pytest.mark.parametrize('changes', [
        pytest.param({'mw_frequency_hz': ISSUED.mw_frequency_hz + 15e6}, id='drive-15-mhz-off'),
        pytest.param({'tau_s': 1.4e-6}, id='tau-beyond-the-clock'),
        pytest.param({'shots': 2000}, id='shots'),
        pytest.param({'t_dose_s': 1e-5, 'shots': 999}, id='stretched-and-shots'),
    ])
    def test_anything_else_is_another_program(self, changes):
        assert not played_from(self.ISSUED, self.ISSUED.replace(**changes))

    def test_a_shortened_idle_time_is_another_program(self):
        issued = self.ISSUED.replace(t_dose_s=1e-5)
        assert not played_from(issued, issued.replace(t_dose_s=5e-6))
