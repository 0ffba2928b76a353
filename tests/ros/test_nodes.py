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
The node executables as real processes: they start, declare their parameters, talk, and stop.

Each node is started through the ament index (where ``ros2 run`` finds it), in a domain of its
own test, and stopped with SIGINT or SIGTERM; a clean stop exits with code 0.
"""

import signal
import subprocess

from diagnostic_msgs.msg import DiagnosticArray
from nv_bridge.from_msg import program_msg_to_dict
from nv_bridge.qos import PROGRAM_QOS, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.programs import PulseProgram, ramsey
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest
from rcl_interfaces.srv import GetParameters, ListParameters

#: The backend runs the programs of the test's probe (``/nv_test_probe``, root namespace) and
#: of the sequencer (its default ``program_sources`` trusts only the sequencer).
TRUST_PROBE = ('-p', 'program_sources:=[nv_sequencer, /nv_test_probe]')
NODES = [
    pytest.param('nv_sequencer', 'nv-sequencer', '/nv/nv_sequencer',
                 {'period_s', 'protocol', 'tau_s', 'closed_loop', 'operating_temperature_k',
                  'shots'},
                 id='sequencer'),
    pytest.param('nv_sim_backend', 'nv-sim-backend', '/nv/nv_sim_backend',
                 {'true_temperature_k', 'seed'}, id='sim_backend'),
    pytest.param('nv_estimator', 'nv-estimator', '/nv/nv_estimator',
                 {'prior_low_k', 'prior_high_k', 'credible_level'}, id='estimator'),
]


@pytest.mark.parametrize('package, executable, node_name, parameters', NODES)
def test_help(package, executable, node_name, parameters, ros_executable):
    done = subprocess.run([str(ros_executable(package, executable)), '--help'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'usage: {executable}')
    for name in parameters:
        assert name in done.stdout


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('package, executable, node_name, parameters', NODES)
def test_starts_declares_parameters_and_stops(package, executable, node_name, parameters,
                                              signum, ros_processes, ros_probe):
    node = ros_processes.start(package, executable)
    node.wait_for_log(f'{node_name.rsplit("/nv_", 1)[1]} started')   # e.g. 'sequencer started'
    ros_probe.wait_for_node(node_name)
    listed = ros_probe.call(ListParameters, f'{node_name}/list_parameters',
                            ListParameters.Request())
    assert parameters <= set(listed.result.names)
    assert node.stop(signum) == 0, node.log()
    assert 'shutting down' in node.log()
    assert 'Traceback' not in node.log()


def test_parameters_from_the_command_line(ros_processes, ros_probe):
    ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'tau_s:=2.5e-6', '-p', 'shots:=77')
    ros_probe.wait_for_node('/nv/nv_sequencer')
    got = ros_probe.call(GetParameters, '/nv/nv_sequencer/get_parameters',
                         GetParameters.Request(names=['tau_s', 'shots']))
    assert [got.values[0].double_value, got.values[1].integer_value] == [2.5e-6, 77]


def test_out_of_range_parameter_is_refused(ros_processes):
    node = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'period_s:=-1.0')
    assert node.popen.wait(timeout=60) == 2
    assert 'invalid parameter' in node.log()
    assert 'period_s' in node.log()
    assert 'Traceback' not in node.log()


def test_sequencer_programs_are_accepted_by_the_backend(ros_processes, ros_probe):
    # The default sequencer (auto target, closed loop): its first program, the first stage
    # of the fringe localisation, latched.
    # The verdicts are volatile: the probe's reader must match the backend's writer before
    # the one program is judged.
    programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    statuses = []
    status_sub = ros_probe.node.create_subscription(ProgramStatus, '/nv/program_status',
                                                    statuses.append, STATUS_QOS)
    ros_processes.start('nv_sim_backend', 'nv-sim-backend')
    ros_probe.spin_until(lambda: status_sub.get_publisher_count() >= 1,
                         what='the backend matched with the probe')
    ros_processes.start('nv_sequencer', 'nv-sequencer')
    ros_probe.spin_until(lambda: len(statuses) >= 1 and len(programs) >= 1,
                         what='a program and its verdict')
    assert programs.messages[0].program_id == 'stage0/0'
    program = PulseProgram.from_dict(program_msg_to_dict(programs.messages[0]))
    assert programs.messages[0].content_hash == program.content_hash()
    assert programs.messages[0].header.frame_id == 'nv'
    verdict = statuses[0]
    assert verdict.accepted, verdict.reason
    assert verdict.content_hash == program.content_hash()
    assert (verdict.field, verdict.reason) == ('', '')


def test_backend_rejects_a_bad_program_with_the_field(ros_processes, ros_probe):
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status')
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', *TRUST_PROBE)
    ros_probe.wait_for_subscribers(publisher)
    bad = program_to_msg(ramsey(1e-6), program_id='bad/1')
    bad.tau_s = -1e-6
    verdict = ros_probe.publish_until_received(publisher, bad, statuses)[0]
    assert not verdict.accepted
    assert verdict.program_id == 'bad/1'
    assert verdict.field == 'tau_s'
    assert 'tau_s' in verdict.reason
    assert backend.returncode is None


def test_estimator_takes_a_batch(ros_processes, ros_probe):
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    publisher = ros_probe.publisher(PhotonCounts, '/nv/counts')
    ros_processes.start('nv_estimator', 'nv-estimator')
    ros_probe.wait_for_subscribers(publisher)
    counts = PhotonCounts(batch_seq=0, shots=3, count_histogram=[2, 1], total_photons=1)
    program_to_msg(ramsey(1e-6), msg=counts.program)
    status = ros_probe.publish_until_received(publisher, counts, diagnostics)[0].status[0]
    assert status.name == '/nv/nv_estimator'
    assert 'batches' in status.message


def test_namespace_remap(ros_processes, ros_probe):
    programs = ros_probe.subscribe(PulseProgramMsg, '/sensor2/program', qos=PROGRAM_QOS)
    ros_processes.start('nv_sequencer', 'nv-sequencer', '-r', '__ns:=/sensor2')
    ros_probe.wait_for_messages(programs, what='a program on /sensor2/program')
    assert programs.messages[0].header.frame_id == 'sensor2'
    ros_probe.wait_for_node('/sensor2/nv_sequencer')
    assert '/nv/nv_sequencer' not in ros_probe.node_names()


@pytest.mark.parametrize('change, field', [
    pytest.param({'protocol': 'bogus'}, 'protocol', id='bogus-protocol-all-else-default'),
    pytest.param({'t_init_s': 0.0}, 't_init_s', id='unset-t_init'),
])
def test_backend_names_the_field_the_sender_got_wrong(change, field, ros_processes, ros_probe):
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status')
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    ros_processes.start('nv_sim_backend', 'nv-sim-backend', *TRUST_PROBE)
    ros_probe.wait_for_subscribers(publisher)
    msg = PulseProgramMsg() if 'protocol' in change else program_to_msg(ramsey(1e-6))
    for name, value in change.items():
        setattr(msg, name, value)
    verdict = ros_probe.publish_until_received(publisher, msg, statuses)[0]
    assert (verdict.accepted, verdict.field) == (False, field)
    assert verdict.reason.startswith(f'{field}: ')


def test_a_late_backend_receives_the_latched_program(ros_processes, ros_probe):
    # The sequencer publishes its program once at start-up (a program is sent when it
    # changes); the backend starts afterwards and must still judge that program: `program`
    # is transient-local (latched).
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'protocol:=ramsey',
                                    '-p', 'closed_loop:=false')
    sequencer.wait_for_log('published target/0')
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend')
    backend.wait_for_log("accepted program 'target/0'")
    # A late subscriber that asks for transient-local durability gets it too.
    inbox = ros_probe.subscribe(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    ros_probe.wait_for_messages(inbox, 1)
    assert inbox.messages[0].program_id == 'target/0'
    assert sequencer.returncode is None and backend.returncode is None


@pytest.mark.parametrize('field, reason, text', [
    pytest.param('tau_s', 'tau_s: blocks 0 and 1: too close', 'tau_s: blocks 0 and 1: too close',
                 id='named-once'),
    pytest.param('source', 'sender /x is not allowed', 'source: sender /x is not allowed',
                 id='named-in-front'),
    pytest.param('', 'malformed', 'malformed', id='no-field'),
])
def test_the_sequencer_names_a_rejected_field_once(field, reason, text):
    # A backend's reason is its error's text (FieldError: "tau_s: ..."); the sequencer's log
    # said "tau_s: tau_s: ..." (seen with the Pulse Streamer driver under ros2 launch).
    from nv_sequencer.sequencer_node import rejection_text

    assert rejection_text(field, reason) == text
