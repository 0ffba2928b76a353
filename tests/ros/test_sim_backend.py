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
The simulated backend node as a real process: it runs the latched program and keeps lab time.

Each test starts the node through the ament index in a domain of its own and waits for
messages with timeouts (no fixed sleeps).
"""

import math

from diagnostic_msgs.msg import DiagnosticArray
from nv_bridge.conversions import program_to_msg
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS
from nv_bridge.records import program_from_msg
from nv_core.programs import ramsey
from nv_core.simulation import apply_limits, BackendLimits
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest
from sensor_msgs.msg import Temperature

FAST = ('-p', 'time_scale:=0.0')


def _cycle_time_s(program_msg) -> float:
    return apply_limits(program_from_msg(program_msg), BackendLimits()).cycle_time_s


def _subscribe(probe, msg_type, topic):
    inbox = []
    return inbox, probe.node.create_subscription(msg_type, topic, inbox.append, COUNTS_QOS)


def _start_backend(ros_processes, ros_probe, *args, time_scale='0.0'):
    # Counts are volatile: wait until the probe's readers are matched with the backend's
    # writers, so that batch 0 is not lost to discovery (the backend idles until a program).
    counts, counts_sub = _subscribe(ros_probe, PhotonCounts, '/nv/counts')
    truth, truth_sub = _subscribe(ros_probe, Temperature, '/nv/sim/true_temperature')
    backend = ros_processes.start('nv_sim_backend', 'sim_backend',
                                  '-p', f'time_scale:={time_scale}', *args)
    ros_probe.spin_until(lambda: counts_sub.get_publisher_count() >= 1
                         and truth_sub.get_publisher_count() >= 1,
                         what='the backend matched with the probe')
    return backend, counts, truth


@pytest.mark.parametrize('time_scale, strict', [
    pytest.param('1.0', True, id='real-time'),
    pytest.param('0.0', False, id='as-fast-as-possible'),
])
def test_batches_of_the_latched_program_are_consecutive_and_contiguous(
        time_scale, strict, ros_processes, ros_probe):
    backend, counts, _ = _start_backend(ros_processes, ros_probe, time_scale=time_scale)
    sequencer = ros_processes.start('nv_sequencer', 'sequencer', '-p', 'period_s:=3600.0')
    ros_probe.spin_until(lambda: len(counts) >= 60, what='60 PhotonCounts')
    batches = counts[:60]
    seqs = [b.batch_seq for b in batches]
    assert seqs[0] == 0
    assert all(b > a for a, b in zip(seqs, seqs[1:]))
    if strict:
        # ~300 batches/s at real time: a subscriber keeps up, nothing is lost.
        assert seqs == list(range(60))
    # As fast as possible (~1400 batches/s) a busy subscriber may lose batches from its
    # keep-last-100 queue (the backend never blocks); the lab times still tell where they were.
    assert len({b.backend_instance_id for b in batches}) == 1
    assert len(batches[0].backend_instance_id) == 32
    assert batches[0].backend_instance_id in backend.log()
    t_cyc = _cycle_time_s(batches[0].program)
    span = 1000 * t_cyc
    assert batches[0].lab_time_start_s == 0.0
    consecutive = 0
    for before, after in zip(batches, batches[1:]):
        if after.batch_seq == before.batch_seq + 1:
            consecutive += 1
            assert math.isclose(after.lab_time_start_s, before.lab_time_end_s, rel_tol=1e-12)
    assert consecutive >= 30
    for batch in batches:
        assert batch.program.program_id == 'ramsey/0'
        assert batch.header.frame_id == 'nv'
        assert sum(batch.count_histogram) == batch.shots == batch.program.shots == 1000
        assert math.isclose(batch.lab_time_end_s - batch.lab_time_start_s, span, rel_tol=1e-9)
        assert math.isclose(batch.lab_time_start_s, batch.batch_seq * span, rel_tol=1e-9)
    assert sequencer.returncode is None and backend.returncode is None


def test_a_new_program_replaces_the_running_one(ros_processes, ros_probe):
    # Real time (~300 batches/s): the probe keeps up, so the switch is seen batch by batch.
    statuses = ros_probe.subscribe(ProgramStatus, '/nv/program_status')
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    _, counts, _ = _start_backend(ros_processes, ros_probe, time_scale='1.0')
    ros_processes.start('nv_sequencer', 'sequencer', '-p', 'period_s:=3600.0')
    ros_probe.spin_until(lambda: len(counts) >= 1, what='a first batch')
    first = counts[0]
    new = ramsey(2e-6, shots=500)
    assert new.content_hash() != first.program.content_hash
    msg = program_to_msg(new, program_id='probe/1')
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(msg)
    ros_probe.spin_until(lambda: any(s.program_id == 'probe/1' for s in statuses.messages),
                         what='the verdict on probe/1')
    verdict = [s for s in statuses.messages if s.program_id == 'probe/1'][0]
    assert verdict.accepted, verdict.reason
    ros_probe.spin_until(
        lambda: any(c.program.content_hash == new.content_hash() for c in counts),
        what='a batch of the new program')
    hashes = [c.program.content_hash for c in counts]
    switch = hashes.index(new.content_hash())
    assert set(hashes[:switch]) == {first.program.content_hash}
    later = counts[switch]
    assert (later.program.program_id, later.shots) == ('probe/1', 500)
    before = counts[switch - 1]
    assert before.batch_seq + 1 == later.batch_seq
    assert math.isclose(later.lab_time_start_s, before.lab_time_end_s, rel_tol=1e-12)
    assert math.isclose(later.lab_time_end_s - later.lab_time_start_s,
                        500 * _cycle_time_s(later.program), rel_tol=1e-9)


def test_true_temperature_is_published_in_celsius_at_lab_time(ros_processes, ros_probe):
    _, counts, truth = _start_backend(ros_processes, ros_probe,
                                      '-p', 'true_temperature_k:=310.5')
    ros_processes.start('nv_sequencer', 'sequencer', '-p', 'period_s:=3600.0')
    ros_probe.spin_until(lambda: len(truth) >= 5 and len(counts) >= 1,
                         what='true temperatures and a batch')
    for msg in truth:
        assert math.isclose(msg.temperature, 310.5 - 273.15, rel_tol=1e-12)
        assert msg.header.frame_id == 'nv'
    # Stamped with the lab time of the batch midpoint (the first batch starts at lab time 0).
    batch = counts[0]
    assert batch.batch_seq == 0
    stamp = truth[0].header.stamp
    mid = 0.5 * (batch.lab_time_start_s + batch.lab_time_end_s)
    assert mid > 0.0
    assert abs(stamp.sec + 1e-9 * stamp.nanosec - mid) <= 1e-9


def test_diagnostics_say_idle_until_a_first_program(ros_processes, ros_probe):
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', qos=COUNTS_QOS)
    backend = ros_processes.start('nv_sim_backend', 'sim_backend', *FAST)
    status = ros_probe.wait_for_messages(diagnostics, 1, what='diagnostics')[0].status[0]
    assert status.name == '/nv/nv_sim_backend'
    assert 'no program yet' in status.message
    assert len(counts) == 0
    ros_processes.start('nv_sequencer', 'sequencer', '-p', 'period_s:=3600.0')
    ros_probe.spin_until(
        lambda: any("running program 'ramsey/0'" in d.status[0].message
                    for d in diagnostics.messages), what='diagnostics of the running program')
    running = [d.status[0].message for d in diagnostics.messages
               if 'running program' in d.status[0].message][0]
    assert ' batches' in running and 'no program yet' not in running
    assert len(counts) > 0
    assert backend.returncode is None
