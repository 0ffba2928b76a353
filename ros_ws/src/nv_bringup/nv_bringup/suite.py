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
The suite's description: which node executables make one sensor stack, with which parameters.

ROS-free (no rclpy, no launch): the launch file ``launch/nv_suite.launch.py`` and the pip-only
supervisor (``nv-suite``, :mod:`nv_bringup.supervisor`) both build their processes from
:data:`SUITE`, so the two cannot drift apart (``tests/ros/test_launch_parity.py`` proves it).

One sensor stack, under one namespace (default ``/nv``):

============ ============== ================ ================ ==============================
role         package        executable       node name        does
============ ============== ================ ================ ==============================
sequencer    nv_sequencer   nv-sequencer     nv_sequencer     chooses the pulse program,
                                                              closes the loop
sim_backend  nv_sim_backend nv-sim-backend   nv_sim_backend   runs programs, publishes
                                                              photon counts
estimator    nv_estimator   nv-estimator     nv_estimator     counts -> temperature +
                                                              Fisher diagnostics
recorder     nv_recording   nv-recorder      nv_recorder      the namespace's topics ->
                                                              rosbag2-layout bag
============ ============== ================ ================ ==============================

:func:`stack` ``(live=True)`` adds the live view (``nv_recording``'s ``nv-live``, node
``nv_live``: the namespace's topics over the Foxglove WebSocket protocol, for the Foxglove app
without ROS on the viewer), on ``127.0.0.1:8765`` (:data:`LIVE_PORT`; the stack ``i`` of
several on ``LIVE_PORT + i``: :func:`live_parameters`).

:func:`stack` ``('pulse_streamer')`` puts the hardware backend (``nv_pulse_streamer``, a
Swabian Pulse Streamer 8/2, or its simulated device) in place of ``sim_backend``; it reads
its rig's file ``nv_pulse_streamer/config/pulse_streamer.yaml`` before the suite's. It is a
managed (lifecycle) node (``NodeSpec.managed``): the launch file and the supervisor configure
and activate it after it starts (:func:`bring_up_argv`).

Discovery stays on this host: both start every node with ``ROS_AUTOMATIC_DISCOVERY_RANGE``
``LOCALHOST`` unless the environment sets that variable or the launch argument
``discovery_range`` / ``nv-suite --discovery-range`` asks for another range
(:func:`discovery_range`): a mistaken script on another machine of the network cannot reach
the sensor, and the sensor does not flood the network's discovery.

``ros2 run <package> <executable>`` starts a node by hand; the role names it in the stack
(the supervisor's process names, ``-P role:name=value``). Every node reads the suite's
parameter file ``nv_bringup/config/nv_suite.yaml``, whose sections are keyed
``/**/<node name>`` so that one file serves every namespace; an extra file can target one
sensor with a key ``/nv2/nv_sim_backend``. The recorder's ``namespace_filter`` is left at its
default, its own namespace, so each stack records its own topics (plus ``/diagnostics``).
"""

from dataclasses import dataclass
import datetime
from pathlib import Path
import re
import sys
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

#: The suite's parameter file, as a reference ``<package>/<path in its share directory>``.
SUITE_PARAMS = 'nv_bringup/config/nv_suite.yaml'
#: Namespace of a single sensor stack.
DEFAULT_NAMESPACE = 'nv'
#: The recorder's parameter that names its bag directory (renumbered on a restart).
OUTPUT_PARAMETER = 'output'

#: The environment variable of ROS 2's automatic discovery range (Jazzy).
DISCOVERY_RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: Its values, and the suite's default (unless the environment or an option says otherwise).
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT')
DEFAULT_DISCOVERY_RANGE = 'LOCALHOST'

_NAMESPACE_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


class SuiteError(ValueError):
    """A namespace, role or parameter override that the suite does not have."""


@dataclass(frozen=True)
class NodeSpec:
    """
    One node of a sensor stack.

    Attributes
    ----------
    role
        The node's role in the stack (``sequencer``, ``sim_backend``, ...): the name of its
        process in the supervisor and of its overrides.
    package, executable
        Where ``ros2 run <package> <executable>`` finds it.
    name
        The node's name: the key of its section in the parameter files.
    params_files
        Parameter files, as references ``<package>/<path in its share directory>``, in order.
    managed
        A managed (lifecycle) node: started unconfigured, then configured and activated by
        the launch file (lifecycle events) and by the supervisor (:func:`bring_up_argv`).

    """

    role: str
    package: str
    executable: str
    name: str
    params_files: Tuple[str, ...]
    managed: bool = False


SEQUENCER = NodeSpec('sequencer', 'nv_sequencer', 'nv-sequencer', 'nv_sequencer',
                     (SUITE_PARAMS,))
SIM_BACKEND = NodeSpec('sim_backend', 'nv_sim_backend', 'nv-sim-backend', 'nv_sim_backend',
                       (SUITE_PARAMS,))
ESTIMATOR = NodeSpec('estimator', 'nv_estimator', 'nv-estimator', 'nv_estimator',
                     (SUITE_PARAMS,))
RECORDER = NodeSpec('recorder', 'nv_recording', 'nv-recorder', 'nv_recorder', (SUITE_PARAMS,))
#: The nodes of one sensor stack.
SUITE: Tuple[NodeSpec, ...] = (SEQUENCER, SIM_BACKEND, ESTIMATOR, RECORDER)
#: The hardware backend (a Pulse Streamer 8/2), in place of the simulated one: its rig's
#: configuration, then the suite's file (its ``transport`` chooses the device or a simulated one).
PULSE_STREAMER = NodeSpec('pulse_streamer', 'nv_pulse_streamer', 'nv-pulse-streamer',
                          'nv_pulse_streamer',
                          ('nv_pulse_streamer/config/pulse_streamer.yaml', SUITE_PARAMS),
                          managed=True)
#: The backends a stack can run on, by role.
BACKENDS = {SIM_BACKEND.role: SIM_BACKEND, PULSE_STREAMER.role: PULSE_STREAMER}
#: The live view (the Foxglove WebSocket server of the namespace's topics), when asked for.
LIVE = NodeSpec('live', 'nv_recording', 'nv-live', 'nv_live', (SUITE_PARAMS,))
#: Its port (the Foxglove app's default connection, ws://127.0.0.1:8765).
LIVE_PORT = 8765


def stack(backend: str = SIM_BACKEND.role, live: bool = False) -> Tuple[NodeSpec, ...]:
    """
    Return the nodes of one sensor stack on ``backend`` (a role of :data:`BACKENDS`).

    ``live``: the live view (:data:`LIVE`) last.
    """
    if backend not in BACKENDS:
        raise SuiteError(f'unknown backend {backend!r}: expected one of {sorted(BACKENDS)}')
    nodes = tuple(BACKENDS[backend] if node is SIM_BACKEND else node for node in SUITE)
    return nodes + ((LIVE,) if live else ())


def live_parameters(index: int, count: int, port: Optional[int] = None,
                    address: str = '') -> Dict[str, Any]:
    """
    Return the parameters of the live view of the stack ``index`` of ``count``.

    ``port`` (default :data:`LIVE_PORT`, the parameter file's) and ``address`` (default the
    file's, ``127.0.0.1``) as asked; of several stacks the one ``index`` listens on
    ``port + index`` (``0``, any free port, stays 0). Nothing for one stack at the defaults.
    """
    values: Dict[str, Any] = {'address': address} if address else {}
    if port is not None or count > 1:
        base = LIVE_PORT if port is None else int(port)
        values['port'] = base + index if base else 0
    return values


#: The roles of a stack that composition (the default of ``nv-suite`` and of the launch file,
#: mode ``loop``; ``--no-compose``, ``compose:=false``: a process per node) runs in one
#: process: the sequencer, the simulated backend and the estimator, as nodes of one
#: ``nv-container`` (``nv_bridge.container``). The recorder (but in mode ``all``) and the live
#: view stay processes of their own (a crash of the loop's nodes does not end the recording),
#: and so does the Pulse Streamer
#: driver (it owns a device, which a crash of another node must not leave running; the launch
#: file drives its lifecycle by events on its own ``LifecycleNode`` action).
COMPOSED_ROLES = (SEQUENCER.role, SIM_BACKEND.role, ESTIMATOR.role)
#: What each mode of composition (``nv-suite --compose MODE``, ``compose:=MODE``) puts in one
#: process per stack: ``loop`` (the default) :data:`COMPOSED_ROLES`; ``all`` the recorder
#: too (the least CPU per batch: no message leaves the process, bench (s); but a crash of a
#: node of the loop ends the recording too: the bag is closed after a Python error, and left
#: for ``nv-replay repair`` after a hard crash); ``none`` a process per node.
COMPOSE_MODES: Dict[str, Tuple[str, ...]] = {
    'none': (),
    'loop': COMPOSED_ROLES,
    'all': (RECORDER.role,) + COMPOSED_ROLES,
}
DEFAULT_COMPOSE = 'loop'
#: The words of a flag (a launch argument such as ``record:=``, ``compose:=true``), lower case.
FLAG_WORDS = {'true': True, '1': True, 'yes': True, 'on': True,
              'false': False, '0': False, 'no': False, 'off': False}
#: Where ``ros2 run`` finds the container.
CONTAINER_PACKAGE, CONTAINER_EXECUTABLE = 'nv_bridge', 'nv-container'
#: Joins the roles of a container in its process's name (``'nv0/sequencer+sim_backend+...'``).
GROUP_SEPARATOR = '+'


def container_argv(members: Sequence[Tuple[NodeSpec, Sequence[str]]]) -> List[str]:
    """
    Return the command line of one container running ``members`` (node, its own argv).

    ``[<nv-container>, '--node', <executable>, <the node's argv after its executable>, ...]``:
    each node gets exactly the arguments (:func:`node_argv`) it has as a process of its own.
    """
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix(CONTAINER_PACKAGE))
    argv = [str(prefix / 'lib' / CONTAINER_PACKAGE / CONTAINER_EXECUTABLE)]
    for node, node_args in members:
        argv += ['--node', node.executable] + list(node_args[1:])
    return argv


def flag_value(text: Any) -> Optional[bool]:
    """Return the flag that ``text`` names (:data:`FLAG_WORDS`, any case), None if none."""
    return FLAG_WORDS.get(str(text).strip().lower())


def compose_mode(value: Any) -> str:
    """
    Return the composition mode (a key of :data:`COMPOSE_MODES`) that ``value`` names.

    A mode's name (any case), or a flag: ``True``, ``'true'`` (``1``, ``yes``, ``on``) mean
    ``loop``, ``False``, ``'false'`` (``0``, ``no``, ``off``) ``none``. Raises
    :class:`SuiteError` otherwise.
    """
    if isinstance(value, bool):
        return 'loop' if value else 'none'
    text = str(value).strip().lower()
    if text in COMPOSE_MODES:
        return text
    word = flag_value(text)
    if word is None:
        raise SuiteError(f'compose: expected one of {", ".join(COMPOSE_MODES)} (or true, '
                         f'false), got {value!r}')
    return 'loop' if word else 'none'


def composed_roles(roles: Sequence[str], mode: Any = DEFAULT_COMPOSE) -> List[str]:
    """
    Return those of ``roles`` (one stack's) that run as one container, in the container's order.

    The roles of ``COMPOSE_MODES[mode]`` among them (``mode`` as :func:`compose_mode` reads
    it), in that tuple's order (the recorder first: it is up when the others publish), if two
    or more (a single one stays a process of its own); else none. The launch file and the
    supervisor both decide by it.
    """
    members = [role for role in COMPOSE_MODES[compose_mode(mode)] if role in roles]
    return members if len(members) > 1 else []


def group_roles(name: str) -> List[str]:
    """Return the roles of the process ``name`` (``'nv0/a+b'`` -> ``['a', 'b']``)."""
    return name.rsplit('/', 1)[-1].split(GROUP_SEPARATOR)


#: A backend's start gate (``nv_bridge.start_gate``): the node it waits for.
START_GATE_PARAMETER = 'start_gate_node'


def recording_parameters(node: NodeSpec, record: bool) -> Dict[str, Any]:
    """
    Return the parameters that recording sets on ``node``: a backend's start gate.

    With a recorder in the stack a backend runs no batch until the recorder records the
    stack's topics (the bag then holds every batch from ``batch_seq`` 0); without one, none.
    """
    if record and node.role in BACKENDS:
        return {START_GATE_PARAMETER: RECORDER.name}
    return {}


#: The order in which a stack stops, by role (:func:`stop_stage`): every node but the
#: recorders, then the recorders.
STOP_ORDER = ((SEQUENCER.role, SIM_BACKEND.role, PULSE_STREAMER.role, ESTIMATOR.role,
               LIVE.role),
              (RECORDER.role,))
#: What a stopping node logs once it has delivered its messages (``nv_bridge.node_runtime``'s
#: ``RELEASING``; the supervisor does not import rclpy).
RELEASING_MARK = 'releasing ROS resources'


def stop_stage(name: str) -> int:
    """
    Return the stage in which the node process ``name`` (``'nv0/estimator'``) stops.

    The recorders last (:data:`STOP_ORDER`): they record everything the others published
    until they stopped, their last messages included. A name of no role of the suite stops
    with the first stage; a container (``'nv0/sequencer+sim_backend+estimator'``) with the
    first stage of its roles.
    """
    stages = [stage for role in group_roles(name)
              for stage, roles in enumerate(STOP_ORDER) if role in roles]
    return min(stages, default=0)


def spec(role: str) -> NodeSpec:
    """Return the node of the suite (or the backend) whose role is ``role``."""
    for node in SUITE + (PULSE_STREAMER, LIVE):
        if node.role == role:
            return node
    raise SuiteError(f'unknown role {role!r}: expected one of '
                     f'{[n.role for n in SUITE + (PULSE_STREAMER, LIVE)]}')


def discovery_range(environ: Mapping[str, str], requested: str = '') -> str:
    """
    Return the ``ROS_AUTOMATIC_DISCOVERY_RANGE`` of the suite's nodes.

    ``requested`` (an option or launch argument, case-insensitive) wins; else the value the
    environment ``environ`` sets; else :data:`DEFAULT_DISCOVERY_RANGE` (``LOCALHOST``).
    """
    text = (requested or '').strip().upper()
    if not text:
        return environ.get(DISCOVERY_RANGE_VARIABLE) or DEFAULT_DISCOVERY_RANGE
    if text not in DISCOVERY_RANGES:
        raise SuiteError(f'discovery range: expected one of {list(DISCOVERY_RANGES)}, got '
                         f'{requested!r}')
    return text


def executable_path(node: NodeSpec) -> Path:
    """Return where ``ros2 run <package> <executable>`` finds the node (the ament index)."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(node.package)) / 'lib' / node.package / node.executable


def params_file_path(ref: str) -> Path:
    """Return the installed path of ``<package>/<path>``, e.g. the suite's parameter file."""
    from ament_index_python.packages import get_package_share_directory

    package, _, relative = ref.partition('/')
    if not package or not relative:
        raise SuiteError(f'expected a reference <package>/<path>, got {ref!r}')
    return Path(get_package_share_directory(package)) / relative


def namespace_path(namespace: str) -> str:
    """Return the absolute namespace: ``'nv'``, ``'/nv'`` and ``'/nv/'`` give ``'/nv'``."""
    tokens = namespace.strip('/').split('/')
    if not all(_NAMESPACE_TOKEN.fullmatch(token) for token in tokens):
        raise SuiteError(f'expected a ROS namespace such as nv or /lab/nv0, got {namespace!r}')
    return '/' + '/'.join(tokens)


def namespace_key(namespace: str) -> str:
    """Return the namespace without its leading slash (``'/nv0'`` -> ``'nv0'``)."""
    return namespace_path(namespace)[1:]


def command_key(namespace: str, role: str) -> str:
    """Return the name of a node's process, e.g. ``'nv0/estimator'``."""
    return f'{namespace_key(namespace)}/{spec(role).role}'


def sensor_namespaces(count: int) -> List[str]:
    """Return the namespaces of ``count`` sensors: ``nv0`` ... ``nv<count-1>``."""
    if count < 1:
        raise SuiteError(f'expected at least one sensor, got {count}')
    return [f'{DEFAULT_NAMESPACE}{i}' for i in range(count)]


def bag_directory(record_dir: Path, namespace: str) -> Path:
    """Return the bag of one namespace in a recording directory: ``record_dir/<ns>``."""
    return Path(record_dir) / namespace_key(namespace).replace('/', '_')


def default_record_dir(now: Optional[datetime.datetime] = None) -> Path:
    """Return ``recordings/<UTC time>``, e.g. ``recordings/20260101T120000Z``."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    return Path('recordings') / now.strftime('%Y%m%dT%H%M%SZ')


def format_parameter(value: Any) -> str:
    """Return ``value`` as the text of ``-p name:=<text>`` (YAML, as rcl parses it)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter(v) for v in value) + ']'
    if value == '':
        return "''"                              # rcl refuses ``name:=`` (YAML: empty string)
    return str(value)


def node_argv(node: NodeSpec, namespace: str, extra_params_files: Sequence[Path] = (),
              overrides: Mapping[str, Any] = None) -> List[str]:
    """
    Return the command line that starts ``node`` under ``namespace``.

    ``[<executable>, '--ros-args', '-r', '__node:=<name>', '-r', '__ns:=/<ns>',
    '--params-file', <each of node.params_files>, '--params-file', <each extra file>,
    '-p', '<name>:=<value>', ...]``: what ``ros2 launch`` runs for the launch file's node
    (launch_ros passes a dictionary of parameters as a file; ``-p`` is the same to rcl).
    Later files win over earlier ones and ``-p`` over every file.
    """
    argv = [str(executable_path(node)), '--ros-args', '-r', f'__node:={node.name}',
            '-r', f'__ns:={namespace_path(namespace)}']
    for ref in node.params_files:
        argv += ['--params-file', str(params_file_path(ref))]
    for path in extra_params_files:
        argv += ['--params-file', str(path)]
    for name, value in (overrides or {}).items():
        argv += ['-p', f'{name}:={format_parameter(value)}']
    return argv


#: How long the bring-up of a managed node waits for its lifecycle services [s].
BRING_UP_TIMEOUT_S = 30.0


def bring_up_argv(name: str) -> Optional[List[str]]:
    """
    Return the command that configures and activates the node of process ``name``.

    ``name`` is a :func:`command_key` (``'nv/pulse_streamer'``) or a container's name; None
    unless its role (one of its roles) is a managed node's. The command is ``python -m
    nv_bridge.lifecycle up /<ns>/<node name>`` (what the launch file's lifecycle events do):
    the supervisor runs it after each start of the node (its exit code 0 once the node is
    active).
    """
    namespace, _, _ = name.rpartition('/')
    node = next((n for role in group_roles(name) for n in SUITE + (PULSE_STREAMER, LIVE)
                 if n.role == role and n.managed), None)
    if node is None:
        return None
    return [sys.executable, '-m', 'nv_bridge.lifecycle', 'up',
            f'{namespace_path(namespace)}/{node.name}', '--timeout', f'{BRING_UP_TIMEOUT_S:g}']


def respawn_argv(argv: Sequence[str], restart: int) -> List[str]:
    """
    Return the command line of a node's restart number ``restart`` (1, 2, ...).

    The recorder refuses an output directory that exists and is not empty, and the bag of the
    run before the crash must stay as it was: ``-p output:=<dir>`` becomes
    ``-p output:=<dir>.<restart>``. Any other command line is returned unchanged.
    """
    argv = list(argv)
    prefix = f'{OUTPUT_PARAMETER}:='
    for i in range(1, len(argv)):
        if argv[i - 1] == '-p' and argv[i].startswith(prefix) and len(argv[i]) > len(prefix):
            argv[i] = f'{argv[i]}.{restart}'
    return argv
