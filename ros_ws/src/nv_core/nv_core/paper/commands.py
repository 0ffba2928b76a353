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
The verbs of ``nv-core-paper``: argument parser, one function per subcommand, ``run()``.

The arguments and the JSON output are a contract (docs/physics.md, "Reproducing the paper").
Tables go to stdout, progress bars and log messages to stderr; an
:class:`~nv_core.errors.NVCoreError` (bad input, or a failed step of ``all``) is reported as one
line on stderr with exit code 2.
Run it through :func:`nv_core.paper.cli.main`, which limits BLAS to one thread first
(:mod:`nv_core.threads`).
"""

import argparse
from dataclasses import dataclass, field
import json
import logging
import math
import os
import platform
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO, Tuple

import numpy as np
from nv_core import __version__, control
from nv_core.errors import NVCoreError, OptionError
from nv_core.paper import figure, reports, tables
from nv_core.paper.runner import default_jobs, parse_depths, parse_grid, Study
from nv_core.programs import PulseProgram

_LOG = logging.getLogger(__name__)
PROG = 'nv-core-paper'


# --------------------------------------------------------------------------- parser
def _common(parser: argparse.ArgumentParser, *, depths: Optional[str], grid: Optional[str],
            tables_out: bool = True, study: bool = True) -> None:
    if depths is not None:
        parser.add_argument('--depths', default=depths,
                            help=f'comma list of depths (default {depths})')
    if grid is not None:
        parser.add_argument('--grid', default=grid,
                            help="t/T2* grid: 'paper' (default for tables), 'start:stop:step' "
                                 f'or a comma list (default {grid})')
    if study:
        parser.add_argument('--restarts', type=int, default=16,
                            help='random restarts per grid point (default 16)')
    parser.add_argument('--seed', type=int, default=0,
                        help='base seed of every random start (default 0)')
    parser.add_argument('--jobs', type=int, default=default_jobs(),
                        help='worker processes (default min(2, CPUs))')
    if study:
        parser.add_argument('--bounds', choices=('periodic', 'box'), default='periodic',
                            help='angle bounds of the optimiser (default periodic)')
    parser.add_argument('--progress', action='store_true', default=None,
                        help='force the progress bar on stderr (default: only on a TTY)')
    if tables_out:
        parser.add_argument('--json', metavar='OUT', help="write the rows as JSON ('-': stdout)")
        parser.add_argument('--csv', metavar='OUT', help="write the rows as CSV ('-': stdout)")


def build_parser() -> argparse.ArgumentParser:
    """Build the argparse parser of ``nv-core-paper``."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Reproduce the tables and figures of 'Optimal control for "
                    "duty-cycle-limited interferometry with single-NV centers'.")
    p.add_argument('-v', '--verbose', action='count', default=0, help='log more (repeatable)')
    sub = p.add_subparsers(dest='command', required=True, metavar='COMMAND')
    s = sub.add_parser('summary', help='Table summary (peak chi, G_chi, G_F, G_rate)')
    _common(s, depths=','.join(map(str, tables.SUMMARY_DEPTHS)), grid='paper')
    s.add_argument('--continuous', action='store_true',
                   help='add the continuous rate optimum over t (slower)')
    s = sub.add_parser('overhead', help='overhead table and rate table (G_rate)')
    _common(s, depths=None, grid='paper')
    s.add_argument('--depths', default=None,
                   help='depths of both tables (default 3,5,10,20 and 1,2,3,5,7,10,15,20)')
    s = sub.add_parser('robustness', help='Table robustness')
    _common(s, depths=None, grid=None)
    s.add_argument('--sets', type=int, default=4,
                   help='equally optimal angle sets per QSP row (ranges; default 4)')
    s = sub.add_parser('mechanism', help='closed form, echo/CPMG, t_eff, precision bounds')
    _common(s, depths=None, grid=None)
    s = sub.add_parser('reliability', help='optimizer-reliability table (box and periodic)')
    _common(s, depths=None, grid=None, study=False)
    s.add_argument('--cases', default='3:2.0:100,5:2.5:100,10:3.0:200',
                   help="comma list of depth:t/T2*:restarts (default the paper's)")
    s.add_argument('--bounds-modes', default='box,periodic',
                   help='bounds compared (default box,periodic)')
    s = sub.add_parser('figure', help='Fig. main_result (needs matplotlib)')
    _common(s, depths=','.join(map(str, tables.FIGURE_DEPTHS)), grid=tables.FIGURE_GRID)
    s.add_argument('--out', default='main_result.png', help='image file (default %(default)s)')
    s = sub.add_parser('evaluate', help='z and dz/dT of a JSON pulse program')
    s.add_argument('--program', required=True, help="program JSON file ('-': stdin)")
    s.add_argument('--temperatures', required=True, help='comma list of temperatures [K]')
    s = sub.add_parser('angles', help='compute and save an angle table')
    _common(s, depths=','.join(map(str, tables.SUMMARY_DEPTHS)), grid='paper',
            tables_out=False)
    s.add_argument('--out', required=True, help='angle table JSON file')
    s = sub.add_parser('all', help='everything, into one directory')
    _common(s, depths=None, grid=None, tables_out=False)
    s.add_argument('--out-dir', required=True, help='output directory')
    s.add_argument('--continuous', action='store_true', help='summary with continuous optima')
    return p


# ------------------------------------------------------------------------- helpers
def _study(args: argparse.Namespace) -> Study:
    return Study(restarts=args.restarts, seed=args.seed, jobs=args.jobs,
                 progress=args.progress, bounds=args.bounds)


def _emit(args: argparse.Namespace, rows: Sequence[Dict[str, Any]]) -> None:
    if getattr(args, 'json', None):
        reports.write_json(args.json, rows)
    if getattr(args, 'csv', None):
        reports.write_csv(args.csv, rows)


def _parse_cases(text: str) -> Tuple[Tuple[int, float, int], ...]:
    try:
        cases = []
        for item in text.split(','):
            d, t, n = item.split(':')
            cases.append((int(d), float(t), int(n)))
    except ValueError:
        raise OptionError(f'cases must be depth:t/T2*:restarts,..., got {text!r}') from None
    if any(d < 1 or t <= 0 or n < 1 for d, t, n in cases):
        raise OptionError(f'cases need depth >= 1, t > 0, restarts >= 1, got {text!r}')
    return tuple(cases)


def _summary_title(study: Study) -> str:
    return (f'Table summary (T = {study.params.t_target_k:.1f} K; peaks over the t/T2* grid; '
            f'G_rate with t_p = {tables.T_P_S * 1e9:g} ns)\n')


# ---------------------------------------------------------------------------- verbs
def _cmd_summary(args, out: TextIO) -> List[Dict[str, Any]]:
    study = _study(args)
    rows = tables.summary_table(study, parse_depths(args.depths), parse_grid(args.grid),
                                continuous=args.continuous)
    out.write(_summary_title(study))
    cols = reports.SUMMARY_COLUMNS + (reports.CONTINUOUS_COLUMNS if args.continuous else ())
    out.write(reports.format_table(rows, cols) + '\n')
    return rows


def _cmd_overhead(args, out: TextIO) -> List[Dict[str, Any]]:
    study = _study(args)
    grid = parse_grid(args.grid)
    if args.depths:
        d_ovh = d_rate = parse_depths(args.depths)
    else:
        d_ovh, d_rate = tables.OVERHEAD_DEPTHS, tables.SUMMARY_DEPTHS
    study.qsp(sorted(set(d_ovh) | set(d_rate)), grid)
    rows = tables.overhead_table(study, d_ovh, grid) + tables.rates_table(study, d_rate, grid)
    reports.print_overhead(rows, out)
    return rows


def _cmd_mechanism(args, out: TextIO) -> List[Dict[str, Any]]:
    rows = tables.mechanism_table(_study(args))
    out.write("The paper's physics checks (closed form, refocusing, t_eff, precision bounds)\n")
    out.write(reports.format_table(rows, reports.MECHANISM_COLUMNS) + '\n')
    return rows


def _cmd_robustness(args, out: TextIO) -> List[Dict[str, Any]]:
    rows = tables.robustness_table(_study(args), sets=args.sets)
    out.write('Table robustness: retention chi(error)/chi(0) with the angles fixed '
              '(QSP: best set; ranges over equally optimal sets in the JSON/CSV)\n')
    out.write(reports.format_table(rows, reports.ROBUSTNESS_COLUMNS) + '\n')
    return rows


def _cmd_reliability(args, out: TextIO) -> List[Dict[str, Any]]:
    modes = tuple(m.strip() for m in args.bounds_modes.split(',') if m.strip())
    bad = [m for m in modes if m not in ('box', 'periodic')]
    if bad or not modes:
        raise OptionError(f"bounds modes must be 'box' and/or 'periodic', got {bad or modes}")
    rows = tables.reliability_table(cases=_parse_cases(args.cases), bounds=modes,
                                    seed=args.seed, jobs=args.jobs, progress=args.progress)
    out.write('Optimizer reliability (independent L-BFGS-B restarts; DE + L-BFGS-B polish)\n')
    out.write(reports.format_table(rows, reports.RELIABILITY_COLUMNS) + '\n')
    return rows


def _cmd_figure(args, out: TextIO) -> List[Dict[str, Any]]:
    if not figure.matplotlib_available():     # fail before the optimisation, not after
        raise NVCoreError('the figure needs matplotlib: pip install matplotlib '
                          '(or the nv_core[plot] extra)')
    study = _study(args)
    rows = tables.main_result_curves(study, parse_depths(args.depths), parse_grid(args.grid))
    figure.plot_main_result(rows, args.out, temperature_k=study.params.t_target_k)
    out.write(f'wrote {args.out} ({len(rows)} points)\n')
    return rows


def _read_program(path: str) -> PulseProgram:
    if path == '-':
        return PulseProgram.from_json(sys.stdin.read())
    try:
        with open(path, encoding='utf-8') as fh:
            text = fh.read()
    except OSError as exc:
        raise OptionError(f'cannot read program {path}: {exc.strerror}') from None
    return PulseProgram.from_json(text)


def _cmd_evaluate(args, out: TextIO) -> None:
    try:
        temps = [float(v) for v in args.temperatures.split(',') if v.strip()]
    except ValueError:
        raise OptionError(f'temperatures must be a comma list of numbers, '
                          f'got {args.temperatures!r}') from None
    if not temps or any(not (math.isfinite(t) and t > 0.0) for t in temps):
        raise OptionError(f'temperatures must be finite and > 0 K, got {args.temperatures!r}')
    program = _read_program(args.program)
    out.write(json.dumps(tables.evaluate_program(program, temps)) + '\n')


def _cmd_angles(args, out: TextIO) -> None:
    table = tables.angle_table(_study(args), parse_depths(args.depths), parse_grid(args.grid))
    table.save(args.out)
    out.write(f'wrote {args.out} ({len(table.entries)} entries)\n')


# ------------------------------------------------------------------------------ all
@dataclass
class AllRun:
    """State of one ``all`` run, handed to every step of :data:`ALL_STEPS`."""

    args: argparse.Namespace
    out: TextIO
    study: Study
    record: Dict[str, Any] = field(default_factory=dict)

    def path(self, name: str) -> str:
        """Path of an output file in the run's directory."""
        return os.path.join(self.args.out_dir, name)

    def save_rows(self, name: str, rows: Sequence[Dict[str, Any]]) -> None:
        """Write ``<name>.json`` and ``<name>.csv``."""
        reports.write_json(self.path(f'{name}.json'), rows)
        reports.write_csv(self.path(f'{name}.csv'), rows)


def _step_optimise(run: AllRun) -> None:
    # Fig. main_result's grid contains the paper grid: its points are reused (same seeds).
    run.study.qsp(tables.FIGURE_DEPTHS, parse_grid(tables.FIGURE_GRID))
    run.study.qsp(tables.SUMMARY_DEPTHS, control.PAPER_GRID_T_OVER_T2STAR)


def _step_summary(run: AllRun) -> None:
    rows = tables.summary_table(run.study, continuous=run.args.continuous)
    run.out.write(_summary_title(run.study))
    run.out.write(reports.format_table(rows, reports.SUMMARY_COLUMNS + (
        reports.CONTINUOUS_COLUMNS if run.args.continuous else ())) + '\n\n')
    run.save_rows('summary', rows)


def _step_overhead(run: AllRun) -> None:
    rows = tables.overhead_table(run.study) + tables.rates_table(run.study)
    reports.print_overhead(rows, run.out)
    run.save_rows('overhead', rows)


def _step_angles(run: AllRun) -> None:
    table = tables.angle_table(run.study)
    table.save(run.path('angle_table.json'))
    prog = table.lookup(10, 3.0).program()
    with open(run.path('program_d10.json'), 'w', encoding='utf-8') as fh:
        fh.write(prog.to_json() + '\n')
    temps = [run.study.params.t_target_k + dt for dt in (-0.1, 0.0, 0.1)]
    reports.write_json(run.path('evaluate_d10.json'),
                       tables.evaluate_program(prog, temps, run.study.params))


def _step_figure(run: AllRun) -> None:
    rows = tables.main_result_curves(run.study, tables.FIGURE_DEPTHS,
                                     parse_grid(tables.FIGURE_GRID))
    run.save_rows('main_result', rows)
    if figure.matplotlib_available():
        figure.plot_main_result(rows, run.path('main_result.png'),
                                temperature_k=run.study.params.t_target_k)
    else:     # matplotlib is optional: the curves are written, the image is not
        _LOG.warning('main_result.png not drawn: matplotlib is not installed')


def _step_reliability(run: AllRun) -> None:
    rows = tables.reliability_table(seed=run.args.seed, jobs=run.study.jobs,
                                    progress=run.study.progress)
    run.out.write('\n' + reports.format_table(rows, reports.RELIABILITY_COLUMNS) + '\n')
    run.save_rows('reliability', rows)


def _step_mechanism(run: AllRun) -> None:
    run.save_rows('mechanism', tables.mechanism_table(run.study))


def _step_robustness(run: AllRun) -> None:
    run.save_rows('robustness', tables.robustness_table(run.study))


#: The steps of ``all``, in order (explicit registry). A step that raises an NVCoreError
#: stops the run: the error is reported naming the step and the exit code is 2.
ALL_STEPS: Tuple[Tuple[str, Callable[[AllRun], None]], ...] = (
    ('optimise', _step_optimise), ('summary', _step_summary), ('overhead', _step_overhead),
    ('angles', _step_angles), ('figure', _step_figure), ('reliability', _step_reliability),
    ('mechanism', _step_mechanism), ('robustness', _step_robustness))


def _cmd_all(args, out: TextIO) -> None:
    os.makedirs(args.out_dir, exist_ok=True)
    study = _study(args)
    run = AllRun(args=args, out=out, study=study, record={
        'nv_core_version': __version__, 'settings': study.describe(),
        'python': platform.python_version(), 'numpy': np.__version__, 'timings_s': {}})
    t_all = time.perf_counter()
    for name, step in ALL_STEPS:
        t0 = time.perf_counter()
        try:
            step(run)
        except NVCoreError as exc:
            run.record['failed_step'] = name
            reports.write_json(run.path('run.json'), run.record)
            raise NVCoreError(f'step {name!r} failed: {exc}') from exc
        run.record['timings_s'][name] = round(time.perf_counter() - t0, 2)
    run.record['timings_s']['total'] = round(time.perf_counter() - t_all, 2)
    reports.write_json(run.path('run.json'), run.record)
    out.write(f'\nwrote {args.out_dir} in {run.record["timings_s"]["total"]:.1f} s\n')


COMMANDS = {'summary': _cmd_summary, 'overhead': _cmd_overhead,
            'robustness': _cmd_robustness, 'mechanism': _cmd_mechanism,
            'reliability': _cmd_reliability, 'figure': _cmd_figure,
            'evaluate': _cmd_evaluate, 'angles': _cmd_angles, 'all': _cmd_all}


def run(argv: Optional[Sequence[str]] = None) -> int:
    """Parse ``argv``, run the verb; returns the exit code (2 on an NVCoreError)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format='%(levelname)s %(name)s: %(message)s')
    if getattr(args, 'restarts', 1) < 1:
        parser.error('--restarts must be >= 1')
    try:
        rows = COMMANDS[args.command](args, sys.stdout)
        if rows is not None:
            _emit(args, rows)
    except NVCoreError as exc:
        msg = str(exc).replace('\n', ' ')
        sys.stderr.write(f'{parser.prog} {args.command}: error: {msg}\n')
        return 2
    return 0
