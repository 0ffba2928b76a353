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


"""The shared real-number check of nv_core (:mod:`nv_core.checks`)."""

import math

import numpy as np
from nv_core.checks import option_error, real_number
from nv_core.errors import OptionError, ProgramError
import pytest


@pytest.mark.parametrize('value, options, reason', [
    pytest.param('1', {}, "expected a real number, got '1'", id='string'),
    pytest.param(True, {}, 'expected a real number, got True', id='bool'),
    pytest.param(np.bool_(False), {}, 'expected a real number, got', id='numpy-bool'),
    pytest.param(None, {}, 'expected a real number, got None', id='none'),
    pytest.param(math.nan, {}, 'expected a finite number, got nan', id='nan'),
    pytest.param(math.inf, {}, 'expected a finite number, got inf', id='inf'),
    pytest.param(math.nan, {'finite': False}, 'expected a number, got nan', id='nan-not-finite'),
    pytest.param(0.0, {'positive': True}, 'expected a value > 0, got 0.0', id='zero-positive'),
    pytest.param(-1, {'nonnegative': True}, 'expected a value >= 0, got -1', id='negative'),
])
def test_a_bad_value_raises_the_given_error_with_the_field_and_the_reason(value, options,
                                                                          reason):
    with pytest.raises(ProgramError) as info:
        real_number('tau_s', value, ProgramError, **options)
    assert info.value.field == 'tau_s'
    assert info.value.reason.startswith(reason)


@pytest.mark.parametrize('value, options, expected', [
    pytest.param(3, {}, 3.0, id='int'),
    pytest.param(np.float32(0.5), {}, 0.5, id='numpy-float'),
    pytest.param(0.0, {'nonnegative': True}, 0.0, id='zero-nonnegative'),
    pytest.param(-math.inf, {'finite': False}, -math.inf, id='inf-allowed'),
    pytest.param(1e-300, {'positive': True}, 1e-300, id='tiny-positive'),
])
def test_a_good_value_is_returned_as_a_float(value, options, expected):
    result = real_number('x', value, ProgramError, **options)
    assert type(result) is float and result == expected


def test_option_error_reads_field_colon_reason():
    with pytest.raises(OptionError, match=r'^retune_fraction: expected a finite number, got inf$'):
        real_number('retune_fraction', math.inf, option_error)
