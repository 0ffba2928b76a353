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
The demo's live status: one line with lab time, estimate +- sigma, truth, eta_T, program.

:class:`StatusNode` subscribes, in one sensor namespace, ``estimate``
(``nv_msgs_py/TemperatureEstimate``), ``sim/true_temperature`` (``sensor_msgs/Temperature``,
degrees Celsius, stamped with lab time), ``fisher`` (``nv_msgs_py/FisherDiagnostics``) and
``program`` (latched); it keeps every message it received as plain rows (the demo computes its
measured figures from them) and renders :meth:`StatusNode.line`::

    lab   42.1 s | T 305.2137 +- 0.0041 K | truth 305.2122 K | eta_T 6.21 mK/sqrt(Hz) | target/3

:class:`StatusPrinter` writes the line in place (carriage return) on a terminal and as a new
line every ``period_s`` otherwise (a log file, CI). ``python -m nv_bringup.status
[--namespace nv]`` runs the node alone next to a running suite.
"""

import argparse
import sys
import time
from typing import Any, Dict, List, Optional, TextIO

from nv_bridge.qos import PROGRAM_SUBSCRIPTION_QOS, reliable
from nv_core.parameters import ZERO_CELSIUS_K
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, PulseProgram, TemperatureEstimate
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import Temperature

#: Queue of the data subscriptions (deep: the demo's measurement wants every estimate).
QUEUE = 1000


def _lab_s(stamp: Any) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class StatusNode(Node):
    """Collects the estimates, truths, Fisher diagnostics and programs of one namespace."""

    def __init__(self, namespace: str = 'nv', *, name: str = 'nv_status') -> None:
        super().__init__(name, namespace=namespace)
        self.estimates: List[Dict[str, Any]] = []
        self.truths: List[Dict[str, float]] = []
        self.fisher: List[Dict[str, Any]] = []
        self.programs: List[Dict[str, Any]] = []
        self.program_msgs: Dict[str, Any] = {}
        # Programs as the backend played them (a hardware backend rounds tau, may raise
        # t_dose): the estimates carry their hash, the counts carry them and their id.
        self._played_ids: Dict[str, str] = {}
        qos = reliable(QUEUE)
        self.create_subscription(PhotonCounts, 'counts', self._on_counts, qos)
        self.create_subscription(TemperatureEstimate, 'estimate', self._on_estimate, qos)
        self.create_subscription(Temperature, 'sim/true_temperature', self._on_truth, qos)
        self.create_subscription(FisherDiagnostics, 'fisher', self._on_fisher, qos)
        self.create_subscription(PulseProgram, 'program', self._on_program,
                                 PROGRAM_SUBSCRIPTION_QOS)

    def _on_estimate(self, msg: TemperatureEstimate) -> None:
        self.estimates.append({
            'lab_s': _lab_s(msg.header.stamp), 'mean_k': msg.mean_k, 'std_k': msg.std_k,
            'low_k': msg.credible_low_k, 'high_k': msg.credible_high_k, 'modes': msg.modes,
            'shots_used': msg.shots_used, 'lab_time_used_s': msg.lab_time_used_s,
            'content_hash': msg.content_hash, 'wall_s': time.monotonic()})

    def _on_truth(self, msg: Temperature) -> None:
        self.truths.append({'lab_s': _lab_s(msg.header.stamp),
                            'temperature_k': msg.temperature + ZERO_CELSIUS_K})

    def _on_fisher(self, msg: FisherDiagnostics) -> None:
        self.fisher.append({
            'lab_s': _lab_s(msg.header.stamp), 'content_hash': msg.content_hash,
            'eta_t_k_sqrt_hz': msg.eta_t_k_sqrt_hz, 'efficiency': msg.efficiency,
            'gain_over_ramsey': msg.gain_over_ramsey,
            'info_per_second_k2_s': msg.info_per_second_k2_s})

    def _on_program(self, msg: PulseProgram) -> None:
        self.programs.append({'program_id': msg.program_id, 'protocol': msg.protocol,
                              'depth': msg.depth, 'content_hash': msg.content_hash,
                              'wall_s': time.monotonic()})
        self.program_msgs[msg.content_hash] = msg

    def _on_counts(self, msg: PhotonCounts) -> None:
        played = msg.program
        if played.content_hash not in self._played_ids:
            self._played_ids[played.content_hash] = played.program_id
            self.program_msgs.setdefault(played.content_hash, played)

    def program_id(self, content_hash: str) -> str:
        """
        Return the ``program_id`` of the program with ``content_hash`` ('' if unseen).

        The sequencer's programs first; then the programs as played (from the counts), for a
        backend that changed what it was sent (the hash of the played program is what the
        estimates carry).
        """
        for row in reversed(self.programs):
            if row['content_hash'] == content_hash:
                return row['program_id']
        return self._played_ids.get(content_hash, '')

    def lab_time_s(self) -> Optional[float]:
        """Return the lab time of the latest estimate or truth (None before any)."""
        times = [rows[-1]['lab_s'] for rows in (self.estimates, self.truths) if rows]
        return max(times) if times else None

    def line(self) -> str:
        """Render the status text; dashes for what has not arrived yet."""
        lab = self.lab_time_s()
        parts = ['lab      - s' if lab is None else f'lab {lab:8.1f} s']
        if self.estimates:
            est = self.estimates[-1]
            parts.append(f'T {est["mean_k"]:.4f} +- {est["std_k"]:.4f} K')
        else:
            parts.append('T - (waiting for the estimator)')
        parts.append(f'truth {self.truths[-1]["temperature_k"]:.4f} K' if self.truths
                     else 'truth -')
        if self.fisher:
            parts.append(f'eta_T {1e3 * self.fisher[-1]["eta_t_k_sqrt_hz"]:.2f} mK/sqrt(Hz)')
        else:
            parts.append('eta_T -')
        if self.programs:
            row = self.programs[-1]
            parts.append(f'{row["program_id"]} ({row["protocol"]} d={row["depth"]})')
        else:
            parts.append('program -')
        return ' | '.join(parts)


class StatusPrinter:
    """Writes the status line: in place on a terminal, a line every ``period_s`` otherwise."""

    def __init__(self, stream: TextIO = sys.stdout, *, period_s: float = 5.0,
                 tty: Optional[bool] = None) -> None:
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.period_s = period_s if not self.tty else 0.25
        self._last = -float('inf')
        self._shown = False

    def show(self, line: str, *, force: bool = False) -> None:
        """Show ``line`` if its period has passed (or ``force``)."""
        now = time.monotonic()
        if not force and now - self._last < self.period_s:
            return
        self._last = now
        if self.tty:
            self.stream.write('\r\x1b[2K' + line)
            self._shown = True
        else:
            self.stream.write('[status] ' + line + '\n')
        self.stream.flush()

    def clear(self) -> None:
        """Take the in-place line away (before another line is printed)."""
        if self.tty and self._shown:
            self.stream.write('\r\x1b[2K')
            self.stream.flush()
            self._shown = False


def main(argv: Optional[List[str]] = None) -> int:
    """Run the status line alone (``python -m nv_bringup.status``) until Ctrl-C."""
    parser = argparse.ArgumentParser(prog='python -m nv_bringup.status',
                                     description='Live status line of one NV sensor.')
    parser.add_argument('--namespace', default='nv')
    parser.add_argument('--period', type=float, default=5.0,
                        help='seconds between lines when not on a terminal')
    args = parser.parse_args(argv)
    rclpy.init()
    node = StatusNode(args.namespace)
    printer = StatusPrinter(period_s=args.period)
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            printer.show(node.line())
    except KeyboardInterrupt:
        pass
    finally:
        printer.clear()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
