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
Tests of the duty-cycle-aware choice ``auto`` (nv_core.library.choose_protocol) and its command.

The paper's result: d = 3 at t_ovh = 2.3 us with t_p = 50 ns (G_rate 1.051), a deep sequence
at 100 us (1.508 for d = 10, 1.530 for d = 20), Ramsey at zero overhead, the per-shot gain
under a 1 ms dose floor; every paper-grid gain of the comparison is checked against the
paper's tables to half a unit of the printed digit (reference.py). The continuous optimum over
t is checked against the rate its program actually reaches. The command prints the same
choice as JSON; a bad input gives one line on stderr and exit code 2.
"""

import ast
import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import nv_core
from nv_core import control, library
from nv_core.angle_table import load_default_angle_table
from nv_core.errors import FieldError, OptionError, ProgramError
from nv_core.information import fisher_binary
from nv_core.paper import reference
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.programs import PROGRAM_FIELDS, PulseProgram
from nv_core.response import response
import pytest

T2STAR = DEFAULT_PARAMETERS.t2_star_s
T_P_S = 50e-9
SOURCE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(nv_core.__file__)))


@pytest.fixture(scope='module')
def choices():
    """Return the continuous choices at the paper's three overheads (t_p = 50 ns), once."""
    return {ovh: library.choose_protocol(ovh, T_P_S) for ovh in (2.3e-6, 100e-6, 0.0)}


def _rate_of(program):
    res = response(program, program.operating_temperature_k)
    return float(fisher_binary(res.z, res.dz_dt_per_k)) / program.cycle_time_s


def _check_paper_grid_gains(choice, column, table_key):
    """Every compared depth's paper-grid gain against Table summary's G_rate column."""
    for cand in choice.candidates[1:]:
        printed = reference.SUMMARY[('qsp', cand.depth)][column]
        tol = reference.tolerance(table_key(cand.depth), printed)
        assert abs(cand.gain_rate_over_ramsey_paper_grid - printed.value) <= tol, cand


class TestPaperResult:
    """auto reproduces the paper's choice and gains."""

    def test_shallow_at_nominal_overhead(self, choices):
        choice = choices[2.3e-6]
        assert (choice.protocol, choice.depth) == ('qsp', 3)
        assert reference.SUMMARY[('qsp', 3)]['g_rate_2p3us'].matches(
            choice.gain_rate_over_ramsey_paper_grid)                    # 1.051
        assert reference.RATES[T_P_S][3].matches(choice.gain_rate_over_ramsey_paper_grid)
        _check_paper_grid_gains(choice, 'g_rate_2p3us',
                                lambda d: ('summary', ('qsp', d), 'g_rate_2p3us'))
        # the continuous optimum lies between the grid neighbours of t = T2*, and gains
        assert 1.0 < choice.t_over_t2star < 1.5
        assert choice.gain_rate_over_ramsey == pytest.approx(1.0519, abs=5e-4)
        assert [c.depth for c in choice.candidates] == [1, 2, 3, 5, 7, 10, 15, 20]

    def test_deep_at_100_us(self, choices):
        choice = choices[100e-6]
        assert choice.protocol == 'qsp' and choice.depth >= 10
        assert choice.depth == 20
        assert reference.SUMMARY[('qsp', 20)]['g_rate_100us'].matches(
            choice.gain_rate_over_ramsey_paper_grid)                    # 1.530
        d10 = next(c for c in choice.candidates if c.depth == 10)
        assert reference.SUMMARY[('qsp', 10)]['g_rate_100us'].matches(
            d10.gain_rate_over_ramsey_paper_grid)                       # 1.508
        assert reference.OVERHEAD[50.0][10].matches(d10.gain_rate_over_ramsey_paper_grid)
        _check_paper_grid_gains(choice, 'g_rate_100us',
                                lambda d: ('summary', ('qsp', d), 'g_rate_100us'))
        assert d10.gain_rate_over_ramsey == pytest.approx(1.5102, abs=5e-4)

    def test_ramsey_at_zero_overhead(self, choices):
        choice = choices[0.0]
        assert (choice.protocol, choice.depth) == ('ramsey', 1)
        assert choice.gain_rate_over_ramsey == 1.0
        assert choice.program.protocol == 'ramsey'
        assert choice.program.overhead_s == 0.0
        for cand in choice.candidates[1:]:
            assert cand.gain_rate_over_ramsey < 1.0
            if cand.depth in reference.OVERHEAD[0.0]:
                assert reference.OVERHEAD[0.0][cand.depth].matches(
                    cand.gain_rate_over_ramsey_paper_grid)
        # the Ramsey rate optimum without overhead is near T2*/2 (paper Sec. overhead)
        assert 0.45 < choice.t_over_t2star < 0.6

    def test_instantaneous_pulses_without_overhead_tie_to_ramsey(self):
        choice = library.choose_protocol(0.0, 0.0, depths=[2, 3])
        assert choice.protocol == 'ramsey'
        for cand in choice.candidates[1:]:
            assert abs(cand.gain_rate_over_ramsey - 1.0) <= library.AUTO_TIE_TOLERANCE

    def test_dose_floor_reaches_the_per_shot_gain(self):
        choice = library.choose_protocol(2.3e-6, T_P_S, 1e-3, depths=[3, 10, 20])
        assert (choice.protocol, choice.depth) == ('qsp', 20)
        assert reference.SUMMARY[('qsp', 20)]['g_f'].matches(
            choice.gain_rate_over_ramsey_paper_grid)                    # 1.604
        assert choice.program.t_dose_s == 1e-3
        assert choice.program.cycle_time_s == 1e-3

    @pytest.mark.parametrize('ovh', [pytest.param(2.3e-6, id='2.3us'),
                                     pytest.param(100e-6, id='100us'),
                                     pytest.param(0.0, id='0us')])
    def test_program_reaches_the_reported_rate(self, choices, ovh):
        choice = choices[ovh]
        cand = next(c for c in choice.candidates if c.depth == choice.depth)
        prog = choice.program
        assert prog.overhead_s == pytest.approx(ovh, abs=1e-15)
        assert prog.t_p_s == T_P_S
        np.testing.assert_allclose(prog.interrogation_time_s, choice.t_over_t2star * T2STAR,
                                   rtol=1e-12)
        np.testing.assert_allclose(_rate_of(prog), cand.rate_per_k2_s, rtol=1e-6)
        # the continuous optimum is at least as good as every grid point of the table
        entries = [e for e in load_default_angle_table().entries if e.depth == prog.depth]
        if prog.protocol == 'qsp':
            grid_best = max(_rate_of(e.program(t_p_s=T_P_S, t_init_s=prog.t_init_s,
                                               t_read_s=prog.t_read_s)) for e in entries)
            assert _rate_of(prog) >= grid_best * (1.0 - 1e-9)

    def test_continuous_optimum_is_the_global_one(self, choices):
        # control.global_rate_optimum: 16-point scan with 8 random restarts each, then Brent
        cand = next(c for c in choices[2.3e-6].candidates if c.depth == 3)
        base = control.global_rate_optimum(3, t_p_s=T_P_S, rng=np.random.default_rng(0))
        np.testing.assert_allclose(cand.rate_per_k2_s, base.rate_per_k2_s, rtol=1e-8)
        np.testing.assert_allclose(cand.t_over_t2star * T2STAR, base.interrogation_time_s,
                                   rtol=1e-4)
        ramsey = control.global_rate_optimum(None, t_p_s=T_P_S)
        assert choices[2.3e-6].candidates[0].rate_per_k2_s == ramsey.rate_per_k2_s

    def test_paper_grid_search(self):
        choice = library.choose_protocol(2.3e-6, T_P_S, t_search='paper_grid')
        assert (choice.depth, choice.t_over_t2star) == (3, 1.0)
        assert choice.gain_rate_over_ramsey == choice.gain_rate_over_ramsey_paper_grid
        assert reference.SUMMARY[('qsp', 3)]['g_rate_2p3us'].matches(
            choice.gain_rate_over_ramsey)
        assert choice.program == library.build_program('qsp', depth=3, t_over_t2star=1.0)

    def test_program_settings(self):
        choice = library.choose_protocol(100e-6, T_P_S, depths=[5], shots=77,
                                         operating_temperature_k=305.4, t_search='paper_grid')
        prog = choice.program
        assert (prog.protocol, prog.depth, prog.shots) == ('qsp', 5, 77)
        assert prog.operating_temperature_k == 305.4
        assert (prog.t_init_s, prog.t_dead_s) == (2e-6, 0.0)
        np.testing.assert_allclose(prog.t_read_s, 98e-6, rtol=1e-12)


class TestSplitOverhead:
    """The overhead split of the paper: 2.0 + 0.3 us, longer readout above, scaled below."""

    @pytest.mark.parametrize('ovh, expected', [
        pytest.param(2.3e-6, (2.0e-6, 0.3e-6), id='nominal'),
        pytest.param(100e-6, (2.0e-6, 98e-6), id='repetitive-readout'),
        pytest.param(1.15e-6, (1.0e-6, 0.15e-6), id='half'),
        pytest.param(0.0, (0.0, 0.0), id='zero'),
    ])
    def test_split(self, ovh, expected):
        t_init, t_read, t_dead = library.split_overhead(ovh)
        np.testing.assert_allclose((t_init, t_read), expected, rtol=1e-12, atol=1e-18)
        assert t_dead == 0.0
        assert t_init + t_read == pytest.approx(ovh, abs=1e-15)

    def test_negative_is_refused(self):
        with pytest.raises(ProgramError, match='t_ovh_s'):
            library.split_overhead(-1e-6)


class TestChooseProtocolErrors:
    """Bad settings raise a FieldError naming them (an unknown search mode an OptionError)."""

    @pytest.mark.parametrize('args, kwargs, field', [
        pytest.param((-1e-6, T_P_S), {}, 't_ovh_s', id='ovh-negative'),
        pytest.param((math.nan, T_P_S), {}, 't_ovh_s', id='ovh-nan'),
        pytest.param(('2.3e-6', T_P_S), {}, 't_ovh_s', id='ovh-str'),
        pytest.param((2.3e-6, -1e-9), {}, 't_p_s', id='t_p-negative'),
        pytest.param((2.3e-6, T_P_S, -1.0), {}, 't_dose_s', id='dose-negative'),
        pytest.param((2.3e-6, T_P_S, math.inf), {}, 't_dose_s', id='dose-inf'),
        pytest.param((2.3e-6, T_P_S), {'depths': [4]}, 'depths', id='depth-not-in-table'),
        pytest.param((2.3e-6, T_P_S), {'depths': [True]}, 'depths', id='depth-bool'),
        pytest.param((2.3e-6, T_P_S), {'depths': 5}, 'depths', id='depths-not-a-list'),
        pytest.param((2.3e-6, T_P_S), {'shots': 0}, 'shots', id='shots-zero'),
        pytest.param((2.3e-6, T_P_S), {'operating_temperature_k': 0.0},
                     'operating_temperature_k', id='temperature-zero'),
        pytest.param((2.3e-6, T_P_S), {'params': DEFAULT_PARAMETERS.replace(b_ref_t=3e-4)},
                     'params', id='params-not-table'),
    ])
    def test_bad_setting(self, args, kwargs, field):
        with pytest.raises(FieldError) as info:
            library.choose_protocol(*args, **kwargs)
        assert info.value.field == field

    def test_unknown_search_mode(self):
        with pytest.raises(OptionError, match='t_search'):
            library.choose_protocol(2.3e-6, T_P_S, t_search='grid')


def run_cli(*args, env_update=None, drop_blas=False):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [SOURCE_ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    if drop_blas:
        env = {k: v for k, v in env.items() if not k.endswith('_NUM_THREADS')}
    return subprocess.run([sys.executable, '-m', 'nv_core.control', *args], env=env,
                          capture_output=True, text=True, timeout=300, check=False)


class TestCommand:
    """python -m nv_core.control auto: one JSON object, the library's choice."""

    def test_prints_the_choice(self, choices):
        # without BLAS variables: main() limits BLAS itself (threadpoolctl), no re-start
        proc = run_cli('auto', '--t-ovh-s', '2.3e-6', '--t-p-s', '5e-8', drop_blas=True)
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr == ''
        out = json.loads(proc.stdout)
        assert list(out)[:5] == ['protocol', 'depth', 't_over_t2star',
                                 'gain_rate_over_ramsey', 'program']
        assert out == json.loads(json.dumps(choices[2.3e-6].to_dict()))
        assert (out['protocol'], out['depth']) == ('qsp', 3)
        assert set(out['program']) == set(PROGRAM_FIELDS)
        assert PulseProgram.from_dict(out['program']) == choices[2.3e-6].program
        assert out['program']['t_init_s'] == 2e-6

    @pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='BLAS has one thread on 1 CPU')
    @pytest.mark.parametrize('user, expected', [(None, {1}), ('2', {2})],
                             ids=['limited', 'user-setting-wins'])
    def test_blas_threads_of_the_command(self, user, expected):
        # python -m nv_core.control as runpy runs it, the BLAS threads reported at exit.
        code = textwrap.dedent("""
            import atexit, json, runpy, sys
            import numpy, scipy.linalg, threadpoolctl
            def threads():
                return sorted(lib['num_threads'] for lib in threadpoolctl.threadpool_info()
                              if lib['user_api'] == 'blas')
            before = threads()
            atexit.register(lambda: print(json.dumps([before, threads()]), file=sys.stderr))
            sys.argv = ['nv_core.control', 'auto', '--t-ovh-s', '0', '--t-p-s', '5e-8',
                        '--depths', '2', '--t-search', 'paper_grid']
            runpy.run_module('nv_core.control', run_name='__main__', alter_sys=True)
        """)
        env = {k: v for k, v in os.environ.items() if not k.endswith('_NUM_THREADS')}
        env['PYTHONPATH'] = os.pathsep.join(
            [SOURCE_ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p])
        if user is not None:
            env['OPENBLAS_NUM_THREADS'] = user
        proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                              text=True, timeout=300, check=False)
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout)['depth'] == 1
        before, after = json.loads(proc.stderr.splitlines()[-1])
        assert max(before) > 1                  # the default is threaded: this can fail
        assert set(after) == expected

    def test_the_library_does_not_import_its_command_line(self):
        # No circle control -> control_cli -> library / angle_table -> control: the nv_core
        # modules the command imports (transitively) reach control but not control_cli.
        def imports(name):
            path = os.path.join(SOURCE_ROOT, *name.split('.')) + '.py'
            with open(path, encoding='utf-8') as fh:
                tree = ast.parse(fh.read())
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    yield from (a.name for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module:
                    yield node.module
                    yield from (f'{node.module}.{a.name}' for a in node.names)

        def is_module(name):
            return name.startswith('nv_core.') and os.path.isfile(
                os.path.join(SOURCE_ROOT, *name.split('.')) + '.py')

        seen, todo = set(), ['nv_core.control_cli']
        while todo:
            for dep in filter(is_module, imports(todo.pop())):
                if dep not in seen:
                    seen.add(dep)
                    todo.append(dep)
        assert {'nv_core.library', 'nv_core.angle_table', 'nv_core.control'} <= seen
        assert 'nv_core.control_cli' not in seen

    def test_options(self):
        proc = run_cli('auto', '--t-ovh-s', '0', '--t-p-s', '5e-8', '--t-dose-s', '0',
                       '--depths', '2,3', '--t-search', 'paper_grid', '--shots', '10',
                       '--operating-temperature-k', '305.2')
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        assert (out['protocol'], out['depth']) == ('ramsey', 1)
        assert out['gain_rate_over_ramsey'] == 1.0
        assert [c['depth'] for c in out['candidates']] == [1, 2, 3]
        assert out['program']['shots'] == 10
        assert out['program']['operating_temperature_k'] == 305.2
        assert out['program']['t_init_s'] == out['program']['t_read_s'] == 0.0

    def test_angle_table_option(self, tmp_path):
        path = tmp_path / 'table.json'
        load_default_angle_table().save(path)
        proc = run_cli('auto', '--t-ovh-s', '2.3e-6', '--t-p-s', '5e-8', '--t-search',
                       'paper_grid', '--angle-table', str(path))
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout)['depth'] == 3

    @pytest.mark.parametrize('args, needle', [
        pytest.param(('auto', '--t-ovh-s=-1', '--t-p-s', '5e-8'), 't_ovh_s',
                     id='ovh-negative'),
        pytest.param(('auto', '--t-ovh-s', 'nan', '--t-p-s', '5e-8'), 't_ovh_s',
                     id='ovh-nan'),
        pytest.param(('auto', '--t-ovh-s', '1e-6'), '--t-p-s', id='t_p-missing'),
        pytest.param(('auto', '--t-ovh-s', 'x', '--t-p-s', '5e-8'), '--t-ovh-s',
                     id='ovh-not-a-number'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s=-5e-8'), 't_p_s',
                     id='t_p-negative'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--t-dose-s=-1'),
                     't_dose_s', id='dose-negative'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--depths', '4'),
                     'depths', id='depth-not-in-table'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--depths', 'a,b'),
                     '--depths', id='depths-malformed'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--t-search', 'grid'),
                     't_search', id='search-unknown'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--shots', '0'),
                     'shots', id='shots-zero'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--angle-table',
                      '/nonexistent/table.json'), 'angle table', id='table-missing'),
        pytest.param(('auto', '--t-ovh-s', '1e-6', '--t-p-s', '0', '--bogus'), '--bogus',
                     id='unknown-flag'),
        pytest.param((), 'command', id='no-command'),
    ])
    def test_bad_input(self, args, needle):
        proc = run_cli(*args)
        assert proc.returncode == 2
        assert proc.stdout == ''
        lines = proc.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith('error: ') and needle in lines[0]

    def test_import_runs_no_command(self):
        code = 'import sys; sys.argv = ["x", "auto"]; import nv_core.control; print("ok")'
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [SOURCE_ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
                             if p]))
        proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                              text=True, timeout=120, check=False)
        assert proc.returncode == 0 and proc.stdout == 'ok\n' and proc.stderr == ''
