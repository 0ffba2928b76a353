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

"""Tests of nv_core.errors: one root, fields as attributes, and that every raise uses them."""

import ast
import inspect
import pathlib
import pickle

import nv_core
from nv_core import errors
from nv_core.errors import (
    AnalysisError,
    FieldError,
    HistogramError,
    NVCoreError,
    OptionError,
    ParameterError,
    ProgramError,
    ReadoutError,
    TableError,
    UnknownOptionError,
)
from nv_core.parameters import NVParameters
from nv_core.programs import PulseProgram, ramsey
import pytest

PACKAGE_DIR = pathlib.Path(nv_core.__file__).parent


class TestHierarchy:
    """Every exception of nv_core sits under NVCoreError and the builtin it refines."""

    @pytest.mark.parametrize('cls', [
        pytest.param(cls, id=name) for name, cls in vars(errors).items()
        if inspect.isclass(cls) and issubclass(cls, Exception)
    ])
    def test_under_the_root(self, cls):
        assert issubclass(cls, NVCoreError)

    @pytest.mark.parametrize('cls', [
        pytest.param(ParameterError, id='parameter'),
        pytest.param(ProgramError, id='program'),
        pytest.param(HistogramError, id='histogram'),
        pytest.param(ReadoutError, id='readout'),
        pytest.param(OptionError, id='option'),
        pytest.param(TableError, id='table'),
        pytest.param(AnalysisError, id='analysis'),
    ])
    def test_value_errors(self, cls):
        assert issubclass(cls, ValueError)

    def test_unknown_option_is_a_type_error(self):
        assert issubclass(UnknownOptionError, TypeError)
        assert issubclass(UnknownOptionError, OptionError)

    def test_no_exception_class_defined_outside_errors(self):
        # Typed errors live in one module: any other module only imports them.
        offenders = []
        for path in sorted(PACKAGE_DIR.rglob('*.py')):
            if path.name == 'errors.py':
                continue
            tree = ast.parse(path.read_text(encoding='utf-8'))
            for node in ast.walk(tree):
                if isinstance(node, ast.ClassDef) and any(
                        getattr(b, 'id', getattr(b, 'attr', '')).endswith(('Error', 'Exception'))
                        for b in node.bases):
                    offenders.append(f'{path.name}:{node.name}')
        assert offenders == []


class TestFieldError:
    """A field error carries its field and reason, and formats as 'field: reason'."""

    def test_attributes_and_text(self):
        err = ProgramError('tau_s', 'expected > 0')
        assert (err.field, err.reason, str(err)) == ('tau_s', 'expected > 0',
                                                     'tau_s: expected > 0')

    def test_histogram_default_field(self):
        err = HistogramError('negative count -1 at bin 0')
        assert (err.field, str(err)) == ('histogram', 'histogram: negative count -1 at bin 0')

    @pytest.mark.parametrize('err', [
        pytest.param(ProgramError('depth', 'too deep'), id='program'),
        pytest.param(HistogramError('empty'), id='histogram'),
        pytest.param(ParameterError('t1_base_s', 'must be > 0'), id='parameter'),
    ])
    def test_pickles(self, err):
        # Errors cross process boundaries (multiprocessing in the paper runner).
        back = pickle.loads(pickle.dumps(err))
        assert (type(back), back.field, str(back)) == (type(err), err.field, str(err))

    def test_is_a_field_error(self):
        assert issubclass(ProgramError, FieldError)


class TestFieldsOfRealErrors:
    """The library's own raises name the field as an attribute, not only in the text."""

    @pytest.mark.parametrize('kwargs, field', [
        pytest.param({'protocol': 'bogus'}, 'protocol', id='protocol'),
        pytest.param({'tau_s': -1.0}, 'tau_s', id='tau'),
        pytest.param({'t_init_s': -1e-6}, 't_init_s', id='t_init'),
        pytest.param({'shots': 0}, 'shots', id='shots'),
        pytest.param({'mw_frequency_hz': -1.0}, 'mw_frequency_hz', id='f_mw'),
        pytest.param({'euler_rad': [[0.0, 0.0, 0.0]]}, 'euler_rad', id='euler-shape'),
        pytest.param({'operating_temperature_k': 0.0}, 'operating_temperature_k', id='temp'),
    ])
    def test_program_field(self, kwargs, field):
        data = ramsey(1e-6).to_dict()
        data.update(kwargs)
        with pytest.raises(ProgramError) as info:
            PulseProgram.from_dict(data)
        assert info.value.field == field

    def test_unknown_program_key_is_the_program(self):
        data = dict(ramsey(1e-6).to_dict(), colour='red')
        with pytest.raises(ProgramError) as info:
            PulseProgram.from_dict(data)
        assert info.value.field == 'program'

    def test_parameter_field(self):
        with pytest.raises(ParameterError) as info:
            NVParameters(t1_base_s=-1.0)
        assert info.value.field == 't1_base_s'
