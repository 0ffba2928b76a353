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
Node parameters as a user meets them on the command line: the executables as real processes.

A start-up value is checked by the same rules as a later set-parameters request (type, range,
the node's own check of the values together); a bad one, of whatever kind, ends the process
with one line naming the parameter and exit code 2, never a traceback. ``--help`` lists one
parameter per line with its type, default and range.
"""

import re
import subprocess

from nv_bridge.node_runtime import InvalidParameterError
from nv_estimator.estimator_node import PARAMETERS as ESTIMATOR_PARAMETERS
from nv_sequencer.sequencer_node import PARAMETERS as SEQUENCER_PARAMETERS
from nv_sim_backend.sim_backend_node import PARAMETERS as BACKEND_PARAMETERS
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter

NODES = {
    ('nv_sequencer', 'nv-sequencer'): SEQUENCER_PARAMETERS,
    ('nv_sim_backend', 'nv-sim-backend'): BACKEND_PARAMETERS,
    ('nv_estimator', 'nv-estimator'): ESTIMATOR_PARAMETERS,
}
#: A value of the wrong type for each parameter type, as typed on the command line.
WRONG_TYPE = {int: '1.5', float: 'abc', str: '1.5', bool: 'abc', list: 'abc'}


def _refused(node, name):
    """Assert that the process ended with exit code 2 and one line naming ``name``."""
    assert node.popen.wait(timeout=60) == 2, node.log()
    lines = [line for line in node.log().splitlines() if line.strip()]
    assert len(lines) == 1, node.log()
    assert 'FATAL' in lines[0] and f'invalid parameter {name}: ' in lines[0]
    return lines[0]


def _node_classes():
    from nv_estimator.estimator_node import EstimatorNode
    from nv_sequencer.sequencer_node import SequencerNode
    from nv_sim_backend.sim_backend_node import SimBackendNode
    return {'nv-sequencer': SequencerNode, 'nv-sim-backend': SimBackendNode,
            'nv-estimator': EstimatorNode}


WRONG_TYPES = [
    pytest.param(executable, name, WRONG_TYPE[type(spec.default)], id=f'{executable}-{name}')
    for (_, executable), table in NODES.items() for name, spec in table.items()]


@pytest.mark.parametrize('executable, name, value', WRONG_TYPES)
def test_every_wrong_type_is_an_invalid_parameter(executable, name, value, ros_context):
    overrides = [Parameter(name, value=float(value) if value == '1.5' else value)]
    with pytest.raises(InvalidParameterError) as info:
        _node_classes()[executable](context=ros_context, parameter_overrides=overrides)
    assert info.value.field == name
    assert info.value.reason.startswith('expected a value of type')


@pytest.mark.parametrize('executable, name, value', [
    pytest.param('nv-sequencer', 'shots', 0, id='sequencer-shots'),
    pytest.param('nv-sequencer', 'period_s', 0.0, id='sequencer-period'),
    pytest.param('nv-sim-backend', 'true_temperature_k', 1000.0, id='backend-temperature'),
    pytest.param('nv-sim-backend', 'seed', -1, id='backend-seed'),
    pytest.param('nv-estimator', 'credible_level', 1.5, id='estimator-credible-level'),
])
def test_out_of_range_is_an_invalid_parameter(executable, name, value, ros_context):
    with pytest.raises(InvalidParameterError) as info:
        _node_classes()[executable](context=ros_context,
                                    parameter_overrides=[Parameter(name, value=value)])
    assert info.value.field == name
    assert info.value.reason.startswith('expected a value in')


@pytest.mark.parametrize('package, executable, argument, name', [
    pytest.param('nv_sequencer', 'nv-sequencer', 'shots:=1.5', 'shots', id='double-for-integer'),
    pytest.param('nv_estimator', 'nv-estimator', 'prior_low_k:=320', 'prior_low_k',
                 id='integer-for-double'),
])
def test_wrong_type_on_the_command_line_is_one_line_and_exit_2(package, executable, argument,
                                                               name, ros_processes):
    line = _refused(ros_processes.start(package, executable, '-p', argument), name)
    assert 'expected a value of type' in line


@pytest.mark.parametrize('arguments', [
    pytest.param(['prior_low_k:=320.0'], id='low-above-default-high'),
    pytest.param(['prior_low_k:=300.0', 'prior_high_k:=300.0'], id='equal'),
])
def test_estimator_checks_its_start_up_prior(arguments, ros_processes):
    argv = [a for argument in arguments for a in ('-p', argument)]
    node = ros_processes.start('nv_estimator', 'nv-estimator', *argv)
    assert 'prior_low_k < prior_high_k' in _refused(node, 'prior_low_k')


def test_estimator_check_in_process(ros_context):
    from nv_estimator.estimator_node import EstimatorNode

    with pytest.raises(InvalidParameterError) as info:
        EstimatorNode(context=ros_context,
                      parameter_overrides=[Parameter('prior_high_k', value=290.0)])
    assert info.value.field == 'prior_low_k'


def test_sequencer_refuses_a_ladder_the_backend_cannot_play(ros_context):
    # The default 20 K search range needs a 12.9 ns first stage: refused for a backend whose
    # shortest tau is 80 ns (a Pulse Streamer's 50 ns pulses with the I/Q settle and hold).
    from nv_sequencer.sequencer_node import SequencerNode

    with pytest.raises(InvalidParameterError) as info:
        SequencerNode(context=ros_context,
                      parameter_overrides=[Parameter('min_tau_s', value=80e-9)])
    assert info.value.field == 'min_tau_s'
    assert 'narrow search_low_k / search_high_k' in info.value.reason


def _set(probe, node_name, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return probe.call(SetParameters, f'{node_name}/set_parameters', request).results[0]


def test_set_parameters_uses_the_same_check(ros_processes, ros_probe):
    node = ros_processes.start('nv_estimator', 'nv-estimator', '-p', 'prior_low_k:=300.0',
                               '-p', 'prior_high_k:=310.0')
    ros_probe.wait_for_node('/nv/nv_estimator')
    refused = _set(ros_probe, '/nv/nv_estimator', 'prior_high_k', 299.0)
    assert not refused.successful
    assert 'prior_low_k < prior_high_k' in refused.reason
    assert _set(ros_probe, '/nv/nv_estimator', 'prior_high_k', 320.0).successful
    got = ros_probe.call(GetParameters, '/nv/nv_estimator/get_parameters',
                         GetParameters.Request(names=['prior_high_k']))
    assert got.values[0].double_value == 320.0
    assert node.returncode is None


def test_start_up_only_parameters_are_read_only(ros_processes, ros_probe):
    ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'period_s:=0.5')
    ros_probe.wait_for_node('/nv/nv_sequencer')
    result = _set(ros_probe, '/nv/nv_sequencer', 'period_s', 2.0)
    assert not result.successful
    assert 'read-only' in result.reason
    got = ros_probe.call(GetParameters, '/nv/nv_sequencer/get_parameters',
                         GetParameters.Request(names=['period_s']))
    assert got.values[0].double_value == 0.5


@pytest.mark.parametrize('package, executable', list(NODES))
def test_help_lists_one_parameter_per_line(package, executable, ros_executable):
    done = subprocess.run([str(ros_executable(package, executable)), '--help'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    for name, spec in NODES[package, executable].items():
        lines = [line for line in done.stdout.splitlines()
                 if re.match(rf'\s+{name} \(', line)]
        assert len(lines) == 1, done.stdout
        kind = {int: 'integer', float: 'double', str: 'string', bool: 'bool',
                list: 'double_array'}[
            type(spec.default)]
        if isinstance(spec.default, list) and isinstance(spec.default[0], str):
            kind = 'string_array'                # program_sources
        if spec.bounds is None:
            assert f'{name} ({kind}, default {spec.default!r}' in lines[0]
        else:
            assert f'{name} ({kind}, default {spec.default!r}, ' \
                   f'range [{spec.bounds[0]!r}, {spec.bounds[1]!r}]' in lines[0]
        assert lines[0].endswith(spec.description)


def test_the_sequencers_target_memo_stays_bounded():
    from nv_sequencer import sequencer_node

    values = {name: spec.default for name, spec in SEQUENCER_PARAMETERS.items()}
    values.update(protocol='ramsey', tau_s=1e-7)
    first, _ = sequencer_node.build_target(dict(values, operating_temperature_k=300.0))
    again, _ = sequencer_node.build_target(dict(values, operating_temperature_k=300.0))
    assert again is first
    for step in range(3 * sequencer_node.TARGETS_MEMO_SIZE):
        sequencer_node.build_target(dict(values, operating_temperature_k=301.0 + 0.01 * step))
    assert len(sequencer_node._TARGETS) == sequencer_node.TARGETS_MEMO_SIZE
    program, _ = sequencer_node.build_target(dict(values, operating_temperature_k=300.0))
    assert program is not first                  # dropped from the memo, built again
    assert program == first
