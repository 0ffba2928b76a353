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
The Pulse Streamer driver as a managed node, on its device double.

The driver (``transport:=simulated``) runs in the test's process, in the probe's executor, and
is driven through its lifecycle services (``nv_bridge.lifecycle.LifecycleClient``: the calls of
``ros2 lifecycle set``), so that the double's outputs can be read back at each state: the
double starts with the laser high and I at 0.3 V (what a previous program left), and must be
at the safe state (digital low, 0 V) from ``configure`` on whenever nothing is served. Every
transition; a program while unconfigured or inactive (rejected, field ``backend_state``, then
judged at ``activate``); no counts while inactive; the safe state within 100 ms of a
``deactivate`` and of an error in the middle of a batch (timed on the double's clock against
the moment of the request or of the fault); a lost connection; a failed device check; the
device-bound parameters read-only while configured. The process and ``python -m
nv_bridge.lifecycle`` are checked at the end.
"""

import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.lifecycle import LifecycleClient
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.programs import ramsey, resonant_frequency_hz
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_pulse_streamer import pulse_streamer_node
from nv_pulse_streamer.device import DeviceInfo
from nv_pulse_streamer.simulated_device import SAFE_OUTPUTS, SimulatedPulseStreamer
import pytest
from rclpy.parameter import Parameter

NODE = '/nv/nv_pulse_streamer'
#: What a previous program left on the outputs: the laser (channel 0) high, I at 0.3 V.
LEFT_ON = (0b1, 0.3, 0.0)
#: The acceptance bound: the safe state within this of a deactivate or an error [s].
SAFE_WITHIN_S = 0.1
F_MW = resonant_frequency_hz(305.0)


def _program(program_id, shots=2000):
    return program_to_msg(ramsey(1e-6, 0.0, mw_frequency_hz=F_MW, shots=shots),
                          program_id=program_id)


class Rig:
    """The driver in the probe's executor, its doubles, and what the probe receives."""

    def __init__(self, probe, monkeypatch, *, time_scale=0.0, info=None, **parameters):
        self.probe = probe
        self.doubles = []
        #: What the doubles made from now on fail (``'*'``: a device that cannot be reached).
        self.fail_new = ''

        def double(**options):
            made = SimulatedPulseStreamer(initial_outputs=LEFT_ON,
                                          **({'info': info} if info else {}), **options)
            made.fail = self.fail_new
            self.doubles.append(made)
            return made

        monkeypatch.setattr(pulse_streamer_node, 'SimulatedPulseStreamer', double)
        overrides = [Parameter('transport', value='simulated'),
                     Parameter('simulated_time_scale', value=time_scale),
                     Parameter('program_sources', value=['/nv_test_probe'])]
        overrides += [Parameter(name, value=value) for name, value in parameters.items()]
        self.node = pulse_streamer_node.PulseStreamerNode(
            context=probe.context, parameter_overrides=overrides)
        probe.executor.add_node(self.node)
        self.client = LifecycleClient(probe.node, NODE)
        self.counts = probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
        self.statuses = probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
        self.diagnostics = probe.subscribe(DiagnosticArray, '/diagnostics', 10)
        self.programs = probe.publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
        probe.wait_for_subscribers(self.programs)

    @property
    def double(self):
        return self.doubles[-1]

    def state(self):
        return self.client.state(self.probe.executor)

    def change(self, transition):
        return self.client.change(transition, self.probe.executor)

    def send(self, program_id, shots=2000):
        """Publish a program; return its status."""
        before = len(self.statuses)
        self.programs.publish(_program(program_id, shots))
        self.probe.spin_until(lambda: len(self.statuses) > before,
                              what=f'the status of {program_id}')
        (status,) = [s for s in self.statuses.messages[before:] if s.program_id == program_id]
        return status

    def next_diagnostics(self):
        """Spin until the driver's next /diagnostics; return its status."""
        before = len(self.diagnostics)
        self.probe.spin_until(lambda: any(
            a.status[0].name == NODE for a in self.diagnostics.messages[before:]),
            what='the next /diagnostics')
        return [a for a in self.diagnostics.messages[before:] if a.status[0].name == NODE][-1] \
            .status[0]

    def close(self):
        self.probe.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def rig(ros_probe, monkeypatch):
    made = []

    def make(**options):
        made.append(Rig(ros_probe, monkeypatch, **options))
        return made[-1]

    yield make
    for each in made:
        each.close()


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def test_every_transition_and_the_outputs_at_each_state(rig):
    r = rig()
    assert r.state() == 'unconfigured' and not r.doubles          # no connection
    status = r.send('early')
    assert (status.accepted, status.field) == (False, 'backend_state')
    assert status.reason.startswith('backend_state: unconfigured')

    assert r.change('configure') and r.state() == 'inactive'
    (double,) = r.doubles
    assert double.connected and double.outputs() == SAFE_OUTPUTS  # LEFT_ON is gone
    diagnostics = r.next_diagnostics()
    assert diagnostics.level == DiagnosticStatus.OK
    assert _values(diagnostics) == {
        'state': 'inactive', 'serial': 'SIM-0001', 'firmware': 'simulated',
        'hardware': 'simulated 8/2', 'digital_channels': '8', 'analog_channels': '2',
        'analog_range_v': '1'}
    status = r.send('while-inactive')
    assert (status.accepted, status.field) == (False, 'backend_state')
    assert status.reason.startswith('backend_state: inactive')
    r.next_diagnostics()                        # a second at inactive: no batch, no counts
    assert len(r.counts) == 0 and double.streams == 0

    before = len(r.statuses)
    assert r.change('activate') and r.state() == 'active'
    r.probe.spin_until(lambda: len(r.counts) >= 3, what='batches once active')
    (judged,) = r.statuses.messages[before:]
    assert (judged.program_id, judged.accepted) == ('while-inactive', True)   # the latest one
    assert {c.program.program_id for c in r.counts.messages} == {'while-inactive'}
    instance = r.counts.messages[0].backend_instance_id

    t0 = time.monotonic()
    assert r.change('deactivate') and r.state() == 'inactive'
    assert double.outputs() == SAFE_OUTPUTS and double.safe_at - t0 <= SAFE_WITHIN_S
    print(f'safe state {1e3 * (double.safe_at - t0):.2f} ms after the deactivate request')
    seen = len(r.counts)
    assert _values(r.next_diagnostics())['state'] == 'inactive'
    r.next_diagnostics()
    assert len(r.counts) == seen                # nothing published while inactive
    assert r.send('again-inactive').reason.startswith('backend_state: inactive')

    assert r.change('activate')                 # the latest program is judged again
    r.probe.spin_until(lambda: len(r.counts) >= seen + 3, what='batches again')
    after = r.counts.messages[seen:]
    assert {c.backend_instance_id for c in after} == {instance}
    seqs = [c.batch_seq for c in r.counts.messages]
    assert seqs == list(range(len(seqs)))       # batch_seq goes on: the same session

    assert r.change('deactivate') and r.change('cleanup') and r.state() == 'unconfigured'
    assert not double.connected and double.outputs() == SAFE_OUTPUTS
    old = len(r.counts)
    assert r.change('configure') and r.change('activate')
    r.probe.spin_until(lambda: len(r.counts) >= old + 2, what='a new session')
    assert {c.backend_instance_id for c in r.counts.messages[:old]} == {instance}
    fresh = r.counts.messages[old:]
    assert [c.batch_seq for c in fresh] == list(range(len(fresh)))
    assert {c.backend_instance_id for c in fresh} == {fresh[0].backend_instance_id} != {instance}
    assert len(r.doubles) == 2                  # configure connected anew

    assert r.change('shutdown') and r.state() == 'finalized'
    assert not r.double.connected and r.double.outputs() == SAFE_OUTPUTS
    assert not r.change('configure')            # finalized is final
    assert r.send('late').reason.startswith('backend_state: finalized')
    assert _values(r.next_diagnostics())['state'] == 'finalized'


def test_device_bound_parameters_are_read_only_while_configured(rig):
    r = rig()
    node = r.node
    assert node.set_parameters([Parameter('shots_per_batch', value=500)])[0].successful
    assert r.change('configure')
    result = node.set_parameters([Parameter('shots_per_batch', value=700)])[0]
    assert not result.successful and 'read-only while configured' in result.reason
    assert not node.set_parameters([Parameter('laser_channel', value=3)])[0].successful
    assert r.change('cleanup')
    assert node.set_parameters([Parameter('shots_per_batch', value=700)])[0].successful
    assert r.change('configure') and r.change('activate')
    r.send('p', shots=5000)
    r.probe.spin_until(lambda: len(r.counts) >= 1, what='a batch')
    assert r.counts.messages[0].shots == 700     # read at configure


def test_an_error_in_the_middle_of_a_batch_ends_in_the_safe_state(rig):
    # 20 000 shots of ~5.5 us at a tenth of real time: ~1.1 s of wall time per batch.
    r = rig(time_scale=0.1)
    assert r.change('configure') and r.change('activate')
    assert r.send('long', shots=20000).accepted
    double = r.double
    r.probe.spin_until(lambda: double.started_at is not None, what='a batch playing')
    assert double.outputs() is None                 # a sequence plays
    t0 = time.monotonic()
    double.fail = 'has_finished'                    # the device fails mid-batch
    r.probe.spin_until(lambda: double.safe_states >= 2, what='the safe state')
    assert double.outputs() == SAFE_OUTPUTS
    assert double.safe_at - t0 <= SAFE_WITHIN_S, double.safe_at - t0
    print(f'safe state {1e3 * (double.safe_at - t0):.2f} ms after the fault')
    assert r.state() == 'unconfigured' and not double.connected
    assert len(r.counts) == 0                       # the broken batch is not published
    diagnostics = r.next_diagnostics()
    assert diagnostics.level == DiagnosticStatus.ERROR
    assert 'has_finished failed' in diagnostics.message
    assert _values(diagnostics)['state'] == 'unconfigured'
    status = r.send('after-error')
    assert status.reason.startswith('backend_state: unconfigured')
    double.fail = ''
    assert r.change('configure') and r.change('activate')   # the operator resumes
    r.probe.spin_until(lambda: len(r.counts) >= 1, what='batches after the error')
    assert r.counts.messages[0].program.program_id == 'after-error'
    assert r.next_diagnostics().level == DiagnosticStatus.OK


def test_a_lost_connection_is_said_and_ends_unconfigured(rig):
    r = rig(time_scale=0.1)
    assert r.change('configure') and r.change('activate')
    assert r.send('long', shots=20000).accepted
    double = r.double
    r.probe.spin_until(lambda: double.started_at is not None, what='a batch playing')
    double.fail = r.fail_new = '*'                  # every call fails from now on
    r.probe.spin_until(lambda: r.node.state_label() == 'unconfigured', what='unconfigured')
    diagnostics = r.next_diagnostics()
    assert diagnostics.level == DiagnosticStatus.ERROR
    assert 'device unreachable' in diagnostics.message
    assert r.state() == 'unconfigured'
    assert not r.change('configure')                # still unreachable: stays unconfigured
    assert 'configure failed' in r.next_diagnostics().message


def test_a_failed_device_check_leaves_it_unconfigured_at_the_safe_state(rig):
    r = rig(info=DeviceInfo('X-1', 'f', 'one analog output', 8, 1, 1.0))
    assert not r.change('configure')
    assert r.state() == 'unconfigured'
    assert r.double.outputs() == SAFE_OUTPUTS and not r.double.connected
    diagnostics = r.next_diagnostics()
    assert diagnostics.level == DiagnosticStatus.ERROR
    assert 'failed check of the device X-1' in diagnostics.message
    assert 'q_channel 1 is not one of its 1 analog outputs' in diagnostics.message


def _lifecycle(domain, *args):
    done = subprocess.run([sys.executable, '-m', 'nv_bridge.lifecycle', *args],
                          capture_output=True, text=True, timeout=60, env=domain.env)
    return done.returncode, done.stdout.strip(), done.stderr.strip()


def test_the_process_is_driven_by_the_lifecycle_command(ros_processes, ros_probe, ros_domain):
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    programs = ros_probe.publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    driver = ros_processes.start('nv_pulse_streamer', 'nv-pulse-streamer', '-p',
                                 'transport:=simulated', '-p', 'simulated_time_scale:=0.0',
                                 '-p', 'program_sources:=[/nv_test_probe]')
    driver.wait_for_log('pulse_streamer started: unconfigured')
    assert _lifecycle(ros_domain, 'get', NODE) == (0, 'unconfigured', '')
    ros_probe.wait_for_subscribers(programs)
    programs.publish(_program('latched'))               # transient-local, as the sequencer's
    ros_probe.spin_until(lambda: len(statuses) >= 1, what='the status while unconfigured')
    assert statuses.messages[0].field == 'backend_state'
    assert _lifecycle(ros_domain, 'up', NODE) == (0, 'active', '')
    ros_probe.spin_until(lambda: len(counts) >= 3, what='batches once active')
    assert statuses.messages[-1].accepted and statuses.messages[-1].program_id == 'latched'
    assert _lifecycle(ros_domain, 'set', NODE, 'deactivate') == (0, 'inactive', '')
    driver.wait_for_log('deactivated: outputs at the safe state')
    assert _lifecycle(ros_domain, 'set', NODE, 'configure') == (1, 'inactive', '')
    driver.wait_for_log('refused transition 1: not available in this state')
    code, out, err = _lifecycle(ros_domain, 'set', NODE, 'activate-now')
    assert code == 2 and out == '' and 'expected a transition' in err and '\n' not in err
    code, _, err = _lifecycle(ros_domain, 'get', '/nv/nobody', '--timeout', '0.5')
    assert code == 2 and 'is not served' in err
    assert driver.returncode is None
