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
Tests of the propagation engine nv_core.response.propagate: paths, broadcasting, pins.

QuTiP agreement of every entry point is in test_qutip_crosscheck.py; here: the 7x7-matrix,
elementwise and scalar (math) paths give the same numbers, shapes broadcast over temperatures
x detunings x angle sets, every caller reproduces the numbers of the code before the engine
(regression pins), and bad options are rejected.
"""

import numpy as np
from nv_core import analysis, control
from nv_core.errors import OptionError
from nv_core.information import figures_of_merit
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.programs import qsp
from nv_core.response import (bloch_trajectory, BlockModel, free_evolution, propagate,
                              propagate_free, response)
import pytest

US = 1e-6

# Regression pins: values computed by independent implementations that predate the
# propagation engine (a free-evolution map applied step by step, the 7x7 derivative path,
# the block model, a batched response and a detuned response, each written separately).
# They are our own numbers, not the paper's; the engine reproduces them to rounding
# (observed <= 3e-15).
PIN_RTOL = 1e-13
PIN_ATOL = 1e-14
PINS = {
    'response_d10_3T': ([-0.36982237537233903, -0.4000414535817615, 0.1540513977149915],
                        [-0.5146762390194577, -0.5107705084750094, -3.555058980491806]),
    'response_d10_20T': ([0.05722097418770526, -0.16521716198738537, -0.19177556408558885,
                          -0.06208212026852565],
                         [0.49135888432312164, -2.545321476748271, 3.00096625006994,
                          2.3986121289720868]),
    'response_d3_frozen': (0.14447328919042546, -2.776342307986627),
    'trajectory_d3_k2': [[-0.26434841921662067, 2.0427331451947457],
                         [0.011552954556990196, -8.220541841969775],
                         [0.5822118168847646, 1.8502388882283078]],
    'blockmodel_d3': (
        -0.35720896398123114, 5.823108261472122,
        [-0.12716985738758121, -0.46886349532910393, 0.0, -0.17387971678411324,
         -0.31203107876833724, -0.12716985738758121, -0.23493993145889058,
         0.03216693039106264, -0.17387971678411318, 0.0, 0.10963747439508931,
         -0.23493993145889058],
        [-3.9521217489234903, -2.422560496242205, 0.0, -6.649612771097157,
         -2.382785283222856, -3.952121748923491, -7.555048059907934, -4.055824827658999,
         -6.649612771097157, 0.0, -6.265626329455028, -7.555048059907935]),
    'batch_d3': ([0.4662255741725617, 0.4975607295190396, 0.49224378081258907,
                  -0.6536880808529235, 0.38078527970680287],
                 [-5.668267231857025, 1.8484488166973225, -2.663150692887855,
                  1.0487658220628804, -1.0619307354740841]),
    'detuned_d3_4': ([0.3603158408781981, 0.1464935634441633, 0.20412479271678682,
                      0.017813841312893434],
                     [-4.791677467313562, -2.8422089572250675, 7.4739582982945345,
                      -4.3515009818046995]),
    'detuned_d10_25': ([-0.17951877837071004, -0.20226677851763908, -0.053924124371808324,
                        -0.307244022655118],
                       [1.0574189864946992, 5.536667510279029, -3.9887899630585295,
                        1.0608029009836306]),
    'fom_d10': (-0.4000414535817615, -0.5107705084750094),
}


@pytest.fixture(scope='module')
def pinned_inputs():
    # Exactly the inputs the pins were computed with (same generator, same order of draws).
    rng = np.random.default_rng(2026)
    ang10 = rng.uniform(-np.pi, np.pi, (11, 3))
    ang3 = rng.uniform(-np.pi, np.pi, (4, 3))
    sets = rng.uniform(-np.pi, np.pi, (5, 12))
    return {'prog10': qsp(ang10, 0.3 * US),
            'prog3': qsp(ang3, 0.7 * US, mw_frequency_hz=2.8561e9),
            'ang3': ang3, 'sets': sets}


def _pin(name, value):
    np.testing.assert_allclose(np.asarray(value, dtype=float),
                               np.asarray(PINS[name], dtype=float),
                               rtol=PIN_RTOL, atol=PIN_ATOL)


class TestRegressionPins:
    """Every caller of the engine gives the numbers of its own code before the refactor."""

    def test_response_matrix_path(self, pinned_inputs):
        r = response(pinned_inputs['prog10'], np.array([303.0, 305.0, 306.5]))
        _pin('response_d10_3T', (r.z, r.dz_dt_per_k))

    def test_response_elementwise_path(self, pinned_inputs):
        r = response(pinned_inputs['prog10'], np.linspace(301.0, 309.0, 20))
        _pin('response_d10_20T', (r.z[::6], r.dz_dt_per_k[::6]))

    def test_response_frozen_rates(self, pinned_inputs):
        r = response(pinned_inputs['prog3'], 305.0, frozen_rates_k=306.0)
        _pin('response_d3_frozen', (r.z, r.dz_dt_per_k))

    def test_bloch_trajectory(self, pinned_inputs):
        traj = bloch_trajectory(pinned_inputs['prog3'], np.array([303.0, 305.0, 306.5]))
        _pin('trajectory_d3_k2', traj[2, :, :, 1])

    def test_block_model(self, pinned_inputs):
        model = BlockModel(3, 0.7 * US, 305.5, mw_frequency_hz=2.8561e9)
        z, dz, gz, gdz = model.evaluate(pinned_inputs['ang3'])
        pin = PINS['blockmodel_d3']
        np.testing.assert_allclose([z, dz], pin[:2], rtol=PIN_RTOL, atol=PIN_ATOL)
        np.testing.assert_allclose(gz, pin[2], rtol=PIN_RTOL, atol=PIN_ATOL)
        np.testing.assert_allclose(gdz, pin[3], rtol=PIN_RTOL, atol=PIN_ATOL)

    def test_batch_response(self, pinned_inputs):
        model = BlockModel(3, 0.7 * US, 305.0)
        _pin('batch_d3', control._batch_response(model, pinned_inputs['sets']))

    def test_detuned_response(self, pinned_inputs):
        _pin('detuned_d3_4', analysis.detuned_response(
            pinned_inputs['prog3'], np.array([-2e6, 0.0, 3e5, 1.5e6])))
        z, dz = analysis.detuned_response(pinned_inputs['prog10'], np.linspace(-3e6, 3e6, 25),
                                          temperature_k=305.5)
        _pin('detuned_d10_25', (z[::8], dz[::8]))

    def test_figures_of_merit(self, pinned_inputs):
        fom = figures_of_merit(pinned_inputs['prog10'], 305.0)
        _pin('fom_d10', (fom.z, fom.dz_dt_per_k))


def _angles(depth, seed, batch=()):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, batch + (depth + 1, 3))


F_MW = 2.8562e9


class TestPathsAgree:
    """The matrix, elementwise and scalar paths are the same equations: equal to rounding."""

    @pytest.mark.parametrize('depth', [1, 4, 10])
    def test_matrix_equals_elementwise(self, depth):
        angles = _angles(depth, 300 + depth, (3,))
        temps = np.linspace(302.0, 308.0, 5)[:, None]
        kwargs = {'mw_frequency_hz': F_MW, 'detuning_hz': np.array([0.0, 1e6, -4e5])[:, None,
                                                                                     None]}
        a = propagate(angles, 0.5 * US, temps, method='matrix', **kwargs)
        b = propagate(angles, 0.5 * US, temps, method='elementwise', **kwargs)
        assert a.z.shape == b.z.shape == (3, 5, 3)
        np.testing.assert_allclose(a.z, b.z, rtol=0, atol=1e-14)
        np.testing.assert_allclose(a.dz_dt_per_k, b.dz_dt_per_k, rtol=1e-13, atol=1e-13)

    @pytest.mark.parametrize('frozen', [pytest.param(None, id='rates'),
                                        pytest.param(306.0, id='frozen')])
    @pytest.mark.parametrize('temperature_k', [303.3, 305.0, 320.0])
    def test_scalar_math_path_equals_vectorised(self, temperature_k, frozen):
        # A scalar temperature runs the free-evolution formulas on floats (math, cached
        # rates); the same temperature inside an array runs them with numpy.
        angles = _angles(6, 310)
        temps = np.full(33, temperature_k)
        kwargs = {'mw_frequency_hz': F_MW, 'frozen_rates_k': frozen}
        scalar = free_evolution(0.4 * US, temperature_k, **kwargs)
        vector = free_evolution(0.4 * US, temps, **kwargs)
        assert scalar.shape == () and vector.shape == (33,)
        for name in ('a', 'b', 'p', 'q', 'mu', 'd_mu', 'offset_z', 'offset_dz'):
            np.testing.assert_allclose(np.broadcast_to(getattr(vector, name), (33,)),
                                       getattr(scalar, name), rtol=1e-14, atol=1e-300)
        np.testing.assert_allclose(scalar.matrix(), vector.matrix()[0], rtol=1e-14,
                                   atol=1e-300)
        one = propagate(angles, 0.4 * US, temperature_k, **kwargs)
        many = propagate(angles, 0.4 * US, temps, **kwargs)
        np.testing.assert_allclose(many.z, one.z, rtol=0, atol=1e-14)
        np.testing.assert_allclose(many.dz_dt_per_k, one.dz_dt_per_k, rtol=1e-13, atol=1e-13)

    def test_rate_cache_distinguishes_parameters(self):
        # Same temperature, other sensor: the cached rates must not be reused.
        angles = _angles(3, 320)
        other = DEFAULT_PARAMETERS.replace(t2_star_s=1.5e-6)
        a = propagate(angles, 0.6 * US, 305.0, mw_frequency_hz=F_MW)
        b = propagate(angles, 0.6 * US, 305.0, mw_frequency_hz=F_MW, params=other)
        c = propagate(angles, 0.6 * US, np.array([305.0]), mw_frequency_hz=F_MW, params=other)
        assert abs(float(a.z) - float(b.z)) > 1e-3
        np.testing.assert_allclose(b.z, c.z[0], rtol=0, atol=1e-15)

    def test_batch_response_is_propagate_free(self):
        model = BlockModel(4, 0.5 * US, 305.0)
        sets = _angles(4, 330, (40,))
        z, dz = control._batch_response(model, sets.reshape(40, -1))
        res = propagate_free(sets, model.free)
        np.testing.assert_array_equal(z, res.z)
        single = [model.evaluate(s, gradient=False)[:2] for s in sets]
        np.testing.assert_allclose(np.array(single), np.stack([z, dz], axis=1), rtol=1e-12,
                                   atol=1e-13)


class TestBroadcasting:
    """Outputs take the broadcast shape of temperatures, detunings and angle batches."""

    @pytest.mark.parametrize('t_shape, d_shape, batch, expected', [
        pytest.param((), (), (), (), id='scalar'),
        pytest.param((7,), (), (), (7,), id='temperatures'),
        pytest.param((), (9,), (), (9,), id='detunings'),
        pytest.param((), (), (5,), (5,), id='angle-sets'),
        pytest.param((4, 1), (1, 3), (), (4, 3), id='T-x-delta'),
        pytest.param((4, 1, 1), (1, 3, 1), (2,), (4, 3, 2), id='T-x-delta-x-angles'),
        pytest.param((30,), (), (2, 1), (2, 30), id='angles-x-T-elementwise'),
    ])
    def test_shape_and_values(self, t_shape, d_shape, batch, expected):
        rng = np.random.default_rng(340)
        temps = rng.uniform(303.0, 307.0, t_shape)
        deltas = rng.uniform(-1e6, 1e6, d_shape)
        angles = _angles(3, 341, batch)
        res = propagate(angles, 0.5 * US, temps, deltas, mw_frequency_hz=F_MW)
        assert res.z.shape == expected and res.dz_dt_per_k.shape == expected
        bt, bd = np.broadcast_to(temps, expected), np.broadcast_to(deltas, expected)
        ba = np.broadcast_to(angles, expected + (4, 3))
        for idx in np.ndindex(expected):
            prog = qsp(ba[idx], 0.5 * US, mw_frequency_hz=F_MW + bd[idx])
            ref = response(prog, bt[idx])
            # f_mw + delta is rounded once here, twice in the engine: ~1e-7 Hz x 2 pi x 2 us.
            np.testing.assert_allclose(res.z[idx], ref.z, rtol=0, atol=1e-11)
            np.testing.assert_allclose(res.dz_dt_per_k[idx], ref.dz_dt_per_k, rtol=1e-10,
                                       atol=1e-10)


class TestErrors:
    """Bad options and angle shapes are rejected with the suite's OptionError."""

    def test_unknown_method(self):
        with pytest.raises(OptionError, match='method'):
            propagate(_angles(2, 1), 1 * US, 305.0, mw_frequency_hz=F_MW, method='fast')

    @pytest.mark.parametrize('shape', [pytest.param((3,), id='1d'),
                                       pytest.param((3, 2), id='two-columns'),
                                       pytest.param((1, 3), id='depth-0')])
    def test_bad_angle_shape(self, shape):
        with pytest.raises(OptionError, match='angles_rad'):
            propagate(np.zeros(shape), 1 * US, 305.0, mw_frequency_hz=F_MW)
