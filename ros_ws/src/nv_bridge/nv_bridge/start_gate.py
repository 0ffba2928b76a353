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
A backend's start gate: no batch before the recorder of its namespace records the stack.

DDS delivers a volatile message only to the subscribers matched when it is published, and the
recorder subscribes to a topic once discovery shows its publisher: a stack whose processes
start together (``ros2 launch``, ``nv-suite``) would begin localising before the recorder
records, and the bag would start at ``batch_seq`` 500 instead of 0. With
``start_gate_node`` set (``nv_recorder``: what ``nv-suite``, ``nv-demo`` and the launch file
set when they record) a backend accepts programs as usual but runs no batch until that node of
its namespace subscribes to every topic of ``start_gate_topics`` (relative to the namespace;
by default the topics of the sequencer, the backend and the estimator), as the ROS graph
shows; for the backend's own topics its publisher must also be matched with every subscriber
the graph shows (DDS matching can follow the graph by a moment). The transient-local
publishers of the data topics (:mod:`nv_bridge.qos`) cover what is published between the two.
After ``start_gate_timeout_s`` without that, the backend runs anyway and says which topics the
node did not subscribe to (the recording then misses the start); 0 waits forever. The graph is
looked at every :data:`CHECK_PERIOD_S` while the gate is shut, never once it is open (a
recorder that restarts later does not stop the sensor). Without ``start_gate_node`` the gate
is open from the start.
"""

import time
from typing import Any, Dict, List, Mapping, Optional

from nv_bridge.node_runtime import ParameterSpec
from rclpy.node import Node

#: The parameter naming the node the gate waits for ('' : no gate).
NODE_PARAMETER = 'start_gate_node'
#: How often the graph is looked at while the gate is shut [s].
CHECK_PERIOD_S = 0.05
#: The topics the gate waits for by default, relative to the namespace: the sequencer's
#: program, the backend's verdicts and counts, the estimator's results.
DEFAULT_TOPICS = ('program', 'program_status', 'counts', 'estimate', 'fisher', 'temperature')


def gate_parameters(default_topics=DEFAULT_TOPICS) -> Dict[str, ParameterSpec]:
    """Return the gate's parameters of a backend node (``default_topics``: its default list)."""
    return {
        NODE_PARAMETER: ParameterSpec(
            '', 'Run no batch until this node of the namespace (nv_recorder) subscribes to '
            "every topic of start_gate_topics ('': no gate; set by nv-suite, nv-demo and the "
            'launch file when they record).', read_only=True),
        'start_gate_topics': ParameterSpec(
            list(default_topics), 'Topics (relative to the namespace) that the start gate '
            'waits for start_gate_node to subscribe to.', read_only=True),
        'start_gate_timeout_s': ParameterSpec(
            30.0, 'Longest hold of the start gate [s]; then the backend runs anyway, with a '
            'warning (0: wait forever).', (0.0, 86400.0), read_only=True),
    }


class StartGate:
    """
    The start gate of a backend ``node`` (parameter values ``values``).

    ``publishers`` maps the backend's own topics (relative names) to its publishers: those
    must also be matched with every subscriber of the graph. :meth:`is_open` is called by the
    batch loop; it looks at the graph at most every :data:`CHECK_PERIOD_S` and logs once when
    the gate opens (or gives up).
    """

    def __init__(self, node: Node, values: Mapping[str, Any],
                 publishers: Mapping[str, Any]) -> None:
        self._node = node
        self.subscriber = str(values[NODE_PARAMETER])
        self._topics = [str(t) for t in values['start_gate_topics']]
        self._timeout_s = float(values['start_gate_timeout_s'])
        self._publishers = {self._resolve(t): p for t, p in publishers.items()}
        self._namespace = node.get_namespace().rstrip('/') or '/'
        self._since = time.monotonic()
        self._checked = float('-inf')
        self.open = not self.subscriber
        self.missing: List[str] = []
        self.waited_s: Optional[float] = None

    def _resolve(self, topic: str) -> str:
        return self._node.resolve_topic_name(topic)

    def describe(self) -> str:
        """Return one line for the log and /diagnostics."""
        if not self.subscriber:
            return 'start gate off'
        if self.open:
            return (f'start gate open after {self.waited_s:.2f} s'
                    + (f' (timed out: {self.subscriber} not subscribed to '
                       f'{", ".join(self.missing)})' if self.missing else ''))
        waited = time.monotonic() - self._since
        return (f'held by the start gate for {waited:.1f} s: waiting for {self.subscriber} to '
                f'subscribe to {", ".join(self.missing) or "..."}')

    def find_missing(self) -> List[str]:
        """Return the topics of the list that the gate node does not record yet."""
        missing = []
        for topic in self._topics:
            name = self._resolve(topic)
            subscribers = self._node.get_subscriptions_info_by_topic(name)
            if not any(s.node_name == self.subscriber
                       and (s.node_namespace.rstrip('/') or '/') == self._namespace
                       for s in subscribers):
                missing.append(topic)
            elif (name in self._publishers
                  and self._publishers[name].get_subscription_count() < len(subscribers)):
                missing.append(topic)
        return missing

    def is_open(self) -> bool:
        """Return whether batches may run (looks at the graph while the gate is shut)."""
        if self.open:
            return True
        now = time.monotonic()
        if now - self._checked < CHECK_PERIOD_S:
            return False
        self._checked = now
        self.missing = self.find_missing()
        waited = now - self._since
        if not self.missing:
            self.open, self.waited_s = True, waited
            self._node.get_logger().info(
                f'start gate open: {self.subscriber} subscribes to {", ".join(self._topics)} '
                f'({waited:.2f} s)')
        elif self._timeout_s and waited >= self._timeout_s:
            self.open, self.waited_s = True, waited
            self._node.get_logger().warning(
                f'start gate: {self.subscriber} did not subscribe to '
                f'{", ".join(self.missing)} within {self._timeout_s:g} s; running without '
                f'(the recording misses the first batches)')
        return self.open
