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
All five message types through nv_bridge (from_msg, to_msg): dict <-> message <-> CDR, duck types.

Messages decoded from an MCAP file by ``mcap_ros2`` are plain objects with attributes (arrays as
lists, tuples, ``array.array`` or numpy arrays); :func:`_duck` builds such objects from a real
message, and they must convert exactly as the message does. The msg -> dict half
(``nv_bridge.from_msg``) must work in a process where rclpy and the message packages cannot be
imported at all.
"""

import array
import json
import subprocess
import sys
import textwrap
import types

import numpy as np
from nv_bridge import from_msg, to_msg
from nv_bridge.from_msg import ConversionError, msg_to_dict, photon_counts_from_msg
from nv_bridge.to_msg import dict_to_msg, MESSAGE_CLASSES, photon_counts_to_msg, program_to_msg
from nv_core.errors import FieldError, HistogramError, NVCoreError, ProgramError
from nv_core.programs import PROGRAM_FIELDS, qsp, ramsey
from nv_msgs_py.msg import FisherDiagnostics, ProgramStatus, TemperatureEstimate
import pytest
from rclpy.serialization import deserialize_message, serialize_message


def _stamp(msg, sec=1_700_000_123, nanosec=456_789, frame_id='nv'):
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = nanosec
    msg.header.frame_id = frame_id
    return msg


def _program_msg():
    msg = program_to_msg(qsp([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], 1.5e-6),
                         program_id='lock/qsp-d2')
    return _stamp(msg)


def _counts_msg():
    msg = photon_counts_to_msg(ramsey(1e-6, shots=10), [7, 2, 1], batch_seq=3,
                               backend_instance_id='sim-1a2b', lab_time_start_s=1.5,
                               lab_time_end_s=1.75, program_id='r/3')
    _stamp(msg.program, sec=5)
    return _stamp(msg)


def _estimate_msg():
    return _stamp(TemperatureEstimate(
        mean_k=305.01, std_k=0.02, mode_k=305.0, modes=2, main_mode_probability=0.75,
        credible_level=0.95, credible_low_k=304.97,
        credible_high_k=305.05, outer_low_k=304.93, outer_high_k=305.09, shots_used=123456,
        lab_time_used_s=0.5, content_hash='ab' * 32))


def _fisher_msg():
    return _stamp(FisherDiagnostics(
        content_hash='cd' * 32, temperature_k=305.0, info_binary_per_shot_k2=1.5,
        info_photon_per_shot_k2=0.01, info_per_second_k2_s=2.5e3, info_per_photon_k2=0.4,
        eta_t_k_sqrt_hz=0.02, duty_cycle=0.3, gain_over_ramsey=1.05,
        cramer_rao_variance_k2=1e-4, posterior_variance_k2=float('nan'), efficiency=0.97,
        shots_used=2 ** 40))


def _status_msg():
    return _stamp(ProgramStatus(program_id='bad/1', content_hash='', accepted=False,
                                field='tau_s', reason='tau_s: expected 0 < tau_s'))


MESSAGES = [
    pytest.param(from_msg.PULSE_PROGRAM, _program_msg, id='PulseProgram'),
    pytest.param(from_msg.PHOTON_COUNTS, _counts_msg, id='PhotonCounts'),
    pytest.param(from_msg.TEMPERATURE_ESTIMATE, _estimate_msg, id='TemperatureEstimate'),
    pytest.param(from_msg.FISHER_DIAGNOSTICS, _fisher_msg, id='FisherDiagnostics'),
    pytest.param(from_msg.PROGRAM_STATUS, _status_msg, id='ProgramStatus'),
]
ARRAY_STYLES = [
    pytest.param(list, id='list'),
    pytest.param(tuple, id='tuple'),
    pytest.param(lambda v: array.array('d' if v and isinstance(v[0], float) else 'Q', v),
                 id='array.array'),
    pytest.param(np.asarray, id='numpy'),
]


def _duck(msg, array_style=list):
    """Plain object with the attributes of ``msg`` (what mcap_ros2 decodes), recursively."""
    fields = {}
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if hasattr(value, 'get_fields_and_field_types'):
            value = _duck(value, array_style)
        elif hasattr(value, '__len__') and not isinstance(value, str):
            value = array_style([v.item() if hasattr(v, 'item') else v for v in value])
        fields[name] = value
    return types.SimpleNamespace(**fields)


def _same(a, b):
    # Equality that treats NaN as equal to NaN (FisherDiagnostics carries one).
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class TestAllFiveTypes:

    def test_every_type_is_covered(self):
        assert sorted(from_msg.MSG_TO_DICT) == sorted(to_msg.DICT_TO_MSG) == sorted(
            from_msg.MESSAGE_FIELDS) == sorted(MESSAGE_CLASSES)
        assert len(MESSAGE_CLASSES) == 5

    @pytest.mark.parametrize('type_name', sorted(from_msg.MESSAGE_FIELDS))
    def test_field_table_is_the_message_definition(self, type_name):
        assert dict(from_msg.MESSAGE_FIELDS[type_name]) == \
            MESSAGE_CLASSES[type_name].get_fields_and_field_types()
        assert [n for n, _ in from_msg.MESSAGE_FIELDS[type_name]] == \
            list(MESSAGE_CLASSES[type_name].get_fields_and_field_types())

    @pytest.mark.parametrize('type_name, make', MESSAGES)
    def test_msg_dict_msg_cdr_round_trip(self, type_name, make):
        msg = make()
        data = msg_to_dict(type_name, msg)
        json.dumps(data)                                   # plain, JSON-serialisable
        back = dict_to_msg(type_name, data)
        assert type(back) is type(msg)
        cdr = deserialize_message(serialize_message(back), type(msg))
        assert _same(msg_to_dict(type_name, cdr), data)
        assert data['header'] == {'stamp_ns': 1_700_000_123_000_456_789, 'frame_id': 'nv'}

    @pytest.mark.parametrize('style', ARRAY_STYLES)
    @pytest.mark.parametrize('type_name, make', MESSAGES)
    def test_duck_typed_objects_convert_like_messages(self, type_name, make, style):
        msg = make()
        assert _same(msg_to_dict(type_name, _duck(msg, style)), msg_to_dict(type_name, msg))

    def test_program_dict_has_the_core_keys(self):
        data = msg_to_dict(from_msg.PULSE_PROGRAM, _program_msg())
        assert tuple(data['program']) == PROGRAM_FIELDS
        assert data['program_id'] == 'lock/qsp-d2'
        assert data['program']['euler_rad'][2] == [0.7, 0.8, 0.9]

    def test_counts_embed_the_program_record(self):
        data = msg_to_dict(from_msg.PHOTON_COUNTS, _counts_msg())
        assert data['program']['header']['stamp_ns'] == 5 * 10 ** 9 + 456_789
        assert data['program']['program'] == ramsey(1e-6, shots=10).to_dict()
        assert (data['shots'], data['count_histogram'], data['total_photons']) == \
            (10, [7, 2, 1], 4)

    def test_unknown_type(self):
        with pytest.raises(ConversionError) as info:
            msg_to_dict('nv_msgs_py/msg/Nothing', object())
        assert info.value.field == 'type'


class TestErrors:

    def test_errors_sit_under_the_core_root(self):
        assert issubclass(ConversionError, FieldError)
        assert issubclass(from_msg.ProgramConversionError, ProgramError)
        assert issubclass(ConversionError, NVCoreError)

    def test_missing_attribute_names_the_field(self):
        duck = _duck(_estimate_msg())
        del duck.mode_k
        with pytest.raises(ConversionError) as info:
            msg_to_dict(from_msg.TEMPERATURE_ESTIMATE, duck)
        assert info.value.field == 'mode_k'

    def test_estimate_of_an_older_schema_reads_nan_for_the_added_fields(self):
        # A recording made before outer_low_k / outer_high_k existed decodes without them.
        duck = _duck(_estimate_msg())
        del duck.outer_low_k, duck.outer_high_k
        record = msg_to_dict(from_msg.TEMPERATURE_ESTIMATE, duck)
        assert np.isnan(record['outer_low_k']) and np.isnan(record['outer_high_k'])
        assert record['credible_low_k'] == 304.97 and record['mean_k'] == 305.01

    @pytest.mark.parametrize('type_name, make, field, value', [
        pytest.param(from_msg.TEMPERATURE_ESTIMATE, _estimate_msg, 'modes', 2 ** 32,
                     id='modes-beyond-uint32'),
        pytest.param(from_msg.TEMPERATURE_ESTIMATE, _estimate_msg, 'main_mode_probability',
                     None, id='main-mode-probability-none'),
        pytest.param(from_msg.FISHER_DIAGNOSTICS, _fisher_msg, 'efficiency', '0.9',
                     id='efficiency-text'),
        pytest.param(from_msg.FISHER_DIAGNOSTICS, _fisher_msg, 'shots_used', -1,
                     id='shots-used-negative'),
    ])
    def test_bad_value_of_an_estimator_field(self, type_name, make, field, value):
        duck = _duck(make())
        setattr(duck, field, value)
        with pytest.raises(ConversionError) as info:
            msg_to_dict(type_name, duck)
        assert info.value.field == field

    def test_text_for_a_number_names_the_field(self):
        duck = _duck(_fisher_msg())
        duck.duty_cycle = '0.3'
        with pytest.raises(ConversionError) as info:
            msg_to_dict(from_msg.FISHER_DIAGNOSTICS, duck)
        assert info.value.field == 'duty_cycle'

    def test_dict_with_an_unknown_key(self):
        data = msg_to_dict(from_msg.PROGRAM_STATUS, _status_msg())
        data['colour'] = 'blue'
        with pytest.raises(ConversionError) as info:
            dict_to_msg(from_msg.PROGRAM_STATUS, data)
        assert info.value.field == 'colour'

    def test_negative_count_for_a_uint64(self):
        data = msg_to_dict(from_msg.PHOTON_COUNTS, _counts_msg())
        data['count_histogram'] = [7, -2, 1]
        with pytest.raises(ConversionError) as info:
            dict_to_msg(from_msg.PHOTON_COUNTS, data)
        assert info.value.field == 'count_histogram[1]'


class TestCountBatches:

    def test_valid_batch(self):
        batch = photon_counts_from_msg(_duck(_counts_msg(), np.asarray))
        assert batch.program.to_dict() == ramsey(1e-6, shots=10).to_dict()
        np.testing.assert_array_equal(batch.histogram, [7, 2, 1])
        assert batch.batch_seq == 3
        assert batch.backend_instance_id == 'sim-1a2b'

    @pytest.mark.parametrize('field, value', [
        pytest.param('shots', 11, id='shots'),
        pytest.param('total_photons', 5, id='total_photons'),
        pytest.param('count_histogram', [], id='empty-histogram'),
    ])
    def test_inconsistent_batch_names_the_field(self, field, value):
        msg = _counts_msg()
        setattr(msg, field, value)
        with pytest.raises(ConversionError) as info:
            photon_counts_from_msg(msg)
        assert info.value.field == field

    def test_bad_embedded_program_names_the_program_field(self):
        msg = _counts_msg()
        msg.program.tau_s = -1e-6
        with pytest.raises(ProgramError) as info:
            photon_counts_from_msg(msg)
        assert info.value.field == 'tau_s'

    def test_histogram_is_validated_when_sent(self):
        with pytest.raises(HistogramError):
            photon_counts_to_msg(ramsey(1e-6), [1.5, 2], batch_seq=0)


ROS_FREE_SCRIPT = textwrap.dedent("""
    import json
    import sys
    import types

    BLOCKED = ('rclpy', 'nv_msgs_py', 'rosidl_runtime_py', 'rosidl_parser', 'std_msgs',
               'builtin_interfaces', 'rcl_interfaces', 'diagnostic_msgs', 'sensor_msgs')
    for name in BLOCKED:
        sys.modules[name] = None          # any import of them raises ImportError
    try:
        import nv_bridge.to_msg      # noqa: F401 (needs the message classes)
    except ImportError:
        blocked = True
    else:
        blocked = False

    from nv_bridge import from_msg

    def ns(**kw):
        return types.SimpleNamespace(**kw)

    header = ns(stamp=ns(sec=3, nanosec=7), frame_id='nv')
    program = ns(header=header, program_id='p', content_hash='', protocol='ramsey', depth=1,
                 tau_s=1e-6, t_p_s=5e-8, alpha_rad=(0.0, 0.0), beta_rad=[1.5707963267948966,
                 1.5707963267948966], gamma_rad=(0.0, 0.0), mw_frequency_hz=2.87e9,
                 operating_temperature_k=305.0, t_init_s=2e-6, t_read_s=3e-7, t_dead_s=0.0,
                 t_dose_s=0.0, shots=3)
    counts = ns(header=header, program=program, backend_instance_id='b1', batch_seq=0, shots=3,
                count_histogram=[2, 1], total_photons=1, lab_time_start_s=0.0,
                lab_time_end_s=1e-5)
    out = {name: from_msg.msg_to_dict(name, msg) for name, msg in (
        (from_msg.PULSE_PROGRAM, program), (from_msg.PHOTON_COUNTS, counts))}
    out['valid'] = from_msg.program_from_msg(program).shots
    out['batch'] = from_msg.photon_counts_from_msg(counts).histogram.tolist()
    program.t_init_s = 0.0
    try:
        from_msg.program_from_msg(program)
    except from_msg.ProgramConversionError as error:
        out['unset'] = error.field
    out['blocked'] = blocked
    out['ros_loaded'] = sorted(n for n in BLOCKED if sys.modules.get(n) is not None)
    print(json.dumps(out))
""")


def test_records_work_without_rclpy_and_the_messages():
    done = subprocess.run([sys.executable, '-c', ROS_FREE_SCRIPT], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out['blocked'] is True            # the block works: the ROS half cannot load
    assert out['ros_loaded'] == []
    assert out[from_msg.PULSE_PROGRAM]['program']['euler_rad'][1][1] == 1.5707963267948966
    assert out[from_msg.PHOTON_COUNTS]['count_histogram'] == [2, 1]
    assert (out['valid'], out['batch'], out['unset']) == (3, [2, 1], 't_init_s')


@pytest.mark.parametrize('lab_s', [0.0, 1e-9, 0.5, 1.0 - 4e-10, 3.25, 86_400.123456789])
def test_lab_time_msg_is_rclpy_time(lab_s):
    from nv_bridge.to_msg import lab_time_msg
    from rclpy.time import Time

    msg = lab_time_msg(lab_s)
    assert (msg.sec, msg.nanosec) == (Time(nanoseconds=int(round(lab_s * 1e9))).to_msg().sec,
                                      Time(nanoseconds=int(round(lab_s * 1e9))).to_msg().nanosec)
    assert 0 <= msg.nanosec < 10 ** 9


def test_estimate_to_msg_carries_every_field_of_the_summary():
    from nv_core.inference import TemperatureFilter

    posterior = TemperatureFilter()
    posterior.update(ramsey(1e-6, 1.5), np.array([900, 80, 20]))
    summary = posterior.summary()
    msg = to_msg.estimate_to_msg(summary)
    for name in to_msg.ESTIMATE_FIELDS:
        assert getattr(msg, name) == getattr(summary, name), name
    # Every field of the message but the header comes from the summary.
    fields = set(TemperatureEstimate.get_fields_and_field_types()) - {'header'}
    assert fields == set(to_msg.ESTIMATE_FIELDS)
