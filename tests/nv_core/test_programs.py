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

"""Tests of nv_core.programs: validation, wire form, content hash, builders and cycle times."""

import json
import math

import numpy as np
from nv_core.errors import NVCoreError, ProgramError
from nv_core.parameters import DEFAULT_PARAMETERS, TWO_PI
from nv_core.programs import (
    cpmg,
    MAX_DEPTH,
    MAX_TAU_S,
    PROTOCOLS,
    PulseProgram,
    qsp,
    ramsey,
    resonant_frequency_hz,
    spin_echo,
)
from nv_core.transduction import qubit_frequency_rad_s
import pytest

HALF_PI = 0.5 * math.pi
US = 1e-6
NS = 1e-9


def _random_qsp(depth, seed, tau_s=0.5e-6, **timing):
    rng = np.random.default_rng(seed)
    return qsp(rng.uniform(-np.pi, np.pi, (depth + 1, 3)), tau_s, **timing)


def _kwargs(**changes):
    base = {'protocol': 'qsp', 'depth': 2, 'tau_s': 1e-6,
            'euler_rad': [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]]}
    base.update(changes)
    return base


class TestConstruction:
    """Valid programs: normalised fields, immutability, defaults."""

    def test_fields_normalised(self):
        prog = PulseProgram(**_kwargs(depth=2.0, t_p_s=0, shots=10.0))
        assert isinstance(prog.depth, int) and prog.depth == 2
        assert isinstance(prog.t_p_s, float)
        assert isinstance(prog.shots, int) and prog.shots == 10
        assert prog.euler_rad == ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9))

    def test_angles_array(self):
        prog = PulseProgram(**_kwargs())
        np.testing.assert_array_equal(prog.angles, np.array(_kwargs()['euler_rad']))
        assert prog.angles.shape == (3, 3)

    def test_angles_read_only(self):
        prog = PulseProgram(**_kwargs())
        with pytest.raises(ValueError):
            prog.angles[0, 0] = 1.0

    def test_frozen(self):
        prog = PulseProgram(**_kwargs())
        with pytest.raises(AttributeError):
            prog.tau_s = 2e-6

    def test_hashable(self):
        assert len({PulseProgram(**_kwargs()), PulseProgram(**_kwargs())}) == 1

    def test_paper_timing_defaults(self):
        prog = PulseProgram(**_kwargs())
        np.testing.assert_allclose(
            [prog.t_init_s, prog.t_read_s, prog.t_p_s], [2e-6, 300e-9, 50e-9], rtol=1e-15)
        assert prog.t_dead_s == 0.0
        assert prog.t_dose_s == 0.0
        assert prog.shots == 1000
        assert prog.operating_temperature_k == 305.0

    def test_missing_frequency_is_resonant_at_operating_temperature(self):
        prog = PulseProgram(**_kwargs())
        np.testing.assert_allclose(prog.mw_frequency_hz,
                                   qubit_frequency_rad_s(305.0) / TWO_PI, rtol=1e-15)

    def test_missing_frequency_follows_operating_temperature(self):
        prog = PulseProgram(**_kwargs(operating_temperature_k=306.5))
        np.testing.assert_allclose(prog.mw_frequency_hz, resonant_frequency_hz(306.5),
                                   rtol=1e-15)
        assert prog.mw_frequency_hz != resonant_frequency_hz(305.0)

    def test_missing_frequency_from_dict(self):
        data = _kwargs()
        assert 'mw_frequency_hz' not in data
        prog = PulseProgram.from_dict(data)
        np.testing.assert_allclose(prog.mw_frequency_hz, resonant_frequency_hz(305.0),
                                   rtol=1e-15)

    def test_resonant_frequency_value(self):
        # omega_q(T_c) = 2 pi x 2.8562 GHz (Table tab:units).
        assert abs(resonant_frequency_hz(DEFAULT_PARAMETERS.t_c_k) / 1e9 - 2.8562) < 5e-5

    def test_explicit_frequency_kept(self):
        prog = PulseProgram(**_kwargs(mw_frequency_hz=2.856e9))
        assert prog.mw_frequency_hz == 2.856e9

    def test_lab_frame_frequency_zero_accepted(self):
        assert PulseProgram(**_kwargs(mw_frequency_hz=0.0)).mw_frequency_hz == 0.0

    def test_depth_from_dict_inferred(self):
        data = _kwargs()
        del data['depth']
        assert PulseProgram.from_dict(data).depth == 2

    def test_max_depth_accepted(self):
        prog = _random_qsp(MAX_DEPTH, seed=0, tau_s=10 * NS)
        assert prog.depth == MAX_DEPTH

    def test_protocols(self):
        assert PROTOCOLS == ('ramsey', 'qsp', 'spin_echo', 'cpmg')


class TestWireForm:
    """Dict/JSON round trip and content hash."""

    PROGRAMS = [
        pytest.param(lambda: ramsey(2 * US, 0.7), id='ramsey'),
        pytest.param(lambda: _random_qsp(3, seed=1), id='qsp-d3'),
        pytest.param(lambda: _random_qsp(10, seed=2, t_dose_s=20 * US, shots=17), id='qsp-d10'),
        pytest.param(lambda: spin_echo(4 * US, 0.1), id='spin_echo'),
        pytest.param(lambda: cpmg(4, 8 * US, mw_frequency_hz=2.8561e9), id='cpmg-4'),
    ]

    @pytest.mark.parametrize('make', PROGRAMS)
    def test_dict_round_trip(self, make):
        prog = make()
        assert PulseProgram.from_dict(prog.to_dict()) == prog

    @pytest.mark.parametrize('make', PROGRAMS)
    def test_json_round_trip(self, make):
        prog = make()
        back = PulseProgram.from_json(prog.to_json())
        assert back == prog
        assert back.to_json() == prog.to_json()
        np.testing.assert_array_equal(back.angles, prog.angles)

    @pytest.mark.parametrize('make', PROGRAMS)
    def test_dict_is_plain_json(self, make):
        data = make().to_dict()
        assert json.loads(json.dumps(data)) == data
        assert set(data) == {'protocol', 'depth', 'tau_s', 't_p_s', 'euler_rad',
                             'mw_frequency_hz', 'operating_temperature_k', 't_init_s',
                             't_read_s', 't_dead_s', 't_dose_s', 'shots'}

    def test_identical_programs_same_hash(self):
        a = _random_qsp(5, seed=7)
        b = _random_qsp(5, seed=7)
        assert a is not b
        assert a.content_hash() == b.content_hash()
        assert len(a.content_hash()) == 64

    def test_explicit_resonant_frequency_same_hash(self):
        implicit = ramsey(2 * US, 0.3)
        explicit = ramsey(2 * US, 0.3, mw_frequency_hz=resonant_frequency_hz(305.0))
        assert implicit == explicit
        assert implicit.content_hash() == explicit.content_hash()

    @pytest.mark.parametrize('changes', [
        pytest.param({'tau_s': 1.0000001e-6}, id='tau'),
        pytest.param({'shots': 1001}, id='shots'),
        pytest.param({'t_p_s': 0.0}, id='t_p'),
        pytest.param({'t_dose_s': 1e-5}, id='t_dose'),
        pytest.param({'mw_frequency_hz': 2.8e9}, id='frequency'),
        pytest.param({'euler_rad': [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.90001]]},
                     id='angle'),
    ])
    def test_different_programs_different_hash(self, changes):
        a = PulseProgram(**_kwargs())
        b = a.replace(**changes)
        assert a != b
        assert a.content_hash() != b.content_hash()

    def test_protocol_changes_hash(self):
        echo = spin_echo(2 * US)
        as_cpmg = cpmg(1, 2 * US)
        assert echo != as_cpmg
        assert echo.content_hash() != as_cpmg.content_hash()

    def test_equal_programs_same_hash_signed_zero(self):
        a = ramsey(2 * US, 0.0)
        b = ramsey(2 * US, -0.0)
        assert a == b and hash(a) == hash(b)
        assert a.content_hash() == b.content_hash()


class TestCycleTime:
    """Eqs. tcyc-qsp, tcyc-ram, tcyc-dose with t_init 2 us, t_read 300 ns, t_p 50 ns."""

    def test_ramsey_at_two_us(self):
        # 2 + 0.3 + 2 + 2 x 0.05 = 4.4 us.
        np.testing.assert_allclose(ramsey(2 * US).cycle_time_s, 4.4 * US, rtol=1e-12)

    @pytest.mark.parametrize('depth, tau_s', [
        pytest.param(1, 2 * US, id='d1'),
        pytest.param(3, 1 * US, id='d3'),
        pytest.param(10, 0.6 * US, id='d10'),
    ])
    def test_qsp(self, depth, tau_s):
        prog = _random_qsp(depth, seed=depth, tau_s=tau_s)
        expected = 2 * US + 300 * NS + 0.0 + depth * tau_s + (depth + 1) * 50 * NS
        np.testing.assert_allclose(prog.cycle_time_s, expected, rtol=1e-12)

    def test_qsp_d3_value(self):
        # 2.3 + 3 x 1 + 4 x 0.05 = 5.5 us.
        np.testing.assert_allclose(_random_qsp(3, seed=0, tau_s=1 * US).cycle_time_s,
                                   5.5 * US, rtol=1e-12)

    def test_spin_echo(self):
        # 2.3 + 2 + 3 x 0.05 = 4.45 us.
        np.testing.assert_allclose(spin_echo(2 * US).cycle_time_s, 4.45 * US, rtol=1e-12)

    def test_cpmg(self):
        # CPMG-4: 2.3 + 4 + 6 x 0.05 = 6.6 us.
        np.testing.assert_allclose(cpmg(4, 4 * US).cycle_time_s, 6.6 * US, rtol=1e-12)

    def test_overhead_includes_dead_time(self):
        prog = ramsey(2 * US, t_dead_s=1 * US)
        np.testing.assert_allclose(prog.overhead_s, 3.3 * US, rtol=1e-12)
        np.testing.assert_allclose(prog.cycle_time_s, 5.4 * US, rtol=1e-12)

    def test_zero_pulse_time(self):
        np.testing.assert_allclose(ramsey(2 * US, t_p_s=0.0).cycle_time_s, 4.3 * US,
                                   rtol=1e-12)

    def test_dose_floor_wins(self):
        prog = ramsey(2 * US, t_dose_s=50 * US)
        assert prog.cycle_time_s == 50 * US
        np.testing.assert_allclose(prog.duty_cycle, 2.0 / 50.0, rtol=1e-12)

    def test_dose_floor_below_busy_time(self):
        np.testing.assert_allclose(ramsey(2 * US, t_dose_s=3 * US).cycle_time_s, 4.4 * US,
                                   rtol=1e-12)

    def test_duty_cycle(self):
        np.testing.assert_allclose(ramsey(2 * US).duty_cycle, 2.0 / 4.4, rtol=1e-12)

    def test_interrogation_time(self):
        np.testing.assert_allclose(_random_qsp(4, seed=3, tau_s=0.7 * US)
                                   .interrogation_time_s, 2.8 * US, rtol=1e-14)
        np.testing.assert_allclose(cpmg(3, 6 * US).interrogation_time_s, 6 * US, rtol=1e-14)


class TestBuilders:
    """Angles, depths and pulse counts of ramsey, qsp, spin_echo and cpmg."""

    @pytest.mark.parametrize('make, expected', [
        pytest.param(lambda: ramsey(1 * US), 2, id='ramsey'),
        pytest.param(lambda: _random_qsp(1, seed=0), 2, id='qsp-d1'),
        pytest.param(lambda: _random_qsp(4, seed=0), 5, id='qsp-d4'),
        pytest.param(lambda: _random_qsp(10, seed=0), 11, id='qsp-d10'),
        pytest.param(lambda: spin_echo(2 * US), 3, id='spin_echo'),
        pytest.param(lambda: cpmg(1, 2 * US), 3, id='cpmg-1'),
        pytest.param(lambda: cpmg(2, 2 * US), 4, id='cpmg-2'),
        pytest.param(lambda: cpmg(4, 2 * US), 6, id='cpmg-4'),
        pytest.param(lambda: cpmg(8, 2 * US), 10, id='cpmg-8'),
    ])
    def test_n_pulses(self, make, expected):
        assert make().n_pulses == expected

    def test_ramsey_angles(self):
        prog = ramsey(2 * US, 0.4)
        assert prog.protocol == 'ramsey' and prog.depth == 1 and prog.tau_s == 2 * US
        np.testing.assert_array_equal(prog.angles, [[0.0, HALF_PI, 0.0], [0.0, HALF_PI, 0.4]])

    def test_qsp_depth_from_angles(self):
        prog = _random_qsp(6, seed=4)
        assert prog.protocol == 'qsp' and prog.depth == 6

    def test_spin_echo_structure(self):
        prog = spin_echo(4 * US, 0.2)
        assert prog.protocol == 'spin_echo' and prog.depth == 2
        np.testing.assert_allclose(prog.tau_s, 2 * US, rtol=1e-15)
        np.testing.assert_array_equal(
            prog.angles, [[0.0, HALF_PI, 0.0], [HALF_PI, math.pi, -HALF_PI],
                          [0.0, HALF_PI, 0.2]])

    def test_cpmg_structure(self):
        # pi_y after the odd blocks: tau - pi - 2 tau - pi - ... - pi - tau, tau = t / 2n.
        prog = cpmg(3, 6 * US)
        assert prog.protocol == 'cpmg' and prog.depth == 6
        np.testing.assert_allclose(prog.tau_s, 1 * US, rtol=1e-15)
        pi_y = [HALF_PI, math.pi, -HALF_PI]
        identity = [0.0, 0.0, 0.0]
        np.testing.assert_array_equal(prog.angles[1:-1],
                                      [pi_y, identity, pi_y, identity, pi_y])

    def test_pi_y_is_rotation_about_y(self):
        # Rz(pi/2) Rx(pi) Rz(-pi/2) = Ry(pi) (as SU(2) matrices).
        def rot(axis, angle):
            return (math.cos(angle / 2) * np.eye(2) - 1j * math.sin(angle / 2) * axis)

        sx = np.array([[0, 1], [1, 0]])
        sy = np.array([[0, -1j], [1j, 0]])
        sz = np.diag([1, -1])
        u = rot(sz, HALF_PI) @ rot(sx, math.pi) @ rot(sz, -HALF_PI)
        np.testing.assert_allclose(u, rot(sy, math.pi), atol=1e-15)

    def test_builder_timing_options(self):
        prog = ramsey(1 * US, t_p_s=20 * NS, shots=5, operating_temperature_k=306.0)
        assert prog.t_p_s == 20e-9 and prog.shots == 5
        assert prog.mw_frequency_hz == resonant_frequency_hz(306.0)


class TestProgramValidationErrors:
    """Every malformed field raises ProgramError whose message names the field."""

    def test_error_hierarchy(self):
        assert issubclass(ProgramError, NVCoreError)
        assert issubclass(ProgramError, ValueError)

    @pytest.mark.parametrize('value', [
        pytest.param(math.nan, id='nan'),
        pytest.param(math.inf, id='inf'),
    ])
    def test_non_finite_tau(self, value):
        with pytest.raises(ProgramError, match='tau_s: expected a finite'):
            PulseProgram(**_kwargs(tau_s=value))

    @pytest.mark.parametrize('value', [
        pytest.param(math.nan, id='nan'),
        pytest.param(math.inf, id='inf'),
        pytest.param(-math.inf, id='-inf'),
    ])
    def test_non_finite_angle(self, value):
        angles = [[0.1, 0.2, 0.3], [0.4, value, 0.6], [0.7, 0.8, 0.9]]
        with pytest.raises(ProgramError, match='euler_rad: expected finite.*block 1, beta'):
            PulseProgram(**_kwargs(euler_rad=angles))

    @pytest.mark.parametrize('value', [
        pytest.param(0.0, id='zero'),
        pytest.param(-1e-6, id='negative'),
    ])
    def test_tau_not_positive(self, value):
        with pytest.raises(ProgramError, match='tau_s'):
            PulseProgram(**_kwargs(tau_s=value))

    def test_tau_too_long(self):
        with pytest.raises(ProgramError, match='tau_s'):
            PulseProgram(**_kwargs(tau_s=2 * MAX_TAU_S))

    def test_negative_pulse_time(self):
        with pytest.raises(ProgramError, match='t_p_s'):
            PulseProgram(**_kwargs(t_p_s=-50e-9))

    @pytest.mark.parametrize('name', [
        pytest.param('t_init_s', id='t_init'),
        pytest.param('t_read_s', id='t_read'),
        pytest.param('t_dead_s', id='t_dead'),
        pytest.param('t_dose_s', id='t_dose'),
    ])
    def test_negative_duration(self, name):
        with pytest.raises(ProgramError, match=name):
            PulseProgram(**_kwargs(**{name: -1e-6}))

    def test_non_finite_duration(self):
        with pytest.raises(ProgramError, match='t_read_s'):
            PulseProgram(**_kwargs(t_read_s=math.nan))

    @pytest.mark.parametrize('angles', [
        pytest.param([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], id='too-few-blocks'),
        pytest.param([[0.1, 0.2], [0.4, 0.5], [0.7, 0.8]], id='two-columns'),
        pytest.param([0.1, 0.2, 0.3], id='flat'),
        pytest.param(np.zeros((3, 3, 1)), id='three-dim'),
    ])
    def test_wrong_angle_shape(self, angles):
        with pytest.raises(ProgramError, match='euler_rad: expected shape'):
            PulseProgram(**_kwargs(euler_rad=angles))

    def test_ragged_angles(self):
        with pytest.raises(ProgramError, match='euler_rad'):
            PulseProgram(**_kwargs(euler_rad=[[0.1, 0.2, 0.3], [0.4, 0.5], [0.7, 0.8, 0.9]]))

    @pytest.mark.filterwarnings('ignore:Casting complex values to real')
    @pytest.mark.parametrize('angles', [
        pytest.param([['0.1', '0.2', '0.3'], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], id='str'),
        pytest.param([[True, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], id='bool'),
        pytest.param(np.array([[0.1 + 0.5j, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]]),
                     id='complex-array'),
    ])
    def test_non_real_angles(self, angles):
        with pytest.raises(ProgramError, match='euler_rad'):
            PulseProgram(**_kwargs(euler_rad=angles))

    def test_depth_above_max(self):
        depth = MAX_DEPTH + 1
        with pytest.raises(ProgramError, match='depth'):
            PulseProgram(**_kwargs(depth=depth, euler_rad=np.zeros((depth + 1, 3))))

    def test_depth_zero(self):
        with pytest.raises(ProgramError, match='depth'):
            PulseProgram(**_kwargs(depth=0, euler_rad=np.zeros((1, 3))))

    def test_negative_depth(self):
        with pytest.raises(ProgramError, match='depth'):
            PulseProgram(**_kwargs(depth=-2))

    def test_fractional_depth(self):
        with pytest.raises(ProgramError, match='depth: expected an integer'):
            PulseProgram(**_kwargs(depth=2.5))

    def test_bool_depth(self):
        with pytest.raises(ProgramError, match='depth: expected an integer'):
            PulseProgram(**_kwargs(depth=True, euler_rad=np.zeros((2, 3))))

    def test_bool_depth_from_json(self):
        text = json.dumps(_kwargs(depth=True, euler_rad=[[0, 0, 0], [0, 0, 0]]))
        with pytest.raises(ProgramError, match='depth: expected an integer'):
            PulseProgram.from_json(text)

    def test_zero_shots(self):
        with pytest.raises(ProgramError, match='shots'):
            PulseProgram(**_kwargs(shots=0))

    def test_bool_shots(self):
        with pytest.raises(ProgramError, match='shots'):
            PulseProgram(**_kwargs(shots=True))

    def test_string_tau(self):
        with pytest.raises(ProgramError, match='tau_s: expected a real number'):
            PulseProgram(**_kwargs(tau_s='1e-6'))

    def test_unknown_protocol(self):
        with pytest.raises(ProgramError, match='protocol'):
            PulseProgram(**_kwargs(protocol='hahn'))

    def test_non_string_protocol(self):
        with pytest.raises(ProgramError, match='protocol'):
            PulseProgram(**_kwargs(protocol=1))

    def test_ramsey_depth_not_one(self):
        with pytest.raises(ProgramError, match='depth: a ramsey program has depth 1'):
            PulseProgram(**_kwargs(protocol='ramsey'))

    def test_spin_echo_depth_not_two(self):
        with pytest.raises(ProgramError, match='depth: a spin_echo program has depth 2'):
            PulseProgram(**_kwargs(protocol='spin_echo', depth=4, euler_rad=np.zeros((5, 3))))

    def test_cpmg_odd_depth(self):
        with pytest.raises(ProgramError, match='depth: a cpmg program has an even depth'):
            PulseProgram(**_kwargs(protocol='cpmg', depth=3, euler_rad=np.zeros((4, 3))))

    def test_negative_frequency(self):
        with pytest.raises(ProgramError, match='mw_frequency_hz'):
            PulseProgram(**_kwargs(mw_frequency_hz=-1.0))

    def test_non_finite_frequency(self):
        with pytest.raises(ProgramError, match='mw_frequency_hz'):
            PulseProgram(**_kwargs(mw_frequency_hz=math.inf))

    def test_non_positive_operating_temperature(self):
        with pytest.raises(ProgramError, match='operating_temperature_k'):
            PulseProgram(**_kwargs(operating_temperature_k=0.0))

    def test_unknown_key_in_from_dict(self):
        with pytest.raises(ProgramError, match='tau_us'):
            PulseProgram.from_dict(_kwargs(tau_us=1.0))

    @pytest.mark.parametrize('key', [
        pytest.param('protocol', id='protocol'),
        pytest.param('tau_s', id='tau'),
        pytest.param('euler_rad', id='euler'),
    ])
    def test_missing_required_key(self, key):
        data = _kwargs()
        del data[key]
        with pytest.raises(ProgramError, match=f'{key}: required field is missing'):
            PulseProgram.from_dict(data)

    def test_from_dict_not_a_dict(self):
        with pytest.raises(ProgramError, match='program: expected a JSON object'):
            PulseProgram.from_dict([1, 2, 3])

    def test_invalid_json(self):
        with pytest.raises(ProgramError, match='program: invalid JSON'):
            PulseProgram.from_json('{"protocol": "ramsey", ')

    def test_json_array(self):
        with pytest.raises(ProgramError, match='program: expected a JSON object'):
            PulseProgram.from_json('[]')

    def test_depth_inference_from_non_sequence(self):
        data = _kwargs(euler_rad=3.0)
        del data['depth']
        with pytest.raises(ProgramError, match='euler_rad'):
            PulseProgram.from_dict(data)

    def test_unknown_field_in_replace(self):
        with pytest.raises(ProgramError, match='phase'):
            ramsey(1 * US).replace(phase=0.1)

    def test_replace_validates(self):
        with pytest.raises(ProgramError, match='tau_s'):
            ramsey(1 * US).replace(tau_s=-1.0)

    def test_unknown_builder_option(self):
        with pytest.raises(ProgramError, match='t_wait_s'):
            ramsey(1 * US, t_wait_s=1e-6)

    def test_qsp_builder_non_sequence(self):
        with pytest.raises(ProgramError, match='euler_rad'):
            qsp(1.0, 1 * US)

    @pytest.mark.parametrize('n_pi', [
        pytest.param(0, id='zero'),
        pytest.param(MAX_DEPTH // 2 + 1, id='too-many'),
        pytest.param(1.5, id='fractional'),
    ])
    def test_cpmg_bad_pulse_count(self, n_pi):
        with pytest.raises(ProgramError, match='n_pi'):
            cpmg(n_pi, 2 * US)

    def test_cpmg_bad_total_time(self):
        with pytest.raises(ProgramError, match='total_time_s'):
            cpmg(2, math.nan)
