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
Report writers: plain-text tables, JSON and CSV of the table rows.

``'-'`` as a path means stdout. The column specs are ``(key, header, format spec)``.
"""

import csv
import json
import sys
from typing import Any, Dict, List, Sequence, TextIO, Tuple

import numpy as np

Columns = Sequence[Tuple[str, str, str]]


def format_table(rows: Sequence[Dict[str, Any]], columns: Columns) -> str:
    """Plain-text table: ``columns`` are (key, header, format spec)."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        cells.append([('' if r.get(k) is None else format(r[k], f) if f else str(r[k]))
                      for k, _, f in columns])
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(line, widths)) for line in cells]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def jsonable(value: Any) -> Any:
    """Convert numpy arrays and scalars (also nested in dicts and lists) to plain Python."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_json(path: str, data: Any) -> None:
    """Write ``data`` as JSON (``'-'``: stdout)."""
    text = json.dumps(jsonable(data), indent=1)
    if path == '-':
        sys.stdout.write(text + '\n')
        return
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(text + '\n')


def write_csv(path: str, rows: Sequence[Dict[str, Any]]) -> None:
    """Write rows as CSV with the union of their keys as header (``'-'``: stdout)."""
    keys: List[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    fh = sys.stdout if path == '-' else open(path, 'w', encoding='utf-8', newline='')
    try:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (json.dumps(jsonable(v)) if isinstance(v, (list, tuple))
                                 else jsonable(v)) for k, v in r.items()})
    finally:
        if fh is not sys.stdout:
            fh.close()


SUMMARY_COLUMNS = (('protocol', 'protocol', ''), ('depth', 'd', 'd'),
                   ('t_opt_over_t2star', '(t/T2*)opt', '.2f'),
                   ('chi_peak_per_k', 'chi_peak [1/K]', '.4f'), ('g_chi', 'G_chi', '.4f'),
                   ('g_f', 'G_F', '.4f'), ('g_photon', 'G_photon', '.4f'),
                   ('g_rate_2p3us', 'G_rate 2.3us', '.4f'),
                   ('g_rate_100us', 'G_rate 100us', '.4f'))
CONTINUOUS_COLUMNS = (('g_rate_2p3us_continuous', 'G_rate 2.3us cont.', '.4f'),
                      ('t_rate_opt_2p3us_continuous_over_t2star', 't/T2* 2.3us', '.3f'),
                      ('g_rate_100us_continuous', 'G_rate 100us cont.', '.4f'),
                      ('t_rate_opt_100us_continuous_over_t2star', 't/T2* 100us', '.3f'))
RELIABILITY_COLUMNS = (('depth', 'd', 'd'), ('t_over_t2star', 't/T2*', '.1f'),
                       ('bounds', 'bounds', ''), ('restarts', 'restarts', 'd'),
                       ('best_fisher', 'best F [1/K^2]', '.4f'),
                       ('spread_best10', 'spread (best 10)', '.2e'),
                       ('de_ratio', 'DE ratio', '.6f'),
                       ('fraction_within_1e-4', 'within 1e-4', '.3f'),
                       ('worst_relative', 'worst/best', '.4f'))
ROBUSTNESS_COLUMNS = (('protocol', 'protocol', ''), ('depth', 'd', 'd'),
                      ('t_over_t2star', 't/T2*', '.1f'), ('t2star_minus_10', 'T2*-10%', '.3f'),
                      ('t2star_plus_10', 'T2*+10%', '.3f'), ('amplitude_1pct', 'ampl 1%', '.3f'),
                      ('amplitude_5pct', 'ampl 5%', '.3f'),
                      ('bandwidth_mhz', 'bandwidth [MHz]', '.3f'),
                      ('bandwidth_mhz_min', 'bw min', '.3f'),
                      ('bandwidth_mhz_max', 'bw max', '.3f'), ('n_sets', 'sets', 'd'))
MECHANISM_COLUMNS = (('quantity', 'quantity', ''), ('value', 'value', '.6g'),
                     ('unit', 'unit', ''), ('paper', 'paper', ''))


def _wide(rows: Sequence[Dict[str, Any]], row_key: str, row_fmt: str, label: str) -> str:
    depths = sorted({r['depth'] for r in rows})
    keys = sorted({r[row_key] for r in rows})
    wide = []
    for k in keys:
        w = {row_key: k}
        for r in rows:
            if r[row_key] == k:
                w[f'd{r["depth"]}'] = r['g_rate']
        wide.append(w)
    cols = [(row_key, label, row_fmt)] + [(f'd{d}', f'd={d}', '.3f') for d in depths]
    return format_table(wide, cols)


def print_overhead(rows: Sequence[Dict[str, Any]], out: TextIO) -> None:
    """Print the overhead and rate tables in the paper's wide layout."""
    ovh = [r for r in rows if r['table'] == 'overhead']
    rat = [dict(r, t_p_ns=r['t_p_s'] * 1e9) for r in rows if r['table'] == 'rates']
    if ovh:
        t_p_ns = ovh[0]['t_p_s'] * 1e9
        out.write(f'Global rate gain G_rate (t_p = {t_p_ns:g} ns) against overhead '
                  't_ovh / T2*\n')
        out.write(_wide(ovh, 't_ovh_over_t2star', 'g', 't_ovh/T2*') + '\n\n')
    if rat:
        t_ovh_us = rat[0]['t_ovh_s'] * 1e6
        out.write(f'Global rate gain G_rate against depth at t_ovh = {t_ovh_us:g} us\n')
        out.write(_wide(rat, 't_p_ns', '.0f', 't_p [ns]') + '\n')
