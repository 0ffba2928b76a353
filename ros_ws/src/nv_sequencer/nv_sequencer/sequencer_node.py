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
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.conversions import program_to_msg
from nv_bridge.node_runtime import declare_parameters, health, ParameterSpec, run_node
from nv_bridge.qos import DEFAULT_QOS, PROGRAM_QOS
from nv_core.errors import NVCoreError
from nv_core.programs import PulseProgram, ramsey
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rclpy.node import Node

#: Name of the executable (console script).
PROGRAM = 'sequencer'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry sequencer node: publishes pulse programs on <ns>/program.'

#: Parameters of the node.
PARAMETERS = {
    'period_s': ParameterSpec(1.0, 'Seconds between two published programs.', (0.01, 3600.0),
                              read_only=True),
    'tau_s': ParameterSpec(1.0e-6, 'Free-evolution time of the Ramsey program [s].',
                           (1.0e-9, 1.0e-3)),
    'phase_rad': ParameterSpec(0.0, 'Readout phase of the Ramsey program [rad].',
                               (-10.0, 10.0)),
    'operating_temperature_k': ParameterSpec(305.0, 'Operating temperature of the program [K].',
                                             (200.0, 400.0)),
    'shots': ParameterSpec(1000, 'Shots per program.', (1, 10_000_000)),
}


def build_program(values: Dict[str, Any]) -> PulseProgram:
    """
    Return the Ramsey program of the parameter values ``values``.

    Also the node's parameter check (start-up and set-parameters alike): a combination of
    values that makes no valid program raises :class:`nv_core.errors.ProgramError` naming the
    field, and is refused.
    """
    return ramsey(values['tau_s'], values['phase_rad'],
                  operating_temperature_k=values['operating_temperature_k'],
                  shots=values['shots'])


class SequencerNode(Node):
    """Publishes the pulse program the sensor should run."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_sequencer', namespace='nv', **node_options)
        declare_parameters(self, PARAMETERS, check=build_program)
        # Latched (transient-local, depth 1): a backend started later gets the current program.
        self._program_pub = self.create_publisher(PulseProgramMsg, 'program', PROGRAM_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._published = 0
        self._timer = self.create_timer(self.get_parameter('period_s').value, self._on_timer)
        self.get_logger().info(
            f'sequencer started: publishing on {self._program_pub.topic_name} now and every '
            f'{self.get_parameter("period_s").value} s')
        self._on_timer()

    def _build_program(self) -> PulseProgramMsg:
        program = build_program({name: self.get_parameter(name).value for name in PARAMETERS})
        msg = program_to_msg(program, program_id=f'ramsey/{self._published}')
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.get_namespace().strip('/')
        return msg

    def _on_timer(self) -> None:
        try:
            msg = self._build_program()
        except NVCoreError as error:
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
