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
The ROS-free command of the duty-cycle-aware choice, ``python -m nv_core.control auto``.

::

    python -m nv_core.control auto --t-ovh-s X --t-p-s Y [--t-dose-s Z] \
        [--depths 2,3,5,...] [--t-search continuous|paper_grid] \
        [--operating-temperature-k T] [--shots N] [--angle-table FILE]

prints one JSON object on stdout, :meth:`nv_core.library.AutoChoice.to_dict`:
``{"protocol", "depth", "t_over_t2star", "gain_rate_over_ramsey", "program": {...the
program's JSON form...}, "gain_rate_over_ramsey_paper_grid", "t_search", "candidates":
[...]}``. The overhead X is split into t_init and t_read by
:func:`nv_core.library.split_overhead` (the program carries the split). A bad input prints
one line ``error: ...`` on stderr and exits with code 2.

:func:`main` limits BLAS to one thread first (:func:`nv_core.threads.limit_blas_threads`,
threadpoolctl; an explicit ``OPENBLAS_NUM_THREADS`` or similar wins): ``auto`` spends its time
in L-BFGS-B on tiny problems, where threaded BLAS is ~4x slower on 2 cores (bench/README.md).

``python -m nv_core.control`` runs this module's :func:`main` through the ``__main__`` hook
of :mod:`nv_core.control`, which names it (``runpy``) rather than importing it: the library
(:mod:`nv_core.control` <- :mod:`nv_core.angle_table` <- :mod:`nv_core.library` <- this
module) has no import back to its command line.
"""

import argparse
import json
import sys
from typing import Optional, Sequence

from nv_core.command_line import OneLineParser, report_error
from nv_core.errors import NVCoreError, OptionError
from nv_core.threads import limit_blas_threads


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the command."""
    parser = OneLineParser(prog='python -m nv_core.control',
                           description='ROS-free optimal control commands of nv_core.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=OneLineParser)
    auto = sub.add_parser('auto', help='protocol, depth and t of the largest Fisher rate')
    auto.add_argument('--t-ovh-s', type=float, required=True,
                      help='overhead t_init + t_read + t_dead [s] (>= 0)')
    auto.add_argument('--t-p-s', type=float, required=True,
                      help='duration charged per pulse [s] (>= 0)')
    auto.add_argument('--t-dose-s', type=float, default=0.0,
                      help='dose floor on the cycle time [s] (default 0: none)')
    auto.add_argument('--depths', default=None,
                      help='comma list of QSP depths compared (default: those of the table)')
    auto.add_argument('--t-search', default='continuous',
                      help="'continuous' (default) or 'paper_grid'")
    auto.add_argument('--operating-temperature-k', type=float, default=None,
                      help='operating temperature of the program [K] (default 305.0)')
    auto.add_argument('--shots', type=int, default=None,
                      help='shots per batch of the program (default 1000)')
    auto.add_argument('--angle-table', default=None,
                      help='angle table JSON file (default: the shipped table)')
    return parser


def _depths(text: Optional[str]):
    if text is None:
        return None
    try:
        return [int(p) for p in text.split(',') if p.strip()]
    except ValueError:
        raise OptionError(f'--depths must be a comma list of integers, got {text!r}') from None


def _auto(args) -> dict:
    from nv_core import library
    from nv_core.angle_table import AngleTable

    kwargs = {'depths': _depths(args.depths), 't_search': args.t_search}
    if args.operating_temperature_k is not None:
        kwargs['operating_temperature_k'] = args.operating_temperature_k
    if args.shots is not None:
        kwargs['shots'] = args.shots
    if args.angle_table is not None:
        try:
            kwargs['table'] = AngleTable.load(args.angle_table)
        except OSError as exc:
            raise OptionError(f'cannot read angle table {args.angle_table!r}: '
                              f'{exc.strerror}') from None
        kwargs['params'] = kwargs['table'].params
    return library.choose_protocol(args.t_ovh_s, args.t_p_s, args.t_dose_s,
                                   **kwargs).to_dict()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command; return the exit code (0, or 2 after a one-line error on stderr)."""
    limit_blas_threads()
    try:
        result = _auto(build_parser().parse_args(argv))
    except NVCoreError as exc:
        return report_error(exc)
    json.dump(result, sys.stdout, separators=(',', ':'))
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':      # python -m nv_core.control (by runpy) or nv_core.control_cli
    sys.exit(main())
