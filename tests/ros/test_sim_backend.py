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
import re

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.from_msg import program_from_msg
from nv_bridge.node_runtime import InvalidParameterError
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS
from nv_bridge.streams import publication_due
from nv_bridge.to_msg import program_to_msg
from nv_core.angle_table import load_default_angle_table
from nv_core.programs import ramsey
from nv_core.simulation import apply_limits, BackendLimits
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import Temperature

#: The backend runs the programs of the test's probe (``/nv_test_probe``, root namespace) and
#: of the sequencer (its default ``program_sources`` trusts only the sequencer).
TRUST_PROBE = ('-p', 'program_sources:=[nv_sequencer, /nv_test_probe]')
FAST = ('-p', 'time_scale:=0.0')
#: The sequencer publishing one fixed phase-optimised Ramsey program (no closed loop).
RAMSEY_TARGET = ('-p', 'protocol:=ramsey', '-p', 'closed_loop:=false')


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
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend',
                                  '-p', f'time_scale:={time_scale}', *TRUST_PROBE, *args)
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
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY_TARGET)
    ros_probe.spin_until(lambda: len(counts) >= 60, what='60 PhotonCounts')
    batches = counts[:60]
    seqs = [b.batch_seq for b in batches]
    assert all(b > a for a, b in zip(seqs, seqs[1:]))
    if strict:
        # ~300 batches/s at real time: a subscriber keeps up, nothing is lost.
        assert seqs == list(range(60))
        assert batches[0].lab_time_start_s == 0.0
    # As fast as possible (~1400 batches/s) a busy subscriber may lose batches from its
    # keep-last-100 queue (the backend never blocks), the first ones too on a loaded machine;
    # the lab times still tell where they were.
    assert len({b.backend_instance_id for b in batches}) == 1
    assert len(batches[0].backend_instance_id) == 32
    assert batches[0].backend_instance_id in backend.log()
    t_cyc = _cycle_time_s(batches[0].program)
    span = 1000 * t_cyc
    consecutive = 0
    for before, after in zip(batches, batches[1:]):
        if after.batch_seq == before.batch_seq + 1:
            consecutive += 1
            assert math.isclose(after.lab_time_start_s, before.lab_time_end_s, rel_tol=1e-12)
    assert consecutive >= 30
    for batch in batches:
        assert batch.program.program_id == 'target/0'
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
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY_TARGET)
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
    # Real time: the probe keeps up, so batch 0 and its true temperature are not lost.
    _, counts, truth = _start_backend(ros_processes, ros_probe,
                                      '-p', 'true_temperature_k:=310.5', time_scale='1.0')
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY_TARGET)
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


def test_truth_period_publishes_the_truth_of_the_batches_it_names(ros_processes, ros_probe):
    # truth_period_s: the truth of the first batch, then of the first batch at least that much
    # lab time after the last one with truth (the estimator's publish_period_s rule), with the
    # value and the midpoint stamp of that batch. Real time: the probe misses no batch.
    period = 0.012
    _, counts, truth = _start_backend(ros_processes, ros_probe, '-p', 'ramp_k_per_s:=2.0',
                                      '-p', f'truth_period_s:={period}', time_scale='1.0')
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY_TARGET)
    ros_probe.spin_until(lambda: len(truth) >= 8, what='eight true temperatures')
    ros_probe.spin_until(lambda: counts and counts[-1].lab_time_end_s
                         > truth[7].header.stamp.sec + 1e-9 * truth[7].header.stamp.nanosec,
                         what='the batches up to the eighth truth')
    assert [m.batch_seq for m in counts] == list(range(len(counts)))
    expected, last_published, last_end = [], None, None
    for batch in counts:
        if publication_due(batch.lab_time_end_s, period, last_published, last_end):
            last_published = batch.lab_time_end_s
            expected.append(0.5 * (batch.lab_time_start_s + batch.lab_time_end_s))
        last_end = batch.lab_time_end_s
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in truth[:8]]
    assert stamps == pytest.approx(expected[:8], abs=1e-9)
    # Fewer truths than batches (~1 in 3 here), each the ramp's value at its stamp.
    assert len(expected) < 0.5 * len(counts)
    for stamp, msg in zip(stamps, truth):
        assert msg.temperature + 273.15 == pytest.approx(305.0 + 2.0 * stamp, abs=1e-9)


def test_a_step_of_the_true_temperature_at_its_lab_time(ros_processes, ros_probe):
    # 305 K until lab time 0.05 s, then 310 K; every true temperature is stamped with its
    # batch's lab midpoint, so the switch is checked against the stamps, not the arrival.
    _, counts, truth = _start_backend(ros_processes, ros_probe, '-p', 'true_temperature_k:=305.0',
                                      '-p', 'step_to_k:=310.0', '-p', 'step_at_s:=0.05',
                                      time_scale='1.0')
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY_TARGET)
    ros_probe.spin_until(lambda: any(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec > 0.06
                                     for m in truth), what='true temperatures past the step')
    for msg in truth:
        lab = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        expected = (305.0 if lab < 0.05 else 310.0) - 273.15
        assert math.isclose(msg.temperature, expected, rel_tol=1e-12), (lab, msg.temperature)
    seen = {round(m.temperature, 6) for m in truth}
    assert seen == {round(305.0 - 273.15, 6), round(310.0 - 273.15, 6)}


def test_diagnostics_say_idle_until_a_first_program(ros_processes, ros_probe):
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', qos=COUNTS_QOS)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', *FAST)
    status = ros_probe.wait_for_messages(diagnostics, 1, what='diagnostics')[0].status[0]
    assert status.name == '/nv/nv_sim_backend'
    assert 'no program yet' in status.message
    assert len(counts) == 0
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY_TARGET)
    ros_probe.spin_until(
        lambda: any("running program 'target/0'" in d.status[0].message
                    for d in diagnostics.messages), what='diagnostics of the running program')
    running = [d.status[0].message for d in diagnostics.messages
               if 'running program' in d.status[0].message][0]
    assert ' batches' in running and 'no program yet' not in running
    # The batches that diagnostics counted reach the probe (perhaps after the diagnostics).
    ros_probe.spin_until(lambda: len(counts) > 0, what='a batch at the probe')
    assert backend.returncode is None


def _send_program(ros_probe, program, program_id, namespace='/nv'):
    # Latched program to the backend(s) of ``namespace``; returns the status inbox.
    statuses = ros_probe.subscribe(ProgramStatus, f'{namespace}/program_status')
    publisher = ros_probe.publisher(PulseProgramMsg, f'{namespace}/program', qos=PROGRAM_QOS)
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(program_to_msg(program, program_id=program_id))
    return statuses, publisher


def _verdict(ros_probe, statuses, program_id):
    ros_probe.spin_until(lambda: any(s.program_id == program_id for s in statuses.messages),
                         what=f'the verdict on {program_id}')
    return [s for s in statuses.messages if s.program_id == program_id][0]


def test_a_program_above_the_limits_or_the_duty_ceiling_is_rejected(ros_processes, ros_probe):
    program = ramsey(2e-6, shots=500)           # optical duty 2.3 / 4.4 = 0.52
    backend, counts, _ = _start_backend(ros_processes, ros_probe, '-p', 'optical_duty_max:=0.2',
                                        '-p', 'max_depth:=5')
    statuses, publisher = _send_program(ros_probe, program, 'probe/hot')
    verdict = _verdict(ros_probe, statuses, 'probe/hot')
    assert not verdict.accepted
    assert verdict.field == 'optical_duty'
    assert 'exceeds the ceiling 0.2' in verdict.reason
    deep = load_default_angle_table().lookup(10, 3.0).program()
    publisher.publish(program_to_msg(deep, program_id='probe/deep'))
    verdict = _verdict(ros_probe, statuses, 'probe/deep')
    assert (verdict.accepted, verdict.field) == (False, 'depth')
    assert 'depth <= 5 (backend limit)' in verdict.reason
    ros_probe.spin_for(0.3)
    assert len(counts) == 0
    assert backend.returncode is None


def test_with_stretch_on_the_idle_time_is_raised_and_reported(ros_processes, ros_probe):
    program = ramsey(2e-6, shots=500)
    limits = BackendLimits(optical_duty_max=0.2, on_duty_violation='stretch')
    stretched = apply_limits(program, limits)
    assert stretched.stretch_factor > 2.5
    _, counts, _ = _start_backend(ros_processes, ros_probe, '-p', 'optical_duty_max:=0.2',
                                  '-p', 'stretch_on_duty_violation:=1')
    statuses, _ = _send_program(ros_probe, program, 'probe/hot')
    verdict = _verdict(ros_probe, statuses, 'probe/hot')
    assert verdict.accepted, verdict.reason
    assert verdict.reason == (
        f'accepted; idle stretched: t_dose_s 0 -> {stretched.program.t_dose_s:.6g} s '
        f'(cycle x {stretched.stretch_factor:.6g}) to meet optical_duty_max 0.2')
    ros_probe.spin_until(lambda: len(counts) >= 3, what='3 batches of the stretched program')
    for batch in counts[:3]:
        assert batch.program.t_dose_s == stretched.program.t_dose_s
        assert batch.program.content_hash == stretched.content_hash
        assert math.isclose(batch.lab_time_end_s - batch.lab_time_start_s,
                            500 * stretched.cycle_time_s, rel_tol=1e-9)
    # Without stretch the same run would be 500 x 4.4 us: the stretched cycle is in force.
    assert not math.isclose(counts[0].lab_time_end_s, 500 * _cycle_time_s(
        program_to_msg(program, program_id='x')), rel_tol=1e-3)


def test_background_counts_raise_the_mean_count_per_shot(ros_processes, ros_probe):
    # Two backends at the same seed, one with 2 dark counts per shot, in two namespaces.
    inboxes = {}
    for namespace, background in (('/nv', '0.0'), ('/bg', '2.0')):
        inbox, sub = _subscribe(ros_probe, PhotonCounts, f'{namespace}/counts')
        ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0',
                            '-p', 'seed:=7', '-p', f'background_photons:={background}',
                            *TRUST_PROBE,
                            '-r', f'__ns:={namespace}', name=f'backend{namespace}')
        ros_probe.spin_until(lambda: sub.get_publisher_count() >= 1, what='the backend')
        inboxes[namespace] = inbox
    for namespace in inboxes:
        _send_program(ros_probe, ramsey(2e-6, shots=1000), 'probe/bg', namespace)
    ros_probe.spin_until(lambda: all(len(i) >= 20 for i in inboxes.values()),
                         what='20 batches from each backend')

    def mean_count(batches):
        hist = [0] * 200
        for batch in batches[:20]:
            for k, n in enumerate(batch.count_histogram):
                hist[k] += n
        return sum(k * n for k, n in enumerate(hist)) / sum(hist)

    plain, dark = mean_count(inboxes['/nv']), mean_count(inboxes['/bg'])
    # 2e4 shots, per-shot sd ~ 2 counts: the standard error of each mean is ~ 0.015.
    assert abs(dark - plain - 2.0) < 0.1, (plain, dark)


def test_sim_set_temperature_drives_the_true_temperature(ros_processes, ros_probe):
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    _, counts, truth = _start_backend(ros_processes, ros_probe, time_scale='1.0')
    _send_program(ros_probe, ramsey(2e-6, shots=1000), 'probe/ext')
    ros_probe.spin_until(lambda: len(truth) >= 1, what='a first true temperature')
    assert math.isclose(truth[0].temperature, 305.0 - 273.15, rel_tol=1e-12)
    setter = ros_probe.publisher(Temperature, '/nv/sim/set_temperature', qos=COUNTS_QOS)
    ros_probe.wait_for_subscribers(setter)
    bad = Temperature()
    bad.temperature = -300.0                    # below 0 K: ignored, counted
    setter.publish(bad)
    msg = Temperature()
    msg.temperature = 40.0
    setter.publish(msg)
    ros_probe.spin_until(lambda: math.isclose(truth[-1].temperature, 40.0, rel_tol=1e-12),
                         what='the true temperature at 40 C')
    first = next(i for i, t in enumerate(truth) if math.isclose(t.temperature, 40.0))
    assert all(math.isclose(t.temperature, 40.0) for t in truth[first:])
    assert all(math.isclose(t.temperature, 305.0 - 273.15) for t in truth[:first])
    ros_probe.spin_until(
        lambda: any('trajectory external' in d.status[0].message for d in diagnostics.messages),
        what='diagnostics of the external trajectory')
    message = [d.status[0].message for d in diagnostics.messages
               if 'trajectory external' in d.status[0].message][0]
    assert '1 sim/set_temperature values ignored' in message


def test_diagnostics_report_batch_and_shot_rates(ros_processes, ros_probe):
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    _start_backend(ros_processes, ros_probe, time_scale='1.0')
    _send_program(ros_probe, ramsey(2e-6, shots=1000), 'probe/rate')
    pattern = re.compile(r'([0-9.e+]+) batches/s, ([0-9.e+]+) shots/s')

    def rates():
        found = [pattern.search(d.status[0].message) for d in diagnostics.messages]
        return [(float(m.group(1)), float(m.group(2))) for m in found if m]

    # Real time, 4.4 ms per batch: ~227 batches/s; the first period starts before the program.
    ros_probe.spin_until(lambda: len(rates()) >= 3, what='3 diagnostics with rates')
    batches_per_s, shots_per_s = rates()[-1]
    assert 150.0 < batches_per_s < 260.0, rates()
    assert math.isclose(shots_per_s, 1000 * batches_per_s, rel_tol=1e-3)


def test_shots_per_batch_above_the_backend_limit_is_an_invalid_parameter(ros_context):
    from nv_sim_backend.sim_backend_node import SimBackendNode

    overrides = [Parameter('max_shots_per_batch', value=100),
                 Parameter('shots_per_batch', value=1000)]
    with pytest.raises(InvalidParameterError) as info:
        SimBackendNode(context=ros_context, parameter_overrides=overrides)
    assert info.value.field == 'shots_per_batch'
    assert 'max_shots_per_batch (100)' in info.value.reason


def test_a_drifting_efficiency_dims_the_counts_and_stops_the_backend(ros_processes, ros_probe):
    # eta = 1 - t / (1 s): the counts fade, and at lab time 1 s no batch can be simulated.
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    backend, counts, _ = _start_backend(ros_processes, ros_probe,
                                        '-p', 'efficiency_drift_per_s:=-1.0')
    _send_program(ros_probe, ramsey(2e-6, shots=10000), 'probe/drift')
    ros_probe.spin_until(
        lambda: any(d.status[0].level == DiagnosticStatus.ERROR for d in diagnostics.messages),
        what='diagnostics at level ERROR')
    message = [d.status[0].message for d in diagnostics.messages
               if d.status[0].level == DiagnosticStatus.ERROR][0]
    assert message.startswith('stopped: efficiency_rate_per_s: the collection efficiency')
    assert backend.returncode is None
    ros_probe.spin_for(0.3)
    assert counts, 'no batch received'
    # The efficiency is taken at the batch midpoint: the last batch's is just below 1 s.
    assert all(0.5 * (c.lab_time_start_s + c.lab_time_end_s) < 1.0 for c in counts)
    assert max(c.lab_time_end_s for c in counts) > 0.95

    def mean_count(batch):
        return sum(k * n for k, n in enumerate(batch.count_histogram)) / batch.shots

    early = [c for c in counts if c.lab_time_end_s < 0.2]
    late = [c for c in counts if c.lab_time_start_s > 0.8]
    assert early and late
    # The same z every batch: the mean count scales with eta (>= 0.8 early, <= 0.2 late).
    assert max(mean_count(c) for c in late) < 0.35 * min(mean_count(c) for c in early)
