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
The estimator node: photon counts in, temperature estimates and Fisher diagnostics out.

In this version it receives count batches and checks the program embedded in each; the Bayesian
filter comes with the estimator issue.

Topics (relative to the node's namespace, default ``/nv``):

- subscribes ``counts`` (``nv_msgs_py/msg/PhotonCounts``)
- publishes ``estimate`` (``nv_msgs_py/msg/TemperatureEstimate``) (declared; filled later)
- publishes ``temperature`` (``sensor_msgs/msg/Temperature``, degrees Celsius) (declared)
- publishes ``fisher`` (``nv_msgs_py/msg/FisherDiagnostics``) (declared; filled later)
- publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``), once per batch
"""

import sys
import time
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.conversions import photon_counts_from_msg
from nv_bridge.node_runtime import declare_parameters, health, InvalidParameterError, \
    ParameterSpec, run_node
from nv_bridge.qos import COUNTS_QOS, DEFAULT_QOS, RESULTS_QOS
from nv_core.errors import NVCoreError
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, TemperatureEstimate
from rclpy.node import Node
from sensor_msgs.msg import Temperature

#: Name of the executable (console script).
PROGRAM = 'estimator'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry estimator node: <ns>/counts in, <ns>/estimate out.'
#: Seconds between two health reports on /diagnostics while batches arrive.
HEALTH_PERIOD_S = 1.0

#: Parameters of the node.
PARAMETERS = {
    'prior_low_k': ParameterSpec(295.0, 'Lower end of the uniform temperature prior [K].',
                                 (200.0, 400.0)),
    'prior_high_k': ParameterSpec(315.0, 'Upper end of the uniform temperature prior [K].',
                                  (200.0, 400.0)),
    'credible_level': ParameterSpec(0.95, 'Probability mass of the reported credible interval.',
                                    (0.5, 0.9999)),
}


def check_parameters(values: Dict[str, Any]) -> None:
    """Check the parameter values together (start-up and set-parameters alike)."""
    if not values['prior_low_k'] < values['prior_high_k']:
        raise InvalidParameterError(
            'prior_low_k', f'the prior needs prior_low_k < prior_high_k, got '
            f'[{values["prior_low_k"]}, {values["prior_high_k"]}] K')


class EstimatorNode(Node):
    """Receives count batches (the temperature filter comes in a later version)."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_estimator', namespace='nv', **node_options)
        declare_parameters(self, PARAMETERS, check=check_parameters)
        self._estimate_pub = self.create_publisher(TemperatureEstimate, 'estimate', RESULTS_QOS)
        self._temperature_pub = self.create_publisher(Temperature, 'temperature', DEFAULT_QOS)
        self._fisher_pub = self.create_publisher(FisherDiagnostics, 'fisher', RESULTS_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._counts_sub = self.create_subscription(PhotonCounts, 'counts', self._on_counts,
                                                    COUNTS_QOS)
        self._batches = 0
        self._ignored = 0
        self._last_health = -HEALTH_PERIOD_S
        self._shots = 0
        self.get_logger().info(
            f'estimator started: listening on {self._counts_sub.topic_name}, prior '
            f'[{self.get_parameter("prior_low_k").value}, '
            f'{self.get_parameter("prior_high_k").value}] K')

    def _on_counts(self, msg: PhotonCounts) -> None:
        # Only the suite's own errors mean a bad batch; anything else is a bug and propagates.
        try:
            batch = photon_counts_from_msg(msg)
        except NVCoreError as error:
            self._ignored += 1
            self.get_logger().warning(f'ignored batch {msg.batch_seq}: {error}')
            self._publish_diagnostics(DiagnosticStatus.WARN, f'batch {msg.batch_seq} ignored: '
                                                             f'{error}')
            return
        self._batches += 1
        self._shots += int(batch.histogram.sum())
        # Batches arrive at up to ~1000/s: log and report health at most once a second.
        self.get_logger().info(f'batch {batch.batch_seq}: {msg.shots} shots '
                               f'({self._batches} batches so far)', throttle_duration_sec=1.0)
        now = time.monotonic()
        if now - self._last_health >= HEALTH_PERIOD_S:
            self._last_health = now
            self._publish_diagnostics(DiagnosticStatus.OK, f'{self._batches} batches, '
                                      f'{self._shots} shots received, {self._ignored} ignored')

    def _publish_diagnostics(self, level: bytes, message: str) -> None:
        self._diagnostics_pub.publish(health(self, level, message, 'nv_estimator'))


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_estimator estimator``."""
    return run_node(EstimatorNode, program=PROGRAM, description=DESCRIPTION,
                    parameters=PARAMETERS, args=args)


if __name__ == '__main__':
    sys.exit(main())
