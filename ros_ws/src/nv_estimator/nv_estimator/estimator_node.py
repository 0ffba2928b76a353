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
Every ``PhotonCounts`` batch is validated (:func:`nv_bridge.from_msg.photon_counts_from_msg`:
the embedded program, the histogram against ``shots`` and ``total_photons``) and its
histogram enters the filter under the embedded program, at the batch's lab time.

Topics (relative to the node's namespace, default ``/nv``):

- subscribes ``counts`` (``nv_msgs_py/msg/PhotonCounts``, ``COUNTS_QOS``)
- publishes ``estimate`` (``nv_msgs_py/msg/TemperatureEstimate``,
  ``RESULTS_PUBLISHER_QOS``: transient-local, a late recorder gets the last 50): the
  posterior summary (mean, std, mode, number of modes and probability of the main one,
  credible interval, shots and lab time used)
- publishes ``temperature`` (``sensor_msgs/msg/Temperature``): the posterior mean in degrees
  Celsius, ``variance`` = std^2 [K^2 = degC^2]; with an estimate (the same stamp and values),
  at most every ``temperature_period_s`` of lab time (0.1 s: ten a second in real time, for
  a plot in a generic ROS tool; ``estimate`` has them all)
- publishes ``fisher`` (``nv_msgs_py/msg/FisherDiagnostics``, ``RESULTS_PUBLISHER_QOS``): the
  figures of the last batch's program at the posterior mean, with the Cramer-Rao variance, the
  posterior variance and the efficiency of the filter; with an estimate (the same stamp), at
  most every ``fisher_period_s`` of lab time (0.1 s) and with the first estimate after each
  change of program (:func:`nv_bridge.streams.fisher_due`)
- publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``), once per second: a
  summary line and key/values (batches, shots, gaps, lost batches, backend restarts,
  rejected batches by kind, efficiency, eta_T); at WARN a backend silent for longer than
  ``silence_timeout_s`` (wall time without a batch, after the first), back to OK when batches
  come again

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
with ``publish_period_s`` 0.01-0.1 (before issue 21's cuts). The node's own work per batch,
publication included, is ~0.5 ms (``bench/bench_estimator_callback.py``; 1.6 ms before the
Fisher diagnostics followed ``fisher_period_s``, the validated programs were kept by
:func:`nv_bridge.from_msg.program_from_msg` and the log line was throttled without rclpy's
caller lookup); the batches waiting behind the one the executor hands over are taken in the
same callback (:func:`nv_bridge.node_runtime.drain`). At 10^4 shots per batch the real
sensor makes ~40 batches/s.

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
``info_per_second_k2_s`` published on ``fisher``). ``publish_period_s`` and
``fisher_period_s`` take effect at the next batch.

Silence. ``silence_timeout_s`` (wall time, settable at run time): once a first batch has
arrived, a ``/diagnostics`` message later than that without a new batch (received, used or
rejected) is at WARN and says ``backend silent for <s> s``; the silence is logged once, and
when batches come again (from the same backend or a restarted one) the node logs it and its
status goes back to OK. The posterior is kept over a silence.

The settings shared with the replay (the filter's parameters and ``publish_period_s``), the
stream rules (:class:`~nv_bridge.streams.StreamTracker`, the lab-time span check, the
publication rule) and the filter's construction live in the ROS-free
:mod:`nv_bridge.streams`, so that ``nv-replay`` treats a recording as this node does.
"""

import math
import sys
import time
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nv_bridge.from_msg import photon_counts_from_msg
from nv_bridge.node_runtime import Component, declare_parameters, drain, health, \
    parameter_values, ParameterSpec, run_component
from nv_bridge.qos import (COUNTS_QOS, DEFAULT_QOS, RESULTS_PUBLISHER_QOS,
                           TEMPERATURE_PUBLISHER_QOS)
# The stream rules and settings, shared with the ROS-free replay.
from nv_bridge.streams import BatchRejected  # noqa: F401  (re-exported)
from nv_bridge.streams import build_filter, check_settings, ESTIMATOR_SETTINGS, \
    FILTER_PARAMETERS, fisher_due, lab_span, publication_due, StreamTracker
from nv_bridge.to_msg import estimate_to_msg, lab_time_msg
from nv_core.errors import NVCoreError
from nv_core.inference.diagnostics import fisher_diagnostics, fisher_record
from nv_core.parameters import ZERO_CELSIUS_K
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, TemperatureEstimate
from rclpy.node import Node
from sensor_msgs.msg import Temperature

#: Name of the executable (console script).
PROGRAM = 'nv-estimator'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry estimator node: <ns>/counts in, <ns>/estimate out.'
#: Period of the ``/diagnostics`` messages [s] (wall clock).
DIAGNOSTICS_PERIOD_S = 1.0
#: Least wall time between two log lines of the estimate [s].
ESTIMATE_LOG_PERIOD_S = 2.0

#: Parameters of the node: the estimator settings shared with the replay
#: (:data:`nv_bridge.streams.ESTIMATOR_SETTINGS`; a change of one of
#: :data:`~nv_bridge.streams.FILTER_PARAMETERS` restarts the filter) and the node's own
#: (``temperature_period_s``: a replay re-estimates from the batches, it has no use for it).
PARAMETERS = {
    **{name: ParameterSpec(*setting) for name, setting in ESTIMATOR_SETTINGS.items()},
    'temperature_period_s': ParameterSpec(
        0.1, 'Least lab time between two publications of temperature (sensor_msgs/'
        'Temperature: the estimate for generic ROS tools), which come with an estimate [s] '
        '(0: with every estimate).', (0.0, 1e6)),
    'silence_timeout_s': ParameterSpec(
        5.0, 'Seconds of wall time without a count batch, after the first, before '
        '/diagnostics reports the backend silent (WARN).', (0.1, 3600.0)),
}


class EstimatorNode(Node):
    """Runs the temperature filter on the count batches; publishes estimates and diagnostics."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_estimator', namespace='nv', **node_options)
        values = declare_parameters(self, PARAMETERS, check=check_settings)
        self._filter = build_filter(values)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._frame_id = self.get_namespace().strip('/')
        self._stream = StreamTracker()
        self._batches = 0
        self._widened = 0
        self._rejected: Dict[str, int] = {}
        self._fisher_errors = 0
        self._last_published_lab: Optional[float] = None
        self._last_fisher_lab: Optional[float] = None
        self._last_temperature_lab: Optional[float] = None
        self._last_fisher_hash = ''
        self._last_lab_end: Optional[float] = None
        self._last_figures: Optional[Dict[str, Any]] = None
        self._mark = (0, 0, 0)      # (rejected, gaps, restarts) at the last /diagnostics
        self._last_counts_wall: Optional[float] = None     # time.monotonic() of the last batch
        self._silent_reported = False
        self._next_estimate_log = 0.0      # time.monotonic() of the next estimate log line
        self._estimate_pub = self.create_publisher(TemperatureEstimate, 'estimate',
                                                   RESULTS_PUBLISHER_QOS)
        self._temperature_pub = self.create_publisher(Temperature, 'temperature',
                                                      TEMPERATURE_PUBLISHER_QOS)
        self._fisher_pub = self.create_publisher(FisherDiagnostics, 'fisher',
                                                 RESULTS_PUBLISHER_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._counts_sub = self.create_subscription(PhotonCounts, 'counts',
                                                    self._on_counts_ready, COUNTS_QOS)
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
            self._last_published_lab = self._last_fisher_lab = None
            self._last_temperature_lab = None
            self.get_logger().info(
                f'filter parameters changed: restarted from the prior '
                f'[{values["prior_low_k"]}, {values["prior_high_k"]}] K')

    def _on_counts_ready(self, msg: PhotonCounts) -> None:
        # The batch the executor took, then those waiting behind it (nv_bridge's drain).
        self._on_counts(msg)
        drain(self._counts_sub, self._on_counts)

    def _on_counts(self, msg: PhotonCounts) -> None:
        # Only the suite's own errors mean a bad batch; anything else is a bug and propagates.
        error: Optional[NVCoreError] = None
        self._last_counts_wall = time.monotonic()
        if self._silent_reported:
            self._silent_reported = False
            self.get_logger().info(f'batches again (batch {msg.batch_seq} of backend '
                                   f'{msg.backend_instance_id})')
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
                                         lab_span_s=lab_span(msg.lab_time_start_s,
                                                             msg.lab_time_end_s))
        except NVCoreError as bad:
            self._reject(msg, bad)
            return
        self._batches += 1
        if report.widened:
            self._widened += 1
            bayes = max((value for value in (report.jump_log_bayes_factor,
                                             report.scan_log_bayes_factor)
                         if not math.isnan(value)), default=math.nan)
            self.get_logger().warning(
                f'batch {msg.batch_seq}: a jump of the temperature (log Bayes factor '
                f'{bayes:.1f} >= '
                f'{self._filter.jump_log_bayes_factor:.1f} over no jump); widened back to '
                f'the prior with the batches since the jump ({self._widened} times so far)')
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
        return publication_due(end, self.get_parameter('publish_period_s').value,
                               self._last_published_lab, self._last_lab_end)

    # --------------------------------------------------------------- publishing
    def _publish(self, program, lab_end_s: float, frame_id: str) -> None:
        summary = self._filter.summary()
        stamp = lab_time_msg(lab_end_s)
        estimate = estimate_to_msg(summary)
        estimate.header.stamp = stamp
        estimate.header.frame_id = frame_id
        self._estimate_pub.publish(estimate)
        if publication_due(lab_end_s, self.get_parameter('temperature_period_s').value,
                           self._last_temperature_lab, self._last_lab_end):
            self._last_temperature_lab = lab_end_s
            temperature = Temperature(temperature=summary.mean_k - ZERO_CELSIUS_K,
                                      variance=summary.std_k ** 2)
            temperature.header.stamp = stamp
            temperature.header.frame_id = frame_id
            self._temperature_pub.publish(temperature)
        now = time.monotonic()
        if now >= self._next_estimate_log:
            # Throttled here: rclpy's throttle_duration_sec looks the caller up in the source
            # files at every call (~0.7 ms, most of a publication's cost).
            self._next_estimate_log = now + ESTIMATE_LOG_PERIOD_S
            self.get_logger().info(
                f'T = {summary.mean_k:.4f} +- {summary.std_k:.4f} K '
                f'({summary.credible_level:.0%} '
                f'[{summary.credible_low_k:.4f}, {summary.credible_high_k:.4f}] K, '
                f'{summary.modes} mode(s), main {summary.main_mode_probability:.2f}; '
                f'{summary.shots_used} shots)')
        content_hash = program.content_hash()
        if not fisher_due(lab_end_s, self.get_parameter('fisher_period_s').value,
                          self._last_fisher_lab, self._last_lab_end,
                          content_hash != self._last_fisher_hash):
            return
        self._last_fisher_lab, self._last_fisher_hash = lab_end_s, content_hash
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
        age = (None if self._last_counts_wall is None
               else time.monotonic() - self._last_counts_wall)
        silent = age is not None and age > self.get_parameter('silence_timeout_s').value
        if silent:
            level = DiagnosticStatus.WARN
            warning = f'backend silent for {age:.1f} s (no count batch)'
            text = warning + '; ' + text
            if not self._silent_reported:
                self._silent_reported = True
                self.get_logger().warning(f'{warning}: the posterior is kept')
        values = {'batches': self._batches, 'rejected': rejected, 'gaps': stream.gaps,
                  'lost_batches': stream.lost_batches, 'restarts': stream.restarts,
                  'widened': self._widened, 'silent': silent,
                  'counts_age_s': '' if age is None else f'{age:.3f}'}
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


#: The node as a component (``nv-container``, entry point group ``nv_bridge.components``).
COMPONENT = Component(EstimatorNode, PROGRAM, DESCRIPTION, PARAMETERS)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_estimator nv-estimator``."""
    return run_component(COMPONENT, args)


if __name__ == '__main__':
    sys.exit(main())
