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
Tests of nv_core.control against the paper's numbers.

Table "summary" (tab:summary) at T = 305.0 K: chi_T^peak and G_F^peak at each depth's own
t_opt; the Ramsey benchmark chi = 10.27 /K at t = T2*; the d = 1 sequence reproduces
phase-optimised Ramsey; the optimizer-reliability appendix (box and periodic bounds, DE).
The grid-wide gains (G_rate) are tested through the CLI in test_paper.py.
"""

import io
import json
import math

import numpy as np
from nv_core import control
from nv_core.errors import NVCoreError, OptionError, TableError
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.response import BlockModel, response
import pytest

T2STAR = DEFAULT_PARAMETERS.t2_star_s
#: Table summary: depth -> ((t/T2*)_opt, chi_T^peak [1/K], G_chi, G_F).
PAPER_SUMMARY = {
    2: (1.5, 11.10, 1.081, 1.169),
    3: (2.0, 11.98, 1.167, 1.362),
    5: (2.5, 12.51, 1.218, 1.483),
    7: (2.5, 12.72, 1.239, 1.534),
    10: (3.0, 12.87, 1.253, 1.570),
    15: (3.0, 12.98, 1.264, 1.597),
    20: (3.0, 13.01, 1.267, 1.604),
}
RAMSEY_PEAK = 10.27
#: Optimizer-reliability appendix: (d, t/T2*) -> best F_C^(z) [1/K^2].
PAPER_BEST_F = {(3, 2.0): 143.6, (5, 2.5): 156.4, (10, 3.0): 165.6}


def _rng(seed=0):
    return np.random.default_rng(seed)


@pytest.fixture(scope='module')
def ramsey_peak():
    return control.optimize_ramsey(T2STAR)


class TestRamsey:
    """Phase-optimised Ramsey benchmark (Sec. Ramsey Benchmark)."""

    def test_peak_value_at_t2star(self, ramsey_peak):
        np.testing.assert_allclose(float(ramsey_peak.chi_per_k), RAMSEY_PEAK, atol=0.005)

    def test_peak_is_at_t2star_on_the_paper_grid(self):
        grid = np.array(control.PAPER_GRID_T_OVER_T2STAR)
        chi = control.optimize_ramsey(grid * T2STAR).chi_per_k
        assert grid[int(np.argmax(chi))] == 1.0

    @pytest.mark.parametrize('t_over, expected, atol', [
        pytest.param(5.0, 0.94, 0.005, id='t=5T2*'),
        pytest.param(10.0, 0.013, 0.0005, id='t=10T2*'),
    ])
    def test_decay(self, t_over, expected, atol):
        chi = float(control.optimize_ramsey(t_over * T2STAR).chi_per_k)
        np.testing.assert_allclose(chi, expected, atol=atol)

    def test_phase_is_optimal(self, ramsey_peak):
        from nv_core.programs import ramsey
        phi = float(ramsey_peak.phase_rad)
        chis = [abs(float(response(ramsey(T2STAR, phi + dp), 305.0).dz_dt_per_k))
                for dp in (-1e-3, 0.0, 1e-3)]
        assert chis[1] >= max(chis[0], chis[2])
        np.testing.assert_allclose(chis[1], float(ramsey_peak.chi_per_k), rtol=1e-12)


class TestGradients:
    """The analytic (adjoint) gradient of every objective against central differences."""

    @pytest.mark.parametrize('objective', [
        pytest.param(o, id=o) for o in control.OBJECTIVES])
    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (1, 3, 10)])
    def test_objective_gradient(self, objective, depth):
        model = BlockModel(depth, 2.0 * T2STAR / depth, 305.0)
        fun = control._Objective(model, objective, DEFAULT_PARAMETERS, 6.0e-6)
        x = _rng(depth).uniform(-math.pi, math.pi, 3 * (depth + 1))
        val, grad = fun(x)
        h = 1e-6
        fd = np.array([(fun.value_only(x + h * e) - fun.value_only(x - h * e)) / (2 * h)
                       for e in np.eye(x.size)])
        np.testing.assert_allclose(val, fun.value_only(x), rtol=1e-14)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7 * max(1.0, abs(val)))

    def test_batched_values_match_single_evaluations(self):
        model = BlockModel(5, 0.8e-6, 305.0)
        fun = control._Objective(model, 'fisher', DEFAULT_PARAMETERS, 6.0e-6)
        xs = _rng(1).uniform(-math.pi, math.pi, (18, 40))
        single = [fun.value_only(x) for x in xs.T]
        np.testing.assert_allclose(fun.values_batch(xs), single, rtol=1e-12)


class TestDepthOne:
    """The d = 1 sequence contains phase-optimised Ramsey (Sec. Ramsey Benchmark)."""

    @pytest.mark.parametrize('t_over', [pytest.param(t, id=f't={t}') for t in (0.5, 1.0, 2.0)])
    def test_chi_optimum_equals_ramsey(self, t_over):
        res = control.optimize_qsp(1, t_over * T2STAR, objective='chi', restarts=8, rng=_rng())
        ram = control.optimize_ramsey(t_over * T2STAR)
        np.testing.assert_allclose(res.chi_per_k, float(ram.chi_per_k), rtol=1e-8)


class TestSummaryPeaks:
    """chi_T^peak and G_F^peak of Table summary at each depth's t_opt."""

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (2, 3, 5, 7, 10)])
    def test_chi_and_fisher_gain(self, depth, ramsey_peak):
        t_opt, chi, _, g_f = PAPER_SUMMARY[depth]
        res = control.optimize_qsp(depth, t_opt * T2STAR, restarts=16, rng=_rng())
        np.testing.assert_allclose(res.chi_per_k, chi, rtol=3e-3)
        np.testing.assert_allclose(res.fisher / float(ramsey_peak.fisher), g_f, rtol=5e-3)
        # the optimum sits on a zero crossing of the fringe (Sec. Optimized QSP Protocol)
        assert abs(res.z) < 7e-4

    @pytest.mark.slow
    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (15, 20)])
    def test_deep_sequences(self, depth, ramsey_peak):
        t_opt, chi, g_chi, g_f = PAPER_SUMMARY[depth]
        res = control.optimize_qsp(depth, t_opt * T2STAR, restarts=16, rng=_rng())
        np.testing.assert_allclose(res.chi_per_k, chi, rtol=5e-3)
        np.testing.assert_allclose(res.chi_per_k / float(ramsey_peak.chi_per_k), g_chi,
                                   rtol=5e-3)
        np.testing.assert_allclose(res.fisher / float(ramsey_peak.fisher), g_f, rtol=5e-3)

    def test_program_reproduces_the_optimum(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng())
        r = response(res.program(), 305.0)
        np.testing.assert_allclose(float(r.dz_dt_per_k), res.dz_dt_per_k, rtol=1e-10)
        np.testing.assert_allclose(float(r.z), res.z, atol=1e-12)

    def test_program_is_resonant_for_other_params(self):
        params = DEFAULT_PARAMETERS.replace(b_ref_t=0.30e-3)
        res = control.optimize_qsp(2, 1.5 * T2STAR, params=params, restarts=2, rng=_rng())
        chi = abs(float(response(res.program(), 305.0, params).dz_dt_per_k))
        np.testing.assert_allclose(chi, res.chi_per_k, rtol=1e-9)


class TestOptimizerReliability:
    """Box and periodic bounds, differential evolution, numeric gradients (appendix)."""

    @pytest.mark.parametrize('bounds', [pytest.param(b, id=b) for b in ('box', 'periodic')])
    def test_bounds_reach_the_optimum_at_d3(self, bounds):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=12, bounds=bounds, rng=_rng(5))
        np.testing.assert_allclose(res.fisher, PAPER_BEST_F[(3, 2.0)], atol=0.05)
        np.testing.assert_allclose(res.value, 143.6109, rtol=1e-5)

    def test_box_bounds_are_respected(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, bounds='box', rng=_rng())
        assert np.all(np.abs(res.angles_rad) <= math.pi + 1e-12)

    def test_periodic_angles_are_wrapped(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng())
        assert np.all(res.angles_rad >= -math.pi) and np.all(res.angles_rad < math.pi)

    def test_differential_evolution_agrees(self):
        ref = control.optimize_qsp(3, 2.0 * T2STAR, restarts=8, rng=_rng())
        de = control.optimize_qsp(3, 2.0 * T2STAR, restarts=0, method='de', rng=_rng())
        np.testing.assert_allclose(de.value / ref.value, 1.0, atol=2e-5)

    def test_numeric_gradient_reaches_the_same_optimum(self):
        ana = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng(2))
        num = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng(2),
                                   gradient='numeric')
        np.testing.assert_allclose(num.value, ana.value, rtol=1e-6)

    def test_restart_values_sorted_and_counted(self):
        res = control.optimize_qsp(2, 1.5 * T2STAR, restarts=5, rng=_rng())
        assert res.restart_values.shape == (5,)
        assert np.all(np.diff(res.restart_values) <= 0.0)
        assert res.restart_values[0] == res.value

    def test_seeded_runs_are_reproducible(self):
        a = control.optimize_qsp(3, 2.0 * T2STAR, restarts=3, rng=_rng(9))
        b = control.optimize_qsp(3, 2.0 * T2STAR, restarts=3, rng=_rng(9))
        np.testing.assert_array_equal(a.angles_rad, b.angles_rad)

    def test_warm_start_alone_keeps_the_optimum(self):
        ref = control.optimize_qsp(3, 2.0 * T2STAR, restarts=8, rng=_rng())
        warm = control.optimize_qsp(3, 2.0 * T2STAR, restarts=0, initial=[ref.angles_rad])
        np.testing.assert_allclose(warm.value, ref.value, rtol=1e-10)


class TestObjectives:
    """The objectives of Eq. objectives and Appendix 'Comparison of optimization objectives'."""

    def test_chi_and_fisher_share_the_maximiser(self):
        f = control.optimize_qsp(3, 2.0 * T2STAR, objective='fisher', restarts=8, rng=_rng())
        c = control.optimize_qsp(3, 2.0 * T2STAR, objective='chi', restarts=8, rng=_rng())
        np.testing.assert_allclose(c.chi_per_k, f.chi_per_k, rtol=1e-6)

    def test_photon_rate_biases_towards_the_dark_state(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, objective='photon_rate', restarts=8,
                                   rng=_rng())
        assert -0.04 < res.z < -0.01


class TestRateOptimum:
    """Continuous optimum over t of F / t_cyc (control.global_rate_optimum)."""

    def test_ramsey_rate_optimum_below_t2star(self):
        opt = control.global_rate_optimum(None)
        assert 0.6 < opt.interrogation_time_s / T2STAR < 0.9

    def test_continuous_gain_not_below_grid_gain(self):
        from nv_core.information import rate_gain
        grid = np.array(control.PAPER_GRID_T_OVER_T2STAR) * T2STAR
        ram = control.optimize_ramsey(grid)
        qsp = control.optimize_grid(3, grid, restarts=4)
        g_grid = rate_gain([r.fisher for r in qsp], ram.fisher, grid, 3)
        g_cont = (control.global_rate_optimum(3, restarts=4).rate_per_k2_s
                  / control.global_rate_optimum(None).rate_per_k2_s)
        np.testing.assert_allclose(g_grid, 1.051, atol=0.01)
        # a continuous optimum over t can only raise both rates; the gain moves by < 1 %
        np.testing.assert_allclose(g_cont, g_grid, rtol=0.01)


class TestOptionErrors:
    """Unknown or malformed options raise OptionError, each on its own."""

    def test_unknown_objective(self):
        with pytest.raises(OptionError, match='objective'):
            control.optimize_qsp(2, T2STAR, objective='snr')

    def test_unknown_bounds(self):
        with pytest.raises(OptionError, match='bounds'):
            control.optimize_qsp(2, T2STAR, bounds='torus')

    def test_unknown_method(self):
        with pytest.raises(OptionError, match='method'):
            control.optimize_qsp(2, T2STAR, method='cma')

    def test_unknown_gradient(self):
        with pytest.raises(OptionError, match='gradient'):
            control.optimize_qsp(2, T2STAR, gradient='symbolic')

    def test_unknown_option_key(self):
        with pytest.raises(OptionError, match='maxfun_typo'):
            control.optimize_qsp(2, T2STAR, options={'maxfun_typo': 10})

    def test_negative_restarts(self):
        with pytest.raises(OptionError, match='restarts'):
            control.optimize_qsp(2, T2STAR, restarts=-1)

    def test_zero_restarts_without_initial(self):
        with pytest.raises(OptionError, match='restarts'):
            control.optimize_qsp(2, T2STAR, restarts=0)

    def test_initial_of_wrong_shape(self):
        with pytest.raises(OptionError, match='initial'):
            control.optimize_qsp(2, T2STAR, initial=[np.zeros(4)])

    def test_depth_zero(self):
        with pytest.raises(OptionError, match='depth'):
            control.optimize_qsp(0, T2STAR)

    def test_non_positive_time(self):
        with pytest.raises(OptionError, match='interrogation_time_s'):
            control.optimize_qsp(2, 0.0)

    def test_option_error_is_an_nv_core_error(self):
        assert issubclass(OptionError, NVCoreError)


def _table():
    res = [control.optimize_qsp(d, t * T2STAR, restarts=2, rng=_rng())
           for d, t in ((1, 1.0), (2, 1.5))]
    table = control.AngleTable()
    for r in res:
        table.add(r)
    return table


class TestAngleTable:
    """Save / load round trip and lookup of angle tables."""

    def test_round_trip_through_a_file(self, tmp_path):
        table = _table()
        path = tmp_path / 'angles.json'
        table.save(path)
        loaded = control.AngleTable.load(path)
        assert loaded.entries == table.entries
        assert loaded.params == table.params

    def test_round_trip_through_a_stream(self):
        table = _table()
        buf = io.StringIO()
        table.save(buf)
        buf.seek(0)
        assert control.AngleTable.load(buf).entries == table.entries

    def test_lookup_nearest_and_best(self):
        table = _table()
        assert table.lookup(2, 1.4).t_over_t2star == pytest.approx(1.5)
        assert table.lookup(1).depth == 1

    def test_entry_program_reproduces_chi(self):
        entry = _table().lookup(2, 1.5)
        chi = abs(float(response(entry.program(), 305.0).dz_dt_per_k))
        np.testing.assert_allclose(chi, entry.chi_per_k, rtol=1e-10)


@pytest.fixture(scope='module')
def table():
    return control.load_default_angle_table()


class TestDefaultAngleTable:
    """The shipped nv_core/data/angle_table.json (loaded with importlib.resources)."""

    def test_covers_depths_and_grid(self, table):
        keys = {(e.depth, e.t_over_t2star) for e in table.entries}
        assert keys == {(d, t) for d in (1, 2, 3, 5, 7, 10, 15, 20)
                        for t in control.PAPER_GRID_T_OVER_T2STAR}

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (3, 10, 20)])
    def test_best_entries_match_the_paper(self, table, depth):
        entry = table.lookup(depth)
        t_opt, chi, _, _ = PAPER_SUMMARY[depth]
        assert entry.t_over_t2star == t_opt
        np.testing.assert_allclose(entry.chi_per_k, chi, rtol=3e-3)

    def test_every_entry_reproduces_its_chi(self, table):
        for e in table.entries:
            chi = abs(float(response(e.program(), e.temperature_k).dz_dt_per_k))
            np.testing.assert_allclose(chi, e.chi_per_k, rtol=1e-9)


def _good():
    return _table().to_dict()


def _with(change):
    data = json.loads(json.dumps(_good()))
    change(data)
    return data


def _set_entry(key, value):
    def change(data):
        data['entries'][0][key] = value
    return change


def _del_entry(key):
    def change(data):
        del data['entries'][0][key]
    return change


class TestAngleTableErrors:
    """Every malformed table raises TableError with a message naming the problem."""

    @pytest.mark.parametrize('make, match', [
        pytest.param(lambda: [1, 2], 'JSON object', id='not-an-object'),
        pytest.param(lambda: _with(lambda d: d.update(format='x/9')), 'format', id='format'),
        pytest.param(lambda: _with(lambda d: d.pop('format')), 'format', id='no-format'),
        pytest.param(lambda: _with(lambda d: d.update(extra=1)), 'unknown', id='top-key'),
        pytest.param(lambda: _with(lambda d: d['parameters'].update(t2_star_s=-1.0)),
                     'parameters', id='bad-parameters'),
        pytest.param(lambda: _with(lambda d: d['parameters'].update(zzz=1.0)),
                     'parameters', id='unknown-parameter'),
        pytest.param(lambda: _with(lambda d: d.update(entries=5)), 'list', id='entries-int'),
        pytest.param(lambda: _with(lambda d: d.update(entries=[3])), 'object',
                     id='entry-not-object'),
        pytest.param(lambda: _with(_set_entry('colour', 1)), 'unknown', id='entry-key'),
        pytest.param(lambda: _with(_del_entry('tau_s')), 'missing', id='missing-field'),
        pytest.param(lambda: _with(_set_entry('depth', 0)), 'depth', id='depth-0'),
        pytest.param(lambda: _with(_set_entry('depth', 1.5)), 'depth', id='depth-float'),
        pytest.param(lambda: _with(_set_entry('depth', True)), 'depth', id='depth-bool'),
        pytest.param(lambda: _with(_set_entry('depth', 3)), 'angles_rad', id='shape'),
        pytest.param(lambda: _with(_set_entry('angles_rad', [[0, 0, 0], [0, 0, 'a']])),
                     'angles_rad', id='angle-str'),
        pytest.param(lambda: _with(_set_entry('angles_rad', [[0, 0, 0], [0, 0, float('nan')]])),
                     'angles_rad', id='angle-nan'),
        pytest.param(lambda: _with(_set_entry('tau_s', -1e-6)), 'tau_s', id='tau-negative'),
        pytest.param(lambda: _with(_set_entry('tau_s', '1e-6')), 'tau_s', id='tau-str'),
        pytest.param(lambda: _with(_set_entry('t_over_t2star', 0.0)), 't_over_t2star',
                     id='t-zero'),
        pytest.param(lambda: _with(_set_entry('chi_per_k', float('inf'))), 'chi_per_k',
                     id='chi-inf'),
        pytest.param(lambda: _with(_set_entry('fisher', -1.0)), 'fisher', id='fisher-negative'),
        pytest.param(lambda: _with(_set_entry('objective', 'snr')), 'objective',
                     id='objective'),
        pytest.param(lambda: _with(_set_entry('temperature_k', 0.0)), 'temperature_k',
                     id='temperature'),
    ])
    def test_malformed_dict(self, make, match):
        data = make()
        with pytest.raises(TableError, match=match):
            control.AngleTable.from_dict(data)

    def test_invalid_json_text(self):
        with pytest.raises(TableError, match='invalid JSON'):
            control.AngleTable.from_json('{"format": ')

    def test_invalid_json_file(self, tmp_path):
        path = tmp_path / 'broken.json'
        path.write_text('not json', encoding='utf-8')
        with pytest.raises(TableError, match='invalid JSON'):
            control.AngleTable.load(path)

    def test_lookup_of_a_missing_depth(self):
        with pytest.raises(TableError, match='depth 7'):
            _table().lookup(7)
