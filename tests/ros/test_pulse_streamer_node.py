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
The Pulse Streamer driver node with its doubles, in real processes.

The closed loop of the demo with the driver in place of the simulated backend (sequencer +
``pulse_streamer`` with ``transport:=double`` + estimator): the fake device plays the compiled
sequences, the counter double returns the counts of a simulated sample for what was played
(decoded from the sequence), and the estimate converges on the true temperature as it does
with the simulated backend. Also: a program the device cannot play is rejected with the field
on ``program_status`` and the node keeps running; a device transport without a counter is
refused at start.
"""

from pathlib import Path
import subprocess

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from nv_bridge.conversions import program_to_msg
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS, STATUS_QOS
from nv_core.programs import ramsey, resonant_frequency_hz
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
import pytest
from sensor_msgs.msg import Temperature

#: A real-time loop driven by the probe's clock: alone, after the parallel part.
pytestmark = pytest.mark.serial

CONFIG = Path(get_package_share_directory('nv_pulse_streamer')) / 'config' / \
    'pulse_streamer.yaml'
TRUE_K = 305.3
ZERO_C = 273.15
#: The shipped configuration, with a drive fast enough for the localisation's first stages
#: (pulse centres >= 16 ns apart: 10 ns pulses at 50 MHz, a 2 ns I/Q settle and hold) and a
#: source that reaches the search range [300, 310] K by phase advance.
DOUBLE = ('--params-file', str(CONFIG), '-p', 'transport:=double', '-p',
          f'double_true_temperature_k:={TRUE_K}', '-p', 'double_seed:=5', '-p',
          'rabi_frequency_hz:=50.0e6', '-p', 'iq_settle_s:=2.0e-9', '-p', 'iq_hold_s:=2.0e-9',
          '-p', 'max_detuning_hz:=15.0e6')
SEQUENCER = ('-p', 'protocol:=qsp', '-p', 'depth:=3', '-p', 't_p_s:=10.0e-9', '-p',
             'shots:=20000', '-p', 'search_low_k:=300.0', '-p', 'search_high_k:=310.0')


def test_the_loop_converges_with_the_driver_and_its_doubles(ros_processes, ros_probe):
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
    truth = ros_probe.subscribe(Temperature, '/nv/sim/true_temperature', COUNTS_QOS)
    driver = ros_processes.start('nv_pulse_streamer', 'pulse_streamer', *DOUBLE)
    for topic in ('/nv/program_status', '/nv/counts', '/nv/sim/true_temperature'):
        ros_probe.wait_for_publishers(topic)
    estimator = ros_processes.start('nv_estimator', 'estimator', '-p', 'prior_low_k:=300.0',
                                    '-p', 'prior_high_k:=310.0')
    sequencer = ros_processes.start('nv_sequencer', 'sequencer', *SEQUENCER)
    sequencer.wait_for_log('fringe localised', timeout=60.0)
    localised = len(estimates)
    ros_probe.spin_until(lambda: len(estimates) >= localised + 40, timeout=60.0,
                         what='40 estimates after the hand-over')
    # Every program the loop sent was playable: accepted, none rejected.
    assert statuses.messages and all(s.accepted for s in statuses.messages), \
        [(s.program_id, s.field, s.reason) for s in statuses.messages if not s.accepted]
    # The counts carry the program as played (tau in whole ns) and contiguous lab time.
    assert {round(c.program.tau_s * 1e9, 6) % 1.0 for c in counts.messages} == {0.0}
    seqs = [c.batch_seq for c in counts.messages]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert {round(t.temperature + ZERO_C, 9) for t in truth.messages} == {TRUE_K}
    hold = estimates.messages[-20:]
    covered = [e.credible_low_k <= TRUE_K <= e.credible_high_k for e in hold]
    assert sum(covered) >= 0.8 * len(covered), sum(covered)
    last = hold[-1]
    assert last.modes == 1
    assert abs(last.mean_k - TRUE_K) < 4.0 * last.std_k
    assert last.std_k < 0.01
    for process in (driver, estimator, sequencer):
        assert process.returncode is None


def test_a_program_the_device_cannot_play_is_rejected_with_its_field(ros_processes,
                                                                     ros_probe):
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    driver = ros_processes.start('nv_pulse_streamer', 'pulse_streamer', '--params-file',
                                 str(CONFIG), '-p', 'transport:=double', '-p',
                                 'double_time_scale:=0.0')
    driver.wait_for_log('pulse_streamer started')
    ros_probe.wait_for_subscribers(publisher)
    f_mw = resonant_frequency_hz(305.0)
    # Pulse centres 30 ns apart with 50 ns pulses: the switch cannot open twice.
    bad = program_to_msg(ramsey(30e-9, 0.0, mw_frequency_hz=f_mw), program_id='bad')
    publisher.publish(bad)
    ros_probe.spin_until(lambda: len(statuses) >= 1, what='the status of the bad program')
    status = statuses.messages[0]
    assert (status.program_id, status.accepted, status.field) == ('bad', False, 'tau_s')
    assert 'apart' in status.reason
    good = program_to_msg(ramsey(1e-6, 0.0, mw_frequency_hz=f_mw, shots=5000),
                          program_id='good')
    publisher.publish(good)
    ros_probe.spin_until(lambda: len(statuses) >= 2 and len(counts) >= 3,
                         what='the good program running')
    assert statuses.messages[1].accepted and statuses.messages[1].program_id == 'good'
    assert {c.program.program_id for c in counts.messages} == {'good'}
    assert driver.returncode is None


def test_a_device_transport_needs_a_counter(ros_domain):
    path = Path(get_package_prefix('nv_pulse_streamer')) / 'lib' / 'nv_pulse_streamer' / \
        'pulse_streamer'
    done = subprocess.run([str(path), '--ros-args', '-p', 'address:=192.0.2.1'],
                          capture_output=True, text=True, timeout=60, env=ros_domain.env)
    assert done.returncode == 2, done.stderr
    assert 'counter_class' in done.stderr
