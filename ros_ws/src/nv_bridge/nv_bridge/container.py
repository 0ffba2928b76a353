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
A component container: several of the suite's nodes in one process, ROS 2's composition.

``ros2 run nv_bridge nv-container --node nv-sequencer --ros-args ... --node nv-sim-backend
--ros-args ...`` runs each ``--node`` with the arguments that follow it, exactly those its own
executable would take (``-r __node:=``, ``-r __ns:=``, ``--params-file``, ``-p``), as a node of
one rclpy context (one DDS participant) in one executor, rclpy's events executor
(:func:`nv_bridge.node_runtime.run_nodes`: the same signals, stop and flush as a node of its
own process; SIGINT stops every node, then each one's publishers are flushed).

Why: between the nodes of one participant Fast DDS delivers in the process (no shared-memory
push, no wake-up of another process), and one executor wakes for all of them. The suite's
sequencer, backend and estimator of one sensor in one container cost ~25 % less CPU per batch
than in three processes (bench (s)). What composition gives up: a node that crashes takes the
others of its process with it (the supervisor restarts the container: all of them).

The nodes are found by the name of their executable in the entry point group
:data:`GROUP` (``nv_bridge.components``), where each node package lists its
:class:`nv_bridge.node_runtime.Component` (as ``rclcpp_components`` lists C++ nodes in the
ament index); the container imports no node package by name. ``nv-container --list`` prints
them. A bad command line (no ``--node``, an unknown name, arguments before the first
``--node``) is one line on stderr and exit code 2, as is an invalid parameter of any node.
"""

import argparse
from importlib import metadata
import sys
from typing import Dict, List, Optional, Tuple

from nv_bridge.node_runtime import Component, EXIT_INVALID_PARAMETER, parse_help, run_nodes
from rclpy.utilities import remove_ros_args

#: The entry point group of the suite's node components (name: the node's executable).
GROUP = 'nv_bridge.components'
#: The executable's name.
PROGRAM = 'nv-container'
#: The option that starts the arguments of one node.
NODE_OPTION = '--node'


class UsageError(ValueError):
    """A container command line that does not name its nodes properly."""


def available() -> Dict[str, metadata.EntryPoint]:
    """Return the installed components by name (entry points of :data:`GROUP`)."""
    return {point.name: point for point in metadata.entry_points(group=GROUP)}


def split_nodes(argv: List[str]) -> List[Tuple[str, List[str]]]:
    """
    Split ``[--node NAME ARGS...]...`` into ``[(NAME, ARGS)]``.

    Raises :class:`UsageError` for no ``--node``, one without a name, or anything before the
    first.
    """
    if not argv:
        raise UsageError(f'expected {NODE_OPTION} NAME [--ros-args ...] at least once')
    if argv[0] != NODE_OPTION:
        raise UsageError(f'expected {NODE_OPTION} NAME first, got {argv[0]!r}')
    nodes: List[Tuple[str, List[str]]] = []
    for word in argv:
        if word == NODE_OPTION:
            nodes.append(('', []))
        elif not nodes[-1][0]:
            nodes[-1] = (word, [])
        else:
            nodes[-1][1].append(word)
    unnamed = [i for i, (name, _) in enumerate(nodes) if not name or name.startswith('-')]
    if unnamed:
        raise UsageError(f'{NODE_OPTION} without a node name (the {unnamed[0] + 1}. one)')
    return nodes


def load(names: List[str]) -> List[Component]:
    """Return the components of ``names``; :class:`UsageError` names one not installed."""
    points = available()
    missing = [name for name in names if name not in points]
    if missing:
        raise UsageError(f'no component {missing[0]!r}: installed are {sorted(points)}')
    components = [points[name].load() for name in names]
    for name, component in zip(names, components):
        if not isinstance(component, Component):
            raise UsageError(f'{name!r} is not a component ({type(component).__name__})')
    return components


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_bridge nv-container``; return the exit code."""
    argv = sys.argv if args is None else args
    if len(argv) > 1 and argv[1] in ('-h', '--help', '--list'):
        if argv[1] == '--list':
            print('\n'.join(sorted(available())))
            return 0
        argparse.ArgumentParser(prog=PROGRAM, description=__doc__.split('\n\n')[1],
                                usage=f'{PROGRAM} {NODE_OPTION} NAME [--ros-args ...] '
                                f'[{NODE_OPTION} NAME [--ros-args ...]] ...').print_help()
        return 0
    try:
        nodes = split_nodes(argv[1:])
        components = load([name for name, _ in nodes])
    except UsageError as error:
        print(f'{PROGRAM}: error: {error}', file=sys.stderr)
        return EXIT_INVALID_PARAMETER
    for (name, node_args), component in zip(nodes, components):
        parse_help(name, component.description, component.parameters,
                   remove_ros_args([name] + node_args)[1:])
    fatal: Tuple[type, ...] = tuple({error for c in components for error in c.fatal_errors})
    return run_nodes([(c.factory, {'cli_args': node_args})
                      for (_, node_args), c in zip(nodes, components)],
                     program=PROGRAM, init_args=argv[:1],
                     on_stop=[c.on_stop for c in components], fatal_errors=fatal,
                     fast_discovery=any(c.fast_discovery for c in components))


if __name__ == '__main__':
    sys.exit(main())
