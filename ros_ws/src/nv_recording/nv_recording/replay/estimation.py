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
The re-estimation of ``nv-replay estimate``: the estimator node's treatment of recorded counts.

:func:`resolve_settings` takes the filter settings from the flags, else the recording's run
metadata (the estimator's parameters), else the node's defaults; :class:`Replay` runs
:class:`nv_core.inference.TemperatureFilter` over the recorded counts in their recorded order
exactly as the estimator node does (:mod:`nv_bridge.streams`: the validation,
:func:`nv_bridge.from_msg.photon_counts_from_msg`, the stream rule on ``batch_seq``, the
``update(program, histogram, lab_time_end_s=, lab_span_s=)``, a summary where the node
publishes one: every batch, or at ``publish_period_s`` of lab time; the Fisher diagnostics,
when asked for, where the node publishes them: ``fisher_period_s``, and each new program).
:func:`compare_with_recorded` pairs the replayed and the recorded estimates by their lab-time
stamp (the end of the batch); :func:`truth_statistics` compares estimates with the ground
truth (stamped at the batch midpoint).
"""

import array
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from nv_bridge import streams
from nv_bridge.from_msg import photon_counts_from_msg
from nv_bridge.streams import check_settings, FILTER_DEFAULTS, fisher_due, lab_span, \
    publication_due, StreamTracker
from nv_core.errors import FieldError, NVCoreError
from nv_core.inference import TemperatureFilter
from nv_recording.replay.errors import ReplayError
from nv_recording.replay.reader import lab_ns
from nv_recording.replay.table import MultiMap, Table

#: Fields of an estimate compared with the replay.
COMPARED_FIELDS = ('mean_k', 'std_k', 'mode_k', 'credible_low_k', 'credible_high_k')


def _find_estimator_parameters(value: Any) -> Optional[Dict[str, Any]]:
    # The estimator's parameters somewhere in the run metadata: a mapping with the filter's
    # keys, under a key that names the estimator node (or flattened 'node.parameter' keys).
    if isinstance(value, dict):
        if 'prior_low_k' in value and 'grid_points' in value:
            return value
        flat = {k.rsplit('.', 1)[1]: v for k, v in value.items()
                if isinstance(k, str) and 'estimator' in k and '.' in k
                and k.rsplit('.', 1)[1] in FILTER_DEFAULTS}
        if flat:
            return flat
        keys = sorted(value, key=lambda k: 'estimator' not in str(k))
        for key in keys:
            found = _find_estimator_parameters(value[key])
            if found is not None:
                return found
    elif isinstance(value, list):
        for item in value:
            found = _find_estimator_parameters(item)
            if found is not None:
                return found
    return None


def resolve_settings(run: Dict[str, Any], flags: Dict[str, Any]
                     ) -> Tuple[Dict[str, Any], Dict[str, str]]:
    """
    Return the filter settings and where each came from (flag, recording, default).

    The settings and their defaults are the estimator node's
    (:data:`nv_bridge.streams.ESTIMATOR_SETTINGS`), checked as the node checks them.
    """
    recorded = _find_estimator_parameters(run) or {}
    settings, sources = {}, {}
    for name, default in FILTER_DEFAULTS.items():
        if flags.get(name) is not None:
            value, source = flags[name], 'flag'
        elif name in recorded:
            value, source = recorded[name], 'recording'
        else:
            value, source = default, 'default'
        try:
            value = int(value) if type(default) is int else float(value)
        except (TypeError, ValueError):
            raise ReplayError(f'{name}: expected a number, got {value!r} ({source})') from None
        settings[name], sources[name] = value, source
    try:
        check_settings(settings)
    except FieldError as error:
        raise ReplayError(f'{error} ({sources[error.field]})') from None
    return settings, sources


def build_filter(settings: Dict[str, Any]) -> TemperatureFilter:
    """Return a new filter for ``settings`` (:func:`nv_bridge.streams.build_filter`)."""
    try:
        return streams.build_filter(settings)
    except NVCoreError as error:
        raise ReplayError(str(error)) from None


class Replay:
    """
    The estimator node's treatment of the recorded counts, with ``settings``.

    Fed batch by batch during the pass over the recording (:meth:`feed`), with the node's
    rules from :mod:`nv_bridge.streams`: the validation, the stream tracker, the lab
    span, the filter update and the publication schedule. :attr:`rows` has one row per batch
    used; :meth:`finish` adds the truth of each.
    """

    def __init__(self, settings: Dict[str, Any], fisher: bool = False) -> None:
        self.settings = settings
        self.rows = Table()                      # one per batch used
        self.rejected: Dict[str, int] = {}
        self.widened = 0
        self.fisher = Table()
        self._want_fisher = fisher
        self._filter = build_filter(settings)
        self._stream = StreamTracker()
        self._last_published: Optional[float] = None
        self._last_fisher: Optional[float] = None
        self._last_fisher_hash = ''
        self._last_end: Optional[float] = None
        self._batch_index = array.array('q')     # the batch of each row
        self.gaps = self.lost_batches = self.restarts = 0

    def feed(self, batch: Dict[str, Any], msg: Any, index: int) -> None:
        """Treat one recorded batch (its dict, its message, its index in the recording)."""
        from nv_core.inference.diagnostics import fisher_diagnostics, fisher_record

        error: Optional[NVCoreError] = None
        try:
            checked = photon_counts_from_msg(msg)
        except NVCoreError as bad:
            error = bad
        start, end = batch['lab_time_start_s'], batch['lab_time_end_s']
        try:
            # Every batch counts for the stream tracking, used or rejected (as the node).
            self._stream.see(batch['backend_instance_id'], batch['batch_seq'])
            if error is not None:
                raise error
            report = self._filter.update(checked.program, checked.histogram,
                                         lab_time_end_s=float(end),
                                         lab_span_s=lab_span(start, end))
        except NVCoreError as bad:
            kind = str(getattr(bad, 'field', '')) or type(bad).__name__
            self.rejected[kind] = self.rejected.get(kind, 0) + 1
            return
        finally:
            self.gaps, self.lost_batches = self._stream.gaps, self._stream.lost_batches
            self.restarts = self._stream.restarts
        self.widened += report.widened
        due = publication_due(end, self.settings['publish_period_s'], self._last_published,
                              self._last_end)
        row = {'batch_seq': batch['batch_seq'],
               'backend_instance_id': batch['backend_instance_id'],
               'lab_time_start_s': start, 'lab_time_end_s': end,
               'stamp_ns': lab_ns(end), 'published': due, 'widened': report.widened,
               'true_temperature_k': None}
        if due:
            self._last_published = end
            summary = self._filter.summary()
            row.update(summary.as_dict())
            content_hash = checked.program.content_hash()
            if self._want_fisher and fisher_due(
                    end, self.settings['fisher_period_s'], self._last_fisher, self._last_end,
                    content_hash != self._last_fisher_hash):
                self._last_fisher, self._last_fisher_hash = end, content_hash
                try:
                    record = fisher_record(fisher_diagnostics(checked.program,
                                                              summary.mean_k), summary)
                except NVCoreError:
                    record = None
                if record is not None:
                    self.fisher.append({'stamp_ns': row['stamp_ns'], **record})
        self._last_end = end
        self.rows.append(row)
        self._batch_index.append(index)

    def finish(self, truths: Sequence[Optional[float]]) -> 'Replay':
        """Set each row's truth from ``truths`` (one per batch of the recording)."""
        self.rows.set_column('true_temperature_k', [truths[i] for i in self._batch_index])
        return self

    def published(self) -> Table:
        """Return the rows of the batches after which the node publishes an estimate."""
        return self.rows.take([i for i, due in enumerate(self.rows.column('published'))
                               if due])


def compare_with_recorded(published: Table, recorded: Table
                          ) -> Tuple[Dict[str, Any], List[Optional[int]]]:
    """
    Pair the replayed and the recorded estimates by stamp; return the largest differences.

    Also returns, per published row, the index of its recorded estimate (``None``: none).
    """
    table = MultiMap()
    for index, stamp in enumerate(recorded.column('stamp_ns')):
        table.add(stamp, index)
    pairs = [table.take(stamp) for stamp in published.column('stamp_ns')]
    diffs = dict.fromkeys(COMPARED_FIELDS, 0.0)
    matched = sum(p is not None for p in pairs)
    for name in COMPARED_FIELDS:
        mine, theirs = published.column(name), recorded.column(name)
        for i, j in enumerate(pairs):
            if j is not None:
                diffs[name] = max(diffs[name], abs(mine[i] - theirs[j]))
    result = {'recorded': len(recorded), 'replayed': len(published), 'matched': matched,
              'unmatched_recorded': len(recorded) - matched,
              'unmatched_replayed': len(published) - matched}
    result.update({f'max_abs_diff_{name}': (diffs[name] if matched else None)
                   for name in COMPARED_FIELDS})
    return result, pairs


def truth_statistics(rows: Table) -> Optional[Dict[str, Any]]:
    """
    Return the error statistics of estimates against their truth (``None`` without truth).

    ``rows`` have ``mean_k``, ``std_k``, ``credible_low_k``, ``credible_high_k`` and
    ``true_temperature_k`` (``None``: no truth for it). Coverage is the fraction of estimates
    whose credible interval holds the truth.
    """
    truth = rows.floats('true_temperature_k')
    keep = np.isfinite(truth) if len(rows) else np.zeros(0, dtype=bool)
    if not keep.any():
        return None
    truth = truth[keep]
    err = rows.floats('mean_k')[keep] - truth
    std = rows.floats('std_k')[keep]
    inside = (rows.floats('credible_low_k')[keep] <= truth) & (
        truth <= rows.floats('credible_high_k')[keep])
    z = err / np.where(std > 0, std, np.nan)
    return {'estimates': int(keep.sum()), 'mean_error_k': float(err.mean()),
            'rms_error_k': float(np.sqrt(np.mean(err ** 2))),
            'max_abs_error_k': float(np.max(np.abs(err))),
            'coverage': float(np.mean(inside)),
            'rms_z': float(np.sqrt(np.nanmean(z ** 2))) if np.isfinite(z).any() else None}
