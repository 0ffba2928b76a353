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
The estimator node and the ROS-free replay share one set of settings and stream rules.

``nv_bridge.streams`` defines them without ROS; the node (which imports rclpy) declares
its parameters from them, and ``nv-replay`` resolves its settings from them: the defaults,
descriptions and ranges must be the same (the node may have more parameters of its own), and
the node's stream tracker must treat a stream of batches as the shared one does.
"""

from nv_bridge import streams
from nv_core.errors import FieldError
from nv_estimator import estimator_node
from nv_recording import replay
import pytest


def test_the_node_declares_the_shared_settings():
    # (The node may have parameters of its own beside them, e.g. of its fault handling.)
    assert set(streams.ESTIMATOR_SETTINGS) <= set(estimator_node.PARAMETERS)
    for name, setting in streams.ESTIMATOR_SETTINGS.items():
        spec = estimator_node.PARAMETERS[name]
        assert (spec.default, spec.description, spec.bounds) == tuple(setting), name
        assert type(spec.default) is type(setting.default), name


def test_the_replay_defaults_are_the_node_defaults():
    settings, sources = replay.resolve_settings({}, {})
    assert settings == {name: estimator_node.PARAMETERS[name].default for name in settings}
    assert set(settings) == set(streams.ESTIMATOR_SETTINGS)
    assert set(sources.values()) == {'default'}
    assert set(estimator_node.FILTER_PARAMETERS) == set(streams.FILTER_PARAMETERS)


STREAM = [('a', 0), ('a', 1), ('a', 1), ('a', 5), ('a', 3), ('b', 0), ('b', 4), ('a', 0)]


def _treat(tracker):
    out = []
    for instance, seq in STREAM:
        try:
            out.append(tracker.see(instance, seq))
        except FieldError as error:
            out.append(f'rejected {error.field}')
    return out, (tracker.gaps, tracker.lost_batches, tracker.restarts)


def test_the_node_tracks_a_stream_as_the_replay_does():
    mine = _treat(streams.StreamTracker())
    assert mine == _treat(estimator_node.StreamTracker())
    assert mine[0] == ['first', 'next', 'rejected batch_seq', 'gap', 'rejected batch_seq',
                       'restart', 'gap', 'restart']


@pytest.mark.parametrize('values', [
    pytest.param({}, id='defaults'),
    pytest.param({'prior_low_k': 300.0, 'grid_points': 256, 'credible_level': 0.9},
                 id='other'),
])
def test_the_node_builds_the_filter_the_replay_builds(values):
    settings = {**streams.FILTER_DEFAULTS, **values}
    node_filter = estimator_node.build_filter(settings)
    replay_filter = replay.build_filter(settings)
    assert node_filter.summary() == replay_filter.summary()
