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
Tests of the reproduction command nv_core.paper (run as ``python -m nv_core.paper``).

Table "summary" over each depth's full paper grid (peaks, G_chi, G_F, G_photon and the global
rate gains at 2.3 us and 100 us), the overhead and rate tables, and the CLI contracts: the
``evaluate`` output format and exit codes, the ``summary`` JSON keys, option errors.
"""

import io
import json
import os
import subprocess
import sys

import numpy as np
from nv_core import control, paper
from nv_core.errors import OptionError
from nv_core.programs import qsp
from nv_core.response import response
import pytest

#: Table summary: depth -> ((t/T2*)_opt, chi_peak, G_chi, G_F, G_rate 2.3 us, G_rate 100 us).
PAPER_SUMMARY = {
    1: (1.0, 10.27, 1.000, 1.000, 1.000, 1.000),
    2: (1.5, 11.10, 1.081, 1.169, 1.008, 1.157),
    3: (2.0, 11.98, 1.167, 1.362, 1.051, 1.334),
    5: (2.5, 12.51, 1.218, 1.483, 1.040, 1.438),
    7: (2.5, 12.72, 1.239, 1.534, 1.022, 1.486),
    10: (3.0, 12.87, 1.253, 1.570, 0.996, 1.508),
    15: (3.0, 12.98, 1.264, 1.597, 0.958, 1.527),
    20: (3.0, 13.01, 1.267, 1.604, 0.921, 1.530),
}
#: Overhead table (t_p = 50 ns): t_ovh / T2* -> {depth: G_rate}.
PAPER_OVERHEAD = {
    0.0: {3: 0.917, 5: 0.856}, 1.15: {3: 1.051, 5: 1.040}, 4.0: {3: 1.191, 5: 1.220},
    10.0: {3: 1.259, 5: 1.331}, 50.0: {3: 1.334, 5: 1.438}, 500.0: {3: 1.359, 5: 1.478},
}
#: Rate table at t_ovh = 2.3 us: t_p -> {depth: G_rate}.
PAPER_RATES = {0.0: {3: 1.072, 5: 1.084}, 50e-9: {3: 1.051, 5: 1.040}}
SUMMARY_KEYS = {'protocol', 'depth', 't_opt_over_t2star', 'chi_peak_per_k', 'g_chi', 'g_f',
                'g_rate_2p3us', 'g_rate_100us'}


def run_cli(*args, stdin=None):
    """Run ``python -m nv_core.paper`` in a subprocess with this interpreter and path."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in sys.path if p)
    return subprocess.run([sys.executable, '-m', 'nv_core.paper', *args], input=stdin,
                          capture_output=True, text=True, env=env, timeout=600)


def _cli_json(tmp_path_factory, name, *args):
    out = tmp_path_factory.mktemp(name) / f'{name}.json'
    proc = run_cli(*args, '--json', str(out))
    assert proc.returncode == 0, proc.stderr
    return json.loads(out.read_text(encoding='utf-8')), proc


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    rows, proc = _cli_json(tmp_path_factory, 'summary', 'summary', '--depths', '1,2,3,5,7,10',
                           '--jobs', '2')
    return rows


@pytest.fixture(scope='module')
def overhead(tmp_path_factory):
    rows, proc = _cli_json(tmp_path_factory, 'overhead', 'overhead', '--depths', '3,5',
                           '--jobs', '2')
    return rows


def _row(rows, depth, protocol='qsp'):
    return next(r for r in rows if r['protocol'] == protocol and r['depth'] == depth)


class TestSummary:
    """Table summary from `summary --json`, every depth over its full paper grid."""

    def test_keys(self, summary):
        for r in summary:
            assert SUMMARY_KEYS <= set(r)
        assert summary[0]['protocol'] == 'ramsey' and summary[0]['depth'] == 1
        assert [r['depth'] for r in summary[1:]] == [1, 2, 3, 5, 7, 10]
        assert {r['protocol'] for r in summary[1:]} == {'qsp'}

    def test_ramsey_row(self, summary):
        r = summary[0]
        assert r['t_opt_over_t2star'] == 1.0
        np.testing.assert_allclose(r['chi_peak_per_k'], 10.27, atol=0.005)
        for key in ('g_chi', 'g_f', 'g_rate_2p3us', 'g_rate_100us', 'g_photon'):
            assert r[key] == 1.0

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (2, 3, 5, 7, 10)])
    def test_peaks(self, summary, depth):
        t_opt, chi, g_chi, g_f, _, _ = PAPER_SUMMARY[depth]
        r = _row(summary, depth)
        assert r['t_opt_over_t2star'] == t_opt
        np.testing.assert_allclose(r['chi_peak_per_k'], chi, rtol=3e-3)
        np.testing.assert_allclose(r['g_chi'], g_chi, atol=1.5e-3)
        np.testing.assert_allclose(r['g_f'], g_f, rtol=5e-3)

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (1, 2, 3, 5, 7, 10)])
    def test_rate_gains(self, summary, depth):
        *_, g_short, g_long = PAPER_SUMMARY[depth]
        r = _row(summary, depth)
        np.testing.assert_allclose(r['g_rate_2p3us'], g_short, atol=0.01)
        np.testing.assert_allclose(r['g_rate_100us'], g_long, atol=0.01)

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (2, 5, 10)])
    def test_gain_identity(self, summary, depth):
        # Eq. gain-identity: G_F = G_photon = G_chi^2 at the z = 0 working point.
        r = _row(summary, depth)
        np.testing.assert_allclose(r['g_photon'], r['g_f'], rtol=1e-3)
        np.testing.assert_allclose(r['g_f'], r['g_chi'] ** 2, rtol=2e-3)

    def test_d1_reproduces_ramsey(self, summary):
        np.testing.assert_allclose(_row(summary, 1)['chi_peak_per_k'],
                                   summary[0]['chi_peak_per_k'], rtol=1e-8)

    @pytest.mark.slow
    def test_deep_rows(self, tmp_path_factory):
        rows, _ = _cli_json(tmp_path_factory, 'deep', 'summary', '--depths', '15,20')
        for depth in (15, 20):
            t_opt, chi, g_chi, g_f, g_short, g_long = PAPER_SUMMARY[depth]
            r = _row(rows, depth)
            assert r['t_opt_over_t2star'] == t_opt
            np.testing.assert_allclose(r['chi_peak_per_k'], chi, rtol=5e-3)
            np.testing.assert_allclose(r['g_f'], g_f, rtol=5e-3)
            np.testing.assert_allclose(r['g_rate_2p3us'], g_short, atol=0.01)
            np.testing.assert_allclose(r['g_rate_100us'], g_long, atol=0.01)

    def test_csv_and_table_output(self, tmp_path):
        out = tmp_path / 's.csv'
        proc = run_cli('summary', '--depths', '1', '--grid', '0.5,1.0', '--restarts', '2',
                       '--csv', str(out))
        assert proc.returncode == 0, proc.stderr
        lines = out.read_text(encoding='utf-8').splitlines()
        assert lines[0].startswith('protocol,depth,t_opt_over_t2star,chi_peak_per_k')
        assert len(lines) == 3
        assert 'G_rate 2.3us' in proc.stdout
        assert proc.stderr == ''     # no progress bar when stderr is not a terminal

    def test_progress_forced(self):
        proc = run_cli('summary', '--depths', '1', '--grid', '1.0', '--restarts', '1',
                       '--jobs', '1', '--progress')
        assert proc.returncode == 0, proc.stderr
        assert 'optimising [' in proc.stderr and '1/1' in proc.stderr


class TestContinuous:
    """`summary --continuous`: the continuous optimum over t beside the grid values."""

    def test_continuous_columns(self, tmp_path_factory):
        rows, _ = _cli_json(tmp_path_factory, 'cont', 'summary', '--depths', '2', '--continuous')
        ram, d2 = rows[0], _row(rows, 2)
        assert ram['g_rate_2p3us_continuous'] == 1.0
        # Sec. Ramsey Benchmark: the Ramsey rate optimum lies below T2* (0.75 on the grid)
        assert 0.7 < ram['t_rate_opt_2p3us_continuous_over_t2star'] < 0.9
        assert ram['t_rate_opt_2p3us_over_t2star'] == 0.75
        for name in ('2p3us', '100us'):
            np.testing.assert_allclose(d2[f'g_rate_{name}_continuous'], d2[f'g_rate_{name}'],
                                       atol=0.01)


#: Table robustness: protocol/depth -> (T2*-10%, T2*+10%, ampl 1%, bandwidth [MHz]).
PAPER_ROBUSTNESS = {1: (0.895, 1.095, 1.000, 0.167), 3: (0.896, 1.096, 1.000, 0.154),
                    5: (0.897, 1.095, 0.999, 0.151), 10: (0.900, 1.093, 0.999, 0.152)}


@pytest.fixture(scope='module')
def robustness(tmp_path_factory):
    pytest.importorskip('nv_core.analysis')
    rows, _ = _cli_json(tmp_path_factory, 'rob', 'robustness', '--sets', '1')
    return rows


class TestRobustness:
    """Table robustness through nv_core.analysis.robustness_row (one angle set per row)."""

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in PAPER_ROBUSTNESS])
    def test_row(self, robustness, depth):
        minus, plus, ampl1, bandwidth = PAPER_ROBUSTNESS[depth]
        r = next(r for r in robustness if r['depth'] == depth)
        assert r['protocol'] == ('ramsey' if depth == 1 else 'qsp')
        np.testing.assert_allclose(r['t2star_minus_10'], minus, atol=0.002)
        np.testing.assert_allclose(r['t2star_plus_10'], plus, atol=0.002)
        np.testing.assert_allclose(r['amplitude_1pct'], ampl1, atol=0.002)
        # "amplitude errors of +-5 % cost at most 3 % of the response"
        assert r['amplitude_5pct'] >= 0.97
        np.testing.assert_allclose(r['bandwidth_mhz'], bandwidth, atol=0.005)


class TestOverhead:
    """The overhead table and the rate table (t_p = 0 and 50 ns) for d = 3, 5."""

    @pytest.mark.parametrize('ratio', [pytest.param(r, id=f'ovh={r}') for r in PAPER_OVERHEAD])
    def test_overhead_rows(self, overhead, ratio):
        for depth, expected in PAPER_OVERHEAD[ratio].items():
            r = next(r for r in overhead if r['table'] == 'overhead'
                     and r['t_ovh_over_t2star'] == ratio and r['depth'] == depth)
            np.testing.assert_allclose(r['g_rate'], expected, atol=0.01)

    @pytest.mark.parametrize('t_p', [pytest.param(t, id=f't_p={t * 1e9:g}ns')
                                     for t in PAPER_RATES])
    def test_rate_rows(self, overhead, t_p):
        for depth, expected in PAPER_RATES[t_p].items():
            r = next(r for r in overhead if r['table'] == 'rates' and r['t_p_s'] == t_p
                     and r['depth'] == depth)
            np.testing.assert_allclose(r['g_rate'], expected, atol=0.01)


class TestEvaluate:
    """`evaluate` prints exactly {"z": [...], "dz_dT_per_k": [...]}."""

    PROGRAM = qsp([[0.1, 1.2, -0.4], [0.3, -0.9, 2.0], [1.0, 1.57, 0.2]], 1.0e-6)

    def _expected(self, temps):
        r = response(self.PROGRAM, np.array(temps))
        return {'z': r.z.tolist(), 'dz_dT_per_k': r.dz_dt_per_k.tolist()}

    def test_output_from_file(self, tmp_path):
        path = tmp_path / 'p.json'
        path.write_text(self.PROGRAM.to_json(), encoding='utf-8')
        proc = run_cli('evaluate', '--program', str(path), '--temperatures', '304.5,305,305.5')
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        assert list(out) == ['z', 'dz_dT_per_k']
        assert proc.stdout.count('\n') == 1
        np.testing.assert_allclose(out['z'], self._expected([304.5, 305, 305.5])['z'],
                                   rtol=1e-14)
        np.testing.assert_allclose(out['dz_dT_per_k'],
                                   self._expected([304.5, 305, 305.5])['dz_dT_per_k'],
                                   rtol=1e-14)

    def test_output_from_stdin(self):
        proc = run_cli('evaluate', '--program', '-', '--temperatures', '305',
                       stdin=self.PROGRAM.to_json())
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        np.testing.assert_allclose(out['z'], self._expected([305.0])['z'], rtol=1e-14)

    def test_evaluate_program_function(self):
        out = paper.evaluate_program(self.PROGRAM, [305.0, 306.0])
        assert out == self._expected([305.0, 306.0])


class TestEvaluateErrors:
    """Bad input: one line on stderr, exit code 2."""

    @pytest.mark.parametrize('text, match', [
        pytest.param('{"protocol": "qsp", "tau_s": 1e-6, "euler_rad": [[0, 0, 0]]}',
                     'depth', id='depth-0'),
        pytest.param('{"protocol": "qsp", "tau_s": -1e-6, "euler_rad": [[0,0,0],[0,0,0]]}',
                     'tau_s', id='tau-negative'),
        pytest.param('{"protocol": "laser", "tau_s": 1e-6, "euler_rad": [[0,0,0],[0,0,0]]}',
                     'protocol', id='protocol'),
        pytest.param('{"protocol": "qsp", "tau_s": 1e-6}', 'euler_rad', id='missing'),
        pytest.param('{"protocol": ', 'invalid JSON', id='invalid-json'),
    ])
    def test_malformed_program(self, text, match):
        proc = run_cli('evaluate', '--program', '-', '--temperatures', '305', stdin=text)
        assert proc.returncode == 2
        assert proc.stdout == ''
        assert proc.stderr.count('\n') == 1 and match in proc.stderr

    def test_missing_file(self, tmp_path):
        proc = run_cli('evaluate', '--program', str(tmp_path / 'none.json'),
                       '--temperatures', '305')
        assert proc.returncode == 2 and proc.stderr.count('\n') == 1

    def test_bad_temperatures(self):
        proc = run_cli('evaluate', '--program', '-', '--temperatures', '305,abc',
                       stdin=TestEvaluate.PROGRAM.to_json())
        assert proc.returncode == 2 and 'temperatures' in proc.stderr


class TestSmallCommands:
    """figure, angles and reliability on small inputs."""

    def test_figure(self, tmp_path):
        pytest.importorskip('matplotlib')
        out = tmp_path / 'fig.png'
        proc = run_cli('figure', '--depths', '1,2', '--grid', '0.5:2:0.5', '--restarts', '2',
                       '--out', str(out), '--json', str(tmp_path / 'fig.json'))
        assert proc.returncode == 0, proc.stderr
        assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        rows = json.loads((tmp_path / 'fig.json').read_text(encoding='utf-8'))
        assert len(rows) == 3 * 4

    def test_angles(self, tmp_path):
        out = tmp_path / 'angles.json'
        proc = run_cli('angles', '--depths', '1,2', '--grid', '1.0,1.5', '--restarts', '2',
                       '--out', str(out))
        assert proc.returncode == 0, proc.stderr
        table = control.AngleTable.load(out)
        assert sorted((e.depth, e.t_over_t2star) for e in table.entries) == [
            (1, 1.0), (1, 1.5), (2, 1.0), (2, 1.5)]

    def test_reliability(self):
        rows = paper.reliability_table(cases=((3, 2.0, 10),), jobs=1)
        assert [r['bounds'] for r in rows] == ['box', 'periodic']
        for r in rows:
            np.testing.assert_allclose(r['best_fisher'], 143.6109, rtol=1e-5)
            np.testing.assert_allclose(r['de_ratio'], 1.0, atol=2e-5)
        assert rows[1]['fraction_within_1e-4'] >= 0.9


class TestWorkers:
    """Pure, seeded workers: results do not depend on the number of jobs."""

    def test_jobs_do_not_change_results(self):
        tasks = [paper.PointTask(depth=2, t_over_t2star=t, restarts=2) for t in (1.0, 1.5)]
        one = paper.run_tasks(paper.optimize_point, tasks, jobs=1)
        two = paper.run_tasks(paper.optimize_point, tasks, jobs=2)
        for a, b in zip(one, two):
            np.testing.assert_array_equal(a.angles_rad, b.angles_rad)

    def test_point_seed_depends_on_the_point_only(self):
        a = paper.point_rng(0, 3, 2.0).uniform(size=3)
        b = paper.point_rng(0, 3, 2.0).uniform(size=3)
        c = paper.point_rng(0, 3, 2.5).uniform(size=3)
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)

    def test_study_caches_points(self):
        study = paper.Study(restarts=1, jobs=1)
        first = study.qsp([1], [1.0])[1][0]
        assert study.qsp([1], [1.0])[1][0] is first


class TestParsing:
    """Grid and depth options."""

    @pytest.mark.parametrize('text, expected', [
        pytest.param('paper', control.PAPER_GRID_T_OVER_T2STAR, id='paper'),
        pytest.param('0.25:1:0.25', (0.25, 0.5, 0.75, 1.0), id='range'),
        pytest.param('2,1,1.5', (1.0, 1.5, 2.0), id='list'),
    ])
    def test_grid(self, text, expected):
        assert paper.parse_grid(text) == tuple(expected)

    def test_depths(self):
        assert paper.parse_depths('3,1,2') == (1, 2, 3)

    def test_progress_bar_off_without_tty(self):
        buf = io.StringIO()
        with paper.Progress(3, 'x', stream=buf) as bar:
            bar.update(3)
        assert buf.getvalue() == ''

    def test_progress_bar_forced(self):
        buf = io.StringIO()
        with paper.Progress(2, 'x', stream=buf, enabled=True) as bar:
            bar.update(2)
        assert '2/2' in buf.getvalue() and buf.getvalue().endswith('\n')


class TestOptionErrors:
    """Malformed options, each in its own test."""

    @pytest.mark.parametrize('text', [pytest.param(t, id=t) for t in (
        '1:0.5:0.1', '0:1:0', 'a,b', '', '-1,2', 'nan')])
    def test_bad_grid(self, text):
        with pytest.raises(OptionError, match='grid'):
            paper.parse_grid(text)

    @pytest.mark.parametrize('text', [pytest.param(t, id=t) for t in ('0,1', 'x', '')])
    def test_bad_depths(self, text):
        with pytest.raises(OptionError, match='depths'):
            paper.parse_depths(text)

    def test_bad_bounds_of_a_study(self):
        with pytest.raises(OptionError, match='bounds'):
            paper.Study(bounds='torus')

    def test_bad_restarts_of_a_study(self):
        with pytest.raises(OptionError, match='restarts'):
            paper.Study(restarts=0)

    def test_cli_bad_grid_exit_code(self):
        proc = run_cli('summary', '--grid', '1:0:1')
        assert proc.returncode == 2 and 'grid' in proc.stderr

    def test_cli_unknown_subcommand(self):
        proc = run_cli('tables')
        assert proc.returncode == 2

    def test_cli_bad_cases(self):
        proc = run_cli('reliability', '--cases', '3:2.0')
        assert proc.returncode == 2 and 'cases' in proc.stderr


class TestMechanism:
    """The paper's physics checks, each at the paper's precision (`mechanism` subcommand)."""

    @pytest.fixture(scope='class')
    def rows(self):
        study = paper.Study(restarts=6, seed=0, jobs=1)
        return {r['quantity']: r for r in paper.mechanism_table(study)}

    @pytest.mark.parametrize('quantity, tol', [
        pytest.param('d=2 t=1.5T2*: numerical optimum chi', 1e-3, id='d2-numeric'),
        pytest.param('d=2 t=1.5T2*: closed form chi (T2*)', 5e-4, id='d2-closed'),
        pytest.param('Ramsey t=T2*: chi', 5e-3, id='ramsey'),
        pytest.param('spin echo t=T2*: chi', 5e-5, id='echo'),
        pytest.param('Ramsey / spin echo', 50.0, id='echo-ratio'),
        pytest.param('d=10 t=1T2*: t_eff', 0.01, id='teff-1'),
        pytest.param('d=10 t=3T2*: t_eff', 0.01, id='teff-3'),
        pytest.param('d=10 t=5T2*: t_eff', 0.01, id='teff-5'),
        pytest.param('d=10 t=10T2*: t_eff', 0.01, id='teff-10'),
        pytest.param('Ramsey t=T2*: F / free-evolution bound', 1e-4, id='bound'),
        pytest.param('Ramsey t=T2*/2: (F/t) / (kappa^2 / 2 gamma)', 1e-3, id='one-over-e'),
    ])
    def test_against_the_paper(self, rows, quantity, tol):
        row = rows[quantity]
        assert abs(row['value'] - row['paper']) <= tol, row

    @pytest.mark.parametrize('t_over', [1, 3, 5, 10])
    def test_states_near_the_pole(self, rows, t_over):
        row = rows[f'd=10 t={t_over}T2*: states near the pole (of 11)']
        assert row['value'] == row['paper']

    def test_closed_form_with_t2_of_t_matches_the_optimum(self, rows):
        # DESIGN.md: with T2(305 K) in Eq. d2-closed the gap to the numerical optimum is ~4e-5.
        closed = rows['d=2 t=1.5T2*: closed form chi (T2(305 K))']['value']
        numeric = rows['d=2 t=1.5T2*: numerical optimum chi']['value']
        assert abs(closed / numeric - 1.0) < 4e-5

    def test_refocusing_removes_the_signal(self, rows):
        echo = rows['spin echo t=T2*: chi']['value']
        for n_pi in (2, 4, 8):
            np.testing.assert_allclose(rows[f'CPMG-{n_pi} t=T2*: chi']['value'], echo,
                                       rtol=1e-9)
        assert rows['spin echo, rates frozen: chi']['value'] < 1e-15

    def test_cli_prints_the_table(self):
        proc = run_cli('mechanism', '--restarts', '2', '--json', '-')
        assert proc.returncode == 0, proc.stderr
        assert 'states near the pole' in proc.stdout
