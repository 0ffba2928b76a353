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
The ROS-free loop simulation runs with the nodes' defaults.

``nv_core.closed_loop.simulate`` cannot import the nodes (nv_core imports nothing of ROS), so
it holds their defaults itself: the estimator's filter settings, the sequencer's target
(``protocol`` ``auto`` for its timing and shots) and loop configuration, the simulated
backend's limits. They must stay those of the nodes' parameters.
"""

from nv_bridge import streams
from nv_bridge.backend_parameters import build_limits, LIMIT_PARAMETERS
from nv_core.closed_loop import LoopConfig
from nv_core.closed_loop.simulate import default_target, ESTIMATOR_DEFAULTS
from nv_core.library import split_overhead
from nv_core.parameters import DEFAULT_OVERHEAD_S
from nv_core.simulation import BackendLimits
from nv_sequencer import sequencer_node


def defaults(parameters):
    return {name: spec.default for name, spec in parameters.items()}


def test_the_filter_defaults_are_the_estimators():
    assert ESTIMATOR_DEFAULTS == {name: streams.FILTER_DEFAULTS[name]
                                  for name in streams.FILTER_PARAMETERS}


def test_the_default_target_is_the_sequencers():
    values = defaults(sequencer_node.PARAMETERS)
    assert values['protocol'] == 'auto'
    target, _ = sequencer_node.build_target(values)
    ours = default_target()
    assert ours.content_hash() == target.content_hash()
    assert ours.shots == values['shots']
    overhead = values['t_init_s'] + values['t_read_s'] + values['t_dead_s']
    assert split_overhead(DEFAULT_OVERHEAD_S) == (values['t_init_s'], values['t_read_s'],
                                                  values['t_dead_s'])
    assert abs(overhead - DEFAULT_OVERHEAD_S) < 1e-18


def test_the_loop_config_is_the_sequencers():
    values = defaults(sequencer_node.PARAMETERS)
    target = default_target()
    assert sequencer_node.loop_config(values, target) == LoopConfig(target)


def test_the_backend_limits_are_the_backends():
    assert build_limits(defaults(LIMIT_PARAMETERS)) == BackendLimits()
