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
The command line of ``nv-replay``: the parser, one function per verb, :func:`main`.

Each verb prints JSON on stdout. A bad input (no such path, not a bag, a corrupt file, a bad
option) prints one line ``error: ...`` on stderr and exits with code 2. A progress bar goes to
stderr while reading when stderr is a terminal or ``--progress`` asks for it (``--quiet``
turns it off).

What the recording holds is analysed as far as it goes: the invalid messages (see
:mod:`nv_recording.replay.reader`) are left out, counted and listed in the JSON
(``invalid_messages``: ``count``, ``per_topic``, the first 100 ``listed``), in
``invalid_messages.csv`` (``export``, ``report``) and in ``summary.md``; files not read whole
(an unfinished recording) are named in ``warnings``. Both also go to stderr as ``warning:``
lines, and the exit code stays 0, unless ``--strict``: then, after the output, one line
``error: done with N invalid messages and M files not read whole`` and exit code
:data:`EXIT_INCOMPLETE` (3).
"""

import argparse
import json
from pathlib import Path
import sys
from typing import Optional, Sequence

from mcap.exceptions import McapError
from nv_core.threads import limit_blas_threads
from nv_recording import bag as bag_module
from nv_recording.replay.csv_export import export, write_csv
from nv_recording.replay.errors import one_line, PROGRAM, ReplayError
from nv_recording.replay.estimation import compare_with_recorded, FILTER_DEFAULTS, Replay, \
    resolve_settings, truth_statistics
from nv_recording.replay.figures import REPORT_FIGURES, write_figures
from nv_recording.replay.reader import Bag, NS_PER_S, recorded_with_truth, Recording
from nv_recording.replay.report import figure_model, PROGRAM_COLUMNS, PROGRAMS_CSV, \
    summarise, summary_markdown
from nv_recording.replay.shots import shots_markdown, write_shot_diagrams

#: Exit code of ``--strict`` when a message was invalid or a file was not read whole.
EXIT_INCOMPLETE = 3


def _finish(args, bag: Bag, rec: Recording, result: dict) -> int:
    """Print ``result`` (with the warnings and invalid messages) as JSON; return the code."""
    invalid = rec.invalid_summary()
    result['warnings'] = list(bag.warnings)
    result['invalid_messages'] = invalid
    json.dump(result, sys.stdout, indent=1, default=str)
    sys.stdout.write('\n')
    sys.stdout.flush()
    for line in bag.warnings:
        print(f'warning: {line}', file=sys.stderr)
    if invalid['count']:
        topics = ', '.join(f'{t}: {n}' for t, n in sorted(invalid['per_topic'].items()))
        print(f'warning: {invalid["count"]} invalid messages not analysed ({topics}); listed '
              f'in invalid_messages', file=sys.stderr)
    partial = len(bag.unfinished) + sum('empty' in line for line in bag.warnings)
    if args.strict and (invalid['count'] or partial):
        print(f'error: done with {invalid["count"]} invalid messages and {partial} files not '
              f'read whole (--strict)', file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0


def _info(args) -> int:
    bag = Bag(args.bag)
    rec = Recording(bag, args.quiet, progress=args.progress)
    duration = ((rec.last_log_ns - rec.first_log_ns) / NS_PER_S
                if rec.first_log_ns is not None else 0.0)
    info = {
        'path': str(bag.path), 'files': [str(f) for f in bag.files],
        'messages': sum(e['count'] for e in rec.topics.values()),
        'duration_s': duration, 'start_time_ns': rec.first_log_ns,
        'end_time_ns': rec.last_log_ns, 'namespace': rec.namespace,
        'topics': {name: rec.topics[name] for name in sorted(rec.topics)},
        'batches': rec.batches,
        'lab_time_s': ([rec.first_lab_start_s, rec.last_lab_end_s] if rec.batches else None),
        'programs': rec.programs_used(),
        'program_changes': [{'lab_time_s': c['lab_time_s'], 'program_id': c['program_id'],
                             'content_hash': c['content_hash']}
                            for c in rec.program_changes()[1:]],
        'run': bag.run,
        'topics_not_analysed': rec.topics_not_analysed(),
    }
    if bag.metadata is not None:
        declared = {t['topic_metadata']['name']: t['message_count']
                    for t in bag.metadata.get('topics_with_message_count') or []
                    if isinstance(t, dict) and 'topic_metadata' in t}
        info['metadata_message_count'] = bag.metadata.get('message_count')
        info['metadata_topic_counts_agree'] = all(
            declared.get(name) == entry['count'] for name, entry in rec.topics.items())
    return _finish(args, bag, rec, info)


def _estimate(args) -> int:
    bag = Bag(args.bag)
    flags = {name: getattr(args, name) for name in FILTER_DEFAULTS}
    settings, sources = resolve_settings(bag.run, flags)
    if args.out:
        out = Path(args.out)
        if out.parent and not out.parent.is_dir():
            raise ReplayError(f'--out: no such directory {str(out.parent)!r}')
    replay = Replay(settings)                  # checks the settings before reading
    rec = Recording(bag, args.quiet, replay=replay, progress=args.progress)
    replay.finish(rec.batch_truth())
    published = replay.published()
    comparison, pairs = compare_with_recorded(published, rec.estimates)
    last = published.row(len(published) - 1) if len(published) else None
    result = {
        'path': str(bag.path), 'settings': settings, 'sources': sources,
        'batches': rec.batches, 'batches_used': len(replay.rows),
        'rejected': replay.rejected, 'gaps': replay.gaps, 'lost_batches': replay.lost_batches,
        'backend_restarts': replay.restarts, 'widened': replay.widened,
        'estimates': len(published),
        'final': ({name: last[name] for name in
                   ('mean_k', 'std_k', 'credible_low_k', 'credible_high_k', 'shots_used')}
                  if last else None),
        'comparison': comparison,
        'truth': truth_statistics(published),
        'recorded_truth': truth_statistics(recorded_with_truth(rec)),
    }
    if args.out:
        recorded_mean = [None] * len(replay.rows)
        recorded_std = [None] * len(replay.rows)
        rows = [i for i, due in enumerate(replay.rows.column('published')) if due]
        mean, std = rec.estimates.column('mean_k'), rec.estimates.column('std_k')
        for row, other in zip(rows, pairs):
            if other is not None:
                recorded_mean[row], recorded_std[row] = mean[other], std[other]
        write_csv(out, replay.rows.with_columns({'recorded_mean_k': recorded_mean,
                                                 'recorded_std_k': recorded_std}))
    return _finish(args, bag, rec, result)


def _export(args) -> int:
    bag = Bag(args.bag)
    out = _out_dir(args.out)
    rec = Recording(bag, args.quiet, keep_counts=True, progress=args.progress)
    rows = export(rec, out)
    return _finish(args, bag, rec, {'out': str(out), 'rows': rows})


def _report(args) -> int:
    if args.hardware_config and not Path(args.hardware_config).is_file():
        raise ReplayError(f'--hardware-config {args.hardware_config}: no such file')
    bag = Bag(args.bag)
    out = _out_dir(args.out)
    # The filter runs during the pass only if the estimator's results may be missing.
    counts = bag.topic_counts()
    ns = (bag.counts_topic() or '/nv/counts').rsplit('/', 1)[0]
    replay = None
    if counts is None or not counts.get(f'{ns}/estimate') or not counts.get(f'{ns}/fisher'):
        replay = Replay(resolve_settings(bag.run, {})[0], fisher=True)
    rec = Recording(bag, args.quiet, replay=replay, keep_counts=True, progress=args.progress)
    # First (a bad --hardware-config stops the report before it writes anything else).
    shots = write_shot_diagrams(rec, out, args.hardware_config)
    estimates = recorded_with_truth(rec)
    fisher, source = rec.fisher, 'recorded'
    if replay is not None and (not len(estimates) or not len(fisher)):
        replay.finish(rec.batch_truth())
        if not len(estimates):
            estimates = replay.published()
        if not len(fisher):
            fisher = replay.fisher
        source = 'recomputed by the replay where not recorded'
    export(rec, out)
    summary = summarise(rec, fisher, estimates)
    write_figures(rec, estimates, fisher, out, model=figure_model(summary))
    write_csv(out / PROGRAMS_CSV, summary['programs'], PROGRAM_COLUMNS)
    summary['shot_diagrams'] = shots
    summary['invalid_messages'] = rec.invalid_summary()
    summary['warnings'] = list(bag.warnings)
    (out / 'summary.md').write_text(
        summary_markdown(bag, summary, source)
        + '\n'.join(shots_markdown(shots, args.hardware_config)), encoding='utf-8')
    (out / 'summary.json').write_text(json.dumps(summary, indent=1, default=str) + '\n',
                                      encoding='utf-8')
    return _finish(args, bag, rec, {'out': str(out), 'figures': list(REPORT_FIGURES),
                                    'shots': [s['file'] for s in shots if s['file']],
                                    'summary': summary})


def _repair(args) -> int:
    path = Path(args.bag)
    if not path.is_dir():
        raise ReplayError(f'{args.bag}: not a bag directory')
    try:
        result = bag_module.repair(path)
    except (McapError, OSError, ValueError) as error:
        raise ReplayError(f'{args.bag}: cannot repair ({one_line(error)})') from None
    json.dump(result, sys.stdout, indent=1, default=str)
    sys.stdout.write('\n')
    return 0


def _out_dir(value: str) -> Path:
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise ReplayError(f'--out: {value!r} is not a directory')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReplayError(f'--out: cannot create {value!r} ({one_line(error)})') from None
    return out


class _Parser(argparse.ArgumentParser):

    def error(self, message: str) -> None:         # one line and exit code 2, in main()
        raise ReplayError(message)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``nv-replay``."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('bag', metavar='BAG', help='bag directory (or one .mcap file)')
    bar = common.add_mutually_exclusive_group()
    bar.add_argument('--quiet', action='store_true', help='no progress bar')
    bar.add_argument('--progress', action='store_true',
                     help='a progress bar on stderr even when it is not a terminal')
    common.add_argument('--strict', action='store_true',
                        help=f'exit code {EXIT_INCOMPLETE} after the output if a message was '
                        'invalid or a file was not read whole (an unfinished recording)')
    parser = _Parser(prog=PROGRAM, description='Analysis of a recording of the NV '
                     'thermometry suite, without ROS.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    sub.add_parser('info', parents=[common], help='topics, counts, duration, programs')
    est = sub.add_parser('estimate', parents=[common],
                         help='re-run the estimator over the recorded counts and compare')
    est.add_argument('--prior-low-k', type=float, help='lower end of the prior [K]')
    est.add_argument('--prior-high-k', type=float, help='upper end of the prior [K]')
    est.add_argument('--grid-points', type=int, help='points of the grid')
    est.add_argument('--drift-k2-per-s', type=float, help='random-walk diffusion [K^2/s]')
    est.add_argument('--credible-level', type=float, help='credible-interval probability')
    est.add_argument('--jump-batches', type=int, help='flagged batches that make a suspected jump')
    est.add_argument('--jump-scan-s', type=float,
                     help='longest lab time between two scheduled jump hypotheses [s] (0: none)')
    est.add_argument('--publish-period-s', type=float,
                     help='least lab time between two estimates [s] (0: every batch)')
    est.add_argument('--fisher-period-s', type=float,
                     help='least lab time between two Fisher diagnostics [s] (0: with every '
                     'estimate; the report computes them when the recording has none)')
    est.add_argument('--out', help='CSV file of the replayed estimate of every batch')
    exp = sub.add_parser('export', parents=[common], help='CSV files of the recording')
    exp.add_argument('--out', required=True, help='output directory')
    rep = sub.add_parser('report', parents=[common], help='PNG figures and summary.md')
    rep.add_argument('--out', required=True, help='output directory')
    rep.add_argument('--hardware-config', metavar='FILE',
                     help="the Pulse Streamer driver's parameter file for the pulse timing "
                     'diagrams (default: the default configuration)')
    sub.add_parser('repair', parents=[common], help='rebuild an unfinished recording')
    return parser


COMMANDS = {'info': _info, 'estimate': _estimate, 'export': _export, 'report': _report,
            'repair': _repair}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``nv-replay``; return the exit code (0; 2 after a one-line error; 3: ``--strict``)."""
    limit_blas_threads()
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except ReplayError as error:
        print(f'error: {" ".join(str(error).split())}', file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
