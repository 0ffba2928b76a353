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
The report of ``nv-replay report``: ``summary.md``, ``summary.json`` and ``programs.csv``.

The summary: eta_T, efficiency, coverage and, per protocol (``summary.md``) and per program
(``programs.csv``), the measured gain over Ramsey beside the model's prediction
(:func:`nv_core.inference.diagnostics.fisher_diagnostics` at the truth and
:func:`nv_core.library.choose_protocol` for the program's overhead). The figures:
:mod:`nv_recording.replay.figures`.
"""

import collections
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from nv_bridge.from_msg import photon_counts_from_msg
from nv_core.errors import NVCoreError
from nv_recording.replay.estimation import truth_statistics
from nv_recording.replay.reader import Bag, Recording
from nv_recording.replay.table import Table

#: The per-program table of the report (``summary.json``'s ``programs``).
PROGRAMS_CSV = 'programs.csv'
#: Its columns.
PROGRAM_COLUMNS = ('program_id', 'protocol', 'depth', 'tau_s', 'batches', 'content_hash',
                   'eta_t_k_sqrt_hz_median', 'gain_over_ramsey_median',
                   'eta_t_k_sqrt_hz_at_truth', 'gain_over_ramsey_at_truth',
                   'model_gain_rate_over_ramsey')


def figure_model(summary: Dict[str, Any]) -> Dict[str, Tuple[float, float]]:
    """Return per content hash the model's eta_T at the truth and its Ramsey reference."""
    model = {}
    for row in summary['programs']:
        eta, gain = row['eta_t_k_sqrt_hz_at_truth'], row['gain_over_ramsey_at_truth']
        if eta is not None and gain is not None and gain > 0:
            model[row['content_hash']] = (eta, eta * math.sqrt(gain))
    return model


def _median(values: Sequence[Optional[float]]) -> Optional[float]:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(values)) if values else None


def _last(table: Table, name: str) -> Any:
    return table.column(name)[-1] if len(table) else None


def _model_gain(row: Dict[str, Any], cache: Dict[Any, Optional[float]]) -> Optional[float]:
    # The model's prediction: the gain over Ramsey of the program's protocol and depth at
    # the rate optimum of auto (nv_core.library.choose_protocol) for the program's overhead.
    if row['protocol'] == 'ramsey':
        return 1.0
    if row['protocol'] != 'qsp':
        return None
    from nv_core import library

    key = (row['t_init_s'] + row['t_read_s'] + row['t_dead_s'], row['t_p_s'], row['t_dose_s'],
           row['depth'])
    if key not in cache:
        try:
            choice = library.choose_protocol(key[0], key[1], key[2], depths=(key[3],))
            gains = [c.gain_rate_over_ramsey for c in choice.candidates
                     if c.protocol == 'qsp' and c.depth == key[3]]
            cache[key] = float(gains[0]) if gains else None
        except NVCoreError:
            cache[key] = None
    return cache[key]


def _model_at_truth(recording: Recording, index: int, row: Dict[str, Any],
                    truths: Sequence[Optional[float]]) -> Tuple[Optional[float],
                                                                Optional[float]]:
    # The model's (eta_T, gain over Ramsey) of the program at the median truth of its batches.
    from nv_core.inference.diagnostics import fisher_diagnostics

    values = [t for p, t in zip(recording.batch_programs(), truths)
              if t is not None and p == index]
    try:
        program = photon_counts_from_msg(recording.first_batch(row['content_hash'])).program
        if not values:
            return None, None
        figures = fisher_diagnostics(program, float(np.median(values)))
        return float(figures.eta_t_k_sqrt_hz), float(figures.gain_over_ramsey)
    except NVCoreError:
        return None, None


def summarise(recording: Recording, fisher: Table, estimates: Table) -> Dict[str, Any]:
    """
    Return the figures of ``summary.md``.

    ``estimates``: the estimates with their truth (:func:`recorded_with_truth`); ``fisher``:
    the Fisher diagnostics. eta_T, efficiency and gain: the median over the Fisher
    diagnostics (and the last value); coverage: :func:`truth_statistics`.
    """
    summary: Dict[str, Any] = {
        'estimates': len(estimates), 'fisher_diagnostics': len(fisher),
        'batches': recording.batches,
        'eta_t_k_sqrt_hz_median': _median(fisher.column('eta_t_k_sqrt_hz')),
        'eta_t_k_sqrt_hz_last': _last(fisher, 'eta_t_k_sqrt_hz'),
        'efficiency_median': _median(fisher.column('efficiency')),
        'efficiency_last': _last(fisher, 'efficiency'),
        'truth': truth_statistics(estimates),
    }
    by_hash: Dict[str, List[int]] = collections.defaultdict(list)
    for index, key in enumerate(fisher.column('content_hash')):
        by_hash[key].append(index)
    eta, gain = fisher.column('eta_t_k_sqrt_hz'), fisher.column('gain_over_ramsey')
    truths = recording.batch_truth()
    cache: Dict[Any, Optional[float]] = {}
    programs = []
    groups: Dict[Tuple[Any, ...], Dict[str, Any]] = {}
    for index, row in enumerate(recording.programs_used()):
        rows = by_hash.get(row['content_hash'], [])
        group = groups.setdefault((row['protocol'], row['depth'], row['tau_s']), {
            'protocol': row['protocol'], 'depth': row['depth'], 'tau_s': row['tau_s'],
            'programs': 0, 'batches': 0, 'rows': [],
            'model_gain_rate_over_ramsey': _model_gain(row, cache)})
        group['programs'] += 1
        group['batches'] += row['batches']
        group['rows'] += rows
        eta_at_truth, gain_at_truth = _model_at_truth(recording, index, row, truths)
        programs.append({
            'program_id': row['program_id'], 'protocol': row['protocol'],
            'depth': row['depth'], 'tau_s': row['tau_s'], 'batches': row['batches'],
            'content_hash': row['content_hash'],
            'eta_t_k_sqrt_hz_median': _median([eta[i] for i in rows]),
            'gain_over_ramsey_median': _median([gain[i] for i in rows]),
            'eta_t_k_sqrt_hz_at_truth': eta_at_truth,
            'gain_over_ramsey_at_truth': gain_at_truth,
            'model_gain_rate_over_ramsey': _model_gain(row, cache)})
    summary['programs'] = programs
    # The same protocol, depth and tau with another working point or drive frequency (the
    # loop's retunes) is one line here.
    summary['protocols'] = [
        {'protocol': g['protocol'], 'depth': g['depth'], 'tau_s': g['tau_s'],
         'programs': g['programs'], 'batches': g['batches'],
         'eta_t_k_sqrt_hz_median': _median([eta[i] for i in g['rows']]),
         'gain_over_ramsey_median': _median([gain[i] for i in g['rows']]),
         'model_gain_rate_over_ramsey': g['model_gain_rate_over_ramsey']}
        for g in groups.values()]
    return summary


def _fmt(value: Any, digits: int = 6) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def summary_markdown(bag: Bag, summary: Dict[str, Any], source: str) -> str:
    """Return the Markdown text of ``summary.md``."""
    truth = summary['truth'] or {}
    lines = [f'# Recording {bag.path.name}', '',
             f'{summary["batches"]} batches, {summary["estimates"]} estimates, '
             f'{summary["fisher_diagnostics"]} Fisher diagnostics ({source}).', '',
             '| quantity | value | definition |', '|---|---|---|',
             f'| eta_T median [K/sqrt(Hz)] | {_fmt(summary["eta_t_k_sqrt_hz_median"])} | '
             'median of eta_t_k_sqrt_hz over the Fisher diagnostics |',
             f'| eta_T last [K/sqrt(Hz)] | {_fmt(summary["eta_t_k_sqrt_hz_last"])} | '
             'eta_t_k_sqrt_hz of the last Fisher diagnostics |',
             f'| efficiency median | {_fmt(summary["efficiency_median"])} | median of '
             'cramer_rao_variance_k2 / posterior_variance_k2 over the Fisher diagnostics |',
             f'| efficiency last | {_fmt(summary["efficiency_last"])} | efficiency of the '
             'last Fisher diagnostics |',
             f'| coverage | {_fmt(truth.get("coverage"))} | fraction of the estimates whose '
             'credible interval holds the truth of their batch (stamped at its midpoint) |',
             f'| estimates with truth | {_fmt(truth.get("estimates"))} | estimates paired '
             'with a truth |',
             f'| rms error [K] | {_fmt(truth.get("rms_error_k"))} | sqrt of the mean of '
             '(mean_k - truth)^2 |',
             f'| max abs error [K] | {_fmt(truth.get("max_abs_error_k"))} | largest '
             '|mean_k - truth| |',
             '', '## Protocols', '',
             '| protocol | depth | tau [s] | programs | batches | eta_T median [K/sqrt(Hz)] | '
             'gain over Ramsey (median, live) | model: auto gain (choose_protocol) |',
             '|---|---|---|---|---|---|---|---|']
    for row in summary['protocols']:
        lines.append(
            f'| {row["protocol"]} | {row["depth"]} | {_fmt(row["tau_s"])} | '
            f'{row["programs"]} | {row["batches"]} | {_fmt(row["eta_t_k_sqrt_hz_median"])} | '
            f'{_fmt(row["gain_over_ramsey_median"])} | '
            f'{_fmt(row["model_gain_rate_over_ramsey"])} |')
    lines += ['', 'One line per protocol, depth and tau: the programs of a line differ only in '
              "their working point and drive frequency (the loop's retunes); "
              f'{len(summary["programs"])} programs, one line each in {PROGRAMS_CSV} (with '
              "the model's eta_T and gain at the truth, fisher_diagnostics).", '',
              'The live gain is the photon-counting information rate over that of the '
              'phase-optimised Ramsey program of the same overhead at the estimate; the '
              "model's is auto's binary-readout rate gain of the same protocol and depth at "
              'its optimal interrogation time for the same overhead, pulse length and dose '
              'floor (nv_core.library.choose_protocol).', '']
    invalid = summary.get('invalid_messages') or {'count': 0, 'listed': []}
    warnings = summary.get('warnings') or []
    if invalid['count'] or warnings:
        lines += ['## What was not analysed', '']
        lines += [f'- {line}' for line in warnings]
        if invalid['count']:
            lines += [f'- {invalid["count"]} invalid messages, left out of the analysis (all in '
                      'invalid_messages.csv):', '', '| log time [ns] | topic | type | reason |',
                      '|---|---|---|---|']
            lines += [f'| {row["log_time_ns"]} | {row["topic"]} | {row["type"]} | '
                      f'{row["reason"].replace("|", "/")} |' for row in invalid['listed'][:20]]
            if invalid['count'] > 20:
                lines.append(f'| ... | {invalid["count"] - 20} more | | |')
        lines.append('')
    return '\n'.join(lines)
