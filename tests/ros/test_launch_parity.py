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
The launch file and the pip-only supervisor start the same processes.

``launch`` and ``launch_ros`` are not on PyPI, so small stand-ins are put into ``sys.modules``:
they record the arguments of every ``Node(...)`` and evaluate ``LaunchConfiguration`` from a
dictionary of launch arguments. The installed launch file is loaded by path and its nodes are
turned into the command line ``launch_ros`` runs (``<lib/pkg/exe> --ros-args -r __node:=name
-r __ns:=/ns --params-file f ...``, a parameter dictionary as ``-p name:=value``), which must
equal :func:`nv_bringup.supervisor.suite_commands`' for the same namespace and recording
directory: executables, packages, node names, namespaces, parameter files and parameters.
"""

import importlib.util
import os
from pathlib import Path
import re
import sys
import types

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from nv_bringup import suite
from nv_bringup.supervisor import suite_commands
import pytest

LAUNCH_FILE = Path(get_package_share_directory('nv_bringup')) / 'launch' / 'nv_suite.launch.py'


class FakeContext:
    """The launch context: only the evaluated launch arguments."""

    def __init__(self, arguments):
        self.launch_configurations = dict(arguments)


class FakeLaunchDescription:

    def __init__(self, entities):
        self.entities = list(entities)


class FakeDeclareLaunchArgument:

    def __init__(self, name, default_value=None, description=''):
        self.name, self.default_value, self.description = name, default_value, description


class FakeOpaqueFunction:

    def __init__(self, function, args=None, kwargs=None):
        self.function, self.args, self.kwargs = function, args or [], kwargs or {}


class FakeLaunchConfiguration:

    def __init__(self, name, default=None):
        self.name = name

    def perform(self, context):
        return context.launch_configurations[self.name]


class FakeNode:
    """``launch_ros.actions.Node``: keeps its keyword arguments."""

    def __init__(self, **kwargs):
        self.kwargs = kwargs


class FakeExecuteProcess(FakeNode):
    """``launch.actions.ExecuteProcess``: a process (the container), its command ``cmd``."""


class FakeLifecycleNode(FakeNode):
    """``launch_ros.actions.LifecycleNode``: a node (the same command line), managed."""


class FakeEvent:
    """An action, an event or an event handler of launch: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class FakeEmitEvent(FakeEvent):
    pass


class FakeRegisterEventHandler(FakeEvent):
    pass


class FakeOnStateTransition(FakeEvent):
    pass


class FakeChangeState(FakeEvent):
    pass


def fake_matches_action(action):
    return ('matches', action)


def _module(name, **attributes):
    module = types.ModuleType(name)
    module.__dict__.update(attributes)
    return module


@pytest.fixture
def fake_launch(monkeypatch):
    """Put the stand-ins of launch, launch.actions, ... and launch_ros.actions in place."""
    actions = _module('launch.actions', DeclareLaunchArgument=FakeDeclareLaunchArgument,
                      OpaqueFunction=FakeOpaqueFunction, EmitEvent=FakeEmitEvent,
                      ExecuteProcess=FakeExecuteProcess,
                      RegisterEventHandler=FakeRegisterEventHandler)
    events = _module('launch.events', matches_action=fake_matches_action)
    lifecycle_events = _module('launch_ros.events.lifecycle', ChangeState=FakeChangeState)
    ros_events = _module('launch_ros.events', lifecycle=lifecycle_events)
    handlers = _module('launch_ros.event_handlers', OnStateTransition=FakeOnStateTransition)
    substitutions = _module('launch.substitutions', LaunchConfiguration=FakeLaunchConfiguration)
    launch = _module('launch', LaunchDescription=FakeLaunchDescription,
                     LaunchContext=FakeContext, actions=actions, substitutions=substitutions,
                     events=events)
    ros_actions = _module('launch_ros.actions', Node=FakeNode, LifecycleNode=FakeLifecycleNode)
    launch_ros = _module('launch_ros', actions=ros_actions, events=ros_events,
                         event_handlers=handlers)
    for name, module in (('launch', launch), ('launch.actions', actions),
                         ('launch.events', events), ('launch.substitutions', substitutions),
                         ('launch_ros', launch_ros), ('launch_ros.actions', ros_actions),
                         ('launch_ros.events', ros_events),
                         ('launch_ros.events.lifecycle', lifecycle_events),
                         ('launch_ros.event_handlers', handlers)):
        monkeypatch.setitem(sys.modules, name, module)


def load_launch_file(path: Path):
    """Import a launch file by path, as ``ros2 launch`` does."""
    spec = importlib.util.spec_from_file_location(f'launch_file_{abs(hash(path))}', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def launched_entities(module, **arguments):
    """Return the actions of the description for the launch arguments given."""
    description = module.generate_launch_description()
    declared = {e.name: e.default_value for e in description.entities
                if isinstance(e, FakeDeclareLaunchArgument)}
    unknown = set(arguments) - set(declared)
    assert not unknown, f'not launch arguments: {unknown}'
    context = FakeContext({**declared, **arguments})
    entities = [e for e in description.entities if not isinstance(e, FakeOpaqueFunction)]
    for entity in description.entities:
        if isinstance(entity, FakeOpaqueFunction):
            entities += list(entity.function(context, *entity.args, **entity.kwargs))
    return entities


def launched_nodes(module, **arguments):
    """Return the Node actions of the description for the launch arguments given."""
    return [e for e in launched_entities(module, **arguments) if isinstance(e, FakeNode)]


def launch_ros_argv(node: FakeNode):
    """Return the command line launch_ros makes of a Node (a parameter dict as -p for rcl)."""
    kwargs = node.kwargs
    if isinstance(node, FakeExecuteProcess):
        return [str(word) for word in kwargs['cmd']]
    package, executable = kwargs['package'], kwargs['executable']
    argv = [str(Path(get_package_prefix(package)) / 'lib' / package / executable), '--ros-args']
    if kwargs.get('name'):
        argv += ['-r', f'__node:={kwargs["name"]}']
    if kwargs.get('namespace'):
        argv += ['-r', f'__ns:={suite.namespace_path(kwargs["namespace"])}']
    for parameters in kwargs.get('parameters', []):
        if isinstance(parameters, dict):
            for name, value in parameters.items():
                argv += ['-p', f'{name}:={suite.format_parameter(value)}']
        else:
            argv += ['--params-file', str(parameters)]
    return argv


def executables(nodes):
    """Return the executables the launched processes run (a container's nodes included)."""
    out = []
    for node in nodes:
        if isinstance(node, FakeExecuteProcess):
            cmd = node.kwargs['cmd']
            out += [cmd[i + 1] for i, word in enumerate(cmd) if word == '--node']
        else:
            out.append(node.kwargs['executable'])
    return out


def supervised(namespaces, record, **options):
    """Return the supervisor's commands as ``nv-suite`` makes them (composed by default)."""
    options.setdefault('compose', True)
    return suite_commands(namespaces, record, **options)


def assert_same_processes(nodes, commands):
    """Assert that the launched nodes are the supervisor's commands, whatever the order."""
    launched = sorted(launch_ros_argv(n) for n in nodes)
    supervised = sorted(commands.values())
    assert launched == supervised


@pytest.mark.parametrize('compose', ['true', 'false', 'loop', 'all', 'none'])
@pytest.mark.parametrize('arguments, namespaces, record', [
    pytest.param({'output': '/data/run1'}, ['nv'], Path('/data/run1'), id='defaults'),
    pytest.param({'namespace': 'lab/nv3', 'output': 'rec'}, ['/lab/nv3'], Path('rec'),
                 id='namespace'),
    pytest.param({'namespace': '/nv2', 'record': 'false'}, ['nv2'], None, id='no-recorder'),
])
def test_launch_file_starts_what_the_supervisor_starts(fake_launch, arguments, namespaces,
                                                       record, compose):
    nodes = launched_nodes(load_launch_file(LAUNCH_FILE), compose=compose, **arguments)
    assert_same_processes(nodes, supervised(namespaces, record, compose=compose))
    expected = [n for n in suite.SUITE if record is not None or n is not suite.RECORDER]
    assert sorted(executables(nodes)) == sorted(n.executable for n in expected)
    containers = [n for n in nodes if isinstance(n, FakeExecuteProcess)]
    loop = ['nv-sequencer', 'nv-sim-backend', 'nv-estimator']
    if compose in ('true', 'loop', 'all'):
        # One container of the loop's three nodes; the recorder a process of its own, but in
        # mode all (then in the container, first: up when the others publish).
        (container,) = containers
        recorder = ['nv-recorder'] if compose == 'all' and record is not None else []
        assert executables(containers) == recorder + loop
        assert container.kwargs['name'] == 'nv-container'
        assert container.kwargs['output'] == 'screen'
    else:
        assert not containers
    for node in nodes:
        if isinstance(node, FakeExecuteProcess):
            continue
        files = [p for p in node.kwargs['parameters'] if not isinstance(p, dict)]
        assert files == [str(suite.params_file_path(suite.SUITE_PARAMS))]
        assert all(Path(f).is_file() for f in files)
        assert node.kwargs['output'] == 'screen'


def test_the_default_recording_directory_is_the_supervisors(fake_launch):
    nodes = launched_nodes(load_launch_file(LAUNCH_FILE))
    recorder, = [n for n in nodes if n.kwargs.get('executable') == 'nv-recorder']
    output = recorder.kwargs['parameters'][-1]['output']
    assert re.fullmatch(r'recordings/\d{8}T\d{6}Z/nv', output), output


def test_the_launch_arguments(fake_launch):
    description = load_launch_file(LAUNCH_FILE).generate_launch_description()
    declared = {e.name: e.default_value for e in description.entities
                if isinstance(e, FakeDeclareLaunchArgument)}
    assert declared == {'namespace': 'nv', 'record': 'true', 'output': '',
                        'backend': 'sim_backend', 'discovery_range': '', 'live': 'false',
                        'live_address': '', 'live_port': '', 'roles': '', 'compose': 'loop'}


@pytest.mark.parametrize('arguments, roles', [
    pytest.param({'roles': 'sequencer,sim_backend'}, ['sequencer', 'sim_backend'], id='setup'),
    pytest.param({'roles': 'estimator, recorder', 'live': 'true'},
                 ['estimator', 'recorder'], id='analysis-without-live'),
    pytest.param({'roles': 'estimator,recorder,live', 'live': 'true'},
                 ['estimator', 'recorder', 'live'], id='analysis'),
])
def test_a_placement_starts_what_the_supervisor_starts_there(fake_launch, arguments, roles):
    nodes = launched_nodes(load_launch_file(LAUNCH_FILE), output='/data/run1', **arguments)
    commands = supervised(['nv'], Path('/data/run1'), live=arguments.get('live') == 'true',
                          roles=roles)
    assert sorted(r for name in commands for r in suite.group_roles(name)) == sorted(roles)
    assert_same_processes(nodes, commands)


def test_an_unknown_role_is_refused(fake_launch):
    with pytest.raises(ValueError, match='launch argument roles: expected roles of'):
        launched_nodes(load_launch_file(LAUNCH_FILE), roles='sequencer,planner')
    with pytest.raises(suite.SuiteError, match='--roles: expected roles of the stack'):
        suite_commands(['nv'], None, roles=['planner'])


@pytest.mark.parametrize('arguments, options', [
    pytest.param({'live': 'true'}, {}, id='defaults'),
    pytest.param({'live': 'true', 'live_port': '9000', 'live_address': '0.0.0.0'},
                 {'live_port': 9000, 'live_address': '0.0.0.0'}, id='port-and-address'),
    pytest.param({'live': 'false', 'live_port': '9000'}, None, id='off'),
])
def test_the_live_view_is_started_as_the_supervisor_starts_it(fake_launch, arguments, options):
    nodes = launched_nodes(load_launch_file(LAUNCH_FILE), output='/data/run1', **arguments)
    live = options is not None
    assert_same_processes(nodes, supervised(['nv'], Path('/data/run1'), live=live,
                                            **(options or {})))
    assert ('nv-live' in executables(nodes)) == live


@pytest.mark.parametrize('environment, argument, expected', [
    pytest.param(None, '', 'LOCALHOST', id='default-localhost'),
    pytest.param('SUBNET', '', 'SUBNET', id='the-environment-says-otherwise'),
    pytest.param('SUBNET', 'localhost', 'LOCALHOST', id='the-argument-wins'),
    pytest.param(None, 'off', 'OFF', id='argument'),
])
def test_every_node_runs_with_the_suites_discovery_range(fake_launch, monkeypatch,
                                                         environment, argument, expected):
    if environment is None:
        monkeypatch.delenv(suite.DISCOVERY_RANGE_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(suite.DISCOVERY_RANGE_VARIABLE, environment)
    nodes = launched_nodes(load_launch_file(LAUNCH_FILE), discovery_range=argument)
    assert nodes
    ranges = {n.kwargs['additional_env'][suite.DISCOVERY_RANGE_VARIABLE] for n in nodes}
    assert ranges == {expected}
    # nv-suite decides the same way (its --discovery-range, the environment, LOCALHOST).
    assert suite.discovery_range(os.environ, argument) == expected


def test_a_bad_discovery_range_is_refused(fake_launch):
    with pytest.raises(suite.SuiteError, match='discovery range: expected one of'):
        launched_nodes(load_launch_file(LAUNCH_FILE), discovery_range='everywhere')


def test_the_pulse_streamer_backend_is_started_as_the_supervisor_starts_it(fake_launch):
    nodes = launched_nodes(load_launch_file(LAUNCH_FILE), backend='pulse_streamer',
                           output='/data/run1')
    assert_same_processes(nodes, supervised(['nv'], Path('/data/run1'),
                                            backend='pulse_streamer'))
    assert 'nv-pulse-streamer' in executables(nodes)
    assert 'nv-sim-backend' not in executables(nodes)
    # The driver stays a process of its own (it owns the device); the others are composed.
    driver, = [n for n in nodes if isinstance(n, FakeLifecycleNode)]
    assert driver.kwargs['executable'] == 'nv-pulse-streamer'


def _lifecycle_events(entities):
    """Return {what: transition id} of the ChangeState events in ``entities`` (see below)."""
    from lifecycle_msgs.msg import Transition

    drivers = [e for e in entities if isinstance(e, FakeLifecycleNode)]
    events = {}
    for entity in entities:
        if isinstance(entity, FakeEmitEvent):
            change = entity.kwargs['event']
            assert change.kwargs['lifecycle_node_matcher'] == ('matches', drivers[0])
            events['at start'] = change.kwargs['transition_id']
        if isinstance(entity, FakeRegisterEventHandler):
            (handler,) = entity.args
            options = handler.kwargs
            assert options['target_lifecycle_node'] is drivers[0]
            (emit,) = options['entities']
            change = emit.kwargs['event']
            assert change.kwargs['lifecycle_node_matcher'] == ('matches', drivers[0])
            events[(options['start_state'], options['goal_state'])] = \
                change.kwargs['transition_id']
    assert set(events.values()) <= {Transition.TRANSITION_CONFIGURE,
                                    Transition.TRANSITION_ACTIVATE}
    return events


def test_the_pulse_streamer_driver_is_configured_then_activated(fake_launch):
    from lifecycle_msgs.msg import Transition

    entities = launched_entities(load_launch_file(LAUNCH_FILE), backend='pulse_streamer',
                                 output='/data/run1')
    managed = [e.kwargs['executable'] for e in entities if isinstance(e, FakeLifecycleNode)]
    assert managed == ['nv-pulse-streamer']
    # Configure once it runs; activate once configured (not after a deactivate by hand).
    assert _lifecycle_events(entities) == {
        'at start': Transition.TRANSITION_CONFIGURE,
        ('configuring', 'inactive'): Transition.TRANSITION_ACTIVATE}
    # nv-suite does the same for the same node (nv_bridge.lifecycle up).
    commands = supervised(['nv'], Path('/data/run1'), backend='pulse_streamer')
    managed_names = [name for name in commands if suite.bring_up_argv(name)]
    assert managed_names == ['nv/pulse_streamer']
    assert suite.bring_up_argv('nv/pulse_streamer')[1:5] == [
        '-m', 'nv_bridge.lifecycle', 'up', '/nv/nv_pulse_streamer']
    # On the simulated backend: no managed node, no lifecycle event.
    plain = launched_entities(load_launch_file(LAUNCH_FILE), output='/data/run1')
    assert not [e for e in plain if isinstance(e, (FakeLifecycleNode, FakeEmitEvent,
                                                   FakeRegisterEventHandler))]
    assert not [name for name in supervised(['nv'], Path('/data/run1'))
                if suite.bring_up_argv(name)]


@pytest.mark.parametrize('old, new', [
    pytest.param('        if node.managed:', '        if False:', id='not-managed'),
    pytest.param("start_state='configuring', ", '', id='activates-after-every-deactivate'),
    pytest.param('return [node, activate, change(Transition.TRANSITION_CONFIGURE)]',
                 'return [node, activate]', id='never-configured'),
])
def test_the_check_finds_a_lifecycle_that_drifted(fake_launch, tmp_path, old, new):
    from lifecycle_msgs.msg import Transition

    text = LAUNCH_FILE.read_text()
    assert text.count(old) == 1
    drifted = tmp_path / 'drifted.launch.py'
    drifted.write_text(text.replace(old, new))
    entities = launched_entities(load_launch_file(drifted), backend='pulse_streamer')
    events = {} if old.strip() == 'if node.managed:' else None
    try:
        events = _lifecycle_events(entities)
    except (KeyError, IndexError):
        pass
    assert events != {'at start': Transition.TRANSITION_CONFIGURE,
                      ('configuring', 'inactive'): Transition.TRANSITION_ACTIVATE}


def test_a_bad_record_flag_is_refused(fake_launch):
    with pytest.raises(ValueError, match='record: expected true or false'):
        launched_nodes(load_launch_file(LAUNCH_FILE), record='maybe')


@pytest.mark.parametrize('old, new, compose', [
    pytest.param('in suite.stack(backend) if', 'in suite.stack(backend)[1:] if', 'true',
                 id='node-missing'),
    pytest.param('suite.stack(backend)', 'suite.stack()', 'true', id='backend-ignored'),
    pytest.param("'name': node.name,", "'name': node.name + '_x',", 'true', id='wrong-name'),
    pytest.param('for ref in node.params_files]', 'for ref in node.params_files[:0]]', 'true',
                 id='no-parameter-file'),
    pytest.param('values[suite.OUTPUT_PARAMETER] = str(', 'str(', 'true',
                 id='recorder-output-missing'),
    pytest.param('values = dict(suite.recording_parameters(node, record))', 'values = {}',
                 'false', id='start-gate-missing'),
    pytest.param('overrides=_overrides(node, record, output, namespace)', 'overrides={}', 'true',
                 id='composed-start-gate-missing'),
    pytest.param('overrides=_overrides(node, record, output, namespace)',
                 'overrides=suite.recording_parameters(node, record)', 'all',
                 id='composed-recorder-output-missing'),
    pytest.param('roles = suite.composed_roles([node.role for node in started], compose)',
                 'roles = []', 'true', id='not-composed'),
    pytest.param('suite.composed_roles([node.role for node in started], compose)',
                 'suite.composed_roles([node.role for node in started])', 'all',
                 id='compose-mode-ignored'),
])
def test_the_check_finds_a_launch_file_that_drifted(fake_launch, tmp_path, old, new, compose):
    text = LAUNCH_FILE.read_text()
    assert text.count(old) == 1
    drifted = tmp_path / 'drifted.launch.py'
    drifted.write_text(text.replace(old, new))
    backend = 'pulse_streamer' if old == 'suite.stack(backend)' else 'sim_backend'
    nodes = launched_nodes(load_launch_file(drifted), output='/data/run1', backend=backend,
                           compose=compose)
    with pytest.raises(AssertionError):
        assert_same_processes(nodes, supervised(['nv'], Path('/data/run1'), backend=backend,
                                                compose=compose))
