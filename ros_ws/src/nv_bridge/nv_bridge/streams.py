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
The estimator's treatment of a stream of count batches, ROS-free (node and replay share it).

The estimator node (:mod:`nv_estimator.estimator_node`, which imports rclpy) and the ROS-free
replay (:mod:`nv_recording.replay`) must treat the recorded batches the same way, so what
they share is defined once, here, with no ROS import:

- :data:`ESTIMATOR_SETTINGS`: the estimator's parameters (default, description, bounds; the
  node declares them as its ``PARAMETERS``), :data:`FILTER_DEFAULTS` (their defaults),
  :data:`FILTER_PARAMETERS` (those whose change starts a new filter),
  :func:`check_settings` and :func:`build_filter`;
- :class:`StreamTracker`: gaps and restarts by ``backend_instance_id`` / ``batch_seq``;
- :func:`lab_span`: a batch's lab-time span, checked;
- :func:`publication_due`: the lab-time rate limit of the publications.
"""

import math
from typing import Any, Dict, Mapping, NamedTuple, Optional, Tuple

from nv_core.errors import FieldError
from nv_core.inference import TemperatureFilter


class Setting(NamedTuple):
    """One setting: its default (which fixes its type), description and bounds."""

    default: Any
    description: str
    bounds: Optional[Tuple[float, float]] = None


#: The estimator's parameters (the node's ``PARAMETERS``, the replay's settings).
ESTIMATOR_SETTINGS: Dict[str, Setting] = {
    'prior_low_k': Setting(295.0, 'Lower end of the uniform temperature prior [K].',
                           (1.0, 1000.0)),
    'prior_high_k': Setting(315.0, 'Upper end of the uniform temperature prior [K].',
                            (1.0, 1000.0)),
    'grid_points': Setting(1024, 'Points of the posterior grid (it follows the posterior, so '
                           'this sets the relative resolution).', (64, 1_000_000)),
    'drift_k2_per_s': Setting(
        0.0, 'Random-walk diffusion constant D of the temperature between batches, Var = '
        '2 D dt of lab time [K^2/s] (0: constant temperature).', (0.0, 100.0)),
    'credible_level': Setting(0.95, 'Probability mass of the reported credible interval.',
                              (0.5, 0.9999)),
    'jump_batches': Setting(2, 'Consecutive batches flagged by the predictive check that '
                            'make a suspected jump (a Bayes factor of the jump model then '
                            'decides whether the filter widens back to its prior).', (1, 1000)),
    'jump_scan_s': Setting(
        2.0, 'Longest lab time between two starts of the scheduled jump hypotheses, which '
        'weigh the short-tau (check) batches for a jump far outside the fringe window [s] '
        '(0: none).', (0.0, 3600.0)),
    'publish_period_s': Setting(
        0.0, 'Least lab time between two publications of estimate [s] (0: every batch).',
        (0.0, 1e6)),
    'fisher_period_s': Setting(
        0.1, 'Least lab time between two publications of fisher, the Fisher diagnostics of '
        'the running program at the estimate, which come with an estimate, and with the '
        'first estimate after each change of program [s] (0: with every estimate).',
        (0.0, 1e6)),
}
#: The defaults of :data:`ESTIMATOR_SETTINGS`.
FILTER_DEFAULTS: Dict[str, Any] = {name: s.default for name, s in ESTIMATOR_SETTINGS.items()}
#: The settings of the filter itself: a change of one starts a new filter from its prior.
FILTER_PARAMETERS = ('prior_low_k', 'prior_high_k', 'grid_points', 'drift_k2_per_s',
                     'credible_level', 'jump_batches', 'jump_scan_s')


class BatchRejected(FieldError):
    """A count batch the estimator does not use (``field`` names the kind)."""


def check_settings(values: Mapping[str, Any]) -> None:
    """
    Check estimator settings; raise :class:`~nv_core.errors.FieldError` naming the setting.

    Each value present must lie within its bounds (the node's parameter ranges, which rclpy
    enforces there) and the prior needs ``prior_low_k < prior_high_k``.
    """
    for name, value in values.items():
        setting = ESTIMATOR_SETTINGS.get(name)
        if setting is None or setting.bounds is None:
            continue
        low, high = setting.bounds
        if not low <= value <= high:
            raise FieldError(name, f'expected a value in [{low}, {high}], got {value!r}')
    if 'prior_low_k' in values and 'prior_high_k' in values and not (
            values['prior_low_k'] < values['prior_high_k']):
        raise FieldError('prior_low_k', f'the prior needs prior_low_k < prior_high_k, got '
                                        f'[{values["prior_low_k"]}, {values["prior_high_k"]}] K')


def build_filter(values: Mapping[str, Any]) -> TemperatureFilter:
    """Return a new temperature filter (at its prior) for the settings ``values``."""
    return TemperatureFilter(
        values['prior_low_k'], values['prior_high_k'], grid_points=values['grid_points'],
        drift_k2_per_s=values['drift_k2_per_s'], credible_level=values['credible_level'],
        jump_batches=values['jump_batches'], jump_scan_s=values['jump_scan_s'])


class StreamTracker:
    """
    Gaps and restarts of the stream of batches (one per consumer).

    :meth:`see` is called with every received batch, used or rejected: batches of one
    ``backend_instance_id`` must have increasing ``batch_seq``; a jump forward is a gap (the
    batches skipped are counted as lost), a new instance id a restart (the tracking starts
    again from its batch).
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


def lab_span(start_s: float, end_s: float) -> float:
    """Return a batch's lab-time span ``end - start`` [s]; :class:`BatchRejected` if bad."""
    start, end = float(start_s), float(end_s)
    if not (math.isfinite(start) and math.isfinite(end) and end >= start):
        raise BatchRejected('lab_time_end_s', f'expected finite lab times with end >= start, '
                                              f'got [{start!r}, {end!r}] s')
    return end - start


def fisher_due(end_s: float, period_s: float, last_fisher_s: Optional[float],
               last_end_s: Optional[float], program_changed: bool) -> bool:
    """
    Return whether the Fisher diagnostics are published with the estimate of ``end_s``.

    As :func:`publication_due` with ``fisher_period_s`` (``last_fisher_s``: the lab end of
    the batch of the last diagnostics), and also whenever the program differs from that of
    the last diagnostics (``program_changed``): the figures change with the program at once,
    with the estimate only slowly. The diagnostics cost ~1 ms (several propagations and the
    optimal Ramsey's readout phase), more than the rest of a publication together.
    """
    return program_changed or publication_due(end_s, period_s, last_fisher_s, last_end_s)


def publication_due(end_s: float, period_s: float, last_published_s: Optional[float],
                    last_end_s: Optional[float]) -> bool:
    """
    Return whether the batch ending at lab time ``end_s`` is published.

    The first batch, every batch when ``period_s`` is 0, a batch whose lab clock went back
    (``end_s < last_end_s``: a restarted backend), or one at least ``period_s`` of lab time
    after the last publication (``last_published_s``).
    """
    if last_published_s is None or period_s == 0.0:
        return True
    if last_end_s is not None and end_s < last_end_s:
        return True
    return end_s - last_published_s >= period_s
