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
Tests of nv_core.angle_table: storage, validation, lookup and the shipped table.

Round trips through files and streams; programs built from entries are resonant for the
table's sensor parameters (also after reloading); the shipped table covers the paper's grid
and reproduces Table summary; every malformed table raises TableError naming the problem.
"""

import io
import json

import numpy as np
from nv_core import angle_table, control
from nv_core.angle_table import AngleEntry, AngleTable, load_default_angle_table
from nv_core.errors import TableError
from nv_core.paper import reference
from nv_core.parameters import DEFAULT_PARAMETERS, T_TARGET_K
from nv_core.response import response
import pytest

T2STAR = DEFAULT_PARAMETERS.t2_star_s
#: Sensor parameters whose resonance differs from the default's by ~1.5 MHz at 305 K.
OTHER = DEFAULT_PARAMETERS.replace(b_ref_t=0.30e-3)


def _rng(seed=0):
    return np.random.default_rng(seed)


def _table(params=DEFAULT_PARAMETERS):
    table = AngleTable(params=params)
    for d, t in ((1, 1.0), (2, 1.5)):
        table.add(control.optimize_qsp(d, t * params.t2_star_s, params=params, restarts=2,
                                       rng=_rng()))
    return table


def _chi(entry, params):
    return abs(float(response(entry.program(), entry.temperature_k, params).dz_dt_per_k))


class TestAngleTable:
    """Save / load round trip and lookup of angle tables."""

    def test_round_trip_through_a_file(self, tmp_path):
        table = _table()
        path = tmp_path / 'angles.json'
        table.save(path)
        loaded = AngleTable.load(path)
        assert loaded.entries == table.entries
        assert loaded.params == table.params

    def test_round_trip_through_a_stream(self):
        table = _table()
        buf = io.StringIO()
        table.save(buf)
        buf.seek(0)
        assert AngleTable.load(buf).entries == table.entries

    def test_json_form_has_no_per_entry_parameters(self):
        entry = _table().to_dict()['entries'][0]
        assert tuple(entry) == angle_table.ENTRY_KEYS

    def test_lookup_nearest_and_best(self):
        table = _table()
        assert table.lookup(2, 1.4).t_over_t2star == pytest.approx(1.5)
        assert table.lookup(1).depth == 1

    def test_entry_program_reproduces_chi(self):
        entry = _table().lookup(2, 1.5)
        np.testing.assert_allclose(_chi(entry, DEFAULT_PARAMETERS), entry.chi_per_k,
                                   rtol=1e-10)

    def test_control_no_longer_holds_the_table(self):
        # One home for the angle-table code: nv_core.angle_table.
        assert not hasattr(control, 'AngleTable')


class TestEntryParams:
    """Bug: AngleEntry.program() ignored the table's sensor parameters."""

    def test_reloaded_entry_is_resonant_for_the_table_params(self, tmp_path):
        path = tmp_path / 'other.json'
        _table(OTHER).save(path)
        entry = AngleTable.load(path).lookup(2, 1.5)
        assert entry.params == OTHER
        # a drive resonant for the default parameters instead would give chi 3.3 /K
        np.testing.assert_allclose(_chi(entry, OTHER), entry.chi_per_k, rtol=1e-9)

    def test_program_carries_the_table_frequency(self):
        entry = _table(OTHER).lookup(1)
        expected = control.optimize_qsp(1, T2STAR, params=OTHER, restarts=1,
                                        rng=_rng()).program()
        assert entry.program().mw_frequency_hz == expected.mw_frequency_hz

    def test_result_of_other_params_is_rejected(self):
        res = control.optimize_qsp(1, T2STAR, params=OTHER, restarts=1, rng=_rng())
        with pytest.raises(TableError, match='b_ref_t'):
            AngleTable().add(res)

    def test_entry_of_other_params_is_rejected(self):
        entry = _table(OTHER).entries[0]
        with pytest.raises(TableError, match='other sensor parameters'):
            AngleTable([entry])


@pytest.fixture(scope='module')
def table():
    return load_default_angle_table()


class TestDefaultAngleTable:
    """The shipped nv_core/data/angle_table.json (loaded with importlib.resources)."""

    def test_covers_depths_and_grid(self, table):
        keys = {(e.depth, e.t_over_t2star) for e in table.entries}
        assert keys == {(d, t) for d in (1, 2, 3, 5, 7, 10, 15, 20)
                        for t in control.PAPER_GRID_T_OVER_T2STAR}

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (3, 10, 20)])
    def test_best_entries_match_the_paper(self, table, depth):
        entry = table.lookup(depth)
        row = reference.SUMMARY[('qsp', depth)]
        assert entry.t_over_t2star == row['t_opt_over_t2star'].value
        ref = row['chi_peak_per_k']
        tol = reference.tolerance(('summary', ('qsp', depth), 'chi_peak_per_k'), ref)
        assert abs(entry.chi_per_k - ref.value) <= tol

    def test_every_entry_reproduces_its_chi(self, table):
        for e in table.entries:
            assert e.temperature_k == T_TARGET_K
            np.testing.assert_allclose(_chi(e, table.params), e.chi_per_k, rtol=1e-9)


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
            AngleTable.from_dict(data)

    def test_invalid_json_text(self):
        with pytest.raises(TableError, match='invalid JSON'):
            AngleTable.from_json('{"format": ')

    def test_invalid_json_file(self, tmp_path):
        path = tmp_path / 'broken.json'
        path.write_text('not json', encoding='utf-8')
        with pytest.raises(TableError, match='invalid JSON'):
            AngleTable.load(path)

    def test_lookup_of_a_missing_depth(self):
        with pytest.raises(TableError, match='depth 7'):
            _table().lookup(7)

    def test_entry_default_params_are_the_paper_defaults(self):
        entry = AngleEntry(depth=1, t_over_t2star=1.0, tau_s=T2STAR,
                           angles_rad=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), chi_per_k=0.0,
                           fisher=0.0)
        assert entry.params == DEFAULT_PARAMETERS
