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
The sequencer node: decides which pulse program the sensor runs next.

In this version it publishes a Ramsey program built from its parameters every ``period_s``
seconds; the closed loop on the estimates comes with the sequencer issue.

Topics (relative to the node's namespace, default ``/nv``):

- publishes ``program`` (``nv_msgs_py/msg/PulseProgram``)
- publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``), once per ``period_s``
"""

import argparse
import signal
import sys
from typing import List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_core.errors import ProgramError
from nv_core.programs import ramsey
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_sequencer.conversions import program_to_msg
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

#: Name of the executable (console script).
PROGRAM = 'sequencer'
#: Longest wait of the executor [s]: how soon a SIGINT or SIGTERM is acted upon.
SPIN_PERIOD_S = 0.1

#: Parameters: name -> (default, description, (low, high)).
PARAMETERS = {
    'period_s': (1.0, 'Seconds between two published programs.', (0.01, 3600.0)),
    'tau_s': (1.0e-6, 'Free-evolution time of the Ramsey program [s].', (1.0e-9, 1.0e-3)),
    'phase_rad': (0.0, 'Readout phase of the Ramsey program [rad].', (-10.0, 10.0)),
    'operating_temperature_k': (305.0, 'Operating temperature of the program [K].',
                                (200.0, 400.0)),
    'shots': (1000, 'Shots per program.', (1, 10_000_000)),
}


def _descriptor(name: str) -> ParameterDescriptor:
    default, description, (low, high) = PARAMETERS[name]
    descriptor = ParameterDescriptor(description=description)
    if isinstance(default, int):
        descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    else:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return descriptor


class SequencerNode(Node):
    """Publishes the pulse program the sensor should run."""

    def __init__(self) -> None:
        super().__init__('nv_sequencer', namespace='nv')
        for name, (default, _, _) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(name))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._program_pub = self.create_publisher(PulseProgramMsg, 'program', 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._published = 0
        self._timer = self.create_timer(self.get_parameter('period_s').value, self._on_timer)
        self.get_logger().info(
            f'sequencer started: publishing on {self._program_pub.topic_name} every '
            f'{self.get_parameter("period_s").value} s')

    def _on_set_parameters(self, parameters: List[Parameter]
                           ) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'period_s':
                return SetParametersResult(successful=False,
                                           reason='period_s is read at start-up only')
        return SetParametersResult(successful=True)

    def _build_program(self) -> PulseProgramMsg:
        program = ramsey(
            self.get_parameter('tau_s').value,
            self.get_parameter('phase_rad').value,
            operating_temperature_k=self.get_parameter('operating_temperature_k').value,
            shots=self.get_parameter('shots').value)
        msg = program_to_msg(program, program_id=f'ramsey/{self._published}')
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.get_namespace().strip('/')
        return msg

    def _on_timer(self) -> None:
        try:
            msg = self._build_program()
        except ProgramError as error:
            self.get_logger().error(f'cannot build the program: {error}')
            self._publish_diagnostics(DiagnosticStatus.ERROR, str(error))
            return
        self._program_pub.publish(msg)
        self._published += 1
        self.get_logger().info(f'published program {msg.program_id} ({msg.content_hash[:12]})')
        self._publish_diagnostics(DiagnosticStatus.OK, f'{self._published} programs published')

    def _publish_diagnostics(self, level: bytes, message: str) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                         message=message, hardware_id='nv_sequencer')]
        self._diagnostics_pub.publish(array)


def _parse_args(argv: List[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=PROGRAM,
        description='NV thermometry sequencer node: publishes pulse programs on <ns>/program.',
        epilog='Parameters (set with --ros-args -p name:=value): ' + '; '.join(
            f'{name} (default {default}): {text}'
            for name, (default, text, _) in PARAMETERS.items()))
    return parser.parse_args(argv)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f'signal {signum}')


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_sequencer sequencer``."""
    argv = sys.argv if args is None else args
    _parse_args(remove_ros_args(argv)[1:])
    # SIGINT and SIGTERM both raise KeyboardInterrupt in the main thread (rclpy's own handlers
    # shut the context down from another thread, which races with the executor), and the
    # executor waits at most SPIN_PERIOD_S so that the exception is raised promptly.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    exit_code = 0
    try:
        node = SequencerNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except InvalidParameterValueException as error:
        rclpy.logging.get_logger(PROGRAM).fatal(f'invalid parameter: {error}')
        exit_code = 2
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.get_logger().info('shutting down')
            node.destroy_node()
        rclpy.try_shutdown()
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
