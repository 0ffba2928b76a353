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

import sys
from typing import List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_core.errors import ProgramError
from nv_core.programs import ramsey
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_sequencer.conversions import program_to_msg
from nv_sequencer.node_runtime import declare_parameters, health, run_node
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

#: Name of the executable (console script).
PROGRAM = 'sequencer'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry sequencer node: publishes pulse programs on <ns>/program.'

#: Parameters: name -> (default, description, (low, high)).
PARAMETERS = {
    'period_s': (1.0, 'Seconds between two published programs.', (0.01, 3600.0)),
    'tau_s': (1.0e-6, 'Free-evolution time of the Ramsey program [s].', (1.0e-9, 1.0e-3)),
    'phase_rad': (0.0, 'Readout phase of the Ramsey program [rad].', (-10.0, 10.0)),
    'operating_temperature_k': (305.0, 'Operating temperature of the program [K].',
                                (200.0, 400.0)),
    'shots': (1000, 'Shots per program.', (1, 10_000_000)),
}


class SequencerNode(Node):
    """Publishes the pulse program the sensor should run."""

    def __init__(self) -> None:
        super().__init__('nv_sequencer', namespace='nv')
        declare_parameters(self, PARAMETERS)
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
        self._diagnostics_pub.publish(health(self, level, message, 'nv_sequencer'))


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_sequencer sequencer``."""
    return run_node(SequencerNode, program=PROGRAM, description=DESCRIPTION,
                    parameters=PARAMETERS, args=args)


if __name__ == '__main__':
    sys.exit(main())
