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

r"""
The ROS-free command of the filter, ``python -m nv_core.inference estimate``.

::

    python -m nv_core.inference estimate --batches BATCHES.jsonl [--grid-low-k L] \
        [--grid-high-k H] [--grid-points N] [--drift-k2-per-s D] [--every-batch]

Each line of BATCHES.jsonl (``-`` for stdin) is one batch,
``{"run": r, "program": {...}, "histogram": [n_0, n_1, ...]}`` with the program's plain JSON
form (:meth:`~nv_core.programs.PulseProgram.to_dict`) and optionally ``"lab_time_end_s"``
(default: the batches follow each other without gaps). Runs are independent: each starts
from the uniform prior [L, H] (default [295, 315] K) of a
:class:`~nv_core.inference.TemperatureFilter` with ``grid_points`` N and drift D [K^2/s].
The command prints one JSON line per run, in the order of their first batch, after all
batches::

    {"run": r, "mean_k": ..., "std_k": ..., "mode_k": ..., "credible_low_k": ...,
     "credible_high_k": ..., "credible_level": 0.95, "modes": m, "shots_used": n}

and, with ``--every-batch``, one such line (plus ``"batch"``: the index within its run) after
every batch, as it goes. A bad input (unreadable file, a line that is not such an object, a
bad program or histogram) prints one line ``error: ...`` naming the line on stderr and exits
with code 2; nothing is printed for the runs then.
"""

import argparse
import json
import sys
from typing import Dict, List, Optional, Sequence

from nv_core.command_line import OneLineParser, report_error
from nv_core.errors import NVCoreError, OptionError
from nv_core.threads import limit_blas_threads

#: Keys of every output line, in order.
OUTPUT_KEYS = ('run', 'mean_k', 'std_k', 'mode_k', 'credible_low_k', 'credible_high_k',
               'credible_level', 'modes', 'shots_used')


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the command."""
    from nv_core.inference.filter import DEFAULT_GRID_POINTS

    parser = OneLineParser(prog='python -m nv_core.inference',
                           description='ROS-free Bayesian temperature filter.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=OneLineParser)
    est = sub.add_parser('estimate', help='estimate the temperature of runs of batches')
    est.add_argument('--batches', required=True, help="JSON-lines file of batches ('-': stdin)")
    est.add_argument('--grid-low-k', type=float, default=295.0,
                     help='lower end of the uniform prior [K] (default 295)')
    est.add_argument('--grid-high-k', type=float, default=315.0,
                     help='upper end of the uniform prior [K] (default 315)')
    est.add_argument('--grid-points', type=int, default=DEFAULT_GRID_POINTS,
                     help=f'points of the adaptive grid (default {DEFAULT_GRID_POINTS})')
    est.add_argument('--drift-k2-per-s', type=float, default=0.0,
                     help='random-walk diffusion constant D [K^2/s] (default 0)')
    est.add_argument('--every-batch', action='store_true',
                     help='also print the estimate after every batch')
    return parser


def _line(run, summary) -> Dict[str, object]:
    values = summary.as_dict()
    return {key: (run if key == 'run' else values[key]) for key in OUTPUT_KEYS}


def _read_lines(path: str) -> List[str]:
    if path == '-':
        return sys.stdin.read().splitlines()
    try:
        with open(path, encoding='utf-8') as fh:
            return fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise OptionError(f'batches: cannot read {path!r}: {exc}') from exc


def _parse(number: int, text: str):
    from nv_core.programs import PulseProgram

    where = f'line {number}'
    try:
        record = json.loads(text)
    except json.JSONDecodeError as exc:
        raise OptionError(f'{where}: invalid JSON ({exc})') from exc
    if not isinstance(record, dict):
        raise OptionError(f'{where}: expected an object with run, program, histogram')
    missing = [k for k in ('run', 'program', 'histogram') if k not in record]
    if missing:
        raise OptionError(f'{where}: missing {missing}')
    run = record['run']
    if isinstance(run, (dict, list)) or run is None:
        raise OptionError(f'{where}: run: expected a number or a string, got {run!r}')
    if not isinstance(record['program'], dict):
        raise OptionError(f'{where}: program: expected an object')
    try:
        program = PulseProgram.from_dict(record['program'])
    except NVCoreError as exc:
        raise OptionError(f'{where}: {exc}') from exc
    return run, program, record['histogram'], record.get('lab_time_end_s')


def _estimate(args) -> int:
    from nv_core.inference.filter import TemperatureFilter

    # Check the options once, before reading anything.
    TemperatureFilter(args.grid_low_k, args.grid_high_k, grid_points=args.grid_points,
                      drift_k2_per_s=args.drift_k2_per_s)
    filters: Dict[object, TemperatureFilter] = {}
    counts: Dict[object, int] = {}
    out: List[str] = []
    for number, text in enumerate(_read_lines(args.batches), start=1):
        if not text.strip():
            continue
        run, program, histogram, end = _parse(number, text)
        key = json.dumps(run)
        if key not in filters:
            filters[key] = TemperatureFilter(args.grid_low_k, args.grid_high_k,
                                             grid_points=args.grid_points,
                                             drift_k2_per_s=args.drift_k2_per_s)
            counts[key] = 0
        try:
            filters[key].update(program, histogram, lab_time_end_s=end)
        except NVCoreError as exc:
            raise OptionError(f'line {number}: {exc}') from exc
        if args.every_batch:
            line = _line(run, filters[key].summary())
            line['batch'] = counts[key]
            sys.stdout.write(json.dumps(line) + '\n')
        counts[key] += 1
    for key, filt in filters.items():
        out.append(json.dumps(_line(json.loads(key), filt.summary())))
    sys.stdout.write(''.join(line + '\n' for line in out))
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command; return the exit code (0, or 2 after a one-line error on stderr)."""
    limit_blas_threads()
    try:
        return _estimate(build_parser().parse_args(argv))
    except NVCoreError as exc:
        return report_error(exc)
