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
``nv-replay`` on a recording written without ROS (tests/recording/conftest.py).

The replay is run in-process (``replay.main``) except for the check that it needs no rclpy,
which runs it in a fresh interpreter where importing rclpy fails.
"""

import csv
import json
import os
from pathlib import Path
import subprocess
import sys
import tracemalloc

import numpy as np
from nv_recording import replay
import pytest


def run(capsys, *argv):
    """Run nv-replay in-process; return (exit code, stdout, stderr)."""
    code = replay.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv):
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    return json.loads(out)


def read_csv(path: Path):
    with open(path, newline='', encoding='utf-8') as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------------------------ info
def test_info_lists_topics_counts_and_programs(capsys, recorded):
    info = run_json(capsys, 'info', recorded.path, '--quiet')
    assert {name: t['count'] for name, t in info['topics'].items()} == recorded.counts
    assert info['topics']['/nv/counts']['type'] == 'nv_msgs_py/msg/PhotonCounts'
    assert info['metadata_topic_counts_agree'] is True
    assert info['messages'] == info['metadata_message_count'] == sum(recorded.counts.values())
    assert info['batches'] == len(recorded.batches)
    assert info['duration_s'] > 0.0
    programs = info['programs']
    assert [p['program_id'] for p in programs] == ['target/0', 'target/1']
    assert [(p['protocol'], p['depth']) for p in programs] == [('ramsey', 1), ('qsp', 3)]
    for row, program in zip(programs, recorded.programs):
        assert row['content_hash'] == program.content_hash()
        assert row['tau_s'] == program.tau_s
        assert row['operating_temperature_k'] == program.operating_temperature_k
    assert programs[0]['batches'] == 29 and programs[1]['batches'] == 30   # one lost
    assert programs[0]['first_lab_time_s'] == 0.0
    assert programs[1]['first_lab_time_s'] == recorded.batches[29]['lab_time_start_s']
    assert programs[1]['last_lab_time_s'] == recorded.batches[-1]['lab_time_end_s']
    assert [c['program_id'] for c in info['program_changes']] == ['target/1']
    assert info['run']['parameters']['/nv/nv_estimator'] == recorded.estimator


def test_info_reads_a_bare_mcap_file(capsys, recorded):
    mcap_file = next(recorded.path.glob('*.mcap'))
    info = run_json(capsys, 'info', mcap_file)
    assert info['topics']['/nv/estimate']['count'] == len(recorded.estimates)
    # The run metadata from the nv_run record (no metadata.yaml beside a bare file).
    assert info['run']['parameters']['/nv/nv_estimator'] == recorded.estimator


# ------------------------------------------------------------------------------ estimate
def test_estimate_reproduces_the_recorded_estimates(capsys, recorded, tmp_path):
    out = tmp_path / 'replayed.csv'
    result = run_json(capsys, 'estimate', recorded.path, '--out', out)
    assert result['settings'] == recorded.estimator
    assert set(result['sources'].values()) == {'recording'}
    comparison = result['comparison']
    assert comparison['matched'] == comparison['recorded'] == len(recorded.estimates)
    assert comparison['unmatched_replayed'] == 0
    for name in ('mean_k', 'std_k', 'mode_k', 'credible_low_k', 'credible_high_k'):
        assert comparison[f'max_abs_diff_{name}'] <= 1e-12, name
    assert result['gaps'] == 1 and result['lost_batches'] == 1
    assert result['final']['mean_k'] == pytest.approx(recorded.estimates[-1]['mean_k'],
                                                      abs=1e-12)
    rows = read_csv(out)
    assert len(rows) == len(recorded.batches)
    published = [r for r in rows if r['published'] == 'True']
    np.testing.assert_allclose([float(r['mean_k']) for r in published],
                               [e['mean_k'] for e in recorded.estimates], rtol=0, atol=1e-12)
    np.testing.assert_allclose([float(r['recorded_std_k']) for r in published],
                               [e['std_k'] for e in recorded.estimates], rtol=0, atol=0)


def test_estimate_compares_with_the_truth(capsys, recorded):
    result = run_json(capsys, 'estimate', recorded.path, '--publish-period-s', '0')
    truth = result['truth']
    assert truth['estimates'] == len(recorded.batches)     # every batch, each with its truth
    assert 0.0 <= truth['coverage'] <= 1.0
    assert truth['rms_error_k'] < 0.05
    assert result['sources']['publish_period_s'] == 'flag'
    # Every recorded estimate is still among the replayed ones (paired by stamp).
    assert result['comparison']['matched'] == len(recorded.estimates)
    assert result['comparison']['max_abs_diff_mean_k'] <= 1e-12


def test_estimate_flags_override_the_recorded_settings(capsys, recorded):
    result = run_json(capsys, 'estimate', recorded.path, '--prior-low-k', '295',
                      '--prior-high-k', '315', '--grid-points', '1024')
    assert result['sources']['prior_low_k'] == 'flag'
    assert result['sources']['drift_k2_per_s'] == 'recording'
    assert result['settings']['grid_points'] == 1024
    # Another prior gives other estimates: the comparison sees it.
    assert result['comparison']['max_abs_diff_mean_k'] > 1e-6


# ------------------------------------------------------------------------------ export
def test_export_writes_every_table(capsys, recorded, tmp_path):
    result = run_json(capsys, 'export', recorded.path, '--out', tmp_path / 'csv')
    for name in replay.EXPORT_FILES:
        assert (tmp_path / 'csv' / name).is_file(), name
    assert result['rows']['estimates.csv'] == len(recorded.estimates)
    estimates = read_csv(tmp_path / 'csv' / 'estimates.csv')
    assert [float(r['mean_k']) for r in estimates] == [e['mean_k'] for e in recorded.estimates]
    stamps = [e['stamp_ns'] for e in recorded.estimates]
    assert [int(r['stamp_ns']) for r in estimates] == stamps
    fisher = read_csv(tmp_path / 'csv' / 'fisher.csv')
    assert [float(r['eta_t_k_sqrt_hz']) for r in fisher] == [
        f['eta_t_k_sqrt_hz'] for f in recorded.fisher]
    truth = read_csv(tmp_path / 'csv' / 'truth.csv')
    np.testing.assert_allclose([float(r['temperature_k']) for r in truth],
                               [t['temperature_k'] for t in recorded.truth], rtol=0,
                               atol=1e-9)
    counts = read_csv(tmp_path / 'csv' / 'counts.csv')
    seqs = [int(r['batch_seq']) for r in counts]
    assert recorded.lost_batch not in seqs and len(seqs) == len(recorded.batches)
    assert [json.loads(r['count_histogram']) for r in counts] == [
        b['count_histogram'] for b in recorded.batches]
    programs = read_csv(tmp_path / 'csv' / 'programs.csv')
    assert [r['program_id'] for r in programs] == ['target/0', 'target/1']
    used = read_csv(tmp_path / 'csv' / 'programs_used.csv')
    assert [int(r['batches']) for r in used] == [29, 30]
    diagnostics = read_csv(tmp_path / 'csv' / 'diagnostics.csv')
    assert len(diagnostics) == recorded.counts['/diagnostics']
    assert diagnostics[0]['name'] == 'nv_estimator'
    assert 'efficiency' in json.loads(diagnostics[0]['values'])


# ------------------------------------------------------------------------------ report
def summary_table(text: str):
    """Return {quantity: value} of the first table of summary.md."""
    values = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 3 and cells[0] not in ('quantity', '---'):
            values[cells[0]] = cells[1]
    return values


def independent_summary(export_dir: Path):
    """Compute coverage, efficiency and eta_T from the export CSVs alone."""
    counts = read_csv(export_dir / 'counts.csv')
    truth = {int(r['stamp_ns']): float(r['temperature_k'])
             for r in read_csv(export_dir / 'truth.csv')}
    # A batch's truth is stamped at its lab midpoint, its estimate at its lab end.
    truth_at_end = {}
    for row in counts:
        start, end = float(row['lab_time_start_s']), float(row['lab_time_end_s'])
        truth_at_end[int(round(end * 1e9))] = truth[int(round(0.5 * (start + end) * 1e9))]
    inside = []
    for row in read_csv(export_dir / 'estimates.csv'):
        t = truth_at_end[int(row['stamp_ns'])]
        inside.append(float(row['credible_low_k']) <= t <= float(row['credible_high_k']))
    fisher = read_csv(export_dir / 'fisher.csv')
    efficiency = [float(r['cramer_rao_variance_k2']) / float(r['posterior_variance_k2'])
                  for r in fisher]
    eta = [1.0 / np.sqrt(float(r['info_per_second_k2_s'])) for r in fisher]
    return {'coverage': np.mean(inside), 'estimates': len(inside),
            'efficiency median': np.median(efficiency), 'efficiency last': efficiency[-1],
            'eta median': np.median(eta), 'eta last': eta[-1]}


def test_report_writes_figures_and_a_summary_the_export_confirms(capsys, recorded, tmp_path):
    out = tmp_path / 'report'
    run_json(capsys, 'report', recorded.path, '--out', out)
    for name in replay.REPORT_FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(b'\x89PNG\r\n\x1a\n') and len(data) > 10_000, name
    text = (out / 'summary.md').read_text(encoding='utf-8')
    table = summary_table(text)
    expected = independent_summary(out)
    assert int(table['estimates with truth']) == expected['estimates'] == len(
        recorded.estimates)
    assert float(table['coverage']) == pytest.approx(expected['coverage'], abs=5e-7)
    assert float(table['efficiency median']) == pytest.approx(expected['efficiency median'],
                                                              rel=1e-5)
    assert float(table['efficiency last']) == pytest.approx(expected['efficiency last'],
                                                            rel=1e-5)
    assert float(table['eta_T median [K/sqrt(Hz)]']) == pytest.approx(expected['eta median'],
                                                                      rel=1e-5)
    assert float(table['eta_T last [K/sqrt(Hz)]']) == pytest.approx(expected['eta last'],
                                                                    rel=1e-5)
    # The per-program table (programs.csv): one line per program, the model's prediction
    # beside the measured gain; summary.md has one line per protocol.
    ramsey, qsp = read_csv(out / 'programs.csv')
    assert (ramsey['program_id'], ramsey['protocol']) == ('target/0', 'ramsey')
    assert float(ramsey['model_gain_rate_over_ramsey']) == 1.0
    assert (qsp['program_id'], qsp['protocol']) == ('target/1', 'qsp')
    assert float(qsp['model_gain_rate_over_ramsey']) == pytest.approx(1.0519, abs=5e-4)
    assert 0.0 < float(ramsey['gain_over_ramsey_at_truth']) <= 1.0 + 1e-9   # not retuned
    assert float(qsp['eta_t_k_sqrt_hz_at_truth']) > 0.0
    rows = [line for line in text.splitlines() if line.startswith('| qsp ')]
    assert len(rows) == 1 and float(rows[0].strip('|').split('|')[7]) == pytest.approx(
        1.0519, abs=5e-4)                                     # auto, d = 3
    summary = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    # The protocols table groups the programs by protocol, depth and tau.
    groups = {}
    for program in summary['programs']:
        key = (program['protocol'], program['depth'], program['tau_s'])
        groups[key] = groups.get(key, 0) + program['batches']
    assert {(p['protocol'], p['depth'], p['tau_s']): p['batches']
            for p in summary['protocols']} == groups
    assert '## Protocols' in text
    assert summary['programs'][1]['gain_over_ramsey_median'] == pytest.approx(
        np.median([f['gain_over_ramsey'] for f in recorded.fisher[-15:]]), rel=0.2)


def test_report_recomputes_what_was_not_recorded(capsys, recorded, tmp_path):
    # A recording of the backend only (no estimator): the report runs the filter itself.
    from mcap.reader import make_reader
    from mcap.writer import Writer

    mcap_file = next(recorded.path.glob('*.mcap'))

    keep = ('/nv/counts', '/nv/sim/true_temperature', '/nv/program')
    stripped = tmp_path / 'stripped.mcap'
    with open(mcap_file, 'rb') as src, open(stripped, 'wb') as dst:
        reader = make_reader(src)
        summary = reader.get_summary()
        writer = Writer(dst)
        writer.start(profile='ros2', library='test')
        ids = {}
        for schema, channel, message in reader.iter_messages(topics=keep,
                                                             log_time_order=False):
            if channel.topic not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.topic] = writer.register_channel(channel.topic, 'cdr', sid)
            writer.add_message(ids[channel.topic], message.log_time, message.data,
                               message.publish_time)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        writer.finish()
    assert summary is not None
    out = tmp_path / 'report'
    result = run_json(capsys, 'report', stripped, '--out', out)
    assert result['summary']['estimates'] == len(recorded.estimates)
    assert result['summary']['fisher_diagnostics'] == len(recorded.fisher)
    text = (out / 'summary.md').read_text(encoding='utf-8')
    assert 'recomputed by the replay' in text
    # The run metadata gave the live settings, so the recomputed figures are the live ones.
    table = summary_table(text)
    assert float(table['efficiency last']) == pytest.approx(
        recorded.fisher[-1]['efficiency'], rel=1e-5)
    assert float(table['eta_T median [K/sqrt(Hz)]']) == pytest.approx(
        np.median([f['eta_t_k_sqrt_hz'] for f in recorded.fisher]), rel=1e-5)


# ------------------------------------------------------------------------------ bad inputs
def truncated(recorded_copy):
    mcap_file = next(recorded_copy.path.glob('*.mcap'))
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[:len(data) // 3])     # inside the data section
    return recorded_copy.path


def not_mcap(recorded_copy):
    mcap_file = next(recorded_copy.path.glob('*.mcap'))
    mcap_file.write_bytes(b'this is not an mcap file\n' * 10)
    return recorded_copy.path


def empty_dir(recorded_copy):
    path = recorded_copy.path.parent / 'empty'
    path.mkdir()
    return path


def bad_yaml(recorded_copy):
    (recorded_copy.path / 'metadata.yaml').write_text('just: [a, list\n')
    return recorded_copy.path


@pytest.mark.parametrize('damage, argv, message', [
    pytest.param(lambda r: r.path.parent / 'nowhere', ['info'], 'no such file',
                 id='missing-dir'),
    pytest.param(empty_dir, ['info'], 'not a bag', id='empty-dir'),
    pytest.param(not_mcap, ['info'], 'not an MCAP file', id='not-mcap'),
    pytest.param(bad_yaml, ['export', '--out', 'x'], 'metadata.yaml', id='bad-yaml'),
    pytest.param(lambda r: r.path, ['estimate', '--grid-points', '3'], 'grid_points',
                 id='bad-option'),
    pytest.param(lambda r: r.path, ['estimate', '--grid-points', 'many'], 'invalid int',
                 id='not-a-number'),
    pytest.param(lambda r: r.path, ['export'], '--out', id='missing-out'),
])
def test_bad_input_gives_one_line_and_exit_2(capsys, recorded_copy, damage, argv, message):
    path = damage(recorded_copy)
    code, out, err = run(capsys, argv[0], path, *argv[1:])
    assert code == 2
    assert out == ''
    assert err.startswith('error: ') and err.count('\n') == 1, err
    assert message in err


def test_an_unknown_verb_gives_one_line_and_exit_2(capsys):
    code, out, err = run(capsys, 'bogus', 'x')
    assert (code, out) == (2, '')
    assert err.startswith('error: ') and err.count('\n') == 1


# ------------------------------------------------------------------------------ repair
def test_repair_rebuilds_a_truncated_recording(capsys, recorded_copy):
    path = truncated(recorded_copy)
    (path / 'metadata.yaml').unlink()
    result = run_json(capsys, 'repair', path)
    assert 0 < result['message_count'] < sum(recorded_copy.counts.values())
    info = run_json(capsys, 'info', path)
    assert info['messages'] == result['message_count']
    assert info['metadata_topic_counts_agree'] is True
    # What survived replays like the live estimator did.
    est = run_json(capsys, 'estimate', path)
    assert est['comparison']['matched'] == est['comparison']['recorded'] > 0
    assert est['comparison']['max_abs_diff_mean_k'] <= 1e-12


# ------------------------------------------------------------------------------ progress bar
def bar_lines(err):
    """Return the progress-bar updates tqdm wrote (it redraws the line after a CR)."""
    return [part for part in err.replace('\n', '\r').split('\r') if 'msg' in part]


@pytest.mark.parametrize('verb', ['info', 'estimate', 'export'])
def test_progress_asked_goes_to_stderr_beside_the_json(capsys, recorded, tmp_path, verb):
    extra = ['--out', tmp_path / 'out'] if verb == 'export' else []
    code, out, err = run(capsys, verb, recorded.path, '--progress', *extra)
    assert code == 0, err
    json.loads(out)                                   # stdout stays clean JSON
    lines = bar_lines(err)
    assert lines, err
    total = sum(recorded.counts.values())
    assert all(recorded.path.name in line for line in lines)
    assert f'/{total}' in lines[0]                    # of the summaries' message count


def test_progress_shows_on_a_terminal_only(capsys, recorded, monkeypatch):
    code, out, err = run(capsys, 'info', recorded.path)
    assert (code, err) == (0, '')                     # not a terminal: no bar
    monkeypatch.setattr(sys.stderr, 'isatty', lambda: True)
    code, out, err = run(capsys, 'info', recorded.path)
    assert code == 0 and bar_lines(err)
    json.loads(out)
    code, out, err = run(capsys, 'info', recorded.path, '--quiet')
    assert (code, err) == (0, '')


def test_progress_and_quiet_exclude_each_other(capsys, recorded):
    code, out, err = run(capsys, 'info', recorded.path, '--quiet', '--progress')
    assert (code, out) == (2, '')
    assert err.startswith('error: ') and 'not allowed with' in err


# ------------------------------------------------------------------------------ memory
def test_a_recording_is_read_into_compact_tables(long_recording):
    # Once the pass kept every decoded message and a dict per message (~1.4 kB a message
    # retained, with the counts); the tables keep ~0.1 kB.
    path, messages = long_recording
    bag = replay.Bag(str(path))
    tracemalloc.start()
    try:
        rec = replay.Recording(bag, keep_counts=True)
        retained, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert rec.batches == len(rec.counts) == len(rec.truth) == len(rec.estimates) == 600
    assert retained / messages < 400, retained / messages
    # What the tables hold reads back as written.
    first = rec.estimates.row(0)
    assert isinstance(first['mean_k'], float) and first['modes'] == 1
    assert rec.estimates_with_truth().column('true_temperature_k')[-1] == pytest.approx(
        rec.truth.column('temperature_k')[-1], abs=1e-9)


def test_a_truth_at_a_rate_is_interpolated_within_each_run_of_the_lab_clock(
        tmp_path, share_prefix, long_bag_writer):
    # A backend with truth_period_s: the truth of every 5th batch (a linear ramp), and a
    # restart at batch 32 (its lab clock from 0 again). The batches between two truths get
    # the interpolated truth, equal to their own for a linear truth; before the first and
    # after the last truth of a run, none (nothing is extrapolated across a restart).
    truths = []
    long_bag_writer(tmp_path / 'bag', share_prefix, 60, truth_every=5, restart_at=32,
                    truths=truths)
    rec = replay.Recording(replay.Bag(str(tmp_path / 'bag')))
    assert len(rec.truth) == 12
    got = rec.batch_truth()
    recorded = {i for i in range(60) if i % 5 == 0}
    # Without a truth: the tail of the first run (31), the head of the second (32..34),
    # the tail of the second (56..59).
    none = {31, 32, 33, 34, 56, 57, 58, 59}
    assert {i for i, value in enumerate(got) if value is None} == none
    for i, value in enumerate(got):
        if i in none:
            continue
        assert value == pytest.approx(truths[i], abs=1e-9), i
        if i not in recorded:
            assert value != truths[i - 1]       # interpolated, not held
    # The estimates (one per batch here) take their batch's truth, interpolated or not.
    with_truth = rec.estimates_with_truth().column('true_temperature_k')
    assert [v is None for v in with_truth] == [i in none for i in range(60)]


class TestTable:

    def test_columns_keep_their_type_and_order(self):
        table = replay.Table()
        table.append({'a': 1.5, 'b': 2, 'c': 'x'})
        table.append({'a': 2.5, 'b': 3, 'c': 'y'})
        assert table.columns == ['a', 'b', 'c'] and len(table) == 2
        assert list(table.rows()) == [{'a': 1.5, 'b': 2, 'c': 'x'}, {'a': 2.5, 'b': 3, 'c': 'y'}]
        np.testing.assert_array_equal(table.floats('a'), [1.5, 2.5])

    def test_other_types_missing_and_new_keys(self):
        table = replay.Table()
        table.append({'a': 1.0, 'b': 1})
        table.append({'a': None, 'b': 2 ** 70, 'c': [1, 2]})
        table.append({'a': 3, 'b': True})
        assert list(table.rows()) == [{'a': 1.0, 'b': 1, 'c': None},
                                      {'a': None, 'b': 2 ** 70, 'c': [1, 2]},
                                      {'a': 3, 'b': True, 'c': None}]
        assert type(table.row(2)['b']) is bool
        np.testing.assert_array_equal(table.floats('a'), [1.0, np.nan, 3.0])

    def test_with_columns_and_take(self):
        table = replay.Table()
        for i in range(4):
            table.append({'i': i})
        extended = table.with_columns({'square': [i * i for i in range(4)]})
        assert table.columns == ['i'] and extended.columns == ['i', 'square']
        taken = extended.take([3, 1])
        assert list(taken.rows()) == [{'i': 3, 'square': 9}, {'i': 1, 'square': 1}]


class TestTableErrors:

    def test_a_column_of_the_wrong_length_is_refused(self):
        table = replay.Table()
        table.append({'i': 0})
        with pytest.raises(ValueError, match='1 rows'):
            table.set_column('j', [1, 2])


# ------------------------------------------------------------------------------ no ROS
BLOCK_ROS = r"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'nv_msgs_py', 'rclpy_message'):
            raise ImportError(f'blocked: {name}')
        return None
sys.meta_path.insert(0, Block())
from nv_recording import replay
code = replay.main(sys.argv[1:])
loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'nv_msgs_py'))
print('LOADED', loaded, file=sys.stderr)
sys.exit(code)
"""


@pytest.mark.parametrize('verb', ['info', 'estimate'])
def test_runs_with_rclpy_blocked(recorded, verb):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    proc = subprocess.run([sys.executable, '-c', BLOCK_ROS, verb, str(recorded.path)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert 'LOADED []' in proc.stderr
    json.loads(proc.stdout)


def test_the_recorded_truth_is_the_simulated_ramp(recorded):
    # The fixture itself: the truth follows the ramp it was given (a sanity check).
    first = recorded.truth[0]
    start, rate = recorded.ramp
    assert first['temperature_k'] == pytest.approx(start + rate * first['stamp_ns'] / 1e9,
                                                   abs=1e-9)
