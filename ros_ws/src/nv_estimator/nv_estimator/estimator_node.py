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

A thin node over the ROS-free :class:`nv_core.inference.TemperatureFilter` (posterior on an
adaptive grid, drift, jumps) and :func:`nv_core.inference.diagnostics.fisher_diagnostics`.
Every ``PhotonCounts`` batch is validated (:func:`nv_bridge.conversions.photon_counts_from_msg`:
the embedded program, the histogram against ``shots`` and ``total_photons``) and its
histogram enters the filter under the embedded program, at the batch's lab time.

Topics (relative to the node's namespace, default ``/nv``):

- subscribes ``counts`` (``nv_msgs_py/msg/PhotonCounts``, ``COUNTS_QOS``)
- publishes ``estimate`` (``nv_msgs_py/msg/TemperatureEstimate``, ``RESULTS_QOS``): the
  posterior summary (mean, std, mode, number of modes and probability of the main one,
  credible interval, shots and lab time used)
- publishes ``temperature`` (``sensor_msgs/msg/Temperature``): the posterior mean in degrees
  Celsius, ``variance`` = std^2 [K^2 = degC^2]
- publishes ``fisher`` (``nv_msgs_py/msg/FisherDiagnostics``, ``RESULTS_QOS``): the figures of
  the last batch's program at the posterior mean, with the Cramer-Rao variance, the posterior
  variance and the efficiency of the filter
- publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``), once per second: a
  summary line and key/values (batches, shots, gaps, lost batches, backend restarts,
  rejected batches by kind, efficiency, eta_T)

All three results are stamped with the lab time of the end of the last batch used (seconds
on the experiment clock as a ``builtin_interfaces/Time``, as the backend stamps
``sim/true_temperature``), so they line up with the truth whatever the wall-clock delay.

Rate limit. ``publish_period_s`` is a period of *lab* time: after a publication the next one
comes with the first batch whose lab end is at least that much later (0: every batch). Lab
time, not wall time, so that the published sequence depends on the data only (a replay, or a
backend running faster than real time, gives the same estimates at the same stamps). A
batch whose lab clock went backwards (a restarted backend) is always published. Measured as
real processes (``bench/bench_estimator_node.py``, 1000-shot batches, a loaded 2-core
machine): ~220-290 batches/s sustained without loss when every batch is published, ~600-800
with ``publish_period_s`` 0.01-0.1 (a publication, with the posterior summary and the Fisher
diagnostics, costs ~1 ms; the filter update ~0.3-0.6 ms). At 10^4 shots per batch the real
sensor makes ~40 batches/s, far below either.

The stream. Batches of one backend instance (``backend_instance_id``) carry consecutive
``batch_seq``: a jump forward is counted as a gap (and the batches missing as lost); a batch
whose ``batch_seq`` is not after the previous one of its instance is rejected (kind
``batch_seq``). A new ``backend_instance_id`` is a backend restart, not a gap: the gap
tracking starts again from that batch, and the posterior is kept (the sample is the same; the
new backend's lab clock starts again from 0 and the filter, seeing the clock go back, takes
the batch's own span as the time elapsed for the drift). A batch whose program is invalid,
whose histogram disagrees with its shot count or total photons, or whose lab times are not a
finite span, is rejected with the reason: each kind of rejection (the error's field, e.g.
``shots`` or ``tau_s``) is logged once and counted on ``/diagnostics``; the node goes on.

Parameters of the filter (``prior_low_k``, ``prior_high_k``, ``grid_points``,
``drift_k2_per_s``, ``credible_level``, ``jump_batches``): a change (a set-parameters request,
checked as at start) starts a new filter from the new prior; a restarted estimator starts
from its prior too. ``drift_k2_per_s``: 0 for a constant temperature; for a truth that may
ramp at r K/s, :func:`nv_core.inference.recommended_drift_k2_per_s` (r, the
``info_per_second_k2_s`` published on ``fisher``). ``publish_period_s`` takes effect at the
next batch.
"""

import math
import sys
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nv_bridge.conversions import photon_counts_from_msg
from nv_bridge.node_runtime import declare_parameters, health, InvalidParameterError, \
    parameter_values, ParameterSpec, run_node
from nv_bridge.qos import COUNTS_QOS, DEFAULT_QOS, RESULTS_QOS
from nv_core.errors import FieldError, NVCoreError
from nv_core.inference import TemperatureFilter
from nv_core.inference.diagnostics import fisher_diagnostics, fisher_record
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, TemperatureEstimate
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Temperature

#: Name of the executable (console script).
PROGRAM = 'estimator'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry estimator node: <ns>/counts in, <ns>/estimate out.'
#: Period of the ``/diagnostics`` messages [s] (wall clock).
DIAGNOSTICS_PERIOD_S = 1.0
#: 0 degrees Celsius in kelvin.
ZERO_CELSIUS_K = 273.15

#: Parameters of the node. A change of any but ``publish_period_s`` restarts the filter.
PARAMETERS = {
    'prior_low_k': ParameterSpec(295.0, 'Lower end of the uniform temperature prior [K].',
                                 (1.0, 1000.0)),
    'prior_high_k': ParameterSpec(315.0, 'Upper end of the uniform temperature prior [K].',
                                  (1.0, 1000.0)),
    'grid_points': ParameterSpec(1024, 'Points of the posterior grid (it follows the '
                                 'posterior, so this sets the relative resolution).',
                                 (64, 1_000_000)),
    'drift_k2_per_s': ParameterSpec(
        0.0, 'Random-walk diffusion constant D of the temperature between batches, Var = '
        '2 D dt of lab time [K^2/s] (0: constant temperature).', (0.0, 100.0)),
    'credible_level': ParameterSpec(0.95, 'Probability mass of the reported credible '
                                    'interval.', (0.5, 0.9999)),
    'jump_batches': ParameterSpec(2, 'Consecutive batches flagged by the predictive check '
                                  'before the filter widens back to its prior.', (1, 1000)),
    'publish_period_s': ParameterSpec(
        0.0, 'Least lab time between two publications of estimate, temperature and fisher '
        '[s] (0: every batch).', (0.0, 1e6)),
}


def check_parameters(values: Dict[str, Any]) -> None:
    """Check the parameter values together (start-up and set-parameters alike)."""
    if not values['prior_low_k'] < values['prior_high_k']:
        raise InvalidParameterError(
            'prior_low_k', f'the prior needs prior_low_k < prior_high_k, got '
            f'[{values["prior_low_k"]}, {values["prior_high_k"]}] K')


#: The parameters of the filter: changing one starts a new filter from its prior.
FILTER_PARAMETERS = ('prior_low_k', 'prior_high_k', 'grid_points', 'drift_k2_per_s',
                     'credible_level', 'jump_batches')


def build_filter(values: Dict[str, Any]) -> TemperatureFilter:
    """Return a new temperature filter (at its prior) for the parameter values ``values``."""
    return TemperatureFilter(
        values['prior_low_k'], values['prior_high_k'], grid_points=values['grid_points'],
        drift_k2_per_s=values['drift_k2_per_s'], credible_level=values['credible_level'],
        jump_batches=values['jump_batches'])


def lab_time_msg(lab_s: float) -> Any:
    """Return lab time ``lab_s`` [s] as a ``builtin_interfaces/msg/Time``."""
    return Time(nanoseconds=int(round(lab_s * 1e9))).to_msg()


class BatchRejected(FieldError):
    """A count batch the estimator does not use (``field`` names the kind)."""


class StreamTracker:
    """
    Gaps and restarts of the stream of batches (ROS-free; one per node).

    :meth:`see` is called with every received batch, used or rejected: batches of one
    ``backend_instance_id`` must have increasing ``batch_seq``; a jump forward is a gap, a
    new instance id a restart (the tracking starts again from its batch).
    """

    def __init__(self) -> None:
        self.instance_id: Optional[str] = None
        self.next_seq = 0
        self.gaps = 0
        self.lost_batches = 0
        self.restarts = 0

    def see(self, instance_id: str, batch_seq: int) -> str:
        """
        Record one batch; return ``'first'``, ``'restart'``, ``'gap'`` or ``'next'``.

        Raises :class:`BatchRejected` (``batch_seq``) for a batch that is not after the
        previous one of its instance (the tracking is unchanged).
        """
        if instance_id != self.instance_id:
            kind = 'first' if self.instance_id is None else 'restart'
            self.restarts += kind == 'restart'
        elif batch_seq < self.next_seq:
            raise BatchRejected('batch_seq', f'{batch_seq} is not after the previous batch '
                                             f'({self.next_seq - 1}) of backend {instance_id}')
        elif batch_seq > self.next_seq:
            kind = 'gap'
            self.gaps += 1
            self.lost_batches += batch_seq - self.next_seq
        else:
            kind = 'next'
        self.instance_id = instance_id
        self.next_seq = batch_seq + 1
        return kind


def _lab_span(msg: PhotonCounts) -> float:
    start, end = float(msg.lab_time_start_s), float(msg.lab_time_end_s)
    if not (math.isfinite(start) and math.isfinite(end) and end >= start):
        raise BatchRejected('lab_time_end_s', f'expected finite lab times with end >= start, '
                                              f'got [{start!r}, {end!r}] s')
    return end - start


class EstimatorNode(Node):
    """Runs the temperature filter on the count batches; publishes estimates and diagnostics."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_estimator', namespace='nv', **node_options)
        values = declare_parameters(self, PARAMETERS, check=check_parameters)
        self._filter = build_filter(values)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._frame_id = self.get_namespace().strip('/')
        self._stream = StreamTracker()
        self._batches = 0
        self._widened = 0
        self._rejected: Dict[str, int] = {}
        self._fisher_errors = 0
        self._last_published_lab: Optional[float] = None
        self._last_lab_end: Optional[float] = None
        self._last_figures: Optional[Dict[str, Any]] = None
        self._mark = (0, 0, 0)      # (rejected, gaps, restarts) at the last /diagnostics
        self._estimate_pub = self.create_publisher(TemperatureEstimate, 'estimate', RESULTS_QOS)
        self._temperature_pub = self.create_publisher(Temperature, 'temperature', DEFAULT_QOS)
        self._fisher_pub = self.create_publisher(FisherDiagnostics, 'fisher', RESULTS_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._counts_sub = self.create_subscription(PhotonCounts, 'counts', self._on_counts,
                                                    COUNTS_QOS)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S,
                                                    self._publish_diagnostics)
        self.get_logger().info(
            f'estimator started: listening on {self._counts_sub.topic_name}, prior '
            f'[{values["prior_low_k"]}, {values["prior_high_k"]}] K, '
            f'{values["grid_points"]} grid points, drift {values["drift_k2_per_s"]} K^2/s')

    # ----------------------------------------------------------------- batches
    def _on_parameters_set(self, parameters: List[Any]) -> None:
        # After an accepted change (checked by declare_parameters' callback): a new prior,
        # grid or model means a new filter, from its prior; the stream tracking stays.
        if any(p.name in FILTER_PARAMETERS for p in parameters):
            values = parameter_values(self, PARAMETERS)
            self._filter = build_filter(values)
            self._last_published_lab = None
            self.get_logger().info(
                f'filter parameters changed: restarted from the prior '
                f'[{values["prior_low_k"]}, {values["prior_high_k"]}] K')

    def _on_counts(self, msg: PhotonCounts) -> None:
        # Only the suite's own errors mean a bad batch; anything else is a bug and propagates.
        error: Optional[NVCoreError] = None
        try:
            batch = photon_counts_from_msg(msg)
        except NVCoreError as bad:
            error = bad
        try:
            # Every received batch counts for the gap tracking, used or rejected.
            kind = self._stream.see(str(msg.backend_instance_id), int(msg.batch_seq))
            if kind == 'restart':
                self.get_logger().info(
                    f'backend restarted: new instance {msg.backend_instance_id} (batch '
                    f'{msg.batch_seq}); posterior kept, gap tracking restarted')
            if error is not None:
                raise error
            report = self._filter.update(batch.program, batch.histogram,
                                         lab_time_end_s=float(msg.lab_time_end_s),
                                         lab_span_s=_lab_span(msg))
        except NVCoreError as bad:
            self._reject(msg, bad)
            return
        self._batches += 1
        if report.widened:
            self._widened += 1
            self.get_logger().warning(
                f'batch {msg.batch_seq}: the posterior could not explain the last '
                f'{self._filter.jump_batches} batches; widened back to the prior '
                f'({self._widened} times so far)')
        end = float(msg.lab_time_end_s)
        if self._due(end):
            self._last_published_lab = end
            self._publish(batch.program, end, str(msg.header.frame_id) or self._frame_id)
        self._last_lab_end = end
        if self._batches == 1:
            self._publish_diagnostics()      # at once: the node is at work

    def _reject(self, msg: PhotonCounts, error: NVCoreError) -> None:
        kind = str(getattr(error, 'field', '')) or type(error).__name__
        seen = self._rejected.get(kind, 0)
        self._rejected[kind] = seen + 1
        if not seen:                     # logged once per kind of error
            self.get_logger().warning(
                f'rejected batch {msg.batch_seq} of backend {msg.backend_instance_id!r}: '
                f'{error} (further rejections for {kind!r} are counted on /diagnostics, not '
                'logged)')

    def _due(self, end: float) -> bool:
        period = self.get_parameter('publish_period_s').value
        last = self._last_published_lab
        if last is None or period == 0.0:
            return True
        if self._last_lab_end is not None and end < self._last_lab_end:
            return True                  # the lab clock went back: a restarted backend
        return end - last >= period

    # --------------------------------------------------------------- publishing
    def _publish(self, program, lab_end_s: float, frame_id: str) -> None:
        summary = self._filter.summary()
        stamp = lab_time_msg(lab_end_s)
        estimate = TemperatureEstimate(
            mean_k=summary.mean_k, std_k=summary.std_k, mode_k=summary.mode_k,
            modes=summary.modes, main_mode_probability=summary.main_mode_probability,
            credible_level=summary.credible_level, credible_low_k=summary.credible_low_k,
            credible_high_k=summary.credible_high_k, shots_used=summary.shots_used,
            lab_time_used_s=summary.lab_time_used_s, content_hash=summary.content_hash)
        temperature = Temperature(temperature=summary.mean_k - ZERO_CELSIUS_K,
                                  variance=summary.std_k ** 2)
        for msg in (estimate, temperature):
            msg.header.stamp = stamp
            msg.header.frame_id = frame_id
        self._estimate_pub.publish(estimate)
        self._temperature_pub.publish(temperature)
        self.get_logger().info(
            f'T = {summary.mean_k:.4f} +- {summary.std_k:.4f} K ({summary.credible_level:.0%} '
            f'[{summary.credible_low_k:.4f}, {summary.credible_high_k:.4f}] K, '
            f'{summary.modes} mode(s), main {summary.main_mode_probability:.2f}; '
            f'{summary.shots_used} shots)', throttle_duration_sec=2.0)
        try:
            record = fisher_record(fisher_diagnostics(program, summary.mean_k), summary)
        except NVCoreError as error:
            self._fisher_errors += 1
            if self._fisher_errors == 1:     # logged once, then counted
                self.get_logger().warning(f'no Fisher diagnostics at {summary.mean_k!r} K: '
                                          f'{error}')
            return
        fisher = FisherDiagnostics(**record)
        fisher.header.stamp = stamp
        fisher.header.frame_id = frame_id
        self._fisher_pub.publish(fisher)
        self._last_figures = record

    def _publish_diagnostics(self) -> None:
        stream = self._stream
        rejected = sum(self._rejected.values())
        mark = (rejected, stream.gaps, stream.restarts)
        level = DiagnosticStatus.OK if mark == self._mark else DiagnosticStatus.WARN
        self._mark = mark
        kinds = ', '.join(f'{k}: {n}' for k, n in sorted(self._rejected.items()))
        text = (f'{self._batches} batches used, {rejected} rejected'
                + (f' ({kinds})' if kinds else '')
                + f'; {stream.gaps} gaps ({stream.lost_batches} batches lost), '
                f'{stream.restarts} backend restarts')
        values = {'batches': self._batches, 'rejected': rejected, 'gaps': stream.gaps,
                  'lost_batches': stream.lost_batches, 'restarts': stream.restarts,
                  'widened': self._widened}
        values.update({f'rejected.{k}': n for k, n in sorted(self._rejected.items())})
        if self._batches:
            summary = self._filter.summary()
            text += (f'; T = {summary.mean_k:.6g} +- {summary.std_k:.3g} K, '
                     f'{summary.shots_used} shots')
            values.update(mean_k=summary.mean_k, std_k=summary.std_k,
                          shots_used=summary.shots_used, modes=summary.modes)
        if self._last_figures is not None:
            figures = self._last_figures
            text += (f', efficiency {figures["efficiency"]:.3g}, '
                     f'eta_T {figures["eta_t_k_sqrt_hz"]:.3g} K/sqrt(Hz)')
            values.update(efficiency=figures['efficiency'],
                          eta_t_k_sqrt_hz=figures['eta_t_k_sqrt_hz'])
        if self._fisher_errors:
            text += f'; {self._fisher_errors} Fisher diagnostics failed'
        array = health(self, level, text, 'nv_estimator')
        array.status[0].values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self._diagnostics_pub.publish(array)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_estimator estimator``."""
    return run_node(EstimatorNode, program=PROGRAM, description=DESCRIPTION,
                    parameters=PARAMETERS, args=args)


if __name__ == '__main__':
    sys.exit(main())
