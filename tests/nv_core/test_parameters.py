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

"""Tests of nv_core.parameters: the paper's defaults and the constructor's validation."""

import json
import math

import numpy as np
from nv_core.errors import NVCoreError, ParameterError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters, TWO_PI
import pytest


class TestDefaults:
    """The defaults are the paper's Model section and Table tab:units."""

    @pytest.mark.parametrize('name, expected', [
        pytest.param('r_low_m', 350e-9, id='r_low'),
        pytest.param('r_high_m', 550e-9, id='r_high'),
        pytest.param('t_c_k', 305.15, id='T_c'),
        pytest.param('k_per_k', 0.5, id='k'),
        pytest.param('b_ref_t', 0.27e-3, id='B_ref'),
        pytest.param('r_ref_m', 550e-9, id='r_ref'),
        pytest.param('zfs_rad_s', TWO_PI * 2.87e9, id='D'),
        pytest.param('gamma_e_rad_s_per_t', TWO_PI * 28e9, id='gamma_e'),
        pytest.param('t1_base_s', 100e-6, id='T1_base'),
        pytest.param('t_ref_k', 305.15, id='T_ref'),
        pytest.param('t2_star_s', 2.0e-6, id='T2_star'),
        pytest.param('beta_per_k2', 0.02, id='beta'),
        pytest.param('t2_min_s', 0.5e-6, id='T2_min'),
        pytest.param('n0_photons', 0.03, id='n0'),
        pytest.param('n1_photons', 0.02, id='n1'),
        pytest.param('t_target_k', 305.0, id='T_target'),
    ])
    def test_default_value(self, name, expected):
        np.testing.assert_allclose(getattr(DEFAULT_PARAMETERS, name), expected, rtol=1e-15)

    def test_default_parameters_is_default_constructed(self):
        assert DEFAULT_PARAMETERS == NVParameters()

    def test_t_ref_is_t_c(self):
        assert DEFAULT_PARAMETERS.t_ref_k == DEFAULT_PARAMETERS.t_c_k

    def test_t1_is_fifty_t2_star(self):
        # Table tab:units: T1 at T_ref = 50 T2*.
        np.testing.assert_allclose(
            DEFAULT_PARAMETERS.t1_base_s / DEFAULT_PARAMETERS.t2_star_s, 50.0, rtol=1e-14)

    def test_contrast(self):
        # C = (n0 - n1) / (n0 + n1) = 0.01 / 0.05 (Eq. nbar0-C).
        np.testing.assert_allclose(DEFAULT_PARAMETERS.contrast, 0.20, rtol=1e-12)

    def test_nbar0_photons(self):
        # n̄0 = (n0 + n1) / 2 = 0.025 (Eq. nbar0-C).
        np.testing.assert_allclose(DEFAULT_PARAMETERS.nbar0_photons, 0.025, rtol=1e-12)

    def test_one_name_one_meaning(self):
        # The z-dependent mean n̄(z) is nv_core.photons.mean_photons; the property is n̄0 and
        # has its own name, so NVParameters has no attribute mean_photons.
        assert not hasattr(DEFAULT_PARAMETERS, 'mean_photons')

    def test_fields_are_floats(self):
        params = NVParameters(r_low_m=350e-9, t_c_k=305)
        assert isinstance(params.t_c_k, float)

    def test_frozen(self):
        with pytest.raises(AttributeError):
            DEFAULT_PARAMETERS.t2_star_s = 1e-6


class TestConversions:
    """Plain-dict round trip and validated replace."""

    def test_dict_round_trip(self):
        assert NVParameters.from_dict(DEFAULT_PARAMETERS.to_dict()) == DEFAULT_PARAMETERS

    def test_json_round_trip(self):
        text = json.dumps(DEFAULT_PARAMETERS.to_dict())
        assert NVParameters.from_dict(json.loads(text)) == DEFAULT_PARAMETERS

    def test_from_partial_dict_keeps_defaults(self):
        params = NVParameters.from_dict({'t2_star_s': 3e-6})
        assert params == DEFAULT_PARAMETERS.replace(t2_star_s=3e-6)

    def test_replace_changes_one_field(self):
        params = DEFAULT_PARAMETERS.replace(t2_star_s=1.5e-6)
        assert params.t2_star_s == 1.5e-6
        assert params.replace(t2_star_s=2.0e-6) == DEFAULT_PARAMETERS

    def test_replace_validates(self):
        with pytest.raises(ParameterError, match='t2_star_s'):
            DEFAULT_PARAMETERS.replace(t2_star_s=-1e-6)


def _build(**changes):
    return NVParameters(**changes)


class TestParameterValidationErrors:
    """Every unphysical field raises ParameterError naming the field."""

    def test_error_hierarchy(self):
        assert issubclass(ParameterError, NVCoreError)
        assert issubclass(ParameterError, ValueError)

    def test_negative_t2_star(self):
        with pytest.raises(ParameterError, match='t2_star_s'):
            _build(t2_star_s=-2e-6)

    def test_t2_floor_above_t2_star(self):
        with pytest.raises(ParameterError, match='t2_min_s'):
            _build(t2_min_s=3e-6)

    def test_t2_star_above_twice_t1(self):
        with pytest.raises(ParameterError, match='t2_star_s'):
            _build(t2_star_s=250e-6)

    @pytest.mark.parametrize('value', [
        pytest.param(0.0, id='zero'),
        pytest.param(-0.5, id='negative'),
    ])
    def test_k_not_positive(self, value):
        with pytest.raises(ParameterError, match='k_per_k'):
            _build(k_per_k=value)

    @pytest.mark.parametrize('name', [
        pytest.param('r_low_m', id='r_low'),
        pytest.param('b_ref_t', id='B_ref'),
        pytest.param('zfs_rad_s', id='D'),
        pytest.param('gamma_e_rad_s_per_t', id='gamma_e'),
        pytest.param('t1_base_s', id='T1'),
        pytest.param('t_ref_k', id='T_ref'),
        pytest.param('t2_min_s', id='T2_min'),
        pytest.param('t_target_k', id='T_target'),
    ])
    def test_non_positive_field(self, name):
        with pytest.raises(ParameterError, match=name):
            _build(**{name: 0.0})

    def test_negative_beta(self):
        with pytest.raises(ParameterError, match='beta_per_k2'):
            _build(beta_per_k2=-0.01)

    @pytest.mark.parametrize('name, value', [
        pytest.param('t2_star_s', math.nan, id='nan-T2_star'),
        pytest.param('t_c_k', math.inf, id='inf-T_c'),
        pytest.param('b_ref_t', -math.inf, id='-inf-B_ref'),
        pytest.param('n0_photons', math.nan, id='nan-n0'),
        pytest.param('beta_per_k2', math.nan, id='nan-beta'),
    ])
    def test_non_finite_field(self, name, value):
        with pytest.raises(ParameterError, match=f'^{name}: must be finite'):
            _build(**{name: value})

    @pytest.mark.parametrize('value', [
        pytest.param(350e-9, id='equal'),
        pytest.param(300e-9, id='below'),
    ])
    def test_r_high_not_above_r_low(self, value):
        with pytest.raises(ParameterError, match='r_high_m'):
            _build(r_high_m=value)

    @pytest.mark.parametrize('value', [
        pytest.param(0.02, id='equal'),
        pytest.param(0.01, id='below'),
    ])
    def test_n0_not_above_n1(self, value):
        with pytest.raises(ParameterError, match='n0_photons'):
            _build(n0_photons=value)

    def test_negative_n1(self):
        with pytest.raises(ParameterError, match='n1_photons'):
            _build(n1_photons=-0.01)

    @pytest.mark.parametrize('name, value', [
        pytest.param('k_per_k', True, id='bool-k'),
        pytest.param('t2_star_s', False, id='bool-T2_star'),
        pytest.param('t_c_k', '305.15', id='str-T_c'),
        pytest.param('n0_photons', None, id='none-n0'),
        pytest.param('b_ref_t', [0.27e-3], id='list-B_ref'),
    ])
    def test_non_real_field(self, name, value):
        with pytest.raises(ParameterError, match=f'^{name}: must be a real number'):
            _build(**{name: value})

    def test_error_carries_the_field(self):
        with pytest.raises(ParameterError) as info:
            _build(t2_min_s=5e-6)
        assert (info.value.field, info.value.reason.split(' ')[0]) == ('t2_min_s', 'must')

    def test_unknown_field_in_from_dict(self):
        with pytest.raises(ParameterError, match='t2_star_us'):
            NVParameters.from_dict({'t2_star_us': 2.0})

    def test_unknown_field_in_replace(self):
        with pytest.raises(ParameterError, match='temperature'):
            DEFAULT_PARAMETERS.replace(temperature=300.0)
