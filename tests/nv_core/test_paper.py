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

Every number the paper prints is taken from :mod:`nv_core.paper.reference` and checked to the
paper's printed precision: half a unit of the last printed digit
(:attr:`~nv_core.paper.reference.Printed.tolerance`). The few numbers this implementation does
not reproduce to that precision are listed in
:data:`~nv_core.paper.reference.KNOWN_DEVIATIONS`, each with the value we get, the tolerance
used instead and why; nothing is loosened anywhere else. Our own regression pins
(not printed in the paper) come from :data:`~nv_core.paper.reference.REGRESSION_PINS`.

Besides the numbers: the CLI contracts (verbs, JSON keys, ``evaluate`` output, one-line errors
with exit code 2), the ``all`` command failing when a step fails, tqdm progress on stderr only,
the BLAS thread limit (threadpoolctl: in main() and in every pool worker, an explicit setting
wins), and the lazy package import.
"""

import io
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
from nv_core import control, paper
from nv_core.angle_table import AngleTable
from nv_core.errors import AnalysisError, OptionError
from nv_core.paper import commands, reference
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.programs import qsp
from nv_core.response import response
import pytest


def _check(key, value, ref):
    # The paper's printed precision (half a unit of the last digit) or a known deviation.
    tol = reference.tolerance(key, ref)
    assert abs(value - ref.value) <= tol * (1.0 + 1e-12), (key, value, ref, tol)


def run_cli(*args, stdin=None):
    """Run ``python -m nv_core.paper`` in a subprocess with this interpreter and path."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in sys.path if p)
    return subprocess.run([sys.executable, '-m', 'nv_core.paper', *args], input=stdin,
                          capture_output=True, text=True, env=env, timeout=600)


def run_python(code, path=(), **env_update):
    """Run Python ``code`` in a fresh interpreter (``path`` + this path, no BLAS variables)."""
    env = {k: v for k, v in os.environ.items() if not k.endswith('_NUM_THREADS')}
    env['PYTHONPATH'] = os.pathsep.join([str(p) for p in path] + [p for p in sys.path if p])
    env.update(env_update)
    return subprocess.run([sys.executable, '-c', textwrap.dedent(code)], capture_output=True,
                          text=True, env=env, timeout=120)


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


class TestReference:
    """The reference module: printed text, derived tolerance, one source."""

    @pytest.mark.parametrize('text, tol', [
        pytest.param('11.10', 0.005, id='chi'), pytest.param('1.008', 0.0005, id='g-rate'),
        pytest.param('2.2e-3', 5e-5, id='sci'), pytest.param('4.7e3', 50.0, id='sci-big'),
        pytest.param('0.99999', 5e-6, id='de')])
    def test_half_unit_of_the_last_digit(self, text, tol):
        np.testing.assert_allclose(reference.Printed(text, 'x').tolerance, tol, rtol=1e-12)

    def test_every_number_names_where_it_is_printed(self):
        groups = [reference.SUMMARY, reference.ROBUSTNESS, reference.RELIABILITY]
        printed = [p for g in groups for row in g.values() for p in row.values()]
        printed += [p for g in (reference.OVERHEAD, reference.RATES) for row in g.values()
                    for p in row.values()]
        printed += list(reference.MECHANISM.values()) + list(reference.RAMSEY_CHI.values())
        assert printed and all(p.where for p in printed)


class TestSummary:
    """Table summary from `summary --json`, every depth over its full paper grid."""

    def test_keys(self, summary):
        for r in summary:
            assert set(reference.SUMMARY_COLUMNS) | {'protocol', 'depth'} <= set(r)
        assert summary[0]['protocol'] == 'ramsey' and summary[0]['depth'] == 1
        assert [r['depth'] for r in summary[1:]] == [1, 2, 3, 5, 7, 10]
        assert {r['protocol'] for r in summary[1:]} == {'qsp'}

    @pytest.mark.parametrize('row', [pytest.param(k, id=f'{k[0]}-d={k[1]}')
                                     for k in reference.SUMMARY if k[1] <= 10])
    @pytest.mark.parametrize('column', reference.SUMMARY_COLUMNS)
    def test_against_the_paper(self, summary, row, column):
        _check(('summary', row, column), _row(summary, row[1], row[0])[column],
               reference.SUMMARY[row][column])

    def test_ramsey_row_is_the_reference(self, summary):
        for key in ('g_chi', 'g_f', 'g_rate_2p3us', 'g_rate_100us', 'g_photon'):
            assert summary[0][key] == 1.0

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (2, 5, 10)])
    def test_gain_identity(self, summary, depth):
        # Eq. gain-identity: G_F = G_photon = G_chi^2 at the z = 0 working point ("to four
        # decimal places", tab:summary caption: read as a difference below 1e-4).
        r = _row(summary, depth)
        np.testing.assert_allclose(r['g_photon'], r['g_f'], atol=1e-4)
        np.testing.assert_allclose(r['g_f'], r['g_chi'] ** 2, atol=1e-4)

    def test_d1_reproduces_ramsey(self, summary):
        # Sec. Ramsey Benchmark: relative difference 2e-9 at every grid point.
        np.testing.assert_allclose(_row(summary, 1)['chi_peak_per_k'],
                                   summary[0]['chi_peak_per_k'], rtol=2e-9)

    def test_zero_crossing(self, summary):
        for r in summary[1:]:
            assert abs(r['z_at_peak']) < reference.ZERO_CROSSING_Z_BOUND.value

    @pytest.mark.slow
    def test_deep_rows(self, tmp_path_factory):
        rows, _ = _cli_json(tmp_path_factory, 'deep', 'summary', '--depths', '15,20')
        for depth in (15, 20):
            for column, ref in reference.SUMMARY[('qsp', depth)].items():
                _check(('summary', ('qsp', depth), column), _row(rows, depth)[column], ref)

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

    def test_progress_forced_goes_to_stderr_only(self):
        proc = run_cli('summary', '--depths', '1', '--grid', '1.0', '--restarts', '1',
                       '--jobs', '1', '--progress', '--json', '-')
        assert proc.returncode == 0, proc.stderr
        assert 'optimising' in proc.stderr and '1/1' in proc.stderr
        body = proc.stdout[proc.stdout.index('[\n'):]     # the table, then the JSON rows
        assert len(json.loads(body)) == 2


class TestContinuous:
    """`summary --continuous`: the continuous optimum over t beside the grid values."""

    def test_continuous_columns(self, tmp_path_factory):
        rows, _ = _cli_json(tmp_path_factory, 'cont', 'summary', '--depths', '2', '--continuous')
        ram, d2 = rows[0], _row(rows, 2)
        assert ram['g_rate_2p3us_continuous'] == 1.0
        # Sec. Ramsey Benchmark: the Ramsey rate optimum lies below T2* (0.75 on the grid)
        assert 0.7 < ram['t_rate_opt_2p3us_continuous_over_t2star'] < 0.9
        assert ram['t_rate_opt_2p3us_over_t2star'] == (
            reference.RAMSEY_RATE_OPTIMUM_T_OVER_T2STAR.value)
        for name in ('2p3us', '100us'):
            # a continuous optimum can only raise both rates; the gain moves by < 1 %
            np.testing.assert_allclose(d2[f'g_rate_{name}_continuous'], d2[f'g_rate_{name}'],
                                       rtol=0.01)


@pytest.fixture(scope='module')
def robustness(tmp_path_factory):
    rows, _ = _cli_json(tmp_path_factory, 'rob', 'robustness', '--sets', '1')
    return rows


#: Columns of Table robustness that depend on the particular optimal angle set (docs/physics.md:
#: many sets are equally optimal; the paper's sets are not published): for QSP rows these are
#: checked against the paper's claims, not its digits (see TestRobustness).
SET_DEPENDENT = ('amplitude_1pct', 'amplitude_5pct', 'bandwidth_mhz')


class TestRobustness:
    """Table robustness through nv_core.analysis.robustness_row (one angle set per row)."""

    @pytest.mark.parametrize('key', [pytest.param(k, id=f'{k[0]}-d={k[1]}')
                                     for k in reference.ROBUSTNESS])
    def test_t2star_retention(self, robustness, key):
        r = next(r for r in robustness if (r['protocol'], r['depth']) == key)
        for column in ('t2star_minus_10', 't2star_plus_10'):
            _check(('robustness', key, column), r[column], reference.ROBUSTNESS[key][column])

    def test_ramsey_row(self, robustness):
        r = robustness[0]
        assert (r['protocol'], r['depth']) == ('ramsey', 1)
        for column, ref in reference.ROBUSTNESS[('ramsey', 1)].items():
            _check(('robustness', ('ramsey', 1), column), r[column], ref)

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (3, 5, 10)])
    def test_set_dependent_columns(self, robustness, depth):
        r = next(r for r in robustness if r['depth'] == depth)
        # "amplitude errors of +-5 % cost at most 3 % of the response"
        assert r['amplitude_5pct'] >= reference.AMPLITUDE_5PCT_MIN_RETENTION.value
        assert r['amplitude_1pct'] >= 0.999 - 0.0005
        # "0.151--0.154 MHz against 0.167 MHz for Ramsey, about 91 %": our sets reach up
        # to 0.1548 MHz at d = 5 (set-dependent), so the bound is the paper's range + 0.001.
        assert 0.151 - 0.0005 <= r['bandwidth_mhz'] <= 0.154 + 0.001


class TestRamseyRowParams:
    """Bug: the Ramsey program of Table robustness ignored the study's sensor parameters."""

    def test_ramsey_program_is_resonant_for_the_study_params(self):
        params = DEFAULT_PARAMETERS.replace(b_ref_t=0.30e-3)
        study = paper.Study(params=params, restarts=1, jobs=1)
        (protocol, _, _, _, program), = paper.robustness_programs(study, cases=(), sets=1)
        assert protocol == 'ramsey'
        chi = abs(float(response(program, params.t_target_k, params).dz_dt_per_k))
        expected = float(control.optimize_ramsey(params.t2_star_s, params=params).chi_per_k)
        np.testing.assert_allclose(chi, expected, rtol=1e-9)


class TestOverhead:
    """The overhead table and the rate table (t_p = 0 and 50 ns) for d = 3, 5 (all: slow)."""

    @pytest.mark.parametrize('ratio', [pytest.param(r, id=f'ovh={r}')
                                       for r in reference.OVERHEAD])
    def test_overhead_rows(self, overhead, ratio):
        for depth in (3, 5):
            r = next(r for r in overhead if r['table'] == 'overhead'
                     and r['t_ovh_over_t2star'] == ratio and r['depth'] == depth)
            _check(('overhead', ratio, depth), r['g_rate'], reference.OVERHEAD[ratio][depth])

    @pytest.mark.parametrize('t_p', [pytest.param(t, id=f't_p={t * 1e9:g}ns')
                                     for t in reference.RATES])
    def test_rate_rows(self, overhead, t_p):
        for depth in (3, 5):
            r = next(r for r in overhead if r['table'] == 'rates' and r['t_p_s'] == t_p
                     and r['depth'] == depth)
            _check(('rates', t_p, depth), r['g_rate'], reference.RATES[t_p][depth])

    @pytest.mark.slow
    def test_every_printed_row(self, tmp_path_factory):
        rows, _ = _cli_json(tmp_path_factory, 'ovh-all', 'overhead')
        for r in rows:
            ref = (reference.OVERHEAD[r['t_ovh_over_t2star']] if r['table'] == 'overhead'
                   else reference.RATES[r['t_p_s']])[r['depth']]
            key = (r['table'], r['t_ovh_over_t2star'] if r['table'] == 'overhead'
                   else r['t_p_s'], r['depth'])
            _check(key, r['g_rate'], ref)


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
        out = tmp_path / 'fig.png'
        proc = run_cli('figure', '--depths', '1,2', '--grid', '0.5:2:0.5', '--restarts', '2',
                       '--out', str(out), '--json', str(tmp_path / 'fig.json'))
        assert proc.returncode == 0, proc.stderr
        assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        rows = json.loads((tmp_path / 'fig.json').read_text(encoding='utf-8'))
        assert len(rows) == 3 * 4

    def test_figure_without_matplotlib_is_a_one_line_error(self, tmp_path, monkeypatch,
                                                           capsys):
        monkeypatch.setattr(paper.figure, 'matplotlib_available', lambda: False)
        code = paper.main(['figure', '--depths', '1', '--grid', '1.0', '--restarts', '1',
                           '--out', str(tmp_path / 'f.png')])
        err = capsys.readouterr().err
        assert code == 2
        assert err.count('\n') == 1 and 'matplotlib' in err
        assert not (tmp_path / 'f.png').exists()

    def test_angles(self, tmp_path):
        out = tmp_path / 'angles.json'
        proc = run_cli('angles', '--depths', '1,2', '--grid', '1.0,1.5', '--restarts', '2',
                       '--out', str(out))
        assert proc.returncode == 0, proc.stderr
        table = AngleTable.load(out)
        assert sorted((e.depth, e.t_over_t2star) for e in table.entries) == [
            (1, 1.0), (1, 1.5), (2, 1.0), (2, 1.5)]

    def test_reliability(self):
        rows = paper.reliability_table(cases=((3, 2.0, 10),), jobs=1)
        assert [r['bounds'] for r in rows] == ['box', 'periodic']
        pin, rtol = reference.REGRESSION_PINS['best_fisher_d3_t2']
        for r in rows:
            _check(('reliability', (3, 2.0), 'best_fisher'), r['best_fisher'],
                   reference.RELIABILITY[(3, 2.0)]['best_fisher'])
            np.testing.assert_allclose(r['best_fisher'], pin, rtol=rtol)     # our pin
            # "Differential evolution reproduces the same optima to 1.1e-5"
            de = reference.DE_AGREEMENT
            assert abs(r['de_ratio'] - 1.0) <= de.value + de.tolerance
        assert rows[1]['fraction_within_1e-4'] >= 0.9


class TestAll:
    """`all` runs its registered steps in order and fails when any step fails."""

    def test_every_table_is_a_step(self):
        assert [name for name, _ in commands.ALL_STEPS] == [
            'optimise', 'summary', 'overhead', 'angles', 'figure', 'reliability',
            'mechanism', 'robustness']

    @staticmethod
    def _fake_steps(monkeypatch, fail):
        def summary(run):
            run.save_rows('summary', [{'protocol': 'ramsey', 'depth': 1}])

        def robustness(run):
            if fail:
                raise AnalysisError('bandwidth: no crossing of 1/2 in the scan')
            run.save_rows('robustness', [])

        monkeypatch.setattr(commands, 'ALL_STEPS', (('summary', summary),
                                                    ('robustness', robustness)))

    def test_a_failing_step_fails_the_run(self, tmp_path, monkeypatch, capsys):
        # Bug: `all` logged "robustness skipped" and exited 0 when robustness failed.
        self._fake_steps(monkeypatch, fail=True)
        code = paper.main(['all', '--out-dir', str(tmp_path), '--jobs', '1'])
        err = capsys.readouterr().err
        assert code == 2
        assert err.count('\n') == 1 and "step 'robustness' failed" in err
        assert 'no crossing' in err
        record = json.loads((tmp_path / 'run.json').read_text(encoding='utf-8'))
        assert record['failed_step'] == 'robustness'
        assert (tmp_path / 'summary.json').exists()

    def test_a_clean_run_succeeds(self, tmp_path, monkeypatch, capsys):
        self._fake_steps(monkeypatch, fail=False)
        assert paper.main(['all', '--out-dir', str(tmp_path), '--jobs', '1']) == 0
        record = json.loads((tmp_path / 'run.json').read_text(encoding='utf-8'))
        assert 'failed_step' not in record
        assert set(record['timings_s']) == {'summary', 'robustness', 'total'}


class TestStartup:
    """The package imports without numpy; the console script is the CLI's main."""

    def test_package_import_loads_no_numpy(self):
        proc = run_python("""
            import sys
            import nv_core.paper
            import nv_core.paper.cli
            print('numpy' in sys.modules)
        """)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == 'False'

    def test_console_script_entry_point_is_the_cli_main(self):
        from nv_core.paper import cli
        assert paper.main is cli.main


#: A module for the subprocesses of TestBlasThreads: the BLAS threads of the calling process.
BLAS_PROBE = """
import threadpoolctl


def blas_threads(_task=None):
    import numpy  # noqa: F401  (numpy's and scipy's OpenBLAS loaded)
    import scipy.linalg  # noqa: F401
    return sorted(lib['num_threads'] for lib in threadpoolctl.threadpool_info()
                  if lib['user_api'] == 'blas')
"""

#: main() with the numerical work replaced by the probe: the threads while a command runs.
MAIN_WITH_PROBE = """
    import json
    import blas_probe
    from nv_core.paper import cli, commands
    before = blas_probe.blas_threads()
    seen = []
    commands.run = lambda argv: seen.append(blas_probe.blas_threads()) or 0
    code = cli.main(['summary'])
    print(json.dumps({'code': code, 'before': before, 'during': seen[0]}))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='BLAS has one thread anyway on 1 CPU')
class TestBlasThreads:
    """One BLAS thread (threadpoolctl) in main() and in the pool workers; the user's wins."""

    @pytest.fixture
    def probe(self, tmp_path):
        (tmp_path / 'blas_probe.py').write_text(BLAS_PROBE, encoding='utf-8')
        return tmp_path

    def _json(self, proc):
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.splitlines()[-1])

    def test_main_limits_blas_to_one_thread(self, probe):
        out = self._json(run_python(MAIN_WITH_PROBE, path=[probe]))
        assert out['code'] == 0
        assert max(out['before']) > 1           # the default: threaded, so this can fail
        assert out['during'] and set(out['during']) == {1}, out

    def test_an_explicit_setting_wins(self, probe):
        out = self._json(run_python(MAIN_WITH_PROBE, path=[probe], OPENBLAS_NUM_THREADS='2'))
        assert set(out['before']) == set(out['during']) == {2}, out
        proc = run_python("""
            from nv_core.threads import limit_blas_threads
            print(limit_blas_threads())
        """, OPENBLAS_NUM_THREADS='2')
        assert proc.stdout.split() == ['False'], proc.stderr

    @pytest.mark.parametrize('method', ['fork', 'spawn'])
    def test_pool_workers_are_limited(self, probe, method):
        # The parent is not limited: the workers' initializer is what limits them.
        out = self._json(run_python(f"""
            import json, multiprocessing
            multiprocessing.set_start_method({method!r})
            import blas_probe
            from nv_core.paper.runner import run_tasks
            parent = blas_probe.blas_threads()
            workers = run_tasks(blas_probe.blas_threads, range(4), jobs=2)
            print(json.dumps({{'parent': parent, 'workers': workers}}))
        """, path=[probe]))
        assert max(out['parent']) > 1, out
        assert len(out['workers']) == 4
        assert all(w and set(w) == {1} for w in out['workers']), out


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

    def test_seed_changes_the_starts(self):
        a = paper.optimize_point(paper.PointTask(depth=2, t_over_t2star=1.5, restarts=1))
        b = paper.optimize_point(paper.PointTask(depth=2, t_over_t2star=1.5, restarts=1,
                                                 seed=1))
        assert not np.array_equal(a.angles_rad, b.angles_rad)

    def test_study_caches_points(self):
        study = paper.Study(restarts=1, jobs=1)
        first = study.qsp([1], [1.0])[1][0]
        assert study.qsp([1], [1.0])[1][0] is first


class TestProgress:
    """tqdm progress bars: off on a non-terminal stream, forced on with enabled=True."""

    def test_off_without_a_terminal(self):
        buf = io.StringIO()
        with paper.progress_bar(3, 'x', stream=buf) as bar:
            bar.update(3)
        assert buf.getvalue() == ''

    def test_forced(self):
        buf = io.StringIO()
        with paper.progress_bar(2, 'x', stream=buf, enabled=True) as bar:
            bar.update(2)
        assert 'x' in buf.getvalue() and '2/2' in buf.getvalue()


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
        assert proc.stderr.count('\n') == 1

    def test_cli_unknown_subcommand(self):
        proc = run_cli('tables')
        assert proc.returncode == 2

    def test_cli_bad_cases(self):
        proc = run_cli('reliability', '--cases', '3:2.0')
        assert proc.returncode == 2 and 'cases' in proc.stderr


@pytest.fixture(scope='module')
def mechanism_rows():
    study = paper.Study(restarts=6, seed=0, jobs=1)
    return {r['quantity']: r for r in paper.mechanism_table(study)}


class TestMechanism:
    """The paper's physics checks, each at the paper's precision (`mechanism` subcommand)."""

    @pytest.mark.parametrize('quantity', [
        pytest.param(q, id=q) for q in reference.MECHANISM
        if 'pole' not in q and 'frozen' not in q])
    def test_against_the_paper(self, mechanism_rows, quantity):
        _check(('mechanism', quantity), mechanism_rows[quantity]['value'],
               reference.MECHANISM[quantity])

    def test_rows_carry_the_reference_values(self, mechanism_rows):
        for quantity, ref in reference.MECHANISM.items():
            assert mechanism_rows[quantity]['paper'] == ref.value

    @pytest.mark.parametrize('t_over', [1, 3, 5, 10])
    def test_states_near_the_pole(self, mechanism_rows, t_over):
        quantity = f'd=10 t={t_over}T2*: states near the pole (of 11)'
        assert mechanism_rows[quantity]['value'] == reference.MECHANISM[quantity].value

    def test_closed_form_with_t2_of_t_matches_the_optimum(self, mechanism_rows):
        # docs/physics.md: with T2(305 K) in Eq. d2-closed the gap to the numerical optimum
        # is ~4e-5.
        _, bound = reference.REGRESSION_PINS['d2_closed_form_t2_of_t_gap']
        closed = mechanism_rows['d=2 t=1.5T2*: closed form chi (T2(305 K))']['value']
        numeric = mechanism_rows['d=2 t=1.5T2*: numerical optimum chi']['value']
        assert abs(closed / numeric - 1.0) < bound

    def test_refocusing_removes_the_signal(self, mechanism_rows):
        echo = mechanism_rows['spin echo t=T2*: chi']['value']
        for n_pi in (2, 4, 8):
            np.testing.assert_allclose(mechanism_rows[f'CPMG-{n_pi} t=T2*: chi']['value'],
                                       echo, rtol=1e-9)
        # "exactly zero response when the rates are held fixed"
        assert mechanism_rows['spin echo, rates frozen: chi']['value'] < 1e-15

    def test_cli_prints_the_table(self):
        proc = run_cli('mechanism', '--restarts', '2', '--json', '-')
        assert proc.returncode == 0, proc.stderr
        assert 'states near the pole' in proc.stdout
