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
Launch one sensor stack of the NV thermometry suite under one namespace.

The nodes are those of ``nv_bringup.suite.SUITE`` (sequencer, simulated backend, estimator,
recorder), with its parameter files: the same executables, names and parameters as the
pip-only ``nv-suite`` starts. Usage (full ROS 2 Jazzy installation)::

    ros2 launch nv_bringup nv_suite.launch.py namespace:=nv record:=true output:=recordings/run1

The recorder writes its bag to ``<output>/<namespace>`` (default output: ``recordings/<UTC
time>``), as ``nv-suite --record <output>`` does; ``record:=false`` starts no recorder.
``backend:=pulse_streamer`` starts the Pulse Streamer driver in place of the simulated backend
(``nv_bringup.suite.stack``), as ``nv-suite --backend pulse_streamer`` does; it is a managed
(lifecycle) node (``launch_ros.actions.LifecycleNode``), configured once it runs and activated
once configured, by lifecycle events (``ChangeState``; activate on the transition from
``configuring`` to ``inactive`` only, so that a ``deactivate`` by hand stays). ``live:=true``
adds the live view (``nv-live``: the topics over the Foxglove WebSocket protocol for the Foxglove
app, on ``live_address``:``live_port``, default the parameter file's 127.0.0.1:8765), as
``nv-suite --live [--live-address A] [--live-port P]`` does. ``roles:=sequencer,sim_backend``
starts only those roles (the placement of a stack over several hosts of one DDS domain), as
``nv-suite --roles`` does. The sequencer, the simulated backend and the estimator run as one
process (``nv_bridge``'s ``nv-container``, an ``ExecuteProcess`` with the supervisor's command
line: ``nv_bringup.suite.COMPOSED_ROLES``, ``container_argv``); ``compose:=all`` puts the
recorder in it too, as ``nv-suite --compose all`` does, and ``compose:=false`` (or ``none``)
starts a process per node, as ``nv-suite --no-compose`` does. Every node runs
with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the environment sets that variable or
``discovery_range:=SUBNET`` (or ``OFF``, ``SYSTEM_DEFAULT``) asks otherwise
(``nv_bringup.suite.discovery_range``), as ``nv-suite --discovery-range`` does.
"""

import os
from typing import List

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, OpaqueFunction, \
    RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition
from nv_bringup import suite


def _flag(text: str, name: str) -> bool:
    value = suite.flag_value(text)
    if value is None:
        raise ValueError(f'launch argument {name}: expected true or false, got {text!r}')
    return value


def _nodes(context: LaunchContext) -> list:
    """Return the actions (nodes, the container) of the stack, for the launch arguments."""
    namespace = suite.namespace_path(LaunchConfiguration('namespace').perform(context))
    record = _flag(LaunchConfiguration('record').perform(context), 'record')
    output = LaunchConfiguration('output').perform(context) or str(suite.default_record_dir())
    backend = LaunchConfiguration('backend').perform(context)
    discovery = suite.discovery_range(os.environ,
                                      LaunchConfiguration('discovery_range').perform(context))
    placed = _roles(LaunchConfiguration('roles').perform(context), backend)
    compose = suite.compose_mode(LaunchConfiguration('compose').perform(context))
    env = {suite.DISCOVERY_RANGE_VARIABLE: discovery}
    started = [node for node in suite.stack(backend) if (not placed or node.role in placed)
               and (record or node is not suite.RECORDER)]
    roles = suite.composed_roles([node.role for node in started], compose)
    members = [suite.spec(role) for role in roles]
    nodes = []
    if members:
        # One container: each node with exactly its own process's arguments (nv-suite's).
        argv = suite.container_argv([(node, suite.node_argv(
            node, namespace, overrides=_overrides(node, record, output, namespace)))
            for node in members])
        # Named as launch_ros names a node's process (its executable): [nv-container-1] ...
        nodes.append(ExecuteProcess(cmd=argv, name=suite.CONTAINER_EXECUTABLE,
                                    output='screen', additional_env=env))
    for node in started:
        if node in members:
            continue
        parameters = [str(suite.params_file_path(ref)) for ref in node.params_files]
        values = _overrides(node, record, output, namespace)
        if values:
            parameters.append(values)
        options = {'package': node.package, 'executable': node.executable,
                   'name': node.name, 'namespace': namespace, 'parameters': parameters,
                   'output': 'screen', 'additional_env': env}
        if node.managed:
            nodes += _managed(LifecycleNode(**options))
        else:
            nodes.append(Node(**options))
    if _flag(LaunchConfiguration('live').perform(context), 'live') \
            and (not placed or suite.LIVE.role in placed):
        nodes.append(_live_node(context, namespace, discovery))
    return nodes


def _overrides(node, record: bool, output: str, namespace: str) -> dict:
    """Return the parameters the launch arguments set on ``node`` (start gate, bag)."""
    values = dict(suite.recording_parameters(node, record))
    if node is suite.RECORDER:
        values[suite.OUTPUT_PARAMETER] = str(suite.bag_directory(output, namespace))
    return values


def _roles(text: str, backend: str) -> List[str]:
    """Return the roles of ``roles:=`` (comma-separated; none: every role)."""
    placed = [role.strip() for role in text.split(',') if role.strip()]
    known = {node.role for node in suite.stack(backend, live=True)}
    if set(placed) - known:
        raise ValueError(f'launch argument roles: expected roles of {sorted(known)}, got '
                         f'{placed}')
    return placed


def _managed(node: LifecycleNode) -> list:
    """Return ``node`` with the events that configure it, then activate it once configured."""
    def change(transition_id: int) -> EmitEvent:
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                           transition_id=transition_id))

    activate = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=node, start_state='configuring', goal_state='inactive',
        entities=[change(Transition.TRANSITION_ACTIVATE)]))
    return [node, activate, change(Transition.TRANSITION_CONFIGURE)]


def _live_node(context: LaunchContext, namespace: str, discovery: str) -> Node:
    """Return the live view's Node action (``suite.LIVE``), for the launch arguments."""
    port = LaunchConfiguration('live_port').perform(context).strip()
    try:
        values = suite.live_parameters(0, 1, int(port) if port else None,
                                       LaunchConfiguration('live_address').perform(context))
    except ValueError:
        raise ValueError(f'launch argument live_port: expected a port number, got '
                         f'{port!r}') from None
    files = [str(suite.params_file_path(ref)) for ref in suite.LIVE.params_files]
    return Node(package=suite.LIVE.package, executable=suite.LIVE.executable,
                name=suite.LIVE.name, namespace=namespace,
                parameters=files + ([values] if values else []), output='screen',
                additional_env={suite.DISCOVERY_RANGE_VARIABLE: discovery})


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments; the nodes are made from ``suite.SUITE`` once they are known."""
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value=suite.DEFAULT_NAMESPACE,
                              description='Sensor namespace of the topics.'),
        DeclareLaunchArgument('record', default_value='true',
                              description='Start the recorder (true or false).'),
        DeclareLaunchArgument('backend', default_value=suite.SIM_BACKEND.role,
                              description='The backend: sim_backend or pulse_streamer (the '
                              'Pulse Streamer driver).'),
        DeclareLaunchArgument('output', default_value='',
                              description='Recording directory; the bag is <output>/<namespace>'
                              ' (default recordings/<UTC time>).'),
        DeclareLaunchArgument('discovery_range', default_value='',
                              description='ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes: LOCALHOST,'
                              " SUBNET, OFF or SYSTEM_DEFAULT (default: the environment's, "
                              'else LOCALHOST).'),
        DeclareLaunchArgument('live', default_value='false',
                              description='Start the live view too (true or false): the topics '
                              'over the Foxglove WebSocket protocol for the Foxglove app.'),
        DeclareLaunchArgument('live_address', default_value='',
                              description='The live view listens on this IP address (default: '
                              'that of the parameter file, 127.0.0.1; 0.0.0.0: every '
                              'interface).'),
        DeclareLaunchArgument('live_port', default_value='',
                              description='TCP port of the live view (default: that of the '
                              'parameter file, 8765).'),
        DeclareLaunchArgument('compose', default_value=suite.DEFAULT_COMPOSE,
                              description='Which nodes run as one process (nv-container): '
                              'loop, the sequencer, the simulated backend and the estimator '
                              '(also true); all, the recorder too (the least CPU, but a crash '
                              'of the loop ends the recording); none or false, a process per '
                              'node.'),
        DeclareLaunchArgument('roles', default_value='',
                              description='Start only these roles of the stack, comma-separated '
                              '(e.g. sequencer,sim_backend on a set-up PC; default: all): the '
                              'placement on this host (docs/several_hosts.md).'),
        OpaqueFunction(function=_nodes),
    ])
