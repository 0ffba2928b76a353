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
The sensor answers to its own sequencer: program sources with real processes.

A foreign node (the test's probe, ``/nv_test_probe``) publishes a valid Ramsey program 15 MHz
off resonance on ``/nv/program`` while the loop runs, as in issue 19: the backend rejects it
on ``program_status`` with field ``source`` naming the probe, keeps running the sequencer's
program, and the estimate keeps improving. The sequencer's own programs still run, the
latched first one included (the start-up race: the backend may receive it before its graph
names the sequencer). With ``program_sources:=['*']`` the foreign program runs, and the
sequencer notices counts of a program it did not issue, warns on ``/diagnostics`` and
re-asserts its own.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.qos import PROGRAM_QOS, reliable, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.programs import ramsey
from nv_msgs_py.msg import PhotonCounts, ProgramStatus, TemperatureEstimate
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

#: The probe's fully qualified name (``ros_probe``'s default node name, root namespace).
PROBE = '/nv_test_probe'
#: 10^4-shot batches: ~20-40 per second at real time, light for the estimator and the probe.
SEQUENCER = ('-p', 'shots:=10000')
OPEN_LOOP = ('-p', 'protocol:=ramsey', '-p', 'closed_loop:=false', '-p', 'shots:=10000')
#: The probe's queues: deep, so that a probe slowed by a loaded machine loses nothing.
DEEP = reliable(5000)


def _foreign_program(program_id='foreign/1'):
    """Return a valid Ramsey program with its drive 15 MHz off resonance (issue 19)."""
    resonant = ramsey(1e-6, shots=10000)
    program = resonant.replace(mw_frequency_hz=resonant.mw_frequency_hz + 15e6)
    return program, program_to_msg(program, program_id=program_id)


def _verdict(statuses, program_id):
    found = [s for s in statuses.messages if s.program_id == program_id]
    return found[0] if found else None


def _set_sequencer(ros_probe, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value)
                                                .to_parameter_msg()])
    return ros_probe.call(SetParameters, '/nv/nv_sequencer/set_parameters',
                          request).results[0]


def test_a_foreign_program_is_rejected_and_the_loop_goes_on(ros_processes, ros_probe):
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', DEEP)
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', DEEP)
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics', DEEP)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0',
                                  '-p', 'seed:=5')
    ros_processes.start('nv_estimator', 'nv-estimator')
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', *SEQUENCER)
    sequencer.wait_for_log('fringe localised', timeout=40.0)
    ros_probe.wait_for_messages(estimates, len(estimates) + 10, what='estimates of the loop')
    ours = {c.program.content_hash for c in counts.messages}
    program, msg = _foreign_program()
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(msg)
    ros_probe.spin_until(lambda: _verdict(statuses, 'foreign/1') is not None,
                         what='the verdict on the foreign program')
    verdict = _verdict(statuses, 'foreign/1')
    assert (verdict.accepted, verdict.field) == (False, 'source')
    assert f'node {PROBE}' in verdict.reason and '/nv/nv_sequencer' in verdict.reason
    assert verdict.content_hash == program.content_hash()
    rejected_at = len(estimates)
    std_at_rejection = estimates.messages[-1].std_k
    ros_probe.wait_for_messages(estimates, rejected_at + 40, timeout=30.0,
                                what='40 estimates after the rejection')
    # The backend kept running the sequencer's program: no batch of the foreign one (the
    # probe may lag behind the backend on a loaded machine: wait for a tracking batch).
    ros_probe.spin_until(lambda: counts.messages[-1].program.program_id.split('/')[0]
                         in ('target', 'retune'), what="a batch of the loop's tracking program")
    assert program.content_hash() not in {c.program.content_hash for c in counts.messages}
    assert counts.messages[-1].program.content_hash in ours | {
        s.content_hash for s in statuses.messages if s.accepted}
    assert "accepted program 'foreign/1'" not in backend.log()
    # The estimate keeps improving (a constant truth, no drift: the posterior narrows).
    assert estimates.messages[-1].std_k < std_at_rejection
    # Counted on the backend's /diagnostics; the sequencer saw nothing of its own rejected.

    def backend_tally():
        for array in diagnostics.messages:
            for status in array.status:
                if status.name == '/nv/nv_sim_backend' and 'source: 1' in status.message:
                    return status
        return None

    ros_probe.spin_until(lambda: backend_tally() is not None,
                         what="the rejection on the backend's /diagnostics")
    assert 'rejected' not in sequencer.log()
    assert "rejected program 'foreign/1'" in backend.log()


def test_the_sequencers_programs_still_run(ros_processes, ros_probe):
    # The sequencer first: its latched program reaches a backend that has just started, maybe
    # before the backend's graph names the sequencer (the start-up race).
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', DEEP)
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', *OPEN_LOOP)
    sequencer.wait_for_log('published target/0')
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0')
    # (Its verdict may go out before the probe's reader is matched: the counts show it.)
    ros_probe.spin_until(lambda: any(c.program.program_id == 'target/0'
                                     for c in counts.messages), what='a batch of target/0')
    assert "accepted program 'target/0'" in backend.log()
    assert 'rejected' not in backend.log()
    # A change of the target: a new program, accepted and run.
    result = _set_sequencer(ros_probe, 'shots', 12000)
    assert result.successful, result.reason
    ros_probe.spin_until(lambda: _verdict(statuses, 'target/1') is not None,
                         what='the verdict on target/1')
    verdict = _verdict(statuses, 'target/1')
    assert verdict.accepted, verdict.reason
    ros_probe.spin_until(lambda: any(c.program.program_id == 'target/1' and c.shots == 12000
                                     for c in counts.messages),
                         what='a batch of target/1')


def test_trusting_any_sender_lets_the_sequencer_reassert_its_program(ros_processes, ros_probe):
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status', STATUS_QOS)
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', DEEP)
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics', DEEP)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0',
                        '-p', "program_sources:=['*']")
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', *OPEN_LOOP)
    ros_probe.spin_until(lambda: any(c.program.program_id == 'target/0'
                                     for c in counts.messages), what='a batch of target/0')
    own = counts.messages[-1].program.content_hash
    # The probe hears the sequencer's /diagnostics (volatile) before anything happens.
    ros_probe.spin_until(lambda: any(s.name == '/nv/nv_sequencer' for a in diagnostics.messages
                                     for s in a.status), what="the sequencer's /diagnostics")
    program, msg = _foreign_program()
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(msg)
    ros_probe.spin_until(lambda: _verdict(statuses, 'foreign/1') is not None,
                         what='the verdict on the foreign program')
    assert _verdict(statuses, 'foreign/1').accepted
    # The sequencer sees counts it did not issue, and publishes its program again.
    sequencer.wait_for_log('runs a program this sequencer did not issue')
    sequencer.wait_for_log('published reassert/')
    ros_probe.spin_until(lambda: any(s.program_id.startswith('reassert/') and s.accepted
                                     for s in statuses.messages),
                         what='the re-asserted program accepted')
    ros_probe.spin_until(lambda: any(c.program.content_hash == program.content_hash()
                                     for c in counts.messages),
                         what='a batch of the foreign program (it did run)')
    ros_probe.spin_until(
        lambda: counts.messages[-1].program.program_id.startswith('reassert/'),
        what='counts of the re-asserted program')
    assert counts.messages[-1].program.content_hash == own

    def warned():
        for array in diagnostics.messages:
            for status in array.status:
                if (status.name == '/nv/nv_sequencer' and status.level == DiagnosticStatus.WARN
                        and 'did not issue' in status.message):
                    return {kv.key: kv.value for kv in status.values}
        return None

    ros_probe.spin_until(lambda: warned() is not None,
                         what="the sequencer's WARN on /diagnostics")
    values = warned()
    assert int(values['foreign_batches']) >= 1 and int(values['reasserts']) >= 1
