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
The report's figures stay legible: no two texts overlap, for a demo-length run and an hour.

The recordings are written without ROS (tests/recording/conftest.py: ``write_loop_bag``, the
programs of a closed loop: localisation stages, a retune at every batch, check blocks).
Overlap is matplotlib's own bounding boxes of every visible text of the figure
(:func:`nv_recording.replay.text_overlaps`); the check itself is tested on a figure made to
overlap.
"""

import csv
import json

from nv_recording import replay
from nv_recording.replay.figures import program_spans
import pytest


def _figures(path, model=None):
    rec = replay.Recording(replay.Bag(str(path)))
    return rec, replay.build_figures(rec, replay.recorded_with_truth(rec), rec.fisher, model)


def test_the_overlap_check_finds_overlapping_text():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.text(0.5, 0.5, 'first label')
    ax.text(0.52, 0.5, 'second label')
    ax.text(0.1, 0.1, 'alone')
    try:
        assert replay.text_overlaps(fig) == [('first label', 'second label')]
    finally:
        plt.close(fig)


@pytest.mark.parametrize('lab_s, shots, check_every_s', [
    pytest.param(225.0, 20000, 10.0, id='demo-length'),
    pytest.param(3600.0, 1_000_000, 30.0, id='one-hour'),
])
def test_no_text_of_a_figure_overlaps(tmp_path, share_prefix, loop_bag_writer, lab_s, shots,
                                      check_every_s):
    kinds = loop_bag_writer(tmp_path / 'bag', share_prefix, lab_s, shots,
                            check_every_s=check_every_s)
    assert kinds['retune'] > 100 and kinds['check'] >= 20 and kinds['stage'] == 6
    rec, figures = _figures(tmp_path / 'bag')
    assert list(figures) == list(replay.REPORT_FIGURES)
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    try:
        for name, fig in figures.items():
            assert replay.text_overlaps(fig) == [], name
            texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
            # A bounded number of texts whatever the number of programs (none per retune).
            assert len(texts) < 60, (name, len(texts))
        # The protocols' legend: one entry per protocol, the localisation and the retunes.
        legend = figures['programs.png'].axes[1].get_legend()
        labels = [t.get_text() for t in legend.get_texts()]
        assert labels.count('fringe localisation') == 1
        assert sum(label.startswith('qsp d=3') for label in labels) == 1
        assert sum(label.startswith('ramsey d=1, tau 0.02 us') for label in labels) == 1
        assert f'retunes ({kinds["retune"]})' in labels
    finally:
        for fig in figures.values():
            plt.close(fig)


def test_program_spans_merge_retunes_and_the_localisation():
    keys = ('lab_time_s', 'program_id', 'protocol', 'depth', 'tau_s')
    changes = [dict(zip(keys, row)) for row in (
        (0.0, 'stage0/0', 'ramsey', 1, 2e-8), (1.0, 'stage1/1', 'ramsey', 1, 4e-8),
        (2.0, 'retune/2', 'qsp', 3, 1e-6), (3.0, 'retune/3', 'qsp', 3, 1e-6),
        (4.0, 'check/4', 'ramsey', 1, 2e-8), (4.5, 'retune/5', 'qsp', 3, 1e-6))]
    spans = program_spans(changes, 6.0)
    assert [(s['start_s'], s['end_s'], s['label'], s['programs']) for s in spans] == [
        (0.0, 2.0, 'fringe localisation', 2), (2.0, 4.0, 'qsp d=3, tau 1 us', 2),
        (4.0, 4.5, 'ramsey d=1, tau 0.02 us', 1), (4.5, 6.0, 'qsp d=3, tau 1 us', 1)]


def test_the_report_draws_the_model_and_lists_programs_in_a_csv(capsys, tmp_path,
                                                                share_prefix, loop_bag_writer):
    # The report of a short loop: summary.md lists protocols (not one line per retune), the
    # per-program table is programs.csv, and fisher_rate.png draws the model's eta_T of the
    # programs run and the Ramsey reference (from fisher_diagnostics at the truth).
    kinds = loop_bag_writer(tmp_path / 'bag', share_prefix, 12.0, 20000, check_every_s=4.0)
    out = tmp_path / 'report'
    assert replay.main(['report', '--quiet', str(tmp_path / 'bag'), '--out', str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)['summary']
    text = (out / 'summary.md').read_text(encoding='utf-8')
    assert '## Programs' not in text and 'retune/' not in text
    with open(out / 'programs.csv', newline='', encoding='utf-8') as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(summary['programs']) == len(
        {r['content_hash'] for r in rows}) >= kinds['retune']
    assert all(float(r['eta_t_k_sqrt_hz_at_truth']) > 0 for r in rows)
    model = replay.report.figure_model(summary)
    assert len(model) == len(rows)
    for row in rows:
        eta = float(row['eta_t_k_sqrt_hz_at_truth'])
        gain = float(row['gain_over_ramsey_at_truth'])
        assert model[row['content_hash']] == pytest.approx((eta, eta * gain ** 0.5), rel=1e-12)
        assert eta > 0.0 and gain > 0.0
    rec, figures = _figures(tmp_path / 'bag', model)
    import matplotlib.pyplot as plt
    try:
        labels = [t.get_text() for t in figures['fisher_rate.png'].axes[1].get_legend()
                  .get_texts()]
        assert 'model, programs run (at the truth)' in labels
        assert 'model, Ramsey reference' in labels
        assert replay.text_overlaps(figures['fisher_rate.png']) == []
    finally:
        for fig in figures.values():
            plt.close(fig)
