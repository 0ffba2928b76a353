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
The device side without a device: the backend on the simulated device, the thin transport.

``PulseStreamerBackend`` keeps the backend contract of ``nv_core.simulation.Backend`` (arm,
batches with contiguous lab time, typed errors, a rejected program leaves the armed one), adds
the interlock on the shot as played, and counts the time between batches with a lab clock.
``PulseStreamerTransport`` is checked against a stand-in for the vendor's ``PulseStreamer``
class: the calls it makes (connect and read the device, the safe state as ``forceFinal`` then
``constant`` all 0), and every client error becoming a ``DeviceError``. The configuration is
checked against what the device says of itself; the simulated device reads its outputs back.
"""

import math

import numpy as np
from nv_core.errors import InterlockError, LimitError, NotArmedError
from nv_core.programs import qsp, ramsey
from nv_core.simulation import BackendLimits, make_trajectory
from nv_pulse_streamer.config import HardwareConfig
from nv_pulse_streamer.device import (check_device, Counter, DeviceInfo, PulseStreamerBackend,
                                      PulseStreamerTransport)
from nv_pulse_streamer.errors import DeviceError
from nv_pulse_streamer.simulated_device import (make_sample, SAFE_OUTPUTS, SIMULATED_INFO,
                                                SimulatedCounter, SimulatedPulseStreamer)
import pulsestreamer
import pytest

CONFIG = HardwareConfig()
F_MW = CONFIG.mw_source_frequency_hz


def backend(config=CONFIG, *, limits=None, lab_clock=None, seed=1, temperature_k=305.0):
    transport = SimulatedPulseStreamer()
    sample = make_sample(make_trajectory('constant', temperature_k=temperature_k),
                         np.random.default_rng(seed))
    return PulseStreamerBackend(config, transport, SimulatedCounter(transport, sample, config),
                                limits=limits, lab_clock=lab_clock)


def program(**options):
    return ramsey(1e-6, math.pi / 2, mw_frequency_hz=F_MW, **{'shots': 20000, **options})


class TestBatches:

    def test_batches_have_the_shots_and_contiguous_lab_time(self):
        device = backend()
        report = device.arm(program())
        first, second = device.run(), device.run(5000)
        assert (first.shots, second.shots) == (20000, 5000)
        assert (first.histogram.sum(), second.histogram.sum()) == (20000, 5000)
        assert (first.batch_seq, second.batch_seq) == (0, 1)
        assert first.lab_end_s == pytest.approx(20000 * report.cycle_time_s)
        assert second.lab_start_s == first.lab_end_s
        assert device.transport.n_runs == 5000            # repetitions, not an unrolled shot
        assert device.transport.sequence.getDuration() == device.compiled.period_ns

    def test_the_counts_are_the_fringe_of_the_sample(self):
        # Resonant Ramsey, readout phase pi/2: z ~ 0, so the mean count is (n0 + n1) / 2.
        device = backend(seed=4)
        device.arm(program(shots=400000))
        batch = device.run()
        mean = (np.arange(batch.histogram.size) * batch.histogram).sum() / batch.shots
        assert mean == pytest.approx(0.025, abs=0.0015)

    def test_a_new_program_plays_from_the_next_batch(self):
        device = backend()
        first = device.arm(program())
        device.start()
        second = device.arm(program(shots=1000))
        assert device.running_report is first
        batch = device.collect()
        assert batch.shots == 20000 and batch.program_hash == first.content_hash
        assert device.run().program_hash == second.content_hash

    def test_a_lab_clock_counts_the_time_between_batches(self):
        clock = iter([10.0, 12.5]).__next__
        device = backend(lab_clock=clock)
        report = device.arm(program())
        first = device.run()
        second = device.run()
        span = 20000 * report.cycle_time_s
        assert (first.lab_start_s, first.lab_end_s) == (0.0, pytest.approx(span))
        assert second.lab_start_s == pytest.approx(2.5)     # the gap counts
        assert second.lab_end_s == pytest.approx(2.5 + span)

    def test_a_sequence_with_one_pulse_is_simulated(self):
        # Only block 0 rotates: no free evolution between pulses, still counts.
        one = qsp([(0.0, math.pi, 0.0), (0.0, 0.0, 0.0)], 1e-6, mw_frequency_hz=F_MW,
                  shots=10000)
        device = backend()
        device.arm(one)
        batch = device.run()
        mean = (np.arange(batch.histogram.size) * batch.histogram).sum() / batch.shots
        assert mean == pytest.approx(0.02, abs=0.003)           # pi pulse: dark


class TestInterlockAsPlayed:

    def test_duration_pulses_count_with_their_real_length(self):
        # At 1 MHz a pi/2 lasts 250 ns: 500 ns of microwaves in a 3.35 us shot (0.15), while
        # the program's n_p t_p = 100 ns (0.03) passes the ceiling 0.05 of apply_limits.
        config = HardwareConfig(pulse_mode='duration', rabi_frequency_hz=1e6)
        device = backend(config, limits=BackendLimits(microwave_duty_max=0.05))
        with pytest.raises(InterlockError) as excinfo:
            device.arm(program())
        assert excinfo.value.field == 'microwave_duty'
        assert 'as played' in excinfo.value.reason

    def test_the_stretch_policy_meets_the_ceiling_as_played(self):
        config = HardwareConfig(pulse_mode='duration', rabi_frequency_hz=1e6)
        device = backend(config, limits=BackendLimits(microwave_duty_max=0.05,
                                                      on_duty_violation='stretch'))
        report = device.arm(program())
        pulses_ns = sum(p.off_ns - p.on_ns for p in device.compiled.pulses)
        assert pulses_ns == 500
        assert pulses_ns / device.compiled.period_ns <= 0.05
        assert report.cycle_time_s == pytest.approx(device.compiled.period_ns * 1e-9)

    def test_within_the_ceiling_as_played_passes(self):
        config = HardwareConfig(pulse_mode='duration', rabi_frequency_hz=1e6)
        device = backend(config, limits=BackendLimits(microwave_duty_max=0.16))
        device.arm(program())


class TestBatchErrors:

    def test_not_armed(self):
        with pytest.raises(NotArmedError):
            backend().start()

    def test_two_batches_at_once(self):
        device = backend()
        device.arm(program())
        device.start()
        with pytest.raises(DeviceError, match='already running'):
            device.start()

    def test_collect_without_a_batch(self):
        with pytest.raises(DeviceError, match='no batch running'):
            backend().collect()

    def test_shots_above_the_limit(self):
        device = backend(limits=BackendLimits(max_shots_per_batch=100))
        device.arm(program(shots=100))
        with pytest.raises(LimitError) as excinfo:
            device.start(101)
        assert excinfo.value.field == 'shots'

    def test_a_failing_device_is_a_device_error(self):
        device = backend()
        device.arm(program())
        device.transport.fail = 'stream'
        with pytest.raises(DeviceError, match='stream failed'):
            device.start()
        assert not device.running

    @pytest.mark.parametrize('values', [
        pytest.param(np.zeros(3, dtype=np.int64), id='too-few'),
        pytest.param(np.full(10, -1), id='negative'),
        pytest.param(np.zeros(10), id='floats'),
    ])
    def test_a_counter_returning_nonsense(self, values):
        class Broken(Counter):

            def start(self, shots):
                pass

            def counts(self):
                return values

        device = PulseStreamerBackend(CONFIG, SimulatedPulseStreamer(), Broken())
        device.arm(program(shots=10))
        with pytest.raises(DeviceError, match='the counter returned'):
            device.run()

    def test_a_batch_that_never_finishes_times_out(self):
        device = backend()
        device.transport.time_scale = 1e-6            # 20000 shots would take ~days
        device.arm(program())
        with pytest.raises(DeviceError, match='has not finished'):
            device.run(timeout_s=0.05)
        assert not device.running


class StandIn:
    """The vendor's ``PulseStreamer`` as far as the transport uses it (records the calls)."""

    instances = []
    fail = ''

    def __init__(self, address):
        self.address = address
        self.calls = []
        StandIn.instances.append(self)

    def _call(self, name, *args, **kwargs):
        if StandIn.fail == name:
            raise ConnectionError(f'{name}: connection refused')
        self.calls.append((name, args, kwargs))

    def setTrigger(self, **kwargs):      # noqa: N802 (the vendor's names)
        self._call('setTrigger', **kwargs)

    def stream(self, sequence, **kwargs):
        self._call('stream', sequence, **kwargs)

    def startNow(self):                  # noqa: N802
        self._call('startNow')

    def hasFinished(self):               # noqa: N802
        self._call('hasFinished')
        return True

    def forceFinal(self):                # noqa: N802
        self._call('forceFinal')

    def constant(self, state):
        self._call('constant', state)

    def getSerial(self):                 # noqa: N802
        self._call('getSerial')
        return '00:26:32:f0:11:07'

    def getFirmwareVersion(self):        # noqa: N802
        self._call('getFirmwareVersion')
        return '1.7.2'

    def getHardwareVersion(self):        # noqa: N802
        self._call('getHardwareVersion')
        return '8/2 rev 3'


@pytest.fixture
def stand_in(monkeypatch):
    StandIn.instances, StandIn.fail = [], ''
    monkeypatch.setattr(pulsestreamer, 'PulseStreamer', StandIn)
    return StandIn


class TestTransport:

    def test_the_calls(self, stand_in):
        transport = PulseStreamerTransport('192.0.2.7')
        assert not stand_in.instances                       # connects on first use
        sequence = pulsestreamer.Sequence()
        transport.stream(sequence, 1000)
        transport.start_now()
        assert transport.has_finished() is True
        transport.close()
        (device,) = stand_in.instances
        assert device.address == '192.0.2.7'
        names = [name for name, _, _ in device.calls]
        assert names == ['setTrigger', 'stream', 'startNow', 'hasFinished', 'forceFinal',
                         'constant']
        _, _, trigger = device.calls[0]
        assert trigger == {'start': pulsestreamer.TriggerStart.SOFTWARE,
                           'rearm': pulsestreamer.TriggerRearm.AUTO}
        _, args, kwargs = device.calls[1]
        assert args == (sequence,) and kwargs['n_runs'] == 1000
        assert kwargs['final'].getData() == pulsestreamer.OutputState.ZERO().getData()
        _, (state,), _ = device.calls[-1]
        assert state.getData() == pulsestreamer.OutputState.ZERO().getData()

    def test_connect_reads_the_device(self, stand_in):
        transport = PulseStreamerTransport('192.0.2.7')
        info = transport.connect()
        assert info == DeviceInfo(serial='00:26:32:f0:11:07', firmware='1.7.2',
                                  hardware='8/2 rev 3', digital_channels=8, analog_channels=2,
                                  analog_range_v=1.0)
        (device,) = stand_in.instances
        assert [name for name, _, _ in device.calls] == [
            'setTrigger', 'getSerial', 'getFirmwareVersion', 'getHardwareVersion']
        assert info.as_dict()['analog_range_v'] == '1'

    def test_the_safe_state_without_a_connection_calls_nothing(self, stand_in):
        transport = PulseStreamerTransport('192.0.2.7')
        transport.safe_state()
        transport.close()
        assert not stand_in.instances

    def test_a_lost_connection_in_close_is_a_device_error_and_disconnects(self, stand_in):
        transport = PulseStreamerTransport('192.0.2.7')
        transport.connect()
        stand_in.fail = 'forceFinal'
        with pytest.raises(DeviceError, match='forceFinal failed'):
            transport.close()
        stand_in.fail = ''
        transport.connect()                     # connects again: a new client
        assert len(stand_in.instances) == 2

    @pytest.mark.parametrize('call, step', [pytest.param('setTrigger', 'connect', id='connect'),
                                            pytest.param('stream', 'stream', id='stream')])
    def test_a_client_error_in_stream_is_a_device_error(self, stand_in, call, step):
        stand_in.fail = call
        transport = PulseStreamerTransport('192.0.2.7')
        with pytest.raises(DeviceError, match=f'{step} failed: {call}: connection refused'):
            transport.stream(pulsestreamer.Sequence(), 10)

    def test_a_client_error_in_start_is_a_device_error(self, stand_in):
        transport = PulseStreamerTransport('192.0.2.7')
        transport.stream(pulsestreamer.Sequence(), 10)
        stand_in.fail = 'startNow'
        with pytest.raises(DeviceError, match='startNow failed'):
            transport.start_now()

    def test_no_address(self):
        with pytest.raises(DeviceError, match='no device address'):
            PulseStreamerTransport('')


class TestDeviceChecks:

    def test_the_default_configuration_fits_the_pulse_streamer(self):
        check_device(CONFIG, SIMULATED_INFO)

    @pytest.mark.parametrize('info, config, text', [
        pytest.param(DeviceInfo('X', 'f', 'h', 4, 2, 1.0), HardwareConfig(laser_channel=5),
                     'laser_channel 5 is not one of its 4 digital outputs', id='digital'),
        pytest.param(DeviceInfo('X', 'f', 'h', 8, 1, 1.0), HardwareConfig(),
                     'q_channel 1 is not one of its 1 analog outputs', id='analog'),
        pytest.param(DeviceInfo('X', 'f', 'h', 8, 2, 0.25), HardwareConfig(amplitude_limit_v=0.5),
                     'amplitude_limit_v 0.5 V exceeds its analog range 0.25 V', id='range'),
    ])
    def test_a_configuration_the_device_cannot_play_fails_the_check(self, info, config, text):
        with pytest.raises(DeviceError, match='failed check of the device X') as caught:
            check_device(config, info)
        assert text in str(caught.value)

    def test_the_backend_checks_on_connect(self):
        transport = SimulatedPulseStreamer(info=DeviceInfo('X', 'f', 'h', 8, 1, 1.0))
        sample = make_sample(make_trajectory('constant', temperature_k=305.0),
                             np.random.default_rng(0))
        device = PulseStreamerBackend(CONFIG, transport,
                                      SimulatedCounter(transport, sample, CONFIG))
        with pytest.raises(DeviceError, match='q_channel 1'):
            device.connect()


class TestSafeState:

    def test_the_double_reads_back_what_plays(self):
        clock = [0.0]
        device = backend()
        device.transport = transport = SimulatedPulseStreamer(
            time_scale=1.0, clock=lambda: clock[0], initial_outputs=(0b11, 0.5, -0.5))
        device.counter.transport = transport
        assert transport.outputs() == (0b11, 0.5, -0.5)     # before: whatever was set
        device.arm(program(shots=1000))
        device.start()
        assert transport.outputs() is None                  # a sequence plays
        clock[0] = 1.0                                      # 1000 shots played
        assert transport.outputs() == SAFE_OUTPUTS          # the final state: all 0
        device.collect()
        device.start()
        clock[0] = 1.001
        device.safe()
        assert transport.outputs() == SAFE_OUTPUTS and transport.safe_at == 1.001
        assert not device.running                           # the batch is abandoned

    def test_a_lost_connection_fails_every_call(self):
        transport = SimulatedPulseStreamer()
        transport.fail = '*'
        for call in (transport.connect, transport.safe_state, transport.start_now,
                     transport.has_finished):
            with pytest.raises(DeviceError, match='device unreachable'):
                call()
