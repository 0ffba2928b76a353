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
Tests of nv_core.library.build_program and of the shipped angle table it draws on.

Programs of every protocol carry the settings, are resonant at the operating temperature and
reach the paper's figures (Ramsey 10.27 1/K, spin echo 2.2e-3 1/K at t = T2*, the table's
entries); the table's angles stay optimal when the operating temperature moves by 0.5 K;
every bad setting raises a FieldError naming it. The shipped table reproduces chi_T of Table
"summary" at every depth it covers, and its regeneration command reproduces the table.
"""

import math
import os
import subprocess
import sys

import numpy as np
import nv_core
from nv_core import control, library
from nv_core.angle_table import AngleTable, load_default_angle_table
from nv_core.errors import FieldError, ProgramError
from nv_core.information import fisher_binary
from nv_core.paper import reference
from nv_core.parameters import DEFAULT_PARAMETERS, T_TARGET_K
from nv_core.programs import resonant_frequency_hz
from nv_core.response import response
import pytest

T2STAR = DEFAULT_PARAMETERS.t2_star_s
TIMING = {'t_p_s': 40e-9, 't_init_s': 1.5e-6, 't_read_s': 0.5e-6, 't_dead_s': 0.1e-6,
          't_dose_s': 1e-5, 'shots': 321}
SOURCE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(nv_core.__file__)))


@pytest.fixture(scope='module')
def table():
    return load_default_angle_table()


def _zf(program, temperature_k=None):
    temp = program.operating_temperature_k if temperature_k is None else temperature_k
    res = response(program, temp)
    return float(res.z), float(res.dz_dt_per_k)


def _fisher(program, temperature_k=None):
    return float(fisher_binary(*_zf(program, temperature_k)))


class TestBuildProgram:
    """Programs of the four protocols: settings carried, resonant, the paper's figures."""

    @pytest.mark.parametrize('protocol, depth', [
        pytest.param('ramsey', None, id='ramsey'), pytest.param('qsp', 5, id='qsp-5'),
        pytest.param('spin_echo', None, id='spin_echo'), pytest.param('cpmg', 4, id='cpmg-2')])
    def test_settings_are_carried(self, protocol, depth):
        prog = library.build_program(protocol, depth=depth, t_over_t2star=1.0,
                                     operating_temperature_k=305.3, **TIMING)
        assert prog.protocol == protocol
        for key, value in TIMING.items():
            assert getattr(prog, key) == value
        assert prog.operating_temperature_k == 305.3
        assert prog.mw_frequency_hz == resonant_frequency_hz(305.3)
        np.testing.assert_allclose(prog.interrogation_time_s, T2STAR, rtol=1e-12)

    def test_ramsey_is_phase_optimised_at_the_operating_temperature(self):
        prog = library.build_program('ramsey')
        assert prog.depth == 1 and prog.interrogation_time_s == T2STAR
        ref = reference.RAMSEY_CHI[1.0]
        assert ref.matches(abs(_zf(prog)[1]))
        warm = library.build_program('ramsey', operating_temperature_k=305.6)
        opt = control.optimize_ramsey(T2STAR, temperature_k=305.6)
        assert warm.euler_rad[1][2] == pytest.approx(float(opt.phase_rad), abs=1e-12)
        np.testing.assert_allclose(abs(_zf(warm)[1]), float(opt.chi_per_k), rtol=1e-9)
        other = library.build_program('ramsey', operating_temperature_k=305.6).replace(
            euler_rad=prog.euler_rad)
        assert abs(_zf(other)[1]) < abs(_zf(warm)[1])

    def test_spin_echo_and_cpmg_reach_the_paper(self):
        ref = reference.MECHANISM['spin echo t=T2*: chi']
        echo = library.build_program('spin_echo', interrogation_time_s=T2STAR)
        assert echo.depth == 2 and echo.n_pulses == 3
        assert ref.matches(abs(_zf(echo)[1]))
        cpmg = library.build_program('cpmg', depth=8, interrogation_time_s=T2STAR)
        assert cpmg.depth == 8 and cpmg.n_pulses == 6
        np.testing.assert_allclose(abs(_zf(cpmg)[1]), abs(_zf(echo)[1]), rtol=1e-6)

    @pytest.mark.parametrize('depth, t_over', [pytest.param(3, 2.0, id='d3-t2'),
                                               pytest.param(10, 3.0, id='d10-t3')])
    def test_qsp_is_the_table_entry(self, table, depth, t_over):
        entry = table.lookup(depth, t_over)
        prog = library.build_program('qsp', depth=depth, t_over_t2star=t_over, **TIMING)
        assert prog == entry.program(**TIMING)
        same = library.build_program('qsp', depth=depth,
                                     interrogation_time_s=t_over * T2STAR, **TIMING)
        assert same == prog
        np.testing.assert_allclose(abs(_zf(prog)[1]), entry.chi_per_k, rtol=1e-9)

    def test_qsp_default_time_is_the_per_shot_optimum(self, table):
        prog = library.build_program('qsp', depth=7)
        assert prog == table.lookup(7).program()

    def test_qsp_between_grid_points_is_reoptimised(self, table):
        t = 2.2 * T2STAR
        prog = library.build_program('qsp', depth=3, interrogation_time_s=t)
        np.testing.assert_allclose(prog.interrogation_time_s, t, rtol=1e-12)
        near = table.lookup(3, 2.0)
        rescaled = near.program().replace(tau_s=t / 3)
        assert _fisher(prog) > _fisher(rescaled) * (1.0 + 1e-6)
        assert abs(_zf(prog)[0]) < reference.ZERO_CROSSING_Z_BOUND.value

    @pytest.mark.parametrize('temperature_k', [pytest.param(304.5, id='304.5K'),
                                               pytest.param(305.5, id='305.5K')])
    def test_qsp_follows_the_operating_temperature(self, temperature_k):
        prog = library.build_program('qsp', depth=10, t_over_t2star=3.0,
                                     operating_temperature_k=temperature_k)
        assert prog.mw_frequency_hz == resonant_frequency_hz(temperature_k)
        # the working point (zero crossing) moves with the operating temperature
        assert abs(_zf(prog)[0]) < reference.ZERO_CROSSING_Z_BOUND.value
        polished = library.build_program('qsp', depth=10, t_over_t2star=3.0,
                                         operating_temperature_k=temperature_k, polish=True)
        f, f_best = _fisher(prog), _fisher(polished)
        assert f <= f_best * (1.0 + 1e-12)
        assert f > f_best * (1.0 - 1.2e-4)          # the docstring's claim within 1 K
        # at 305.0 K with the table's own frame nothing changes
        assert library.build_program('qsp', depth=10, t_over_t2star=3.0) == \
            load_default_angle_table().lookup(10, 3.0).program()

    def test_polish_for_other_sensor_parameters(self):
        other = DEFAULT_PARAMETERS.replace(t2_star_s=2.2e-6)
        prog = library.build_program('qsp', depth=3, t_over_t2star=2.0, params=other,
                                     polish=True)
        assert prog.mw_frequency_hz == resonant_frequency_hz(T_TARGET_K, other)
        np.testing.assert_allclose(prog.interrogation_time_s, 4.4e-6, rtol=1e-12)
        best = control.optimize_qsp(3, 4.4e-6, params=other, restarts=8,
                                    rng=np.random.default_rng(3))
        res = response(prog, T_TARGET_K, other)
        np.testing.assert_allclose(float(fisher_binary(res.z, res.dz_dt_per_k)), best.value,
                                   rtol=1e-6)

    def test_zero_overhead_is_valid(self):
        prog = library.build_program('qsp', depth=2, t_init_s=0.0, t_read_s=0.0, t_p_s=0.0)
        assert prog.cycle_time_s == prog.interrogation_time_s


OTHER = DEFAULT_PARAMETERS.replace(b_ref_t=0.30e-3)


class TestBuildProgramErrors:
    """Every bad setting raises a ProgramError (a FieldError) naming it."""

    @pytest.mark.parametrize('protocol, kwargs, field', [
        pytest.param('nope', {}, 'protocol', id='protocol-unknown'),
        pytest.param(3, {}, 'protocol', id='protocol-not-str'),
        pytest.param('qsp', {}, 'depth', id='qsp-no-depth'),
        pytest.param('qsp', {'depth': 4}, 'depth', id='qsp-depth-not-in-table'),
        pytest.param('qsp', {'depth': True}, 'depth', id='depth-bool'),
        pytest.param('qsp', {'depth': 2.5}, 'depth', id='depth-fraction'),
        pytest.param('qsp', {'depth': 0}, 'depth', id='depth-zero'),
        pytest.param('qsp', {'depth': 101}, 'depth', id='depth-over-max'),
        pytest.param('ramsey', {'depth': 2}, 'depth', id='ramsey-depth'),
        pytest.param('spin_echo', {'depth': 4}, 'depth', id='echo-depth'),
        pytest.param('cpmg', {'depth': 3}, 'depth', id='cpmg-odd'),
        pytest.param('cpmg', {}, 'depth', id='cpmg-no-depth'),
        pytest.param('ramsey', {'t_over_t2star': 0.0}, 't_over_t2star', id='t-zero'),
        pytest.param('ramsey', {'t_over_t2star': -1.0}, 't_over_t2star', id='t-negative'),
        pytest.param('ramsey', {'t_over_t2star': math.nan}, 't_over_t2star', id='t-nan'),
        pytest.param('ramsey', {'t_over_t2star': '1'}, 't_over_t2star', id='t-str'),
        pytest.param('ramsey', {'t_over_t2star': 1.0, 'interrogation_time_s': 2e-6},
                     'interrogation_time_s', id='t-both'),
        pytest.param('qsp', {'depth': 3, 't_over_t2star': 6.0}, 't_over_t2star',
                     id='qsp-t-above-table'),
        pytest.param('qsp', {'depth': 3, 'interrogation_time_s': 1e-7},
                     'interrogation_time_s', id='qsp-t-below-table'),
        pytest.param('ramsey', {'interrogation_time_s': 1.0}, 'interrogation_time_s',
                     id='ramsey-t-over-max-tau'),
        pytest.param('cpmg', {'depth': 4, 'interrogation_time_s': 1.0},
                     'interrogation_time_s', id='cpmg-t-over-max-tau'),
        pytest.param('ramsey', {'t_p_s': -1e-9}, 't_p_s', id='t_p-negative'),
        pytest.param('ramsey', {'t_init_s': math.nan}, 't_init_s', id='t_init-nan'),
        pytest.param('ramsey', {'t_read_s': 'x'}, 't_read_s', id='t_read-str'),
        pytest.param('qsp', {'depth': 3, 't_dead_s': -1.0}, 't_dead_s', id='t_dead-negative'),
        pytest.param('ramsey', {'t_dose_s': math.inf}, 't_dose_s', id='t_dose-inf'),
        pytest.param('ramsey', {'shots': 0}, 'shots', id='shots-zero'),
        pytest.param('ramsey', {'shots': 1.5}, 'shots', id='shots-fraction'),
        pytest.param('ramsey', {'operating_temperature_k': 0.0}, 'operating_temperature_k',
                     id='temperature-zero'),
        pytest.param('qsp', {'depth': 3, 'operating_temperature_k': math.nan},
                     'operating_temperature_k', id='temperature-nan'),
        pytest.param('ramsey', {'params': 'paper'}, 'params', id='params-type'),
        pytest.param('qsp', {'depth': 3, 'params': OTHER}, 'params', id='params-not-table'),
        pytest.param('qsp', {'depth': 3, 'table': {}}, 'table', id='table-type'),
    ])
    def test_bad_setting(self, protocol, kwargs, field):
        with pytest.raises(ProgramError) as info:
            library.build_program(protocol, **kwargs)
        assert info.value.field == field
        assert isinstance(info.value, FieldError) and isinstance(info.value, ValueError)
        assert str(info.value).startswith(f'{field}: ')


class TestShippedAngleTable:
    """The shipped table against Table summary, and its regeneration command."""

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}')
                                       for d in (1, 2, 3, 5, 7, 10, 15, 20)])
    def test_reproduces_table_summary_chi(self, table, depth):
        entry = table.lookup(depth)         # the entry of largest F_C^(z) = the chi peak
        best_chi = max(e.chi_per_k for e in table.entries if e.depth == depth)
        assert entry.chi_per_k == best_chi
        row = reference.SUMMARY[('qsp', depth)]
        assert entry.t_over_t2star == row['t_opt_over_t2star'].value
        printed = row['chi_peak_per_k']
        tol = reference.tolerance(('summary', ('qsp', depth), 'chi_peak_per_k'), printed)
        assert abs(entry.chi_per_k - printed.value) <= tol
        # and the stored chi is what the program gives
        np.testing.assert_allclose(abs(_zf(entry.program())[1]), entry.chi_per_k, rtol=1e-9)

    def test_regeneration_command_reproduces_the_table(self, table, tmp_path):
        out = tmp_path / 'angles.json'
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [SOURCE_ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
                             if p]))
        proc = subprocess.run(
            [sys.executable, '-m', 'nv_core.paper', 'angles', '--depths', '2,3',
             '--grid', '1.0,1.5,2.0', '--restarts', '8', '--seed', '0', '--jobs', '1',
             '--out', str(out)], env=env, capture_output=True, text=True, timeout=300,
            check=False)
        assert proc.returncode == 0, proc.stderr
        regen = AngleTable.load(out)
        assert regen.params == table.params
        assert len(regen.entries) == 6
        tol = reference.SUMMARY[('qsp', 2)]['chi_peak_per_k'].tolerance     # 0.005
        for entry in regen.entries:
            shipped = table.lookup(entry.depth, entry.t_over_t2star)
            assert shipped.t_over_t2star == entry.t_over_t2star
            assert abs(entry.chi_per_k - shipped.chi_per_k) <= tol
            np.testing.assert_allclose(entry.fisher, shipped.fisher, rtol=1e-6)
        for depth in (2, 3):
            row = reference.SUMMARY[('qsp', depth)]
            assert row['chi_peak_per_k'].matches(regen.lookup(depth).chi_per_k)
