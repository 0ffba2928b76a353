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
The Pulse Streamer driver node on its simulated device, in real processes.

The closed loop of the demo with the driver in place of the simulated backend (sequencer +
``pulse_streamer`` with ``transport:=simulated`` + estimator): the simulated Pulse Streamer
plays the compiled sequences, the simulated counter returns the counts of a simulated sample
for what was played (decoded from the sequence), and the estimate converges on the true
temperature as it does with the simulated backend (the same loop is run on it too). Also: a
program the device cannot play is rejected with the field on ``program_status`` and the node
keeps running; a device transport without a counter is refused at start. The driver is a
managed node (its states, errors and safe state: test_pulse_streamer_lifecycle.py): here it
is brought up through its lifecycle services, the loop's first program arriving before.
"""

from pathlib import Path
import subprocess

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from nv_bridge.lifecycle import LifecycleClient
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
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
#: The driver node (a managed node: brought up by the tests as the launch file does).
DRIVER = '/nv/nv_pulse_streamer'
#: Converged: the posterior standard deviation below this [K] (~0.004 K after 40 batches).
CONVERGED_K = 0.006
ZERO_C = 273.15
#: The backend runs the programs of the test's probe (``/nv_test_probe``, root namespace) and
#: of the sequencer (its default ``program_sources`` trusts only the sequencer).
TRUST_PROBE = ('-p', 'program_sources:=[nv_sequencer, /nv_test_probe]')
#: The shipped configuration, with a drive fast enough for the localisation's first stages
#: (pulse centres >= 16 ns apart: 10 ns pulses at 50 MHz, a 2 ns I/Q settle and hold) and a
#: source that reaches the search range [300, 310] K by phase advance.
SIMULATED = ('--params-file', str(CONFIG), '-p', 'transport:=simulated', '-p',
             f'simulated_true_temperature_k:={TRUE_K}', '-p', 'simulated_seed:=5', '-p',
             'rabi_frequency_hz:=50.0e6', '-p', 'iq_settle_s:=2.0e-9', '-p',
             'iq_hold_s:=2.0e-9', '-p', 'max_detuning_hz:=15.0e6')
SEQUENCER = ('-p', 'protocol:=qsp', '-p', 'depth:=3', '-p', 't_p_s:=10.0e-9', '-p',
             'shots:=20000', '-p', 'search_low_k:=300.0', '-p', 'search_high_k:=310.0')


def _run_loop(ros_processes, ros_probe, backend):
    """Run the loop on ``backend`` (the driver or the simulated one); return what it did."""
    inboxes = {'estimates': (TemperatureEstimate, '/nv/estimate', RESULTS_QOS),
               'statuses': (ProgramStatus, '/nv/program_status', STATUS_QOS),
               'counts': (PhotonCounts, '/nv/counts', COUNTS_QOS),
               'truth': (Temperature, '/nv/sim/true_temperature', COUNTS_QOS)}
    got = {name: ros_probe.subscribe(*spec) for name, spec in inboxes.items()}
    if backend == 'pulse_streamer':
        started = ros_processes.start('nv_pulse_streamer', 'nv-pulse-streamer', *SIMULATED)
    else:
        started = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p',
                                      f'true_temperature_k:={TRUE_K}', '-p', 'seed:=5')
    for topic in ('/nv/program_status', '/nv/counts', '/nv/sim/true_temperature'):
        ros_probe.wait_for_publishers(topic)
    estimator = ros_processes.start('nv_estimator', 'nv-estimator', '-p', 'prior_low_k:=300.0',
                                    '-p', 'prior_high_k:=310.0')
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', *SEQUENCER)
    if backend == 'pulse_streamer':
        # The managed driver starts unconfigured: it refuses the sequencer's first program
        # (backend_state), the sequencer keeps it (no fallback), and once brought up (as the
        # launch file and nv-suite do) the driver judges that latest program.
        statuses = got['statuses'].messages
        ros_probe.spin_until(lambda: statuses, what="the driver's answer while unconfigured")
        assert (statuses[0].accepted, statuses[0].field) == (False, 'backend_state')
        sequencer.wait_for_log('the backend does not serve programs yet')
        assert LifecycleClient(ros_probe.node, DRIVER).bring_up(ros_probe.executor) == 'active'
    sequencer.wait_for_log('fringe localised', timeout=60.0)
    estimates = got['estimates'].messages
    ros_probe.spin_until(lambda: estimates and estimates[-1].std_k < CONVERGED_K,
                         timeout=60.0, what=f'an estimate with std < {CONVERGED_K} K')
    for process in (started, estimator, sequencer):
        assert process.returncode is None, process.log()
    ros_processes.stop_all()
    return {name: inbox.messages for name, inbox in got.items()}


def test_the_loop_converges_with_the_driver_on_its_simulated_device(ros_processes, ros_probe):
    run = _run_loop(ros_processes, ros_probe, 'pulse_streamer')
    # Every program the loop sent was playable: accepted, none rejected (but the first one,
    # while the driver was unconfigured, which it then accepted: no fallback in between).
    first, *rest = run['statuses']
    assert rest[0].program_id == first.program_id and rest[0].accepted
    assert all(s.accepted for s in rest), \
        [(s.program_id, s.field, s.reason) for s in rest if not s.accepted]
    assert not [s for s in rest if s.program_id.startswith('fallback/')]
    # The counts carry the program as played (tau in whole ns) and contiguous lab time.
    assert {round(c.program.tau_s * 1e9, 6) % 1.0 for c in run['counts']} == {0.0}
    seqs = [c.batch_seq for c in run['counts']]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    ends = [c.lab_time_end_s for c in run['counts']]
    assert all(b.lab_time_start_s == a for a, b in zip(ends, run['counts'][1:]))
    assert {round(t.temperature + ZERO_C, 9) for t in run['truth']} == {TRUE_K}
    # Converged: one mode, within 4 standard deviations of the truth (the statistics of
    # many seeded runs, unbiased and honest, are in tests/nv_pulse_streamer/
    # test_closed_loop_simulated.py; here one run of real processes, whose timing no seed
    # fixes: the last 20 estimates are strongly correlated, so no coverage count).
    last = run['estimates'][-1]
    assert last.modes == 1 and last.main_mode_probability > 0.99
    assert abs(last.mean_k - TRUE_K) < 4.0 * last.std_k, (last.mean_k, last.std_k)
    # As with the simulated backend: the same loop on it converges with about as many shots
    # (same programs, same shots per batch).
    sim = _run_loop(ros_processes, ros_probe, 'sim_backend')
    sim_last = sim['estimates'][-1]
    assert abs(sim_last.mean_k - TRUE_K) < 4.0 * sim_last.std_k
    assert 0.5 < last.shots_used / sim_last.shots_used < 2.0, \
        (last.shots_used, sim_last.shots_used)


def test_a_program_the_device_cannot_play_is_rejected_with_its_field(ros_processes,
                                                                     ros_probe):
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    driver = ros_processes.start('nv_pulse_streamer', 'nv-pulse-streamer', '--params-file',
                                 str(CONFIG), '-p', 'transport:=simulated', '-p',
                                 'simulated_time_scale:=0.0', *TRUST_PROBE)
    driver.wait_for_log('pulse_streamer started')
    assert LifecycleClient(ros_probe.node, DRIVER).bring_up(ros_probe.executor) == 'active'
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
        'nv-pulse-streamer'
    done = subprocess.run([str(path), '--ros-args', '-p', 'address:=192.0.2.1'],
                          capture_output=True, text=True, timeout=60, env=ros_domain.env)
    assert done.returncode == 2, done.stderr
    assert 'counter_class' in done.stderr


class TestSimulatedTrajectory:

    VALUES = {'simulated_trajectory_waypoints': [0.0], 'simulated_ramp_k_per_s': 0.0,
              'simulated_true_temperature_k': 305.0}

    def test_waypoints_ramp_and_constant(self):
        from nv_pulse_streamer.pulse_streamer_node import simulated_trajectory

        steps = simulated_trajectory({**self.VALUES, 'simulated_trajectory_waypoints':
                                      [0.0, 304.5, 10.0, 305.5]})
        assert (steps.temperature_k(5.0), steps.temperature_k(20.0)) == (305.0, 305.5)
        ramp = simulated_trajectory({**self.VALUES, 'simulated_ramp_k_per_s': 0.1})
        assert ramp.temperature_k(10.0) == pytest.approx(306.0)
        assert simulated_trajectory(self.VALUES).temperature_k(99.0) == 305.0

    @pytest.mark.parametrize('changes, field', [
        pytest.param({'simulated_trajectory_waypoints': [0.0, 304.5, 1.0]},
                     'simulated_trajectory_waypoints', id='odd-length'),
        pytest.param({'simulated_trajectory_waypoints': [0.0, 304.5],
                      'simulated_ramp_k_per_s': 0.1}, 'simulated_ramp_k_per_s', id='both'),
    ])
    def test_refused(self, changes, field):
        from nv_core.errors import FieldError
        from nv_pulse_streamer.pulse_streamer_node import simulated_trajectory

        with pytest.raises(FieldError) as excinfo:
            simulated_trajectory({**self.VALUES, **changes})
        assert excinfo.value.field == field
