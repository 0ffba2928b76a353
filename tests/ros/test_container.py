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
``nv-container`` (``nv_bridge.container``): several of the suite's nodes in one process.

Its command line (bad input: one line, exit code 2; ``--list``; ``--help``), the components
every node package lists, and a real container of the backend and the estimator: both nodes
in the graph with their own names and parameters (a ``-p`` of one does not reach the other),
counts flowing from one to the other inside the process, a bad parameter of either one line
and exit code 2, a clean stop (each node flushed, then released).
"""

import subprocess
import sys

from ament_index_python.packages import get_package_prefix
from nv_bridge import container, node_runtime
from nv_bridge.node_runtime import Component
from nv_bridge.qos import RESULTS_QOS
from nv_msgs_py.msg import TemperatureEstimate
import pytest
from rcl_interfaces.srv import GetParameters

CONTAINER = (f'{get_package_prefix("nv_bridge")}/lib/nv_bridge/nv-container')
NODES = ('nv-estimator', 'nv-live', 'nv-pulse-streamer', 'nv-recorder', 'nv-sequencer',
         'nv-sim-backend')


def _run(*args):
    return subprocess.run([sys.executable, CONTAINER, *args], capture_output=True, text=True,
                          timeout=60)


def test_every_node_package_lists_its_component():
    assert sorted(container.available()) == sorted(NODES)
    components = container.load(list(NODES))
    assert all(isinstance(c, Component) for c in components)
    assert [c.program for c in components] == list(NODES)
    done = _run('--list')
    assert done.returncode == 0 and done.stdout.split() == sorted(NODES)


@pytest.mark.parametrize('args, message', [
    pytest.param([], 'expected --node NAME', id='nothing'),
    pytest.param(['--ros-args', '-r', '__ns:=/nv'],
                 "expected --node NAME first, got '--ros-args'", id='arguments-first'),
    pytest.param(['--node'], '--node without a node name', id='no-name'),
    pytest.param(['--node', 'nv-estimator', '--node', '--ros-args'],
                 '--node without a node name (the 2. one)', id='second-without-name'),
    pytest.param(['--node', 'nv-planner'], "no component 'nv-planner': installed are",
                 id='unknown'),
])
def test_a_bad_command_line_is_one_line_and_exit_code_2(args, message):
    done = _run(*args)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('nv-container: error: ') and message in \
        lines[0], lines


def test_help():
    done = _run('--help')
    assert done.returncode == 0 and 'usage: nv-container --node NAME' in done.stdout


def _node_args(executable, *params):
    out = ['--node', executable, '--ros-args', '-r', '__ns:=/nv']
    for param in params:
        out += ['-p', param]
    return out


def _parameters(probe, node, name):
    request = GetParameters.Request(names=[name])
    return probe.call(GetParameters, f'{node}/get_parameters', request).values


def test_a_container_runs_its_nodes_each_with_its_own_arguments(ros_processes, ros_probe):
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    process = ros_processes.start_python(
        CONTAINER, *_node_args('nv-sim-backend', 'time_scale:=50.0', 'seed:=7'),
        *_node_args('nv-estimator', 'prior_low_k:=296.0'), name='container')
    # A program for the backend: the estimator then estimates from its counts.
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-r', '__ns:=/nv')
    ros_probe.wait_for_messages(estimates, 3, what='estimates of the composed estimator')
    ros_probe.wait_for_node('/nv/nv_sim_backend')
    ros_probe.wait_for_node('/nv/nv_estimator')
    # Each node has its own -p, and only its own (the estimator declares no seed).
    assert _parameters(ros_probe, '/nv/nv_sim_backend', 'seed')[0].integer_value == 7
    assert _parameters(ros_probe, '/nv/nv_estimator', 'prior_low_k')[0].double_value == 296.0
    assert _parameters(ros_probe, '/nv/nv_estimator', 'seed') == []       # not its parameter
    # One process: the counts went from the backend to the estimator inside it.
    assert ros_probe.node.count_publishers('/nv/counts') == 1
    assert sequencer.stop() == 0
    assert process.stop() == 0, process.log()
    log = process.log()
    for node in ('nv_sim_backend', 'nv_estimator'):
        assert f'[nv.{node}]: releasing ROS resources' in log, log
    # Every node flushed before any said it releases (a supervisor may kill it after that).
    assert log.index('[nv.nv_estimator]: shutting down') < log.index(
        '[nv.nv_sim_backend]: releasing ROS resources')


@pytest.mark.parametrize('bad', [
    pytest.param(('nv-sim-backend', 'time_scale:=-1.0'), id='backend'),
    pytest.param(('nv-estimator', 'prior_low_k:=320.0'), id='estimator'),
])
def test_a_bad_parameter_of_any_node_is_one_line_and_exit_code_2(ros_processes, bad):
    executable, param = bad
    nodes = [('nv-sim-backend',), ('nv-estimator',)]
    args = [word for node in nodes for word in _node_args(
        node[0], *([param] if node[0] == executable else []))]
    process = ros_processes.start_python(CONTAINER, *args, name='container')
    assert process.popen.wait(timeout=60) == 2, process.log()
    fatal = [line for line in process.log().splitlines() if '[FATAL]' in line]
    assert len(fatal) == 1 and 'invalid parameter' in fatal[0] and \
        param.split(':=')[0] in fatal[0], fatal


class _Timer:
    """A timer that notes its cancel."""

    def __init__(self, name, calls):
        self.name, self.calls = name, calls

    def cancel(self):
        self.calls.append(('cancel', self.name))


class _Node:
    """A node of one timer."""

    def __init__(self, name, calls):
        self.name, self.calls = name, calls
        self.timers = [_Timer(name, calls)]


class _Executor:
    """An executor that must keep its nodes."""

    def remove_node(self, node):      # pragma: no cover (must not be called)
        raise AssertionError('the events executor may crash when spun after remove_node')


def test_the_nodes_with_a_stop_hook_stop_last(monkeypatch):
    # A recorder in a container (its drain is its stop hook) must take what the others
    # published, their last messages included: their timers are cancelled (no batch of the
    # backend during the drain) and they are flushed before any hook runs.
    calls = []
    monkeypatch.setattr(node_runtime, 'flush_publishers',
                        lambda node, **_: calls.append(('flush', node.name)) or True)
    nodes = [_Node(name, calls) for name in ('recorder', 'sequencer', 'backend')]
    hooks = [lambda node, ex: calls.append(('drain', node.name)), None, None]
    node_runtime._stop_hooked_last(nodes, hooks, _Executor())
    assert calls == [('cancel', 'sequencer'), ('cancel', 'backend'), ('flush', 'sequencer'),
                     ('flush', 'backend'), ('drain', 'recorder')]


#: run_nodes with a node whose timer raises (a bug) and a node with a stop hook.
RAISING = r"""
import sys
from nv_bridge.node_runtime import run_nodes
from rclpy.node import Node

class Buggy(Node):
    def __init__(self):
        super().__init__('buggy')
        self.create_timer(0.05, self.tick)

    def tick(self):
        raise RuntimeError('a bug in a callback')

def drained(node, executor):
    print('hook of', node.get_name(), 'ran', flush=True)

sys.exit(run_nodes([(lambda: Node('hooked'), {}), (Buggy, {})], program='test',
                   init_args=[], on_stop=[drained, None]))
"""


def test_a_bug_in_a_callback_still_runs_the_stop_hooks(ros_domain):
    done = subprocess.run([sys.executable, '-c', RAISING], capture_output=True, text=True,
                          timeout=60, env=ros_domain.env)
    assert done.returncode == 1, done.stderr
    assert 'RuntimeError: a bug in a callback' in done.stderr
    assert 'hook of hooked ran' in done.stdout
    assert 'releasing ROS resources' in done.stderr


def test_a_process_of_one_hooked_node_or_of_none_is_stopped_as_before(monkeypatch):
    calls = []
    monkeypatch.setattr(node_runtime, 'flush_publishers',
                        lambda node, **_: calls.append(('flush', node.name)) or True)
    executor = _Executor()
    node_runtime._stop_hooked_last([_Node('a', calls), _Node('b', calls)], (), executor)
    assert calls == []                  # no hook: run_nodes flushes them all at the end
    node_runtime._stop_hooked_last([_Node('recorder', calls)],
                                   [lambda node, ex: calls.append(('drain', node.name))],
                                   executor)
    assert calls == [('drain', 'recorder')]
