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
ROS plumbing shared by the suite's nodes: parameters, ``--help``, health, the main loop.

The message conversions live beside it in :mod:`nv_sequencer.conversions`; both are used by
every node of the suite (and would be by a hardware driver speaking the same topics).

A node declares its parameters from a table ``name -> (default, description, (low, high))``
with :func:`declare_parameters` (one ``ParameterDescriptor`` each, with the range), and its
executable's ``main`` is one call to :func:`run_node`, which implements the Jazzy idiom:
SIGINT and SIGTERM both raise ``KeyboardInterrupt`` in the main thread (rclpy's own handlers
shut the context down from another thread, which races with the executor), the executor waits
at most :data:`SPIN_PERIOD_S` so that the exception is acted upon promptly, and the node is
destroyed and rclpy shut down whatever happened. An out-of-range parameter exits with code 2.
"""

import argparse
import signal
import sys
from typing import Any, Callable, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

#: Longest wait of the executor [s]: how soon a SIGINT or SIGTERM is acted upon.
SPIN_PERIOD_S = 0.1

#: A node's parameters: name -> (default, description, (low, high)).
ParameterTable = Dict[str, Tuple[Any, str, Tuple[float, float]]]


def parameter_descriptor(default: Any, description: str,
                         bounds: Tuple[float, float]) -> ParameterDescriptor:
    """Return a descriptor with the description and the integer or floating-point range."""
    low, high = bounds
    descriptor = ParameterDescriptor(description=description)
    if isinstance(default, int) and not isinstance(default, bool):
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                 step=1)]
    else:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return descriptor


def declare_parameters(node: Node, table: ParameterTable) -> None:
    """Declare every parameter of ``table`` once, with its descriptor."""
    for name, (default, description, bounds) in table.items():
        node.declare_parameter(name, default, parameter_descriptor(default, description,
                                                                   bounds))


def health(node: Node, level: bytes, message: str, hardware_id: str) -> DiagnosticArray:
    """Return a one-status ``DiagnosticArray`` describing ``node`` (for ``/diagnostics``)."""
    array = DiagnosticArray()
    array.header.stamp = node.get_clock().now().to_msg()
    array.status = [DiagnosticStatus(level=level, name=node.get_fully_qualified_name(),
                                     message=message, hardware_id=hardware_id)]
    return array


def parse_help(program: str, description: str, table: ParameterTable,
               argv: List[str]) -> argparse.Namespace:
    """Parse the non-ROS arguments: ``--help`` lists the parameters with their defaults."""
    parser = argparse.ArgumentParser(
        prog=program, description=description,
        epilog='Parameters (set with --ros-args -p name:=value): ' + '; '.join(
            f'{name} (default {default}): {text}'
            for name, (default, text, _) in table.items()))
    return parser.parse_args(argv)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f'signal {signum}')


def run_node(node_factory: Callable[[], Node], *, program: str, description: str,
             parameters: ParameterTable, args: Optional[List[str]] = None) -> int:
    """Run one node until SIGINT or SIGTERM; return the process exit code."""
    argv = sys.argv if args is None else args
    parse_help(program, description, parameters, remove_ros_args(argv)[1:])
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    exit_code = 0
    try:
        node = node_factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except InvalidParameterValueException as error:
        rclpy.logging.get_logger(program).fatal(f'invalid parameter: {error}')
        exit_code = 2
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.get_logger().info('shutting down')
            node.destroy_node()
        rclpy.try_shutdown()
    return exit_code
