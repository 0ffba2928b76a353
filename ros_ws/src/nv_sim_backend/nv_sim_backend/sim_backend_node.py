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
The simulated backend node: pulse program in, photon counts out.

In this version it checks every received program (shape, then nv_core's validation) and answers
on ``program_status``; the simulation of the counts comes with the backend issue.

Topics (relative to the node's namespace, default ``/nv``):

- subscribes ``program`` (``nv_msgs_py/msg/PulseProgram``)
- publishes ``program_status`` (``nv_msgs_py/msg/ProgramStatus``), one per received program
- publishes ``counts`` (``nv_msgs_py/msg/PhotonCounts``) (declared; filled by the backend issue)
- publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``)
"""

import sys
from typing import Any, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.conversions import judge_program, program_status_to_msg
from nv_bridge.node_runtime import declare_parameters, health, ParameterSpec, run_node
from nv_bridge.qos import COUNTS_QOS, DEFAULT_QOS, PROGRAM_QOS, STATUS_QOS
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rclpy.node import Node

#: Name of the executable (console script).
PROGRAM = 'sim_backend'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry simulated backend node: <ns>/program in, <ns>/counts out.'

#: Parameters of the node.
PARAMETERS = {
    'true_temperature_k': ParameterSpec(305.0, 'Simulated true temperature of the sensor [K].',
                                        (200.0, 400.0)),
    'seed': ParameterSpec(0, 'Seed of the random generator of the simulated counts.',
                          (0, 2 ** 31 - 1), read_only=True),
}


class SimBackendNode(Node):
    """Receives pulse programs and judges them (counts are simulated in a later version)."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_sim_backend', namespace='nv', **node_options)
        declare_parameters(self, PARAMETERS)
        self._status_pub = self.create_publisher(ProgramStatus, 'program_status', STATUS_QOS)
        self._counts_pub = self.create_publisher(PhotonCounts, 'counts', COUNTS_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        # Transient-local: a backend started after the sequencer receives the latched program.
        self._program_sub = self.create_subscription(PulseProgramMsg, 'program',
                                                     self._on_program, PROGRAM_QOS)
        self._accepted = 0
        self._rejected = 0
        self.get_logger().info(
            f'sim_backend started: listening on {self._program_sub.topic_name}, true '
            f'temperature {self.get_parameter("true_temperature_k").value} K')

    def _on_program(self, msg: PulseProgramMsg) -> None:
        # Only the suite's own errors are a rejection; anything else is a bug and propagates.
        verdict = judge_program(msg)
        status = program_status_to_msg(msg, verdict)
        status.header.stamp = self.get_clock().now().to_msg()
        if verdict.accepted:
            self._accepted += 1
            self.get_logger().info(f'accepted program {msg.program_id!r}')
        else:
            self._rejected += 1
            self.get_logger().warning(f'rejected program {msg.program_id!r}: {verdict.error}')
        self._status_pub.publish(status)
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        self._diagnostics_pub.publish(health(
            self, DiagnosticStatus.OK,
            f'{self._accepted} programs accepted, {self._rejected} rejected', 'nv_sim_backend'))


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_sim_backend sim_backend``."""
    return run_node(SimBackendNode, program=PROGRAM, description=DESCRIPTION,
                    parameters=PARAMETERS, args=args)


if __name__ == '__main__':
    sys.exit(main())
